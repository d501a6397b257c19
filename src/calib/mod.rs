//! Sensor calibration.
//!
//! - [`axyb`]: two-frame calibration `A_i·X = Y·B_i` on SE(3) (robot–world/hand–eye, camera–marker, camera–IMU
//!   from paired motions) by the local geometric and stochastic global algorithms of \[Kang18\] Ch. 3, and the
//!   closed form of \[Hol08\] Algorithm 6.3 beside them ([`axyb::hand_eye_hol`]).
//! - [`camera_imu`] (feature `std`): camera–IMU rotation, lever arm and time offset from a recording over a
//!   planar target, by \[Hol08\]'s kinematic relations.
//! - [`gray_box`] (feature `std`): \[Hol08\] Algorithm 6.2, the same calibration refined by the prediction
//!   error method through an EKF, with the covariance (5.44) and a validation by whiteness.
//! - [`hol`]: the calibration theory of \[Hol08\] Ch. 5 (generalised least squares, rotations from vectors and
//!   from `A_t X = Z B_t` with their covariances) and its Algorithms 6.1, 6.3 and 6.4.

pub mod axyb;
#[cfg(feature = "std")]
pub mod camera_imu;
#[cfg(feature = "std")]
pub mod gray_box;
pub mod hol;
