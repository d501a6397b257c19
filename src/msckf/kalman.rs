//! The Kalman step on the compressed system (Shelley 2014 Eqs. (6.93)–(6.97)), after the tracks and landmark
//! pixels are in it (module [`update`](super::update)): `S = T_H P T_Hᵀ + σ²I` and its Cholesky factor, the gain
//! (whole, for the Joseph form, or its half `Y = L⁻¹Xᵀ` for the standard form `P − YᵀY`), the correction, and the
//! covariance update with its refusal of non-positive variances; with the blocked kernels they use.

use nalgebra::{Dyn, SMatrix};

use super::filter::{Msckf, MsckfError};
use crate::{c, Real};

/// Columns per block of the blocked products and factorisation of the standard-form update.
const BLOCK: usize = 32;

/// The lower triangle (by blocks of columns: also some entries above it) of `C = A·B` into `c`'s leading `n × n`
/// block, `A` = `a`'s leading `n × k` block and `B` = `b`'s leading `k × n` block: half the products of the full
/// gemm when the result is known to be symmetric.
fn gemm_lower<T: Real, const D: usize>(
    c: &mut SMatrix<T, D, D>,
    n: usize,
    a: &SMatrix<T, D, D>,
    k: usize,
    b: &SMatrix<T, D, D>,
) {
    let mut start = 0;
    while start < n {
        let end = (start + BLOCK).min(n);
        let a = a.view((start, 0), (n - start, k));
        let b = b.view((0, start), (k, end - start));
        let mut c = c.view_mut((start, start), (n - start, end - start));
        c.gemm(T::one(), &a, &b, T::zero());
        start = end;
    }
}

/// The lower Cholesky factor of the leading `m × m` block of `a` (its lower triangle read), in place, by blocks of
/// [`BLOCK`] columns (right-looking: each block's panel is solved column by column along contiguous memory, and
/// the trailing matrix takes the panel's product in one gemm); the upper triangle is zeroed. `false` when the
/// matrix is not positive definite (or not finite).
fn cholesky_blocked<T: Real, const D: usize>(a: &mut SMatrix<T, D, D>, m: usize) -> bool {
    let mut start = 0;
    while start < m {
        let end = (start + BLOCK).min(m);
        {
            let s = a.as_mut_slice();
            for j in start..end {
                // Column j of the block and of the panel below it, rows j..m, from the columns start..j before it.
                for k in start..j {
                    let ljk = s[k * D + j];
                    let (left, right) = s.split_at_mut(j * D);
                    let col_k = &left[k * D + j..k * D + m];
                    for (x, l) in right[j..m].iter_mut().zip(col_k) {
                        *x -= *l * ljk;
                    }
                }
                let d = s[j * D + j];
                // Written so that NaN fails too.
                if !(d > T::zero() && d.is_finite()) {
                    return false;
                }
                let l_jj = d.sqrt();
                let inv = T::one() / l_jj;
                s[j * D + j] = l_jj;
                for x in s[j * D + j + 1..j * D + m].iter_mut() {
                    *x *= inv;
                }
            }
        }
        if end < m {
            // The panel's transpose into the free upper triangle (a unit-stride operand), then the trailing update.
            for j in start..end {
                for i in end..m {
                    a[(j, i)] = a[(i, j)];
                }
            }
            let (top, mut bottom) = a.rows_range_pair_mut(start..end, end..m);
            let top = top.columns(end, m - end);
            let (panel, mut trailing) = bottom.columns_range_pair_mut(start..end, end..m);
            let mut trailing = trailing.columns_mut(0, m - end);
            trailing.gemm(-T::one(), &panel, &top, T::one());
        }
        start = end;
    }
    for j in 0..m {
        for i in 0..j {
            a[(i, j)] = T::zero();
        }
    }
    true
}

impl<T: Real, const N: usize, const D: usize, const L: usize> Msckf<T, N, D, L> {
    /// Moves the non-empty rows of the triangular system to the top; returns their number `m`. Rows kept as they
    /// were added stay so while they are no more than the columns they reach (`hi`, the rank's bound); more are
    /// compressed first, to at most `hi` rows (on EuRoC with every calibration block, 140–160 rows into 121: the
    /// update's products then cost less than the reflections).
    pub(super) fn compact_rows(&mut self) -> usize {
        let dim = self.dim();
        if let Some(n) = self.ws.comp_raw {
            let hi = if self.ws.comp_columns.1 == dim { self.ws.comp_columns.0 } else { dim };
            if n <= hi {
                return n;
            }
            self.triangularize_rows(n, hi, 0, dim);
        }
        // Compact the non-empty rows of the triangular system to the top.
        let mut m = 0;
        for k in 0..dim {
            if self.ws.comp_h[(k, k)] != T::zero() {
                if m != k {
                    for j in 0..dim {
                        self.ws.comp_h[(j, m)] = self.ws.comp_h[(j, k)];
                        self.ws.comp_h[(j, k)] = T::zero();
                    }
                    self.ws.comp_r[m] = self.ws.comp_r[k];
                    self.ws.comp_r[k] = T::zero();
                }
                m += 1;
            }
        }
        m
    }

    /// `work_c = T_H` (m × dim), `work_a = Xᵀ = T_H·P` and the Cholesky factor of `S = T_H P T_Hᵀ + σ²I` in
    /// `work_b` (Eq. (6.94)).
    pub(super) fn innovation_covariance(&mut self, m: usize, dim: usize) -> Result<(), MsckfError> {
        if !self.config.joseph_form {
            return self.innovation_covariance_triangular(m, dim);
        }
        let sigma2 = self.config.pixel_noise_px * self.config.pixel_noise_px;
        // comp_h = T_Hᵀ (dim × m) as stored, work_c = T_H (m × dim); work_a = Xᵀ = T_H·P (m × dim, P symmetric);
        // work_b = S = Xᵀ·T_Hᵀ + σ²I (m × m). (Every operand is a unit-stride view: nalgebra's gemm without
        // `std` indexes a view with swapped strides out of bounds.)
        // (Column k of the compressed system is the state's `order[k]`: module `compression`.)
        let order =
            super::compression::compression_order::<D>(&self.layout, self.state.n_clones, self.state.n_landmarks);
        for i in 0..m {
            for (k, &j) in order[..dim].iter().enumerate() {
                self.ws.work_c[(i, j)] = self.ws.comp_h[(k, i)];
            }
        }
        for i in 0..m {
            for j in 0..dim {
                self.ws.comp_h[(j, i)] = self.ws.work_c[(i, j)];
            }
        }
        {
            let th = self.ws.work_c.view((0, 0), (m, dim));
            let p = self.state.cov.view((0, 0), (dim, dim));
            let mut xt = self.ws.work_a.view_mut((0, 0), (m, dim));
            xt.gemm(T::one(), &th, &p, T::zero());
        }
        {
            let xt = self.ws.work_a.view((0, 0), (m, dim));
            let tht = self.ws.comp_h.view((0, 0), (dim, m));
            let mut s = self.ws.work_b.view_mut((0, 0), (m, m));
            s.gemm(T::one(), &xt, &tht, T::zero());
            for i in 0..m {
                s[(i, i)] += sigma2;
            }
        }
        if !cholesky_blocked(&mut self.ws.work_b, m) {
            return Err(MsckfError::Numerical);
        }
        Ok(())
    }

    /// [`Self::innovation_covariance`] for the standard form: `work_a = T_H·P` (m × dim) and the Cholesky factor of
    /// `S`'s lower triangle in `work_b`, from the compressed system as it is stored (`comp_h = T_Hᵀ` in the
    /// compression order, upper-triangular there: row `i` of `T_H` is zero before its first column `c_i`, and
    /// `c_i` grows with `i`). So `T_H·P` is taken by chunks of [`BLOCK`] compressed columns, each only for the rows
    /// that reach it (`Xᵀ = P·T_Hᵀ`, `P`'s columns of the chunk's state entries times the chunk's rows of
    /// `comp_h`), and each block column of `S = (T_H·P)·T_Hᵀ` only over the compressed columns from its first
    /// row's `c_i` on: half the products of the dense path, and no reordering of `T_H` into the state's order.
    fn innovation_covariance_triangular(&mut self, m: usize, dim: usize) -> Result<(), MsckfError> {
        let sigma2 = self.config.pixel_noise_px * self.config.pixel_noise_px;
        let ws = &mut self.ws;
        // c_i: the first non-zero entry of row i of T_H (its diagonal, after the compaction).
        let mut first = [0usize; D];
        for (i, c) in first.iter_mut().enumerate().take(m) {
            *c = ws.comp_h.as_slice()[i * D..i * D + dim].iter().position(|v| *v != T::zero()).unwrap_or(dim);
        }
        let segments =
            super::compression::compression_segments(&self.layout, self.state.n_clones, self.state.n_landmarks);
        // Xᵀ = P·T_Hᵀ (dim × m) in work_c.
        ws.work_c.view_mut((0, 0), (dim, m)).fill(T::zero());
        for &(comp, state, len) in segments.iter().filter(|s| s.2 > 0) {
            let mut at = 0;
            while at < len {
                let n = BLOCK.min(len - at);
                // The rows that reach this chunk.
                let rows = first[..m].partition_point(|&c| c < comp + at + n);
                if rows > 0 {
                    let p = self.state.cov.view((0, state + at), (dim, n));
                    let h = ws.comp_h.view((comp + at, 0), (n, rows));
                    let mut xt = ws.work_c.view_mut((0, 0), (dim, rows));
                    xt.gemm(T::one(), &p, &h, T::one());
                }
                at += n;
            }
        }
        // work_a = T_H·P (m × dim).
        for i in 0..m {
            let col = &ws.work_c.as_slice()[i * D..i * D + dim];
            for (j, v) in col.iter().enumerate() {
                ws.work_a[(i, j)] = *v;
            }
        }
        // S's lower triangle by block columns: rows j0.. of T_H·P times T_Hᵀ's compressed rows from c_{j0} on.
        let mut j0 = 0;
        while j0 < m {
            let j1 = (j0 + BLOCK).min(m);
            let from = first[j0];
            ws.work_b.view_mut((j0, j0), (m - j0, j1 - j0)).fill(T::zero());
            for &(comp, state, len) in segments.iter().filter(|s| s.2 > 0) {
                let lo = from.max(comp);
                if lo >= comp + len {
                    continue;
                }
                let n = comp + len - lo;
                let x = ws.work_a.view((j0, state + (lo - comp)), (m - j0, n));
                let h = ws.comp_h.view((lo, j0), (n, j1 - j0));
                let mut sb = ws.work_b.view_mut((j0, j0), (m - j0, j1 - j0));
                sb.gemm(T::one(), &x, &h, T::one());
            }
            j0 = j1;
        }
        for i in 0..m {
            ws.work_b[(i, i)] += sigma2;
        }
        if cholesky_blocked(&mut ws.work_b, m) {
            Ok(())
        } else {
            Err(MsckfError::Numerical)
        }
    }

    /// `Kᵀ = S⁻¹·Xᵀ` in place in `work_a` (Eq. (6.95)); with `full == false` only its first half, `Y = L⁻¹Xᵀ`
    /// (`S = L Lᵀ`).
    pub(super) fn gain_transposed(&mut self, m: usize, dim: usize, full: bool) {
        if !full {
            self.forward_solve_blocked(m, dim);
            return;
        }
        if cfg!(feature = "std") && T::default_epsilon() < c(1e-10) {
            // With std's matrix kernel, in f64, both triangular solves by blocks (most of the work in gemms): the
            // column loops below were a fifth of an update with every calibration block estimated (dim 154,
            // m 112). (Not in f32: the diagonal blocks' explicit inverses there cost the f32 run of
            // `tests/vio_estimator.rs` half its orientation accuracy, 0.200° against f64's 0.127°.)
            self.forward_solve_blocked(m, dim);
            self.backward_solve_blocked(m, dim);
            return;
        }
        // Kᵀ = S⁻¹·Xᵀ (m × dim) in place in work_a: column j (row j of X, contiguous) solved by L·y = x and
        // Lᵀ·k = y as column updates (axpy, which vectorises) along contiguous memory: L's columns for the first,
        // and for the second L's rows, copied into the free upper triangle of work_b (column i holds row i of L).
        for i in 0..m {
            for k in 0..i {
                self.ws.work_b[(k, i)] = self.ws.work_b[(i, k)];
            }
        }
        {
            let l = self.ws.work_b.as_slice();
            let kt = self.ws.work_a.as_mut_slice();
            for j in 0..dim {
                let y = &mut kt[j * D..j * D + m];
                for k in 0..m {
                    let col = &l[k * D..k * D + m];
                    let yk = y[k] / col[k];
                    y[k] = yk;
                    for (yi, li) in y[k + 1..].iter_mut().zip(&col[k + 1..]) {
                        *yi -= *li * yk;
                    }
                }
                for i in (0..m).rev() {
                    let col = &l[i * D..i * D + i + 1];
                    let zi = y[i] / col[i];
                    y[i] = zi;
                    for (yk, lk) in y[..i].iter_mut().zip(&col[..i]) {
                        *yk -= *lk * zi;
                    }
                }
            }
        }
    }

    /// `work_a ← Y = L⁻¹·work_a` (m × dim) by blocks of rows: each block first takes the products with the
    /// blocks solved before it (one gemm: most of the work, at the matrix kernel's speed; column by column the
    /// same solve ran at a third of it), then is solved by its diagonal block of `L`: with `std` as a product
    /// with that block's inverse ([`Self::solve_diagonal_block_by_inverse`]), without it column by column.
    fn forward_solve_blocked(&mut self, m: usize, dim: usize) {
        let mut start = 0;
        while start < m {
            let end = (start + BLOCK).min(m);
            let bs = end - start;
            if start > 0 {
                let l = self.ws.work_b.view((start, 0), (bs, start));
                let (done, mut block) = self.ws.work_a.rows_range_pair_mut(0..start, start..end);
                let done = done.columns(0, dim);
                let mut block = block.columns_mut(0, dim);
                block.gemm(-T::one(), &l, &done, T::one());
            }
            if cfg!(feature = "std") {
                self.solve_diagonal_block_by_inverse(start, end, dim);
            } else {
                self.solve_diagonal_block(start, end, dim);
            }
            start = end;
        }
    }

    /// `work_a ← L⁻ᵀ·work_a` (m × dim) by blocks of rows from the last: each block first takes the products with
    /// the blocks solved after it (one gemm with `L`'s panel below its diagonal block, transposed), then the
    /// product with its diagonal block's inverse, transposed (with `std`; scratch in `rows`).
    fn backward_solve_blocked(&mut self, m: usize, dim: usize) {
        let mut end = m;
        while end > 0 {
            let start = end - (end - 1) % BLOCK - 1;
            let bs = end - start;
            if end < m {
                // L's panel below the block, transposed into the free upper triangle of work_b (nalgebra's
                // `gemm_tr` is a dot product per entry, not the matrix kernel).
                for j in start..end {
                    for i in end..m {
                        self.ws.work_b[(j, i)] = self.ws.work_b[(i, j)];
                    }
                }
                let lt = self.ws.work_b.view((start, end), (bs, m - end));
                let (mut block, done) = self.ws.work_a.rows_range_pair_mut(start..end, end..m);
                let done = done.columns(0, dim);
                let mut block = block.columns_mut(0, dim);
                block.gemm(-T::one(), &lt, &done, T::one());
            }
            self.apply_diagonal_block_inverse(start, end, dim, true);
            end = start;
        }
    }

    /// The inverse of `L`'s diagonal block `start..end` (in `work_b`; lower triangular, column-major, `bs × bs`
    /// with `bs = end − start ≤` [`BLOCK`]), column `c` solving `L·x = e_c`.
    fn diagonal_block_inverse(&self, start: usize, end: usize) -> [T; BLOCK * BLOCK] {
        let bs = end - start;
        let l = self.ws.work_b.as_slice();
        let mut linv = [T::zero(); BLOCK * BLOCK];
        for c in 0..bs {
            let x = &mut linv[c * bs..(c + 1) * bs];
            x[c] = T::one();
            for k in c..bs {
                let col = &l[(start + k) * D + start..(start + k) * D + end];
                let xk = x[k] / col[k];
                x[k] = xk;
                for (xi, li) in x[k + 1..].iter_mut().zip(&col[k + 1..]) {
                    *xi -= *li * xk;
                }
            }
        }
        linv
    }

    /// Rows `start..end` of `work_a` ← the diagonal block of `L` (in `work_b`) solved into them, column by column
    /// (the form for the matrix kernel without `std`, where a gemm is plain loops too).
    fn solve_diagonal_block(&mut self, start: usize, end: usize, dim: usize) {
        let l = self.ws.work_b.as_slice();
        let y = self.ws.work_a.as_mut_slice();
        // The diagonal's reciprocals once per block (a division per entry of Y was a fifth of the solve).
        let mut inv = [T::zero(); BLOCK];
        for (k, v) in inv.iter_mut().enumerate().take(end - start) {
            *v = T::one() / l[(start + k) * D + start + k];
        }
        for j in 0..dim {
            let y = &mut y[j * D + start..j * D + end];
            for k in 0..end - start {
                let col = &l[(start + k) * D + start..(start + k) * D + end];
                let yk = y[k] * inv[k];
                y[k] = yk;
                for (yi, li) in y[k + 1..].iter_mut().zip(&col[k + 1..]) {
                    *yi -= *li * yk;
                }
            }
        }
    }

    /// [`Self::solve_diagonal_block`] as a product with the block's inverse (a triangle of at most
    /// [`BLOCK`]² entries inverted once, the product one gemm into `rows`, free during the gain in both forms of
    /// the update; `work_c` holds `T_H` for the Joseph form): with `std`'s matrix kernel, 5–8% of the update's time
    /// with 30 landmarks (the column-by-column loops are short and dependent).
    fn solve_diagonal_block_by_inverse(&mut self, start: usize, end: usize, dim: usize) {
        self.apply_diagonal_block_inverse(start, end, dim, false);
    }

    /// Rows `start..end` of `work_a` ← `L_bb⁻¹` (or `L_bb⁻ᵀ` when `transposed`) times them, `L_bb` the diagonal
    /// block of `L` (in `work_b`), through one gemm into `rows`.
    fn apply_diagonal_block_inverse(&mut self, start: usize, end: usize, dim: usize, transposed: bool) {
        let bs = end - start;
        let mut linv = self.diagonal_block_inverse(start, end);
        if transposed {
            // (A gemm with the transpose made, not `gemm_tr`: see `backward_solve_blocked`.)
            for c in 0..bs {
                for r in 0..c {
                    linv.swap(c * bs + r, r * bs + c);
                }
            }
        }
        {
            let linv = nalgebra::MatrixView::<T, Dyn, Dyn>::from_slice_generic(&linv[..bs * bs], Dyn(bs), Dyn(bs));
            let y = self.ws.work_a.view((start, 0), (bs, dim));
            let mut out = self.ws.rows.view_mut((0, 0), (bs, dim));
            out.gemm(T::one(), &linv, &y, T::zero());
        }
        let (out, y) = (self.ws.rows.as_slice(), self.ws.work_a.as_mut_slice());
        for j in 0..dim {
            y[j * D + start..j * D + end].copy_from_slice(&out[j * D..j * D + bs]);
        }
    }

    /// `comp_r ← L⁻¹·comp_r` (the residuals whitened by the innovation covariance's factor in `work_b`).
    pub(super) fn whiten_residual(&mut self, m: usize) {
        let l = self.ws.work_b.as_slice();
        let r = &mut self.ws.comp_r.as_mut_slice()[..m];
        for k in 0..m {
            let col = &l[k * D..k * D + m];
            let rk = r[k] / col[k];
            r[k] = rk;
            for (ri, li) in r[k + 1..].iter_mut().zip(&col[k + 1..]) {
                *ri -= *li * rk;
            }
        }
    }

    /// `Δx = K·r` (Eq. (6.96)), finite (or `Yᵀ·(L⁻¹r)`, the same, for the standard form).
    pub(super) fn correction(&self, m: usize, dim: usize) -> Result<[T; D], MsckfError> {
        // Δx = K·r.
        let mut dx = [T::zero(); D];
        {
            let kt = self.ws.work_a.as_slice();
            for (j, dxj) in dx.iter_mut().enumerate().take(dim) {
                *dxj = kt[j * D..j * D + m]
                    .iter()
                    .zip(&self.ws.comp_r.as_slice()[..m])
                    .fold(T::zero(), |a, (k, r)| a + *k * *r);
            }
        }
        if !dx[..dim].iter().all(|v| v.is_finite()) {
            return Err(MsckfError::Numerical);
        }
        Ok(dx)
    }

    /// The covariance update in Joseph form, `P ← (I − K T_H) P (I − K T_H)ᵀ + σ² K Kᵀ` (Eq. (6.97)), expanded:
    /// `P − K·Xᵀ − X·Kᵀ + (K·L)(K·L)ᵀ` with `X = P·T_Hᵀ` (kept in `work_c` by the caller) and `S = L·Lᵀ`. The two
    /// are equal for any gain `K` (`K·S·Kᵀ = K·T_H·P·T_Hᵀ·Kᵀ + σ²·K·Kᵀ`), so the expanded form keeps the Joseph
    /// form's first-order insensitivity to errors in `K`, with `2·dim²·m + dim·m²` products instead of the
    /// product form's `2·dim³ + 2·dim²·m` (`dim` 157, `m` 115: 7.8 against 13.4 million). In f64 only
    /// ([`Self::joseph_expanded`]): in f32 the sum's cancellation refused more updates of the ill-conditioned test
    /// case (the filter without its translation gauge, `tests/vio_estimator.rs`: 459 against 266 of 4 972), and the
    /// product form is kept there.
    pub(super) fn joseph(&mut self, m: usize, dim: usize) -> Result<(), MsckfError> {
        if !self.config.joseph_form {
            return self.standard_form(m, dim);
        }
        if !Self::joseph_expanded() {
            return self.joseph_product(m, dim);
        }
        // K (comp_h, dim × m, free now) from Kᵀ (work_a); L alone in work_b (its upper triangle may hold a copy
        // of its rows from the gain's solve).
        for i in 0..dim {
            for j in 0..m {
                self.ws.comp_h[(i, j)] = self.ws.work_a[(j, i)];
            }
        }
        for j in 1..m {
            for i in 0..j {
                self.ws.work_b[(i, j)] = T::zero();
            }
        }
        // W = K·L (work_a, dim × m), then Wᵀ (work_b, m × dim) as a unit-stride operand (module note on
        // nalgebra's gemm without `std`).
        {
            let k = self.ws.comp_h.view((0, 0), (dim, m));
            let l = self.ws.work_b.view((0, 0), (m, m));
            let mut w = self.ws.work_a.view_mut((0, 0), (dim, m));
            w.gemm(T::one(), &k, &l, T::zero());
        }
        for i in 0..dim {
            for j in 0..m {
                self.ws.work_b[(j, i)] = self.ws.work_a[(i, j)];
            }
        }
        // rows = ½·W·Wᵀ − K·Xᵀ, and P' = P + rows + rowsᵀ.
        {
            let w = self.ws.work_a.view((0, 0), (dim, m));
            let wt = self.ws.work_b.view((0, 0), (m, dim));
            let k = self.ws.comp_h.view((0, 0), (dim, m));
            let xt = self.ws.work_c.view((0, 0), (m, dim));
            let mut out = self.ws.rows.view_mut((0, 0), (dim, dim));
            out.gemm(c::<T>(0.5), &w, &wt, T::zero());
            out.gemm(-T::one(), &k, &xt, T::one());
        }
        // Into the covariance only if every variance comes out positive and every entry finite.
        let (p, r) = (&self.state.cov, &self.ws.rows);
        let usable = (0..dim).all(|i| {
            let v = p[(i, i)] + r[(i, i)] + r[(i, i)];
            v.is_finite() && v > T::zero() && (0..i).all(|j| (p[(i, j)] + r[(i, j)] + r[(j, i)]).is_finite())
        });
        if !usable {
            return Err(MsckfError::Numerical);
        }
        for i in 0..dim {
            for j in 0..=i {
                let v = self.state.cov[(i, j)] + self.ws.rows[(i, j)] + self.ws.rows[(j, i)];
                self.state.cov[(i, j)] = v;
                self.state.cov[(j, i)] = v;
            }
        }
        Ok(())
    }

    /// Whether the Joseph form is taken expanded ([`Self::joseph`]): in f64; the caller then keeps `Xᵀ` in
    /// `work_c` before the gain.
    pub(super) fn joseph_expanded() -> bool {
        T::default_epsilon() < c(1e-10)
    }

    /// The Joseph form as the product `(I − K T_H) P (I − K T_H)ᵀ + σ² K Kᵀ`, every product a plain gemm (`2·dim³
    /// + 2·dim²·m`): in f32, where it is kept (module note in [`Self::joseph`]).
    fn joseph_product(&mut self, m: usize, dim: usize) -> Result<(), MsckfError> {
        let sigma2 = self.config.pixel_noise_px * self.config.pixel_noise_px;
        // Joseph form, every product a plain gemm: K (comp_h, dim × m, free now) from Kᵀ; B = I − K·T_H
        // (work_b); C = B·P (work_c, T_H no longer needed); Bᵀ in place; P' = C·Bᵀ + σ²·K·Kᵀ (cov).
        for i in 0..dim {
            for j in 0..m {
                self.ws.comp_h[(i, j)] = self.ws.work_a[(j, i)];
            }
        }
        {
            let k = self.ws.comp_h.view((0, 0), (dim, m));
            let th = self.ws.work_c.view((0, 0), (m, dim));
            let mut b = self.ws.work_b.view_mut((0, 0), (dim, dim));
            b.fill(T::zero());
            b.fill_diagonal(T::one());
            b.gemm(-T::one(), &k, &th, T::one());
        }
        {
            let b = self.ws.work_b.view((0, 0), (dim, dim));
            let p = self.state.cov.view((0, 0), (dim, dim));
            let mut cbuf = self.ws.work_c.view_mut((0, 0), (dim, dim));
            cbuf.gemm(T::one(), &b, &p, T::zero());
        }
        for i in 0..dim {
            for j in 0..i {
                let t = self.ws.work_b[(i, j)];
                self.ws.work_b[(i, j)] = self.ws.work_b[(j, i)];
                self.ws.work_b[(j, i)] = t;
            }
        }
        {
            // Into scratch first (`rows`, free once the correction is computed): the covariance is replaced only
            // if the result is usable.
            let cbuf = self.ws.work_c.view((0, 0), (dim, dim));
            let bt = self.ws.work_b.view((0, 0), (dim, dim));
            let k = self.ws.comp_h.view((0, 0), (dim, m));
            let kt = self.ws.work_a.view((0, 0), (m, dim));
            let mut p = self.ws.rows.view_mut((0, 0), (dim, dim));
            p.gemm(T::one(), &cbuf, &bt, T::zero());
            p.gemm(sigma2, &k, &kt, T::one());
        }
        self.accept_covariance(dim)
    }

    /// `P' = P − YᵀY` with `Y = L⁻¹Xᵀ` in `work_a` (m × dim; `S = L Lᵀ`, so `YᵀY = X S⁻¹ Xᵀ = K S Kᵀ`)
    /// ([`MsckfConfig::joseph_form`](super::filter::MsckfConfig::joseph_form) `false`); refused, as in
    /// [`Msckf::accept_covariance`], when a variance would come out non-positive or not finite. `T_H` (`work_c`)
    /// is no longer needed.
    fn standard_form(&mut self, m: usize, dim: usize) -> Result<(), MsckfError> {
        // Yᵀ (dim × m) as a unit-stride operand (module note on nalgebra's gemm without `std`).
        for i in 0..m {
            for j in 0..dim {
                self.ws.work_c[(j, i)] = self.ws.work_a[(i, j)];
            }
        }
        // YᵀY's lower triangle (the result is symmetric by construction); P − YᵀY straight into the covariance
        // once its variances are known to be positive, the lower triangle along columns, then mirrored by tiles.
        gemm_lower(&mut self.ws.rows, dim, &self.ws.work_c, m, &self.ws.work_a);
        if !(0..dim).all(|i| {
            let v = self.state.cov[(i, i)] - self.ws.rows[(i, i)];
            v.is_finite() && v > T::zero()
        }) {
            return Err(MsckfError::Numerical);
        }
        let (cov, ykty) = (self.state.cov.as_mut_slice(), self.ws.rows.as_slice());
        for j in 0..dim {
            for (p, y) in cov[j * D + j..j * D + dim].iter_mut().zip(&ykty[j * D + j..j * D + dim]) {
                *p -= *y;
            }
        }
        for jb in (0..dim).step_by(BLOCK) {
            for ib in (jb..dim).step_by(BLOCK) {
                for j in jb..(jb + BLOCK).min(dim) {
                    for i in ib.max(j + 1)..(ib + BLOCK).min(dim) {
                        self.state.cov[(j, i)] = self.state.cov[(i, j)];
                    }
                }
            }
        }
        Ok(())
    }

    /// Takes the updated covariance from `rows` (symmetrised) unless a variance came out non-positive or not
    /// finite. The Joseph form keeps P positive semi-definite in exact arithmetic; in rounding (f32 after a long
    /// run, when the variances span ten decades) a variance can come out negative or not finite. Such an update
    /// is refused (the caller reports it discarded, the prior stays).
    fn accept_covariance(&mut self, dim: usize) -> Result<(), MsckfError> {
        if !(0..dim).all(|i| {
            let v = self.ws.rows[(i, i)];
            v.is_finite() && v > T::zero()
        }) {
            return Err(MsckfError::Numerical);
        }
        for i in 0..dim {
            self.state.cov[(i, i)] = self.ws.rows[(i, i)];
            for j in 0..i {
                let v = (self.ws.rows[(i, j)] + self.ws.rows[(j, i)]) * c::<T>(0.5);
                self.state.cov[(i, j)] = v;
                self.state.cov[(j, i)] = v;
            }
        }
        Ok(())
    }
}
