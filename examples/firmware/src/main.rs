//! The liefuse attitude filter in f32 on a Cortex-M4F, over a window of a real BROAD recording embedded in flash.
//!
//! Run it under qemu with `cargo run --release` from this folder (the runner is in `.cargo/config.toml`). It prints
//! the final orientation, its error against the optical reference and the number of samples processed, then exits
//! through semihosting with status 0 (or 1 after a panic or a filter error).
//!
//! Data: BROAD trial 06_undisturbed_fast_rotation_A (D. Laidig, M. Caruso, A. Cereatti, T. Seel, Data 6(7):72,
//! 2021, doi:10.3390/data6070072, CC BY 4.0), via `tests/data/broad_06_fast_rotation_excerpt.csv`.
#![no_std]
#![no_main]

use core::panic::PanicInfo;

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use liefuse::attitude::metrics::orientation_error;
use liefuse::attitude::{AttitudeConfig, AttitudeFilter, ImuSample};
use liefuse::nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Records of 14 little-endian f32 values, written by `build.rs`.
static EXCERPT: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/excerpt.bin"));
const RECORD_BYTES: usize = 14 * 4;

fn record(chunk: &[u8]) -> [f32; 14] {
    let mut values = [0.0f32; 14];
    for (v, b) in values.iter_mut().zip(chunk.chunks_exact(4)) {
        *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    }
    values
}

/// Waits for the debugger after semihosting exit (never reached under qemu).
fn halt() -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}

fn fail(message: &str) -> ! {
    hprintln!("FAIL {}", message);
    debug::exit(debug::EXIT_FAILURE);
    halt()
}

#[entry]
fn main() -> ! {
    let Ok(mut filter) = AttitudeFilter::<f32>::new(AttitudeConfig::default()) else {
        fail("default configuration rejected");
    };
    let mut samples = 0u32;
    let mut reference = UnitQuaternion::identity();
    for chunk in EXCERPT.chunks_exact(RECORD_BYTES) {
        let v = record(chunk);
        let sample = ImuSample {
            dt_s: v[0],
            gyr_body_rps: Vector3::new(v[1], v[2], v[3]),
            acc_body_mps2: Vector3::new(v[4], v[5], v[6]),
            mag_body: Some(Vector3::new(v[7], v[8], v[9])),
        };
        if filter.step(&sample).is_err() {
            fail("the filter rejected a sample");
        }
        let q_ref = Quaternion::new(v[10], v[11], v[12], v[13]);
        if q_ref.coords.iter().all(|x| x.is_finite()) {
            reference = UnitQuaternion::new_normalize(q_ref);
        }
        samples += 1;
    }
    let Some(estimate) = filter.world_from_body() else {
        fail("the filter never initialised");
    };
    let e = orientation_error(&estimate, &reference);
    let q = estimate.into_inner();
    hprintln!("samples {}", samples);
    hprintln!("world_from_body w {} x {} y {} z {}", q.w, q.i, q.j, q.k);
    hprintln!(
        "error vs optical reference: total {} deg, heading {} deg, inclination {} deg",
        e.total_rad.to_degrees(),
        e.heading_rad.to_degrees(),
        e.inclination_rad.to_degrees()
    );
    hprintln!("OK");
    debug::exit(debug::EXIT_SUCCESS);
    halt()
}

#[panic_handler]
fn panic(info: &PanicInfo) -> ! {
    hprintln!("PANIC {}", info);
    debug::exit(debug::EXIT_FAILURE);
    halt()
}
