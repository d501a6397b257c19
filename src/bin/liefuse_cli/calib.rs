//! `liefuse calib-cam-imu DIR [--out J] [--report R.png] [--method gray-box|closed-form]`: camera–IMU
//! calibration of a recording folder (`liefuse::calib::camera_imu`, then `liefuse::calib::gray_box`), its result
//! as JSON and the validation report as a PNG (Fig. 6.4 and 6.5 of \[Hol08\]: the held-out normalised innovations'
//! histogram against N(0, 1), and the autocorrelation of their per-image series against its 99 % lines).

use std::path::Path;
use std::process::ExitCode;

use liefuse::calib::camera_imu::{self, CamImuResult, Recording};
use liefuse::calib::gray_box::{self, GrayBoxOptions, GrayBoxResult, Validation};
use liefuse::nalgebra::{Isometry3, Vector3};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use serde_json::json;

const Z99: f64 = 2.5758;

/// The figures printed and written for one estimate.
struct Estimate {
    imu_from_cam: Isometry3<f64>,
    rotation_std_rad: Vector3<f64>,
    lever_arm_std_m: Vector3<f64>,
    time_offset_s: f64,
    time_offset_std_s: f64,
}

fn print_estimate(name: &str, e: &Estimate) {
    let (axis, angle) = e.imu_from_cam.rotation.axis_angle().map_or((Vector3::z(), 0.0), |(a, t)| (a.into_inner(), t));
    let p = e.imu_from_cam.translation.vector * 1e3;
    let r99 = e.rotation_std_rad.map(|s| (Z99 * s).to_degrees());
    let l99 = e.lever_arm_std_m * (Z99 * 1e3);
    println!(
        "{name}: rotation imu_from_cam {:.4}° about ({:.5}, {:.5}, {:.5}), 99% ± ({:.3}, {:.3}, {:.3})°; lever arm \
         ({:.2}, {:.2}, {:.2}) mm, 99% ± ({:.2}, {:.2}, {:.2}) mm; time offset (t_imu = t_cam + t_d) {:.3} ms ± \
         {:.3} ms (99%)",
        angle.to_degrees(),
        axis.x,
        axis.y,
        axis.z,
        r99.x,
        r99.y,
        r99.z,
        p.x,
        p.y,
        p.z,
        l99.x,
        l99.y,
        l99.z,
        e.time_offset_s * 1e3,
        Z99 * e.time_offset_std_s * 1e3
    );
}

fn estimate_json(e: &Estimate) -> serde_json::Value {
    let finite = |v: f64| if v.is_finite() { json!(v) } else { serde_json::Value::Null };
    json!({
        "imu_from_cam": e.imu_from_cam.to_homogeneous().transpose().as_slice().to_vec(),
        "rotation_std_rad": e.rotation_std_rad.as_slice().to_vec(),
        "rotation_interval99_rad": e.rotation_std_rad.map(|s| Z99 * s).as_slice().to_vec(),
        "lever_arm_m": e.imu_from_cam.translation.vector.as_slice().to_vec(),
        "lever_arm_std_m": e.lever_arm_std_m.as_slice().to_vec(),
        "lever_arm_interval99_m": e.lever_arm_std_m.map(|s| Z99 * s).as_slice().to_vec(),
        "time_offset_s": e.time_offset_s,
        "time_offset_std_s": finite(e.time_offset_std_s),
    })
}

fn closed_estimate(r: &CamImuResult) -> Estimate {
    Estimate {
        imu_from_cam: r.imu_from_cam,
        rotation_std_rad: r.rotation_std_rad,
        lever_arm_std_m: r.lever_arm_std_m,
        time_offset_s: r.time_offset_s,
        time_offset_std_s: r.time_offset_std_s,
    }
}

fn gray_estimate(r: &GrayBoxResult) -> Estimate {
    Estimate {
        imu_from_cam: r.params.imu_from_cam,
        rotation_std_rad: r.rotation_std_rad,
        lever_arm_std_m: r.lever_arm_std_m,
        time_offset_s: r.params.time_offset_s,
        time_offset_std_s: r.time_offset_std_s,
    }
}

fn validation_json(v: &Validation) -> serde_json::Value {
    json!({
        "images": v.images,
        "innovations": v.normalised.len(),
        "mean": v.mean,
        "std": v.std,
        "outside99_fraction": v.outside99_fraction,
        "autocorrelation": v.autocorrelation,
        "autocorrelation_bound99": v.autocorrelation_bound99,
        "lags_outside": v.lags_outside,
        "nll_per_row": v.nll_per_row,
    })
}

/// `liefuse calib-cam-imu`: exit code 0; 1 when the data do not determine the calibration; 2 when the folder
/// cannot be read or an output cannot be written.
pub(crate) fn calib_cam_imu(
    dir: &Path,
    out: Option<&Path>,
    report: Option<&Path>,
    use_gray_box: bool,
    options: &GrayBoxOptions,
) -> ExitCode {
    let started = std::time::Instant::now();
    let rec = match Recording::read(dir) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let read_s = started.elapsed().as_secs_f64();
    let closed = match camera_imu::calibrate(&rec, &options.closed_form) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let closed_s = started.elapsed().as_secs_f64() - read_s;
    println!(
        "{} of {} images with a target pose (RMS {:.3} px); {} rate pairs, σ {:.4} rad/s",
        closed.images_used, closed.images, closed.pose_rms_px, closed.rate_pairs, closed.rate_sigma_rps
    );
    print_estimate("closed forms", &closed_estimate(&closed));
    let refined = if use_gray_box {
        match gray_box::refine(&rec, &gray_box::CamImuParams::from(&closed), options) {
            Ok(r) => Some(r),
            Err(e) => {
                eprintln!("error: the gray-box refinement: {e}");
                return ExitCode::from(1);
            }
        }
    } else {
        None
    };
    let solve_s = started.elapsed().as_secs_f64() - read_s;
    if let Some(r) = &refined {
        print_estimate("gray box (Algorithm 6.2)", &gray_estimate(r));
        println!(
            "  {} LM iterations; εᵀε/(N n_y) {:.3} → {:.3} over {} innovations of {} images; {} corners left out; \
             corner noise {:.3} px; IMU noise ×{}",
            r.iterations,
            r.cost_start,
            r.cost_final,
            r.rows,
            r.estimation_images,
            r.outlier_corners.len(),
            r.pixel_sigma_px,
            r.imu_noise_scale
        );
        if let Some(v) = &r.validation {
            println!(
                "  validation on the last {} images: normalised innovations mean {:.3}, std {:.3}, {:.2}% beyond \
                 ±2.576; {} of {} autocorrelation lags outside the 99% lines (±{:.3})",
                v.images,
                v.mean,
                v.std,
                100.0 * v.outside99_fraction,
                v.lags_outside,
                v.autocorrelation.len(),
                v.autocorrelation_bound99
            );
        }
    }
    println!("read {read_s:.2} s, closed forms {closed_s:.2} s, solved in {solve_s:.2} s");
    if let (Some(path), Some(v)) = (report, refined.as_ref().and_then(|r| r.validation.as_ref())) {
        if let Err(e) = draw_report(v, path) {
            eprintln!("error: {}: {e}", path.display());
            return ExitCode::from(2);
        }
    } else if report.is_some() {
        eprintln!("warning: no report: it needs the gray-box method and a validation fraction above 0");
    }
    let Some(out) = out else { return ExitCode::SUCCESS };
    let final_estimate = refined.as_ref().map_or_else(|| closed_estimate(&closed), gray_estimate);
    let mut json = estimate_json(&final_estimate);
    let closed_json = {
        let mut c = estimate_json(&closed_estimate(&closed));
        c["gyro_bias_rps"] = json!(closed.gyro_bias_rps.as_slice());
        c["accel_bias_mps2"] = json!(closed.accel_bias_mps2.as_slice());
        c["gravity_target_mps2"] = json!(closed.gravity_target_mps2.as_slice());
        c["rate_pairs"] = json!(closed.rate_pairs);
        c
    };
    json["method"] = json!(if refined.is_some() { "gray-box" } else { "closed-form" });
    json["images"] = json!(closed.images);
    json["images_used"] = json!(closed.images_used);
    json["pose_rms_px"] = json!(closed.pose_rms_px);
    json["solve_s"] = json!(solve_s);
    json["closed_form"] = closed_json;
    if let Some(r) = &refined {
        let sd = |m: &liefuse::nalgebra::DMatrix<f64>| (0..m.nrows()).map(|k| m[(k, k)].sqrt()).collect::<Vec<_>>();
        json["gyro_bias_rps"] = json!(r.params.gyro_bias_rps.as_slice());
        json["accel_bias_mps2"] = json!(r.params.accel_bias_mps2.as_slice());
        json["gravity_target_mps2"] = json!(r.params.gravity_target_mps2.as_slice());
        json["gray_box"] = json!({
            "parameters": "rotation increment (3, rad), lever arm (3, m), gyro bias (3), accelerometer bias (3), gravity (3), time offset",
            "std_544": sd(&r.covariance),
            "std_robust": sd(&r.covariance_robust),
            "bandwidth_images": r.bandwidth_images,
            "iterations": r.iterations,
            "cost_start": r.cost_start,
            "cost_final": r.cost_final,
            "estimation_images": r.estimation_images,
            "validation_images": r.validation_images,
            "innovations": r.rows,
            "outlier_corners": r.outlier_corners.len(),
            "pixel_sigma_px": r.pixel_sigma_px,
            "imu_noise_scale": r.imu_noise_scale,
            "noise_scale_nll": r.noise_scale_nll,
            "validation": r.validation.as_ref().map(validation_json),
        });
    }
    super::write_json(out, &json)
}

/// Fig. 6.4a and 6.5 of \[Hol08\] for the held-out images.
fn draw_report(v: &Validation, path: &Path) -> Result<(), String> {
    register_font("sans-serif", FontStyle::Normal, include_bytes!("../../../assets/fonts/DejaVuSans.ttf"))
        .map_err(|_| "the bundled font could not be loaded".to_owned())?;
    let root = BitMapBackend::new(path, (1200, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (left, right) = root.split_horizontally(600);
    // Histogram of the normalised innovations, as a density, beside N(0, 1).
    let (bins, lo, hi) = (60usize, -5.0f64, 5.0f64);
    let width = (hi - lo) / bins as f64;
    let mut counts = vec![0usize; bins];
    for e in &v.normalised {
        if (lo..hi).contains(e) {
            counts[((e - lo) / width) as usize] += 1;
        }
    }
    let n = v.normalised.len().max(1) as f64;
    let peak = counts.iter().map(|&c| c as f64 / (n * width)).fold(0.4f64, f64::max) * 1.1;
    let mut chart = ChartBuilder::on(&left)
        .caption("held-out normalised innovations", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(lo..hi, 0.0..peak)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("ε")
        .y_desc("density")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(counts.iter().enumerate().map(|(k, &c)| {
            let x0 = lo + k as f64 * width;
            Rectangle::new([(x0, 0.0), (x0 + width, c as f64 / (n * width))], BLUE.mix(0.4).filled())
        }))
        .map_err(|e| e.to_string())?
        .label(format!("mean {:.3}, std {:.3}", v.mean, v.std))
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], BLUE.mix(0.4).filled()));
    let pdf = |x: f64| (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt();
    chart
        .draw_series(LineSeries::new((0..=200).map(|k| lo + (hi - lo) * k as f64 / 200.0).map(|x| (x, pdf(x))), RED))
        .map_err(|e| e.to_string())?
        .label("N(0, 1)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    // Autocorrelation of the per-image series with the 99 % lines of a white one.
    let lags = v.autocorrelation.len().max(1);
    let mut chart = ChartBuilder::on(&right)
        .caption("autocorrelation of the per-image series", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..lags as f64 + 1.0, -1.0..1.0)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("lag (images)")
        .y_desc("ρ")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(v.autocorrelation.iter().enumerate().map(|(k, &r)| {
            let x = k as f64 + 1.0;
            Rectangle::new([(x - 0.3, 0.0f64.min(r)), (x + 0.3, 0.0f64.max(r))], BLUE.filled())
        }))
        .map_err(|e| e.to_string())?;
    for sign in [-1.0, 1.0] {
        let b = sign * v.autocorrelation_bound99;
        chart.draw_series(LineSeries::new([(0.0, b), (lags as f64 + 1.0, b)], RED)).map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}
