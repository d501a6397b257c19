//! The Multi-State Constraint Kalman Filter (monocular visual-inertial odometry) of Shelley 2014, in the no_std
//! core, with fixed capacity and no heap:
//!
//! - [`vio`]: [`Vio`](vio::Vio), the estimator (`VioConfig → VioState → propagate / update_frame → FrameReport`),
//!   which owns its window policy, track table, iterated and zero-velocity updates;
//! - [`layout`] (the error-state blocks), [`state`] (mean, box-plus/minus, the filter state),
//!   [`propagation`] (IMU), [`imu_shape`] (the IMU's scale, misalignment and g-sensitivity), [`measurement`] (projection Jacobians, triangulation, null space), [`chi2`] (the gate),
//!   [`settings`] (the filter's configuration), [`filter`] (the engine: augmentation, propagation, marginalisation), `update`, `compression` and `kalman` (its
//!   update: tracks in, the compressed system, the Kalman step),
//!   [`gauge`] (the unobservable global translation kept out of the working covariance), [`landmark`] (features
//!   kept in the state: the hybrid MSCKF–SLAM filter).
//!
//! `liefuse::vio::run` (feature `std`) reads a dataset folder and scores a run.
//!
//! Conventions: those of the crate root (Hamilton, body-to-world, world-frame orientation error). Shelley writes
//! JPL quaternions `^B_G q̄` with the error `^B_G R = ^B_G R̂ (I − ⌊δθ×⌋)`; with `R_wb = (^B_G R)ᵀ` that is
//! `R_wb = (I + ⌊δθ×⌋) R̂_wb`, the same world-frame error as ours, so the Jacobians carry over with `R̂_ℓᵀ`
//! (body→global in the thesis) read as our `R_wb`.

pub mod chi2;
mod compression;
pub mod filter;
pub mod gauge;
pub mod imu_shape;
mod kalman;
pub mod landmark;
pub mod layout;
pub mod measurement;
pub mod motion_start;
pub mod propagation;
pub mod settings;
pub mod state;
mod update;
pub mod vio;
