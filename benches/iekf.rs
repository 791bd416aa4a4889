//! Right-IEKF step costs. Targets: propagate + lat/up update ≤ 2 µs median for the paper's
//! filter (#2, 1.87 µs with 15 error states then; 1.57 µs on a quiet machine), ≤ 3 µs with the
//! extra states of #14 (the mounting's three and the slip model's two: 2.09 µs). `held` runs the
//! same 20-state filter with the mounting held (prior 0), so the difference is what estimating
//! the mounting costs in the update.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use rinsw::nav::iekf::{Cov, FilterConfig, Iekf, ImuInput, NavState};
use rinsw::nav::imu::MotionFlags;
use rinsw::nav::lie::{Se23, So3};
use std::hint::black_box;

fn filter() -> Iekf {
    filter_with(FilterConfig::default())
}

fn filter_with(cfg: FilterConfig) -> Iekf {
    let x = NavState {
        chi: Se23::new(
            So3::exp(&Vector3::new(0.02, -0.01, 1.1)),
            Vector3::new(10.0, 2.0, 0.1),
            Vector3::new(350.0, -120.0, 4.0),
        ),
        gyro_bias: Vector3::new(1e-3, -2e-3, 5e-4),
        acc_bias: Vector3::new(0.02, -0.01, 0.03),
        mount: nalgebra::Rotation3::identity(),
        slip: Default::default(),
    };
    Iekf::new(x, Cov::identity() * 1e-3, cfg)
}

fn bench(c: &mut Criterion) {
    let u = ImuInput {
        gyro: Vector3::new(0.01, -0.02, 0.15),
        acc: Vector3::new(0.5, 0.3, 9.81),
    };
    let moving = MotionFlags {
        vel: false,
        ang: false,
        lat: true,
        up: true,
    };
    let stopped = MotionFlags {
        vel: true,
        ang: true,
        lat: true,
        up: true,
    };

    let mut f = filter();
    c.bench_function("iekf/propagate", |b| {
        b.iter(|| f.propagate(black_box(&u), black_box(0.01), black_box(MotionFlags::NONE)))
    });
    let mut f = filter();
    c.bench_function("iekf/propagate+lat_up_update", |b| {
        b.iter(|| {
            f.propagate(black_box(&u), black_box(0.01), black_box(moving));
            f.update(black_box(&u), black_box(moving))
        })
    });
    let mut held = FilterConfig::default();
    held.mounting.prior_deg = 0.0;
    let mut f = filter_with(held);
    c.bench_function("iekf/propagate+lat_up_update (mounting held)", |b| {
        b.iter(|| {
            f.propagate(black_box(&u), black_box(0.01), black_box(moving));
            f.update(black_box(&u), black_box(moving))
        })
    });
    let mut f = filter();
    c.bench_function("iekf/zupt_update(vel+ang, 9 rows)", |b| {
        b.iter(|| f.update(black_box(&u), black_box(stopped)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
