//! \[Hol08\] Algorithm 6.2 (feature `std`): camera–IMU calibration by the prediction error method (Section 5.3).
//!
//! An EKF runs the model (6.1)–(6.3) with the IMU signals as **inputs**: the state is the body's position
//! `b^e`, velocity `ḃ^e` and orientation `R^{eb}` in the target frame `e` (error state: position, velocity and a
//! world-side rotation error, `R^{eb} = Exp(δθ)·R̂^{eb}`), propagated with `b̈^e = R^{eb}(u_a − δ_a) + g^e`
//! (6.2a) and `ω^b = u_ω − δ_ω` (6.2b), the accelerometer and gyro white noise as process noise; each image's
//! corners are measured through (6.3), `y = π(R^{cb}(R^{be}(p^e − b^e) − c^b)) + e_c` in undistorted normalised
//! coordinates. The parameters (6.4) are `θ = (φ^{cb}, c^b, δ_ω, δ_a, g^e)` and the time offset `t_d`
//! (`t_imu = t_cam + t_d`: image `k` is processed at IMU time `t_k + t_d`). The predictor's normalised innovations
//! `ε_t = S_t^{−1/2} e_t` (5.43) are the cost `V = ½ εᵀε` (5.42), minimised by Levenberg–Marquardt with `D_θ ε`
//! by forward differences (the thesis: "the KF iterations do not allow simple analytic expression"). `S_t^{−1/2}`
//! is the inverse Cholesky factor: the corners of an image are processed one scalar at a time, linearised at the
//! prior, which is the batch update and whose scalar innovations divided by their standard deviation are exactly
//! `L⁻¹e`. The covariance is (5.44) as it must read, `Cov θ̂ = (εᵀε / (N n_y))·(JᵀJ)⁻¹` with `J = D_θ ε` (the print
//! has `[Dε][Dε]ᵀ`, the transposed product: spec test 39).
//!
//! Choices the thesis leaves open (spec §10): the EKF starts at the first image's target pose mapped through `θ`
//! with the velocity of the first two images, position σ 1 cm, velocity σ 0.3 m/s, orientation σ 1°, and its
//! first [`GrayBoxOptions::burn_in_images`] images filter but do not enter the cost; the corner noise is the
//! target poses' residuals per degree of freedom; corners whose normalised innovation exceeds
//! [`GrayBoxOptions::outlier_sigma`] at the start are left out of every evaluation (a fixed set keeps the cost
//! smooth in `θ`); the biases are constants, as in (6.4). Validation (Fig. 6.4, 6.5): the last
//! [`GrayBoxOptions::validation_fraction`] of the images is held out, and [`Validation`] gives the moments of its
//! normalised innovations and the autocorrelation of the per-image series against its 99 % lines.

use nalgebra::{DMatrix, Isometry3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};

use super::camera_imu::{self, CamImuError, CamImuOptions, CamImuResult, ImuNoise, Recording};
use crate::lie::so3;

mod filter;
use filter::{prepare, too_little, Problem};

/// Parameters: rotation increment (3), lever arm (3), gyro bias (3), accelerometer bias (3), gravity (3), `t_d`.
pub const N_THETA: usize = 16;
type Theta = SVector<f64, N_THETA>;

/// The calibration parameters (6.4) and the time offset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CamImuParams {
    /// `p_imu = T·p_cam`: rotation `R^{bc}` and the camera centre `c^b` in the IMU frame.
    pub imu_from_cam: Isometry3<f64>,
    /// Gyro bias `δ_ω`, rad/s.
    pub gyro_bias_rps: Vector3<f64>,
    /// Accelerometer bias `δ_a`, m/s².
    pub accel_bias_mps2: Vector3<f64>,
    /// Gravity in the target frame `g^e`, m/s².
    pub gravity_target_mps2: Vector3<f64>,
    /// `t_imu = t_cam + t_d`, s.
    pub time_offset_s: f64,
}

impl From<&CamImuResult> for CamImuParams {
    fn from(r: &CamImuResult) -> Self {
        Self {
            imu_from_cam: r.imu_from_cam,
            gyro_bias_rps: r.gyro_bias_rps,
            accel_bias_mps2: r.accel_bias_mps2,
            gravity_target_mps2: r.gravity_target_mps2,
            time_offset_s: r.time_offset_s,
        }
    }
}

/// Settings of [`refine`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GrayBoxOptions {
    /// Levenberg–Marquardt iterations at most. Default 20.
    pub max_iterations: usize,
    /// Estimate `t_d` (else it stays at the start's value). Default true.
    pub estimate_time_offset: bool,
    /// The last fraction of the images (by count) held out for validation, in [0, 0.9]. Default 0.2.
    pub validation_fraction: f64,
    /// Corner noise per axis, px; `None`: the target poses' residuals per degree of freedom.
    pub pixel_sigma_px: Option<f64>,
    /// Corners whose normalised innovation at the start exceeds this are left out. Default 5.
    pub outlier_sigma: f64,
    /// Images that filter but do not enter the cost at the start. Default 10.
    pub burn_in_images: usize,
    /// The IMU noise; `None`: the recording's (`imu.yaml`).
    pub imu_noise: Option<ImuNoise>,
    /// A factor on the IMU noise densities. `None` (default): the one of [`NOISE_SCALES`] under which the
    /// held-out images are most likely (1 when nothing is held out). Real IMUs have errors beside the white noise
    /// of their data sheet (scale factors, misalignment, bias drift), which the filter must absorb.
    pub imu_noise_scale: Option<f64>,
    /// Relative decrease of the cost below which the iterations stop. Default 1e-7.
    pub tolerance: f64,
    /// Lags of the validation autocorrelation. Default 20.
    pub autocorrelation_lags: usize,
    /// Threads for the Jacobian's columns; 0: the machine's parallelism. Default 0.
    pub threads: usize,
    /// Settings of the target poses (and of the closed forms when [`calibrate`] starts from them).
    pub closed_form: CamImuOptions,
}

impl Default for GrayBoxOptions {
    fn default() -> Self {
        Self {
            max_iterations: 20,
            estimate_time_offset: true,
            validation_fraction: 0.2,
            pixel_sigma_px: None,
            outlier_sigma: 5.0,
            burn_in_images: 10,
            imu_noise: None,
            imu_noise_scale: None,
            tolerance: 1e-7,
            autocorrelation_lags: 20,
            threads: 0,
            closed_form: CamImuOptions::default(),
        }
    }
}

/// The held-out images' normalised innovations (Fig. 6.4: ≈ N(0, 1); Fig. 6.5: white).
#[derive(Debug, Clone, PartialEq)]
pub struct Validation {
    /// Every normalised innovation of the validation images, in order.
    pub normalised: Vec<f64>,
    /// Their mean and standard deviation.
    pub mean: f64,
    /// Standard deviation (1 for a model that fits).
    pub std: f64,
    /// Fraction beyond ±2.576 (0.01 for a model that fits).
    pub outside99_fraction: f64,
    /// Autocorrelation of the per-image series `s_k = Σ_j ε_{k,j} / √n_k` at lags 1, 2, …
    pub autocorrelation: Vec<f64>,
    /// The 99 % lines of a white series, ±2.576/√K for K images.
    pub autocorrelation_bound99: f64,
    /// Lags whose autocorrelation lies outside the 99 % lines.
    pub lags_outside: usize,
    /// Images in the series.
    pub images: usize,
    /// The predictor's negative log-likelihood per scalar, `½(ε² + ln s + ln 2π)` averaged (5.41): lower is a
    /// better model of the held-out data.
    pub nll_per_row: f64,
}

/// The estimate, its covariance (5.44) and a correlation-robust one, and its validation.
#[derive(Debug, Clone, PartialEq)]
pub struct GrayBoxResult {
    /// The estimated parameters.
    pub params: CamImuParams,
    /// Standard deviation of the rotation error (rotation vector, right perturbation of `R^{bc}`), rad.
    pub rotation_std_rad: Vector3<f64>,
    /// Standard deviation of the lever arm, m.
    pub lever_arm_std_m: Vector3<f64>,
    /// Standard deviation of `t_d`, s (NaN when not estimated).
    pub time_offset_std_s: f64,
    /// Standard deviations of the gyro bias, accelerometer bias and gravity.
    pub gyro_bias_std_rps: Vector3<f64>,
    /// Accelerometer bias σ, m/s².
    pub accel_bias_std_mps2: Vector3<f64>,
    /// Gravity σ, m/s².
    pub gravity_std_mps2: Vector3<f64>,
    /// (5.44) over `(δφ, c^b, δ_ω, δ_a, g^e, t_d)` (15 × 15 when `t_d` is not estimated): right when the
    /// innovations are white.
    pub covariance: DMatrix<f64>,
    /// The same allowing for correlation of the innovations between images (Newey–West sandwich); the standard
    /// deviations above are its.
    pub covariance_robust: DMatrix<f64>,
    /// Its bandwidth, images.
    pub bandwidth_images: usize,
    /// Levenberg–Marquardt iterations taken.
    pub iterations: usize,
    /// `εᵀε / (N n_y)` at the start and at the estimate (≈ 1 when the noise model fits).
    pub cost_start: f64,
    /// At the estimate.
    pub cost_final: f64,
    /// Images in the estimation part, in the validation part, and all with a target pose.
    pub estimation_images: usize,
    /// Validation images.
    pub validation_images: usize,
    /// Scalar innovations in the cost (`N n_y`).
    pub rows: usize,
    /// Corners left out as outliers: `(image stamp t_ns, index in its CornerFrame)`.
    pub outlier_corners: Vec<(i64, usize)>,
    /// The corner noise used, px per axis.
    pub pixel_sigma_px: f64,
    /// The factor on the IMU noise densities used.
    pub imu_noise_scale: f64,
    /// `(scale, held-out negative log-likelihood per scalar)` of each scale tried (empty when it was fixed).
    pub noise_scale_nll: Vec<(f64, f64)>,
    /// The validation (None when `validation_fraction` is 0).
    pub validation: Option<Validation>,
}

/// Finite-difference steps of the parameters (rad, m, rad/s, m/s², m/s², s).
const STEPS: [f64; N_THETA] =
    [1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-7, 1e-7, 1e-7, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6];

fn pack(p: &CamImuParams) -> Theta {
    let mut x = Theta::zeros();
    let put = |x: &mut Theta, k: usize, v: &Vector3<f64>| x.fixed_rows_mut::<3>(k).copy_from(v);
    put(&mut x, 3, &p.imu_from_cam.translation.vector);
    put(&mut x, 6, &p.gyro_bias_rps);
    put(&mut x, 9, &p.accel_bias_mps2);
    put(&mut x, 12, &p.gravity_target_mps2);
    x[15] = p.time_offset_s;
    x
}

fn params(r_bc0: &UnitQuaternion<f64>, x: &Theta) -> CamImuParams {
    let v = |k: usize| Vector3::new(x[k], x[k + 1], x[k + 2]);
    CamImuParams {
        imu_from_cam: Isometry3::from_parts(Translation3::from(v(3)), r_bc0 * so3::exp(&v(0))),
        gyro_bias_rps: v(6),
        accel_bias_mps2: v(9),
        gravity_target_mps2: v(12),
        time_offset_s: x[15],
    }
}

/// `D_θ ε` by forward differences over the free parameters, the columns split over threads.
fn jacobian(
    prob: &Problem<'_>,
    r_bc0: &UnitQuaternion<f64>,
    x: &Theta,
    eps0: &[f64],
    (from, end): (usize, usize),
    free: usize,
    threads: usize,
) -> Option<DMatrix<f64>> {
    let columns: Vec<usize> = (0..free).collect();
    let per = free.div_ceil(threads.max(1));
    type Columns = Vec<(usize, Vec<f64>)>;
    let results: Vec<Option<Columns>> = std::thread::scope(|s| {
        let handles: Vec<_> = columns
            .chunks(per)
            .map(|chunk| {
                s.spawn(move || {
                    let mut out = Vec::new();
                    for &j in chunk {
                        let mut xj = *x;
                        xj[j] += STEPS[j];
                        let mut eps = Vec::with_capacity(eps0.len());
                        if prob.run(r_bc0, &xj, from, end, &mut eps, None).is_none() || eps.len() != eps0.len() {
                            return None;
                        }
                        let col = eps.iter().zip(eps0).map(|(a, b)| (a - b) / STEPS[j]).collect();
                        out.push((j, col));
                    }
                    Some(out)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().ok().flatten()).collect()
    });
    let mut jac = DMatrix::zeros(eps0.len(), free);
    for chunk in results {
        for (j, col) in chunk? {
            jac.column_mut(j).copy_from_slice(&col);
        }
    }
    Some(jac)
}

/// `½(ε² + ln s + ln 2π)` averaged over the innovations, `log_s` the sum of their `ln s` (5.41).
fn nll_per_row(eps: &[f64], log_s: f64) -> f64 {
    let n = eps.len().max(1) as f64;
    0.5 * (eps.iter().map(|e| e * e).sum::<f64>() + log_s) / n + 0.5 * (2.0 * std::f64::consts::PI).ln()
}

/// The per-image series `s_k = Σ_j ε_{k,j} / √n_k` and its autocorrelation at lags `1..=lags`.
fn autocorrelation(eps: &[f64], spans: &[(usize, usize)], lags: usize) -> (Vec<f64>, usize) {
    let series: Vec<f64> =
        spans.iter().filter(|s| s.1 > 0).map(|&(a, c)| eps[a..a + c].iter().sum::<f64>() / (c as f64).sqrt()).collect();
    let k = series.len();
    let m = series.iter().sum::<f64>() / k.max(1) as f64;
    let c0: f64 = series.iter().map(|s| (s - m).powi(2)).sum();
    let rho = (1..=lags.min(k.saturating_sub(1)))
        .map(|l| series.windows(l + 1).map(|w| (w[0] - m) * (w[l] - m)).sum::<f64>() / c0.max(f64::MIN_POSITIVE))
        .collect();
    (rho, k)
}

/// Validation statistics of normalised innovations, `spans` giving each image's `(start, count)`.
fn validation(eps: &[f64], spans: &[(usize, usize)], log_s: f64, lags: usize) -> Validation {
    let n = eps.len().max(1) as f64;
    let mean = eps.iter().sum::<f64>() / n;
    let std = (eps.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
    let outside = eps.iter().filter(|e| e.abs() > 2.5758).count() as f64 / n;
    let (autocorrelation, k) = autocorrelation(eps, spans, lags);
    let bound = 2.5758 / (k.max(1) as f64).sqrt();
    Validation {
        normalised: eps.to_vec(),
        mean,
        std,
        outside99_fraction: outside,
        lags_outside: autocorrelation.iter().filter(|r| r.abs() > bound).count(),
        autocorrelation,
        autocorrelation_bound99: bound,
        images: k,
        nll_per_row: nll_per_row(eps, log_s),
    }
}

/// The validation of `params` on the last `options.validation_fraction` of the images (the filter runs through
/// the rest first), with the corners `outliers` left out ([`GrayBoxResult::outlier_corners`]): Fig. 6.4's test of
/// a calibration, for the estimate or for any other.
pub fn validate(
    rec: &Recording,
    params: &CamImuParams,
    options: &GrayBoxOptions,
    outliers: &[(i64, usize)],
) -> Result<Validation, CamImuError> {
    let (mut prob, _) = prepare(rec, options, params.time_offset_s, outliers)?;
    prob.set_noise_scale(options.imu_noise_scale.unwrap_or(1.0));
    let n = prob.frames.len();
    let from = n - ((n as f64 * options.validation_fraction.clamp(0.0, 0.9)).round() as usize).max(1);
    let (mut eps, mut spans) = (Vec::new(), Vec::new());
    let x = pack(params);
    let log_s = prob
        .run(&params.imu_from_cam.rotation, &x, from, n, &mut eps, Some(&mut spans))
        .ok_or_else(|| too_little("the filter left the IMU span or diverged"))?;
    Ok(validation(&eps, &spans, log_s, options.autocorrelation_lags))
}

/// The scales of the IMU noise densities tried when [`GrayBoxOptions::imu_noise_scale`] is `None`.
pub const NOISE_SCALES: [f64; 7] = [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0];

/// A Levenberg–Marquardt solution.
struct Fit {
    r_bc0: UnitQuaternion<f64>,
    x: Theta,
    cost: f64,
    /// The normalised innovations at the estimate.
    eps: Vec<f64>,
    jac: DMatrix<f64>,
    iterations: usize,
}

/// Minimises `εᵀε` over images `span` from `(r_bc0, x)`; the Jacobian of the result is at the estimate.
fn levenberg_marquardt(
    prob: &Problem<'_>,
    mut r_bc0: UnitQuaternion<f64>,
    mut x: Theta,
    span: (usize, usize),
    free: usize,
    threads: usize,
    options: &GrayBoxOptions,
) -> Result<Fit, CamImuError> {
    let eval = |r0: &UnitQuaternion<f64>, x: &Theta| {
        let mut e = Vec::new();
        prob.run(r0, x, span.0, span.1, &mut e, None).map(|_| e)
    };
    let sq = |e: &[f64]| e.iter().map(|v| v * v).sum::<f64>();
    let mut eps = eval(&r_bc0, &x).ok_or_else(diverged)?;
    let mut cost = sq(&eps);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let mut jac = jacobian(prob, &r_bc0, &x, &eps, span, free, threads).ok_or_else(diverged)?;
    while iterations < options.max_iterations {
        iterations += 1;
        let a = jac.transpose() * &jac;
        let g = jac.transpose() * nalgebra::DVector::from_column_slice(&eps);
        let mut accepted = false;
        while lambda < 1e10 {
            let mut damped = a.clone();
            for i in 0..free {
                damped[(i, i)] += lambda * a[(i, i)].max(1e-12);
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&(-&g))) else {
                lambda *= 10.0;
                continue;
            };
            let mut x_try = x;
            for i in 0..free {
                x_try[i] += step[i];
            }
            match eval(&r_bc0, &x_try) {
                Some(e) if sq(&e) < cost => {
                    let decrease = (cost - sq(&e)) / cost;
                    cost = sq(&e);
                    eps = e;
                    // Re-base the rotation: the increment is a right perturbation of the current estimate.
                    r_bc0 *= so3::exp(&Vector3::new(x_try[0], x_try[1], x_try[2]));
                    x = x_try;
                    x.fixed_rows_mut::<3>(0).fill(0.0);
                    lambda = (lambda * 0.3).max(1e-9);
                    accepted = decrease > options.tolerance;
                    break;
                }
                _ => lambda *= 10.0,
            }
        }
        if !accepted {
            break;
        }
        jac = jacobian(prob, &r_bc0, &x, &eps, span, free, threads).ok_or_else(diverged)?;
    }
    Ok(Fit { r_bc0, x, cost, eps, jac, iterations })
}

fn diverged() -> CamImuError {
    too_little("the filter left the IMU span or diverged (a poor start?)")
}

/// Algorithm 6.2 from `start` (steps 4–5): Levenberg–Marquardt with every corner; the corners beyond
/// [`GrayBoxOptions::outlier_sigma`] at that estimate left out; the IMU noise scale chosen by the held-out
/// likelihood (unless fixed); Levenberg–Marquardt again; the covariance (5.44) and the validation.
pub fn refine(rec: &Recording, start: &CamImuParams, options: &GrayBoxOptions) -> Result<GrayBoxResult, CamImuError> {
    if !(pack(start).iter().all(|v| v.is_finite()) && start.imu_from_cam.rotation.coords.iter().all(|v| v.is_finite()))
    {
        return Err(too_little("the start is not finite"));
    }
    let (mut prob, sigma_px) = prepare(rec, options, start.time_offset_s, &[])?;
    let n_img = prob.frames.len();
    let n_val = (n_img as f64 * options.validation_fraction.clamp(0.0, 0.9)).round() as usize;
    let n_est = n_img - n_val;
    if n_est < options.burn_in_images + 20 {
        return Err(too_little(format!("only {n_est} estimation images")));
    }
    let span = (options.burn_in_images, n_est);
    let free = if options.estimate_time_offset { N_THETA } else { N_THETA - 1 };
    let threads = match options.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    };
    let auto_scale = options.imu_noise_scale.is_none() && n_val > 0;
    let scale = options.imu_noise_scale.unwrap_or(if auto_scale { 10.0 } else { 1.0 });
    if !(scale.is_finite() && scale > 0.0) {
        return Err(too_little(format!("the IMU noise scale {scale} is not positive")));
    }
    prob.set_noise_scale(scale);
    let (r0, x0) = (start.imu_from_cam.rotation, pack(start));
    let mut eps = Vec::new();
    prob.run(&r0, &x0, span.0, span.1, &mut eps, None).ok_or_else(diverged)?;
    let cost_start = eps.iter().map(|e| e * e).sum::<f64>() / eps.len().max(1) as f64;
    // 1. Every corner.
    let fit = levenberg_marquardt(&prob, r0, x0, span, free, threads, options)?;
    // 2. Outliers at that estimate, fixed from here on.
    let mut spans = Vec::new();
    prob.run(&fit.r_bc0, &fit.x, 0, n_img, &mut eps, Some(&mut spans)).ok_or_else(diverged)?;
    let mut outlier_corners = Vec::new();
    for (k, &(first, _)) in spans.iter().enumerate() {
        let mut row = first;
        for j in 0..prob.frames[k].points.len() {
            if !prob.inlier[k][j] {
                continue;
            }
            if eps[row].abs() > options.outlier_sigma || eps[row + 1].abs() > options.outlier_sigma {
                prob.inlier[k][j] = false;
                outlier_corners.push((prob.frames[k].t_ns, j));
            }
            row += 2;
        }
    }
    // 3. The noise scale by the held-out likelihood at that estimate.
    let mut scale_nll = Vec::new();
    let mut best = (scale, f64::INFINITY);
    if auto_scale {
        for s in NOISE_SCALES {
            prob.set_noise_scale(s);
            let mut sp = Vec::new();
            if let Some(log_s) = prob.run(&fit.r_bc0, &fit.x, n_est, n_img, &mut eps, Some(&mut sp)) {
                let nll = nll_per_row(&eps, log_s);
                scale_nll.push((s, nll));
                if nll < best.1 {
                    best = (s, nll);
                }
            }
        }
    }
    prob.set_noise_scale(best.0);
    // 4. Again, without the outliers and with that noise.
    let fit = levenberg_marquardt(&prob, fit.r_bc0, fit.x, span, free, threads, options)?;
    // (5.44), with J at the estimate.
    let sigma2 = fit.cost / fit.eps.len() as f64;
    let a_inv =
        (fit.jac.transpose() * &fit.jac).try_inverse().ok_or(CamImuError::Hol(super::hol::HolError::Unobservable))?;
    let covariance = &a_inv * sigma2;
    // The sandwich A⁻¹BA⁻¹ with B the long-run covariance of the per-image scores J_kᵀε_k (Newey–West, Bartlett
    // weights, Andrews' AR(1) bandwidth from the per-image series' lag-1 autocorrelation): (5.44) assumes white
    // innovations, and a real recording's are not (slowly varying corner biases, IMU errors beside white noise).
    // Each image of the estimation part has two rows per inlier corner in the fit's innovations.
    let mut est_spans = Vec::with_capacity(span.1 - span.0);
    let mut row = 0;
    for inlier in &prob.inlier[span.0..span.1] {
        let count = 2 * inlier.iter().filter(|&&keep| keep).count();
        est_spans.push((row, count));
        row += count;
    }
    let eps = &fit.eps;
    let rho = autocorrelation(eps, &est_spans, 1).0.first().copied().unwrap_or(0.0).clamp(-0.99, 0.99);
    let alpha = 4.0 * rho * rho / ((1.0 - rho).powi(2) * (1.0 + rho).powi(2));
    let bandwidth = ((1.1447 * (alpha * est_spans.len() as f64).cbrt()).ceil() as usize).min(est_spans.len() / 4);
    // Unused parameters (t_d when fixed) have zero scores.
    let scores: Vec<SVector<f64, N_THETA>> = est_spans
        .iter()
        .map(|&(a, c)| {
            let mut g = SVector::<f64, N_THETA>::zeros();
            for (r, e) in eps.iter().enumerate().skip(a).take(c) {
                for j in 0..free {
                    g[j] += fit.jac[(r, j)] * e;
                }
            }
            g
        })
        .collect();
    let mut long_run = SMatrix::<f64, N_THETA, N_THETA>::zeros();
    for lag in 0..=bandwidth {
        let w = if lag == 0 { 1.0 } else { 1.0 - lag as f64 / (bandwidth + 1) as f64 };
        for k in lag..scores.len() {
            let outer = scores[k] * scores[k - lag].transpose();
            long_run += if lag == 0 { outer } else { (outer + outer.transpose()) * w };
        }
    }
    let meat = DMatrix::from_fn(free, free, |i, j| long_run[(i, j)]);
    let covariance_robust = &a_inv * meat * &a_inv;

    let sd = |k: usize| {
        Vector3::new(covariance_robust[(k, k)], covariance_robust[(k + 1, k + 1)], covariance_robust[(k + 2, k + 2)])
            .map(f64::sqrt)
    };
    let validation = (n_val > 0)
        .then(|| {
            let (mut e, mut sp) = (Vec::new(), Vec::new());
            let log_s = prob.run(&fit.r_bc0, &fit.x, n_est, n_img, &mut e, Some(&mut sp))?;
            Some(validation(&e, &sp, log_s, options.autocorrelation_lags))
        })
        .flatten();
    Ok(GrayBoxResult {
        params: params(&fit.r_bc0, &fit.x),
        rotation_std_rad: sd(0),
        lever_arm_std_m: sd(3),
        time_offset_std_s: if free == N_THETA { covariance_robust[(15, 15)].sqrt() } else { f64::NAN },
        gyro_bias_std_rps: sd(6),
        accel_bias_std_mps2: sd(9),
        gravity_std_mps2: sd(12),
        covariance,
        covariance_robust,
        bandwidth_images: bandwidth,
        iterations: fit.iterations,
        cost_start,
        cost_final: sigma2,
        estimation_images: n_est,
        validation_images: n_val,
        rows: fit.eps.len(),
        outlier_corners,
        pixel_sigma_px: sigma_px,
        imu_noise_scale: best.0,
        noise_scale_nll: scale_nll,
        validation,
    })
}

/// The closed forms ([`camera_imu::calibrate`]) and then Algorithm 6.2 from them.
pub fn calibrate(rec: &Recording, options: &GrayBoxOptions) -> Result<(CamImuResult, GrayBoxResult), CamImuError> {
    let closed = camera_imu::calibrate(rec, &options.closed_form)?;
    let refined = refine(rec, &CamImuParams::from(&closed), options)?;
    Ok((closed, refined))
}
