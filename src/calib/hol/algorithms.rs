//! The calibration algorithms of \[Hol08\] Ch. 6 that need no filter: 6.1 (camera–IMU rotation from static poses
//! over a level target), 6.3 (a tracker against a reference: `A_t X = Z B_t` by Theorems 5.3 and 5.1) and 6.4 (an
//! IMU against a reference IMU: rotation by Theorem 5.2, lever arm by Theorem 5.1).

use nalgebra::{Isometry3, Matrix3, SMatrix, Translation3, UnitQuaternion, Vector3, Vector6};

use super::gls::{Gls, GlsSolution};
use super::quaternion;
use super::rotation::{
    rotation_axzb_by, rotation_from_vectors_by, AxzbRotation, QuaternionPair, VectorPair, VectorRotation,
    MAX_AXZB_PAIRS,
};
use super::HolError;
use crate::lie::so3;
use crate::Real;

/// The most pose pairs [`hand_eye`] takes (it keeps one sign per pair and no buffer of pairs).
pub const MAX_PAIRS: usize = MAX_AXZB_PAIRS;

/// Algorithm 6.1's estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticRotation<T: Real> {
    /// Theorem 5.2 on the gravity pairs: `q̂^{cb}` (camera from IMU) with its covariance (5.19).
    pub estimate: VectorRotation<T>,
    /// The same rotation as the crate's `imu_from_cam` (`p_imu = R·p_cam`).
    pub imu_from_cam: UnitQuaternion<T>,
    /// The covariance of its rotation-vector error (`imu_from_cam = R̂·Exp(δφ)`), rad².
    pub imu_from_cam_cov: Matrix3<T>,
}

/// Algorithm 6.1, steps 4–5: the camera–IMU rotation from `N ≥ 2` static poses over a level target.
///
/// `cam_from_target[t]` is `R^{ce}_t` from the camera calibration (the target's z axis up), `acc_imu[t]` the mean
/// accelerometer reading `y_{a,t}` at that pose (m/s², specific force: +g up at rest); gravity `g^e = (0, 0, −g)`.
/// `acc_cov` is the covariance of a reading, `cam_rotation_cov` that of the camera rotation (rotation vector,
/// left perturbation `R^{ce} = Exp(δφ)·R̂^{ce}`).
pub fn camera_imu_rotation_static<T: Real>(
    cam_from_target: &[UnitQuaternion<T>],
    acc_imu: &[Vector3<T>],
    gravity_mps2: T,
    acc_cov: &Matrix3<T>,
    cam_rotation_cov: &Matrix3<T>,
) -> Result<StaticRotation<T>, HolError> {
    if cam_from_target.len() != acc_imu.len() {
        return Err(HolError::LengthMismatch { a: cam_from_target.len(), b: acc_imu.len() });
    }
    let g_e = Vector3::new(T::zero(), T::zero(), -gravity_mps2);
    let estimate = rotation_from_vectors_by(cam_from_target.len(), |k| {
        let v_a = cam_from_target[k] * g_e;
        let s = so3::hat(&v_a);
        VectorPair { v_a, v_b: -acc_imu[k], cov_a: s * cam_rotation_cov * s.transpose(), cov_b: *acc_cov }
    })?;
    let q_bc = quaternion::conj(&estimate.q_ab);
    // imu_from_cam = q^{bc} = (q^{cb})^c; its right-perturbation covariance is that of q^{cb}'s left one, rotated.
    let cov_cb = quaternion::rotation_vector_covariance(&estimate.q_ab, &estimate.covariance);
    let r_cb = quaternion::rotation_matrix(&estimate.q_ab);
    Ok(StaticRotation {
        estimate,
        imu_from_cam: quaternion::to_unit(&q_bc),
        imu_from_cam_cov: r_cb * cov_cb * r_cb.transpose(),
    })
}

/// The noise of the poses of Algorithm 6.3: covariances of the rotation-vector error (right perturbation,
/// `q = q̂ ⊙ exp(½θ)`) and of the translation of each `A_t` and `B_t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseNoise<T> {
    /// `Σ_θ` of `A_t`, rad².
    pub rotation_a: Matrix3<T>,
    /// `Σ_θ` of `B_t`, rad².
    pub rotation_b: Matrix3<T>,
    /// Covariance of `A_t`'s translation.
    pub translation_a: Matrix3<T>,
    /// Covariance of `B_t`'s translation.
    pub translation_b: Matrix3<T>,
}

/// Algorithm 6.3's estimate of `A_t X = Y B_t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandEye<T: Real> {
    /// `X` (`T^{bc}` of the thesis).
    pub x: Isometry3<T>,
    /// `Y` (`T^{ad}`).
    pub y: Isometry3<T>,
    /// Theorem 5.3's rotations with their covariance (5.33) (`q^{ad}` = Y, `q^{bc}` = X).
    pub rotation: AxzbRotation<T>,
    /// Theorem 5.1 on (5.27): `[p_X; p_Y]` with `(HᵀΣ⁻¹H)⁻¹` (5.8).
    pub translation: GlsSolution<T, 6>,
    /// Covariance of `[p_X; p_Y]`: (5.8) with the given translation noise, or with `σ̂²` (5.11) without it.
    pub translation_cov: SMatrix<T, 6, 6>,
    /// Covariances of the rotation-vector errors of `X` and `Y` (right perturbation), rad².
    pub x_rotation_cov: Matrix3<T>,
    /// See `x_rotation_cov`.
    pub y_rotation_cov: Matrix3<T>,
}

/// Algorithm 6.3 (\[Hol08\] Sec. 6.2.1), in the convention of [`crate::calib::axyb`]: `A_t X = Y B_t` (the
/// thesis's `T^{ab}_t T^{bc} = T^{ad} T^{dc}_t`; for a robot and a tracker, `A_t = T^{rt}_t`, `B_t = T^{ec}_t`).
///
/// Rotations by Theorem 5.3 (the signs of the `B_t` quaternions aligned with Park and Martin's guess), then the
/// translations by Theorem 5.1 on (5.26): `p_{A_t} − R_Y p_{B_t} = [−R_{A_t}  I] [p_X; p_Y]`. The digest prints
/// (5.27) with `+R_{A_t}`; (5.26) gives the minus sign (and the tests recover `X` and `Y` with it). With `noise`
/// the covariances are (5.33) and (5.8) for it; without it, unit weights and the scale estimated by (5.11)
/// (translations) and (5.38) (rotations).
pub fn hand_eye<T: Real>(
    a: &[Isometry3<T>],
    b: &[Isometry3<T>],
    noise: Option<&PoseNoise<T>>,
) -> Result<HandEye<T>, HolError> {
    if a.len() != b.len() {
        return Err(HolError::LengthMismatch { a: a.len(), b: b.len() });
    }
    if a.len() > MAX_PAIRS {
        return Err(HolError::TooManyPairs { max: MAX_PAIRS, got: a.len() });
    }
    if a.len() < 3 {
        return Err(HolError::TooFewPairs { needed: 3, got: a.len() });
    }
    let finite = |p: &Isometry3<T>| p.translation.vector.iter().chain(p.rotation.coords.iter()).all(|v| v.is_finite());
    if !a.iter().chain(b).all(finite) {
        return Err(HolError::NonFinite);
    }
    let unit = Matrix3::identity() * crate::c::<T>(1e-6);
    let (cov_a, cov_b) = noise.map_or((unit, unit), |n| (n.rotation_a, n.rotation_b));
    let pair = |k: usize| QuaternionPair {
        q_ab: quaternion::from_unit(&a[k].rotation),
        q_dc: quaternion::from_unit(&b[k].rotation),
        cov_ab: cov_a,
        cov_dc: cov_b,
    };
    let guess = crate::calib::axyb::initial_guess(a, b)
        .ok()
        .map(|(rx, ry, _)| (quaternion::from_unit(&ry), quaternion::from_unit(&rx)));
    let mut flipped = [false; MAX_PAIRS];
    let mut rotation = rotation_axzb_by(a.len(), pair, &mut flipped, guess)?;
    let (ry, rx) = (quaternion::to_unit(&rotation.q_ad), quaternion::to_unit(&rotation.q_bc));
    let r_y = ry.to_rotation_matrix().into_inner();
    if noise.is_none() {
        // The unit weights stood for σ² = 1e-6 rad²: rescale (5.33) by the estimated σ̂² (5.38).
        rotation.covariance *= rotation.sigma2 / crate::c::<T>(1e-6);
    }
    let y_rotation_cov_right = quaternion::rotation_vector_covariance(
        &rotation.q_ad,
        &rotation.covariance.fixed_view::<4, 4>(0, 0).into_owned(),
    );
    // Rows of (5.26): y_t = p_{A_t} − R_Y p_{B_t} = [−R_{A_t}  I] [p_X; p_Y]. Their noise: the translations', and
    // (beyond the thesis, which leaves it out) the rotation noise of A_t through R_{A_t} p_X, with p_X from a
    // first pass; the error of R̂_Y, common to all rows, is propagated into the covariance afterwards.
    let rows = |p_x: Option<Vector3<T>>| -> Result<GlsSolution<T, 6>, HolError> {
        let mut gls = Gls::<T, 6>::new();
        for (ai, bi) in a.iter().zip(b) {
            let (h, y) = translation_row(ai, bi, &r_y);
            gls.add_block(&h, &y, &row_covariance(noise, ai, &r_y, p_x))?;
        }
        gls.solve()
    };
    let first = rows(None)?;
    let translation = match noise {
        Some(_) => rows(Some(first.x.fixed_rows::<3>(0).into_owned()))?,
        None => first,
    };
    let mut translation_cov =
        if noise.is_some() { translation.unit_covariance } else { translation.scaled_covariance() };
    if noise.is_some() {
        let p_x = translation.x.fixed_rows::<3>(0).into_owned();
        let mut j = SMatrix::<T, 6, 3>::zeros();
        for (ai, bi) in a.iter().zip(b) {
            let (h, _) = translation_row(ai, bi, &r_y);
            let cov = row_covariance(noise, ai, &r_y, Some(p_x));
            let w = cov.try_inverse().ok_or(HolError::CovarianceNotPositive)?;
            // ∂y_t/∂φ_Y for R_Y ← R̂_Y Exp(φ_Y): +R_Y S(p_B).
            j += translation.unit_covariance * h.transpose() * w * r_y * so3::hat(&bi.translation.vector);
        }
        translation_cov += j * y_rotation_cov_right * j.transpose();
    }
    let q_ad = rotation.q_ad;
    let q_bc = rotation.q_bc;
    let cov = rotation.covariance;
    let y_rotation_cov = quaternion::rotation_vector_covariance(&q_ad, &cov.fixed_view::<4, 4>(0, 0).into_owned());
    let x_rotation_cov = quaternion::rotation_vector_covariance(&q_bc, &cov.fixed_view::<4, 4>(4, 4).into_owned());
    let p: Vector6<T> = translation.x;
    Ok(HandEye {
        x: Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rx),
        y: Isometry3::from_parts(Translation3::new(p[3], p[4], p[5]), ry),
        rotation,
        translation,
        translation_cov,
        x_rotation_cov,
        y_rotation_cov,
    })
}

/// The row of (5.26) for a pair: `(H_t, y_t)`.
fn translation_row<T: Real>(a: &Isometry3<T>, b: &Isometry3<T>, r_y: &Matrix3<T>) -> (SMatrix<T, 3, 6>, Vector3<T>) {
    let mut h = SMatrix::<T, 3, 6>::zeros();
    h.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-a.rotation.to_rotation_matrix().into_inner()));
    h.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
    (h, a.translation.vector - r_y * b.translation.vector)
}

/// The noise covariance of a row of (5.26): unit without `noise`; else the translations' and, with `p_x`, the
/// rotation noise of `A_t` through `R_{A_t} Exp(θ) p_X`.
fn row_covariance<T: Real>(
    noise: Option<&PoseNoise<T>>,
    a: &Isometry3<T>,
    r_y: &Matrix3<T>,
    p_x: Option<Vector3<T>>,
) -> Matrix3<T> {
    let Some(n) = noise else { return Matrix3::identity() };
    let mut cov = n.translation_a + r_y * n.translation_b * r_y.transpose();
    if let Some(p_x) = p_x {
        let j = a.rotation.to_rotation_matrix().into_inner() * so3::hat(&p_x);
        cov += j * n.rotation_a * j.transpose();
    }
    cov
}

/// One synchronised sample of two rigidly joined IMUs (Algorithm 6.4): the sensor's `b` and the reference's `t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuPairSample<T> {
    /// Time, s.
    pub t_s: T,
    /// `y_ω`: the sensor's gyro, rad/s.
    pub gyr_b: Vector3<T>,
    /// `y_a`: the sensor's accelerometer, m/s².
    pub acc_b: Vector3<T>,
    /// `z_ω`: the reference's gyro, rad/s.
    pub gyr_t: Vector3<T>,
    /// `z_a`: the reference's accelerometer, m/s².
    pub acc_t: Vector3<T>,
}

/// Algorithm 6.4's estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuToImu<T: Real> {
    /// Theorem 5.2 on the angular velocities: `q̂^{bt}` (sensor from reference) with its covariance (5.19).
    pub rotation: VectorRotation<T>,
    /// The lever arm `b^t` (the sensor's origin in the reference frame, m) by Theorem 5.1 with its covariance (5.8).
    pub lever_arm: GlsSolution<T, 3>,
}

/// Algorithm 6.4: the rotation and the lever arm between an IMU and a reference IMU on the same rigid body, from
/// `N ≥ 3` samples with rotation about all axes. The lever arm solves `y_a − R^{bt} z_a = R^{bt}[S(ω̇^t) + S(ω^t)²]
/// b^t` ((5.3) with the accelerometer difference; the thesis's step 3 says Theorem 5.2, but the relation is linear
/// and Theorem 5.1 is what applies), `ω̇^t` by central differences of `z_ω`. `gyr_cov` and `acc_cov` are the
/// per-sample noise covariances of either IMU.
pub fn imu_to_imu<T: Real>(
    samples: &[ImuPairSample<T>],
    gyr_cov: &Matrix3<T>,
    acc_cov: &Matrix3<T>,
) -> Result<ImuToImu<T>, HolError> {
    let n = samples.len();
    if n < 3 {
        return Err(HolError::TooFewPairs { needed: 3, got: n });
    }
    let rotation = rotation_from_vectors_by(n, |k| VectorPair {
        v_a: samples[k].gyr_b,
        v_b: samples[k].gyr_t,
        cov_a: *gyr_cov,
        cov_b: *gyr_cov,
    })?;
    let r_bt = quaternion::rotation_matrix(&rotation.q_ab);
    let mut gls = Gls::<T, 3>::new();
    for k in 1..n - 1 {
        let (prev, s, next) = (&samples[k - 1], &samples[k], &samples[k + 1]);
        let dt = next.t_s - prev.t_s;
        if dt <= T::zero() || !dt.is_finite() {
            return Err(HolError::TimeNotIncreasing { index: k + 1 });
        }
        let w_dot = (next.gyr_t - prev.gyr_t) / dt;
        let w = so3::hat(&s.gyr_t);
        let h = r_bt * (so3::hat(&w_dot) + w * w);
        let y = s.acc_b - r_bt * s.acc_t;
        gls.add_block(&h, &y, &(acc_cov + r_bt * acc_cov * r_bt.transpose()))?;
    }
    Ok(ImuToImu { rotation, lever_arm: gls.solve()? })
}
