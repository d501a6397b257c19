//! The state-space model of \[Hol08\] Ch. 4: the 22-state layout (2.9), the discrete process model (4.20) with its
//! Jacobian (4.21), and the measurement models (4.22) with their Jacobians, derived from (4.22) (the printed
//! (4.23) swaps the bias columns and drops the sign of `∂y_c/∂b^e`; the tests check against finite differences).

use core::ops::Range;

use nalgebra::{Matrix2x3, Matrix3, Matrix4, SMatrix, SVector, Vector2, Vector3, Vector4};

use crate::calib::hol::quaternion::{self as hq, left, right, Quat};
use crate::Real;

/// Position `b^e` of the IMU in the earth frame, m.
pub const POS: Range<usize> = 0..3;
/// Velocity `ḃ^e`, m/s.
pub const VEL: Range<usize> = 3..6;
/// Acceleration `b̈^e`, m/s².
pub const ACC: Range<usize> = 6..9;
/// Orientation `q^{be}` (earth to body, `x^b = q ⊙ x^e ⊙ q^c`), scalar first.
pub const QUAT: Range<usize> = 9..13;
/// Angular velocity `ω^b_{eb}` in the body frame, rad/s.
pub const RATE: Range<usize> = 13..16;
/// Gyroscope bias `δ^b_ω`, rad/s.
pub const GYRO_BIAS: Range<usize> = 16..19;
/// Accelerometer bias `δ^b_a`, m/s².
pub const ACC_BIAS: Range<usize> = 19..22;
/// The state dimension: 22 (3+3+3+4+3+3+3, (2.9)).
pub const DIM: usize = 22;

/// The state vector.
pub type StateVector<T> = SVector<T, DIM>;
/// Its covariance.
pub type Covariance<T> = SMatrix<T, DIM, DIM>;

fn v3<T: Real>(x: &StateVector<T>, r: Range<usize>) -> Vector3<T> {
    Vector3::new(x[r.start], x[r.start + 1], x[r.start + 2])
}

/// `q^{be}` of a state.
pub fn quat<T: Real>(x: &StateVector<T>) -> Quat<T> {
    Vector4::new(x[QUAT.start], x[QUAT.start + 1], x[QUAT.start + 2], x[QUAT.start + 3])
}

/// `d exp(v)/dv` of (A.9) (4×3), the bracket of `F1`; its small-angle limit `[−vᵀ; I]` below `√ε`.
fn exp_jacobian<T: Real>(v: &Vector3<T>) -> SMatrix<T, 4, 3> {
    let n = v.norm();
    let mut j = SMatrix::<T, 4, 3>::zeros();
    if n < T::sqrt_eps() {
        j.row_mut(0).copy_from(&(-v.transpose()));
        j.fixed_view_mut::<3, 3>(1, 0).copy_from(&Matrix3::identity());
        return j;
    }
    let (s, c) = n.sin_cos();
    let u = v / n;
    j.row_mut(0).copy_from(&(-u.transpose() * s));
    let uu = u * u.transpose();
    j.fixed_view_mut::<3, 3>(1, 0).copy_from(&((Matrix3::identity() - uu) * (s / n) + uu * c));
    j
}

/// The process model (4.20) over `T` seconds.
pub fn predict<T: Real>(x: &StateVector<T>, dt: T) -> StateVector<T> {
    let half = crate::c::<T>(0.5);
    let mut out = *x;
    let (p, v, a) = (v3(x, POS), v3(x, VEL), v3(x, ACC));
    out.fixed_rows_mut::<3>(POS.start).copy_from(&(p + v * dt + a * (half * dt * dt))); // (4.20a)
    out.fixed_rows_mut::<3>(VEL.start).copy_from(&(v + a * dt)); // (4.20b)
    let w = v3(x, RATE);
    let q = hq::mul(&hq::exp(&(w * (-half * dt))), &quat(x)); // (4.20d)
    out.fixed_rows_mut::<4>(QUAT.start).copy_from(&q);
    out
}

/// The Jacobian `F` (4.21) of [`predict`], with the exact `F1 = ∂(exp(−T/2 ω) ⊙ q)/∂ω` (not the small-angle one).
pub fn transition<T: Real>(x: &StateVector<T>, dt: T) -> Covariance<T> {
    let half = crate::c::<T>(0.5);
    let mut f = Covariance::<T>::identity();
    let i3 = Matrix3::<T>::identity();
    f.fixed_view_mut::<3, 3>(POS.start, VEL.start).copy_from(&(i3 * dt));
    f.fixed_view_mut::<3, 3>(POS.start, ACC.start).copy_from(&(i3 * (half * dt * dt)));
    f.fixed_view_mut::<3, 3>(VEL.start, ACC.start).copy_from(&(i3 * dt));
    let w = v3(x, RATE);
    let v = w * (-half * dt);
    f.fixed_view_mut::<4, 4>(QUAT.start, QUAT.start).copy_from(&left(&hq::exp(&v)));
    let f1 = right(&quat(x)) * exp_jacobian(&v) * (-half * dt);
    f.fixed_view_mut::<4, 3>(QUAT.start, RATE.start).copy_from(&f1);
    f
}

/// `H2(v) = ∂(q ⊙ v ⊙ q^c)/∂q` (4×4): `(v ⊙ q^c)_R + (q ⊙ v)_L C`, `C = diag(1, −I3)`; its scalar row is zero.
pub fn h2<T: Real>(q: &Quat<T>, v: &Vector3<T>) -> Matrix4<T> {
    let pv = hq::pure(v);
    let c = Matrix4::from_diagonal(&Vector4::new(T::one(), -T::one(), -T::one(), -T::one()));
    right(&hq::mul(&pv, &hq::conj(q))) + left(&hq::mul(q, &pv)) * c
}

/// `R^{be} v` as `q ⊙ v ⊙ q^c` (equal to (B.1) for a unit `q`, and the map that [`h2`] differentiates off the unit
/// sphere too).
fn rotate<T: Real>(q: &Quat<T>, v: &Vector3<T>) -> Vector3<T> {
    hq::vector_part(&hq::mul(&hq::mul(q, &hq::pure(v)), &hq::conj(q)))
}

/// The inertial measurements (4.22a–b) `[y_a; y_ω]` predicted from a state, with gravity `g^e`.
pub fn inertial<T: Real>(x: &StateVector<T>, gravity: &Vector3<T>) -> SVector<T, 6> {
    let ya = rotate(&quat(x), &(v3(x, ACC) - gravity)) + v3(x, ACC_BIAS);
    let yw = v3(x, RATE) + v3(x, GYRO_BIAS);
    SVector::<T, 6>::new(ya.x, ya.y, ya.z, yw.x, yw.y, yw.z)
}

/// The Jacobian of [`inertial`] (6×22): accelerometer `[0 0 R^{be} H2(b̈ − g) 0 0 I]`, gyroscope
/// `[0 0 0 0 I I 0]` (the bias columns in the state's order).
pub fn inertial_jacobian<T: Real>(x: &StateVector<T>, gravity: &Vector3<T>) -> SMatrix<T, 6, DIM> {
    let q = quat(x);
    let mut h = SMatrix::<T, 6, DIM>::zeros();
    let i3 = Matrix3::<T>::identity();
    h.fixed_view_mut::<3, 3>(0, ACC.start).copy_from(&hq::rotation_matrix(&q));
    h.fixed_view_mut::<3, 4>(0, QUAT.start).copy_from(&h2(&q, &(v3(x, ACC) - gravity)).fixed_rows::<3>(1));
    h.fixed_view_mut::<3, 3>(0, ACC_BIAS.start).copy_from(&i3);
    h.fixed_view_mut::<3, 3>(3, RATE.start).copy_from(&i3);
    h.fixed_view_mut::<3, 3>(3, GYRO_BIAS.start).copy_from(&i3);
    h
}

/// The camera frame's point `p^c = R^{cb}(R^{be}(p^e − b^e) − c^b)` of a scene point.
pub fn point_in_camera<T: Real>(
    x: &StateVector<T>,
    cam_from_body: &Matrix3<T>,
    cam_in_body: &Vector3<T>,
    point_earth: &Vector3<T>,
) -> Vector3<T> {
    cam_from_body * (rotate(&quat(x), &(point_earth - v3(x, POS))) - cam_in_body)
}

/// The correspondence residual (4.22c) `[−I2  p_n] p^c` (zero for an exact correspondence) and its Jacobian (2×22):
/// `∂/∂b^e = −H1 R^{be}`, `∂/∂q = H1 H2(p^e − b^e)`, `H1 = [−I2  p_n] R^{cb}`.
pub fn correspondence<T: Real>(
    x: &StateVector<T>,
    cam_from_body: &Matrix3<T>,
    cam_in_body: &Vector3<T>,
    point_earth: &Vector3<T>,
    p_n: &Vector2<T>,
) -> (Vector2<T>, SMatrix<T, 2, DIM>, Matrix2x3<T>) {
    let m = Matrix2x3::new(-T::one(), T::zero(), p_n.x, T::zero(), -T::one(), p_n.y);
    let p_c = point_in_camera(x, cam_from_body, cam_in_body, point_earth);
    let h1 = m * cam_from_body;
    let q = quat(x);
    let mut h = SMatrix::<T, 2, DIM>::zeros();
    h.fixed_view_mut::<2, 3>(0, POS.start).copy_from(&(-h1 * hq::rotation_matrix(&q)));
    h.fixed_view_mut::<2, 4>(0, QUAT.start).copy_from(&(h1 * h2(&q, &(point_earth - v3(x, POS))).fixed_rows::<3>(1)));
    (m * p_c, h, h1)
}
