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
//! Build with `--features msckf` to also run the MSCKF estimator (f32, 8 clones) on 6 s of simulated noisy data, and the
//! start in motion on its first second (f32, 64 features, 12 images); with
//! `--features axyb` to also run an AX = YB calibration (the global search, f32) and print its errors,
//! stack and instruction count.
//!
//! Build with `--features faults` to also run the same recording as a faulty stream (refused calls, dropped samples,
//! a clipped gyro), with the fault handling on and off.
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
/// The faulty stream's gyro clipping: samples `CLIP_FROM..CLIP_TO` (the fast rotations, 2 s) clamped at
/// ±`CLIP_RPS`.
#[cfg(feature = "faults")]
const CLIP_FROM: usize = 1700;
#[cfg(feature = "faults")]
const CLIP_TO: usize = 2285;
#[cfg(feature = "faults")]
const CLIP_RPS: f32 = 2.0;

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
    paint_stack_bytes(PAINT_BYTES)
}

/// [`paint_stack`] over `bytes`.
fn paint_stack_bytes(bytes: u32) -> (u32, u32) {
    let top = cortex_m::register::msp::read() - 256;
    let bottom = top - bytes;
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

/// The simulated VIO excerpt (`tests/data/vio_v1_01_excerpt`), written by `build.rs`.
#[cfg(feature = "msckf")]
static VIO_IMU: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/vio_imu.bin"));
#[cfg(feature = "msckf")]
static VIO_FRAMES: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/vio_frames.bin"));
#[cfg(feature = "msckf")]
static VIO_SETUP: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/vio_setup.bin"));

#[cfg(feature = "msckf")]
fn le_f32(b: &[u8]) -> f32 {
    f32::from_le_bytes([b[0], b[1], b[2], b[3]])
}

#[cfg(feature = "msckf")]
fn le_i64(b: &[u8]) -> i64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[..8]);
    i64::from_le_bytes(a)
}

/// The MSCKF demo's clones and tracks (feature `msckf`), and the landmarks of its second run.
#[cfg(feature = "msckf")]
const N: usize = 8;
#[cfg(feature = "msckf")]
const M: usize = 256;
#[cfg(feature = "msckf")]
const MSCKF_LANDMARKS: usize = 16;

/// The MSCKF estimator `Vio` in f32 with 8 clones (feature `msckf`), the same type and policy as the host's, on
/// 6 s of simulated noisy EuRoC V1_01 (IMU 400 Hz, 10 Hz images of 100 features), twice: the pure MSCKF
/// (`msckf …` lines) and with 16 landmarks in the state (`msckf16 …`, the hybrid MSCKF–SLAM filter, standard
/// covariance form). Each prints the final estimate (the test command compares it with the host's f64 run of the
/// same files and settings), the tracks used, the RAM, the deepest stack and the instructions per camera frame.
#[cfg(feature = "msckf")]
fn msckf_demo() {
    use liefuse::camera::PinholeRadTan;
    use liefuse::imu::ImuNoise;
    use liefuse::msckf::filter::{InitialStd, IterationConfig, MsckfConfig};
    use liefuse::msckf::measurement::TriangulationConfig;
    use liefuse::msckf::propagation::ImuState;
    use liefuse::msckf::vio::{Vio, VioConfig, VioStart, ZeroVelocityConfig};
    use liefuse::nalgebra::{Isometry3, Matrix3, Rotation3, Translation3};

    let t0_ns = le_i64(VIO_SETUP);
    let mut setup = [0.0f32; 47];
    for (v, b) in setup.iter_mut().zip(VIO_SETUP[8..].chunks_exact(4)) {
        *v = le_f32(b);
    }
    let v3 = |i: usize| Vector3::new(setup[i], setup[i + 1], setup[i + 2]);
    let imu = ImuState {
        t_ns: t0_ns,
        pos_world_m: v3(0),
        world_from_body: UnitQuaternion::new_normalize(Quaternion::new(setup[3], setup[4], setup[5], setup[6])),
        vel_world_mps: v3(7),
        gyro_bias_rps: v3(10),
        accel_bias_mps2: v3(13),
    };
    let camera = PinholeRadTan {
        fx: setup[16],
        fy: setup[17],
        cx: setup[18],
        cy: setup[19],
        distortion: [setup[20], setup[21], setup[22], setup[23]],
    };
    let t = &setup[24..40];
    let rotation = Matrix3::new(t[0], t[1], t[2], t[4], t[5], t[6], t[8], t[9], t[10]);
    let imu_from_cam = Isometry3::from_parts(
        Translation3::new(t[3], t[7], t[11]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rotation)),
    );
    let config = VioConfig {
        msckf: MsckfConfig {
            imu_noise: ImuNoise {
                gyro_noise_density: setup[42],
                accel_noise_density: setup[43],
                gyro_random_walk: setup[44],
                accel_random_walk: setup[45],
            },
            gravity_mps2: setup[46],
            pixel_noise_px: setup[41],
            estimate_extrinsics: true,
            extrinsic_rotation_fixed: false,
            estimate_time_offset: true,
            estimate_intrinsics: false,
            estimate_distortion: false,
            estimate_imu_shape: false,
            imu_shape: None,
            chi2_gate: true,
            triangulation: TriangulationConfig::default(),
            first_estimate_jacobians: true,
            translation_gauge: true,
            joseph_form: true,
            landmark_parametrization: liefuse::msckf::landmark::LandmarkParametrization::GlobalXyz,
            rolling_shutter: None,
        },
        camera,
        initial_std: InitialStd::openvins_sim(),
        window: N - 1,
        min_track_length: 3,
        iteration: IterationConfig::default(),
        zero_velocity: Some(ZeroVelocityConfig::default()),
        first_update_clones: None,
        max_gyro_rps: 35.0,
        max_acc_mps2: 160.0,
        max_imu_interval_s: 0.1,
        max_tracks_per_update: None,
        max_landmarks: 0,
        landmark_refusals: 1,
        max_landmark_updates: None,
    };
    let start = VioStart { imu, imu_from_cam, time_offset_s: setup[40] };
    let Some(pure) = cortex_m::singleton!(: Option<Vio<f32, N, 70, M>> = Vio::new(config, &start).ok()) else {
        fail("singleton taken twice");
    };
    let Some(pure) = pure.as_mut() else { fail("MSCKF configuration rejected") };
    msckf_run("msckf", pure);
    let hybrid_config = VioConfig {
        msckf: MsckfConfig { joseph_form: false, ..config.msckf },
        max_landmarks: MSCKF_LANDMARKS,
        ..config
    };
    let Some(hybrid) = cortex_m::singleton!(: Option<Vio<f32, N, 118, M, MSCKF_LANDMARKS>> =
        Vio::new(hybrid_config, &start).ok())
    else {
        fail("singleton taken twice");
    };
    let Some(hybrid) = hybrid.as_mut() else { fail("MSCKF configuration with landmarks rejected") };
    msckf_run("msckf16", hybrid);
    motion_start_demo(&config, &start);
}

/// IMU sample `i` of the embedded VIO excerpt.
#[cfg(feature = "msckf")]
fn vio_sample(i: usize) -> liefuse::imu::ImuSample<f32> {
    let r = &VIO_IMU[i * 32..(i + 1) * 32];
    let f = |k: usize| le_f32(&r[8 + 4 * k..]);
    liefuse::imu::ImuSample {
        t_ns: le_i64(r),
        gyr_body_rps: Vector3::new(f(0), f(1), f(2)),
        acc_body_mps2: Vector3::new(f(3), f(4), f(5)),
    }
}

/// The image of the embedded excerpt at byte `*at`: its camera time and its observations (into `observations`),
/// `*at` moved past it; `None` at the end.
#[cfg(feature = "msckf")]
fn vio_frame(
    at: &mut usize,
    observations: &mut [liefuse::msckf::vio::FeatureObservation<f32>],
) -> Option<(i64, usize)> {
    use liefuse::nalgebra::Vector2;
    let a = *at;
    if a + 12 > VIO_FRAMES.len() {
        return None;
    }
    let t_cam_ns = le_i64(&VIO_FRAMES[a..]);
    let n = u32::from_le_bytes([VIO_FRAMES[a + 8], VIO_FRAMES[a + 9], VIO_FRAMES[a + 10], VIO_FRAMES[a + 11]]) as usize;
    if n > observations.len() {
        fail("an image with more than 128 features");
    }
    for (k, o) in observations.iter_mut().take(n).enumerate() {
        let r = &VIO_FRAMES[a + 12 + 12 * k..];
        o.feature_id = u64::from(u32::from_le_bytes([r[0], r[1], r[2], r[3]]));
        o.uv_px = Vector2::new(le_f32(&r[4..]), le_f32(&r[8..]));
    }
    *at = a + 12 + 12 * n;
    Some((t_cam_ns, n))
}

/// The start in motion (`liefuse::msckf::motion_start`, f32, 64 features, 12 images) on the excerpt's first second,
/// which is in flight: its gravity direction and body-frame velocity against the excerpt's true state at its start
/// (`motion_start …` lines), with the RAM, the deepest stack and the instructions of the solve.
#[cfg(feature = "msckf")]
fn motion_start_demo(config: &liefuse::msckf::vio::VioConfig<f32>, start: &liefuse::msckf::vio::VioStart<f32>) {
    use liefuse::msckf::motion_start::{MotionStart, MotionStartConfig, MotionStartError};
    use liefuse::msckf::vio::{FeatureObservation, Frame};
    use liefuse::nalgebra::Vector2;
    type Window = MotionStart<f32, 64, 12>;
    let made = Window::new(
        MotionStartConfig::default(),
        config.camera,
        start.imu_from_cam,
        start.time_offset_s,
        config.msckf.gravity_mps2,
        config.msckf.pixel_noise_px,
        Vector3::zeros(),
    );
    let Some(window) = cortex_m::singleton!(: Option<Window> = made.ok()) else { fail("singleton taken twice") };
    let Some(window) = window.as_mut() else { fail("motion start configuration rejected") };
    let n_imu = VIO_IMU.len() / 32;
    if window.propagate(&vio_sample(0)).is_err() {
        fail("motion start refused an IMU sample");
    }
    let mut next = 1;
    let offset_ns = (start.time_offset_s * 1e9) as i64;
    let mut observations = [FeatureObservation { feature_id: 0, uv_px: Vector2::zeros() }; 128];
    let mut at = 0;
    while let Some((t_cam_ns, n)) = vio_frame(&mut at, &mut observations) {
        let t_img = t_cam_ns + offset_ns;
        if t_img <= vio_sample(0).t_ns {
            continue;
        }
        while next < n_imu && vio_sample(next - 1).t_ns <= t_img {
            if window.propagate(&vio_sample(next)).is_err() {
                fail("motion start refused an IMU sample");
            }
            next += 1;
        }
        match window.add_frame(&Frame { t_cam_ns, observations: &observations[..n] }) {
            Ok(()) => {}
            Err(MotionStartError::WindowFull) => break,
            Err(_) => fail("motion start refused an image"),
        }
    }
    // (The solve holds each feature's reduced system and back-substitution terms in f64: more than PAINT_BYTES.)
    let (bottom, top) = paint_stack_bytes(512 * 1024);
    let begin = SYST::get_current();
    let solved = window.solve();
    let ticks = ticks_between(begin, SYST::get_current());
    let stack = stack_used(bottom, top);
    let s = match solved {
        Ok(s) => s,
        Err(e) => {
            hprintln!("motion_start refused: {}", e);
            fail("motion start refused its window")
        }
    };
    let truth = &start.imu;
    let up = |q: &UnitQuaternion<f32>| q.inverse() * Vector3::z();
    let tilt = up(&truth.world_from_body).angle(&up(&s.imu.world_from_body));
    let v_body = |q: &UnitQuaternion<f32>, v: &Vector3<f32>| q.inverse() * v;
    let dv = (v_body(&s.imu.world_from_body, &s.imu.vel_world_mps)
        - v_body(&truth.world_from_body, &truth.vel_world_mps))
    .amax();
    hprintln!("motion_start t_ns {} (truth {})", s.imu.t_ns, truth.t_ns);
    hprintln!(
        "motion_start images {} features {} dropped {} rms {} px",
        s.images,
        s.features,
        window.dropped(),
        s.rms_px
    );
    hprintln!("motion_start tilt error {} deg sigma {} deg", tilt.to_degrees(), s.tilt_std_rad.to_degrees());
    hprintln!("motion_start velocity error {} m/s sigma {} m/s", dv, s.velocity_std_mps);
    hprintln!("motion_start RAM {} bytes", core::mem::size_of::<Window>());
    hprintln!("motion_start deepest stack {} bytes", stack);
    // (One reading of the 24-bit SysTick: valid up to 2^24 ticks, 671 million instructions.)
    hprintln!("motion_start solve instructions {}", u64::from(ticks) * u64::from(INSTRUCTIONS_PER_TICK));
    if s.imu.t_ns == truth.t_ns && tilt <= 3.0 * s.tilt_std_rad && dv <= 3.0 * s.velocity_std_mps {
        hprintln!("motion_start OK");
    } else {
        fail("motion start out of its 3 sigma");
    }
}

/// Runs `vio` over the embedded excerpt and prints its figures, each line starting with `prefix`.
#[cfg(feature = "msckf")]
fn msckf_run<const D: usize, const L: usize>(prefix: &str, vio: &mut liefuse::msckf::vio::Vio<f32, N, D, M, L>) {
    use liefuse::msckf::filter::UpdateStats;
    use liefuse::msckf::vio::{FeatureObservation, Frame, Vio};
    use liefuse::nalgebra::{ComplexField, Vector2};
    let sample = vio_sample;
    let n_imu = VIO_IMU.len() / 32;
    let mut next = 0;
    let mut latest_ns: Option<i64> = None;
    let mut observations = [FeatureObservation { feature_id: 0, uv_px: Vector2::zeros() }; 128];
    let mut stats = UpdateStats::default();
    let (mut frames, mut dropped) = (0u32, 0usize);
    let (mut landmarks_made, mut landmark_pixels) = (0usize, 0usize);
    let (bottom, top) = paint_stack();
    let mut ticks = 0u64;
    let mut at = 0;
    while let Some((t_cam_ns, n)) = vio_frame(&mut at, &mut observations) {
        // As the host's runner: skip an image that is not after the estimate, feed the IMU through the first
        // sample after it, stop when the IMU ends.
        let t_img = vio.image_time_ns(t_cam_ns);
        if t_img <= vio.imu_state().t_ns {
            continue;
        }
        while next < n_imu && latest_ns.is_none_or(|l| l <= t_img) {
            if vio.propagate(&sample(next)).is_err() {
                fail("MSCKF refused an IMU sample");
            }
            latest_ns = Some(sample(next).t_ns);
            next += 1;
        }
        if latest_ns.is_none_or(|l| l <= t_img) {
            break;
        }
        if vio.propagate_to_image(t_cam_ns).is_err() {
            fail("MSCKF could not propagate to an image");
        }
        let start = SYST::get_current();
        let report = match vio.update_frame(&Frame { t_cam_ns, observations: &observations[..n] }) {
            Ok(r) => r,
            Err(_) => fail("MSCKF refused an image"),
        };
        ticks += u64::from(ticks_between(start, SYST::get_current()));
        stats.tracks += report.stats.tracks;
        stats.used += report.stats.used;
        dropped += report.observations_dropped;
        landmarks_made += report.landmarks.initialized;
        landmark_pixels += report.landmarks.updated;
        frames += 1;
    }
    let stack = stack_used(bottom, top);
    let s = vio.imu_state();
    let p = vio.filter().imu_covariance();
    let sigma = (p[(3, 3)] + p[(4, 4)] + p[(5, 5)]).sqrt();
    let q = s.world_from_body.quaternion();
    hprintln!("{prefix} frames {}", frames);
    hprintln!("{prefix} final t_ns {}", s.t_ns);
    hprintln!("{prefix} final position {} {} {}", s.pos_world_m.x, s.pos_world_m.y, s.pos_world_m.z);
    hprintln!("{prefix} final world_from_body {} {} {} {}", q.w, q.i, q.j, q.k);
    hprintln!("{prefix} position sigma {}", sigma);
    hprintln!("{prefix} tracks used {} of {}, observations dropped {}", stats.used, stats.tracks, dropped);
    hprintln!("{prefix} landmarks made {}, their pixels used {}", landmarks_made, landmark_pixels);
    hprintln!("{prefix} RAM {} bytes", core::mem::size_of::<Vio<f32, N, D, M, L>>());
    hprintln!("{prefix} deepest stack {} bytes", stack);
    hprintln!(
        "{prefix} instructions per frame {}",
        ticks * u64::from(INSTRUCTIONS_PER_TICK) / u64::from(frames.max(1))
    );
    // The pose is checked against the host's f64 run by the test command; here that the run went through and
    // used its tracks as the host does (over 85% used, the gate and the triangulation taking the rest).
    if frames >= 50 && dropped == 0 && stats.used * 100 > 85 * stats.tracks && stats.tracks > 0 {
        hprintln!("{prefix} OK");
    } else {
        fail("MSCKF run incomplete");
    }
}

/// The same recording as a faulty stream (issue 18): every fault of the README's table that a sensor driver can
/// hand the filter, on a fixed schedule. Each bad call must be refused and change nothing; every accepted call must
/// leave a finite state, a unit quaternion and a symmetric positive-definite covariance. Prints the counts and the
/// final error against the optical reference.
#[cfg(feature = "faults")]
fn faulty_stream(config: liefuse::attitude::AttitudeConfig<f32>, name: &str) -> f32 {
    use liefuse::attitude::{AttitudeError, AttitudeFilter, Input};
    use liefuse::imu::ImuSample;
    let Ok(mut filter) = AttitudeFilter::<f32>::new(config) else {
        fail("configuration rejected");
    };
    let (mut refused, mut expected, mut dropped, mut mag_dropped, mut clipped) = (0u32, 0u32, 0u32, 0u32, 0u32);
    let mut reference = UnitQuaternion::identity();
    let mut previous_t = 0i64;
    for (k, chunk) in EXCERPT.chunks_exact(RECORD_BYTES).enumerate() {
        let (t_ns, v) = record(chunk);
        let q_ref = Quaternion::new(v[9], v[10], v[11], v[12]);
        if q_ref.coords.iter().all(|x| x.is_finite()) {
            reference = UnitQuaternion::new_normalize(q_ref);
        }
        // 10% of the samples lost, and a burst of 50 (0.17 s).
        if k % 10 == 9 || (1200..1250).contains(&k) {
            dropped += 1;
            continue;
        }
        let mut gyr = Vector3::new(v[0], v[1], v[2]);
        let acc = Vector3::new(v[3], v[4], v[5]);
        let mag = Vector3::new(v[6], v[7], v[8]);
        if filter.is_initialized() {
            // One bad call of each kind now and then, before the good sample: each must be refused untouched.
            let bad: Option<(ImuSample<f32>, Option<Vector3<f32>>)> = match k % 97 {
                11 => {
                    Some((ImuSample { t_ns, gyr_body_rps: Vector3::new(f32::NAN, 0.0, 0.0), acc_body_mps2: acc }, None))
                }
                23 => Some((ImuSample { t_ns, gyr_body_rps: Vector3::new(1e30, 0.0, 0.0), acc_body_mps2: acc }, None)),
                37 => Some((ImuSample { t_ns: previous_t - 1_000_000, gyr_body_rps: gyr, acc_body_mps2: acc }, None)),
                41 => Some((ImuSample { t_ns: previous_t, gyr_body_rps: gyr, acc_body_mps2: acc }, None)),
                53 => Some((ImuSample { t_ns, gyr_body_rps: gyr, acc_body_mps2: Vector3::zeros() }, None)),
                67 => {
                    Some((ImuSample { t_ns: previous_t + 5_000_000_000, gyr_body_rps: gyr, acc_body_mps2: acc }, None))
                }
                79 => Some((ImuSample { t_ns, gyr_body_rps: gyr, acc_body_mps2: acc }, Some(Vector3::zeros()))),
                _ => None,
            };
            if let Some((sample, bad_mag)) = bad {
                expected += 1;
                let before = filter.clone();
                match filter.step(&sample, bad_mag.as_ref()) {
                    Err(AttitudeError::ZeroNorm(Input::Magnetometer)) => mag_dropped += 1,
                    Err(_) => {}
                    Ok(_) => fail("a faulty sample was accepted"),
                }
                refused += 1;
                if filter != before {
                    fail("a refused sample changed the filter");
                }
            }
        }
        // Saturation: the gyro clipped over the fastest rotations, found as pinned.
        if (CLIP_FROM..CLIP_TO).contains(&k) {
            gyr = gyr.map(|w| w.clamp(-CLIP_RPS, CLIP_RPS));
        }
        let sample = ImuSample { t_ns, gyr_body_rps: gyr, acc_body_mps2: acc };
        match filter.step(&sample, Some(&mag)) {
            Ok(report) => clipped += u32::from(report.gyro_clipped_axes != 0),
            Err(_) => fail("the filter rejected a good sample of the faulty stream"),
        }
        previous_t = t_ns;
        let Some(state) = filter.state() else { continue };
        let q = state.current_world_from_body().into_inner();
        let p = state.covariance;
        let symmetric = (0..6).all(|i| (0..i).all(|j| p[(i, j)] == p[(j, i)]));
        let healthy = (q.norm() - 1.0).abs() < 1e-4 && symmetric && p.cholesky().is_some();
        if !healthy {
            fail("an accepted sample left an unhealthy state");
        }
    }
    let Some(estimate) = filter.world_from_body() else {
        fail("the faulty stream never initialised the filter");
    };
    let e = orientation_error(&estimate, &reference);
    hprintln!(
        "faults ({}): {} bad calls refused of {} (a zero field among them {} times), {} samples dropped, {} clipped",
        name,
        refused,
        expected,
        mag_dropped,
        dropped,
        clipped
    );
    hprintln!("faults ({}) final error vs optical reference: total {} deg", name, e.total_rad.to_degrees());
    e.total_rad.to_degrees()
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
    #[cfg(feature = "faults")]
    {
        use liefuse::attitude::AttitudeConfig;
        let handled = faulty_stream(AttitudeConfig::default(), "fault handling on");
        let unhandled =
            faulty_stream(AttitudeConfig { faults: None, ..AttitudeConfig::default() }, "fault handling off");
        if handled < unhandled && handled < 20.0 {
            hprintln!("faults OK");
        } else {
            fail("the fault handling did not help on the faulty stream");
        }
    }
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
