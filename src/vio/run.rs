//! Running the MSCKF estimator ([`Vio`]) on a dataset folder (feature `std`): feeding it the files, timing it, and
//! the errors against the ground truth. The estimator owns its policy (see [`crate::msckf::vio`]); this module only
//! reads, feeds and measures.
//!
//! The filter starts at the first ground-truth row with the true state and the standard deviations of
//! [`RunOptions::initial_std`] (as OpenVINS's simulation does), and errors are computed without alignment. Without
//! a ground truth it starts at rest ([`static_start`]: the data must begin with the sensor still) and reports no
//! errors (NaN).

use std::fmt;
use std::time::Instant;

use nalgebra::{Isometry3, Translation3, Vector3};

use super::files::{Dataset, EstimateRow, GroundTruthRow};
pub use super::run_options::{Precision, RunOptions, StartMode};
use crate::camera::{PinholeRadTan, INTRINSIC_PARAMS};
use crate::imu::duration_s;
use crate::lie::so3;
use crate::msckf::filter::UpdateStats;
use crate::msckf::imu_shape::ImuShape;
use crate::msckf::layout::{
    ACCEL_BIAS, CLONE_DIM, CLONE_WITH_VELOCITY_DIM, DISTORTION_DIM, GYRO_BIAS, IMU_DIM, IMU_SHAPE_DIM, INTRINSICS_DIM,
    POS, THETA, VEL,
};
use crate::msckf::motion_start::{MotionStart, MotionStartConfig, MotionStartError, MotionStartSolution};
use crate::msckf::propagation::ImuState;
use crate::msckf::vio::{FrameReport, Standstill, Vio, VioError, VioStart};
use crate::ConfigError;

/// Most clones of the desktop estimator: a window of up to 11, plus the newest image's clone during the update.
pub const MAX_CLONES: usize = 12;
/// Its error-state capacity: 22 + 6·12.
pub const MAX_DIM: usize = 94;
/// Its track capacity (an image of OpenVINS's simulator has 100 features; tracks lost before the first update
/// wait for it).
pub const MAX_TRACKS: usize = 512;
/// The desktop estimator (f64).
pub type DesktopVio = Vio<f64, MAX_CLONES, MAX_DIM, MAX_TRACKS>;
/// Most landmarks of the desktop estimator with landmarks ([`RunOptions::landmarks`] above 0).
pub const MAX_LANDMARKS: usize = 64;
/// The error-state entries of the calibration blocks beyond the extrinsics and the time offset (the camera's
/// intrinsics and distortion, the IMU's shape, a rolling shutter's readout time and the clones' velocities).
pub const EXTRA_CALIBRATION_DIM: usize =
    INTRINSICS_DIM + DISTORTION_DIM + IMU_SHAPE_DIM + 1 + (CLONE_WITH_VELOCITY_DIM - CLONE_DIM) * MAX_CLONES;
/// The error-state capacity of the desktop estimator that calibrates the sensors: [`MAX_DIM`] plus
/// [`EXTRA_CALIBRATION_DIM`] (the estimator without it keeps its capacity and speed).
pub const MAX_DIM_CALIBRATION: usize = MAX_DIM + EXTRA_CALIBRATION_DIM;
/// Its error-state capacity: 22 + 6·12 + 3·64, plus [`EXTRA_CALIBRATION_DIM`] (so that it calibrates too).
pub const MAX_DIM_LANDMARKS: usize = MAX_DIM_CALIBRATION + 3 * MAX_LANDMARKS;
/// The desktop estimator with landmarks (f64); the one without keeps its smaller capacity (and speed).
pub type DesktopVioLandmarks = Vio<f64, MAX_CLONES, MAX_DIM_LANDMARKS, MAX_TRACKS, MAX_LANDMARKS>;

/// Why a run stopped.
#[derive(Debug)]
pub enum RunError {
    /// No initial state: the start asked for (or every one [`StartMode::Auto`] tried) failed, for this reason.
    NoStart(String),
    /// The data do not overlap in time.
    NoOverlap,
    /// A setting is out of range.
    Config(ConfigError),
    /// The estimator refused an input.
    Vio(VioError),
    /// The thread of the run could not be started.
    Thread(std::io::Error),
}

impl fmt::Display for RunError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunError::NoStart(why) => write!(f, "no initial state: {why}"),
            RunError::NoOverlap => f.write_str("no camera frame lies within the IMU and ground-truth span"),
            RunError::Config(e) => write!(f, "{e}"),
            RunError::Vio(e) => write!(f, "estimator: {e}"),
            RunError::Thread(e) => write!(f, "cannot start the run's thread: {e}"),
        }
    }
}

impl std::error::Error for RunError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            RunError::Config(e) => Some(e),
            RunError::Vio(e) => Some(e),
            RunError::Thread(e) => Some(e),
            _ => None,
        }
    }
}

impl From<VioError> for RunError {
    fn from(e: VioError) -> Self {
        match e {
            VioError::Config(c) => RunError::Config(c),
            e => RunError::Vio(e),
        }
    }
}

/// The calibration estimates and the IMU variances at one processed frame (beside [`EstimateRow`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameCalibration {
    /// The camera pose in the IMU frame (`p_imu = T·p_cam`).
    pub imu_from_cam: Isometry3<f64>,
    /// The time offset, s (`t_imu = t_cam + t_d`).
    pub time_offset_s: f64,
    /// Standard deviations of the extrinsic rotation error (rad, 3) and translation (m, 3); NaN when the
    /// extrinsics are not estimated.
    pub imu_from_cam_std: [f64; 6],
    /// Standard deviation of the time offset, s; NaN when it is not estimated.
    pub time_offset_std_s: f64,
    /// The rolling shutter's readout time, s (0 for a global shutter).
    pub readout_time_s: f64,
    /// Its standard deviation, s; NaN when it is not estimated.
    pub readout_time_std_s: f64,
    /// The camera model (the estimate when its intrinsics or distortion are estimated).
    pub camera: PinholeRadTan<f64>,
    /// Standard deviations of `[fx, fy, cx, cy, k1, k2, p1, p2]`; NaN for a block that is not estimated.
    pub camera_std: [f64; INTRINSIC_PARAMS],
    /// The IMU's shape matrices `[T⃗_g, T⃗_s, T⃗_a]` (row-major; the ideal IMU when there is none).
    pub imu_shape: [f64; IMU_SHAPE_DIM],
    /// Their standard deviations; NaN when they are not estimated.
    pub imu_shape_std: [f64; IMU_SHAPE_DIM],
    /// The diagonal of the IMU error covariance `[δθ, δp, δv, δb_g, δb_a]`.
    pub imu_variance: [f64; IMU_DIM],
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// The estimate at each processed camera frame (IMU-clock time `t_cam + t̂_d`) with its standard deviations.
    pub estimates: Vec<EstimateRow>,
    /// The calibration at each of those frames.
    pub calibration: Vec<FrameCalibration>,
    /// What each processed frame did.
    pub reports: Vec<FrameReport>,
    /// How the run started (never [`StartMode::Auto`]).
    pub start: StartMode,
    /// The time of the first IMU sample of the data run (after [`RunOptions::skip_s`]), ns.
    pub first_imu_t_ns: i64,
    /// The start in motion's solution, when the run started so.
    pub motion_start: Option<MotionStartSolution<f64>>,
    /// Root mean square of the position error, m: without alignment when the run started from the truth; else
    /// after the 4-degree-of-freedom alignment (heading and origin, unobservable) that minimises it over the run.
    pub position_rmse_m: f64,
    /// Root mean square of the orientation error angle, degrees.
    pub orientation_rmse_deg: f64,
    /// Average NEES of the orientation error (3 dof); NaN without a ground truth. A run that did not start from
    /// the truth is scored in its own gauge: the truth turned about z and moved so that at the start's time it
    /// has the start's heading and position (which a start at rest or in motion sets, not estimates), see
    /// [`start_gauge`].
    pub nees_orientation: f64,
    /// Average NEES of the position error (3 dof); NaN without a ground truth; in the start's gauge as
    /// [`RunResult::nees_orientation`].
    pub nees_position: f64,
    /// Per estimate: the position and orientation NEES (3 dof each, from the 3×3 covariance blocks); NaN where
    /// there is no ground truth.
    pub nees_per_frame: Vec<(f64, f64)>,
    /// The time of each processed frame (standstill test, augmentation, update, marginalisation; the propagation
    /// to the image is not counted), ms, in frame order.
    pub update_ms: Vec<f64>,
    /// Their median, ms.
    pub update_ms_median: f64,
    /// Their mean, ms (OpenVINS reports this one).
    pub update_ms_mean: f64,
    /// 99th percentile, ms.
    pub update_ms_p99: f64,
    /// Largest, ms.
    pub update_ms_max: f64,
    /// Frames processed.
    pub frames: usize,
    /// Sum of the update statistics.
    pub stats: UpdateStats,
    /// Final time offset estimate, s.
    pub time_offset_s: f64,
    /// Final extrinsics estimate.
    pub imu_from_cam: Isometry3<f64>,
    /// Final covariance of the IMU error state `[δθ, δp, δv, δb_g, δb_a]`.
    pub final_imu_covariance: nalgebra::SMatrix<f64, 15, 15>,
    /// Zero-velocity updates applied (frames detected as standstills and accepted by the gate).
    pub zero_velocity_updates: usize,
    /// Updates that were relinearised (more than one pass).
    pub iterated_updates: usize,
}

/// The ground truth at `t_ns` (linear, slerp), from rows sorted by time.
pub fn groundtruth_at(rows: &[GroundTruthRow], t_ns: i64) -> Option<GroundTruthRow> {
    if rows.is_empty() || t_ns < rows[0].t_ns || t_ns > rows[rows.len() - 1].t_ns {
        return None;
    }
    let k = rows.partition_point(|r| r.t_ns <= t_ns).clamp(1, rows.len() - 1);
    let (a, b) = (&rows[k - 1], &rows[k]);
    let s = if b.t_ns > a.t_ns { duration_s::<f64>(a.t_ns, t_ns) / duration_s::<f64>(a.t_ns, b.t_ns) } else { 0.0 };
    let lerp = |x: &Vector3<f64>, y: &Vector3<f64>| x + (y - x) * s;
    Some(GroundTruthRow {
        t_ns,
        world_from_body: Isometry3::from_parts(
            Translation3::from(lerp(&a.world_from_body.translation.vector, &b.world_from_body.translation.vector)),
            a.world_from_body.rotation.slerp(&b.world_from_body.rotation, s),
        ),
        vel_world_mps: lerp(&a.vel_world_mps, &b.vel_world_mps),
        gyro_bias_rps: lerp(&a.gyro_bias_rps, &b.gyro_bias_rps),
        accel_bias_mps2: lerp(&a.accel_bias_mps2, &b.accel_bias_mps2),
    })
}

/// The stack of the thread that [`run`] runs the estimator on: the desktop estimator is built on the stack before
/// it is boxed, and a debug build's copies of it (about 0.7 MB each, 4 MB with landmarks) overflow a test thread's
/// 2 MiB.
pub const RUN_STACK_BYTES: usize = 64 << 20;

/// Runs the estimator on a dataset (module documentation), on a thread of its own with [`RUN_STACK_BYTES`].
pub fn run(dataset: &Dataset, options: &RunOptions) -> Result<RunResult, RunError> {
    if !(options.skip_s >= 0.0 && options.skip_s.is_finite()) {
        return Err(RunError::Config(ConfigError { field: "skip_s", requirement: "finite and not negative" }));
    }
    let skipped;
    let dataset = if options.skip_s > 0.0 {
        let t0 = dataset.imu.first().ok_or(RunError::NoOverlap)?.t_ns;
        let from = t0.saturating_add(crate::imu::ns_from_s(options.skip_s).unwrap_or(i64::MAX));
        let offset_ns = crate::imu::ns_from_s(dataset.camera.time_offset_s).unwrap_or(0);
        skipped = Dataset {
            imu: dataset.imu.iter().filter(|s| s.t_ns >= from).copied().collect(),
            frames: dataset.frames.iter().filter(|f| f.t_cam_ns.saturating_add(offset_ns) > from).cloned().collect(),
            camera: dataset.camera,
            groundtruth: dataset.groundtruth.as_ref().map(|g| g.iter().filter(|r| r.t_ns >= from).copied().collect()),
        };
        if skipped.imu.is_empty() || skipped.frames.is_empty() {
            return Err(RunError::NoOverlap);
        }
        &skipped
    } else {
        dataset
    };
    std::thread::scope(|scope| {
        let worker = std::thread::Builder::new()
            .name("liefuse-vio".into())
            .stack_size(RUN_STACK_BYTES)
            .spawn_scoped(scope, || match (options.precision, options.landmarks, options.calibrates_sensors(dataset)) {
                (Precision::F64, 0, false) => run_here::<f64, MAX_DIM, 0>(dataset, options),
                (Precision::F32, 0, false) => run_here::<f32, MAX_DIM, 0>(dataset, options),
                (Precision::F64, 0, true) => run_here::<f64, MAX_DIM_CALIBRATION, 0>(dataset, options),
                (Precision::F32, 0, true) => run_here::<f32, MAX_DIM_CALIBRATION, 0>(dataset, options),
                (Precision::F64, _, _) => run_here::<f64, MAX_DIM_LANDMARKS, MAX_LANDMARKS>(dataset, options),
                (Precision::F32, _, _) => run_here::<f32, MAX_DIM_LANDMARKS, MAX_LANDMARKS>(dataset, options),
            })
            .map_err(RunError::Thread)?;
        worker.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    })
}

fn run_here<T: crate::Real + Into<f64>, const D: usize, const L: usize>(
    dataset: &Dataset,
    options: &RunOptions,
) -> Result<RunResult, RunError> {
    let gt = dataset.groundtruth.as_deref();
    let config = options.vio_config(dataset);
    let imu = &dataset.imu;
    let mut config = config;
    let (mut initial, mut next, start_mode, motion) = initial_state(dataset, options)?;
    if let Some(m) = &motion {
        let s = &mut config.initial_std;
        s.orientation_rad = s.orientation_rad.max(m.tilt_std_rad);
        s.velocity_mps = s.velocity_mps.max(m.velocity_std_mps);
        s.gyro_bias_rps = s.gyro_bias_rps.max(m.gyro_bias_std_rps);
    }
    let score_online = start_mode == StartMode::Truth;
    // (Only a start from the truth is perturbed: a start at rest or in motion has its own error.)
    if let Some(seed) = options.initial_error_seed.filter(|_| start_mode == StartMode::Truth) {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let s = &options.initial_std;
        let blocks = [
            (THETA, s.orientation_rad),
            (POS, s.position_m),
            (VEL, s.velocity_mps),
            (GYRO_BIAS, s.gyro_bias_rps),
            (ACCEL_BIAS, s.accel_bias_mps2),
        ];
        let mut dx = [0.0; IMU_DIM];
        for (range, std) in blocks {
            for d in &mut dx[range] {
                let n: f64 = StandardNormal.sample(&mut rng);
                *d = n * std;
            }
        }
        crate::msckf::propagation::correct(&mut initial, &nalgebra::SMatrix::<f64, IMU_DIM, 1>::from_column_slice(&dx));
    }
    let cam = &dataset.camera;
    let start = VioStart { imu: initial, imu_from_cam: cam.imu_from_cam, time_offset_s: cam.time_offset_s };
    let mut vio: Box<Vio<T, MAX_CLONES, D, MAX_TRACKS, L>> = Box::new(Vio::new(config.cast(), &start.cast())?);
    let to_t = |v: &Vector3<f64>| v.map(|x| crate::c::<T>(x));
    let to_f64 = |v: &Vector3<T>| v.map(Into::into);
    let mut observations: Vec<crate::msckf::vio::FeatureObservation<T>> = Vec::new();
    let mut estimates = Vec::new();
    let mut nees_per_frame = Vec::new();
    let mut calibration = Vec::new();
    let mut reports = Vec::new();
    let mut times_ms = Vec::new();
    let mut stats = UpdateStats::default();
    let (mut sq_p, mut sq_r, mut nees_r, mut nees_p) = (0.0, 0.0, 0.0, 0.0);
    let (mut zupts, mut relinearised, mut scored) = (0usize, 0usize, 0usize);
    let mut latest_ns = None;
    // The truth in the estimate's gauge (the identity from the truth).
    let gauge = match gt.and_then(|gt| groundtruth_at(gt, initial.t_ns)).filter(|_| !score_online) {
        Some(first) => start_gauge(&first.world_from_body, &initial),
        None => Isometry3::identity(),
    };
    for frame in &dataset.frames {
        let t_img = vio.image_time_ns(frame.t_cam_ns);
        if t_img <= vio.imu_state().t_ns {
            continue;
        }
        // The IMU through the first sample after the image.
        while next < imu.len() && latest_ns.is_none_or(|l| l <= t_img) {
            let r = &imu[next];
            let sample = crate::imu::ImuSample {
                t_ns: r.t_ns,
                gyr_body_rps: to_t(&r.gyr_body_rps),
                acc_body_mps2: to_t(&r.acc_body_mps2),
            };
            vio.propagate(&sample)?;
            latest_ns = Some(imu[next].t_ns);
            next += 1;
        }
        if latest_ns.is_none_or(|l| l <= t_img) {
            break;
        }
        vio.propagate_to_image(frame.t_cam_ns)?;
        let started = Instant::now();
        observations.clear();
        observations.extend(frame.observations.iter().map(|o| crate::msckf::vio::FeatureObservation {
            feature_id: o.feature_id,
            uv_px: o.uv_px.map(|x| crate::c::<T>(x)),
        }));
        let report =
            vio.update_frame(&crate::msckf::vio::Frame { t_cam_ns: frame.t_cam_ns, observations: &observations })?;
        times_ms.push(started.elapsed().as_secs_f64() * 1e3);
        stats.add(&report.stats);
        zupts += usize::from(report.standstill == Standstill::Applied);
        relinearised += usize::from(report.passes > 1);
        reports.push(report);
        // Record and score.
        let s = vio.imu_state().cast::<f64>();
        let p = vio.filter().imu_covariance().map(Into::<f64>::into);
        let std = |at: usize| Vector3::new(p[(at, at)].sqrt(), p[(at + 1, at + 1)].sqrt(), p[(at + 2, at + 2)].sqrt());
        let est = EstimateRow {
            state: GroundTruthRow {
                t_ns: s.t_ns,
                world_from_body: Isometry3::from_parts(Translation3::from(s.pos_world_m), s.world_from_body),
                vel_world_mps: s.vel_world_mps,
                gyro_bias_rps: s.gyro_bias_rps,
                accel_bias_mps2: s.accel_bias_mps2,
            },
            orientation_std_rad: std(THETA.start),
            position_std_m: std(POS.start),
        };
        let mut frame_nees = (f64::NAN, f64::NAN);
        if let Some(truth) = gt.and_then(|gt| groundtruth_at(gt, s.t_ns)).map(|t| gauge * t.world_from_body) {
            scored += 1;
            let e_p: Vector3<f64> = truth.translation.vector - s.pos_world_m;
            let e_r = so3::log(&(truth.rotation * s.world_from_body.inverse()));
            sq_p += e_p.norm_squared();
            sq_r += e_r.norm_squared();
            let p_r = p.fixed_view::<3, 3>(THETA.start, THETA.start).into_owned();
            let p_p = p.fixed_view::<3, 3>(POS.start, POS.start).into_owned();
            frame_nees = (
                p_p.try_inverse().map_or(f64::NAN, |i| (e_p.transpose() * i * e_p)[0]),
                p_r.try_inverse().map_or(f64::NAN, |i| (e_r.transpose() * i * e_r)[0]),
            );
            nees_p += frame_nees.0;
            nees_r += frame_nees.1;
        }
        nees_per_frame.push(frame_nees);
        estimates.push(est);
        calibration.push(frame_calibration(&*vio));
    }
    let n = estimates.len();
    if n == 0 {
        return Err(RunError::NoOverlap);
    }
    let mut sorted = times_ms.clone();
    sorted.sort_by(f64::total_cmp);
    let pick = |q: f64| sorted[((sorted.len() as f64 - 1.0) * q).round() as usize];
    let (position_rmse_m, orientation_rmse_deg) = match gt {
        Some(gt) if !score_online => aligned_errors(&estimates, gt),
        _ => ((sq_p / scored as f64).sqrt(), (sq_r / scored as f64).sqrt().to_degrees()),
    };
    Ok(RunResult {
        start: start_mode,
        first_imu_t_ns: imu.first().map_or(0, |s| s.t_ns),
        motion_start: motion,
        position_rmse_m,
        orientation_rmse_deg,
        nees_orientation: nees_r / scored as f64,
        nees_per_frame,
        nees_position: nees_p / scored as f64,
        update_ms_median: pick(0.5),
        update_ms_mean: times_ms.iter().sum::<f64>() / times_ms.len() as f64,
        update_ms_p99: pick(0.99),
        update_ms_max: pick(1.0),
        frames: n,
        stats,
        time_offset_s: vio.time_offset_s().into(),
        imu_from_cam: Isometry3::from_parts(
            Translation3::from(to_f64(&vio.imu_from_cam().translation.vector)),
            crate::cast_rotation(&vio.imu_from_cam().rotation),
        ),
        final_imu_covariance: vio.filter().imu_covariance().map(Into::into),
        update_ms: times_ms.clone(),
        zero_velocity_updates: zupts,
        iterated_updates: relinearised,
        estimates,
        calibration,
        reports,
    })
}

/// The gauge of a start that is not from the truth: the rotation about z and the translation that take the
/// true pose at the start's time, `truth`, to the start's heading (the yaw of the body's x axis) and position.
/// The start sets these (they are not observable); its tilt, velocity and biases are estimates, and stay compared
/// with the truth's.
pub fn start_gauge(truth: &Isometry3<f64>, start: &ImuState<f64>) -> Isometry3<f64> {
    let yaw = |r: &nalgebra::UnitQuaternion<f64>| {
        let x = r * Vector3::x();
        x.y.atan2(x.x)
    };
    let turn = nalgebra::UnitQuaternion::from_axis_angle(
        &Vector3::z_axis(),
        yaw(&start.world_from_body) - yaw(&truth.rotation),
    );
    Isometry3::from_parts(Translation3::from(start.pos_world_m - turn * truth.translation.vector), turn)
}

/// The initial state of a run ([`RunOptions::start`]), the index of the next IMU sample, the start used and, in
/// motion, its solution.
#[allow(clippy::type_complexity)]
fn initial_state(
    dataset: &Dataset,
    options: &RunOptions,
) -> Result<(ImuState<f64>, usize, StartMode, Option<MotionStartSolution<f64>>), RunError> {
    let imu = &dataset.imu;
    let cam = &dataset.camera;
    let truth = || -> Result<_, RunError> {
        let gt = dataset.groundtruth.as_deref().ok_or(RunError::NoStart("the folder has no ground truth".into()))?;
        let t0 = gt.first().ok_or(RunError::NoOverlap)?.t_ns.max(imu.first().ok_or(RunError::NoOverlap)?.t_ns);
        let next = imu.partition_point(|r| r.t_ns < t0);
        if next >= imu.len() {
            return Err(RunError::NoOverlap);
        }
        let first = groundtruth_at(gt, imu[next].t_ns).ok_or(RunError::NoOverlap)?;
        let start = ImuState {
            t_ns: imu[next].t_ns,
            world_from_body: first.world_from_body.rotation,
            pos_world_m: first.world_from_body.translation.vector,
            vel_world_mps: first.vel_world_mps,
            gyro_bias_rps: first.gyro_bias_rps,
            accel_bias_mps2: first.accel_bias_mps2,
        };
        Ok((start, next, StartMode::Truth, None))
    };
    let rest = || {
        static_start(imu, &cam.imu, cam.gravity_mps2)
            .map(|(s, next)| (s, next, StartMode::Rest, None))
            .map_err(|why| format!("the data do not begin at rest ({why})"))
    };
    let motion = || {
        motion_start(dataset, &options.motion_start)
            .map(|(m, next)| (m.imu, next, StartMode::Motion, Some(m)))
            .map_err(|why| format!("no start in motion ({why})"))
    };
    match options.start {
        StartMode::Truth => truth(),
        StartMode::Rest => rest().map_err(RunError::NoStart),
        StartMode::Motion => motion().map_err(RunError::NoStart),
        StartMode::Auto if dataset.groundtruth.is_some() => truth(),
        StartMode::Auto => rest()
            .or_else(|at_rest| motion().map_err(|in_motion| RunError::NoStart(format!("{at_rest}, and {in_motion}")))),
    }
}

/// Features the desktop's start in motion holds.
pub const MOTION_START_FEATURES: usize = 512;
/// Images it holds.
pub const MOTION_START_IMAGES: usize = 64;
/// How far into the data the start in motion looks for a window that makes the state observable, s.
pub const MOTION_START_SEARCH_S: f64 = 30.0;

/// The start in motion ([`crate::msckf::motion_start`]) on a dataset: the first window (from the first IMU
/// sample, then every half window) that it accepts, within [`MOTION_START_SEARCH_S`] of the start; its solution
/// (the state at the window's first IMU sample) and the index of the next sample; otherwise the last window's
/// reason. Its camera, time offset and noise are `camera.yaml`'s, its gyro bias zero.
pub fn motion_start(
    dataset: &Dataset,
    config: &MotionStartConfig<f64>,
) -> Result<(MotionStartSolution<f64>, usize), String> {
    type Window = MotionStart<f64, MOTION_START_FEATURES, MOTION_START_IMAGES>;
    let (imu, cam) = (&dataset.imu, &dataset.camera);
    let t_begin = imu.first().ok_or("no IMU samples")?.t_ns;
    let mut first = 0;
    let mut last_error = String::from("no images");
    let mut tried = 0;
    while first + 1 < imu.len() && duration_s::<f64>(t_begin, imu[first].t_ns) <= MOTION_START_SEARCH_S {
        let mut window: Box<Window> = Box::new(
            Window::new(
                *config,
                cam.camera,
                cam.imu_from_cam,
                cam.time_offset_s,
                cam.gravity_mps2,
                cam.pixel_noise_px,
                Vector3::zeros(),
            )
            .map_err(|e| e.to_string())?,
        );
        let t0 = imu[first].t_ns;
        let t_first_image = fill_window(&mut window, dataset, first).map_err(|e| e.to_string())?;
        tried += 1;
        match window.solve() {
            Ok(solution) => return Ok((solution, first + 1)),
            Err(e) => last_error = format!("{e}; {tried} windows tried"),
        }
        // The next window: half a window on.
        let half = crate::imu::ns_from_s(config.window_s * 0.5).unwrap_or(i64::MAX);
        let from = t_first_image.unwrap_or(t0).saturating_add(half);
        let step = imu.partition_point(|s| s.t_ns < from);
        if step <= first {
            break;
        }
        first = step;
    }
    Err(last_error)
}

/// Feeds a start in motion the dataset from IMU sample `first` on, in the runner's order (the IMU through the
/// first sample after each image, then the image), until the window is full or the data end; the time of its
/// first image (IMU clock), if any. The readings go through `camera.yaml`'s IMU shape when it states one
/// (`T_a⁻¹a`, `T_g⁻¹(ω − T_s·â)`, Eqs. (6.8), (6.18) without biases), as the filter then reads them; the readings
/// and pixels are rounded to `T`.
pub fn fill_window<T: crate::Real + Into<f64>, const F: usize, const K: usize>(
    window: &mut MotionStart<T, F, K>,
    dataset: &Dataset,
    first: usize,
) -> Result<Option<i64>, MotionStartError> {
    let imu = &dataset.imu;
    let shape = dataset.camera.imu_shape.and_then(|m| m.inverses().map(|inv| (m, inv)));
    let sample = |s: &crate::imu::ImuSample<f64>| {
        let (gyr, acc) = match &shape {
            Some((m, inv)) => {
                let c = m.correct(inv, s, &ImuState::default());
                (c.gyr_body_rps, c.acc_body_mps2)
            }
            None => (s.gyr_body_rps, s.acc_body_mps2),
        };
        crate::imu::ImuSample {
            t_ns: s.t_ns,
            gyr_body_rps: gyr.map(crate::c::<T>),
            acc_body_mps2: acc.map(crate::c::<T>),
        }
    };
    let Some(start) = imu.get(first) else { return Ok(None) };
    window.propagate(&sample(start))?;
    let offset_ns = crate::imu::ns_from_s(dataset.camera.time_offset_s).unwrap_or(0);
    let mut next = first + 1;
    let mut t_first_image = None;
    let mut observations = Vec::new();
    for frame in dataset.frames.iter().filter(|f| f.t_cam_ns.saturating_add(offset_ns) > start.t_ns) {
        let t_img = frame.t_cam_ns.saturating_add(offset_ns);
        while next < imu.len() && imu[next - 1].t_ns <= t_img {
            window.propagate(&sample(&imu[next]))?;
            next += 1;
        }
        if imu[next - 1].t_ns <= t_img {
            break;
        }
        observations.clear();
        observations.extend(frame.observations.iter().map(|o| crate::msckf::vio::FeatureObservation {
            feature_id: o.feature_id,
            uv_px: o.uv_px.map(crate::c::<T>),
        }));
        match window.add_frame(&crate::msckf::vio::Frame { t_cam_ns: frame.t_cam_ns, observations: &observations }) {
            Ok(()) => {
                t_first_image.get_or_insert(t_img);
            }
            Err(MotionStartError::WindowFull) => break,
            Err(e) => return Err(e),
        }
    }
    Ok(t_first_image)
}

/// The position and orientation RMSE (m, degrees) of `estimates` against `truth` after the alignment of heading
/// and origin that minimises the squared position errors (the closed form of the planar rotation and translation;
/// the unobservable directions of a VIO started without the truth).
pub fn aligned_errors(estimates: &[EstimateRow], truth: &[GroundTruthRow]) -> (f64, f64) {
    let pairs: Vec<_> =
        estimates.iter().filter_map(|e| groundtruth_at(truth, e.state.t_ns).map(|t| (e.state, t))).collect();
    if pairs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = pairs.len() as f64;
    let mean =
        |f: &dyn Fn(&(GroundTruthRow, GroundTruthRow)) -> Vector3<f64>| pairs.iter().map(f).sum::<Vector3<f64>>() / n;
    let me = mean(&|(e, _)| e.world_from_body.translation.vector);
    let mt = mean(&|(_, t)| t.world_from_body.translation.vector);
    // The yaw ψ maximising Σ (t − t̄)·R_z(ψ)(e − ē) over the horizontal components.
    let (mut a, mut b) = (0.0, 0.0);
    for (e, t) in &pairs {
        let de = e.world_from_body.translation.vector - me;
        let dt = t.world_from_body.translation.vector - mt;
        a += de.x * dt.x + de.y * dt.y;
        b += de.x * dt.y - de.y * dt.x;
    }
    let yaw = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), b.atan2(a));
    let (mut sq_p, mut sq_r) = (0.0, 0.0);
    for (e, t) in &pairs {
        let p = yaw * (e.world_from_body.translation.vector - me) + mt;
        sq_p += (p - t.world_from_body.translation.vector).norm_squared();
        sq_r += so3::log(&(t.world_from_body.rotation * (yaw * e.world_from_body.rotation).inverse())).norm_squared();
    }
    ((sq_p / n).sqrt(), (sq_r / n).sqrt().to_degrees())
}

/// The span of IMU samples a static start averages, s.
pub const STATIC_WINDOW_S: f64 = 0.5;

/// The initial state of a recording that begins at rest, from its first [`STATIC_WINDOW_S`] of IMU samples: the
/// orientation that turns the mean specific force onto +z (the heading is not observable at rest: the world's x axis
/// is the body's, projected on the horizontal), zero velocity and position, the gyro bias the mean rate, the
/// accelerometer bias zero; the state at the window's last sample (and the index of the next one). At rest means
/// every gyro axis within 5 white-noise standard deviations of its mean and every specific force within as many of
/// the mean (the noise from `noise`'s densities at the samples' rate), and that mean within 5% of `gravity_mps2`;
/// otherwise the reason.
pub fn static_start(
    imu: &[crate::imu::ImuSample<f64>],
    noise: &crate::imu::ImuNoise<f64>,
    gravity_mps2: f64,
) -> Result<(ImuState<f64>, usize), String> {
    let t0 = imu.first().ok_or("no IMU samples")?.t_ns;
    let n = imu.partition_point(|s| duration_s::<f64>(t0, s.t_ns) <= STATIC_WINDOW_S);
    if n < 10 || duration_s::<f64>(t0, imu[n - 1].t_ns) < 0.8 * STATIC_WINDOW_S {
        return Err(format!("fewer than 10 IMU samples in the first {STATIC_WINDOW_S} s"));
    }
    let window = &imu[..n];
    let rate = (n - 1) as f64 / duration_s::<f64>(t0, window[n - 1].t_ns);
    let mean =
        |f: fn(&crate::imu::ImuSample<f64>) -> Vector3<f64>| window.iter().map(f).sum::<Vector3<f64>>() / n as f64;
    let (gyro, acc) = (mean(|s| s.gyr_body_rps), mean(|s| s.acc_body_mps2));
    let (gyro_sd, acc_sd) = (noise.gyro_noise_density * rate.sqrt(), noise.accel_noise_density * rate.sqrt());
    let worst = |f: fn(&crate::imu::ImuSample<f64>) -> Vector3<f64>, m: &Vector3<f64>| {
        window.iter().map(|s| (f(s) - m).amax()).fold(0.0, f64::max)
    };
    let (dg, da) = (worst(|s| s.gyr_body_rps, &gyro), worst(|s| s.acc_body_mps2, &acc));
    if dg > 5.0 * gyro_sd {
        return Err(format!("the gyro varies by {dg:.2e} rad/s, more than 5 sigma ({:.2e})", 5.0 * gyro_sd));
    }
    if da > 5.0 * acc_sd {
        return Err(format!("the accelerometer varies by {da:.2e} m/s², more than 5 sigma ({:.2e})", 5.0 * acc_sd));
    }
    if (acc.norm() - gravity_mps2).abs() > 0.05 * gravity_mps2 {
        return Err(format!("the mean specific force is {:.3} m/s², not gravity ({gravity_mps2})", acc.norm()));
    }
    // world_from_body · acc = |acc|·z, with the smallest turn (yaw left as the body's).
    let world_from_body = nalgebra::UnitQuaternion::rotation_between(&acc, &Vector3::z())
        .unwrap_or_else(|| nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f64::consts::PI));
    let state = ImuState {
        t_ns: window[n - 1].t_ns,
        world_from_body,
        pos_world_m: Vector3::zeros(),
        vel_world_mps: Vector3::zeros(),
        gyro_bias_rps: gyro,
        accel_bias_mps2: Vector3::zeros(),
    };
    Ok((state, n - 1))
}

/// The calibration estimates of `vio` and their standard deviations from its covariance.
fn frame_calibration<T: crate::Real + Into<f64>, const D: usize, const L: usize>(
    vio: &Vio<T, MAX_CLONES, D, MAX_TRACKS, L>,
) -> FrameCalibration {
    let filter = vio.filter();
    let layout = filter.layout();
    // (The calibration blocks are the same in the working covariance.)
    let cov = filter.working_covariance();
    let sd = |i: usize| -> f64 { Into::<f64>::into(cov[(i, i)]).sqrt() };
    let mut imu_from_cam_std = [f64::NAN; 6];
    for (k, range) in [layout.extrinsic_rotation.clone(), layout.extrinsic_translation.clone()].into_iter().enumerate()
    {
        for (j, i) in range.into_iter().flatten().enumerate() {
            imu_from_cam_std[3 * k + j] = sd(i);
        }
    }
    let mut camera_std = [f64::NAN; INTRINSIC_PARAMS];
    for (col, k) in layout.camera_columns(core::array::from_fn(|k| k)) {
        camera_std[k] = sd(col);
    }
    let mut imu_shape_std = [f64::NAN; IMU_SHAPE_DIM];
    for (k, i) in layout.imu_shape.clone().into_iter().flatten().enumerate() {
        imu_shape_std[k] = sd(i);
    }
    let shape = filter.imu_shape().copied().unwrap_or_else(ImuShape::identity);
    let p = filter.imu_covariance();
    let t = vio.imu_from_cam();
    FrameCalibration {
        imu_from_cam: Isometry3::from_parts(
            Translation3::from(t.translation.vector.map(Into::<f64>::into)),
            crate::cast_rotation(&t.rotation),
        ),
        time_offset_s: vio.time_offset_s().into(),
        imu_from_cam_std,
        time_offset_std_s: layout.time_offset.map_or(f64::NAN, sd),
        readout_time_s: filter.readout_time_s().into(),
        readout_time_std_s: layout.readout_time.map_or(f64::NAN, sd),
        camera: filter.camera().cast(),
        camera_std,
        imu_shape: shape.params().map(Into::into),
        imu_shape_std,
        imu_variance: core::array::from_fn(|i| p[(i, i)].into()),
    }
}
