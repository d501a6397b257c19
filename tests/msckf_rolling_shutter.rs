//! The MSCKF with a rolling shutter (Shelley 2014 Secs. 5.3, 6.5.1, rows for the thesis's columns; issue 15): the
//! row-time Jacobians against finite differences (digest B2), the readout time calibrated online from Table 8.4's
//! σ₀ on simulated EuRoC V1_01 with the readout drawn from N(0, σ₀²), and a global shutter unchanged.

mod common;

use common::{normal, normal3, random_rotation, rng};
use liefuse::camera::PinholeRadTan;
use liefuse::lie::so3;
use liefuse::msckf::measurement::{pixel_jacobians, pose_after, row_pixel_jacobians};
use liefuse::nalgebra::{Isometry3, Matrix2x3, Point3, Translation3, Vector2, Vector3};
use liefuse::vio::run::{run, RunOptions, RunResult};
use liefuse::vio::sim::{simulate, SimConfig};
use liefuse::vio::spline::{read_trajectory, TimedPose};

fn euroc() -> PinholeRadTan<f64> {
    SimConfig::default().camera.camera
}

/// The first `seconds` of EuRoC V1_01 (`tests/data/trajectories`, attribution in `tests/data/README.md`).
fn v1_01(seconds: f64) -> Vec<TimedPose> {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/trajectories/euroc_mav_V1_01_easy.txt");
    let traj = read_trajectory(&path).unwrap();
    let t0 = traj[0].t_s;
    traj.into_iter().filter(|p| p.t_s < t0 + seconds).collect()
}

#[test]
fn row_time_jacobians_match_finite_differences() {
    // Digest B2 for rows: H_θ, H_p, H_v = Δt·H_p, ∂z/∂t_r = k·∂z/∂Δt and H_f against central differences of the
    // pixel seen from the clone moved across the readout, with distortion, fast motion and a long readout.
    let cam = euroc();
    let mut r = rng(65);
    let mut checked = 0;
    for _ in 0..200 {
        let body = Isometry3::from_parts(Translation3::from(normal3(&mut r)), random_rotation(&mut r));
        let extr = Isometry3::from_parts(
            Translation3::from(normal3(&mut r) * 0.05),
            so3::exp(&(normal3(&mut r) * 0.2)) * random_rotation(&mut r),
        );
        let (vel, rate) = (normal3(&mut r) * 1.5, normal3(&mut r) * 2.0);
        let readout = 0.03 * normal(&mut r);
        let k = (normal(&mut r) * 0.3).clamp(-0.5, 0.5);
        let world_from_cam = pose_after(&body, &vel, &rate, k * readout) * extr;
        let p_c = Vector3::new(normal3(&mut r).x * 0.4, normal3(&mut r).y * 0.3, 1.0)
            * (2.0 + 4.0 * rand::RngExt::random::<f64>(&mut r));
        let p_f = (world_from_cam * Point3::from(p_c)).coords;
        let Some(j) = row_pixel_jacobians(&cam, (&body, &body, &vel, &rate), &extr, &p_f, &p_f, k, readout) else {
            continue;
        };
        // The pixel for a clone (pose, velocity) and readout time, through the global-shutter projection.
        let z = |b: &Isometry3<f64>, v: &Vector3<f64>, t_r: f64, f: &Vector3<f64>| {
            pixel_jacobians(&cam, &pose_after(b, v, &rate, k * t_r), &extr, f).unwrap().uv_px
        };
        assert!((z(&body, &vel, readout, &p_f) - j.pixel.uv_px).norm() < 1e-9);
        let eps = 1e-6;
        // (The velocity moves the row's pose by Δt·δv only: its step is 1e-6 m over Δt, so that the rounding of
        // the pixel does not swamp the difference.)
        let fd_step = |f: &dyn Fn(&Vector3<f64>) -> Vector2<f64>, eps: f64| {
            let mut m = Matrix2x3::zeros();
            for a in 0..3 {
                let mut d = Vector3::zeros();
                d[a] = eps;
                m.set_column(a, &((f(&d) - f(&-d)) / (2.0 * eps)));
            }
            m
        };
        let fd = |f: &dyn Fn(&Vector3<f64>) -> Vector2<f64>| fd_step(f, eps);
        let eps_v = eps / (k * readout).abs().max(1e-6);
        let rot = |b: &Isometry3<f64>, d: &Vector3<f64>| Isometry3::from_parts(b.translation, so3::exp(d) * b.rotation);
        let tr = |b: &Isometry3<f64>, d: &Vector3<f64>| {
            Isometry3::from_parts(Translation3::from(b.translation.vector + d), b.rotation)
        };
        let cases = [
            ("θ", j.pixel.d_theta, fd(&|d| z(&rot(&body, d), &vel, readout, &p_f))),
            ("p", j.pixel.d_pos, fd(&|d| z(&tr(&body, d), &vel, readout, &p_f))),
            ("v", j.d_vel, fd_step(&|d| z(&body, &(vel + d), readout, &p_f), eps_v)),
            ("p_f", j.pixel.d_feature, fd(&|d| z(&body, &vel, readout, &(p_f + d)))),
        ];
        for (name, an, nu) in cases {
            let rel = (an - nu).amax() / nu.amax().max(1e-3);
            assert!(rel < 1e-6, "{name}: relative {rel:e}\n{an}\n{nu}");
        }
        let nu = (z(&body, &vel, readout + eps, &p_f) - z(&body, &vel, readout - eps, &p_f)) / (2.0 * eps);
        let rel = (j.d_readout - nu).amax() / nu.amax().max(1e-3);
        assert!(rel < 1e-6, "t_r: relative {rel:e}: {} against {}", j.d_readout, nu);
        checked += 1;
    }
    assert!(checked > 150, "{checked}");
}

/// A run's readout estimate and its σ at the last frame.
fn readout(r: &RunResult) -> (f64, f64) {
    let c = r.calibration.last().expect("frames were processed");
    (c.readout_time_s, c.readout_time_std_s)
}

#[test]
fn the_readout_time_is_calibrated_online_from_table_8_4s_initial_uncertainty() {
    // Table 8.4: σ₀ = 0.01 s; the truth is nominal (0, a global shutter) + N(0, σ₀²), the filter starts at the
    // nominal value with σ₀. Beside it: the same data with the true readout known, and with it left out.
    let poses = v1_01(40.0);
    let sigma0 = RunOptions::default().initial_std.readout_time_s;
    assert_eq!(sigma0, 0.01);
    let (mut within, mut rmse) = (0, [0.0f64; 6]);
    let seeds = 1..=4u64;
    for seed in seeds.clone() {
        let t_r = sigma0 * normal(&mut rng(1000 + seed));
        let mut config = SimConfig::default();
        config.camera.readout_time_s = t_r;
        let sim = simulate(&poses, &config, seed).unwrap();
        assert_eq!(sim.dataset.camera.readout_time_s, t_r);
        let calibrated = RunOptions { estimate_readout_time: true, readout_time_s: Some(0.0), ..RunOptions::default() };
        let estimated = run(&sim.dataset, &calibrated).unwrap();
        let known = run(&sim.dataset, &RunOptions::default()).unwrap();
        let ignored = run(&sim.dataset, &RunOptions { readout_time_s: Some(0.0), ..RunOptions::default() }).unwrap();
        let (est, std) = readout(&estimated);
        let e = (est - t_r).abs();
        println!(
            "seed {seed}: t_r {:.2} ms, estimate {:.3} ms, σ {:.3} ms ({:.2}σ); position RMSE {:.4} m calibrated, {:.4} \
             m known, {:.4} m left out; orientation {:.3}° / {:.3}° / {:.3}°",
            t_r * 1e3,
            est * 1e3,
            std * 1e3,
            e / std,
            estimated.position_rmse_m,
            known.position_rmse_m,
            ignored.position_rmse_m,
            estimated.orientation_rmse_deg,
            known.orientation_rmse_deg,
            ignored.orientation_rmse_deg
        );
        assert!(std < 0.05 * sigma0, "σ {std} not well below σ₀ {sigma0}");
        assert!(readout(&known).1.is_nan() && readout(&known).0 == t_r);
        within += usize::from(e < 3.0 * std);
        let row = [
            estimated.position_rmse_m,
            known.position_rmse_m,
            ignored.position_rmse_m,
            estimated.orientation_rmse_deg,
            known.orientation_rmse_deg,
            ignored.orientation_rmse_deg,
        ];
        for (m, v) in rmse.iter_mut().zip(row) {
            *m += v / seeds.clone().count() as f64;
        }
    }
    println!("{within} of 4 within 3σ; mean RMSE {rmse:.4?}");
    assert_eq!(within, 4);
    // Calibrated from σ₀ within 1.2× of the readout known (the goal), and better in position than leaving
    // it out (seed 4's 15 ms readout left out triples the position error; 1.5–5 ms change the orientation by
    // less than 0.03°, either way).
    assert!(rmse[0] < 1.2 * rmse[1] && rmse[3] < 1.2 * rmse[4], "{rmse:?}");
    assert!(rmse[0] < rmse[2], "{rmse:?}");
}

#[test]
fn a_rolling_shutter_of_zero_readout_is_the_global_shutter() {
    // The rolling-shutter filter (clones with velocities, every pixel at its row's time) with the readout fixed
    // at 0 sees every row at the clone's time: the same estimates as the global-shutter filter, to rounding.
    let sim = simulate(&v1_01(20.0), &SimConfig::default(), 7).unwrap();
    let global = run(&sim.dataset, &RunOptions::default()).unwrap();
    let mut dataset = sim.dataset.clone();
    // A readout so short that no row moves by more than rounding.
    dataset.camera.readout_time_s = 1e-15;
    let rolling = run(&dataset, &RunOptions::default()).unwrap();
    assert_eq!(global.estimates.len(), rolling.estimates.len());
    let worst = global
        .estimates
        .iter()
        .zip(&rolling.estimates)
        .map(|(a, b)| (a.state.world_from_body.translation.vector - b.state.world_from_body.translation.vector).norm())
        .fold(0.0f64, f64::max);
    println!("largest position difference {worst:e} m over {} frames", global.estimates.len());
    assert!(worst < 1e-6, "{worst}");
}

#[test]
fn the_rolling_shutter_needs_its_capacity_and_valid_settings() {
    use liefuse::msckf::filter::{InitialStd, Msckf, MsckfConfig, RollingShutter};
    use liefuse::msckf::propagation::ImuState;
    use liefuse::msckf::vio::VioConfig;
    let v = VioConfig::<f64>::default();
    let rs = RollingShutter { readout_time_s: 0.02, rows: 480, estimate_readout_time: true };
    let config = MsckfConfig { rolling_shutter: Some(rs), ..v.msckf };
    let imu = ImuState::default();
    let std = InitialStd::openvins_sim();
    let make = |c: MsckfConfig<f64>| Msckf::<f64, 4, 59>::new(c, v.camera, Isometry3::identity(), 0.0, imu, &std);
    // 22 + 9·4 + 1 = 59 entries: the readout time and four clones with their velocities.
    let small = Msckf::<f64, 4, 58>::new(config, v.camera, Isometry3::identity(), 0.0, imu, &std);
    assert_eq!(small.err().map(|e| e.field), Some("calibration blocks"));
    let mut f = make(config).unwrap();
    let layout = f.layout().clone();
    assert_eq!((layout.readout_time, layout.clones_start, layout.clone_dim), (Some(22), 23, 9));
    assert_eq!(layout.clone_vel(1), Some(38..41));
    assert_eq!(f.working_covariance()[(22, 22)], 1e-4);
    assert_eq!(f.readout_time_s(), 0.02);
    for (bad, field) in [
        (RollingShutter { rows: 0, ..rs }, "rolling_shutter.rows"),
        (RollingShutter { readout_time_s: f64::NAN, ..rs }, "rolling_shutter.readout_time_s"),
        (RollingShutter { readout_time_s: 2.0, ..rs }, "rolling_shutter.readout_time_s"),
    ] {
        let e = make(MsckfConfig { rolling_shutter: Some(bad), ..config }).err().unwrap();
        assert_eq!(e.field, field);
    }
    // A restored state with a readout time that is not finite is refused, and nothing changes.
    let mut bad = f.state().clone();
    bad.mean.readout_time_s = f64::INFINITY;
    assert!(f.set_state(&bad).is_err());
    assert_eq!(f.readout_time_s(), 0.02);
}
