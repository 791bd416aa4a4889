//! The navigation messages of `dbc/rinsw.dbc`, both ways. [`NavEncoder`]: [`NavOutput`] → the
//! output messages, with one alive counter per cycle and a CRC-8/SAE-J1850 over ID and payload;
//! values saturate to the signal's DBC range (never wrap), NaN and "not initialised" become the
//! not-available marker. [`NavDecoder`]: the consumer side, output frames → [`NavRecord`],
//! checking CRC and alive counters (a repeated counter is stale data, a jump is lost frames).

use super::config::{find, CodecError, NavEncoderConfig};
use crate::can::dbc::{ByteOrder, Database, Raw, Saturation, SignalDef};
use crate::can::CanFrame;
use crate::detector::DetectorKind;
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

/// The output messages, in the order they are sent: a message's discriminant is its place in
/// a cycle (in [`NavEncoder::ids`], in the frames of [`NavEncoder::encode`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NavMessage {
    Status,
    PositionX,
    PositionY,
    PositionZ,
    Velocity,
    VelocitySigma,
    Attitude,
    Slip,
    Motion,
    Counters,
    Mounting,
}

impl NavMessage {
    /// Every output message, in sending order.
    pub const ALL: [NavMessage; NAV_FRAMES] = [
        NavMessage::Status,
        NavMessage::PositionX,
        NavMessage::PositionY,
        NavMessage::PositionZ,
        NavMessage::Velocity,
        NavMessage::VelocitySigma,
        NavMessage::Attitude,
        NavMessage::Slip,
        NavMessage::Motion,
        NavMessage::Counters,
        NavMessage::Mounting,
    ];

    /// The message's name in the DBC.
    pub const fn name(self) -> &'static str {
        match self {
            NavMessage::Status => "NavStatus",
            NavMessage::PositionX => "NavPositionX",
            NavMessage::PositionY => "NavPositionY",
            NavMessage::PositionZ => "NavPositionZ",
            NavMessage::Velocity => "NavVelocity",
            NavMessage::VelocitySigma => "NavVelocitySigma",
            NavMessage::Attitude => "NavAttitude",
            NavMessage::Slip => "NavSlip",
            NavMessage::Motion => "NavMotion",
            NavMessage::Counters => "NavCounters",
            NavMessage::Mounting => "NavMounting",
        }
    }

    /// Its place in a cycle.
    pub const fn index(self) -> usize {
        self as usize
    }
}

/// A detector's NavStatus.Detector code (the DBC's VAL_ table; its 15 "Other" is left to
/// other gateways).
pub fn detector_code(kind: DetectorKind) -> u8 {
    match kind {
        DetectorKind::None => 0,
        DetectorKind::Oracle => 1,
        DetectorKind::Lstm => 2,
        DetectorKind::Amvd => 3,
        DetectorKind::Classical => 4,
    }
}

#[derive(Debug, Clone)]
struct S {
    msg: NavMessage,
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
        for m in NavMessage::ALL {
            let name = m.name();
            let (mi, c) = find(db, name, "Crc")?;
            let (_, a) = find(db, name, "AliveCounter")?;
            let def = &db.messages[mi];
            if def.size != 8 || def.extended {
                return Err(CodecError::Invalid(format!(
                    "{name}: output messages must be standard 8-byte frames"
                )));
            }
            if c.layout.start != 0 || c.layout.size != 8 || c.layout.order != ByteOrder::Intel {
                return Err(CodecError::Invalid(format!(
                    "{name}.Crc must be byte 0 (0|8@1+)"
                )));
            }
            ids[m.index()] = def.id;
            alive.push(a);
        }
        use NavMessage::*;
        let s = |msg: NavMessage, sig: &str| -> Result<S, CodecError> {
            Ok(S {
                msg,
                sig: find(db, msg.name(), sig)?.1,
            })
        };
        Ok(Self {
            ids,
            alive,
            gap: s(Status, "Gap")?,
            nav_time: s(Status, "NavTime")?,
            init_state: s(Status, "InitState")?,
            detector: s(Status, "Detector")?,
            update_rows: s(Status, "UpdateRows")?,
            reinit: s(Status, "Reinitialisations")?,
            pos_valid: [
                s(PositionX, "PosValid")?,
                s(PositionY, "PosValid")?,
                s(PositionZ, "PosValid")?,
            ],
            pos: [
                s(PositionX, "PosLocalX")?,
                s(PositionY, "PosLocalY")?,
                s(PositionZ, "PosLocalZ")?,
            ],
            sigma_pos: [
                s(PositionX, "SigmaPosX")?,
                s(PositionY, "SigmaPosY")?,
                s(PositionZ, "SigmaPosZ")?,
            ],
            vel_valid: s(Velocity, "VelValid")?,
            vel: [
                s(Velocity, "VelForward")?,
                s(Velocity, "VelLateral")?,
                s(Velocity, "VelUp")?,
            ],
            vel_sigma_valid: s(VelocitySigma, "VelSigmaValid")?,
            sigma_vel: [
                s(VelocitySigma, "SigmaVelEast")?,
                s(VelocitySigma, "SigmaVelNorth")?,
                s(VelocitySigma, "SigmaVelUp")?,
            ],
            att_valid: s(Attitude, "AttValid")?,
            heading: s(Attitude, "Heading")?,
            pitch: s(Attitude, "Pitch")?,
            roll: s(Attitude, "Roll")?,
            slip_valid: s(Slip, "SlipValid")?,
            slip: s(Slip, "SlipAngle")?,
            sigma_heading: s(Slip, "SigmaHeading")?,
            sigma_tilt: s(Slip, "SigmaTilt")?,
            sigma_slip: s(Slip, "SigmaSlip")?,
            flags: [
                s(Motion, "ZeroVel")?,
                s(Motion, "ZeroAng")?,
                s(Motion, "ZeroLat")?,
                s(Motion, "ZeroUp")?,
            ],
            scores: [
                s(Motion, "ScoreVel")?,
                s(Motion, "ScoreAng")?,
                s(Motion, "ScoreLat")?,
                s(Motion, "ScoreUp")?,
            ],
            scores_valid: s(Motion, "ScoresValid")?,
            rejected: [
                s(Counters, "RejectedNonFinite")?,
                s(Counters, "RejectedTime")?,
                s(Counters, "RejectedRange")?,
            ],
            gap_count: s(Counters, "GapCount")?,
            mount_valid: s(Mounting, "MountValid")?,
            mount_estimated: s(Mounting, "MountEstimated")?,
            mount: [
                s(Mounting, "MountRoll")?,
                s(Mounting, "MountPitch")?,
                s(Mounting, "MountYaw")?,
            ],
            sigma_mount_tilt: s(Mounting, "SigmaMountTilt")?,
            sigma_mount_yaw: s(Mounting, "SigmaMountYaw")?,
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
        detector: DetectorKind,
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
            let _ = s
                .sig
                .encode(&mut frames[s.msg.index()].data, v, Saturation::Range);
        };
        // Navigation values: saturate to the DBC range; NaN or not running → marker.
        let nav = |frames: &mut [CanFrame; NAV_FRAMES], s: &S, v: f64| -> bool {
            let d = &mut frames[s.msg.index()].data;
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
        let _ = nt.encode_raw(
            &mut frames[NavMessage::Status.index()].data,
            Raw::Unsigned(ticks),
        );
        put(&mut frames, &l.init_state, running as u8 as f64);
        put(&mut frames, &l.detector, detector_code(detector) as f64);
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
    /// NavStatus.Detector code (see [`detector_code`]).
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
        self.read(NavMessage::ALL[k], d);
        self.mask |= 1 << k;
        if self.mask == (1 << NAV_FRAMES) - 1 {
            self.mask = 0;
            self.pending_alive = None;
            self.counters.records += 1;
            return Some(self.pending);
        }
        None
    }

    fn read(&mut self, m: NavMessage, d: &[u8]) {
        let l = &self.l;
        let r = &mut self.pending;
        let int = |s: &S| s.sig.raw(d).and_then(|r| r.as_i128()).unwrap_or(0);
        let flag = |s: &S| int(s) != 0;
        // Navigation values carry the not-available marker; scores and time do not.
        let val = |s: &S| match s.sig.raw(d) {
            Some(raw) if raw != s.sig.invalid_raw() => s.sig.physical(raw),
            _ => f64::NAN,
        };
        // A navigation value under its message's valid flag: NaN when the flag is clear.
        let valid_val = |valid: bool, s: &S| if valid { val(s) } else { f64::NAN };
        let plain = |s: &S| s.sig.decode(d).unwrap_or(f64::NAN);
        match m {
            NavMessage::Status => {
                r.t = plain(&l.nav_time);
                r.gap = flag(&l.gap);
                r.running = int(&l.init_state) == 1;
                r.detector = int(&l.detector) as u8;
                r.update_rows = int(&l.update_rows) as u8;
                r.reinitialisations = int(&l.reinit) as u8;
            }
            NavMessage::PositionX | NavMessage::PositionY | NavMessage::PositionZ => {
                let i = m.index() - NavMessage::PositionX.index();
                let valid = flag(&l.pos_valid[i]);
                r.position[i] = valid_val(valid, &l.pos[i]);
                r.sigma_position[i] = valid_val(valid, &l.sigma_pos[i]);
            }
            NavMessage::Velocity => {
                let valid = flag(&l.vel_valid);
                for i in 0..3 {
                    r.velocity[i] = valid_val(valid, &l.vel[i]);
                }
            }
            NavMessage::VelocitySigma => {
                let valid = flag(&l.vel_sigma_valid);
                for i in 0..3 {
                    r.sigma_velocity[i] = valid_val(valid, &l.sigma_vel[i]);
                }
            }
            NavMessage::Attitude => {
                let valid = flag(&l.att_valid);
                r.heading_deg = valid_val(valid, &l.heading);
                r.pitch_deg = valid_val(valid, &l.pitch);
                r.roll_deg = valid_val(valid, &l.roll);
            }
            NavMessage::Slip => {
                let slip_valid = flag(&l.slip_valid);
                r.slip_deg = slip_valid.then(|| val(&l.slip));
                r.sigma_slip_deg = valid_val(slip_valid, &l.sigma_slip);
                r.sigma_heading_deg = val(&l.sigma_heading);
                r.sigma_tilt_deg = val(&l.sigma_tilt);
            }
            NavMessage::Motion => {
                r.flags = MotionFlags {
                    vel: flag(&l.flags[0]),
                    ang: flag(&l.flags[1]),
                    lat: flag(&l.flags[2]),
                    up: flag(&l.flags[3]),
                };
                let valid = flag(&l.scores_valid);
                for i in 0..4 {
                    r.scores[i] = if valid {
                        plain(&l.scores[i]) as f32
                    } else {
                        f32::NAN
                    };
                }
            }
            NavMessage::Counters => {
                r.rejected_nonfinite = int(&l.rejected[0]) as u16;
                r.rejected_time = int(&l.rejected[1]) as u16;
                r.rejected_range = int(&l.rejected[2]) as u16;
                r.gap_count = int(&l.gap_count) as u16;
            }
            NavMessage::Mounting => {
                let valid = flag(&l.mount_valid);
                for i in 0..3 {
                    r.mount_rpy_deg[i] = valid_val(valid, &l.mount[i]);
                }
                r.mount_estimated = flag(&l.mount_estimated);
                r.sigma_mount_tilt_deg = val(&l.sigma_mount_tilt);
                r.sigma_mount_yaw_deg = val(&l.sigma_mount_yaw);
            }
        }
    }
}
