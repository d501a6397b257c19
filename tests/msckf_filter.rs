//! The MSCKF filter's mechanics (digest C1, C5, C6) and its accuracy and consistency on simulated data.

mod common;

use common::{normal, normal3, random_rotation, rng};
use liefuse::camera::PinholeRadTan;
use liefuse::imu::{ImuNoise, ImuSample};
use liefuse::msckf::filter::{InitialStd, Input, IterationConfig, Msckf, MsckfConfig, MsckfError};
use liefuse::msckf::landmark::LandmarkParametrization;
use liefuse::msckf::layout;
use liefuse::msckf::measurement::TriangulationConfig;
use liefuse::msckf::propagation::ImuState;
use liefuse::nalgebra::{DMatrix, DVector, Isometry3, Vector3};
use liefuse::vio::run::{run, RunOptions};
use liefuse::vio::sim::{simulate, SimConfig};
use liefuse::vio::spline::{read_trajectory, TimedPose};

type Filter = Msckf<f64, 4, 46>;

fn config(extrinsics: bool, time_offset: bool) -> MsckfConfig<f64> {
    MsckfConfig {
        imu_noise: ImuNoise {
            gyro_noise_density: 1.7e-4,
            accel_noise_density: 2e-3,
            gyro_random_walk: 2e-5,
            accel_random_walk: 3e-3,
        },
        gravity_mps2: 9.81,
        pixel_noise_px: 1.0,
        estimate_extrinsics: extrinsics,
        extrinsic_rotation_fixed: false,
        estimate_time_offset: time_offset,
        estimate_intrinsics: false,
        estimate_distortion: false,
        estimate_imu_shape: false,
        imu_shape: None,
        chi2_gate: true,
        triangulation: TriangulationConfig::default(),
        first_estimate_jacobians: true,
        translation_gauge: true,
        joseph_form: true,
        landmark_parametrization: LandmarkParametrization::GlobalXyz,
        rolling_shutter: None,
    }
}

/// A filter at `state` with OpenVINS's initial deviations and a distortion-free camera.
fn new_filter(extrinsics: bool, time_offset: bool, state: ImuState<f64>, reading: ImuSample<f64>) -> Filter {
    let cam = PinholeRadTan { fx: 450.0, fy: 450.0, cx: 370.0, cy: 240.0, distortion: [0.0; 4] };
    let std = InitialStd { orientation_rad: 0.02, ..InitialStd::openvins_sim() };
    let mut f = Filter::new(config(extrinsics, time_offset), cam, Isometry3::identity(), 0.0, state, &std).unwrap();
    f.propagate(&reading).unwrap();
    f
}

/// The constant reading of the mechanics tests at `t_ns`.
fn reading(t_ns: i64) -> ImuSample<f64> {
    ImuSample { t_ns, gyr_body_rps: Vector3::new(0.3, -0.2, 0.5), acc_body_mps2: Vector3::new(0.5, 0.2, 9.9) }
}

/// A random pose and velocity (seeded), zero biases.
fn random_state(seed: u64) -> ImuState<f64> {
    let mut r = rng(seed);
    ImuState {
        t_ns: 0,
        world_from_body: random_rotation(&mut r),
        pos_world_m: normal3(&mut r),
        vel_world_mps: normal3(&mut r),
        gyro_bias_rps: Vector3::zeros(),
        accel_bias_mps2: Vector3::zeros(),
    }
}

/// A filter at a random pose and velocity (seeded), zero biases.
fn filter(extrinsics: bool, time_offset: bool, seed: u64) -> Filter {
    let state = random_state(seed);
    new_filter(extrinsics, time_offset, state, reading(0))
}

/// [`filter`] propagated by 50 ms steps of 5 ms, with a clone (ids 0, 1, …) after each.
fn filter_with_clones(extrinsics: bool, time_offset: bool, seed: u64, clones: u64) -> Filter {
    let mut f = filter(extrinsics, time_offset, seed);
    for c in 0..clones {
        for k in 0..10 {
            step(&mut f, (c as i64 * 10 + k + 1) * 5_000_000);
        }
        f.augment(c).unwrap();
    }
    f
}

fn step(f: &mut Filter, t_ns: i64) {
    f.propagate(&reading(t_ns)).unwrap();
}

/// A trajectory of `tests/data/trajectories` (attribution in `tests/data/README.md`).
fn data_trajectory(name: &str) -> Vec<TimedPose> {
    read_trajectory(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/trajectories").join(name))
        .unwrap()
}

/// The first `seconds` of the EuRoC V1_01 trajectory.
fn v1_01_first_seconds(seconds: f64) -> Vec<TimedPose> {
    let traj = data_trajectory("euroc_mav_V1_01_easy.txt");
    let t0 = traj[0].t_s;
    traj.into_iter().filter(|p| p.t_s < t0 + seconds).collect()
}

fn dense(f: &Filter) -> DMatrix<f64> {
    let c = f.covariance();
    DMatrix::from_fn(f.dim(), f.dim(), |i, j| c[(i, j)])
}

#[test]
fn augmentation_copies_the_pose_block_and_its_correlations() {
    // Digest C1; with the time offset the clone adds (ω_world, v)·δt_d.
    for time_offset in [false, true] {
        let mut f = filter(true, time_offset, 70);
        for k in 1..=20 {
            step(&mut f, k * 5_000_000);
        }
        let before = dense(&f);
        let dim = before.nrows();
        f.augment(7).unwrap();
        let after = dense(&f);
        assert_eq!(after.nrows(), dim + 6);
        let mut j = DMatrix::<f64>::zeros(6, dim);
        for i in 0..6 {
            j[(i, i)] = 1.0;
        }
        if time_offset {
            let s = f.imu_state();
            let w = s.world_from_body * (Vector3::new(0.3, -0.2, 0.5) - s.gyro_bias_rps);
            let td = dim - 1;
            for i in 0..3 {
                j[(i, td)] = w[i];
                j[(3 + i, td)] = s.vel_world_mps[i];
            }
        }
        let expected_cross = &j * &before;
        let expected_block = &j * &before * j.transpose();
        assert!((after.view((dim, 0), (6, dim)) - &expected_cross).amax() < 1e-15);
        assert!((after.view((dim, dim), (6, 6)) - &expected_block).amax() < 1e-15);
        assert!((&after - after.transpose()).amax() == 0.0);
        assert!(after.clone().cholesky().is_some() || after.symmetric_eigenvalues().min() > -1e-15);
    }
}

#[test]
fn window_is_bounded_and_marginalisation_keeps_the_rest() {
    // Digest C6 (filter side): a full window refuses a clone; removing the oldest keeps the others' covariance.
    let mut f = filter_with_clones(false, false, 71, 4);
    assert_eq!(f.augment(9), Err(MsckfError::WindowFull { capacity: 4 }));
    let before = dense(&f);
    let base = before.nrows() - 24;
    f.marginalize_oldest();
    let after = dense(&f);
    assert_eq!(after.nrows(), before.nrows() - 6);
    assert_eq!(f.clones().map(|c| c.id).collect::<Vec<_>>(), vec![1, 2, 3]);
    let keep: Vec<usize> = (0..base).chain(base + 6..before.nrows()).collect();
    for (a, &i) in keep.iter().enumerate() {
        for (b, &j) in keep.iter().enumerate() {
            assert_eq!(after[(a, b)], before[(i, j)]);
        }
    }
    f.augment(9).unwrap();
}

#[test]
fn compressed_update_equals_the_full_stack_update() {
    // Digest C5: rows added one by one through Givens QR give the same posterior as the textbook update with the
    // full stacked H (K = PHᵀ(HPHᵀ + σ²I)⁻¹), to 1e-9 relative; the Joseph form keeps P symmetric positive definite.
    let mut f = filter_with_clones(true, true, 72, 4);
    let p = dense(&f);
    let dim = p.nrows();
    let mut r = rng(73);
    let rows = 60; // more rows than states: the compression matters
    let h = DMatrix::from_fn(rows, dim, |_, j| if j >= 15 { normal(&mut r) } else { 0.0 });
    let res = DVector::from_fn(rows, |_, _| normal(&mut r) * 0.1);
    let s = &h * &p * h.transpose() + DMatrix::identity(rows, rows);
    let k = &p * h.transpose() * s.clone().try_inverse().unwrap();
    let p_ref = &p - &k * &s * k.transpose();
    let dx = &k * &res;
    let clone0 = *f.clones().next().unwrap();
    f.begin_update();
    let buf: Vec<f64> = (0..rows).flat_map(|i| (0..dim).map(move |j| (i, j))).map(|(i, j)| h[(i, j)]).collect();
    f.add_rows(&buf, res.as_slice());
    f.finish_update().unwrap();
    let p_new = dense(&f);
    assert!((&p_new - &p_ref).amax() < 1e-9 * p.amax(), "{:e}", (&p_new - &p_ref).amax());
    // Positive semi-definite (the newest clone equals the current pose, so P is singular by construction).
    assert!(p_new.clone().symmetric_eigenvalues().min() > -1e-12 * p.amax());
    // The first clone moved by its part of Δx.
    let moved =
        f.clones().next().unwrap().world_from_body.translation.vector - clone0.world_from_body.translation.vector;
    let expected = Vector3::new(dx[dim - 24 + 3], dx[dim - 24 + 4], dx[dim - 24 + 5]);
    assert!((moved - expected).norm() < 1e-12);
}

#[test]
fn bad_readings_are_refused_without_changing_the_state() {
    let mut f = filter(true, true, 74);
    step(&mut f, 10_000_000);
    let before = f.state().clone();
    let back =
        ImuSample { t_ns: 5_000_000, gyr_body_rps: Vector3::zeros(), acc_body_mps2: Vector3::new(0.0, 0.0, 9.8) };
    assert_eq!(f.propagate(&back), Err(MsckfError::TimeNotIncreasing { previous_ns: 10_000_000, t_ns: 5_000_000 }));
    let same = ImuSample { t_ns: 10_000_000, ..back };
    assert_eq!(f.propagate(&same), Err(MsckfError::TimeNotIncreasing { previous_ns: 10_000_000, t_ns: 10_000_000 }));
    let nan = ImuSample { t_ns: 20_000_000, gyr_body_rps: Vector3::new(f64::NAN, 0.0, 0.0), ..back };
    assert_eq!(f.propagate(&nan), Err(MsckfError::NonFinite(Input::Gyroscope)));
    let inf = ImuSample { t_ns: 20_000_000, acc_body_mps2: Vector3::new(0.0, f64::INFINITY, 0.0), ..back };
    assert_eq!(f.propagate(&inf), Err(MsckfError::NonFinite(Input::Accelerometer)));
    let huge = ImuSample { t_ns: 20_000_000, gyr_body_rps: Vector3::new(1e30, 0.0, 0.0), ..back };
    // The engine propagates a finite reading whose step stays finite, however absurd (the estimator, `Vio`, refuses
    // readings beyond the sensor's range).
    let mut g = f.clone();
    assert!(g.propagate(&huge).is_ok() && g.imu_state().world_from_body.coords.iter().all(|v| v.is_finite()));
    assert_eq!(*f.state(), before);
    // Bad settings name their field.
    let cam = PinholeRadTan { fx: 1.0, fy: 1.0, cx: 0.0, cy: 0.0, distortion: [0.0; 4] };
    let bad_std = InitialStd { position_m: 0.0, ..InitialStd::openvins_sim() };
    let e = Msckf::<f64, 4, 46>::new(config(true, true), cam, Isometry3::identity(), 0.0, *f.imu_state(), &bad_std);
    assert_eq!(e.err().map(|e| e.field), Some("initial_std.position_m"));
    let bad_noise = MsckfConfig { pixel_noise_px: f64::NAN, ..config(true, true) };
    let std = InitialStd::openvins_sim();
    let e = Msckf::<f64, 4, 46>::new(bad_noise, cam, Isometry3::identity(), 0.0, *f.imu_state(), &std);
    assert_eq!(e.err().map(|e| e.field), Some("pixel_noise_px"));
}

#[test]
fn accurate_from_the_true_start_on_a_simulated_trajectory() {
    // 5 seeds of 40 s of EuRoC V1_01 started at the true state with OpenVINS's initial deviations (the protocol of
    // the comparison). The mean position RMSE is below OpenVINS's 0.107 m (its mean over seeds 1–5 on the
    // whole trajectory, from the issue); the orientation NEES is near its 3 degrees of freedom; most tracks are
    // used and the 95% gate rejects about 5%.
    let short = v1_01_first_seconds(42.0);
    let (mut pos, mut ori, mut nees) = (0.0, 0.0, 0.0);
    for seed in 1..=5 {
        let sim = simulate(&short, &SimConfig::default(), seed).unwrap();
        let r = run(&sim.dataset, &RunOptions::default()).unwrap();
        println!(
            "seed {seed}: {:.3} m, {:.3} deg, NEES {:.2} / {:.2}, {:?}",
            r.position_rmse_m, r.orientation_rmse_deg, r.nees_orientation, r.nees_position, r.stats
        );
        assert!(
            r.stats.used as f64 > 0.85 * r.stats.tracks as f64
                && (r.stats.rejected as f64) < 0.10 * r.stats.tracks as f64
        );
        pos += r.position_rmse_m / 5.0;
        ori += r.orientation_rmse_deg / 5.0;
        nees += r.nees_orientation / 5.0;
    }
    println!("mean: {pos:.3} m, {ori:.3} deg, orientation NEES {nees:.2}");
    assert!(pos < 0.107, "mean position RMSE {pos}");
    assert!((1.5..5.0).contains(&nees), "mean orientation NEES {nees}");
}

#[test]
fn a_slow_start_with_short_low_parallax_tracks_does_not_diverge() {
    // The whole simulated sim_udel_gore (172 s, started at the truth, 0.1 m/s at the start), seeds 8 and 11: when
    // updates ran before the window was full, two 3-frame tracks with a 2.5 cm baseline on 3–9 m points moved the
    // gyro bias by 0.02 rad/s at 0.4 s, triangulation then failed for almost every track and both runs drifted
    // away (3 653 m and 2 616 m position RMSE). A run that has not diverged stays consistent with its own
    // covariance: its average NEES stays below the χ²(3) 99% quantile, 11.34, where the diverged runs were
    // thousands of times their covariance.
    let trajectory = data_trajectory("sim_udel_gore.txt");
    for seed in [8, 11] {
        let sim = simulate(&trajectory, &SimConfig::default(), seed).unwrap();
        let r = run(&sim.dataset, &RunOptions::default()).unwrap();
        println!("gore seed {seed}: {:.3} m, {:.3} deg, {:?}", r.position_rmse_m, r.orientation_rmse_deg, r.stats);
        assert!(r.nees_position < 11.34 && r.nees_orientation < 11.34, "seed {seed}: NEES {r:?}");
        assert!(r.stats.used as f64 > 0.85 * r.stats.tracks as f64);
    }
}

#[test]
#[ignore = "Monte-Carlo, about 30 s in release: the test command runs it explicitly"]
fn monte_carlo_nees_is_consistent_on_a_simulated_trajectory() {
    // 20 seeds of 40 s of EuRoC V1_01 (a 5 s standstill, then flight), each started with an initial error drawn
    // from the initial covariance of OpenVINS's deviations (0.017 rad, 0.05 m, 0.01 m/s, 0.02 rad/s, 0.02 m/s²):
    // the average orientation and position NEES (3 dof) over the seeds lie in the 95% band of the average of 20
    // χ²(3) variables, [χ²₀.₀₂₅(60)/20, χ²₀.₉₇₅(60)/20] = [2.02, 4.16]. It takes the zero-velocity updates of the
    // standstill (without them 3 of the 20 runs never triangulate and drift away: 19 / 113) and the iterated
    // update (without it the run of seed 11, started 3.4° off, diverges).
    let (nees_r, nees_p) = monte_carlo_nees(&RunOptions::default());
    assert!((2.02..=4.16).contains(&nees_r), "orientation NEES {nees_r}");
    assert!((2.02..=4.16).contains(&nees_p), "position NEES {nees_p}");
}

/// The average orientation and position NEES over the 20 seeds of the Monte-Carlo tests (40 s of V1_01, each
/// run started with an error drawn from the initial covariance).
fn monte_carlo_nees(options: &RunOptions) -> (f64, f64) {
    let short = v1_01_first_seconds(42.0);
    let (mut nees_r, mut nees_p) = (0.0, 0.0);
    let seeds = 20;
    for seed in 1..=seeds {
        let sim = simulate(&short, &SimConfig::default(), seed).unwrap();
        let options = RunOptions { initial_error_seed: Some(1000 + seed), ..*options };
        let result = run(&sim.dataset, &options).unwrap();
        println!("seed {seed}: NEES {:.2} / {:.2}", result.nees_orientation, result.nees_position);
        nees_r += result.nees_orientation;
        nees_p += result.nees_position;
    }
    let n = seeds as f64;
    let (nees_r, nees_p) = (nees_r / n, nees_p / n);
    println!("{seeds} seeds: NEES orientation {nees_r:.2}, position {nees_p:.2}");
    (nees_r, nees_p)
}

#[test]
#[ignore = "Monte-Carlo, about 60 s in release: the test command runs it explicitly"]
fn monte_carlo_nees_with_landmarks_is_consistent() {
    // The same 20 runs with 30 landmarks in the state (hybrid MSCKF–SLAM, standard covariance form): the average
    // NEES in the same 95% band. The landmarks are first-estimate-linearised at the point their initialisation
    // used; at the initialised mean instead, the yaw direction became observable and the orientation NEES on
    // OpenVINS's udel_gore files was 17 (module `msckf::landmark`).
    let options = RunOptions { landmarks: 30, joseph_form: false, ..RunOptions::default() };
    let (nees_r, nees_p) = monte_carlo_nees(&options);
    assert!((2.02..=4.16).contains(&nees_r), "orientation NEES {nees_r}");
    assert!((2.02..=4.16).contains(&nees_p), "position NEES {nees_p}");
}

#[test]
fn footprint_of_the_filter() {
    // RAM of the whole filter (state, window, covariance and workspaces), printed for BENCHMARKS.md: f32 with a
    // window of 8 clones (D = 22 + 6·8 = 70) for a Cortex-M7-class part, and the desktop f64 filter (a window of
    // 11 plus the new image's clone).
    let small = std::mem::size_of::<Msckf<f32, 8, 70>>();
    let desktop = std::mem::size_of::<Msckf<f64, 12, 94>>();
    let vio_small = std::mem::size_of::<liefuse::msckf::vio::Vio<f32, 8, 70, 128>>();
    let vio_desktop = std::mem::size_of::<liefuse::vio::run::DesktopVio>();
    println!("Msckf<f32, 8, 70>: {small} bytes; Msckf<f64, 12, 94>: {desktop} bytes");
    println!("Vio<f32, 8, 70, 128>: {vio_small} bytes; DesktopVio: {vio_desktop} bytes");
    // Six D×D matrices dominate (covariance, three workspaces, the track's rows, the compressed system):
    // 6·70²·4 = 117 600 bytes; the rest is a few D-vectors and the clones.
    assert!((6 * 70 * 70 * 4..6 * 70 * 70 * 4 + 8192).contains(&small), "{small}");
}

#[test]
fn online_calibration_recovers_a_time_offset_and_extrinsics_that_the_files_get_wrong() {
    // The simulator uses the true time offset (5 ms) and extrinsics; the estimator is given camera.yaml values that
    // are off (offset 0, rotation 0.5° off, translation 1 cm off) and must find the truth online (60 s of V1_01).
    let short = v1_01_first_seconds(62.0);
    let mut config = SimConfig::default();
    config.camera.time_offset_s = 0.005;
    let sim = simulate(&short, &config, 11).unwrap();
    let truth = sim.dataset.camera;
    let mut given = sim.dataset.clone();
    given.camera.time_offset_s = 0.0;
    let wrong_rot = liefuse::lie::so3::exp(&Vector3::new(0.5f64.to_radians(), 0.0, 0.0));
    given.camera.imu_from_cam = Isometry3::from_parts(
        (truth.imu_from_cam.translation.vector + Vector3::new(0.01, 0.0, 0.0)).into(),
        wrong_rot * truth.imu_from_cam.rotation,
    );
    let r = run(&given, &RunOptions::default()).unwrap();
    let rot_err = r.imu_from_cam.rotation.angle_to(&truth.imu_from_cam.rotation).to_degrees();
    let trans_err = (r.imu_from_cam.translation.vector - truth.imu_from_cam.translation.vector).norm();
    println!(
        "time offset {:.5} s (truth 0.005), extrinsic rotation error {rot_err:.3}° (from 0.5°), translation error {:.4} m (from 0.01); RMSE {:.3} m, {:.3}°",
        r.time_offset_s, trans_err, r.position_rmse_m, r.orientation_rmse_deg
    );
    assert!((r.time_offset_s - 0.005).abs() < 1e-3);
    assert!(rot_err < 0.25 && trans_err < 0.01);
    let without =
        run(&given, &RunOptions { estimate_extrinsics: false, estimate_time_offset: false, ..RunOptions::default() })
            .unwrap();
    println!("without online calibration: RMSE {:.3} m, {:.3}°", without.position_rmse_m, without.orientation_rmse_deg);
    assert!(r.position_rmse_m < without.position_rmse_m);
}

#[test]
fn outlier_tracks_are_rejected_by_the_gate() {
    // Digest C4 in simulation: 10 extra tracks per frame whose pixels are random at every observation (Shelley's
    // outlier model), each 4 frames long, on 40 s of V1_01. Almost all are rejected (by the gate or the
    // triangulation), and the accuracy stays that of the clean data.
    use liefuse::msckf::vio::FeatureObservation;
    use rand::{RngExt, SeedableRng};
    let short = v1_01_first_seconds(42.0);
    let sim = simulate(&short, &SimConfig::default(), 12).unwrap();
    let clean = run(&sim.dataset, &RunOptions::default()).unwrap();
    let mut dirty = sim.dataset.clone();
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(99);
    let base = 10_000_000u64;
    let mut outlier_tracks = 0;
    for (k, frame) in dirty.frames.iter_mut().enumerate() {
        for j in 0..10u64 {
            // Track (k / 4, j): ids change every 4 frames.
            let id = base + (k as u64 / 4) * 10 + j;
            if k % 4 == 0 {
                outlier_tracks += 1;
            }
            let uv = liefuse::nalgebra::Vector2::new(r.random::<f64>() * 752.0, r.random::<f64>() * 480.0);
            frame.observations.push(FeatureObservation { feature_id: id, uv_px: uv });
        }
    }
    let noisy = run(&dirty, &RunOptions::default()).unwrap();
    let extra_rejected = (noisy.stats.rejected + noisy.stats.not_triangulated) as f64
        - (clean.stats.rejected + clean.stats.not_triangulated) as f64;
    println!(
        "{outlier_tracks} outlier tracks: {extra_rejected} more rejected; RMSE {:.3} m / {:.3}° (clean {:.3} m / {:.3}°)",
        noisy.position_rmse_m, noisy.orientation_rmse_deg, clean.position_rmse_m, clean.orientation_rmse_deg
    );
    assert!(extra_rejected > 0.95 * outlier_tracks as f64);
    assert!(noisy.position_rmse_m < 1.5 * clean.position_rmse_m + 0.01);
}

/// A filter at rest-like values for the zero-velocity tests: velocity `v`, gyro bias 0, diagonal covariance.
fn resting_filter(v: Vector3<f64>) -> Filter {
    let state = ImuState {
        t_ns: 0,
        world_from_body: liefuse::nalgebra::UnitQuaternion::identity(),
        pos_world_m: Vector3::zeros(),
        vel_world_mps: v,
        gyro_bias_rps: Vector3::zeros(),
        accel_bias_mps2: Vector3::zeros(),
    };
    let reading = ImuSample { t_ns: 0, gyr_body_rps: Vector3::zeros(), acc_body_mps2: Vector3::new(0.0, 0.0, 9.81) };
    new_filter(true, true, state, reading)
}

#[test]
fn zero_velocity_update_is_the_kalman_update_of_v_and_the_gyro_bias() {
    // With a diagonal prior the update is scalar per axis: v⁺ = v·σ_z²/(σ_v² + σ_z²), P⁺ = σ_v²σ_z²/(σ_v² + σ_z²),
    // and likewise for the bias measured by the mean gyro reading.
    let v = Vector3::new(0.008, -0.004, 0.002);
    let mut f = resting_filter(v);
    let gyro_mean = Vector3::new(0.01, -0.02, 0.005);
    let (sz, sb) = (0.005, 0.005);
    assert_eq!(f.zero_velocity_update(sz, Some((gyro_mean, sb))), Ok(true));
    let (pv, pb) = (0.01f64 * 0.01, 0.02f64 * 0.02);
    let s = f.imu_state();
    for i in 0..3 {
        assert!((s.vel_world_mps[i] - v[i] * sz * sz / (pv + sz * sz)).abs() < 1e-12);
        assert!((s.gyro_bias_rps[i] - gyro_mean[i] * pb / (pb + sb * sb)).abs() < 1e-12);
        let p = f.imu_covariance();
        assert!((p[(6 + i, 6 + i)] - pv * sz * sz / (pv + sz * sz)).abs() < 1e-15);
        assert!((p[(9 + i, 9 + i)] - pb * sb * sb / (pb + sb * sb)).abs() < 1e-15);
    }
    // Untouched blocks keep their variance.
    assert!((f.imu_covariance()[(0, 0)] - 0.02f64.powi(2)).abs() < 1e-15);
}

#[test]
fn zero_velocity_update_refuses_a_moving_body_and_bad_input() {
    // A body at 0.3 m/s with σ_v = 0.01 m/s is not at rest: the gate refuses, and nothing changes.
    let mut f = resting_filter(Vector3::new(0.3, 0.0, 0.0));
    let before = (*f.imu_state(), dense(&f));
    assert_eq!(f.zero_velocity_update(0.005, None), Ok(false));
    for sigma in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let expected = if sigma.is_finite() {
            MsckfError::NotPositive(Input::VelocitySigma)
        } else {
            MsckfError::NonFinite(Input::VelocitySigma)
        };
        assert_eq!(f.zero_velocity_update(sigma, None), Err(expected));
    }
    assert_eq!(
        f.zero_velocity_update(0.005, Some((Vector3::new(f64::NAN, 0.0, 0.0), 0.01))),
        Err(MsckfError::NonFinite(Input::StandstillGyro))
    );
    assert_eq!(
        f.zero_velocity_update(0.005, Some((Vector3::zeros(), 0.0))),
        Err(MsckfError::NotPositive(Input::StandstillGyroSigma))
    );
    assert_eq!(*f.imu_state(), before.0);
    assert_eq!(dense(&f), before.1);
}

#[test]
fn iterated_update_of_a_linear_measurement_stops_at_the_single_update() {
    // For rows that do not depend on the state (z = H·x + n), the second pass, given r = z − H·x₁ at the new
    // estimate, must reproduce the first pass's correction exactly (the offset x₁ ⊖ x̂ is booked right on every
    // block, rotations included), so the iteration stops there with the single update's state and covariance.
    let build = || filter_with_clones(true, true, 80, 3);
    let mut single = build();
    let mut iterated = build();
    let dim = single.dim();
    let mut r = rng(81);
    let rows = 40;
    let h = DMatrix::from_fn(rows, dim, |_, _| normal(&mut r));
    let res = DVector::from_fn(rows, |_, _| normal(&mut r) * 3.0); // large: the first pass is > 0.03
    let flat = |h: &DMatrix<f64>| -> Vec<f64> { (0..rows).flat_map(|i| (0..dim).map(move |j| h[(i, j)])).collect() };
    single.begin_update();
    single.add_rows(&flat(&h), res.as_slice());
    single.finish_update().unwrap();
    let settings = IterationConfig::default();
    iterated.begin_update();
    iterated.add_rows(&flat(&h), res.as_slice());
    assert_eq!(iterated.finish_iteration(&settings), Ok(false), "a large first correction is relinearised");
    // The correction the first pass applied, as the single update computed it: Δx = x_single ⊖ x̂.
    iterated.begin_update();
    let prior = build();
    let dx =
        liefuse::lie::so3::log(&(iterated.imu_state().world_from_body * prior.imu_state().world_from_body.inverse()));
    let dx_single =
        liefuse::lie::so3::log(&(single.imu_state().world_from_body * prior.imu_state().world_from_body.inverse()));
    assert!((dx - dx_single).norm() < 1e-12);
    // r at the new estimate: r₀ − H·Δx (Δx read from the single update's correction of every block).
    let delta = correction(&prior, &single);
    let r1 = &res - &h * &delta;
    iterated.add_rows(&flat(&h), r1.as_slice());
    assert_eq!(iterated.finish_iteration(&settings), Ok(true));
    assert!((dense(&iterated) - dense(&single)).amax() < 1e-12 * dense(&single).amax());
    let (a, b) = (iterated.imu_state(), single.imu_state());
    assert!((a.pos_world_m - b.pos_world_m).norm() < 1e-12 && a.world_from_body.angle_to(&b.world_from_body) < 1e-12);
    for (ca, cb) in iterated.clones().zip(single.clones()) {
        assert!((ca.world_from_body.translation.vector - cb.world_from_body.translation.vector).norm() < 1e-12);
        assert!(ca.world_from_body.rotation.angle_to(&cb.world_from_body.rotation) < 1e-12);
    }
}

#[test]
fn an_abandoned_iteration_returns_to_the_prior_mean() {
    let mut f = filter(true, true, 82);
    for k in 0..10 {
        step(&mut f, (k + 1) * 5_000_000);
    }
    f.augment(0).unwrap();
    let before = (*f.imu_state(), dense(&f));
    let dim = f.dim();
    // θ and p measured with 0.01 noise (rows of 100 against the unit noise), 0.5 away: a large correction.
    let h: Vec<f64> = (0..6 * dim).map(|i| if i % (dim + 1) == 0 { 100.0 } else { 0.0 }).collect();
    f.begin_update();
    f.add_rows(&h, &[50.0; 6]);
    assert_eq!(f.finish_iteration(&IterationConfig::default()), Ok(false));
    assert_ne!(*f.imu_state(), before.0);
    // Propagating instead of running the next pass drops the update: the mean is back at the prior (then
    // propagated) and the covariance never took the half-done update.
    let mut g = f.clone();
    g.abandon_update();
    assert_eq!(*g.imu_state(), before.0);
    assert_eq!(dense(&g), before.1);
    step(&mut f, 60_000_000);
    g.propagate(&reading(60_000_000)).unwrap();
    assert_eq!(*f.imu_state(), *g.imu_state());
}

/// `after ⊖ before` over the whole error state (IMU, calibration, clones), in the filter's layout.
fn correction(before: &Filter, after: &Filter) -> DVector<f64> {
    use liefuse::lie::so3::log;
    let mut d = DVector::zeros(after.dim());
    let (a, b) = (after.imu_state(), before.imu_state());
    let mut put = |at: usize, v: Vector3<f64>| d.rows_mut(at, 3).copy_from(&v);
    put(layout::THETA.start, log(&(a.world_from_body * b.world_from_body.inverse())));
    put(layout::POS.start, a.pos_world_m - b.pos_world_m);
    put(layout::VEL.start, a.vel_world_mps - b.vel_world_mps);
    put(layout::GYRO_BIAS.start, a.gyro_bias_rps - b.gyro_bias_rps);
    put(layout::ACCEL_BIAS.start, a.accel_bias_mps2 - b.accel_bias_mps2);
    let l = after.layout().clone();
    let (rot, trans) =
        (l.extrinsic_rotation.clone().expect("extrinsics"), l.extrinsic_translation.clone().expect("extrinsics"));
    put(rot.start, log(&(after.imu_from_cam().rotation * before.imu_from_cam().rotation.inverse())));
    put(trans.start, after.imu_from_cam().translation.vector - before.imu_from_cam().translation.vector);
    for (k, (ca, cb)) in after.clones().zip(before.clones()).enumerate() {
        put(l.clone_theta(k).start, log(&(ca.world_from_body.rotation * cb.world_from_body.rotation.inverse())));
        put(l.clone_pos(k).start, ca.world_from_body.translation.vector - cb.world_from_body.translation.vector);
    }
    d[l.time_offset.expect("time offset")] = after.time_offset_s() - before.time_offset_s();
    d
}

/// Two filters started 2 m uncertain in position (above the gauge's trigger), one keeping the global translation
/// in its working covariance, with `clones` clones taken 50 ms apart.
fn gauge_pair(clones: u64) -> (Filter, Filter) {
    let state = random_state(91);
    let cam = PinholeRadTan { fx: 450.0, fy: 450.0, cx: 370.0, cy: 240.0, distortion: [0.0; 4] };
    let std = InitialStd { orientation_rad: 0.02, position_m: 2.0, ..InitialStd::openvins_sim() };
    let make = |gauge: bool| {
        let config = MsckfConfig { translation_gauge: gauge, ..config(true, true) };
        let mut f = Filter::new(config, cam, Isometry3::identity(), 0.0, state, &std).unwrap();
        f.propagate(&reading(0)).unwrap();
        for c in 0..clones {
            for k in 0..10 {
                step(&mut f, (c as i64 * 10 + k + 1) * 5_000_000);
            }
            f.augment(c).unwrap();
        }
        f
    };
    (make(true), make(false))
}

/// Random rows that do not see the global translation: `H·N = 0` (each axis's entries over the position blocks
/// sum to zero), as every visual row after the null-space projection.
fn rows_blind_to_translation(f: &Filter, rows: usize, seed: u64) -> DMatrix<f64> {
    let dim = f.dim();
    let mut r = rng(seed);
    let mut h = DMatrix::from_fn(rows, dim, |_, _| normal(&mut r));
    let blocks: Vec<usize> =
        std::iter::once(layout::POS.start).chain((0..f.clone_count()).map(|i| f.layout().clone_pos(i).start)).collect();
    for i in 0..rows {
        for axis in 0..3 {
            let mean = blocks.iter().map(|b| h[(i, b + axis)]).sum::<f64>() / blocks.len() as f64;
            for b in &blocks {
                h[(i, b + axis)] -= mean;
            }
        }
    }
    h
}

fn flat_rows(h: &DMatrix<f64>) -> Vec<f64> {
    (0..h.nrows()).flat_map(|i| (0..h.ncols()).map(move |j| h[(i, j)])).collect()
}

#[test]
fn the_translation_gauge_changes_the_working_covariance_only() {
    // Module `gauge`: P = P_r + N·Σ_t·Nᵀ. With and without it the reported covariance and the estimates agree
    // through propagation, clones, updates that cannot see the translation, marginalisation and a position fix
    // (which puts Σ_t back), while P_r's position variance drops to the kept 0.01 m² plus the relative part.
    let (mut with, mut without) = gauge_pair(4);
    let agree = |a: &Filter, b: &Filter, what: &str| {
        let (pa, pb) = (dense(a), dense(b));
        assert!((&pa - &pb).amax() < 1e-9 * pb.amax(), "{what}: covariance differs by {:e}", (&pa - &pb).amax());
        let (sa, sb) = (a.imu_state(), b.imu_state());
        assert!((sa.pos_world_m - sb.pos_world_m).norm() < 1e-9, "{what}: position");
        assert!(sa.world_from_body.angle_to(&sb.world_from_body) < 1e-9, "{what}: orientation");
        for (ca, cb) in a.clones().zip(b.clones()) {
            assert!((ca.world_from_body.translation.vector - cb.world_from_body.translation.vector).norm() < 1e-9);
        }
    };
    agree(&with, &without, "after the clones");
    let sigma = with.state().translation_gauge;
    assert!(sigma.symmetric_eigenvalues().min() > 1.0, "moved out {sigma}");
    assert_eq!(without.state().translation_gauge, liefuse::nalgebra::Matrix3::zeros());
    let working = with.working_covariance();
    for i in layout::POS {
        assert!(working[(i, i)] < 0.02 && working[(i, i)] > 0.0, "P_r position variance {}", working[(i, i)]);
    }
    // P_r stays positive definite.
    let dim = with.dim();
    let p_r = DMatrix::from_fn(dim, dim, |i, j| working[(i, j)]);
    assert!(p_r.symmetric_eigenvalues().min() > -1e-15 * p_r.amax());
    // Updates blind to the translation: each filter keeps its form, and they agree.
    let h = rows_blind_to_translation(&with, 30, 92);
    let mut r = rng(93);
    let res: Vec<f64> = (0..30).map(|_| 0.1 * normal(&mut r)).collect();
    for f in [&mut with, &mut without] {
        f.begin_update();
        f.add_rows(&flat_rows(&h), &res);
        f.finish_update().unwrap();
    }
    agree(&with, &without, "after an update blind to the translation");
    assert_eq!(with.state().translation_gauge, sigma);
    for f in [&mut with, &mut without] {
        f.marginalize_oldest();
        for k in 0..10 {
            step(f, 200_000_000 + (k + 1) * 5_000_000);
        }
        f.augment(10).unwrap();
        assert!(f.zero_velocity_update(5.0, None).unwrap());
    }
    agree(&with, &without, "after marginalisation, propagation, a clone and a zero-velocity update");
    // A position fix sees the translation: Σ_t goes back first, and the update is the same.
    let dim = with.dim();
    let mut fix = DMatrix::zeros(3, dim);
    for i in 0..3 {
        fix[(i, layout::POS.start + i)] = 1.0;
    }
    for f in [&mut with, &mut without] {
        f.begin_update();
        f.add_rows(&flat_rows(&fix), &[0.3, -0.2, 0.1]);
        f.finish_update().unwrap();
    }
    assert_eq!(with.state().translation_gauge, liefuse::nalgebra::Matrix3::zeros());
    agree(&with, &without, "after a position fix");
}

#[test]
fn the_standard_form_update_equals_the_textbook_update_by_blocks() {
    // `joseph_form = false`: S's lower triangle and P − YᵀY by column blocks of 32, S factorised by blocks, Y = L⁻¹Xᵀ
    // solved by blocks of rows. With 10 clones (dim 82) and 120 random rows the compressed system has 67 rows:
    // three blocks, so every block path runs. The posterior equals the textbook update to 1e-9 relative, exactly
    // symmetric, and the Joseph form's to the same precision.
    type Big = Msckf<f64, 10, 82>;
    let make = |joseph_form: bool| {
        let cam = PinholeRadTan { fx: 450.0, fy: 450.0, cx: 370.0, cy: 240.0, distortion: [0.0; 4] };
        let config = MsckfConfig { joseph_form, ..config(true, true) };
        let mut f =
            Big::new(config, cam, Isometry3::identity(), 0.0, random_state(81), &InitialStd::openvins_sim()).unwrap();
        f.propagate(&reading(0)).unwrap();
        for c in 0..10u64 {
            for k in 0..10 {
                f.propagate(&reading((c as i64 * 10 + k + 1) * 5_000_000)).unwrap();
            }
            f.augment(c).unwrap();
        }
        f
    };
    let dense = |f: &Big| -> DMatrix<f64> { f.covariance().view((0, 0), (f.dim(), f.dim())).into_owned() };
    let (mut standard, mut joseph) = (make(false), make(true));
    let p = dense(&standard);
    let dim = p.nrows();
    assert_eq!(dim, 82);
    let mut r = rng(82);
    let rows = 120;
    let h = DMatrix::from_fn(rows, dim, |_, j| if j >= 15 { normal(&mut r) } else { 0.0 });
    let res = DVector::from_fn(rows, |_, _| normal(&mut r) * 0.1);
    let s = &h * &p * h.transpose() + DMatrix::identity(rows, rows);
    let k = &p * h.transpose() * s.clone().try_inverse().unwrap();
    let p_ref = &p - &k * &s * k.transpose();
    let buf: Vec<f64> = (0..rows).flat_map(|i| (0..dim).map(move |j| (i, j))).map(|(i, j)| h[(i, j)]).collect();
    for f in [&mut standard, &mut joseph] {
        f.begin_update();
        f.add_rows(&buf, res.as_slice());
        f.finish_update().unwrap();
    }
    let (p_s, p_j) = (dense(&standard), dense(&joseph));
    assert!((&p_s - &p_ref).amax() < 1e-9 * p.amax(), "{:e}", (&p_s - &p_ref).amax());
    assert!((&p_s - &p_j).amax() < 1e-9 * p.amax(), "{:e}", (&p_s - &p_j).amax());
    assert_eq!(p_s, p_s.transpose());
    let moved = |f: &Big| f.clones().next().unwrap().world_from_body.translation.vector;
    assert!((moved(&standard) - moved(&joseph)).norm() < 1e-12);
}

/// The covariance stepped once for a run of samples (`Msckf::propagate_samples`) is the one stepped sample by
/// sample, with and without the IMU shape estimated, and the mean is the same to the bit; a refused sample in the
/// run leaves the samples before it applied.
#[test]
fn a_run_of_samples_propagates_as_its_samples_one_by_one() {
    type Big = Msckf<f64, 4, 80>;
    let dense = |f: &Big| -> DMatrix<f64> { f.covariance().view((0, 0), (f.dim(), f.dim())).into_owned() };
    for estimate_imu_shape in [false, true] {
        let mut r = rng(91);
        let mut shape = liefuse::msckf::imu_shape::ImuShape::identity();
        shape.add(&(0..27).map(|_| normal(&mut r) * 0.01).collect::<Vec<_>>());
        let config = MsckfConfig { estimate_imu_shape, imu_shape: Some(shape), ..config(true, true) };
        let cam = PinholeRadTan { fx: 450.0, fy: 450.0, cx: 370.0, cy: 240.0, distortion: [0.0; 4] };
        let mut f =
            Big::new(config, cam, Isometry3::identity(), 0.0, random_state(91), &InitialStd::openvins_sim()).unwrap();
        let readings: Vec<ImuSample<f64>> = (0..=60)
            .map(|k| ImuSample {
                t_ns: k * 2_500_000,
                gyr_body_rps: normal3(&mut r) * 0.5,
                acc_body_mps2: normal3(&mut r) + Vector3::new(0.0, 0.0, 9.8),
            })
            .collect();
        for (k, s) in readings[..=30].iter().enumerate() {
            f.propagate(s).unwrap();
            if k == 15 || k == 30 {
                f.augment(k as u64).unwrap();
            }
        }
        let (mut one, mut run) = (f.clone(), f.clone());
        for s in &readings[31..] {
            one.propagate(s).unwrap();
        }
        assert_eq!(run.propagate_samples(readings[31..].iter().copied()), (30, Ok(())));
        assert_eq!(one.imu_state(), run.imu_state());
        let (a, b) = (dense(&one), dense(&run));
        assert!((&a - &b).abs().max() <= 1e-12 * a.abs().max(), "{}", (&a - &b).abs().max());
        assert_ne!(dense(&f), a);
        let mut bad = readings[31..].to_vec();
        bad[10].gyr_body_rps.x = f64::NAN;
        let (mut part, mut ten) = (f.clone(), f.clone());
        assert_eq!(part.propagate_samples(bad.iter().copied()), (10, Err(MsckfError::NonFinite(Input::Gyroscope))));
        for s in &readings[31..41] {
            ten.propagate(s).unwrap();
        }
        assert_eq!(part.imu_state(), ten.imu_state());
        let (a, b) = (dense(&ten), dense(&part));
        assert!((&a - &b).abs().max() <= 1e-12 * a.abs().max());
    }
}

/// A refused sample leaves an iterated update in progress as it was (the state bit-identical, the mean at the
/// iterate); a sample that is taken drops it (the mean back at the prior before it steps).
#[test]
fn a_refused_sample_leaves_an_update_in_progress_as_it_was() {
    let mut f = filter_with_clones(true, true, 75, 3);
    let dim = f.dim();
    let mut r = rng(76);
    let h: Vec<f64> = (0..10 * dim).map(|k| if k % dim >= 15 { normal(&mut r) } else { 0.0 }).collect();
    let res: Vec<f64> = (0..10).map(|_| normal(&mut r) * 0.1).collect();
    let prior = f.state().clone();
    f.begin_update();
    f.add_rows(&h, &res);
    let settings = IterationConfig { max_iterations: 3, relinearize_above: 0.0, ..IterationConfig::default() };
    assert_eq!(f.finish_iteration(&settings), Ok(false));
    let during = f.state().clone();
    assert_ne!(during.mean, prior.mean, "the iterate has moved");
    let t = f.imu_state().t_ns + 5_000_000;
    let nan = ImuSample { t_ns: t, gyr_body_rps: Vector3::new(f64::NAN, 0.0, 0.0), ..reading(t) };
    assert_eq!(f.propagate(&nan), Err(MsckfError::NonFinite(Input::Gyroscope)));
    assert_eq!(*f.state(), during);
    assert_eq!(f.propagate_samples([nan, reading(t)]), (0, Err(MsckfError::NonFinite(Input::Gyroscope))));
    assert_eq!(*f.state(), during);
    let mut g = f.clone();
    g.propagate(&reading(t)).unwrap();
    let mut h0 = Filter::clone(&f);
    h0.set_state(&prior).unwrap();
    h0.propagate(&reading(t)).unwrap();
    assert_eq!(g.imu_state(), h0.imu_state(), "the update was dropped: the step from the prior");
}
