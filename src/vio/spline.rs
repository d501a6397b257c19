//! Trajectory files and the smooth pose spline the simulator differentiates.
//!
//! Trajectory file format (`../shared/data/trajectories/README.md`, as distributed with OpenVINS's `ov_data`):
//! text, `#` comment lines, then one pose a line, whitespace separated: `t_s px py pz qx qy qz qw` (body position in
//! the world frame, m; orientation body-to-world, Hamilton, scalar **last**); extra columns are ignored.
//!
//! The spline is a uniform cumulative cubic B-spline on SO(3) × R³ (Kim, Kim and Shin, SIGGRAPH 1995; Lovegrove,
//! Patron-Perez and Sibley, BMVC 2013): with control poses `(R_k, p_k)` every `Δ` seconds and `u ∈ [0, 1)` in the
//! segment starting at control point `i`,
//! `R(t) = R_{i−1}·Π_{j=1..3} Exp(B̃_j(u)·Ω_j)`, `Ω_j = Log(R_{i+j−2}ᵀ·R_{i+j−1})`, and
//! `p(t) = p_{i−1} + Σ_j B̃_j(u)·(p_{i+j−1} − p_{i+j−2})`, with the cumulative basis
//! `B̃₁ = (5 + 3u − 3u² + u³)/6`, `B̃₂ = (1 + 3u + 3u² − 2u³)/6`, `B̃₃ = u³/6`. Position is C², orientation C²
//! (so the angular rate is C¹ and the specific force continuous). Control poses are the trajectory interpolated
//! (linearly, and by slerp) at a uniform spacing, so the spline approximates the file's poses and smooths the noise
//! of motion capture.

use std::fmt;
use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::lie::so3;

/// A trajectory that could not be read or fitted.
#[derive(Debug)]
pub struct TrajectoryError {
    /// What is wrong, with the file and line when there is one.
    pub message: String,
    /// The operating system's error, when the file could not be read.
    pub io: Option<std::io::Error>,
}

impl TrajectoryError {
    fn new(message: String) -> Self {
        TrajectoryError { message, io: None }
    }
}

impl fmt::Display for TrajectoryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for TrajectoryError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.io.as_ref().map(|e| e as _)
    }
}

/// A timed pose of a trajectory file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedPose {
    /// Time, s.
    pub t_s: f64,
    /// Body pose in the world frame.
    pub world_from_body: Isometry3<f64>,
}

/// Reads a trajectory file: times strictly increasing, at least 4 poses, quaternions normalised (a norm off 1 by
/// more than 1e-3 is an error).
pub fn read_trajectory(path: &Path) -> Result<Vec<TimedPose>, TrajectoryError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| TrajectoryError { message: format!("{}: cannot open: {e}", path.display()), io: Some(e) })?;
    let mut out: Vec<TimedPose> = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let err = |m: String| TrajectoryError::new(format!("{}:{}: {m}", path.display(), k + 1));
        let v: Vec<f64> = line
            .split_whitespace()
            .take(8)
            .map(|s| s.parse::<f64>().map_err(|_| err(format!("`{s}` is not a number"))))
            .collect::<Result<_, _>>()?;
        if v.len() < 8 {
            return Err(err(format!("{} columns, expected at least 8 (t px py pz qx qy qz qw)", v.len())));
        }
        out.push(pose_row(&v, out.last()).map_err(err)?);
    }
    if out.len() < 4 {
        return Err(TrajectoryError::new(format!("{}: {} poses; need at least 4", path.display(), out.len())));
    }
    Ok(out)
}

/// A trajectory from rows `t px py pz qx qy qz qw` (the file's columns), checked as [`read_trajectory`] checks
/// the file.
pub fn trajectory_from_rows(rows: &[[f64; 8]]) -> Result<Vec<TimedPose>, TrajectoryError> {
    let mut out: Vec<TimedPose> = Vec::with_capacity(rows.len());
    for (k, v) in rows.iter().enumerate() {
        let pose = pose_row(v, out.last()).map_err(|m| TrajectoryError::new(format!("row {k}: {m}")))?;
        out.push(pose);
    }
    if out.len() < 4 {
        return Err(TrajectoryError::new(format!("{} poses; need at least 4", out.len())));
    }
    Ok(out)
}

/// One pose from `t px py pz qx qy qz qw`: finite, time after `last`'s, quaternion norm within 1e-3 of 1
/// (normalised).
fn pose_row(v: &[f64], last: Option<&TimedPose>) -> Result<TimedPose, String> {
    if v.iter().any(|x| !x.is_finite()) {
        return Err("a value is not finite".into());
    }
    let q = Quaternion::new(v[7], v[4], v[5], v[6]);
    if (q.norm() - 1.0).abs() > 1e-3 {
        return Err(format!("quaternion norm {} is not 1", q.norm()));
    }
    if let Some(last) = last.filter(|last| v[0] <= last.t_s) {
        return Err(format!("time {} does not increase (previous {})", v[0], last.t_s));
    }
    Ok(TimedPose {
        t_s: v[0],
        world_from_body: Isometry3::from_parts(Translation3::new(v[1], v[2], v[3]), UnitQuaternion::new_normalize(q)),
    })
}

/// The kinematic state of the spline at a time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplineState {
    /// Body pose in the world frame.
    pub world_from_body: Isometry3<f64>,
    /// Velocity in the world frame, m/s.
    pub vel_world_mps: Vector3<f64>,
    /// Acceleration in the world frame, m/s².
    pub acc_world_mps2: Vector3<f64>,
    /// Angular rate in the body frame, rad/s (`Rᵀ·Ṙ = [ω]`).
    pub omega_body_rps: Vector3<f64>,
}

/// A uniform cumulative cubic B-spline on SO(3) × R³ (module documentation).
#[derive(Debug, Clone)]
pub struct PoseSpline {
    t0_s: f64,
    dt_s: f64,
    rotations: Vec<UnitQuaternion<f64>>,
    positions: Vec<Vector3<f64>>,
}

/// Interpolates a trajectory at `t` (linear position, slerp rotation); `t` within its time span.
fn interpolate(poses: &[TimedPose], t: f64) -> Isometry3<f64> {
    let k = poses.partition_point(|p| p.t_s <= t).clamp(1, poses.len() - 1);
    let (a, b) = (&poses[k - 1], &poses[k]);
    let s = ((t - a.t_s) / (b.t_s - a.t_s)).clamp(0.0, 1.0);
    let p = a.world_from_body.translation.vector.lerp(&b.world_from_body.translation.vector, s);
    let q = a.world_from_body.rotation.slerp(&b.world_from_body.rotation, s);
    Isometry3::from_parts(Translation3::from(p), q)
}

impl PoseSpline {
    /// Fits the spline with control poses every `knot_spacing_s` seconds (at least the file's median spacing).
    pub fn fit(poses: &[TimedPose], knot_spacing_s: f64) -> Result<Self, TrajectoryError> {
        if poses.len() < 4 {
            return Err(TrajectoryError::new(format!("{} poses; need at least 4", poses.len())));
        }
        let mut gaps: Vec<f64> = poses.windows(2).map(|w| w[1].t_s - w[0].t_s).collect();
        gaps.sort_by(f64::total_cmp);
        let dt_s = knot_spacing_s.max(gaps[gaps.len() / 2]);
        if !(dt_s > 0.0 && dt_s.is_finite()) {
            return Err(TrajectoryError::new(format!("invalid knot spacing {dt_s}")));
        }
        let (t0, t1) = (poses[0].t_s, poses[poses.len() - 1].t_s);
        let count = ((t1 - t0) / dt_s).floor() as usize + 1;
        if count < 4 {
            return Err(TrajectoryError::new(format!(
                "the trajectory lasts {:.3} s: too short for the spline",
                t1 - t0
            )));
        }
        let mut rotations: Vec<UnitQuaternion<f64>> = Vec::with_capacity(count);
        let mut positions = Vec::with_capacity(count);
        for k in 0..count {
            let pose = interpolate(poses, t0 + k as f64 * dt_s);
            let mut q = pose.rotation;
            // Keep consecutive quaternions in one hemisphere (the spline uses relative rotations, but slerp and
            // the logs are clearest so).
            if let Some(prev) = rotations.last() {
                if q.coords.dot(&prev.coords) < 0.0 {
                    q = UnitQuaternion::new_unchecked(-q.into_inner());
                }
            }
            rotations.push(q);
            positions.push(pose.translation.vector);
        }
        Ok(PoseSpline { t0_s: t0, dt_s, rotations, positions })
    }

    /// The time span `[start, end)` where the spline is defined (one knot in from each end).
    pub fn time_span(&self) -> (f64, f64) {
        let n = self.rotations.len();
        (self.t0_s + self.dt_s, self.t0_s + (n - 2) as f64 * self.dt_s)
    }

    /// The knot spacing, s.
    pub fn knot_spacing_s(&self) -> f64 {
        self.dt_s
    }

    /// The state at `t` (clamped into [`PoseSpline::time_span`]).
    pub fn evaluate(&self, t_s: f64) -> SplineState {
        let n = self.rotations.len();
        let x = ((t_s - self.t0_s) / self.dt_s).clamp(1.0, (n - 2) as f64 - 1e-9);
        let i = (x.floor() as usize).clamp(1, n - 3);
        let u = x - i as f64;
        let (u2, u3) = (u * u, u * u * u);
        let b = [(5.0 + 3.0 * u - 3.0 * u2 + u3) / 6.0, (1.0 + 3.0 * u + 3.0 * u2 - 2.0 * u3) / 6.0, u3 / 6.0];
        let inv = 1.0 / self.dt_s;
        let db = [(3.0 - 6.0 * u + 3.0 * u2) / 6.0 * inv, (3.0 + 6.0 * u - 6.0 * u2) / 6.0 * inv, 0.5 * u2 * inv];
        let ddb = [(u - 1.0) * inv * inv, (1.0 - 2.0 * u) * inv * inv, u * inv * inv];
        let mut q = self.rotations[i - 1];
        let mut omega = Vector3::zeros();
        let mut p = self.positions[i - 1];
        let mut v = Vector3::zeros();
        let mut a = Vector3::zeros();
        for j in 0..3 {
            let (ra, rb) = (&self.rotations[i - 1 + j], &self.rotations[i + j]);
            let big_omega = so3::log(&(ra.inverse() * rb));
            let step = so3::exp(&(big_omega * b[j]));
            // ω_j = A_jᵀ·ω_{j−1} + Ḃ_j·Ω_j for R_j = R_{j−1}·A_j, A_j = Exp(B̃_j Ω_j).
            omega = step.inverse() * omega + big_omega * db[j];
            q *= step;
            let dp = self.positions[i + j] - self.positions[i - 1 + j];
            p += dp * b[j];
            v += dp * db[j];
            a += dp * ddb[j];
        }
        SplineState {
            world_from_body: Isometry3::from_parts(
                Translation3::from(p),
                UnitQuaternion::new_normalize(q.into_inner()),
            ),
            vel_world_mps: v,
            acc_world_mps2: a,
            omega_body_rps: omega,
        }
    }
}
