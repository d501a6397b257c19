//! Step 2 of the start in motion: Levenberg–Marquardt on the reprojection errors over velocity, the gravity
//! direction, the gyro-bias correction and the features, the features eliminated from each step.

use nalgebra::{Matrix2x3, Matrix3, SMatrix, SVector, Vector2, Vector3};

use super::{Feature, Window};
use crate::lie::so3;
use crate::{c, Real};

impl<T: Real, const F: usize, const K: usize> Window<T, F, K> {
    /// The reprojection cost (in σ², summed) of the used features at `est`, and with `step` the Gauss–Newton
    /// system reduced to the 8 parameters (features eliminated). False if a feature is behind a camera.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn reprojection(
        &self,
        used: &[bool; F],
        est: &Estimate<T>,
        features: &[Vector3<T>; F],
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
        sigma_n: T,
        mut step: Option<(&mut Step<T, F>, T)>,
    ) -> (T, bool) {
        let mut cost = T::zero();
        let mut ok = true;
        for j in 0..self.n_features {
            if !used[j] {
                continue;
            }
            let part = step.as_mut().map(|(step, lambda)| (&mut **step, *lambda));
            let (e, front) = self.feature_system(j, est, &features[j], r_bc, p_bc, sigma_n, part);
            cost += e;
            ok &= front;
        }
        if !ok {
            cost = T::max_value().unwrap_or(cost);
        }
        (cost, ok)
    }

    /// One observation's residual (in σ) and its Jacobians in `(f, θ)`: `None` behind the camera.
    #[allow(clippy::type_complexity, clippy::too_many_arguments)]
    pub(super) fn residual(
        &self,
        f: &Feature<T, K>,
        i: usize,
        est: &Estimate<T>,
        point: &Vector3<T>,
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
        sigma_n: T,
    ) -> Option<(Vector2<T>, Matrix2x3<T>, SMatrix<T, 2, 8>)> {
        let image = &self.images[usize::from(f.image[i])];
        let (t, half_t2) = (image.t_s, image.t_s * image.t_s * c(0.5));
        let r_k = self.rotation(image, &est.db);
        let g0 = est.n * self.gravity_mps2;
        let p_k = est.v0 * t + g0 * half_t2 + image.alpha + image.jac_alpha * est.db;
        let q = r_k.transpose() * (point - p_k);
        let p_c = r_bc.transpose() * (q - p_bc);
        if p_c.z <= c(1e-3) {
            return None;
        }
        let z_inv = T::one() / p_c.z;
        let pred = Vector2::new(p_c.x * z_inv, p_c.y * z_inv);
        let d_pi = Matrix2x3::new(z_inv, T::zero(), -p_c.x * z_inv * z_inv, T::zero(), z_inv, -p_c.y * z_inv * z_inv);
        let inv_sigma = T::one() / sigma_n;
        let r = (f.xy[i] - pred) * inv_sigma;
        // r = (x̄ − π(p_C))/σ: dr = −dπ·R_BCᵀ·dq/σ.
        let d_q = -d_pi * r_bc.transpose() * inv_sigma;
        let r_kt = r_k.transpose();
        let j_f = d_q * r_kt;
        let mut j_theta = SMatrix::<T, 2, 8>::zeros();
        j_theta.fixed_view_mut::<2, 3>(0, 0).copy_from(&(j_f * (-t)));
        let basis = tangent_basis(&est.n);
        j_theta.fixed_view_mut::<2, 2>(0, 3).copy_from(&(j_f * basis * (-half_t2 * self.gravity_mps2)));
        j_theta
            .fixed_view_mut::<2, 3>(0, 5)
            .copy_from(&(d_q * (-so3::hat(&q) * image.jac_bias) - j_f * image.jac_alpha));
        Some((r, j_f, j_theta))
    }

    /// A feature's cost (σ², summed over its observations) and whether it is in front of every camera; with `step`
    /// and its damping, also the feature's part of the reduced Gauss–Newton system, added to `step`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn feature_system(
        &self,
        j: usize,
        est: &Estimate<T>,
        point: &Vector3<T>,
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
        sigma_n: T,
        step: Option<(&mut Step<T, F>, T)>,
    ) -> (T, bool) {
        let f = &self.features[j];
        let (mut aff, mut aft, mut att) =
            (Matrix3::<T>::zeros(), SMatrix::<T, 3, 8>::zeros(), SMatrix::<T, 8, 8>::zeros());
        let (mut bf, mut bt) = (Vector3::<T>::zeros(), SVector::<T, 8>::zeros());
        let mut cost = T::zero();
        for i in 0..f.n {
            let Some((r, jf, jt)) = self.residual(f, i, est, point, r_bc, p_bc, sigma_n) else {
                return (cost, false);
            };
            cost += r.norm_squared();
            if step.is_none() {
                continue;
            }
            aff += jf.transpose() * jf;
            aft += jf.transpose() * jt;
            att += jt.transpose() * jt;
            bf -= jf.transpose() * r;
            bt -= jt.transpose() * r;
        }
        let Some((step, lambda)) = step else { return (cost, true) };
        // The step's damping, and a tiny one that keeps a feature with little parallax invertible.
        let damping =
            Matrix3::from_diagonal(&aff.diagonal()) * lambda + Matrix3::identity() * c::<T>(1e-9) * aff.trace();
        let Some(inv) = (aff + damping).try_inverse() else {
            return (cost, false);
        };
        step.h += att - aft.transpose() * inv * aft;
        step.g += bt - aft.transpose() * inv * bf;
        step.back[j] = (inv, aft, bf, *point);
        (cost, true)
    }
}

/// Two unit vectors orthogonal to the unit `n` and to each other.
pub(super) fn tangent_basis<T: Real>(n: &Vector3<T>) -> SMatrix<T, 3, 2> {
    let axis = if n.x.abs() < c(0.6) { Vector3::x() } else { Vector3::y() };
    let b1 = n.cross(&axis).normalize();
    let b2 = n.cross(&b1);
    SMatrix::<T, 3, 2>::from_columns(&[b1, b2])
}

/// The refined parameters: `v₀`, the gravity direction `n`, the gyro-bias correction.
#[derive(Debug, Clone, Copy)]
pub(super) struct Estimate<T: Real> {
    pub(super) v0: Vector3<T>,
    pub(super) n: Vector3<T>,
    pub(super) db: Vector3<T>,
}

impl<T: Real> Estimate<T> {
    pub(super) fn apply(&mut self, dx: &SVector<T, 8>) {
        self.v0 += dx.fixed_rows::<3>(0);
        let basis = tangent_basis(&self.n);
        self.n = (self.n + basis * dx.fixed_rows::<2>(3)).normalize();
        self.db += dx.fixed_rows::<3>(5);
    }
}

/// What a feature needs for its back-substitution: `(A_ff)⁻¹`, `A_fθ`, `b_f` and its position.
type Back<T> = (Matrix3<T>, SMatrix<T, 3, 8>, Vector3<T>, Vector3<T>);

/// The reduced Gauss–Newton system and what each feature needs for its back-substitution.
pub(super) struct Step<T: Real, const F: usize> {
    pub(super) h: SMatrix<T, 8, 8>,
    pub(super) g: SVector<T, 8>,
    pub(super) back: [Back<T>; F],
}

impl<T: Real, const F: usize> Default for Step<T, F> {
    fn default() -> Self {
        Step {
            h: SMatrix::zeros(),
            g: SVector::zeros(),
            back: [(Matrix3::zeros(), SMatrix::zeros(), Vector3::zeros(), Vector3::zeros()); F],
        }
    }
}

impl<T: Real, const F: usize> Step<T, F> {
    /// Feature `j` after the step `dx` of the parameters: `f + (A_ff)⁻¹(b_f − A_fθ dx)`.
    pub(super) fn back_substitute(&self, j: usize, dx: &SVector<T, 8>) -> Vector3<T> {
        let (inv, aft, bf, point) = &self.back[j];
        point + inv * (bf - aft * dx)
    }
}
