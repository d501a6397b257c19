//! Step 1 of the start in motion: the ray constraints `[b]×(f_j − c_k) = 0`, each feature eliminated (a 3×3 Schur
//! complement), the 6×6 system in velocity and gravity, and `|g₀| = g` imposed by the secular equation.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use super::{Feature, Image, Window};
use crate::lie::so3;
use crate::linalg::{cholesky_lower, cholesky_solve};
use crate::{c, Real};

impl<T: Real, const F: usize, const K: usize> Window<T, F, K> {
    /// The bearing of observation `i` of `f` in `B₀` (unit), with the rotation corrected by `db`.
    pub(super) fn bearing(&self, f: &Feature<T, K>, i: usize, r_bc: &Matrix3<T>, db: &Vector3<T>) -> Vector3<T> {
        let image = &self.images[usize::from(f.image[i])];
        let xy = f.xy[i];
        let r = self.rotation(image, db);
        (r * r_bc * Vector3::new(xy.x, xy.y, T::one())).normalize()
    }

    /// `R_k` with the bias correction `db`.
    pub(super) fn rotation(&self, image: &Image<T>, db: &Vector3<T>) -> Matrix3<T> {
        image.body0_from_body * so3::exp(&(-image.jac_bias * db)).to_rotation_matrix().into_inner()
    }

    /// The known part of the camera centre of an image: `α_k + R_k p_BC`.
    fn centre_offset(&self, image: &Image<T>, p_bc: &Vector3<T>, db: &Vector3<T>) -> Vector3<T> {
        image.alpha + self.rotation(image, db) * p_bc
    }

    /// A feature's accumulated normal equations of the linear solve: `(AᵀA, AᵀB, BᵀB, Aᵀc, Bᵀc, cᵀc)`.
    fn normal_equations(&self, j: usize, r_bc: &Matrix3<T>, p_bc: &Vector3<T>) -> Normal<T> {
        let f = &self.features[j];
        let mut n = Normal::default();
        for i in 0..f.n {
            let image = &self.images[usize::from(f.image[i])];
            let b = self.bearing(f, i, r_bc, &Vector3::zeros());
            let s = Matrix3::identity() - b * b.transpose();
            let d = self.centre_offset(image, p_bc, &Vector3::zeros());
            let (t, half_t2) = (image.t_s, image.t_s * image.t_s * c(0.5));
            let mut bm = SMatrix::<T, 3, 6>::zeros();
            bm.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-s * t));
            bm.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-s * half_t2));
            // With A = [b]×: AᵀA = S, AᵀB = [−tS, −½t²S], Aᵀc = S·d (c = [b]×d), B = [−t[b]×, −½t²[b]×].
            n.ata += s;
            n.atb += bm;
            let bt = SMatrix::<T, 6, 3>::from_fn(|r, col| {
                let w = if r < 3 { -t } else { -half_t2 };
                s[(r % 3, col)] * w
            });
            let ws = [t * t, t * half_t2, half_t2 * half_t2];
            for (r0, c0, w) in [(0, 0, ws[0]), (0, 3, ws[1]), (3, 0, ws[1]), (3, 3, ws[2])] {
                let mut block = n.btb.fixed_view_mut::<3, 3>(r0, c0);
                block += s * w;
            }
            let sd = s * d;
            n.atc += sd;
            n.btc += bt * d;
            n.ctc += d.dot(&sd);
        }
        n
    }

    /// The linear solve over the used features with their weights: `x = (v₀, g₀)` and each feature's cost at it.
    pub(super) fn linear(
        &self,
        used: &[bool; F],
        weights: &[T; F],
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
    ) -> Option<(SVector<T, 6>, [T; F])> {
        let (h, g, parts) = self.reduced(used, weights, r_bc, p_bc)?;
        let l = cholesky_lower(&h)?;
        let x = cholesky_solve(&l, &g);
        let mut costs = [T::zero(); F];
        for j in 0..self.n_features {
            if used[j] {
                let (hj, gj, kj) = &parts[j];
                costs[j] = ((x.transpose() * hj * x)[0] - gj.dot(&x) * c(2.0) + *kj) * weights[j];
            }
        }
        Some((x, costs))
    }

    /// The reduced system `H x = g` of the linear solve and each feature's (unweighted) part of it.
    #[allow(clippy::type_complexity)]
    fn reduced(
        &self,
        used: &[bool; F],
        weights: &[T; F],
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
    ) -> Option<(SMatrix<T, 6, 6>, SVector<T, 6>, [(SMatrix<T, 6, 6>, SVector<T, 6>, T); F])> {
        let mut h = SMatrix::<T, 6, 6>::zeros();
        let mut g = SVector::<T, 6>::zeros();
        let mut parts = [(SMatrix::<T, 6, 6>::zeros(), SVector::<T, 6>::zeros(), T::zero()); F];
        for j in 0..self.n_features {
            if !used[j] {
                continue;
            }
            let n = self.normal_equations(j, r_bc, p_bc);
            let inv = n.ata.try_inverse()?;
            let hj = n.btb - n.atb.transpose() * inv * n.atb;
            let gj = n.btc - n.atb.transpose() * inv * n.atc;
            let kj = n.ctc - (n.atc.transpose() * inv * n.atc)[0];
            h += hj * weights[j];
            g += gj * weights[j];
            parts[j] = (hj, gj, kj);
        }
        Some((h, g, parts))
    }

    /// The position of feature `j` at `x = (v₀, g₀)` (the linear solve's elimination).
    pub(super) fn feature_position(
        &self,
        j: usize,
        x: &SVector<T, 6>,
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
    ) -> Option<Vector3<T>> {
        let n = self.normal_equations(j, r_bc, p_bc);
        let f = n.ata.try_inverse()? * (n.atc - n.atb * x);
        f.iter().all(|v| v.is_finite()).then_some(f)
    }

    /// The depth of feature `j` along its first bearing at `x`.
    pub(super) fn depth(&self, j: usize, x: &SVector<T, 6>, r_bc: &Matrix3<T>, p_bc: &Vector3<T>) -> Option<T> {
        let f = self.feature_position(j, x, r_bc, p_bc)?;
        let feat = &self.features[j];
        let image = &self.images[usize::from(feat.image[0])];
        let (v0, g0) = (x.fixed_rows::<3>(0).into_owned(), x.fixed_rows::<3>(3).into_owned());
        let centre =
            v0 * image.t_s + g0 * (image.t_s * image.t_s * c(0.5)) + self.centre_offset(image, p_bc, &Vector3::zeros());
        Some((f - centre).dot(&self.bearing(feat, 0, r_bc, &Vector3::zeros())))
    }

    /// The linear solve with `|g₀| = g` imposed: minimises the reduced quadratic `xᵀHx − 2gᵀx` with `v₀` free and
    /// `g₀ = g·n` on the sphere, by the secular equation of `n`. Returns `(v₀, n)`.
    pub(super) fn constrain(
        &self,
        used: &[bool; F],
        weights: &[T; F],
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
    ) -> Option<(Vector3<T>, Vector3<T>)> {
        let (h, g, _) = self.reduced(used, weights, r_bc, p_bc)?;
        let hvv = h.fixed_view::<3, 3>(0, 0).into_owned();
        let hvg = h.fixed_view::<3, 3>(0, 3).into_owned();
        let hgg = h.fixed_view::<3, 3>(3, 3).into_owned();
        let (gv, gg) = (g.fixed_rows::<3>(0).into_owned(), g.fixed_rows::<3>(3).into_owned());
        let hvv_inv = hvv.try_inverse()?;
        // In n: G²·nᵀMn − 2G·mᵀn.
        let m = hgg - hvg.transpose() * hvv_inv * hvg;
        let mv = gg - hvg.transpose() * hvv_inv * gv;
        let big_g = self.gravity_mps2;
        let sym: Matrix3<T> = (m + m.transpose()) * (c::<T>(0.5) * big_g * big_g);
        let eig = nalgebra::SymmetricEigen::new(sym);
        let q: Vector3<T> = eig.eigenvectors.transpose() * mv * big_g;
        let mu: Vector3<T> = eig.eigenvalues;
        let mu_min = mu.min();
        // |n(λ)|² = Σ qᵢ²/(μᵢ − λ)² = 1 for λ < μ_min: bisection.
        let norm2 = |lambda: T| (0..3).map(|i| (q[i] / (mu[i] - lambda)).powi(2)).fold(T::zero(), |a, b| a + b);
        let scale = mu.amax().max(q.amax()).max(T::one());
        let (mut lo, mut hi) = (mu_min - scale * c(1e3), mu_min);
        if norm2(lo) > T::one() {
            return None;
        }
        for _ in 0..200 {
            let mid = (lo + hi) * c(0.5);
            if norm2(mid) > T::one() {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let lambda = lo;
        let n_eig = Vector3::from_fn(|i, _| q[i] / (mu[i] - lambda));
        let n: Vector3<T> = (eig.eigenvectors * n_eig).try_normalize(T::default_epsilon())?;
        let v0 = hvv_inv * (gv - hvg * (n * big_g));
        (v0.iter().chain(n.iter()).all(|v| v.is_finite())).then_some((v0, n))
    }
}

pub(super) fn concat<T: Real>(a: &Vector3<T>, b: &Vector3<T>) -> SVector<T, 6> {
    SVector::<T, 6>::from_fn(|i, _| if i < 3 { a[i] } else { b[i - 3] })
}

pub(super) fn median<T: Real>(values: &mut [T]) -> T {
    if values.is_empty() {
        return T::zero();
    }
    values.sort_unstable_by(|a, b| a.partial_cmp(b).unwrap_or(core::cmp::Ordering::Equal));
    values[values.len() / 2]
}

#[derive(Debug, Clone, Copy)]
struct Normal<T: Real> {
    ata: Matrix3<T>,
    atb: SMatrix<T, 3, 6>,
    btb: SMatrix<T, 6, 6>,
    atc: Vector3<T>,
    btc: SVector<T, 6>,
    ctc: T,
}

impl<T: Real> Default for Normal<T> {
    fn default() -> Self {
        Normal {
            ata: Matrix3::zeros(),
            atb: SMatrix::zeros(),
            btb: SMatrix::zeros(),
            atc: Vector3::zeros(),
            btc: SVector::zeros(),
            ctc: T::zero(),
        }
    }
}
