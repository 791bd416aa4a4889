//! The shared sequence format of `../shared/data` (see its README): `imu.csv` and an optional
//! `gt.csv` in one folder. Read with [`load`], written with [`write`] so simulated drives can be
//! saved and replayed like recorded ones.
//!
//! - `imu.csv`, header `t,wx,wy,wz,ax,ay,az`: s, rad/s (body FLU), m/s² (specific force).
//! - `gt.csv`, header `t,px,py,pz,qw,qx,qy,qz,vx,vy,vz`: s, m (world ENU), Hamilton quaternion
//!   body → world, m/s (world). `nan` marks an unknown value.
//!
//! A malformed file (wrong header, wrong column count, text that is not a number) is an error
//! naming the file and line. Rows that are well formed but unusable are dropped and counted in
//! [`Rejections`](super::Rejections): IMU rows with NaN/Inf or a time that does not increase, gt
//! rows with NaN time/position or a time that does not increase. A gt row with a NaN quaternion
//! keeps its position (`q = None`); NaN velocity components stay NaN. Without `gt.csv` (a user's
//! own IMU log) the sequence loads with empty truth.

use super::{folder_names, push_gt, push_imu, DatasetError, GtSample, Rejections, Sequence};
use crate::nav::imu::ImuSample;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Column names of `imu.csv`, in order.
pub const IMU_HEADER: [&str; 7] = ["t", "wx", "wy", "wz", "ax", "ay", "az"];
/// Column names of `gt.csv`, in order.
pub const GT_HEADER: [&str; 11] = [
    "t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz",
];

/// A gt quaternion whose norm is further than this from 1 is an error rather than a rounding
/// artefact (7 significant digits give ~1e-7): it means wrong columns or a wrong convention.
const QUAT_NORM_TOL: f64 = 0.01;

/// Load the sequence in `dir` (`imu.csv` required, `gt.csv` optional).
pub fn load(dir: &Path) -> Result<Sequence, DatasetError> {
    let mut rejected = Rejections::default();
    let imu_path = dir.join("imu.csv");
    let mut imu = Vec::new();
    read_rows(&imu_path, &IMU_HEADER, |v: &[f64; 7]| {
        let s = ImuSample::new(
            v[0],
            Vector3::new(v[1], v[2], v[3]),
            Vector3::new(v[4], v[5], v[6]),
        );
        push_imu(&mut imu, s, &mut rejected);
        Ok(())
    })?;
    if imu.is_empty() {
        let dropped = rejected.imu_nonfinite + rejected.imu_non_increasing;
        return Err(DatasetError::Format {
            path: imu_path,
            msg: format!("no usable IMU sample ({dropped} rows rejected): nothing to replay"),
        });
    }

    let gt_path = dir.join("gt.csv");
    let mut gt = Vec::new();
    if gt_path.exists() {
        read_rows(&gt_path, &GT_HEADER, |v: &[f64; 11]| {
            let q = quaternion(v[4], v[5], v[6], v[7])?;
            let s = GtSample {
                t: v[0],
                p: Vector3::new(v[1], v[2], v[3]),
                q,
                v: Vector3::new(v[8], v[9], v[10]),
            };
            push_gt(&mut gt, s, &mut rejected);
            Ok(())
        })?;
    }

    let (name, source) = folder_names(dir);
    Ok(Sequence {
        name,
        source,
        dir: dir.to_path_buf(),
        imu,
        gt,
        rejected,
    })
}

/// Write `seq` into `dir` (created if needed) as `imu.csv` and `gt.csv`; `gt.csv` is written
/// even when `seq.gt` is empty (header only), so a stale truth file cannot survive. Numbers are
/// written in Rust's shortest round-trip form, so [`load`] gives back the same values.
pub fn write(dir: &Path, seq: &Sequence) -> Result<(), DatasetError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    write_file(
        &dir.join("imu.csv"),
        &IMU_HEADER,
        seq.imu
            .iter()
            .map(|s| [s.t, s.gyro.x, s.gyro.y, s.gyro.z, s.acc.x, s.acc.y, s.acc.z]),
    )?;
    write_file(
        &dir.join("gt.csv"),
        &GT_HEADER,
        seq.gt.iter().map(|g| {
            let q = g.q.map_or([f64::NAN; 4], |q| [q.w, q.i, q.j, q.k]);
            [
                g.t, g.p.x, g.p.y, g.p.z, q[0], q[1], q[2], q[3], g.v.x, g.v.y, g.v.z,
            ]
        }),
    )
}

/// Parse a CSV file with the given header, calling `row` with the N numbers of every data line.
fn read_rows<const N: usize>(
    path: &Path,
    header: &[&str; N],
    mut row: impl FnMut(&[f64; N]) -> Result<(), String>,
) -> Result<(), DatasetError> {
    let file = File::open(path).map_err(|e| io_err(path, e))?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(file);
    let expected = header.join(",");
    let mut record = csv::StringRecord::new();
    if !reader
        .read_record(&mut record)
        .map_err(|e| csv_err(path, e))?
    {
        return Err(DatasetError::Format {
            path: path.to_path_buf(),
            msg: format!("empty file, expected the header \"{expected}\""),
        });
    }
    let found: Vec<&str> = record.iter().collect();
    let first = found.first().map(|s| s.trim_start_matches('\u{feff}'));
    if found.len() != N || first != Some(header[0]) || found[1..] != header[1..] {
        return Err(parse_err(
            path,
            1,
            format!("header is \"{}\", expected \"{expected}\"", found.join(",")),
        ));
    }
    let mut values = [0.0; N];
    while reader
        .read_record(&mut record)
        .map_err(|e| csv_err(path, e))?
    {
        let line = record.position().map_or(0, |p| p.line());
        if record.len() != N {
            let msg = format!("expected {N} columns, found {}", record.len());
            return Err(parse_err(path, line, msg));
        }
        for ((value, field), name) in values.iter_mut().zip(record.iter()).zip(header) {
            *value = field.parse().map_err(|_| {
                parse_err(
                    path,
                    line,
                    format!("column {name}: \"{field}\" is not a number"),
                )
            })?;
        }
        row(&values).map_err(|msg| parse_err(path, line, msg))?;
    }
    Ok(())
}

/// The gt attitude: `None` when any component is NaN (unknown), an error when it is not a unit
/// quaternion.
fn quaternion(w: f64, x: f64, y: f64, z: f64) -> Result<Option<UnitQuaternion<f64>>, String> {
    if [w, x, y, z].iter().any(|c| c.is_nan()) {
        return Ok(None);
    }
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if !norm.is_finite() || (norm - 1.0).abs() > QUAT_NORM_TOL {
        return Err(format!(
            "quaternion (qw,qx,qy,qz) has norm {norm}, expected 1"
        ));
    }
    Ok(Some(UnitQuaternion::from_quaternion(q)))
}

/// Write a header and rows to `path` through a temporary file, so a reader never sees half a file.
fn write_file<const N: usize>(
    path: &Path,
    header: &[&str; N],
    rows: impl Iterator<Item = [f64; N]>,
) -> Result<(), DatasetError> {
    let tmp = path.with_extension("csv.tmp");
    let result = (|| -> std::io::Result<()> {
        let mut out = BufWriter::new(File::create(&tmp)?);
        writeln!(out, "{}", header.join(","))?;
        for values in rows {
            for (i, x) in values.iter().enumerate() {
                let sep = if i + 1 == N { "\n" } else { "," };
                if x.is_nan() {
                    write!(out, "nan{sep}")?;
                } else {
                    write!(out, "{x}{sep}")?;
                }
            }
        }
        out.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        // Best effort: do not leave the temporary file behind; the original error matters more.
        let _ = std::fs::remove_file(&tmp);
        io_err(path, e)
    })
}

fn io_err(path: &Path, source: std::io::Error) -> DatasetError {
    DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn parse_err(path: &Path, line: u64, msg: String) -> DatasetError {
    DatasetError::Parse {
        path: path.to_path_buf(),
        line,
        msg,
    }
}

fn csv_err(path: &Path, e: csv::Error) -> DatasetError {
    let line = e.position().map_or(0, |p| p.line());
    match e.into_kind() {
        csv::ErrorKind::Io(source) => io_err(path, source),
        kind => parse_err(path, line, csv_kind_msg(kind)),
    }
}

fn csv_kind_msg(kind: csv::ErrorKind) -> String {
    match kind {
        csv::ErrorKind::Utf8 { err, .. } => format!("not UTF-8 text ({err})"),
        other => format!("{other:?}"),
    }
}

/// For tests: a unique, empty scratch folder `<tmp>/rinsw-dataset-<pid>-<tag>-<n>/<tag>`
/// (so the sequence name is `tag`), removed again when dropped.
#[cfg(test)]
pub(crate) struct Scratch(std::path::PathBuf);

#[cfg(test)]
impl Scratch {
    pub(crate) fn new(tag: &str) -> Self {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static N: AtomicUsize = AtomicUsize::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir()
            .join(format!("rinsw-dataset-{}-{tag}-{n}", std::process::id()))
            .join(tag);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create scratch dir");
        Scratch(dir)
    }
}

#[cfg(test)]
impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

#[cfg(test)]
impl Drop for Scratch {
    fn drop(&mut self) {
        if let Some(parent) = self.0.parent() {
            let _ = std::fs::remove_dir_all(parent);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn write_str(dir: &Path, file: &str, text: &str) {
        std::fs::write(dir.join(file), text).expect("write test file");
    }

    const IMU_OK: &str = "t,wx,wy,wz,ax,ay,az\n0.0,0,0,0,0,0,9.8\n0.01,0,0,0.1,0,0,9.8\n";

    #[test]
    fn reads_rows_names_and_missing_gt() {
        let dir = Scratch::new("drive_a");
        write_str(&dir, "imu.csv", IMU_OK);
        let seq = load(&dir).expect("load");
        assert_eq!(seq.name, "drive_a");
        assert!(seq.source.starts_with("rinsw-dataset-"));
        assert_eq!(seq.imu.len(), 2);
        assert_eq!(seq.imu[1].gyro, Vector3::new(0.0, 0.0, 0.1));
        assert!(seq.gt.is_empty());
        assert_eq!(seq.rejected.total(), 0);
    }

    #[test]
    fn rejects_and_counts_bad_rows() {
        let dir = Scratch::new("bad_rows");
        write_str(
            &dir,
            "imu.csv",
            "t,wx,wy,wz,ax,ay,az\n0,0,0,0,0,0,9.8\nnan,0,0,0,0,0,9.8\n0.01,nan,0,0,-inf,0,9.8\n\
             0.01,0,0,0,0,0,9.8\n0.01,0,0,0,0,0,9.8\n0.005,0,0,0,0,0,9.8\n0.02,0,0,0,0,0,9.8\n",
        );
        write_str(
            &dir,
            "gt.csv",
            "t,px,py,pz,qw,qx,qy,qz,vx,vy,vz\n0,0,0,0,1,0,0,0,1,0,0\n0.01,nan,0,0,1,0,0,0,1,0,0\n\
             0.01,1,0,0,nan,nan,nan,nan,nan,0,0\n0.01,1,0,0,1,0,0,0,1,0,0\n",
        );
        let seq = load(&dir).expect("load");
        assert_eq!(
            seq.imu.iter().map(|s| s.t).collect::<Vec<_>>(),
            vec![0.0, 0.01, 0.02]
        );
        let r = &seq.rejected;
        assert_eq!((r.imu_nonfinite, r.imu_non_increasing), (2, 2));
        assert_eq!((r.gt_nonfinite, r.gt_non_increasing), (1, 1));
        assert_eq!(seq.gt.len(), 2);
        assert!(seq.gt[1].q.is_none());
        assert!(seq.gt[1].v.x.is_nan());
    }

    #[test]
    fn wrong_column_count_names_file_and_line() {
        let dir = Scratch::new("short_line");
        write_str(&dir, "imu.csv", &format!("{IMU_OK}0.02,0,0,0,0,9.8\n"));
        let err = load(&dir).expect_err("short line").to_string();
        assert!(
            err.ends_with("imu.csv:4: expected 7 columns, found 6"),
            "{err}"
        );
    }

    #[test]
    fn unparseable_number_names_column() {
        let dir = Scratch::new("bad_number");
        write_str(&dir, "imu.csv", IMU_OK);
        write_str(
            &dir,
            "gt.csv",
            "t,px,py,pz,qw,qx,qy,qz,vx,vy,vz\n0,0,0,0,1,0,0,0,1,0,x1\n",
        );
        let err = load(&dir).expect_err("bad number");
        assert!(matches!(err, DatasetError::Parse { line: 2, .. }), "{err}");
        assert!(
            err.to_string()
                .contains("gt.csv:2: column vz: \"x1\" is not a number"),
            "{err}"
        );
    }

    #[test]
    fn wrong_header_shows_expected_header() {
        let dir = Scratch::new("bad_header");
        write_str(&dir, "imu.csv", "t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,9.8\n");
        let err = load(&dir).expect_err("bad header").to_string();
        assert!(
            err.contains("imu.csv:1: header is \"t,gx,gy,gz,ax,ay,az\""),
            "{err}"
        );
        assert!(err.contains("expected \"t,wx,wy,wz,ax,ay,az\""), "{err}");
    }

    #[test]
    fn empty_imu_is_a_format_error() {
        for (tag, text) in [("empty", ""), ("header_only", "t,wx,wy,wz,ax,ay,az\n")] {
            let dir = Scratch::new(tag);
            write_str(&dir, "imu.csv", text);
            let err = load(&dir).expect_err("empty imu");
            assert!(matches!(err, DatasetError::Format { .. }), "{tag}: {err}");
        }
    }

    #[test]
    fn non_unit_quaternion_is_an_error() {
        let dir = Scratch::new("bad_quat");
        write_str(&dir, "imu.csv", IMU_OK);
        write_str(
            &dir,
            "gt.csv",
            "t,px,py,pz,qw,qx,qy,qz,vx,vy,vz\n0,0,0,0,0,0,0,0,0,0,0\n",
        );
        let err = load(&dir).expect_err("zero quaternion").to_string();
        assert!(err.contains("gt.csv:2: quaternion"), "{err}");
    }

    #[test]
    fn missing_imu_is_an_io_error() {
        let dir = Scratch::new("no_imu");
        assert!(matches!(load(&dir), Err(DatasetError::Io { .. })));
    }

    #[test]
    fn write_then_load_round_trips() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 2.9);
        let seq = Sequence {
            name: String::new(),
            source: String::new(),
            dir: PathBuf::new(),
            imu: (0..50)
                .map(|k| {
                    let t = k as f64 * 0.01 + 1.0 / 3.0;
                    let w = Vector3::new(t.sin(), 1e-7 * t, -0.3);
                    ImuSample::new(t, w, Vector3::new(0.1 / 7.0, -2.5e-3, 9.80665))
                })
                .collect(),
            gt: vec![
                GtSample {
                    t: 0.5,
                    p: Vector3::new(1.0, 2.0, -3.0),
                    q: Some(q),
                    v: Vector3::new(0.1, f64::NAN, 0.0),
                },
                GtSample {
                    t: 0.6,
                    p: Vector3::new(1.1, 2.0, -3.0),
                    q: None,
                    v: Vector3::zeros(),
                },
            ],
            rejected: Rejections::default(),
        };
        let dir = Scratch::new("round_trip");
        write(&dir, &seq).expect("write");
        let back = load(&dir).expect("load");
        assert_eq!(back.imu, seq.imu);
        assert_eq!(back.gt.len(), 2);
        assert_eq!(back.gt[0].p, seq.gt[0].p);
        assert!(back.gt[0].v.y.is_nan() && back.gt[0].v.x == 0.1);
        let q_back = back.gt[0].q.expect("attitude kept");
        assert!(q_back.angle_to(&q) < 1e-15);
        assert_eq!(back.gt[1], seq.gt[1]);
        assert!(!dir.join("gt.csv.tmp").exists());
    }

    #[test]
    fn shared_sequences_load() {
        let Some(root) = crate::dataset::shared::dir("", "") else {
            return;
        };
        let mut count = 0;
        for source in ["kitti", "wid", "comma2k19"] {
            let Ok(entries) = std::fs::read_dir(root.join(source)) else {
                continue;
            };
            for entry in entries.flatten() {
                let seq = load(&entry.path()).unwrap_or_else(|e| panic!("{e}"));
                assert_eq!(seq.source, source);
                assert!(!seq.gt.is_empty(), "{}: no gt", seq.name);
                let r = &seq.rejected;
                let expected_nan = usize::from(seq.name == "trial09");
                assert_eq!(r.imu_nonfinite, expected_nan, "{}", seq.name);
                assert_eq!(r.total(), expected_nan, "{}: {r:?}", seq.name);
                assert_eq!(
                    seq.gt.iter().all(|g| g.q.is_none()),
                    source == "wid",
                    "{}",
                    seq.name
                );
                count += 1;
            }
        }
        assert_eq!(count, 49);
    }
}
