//! The `liefuse` command-line tool (feature `mcap`): replay MCAP logs through the attitude filter.
//!
//! ```text
//! liefuse replay IN.mcap… -o OUT.mcap|OUTDIR [--jobs N] [--table T.csv] [--no-mag] [--plot PLOT.png] [--imu-topic T] [--mag-topic T] [--strict]
//!     [--config FILE.yaml|FILE.json] [filter options]
//! liefuse info IN.mcap
//! liefuse sim-vio --trajectory FILE --seed N --out DIR [--features 100] [--pixel-noise 1] [--camera-rate 10] [--render [--exposure S] [--image-noise 2]]
//! liefuse vio DIR [--no-images] [--tracks-out FEATURES.csv] [--plot PLOT.png] [--out RESULT.json] [estimator options]
//! ```
//!
//! Exit codes: 0 success (messages it could not use skipped and counted); 1 the replay stopped on damaged or invalid
//! input (a damaged file, or with `--strict` the first unusable message) (the output holds every estimate made
//! before it); 2 the command could not start (bad arguments, files that cannot be opened).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use liefuse::attitude::AttitudeConfig;
use liefuse::replay::{self, ReplayOptions, Summary};

#[path = "liefuse_cli/calib.rs"]
mod calib;
#[path = "liefuse_cli/fleet.rs"]
mod fleet;
#[path = "liefuse_cli/vio_images.rs"]
mod vio_images;

#[derive(Parser)]
#[command(
    name = "liefuse",
    version,
    about = "Attitude estimation on Lie groups: replay IMU logs (MCAP) through the filter"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Replay an MCAP log through the attitude filter and write the estimates to an MCAP file.
    Replay {
        /// The input MCAP files (ROS 2 sensor_msgs/msg/Imu and MagneticField, CDR or JSON).
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// The output MCAP file (/liefuse/pose and /liefuse/gyro_bias); with several inputs, or when it is an
        /// existing folder, the folder that receives `STEM.liefuse.mcap` for each input `STEM.mcap`.
        #[arg(short, long)]
        output: PathBuf,
        /// Logs replayed at once, each on a thread of its own (several inputs).
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// With several inputs: also write the summary table as CSV here.
        #[arg(long)]
        table: Option<PathBuf>,
        /// Run the 6D filter (ignore the magnetometer).
        #[arg(long)]
        no_mag: bool,
        /// Draw orientation (roll, pitch, yaw) and gyro bias over time into this PNG file.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// The IMU topic (default: found by schema).
        #[arg(long)]
        imu_topic: Option<String>,
        /// The magnetometer topic (default: found by schema).
        #[arg(long)]
        mag_topic: Option<String>,
        /// Stop at the first message that cannot be used (default: skip it, count it and go on).
        #[arg(long)]
        strict: bool,
        /// The largest MCAP record read, MiB (the bound on memory; a larger record is an error).
        #[arg(long, default_value_t = 64)]
        max_record_mib: usize,
        #[command(flatten)]
        filter: FilterOptions,
    },
    /// List the channels of an MCAP file and what the replay would use.
    Info {
        /// The MCAP file.
        input: PathBuf,
    },
    /// Run the MSCKF on a dataset folder and write estimate.csv (one row per camera frame) into it; print the
    /// errors against its ground truth (without one, the run starts at rest: the recording must begin still). With images (DIR/mav0 in the EuRoC / ASL layout: cam0 PNGs, imu0,
    /// sensor.yaml, state_groundtruth_estimate0) the front end tracks them first; otherwise the feature files
    /// (imu.csv, features.csv, camera.yaml, groundtruth.csv).
    Vio {
        /// The dataset folder (with --mcap: the folder that receives STEM.estimate.csv and STEM.liefuse.mcap,
        /// by default the log's).
        dir: Option<PathBuf>,
        /// A ROS 2 MCAP log instead of a folder: sensor_msgs/msg/Image (mono8, mono16, rgb8, bgr8, rgba8, bgra8)
        /// or CompressedImage (PNG or JPEG), CameraInfo, Imu, and the camera's pose in the IMU frame on /tf_static.
        /// Writes the poses as geometry_msgs/msg/PoseStamped on /liefuse/pose. The run starts at rest.
        #[arg(long)]
        mcap: Option<PathBuf>,
        /// With --mcap: the image topic (default: the first Image or CompressedImage topic).
        #[arg(long)]
        image_topic: Option<String>,
        /// With --mcap: the CameraInfo topic (default: the one beside the image topic).
        #[arg(long)]
        camera_info_topic: Option<String>,
        /// With --mcap: the IMU topic (default: the first Imu topic).
        #[arg(long)]
        imu_topic: Option<String>,
        /// With --mcap: a EuRoC cam0/sensor.yaml replacing CameraInfo and /tf_static.
        #[arg(long)]
        camera_yaml: Option<PathBuf>,
        /// With --mcap: a EuRoC imu0/sensor.yaml with the IMU noise densities (default: EuRoC MAV's ADIS16448).
        #[arg(long)]
        imu_yaml: Option<PathBuf>,
        /// Use the feature files even when DIR/mav0 holds images.
        #[arg(long)]
        no_images: bool,
        /// Write the front end's tracks here as features.csv (with images).
        #[arg(long)]
        tracks_out: Option<PathBuf>,
        /// Draw the trajectory against the ground truth (top view, and the errors over time) as PNG.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Also write the figures as JSON here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Clones in the window (default 11).
        #[arg(long)]
        window: Option<usize>,
        /// Do not estimate the camera-IMU extrinsics and time offset.
        #[arg(long)]
        no_calibration: bool,
        /// Linearise at the current estimates instead of the first estimates.
        #[arg(long)]
        no_fej: bool,
        /// Keep the global translation's variance in the working covariance (f32 loses precision in long runs).
        #[arg(long)]
        no_translation_gauge: bool,
        /// The covariance update as `P − K S Kᵀ` instead of the Joseph form (faster with landmarks).
        #[arg(long)]
        no_joseph: bool,
        /// One linearisation per update, even when its correction is large (no iterated update).
        #[arg(long)]
        no_iterate: bool,
        /// Do not detect standstills (no zero-velocity updates).
        #[arg(long)]
        no_zupt: bool,
        /// Clones needed before the first update (default: the full window; OpenVINS uses 5, better for a
        /// start in motion with a poor initial state, worse on a slow start).
        #[arg(long)]
        first_update_clones: Option<usize>,
        /// Tracks used in one update at most (the rest wait for the next image); bounds the slowest frames.
        #[arg(long)]
        max_tracks_per_update: Option<usize>,
        /// Keep up to this many features in the state as landmarks (hybrid MSCKF-SLAM; default 0, the pure
        /// MSCKF; at most 64).
        #[arg(long)]
        landmarks: Option<usize>,
        /// Landmark pixels used in one update at most, the oldest landmarks first (default: all).
        #[arg(long)]
        max_landmark_updates: Option<usize>,
        /// Hold the landmarks in anchored inverse depth instead of global XYZ.
        #[arg(long)]
        inverse_depth: bool,
        /// Run the estimator in f32, as on a microcontroller (same capacities).
        #[arg(long)]
        f32: bool,
        /// How to find the initial state: `auto` (default: the ground truth when there is one, else at rest when
        /// the data begin still, else in motion), `truth`, `rest`, or `motion` (from the first second of images
        /// and IMU that makes gravity and velocity observable). Errors are aligned in heading and origin unless
        /// the run starts from the truth.
        #[arg(long)]
        start: Option<String>,
        /// Leave out the first this many seconds of the data (to start where the sensor is in motion).
        #[arg(long)]
        skip: Option<f64>,
        /// Settings from a file (YAML, or JSON for a `.json` name) with the fields of `liefuse::vio::run::RunOptions`
        /// (missing fields take their defaults, unknown ones are an error); the flags above override it.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Calibrate a camera against an IMU from a recording over a planar target (the folder format of
    /// ../shared/data/euroc-imu-april: imu.csv, corners_cam0.csv, camera_cam0.yaml): rotation, lever arm and time
    /// offset with their 99% intervals.
    CalibCamImu {
        /// The recording's folder.
        dir: PathBuf,
        /// Write the result as JSON here (imu_from_cam as a row-major 4×4, p_imu = T·p_cam).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Images between the three of a second difference for the lever arm (default 4).
        #[arg(long)]
        stride: Option<usize>,
        /// Prior standard deviation of the accelerometer bias, m/s² (default 0.1).
        #[arg(long)]
        accel_bias_prior: Option<f64>,
        /// `gray-box` (default): the closed forms refined by [Hol08] Algorithm 6.2 through the EKF;
        /// `closed-form`: the closed forms alone.
        #[arg(long, default_value = "gray-box")]
        method: String,
        /// Write the validation report (histogram and autocorrelation of the held-out innovations) as PNG.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Factor on the IMU noise densities of imu.yaml (default: chosen by the held-out likelihood).
        #[arg(long)]
        noise_scale: Option<f64>,
        /// Fraction of the images held out for validation (default 0.2).
        #[arg(long)]
        validation_fraction: Option<f64>,
        /// Keep the time offset at the closed form's value in the gray-box refinement.
        #[arg(long)]
        fixed_time_offset: bool,
    },
    /// Simulate a visual-inertial dataset on a trajectory file: imu.csv, features.csv, camera.yaml and
    /// groundtruth.csv (IMU 400 Hz, camera 10 Hz, EuRoC cam0 and ADIS16448 noise, 100 features per frame).
    SimVio {
        /// Trajectory: `t px py pz qx qy qz qw` lines (as in ../shared/data/trajectories).
        #[arg(long)]
        trajectory: PathBuf,
        /// Seed of the random streams (IMU noise, pixel noise, landmarks).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output folder (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Features per frame.
        #[arg(long, default_value_t = 100)]
        features: usize,
        /// Pixel noise standard deviation, px.
        #[arg(long, default_value_t = 1.0)]
        pixel_noise: f64,
        /// Camera rate, Hz.
        #[arg(long, default_value_t = 10.0)]
        camera_rate: f64,
        /// Also render the images: a textured room around the trajectory (the landmarks of features.csv on its
        /// walls), written in the EuRoC / ASL layout under OUT/mav0 (which `liefuse vio OUT` then tracks).
        #[arg(long)]
        render: bool,
        /// With --render: exposure time, s, over which the motion blurs (0: none).
        #[arg(long, default_value_t = 0.0)]
        exposure: f64,
        /// With --render: sensor noise, grey levels (standard deviation).
        #[arg(long, default_value_t = 2.0)]
        image_noise: f64,
        /// With --render: also write the images and the IMU as a ROS 2 log, OUT/images.mcap (Image, CameraInfo,
        /// Imu, /tf_static), which `liefuse vio --mcap` reads.
        #[arg(long)]
        mcap: bool,
        /// Make the sensors differ from the nominal values that camera.yaml states, as in Shelley 2014's calibration
        /// experiment (Table 8.4: truth = nominal + N(0, σ₀²), drawn from the seed): `imu` (gyro and accelerometer
        /// scale and misalignment, gyro g-sensitivity), `camera` (focal lengths, principal point, distortion), or
        /// `all`. The true values go to OUT/calibration_truth.json.
        #[arg(long)]
        calibration_error: Option<String>,
    },
}

/// Filter options (defaults: `AttitudeConfig::default()`, or the `--config` file; units as in its documentation).
#[derive(Args)]
struct FilterOptions {
    /// The attitude configuration as YAML (.yaml, .yml) or JSON (.json): AttitudeConfig's fields, each left out
    /// keeping its default. The options below override it.
    #[arg(long, conflicts_with = "thesis")]
    config: Option<PathBuf>,
    /// Gyroscope noise density, rad/s/√Hz.
    #[arg(long)]
    gyro_noise_density: Option<f64>,
    /// Gyroscope bias random walk, rad/s²/√Hz.
    #[arg(long)]
    gyro_bias_random_walk: Option<f64>,
    /// Accelerometer direction noise density, rad·√s.
    #[arg(long)]
    acc_direction_noise_density: Option<f64>,
    /// Magnetometer direction noise density, rad·√s.
    #[arg(long)]
    mag_direction_noise_density: Option<f64>,
    /// Rate of the filter's updates, Hz (0: every sample).
    #[arg(long)]
    update_rate_hz: Option<f64>,
    /// Use the thesis's filter (Kang 2018) instead of the robust default.
    #[arg(long)]
    thesis: bool,
}

impl FilterOptions {
    fn config(&self) -> Result<AttitudeConfig<f64>, replay::ReplayError> {
        let mut c = match &self.config {
            Some(path) => replay::load_config(path)?,
            None if self.thesis => AttitudeConfig::thesis(),
            None => AttitudeConfig::default(),
        };
        if let Some(v) = self.gyro_noise_density {
            c.gyro_noise_density = v;
        }
        if let Some(v) = self.gyro_bias_random_walk {
            c.gyro_bias_random_walk = v;
        }
        if let Some(v) = self.acc_direction_noise_density {
            c.acc_direction_noise_density = v;
        }
        if let Some(v) = self.mag_direction_noise_density {
            c.mag_direction_noise_density = v;
        }
        if let Some(v) = self.update_rate_hz {
            c.update_rate_hz = (v > 0.0).then_some(v);
        }
        Ok(c)
    }
}

fn print_summary(s: &Summary) {
    println!(
        "read {} messages: {} IMU on {}, {} magnetometer on {} ({} paired)",
        s.messages_read,
        s.imu_messages,
        s.imu_topic.as_deref().unwrap_or("-"),
        s.mag_messages,
        s.mag_topic.as_deref().unwrap_or("-"),
        s.mag_used
    );
    println!("timestamps: {} from header stamps, {} from log times", s.header_stamps, s.log_times);
    if let Some((a, b)) = s.span_ns {
        println!("duration: {:.3} s of data", (b - a) as f64 * 1e-9);
    }
    for (name, uses) in [("accelerometer", &s.acc_use), ("magnetometer", &s.mag_use)] {
        if !uses.is_empty() {
            let parts: Vec<String> = uses.iter().map(|(k, v)| format!("{v} {k}")).collect();
            println!("{name}: {}", parts.join(", "));
        }
    }
    if !s.skipped.is_empty() {
        let parts: Vec<String> = s.skipped.iter().map(|(k, v)| format!("{v} {k}")).collect();
        println!("skipped {} messages: {}", s.skipped_total(), parts.join(", "));
        for e in &s.skip_examples {
            println!("  e.g. {e}");
        }
    }
    if s.reinitialised > 0 {
        println!("the filter was initialised again {} times (a gap or a clock jump)", s.reinitialised);
    }
    if s.filter_resets > 0 || s.gyro_clipped > 0 {
        println!(
            "faults: {} samples with a clipped gyro axis, {} orientation resets on inconsistent innovations",
            s.gyro_clipped, s.filter_resets
        );
    }
    println!("wrote {} estimates; {:.3} s, {:.0} messages/s", s.estimates_written, s.elapsed_s, s.rate_per_s());
}

/// Writes a result JSON (one line): exit code 0, or 2 when the file cannot be written.
pub(crate) fn write_json(out: &std::path::Path, json: &serde_json::Value) -> ExitCode {
    match std::fs::write(out, json.to_string() + "\n") {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}: {e}", out.display());
            ExitCode::from(2)
        }
    }
}

/// Reads `liefuse vio --config FILE`: JSON for a `.json` name, YAML otherwise.
fn read_run_options(path: &std::path::Path) -> Result<liefuse::vio::run::RunOptions, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let parsed = if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json")) {
        serde_json::from_str(&text).map_err(|e| e.to_string())
    } else {
        serde_saphyr::from_str(&text).map_err(|e| e.to_string())
    };
    parsed.map_err(|e| format!("{}: {e}", path.display()))
}

/// `liefuse vio`: exit code 0; 1 when the run stopped on the data; 2 when the folder cannot be read.
/// Where `liefuse vio` reads and what it writes besides estimate.csv.
struct VioInputs<'a> {
    dir: &'a std::path::Path,
    /// A ROS 2 log and what to read from it, instead of the folder's files.
    log: Option<(&'a std::path::Path, liefuse::vio::ros2::LogOptions)>,
    no_images: bool,
    tracks_out: Option<&'a std::path::Path>,
    plot: Option<&'a std::path::Path>,
    out: Option<&'a std::path::Path>,
}

fn vio(inputs: &VioInputs<'_>, options: &liefuse::vio::run::RunOptions) -> ExitCode {
    use liefuse::vio::{files, run};
    let (dir, out) = (inputs.dir, inputs.out);
    let mav0 = dir.join("mav0");
    let read = if let Some((log, log_options)) = &inputs.log {
        vio_images::dataset_from_log(log, log_options, inputs.tracks_out).map(|(d, s)| (d, Some(s)))
    } else if mav0.is_dir() && !inputs.no_images {
        vio_images::dataset_from_images(&mav0, inputs.tracks_out).map(|(d, s)| (d, Some(s)))
    } else {
        files::Dataset::read(dir).map(|d| (d, None)).map_err(|e| e.to_string())
    };
    let (dataset, frontend) = match read {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(f) = &frontend {
        println!(
            "front end: {} of {} images tracked ({} left out), {:.1} tracks per image, {:.3} ms median {:.3} ms mean per image (decoding {:.3} ms more)",
            f.tracked,
            f.images,
            f.skipped.len(),
            f.tracks_mean,
            f.track_ms_median,
            f.track_ms_mean,
            f.decode_ms_mean
        );
    }
    let result = match run::run(&dataset, options) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let s = &result.stats;
    match &result.motion_start {
        Some(m) => println!(
            "started in motion at {:.3} s: {} images, {} features, {:.2} px RMS; gravity σ {:.3} deg, velocity σ {:.4} m/s, gyro bias σ {:.4} rad/s",
            m.imu.t_ns as f64 * 1e-9,
            m.images,
            m.features,
            m.rms_px,
            m.tilt_std_rad.to_degrees(),
            m.velocity_std_mps,
            m.gyro_bias_std_rps
        ),
        None => println!("started {}", if result.start == run::StartMode::Truth { "from the ground truth" } else { "at rest" }),
    }
    if dataset.groundtruth.is_none() {
        println!("{} frames (no ground truth: no errors computed)", result.frames);
    } else if result.start != run::StartMode::Truth {
        println!(
            "{} frames: position RMSE {:.4} m, orientation RMSE {:.3} deg (aligned in heading and origin)",
            result.frames, result.position_rmse_m, result.orientation_rmse_deg
        );
    } else {
        println!(
            "{} frames: position RMSE {:.4} m, orientation RMSE {:.3} deg, NEES orientation {:.2}, position {:.2}",
            result.frames,
            result.position_rmse_m,
            result.orientation_rmse_deg,
            result.nees_orientation,
            result.nees_position
        );
    }
    println!(
        "update per frame: median {:.3} ms, mean {:.3} ms, p99 {:.3} ms, max {:.3} ms; tracks {} used {} not triangulated {} rejected {}",
        result.update_ms_median,
        result.update_ms_mean,
        result.update_ms_p99,
        result.update_ms_max,
        s.tracks,
        s.used,
        s.not_triangulated,
        s.rejected
    );
    println!(
        "time offset {:.6} s; zero-velocity updates {}; relinearised updates {}",
        result.time_offset_s, result.zero_velocity_updates, result.iterated_updates
    );
    if options.landmarks > 0 {
        let sum = |f: fn(&liefuse::msckf::vio::LandmarkReport) -> usize| {
            result.reports.iter().map(|r| f(&r.landmarks)).sum::<usize>()
        };
        println!(
            "landmarks ({:?}): made {}, pixels used {} refused {}, dropped {} lost {} re-anchored {}",
            options.landmark_parametrization,
            sum(|l| l.initialized),
            sum(|l| l.updated),
            sum(|l| l.rejected),
            sum(|l| l.dropped),
            sum(|l| l.lost),
            sum(|l| l.reanchored)
        );
    }
    if let Some(f) = &frontend {
        println!(
            "whole pipeline per image (front end + estimator, decoding excluded): {:.3} ms mean",
            f.track_ms_mean + result.update_ms_mean
        );
    }
    let stem = inputs.log.as_ref().and_then(|(log, _)| log.file_stem()).map(|s| s.to_string_lossy().into_owned());
    let est = dir.join(stem.as_ref().map_or_else(|| "estimate.csv".to_owned(), |s| format!("{s}.estimate.csv")));
    if let Err(e) = files::write_estimates(&est, &result.estimates) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    if let Some(stem) = &stem {
        let poses = dir.join(format!("{stem}.liefuse.mcap"));
        if let Err(e) = liefuse::vio::ros2::write_pose_log(&poses, &result.estimates) {
            eprintln!("error: {}: {e}", poses.display());
            return ExitCode::from(2);
        }
        println!(
            "wrote {} and {} ({} poses on {})",
            est.display(),
            poses.display(),
            result.estimates.len(),
            liefuse::vio::ros2::POSE_TOPIC
        );
    }
    if let Some(plot) = inputs.plot {
        if let Err(e) = vio_images::draw_trajectory(plot, &result.estimates, dataset.groundtruth.as_deref()) {
            eprintln!("error: {}: {e}", plot.display());
            return ExitCode::from(2);
        }
    }
    if let Some(out) = out {
        let p = &result.final_imu_covariance;
        let last = result.estimates.last().map(|e| (e.state.t_ns, e.state.world_from_body));
        let last_calibration = result.calibration.last();
        // JSON has no NaN: a block that is not estimated has no standard deviation (null).
        let json_number = |v: f64| v.is_finite().then_some(v);
        let aligned = dataset
            .groundtruth
            .as_deref()
            .map_or((f64::NAN, f64::NAN), |gt| run::aligned_errors(&result.estimates, gt));
        let json = serde_json::json!({
            "frames": result.frames,
            "start": result.start.to_string(),
            "motion_start": result.motion_start.map(|m| serde_json::json!({
                "t_ns": m.imu.t_ns,
                "images": m.images,
                "features": m.features,
                "rms_px": m.rms_px,
                "tilt_std_rad": m.tilt_std_rad,
                "velocity_std_mps": m.velocity_std_mps,
                "gyro_bias_std_rps": m.gyro_bias_std_rps,
                "unconstrained_gravity_mps2": m.unconstrained_gravity_mps2,
            })),
            "position_rmse_m": json_number(result.position_rmse_m),
            "aligned_position_rmse_m": json_number(aligned.0),
            "aligned_orientation_rmse_deg": json_number(aligned.1),
            "first_imu_t_ns": result.first_imu_t_ns,
            "orientation_rmse_deg": result.orientation_rmse_deg,
            "nees_orientation": result.nees_orientation,
            "nees_position": result.nees_position,
            "update_ms_median": result.update_ms_median,
            "update_ms_mean": result.update_ms_mean,
            "update_ms_p99": result.update_ms_p99,
            "update_ms_max": result.update_ms_max,
            "time_offset_s": result.time_offset_s,
            "zero_velocity_updates": result.zero_velocity_updates,
            "iterated_updates": result.iterated_updates,
            "tracks": s.tracks,
            "tracks_used": s.used,
            "final_t_ns": last.map(|l| l.0),
            "final_position_m": last.map(|l| l.1.translation.vector.as_slice().to_vec()),
            "final_world_from_body_wxyz": last.map(|l| {
                let q = l.1.rotation.quaternion();
                vec![q.w, q.i, q.j, q.k]
            }),
            "final_position_std_m": (p[(3, 3)] + p[(4, 4)] + p[(5, 5)]).sqrt(),
            "final_orientation_std_rad": (p[(0, 0)] + p[(1, 1)] + p[(2, 2)]).sqrt(),
            "imu_from_cam": result.imu_from_cam.to_homogeneous().transpose().as_slice().to_vec(),
            "imu_from_cam_std": last_calibration.map(|c| c.imu_from_cam_std.map(json_number).to_vec()),
            "time_offset_std_s": last_calibration.map(|c| json_number(c.time_offset_std_s)),
            "frontend": frontend.as_ref().map(|f| serde_json::json!({
                "images": f.images,
                "tracked": f.tracked,
                "skipped": f.skipped,
                "tracks_per_image_mean": f.tracks_mean,
                "track_ms_median": f.track_ms_median,
                "track_ms_mean": f.track_ms_mean,
                "decode_ms_mean": f.decode_ms_mean,
                "pipeline_ms_mean": f.track_ms_mean + result.update_ms_mean,
            })),
        });
        return write_json(out, &json);
    }
    ExitCode::SUCCESS
}

/// `liefuse sim-vio`: exit code 0, or 2 when the trajectory cannot be used or the folder cannot be written.
/// `liefuse sim-vio`'s rendering options.
struct RenderArgs {
    camera_rate: f64,
    render: bool,
    exposure: f64,
    image_noise: f64,
    mcap: bool,
    calibration_error: Option<String>,
}

fn sim_vio(
    trajectory: &std::path::Path,
    seed: u64,
    out: &std::path::Path,
    features: usize,
    pixel_noise: f64,
    render: &RenderArgs,
) -> ExitCode {
    use liefuse::vio::{render as rendering, sim, spline};
    let poses = match spline::read_trajectory(trajectory) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut config = sim::SimConfig { features_per_frame: features, ..sim::SimConfig::default() };
    config.camera.pixel_noise_px = pixel_noise;
    config.camera_rate_hz = render.camera_rate;
    if !(pixel_noise > 0.0 && pixel_noise.is_finite()) {
        eprintln!("error: --pixel-noise must be positive");
        return ExitCode::from(2);
    }
    if !(render.exposure >= 0.0 && render.exposure < 1.0 && render.image_noise >= 0.0 && render.image_noise < 100.0) {
        eprintln!("error: --exposure must lie in [0, 1) s and --image-noise in [0, 100) grey levels");
        return ExitCode::from(2);
    }
    if let Some(which) = render.calibration_error.as_deref() {
        match sim::SensorTruth::with_errors(&config.camera.camera, seed, which) {
            Ok(truth) => config.truth = Some(truth),
            Err(e) => {
                eprintln!("error: --calibration-error: {e}");
                return ExitCode::from(2);
            }
        }
    }
    let room = if render.render {
        let Some(room) = rendering::RoomScene::around(poses.iter().map(|p| p.world_from_body.translation.vector), 2.5)
        else {
            eprintln!("error: the trajectory has no finite positions");
            return ExitCode::from(2);
        };
        config.scene = Some(room);
        config.visible_depth_m.1 = 1e3;
        Some(room)
    } else {
        None
    };
    let simulation = match sim::simulate(&poses, &config, seed) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(e) = simulation.dataset.write(out) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    if let Some(truth) = &config.truth {
        let json = serde_json::json!({
            "source": "liefuse sim-vio --calibration-error: the sensors as simulated; camera.yaml states the nominal values",
            "gyro_shape": truth.gyro_shape,
            "gyro_g_sensitivity_rad_s_per_m_s2": truth.gyro_g_sensitivity,
            "accel_shape": truth.accel_shape,
            "camera": {
                "fx": truth.camera.fx, "fy": truth.camera.fy, "cx": truth.camera.cx, "cy": truth.camera.cy,
                "distortion_k1_k2_p1_p2": truth.camera.distortion,
            },
        });
        if write_json(&out.join("calibration_truth.json"), &json) != ExitCode::SUCCESS {
            return ExitCode::from(2);
        }
    }
    if let Some(room) = &room {
        let options = rendering::RenderOptions {
            noise_grey: render.image_noise,
            exposure_s: render.exposure,
            seed,
            ..rendering::RenderOptions::default()
        };
        let bar = ProgressBar::new(simulation.dataset.frames.len() as u64);
        bar.set_style(
            ProgressStyle::with_template("rendering {bar:30} {pos}/{len} images ({per_sec}, {eta} left)")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let mav0 = out.join("mav0");
        let done = rendering::render_sequence(&simulation, room, &options, &mav0, |k, _| bar.set_position(k as u64));
        bar.finish_and_clear();
        if let Err(e) = done {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
        println!(
            "rendered {} images of a {:.1} × {:.1} × {:.1} m room into {}",
            simulation.dataset.frames.len(),
            room.max_m.x - room.min_m.x,
            room.max_m.y - room.min_m.y,
            room.max_m.z - room.min_m.z,
            mav0.display()
        );
        if render.mcap {
            let log = out.join("images.mcap");
            let written = liefuse::vio::euroc::Euroc::read(&mav0)
                .map_err(|e| e.to_string())
                .and_then(|euroc| liefuse::vio::ros2::write_image_log(&euroc, &log).map_err(|e| e.to_string()));
            if let Err(e) = written {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
            println!("wrote the images and the IMU as a ROS 2 log: {}", log.display());
        }
    }
    let d = &simulation.dataset;
    let (t0, t1) = simulation.spline.time_span();
    let observations: usize = d.frames.iter().map(|f| f.observations.len()).sum();
    println!(
        "{:.1} s: {} IMU samples, {} frames, {} observations of {} landmarks; wrote {}",
        t1 - t0,
        d.imu.len(),
        d.frames.len(),
        observations,
        simulation.landmarks.len(),
        out.display()
    );
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Vio {
            dir,
            mcap,
            image_topic,
            camera_info_topic,
            imu_topic,
            camera_yaml,
            imu_yaml,
            no_images,
            tracks_out,
            plot,
            out,
            window,
            no_calibration,
            no_fej,
            no_translation_gauge,
            no_joseph,
            no_iterate,
            no_zupt,
            first_update_clones,
            max_tracks_per_update,
            landmarks,
            max_landmark_updates,
            inverse_depth,
            f32,
            start,
            skip,
            config,
        } => {
            let mut options = match config.as_deref().map(read_run_options).transpose() {
                Ok(o) => o.unwrap_or_default(),
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            options.window = window.unwrap_or(options.window);
            if no_calibration {
                options.estimate_extrinsics = false;
                options.estimate_time_offset = false;
            }
            options.first_estimate_jacobians &= !no_fej;
            options.translation_gauge &= !no_translation_gauge;
            options.joseph_form &= !no_joseph;
            options.iterated_update &= !no_iterate;
            options.zero_velocity &= !no_zupt;
            options.first_update_clones = first_update_clones.or(options.first_update_clones);
            options.max_tracks_per_update = max_tracks_per_update.or(options.max_tracks_per_update);
            options.landmarks = landmarks.unwrap_or(options.landmarks);
            options.max_landmark_updates = max_landmark_updates.or(options.max_landmark_updates);
            if inverse_depth {
                options.landmark_parametrization =
                    liefuse::msckf::landmark::LandmarkParametrization::AnchoredInverseDepth;
            }
            if f32 {
                options.precision = liefuse::vio::run::Precision::F32;
            }
            options.skip_s = skip.unwrap_or(options.skip_s);
            if let Some(start) = start.as_deref() {
                use liefuse::vio::run::StartMode;
                options.start = match start {
                    "auto" => StartMode::Auto,
                    "truth" => StartMode::Truth,
                    "rest" => StartMode::Rest,
                    "motion" => StartMode::Motion,
                    other => {
                        eprintln!("error: --start {other}: give auto, truth, rest or motion");
                        return ExitCode::from(2);
                    }
                };
            }
            let log = mcap.as_deref().map(|m| {
                let options =
                    liefuse::vio::ros2::LogOptions { image_topic, camera_info_topic, imu_topic, camera_yaml, imu_yaml };
                (m, options)
            });
            let dir = match (dir, &log) {
                (Some(d), _) => d,
                (None, Some((m, _))) => m.parent().map_or_else(
                    || PathBuf::from("."),
                    |p| {
                        if p.as_os_str().is_empty() {
                            PathBuf::from(".")
                        } else {
                            p.to_owned()
                        }
                    },
                ),
                (None, None) => {
                    eprintln!("error: give the dataset folder, or --mcap LOG");
                    return ExitCode::from(2);
                }
            };
            let inputs = VioInputs {
                dir: &dir,
                log,
                no_images,
                tracks_out: tracks_out.as_deref(),
                plot: plot.as_deref(),
                out: out.as_deref(),
            };
            vio(&inputs, &options)
        }
        Command::CalibCamImu {
            dir,
            out,
            stride,
            accel_bias_prior,
            method,
            report,
            noise_scale,
            validation_fraction,
            fixed_time_offset,
        } => {
            let mut options = liefuse::calib::gray_box::GrayBoxOptions::default();
            let closed = &mut options.closed_form;
            closed.lever_arm_stride = stride.unwrap_or(closed.lever_arm_stride);
            closed.accel_bias_prior_mps2 = accel_bias_prior.unwrap_or(closed.accel_bias_prior_mps2);
            options.imu_noise_scale = noise_scale;
            options.validation_fraction = validation_fraction.unwrap_or(options.validation_fraction);
            options.estimate_time_offset = !fixed_time_offset;
            let gray_box = match method.as_str() {
                "gray-box" => true,
                "closed-form" => false,
                other => {
                    eprintln!("error: --method must be gray-box or closed-form, got {other}");
                    return ExitCode::from(2);
                }
            };
            let positive = |v: f64| v > 0.0 && v.is_finite();
            if !positive(options.closed_form.accel_bias_prior_mps2) || noise_scale.is_some_and(|s| !positive(s)) {
                eprintln!("error: --accel-bias-prior and --noise-scale must be positive");
                return ExitCode::from(2);
            }
            if !(0.0..=0.9).contains(&options.validation_fraction) {
                eprintln!("error: --validation-fraction must lie in [0, 0.9]");
                return ExitCode::from(2);
            }
            calib::calib_cam_imu(&dir, out.as_deref(), report.as_deref(), gray_box, &options)
        }
        Command::SimVio {
            trajectory,
            seed,
            out,
            features,
            pixel_noise,
            camera_rate,
            render,
            exposure,
            image_noise,
            mcap,
            calibration_error,
        } => {
            let render = RenderArgs { camera_rate, render, exposure, image_noise, mcap, calibration_error };
            sim_vio(&trajectory, seed, &out, features, pixel_noise, &render)
        }
        Command::Info { input } => match replay::info(&input) {
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(2)
            }
            Ok((channels, damage)) => {
                println!("{}", input.display());
                for c in &channels {
                    let role = replay::detected_role(c).map_or(String::new(), |r| format!("  -> replay uses as {r}"));
                    println!(
                        "  {:<28} {:<36} {:<6} {:>8} messages, {:.3} s{role}",
                        c.topic,
                        c.schema,
                        c.encoding,
                        c.messages,
                        (c.span_ns.1 - c.span_ns.0) as f64 * 1e-9
                    );
                }
                if channels.iter().all(|c| replay::detected_role(c) != Some("IMU")) {
                    println!("  no IMU channel the replay can use");
                }
                match damage {
                    Some(e) => {
                        eprintln!("error: {e}");
                        ExitCode::from(1)
                    }
                    None => ExitCode::SUCCESS,
                }
            }
        },
        Command::Replay {
            inputs,
            output,
            jobs,
            table,
            no_mag,
            plot,
            imu_topic,
            mag_topic,
            strict,
            max_record_mib,
            filter,
        } => {
            let config = match filter.config() {
                Ok(config) => config,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            let options = ReplayOptions {
                imu_topic,
                mag_topic,
                use_mag: !no_mag,
                config,
                plot,
                strict,
                max_record_bytes: max_record_mib.saturating_mul(1 << 20),
                ..Default::default()
            };
            if let Err(e) = options.config.validate() {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
            if inputs.len() > 1 || output.is_dir() {
                if options.plot.is_some() {
                    eprintln!("error: --plot draws one log; give one input, or leave --plot out");
                    return ExitCode::from(2);
                }
                return fleet::replay_many(&inputs, &output, &options, jobs, table.as_deref());
            }
            let input = &inputs[0];
            let bar = ProgressBar::new_spinner();
            bar.set_style(
                ProgressStyle::with_template("{spinner} {pos} messages ({per_sec})")
                    .unwrap_or_else(|_| ProgressStyle::default_spinner()),
            );
            let result = replay::replay(input, &output, &options, |n| bar.set_position(n));
            bar.finish_and_clear();
            match result {
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(2)
                }
                Ok(summary) => {
                    print_summary(&summary);
                    println!("output: {}", output.display());
                    if let (Some(path), None) = (&options.plot, &summary.plot_error) {
                        println!("plot: {}", path.display());
                    }
                    if let Some(e) = &summary.plot_error {
                        eprintln!("warning: no plot: {e}");
                    }
                    match &summary.failure {
                        Some(e) => {
                            eprintln!("error: {e}");
                            ExitCode::from(1)
                        }
                        None => ExitCode::SUCCESS,
                    }
                }
            }
        }
    }
}
