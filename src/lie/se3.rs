//! The rigid-motion group SE(3), represented by `nalgebra::Isometry3` (a unit quaternion and a translation).
//!
//! Overview: 6 degrees of freedom, acting on R³ as `p ↦ R·p + t`. The tangent vector is `ξ = (ω, v)`, rotation
//! first (\[Kang18\] Eq. (2.2.6)), with the 4×4 matrix `ξ^ = [[ω], v; 0, 0]`.

use core::fmt;

use nalgebra::{Isometry3, Matrix3, Matrix4, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};

use super::so3;
use crate::{c, Real};

/// Splits a tangent vector into its rotation and translation parts `(ω, v)`.
#[inline]
fn split<T: Real>(xi: &Vector6<T>) -> (Vector3<T>, Vector3<T>) {
    (xi.fixed_rows::<3>(0).into_owned(), xi.fixed_rows::<3>(3).into_owned())
}

/// Joins rotation and translation parts into a tangent vector `(ω, v)`.
#[inline]
fn join<T: Real>(omega: &Vector3<T>, v: &Vector3<T>) -> Vector6<T> {
    Vector6::new(omega.x, omega.y, omega.z, v.x, v.y, v.z)
}

/// Builds a 6×6 matrix from 3×3 blocks `[[a, b], [c, d]]`.
#[inline]
fn blocks<T: Real>(a: &Matrix3<T>, b: &Matrix3<T>, cc: &Matrix3<T>, d: &Matrix3<T>) -> Matrix6<T> {
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(a);
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(b);
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(cc);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(d);
    m
}

/// The 4×4 matrix `ξ^ = [[ω], v; 0, 0]` of a tangent vector (\[Kang18\] Eq. (2.2.6)).
pub fn hat<T: Real>(xi: &Vector6<T>) -> Matrix4<T> {
    let (omega, v) = split(xi);
    let mut m = Matrix4::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&so3::hat(&omega));
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&v);
    m
}

/// The inverse of [`hat`]. Only the skew part of the rotation block and the last column are read.
pub fn vee<T: Real>(m: &Matrix4<T>) -> Vector6<T> {
    let omega = so3::vee(&m.fixed_view::<3, 3>(0, 0).into_owned());
    let v = m.fixed_view::<3, 1>(0, 3).into_owned();
    join(&omega, &v)
}

/// The exponential map (\[Kang18\] Eq. (2.2.6)): `Exp(ω, v) = [Exp(ω), G(ω)·v; 0, 1]` with `G = J_l(ω)` the left
/// Jacobian of SO(3).
pub fn exp<T: Real>(xi: &Vector6<T>) -> Isometry3<T> {
    let (omega, v) = split(xi);
    let t = so3::left_jacobian(&omega) * v;
    Isometry3::from_parts(Translation3::from(t), so3::exp(&omega))
}

/// The logarithm (\[Kang18\] Eq. (2.2.7)): `Log[R, p; 0, 1] = (Log R, G⁻¹(Log R)·p)`.
pub fn log<T: Real>(pose: &Isometry3<T>) -> Vector6<T> {
    let omega = so3::log(&pose.rotation);
    let v = so3::left_jacobian_inv(&omega) * pose.translation.vector;
    join(&omega, &v)
}

/// The adjoint `Ad_T = [[R, 0], [[p]·R, R]]` for the tangent order `(ω, v)`: `T·Exp(ξ)·T⁻¹ = Exp(Ad_T·ξ)`
/// (\[Kang18\] Eq. (2.1.2)).
pub fn adjoint<T: Real>(pose: &Isometry3<T>) -> Matrix6<T> {
    let r = so3::adjoint(&pose.rotation);
    let pr = so3::hat(&pose.translation.vector) * r;
    blocks(&r, &Matrix3::zeros(), &pr, &r)
}

/// The coupling block `Q(ω, v)` of the SE(3) left Jacobian (\[Barfoot17\] Eq. (7.86b), with ρ = v and φ = ω).
fn q_block<T: Real>(omega: &Vector3<T>, v: &Vector3<T>) -> Matrix3<T> {
    let theta_sq = omega.norm_squared();
    let theta = theta_sq.sqrt();
    let (k2, k3, k4) = if theta < T::eps_quarter() {
        (
            c::<T>(1.0 / 6.0) - theta_sq / c(120.0),
            c::<T>(1.0 / 24.0) - theta_sq / c(720.0),
            c::<T>(1.0 / 120.0) - theta_sq / c(2520.0),
        )
    } else {
        let (s, co) = crate::trig::sin_cos(theta);
        let t4 = theta_sq * theta_sq;
        (
            (theta - s) / (theta_sq * theta),
            (theta_sq + c::<T>(2.0) * co - c(2.0)) / (c::<T>(2.0) * t4),
            (c::<T>(2.0) * theta - c::<T>(3.0) * s + theta * co) / (c::<T>(2.0) * t4 * theta),
        )
    };
    let w = so3::hat(omega);
    let p = so3::hat(v);
    let wp = w * p;
    let pw = p * w;
    let wpw = wp * w;
    p * c::<T>(0.5) + (wp + pw + wpw) * k2 + (w * wp + pw * w - wpw * c::<T>(3.0)) * k3 + (wpw * w + w * wpw) * k4
}

/// The left Jacobian `J_l(ξ) = [[J_l(ω), 0], [Q(ω, v), J_l(ω)]]`: `Exp(ξ + δ) ≈ Exp(J_l(ξ)·δ)·Exp(ξ)`
/// (\[Barfoot17\] Eq. (7.85), reordered for `(ω, v)`).
pub fn left_jacobian<T: Real>(xi: &Vector6<T>) -> Matrix6<T> {
    let (omega, v) = split(xi);
    let j = so3::left_jacobian(&omega);
    blocks(&j, &Matrix3::zeros(), &q_block(&omega, &v), &j)
}

/// The inverse `J_l⁻¹(ξ) = [[J⁻¹, 0], [−J⁻¹·Q·J⁻¹, J⁻¹]]` of [`left_jacobian`] (\[Barfoot17\] Eq. (7.95)).
pub fn left_jacobian_inv<T: Real>(xi: &Vector6<T>) -> Matrix6<T> {
    let (omega, v) = split(xi);
    let j_inv = so3::left_jacobian_inv(&omega);
    let lower = -(j_inv * q_block(&omega, &v) * j_inv);
    blocks(&j_inv, &Matrix3::zeros(), &lower, &j_inv)
}

/// The right Jacobian `J_r(ξ) = J_l(−ξ)`: `Exp(ξ + δ) ≈ Exp(ξ)·Exp(J_r(ξ)·δ)` (\[Sola18\] Eq. (179)).
pub fn right_jacobian<T: Real>(xi: &Vector6<T>) -> Matrix6<T> {
    left_jacobian(&-xi)
}

/// The inverse of [`right_jacobian`], `J_r⁻¹(ξ) = J_l⁻¹(−ξ)`.
pub fn right_jacobian_inv<T: Real>(xi: &Vector6<T>) -> Matrix6<T> {
    left_jacobian_inv(&-xi)
}

/// Why a 4×4 matrix is not a rigid motion ([`pose_from_matrix`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RigidityError {
    /// An entry is NaN or infinite.
    NonFinite,
    /// The last row is not `(0, 0, 0, 1)`.
    BottomRow,
    /// The rotation block is not orthonormal within the tolerance.
    NotOrthonormal,
    /// The rotation block is orthonormal but a reflection (`det = −1`).
    Reflection,
}

impl fmt::Display for RigidityError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            RigidityError::NonFinite => "an entry is not finite",
            RigidityError::BottomRow => "the last row is not (0, 0, 0, 1)",
            RigidityError::NotOrthonormal => "the rotation block is not orthonormal",
            RigidityError::Reflection => "the rotation block is a reflection (det = -1)",
        })
    }
}

/// Converts a 4×4 homogeneous matrix into a rigid motion, checking that it is one: finite, last row
/// `(0, 0, 0, 1)` (within the tolerance), rotation block orthonormal with `‖RᵀR − I‖_max ≤ tol` where
/// `tol = max(1e-6, 64·ε)`, and `det R = +1`. The rotation is then rounded to the nearest exact rotation.
pub fn pose_from_matrix<T: Real>(m: &Matrix4<T>) -> Result<Isometry3<T>, RigidityError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(RigidityError::NonFinite);
    }
    let tol = c::<T>(1e-6).max(c::<T>(64.0) * T::default_epsilon());
    let bottom = [T::zero(), T::zero(), T::zero(), T::one()];
    if (0..4).any(|j| (m[(3, j)] - bottom[j]).abs() > tol) {
        return Err(RigidityError::BottomRow);
    }
    let r: Matrix3<T> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let e = r.transpose() * r - Matrix3::identity();
    if e.iter().any(|v| v.abs() > tol) {
        return Err(RigidityError::NotOrthonormal);
    }
    if r.determinant() < T::zero() {
        return Err(RigidityError::Reflection);
    }
    // (Normalised: the matrix is orthonormal only to `tol`, and nalgebra's conversion does not normalise, so that a
    // pose written back from this quaternion and read again came back 10⁻¹⁰ rad away; found by the `vio_dataset`
    // fuzz target.)
    let q = UnitQuaternion::new_normalize(
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)).into_inner(),
    );
    let t = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    Ok(Isometry3::from_parts(Translation3::from(t), q))
}
