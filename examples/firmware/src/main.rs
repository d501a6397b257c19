//! The liefuse attitude filter in f32 on a Cortex-M4F, over a window of a real BROAD recording embedded in flash.
//!
//! Run it under qemu with `cargo run --release` from this folder (the runner in `.cargo/config.toml` starts
//! `qemu-system-arm -machine mps2-an386 -cpu cortex-m4 -icount shift=0`). It prints the number of samples processed,
//! the final orientation, its error against the optical reference, the filter's RAM, the deepest stack the loop
//! used and the instructions per step, then exits through semihosting with status 0 (1 after a panic or an error).
//!
//! Measurements:
//! - **Stack**: the words below the stack pointer are painted with a pattern before the loop; afterwards the lowest
//!   overwritten word gives the deepest stack any step reached (the only `unsafe` code, volatile reads and writes
//!   of that unused region).
//! - **Instructions**: with `-icount shift=0`, qemu advances virtual time by 1 ns per guest instruction, and SysTick
//!   (processor clock source) counts the 25 MHz system clock of the MPS2 board, one tick per 40 instructions. The
//!   firmware reads SysTick around every step and reports the mean; a calibration loop of known length checks the
//!   scale. Counts, not seconds: repeatable for the same binary.
//!
//! Build with `--features msckf` to also run the MSCKF (f32, 8 clones) on 4 s of synthetic data; with
//! `--features axyb` to also run an AX = YB calibration (the global search, f32) and print its errors,
//! stack and instruction count.
//!
//! Build with `--features baseline` for the same program without the filter (a plain gyro integration), so that
//! the difference of the two images is the filter's flash footprint (`scripts/firmware_footprint.sh`).
//!
//! Data: BROAD trial 06_undisturbed_fast_rotation_A (D. Laidig, M. Caruso, A. Cereatti, T. Seel, Data 6(7):72,
//! 2021, doi:10.3390/data6070072, CC BY 4.0), via `tests/data/broad_06_fast_rotation_excerpt.csv`.
#![no_std]
#![no_main]

use core::panic::PanicInfo;

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use liefuse::attitude::metrics::orientation_error;
use liefuse::nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Records of a little-endian i64 time (ns) and 13 little-endian f32 values, written by `build.rs`.
static EXCERPT: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/excerpt.bin"));
const RECORD_BYTES: usize = 8 + 13 * 4;
/// Guest instructions per SysTick tick under `-icount shift=0` on mps2-an386 (1 ns per instruction, 25 MHz clock).
const INSTRUCTIONS_PER_TICK: u32 = 40;
/// Bytes of stack painted below the stack pointer at entry.
const PAINT_BYTES: u32 = 32 * 1024;
const PAINT: u32 = 0xA5A5_5A5A;

/// The time of a record, ns, and its 13 values.
fn record(chunk: &[u8]) -> (i64, [f32; 13]) {
    let (time, rest) = chunk.split_at(8);
    let mut t = [0u8; 8];
    t.copy_from_slice(time);
    let mut values = [0.0f32; 13];
    for (v, b) in values.iter_mut().zip(rest.chunks_exact(4)) {
        *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    }
    (i64::from_le_bytes(t), values)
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

/// Paints `PAINT_BYTES` below the current stack pointer (leaving 256 bytes for this frame); returns the region.
fn paint_stack() -> (u32, u32) {
    let top = cortex_m::register::msp::read() - 256;
    let bottom = top - PAINT_BYTES;
    let mut a = bottom;
    while a < top {
        // SAFETY: the region lies below the live stack in the 4 MiB RAM of the board and is not in use.
        unsafe { core::ptr::write_volatile(a as *mut u32, PAINT) };
        a += 4;
    }
    (bottom, top)
}

/// The number of painted bytes that were overwritten, measured from the top of the painted region.
fn stack_used(bottom: u32, top: u32) -> u32 {
    let mut a = bottom;
    // SAFETY: reads of the painted region.
    while a < top && unsafe { core::ptr::read_volatile(a as *const u32) } == PAINT {
        a += 4;
    }
    top - a
}

/// Ticks elapsed on the down-counting 24-bit SysTick between two readings.
fn ticks_between(start: u32, end: u32) -> u32 {
    start.wrapping_sub(end) & 0x00FF_FFFF
}

#[cfg(not(feature = "baseline"))]
mod estimator {
    use liefuse::attitude::{AttitudeConfig, AttitudeFilter};
    use liefuse::imu::ImuSample;
    use liefuse::nalgebra::{UnitQuaternion, Vector3};

    pub struct Estimator(AttitudeFilter<f32>);

    impl Estimator {
        pub fn new() -> Option<Self> {
            AttitudeFilter::new(AttitudeConfig::default()).ok().map(Self)
        }
        #[inline(never)]
        pub fn step(&mut self, t_ns: i64, gyr: Vector3<f32>, acc: Vector3<f32>, mag: Vector3<f32>) -> bool {
            let sample = ImuSample { t_ns, gyr_body_rps: gyr, acc_body_mps2: acc };
            self.0.step(&sample, Some(&mag)).is_ok()
        }
        pub fn world_from_body(&self) -> Option<UnitQuaternion<f32>> {
            self.0.world_from_body()
        }
        pub fn ram_bytes(&self) -> usize {
            core::mem::size_of::<AttitudeFilter<f32>>()
        }
        pub fn state_bytes(&self) -> usize {
            core::mem::size_of::<liefuse::attitude::AttitudeState<f32>>()
        }
    }
}

#[cfg(feature = "baseline")]
mod estimator {
    //! The same program without the filter: plain gyro integration, for the flash-footprint difference.
    use liefuse::nalgebra::{UnitQuaternion, Vector3};

    /// The orientation and the time of the last sample, ns.
    pub struct Estimator(UnitQuaternion<f32>, Option<i64>);

    impl Estimator {
        pub fn new() -> Option<Self> {
            Some(Self(UnitQuaternion::identity(), None))
        }
        #[inline(never)]
        pub fn step(&mut self, t_ns: i64, gyr: Vector3<f32>, _acc: Vector3<f32>, _mag: Vector3<f32>) -> bool {
            let dt = self.1.map_or(0.0, |p| liefuse::imu::duration_s::<f32>(p, t_ns));
            self.1 = Some(t_ns);
            let h = gyr * (0.5 * dt);
            let dq = liefuse::nalgebra::Quaternion::new(1.0, h.x, h.y, h.z);
            self.0 = UnitQuaternion::new_normalize(self.0.into_inner() * dq);
            true
        }
        pub fn world_from_body(&self) -> Option<UnitQuaternion<f32>> {
            Some(self.0)
        }
        pub fn ram_bytes(&self) -> usize {
            core::mem::size_of::<Self>()
        }
        pub fn state_bytes(&self) -> usize {
            core::mem::size_of::<Self>()
        }
    }
}

/// A loop of a known 3 instructions per iteration (nop, subs, bne), to check the SysTick scale under icount.
#[inline(never)]
fn calibration_loop(syst: &SYST) -> u32 {
    let start = SYST::get_current();
    for _ in 0..30_000u32 {
        cortex_m::asm::nop();
    }
    let _ = syst;
    ticks_between(start, SYST::get_current()) * INSTRUCTIONS_PER_TICK
}

/// AX = YB calibration in f32 (feature `axyb`): 12 exact pairs made from a fixed X and Y, solved by the global
/// search; prints the errors, the deepest stack and the instruction count of the solve.
#[cfg(feature = "axyb")]
fn axyb_demo() {
    use liefuse::calib::axyb::{self, AxybConfig, Method};
    use liefuse::lie::so3;
    use liefuse::nalgebra::{ComplexField, Isometry3, Translation3};

    let x = Isometry3::from_parts(Translation3::new(0.05, -0.03, 0.08), so3::exp(&Vector3::new(0.3f32, -1.2, 0.7)));
    let y = Isometry3::from_parts(Translation3::new(0.6, 0.5, -0.6), so3::exp(&Vector3::new(-2.0f32, 0.4, 1.1)));
    let mut a = [Isometry3::identity(); 12];
    let mut b = [Isometry3::identity(); 12];
    for (i, (ai, bi)) in a.iter_mut().zip(b.iter_mut()).enumerate() {
        let k = i as f32;
        let rv = Vector3::new((1.3 * k).sin() * 2.0, (0.7 * k + 1.0).cos() * 1.5, (2.1 * k).sin());
        let p = Vector3::new((0.9 * k).cos(), (1.7 * k).sin(), 0.5 + 0.1 * k);
        *ai = Isometry3::from_parts(Translation3::from(p), so3::exp(&rv));
        *bi = y.inverse() * *ai * x;
    }
    let (bottom, top) = paint_stack();
    let start = SYST::get_current();
    let result = axyb::solve(&a, &b, Method::Global, &AxybConfig::default());
    let ticks = ticks_between(start, SYST::get_current());
    let stack = stack_used(bottom, top);
    let Ok(s) = result else {
        fail("AX = YB solve failed");
    };
    let (ex, ey) = (s.x.rotation.angle_to(&x.rotation), s.y.rotation.angle_to(&y.rotation));
    let tx = (s.x.translation.vector - x.translation.vector).norm();
    let ty = (s.y.translation.vector - y.translation.vector).norm();
    hprintln!("axyb rotation errors X {} Y {} rad, translation errors X {} Y {}", ex, ey, tx, ty);
    hprintln!("axyb certified {} samples {} minima {}", s.certified, s.samples, s.local_minima);
    hprintln!("axyb deepest stack {} bytes", stack);
    hprintln!("axyb instructions {}", u64::from(ticks) * u64::from(INSTRUCTIONS_PER_TICK));
    if ex.max(ey) < 1e-3 && tx.max(ty) < 1e-3 && s.certified {
        hprintln!("axyb OK");
    } else {
        fail("AX = YB result out of tolerance");
    }
}

/// The MSCKF in f32 with a window of 8 clones (feature `msckf`): 4 s of exact IMU and 10 Hz pixels of 24 landmarks
/// 4–6 m ahead, the body swaying sideways; prints the final errors, the filter's RAM, the deepest stack and the
/// instructions per camera frame.
#[cfg(feature = "msckf")]
fn msckf_demo() {
    use liefuse::camera::PinholeRadTan;
    use liefuse::msckf::filter::{Msckf, MsckfConfig, TrackObservation, UpdateStats};
    use liefuse::msckf::measurement::TriangulationConfig;
    use liefuse::msckf::propagation::{ImuNoiseDensities, ImuReading, ImuState};
    use liefuse::nalgebra::{ComplexField, Isometry3, Matrix3, Point3, Rotation3, Translation3, Vector2};

    const N: usize = 8;
    const LANDMARKS: usize = 24;
    // Body: identity rotation, p(t) = (0.2 sin 1.3t, 0.3 sin t, 0.1 sin 0.7t).
    let pos = |t: f32| Vector3::new(0.2 * (1.3 * t).sin(), 0.3 * t.sin(), 0.1 * (0.7 * t).sin());
    let vel = |t: f32| Vector3::new(0.26 * (1.3 * t).cos(), 0.3 * t.cos(), 0.07 * (0.7 * t).cos());
    let acc = |t: f32| Vector3::new(-0.338 * (1.3 * t).sin(), -0.3 * t.sin(), -0.049 * (0.7 * t).sin());
    // Camera looking along body x (camera x right = body −y, y down = body −z, z forward = body x).
    let r_bc = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    let imu_from_cam = Isometry3::from_parts(
        Translation3::new(0.05, 0.0, 0.02),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r_bc)),
    );
    let camera =
        PinholeRadTan { fx: 450.0f32, fy: 450.0, cx: 376.0, cy: 240.0, distortion: [-0.28, 0.07, 0.0002, 0.00002] };
    let mut landmarks = [Vector3::zeros(); LANDMARKS];
    for (i, l) in landmarks.iter_mut().enumerate() {
        let (a, b) = ((i % 6) as f32, (i / 6) as f32);
        *l = Vector3::new(4.0 + 0.4 * ((i * 7) % 5) as f32, -1.5 + 0.6 * a, -0.9 + 0.6 * b);
    }
    let config = MsckfConfig {
        imu_noise: ImuNoiseDensities { gyro: 1.7e-4, accel: 2.0e-3, gyro_walk: 2.0e-5, accel_walk: 3.0e-3 },
        gravity_mps2: 9.81,
        pixel_noise_px: 1.0,
        estimate_extrinsics: true,
        estimate_time_offset: true,
        chi2_gate: true,
        triangulation: TriangulationConfig::default(),
        first_estimate_jacobians: true,
    };
    let reading =
        |t: f32| ImuReading { t_s: t, gyr_rps: Vector3::zeros(), acc_mps2: acc(t) + Vector3::new(0.0, 0.0, 9.81) };
    let initial = ImuState {
        t_s: 0.0,
        world_from_body: UnitQuaternion::identity(),
        pos_world_m: pos(0.0),
        vel_world_mps: vel(0.0),
        gyro_bias_rps: Vector3::zeros(),
        accel_bias_mps2: Vector3::zeros(),
    };
    let std = [0.017, 0.05, 0.01, 0.002, 0.02, 0.005, 0.005, 0.005];
    let Some(filter) = cortex_m::singleton!(: Option<Msckf<f32, N, 70>> =
        Msckf::new(config, camera, imu_from_cam, 0.0, initial, reading(0.0), std).ok())
    else {
        fail("singleton taken twice");
    };
    let Some(filter) = filter.as_mut() else { fail("MSCKF configuration rejected") };
    let mut tracks = [[TrackObservation { clone_id: 0, uv_px: Vector2::zeros() }; N]; LANDMARKS];
    let mut lengths = [0usize; LANDMARKS];
    let mut rows = [0.0f32; 2 * N * (70 + 3)];
    let mut res = [0.0f32; 2 * N];
    let mut stats = UpdateStats::default();
    let (bottom, top) = paint_stack();
    let mut ticks = 0u64;
    let frames = 40u32;
    for frame in 1..=frames {
        for k in 1..=20u32 {
            let t = ((frame - 1) * 20 + k) as f32 * 0.005;
            if filter.propagate(&reading(t)).is_err() {
                fail("MSCKF propagation refused a reading");
            }
        }
        let t = frame as f32 * 0.1;
        let start = SYST::get_current();
        if filter.clone_count() == N {
            // Tracks that include the oldest clone are used (and restart), then the oldest clone goes.
            let oldest = filter.clones().next().map_or(0, |c| c.id);
            filter.begin_update();
            for i in 0..LANDMARKS {
                if lengths[i] > 0 && tracks[i][0].clone_id == oldest {
                    if lengths[i] >= 3
                        && filter.add_track(&tracks[i][..lengths[i]], &mut stats, &mut rows, &mut res).is_err()
                    {
                        fail("MSCKF track refused");
                    }
                    lengths[i] = 0;
                }
            }
            if filter.finish_update().is_err() {
                fail("MSCKF update failed");
            }
            filter.marginalize_oldest();
        }
        if filter.augment(u64::from(frame)).is_err() {
            fail("MSCKF window full");
        }
        let world_from_cam =
            Isometry3::from_parts(Translation3::from(pos(t)), UnitQuaternion::identity()) * imu_from_cam;
        for (i, l) in landmarks.iter().enumerate() {
            let p_c = world_from_cam.inverse_transform_point(&Point3::from(*l)).coords;
            if let Some(uv) = camera.project(&p_c) {
                tracks[i][lengths[i]] = TrackObservation { clone_id: u64::from(frame), uv_px: uv };
                lengths[i] += 1;
            }
        }
        ticks += u64::from(ticks_between(start, SYST::get_current()));
    }
    let stack = stack_used(bottom, top);
    let s = filter.imu_state();
    let t_end = frames as f32 * 0.1;
    let e_p = (s.pos_world_m - pos(t_end)).norm();
    let e_r = s.world_from_body.angle();
    hprintln!("msckf position error {} m, orientation error {} rad after {} frames", e_p, e_r, frames);
    hprintln!("msckf tracks used {} of {}", stats.used, stats.tracks);
    hprintln!("msckf RAM {} bytes", core::mem::size_of::<Msckf<f32, N, 70>>());
    hprintln!("msckf deepest stack {} bytes", stack);
    hprintln!("msckf instructions per frame {}", ticks * u64::from(INSTRUCTIONS_PER_TICK) / u64::from(frames));
    // The data are exact: every track must pass the triangulation and the gate (a no_std arithmetic fault that
    // rejects tracks leaves the pose accurate, since the IMU alone is exact too).
    if e_p < 0.05 && e_r < 0.01 && stats.used == stats.tracks && stats.tracks == 96 {
        hprintln!("msckf OK");
    } else {
        fail("MSCKF result out of tolerance");
    }
}

#[entry]
fn main() -> ! {
    let Some(peripherals) = cortex_m::Peripherals::take() else {
        fail("peripherals taken twice");
    };
    let mut syst = peripherals.SYST;
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(0x00FF_FFFF);
    syst.clear_current();
    syst.enable_counter();

    let Some(mut estimator) = estimator::Estimator::new() else {
        fail("default configuration rejected");
    };
    let (bottom, top) = paint_stack();
    let mut samples = 0u32;
    let mut ticks_total = 0u64;
    let mut reference = UnitQuaternion::identity();
    for chunk in EXCERPT.chunks_exact(RECORD_BYTES) {
        let (t_ns, v) = record(chunk);
        let start = SYST::get_current();
        let ok = estimator.step(
            t_ns,
            Vector3::new(v[0], v[1], v[2]),
            Vector3::new(v[3], v[4], v[5]),
            Vector3::new(v[6], v[7], v[8]),
        );
        ticks_total += u64::from(ticks_between(start, SYST::get_current()));
        if !ok {
            fail("the filter rejected a sample");
        }
        let q_ref = Quaternion::new(v[9], v[10], v[11], v[12]);
        if q_ref.coords.iter().all(|x| x.is_finite()) {
            reference = UnitQuaternion::new_normalize(q_ref);
        }
        samples += 1;
    }
    let stack = stack_used(bottom, top);
    let calibration = calibration_loop(&syst);
    let Some(estimate) = estimator.world_from_body() else {
        fail("the filter never initialised");
    };
    let e = orientation_error(&estimate, &reference);
    let q = estimate.into_inner();
    hprintln!("samples {}", samples);
    hprintln!("world_from_body {} {} {} {}", q.w, q.i, q.j, q.k);
    hprintln!(
        "error vs optical reference: total {} deg, heading {} deg, inclination {} deg",
        e.total_rad.to_degrees(),
        e.heading_rad.to_degrees(),
        e.inclination_rad.to_degrees()
    );
    hprintln!("filter RAM {} bytes (state {} bytes)", estimator.ram_bytes(), estimator.state_bytes());
    hprintln!("deepest stack of the loop {} bytes", stack);
    hprintln!(
        "instructions per step {} (qemu icount; calibration loop of 90000 instructions measured {})",
        ticks_total * u64::from(INSTRUCTIONS_PER_TICK) / u64::from(samples.max(1)),
        calibration
    );
    #[cfg(feature = "axyb")]
    axyb_demo();
    #[cfg(feature = "msckf")]
    msckf_demo();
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
