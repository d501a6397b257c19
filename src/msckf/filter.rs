//! The MSCKF engine (Shelley 2014 Secs. 6.2–6.6): state, clone window, augmentation, propagation and
//! marginalisation here; the update (`msckf/update.rs`, its Kalman step `msckf/kalman.rs`) and the QR compression (`msckf/compression.rs`) are
//! further `impl` blocks of [`Msckf`]. At most `N` clones and an error state of at most `D ≥ 22 + 6N` entries
//! (checked at compile time), all inline (no heap). Matrix products run on views of that storage with `gemm`, so
//! nothing allocates. [`Vio`](super::vio::Vio) drives it with a window policy; this is the toolkit underneath.
//!
//! The error-state layout is [`Layout`] (module [`layout`](super::layout)).
//!
//! The time offset enters as in Li and Mourikis (2014): a clone is taken at `t_cam + t_d`, and its Jacobian with
//! respect to `t_d` is `(ω_world, v_world)` at that instant; the measurement then depends on `t_d` only through the
//! clones' correlations.

use core::fmt;

use nalgebra::{Isometry3, SMatrix, Translation3, Vector2, Vector3};

use super::imu_shape::shaped_transition;
use super::imu_shape::ImuShape;
use super::landmark::{insert_block, remove_block, LandmarkParametrization};
use super::layout::{Blocks, Capacity, Layout, ACCEL_BIAS, GYRO_BIAS, IMU_DIM, IMU_SHAPE_DIM, POS, THETA, VEL};
#[cfg(doc)]
use super::layout::{DISTORTION_DIM, INTRINSICS_DIM};
use super::measurement::TriangulationConfig;
use super::propagation::{process_noise, propagate_mean, propagate_rates, transition, FirstEstimate, ImuState};
use super::state::{ClonedPose, Estimate, FilterState};
use crate::camera::PinholeRadTan;
use crate::config::positive;
use crate::imu::{duration_s, ImuNoise, ImuSample};
use crate::{c, ConfigError, Real};

/// What [`Msckf::marginalize_oldest`] did to the anchored landmarks of the clone it removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AnchorChanges {
    /// Landmarks moved to the newest clone.
    pub moved: usize,
    /// Landmarks that could not be moved (one clone left, or the transform was not numerically usable) and
    /// were marginalised.
    pub dropped: usize,
}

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
        }
    }
}

impl<T: Real> InitialStd<T> {
    /// OpenVINS's simulation values (0.017 rad, 0.05 m, 0.01 m/s, 0.02 rad/s, 0.02 m/s²) and 0.005 rad, 0.005 m,
    /// 0.005 s for the calibration; for the camera model and the IMU shape Shelley 2014 Table 8.4's initial
    /// uncertainties (9 px focal length, 11 px principal point, 0.04 radial and 0.02 tangential distortion; 0.02 per
    /// entry of `T_g` and `T_a`, 0.001 of `T_s`).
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
        positive(self.accel_shape, "initial_std.accel_shape")
    }
}

/// Which input a [`MsckfError`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Input {
    /// The gyroscope reading.
    Gyroscope,
    /// The accelerometer reading.
    Accelerometer,
    /// A pixel of an observation.
    Pixel,
    /// The standard deviation of the zero-velocity measurement.
    VelocitySigma,
    /// The mean gyro reading of a standstill.
    StandstillGyro,
    /// The standard deviation of the standstill's gyro-bias measurement.
    StandstillGyroSigma,
}

impl fmt::Display for Input {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Input::Gyroscope => "gyroscope reading",
            Input::Accelerometer => "accelerometer reading",
            Input::Pixel => "pixel",
            Input::VelocitySigma => "zero-velocity standard deviation",
            Input::StandstillGyro => "standstill gyro reading",
            Input::StandstillGyroSigma => "standstill gyro-bias standard deviation",
        })
    }
}

/// Why a call failed; the filter is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum MsckfError {
    /// A sample's time is not after the filter's.
    TimeNotIncreasing {
        /// The filter's time, ns.
        previous_ns: i64,
        /// The sample's time, ns.
        t_ns: i64,
    },
    /// An input is NaN or infinite.
    NonFinite(Input),
    /// A standard deviation is not positive.
    NotPositive(Input),
    /// The window holds all `capacity` clones already; marginalise first.
    WindowFull {
        /// `N`.
        capacity: usize,
    },
    /// An observation names a clone that is not in the window.
    UnknownClone {
        /// The id.
        id: u64,
    },
    /// The covariance lost positive definiteness (the update was discarded).
    Numerical,
}

impl fmt::Display for MsckfError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MsckfError::TimeNotIncreasing { previous_ns, t_ns } => {
                write!(f, "an IMU sample at t = {t_ns} ns is not after the filter's time {previous_ns} ns")
            }
            MsckfError::NonFinite(i) => write!(f, "the {i} is not finite"),
            MsckfError::NotPositive(i) => write!(f, "the {i} is not positive"),
            MsckfError::WindowFull { capacity } => write!(f, "the clone window is full ({capacity} clones)"),
            MsckfError::UnknownClone { id } => write!(f, "an observation names clone {id}, which is not in the window"),
            MsckfError::Numerical => f.write_str("the update lost positive definiteness and was discarded"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for MsckfError {}

/// One observation of a feature: the clone and the distorted pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TrackObservation<T: Real> {
    /// The clone's id.
    pub clone_id: u64,
    /// The pixel.
    pub uv_px: Vector2<T>,
}

impl<T: Real> Default for TrackObservation<T> {
    fn default() -> Self {
        TrackObservation { clone_id: 0, uv_px: Vector2::zeros() }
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

/// What an update did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct UpdateStats {
    /// Tracks offered.
    pub tracks: usize,
    /// Tracks used.
    pub used: usize,
    /// Tracks that could not be triangulated.
    pub not_triangulated: usize,
    /// Tracks rejected by the χ² gate.
    pub rejected: usize,
    /// Rows of the stacked residual before compression.
    pub rows: usize,
}

impl UpdateStats {
    /// Adds another update's counts.
    pub fn add(&mut self, other: &UpdateStats) {
        self.tracks += other.tracks;
        self.used += other.used;
        self.not_triangulated += other.not_triangulated;
        self.rejected += other.rejected;
        self.rows += other.rows;
    }
}

/// The scratch of the filter: nothing in it outlives a call, except the iterated update's prior and pass.
#[derive(Clone)]
pub(super) struct Workspace<T: Real, const N: usize, const D: usize, const L: usize> {
    pub(super) work_a: SMatrix<T, D, D>,
    pub(super) work_b: SMatrix<T, D, D>,
    pub(super) work_c: SMatrix<T, D, D>,
    /// A track's stacked Jacobians `[H_f | H_x]` (`2n × 3`, then `2n × dim`, column-major, in its first entries).
    pub(super) rows: SMatrix<T, D, D>,
    /// A track's stacked residuals.
    pub(super) res: SMatrix<T, D, 1>,
    // The compressed measurement: an upper-triangular system [T_H | r] of at most D rows, T_H stored transposed
    // (column k holds row k) so that the Householder updates of `add_block` run along contiguous memory.
    pub(super) comp_h: SMatrix<T, D, D>,
    pub(super) comp_r: SMatrix<T, D, 1>,
    /// The leading columns of the compressed system (in its order) that may hold non-zero entries, and the
    /// dimension they were counted at.
    pub(super) comp_columns: (usize, usize),
    // Iterated update: the prior mean, the current iterate's offset from it (`x_i ⊖ x̂`), the previous
    // correction and the pass.
    pub(super) prior: Option<Estimate<T, N, L>>,
    pub(super) offset: SMatrix<T, D, 1>,
    pub(super) last_dx: SMatrix<T, D, 1>,
    pub(super) iteration: usize,
}

/// The MSCKF with at most `N` clones, `L` landmarks (features kept in the state, module
/// [`landmark`](super::landmark); none by default) and an error state of at most `D ≥ 22 + 6N + 3L` entries.
#[derive(Clone)]
pub struct Msckf<T: Real, const N: usize, const D: usize, const L: usize = 0> {
    pub(super) config: MsckfConfig<T>,
    pub(super) layout: Layout,
    pub(super) camera: PinholeRadTan<T>,
    pub(super) state: FilterState<T, N, D, L>,
    pub(super) ws: Workspace<T, N, D, L>,
}

impl<T: Real, const N: usize, const D: usize, const L: usize> Msckf<T, N, D, L> {
    /// A filter at `initial` (time `initial.t_ns`) with the diagonal covariance of `std`. The first IMU sample
    /// given to [`Msckf::propagate`] should be at `initial.t_ns`; a later one is held back to it. The camera model
    /// and the IMU shape, when estimated, start at `camera` and [`MsckfConfig::imu_shape`] (or the ideal IMU); their
    /// blocks need room in `D` beyond the compile-time `22 + 6N + 3L`, refused here (field `calibration blocks`)
    /// when it is missing, as are an invalid camera and a given shape that cannot be inverted.
    pub fn new(
        config: MsckfConfig<T>,
        camera: PinholeRadTan<T>,
        imu_from_cam: Isometry3<T>,
        time_offset_s: T,
        initial: ImuState<T>,
        std: &InitialStd<T>,
    ) -> Result<Self, ConfigError> {
        let () = Capacity::<N, D, L>::OK;
        config.validate()?;
        std.validate()?;
        let layout = Layout::new(config.blocks());
        if layout.dim_with(N, L) > D {
            let requirement =
                "an error-state capacity D of at least 22 + 6N + 3L plus 4 for the intrinsics and 4 for the distortion";
            return Err(ConfigError { field: "estimate_intrinsics", requirement });
        }
        camera.validate()?;
        let mut cov = SMatrix::<T, D, D>::zeros();
        let mut set = |range: core::ops::Range<usize>, s: T| {
            for i in range {
                cov[(i, i)] = s * s;
            }
        };
        set(THETA, std.orientation_rad);
        set(POS, std.position_m);
        set(VEL, std.velocity_mps);
        set(GYRO_BIAS, std.gyro_bias_rps);
        set(ACCEL_BIAS, std.accel_bias_mps2);
        if let Some(r) = layout.extrinsic_rotation.clone() {
            set(r, std.extrinsic_rotation_rad);
        }
        if let Some(r) = layout.extrinsic_translation.clone() {
            set(r, std.extrinsic_translation_m);
        }
        if let Some(i) = layout.time_offset {
            set(i..i + 1, std.time_offset_s);
        }
        if let Some(r) = layout.intrinsics.clone() {
            set(r.start..r.start + 2, std.focal_px);
            set(r.start + 2..r.end, std.principal_point_px);
        }
        if let Some(r) = layout.distortion.clone() {
            set(r.start..r.start + 2, std.radial_distortion);
            set(r.start + 2..r.end, std.tangential_distortion);
        }
        if let Some(r) = layout.imu_shape.clone() {
            set(r.start..r.start + 9, std.gyro_shape);
            set(r.start + 9..r.start + 18, std.gyro_g_sensitivity);
            set(r.start + 18..r.end, std.accel_shape);
        }
        let imu_shape = if config.estimate_imu_shape {
            Some(config.imu_shape.unwrap_or_else(ImuShape::identity))
        } else {
            config.imu_shape
        };
        let intrinsics = layout.estimates_camera().then_some(camera);
        let mean = Estimate {
            imu: initial,
            imu_from_cam,
            time_offset_s,
            intrinsics,
            imu_shape,
            clones: [None; N],
            landmarks: [None; L],
        };
        Ok(Msckf {
            config,
            layout,
            camera,
            state: FilterState {
                mean,
                n_clones: 0,
                n_landmarks: 0,
                last_sample: None,
                fej: FirstEstimate::of(&initial),
                cov,
                translation_gauge: nalgebra::Matrix3::zeros(),
            },
            ws: Workspace {
                work_a: SMatrix::zeros(),
                work_b: SMatrix::zeros(),
                work_c: SMatrix::zeros(),
                rows: SMatrix::zeros(),
                res: SMatrix::zeros(),
                comp_h: SMatrix::zeros(),
                comp_r: SMatrix::zeros(),
                comp_columns: (0, 0),
                prior: None,
                offset: SMatrix::zeros(),
                last_dx: SMatrix::zeros(),
                iteration: 0,
            },
        })
    }

    /// The settings.
    pub fn config(&self) -> &MsckfConfig<T> {
        &self.config
    }

    /// The error-state layout.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The camera model: the current estimate when the intrinsics or the distortion are estimated, else the one
    /// given.
    pub fn camera(&self) -> &PinholeRadTan<T> {
        self.state.mean.intrinsics.as_ref().unwrap_or(&self.camera)
    }

    /// The state (an update in progress is not part of it: read it between calls).
    pub fn state(&self) -> &FilterState<T, N, D, L> {
        &self.state
    }

    /// Restores a state read with [`Msckf::state`]; the filter then continues exactly as the one it was read
    /// from. An update in progress is dropped. A state that could not have come from this filter (see
    /// [`FilterState::check`]) is refused with what is wrong, and nothing changes.
    pub fn set_state(&mut self, state: &FilterState<T, N, D, L>) -> Result<(), &'static str> {
        let layout = &self.layout;
        state.check(|n| layout.dim(n))?;
        if state.mean.intrinsics.is_some() != layout.estimates_camera() {
            return Err("the camera model is estimated in one of the filter and the state, not in both");
        }
        if layout.imu_shape.is_some() && state.mean.imu_shape.is_none() {
            return Err("the filter estimates the IMU shape and the state has none");
        }
        let anchored = self.config.landmark_parametrization == LandmarkParametrization::AnchoredInverseDepth;
        if state.mean.landmarks.iter().flatten().any(|l| l.anchor.is_some() != anchored) {
            return Err("a landmark's parametrisation is not the filter's");
        }
        self.ws.prior = None;
        self.ws.iteration = 0;
        self.state.clone_from(state);
        Ok(())
    }

    /// The active error-state dimension.
    pub fn dim(&self) -> usize {
        self.layout.dim_with(self.state.n_clones, self.state.n_landmarks)
    }

    /// The IMU state.
    pub fn imu_state(&self) -> &ImuState<T> {
        &self.state.mean.imu
    }

    /// The estimated camera pose in the IMU frame.
    pub fn imu_from_cam(&self) -> &Isometry3<T> {
        &self.state.mean.imu_from_cam
    }

    /// The estimated time offset, s (`t_imu = t_cam + t_d`).
    pub fn time_offset_s(&self) -> T {
        self.state.mean.time_offset_s
    }

    /// The covariance of the IMU error state `[δθ, δp, δv, δb_g, δb_a]`.
    pub fn imu_covariance(&self) -> SMatrix<T, IMU_DIM, IMU_DIM> {
        let mut p = self.state.cov.fixed_view::<IMU_DIM, IMU_DIM>(0, 0).into_owned();
        let mut pos = p.fixed_view_mut::<3, 3>(POS.start, POS.start);
        pos += self.state.translation_gauge;
        p
    }

    /// The covariance of the error state: its leading `dim × dim` block ([`Msckf::dim`]) is used, the rest is
    /// zero. It is `P_r + N·Σ_t·Nᵀ`, the working covariance with the global translation's variance put back
    /// (module `gauge`).
    pub fn covariance(&self) -> SMatrix<T, D, D> {
        let mut p = self.state.cov;
        let (n, l) = (self.state.n_clones, self.translation_landmarks());
        super::gauge::add_translation_block(&self.layout, n, l, &mut p, &self.state.translation_gauge);
        p
    }

    /// The working covariance `P_r` (`dim × dim`) the filter computes with: [`Msckf::covariance`] without the
    /// variance of the global translation. Equal to it outside the position blocks.
    pub fn working_covariance(
        &self,
    ) -> nalgebra::MatrixView<'_, T, nalgebra::Dyn, nalgebra::Dyn, nalgebra::U1, nalgebra::Const<D>> {
        let dim = self.dim();
        self.state.cov.view((0, 0), (dim, dim))
    }

    /// The clones in the window, oldest first.
    pub fn clones(&self) -> impl Iterator<Item = &ClonedPose<T>> {
        self.state.mean.clones.iter().take(self.state.n_clones).flatten()
    }

    /// The number of clones.
    pub fn clone_count(&self) -> usize {
        self.state.n_clones
    }

    /// Propagates to the sample's time with the previous sample (Shelley 2014 Sec. 6.3); the covariance by
    /// blocks, `P_II ← Φ P_II Φᵀ + Q`, `P_IR ← Φ P_IR` (O(dim), not O(dim³)). The first sample after
    /// construction is taken at the state's time: one at that time only sets the readings, a later one is held
    /// back to it.
    pub fn propagate(&mut self, sample: &ImuSample<T>) -> Result<(), MsckfError> {
        if !sample.gyr_body_rps.iter().all(|v| v.is_finite()) {
            return Err(MsckfError::NonFinite(Input::Gyroscope));
        }
        if !sample.acc_body_mps2.iter().all(|v| v.is_finite()) {
            return Err(MsckfError::NonFinite(Input::Accelerometer));
        }
        let t_state = self.state.mean.imu.t_ns;
        let last = match self.state.last_sample {
            Some(last) if sample.t_ns > last.t_ns => last,
            None if sample.t_ns == t_state => {
                self.abandon_update();
                self.state.last_sample = Some(*sample);
                return Ok(());
            }
            None if sample.t_ns > t_state => ImuSample { t_ns: t_state, ..*sample },
            _ => return Err(MsckfError::TimeNotIncreasing { previous_ns: t_state, t_ns: sample.t_ns }),
        };
        self.abandon_update();
        let imu = self.state.mean.imu;
        let g = Vector3::new(T::zero(), T::zero(), -self.config.gravity_mps2);
        let dt = duration_s(last.t_ns, sample.t_ns);
        let at = if self.config.first_estimate_jacobians { self.state.fej } else { FirstEstimate::of(&imu) };
        // The step and its transition `[Φ | Γ]`: without a shape as before it existed; with one through the
        // corrected rates (module `imu_shape`), `Γ` entering where the shape is estimated.
        let (next, phi, gamma) = match self.state.mean.imu_shape {
            None => {
                let next = propagate_mean(&imu, &last, sample, &g);
                (next, transition(&at, &next, &(sample.acc_body_mps2 - imu.accel_bias_mps2), dt, &g), None)
            }
            Some(shape) => {
                let inv = shape.inverses().ok_or(MsckfError::Numerical)?;
                let (ra, rb) = (shape.correct(&inv, &last, &imu), shape.correct(&inv, sample, &imu));
                let rates_a = (&ra.gyr_body_rps, &ra.acc_body_mps2);
                let next = propagate_rates(&imu, sample.t_ns, dt, rates_a, (&rb.gyr_body_rps, &rb.acc_body_mps2), &g);
                let (phi, gamma) = shaped_transition(&at, &next, &shape, &inv, (&ra, &rb), dt, &g);
                (next, phi, self.layout.imu_shape.as_ref().map(|r| (r.start, gamma)))
            }
        };
        let q = process_noise(&phi, &self.config.imu_noise, dt);
        let dim = self.dim();
        let cov = &mut self.state.cov;
        let p_ii: SMatrix<T, IMU_DIM, IMU_DIM> = cov.fixed_view::<IMU_DIM, IMU_DIM>(0, 0).into_owned();
        // P_II ← [Φ Γ]·P_{IS,IS}·[Φ Γ]ᵀ + Q (Eq. (6.39) with Ψ = [Φ_B Γ_imu]).
        let p_ii = match &gamma {
            None => phi * p_ii * phi.transpose() + q,
            Some((s, gamma)) => {
                let p_is = cov.fixed_view::<IMU_DIM, IMU_SHAPE_DIM>(0, *s).into_owned();
                let p_ss = cov.fixed_view::<IMU_SHAPE_DIM, IMU_SHAPE_DIM>(*s, *s).into_owned();
                let m = phi * p_ii + gamma * p_is.transpose();
                let a_s = phi * p_is + gamma * p_ss;
                m * phi.transpose() + a_s * gamma.transpose() + q
            }
        };
        let finite = |v: &Vector3<T>| v.iter().all(|x| x.is_finite());
        if !(p_ii.iter().all(|x| x.is_finite())
            && next.world_from_body.coords.iter().all(|x| x.is_finite())
            && finite(&next.pos_world_m)
            && finite(&next.vel_world_mps))
        {
            // (Readings of extreme magnitude overflow the step; nothing has changed yet.)
            return Err(MsckfError::Numerical);
        }
        if dim > IMU_DIM {
            let rest = dim - IMU_DIM;
            // work_b[0..15, 0..rest] = Φ · P_IR (+ Γ · P_SR): the new IMU rows outside the IMU block.
            {
                let src = cov.view((0, IMU_DIM), (IMU_DIM, rest));
                let mut dst = self.ws.work_b.view_mut((0, 0), (IMU_DIM, rest));
                dst.gemm(T::one(), &phi, &src, T::zero());
                if let Some((s, gamma)) = &gamma {
                    let src = cov.view((*s, IMU_DIM), (IMU_SHAPE_DIM, rest));
                    dst.gemm(T::one(), gamma, &src, T::one());
                }
            }
            for i in 0..IMU_DIM {
                for j in 0..rest {
                    let v = self.ws.work_b[(i, j)];
                    cov[(i, IMU_DIM + j)] = v;
                    cov[(IMU_DIM + j, i)] = v;
                }
            }
        }
        cov.fixed_view_mut::<IMU_DIM, IMU_DIM>(0, 0).copy_from(&((p_ii + p_ii.transpose()) * c::<T>(0.5)));
        self.state.mean.imu = next;
        self.state.fej = FirstEstimate::of(&next);
        self.state.last_sample = Some(*sample);
        Ok(())
    }

    /// Clones the current IMU pose (Eqs. (6.45)–(6.46)), with the time-offset column when `t_d` is estimated. The
    /// new block goes after the last clone, before the landmarks.
    pub fn augment(&mut self, id: u64) -> Result<(), MsckfError> {
        if self.state.n_clones == N {
            return Err(MsckfError::WindowFull { capacity: N });
        }
        self.abandon_update();
        // Once a frame, before the new block: the global translation's variance out of `P_r` (module `gauge`).
        self.extract_translation_gauge();
        let new = self.layout.dim(self.state.n_clones);
        let dim = self.dim();
        insert_block(&mut self.state.cov, dim, new, 6);
        // (The new block's rows and columns are zero: J·P over all of them is the new rows, overwritten below
        // in the new block by J·P·Jᵀ.)
        let dim = dim + 6;
        let imu = self.state.mean.imu;
        // J: clone θ = θ, clone p = p, both + (ω_w, v)·δt_d.
        let omega_world = imu.world_from_body * self.body_rate();
        let v = imu.vel_world_mps;
        let cov = &mut self.state.cov;
        let work = &mut self.ws.work_b;
        // Rows of the new block: J·P (6 × dim).
        for j in 0..dim {
            for k in 0..6 {
                let mut s = cov[(k, j)];
                if let Some(td) = self.layout.time_offset {
                    let dj = if k < 3 { omega_world[k] } else { v[k - 3] };
                    s += dj * cov[(td, j)];
                }
                work[(k, j)] = s;
            }
        }
        for k in 0..6 {
            for j in 0..dim {
                cov[(new + k, j)] = work[(k, j)];
                cov[(j, new + k)] = work[(k, j)];
            }
        }
        // (The IMU's columns 0..6 and the time offset's are before `new`: unmoved.)
        // J·P·Jᵀ (6 × 6) = (J·P)·Jᵀ.
        for a in 0..6 {
            for b in 0..6 {
                let mut s = work[(a, b)];
                if let Some(td) = self.layout.time_offset {
                    let db = if b < 3 { omega_world[b] } else { v[b - 3] };
                    s += work[(a, td)] * db;
                }
                cov[(new + a, new + b)] = s;
            }
        }
        for a in 0..6 {
            for b in 0..a {
                let m = (cov[(new + a, new + b)] + cov[(new + b, new + a)]) * c::<T>(0.5);
                cov[(new + a, new + b)] = m;
                cov[(new + b, new + a)] = m;
            }
        }
        let pose = Isometry3::from_parts(Translation3::from(imu.pos_world_m), imu.world_from_body);
        // The clone's first estimate is the IMU state's at this time (an update may have run since the
        // propagation), so that both are linearised at the same point.
        let fej = &self.state.fej;
        let first = Isometry3::from_parts(Translation3::from(fej.pos_world_m), fej.world_from_body);
        self.state.mean.clones[self.state.n_clones] =
            Some(ClonedPose { id, t_ns: imu.t_ns, world_from_body: pose, first_estimate: first });
        self.state.n_clones += 1;
        Ok(())
    }

    /// Removes the oldest clone from the state and covariance (Sec. 6.6). No-op without clones.
    /// Anchored landmarks of that clone move to the newest clone first (module
    /// [`landmark`](super::landmark)); returns how many moved and how many could not and were marginalised.
    pub fn marginalize_oldest(&mut self) -> AnchorChanges {
        let n = self.state.n_clones;
        if n == 0 {
            return AnchorChanges::default();
        }
        self.abandon_update();
        // Anchored landmarks of the oldest clone move to the newest first (module `landmark`).
        let changes = self.reanchor_from_oldest();
        let dim = self.dim();
        remove_block(&mut self.state.cov, dim, self.layout.clones_start, 6);
        let clones = &mut self.state.mean.clones;
        clones.copy_within(1..n, 0);
        clones[n - 1] = None;
        self.state.n_clones -= 1;
        changes
    }

    /// The estimated body rate `ω̂` at the last sample (zero before the first): `ω_m − b̂_g`, or through the IMU
    /// shape (Eq. (6.8)).
    pub fn body_rate(&self) -> Vector3<T> {
        let imu = &self.state.mean.imu;
        let Some(last) = self.state.last_sample else {
            return Vector3::zeros();
        };
        match self.state.mean.imu_shape.and_then(|m| m.inverses().map(|inv| (m, inv))) {
            Some((shape, inv)) => shape.correct(&inv, &last, imu).gyr_body_rps,
            None => last.gyr_body_rps - imu.gyro_bias_rps,
        }
    }

    /// The IMU's shape matrices: the estimate when they are estimated, those given, or `None` for the ideal IMU.
    pub fn imu_shape(&self) -> Option<&ImuShape<T>> {
        self.state.mean.imu_shape.as_ref()
    }

    pub(super) fn clone_index(&self, id: u64) -> Option<usize> {
        self.clones().position(|c| c.id == id)
    }
}
