//! Sensor faults with a defined behaviour, on synthetic data with known truth (100 Hz, noise and a gyro bias):
//! a clipped gyro (known range, or detected as pinned), stuck gyro and accelerometer, a saturated accelerometer,
//! dropped samples and bursts, a magnetometer that goes to zero, and the reset of a filter whose innovations stay
//! inconsistent. Each test also runs without the fault handling (`faults: None`) where that shows what it buys.

use liefuse::attitude::{AttitudeConfig, AttitudeError, AttitudeFilter, AttitudeState, Input, VectorUse};
use liefuse::imu::ImuSample;
use liefuse::nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const DT_NS: i64 = 10_000_000;
const G: f64 = 9.81;

/// True orientations and readings of a motion given by its body rate over time.
struct Sim {
    truth: Vec<UnitQuaternion<f64>>,
    samples: Vec<ImuSample<f64>>,
    mags: Vec<Vector3<f64>>,
}

fn simulate(seconds: f64, rate_body: impl Fn(f64) -> Vector3<f64>, seed: u64) -> Sim {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (gn, an, mn) =
        (Normal::new(0.0, 0.003).unwrap(), Normal::new(0.0, 0.02).unwrap(), Normal::new(0.0, 0.2).unwrap());
    let bias = Vector3::new(0.004, -0.003, 0.002);
    let mag_world = Vector3::new(0.0, 20.0, -40.0);
    let mut q = UnitQuaternion::from_euler_angles(0.1, -0.05, 0.3);
    let n = (seconds / 1e-2) as usize;
    let mut sim = Sim { truth: Vec::new(), samples: Vec::new(), mags: Vec::new() };
    for k in 0..n {
        let t = k as f64 * 1e-2;
        let w = rate_body(t);
        if k > 0 {
            q *= UnitQuaternion::from_scaled_axis(w * 1e-2);
        }
        let noise = |d: &Normal<f64>, rng: &mut ChaCha8Rng| Vector3::new(d.sample(rng), d.sample(rng), d.sample(rng));
        sim.truth.push(q);
        sim.samples.push(ImuSample {
            t_ns: 1_000_000_000 + k as i64 * DT_NS,
            gyr_body_rps: w + bias + noise(&gn, &mut rng),
            acc_body_mps2: q.inverse() * Vector3::new(0.0, 0.0, G) + noise(&an, &mut rng),
        });
        sim.mags.push(q.inverse() * mag_world + noise(&mn, &mut rng));
    }
    sim
}

fn angle_deg(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b).to_degrees()
}

fn inclination_deg(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    (a.inverse() * Vector3::z()).angle(&(b.inverse() * Vector3::z())).to_degrees()
}

/// Runs `sim` (samples possibly altered by `fault`) and returns the orientation error per sample (NaN before the
/// filter is initialised) and the reports.
fn run(
    sim: &Sim,
    config: AttitudeConfig<f64>,
    mag: bool,
    fault: impl Fn(usize, &mut ImuSample<f64>),
) -> (Vec<f64>, Vec<f64>, Vec<liefuse::attitude::UpdateReport<f64>>) {
    let mut f = AttitudeFilter::new(config).unwrap();
    let (mut total, mut incl, mut reports) = (Vec::new(), Vec::new(), Vec::new());
    for (k, s) in sim.samples.iter().enumerate() {
        let mut s = *s;
        fault(k, &mut s);
        let r = f.step(&s, mag.then_some(&sim.mags[k])).unwrap();
        reports.push(r);
        let q = f.world_from_body().unwrap();
        total.push(angle_deg(&q, &sim.truth[k]));
        incl.push(inclination_deg(&q, &sim.truth[k]));
    }
    (total, incl, reports)
}

fn max(v: &[f64]) -> f64 {
    v.iter().cloned().fold(0.0, f64::max)
}

/// 2 s at rest, then 6 s spinning about the body z axis at 10 rad/s with a 1 rad/s wobble about x, then 6 s of
/// slow motion: a 7.36 rad/s gyro clips the z axis for the whole spin.
fn spin(t: f64) -> Vector3<f64> {
    if (2.0..8.0).contains(&t) {
        Vector3::new((t * 3.0).sin(), 0.0, 10.0)
    } else {
        Vector3::new(0.2 * (t * 0.7).sin(), 0.1 * (t * 0.5).cos(), 0.0)
    }
}

fn clip(range: f64) -> impl Fn(usize, &mut ImuSample<f64>) {
    move |_, s| s.gyr_body_rps = s.gyr_body_rps.map(|w| w.clamp(-range, range))
}

#[test]
fn a_clipped_gyro_is_detected_and_the_heading_recovers_on_the_field() {
    let sim = simulate(14.0, spin, 1);
    let known = AttitudeConfig {
        faults: Some(liefuse::attitude::FaultDetection { gyro_range_rps: Some(7.36), ..Default::default() }),
        ..AttitudeConfig::default()
    };
    let after = 1000..1400; // 2–6 s after the clipping ends
    for (name, config) in [("range known", known), ("pinned, range unknown", AttitudeConfig::default())] {
        let (total, _, reports) = run(&sim, config, true, clip(7.36));
        let clipped = reports.iter().filter(|r| r.gyro_clipped_axes & 0b100 != 0).count();
        assert!(clipped > 590, "{name}: {clipped} of the 600 clipped samples found");
        assert!(reports[..200].iter().all(|r| r.gyro_clipped_axes == 0), "{name}: no clipping at rest");
        let worst_after = max(&total[after.clone()]);
        assert!(worst_after < 3.0, "{name}: {worst_after:.2} deg 2-6 s after the clipping");
        assert!(max(&total[200..800]) < 30.0, "{name}: {:.1} deg during the clipping", max(&total[200..800]));
    }
    let unhandled = AttitudeConfig { faults: None, ..AttitudeConfig::default() };
    let (total, _, _) = run(&sim, unhandled, true, clip(7.36));
    assert!(max(&total[after]) > 20.0, "without the handling the error stays large: {:.1}", max(&total[1000..1400]));
}

#[test]
fn a_stuck_accelerometer_is_not_used_and_the_gyro_holds_the_tilt() {
    // Tilting about x at 0.5 rad/s for 4 s while the accelerometer repeats its last reading.
    let sim =
        simulate(8.0, |t| if (2.0..6.0).contains(&t) { Vector3::new(0.5, 0.0, 0.0) } else { Vector3::zeros() }, 2);
    let frozen = sim.samples[200].acc_body_mps2;
    let stuck = |k: usize, s: &mut ImuSample<f64>| {
        if (200..600).contains(&k) {
            s.acc_body_mps2 = frozen;
        }
    };
    let (_, incl, reports) = run(&sim, AttitudeConfig::default(), false, stuck);
    assert!(reports[300..600].iter().all(|r| r.acc != VectorUse::Used), "the stuck accelerometer is not used");
    assert!(reports[300..600].iter().any(|r| r.acc == VectorUse::RejectedFault));
    let worst = max(&incl[200..620]);
    let (_, incl_off, _) = run(&sim, AttitudeConfig { faults: None, ..AttitudeConfig::default() }, false, stuck);
    let worst_off = max(&incl_off[200..620]);
    assert!(worst < 2.0 && worst_off > 2.0 * worst, "with {worst:.2} deg, without {worst_off:.2} deg");
}

#[test]
fn a_stuck_gyro_lets_gravity_take_over() {
    // The gyro repeats a reading while the body tilts about x at 0.5 rad/s for 4 s.
    let sim =
        simulate(8.0, |t| if (2.0..6.0).contains(&t) { Vector3::new(0.5, 0.0, 0.0) } else { Vector3::zeros() }, 3);
    let frozen = sim.samples[190].gyr_body_rps;
    let stuck = |k: usize, s: &mut ImuSample<f64>| {
        if (190..600).contains(&k) {
            s.gyr_body_rps = frozen;
        }
    };
    let (_, incl, reports) = run(&sim, AttitudeConfig::default(), false, stuck);
    assert!(reports[300..600].iter().filter(|r| r.gyro_stuck).count() > 250, "the stuck gyro is found");
    let (_, incl_off, _) = run(&sim, AttitudeConfig { faults: None, ..AttitudeConfig::default() }, false, stuck);
    let (worst, worst_off) = (max(&incl[400..600]), max(&incl_off[400..600]));
    assert!(worst < 10.0 && worst_off > 2.0 * worst, "with {worst:.2} deg, without {worst_off:.2} deg");
}

#[test]
fn a_saturated_accelerometer_is_rejected_by_the_norm_gate() {
    let sim = simulate(6.0, |t| Vector3::new(0.0, 0.3 * t.sin(), 0.0), 4);
    // A shock: 0.3 s with the x axis at the 16 g range limit.
    let shock = |k: usize, s: &mut ImuSample<f64>| {
        if (300..330).contains(&k) {
            s.acc_body_mps2.x = 156.9;
        }
    };
    // Pinned beyond 2 g, the readings are found after `pinned_samples` (3) and kept out of the low-pass; with the
    // range known, from the first. (The two samples before the pinning shows enter the low-pass: several degrees
    // for a few seconds, against tens of degrees without the handling.) Without the handling the shock fills the 2 s low-pass and tilts the estimate.
    let known = AttitudeConfig {
        faults: Some(liefuse::attitude::FaultDetection { acc_range_mps2: Some(156.9), ..Default::default() }),
        ..AttitudeConfig::default()
    };
    let (_, clean, _) = run(&sim, AttitudeConfig::default(), false, |_, _| {});
    let baseline = max(&clean[300..600]);
    for (name, config, first, margin) in
        [("range known", known, 300, 0.2), ("pinned", AttitudeConfig::default(), 302, 8.0)]
    {
        let (_, incl, reports) = run(&sim, config, false, shock);
        // (Between the 60 Hz updates the samples are gathered: `Pending`.)
        let shocked = &reports[first..330];
        assert!(shocked.iter().all(|r| matches!(r.acc, VectorUse::RejectedFault | VectorUse::Pending)), "{name}");
        assert!(shocked.iter().filter(|r| r.acc == VectorUse::RejectedFault).count() >= 4, "{name}");
        let worst = max(&incl[300..600]);
        assert!(worst < baseline + margin, "{name}: {worst:.2} deg, {baseline:.2} without the shock");
    }
    let (_, incl, _) = run(&sim, AttitudeConfig { faults: None, ..AttitudeConfig::default() }, false, shock);
    assert!(max(&incl[300..600]) > 20.0, "without the handling: {:.2} deg", max(&incl[300..600]));
}

#[test]
fn dropped_samples_and_bursts_up_to_max_dt_are_integrated_longer_gaps_refused() {
    let sim = simulate(20.0, |t| Vector3::new(0.3 * (t * 0.8).sin(), 0.2 * (t * 0.5).cos(), 0.1), 5);
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let keep: Vec<bool> = (0..sim.samples.len())
        .map(|k| !((900..990).contains(&k)) && rand::RngExt::random_bool(&mut rng, 0.9))
        .collect();
    let mut f = AttitudeFilter::new(AttitudeConfig::default()).unwrap();
    let (mut worst, mut worst_gap, mut after_gap): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for (k, s) in sim.samples.iter().enumerate() {
        if keep[k] {
            let r = f.step(s, Some(&sim.mags[k])).unwrap();
            assert!(!r.reset, "no reset");
            let e = angle_deg(&f.world_from_body().unwrap(), &sim.truth[k]);
            match k {
                0..=300 => {}
                990..=1289 => worst_gap = worst_gap.max(e),
                1290..=1389 => after_gap = after_gap.max(e),
                _ => worst = worst.max(e),
            }
        }
    }
    // Over the burst the last gyro reading is held: the motion of those 0.9 s is not measured, so the error jumps
    // (by what the rate's change over the gap explains) and gravity and the field bring it back. (With the direct
    // form of the low-pass, whose states do not survive a change of interval, it grew to 7.5 deg for seconds.)
    eprintln!("random drops {worst:.2} deg; at the burst {worst_gap:.2}, 3-4 s after {after_gap:.2}");
    assert!(worst < 2.0, "10% dropped at random: {worst:.2} deg");
    assert!(
        after_gap < 3.0 && after_gap < worst_gap,
        "3-4 s after the burst {after_gap:.2} deg (at it {worst_gap:.2})"
    );
    // A gap beyond max_dt_s (1 s) is refused and changes nothing; the caller starts again.
    let before = *f.state().unwrap();
    let late = ImuSample { t_ns: before.t_ns + 1_500_000_000, ..sim.samples[0] };
    assert!(matches!(f.step(&late, None), Err(AttitudeError::TimeStepTooLarge { .. })));
    assert_eq!(f.state(), Some(&before));
    let back = ImuSample { t_ns: before.t_ns - 1, ..sim.samples[0] };
    assert!(matches!(f.step(&back, None), Err(AttitudeError::NonPositiveTimeStep { .. })));
    assert_eq!(f.state(), Some(&before));
}

#[test]
fn implausible_readings_name_their_sensor_and_a_zero_field_is_refused() {
    let sim = simulate(2.0, |_| Vector3::zeros(), 6);
    let mut f = AttitudeFilter::new(AttitudeConfig::default()).unwrap();
    for (s, m) in sim.samples[..50].iter().zip(&sim.mags) {
        f.step(s, Some(m)).unwrap();
    }
    let before = *f.state().unwrap();
    let next = sim.samples[50];
    let huge_gyro = ImuSample { gyr_body_rps: Vector3::new(1e30, 0.0, 0.0), ..next };
    assert_eq!(f.step(&huge_gyro, None), Err(AttitudeError::OutOfRange(Input::Gyroscope)));
    assert!(f.step(&huge_gyro, None).unwrap_err().to_string().contains("gyroscope"));
    let huge_acc = ImuSample { acc_body_mps2: Vector3::new(0.0, 1e6, 0.0), ..next };
    assert_eq!(f.step(&huge_acc, None), Err(AttitudeError::OutOfRange(Input::Accelerometer)));
    let nan_gyro = ImuSample { gyr_body_rps: Vector3::new(f64::NAN, 0.0, 0.0), ..next };
    assert_eq!(f.step(&nan_gyro, None), Err(AttitudeError::NonFinite(Input::Gyroscope)));
    assert_eq!(f.step(&next, Some(&Vector3::zeros())), Err(AttitudeError::ZeroNorm(Input::Magnetometer)));
    assert_eq!(f.state(), Some(&before), "every refusal leaves the state");
    f.step(&next, None).unwrap();
}

#[test]
fn inconsistent_innovations_reset_the_orientation_from_the_measurement() {
    let sim = simulate(6.0, |_| Vector3::zeros(), 7);
    // A state 90 degrees wrong in roll that claims to be sure of itself.
    let wrong = sim.truth[0] * UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
    let p = Matrix6::from_diagonal(&Vector6::new(1e-6, 1e-6, 1e-6, 1e-8, 1e-8, 1e-8));
    let start = AttitudeState::new(sim.samples[0].t_ns, wrong, Vector3::zeros(), p);
    for (config, resets) in
        [(AttitudeConfig::default(), true), (AttitudeConfig { faults: None, ..AttitudeConfig::default() }, false)]
    {
        let mut f = AttitudeFilter::with_state(config, start).unwrap();
        let (mut reset_at, mut at_1_5_s) = (None, 0.0);
        for (k, s) in sim.samples.iter().enumerate().skip(1) {
            let r = f.step(s, None).unwrap();
            if r.reset && reset_at.is_none() {
                reset_at = Some(k);
            }
            if k == 150 {
                at_1_5_s = inclination_deg(&f.world_from_body().unwrap(), &sim.truth[k]);
            }
        }
        let incl = inclination_deg(&f.world_from_body().unwrap(), sim.truth.last().unwrap());
        eprintln!("reset {resets}: at {reset_at:?}, 1.5 s {at_1_5_s:.2}, final {incl:.2}");
        if resets {
            let k = reset_at.expect("a reset");
            assert!((100..200).contains(&k), "reset after about 1 s of inconsistent updates: sample {k}");
            assert!(incl < 1.0 && at_1_5_s < 2.0, "{at_1_5_s:.2} deg 0.5 s after the reset, {incl:.2} at 6 s");
        } else {
            assert!(reset_at.is_none());
            assert!(at_1_5_s > 20.0, "without the reset: {at_1_5_s:.2} deg after 1.5 s");
        }
    }
}

#[test]
fn f32_at_1_khz_follows_f64() {
    // The accelerometer low-pass at f_c·h = 1e-4: in its direct form the f32 filter lost it to rounding (18% of
    // the updates wrongly rejected by the norm gate and 8.7 deg RMS heading over a simulated day, against 0.4 deg in
    // f64; `cargo run --release --features mcap --example day_long -- attitude`). Two minutes of slow motion at
    // 1 kHz: f32 within 0.5 deg of f64 throughout, no update rejected.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut truth = UnitQuaternion::<f64>::identity();
    let mut f64_filter = AttitudeFilter::<f64>::new(AttitudeConfig::default()).unwrap();
    let mut f32_filter = AttitudeFilter::<f32>::new(AttitudeConfig::default()).unwrap();
    let mut worst: f64 = 0.0;
    let mut rejected = 0;
    let noise = Normal::new(0.0, 1.0).unwrap();
    for k in 0..120_000i64 {
        let t = k as f64 * 1e-3;
        let w = Vector3::new(0.3 * (0.21 * t).sin(), 0.2 * (0.13 * t).cos(), 0.25 * (0.07 * t).sin());
        truth *= UnitQuaternion::from_scaled_axis(w * 1e-3);
        let n =
            |rng: &mut ChaCha8Rng, s: f64| Vector3::new(noise.sample(rng), noise.sample(rng), noise.sample(rng)) * s;
        let gyr = w + Vector3::new(0.004, -0.003, 0.002) + n(&mut rng, 0.003);
        let acc = truth.inverse() * Vector3::new(0.0, 0.0, G) + n(&mut rng, 0.02);
        let mag = truth.inverse() * Vector3::new(0.0, 20.0, -40.0) + n(&mut rng, 0.3);
        let s64 = ImuSample { t_ns: k * 1_000_000, gyr_body_rps: gyr, acc_body_mps2: acc };
        let s32 = ImuSample { t_ns: k * 1_000_000, gyr_body_rps: gyr.cast::<f32>(), acc_body_mps2: acc.cast::<f32>() };
        f64_filter.step(&s64, Some(&mag)).unwrap();
        let r = f32_filter.step(&s32, Some(&mag.cast::<f32>())).unwrap();
        rejected += usize::from(r.acc == VectorUse::RejectedNorm);
        if k > 2000 {
            let q32 = f32_filter.world_from_body().unwrap().cast::<f64>();
            worst = worst.max(angle_deg(&q32, &f64_filter.world_from_body().unwrap()));
        }
    }
    assert_eq!(rejected, 0, "updates rejected in f32");
    assert!(worst < 0.5, "f32 {worst:.3} deg from f64");
}
