//! Images in (issue 16): the EuRoC / ASL folder reader on files written by independent writers (OpenCV, Python's
//! csv: `tests/data/euroc_tiny`), the writer's round trip, the gyro prior, the rendered room, and the pipeline from
//! rendered images to the estimator against the same scene's ideal tracks.
#![cfg(feature = "std")]

mod common;

use std::path::{Path, PathBuf};

use common::TempDir;
use liefuse::nalgebra::{Isometry3, Matrix4, UnitQuaternion, Vector2, Vector3};
use liefuse::vio::euroc::{self, Euroc};
use liefuse::vio::files::Dataset;
use liefuse::vio::frontend::{self, camera_rotation, gyro_rotation};
use liefuse::vio::render::{render_sequence, RenderOptions, RoomScene};
use liefuse::vio::run::{run, RunOptions};
use liefuse::vio::sim::{simulate, SimConfig, EUROC_T_IMU_CAM0};
use liefuse::vio::spline::read_trajectory;
use rand::{RngExt, SeedableRng};

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

fn tiny() -> PathBuf {
    data().join("euroc_tiny/mav0")
}

/// The pixel pattern `make_fixture.py` wrote.
fn pattern(x: usize, y: usize) -> u8 {
    ((7 * x + 13 * y) % 256) as u8
}

#[test]
fn reads_a_folder_written_by_opencv_and_python() {
    let e = Euroc::read(&tiny()).expect("the fixture reads");
    assert_eq!(e.images.len(), 6);
    assert_eq!(e.images[0].t_ns, 1_403_715_273_262_142_976);
    assert!(e.images[5].path.ends_with("cam0/data/1403715273512142976.png"));
    assert_eq!(e.imu.len(), 60);
    assert_eq!(e.imu[1].t_ns - e.imu[0].t_ns, 5_000_000);
    assert_eq!(e.imu[0].gyr_body_rps, Vector3::new(0.1, -0.2, 0.3));
    assert_eq!(e.imu[0].acc_body_mps2, Vector3::new(9.81, 0.0, 0.0));
    let gt = e.groundtruth.as_ref().expect("ground truth");
    assert_eq!(gt.len(), 4);
    assert!((gt[1].world_from_body.rotation.angle() - 0.1).abs() < 1e-12);
    assert_eq!(gt[0].accel_bias_mps2, Vector3::new(-0.012492, 0.547666, 0.069073));
    let c = &e.camera;
    assert_eq!((c.image_width, c.image_height), (96, 64));
    assert!((c.camera.fx - 458.654 * 96.0 / 752.0).abs() < 1e-5);
    assert_eq!(c.camera.distortion, [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]);
    assert_eq!(c.imu.gyro_noise_density, 1.6968e-4);
    assert_eq!(c.imu.accel_random_walk, 3.0e-3);
    // imu0's T_BS is the identity, so the camera's pose in the IMU frame is cam0's T_BS.
    let m = c.imu_from_cam.to_homogeneous();
    let expected = Matrix4::from_row_slice(&EUROC_T_IMU_CAM0);
    assert!((m - expected).amax() < 1e-6, "{m}");
}

#[test]
fn decodes_grey_16_bit_and_rgb_and_names_the_bad_files() {
    let e = Euroc::read(&tiny()).unwrap();
    for k in [0, 1, 2, 5] {
        let img = euroc::read_gray_png(&e.images[k].path).unwrap_or_else(|m| panic!("image {k}: {m}"));
        assert_eq!((img.width, img.height), (96, 64));
        for y in 0..64 {
            for x in 0..96 {
                assert_eq!(img.pixels[y * 96 + x], pattern(x, y), "image {k} at ({x}, {y})");
            }
        }
    }
    let truncated = euroc::read_gray_png(&e.images[3].path).unwrap_err();
    assert!(truncated.contains("1403715273412142976.png") && truncated.contains("PNG"), "{truncated}");
    let missing = euroc::read_gray_png(&e.images[4].path).unwrap_err();
    assert!(missing.contains("1403715273462142976.png") && missing.contains("cannot open"), "{missing}");
}

#[test]
fn the_front_end_goes_on_without_the_bad_images() {
    let e = Euroc::read(&tiny()).unwrap();
    // The images stand still: so must the gyro (the fixture's turns at 0.37 rad/s, a prediction the pattern, a ramp
    // between its wrap lines, cannot correct along its isophotes).
    let mut e = e;
    e.imu.iter_mut().for_each(|s| s.gyr_body_rps = Vector3::zeros());
    let config = frontend::tracker_config(&e);
    let mut calls = 0;
    let out = frontend::track_images(&e, &config, |done, total| {
        calls += 1;
        assert_eq!((done, total), (calls, 6));
    })
    .expect("a valid tracker");
    assert_eq!(out.skipped.iter().map(|s| s.index).collect::<Vec<_>>(), vec![3, 4]);
    assert!(out.skipped[0].reason.contains("1403715273412142976.png"));
    assert_eq!(out.frames.len(), 4);
    assert_eq!(out.frames.iter().map(|f| f.t_cam_ns).collect::<Vec<_>>(), [0, 1, 2, 5].map(|k| e.images[k].t_ns));
    // Identical images: the tracks found in the first are kept, in place, in the others.
    let first = &out.frames[0].observations;
    assert!(!first.is_empty());
    for f in &out.frames[1..] {
        for o in first {
            let same = f.observations.iter().find(|p| p.feature_id == o.feature_id).expect("kept");
            assert!((same.uv_px - o.uv_px).norm() < 0.05, "{:?} → {:?}", o.uv_px, same.uv_px);
        }
    }
}

#[test]
fn the_writer_round_trips() {
    let e = Euroc::read(&tiny()).unwrap();
    let scratch = TempDir::new("euroc-write");
    let dir = scratch.join("mav0");
    e.write(&dir).expect("written");
    for entry in &e.images {
        if let Ok(img) = euroc::read_gray_png(&entry.path) {
            let path = dir.join("cam0/data").join(entry.path.file_name().unwrap());
            euroc::write_gray_png(&path, img.width, img.height, &img.pixels).unwrap();
        }
    }
    let back = Euroc::read(&dir).expect("reads back");
    assert_eq!(back.imu, e.imu);
    assert_eq!(back.groundtruth, e.groundtruth);
    assert_eq!(back.images.len(), e.images.len());
    for (a, b) in back.images.iter().zip(&e.images) {
        assert_eq!(a.t_ns, b.t_ns);
        assert_eq!(a.path.file_name(), b.path.file_name());
    }
    let (a, b) = (&back.camera, &e.camera);
    assert_eq!((a.camera, a.imu, a.image_width, a.image_height), (b.camera, b.imu, b.image_width, b.image_height));
    assert!((a.imu_from_cam.to_homogeneous() - b.imu_from_cam.to_homogeneous()).amax() < 1e-12);
    let img = euroc::read_gray_png(&back.images[0].path).unwrap();
    assert_eq!(img.pixels, euroc::read_gray_png(&e.images[0].path).unwrap().pixels);
}

/// A copy of the fixture (in `mav0` of the folder returned) with one file replaced by `text`.
fn fixture_with(name: &str, file: &str, text: &str) -> TempDir {
    let scratch = TempDir::new(name);
    let dir = scratch.join("mav0");
    Euroc::read(&tiny()).unwrap().write(&dir).unwrap();
    std::fs::write(dir.join(file), text).unwrap();
    scratch
}

#[test]
fn bad_folders_are_refused_with_the_file_and_line() {
    let cases = [
        ("cam0/data.csv", "timestamp,filename\n1,a.png\n", "data.csv:1: header"),
        ("cam0/data.csv", "#timestamp [ns],filename\n2,a.png\n2,b.png\n", "data.csv:3: timestamp 2 does not increase"),
        ("cam0/data.csv", "#timestamp [ns],filename\n1,../x.png\n", "data.csv:2: file name `../x.png`"),
        ("cam0/data.csv", "#timestamp [ns],filename\n1.5,a.png\n", "data.csv:2: timestamp `1.5`"),
        ("imu0/data.csv", "#t,a,b,c,d,e,f\n1,0,0,0,0,0,nan\n", "data.csv:2: a_RS_S_z = `nan` is not finite"),
        ("imu0/data.csv", "#t,a,b,c,d,e,f\n1,0,0,0,0,0\n", "data.csv:2: 6 fields, expected 7"),
        (
            "cam0/sensor.yaml",
            "T_BS: {rows: 4, cols: 4, data: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}\nresolution: [96, 64]\n\
             camera_model: pinhole\nintrinsics: [50, 50, 48, 32]\ndistortion_model: equidistant\n\
             distortion_coefficients: [0, 0, 0, 0]\n",
            "distortion_model `equidistant` is not supported",
        ),
        (
            "cam0/sensor.yaml",
            "T_BS: {rows: 4, cols: 4, data: [2,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}\nresolution: [96, 64]\n\
             camera_model: pinhole\nintrinsics: [50, 50, 48, 32]\ndistortion_model: radial-tangential\n\
             distortion_coefficients: [0, 0, 0, 0]\n",
            "T_BS is not a rigid motion",
        ),
    ];
    for (k, (file, text, expected)) in cases.iter().enumerate() {
        let scratch = fixture_with(&format!("euroc-bad-{k}"), file, text);
        let e = Euroc::read(&scratch.join("mav0")).expect_err(expected).to_string();
        assert!(e.contains(expected), "case {k}: `{e}` does not contain `{expected}`");
    }
}

#[test]
fn the_gyro_prior_integrates_the_rate_and_turns_it_into_the_camera_frame() {
    let omega = Vector3::new(0.3, -0.5, 0.8);
    let imu: Vec<_> = (0..100)
        .map(|k| liefuse::imu::ImuSample {
            t_ns: 1_000_000_000 + k * 5_000_000,
            gyr_body_rps: omega,
            acc_body_mps2: Vector3::zeros(),
        })
        .collect();
    // Between samples (not on them): the held rate over 0.2371 s.
    let (t0, t1) = (1_012_345_678, 1_249_445_678);
    let q = gyro_rotation(&imu, t0, t1).expect("covered");
    let expected = UnitQuaternion::from_scaled_axis(omega * ((t1 - t0) as f64 * 1e-9));
    assert!(q.angle_to(&expected) < 1e-12);
    assert!(gyro_rotation(&imu, 900_000_000, t1).is_none(), "before the first sample");
    assert!(gyro_rotation(&imu, t0, 2_000_000_000).is_none(), "after the last sample");
    // The camera's rotation from the frames: world_from_cam = world_from_body · body_from_cam.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
    for _ in 0..20 {
        let mut rot = || {
            let v = Vector3::new(rng.random::<f64>(), rng.random::<f64>(), rng.random::<f64>()) * 2.0
                - Vector3::repeat(1.0);
            UnitQuaternion::from_scaled_axis(v)
        };
        let (world_from_body_prev, prev_from_cur, body_from_cam) = (rot(), rot(), rot());
        let world_from_cam_prev = world_from_body_prev * body_from_cam;
        let world_from_cam_cur = world_from_body_prev * prev_from_cur * body_from_cam;
        let truth = world_from_cam_cur.inverse() * world_from_cam_prev;
        assert!(camera_rotation(&prev_from_cur, &body_from_cam).angle_to(&truth) < 1e-12);
    }
}

#[test]
fn rays_from_inside_the_room_meet_a_face() {
    let room =
        RoomScene { min_m: Vector3::new(-3.0, -2.0, -1.0), max_m: Vector3::new(4.0, 5.0, 3.0), texture_unit_m: 0.03 };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..1000 {
        let mut u = || rng.random::<f64>();
        let o = Vector3::new(-2.9 + 6.8 * u(), -1.9 + 6.8 * u(), -0.9 + 3.8 * u());
        let d = Vector3::new(u() - 0.5, u() - 0.5, u() - 0.5);
        let (t, face) = room.hit(&o, &d).expect("a hit from inside");
        let p = o + d * t;
        let axis = face / 2;
        let bound = if face % 2 == 0 { room.min_m[axis] } else { room.max_m[axis] };
        assert!((p[axis] - bound).abs() < 1e-9, "on face {face}");
        for a in 0..3 {
            assert!(p[a] >= room.min_m[a] - 1e-9 && p[a] <= room.max_m[a] + 1e-9, "inside the face's bounds");
        }
        let g = room.shade(&p, face);
        assert!((20.0..=220.0).contains(&g), "grey {g}");
    }
    assert!(room.hit(&Vector3::new(10.0, 0.0, 0.0), &Vector3::x()).is_none(), "from outside");
    assert!(room.hit(&Vector3::zeros(), &Vector3::zeros()).is_none(), "no direction");
}

/// A rendered EuRoC-layout folder of the first `seconds` of V1_01, with the ideal tracks of the same room.
fn rendered(name: &str, seconds: f64) -> (TempDir, Dataset, RoomScene) {
    rendered_with(name, seconds, 0.0)
}

/// [`rendered`] with a rolling shutter of readout time `readout_s` (images and ideal tracks).
fn rendered_with(name: &str, seconds: f64, readout_s: f64) -> (TempDir, Dataset, RoomScene) {
    let poses = read_trajectory(&data().join("trajectories/euroc_mav_V1_01_easy.txt")).unwrap();
    let t0 = poses[0].t_s;
    let poses: Vec<_> = poses.into_iter().filter(|p| p.t_s < t0 + seconds).collect();
    let room = RoomScene::around(poses.iter().map(|p| p.world_from_body.translation.vector), 2.5).unwrap();
    let mut config = SimConfig { scene: Some(room), ..SimConfig::default() };
    config.camera.readout_time_s = readout_s;
    config.visible_depth_m.1 = 1e3;
    let sim = simulate(&poses, &config, 3).unwrap();
    let dir = TempDir::new(name);
    render_sequence(&sim, &room, &RenderOptions::default(), &dir.join("mav0"), |_, _| {}).expect("rendered");
    (dir, sim.dataset, room)
}

#[test]
fn rendered_images_track_to_the_room_and_estimate_as_well_as_the_ideal_tracks() {
    let (dir, ideal, room) = rendered("render-e2e", 30.0);
    let e = Euroc::read(&dir.join("mav0")).expect("the renderer writes the layout the reader reads");
    assert_eq!(e.images.len(), ideal.frames.len());
    let tracks = frontend::track_images(&e, &frontend::tracker_config(&e), |_, _| {}).unwrap();
    assert!(tracks.skipped.is_empty());

    // Each track's scene point: where its first pixel's ray meets the room; its error in every later image, by
    // the track's age (images since it was found).
    let gt = e.groundtruth.as_ref().unwrap();
    let cam = &e.camera;
    let world_from_cam = |t_ns: i64| -> Isometry3<f64> {
        liefuse::vio::run::groundtruth_at(gt, t_ns).unwrap().world_from_body * cam.imu_from_cam
    };
    let mut points = std::collections::HashMap::new();
    let mut errors: Vec<(usize, f64)> = Vec::new();
    for f in &tracks.frames {
        let pose = world_from_cam(f.t_cam_ns);
        for o in &f.observations {
            match points.get_mut(&o.feature_id) {
                None => {
                    let xy = cam.camera.undistort(&o.uv_px).unwrap();
                    let d = pose.rotation * xy.push(1.0);
                    let (t, _) = room.hit(&pose.translation.vector, &d).unwrap();
                    points.insert(o.feature_id, (pose.translation.vector + d * t, 0usize));
                }
                Some((p, age)) => {
                    *age += 1;
                    let p_cam = pose.inverse_transform_point(&(*p).into());
                    let uv: Vector2<f64> = cam.camera.project(&p_cam.coords).unwrap();
                    errors.push((*age, (uv - o.uv_px).norm()));
                }
            }
        }
    }
    let rms = |max_age: usize| {
        let e: Vec<f64> = errors.iter().filter(|(a, _)| *a <= max_age).map(|(_, e)| e * e).collect();
        (e.iter().sum::<f64>() / e.len() as f64).sqrt()
    };
    let window: Vec<f64> = errors.iter().filter(|(a, _)| *a <= 10).map(|(_, e)| *e).collect();
    let over_2px = window.iter().filter(|e| **e > 2.0).count() as f64 / window.len() as f64;
    let per_frame = errors.len() as f64 / tracks.frames.len() as f64;
    println!(
        "tracks: {per_frame:.1} followed per image; RMS error at age 1 {:.3} px, ages 1-10 {:.3} px (over 2 px \
         {over_2px:.4}), all ages {:.3} px",
        rms(1),
        rms(10),
        rms(usize::MAX)
    );
    assert!(per_frame > 100.0, "{per_frame} tracks followed per image");
    // OpenCV 5.1's FAST + calcOpticalFlowPyrLK (same count, window, levels, forward-backward check, rotation
    // prior) on the rendered V1_01 room (`python/benchmarks/frontend.py --euroc`, BENCHMARKS.md): 0.400 px RMS over
    // ages 1-10 (the estimator's window), 0.14% of them over 2 px.
    assert!(rms(10) <= 0.400, "RMS error over the window {} px", rms(10));
    assert!(over_2px <= 0.0014, "{over_2px} of the errors in the window over 2 px");

    // The estimator on the tracks and on the ideal tracks of the same room (1 px noise).
    let options = RunOptions::default();
    let from_images =
        Dataset { imu: e.imu.clone(), frames: tracks.frames, camera: e.camera, groundtruth: e.groundtruth };
    let images = run(&from_images, &options).unwrap();
    let reference = run(&ideal, &options).unwrap();
    println!(
        "images: {:.4} m {:.3} deg; ideal tracks: {:.4} m {:.3} deg",
        images.position_rmse_m, images.orientation_rmse_deg, reference.position_rmse_m, reference.orientation_rmse_deg
    );
    assert!(images.position_rmse_m <= 1.25 * reference.position_rmse_m);
    assert!(images.orientation_rmse_deg <= 1.25 * reference.orientation_rmse_deg);

    // Started in motion from the images' tracks, 10 s in (in flight), against the start from the truth there,
    // both aligned in heading and origin.
    let late = |start| RunOptions { skip_s: 10.0, start, ..options };
    let from_truth = run(&from_images, &late(liefuse::vio::run::StartMode::Truth)).unwrap();
    let truth = from_images.groundtruth.as_ref().unwrap();
    let (truth_m, truth_deg) = liefuse::vio::run::aligned_errors(&from_truth.estimates, truth);
    let moving = run(&from_images, &late(liefuse::vio::run::StartMode::Motion)).unwrap();
    let m = moving.motion_start.unwrap();
    println!(
        "from images 10 s in: from the truth {truth_m:.4} m {truth_deg:.3} deg, in motion {:.4} m {:.3} deg \
         ({} images, {} features, {:.2} px)",
        moving.position_rmse_m, moving.orientation_rmse_deg, m.images, m.features, m.rms_px
    );
    // The start itself: gravity within 3σ of the truth.
    let at = liefuse::vio::run::groundtruth_at(truth, m.imu.t_ns).unwrap();
    let up = |q: &UnitQuaternion<f64>| q.inverse() * Vector3::z();
    let tilt = up(&at.world_from_body.rotation).angle(&up(&m.imu.world_from_body));
    println!("start: tilt error {:.3} deg (σ {:.3} deg)", tilt.to_degrees(), m.tilt_std_rad.to_degrees());
    assert!(tilt <= 3.0 * m.tilt_std_rad);
    // Measured 1.29× in position and 1.8× in orientation over these 20 s with the start's tilt 0.034° off (the
    // cause is not established; on the 28 longer runs of scripts/motion_start_bench.sh it is 0.72–1.11× in
    // position): a guard, not the goal.
    assert!(moving.position_rmse_m <= 1.5 * truth_m);
    assert!(moving.orientation_rmse_deg <= 2.0 * truth_deg);
}

#[test]
fn without_ground_truth_a_run_starts_at_rest_and_follows_the_truth_up_to_heading_and_origin() {
    let poses = read_trajectory(&data().join("trajectories/euroc_mav_V1_01_easy.txt")).unwrap();
    let t0 = poses[0].t_s;
    let poses: Vec<_> = poses.into_iter().filter(|p| p.t_s < t0 + 40.0).collect();
    let sim = simulate(&poses, &SimConfig::default(), 5).unwrap();
    let truth = sim.dataset.groundtruth.clone().unwrap();
    let options = RunOptions::default();
    let from_truth = run(&sim.dataset, &options).unwrap();
    let blind = Dataset { groundtruth: None, ..sim.dataset.clone() };
    let r = run(&blind, &options).expect("V1_01 begins at rest");
    assert!(r.position_rmse_m.is_nan() && r.nees_position.is_nan(), "no errors without a ground truth");
    // The start fixes the origin and the heading; the tilt comes from gravity. Align at the first estimate.
    let e0 = &r.estimates[0].state;
    let align =
        liefuse::vio::run::groundtruth_at(&truth, e0.t_ns).unwrap().world_from_body * e0.world_from_body.inverse();
    let tilt = (align.rotation * Vector3::z()).angle(&Vector3::z()).to_degrees();
    let (mut sq, mut n) = (0.0, 0usize);
    for e in &r.estimates {
        let t = liefuse::vio::run::groundtruth_at(&truth, e.state.t_ns).unwrap();
        sq += ((align * e.state.world_from_body).translation.vector - t.world_from_body.translation.vector)
            .norm_squared();
        n += 1;
    }
    let rmse = (sq / n as f64).sqrt();
    println!(
        "static start: tilt {tilt:.3} deg, aligned position RMSE {rmse:.4} m; from the truth {:.4} m",
        from_truth.position_rmse_m
    );
    assert!(tilt < 0.5, "the gravity direction is off by {tilt} deg");
    assert!(rmse <= 1.25 * from_truth.position_rmse_m, "{rmse} m against {} m", from_truth.position_rmse_m);

    // Started 20 s in, in flight: at rest it is refused, with the reason; `Auto` starts in motion instead
    // (tests/vio_motion_start.rs).
    let late = Dataset { imu: blind.imu[8000..].to_vec(), ..blind };
    let at_rest = RunOptions { start: liefuse::vio::run::StartMode::Rest, ..options };
    let e = run(&late, &at_rest).expect_err("in motion").to_string();
    assert!(e.contains("do not begin at rest") && e.contains("varies by"), "{e}");
    assert_eq!(run(&late, &options).unwrap().start, liefuse::vio::run::StartMode::Motion);
}

#[test]
fn rolling_shutter_images_are_tracked_and_their_readout_time_estimated() {
    // Each row of a rendered image is seen from the camera at its own time (a 30 ms readout, as a phone's); the
    // layout states the readout (cam0/sensor.yaml's readout_time_s), and the estimator on the tracked images
    // estimates it from 0 with Table 8.4's σ₀ of 10 ms.
    let (dir, _, _) = rendered_with("render-rolling", 12.0, 0.03);
    let e = Euroc::read(&dir.join("mav0")).unwrap();
    assert_eq!(e.camera.readout_time_s, 0.03);
    let tracks = frontend::track_images(&e, &frontend::tracker_config(&e), |_, _| {}).unwrap();
    let d = Dataset { imu: e.imu.clone(), frames: tracks.frames, camera: e.camera, groundtruth: e.groundtruth };
    let known = run(&d, &RunOptions::default()).unwrap();
    let ignored = run(&d, &RunOptions { readout_time_s: Some(0.0), ..RunOptions::default() }).unwrap();
    let estimated =
        run(&d, &RunOptions { readout_time_s: Some(0.0), estimate_readout_time: true, ..RunOptions::default() })
            .unwrap();
    let c = estimated.calibration.last().unwrap();
    println!(
        "position RMSE: readout known {:.4} m, estimated {:.4} m, left out {:.4} m; t_r {:.3} ± {:.3} ms",
        known.position_rmse_m,
        estimated.position_rmse_m,
        ignored.position_rmse_m,
        c.readout_time_s * 1e3,
        c.readout_time_std_s * 1e3
    );
    assert!((c.readout_time_s - 0.03).abs() < 3.0 * c.readout_time_std_s && c.readout_time_std_s < 1e-3);
    assert!(estimated.position_rmse_m < 1.2 * known.position_rmse_m);
    assert!(known.position_rmse_m < ignored.position_rmse_m && estimated.position_rmse_m < ignored.position_rmse_m);
}
