//! The pieces of the stochastic global search (\[Kang18\] Sec. 3.4): uniform rotations (Algorithm 2), the
//! Bayesian stopping rules (3.4.20)–(3.4.21), the seeded generator and the minima found.

use super::*;

/// Algorithm 2 of \[Kang18\] (the subgroup algorithm), corrected: maps three numbers uniform in `[0, 1)` to a
/// rotation distributed uniformly (Haar) on SO(3). `θ = 2π·u₁`, `v ∈ S²` from `(u₂, u₃)` (`z = 2u₂ − 1`,
/// azimuth `2π·u₃`), `x = (e₁ − v)/‖e₁ − v‖` and `R = −(I − 2xxᵀ)·Rx(θ)` (Eq. (3.4.19) with the sign that makes
/// it a rotation; as printed it is a reflection).
pub fn uniform_rotation<T: Real>(u1: T, u2: T, u3: T) -> UnitQuaternion<T> {
    let two_pi = T::two_pi();
    let theta = two_pi * u1;
    let z = c::<T>(2.0) * u2 - T::one();
    let rho = (T::one() - z * z).max(T::zero()).sqrt();
    let az = two_pi * u3;
    let v = Vector3::new(rho * az.cos(), rho * az.sin(), z);
    let d = Vector3::x() - v;
    let n = d.norm();
    let (s, co) = theta.sin_cos();
    let rx = Matrix3::new(T::one(), T::zero(), T::zero(), T::zero(), co, -s, T::zero(), s, co);
    if n < T::sqrt_eps() {
        // v = e₁: the reflection is about e₁ and −(I − 2e₁e₁ᵀ) = diag(1, −1, −1) = Rx(π).
        let flip = Matrix3::new(
            T::one(),
            T::zero(),
            T::zero(),
            T::zero(),
            -T::one(),
            T::zero(),
            T::zero(),
            T::zero(),
            -T::one(),
        );
        return UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(flip * rx));
    }
    let x = d / n;
    let householder = Matrix3::identity() - x * x.transpose() * c::<T>(2.0);
    let r = -(householder * rx);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r))
}

/// Stopping rule (3.4.20): the posterior expected number of local minima, `w·(N − 1)/(N − w − 2)`, is below
/// `w + ε`, after `N` starts found `w` distinct minima. False while `N ≤ w + 2` (the expectation is unbounded).
pub fn expected_minima_rule(w: usize, n: usize, eps: f64) -> bool {
    if n <= w + 2 {
        return false;
    }
    let (w, n) = (w as f64, n as f64);
    w * (n - 1.0) / (n - w - 2.0) < w + eps
}

/// Stopping rule (3.4.21): the posterior expected relative size of the unobserved basins,
/// `w·(w + 1)/(N·(N − 1))`, is below `δ`.
pub fn unobserved_basin_rule(w: usize, n: usize, delta: f64) -> bool {
    if n < 2 {
        return false;
    }
    let (w, n) = (w as f64, n as f64);
    w * (w + 1.0) / (n * (n - 1.0)) < delta
}

/// SplitMix64 (Steele, Lea and Flood, OOPSLA 2014): a small seeded generator for the sampler, so that the no_std
/// core needs no random-number crate.
pub(super) struct SplitMix64(pub(super) u64);

impl SplitMix64 {
    pub(super) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub(super) fn uniform<T: Real>(&mut self) -> T {
        c((self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64))
    }

    pub(super) fn rotation<T: Real>(&mut self) -> UnitQuaternion<T> {
        let (u1, u2, u3) = (self.uniform(), self.uniform(), self.uniform());
        uniform_rotation(u1, u2, u3)
    }
}

/// A local minimum found by the global search, with the number of starts assigned to it.
#[derive(Clone, Copy)]
pub(super) struct Minimum<T: Real> {
    pub(super) run: LocalRun<T>,
    pub(super) count: usize,
}
