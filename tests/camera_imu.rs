//! Camera–IMU calibration over a planar target (`liefuse::calib::camera_imu`, `calib::hol::planar_pose`) on a
//! simulated recording with known truth: EuRoC's cam0 and its published mounting, an AprilGrid of 6×6 tags, a
//! hand-held-like motion 0.7–1.3 m from the board, 200 Hz IMU and 20 Hz corners with noise, a 2 ms time offset.
#![cfg(feature = "std")]

mod common;

use common::{normal, normal3, rng};
use liefuse::calib::camera_imu::{calibrate, CamImuOptions, CornerFrame, ImuNoise, Recording};
use liefuse::calib::hol::planar_pose;
use liefuse::camera::PinholeRadTan;
use liefuse::imu::ImuSample;
use liefuse::lie::{se3::pose_from_matrix, so3};
use liefuse::nalgebra::{Isometry3, Matrix4, Point3, Translation3, UnitQuaternion, Vector2, Vector3};

fn euroc_camera() -> PinholeRadTan<f64> {
    PinholeRadTan {
        fx: 458.654,
        fy: 457.296,
        cx: 367.215,
        cy: 248.375,
        distortion: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05],
    }
}

fn kalibr_imu_from_cam() -> Isometry3<f64> {
    pose_from_matrix(&Matrix4::from_row_slice(&liefuse::vio::sim::EUROC_T_IMU_CAM0)).unwrap()
}

/// The grid's corners in the board frame (z = 0).
fn board() -> Vec<Vector3<f64>> {
    let mut out = Vec::new();
    for row in 0..6 {
        for col in 0..6 {
            let (x0, y0) = (col as f64 * 0.1144, row as f64 * 0.1144);
            for (dx, dy) in [(0.0, 0.0), (0.088, 0.0), (0.088, 0.088), (0.0, 0.088)] {
                out.push(Vector3::new(x0 + dx, y0 + dy, 0.0));
            }
        }
    }
    out
}

/// target_from_cam over time: the camera 1 m in front of the board centre, looking at it, swinging and turning.
fn target_from_cam(t: f64) -> Isometry3<f64> {
    let centre = Vector3::new(0.33, 0.33, 0.0);
    let pos = centre + Vector3::new(0.25 * (0.9 * t).sin(), 0.2 * (1.3 * t + 0.4).sin(), -1.0 - 0.25 * (0.7 * t).cos());
    // Camera z towards +z of the board (looking at it from z < 0), with rotations of up to ~2 rad/s.
    let wobble = Vector3::new(0.25 * (2.1 * t).sin(), 0.25 * (1.7 * t + 1.0).sin(), 0.5 * (1.1 * t).sin());
    Isometry3::from_parts(Translation3::from(pos), so3::exp(&wobble))
}

/// A recording; `ns` scales every noise (1: the EuRoC densities and 0.3 px corners).
fn simulate(seed: u64, seconds: f64, time_offset_s: f64, ns: f64) -> Recording {
    let mut r = rng(seed);
    let imu_from_cam = kalibr_imu_from_cam();
    let target_from_imu = |t: f64| target_from_cam(t) * imu_from_cam.inverse();
    let g = Vector3::new(0.0, -9.81, 0.0); // the board stands vertically: gravity along its −y
    let (bias_g, bias_a) = (Vector3::new(0.002, -0.001, 0.003), Vector3::new(0.02, -0.03, 0.01));
    let h = 1e-5;
    let mut imu = Vec::new();
    let t0 = 1_000_000_000_000i64;
    for k in 0..(seconds * 200.0) as i64 {
        let t = k as f64 / 200.0;
        let pose = target_from_imu(t);
        let (pp, pm) = (target_from_imu(t + h).translation.vector, target_from_imu(t - h).translation.vector);
        let acc = (pp - 2.0 * pose.translation.vector + pm) / (h * h);
        let rate = so3::log(&(target_from_imu(t - h).rotation.inverse() * target_from_imu(t + h).rotation)) / (2.0 * h);
        imu.push(ImuSample {
            t_ns: t0 + k * 5_000_000,
            gyr_body_rps: rate + bias_g + normal3(&mut r) * 1.6968e-4 * 200f64.sqrt() * ns,
            acc_body_mps2: pose.rotation.inverse() * (acc - g) + bias_a + normal3(&mut r) * 2.0e-3 * 200f64.sqrt() * ns,
        });
    }
    let cam = euroc_camera();
    let grid = board();
    let mut frames = Vec::new();
    for k in 1..(seconds * 20.0) as i64 - 1 {
        // The image stamped t_cam was taken at IMU time t_cam + t_d.
        let t_cam = k as f64 / 20.0;
        let pose = target_from_cam(t_cam + time_offset_s).inverse();
        let corners: Vec<(Vector3<f64>, Vector2<f64>)> = grid
            .iter()
            .filter_map(|p| {
                let pc = pose * Point3::from(*p);
                let uv = cam.project(&pc.coords)?;
                (uv.x > 0.0 && uv.x < 752.0 && uv.y > 0.0 && uv.y < 480.0)
                    .then(|| (*p, uv + Vector2::new(normal(&mut r), normal(&mut r)) * 0.3 * ns))
            })
            .collect();
        frames.push(CornerFrame { t_ns: t0 + k * 50_000_000, corners });
    }
    Recording {
        imu,
        frames,
        camera: cam,
        imu_noise: Some(ImuNoise { gyro_noise_density: 1.6968e-4, accel_noise_density: 2.0e-3 }),
    }
}

#[test]
fn the_planar_pose_is_exact_without_noise_and_close_with_it() {
    let cam = euroc_camera();
    let truth = target_from_cam(1.3).inverse();
    let grid = board();
    let pts: Vec<(Vector2<f64>, Vector2<f64>)> = grid
        .iter()
        .map(|p| {
            let pc = truth * Point3::from(*p);
            (p.xy(), Vector2::new(pc.x / pc.z, pc.y / pc.z))
        })
        .collect();
    let pose = planar_pose(pts.len(), |k| pts[k]).unwrap();
    assert!((pose.cam_from_target.translation.vector - truth.translation.vector).amax() < 1e-10);
    assert!(so3::log(&(pose.cam_from_target.rotation.inverse() * truth.rotation)).norm() < 1e-10);
    assert!(pose.rms_normalised < 1e-12);
    // Through the distortion and 0.3 px of noise, 200 draws: the residual RMS is the noise's (the fit reaches the
    // least-squares optimum: 2N − 6 degrees of freedom), and the pose errors are unbiased.
    let mut r = rng(5);
    let (mut sq_res, mut dof, mut mean_t, mut sq_rot) = (0.0, 0.0, Vector3::zeros(), 0.0);
    let mut noisy = Vec::new();
    for _ in 0..200 {
        noisy = grid
            .iter()
            .map(|p| {
                let pc = truth * Point3::from(*p);
                let uv = cam.project(&pc.coords).unwrap() + Vector2::new(normal(&mut r), normal(&mut r)) * 0.3;
                (p.xy(), uv)
            })
            .collect::<Vec<_>>();
        let normalised: Vec<(Vector2<f64>, Vector2<f64>)> =
            noisy.iter().map(|(p, uv)| (*p, cam.undistort(uv).unwrap())).collect();
        let pose = planar_pose(normalised.len(), |k| normalised[k]).unwrap();
        // The residual in pixels, through the camera model.
        for (p, uv) in &noisy {
            let pc = pose.cam_from_target * Point3::new(p.x, p.y, 0.0);
            sq_res += (cam.project(&pc.coords).unwrap() - uv).norm_squared();
        }
        dof += (2 * noisy.len() - 6) as f64;
        mean_t += (pose.cam_from_target.translation.vector - truth.translation.vector) / 200.0;
        sq_rot += so3::log(&(pose.cam_from_target.rotation.inverse() * truth.rotation)).norm_squared() / 200.0;
    }
    let rms = (sq_res / dof).sqrt();
    assert!((rms - 0.3).abs() < 0.01, "residual {rms} px per axis, noise 0.3 px");
    assert!(mean_t.norm() < 2e-4, "translation bias {mean_t}");
    assert!(sq_rot.sqrt() < 3e-3, "rotation RMS {} rad", sq_rot.sqrt());
    let noisy: Vec<(Vector2<f64>, Vector2<f64>)> =
        noisy.iter().map(|(p, uv)| (*p, cam.undistort(uv).unwrap())).collect();
    assert!(planar_pose(3, |k| noisy[k]).is_err());
}

#[test]
fn calibration_is_exact_without_noise() {
    let rec = simulate(7, 60.0, 0.002, 0.0);
    let r = calibrate(&rec, &CamImuOptions::default()).unwrap();
    let truth = kalibr_imu_from_cam();
    assert!(so3::log(&(r.imu_from_cam.rotation.inverse() * truth.rotation)).norm() < 1e-4);
    assert!((r.imu_from_cam.translation.vector - truth.translation.vector).amax() < 2e-4);
    assert!((r.time_offset_s - 0.002).abs() < 2e-5);
}

#[test]
fn calibration_recovers_the_mounting_and_the_time_offset() {
    let rec = simulate(7, 60.0, 0.002, 1.0);
    let r = calibrate(&rec, &CamImuOptions::default()).unwrap();
    let truth = kalibr_imu_from_cam();
    let rot_err = so3::log(&(r.imu_from_cam.rotation.inverse() * truth.rotation));
    let lever_err = r.imu_from_cam.translation.vector - truth.translation.vector;
    eprintln!(
        "rotation error {:.4}° (σ {:?}°), lever arm error {:?} mm (σ {:?} mm), time offset {:.3} ms (σ {:.3} ms)",
        rot_err.norm().to_degrees(),
        r.rotation_std_rad.map(f64::to_degrees).as_slice(),
        (lever_err * 1e3).as_slice(),
        (r.lever_arm_std_m * 1e3).as_slice(),
        r.time_offset_s * 1e3,
        r.time_offset_std_s * 1e3
    );
    for k in 0..3 {
        assert!(rot_err[k].abs() < 3.5 * r.rotation_std_rad[k], "rotation axis {k}: {rot_err}");
        assert!(lever_err[k].abs() < 3.5 * r.lever_arm_std_m[k] + 2e-3, "lever arm axis {k}: {lever_err}");
    }
    assert!((r.time_offset_s - 0.002).abs() < 3.5 * r.time_offset_std_s + 1e-4, "time offset {}", r.time_offset_s);
    assert!((r.gravity_target_mps2 - Vector3::new(0.0, -9.81, 0.0)).norm() < 0.1, "{}", r.gravity_target_mps2);
    assert!(r.images_used > 1000 && r.pose_rms_px < 0.5);
    // Too little data is an error, not a panic.
    let mut short = rec.clone();
    short.frames.truncate(5);
    assert!(calibrate(&short, &CamImuOptions::default()).is_err());
    let _ = UnitQuaternion::<f64>::identity();
}

/// Slow (a minute in release): `cargo test --release --features std --test camera_imu -- --ignored --nocapture`.
#[test]
#[ignore]
fn the_99_percent_intervals_cover_the_truth_over_30_recordings() {
    let truth = kalibr_imu_from_cam();
    let (mut rot_in, mut lev_in, mut t_in, runs) = (0, 0, 0, 30);
    for seed in 0..runs {
        let rec = simulate(100 + seed, 40.0, 0.002, 1.0);
        let r = calibrate(&rec, &CamImuOptions::default()).unwrap();
        let e = so3::log(&(r.imu_from_cam.rotation.inverse() * truth.rotation));
        let l = r.imu_from_cam.translation.vector - truth.translation.vector;
        rot_in += (0..3).filter(|&k| e[k].abs() < 2.5758 * r.rotation_std_rad[k]).count();
        lev_in += (0..3).filter(|&k| l[k].abs() < 2.5758 * r.lever_arm_std_m[k]).count();
        t_in += usize::from((r.time_offset_s - 0.002).abs() < 2.5758 * r.time_offset_std_s);
    }
    let (rot, lev, t) =
        (rot_in as f64 / (3 * runs) as f64, lev_in as f64 / (3 * runs) as f64, t_in as f64 / runs as f64);
    eprintln!(
        "coverage of the 99% intervals over {runs} runs: rotation {rot:.3}, lever arm {lev:.3}, time offset {t:.3}"
    );
    assert!(rot >= 0.95 && lev >= 0.95 && t >= 0.9, "coverage {rot} {lev} {t}");
}
