//! Attitude and gyro-bias estimation: the intrinsic unscented Kalman filter on SO(3)×R³ of \[Kang18\] Ch. 4.
//!
//! - [`AttitudeFilter`] is the filter; [`AttitudeConfig`] its tuning; [`AttitudeState`] its estimate.
//! - [`metrics`] computes the error metrics of the BROAD benchmark.
//! - [`wahba`] solves Wahba's problem and gives the analytic covariance of its solution (the filter's
//!   measurement and measurement noise).
//!
//! ```
//! use liefuse::attitude::{AttitudeConfig, AttitudeFilter};
//! use liefuse::imu::ImuSample;
//! use liefuse::nalgebra::Vector3;
//!
//! let mut filter = AttitudeFilter::<f32>::new(AttitudeConfig::default()).unwrap();
//! let mag_body = Vector3::new(0.0, 20.0, -40.0);
//! for k in 0..100 {
//!     let sample = ImuSample {
//!         t_ns: k * 10_000_000, // 100 Hz on the IMU clock
//!         gyr_body_rps: Vector3::new(0.0, 0.0, 0.0),
//!         acc_body_mps2: Vector3::new(0.0, 0.0, 9.81),
//!     };
//!     filter.step(&sample, Some(&mag_body)).unwrap();
//! }
//! let world_from_body = filter.world_from_body().unwrap();
//! assert!(world_from_body.angle() < 0.05);
//! ```

mod config;
mod faults;
mod filter;
mod hard_iron;
pub mod metrics;
mod preprocess;
mod report;
#[cfg(feature = "std")]
mod smoother;
mod state;
mod unscented;
mod update;
pub mod wahba;

pub use config::{AttitudeConfig, ConfigError, FaultDetection, HardIron, MagUpdate, RestDetection};
pub use filter::{
    AttitudeError, AttitudeFilter, AttitudeState, Auxiliary, FaultState, Input, MagReference, Preintegration,
    UpdateReport, VectorUse, BIAS, THETA,
};
pub use hard_iron::HardIronState;
#[cfg(feature = "std")]
pub use smoother::Smoothed;
pub use unscented::{rotation_mean, sigma_points, SigmaPoints, UkfWeights, SIGMA_POINTS};
