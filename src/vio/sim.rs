//! Visual-inertial simulator on a real trajectory.
//!
//! 1. A [`PoseSpline`] through the trajectory file gives the true pose, velocity, acceleration and angular rate at
//!    any time.
//! 2. IMU at `imu_rate_hz` from the start of the spline: `ω_m = T_g ω + T_s f + b_g + n_g`,
//!    `a_m = T_a f + b_a + n_a` with the specific force `f = Rᵀ(a − g)`, `g = (0, 0, −gravity)` (Shelley 2014
//!    §6.2's IMU model; the shape matrices `T_g`, `T_a` and the g-sensitivity `T_s` of [`SensorTruth`], identity and
//!    zero by default); white noise of standard deviation `density·√rate` per sample, biases starting at zero and
//!    walking by `walk/√rate·N(0, 1)` per sample.
//! 3. Camera at `camera_rate_hz` from the same start: every frame projects the landmark map into the camera
//!    (`imu_from_cam` extrinsics, pinhole with radial–tangential distortion); a landmark is visible when its depth
//!    is within `visible_depth_m` and its true pixel inside the image. Tracks seen in the previous frame are kept
//!    first; when fewer than `features_per_frame` are visible, new landmarks are created at uniformly random pixels
//!    with a depth uniform in `new_depth_m` (5–7 m in front of the camera). Each observation gets Gaussian pixel
//!    noise of `pixel_noise_px`. A feature's id is its landmark's index.
//! 4. Three random streams from the one seed (ChaCha8, streams 1, 2, 3): IMU noise, pixel noise, landmark creation,
//!    so that changing one leaves the others unchanged; [`SensorTruth::perturbed`] draws from stream 4.
//!
//! With a [`SimConfig::truth`] the readings and pixels come from the true sensors while the dataset's
//! `camera.yaml` keeps the nominal values of [`SimConfig::camera`]: the set-up of Shelley 2014's calibration
//! experiment (Table 8.4: truth = nominal + N(0, σ₀²)).
//!
//! The camera clock is `t_cam = t_imu − time_offset_s`. The ground truth is written at the IMU times.

use std::fmt;

use nalgebra::{Isometry3, Matrix4, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::files::{CameraConfig, Dataset, FrameRecord, GroundTruthRow};
use super::spline::{PoseSpline, TimedPose, TrajectoryError};
use crate::camera::PinholeRadTan;
use crate::imu::{duration_s, ns_from_s, ImuNoise, ImuSample};
use crate::lie::se3::pose_from_matrix;
use crate::msckf::vio::FeatureObservation;

/// Settings of the simulator. [`SimConfig::default`] is the EuRoC set-up of the MSCKF issue.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// IMU rate, Hz. Default 400.
    pub imu_rate_hz: f64,
    /// Camera rate, Hz. Default 10.
    pub camera_rate_hz: f64,
    /// The camera: size, intrinsics, distortion, extrinsics, time offset, pixel noise, and the IMU noise.
    /// Default: EuRoC cam0 (752×480, its intrinsics, distortion and `T_BS`), time offset 0, 1 px, and the EuRoC
    /// ADIS16448 densities. Its `readout_time_s` is the simulated rolling shutter (Shelley 2014 Sec. 5.3, with rows
    /// where the thesis has columns): row `v` of an image is exposed at `t + (v/h − ½)·t_r`, `t` the image's time
    /// (its middle row), so a negative value reads from the bottom up; the dataset states it, and the estimator
    /// models it from there ([`RollingShutter`](crate::msckf::filter::RollingShutter)). Default 0 (a global
    /// shutter).
    pub camera: CameraConfig,
    /// Features tracked per frame (new landmarks are made to reach it). Default 100.
    pub features_per_frame: usize,
    /// Depth range (m) of new landmarks. Default 5–7 m.
    pub new_depth_m: (f64, f64),
    /// Depth range (m) in which a landmark is visible. Default 0.1–7 m, wider than the new depths, so that a
    /// landmark approached stays visible.
    pub visible_depth_m: (f64, f64),
    /// Knot spacing of the spline, s (at least the file's median pose spacing). Default 0.05.
    pub knot_spacing_s: f64,
    /// A room to put the landmarks on: each new landmark is where its pixel's ray meets a face (the depths above
    /// are then unused and any depth is visible), so that the ideal tracks belong to the scene the images of
    /// [`super::render`] show. Default `None` (depths drawn from `new_depth_m`).
    pub scene: Option<super::render::RoomScene>,
    /// The sensors as they are, when they differ from the nominal values that `camera.yaml` states. Default
    /// `None` (the nominal values are the truth).
    pub truth: Option<SensorTruth>,
}

/// The true IMU shape and camera intrinsics of a simulation (Shelley 2014's calibration parameters, §6.2), beside
/// the nominal values the dataset states.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SensorTruth {
    /// Gyro scale and misalignment `T_g` (row-major), unitless.
    pub gyro_shape: [[f64; 3]; 3],
    /// Gyro g-sensitivity `T_s` (row-major), rad/s per m/s² (Shelley's "s·rad/m").
    pub gyro_g_sensitivity: [[f64; 3]; 3],
    /// Accelerometer scale and misalignment `T_a` (row-major), unitless.
    pub accel_shape: [[f64; 3]; 3],
    /// The true camera intrinsics and distortion.
    pub camera: PinholeRadTan<f64>,
}

/// The initial standard deviations of Shelley 2014 Table 8.4 (σ₀), for [`SensorTruth::perturbed`].
pub mod table_8_4 {
    /// `T_g`, per entry, unitless.
    pub const GYRO_SHAPE: f64 = 0.02;
    /// `T_s`, per entry, s·rad/m.
    pub const GYRO_G_SENSITIVITY: f64 = 0.001;
    /// `T_a`, per entry, unitless.
    pub const ACCEL_SHAPE: f64 = 0.02;
    /// Focal lengths, pixels.
    pub const FOCAL_PX: f64 = 9.0;
    /// Principal point, pixels.
    pub const PRINCIPAL_POINT_PX: f64 = 11.0;
    /// Radial coefficients `k1`, `k2`.
    pub const RADIAL: f64 = 0.04;
    /// Tangential coefficients `p1`, `p2`.
    pub const TANGENTIAL: f64 = 0.02;
}

impl SensorTruth {
    /// The nominal sensors: `T_g = T_a = I`, `T_s = 0`, the camera as given.
    pub fn nominal(camera: &PinholeRadTan<f64>) -> Self {
        let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        SensorTruth { gyro_shape: identity, gyro_g_sensitivity: [[0.0; 3]; 3], accel_shape: identity, camera: *camera }
    }

    /// The nominal sensors plus N(0, σ₀²) on every parameter with Shelley 2014 Table 8.4's σ₀ ([`table_8_4`]),
    /// drawn from stream 4 of `seed`.
    pub fn perturbed(camera: &PinholeRadTan<f64>, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(4);
        let mut n = |sigma: f64| -> f64 {
            let z: f64 = StandardNormal.sample(&mut rng);
            z * sigma
        };
        let mut t = Self::nominal(camera);
        for (m, sigma) in [
            (&mut t.gyro_shape, table_8_4::GYRO_SHAPE),
            (&mut t.gyro_g_sensitivity, table_8_4::GYRO_G_SENSITIVITY),
            (&mut t.accel_shape, table_8_4::ACCEL_SHAPE),
        ] {
            for v in m.iter_mut().flatten() {
                *v += n(sigma);
            }
        }
        let k = &mut t.camera;
        k.fx += n(table_8_4::FOCAL_PX);
        k.fy += n(table_8_4::FOCAL_PX);
        k.cx += n(table_8_4::PRINCIPAL_POINT_PX);
        k.cy += n(table_8_4::PRINCIPAL_POINT_PX);
        k.distortion[0] += n(table_8_4::RADIAL);
        k.distortion[1] += n(table_8_4::RADIAL);
        k.distortion[2] += n(table_8_4::TANGENTIAL);
        k.distortion[3] += n(table_8_4::TANGENTIAL);
        t
    }

    /// The sensors of `sim-vio --calibration-error WHICH`: `imu` (the IMU shape of [`perturbed`](Self::perturbed),
    /// the nominal camera), `camera` (the reverse) or `all`; otherwise the reason.
    pub fn with_errors(camera: &PinholeRadTan<f64>, seed: u64, which: &str) -> Result<Self, String> {
        let (nominal, drawn) = (Self::nominal(camera), Self::perturbed(camera, seed));
        match which {
            "all" => Ok(drawn),
            "imu" => Ok(SensorTruth { camera: nominal.camera, ..drawn }),
            "camera" => Ok(SensorTruth { camera: drawn.camera, ..nominal }),
            other => Err(format!("{other:?}: give imu, camera or all")),
        }
    }

    fn matrix(m: &[[f64; 3]; 3]) -> nalgebra::Matrix3<f64> {
        nalgebra::Matrix3::from_fn(|r, c| m[r][c])
    }
}

/// The EuRoC MAV cam0 extrinsics `T_BS` (camera in the IMU frame), row-major.
pub const EUROC_T_IMU_CAM0: [f64; 16] = [
    0.0148655429818,
    -0.999880929698,
    0.00414029679422,
    -0.0216401454975,
    0.999557249008,
    0.0149672133247,
    0.025715529948,
    -0.064676986768,
    -0.0257744366974,
    0.00375618835797,
    0.999660727178,
    0.00981073058949,
    0.0,
    0.0,
    0.0,
    1.0,
];

impl Default for SimConfig {
    fn default() -> Self {
        let imu_from_cam =
            pose_from_matrix(&Matrix4::from_row_slice(&EUROC_T_IMU_CAM0)).unwrap_or_else(|_| Isometry3::identity());
        SimConfig {
            imu_rate_hz: 400.0,
            camera_rate_hz: 10.0,
            camera: CameraConfig {
                image_width: 752,
                image_height: 480,
                camera: PinholeRadTan {
                    fx: 458.654,
                    fy: 457.296,
                    cx: 367.215,
                    cy: 248.375,
                    distortion: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05],
                },
                imu_from_cam,
                time_offset_s: 0.0,
                readout_time_s: 0.0,
                imu_shape: None,
                pixel_noise_px: 1.0,
                imu: ImuNoise {
                    gyro_noise_density: 1.6968e-4,
                    accel_noise_density: 2.0e-3,
                    gyro_random_walk: 1.9393e-5,
                    accel_random_walk: 3.0e-3,
                },
                gravity_mps2: 9.81,
            },
            features_per_frame: 100,
            new_depth_m: (5.0, 7.0),
            visible_depth_m: (0.1, 7.0),
            knot_spacing_s: 0.05,
            scene: None,
            truth: None,
        }
    }
}

/// Why a simulation could not be made.
#[derive(Debug)]
pub enum SimError {
    /// The trajectory is unusable.
    Trajectory(TrajectoryError),
    /// A setting is out of range.
    Config(crate::ConfigError),
}

impl fmt::Display for SimError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SimError::Trajectory(e) => write!(f, "trajectory: {e}"),
            SimError::Config(e) => write!(f, "simulator settings: {e}"),
        }
    }
}

impl std::error::Error for SimError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            SimError::Trajectory(e) => Some(e),
            SimError::Config(e) => Some(e),
        }
    }
}

/// A simulated dataset with what the files do not hold.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// The four files' contents.
    pub dataset: Dataset,
    /// Landmark positions in the world frame; a feature's id indexes this.
    pub landmarks: Vec<Vector3<f64>>,
    /// The spline the data came from.
    pub spline: PoseSpline,
    /// The camera the pixels come from ([`SensorTruth::camera`], else the dataset's).
    pub true_camera: PinholeRadTan<f64>,
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let mut n = || -> f64 { StandardNormal.sample(rng) };
    Vector3::new(n(), n(), n())
}

/// Simulates a dataset on a trajectory (module documentation).
pub fn simulate(trajectory: &[TimedPose], config: &SimConfig, seed: u64) -> Result<Simulation, SimError> {
    let positive = |v: f64| v > 0.0 && v.is_finite();
    let bad = |field, requirement| Err(SimError::Config(crate::ConfigError { field, requirement }));
    if !positive(config.imu_rate_hz) {
        return bad("imu_rate_hz", "finite and > 0");
    }
    if !positive(config.camera_rate_hz) {
        return bad("camera_rate_hz", "finite and > 0");
    }
    if config.features_per_frame == 0 {
        return bad("features_per_frame", "at least 1");
    }
    if !(config.camera.readout_time_s.is_finite() && config.camera.readout_time_s.abs() < 1.0 / config.camera_rate_hz) {
        return bad("camera.readout_time_s", "finite and shorter than a frame");
    }
    let (d0, d1) = config.new_depth_m;
    let (v0, v1) = config.visible_depth_m;
    if !(positive(d0) && d1 >= d0 && positive(v0) && v1 >= d1 && d0 >= v0) {
        return bad("new_depth_m", "0 < visible_depth_m.0 <= new_depth_m.0 <= new_depth_m.1 <= visible_depth_m.1");
    }
    let spline = PoseSpline::fit(trajectory, config.knot_spacing_s).map_err(SimError::Trajectory)?;
    let (t_start, t_end) = spline.time_span();
    let cam = &config.camera;
    let noise = &cam.imu;
    let g_world = Vector3::new(0.0, 0.0, -cam.gravity_mps2);
    // Sample times are whole nanoseconds from the spline's start (rounded once), and the spline is evaluated there.
    let t_start_ns = ns_from_s(t_start).ok_or(SimError::Config(crate::ConfigError {
        field: "trajectory",
        requirement: "a start time within ±292 years of zero (nanoseconds in an i64)",
    }))?;
    let at = |k: usize, rate: f64| -> (i64, f64) {
        let t_ns = t_start_ns + ns_from_s(k as f64 / rate).unwrap_or(i64::MAX / 2);
        (t_ns, t_start + duration_s::<f64>(t_start_ns, t_ns))
    };

    let stream = |k: u64| {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        r.set_stream(k);
        r
    };
    let (mut rng_imu, mut rng_pix, mut rng_map) = (stream(1), stream(2), stream(3));
    let truth = config.truth.unwrap_or_else(|| SensorTruth::nominal(&cam.camera));
    truth.camera.validate().map_err(SimError::Config)?;
    let (t_g, t_s, t_a) = (
        SensorTruth::matrix(&truth.gyro_shape),
        SensorTruth::matrix(&truth.gyro_g_sensitivity),
        SensorTruth::matrix(&truth.accel_shape),
    );
    if !(t_g.iter().chain(t_s.iter()).chain(t_a.iter()).all(|v| v.is_finite())) {
        return bad("truth", "finite shape matrices");
    }
    let shaped = config.truth.is_some();
    let true_camera = truth.camera;

    // IMU and ground truth.
    let rate = config.imu_rate_hz;
    let n_imu = ((t_end - t_start) * rate).floor() as usize;
    let (sg, sa) = (noise.gyro_noise_density * rate.sqrt(), noise.accel_noise_density * rate.sqrt());
    let (wg, wa) = (noise.gyro_random_walk / rate.sqrt(), noise.accel_random_walk / rate.sqrt());
    let mut imu = Vec::with_capacity(n_imu);
    let mut groundtruth = Vec::with_capacity(n_imu);
    let (mut bg, mut ba) = (Vector3::zeros(), Vector3::zeros());
    for k in 0..n_imu {
        let (t_ns, t) = at(k, rate);
        let s = spline.evaluate(t);
        let specific = s.world_from_body.rotation.inverse() * (s.acc_world_mps2 - g_world);
        // (Without a truth the readings are computed exactly as before it existed.)
        let (omega, force) = if shaped {
            (t_g * s.omega_body_rps + t_s * specific, t_a * specific)
        } else {
            (s.omega_body_rps, specific)
        };
        imu.push(ImuSample {
            t_ns,
            gyr_body_rps: omega + bg + normal3(&mut rng_imu) * sg,
            acc_body_mps2: force + ba + normal3(&mut rng_imu) * sa,
        });
        groundtruth.push(GroundTruthRow {
            t_ns,
            world_from_body: s.world_from_body,
            vel_world_mps: s.vel_world_mps,
            gyro_bias_rps: bg,
            accel_bias_mps2: ba,
        });
        bg += normal3(&mut rng_imu) * wg;
        ba += normal3(&mut rng_imu) * wa;
    }

    // Camera.
    let (w, h) = (f64::from(cam.image_width), f64::from(cam.image_height));
    let inside = |uv: &Vector2<f64>| uv.x >= 0.0 && uv.y >= 0.0 && uv.x < w && uv.y < h;
    let mut landmarks: Vec<Vector3<f64>> = Vec::new();
    let mut previous: Vec<u64> = Vec::new();
    let mut frames = Vec::new();
    let n_cam = ((t_end - t_start) * config.camera_rate_hz).floor() as usize;
    for k in 0..n_cam {
        let (t_capture_ns, t_capture) = at(k, config.camera_rate_hz);
        let world_from_cam = spline.evaluate(t_capture).world_from_body * cam.imu_from_cam;
        let t_r = cam.readout_time_s;
        // The camera when row `v` is exposed (the image's middle row at `t_capture`).
        let camera_at_row =
            |v: f64| spline.evaluate(t_capture + (v / h - 0.5) * t_r).world_from_body * cam.imu_from_cam;
        let project_from = |world_from_cam: &Isometry3<f64>, p: &Vector3<f64>| -> Option<Vector2<f64>> {
            let pc = world_from_cam.inverse() * nalgebra::Point3::from(*p);
            if pc.z < v0 || (pc.z > v1 && config.scene.is_none()) {
                return None;
            }
            true_camera.project(&pc.coords)
        };
        let project = |p: &Vector3<f64>| -> Option<Vector2<f64>> {
            let mut uv = project_from(&world_from_cam, p)?;
            // A rolling shutter: the row where the point is seen fixes the time it is seen, found by fixed-point
            // steps (each moves the row by the image motion over the change of time, a small fraction of the last
            // step). A point that has not settled to 1e-6 px in six steps (close to the camera, where the image
            // moves fast) is not seen.
            if t_r != 0.0 {
                let mut settled = false;
                for _ in 0..6 {
                    let next = project_from(&camera_at_row(uv.y), p)?;
                    settled = (next - uv).norm() < 1e-6;
                    uv = next;
                    if settled {
                        break;
                    }
                }
                if !settled {
                    return None;
                }
            }
            Some(uv).filter(|uv| inside(uv))
        };
        let mut chosen: Vec<(u64, Vector2<f64>)> = Vec::with_capacity(config.features_per_frame);
        let mut taken = std::collections::HashSet::new();
        for &id in &previous {
            if chosen.len() == config.features_per_frame {
                break;
            }
            if let Some(uv) = project(&landmarks[id as usize]) {
                chosen.push((id, uv));
                taken.insert(id);
            }
        }
        for (id, p) in landmarks.iter().enumerate() {
            if chosen.len() == config.features_per_frame {
                break;
            }
            let id = id as u64;
            if taken.contains(&id) {
                continue;
            }
            if let Some(uv) = project(p) {
                chosen.push((id, uv));
            }
        }
        let mut attempts = 0;
        while chosen.len() < config.features_per_frame && attempts < 100 * config.features_per_frame {
            attempts += 1;
            let uv = Vector2::new(rng_map.random::<f64>() * w, rng_map.random::<f64>() * h);
            let depth = d0 + (d1 - d0) * rng_map.random::<f64>();
            let Some(xy) = true_camera.undistort(&uv) else { continue };
            // (The ray of the pixel from the camera when its row is exposed.)
            let world_from_cam = if t_r != 0.0 { camera_at_row(uv.y) } else { world_from_cam };
            let p_world = match &config.scene {
                None => (world_from_cam * nalgebra::Point3::new(xy.x * depth, xy.y * depth, depth)).coords,
                Some(room) => {
                    let (o, d) = (world_from_cam.translation.vector, world_from_cam.rotation * xy.push(1.0));
                    let Some((t, _)) = room.hit(&o, &d) else { continue };
                    o + d * t
                }
            };
            // Keep only points whose projection lands where it was drawn (the distortion is invertible there; with
            // a rolling shutter to the fixed point's convergence).
            let tolerance = if t_r != 0.0 { 1e-3 } else { 1e-6 };
            match project(&p_world) {
                Some(back) if (back - uv).norm() < tolerance => {
                    landmarks.push(p_world);
                    chosen.push(((landmarks.len() - 1) as u64, back));
                }
                _ => continue,
            }
        }
        previous = chosen.iter().map(|(id, _)| *id).collect();
        let observations = chosen
            .iter()
            .map(|(id, uv)| {
                let n = Vector2::new(StandardNormal.sample(&mut rng_pix), StandardNormal.sample(&mut rng_pix));
                FeatureObservation { feature_id: *id, uv_px: uv + n * cam.pixel_noise_px }
            })
            .collect();
        let offset_ns = ns_from_s(cam.time_offset_s).unwrap_or(0);
        frames.push(FrameRecord { t_cam_ns: t_capture_ns - offset_ns, observations });
    }
    Ok(Simulation {
        dataset: Dataset { imu, frames, camera: *cam, groundtruth: Some(groundtruth) },
        landmarks,
        spline,
        true_camera,
    })
}
