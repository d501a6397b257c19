//! The MSCKF's visual measurement (Shelley 2014 Secs. 5.2–5.3, 6.5): the projection of a feature seen from a
//! cloned IMU pose through the camera–IMU extrinsics, its Jacobians, the inverse-depth Gauss–Newton
//! triangulation, and the left-null-space projection that removes the feature from the residual.
//!
//! Conventions (crate root): a clone is an IMU pose `world_from_body` with the world-frame error
//! `R = Exp(δθ)·R̂`, `p = p̂ + δp`; the extrinsics are `imu_from_cam = (R_bc, p_bc)` with `R_bc = Exp(δφ)·R̂_bc`
//! (error in the IMU frame) and `p_bc = p̂_bc + δp_bc`. The point in the camera is
//! `p_c = R_bcᵀ·(R_wbᵀ·(p_f − p_wb) − p_bc)` (Eqs. (5.8)–(5.9), (6.50) with the camera pose written in the IMU
//! frame).

use nalgebra::{Dyn, Isometry3, Matrix2x3, Matrix3, MatrixViewMut, Point3, SMatrix, Vector2, Vector3};

use crate::camera::{PinholeRadTan, INTRINSIC_PARAMS};
use crate::lie::so3;
use crate::{c, Real};

/// Jacobians of a pixel `z = π(p_c)` with respect to the error states (each 2×3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelJacobians<T: Real> {
    /// The predicted pixel.
    pub uv_px: Vector2<T>,
    /// With respect to the clone's orientation error `δθ` (world frame).
    pub d_theta: Matrix2x3<T>,
    /// With respect to the clone's position.
    pub d_pos: Matrix2x3<T>,
    /// With respect to the extrinsic rotation error `δφ` (IMU frame).
    pub d_rot_extrinsic: Matrix2x3<T>,
    /// With respect to the extrinsic translation `p_bc`.
    pub d_pos_extrinsic: Matrix2x3<T>,
    /// With respect to the feature's world position (`H_f`, Eq. (6.73)).
    pub d_feature: Matrix2x3<T>,
    /// With respect to the camera's parameters `[fx, fy, cx, cy, k1, k2, p1, p2]` (Eq. (6.72),
    /// [`PinholeRadTan::intrinsic_jacobian`]).
    pub d_intrinsics: SMatrix<T, 2, INTRINSIC_PARAMS>,
}

/// The pixel of a world point seen from the IMU pose `world_from_body` through `imu_from_cam`, with its Jacobians
/// (Eqs. (6.66)–(6.68), (6.73) in this parametrisation):
/// `∂p_c/∂δθ = R_bcᵀR_wbᵀ[p_f − p_wb]×`, `∂p_c/∂p_wb = −R_bcᵀR_wbᵀ`, `∂p_c/∂δφ = R_bcᵀ[R_wbᵀ(p_f − p_wb) − p_bc]×`,
/// `∂p_c/∂p_bc = −R_bcᵀ`, `∂p_c/∂p_f = R_bcᵀR_wbᵀ`, each times `J_h` (5.20). `None` behind the camera.
pub fn pixel_jacobians<T: Real>(
    camera: &PinholeRadTan<T>,
    world_from_body: &Isometry3<T>,
    imu_from_cam: &Isometry3<T>,
    p_feature_world: &Vector3<T>,
) -> Option<PixelJacobians<T>> {
    pixel_jacobians_first_estimate(camera, world_from_body, world_from_body, imu_from_cam, p_feature_world)
}

/// [`pixel_jacobians`] at the current pose, with the clone blocks and the feature block evaluated at the clone's
/// first estimate `first_estimate` (first-estimate Jacobians, as OpenVINS does: the pixel and the projection
/// derivative `J_h` stay at the current point, the geometry `R_wb`, `p_wb` of the clone is the first estimate).
pub fn pixel_jacobians_first_estimate<T: Real>(
    camera: &PinholeRadTan<T>,
    world_from_body: &Isometry3<T>,
    first_estimate: &Isometry3<T>,
    imu_from_cam: &Isometry3<T>,
    p_feature_world: &Vector3<T>,
) -> Option<PixelJacobians<T>> {
    pixel_jacobians_landmark(camera, world_from_body, first_estimate, imu_from_cam, p_feature_world, p_feature_world)
}

/// [`pixel_jacobians_first_estimate`] for a landmark kept in the state: the geometry of the Jacobians also takes the
/// landmark at its first estimate `first_feature` (as OpenVINS does for its SLAM features), so that
/// `∂h/∂p_clone = −∂h/∂p_f` exactly and a pixel stays blind to the global translation.
pub fn pixel_jacobians_landmark<T: Real>(
    camera: &PinholeRadTan<T>,
    world_from_body: &Isometry3<T>,
    first_estimate: &Isometry3<T>,
    imu_from_cam: &Isometry3<T>,
    p_feature_world: &Vector3<T>,
    first_feature: &Vector3<T>,
) -> Option<PixelJacobians<T>> {
    let r_wb = world_from_body.rotation.to_rotation_matrix().into_inner();
    let r_bc = imu_from_cam.rotation.to_rotation_matrix().into_inner();
    let x_b = r_wb.transpose() * (p_feature_world - world_from_body.translation.vector);
    let u = x_b - imu_from_cam.translation.vector;
    let p_c = r_bc.transpose() * u;
    let (uv, j_h) = camera.project_with_jacobian(&p_c)?;
    let d_intrinsics = camera.intrinsic_jacobian(&p_c)?;
    let r_fe = first_estimate.rotation.to_rotation_matrix().into_inner();
    let r_cw = r_bc.transpose() * r_fe.transpose();
    let d = first_feature - first_estimate.translation.vector;
    Some(PixelJacobians {
        uv_px: uv,
        d_theta: j_h * r_cw * so3::hat(&d),
        d_pos: -(j_h * r_cw),
        d_rot_extrinsic: j_h * r_bc.transpose() * so3::hat(&u),
        d_pos_extrinsic: -(j_h * r_bc.transpose()),
        d_feature: j_h * r_cw,
        d_intrinsics,
    })
}

/// A pixel's Jacobians under a rolling shutter (Shelley 2014 Secs. 5.3, 6.5.1, for rows): the pixel at row `v` of
/// an image of `rows` rows is seen `Δt = k·t_r` after its clone, `k = v/rows − ½`, from the clone's pose moved
/// across the readout, `R(Δt) = R·Exp(ω̂Δt)`, `p(Δt) = p + vΔt` (Eqs. (6.55)–(6.56): the position to first order
/// in the velocity; the orientation through the body rate at cloning, held over the readout).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowJacobians<T: Real> {
    /// The pixel's Jacobians at the row's pose (`d_theta`, `d_pos` with respect to the clone's errors, which move
    /// the row's pose alike; Eq. (6.67)).
    pub pixel: PixelJacobians<T>,
    /// With respect to the clone's velocity, `Δt·∂z/∂p` (Eq. (6.67), `H_v = −(k t_r/N) M`).
    pub d_vel: Matrix2x3<T>,
    /// With respect to the readout time, `k·∂z/∂Δt` (Eq. (6.70), `∂z/∂t_r = (k/N)·∂z/∂t_d`), with
    /// `∂z/∂Δt = ∂z/∂δθ·R(Δt)ω̂ + ∂z/∂p·v`.
    pub d_readout: Vector2<T>,
}

/// The row fraction `k = v/rows − ½` of a pixel row `v` (the middle row is read at the image's time).
pub fn row_fraction<T: Real>(v_px: T, rows: u32) -> T {
    v_px / c(f64::from(rows)) - c(0.5)
}

/// A pose `Δt` later, moved with the world velocity `vel` and the body rate `rate_body` (the rolling shutter's
/// row pose, [`RowJacobians`]).
pub fn pose_after<T: Real>(
    world_from_body: &Isometry3<T>,
    vel_world_mps: &Vector3<T>,
    rate_body_rps: &Vector3<T>,
    dt_s: T,
) -> Isometry3<T> {
    let rotation = world_from_body.rotation * so3::exp(&(rate_body_rps * dt_s));
    let translation = world_from_body.translation.vector + vel_world_mps * dt_s;
    Isometry3::from_parts(translation.into(), rotation)
}

/// [`pixel_jacobians_landmark`] for the pixel at row fraction `k` (measured row, [`row_fraction`]) of a clone
/// read out in `readout_s` (see [`RowJacobians`]): the current pose and the first estimate both move by
/// `Δt = k·readout_s` with the clone's velocity and body rate.
#[allow(clippy::too_many_arguments)]
pub fn row_pixel_jacobians<T: Real>(
    camera: &PinholeRadTan<T>,
    clone: (&Isometry3<T>, &Isometry3<T>, &Vector3<T>, &Vector3<T>),
    imu_from_cam: &Isometry3<T>,
    p_feature_world: &Vector3<T>,
    first_feature: &Vector3<T>,
    k: T,
    readout_s: T,
) -> Option<RowJacobians<T>> {
    let (world_from_body, first_estimate, vel, rate) = clone;
    let dt = k * readout_s;
    let pose = pose_after(world_from_body, vel, rate, dt);
    let first = pose_after(first_estimate, vel, rate, dt);
    let pixel = pixel_jacobians_landmark(camera, &pose, &first, imu_from_cam, p_feature_world, first_feature)?;
    let omega_world = first.rotation * rate;
    Some(RowJacobians {
        pixel,
        d_vel: pixel.d_pos * dt,
        d_readout: (pixel.d_theta * omega_world + pixel.d_pos * vel) * k,
    })
}

/// Settings of the triangulation.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TriangulationConfig<T> {
    /// Gauss–Newton iterations at most. Default 10.
    pub max_iterations: usize,
    /// Stop when the inverse-depth parameters move less than this (relative). Default 1e-9.
    pub step_tolerance: T,
    /// Reject points closer than this to any observing camera, m. Default 0.1.
    pub min_depth_m: T,
    /// Reject points farther than this from the anchor camera, m. Default 60.
    pub max_depth_m: T,
    /// Reject when the RMS reprojection error exceeds this, px. Default 4.
    pub max_rms_px: T,
}

impl<T: Real + Into<f64>> TriangulationConfig<T> {
    /// The same settings in another scalar type.
    pub fn cast<U: Real>(&self) -> TriangulationConfig<U> {
        TriangulationConfig {
            max_iterations: self.max_iterations,
            step_tolerance: crate::cast(self.step_tolerance),
            min_depth_m: crate::cast(self.min_depth_m),
            max_depth_m: crate::cast(self.max_depth_m),
            max_rms_px: crate::cast(self.max_rms_px),
        }
    }
}

impl<T: Real> TriangulationConfig<T> {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), crate::ConfigError> {
        if self.max_iterations == 0 {
            return Err(crate::ConfigError { field: "triangulation.max_iterations", requirement: "at least 1" });
        }
        crate::config::positive(self.step_tolerance, "triangulation.step_tolerance")?;
        crate::config::positive(self.min_depth_m, "triangulation.min_depth_m")?;
        if !(self.max_depth_m.is_finite() && self.max_depth_m > self.min_depth_m) {
            return Err(crate::ConfigError {
                field: "triangulation.max_depth_m",
                requirement: "finite and > triangulation.min_depth_m",
            });
        }
        crate::config::positive(self.max_rms_px, "triangulation.max_rms_px")
    }
}

impl<T: Real> Default for TriangulationConfig<T> {
    fn default() -> Self {
        TriangulationConfig {
            max_iterations: 10,
            step_tolerance: c(1e-9),
            min_depth_m: c(0.1),
            max_depth_m: c(60.0),
            max_rms_px: c(4.0),
        }
    }
}

/// The anchor-relative geometry `g_i(θ) = R_{Ci,C0}·[α, β, 1]ᵀ + ρ·p_{Ci,C0}` (Eqs. (5.11)–(5.16)).
fn g<T: Real>(rel: &Isometry3<T>, theta: &Vector3<T>) -> Vector3<T> {
    rel.rotation * Vector3::new(theta.x, theta.y, T::one()) + rel.translation.vector * theta.z
}

/// Triangulates a feature from its pixels `uvs[i]` in the cameras `world_from_cams[i]` (at least 2) by
/// inverse-depth Gauss–Newton in the first camera (Eqs. (5.17)–(5.22)): `θ = (α, β, ρ) = (X/Z, Y/Z, 1/Z)` in
/// camera 0, `θ ← θ + (JᵀJ)⁻¹Jᵀ(z − h(g(θ)))` with `J = ∂h/∂θ` (the sign fixed, errata 4), started from the
/// undistorted first pixel and the depth of the two-ray midpoint between the first and the last camera.
/// An inverse depth below `1/max_depth_m` (too little parallax, or behind the cameras) is rejected.
/// Returns the world point, or `None` when it is not usable (closer than `min_depth_m` to a camera, no
/// convergence, reprojection RMS too large).
pub fn triangulate<T: Real>(
    camera: &PinholeRadTan<T>,
    world_from_cams: &[Isometry3<T>],
    uvs: &[Vector2<T>],
    config: &TriangulationConfig<T>,
) -> Option<Vector3<T>> {
    let n = world_from_cams.len();
    if n < 2 || uvs.len() != n {
        return None;
    }
    let c0 = &world_from_cams[0];
    // Initial guess: the first ray, depth from the midpoint with the last ray.
    let xy0 = camera.undistort(&uvs[0])?;
    let xyl = camera.undistort(&uvs[n - 1])?;
    let cl = &world_from_cams[n - 1];
    let d0 = c0.rotation * Vector3::new(xy0.x, xy0.y, T::one());
    let dl = cl.rotation * Vector3::new(xyl.x, xyl.y, T::one());
    let w = c0.translation.vector - cl.translation.vector;
    let (a, b, cc, d, e) = (d0.dot(&d0), d0.dot(&dl), dl.dot(&dl), d0.dot(&w), dl.dot(&w));
    let den = a * cc - b * b;
    let mut depth = if den > T::default_epsilon() * a * cc { (b * e - cc * d) / den } else { c(5.0) };
    if !(depth > config.min_depth_m && depth < config.max_depth_m) {
        depth = c(5.0);
    }
    let mut theta = Vector3::new(xy0.x, xy0.y, T::one() / depth);
    // Cameras relative to the anchor: C_i from C_0.
    let rel = |i: usize| world_from_cams[i].inverse() * c0;
    for _ in 0..config.max_iterations {
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for (i, uv) in uvs.iter().enumerate() {
            let r = rel(i);
            let gi = g(&r, &theta);
            let (h, j_h) = camera.project_with_jacobian(&gi)?;
            let r_mat = r.rotation.to_rotation_matrix().into_inner();
            let mut dg = Matrix3::zeros();
            dg.set_column(0, &r_mat.column(0));
            dg.set_column(1, &r_mat.column(1));
            dg.set_column(2, &r.translation.vector);
            let j = j_h * dg;
            jtj += j.transpose() * j;
            jtr += j.transpose() * (uv - h);
        }
        let step = jtj.try_inverse()? * jtr;
        theta += step;
        if step.norm() <= config.step_tolerance * (T::one() + theta.norm()) {
            break;
        }
    }
    if !theta.iter().all(|v| v.is_finite()) || theta.z <= T::one() / config.max_depth_m {
        return None;
    }
    let p_c0 = Vector3::new(theta.x, theta.y, T::one()) / theta.z;
    let p_world = (c0 * Point3::from(p_c0)).coords;
    let mut sq = T::zero();
    for (cam, uv) in world_from_cams.iter().zip(uvs) {
        let p_c = cam.inverse_transform_point(&Point3::from(p_world)).coords;
        if p_c.z < config.min_depth_m {
            return None;
        }
        sq += (camera.project(&p_c)? - uv).norm_squared();
    }
    let rms = (sq / c((2 * n) as f64)).sqrt();
    (rms <= config.max_rms_px).then_some(p_world)
}

/// The rows of a track up to which [`nullspace_project`] reflects along a copy of the reflection's vector (longer
/// tracks index the views directly).
const MAX_PROJECTED_ROWS: usize = 64;

/// Projects a stacked linearised residual `r = H_x·x̃ + H_f·p̃_f + n` onto the left null space of `H_f`
/// (Eqs. (6.76)–(6.78)): Householder reflections make `H_f` (rows × 3) upper triangular and are applied to
/// `h_x` and `r` too; rows `3..` then hold `A·H_x` and `A·r` with `AᵀA = I` (errata 5: `A_iᵀH_f = 0`,
/// `A_iᵀA_i = I`). Returns false when `H_f` is rank-deficient (the feature is not determined). Works in place on
/// views, so that the caller owns the storage.
pub fn nullspace_project<T: Real>(
    h_f: &mut MatrixViewMut<'_, T, Dyn, Dyn>,
    h_x: &mut MatrixViewMut<'_, T, Dyn, Dyn>,
    r: &mut [T],
) -> bool {
    let rows = h_f.nrows();
    if rows < 4 || h_f.ncols() != 3 || h_x.nrows() != rows || r.len() != rows {
        return false;
    }
    let scale = h_f.iter().fold(T::zero(), |m, v| m.max(v.abs()));
    // A track sees a few clones of the window: the columns of H_x it leaves zero stay zero under the reflections
    // (a bit per column; columns past the bits are all taken).
    let mut seen = [0u64; 16];
    for j in 0..h_x.ncols().min(16 * 64) {
        if h_x.column(j).iter().any(|x| *x != T::zero()) {
            seen[j / 64] |= 1 << (j % 64);
        }
    }
    let seen = |j: usize| j >= 16 * 64 || seen[j / 64] & (1 << (j % 64)) != 0;
    for col in 0..3 {
        // Householder vector for column `col`, rows col..
        let mut norm_sq = T::zero();
        for i in col..rows {
            norm_sq += h_f[(i, col)] * h_f[(i, col)];
        }
        let norm = norm_sq.sqrt();
        if !(norm > T::default_epsilon() * c(1e3) * scale && norm.is_finite()) {
            return false;
        }
        let alpha = if h_f[(col, col)] > T::zero() { -norm } else { norm };
        let v0 = h_f[(col, col)] - alpha;
        // v = (v0, h_f[col+1.., col]); β = 2 / vᵀv.
        let mut vtv = v0 * v0;
        for i in (col + 1)..rows {
            vtv += h_f[(i, col)] * h_f[(i, col)];
        }
        if vtv == T::zero() {
            continue;
        }
        let beta = c::<T>(2.0) / vtv;
        let v = |i: usize, hf: &MatrixViewMut<'_, T, Dyn, Dyn>| if i == col { v0 } else { hf[(i, col)] };
        // Apply to the remaining columns of H_f, to H_x and to r (before overwriting column `col`).
        for j in (col + 1)..3 {
            let mut s = T::zero();
            for i in col..rows {
                s += v(i, h_f) * h_f[(i, j)];
            }
            s *= beta;
            for i in col..rows {
                let vi = v(i, h_f);
                h_f[(i, j)] -= s * vi;
            }
        }
        let mut vs = [T::zero(); MAX_PROJECTED_ROWS];
        let n = rows - col;
        let long = n > MAX_PROJECTED_ROWS;
        for (i, x) in vs.iter_mut().enumerate().take(n) {
            *x = v(col + i, h_f);
        }
        for j in 0..h_x.ncols() {
            if long {
                let mut s = T::zero();
                for i in col..rows {
                    s += v(i, h_f) * h_x[(i, j)];
                }
                s *= beta;
                for i in col..rows {
                    h_x[(i, j)] -= s * v(i, h_f);
                }
                continue;
            }
            if !seen(j) {
                continue;
            }
            let mut column = h_x.column_mut(j);
            let x = &mut column.as_mut_slice()[col..rows];
            let s = beta * crate::linalg::dot(&vs[..n], x);
            if s != T::zero() {
                for (xi, vi) in x.iter_mut().zip(&vs[..n]) {
                    *xi -= s * *vi;
                }
            }
        }
        let mut s = T::zero();
        for (i, ri) in r.iter().enumerate().skip(col) {
            s += v(i, h_f) * *ri;
        }
        s *= beta;
        for (i, ri) in r.iter_mut().enumerate().skip(col) {
            *ri -= s * v(i, h_f);
        }
        h_f[(col, col)] = alpha;
        for i in (col + 1)..rows {
            h_f[(i, col)] = T::zero();
        }
    }
    true
}
