//! The pure navigation pipeline: `Pipeline::step(ImuSample) -> NavOutput`.
//!
//! Detector (and the learned noise of y_lat / y_up, if any: [`Pipeline::with_noise`]), then
//! self-initialisation or Right-IEKF propagation + update, on sample time
//! stamps only: no clock, no I/O, no allocation per step. Offline replay, tests and the live
//! daemon call this same function and get the same numbers from the same samples.
//!
//! Time: sample n holds (ω_n, a_n) over [t_n, t_{n+1}] (eq:prop1–prop3), so each step
//! propagates the previous sample over the real dt, then applies the current flags.
//! - dt ≤ 0 (time going backwards, duplicates) and non-finite or out-of-range samples are
//!   rejected and counted; nothing already accepted changes.
//! - dt > `gap_s` is a gap: counted and flagged on the output, propagated with its real dt and
//!   the mean of the two samples around it. Q grows with dt, and the attitude and velocity
//!   covariance grow by what the interpolated inputs may have missed
//!   (`gap_gyro_sigma`, `gap_acc_sigma`: [`Iekf::inflate_gap`]).
//! - dt > `max_gap_s`: the vehicle may have done anything meanwhile; the filter goes back to
//!   initialising, keeping the last position and heading as the pose to restart from.

use crate::covariance::NoiseModel;
use crate::detector::DetectorKind;
use crate::detector::{Detector, Thresholds};
use crate::nav::iekf::{Cov, ErrVec, FilterConfig, Iekf, ImuInput, NavState};
use crate::nav::imu::{ImuRange, ImuSample, MotionFlags};
use crate::nav::init::{Alignment, InitConfig};
use crate::nav::still::{RestSignature, StillWindow, StopFinder};
use crate::output::{Counters, NavOutput, Status};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Below this speed the slip angle is not computed, m/s (the gateway's validity threshold,
/// `can_output.slip_min_speed`, is higher).
pub const MIN_SLIP_SPEED: f64 = 0.5;

/// Input validation and time handling.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputLimits {
    /// Largest accepted |ω| per axis, rad/s (an MTi-class gyro saturates near 35 rad/s).
    pub max_gyro: f64,
    /// Largest accepted |a| per axis, m/s² (16 g).
    pub max_acc: f64,
    /// An interval longer than this is a gap, s.
    pub gap_s: f64,
    /// An interval longer than this restarts the initialisation, s.
    pub max_gap_s: f64,
    /// What the inputs may have done across a gap that the two samples bracketing it do not
    /// tell, as a constant error of the interpolated rate, rad/s, and specific force, m/s²:
    /// the attitude's and velocity's variances grow by (σ dt)² ([`Iekf::inflate_gap`]). A
    /// car's yaw rate changes by tenths of rad/s within a second of a turn; the white noise
    /// of Q alone gave a 1.6 s gap in a turn 0.07° of heading σ, and the filter could not
    /// undo the degrees it had lost (2011_09_30_drive_0018).
    pub gap_gyro_sigma: f64,
    pub gap_acc_sigma: f64,
}

impl Default for InputLimits {
    fn default() -> Self {
        Self {
            max_gyro: 35.0,
            max_acc: 160.0,
            gap_s: 0.05,
            max_gap_s: 10.0,
            gap_gyro_sigma: 0.1,
            gap_acc_sigma: 1.0,
        }
    }
}

impl InputLimits {
    /// The accepted |ω| and |a|, which the CAN decoder applies too.
    pub fn range(&self) -> ImuRange {
        ImuRange {
            max_gyro: self.max_gyro,
            max_acc: self.max_acc,
        }
    }
}

/// Everything the pipeline needs, serialisable for the config file.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    pub filter: FilterConfig,
    pub init: InitConfig,
    pub thresholds: Thresholds,
    pub limits: InputLimits,
    /// Use the motion profiles (freeze + pseudo-measurements). `false` is pure IMU
    /// integration (the paper's "IMU" column); the detector then only serves initialisation.
    #[serde(skip)]
    pub pure_integration: bool,
}

/// Heading and position to start from when a stop initialises the filter.
#[derive(Debug, Clone, PartialEq)]
pub enum InitPose {
    /// One pose (the vehicle's configured start, or a saved state).
    Fixed { yaw: f64, position: Vector3<f64> },
    /// A time table (ground truth in evaluations): the pose at the alignment time is used.
    Table(Vec<(f64, f64, Vector3<f64>)>),
}

impl InitPose {
    fn at(&self, t: f64) -> (f64, Vector3<f64>) {
        match self {
            InitPose::Fixed { yaw, position } => (*yaw, *position),
            InitPose::Table(rows) => {
                let i = rows
                    .partition_point(|r| r.0 < t)
                    .min(rows.len().saturating_sub(1));
                rows.get(i)
                    .map(|r| (r.1, r.2))
                    .unwrap_or((0.0, Vector3::zeros()))
            }
        }
    }
}

/// How the filter starts.
#[derive(Debug, Clone, PartialEq)]
pub enum InitMode {
    /// Self-initialise on the first stop of ≥ `min_stop_s` that the static test finds
    /// (paper Sec. IV-C-4; [`crate::nav::still`]).
    Stop(InitPose),
    /// Start at the first sample from a given state and covariance.
    Given(Box<(NavState, Cov)>),
    /// Resume from a state saved at sample time `t` (the daemon's warm start). When the first
    /// sample follows it on the same clock by at most `limits.max_gap_s`, the state is first
    /// propagated over that interval (as over a gap, with that sample's input): the IMU kept
    /// running while the daemon restarted. Otherwise (the IMU restarted its clock, or a long
    /// outage) it starts from the saved state as it is.
    Resume(Box<(NavState, Cov)>, f64),
}

/// Why a sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Rejection {
    #[error("non-finite value (NaN/Inf) in sample at t={t}")]
    NonFinite { t: f64 },
    #[error("time not increasing: t={t} after t={prev}")]
    TimeNotIncreasing { t: f64, prev: f64 },
    #[error("out of range: |ω| {gyro:.1} rad/s or |a| {acc:.1} m/s² beyond the limits")]
    OutOfRange { t: f64, gyro: f64, acc: f64 },
}

/// How the search for a stop went: what the messages say when none was found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StopSearch {
    /// Windows of `min_stop_s` the static test judged.
    pub windows: u64,
    /// Windows it found still (the first of a session initialises and sets the reference).
    pub still: u64,
    /// The stillest window judged: its statistic (max log₁₀ R) and its end time.
    pub best_log_ratio: f64,
    pub best_t: f64,
}

impl StopSearch {
    /// What the search found, in one line, for a filter that has not initialised: no stop was
    /// found (and how close the stillest window came), or none was judged at all.
    pub fn describe(&self, init: &InitConfig) -> String {
        if self.windows == 0 {
            return format!(
                "no stop found: not one {:.1} s window of samples to judge (too short, or gaps)",
                init.min_stop_s
            );
        }
        format!(
            "no stop found: none of {} windows of {:.1} s was still (the stillest, ending at t = {:.1} s, has log10 R = {:.2}; the static test needs <= {:.2}, or <= {:.2} where the block means look white)",
            self.windows,
            init.min_stop_s,
            self.best_t,
            self.best_log_ratio,
            init.static_log_ratio,
            init.static_coloured_log_ratio
        )
    }
}

pub struct Pipeline {
    cfg: PipelineConfig,
    detector: Box<dyn Detector>,
    /// The learned noise of y_lat / y_up ([`Self::with_noise`]); `None`: the fixed N.
    noise: Option<Box<dyn NoiseModel>>,
    init: InitMode,
    stops: StopFinder,
    filter: Option<Iekf>,
    prev: Option<ImuSample>,
    counters: Counters,
    alignment: Option<Alignment>,
    reference: Option<RestSignature>,
    /// The reference was measured in this session (since construction or the last restart
    /// of initialisation), not carried over from a state file.
    reference_measured: bool,
    search: StopSearch,
    stop: StopGate,
    /// A stop call of the detector is being held back ([`Self::before_rest`]).
    held_before_rest: bool,
    /// Built to resume a saved filter ([`InitMode::Resume`]).
    resumed: bool,
}

/// Where the detector's z^VEL stands with [`Pipeline::gate_stop`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StopGate {
    /// Not flagged.
    Moving,
    /// Flagged, and the filter acts on it.
    Accepted,
    /// Flagged, and refused until the flag drops, the filter's speed comes down to a stop,
    /// or the static test finds the car still.
    Refused,
}

impl Pipeline {
    pub fn new(cfg: PipelineConfig, detector: Box<dyn Detector>, init: InitMode) -> Self {
        let resumed = matches!(init, InitMode::Resume(..));
        Self {
            stops: StopFinder::new(cfg.init.still(), cfg.init.min_stop_s),
            cfg,
            detector,
            noise: None,
            init,
            filter: None,
            prev: None,
            counters: Counters::default(),
            alignment: None,
            reference: None,
            reference_measured: false,
            search: StopSearch {
                best_log_ratio: f64::INFINITY,
                ..StopSearch::default()
            },
            stop: StopGate::Moving,
            held_before_rest: false,
            resumed,
        }
    }

    /// Start with a known at-rest reference (a warm start: the state file keeps it). It holds
    /// until the first still window of this session replaces it.
    pub fn with_reference(mut self, reference: RestSignature) -> Self {
        self.set_reference(reference);
        self
    }

    /// Scale the noise of y_lat and y_up at every sample as `noise` says
    /// ([`crate::covariance`]); without it the filter uses the fixed N.
    pub fn with_noise(mut self, mut noise: Box<dyn NoiseModel>) -> Self {
        if let Some(r) = &self.reference {
            noise.set_reference(r);
        }
        self.noise = Some(noise);
        self
    }

    /// Whether a noise model scales N ([`Self::with_noise`]).
    pub fn learned_noise(&self) -> bool {
        self.noise.is_some()
    }

    fn set_reference(&mut self, r: RestSignature) {
        self.detector.set_reference(&r);
        if let Some(n) = &mut self.noise {
            n.set_reference(&r);
        }
        self.reference = Some(r);
    }

    /// The vehicle's at-rest reference: the first still window of this session whose noise
    /// is white (the stop the filter initialised on, or, after a warm start, the first stop
    /// seen), until then the state file's. An IMU that filters its output has none: its
    /// still windows pass the static test through its coloured-noise branch, and their
    /// spreads do not mean what the detector was trained on (the detector then runs without a
    /// reference, as on a drive that never stops). It is not refreshed at later stops: the detector is trained with exactly
    /// this rule (`detector::train::data::reference_schedule`), and a refresh that followed the
    /// detector's own flags would feed its decisions back into its inputs.
    pub fn reference(&self) -> Option<&RestSignature> {
        self.reference.as_ref()
    }

    /// A learned detector's stop calls (z^VEL, z^ANG) are held back until this IMU has been
    /// seen at rest ([`Self::seen_at_rest`], `[pipeline.init] detector_waits_for_rest`).
    /// Before that it has nothing of this IMU to go by (the invariant inputs' at-rest
    /// reference), and on an IMU it was not trained on it calls smooth driving a stop
    /// (leave-one-IMU-out KITTI: about as many false as true stop samples before the first
    /// still window; `models/README.md`). Its scores are reported as they are: Table II
    /// scores the detector, this is how the pipeline uses it. A held call is counted where it
    /// starts, if the filter would have acted on it.
    fn before_rest(&mut self, mut called: MotionFlags) -> MotionFlags {
        let waits = self.cfg.init.detector_waits_for_rest && self.detector.waits_for_rest();
        if waits && !self.seen_at_rest() {
            let call = called.vel || called.ang;
            let acts = self.filter.is_some() && !self.cfg.pure_integration;
            if call && acts && !self.held_before_rest {
                self.counters.stops_before_rest += 1;
            }
            self.held_before_rest = call && acts;
            called.vel = false;
            called.ang = false;
        }
        called
    }

    /// Whether this IMU has been seen at rest: the static test found it still since the
    /// pipeline was built (a long gap does not undo that: the IMU is the same), a warm start
    /// brought its at-rest reference, or the pipeline resumes a saved filter (which started on
    /// a still window of this IMU: the daemon starts no other way; an IMU whose still windows
    /// are not white leaves no reference in the state file). Until then a learned detector's
    /// stop calls are held back ([`Self::before_rest`]).
    pub fn seen_at_rest(&self) -> bool {
        self.search.still > 0 || self.reference.is_some() || self.resumed
    }

    /// How the search for stops went.
    pub fn stop_search(&self) -> &StopSearch {
        &self.search
    }

    pub fn config(&self) -> &PipelineConfig {
        &self.cfg
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    pub fn detector_kind(&self) -> DetectorKind {
        self.detector.kind()
    }

    /// The filter, once initialised.
    pub fn filter(&self) -> Option<&Iekf> {
        self.filter.as_ref()
    }

    /// The stop the filter aligned on, if it self-initialised.
    pub fn alignment(&self) -> Option<&Alignment> {
        self.alignment.as_ref()
    }

    /// Process one sample.
    pub fn step(&mut self, s: &ImuSample) -> Result<NavOutput, Rejection> {
        self.validate(s)?;
        let dt = self.prev.map(|p| s.t - p.t);
        let gap = dt.is_some_and(|dt| dt > self.cfg.limits.gap_s);
        if gap {
            self.counters.gaps += 1;
        }
        if dt.is_some_and(|dt| dt > self.cfg.limits.max_gap_s) {
            self.restart_initialisation();
        }
        self.counters.accepted += 1;

        let scores = self.detector.step(s);
        let noise = self.noise.as_mut().map(|n| n.step(s));
        let mut update_rows = 0;
        let still = self.push_stop_finder(s);
        let called = self.before_rest(self.cfg.thresholds.flags(&scores));
        let flags = self.gate_stop(called, still.is_some());

        let z = self.measured(flags);
        match (&mut self.filter, self.prev) {
            (Some(filter), Some(prev)) => {
                // Across a gap, the mean of the two samples that bracket it (linear
                // interpolation of the inputs) rather than the first one held: braking or a turn
                // in progress would otherwise be extrapolated over the whole gap.
                let u_prev = if gap {
                    ImuInput {
                        gyro: (prev.gyro + s.gyro) * 0.5,
                        acc: (prev.acc + s.acc) * 0.5,
                    }
                } else {
                    ImuInput::from(&prev)
                };
                filter.propagate(&u_prev, s.t - prev.t, z);
                if gap {
                    let l = &self.cfg.limits;
                    filter.inflate_gap(s.t - prev.t, l.gap_gyro_sigma, l.gap_acc_sigma);
                }
                if !self.cfg.pure_integration {
                    if let Some(k) = noise {
                        filter.set_noise_scale(k);
                    }
                    update_rows = filter.update(&ImuInput::from(s), z);
                }
            }
            _ => self.try_initialise(s, flags, still.as_ref()),
        }
        if update_rows > 0 {
            self.counters.updates += 1;
        }
        self.prev = Some(*s);

        Ok(match &self.filter {
            Some(f) => {
                let slip = f.slip_angle(MIN_SLIP_SPEED, &s.gyro, z.lat);
                NavOutput {
                    t: s.t,
                    status: Status::Running,
                    state: f.x,
                    sigma: f.sigma(),
                    sigma_attitude: f.vehicle_attitude_sigma(),
                    mount_estimated: self.cfg.filter.mounting.estimated(),
                    slip: slip.0,
                    sigma_slip: slip.1,
                    scores,
                    flags,
                    gap,
                    update_rows: update_rows as u8,
                    noise: f.noise_scale(),
                }
            }
            None => NavOutput {
                t: s.t,
                status: Status::Initialising,
                state: NavState {
                    chi: crate::nav::lie::Se23::identity(),
                    gyro_bias: Vector3::zeros(),
                    acc_bias: Vector3::zeros(),
                    mount: self.cfg.filter.mounting.rotation(),
                    slip: self.cfg.filter.slip.start(),
                },
                sigma: ErrVec::from_element(f64::INFINITY),
                sigma_attitude: Vector3::from_element(f64::INFINITY),
                mount_estimated: self.cfg.filter.mounting.estimated(),
                slip: f64::NAN,
                sigma_slip: f64::NAN,
                scores,
                flags,
                gap,
                update_rows: 0,
                noise: noise.unwrap_or_default(),
            },
        })
    }

    fn validate(&mut self, s: &ImuSample) -> Result<(), Rejection> {
        if !s.is_finite() {
            self.counters.rejected_nonfinite += 1;
            return Err(Rejection::NonFinite { t: s.t });
        }
        if let Some(prev) = self.prev {
            if s.t <= prev.t {
                self.counters.rejected_time += 1;
                return Err(Rejection::TimeNotIncreasing {
                    t: s.t,
                    prev: prev.t,
                });
            }
        }
        let (g, a) = (s.gyro.amax(), s.acc.amax());
        if g > self.cfg.limits.max_gyro || a > self.cfg.limits.max_acc {
            self.counters.rejected_range += 1;
            return Err(Rejection::OutOfRange {
                t: s.t,
                gyro: g,
                acc: a,
            });
        }
        Ok(())
    }

    /// Run the static test on the sample; the session's first still window whose noise is
    /// white is the reference ([`StillWindow::white`]).
    fn push_stop_finder(&mut self, s: &ImuSample) -> Option<StillWindow> {
        let before = self.stops.judged();
        let w = self.stops.push(s);
        if self.stops.judged() > before {
            self.search.windows += 1;
            let r = self.stops.last_log_ratio();
            if r < self.search.best_log_ratio {
                self.search.best_log_ratio = r;
                self.search.best_t = s.t;
            }
        }
        let w = w?;
        self.search.still += 1;
        if !self.reference_measured && w.white {
            self.set_reference(RestSignature::from_window(&w));
            self.reference_measured = true;
        }
        Some(w)
    }

    fn try_initialise(&mut self, s: &ImuSample, flags: MotionFlags, still: Option<&StillWindow>) {
        match &self.init {
            InitMode::Given(given) => {
                let (x, p) = **given;
                self.filter = Some(Iekf::new(x, p, self.cfg.filter));
            }
            InitMode::Resume(saved, t) => {
                let (x, p) = **saved;
                let mut f = Iekf::new(x, p, self.cfg.filter);
                let dt = s.t - t;
                if dt > 0.0 && dt <= self.cfg.limits.max_gap_s {
                    f.propagate(&ImuInput::from(s), dt, self.measured(flags));
                }
                self.filter = Some(f);
            }
            InitMode::Stop(pose) => {
                if let Some(w) = still {
                    let al = Alignment::from(w);
                    let (yaw, position) = pose.at(al.t_end);
                    let (x, p) = al.initial_state(yaw, position, &self.cfg.init, &self.cfg.filter);
                    self.filter = Some(Iekf::new(x, p, self.cfg.filter));
                    self.alignment = Some(al);
                }
            }
        }
    }

    /// A detected stop that the filter's own velocity refutes is refused: from the sample
    /// the detector flags it, z^VEL is cleared (no freeze, no y_vel) until the flag drops, or
    /// until the stop becomes believable. It is judged where it starts ([`Iekf::stop_nis`]
    /// against `[pipeline.filter.measurement] stop_gate_nis`), and while refused at every
    /// sample: a stop called early, while the car still brakes, is taken once the filter's
    /// speed (not frozen meanwhile) has come down to it. Once taken, a stop holds until the
    /// flag drops: within it the velocity is the stop's. A false stop while the car pulls away
    /// would otherwise zero a speed of several m/s and level the IMU on an accelerating car
    /// (1.5 m/s² is a 9° tilt), and the velocity would run away from there. The static test
    /// overrules a refusal too: a window it finds still is a stop whatever the filter believes
    /// (its speed may be confidently wrong).
    fn gate_stop(&mut self, mut flags: MotionFlags, still: bool) -> MotionFlags {
        // (Pure integration acts on no flag: nothing to gate. Before the filter exists there
        // is nothing to judge with, and nothing acts on the flag: the stop is judged at the
        // first sample that has a filter.)
        if !flags.vel || self.cfg.pure_integration || self.filter.is_none() {
            self.stop = StopGate::Moving;
            return flags;
        }
        let gate = self.cfg.filter.measurement.stop_gate_nis;
        // (A stop taken is not judged again.)
        let refuted = self.stop != StopGate::Accepted
            && self.filter.as_ref().is_some_and(|f| f.stop_nis() > gate);
        let refused = refuted && !still;
        self.stop = match self.stop {
            StopGate::Moving if refused => {
                self.counters.stops_refused += 1;
                StopGate::Refused
            }
            StopGate::Refused if refused => StopGate::Refused,
            _ => StopGate::Accepted,
        };
        flags.vel &= self.stop == StopGate::Accepted;
        flags
    }

    /// The flags the filter acts on: none in pure integration.
    fn measured(&self, flags: MotionFlags) -> MotionFlags {
        if self.cfg.pure_integration {
            MotionFlags::NONE
        } else {
            flags
        }
    }

    /// After a long gap: forget the filter, keep where it was to restart from there.
    fn restart_initialisation(&mut self) {
        if let Some(f) = self.filter.take() {
            let (_, _, yaw) = f.x.vehicle_attitude().euler_angles();
            self.init = InitMode::Stop(InitPose::Fixed {
                yaw,
                position: f.x.chi.p,
            });
            self.counters.reinitialisations += 1;
        }
        self.stops.restart();
        self.reference_measured = false;
        self.detector.reset();
        if let Some(n) = &mut self.noise {
            n.reset();
        }
    }
}

#[cfg(test)]
mod tests;
