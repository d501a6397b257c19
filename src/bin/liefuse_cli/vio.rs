//! `liefuse vio` (the MSCKF on a dataset folder, images or a ROS 2 log) and `liefuse sim-vio` (the simulator and
//! the renderer): reading, running, printing and writing; the estimator owns its policy.

use std::process::ExitCode;

use indicatif::{ProgressBar, ProgressStyle};

use crate::{vio_images, write_json};

/// Reads `liefuse vio --config FILE`: JSON for a `.json` name, YAML otherwise.
pub(crate) fn read_run_options(path: &std::path::Path) -> Result<liefuse::vio::run::RunOptions, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let parsed = if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json")) {
        serde_json::from_str(&text).map_err(|e| e.to_string())
    } else {
        serde_saphyr::from_str(&text).map_err(|e| e.to_string())
    };
    parsed.map_err(|e| format!("{}: {e}", path.display()))
}

/// Where `liefuse vio` reads and what it writes besides estimate.csv.
pub(crate) struct VioInputs<'a> {
    pub(crate) dir: &'a std::path::Path,
    /// A ROS 2 log and what to read from it, instead of the folder's files.
    pub(crate) log: Option<(&'a std::path::Path, liefuse::vio::ros2::LogOptions)>,
    pub(crate) no_images: bool,
    pub(crate) tracks_out: Option<&'a std::path::Path>,
    pub(crate) plot: Option<&'a std::path::Path>,
    pub(crate) out: Option<&'a std::path::Path>,
    /// The pixel noise the estimator assumes instead of the dataset's, px.
    pub(crate) pixel_noise_px: Option<f64>,
}

/// `liefuse vio`: exit code 0; 1 when the run stopped on the data; 2 when the folder cannot be read.
pub(crate) fn vio(inputs: &VioInputs<'_>, options: &liefuse::vio::run::RunOptions) -> ExitCode {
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
    let (mut dataset, frontend) = match read {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(px) = inputs.pixel_noise_px {
        if !(px > 0.0 && px.is_finite()) {
            eprintln!("error: --pixel-noise must be positive and finite");
            return ExitCode::from(2);
        }
        dataset.camera.pixel_noise_px = px;
    }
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
            "{} frames: position RMSE {:.4} m, orientation RMSE {:.3} deg (aligned in heading and origin); NEES orientation {:.2}, position {:.2} (in the start's heading and origin)",
            result.frames, result.position_rmse_m, result.orientation_rmse_deg, result.nees_orientation, result.nees_position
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
        let last_state = result.estimates.last().map(|e| e.state);
        // The final biases against the ground truth then (a simulation's has them).
        let bias_error = last_state.and_then(|e| {
            let truth = run::groundtruth_at(dataset.groundtruth.as_deref()?, e.t_ns)?;
            Some(serde_json::json!({
                "gyro_rps": (e.gyro_bias_rps - truth.gyro_bias_rps).as_slice().to_vec(),
                "accel_mps2": (e.accel_bias_mps2 - truth.accel_bias_mps2).as_slice().to_vec(),
            }))
        });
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
            // Per frame (the estimates' order), 3 dof each; null where there is no ground truth.
            "nees_per_frame": serde_json::json!({
                "position": result.nees_per_frame.iter().map(|n| json_number(n.0)).collect::<Vec<_>>(),
                "orientation": result.nees_per_frame.iter().map(|n| json_number(n.1)).collect::<Vec<_>>(),
            }),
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
            // The final IMU state's biases, their error and the standard deviations of [δθ, δp, δv, δb_g, δb_a].
            "final_imu": serde_json::json!({
                "gyro_bias_rps": last_state.map(|e| e.gyro_bias_rps.as_slice().to_vec()),
                "accel_bias_mps2": last_state.map(|e| e.accel_bias_mps2.as_slice().to_vec()),
                "bias_error": bias_error,
                "std": (0..15).map(|i| p[(i, i)].sqrt()).collect::<Vec<_>>(),
            }),
            "imu_from_cam": result.imu_from_cam.to_homogeneous().transpose().as_slice().to_vec(),
            "imu_from_cam_std": last_calibration.map(|c| c.imu_from_cam_std.map(json_number).to_vec()),
            "time_offset_std_s": last_calibration.map(|c| json_number(c.time_offset_std_s)),
            // The sensors' calibration beyond the extrinsics: the camera model, the IMU shape (T_g, T_s, T_a, each
            // row-major) and the rolling shutter's readout time, with their standard deviations (null where not
            // estimated).
            "calibration": last_calibration.map(|c| serde_json::json!({
                "camera_params": ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"],
                "camera": c.camera.params().to_vec(),
                "camera_std": c.camera_std.map(json_number).to_vec(),
                "imu_shape": c.imu_shape.to_vec(),
                "imu_shape_std": c.imu_shape_std.map(json_number).to_vec(),
                "readout_time_s": c.readout_time_s,
                "readout_time_std_s": json_number(c.readout_time_std_s),
            })),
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

/// `liefuse sim-vio`'s rendering options.
pub(crate) struct RenderArgs {
    pub(crate) camera_rate: f64,
    pub(crate) render: bool,
    pub(crate) exposure: f64,
    pub(crate) image_noise: f64,
    pub(crate) mcap: bool,
    pub(crate) calibration_error: Option<String>,
    /// `--imu-noise G,A,GW,AW`.
    pub(crate) imu_noise: Option<String>,
    /// `--rolling-shutter T_R`, s.
    pub(crate) rolling_shutter: f64,
}

/// `liefuse sim-vio`: exit code 0, or 2 when the trajectory cannot be used or the folder cannot be written.
pub(crate) fn sim_vio(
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
    config.camera.readout_time_s = render.rolling_shutter;
    if !(pixel_noise > 0.0 && pixel_noise.is_finite()) {
        eprintln!("error: --pixel-noise must be positive");
        return ExitCode::from(2);
    }
    if !(render.exposure >= 0.0 && render.exposure < 1.0 && render.image_noise >= 0.0 && render.image_noise < 100.0) {
        eprintln!("error: --exposure must lie in [0, 1) s and --image-noise in [0, 100) grey levels");
        return ExitCode::from(2);
    }
    if let Some(list) = render.imu_noise.as_deref() {
        let v: Vec<f64> = list.split(',').filter_map(|x| x.trim().parse().ok()).collect();
        if v.len() != 4 || !v.iter().all(|x| *x > 0.0 && x.is_finite()) {
            eprintln!("error: --imu-noise: give four positive densities GYRO,ACCEL,GYRO_WALK,ACCEL_WALK, got {list:?}");
            return ExitCode::from(2);
        }
        config.camera.imu = liefuse::imu::ImuNoise {
            gyro_noise_density: v[0],
            accel_noise_density: v[1],
            gyro_random_walk: v[2],
            accel_random_walk: v[3],
        };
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
