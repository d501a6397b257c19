//! The MSCKF's settings (Shelley 2014 Sec. 6): the filter's configuration ([`MsckfConfig`]: noise, gravity, the
//! calibration blocks it estimates, gate, triangulation, linearisation), the initial standard deviations
//! ([`InitialStd`]) and the iterated update's ([`IterationConfig`]). Re-exported by [`filter`](super::filter).

#[cfg(doc)]
use super::filter::Msckf;
use super::imu_shape::ImuShape;
use super::landmark::LandmarkParametrization;
use super::layout::Blocks;
#[cfg(doc)]
use super::layout::{DISTORTION_DIM, IMU_SHAPE_DIM, INTRINSICS_DIM};
use super::measurement::TriangulationConfig;
use crate::config::positive;
use crate::imu::ImuNoise;
use crate::{c, ConfigError, Real};

/// Settings of the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MsckfConfig<T> {
    /// IMU noise densities.
    pub imu_noise: ImuNoise<T>,
    /// Gravity, m/s² (world z up).
    pub gravity_mps2: T,
    /// Pixel noise standard deviation, px.
    pub pixel_noise_px: T,
    /// Estimate the camera–IMU rotation and translation.
    pub estimate_extrinsics: bool,
    /// With [`MsckfConfig::estimate_extrinsics`], keep the rotation at its given value and estimate the
    /// translation only: Shelley 2014's state (`^C p_B` and no rotation, Sec. 6.2.3). With the IMU shape estimated
    /// too, a rotation common to `T_g` and `T_a` is then observable against the camera; with the extrinsic rotation
    /// also free it is the same motion as a rotation of the camera and of the body, held only by the priors.
    /// Serialized settings without it read as false.
    #[cfg_attr(feature = "serde", serde(default))]
    pub extrinsic_rotation_fixed: bool,
    /// Estimate the camera–IMU time offset.
    pub estimate_time_offset: bool,
    /// Estimate the focal lengths and principal point `[fx, fy, cx, cy]` (Shelley 2014 Sec. 6.2.3, Eq. (6.72)).
    /// The capacity `D` needs [`INTRINSICS_DIM`] more entries. Serialized settings without it read as false.
    #[cfg_attr(feature = "serde", serde(default))]
    pub estimate_intrinsics: bool,
    /// Estimate the distortion `[k1, k2, p1, p2]` (Eq. (6.72)). The capacity `D` needs [`DISTORTION_DIM`] more
    /// entries. Serialized settings without it read as false.
    #[cfg_attr(feature = "serde", serde(default))]
    pub estimate_distortion: bool,
    /// Estimate the IMU's shape matrices `T_g`, `T_s`, `T_a` (Shelley 2014 Ch. 4, App. B; module
    /// [`imu_shape`](super::imu_shape)), from [`MsckfConfig::imu_shape`] or the ideal IMU. The capacity `D` needs
    /// [`IMU_SHAPE_DIM`] more entries. Serialized settings without it read as false.
    #[cfg_attr(feature = "serde", serde(default))]
    pub estimate_imu_shape: bool,
    /// The IMU's shape matrices as given (fixed, or the start of the estimate); `None`: the ideal IMU (`T_g = T_a =
    /// I`, `T_s = 0`), whose propagation is the one without shape. Serialized settings without it read as `None`.
    #[cfg_attr(feature = "serde", serde(default = "no_shape"))]
    pub imu_shape: Option<ImuShape<T>>,
    /// Reject a feature whose NIS exceeds the χ² 95% quantile (with the pixel noise, errata 3).
    pub chi2_gate: bool,
    /// Triangulation settings.
    pub triangulation: TriangulationConfig<T>,
    /// First-estimate Jacobians (Huang, Mourikis and Roumeliotis 2010; OpenVINS's default): the transition is
    /// evaluated at the propagated values before any update, and a clone's measurement Jacobians at its pose
    /// when it was cloned, so that the linearised system keeps the four unobservable directions (yaw and
    /// position) and the filter does not become over-confident in them.
    pub first_estimate_jacobians: bool,
    /// Keep the variance of the unobservable global translation out of the working covariance once it is large
    /// (module [`gauge`](super::gauge)): the same estimates and reported covariance, and f32 stays usable for
    /// hours (without it, an f32 filter lost the clones' relative positions after 18 simulated minutes).
    /// Serialized settings without it read as true.
    #[cfg_attr(feature = "serde", serde(default = "crate::config::yes"))]
    pub translation_gauge: bool,
    /// The covariance update in Joseph form, `(I − K H) P (I − K H)ᵀ + σ² K Kᵀ` (Eq. (6.97)): positive
    /// semi-definite whatever the rounding, at two `dim³` products. `false`: `P − (LᵀKᵀ)ᵀ(LᵀKᵀ)` with `L` the
    /// Cholesky factor of `S` (the same `P − K S Kᵀ` in exact arithmetic, symmetric by construction), one
    /// `dim²·m` product: 1.6× faster with 50 landmarks (dim 238). An update whose variances come out
    /// non-positive is refused in both. Serialized settings without it read as true.
    #[cfg_attr(feature = "serde", serde(default = "crate::config::yes"))]
    pub joseph_form: bool,
    /// How landmarks are held in the state (module [`landmark`](super::landmark)): global XYZ (the default)
    /// or anchored inverse depth. Serialized settings without it read as global XYZ.
    #[cfg_attr(feature = "serde", serde(default))]
    pub landmark_parametrization: LandmarkParametrization,
    /// The camera's rolling shutter (Shelley 2014 Secs. 5.3, 6.5.1): `None`, a global shutter (the default, and
    /// serialized settings without it); else each clone holds its velocity (3 more entries per clone) and a
    /// pixel's row is seen at its own time across the readout, the readout time fixed or estimated.
    #[cfg_attr(feature = "serde", serde(default = "no_shape"))]
    pub rolling_shutter: Option<RollingShutter<T>>,
}

/// A rolling shutter (Shelley 2014 Sec. 5.3, Fig. 5.8, for rows rather than the thesis's columns): row `v` of an
/// image of `rows` rows is read at `t + t_d + (v/rows − ½)·t_r`, `t` the image's stamp (its middle row), so that a
/// negative readout time reads from the bottom up. The capacity `D` needs `3N` more entries for the clones'
/// velocities, and 1 for the readout time when it is estimated.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RollingShutter<T> {
    /// The readout time `t_r` (given, or the start of the estimate), s: from the first row to the last.
    pub readout_time_s: T,
    /// The image's rows (its height), px.
    pub rows: u32,
    /// Estimate `t_r` (Eq. (6.70), `∂z/∂t_r = (k/N)·∂z/∂t_d`).
    pub estimate_readout_time: bool,
}

impl<T: Real + Into<f64>> RollingShutter<T> {
    /// The same settings in another scalar type.
    pub fn cast<U: Real>(&self) -> RollingShutter<U> {
        RollingShutter {
            readout_time_s: crate::cast(self.readout_time_s),
            rows: self.rows,
            estimate_readout_time: self.estimate_readout_time,
        }
    }
}

impl<T: Real + Into<f64>> MsckfConfig<T> {
    /// The same settings in another scalar type.
    pub fn cast<U: Real>(&self) -> MsckfConfig<U> {
        MsckfConfig {
            imu_noise: self.imu_noise.cast(),
            gravity_mps2: crate::cast(self.gravity_mps2),
            pixel_noise_px: crate::cast(self.pixel_noise_px),
            estimate_extrinsics: self.estimate_extrinsics,
            extrinsic_rotation_fixed: self.extrinsic_rotation_fixed,
            estimate_time_offset: self.estimate_time_offset,
            estimate_intrinsics: self.estimate_intrinsics,
            estimate_distortion: self.estimate_distortion,
            estimate_imu_shape: self.estimate_imu_shape,
            imu_shape: self.imu_shape.map(|m| m.cast()),
            chi2_gate: self.chi2_gate,
            triangulation: self.triangulation.cast(),
            first_estimate_jacobians: self.first_estimate_jacobians,
            translation_gauge: self.translation_gauge,
            joseph_form: self.joseph_form,
            landmark_parametrization: self.landmark_parametrization,
            rolling_shutter: self.rolling_shutter.map(|r| r.cast()),
        }
    }
}

#[cfg(feature = "serde")]
fn no_shape<X>() -> Option<X> {
    None
}

impl<T: Real> MsckfConfig<T> {
    /// The calibration blocks these settings estimate.
    pub fn blocks(&self) -> Blocks {
        Blocks {
            extrinsic_rotation: self.estimate_extrinsics && !self.extrinsic_rotation_fixed,
            extrinsic_translation: self.estimate_extrinsics,
            time_offset: self.estimate_time_offset,
            intrinsics: self.estimate_intrinsics,
            distortion: self.estimate_distortion,
            imu_shape: self.estimate_imu_shape,
            readout_time: self.rolling_shutter.is_some_and(|r| r.estimate_readout_time),
            clone_velocity: self.rolling_shutter.is_some(),
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.imu_noise.validate()?;
        positive(self.gravity_mps2, "gravity_mps2")?;
        positive(self.pixel_noise_px, "pixel_noise_px")?;
        if self.imu_shape.is_some_and(|m| m.inverses().is_none()) {
            let requirement = "finite matrices, T_g and T_a well conditioned (smallest singular value above 0.1)";
            return Err(ConfigError { field: "imu_shape", requirement });
        }
        if let Some(r) = &self.rolling_shutter {
            if !(r.readout_time_s.is_finite() && r.readout_time_s.abs() < T::one()) {
                let requirement = "finite and shorter than 1 s";
                return Err(ConfigError { field: "rolling_shutter.readout_time_s", requirement });
            }
            if r.rows == 0 {
                return Err(ConfigError { field: "rolling_shutter.rows", requirement: "at least 1" });
            }
        }
        self.triangulation.validate()
    }
}

/// The initial standard deviations of the error state.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct InitialStd<T> {
    /// Orientation, rad.
    pub orientation_rad: T,
    /// Position, m.
    pub position_m: T,
    /// Velocity, m/s.
    pub velocity_mps: T,
    /// Gyro bias, rad/s.
    pub gyro_bias_rps: T,
    /// Accelerometer bias, m/s².
    pub accel_bias_mps2: T,
    /// Extrinsic rotation, rad (when estimated).
    pub extrinsic_rotation_rad: T,
    /// Extrinsic translation, m (when estimated).
    pub extrinsic_translation_m: T,
    /// Time offset, s (when estimated).
    pub time_offset_s: T,
    /// Focal lengths, px (when the intrinsics are estimated). Default Shelley 2014 Table 8.4's 9 px.
    pub focal_px: T,
    /// Principal point, px (when the intrinsics are estimated). Default Table 8.4's 11 px.
    pub principal_point_px: T,
    /// Radial distortion `k1`, `k2` (when the distortion is estimated). Default Table 8.4's 0.04.
    pub radial_distortion: T,
    /// Tangential distortion `p1`, `p2` (when the distortion is estimated). Default Table 8.4's 0.02.
    pub tangential_distortion: T,
    /// Each entry of the gyro shape `T_g` (when the IMU shape is estimated). Default Table 8.4's 0.02.
    pub gyro_shape: T,
    /// Each entry of the gyro g-sensitivity `T_s`, rad/s per m/s². Default Table 8.4's 0.001.
    pub gyro_g_sensitivity: T,
    /// Each entry of the accelerometer shape `T_a`. Default Table 8.4's 0.02.
    pub accel_shape: T,
    /// The rolling shutter's readout time, s (when it is estimated). Default Table 8.4's 0.01 s.
    pub readout_time_s: T,
}

impl<T: Real + Into<f64>> InitialStd<T> {
    /// The same deviations in another scalar type.
    pub fn cast<U: Real>(&self) -> InitialStd<U> {
        InitialStd {
            orientation_rad: crate::cast(self.orientation_rad),
            position_m: crate::cast(self.position_m),
            velocity_mps: crate::cast(self.velocity_mps),
            gyro_bias_rps: crate::cast(self.gyro_bias_rps),
            accel_bias_mps2: crate::cast(self.accel_bias_mps2),
            extrinsic_rotation_rad: crate::cast(self.extrinsic_rotation_rad),
            extrinsic_translation_m: crate::cast(self.extrinsic_translation_m),
            time_offset_s: crate::cast(self.time_offset_s),
            focal_px: crate::cast(self.focal_px),
            principal_point_px: crate::cast(self.principal_point_px),
            radial_distortion: crate::cast(self.radial_distortion),
            tangential_distortion: crate::cast(self.tangential_distortion),
            gyro_shape: crate::cast(self.gyro_shape),
            gyro_g_sensitivity: crate::cast(self.gyro_g_sensitivity),
            accel_shape: crate::cast(self.accel_shape),
            readout_time_s: crate::cast(self.readout_time_s),
        }
    }
}

impl<T: Real> InitialStd<T> {
    /// OpenVINS's simulation values (0.017 rad, 0.05 m, 0.01 m/s, 0.02 rad/s, 0.02 m/s²) and 0.005 rad, 0.005 m,
    /// 0.005 s for the calibration; for the camera model and the IMU shape Shelley 2014 Table 8.4's initial
    /// uncertainties (9 px focal length, 11 px principal point, 0.04 radial and 0.02 tangential distortion; 0.02 per
    /// entry of `T_g` and `T_a`, 0.001 of `T_s`, 0.01 s readout time).
    pub fn openvins_sim() -> Self {
        InitialStd {
            orientation_rad: c(0.017),
            position_m: c(0.05),
            velocity_mps: c(0.01),
            gyro_bias_rps: c(0.02),
            accel_bias_mps2: c(0.02),
            extrinsic_rotation_rad: c(0.005),
            extrinsic_translation_m: c(0.005),
            time_offset_s: c(0.005),
            focal_px: c(9.0),
            principal_point_px: c(11.0),
            radial_distortion: c(0.04),
            tangential_distortion: c(0.02),
            gyro_shape: c(0.02),
            gyro_g_sensitivity: c(0.001),
            accel_shape: c(0.02),
            readout_time_s: c(0.01),
        }
    }

    /// Checks that every deviation is finite and positive.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive(self.orientation_rad, "initial_std.orientation_rad")?;
        positive(self.position_m, "initial_std.position_m")?;
        positive(self.velocity_mps, "initial_std.velocity_mps")?;
        positive(self.gyro_bias_rps, "initial_std.gyro_bias_rps")?;
        positive(self.accel_bias_mps2, "initial_std.accel_bias_mps2")?;
        positive(self.extrinsic_rotation_rad, "initial_std.extrinsic_rotation_rad")?;
        positive(self.extrinsic_translation_m, "initial_std.extrinsic_translation_m")?;
        positive(self.time_offset_s, "initial_std.time_offset_s")?;
        positive(self.focal_px, "initial_std.focal_px")?;
        positive(self.principal_point_px, "initial_std.principal_point_px")?;
        positive(self.radial_distortion, "initial_std.radial_distortion")?;
        positive(self.tangential_distortion, "initial_std.tangential_distortion")?;
        positive(self.gyro_shape, "initial_std.gyro_shape")?;
        positive(self.gyro_g_sensitivity, "initial_std.gyro_g_sensitivity")?;
        positive(self.accel_shape, "initial_std.accel_shape")?;
        positive(self.readout_time_s, "initial_std.readout_time_s")
    }
}

/// Settings of an iterated update ([`Msckf::finish_iteration`]): the update is relinearised (features
/// re-triangulated, residuals and Jacobians recomputed at the new estimate) while its correction is large.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct IterationConfig<T> {
    /// Passes at most (1: the plain EKF update). Default 4.
    pub max_iterations: usize,
    /// A first correction whose largest entry is below this is applied at once (its linearisation error is
    /// negligible): rad, m, m/s, rad/s, m/s², s alike. Default 0.03 (1.7°, 3 cm): on simulated EuRoC runs
    /// started at the truth almost no update iterates, while the large corrections after an initial error of
    /// a few degrees do (a threshold of 2e-3 doubled the update time for no gain in accuracy).
    pub relinearize_above: T,
    /// Stop when the correction moves by less than this between passes (largest entry). Default 1e-4.
    pub tolerance: T,
}

impl<T: Real> Default for IterationConfig<T> {
    fn default() -> Self {
        IterationConfig { max_iterations: 4, relinearize_above: c(0.03), tolerance: c(1e-4) }
    }
}

impl<T: Real + Into<f64>> IterationConfig<T> {
    /// The same settings in another scalar type.
    pub fn cast<U: Real>(&self) -> IterationConfig<U> {
        IterationConfig {
            max_iterations: self.max_iterations,
            relinearize_above: crate::cast(self.relinearize_above),
            tolerance: crate::cast(self.tolerance),
        }
    }
}

impl<T: Real> IterationConfig<T> {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.max_iterations == 0 {
            return Err(ConfigError { field: "iteration.max_iterations", requirement: "at least 1" });
        }
        positive(self.relinearize_above, "iteration.relinearize_above")?;
        positive(self.tolerance, "iteration.tolerance")
    }
}
