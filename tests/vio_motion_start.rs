//! The start in motion (`liefuse::msckf::motion_start`) on simulated flights with known truth, and `liefuse vio`
//! started in flight.

use std::path::{Path, PathBuf};

use liefuse::msckf::motion_start::{MotionStart, MotionStartConfig, MotionStartError, MotionStartSolution};
use liefuse::nalgebra::Vector3;
use liefuse::vio::files::Dataset;
use liefuse::vio::run::{fill_window, groundtruth_at};
use liefuse::vio::sim::{simulate, SimConfig};
use liefuse::vio::spline::read_trajectory;

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

fn v1_01(seconds: f64, seed: u64) -> Dataset {
    let poses = read_trajectory(&data().join("trajectories/euroc_mav_V1_01_easy.txt")).unwrap();
    let t0 = poses[0].t_s;
    let poses: Vec<_> = poses.into_iter().filter(|p| p.t_s < t0 + seconds).collect();
    simulate(&poses, &SimConfig::default(), seed).unwrap().dataset
}

type Start = MotionStart<f64, 512, 64>;

/// Runs `f` on a thread with a large stack: the start holds its window by value (about 0.6 MB here) and its
/// solve's temporaries are as large.
fn big_stack(f: impl FnOnce() + Send) {
    std::thread::scope(|s| {
        std::thread::Builder::new().stack_size(64 << 20).spawn_scoped(s, f).unwrap().join().unwrap();
    });
}

/// Runs the start on the data from IMU sample `first` on (`vio::run::fill_window`, the runner's order).
fn start_at(d: &Dataset, first: usize) -> Result<MotionStartSolution<f64>, MotionStartError> {
    let cam = &d.camera;
    let mut s = Box::new(
        Start::new(
            MotionStartConfig::default(),
            cam.camera,
            cam.imu_from_cam,
            cam.time_offset_s,
            cam.gravity_mps2,
            cam.pixel_noise_px,
            Vector3::zeros(),
        )
        .unwrap(),
    );
    fill_window(&mut s, d, first)?;
    s.solve()
}

/// The dataset with a constant added to every gyro reading.
fn with_gyro_offset(d: &Dataset, offset: Vector3<f64>) -> Dataset {
    let mut shifted = d.clone();
    for s in &mut shifted.imu {
        s.gyr_body_rps += offset;
    }
    shifted
}

/// The errors of a solution against the truth at its time: tilt (deg), velocity in the body frame (m/s), gyro
/// bias (rad/s).
fn errors(d: &Dataset, s: &MotionStartSolution<f64>, gyro_offset: Vector3<f64>) -> (f64, f64, f64) {
    let truth = groundtruth_at(d.groundtruth.as_ref().unwrap(), s.imu.t_ns).unwrap();
    let r_true = truth.world_from_body.rotation;
    let up_true = r_true.inverse() * Vector3::z();
    let up_est = s.imu.world_from_body.inverse() * Vector3::z();
    let tilt = up_true.angle(&up_est).to_degrees();
    let v_true = r_true.inverse() * truth.vel_world_mps;
    let v_est = s.imu.world_from_body.inverse() * s.imu.vel_world_mps;
    let bias = (s.imu.gyro_bias_rps - (truth.gyro_bias_rps + gyro_offset)).amax();
    (tilt, (v_est - v_true).amax(), bias)
}

#[test]
fn started_in_flight_the_window_gives_gravity_velocity_and_gyro_bias() {
    big_stack(started_in_flight_the_window_gives_gravity_velocity_and_gyro_bias_body);
}

fn started_in_flight_the_window_gives_gravity_velocity_and_gyro_bias_body() {
    let d = v1_01(60.0, 3);
    let (mut tilts, mut velocities, mut biases) = (Vec::new(), Vec::new(), Vec::new());
    let (mut within, mut refused) = (0usize, 0usize);
    for offset in [Vector3::zeros(), Vector3::new(0.01, -0.02, 0.015)] {
        let shifted = with_gyro_offset(&d, offset);
        for k in 1..=22 {
            let t = 2.5 * k as f64;
            match start_at(&shifted, (t * 400.0) as usize) {
                Ok(s) => {
                    let (tilt, dv, db) = errors(&d, &s, offset);
                    println!(
                        "t {t:4.1} s: tilt {tilt:.3} deg (σ {:.3}), velocity {dv:.4} m/s (σ {:.4}), bias {db:.4} (σ {:.4}), \
                         |g| {:.3}, {} features, {} images, {:.3} px, {} iterations",
                        s.tilt_std_rad.to_degrees(),
                        s.velocity_std_mps,
                        s.gyro_bias_std_rps,
                        s.unconstrained_gravity_mps2,
                        s.features,
                        s.images,
                        s.rms_px,
                        s.iterations
                    );
                    within += usize::from(tilt <= 3.0 * s.tilt_std_rad.to_degrees());
                    tilts.push(tilt);
                    velocities.push(dv);
                    biases.push(db);
                }
                Err(e) => {
                    println!("t {t:4.1} s: {e}");
                    refused += 1;
                }
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let n = tilts.len();
    let worst_tilt = tilts.iter().cloned().fold(0.0, f64::max);
    let (mt, mv, mb) = (median(&mut tilts), median(&mut velocities), median(&mut biases));
    println!(
        "{n} of {} windows accepted; tilt median {mt:.3} deg, worst {worst_tilt:.3} deg, within 3σ {within}; \
         velocity median {mv:.4} m/s; gyro bias median {mb:.4} rad/s",
        n + refused
    );
    // Measured (2026-12-24): 34 of 44 accepted (the refused ones hover, or turn without parallax), 32 within 3σ,
    // tilt median 0.23° (worst 1.0°), velocity 0.026 m/s, gyro bias 0.0022 rad/s with or without the 0.02 rad/s
    // offset.
    assert!(n * 10 >= (n + refused) * 6, "{n} of {} windows accepted", n + refused);
    assert!(within * 10 >= n * 9, "{within} of {n} within 3σ");
    assert!(mt <= 0.35 && worst_tilt <= 1.5, "tilt median {mt} worst {worst_tilt} deg");
    assert!(mv <= 0.04, "velocity median {mv} m/s");
    assert!(mb <= 0.004, "gyro bias median {mb} rad/s");
}

#[test]
fn a_run_started_in_flight_follows_the_truth_like_one_started_from_it() {
    big_stack(a_run_started_in_flight_follows_the_truth_like_one_started_from_it_body);
}

fn a_run_started_in_flight_follows_the_truth_like_one_started_from_it_body() {
    use liefuse::vio::run::{run, RunOptions, StartMode};
    let d = v1_01(60.0, 5);
    // 20 s in, in flight.
    let late = Dataset {
        imu: d.imu[8000..].to_vec(),
        frames: d.frames.iter().filter(|f| f.t_cam_ns > d.imu[8000].t_ns).cloned().collect(),
        ..d.clone()
    };
    let from_truth = run(&late, &RunOptions::default()).unwrap();
    let (truth_aligned_m, truth_aligned_deg) =
        liefuse::vio::run::aligned_errors(&from_truth.estimates, late.groundtruth.as_ref().unwrap());
    let options = RunOptions { start: StartMode::Motion, ..RunOptions::default() };
    let r = run(&late, &options).unwrap();
    let m = r.motion_start.expect("started in motion");
    println!(
        "from the truth {:.4} m {:.3} deg ({truth_aligned_m:.4} m {truth_aligned_deg:.3} deg aligned); in motion {:.4} m {:.3} deg (aligned), started {:.2} s in, {} images {} features",
        from_truth.position_rmse_m,
        from_truth.orientation_rmse_deg,
        r.position_rmse_m,
        r.orientation_rmse_deg,
        (m.imu.t_ns - late.imu[0].t_ns) as f64 * 1e-9,
        m.images,
        m.features
    );
    assert!(m.features >= 15 && m.images >= 5);
    assert!(r.position_rmse_m <= 1.25 * truth_aligned_m, "{} m against {truth_aligned_m} m", r.position_rmse_m);
    assert!(r.orientation_rmse_deg <= 1.25 * truth_aligned_deg);
    // The NEES in the start's gauge: the truth turned and moved to the start's heading and origin at its time.
    let truth0 = groundtruth_at(late.groundtruth.as_ref().unwrap(), m.imu.t_ns).unwrap().world_from_body;
    let gauge = liefuse::vio::run::start_gauge(&truth0, &m.imu);
    let moved = gauge * truth0;
    assert!((moved.translation.vector - m.imu.pos_world_m).norm() < 1e-9);
    let heading = |r: &liefuse::nalgebra::UnitQuaternion<f64>| {
        let x = r * Vector3::x();
        x.y.atan2(x.x)
    };
    assert!((heading(&moved.rotation) - heading(&m.imu.world_from_body)).abs() < 1e-9);
    assert!((moved.rotation.inverse() * Vector3::z()).angle(&(truth0.rotation.inverse() * Vector3::z())) < 1e-9);
    println!("NEES in the start's gauge: orientation {:.2}, position {:.2}", r.nees_orientation, r.nees_position);
    assert!(r.nees_orientation.is_finite() && r.nees_position.is_finite());
    let blind = Dataset { groundtruth: None, ..late.clone() };
    let rest = RunOptions { start: StartMode::Rest, ..RunOptions::default() };
    let e = run(&blind, &rest).expect_err("in motion").to_string();
    assert!(e.contains("do not begin at rest") && e.contains("varies by"), "{e}");
    let auto = run(&blind, &RunOptions::default()).unwrap();
    assert_eq!(auto.start, StartMode::Motion);
    assert_eq!(auto.estimates.len(), r.estimates.len());
    // --skip: the same run from the whole data.
    let skipped = RunOptions { skip_s: 20.0, ..options };
    let again = run(&d, &skipped).unwrap();
    assert_eq!(again.motion_start.unwrap().imu.t_ns, m.imu.t_ns);
    assert!((again.position_rmse_m - r.position_rmse_m).abs() < 1e-9);
    // A drawn initial error perturbs a start from the truth only: the start in motion is an estimate already.
    let seeded = run(&late, &RunOptions { initial_error_seed: Some(3), ..options }).unwrap();
    assert_eq!(seeded.estimates.len(), r.estimates.len());
    assert!((seeded.position_rmse_m - r.position_rmse_m).abs() < 1e-12, "the start in motion was perturbed");
    let seeded_truth = run(&late, &RunOptions { initial_error_seed: Some(3), ..RunOptions::default() }).unwrap();
    assert!((seeded_truth.position_rmse_m - from_truth.position_rmse_m).abs() > 1e-6, "the truth start was not");
}

#[test]
fn windows_that_do_not_make_the_state_observable_are_refused_with_the_reason() {
    big_stack(windows_that_do_not_make_the_state_observable_are_refused_with_the_reason_body);
}

fn windows_that_do_not_make_the_state_observable_are_refused_with_the_reason_body() {
    let d = v1_01(12.0, 3);
    // At rest (the first seconds of V1_01): no parallax.
    let e = start_at(&d, 0).expect_err("at rest");
    assert!(matches!(e, MotionStartError::TooFewFeatures(_) | MotionStartError::Singular), "{e}");
    // Too few images.
    let cam = &d.camera;
    let mut s = Box::new(
        Start::new(MotionStartConfig::default(), cam.camera, cam.imu_from_cam, 0.0, 9.81, 1.0, Vector3::zeros())
            .unwrap(),
    );
    assert_eq!(s.solve().unwrap_err(), MotionStartError::TooFewImages(0));
    // An image before any IMU sample, a sample back in time, a bad setting.
    assert_eq!(s.add_frame(&d.frames[40].as_frame()).unwrap_err(), MotionStartError::ImageOutOfOrder);
    s.propagate(&d.imu[2000]).unwrap();
    assert_eq!(s.propagate(&d.imu[1999]).unwrap_err(), MotionStartError::BadImu);
    let mut nan = d.imu[2001];
    nan.gyr_body_rps.x = f64::NAN;
    assert_eq!(s.propagate(&nan).unwrap_err(), MotionStartError::BadImu);
    let bad = MotionStartConfig { window_s: -1.0, ..MotionStartConfig::default() };
    assert!(matches!(
        Start::new(bad, cam.camera, cam.imu_from_cam, 0.0, 9.81, 1.0, Vector3::zeros()),
        Err(MotionStartError::Config(_))
    ));
}

/// The firmware's start (f32, 64 features, 12 images) on the excerpt it embeds, beside f64 with the same capacity.
#[test]
fn the_firmware_capacity_in_f32_starts_on_the_embedded_excerpt() {
    big_stack(|| {
        let d = liefuse::vio::files::Dataset::read(&data().join("vio_v1_01_excerpt")).unwrap();
        fn go<T: liefuse::Real + Into<f64>>(d: &Dataset) -> Result<MotionStartSolution<T>, MotionStartError> {
            let cam = &d.camera;
            let c = |x: f64| liefuse::nalgebra::convert::<f64, T>(x);
            let mut s = Box::new(MotionStart::<T, 64, 12>::new(
                MotionStartConfig::default(),
                cam.camera.cast(),
                cam.imu_from_cam.cast(),
                c(cam.time_offset_s),
                c(cam.gravity_mps2),
                c(cam.pixel_noise_px),
                Vector3::zeros(),
            )?);
            fill_window(&mut s, d, 0)?;
            s.solve()
        }
        // The solve runs in f64 whatever the input's type: f32 inputs give the same start to their rounding.
        let wide = go::<f64>(&d).expect("an f64 start");
        let narrow = go::<f32>(&d).expect("an f32 start");
        let up64 = wide.imu.world_from_body.inverse() * Vector3::z();
        let up32 = narrow.imu.world_from_body.cast::<f64>().inverse() * Vector3::z();
        let v64 = wide.imu.world_from_body.inverse() * wide.imu.vel_world_mps;
        let v32 = (narrow.imu.world_from_body.inverse() * narrow.imu.vel_world_mps).cast::<f64>();
        println!(
            "f64 {} features σ {:.4} deg; f32 {} features, gravity {:.2e} deg and velocity {:.2e} m/s apart",
            wide.features,
            wide.tilt_std_rad.to_degrees(),
            narrow.features,
            up64.angle(&up32).to_degrees(),
            (v64 - v32).amax()
        );
        assert!(wide.features.abs_diff(narrow.features) <= 2);
        assert!(up64.angle(&up32) < 0.1 * wide.tilt_std_rad);
        assert!((v64 - v32).amax() < 0.1 * wide.velocity_std_mps);
    });
}
