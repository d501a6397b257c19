//! The vision-inertial EKF of \[Hol08\] Ch. 2 and 4 (`liefuse::pose_ekf`): the digest's §9.2–9.3 acceptance tests,
//! numbered as there (`t12_…` is test 12), on the thesis's set-up simulated (a figure-eight of 2.6 m in 5.4 s in front
//! of two orthogonal planes, a 320×240 camera with f = 3.2 mm and 7.4 µm pixels, Table 2.1's noise).

mod common;

use common::{normal, normal3, rng};
use liefuse::calib::hol::quaternion as hq;
use liefuse::camera::PinholeRadTan;
use liefuse::imu::ImuSample;
use liefuse::lie::so3;
use liefuse::nalgebra::{Isometry3, Matrix3, SMatrix, Translation3, UnitQuaternion, Vector2, Vector3, Vector4};
use liefuse::pose_ekf::model::{self, StateVector, ACC, ACC_BIAS, DIM, GYRO_BIAS, POS, QUAT, RATE, VEL};
use liefuse::pose_ekf::{Correspondence, PoseEkf, PoseEkfConfig, PoseEkfError, PoseStart};

fn random_state(r: &mut rand_chacha::ChaCha8Rng) -> StateVector<f64> {
    let mut x = StateVector::<f64>::from_fn(|_, _| normal(r));
    let q = Vector4::new(normal(r), normal(r), normal(r), normal(r)).normalize();
    x.fixed_rows_mut::<4>(QUAT.start).copy_from(&q);
    x
}

#[test]
fn t09_the_layout_is_22_in_the_thesis_order() {
    assert_eq!(DIM, 22);
    assert_eq!(
        (POS.start, VEL.start, ACC.start, QUAT.start, RATE.start, GYRO_BIAS.start, ACC_BIAS.start),
        (0, 3, 6, 9, 13, 16, 19)
    );
    assert_eq!((QUAT.end - QUAT.start, ACC_BIAS.end), (4, 22));
}

#[test]
fn t10_and_t11_the_process_model_is_exact_for_constant_rate_and_acceleration() {
    let mut x = StateVector::<f64>::zeros();
    let w = 0.8;
    x[QUAT.start] = 1.0;
    x.fixed_rows_mut::<3>(RATE.start).copy_from(&Vector3::new(0.0, 0.0, w));
    let (p0, v0, a) = (Vector3::new(1.0, -2.0, 0.5), Vector3::new(0.3, 0.1, -0.2), Vector3::new(0.5, -1.0, 2.0));
    x.fixed_rows_mut::<3>(POS.start).copy_from(&p0);
    x.fixed_rows_mut::<3>(VEL.start).copy_from(&v0);
    x.fixed_rows_mut::<3>(ACC.start).copy_from(&a);
    let n = 250;
    for _ in 0..n {
        x = model::predict(&x, 0.01);
    }
    let t = n as f64 * 0.01;
    // q^{be}(t) = conj(exp(½ w t e_z)).
    let expect = hq::conj(&hq::exp(&(Vector3::z() * (0.5 * w * t))));
    assert!((model::quat(&x) - expect).amax() < 1e-14);
    let p = x.fixed_rows::<3>(POS.start).into_owned();
    assert!((p - (p0 + v0 * t + a * (0.5 * t * t))).amax() < 1e-12);
}

#[test]
fn t12_the_transition_jacobian_agrees_with_finite_differences() {
    let mut r = rng(12);
    for _ in 0..20 {
        let x = random_state(&mut r);
        let dt = 0.01;
        let f = model::transition(&x, dt);
        let h = 1e-6;
        for j in 0..DIM {
            let mut xp = x;
            let mut xm = x;
            xp[j] += h;
            xm[j] -= h;
            let fd = (model::predict(&xp, dt) - model::predict(&xm, dt)) / (2.0 * h);
            assert!((fd - f.column(j)).amax() < 1e-8, "column {j}");
        }
    }
    // The small-angle F1 ≈ −(T/2) q_R [(T/2) ωᵀ; I3] is within 1e-6 of the exact one at ω = (1, −2, 3), T = 0.01.
    let mut x = random_state(&mut r);
    let w = Vector3::new(1.0, -2.0, 3.0);
    x.fixed_rows_mut::<3>(RATE.start).copy_from(&w);
    let exact = model::transition(&x, 0.01).fixed_view::<4, 3>(QUAT.start, RATE.start).into_owned();
    let mut bracket = SMatrix::<f64, 4, 3>::zeros();
    bracket.row_mut(0).copy_from(&(w.transpose() * 0.005));
    bracket.fixed_view_mut::<3, 3>(1, 0).copy_from(&Matrix3::identity());
    let small = hq::right(&model::quat(&x)) * bracket * -0.005;
    assert!((exact - small).amax() < 1e-6, "{}", (exact - small).amax());
}

#[test]
fn t13_and_t37_measurement_jacobians_agree_with_finite_differences_not_the_printed_4_23() {
    let mut r = rng(13);
    let g = Vector3::new(0.0, 0.0, -9.81);
    let cam_from_body = so3::exp(&Vector3::new(0.02, -0.01, 0.03)).to_rotation_matrix().into_inner();
    let c_b = Vector3::new(-0.0135, -0.0067, 0.0345);
    for _ in 0..20 {
        let x = random_state(&mut r);
        let h_in = model::inertial_jacobian(&x, &g);
        let point = normal3(&mut r) * 3.0;
        let p_n = Vector2::new(0.1, -0.2);
        let (_, h_cam, _) = model::correspondence(&x, &cam_from_body, &c_b, &point, &p_n);
        let eps = 1e-6;
        for j in 0..DIM {
            let (mut xp, mut xm) = (x, x);
            xp[j] += eps;
            xm[j] -= eps;
            let fd = (model::inertial(&xp, &g) - model::inertial(&xm, &g)) / (2.0 * eps);
            assert!((fd - h_in.column(j)).amax() < 1e-7, "inertial column {j}");
            let res = |x: &StateVector<f64>| model::correspondence(x, &cam_from_body, &c_b, &point, &p_n).0;
            let fd = (res(&xp) - res(&xm)) / (2.0 * eps);
            assert!((fd - h_cam.column(j)).amax() < 1e-7, "camera column {j}");
        }
        // The printed (4.23) puts the accelerometer's I3 under δω and the gyro's under δa, and ∂y_c/∂b = +H1 R^{be}:
        // all three differ from the derivatives.
        assert_eq!(h_in.fixed_view::<3, 3>(0, GYRO_BIAS.start).amax(), 0.0);
        assert_eq!(h_in.fixed_view::<3, 3>(3, ACC_BIAS.start).amax(), 0.0);
        let (_, _, h1) = model::correspondence(&x, &cam_from_body, &c_b, &point, &p_n);
        let printed = h1 * hq::rotation_matrix(&model::quat(&x));
        assert!((h_cam.fixed_view::<2, 3>(0, POS.start) + printed).amax() < 1e-12);
        // H2's scalar row is zero.
        assert!(model::h2(&model::quat(&x), &point).row(0).amax() < 1e-12);
    }
}

#[test]
fn t14_a_static_accelerometer_reads_plus_g_up() {
    let mut x = StateVector::<f64>::zeros();
    x[QUAT.start] = 1.0;
    let bias = Vector3::new(0.01, -0.02, 0.03);
    x.fixed_rows_mut::<3>(ACC_BIAS.start).copy_from(&bias);
    let y = model::inertial(&x, &Vector3::new(0.0, 0.0, -9.81));
    assert!((y.fixed_rows::<3>(0) - (Vector3::new(0.0, 0.0, 9.81) + bias)).amax() < 1e-15);
}

#[test]
fn t15_an_exact_correspondence_has_zero_residual_and_a_shift_moves_it_linearly() {
    let mut r = rng(15);
    let cam_from_body = so3::exp(&Vector3::new(0.02, -0.01, 0.03)).to_rotation_matrix().into_inner();
    let c_b = Vector3::new(-0.0135, -0.0067, 0.0345);
    let mut x = random_state(&mut r);
    x.fixed_rows_mut::<3>(POS.start).copy_from(&Vector3::zeros());
    // A point 3 m in front of the camera.
    let p_c = Vector3::new(0.2, -0.1, 3.0);
    let q_be = model::quat(&x);
    let point = hq::rotation_matrix(&q_be).transpose() * (cam_from_body.transpose() * p_c + c_b);
    let p_n = Vector2::new(p_c.x / p_c.z, p_c.y / p_c.z);
    let (res, _, h1) = model::correspondence(&x, &cam_from_body, &c_b, &point, &p_n);
    assert!(res.amax() < 1e-12);
    let db = Vector3::new(0.01, 0.0, 0.0);
    x.fixed_rows_mut::<3>(POS.start).copy_from(&db);
    let (moved, _, _) = model::correspondence(&x, &cam_from_body, &c_b, &point, &p_n);
    let linear = -h1 * hq::rotation_matrix(&q_be) * db;
    assert!((moved - linear).amax() < 1e-12);
}

/// The thesis's camera: 320×240, f = 3.2 mm / 7.4 µm = 432.4 px, radial distortion.
fn thesis_camera() -> PinholeRadTan<f64> {
    let f = 3.2e-3 / 7.4e-6;
    PinholeRadTan { fx: f, fy: f, cx: 160.0, cy: 120.0, distortion: [-0.1, 0.01, 0.0, 0.0] }
}

#[test]
fn t16_undistortion_inverts_the_radial_model() {
    let cam = thesis_camera();
    let mut r = rng(16);
    for _ in 0..200 {
        let p_n = Vector2::new(normal(&mut r), normal(&mut r)) * 0.2;
        if p_n.norm() > 0.5 {
            continue;
        }
        let uv = cam.project(&Vector3::new(p_n.x, p_n.y, 1.0)).unwrap();
        assert!((cam.undistort(&uv).unwrap() - p_n).amax() < 1e-10);
    }
}

#[test]
fn t18_the_default_tuning_is_table_2_1() {
    let c = PoseEkfConfig::thesis(thesis_camera(), Isometry3::identity());
    assert_eq!((c.gyro_noise_rps, c.acc_noise_mps2, c.feature_noise_px, c.point_noise_m), (0.01, 0.13, 0.1, 0.001));
    assert_eq!(
        (c.rate_process_rps, c.acc_process_mps2, c.gyro_bias_process_rps, c.acc_bias_process_mps2),
        (0.03, 0.1, 0.5e-3, 0.5e-3)
    );
}

#[test]
fn t22_and_t44_gravity_misalignment_makes_an_artificial_acceleration() {
    // At rest, a scene gravity 1° off makes the model explain the reading with b̈ = g_true − g_model.
    for (deg, accel, drift_m, secs) in [(1.0f64, 0.1712, 0.0856, 1.0), (0.1, 0.01712, 30.8, 60.0)] {
        let g_model = Vector3::new(0.0, 0.0, -9.81);
        let g_true = so3::exp(&(Vector3::x() * deg.to_radians())) * g_model;
        let mut x = StateVector::<f64>::zeros();
        x[QUAT.start] = 1.0;
        let reading = model::inertial(&x, &g_true);
        x.fixed_rows_mut::<3>(ACC.start).copy_from(&(g_model - g_true));
        assert!((model::inertial(&x, &g_model) - reading).amax() < 1e-12);
        assert!(((g_model - g_true).norm() - accel).abs() < 0.01 * accel, "{deg}°");
        let n = (secs / 0.01) as usize;
        for _ in 0..n {
            x = model::predict(&x, 0.01);
        }
        let drift = x.fixed_rows::<3>(POS.start).norm();
        assert!((drift - drift_m).abs() < 0.01 * drift_m, "{deg}°: {drift} m, not the printed 3.1 m for 0.1°");
    }
}

/// The figure-eight: 2.6 m in 5.4 s, the camera looking at a wall (y = 3 m) and the floor (z = 0) with a wobble in
/// all three axes; returns world_from_cam.
fn camera_pose(t: f64) -> Isometry3<f64> {
    let w = 2.0 * std::f64::consts::PI / 5.4;
    // Lissajous figure-eight scaled to 2.6 m per period (measured once: a = 0.5573, b = 0.2229).
    let (a, b) = (0.5573, 0.2229);
    let p = Vector3::new(a * (w * t).sin(), 0.15 * (w * t).cos(), 1.2 + b * (2.0 * w * t).sin());
    // Camera z forward (+y), x right (+x), y down, pitched 30° towards the floor.
    let look = UnitQuaternion::from_rotation_matrix(&liefuse::nalgebra::Rotation3::from_matrix_unchecked(
        Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0),
    ));
    let pitch = so3::exp(&(Vector3::x() * (-30f64).to_radians()));
    let wobble = Vector3::new(0.12 * (1.3 * w * t).sin(), 0.15 * (w * t + 0.5).sin(), 0.10 * (2.0 * w * t).cos());
    Isometry3::from_parts(Translation3::from(p), pitch * look * so3::exp(&wobble))
}

struct Run {
    position_err: Vec<(f64, f64, [f64; 3], [f64; 3])>,
    orientation_err: Vec<(f64, f64, [f64; 3])>,
    inertial_nis: f64,
    vision_nis_per_dof: f64,
    images: usize,
    steps_per_image: Vec<usize>,
    /// `(t, mean pixel distance between the features predicted before the image's update and those measured)`.
    prediction_err_px: Vec<(f64, f64)>,
}

/// Simulates the thesis's experiment and runs the filter; `outage` switches vision off over an interval.
fn simulate(seed: u64, seconds: f64, outage: Option<(f64, f64)>) -> Run {
    simulate_with(seed, seconds, outage, 1.0, true)
}

/// [`simulate`] with the motion `speed` times as fast and, when `imu_updates` is false, the inertial measurement
/// updates left out (the time update alone between images: the thesis's "without IMU" of Fig. 2.7).
fn simulate_with(seed: u64, seconds: f64, outage: Option<(f64, f64)>, speed: f64, imu_updates: bool) -> Run {
    let camera_pose = |t: f64| camera_pose(t * speed);
    let mut r = rng(seed);
    let imu_from_cam = Isometry3::from_parts(
        Translation3::new(-0.0135, -0.0067, 0.0345),
        so3::exp(&Vector3::new(-0.06f64, 0.84, 0.19).map(f64::to_radians)),
    );
    let cam = thesis_camera();
    let config = PoseEkfConfig::thesis(cam, imu_from_cam);
    let g = config.gravity_earth_mps2;
    let world_from_body = |t: f64| camera_pose(t) * imu_from_cam.inverse();
    let (gyro_bias, acc_bias) = (Vector3::new(0.01, -0.005, 0.008), Vector3::new(0.05, -0.03, 0.04));
    // The scene: a wall and the floor, points every 0.2 m; the model the filter has is off by 1 mm (Table 2.1).
    let mut scene = Vec::new();
    for i in 0..25 {
        for j in 0..15 {
            scene.push(Vector3::new(-2.4 + 0.2 * i as f64, 3.0, 0.1 + 0.2 * j as f64));
            scene.push(Vector3::new(-2.4 + 0.2 * i as f64, 0.4 + 0.2 * j as f64, 0.0));
        }
    }
    let model_points: Vec<Vector3<f64>> = scene.iter().map(|p| p + normal3(&mut r) * 0.001).collect();
    let h = 1e-5;
    let truth = |t: f64| {
        let pose = world_from_body(t);
        let (pp, pm) = (world_from_body(t + h).translation.vector, world_from_body(t - h).translation.vector);
        let vel = (pp - pm) / (2.0 * h);
        let acc = (pp - 2.0 * pose.translation.vector + pm) / (h * h);
        let d = so3::log(&(world_from_body(t - h).rotation.inverse() * world_from_body(t + h).rotation)) / (2.0 * h);
        (pose, vel, acc, d)
    };
    let t0_ns = 1_000_000_000i64;
    let (pose0, vel0, _, _) = truth(0.0);
    let start = PoseStart {
        t_ns: t0_ns,
        world_from_body: pose0.rotation * so3::exp(&(normal3(&mut r) * 0.5f64.to_radians())),
        pos_earth_m: pose0.translation.vector + normal3(&mut r) * 0.01,
        vel_earth_mps: vel0 + normal3(&mut r) * 0.02,
        std: [0.01, 0.02, 0.5, 0.5f64.to_radians(), 0.3, 0.02, 0.1],
    };
    let mut ekf = PoseEkf::new(config, &start).unwrap();
    let mut run = Run {
        position_err: Vec::new(),
        orientation_err: Vec::new(),
        inertial_nis: 0.0,
        vision_nis_per_dof: 0.0,
        images: 0,
        steps_per_image: Vec::new(),
        prediction_err_px: Vec::new(),
    };
    let (mut vision_nis, mut vision_dof, mut steps, mut since_image) = (0.0, 0usize, 0usize, 0usize);
    let n = (seconds / 0.01) as usize;
    for k in 1..=n {
        let t = k as f64 * 0.01;
        let (pose, _, acc, rate) = truth(t);
        let q = pose.rotation;
        let sample = ImuSample {
            t_ns: t0_ns + k as i64 * 10_000_000,
            gyr_body_rps: rate + gyro_bias + normal3(&mut r) * 0.01,
            acc_body_mps2: q.inverse() * (acc - g) + acc_bias + normal3(&mut r) * 0.13,
        };
        if imu_updates {
            run.inertial_nis += ekf.step(&sample).unwrap().nis;
        } else {
            ekf.predict(sample.t_ns).unwrap();
        }
        steps += 1;
        since_image += 1;
        let off = outage.is_some_and(|(a, b)| t >= a && t < b);
        if k % 8 == 0 && !off {
            // 12.5 Hz, after the inertial update of the same instant (Algorithm 2.1).
            let cam_pose = camera_pose(t);
            let mut found = Vec::new();
            for (p, m) in scene.iter().zip(&model_points) {
                let p_c = cam_pose.inverse() * liefuse::nalgebra::Point3::from(*p);
                if p_c.z < 0.2 {
                    continue;
                }
                let Some(uv) = cam.project(&p_c.coords) else { continue };
                if uv.x < 0.0 || uv.x > 320.0 || uv.y < 0.0 || uv.y > 240.0 {
                    continue;
                }
                found.push(Correspondence {
                    pixel: uv + Vector2::new(normal(&mut r), normal(&mut r)) * 0.1,
                    point_earth: *m,
                });
            }
            // The features as the filter predicts them, before this image's update.
            let cam_from_earth = ekf.world_from_cam().inverse();
            let predicted: Vec<f64> = found
                .iter()
                .filter_map(|k| {
                    let p_c = cam_from_earth * liefuse::nalgebra::Point3::from(k.point_earth);
                    cam.project(&p_c.coords).map(|uv| (uv - k.pixel).norm())
                })
                .collect();
            if !predicted.is_empty() {
                run.prediction_err_px.push((t, predicted.iter().sum::<f64>() / predicted.len() as f64));
            }
            let v = ekf.update_vision(sample.t_ns, &found).unwrap();
            vision_nis += v.nis_sum;
            vision_dof += 2 * v.used;
            run.images += 1;
            run.steps_per_image.push(since_image);
            since_image = 0;
        }
        let e_p = ekf.position() - pose.translation.vector;
        let p = ekf.covariance();
        let sd_p = [p[(0, 0)].sqrt(), p[(1, 1)].sqrt(), p[(2, 2)].sqrt()];
        run.position_err.push((t, e_p.norm(), [e_p.x, e_p.y, e_p.z], sd_p));
        // e = 2 log(q̂ ⊙ q^c) in the thesis's q^{be}: the earth-frame rotation vector of the error.
        let e_r = so3::log(&(q * ekf.world_from_body().inverse()));
        let c_r = ekf.orientation_covariance();
        let chi = (e_r.transpose() * c_r.try_inverse().unwrap() * e_r)[0];
        run.orientation_err.push((t, e_r.norm(), [chi, 0.0, 0.0]));
    }
    run.inertial_nis /= steps as f64;
    run.vision_nis_per_dof = vision_nis / vision_dof as f64;
    run
}

#[test]
fn t17_t19_t21_t24_the_thesis_experiment_simulated() {
    let run = simulate(19, 16.2, None);
    // t17: 8 inertial steps per image, 12.5 Hz.
    assert!(run.steps_per_image.iter().all(|&s| s == 8) && run.images == 202, "{} images", run.images);
    // t19: after convergence (2 s), position below 2 cm and orientation below 1°.
    let late = |t: f64| t > 2.0;
    let max_p = run.position_err.iter().filter(|e| late(e.0)).map(|e| e.1).fold(0.0, f64::max);
    let max_r = run.orientation_err.iter().filter(|e| late(e.0)).map(|e| e.1).fold(0.0, f64::max);
    eprintln!("figure-eight after 2 s: position error max {max_p:.4} m, orientation max {:.3}°", max_r.to_degrees());
    assert!(max_p < 0.02, "position error up to {max_p} m");
    assert!(max_r.to_degrees() < 1.0, "orientation error up to {}°", max_r.to_degrees());
    // Mostly inside the 99% bands: per position axis |e| < 2.576 σ, orientation χ²₃ < 11.34.
    let (mut inside, mut total) = (0, 0);
    for e in run.position_err.iter().filter(|e| late(e.0)) {
        for k in 0..3 {
            inside += usize::from(e.2[k].abs() < 2.576 * e.3[k]);
            total += 1;
        }
    }
    let frac_p = inside as f64 / total as f64;
    let frac_r = run.orientation_err.iter().filter(|e| late(e.0)).filter(|e| e.2[0] < 11.34).count() as f64
        / run.orientation_err.iter().filter(|e| late(e.0)).count() as f64;
    eprintln!(
        "inside the 99% bands: position {frac_p:.3}, orientation {frac_r:.3}; NIS inertial {:.2}, vision per dof {:.3}",
        run.inertial_nis, run.vision_nis_per_dof
    );
    assert!(frac_p > 0.95 && frac_r > 0.95, "inside the 99% bands: position {frac_p}, orientation {frac_r}");
    // t21: the vision NIS is ≈ 2 per correspondence (measured 1.10 per dof). The inertial NIS is below its 6 dof
    // (measured 2.48): Table 2.1's random walks of ω and b̈ are tuned for human motion and over-predict this smooth
    // figure-eight; when the motion follows the model, it is 6 (the next test).
    assert!((0.7..1.3).contains(&run.vision_nis_per_dof), "vision NIS per dof {}", run.vision_nis_per_dof);
    assert!((1.0..6.0).contains(&run.inertial_nis), "inertial NIS {}", run.inertial_nis);
}

#[test]
fn t21_the_inertial_nis_is_6_when_the_motion_follows_the_model() {
    let mut r = rng(21);
    let config = PoseEkfConfig::thesis(thesis_camera(), Isometry3::identity());
    let start = PoseStart {
        t_ns: 0,
        world_from_body: UnitQuaternion::identity(),
        pos_earth_m: Vector3::zeros(),
        vel_earth_mps: Vector3::zeros(),
        std: [0.01, 0.01, 0.1, 0.01, 0.03, 0.01, 0.05],
    };
    let (mut nis, mut count) = (0.0, 0);
    for run in 0..20 {
        let mut ekf = PoseEkf::new(config, &start).unwrap();
        // The truth starts at a draw from the initial covariance and follows (4.20) with Table 2.1's noise.
        let mut x = *ekf.state();
        for (range, sd) in [(ACC, 0.1), (RATE, 0.03), (GYRO_BIAS, 0.01), (ACC_BIAS, 0.05)] {
            for i in range {
                x[i] += normal(&mut r) * sd;
            }
        }
        for k in 1..=300 {
            x = model::predict(&x, 0.01);
            for (range, sd) in [(ACC, 0.1), (RATE, 0.03), (GYRO_BIAS, 0.5e-3), (ACC_BIAS, 0.5e-3)] {
                for i in range {
                    x[i] += normal(&mut r) * sd;
                }
            }
            let y = model::inertial(&x, &config.gravity_earth_mps2);
            let sample = ImuSample {
                t_ns: k * 10_000_000,
                acc_body_mps2: Vector3::new(y[0], y[1], y[2]) + normal3(&mut r) * 0.13,
                gyr_body_rps: Vector3::new(y[3], y[4], y[5]) + normal3(&mut r) * 0.01,
            };
            let report = ekf.step(&sample).unwrap();
            if run > 0 || k > 10 {
                nis += report.nis;
                count += 1;
            }
        }
    }
    let mean = nis / count as f64;
    eprintln!("model-matched motion: mean inertial NIS {mean:.3} (6 dof)");
    assert!((5.6..6.4).contains(&mean), "mean inertial NIS {mean}");
}

#[test]
fn t23_imu_aided_feature_predictions_are_closer_under_fast_motion() {
    // Fig. 2.7 (qualitative in the thesis): with the inertial updates the features are predicted closer to where
    // they are found than by the motion model alone, and more so the faster the motion.
    let median = |run: &Run| {
        let mut v: Vec<f64> = run.prediction_err_px.iter().filter(|e| e.0 > 2.0).map(|e| e.1).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mut ratios = Vec::new();
    for speed in [1.0, 2.0] {
        let (with, without) = (simulate_with(23, 8.0, None, speed, true), simulate_with(23, 8.0, None, speed, false));
        let (a, b) = (median(&with), median(&without));
        eprintln!("figure-eight ×{speed}: median feature prediction error {a:.3} px with the IMU, {b:.3} px without");
        assert!(a < b, "speed {speed}: with the IMU {a} px, without {b} px");
        ratios.push(b / a);
    }
    assert!(ratios[1] > ratios[0], "the IMU's advantage grows with the speed: {ratios:?}");
}

#[test]
fn t20_a_one_second_vision_outage_is_bridged_and_recovered() {
    let run = simulate(20, 16.2, Some((9.7, 10.7)));
    let during = run.position_err.iter().filter(|e| e.0 >= 9.7 && e.0 < 10.7).map(|e| e.1).fold(0.0, f64::max);
    let after = run.position_err.iter().filter(|e| e.0 > 12.0).map(|e| e.1).fold(0.0, f64::max);
    eprintln!("outage 9.7-10.7 s: position error up to {during:.4} m during, {after:.4} m after 12 s");
    assert!(during < 0.5, "bounded during the outage: {during} m");
    assert!(after < 0.02, "recovered after it: {after} m");
}

#[test]
fn t24_the_camera_pose_is_the_body_pose_and_the_mounting() {
    let imu_from_cam =
        Isometry3::from_parts(Translation3::new(0.01, -0.02, 0.03), so3::exp(&Vector3::new(0.1, 0.2, -0.1)));
    let config = PoseEkfConfig::thesis(thesis_camera(), imu_from_cam);
    let q = so3::exp(&Vector3::new(0.3, -0.2, 0.5));
    let start = PoseStart {
        t_ns: 0,
        world_from_body: q,
        pos_earth_m: Vector3::new(1.0, 2.0, 3.0),
        vel_earth_mps: Vector3::zeros(),
        std: [0.01; 7],
    };
    let ekf = PoseEkf::new(config, &start).unwrap();
    let expect = Isometry3::from_parts(Translation3::new(1.0, 2.0, 3.0), q) * imu_from_cam;
    let got = ekf.world_from_cam();
    assert!((got.translation.vector - expect.translation.vector).amax() < 1e-15);
    assert!(so3::log(&(got.rotation.inverse() * expect.rotation)).norm() < 1e-15);
    // The thesis's q^{be} is the conjugate of world_from_body (the boundary conversion).
    let q_be = model::quat(ekf.state());
    assert!((hq::rotation_matrix(&q_be) - q.to_rotation_matrix().into_inner().transpose()).amax() < 1e-15);
    assert!((q_be.norm() - 1.0).abs() < 1e-12);
}

#[test]
fn bad_input_is_refused_and_changes_nothing() {
    let config = PoseEkfConfig::thesis(thesis_camera(), Isometry3::identity());
    let start = PoseStart {
        t_ns: 0,
        world_from_body: UnitQuaternion::identity(),
        pos_earth_m: Vector3::zeros(),
        vel_earth_mps: Vector3::zeros(),
        std: [0.1; 7],
    };
    let mut ekf = PoseEkf::new(config, &start).unwrap();
    let before = ekf;
    let good =
        ImuSample { t_ns: 10_000_000, gyr_body_rps: Vector3::zeros(), acc_body_mps2: Vector3::new(0.0, 0.0, 9.81) };
    let nan = ImuSample { acc_body_mps2: Vector3::new(f64::NAN, 0.0, 0.0), ..good };
    assert_eq!(ekf.step(&nan).unwrap_err(), PoseEkfError::NonFinite);
    assert!(matches!(ekf.step(&ImuSample { t_ns: 0, ..good }), Err(PoseEkfError::TimeStep { .. })));
    assert!(matches!(ekf.step(&ImuSample { t_ns: 1_000_000_000, ..good }), Err(PoseEkfError::TimeStep { .. })));
    assert!(matches!(ekf.predict(0), Err(PoseEkfError::TimeStep { .. })));
    assert!(matches!(ekf.predict(-5), Err(PoseEkfError::TimeStep { .. })));
    assert_eq!(ekf, before);
    ekf.step(&good).unwrap();
    let after = ekf;
    assert!(matches!(ekf.update_vision(5, &[]), Err(PoseEkfError::NotSynchronised { .. })));
    let bad = Correspondence { pixel: Vector2::new(f64::INFINITY, 0.0), point_earth: Vector3::zeros() };
    assert_eq!(ekf.update_vision(10_000_000, &[bad]).unwrap_err(), PoseEkfError::NonFinite);
    assert_eq!(ekf, after);
    let mut bad_config = config;
    bad_config.acc_noise_mps2 = -1.0;
    assert!(matches!(PoseEkf::new(bad_config, &start), Err(PoseEkfError::Config(_))));
}
