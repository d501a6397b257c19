//! The filter of Algorithm 2.1: time update (4.20)–(4.21), inertial update (4.22a–b), vision update (4.22c).

use nalgebra::{
    Isometry3, Matrix2, Matrix3, SMatrix, SVector, Translation3, UnitQuaternion, Vector2, Vector3, Vector4,
};

use super::model::{self, Covariance, StateVector, ACC, ACC_BIAS, DIM, GYRO_BIAS, POS, QUAT, RATE, VEL};
use super::{PoseEkfConfig, PoseEkfError};
use crate::calib::hol::quaternion::{self as hq, right};
use crate::imu::ImuSample;
use crate::Real;

/// One 2D/3D correspondence: a pixel and the scene point it shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence<T> {
    /// The measured pixel (distorted, as the camera gives it).
    pub pixel: Vector2<T>,
    /// The scene point in the earth frame, m.
    pub point_earth: Vector3<T>,
}

/// The starting state and its standard deviations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseStart<T: Real> {
    /// Time of the first IMU sample, ns.
    pub t_ns: i64,
    /// The IMU's orientation, body to earth (the crate's convention).
    pub world_from_body: UnitQuaternion<T>,
    /// Position of the IMU in the earth frame, m.
    pub pos_earth_m: Vector3<T>,
    /// Velocity, m/s.
    pub vel_earth_mps: Vector3<T>,
    /// Standard deviations: position (m), velocity (m/s), acceleration (m/s²), orientation (rad, per axis),
    /// angular velocity (rad/s), gyro bias (rad/s), accelerometer bias (m/s²).
    pub std: [T; 7],
}

/// What an inertial step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InertialReport<T> {
    /// The innovation `[y_a; y_ω] − ŷ`.
    pub innovation: SVector<T, 6>,
    /// Its normalised square `eᵀS⁻¹e` (χ², 6 dof when consistent).
    pub nis: T,
}

/// What a vision update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisionReport<T> {
    /// Correspondences used.
    pub used: usize,
    /// Rejected by the χ² gate.
    pub gated: usize,
    /// Rejected because the point is behind the camera or its pixel cannot be undistorted.
    pub unusable: usize,
    /// Sum of the used correspondences' NIS (χ², 2 per correspondence when consistent).
    pub nis_sum: T,
}

/// The filter (module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseEkf<T: Real> {
    config: PoseEkfConfig<T>,
    x: StateVector<T>,
    p: Covariance<T>,
    t_ns: i64,
    cam_from_body: Matrix3<T>,
}

/// The reference sample interval of Table 2.1's per-sample process deviations, s.
const TABLE_2_1_INTERVAL_S: f64 = 0.01;

impl<T: Real> PoseEkf<T> {
    /// A filter at `start`.
    pub fn new(config: PoseEkfConfig<T>, start: &PoseStart<T>) -> Result<Self, PoseEkfError> {
        config.validate().map_err(PoseEkfError::Config)?;
        let s = &start.std;
        let finite = start
            .pos_earth_m
            .iter()
            .chain(start.vel_earth_mps.iter())
            .chain(start.world_from_body.coords.iter())
            .chain(s.iter())
            .all(|v| v.is_finite());
        if !finite || s.iter().any(|v| *v < T::zero()) {
            return Err(PoseEkfError::NonFinite);
        }
        let mut x = StateVector::<T>::zeros();
        x.fixed_rows_mut::<3>(POS.start).copy_from(&start.pos_earth_m);
        x.fixed_rows_mut::<3>(VEL.start).copy_from(&start.vel_earth_mps);
        let q_be = hq::conj(&hq::from_unit(&start.world_from_body));
        x.fixed_rows_mut::<4>(QUAT.start).copy_from(&q_be);
        let mut p = Covariance::<T>::zeros();
        for (range, sd) in [(POS, s[0]), (VEL, s[1]), (ACC, s[2]), (RATE, s[4]), (GYRO_BIAS, s[5]), (ACC_BIAS, s[6])] {
            for i in range {
                p[(i, i)] = sd * sd;
            }
        }
        // Orientation: q = exp(½θ) ⊙ q̂ with θ ~ N(0, σ²I) gives dq = ½ q̂_R [0; θ].
        let j = right(&q_be).fixed_columns::<3>(1).into_owned() * crate::c::<T>(0.5);
        p.fixed_view_mut::<4, 4>(QUAT.start, QUAT.start).copy_from(&(j * j.transpose() * (s[3] * s[3])));
        let cam_from_body = config.imu_from_cam.rotation.to_rotation_matrix().into_inner().transpose();
        Ok(Self { config, x, p, t_ns: start.t_ns, cam_from_body })
    }

    /// The settings.
    pub fn config(&self) -> &PoseEkfConfig<T> {
        &self.config
    }

    /// The state vector in the layout of [`model`] (`q^{be}` at 9..13).
    pub fn state(&self) -> &StateVector<T> {
        &self.x
    }

    /// Its covariance.
    pub fn covariance(&self) -> &Covariance<T> {
        &self.p
    }

    /// The time of the estimate, ns.
    pub fn t_ns(&self) -> i64 {
        self.t_ns
    }

    /// The IMU's orientation, body to earth (the conjugate of the thesis's `q^{be}`).
    pub fn world_from_body(&self) -> UnitQuaternion<T> {
        hq::to_unit(&hq::conj(&model::quat(&self.x)))
    }

    /// The IMU's position in the earth frame, m.
    pub fn position(&self) -> Vector3<T> {
        self.x.fixed_rows::<3>(POS.start).into_owned()
    }

    /// The camera pose (4.15): `c^e = b^e + R^{eb} c^b`, `q^{ce} = q^{cb} ⊙ q^{be}`, as `world_from_cam`.
    pub fn world_from_cam(&self) -> Isometry3<T> {
        let world_from_body = self.world_from_body();
        let c_b = self.config.imu_from_cam.translation.vector;
        let c_e = self.position() + world_from_body * c_b;
        Isometry3::from_parts(Translation3::from(c_e), world_from_body * self.config.imu_from_cam.rotation)
    }

    /// The covariance of the orientation error as a rotation vector `θ` (`q^{be} = exp(½θ) ⊙ q̂^{be}`, earth frame).
    pub fn orientation_covariance(&self) -> Matrix3<T> {
        let q = model::quat(&self.x);
        // θ ≈ 2 (δq ⊙ q̂^c)_vec.
        let j = hq::right(&hq::conj(&q)).fixed_rows::<3>(1).into_owned() * crate::c::<T>(2.0);
        j * self.p.fixed_view::<4, 4>(QUAT.start, QUAT.start) * j.transpose()
    }

    /// The time update (4.20)–(4.21) alone to `t_ns`, with no inertial measurement: the model's random walks of
    /// the acceleration and the angular velocity carry the state (the thesis's comparison without the IMU, Fig. 2.7;
    /// a camera-only tracker). On an error nothing changes.
    pub fn predict(&mut self, t_ns: i64) -> Result<(), PoseEkfError> {
        let (x, p) = self.time_update(t_ns)?;
        self.x = x;
        self.p = p;
        self.t_ns = t_ns;
        Ok(())
    }

    /// The time update to `t_ns`, not applied. Table 2.1's deviations are per 0.01 s sample: variance ∝ dt.
    fn time_update(&self, t_ns: i64) -> Result<(StateVector<T>, Covariance<T>), PoseEkfError> {
        let dt: T = crate::imu::duration_s(self.t_ns, t_ns);
        if !(dt > T::zero() && dt <= self.config.max_dt_s) {
            return Err(PoseEkfError::TimeStep { dt_s: nalgebra::try_convert(dt).unwrap_or(f64::NAN) });
        }
        let c = &self.config;
        let f = model::transition(&self.x, dt);
        let x = model::predict(&self.x, dt);
        let mut p = f * self.p * f.transpose();
        let scale = dt / crate::c::<T>(TABLE_2_1_INTERVAL_S);
        for (range, sd) in [
            (ACC, c.acc_process_mps2),
            (RATE, c.rate_process_rps),
            (GYRO_BIAS, c.gyro_bias_process_rps),
            (ACC_BIAS, c.acc_bias_process_mps2),
        ] {
            for i in range {
                p[(i, i)] += sd * sd * scale;
            }
        }
        Ok((x, p))
    }

    /// Steps 2–3 of Algorithm 2.1 for one IMU sample: the time update to its time and the inertial measurement
    /// update. On an error nothing changes.
    pub fn step(&mut self, sample: &ImuSample<T>) -> Result<InertialReport<T>, PoseEkfError> {
        if !sample.gyr_body_rps.iter().chain(sample.acc_body_mps2.iter()).all(|v| v.is_finite()) {
            return Err(PoseEkfError::NonFinite);
        }
        let (mut x, mut p) = self.time_update(sample.t_ns)?;
        let c = &self.config;
        // Inertial update (4.22a–b).
        let y = SVector::<T, 6>::new(
            sample.acc_body_mps2.x,
            sample.acc_body_mps2.y,
            sample.acc_body_mps2.z,
            sample.gyr_body_rps.x,
            sample.gyr_body_rps.y,
            sample.gyr_body_rps.z,
        );
        let e = y - model::inertial(&x, &c.gravity_earth_mps2);
        let h = model::inertial_jacobian(&x, &c.gravity_earth_mps2);
        let (ra, rw) = (c.acc_noise_mps2 * c.acc_noise_mps2, c.gyro_noise_rps * c.gyro_noise_rps);
        let r = SMatrix::<T, 6, 6>::from_diagonal(&SVector::<T, 6>::new(ra, ra, ra, rw, rw, rw));
        let nis = update(&mut x, &mut p, &h, &e, &r)?;
        normalise(&mut x, &mut p);
        self.x = x;
        self.p = p;
        self.t_ns = sample.t_ns;
        Ok(InertialReport { innovation: e, nis })
    }

    /// Step 4c of Algorithm 2.1: the correspondences of an image taken at the time of the last [`PoseEkf::step`].
    /// Each is gated on its χ² and used in turn (independent noises). On an error nothing changes.
    pub fn update_vision(
        &mut self,
        t_ns: i64,
        correspondences: &[Correspondence<T>],
    ) -> Result<VisionReport<T>, PoseEkfError> {
        if t_ns != self.t_ns {
            return Err(PoseEkfError::NotSynchronised { filter_ns: self.t_ns, image_ns: t_ns });
        }
        if !correspondences.iter().all(|k| k.pixel.iter().chain(k.point_earth.iter()).all(|v| v.is_finite())) {
            return Err(PoseEkfError::NonFinite);
        }
        let c = &self.config;
        let (mut x, mut p) = (self.x, self.p);
        let mut report = VisionReport { used: 0, gated: 0, unusable: 0, nis_sum: T::zero() };
        let c_b = c.imu_from_cam.translation.vector;
        let sigma_n = c.feature_noise_px / c.camera.fx;
        for k in correspondences {
            let Some(p_n) = c.camera.undistort(&k.pixel) else {
                report.unusable += 1;
                continue;
            };
            let p_c = model::point_in_camera(&x, &self.cam_from_body, &c_b, &k.point_earth);
            if p_c.z <= T::zero() {
                report.unusable += 1;
                continue;
            }
            let (residual, h, h1) = model::correspondence(&x, &self.cam_from_body, &c_b, &k.point_earth, &p_n);
            // Noise of [−I2 p_n] p^c: the pixel's, scaled by the depth, and the scene point's.
            let r_be = hq::rotation_matrix(&model::quat(&x));
            let h3 = h1 * r_be;
            let r = Matrix2::identity() * (p_c.z * p_c.z * sigma_n * sigma_n)
                + h3 * h3.transpose() * (c.point_noise_m * c.point_noise_m);
            let e = -residual;
            let s = h * p * h.transpose() + r;
            let Some(s_inv) = s.try_inverse() else {
                report.unusable += 1;
                continue;
            };
            let nis = (e.transpose() * s_inv * e)[0];
            if c.gate_chi2.is_some_and(|g| nis > g || !nis.is_finite()) {
                report.gated += 1;
                continue;
            }
            update(&mut x, &mut p, &h, &e, &r)?;
            normalise(&mut x, &mut p);
            report.used += 1;
            report.nis_sum += nis;
        }
        self.x = x;
        self.p = p;
        Ok(report)
    }
}

/// The EKF update in Joseph form; returns the NIS. Refused (nothing written) if the result is not finite or a
/// variance is not positive.
fn update<T: Real, const M: usize>(
    x: &mut StateVector<T>,
    p: &mut Covariance<T>,
    h: &SMatrix<T, M, DIM>,
    e: &SVector<T, M>,
    r: &SMatrix<T, M, M>,
) -> Result<T, PoseEkfError> {
    let s = h * *p * h.transpose() + r;
    let s_inv = s.try_inverse().ok_or(PoseEkfError::Numerical)?;
    let k = *p * h.transpose() * s_inv;
    let i_kh = Covariance::<T>::identity() - k * h;
    let p_new = i_kh * *p * i_kh.transpose() + k * r * k.transpose();
    let p_new = (p_new + p_new.transpose()) * crate::c::<T>(0.5);
    let x_new = *x + k * e;
    let positive = (0..DIM).filter(|i| !QUAT.contains(i)).all(|i| p_new[(i, i)] > T::zero());
    if !(positive && x_new.iter().chain(p_new.iter()).all(|v| v.is_finite())) {
        return Err(PoseEkfError::Numerical);
    }
    *x = x_new;
    *p = p_new;
    Ok((e.transpose() * s_inv * e)[0])
}

/// Renormalises the quaternion and projects its covariance onto the tangent of the unit sphere:
/// `J = (I − q̂q̂ᵀ)/‖q‖` on the quaternion rows and columns.
fn normalise<T: Real>(x: &mut StateVector<T>, p: &mut Covariance<T>) {
    let q = model::quat(x);
    let n = q.norm();
    let u: Vector4<T> = q / n;
    let jq = (nalgebra::Matrix4::identity() - u * u.transpose()) / n;
    let mut j = Covariance::<T>::identity();
    j.fixed_view_mut::<4, 4>(QUAT.start, QUAT.start).copy_from(&jq);
    *p = j * *p * j.transpose();
    x.fixed_rows_mut::<4>(QUAT.start).copy_from(&u);
}
