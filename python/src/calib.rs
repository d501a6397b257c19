//! Bindings of `liefuse::calib::axyb` (`solve_axyb` and `axyb_residuals` over (N, 4, 4) float64 arrays) and of
//! `liefuse::calib::camera_imu` (`camera_imu` on a recording folder, as `liefuse calib-cam-imu`).

use liefuse::calib::axyb::{self, AxybConfig, AxybSolution, Direction, Method};
use liefuse::nalgebra::{Isometry3, Matrix4};
use numpy::ndarray::Array2;
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLikeDyn};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A (4, 4) matrix from an ndarray view at `[k]` (or the whole array when it is 2-D).
fn matrix4(view: &numpy::ndarray::ArrayViewD<'_, f64>, k: Option<usize>) -> Matrix4<f64> {
    Matrix4::from_fn(|i, j| match k {
        Some(k) => view[[k, i, j]],
        None => view[[i, j]],
    })
}

/// (N, 4, 4) homogeneous matrices checked for rigidity.
fn poses(name: &str, array: &PyArrayLikeDyn<'_, f64, AllowTypeChange>) -> PyResult<Vec<Isometry3<f64>>> {
    let view = array.as_array();
    let shape = view.shape();
    if shape.len() != 3 || shape[1] != 4 || shape[2] != 4 {
        return Err(PyValueError::new_err(format!("{name} must have shape (N, 4, 4), got {shape:?}")));
    }
    (0..shape[0])
        .map(|k| {
            axyb::pose_from_matrix(&matrix4(&view, Some(k)))
                .map_err(|e| PyValueError::new_err(format!("{name}[{k}] is not a rigid motion: {e}")))
        })
        .collect()
}

/// One (4, 4) rigid motion.
fn pose(name: &str, array: &PyArrayLikeDyn<'_, f64, AllowTypeChange>) -> PyResult<Isometry3<f64>> {
    let view = array.as_array();
    if view.shape() != [4, 4] {
        return Err(PyValueError::new_err(format!("{name} must have shape (4, 4), got {:?}", view.shape())));
    }
    axyb::pose_from_matrix(&matrix4(&view, None))
        .map_err(|e| PyValueError::new_err(format!("{name} is not a rigid motion: {e}")))
}

fn homogeneous<'py>(py: Python<'py>, p: &Isometry3<f64>) -> Bound<'py, PyArray2<f64>> {
    let m = p.to_homogeneous();
    Array2::from_shape_fn((4, 4), |(i, j)| m[(i, j)]).into_pyarray(py)
}

fn apply_options(config: &mut AxybConfig<f64>, options: Option<&Bound<'_, PyDict>>) -> PyResult<()> {
    let Some(options) = options else { return Ok(()) };
    for (key, value) in options.iter() {
        let name: String = key.extract()?;
        match name.as_str() {
            "translation_weight" => config.translation_weight = value.extract()?,
            "estimate_translation_weight" => config.estimate_translation_weight = value.extract()?,
            "direction" => {
                config.direction = match value.extract::<String>()?.as_str() {
                    "newton" => Direction::Newton,
                    "steepest_descent" => Direction::SteepestDescent,
                    other => {
                        return Err(PyValueError::new_err(format!(
                            "direction must be 'newton' or 'steepest_descent', got {other:?}"
                        )))
                    }
                }
            }
            "max_iterations" => config.max_iterations = value.extract()?,
            "newton_polish" => config.newton_polish = value.extract()?,
            "step_tolerance_rad" => config.step_tolerance_rad = value.extract()?,
            "min_axis_spread" => config.min_axis_spread = value.extract()?,
            "seed" => config.global.seed = value.extract()?,
            "batch_size" => config.global.batch_size = value.extract()?,
            "max_samples" => config.global.max_samples = value.extract()?,
            "expected_minima_slack" => config.global.expected_minima_slack = value.extract()?,
            "unobserved_basin_fraction" => config.global.unobserved_basin_fraction = value.extract()?,
            "same_minimum_rad" => config.global.same_minimum_rad = value.extract()?,
            "dual_certificate" => config.global.dual_certificate = value.extract()?,
            other => {
                return Err(PyTypeError::new_err(format!("solve_axyb() got an unexpected keyword argument '{other}'")))
            }
        }
    }
    Ok(())
}

/// What `solve_axyb` found, beside X and Y.
#[pyclass(name = "AxybResult", module = "liefuse._liefuse", frozen)]
pub struct PyAxybResult {
    inner: AxybSolution<f64>,
}

#[pymethods]
impl PyAxybResult {
    /// X of A_i X = Y B_i, (4, 4).
    #[getter(X)]
    fn x<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        homogeneous(py, &self.inner.x)
    }
    /// Y of A_i X = Y B_i, (4, 4).
    #[getter(Y)]
    fn y<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        homogeneous(py, &self.inner.y)
    }
    /// 1/2 sum ||A_i X - Y B_i||^2 (Frobenius rotation part + translation_weight * squared translation).
    #[getter]
    fn cost(&self) -> f64 {
        self.inner.cost
    }
    /// The weight zeta of translation errors in the final solve (given, or estimated from the residuals).
    #[getter]
    fn translation_weight(&self) -> f64 {
        self.inner.translation_weight
    }
    /// Iterations of the local descent that ended at the solution.
    #[getter]
    fn iterations(&self) -> usize {
        self.inner.iterations
    }
    /// Iterations of all local descents.
    #[getter]
    fn total_iterations(&self) -> usize {
        self.inner.total_iterations
    }
    /// Whether that descent met its step tolerance.
    #[getter]
    fn converged(&self) -> bool {
        self.inner.converged
    }
    /// 'local' or 'global'.
    #[getter]
    fn method(&self) -> &'static str {
        match self.inner.method {
            Method::Local => "local",
            Method::Global => "global",
        }
    }
    /// Uniform starts drawn by the global search.
    #[getter]
    fn samples(&self) -> usize {
        self.inner.samples
    }
    /// Distinct local minima they reached.
    #[getter]
    fn local_minima(&self) -> usize {
        self.inner.local_minima
    }
    /// Whether the global search stopped by its Bayesian rules (not its sample budget), or needed no sampling
    /// because its minimum is dual-certified.
    #[getter]
    fn certified(&self) -> bool {
        self.inner.certified
    }
    /// Whether the solution carries a certificate of global optimality by Lagrangian duality (global method).
    #[getter]
    fn dual_certified(&self) -> bool {
        self.inner.dual_certified
    }
    /// Cost reached by the local descent from the closed-form initial guess.
    #[getter]
    fn initial_guess_cost(&self) -> f64 {
        self.inner.initial_guess_cost
    }
    /// Whether the global search found a lower minimum than that local descent.
    #[getter]
    fn improved_on_initial_guess(&self) -> bool {
        self.inner.improved_on_initial_guess
    }
    /// How well the motion determines the rotations (0: all about one axis; 1: isotropic).
    #[getter]
    fn axis_spread(&self) -> f64 {
        self.inner.axis_spread
    }
    /// Eigenvalues of the Hessian of the reduced cost at the solution, ascending, (6,).
    #[getter]
    fn hessian_eigenvalues<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.hessian_eigenvalues.as_slice())
    }
    /// Mean rotation residual on the pairs, rad (Kang 2018 Eq. (3.6.22)).
    #[getter]
    fn mean_rotation_residual_rad(&self) -> f64 {
        self.inner.residuals.mean_rotation_rad
    }
    /// Mean translation residual on the pairs, input length unit (Eq. (3.6.23)).
    #[getter]
    fn mean_translation_residual(&self) -> f64 {
        self.inner.residuals.mean_translation
    }

    fn __repr__(&self) -> String {
        let s = &self.inner;
        format!(
            "AxybResult(method='{}', cost={:.6e}, certified={}, samples={}, local_minima={}, iterations={})",
            self.method(),
            s.cost,
            s.certified,
            s.samples,
            s.local_minima,
            s.iterations
        )
    }
}

/// `(X, Y, result)` as returned to Python.
type Solved<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, PyAxybResult);

/// Solves A_i X = Y B_i; see liefuse.calib.solve_axyb.
#[pyfunction]
#[pyo3(signature = (a, b, method="global", **options))]
pub fn solve_axyb<'py>(
    py: Python<'py>,
    a: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    b: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    method: &str,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Solved<'py>> {
    let method = match method {
        "global" => Method::Global,
        "local" => Method::Local,
        other => return Err(PyValueError::new_err(format!("method must be 'global' or 'local', got {other:?}"))),
    };
    let mut config = AxybConfig::default();
    apply_options(&mut config, options)?;
    let a = poses("A", &a)?;
    let b = poses("B", &b)?;
    let solution =
        py.detach(|| axyb::solve(&a, &b, method, &config)).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok((homogeneous(py, &solution.x), homogeneous(py, &solution.y), PyAxybResult { inner: solution }))
}

/// The validation errors (Kang 2018 Eqs. (3.6.22)-(3.6.23)) of X and Y on pairs: (mean rotation error in rad,
/// mean translation error).
#[pyfunction]
pub fn axyb_residuals<'py>(
    a: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    b: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    x: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    y: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
) -> PyResult<(f64, f64)> {
    let (a, b) = (poses("A", &a)?, poses("B", &b)?);
    if a.len() != b.len() || a.is_empty() {
        return Err(PyValueError::new_err(format!(
            "A and B must hold the same number (>= 1) of poses, got {} and {}",
            a.len(),
            b.len()
        )));
    }
    let (x, y) = (pose("X", &x)?, pose("Y", &y)?);
    let r = axyb::residuals(&a, &b, &x, &y);
    Ok((r.mean_rotation_rad, r.mean_translation))
}

/// Camera–IMU calibration from a recording folder (`liefuse calib-cam-imu`): a dict of the estimates and their
/// standard deviations and 99% intervals; with `method="gray-box"` also the closed forms' (`closed_form`) and the
/// refinement's details (`gray_box`, with the held-out validation).
#[pyfunction]
#[pyo3(signature = (path, *, method="gray-box", lever_arm_stride=4, accel_bias_prior_mps2=0.1, max_shift_s=0.03,
    max_rms_px=2.0, imu_noise_scale=None, validation_fraction=0.2, estimate_time_offset=true))]
#[allow(clippy::too_many_arguments)]
pub fn camera_imu<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
    method: &str,
    lever_arm_stride: usize,
    accel_bias_prior_mps2: f64,
    max_shift_s: f64,
    max_rms_px: f64,
    imu_noise_scale: Option<f64>,
    validation_fraction: f64,
    estimate_time_offset: bool,
) -> PyResult<Bound<'py, PyDict>> {
    use liefuse::calib::camera_imu::{calibrate, CamImuOptions, Recording};
    use liefuse::calib::gray_box::{refine, CamImuParams, GrayBoxOptions};
    let positive = |name: &str, v: f64| {
        if v > 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(PyValueError::new_err(format!("{name} must be positive and finite, got {v}")))
        }
    };
    positive("accel_bias_prior_mps2", accel_bias_prior_mps2)?;
    positive("max_shift_s", max_shift_s)?;
    positive("max_rms_px", max_rms_px)?;
    if let Some(s) = imu_noise_scale {
        positive("imu_noise_scale", s)?;
    }
    if !(0.0..=0.9).contains(&validation_fraction) {
        return Err(PyValueError::new_err(format!(
            "validation_fraction must lie in [0, 0.9], got {validation_fraction}"
        )));
    }
    if lever_arm_stride == 0 {
        return Err(PyValueError::new_err("lever_arm_stride must be at least 1"));
    }
    let gray_box = match method {
        "gray-box" => true,
        "closed-form" => false,
        other => {
            return Err(PyValueError::new_err(format!("method must be 'gray-box' or 'closed-form', got {other:?}")))
        }
    };
    let closed_options =
        CamImuOptions { lever_arm_stride, accel_bias_prior_mps2, max_shift_s, max_rms_px, ..CamImuOptions::default() };
    let options = GrayBoxOptions {
        imu_noise_scale,
        validation_fraction,
        estimate_time_offset,
        closed_form: closed_options,
        ..GrayBoxOptions::default()
    };
    let (closed, refined) = py.detach(|| {
        let rec = Recording::read(&path).map_err(|e| {
            if e.io.is_some() {
                pyo3::exceptions::PyOSError::new_err(e.to_string())
            } else {
                PyValueError::new_err(e.to_string())
            }
        })?;
        let closed = calibrate(&rec, &closed_options).map_err(|e| PyValueError::new_err(e.to_string()))?;
        let refined = if gray_box {
            Some(
                refine(&rec, &CamImuParams::from(&closed), &options)
                    .map_err(|e| PyValueError::new_err(format!("the gray-box refinement: {e}")))?,
            )
        } else {
            None
        };
        Ok::<_, PyErr>((closed, refined))
    })?;
    let z99 = 2.5758;
    let v3 = |v: liefuse::nalgebra::Vector3<f64>| PyArray1::from_slice(py, v.as_slice());
    let estimate = |imu_from_cam: &Isometry3<f64>,
                    rot: liefuse::nalgebra::Vector3<f64>,
                    lever: liefuse::nalgebra::Vector3<f64>,
                    t_d: f64,
                    t_d_std: f64|
     -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("imu_from_cam", homogeneous(py, imu_from_cam))?;
        d.set_item("rotation_std_rad", v3(rot))?;
        d.set_item("rotation_interval99_rad", v3(rot * z99))?;
        d.set_item("lever_arm_m", v3(imu_from_cam.translation.vector))?;
        d.set_item("lever_arm_std_m", v3(lever))?;
        d.set_item("lever_arm_interval99_m", v3(lever * z99))?;
        d.set_item("time_offset_s", t_d)?;
        d.set_item("time_offset_std_s", t_d_std)?;
        Ok(d)
    };
    let c = estimate(
        &closed.imu_from_cam,
        closed.rotation_std_rad,
        closed.lever_arm_std_m,
        closed.time_offset_s,
        closed.time_offset_std_s,
    )?;
    c.set_item("gyro_bias_rps", v3(closed.gyro_bias_rps))?;
    c.set_item("accel_bias_mps2", v3(closed.accel_bias_mps2))?;
    c.set_item("gravity_target_mps2", v3(closed.gravity_target_mps2))?;
    c.set_item("rate_pairs", closed.rate_pairs)?;
    c.set_item("rate_sigma_rps", closed.rate_sigma_rps)?;
    let d = match &refined {
        None => c.copy()?,
        Some(r) => {
            let d = estimate(
                &r.params.imu_from_cam,
                r.rotation_std_rad,
                r.lever_arm_std_m,
                r.params.time_offset_s,
                r.time_offset_std_s,
            )?;
            d.set_item("gyro_bias_rps", v3(r.params.gyro_bias_rps))?;
            d.set_item("accel_bias_mps2", v3(r.params.accel_bias_mps2))?;
            d.set_item("gravity_target_mps2", v3(r.params.gravity_target_mps2))?;
            let g = PyDict::new(py);
            let m = |m: &liefuse::nalgebra::DMatrix<f64>| {
                Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
            };
            g.set_item("covariance_544", m(&r.covariance))?;
            g.set_item("covariance_robust", m(&r.covariance_robust))?;
            g.set_item("bandwidth_images", r.bandwidth_images)?;
            g.set_item("iterations", r.iterations)?;
            g.set_item("cost_start", r.cost_start)?;
            g.set_item("cost_final", r.cost_final)?;
            g.set_item("estimation_images", r.estimation_images)?;
            g.set_item("validation_images", r.validation_images)?;
            g.set_item("innovations", r.rows)?;
            g.set_item("outlier_corners", r.outlier_corners.clone())?;
            g.set_item("pixel_sigma_px", r.pixel_sigma_px)?;
            g.set_item("imu_noise_scale", r.imu_noise_scale)?;
            g.set_item("noise_scale_nll", r.noise_scale_nll.clone())?;
            if let Some(v) = &r.validation {
                let vd = PyDict::new(py);
                vd.set_item("normalised", PyArray1::from_slice(py, &v.normalised))?;
                vd.set_item("mean", v.mean)?;
                vd.set_item("std", v.std)?;
                vd.set_item("outside99_fraction", v.outside99_fraction)?;
                vd.set_item("autocorrelation", PyArray1::from_slice(py, &v.autocorrelation))?;
                vd.set_item("autocorrelation_bound99", v.autocorrelation_bound99)?;
                vd.set_item("lags_outside", v.lags_outside)?;
                vd.set_item("images", v.images)?;
                vd.set_item("nll_per_row", v.nll_per_row)?;
                g.set_item("validation", vd)?;
            } else {
                g.set_item("validation", py.None())?;
            }
            d.set_item("gray_box", g)?;
            d
        }
    };
    d.set_item("method", method)?;
    d.set_item("closed_form", c)?;
    d.set_item("images", closed.images)?;
    d.set_item("images_used", closed.images_used)?;
    d.set_item("pose_rms_px", closed.pose_rms_px)?;
    d.set_item("rate_pairs", closed.rate_pairs)?;
    d.set_item("rate_sigma_rps", closed.rate_sigma_rps)?;
    Ok(d)
}
