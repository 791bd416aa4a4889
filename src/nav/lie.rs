//! The Lie groups of the filter: SO(3) and SE_2(3) (paper Appendix A).
//!
//! Vocabulary of "A micro Lie theory" (Solà et al.): `hat`/`vee` between R^n and the algebra,
//! `exp`/`log`, `compose`, `inverse`, `adjoint`, and the left/right Jacobians. Every function
//! has a small-angle branch (a Taylor series below [`SMALL_ANGLE`]) and `So3::log` has a branch
//! near π, so nothing returns NaN at 0 or near a half turn.
//!
//! Note on Appendix A: the paper writes the SE_2(3) exponential as
//! `I + ξ^ + a (ξ^)² + b (ξ^)³` with `a = (1 − cos θ)/θ`; the correct coefficient is
//! `(1 − cos θ)/θ²` (with `b = (θ − sin θ)/θ³`), which is what [`Se23::exp`] computes in the
//! equivalent block form `[exp(φ), J_l(φ) ρ_v, J_l(φ) ρ_p]`.

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};

/// Below this angle (rad) the closed forms are replaced by their Taylor series.
pub const SMALL_ANGLE: f64 = 1e-6;

/// Skew-symmetric matrix `(x)_×`, so that `skew(a) * b = a × b`.
#[inline]
pub fn skew(x: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -x.z, x.y, x.z, 0.0, -x.x, -x.y, x.x, 0.0)
}

/// SO(3), rotation matrices (body → world in this crate).
pub struct So3;

impl So3 {
    /// `φ ↦ (φ)_×`.
    #[inline]
    pub fn hat(phi: &Vector3<f64>) -> Matrix3<f64> {
        skew(phi)
    }

    /// Inverse of [`So3::hat`] (reads the antisymmetric part).
    #[inline]
    pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
        Vector3::new(
            m[(2, 1)] - m[(1, 2)],
            m[(0, 2)] - m[(2, 0)],
            m[(1, 0)] - m[(0, 1)],
        ) * 0.5
    }

    /// Rodrigues' formula, `exp_SO(3)(φ)` of eq:prop1.
    pub fn exp(phi: &Vector3<f64>) -> Rotation3<f64> {
        let theta2 = phi.norm_squared();
        let k = skew(phi);
        let (a, b) = if theta2 < SMALL_ANGLE * SMALL_ANGLE {
            (1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0)
        } else {
            let theta = theta2.sqrt();
            (theta.sin() / theta, (1.0 - theta.cos()) / theta2)
        };
        Rotation3::from_matrix_unchecked(Matrix3::identity() + k * a + k * k * b)
    }

    /// Logarithm, the rotation vector of `r`, with |φ| ≤ π.
    pub fn log(r: &Rotation3<f64>) -> Vector3<f64> {
        let m = r.matrix();
        let cos_theta = ((m.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
        // θ from atan2(sin θ, cos θ): acos alone loses half the digits at small angles, where
        // the per-sample rotations of a 100 Hz IMU live.
        let w = Self::vee(m);
        let theta = w.norm().atan2(cos_theta);
        if theta < SMALL_ANGLE {
            // R ≈ I + φ×: the antisymmetric part is φ to first order.
            return w;
        }
        if std::f64::consts::PI - theta < 1e-3 {
            // Near π the antisymmetric part vanishes. The symmetric part is
            // cos θ I + (1 − cos θ) u uᵀ: read u from its largest diagonal entry, and its sign
            // from the antisymmetric part sin θ u.
            let sym = (m + m.transpose()) * 0.5 - Matrix3::identity() * cos_theta;
            let uut = sym / (1.0 - cos_theta);
            let i = (0..3)
                .max_by(|&a, &c| uut[(a, a)].total_cmp(&uut[(c, c)]))
                .unwrap_or(0);
            let u: Vector3<f64> = uut.column(i).into_owned().normalize();
            let sign = if Self::vee(m).dot(&u) < 0.0 {
                -1.0
            } else {
                1.0
            };
            return u * (theta * sign);
        }
        w * (theta / w.norm())
    }

    /// Left Jacobian `J_l(φ) = Σ (φ×)^k / (k+1)!`, so that `exp(φ + δ) ≈ exp(J_l δ) exp(φ)`.
    pub fn left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
        let theta2 = phi.norm_squared();
        let k = skew(phi);
        let (a, b) = if theta2 < SMALL_ANGLE * SMALL_ANGLE {
            (0.5 - theta2 / 24.0, 1.0 / 6.0 - theta2 / 120.0)
        } else {
            let theta = theta2.sqrt();
            (
                (1.0 - theta.cos()) / theta2,
                (theta - theta.sin()) / (theta2 * theta),
            )
        };
        Matrix3::identity() + k * a + k * k * b
    }

    /// Right Jacobian `J_r(φ) = J_l(−φ)`, so that `exp(φ + δ) ≈ exp(φ) exp(J_r δ)`.
    pub fn right_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
        Self::left_jacobian(&-phi)
    }

    /// Inverse of the left Jacobian (closed form, valid for |φ| < 2π).
    pub fn left_jacobian_inv(phi: &Vector3<f64>) -> Matrix3<f64> {
        let theta2 = phi.norm_squared();
        let k = skew(phi);
        let c = if theta2 < SMALL_ANGLE * SMALL_ANGLE {
            1.0 / 12.0 + theta2 / 720.0
        } else {
            let theta = theta2.sqrt();
            let half = 0.5 * theta;
            (1.0 - half * half.cos() / half.sin()) / theta2
        };
        Matrix3::identity() - k * 0.5 + k * k * c
    }

    /// Adjoint of SO(3): the rotation matrix itself.
    pub fn adjoint(r: &Rotation3<f64>) -> Matrix3<f64> {
        *r.matrix()
    }
}

/// An element χ of SE_2(3) (paper eq. bochi:eq): rotation R, velocity v and position p,
/// as the 5×5 matrix `[[R, v, p], [0, I₂]]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Se23 {
    pub rot: Rotation3<f64>,
    pub v: Vector3<f64>,
    pub p: Vector3<f64>,
}

/// Tangent vector ξ = (ξ_R, ξ_v, ξ_p) ∈ R⁹ of SE_2(3).
pub type Tangent9 = SVector<f64, 9>;
/// 9×9 matrices on the SE_2(3) tangent space.
pub type Matrix9 = SMatrix<f64, 9, 9>;

impl Se23 {
    pub fn identity() -> Self {
        Self {
            rot: Rotation3::identity(),
            v: Vector3::zeros(),
            p: Vector3::zeros(),
        }
    }

    pub fn new(rot: Rotation3<f64>, v: Vector3<f64>, p: Vector3<f64>) -> Self {
        Self { rot, v, p }
    }

    /// The 5×5 matrix of the group element.
    pub fn to_matrix(&self) -> SMatrix<f64, 5, 5> {
        let mut m = SMatrix::<f64, 5, 5>::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(self.rot.matrix());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.v);
        m.fixed_view_mut::<3, 1>(0, 4).copy_from(&self.p);
        m
    }

    /// `ξ ↦ ξ^`, the 5×5 element of the Lie algebra se_2(3) (Appendix A).
    pub fn hat(xi: &Tangent9) -> SMatrix<f64, 5, 5> {
        let mut m = SMatrix::<f64, 5, 5>::zeros();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&skew(&xi.fixed_rows::<3>(0).into()));
        m.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&xi.fixed_rows::<3>(3));
        m.fixed_view_mut::<3, 1>(0, 4)
            .copy_from(&xi.fixed_rows::<3>(6));
        m
    }

    /// Inverse of [`Se23::hat`].
    pub fn vee(m: &SMatrix<f64, 5, 5>) -> Tangent9 {
        let phi = So3::vee(&m.fixed_view::<3, 3>(0, 0).into_owned());
        let mut xi = Tangent9::zeros();
        xi.fixed_rows_mut::<3>(0).copy_from(&phi);
        xi.fixed_rows_mut::<3>(3)
            .copy_from(&m.fixed_view::<3, 1>(0, 3));
        xi.fixed_rows_mut::<3>(6)
            .copy_from(&m.fixed_view::<3, 1>(0, 4));
        xi
    }

    /// `exp_SE2(3)(ξ)` (Appendix A): `[exp(ξ_R), J_l(ξ_R) ξ_v, J_l(ξ_R) ξ_p]`.
    pub fn exp(xi: &Tangent9) -> Self {
        let phi: Vector3<f64> = xi.fixed_rows::<3>(0).into();
        let jl = So3::left_jacobian(&phi);
        Self {
            rot: So3::exp(&phi),
            v: jl * xi.fixed_rows::<3>(3),
            p: jl * xi.fixed_rows::<3>(6),
        }
    }

    /// Logarithm, inverse of [`Se23::exp`].
    pub fn log(&self) -> Tangent9 {
        let phi = So3::log(&self.rot);
        let jl_inv = So3::left_jacobian_inv(&phi);
        let mut xi = Tangent9::zeros();
        xi.fixed_rows_mut::<3>(0).copy_from(&phi);
        xi.fixed_rows_mut::<3>(3).copy_from(&(jl_inv * self.v));
        xi.fixed_rows_mut::<3>(6).copy_from(&(jl_inv * self.p));
        xi
    }

    /// Group product `self · other` (5×5 matrix product).
    pub fn compose(&self, other: &Se23) -> Se23 {
        Se23 {
            rot: self.rot * other.rot,
            v: self.rot * other.v + self.v,
            p: self.rot * other.p + self.p,
        }
    }

    pub fn inverse(&self) -> Se23 {
        let rt = self.rot.inverse();
        Se23 {
            rot: rt,
            v: -(rt * self.v),
            p: -(rt * self.p),
        }
    }

    /// Right plus `χ ⊕ ξ = χ exp(ξ)`.
    pub fn plus_right(&self, xi: &Tangent9) -> Se23 {
        self.compose(&Se23::exp(xi))
    }

    /// Left plus `ξ ⊕ χ = exp(ξ) χ`: the right-invariant error of the filter (Sec. IV-C).
    pub fn plus_left(&self, xi: &Tangent9) -> Se23 {
        Se23::exp(xi).compose(self)
    }

    /// Right minus `χ ⊖ χ̂ = log(χ̂⁻¹ χ)`, inverse of [`Se23::plus_right`]:
    /// `χ̂.plus_right(&χ.minus_right(χ̂)) = χ`.
    pub fn minus_right(&self, base: &Se23) -> Tangent9 {
        base.between(self).log()
    }

    /// Left minus `log(χ χ̂⁻¹)`, inverse of [`Se23::plus_left`]: the right-invariant error ξ
    /// of `χ = exp(ξ) χ̂` (Sec. IV-C), `χ̂.plus_left(&χ.minus_left(χ̂)) = χ`.
    pub fn minus_left(&self, base: &Se23) -> Tangent9 {
        self.compose(&base.inverse()).log()
    }

    /// `χ⁻¹ · other`: the motion from `self` to `other` in `self`'s frame.
    pub fn between(&self, other: &Se23) -> Se23 {
        self.inverse().compose(other)
    }

    /// Adjoint `Ad_χ`, so that `χ exp(ξ) χ⁻¹ = exp(Ad_χ ξ)`:
    /// `[[R, 0, 0], [(v)_× R, R, 0], [(p)_× R, 0, R]]`.
    pub fn adjoint(&self) -> Matrix9 {
        let r = self.rot.matrix();
        let mut ad = Matrix9::zeros();
        for k in 0..3 {
            ad.fixed_view_mut::<3, 3>(3 * k, 3 * k).copy_from(r);
        }
        ad.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(skew(&self.v) * r));
        ad.fixed_view_mut::<3, 3>(6, 0)
            .copy_from(&(skew(&self.p) * r));
        ad
    }

    /// Left Jacobian of SE_2(3): `exp(ξ + δ) ≈ exp(J_l(ξ) δ) exp(ξ)`.
    /// Block form `[[J, 0, 0], [Q(φ, ρ_v), J, 0], [Q(φ, ρ_p), 0, J]]` (Barfoot's Q for SE(3),
    /// applied to each translation-like block).
    pub fn left_jacobian(xi: &Tangent9) -> Matrix9 {
        let phi: Vector3<f64> = xi.fixed_rows::<3>(0).into();
        let jl = So3::left_jacobian(&phi);
        let mut j = Matrix9::zeros();
        for k in 0..3 {
            j.fixed_view_mut::<3, 3>(3 * k, 3 * k).copy_from(&jl);
        }
        j.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&barfoot_q(&phi, &xi.fixed_rows::<3>(3).into()));
        j.fixed_view_mut::<3, 3>(6, 0)
            .copy_from(&barfoot_q(&phi, &xi.fixed_rows::<3>(6).into()));
        j
    }

    /// Right Jacobian `J_r(ξ) = J_l(−ξ)`: `exp(ξ + δ) ≈ exp(ξ) exp(J_r(ξ) δ)`.
    pub fn right_jacobian(xi: &Tangent9) -> Matrix9 {
        Self::left_jacobian(&-xi)
    }

    /// Inverse of [`Se23::left_jacobian`], in closed form: the block lower-triangular
    /// `[[J⁻¹, 0, 0], [−J⁻¹ Q_v J⁻¹, J⁻¹, 0], [−J⁻¹ Q_p J⁻¹, 0, J⁻¹]]` (|φ| < 2π).
    pub fn left_jacobian_inv(xi: &Tangent9) -> Matrix9 {
        let phi: Vector3<f64> = xi.fixed_rows::<3>(0).into();
        let jl_inv = So3::left_jacobian_inv(&phi);
        let mut j = Matrix9::zeros();
        for k in 0..3 {
            j.fixed_view_mut::<3, 3>(3 * k, 3 * k).copy_from(&jl_inv);
        }
        for k in [3, 6] {
            let q = barfoot_q(&phi, &xi.fixed_rows::<3>(k).into());
            j.fixed_view_mut::<3, 3>(k, 0)
                .copy_from(&(-jl_inv * q * jl_inv));
        }
        j
    }

    /// Inverse of [`Se23::right_jacobian`]: `J_r⁻¹(ξ) = J_l⁻¹(−ξ)`.
    pub fn right_jacobian_inv(xi: &Tangent9) -> Matrix9 {
        Self::left_jacobian_inv(&-xi)
    }
}

/// Barfoot's Q(φ, ρ) block of the SE(3) left Jacobian (Barfoot & Furgale 2014, eq. 102).
fn barfoot_q(phi: &Vector3<f64>, rho: &Vector3<f64>) -> Matrix3<f64> {
    let p = skew(phi);
    let r = skew(rho);
    let theta2 = phi.norm_squared();
    let (c1, c2, c3) = if theta2 < 1e-8 {
        // Series of the three coefficients to O(θ²).
        (
            1.0 / 6.0 - theta2 / 120.0,
            1.0 / 24.0 - theta2 / 720.0,
            1.0 / 120.0 - theta2 / 2520.0,
        )
    } else {
        let theta = theta2.sqrt();
        let (s, c) = theta.sin_cos();
        let t3 = theta2 * theta;
        let t4 = theta2 * theta2;
        let t5 = t4 * theta;
        (
            (theta - s) / t3,
            (theta2 + 2.0 * c - 2.0) / (2.0 * t4),
            (2.0 * theta - 3.0 * s + theta * c) / (2.0 * t5),
        )
    };
    let prp = p * r * p;
    r * 0.5
        + (p * r + r * p + prp) * c1
        + (p * p * r + r * p * p - prp * 3.0) * c2
        + (prp * p + p * prp) * c3
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn v3(a: f64, b: f64, c: f64) -> Vector3<f64> {
        Vector3::new(a, b, c)
    }

    fn xi_of(a: [f64; 9]) -> Tangent9 {
        Tangent9::from_column_slice(&a)
    }

    /// Finite-difference derivative of a map R^n → R^m at x.
    fn numeric_jacobian<const N: usize, const M: usize>(
        f: impl Fn(&SVector<f64, N>) -> SVector<f64, M>,
        x: &SVector<f64, N>,
    ) -> SMatrix<f64, M, N> {
        let h = 1e-6;
        let mut j = SMatrix::<f64, M, N>::zeros();
        for i in 0..N {
            let mut dx = SVector::<f64, N>::zeros();
            dx[i] = h;
            j.set_column(i, &((f(&(x + dx)) - f(&(x - dx))) / (2.0 * h)));
        }
        j
    }

    #[test]
    fn so3_exp_log_at_zero_and_tiny_angles() {
        for phi in [
            v3(0.0, 0.0, 0.0),
            v3(1e-12, -2e-12, 0.0),
            v3(3e-7, 1e-7, -2e-7),
        ] {
            let r = So3::exp(&phi);
            assert!(r.matrix().iter().all(|x| x.is_finite()));
            let back = So3::log(&r);
            assert!(back.iter().all(|x| x.is_finite()));
            assert_relative_eq!(back, phi, epsilon = 1e-15);
        }
    }

    #[test]
    fn so3_log_near_pi() {
        let axis = v3(0.3, -0.5, 0.8).normalize();
        for delta in [0.0, 1e-12, 1e-9, 1e-6, 1e-5, 1e-3] {
            let phi = axis * (std::f64::consts::PI - delta);
            let back = So3::log(&So3::exp(&phi));
            assert!(back.iter().all(|x| x.is_finite()), "NaN at π − {delta}");
            // At exactly π, φ and −φ are the same rotation.
            let err = (back - phi).norm().min((back + phi).norm());
            assert!(err < 1e-6, "π − {delta}: log error {err}");
            assert_relative_eq!(
                So3::exp(&back).matrix(),
                So3::exp(&phi).matrix(),
                epsilon = 1e-9
            );
        }
    }

    #[test]
    fn so3_jacobians_match_finite_differences() {
        for phi in [
            v3(0.0, 0.0, 0.0),
            v3(0.1, -0.2, 0.3),
            v3(1.0, 2.0, -0.5),
            v3(0.0, 0.0, 3.0),
        ] {
            let r0 = So3::exp(&phi);
            // exp(φ + δ) exp(φ)ᵀ = exp(J_l δ)
            let jl = numeric_jacobian::<3, 3>(
                |d| So3::log(&(So3::exp(&(phi + d)) * r0.inverse())),
                &Vector3::zeros(),
            );
            assert_relative_eq!(jl, So3::left_jacobian(&phi), epsilon = 1e-6);
            let jr = numeric_jacobian::<3, 3>(
                |d| So3::log(&(r0.inverse() * So3::exp(&(phi + d)))),
                &Vector3::zeros(),
            );
            assert_relative_eq!(jr, So3::right_jacobian(&phi), epsilon = 1e-6);
            assert_relative_eq!(
                So3::left_jacobian_inv(&phi) * So3::left_jacobian(&phi),
                Matrix3::identity(),
                epsilon = 1e-12
            );
        }
    }

    #[test]
    fn se23_paper_series_form_equals_block_form() {
        // Appendix A: exp(ξ) = I + ξ^ + a (ξ^)² + b (ξ^)³, with a = (1−cos θ)/θ², b = (θ−sin θ)/θ³.
        let xi = xi_of([0.4, -0.3, 0.9, 1.0, 2.0, -1.0, 5.0, -3.0, 0.5]);
        let theta = xi.fixed_rows::<3>(0).norm();
        let x = Se23::hat(&xi);
        let a = (1.0 - theta.cos()) / (theta * theta);
        let b = (theta - theta.sin()) / theta.powi(3);
        let series = SMatrix::<f64, 5, 5>::identity() + x + x * x * a + x * x * x * b;
        assert_relative_eq!(Se23::exp(&xi).to_matrix(), series, epsilon = 1e-12);
    }

    #[test]
    fn se23_adjoint_conjugates_exp() {
        let chi = Se23::exp(&xi_of([0.2, 0.1, -0.7, 3.0, -1.0, 0.2, 10.0, 20.0, -1.0]));
        let xi = xi_of([0.01, -0.02, 0.03, 0.1, 0.2, -0.1, 0.5, -0.4, 0.3]);
        let lhs = chi.compose(&Se23::exp(&xi)).compose(&chi.inverse());
        let rhs = Se23::exp(&(chi.adjoint() * xi));
        assert_relative_eq!(lhs.to_matrix(), rhs.to_matrix(), epsilon = 1e-10);
    }

    #[test]
    fn se23_jacobians_match_finite_differences() {
        for a in [
            [0.0; 9],
            [0.3, -0.2, 0.5, 1.0, -2.0, 0.3, 4.0, 1.0, -3.0],
            [0.0, 0.0, 2.5, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        ] {
            let xi = xi_of(a);
            let x0 = Se23::exp(&xi);
            let jl = numeric_jacobian::<9, 9>(
                |d| Se23::exp(&(xi + d)).compose(&x0.inverse()).log(),
                &Tangent9::zeros(),
            );
            assert_relative_eq!(jl, Se23::left_jacobian(&xi), epsilon = 1e-6);
            let jr = numeric_jacobian::<9, 9>(
                |d| x0.inverse().compose(&Se23::exp(&(xi + d))).log(),
                &Tangent9::zeros(),
            );
            assert_relative_eq!(jr, Se23::right_jacobian(&xi), epsilon = 1e-6);
        }
    }

    #[test]
    fn se23_small_angle_branch_is_continuous() {
        // Across the series/closed-form switch the Jacobian must not jump.
        let below = xi_of([0.5e-4, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let above = xi_of([2e-4, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_relative_eq!(
            Se23::left_jacobian(&below),
            Se23::left_jacobian(&above),
            epsilon = 1e-3
        );
        assert!(
            Se23::left_jacobian(&xi_of([0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]))
                .iter()
                .all(|x| x.is_finite())
        );
    }

    #[test]
    fn se23_jacobian_inverses_invert_at_zero_small_and_large_angles() {
        for a in [
            [0.0; 9],
            [1e-8, 0.0, -1e-8, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            [0.3, -0.2, 0.5, 1.0, -2.0, 0.3, 4.0, 1.0, -3.0],
            [0.0, 0.0, 3.0, 1.0, 0.0, -2.0, 0.0, 1.0, 5.0],
        ] {
            let xi = xi_of(a);
            let i9 = Matrix9::identity();
            assert_relative_eq!(
                Se23::left_jacobian_inv(&xi) * Se23::left_jacobian(&xi),
                i9,
                epsilon = 1e-10
            );
            assert_relative_eq!(
                Se23::right_jacobian(&xi) * Se23::right_jacobian_inv(&xi),
                i9,
                epsilon = 1e-10
            );
        }
    }

    proptest! {
        #[test]
        fn se23_minus_inverts_plus(
            a in proptest::array::uniform9(-3.0f64..3.0),
            b in proptest::array::uniform9(-1.0f64..1.0),
        ) {
            let base = Se23::exp(&xi_of(a));
            let xi = xi_of(b);
            let left = base.plus_left(&xi).minus_left(&base);
            let right = base.plus_right(&xi).minus_right(&base);
            prop_assert!((left - xi).norm() < 1e-9, "{} vs {}", left, xi);
            prop_assert!((right - xi).norm() < 1e-9, "{} vs {}", right, xi);
            let x = Se23::exp(&xi_of(b));
            let there = base.compose(&base.between(&x));
            prop_assert!((there.to_matrix() - x.to_matrix()).norm() < 1e-9);
        }

        #[test]
        fn se23_exp_log_round_trip(a in proptest::array::uniform9(-3.0f64..3.0)) {
            let mut xi = xi_of(a);
            // Keep |φ| < π, where log is the inverse of exp.
            let phi = xi.fixed_rows::<3>(0).norm();
            if phi > 3.0 {
                xi.fixed_rows_mut::<3>(0).scale_mut(3.0 / phi);
            }
            let back = Se23::exp(&xi).log();
            prop_assert!((back - xi).norm() < 1e-9, "{} vs {}", back, xi);
        }

        #[test]
        fn se23_log_exp_round_trip(a in proptest::array::uniform9(-3.0f64..3.0)) {
            let x = Se23::exp(&xi_of(a));
            let y = Se23::exp(&x.log());
            prop_assert!((x.to_matrix() - y.to_matrix()).norm() < 1e-9);
        }

        #[test]
        fn se23_inverse_composes_to_identity(a in proptest::array::uniform9(-3.0f64..3.0)) {
            let x = Se23::exp(&xi_of(a));
            let e = x.compose(&x.inverse());
            prop_assert!((e.to_matrix() - SMatrix::<f64, 5, 5>::identity()).norm() < 1e-12);
        }
    }
}
