//! Mechanics of the attitude UKF: the spec's tests 10–13, initialisation, rejections, bad input and state
//! round trips.

mod common;

use common::*;
use liefuse::attitude::{
    rotation_mean, sigma_points, wahba, AttitudeConfig, AttitudeError, AttitudeFilter, AttitudeState, Input, VectorUse,
    SIGMA_POINTS,
};
use liefuse::imu::ImuSample;
use liefuse::lie::so3;
use liefuse::nalgebra::{Matrix3, Matrix6, SMatrix, UnitQuaternion, Vector3, Vector6};
use liefuse::ConfigError;
use proptest::prelude::*;

const G: f64 = 9.81;

fn random_spd(r: &mut rand_chacha::ChaCha8Rng, scale: f64) -> Matrix6<f64> {
    let a = SMatrix::<f64, 6, 6>::from_fn(|_, _| normal(r)) * scale;
    a * a.transpose() + Matrix6::identity() * (scale * scale * 0.1)
}

fn random_state(r: &mut rand_chacha::ChaCha8Rng) -> AttitudeState<f64> {
    let q = random_rotation(r);
    let b = normal3(r) * 0.01;
    AttitudeState::new(0, q, b, random_spd(r, 0.1))
}

/// Body-frame accelerometer and magnetometer readings for a true orientation (ENU references, dip ~ 60°).
fn readings(world_from_body: &UnitQuaternion<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let field = Vector3::new(0.0, 20.0, -40.0);
    (world_from_body.inverse() * Vector3::new(0.0, 0.0, G), world_from_body.inverse() * field)
}

#[test]
fn sigma_points_and_weights_reproduce_mean_and_covariance() {
    // Spec test 10.
    let mut r = rng(31);
    for alpha in [0.3, 0.5, 1.0] {
        let config = AttitudeConfig { ukf_alpha: alpha, ..AttitudeConfig::default() };
        let filter = AttitudeFilter::<f64>::new(config).unwrap();
        let w = *filter.weights();
        assert!((w.gamma - alpha * 6f64.sqrt()).abs() < 1e-15);
        assert!((w.mean_center - (1.0 - 1.0 / (alpha * alpha))).abs() < 1e-12);
        assert!((w.cov_center - (w.mean_center + 3.0 - alpha * alpha)).abs() < 1e-12);
        assert!((w.other - 1.0 / (12.0 * alpha * alpha)).abs() < 1e-15);
        assert!((w.mean_center + 12.0 * w.other - 1.0).abs() < 1e-12, "Σ w_m = 1");
        for _ in 0..20 {
            let s = random_state(&mut r);
            let (rot, bias) = sigma_points(&s, w.gamma).unwrap();
            assert_eq!(rot.len(), SIGMA_POINTS);
            let (mean, _) = rotation_mean(&rot, &w, 4);
            assert!(angle_between(&mean, &s.world_from_body) < 1e-12, "the redrawn set's mean is X̂");
            let mut p = Matrix6::zeros();
            for i in 0..SIGMA_POINTS {
                let dr = so3::log(&(rot[i] * s.world_from_body.inverse()));
                let db = bias[i] - s.gyro_bias_rps;
                let q = Vector6::new(dr.x, dr.y, dr.z, db.x, db.y, db.z);
                p += q * q.transpose() * if i == 0 { w.cov_center } else { w.other };
            }
            assert!((p - s.covariance).abs().max() < 1e-12, "Σ w_c q qᵀ reproduces P");
        }
    }
}

#[test]
fn measurement_update_equals_the_unscented_quantities_of_the_thesis() {
    // Spec test 11: P_yy = P_RR + W and P_xy = P[:, 0:3] from the sigma points; the update is the thesis's
    // R̂⁺ = Exp((Kδ)_R)·R̂, b̂⁺ = b̂ + (Kδ)_b and P⁺ = J_l(P − K·P_yy·Kᵀ)J_lᵀ.
    let mut r = rng(32);
    let config = AttitudeConfig { acc_norm_gate: None, mag_norm_gate: None, ..AttitudeConfig::thesis() };
    let dt = 0.01;
    let dt_ns = 10_000_000;
    for _ in 0..50 {
        let mut state = random_state(&mut r);
        state.covariance = random_spd(&mut r, 0.02);
        let mut filter = AttitudeFilter::with_state(config, state).unwrap();
        let truth = so3::exp(&(normal3(&mut r) * 0.05)) * state.world_from_body;
        let (acc, mag) = readings(&truth);
        // The first magnetometer sample defines the reference; use it, then compare a second update.
        filter.update(&acc, Some(&mag), dt_ns).unwrap();
        let before = *filter.state().unwrap();
        let truth2 = so3::exp(&(normal3(&mut r) * 0.05)) * before.world_from_body;
        let (acc2, mag2) = readings(&truth2);
        let (acc2, mag2) = (acc2 + normal3(&mut r) * 0.05, mag2 + normal3(&mut r) * 0.5);
        let report = filter.update(&acc2, Some(&mag2), 2 * dt_ns).unwrap();
        assert_eq!((report.acc, report.mag, report.dof), (VectorUse::Used, VectorUse::Used, 3));
        let after = *filter.state().unwrap();

        let w = *filter.weights();
        let (rot, bias) = sigma_points(&before, w.gamma).unwrap();
        let (y_hat, _) = rotation_mean(&rot, &w, 4);
        assert!(angle_between(&y_hat, &before.world_from_body) < 1e-12, "Ŷ = R̂");
        let reference = before.mag_reference.unwrap();
        let var_a = config.acc_direction_noise_density.powi(2) / dt;
        let var_m = config.mag_direction_noise_density.powi(2) / dt;
        let obs = [
            wahba::DirectionObservation { body: acc2.normalize(), world: Vector3::z(), variance: var_a },
            wahba::DirectionObservation { body: mag2.normalize(), world: reference.direction_world(), variance: var_m },
        ];
        let big_w = wahba::covariance_world(&obs).unwrap();
        let mut p_yy = big_w;
        let mut p_xy = SMatrix::<f64, 6, 3>::zeros();
        for i in 0..SIGMA_POINTS {
            let z = so3::log(&(rot[i] * y_hat.inverse()));
            let dr = so3::log(&(rot[i] * before.world_from_body.inverse()));
            let db = bias[i] - before.gyro_bias_rps;
            let p = Vector6::new(dr.x, dr.y, dr.z, db.x, db.y, db.z);
            let wc = if i == 0 { w.cov_center } else { w.other };
            p_yy += z * z.transpose() * wc;
            p_xy += p * z.transpose() * wc;
        }
        let p_rr: Matrix3<f64> = before.covariance.fixed_view::<3, 3>(0, 0).into_owned();
        assert!((p_yy - (p_rr + big_w)).abs().max() < 1e-12);
        assert!((p_xy - before.covariance.fixed_view::<6, 3>(0, 0)).abs().max() < 1e-12);

        let y = wahba::solve(&obs).unwrap();
        let delta = so3::log(&(y * before.world_from_body.inverse()));
        assert!((delta - report.innovation).norm() < 1e-12);
        let k = p_xy * p_yy.try_inverse().unwrap();
        let phi = k * delta;
        let phi_r = Vector3::new(phi[0], phi[1], phi[2]);
        let expected_rot = so3::exp(&phi_r) * before.world_from_body;
        let expected_bias = before.gyro_bias_rps + Vector3::new(phi[3], phi[4], phi[5]);
        let mut jl = Matrix6::identity();
        jl.fixed_view_mut::<3, 3>(0, 0).copy_from(&so3::left_jacobian(&phi_r));
        let expected_p = jl * (before.covariance - k * p_yy * k.transpose()) * jl.transpose();
        assert!(angle_between(&after.world_from_body, &expected_rot) < 1e-12);
        assert!((after.gyro_bias_rps - expected_bias).norm() < 1e-12);
        assert!((after.covariance - expected_p).abs().max() < 1e-12);
        assert!((report.nis - delta.dot(&(p_yy.try_inverse().unwrap() * delta))).abs() < 1e-9);
    }
}

#[test]
fn noise_free_prediction_is_exact_gyro_integration() {
    // Spec test 12: with no noise, no bias and P → 0 the prediction is R_k·Exp(ω^m·h), the bias unchanged.
    let mut r = rng(33);
    let config =
        AttitudeConfig { gyro_noise_density: 1e-15, gyro_bias_random_walk: 1e-15, ..AttitudeConfig::default() };
    for _ in 0..100 {
        let start = AttitudeState::new(0, random_rotation(&mut r), Vector3::zeros(), Matrix6::identity() * 1e-24);
        let mut filter = AttitudeFilter::with_state(config, start).unwrap();
        let omega = normal3(&mut r);
        let h_ns = 5_000_000 + (1e7 * normal(&mut r).abs()).round() as i64;
        let h = h_ns as f64 * 1e-9;
        filter.predict(&omega, h_ns).unwrap();
        let expected = start.world_from_body * so3::exp(&(omega * h));
        assert!(angle_between(&filter.world_from_body().unwrap(), &expected) < 1e-12);
        assert_eq!(filter.gyro_bias_rps().unwrap(), Vector3::zeros());
    }
}

/// A sample of the simulation and its magnetometer reading.
type Sample = (ImuSample<f64>, Option<Vector3<f64>>);

/// Samples of the moving simulation of the thesis (60 Hz) as a generator, for long runs.
fn moving_samples(seed: u64, n: usize) -> impl Iterator<Item = (UnitQuaternion<f64>, Sample)> {
    let mut r = rng(seed);
    let mut truth = random_rotation(&mut r);
    let h = 1.0 / 60.0;
    (0..n).map(move |k| {
        let t = k as f64 * h;
        let omega = Vector3::new(0.8 * (0.7 * t).sin(), (1.1 * t + 1.0).sin(), 0.6 * (0.5 * t + 2.0).sin());
        let gyr = omega + Vector3::new(-0.06, 0.3, 0.3) + normal3(&mut r) * 0.12;
        truth *= so3::exp(&(omega * h));
        let (acc, mag) = readings(&truth);
        let sample = ImuSample { t_ns: t_ns(k + 1, h), gyr_body_rps: gyr, acc_body_mps2: acc + normal3(&mut r) * 0.1 };
        let mag = if k % 7 == 3 { None } else { Some(mag + normal3(&mut r) * 0.7) };
        (truth, (sample, mag))
    })
}

fn is_spd(p: &Matrix6<f64>) -> bool {
    (p - p.transpose()).abs().max() == 0.0 && p.cholesky().is_some() && p.iter().all(|x| x.is_finite())
}

#[test]
fn covariance_stays_symmetric_positive_definite_over_a_million_steps() {
    // Spec test 13: 10⁶ steps of the moving simulation, P symmetric positive definite at every step.
    // The simulated gyro noise, 0.12 rad/s per sample at 60 Hz, as a density.
    let config = AttitudeConfig { gyro_noise_density: 0.12 / 60f64.sqrt(), ..AttitudeConfig::thesis() };
    let mut filter = AttitudeFilter::<f64>::new(config).unwrap();
    let mut worst: f64 = 0.0;
    for (k, (truth, (sample, mag))) in moving_samples(34, 1_000_000).enumerate() {
        filter.step(&sample, mag.as_ref()).unwrap();
        let s = filter.state().unwrap();
        assert!(is_spd(&s.covariance), "step {k}: covariance not SPD");
        if k > 600 {
            worst = worst.max(angle_between(&s.world_from_body, &truth));
        }
    }
    assert!(worst.to_degrees() < 10.0, "the filter drifted: worst error {}°", worst.to_degrees());
}

#[test]
fn f32_filter_tracks_the_f64_filter() {
    // The thesis simulation (gyro bias 0.42 rad/s, 0.12 rad/s noise per sample) with the thesis's filter; the
    // default configuration is compared on real data in `attitude_real_data.rs`.
    let config = AttitudeConfig { gyro_noise_density: 0.12 / 60f64.sqrt(), ..AttitudeConfig::thesis() };
    let mut f64_filter = AttitudeFilter::<f64>::new(config).unwrap();
    let config32 =
        AttitudeConfig::<f32> { gyro_noise_density: (0.12 / 60f64.sqrt()) as f32, ..AttitudeConfig::thesis() };
    let mut f32_filter = AttitudeFilter::<f32>::new(config32).unwrap();
    let mut worst: f64 = 0.0;
    for (k, (_, (s, mag))) in moving_samples(35, 20_000).enumerate() {
        f64_filter.step(&s, mag.as_ref()).unwrap();
        let s32 = ImuSample {
            t_ns: s.t_ns,
            gyr_body_rps: s.gyr_body_rps.cast::<f32>(),
            acc_body_mps2: s.acc_body_mps2.cast(),
        };
        f32_filter.step(&s32, mag.map(|m| m.cast::<f32>()).as_ref()).unwrap();
        let c32 = f32_filter.state().unwrap().covariance;
        assert!(c32.cholesky().is_some() && c32.iter().all(|x| x.is_finite()), "f32 step {k}: covariance not SPD");
        let q32 = f32_filter.world_from_body().unwrap().cast::<f64>();
        worst = worst.max(angle_between(&q32, &f64_filter.world_from_body().unwrap()));
    }
    // The firmware's criterion (issue 5): f32 within 0.1° of f64 on the same samples.
    assert!(worst.to_degrees() < 0.1, "f32 and f64 differ by {}°", worst.to_degrees());
}

#[test]
fn initialisation_from_the_first_sample() {
    let mut r = rng(36);
    for _ in 0..50 {
        let truth = random_rotation(&mut r);
        let (acc, mag) = readings(&truth);
        let mut filter = AttitudeFilter::<f64>::new(AttitudeConfig::default()).unwrap();
        let report = filter.update(&acc, Some(&mag), 0).unwrap();
        assert!(report.initialized);
        assert!(angle_between(&filter.world_from_body().unwrap(), &truth) < 1e-9, "9D: the full orientation");
        let wxyz = filter.state().unwrap().world_from_body_wxyz();
        let q = filter.world_from_body().unwrap();
        assert_eq!(wxyz, [q.w, q.i, q.j, q.k], "w first");
        let reference = filter.state().unwrap().mag_reference.unwrap();
        assert!((reference.field_angle_rad - (20f64.atan2(-40.0))).abs() < 1e-9);

        let mut six = AttitudeFilter::<f64>::new(AttitudeConfig::default()).unwrap();
        six.update(&acc, None, 0).unwrap();
        let q = six.world_from_body().unwrap();
        assert!((q * acc.normalize() - Vector3::z()).norm() < 1e-9, "6D: gravity aligned with up");
    }
}

#[test]
fn six_axis_mode_leaves_heading_unobserved_and_fixes_inclination() {
    let config = AttitudeConfig { gyro_noise_density: 0.12 / 60f64.sqrt(), ..AttitudeConfig::thesis() };
    let mut filter = AttitudeFilter::<f64>::new(config).unwrap();
    let mut last = None;
    for (truth, (sample, _)) in moving_samples(37, 6000) {
        let report = filter.step(&sample, None).unwrap();
        if !report.initialized {
            assert_eq!((report.dof, report.mag), (2, VectorUse::Absent));
            assert_eq!(report.innovation.z, 0.0);
        }
        last = Some(truth);
    }
    let s = filter.state().unwrap();
    let truth = last.unwrap();
    let up_est = s.world_from_body.inverse() * Vector3::z();
    let up_true = truth.inverse() * Vector3::z();
    assert!(up_est.angle(&up_true).to_degrees() < 3.0, "inclination tracked");
    assert!(
        s.covariance[(2, 2)] > 10.0 * s.covariance[(0, 0)],
        "heading variance must stay large without a magnetometer"
    );
}

#[test]
fn disturbed_vectors_are_rejected_by_the_norm_gates() {
    let mut r = rng(38);
    let truth = random_rotation(&mut r);
    let (acc, mag) = readings(&truth);
    // The thesis's vector selector on raw samples (no low-pass, which would average the disturbance away).
    let mut filter = AttitudeFilter::<f64>::new(AttitudeConfig::thesis()).unwrap();
    filter.update(&acc, Some(&mag), 0).unwrap();
    let report = filter.update(&(acc * 1.5), Some(&mag), 10_000_000).unwrap();
    assert_eq!((report.acc, report.mag, report.dof), (VectorUse::RejectedNorm, VectorUse::NotUsable, 0));
    let report = filter.update(&acc, Some(&(mag * 2.0)), 20_000_000).unwrap();
    assert_eq!((report.acc, report.mag, report.dof), (VectorUse::Used, VectorUse::RejectedNorm, 2));
    let report = filter.update(&acc, Some(&(acc.normalize() * mag.norm())), 30_000_000).unwrap();
    assert_eq!(report.mag, VectorUse::RejectedParallel);
    let gated = AttitudeConfig { nis_gate: Some(16.0), ..AttitudeConfig::thesis() };
    let mut filter = AttitudeFilter::with_state(gated, *filter.state().unwrap()).unwrap();
    let before = *filter.state().unwrap();
    let wrong = so3::exp(&Vector3::new(0.0, 1.0, 0.0)) * truth;
    let (acc_w, mag_w) = readings(&wrong);
    let report = filter.update(&acc_w, Some(&mag_w), 40_000_000).unwrap();
    assert_eq!(report.acc, VectorUse::RejectedInnovation);
    // The rejected sample still took its interval: only the clocks move on.
    let clocks_moved = AttitudeState { t_ns: 40_000_000, measurement_t_ns: 40_000_000, ..before };
    assert_eq!(*filter.state().unwrap(), clocks_moved, "a gated update leaves the estimate");
}

#[test]
fn bad_input_is_an_error_and_leaves_the_state_untouched() {
    let mut filter = AttitudeFilter::<f64>::new(AttitudeConfig::default()).unwrap();
    let mut samples = moving_samples(39, 100);
    for (_, (s, mag)) in samples.by_ref().take(50) {
        filter.step(&s, mag.as_ref()).unwrap();
    }
    let (_, (good, _)) = samples.next().unwrap();
    let mag = Some(readings(&UnitQuaternion::identity()).1);
    let now = filter.state().unwrap().t_ns;
    let before = filter.clone();
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    let inf = Vector3::new(0.0, f64::INFINITY, 0.0);
    let max_dt_ns = (AttitudeConfig::<f64>::default().max_dt_s * 1e9) as i64;
    let cases: Vec<(ImuSample<f64>, Option<Vector3<f64>>, AttitudeError)> = vec![
        (ImuSample { gyr_body_rps: nan, ..good }, mag, AttitudeError::NonFinite(Input::Gyroscope)),
        (ImuSample { gyr_body_rps: inf, ..good }, mag, AttitudeError::NonFinite(Input::Gyroscope)),
        (ImuSample { acc_body_mps2: nan, ..good }, mag, AttitudeError::NonFinite(Input::Accelerometer)),
        (ImuSample { acc_body_mps2: Vector3::zeros(), ..good }, mag, AttitudeError::ZeroNorm(Input::Accelerometer)),
        (good, Some(inf), AttitudeError::NonFinite(Input::Magnetometer)),
        (good, Some(Vector3::zeros()), AttitudeError::ZeroNorm(Input::Magnetometer)),
        (ImuSample { t_ns: now, ..good }, mag, AttitudeError::NonPositiveTimeStep { previous_ns: now, t_ns: now }),
        (
            ImuSample { t_ns: now - 10_000_000, ..good },
            mag,
            AttitudeError::NonPositiveTimeStep { previous_ns: now, t_ns: now - 10_000_000 },
        ),
        (
            ImuSample { t_ns: now + max_dt_ns + 1, ..good },
            mag,
            AttitudeError::TimeStepTooLarge { previous_ns: now, t_ns: now + max_dt_ns + 1 },
        ),
        // The extremes of the clock: no wrapped-around interval.
        (
            ImuSample { t_ns: i64::MIN, ..good },
            mag,
            AttitudeError::NonPositiveTimeStep { previous_ns: now, t_ns: i64::MIN },
        ),
        (
            ImuSample { t_ns: i64::MAX, ..good },
            mag,
            AttitudeError::TimeStepTooLarge { previous_ns: now, t_ns: i64::MAX },
        ),
    ];
    for (sample, mag, expected) in cases {
        assert_eq!(filter.step(&sample, mag.as_ref()), Err(expected), "{sample:?} {mag:?}");
        assert_eq!(filter, before, "state changed by a rejected sample {sample:?}");
    }
    let later = now + 10_000_000;
    assert_eq!(filter.predict(&nan, later), Err(AttitudeError::NonFinite(Input::Gyroscope)));
    assert_eq!(filter.update(&Vector3::zeros(), None, later), Err(AttitudeError::ZeroNorm(Input::Accelerometer)));
    // A measurement older than the estimate.
    let acc = good.acc_body_mps2;
    assert_eq!(
        filter.update(&acc, None, now - 1),
        Err(AttitudeError::NonPositiveTimeStep { previous_ns: now, t_ns: now - 1 })
    );
    assert_eq!(filter, before);
    // The filter carries on normally afterwards: up to the boundary of max_dt_s, which is accepted.
    filter.step(&good, mag.as_ref()).unwrap();
    let t = filter.state().unwrap().t_ns;
    filter.step(&ImuSample { t_ns: t + max_dt_ns, ..good }, mag.as_ref()).unwrap();
    // An uninitialised filter cannot predict.
    let mut fresh = AttitudeFilter::<f64>::new(AttitudeConfig::default()).unwrap();
    assert_eq!(fresh.predict(&Vector3::zeros(), 0), Err(AttitudeError::NotInitialized));
}

#[test]
fn invalid_configuration_and_state_are_rejected() {
    let positive = "finite and > 0";
    let bad = [
        (AttitudeConfig { gyro_noise_density: f64::NAN, ..AttitudeConfig::default() }, "gyro_noise_density", positive),
        (
            AttitudeConfig { gyro_bias_random_walk: -1.0, ..AttitudeConfig::default() },
            "gyro_bias_random_walk",
            positive,
        ),
        (
            AttitudeConfig { acc_direction_noise_density: f64::INFINITY, ..AttitudeConfig::default() },
            "acc_direction_noise_density",
            positive,
        ),
        (AttitudeConfig { acc_norm_gate: Some(0.0), ..AttitudeConfig::default() }, "acc_norm_gate", positive),
        (
            AttitudeConfig { mag_field_angle_rad: Some(0.0), ..AttitudeConfig::default() },
            "mag_field_angle_rad",
            "finite and strictly between 0 and π (field not parallel to gravity)",
        ),
        (AttitudeConfig { ukf_alpha: 1.5, ..AttitudeConfig::default() }, "ukf_alpha", "finite, > 0 and ≤ 1"),
        (AttitudeConfig { mean_iterations: 0, ..AttitudeConfig::default() }, "mean_iterations", "between 1 and 10"),
        (AttitudeConfig { max_dt_s: 0.0, ..AttitudeConfig::default() }, "max_dt_s", positive),
    ];
    for (config, field, requirement) in bad {
        assert_eq!(AttitudeFilter::<f64>::new(config).unwrap_err(), ConfigError { field, requirement });
    }
    let mut r = rng(40);
    let good = random_state(&mut r);
    let mut not_spd = good;
    not_spd.covariance[(0, 0)] = -1.0;
    let mut nan_bias = good;
    nan_bias.gyro_bias_rps.x = f64::NAN;
    let measured_later = AttitudeState { measurement_t_ns: good.t_ns + 1, ..good };
    let mut filter = AttitudeFilter::with_state(AttitudeConfig::default(), good).unwrap();
    for s in [not_spd, nan_bias, measured_later] {
        assert_eq!(filter.set_state(s), Err(AttitudeError::InvalidState));
    }
    assert_eq!(
        *filter.state().unwrap(),
        AttitudeState { covariance: (good.covariance + good.covariance.transpose()) * 0.5, ..good }
    );
}

#[test]
fn state_round_trip_mid_sequence_gives_identical_results() {
    // Like VQF's test_setState: save the state mid-run, restore it into a new filter, continue identically.
    let samples: Vec<_> = moving_samples(41, 2000).map(|(_, s)| s).collect();
    let mut a = AttitudeFilter::<f64>::new(AttitudeConfig::default()).unwrap();
    for (s, m) in &samples[..1000] {
        a.step(s, m.as_ref()).unwrap();
    }
    let mut b = AttitudeFilter::with_state(AttitudeConfig::default(), *a.state().unwrap()).unwrap();
    for (s, m) in &samples[1000..] {
        a.step(s, m.as_ref()).unwrap();
        b.step(s, m.as_ref()).unwrap();
        assert_eq!(a.state(), b.state());
    }
}

#[test]
fn variable_rate_and_gaps_are_handled() {
    // The same motion sampled at an irregular rate with a 0.5 s gap still tracks the truth.
    let mut r = rng(42);
    let mut filter = AttitudeFilter::<f64>::new(AttitudeConfig::default()).unwrap();
    let mut truth = UnitQuaternion::identity();
    let mut t = 0.0f64;
    let mut t_now_ns = 0i64;
    for k in 0..20_000 {
        // Whole nanoseconds, so that the truth and the filter share the intervals.
        let dt_ns = if k == 10_000 { 500_000_000 } else { (2e6 + 8e6 * normal(&mut r).abs().min(1.0)).round() as i64 };
        let dt = dt_ns as f64 * 1e-9;
        let omega = Vector3::new((0.7 * t).sin(), 0.5 * (0.3 * t).cos(), 0.3);
        truth *= so3::exp(&(omega * dt));
        t += dt;
        let (acc, mag) = readings(&truth);
        t_now_ns += dt_ns;
        filter.step(&ImuSample { t_ns: t_now_ns, gyr_body_rps: omega, acc_body_mps2: acc }, Some(&mag)).unwrap();
        if k > 500 {
            let e = angle_between(&filter.world_from_body().unwrap(), &truth).to_degrees();
            assert!(e < 2.0, "step {k}: error {e}°");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5eed_0005),
        ..ProptestConfig::with_cases(64)
    })]

    #[test]
    fn any_sequence_of_valid_calls_keeps_the_covariance_spd(
        steps in proptest::collection::vec(
            (-20_000_000i64..200_000_000, proptest::array::uniform3(-20.0f64..20.0), proptest::array::uniform3(-30.0f64..30.0),
             proptest::option::of(proptest::array::uniform3(-60.0f64..60.0)), 0u8..3),
            1..200)
    ) {
        let mut filter = AttitudeFilter::<f64>::new(AttitudeConfig::default()).unwrap();
        // The clock advances by the drawn steps, some zero or negative (rejected), from wherever it is.
        let mut t_ns = 0i64;
        for (dt_ns, gyr, acc, mag, kind) in steps {
            let (gyr, acc, mag) = (Vector3::from(gyr), Vector3::from(acc), mag.map(Vector3::from));
            t_ns = filter.state().map_or(t_ns, |s| s.t_ns) + dt_ns;
            let before = filter.clone();
            let result = match kind {
                0 => filter.step(&ImuSample { t_ns, gyr_body_rps: gyr, acc_body_mps2: acc }, mag.as_ref()).map(|_| ()),
                1 => filter.predict(&gyr, t_ns),
                _ => filter.update(&acc, mag.as_ref(), t_ns).map(|_| ()),
            };
            if result.is_err() {
                prop_assert_eq!(&filter, &before);
            }
            if let Some(s) = filter.state() {
                prop_assert!(is_spd(&s.covariance));
                prop_assert!((s.world_from_body.quaternion().norm() - 1.0).abs() < 1e-9);
            }
        }
    }
}

#[cfg(feature = "mcap")]
#[test]
fn state_and_report_survive_a_serde_round_trip_exactly() {
    // The saved state (serde, here JSON) restores the filter bit for bit, like the in-memory round trip above.
    let samples: Vec<_> = moving_samples(43, 1500).map(|(_, s)| s).collect();
    let mut a = AttitudeFilter::<f64>::new(AttitudeConfig::default()).unwrap();
    let mut report = None;
    for (s, m) in &samples[..1000] {
        report = Some(a.step(s, m.as_ref()).unwrap());
    }
    let json = serde_json::to_string(a.state().unwrap()).unwrap();
    let state: AttitudeState<f64> = serde_json::from_str(&json).unwrap();
    assert_eq!(&state, a.state().unwrap());
    let report_json = serde_json::to_string(&report.unwrap()).unwrap();
    assert_eq!(serde_json::from_str::<liefuse::attitude::UpdateReport<f64>>(&report_json).unwrap(), report.unwrap());
    let mut b = AttitudeFilter::with_state(AttitudeConfig::default(), state).unwrap();
    for (s, m) in &samples[1000..] {
        a.step(s, m.as_ref()).unwrap();
        b.step(s, m.as_ref()).unwrap();
        assert_eq!(a.state(), b.state());
    }
}
