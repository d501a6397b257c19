//! Online calibration of the camera model in the MSCKF (Shelley 2014 Sec. 6.2.3, Eq. (6.72); issue 15): the
//! simulator's camera differs from the nominal one that `camera.yaml` states by N(0, σ₀²) with Table 8.4's σ₀,
//! the filter starts at the nominal values with σ₀ and estimates the focal lengths, principal point and
//! distortion beside the extrinsics and the time offset.

use liefuse::camera::{PinholeRadTan, INTRINSIC_PARAMS};
use liefuse::vio::run::{run, RunOptions, RunResult};
use liefuse::vio::sim::{simulate, table_8_4, SensorTruth, SimConfig};
use liefuse::vio::spline::{read_trajectory, TimedPose};

/// The first `seconds` of EuRoC V1_01 (`tests/data/trajectories`, attribution in `tests/data/README.md`).
fn v1_01(seconds: f64) -> Vec<TimedPose> {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/trajectories/euroc_mav_V1_01_easy.txt");
    let traj = read_trajectory(&path).unwrap();
    let t0 = traj[0].t_s;
    traj.into_iter().filter(|p| p.t_s < t0 + seconds).collect()
}

/// Table 8.4's σ₀ of `[fx, fy, cx, cy, k1, k2, p1, p2]`.
fn sigma0() -> [f64; INTRINSIC_PARAMS] {
    let (f, o, k, t) = (table_8_4::FOCAL_PX, table_8_4::PRINCIPAL_POINT_PX, table_8_4::RADIAL, table_8_4::TANGENTIAL);
    [f, f, o, o, k, k, t, t]
}

/// Prints each parameter's error and σ, checks σ < σ₀, keeps the largest σ/σ₀; returns how many are within 3σ.
#[allow(clippy::too_many_arguments)]
fn check_parameters(
    seed: u64,
    names: &[&str],
    est: &[f64],
    std: &[f64],
    truth: &[f64],
    nominal: &[f64],
    sigma0: &[f64],
    worst_ratio: &mut [f64],
) -> usize {
    let mut within = 0;
    for k in 0..est.len() {
        let e = (est[k] - truth[k]).abs();
        println!(
            "seed {seed} {}: error {:.3e} (from {:.3e}), σ {:.3e} (σ₀ {:.0e}), {:.2}σ",
            names[k],
            e,
            (nominal[k] - truth[k]).abs(),
            std[k],
            sigma0[k],
            e / std[k]
        );
        assert!(std[k] < sigma0[k], "{}: σ {} not below σ₀ {}", names[k], std[k], sigma0[k]);
        within += usize::from(e < 3.0 * std[k]);
        worst_ratio[k] = worst_ratio[k].max(std[k] / sigma0[k]);
    }
    within
}

/// The RMSE of a run calibrating (`estimated`), one with the true sensors (`known`) and one with the nominal
/// ones fixed (`wrong`): `[position ×3, orientation ×3]`, printed.
fn rmse_row(seed: u64, estimated: &RunResult, known: &RunResult, wrong: &RunResult) -> [f64; 6] {
    let row = [
        estimated.position_rmse_m,
        known.position_rmse_m,
        wrong.position_rmse_m,
        estimated.orientation_rmse_deg,
        known.orientation_rmse_deg,
        wrong.orientation_rmse_deg,
    ];
    println!(
        "seed {seed}: position RMSE {:.4} m calibrated, {:.4} m true sensors, {:.4} m nominal fixed; orientation \
         {:.3}° / {:.3}° / {:.3}°; NEES position {:.2}, orientation {:.2}",
        row[0], row[1], row[2], row[3], row[4], row[5], estimated.nees_position, estimated.nees_orientation
    );
    row
}

/// The mean of each column of [`rmse_row`]'s rows, printed.
fn mean_rmse(rows: &[[f64; 6]]) -> [f64; 6] {
    let m: [f64; 6] = core::array::from_fn(|k| rows.iter().map(|r| r[k]).sum::<f64>() / rows.len() as f64);
    println!(
        "mean RMSE: position {:.4} m calibrated, {:.4} m true sensors, {:.4} m nominal fixed; orientation {:.3}° / \
         {:.3}° / {:.3}°",
        m[0], m[1], m[2], m[3], m[4], m[5]
    );
    m
}

fn final_camera(r: &RunResult) -> (PinholeRadTan<f64>, [f64; INTRINSIC_PARAMS]) {
    let c = r.calibration.last().expect("frames were processed");
    (c.camera, c.camera_std)
}

#[test]
fn the_camera_model_is_calibrated_online_from_table_8_4s_initial_uncertainty() {
    let poses = v1_01(40.0);
    let names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"];
    let (mut within, mut total, mut worst_ratio) = (0, 0, [0.0f64; INTRINSIC_PARAMS]);
    let mut rmse = Vec::new();
    for seed in 1..=4u64 {
        let nominal = SimConfig::default();
        let truth = SensorTruth::with_errors(&nominal.camera.camera, seed, "camera").unwrap();
        let sim = simulate(&poses, &SimConfig { truth: Some(truth), ..nominal }, seed).unwrap();
        let calibrated = RunOptions { estimate_intrinsics: true, estimate_distortion: true, ..RunOptions::default() };
        let estimated = run(&sim.dataset, &calibrated).unwrap();
        let wrong = run(&sim.dataset, &RunOptions::default()).unwrap();
        let mut known = sim.dataset.clone();
        known.camera.camera = truth.camera;
        let known = run(&known, &RunOptions::default()).unwrap();
        let (camera, std) = final_camera(&estimated);
        let (est, tru, s0) = (camera.params(), truth.camera.params(), sigma0());
        let nominal_params = nominal.camera.camera.params();
        within += check_parameters(seed, &names, &est, &std, &tru, &nominal_params, &s0, &mut worst_ratio);
        total += INTRINSIC_PARAMS;
        rmse.push(rmse_row(seed, &estimated, &known, &wrong));
    }
    println!("{within} of {total} camera parameters within 3σ; largest σ/σ₀ per parameter {worst_ratio:.4?}");
    // The goal over the runs: the mean RMSE within 1.2× of the runs that know the true camera (one run's
    // orientation, seed 1, is 1.8× while the camera converges: the principal point and the extrinsic rotation are
    // nearly the same direction), and every run better than the nominal camera fixed.
    let m = mean_rmse(&rmse);
    assert!(m[0] < 1.2 * m[1] && m[3] < 1.2 * m[4]);
    assert!(rmse.iter().all(|r| r[0] < r[2] && r[3] < r[5]));
    assert!(within * 100 >= 95 * total, "{within} of {total} within 3σ");
}

#[test]
fn the_imu_shape_is_calibrated_online_from_table_8_4s_initial_uncertainty() {
    // T_g, T_s and T_a (27 entries) drawn with Table 8.4's σ₀ (0.02, 0.001, 0.02), the filter started at the ideal
    // IMU; the extrinsic rotation fixed as in Shelley's state (with it free, a rotation common to T_g and T_a is
    // the same motion as a rotation of the body and of the camera: held only by the priors).
    let poses = v1_01(40.0);
    let names: Vec<String> =
        ["T_g", "T_s", "T_a"].iter().flat_map(|m| (0..9).map(move |k| format!("{m}[{}][{}]", k / 3, k % 3))).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let s0: Vec<f64> = (0..27)
        .map(|k| match k / 9 {
            0 => table_8_4::GYRO_SHAPE,
            1 => table_8_4::GYRO_G_SENSITIVITY,
            _ => table_8_4::ACCEL_SHAPE,
        })
        .collect();
    let ideal = liefuse::msckf::imu_shape::ImuShape::<f64>::identity().params();
    let (mut within, mut total, mut worst_ratio) = (0, 0, [0.0f64; 27]);
    let mut rmse = Vec::new();
    for seed in 1..=3u64 {
        let nominal = SimConfig::default();
        let truth = SensorTruth::with_errors(&nominal.camera.camera, seed, "imu").unwrap();
        let sim = simulate(&poses, &SimConfig { truth: Some(truth), ..nominal }, seed).unwrap();
        // The same seed without the shape: the same noise, landmarks and pixels from the ideal IMU.
        let ideal_sim = simulate(&poses, &nominal, seed).unwrap();
        let calibrated =
            RunOptions { estimate_imu_shape: true, extrinsic_rotation_fixed: true, ..RunOptions::default() };
        let estimated = run(&sim.dataset, &calibrated).unwrap();
        let wrong = run(&sim.dataset, &RunOptions::default()).unwrap();
        let known = run(&ideal_sim.dataset, &RunOptions::default()).unwrap();
        let c = estimated.calibration.last().unwrap();
        let tru: Vec<f64> = [truth.gyro_shape, truth.gyro_g_sensitivity, truth.accel_shape]
            .iter()
            .flat_map(|m| m.iter().flatten().copied())
            .collect();
        within += check_parameters(seed, &names, &c.imu_shape, &c.imu_shape_std, &tru, &ideal, &s0, &mut worst_ratio);
        total += 27;
        rmse.push(rmse_row(seed, &estimated, &known, &wrong));
    }
    println!("{within} of {total} shape entries within 3σ; largest σ/σ₀ per entry {worst_ratio:.3?}");
    mean_rmse(&rmse);
    assert!(within * 100 >= 95 * total, "{within} of {total} within 3σ");
    assert!(rmse.iter().all(|r| r[0] < r[2] && r[3] < r[5]));
}

#[test]
fn calibrate_names_the_blocks_and_refuses_an_unknown_one() {
    let mut o = RunOptions::default();
    o.calibrate("intrinsics, distortion").unwrap();
    assert!(o.estimate_intrinsics && o.estimate_distortion && !o.estimate_extrinsics && !o.estimate_time_offset);
    o.calibrate("extrinsics,rolling-shutter").unwrap();
    assert!(o.estimate_readout_time && o.estimate_extrinsics && !o.estimate_intrinsics);
    o.calibrate("none").unwrap();
    assert!(!o.estimate_extrinsics && !o.estimate_readout_time);
    let before = o;
    assert!(o.calibrate("extrinsics,shutter").is_err());
    assert_eq!(o, before);
}

#[test]
fn the_camera_blocks_need_their_capacity_and_a_restored_camera_must_be_valid() {
    use liefuse::msckf::filter::{InitialStd, Msckf};
    use liefuse::msckf::propagation::ImuState;
    use liefuse::msckf::vio::VioConfig;
    use liefuse::nalgebra::Isometry3;
    let v = VioConfig::<f64>::default();
    let config =
        liefuse::msckf::filter::MsckfConfig { estimate_intrinsics: true, estimate_distortion: true, ..v.msckf };
    let imu = ImuState::default();
    let std = InitialStd::openvins_sim();
    // 22 + 6·4 = 46 entries hold the extrinsics and the time offset, not the 8 camera parameters.
    let small = Msckf::<f64, 4, 46>::new(config, v.camera, Isometry3::identity(), 0.0, imu, &std);
    assert_eq!(small.err().map(|e| e.field), Some("calibration blocks"));
    let mut f = Msckf::<f64, 4, 54>::new(config, v.camera, Isometry3::identity(), 0.0, imu, &std).unwrap();
    let layout = f.layout().clone();
    let (ri, rd) = (layout.intrinsics.clone().unwrap(), layout.distortion.clone().unwrap());
    assert_eq!((ri.start, rd.start, rd.end, layout.clones_start), (22, 26, 30, 30));
    // The initial covariance of the camera blocks is Table 8.4's σ₀².
    let cov = f.working_covariance();
    assert_eq!((cov[(22, 22)], cov[(24, 24)], cov[(26, 26)], cov[(28, 28)]), (81.0, 121.0, 0.04f64.powi(2), 0.0004));
    assert_eq!(f.camera(), &v.camera);
    // A state whose camera is not valid is refused, and nothing changes.
    let mut bad = f.state().clone();
    bad.mean.intrinsics.as_mut().unwrap().fx = -1.0;
    assert!(f.set_state(&bad).unwrap_err().contains("camera model is not valid"));
    assert_eq!(f.camera(), &v.camera);
    let mut other = f.state().clone();
    other.mean.intrinsics.as_mut().unwrap().cx += 3.0;
    f.set_state(&other).unwrap();
    assert_eq!(f.camera().cx, v.camera.cx + 3.0);
}

#[test]
fn an_imu_shape_stated_in_camera_yaml_is_used_fixed_and_round_trips() {
    // The per-block option "fixed at a given value" for the IMU shape from the files: `camera.yaml`'s `imu_shape`
    // (issue 15). The true shape stated there does as well as the true sensors; the ideal IMU assumed does not.
    use liefuse::msckf::imu_shape::ImuShape;
    let poses = v1_01(40.0);
    let nominal = SimConfig::default();
    let truth = SensorTruth::with_errors(&nominal.camera.camera, 2, "imu").unwrap();
    let sim = simulate(&poses, &SimConfig { truth: Some(truth), ..nominal }, 2).unwrap();
    let ideal_sensors = simulate(&poses, &SimConfig::default(), 2).unwrap();
    let shape = ImuShape {
        gyro_shape: truth.gyro_shape,
        gyro_g_sensitivity: truth.gyro_g_sensitivity,
        accel_shape: truth.accel_shape,
    };
    let mut stated = sim.dataset.clone();
    stated.camera.imu_shape = Some(shape);
    let dir = std::env::temp_dir().join(format!("liefuse-imu-shape-{}", std::process::id()));
    stated.write(&dir).unwrap();
    let read = liefuse::vio::files::Dataset::read(&dir).unwrap();
    assert_eq!(read.camera.imu_shape, Some(shape), "camera.yaml's imu_shape round-trips");
    let given = run(&read, &RunOptions::default()).unwrap();
    let assumed_ideal = run(&sim.dataset, &RunOptions::default()).unwrap();
    let true_sensors = run(&ideal_sensors.dataset, &RunOptions::default()).unwrap();
    println!(
        "position RMSE: shape given {:.4} m, ideal IMU assumed {:.4} m, true sensors {:.4} m; orientation {:.3}° / \
         {:.3}° / {:.3}°",
        given.position_rmse_m,
        assumed_ideal.position_rmse_m,
        true_sensors.position_rmse_m,
        given.orientation_rmse_deg,
        assumed_ideal.orientation_rmse_deg,
        true_sensors.orientation_rmse_deg
    );
    assert!(given.position_rmse_m < 1.2 * true_sensors.position_rmse_m);
    assert!(given.orientation_rmse_deg < 1.2 * true_sensors.orientation_rmse_deg);
    assert!(assumed_ideal.position_rmse_m > 2.0 * given.position_rmse_m);
    // The start in motion reads the readings through the stated shape too (10 s in, in flight).
    use liefuse::vio::run::{groundtruth_at, StartMode};
    let in_motion = RunOptions { start: StartMode::Motion, skip_s: 10.0, ..RunOptions::default() };
    let tilt = |d: &liefuse::vio::files::Dataset| {
        let r = run(d, &in_motion).unwrap();
        let m = r.motion_start.unwrap();
        let at = groundtruth_at(d.groundtruth.as_ref().unwrap(), m.imu.t_ns).unwrap();
        let up = |q: &liefuse::nalgebra::UnitQuaternion<f64>| q.inverse() * liefuse::nalgebra::Vector3::z();
        (up(&at.world_from_body.rotation).angle(&up(&m.imu.world_from_body)), m.tilt_std_rad, r.position_rmse_m)
    };
    let (tilt_given, std_given, rmse_given) = tilt(&read);
    let (tilt_ideal, _, rmse_ideal) = tilt(&sim.dataset);
    let (tilt_true, std_true, rmse_true) = tilt(&ideal_sensors.dataset);
    println!("true sensors: {:.3}° (σ {:.3}°), {rmse_true:.4} m", tilt_true.to_degrees(), std_true.to_degrees());
    println!(
        "start in motion: tilt error {:.3}° (σ {:.3}°) with the shape given, {:.3}° with the ideal IMU assumed; \
         aligned position RMSE {rmse_given:.4} / {rmse_ideal:.4} m",
        tilt_given.to_degrees(),
        std_given.to_degrees(),
        tilt_ideal.to_degrees()
    );
    // As the true sensors' start (whose own tilt is 3.1σ off on this seed: the start in motion's, not the shape's),
    // and better than the ideal IMU assumed.
    assert!((tilt_given - tilt_true).abs() < 0.1 * tilt_true && rmse_given < 1.1 * rmse_true);
    assert!(tilt_ideal > 1.5 * tilt_given && rmse_ideal > 1.5 * rmse_given);
    // A shape that cannot be inverted is refused with the file and the field.
    let text = std::fs::read_to_string(dir.join("camera.yaml")).unwrap();
    let singular: String =
        text.lines()
            .map(|l| {
                if l.trim_start().starts_with("accel_shape:") {
                    "  accel_shape: [0, 0, 0, 0, 0, 0, 0, 0, 0]"
                } else {
                    l
                }
            })
            .collect::<Vec<_>>()
            .join("\n");
    let bad = dir.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join("camera.yaml"), &singular).unwrap();
    let e = liefuse::vio::files::read_camera(&bad.join("camera.yaml")).unwrap_err().to_string();
    assert!(e.contains("imu_shape") && e.contains("well conditioned"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
