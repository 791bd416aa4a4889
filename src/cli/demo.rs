//! `rinsw demo`: the simulated urban drive, offline and through CAN, then the handling drive.

use super::eval::{eval_cmd, EvalArgs};
use super::RunOptions;
use anyhow::{Context, Result};
use clap::Args;
use rinsw::dataset::{self, Sequence};
use rinsw::detector::DetectorKind;
use rinsw::eval;
use rinsw::replay::InitChoice;
use rinsw::report::{slip_cap_deg, SLIP_SCORED};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Length of the simulated drive, s.
    #[arg(long, default_value_t = 600.0)]
    pub duration: f64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder (the simulated drive, trajectories, plot).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Detector of the daemon run through CAN.
    #[arg(long, value_parser = crate::choice::<DetectorKind>(), default_value_t = DetectorKind::Lstm)]
    pub detector: DetectorKind,
}

/// The demo's car: an MTi-300-class IMU in a vehicle that vibrates like the NUANCE car
/// (measured from its VN-100 drives), mounted a little crooked: roll, pitch and yaw drawn
/// from `seed`, each up to [`DEMO_MOUNT_DEG`].
pub fn demo_imu(seed: u64) -> rinsw::sim::ImuModel {
    rinsw::sim::ImuModel {
        vibration: rinsw::sim::VibrationSpec::builtin(DEMO_CAR),
        mounting: rinsw::sim::drawn_mounting(seed, DEMO_MOUNT_DEG),
        ..rinsw::sim::ImuModel::clean(rinsw::sim::ImuErrors::mti300())
    }
}

/// The measured source whose vibration the demo's car has.
pub const DEMO_CAR: &str = "vn100";

/// Largest mounting error of the demo's IMU per axis, degrees.
pub const DEMO_MOUNT_DEG: f64 = 3.0;

/// "roll / pitch / yaw" of a mounting, degrees.
fn rpy_text(r: &nalgebra::Rotation3<f64>) -> String {
    let (roll, pitch, yaw) = r.euler_angles();
    format!(
        "{:.2} / {:.2} / {:.2} deg",
        roll.to_degrees(),
        pitch.to_degrees(),
        yaw.to_degrees()
    )
}

pub fn demo(a: DemoArgs) -> Result<()> {
    let scenario = rinsw::sim::urban_drive(a.duration, a.seed)?;
    let imu = demo_imu(a.seed);
    let drive = rinsw::sim::simulate_imu(&scenario, 100.0, &imu, a.seed)?;
    let seq_dir = a.out.join("sim_urban");
    let seq = drive.to_sequence("sim_urban");
    dataset::csv_format::write(&seq_dir, &seq)?;
    println!(
        "simulated a {:.0} s urban drive ({} samples, MTi-300-class IMU errors, the vibration of the {DEMO_CAR} car, IMU mounted off by {}) into {}",
        a.duration,
        seq.imu.len(),
        rpy_text(&imu.mounting),
        seq_dir.display()
    );
    // Offline: Table I for pure integration and RINS-W with the simulator's true profiles.
    eval_cmd(EvalArgs {
        sequences: vec![seq_dir],
        run: RunOptions {
            init: InitChoice::Stop,
            ..RunOptions::with_detector(DetectorKind::Oracle)
        },
        json: false,
        plots: Some(a.out.clone()),
        mount_imu: None,
        t_rel_frame: eval::TRelFrame::Vehicle,
    })?;
    println!("plot: {}", a.out.join("sim_urban.png").display());
    demo_through_can(&a, &drive, &seq)?;
    demo_handling(&a)
}

/// The slip feed where it matters: the handling drive (brush tyres, bends up to the friction
/// limit, a circle, a drift) with the oracle's profiles and with the daemon's detector.
fn demo_handling(a: &DemoArgs) -> Result<()> {
    let tyres = rinsw::sim::Tyres::drawn(a.seed);
    let scenario = rinsw::sim::handling_drive(tyres, a.seed)?;
    // Its own IMU mounting: another car, or the same IMU mounted again.
    let imu = demo_imu(a.seed ^ 0x4841_4e44);
    let drive = rinsw::sim::simulate_imu(&scenario, 100.0, &imu, a.seed)?;
    let seq_dir = a.out.join("sim_handling");
    let seq = drive.to_sequence("sim_handling");
    dataset::csv_format::write(&seq_dir, &seq)?;
    let peak = drive
        .truth
        .iter()
        .map(rinsw::sim::TruthState::body_velocity)
        .filter(|v| v.x > 1.0)
        .map(|v| v.y.atan2(v.x).to_degrees().abs())
        .fold(0.0, f64::max);
    println!(
        "simulated a {:.0} s handling drive (brush tyres mu {}, {:.1} /rad per load, IMU {:.2} m ahead of the rear axle; bends up to {:.0} % of mu g, a circle, a drift; |beta| up to {peak:.1} deg; IMU mounted off by {}) into {}",
        scenario.duration(),
        tyres.mu,
        tyres.stiffness_per_load,
        tyres.imu_ahead_of_rear_axle_m,
        100.0 * rinsw::sim::handling::BEND_GRIP[rinsw::sim::handling::BEND_GRIP.len() - 1],
        rpy_text(&imu.mounting),
        seq_dir.display()
    );
    for detector in [DetectorKind::Oracle, a.detector] {
        eval_cmd(EvalArgs {
            sequences: vec![seq_dir.clone()],
            run: RunOptions {
                init: InitChoice::Stop,
                ..RunOptions::with_detector(detector)
            },
            json: false,
            plots: None,
            mount_imu: None,
            t_rel_frame: eval::TRelFrame::Vehicle,
        })?;
    }
    Ok(())
}

/// The product path: the drive as IMU CAN frames (dbc/rinsw.dbc) through the daemon loop
/// (`rinsw run` from and to candump logs, default detector), the output frames decoded back
/// into a trajectory and scored. The daemon warm-starts from a state file holding the
/// vehicle's attitude and position at the start, as after a previous shutdown.
fn demo_through_can(a: &DemoArgs, drive: &rinsw::sim::SimDrive, seq: &Sequence) -> Result<()> {
    use rinsw::can::codec::config::CodecConfig;
    use rinsw::can::codec::imu_encoder::ImuEncoder;
    use rinsw::can::codec::nav::NavDecoder;
    use rinsw::can::log::{write_all, Iface, LogReader, Policy};
    use rinsw::daemon::{run, state};
    let db = rinsw::can::dbc::Database::builtin()?;
    let input = a.out.join("sim_urban_imu.log");
    let output = a.out.join("sim_urban_nav.log");
    let iface = Iface::new("can0").ok_or_else(|| anyhow::anyhow!("interface name"))?;
    let mut enc = ImuEncoder::new(&db, &CodecConfig::default())?;
    write_all(&input, &enc.log_records(&seq.imu, iface)?)
        .with_context(|| format!("writing {}", input.display()))?;
    // The default detector has never seen this drive (the simulated training drives use
    // other seeds); the gap to the oracle row above is the detector's, the CAN path adds
    // < 1 mm.
    let mut cfg = rinsw::config::Config::default();
    cfg.detector.kind = a.detector;
    cfg.daemon.state_file = a.out.join("state.json");
    let t0 = drive
        .truth
        .first()
        .ok_or_else(|| anyhow::anyhow!("empty simulation"))?;
    // The parking pose is known, the biases are not (σ 5e-3 rad/s, 0.05 m/s²): the filter
    // learns them at the stops.
    let init = rinsw::nav::init::InitConfig {
        sigma_gyro_bias_unknown: 5e-3,
        ..cfg.pipeline.init
    };
    let (x0, p0) =
        rinsw::nav::init::given_state(t0.rot, t0.v, t0.p, &init, &cfg.pipeline.filter, None);
    state::save_atomic(
        &cfg.daemon.state_file,
        &state::State::new(&x0, &p0, t0.t, state::unix_ms_now()),
    )?;
    let summary = run::run(
        &cfg,
        run::Endpoint::Log(input.clone()),
        run::Endpoint::Log(output.clone()),
        run::Pace::Fast,
    )?;
    let mut dec = NavDecoder::new(&db)?;
    let mut traj = Vec::new();
    let mut zv = Vec::new();
    let mut slips = Vec::new();
    let mut out = LogReader::open(&output, Policy::Strict)?;
    while let Some(r) = out.next_record()? {
        if let Some(rec) = dec.push(&r.frame) {
            zv.push((rec.t, rec.flags.vel));
            let slip = rec.slip_deg.map_or(f64::NAN, f64::to_radians);
            slips.push((rec.t, slip, rec.sigma_slip_deg.to_radians()));
            if rec.running {
                let (roll, pitch, yaw) = rec.roll_pitch_yaw();
                let q = nalgebra::UnitQuaternion::from_euler_angles(roll, pitch, yaw);
                traj.push(eval::TrajPoint {
                    t: r.t(),
                    p: rec.position,
                    q,
                });
            }
        }
    }
    println!(
        "through CAN: {} IMU frames -> {} samples -> {} navigation cycles ({} frames) on {}, detector {:?}, warm start {}",
        summary.gateway.frames_in,
        summary.gateway.samples,
        summary.gateway.outputs,
        summary.gateway.outputs * rinsw::can::codec::nav::NAV_FRAMES as u64,
        output.display(),
        cfg.detector.kind,
        summary.warm_start
    );
    match eval::evaluate(&traj, &seq.gt, eval::TRelFrame::Vehicle) {
        Some(m) => println!(
            "RINS-W via CAN (daemon loop, decoded output frames): m-ATE / aligned m-ATE / final = {:.1} / {:.1} / {:.1} m over {:.0} m",
            m.m_ate_m, m.aligned_m_ate_m, m.final_error_m, m.distance_m
        ),
        None => println!("RINS-W via CAN: no output to score"),
    }
    match eval::slip::score(&slips, &seq.gt, SLIP_SCORED.0, slip_cap_deg(seq)) {
        Some(s) => println!(
            "slip angle via CAN (NavSlip): RMSE {:.2} deg (always 0: {:.2}), correlation {:.2}, {:.1} % outside 3 sigma, NEES {:.2} over {} samples faster than {} m/s",
            s.rmse_deg,
            s.zero_rmse_deg,
            s.correlation,
            100.0 * s.outside_3_sigma,
            s.nees,
            s.n,
            SLIP_SCORED.0
        ),
        None => println!("slip angle via CAN: too few valid samples to score"),
    }
    // What the detector made of the drive's stops, from the flags on CAN.
    let truth_at = |t: f64| {
        let k = drive.truth.partition_point(|s| s.t < t - 1e-6);
        drive.truth.get(k).is_some_and(|s| s.flags.vel)
    };
    let times: Vec<f64> = zv.iter().map(|z| z.0).collect();
    let truth: Vec<bool> = times.iter().map(|&t| truth_at(t)).collect();
    let detected: Vec<bool> = zv.iter().map(|z| z.1).collect();
    let m = eval::stops::match_stops(&times, &truth, &detected, 1.0, 0.3);
    println!(
        "detector ({:?}) on the drive's {} stops of ≥ 1 s: {} found, {} missed",
        cfg.detector.kind,
        m.stops,
        m.found,
        m.missed()
    );
    println!(
        "detector ({:?}) while moving: {} false stops of ≥ 0.3 s, {:.1} s in all",
        cfg.detector.kind, m.false_stops, m.false_s
    );
    let gt: Vec<_> = seq.gt.iter().map(|g| g.p).collect();
    let pts: Vec<_> = traj.iter().map(|p| p.p).collect();
    let plot_path = a.out.join("sim_urban_can.png");
    eval::plot::plot_trajectories(
        &plot_path,
        "sim_urban through CAN",
        &gt,
        &[("RINS-W via CAN", &pts)],
    )?;
    println!("plot: {}", plot_path.display());
    Ok(())
}
