//! The quaternion algebra of \[Hol08\] App. A and B on plain 4-vectors `(q0, q1, q2, q3)`, scalar first, Hamilton
//! product (the crate's convention too): the left and right multiplication matrices (A.11), the exponential and
//! logarithm without the ½ (A.9)–(A.10), the rotation matrix (B.1) and the aerospace Euler angles (B.2).

use nalgebra::{Matrix3, Matrix4, Quaternion, UnitQuaternion, Vector3, Vector4};

use crate::Real;

/// A quaternion as `(q0, q1, q2, q3)`, scalar first.
pub type Quat<T> = Vector4<T>;

/// `p ⊙ q` (A.2): `(p0 q0 − p·q, p0 q + q0 p + p × q)`.
pub fn mul<T: Real>(p: &Quat<T>, q: &Quat<T>) -> Quat<T> {
    left(p) * q
}

/// `p_L` of (A.11): `p ⊙ q = p_L q`.
pub fn left<T: Real>(p: &Quat<T>) -> Matrix4<T> {
    let (p0, p1, p2, p3) = (p[0], p[1], p[2], p[3]);
    Matrix4::new(p0, -p1, -p2, -p3, p1, p0, -p3, p2, p2, p3, p0, -p1, p3, -p2, p1, p0)
}

/// `q_R` of (A.11): `p ⊙ q = q_R p`.
pub fn right<T: Real>(q: &Quat<T>) -> Matrix4<T> {
    let (q0, q1, q2, q3) = (q[0], q[1], q[2], q[3]);
    Matrix4::new(q0, -q1, -q2, -q3, q1, q0, q3, -q2, q2, -q3, q0, q1, q3, q2, -q1, q0)
}

/// The conjugate `q^c = (q0, −q)` (A.3).
pub fn conj<T: Real>(q: &Quat<T>) -> Quat<T> {
    Vector4::new(q[0], -q[1], -q[2], -q[3])
}

/// A vector as the pure quaternion `(0, v)`.
pub fn pure<T: Real>(v: &Vector3<T>) -> Quat<T> {
    Vector4::new(T::zero(), v.x, v.y, v.z)
}

/// The vector part of `q`.
pub fn vector_part<T: Real>(q: &Quat<T>) -> Vector3<T> {
    Vector3::new(q[1], q[2], q[3])
}

/// `exp v` of a pure quaternion (A.9), **without** a ½: `(cos ‖v‖, v/‖v‖ sin ‖v‖)`, `(1, 0)` at `v = 0`.
pub fn exp<T: Real>(v: &Vector3<T>) -> Quat<T> {
    let n = v.norm();
    if n < T::sqrt_eps() {
        // sin n / n = 1 − n²/6 + …, cos n = 1 − n²/2 + …: exact to rounding below √ε.
        let half = crate::c::<T>(0.5);
        return Vector4::new(T::one() - half * n * n, v.x, v.y, v.z);
    }
    let (s, co) = n.sin_cos();
    let k = s / n;
    Vector4::new(co, v.x * k, v.y * k, v.z * k)
}

/// `log q` of a unit quaternion (A.10): `q/‖q‖ · arccos q0` (a 3-vector); the sign with `q0 ≥ 0` is taken first,
/// so that `2‖log q‖ ∈ [0, π]` is the rotation angle.
pub fn log<T: Real>(q: &Quat<T>) -> Vector3<T> {
    let q = if q[0] < T::zero() { -q } else { *q };
    let v = vector_part(&q);
    let n = v.norm();
    if n < T::sqrt_eps() {
        return v;
    }
    // atan2 is accurate near q0 = 1 where arccos is not.
    v * (n.atan2(q[0]) / n)
}

/// `R(q)` of (B.1): `x^a = R x^b` for `q = q^{ab}`.
pub fn rotation_matrix<T: Real>(q: &Quat<T>) -> Matrix3<T> {
    let two = crate::c::<T>(2.0);
    let (q0, q1, q2, q3) = (q[0], q[1], q[2], q[3]);
    Matrix3::new(
        two * (q0 * q0 + q1 * q1) - T::one(),
        two * (q1 * q2 - q0 * q3),
        two * (q1 * q3 + q0 * q2),
        two * (q1 * q2 + q0 * q3),
        two * (q0 * q0 + q2 * q2) - T::one(),
        two * (q2 * q3 - q0 * q1),
        two * (q1 * q3 - q0 * q2),
        two * (q2 * q3 + q0 * q1),
        two * (q0 * q0 + q3 * q3) - T::one(),
    )
}

/// The aerospace Euler angles `(ψ, θ, φ)` (yaw, pitch, roll) of (B.2), for `R^{ab} = R^x_φ R^y_θ R^z_ψ` with the
/// passive elementary rotations; `atan2` for the full range.
pub fn euler_zyx<T: Real>(q: &Quat<T>) -> (T, T, T) {
    let two = crate::c::<T>(2.0);
    let (q0, q1, q2, q3) = (q[0], q[1], q[2], q[3]);
    let psi = (two * q1 * q2 - two * q0 * q3).atan2(two * q0 * q0 + two * q1 * q1 - T::one());
    let s = (two * q1 * q3 + two * q0 * q2).clamp(-T::one(), T::one());
    let theta = -s.asin();
    let phi = (two * q2 * q3 - two * q0 * q1).atan2(two * q0 * q0 + two * q3 * q3 - T::one());
    (psi, theta, phi)
}

/// The crate's unit quaternion of `q` (normalised).
pub fn to_unit<T: Real>(q: &Quat<T>) -> UnitQuaternion<T> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// `q` as `(q0, q1, q2, q3)`.
pub fn from_unit<T: Real>(q: &UnitQuaternion<T>) -> Quat<T> {
    Vector4::new(q.w, q.i, q.j, q.k)
}

/// The covariance of a rotation-vector error `δφ` (`q = q̂ ⊙ exp(½δφ)`) from a covariance of the unit quaternion
/// `q̂`: `δφ ≈ 2 (q̂^c ⊙ δq)_vec`.
pub fn rotation_vector_covariance<T: Real>(q: &Quat<T>, cov_q: &Matrix4<T>) -> Matrix3<T> {
    let j = left(&conj(q)).fixed_rows::<3>(1).into_owned() * crate::c::<T>(2.0);
    j * cov_q * j.transpose()
}

/// `Cov δq` of (5.32b) for `δq = exp(½θ)` with `θ ~ N(0, Σ_θ)`: the fourth moments of a Gaussian give
/// `Var ‖θ‖² = 2 tr(Σ_θ²)` and odd moments vanish, so `Cov δq ≈ diag(2 tr(Σ_θ²)/64, Σ_θ/4)`; `diag(6σ⁴/64, σ²/4·I)`
/// for `Σ_θ = σ² I` (5.34).
pub fn delta_quaternion_covariance<T: Real>(cov_theta: &Matrix3<T>) -> Matrix4<T> {
    let mut m = Matrix4::zeros();
    m[(0, 0)] = crate::c::<T>(2.0) * (cov_theta * cov_theta).trace() / crate::c::<T>(64.0);
    m.fixed_view_mut::<3, 3>(1, 1).copy_from(&(cov_theta * crate::c::<T>(0.25)));
    m
}
