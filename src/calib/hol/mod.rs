//! The calibration theory of \[Hol08\] (J. D. Hol, *Pose Estimation and Calibration Algorithms for Vision and
//! Inertial Sensors*, Licentiate thesis, Linköping 2008) Ch. 5, and its algorithms of Ch. 6 that need no filter.
//!
//! - [`gls`]: Theorem 5.1, generalised least squares with the covariance (5.8) and the variance estimates
//!   (5.10)–(5.11).
//! - [`rotation`]: Theorem 5.2 (rotation from paired vectors, Jacobians (5.17), covariance (5.19)) and Theorem 5.3
//!   (rotations of `A_t X = Z B_t`, Jacobians (5.30), covariance (5.33)).
//! - [`algorithms`]: Algorithm 6.1 (camera–IMU rotation from static poses), 6.3 (a tracker against a reference,
//!   also [`crate::calib::axyb::hand_eye_hol`]) and 6.4 (IMU against IMU).
//! - [`planar`]: the pose of a planar target from one image (the reduced problem of Sec. 3.2.2).
//! - [`quaternion`]: the algebra of App. A and B on `(q0, q1, q2, q3)` 4-vectors (Hamilton, scalar first, as in the
//!   rest of the crate).
//!
//! Corrections of the printed thesis (the digest's §9.6) applied here: (5.30) with `σ1 I8` (not `I16`) and the
//! proof's `D_A B`, for the unit quaternions (×√2 of the printed eigenvector Jacobians); (5.32a) with `/8`;
//! Algorithm 6.4 step 3 by Theorem 5.1 (not 5.2); Algorithm 6.3's `q^{rw}` is `q^{re}`; and the sign of (5.27),
//! which (5.26) fixes as `[−R^{ab}_t  I]`.
//!
//! `no_std`, fixed size, no allocation and no buffer of pairs (the `_by` forms make each pair on demand; Theorem
//! 5.3 keeps one sign per pair, at most [`rotation::MAX_AXZB_PAIRS`]); f32 and f64.

use core::fmt;

pub mod algorithms;
pub mod gls;
pub mod planar;
pub mod quaternion;
pub mod rotation;

pub use algorithms::{
    camera_imu_rotation_static, hand_eye, imu_to_imu, HandEye, ImuPairSample, ImuToImu, PoseNoise, StaticRotation,
};
pub use gls::{Gls, GlsSolution};
pub use planar::{planar_pose, PlanarPose};
pub use rotation::{
    rotation_axzb, rotation_axzb_by, rotation_from_vectors, rotation_from_vectors_by, AxzbRotation, QuaternionPair,
    VectorPair, VectorRotation,
};

/// Why a calibration could not be computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HolError {
    /// Too few pairs or rows.
    TooFewPairs {
        /// The fewest the method needs.
        needed: usize,
        /// Given.
        got: usize,
    },
    /// More pairs than the fixed capacity.
    TooManyPairs {
        /// The capacity.
        max: usize,
        /// Given.
        got: usize,
    },
    /// Two input sequences of different lengths.
    LengthMismatch {
        /// The first's length.
        a: usize,
        /// The second's.
        b: usize,
    },
    /// An input is NaN or infinite.
    NonFinite,
    /// A noise covariance is not symmetric positive definite.
    CovarianceNotPositive,
    /// The data do not determine the unknowns (parallel vectors, rotations about one axis, rank-deficient rows).
    Unobservable,
    /// Sample times do not increase (at this index).
    TimeNotIncreasing {
        /// The sample.
        index: usize,
    },
    /// A decomposition failed.
    Numerical,
}

impl fmt::Display for HolError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooFewPairs { needed, got } => write!(f, "{got} pairs; the method needs at least {needed}"),
            Self::TooManyPairs { max, got } => write!(f, "{got} pairs; at most {max} are taken at once"),
            Self::LengthMismatch { a, b } => write!(f, "the two sequences have {a} and {b} entries"),
            Self::NonFinite => f.write_str("an input is not finite"),
            Self::CovarianceNotPositive => f.write_str("a noise covariance is not positive definite"),
            Self::Unobservable => f.write_str("the data do not determine the unknowns (too little excitation)"),
            Self::TimeNotIncreasing { index } => write!(f, "sample {index}: the time does not increase"),
            Self::Numerical => f.write_str("a matrix decomposition failed"),
        }
    }
}

impl core::error::Error for HolError {}
