//! The rotation group SO(3), represented by Hamilton unit quaternions (`nalgebra::UnitQuaternion`).
//!
//! Overview: 3 degrees of freedom, 4 parameters (w, x, y, z), acting on R³. The tangent vector `φ ∈ R³` is a
//! rotation vector (axis × angle, rad). `exp` and `log` are the maps of \[Kang18\] Eqs. (2.2.4)–(2.2.5), computed on
//! the quaternion so that both stay accurate near the identity and near a half turn.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use crate::trig::sin_cos;
use crate::{c, Real};

/// The skew-symmetric matrix `[φ]` with `[φ]·x = φ × x` (\[Kang18\] Sec. 2.1, "skew operator").
#[inline]
pub fn hat<T: Real>(phi: &Vector3<T>) -> Matrix3<T> {
    Matrix3::new(T::zero(), -phi.z, phi.y, phi.z, T::zero(), -phi.x, -phi.y, phi.x, T::zero())
}

/// The inverse of [`hat`]: the vector of a skew-symmetric matrix. Only the skew part of `m` is read.
#[inline]
pub fn vee<T: Real>(m: &Matrix3<T>) -> Vector3<T> {
    let half = c::<T>(0.5);
    Vector3::new((m[(2, 1)] - m[(1, 2)]) * half, (m[(0, 2)] - m[(2, 0)]) * half, (m[(1, 0)] - m[(0, 1)]) * half)
}

/// The exponential map `Exp: R³ → SO(3)` (\[Kang18\] Eq. (2.2.4)), as the unit quaternion
/// `(cos(θ/2), sin(θ/2)·φ/θ)` with `θ = ‖φ‖`. Exact at `φ = 0`. Below [`Real::series_angle`] both parts come from
/// their Taylor series (truncation below rounding), which avoids the trigonometric calls.
#[inline]
pub fn exp<T: Real>(phi: &Vector3<T>) -> UnitQuaternion<T> {
    let theta_sq = phi.norm_squared();
    let (w, k) = if theta_sq < T::series_angle() * T::series_angle() {
        // x = (θ/2)²; cos(θ/2) = Σ (−x)ⁿ/(2n)!, sin(θ/2)/θ = ½·Σ (−x)ⁿ/(2n+1)!, through n = 5.
        let x = theta_sq * c(0.25);
        let cos = T::one()
            - x * (c::<T>(1.0 / 2.0)
                - x * (c::<T>(1.0 / 24.0)
                    - x * (c::<T>(1.0 / 720.0) - x * (c::<T>(1.0 / 40320.0) - x * c::<T>(1.0 / 3628800.0)))));
        let sinc = T::one()
            - x * (c::<T>(1.0 / 6.0)
                - x * (c::<T>(1.0 / 120.0)
                    - x * (c::<T>(1.0 / 5040.0) - x * (c::<T>(1.0 / 362880.0) - x * c::<T>(1.0 / 39916800.0)))));
        (cos, sinc * c(0.5))
    } else {
        let theta = theta_sq.sqrt();
        let (s, co) = sin_cos(theta * c(0.5));
        (co, s / theta)
    };
    UnitQuaternion::new_unchecked(Quaternion::new(w, phi.x * k, phi.y * k, phi.z * k))
}

/// The logarithm `Log: SO(3) → R³` (\[Kang18\] Eq. (2.2.5)), returning the rotation vector with angle in `[0, π]`.
///
/// Computed as `2·atan2(‖v‖, w)·v/‖v‖` on the quaternion with `w ≥ 0`, which is well conditioned everywhere. At
/// exactly a half turn (`w = 0`) the two antipodal answers `±π·axis` are equally valid; the one along the stored
/// vector part is returned.
#[inline]
pub fn log<T: Real>(q: &UnitQuaternion<T>) -> Vector3<T> {
    let q = q.quaternion();
    let (w, v) = if q.w < T::zero() { (-q.w, -q.imag()) } else { (q.w, q.imag()) };
    let n_sq = v.norm_squared();
    // 2·atan2(n, w)/n. For small r = n/w it is (2/w)·atan(r)/r = (2/w)·Σ (−r²)ⁱ/(2i+1) through i = 7, whose
    // truncation is below rounding for r = tan(θ/2) < series_angle/2.
    let r_max = T::series_angle() * c(0.5);
    let k = if n_sq < r_max * r_max * w * w {
        let r2 = n_sq / (w * w);
        let series = T::one()
            - r2 * (c::<T>(1.0 / 3.0)
                - r2 * (c::<T>(1.0 / 5.0)
                    - r2 * (c::<T>(1.0 / 7.0)
                        - r2 * (c::<T>(1.0 / 9.0)
                            - r2 * (c::<T>(1.0 / 11.0) - r2 * (c::<T>(1.0 / 13.0) - r2 * c::<T>(1.0 / 15.0)))))));
        c::<T>(2.0) / w * series
    } else {
        let n = n_sq.sqrt();
        c::<T>(2.0) * n.atan2(w) / n
    };
    v * k
}

/// The adjoint of SO(3), `Ad_R = R` (\[Kang18\] Eq. (4.3.24)): `R·Exp(φ)·Rᵀ = Exp(Ad_R·φ)`.
#[inline]
pub fn adjoint<T: Real>(world_from_body: &UnitQuaternion<T>) -> Matrix3<T> {
    world_from_body.to_rotation_matrix().into_inner()
}

/// Coefficients `((1 − cos θ)/θ², (θ − sin θ)/θ³)` of the left Jacobian, with series near 0.
#[inline]
fn jacobian_coefficients<T: Real>(theta_sq: T) -> (T, T) {
    if theta_sq < T::series_angle() * T::series_angle() {
        // Σ (−θ²)ⁿ/(2n+2)! and Σ (−θ²)ⁿ/(2n+3)! through n = 5 (truncation below rounding).
        let x = theta_sq;
        let a = c::<T>(1.0 / 2.0)
            - x * (c::<T>(1.0 / 24.0)
                - x * (c::<T>(1.0 / 720.0)
                    - x * (c::<T>(1.0 / 40320.0) - x * (c::<T>(1.0 / 3628800.0) - x * c::<T>(1.0 / 479001600.0)))));
        let b = c::<T>(1.0 / 6.0)
            - x * (c::<T>(1.0 / 120.0)
                - x * (c::<T>(1.0 / 5040.0)
                    - x * (c::<T>(1.0 / 362880.0) - x * (c::<T>(1.0 / 39916800.0) - x * c::<T>(1.0 / 6227020800.0)))));
        (a, b)
    } else {
        let theta = theta_sq.sqrt();
        let (s_half, c_half) = sin_cos(theta * c(0.5));
        // 1 − cos θ = 2 sin²(θ/2) has no cancellation.
        (c::<T>(2.0) * s_half * s_half / theta_sq, (theta - c::<T>(2.0) * s_half * c_half) / (theta_sq * theta))
    }
}

/// The left Jacobian `J_l(φ) = I + (1 − cos θ)/θ²·[φ] + (θ − sin θ)/θ³·[φ]²` (\[Kang18\] Eq. (4.3.53), the matrix
/// `Q(a)`; \[Sola18\] Eq. (146)). `Exp(φ + δ) ≈ Exp(J_l(φ)·δ)·Exp(φ)`.
#[inline]
pub fn left_jacobian<T: Real>(phi: &Vector3<T>) -> Matrix3<T> {
    let (a, b) = jacobian_coefficients(phi.norm_squared());
    let k = hat(phi);
    Matrix3::identity() + k * a + k * k * b
}

/// The inverse of the left Jacobian, `J_l⁻¹(φ) = I − ½[φ] + (1 − (θ/2)·cot(θ/2))/θ²·[φ]²` (\[Sola18\] Eq. (146);
/// \[Barfoot17\] Eq. (7.45)). Finite for `θ < 2π`.
#[inline]
pub fn left_jacobian_inv<T: Real>(phi: &Vector3<T>) -> Matrix3<T> {
    let theta_sq = phi.norm_squared();
    let e = if theta_sq < T::series_angle() * T::series_angle() {
        // The Bernoulli-number series 1/12 + θ²/720 + θ⁴/30240 + θ⁶/1209600 + θ⁸/47900160.
        let x = theta_sq;
        c::<T>(1.0 / 12.0)
            + x * (c::<T>(1.0 / 720.0)
                + x * (c::<T>(1.0 / 30240.0) + x * (c::<T>(1.0 / 1209600.0) + x * c::<T>(1.0 / 47900160.0))))
    } else {
        let theta = theta_sq.sqrt();
        let half = theta * c(0.5);
        let (s_half, c_half) = sin_cos(half);
        (T::one() - half * c_half / s_half) / theta_sq
    };
    let k = hat(phi);
    Matrix3::identity() - k * c::<T>(0.5) + k * k * e
}

/// The right Jacobian `J_r(φ) = J_l(−φ) = J_l(φ)ᵀ` (\[Sola18\] Eq. (143)). `Exp(φ + δ) ≈ Exp(φ)·Exp(J_r(φ)·δ)`.
#[inline]
pub fn right_jacobian<T: Real>(phi: &Vector3<T>) -> Matrix3<T> {
    left_jacobian(&-phi)
}

/// The inverse of the right Jacobian, `J_r⁻¹(φ) = J_l⁻¹(−φ)` (\[Sola18\] Eq. (144)).
#[inline]
pub fn right_jacobian_inv<T: Real>(phi: &Vector3<T>) -> Matrix3<T> {
    left_jacobian_inv(&-phi)
}

/// The rotation nearest to `m` in the Frobenius norm, i.e. the maximiser of `tr(Rᵀ·m)` over SO(3) (the orthogonal
/// Procrustes problem with the determinant fixed: `m = U·S·Vᵀ`, `R = U·diag(1, 1, ±1)·Vᵀ` with the sign on the
/// smallest singular value), and the singular values of `m`. `None` when the SVD does not converge or is not
/// finite.
pub fn nearest_rotation<T: Real>(m: &Matrix3<T>) -> Option<(Matrix3<T>, Vector3<T>)> {
    let svd = m.try_svd(true, true, T::default_epsilon(), 10_000)?;
    let (mut u, v_t, s) = (svd.u?, svd.v_t?, svd.singular_values);
    if !s.iter().chain(u.iter()).chain(v_t.iter()).all(|x| x.is_finite()) {
        return None;
    }
    if (u * v_t).determinant() < T::zero() {
        let i_min = (1..3).fold(0, |k, i| if s[i] < s[k] { i } else { k });
        u.column_mut(i_min).neg_mut();
    }
    Some((u * v_t, s))
}

/// The rotation taking the unit vector `from` onto the unit vector `to` about the axis `from × to`, with the
/// smallest angle. For antiparallel inputs a half turn about an axis orthogonal to `from` is returned.
/// Both inputs must be unit vectors.
pub fn rotation_between_unit<T: Real>(from: &Vector3<T>, to: &Vector3<T>) -> Vector3<T> {
    let cross = from.cross(to);
    let s = cross.norm();
    let cos = from.dot(to);
    if s > T::sqrt_eps() {
        cross * (s.atan2(cos) / s)
    } else if cos > T::zero() {
        // Nearly identical: the rotation vector is the cross product itself to first order.
        cross
    } else {
        // Antiparallel: any axis orthogonal to `from`.
        let helper = if from.x.abs() < c(0.9) { Vector3::x() } else { Vector3::y() };
        let axis = from.cross(&helper).normalize();
        axis * T::pi()
    }
}
