//! Theorem 5.1 of \[Hol08\]: generalised least squares `x̂ = (HᵀΣ⁻¹H)⁻¹HᵀΣ⁻¹y` (5.6) for `y_t = H_t x + e_t`,
//! computed by an orthogonal (Givens) QR of the whitened rows as they arrive, never by the normal equations (the
//! thesis's advice), in fixed memory: `N×N` whatever the number of rows.

use nalgebra::{Cholesky, SMatrix, SVector};

use super::HolError;
use crate::Real;

/// The accumulated problem: the triangular factor `R` and `Qᵀy` of the whitened rows, and the residual sum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gls<T: Real, const N: usize> {
    r: SMatrix<T, N, N>,
    z: SVector<T, N>,
    residual: T,
    rows: usize,
}

/// The solution of [`Gls`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlsSolution<T: Real, const N: usize> {
    /// The estimate (5.6).
    pub x: SVector<T, N>,
    /// `(HᵀΣ⁻¹H)⁻¹`: the covariance (5.8) when `Cov e_t = Σ_t` exactly (σ² = 1).
    pub unit_covariance: SMatrix<T, N, N>,
    /// `V(x̂)` (5.5).
    pub cost: T,
    /// The rows `n_e`.
    pub rows: usize,
    /// `σ̂² = V(x̂)/(n_e − n_x)` (5.11), unbiased; the ML value (5.10) `V/n_e` is biased low.
    pub sigma2: T,
}

impl<T: Real, const N: usize> GlsSolution<T, N> {
    /// The covariance (5.8) with the scale `σ²` estimated from the residuals (5.11): for rows whose `Σ_t` is known
    /// only up to a factor.
    pub fn scaled_covariance(&self) -> SMatrix<T, N, N> {
        self.unit_covariance * self.sigma2
    }
}

impl<T: Real, const N: usize> Default for Gls<T, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Real, const N: usize> Gls<T, N> {
    /// No rows yet.
    pub fn new() -> Self {
        Self { r: SMatrix::zeros(), z: SVector::zeros(), residual: T::zero(), rows: 0 }
    }

    /// Adds one already whitened row `y = hᵀx + e`, `Var e = 1`, rotating it into `R` (Givens).
    pub fn add_row(&mut self, h: &SVector<T, N>, y: T) {
        let mut h = *h;
        let mut y = y;
        for k in 0..N {
            let (a, b) = (self.r[(k, k)], h[k]);
            if b == T::zero() {
                continue;
            }
            let rho = a.hypot(b);
            let (c, s) = (a / rho, b / rho);
            for j in k..N {
                let (rkj, hj) = (self.r[(k, j)], h[j]);
                self.r[(k, j)] = c * rkj + s * hj;
                h[j] = c * hj - s * rkj;
            }
            let zk = self.z[k];
            self.z[k] = c * zk + s * y;
            y = c * y - s * zk;
        }
        self.residual += y * y;
        self.rows += 1;
    }

    /// Adds `y_t = H_t x + e_t` with `Cov e_t = Σ_t` (symmetric positive definite), whitened by `Σ_t^(−½)`.
    pub fn add_block<const M: usize>(
        &mut self,
        h: &SMatrix<T, M, N>,
        y: &SVector<T, M>,
        cov: &SMatrix<T, M, M>,
    ) -> Result<(), HolError> {
        if !(h.iter().chain(y.iter()).chain(cov.iter()).all(|v| v.is_finite())) {
            return Err(HolError::NonFinite);
        }
        let l = Cholesky::new(*cov).ok_or(HolError::CovarianceNotPositive)?.l();
        let wh = l.solve_lower_triangular(h).ok_or(HolError::CovarianceNotPositive)?;
        let wy = l.solve_lower_triangular(y).ok_or(HolError::CovarianceNotPositive)?;
        for i in 0..M {
            self.add_row(&wh.row(i).transpose(), wy[i]);
        }
        Ok(())
    }

    /// The estimate; [`HolError::Unobservable`] when `H` does not have full column rank (a diagonal of `R` below
    /// `√ε` times the largest).
    pub fn solve(&self) -> Result<GlsSolution<T, N>, HolError> {
        let scale = (0..N).map(|k| self.r[(k, k)].abs()).fold(T::zero(), |m, v| m.max(v));
        if self.rows < N || (0..N).any(|k| self.r[(k, k)].abs() <= T::sqrt_eps() * scale) || scale == T::zero() {
            return Err(HolError::Unobservable);
        }
        let x = self.r.solve_upper_triangular(&self.z).ok_or(HolError::Unobservable)?;
        let r_inv = self.r.solve_upper_triangular(&SMatrix::<T, N, N>::identity()).ok_or(HolError::Unobservable)?;
        let unit_covariance = r_inv * r_inv.transpose();
        let dof = self.rows.saturating_sub(N);
        let sigma2 = if dof > 0 { self.residual / crate::c::<T>(dof as f64) } else { T::zero() };
        Ok(GlsSolution { x, unit_covariance, cost: self.residual, rows: self.rows, sigma2 })
    }
}
