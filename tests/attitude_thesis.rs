//! The thesis experiments of Kang 2018 Sec. 4.3.6.1 (simulation), reproduced: the moving simulation from a 179.34°
//! initial error (Table 4.2), its convergence time, and the Monte-Carlo consistency (NEES) of the filter.

mod common;

use common::*;
use liefuse::attitude::{AttitudeConfig, AttitudeFilter, AttitudeState};
use liefuse::imu::ImuSample;
use liefuse::lie::so3;
use liefuse::nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};

/// Sample interval h₀ = 1/60 s.
const H: f64 = 1.0 / 60.0;
/// Per-sample gyro noise σ₀ = 0.12 rad/s and direction noises σ₁ = 0.01, σ₂ = 0.0158 (Sec. 4.3.6.1).
const SIGMA0: f64 = 0.12;
const SIGMA1: f64 = 0.01;
const SIGMA2: f64 = 0.0158;
/// Angle between the gravity and magnetic references, φ_s = 2.4 rad.
const PHI: f64 = 2.4;
/// 44 s of data.
const N: usize = 2640;

/// The thesis's sensor noise expressed as the densities of the configuration.
fn thesis_config() -> AttitudeConfig<f64> {
    AttitudeConfig {
        gyro_noise_density: SIGMA0 * H.sqrt(),
        gyro_bias_random_walk: 1e-3,
        acc_direction_noise_density: SIGMA1 * H.sqrt(),
        mag_direction_noise_density: SIGMA2 * H.sqrt(),
        acc_norm_gate: None,
        mag_norm_gate: None,
        mag_field_angle_rad: Some(PHI),
        ..AttitudeConfig::thesis()
    }
}

/// The moving data set: true orientations Ř_k and the filter samples; sample k carries ω^m_{k−1} and the
/// directions at k, so that the filter predicts with ω_k and then measures Y_{k+1} (Eqs. (4.3.31), (4.3.33)).
struct Run {
    truth: Vec<UnitQuaternion<f64>>,
    /// The samples with their magnetometer readings.
    samples: Vec<(ImuSample<f64>, Vector3<f64>)>,
    bias: Vector3<f64>,
}

/// A rich rotation standing in for the missing L3G4200D recording (spec test 15).
fn true_rate(t: f64) -> Vector3<f64> {
    Vector3::new(0.8 * (0.7 * t).sin(), 1.0 * (1.1 * t + 1.0).sin(), 0.6 * (0.5 * t + 2.0).sin())
}

fn simulate(seed: u64, moving: bool) -> Run {
    let mut r = rng(seed);
    let bias = if moving { Vector3::new(-0.06, 0.3, 0.3) } else { Vector3::zeros() };
    let up = Vector3::z();
    let field = Vector3::new(0.0, PHI.sin(), PHI.cos());
    let mut truth = vec![random_rotation(&mut r)];
    let mut samples = Vec::with_capacity(N);
    for k in 0..N {
        let t = k as f64 * H;
        let omega = if moving { true_rate(t) } else { Vector3::zeros() };
        let gyr = omega + bias + normal3(&mut r) * SIGMA0;
        let next = truth[k] * so3::exp(&(omega * H));
        let v1 = (next.inverse() * up + normal3(&mut r) * SIGMA1).normalize();
        let v2 = (next.inverse() * field + normal3(&mut r) * SIGMA2).normalize();
        truth.push(next);
        samples.push((ImuSample { t_ns: t_ns(k + 1, H), gyr_body_rps: gyr, acc_body_mps2: v1 * 9.81 }, v2 * 50.0));
    }
    Run { truth, samples, bias }
}

struct Outcome {
    mean_attitude_deg: f64,
    mean_bias_rps: f64,
    time_below_5deg_s: f64,
    time_bias_below_0_05_s: f64,
}

/// Initial estimate of the thesis: R̂₁ = Ř₁·Exp(a₁), a₁ = (3.13/√3)(1, 1, 1) (179.34°), b̂₁ = 0.
fn initial_state(truth0: &UnitQuaternion<f64>, p0: Matrix6<f64>) -> AttitudeState<f64> {
    let a1 = Vector3::new(1.0, 1.0, 1.0) * (3.13 / 3f64.sqrt());
    AttitudeState::new(0, truth0 * so3::exp(&a1), Vector3::zeros(), p0)
}

fn thesis_p0() -> Matrix6<f64> {
    Matrix6::from_diagonal(&Vector6::new(1.0, 1.0, 1.0, 0.25, 0.25, 0.25))
}

fn run_filter(run: &Run, config: AttitudeConfig<f64>) -> Outcome {
    let init = initial_state(&run.truth[0], thesis_p0());
    assert!((angle_between(&init.world_from_body, &run.truth[0]).to_degrees() - 179.34).abs() < 0.01);
    let mut filter = AttitudeFilter::with_state(config, init).unwrap();
    let (mut sum_att, mut sum_bias, mut count) = (0.0, 0.0, 0usize);
    let (mut below5, mut bias_below) = (None, None);
    for (k, (sample, mag)) in run.samples.iter().enumerate() {
        filter.step(sample, Some(mag)).unwrap();
        let t = (k + 1) as f64 * H;
        let s = angle_between(&filter.world_from_body().unwrap(), &run.truth[k + 1]).to_degrees();
        let d = (filter.gyro_bias_rps().unwrap() - run.bias).norm();
        if s < 5.0 && below5.is_none() {
            below5 = Some(t);
        } else if s >= 5.0 {
            below5 = None;
        }
        if d < 0.05 && bias_below.is_none() {
            bias_below = Some(t);
        } else if d >= 0.05 {
            bias_below = None;
        }
        if (10.0..=44.0).contains(&t) {
            sum_att += s;
            sum_bias += d;
            count += 1;
        }
    }
    Outcome {
        mean_attitude_deg: sum_att / count as f64,
        mean_bias_rps: sum_bias / count as f64,
        time_below_5deg_s: below5.unwrap_or(f64::INFINITY),
        time_bias_below_0_05_s: bias_below.unwrap_or(f64::INFINITY),
    }
}

#[test]
fn moving_simulation_beats_table_4_2_from_a_179_degree_start() {
    // Table 4.2, UKF on SO(3): 0.7594° and 0.0179 rad/s, mean absolute errors over t ∈ [10, 44] s.
    let seeds = [1u64, 2, 3, 4, 5, 6, 7, 8];
    let mut worst_att: f64 = 0.0;
    let mut worst_bias: f64 = 0.0;
    for seed in seeds {
        let o = run_filter(&simulate(seed, true), thesis_config());
        println!(
            "seed {seed}: mean attitude error {:.4}°, mean bias error {:.5} rad/s, below 5° after {:.3} s \
             (and stays), bias below 0.05 rad/s after {:.2} s",
            o.mean_attitude_deg, o.mean_bias_rps, o.time_below_5deg_s, o.time_bias_below_0_05_s
        );
        assert!(o.time_below_5deg_s < 10.0, "seed {seed}: no convergence from the 179° start");
        worst_att = worst_att.max(o.mean_attitude_deg);
        worst_bias = worst_bias.max(o.mean_bias_rps);
    }
    println!("worst over seeds: {worst_att:.4}° (thesis 0.7594°), {worst_bias:.5} rad/s (thesis 0.0179)");
    assert!(worst_att < 0.7594, "mean attitude error {worst_att}° not below the thesis's 0.7594°");
    assert!(worst_bias < 0.0179, "mean bias error {worst_bias} rad/s not below the thesis's 0.0179 rad/s");
}

/// The χ² quantile by the Wilson–Hilferty approximation (accurate to < 0.5% for k ≥ 30).
fn chi2_quantile(k: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

#[test]
fn monte_carlo_nees_is_inside_the_95_percent_band() {
    // 50 runs of the moving simulation whose truth follows the filter's own model (bias random walk of the
    // configured density, initial error drawn from P₀); the average NEES of the 6-D error [δθ, δb] over runs and
    // t ∈ [10, 44] s must lie inside the two-sided 95% χ² band for 6·M degrees of freedom divided by M.
    let runs = 50;
    let config = thesis_config();
    let p0 = Matrix6::from_diagonal(&Vector6::new(0.01, 0.01, 0.01, 4e-4, 4e-4, 4e-4));
    let l0 = p0.cholesky().unwrap().unpack();
    let (mut nees_sum, mut nees_count) = (0.0, 0usize);
    let (mut nis_sum, mut nis_count) = (0.0, 0usize);
    let up = Vector3::z();
    let field = Vector3::new(0.0, PHI.sin(), PHI.cos());
    for run in 0..runs {
        let seed = 1000 + run as u64;
        let mut r = rng(seed);
        let mut truth = random_rotation(&mut r);
        let mut bias = Vector3::new(-0.06, 0.3, 0.3);
        let e0 = l0
            * Vector6::new(
                normal(&mut r),
                normal(&mut r),
                normal(&mut r),
                normal(&mut r),
                normal(&mut r),
                normal(&mut r),
            );
        let init = AttitudeState::new(
            0,
            so3::exp(&-Vector3::new(e0[0], e0[1], e0[2])) * truth,
            bias - Vector3::new(e0[3], e0[4], e0[5]),
            p0,
        );
        let mut filter = AttitudeFilter::with_state(config, init).unwrap();
        let mut run_nees = 0.0;
        let mut run_count = 0;
        for k in 0..N {
            let t = k as f64 * H;
            let omega = true_rate(t);
            let gyr = omega + bias + normal3(&mut r) * SIGMA0;
            truth *= so3::exp(&(omega * H));
            bias += normal3(&mut r) * (config.gyro_bias_random_walk * H.sqrt());
            let v1 = (truth.inverse() * up + normal3(&mut r) * SIGMA1).normalize();
            let v2 = (truth.inverse() * field + normal3(&mut r) * SIGMA2).normalize();
            let sample = ImuSample { t_ns: t_ns(k + 1, H), gyr_body_rps: gyr, acc_body_mps2: v1 * 9.81 };
            let report = filter.step(&sample, Some(&(v2 * 50.0))).unwrap();
            if (10.0..=44.0).contains(&((k + 1) as f64 * H)) {
                let s = filter.state().unwrap();
                let e_rot = so3::log(&(truth * s.world_from_body.inverse()));
                let e_b = bias - s.gyro_bias_rps;
                let e = Vector6::new(e_rot.x, e_rot.y, e_rot.z, e_b.x, e_b.y, e_b.z);
                let nees = e.dot(&(s.covariance.try_inverse().unwrap() * e));
                run_nees += nees;
                run_count += 1;
                nis_sum += report.nis;
                nis_count += 1;
            }
        }
        nees_sum += run_nees / run_count as f64;
        nees_count += 1;
    }
    let anees = nees_sum / nees_count as f64;
    let m = runs as f64;
    let (lo, hi) = (chi2_quantile(6.0 * m, -1.959964) / m, chi2_quantile(6.0 * m, 1.959964) / m);
    let anis = nis_sum / nis_count as f64;
    println!("average NEES {anees:.3} over {runs} runs (95% band [{lo:.3}, {hi:.3}]); average NIS {anis:.3} (3 dof)");
    assert!(anees > lo && anees < hi, "average NEES {anees} outside [{lo}, {hi}]");
    assert!((anis - 3.0).abs() < 0.3, "average NIS {anis} far from its 3 degrees of freedom");
}

#[test]
fn the_f32_filter_also_beats_table_4_2() {
    for seed in [1u64, 2, 3] {
        let run = simulate(seed, true);
        let c64 = thesis_config();
        let config = AttitudeConfig::<f32> {
            gyro_noise_density: c64.gyro_noise_density as f32,
            gyro_bias_random_walk: c64.gyro_bias_random_walk as f32,
            acc_direction_noise_density: c64.acc_direction_noise_density as f32,
            mag_direction_noise_density: c64.mag_direction_noise_density as f32,
            acc_norm_gate: None,
            mag_norm_gate: None,
            mag_field_angle_rad: Some(PHI as f32),
            ..AttitudeConfig::thesis()
        };
        let init = initial_state(&run.truth[0], thesis_p0());
        let init32 = AttitudeState::new(
            0,
            init.world_from_body.cast::<f32>(),
            init.gyro_bias_rps.cast::<f32>(),
            init.covariance.cast::<f32>(),
        );
        let mut filter = AttitudeFilter::with_state(config, init32).unwrap();
        let (mut sum_att, mut sum_bias, mut count) = (0.0, 0.0, 0usize);
        for (k, (s, mag)) in run.samples.iter().enumerate() {
            let s32 = ImuSample {
                t_ns: s.t_ns,
                gyr_body_rps: s.gyr_body_rps.cast::<f32>(),
                acc_body_mps2: s.acc_body_mps2.cast(),
            };
            filter.step(&s32, Some(&mag.cast::<f32>())).unwrap();
            if (10.0..=44.0).contains(&((k + 1) as f64 * H)) {
                let q = filter.world_from_body().unwrap().cast::<f64>();
                sum_att += angle_between(&q, &run.truth[k + 1]).to_degrees();
                sum_bias += (filter.gyro_bias_rps().unwrap().cast::<f64>() - run.bias).norm();
                count += 1;
            }
        }
        let (att, bias) = (sum_att / count as f64, sum_bias / count as f64);
        println!("f32 seed {seed}: mean attitude error {att:.4}°, mean bias error {bias:.5} rad/s");
        assert!(att < 0.7594 && bias < 0.0179, "f32 seed {seed}: {att}° {bias} rad/s");
    }
}
