//! Python bindings of liefuse: a thin pyo3 + numpy layer over the Rust API (`liefuse::attitude`,
//! `liefuse::calib::axyb`).
//!
//! Every function validates its input and raises `ValueError` (never panics); batch calls read C-contiguous input in place (other layouts are copied once),
//! release the GIL while filtering and return new numpy arrays.

use liefuse::attitude::{AttitudeConfig, AttitudeError, AttitudeFilter, UpdateReport, VectorUse};
use liefuse::imu::ImuSample;
use liefuse::nalgebra::{Matrix6, Vector3};
use numpy::ndarray::Array2;
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLike1, PyArrayLikeDyn, TypeMustMatch};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::borrow::Cow;

mod calib;
mod replay;
mod vio;
mod vision;

/// A `(N, 3)` float64 array copied into vectors, with the shape checked.
fn rows3(name: &str, array: &PyArrayLikeDyn<'_, f64, AllowTypeChange>) -> PyResult<Vec<Vector3<f64>>> {
    Ok(flat3(name, array)?.chunks_exact(3).map(Vector3::from_column_slice).collect())
}

/// A `(N, 3)` float64 array as `3N` numbers row after row, with the shape checked: borrowed when the array is
/// C-contiguous (what numpy makes by default), copied otherwise. Borrowing matters for the batch call: copying the
/// three inputs into fresh vectors cost a tenth of its time per sample (allocation and first-touch page faults).
fn flat3<'a>(name: &str, array: &'a PyArrayLikeDyn<'_, f64, AllowTypeChange>) -> PyResult<Cow<'a, [f64]>> {
    let view = array.as_array();
    let shape = view.shape();
    if shape.len() != 2 || shape[1] != 3 {
        return Err(PyValueError::new_err(format!("{name} must have shape (N, 3), got {shape:?}")));
    }
    match view.to_slice() {
        Some(flat) => Ok(Cow::Borrowed(flat)),
        None => Ok(Cow::Owned(view.iter().copied().collect())),
    }
}

/// Row `k` of a flat `(N, 3)` array.
fn row3(flat: &[f64], k: usize) -> Vector3<f64> {
    Vector3::from_column_slice(&flat[3 * k..3 * k + 3])
}

/// A length-3 vector, from a `(3,)` array.
fn vec3(name: &str, array: &PyArrayLikeDyn<'_, f64, AllowTypeChange>) -> PyResult<Vector3<f64>> {
    let view = array.as_array();
    if view.shape() != [3] {
        return Err(PyValueError::new_err(format!("{name} must have shape (3,), got {:?}", view.shape())));
    }
    Ok(Vector3::new(view[[0]], view[[1]], view[[2]]))
}

fn value_error(e: AttitudeError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// Every sensor use, in the order of the codes `liefuse.replay` returns (the name is `vector_use`'s).
const VECTOR_USES: [VectorUse; 9] = [
    VectorUse::Used,
    VectorUse::Absent,
    VectorUse::RejectedNorm,
    VectorUse::RejectedParallel,
    VectorUse::RejectedInnovation,
    VectorUse::NotUsable,
    VectorUse::Pending,
    VectorUse::RejectedFault,
    VectorUse::RejectedUnexplained,
];

fn vector_use(u: VectorUse) -> &'static str {
    match u {
        VectorUse::Used => "used",
        VectorUse::Absent => "absent",
        VectorUse::RejectedNorm => "rejected_norm",
        VectorUse::RejectedParallel => "rejected_parallel",
        VectorUse::RejectedInnovation => "rejected_innovation",
        VectorUse::NotUsable => "not_usable",
        VectorUse::Pending => "pending",
        VectorUse::RejectedFault => "rejected_fault",
        VectorUse::RejectedUnexplained => "rejected_unexplained",
    }
}

/// The options as a dict: the serde form of [`AttitudeConfig`] (so that its fields are listed only in the Rust
/// definition), with `rest_detection` a dict of its own or None and `mag_update` 'heading' or 'wahba'.
fn options_dict<'py>(py: Python<'py>, config: &AttitudeConfig<f64>) -> PyResult<Bound<'py, PyDict>> {
    let any = pythonize::pythonize(py, config).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(any.cast_into::<PyDict>()?)
}

/// The configuration from keyword options: every field the options leave out keeps its default (serde's
/// `default`), so does every field of a partial `rest_detection` dict. An unknown name is a `TypeError`, as for any
/// Python call; a value of the wrong type or out of range a `ValueError`.
fn config_from_options(caller: &str, options: Option<&Bound<'_, PyDict>>) -> PyResult<AttitudeConfig<f64>> {
    let Some(options) = options else { return Ok(AttitudeConfig::default()) };
    let known = options_dict(options.py(), &AttitudeConfig::default())?;
    for key in options.keys() {
        if !known.contains(&key)? {
            return Err(PyTypeError::new_err(format!("{caller} got an unexpected option '{key}'")));
        }
    }
    let config: AttitudeConfig<f64> =
        pythonize::depythonize(options.as_any()).map_err(|e| PyValueError::new_err(format!("invalid option: {e}")))?;
    config.validate().map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(config)
}

/// The attitude filter (intrinsic UKF on SO(3)×R³, Kang 2018) on the IMU's integer nanosecond clock.
#[pyclass(name = "AttitudeFilter", module = "liefuse._liefuse")]
struct PyAttitudeFilter {
    inner: AttitudeFilter<f64>,
    last_report: Option<UpdateReport<f64>>,
}

/// Checks a batch before any sample is processed, so that a bad value changes nothing: times strictly increasing,
/// every value finite, and the accelerometer and magnetometer rows non-zero.
fn check_batch(t_ns: &[i64], gyr: &[f64], acc: &[f64], mag: Option<&[f64]>) -> PyResult<()> {
    let rows = |flat: &[f64]| flat.len() / 3;
    if t_ns.len() != rows(gyr) || rows(acc) != rows(gyr) || mag.is_some_and(|m| rows(m) != rows(gyr)) {
        return Err(PyValueError::new_err(format!(
            "t_ns, gyr, acc and mag must have the same number of rows, got {}, {}, {} and {}",
            t_ns.len(),
            rows(gyr),
            rows(acc),
            mag.map_or("None".to_owned(), |m| rows(m).to_string())
        )));
    }
    if let Some(k) = t_ns.windows(2).position(|w| w[1] <= w[0]) {
        return Err(PyValueError::new_err(format!(
            "t_ns must increase strictly: t_ns[{}] = {} follows t_ns[{k}] = {}",
            k + 1,
            t_ns[k + 1],
            t_ns[k]
        )));
    }
    let check = |name: &str, flat: &[f64], nonzero: bool| -> PyResult<()> {
        // The common case in one branch-free pass; the loop below names the offending row.
        let fine = |r: &[f64]| {
            let finite = r[0].is_finite() & r[1].is_finite() & r[2].is_finite();
            finite & (!nonzero | (r[0] * r[0] + r[1] * r[1] + r[2] * r[2] != 0.0))
        };
        if flat.chunks_exact(3).fold(true, |ok, r| ok & fine(r)) {
            return Ok(());
        }
        for (k, r) in flat.chunks_exact(3).enumerate() {
            if !r.iter().all(|x| x.is_finite()) {
                return Err(PyValueError::new_err(format!("{name}[{k}] is not finite: {r:?}")));
            }
            if nonzero && r.iter().map(|x| x * x).sum::<f64>() == 0.0 {
                return Err(PyValueError::new_err(format!("{name}[{k}] is a zero vector")));
            }
        }
        Ok(())
    };
    check("gyr", gyr, false)?;
    check("acc", acc, true)?;
    if let Some(m) = mag {
        check("mag", m, true)?;
    }
    Ok(())
}

#[pymethods]
impl PyAttitudeFilter {
    #[new]
    #[pyo3(signature = (**options))]
    fn new(options: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let config = config_from_options("AttitudeFilter", options)?;
        let inner = AttitudeFilter::new(config).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(Self { inner, last_report: None })
    }

    /// The default options, as a dict.
    #[staticmethod]
    fn default_options(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
        options_dict(py, &AttitudeConfig::default())
    }

    /// The options in force, as a dict.
    #[getter]
    fn options<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        options_dict(py, self.inner.config())
    }

    /// The time of the estimate on the IMU clock, ns; None before initialisation.
    #[getter]
    fn t_ns(&self) -> Option<i64> {
        self.inner.state().map(|s| s.t_ns)
    }

    /// One sample: t_ns (int, ns), gyr (3,) rad/s, acc (3,) m/s², mag (3,) any unit or None.
    #[pyo3(signature = (t_ns, gyr, acc, mag=None))]
    fn update(
        &mut self,
        t_ns: i64,
        gyr: PyArrayLikeDyn<'_, f64, AllowTypeChange>,
        acc: PyArrayLikeDyn<'_, f64, AllowTypeChange>,
        mag: Option<PyArrayLikeDyn<'_, f64, AllowTypeChange>>,
    ) -> PyResult<()> {
        let gyr = vec3("gyr", &gyr)?;
        let acc = vec3("acc", &acc)?;
        let mag = mag.map(|m| vec3("mag", &m)).transpose()?;
        let sample = ImuSample { t_ns, gyr_body_rps: gyr, acc_body_mps2: acc };
        let report = self.inner.step(&sample, mag.as_ref()).map_err(value_error)?;
        self.last_report = Some(report);
        Ok(())
    }

    /// Many samples: t_ns (N,) int64, gyr and acc (N, 3), mag (N, 3) or None; returns the orientation after each
    /// sample as (N, 4) float64, w x y z (NaN rows before the filter initialised). Releases the GIL while
    /// filtering. With `offline=True` the orientations are those of the forward-backward smoother
    /// (`AttitudeFilter::smooth`), which uses the whole batch.
    #[pyo3(signature = (t_ns, gyr, acc, mag=None, offline=false))]
    fn update_batch<'py>(
        &mut self,
        py: Python<'py>,
        t_ns: PyArrayLike1<'py, i64, TypeMustMatch>,
        gyr: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
        acc: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
        mag: Option<PyArrayLikeDyn<'py, f64, AllowTypeChange>>,
        offline: bool,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (gyr, acc) = (flat3("gyr", &gyr)?, flat3("acc", &acc)?);
        let mag = mag.as_ref().map(|m| flat3("mag", m)).transpose()?;
        let t_view = t_ns.as_array();
        let t_ns: Cow<'_, [i64]> = t_view.as_slice().map_or_else(|| Cow::Owned(t_view.to_vec()), Cow::Borrowed);
        let (gyr, acc, mag) = (&*gyr, &*acc, mag.as_deref());
        check_batch(&t_ns, gyr, acc, mag)?;
        let n = t_ns.len();
        let filter = &mut self.inner;
        if offline {
            let samples: Vec<ImuSample<f64>> = (0..n)
                .map(|k| ImuSample { t_ns: t_ns[k], gyr_body_rps: row3(gyr, k), acc_body_mps2: row3(acc, k) })
                .collect();
            let mag: Option<Vec<Vector3<f64>>> = mag.map(|m| (0..n).map(|k| row3(m, k)).collect());
            let smoothed = py.detach(|| filter.smooth(&samples, mag.as_deref()));
            let smoothed = smoothed.map_err(|(k, e)| {
                PyValueError::new_err(format!("sample {k}: {e}; the filter keeps the state before it"))
            })?;
            let mut out = vec![f64::NAN; smoothed.len() * 4];
            for (row, s) in out.chunks_exact_mut(4).zip(&smoothed) {
                if let Some(s) = s {
                    let q = s.world_from_body.into_inner();
                    row.copy_from_slice(&[q.w, q.i, q.j, q.k]);
                }
            }
            let array =
                Array2::from_shape_vec((smoothed.len(), 4), out).map_err(|e| PyValueError::new_err(e.to_string()))?;
            return Ok(array.into_pyarray(py));
        }
        let (out, last, failure) = py.detach(|| {
            let mut out = vec![f64::NAN; n * 4];
            let mut last = None;
            for (k, row) in out.chunks_exact_mut(4).enumerate() {
                let sample = ImuSample { t_ns: t_ns[k], gyr_body_rps: row3(gyr, k), acc_body_mps2: row3(acc, k) };
                match filter.step(&sample, mag.map(|m| row3(m, k)).as_ref()) {
                    Ok(report) => last = Some(report),
                    Err(e) => return (out, last, Some((k, e))),
                }
                if let Some(s) = filter.state() {
                    row.copy_from_slice(&s.world_from_body_wxyz());
                }
            }
            (out, last, None)
        });
        if last.is_some() {
            self.last_report = last;
        }
        if let Some((k, e)) = failure {
            return Err(PyValueError::new_err(format!("sample {k}: {e}; the filter keeps the state before it")));
        }
        let n = out.len() / 4;
        let array = Array2::from_shape_vec((n, 4), out).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(array.into_pyarray(py))
    }

    /// Whether the filter has been initialised by a sample.
    #[getter]
    fn initialized(&self) -> bool {
        self.inner.is_initialized()
    }

    /// Orientation, body-to-ENU, w x y z, shape (4,); None before initialisation.
    #[getter]
    fn quat<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.inner.state().map(|s| PyArray1::from_slice(py, &s.world_from_body_wxyz()))
    }

    /// Gyroscope bias, rad/s, body frame, shape (3,); None before initialisation.
    #[getter]
    fn gyro_bias<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.inner.gyro_bias_rps().map(|b| PyArray1::from_slice(py, b.as_slice()))
    }

    /// Covariance of the error [δθ (world frame), δb_g], shape (6, 6); None before initialisation.
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        self.inner.state().map(|s| {
            let p: Matrix6<f64> = s.covariance;
            Array2::from_shape_fn((6, 6), |(i, j)| p[(i, j)]).into_pyarray(py)
        })
    }

    /// What the last update did: a dict with initialized, acc, mag, dof, innovation (3,), nis, gyro_clipped_axes,
    /// gyro_stuck, reset; None before any.
    #[getter]
    fn last_report<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(r) = self.last_report else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("initialized", r.initialized)?;
        d.set_item("acc", vector_use(r.acc))?;
        d.set_item("mag", vector_use(r.mag))?;
        d.set_item("dof", r.dof)?;
        d.set_item("innovation", PyArray1::from_slice(py, r.innovation.as_slice()))?;
        d.set_item("nis", r.nis)?;
        d.set_item("gyro_clipped_axes", r.gyro_clipped_axes)?;
        d.set_item("gyro_stuck", r.gyro_stuck)?;
        d.set_item("reset", r.reset)?;
        Ok(Some(d))
    }

    /// Forgets the state; the next sample initialises the filter again.
    fn reset(&mut self) {
        self.inner.reset();
        self.last_report = None;
    }

    fn __repr__(&self) -> String {
        format!("AttitudeFilter(t_ns={:?}, initialized={})", self.t_ns(), self.inner.is_initialized())
    }

    /// For pickle and copy: the options, the state and the last report as plain Python objects (their serde form),
    /// so that a filter shipped to another process (multiprocessing, concurrent.futures, Dask) continues there
    /// exactly as it would have here.
    fn __getstate__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let py_value = |e: pythonize::PythonizeError| PyValueError::new_err(e.to_string());
        d.set_item("options", options_dict(py, self.inner.config())?)?;
        d.set_item("state", pythonize::pythonize(py, &self.inner.state().copied()).map_err(py_value)?)?;
        d.set_item("last_report", pythonize::pythonize(py, &self.last_report).map_err(py_value)?)?;
        Ok(d)
    }

    /// Restores what [`__getstate__`] gave; a state that the filter would not accept is a `ValueError` and changes
    /// nothing.
    fn __setstate__(&mut self, state: &Bound<'_, PyDict>) -> PyResult<()> {
        let item = |key: &str| -> PyResult<Bound<'_, PyAny>> {
            state.get_item(key)?.ok_or_else(|| PyValueError::new_err(format!("the pickled filter has no '{key}'")))
        };
        let options = item("options")?;
        let config = config_from_options("AttitudeFilter", Some(options.cast::<PyDict>()?))?;
        let invalid = |e: pythonize::PythonizeError| PyValueError::new_err(format!("invalid pickled filter: {e}"));
        let filter_state: Option<liefuse::attitude::AttitudeState<f64>> =
            pythonize::depythonize(&item("state")?).map_err(invalid)?;
        let last_report: Option<UpdateReport<f64>> = pythonize::depythonize(&item("last_report")?).map_err(invalid)?;
        let inner = match filter_state {
            Some(s) => AttitudeFilter::with_state(config, s).map_err(value_error)?,
            None => AttitudeFilter::new(config).map_err(|e| PyValueError::new_err(e.to_string()))?,
        };
        self.inner = inner;
        self.last_report = last_report;
        Ok(())
    }
}

/// The compiled core of the `liefuse` package.
#[pymodule]
fn _liefuse(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyAttitudeFilter>()?;
    m.add_class::<calib::PyAxybResult>()?;
    m.add_function(wrap_pyfunction!(calib::solve_axyb, m)?)?;
    m.add_function(wrap_pyfunction!(calib::axyb_residuals, m)?)?;
    m.add_function(wrap_pyfunction!(calib::camera_imu, m)?)?;
    m.add_function(wrap_pyfunction!(replay::replay_log, m)?)?;
    m.add_function(wrap_pyfunction!(replay::vector_use_names, m)?)?;
    m.add_function(wrap_pyfunction!(replay::output_name, m)?)?;
    m.add_class::<vio::PyDataset>()?;
    m.add_class::<vision::PyTracker>()?;
    m.add_function(wrap_pyfunction!(vision::render_plane, m)?)?;
    m.add_function(wrap_pyfunction!(vision::reproject_plane, m)?)?;
    m.add_function(wrap_pyfunction!(vio::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(vio::run_vio, m)?)?;
    m.add_function(wrap_pyfunction!(vio::vio_default_options, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
