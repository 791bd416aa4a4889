//! TUM RGB-D trajectory files (`t x y z qx qy qz qw`, space-separated, `#` comments), the
//! format evo (`evo_ape tum gt.txt est.txt`) and most SLAM tools read, so our estimates can be
//! checked with tools we did not write.

use super::traj::TrajPoint;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Errors reading or writing a TUM file, with the file and line to look at.
#[derive(Debug, thiserror::Error)]
pub enum TumError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {msg}")]
    Parse {
        path: PathBuf,
        line: usize,
        msg: String,
    },
}

/// Header line naming the columns, as evo and the TUM benchmark tools write it.
pub const HEADER: &str = "# timestamp tx ty tz qx qy qz qw";

/// Render a trajectory as TUM text. Rust's `{}` for f64 prints the shortest string that
/// parses back to the same bits, so a write/read round trip is exact.
pub fn to_string(traj: &[TrajPoint]) -> String {
    let mut out = String::with_capacity(64 * (traj.len() + 1));
    out.push_str(HEADER);
    out.push('\n');
    for p in traj {
        let q = p.q.coords; // nalgebra stores (i, j, k, w): TUM's qx qy qz qw order.
                            // Writing to a String cannot fail.
        let _ = writeln!(
            out,
            "{} {} {} {} {} {} {} {}",
            p.t, p.p.x, p.p.y, p.p.z, q.x, q.y, q.z, q.w
        );
    }
    out
}

/// Write a trajectory to `path` (created or truncated).
pub fn write(path: &Path, traj: &[TrajPoint]) -> Result<(), TumError> {
    let io = |source| TumError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut file = std::fs::File::create(path).map_err(io)?;
    file.write_all(to_string(traj).as_bytes()).map_err(io)?;
    file.sync_all().map_err(io)
}

/// Read a TUM trajectory from `path`.
pub fn read(path: &Path) -> Result<Vec<TrajPoint>, TumError> {
    let text = std::fs::read_to_string(path).map_err(|source| TumError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text, path)
}

/// Parse TUM text; `path` only names the source in errors. Blank lines and `#` lines are
/// skipped. Rejected: a line without exactly 8 numbers, a non-finite value, a zero quaternion,
/// and time that does not increase (the metrics interpolate by time).
pub fn parse(text: &str, path: &Path) -> Result<Vec<TrajPoint>, TumError> {
    let mut traj: Vec<TrajPoint> = Vec::new();
    for (idx, raw) in text.lines().enumerate() {
        let err = |msg: String| TumError::Parse {
            path: path.to_path_buf(),
            line: idx + 1,
            msg,
        };
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != 8 {
            return Err(err(format!(
                "expected 8 columns (t x y z qx qy qz qw), found {}",
                fields.len()
            )));
        }
        let mut v = [0.0; 8];
        for (k, (slot, field)) in v.iter_mut().zip(&fields).enumerate() {
            *slot = field
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    err(format!(
                        "column {}: '{field}' is not a finite number",
                        k + 1
                    ))
                })?;
        }
        let [t, x, y, z, qx, qy, qz, qw] = v;
        if let Some(prev) = traj.last() {
            if t <= prev.t {
                return Err(err(format!(
                    "time {t} does not increase (previous row: {})",
                    prev.t
                )));
            }
        }
        traj.push(TrajPoint {
            t,
            p: Vector3::new(x, y, z),
            q: unit(Quaternion::new(qw, qx, qy, qz))
                .ok_or_else(|| err("zero quaternion".into()))?,
        });
    }
    Ok(traj)
}

/// Accept a stored unit quaternion as is (keeps the round trip bit-exact); normalise others,
/// since tools write 6 to 9 digits.
fn unit(q: Quaternion<f64>) -> Option<UnitQuaternion<f64>> {
    let norm = q.norm();
    if (norm - 1.0).abs() < 1e-12 {
        Some(UnitQuaternion::new_unchecked(q))
    } else if norm > 1e-9 {
        Some(UnitQuaternion::new_normalize(q))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn here() -> &'static Path {
        Path::new("est.txt")
    }

    proptest! {
        #[test]
        fn write_then_read_is_exact(
            rows in prop::collection::vec(
                (0.001..10.0f64, prop::array::uniform3(-1e6..1e6f64), prop::array::uniform3(-3.2..3.2f64)),
                0..50,
            )
        ) {
            let mut t = 0.0;
            let traj: Vec<TrajPoint> = rows
                .iter()
                .map(|&(dt, p, [r, pi, y])| {
                    t += dt;
                    TrajPoint { t, p: Vector3::from(p), q: UnitQuaternion::from_euler_angles(r, pi, y) }
                })
                .collect();
            let back = parse(&to_string(&traj), here()).expect("own output parses");
            prop_assert_eq!(back, traj);
        }
    }

    #[test]
    fn file_round_trip_and_evo_style_input() {
        let dir = std::env::temp_dir().join(format!("rinsw-tum-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("est.txt");
        let traj = vec![
            TrajPoint {
                t: 0.5,
                p: Vector3::new(1.0, 2.0, 3.0),
                q: UnitQuaternion::identity(),
            },
            TrajPoint {
                t: 0.51,
                p: Vector3::new(-1.5, 0.25, 1e-9),
                q: UnitQuaternion::from_euler_angles(0.1, -0.2, 2.9),
            },
        ];
        write(&path, &traj).expect("write");
        assert_eq!(read(&path).expect("read"), traj);
        std::fs::remove_dir_all(&dir).ok();

        // Tabs, CRLF, comments, blank lines, 6-digit quaternions (normalised on read).
        let text = "# from evo\r\n\r\n1.0\t0 0 0\t0 0 0.7071068 0.7071068\r\n  2.0 1 0 0 0 0 0 1\n";
        let got = parse(text, here()).expect("parses");
        assert_eq!(got.len(), 2);
        assert!((got[0].q.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(got[1].p, Vector3::new(1.0, 0.0, 0.0));
    }

    fn parse_err(text: &str) -> String {
        parse(text, here())
            .expect_err("must be rejected")
            .to_string()
    }

    #[test]
    fn bad_rows_are_rejected_with_file_and_line() {
        let ok = "0 0 0 0 0 0 0 1\n";
        assert_eq!(
            parse_err(&format!("{ok}1 0 0 0 0 0 1\n")),
            "est.txt:2: expected 8 columns (t x y z qx qy qz qw), found 7"
        );
        assert_eq!(
            parse_err(&format!("#\n{ok}1 0 x 0 0 0 0 1\n")),
            "est.txt:3: column 3: 'x' is not a finite number"
        );
        assert_eq!(
            parse_err("0 0 0 nan 0 0 0 1\n"),
            "est.txt:1: column 4: 'nan' is not a finite number"
        );
        assert_eq!(parse_err("0 0 0 0 0 0 0 0\n"), "est.txt:1: zero quaternion");
        assert_eq!(
            parse_err(&format!("{ok}{ok}")),
            "est.txt:2: time 0 does not increase (previous row: 0)"
        );
    }

    #[test]
    fn missing_file_names_the_path() {
        let err = read(Path::new("/nonexistent/rinsw/est.txt")).expect_err("no such file");
        assert!(matches!(err, TumError::Io { .. }));
        assert!(
            err.to_string().starts_with("/nonexistent/rinsw/est.txt: "),
            "{err}"
        );
    }
}
