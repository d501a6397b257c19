//! A start in motion: the initial state of a sensor that is already moving, from a short window of images and
//! IMU samples. Beyond Shelley 2014, whose filter starts at rest or from a given state; the same two steps as the
//! dynamic initialisers of VINS-Mono and OpenVINS (a linear solve, then a small maximum-likelihood refinement),
//! written for this crate's filter, in the no_std core with fixed capacities (`F` features, `K` images).
//!
//! The unknowns are expressed in the frame `B₀` of the body at the first IMU sample given (time `t₀`): the
//! velocity `v₀`, the gravity vector `g₀` (its norm is known), a correction `δb` of the gyro bias, and the features'
//! positions `f_j`. The IMU, integrated from `t₀` with gravity left out ([`propagate_mean`](crate::msckf::propagation::propagate_mean) with `g = 0`), gives
//! each image `k` at `t_k` its rotation `R_k = R_{B₀B_k}`, its double integral `α_k` and the Jacobian `J_k` of the
//! rotation with respect to the gyro bias (`R_k(b + δb) ≈ R_k(b)·Exp(−J_k δb)`, Forster et al. 2017, Eq. (44));
//! the body's position is then `p_k = v₀ t_k + ½ g₀ t_k² + α_k`.
//!
//! 1. **Linear solve.** A feature of bearing `b = R_k R_BC x̄` (x̄ the undistorted normalised point) lies on the
//!    ray from the camera centre `c_k = p_k + R_k p_BC`: `[b]×(f_j − c_k) = 0`, linear in `(f_j, v₀, g₀)`. Each
//!    feature is eliminated (a 3×3 Schur complement), which leaves a 6×6 system in `(v₀, g₀)`; its rows are
//!    weighted by each feature's depth from a first pass (so the residuals are in pixels), outlying features are
//!    dropped, and `|g₀| = g` is imposed exactly (a quadratic on the sphere: the secular equation).
//! 2. **Refinement.** Gauss–Newton on the reprojection errors (pixel noise σ) over `(v₀, g₀ on the sphere, δb,
//!    f_j)`, features eliminated again; its 8×8 reduced information gives the standard deviations of the start.
//!
//! The start is refused, with the reason, when the window does not make it observable: too few images or
//! features with parallax, a singular system, or standard deviations of the tilt or velocity above the limits
//! ([`MotionStartConfig`]). The accelerometer bias is taken as zero (it is nearly inseparable from the tilt over a
//! second); `α_k` depends on the gyro bias to first order (`∂α_k/∂b`, integrated beside `J_k`).
//!
//! The window works in `f64` whatever the caller's `T` (its inputs are widened as they arrive; soft-float on a
//! Cortex-M4F): each feature's Schur complement cancels to a few digits, too few in `f32`.
//!
//! Parts (private modules): `window` (the IMU integration, the images and features, the solve), `linear` (step 1),
//! `refine` (step 2).
//!
//! The result is the state at `t₀` in a world frame whose z axis is up (ENU, gravity `−g·z`) and whose heading
//! and origin are the body's at `t₀` (neither is observable).

use core::marker::PhantomData;

use nalgebra::{Isometry3, Matrix3, Translation3, Vector2, Vector3};

use super::propagation::ImuState;
use super::vio::Frame;
use crate::camera::PinholeRadTan;
use crate::imu::ImuSample;
use crate::{c, ConfigError, Real};

mod linear;
mod refine;
#[cfg(test)]
mod tests;
mod window;

/// Settings of the start in motion.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct MotionStartConfig<T> {
    /// Span of the images used, from the first, s. Default 1.0.
    pub window_s: T,
    /// Fewest images. Default 5.
    pub min_images: usize,
    /// Fewest features used (seen in at least [`min_observations`](Self::min_observations) images, with
    /// [`min_parallax_rad`](Self::min_parallax_rad)). Default 15.
    pub min_features: usize,
    /// Fewest observations of a feature for it to be used. Default 3.
    pub min_observations: usize,
    /// Smallest angle between a feature's bearings (rotation removed) for it to be used, rad. Default 0.01.
    pub min_parallax_rad: T,
    /// Largest standard deviation of the gravity direction (the tilt) accepted, rad. Default 0.01 (0.57°).
    pub max_tilt_std_rad: T,
    /// Largest standard deviation of the velocity (any axis) accepted, m/s. Default 0.05.
    pub max_velocity_std_mps: T,
    /// Levenberg–Marquardt iterations of the refinement (each pass), at most. Default 50.
    pub iterations: usize,
}

impl<T: Real> Default for MotionStartConfig<T> {
    fn default() -> Self {
        MotionStartConfig {
            window_s: c(1.0),
            min_images: 5,
            min_features: 15,
            min_observations: 3,
            min_parallax_rad: c(0.01),
            max_tilt_std_rad: c(0.01),
            max_velocity_std_mps: c(0.05),
            iterations: 50,
        }
    }
}

impl<T: Real + Into<f64>> MotionStartConfig<T> {
    /// The same settings in another scalar type.
    pub fn cast<U: Real>(&self) -> MotionStartConfig<U> {
        MotionStartConfig {
            window_s: crate::cast(self.window_s),
            min_images: self.min_images,
            min_features: self.min_features,
            min_observations: self.min_observations,
            min_parallax_rad: crate::cast(self.min_parallax_rad),
            max_tilt_std_rad: crate::cast(self.max_tilt_std_rad),
            max_velocity_std_mps: crate::cast(self.max_velocity_std_mps),
            iterations: self.iterations,
        }
    }
}

impl<T: Real> MotionStartConfig<T> {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = |v: T, field: &'static str| {
            if v > T::zero() && v.is_finite() {
                Ok(())
            } else {
                Err(ConfigError { field, requirement: "finite and positive" })
            }
        };
        positive(self.window_s, "motion_start.window_s")?;
        positive(self.min_parallax_rad, "motion_start.min_parallax_rad")?;
        positive(self.max_tilt_std_rad, "motion_start.max_tilt_std_rad")?;
        positive(self.max_velocity_std_mps, "motion_start.max_velocity_std_mps")?;
        if self.min_images < 3 {
            return Err(ConfigError { field: "motion_start.min_images", requirement: "at least 3" });
        }
        if self.min_observations < 3 {
            return Err(ConfigError { field: "motion_start.min_observations", requirement: "at least 3" });
        }
        if self.min_features < 3 {
            return Err(ConfigError { field: "motion_start.min_features", requirement: "at least 3" });
        }
        Ok(())
    }
}

/// What went wrong, or why the window does not give a start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionStartError {
    /// A setting is out of range.
    Config(ConfigError),
    /// An IMU sample not after the previous one, or not finite.
    BadImu,
    /// An image not inside the span of the IMU samples given (the samples through the first one after it must
    /// have been given, and at most [`RING`] since), or before the previous image.
    ImageOutOfOrder,
    /// The window holds its `K` images, or spans [`MotionStartConfig::window_s`]: solve it.
    WindowFull,
    /// Fewer images than [`MotionStartConfig::min_images`].
    TooFewImages(usize),
    /// Fewer usable features than [`MotionStartConfig::min_features`].
    TooFewFeatures(usize),
    /// The system in velocity and gravity is singular (no acceleration, or no parallax).
    Singular,
    /// The gravity direction is too uncertain (σ in rad).
    TiltUncertain(f64),
    /// The velocity is too uncertain (largest σ in m/s).
    VelocityUncertain(f64),
}

impl core::fmt::Display for MotionStartError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            MotionStartError::Config(e) => write!(f, "{e}"),
            MotionStartError::BadImu => f.write_str("an IMU sample is not finite or not after the previous one"),
            MotionStartError::ImageOutOfOrder => f.write_str("an image is outside the span of the IMU samples given"),
            MotionStartError::WindowFull => f.write_str("the window is full"),
            MotionStartError::TooFewImages(n) => write!(f, "{n} images in the window, too few"),
            MotionStartError::TooFewFeatures(n) => write!(f, "{n} features with parallax in the window, too few"),
            MotionStartError::Singular => {
                f.write_str("velocity and gravity are not observable (no acceleration or parallax)")
            }
            MotionStartError::TiltUncertain(s) => {
                write!(f, "the gravity direction is uncertain by {:.2} deg, over the limit", s.to_degrees())
            }
            MotionStartError::VelocityUncertain(s) => {
                write!(f, "the velocity is uncertain by {s:.3} m/s, over the limit")
            }
        }
    }
}

/// IMU states kept for images that arrive after later samples.
pub const RING: usize = 16;

/// The result: the state at `t₀` and what it rests on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionStartSolution<T: Real> {
    /// The state at `t₀` (world frame: module documentation), the accelerometer bias zero.
    pub imu: ImuState<T>,
    /// Standard deviation of the gravity direction, rad (largest of its two axes).
    pub tilt_std_rad: T,
    /// Standard deviation of the velocity, m/s (largest axis).
    pub velocity_std_mps: T,
    /// Standard deviation of the gyro bias, rad/s (largest axis).
    pub gyro_bias_std_rps: T,
    /// The norm of gravity the linear solve found before it was imposed, m/s² (a check of the scale).
    pub unconstrained_gravity_mps2: T,
    /// Features used.
    pub features: usize,
    /// Images used.
    pub images: usize,
    /// RMS reprojection error after the refinement, px.
    pub rms_px: T,
    /// Gauss–Newton iterations run.
    pub iterations: usize,
}

#[derive(Debug, Clone, Copy)]
struct Entry<T: Real> {
    sample: ImuSample<T>,
    state: ImuState<T>,
    /// `∂θ/∂b` (the rotation's right perturbation), `∂β/∂b`, `∂α/∂b`.
    jac_bias: Matrix3<T>,
    jac_vel: Matrix3<T>,
    jac_pos: Matrix3<T>,
}

#[derive(Debug, Clone, Copy)]
struct Image<T: Real> {
    t_s: T,
    body0_from_body: Matrix3<T>,
    alpha: Vector3<T>,
    jac_bias: Matrix3<T>,
    jac_alpha: Matrix3<T>,
}

#[derive(Debug, Clone, Copy)]
struct Feature<T: Real, const K: usize> {
    id: u64,
    n: usize,
    image: [u8; K],
    xy: [Vector2<T>; K],
}

/// The window in its working precision (`f64` in [`MotionStart`]).
#[derive(Debug, Clone)]
struct Window<T: Real, const F: usize, const K: usize> {
    config: MotionStartConfig<T>,
    camera: PinholeRadTan<T>,
    imu_from_cam: Isometry3<T>,
    time_offset_s: T,
    gravity_mps2: T,
    pixel_noise_px: T,
    gyro_bias_rps: Vector3<T>,
    ring: [Option<Entry<T>>; RING],
    n_ring: usize,
    t0_ns: Option<i64>,
    images: [Image<T>; K],
    n_images: usize,
    features: [Feature<T, K>; F],
    n_features: usize,
    /// Observations not stored: the feature table was full, or the pixel could not be undistorted.
    dropped: usize,
}

/// The start in motion (module documentation) over at most `F` features and `K ≤ 255` images, called in `T`.
#[derive(Debug, Clone)]
pub struct MotionStart<T: Real, const F: usize, const K: usize> {
    window: Window<f64, F, K>,
    scalar: PhantomData<T>,
}

impl<T: Real + Into<f64>, const F: usize, const K: usize> MotionStart<T, F, K> {
    /// An empty window for a camera (`camera`, `imu_from_cam`, time offset `t_imu = t_cam + t_d`), gravity's norm,
    /// the pixel noise and the gyro bias to start from.
    pub fn new(
        config: MotionStartConfig<T>,
        camera: PinholeRadTan<T>,
        imu_from_cam: Isometry3<T>,
        time_offset_s: T,
        gravity_mps2: T,
        pixel_noise_px: T,
        gyro_bias_rps: Vector3<T>,
    ) -> Result<Self, MotionStartError> {
        let imu_from_cam = Isometry3::from_parts(
            Translation3::from(wide(&imu_from_cam.translation.vector)),
            crate::cast_rotation(&imu_from_cam.rotation),
        );
        let window = Window::new(
            config.cast(),
            camera.cast(),
            imu_from_cam,
            time_offset_s.into(),
            gravity_mps2.into(),
            pixel_noise_px.into(),
            wide(&gyro_bias_rps),
        )?;
        Ok(MotionStart { window, scalar: PhantomData })
    }

    /// Images held.
    pub fn images(&self) -> usize {
        self.window.n_images
    }

    /// The time `t₀` of the state a solution gives (the first IMU sample), ns.
    pub fn t0_ns(&self) -> Option<i64> {
        self.window.t0_ns
    }

    /// Observations not stored: the feature table was full, or the pixel could not be undistorted.
    pub fn dropped(&self) -> usize {
        self.window.dropped
    }

    /// Integrates one IMU sample (after the previous one, finite).
    pub fn propagate(&mut self, sample: &ImuSample<T>) -> Result<(), MotionStartError> {
        let sample = ImuSample {
            t_ns: sample.t_ns,
            gyr_body_rps: wide(&sample.gyr_body_rps),
            acc_body_mps2: wide(&sample.acc_body_mps2),
        };
        self.window.propagate(&sample)
    }

    /// Adds one image (its time on the camera clock, its observations); [`MotionStartError::WindowFull`] once
    /// the window holds `K` images or spans [`MotionStartConfig::window_s`] (the image is not added).
    pub fn add_frame(&mut self, frame: &Frame<'_, T>) -> Result<(), MotionStartError> {
        let observations = frame.observations.iter().map(|o| (o.feature_id, o.uv_px.map(Into::<f64>::into)));
        self.window.add_frame(frame.t_cam_ns, observations)
    }

    /// Solves the window (module documentation).
    pub fn solve(&self) -> Result<MotionStartSolution<T>, MotionStartError> {
        let s = self.window.solve()?;
        let t = |v: f64| -> T { c(v) };
        Ok(MotionStartSolution {
            imu: s.imu.cast(),
            tilt_std_rad: t(s.tilt_std_rad),
            velocity_std_mps: t(s.velocity_std_mps),
            gyro_bias_std_rps: t(s.gyro_bias_std_rps),
            unconstrained_gravity_mps2: t(s.unconstrained_gravity_mps2),
            features: s.features,
            images: s.images,
            rms_px: t(s.rms_px),
            iterations: s.iterations,
        })
    }
}

fn wide<T: Real + Into<f64>>(v: &Vector3<T>) -> Vector3<f64> {
    v.map(Into::into)
}
