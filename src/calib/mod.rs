//! Sensor calibration.
//!
//! - [`axyb`]: two-frame calibration `A_i·X = Y·B_i` on SE(3) (robot–world/hand–eye, camera–marker, camera–IMU
//!   from paired motions) by the local geometric and stochastic global algorithms of \[Kang18\] Ch. 3.

pub mod axyb;
