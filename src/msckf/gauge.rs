//! The unobservable global translation kept out of the covariance the filter computes with.
//!
//! A visual-inertial filter cannot observe where it is in the world: moving the IMU position and every clone
//! position by one vector `δt` changes no measurement (the features are marginalised, `H_x N = 0` for
//! `N = [0, I, 0, 0, 0, 0, …, 0, I, …]ᵀ`, the identity at each position block; Shelley 2014 Sec. 6.5 and the
//! observability analysis of Hesch et al. 2014). Global-XYZ landmarks kept in the state are positions too: `N` has the
//! identity at their blocks, and a landmark's pixel has `H·N = ∂h/∂p_clone + ∂h/∂p_f = 0` (an anchored
//! inverse-depth landmark does not move with the world: no block in `N`). That variance only grows (0.5 m² after 18 simulated minutes
//! of a flight that starts 5 cm uncertain), while the updates are made of the clones' relative positions
//! (10⁻⁵–10⁻³ m²): `P` then holds them as differences of nearly equal entries, and in f32 (7 digits) their rounding
//! accumulated as negative eigenvalues until the updates were refused (after 18 minutes there, at once from a 10 m
//! start; BENCHMARKS.md, "Issue 18").
//!
//! So the filter writes `P = P_r + N·Σ_t·Nᵀ` and computes with `P_r`: propagation leaves `N` unchanged (`Φ·N = N`:
//! nothing depends on the position), a new clone copies the IMU position (`J·N` is `N` with the new block),
//! marginalisation drops a block of `N`, and every update of this filter has `H·N = 0`, so the gain
//! `P·Hᵀ·S⁻¹ = P_r·Hᵀ·S⁻¹`, and the Joseph form leaves `N·Σ_t·Nᵀ` as it is (`K·H·N = 0`). Rows given from
//! outside ([`Msckf::add_rows`]) that do see the translation first put `Σ_t` back. The reported covariances
//! ([`Msckf::covariance`], [`Msckf::imu_covariance`]) are always the whole `P`.
//!
//! What may be moved out is bounded by the information along `N`: `P − N·Σ·Nᵀ ⪰ 0` iff
//! `Σ ⪯ Σ_max = (Nᵀ·P⁻¹·N)⁻¹` (Schur complement). [`Msckf::extract_translation_gauge`] moves `Σ_max` with its
//! eigenvalues lowered by [`TRANSLATION_GAUGE_KEPT_M2`] (which stays in `P_r`, so that it remains positive
//! definite) and by the bound of the regularisation its Cholesky factorisation needs in f32, once the IMU
//! position variance exceeds [`TRANSLATION_GAUGE_TRIGGER_M2`]; a move that would leave a position variance below
//! half the kept one is not made.

use nalgebra::{Matrix3, SMatrix, SymmetricEigen};

use super::filter::Msckf;
use super::layout::{Layout, POS};
use crate::linalg::cholesky_in_place;
use crate::{c, Real};

/// The variance of the global translation kept in `P_r` per direction, m² (a 10 cm standard deviation: far
/// above the relative variances of a window, far below where f32 loses them).
pub const TRANSLATION_GAUGE_KEPT_M2: f64 = 1e-2;

/// The IMU position variance (largest diagonal entry, m²) above which the translation is moved out (a 30 cm
/// standard deviation); below it nothing is done, so short runs compute exactly as without.
pub const TRANSLATION_GAUGE_TRIGGER_M2: f64 = 0.09;

/// The start of position block `k`: the IMU's for `k = 0`, clone `k − 1`'s after it, then the landmarks'
/// (`n_clones + n_landmarks + 1` blocks).
fn position_block(layout: &Layout, n_clones: usize, k: usize) -> usize {
    if k == 0 {
        POS.start
    } else if k <= n_clones {
        layout.clone_pos(k - 1).start
    } else {
        layout.landmark_range(n_clones, k - 1 - n_clones).start
    }
}

/// `P ← P + N·Σ·Nᵀ` for a state with `n_clones` clones and `n_landmarks` landmarks: `Σ` added to every pair of
/// position blocks.
pub(super) fn add_translation_block<T: Real, const D: usize>(
    layout: &Layout,
    n_clones: usize,
    n_landmarks: usize,
    p: &mut SMatrix<T, D, D>,
    sigma: &Matrix3<T>,
) {
    let blocks = n_clones + n_landmarks;
    for ka in 0..=blocks {
        for kb in 0..=blocks {
            let (a, b) = (position_block(layout, n_clones, ka), position_block(layout, n_clones, kb));
            let mut block = p.fixed_view_mut::<3, 3>(a, b);
            block += sigma;
        }
    }
}

impl<T: Real, const N: usize, const D: usize, const L: usize> Msckf<T, N, D, L> {
    fn position_block(&self, k: usize) -> usize {
        position_block(&self.layout, self.state.n_clones, k)
    }

    /// The landmarks that move with the translation: global XYZ ones (an anchored landmark is relative to its
    /// anchor clone, module `landmark`).
    pub(super) fn translation_landmarks(&self) -> usize {
        match self.config.landmark_parametrization {
            super::landmark::LandmarkParametrization::GlobalXyz => self.state.n_landmarks,
            super::landmark::LandmarkParametrization::AnchoredInverseDepth => 0,
        }
    }

    /// The number of position blocks (the IMU's, the clones', the XYZ landmarks').
    fn position_blocks(&self) -> usize {
        1 + self.state.n_clones + self.translation_landmarks()
    }

    /// Which axis of the translation entry `i` of the error state moves with (`N`'s row `i`), if any.
    fn translation_axis(&self, i: usize) -> Option<usize> {
        (0..self.position_blocks()).map(|k| self.position_block(k)).find(|&b| (b..b + 3).contains(&i)).map(|b| i - b)
    }

    /// Moves the variance of the global translation out of the working covariance, when the IMU position
    /// variance exceeds [`TRANSLATION_GAUGE_TRIGGER_M2`] (module documentation). Returns whether it did; on a
    /// covariance that is not numerically positive definite nothing changes.
    pub fn extract_translation_gauge(&mut self) -> bool {
        let trigger: T = c(TRANSLATION_GAUGE_TRIGGER_M2);
        if !self.config.translation_gauge || !POS.clone().any(|i| self.state.cov[(i, i)] > trigger) {
            return false;
        }
        self.move_translation_out()
    }

    /// The work of [`Msckf::extract_translation_gauge`], out of line: its frame (a Cholesky factor's
    /// bookkeeping, an eigen-decomposition) is only on the stack every few minutes, not in every augmentation's.
    #[inline(never)]
    fn move_translation_out(&mut self) -> bool {
        let dim = self.dim();
        let axes: [Option<usize>; D] = core::array::from_fn(|i| self.translation_axis(i));
        // L = chol(P_r + δ·diag(P_r)) in work_b; Y = L⁻¹·N (dim × 3, in work_a's first three columns); M = YᵀY.
        // The relative δ (10³ and 10⁵ roundings, the second if the first fails) lets a covariance whose rounding
        // left eigenvalues just below zero (f32) be factored. It raises Σ_max by up to δ times the largest
        // position variance, which is added to what P_r keeps.
        let l = &mut self.ws.work_b;
        let mut delta = T::zero();
        let factored = [c::<T>(1e3), c::<T>(1e5)].into_iter().any(|k| {
            delta = k * T::default_epsilon();
            for j in 0..dim {
                for i in j..dim {
                    l[(i, j)] = self.state.cov[(i, j)];
                }
                l[(j, j)] += delta * self.state.cov[(j, j)];
            }
            cholesky_in_place(&mut l.view_mut((0, 0), (dim, dim)))
        });
        if !factored {
            return false;
        }
        let y = &mut self.ws.work_a;
        for col in 0..3 {
            for i in 0..dim {
                let rhs = if axes[i] == Some(col) { T::one() } else { T::zero() };
                let s = (0..i).fold(rhs, |acc, k| acc - l[(i, k)] * y[(k, col)]);
                y[(i, col)] = s / l[(i, i)];
            }
        }
        let mut info = Matrix3::<T>::zeros();
        for a in 0..3 {
            for b in 0..3 {
                info[(a, b)] = (0..dim).fold(T::zero(), |acc, i| acc + y[(i, a)] * y[(i, b)]);
            }
        }
        let Some(sigma_max) = info.try_inverse() else {
            return false;
        };
        let sigma_max = (sigma_max + sigma_max.transpose()) * c::<T>(0.5);
        let eig = SymmetricEigen::new(sigma_max);
        let largest = (0..dim).filter(|&i| axes[i].is_some()).fold(T::zero(), |a, i| a.max(self.state.cov[(i, i)]));
        let kept: T = c::<T>(TRANSLATION_GAUGE_KEPT_M2) + delta * largest;
        let lowered = eig.eigenvalues.map(|v| if v > kept { v - kept } else { T::zero() });
        if !lowered.iter().all(|v| v.is_finite()) || lowered.iter().all(|v| *v == T::zero()) {
            return false;
        }
        let moved = eig.eigenvectors * Matrix3::from_diagonal(&lowered) * eig.eigenvectors.transpose();
        let moved = (moved + moved.transpose()) * c::<T>(0.5);
        // Every position variance keeps at least half the kept variance (a check on the rounding of all this).
        let floor = c::<T>(0.5 * TRANSLATION_GAUGE_KEPT_M2);
        if (0..dim).any(|i| axes[i].is_some_and(|a| self.state.cov[(i, i)] - moved[(a, a)] < floor)) {
            return false;
        }
        let (n, l) = (self.state.n_clones, self.translation_landmarks());
        add_translation_block(&self.layout, n, l, &mut self.state.cov, &(-moved));
        self.state.translation_gauge += moved;
        true
    }

    /// Puts the global translation's variance back into the working covariance (`P_r ← P_r + N·Σ_t·Nᵀ`,
    /// `Σ_t ← 0`): before rows that see the translation.
    pub fn restore_translation_gauge(&mut self) {
        let sigma = self.state.translation_gauge;
        if sigma == Matrix3::zeros() {
            return;
        }
        let (n, l) = (self.state.n_clones, self.translation_landmarks());
        add_translation_block(&self.layout, n, l, &mut self.state.cov, &sigma);
        self.state.translation_gauge = Matrix3::zeros();
    }

    /// Whether `rows` (row-major, `dim` entries each) see the global translation: `H·N ≠ 0` beyond rounding.
    pub(super) fn rows_see_translation(&self, h: &[T], dim: usize) -> bool {
        let tol: T = c(1e-6);
        h.chunks_exact(dim.max(1)).any(|row| {
            let scale = row.iter().fold(T::zero(), |a, v| a.max(v.abs()));
            (0..3).any(|j| {
                let s = (0..self.position_blocks()).fold(T::zero(), |acc, k| acc + row[self.position_block(k) + j]);
                s.abs() > tol * scale
            })
        })
    }
}
