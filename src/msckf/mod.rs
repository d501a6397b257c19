//! The Multi-State Constraint Kalman Filter (monocular visual-inertial odometry) of Shelley 2014, in the no_std
//! core: [`propagation`] (IMU), [`measurement`] (projection Jacobians, triangulation, null space), [`chi2`] (the
//! gate) and [`filter`] (state, clone window, update), with fixed capacity and no heap. `liefuse::vio::run` (feature
//! `std`) drives it over a dataset folder.
//!
//! Conventions: those of the crate root (Hamilton, body-to-world, world-frame orientation error). Shelley writes
//! JPL quaternions `^B_G q̄` with the error `^B_G R = ^B_G R̂ (I − ⌊δθ×⌋)`; with `R_wb = (^B_G R)ᵀ` that is
//! `R_wb = (I + ⌊δθ×⌋) R̂_wb`, the same world-frame error as ours, so the Jacobians carry over with `R̂_ℓᵀ`
//! (body→global in the thesis) read as our `R_wb`.

pub mod chi2;
pub mod filter;
pub mod measurement;
pub mod propagation;
