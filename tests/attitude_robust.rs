//! The robust mode beyond the thesis (the default configuration): accelerometer low-pass in the strapdown frame,
//! heading-only magnetometer update with dip gate and new-field acceptance, rest detection. Each test compares
//! against the thesis configuration on the same simulated data, where the feature must make the difference.

mod common;

use common::*;
use liefuse::attitude::metrics::orientation_error;
use liefuse::attitude::{AttitudeConfig, AttitudeFilter, VectorUse};
use liefuse::imu::ImuSample;
use liefuse::lie::so3;
use liefuse::nalgebra::{UnitQuaternion, Vector3};

const H: f64 = 0.005;
const FIELD: [f64; 3] = [0.0, 20.0, -40.0];
/// White gyro noise of a good MEMS gyro, rad/s/√Hz (0.017 °/s/√Hz).
const GYRO_NOISE_DENSITY: f64 = 3e-4;

/// A realistic MEMS IMU at 200 Hz: gyro noise GYRO_NOISE_DENSITY, small constant bias, accelerometer and
/// magnetometer noise; `accel_world` adds a linear acceleration, `field_world` may vary in time.
struct Sim {
    rng: rand_chacha::ChaCha8Rng,
    truth: UnitQuaternion<f64>,
    bias: Vector3<f64>,
    t: f64,
    /// Samples taken.
    k: usize,
}

impl Sim {
    fn new(seed: u64) -> Self {
        let mut rng = rng(seed);
        let truth = random_rotation(&mut rng);
        Self { rng, truth, bias: Vector3::new(0.01, -0.008, 0.005), t: 0.0, k: 0 }
    }

    fn step(
        &mut self,
        omega: Vector3<f64>,
        accel_world: Vector3<f64>,
        field_world: Vector3<f64>,
        with_mag: bool,
    ) -> (ImuSample<f64>, Option<Vector3<f64>>) {
        self.truth *= so3::exp(&(omega * H));
        self.t += H;
        self.k += 1;
        let r = &mut self.rng;
        let gyr = omega + self.bias + normal3(r) * (GYRO_NOISE_DENSITY / H.sqrt());
        let acc = self.truth.inverse() * (Vector3::new(0.0, 0.0, 9.81) + accel_world) + normal3(r) * 0.05;
        let mag = self.truth.inverse() * field_world + normal3(r) * 0.3;
        (ImuSample { t_ns: t_ns(self.k, H), gyr_body_rps: gyr, acc_body_mps2: acc }, with_mag.then_some(mag))
    }
}

fn field() -> Vector3<f64> {
    Vector3::from(FIELD)
}

/// The sensor rests for the first 5 s (as in the BROAD protocol), then rotates.
fn rate(t: f64) -> Vector3<f64> {
    if t < 5.0 {
        return Vector3::zeros();
    }
    Vector3::new(0.5 * (0.9 * t).sin(), 0.4 * (0.6 * t + 1.0).sin(), 0.3 * (0.4 * t).cos())
}

/// Zero before 5 s (rest), `a` after.
fn moving(t: f64, a: Vector3<f64>) -> Vector3<f64> {
    if t < 5.0 {
        Vector3::zeros()
    } else {
        a
    }
}

/// RMS inclination and heading errors (degrees) of the thesis and the default configuration over t > 20 s.
fn compare(
    seed: u64,
    seconds: f64,
    with_mag: bool,
    accel: impl Fn(f64) -> Vector3<f64>,
    field_at: impl Fn(f64) -> Vector3<f64>,
) -> [(f64, f64); 2] {
    let configs = [AttitudeConfig::<f64>::thesis(), AttitudeConfig::default()];
    let mut out = [(0.0, 0.0); 2];
    for (i, config) in configs.into_iter().enumerate() {
        let mut sim = Sim::new(seed);
        let mut filter = AttitudeFilter::new(config).unwrap();
        let (mut inc, mut head, mut n) = (0.0, 0.0, 0usize);
        while sim.t < seconds {
            let t = sim.t;
            let (sample, mag) = sim.step(rate(t), accel(t), field_at(t), with_mag);
            filter.step(&sample, mag.as_ref()).unwrap();
            if sim.t > 20.0 {
                let e = orientation_error(&filter.world_from_body().unwrap(), &sim.truth);
                inc += e.inclination_rad.powi(2);
                head += e.heading_rad.powi(2);
                n += 1;
            }
        }
        out[i] = ((inc / n as f64).sqrt().to_degrees(), (head / n as f64).sqrt().to_degrees());
    }
    out
}

#[test]
fn the_strapdown_low_pass_rejects_linear_accelerations() {
    // Back-and-forth translation with ±4 m/s² horizontal accelerations (zero-mean, 0.5 Hz).
    let accel = |t: f64| moving(t, Vector3::new(4.0 * (std::f64::consts::PI * t).sin(), 3.0 * (2.3 * t).cos(), 0.0));
    let [(thesis_inc, _), (robust_inc, _)] = compare(51, 80.0, true, accel, |_| field());
    println!("inclination RMSE under translation: thesis {thesis_inc:.2}°, default {robust_inc:.2}°");
    assert!(robust_inc < 1.0, "default configuration {robust_inc}°");
    assert!(robust_inc < 0.5 * thesis_inc, "the low-pass must help: {robust_inc}° vs {thesis_inc}°");
}

#[test]
fn a_magnetic_disturbance_does_not_tilt_the_heading_only_update() {
    // From t = 30 s to 45 s the field is rotated by 40° about a tilted axis (norm unchanged): dip and heading of
    // the field change, for less than the new-field time.
    let axis = Vector3::new(1.0, 0.0, 1.0).normalize() * 0.7;
    let disturbed = move |t: f64| if (30.0..45.0).contains(&t) { so3::exp(&axis) * field() } else { field() };
    let [(thesis_inc, thesis_head), (robust_inc, robust_head)] =
        compare(52, 70.0, true, |_| Vector3::zeros(), disturbed);
    let [_, (clean_inc, clean_head)] = compare(52, 70.0, true, |_| Vector3::zeros(), |_| field());
    println!(
        "with a 15 s magnetic disturbance: thesis inclination {thesis_inc:.2}°, heading {thesis_head:.2}°; \
         default inclination {robust_inc:.2}°, heading {robust_head:.2}° (undisturbed {clean_inc:.2}°, {clean_head:.2}°)"
    );
    assert!(robust_inc < clean_inc + 0.05, "the field must not tilt the estimate: {robust_inc}° vs {clean_inc}°");
    assert!(robust_inc < 0.5 * thesis_inc);
    assert!(robust_head < 0.5 * thesis_head, "the dip gate keeps the disturbance out of the heading");
}

#[test]
fn a_new_persistent_field_is_accepted_after_the_configured_time() {
    let config = AttitudeConfig::<f64>::default();
    let new_field_time = config.mag_new_field_time_s.unwrap();
    let mut sim = Sim::new(53);
    let mut filter = AttitudeFilter::new(config).unwrap();
    // The field's norm changes by 50% for good at t = 10 s (a new environment).
    let mut rejected_since = None;
    let mut accepted_at = None;
    while sim.t < 60.0 {
        let t = sim.t;
        let f = if t < 10.0 { field() } else { field() * 1.5 };
        let (sample, mag) = sim.step(Vector3::zeros(), Vector3::zeros(), f, true);
        let report = filter.step(&sample, mag.as_ref()).unwrap();
        if t >= 10.0 {
            match report.mag {
                VectorUse::RejectedNorm if rejected_since.is_none() => rejected_since = Some(t),
                VectorUse::Used if rejected_since.is_some() && accepted_at.is_none() => accepted_at = Some(t),
                _ => {}
            }
        }
    }
    let (since, at) = (rejected_since.unwrap(), accepted_at.expect("the new field was never accepted"));
    println!("new field rejected from {since:.2} s, accepted at {at:.2} s");
    // Both are seen at update instants (the samples in between report "pending"), which come every
    // 1/update_rate_hz, each at a sample: the rejection starts within one update interval and a sample of the
    // change. The candidate field's time starts at zero at that first rejected update (it adds nothing) and is
    // counted per update, so it reaches new_field_time between one and two update intervals after its last
    // interval began: the acceptance comes new_field_time after the rejection, plus less than two intervals.
    let slack = 1.0 / config.update_rate_hz.unwrap() + H;
    assert!((10.0..10.0 + slack).contains(&since), "rejected from {since} s");
    let late = at - since - new_field_time;
    assert!((0.0..2.0 * slack).contains(&late), "accepted after {} s", at - since);
    let reference = filter.state().unwrap().mag_reference.unwrap();
    assert!((reference.norm / (field().norm() * 1.5) - 1.0).abs() < 0.05);
}

#[test]
fn rest_detection_measures_the_bias() {
    // 10 s of motion, then rest: the bias estimate converges within a few seconds of rest, and much faster than
    // without rest detection.
    let mut errors = [0.0; 2];
    for (i, config) in
        [AttitudeConfig::<f64> { rest_detection: None, ..AttitudeConfig::default() }, AttitudeConfig::default()]
            .into_iter()
            .enumerate()
    {
        let mut sim = Sim::new(54);
        sim.bias = Vector3::new(0.02, -0.015, 0.01);
        let mut filter = AttitudeFilter::new(config).unwrap();
        while sim.t < 20.0 {
            let t = sim.t;
            let omega = if t < 10.0 { rate(t) } else { Vector3::zeros() };
            let (sample, mag) = sim.step(omega, Vector3::zeros(), field(), false);
            filter.step(&sample, mag.as_ref()).unwrap();
        }
        errors[i] = (filter.gyro_bias_rps().unwrap() - sim.bias).norm();
    }
    println!(
        "bias error after 10 s of rest: without rest detection {:.5} rad/s, with {:.5} rad/s",
        errors[0], errors[1]
    );
    // The bound from the rest update's own noise model: after `min_duration_s` the bias is measured for the rest
    // of the 10 s with density `bias_noise_density`, a per-axis σ of density/√(measured time) (the mean of white
    // noise over that time), so the 3-D error stays below 5·√3·σ except with negligible probability.
    let rest = AttitudeConfig::<f64>::default().rest_detection.unwrap();
    let sigma = rest.bias_noise_density / (10.0 - rest.min_duration_s).sqrt();
    let bound = 5.0 * 3f64.sqrt() * sigma;
    assert!(errors[1] < bound, "bias error {} rad/s above {bound} rad/s", errors[1]);
    assert!(errors[1] < 0.3 * errors[0]);
}

#[test]
fn six_axis_inclination_under_translation() {
    let accel = |t: f64| moving(t, Vector3::new(3.0 * (2.0 * t).sin(), 0.0, 2.0 * (1.3 * t).cos()));
    let [(thesis_inc, _), (robust_inc, _)] = compare(55, 60.0, false, accel, |_| field());
    println!("6D inclination RMSE under translation: thesis {thesis_inc:.2}°, default {robust_inc:.2}°");
    assert!(robust_inc < 0.5 * thesis_inc && robust_inc < 1.0);
}
