//! Pinhole camera with radial–tangential distortion (OpenCV's `k1, k2, p1, p2` model; Shelley 2014 Eqs.
//! (5.3)–(5.7) with `k3 = 0`, `t1 = p1`, `t2 = p2`).
//!
//! A point `p_cam = (X, Y, Z)` in the camera frame (z forward, x right, y down) has normalised coordinates
//! `(x, y) = (X/Z, Y/Z)`, `r² = x² + y²`, and the distorted pixel
//! `u = fx·(x·d + 2p1·xy + p2·(r² + 2x²)) + cx`, `v = fy·(y·d + p1·(r² + 2y²) + 2p2·xy) + cy` with
//! `d = 1 + k1·r² + k2·r⁴`. The pixel origin is the centre of the top-left pixel, as in OpenCV.

use nalgebra::{Matrix2, Matrix2x3, SMatrix, Vector2, Vector3};

/// Entries of the intrinsic parameter vector `[fx, fy, cx, cy, k1, k2, p1, p2]` ([`PinholeRadTan::params`]).
pub const INTRINSIC_PARAMS: usize = 8;

use crate::{c, Real};

/// A pinhole camera with radial–tangential distortion.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PinholeRadTan<T> {
    /// Focal length along x, pixels.
    pub fx: T,
    /// Focal length along y, pixels.
    pub fy: T,
    /// Principal point x, pixels.
    pub cx: T,
    /// Principal point y, pixels.
    pub cy: T,
    /// Radial coefficients `k1`, `k2` and tangential `p1`, `p2` (OpenCV order).
    pub distortion: [T; 4],
}

impl<T: Real + Into<f64>> PinholeRadTan<T> {
    /// The same camera in another scalar type.
    pub fn cast<U: Real>(&self) -> PinholeRadTan<U> {
        PinholeRadTan {
            fx: crate::cast(self.fx),
            fy: crate::cast(self.fy),
            cx: crate::cast(self.cx),
            cy: crate::cast(self.cy),
            distortion: self.distortion.map(crate::cast),
        }
    }
}

impl<T: Real> PinholeRadTan<T> {
    /// Checks that the focal lengths are finite and positive and the other parameters finite.
    pub fn validate(&self) -> Result<(), crate::ConfigError> {
        crate::config::positive(self.fx, "camera.fx")?;
        crate::config::positive(self.fy, "camera.fy")?;
        if !(self.cx.is_finite() && self.cy.is_finite()) {
            return Err(crate::ConfigError { field: "camera.cx", requirement: "finite (cx and cy)" });
        }
        if !self.distortion.iter().all(|d| d.is_finite()) {
            return Err(crate::ConfigError { field: "camera.distortion", requirement: "four finite numbers" });
        }
        Ok(())
    }

    /// The distortion of normalised coordinates and its 2×2 Jacobian (Shelley 2014 Eq. (5.20) in the closed form
    /// `J_d` of the digest).
    pub fn distort(&self, xy: &Vector2<T>) -> (Vector2<T>, Matrix2<T>) {
        let [k1, k2, p1, p2] = self.distortion;
        let (x, y) = (xy.x, xy.y);
        let two = c::<T>(2.0);
        let r2 = x * x + y * y;
        let d = T::one() + k1 * r2 + k2 * r2 * r2;
        let dd = k1 + two * k2 * r2; // ∂d/∂(r²)
        let xd = x * d + two * p1 * x * y + p2 * (r2 + two * x * x);
        let yd = y * d + p1 * (r2 + two * y * y) + two * p2 * x * y;
        let cross = two * x * y * dd + two * p1 * x + two * p2 * y;
        let j = Matrix2::new(
            d + two * x * x * dd + two * p1 * y + c::<T>(6.0) * p2 * x,
            cross,
            cross,
            d + two * y * y * dd + c::<T>(6.0) * p1 * y + two * p2 * x,
        );
        (Vector2::new(xd, yd), j)
    }

    /// The parameters as one vector, `[fx, fy, cx, cy, k1, k2, p1, p2]` (the order of the MSCKF's intrinsic and
    /// distortion blocks).
    pub fn params(&self) -> [T; INTRINSIC_PARAMS] {
        let [k1, k2, p1, p2] = self.distortion;
        [self.fx, self.fy, self.cx, self.cy, k1, k2, p1, p2]
    }

    /// The camera of a parameter vector in the order of [`PinholeRadTan::params`].
    pub fn from_params(p: &[T; INTRINSIC_PARAMS]) -> Self {
        PinholeRadTan { fx: p[0], fy: p[1], cx: p[2], cy: p[3], distortion: [p[4], p[5], p[6], p[7]] }
    }

    /// The Jacobian of the pixel of `p_cam` with respect to the parameters `[fx, fy, cx, cy, k1, k2, p1, p2]`
    /// (Shelley 2014 Eq. (6.72), "a simple matter of differentiation of equation (5.4)"; the digest's table with
    /// `k3 = 0`): `∂u/∂fx = x_d`, `∂v/∂fy = y_d`, `∂u/∂cx = ∂v/∂cy = 1`, `∂(u, v)/∂k_j = (fx·x, fy·y)·r^{2j}`,
    /// `∂(u, v)/∂p1 = (2fx·xy, fy·(r² + 2y²))`, `∂(u, v)/∂p2 = (fx·(r² + 2x²), 2fy·xy)`. `None` unless `Z > 0` and
    /// the result is finite.
    pub fn intrinsic_jacobian(&self, p_cam: &Vector3<T>) -> Option<SMatrix<T, 2, INTRINSIC_PARAMS>> {
        let z = p_cam.z;
        if z <= T::zero() || !z.is_finite() {
            return None;
        }
        let (x, y) = (p_cam.x / z, p_cam.y / z);
        let (d, _) = self.distort(&Vector2::new(x, y));
        let two = c::<T>(2.0);
        let r2 = x * x + y * y;
        let (o, i) = (T::zero(), T::one());
        let (fx, fy) = (self.fx, self.fy);
        #[rustfmt::skip]
        let j = SMatrix::<T, 2, INTRINSIC_PARAMS>::from_row_slice(&[
            d.x, o, i, o, fx * x * r2, fx * x * r2 * r2, two * fx * x * y, fx * (r2 + two * x * x),
            o, d.y, o, i, fy * y * r2, fy * y * r2 * r2, fy * (r2 + two * y * y), two * fy * x * y,
        ]);
        j.iter().all(|v| v.is_finite()).then_some(j)
    }

    /// Pixel of a point in the camera frame; `None` unless `Z > 0` and finite.
    pub fn project(&self, p_cam: &Vector3<T>) -> Option<Vector2<T>> {
        self.project_with_jacobian(p_cam).map(|(uv, _)| uv)
    }

    /// Pixel of a point in the camera frame and its Jacobian with respect to the point, `J_h = diag(f)·J_d·J_n`
    /// (Shelley 2014 Eq. (5.20)); `None` unless `Z > 0` and the result is finite.
    pub fn project_with_jacobian(&self, p_cam: &Vector3<T>) -> Option<(Vector2<T>, Matrix2x3<T>)> {
        let z = p_cam.z;
        if z <= T::zero() || !z.is_finite() {
            return None;
        }
        let inv_z = T::one() / z;
        let xy = Vector2::new(p_cam.x * inv_z, p_cam.y * inv_z);
        let (d, jd) = self.distort(&xy);
        let uv = Vector2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy);
        let jn = Matrix2x3::new(inv_z, T::zero(), -xy.x * inv_z, T::zero(), inv_z, -xy.y * inv_z);
        let f = Matrix2::new(self.fx, T::zero(), T::zero(), self.fy);
        let j = f * jd * jn;
        (uv.iter().chain(j.iter()).all(|v| v.is_finite())).then_some((uv, j))
    }

    /// The normalised coordinates `(X/Z, Y/Z)` whose distorted pixel is `uv`, by Gauss–Newton on the distortion
    /// (at most 20 iterations, to 1e-12 of a normalised unit for f64); `None` if it does not converge (far outside
    /// the region where the distortion is invertible).
    pub fn undistort(&self, uv: &Vector2<T>) -> Option<Vector2<T>> {
        let target = Vector2::new((uv.x - self.cx) / self.fx, (uv.y - self.cy) / self.fy);
        let mut xy = target;
        let tol = T::default_epsilon() * c(1e4);
        for _ in 0..20 {
            let (d, j) = self.distort(&xy);
            let r = target - d;
            if r.norm() < tol {
                return Some(xy);
            }
            xy += j.try_inverse()? * r;
            if !(xy.x.is_finite() && xy.y.is_finite()) {
                return None;
            }
        }
        let (d, _) = self.distort(&xy);
        ((target - d).norm() < tol.sqrt()).then_some(xy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The intrinsic Jacobian against central differences of the projection (spec test B1).
    #[test]
    fn intrinsic_jacobian_matches_finite_differences() {
        let cam: PinholeRadTan<f64> =
            PinholeRadTan { fx: 458.7, fy: 457.3, cx: 367.2, cy: 248.4, distortion: [-0.283, 0.074, 2e-4, 1.8e-5] };
        for p in [Vector3::new(0.3, -0.2, 1.5), Vector3::new(-0.9, 0.6, 2.0), Vector3::new(0.01, 0.02, 7.0)] {
            let j = cam.intrinsic_jacobian(&p).expect("in front");
            for k in 0..INTRINSIC_PARAMS {
                let h = 1e-6 * (1.0 + cam.params()[k].abs());
                let moved = |s: f64| {
                    let mut q = cam.params();
                    q[k] += s * h;
                    PinholeRadTan::from_params(&q).project(&p).expect("in front")
                };
                let fd = (moved(1.0) - moved(-1.0)) / (2.0 * h);
                let err = (fd - j.column(k)).norm();
                assert!(err <= 1e-6 * (1.0 + fd.norm()), "column {k}: {fd:?} against {:?}", j.column(k));
            }
        }
        assert!(cam.intrinsic_jacobian(&Vector3::new(0.0, 0.0, -1.0)).is_none());
        assert_eq!(PinholeRadTan::from_params(&cam.params()), cam);
    }
}
