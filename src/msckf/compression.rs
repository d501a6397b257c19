//! QR compression of the stacked measurement (Shelley 2014 Eqs. (6.87)–(6.92)), done as rows arrive so that the
//! stack is never stored.
//!
//! The triangular system is built in the **compression order** of the error state, `[landmarks | clones |
//! calibration | IMU]` (the state's blocks rotated, [`compression_order`]), not the state's: a row's Householder
//! reflections fill it in from its first non-zero column on, so a landmark's pixel (its landmark, the newest
//! clone, the extrinsics) then fills only the clones and the calibration, and a track's rows never reach the
//! landmarks' columns. In the state's order both filled every column after the extrinsics (with 50 landmarks the
//! compression took 27% of an update's time). Any order gives the same `T_HᵀT_H` and `T_Hᵀr`; the columns are put
//! back in the state's order when the update reads the system.

use super::filter::Msckf;
use super::layout::{Layout, IMU_DIM, LANDMARK_DIM};
use crate::Real;

/// The compression order as contiguous runs: `(first compressed column, first state entry, length)` for the
/// landmarks, the clones, the calibration blocks a pixel sees (extrinsics, time offset, camera model), the IMU
/// state and the IMU shape (a run may be empty). The last two are never in a track's rows: the reflections of
/// [`Msckf::add_block`] stop before them unless a row reaches them (a zero-velocity update).
pub(super) fn compression_segments(layout: &Layout, n_clones: usize, n_landmarks: usize) -> [(usize, usize, usize); 5] {
    let pose_dim = layout.dim(n_clones);
    let l = LANDMARK_DIM * n_landmarks;
    let clones = pose_dim - layout.clones_start;
    // (The IMU shape is the last calibration block.)
    let shape = layout.imu_shape.clone().unwrap_or(layout.clones_start..layout.clones_start);
    let calibration = shape.start - IMU_DIM;
    [
        (0, pose_dim, l),
        (l, layout.clones_start, clones),
        (l + clones, IMU_DIM, calibration),
        (l + clones + calibration, 0, IMU_DIM),
        (l + clones + calibration + IMU_DIM, shape.start, shape.len()),
    ]
}

/// `order[k]`: the state index of column `k` of the compressed system (module documentation, the runs of
/// [`compression_segments`]), for `n_clones` clones and `n_landmarks` landmarks; entries from the active
/// dimension on are unused.
pub(super) fn compression_order<const D: usize>(layout: &Layout, n_clones: usize, n_landmarks: usize) -> [usize; D] {
    let mut order = [0usize; D];
    for (comp, state, len) in compression_segments(layout, n_clones, n_landmarks) {
        for (slot, j) in order[comp..comp + len].iter_mut().zip(state..) {
            *slot = j;
        }
    }
    order
}

impl<T: Real, const N: usize, const D: usize, const L: usize> Msckf<T, N, D, L> {
    /// Adds linearised measurement rows `r = H·x̃ + n` (`h` row-major, `r.len()` rows of `dim` entries, noise
    /// `σ²I`) to the compressed system of the current update. On a later pass of an iterated update,
    /// `r = z − h(x_i)` at the current estimate and `H` there, as for [`Msckf::add_track`].
    ///
    /// Rows that see the global translation (`H·N ≠ 0`, e.g. a position fix) first put its variance back into
    /// the working covariance ([`Msckf::restore_translation_gauge`]).
    pub fn add_rows(&mut self, h: &[T], r: &[T]) {
        let dim = self.dim();
        let rows = r.len().min(h.len() / dim.max(1));
        if self.rows_see_translation(&h[..rows * dim], dim) {
            self.restore_translation_gauge();
        }
        let mut start = 0;
        while start < rows {
            let p = (rows - start).min(D);
            let mut res = [T::zero(); D];
            for i in 0..p {
                let src = &h[(start + i) * dim..(start + i + 1) * dim];
                self.ws.work_c.as_mut_slice()[i * D..i * D + dim].copy_from_slice(src);
                res[i] = r[start + i];
            }
            self.add_block_about_prior(&mut res[..p]);
            start += p;
        }
    }

    /// [`Msckf::add_block`] for residuals `r = z − h(x_i)` taken at the current estimate: on a later pass of an
    /// iterated update they become `r̃ = r + H·(x_i ⊖ x̂)`, about the prior (the offset is zero on the first pass).
    pub(super) fn add_block_about_prior(&mut self, r: &mut [T]) {
        if self.ws.iteration > 0 {
            let dim = self.dim();
            for (i, ri) in r.iter_mut().enumerate() {
                let row = &self.ws.work_c.as_slice()[i * D..i * D + dim];
                *ri = row.iter().zip(&self.ws.offset.as_slice()[..dim]).fold(*ri, |acc, (h, o)| acc + *h * *o);
            }
        }
        self.add_block(r);
    }

    /// Adds the rows `A·x̃ = r` (`p = r.len()` rows, row `i` held in column `i` of `work_c`, its `dim` entries
    /// contiguous; used as scratch) to the compressed system (QR compression, Eqs. (6.87)–(6.92), done as rows
    /// arrive so that the stack is never stored). The system is an upper-triangular `dim × dim` matrix `R` (row
    /// `k` stored as column `k` of `comp_h`) whose empty rows have a zero diagonal. Column by column, a Householder
    /// reflection of `[R_kk; A_·k]` zeroes the new rows' entries and is applied to the rest of row `k` of `R`, of
    /// `A` and to the residuals: one square root per column and block (Givens rotations take one per row), and
    /// every inner loop runs along a contiguous row. What the rows leave is `Q₂ᵀr`, which carries only noise and
    /// is dropped.
    pub(super) fn add_block(&mut self, r: &mut [T]) {
        let p = r.len().min(D);
        let mut v = [T::zero(); D];
        let mut w = [T::zero(); D];
        let full = self.dim();
        let a = self.ws.work_c.as_mut_slice();
        // The rows into the compression order (module documentation).
        let order = compression_order::<D>(&self.layout, self.state.n_clones, self.state.n_landmarks);
        // (A system begun at another dimension: every column.)
        let mut hi = if self.ws.comp_columns.1 == full { self.ws.comp_columns.0 } else { full };
        for i in 0..p {
            let row = &mut a[i * D..i * D + full];
            w[..full].copy_from_slice(row);
            for (x, &j) in row.iter_mut().zip(&order[..full]) {
                *x = w[j];
            }
            hi = hi.max(row.iter().rposition(|x| *x != T::zero()).map_or(0, |k| k + 1));
        }
        // Columns from `hi` on are zero in R and in the rows: the reflections leave them so.
        self.ws.comp_columns = (hi, full);
        let dim = hi;
        let rmat = self.ws.comp_h.as_mut_slice();
        for k in 0..dim {
            let mut sigma = T::zero();
            for (i, vi) in v.iter_mut().enumerate().take(p) {
                *vi = a[i * D + k];
                sigma += *vi * *vi;
            }
            if sigma == T::zero() {
                continue;
            }
            // H = I − β·u·uᵀ with u = [x₀ − α; v] maps [x₀; v] to [α; 0], α = −sign(x₀)·‖[x₀; v]‖.
            let rk = &mut rmat[k * D..k * D + dim];
            let x0 = rk[k];
            // New entries below the rounding of R_kk change nothing: skip them (they are left in the dropped
            // part). This also keeps β finite: in f32 a column of leftovers near 1e-20 has σ below the smallest
            // normal number, and 1/(‖·‖·(‖·‖ + |x₀|)) overflowed to infinity (NaN in the compressed system).
            if sigma <= T::default_epsilon() * T::default_epsilon() * x0 * x0 {
                continue;
            }
            let norm = (x0 * x0 + sigma).sqrt();
            let alpha = if x0 > T::zero() { -norm } else { norm };
            let u0 = x0 - alpha;
            let beta = T::one() / (norm * (norm + x0.abs()));
            if !beta.is_finite() {
                continue;
            }
            for (wj, rj) in w[k + 1..dim].iter_mut().zip(&rk[k + 1..]) {
                *wj = u0 * *rj;
            }
            for (i, vi) in v.iter().enumerate().take(p) {
                if *vi != T::zero() {
                    for (wj, aj) in w[k + 1..dim].iter_mut().zip(&a[i * D + k + 1..i * D + dim]) {
                        *wj += *vi * *aj;
                    }
                }
            }
            rk[k] = alpha;
            for (wj, rj) in w[k + 1..dim].iter_mut().zip(rk[k + 1..].iter_mut()) {
                *wj *= beta;
                *rj -= u0 * *wj;
            }
            for (i, vi) in v.iter().enumerate().take(p) {
                if *vi != T::zero() {
                    a[i * D + k] = T::zero();
                    for (aj, wj) in a[i * D + k + 1..i * D + dim].iter_mut().zip(&w[k + 1..dim]) {
                        *aj -= *vi * *wj;
                    }
                }
            }
            let wr = beta * r.iter().zip(&v[..p]).fold(u0 * self.ws.comp_r[k], |acc, (ri, vi)| acc + *ri * *vi);
            self.ws.comp_r[k] -= u0 * wr;
            for (ri, vi) in r.iter_mut().zip(&v[..p]) {
                *ri -= *vi * wr;
            }
        }
    }
}
