//! The MSCKF estimator `Vio` as a user holds it: its state read and restored exactly, every refused input leaving
//! it unchanged, its settings checked, the bounded update, and f32 against f64 on the same noisy data.

use liefuse::imu::ImuSample;
use liefuse::msckf::filter::{Input, MsckfError};
use liefuse::msckf::vio::{FeatureObservation, Frame, Vio, VioConfig, VioError, VioStart};
use liefuse::nalgebra::{Isometry3, Vector2, Vector3};
use liefuse::vio::files::Dataset;
use liefuse::vio::run::{groundtruth_at, run, Precision, RunOptions};
use liefuse::vio::sim::{simulate, SimConfig};
use liefuse::vio::spline::read_trajectory;

type SmallVio = Vio<f64, 8, 70, 256>;

/// `seconds` of simulated EuRoC V1_01 (tests/data/trajectories), seeded.
fn dataset(seconds: f64, seed: u64) -> Dataset {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/trajectories/euroc_mav_V1_01_easy.txt");
    let traj = read_trajectory(&path).unwrap();
    let t0 = traj[0].t_s;
    let short: Vec<_> = traj.into_iter().filter(|p| p.t_s < t0 + seconds).collect();
    simulate(&short, &SimConfig::default(), seed).unwrap().dataset
}

/// The settings `run` would use for a window of 7 (8 clones), and the start at the first ground-truth row.
fn setup(d: &Dataset) -> (VioConfig<f64>, VioStart<f64>, usize) {
    let options = RunOptions { window: 7, ..RunOptions::default() };
    let config = options.vio_config(d);
    let gt = d.groundtruth.as_ref().unwrap();
    let k = d.imu.partition_point(|s| s.t_ns < gt[0].t_ns);
    let first = groundtruth_at(gt, d.imu[k].t_ns).unwrap();
    let imu = liefuse::msckf::propagation::ImuState {
        t_ns: d.imu[k].t_ns,
        world_from_body: first.world_from_body.rotation,
        pos_world_m: first.world_from_body.translation.vector,
        vel_world_mps: first.vel_world_mps,
        gyro_bias_rps: first.gyro_bias_rps,
        accel_bias_mps2: first.accel_bias_mps2,
    };
    let start = VioStart { imu, imu_from_cam: d.camera.imu_from_cam, time_offset_s: d.camera.time_offset_s };
    (config, start, k)
}

/// Feeds frames `frames` of `d` (and the IMU up to the first sample after each); `next` is the next IMU sample.
fn feed<const N: usize, const D: usize, const M: usize>(
    vio: &mut Vio<f64, N, D, M>,
    d: &Dataset,
    frames: std::ops::Range<usize>,
    next: &mut usize,
) -> Vec<(i64, Isometry3<f64>)> {
    let mut out = Vec::new();
    for frame in &d.frames[frames] {
        let t_img = vio.image_time_ns(frame.t_cam_ns);
        if t_img <= vio.imu_state().t_ns {
            continue;
        }
        while *next < d.imu.len() && (*next == 0 || d.imu[*next - 1].t_ns <= t_img) {
            vio.propagate(&d.imu[*next]).unwrap();
            *next += 1;
        }
        vio.update_frame(&frame.as_frame()).unwrap();
        let s = vio.imu_state();
        out.push((s.t_ns, Isometry3::from_parts(s.pos_world_m.into(), s.world_from_body)));
    }
    out
}

#[test]
fn a_restored_state_continues_exactly() {
    on_a_large_stack(restored_state_continues);
}

/// `seconds` of simulated V1_01 (seeded) with an estimator fed its first half: the data, the settings, the
/// estimator, its next IMU sample and the first frame of the second half.
fn half_way(seconds: f64, seed: u64) -> (Dataset, VioConfig<f64>, Box<SmallVio>, usize, usize) {
    let d = dataset(seconds, seed);
    let (config, start, k) = setup(&d);
    let mut a: Box<SmallVio> = Box::new(Vio::new(config, &start).unwrap());
    let mut next = k;
    let half = d.frames.len() / 2;
    feed(&mut a, &d, 0..half, &mut next);
    (d, config, a, next, half)
}

fn restored_state_continues() {
    // VQF's test_setState for the MSCKF: split a run in two, read the state in the middle, build a new estimator
    // from it, and both halves continue bit for bit alike (window, tracks, IMU buffer, standstill memory).
    let (d, config, mut a, mut next_a, half) = half_way(8.0, 5);
    let mut b: Box<SmallVio> = Box::new(Vio::with_state(config, &a.state()).unwrap());
    let mut next_b = next_a;
    assert!(b.state() == a.state(), "the restored state differs");
    let rest_a = feed(&mut a, &d, half..d.frames.len(), &mut next_a);
    let rest_b = feed(&mut b, &d, half..d.frames.len(), &mut next_b);
    assert!(rest_a.len() > 20);
    assert_eq!(rest_a, rest_b);
    assert!(a.state() == b.state(), "the states diverged");
}

/// Runs `f` on a thread with a 64 MiB stack: states of a few hundred KB are built and copied on the stack when they
/// are deserialized and restored, more than a test thread's 2 MiB holds in a debug build.
fn on_a_large_stack(f: impl FnOnce() + Send) {
    std::thread::scope(|s| {
        let t = std::thread::Builder::new().stack_size(64 << 20).spawn_scoped(s, f).unwrap();
        t.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
    });
}

#[test]
fn a_state_survives_serialization_and_continues_exactly() {
    on_a_large_stack(state_through_json);
}

fn state_through_json() {
    // The state through serde (JSON here; any format): written mid-run, read back, and the estimator built from it
    // continues bit for bit as the original (f64 values round-trip exactly through serde_json).
    let (d, config, mut a, mut next_a, half) = half_way(5.0, 4);
    let json = serde_json::to_string(&a.state()).unwrap();
    let state: liefuse::msckf::vio::VioState<f64, 8, 70, 256> = serde_json::from_str(&json).unwrap();
    assert!(state == a.state(), "the state read back differs");
    let config_json = serde_json::to_string(&config).unwrap();
    let config_back: VioConfig<f64> = serde_json::from_str(&config_json).unwrap();
    assert_eq!(config_back, config);
    let mut b: Box<SmallVio> = Box::new(Vio::with_state(config_back, &state).unwrap());
    let mut next_b = next_a;
    assert_eq!(
        feed(&mut a, &d, half..d.frames.len(), &mut next_a),
        feed(&mut b, &d, half..d.frames.len(), &mut next_b)
    );
    // A truncated or altered state is an error, not a panic.
    assert!(serde_json::from_str::<liefuse::msckf::vio::VioState<f64, 8, 70, 256>>(&json[..json.len() / 2]).is_err());
    let fewer_clones = json.replacen("\"clones\":[", "\"clones\":[null,", 1);
    assert!(serde_json::from_str::<liefuse::msckf::vio::VioState<f64, 8, 70, 256>>(&fewer_clones).is_err());
    // A state that parses but could not have come from this estimator is refused, whatever field is off.
    type State = liefuse::msckf::vio::VioState<f64, 8, 70, 256>;
    let refused = |edit: &dyn Fn(&mut State)| {
        let mut bad: State = serde_json::from_str(&json).unwrap();
        edit(&mut bad);
        match SmallVio::with_state(config, &bad).map(|_| ()) {
            Err(VioError::InvalidState(what)) => what,
            Err(e) => panic!("unexpected error {e}"),
            Ok(_) => panic!("an invalid state was accepted"),
        }
    };
    assert_eq!(refused(&|s| s.policy.n_tracks = 100_000), "a count exceeds its capacity");
    assert_eq!(refused(&|s| s.policy.n_imu = 100_000), "a count exceeds its capacity");
    assert_eq!(refused(&|s| s.policy.imu_applied = s.policy.n_imu + 1), "a count exceeds its capacity");
    assert_eq!(
        refused(&|s| s.policy.tracks[0].len = 0),
        "a track has no observations, too many, a future clone or a non-finite pixel"
    );
    assert_eq!(refused(&|s| s.filter.n_clones = 8), "the clones present do not match n_clones");
    assert_eq!(
        refused(&|s| s.filter.cov[(0, 1)] += 1e-9),
        "the covariance is not finite, symmetric and zero outside its used block"
    );
    assert_eq!(
        refused(&|s| s.filter.cov[(69, 69)] = 1.0),
        "the covariance is not finite, symmetric and zero outside its used block"
    );
    assert_eq!(
        refused(&|s| s.filter.translation_gauge[(0, 0)] = -1.0),
        "the translation gauge is not finite, symmetric and positive semi-definite"
    );
    assert_eq!(
        refused(&|s| s.filter.translation_gauge[(0, 1)] = 1e-3),
        "the translation gauge is not finite, symmetric and positive semi-definite"
    );
    // A state saved before the gauge existed reads with none.
    let old = json.replace(",\"translation_gauge\":[0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0]", "");
    assert!(old.len() < json.len(), "the saved state names its (zero) translation gauge");
    assert_eq!(serde_json::from_str::<State>(&old).unwrap(), serde_json::from_str::<State>(&json).unwrap());
    assert_eq!(
        refused(&|s| s.filter.mean.imu.pos_world_m.x = f64::NAN),
        "the mean is not finite or a quaternion is not of unit norm"
    );
    // A camera model in a state whose filter does not estimate it (and the reverse) is refused.
    assert_eq!(
        refused(&|s| s.filter.mean.intrinsics = Some(liefuse::msckf::vio::VioConfig::<f64>::default().camera)),
        "the camera model is estimated in one of the filter and the state, not in both"
    );
    assert_eq!(
        refused(&|s| s.policy.next_clone_id = 0),
        "a track has no observations, too many, a future clone or a non-finite pixel"
    );
}

#[test]
fn refused_inputs_leave_the_estimator_unchanged() {
    let d = dataset(3.0, 6);
    let (config, start, k) = setup(&d);
    let mut vio: Box<SmallVio> = Box::new(Vio::new(config, &start).unwrap());
    let mut next = k;
    feed(&mut vio, &d, 0..15, &mut next);
    let before = vio.state();
    let last = d.imu[next - 1];
    // IMU: time going backwards or standing still, NaN and infinite readings.
    let back = ImuSample { t_ns: last.t_ns - 1, ..last };
    assert_eq!(
        vio.propagate(&back),
        Err(VioError::ImuTimeNotIncreasing { previous_ns: last.t_ns, t_ns: last.t_ns - 1 })
    );
    assert!(matches!(vio.propagate(&last), Err(VioError::ImuTimeNotIncreasing { .. })));
    let nan = ImuSample { t_ns: last.t_ns + 1, gyr_body_rps: Vector3::new(f64::NAN, 0.0, 0.0), ..last };
    assert_eq!(vio.propagate(&nan), Err(VioError::Filter(MsckfError::NonFinite(Input::Gyroscope))));
    let inf = ImuSample { t_ns: last.t_ns + 1, acc_body_mps2: Vector3::new(0.0, 0.0, f64::INFINITY), ..last };
    assert_eq!(vio.propagate(&inf), Err(VioError::Filter(MsckfError::NonFinite(Input::Accelerometer))));
    // Beyond the sensor's range (a gyro reading of 1e30 rad/s is not a rate), and a gap.
    let huge = ImuSample { t_ns: last.t_ns + 1, gyr_body_rps: Vector3::new(1e30, 0.0, 0.0), ..last };
    assert_eq!(vio.propagate(&huge), Err(VioError::Saturated(Input::Gyroscope)));
    let hard = ImuSample { t_ns: last.t_ns + 1, acc_body_mps2: Vector3::new(0.0, -200.0, 0.0), ..last };
    assert_eq!(vio.propagate(&hard), Err(VioError::Saturated(Input::Accelerometer)));
    let late = ImuSample { t_ns: last.t_ns + 100_000_001, ..last };
    assert_eq!(vio.propagate(&late), Err(VioError::ImuGap { previous_ns: last.t_ns, t_ns: last.t_ns + 100_000_001 }));
    // Images: a NaN pixel, a feature twice, an image older than the estimate, an image ahead of the IMU.
    let obs = |id: u64, u: f64| FeatureObservation { feature_id: id, uv_px: Vector2::new(u, 100.0) };
    let t_cam = d.frames[15].t_cam_ns;
    let pixels = [obs(1, 10.0), obs(2, f64::NAN)];
    let frame = Frame { t_cam_ns: t_cam, observations: &pixels };
    assert_eq!(vio.update_frame(&frame), Err(VioError::NonFinitePixel { feature_id: 2 }));
    let twice = [obs(3, 10.0), obs(4, 20.0), obs(3, 30.0)];
    let frame = Frame { t_cam_ns: t_cam, observations: &twice };
    assert_eq!(vio.update_frame(&frame), Err(VioError::DuplicateFeature { feature_id: 3 }));
    let good = [obs(5, 10.0)];
    let old = Frame { t_cam_ns: d.frames[3].t_cam_ns, observations: &good };
    assert!(matches!(vio.update_frame(&old), Err(VioError::FrameNotAfterState { .. })));
    let ahead = Frame { t_cam_ns: last.t_ns + 1_000_000_000, observations: &good };
    assert!(matches!(vio.update_frame(&ahead), Err(VioError::ImuNotAhead { latest_ns: Some(_), .. })));
    assert!(vio.state() == before, "a refused input changed the state");
    // And it goes on as if nothing had been offered.
    assert!(!feed(&mut vio, &d, 15..d.frames.len(), &mut next).is_empty());
}

#[test]
fn settings_out_of_range_name_their_field() {
    let d = dataset(1.0, 7);
    let (config, start, _) = setup(&d);
    let field = |c: VioConfig<f64>| match SmallVio::new(c, &start) {
        Err(VioError::Config(e)) => e.field,
        other => panic!("expected a configuration error, got {:?}", other.err()),
    };
    assert_eq!(field(VioConfig { window: 8, ..config }), "window");
    assert_eq!(field(VioConfig { window: 1, ..config }), "window");
    assert_eq!(field(VioConfig { min_track_length: 1, ..config }), "min_track_length");
    assert_eq!(field(VioConfig { first_update_clones: Some(9), ..config }), "first_update_clones");
    assert_eq!(field(VioConfig { max_tracks_per_update: Some(0), ..config }), "max_tracks_per_update");
    let mut c = config;
    c.msckf.imu_noise.gyro_noise_density = -1.0;
    assert_eq!(field(c), "gyro_noise_density");
    let mut c = config;
    c.camera.fx = f64::NAN;
    assert_eq!(field(c), "camera.fx");
    let mut c = config;
    c.initial_std.time_offset_s = 0.0;
    assert_eq!(field(c), "initial_std.time_offset_s");
}

#[test]
fn a_bounded_update_uses_at_most_its_tracks_and_carries_the_rest() {
    // 20 s of V1_01 with at most 20 tracks per update (an image ends about 10 tracks, and more after a turn): no
    // update takes more, the rest are carried (forced ones losing their oldest pixel), and the run stays
    // consistent with its covariance (average NEES below the χ²(3) 99% quantile, 11.34).
    let d = dataset(20.0, 8);
    let options = RunOptions { max_tracks_per_update: Some(20), ..RunOptions::default() };
    let bounded = run(&d, &options).unwrap();
    let carried: usize = bounded.reports.iter().map(|r| r.tracks_carried).sum();
    assert!(bounded.reports.iter().all(|r| r.stats.tracks <= 20));
    assert!(carried > 0, "the bound never bit");
    assert!(bounded.nees_position < 11.34 && bounded.nees_orientation < 11.34, "{bounded:?}");
    let all = run(&d, &RunOptions::default()).unwrap();
    assert!(all.reports.iter().any(|r| r.stats.tracks > 20));
    println!(
        "bounded: {:.3} m / {:.3}°, carried {carried}; unbounded {:.3} m / {:.3}°",
        bounded.position_rmse_m, bounded.orientation_rmse_deg, all.position_rmse_m, all.orientation_rmse_deg
    );
}

#[test]
fn f32_follows_f64_on_the_firmware_data() {
    // The firmware's configuration (f32, 8 clones) against f64 on the firmware's data (tests/data/vio_v1_01_excerpt,
    // 6 s of simulated noisy flight): the two final estimates differ by less than half the f64 filter's own
    // standard deviation, in position and in orientation. Rounding at 6e-8 relative is amplified by the updates'
    // conditioning and can flip a χ² gate decision (a track used by one and not the other), so the two do not
    // agree to rounding; but both are estimates of the same posterior, and a difference below σ/2 puts each well
    // inside the other's 1σ region: statistically, a user cannot tell them apart.
    let d =
        Dataset::read(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/vio_v1_01_excerpt")).unwrap();
    let (config, start, k) = setup(&d);
    let mut f64_vio: Box<SmallVio> = Box::new(Vio::new(config, &start).unwrap());
    let mut next = k;
    let est64 = feed(&mut f64_vio, &d, 0..d.frames.len(), &mut next);
    let cast = |c: VioConfig<f64>| -> VioConfig<f32> {
        let to = |x: f64| x as f32;
        let m = c.msckf;
        VioConfig {
            msckf: liefuse::msckf::filter::MsckfConfig {
                imu_noise: m.imu_noise.cast(),
                gravity_mps2: to(m.gravity_mps2),
                pixel_noise_px: to(m.pixel_noise_px),
                estimate_extrinsics: m.estimate_extrinsics,
                extrinsic_rotation_fixed: m.extrinsic_rotation_fixed,
                estimate_time_offset: m.estimate_time_offset,
                estimate_intrinsics: m.estimate_intrinsics,
                estimate_distortion: m.estimate_distortion,
                estimate_imu_shape: m.estimate_imu_shape,
                imu_shape: m.imu_shape.map(|s| s.cast()),
                chi2_gate: m.chi2_gate,
                triangulation: liefuse::msckf::measurement::TriangulationConfig::default(),
                first_estimate_jacobians: m.first_estimate_jacobians,
                translation_gauge: m.translation_gauge,
                joseph_form: m.joseph_form,
                landmark_parametrization: m.landmark_parametrization,
                rolling_shutter: m.rolling_shutter.map(|r| r.cast()),
            },
            camera: liefuse::camera::PinholeRadTan {
                fx: to(c.camera.fx),
                fy: to(c.camera.fy),
                cx: to(c.camera.cx),
                cy: to(c.camera.cy),
                distortion: c.camera.distortion.map(to),
            },
            initial_std: liefuse::msckf::filter::InitialStd::openvins_sim(),
            window: c.window,
            min_track_length: c.min_track_length,
            iteration: liefuse::msckf::filter::IterationConfig::default(),
            zero_velocity: Some(liefuse::msckf::vio::ZeroVelocityConfig::default()),
            first_update_clones: c.first_update_clones,
            max_gyro_rps: to(c.max_gyro_rps),
            max_acc_mps2: to(c.max_acc_mps2),
            max_imu_interval_s: to(c.max_imu_interval_s),
            max_tracks_per_update: c.max_tracks_per_update,
            max_landmarks: c.max_landmarks,
            landmark_refusals: c.landmark_refusals,
            max_landmark_updates: c.max_landmark_updates,
        }
    };
    let s = start.imu;
    let v3 = |v: Vector3<f64>| v.cast::<f32>();
    let start32 = VioStart {
        imu: liefuse::msckf::propagation::ImuState {
            t_ns: s.t_ns,
            world_from_body: s.world_from_body.cast(),
            pos_world_m: v3(s.pos_world_m),
            vel_world_mps: v3(s.vel_world_mps),
            gyro_bias_rps: v3(s.gyro_bias_rps),
            accel_bias_mps2: v3(s.accel_bias_mps2),
        },
        imu_from_cam: start.imu_from_cam.cast(),
        time_offset_s: start.time_offset_s as f32,
    };
    let mut vio32: Box<Vio<f32, 8, 70, 256>> = Box::new(Vio::new(cast(config), &start32).unwrap());
    let mut next = k;
    let mut obs = Vec::new();
    for frame in &d.frames {
        let t_img = vio32.image_time_ns(frame.t_cam_ns);
        if t_img <= vio32.imu_state().t_ns {
            continue;
        }
        while next < d.imu.len() && (next == 0 || d.imu[next - 1].t_ns <= t_img) {
            let r = d.imu[next];
            let sample =
                ImuSample { t_ns: r.t_ns, gyr_body_rps: v3(r.gyr_body_rps), acc_body_mps2: v3(r.acc_body_mps2) };
            vio32.propagate(&sample).unwrap();
            next += 1;
        }
        obs.clear();
        obs.extend(
            frame.observations.iter().map(|o| FeatureObservation { feature_id: o.feature_id, uv_px: o.uv_px.cast() }),
        );
        vio32.update_frame(&Frame { t_cam_ns: frame.t_cam_ns, observations: &obs }).unwrap();
    }
    let (s32, s64) = (vio32.imu_state(), f64_vio.imu_state());
    assert_eq!(est64.last().map(|e| e.0), Some(s64.t_ns));
    let e_pos = (s32.pos_world_m.cast::<f64>() - s64.pos_world_m).norm();
    let e_rot = s32.world_from_body.cast::<f64>().angle_to(&s64.world_from_body);
    let p = f64_vio.filter().imu_covariance();
    let sigma_pos = (p[(3, 3)] + p[(4, 4)] + p[(5, 5)]).sqrt();
    let sigma_rot = (p[(0, 0)] + p[(1, 1)] + p[(2, 2)]).sqrt();
    println!(
        "f32 vs f64: position {e_pos:.2e} m (σ {sigma_pos:.3e} m), orientation {e_rot:.2e} rad (σ {sigma_rot:.3e})"
    );
    assert!(e_pos < 0.5 * sigma_pos && e_rot < 0.5 * sigma_rot);
}

mod hostile_calls {
    //! Arbitrary call sequences: times anywhere (backwards, equal, huge gaps), readings of any bit pattern, images
    //! with NaN, duplicate or unknown features, at any time. Each call either errs and leaves the state exactly as
    //! it was, or succeeds with a finite state, a unit quaternion and a symmetric covariance with a non-negative
    //! diagonal.
    use super::*;
    use proptest::prelude::*;

    type Tiny = Vio<f64, 4, 46, 16>;

    #[derive(Debug, Clone)]
    enum Call {
        Imu { dt_ns: i64, gyr: [f64; 3], acc: [f64; 3] },
        Image { dt_ns: i64, pixels: Vec<(u64, f64, f64)> },
    }

    fn value() -> impl Strategy<Value = f64> {
        prop_oneof![
            8 => -20.0..20.0f64,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(1e30),
            1 => any::<f64>(),
        ]
    }

    fn call() -> impl Strategy<Value = Call> {
        prop_oneof![
            6 => (-1_000_000i64..20_000_000, [value(), value(), value()], [value(), value(), value()])
                .prop_map(|(dt_ns, gyr, acc)| Call::Imu { dt_ns, gyr, acc }),
            1 => (-50_000_000i64..200_000_000, proptest::collection::vec((0u64..24, 0.0..752.0f64, value()), 0..24))
                .prop_map(|(dt_ns, pixels)| Call::Image { dt_ns, pixels }),
        ]
    }

    fn healthy(vio: &Tiny) -> bool {
        let s = vio.imu_state();
        let q = s.world_from_body.quaternion();
        let p = vio.filter().covariance();
        let p = p.view((0, 0), (vio.filter().dim(), vio.filter().dim()));
        let symmetric = (0..p.nrows()).all(|i| (0..i).all(|j| p[(i, j)] == p[(j, i)]));
        let finite = s.pos_world_m.iter().chain(s.vel_world_mps.iter()).chain(p.iter()).all(|v| v.is_finite());
        finite && (q.norm() - 1.0).abs() < 1e-9 && symmetric && (0..p.nrows()).all(|i| p[(i, i)] >= 0.0)
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(0x5eed_0013),
            cases: 64,
            failure_persistence: None,
            ..ProptestConfig::default()
        })]
        #[test]
        fn every_call_errs_without_a_trace_or_leaves_a_healthy_state(calls in proptest::collection::vec(call(), 1..120)) {
            let config = VioConfig::<f64> { window: 3, ..VioConfig::default() };
            let imu = liefuse::msckf::propagation::ImuState {
                t_ns: 0,
                world_from_body: liefuse::nalgebra::UnitQuaternion::identity(),
                pos_world_m: Vector3::zeros(),
                vel_world_mps: Vector3::zeros(),
                gyro_bias_rps: Vector3::zeros(),
                accel_bias_mps2: Vector3::zeros(),
            };
            let start = VioStart { imu, imu_from_cam: Isometry3::identity(), time_offset_s: 0.0 };
            let mut vio: Box<Tiny> = Box::new(Vio::new(config, &start).unwrap());
            let (mut t_imu, mut t_cam) = (0i64, 0i64);
            for c in calls {
                let before = vio.state();
                let result = match c {
                    Call::Imu { dt_ns, gyr, acc } => {
                        t_imu = t_imu.saturating_add(dt_ns);
                        let sample = ImuSample { t_ns: t_imu, gyr_body_rps: Vector3::from(gyr), acc_body_mps2: Vector3::from(acc) };
                        vio.propagate(&sample).map(|_| ())
                    }
                    Call::Image { dt_ns, pixels } => {
                        t_cam = t_cam.saturating_add(dt_ns);
                        let obs: Vec<_> = pixels
                            .iter()
                            .map(|&(id, u, v)| FeatureObservation { feature_id: id, uv_px: Vector2::new(u, v) })
                            .collect();
                        vio.update_frame(&Frame { t_cam_ns: t_cam, observations: &obs }).map(|_| ())
                    }
                };
                match result {
                    Err(_) => prop_assert!(vio.state() == before, "an error changed the state"),
                    Ok(()) => prop_assert!(healthy(&vio), "an accepted call left an unhealthy state"),
                }
            }
        }
    }
}

#[test]
fn f32_follows_f64_when_the_position_is_uncertain() {
    // Module `msckf::gauge`: a start 10 m uncertain in position (the global translation, which no camera sees)
    // puts the clones' relative positions, the variances the updates are made of, seven decades below the
    // covariance's entries; in f32 (7 digits) the filter then loses them (updates refused as numerically unusable,
    // tracks rejected, a diverging estimate: 11.8 m / 3.5° here; from a 5 cm start the same happened after 18
    // minutes of a simulated flight). Moved out of the working covariance, f32 gives f64's figures (3 m and 30 m
    // starts alike). The same run with the gauge off is the control: it must show the damage, or this test no
    // longer tests anything.
    let d = dataset(60.0, 21);
    let options = |precision: Precision, translation_gauge: bool| RunOptions {
        precision,
        translation_gauge,
        initial_std: liefuse::msckf::filter::InitialStd {
            position_m: 10.0,
            ..liefuse::msckf::filter::InitialStd::openvins_sim()
        },
        ..RunOptions::default()
    };
    let reference = run(&d, &options(Precision::F64, true)).unwrap();
    let f32_run = run(&d, &options(Precision::F32, true)).unwrap();
    let control = run(&d, &options(Precision::F32, false)).unwrap();
    let discarded = |r: &liefuse::vio::run::RunResult| r.reports.iter().filter(|x| x.update_discarded).count();
    let summary = |r: &liefuse::vio::run::RunResult| {
        format!(
            "{:.4} m / {:.3}°, {} updates discarded, {} tracks used",
            r.position_rmse_m,
            r.orientation_rmse_deg,
            discarded(r),
            r.stats.used
        )
    };
    eprintln!("f64 {}; f32 {}; f32 without the gauge {}", summary(&reference), summary(&f32_run), summary(&control));
    assert_eq!(discarded(&f32_run), 0);
    assert!(f32_run.position_rmse_m < 1.1 * reference.position_rmse_m + 0.005, "{}", summary(&f32_run));
    assert!(f32_run.orientation_rmse_deg < 1.1 * reference.orientation_rmse_deg + 0.01);
    assert!(
        discarded(&control) > 0 || control.position_rmse_m > 2.0 * reference.position_rmse_m,
        "the control without the gauge did not degrade: {}",
        summary(&control)
    );
}
