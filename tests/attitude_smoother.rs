//! The offline smoother ([`AttitudeFilter::smooth`]) on simulated data with known truth: it must be closer to the
//! truth than the causal filter it starts from and leave the filter in the causal filter's state; in one pass (no
//! accelerometer low-pass configured) its last estimate is the filter's.

mod common;

use common::*;
use liefuse::attitude::metrics::orientation_error;
use liefuse::attitude::{AttitudeConfig, AttitudeFilter};
use liefuse::imu::ImuSample;
use liefuse::lie::so3;
use liefuse::nalgebra::{UnitQuaternion, Vector3};

const H: f64 = 0.005;

/// The samples, the magnetometer readings and the true orientations.
type Recording = (Vec<ImuSample<f64>>, Vec<Vector3<f64>>, Vec<UnitQuaternion<f64>>);

/// 90 s at 200 Hz: rest, then rotations; a constant gyro bias; linear accelerations of ±1 m/s².
fn simulate(seed: u64) -> Recording {
    let mut rng = rng(seed);
    let mut truth = random_rotation(&mut rng);
    let bias = Vector3::new(0.01, -0.008, 0.005);
    let field = Vector3::new(0.0, 20.0, -40.0);
    let (mut samples, mut mags, mut truths) = (Vec::new(), Vec::new(), Vec::new());
    for k in 1..=18_000usize {
        let t = k as f64 * H;
        let w = if t < 5.0 {
            Vector3::zeros()
        } else {
            Vector3::new(0.8 * (0.9 * t).sin(), 0.6 * (0.6 * t + 1.0).sin(), 0.7 * (0.3 * t).cos())
        };
        truth *= so3::exp(&(w * H));
        let a = Vector3::new((1.3 * t).sin(), (0.7 * t).cos(), 0.0);
        samples.push(ImuSample {
            t_ns: t_ns(k, H),
            gyr_body_rps: w + bias + normal3(&mut rng) * (1e-3 / H.sqrt()),
            acc_body_mps2: truth.inverse() * (Vector3::new(0.0, 0.0, 9.81) + a) + normal3(&mut rng) * 0.1,
        });
        mags.push(truth.inverse() * field + normal3(&mut rng) * 0.5);
        truths.push(truth);
    }
    (samples, mags, truths)
}

fn rms_deg(estimates: &[UnitQuaternion<f64>], truths: &[UnitQuaternion<f64>], from: usize) -> (f64, f64) {
    let (mut inc, mut total) = (0.0, 0.0);
    for (e, t) in estimates[from..].iter().zip(&truths[from..]) {
        let err = orientation_error(e, t);
        inc += err.inclination_rad.powi(2);
        total += err.total_rad.powi(2);
    }
    let n = (estimates.len() - from) as f64;
    ((total / n).sqrt().to_degrees(), (inc / n).sqrt().to_degrees())
}

fn compare(config: AttitudeConfig<f64>, seed: u64, with_mag: bool) -> ((f64, f64), (f64, f64)) {
    let (samples, mags, truths) = simulate(seed);
    let mag = |k: usize| with_mag.then(|| mags[k]);
    let mut causal = AttitudeFilter::new(config).unwrap();
    let forward: Vec<_> = samples
        .iter()
        .enumerate()
        .map(|(k, s)| {
            causal.step(s, mag(k).as_ref()).unwrap();
            causal.world_from_body().unwrap()
        })
        .collect();
    let mut offline = AttitudeFilter::new(config).unwrap();
    let smoothed = offline.smooth(&samples, with_mag.then_some(&mags[..])).unwrap();
    let smoothed: Vec<_> = smoothed.iter().map(|s| s.unwrap().world_from_body).collect();
    assert_eq!(offline, causal, "the filter ends in the causal pass's state");
    let end = angle_between(smoothed.last().unwrap(), forward.last().unwrap());
    if config.acc_lowpass_time_s.is_none() {
        // One pass: the smoothed estimate at the end is the filter's.
        assert!(end < 1e-9, "the last smoothed estimate is {end} rad from the filter's");
    } else {
        // The smoothing ran on a second pass over the zero-phase low-passed accelerometer, whose end differs.
        println!("last smoothed estimate {:.4}° from the causal filter's", end.to_degrees());
    }
    // Scored after the 5 s rest, as BROAD scores motion.
    (rms_deg(&forward, &truths, 1000), rms_deg(&smoothed, &truths, 1000))
}

#[test]
fn the_smoother_is_closer_to_the_truth_than_the_causal_filter() {
    for (name, config) in [
        ("thesis", AttitudeConfig::<f64>::thesis()),
        ("thesis at 60 Hz", AttitudeConfig { update_rate_hz: Some(60.0), ..AttitudeConfig::thesis() }),
        ("default", AttitudeConfig::default()),
    ] {
        for with_mag in [true, false] {
            let ((f_total, f_inc), (s_total, s_inc)) = compare(config, 81, with_mag);
            println!(
                "{name}, {}: total RMSE causal {f_total:.3}°, smoothed {s_total:.3}°; inclination {f_inc:.3}° → {s_inc:.3}°",
                if with_mag { "9D" } else { "6D" }
            );
            assert!(s_inc < f_inc, "{name}: inclination {s_inc}° not below {f_inc}°");
            if with_mag {
                assert!(s_total < f_total, "{name}: total {s_total}° not below {f_total}°");
            }
        }
    }
}
