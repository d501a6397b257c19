//! The settings of a run ([`RunOptions`], feature `std`): the estimator's policy and calibration blocks, how it
//! starts ([`StartMode`]) and in which scalar type ([`Precision`]), as `liefuse vio --config` and Python's
//! `liefuse.vio.run(**options)` give them. Re-exported by [`run`](super::run).

use std::fmt;

use super::files::Dataset;
#[cfg(doc)]
use super::run::{motion_start, static_start, MAX_DIM_CALIBRATION, MAX_LANDMARKS};
use crate::msckf::filter::{InitialStd, IterationConfig, MsckfConfig, RollingShutter};
use crate::msckf::landmark::LandmarkParametrization;
use crate::msckf::measurement::TriangulationConfig;
use crate::msckf::motion_start::MotionStartConfig;
use crate::msckf::vio::{VioConfig, ZeroVelocityConfig};

/// Settings of a run: the estimator's policy (the camera, noise and gravity come from `camera.yaml`).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct RunOptions {
    /// [`VioConfig::window`]. Default 11.
    pub window: usize,
    /// [`VioConfig::min_track_length`]. Default 3.
    pub min_track_length: usize,
    /// Estimate the camera–IMU extrinsics. Default true.
    pub estimate_extrinsics: bool,
    /// [`MsckfConfig::extrinsic_rotation_fixed`]: with the extrinsics estimated, the translation only. Default
    /// false.
    pub extrinsic_rotation_fixed: bool,
    /// Estimate the time offset. Default true.
    pub estimate_time_offset: bool,
    /// Estimate the focal lengths and principal point ([`MsckfConfig::estimate_intrinsics`]). Default false.
    pub estimate_intrinsics: bool,
    /// Estimate the distortion ([`MsckfConfig::estimate_distortion`]). Default false.
    pub estimate_distortion: bool,
    /// Estimate the IMU's shape matrices ([`MsckfConfig::estimate_imu_shape`]), from `camera.yaml`'s `imu_shape` or the
    /// ideal IMU. Default false.
    pub estimate_imu_shape: bool,
    /// Estimate the rolling shutter's readout time ([`RollingShutter::estimate_readout_time`]), from
    /// [`RunOptions::readout_time_s`]. Default false.
    pub estimate_readout_time: bool,
    /// The readout time given (fixed, or the start of its estimate), s; `None`: `camera.yaml`'s
    /// `readout_time_s` (0, a global shutter, when it has none). A rolling shutter is modelled
    /// ([`MsckfConfig::rolling_shutter`]) when the readout time is estimated or not zero. Default `None`.
    pub readout_time_s: Option<f64>,
    /// Initial standard deviations. Default [`InitialStd::openvins_sim`].
    pub initial_std: InitialStd<f64>,
    /// Draw the initial error from the initial covariance with this seed (for consistency tests: a filter
    /// started exactly at the truth with a non-zero covariance reports an unobservable error it never has).
    /// Default `None`: start at the true state, as OpenVINS's simulation does. Only a start from the ground truth
    /// ([`StartMode::Truth`]) is perturbed: a start at rest or in motion is an estimate with its own error.
    pub initial_error_seed: Option<u64>,
    /// First-estimate Jacobians ([`MsckfConfig::first_estimate_jacobians`]). Default true.
    pub first_estimate_jacobians: bool,
    /// [`MsckfConfig::translation_gauge`]. Default true.
    pub translation_gauge: bool,
    /// [`MsckfConfig::joseph_form`]. Default true.
    pub joseph_form: bool,
    /// Iterated updates ([`VioConfig::iteration`] with the [`IterationConfig`] defaults). Default true.
    pub iterated_update: bool,
    /// Zero-velocity updates at standstills ([`VioConfig::zero_velocity`]). Default true.
    pub zero_velocity: bool,
    /// [`VioConfig::first_update_clones`]. Default `None`.
    pub first_update_clones: Option<usize>,
    /// [`VioConfig::max_tracks_per_update`]. Default `None`.
    pub max_tracks_per_update: Option<usize>,
    /// [`VioConfig::max_landmarks`], at most [`MAX_LANDMARKS`]. Default 0 (the pure MSCKF).
    pub landmarks: usize,
    /// [`VioConfig::max_landmark_updates`]. Default `None`.
    pub max_landmark_updates: Option<usize>,
    /// [`MsckfConfig::landmark_parametrization`]. Default global XYZ.
    pub landmark_parametrization: LandmarkParametrization,
    /// The estimator's scalar type: `F64` (default), or `F32` as on a microcontroller (the same capacities).
    pub precision: Precision,
    /// How the run finds its initial state. Default [`StartMode::Auto`].
    pub start: StartMode,
    /// Leave out the data (IMU, images, ground truth) of the first this many seconds (from the first IMU
    /// sample): to start a recording where it is in motion. Default 0.
    pub skip_s: f64,
    /// The start in motion's settings ([`StartMode::Motion`]).
    pub motion_start: MotionStartConfig<f64>,
}

/// How a run finds its initial state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum StartMode {
    /// From the ground truth when the folder has one; else at rest when the data begin at rest; else in motion.
    #[default]
    Auto,
    /// From the ground truth (the true state at its first row).
    Truth,
    /// At rest ([`static_start`]): the data must begin with the sensor still.
    Rest,
    /// In motion ([`motion_start`]): from the first window of images and IMU samples that makes the state
    /// observable.
    Motion,
}

impl fmt::Display for StartMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            StartMode::Auto => "auto",
            StartMode::Truth => "truth",
            StartMode::Rest => "rest",
            StartMode::Motion => "motion",
        })
    }
}

/// The scalar type a run's estimator computes in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum Precision {
    /// `f64`.
    #[default]
    F64,
    /// `f32`.
    F32,
}

impl Default for RunOptions {
    fn default() -> Self {
        let v = VioConfig::<f64>::default();
        RunOptions {
            window: v.window,
            min_track_length: v.min_track_length,
            estimate_extrinsics: v.msckf.estimate_extrinsics,
            extrinsic_rotation_fixed: v.msckf.extrinsic_rotation_fixed,
            estimate_time_offset: v.msckf.estimate_time_offset,
            estimate_intrinsics: v.msckf.estimate_intrinsics,
            estimate_distortion: v.msckf.estimate_distortion,
            estimate_imu_shape: v.msckf.estimate_imu_shape,
            estimate_readout_time: false,
            readout_time_s: None,
            initial_std: v.initial_std,
            initial_error_seed: None,
            first_estimate_jacobians: v.msckf.first_estimate_jacobians,
            translation_gauge: v.msckf.translation_gauge,
            joseph_form: v.msckf.joseph_form,
            iterated_update: true,
            zero_velocity: v.zero_velocity.is_some(),
            first_update_clones: v.first_update_clones,
            max_tracks_per_update: v.max_tracks_per_update,
            landmarks: v.max_landmarks,
            max_landmark_updates: v.max_landmark_updates,
            landmark_parametrization: v.msckf.landmark_parametrization,
            precision: Precision::F64,
            start: StartMode::Auto,
            skip_s: 0.0,
            motion_start: MotionStartConfig::default(),
        }
    }
}

impl RunOptions {
    /// Estimates exactly the calibration blocks of `list`, a comma-separated subset of `imu` (the shape matrices),
    /// `intrinsics`, `distortion`, `extrinsics` (rotation and translation), `extrinsic-translation` (the
    /// translation alone, as Shelley 2014), `time-offset` and `rolling-shutter` (the readout time; `none` or an
    /// empty list: none); an unknown name is refused and nothing changes.
    pub fn calibrate(&mut self, list: &str) -> Result<(), String> {
        let mut blocks = [false; 7];
        const NAMES: [&str; 7] = [
            "extrinsics",
            "time-offset",
            "intrinsics",
            "distortion",
            "imu",
            "extrinsic-translation",
            "rolling-shutter",
        ];
        for name in list.split(',').map(str::trim).filter(|n| !n.is_empty() && *n != "none") {
            let Some(k) = NAMES.iter().position(|n| *n == name) else {
                return Err(format!("{name:?} is not a calibration block (give a subset of {})", NAMES.join(", ")));
            };
            blocks[k] = true;
        }
        let [rotation_and_translation, time_offset, intrinsics, distortion, imu, translation, readout] = blocks;
        self.estimate_extrinsics = rotation_and_translation || translation;
        self.extrinsic_rotation_fixed = translation && !rotation_and_translation;
        self.estimate_time_offset = time_offset;
        self.estimate_intrinsics = intrinsics;
        self.estimate_distortion = distortion;
        self.estimate_imu_shape = imu;
        self.estimate_readout_time = readout;
        Ok(())
    }

    /// Whether a block beyond the extrinsics and the time offset (camera model, IMU shape, a rolling shutter) is
    /// in the state for `dataset`: the run then needs the capacity [`MAX_DIM_CALIBRATION`].
    pub fn calibrates_sensors(&self, dataset: &Dataset) -> bool {
        self.estimate_intrinsics
            || self.estimate_distortion
            || self.estimate_imu_shape
            || self.rolling_shutter(dataset).is_some()
    }

    /// The rolling shutter the estimator models for `dataset` (see [`RunOptions::readout_time_s`]).
    pub fn rolling_shutter(&self, dataset: &Dataset) -> Option<RollingShutter<f64>> {
        let readout_time_s = self.readout_time_s.unwrap_or(dataset.camera.readout_time_s);
        (self.estimate_readout_time || readout_time_s != 0.0).then_some(RollingShutter {
            readout_time_s,
            rows: dataset.camera.image_height,
            estimate_readout_time: self.estimate_readout_time,
        })
    }

    /// The estimator's settings for a dataset.
    pub fn vio_config(&self, dataset: &Dataset) -> VioConfig<f64> {
        let cam = &dataset.camera;
        VioConfig {
            msckf: MsckfConfig {
                imu_noise: cam.imu,
                gravity_mps2: cam.gravity_mps2,
                pixel_noise_px: cam.pixel_noise_px,
                estimate_extrinsics: self.estimate_extrinsics,
                extrinsic_rotation_fixed: self.extrinsic_rotation_fixed,
                estimate_time_offset: self.estimate_time_offset,
                estimate_intrinsics: self.estimate_intrinsics,
                estimate_distortion: self.estimate_distortion,
                estimate_imu_shape: self.estimate_imu_shape,
                imu_shape: cam.imu_shape,
                chi2_gate: true,
                triangulation: TriangulationConfig::default(),
                first_estimate_jacobians: self.first_estimate_jacobians,
                translation_gauge: self.translation_gauge,
                joseph_form: self.joseph_form,
                landmark_parametrization: self.landmark_parametrization,
                rolling_shutter: self.rolling_shutter(dataset),
            },
            camera: cam.camera,
            initial_std: self.initial_std,
            window: self.window,
            min_track_length: self.min_track_length,
            iteration: IterationConfig {
                max_iterations: if self.iterated_update { IterationConfig::<f64>::default().max_iterations } else { 1 },
                ..IterationConfig::default()
            },
            zero_velocity: self.zero_velocity.then(ZeroVelocityConfig::default),
            first_update_clones: self.first_update_clones,
            max_tracks_per_update: self.max_tracks_per_update,
            max_landmarks: self.landmarks,
            max_landmark_updates: self.max_landmark_updates,
            ..VioConfig::default()
        }
    }
}
