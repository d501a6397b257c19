//! Features kept in the state (the hybrid MSCKF–SLAM filter of Li and Mourikis 2012; OpenVINS's "SLAM features"):
//! a feature tracked for longer than the clone window becomes a landmark, a world position in the error state
//! (global XYZ, [`LANDMARK_DIM`] entries after the clones), updated by its pixel in every image that sees it and
//! marginalised when it is lost. Shelley 2014 marginalises every feature; a landmark constrains the drift for as
//! long as it is seen instead of for one window.
//!
//! **Delayed initialisation** (Li and Mourikis 2012, Sec. III-C; OpenVINS's `StateHelper::initialize`): the track's
//! stacked, linearised residual `r = H_x·x̃ + H_f·p̃_f + n` is split by the QR factorisation of `H_f`,
//! `[Q₁ Q₂]ᵀ r`: `Q₂ᵀr` is the MSCKF's null-space-projected measurement (Shelley 2014 Eqs. (6.76)–(6.78)), gated
//! with the χ² test and then used in the update like any track, and `Q₁ᵀr = H₁·x̃ + R₁·p̃_f + n₁` (`R₁` 3×3
//! upper-triangular, invertible) determines the landmark: `p̂_f = p_f + R₁⁻¹Q₁ᵀr`, `P_fx = −A·P`,
//! `P_ff = A·P·Aᵀ + σ²R₁⁻¹R₁⁻ᵀ` with `A = R₁⁻¹H₁`. The two parts have independent noise (`Q` is orthogonal), so the
//! track's information is used once.
//!
//! **Update**: the pixel of landmark `f` in the newest clone `c`, `z = π(R_bcᵀ(R_wcᵀ(p_f − p_wc) − p_bc))` with
//! the Jacobians of [`pixel_jacobians_landmark`] (clone, extrinsics, landmark: first-estimate geometry for the
//! clone and the landmark, so that `∂h/∂p_c = −∂h/∂p_f` and the global translation stays unobservable), gated with
//! the χ² 95% quantile of 2 degrees of freedom and stacked into the same compressed update as the tracks.

use nalgebra::{Dyn, Matrix3, SMatrix, Vector3};

use super::chi2::chi2_95;
use super::filter::{Msckf, MsckfError, TrackObservation};
use super::layout::LANDMARK_DIM;
use super::measurement::pixel_jacobians_landmark;
use super::state::Landmark;
use super::update::normalized_innovation;
use crate::linalg::cholesky_lower;
use crate::Real;

/// Inserts `size` zero rows and columns at `at` into the leading `dim × dim` block of `p` (those from `at` on move
/// by `size`; `dim + size ≤ D`).
pub(super) fn insert_block<T: Real, const D: usize>(p: &mut SMatrix<T, D, D>, dim: usize, at: usize, size: usize) {
    if at < dim {
        let to = |i: usize| if i >= at { i + size } else { i };
        // Backwards in both indices: a destination is never a source still to be read. (Entries with both
        // indices before `at` stay.)
        for j in (0..dim).rev() {
            let rows = if j >= at { 0 } else { at };
            for i in (rows..dim).rev() {
                p[(to(i), to(j))] = p[(i, j)];
            }
        }
    }
    for k in at..at + size {
        for i in 0..dim + size {
            p[(k, i)] = T::zero();
            p[(i, k)] = T::zero();
        }
    }
}

/// Removes the `size` rows and columns at `at` from the leading `dim × dim` block of `p` (those after them move
/// up by `size`, the freed last ones are zeroed): the marginalisation of a Gaussian's block.
pub(super) fn remove_block<T: Real, const D: usize>(p: &mut SMatrix<T, D, D>, dim: usize, at: usize, size: usize) {
    let from = |i: usize| if i >= at { i + size } else { i };
    for j in 0..dim - size {
        let rows = if j >= at { 0 } else { at };
        for i in rows..dim - size {
            p[(i, j)] = p[(from(i), from(j))];
        }
    }
    for k in dim - size..dim {
        for i in 0..dim {
            p[(k, i)] = T::zero();
            p[(i, k)] = T::zero();
        }
    }
}

impl<T: Real, const N: usize, const D: usize, const L: usize> Msckf<T, N, D, L> {
    /// The landmarks in the state, in the order of their blocks.
    pub fn landmarks(&self) -> impl Iterator<Item = &Landmark<T>> {
        self.state.mean.landmarks.iter().take(self.state.n_landmarks).flatten()
    }

    /// The number of landmarks.
    pub fn landmark_count(&self) -> usize {
        self.state.n_landmarks
    }

    /// The index of the landmark of feature `feature_id`.
    pub fn landmark_index(&self, feature_id: u64) -> Option<usize> {
        self.landmarks().position(|l| l.feature_id == feature_id)
    }

    /// Makes feature `feature_id` a landmark from its track (module documentation: the `Q₁ᵀr` part, after the χ²
    /// gate of the `Q₂ᵀr` part when it is enabled). The track's `Q₂ᵀr` part is not used here: give the same track
    /// to the next update ([`Msckf::add_track`]). Returns whether the landmark was added: not when the state
    /// holds `L` landmarks or this feature already, the track cannot be triangulated or fails the gate, or its
    /// covariance would not be positive definite. Call it outside an update (one in progress is dropped).
    pub fn initialize_landmark(&mut self, feature_id: u64, track: &[TrackObservation<T>]) -> Result<bool, MsckfError> {
        if self.state.n_landmarks == L || self.landmark_index(feature_id).is_some() {
            return Ok(false);
        }
        self.abandon_update();
        let Some((rows, p_f)) = self.project_track(track)? else {
            return Ok(false);
        };
        if self.config.chi2_gate && !self.projected_track_passes_gate(rows) {
            return Ok(false);
        }
        let dim = self.dim();
        let sigma2 = self.config.pixel_noise_px * self.config.pixel_noise_px;
        let buf = self.ws.rows.as_slice();
        // H_f's factor R₁ (column-major, rows × 3) and H₁ = rows 0..3 of the projected H_x (rows × dim after it).
        let r1 = Matrix3::from_fn(|i, j| if i <= j { buf[j * rows + i] } else { T::zero() });
        let Some(r1_inv) = r1.try_inverse().filter(|m| m.iter().all(|v| v.is_finite())) else {
            return Ok(false);
        };
        let h1 = |i: usize, j: usize| buf[rows * 3 + j * rows + i];
        // A = R₁⁻¹H₁ (3 × dim, in work_a's first rows), a = R₁⁻¹Q₁ᵀr.
        for j in 0..dim {
            for i in 0..3 {
                self.ws.work_a[(i, j)] = (0..3).fold(T::zero(), |acc, k| acc + r1_inv[(i, k)] * h1(k, j));
            }
        }
        let r_top = Vector3::new(self.ws.res[0], self.ws.res[1], self.ws.res[2]);
        let correction = r1_inv * r_top;
        // X = A·P (3 × dim, in work_b's first rows), P_ff = X·Aᵀ + σ²R₁⁻¹R₁⁻ᵀ.
        {
            let a = self.ws.work_a.view((0, 0), (3, dim));
            let p = self.state.cov.view((0, 0), (dim, dim));
            let mut x = self.ws.work_b.view_mut((0, 0), (3, dim));
            x.gemm(T::one(), &a, &p, T::zero());
        }
        let mut p_ff = r1_inv * r1_inv.transpose() * sigma2;
        for i in 0..3 {
            for k in 0..3 {
                p_ff[(i, k)] +=
                    (0..dim).fold(T::zero(), |acc, j| acc + self.ws.work_b[(i, j)] * self.ws.work_a[(k, j)]);
            }
        }
        let p_ff = (p_ff + p_ff.transpose()) * crate::c::<T>(0.5);
        let pos = p_f + correction;
        let finite =
            pos.iter().all(|v| v.is_finite()) && (0..3).all(|i| (0..dim).all(|j| self.ws.work_b[(i, j)].is_finite()));
        if !finite || cholesky_lower(&p_ff).is_none() {
            return Ok(false);
        }
        let cov = &mut self.state.cov;
        for i in 0..3 {
            for j in 0..dim {
                let v = -self.ws.work_b[(i, j)];
                cov[(dim + i, j)] = v;
                cov[(j, dim + i)] = v;
            }
            for k in 0..3 {
                cov[(dim + i, dim + k)] = p_ff[(i, k)];
            }
        }
        let j = self.state.n_landmarks;
        self.state.mean.landmarks[j] =
            Some(Landmark { feature_id, pos_world_m: pos, first_estimate_m: p_f, refusals: 0 });
        self.state.n_landmarks += 1;
        Ok(true)
    }

    /// Counts an image whose pixel of landmark `feature_id` the gate refused (`refused`) or used (the count
    /// returns to 0); returns the refusals in a row (0 when the feature is not a landmark). Call it outside an
    /// update (an iterated update restores the mean, the count with it).
    pub fn count_refusal(&mut self, feature_id: u64, refused: bool) -> u32 {
        let Some(l) = self.landmark_index(feature_id).and_then(|j| self.state.mean.landmarks[j].as_mut()) else {
            return 0;
        };
        l.refusals = if refused { l.refusals.saturating_add(1) } else { 0 };
        l.refusals
    }

    /// Removes the landmark of feature `feature_id` from the state and the covariance (it is lost, or refused);
    /// returns whether there was one. An update in progress is dropped.
    pub fn marginalize_landmark(&mut self, feature_id: u64) -> bool {
        let Some(j) = self.landmark_index(feature_id) else {
            return false;
        };
        self.abandon_update();
        let at = self.layout.landmark_range(self.state.n_clones, j).start;
        let dim = self.dim();
        remove_block(&mut self.state.cov, dim, at, LANDMARK_DIM);
        let n = self.state.n_landmarks;
        let landmarks = &mut self.state.mean.landmarks;
        landmarks.copy_within(j + 1..n, j);
        landmarks[n - 1] = None;
        self.state.n_landmarks -= 1;
        true
    }

    /// Adds the pixel of landmark `feature_id` in clone `observation.clone_id` to the compressed system of the
    /// current update (module documentation), after the χ² gate on the first pass. Returns whether it was used:
    /// not when the feature is not a landmark, the landmark is behind the camera, or the gate refuses it (the
    /// caller may then marginalise the landmark). An observation of a clone not in the window is an error.
    pub fn add_landmark_observation(
        &mut self,
        feature_id: u64,
        observation: &TrackObservation<T>,
    ) -> Result<bool, MsckfError> {
        let Some(j) = self.landmark_index(feature_id) else {
            return Ok(false);
        };
        let unknown = MsckfError::UnknownClone { id: observation.clone_id };
        let i = self.clone_index(observation.clone_id).ok_or(unknown)?;
        let clone = self.state.mean.clones[i].ok_or(unknown)?;
        let Some(lm) = self.state.mean.landmarks[j] else {
            return Ok(false);
        };
        let (pose, feature) = if self.config.first_estimate_jacobians {
            (&clone.first_estimate, &lm.first_estimate_m)
        } else {
            (&clone.world_from_body, &lm.pos_world_m)
        };
        let imu_from_cam = &self.state.mean.imu_from_cam;
        let Some(jac) = pixel_jacobians_landmark(
            &self.camera,
            &clone.world_from_body,
            pose,
            imu_from_cam,
            &lm.pos_world_m,
            feature,
        ) else {
            return Ok(false);
        };
        let dim = self.dim();
        // H (2 × dim, column-major in `rows`).
        let h = &mut self.ws.rows.as_mut_slice()[..2 * dim];
        h.fill(T::zero());
        let mut put = |at: usize, block: &nalgebra::Matrix2x3<T>| {
            for a in 0..2 {
                for b in 0..3 {
                    h[(at + b) * 2 + a] = block[(a, b)];
                }
            }
        };
        put(self.layout.clone_theta(i).start, &jac.d_theta);
        put(self.layout.clone_pos(i).start, &jac.d_pos);
        if let Some(r) = &self.layout.extrinsic_rotation {
            put(r.start, &jac.d_rot_extrinsic);
        }
        if let Some(r) = &self.layout.extrinsic_translation {
            put(r.start, &jac.d_pos_extrinsic);
        }
        put(self.layout.landmark_range(self.state.n_clones, j).start, &jac.d_feature);
        let e = observation.uv_px - jac.uv_px;
        let mut r = [e.x, e.y];
        if !r.iter().all(|v| v.is_finite()) {
            return Ok(false);
        }
        if self.config.chi2_gate && self.ws.iteration == 0 {
            let sigma2 = self.config.pixel_noise_px * self.config.pixel_noise_px;
            let ws = &mut self.ws;
            let h = nalgebra::MatrixView::<T, Dyn, Dyn>::from_slice_generic(
                &ws.rows.as_slice()[..2 * dim],
                Dyn(2),
                Dyn(dim),
            );
            let gamma = normalized_innovation(
                &self.state.cov,
                &h.rows(0, 2),
                &r,
                sigma2,
                (&mut ws.work_a, &mut ws.work_b, &mut ws.work_c),
            );
            if gamma.is_none_or(|g| g > chi2_95::<T>(2)) {
                return Ok(false);
            }
        }
        for a in 0..2 {
            for k in 0..dim {
                self.ws.work_c[(k, a)] = self.ws.rows.as_slice()[k * 2 + a];
            }
        }
        self.add_block_about_prior(&mut r);
        Ok(true)
    }
}
