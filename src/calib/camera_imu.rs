//! Camera–IMU calibration from a recording over a planar target (feature `std`): the folder format of
//! `../shared/data/euroc-imu-april` (`imu.csv`, `corners_cam0.csv`, `camera_cam0.yaml`, `imu.yaml`), the target's
//! pose per image ([`super::hol::planar_pose`]), then two of \[Hol08\]'s kinematic relations:
//!
//! 1. **Rotation and time offset** from angular velocities (5.12): the camera's rate between consecutive images
//!    (from the target poses) against the mean gyro rate over the same interval shifted by the time offset
//!    `t_imu = t_cam + t_d`, solved by Theorem 5.2 with its covariance (5.19) scaled by `σ̂²` (5.23), the gyro bias
//!    re-estimated in turn; `t_d` minimises the cost (5.15), its variance from the cost's curvature.
//! 2. **Lever arm** from accelerations (5.3), by Theorem 5.1: the camera's acceleration (second differences of its
//!    positions) equals the IMU's specific force rotated to the target frame, plus gravity (unknown: the target need
//!    not be level), minus the accelerometer bias (unknown, with a prior), plus the lever-arm terms
//!    `D²[R^{eb}] c^b`, the body orientation across the window integrated from the gyro; the IMU side is averaged
//!    with the triangle kernel that the second difference applies to the camera side.
//!
//! These are the closed forms; \[Hol08\]'s Algorithm 6.2 (the gray-box refinement through the EKF) is not done here.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, SMatrix, Translation3, UnitQuaternion, Vector2, Vector3};

use super::hol::{self, quaternion as hq, HolError};
use crate::camera::PinholeRadTan;
use crate::imu::ImuSample;
use crate::lie::so3;
use crate::vio::files::{error, io_error, number, read_csv, FileError};

/// One image's corners: target points (board frame, m) and their pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct CornerFrame {
    /// Image time, camera clock, ns.
    pub t_ns: i64,
    /// `(target point, pixel)` of each detected corner.
    pub corners: Vec<(Vector3<f64>, Vector2<f64>)>,
}

/// A recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// IMU samples (`imu.csv`).
    pub imu: Vec<ImuSample<f64>>,
    /// Corner detections per image (`corners_cam0.csv`).
    pub frames: Vec<CornerFrame>,
    /// The camera (`camera_cam0.yaml`).
    pub camera: PinholeRadTan<f64>,
    /// The IMU's white-noise densities (`imu.yaml`, when the folder has it); the gray-box refinement needs them.
    pub imu_noise: Option<ImuNoise>,
}

/// White-noise densities of an IMU (continuous time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuNoise {
    /// Gyro, rad/s/√Hz.
    pub gyro_noise_density: f64,
    /// Accelerometer, m/s²/√Hz.
    pub accel_noise_density: f64,
}

#[derive(serde::Deserialize)]
struct ImuYaml {
    gyroscope_noise_density: f64,
    accelerometer_noise_density: f64,
}

fn int(s: &str) -> Result<i64, String> {
    s.parse().map_err(|_| format!("`{s}` is not an integer"))
}

#[derive(serde::Deserialize)]
struct CameraYaml {
    intrinsics: Vec<f64>,
    distortion_coeffs: Vec<f64>,
}

impl Recording {
    /// Reads a folder in the `euroc-imu-april` format (its README).
    pub fn read(dir: &Path) -> Result<Self, FileError> {
        let mut imu: Vec<ImuSample<f64>> = Vec::new();
        let imu_path = dir.join("imu.csv");
        read_csv(&imu_path, "t_ns,gyr_x_rps,gyr_y_rps,gyr_z_rps,acc_x_mps2,acc_y_mps2,acc_z_mps2", |_, f| {
            let t_ns = int(f[0])?;
            if imu.last().is_some_and(|l| t_ns <= l.t_ns) {
                return Err(format!("t_ns {t_ns} does not increase"));
            }
            imu.push(ImuSample {
                t_ns,
                gyr_body_rps: Vector3::new(
                    number(f[1], "gyr_x_rps")?,
                    number(f[2], "gyr_y_rps")?,
                    number(f[3], "gyr_z_rps")?,
                ),
                acc_body_mps2: Vector3::new(
                    number(f[4], "acc_x_mps2")?,
                    number(f[5], "acc_y_mps2")?,
                    number(f[6], "acc_z_mps2")?,
                ),
            });
            Ok(())
        })?;
        let mut frames: Vec<CornerFrame> = Vec::new();
        let corners_path = dir.join("corners_cam0.csv");
        read_csv(&corners_path, "t_ns,tag_id,corner_id,target_x_m,target_y_m,target_z_m,u_px,v_px", |_, f| {
            let t_ns = int(f[0])?;
            let point =
                Vector3::new(number(f[3], "target_x_m")?, number(f[4], "target_y_m")?, number(f[5], "target_z_m")?);
            let corner = (point, Vector2::new(number(f[6], "u_px")?, number(f[7], "v_px")?));
            match frames.last_mut() {
                Some(fr) if fr.t_ns == t_ns => fr.corners.push(corner),
                Some(fr) if t_ns < fr.t_ns => {
                    return Err(format!("t_ns {t_ns} goes back (rows must be in time order)"))
                }
                _ => frames.push(CornerFrame { t_ns, corners: vec![corner] }),
            }
            Ok(())
        })?;
        let cam_path = dir.join("camera_cam0.yaml");
        let text = std::fs::read_to_string(&cam_path).map_err(|e| io_error(&cam_path, None, "cannot open", e))?;
        let y: CameraYaml = serde_saphyr::from_str(&text).map_err(|e| error(&cam_path, None, e.to_string()))?;
        let bad = |m: &str| error(&cam_path, None, m);
        if y.intrinsics.len() != 4 || y.distortion_coeffs.len() != 4 {
            return Err(bad("intrinsics and distortion_coeffs must have 4 entries each (pinhole, radtan)"));
        }
        let (i, d) = (&y.intrinsics, &y.distortion_coeffs);
        let camera = PinholeRadTan { fx: i[0], fy: i[1], cx: i[2], cy: i[3], distortion: [d[0], d[1], d[2], d[3]] };
        camera.validate().map_err(|e| bad(&e.to_string()))?;
        if imu.len() < 10 || frames.len() < 10 {
            return Err(bad("the recording needs at least 10 IMU samples and 10 images"));
        }
        let imu_yaml = dir.join("imu.yaml");
        let imu_noise = match std::fs::read_to_string(&imu_yaml) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(io_error(&imu_yaml, None, "cannot open", e)),
            Ok(text) => {
                let y: ImuYaml = serde_saphyr::from_str(&text).map_err(|e| error(&imu_yaml, None, e.to_string()))?;
                let (g, a) = (y.gyroscope_noise_density, y.accelerometer_noise_density);
                if !(g.is_finite() && a.is_finite() && g > 0.0 && a > 0.0) {
                    return Err(error(&imu_yaml, None, "the noise densities must be positive and finite"));
                }
                Some(ImuNoise { gyro_noise_density: g, accel_noise_density: a })
            }
        };
        Ok(Self { imu, frames, camera, imu_noise })
    }
}

/// Settings of [`calibrate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CamImuOptions {
    /// The time offsets searched: `±max_shift_s`. Default 0.03 s.
    pub max_shift_s: f64,
    /// Grid step of the search (then refined by a parabola). Default 0.5 ms.
    pub shift_step_s: f64,
    /// Images whose target-pose RMS exceeds this are left out, px. Default 2.
    pub max_rms_px: f64,
    /// Images with fewer corners are left out. Default 12.
    pub min_corners: usize,
    /// Consecutive images further apart are not paired, s. Default 0.06.
    pub max_gap_s: f64,
    /// Images between the three of a second difference for the lever arm (noise falls with its square). Default 4
    /// (0.2 s at 20 Hz).
    pub lever_arm_stride: usize,
    /// Prior standard deviation of the accelerometer bias, m/s². Default 0.1.
    pub accel_bias_prior_mps2: f64,
}

impl Default for CamImuOptions {
    fn default() -> Self {
        Self {
            max_shift_s: 0.03,
            shift_step_s: 0.0005,
            max_rms_px: 2.0,
            min_corners: 12,
            max_gap_s: 0.06,
            lever_arm_stride: 4,
            accel_bias_prior_mps2: 0.1,
        }
    }
}

/// The estimate and its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CamImuResult {
    /// `p_imu = T·p_cam`.
    pub imu_from_cam: Isometry3<f64>,
    /// Standard deviation of the rotation error (rotation vector, right perturbation), rad.
    pub rotation_std_rad: Vector3<f64>,
    /// Standard deviation of the lever arm, m.
    pub lever_arm_std_m: Vector3<f64>,
    /// `t_imu = t_cam + t_d`, s.
    pub time_offset_s: f64,
    /// Its standard deviation, s.
    pub time_offset_std_s: f64,
    /// The gyro bias estimated with the rotation, rad/s.
    pub gyro_bias_rps: Vector3<f64>,
    /// The accelerometer bias estimated with the lever arm, m/s².
    pub accel_bias_mps2: Vector3<f64>,
    /// Gravity in the target frame, m/s².
    pub gravity_target_mps2: Vector3<f64>,
    /// Images with a target pose / all images.
    pub images_used: usize,
    /// All images.
    pub images: usize,
    /// RMS reprojection error of the target poses, px.
    pub pose_rms_px: f64,
    /// Rate pairs used for the rotation.
    pub rate_pairs: usize,
    /// `σ̂` of the rate residuals (5.23), rad/s.
    pub rate_sigma_rps: f64,
}

/// Why a calibration failed.
#[derive(Debug)]
pub enum CamImuError {
    /// Too few usable images or pairs.
    TooLittleData(String),
    /// A closed form failed.
    Hol(HolError),
}

impl std::fmt::Display for CamImuError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TooLittleData(m) => f.write_str(m),
            Self::Hol(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for CamImuError {}

/// The mean gyro rate over `[a, b]` ns (trapezoid of the linearly interpolated samples).
fn mean_rate(imu: &[ImuSample<f64>], a: f64, b: f64) -> Option<Vector3<f64>> {
    let (va, vb) = (imu_at(imu, a)?.0, imu_at(imu, b)?.0);
    let (i0, i1) = (imu.partition_point(|s| (s.t_ns as f64) <= a), imu.partition_point(|s| (s.t_ns as f64) < b));
    let mut sum = Vector3::zeros();
    let (mut t_prev, mut v_prev) = (a, va);
    for s in &imu[i0..i1] {
        let t = s.t_ns as f64;
        sum += (v_prev + s.gyr_body_rps) * (0.5 * (t - t_prev));
        (t_prev, v_prev) = (t, s.gyr_body_rps);
    }
    sum += (v_prev + vb) * (0.5 * (b - t_prev));
    Some(sum / (b - a))
}

/// The IMU sample interpolated at `t` ns.
fn imu_at(imu: &[ImuSample<f64>], t: f64) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let k = imu.partition_point(|s| (s.t_ns as f64) <= t);
    if k == 0 || k >= imu.len() {
        return None;
    }
    let (s0, s1) = (&imu[k - 1], &imu[k]);
    let w = (t - s0.t_ns as f64) / (s1.t_ns - s0.t_ns) as f64;
    Some((s0.gyr_body_rps * (1.0 - w) + s1.gyr_body_rps * w, s0.acc_body_mps2 * (1.0 - w) + s1.acc_body_mps2 * w))
}

/// An image with its target pose and its corners' undistorted normalised coordinates.
#[derive(Debug, Clone)]
pub(crate) struct PosedFrame {
    pub t_ns: i64,
    pub cam_from_target: Isometry3<f64>,
    /// `(target point, undistorted normalised image point)`.
    pub points: Vec<(Vector3<f64>, Vector2<f64>)>,
    /// Sum of the squared reprojection errors of the fit, px².
    pub sq_px: f64,
}

/// The target pose of every image with enough corners, all of them undistortable and a fit within
/// `options.max_rms_px`; and the RMS reprojection error of those fits (px per corner).
pub(crate) fn target_poses(rec: &Recording, options: &CamImuOptions) -> (Vec<PosedFrame>, f64) {
    let cam = &rec.camera;
    let f = 0.5 * (cam.fx + cam.fy);
    let mut poses = Vec::new();
    let (mut sq, mut count) = (0.0, 0usize);
    for frame in &rec.frames {
        if frame.corners.len() < options.min_corners {
            continue;
        }
        let Some(points) =
            frame.corners.iter().map(|(p, uv)| cam.undistort(uv).map(|x| (*p, x))).collect::<Option<Vec<_>>>()
        else {
            continue;
        };
        let Ok(pose) = hol::planar_pose(points.len(), |k| (points[k].0.xy(), points[k].1)) else { continue };
        if pose.rms_normalised * f > options.max_rms_px {
            continue;
        }
        let sq_px = (pose.rms_normalised * f).powi(2) * points.len() as f64;
        sq += sq_px;
        count += points.len();
        poses.push(PosedFrame { t_ns: frame.t_ns, cam_from_target: pose.cam_from_target, points, sq_px });
    }
    (poses, (sq / count.max(1) as f64).sqrt())
}

/// Calibrates the camera against the IMU (module documentation).
pub fn calibrate(rec: &Recording, options: &CamImuOptions) -> Result<CamImuResult, CamImuError> {
    // 1. Target poses.
    let (posed, pose_rms_px) = target_poses(rec, options);
    let poses: Vec<(i64, Isometry3<f64>)> = posed.iter().map(|p| (p.t_ns, p.cam_from_target)).collect();
    if poses.len() < 10 {
        return Err(CamImuError::TooLittleData(format!("only {} images give a target pose", poses.len())));
    }
    // 2. Camera rates between consecutive images: target_from_cam(t₁) = target_from_cam(t₀)·Exp(ω^c Δt).
    let mut rates: Vec<(f64, f64, Vector3<f64>)> = Vec::new();
    for w in poses.windows(2) {
        let dt = (w[1].0 - w[0].0) as f64 * 1e-9;
        if dt <= 0.0 || dt > options.max_gap_s {
            continue;
        }
        let omega = so3::log(&(w[0].1.rotation * w[1].1.rotation.inverse())) / dt;
        rates.push((w[0].0 as f64, w[1].0 as f64, omega));
    }
    let solve_rotation = |shift_ns: f64, bias: &Vector3<f64>| -> Option<(hol::VectorRotation<f64>, usize)> {
        let pairs: Vec<hol::VectorPair<f64>> = rates
            .iter()
            .filter_map(|(a, b, w_c)| {
                let w_b = mean_rate(&rec.imu, a + shift_ns, b + shift_ns)? - bias;
                Some(hol::VectorPair { v_a: w_b, v_b: *w_c, cov_a: Matrix3::identity(), cov_b: Matrix3::identity() })
            })
            .collect();
        hol::rotation_from_vectors(&pairs).ok().map(|r| (r, pairs.len()))
    };
    let bias_for = |shift_ns: f64, q_bc: &hq::Quat<f64>| -> Vector3<f64> {
        let r = hq::rotation_matrix(q_bc);
        let (mut sum, mut n) = (Vector3::zeros(), 0.0f64);
        for (a, b, w_c) in &rates {
            if let Some(w_b) = mean_rate(&rec.imu, a + shift_ns, b + shift_ns) {
                sum += w_b - r * w_c;
                n += 1.0;
            }
        }
        sum / n.max(1.0)
    };
    let steps = (options.max_shift_s / options.shift_step_s).round() as i64;
    let mut bias = Vector3::zeros();
    let mut best = (0.0, f64::INFINITY);
    let mut curve = Vec::new();
    for _ in 0..2 {
        curve.clear();
        best = (0.0, f64::INFINITY);
        for k in -steps..=steps {
            let shift = k as f64 * options.shift_step_s * 1e9;
            if let Some((r, _)) = solve_rotation(shift, &bias) {
                curve.push((shift, r.cost));
                if r.cost < best.1 {
                    best = (shift, r.cost);
                }
            }
        }
        let (r, _) = solve_rotation(best.0, &bias).ok_or(CamImuError::Hol(HolError::Unobservable))?;
        bias += bias_for(best.0, &r.q_ab);
    }
    // Parabola through the best grid point and its neighbours.
    let at = curve.iter().position(|c| c.0 == best.0).unwrap_or(0);
    let (mut shift_ns, mut curvature) = (best.0, f64::NAN);
    if at > 0 && at + 1 < curve.len() {
        let (v0, v1, v2) = (curve[at - 1].1, curve[at].1, curve[at + 1].1);
        let h = options.shift_step_s * 1e9;
        let denom = v0 - 2.0 * v1 + v2;
        if denom > 0.0 {
            shift_ns += 0.5 * h * (v0 - v2) / denom;
            curvature = denom / (h * 1e-9).powi(2);
        }
    }
    let (rot, n_pairs) = solve_rotation(shift_ns, &bias).ok_or(CamImuError::Hol(HolError::Unobservable))?;
    // (5.19) with unit covariances, scaled by σ̂² (5.23); σ² of both vectors' noise.
    let q_bc = rot.q_ab;
    let cov_rot = hq::rotation_vector_covariance(&q_bc, &(rot.covariance * rot.sigma2));
    let time_var = if curvature.is_finite() { 2.0 * rot.sigma2 / curvature } else { f64::NAN };
    // 3. Lever arm (5.3) by Theorem 5.1: unknowns [c^b; δa; g^target].
    let r_bc = hq::rotation_matrix(&q_bc);
    let r_cb = r_bc.transpose();
    let mut rows: Vec<(SMatrix<f64, 3, 9>, Vector3<f64>)> = Vec::new();
    let stride = options.lever_arm_stride.max(1);
    let mut k = stride;
    while k + stride < poses.len() {
        let w = [&poses[k - stride], &poses[k], &poses[k + stride]];
        k += stride;
        let (t0, t1, t2) = (w[0].0 as f64, w[1].0 as f64, w[2].0 as f64);
        let dt = (t1 - t0) * 1e-9;
        // Equal spacing (to 1 ms) and no gap: the second difference is then the triangle-weighted second
        // derivative over [t0, t2].
        if ((t2 - t1) * 1e-9 - dt).abs() > 1e-3 || dt > options.max_gap_s * stride as f64 {
            continue;
        }
        let centre = |p: &Isometry3<f64>| p.inverse().translation.vector; // camera centre in the target frame
        let d2c = (centre(&w[2].1) - centre(&w[1].1) * 2.0 + centre(&w[0].1)) / (dt * dt);
        // The body orientation across the window from the gyro (bias-corrected), anchored at the middle image's
        // target pose: R^{eb}(t) = R^{eb}(t1)·ΔR(t). Taking the rotations from the images instead correlates the
        // regressors with the noise of the camera positions (the pose's rotation–translation ambiguity along the
        // optical axis), which biases the lever arm by far more than its σ.
        let n_sub = 20 * stride;
        let h_sub = (t2 - t0) / (2 * n_sub) as f64;
        let mut delta = vec![UnitQuaternion::identity(); 2 * n_sub + 1];
        let mut ok = true;
        for j in n_sub..2 * n_sub {
            let mid = t0 + h_sub * (j as f64 + 0.5) + shift_ns;
            let Some((g, _)) = imu_at(&rec.imu, mid) else {
                ok = false;
                break;
            };
            delta[j + 1] = delta[j] * so3::exp(&((g - bias) * (h_sub * 1e-9)));
        }
        for j in (1..=n_sub).rev() {
            let mid = t0 + h_sub * (j as f64 - 0.5) + shift_ns;
            let Some((g, _)) = imu_at(&rec.imu, mid) else {
                ok = false;
                break;
            };
            delta[j - 1] = delta[j] * so3::exp(&(-(g - bias) * (h_sub * 1e-9)));
        }
        if !ok {
            continue;
        }
        let r_eb1 = w[1].1.rotation.inverse().to_rotation_matrix().into_inner() * r_cb;
        let rm = |q: &UnitQuaternion<f64>| q.to_rotation_matrix().into_inner();
        let d2r = r_eb1 * (rm(&delta[2 * n_sub]) - Matrix3::identity() * 2.0 + rm(&delta[0])) / (dt * dt);
        // The same triangle kernel on the IMU side.
        let (mut f_sum, mut r_sum, mut wsum) = (Vector3::zeros(), Matrix3::zeros(), 0.0);
        for (j, d) in delta.iter().enumerate() {
            let tt = t0 + h_sub * j as f64;
            let weight = 1.0 - (tt - t1).abs() / (t1 - t0);
            let Some((_, acc)) = imu_at(&rec.imu, tt + shift_ns) else {
                ok = false;
                break;
            };
            let r_eb = r_eb1 * rm(d);
            let wgt = if j == 0 || j == 2 * n_sub { 0.5 * weight } else { weight };
            f_sum += r_eb * acc * wgt;
            r_sum += r_eb * wgt;
            wsum += wgt;
        }
        if !ok || wsum <= 0.0 {
            continue;
        }
        let (f_mean, r_mean) = (f_sum / wsum, r_sum / wsum);
        let mut h = SMatrix::<f64, 3, 9>::zeros();
        h.fixed_view_mut::<3, 3>(0, 0).copy_from(&d2r);
        h.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-r_mean));
        h.fixed_view_mut::<3, 3>(0, 6).copy_from(&Matrix3::identity());
        rows.push((h, d2c - f_mean));
    }
    // Two passes of Theorem 5.1: unit weights give σ̂² (5.11); then the rows weighted by it beside the prior on
    // the accelerometer bias (which the gravity direction otherwise absorbs when the orientation varies little).
    let solve = |sigma2: Option<f64>| -> Result<hol::GlsSolution<f64, 9>, CamImuError> {
        let mut gls = hol::Gls::<f64, 9>::new();
        let cov = Matrix3::identity() * sigma2.unwrap_or(1.0);
        for (h, y) in &rows {
            gls.add_block(h, y, &cov).map_err(CamImuError::Hol)?;
        }
        if sigma2.is_some() {
            let mut h = SMatrix::<f64, 3, 9>::zeros();
            h.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
            let prior = Matrix3::identity() * options.accel_bias_prior_mps2.powi(2);
            gls.add_block(&h, &Vector3::zeros(), &prior).map_err(CamImuError::Hol)?;
        }
        gls.solve().map_err(CamImuError::Hol)
    };
    let first = solve(None)?;
    let lever = solve(Some(first.sigma2))?;
    let cov_lever = lever.unit_covariance;
    let x = lever.x;
    Ok(CamImuResult {
        imu_from_cam: Isometry3::from_parts(Translation3::new(x[0], x[1], x[2]), hq::to_unit(&q_bc)),
        rotation_std_rad: cov_rot.diagonal().map(f64::sqrt),
        lever_arm_std_m: Vector3::new(cov_lever[(0, 0)].sqrt(), cov_lever[(1, 1)].sqrt(), cov_lever[(2, 2)].sqrt()),
        time_offset_s: shift_ns * 1e-9,
        time_offset_std_s: time_var.sqrt(),
        gyro_bias_rps: bias,
        accel_bias_mps2: Vector3::new(x[3], x[4], x[5]),
        gravity_target_mps2: Vector3::new(x[6], x[7], x[8]),
        images_used: poses.len(),
        images: rec.frames.len(),
        pose_rms_px,
        rate_pairs: n_pairs,
        rate_sigma_rps: rot.sigma2.sqrt(),
    })
}
