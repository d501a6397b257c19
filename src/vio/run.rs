//! Running the MSCKF on a dataset folder (feature `std`): the front-end bookkeeping of feature tracks, the clone
//! window policy, timing, and the errors against the ground truth.
//!
//! Policy (Shelley 2014 Sec. 6.5.1, 6.6, in OpenVINS's order): at each image, propagate to `t_cam + t̂_d`; a frame
//! detected as a standstill ([`standstill`]) gets a zero-velocity update; the image's clone is added and its pixels
//! appended to their tracks. Once the window holds more than [`RunOptions::window`] clones, the tracks not seen in
//! this image (lost) and those that include the oldest clone (a track reaching the window length is forced) are
//! used in one stacked update if they have at least `min_track_length` observations, and dropped; then the oldest
//! clone is marginalised. No update runs before the window is full, or [`RunOptions::first_update_clones`] (the
//! tracks lost meanwhile wait for the first one). An update whose correction is large is relinearised
//! ([`RunOptions::iterated_update`]).
//!
//! The filter starts at the first ground-truth row with the true state and the standard deviations of
//! [`RunOptions::initial_std`] (as OpenVINS's simulation does), and errors are computed without alignment.

use std::collections::HashMap;
use std::fmt;
use std::time::Instant;

use nalgebra::{Isometry3, Translation3, Vector2, Vector3};

use super::files::{Dataset, Frame, GroundTruthRow, ImuNoise, ImuRow};
use crate::lie::so3;
use crate::msckf::filter::{IterationConfig, Msckf, MsckfConfig, MsckfError, TrackObservation, UpdateStats};
use crate::msckf::measurement::TriangulationConfig;
use crate::msckf::propagation::{ImuNoiseDensities, ImuReading, ImuState};

/// Most clones of the desktop filter: a window of up to 11, plus the newest image's clone during the update.
/// (The filter is built on the stack before it is boxed; a debug build's copies of a larger one overflow a test
/// thread's 2 MiB stack.)
pub const MAX_CLONES: usize = 12;
/// Its error-state capacity: 22 + 6·12.
pub const MAX_DIM: usize = 94;

/// Settings of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// Clones kept in the window between images (at most [`MAX_CLONES`] − 1): each image adds its clone, the
    /// update runs over the window and the new clone, and the oldest clone then leaves, as with OpenVINS's
    /// `max_clones`. Default 11.
    pub window: usize,
    /// Shortest track used in an update. Default 3.
    pub min_track_length: usize,
    /// Estimate the camera–IMU extrinsics. Default true.
    pub estimate_extrinsics: bool,
    /// Estimate the time offset. Default true.
    pub estimate_time_offset: bool,
    /// Initial standard deviations: orientation rad, position m, velocity m/s, gyro bias rad/s, accel bias m/s²,
    /// extrinsic rotation rad, extrinsic translation m, time offset s. Default OpenVINS's simulation values
    /// (0.017, 0.05, 0.01, 0.02, 0.02) and 0.005 rad, 0.005 m, 0.005 s.
    pub initial_std: [f64; 8],
    /// Draw the initial error from the initial covariance with this seed (for consistency tests: a filter
    /// started exactly at the truth with a non-zero covariance reports an unobservable error it never has).
    /// Default `None`: start at the true state, as OpenVINS's simulation does.
    pub initial_error_seed: Option<u64>,
    /// First-estimate Jacobians ([`MsckfConfig::first_estimate_jacobians`]). Default true.
    pub first_estimate_jacobians: bool,
    /// Iterated updates ([`IterationConfig`] defaults): an update whose correction is large (an entry above
    /// 0.03) is relinearised. Default true; it runs in the transients after a large initial error, where one
    /// linearisation can send the filter away, and almost never in steady state.
    pub iterated_update: bool,
    /// Zero-velocity updates at standstills ([`Msckf::zero_velocity_update`], detection in [`standstill`]).
    /// Default true.
    pub zero_velocity: bool,
    /// Clones needed before the first update (the tracks lost until then wait for it), `2..=window + 1`. Default
    /// `None`: the full window (`window + 1`), so that the first update spans the whole window's motion; on a slow
    /// start a few short low-parallax tracks against the initial covariance give weak, strongly nonlinear
    /// corrections (simulated `sim_udel_gore` seeds 8 and 11 diverged when updates ran from the third clone).
    /// OpenVINS starts at 5, which suits a filter started in motion with a large error (20 runs of V1_01 from
    /// 6 s with OpenVINS's deviations drawn: NEES 7.9 / 8.8 at 5 against 53 / 87 with the full window) but costs
    /// accuracy on a slow start (corridor, 20 seeds from the truth: 0.187 m / 0.44° against 0.166 m / 0.35°).
    pub first_update_clones: Option<usize>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            window: 11,
            min_track_length: 3,
            estimate_extrinsics: true,
            estimate_time_offset: true,
            initial_std: [0.017, 0.05, 0.01, 0.02, 0.02, 0.005, 0.005, 0.005],
            initial_error_seed: None,
            first_estimate_jacobians: true,
            iterated_update: true,
            zero_velocity: true,
            first_update_clones: None,
        }
    }
}

/// Why a run stopped.
#[derive(Debug)]
pub enum RunError {
    /// The folder has no ground truth (needed for the initial state and the errors).
    NoGroundTruth,
    /// The data do not overlap in time.
    NoOverlap,
    /// A setting is out of range.
    Options(String),
    /// The filter refused an input.
    Filter(MsckfError),
}

impl fmt::Display for RunError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunError::NoGroundTruth => f.write_str("the folder has no groundtruth.csv (the run starts from it)"),
            RunError::NoOverlap => f.write_str("no camera frame lies within the IMU and ground-truth span"),
            RunError::Options(m) => write!(f, "options: {m}"),
            RunError::Filter(e) => write!(f, "filter: {e}"),
        }
    }
}

impl std::error::Error for RunError {}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// The estimate at each processed camera frame (IMU-clock time `t_cam + t̂_d`).
    pub estimates: Vec<GroundTruthRow>,
    /// Root mean square of the position error, m (no alignment).
    pub position_rmse_m: f64,
    /// Root mean square of the orientation error angle, degrees.
    pub orientation_rmse_deg: f64,
    /// Average NEES of the orientation error (3 dof).
    pub nees_orientation: f64,
    /// Average NEES of the position error (3 dof).
    pub nees_position: f64,
    /// Median and 99th percentile of the time per camera frame (augmentation, updates, marginalisation), ms.
    pub update_ms_median: f64,
    /// 99th percentile, ms.
    pub update_ms_p99: f64,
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

/// The ground truth at `t` (linear, slerp), from rows sorted by time.
pub fn groundtruth_at(rows: &[GroundTruthRow], t: f64) -> Option<GroundTruthRow> {
    if rows.is_empty() || t < rows[0].t_s || t > rows[rows.len() - 1].t_s {
        return None;
    }
    let k = rows.partition_point(|r| r.t_s <= t).clamp(1, rows.len() - 1);
    let (a, b) = (&rows[k - 1], &rows[k]);
    let s = if b.t_s > a.t_s { (t - a.t_s) / (b.t_s - a.t_s) } else { 0.0 };
    let lerp = |x: &Vector3<f64>, y: &Vector3<f64>| x + (y - x) * s;
    Some(GroundTruthRow {
        t_s: t,
        world_from_body: Isometry3::from_parts(
            Translation3::from(lerp(&a.world_from_body.translation.vector, &b.world_from_body.translation.vector)),
            a.world_from_body.rotation.slerp(&b.world_from_body.rotation, s),
        ),
        vel_world_mps: lerp(&a.vel_world_mps, &b.vel_world_mps),
        gyro_bias_rps: lerp(&a.gyro_bias_rps, &b.gyro_bias_rps),
        accel_bias_mps2: lerp(&a.accel_bias_mps2, &b.accel_bias_mps2),
    })
}

/// The standstill detector's image threshold, in pixel-noise standard deviations: the median displacement of the
/// features seen in two consecutive frames of a still camera is 1.67σ (a Rayleigh median with σ√2 per axis).
pub const STANDSTILL_DISPARITY_SIGMAS: f64 = 2.5;
/// The detector's IMU threshold: each axis's sample standard deviation between the frames, in per-sample
/// white-noise deviations (`density·√rate`).
pub const STANDSTILL_IMU_SIGMAS: f64 = 2.0;
/// The standard deviation of the zero-velocity measurement, m/s (the residual motion of a standstill).
pub const STANDSTILL_VELOCITY_STD_MPS: f64 = 0.005;
/// The residual angular rate of a standstill, rad/s (0.3°/s): the zero-rate measurement of the gyro bias has
/// this standard deviation besides the white noise of the mean reading.
pub const STANDSTILL_RATE_STD_RPS: f64 = 0.005;

/// Whether the camera stood still between `previous` (pixels by feature id) and `frame`, with the IMU rows
/// `imu` between the two frames: (1) the median displacement of the features in both frames is below
/// [`STANDSTILL_DISPARITY_SIGMAS`]·σ_px (at least 10 such features), and (2) every gyro and accelerometer axis
/// varies by no more than [`STANDSTILL_IMU_SIGMAS`] times its white noise (at least 4 rows). A camera that
/// moves, turns or vibrates fails one of the two; slow smooth motion can pass both, and then the filter's χ²
/// gate on `v = 0` decides. Returns the mean gyro reading when it stood still.
pub fn standstill(
    previous: &HashMap<u64, Vector2<f64>>,
    frame: &Frame,
    imu: &[ImuRow],
    pixel_noise_px: f64,
    noise: &ImuNoise,
) -> Option<Vector3<f64>> {
    let mut shifts: Vec<f64> =
        frame.observations.iter().filter_map(|o| previous.get(&o.feature_id).map(|p| (o.uv_px - p).norm())).collect();
    if shifts.len() < 10 || imu.len() < 4 {
        return None;
    }
    let mid = shifts.len() / 2;
    let (_, median, _) = shifts.select_nth_unstable_by(mid, f64::total_cmp);
    if median.is_nan() || *median >= STANDSTILL_DISPARITY_SIGMAS * pixel_noise_px {
        return None;
    }
    let span = imu[imu.len() - 1].t_s - imu[0].t_s;
    if span.is_nan() || span <= 0.0 {
        return None;
    }
    let rate = (imu.len() - 1) as f64 / span;
    let n = imu.len() as f64;
    // Mean and per-axis sample standard deviation of one sensor's readings.
    let stats = |f: fn(&ImuRow) -> Vector3<f64>| {
        let mean = imu.iter().map(f).sum::<Vector3<f64>>() / n;
        let var = imu.iter().map(|r| (f(r) - mean).map(|x| x * x)).sum::<Vector3<f64>>() / (n - 1.0);
        (mean, var.map(f64::sqrt))
    };
    // (A non-finite reading makes its deviation NaN, which is not quiet.)
    let quiet =
        |std: Vector3<f64>, density: f64| std.iter().all(|x| *x <= STANDSTILL_IMU_SIGMAS * density * rate.sqrt());
    let (gyr_mean, gyr_std) = stats(|r| r.gyr_rps);
    let (_, acc_std) = stats(|r| r.acc_mps2);
    (quiet(gyr_std, noise.gyro_noise_density) && quiet(acc_std, noise.accel_noise_density)).then_some(gyr_mean)
}

/// Runs the MSCKF on a dataset (module documentation).
pub fn run(dataset: &Dataset, options: &RunOptions) -> Result<RunResult, RunError> {
    let gt = dataset.groundtruth.as_ref().ok_or(RunError::NoGroundTruth)?;
    if options.window < 2 || options.window >= MAX_CLONES {
        return Err(RunError::Options(format!("window must be 2..={}", MAX_CLONES - 1)));
    }
    let first_update = options.first_update_clones.unwrap_or(options.window + 1);
    if !(2..=options.window + 1).contains(&first_update) {
        return Err(RunError::Options(format!("first_update_clones must be 2..={}", options.window + 1)));
    }
    if options.min_track_length < 2 {
        return Err(RunError::Options("min_track_length must be at least 2".into()));
    }
    let cam = &dataset.camera;
    let imu = &dataset.imu;
    let t0 = gt[0].t_s.max(imu[0].t_s);
    let mut k = imu.partition_point(|r| r.t_s < t0);
    if k >= imu.len() {
        return Err(RunError::NoOverlap);
    }
    let first = groundtruth_at(gt, imu[k].t_s).ok_or(RunError::NoOverlap)?;
    let reading = |i: usize| ImuReading { t_s: imu[i].t_s, gyr_rps: imu[i].gyr_rps, acc_mps2: imu[i].acc_mps2 };
    let config = MsckfConfig {
        imu_noise: ImuNoiseDensities {
            gyro: cam.imu.gyro_noise_density,
            accel: cam.imu.accel_noise_density,
            gyro_walk: cam.imu.gyro_random_walk,
            accel_walk: cam.imu.accel_random_walk,
        },
        gravity_mps2: cam.imu.gravity_mps2,
        pixel_noise_px: cam.pixel_noise_px,
        estimate_extrinsics: options.estimate_extrinsics,
        estimate_time_offset: options.estimate_time_offset,
        chi2_gate: true,
        triangulation: TriangulationConfig::default(),
        first_estimate_jacobians: options.first_estimate_jacobians,
    };
    let mut initial = ImuState {
        t_s: imu[k].t_s,
        world_from_body: first.world_from_body.rotation,
        pos_world_m: first.world_from_body.translation.vector,
        vel_world_mps: first.vel_world_mps,
        gyro_bias_rps: first.gyro_bias_rps,
        accel_bias_mps2: first.accel_bias_mps2,
    };
    if let Some(seed) = options.initial_error_seed {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut dx = nalgebra::SMatrix::<f64, 15, 1>::zeros();
        for i in 0..15 {
            let n: f64 = StandardNormal.sample(&mut rng);
            dx[i] = n * options.initial_std[i / 3];
        }
        crate::msckf::propagation::correct(&mut initial, &dx);
    }
    let mut filter: Box<Msckf<f64, MAX_CLONES, MAX_DIM>> = Box::new(
        Msckf::new(config, cam.camera, cam.imu_from_cam, cam.time_offset_s, initial, reading(k), options.initial_std)
            .map_err(RunError::Filter)?,
    );
    let iteration = IterationConfig {
        max_iterations: if options.iterated_update { IterationConfig::<f64>::default().max_iterations } else { 1 },
        ..IterationConfig::default()
    };
    let mut tracks: HashMap<u64, Vec<TrackObservation<f64>>> = HashMap::new();
    let mut rows_buf = vec![0.0; 2 * MAX_CLONES * (MAX_DIM + 3)];
    let mut res_buf = vec![0.0; 2 * MAX_CLONES];
    let mut stats = UpdateStats::default();
    let mut estimates = Vec::new();
    let mut times_ms = Vec::new();
    let (mut sq_p, mut sq_r, mut nees_r, mut nees_p) = (0.0, 0.0, 0.0, 0.0);
    let mut previous_pixels: HashMap<u64, Vector2<f64>> = HashMap::new();
    let mut zupts = 0usize;
    let mut relinearised = 0usize;
    for (frame_index, frame) in dataset.frames.iter().enumerate() {
        let t_img = frame.t_cam_s + filter.time_offset_s();
        if t_img <= filter.imu_state().t_s {
            continue;
        }
        let k_before = k;
        // Propagate through the readings before t_img, then to t_img by interpolation.
        while k + 1 < imu.len() && imu[k + 1].t_s <= t_img {
            k += 1;
            filter.propagate(&reading(k)).map_err(RunError::Filter)?;
        }
        if k + 1 >= imu.len() {
            break;
        }
        if t_img > filter.imu_state().t_s {
            let r = reading(k).interpolate(&reading(k + 1), t_img);
            filter.propagate(&r).map_err(RunError::Filter)?;
        }
        let started = Instant::now();
        if options.zero_velocity {
            let between = &imu[k_before..=k + 1];
            if let Some(gyr) = standstill(&previous_pixels, frame, between, cam.pixel_noise_px, &cam.imu) {
                // The mean gyro reading over the interval measures the bias (σ_g/√T and the residual rate).
                let span = between[between.len() - 1].t_s - between[0].t_s;
                let sigma_bias = (cam.imu.gyro_noise_density.powi(2) / span + STANDSTILL_RATE_STD_RPS.powi(2)).sqrt();
                match filter.zero_velocity_update(STANDSTILL_VELOCITY_STD_MPS, Some((gyr, sigma_bias))) {
                    Ok(true) => zupts += 1,
                    Ok(false) | Err(MsckfError::Numerical) => {}
                    Err(e) => return Err(RunError::Filter(e)),
                }
            }
            previous_pixels.clear();
            previous_pixels.extend(frame.observations.iter().map(|o| (o.feature_id, o.uv_px)));
        }
        let mut update = |filter: &mut Msckf<f64, MAX_CLONES, MAX_DIM>,
                          chosen: &[Vec<TrackObservation<f64>>],
                          stats: &mut UpdateStats,
                          relinearised: &mut usize|
         -> Result<(), RunError> {
            if chosen.is_empty() {
                return Ok(());
            }
            filter.begin_update();
            let mut accepted = Vec::with_capacity(chosen.len());
            for t in chosen {
                accepted.push(filter.add_track(t, stats, &mut rows_buf, &mut res_buf).map_err(RunError::Filter)?);
            }
            loop {
                match filter.finish_iteration(&iteration) {
                    Ok(true) | Err(MsckfError::Numerical) => return Ok(()),
                    Ok(false) => {
                        if filter.update_pass() == 1 {
                            *relinearised += 1;
                        }
                        // Relinearise the tracks of the first pass at the new estimate.
                        filter.begin_update();
                        let mut pass_stats = UpdateStats::default();
                        for (t, _) in chosen.iter().zip(&accepted).filter(|(_, used)| **used) {
                            filter
                                .add_track(t, &mut pass_stats, &mut rows_buf, &mut res_buf)
                                .map_err(RunError::Filter)?;
                        }
                    }
                    Err(e) => return Err(RunError::Filter(e)),
                }
            }
        };
        // The image's clone first, then one stacked update per frame, then the oldest clone out (as OpenVINS
        // orders it, so that a window of 11 clones updates over 12 poses and a track's newest pixel is used).
        let clone_id = frame_index as u64;
        filter.augment(clone_id).map_err(RunError::Filter)?;
        for o in &frame.observations {
            tracks
                .entry(o.feature_id)
                .or_default()
                .push(TrackObservation { clone_id, uv_px: Vector2::new(o.uv_px.x, o.uv_px.y) });
        }
        // No update before `first_update` clones ([`RunOptions::first_update_clones`]); the tracks lost meanwhile
        // wait for it.
        let full = filter.clone_count() > options.window;
        if full || filter.clone_count() >= first_update {
            // The tracks lost in this image, and those that include the oldest clone, which is marginalised next.
            let oldest = filter.clones().next().map(|c| c.id);
            let mut used: Vec<u64> = tracks
                .iter()
                .filter(|(_, obs)| {
                    let lost = obs.last().map(|o| o.clone_id) != Some(clone_id);
                    lost || obs.first().map(|o| o.clone_id) == oldest
                })
                .map(|(id, _)| *id)
                .collect();
            // In id order, so that a run does not depend on the hash map's.
            used.sort_unstable();
            let chosen: Vec<_> = used
                .iter()
                .filter_map(|id| tracks.remove(id))
                .filter(|obs| obs.len() >= options.min_track_length)
                .collect();
            update(&mut filter, &chosen, &mut stats, &mut relinearised)?;
            if full {
                filter.marginalize_oldest();
            }
        }
        times_ms.push(started.elapsed().as_secs_f64() * 1e3);
        // Record and score.
        let s = filter.imu_state();
        let est = GroundTruthRow {
            t_s: s.t_s,
            world_from_body: Isometry3::from_parts(Translation3::from(s.pos_world_m), s.world_from_body),
            vel_world_mps: s.vel_world_mps,
            gyro_bias_rps: s.gyro_bias_rps,
            accel_bias_mps2: s.accel_bias_mps2,
        };
        if let Some(truth) = groundtruth_at(gt, s.t_s) {
            let e_p = truth.world_from_body.translation.vector - s.pos_world_m;
            let e_r = so3::log(&(truth.world_from_body.rotation * s.world_from_body.inverse()));
            sq_p += e_p.norm_squared();
            sq_r += e_r.norm_squared();
            let p = filter.imu_covariance();
            let p_r = p.fixed_view::<3, 3>(0, 0).into_owned();
            let p_p = p.fixed_view::<3, 3>(3, 3).into_owned();
            nees_r += p_r.try_inverse().map_or(f64::NAN, |i| (e_r.transpose() * i * e_r)[0]);
            nees_p += p_p.try_inverse().map_or(f64::NAN, |i| (e_p.transpose() * i * e_p)[0]);
        }
        estimates.push(est);
    }
    let n = estimates.len();
    if n == 0 {
        return Err(RunError::NoOverlap);
    }
    let mut sorted = times_ms.clone();
    sorted.sort_by(f64::total_cmp);
    let pick = |q: f64| sorted[((sorted.len() as f64 - 1.0) * q).round() as usize];
    Ok(RunResult {
        position_rmse_m: (sq_p / n as f64).sqrt(),
        orientation_rmse_deg: (sq_r / n as f64).sqrt().to_degrees(),
        nees_orientation: nees_r / n as f64,
        nees_position: nees_p / n as f64,
        update_ms_median: pick(0.5),
        update_ms_p99: pick(0.99),
        frames: n,
        stats,
        time_offset_s: filter.time_offset_s(),
        imu_from_cam: *filter.imu_from_cam(),
        final_imu_covariance: filter.imu_covariance(),
        zero_velocity_updates: zupts,
        iterated_updates: relinearised,
        estimates,
    })
}
