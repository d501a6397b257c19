//! The pose of a planar target from one image (\[Hol08\] Sec. 3.2.2, the "reduced" camera-calibration problem:
//! extrinsics only): a normalised DLT homography (Zhang 2000), its decomposition into a rotation and a translation,
//! then Gauss–Newton on the reprojection error in normalised image coordinates. `no_std`, no buffer.

use nalgebra::{Isometry3, Matrix3, SMatrix, SymmetricEigen, Translation3, UnitQuaternion, Vector2, Vector3};

use super::HolError;
use crate::lie::so3;
use crate::Real;

/// A target pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarPose<T: Real> {
    /// `p_cam = T·p_target`.
    pub cam_from_target: Isometry3<T>,
    /// RMS of the reprojection error in normalised image units (multiply by the focal length for pixels).
    pub rms_normalised: T,
}

/// The pose of a planar target (its points at `z = 0`) from `n ≥ 4` correspondences `point(k) = (target x y,
/// undistorted normalised image point)`.
pub fn planar_pose<T: Real>(
    n: usize,
    point: impl Fn(usize) -> (Vector2<T>, Vector2<T>),
) -> Result<PlanarPose<T>, HolError> {
    if n < 4 {
        return Err(HolError::TooFewPairs { needed: 4, got: n });
    }
    let c = crate::c::<T>;
    let nf = c(n as f64);
    let mean = (0..n).map(|k| point(k).0).fold(Vector2::zeros(), |m, p| m + p) / nf;
    let spread = (0..n).map(|k| (point(k).0 - mean).norm()).fold(T::zero(), |s, d| s + d) / nf;
    if spread <= T::zero() || !spread.is_finite() {
        return Err(HolError::Unobservable);
    }
    let s = c(core::f64::consts::SQRT_2) / spread;
    // DLT on normalised target coordinates: Σ aᵀa of the two rows of each point, smallest eigenvector.
    let mut m = SMatrix::<T, 9, 9>::zeros();
    for k in 0..n {
        let (p, x) = point(k);
        let q = (p - mean) * s;
        let rows = [
            [q.x, q.y, T::one(), T::zero(), T::zero(), T::zero(), -x.x * q.x, -x.x * q.y, -x.x],
            [T::zero(), T::zero(), T::zero(), q.x, q.y, T::one(), -x.y * q.x, -x.y * q.y, -x.y],
        ];
        for r in rows {
            let a = SMatrix::<T, 9, 1>::from_row_slice(&r);
            m += a * a.transpose();
        }
    }
    let eig = SymmetricEigen::new(m);
    let k_min = (0..9)
        .min_by(|&i, &j| eig.eigenvalues[i].partial_cmp(&eig.eigenvalues[j]).unwrap_or(core::cmp::Ordering::Equal))
        .unwrap_or(0);
    let h = eig.eigenvectors.column(k_min);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let denorm = Matrix3::new(s, T::zero(), -s * mean.x, T::zero(), s, -s * mean.y, T::zero(), T::zero(), T::one());
    let hm = hn * denorm;
    let (h1, h2, h3) = (hm.column(0).into_owned(), hm.column(1).into_owned(), hm.column(2).into_owned());
    let mut lambda = c(2.0) / (h1.norm() + h2.norm());
    if (h3 * lambda).z < T::zero() {
        lambda = -lambda;
    }
    let (r1, r2) = (h1 * lambda, h2 * lambda);
    let r = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    let (r, _) = so3::nearest_rotation(&r).ok_or(HolError::Numerical)?;
    let mut rot = UnitQuaternion::from_matrix(&r);
    let mut t = h3 * lambda;
    // Gauss–Newton on the normalised reprojection error, right perturbation R ← R·Exp(δθ).
    let mut rms = T::zero();
    for _ in 0..10 {
        let rm = rot.to_rotation_matrix().into_inner();
        let mut jtj = SMatrix::<T, 6, 6>::zeros();
        let mut jtr = SMatrix::<T, 6, 1>::zeros();
        let mut sq = T::zero();
        for k in 0..n {
            let (p, x) = point(k);
            let pt = Vector3::new(p.x, p.y, T::zero());
            let pc = rm * pt + t;
            if pc.z <= T::zero() {
                return Err(HolError::Numerical);
            }
            let e = Vector2::new(pc.x / pc.z - x.x, pc.y / pc.z - x.y);
            sq += e.norm_squared();
            let dpi = SMatrix::<T, 2, 3>::new(
                T::one() / pc.z,
                T::zero(),
                -pc.x / (pc.z * pc.z),
                T::zero(),
                T::one() / pc.z,
                -pc.y / (pc.z * pc.z),
            );
            let mut j = SMatrix::<T, 2, 6>::zeros();
            j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(dpi * (-rm * so3::hat(&pt))));
            j.fixed_view_mut::<2, 3>(0, 3).copy_from(&dpi);
            jtj += j.transpose() * j;
            jtr += j.transpose() * e;
        }
        rms = (sq / nf).sqrt();
        let Some(step) = jtj.cholesky().map(|ch| ch.solve(&(-jtr))) else { return Err(HolError::Unobservable) };
        rot *= so3::exp(&Vector3::new(step[0], step[1], step[2]));
        t += Vector3::new(step[3], step[4], step[5]);
        if step.norm() < c(1e-12) {
            break;
        }
    }
    if !rms.is_finite() {
        return Err(HolError::Numerical);
    }
    Ok(PlanarPose { cam_from_target: Isometry3::from_parts(Translation3::from(t), rot), rms_normalised: rms })
}
