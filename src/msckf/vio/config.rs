//! The estimator's settings, its start and its errors.

use core::fmt;

use super::super::filter::{InitialStd, IterationConfig, MsckfConfig, MsckfError};
use super::super::landmark::LandmarkParametrization;
use super::super::measurement::TriangulationConfig;
use super::super::propagation::ImuState;
use crate::camera::PinholeRadTan;
use crate::config::positive;
use crate::imu::ImuNoise;
use crate::msckf::filter::Input;
use crate::{c, ConfigError, Real};
use nalgebra::Isometry3;

/// The standstill detector and its zero-velocity update (beyond Shelley 2014; OpenVINS has the same). A frame is a
/// standstill when (1) the median displacement of the features seen in it and in the previous image is below
/// `disparity_sigmas`·σ_px (at least `min_features` such features), and (2) every gyro and accelerometer axis of
/// the IMU samples between the two images varies by no more than `imu_sigmas` times its white noise (at least
/// `min_imu_samples`). Then `v = 0` (σ `velocity_std_mps`) and the mean gyro reading as a bias measurement
/// (σ² = σ_g²/T + `rate_std_rps`²) are applied, gated at χ² 99.9%.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ZeroVelocityConfig<T> {
    /// Image threshold in pixel-noise standard deviations. Default 2.5: the median displacement of a still
    /// camera's features between two frames is 1.67σ (a Rayleigh median with σ√2 per axis).
    pub disparity_sigmas: T,
    /// IMU threshold: each axis's sample standard deviation in per-sample white-noise deviations
    /// (`density·√rate`). Default 2.
    pub imu_sigmas: T,
    /// Standard deviation of the zero-velocity measurement, m/s (the residual motion of a standstill). Default
    /// 0.005.
    pub velocity_std_mps: T,
    /// The residual angular rate of a standstill, rad/s. Default 0.005 (0.3°/s).
    pub rate_std_rps: T,
    /// Features seen in both images at least. Default 10.
    pub min_features: usize,
    /// IMU samples between the images at least. Default 4.
    pub min_imu_samples: usize,
}

impl<T: Real> Default for ZeroVelocityConfig<T> {
    fn default() -> Self {
        ZeroVelocityConfig {
            disparity_sigmas: c(2.5),
            imu_sigmas: c(2.0),
            velocity_std_mps: c(0.005),
            rate_std_rps: c(0.005),
            min_features: 10,
            min_imu_samples: 4,
        }
    }
}

/// Settings of the estimator: the filter's, the camera model and the window policy.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct VioConfig<T> {
    /// The filter: noise, gravity, calibration blocks, gate, triangulation, first-estimate Jacobians.
    pub msckf: MsckfConfig<T>,
    /// The camera's intrinsics and distortion.
    pub camera: PinholeRadTan<T>,
    /// Initial standard deviations. Default [`InitialStd::openvins_sim`].
    pub initial_std: InitialStd<T>,
    /// Clones kept in the window between images (at most `N − 1`): each image adds its clone, the update runs
    /// over the window and the new clone, and the oldest clone then leaves, as with OpenVINS's `max_clones`.
    /// Default 11.
    pub window: usize,
    /// Shortest track used in an update. Default 3.
    pub min_track_length: usize,
    /// The iterated update (`max_iterations = 1`: the plain EKF update). Default [`IterationConfig::default`]:
    /// it runs in the transients after a large initial error, where one linearisation can send the filter away,
    /// and almost never in steady state.
    pub iteration: IterationConfig<T>,
    /// Zero-velocity updates at detected standstills; `None` for none. Default on.
    pub zero_velocity: Option<ZeroVelocityConfig<T>>,
    /// Clones needed before the first update (the tracks lost until then wait for it), `2..=window + 1`. Default
    /// `None`: the full window (`window + 1`), or 5 when the IMU shape is estimated
    /// ([`MsckfConfig::estimate_imu_shape`]: from its σ₀ of 2% the clones drift apart within a window until the first
    /// tracks cannot be triangulated; over the 21 runs of `scripts/table_8_4.py` one never updated with the full
    /// window, none did from the fifth clone, where one lost accuracy instead, corridor seed 1, 1.67 m against
    /// 0.31 m with the true sensors). The full window makes the first update span the whole window's motion; on a slow
    /// start a few short low-parallax tracks against the initial covariance give weak, strongly nonlinear
    /// corrections (simulated `sim_udel_gore` seeds 8 and 11 diverged when updates ran from the third clone).
    /// OpenVINS starts at 5, which suits a filter started in motion with a large error (20 runs of V1_01 from
    /// 6 s with OpenVINS's deviations drawn: NEES 7.9 / 8.8 at 5 against 53 / 87 with the full window) but costs
    /// accuracy on a slow start (corridor, 20 seeds from the truth: 0.187 m / 0.44° against 0.166 m / 0.35°).
    pub first_update_clones: Option<usize>,
    /// The gyroscope's range, rad/s: a sample with a larger reading on an axis is refused as saturated (the reading
    /// is clipped, so it is not a measurement of the rate). Default 35 (2000°/s, the largest common MEMS range).
    pub max_gyro_rps: T,
    /// The accelerometer's range, m/s²; likewise. Default 160 (16 g).
    pub max_acc_mps2: T,
    /// The longest interval between two IMU samples, s: a later sample is refused as a gap, after which the estimator
    /// must be started again (propagating through a gap integrates an unknown motion). Default 0.1.
    pub max_imu_interval_s: T,
    /// Tracks used in one update at most; `None` for all. The rest are carried to the next image (a lost track
    /// keeps its observations; one that includes the oldest clone loses that observation). Longest tracks go
    /// first, forced ones before lost ones. It bounds the time of the frames where many tracks end at once.
    pub max_tracks_per_update: Option<usize>,
    /// Landmarks kept in the state at most (the hybrid MSCKF–SLAM filter, module
    /// [`landmark`](crate::msckf::landmark)), at most the estimator's capacity `L`: a track still seen when it
    /// reaches the oldest clone becomes a landmark while there is room, updated by its pixel in each image and
    /// marginalised when an image does not see it. Default 0: Shelley's pure MSCKF. (Serialized settings without
    /// it read as 0.)
    #[cfg_attr(feature = "serde", serde(default))]
    pub max_landmarks: usize,
    /// A landmark is marginalised when the χ² gate refuses its pixel in this many images in a row. At least 1.
    /// Default 1: although the 95% gate refuses 5% of good pixels (on simulated flight 60% of the landmarks
    /// end that way), a refused landmark is more often a badly initialised one: at 2 (OpenVINS drops a SLAM
    /// feature at its second failed update) OpenVINS's udel_gore_s1 files gave 0.160 m / 0.88° with 50
    /// landmarks instead of 0.099 m / 0.43°, and 0.138 m / 0.83° instead of 0.111 m / 0.52° with 30.
    /// (Serialized settings without it read as 1.)
    #[cfg_attr(feature = "serde", serde(default = "one"))]
    pub landmark_refusals: u32,
    /// Landmark pixels used in one update at most, the oldest landmarks first; `None` for all. The others' pixels
    /// are left out of this image's update (their landmarks stay in the state). It bounds the update's rows
    /// when `max_landmarks` is large. At least 1. Default `None`. (Serialized settings without it read as `None`.)
    #[cfg_attr(feature = "serde", serde(default))]
    pub max_landmark_updates: Option<usize>,
}

#[cfg(feature = "serde")]
fn one() -> u32 {
    1
}

impl<T: Real> Default for VioConfig<T> {
    /// The EuRoC MAV set-up: ADIS16448 noise densities, cam0 intrinsics and distortion, 1 px.
    fn default() -> Self {
        VioConfig {
            msckf: MsckfConfig {
                imu_noise: ImuNoise {
                    gyro_noise_density: c(1.6968e-4),
                    accel_noise_density: c(2.0e-3),
                    gyro_random_walk: c(1.9393e-5),
                    accel_random_walk: c(3.0e-3),
                },
                gravity_mps2: c(9.81),
                pixel_noise_px: c(1.0),
                estimate_extrinsics: true,
                extrinsic_rotation_fixed: false,
                estimate_time_offset: true,
                estimate_intrinsics: false,
                estimate_distortion: false,
                estimate_imu_shape: false,
                imu_shape: None,
                chi2_gate: true,
                triangulation: TriangulationConfig::default(),
                first_estimate_jacobians: true,
                translation_gauge: true,
                joseph_form: true,
                landmark_parametrization: LandmarkParametrization::GlobalXyz,
                rolling_shutter: None,
            },
            camera: PinholeRadTan {
                fx: c(458.654),
                fy: c(457.296),
                cx: c(367.215),
                cy: c(248.375),
                distortion: [c(-0.28340811), c(0.07395907), c(0.00019359), c(1.76187114e-05)],
            },
            initial_std: InitialStd::openvins_sim(),
            window: 11,
            min_track_length: 3,
            iteration: IterationConfig::default(),
            zero_velocity: Some(ZeroVelocityConfig::default()),
            first_update_clones: None,
            max_gyro_rps: c(35.0),
            max_acc_mps2: c(160.0),
            max_imu_interval_s: c(0.1),
            max_tracks_per_update: None,
            max_landmarks: 0,
            landmark_refusals: 1,
            max_landmark_updates: None,
        }
    }
}

impl<T: Real + Into<f64>> VioConfig<T> {
    /// The same settings in another scalar type (e.g. a desktop `f64` configuration for an `f32` firmware build).
    pub fn cast<U: Real>(&self) -> VioConfig<U> {
        VioConfig {
            msckf: self.msckf.cast(),
            camera: self.camera.cast(),
            initial_std: self.initial_std.cast(),
            window: self.window,
            min_track_length: self.min_track_length,
            iteration: self.iteration.cast(),
            zero_velocity: self.zero_velocity.map(|z| z.cast()),
            first_update_clones: self.first_update_clones,
            max_gyro_rps: crate::cast(self.max_gyro_rps),
            max_acc_mps2: crate::cast(self.max_acc_mps2),
            max_imu_interval_s: crate::cast(self.max_imu_interval_s),
            max_tracks_per_update: self.max_tracks_per_update,
            max_landmarks: self.max_landmarks,
            landmark_refusals: self.landmark_refusals,
            max_landmark_updates: self.max_landmark_updates,
        }
    }
}

impl<T: Real + Into<f64>> ZeroVelocityConfig<T> {
    /// The same settings in another scalar type.
    pub fn cast<U: Real>(&self) -> ZeroVelocityConfig<U> {
        ZeroVelocityConfig {
            disparity_sigmas: crate::cast(self.disparity_sigmas),
            imu_sigmas: crate::cast(self.imu_sigmas),
            velocity_std_mps: crate::cast(self.velocity_std_mps),
            rate_std_rps: crate::cast(self.rate_std_rps),
            min_features: self.min_features,
            min_imu_samples: self.min_imu_samples,
        }
    }
}

impl<T: Real + Into<f64>> VioStart<T> {
    /// The same start in another scalar type.
    pub fn cast<U: Real>(&self) -> VioStart<U> {
        VioStart {
            imu: self.imu.cast(),
            imu_from_cam: nalgebra::Isometry3::from_parts(
                self.imu_from_cam.translation.vector.map(crate::cast).into(),
                crate::cast_rotation(&self.imu_from_cam.rotation),
            ),
            time_offset_s: crate::cast(self.time_offset_s),
        }
    }
}

impl<T: Real> VioConfig<T> {
    /// Checks every field for an estimator with `clone_capacity` clones.
    pub fn validate(&self, clone_capacity: usize) -> Result<(), ConfigError> {
        self.msckf.validate()?;
        self.camera.validate()?;
        self.initial_std.validate()?;
        self.iteration.validate()?;
        if self.window < 2 || self.window >= clone_capacity {
            return Err(ConfigError { field: "window", requirement: "at least 2 and below the clone capacity N" });
        }
        if self.min_track_length < 2 {
            return Err(ConfigError { field: "min_track_length", requirement: "at least 2" });
        }
        if let Some(k) = self.first_update_clones {
            if !(2..=self.window + 1).contains(&k) {
                return Err(ConfigError { field: "first_update_clones", requirement: "in 2..=window + 1" });
            }
        }
        positive(self.max_gyro_rps, "max_gyro_rps")?;
        positive(self.max_acc_mps2, "max_acc_mps2")?;
        positive(self.max_imu_interval_s, "max_imu_interval_s")?;
        if self.max_landmark_updates == Some(0) {
            return Err(ConfigError { field: "max_landmark_updates", requirement: "at least 1 (None for all)" });
        }
        if self.landmark_refusals == 0 {
            return Err(ConfigError { field: "landmark_refusals", requirement: "at least 1" });
        }
        if self.max_tracks_per_update == Some(0) {
            return Err(ConfigError { field: "max_tracks_per_update", requirement: "at least 1 (None for all)" });
        }
        if let Some(z) = &self.zero_velocity {
            positive(z.disparity_sigmas, "zero_velocity.disparity_sigmas")?;
            positive(z.imu_sigmas, "zero_velocity.imu_sigmas")?;
            positive(z.velocity_std_mps, "zero_velocity.velocity_std_mps")?;
            positive(z.rate_std_rps, "zero_velocity.rate_std_rps")?;
            if z.min_features == 0 || z.min_imu_samples < 2 {
                return Err(ConfigError {
                    field: "zero_velocity.min_features",
                    requirement: "min_features ≥ 1 and min_imu_samples ≥ 2",
                });
            }
        }
        Ok(())
    }
}

/// Where the estimator starts: the IMU state (its time is the start) and the camera–IMU calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct VioStart<T: Real> {
    /// The IMU state at the start.
    pub imu: ImuState<T>,
    /// The camera's pose in the IMU frame, `p_imu = imu_from_cam · p_cam`.
    pub imu_from_cam: Isometry3<T>,
    /// The time offset, s: `t_imu = t_cam + time_offset_s`.
    pub time_offset_s: T,
}

/// Why a call was refused; the estimator is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VioError {
    /// A setting is out of range.
    Config(ConfigError),
    /// The filter refused an input (time order, a non-finite reading).
    Filter(MsckfError),
    /// An IMU sample is not after the previous one.
    ImuTimeNotIncreasing {
        /// The previous sample's time, ns.
        previous_ns: i64,
        /// This sample's time, ns.
        t_ns: i64,
    },
    /// A reading is beyond the sensor's range ([`VioConfig::max_gyro_rps`], [`VioConfig::max_acc_mps2`]).
    Saturated(Input),
    /// An IMU sample comes more than [`VioConfig::max_imu_interval_s`] after the previous one.
    ImuGap {
        /// The previous sample's time, ns.
        previous_ns: i64,
        /// This sample's time, ns.
        t_ns: i64,
    },
    /// The image's IMU-clock time is not after the estimate's: the image is too old.
    FrameNotAfterState {
        /// The image's time on the IMU clock, ns.
        t_img_ns: i64,
        /// The estimate's time, ns.
        state_ns: i64,
    },
    /// No IMU sample after the image has been given yet (needed to interpolate to it): give the IMU first.
    ImuNotAhead {
        /// The image's time on the IMU clock, ns.
        t_img_ns: i64,
        /// The newest IMU sample's time, ns (`None` when there is none).
        latest_ns: Option<i64>,
    },
    /// A feature appears twice in one image.
    DuplicateFeature {
        /// Its id.
        feature_id: u64,
    },
    /// A state given to [`Vio::set_state`](super::Vio::set_state) could not have come from this estimator.
    InvalidState(&'static str),
    /// A pixel is NaN or infinite.
    NonFinitePixel {
        /// The feature's id.
        feature_id: u64,
    },
}

impl fmt::Display for VioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            VioError::Config(e) => write!(f, "{e}"),
            VioError::Filter(e) => write!(f, "filter: {e}"),
            VioError::ImuTimeNotIncreasing { previous_ns, t_ns } => {
                write!(f, "an IMU sample at {t_ns} ns is not after the previous one at {previous_ns} ns")
            }
            VioError::Saturated(i) => write!(f, "the {i} is beyond the sensor's range (saturated)"),
            VioError::ImuGap { previous_ns, t_ns } => write!(
                f,
                "an IMU sample at {t_ns} ns comes {} ns after the previous one: a gap; start the estimator again",
                t_ns.saturating_sub(*previous_ns)
            ),
            VioError::FrameNotAfterState { t_img_ns, state_ns } => {
                write!(f, "an image at {t_img_ns} ns (IMU clock) is not after the estimate at {state_ns} ns")
            }
            VioError::ImuNotAhead { t_img_ns, latest_ns: Some(l) } => {
                write!(f, "no IMU sample after the image at {t_img_ns} ns yet (newest {l} ns)")
            }
            VioError::ImuNotAhead { t_img_ns, latest_ns: None } => {
                write!(f, "no IMU sample after the image at {t_img_ns} ns yet (none given)")
            }
            VioError::DuplicateFeature { feature_id } => write!(f, "feature {feature_id} appears twice in one image"),
            VioError::InvalidState(what) => write!(f, "invalid estimator state: {what}"),
            VioError::NonFinitePixel { feature_id } => write!(f, "the pixel of feature {feature_id} is not finite"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for VioError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            VioError::Config(e) => Some(e),
            VioError::Filter(e) => Some(e),
            _ => None,
        }
    }
}

impl From<ConfigError> for VioError {
    fn from(e: ConfigError) -> Self {
        VioError::Config(e)
    }
}
