//! The VIO simulator and file formats: the spline's derivatives, the IMU signals against the ground truth, the
//! projections, the track structure, the files' round trip and strictness, and OpenVINS's files read as written.

mod common;

use std::path::{Path, PathBuf};

use liefuse::camera::PinholeRadTan;
use liefuse::lie::so3;
use liefuse::nalgebra::{Point3, UnitQuaternion, Vector2, Vector3};
use liefuse::vio::files::{self, Dataset};
use liefuse::vio::sim::{simulate, SimConfig};
use liefuse::vio::spline::{read_trajectory, PoseSpline};

/// The test data in the repository (`tests/data`, attribution in its README).
fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

fn trajectory(name: &str) -> Vec<liefuse::vio::spline::TimedPose> {
    read_trajectory(&data().join("trajectories").join(name)).expect("trajectory")
}

fn temp_dir(name: &str) -> common::TempDir {
    common::TempDir::new(name)
}

#[test]
fn spline_derivatives_match_finite_differences() {
    let traj = trajectory("sim_udel_gore.txt");
    let spline = PoseSpline::fit(&traj, 0.05).unwrap();
    let (t0, t1) = spline.time_span();
    let h = 1e-4;
    let knot = spline.knot_spacing_s();
    let segments = ((t1 - t0) / knot) as usize;
    for k in 0..200 {
        // Inside a segment (jerk jumps at the knots, where the difference of the velocity is first order only).
        let t = t0 + ((k * segments / 200) as f64 + 0.37) * knot;
        // Absolute times (1.5e9 s) have 2.4e-7 s steps: divide by the spacing actually represented.
        let (ta, tb) = (t - h, t + h);
        let span = tb - ta;
        let (a, s, b) = (spline.evaluate(ta), spline.evaluate(0.5 * (ta + tb)), spline.evaluate(tb));
        let v_fd = (b.world_from_body.translation.vector - a.world_from_body.translation.vector) / span;
        let a_fd = (b.vel_world_mps - a.vel_world_mps) / span;
        let w_fd = so3::log(&(a.world_from_body.rotation.inverse() * b.world_from_body.rotation)) / span;
        assert!((v_fd - s.vel_world_mps).norm() < 1e-6 * (1.0 + s.vel_world_mps.norm()), "t {t}: velocity");
        assert!((a_fd - s.acc_world_mps2).norm() < 1e-4 * (1.0 + s.acc_world_mps2.norm()), "t {t}: acceleration");
        assert!((w_fd - s.omega_body_rps).norm() < 1e-5 * (1.0 + s.omega_body_rps.norm()), "t {t}: angular rate");
    }
}

#[test]
fn spline_follows_the_trajectory() {
    // It approximates the file's poses (a cubic B-spline smooths); on the 20 Hz EuRoC V1_01 the deviation is small.
    let traj = trajectory("euroc_mav_V1_01_easy.txt");
    let spline = PoseSpline::fit(&traj, 0.05).unwrap();
    let (t0, t1) = spline.time_span();
    let (mut max_p, mut max_r) = (0.0f64, 0.0f64);
    for pose in traj.iter().filter(|p| p.t_s >= t0 && p.t_s < t1) {
        let s = spline.evaluate(pose.t_s);
        max_p = max_p.max((s.world_from_body.translation.vector - pose.world_from_body.translation.vector).norm());
        max_r = max_r.max(s.world_from_body.rotation.angle_to(&pose.world_from_body.rotation));
    }
    println!("V1_01: largest deviation {:.4} m, {:.3} deg", max_p, max_r.to_degrees());
    assert!(max_p < 0.02 && max_r.to_degrees() < 1.0);
}

fn quiet() -> SimConfig {
    let mut c = SimConfig::default();
    c.camera.imu.gyro_noise_density = 0.0;
    c.camera.imu.accel_noise_density = 0.0;
    c.camera.imu.gyro_random_walk = 0.0;
    c.camera.imu.accel_random_walk = 0.0;
    c.camera.pixel_noise_px = 0.0;
    c
}

#[test]
fn noise_free_imu_integrates_to_the_ground_truth() {
    // Specific force, gravity sign and frames: strapdown integration of the noise-free IMU over 3 s from the true
    // state stays on the ground truth.
    let sim = simulate(&trajectory("euroc_mav_V1_01_easy.txt"), &quiet(), 1).unwrap();
    let (imu, gt) = (&sim.dataset.imu, sim.dataset.groundtruth.as_ref().unwrap());
    let g = Vector3::new(0.0, 0.0, -9.81);
    for start in [0usize, 4000, 12000] {
        let mut q = gt[start].world_from_body.rotation;
        let mut p = gt[start].world_from_body.translation.vector;
        let mut v = gt[start].vel_world_mps;
        for k in start..start + 1200 {
            let dt = liefuse::imu::duration_s::<f64>(imu[k].t_ns, imu[k + 1].t_ns);
            let q_next = q * so3::exp(&((imu[k].gyr_body_rps + imu[k + 1].gyr_body_rps) * (0.5 * dt)));
            let a0 = q * imu[k].acc_body_mps2 + g;
            let a1 = q_next * imu[k + 1].acc_body_mps2 + g;
            p += v * dt + (a0 * 2.0 + a1) * (dt * dt / 6.0);
            v += (a0 + a1) * (0.5 * dt);
            q = q_next;
        }
        let end = &gt[start + 1200];
        let (ep, er) = ((p - end.world_from_body.translation.vector).norm(), q.angle_to(&end.world_from_body.rotation));
        println!("start {start}: after 3 s, {ep:.2e} m, {er:.2e} rad");
        assert!(ep < 2e-3 && er < 1e-4);
    }
}

#[test]
fn features_are_projections_of_the_landmarks_with_tracks_across_frames() {
    let config = quiet();
    let sim = simulate(&trajectory("sim_udel_gore.txt"), &config, 2).unwrap();
    let gt = sim.dataset.groundtruth.as_ref().unwrap();
    let cam = &config.camera;
    let mut lengths = std::collections::HashMap::<u64, usize>::new();
    for (k, frame) in sim.dataset.frames.iter().enumerate() {
        assert_eq!(frame.observations.len(), 100, "frame {k}");
        // Camera frames fall on IMU samples here (400 = 40 × 10 Hz from the same start).
        let row = &gt[k * 40];
        assert_eq!(row.t_ns, frame.t_cam_ns);
        let cam_from_world = (row.world_from_body * cam.imu_from_cam).inverse();
        for o in &frame.observations {
            let pc = cam_from_world * Point3::from(sim.landmarks[o.feature_id as usize]);
            let uv = cam.camera.project(&pc.coords).unwrap();
            assert!((uv - o.uv_px).norm() < 1e-6, "frame {k}, feature {}", o.feature_id);
            assert!(pc.z > 0.1 && pc.z <= 7.0);
            *lengths.entry(o.feature_id).or_default() += 1;
        }
    }
    let mean = lengths.values().sum::<usize>() as f64 / lengths.len() as f64;
    println!("{} frames, {} landmarks, mean track length {mean:.1}", sim.dataset.frames.len(), lengths.len());
    assert!(mean > 5.0);
}

#[test]
fn a_rolling_shutter_sees_each_feature_at_the_time_of_its_row() {
    // Row v of an image is exposed at t + (v/h − ½)·t_r: every pixel is the projection of its landmark from the
    // camera at the time of its own row (to the fixed point's convergence), and differs from the global shutter's.
    let t_r = 0.03;
    let readout = |t_r: f64| {
        let mut c = quiet();
        c.camera.readout_time_s = t_r;
        c
    };
    let config = readout(t_r);
    let poses = trajectory("sim_udel_gore.txt");
    let sim = simulate(&poses, &config, 2).unwrap();
    let cam = &config.camera;
    let h = f64::from(cam.image_height);
    let (mut worst, mut moved, mut n) = (0.0f64, 0.0f64, 0usize);
    for frame in sim.dataset.frames.iter().step_by(7) {
        let t = frame.t_cam_ns as f64 * 1e-9;
        for o in &frame.observations {
            let p = Point3::from(sim.landmarks[o.feature_id as usize]);
            let at = |t_s: f64| {
                let pc = (sim.spline.evaluate(t_s).world_from_body * cam.imu_from_cam).inverse() * p;
                cam.camera.project(&pc.coords).unwrap()
            };
            worst = worst.max((at(t + (o.uv_px.y / h - 0.5) * t_r) - o.uv_px).norm());
            moved = moved.max((at(t) - o.uv_px).norm());
            n += 1;
        }
    }
    println!("{n} pixels: {worst:.2e} px from the projection at their row's time, up to {moved:.1} px from the global shutter's");
    assert!(worst < 1e-3 && moved > 1.0);
    // A readout of zero is the global shutter, bit for bit; one of a frame or more is refused.
    assert_eq!(simulate(&poses, &readout(0.0), 2).unwrap().dataset, simulate(&poses, &quiet(), 2).unwrap().dataset);
    assert!(simulate(&poses, &readout(0.1), 2).is_err());
    assert!(simulate(&poses, &readout(f64::NAN), 2).is_err());
}

#[test]
fn noise_has_the_configured_size_and_streams_are_independent() {
    let traj = trajectory("sim_udel_gore.txt");
    let noisy = simulate(&traj, &SimConfig::default(), 3).unwrap();
    let clean = simulate(&traj, &quiet(), 3).unwrap();
    // Pixel noise: standard deviation 1 px per axis.
    let mut sq = 0.0;
    let mut n = 0usize;
    for (a, b) in noisy.dataset.frames.iter().zip(&clean.dataset.frames).take(300) {
        for (oa, ob) in a.observations.iter().zip(&b.observations) {
            assert_eq!(oa.feature_id, ob.feature_id, "the landmark stream does not depend on the noise");
            sq += (oa.uv_px - ob.uv_px).norm_squared();
            n += 2;
        }
    }
    let sigma = (sq / n as f64).sqrt();
    assert!((sigma - 1.0).abs() < 0.02, "pixel noise {sigma}");
    // Gyro white noise: density·√400 per sample.
    let d: Vec<f64> = noisy
        .dataset
        .imu
        .iter()
        .zip(&clean.dataset.imu)
        .take(4000)
        .map(|(a, b)| a.gyr_body_rps.x - b.gyr_body_rps.x)
        .collect();
    let diff: Vec<f64> = d.windows(2).map(|w| w[1] - w[0]).collect();
    let s = (diff.iter().map(|x| x * x).sum::<f64>() / diff.len() as f64 / 2.0).sqrt();
    let expected = 1.6968e-4 * 20.0;
    assert!((s / expected - 1.0).abs() < 0.05, "gyro noise {s} vs {expected}");
    // The same seed gives the same data.
    let again = simulate(&traj, &SimConfig::default(), 3).unwrap();
    assert!(again.dataset == noisy.dataset, "same seed, different data");
}

#[test]
fn files_round_trip_exactly() {
    let mut traj = trajectory("euroc_mav_V1_01_easy.txt");
    traj.truncate(200);
    let sim = simulate(&traj, &SimConfig::default(), 4).unwrap();
    let dir = temp_dir("roundtrip");
    sim.dataset.write(&dir).unwrap();
    let back = Dataset::read(&dir).unwrap();
    // Compared field by field (a failure would otherwise print the whole dataset).
    let (c1, c2) = (&back.camera, &sim.dataset.camera);
    assert_eq!(
        (c1.camera, c1.imu, c1.gravity_mps2, c1.time_offset_s, c1.pixel_noise_px),
        (c2.camera, c2.imu, c2.gravity_mps2, c2.time_offset_s, c2.pixel_noise_px)
    );
    // T_imu_cam goes through a rotation matrix: equal to rounding.
    let angle = so3::log(&(c1.imu_from_cam.rotation.inverse() * c2.imu_from_cam.rotation)).norm();
    assert!(angle < 1e-12, "{angle:e}");
    assert!((c1.imu_from_cam.translation.vector - c2.imu_from_cam.translation.vector).norm() < 1e-15);
    assert!(back.frames == sim.dataset.frames, "features differ");
    assert!(back.imu == sim.dataset.imu, "imu differs");
    let (g1, g2) = (back.groundtruth.unwrap(), sim.dataset.groundtruth.unwrap());
    assert_eq!(g1.len(), g2.len());
    for (a, b) in g1.iter().zip(&g2) {
        assert!(a.t_ns == b.t_ns && a.vel_world_mps == b.vel_world_mps && a.gyro_bias_rps == b.gyro_bias_rps);
        assert!(a.world_from_body.translation == b.world_from_body.translation);
        // The reader renormalises the quaternion: equal to rounding.
        assert!(a.world_from_body.rotation.angle_to(&b.world_from_body.rotation) < 1e-15, "t {}", a.t_ns);
    }
    // The estimator's output: the state's columns and the standard deviations.
    let estimates: Vec<files::EstimateRow> = g2
        .iter()
        .take(50)
        .enumerate()
        .map(|(k, g)| files::EstimateRow {
            state: *g,
            orientation_std_rad: Vector3::new(1e-3, 2e-3, 3e-3) * k as f64,
            position_std_m: Vector3::new(0.1, 0.2, 0.3 + k as f64),
        })
        .collect();
    files::write_estimates(&dir.join("estimate.csv"), &estimates).unwrap();
    let back = files::read_estimates(&dir.join("estimate.csv")).unwrap();
    assert_eq!(back.len(), estimates.len());
    for (a, b) in back.iter().zip(&estimates) {
        assert_eq!(
            (a.state.t_ns, a.orientation_std_rad, a.position_std_m),
            (b.state.t_ns, b.orientation_std_rad, b.position_std_m)
        );
        assert!(a.state.world_from_body.rotation.angle_to(&b.state.world_from_body.rotation) < 1e-15);
    }
    // A time that is not a number of seconds, or that repeats, names its line.
    let e = files::read_estimates(&write(
        &dir,
        "est.csv",
        &format!(
            "{}\n1,0,0,0,1,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n1,0,0,0,1,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n",
            files::ESTIMATE_HEADER
        ),
    ))
    .unwrap_err();
    assert!(e.to_string().contains(":3: t_s = 1 does not increase"), "{e}");
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn readers_reject_anything_else_with_the_line() {
    let dir = temp_dir("strict");
    let e = files::read_imu(&write(&dir, "a.csv", "t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,9.8\n")).unwrap_err();
    assert!(e.to_string().contains(":1: header"), "{e}");
    let e =
        files::read_imu(&write(&dir, "b.csv", "t_s,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,9.8\n1,0,0,0,0,9.8\n")).unwrap_err();
    assert!(e.to_string().contains(":3: 6 fields"), "{e}");
    let e = files::read_imu(&write(&dir, "c.csv", "t_s,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,9.8\n1,nan,0,0,0,0,9.8\n"))
        .unwrap_err();
    assert!(e.to_string().contains(":3: gx = `nan` is not finite"), "{e}");
    let e = files::read_imu(&write(&dir, "d.csv", "t_s,gx,gy,gz,ax,ay,az\n1,0,0,0,0,0,9.8\n0.5,0,0,0,0,0,9.8\n"))
        .unwrap_err();
    assert!(e.to_string().contains(":3: t_s = 0.5 does not increase"), "{e}");
    let e = files::read_features(&write(&dir, "e.csv", "t_s,feature_id,u,v\n1,4,10,10\n1,4,11,11\n")).unwrap_err();
    assert!(e.to_string().contains(":3: feature 4 appears twice"), "{e}");
    let e = files::read_features(&write(&dir, "f.csv", "t_s,feature_id,u,v\n1,4,10,10\n2,5,11,11\n1.5,6,1,1\n"))
        .unwrap_err();
    assert!(e.to_string().contains(":4: t_s = 1.5 is earlier"), "{e}");
    let e = files::read_features(&write(&dir, "g.csv", "t_s,feature_id,u,v\n1,-4,10,10\n")).unwrap_err();
    assert!(e.to_string().contains("not a non-negative integer"), "{e}");
    let good = std::fs::read_to_string(data().join("openvins_udel_gore_excerpt/camera.yaml")).unwrap();
    assert!(files::read_camera(&write(&dir, "ok.yaml", &good)).is_ok());
    let bad = good.replace("T_imu_cam: [0.01486554298204861", "T_imu_cam: [0.5");
    let e = files::read_camera(&write(&dir, "h.yaml", &bad)).unwrap_err();
    assert!(e.to_string().contains("not a rigid motion"), "{e}");
    let bad = good.replace("  accel_random_walk: 0.003", "");
    let e = files::read_camera(&write(&dir, "i.yaml", &bad)).unwrap_err();
    assert!(e.to_string().contains("accel_random_walk"), "{e}");
    let bad = good.replace("intrinsics: [458.654,", "intrinsics: [");
    assert!(files::read_camera(&write(&dir, "j.yaml", &bad)).unwrap_err().to_string().contains("intrinsics"));
    let e = Dataset::read(&dir.join("missing")).unwrap_err();
    assert!(e.to_string().contains("cannot open"), "{e}");
}

#[test]
fn openvins_files_are_read_as_written() {
    // The first 2 s of the run of OpenVINS's simulator (tests/data/openvins_udel_gore_excerpt, cut from
    // ../shared/data/openvins-sim/udel_gore_s1 as it was written): 10 Hz images, 400 Hz IMU.
    let d = Dataset::read(&data().join("openvins_udel_gore_excerpt")).unwrap();
    assert_eq!(d.frames.len(), 20, "2 s of 10 Hz images");
    assert_eq!(d.imu.len(), 800, "2 s at 400 Hz");
    assert_eq!((d.camera.image_width, d.camera.image_height), (752, 480));
    assert_eq!(d.camera.camera.fx, 458.654);
    let sim = SimConfig::default();
    assert!(d.camera.imu_from_cam.rotation.angle_to(&sim.camera.imu_from_cam.rotation) < 1e-9);
    assert!((d.camera.imu_from_cam.translation.vector - sim.camera.imu_from_cam.translation.vector).norm() < 1e-9);
    assert!(d.frames.iter().all(|f| f.observations.len() <= 100));
    // Its camera times are not on the IMU grid, and its IMU is consistent with its ground truth at the start.
    let gt = d.groundtruth.as_ref().unwrap();
    assert_eq!(gt.len(), d.imu.len());
    let q0: UnitQuaternion<f64> = gt[0].world_from_body.rotation;
    let f = q0 * d.imu[0].acc_body_mps2 + Vector3::new(0.0, 0.0, -9.81);
    let a_fd = (gt[2].vel_world_mps - gt[0].vel_world_mps) / liefuse::imu::duration_s::<f64>(gt[0].t_ns, gt[2].t_ns);
    assert!((f - a_fd).norm() < 0.5, "specific force + gravity {f} vs acceleration {a_fd}");
}

#[test]
fn undistort_inverts_the_distortion() {
    let c = SimConfig::default().camera.camera;
    let cam: PinholeRadTan<f64> = c;
    for (u, v) in [(0.0, 0.0), (751.0, 479.0), (367.0, 248.0), (100.0, 400.0)] {
        let uv = Vector2::new(u, v);
        let xy = cam.undistort(&uv).unwrap();
        let back = cam.project(&Vector3::new(xy.x, xy.y, 1.0)).unwrap();
        assert!((back - uv).norm() < 1e-9, "{uv}: {back}");
    }
}

#[test]
fn standstill_detector_tells_rest_from_motion_and_vibration() {
    // 60 features with 1 px noise in two frames, 40 IMU rows at 400 Hz with the ADIS16448 white noise: a still
    // camera is detected (and the mean gyro reading returned); 3 px of image motion, a vibrating IMU or too few
    // features are not.
    use liefuse::imu::{ImuNoise, ImuSample};
    use liefuse::msckf::vio::{detect_standstill, FeatureObservation, ZeroVelocityConfig};
    let mut r = common::rng(90);
    let noise = ImuNoise {
        gyro_noise_density: 1.6968e-4,
        accel_noise_density: 2.0e-3,
        gyro_random_walk: 1.9393e-5,
        accel_random_walk: 3.0e-3,
    };
    let zv = ZeroVelocityConfig::default();
    let bias = Vector3::new(0.003, -0.002, 0.001);
    let imu_rows = |r: &mut _, shake: f64| -> Vec<ImuSample<f64>> {
        (0..40)
            .map(|i| {
                let t = i as f64 / 400.0;
                let (sg, sa) = (noise.gyro_noise_density * 20.0, noise.accel_noise_density * 20.0);
                let wobble = shake * (2.0 * std::f64::consts::PI * 35.0 * t).sin();
                ImuSample {
                    t_ns: i * 2_500_000,
                    gyr_body_rps: bias + common::normal3(r) * sg + Vector3::new(wobble, 0.0, 0.0),
                    acc_body_mps2: Vector3::new(0.0, 0.0, 9.81) + common::normal3(r) * sa,
                }
            })
            .collect()
    };
    let pixels: Vec<Vector2<f64>> = (0..60).map(|i| Vector2::new(10.0 * i as f64, 5.0 * i as f64)).collect();
    let frame_with = |r: &mut _, shift: f64, n: usize| -> Vec<FeatureObservation<f64>> {
        (0..n)
            .map(|i| FeatureObservation {
                feature_id: i as u64,
                uv_px: pixels[i] + Vector2::new(shift + common::normal(r), common::normal(r)),
            })
            .collect()
    };
    let previous: Vec<FeatureObservation<f64>> = (0..60)
        .map(|i| FeatureObservation {
            feature_id: i as u64,
            uv_px: pixels[i] + Vector2::new(common::normal(&mut r), common::normal(&mut r)),
        })
        .collect();
    let detect = |frame: &[FeatureObservation<f64>], imu: &[ImuSample<f64>]| {
        detect_standstill::<f64, 128>(&previous, frame, imu, 1.0, &noise, &zv)
    };
    let still = imu_rows(&mut r, 0.0);
    let found = detect(&frame_with(&mut r, 0.0, 60), &still).expect("a standstill");
    assert!((found - bias).norm() < 5.0 * noise.gyro_noise_density * 20.0 / 40f64.sqrt() * 3f64.sqrt());
    assert!(detect(&frame_with(&mut r, 3.0, 60), &still).is_none(), "image motion");
    let shaking = imu_rows(&mut r, 0.02);
    assert!(detect(&frame_with(&mut r, 0.0, 60), &shaking).is_none(), "vibration");
    assert!(detect(&frame_with(&mut r, 0.0, 8), &still).is_none(), "too few features");
    assert!(detect(&frame_with(&mut r, 0.0, 60), &still[..3]).is_none(), "too few rows");
}

#[test]
fn the_first_update_waits_for_the_window_unless_told_otherwise() {
    // 1.1 s of V1_01 at 10 Hz is 11 images: the default waits for 12 clones (the window of 11 and the new one), so
    // no track is processed at all; with `first_update_clones = Some(5)` the tracks reach the filter from the
    // fifth image on. Values outside 2..=window + 1 are refused.
    use liefuse::vio::run::{run, RunOptions};
    let traj = trajectory("euroc_mav_V1_01_easy.txt");
    let t0 = traj[0].t_s;
    let short: Vec<_> = traj.into_iter().filter(|p| p.t_s < t0 + 1.2).collect();
    let sim = simulate(&short, &SimConfig::default(), 3).unwrap();
    let waited = run(&sim.dataset, &RunOptions::default()).unwrap();
    assert_eq!(waited.stats.tracks, 0, "{:?}", waited.stats);
    let early = run(&sim.dataset, &RunOptions { first_update_clones: Some(5), ..RunOptions::default() }).unwrap();
    assert!(early.stats.used > 0, "{:?}", early.stats);
    for bad in [1, 13] {
        assert!(run(&sim.dataset, &RunOptions { first_update_clones: Some(bad), ..RunOptions::default() }).is_err());
    }
    let window = RunOptions { window: 6, first_update_clones: Some(7), ..RunOptions::default() };
    assert!(run(&sim.dataset, &window).is_ok());
}

/// `SimConfig::truth` (issue 15): the nominal truth changes nothing; a perturbed one shapes the readings as
/// `T_g ω + T_s f` and `T_a f` and projects through the true camera while the dataset states the nominal one; the
/// perturbations have Table 8.4's σ₀.
#[test]
fn the_true_sensors_shape_the_readings_and_the_pixels() {
    use liefuse::nalgebra::Matrix3;
    use liefuse::vio::sim::{table_8_4, SensorTruth};
    let poses: Vec<_> = trajectory("euroc_mav_V1_01_easy.txt").into_iter().take(400).collect();
    let config = quiet();
    let plain = simulate(&poses, &config, 9).unwrap();
    let nominal =
        simulate(&poses, &SimConfig { truth: Some(SensorTruth::nominal(&config.camera.camera)), ..config }, 9).unwrap();
    assert!(plain.dataset.imu == nominal.dataset.imu, "the nominal truth changed the IMU");
    assert!(plain.dataset.frames == nominal.dataset.frames, "the nominal truth changed the pixels");

    let truth = SensorTruth::perturbed(&config.camera.camera, 9);
    let shaped = simulate(&poses, &SimConfig { truth: Some(truth), ..config }, 9).unwrap();
    assert_eq!(shaped.dataset.camera, plain.dataset.camera, "camera.yaml keeps the nominal values");
    let m = |a: &[[f64; 3]; 3]| Matrix3::from_fn(|r, c| a[r][c]);
    let (t_g, t_s, t_a) = (m(&truth.gyro_shape), m(&truth.gyro_g_sensitivity), m(&truth.accel_shape));
    // The quiet simulation has no noise and no bias: the plain readings are ω and f themselves.
    for (p, s) in plain.dataset.imu.iter().zip(&shaped.dataset.imu).step_by(97) {
        let gyro = t_g * p.gyr_body_rps + t_s * p.acc_body_mps2;
        let acc = t_a * p.acc_body_mps2;
        assert!((s.gyr_body_rps - gyro).amax() < 1e-12 && (s.acc_body_mps2 - acc).amax() < 1e-12);
    }
    // Each pixel is its landmark through the true camera.
    let gt = shaped.dataset.groundtruth.as_ref().unwrap();
    let cam = &config.camera;
    let mut checked = 0;
    for f in shaped.dataset.frames.iter().step_by(7) {
        let Some(row) = gt.iter().find(|r| r.t_ns == f.t_cam_ns) else { continue };
        let cam_from_world = (row.world_from_body * cam.imu_from_cam).inverse();
        for o in &f.observations {
            let p = cam_from_world * Point3::from(shaped.landmarks[o.feature_id as usize]);
            let uv = truth.camera.project(&p.coords).unwrap();
            assert!((uv - o.uv_px).norm() < 1e-6, "{uv} against {}", o.uv_px);
            checked += 1;
        }
    }
    assert!(checked > 100, "{checked} pixels checked");
    assert_ne!(truth.camera, config.camera.camera);

    // Over 400 draws the deviations have the σ₀ of Table 8.4 (within 15%).
    let draws: Vec<SensorTruth> = (0..400).map(|seed| SensorTruth::perturbed(&cam.camera, seed)).collect();
    let sd =
        |f: &dyn Fn(&SensorTruth) -> f64| (draws.iter().map(|d| f(d).powi(2)).sum::<f64>() / draws.len() as f64).sqrt();
    for (name, got, want) in [
        ("T_g", sd(&|d| d.gyro_shape[0][1]), table_8_4::GYRO_SHAPE),
        ("T_g diagonal", sd(&|d| d.gyro_shape[2][2] - 1.0), table_8_4::GYRO_SHAPE),
        ("T_s", sd(&|d| d.gyro_g_sensitivity[1][2]), table_8_4::GYRO_G_SENSITIVITY),
        ("T_a", sd(&|d| d.accel_shape[2][0]), table_8_4::ACCEL_SHAPE),
        ("fx", sd(&|d| d.camera.fx - cam.camera.fx), table_8_4::FOCAL_PX),
        ("cy", sd(&|d| d.camera.cy - cam.camera.cy), table_8_4::PRINCIPAL_POINT_PX),
        ("k2", sd(&|d| d.camera.distortion[1] - cam.camera.distortion[1]), table_8_4::RADIAL),
        ("p1", sd(&|d| d.camera.distortion[2] - cam.camera.distortion[2]), table_8_4::TANGENTIAL),
    ] {
        assert!((got / want - 1.0).abs() < 0.15, "{name}: σ {got} against {want}");
    }
}
