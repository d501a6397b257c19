//! `liefuse vio` on images: a EuRoC / ASL `mav0` folder or a ROS 2 MCAP log through the front end (with a progress
//! bar) into the estimator's dataset, and `--plot`.

use std::path::Path;

use indicatif::{ProgressBar, ProgressStyle};
use liefuse::vio::euroc::Euroc;
use liefuse::vio::files::{self, Dataset, EstimateRow, GroundTruthRow};
use liefuse::vio::frontend::{self, FrontendRun};
use liefuse::vio::ros2::{ImageLog, LogOptions};
use liefuse::vio::run::groundtruth_at;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

/// What the front end did, for the printout and the JSON.
pub struct FrontendSummary {
    pub images: usize,
    pub tracked: usize,
    pub skipped: Vec<String>,
    pub tracks_mean: f64,
    pub track_ms_median: f64,
    pub track_ms_mean: f64,
    pub decode_ms_mean: f64,
}

fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn progress_bar(total: usize) -> ProgressBar {
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("front end {bar:30} {pos}/{len} images ({per_sec}, {eta} left)")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// The printout's summary of a front-end run over `images` images; writes the tracks to `tracks_out`.
fn summarise(
    run: &FrontendRun,
    images: usize,
    source: &Path,
    tracks_out: Option<&Path>,
) -> Result<FrontendSummary, String> {
    for s in &run.skipped {
        eprintln!("warning: image {} (t {} ns) left out: {}", s.index, s.t_ns, s.reason);
    }
    if run.frames.is_empty() {
        return Err(format!("{}: no image could be tracked", source.display()));
    }
    if let Some(path) = tracks_out {
        files::write_features(path, &run.frames).map_err(|e| e.to_string())?;
    }
    Ok(FrontendSummary {
        images,
        tracked: run.frames.len(),
        skipped: run.skipped.iter().map(|s| s.reason.clone()).collect(),
        tracks_mean: mean(&run.frames.iter().map(|f| f.observations.len() as f64).collect::<Vec<_>>()),
        track_ms_median: median(&run.track_ms),
        track_ms_mean: mean(&run.track_ms),
        decode_ms_mean: mean(&run.decode_ms),
    })
}

/// Reads `mav0`, tracks its images and returns the estimator's dataset; `tracks_out` receives the tracks as
/// `features.csv`.
pub fn dataset_from_images(mav0: &Path, tracks_out: Option<&Path>) -> Result<(Dataset, FrontendSummary), String> {
    let euroc = Euroc::read(mav0).map_err(|e| e.to_string())?;
    let config = frontend::tracker_config(&euroc);
    let bar = progress_bar(euroc.images.len());
    let run: FrontendRun =
        frontend::track_images(&euroc, &config, |done, _| bar.set_position(done as u64)).map_err(|e| e.to_string())?;
    bar.finish_and_clear();
    let summary = summarise(&run, euroc.images.len(), mav0, tracks_out)?;
    let dataset = Dataset { imu: euroc.imu, frames: run.frames, camera: euroc.camera, groundtruth: euroc.groundtruth };
    Ok((dataset, summary))
}

/// Reads a ROS 2 MCAP log, tracks its images and returns the estimator's dataset (no ground truth: the run starts
/// at rest); `tracks_out` receives the tracks as `features.csv`.
pub fn dataset_from_log(
    log: &Path,
    options: &LogOptions,
    tracks_out: Option<&Path>,
) -> Result<(Dataset, FrontendSummary), String> {
    let read = ImageLog::read(log, options).map_err(|e| e.to_string())?;
    println!(
        "{}: {} images on {}, {} IMU samples on {}; camera from {}, extrinsics from {}, IMU noise from {}",
        log.display(),
        read.images,
        read.image_topic,
        read.imu.len(),
        read.imu_topic,
        read.sources.intrinsics,
        read.sources.extrinsics,
        read.sources.imu_noise
    );
    for (cause, n) in &read.skipped {
        eprintln!("warning: {n} messages left out: {cause}");
    }
    if let Some(f) = &read.failure {
        eprintln!("warning: {f}; the run uses what came before");
    }
    let bar = progress_bar(read.images);
    let run = read.track(|done, _| bar.set_position(done as u64)).map_err(|e| e.to_string())?;
    bar.finish_and_clear();
    if let Some(f) = &run.failure {
        eprintln!("warning: {f}");
    }
    let summary = summarise(&run.frontend, read.images, log, tracks_out)?;
    let dataset = Dataset { imu: read.imu, frames: run.frontend.frames, camera: read.camera, groundtruth: None };
    Ok((dataset, summary))
}

/// The top view (x–y) of the estimate against the ground truth, and the position and orientation errors over time.
pub fn draw_trajectory(path: &Path, estimates: &[EstimateRow], truth: Option<&[GroundTruthRow]>) -> Result<(), String> {
    register_font("sans-serif", FontStyle::Normal, include_bytes!("../../../assets/fonts/DejaVuSans.ttf"))
        .map_err(|_| "the bundled font could not be loaded".to_owned())?;
    let root = BitMapBackend::new(path, (1400, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (left, right) = root.split_horizontally(700);
    let est: Vec<(f64, f64)> = estimates
        .iter()
        .map(|e| (e.state.world_from_body.translation.vector.x, e.state.world_from_body.translation.vector.y))
        .collect();
    let gt: Vec<(f64, f64)> = truth
        .unwrap_or(&[])
        .iter()
        .map(|r| (r.world_from_body.translation.vector.x, r.world_from_body.translation.vector.y))
        .collect();
    let all = est.iter().chain(gt.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in all {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x0 > x1 {
        return Err("nothing to draw".into());
    }
    // Equal scales on both axes.
    let half = ((x1 - x0).max(y1 - y0) * 0.55).max(0.5);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut chart = ChartBuilder::on(&left)
        .caption("top view (world x–y)", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("x, m")
        .y_desc("y, m")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    if !gt.is_empty() {
        chart
            .draw_series(LineSeries::new(gt.iter().copied(), BLACK.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label("ground truth")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
    }
    chart
        .draw_series(LineSeries::new(est.iter().copied(), RED.stroke_width(2)))
        .map_err(|e| e.to_string())?
        .label("liefuse")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    let Some(truth) = truth else {
        return root.present().map_err(|e| e.to_string());
    };
    let t0 = estimates.first().map_or(0, |e| e.state.t_ns);
    let errors: Vec<(f64, f64, f64)> = estimates
        .iter()
        .filter_map(|e| {
            let g = groundtruth_at(truth, e.state.t_ns)?;
            let dp = (e.state.world_from_body.translation.vector - g.world_from_body.translation.vector).norm();
            let dr = e.state.world_from_body.rotation.angle_to(&g.world_from_body.rotation).to_degrees();
            Some(((e.state.t_ns - t0) as f64 * 1e-9, dp, dr))
        })
        .collect();
    let t_end = errors.last().map_or(1.0, |e| e.0.max(1e-3));
    let p_max = errors.iter().map(|e| e.1).fold(0.01, f64::max) * 1.1;
    let r_max = errors.iter().map(|e| e.2).fold(0.1, f64::max) * 1.1;
    let mut chart = ChartBuilder::on(&right)
        .caption("error against ground truth", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .right_y_label_area_size(56)
        .build_cartesian_2d(0.0..t_end, 0.0..p_max)
        .map_err(|e| e.to_string())?
        .set_secondary_coord(0.0..t_end, 0.0..r_max);
    chart
        .configure_mesh()
        .x_desc("t, s")
        .y_desc("position error, m")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .configure_secondary_axes()
        .y_desc("orientation error, deg")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(LineSeries::new(errors.iter().map(|e| (e.0, e.1)), BLUE.stroke_width(2)))
        .map_err(|e| e.to_string())?
        .label("position (left)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
    chart
        .draw_secondary_series(LineSeries::new(errors.iter().map(|e| (e.0, e.2)), GREEN.stroke_width(2)))
        .map_err(|e| e.to_string())?
        .label("orientation (right)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREEN));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}
