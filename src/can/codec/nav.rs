//! The navigation messages of `dbc/rinsw.dbc`, both ways. [`NavEncoder`]: [`NavOutput`] → the
//! output messages, with one alive counter per cycle and a CRC-8/SAE-J1850 over ID and payload;
//! values saturate to the signal's DBC range (never wrap), NaN and "not initialised" become the
//! not-available marker. [`NavDecoder`]: the consumer side, output frames → [`NavRecord`],
//! checking CRC and alive counters (a repeated counter is stale data, a jump is lost frames).

use super::config::{find, CodecError, NavEncoderConfig};
use crate::can::dbc::{ByteOrder, Database, Raw, Saturation, SignalDef};
use crate::can::CanFrame;
use crate::nav::iekf::MOUNT;
use crate::nav::imu::MotionFlags;
use crate::output::{Counters, NavOutput, Status};
use nalgebra::Vector3;
use serde::Serialize;

/// CRC-8/SAE-J1850: polynomial 0x1D, init 0xFF, no reflection, final XOR 0xFF
/// (check value 0x4B for "123456789"), as in AUTOSAR's `Crc_CalculateCRC8`.
pub fn crc8_sae_j1850(bytes: impl IntoIterator<Item = u8>) -> u8 {
    let mut crc = 0xFFu8;
    for b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x1D
            } else {
                crc << 1
            };
        }
    }
    crc ^ 0xFF
}

/// The CRC of an output frame: over the ID (low byte, high byte) and the payload after byte 0
/// (bytes 1–7 of the 8-byte navigation messages).
pub fn nav_crc(id: u32, payload: &[u8]) -> u8 {
    crc8_sae_j1850(
        [id as u8, (id >> 8) as u8]
            .into_iter()
            .chain(payload.iter().skip(1).copied()),
    )
}

/// Frames in one navigation cycle.
pub const NAV_FRAMES: usize = 11;

/// Output message names, in the order they are sent.
pub const NAV_MESSAGES: [&str; NAV_FRAMES] = [
    "NavStatus",
    "NavPositionX",
    "NavPositionY",
    "NavPositionZ",
    "NavVelocity",
    "NavVelocitySigma",
    "NavAttitude",
    "NavSlip",
    "NavMotion",
    "NavCounters",
    "NavMounting",
];

/// Detector names and their `Detector` codes (VAL_ table of NavStatus.Detector).
pub const DETECTORS: [(&str, u8); 5] = [
    ("none", 0),
    ("oracle", 1),
    ("lstm", 2),
    ("amvd", 3),
    ("classical", 4),
];
/// `Detector` code of a name not in [`DETECTORS`].
pub const DETECTOR_OTHER: u8 = 15;

#[derive(Debug, Clone)]
struct S {
    msg: usize,
    sig: SignalDef,
}

/// The output signals, resolved once from the DBC.
#[derive(Debug, Clone)]
struct NavLayout {
    ids: [u32; NAV_FRAMES],
    alive: Vec<SignalDef>,
    gap: S,
    nav_time: S,
    init_state: S,
    detector: S,
    update_rows: S,
    reinit: S,
    pos_valid: [S; 3],
    pos: [S; 3],
    sigma_pos: [S; 3],
    vel_valid: S,
    vel: [S; 3],
    vel_sigma_valid: S,
    sigma_vel: [S; 3],
    att_valid: S,
    heading: S,
    pitch: S,
    roll: S,
    slip_valid: S,
    slip: S,
    sigma_heading: S,
    sigma_tilt: S,
    sigma_slip: S,
    flags: [S; 4],
    scores: [S; 4],
    scores_valid: S,
    rejected: [S; 3],
    gap_count: S,
    mount_valid: S,
    mount_estimated: S,
    mount: [S; 3],
    sigma_mount_tilt: S,
    sigma_mount_yaw: S,
}

impl NavLayout {
    fn new(db: &Database) -> Result<Self, CodecError> {
        let mut ids = [0u32; NAV_FRAMES];
        let mut alive = Vec::new();
        for (k, name) in NAV_MESSAGES.iter().enumerate() {
            let (mi, c) = find(db, name, "Crc")?;
            let (_, a) = find(db, name, "AliveCounter")?;
            let m = &db.messages[mi];
            if m.size != 8 || m.extended {
                return Err(CodecError::Invalid(format!(
                    "{name}: output messages must be standard 8-byte frames"
                )));
            }
            if c.layout.start != 0 || c.layout.size != 8 || c.layout.order != ByteOrder::Intel {
                return Err(CodecError::Invalid(format!(
                    "{name}.Crc must be byte 0 (0|8@1+)"
                )));
            }
            ids[k] = m.id;
            alive.push(a);
        }
        let s = |k: usize, sig: &str| -> Result<S, CodecError> {
            Ok(S {
                msg: k,
                sig: find(db, NAV_MESSAGES[k], sig)?.1,
            })
        };
        Ok(Self {
            ids,
            alive,
            gap: s(0, "Gap")?,
            nav_time: s(0, "NavTime")?,
            init_state: s(0, "InitState")?,
            detector: s(0, "Detector")?,
            update_rows: s(0, "UpdateRows")?,
            reinit: s(0, "Reinitialisations")?,
            pos_valid: [s(1, "PosValid")?, s(2, "PosValid")?, s(3, "PosValid")?],
            pos: [s(1, "PosLocalX")?, s(2, "PosLocalY")?, s(3, "PosLocalZ")?],
            sigma_pos: [s(1, "SigmaPosX")?, s(2, "SigmaPosY")?, s(3, "SigmaPosZ")?],
            vel_valid: s(4, "VelValid")?,
            vel: [s(4, "VelForward")?, s(4, "VelLateral")?, s(4, "VelUp")?],
            vel_sigma_valid: s(5, "VelSigmaValid")?,
            sigma_vel: [
                s(5, "SigmaVelEast")?,
                s(5, "SigmaVelNorth")?,
                s(5, "SigmaVelUp")?,
            ],
            att_valid: s(6, "AttValid")?,
            heading: s(6, "Heading")?,
            pitch: s(6, "Pitch")?,
            roll: s(6, "Roll")?,
            slip_valid: s(7, "SlipValid")?,
            slip: s(7, "SlipAngle")?,
            sigma_heading: s(7, "SigmaHeading")?,
            sigma_tilt: s(7, "SigmaTilt")?,
            sigma_slip: s(7, "SigmaSlip")?,
            flags: [
                s(8, "ZeroVel")?,
                s(8, "ZeroAng")?,
                s(8, "ZeroLat")?,
                s(8, "ZeroUp")?,
            ],
            scores: [
                s(8, "ScoreVel")?,
                s(8, "ScoreAng")?,
                s(8, "ScoreLat")?,
                s(8, "ScoreUp")?,
            ],
            scores_valid: s(8, "ScoresValid")?,
            rejected: [
                s(9, "RejectedNonFinite")?,
                s(9, "RejectedTime")?,
                s(9, "RejectedRange")?,
            ],
            gap_count: s(9, "GapCount")?,
            mount_valid: s(10, "MountValid")?,
            mount_estimated: s(10, "MountEstimated")?,
            mount: [
                s(10, "MountRoll")?,
                s(10, "MountPitch")?,
                s(10, "MountYaw")?,
            ],
            sigma_mount_tilt: s(10, "SigmaMountTilt")?,
            sigma_mount_yaw: s(10, "SigmaMountYaw")?,
        })
    }
}

/// `NavOutput` → the ten output frames. See the module doc.
#[derive(Debug, Clone)]
pub struct NavEncoder {
    l: NavLayout,
    cfg: NavEncoderConfig,
    alive: u8,
}

impl NavEncoder {
    pub fn new(db: &Database, cfg: NavEncoderConfig) -> Result<Self, CodecError> {
        Ok(Self {
            l: NavLayout::new(db)?,
            cfg,
            alive: 0,
        })
    }

    /// The output IDs, in sending order.
    pub fn ids(&self) -> [u32; NAV_FRAMES] {
        self.l.ids
    }

    /// One navigation cycle: [`NAV_FRAMES`] frames sharing one alive counter.
    pub fn encode(
        &mut self,
        out: &NavOutput,
        counters: &Counters,
        detector: &str,
    ) -> [CanFrame; NAV_FRAMES] {
        let l = &self.l;
        let mut frames = [CanFrame {
            len: 8,
            ..CanFrame::blank()
        }; NAV_FRAMES];
        for (f, id) in frames.iter_mut().zip(l.ids) {
            f.id = id;
        }
        let running = out.status == Status::Running;
        let x = &out.state;
        // Flags and counters: plain values that always fit (saturating where they might not).
        let put = |frames: &mut [CanFrame; NAV_FRAMES], s: &S, v: f64| {
            let _ = s.sig.encode(&mut frames[s.msg].data, v, Saturation::Range);
        };
        // Navigation values: saturate to the DBC range; NaN or not running → marker.
        let nav = |frames: &mut [CanFrame; NAV_FRAMES], s: &S, v: f64| -> bool {
            let d = &mut frames[s.msg].data;
            if running && !v.is_nan() {
                // Keep one step inside the raw range so a saturated value is not the marker.
                let r = s.sig.to_raw(v, Saturation::Range);
                if let Ok((raw, _)) = r {
                    let raw = step_inside(&s.sig, raw);
                    if s.sig.encode_raw(d, raw).is_ok() {
                        return true;
                    }
                }
            }
            let _ = s.sig.encode_raw(d, s.sig.invalid_raw());
            false
        };

        // NavStatus
        put(&mut frames, &l.gap, out.gap as u8 as f64);
        let nt = &l.nav_time.sig;
        let ticks = if out.t.is_finite() && nt.factor > 0.0 {
            let m = 1u128 << nt.layout.size.min(64);
            (((out.t - nt.offset) / nt.factor).round().max(0.0) as u128 % m) as u64
        } else {
            0
        };
        let _ = nt.encode_raw(&mut frames[0].data, Raw::Unsigned(ticks));
        put(&mut frames, &l.init_state, running as u8 as f64);
        let det = DETECTORS
            .iter()
            .find(|(n, _)| *n == detector)
            .map(|(_, c)| *c)
            .unwrap_or(DETECTOR_OTHER);
        put(&mut frames, &l.detector, det as f64);
        put(&mut frames, &l.update_rows, out.update_rows as f64);
        put(&mut frames, &l.reinit, counters.reinitialisations as f64);

        // Position and its sigma.
        for i in 0..3 {
            let ok_p = nav(&mut frames, &l.pos[i], x.chi.p[i]);
            let ok_s = nav(&mut frames, &l.sigma_pos[i], out.sigma[6 + i]);
            put(&mut frames, &l.pos_valid[i], (ok_p && ok_s) as u8 as f64);
        }
        // Body velocity.
        let vb = x.vehicle_velocity();
        let mut ok = true;
        for i in 0..3 {
            ok &= nav(&mut frames, &l.vel[i], vb[i]);
        }
        put(&mut frames, &l.vel_valid, ok as u8 as f64);
        let mut ok = true;
        for i in 0..3 {
            ok &= nav(&mut frames, &l.sigma_vel[i], out.sigma[3 + i]);
        }
        put(&mut frames, &l.vel_sigma_valid, ok as u8 as f64);
        // Attitude, OxTS convention.
        let (roll, pitch, yaw) = x.vehicle_attitude().euler_angles();
        let mut heading = (90.0 - yaw.to_degrees()).rem_euclid(360.0);
        if heading >= 359.995 {
            heading = 0.0;
        }
        let ok = nav(&mut frames, &l.heading, heading)
            & nav(&mut frames, &l.pitch, -pitch.to_degrees())
            & nav(&mut frames, &l.roll, roll.to_degrees());
        put(&mut frames, &l.att_valid, ok as u8 as f64);
        // Slip angle and attitude sigmas.
        let speed = vb.x.hypot(vb.y);
        let slip_ok =
            running && speed.is_finite() && speed > self.cfg.slip_min_speed && out.slip.is_finite();
        if slip_ok {
            nav(&mut frames, &l.slip, out.slip.to_degrees());
            nav(&mut frames, &l.sigma_slip, out.sigma_slip.to_degrees());
        } else if running {
            put(&mut frames, &l.slip, 0.0);
            nav(&mut frames, &l.sigma_slip, f64::NAN);
        } else {
            nav(&mut frames, &l.slip, f64::NAN);
            nav(&mut frames, &l.sigma_slip, f64::NAN);
        }
        put(&mut frames, &l.slip_valid, slip_ok as u8 as f64);
        let sa = out.sigma_attitude;
        nav(&mut frames, &l.sigma_heading, sa.z.to_degrees());
        nav(&mut frames, &l.sigma_tilt, sa.x.hypot(sa.y).to_degrees());
        // Motion profiles.
        let z = out.flags;
        for (s, b) in l.flags.iter().zip([z.vel, z.ang, z.lat, z.up]) {
            put(&mut frames, s, b as u8 as f64);
        }
        let mut valid = true;
        for (s, v) in l.scores.iter().zip(out.scores.0) {
            let v = v as f64;
            valid &= v.is_finite();
            put(&mut frames, s, if v.is_finite() { v } else { 0.0 });
        }
        put(&mut frames, &l.scores_valid, valid as u8 as f64);
        // Counters, saturating.
        let c = counters;
        for (s, v) in
            l.rejected
                .iter()
                .zip([c.rejected_nonfinite, c.rejected_time, c.rejected_range])
        {
            put(&mut frames, s, v as f64);
        }
        put(&mut frames, &l.gap_count, c.gaps as f64);
        // The mounting.
        let (mr, mp, my) = x.mount.euler_angles();
        let mut ok = true;
        for (s, v) in l.mount.iter().zip([mr, mp, my]) {
            ok &= nav(&mut frames, s, v.to_degrees());
        }
        put(&mut frames, &l.mount_valid, ok as u8 as f64);
        put(
            &mut frames,
            &l.mount_estimated,
            out.mount_estimated as u8 as f64,
        );
        let sm = out.sigma.fixed_rows::<3>(MOUNT);
        nav(
            &mut frames,
            &l.sigma_mount_tilt,
            sm[0].hypot(sm[1]).to_degrees(),
        );
        nav(&mut frames, &l.sigma_mount_yaw, sm[2].to_degrees());

        let alive = self.alive;
        self.alive = (self.alive + 1) & 0x0F;
        for (k, f) in frames.iter_mut().enumerate() {
            let _ = l.alive[k].encode_raw(&mut f.data, Raw::Unsigned(alive as u64));
            f.data[0] = nav_crc(f.id, f.payload());
        }
        frames
    }
}

/// Move a raw value that hit the not-available marker one step inside the range.
fn step_inside(sig: &SignalDef, raw: Raw) -> Raw {
    match (raw, sig.invalid_raw()) {
        (Raw::Signed(v), Raw::Signed(m)) if v == m => Raw::Signed(v + 1),
        (Raw::Unsigned(v), Raw::Unsigned(m)) if v == m => Raw::Unsigned(v - 1),
        _ => raw,
    }
}

/// One decoded navigation cycle. Not-available values are NaN.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavRecord {
    /// NavTime, s (wraps at 2^32 × 100 µs).
    pub t: f64,
    pub alive: u8,
    /// InitState = Running.
    pub running: bool,
    pub gap: bool,
    /// NavStatus.Detector code (see [`DETECTORS`]).
    pub detector: u8,
    pub update_rows: u8,
    pub reinitialisations: u8,
    /// Local position (east, north, up), m.
    pub position: Vector3<f64>,
    pub sigma_position: Vector3<f64>,
    /// Body velocity (forward, left, up), m/s.
    pub velocity: Vector3<f64>,
    /// 1-σ of the world velocity (east, north, up), m/s.
    pub sigma_velocity: Vector3<f64>,
    /// OxTS convention: clockwise from north, nose up, right side down; degrees.
    pub heading_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    /// `None` when SlipValid = 0.
    pub slip_deg: Option<f64>,
    pub sigma_heading_deg: f64,
    pub sigma_tilt_deg: f64,
    /// NaN when SlipValid = 0.
    pub sigma_slip_deg: f64,
    pub flags: MotionFlags,
    /// NaN when ScoresValid = 0.
    pub scores: [f32; 4],
    pub rejected_nonfinite: u16,
    pub rejected_time: u16,
    pub rejected_range: u16,
    pub gap_count: u16,
    /// The IMU's mounting, vehicle ← IMU: roll, pitch, yaw in degrees (NaN when MountValid = 0).
    pub mount_rpy_deg: [f64; 3],
    /// MountEstimated: the filter estimates the mounting (else it is held).
    pub mount_estimated: bool,
    pub sigma_mount_tilt_deg: f64,
    pub sigma_mount_yaw_deg: f64,
}

impl NavRecord {
    /// (roll, pitch, yaw) of the body → ENU rotation, rad: the pipeline's convention.
    pub fn roll_pitch_yaw(&self) -> (f64, f64, f64) {
        let yaw = (90.0 - self.heading_deg).to_radians();
        let yaw =
            (yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        (
            self.roll_deg.to_radians(),
            -self.pitch_deg.to_radians(),
            yaw,
        )
    }

    fn empty() -> Self {
        let nan3 = Vector3::from_element(f64::NAN);
        Self {
            t: f64::NAN,
            alive: 0,
            running: false,
            gap: false,
            detector: 0,
            update_rows: 0,
            reinitialisations: 0,
            position: nan3,
            sigma_position: nan3,
            velocity: nan3,
            sigma_velocity: nan3,
            heading_deg: f64::NAN,
            pitch_deg: f64::NAN,
            roll_deg: f64::NAN,
            slip_deg: None,
            sigma_heading_deg: f64::NAN,
            sigma_tilt_deg: f64::NAN,
            sigma_slip_deg: f64::NAN,
            flags: MotionFlags::NONE,
            scores: [f32::NAN; 4],
            rejected_nonfinite: 0,
            rejected_time: 0,
            rejected_range: 0,
            gap_count: 0,
            mount_rpy_deg: [f64::NAN; 3],
            mount_estimated: false,
            sigma_mount_tilt_deg: f64::NAN,
            sigma_mount_yaw_deg: f64::NAN,
        }
    }
}

/// What the consumer-side decoder has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct NavDecoderCounters {
    pub frames: u64,
    pub records: u64,
    pub crc_errors: u64,
    /// Frames whose alive counter repeated the previous one of that ID.
    pub stale: u64,
    /// Frames missed, from jumps of the alive counter.
    pub lost: u64,
    /// Cycles that never completed.
    pub incomplete: u64,
    pub rejected_dlc: u64,
    /// Frames that are no output message.
    pub ignored: u64,
}

/// Output frames → [`NavRecord`]s, checking CRC and alive counters.
#[derive(Debug, Clone)]
pub struct NavDecoder {
    l: NavLayout,
    pending: NavRecord,
    mask: u16,
    pending_alive: Option<u8>,
    last_alive: [Option<u8>; NAV_FRAMES],
    counters: NavDecoderCounters,
}

impl NavDecoder {
    pub fn new(db: &Database) -> Result<Self, CodecError> {
        Ok(Self {
            l: NavLayout::new(db)?,
            pending: NavRecord::empty(),
            mask: 0,
            pending_alive: None,
            last_alive: [None; NAV_FRAMES],
            counters: NavDecoderCounters::default(),
        })
    }

    pub fn counters(&self) -> &NavDecoderCounters {
        &self.counters
    }

    /// Push one frame; returns a record when its cycle is complete.
    pub fn push(&mut self, frame: &CanFrame) -> Option<NavRecord> {
        self.counters.frames += 1;
        let Some(k) = (!frame.extended)
            .then(|| self.l.ids.iter().position(|id| *id == frame.id))
            .flatten()
        else {
            self.counters.ignored += 1;
            return None;
        };
        if frame.len != 8 {
            self.counters.rejected_dlc += 1;
            return None;
        }
        let d = frame.payload();
        if nav_crc(frame.id, d) != d[0] {
            self.counters.crc_errors += 1;
            return None;
        }
        let a = self.l.alive[k].layout.extract(d).unwrap_or(0) as u8;
        if let Some(prev) = self.last_alive[k] {
            if prev == a {
                self.counters.stale += 1;
                return None;
            }
            self.counters.lost += (a.wrapping_sub(prev).wrapping_sub(1) & 0x0F) as u64;
        }
        self.last_alive[k] = Some(a);
        if self.pending_alive != Some(a) {
            if self.mask != 0 {
                self.counters.incomplete += 1;
            }
            self.pending = NavRecord::empty();
            self.pending.alive = a;
            self.mask = 0;
            self.pending_alive = Some(a);
        }
        self.read(k, d);
        self.mask |= 1 << k;
        if self.mask == (1 << NAV_FRAMES) - 1 {
            self.mask = 0;
            self.pending_alive = None;
            self.counters.records += 1;
            return Some(self.pending);
        }
        None
    }

    fn read(&mut self, k: usize, d: &[u8]) {
        let l = &self.l;
        let r = &mut self.pending;
        let int = |s: &S| s.sig.raw(d).and_then(|r| r.as_i128()).unwrap_or(0);
        // Navigation values carry the not-available marker; scores and time do not.
        let val = |s: &S| match s.sig.raw(d) {
            Some(raw) if raw != s.sig.invalid_raw() => s.sig.physical(raw),
            _ => f64::NAN,
        };
        let plain = |s: &S| s.sig.decode(d).unwrap_or(f64::NAN);
        match k {
            0 => {
                r.t = plain(&l.nav_time);
                r.gap = int(&l.gap) != 0;
                r.running = int(&l.init_state) == 1;
                r.detector = int(&l.detector) as u8;
                r.update_rows = int(&l.update_rows) as u8;
                r.reinitialisations = int(&l.reinit) as u8;
            }
            1..=3 => {
                let i = k - 1;
                let valid = int(&l.pos_valid[i]) != 0;
                r.position[i] = if valid { val(&l.pos[i]) } else { f64::NAN };
                r.sigma_position[i] = if valid {
                    val(&l.sigma_pos[i])
                } else {
                    f64::NAN
                };
            }
            4 => {
                let valid = int(&l.vel_valid) != 0;
                for i in 0..3 {
                    r.velocity[i] = if valid { val(&l.vel[i]) } else { f64::NAN };
                }
            }
            5 => {
                let valid = int(&l.vel_sigma_valid) != 0;
                for i in 0..3 {
                    r.sigma_velocity[i] = if valid {
                        val(&l.sigma_vel[i])
                    } else {
                        f64::NAN
                    };
                }
            }
            6 => {
                let valid = int(&l.att_valid) != 0;
                let v = |s: &S| if valid { val(s) } else { f64::NAN };
                r.heading_deg = v(&l.heading);
                r.pitch_deg = v(&l.pitch);
                r.roll_deg = v(&l.roll);
            }
            7 => {
                let slip_valid = int(&l.slip_valid) != 0;
                r.slip_deg = slip_valid.then(|| val(&l.slip));
                r.sigma_slip_deg = if slip_valid {
                    val(&l.sigma_slip)
                } else {
                    f64::NAN
                };
                r.sigma_heading_deg = val(&l.sigma_heading);
                r.sigma_tilt_deg = val(&l.sigma_tilt);
            }
            8 => {
                r.flags = MotionFlags {
                    vel: int(&l.flags[0]) != 0,
                    ang: int(&l.flags[1]) != 0,
                    lat: int(&l.flags[2]) != 0,
                    up: int(&l.flags[3]) != 0,
                };
                let valid = int(&l.scores_valid) != 0;
                for i in 0..4 {
                    r.scores[i] = if valid {
                        plain(&l.scores[i]) as f32
                    } else {
                        f32::NAN
                    };
                }
            }
            10 => {
                let valid = int(&l.mount_valid) != 0;
                for i in 0..3 {
                    r.mount_rpy_deg[i] = if valid { val(&l.mount[i]) } else { f64::NAN };
                }
                r.mount_estimated = int(&l.mount_estimated) != 0;
                r.sigma_mount_tilt_deg = val(&l.sigma_mount_tilt);
                r.sigma_mount_yaw_deg = val(&l.sigma_mount_yaw);
            }
            _ => {
                r.rejected_nonfinite = int(&l.rejected[0]) as u16;
                r.rejected_time = int(&l.rejected[1]) as u16;
                r.rejected_range = int(&l.rejected[2]) as u16;
                r.gap_count = int(&l.gap_count) as u16;
            }
        }
    }
}
