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
#[path = "liefuse_cli/vio.rs"]
mod vio_cmd;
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
        #[arg(long, conflicts_with = "calibrate")]
        no_calibration: bool,
        /// The calibration blocks to estimate, a comma-separated subset of imu (the gyro and accelerometer
        /// scale and misalignment and the gyro g-sensitivity, from camera.yaml's imu_shape or the ideal IMU), intrinsics (focal lengths and
        /// principal point), distortion (k1, k2, p1, p2), extrinsics (rotation and translation),
        /// extrinsic-translation (the translation alone, as Shelley 2014), time-offset and rolling-shutter (the
        /// readout time); `none` for none (default: extrinsics,time-offset). The rest stay at the values of
        /// camera.yaml.
        #[arg(long)]
        calibrate: Option<String>,
        /// The rolling shutter's readout time, s (fixed, or the start of its estimate with
        /// --calibrate rolling-shutter; default camera.yaml's readout_time_s; 0: a global shutter). Negative
        /// values read from the bottom up: write them as --readout-time=-0.02.
        #[arg(long)]
        readout_time: Option<f64>,
        /// The pixel noise the estimator assumes for the tracks, px (default camera.yaml's pixel_noise_px; 0.5 for
        /// images in the EuRoC layout and ROS 2 logs, which state none).
        #[arg(long)]
        pixel_noise: Option<f64>,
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
        /// The IMU's continuous noise densities `GYRO,ACCEL,GYRO_WALK,ACCEL_WALK` (rad/s/√Hz, m/s²/√Hz, rad/s²/√Hz,
        /// m/s³/√Hz; default EuRoC MAV's ADIS16448: 1.6968e-4,2e-3,1.9393e-5,3e-3). Shelley 2014 §8.3 used
        /// 0.001,0.008,0.0001,0.0001.
        #[arg(long)]
        imu_noise: Option<String>,
        /// Rolling-shutter readout time, s: row v is exposed at t + (v/h − 1/2)·T, in the features and in
        /// --render's images (default 0, a global shutter; phones are around 0.02–0.03). camera.yaml (and the
        /// rendered cam0/sensor.yaml) state it as readout_time_s, and `liefuse vio` models it from there.
        #[arg(long, default_value_t = 0.0)]
        rolling_shutter: f64,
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
            calibrate,
            readout_time,
            pixel_noise,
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
            let mut options = match config.as_deref().map(vio_cmd::read_run_options).transpose() {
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
            if let Some(list) = calibrate.as_deref() {
                if let Err(e) = options.calibrate(list) {
                    eprintln!("error: --calibrate: {e}");
                    return ExitCode::from(2);
                }
            }
            options.readout_time_s = readout_time.or(options.readout_time_s);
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
            let inputs = vio_cmd::VioInputs {
                dir: &dir,
                log,
                no_images,
                tracks_out: tracks_out.as_deref(),
                plot: plot.as_deref(),
                out: out.as_deref(),
                pixel_noise_px: pixel_noise,
            };
            vio_cmd::vio(&inputs, &options)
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
            imu_noise,
            rolling_shutter,
        } => {
            let render = vio_cmd::RenderArgs {
                camera_rate,
                render,
                exposure,
                image_noise,
                mcap,
                calibration_error,
                imu_noise,
                rolling_shutter,
            };
            vio_cmd::sim_vio(&trajectory, seed, &out, features, pixel_noise, &render)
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
