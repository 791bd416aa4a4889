//! Range checks of a deserialised [`Config`]: the values serde accepts but the daemon cannot
//! run with. Each problem names its dotted key; the caller adds where it was set.

use super::Config;
use crate::can::codec::config::{CodecConfig, TimeSource};
use crate::detector::DetectorKind;
use crate::detector::Thresholds;

/// Longest Linux interface name (IFNAMSIZ − 1).
const IFNAME_MAX: usize = 15;

/// Every problem as (dotted key, message).
pub(super) fn check(c: &Config) -> Vec<(String, String)> {
    let mut v = Checks(Vec::new());
    let d = &c.daemon;
    v.ifname("daemon.input_interface", &d.input_interface);
    v.ifname("daemon.output_interface", &d.output_interface);
    if d.output_every_n_samples == 0 {
        v.bad(
            "daemon.output_every_n_samples",
            "must be at least 1 (1 = one output per IMU sample)".into(),
        );
    }
    if d.state_file.as_os_str().is_empty() {
        v.bad("daemon.state_file", "must not be empty".into());
    } else if d.state_file.file_name().is_none() {
        v.bad(
            "daemon.state_file",
            format!("{} names a directory, not a file", d.state_file.display()),
        );
    }
    v.positive("daemon.state_period_s", d.state_period_s, "seconds");
    let rt = &d.realtime;
    if rt.priority > crate::daemon::realtime::MAX_PRIORITY {
        v.bad(
            "daemon.realtime.priority",
            format!(
                "must be 0 (off) or a SCHED_FIFO priority 1-99, got {}",
                rt.priority
            ),
        );
    }
    if let Some(c) = rt.cpus.iter().find(|&&c| c >= libc::CPU_SETSIZE as usize) {
        v.bad(
            "daemon.realtime.cpus",
            format!(
                "CPU {c} is beyond the {} an affinity mask holds",
                libc::CPU_SETSIZE
            ),
        );
    }
    if d.retry_initial_ms == 0 {
        v.bad("daemon.retry_initial_ms", "must be at least 1 ms".into());
    }
    if d.retry_max_ms < d.retry_initial_ms {
        v.bad(
            "daemon.retry_max_ms",
            format!(
                "{} ms is shorter than daemon.retry_initial_ms ({} ms)",
                d.retry_max_ms, d.retry_initial_ms
            ),
        );
    }

    if let Err(e) = tracing_subscriber::EnvFilter::try_new(&c.logging.filter) {
        v.bad(
            "logging.filter",
            format!(
                "'{}' is not a tracing filter ({e}); e.g. \"info\" or \"rinsw=debug,warn\"",
                c.logging.filter
            ),
        );
    }

    let det = &c.detector;
    if det.kind == DetectorKind::Oracle {
        v.bad(
            "detector.kind",
            "'oracle' replays ground-truth labels and cannot run live; use lstm, amvd or none"
                .into(),
        );
    }
    if det.model.as_ref().is_some_and(|m| m.as_os_str().is_empty()) {
        v.bad(
            "detector.model",
            "must not be empty (leave it out for the shipped model)".into(),
        );
    }
    if let Some(t) = &det.thresholds {
        v.thresholds("detector.thresholds", t);
    }
    if det.amvd.window < 2 {
        v.bad(
            "detector.amvd.window",
            format!(
                "{} samples is too short: a variance needs at least 2",
                det.amvd.window
            ),
        );
    }
    v.positive("detector.amvd.gamma", det.amvd.gamma, "(m/s²)²");

    let p = &c.pipeline;
    let q = &p.filter.process;
    for (k, x) in [
        ("gyro", q.gyro),
        ("acc", q.acc),
        ("gyro_bias", q.gyro_bias),
        ("acc_bias", q.acc_bias),
    ] {
        v.non_negative(&format!("pipeline.filter.process.{k}"), x);
    }
    v.positive("pipeline.filter.process.dt_ref", q.dt_ref, "seconds");
    let n = &p.filter.measurement;
    for (k, x) in [
        ("vel_v", n.vel_v),
        ("vel_a", n.vel_a),
        ("ang", n.ang),
        ("lat", n.lat),
        ("up", n.up),
    ] {
        // A zero σ makes the innovation covariance singular when P is small.
        v.positive(
            &format!("pipeline.filter.measurement.{k}"),
            x,
            "a standard deviation",
        );
    }
    if n.stop_gate_nis.is_nan() || n.stop_gate_nis <= 0.0 {
        v.bad(
            "pipeline.filter.measurement.stop_gate_nis",
            format!(
                "must be a positive number (a χ² bound; inf accepts every stop), got {}",
                n.stop_gate_nis
            ),
        );
    }
    v.positive(
        "pipeline.filter.measurement.stop_gate_sigma",
        n.stop_gate_sigma,
        "m/s",
    );
    let i = &p.init;
    v.positive("pipeline.init.min_stop_s", i.min_stop_s, "seconds");
    v.positive(
        "pipeline.init.static_log_ratio",
        i.static_log_ratio,
        "(log10 ratio)",
    );
    v.positive(
        "pipeline.init.static_gravity_band",
        i.static_gravity_band,
        "(fraction of g)",
    );
    v.positive(
        "pipeline.init.static_coloured_log_ratio",
        i.static_coloured_log_ratio,
        "(log10 ratio)",
    );
    v.positive(
        "pipeline.init.static_white_log_ratio",
        i.static_white_log_ratio,
        "(log10 ratio)",
    );
    for (k, x) in [
        ("sigma_roll_pitch", i.sigma_roll_pitch),
        ("sigma_yaw", i.sigma_yaw),
        ("sigma_vel", i.sigma_vel),
        ("sigma_pos", i.sigma_pos),
        ("sigma_gyro_bias", i.sigma_gyro_bias),
        ("sigma_acc_bias", i.sigma_acc_bias),
        ("sigma_gyro_bias_unknown", i.sigma_gyro_bias_unknown),
        ("sigma_vel_given", i.sigma_vel_given),
        ("uncalibrated_acc_bias_sigma", i.uncalibrated_acc_bias_sigma),
    ] {
        v.non_negative(&format!("pipeline.init.{k}"), x);
    }
    for (axis, x) in i.uncalibrated_gyro_bias_sigma.into_iter().enumerate() {
        v.non_negative(
            &format!("pipeline.init.uncalibrated_gyro_bias_sigma[{axis}]"),
            x,
        );
    }
    for (k, x, what) in [
        ("bias_trial_s", i.bias_trial_s, "seconds (0: no trial)"),
        (
            "bias_trial_margin",
            i.bias_trial_margin,
            "a ln-likelihood margin",
        ),
    ] {
        if !(x.is_finite() && x >= 0.0) {
            v.bad(
                &format!("pipeline.init.{k}"),
                format!("must be finite and ≥ 0, {what}; got {x}"),
            );
        }
    }
    v.thresholds("pipeline.thresholds", &p.thresholds);
    let l = &p.limits;
    v.positive("pipeline.limits.max_gyro", l.max_gyro, "rad/s");
    v.positive("pipeline.limits.max_acc", l.max_acc, "m/s²");
    v.positive("pipeline.limits.gap_s", l.gap_s, "seconds");
    v.positive("pipeline.limits.max_gap_s", l.max_gap_s, "seconds");
    if l.max_gap_s.is_finite() && l.gap_s.is_finite() && l.max_gap_s < l.gap_s {
        v.bad(
            "pipeline.limits.max_gap_s",
            format!(
                "{} s is shorter than pipeline.limits.gap_s ({} s)",
                l.max_gap_s, l.gap_s
            ),
        );
    }

    for (key, dbc) in [
        ("daemon.input_dbc", &d.input_dbc),
        ("daemon.output_dbc", &d.output_dbc),
    ] {
        if dbc.as_ref().is_some_and(|p| p.as_os_str().is_empty()) {
            v.bad(
                key,
                "must not be empty (leave it out for the built-in dbc/rinsw.dbc)".into(),
            );
        }
    }
    can(&mut v, &c.can);
    if !(c.can_output.slip_min_speed.is_finite() && c.can_output.slip_min_speed >= 0.0) {
        v.bad(
            "can_output.slip_min_speed",
            format!(
                "must be a speed ≥ 0 (m/s), got {}",
                c.can_output.slip_min_speed
            ),
        );
    }
    let slip = &c.pipeline.filter.slip;
    for (key, value) in [
        ("pipeline.filter.slip.lever_prior_m", slip.lever_prior_m),
        (
            "pipeline.filter.slip.compliance_prior_deg_per_mps2",
            slip.compliance_prior_deg_per_mps2,
        ),
        ("pipeline.filter.slip.model_sigma_mps", slip.model_sigma_mps),
        (
            "pipeline.filter.slip.model_sigma_deg_per_g2",
            slip.model_sigma_deg_per_g2,
        ),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            v.bad(key, format!("must be a 1-sigma ≥ 0, got {value}"));
        }
    }

    let pitch = &c.pipeline.filter.pitch;
    if !(pitch.compliance_deg_per_mps2.is_finite() && pitch.compliance_deg_per_mps2.abs() <= 2.0) {
        v.bad(
            "pipeline.filter.pitch.compliance_deg_per_mps2",
            format!(
                "must be a pitch gradient within ±2 degrees per m/s² (a car's is −0.1 … −0.4), got {}",
                pitch.compliance_deg_per_mps2
            ),
        );
    }
    if !(pitch.time_constant_s.is_finite() && (0.0..=10.0).contains(&pitch.time_constant_s)) {
        v.bad(
            "pipeline.filter.pitch.time_constant_s",
            format!(
                "must be a time constant of 0 … 10 s, got {}",
                pitch.time_constant_s
            ),
        );
    }

    if c.logging.filter.trim().is_empty() {
        v.bad(
            "logging.filter",
            "must not be empty (e.g. \"info\" or \"rinsw=debug,warn\")".into(),
        );
    }
    v.0
}

/// What the input mapping needs without the DBC; names against the DBC are checked when the
/// daemon builds its `ImuAssembler`.
fn can(v: &mut Checks, c: &CodecConfig) {
    for (group, axes) in [("gyro", &c.gyro), ("acc", &c.acc)] {
        for (axis, a) in [("x", &axes.x), ("y", &axes.y), ("z", &axes.z)] {
            let key = format!("can.{group}.{axis}");
            v.name(&format!("{key}.message"), &a.message);
            v.name(&format!("{key}.signal"), &a.signal);
            if !(a.scale.is_finite() && a.scale != 0.0) {
                v.bad(
                    &format!("{key}.scale"),
                    format!("must be a non-zero number, got {}", a.scale),
                );
            }
            if a.sign != 1 && a.sign != -1 {
                v.bad(
                    &format!("{key}.sign"),
                    format!("must be 1 or -1, got {}", a.sign),
                );
            }
        }
    }
    if let TimeSource::Signal {
        message,
        signal,
        scale,
    } = &c.time
    {
        v.name("can.time.message", message);
        v.name("can.time.signal", signal);
        v.positive("can.time.scale", *scale, "seconds per DBC unit");
    }
    v.positive("can.clock_reset_s", c.clock_reset_s, "seconds");
    v.positive("can.clock_reset_gap_s", c.clock_reset_gap_s, "seconds");
}

struct Checks(Vec<(String, String)>);

impl Checks {
    fn bad(&mut self, key: &str, msg: String) {
        self.0.push((key.to_string(), msg));
    }

    fn positive(&mut self, key: &str, x: f64, unit: &str) {
        if !(x.is_finite() && x > 0.0) {
            self.bad(key, format!("must be a positive number ({unit}), got {x}"));
        }
    }

    fn non_negative(&mut self, key: &str, x: f64) {
        if !(x.is_finite() && x >= 0.0) {
            self.bad(
                key,
                format!("must be a standard deviation (finite, ≥ 0), got {x}"),
            );
        }
    }

    fn thresholds(&mut self, key: &str, t: &Thresholds) {
        for (k, x) in [("vel", t.vel), ("ang", t.ang), ("lat", t.lat), ("up", t.up)] {
            if !(0.0..=1.0).contains(&x) {
                self.bad(
                    &format!("{key}.{k}"),
                    format!("must be a probability in [0, 1], got {x}"),
                );
            }
        }
    }

    fn name(&mut self, key: &str, name: &str) {
        if name.trim().is_empty() {
            self.bad(
                key,
                "must name a DBC message or signal, got an empty string".into(),
            );
        }
    }

    fn ifname(&mut self, key: &str, name: &str) {
        let msg = if name.is_empty() {
            "must name a CAN interface (e.g. \"can0\" or \"vcan0\"), got an empty string".into()
        } else if name.len() > IFNAME_MAX {
            format!(
                "'{name}' is {} bytes long; Linux interface names have at most {IFNAME_MAX}",
                name.len()
            )
        } else if name == "."
            || name == ".."
            || name.contains(['/', ':'])
            || name.contains(char::is_whitespace)
        {
            format!("'{name}' is not a valid interface name (no '/', ':', or whitespace)")
        } else {
            return;
        };
        self.bad(key, msg);
    }
}
