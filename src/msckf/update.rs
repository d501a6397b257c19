//! The MSCKF update (Shelley 2014 Secs. 6.5–6.6): feature tracks into the compressed system (triangulation,
//! stacked Jacobians, null-space projection, χ² gate), the update's passes (one, or iterated while the correction
//! is large; the Kalman step itself is module [`kalman`](super::kalman)), and the zero-velocity update.

use nalgebra::{Dyn, Isometry3, SMatrix, Vector2, Vector3};

use super::chi2::{chi2_95, chi2_999};
use super::filter::{Input, IterationConfig, Msckf, MsckfError, TrackObservation, UpdateStats};
use super::layout::{GYRO_BIAS, VEL};
use super::measurement::{
    nullspace_project, pixel_jacobians_landmark, pose_after, row_fraction, row_pixel_jacobians, triangulate,
    PixelJacobians, RowJacobians,
};
use super::state::ClonedPose;
use crate::linalg::cholesky_in_place;
use crate::Real;

/// `γ = rᵀ(H P Hᵀ + σ²I)⁻¹r` for rows `h` (`m × dim`) and residuals `r` (`m`), with the covariance `p`; `None` when
/// the innovation covariance is not positive definite. Only the `q` columns where `H` has an entry count (a track's
/// clones and the calibration blocks a pixel sees, never the IMU block): `work_c = H_q` (m × q), `work_a[.., 0..m] = H_qᵀ`,
/// `work_b = P_qq`, `work_a[.., m..2m] = X = P_qq·H_qᵀ` (q × m), then `work_b = S = H_q·X + σ²I` (m × m).
pub(super) fn normalized_innovation<T: Real, const D: usize>(
    p: &SMatrix<T, D, D>,
    h: &nalgebra::MatrixView<'_, T, Dyn, Dyn, nalgebra::U1, Dyn>,
    r: &[T],
    sigma2: T,
    (work_a, work_b, work_c): (&mut SMatrix<T, D, D>, &mut SMatrix<T, D, D>, &mut SMatrix<T, D, D>),
) -> Option<T> {
    let (m, dim) = h.shape();
    let mut cols = [0usize; D];
    let mut q = 0;
    for j in 0..dim {
        if (0..m).any(|i| h[(i, j)] != T::zero()) {
            cols[q] = j;
            q += 1;
        }
    }
    for (a, &j) in cols[..q].iter().enumerate() {
        for i in 0..m {
            let v = h[(i, j)];
            work_c[(i, a)] = v;
            work_a[(a, i)] = v;
        }
        for (b, &k) in cols[..q].iter().enumerate() {
            work_b[(b, a)] = p[(k, j)];
        }
    }
    {
        let (hqt, mut x) = work_a.columns_range_pair_mut(0..m, m..2 * m);
        let pq = work_b.view((0, 0), (q, q));
        let hqt = hqt.rows(0, q);
        let mut x = x.rows_mut(0, q);
        x.gemm(T::one(), &pq, &hqt, T::zero());
    }
    {
        let hq = work_c.view((0, 0), (m, q));
        let x = work_a.view((0, m), (q, m));
        let mut s = work_b.view_mut((0, 0), (m, m));
        s.gemm(T::one(), &hq, &x, T::zero());
        for i in 0..m {
            s[(i, i)] += sigma2;
        }
    }
    let mut s = work_b.view_mut((0, 0), (m, m));
    if !cholesky_in_place(&mut s) {
        return None;
    }
    // Solve L y = r; γ = ‖y‖².
    let mut y = [T::zero(); D];
    let mut gamma = T::zero();
    for i in 0..m {
        let v = (0..i).fold(r[i], |acc, k| acc - s[(i, k)] * y[k]);
        y[i] = v / s[(i, i)];
        gamma += y[i] * y[i];
    }
    gamma.is_finite().then_some(gamma)
}

impl<T: Real, const N: usize, const D: usize, const L: usize> Msckf<T, N, D, L> {
    /// Starts a stacked update: clears the compressed system and keeps the current estimate as the prior mean.
    /// Within an iterated update (after [`Msckf::finish_iteration`] returned `false`) it starts the next pass at
    /// the new estimate: the tracks added then are re-triangulated and relinearised there, and their residuals
    /// are taken about the prior, `r̃ = z − h(x_i) + H(x_i ⊖ x̂)` (the iterated EKF), without the χ² gate (the
    /// caller passes the tracks the first pass used).
    pub fn begin_update(&mut self) {
        let dim = self.dim();
        for i in 0..dim {
            for j in 0..dim {
                self.ws.comp_h[(i, j)] = T::zero();
            }
            self.ws.comp_r[i] = T::zero();
        }
        self.ws.offset.fill(T::zero());
        self.ws.comp_columns = (0, dim);
        self.ws.comp_raw = self.config.joseph_form.then_some(0);
        match self.ws.prior {
            None => {
                self.ws.prior = Some(self.state.mean);
                self.ws.iteration = 0;
            }
            Some(prior) => {
                let n = self.state.n_clones;
                self.state.mean.minus(&prior, &self.layout, n, &mut self.ws.offset.as_mut_slice()[..dim]);
            }
        }
    }

    /// The pass of the current update (0 for the first, or outside an update).
    pub fn update_pass(&self) -> usize {
        self.ws.iteration
    }

    /// Puts the estimate back to the prior mean (the covariance is only changed when an update completes).
    pub(super) fn restore_prior_mean(&mut self) {
        if let Some(p) = self.ws.prior {
            self.state.mean = p;
        }
    }

    /// Drops an unfinished update: the estimate returns to its prior mean. Propagation, augmentation and
    /// marginalisation call it, so that an iterated update left half-way never leaves a moved mean with the
    /// old covariance.
    pub fn abandon_update(&mut self) {
        if self.ws.prior.is_none() {
            return;
        }
        if self.ws.iteration > 0 {
            self.restore_prior_mean();
        }
        self.ws.prior = None;
        self.ws.iteration = 0;
        self.ws.offset.fill(T::zero());
    }

    /// Processes one feature track into the compressed system: triangulation, the stacked Jacobians (6.66)–(6.75),
    /// the null-space projection (6.76)–(6.78) and the χ² gate (6.80) with the pixel noise. Returns whether it was
    /// used; an observation of a clone that is not in the window is an error (nothing is added).
    pub fn add_track(&mut self, track: &[TrackObservation<T>], stats: &mut UpdateStats) -> Result<bool, MsckfError> {
        stats.tracks += 1;
        let Some((rows, _)) = self.project_track(track)? else {
            stats.not_triangulated += 1;
            return Ok(false);
        };
        let dim = self.dim();
        let m = rows - 3;
        if self.config.chi2_gate && self.ws.iteration == 0 && !self.projected_track_passes_gate(rows) {
            stats.rejected += 1;
            return Ok(false);
        }
        // The projected rows 3.. as columns of work_c (free after the gate), added at once.
        let h_x = &self.ws.rows.as_slice()[rows * 3..rows * (dim + 3)];
        for i in 0..m {
            for j in 0..dim {
                self.ws.work_c[(j, i)] = h_x[j * rows + 3 + i];
            }
        }
        let mut r_o = [T::zero(); D];
        r_o[..m].copy_from_slice(&self.ws.res.as_slice()[3..rows]);
        self.add_block_about_prior(&mut r_o[..m]);
        stats.used += 1;
        stats.rows += m;
        Ok(true)
    }

    /// A track's triangulation, stacked Jacobians and null-space projection: on success the `2n` rows in the
    /// workspace (`H_f`, `2n × 3`, then `H_x`, `2n × dim`, column-major in `ws.rows`; the residuals in `ws.res`),
    /// rows `0..3` the feature's part (`H_f`'s triangular factor `R₁` and `Q₁ᵀH_x`, `Q₁ᵀr`), rows `3..` the
    /// projected ones; returns `(2n, p_f)`. `None` when the track cannot be used (too short or long, not
    /// triangulated, a pixel behind a camera, `H_f` rank-deficient).
    pub(super) fn project_track(
        &mut self,
        track: &[TrackObservation<T>],
    ) -> Result<Option<(usize, Vector3<T>)>, MsckfError> {
        let n = track.len();
        let dim = self.dim();
        let rows = 2 * n;
        // (A track longer than the window cannot have one clone per observation.)
        if n < 2 || n > N {
            return Ok(None);
        }
        // Cameras of the observing clones.
        let mut cams = [Isometry3::identity(); N];
        let mut uvs = [Vector2::zeros(); N];
        let mut index = [0usize; N];
        for (k, o) in track.iter().enumerate() {
            let unknown = MsckfError::UnknownClone { id: o.clone_id };
            let i = self.clone_index(o.clone_id).ok_or(unknown)?;
            index[k] = i;
            let clone = self.state.mean.clones[i].as_ref().ok_or(unknown)?;
            let pose = match self.row_time(o.uv_px.y) {
                Some((_, dt)) => pose_after(&clone.world_from_body, &clone.vel_world_mps, &clone.rate_body_rps, dt),
                None => clone.world_from_body,
            };
            cams[k] = pose * self.state.mean.imu_from_cam;
            uvs[k] = o.uv_px;
        }
        let camera = *self.camera();
        let Some(p_f) = triangulate(&camera, &cams[..n], &uvs[..n], &self.config.triangulation) else {
            return Ok(None);
        };
        let mut jacobians = [None; N];
        for (k, o) in track.iter().enumerate() {
            let clone = self.state.mean.clones[index[k]].as_ref().ok_or(MsckfError::UnknownClone { id: o.clone_id })?;
            let Some(j) = self.pixel_jacobians(clone, &p_f, &p_f, o.uv_px.y) else {
                return Ok(None);
            };
            jacobians[k] = Some(j);
        }
        // rows·(dim + 3) ≤ 2N·(D + 3) ≤ D² and rows ≤ D, since D ≥ 22 + 6N.
        let (h_f_buf, h_x_buf) = self.ws.rows.as_mut_slice()[..rows * (dim + 3)].split_at_mut(rows * 3);
        h_x_buf.iter_mut().for_each(|v| *v = T::zero());
        let mut h_f = nalgebra::MatrixViewMut::<T, Dyn, Dyn>::from_slice_generic(h_f_buf, Dyn(rows), Dyn(3));
        let mut h_x = nalgebra::MatrixViewMut::<T, Dyn, Dyn>::from_slice_generic(h_x_buf, Dyn(rows), Dyn(dim));
        let r = &mut self.ws.res.as_mut_slice()[..rows];
        for (k, o) in track.iter().enumerate() {
            let Some((j, rolling)) = jacobians[k] else {
                return Ok(None);
            };
            let e = o.uv_px - j.uv_px;
            let col = self.layout.clone_range(index[k]).start;
            let vel_col = self.layout.clone_vel(index[k]).map(|r| r.start);
            for a in 0..2 {
                let row = 2 * k + a;
                r[row] = e[a];
                for b in 0..3 {
                    h_f[(row, b)] = j.d_feature[(a, b)];
                    h_x[(row, col + b)] = j.d_theta[(a, b)];
                    h_x[(row, col + 3 + b)] = j.d_pos[(a, b)];
                    if let Some(er) = self.layout.extrinsic_rotation.as_ref().map(|r| r.start) {
                        h_x[(row, er + b)] = j.d_rot_extrinsic[(a, b)];
                    }
                    if let Some(et) = self.layout.extrinsic_translation.as_ref().map(|r| r.start) {
                        h_x[(row, et + b)] = j.d_pos_extrinsic[(a, b)];
                    }
                }
                for (c, v) in self.layout.camera_columns(core::array::from_fn(|k| j.d_intrinsics[(a, k)])) {
                    h_x[(row, c)] = v;
                }
                if let Some(rs) = &rolling {
                    if let Some(vc) = vel_col {
                        for b in 0..3 {
                            h_x[(row, vc + b)] = rs.d_vel[(a, b)];
                        }
                    }
                    if let Some(tr) = self.layout.readout_time {
                        h_x[(row, tr)] = rs.d_readout[a];
                    }
                }
            }
        }
        if !nullspace_project(&mut h_f, &mut h_x, r) {
            return Ok(None);
        }
        Ok(Some((rows, p_f)))
    }

    /// The rolling shutter's `(k, Δt)` of a pixel at row `v_px` ([`row_fraction`]), `None` for a global shutter.
    pub(super) fn row_time(&self, v_px: T) -> Option<(T, T)> {
        let rs = self.config.rolling_shutter.as_ref()?;
        let k = row_fraction(v_px, rs.rows);
        Some((k, k * self.state.mean.readout_time_s))
    }

    /// A pixel's Jacobians from `clone` (at its first estimate with first-estimate Jacobians; the feature's
    /// geometry at `first_feature`), at its row's time under a rolling shutter (then also the velocity and
    /// readout-time columns, [`RowJacobians`]).
    pub(super) fn pixel_jacobians(
        &self,
        clone: &ClonedPose<T>,
        p_f: &Vector3<T>,
        first_feature: &Vector3<T>,
        v_px: T,
    ) -> Option<(PixelJacobians<T>, Option<RowJacobians<T>>)> {
        let geometry =
            if self.config.first_estimate_jacobians { &clone.first_estimate } else { &clone.world_from_body };
        let camera = self.camera();
        let ext = &self.state.mean.imu_from_cam;
        match self.row_time(v_px) {
            None => pixel_jacobians_landmark(camera, &clone.world_from_body, geometry, ext, p_f, first_feature)
                .map(|j| (j, None)),
            Some((k, _)) => {
                let c = (&clone.world_from_body, geometry, &clone.vel_world_mps, &clone.rate_body_rps);
                let rs = row_pixel_jacobians(camera, c, ext, p_f, first_feature, k, self.state.mean.readout_time_s)?;
                Some((rs.pixel, Some(rs)))
            }
        }
    }

    /// The χ² gate (6.80) of the projected rows `3..rows` that [`Msckf::project_track`] left in the workspace.
    pub(super) fn projected_track_passes_gate(&mut self, rows: usize) -> bool {
        let dim = self.dim();
        let m = rows - 3;
        let ws = &mut self.ws;
        let h_x = nalgebra::MatrixView::<T, Dyn, Dyn>::from_slice_generic(
            &ws.rows.as_slice()[rows * 3..rows * (dim + 3)],
            Dyn(rows),
            Dyn(dim),
        );
        let sigma2 = self.config.pixel_noise_px * self.config.pixel_noise_px;
        let gamma = normalized_innovation(
            &self.state.cov,
            &h_x.rows(3, m),
            &ws.res.as_slice()[3..rows],
            sigma2,
            (&mut ws.work_a, &mut ws.work_b, &mut ws.work_c),
        );
        gamma.is_some_and(|g| g <= chi2_95::<T>(m))
    }
    /// Applies the compressed update (Eqs. (6.93)–(6.97)): `K = P T_Hᵀ (T_H P T_Hᵀ + σ²I)⁻¹`, the Joseph form
    /// `P ← (I − K T_H) P (I − K T_H)ᵀ + σ² K Kᵀ`, `Δx = K r`, and the corrections of the IMU state, the
    /// calibration and the clones. On a numerical failure nothing changes.
    pub fn finish_update(&mut self) -> Result<(), MsckfError> {
        let single = IterationConfig { max_iterations: 1, ..IterationConfig::default() };
        self.finish_iteration(&single).map(|_| ())
    }

    /// One pass of an iterated update (Gauss–Newton on the stacked, null-space-projected residuals, as in the
    /// iterated EKF): computes `Δx = K r̃` about the prior and moves the estimate to `x̂ ⊕ Δx`. Returns `true`
    /// when the update is complete (the covariance then takes the Joseph form with this pass's `K`): after
    /// `max_iterations` passes, when the first correction is below `relinearize_above`, or when the correction
    /// moved by less than `tolerance`. On `false` the caller runs another `begin_update`, `add_track`…,
    /// `finish_iteration` with the same tracks. On a numerical failure the estimate returns to the prior.
    pub fn finish_iteration(&mut self, settings: &IterationConfig<T>) -> Result<bool, MsckfError> {
        let result = self.finish_pass(settings);
        if !matches!(result, Ok(false)) {
            if result.is_err() {
                self.restore_prior_mean();
            }
            self.ws.prior = None;
            self.ws.iteration = 0;
        }
        result
    }

    fn finish_pass(&mut self, settings: &IterationConfig<T>) -> Result<bool, MsckfError> {
        let dim = self.dim();
        let m = self.compact_rows();
        if m == 0 {
            // No rows (or none left on a later pass): the update is dropped, the estimate stays at the prior.
            self.restore_prior_mean();
            return Ok(true);
        }
        self.innovation_covariance(m, dim)?;
        // The Joseph form needs the gain itself; the standard form only `Y = L⁻¹Xᵀ` (`K = YᵀL⁻¹`, so
        // `Δx = Yᵀ·(L⁻¹r)` and `K S Kᵀ = YᵀY`): half the triangular solves.
        let joseph = self.config.joseph_form;
        if joseph && Self::joseph_expanded() {
            // Xᵀ = T_H·P (work_a, overwritten by the gain) kept for the expanded Joseph form's covariance (work_c,
            // where T_H is no longer needed).
            for j in 0..dim {
                for i in 0..m {
                    self.ws.work_c[(i, j)] = self.ws.work_a[(i, j)];
                }
            }
        }
        self.gain_transposed(m, dim, joseph);
        if !joseph {
            self.whiten_residual(m);
        }
        let dx = self.correction(m, dim)?;
        // (Landmarks do not count in the relinearisation criteria: a landmark moves by centimetres to metres
        // when first seen again, the IMU state and the clones are what the linearisation is about.)
        let pose_dim = self.layout.dim(self.state.n_clones);
        let largest = dx[..pose_dim].iter().fold(T::zero(), |a, v| a.max(v.abs()));
        let moved = (0..pose_dim).fold(T::zero(), |a, j| a.max((dx[j] - self.ws.last_dx[j]).abs()));
        let done = self.ws.iteration + 1 >= settings.max_iterations
            || (self.ws.iteration == 0 && largest < settings.relinearize_above)
            || (self.ws.iteration > 0 && moved < settings.tolerance);
        if !done {
            self.restore_prior_mean();
            self.state.mean.plus(&self.layout, self.state.n_clones, &dx[..dim]);
            for (j, (last, d)) in self.ws.last_dx.iter_mut().zip(dx.iter()).enumerate() {
                *last = if j < dim { *d } else { T::zero() };
            }
            self.ws.iteration += 1;
            return Ok(false);
        }
        self.joseph(m, dim)?;
        self.restore_prior_mean();
        self.state.mean.plus(&self.layout, self.state.n_clones, &dx[..dim]);
        Ok(true)
    }

    /// A zero-velocity update for a standstill the caller detected (images without motion and IMU readings
    /// without rotation; Shelley 2014 has none, OpenVINS does the same): the measurement `v = 0` with
    /// `sigma_mps` per axis and, with `gyro = Some((ω̄_m, σ))`, `ω̄_m − b_g = 0` (the mean gyro reading of the
    /// standstill measures the bias, σ its standard deviation). Without it an MSCKF drifts when it stands
    /// still: no track has parallax, so no feature can be triangulated and nothing is updated. Gated with the
    /// χ² 99.9% quantile of the rows used (the gate guards against a standstill detected in slow motion; at 95% a
    /// filter started 3.4° off in tilt, a 3.6σ draw of the Monte-Carlo test, had every zero-velocity update of
    /// its standstill refused, γ ≈ 14–19 on 6 rows, and its velocity ran to 1 m/s); returns whether it was
    /// applied. An update in progress is dropped first.
    pub fn zero_velocity_update(&mut self, sigma_mps: T, gyro: Option<(Vector3<T>, T)>) -> Result<bool, MsckfError> {
        let check = |v: T, input: Input| {
            if !v.is_finite() {
                Err(MsckfError::NonFinite(input))
            } else if v <= T::zero() {
                Err(MsckfError::NotPositive(input))
            } else {
                Ok(())
            }
        };
        check(sigma_mps, Input::VelocitySigma)?;
        if let Some((w, sg)) = gyro {
            check(sg, Input::StandstillGyroSigma)?;
            if !w.iter().all(|v| v.is_finite()) {
                return Err(MsckfError::NonFinite(Input::StandstillGyro));
            }
        }
        self.abandon_update();
        // Rows: (entries of H: (state index, coefficient), residual, σ). With an IMU shape the gyro rows are
        // `ω̄_m − T_s·â − b_g = 0` (Eq. (4.5) at rest, `â` the last specific force), with the `T_s` columns when it
        // is estimated (`T_g`'s vanish with `ω`; those of `b_a` and `T_a` through `T_s·â` are second order).
        let zero = (0usize, T::zero());
        let mut rows = [([zero; 4], T::zero(), T::one()); 6];
        let mut m = 0;
        for i in 0..3 {
            rows[m] = ([(VEL.start + i, T::one()), zero, zero, zero], -self.state.mean.imu.vel_world_mps[i], sigma_mps);
            m += 1;
        }
        if let Some((w, sg)) = gyro {
            let imu = &self.state.mean.imu;
            let shaped = self.state.mean.imu_shape.zip(self.state.last_sample).and_then(|(shape, last)| {
                let inv = shape.inverses()?;
                Some((shape.gyro_g_sensitivity(), shape.correct(&inv, &last, imu).acc_body_mps2))
            });
            let w = match shaped {
                Some((t_s, acc)) => w - t_s * acc,
                None => w,
            };
            for i in 0..3 {
                let mut entries = [(GYRO_BIAS.start + i, T::one()), zero, zero, zero];
                if let (Some(r), Some((_, acc))) = (&self.layout.imu_shape, shaped) {
                    for j in 0..3 {
                        entries[1 + j] = (r.start + 9 + 3 * i + j, acc[j]);
                    }
                }
                rows[m] = (entries, w[i] - imu.gyro_bias_rps[i], sg);
                m += 1;
            }
        }
        // Gate: γ = rᵀ(H P Hᵀ + R)⁻¹ r.
        let mut s = SMatrix::<T, 6, 6>::identity();
        let mut r = SMatrix::<T, 6, 1>::zeros();
        for a in 0..m {
            r[a] = rows[a].1;
            for b in 0..m {
                let mut v = T::zero();
                for &(i, hi) in &rows[a].0 {
                    for &(j, hj) in &rows[b].0 {
                        v += hi * hj * self.state.cov[(i, j)];
                    }
                }
                s[(a, b)] = v;
            }
            s[(a, a)] += rows[a].2 * rows[a].2;
        }
        let Some(l) = crate::linalg::cholesky_lower(&s) else {
            return Err(MsckfError::Numerical);
        };
        let y = crate::linalg::cholesky_solve(&l, &r);
        let gamma = (0..m).fold(T::zero(), |acc, a| acc + r[a] * y[a]);
        // (A NaN γ is refused too.)
        if !gamma.is_finite() || gamma > chi2_999::<T>(m) {
            return Ok(false);
        }
        // Through the compressed update, each row scaled to the pixel noise the update assumes.
        self.begin_update();
        let dim = self.dim();
        let mut res = [T::zero(); 6];
        for (i, &(entries, value, sigma)) in rows.iter().take(m).enumerate() {
            let scale = self.config.pixel_noise_px / sigma;
            let row = &mut self.ws.work_c.as_mut_slice()[i * D..i * D + dim];
            row.fill(T::zero());
            for (at, h) in entries {
                row[at] += h * scale;
            }
            res[i] = value * scale;
        }
        self.add_block(&mut res[..m]);
        self.finish_update()?;
        Ok(true)
    }
}
