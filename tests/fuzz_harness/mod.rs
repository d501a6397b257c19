//! Property harnesses shared by the cargo-fuzz targets (`fuzz/fuzz_targets/*.rs`, libFuzzer on nightly) and the
//! stable regression test (`tests/fuzz_regressions.rs`, which runs every committed corpus and crash input through
//! them). Each harness checks properties, not only the absence of a panic:
//! - a filter call either errs and leaves the state bit-identical, or succeeds with a finite state, a unit
//!   quaternion and a symmetric positive-definite covariance;
//! - a reader either errs naming the file, or returns values that re-encode to the same records.
#![allow(dead_code)]

use std::io::Cursor;
use std::path::{Path, PathBuf};

use liefuse::attitude::{AttitudeConfig, AttitudeFilter, AttitudeState, HardIron};
use liefuse::calib::axyb::{self, AxybConfig, Method};
use liefuse::imu::ImuSample;
use liefuse::msckf::vio::{FeatureObservation, Frame, Vio, VioConfig, VioStart};
use liefuse::nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector2, Vector3};
use liefuse::replay::messages::{self, Encoding, Imu, MagneticField};
use liefuse::replay::{replay_stream, ReplayOptions, POSE_TOPIC};
use liefuse::Real;

/// Reads values from fuzz bytes; zeros once they run out.
pub struct Bytes<'a> {
    data: &'a [u8],
}

impl<'a> Bytes<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Self { data }
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = N.min(self.data.len());
        out[..n].copy_from_slice(&self.data[..n]);
        self.data = &self.data[n..];
        out
    }
    pub fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    pub fn i16(&mut self) -> i16 {
        i16::from_le_bytes(self.take())
    }
    pub fn i64(&mut self) -> i64 {
        i64::from_le_bytes(self.take())
    }
    /// A number: mostly a plausible one (an `i16` scaled by `scale`), sometimes an arbitrary bit pattern, a NaN,
    /// an infinity or a huge value.
    pub fn number(&mut self, scale: f64) -> f64 {
        match self.u8() % 16 {
            0 => f64::from_le_bytes(self.take()),
            1 => f64::NAN,
            2 => f64::INFINITY * if self.u8() & 1 == 0 { 1.0 } else { -1.0 },
            3 => 1e30,
            4 => 0.0,
            _ => f64::from(self.i16()) * scale,
        }
    }
    pub fn vec3(&mut self, scale: f64) -> Vector3<f64> {
        Vector3::new(self.number(scale), self.number(scale), self.number(scale))
    }
    /// A time step, ns: mostly forward by up to 65 ms, sometimes zero, backwards or a huge jump.
    pub fn dt_ns(&mut self) -> i64 {
        match self.u8() % 16 {
            0 => 0,
            1 => -(i64::from(self.i16().unsigned_abs()) * 1000),
            2 => self.i64(),
            3 => 5_000_000_000,
            _ => i64::from(self.i16().unsigned_abs()) * 1000 + 1,
        }
    }
}

fn c<T: Real>(x: f64) -> T {
    liefuse::nalgebra::convert(x)
}

fn cast3<T: Real>(v: &Vector3<f64>) -> Vector3<T> {
    v.map(c::<T>)
}

/// A finite state with a unit quaternion and a symmetric positive-definite covariance (and so the hard-iron
/// estimator's, when it runs).
pub fn attitude_state_is_healthy<T: Real>(s: &AttitudeState<T>) -> bool {
    let q = s.world_from_body.quaternion();
    let p = s.covariance;
    let finite = q.coords.iter().chain(s.gyro_bias_rps.iter()).chain(p.iter()).all(|x| x.is_finite());
    let tolerance = c::<T>(1e-4);
    let spd = |p: &Matrix6<T>| (0..6).all(|i| (0..i).all(|j| p[(i, j)] == p[(j, i)])) && p.cholesky().is_some();
    let hard_iron = s.aux.hard_iron.is_none_or(|h| {
        let values = h.covariance.iter().chain(h.field_strap.iter()).chain(h.offset_body.iter());
        values.copied().all(|x| x.is_finite()) && spd(&h.covariance)
    });
    finite && (q.norm() - T::one()).abs() < tolerance && spd(&p) && hard_iron
}

/// Sequences of attitude-filter calls (`step`, `predict`, `update`, `set_state`, `reset`) built from bytes, in
/// the float type `T`.
pub fn attitude_calls<T: Real>(data: &[u8]) {
    let mut b = Bytes::new(data);
    let mut config = match b.u8() % 3 {
        0 => AttitudeConfig::<T>::default(),
        1 => AttitudeConfig::thesis(),
        _ => AttitudeConfig { update_rate_hz: None, nis_gate: Some(c(16.0)), ..AttitudeConfig::default() },
    };
    let flags = b.u8();
    if flags & 1 == 1 {
        if let Some(f) = config.faults.as_mut() {
            f.gyro_range_rps = Some(c(7.36));
        }
    }
    if flags & 2 == 2 {
        config.hard_iron = Some(HardIron::default());
    }
    let mut filter = AttitudeFilter::<T>::new(config).expect("a valid configuration");
    let mut t_ns: i64 = 1_000_000_000;
    while !b.is_empty() {
        let op = b.u8() % 8;
        let next_ns = t_ns.saturating_add(b.dt_ns());
        let before = format!("{:?}", filter.state());
        let gyr = cast3::<T>(&b.vec3(1e-3));
        let acc = cast3::<T>(&b.vec3(1e-3));
        let mag = cast3::<T>(&b.vec3(1e-3));
        let with_mag = b.u8() & 1 == 1;
        let sample = ImuSample { t_ns: next_ns, gyr_body_rps: gyr, acc_body_mps2: acc };
        let ok = match op {
            0..=3 => filter.step(&sample, with_mag.then_some(&mag)).is_ok(),
            4 => filter.predict(&gyr, next_ns).is_ok(),
            5 => filter.update(&acc, with_mag.then_some(&mag), next_ns).is_ok(),
            6 => {
                let mut p = Matrix6::<T>::identity();
                p[(0, 1)] = c(b.number(1e-3));
                p[(1, 0)] = p[(0, 1)];
                let q = liefuse::nalgebra::Quaternion::new(
                    c(b.number(1e-4)),
                    c(b.number(1e-4)),
                    c(b.number(1e-4)),
                    c(b.number(1e-4)),
                );
                let state = AttitudeState::new(next_ns, UnitQuaternion::new_unchecked(q), gyr, p);
                filter.set_state(state).is_ok()
            }
            _ => {
                filter.reset();
                true
            }
        };
        if ok {
            if let Some(s) = filter.state() {
                assert!(attitude_state_is_healthy(s), "op {op}: an accepted call left {s:?}");
                t_ns = s.t_ns;
            }
        } else {
            assert_eq!(before, format!("{:?}", filter.state()), "op {op}: a refused call changed the state");
        }
    }
}

type SmallVio<T, const D: usize> = Vio<T, 4, D, 16>;
type SmallVioState<T, const D: usize> = liefuse::msckf::vio::VioState<T, 4, D, 16>;

/// Sequences of MSCKF calls (`propagate`, `update_frame`) built from bytes, in f64 and in f32, and in f64 with
/// every calibration block estimated (camera model, IMU shape, a rolling shutter's readout time with the clones'
/// velocities: 35 + 1 + 3·4 more entries).
pub fn msckf_calls(data: &[u8]) {
    msckf_calls_in::<f64, 46>(data, 1e-9, false);
    msckf_calls_in::<f32, 46>(data, 1e-4, false);
    msckf_calls_in::<f64, 94>(data, 1e-9, true);
}

fn msckf_calls_in<T: Real + Into<f64>, const D: usize>(data: &[u8], tolerance: f64, calibrate: bool) {
    let mut b = Bytes::new(data);
    let mut config = VioConfig::<f64> { window: 3, ..VioConfig::default() };
    let m = &mut config.msckf;
    (m.estimate_intrinsics, m.estimate_distortion, m.estimate_imu_shape) = (calibrate, calibrate, calibrate);
    m.rolling_shutter = calibrate.then_some(liefuse::msckf::filter::RollingShutter {
        readout_time_s: 0.02,
        rows: 480,
        estimate_readout_time: true,
    });
    let config = config.cast::<T>();
    let imu = liefuse::msckf::propagation::ImuState::default();
    let start = VioStart { imu, imu_from_cam: Isometry3::identity(), time_offset_s: 0.0 }.cast::<T>();
    let mut vio: Box<SmallVio<T, D>> = Box::new(Vio::new(config, &start).expect("a valid configuration"));
    let (mut t_imu, mut t_cam) = (0i64, 0i64);
    let mut observations = Vec::new();
    while !b.is_empty() {
        let before = vio.state();
        let result = if !b.u8().is_multiple_of(8) {
            let t = t_imu.saturating_add(b.dt_ns() / 4);
            let sample = ImuSample { t_ns: t, gyr_body_rps: cast3(&b.vec3(1e-4)), acc_body_mps2: cast3(&b.vec3(1e-3)) };
            let r = vio.propagate(&sample).map(|_| ());
            if r.is_ok() {
                t_imu = t;
            }
            r
        } else {
            let t = t_cam.saturating_add(b.dt_ns());
            observations.clear();
            for _ in 0..b.u8() % 24 {
                let id = u64::from(b.u8() % 32);
                let uv = Vector2::new(c::<T>(b.number(0.02) + 376.0), c::<T>(b.number(0.02) + 240.0));
                observations.push(FeatureObservation { feature_id: id, uv_px: uv });
            }
            let r = vio.update_frame(&Frame { t_cam_ns: t, observations: &observations }).map(|_| ());
            if r.is_ok() {
                t_cam = t;
            }
            r
        };
        match result {
            Err(e) => assert!(vio_states_identical(&vio.state(), &before), "a refused call ({e:?}) changed the state"),
            Ok(()) => {
                let s = vio.imu_state().cast::<f64>();
                let dim = vio.filter().dim();
                let p = vio.filter().covariance().map(Into::<f64>::into).view((0, 0), (dim, dim)).clone_owned();
                let symmetric = (0..p.nrows()).all(|i| (0..i).all(|j| p[(i, j)] == p[(j, i)]));
                let finite = s.pos_world_m.iter().chain(s.vel_world_mps.iter()).chain(p.iter()).all(|v| v.is_finite());
                let q = vio.imu_state().world_from_body.quaternion().coords.map(Into::<f64>::into);
                let unit = (q.norm() - 1.0).abs() < tolerance;
                // Semi-definite: a clone is an exact copy of the IMU pose when it is made (the pair is singular
                // until propagation adds noise); to the rounding of the type.
                let scale = (0..p.nrows()).map(|i| p[(i, i)]).fold(1.0, f64::max);
                // Smallest eigenvalue ≥ −tolerance·scale, checked as a Cholesky factorisation of P + tolerance·scale·I
                // (a full eigendecomposition after every call made this target 20× slower).
                let shifted = &p + liefuse::nalgebra::DMatrix::<f64>::identity(dim, dim) * (tolerance * scale);
                let psd = finite && shifted.cholesky().is_some();
                assert!(
                    finite && unit && symmetric && psd,
                    "an accepted call left an unhealthy state: finite {finite} unit {unit} symmetric {symmetric} \
                     positive definite {psd}"
                );
            }
        }
    }
}

/// Two estimator states are bit-identical (the covariance, most of the state, compared by bit pattern: `==` would
/// call a NaN unequal to itself).
fn vio_states_identical<T: Real + Into<f64>, const D: usize>(a: &SmallVioState<T, D>, b: &SmallVioState<T, D>) -> bool {
    let bits = |x: &T| Into::<f64>::into(*x).to_bits();
    let (fa, fb) = (&a.filter, &b.filter);
    fa.cov.iter().zip(fb.cov.iter()).all(|(x, y)| bits(x) == bits(y))
        && fa.mean == fb.mean
        && fa.n_clones == fb.n_clones
        && fa.n_landmarks == fb.n_landmarks
        && fa.last_sample == fb.last_sample
        && fa.fej == fb.fej
        && fa.translation_gauge == fb.translation_gauge
        && a.policy == b.policy
}

/// The replay of an arbitrary byte string as an MCAP file, in memory: it never panics, its output is a valid MCAP
/// file, with one unit quaternion per estimate it reports.
pub fn replay_mcap(data: &[u8]) {
    let options = ReplayOptions { max_record_bytes: 1 << 20, ..ReplayOptions::default() };
    let (summary, sink) =
        replay_stream(Cursor::new(data), Cursor::new(Vec::new()), &options, |_| {}).expect("an in-memory sink");
    let bytes = sink.into_inner();
    let mut poses = 0u64;
    for message in mcap::io::MessageReader::new(Cursor::new(&bytes)) {
        let message = message.expect("the output is a valid MCAP file");
        if message.channel.topic == POSE_TOPIC {
            let p: messages::PoseStamped = Encoding::Cdr.decode(&message.data).expect("a pose");
            let q = p.pose.orientation;
            let norm = (q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z).sqrt();
            assert!((norm - 1.0).abs() < 1e-9, "a pose of norm {norm}");
            poses += 1;
        }
    }
    assert_eq!(poses, summary.estimates_written);
}

/// The message decoders on arbitrary bytes: a decoded message re-encodes (CDR) to bytes that decode to the same
/// encoding again.
pub fn decode_messages(data: &[u8]) {
    let Some((&selector, body)) = data.split_first() else { return };
    let encoding = if selector & 1 == 0 { Encoding::Cdr } else { Encoding::Json };
    if selector & 2 == 0 {
        if let Ok(m) = encoding.decode::<Imu>(body) {
            let bytes = messages::encode_cdr(&m).expect("encodes");
            let again: Imu = Encoding::Cdr.decode(&bytes).expect("its own encoding decodes");
            assert_eq!(messages::encode_cdr(&again).expect("encodes"), bytes);
        }
    } else if let Ok(m) = encoding.decode::<MagneticField>(body) {
        let bytes = messages::encode_cdr(&m).expect("encodes");
        let again: MagneticField = Encoding::Cdr.decode(&bytes).expect("its own encoding decodes");
        assert_eq!(messages::encode_cdr(&again).expect("encodes"), bytes);
    }
}

/// A scratch folder of this process for the file readers.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("liefuse-fuzz-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a scratch folder");
    dir
}

/// The VIO dataset readers on arbitrary files: the bytes, split at `0xff` bytes, become `imu.csv`,
/// `features.csv`, `camera.yaml` and `groundtruth.csv`. An error names its file; a dataset read writes back and
/// reads again to the same values.
pub fn vio_dataset(data: &[u8]) {
    let dir = scratch("in");
    let mut parts = data.split(|&b| b == 0xff);
    for name in ["imu.csv", "features.csv", "camera.yaml", "groundtruth.csv"] {
        let path = dir.join(name);
        match parts.next() {
            Some(p) => std::fs::write(&path, p).expect("scratch write"),
            None => {
                let _ = std::fs::remove_file(&path);
            }
        }
    }
    match liefuse::vio::files::Dataset::read(&dir) {
        Err(e) => {
            let named = ["imu.csv", "features.csv", "camera.yaml", "groundtruth.csv"]
                .iter()
                .any(|n| e.path.file_name().is_some_and(|f| f == *n));
            assert!(named && !e.message.is_empty(), "an error without its file: {e}");
        }
        Ok(d) => {
            let out = scratch("out");
            d.write(&out).expect("a dataset that was read can be written");
            let mut again = liefuse::vio::files::Dataset::read(&out).expect("what was written reads again");
            // `camera.yaml` holds the camera pose as a matrix: matrix -> quaternion -> matrix is exact only to
            // rounding. Everything else must come back bit for bit.
            let (a, b) = (again.camera.imu_from_cam, d.camera.imu_from_cam);
            let moved = a.rotation.angle_to(&b.rotation);
            assert!(
                moved < 1e-12,
                "the camera rotation moved by {moved:e} rad: {:?} then {:?}",
                b.rotation,
                a.rotation
            );
            assert_eq!(a.translation, b.translation);
            again.camera.imu_from_cam = b;
            assert_eq!(again, d, "re-encoded records differ");
        }
    }
}

fn pose(b: &mut Bytes<'_>) -> Isometry3<f64> {
    let axis = b.vec3(1e-4);
    let t = b.vec3(1e-3);
    Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_scaled_axis(axis))
}

/// AX = YB on arbitrary poses: an error, or finite X and Y.
pub fn axyb_inputs(data: &[u8]) {
    let mut b = Bytes::new(data);
    let n = usize::from(b.u8() % 12);
    let a: Vec<_> = (0..n).map(|_| pose(&mut b)).collect();
    let bb: Vec<_> = (0..n + usize::from(b.u8() % 2)).map(|_| pose(&mut b)).collect();
    let method = if b.u8() & 1 == 0 { Method::Global } else { Method::Local };
    if let Ok(s) = axyb::solve(&a, &bb, method, &AxybConfig::default()) {
        let finite = s.x.to_homogeneous().iter().chain(s.y.to_homogeneous().iter()).all(|v| v.is_finite());
        assert!(finite, "a solution that is not finite");
    }
}

/// The committed inputs of a fuzz target: its corpus and its regressions (crashes found and fixed).
pub fn committed_inputs(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut out = Vec::new();
    for kind in ["corpus", "regressions"] {
        let Ok(entries) = std::fs::read_dir(root.join(kind).join(target)) else { continue };
        for e in entries.flatten() {
            let bytes = std::fs::read(e.path()).expect("a committed input");
            out.push((e.path(), bytes));
        }
    }
    out.sort();
    out
}

/// The front end on arbitrary images: a 64×48 tracker (2 pyramid levels, at most 32 tracks) fed frames whose
/// pixels, times, strides and rotation priors come from the bytes. A refused frame leaves the tracks as they were;
/// an accepted one leaves tracks inside the image with finite, consistent coordinates and unique identifiers.
pub fn vision_frames(data: &[u8]) {
    use liefuse::camera::PinholeRadTan;
    use liefuse::vision::{GrayImage, Tracker, TrackerConfig};
    const W: usize = 64;
    const H: usize = 48;
    let camera = PinholeRadTan { fx: 50.0f32, fy: 50.0, cx: 32.0, cy: 24.0, distortion: [-0.1, 0.01, 0.0, 0.0] };
    let mut config = TrackerConfig::new(camera, W, H);
    config.max_tracks = 32;
    config.grid = (4, 3);
    config.pyramid_levels = 2;
    config.min_distance_px = 4.0;
    config.klt.half_window = 3;
    let mut tracker = Tracker::<Vec<u8>, 32>::with_buffers(config).expect("a valid configuration");
    let mut b = Bytes::new(data);
    let mut t_ns = 0i64;
    let mut pixels = vec![0u8; (W + 8) * H];
    while !b.is_empty() {
        let stride = W + usize::from(b.u8() % 8);
        let fill = b.u8();
        for (k, p) in pixels.iter_mut().enumerate() {
            // Some bytes of the input, the rest a pattern, so that frames have corners to find.
            *p = if k % 7 == 0 { b.u8() } else { fill.wrapping_add((k as u8).wrapping_mul(37)) };
        }
        t_ns = t_ns.saturating_add(b.dt_ns() / 8);
        let axis = b.vec3(1e-5);
        let prior = UnitQuaternion::from_scaled_axis(axis.map(|v| v as f32));
        let with_prior = b.u8() & 1 == 0;
        let height = if b.u8().is_multiple_of(16) { H - 1 } else { H };
        let Ok(image) = GrayImage::new(&pixels[..stride * height], W, height, stride) else { continue };
        let before = tracker.tracks().to_vec();
        match tracker.track(&image, t_ns, with_prior.then_some(&prior)) {
            Err(e) => assert_eq!(tracker.tracks(), &before[..], "a refused frame ({e}) changed the tracks"),
            Ok(report) => {
                let tracks = tracker.tracks();
                assert!(tracks.len() <= 32 && report.kept + report.new == tracks.len(), "{report:?}");
                for (i, t) in tracks.iter().enumerate() {
                    let inside = t.uv_px.x >= 0.0 && t.uv_px.y >= 0.0 && t.uv_px.x < W as f32 && t.uv_px.y < H as f32;
                    assert!(inside && t.xy_normalized.iter().all(|v| v.is_finite()), "{t:?}");
                    assert!(tracks[..i].iter().all(|o| o.id != t.id), "two tracks with id {}", t.id);
                }
            }
        }
    }
}

/// The ROS 2 image-log reader on an arbitrary file: an error names the file; a log read has increasing finite IMU
/// samples and a usable camera, and its second reading hands every image on, each decoded to its own size or
/// refused with a reason, so the front end tracks or leaves out each one.
pub fn image_log(data: &[u8]) {
    use liefuse::vio::ros2::{ImageLog, LogOptions};
    let path = scratch("in").join("log.mcap");
    std::fs::write(&path, data).expect("scratch write");
    let log = match ImageLog::read(&path, &LogOptions::default()) {
        Ok(l) => l,
        Err(e) => {
            let message = e.to_string();
            assert!(message.contains("log.mcap") && message.len() > 20, "an error without its file: {message}");
            return;
        }
    };
    assert!(log.imu.windows(2).all(|w| w[1].t_ns > w[0].t_ns), "IMU stamps not increasing");
    assert!(log.imu.iter().all(|s| s.gyr_body_rps.iter().chain(s.acc_body_mps2.iter()).all(|v| v.is_finite())));
    let c = &log.camera;
    assert!(c.camera.fx > 0.0 && c.camera.fy > 0.0 && c.image_width > 0 && c.image_height > 0);
    let mut seen = 0usize;
    let failure = log
        .for_each_image(|index, _, name, image, _| {
            assert_eq!(index, seen);
            assert!(name.starts_with(&log.image_topic));
            match image {
                Ok(g) => assert_eq!(g.pixels.len(), g.width * g.height, "{name}"),
                Err(e) => assert!(!e.is_empty(), "{name}: an empty reason"),
            }
            seen += 1;
        })
        .expect("the file opened once opens again");
    if failure.is_none() && log.failure.is_none() {
        assert_eq!(seen, log.images, "the two readings disagree");
    }
    if let Ok(run) = log.track(|_, _| {}) {
        let f = &run.frontend;
        assert_eq!(f.frames.len() + f.skipped.len(), seen, "an image neither tracked nor left out");
    }
}

/// The start in motion (`liefuse::msckf::motion_start`) on arbitrary calls, in f64 and f32: a small window (32
/// features, 12 images, EuRoC cam0 and its extrinsics, three images and features enough, wider σ limits) fed IMU samples and images
/// whose values, times and order come from the bytes, solved now and then and at the end. A call either errs or
/// succeeds; a solution has a finite state, a unit quaternion, standard deviations finite, positive and within the
/// configured limits, and at least the configured images and features.
pub fn motion_start_calls(data: &[u8]) {
    motion_start_calls_in::<f64>(data, 1e-9);
    motion_start_calls_in::<f32>(data, 1e-4);
}

fn motion_start_calls_in<T: Real + Into<f64>>(data: &[u8], tolerance: f64) {
    use liefuse::msckf::motion_start::{MotionStart, MotionStartConfig};
    // The simulator's EuRoC cam0 (the committed seed is a simulated flight through it).
    let euroc = liefuse::vio::sim::SimConfig::default().camera;
    let camera = euroc.camera;
    // Limits wide enough that the committed seed (23 features over a second) is accepted.
    let config = MotionStartConfig {
        min_images: 3,
        min_features: 3,
        max_tilt_std_rad: 0.05,
        max_velocity_std_mps: 0.2,
        ..MotionStartConfig::<f64>::default()
    };
    let mut window = Box::new(
        MotionStart::<T, 32, 12>::new(
            config.cast(),
            camera.cast(),
            euroc.imu_from_cam.cast(),
            T::zero(),
            c(9.81),
            c(1.0),
            Vector3::zeros(),
        )
        .expect("a valid configuration"),
    );
    let check = |w: &MotionStart<T, 32, 12>| {
        if let Ok(s) = w.solve() {
            let imu = s.imu.cast::<f64>();
            let finite = imu
                .vel_world_mps
                .iter()
                .chain(imu.gyro_bias_rps.iter())
                .chain(imu.pos_world_m.iter())
                .all(|v| v.is_finite());
            let q = s.imu.world_from_body.quaternion().coords.map(Into::<f64>::into);
            let sigmas: [f64; 3] = [s.tilt_std_rad.into(), s.velocity_std_mps.into(), s.gyro_bias_std_rps.into()];
            assert!(finite && (q.norm() - 1.0).abs() < tolerance, "a solution with a non-finite state or quaternion");
            assert!(sigmas.iter().all(|v| v.is_finite() && *v > 0.0), "a solution's σ {sigmas:?}");
            assert!(sigmas[0] <= config.max_tilt_std_rad * 1.0001 && sigmas[1] <= config.max_velocity_std_mps * 1.0001);
            assert!(s.images >= config.min_images && s.features >= config.min_features);
        }
    };
    let (mut t_imu, mut t_cam) = (0i64, 0i64);
    let mut observations = Vec::new();
    let mut b = Bytes::new(data);
    while !b.is_empty() {
        match b.u8() % 16 {
            0..=2 => {
                let t = t_cam.saturating_add(b.dt_ns().saturating_mul(100));
                observations.clear();
                for _ in 0..b.u8() % 24 {
                    let id = u64::from(b.u8() % 24);
                    let uv = Vector2::new(c::<T>(b.number(0.02) + 376.0), c::<T>(b.number(0.02) + 240.0));
                    observations.push(FeatureObservation { feature_id: id, uv_px: uv });
                }
                if window.add_frame(&Frame { t_cam_ns: t, observations: &observations }).is_ok() {
                    t_cam = t;
                }
            }
            3 => check(&window),
            _ => {
                let t = t_imu.saturating_add(b.dt_ns());
                let gyro = b.vec3(1e-4);
                let acc = b.vec3(1e-3) + Vector3::new(0.0, 0.0, 9.81);
                let sample = ImuSample { t_ns: t, gyr_body_rps: cast3(&gyro), acc_body_mps2: cast3(&acc) };
                if window.propagate(&sample).is_ok() {
                    t_imu = t;
                }
            }
        }
    }
    check(&window);
}
