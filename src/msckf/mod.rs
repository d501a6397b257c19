//! The Multi-State Constraint Kalman Filter (monocular visual-inertial odometry) of Shelley 2014, in the no_std
//! core. **Under construction** (issue 6): the propagation, the measurement model, the triangulation, the
//! null-space projection and the χ² gate are here and tested; the filter that ties them together (clone window,
//! update, pruning) is not yet.
//!
//! Conventions: those of the crate root (Hamilton, body-to-world, world-frame orientation error). Shelley writes
//! JPL quaternions `^B_G q̄` with the error `^B_G R = ^B_G R̂ (I − ⌊δθ×⌋)`; with `R_wb = (^B_G R)ᵀ` that is
//! `R_wb = (I + ⌊δθ×⌋) R̂_wb`, the same world-frame error as ours, so the Jacobians carry over with `R̂_ℓᵀ`
//! (body→global in the thesis) read as our `R_wb`.

pub mod chi2;
pub mod filter;
pub mod measurement;
pub mod propagation;
