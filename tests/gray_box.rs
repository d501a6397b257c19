//! \[Hol08\] Algorithm 6.2 (`liefuse::calib::gray_box`) on the thesis's calibration experiment simulated (spec
//! §9.5 test 34, and tests 32, 39, 43): a camera on a tripod head over a horizontal checkerboard, rotated about all
//! three axes, 100 Hz IMU and 12.5 Hz images of a 320×240 camera (f = 432.4 px), Table 2.1's noise (gyro
//! 0.01 rad/s, accelerometer 0.13 m/s², corners 0.1 px), Table 6.1 Trial 1's mounting as the truth, biases and a
//! slightly tilted gravity.
#![cfg(feature = "std")]

mod common;

use common::{normal, normal3, rng};
use liefuse::calib::camera_imu::{self, CamImuOptions, CornerFrame, ImuNoise, Recording};
use liefuse::calib::gray_box::{refine, validate, CamImuParams, GrayBoxOptions, GrayBoxResult};
use liefuse::camera::PinholeRadTan;
use liefuse::imu::ImuSample;
use liefuse::lie::so3;
use liefuse::nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};

const F_PX: f64 = 432.4;

fn camera() -> PinholeRadTan<f64> {
    PinholeRadTan { fx: F_PX, fy: F_PX, cx: 160.0, cy: 120.0, distortion: [0.0; 4] }
}

/// The truth: φ^{cb} = (−0.06, 0.84, 0.19)°, c^b = (−13.5, −6.7, 34.5) mm (Table 6.1, Trial 1), biases, gravity
/// tilted by 0.3°, and a 1.5 ms time offset.
fn truth() -> CamImuParams {
    let phi_cb = Vector3::new(-0.06f64, 0.84, 0.19).map(f64::to_radians);
    CamImuParams {
        imu_from_cam: Isometry3::from_parts(Translation3::new(-0.0135, -0.0067, 0.0345), so3::exp(&phi_cb).inverse()),
        gyro_bias_rps: Vector3::new(0.004, -0.003, 0.002),
        accel_bias_mps2: Vector3::new(0.05, -0.04, 0.08),
        gravity_target_mps2: UnitQuaternion::from_scaled_axis(Vector3::new(0.004, -0.003, 0.0))
            * Vector3::new(0.0, 0.0, -9.81),
        time_offset_s: 0.0015,
    }
}

/// target_from_imu over time: the IMU 6 cm from the head's pivot, 0.45 m above the board, looking down and
/// turning about all three axes (up to 0.2–0.25 rad at 1.3–2.1 Hz).
fn target_from_imu(t: f64) -> Isometry3<f64> {
    let down = UnitQuaternion::from_scaled_axis(Vector3::new(std::f64::consts::PI, 0.0, 0.0));
    let w = Vector3::new(0.2 * (10.7 * t).sin(), 0.18 * (13.2 * t + 1.0).sin(), 0.25 * (8.2 * t + 0.3).sin());
    let r = down * so3::exp(&w);
    let pivot = Vector3::new(0.12, 0.09, 0.45);
    Isometry3::from_parts(Translation3::from(pivot + r * Vector3::new(0.0, 0.06, 0.0)), r)
}

/// A recording of `seconds`; `noise` scales Table 2.1's noise (0: none).
fn simulate(seed: u64, seconds: f64, noise: f64) -> Recording {
    let mut r = rng(seed);
    let p = truth();
    let h = 1e-5;
    let t0 = 1_000_000_000i64;
    let mut imu = Vec::new();
    for k in 0..=(seconds * 100.0) as i64 {
        let t = k as f64 / 100.0;
        let pose = target_from_imu(t);
        let (pp, pm) = (target_from_imu(t + h).translation.vector, target_from_imu(t - h).translation.vector);
        let acc = (pp - 2.0 * pose.translation.vector + pm) / (h * h);
        let rate = so3::log(&(target_from_imu(t - h).rotation.inverse() * target_from_imu(t + h).rotation)) / (2.0 * h);
        imu.push(ImuSample {
            t_ns: t0 + k * 10_000_000,
            gyr_body_rps: rate + p.gyro_bias_rps + normal3(&mut r) * 0.01 * noise,
            acc_body_mps2: pose.rotation.inverse() * (acc - p.gravity_target_mps2)
                + p.accel_bias_mps2
                + normal3(&mut r) * 0.13 * noise,
        });
    }
    let cam = camera();
    let mut frames = Vec::new();
    for k in 1..(seconds * 12.5) as i64 {
        // The image stamped t_cam was taken at IMU time t_cam + t_d.
        let t_cam = k as f64 / 12.5;
        let cam_from_target = (target_from_imu(t_cam + p.time_offset_s) * p.imu_from_cam).inverse();
        let mut corners = Vec::new();
        for row in 0..7 {
            for col in 0..9 {
                let pt = Vector3::new(0.03 * col as f64, 0.03 * row as f64, 0.0);
                let pc = cam_from_target * Point3::from(pt);
                if let Some(uv) =
                    cam.project(&pc.coords).filter(|uv| uv.x > 0.0 && uv.x < 320.0 && uv.y > 0.0 && uv.y < 240.0)
                {
                    corners.push((pt, uv + Vector2::new(normal(&mut r), normal(&mut r)) * 0.1 * noise));
                }
            }
        }
        frames.push(CornerFrame { t_ns: t0 + k * 80_000_000, corners });
    }
    Recording {
        imu,
        frames,
        camera: cam,
        imu_noise: Some(ImuNoise { gyro_noise_density: 0.001, accel_noise_density: 0.013 }),
    }
}

/// Algorithm 6.2's start: φ0 from a closed form, zero lever arm and biases, g0 = (0, 0, −g), t_d = 0.
fn thesis_start(rec: &Recording) -> CamImuParams {
    let closed =
        camera_imu::calibrate(rec, &CamImuOptions { max_gap_s: 0.1, ..Default::default() }).expect("closed form");
    CamImuParams {
        imu_from_cam: Isometry3::from_parts(Translation3::identity(), closed.imu_from_cam.rotation),
        gyro_bias_rps: Vector3::zeros(),
        accel_bias_mps2: Vector3::zeros(),
        gravity_target_mps2: Vector3::new(0.0, 0.0, -9.81),
        time_offset_s: 0.0,
    }
}

/// Held out from 3.5 s of 7 s (Fig. 6.3's split), the noise as simulated.
fn options() -> GrayBoxOptions {
    GrayBoxOptions { validation_fraction: 0.5, imu_noise_scale: Some(1.0), burn_in_images: 5, ..Default::default() }
}

/// Errors of an estimate: rotation (right perturbation of R^{bc}), lever arm, t_d.
fn errors(r: &GrayBoxResult) -> (Vector3<f64>, Vector3<f64>, f64) {
    let t = truth();
    (
        so3::log(&(t.imu_from_cam.rotation.inverse() * r.params.imu_from_cam.rotation)),
        r.params.imu_from_cam.translation.vector - t.imu_from_cam.translation.vector,
        r.params.time_offset_s - t.time_offset_s,
    )
}

#[test]
fn t34_without_noise_the_truth_is_recovered_from_the_thesis_start() {
    let rec = simulate(1, 7.0, 0.0);
    let start = thesis_start(&rec);
    let mut o = options();
    o.pixel_sigma_px = Some(0.1);
    let r = refine(&rec, &start, &o).unwrap();
    let (e_rot, e_lever, e_t) = errors(&r);
    eprintln!("noise-free: rotation {:.2e} rad, lever arm {:.2e} m, t_d {:.2e} s", e_rot.norm(), e_lever.norm(), e_t);
    // What remains is the discretisation of the 100 Hz signals (it falls with the square of the interval).
    assert!(e_rot.norm() < 3e-5 && e_lever.norm() < 3e-4 && e_t.abs() < 2e-6, "{e_rot} {e_lever} {e_t}");
    let (e_g, e_a, e_w) = (
        (r.params.gravity_target_mps2 - truth().gravity_target_mps2).norm(),
        (r.params.accel_bias_mps2 - truth().accel_bias_mps2).norm(),
        (r.params.gyro_bias_rps - truth().gyro_bias_rps).norm(),
    );
    eprintln!("gravity {e_g:.2e} m/s², accelerometer bias {e_a:.2e} m/s², gyro bias {e_w:.2e} rad/s");
    // Gravity and the accelerometer bias trade against each other (the board's tilt against a bias along it):
    // with Table 2.1's noise their σ is 0.08–0.19 m/s² (the next test); the discretisation leaves under a tenth.
    assert!(e_g < 1e-2 && e_a < 1e-2 && e_w < 1e-5);
}

#[test]
fn t34_one_run_converges_inside_its_99_percent_intervals_with_white_held_out_innovations() {
    let rec = simulate(2, 7.0, 1.0);
    let start = thesis_start(&rec);
    let r = refine(&rec, &start, &options()).unwrap();
    let (e_rot, e_lever, e_t) = errors(&r);
    let z = 2.5758;
    let sd = |k: usize| r.covariance[(k, k)].sqrt();
    eprintln!(
        "rotation error {:?}° ± {:?}° (99%), lever arm error {:?} mm ± {:?} mm, t_d error {:.3} ms ± {:.3} ms; \
         {} iterations, εᵀε/(N n_y) {:.3} → {:.3}",
        e_rot.map(f64::to_degrees).as_slice(),
        (0..3).map(|k| z * sd(k).to_degrees()).collect::<Vec<_>>(),
        (e_lever * 1e3).as_slice(),
        (3..6).map(|k| z * sd(k) * 1e3).collect::<Vec<_>>(),
        e_t * 1e3,
        z * sd(15) * 1e3,
        r.iterations,
        r.cost_start,
        r.cost_final
    );
    for k in 0..3 {
        assert!(e_rot[k].abs() < z * sd(k), "rotation axis {k}");
        assert!(e_lever[k].abs() < z * sd(3 + k), "lever arm axis {k}");
    }
    assert!(e_t.abs() < z * sd(15));
    eprintln!(
        "σ: accelerometer bias {:?} m/s², gravity {:?} m/s², gyro bias {:?} rad/s",
        r.accel_bias_std_mps2.as_slice(),
        r.gravity_std_mps2.as_slice(),
        r.gyro_bias_std_rps.as_slice()
    );
    assert!((r.cost_final - 1.0).abs() < 0.05, "εᵀε/(N n_y) = {}", r.cost_final);
    // Held out from 3.5 s: ≈ N(0, 1) and white.
    let v = r.validation.as_ref().unwrap();
    eprintln!(
        "validation: mean {:.3}, std {:.3}, beyond 99% {:.4}, lags outside the 99% lines {} of {}",
        v.mean,
        v.std,
        v.outside99_fraction,
        v.lags_outside,
        v.autocorrelation.len()
    );
    assert!(v.mean.abs() < 0.05 && (v.std - 1.0).abs() < 0.05 && v.outside99_fraction < 0.02);
    assert!(v.lags_outside <= 2, "{:?}", v.autocorrelation);
    // A wrong lever arm or rotation (Fig. 6.4b/c): over-dispersed or coloured innovations.
    for (dp, dphi) in
        [(Vector3::new(0.0, 0.0, 0.02), Vector3::zeros()), (Vector3::zeros(), Vector3::new(0.0, 0.01, 0.0))]
    {
        let mut wrong = r.params;
        wrong.imu_from_cam.translation.vector += dp;
        wrong.imu_from_cam.rotation *= so3::exp(&dphi);
        let w = validate(&rec, &wrong, &options(), &r.outlier_corners).unwrap();
        eprintln!("wrong by {dp:?} m, {dphi:?} rad: std {:.3}, lags outside {}", w.std, w.lags_outside);
        assert!(w.std > 1.2 || w.lags_outside > 4, "std {} lags {}", w.std, w.lags_outside);
        assert!(w.nll_per_row > v.nll_per_row);
    }
}

/// Tests 32 and 34 over Monte-Carlo runs: the (5.44) covariance matches the spread of the estimates, and the
/// estimates fall inside their 99 % intervals. `LIEFUSE_GRAY_BOX_RUNS` sets the count (default 20).
#[test]
fn t32_t34_t39_the_544_covariance_as_jtj_inverse_matches_the_monte_carlo_spread() {
    let runs: u64 = std::env::var("LIEFUSE_GRAY_BOX_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(20);
    let z = 2.5758;
    let (mut inside, mut checks) = (0usize, 0usize);
    let (mut sq_err, mut mean_var, mut nees) = ([0.0f64; 7], [0.0f64; 7], 0.0);
    let mut half_widths = [0.0f64; 7];
    for seed in 0..runs {
        let rec = simulate(100 + seed, 7.0, 1.0);
        let r = refine(&rec, &thesis_start(&rec), &options()).unwrap();
        let (e_rot, e_lever, e_t) = errors(&r);
        let e = [e_rot[0], e_rot[1], e_rot[2], e_lever[0], e_lever[1], e_lever[2], e_t];
        let idx = [0, 1, 2, 3, 4, 5, 15];
        for (i, &k) in idx.iter().enumerate() {
            let var = r.covariance[(k, k)];
            sq_err[i] += e[i] * e[i] / runs as f64;
            mean_var[i] += var / runs as f64;
            half_widths[i] += z * var.sqrt() / runs as f64;
            inside += usize::from(e[i].abs() < z * var.sqrt());
            checks += 1;
        }
        // NEES of (rotation, lever arm) with their 6 × 6 block.
        let c = r.covariance.view((0, 0), (6, 6)).clone_owned();
        let ev = liefuse::nalgebra::DVector::from_column_slice(&e[..6]);
        nees += (ev.transpose() * c.try_inverse().unwrap() * &ev)[(0, 0)] / runs as f64;
    }
    let ratio: Vec<f64> = (0..7).map(|i| sq_err[i] / mean_var[i]).collect();
    eprintln!(
        "{runs} runs: inside the 99% intervals {inside} of {checks}; MSE / mean (5.44) variance {ratio:.2?}; \
         NEES (rotation, lever arm) {nees:.2} (dof 6); mean 99% half-widths: rotation {:.3?}°, lever arm {:.2?} mm, \
         t_d {:.3} ms",
        half_widths[..3].iter().map(|w| w.to_degrees()).collect::<Vec<_>>(),
        half_widths[3..6].iter().map(|w| w * 1e3).collect::<Vec<_>>(),
        half_widths[6] * 1e3
    );
    assert!(inside as f64 >= 0.95 * checks as f64, "{inside} of {checks}");
    // 20 runs: a variance ratio's 99 % range is about [0.36, 2.0]; the NEES mean of 20 χ²₆ draws [3.8, 8.6].
    for (i, q) in ratio.iter().enumerate() {
        assert!((0.3..2.2).contains(q), "parameter {i}: MSE / variance {q}");
    }
    assert!((3.5..9.0).contains(&nees), "NEES {nees}");
    // Table 6.1's order: rotation 0.1–0.25°, lever arm 1.3–4.5 mm, z the largest.
    assert!(half_widths[5] > half_widths[3] && half_widths[5] > half_widths[4]);
}

#[test]
fn t43_the_gyro_signals_are_the_rotation_input_and_a_gyro_bias_is_recovered() {
    // Algorithm 6.2 step 2 takes {y_a} and {y_ω} (the print repeats y_a): adding a gyro bias to the recording
    // moves δ_ω by it and nothing else beyond its σ.
    let rec = simulate(3, 7.0, 1.0);
    let mut shifted = rec.clone();
    let extra = Vector3::new(0.01, -0.02, 0.015);
    for s in &mut shifted.imu {
        s.gyr_body_rps += extra;
    }
    let a = refine(&rec, &thesis_start(&rec), &options()).unwrap();
    let b = refine(&shifted, &thesis_start(&rec), &options()).unwrap();
    let d = b.params.gyro_bias_rps - a.params.gyro_bias_rps - extra;
    assert!(d.amax() < 3.0 * a.gyro_bias_std_rps.amax(), "{d}");
    let dl = b.params.imu_from_cam.translation.vector - a.params.imu_from_cam.translation.vector;
    assert!(dl.amax() < 1e-4, "{dl}");
}

#[test]
fn the_noise_scale_chosen_on_held_out_images_is_near_the_truth_and_bad_input_is_an_error() {
    let rec = simulate(4, 7.0, 1.0);
    let mut o = options();
    o.imu_noise_scale = None;
    let r = refine(&rec, &thesis_start(&rec), &o).unwrap();
    eprintln!("held-out NLL per scale: {:?}", r.noise_scale_nll);
    assert!(r.imu_noise_scale <= 2.0, "chose {}", r.imu_noise_scale);
    // No noise model, too few images, a start outside the IMU span: errors.
    let mut bare = rec.clone();
    bare.imu_noise = None;
    assert!(refine(&bare, &thesis_start(&rec), &options()).is_err());
    let mut short = rec.clone();
    short.frames.truncate(15);
    assert!(refine(&short, &thesis_start(&rec), &options()).is_err());
    let mut late = thesis_start(&rec);
    late.time_offset_s = 100.0;
    assert!(refine(&rec, &late, &options()).is_err());
    let mut nan = thesis_start(&rec);
    nan.gravity_target_mps2.x = f64::NAN;
    assert!(refine(&rec, &nan, &options()).is_err());
    let _ = Matrix3::<f64>::identity();
}
