//! The update step (eq:gain–eq:upcov): the pseudo-measurements of the detected motion
//! profiles stacked into one H, the stop gate, and the one-off tilt and attitude updates of a
//! truth start.

use super::{
    reorthonormalise, ErrVec, Iekf, ImuInput, SlipModel, BA, BG, COMPLIANCE, DIM, LEVER, MOUNT,
    ROT, SLIP_BOUNDS, VEL,
};
use crate::nav::imu::{MotionFlags, GRAVITY};
use crate::nav::lie::{skew, So3};
use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};

impl Iekf {
    /// The update step (eq:gain–eq:upcov) with the pseudo-measurements of the detected
    /// profiles, stacked: y_vel (6 rows) or y_lat / y_up (1 row each, skipped when stopped),
    /// and y_ang (3 rows). `u` holds the IMU sample of this instant (ω^IMU, a^IMU).
    /// Returns the number of measurement rows used (0: no update).
    pub fn update(&mut self, u: &ImuInput, z: MotionFlags) -> usize {
        self.track_acc(u);
        let mut h = SMatrix::<f64, 9, DIM>::zeros();
        let mut r = SVector::<f64, 9>::zeros();
        let mut n = SVector::<f64, 9>::zeros();
        let m = self.stack_measurements(u, z, &mut h, &mut r, &mut n);
        // The column blocks of e that H touches (ROT, VEL, POS, BG, BA, MOUNT, and the slip
        // model's two): the products with H skip the others.
        let lat_up = !z.vel && (z.lat || z.up);
        let lat = !z.vel && z.lat;
        // y_up's pitch model reads the accelerometer: its bias enters.
        let up_force = !z.vel && z.up && self.cfg.pitch.compliance_deg_per_mps2 != 0.0;
        let blocks = [
            z.vel,
            z.vel || lat_up,
            false,
            z.ang || lat,
            z.vel || up_force,
            lat_up && self.cfg.mounting.estimated(),
            lat,
        ];
        match m {
            0 => {}
            1 => self.update_rows::<1>(&h, &r, &n, &blocks),
            2 => self.update_rows::<2>(&h, &r, &n, &blocks),
            3 => self.update_rows::<3>(&h, &r, &n, &blocks),
            4 => self.update_rows::<4>(&h, &r, &n, &blocks),
            5 => self.update_rows::<5>(&h, &r, &n, &blocks),
            6 => self.update_rows::<6>(&h, &r, &n, &blocks),
            9 => self.update_rows::<9>(&h, &r, &n, &blocks),
            _ => unreachable!("stack_measurements yields 0–6 or 9 rows"),
        }
        m
    }

    /// How plausible a stop is now: the forward speed e ᵀ v̂ (e the vehicle's forward axis,
    /// world frame) against its variance, (eᵀv̂)² / (eᵀ P_vv e + σ_gate²), one degree of
    /// freedom, to compare with `stop_gate_nis`; σ_gate is `stop_gate_sigma`. A car that the
    /// filter sees moving forward at several m/s, with a speed it is sure of, cannot be
    /// standing still a moment later. (Only the forward row: across the car, ξ_v also holds
    /// the heading's uncertainty times the speed, which says nothing about whether the car
    /// moves.) With σ_gate = 0.5 m/s and the default bound, no stop slower than
    /// 0.5 · √10.83 ≈ 1.65 m/s is ever refused; a filter unsure of its speed refuses less.
    pub fn stop_nis(&self) -> f64 {
        let e = self.x.vehicle_attitude() * Vector3::x();
        let speed = e.dot(&self.x.chi.v);
        let pv = self.p.fixed_view::<3, 3>(VEL, VEL);
        let s = (e.transpose() * pv * e)[0] + self.cfg.measurement.stop_gate_sigma.powi(2);
        speed * speed / s
    }

    /// A one-off update of the tilt: the IMU-frame vector `body` is `world` in the world
    /// frame, R body = world, each axis with σ `sigma`. Used by a truth start to level an IMU
    /// that starts moving ([`crate::nav::init::Levelling`]); the mounting follows through its
    /// correlation with the attitude.
    ///
    /// The vector's length says nothing about R: the two rows kept are the directions
    /// perpendicular to it. When `world` is not vertical (a start in a turn), a heading error
    /// also moves it, along n = e_z × world: that row gets the heading's variance added and
    /// no heading column, so the update never turns the heading, whose error would drift the
    /// position (and a truth velocity a few cm/s off would turn it by a degree).
    pub fn update_tilt(&mut self, body: &Vector3<f64>, world: &Vector3<f64>, sigma: f64) {
        let seen = self.x.chi.rot * body;
        let Some(u) = seen.try_normalize(1e-9) else {
            return;
        };
        let n = Vector3::z()
            .cross(&u)
            .try_normalize(1e-6)
            .unwrap_or_else(Vector3::x);
        let b = u.cross(&n);
        let mut dtheta = -skew(&seen); // ∂(R body)/∂ξ_R
        dtheta.column_mut(2).fill(0.0);
        let heading_var = self.p[(ROT + 2, ROT + 2)].max(0.0) * seen.xy().norm_squared();
        let innovation = world - seen;
        let mut h = SMatrix::<f64, 9, DIM>::zeros();
        let mut r = SVector::<f64, 9>::zeros();
        let mut noise = SVector::<f64, 9>::zeros();
        for (row, (dir, extra)) in [(n, heading_var), (b, 0.0)].into_iter().enumerate() {
            h.fixed_view_mut::<1, 3>(row, ROT)
                .copy_from(&(dir.transpose() * dtheta));
            r[row] = dir.dot(&innovation);
            noise[row] = sigma * sigma + extra;
        }
        self.update_rows::<2>(
            &h,
            &r,
            &noise,
            &[true, false, false, false, false, false, false],
        );
    }

    /// A one-off update: the vehicle's attitude (R R_cᵀ) about each given world axis is that
    /// of `truth`, with its σ (rad). Its world-frame error is ξ_R − R̂ δφ_c, so this ties the
    /// IMU's attitude to the mounting about those axes (a truth start: the truth is the
    /// vehicle's, the IMU's differs by the mounting).
    pub fn update_vehicle_attitude(
        &mut self,
        truth: &Rotation3<f64>,
        axes: &[(Vector3<f64>, f64)],
    ) {
        let e = So3::log(&(truth * self.x.vehicle_attitude().inverse()));
        let r_hat = *self.x.chi.rot.matrix();
        let mut h = SMatrix::<f64, 9, DIM>::zeros();
        let mut r = SVector::<f64, 9>::zeros();
        let mut noise = SVector::<f64, 9>::zeros();
        for (row, (axis, sigma)) in axes.iter().take(2).enumerate() {
            h.fixed_view_mut::<1, 3>(row, ROT)
                .copy_from(&axis.transpose());
            h.fixed_view_mut::<1, 3>(row, MOUNT)
                .copy_from(&(-axis.transpose() * r_hat));
            r[row] = axis.dot(&e);
            noise[row] = sigma * sigma;
        }
        let blocks = [true, false, false, false, false, true, false];
        match axes.len() {
            0 => {}
            1 => self.update_rows::<1>(&h, &r, &noise, &blocks),
            _ => self.update_rows::<2>(&h, &r, &noise, &blocks),
        }
    }

    /// Fill H, the innovation y − h(x̂) and the noise variances for the active profiles.
    pub(super) fn stack_measurements(
        &self,
        u: &ImuInput,
        z: MotionFlags,
        h: &mut SMatrix<f64, 9, DIM>,
        r: &mut SVector<f64, 9>,
        n: &mut SVector<f64, 9>,
    ) -> usize {
        let mn = &self.cfg.measurement;
        let lat_up_scale = self.lat_up_variance_scale();
        let rt = self.x.chi.rot.matrix().transpose();
        let v_body = rt * self.x.chi.v;
        let mut m = 0;
        if z.vel {
            // eq:y_vel: Rᵀv = 0 and b_a − Rᵀg = a^IMU.
            h.fixed_view_mut::<3, 3>(m, VEL).copy_from(&rt);
            r.fixed_rows_mut::<3>(m).copy_from(&-v_body);
            n.fixed_rows_mut::<3>(m).fill(mn.vel_v * mn.vel_v);
            m += 3;
            h.fixed_view_mut::<3, 3>(m, ROT)
                .copy_from(&(-rt * skew(&GRAVITY)));
            h.fixed_view_mut::<3, 3>(m, BA)
                .copy_from(&Matrix3::identity());
            let predicted = self.x.acc_bias - rt * GRAVITY;
            r.fixed_rows_mut::<3>(m).copy_from(&(u.acc - predicted));
            n.fixed_rows_mut::<3>(m).fill(mn.vel_a * mn.vel_a);
            m += 3;
        } else {
            // eq:y_lat, eq:y_up in the vehicle frame: rows 2 and 3 of v_c = R_c Rᵀ v. With
            // R_c = R̂_c exp(δφ_c), v_c ≈ R̂_c Rᵀ v̂ + R̂_c Rᵀ ξ_v − R̂_c (Rᵀv̂)× δφ_c (the ξ_R
            // terms cancel, as in the paper's H^VEL).
            let rc = *self.x.mount.matrix();
            let h_vel = rc * rt;
            let h_mount = -rc * skew(&v_body);
            let v_c = rc * v_body;
            let estimated = self.cfg.mounting.estimated();
            if z.lat {
                // y_lat against the slip model: v_c,y − ω_c,z (d + k v_c,x²) = 0, with
                // ω_c = R_c (ω − b_ω) ([`SlipConfig`]).
                let w_b = u.gyro - self.x.gyro_bias;
                let w_z = (rc * w_b).z;
                let SlipModel {
                    lever: d,
                    compliance: k,
                } = self.x.slip;
                let reach = d + k * v_c.x * v_c.x;
                // ∂(ω_z k v_x²)/∂v_x. Not used while the forward speed is uncertain: the model
                // is then a poor witness of it, and the product k v_x² is far from linear.
                let speed_known = self.p[(VEL, VEL)] + self.p[(VEL + 1, VEL + 1)] < 0.1;
                let dvx = if speed_known {
                    2.0 * k * w_z * v_c.x
                } else {
                    0.0
                };
                h.fixed_view_mut::<1, 3>(m, VEL)
                    .copy_from(&(h_vel.row(1) - h_vel.row(0) * dvx));
                if estimated {
                    let hm =
                        h_mount.row(1) - h_mount.row(0) * dvx + (rc * skew(&w_b)).row(2) * reach;
                    h.fixed_view_mut::<1, 3>(m, MOUNT).copy_from(&hm);
                }
                h.fixed_view_mut::<1, 3>(m, BG)
                    .copy_from(&(rc.row(2) * reach));
                h[(m, LEVER)] = -w_z;
                h[(m, COMPLIANCE)] = -w_z * v_c.x * v_c.x;
                r[m] = -(v_c.y - w_z * reach);
                n[m] = mn.lat * mn.lat * lat_up_scale * self.noise_scale.lat;
                m += 1;
            }
            if z.up {
                // y_up against the pitch model: v_c,z − θ v_c,x = 0 with θ = q f̄_x and
                // f̄_x = (R_c (ā − b_a))_x ([`PitchConfig`]), so f̄_x moves with the mounting
                // (−R̂_c (ā − b̂_a)× on δφ_c) and the accelerometer's bias (−R̂_c on b_a).
                let q = self.cfg.pitch.compliance_deg_per_mps2.to_radians();
                let theta = self.velocity_pitch();
                h.fixed_view_mut::<1, 3>(m, VEL)
                    .copy_from(&(h_vel.row(2) - h_vel.row(0) * theta));
                // ∂(θ v_c,x)/∂(δφ_c, b_a) through f̄_x; none before the first sample.
                let (d_mount, d_bias) = self.acc_low_pass.map_or(Default::default(), |a| {
                    let qv = q * v_c.x;
                    (
                        (-rc * skew(&(a - self.x.acc_bias))).row(0) * qv,
                        -rc.row(0) * qv,
                    )
                });
                if estimated {
                    h.fixed_view_mut::<1, 3>(m, MOUNT)
                        .copy_from(&(h_mount.row(2) - h_mount.row(0) * theta - d_mount));
                }
                h.fixed_view_mut::<1, 3>(m, BA).copy_from(&-d_bias);
                r[m] = -(v_c.z - theta * v_c.x);
                n[m] = mn.up * mn.up * lat_up_scale * self.noise_scale.up;
                m += 1;
            }
        }
        if z.ang {
            // eq:y_ang: b_ω = ω^IMU.
            h.fixed_view_mut::<3, 3>(m, BG)
                .copy_from(&Matrix3::identity());
            r.fixed_rows_mut::<3>(m)
                .copy_from(&(u.gyro - self.x.gyro_bias));
            n.fixed_rows_mut::<3>(m).fill(mn.ang * mn.ang);
            m += 3;
        }
        m
    }

    /// Kalman update with the first M stacked rows: gain (eq:gain), correction through the
    /// SE_2(3) exponential (eq:upstate), Joseph-form covariance (the stable form of eq:upcov).
    fn update_rows<const M: usize>(
        &mut self,
        h_all: &SMatrix<f64, 9, DIM>,
        r_all: &SVector<f64, 9>,
        n_all: &SVector<f64, 9>,
        blocks: &[bool; 7],
    ) {
        let h: SMatrix<f64, M, DIM> = h_all.fixed_rows::<M>(0).into_owned();
        let r: SVector<f64, M> = r_all.fixed_rows::<M>(0).into_owned();
        let n: SVector<f64, M> = n_all.fixed_rows::<M>(0).into_owned();

        // P Hᵀ (20×M) through the non-zero column blocks of H only: six blocks of three, then
        // the slip model's two.
        let (slip_on, three) = (blocks[6], &blocks[..6]);
        let mut pht = SMatrix::<f64, DIM, M>::zeros();
        for (b, _) in three.iter().enumerate().filter(|(_, on)| **on) {
            pht += self.p.fixed_columns::<3>(3 * b) * h.fixed_columns::<3>(3 * b).transpose();
        }
        if slip_on {
            pht += self.p.fixed_columns::<2>(LEVER) * h.fixed_columns::<2>(LEVER).transpose();
        }
        let mut s = SMatrix::<f64, M, M>::zeros();
        for (b, _) in three.iter().enumerate().filter(|(_, on)| **on) {
            s += h.fixed_columns::<3>(3 * b) * pht.fixed_rows::<3>(3 * b);
        }
        if slip_on {
            s += h.fixed_columns::<2>(LEVER) * pht.fixed_rows::<2>(LEVER);
        }
        for i in 0..M {
            s[(i, i)] += n[i];
        }
        let Some(chol) = s.cholesky() else {
            // S is a covariance plus a positive diagonal; failing here means P went bad.
            // Skip this update rather than corrupt the state.
            return;
        };
        let k = chol.solve(&pht.transpose()).transpose(); // 20×M, K = P Hᵀ S⁻¹
        let e = k * r;
        // ln N(r; 0, S) = −½ (rᵀ S⁻¹ r + ln det S + M ln 2π), with S = L Lᵀ.
        let l = chol.l_dirty();
        let whitened = l.solve_lower_triangular(&r).unwrap_or_else(SVector::zeros);
        let ln_det: f64 = (0..M).map(|i| 2.0 * l[(i, i)].ln()).sum();
        self.log_likelihood -=
            0.5 * (whitened.norm_squared() + ln_det + M as f64 * (2.0 * std::f64::consts::PI).ln());

        // Joseph form P⁺ = (I − KH) P (I − KH)ᵀ + K N Kᵀ, expanded with U = P Hᵀ and
        // S = H P Hᵀ + N to two rank-M products: P⁺ = P − K Uᵀ − (U − K S) Kᵀ. With the exact
        // gain U − K S is zero; what the computed gain leaves there is its rounding, which the
        // Joseph form corrects to first order (the short form P − K Uᵀ would not).
        let residual = pht - k * s;
        self.p -= k * pht.transpose() + residual * k.transpose();
        self.symmetrise();

        self.apply_correction(&e);
    }

    /// χ̂⁺ = exp(ξ⁺) χ̂, b̂⁺ = b̂ + e_b⁺ (eq:upstate), R̂_c⁺ = R̂_c exp(δφ_c⁺), then
    /// re-orthonormalise the rotations.
    fn apply_correction(&mut self, e: &ErrVec) {
        let mut x = self.x.retract(e);
        x.chi.rot = reorthonormalise(&x.chi.rot);
        x.mount = if self.cfg.mounting.estimated() {
            reorthonormalise(&x.mount)
        } else {
            self.x.mount
        };
        // Inside what a road vehicle can be: a lever arm of a car's length, a slip of a few
        // degrees per g. A wild correction (a divergence elsewhere) stops at the bound.
        x.slip.lever = x.slip.lever.clamp(-SLIP_BOUNDS[0], SLIP_BOUNDS[0]);
        x.slip.compliance = x.slip.compliance.clamp(-SLIP_BOUNDS[1], SLIP_BOUNDS[1]);
        self.x = x;
    }

    fn symmetrise(&mut self) {
        for i in 0..DIM {
            for j in i + 1..DIM {
                let m = 0.5 * (self.p[(i, j)] + self.p[(j, i)]);
                self.p[(i, j)] = m;
                self.p[(j, i)] = m;
            }
        }
    }
}
