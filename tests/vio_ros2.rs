//! ROS 2 image logs in (issue 16): the MCAP image reader on a log written by independent writers (Python's `mcap`
//! and `mcap-ros2-support`, OpenCV's PNG: `tests/data/euroc_tiny/ros2_images.mcap`), and a rendered sequence run
//! from its log exactly as from its folder, also when the log is cut short, through the library and the CLI.
#![cfg(feature = "mcap")]

mod common;

use std::path::{Path, PathBuf};

use liefuse::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use liefuse::replay::messages::{Encoding, PoseStamped};
use liefuse::vio::euroc::{read_cam_sensor, read_imu_sensor, Euroc};
use liefuse::vio::files::{self, Dataset};
use liefuse::vio::frontend;
use liefuse::vio::render::{render_sequence, RenderOptions, RoomScene};
use liefuse::vio::ros2::{write_image_log, write_pose_log, ImageLog, LogOptions, DEFAULT_IMU_NOISE, POSE_TOPIC};
use liefuse::vio::run::{run, RunOptions};
use liefuse::vio::sim::{simulate, SimConfig};
use liefuse::vio::spline::read_trajectory;

use common::TempDir;

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

fn fixture() -> PathBuf {
    data().join("euroc_tiny/ros2_images.mcap")
}

/// The fixture's pixel pattern, and its colour channels (make_ros2_log.py).
fn pattern(x: usize, y: usize) -> u8 {
    ((7 * x + 13 * y) % 256) as u8
}

/// ITU-R BT.601 luma, rounded, written out here independently of the reader.
fn luma(r: u8, g: u8, b: u8) -> u8 {
    ((299 * r as u32 + 587 * g as u32 + 114 * b as u32 + 500) / 1000) as u8
}

fn max_abs(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.to_homogeneous() - b.to_homogeneous()).abs().max()
}

#[test]
fn reads_a_ros2_log_written_by_python() {
    let log = ImageLog::read(&fixture(), &LogOptions::default()).expect("the fixture reads");
    assert_eq!(log.image_topic, "/cam0/image_raw");
    assert_eq!(log.images, 7);
    assert_eq!(log.imu_topic, "/imu0");
    assert_eq!(log.imu.len(), 80, "80 stamps, one duplicated");
    assert_eq!(log.skipped.get("duplicate IMU stamp"), Some(&1));
    assert!(log.imu.windows(2).all(|w| w[1].t_ns > w[0].t_ns));
    assert_eq!(log.imu[0].t_ns, 1403715273262142976 - 50_000_000);
    assert_eq!(log.imu[3].gyr_body_rps, Vector3::new(0.1, -0.2, 0.3));
    assert_eq!(log.imu[3].acc_body_mps2, Vector3::new(9.81, 0.0, 0.0));
    assert!(log.failure.is_none());

    // The camera from /cam0/camera_info (not /cam1's): the euroc_tiny sensor.yaml's, which rounds to 6 decimals.
    assert_eq!(log.sources.intrinsics, "/cam0/camera_info");
    let yaml = read_cam_sensor(&data().join("euroc_tiny/mav0/cam0/sensor.yaml")).unwrap();
    let (c, k) = (&log.camera, &yaml.camera);
    assert_eq!((c.image_width, c.image_height), (96, 64));
    for (a, b) in [(c.camera.fx, k.fx), (c.camera.fy, k.fy), (c.camera.cx, k.cx), (c.camera.cy, k.cy)] {
        assert!((a - b).abs() < 1e-6, "{a} against {b}");
    }
    assert_eq!(c.camera.distortion, k.distortion);
    // The extrinsics through /tf_static: body → imu0 (0.1 m along x, 90° about z) and body → cam0 (T_BS).
    let body_from_imu = Isometry3::from_parts(
        Translation3::new(0.1, 0.0, 0.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5 * std::f64::consts::PI),
    );
    let expected = body_from_imu.inverse() * yaml.body_from_cam;
    assert!(max_abs(&c.imu_from_cam, &expected) < 1e-9, "{} against {}", c.imu_from_cam, expected);
    assert!(log.sources.extrinsics.contains("imu0") && log.sources.extrinsics.contains("cam0"));
    assert_eq!(c.imu, DEFAULT_IMU_NOISE);
    let imu_yaml = data().join("euroc_tiny/mav0/imu0/sensor.yaml");
    let with_yaml = LogOptions { imu_yaml: Some(imu_yaml.clone()), ..LogOptions::default() };
    let log_yaml = ImageLog::read(&fixture(), &with_yaml).unwrap();
    assert_eq!(log_yaml.camera.imu, read_imu_sensor(&imu_yaml).unwrap().noise);

    // The pixels of each encoding, and the reasons for the two that cannot be used.
    let mut seen = Vec::new();
    let failure = log
        .for_each_image(|index, t_ns, name, image, _| {
            assert_eq!(t_ns, 1403715273262142976 + 50_000_000 * index as i64);
            seen.push((index, name.to_owned(), image));
        })
        .unwrap();
    assert!(failure.is_none());
    assert_eq!(seen.len(), 7);
    for (index, name, image) in &seen {
        let expected = |x: usize, y: usize| {
            let (p, q, r3) = (pattern(x, y), 255 - pattern(x, y), ((3 * pattern(x, y) as u32) % 256) as u8);
            match index {
                2 => luma(r3, q, p), // bgr8: (B, G, R) = (p, 255 − p, 3p)
                3 => luma(p, q, r3), // rgb8: (R, G, B) = (p, 255 − p, 3p), rows padded
                _ => p,              // mono8, and mono16 by its high byte
            }
        };
        match (index, image) {
            (4, Err(e)) => assert!(e.contains("truncated"), "{name}: {e}"),
            (5, Err(e)) => assert!(e.contains("bayer_rggb8") && e.contains("not supported"), "{name}: {e}"),
            (_, Ok(g)) => {
                assert_eq!((g.width, g.height), (96, 64), "{name}");
                for y in 0..64 {
                    for x in 0..96 {
                        assert_eq!(g.pixels[y * 96 + x], expected(x, y), "{name} at ({x}, {y})");
                    }
                }
            }
            (_, Err(e)) => panic!("{name}: {e}"),
        }
    }

    // Through the front end: the two bad images left out with their topic and index, the others tracked.
    let r = log.track(|_, _| {}).unwrap();
    assert!(r.failure.is_none());
    assert_eq!(r.frontend.frames.len(), 5);
    let skipped: Vec<_> = r.frontend.skipped.iter().map(|s| (s.index, s.reason.clone())).collect();
    assert_eq!(skipped.len(), 2, "{skipped:?}");
    assert!(skipped[0].0 == 4 && skipped[0].1.starts_with("/cam0/image_raw image 4: truncated"), "{skipped:?}");
    assert!(skipped[1].0 == 5 && skipped[1].1.contains("bayer_rggb8"), "{skipped:?}");

    // The PNG topic, with its own CameraInfo.
    let png = LogOptions { image_topic: Some("/cam1/image_png".into()), ..LogOptions::default() };
    let log_png = ImageLog::read(&fixture(), &png).unwrap();
    assert_eq!((log_png.images, log_png.camera.camera.fx), (2, 10.0));
    let mut decoded = 0;
    log_png
        .for_each_image(|_, _, name, image, _| {
            let g = image.unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!((0..64).all(|y| (0..96).all(|x| g.pixels[y * 96 + x] == pattern(x, y))), "{name}");
            decoded += 1;
        })
        .unwrap();
    assert_eq!(decoded, 2);

    // The JPEG topic against what OpenCV (libjpeg-turbo) decodes from the same bytes, written beside it.
    let topic = |t: &str| LogOptions {
        image_topic: Some(t.into()),
        camera_info_topic: Some("/cam0/camera_info".into()),
        ..LogOptions::default()
    };
    let images = |t: &str| {
        let mut out = Vec::new();
        ImageLog::read(&fixture(), &topic(t)).unwrap().for_each_image(|_, _, _, image, _| out.push(image)).unwrap();
        out
    };
    let (jpeg, expected) = (images("/cam2/image_jpeg"), images("/cam2/expected"));
    assert_eq!((jpeg.len(), expected.len()), (3, 2));
    for (ours, opencv) in jpeg.iter().zip(&expected) {
        let (ours, opencv) = (ours.as_ref().unwrap(), opencv.as_ref().unwrap());
        assert_eq!((ours.width, ours.height), (96, 64));
        let diffs: Vec<i32> =
            ours.pixels.iter().zip(&opencv.pixels).map(|(&a, &b)| (i32::from(a) - i32::from(b)).abs()).collect();
        let mean = diffs.iter().sum::<i32>() as f64 / diffs.len() as f64;
        let worst = diffs.iter().max().copied().unwrap_or(0);
        assert!(worst <= 2 && mean < 0.5, "JPEG luma off OpenCV's by {worst} at worst, {mean} on average");
    }
    match &jpeg[2] {
        Err(cut) => assert!(cut.contains("JPEG"), "{cut}"),
        Ok(_) => panic!("a JPEG cut in half decoded"),
    }
}

#[test]
fn a_log_without_what_the_run_needs_is_refused_with_the_reason() {
    let refused = |options: LogOptions| ImageLog::read(&fixture(), &options).expect_err("refused").to_string();
    let e = refused(LogOptions { image_topic: Some("/nope".into()), ..LogOptions::default() });
    assert!(e.contains("/nope") && e.contains("/cam0/image_raw (sensor_msgs/msg/Image)"), "{e}");
    let e = refused(LogOptions { camera_info_topic: Some("/cam9/camera_info".into()), ..LogOptions::default() });
    assert!(e.contains("no CameraInfo on `/cam9/camera_info`"), "{e}");
    let e = refused(LogOptions { imu_topic: Some("/imu9".into()), ..LogOptions::default() });
    assert!(e.contains("no sensor_msgs/msg/Imu topic"), "{e}");
    // A log with IMU messages only (the attitude sample).
    let e = ImageLog::read(&data().join("broad_06_excerpt_ros2.mcap"), &LogOptions::default()).unwrap_err().to_string();
    assert!(e.contains("no CDR sensor_msgs/msg/Image") && e.contains("/imu (sensor_msgs/msg/Imu)"), "{e}");
    // A EuRoC cam0/sensor.yaml replaces CameraInfo and /tf_static (the IMU frame is the body without imu0's).
    let yaml = data().join("euroc_tiny/mav0/cam0/sensor.yaml");
    let with_yaml = LogOptions { camera_yaml: Some(yaml.clone()), ..LogOptions::default() };
    let log = ImageLog::read(&fixture(), &with_yaml).unwrap();
    let from_yaml = read_cam_sensor(&yaml).unwrap();
    assert_eq!(log.camera.camera, from_yaml.camera, "--camera-yaml replaces CameraInfo");
    assert!(max_abs(&log.camera.imu_from_cam, &from_yaml.body_from_cam) < 1e-15, "and /tf_static");
}

/// The first `seconds` of V1_01 rendered in its room, as a EuRoC folder without ground truth (the run starts at rest).
fn rendered(name: &str, seconds: f64) -> TempDir {
    let poses = read_trajectory(&data().join("trajectories/euroc_mav_V1_01_easy.txt")).unwrap();
    let t0 = poses[0].t_s;
    let poses: Vec<_> = poses.into_iter().filter(|p| p.t_s < t0 + seconds).collect();
    let room = RoomScene::around(poses.iter().map(|p| p.world_from_body.translation.vector), 2.5).unwrap();
    let mut config = SimConfig { scene: Some(room), ..SimConfig::default() };
    config.visible_depth_m.1 = 1e3;
    let sim = simulate(&poses, &config, 4).unwrap();
    let dir = TempDir::new(name);
    render_sequence(&sim, &room, &RenderOptions::default(), &dir.join("mav0"), |_, _| {}).expect("rendered");
    std::fs::remove_dir_all(dir.join("mav0/state_groundtruth_estimate0")).unwrap();
    dir
}

#[test]
fn a_rendered_sequence_runs_the_same_from_its_log_as_from_its_folder() {
    let dir = rendered("ros2-e2e", 12.0);
    let mav0 = dir.join("mav0");
    let euroc = Euroc::read(&mav0).unwrap();
    assert!(euroc.groundtruth.is_none());
    let log_path = dir.join("images.mcap");
    write_image_log(&euroc, &log_path).expect("written");

    let log = ImageLog::read(&log_path, &LogOptions::default()).expect("read back");
    assert_eq!(log.images, euroc.images.len());
    assert_eq!(log.imu.len(), euroc.imu.len());
    assert!(log.imu.iter().zip(&euroc.imu).all(|(a, b)| a == b), "the IMU bit for bit");
    assert_eq!(log.camera.camera, euroc.camera.camera);
    assert_eq!((log.camera.image_width, log.camera.image_height), (752, 480));
    assert!(max_abs(&log.camera.imu_from_cam, &euroc.camera.imu_from_cam) < 1e-15);
    let from_folder = frontend::track_images(&euroc, &frontend::tracker_config(&euroc), |_, _| {}).unwrap();
    let from_log = log.track(|_, _| {}).unwrap();
    assert!(from_log.failure.is_none() && from_log.frontend.skipped.is_empty());
    assert!(from_log.frontend.frames == from_folder.frames, "the same pixels, the same tracks");

    let options = RunOptions::default();
    let folder_run = run(
        &Dataset {
            imu: euroc.imu.clone(),
            frames: from_folder.frames.clone(),
            camera: euroc.camera,
            groundtruth: None,
        },
        &options,
    )
    .unwrap();
    let log_run = run(
        &Dataset {
            imu: log.imu.clone(),
            frames: from_log.frontend.frames.clone(),
            camera: log.camera,
            groundtruth: None,
        },
        &options,
    )
    .unwrap();
    assert_eq!(log_run.estimates.len(), folder_run.estimates.len());
    let worst = log_run
        .estimates
        .iter()
        .zip(&folder_run.estimates)
        .map(|(a, b)| (a.state.world_from_body.translation.vector - b.state.world_from_body.translation.vector).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "the log's run is {worst} m from the folder's");

    // The poses out, read back as PoseStamped.
    let poses_path = dir.join("poses.mcap");
    write_pose_log(&poses_path, &log_run.estimates).unwrap();
    let bytes = std::fs::read(&poses_path).unwrap();
    let mut n = 0;
    for (m, e) in mcap::MessageStream::new(&bytes).unwrap().zip(&log_run.estimates) {
        let m = m.unwrap();
        assert_eq!(m.channel.topic, POSE_TOPIC);
        let pose: PoseStamped = Encoding::Cdr.decode(&m.data).unwrap();
        let p = e.state.world_from_body.translation.vector;
        assert_eq!([pose.pose.position.x, pose.pose.position.y, pose.pose.position.z], [p.x, p.y, p.z]);
        assert_eq!(pose.header.stamp.to_ns(), Some(e.state.t_ns as u64));
        n += 1;
    }
    assert_eq!(n, log_run.estimates.len());

    // Cut short: what came before the damage is used, and the reading says where it stopped.
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes_of(&log_path)[..bytes_of(&log_path).len() * 6 / 10]).unwrap();
    let short = ImageLog::read(&cut, &LogOptions::default()).expect("the part before the cut reads");
    assert!(short.failure.as_deref().is_some_and(|f| f.contains("stopped")), "{:?}", short.failure);
    let short_run = short.track(|_, _| {}).unwrap();
    assert!(short_run.failure.is_some());
    let k = short_run.frontend.frames.len();
    assert!(k > 20 && k < from_folder.frames.len(), "{k} frames");
    assert!(short_run.frontend.frames[..] == from_folder.frames[..k], "the frames before the cut are the same");

    // The CLI: `liefuse vio --mcap` writes STEM.estimate.csv and STEM.liefuse.mcap beside the log.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_liefuse"))
        .args(["vio", "--mcap"])
        .arg(&log_path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("camera from /cam0/camera_info") && stdout.contains("/liefuse/pose"), "{stdout}");
    let written = files::read_estimates(&dir.join("images.estimate.csv")).unwrap();
    assert_eq!(written.len(), log_run.estimates.len());
    assert!(dir.join("images.liefuse.mcap").exists());

    // --pixel-noise replaces the 0.5 px the log's images are assumed to have; a value that is not one is refused.
    let vio_with = |px: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_liefuse"))
            .args(["vio", "--mcap"])
            .arg(&log_path)
            .arg(format!("--pixel-noise={px}"))
            .output()
            .unwrap()
    };
    for bad in ["0", "-1", "nan", "inf"] {
        let out = vio_with(bad);
        assert_eq!(out.status.code(), Some(2), "--pixel-noise={bad}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("--pixel-noise"), "--pixel-noise={bad}");
    }
    assert!(vio_with("1").status.success());
    let half = files::read_estimates(&dir.join("images.estimate.csv")).unwrap();
    assert_eq!(half.len(), written.len());
    let moved = half
        .iter()
        .zip(&written)
        .map(|(a, b)| (a.state.world_from_body.translation.vector - b.state.world_from_body.translation.vector).norm())
        .fold(0.0, f64::max);
    assert!(moved > 1e-6, "the tracks weighted as 1 px move the estimate ({moved} m)");
}

fn bytes_of(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap()
}
