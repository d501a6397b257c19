//! Theorems 5.2 and 5.3 of \[Hol08\]: the rotation between two frames from paired vectors (Horn's closed form, with
//! the Jacobians (5.17) and the covariance (5.19)), and the rotational part of `A_t X = Z B_t` (5.28)–(5.33).

use nalgebra::{Matrix3, Matrix4, SMatrix, SymmetricEigen, Vector3, Vector4, SVD};

use super::quaternion::{self, left, right, Quat};
use super::HolError;
use crate::Real;

/// A pair `v^a_t = q^{ab} ⊙ v^b_t ⊙ q^{ba}` (5.15), with the covariances of their noise (5.18).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VectorPair<T> {
    /// The vector in frame a.
    pub v_a: Vector3<T>,
    /// The vector in frame b.
    pub v_b: Vector3<T>,
    /// `Σ_{v^a_t}`.
    pub cov_a: Matrix3<T>,
    /// `Σ_{v^b_t}`.
    pub cov_b: Matrix3<T>,
}

/// Theorem 5.2's estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VectorRotation<T: Real> {
    /// `q̂^{ab}` (unit, `q0 ≥ 0`): the eigenvector of the largest eigenvalue of `A` (5.16).
    pub q_ab: Quat<T>,
    /// `Cov q̂` (5.19) from the pairs' covariances.
    pub covariance: Matrix4<T>,
    /// The eigenvalues of `A`, largest first.
    pub eigenvalues: Vector4<T>,
    /// `V(q̂)` (5.15).
    pub cost: T,
    /// `σ̂² = V/(6(N − 1))` (5.23), the per-axis noise variance when both vectors carry `N(0, σ²I)`.
    pub sigma2: T,
    /// `(λ1 I − A)†` (for the Jacobians).
    pseudo_inverse: Matrix4<T>,
}

/// `A = −Σ (v^a_t)_L (v^b_t)_R` (5.16).
fn horn_matrix<T: Real>(n: usize, pair: &impl Fn(usize) -> VectorPair<T>) -> Matrix4<T> {
    (0..n)
        .map(pair)
        .fold(Matrix4::zeros(), |a, p| a - left(&quaternion::pure(&p.v_a)) * right(&quaternion::pure(&p.v_b)))
}

/// `(λ_k I − M)†` of a symmetric matrix from its eigenpairs, excluding the `k`-th: `Σ_{i≠k} x_i x_iᵀ/(λ_k − λ_i)`.
fn eigen_pseudo_inverse<T: Real, const D: usize>(
    values: &nalgebra::SVector<T, D>,
    vectors: &SMatrix<T, D, D>,
    k: usize,
) -> SMatrix<T, D, D> {
    let mut p = SMatrix::<T, D, D>::zeros();
    for i in (0..D).filter(|&i| i != k) {
        let gap = values[k] - values[i];
        if gap.abs() > T::default_epsilon() {
            let x = vectors.column(i);
            p += x * x.transpose() / gap;
        }
    }
    p
}

/// Theorem 5.2: `q̂^{ab} = argmin Σ ‖v^a_t − q^{ab} ⊙ v^b_t ⊙ q^{ba}‖²`, with its covariance (5.19).
///
/// Errors: fewer than 2 pairs, non-finite input, or vectors that do not determine the rotation (all parallel: the
/// largest eigenvalue of `A` is not simple).
pub fn rotation_from_vectors<T: Real>(pairs: &[VectorPair<T>]) -> Result<VectorRotation<T>, HolError> {
    rotation_from_vectors_by(pairs.len(), |k| pairs[k])
}

/// [`rotation_from_vectors`] on `n` pairs made on demand by `pair(k)` (so that a caller with samples in another
/// form needs no buffer of pairs).
pub fn rotation_from_vectors_by<T: Real>(
    n: usize,
    pair: impl Fn(usize) -> VectorPair<T>,
) -> Result<VectorRotation<T>, HolError> {
    if n < 2 {
        return Err(HolError::TooFewPairs { needed: 2, got: n });
    }
    let finite = |m: &[T]| m.iter().all(|v| v.is_finite());
    if !(0..n).map(&pair).all(|p| {
        finite(p.v_a.as_slice()) && finite(p.v_b.as_slice()) && finite(p.cov_a.as_slice()) && finite(p.cov_b.as_slice())
    }) {
        return Err(HolError::NonFinite);
    }
    let a = horn_matrix(n, &pair);
    let eig = SymmetricEigen::new(a);
    let mut order = [0usize, 1, 2, 3];
    order.sort_unstable_by(|&i, &j| {
        eig.eigenvalues[j].partial_cmp(&eig.eigenvalues[i]).unwrap_or(core::cmp::Ordering::Equal)
    });
    let values = Vector4::from_fn(|i, _| eig.eigenvalues[order[i]]);
    let vectors = Matrix4::from_fn(|r, col| eig.eigenvectors[(r, order[col])]);
    let scale = values.iter().fold(T::zero(), |m, v| m.max(v.abs()));
    let gap = values[0] - values[1];
    if gap <= T::sqrt_eps() * scale || !gap.is_finite() {
        return Err(HolError::Unobservable);
    }
    let mut q = vectors.column(0).into_owned();
    if q[0] < T::zero() {
        q = -q;
    }
    q /= q.norm();
    let pseudo_inverse = eigen_pseudo_inverse(&values, &vectors, 0);
    let mut est = VectorRotation {
        q_ab: q,
        covariance: Matrix4::zeros(),
        eigenvalues: values,
        cost: T::zero(),
        sigma2: T::zero(),
        pseudo_inverse,
    };
    let r = quaternion::rotation_matrix(&q);
    for p in (0..n).map(&pair) {
        let (ja, jb) = est.jacobians(&p);
        est.covariance += ja * p.cov_a * ja.transpose() + jb * p.cov_b * jb.transpose();
        est.cost += (p.v_a - r * p.v_b).norm_squared();
    }
    est.sigma2 = est.cost / crate::c::<T>(6.0 * (n as f64 - 1.0));
    Ok(est)
}

impl<T: Real> VectorRotation<T> {
    /// The Jacobians (5.17a/b) of `q̂` with respect to `v^a_t` and `v^b_t` (4×3 each).
    ///
    /// The thesis writes them with Kronecker products and `D_v v_L`, `D_v v_R` (A.12); with the eigenvector
    /// sensitivity `dq̂ = (λ1 I − A)† dA q̂` and `dA = −(dv^a)_L (v^b)_R` they are
    /// `−(λ1 I − A)† ((v^b)_R q̂)_R [0; I3]` and `−(λ1 I − A)† (v^a)_L q̂_L [0; I3]`, the same matrices (checked
    /// against the Kronecker form and finite differences in the tests).
    pub fn jacobians(&self, pair: &VectorPair<T>) -> (SMatrix<T, 4, 3>, SMatrix<T, 4, 3>) {
        let embed = |m: Matrix4<T>| -> SMatrix<T, 4, 3> { m.fixed_columns::<3>(1).into_owned() };
        let vb_q = right(&quaternion::pure(&pair.v_b)) * self.q_ab;
        let ja = -self.pseudo_inverse * embed(right(&vb_q));
        let jb = -self.pseudo_inverse * left(&quaternion::pure(&pair.v_a)) * embed(left(&self.q_ab));
        (ja, jb)
    }
}

/// A pair `q^{ab}_t ⊙ q^{bc} = q^{ad} ⊙ q^{dc}_t` of Theorem 5.3, with the covariances of the rotation-vector noise
/// of each (5.31): `q_t = q_{t,0} ⊙ exp(½θ_t)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuaternionPair<T> {
    /// `q^{ab}_t`.
    pub q_ab: Quat<T>,
    /// `q^{dc}_t`.
    pub q_dc: Quat<T>,
    /// `Σ_θ` of `q^{ab}_t`.
    pub cov_ab: Matrix3<T>,
    /// `Σ_θ` of `q^{dc}_t`.
    pub cov_dc: Matrix3<T>,
}

/// Theorem 5.3's estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxzbRotation<T: Real> {
    /// `q̂^{ad}` (unit, `q0 ≥ 0`): the first right singular vector of `A` (5.29).
    pub q_ad: Quat<T>,
    /// `q̂^{bc}` (unit): the first left singular vector, with the sign that goes with `q̂^{ad}`'s.
    pub q_bc: Quat<T>,
    /// `Cov (q̂^{ad}; q̂^{bc})` (5.33), 8×8, for the unit quaternions (the √2 of the digest's normalisation note).
    pub covariance: SMatrix<T, 8, 8>,
    /// The largest singular value `σ1` of `A` (`N` without noise).
    pub sigma1: T,
    /// `V` (5.28).
    pub cost: T,
    /// `σ̂² = 2V/(3(N − 2))` (5.38), the per-axis rotation-vector noise variance when both sides carry `N(0, σ²I)`.
    pub sigma2: T,
    /// `(σ1 I8 − B)†` (for the Jacobians).
    pseudo_inverse: SMatrix<T, 8, 8>,
}

/// The most pairs [`rotation_axzb`] takes (it keeps one sign per pair).
pub const MAX_AXZB_PAIRS: usize = 512;

/// `A = Σ (q^{ab}_t)_Lᵀ (s_t q^{dc}_t)_R` (5.29), `s_t = ±1` the sign alignment.
fn axzb_matrix<T: Real>(n: usize, pair: &impl Fn(usize) -> QuaternionPair<T>, flipped: &[bool]) -> Matrix4<T> {
    (0..n).fold(Matrix4::zeros(), |a, k| {
        let p = unit_pair(pair(k), flipped[k]);
        a + left(&p.q_ab).transpose() * right(&p.q_dc)
    })
}

/// A pair with both quaternions normalised and `q^{dc}_t` negated when `flip`.
fn unit_pair<T: Real>(mut p: QuaternionPair<T>, flip: bool) -> QuaternionPair<T> {
    p.q_ab /= p.q_ab.norm();
    p.q_dc /= if flip { -p.q_dc.norm() } else { p.q_dc.norm() };
    p
}

/// Theorem 5.3: `(q̂^{ad}, q̂^{bc}) = argmin Σ ‖q^{ab}_t ⊙ q^{bc} ⊙ q^{cd}_t ⊙ q^{da} − 1‖²`, with the covariance
/// (5.33).
///
/// The quaternions of each pair need consistent signs (`q^{ab}_t ⊙ q^{bc} ≈ +q^{ad} ⊙ q^{dc}_t`): each `q^{dc}_t` is
/// negated (in place) where it disagrees with `guess` (approximate `q^{ad}`, `q^{bc}`) or with the solution, which
/// is then computed again. Errors: fewer than 3 or more than [`MAX_AXZB_PAIRS`] pairs, non-finite input, or motion
/// that does not determine the rotations (`σ1` not simple).
pub fn rotation_axzb<T: Real>(
    pairs: &mut [QuaternionPair<T>],
    guess: Option<(Quat<T>, Quat<T>)>,
) -> Result<AxzbRotation<T>, HolError> {
    let mut flipped = [false; MAX_AXZB_PAIRS];
    let n = pairs.len();
    let est = {
        let view: &[QuaternionPair<T>] = pairs;
        rotation_axzb_by(n, |k| view[k], &mut flipped, guess)?
    };
    for (p, f) in pairs.iter_mut().zip(flipped) {
        *p = unit_pair(*p, f);
    }
    Ok(est)
}

/// [`rotation_axzb`] on `n` pairs made on demand by `pair(k)`; `flipped[k]` receives the sign alignment of pair `k`
/// (`flipped.len() ≥ n`).
pub fn rotation_axzb_by<T: Real>(
    n: usize,
    pair: impl Fn(usize) -> QuaternionPair<T>,
    flipped: &mut [bool],
    guess: Option<(Quat<T>, Quat<T>)>,
) -> Result<AxzbRotation<T>, HolError> {
    if n < 3 {
        return Err(HolError::TooFewPairs { needed: 3, got: n });
    }
    if n > flipped.len() || n > MAX_AXZB_PAIRS {
        return Err(HolError::TooManyPairs { max: flipped.len().min(MAX_AXZB_PAIRS), got: n });
    }
    if !(0..n).map(&pair).all(|p| {
        p.q_ab.iter().chain(p.q_dc.iter()).chain(p.cov_ab.iter()).chain(p.cov_dc.iter()).all(|v| v.is_finite())
    }) {
        return Err(HolError::NonFinite);
    }
    let flipped = &mut flipped[..n];
    flipped.fill(false);
    // Negates the q^{dc}_t that disagree with (q_ad, q_bc); whether any did.
    let align = |flipped: &mut [bool], q_ad: &Quat<T>, q_bc: &Quat<T>| -> bool {
        let mut changed = false;
        for (k, f) in flipped.iter_mut().enumerate() {
            let p = unit_pair(pair(k), *f);
            if (q_bc.transpose() * left(&p.q_ab).transpose() * right(&p.q_dc) * q_ad)[0] < T::zero() {
                *f = !*f;
                changed = true;
            }
        }
        changed
    };
    if let Some((q_ad, q_bc)) = guess {
        align(flipped, &q_ad, &q_bc);
    }
    let mut solution = None;
    for _ in 0..4 {
        let a = axzb_matrix(n, &pair, flipped);
        let svd = SVD::new(a, true, true);
        let (u, vt) = (svd.u.ok_or(HolError::Numerical)?, svd.v_t.ok_or(HolError::Numerical)?);
        let mut order = [0usize, 1, 2, 3];
        order.sort_unstable_by(|&i, &j| {
            svd.singular_values[j].partial_cmp(&svd.singular_values[i]).unwrap_or(core::cmp::Ordering::Equal)
        });
        let (s1, s2) = (svd.singular_values[order[0]], svd.singular_values[order[1]]);
        let gap = s1 - s2;
        if gap <= T::sqrt_eps() * s1 || !gap.is_finite() {
            return Err(HolError::Unobservable);
        }
        let q_ad: Quat<T> = vt.row(order[0]).transpose();
        let q_bc: Quat<T> = u.column(order[0]).into_owned();
        solution = Some((q_ad, q_bc, s1));
        if !align(flipped, &q_ad, &q_bc) {
            break;
        }
    }
    let (mut q_ad, mut q_bc, sigma1) = solution.ok_or(HolError::Numerical)?;
    if q_ad[0] < T::zero() {
        q_ad = -q_ad;
        q_bc = -q_bc;
    }
    q_ad /= q_ad.norm();
    q_bc /= q_bc.norm();
    // B = [[0, Aᵀ], [A, 0]] has the eigenpair (σ1, (v1; u1)/√2); (σ1 I8 − B)† from its eigen-decomposition.
    let a = axzb_matrix(n, &pair, flipped);
    let mut b = SMatrix::<T, 8, 8>::zeros();
    b.fixed_view_mut::<4, 4>(0, 4).copy_from(&a.transpose());
    b.fixed_view_mut::<4, 4>(4, 0).copy_from(&a);
    let eig = SymmetricEigen::new(b);
    let top = (0..8)
        .max_by(|&i, &j| eig.eigenvalues[i].partial_cmp(&eig.eigenvalues[j]).unwrap_or(core::cmp::Ordering::Equal))
        .unwrap_or(0);
    let pseudo_inverse = eigen_pseudo_inverse(&eig.eigenvalues, &eig.eigenvectors, top);
    let mut est = AxzbRotation {
        q_ad,
        q_bc,
        covariance: SMatrix::zeros(),
        sigma1,
        cost: T::zero(),
        sigma2: T::zero(),
        pseudo_inverse,
    };
    let one = Vector4::new(T::one(), T::zero(), T::zero(), T::zero());
    for (k, &f) in flipped.iter().enumerate() {
        let p = unit_pair(pair(k), f);
        let (j_ab, j_dc) = est.jacobians(&p);
        let s_ab = left(&p.q_ab) * quaternion::delta_quaternion_covariance(&p.cov_ab) * left(&p.q_ab).transpose();
        let s_dc = left(&p.q_dc) * quaternion::delta_quaternion_covariance(&p.cov_dc) * left(&p.q_dc).transpose();
        est.covariance += j_ab * s_ab * j_ab.transpose() + j_dc * s_dc * j_dc.transpose();
        let e = quaternion::mul(
            &quaternion::mul(&quaternion::mul(&p.q_ab, &q_bc), &quaternion::conj(&p.q_dc)),
            &quaternion::conj(&q_ad),
        );
        est.cost += (e - one).norm_squared();
    }
    est.sigma2 = crate::c::<T>(2.0) * est.cost / crate::c::<T>(3.0 * (n as f64 - 2.0));
    Ok(est)
}

impl<T: Real> AxzbRotation<T> {
    /// The Jacobians (5.30a/b) of `(q̂^{ad}; q̂^{bc})` (unit quaternions) with respect to `q^{ab}_t` and `q^{dc}_t`
    /// (8×4 each).
    ///
    /// With `dx = (σ1 I8 − B)† dB x` for `x = (v1; u1)` and `dB = [[0, dAᵀ], [dA, 0]]`: `dA = (dq^{ab})_Lᵀ
    /// (q^{dc})_R` gives `[(q^{dc})_Rᵀ u_R; ((q^{dc})_R v)_R C]` and `dA = (q^{ab})_Lᵀ (dq^{dc})_R` gives
    /// `[((q^{ab})_L u)_L C; (q^{ab})_Lᵀ v_L]`, with `C = diag(1, −I3)` (`q^c = C q`). These are the thesis's
    /// Kronecker forms with `σ1 I8` (not the printed `σ1 I16`) and the proof's `D_A B`, for the unit quaternions
    /// (the printed ones are those of the unit eigenvector `x/√2`); the tests check them by finite differences.
    pub fn jacobians(&self, pair: &QuaternionPair<T>) -> (SMatrix<T, 8, 4>, SMatrix<T, 8, 4>) {
        let (v, u) = (self.q_ad, self.q_bc);
        let c = Matrix4::from_diagonal(&Vector4::new(T::one(), -T::one(), -T::one(), -T::one()));
        let stack = |top: Matrix4<T>, bottom: Matrix4<T>| {
            let mut m = SMatrix::<T, 8, 4>::zeros();
            m.fixed_view_mut::<4, 4>(0, 0).copy_from(&top);
            m.fixed_view_mut::<4, 4>(4, 0).copy_from(&bottom);
            m
        };
        let r_dc = right(&pair.q_dc);
        let l_ab = left(&pair.q_ab);
        let d_ab = stack(r_dc.transpose() * right(&u), right(&(r_dc * v)) * c);
        let d_dc = stack(left(&(l_ab * u)) * c, l_ab.transpose() * left(&v));
        (self.pseudo_inverse * d_ab, self.pseudo_inverse * d_dc)
    }
}
