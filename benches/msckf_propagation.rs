//! The MSCKF's propagation between two images (Shelley 2014 Sec. 6.3): the 20 IMU samples of a 20 Hz camera at
//! 400 Hz, with 11 clones in the window, the default filter (extrinsics and time offset, D = 94) and the one that
//! calibrates (intrinsics, distortion and the IMU shape too, the capacity of `liefuse vio --calibrate`). Each
//! sample propagated on its own (the covariance's IMU rows rewritten per sample, as before `propagate_samples`)
//! beside the 20 as one run (`Msckf::propagate_samples`: the transition accumulated, the rows rewritten once).
//! `cargo bench --features std --bench msckf_propagation`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use liefuse::imu::ImuSample;
use liefuse::msckf::filter::{Msckf, MsckfConfig};
use liefuse::msckf::imu_shape::ImuShape;
use liefuse::msckf::propagation::ImuState;
use liefuse::msckf::vio::VioConfig;
use liefuse::nalgebra::{Isometry3, Vector3};
use liefuse::vio::run::{MAX_CLONES, MAX_DIM, MAX_DIM_CALIBRATION};

/// A smooth reading at sample `k` (400 Hz).
fn reading(k: i64) -> ImuSample<f64> {
    let t = k as f64 / 400.0;
    ImuSample {
        t_ns: k * 2_500_000,
        gyr_body_rps: Vector3::new(0.4 * (2.0 * t).sin(), -0.3 * (1.3 * t).cos(), 0.5 * (0.7 * t).sin()),
        acc_body_mps2: Vector3::new(0.6 * (1.1 * t).cos(), 0.4 * (1.7 * t).sin(), 9.81 + 0.3 * (0.9 * t).sin()),
    }
}

/// A filter with 11 clones (one every 20 samples), ready for the next 20 samples from sample 220.
fn filter<const D: usize>(calibrate: bool) -> Msckf<f64, MAX_CLONES, D> {
    let mut shape = ImuShape::identity();
    shape.add(&(0..27).map(|k| 0.001 * ((k * 7 % 11) as f64 - 5.0)).collect::<Vec<_>>());
    // The EuRoC set-up of `VioConfig::default()` (ADIS16448 noise, cam0), with the calibration blocks asked for.
    let defaults = VioConfig::<f64>::default();
    let config = MsckfConfig {
        estimate_intrinsics: calibrate,
        estimate_distortion: calibrate,
        estimate_imu_shape: calibrate,
        imu_shape: calibrate.then_some(shape),
        ..defaults.msckf
    };
    let mut f =
        Msckf::new(config, defaults.camera, Isometry3::identity(), 0.0, ImuState::default(), &defaults.initial_std)
            .expect("a valid filter");
    for k in 0..=220 {
        f.propagate(&reading(k)).expect("a finite reading");
        if k % 20 == 0 && k > 0 {
            f.augment(k as u64).expect("room for the clone");
        }
    }
    f
}

fn propagation(c: &mut Criterion) {
    let samples: Vec<_> = (221..=240).map(reading).collect();
    let mut group = c.benchmark_group("msckf propagation, 20 samples, 11 clones");
    let default: Box<dyn Propagating> = Box::new(filter::<MAX_DIM>(false));
    let calibrating: Box<dyn Propagating> = Box::new(filter::<MAX_DIM_CALIBRATION>(true));
    for (name, f) in [("default (D = 94)", &default), ("calibrating", &calibrating)] {
        for (how, one_run) in [("sample by sample", false), ("one run", true)] {
            group.bench_function(format!("{name}: {how}"), |b| {
                b.iter_batched_ref(|| f.boxed_clone(), |f| f.run(&samples, one_run), BatchSize::LargeInput)
            });
        }
    }
    group.finish();
}

/// The two capacities behind one interface.
trait Propagating {
    fn boxed_clone(&self) -> Box<dyn Propagating>;
    fn run(&mut self, samples: &[ImuSample<f64>], one_run: bool);
}

impl<const D: usize> Propagating for Msckf<f64, MAX_CLONES, D> {
    fn boxed_clone(&self) -> Box<dyn Propagating> {
        Box::new(self.clone())
    }
    fn run(&mut self, samples: &[ImuSample<f64>], one_run: bool) {
        if one_run {
            black_box(self.propagate_samples(samples.iter().copied())).1.expect("finite readings");
        } else {
            for s in samples {
                black_box(self.propagate(s)).expect("a finite reading");
            }
        }
    }
}

criterion_group!(benches, propagation);
criterion_main!(benches);
