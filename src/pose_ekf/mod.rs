//! The vision-inertial EKF of \[Hol08\] Ch. 2 and 4 against a known scene: 22 states (position, velocity and
//! acceleration of the IMU in the earth frame, `q^{be}`, angular velocity, gyro and accelerometer biases), the IMU
//! as a *measurement* (4.22a–b) at its rate, and 2D/3D correspondences of known scene points (a calibration target
//! or a scene model) through the zero-residual model `[−I2 p_n] p^c ≈ 0` (4.22c) when an image arrives, after the
//! inertial update of the same instant (Algorithm 2.1).
//!
//! The same shape as the crate's other estimators: [`PoseEkfConfig`] → [`PoseEkf`] (its state, exactly
//! restorable) → [`PoseEkf::step`] and [`PoseEkf::update_vision`] → reports. `no_std`, fixed size, f32 and f64.
//!
//! **Conventions.** The thesis's `q^{be}` rotates earth coordinates into the body (`x^b = q ⊙ x^e ⊙ q^c`); the
//! crate's `world_from_body` is its conjugate, converted at the boundary ([`PoseEkf::world_from_body`]). The earth
//! frame is the scene's, with gravity [`PoseEkfConfig::gravity_earth_mps2`] (ENU: `(0, 0, −g)`).
//!
//! **Choices the thesis leaves open** (digest §10), each stated where it is made: Table 2.1's process standard
//! deviations are per 100 Hz sample, so their densities are `σ/√0.01 s` and `Q` scales with the step; the
//! correspondence noise is `Z² σ_n² I2 + H1 R^{be} σ_3D² R^{eb} H1ᵀ` with `σ_n = σ_px/f_x`; the quaternion is
//! renormalised after each update and its covariance projected onto the unit sphere's tangent; correspondences
//! are gated one by one on their χ² (2 dof).

mod filter;
pub mod model;

pub use filter::{Correspondence, InertialReport, PoseEkf, PoseStart, VisionReport};

use nalgebra::{Isometry3, Vector3};

use crate::camera::PinholeRadTan;
use crate::{ConfigError, Real};

/// Settings of the filter; [`PoseEkfConfig::thesis`] is Table 2.1's tuning (standard deviations; `Q` and `R` are
/// their squares).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PoseEkfConfig<T: Real> {
    /// Gyroscope measurement noise, rad/s (Table 2.1: 0.01).
    pub gyro_noise_rps: T,
    /// Accelerometer measurement noise, m/s² (0.13).
    pub acc_noise_mps2: T,
    /// 2D feature measurement noise, px (0.1).
    pub feature_noise_px: T,
    /// 3D feature (scene point) noise, m (0.001).
    pub point_noise_m: T,
    /// Angular-velocity process noise per 100 Hz sample, rad/s (0.03).
    pub rate_process_rps: T,
    /// Acceleration process noise per sample, m/s² (0.1).
    pub acc_process_mps2: T,
    /// Gyro-bias process noise per sample, rad/s (0.5e-3).
    pub gyro_bias_process_rps: T,
    /// Accelerometer-bias process noise per sample, m/s² (0.5e-3).
    pub acc_bias_process_mps2: T,
    /// Gravity in the earth (scene) frame, m/s²; `(0, 0, −9.81)` for a z-up scene.
    pub gravity_earth_mps2: Vector3<T>,
    /// The camera's intrinsics and distortion (pixels are undistorted and normalised with them).
    pub camera: PinholeRadTan<T>,
    /// The camera in the IMU frame (`p_imu = T·p_cam`): rotation `R^{bc}` and lever arm `c^b`.
    pub imu_from_cam: Isometry3<T>,
    /// The χ² (2 dof) above which a correspondence is rejected; `None` keeps all. Default 13.82 (99.9 %).
    pub gate_chi2: Option<T>,
    /// The longest IMU interval accepted, s. Default 0.1.
    pub max_dt_s: T,
}

impl<T: Real> PoseEkfConfig<T> {
    /// Table 2.1 with a camera and its mounting.
    pub fn thesis(camera: PinholeRadTan<T>, imu_from_cam: Isometry3<T>) -> Self {
        let c = crate::c::<T>;
        Self {
            gyro_noise_rps: c(0.01),
            acc_noise_mps2: c(0.13),
            feature_noise_px: c(0.1),
            point_noise_m: c(0.001),
            rate_process_rps: c(0.03),
            acc_process_mps2: c(0.1),
            gyro_bias_process_rps: c(0.5e-3),
            acc_bias_process_mps2: c(0.5e-3),
            gravity_earth_mps2: Vector3::new(T::zero(), T::zero(), c(-9.81)),
            camera,
            imu_from_cam,
            gate_chi2: Some(c(13.82)),
            max_dt_s: c(0.1),
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = |v: T| v > T::zero() && v.is_finite();
        let bad = |field, requirement| Err(ConfigError { field, requirement });
        for (field, v) in [
            ("gyro_noise_rps", self.gyro_noise_rps),
            ("acc_noise_mps2", self.acc_noise_mps2),
            ("feature_noise_px", self.feature_noise_px),
            ("rate_process_rps", self.rate_process_rps),
            ("acc_process_mps2", self.acc_process_mps2),
            ("gyro_bias_process_rps", self.gyro_bias_process_rps),
            ("acc_bias_process_mps2", self.acc_bias_process_mps2),
            ("max_dt_s", self.max_dt_s),
        ] {
            if !positive(v) {
                return bad(field, "finite and > 0");
            }
        }
        if !(self.point_noise_m >= T::zero() && self.point_noise_m.is_finite()) {
            return bad("point_noise_m", "finite and >= 0");
        }
        if !self.gravity_earth_mps2.iter().all(|v| v.is_finite()) {
            return bad("gravity_earth_mps2", "finite");
        }
        if self.gate_chi2.is_some_and(|g| !positive(g)) {
            return bad("gate_chi2", "finite and > 0, or None");
        }
        let t = &self.imu_from_cam;
        if !t.translation.vector.iter().chain(t.rotation.coords.iter()).all(|v| v.is_finite()) {
            return bad("imu_from_cam", "finite");
        }
        self.camera.validate()
    }
}

/// Why a call was refused (the state is left exactly as it was).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PoseEkfError {
    /// A setting is out of range.
    Config(ConfigError),
    /// An input is NaN or infinite.
    NonFinite,
    /// The IMU time does not advance, or jumps more than `max_dt_s`.
    TimeStep {
        /// The interval, s.
        dt_s: f64,
    },
    /// A vision update not at the time of the last IMU step (the camera is triggered by the IMU clock).
    NotSynchronised {
        /// The filter's time, ns.
        filter_ns: i64,
        /// The image's, ns.
        image_ns: i64,
    },
    /// The covariance lost positive definiteness in an update.
    Numerical,
}

impl core::fmt::Display for PoseEkfError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Config(e) => write!(f, "{e}"),
            Self::NonFinite => f.write_str("an input is not finite"),
            Self::TimeStep { dt_s } => write!(f, "IMU interval {dt_s} s is not in (0, max_dt_s]"),
            Self::NotSynchronised { filter_ns, image_ns } => {
                write!(f, "image at {image_ns} ns, but the filter is at {filter_ns} ns (step the IMU to it first)")
            }
            Self::Numerical => f.write_str("the covariance lost positive definiteness"),
        }
    }
}

impl core::error::Error for PoseEkfError {}
