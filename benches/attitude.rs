//! One step of the attitude UKF, f32 and f64, 9D and 6D, in the default configuration and in the thesis's.
//! Kang 2018 Table 4.5 reports 8.1 µs per step (platform not stated).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use liefuse::attitude::{AttitudeConfig, AttitudeFilter};
use liefuse::imu::ImuSample;
use liefuse::nalgebra::Vector3;
use liefuse::Real;

/// The sample interval, ns (200 Hz).
const DT_NS: i64 = 5_000_000;

/// A slowly rotating sample stream, so that each step does real work: samples and magnetometer readings.
fn samples<T: Real>(with_mag: bool) -> Vec<(ImuSample<T>, Option<Vector3<T>>)> {
    (0..1024_i64)
        .map(|k| {
            let t = k as f64 * 0.005;
            let (s, c) = (t.sin(), t.cos());
            let cast = |x: f64| -> T { liefuse::nalgebra::convert(x) };
            let sample = ImuSample {
                t_ns: k * DT_NS,
                gyr_body_rps: Vector3::new(cast(0.3 * s), cast(-0.2), cast(0.1 * c)),
                acc_body_mps2: Vector3::new(cast(0.3 * s), cast(0.2 * c), cast(9.8)),
            };
            (sample, with_mag.then(|| Vector3::new(cast(20.0 * c), cast(20.0 * s), cast(-40.0))))
        })
        .collect()
}

fn bench_step<T: Real>(c: &mut Criterion, name: &str, with_mag: bool, config: AttitudeConfig<T>) {
    let data = samples::<T>(with_mag);
    let mut filter = AttitudeFilter::<T>::new(config).unwrap();
    for (s, m) in &data {
        filter.step(s, m.as_ref()).unwrap();
    }
    // The stream repeats with its clock running on.
    let mut k = data.len() as i64;
    c.bench_function(name, |b| {
        b.iter(|| {
            let (mut s, m) = data[k as usize % data.len()];
            s.t_ns = k * DT_NS;
            k += 1;
            black_box(filter.step(black_box(&s), m.as_ref()).unwrap());
        })
    });
}

fn attitude(c: &mut Criterion) {
    // The default configuration (updates at 60 Hz on 200 Hz samples: the mean over the gathering and the
    // updating samples).
    bench_step::<f64>(c, "attitude_step_f64_9d", true, AttitudeConfig::default());
    bench_step::<f32>(c, "attitude_step_f32_9d", true, AttitudeConfig::default());
    bench_step::<f64>(c, "attitude_step_f64_6d", false, AttitudeConfig::default());
    bench_step::<f32>(c, "attitude_step_f32_6d", false, AttitudeConfig::default());
    // The thesis's filter: the unscented time update and the Wahba measurement update at every sample.
    bench_step::<f64>(c, "attitude_step_f64_9d_thesis", true, AttitudeConfig::thesis());
    bench_step::<f32>(c, "attitude_step_f32_9d_thesis", true, AttitudeConfig::thesis());
}

criterion_group!(benches, attitude);
criterion_main!(benches);
