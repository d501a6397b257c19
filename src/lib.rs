//! # liefuse
//!
//! Attitude and pose estimation and sensor calibration on Lie groups, written so that one code base runs on a
//! Cortex-M microcontroller, on a desktop replaying logs, and from Python.
//!
//! With default features the crate is `#![no_std]` and allocates nothing: every matrix is a fixed-size nalgebra
//! matrix and every filter state lives inline in its struct. The feature `std` adds what needs an operating system.
//!
//! ## Modules
//!
//! - [`imu`]: the IMU sample (integer nanosecond clock) and noise densities that every estimator shares.
//! - [`lie`]: the groups SO(3) and SE(3): exp, log, hat/vee, adjoints, left and right Jacobians and inverses.
//! - [`attitude`]: the intrinsic unscented Kalman filter on SO(3)×R³ of Kang 2018 (orientation and gyro bias),
//!   whose measurement is the solution of Wahba's problem with its analytic covariance.
//! - [`camera`]: the pinhole camera with radial–tangential distortion.
//! - [`msckf`]: the MSCKF of Shelley 2014 (monocular visual-inertial odometry with online calibration of the
//!   camera–IMU pose and time offset, the camera model and the IMU's shape matrices).
//! - [`pose_ekf`]: the vision-inertial EKF of Hol 2008 (22 states, IMU as a measurement, 2D/3D correspondences of
//!   a known scene).
//! - [`calib`]: sensor calibration: two-frame `A_i·X = Y·B_i` calibration on SE(3) by the local geometric and
//!   stochastic global algorithms of Kang 2018, and the calibration theory and algorithms of Hol 2008 Ch. 5–6.
//!
//! - [`glam`] (feature `glam`): conversions to and from glam types.
//! - [`replay`] (feature `mcap`): MCAP log replay, ROS 2 and JSON messages in, estimates out.
//! - [`vio`] (feature `std`): the VIO file formats, the trajectory spline and the simulator.
//!
//! ## Conventions
//!
//! These hold everywhere in the crate; function docs refer back here instead of repeating them.
//!
//! - **Quaternions** are Hamilton quaternions (`i·j = k`), stored and exchanged **w first** `(w, x, y, z)`.
//!   A quaternion named `a_from_b` maps coordinates in frame `b` to frame `a`: `p_a = a_from_b · p_b`.
//!   The attitude estimate is `world_from_body`, i.e. **body-to-world**.
//! - **World frame** for attitude is **ENU**: x east, y north, z up. At rest an accelerometer measures the
//!   specific force `+g·e_z` expressed in the body frame; the horizontal part of the magnetic field points north.
//! - **Perturbations.** Group elements are perturbed on the **left** (world frame), as in the thesis of Kang:
//!   `R = Exp(δθ)·R̂` and `b = b̂ + δb` (right-invariant error, Kang 2018 Eq. (2.3.8)). The error-state order of
//!   the attitude UKF is `[δθ, δb_g]` (6-vector). Functions that take or return Jacobians say which side they
//!   perturb. `Exp`/`Log` are the maps between R³ (or R⁶) and the group.
//! - **Tangent order of SE(3)** is `(ω, v)`: rotation first, as in Kang 2018 Eq. (2.2.6).
//! - **Units** are SI: seconds, rad, rad/s, m/s², and the magnetometer in any unit (only its direction and the
//!   ratio of its norm to the reference norm are used). Noise is given as densities (per √Hz) so that a tuning does
//!   not depend on the sample rate.
//! - **Names** carry frames and clocks: `world_from_body`, `gyr_body_rps`, `t_ns`, `dt_s`.
//! - **Clocks** are integer nanoseconds (`t_ns: i64`, [`imu`]); intervals are scalars from consecutive times.
//! - **Scalars**: everything is generic over [`Real`], implemented for `f32` and `f64`.
//!
//! ## References
//!
//! - \[Kang18\] D. Kang, *Geometric Algorithms for Sensor Fusion: From Calibration to State Estimation*, PhD thesis,
//!   Seoul National University, 2018. Equation numbers `(c.s.n)` in this crate refer to it unless said otherwise.
//! - \[Sola18\] J. Solà, J. Deray, D. Atchuthan, *A micro Lie theory for state estimation in robotics*,
//!   arXiv:1812.01537, 2018.
//! - \[Barfoot17\] T. D. Barfoot, *State Estimation for Robotics*, Cambridge University Press, 2017.
//! - \[Markley88\] F. L. Markley, *Attitude determination using vector observations and the singular value
//!   decomposition*, J. Astronautical Sciences 36(3), 1988.
//! - \[Shuster81\] M. D. Shuster, S. D. Oh, *Three-axis attitude determination from vector observations*,
//!   J. Guidance and Control 4(1), 1981.
//! - \[Shelley14\] M. A. Shelley, *Monocular Visual Inertial Odometry on a Mobile Device*, Master's thesis, TU
//!   München, 2014. The MSCKF modules cite its equations.
//! - \[Bucy68\] R. S. Bucy, P. D. Joseph, *Filtering for Stochastic Processes with Applications to Guidance*, 1968
//!   (the Joseph form of the covariance update).
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

pub mod attitude;
pub mod calib;
pub mod camera;
mod config;
#[cfg(feature = "glam")]
#[path = "interop_glam.rs"]
pub mod glam;
pub mod imu;
pub mod lie;
mod linalg;
pub mod msckf;
pub mod pose_ekf;
#[cfg(feature = "mcap")]
pub mod replay;
#[cfg(feature = "serde")]
mod serde_array;
mod trig;
#[cfg(feature = "std")]
pub mod vio;
pub mod vision;

pub use config::ConfigError;
pub use nalgebra;

/// The scalar types the crate is generic over: `f32` and `f64`.
///
/// It is sealed: the numerical thresholds of the crate are chosen for IEEE single and double precision.
pub trait Real: nalgebra::RealField + Copy + sealed::Sealed {
    /// `√ε`, a threshold used to switch to series expansions.
    fn sqrt_eps() -> Self;
    /// `ε^(1/4)`, a threshold for expansions whose closed form loses `ε/θ²`.
    fn eps_quarter() -> Self;
    /// The angle (rad) below which the series of [`lie::so3::exp`] and [`lie::so3::log`] are accurate to
    /// rounding; they replace the trigonometric functions there, which is most of the time in a filter.
    fn series_angle() -> Self;
}

impl Real for f32 {
    fn sqrt_eps() -> Self {
        3.452_669_8e-4
    }
    fn eps_quarter() -> Self {
        1.858_136e-2
    }
    fn series_angle() -> Self {
        0.5
    }
}

impl Real for f64 {
    fn sqrt_eps() -> Self {
        1.490_116_119_384_765_6e-8
    }
    fn eps_quarter() -> Self {
        1.220_703_125e-4
    }
    fn series_angle() -> Self {
        0.2
    }
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

/// Converts a value of one scalar type to another (through `f64`: exact from `f32`, rounded to `f32`).
#[inline(always)]
pub(crate) fn cast<T: Real + Into<f64>, U: Real>(x: T) -> U {
    c(x.into())
}

/// A unit quaternion in another scalar type, renormalised (its norm may round off one).
pub(crate) fn cast_rotation<T: Real + Into<f64>, U: Real>(
    q: &nalgebra::UnitQuaternion<T>,
) -> nalgebra::UnitQuaternion<U> {
    let q = q.quaternion();
    nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(cast(q.w), cast(q.i), cast(q.j), cast(q.k)))
}

/// Converts an `f64` constant to the scalar type `T` (exact for `f64`, rounded for `f32`).
#[inline(always)]
pub(crate) fn c<T: Real>(x: f64) -> T {
    nalgebra::convert(x)
}
