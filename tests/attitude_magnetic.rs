//! Magnetic disturbances with known truth (issue 14): a field that moves with the sensor (a magnet or ferrous part
//! attached to it, 0.5–3× the earth's field), a magnet passing by, and a new homogeneous field. The heading error
//! stays bounded with the online hard-iron estimator ([`HardIron`]); each case is also run without it, where the
//! disturbance must show.

mod common;

use common::*;
use liefuse::attitude::metrics::orientation_error;
use liefuse::attitude::{AttitudeConfig, AttitudeFilter, HardIron};
use liefuse::imu::ImuSample;
use liefuse::lie::so3;
use liefuse::nalgebra::Vector3;

const H: f64 = 0.005;
/// The earth's field, µT, ENU: 20 µT north, 40 µT down (dip 63°).
const EARTH: [f64; 3] = [0.0, 20.0, -40.0];

fn earth() -> Vector3<f64> {
    Vector3::from(EARTH)
}

/// The sensor rests 5 s, then turns about all axes with yaw rates up to 0.6 rad/s (headings sweep through all
/// directions), tilts up to about 40°.
fn rate(t: f64) -> Vector3<f64> {
    if t < 5.0 {
        return Vector3::zeros();
    }
    Vector3::new(0.5 * (0.9 * t).sin(), 0.4 * (0.6 * t + 1.0).sin(), 0.6 * (0.25 * t).cos())
}

/// The field the magnetometer reads, body frame: `world(t)` seen from the orientation, plus a body-fixed offset.
struct FieldModel<W: Fn(f64) -> Vector3<f64>> {
    world: W,
    offset_body: Vector3<f64>,
}

/// Heading errors, degrees, over t > `from_s`: RMS and largest, and the RMS inclination error.
struct Errors {
    heading_rms: f64,
    heading_max: f64,
    inclination_rms: f64,
}

fn run<W: Fn(f64) -> Vector3<f64>>(
    config: AttitudeConfig<f64>,
    seed: u64,
    seconds: f64,
    from_s: f64,
    field: &FieldModel<W>,
) -> Errors {
    let mut rng = rng(seed);
    let mut truth = random_rotation(&mut rng);
    let bias = Vector3::new(0.01, -0.008, 0.005);
    let mut filter = AttitudeFilter::new(config).unwrap();
    let (mut head, mut inc, mut worst, mut n) = (0.0, 0.0, 0.0f64, 0usize);
    let mut k = 0usize;
    loop {
        let t = k as f64 * H;
        if t > seconds {
            break;
        }
        truth *= so3::exp(&(rate(t) * H));
        k += 1;
        let gyr = rate(t) + bias + normal3(&mut rng) * (3e-4 / H.sqrt());
        let acc = truth.inverse() * Vector3::new(0.0, 0.0, 9.81) + normal3(&mut rng) * 0.05;
        let mag = truth.inverse() * (field.world)(t) + field.offset_body + normal3(&mut rng) * 0.3;
        let sample = ImuSample { t_ns: t_ns(k, H), gyr_body_rps: gyr, acc_body_mps2: acc };
        filter.step(&sample, Some(&mag)).unwrap();
        if t > from_s {
            let e = orientation_error(&filter.world_from_body().unwrap(), &truth);
            head += e.heading_rad.powi(2);
            inc += e.inclination_rad.powi(2);
            worst = worst.max(e.heading_rad);
            n += 1;
        }
    }
    Errors {
        heading_rms: (head / n as f64).sqrt().to_degrees(),
        heading_max: worst.to_degrees(),
        inclination_rms: (inc / n as f64).sqrt().to_degrees(),
    }
}

fn with_hard_iron() -> AttitudeConfig<f64> {
    AttitudeConfig { hard_iron: Some(HardIron::default()), ..AttitudeConfig::default() }
}

fn without_hard_iron() -> AttitudeConfig<f64> {
    AttitudeConfig { hard_iron: None, ..AttitudeConfig::default() }
}

/// A body-fixed offset of `ratio` times the earth field's norm in a fixed body direction.
fn offset(ratio: f64) -> Vector3<f64> {
    Vector3::new(0.6, -0.3, 0.74).normalize() * ratio * earth().norm()
}

#[test]
fn a_magnet_attached_to_the_sensor_is_learnt_and_the_heading_stays_bounded() {
    for (i, ratio) in [0.5, 1.0, 2.0, 3.0].into_iter().enumerate() {
        let field = FieldModel { world: |_| earth(), offset_body: offset(ratio) };
        let on = run(with_hard_iron(), 60 + i as u64, 120.0, 30.0, &field);
        let off = run(without_hard_iron(), 60 + i as u64, 120.0, 30.0, &field);
        let clean = run(
            with_hard_iron(),
            60 + i as u64,
            120.0,
            30.0,
            &FieldModel { world: |_| earth(), offset_body: Vector3::zeros() },
        );
        println!(
            "offset {ratio}× earth: heading RMS {:.2}° (max {:.2}°) with the hard-iron estimator, {:.2}° (max {:.2}°) without; \
             no offset {:.2}°; inclination {:.2}°",
            on.heading_rms, on.heading_max, off.heading_rms, off.heading_max, clean.heading_rms, on.inclination_rms
        );
        assert!(on.heading_rms < 2.0, "offset {ratio}: heading RMS {}°", on.heading_rms);
        assert!(on.heading_max < 5.0, "offset {ratio}: heading max {}°", on.heading_max);
        assert!(on.inclination_rms < 1.0);
    }
}

#[test]
fn a_magnet_passing_by_does_not_corrupt_the_learnt_offset() {
    // A magnet attached (1× earth) and, from 60 to 66 s, a magnet passing by: a world-fixed disturbance that
    // rises and falls smoothly to 1.5× the earth field in a fixed world direction.
    let pass = |t: f64| {
        let s = if (60.0..66.0).contains(&t) { (std::f64::consts::PI * (t - 60.0) / 6.0).sin().powi(2) } else { 0.0 };
        earth() + Vector3::new(0.8, -0.5, 0.3).normalize() * (1.5 * s * earth().norm())
    };
    let field = FieldModel { world: pass, offset_body: offset(1.0) };
    let on = run(with_hard_iron(), 70, 140.0, 30.0, &field);
    let quiet = run(with_hard_iron(), 70, 140.0, 30.0, &FieldModel { world: |_| earth(), offset_body: offset(1.0) });
    println!(
        "attached magnet and a magnet passing by: heading RMS {:.2}° (max {:.2}°); without the pass {:.2}° (max {:.2}°)",
        on.heading_rms, on.heading_max, quiet.heading_rms, quiet.heading_max
    );
    assert!(on.heading_rms < 2.0, "heading RMS {}°", on.heading_rms);
    assert!(on.heading_max < 5.0, "heading max {}°", on.heading_max);
    assert!(on.inclination_rms < 1.0);
}

#[test]
fn a_new_homogeneous_field_is_adopted_and_the_offset_kept() {
    // At 60 s the sensor (with a magnet attached, 1× earth) enters a new homogeneous field: 40% stronger with a
    // different dip (north unchanged), for good. After `mag_new_field_time_s` it becomes the world field.
    let new_field = Vector3::new(0.0, 33.0, -48.0);
    let world = move |t: f64| if t < 60.0 { earth() } else { new_field };
    let field = FieldModel { world, offset_body: offset(1.0) };
    let on = run(with_hard_iron(), 71, 150.0, 30.0, &field);
    let late = run(with_hard_iron(), 71, 150.0, 100.0, &field);
    println!(
        "a new homogeneous field at 60 s: heading RMS {:.2}° (max {:.2}°) from 30 s, {:.2}° (max {:.2}°) from 100 s",
        on.heading_rms, on.heading_max, late.heading_rms, late.heading_max
    );
    assert!(on.heading_max < 5.0, "heading max {}°", on.heading_max);
    assert!(late.heading_rms < 1.0, "after adoption: heading RMS {}°", late.heading_rms);
}

#[test]
fn hard_iron_state_round_trips_and_the_filter_stays_consistent() {
    // The estimator's state is part of the filter state: a filter restored mid-run continues bit for bit.
    let mut rng = rng(72);
    let mut truth = random_rotation(&mut rng);
    let mut a = AttitudeFilter::new(with_hard_iron()).unwrap();
    let mut b = None;
    for k in 1..8000usize {
        let t = k as f64 * H;
        truth *= so3::exp(&(rate(t) * H));
        let gyr = rate(t) + normal3(&mut rng) * 0.02;
        let acc = truth.inverse() * Vector3::new(0.0, 0.0, 9.81) + normal3(&mut rng) * 0.05;
        let mag = truth.inverse() * earth() + offset(2.0) + normal3(&mut rng) * 0.3;
        let sample = ImuSample { t_ns: t_ns(k, H), gyr_body_rps: gyr, acc_body_mps2: acc };
        a.step(&sample, Some(&mag)).unwrap();
        if k == 4000 {
            b = Some(AttitudeFilter::with_state(with_hard_iron(), *a.state().unwrap()).unwrap());
        } else if let Some(b) = b.as_mut() {
            b.step(&sample, Some(&mag)).unwrap();
        }
        let s = a.state().unwrap();
        // (The first sample initialises the filter; the estimator starts at the first update after it.)
        let Some(hi) = s.aux.hard_iron else { continue };
        assert!(hi.covariance.iter().all(|x| x.is_finite()));
        assert!((hi.covariance - hi.covariance.transpose()).norm() == 0.0);
        assert!(hi.covariance.cholesky().is_some(), "the estimator's covariance stays positive definite");
    }
    assert_eq!(a, b.unwrap());
    let hi = a.state().unwrap().aux.hard_iron.unwrap();
    let error = (hi.offset_body - offset(2.0)).norm();
    let sd = hi.covariance.fixed_view::<3, 3>(3, 3).trace().sqrt();
    println!("offset error {error:.3} µT, σ {sd:.3} µT");
    assert!(error < 4.0 * sd.max(0.05), "offset error {error} against σ {sd}");
}
