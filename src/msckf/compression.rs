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

use nalgebra::SMatrix;

use super::filter::Msckf;
use super::layout::{Layout, IMU_DIM, LANDMARK_DIM};
use crate::linalg::dot;
use crate::{c, Real};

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
    /// `A` and to the residuals: one square root per column and block (Givens rotations take one per row). What
    /// the rows leave is `Q₂ᵀr`, which carries only noise and is dropped.
    ///
    /// In the Joseph form the rows are kept as they are until there would be more than `dim` of them: its update
    /// reads any `T_H`, and `m ≤ dim` rows and their `R` (`QᵀA = R` with `Q` square) give the same update, so the
    /// reflections would buy nothing (with every calibration block on EuRoC, 140–170 rows reach 121 of 163 columns;
    /// [`Msckf::compact_rows`] compresses rows beyond the columns they reach).
    ///
    /// With std's matrix kernel, in f64, and blocks of at least [`MIN_BLOCKED_ROWS`] rows, the reflections are
    /// applied [`PANEL`] columns at a time in the compact WY form ([`Msckf::reflect_blocked`]); otherwise one by
    /// one along contiguous rows ([`reflect_column`]). Both give the same system up to rounding (test below).
    pub(super) fn add_block(&mut self, r: &mut [T]) {
        let p = r.len().min(D);
        let mut w = [T::zero(); D];
        let full = self.dim();
        let a = self.ws.work_c.as_mut_slice();
        // The rows into the compression order (module documentation).
        let order = compression_order::<D>(&self.layout, self.state.n_clones, self.state.n_landmarks);
        // (A system begun at another dimension: every column.)
        let mut hi = if self.ws.comp_columns.1 == full { self.ws.comp_columns.0 } else { full };
        let mut lo = full;
        for i in 0..p {
            let row = &mut a[i * D..i * D + full];
            w[..full].copy_from_slice(row);
            for (x, &j) in row.iter_mut().zip(&order[..full]) {
                *x = w[j];
            }
            hi = hi.max(row.iter().rposition(|x| *x != T::zero()).map_or(0, |k| k + 1));
            lo = lo.min(row.iter().position(|x| *x != T::zero()).unwrap_or(full));
        }
        // Columns from `hi` on are zero in R and in the rows: the reflections leave them so. Columns before `lo`
        // are zero in the rows: their reflections are the identity.
        self.ws.comp_columns = (hi, full);
        if let Some(n) = self.ws.comp_raw {
            if n + p <= full {
                // Kept as they are: rows n.. of the system.
                let ws = &mut self.ws;
                for (i, ri) in r.iter().enumerate().take(p) {
                    let dst = &mut ws.comp_h.as_mut_slice()[(n + i) * D..(n + i) * D + full];
                    dst.copy_from_slice(&ws.work_c.as_slice()[i * D..i * D + full]);
                    ws.comp_r[n + i] = *ri;
                }
                ws.comp_raw = Some(n + p);
                return;
            }
            self.triangularize_rows(n, hi, p, full);
        }
        if Self::blocked_reflections(p) {
            self.reflect_blocked(r, lo, hi);
            return;
        }
        let mut v = [T::zero(); D];
        let ws = &mut self.ws;
        for k in lo..hi {
            reflect_column(
                k,
                hi,
                ws.work_c.as_mut_slice(),
                ws.comp_h.as_mut_slice(),
                &mut ws.comp_r[k],
                r,
                &mut v,
                &mut w,
            );
        }
    }

    /// Whether [`Msckf::add_block`] reflects a block of `p` rows [`PANEL`] columns at a time (std's matrix kernel,
    /// f64, at least [`MIN_BLOCKED_ROWS`] rows).
    fn blocked_reflections(p: usize) -> bool {
        cfg!(feature = "std") && T::default_epsilon() < c(1e-10) && p >= MIN_BLOCKED_ROWS && D >= 3 * PANEL
    }

    /// The `n` rows kept as they were added (rows of `comp_h`, columns `..hi` non-zero) into the triangular
    /// system, reflected into an empty `R` (`comp_h`) as a block of new rows. The `p` new rows of the block being
    /// added (in `work_c`, `full` entries each) wait in `work_b` after the blocked reflections' scratch (or the
    /// kept rows go through `work_a` one column at a time).
    pub(super) fn triangularize_rows(&mut self, n: usize, hi: usize, p: usize, full: usize) {
        let blocked = Self::blocked_reflections(n) && p + 2 * PANEL <= D;
        let ws = &mut self.ws;
        if blocked {
            let (new, waiting) = (ws.work_c.as_slice(), ws.work_b.as_mut_slice());
            waiting[2 * PANEL * D..(2 * PANEL + p) * D].copy_from_slice(&new[..p * D]);
        }
        let rows = if blocked { &mut ws.work_c } else { &mut ws.work_a };
        let mut r = [T::zero(); D];
        for (i, ri) in r.iter_mut().enumerate().take(n) {
            let src = &mut ws.comp_h.as_mut_slice()[i * D..i * D + hi];
            rows.as_mut_slice()[i * D..i * D + hi].copy_from_slice(src);
            rows.as_mut_slice()[i * D + hi..i * D + full].fill(T::zero());
            src.fill(T::zero());
            *ri = core::mem::replace(&mut ws.comp_r[i], T::zero());
        }
        ws.comp_raw = None;
        if blocked {
            self.reflect_blocked(&mut r[..n], 0, hi);
            let ws = &mut self.ws;
            let (new, waiting) = (ws.work_c.as_mut_slice(), ws.work_b.as_slice());
            new[..p * D].copy_from_slice(&waiting[2 * PANEL * D..(2 * PANEL + p) * D]);
            return;
        }
        let (mut v, mut w) = ([T::zero(); D], [T::zero(); D]);
        for k in 0..hi {
            let comp_rk = &mut ws.comp_r[k];
            reflect_column(
                k,
                hi,
                ws.work_a.as_mut_slice(),
                ws.comp_h.as_mut_slice(),
                comp_rk,
                &mut r[..n],
                &mut v,
                &mut w,
            );
        }
    }

    /// The reflections of [`Msckf::add_block`] for columns `lo..hi`, [`PANEL`] at a time: each panel's reflections
    /// one by one on the panel's own columns ([`reflect_panel`]), then their product `H_b⋯H_1 = I − U·Tᵀ·Uᵀ`
    /// (LAPACK's `dlarft`, forward and columnwise: `T` upper triangular, `T_jj = β_j`, `T_{<j, j} = −β_j·T·U_{<j}ᵀu_j`)
    /// on the columns after the panel in three gemms: `Yᵀ = Aᵀ·V + Rᵀ·diag(u₀)`, `Wᵀ = Yᵀ·T`, `Aᵀ ← Aᵀ − Wᵀ·Vᵀ`
    /// (and `R ← R − diag(u₀)·W` on the panel's rows). Reflection `j`'s vector is `u₀` in row `k₀ + j` of `R` and
    /// `V`'s column `j` in the new rows, so `u_iᵀu_j = V_iᵀV_j` for `i ≠ j`. Scratch: `V` in `work_b`'s first
    /// columns, `Wᵀ` after it, `Yᵀ` in `work_a`'s first columns and `Vᵀ` in its last rows.
    fn reflect_blocked(&mut self, r: &mut [T], lo: usize, hi: usize) {
        let p = r.len().min(D);
        let ws = &mut self.ws;
        let mut k0 = lo;
        while k0 < hi {
            let k1 = (k0 + PANEL).min(hi);
            let nb = k1 - k0;
            let (u0, beta) = reflect_panel::<T, D>(
                (k0, k1),
                ws.work_c.as_slice(),
                ws.work_b.as_mut_slice(),
                ws.comp_h.as_mut_slice(),
                &mut ws.comp_r.as_mut_slice()[k0..k1],
                &mut r[..p],
            );
            if k1 == hi || beta.iter().all(|b| *b == T::zero()) {
                k0 = k1;
                continue;
            }
            let t = hi - k1;
            // T (upper triangular, nb × nb).
            let mut tm = SMatrix::<T, PANEL, PANEL>::zeros();
            {
                let vs = ws.work_b.as_slice();
                for j in 0..nb {
                    let vj = &vs[j * D..j * D + p];
                    let mut z = [T::zero(); PANEL];
                    for (l, zl) in z.iter_mut().enumerate().take(j) {
                        *zl = dot(&vs[l * D..l * D + p], vj);
                    }
                    for i in 0..j {
                        let s = (i..j).fold(T::zero(), |acc, l| acc + tm[(i, l)] * z[l]);
                        tm[(i, j)] = -beta[j] * s;
                    }
                    tm[(j, j)] = beta[j];
                }
            }
            let (vm, mut wt) = ws.work_b.columns_range_pair_mut(0..nb, PANEL..PANEL + nb);
            let vm = vm.rows(0, p);
            let mut wt = wt.rows_mut(0, t);
            let (mut yt, mut vt) = ws.work_a.rows_range_pair_mut(0..D - PANEL, D - PANEL..D);
            let mut yt = yt.view_mut((0, 0), (t, nb));
            let mut vt = vt.view_mut((0, 0), (nb, p));
            vt.tr_copy_from(&vm);
            let mut at = ws.work_c.view_mut((k1, 0), (t, p));
            // Yᵀ = Aᵀ·V + Rᵀ·diag(u₀) (row k₀ + j of R is column k₀ + j of comp_h).
            yt.gemm(T::one(), &at, &vm, T::zero());
            for (j, &u) in u0.iter().enumerate().take(nb) {
                if u != T::zero() {
                    let row = &ws.comp_h.as_slice()[(k0 + j) * D + k1..(k0 + j) * D + hi];
                    for (y, x) in yt.column_mut(j).iter_mut().zip(row) {
                        *y += u * *x;
                    }
                }
            }
            wt.gemm(T::one(), &yt, &tm.view((0, 0), (nb, nb)), T::zero());
            at.gemm(-T::one(), &wt, &vt, T::one());
            for (j, &u) in u0.iter().enumerate().take(nb) {
                if u != T::zero() {
                    let row = &mut ws.comp_h.as_mut_slice()[(k0 + j) * D + k1..(k0 + j) * D + hi];
                    for (x, y) in row.iter_mut().zip(wt.column(j).iter()) {
                        *x -= u * *y;
                    }
                }
            }
            k0 = k1;
        }
    }
}

/// Columns per panel of [`Msckf::reflect_blocked`].
const PANEL: usize = 16;

/// Fewer rows than this take the reflections one by one (below six rows nalgebra's gemm does not use the matrix
/// kernel).
const MIN_BLOCKED_ROWS: usize = 8;

/// The reflections of the panel `k₀..k₁` of [`Msckf::reflect_blocked`] on the panel's own columns: the new rows'
/// panel (`a`, row `i` at `i·D`) is gathered into `panel` (column `j` at `j·D`, `p = r.len()` entries) so that every
/// loop runs along a contiguous column, and each column's reflection ([`reflect_column`]'s) is applied to the
/// panel's later columns, to rows `k₀..k₁` of `R` (`rmat`) there and to the residuals (`comp_r` rows `k₀..k₁`,
/// `r`). `panel`'s column `j` is left holding reflection `j`'s vector below `R` (`V`'s column `j`; zero for a
/// column left as it is, whose `(u₀, β)` is zero). Returns `(u₀, β)` per column.
fn reflect_panel<T: Real, const D: usize>(
    (k0, k1): (usize, usize),
    a: &[T],
    panel: &mut [T],
    rmat: &mut [T],
    comp_r: &mut [T],
    r: &mut [T],
) -> ([T; PANEL], [T; PANEL]) {
    let p = r.len();
    let nb = k1 - k0;
    for j in 0..nb {
        for (i, x) in panel[j * D..j * D + p].iter_mut().enumerate() {
            *x = a[i * D + k0 + j];
        }
    }
    let mut u0 = [T::zero(); PANEL];
    let mut beta = [T::zero(); PANEL];
    for j in 0..nb {
        let k = k0 + j;
        let (done, rest) = panel.split_at_mut((j + 1) * D);
        let v = &mut done[j * D..j * D + p];
        let sigma = dot(v, v);
        let rk = &mut rmat[k * D..k * D + k1];
        let x0 = rk[k];
        // (The conditions of `reflect_column`.)
        let norm = (x0 * x0 + sigma).sqrt();
        let b = T::one() / (norm * (norm + x0.abs()));
        if sigma == T::zero() || sigma <= T::default_epsilon() * T::default_epsilon() * x0 * x0 || !b.is_finite() {
            v.fill(T::zero());
            continue;
        }
        let alpha = if x0 > T::zero() { -norm } else { norm };
        let u = x0 - alpha;
        rk[k] = alpha;
        for l in j + 1..nb {
            let col = &mut rest[(l - j - 1) * D..(l - j - 1) * D + p];
            let s = b * (u * rk[k0 + l] + dot(col, v));
            rk[k0 + l] -= u * s;
            for (x, y) in col.iter_mut().zip(v.iter()) {
                *x -= *y * s;
            }
        }
        let s = b * (u * comp_r[j] + dot(r, v));
        comp_r[j] -= u * s;
        for (x, y) in r.iter_mut().zip(v.iter()) {
            *x -= *y * s;
        }
        (u0[j], beta[j]) = (u, b);
    }
    (u0, beta)
}

/// Column `k`'s reflection of [`Msckf::add_block`], applied to columns `k + 1..end` of row `k` of `R` (`rmat`, row
/// `k` at `k·D`) and of the `p = r.len()` rows of `A` (`a`, row `i` at `i·D`), and to the residuals (`comp_rk`,
/// `r`). `A`'s column `k` is zeroed; `v` holds it before (the reflection's vector below `R`). Returns `(u₀, β)`
/// (`H = I − β·u·uᵀ`, `u = [u₀; v]`), `None` when the column is left as it is (nothing to zero). Every inner loop
/// runs along a contiguous row.
#[allow(clippy::too_many_arguments)]
fn reflect_column<T: Real, const D: usize>(
    k: usize,
    end: usize,
    a: &mut [T],
    rmat: &mut [T],
    comp_rk: &mut T,
    r: &mut [T],
    v: &mut [T; D],
    w: &mut [T; D],
) -> Option<(T, T)> {
    let p = r.len().min(D);
    let mut sigma = T::zero();
    for (i, vi) in v.iter_mut().enumerate().take(p) {
        *vi = a[i * D + k];
        sigma += *vi * *vi;
    }
    if sigma == T::zero() {
        return None;
    }
    // H = I − β·u·uᵀ with u = [x₀ − α; v] maps [x₀; v] to [α; 0], α = −sign(x₀)·‖[x₀; v]‖.
    let rk = &mut rmat[k * D..k * D + end];
    let x0 = rk[k];
    // New entries below the rounding of R_kk change nothing: skip them (they are left in the dropped part). This
    // also keeps β finite: in f32 a column of leftovers near 1e-20 has σ below the smallest normal number, and
    // 1/(‖·‖·(‖·‖ + |x₀|)) overflowed to infinity (NaN in the compressed system).
    if sigma <= T::default_epsilon() * T::default_epsilon() * x0 * x0 {
        return None;
    }
    let norm = (x0 * x0 + sigma).sqrt();
    let alpha = if x0 > T::zero() { -norm } else { norm };
    let u0 = x0 - alpha;
    let beta = T::one() / (norm * (norm + x0.abs()));
    if !beta.is_finite() {
        return None;
    }
    for (wj, rj) in w[k + 1..end].iter_mut().zip(&rk[k + 1..]) {
        *wj = u0 * *rj;
    }
    for (i, vi) in v.iter().enumerate().take(p) {
        if *vi != T::zero() {
            for (wj, aj) in w[k + 1..end].iter_mut().zip(&a[i * D + k + 1..i * D + end]) {
                *wj += *vi * *aj;
            }
        }
    }
    rk[k] = alpha;
    for (wj, rj) in w[k + 1..end].iter_mut().zip(rk[k + 1..].iter_mut()) {
        *wj *= beta;
        *rj -= u0 * *wj;
    }
    for (i, vi) in v.iter().enumerate().take(p) {
        if *vi != T::zero() {
            a[i * D + k] = T::zero();
            for (aj, wj) in a[i * D + k + 1..i * D + end].iter_mut().zip(&w[k + 1..end]) {
                *aj -= *vi * *wj;
            }
        }
    }
    let wr = beta * r.iter().zip(&v[..p]).fold(u0 * *comp_rk, |acc, (ri, vi)| acc + *ri * *vi);
    *comp_rk -= u0 * wr;
    for (ri, vi) in r.iter_mut().zip(&v[..p]) {
        *ri -= *vi * wr;
    }
    Some((u0, beta))
}
