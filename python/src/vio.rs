//! `liefuse.vio`: the MSCKF (`liefuse::vio::run`, what `liefuse vio` runs) on a dataset folder or on arrays, and the
//! simulator (`liefuse::vio::sim`, what `liefuse sim-vio` runs).

use std::path::PathBuf;

use liefuse::imu::ImuSample;
use liefuse::nalgebra::{Isometry3, Vector3};
use liefuse::vio::files::{CameraConfig, Dataset, FileError};
use liefuse::vio::run::{self, RunOptions};
use liefuse::vio::{sim, spline};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArrayLike1, PyArrayLikeDyn, TypeMustMatch};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::rows3;

fn file_error(e: FileError) -> PyErr {
    match e.io.as_ref().map(std::io::Error::kind) {
        Some(std::io::ErrorKind::NotFound) => PyFileNotFoundError::new_err(e.to_string()),
        Some(_) => PyOSError::new_err(e.to_string()),
        None => PyValueError::new_err(e.to_string()),
    }
}

fn matrix_rows(m: &liefuse::nalgebra::Matrix4<f64>) -> [[f64; 4]; 4] {
    core::array::from_fn(|i| core::array::from_fn(|j| m[(i, j)]))
}

/// An `(N, K)` float64 array as rows of `K`.
fn rows<const K: usize>(name: &str, array: &PyArrayLikeDyn<'_, f64, AllowTypeChange>) -> PyResult<Vec<[f64; K]>> {
    let view = array.as_array();
    let shape = view.shape();
    if shape.len() != 2 || shape[1] != K {
        return Err(PyValueError::new_err(format!("{name} must have shape (N, {K}), got {shape:?}")));
    }
    Ok(view.rows().into_iter().map(|r| core::array::from_fn(|k| r[k])).collect())
}

/// A visual-inertial dataset: the IMU samples, the feature tracks per image, the camera and (optionally) the
/// ground truth, as the folder format of `liefuse vio` holds them.
#[pyclass(name = "VioDataset", module = "liefuse._liefuse")]
pub struct PyDataset {
    inner: Dataset,
    landmarks: Option<Vec<Vector3<f64>>>,
}

#[pymethods]
impl PyDataset {
    /// Reads a folder (imu.csv, features.csv, camera.yaml, groundtruth.csv when present).
    #[staticmethod]
    fn read(path: PathBuf) -> PyResult<Self> {
        Ok(Self { inner: Dataset::read(&path).map_err(file_error)?, landmarks: None })
    }

    /// A dataset from arrays, checked as the files are (module liefuse.vio documents the arguments).
    #[staticmethod]
    #[pyo3(signature = (imu_t_ns, gyr, acc, feature_t_ns, feature_id, feature_uv, camera, groundtruth_t_ns=None,
        groundtruth=None))]
    #[allow(clippy::too_many_arguments)]
    fn from_arrays(
        imu_t_ns: PyArrayLike1<'_, i64, TypeMustMatch>,
        gyr: PyArrayLikeDyn<'_, f64, AllowTypeChange>,
        acc: PyArrayLikeDyn<'_, f64, AllowTypeChange>,
        feature_t_ns: PyArrayLike1<'_, i64, TypeMustMatch>,
        feature_id: PyArrayLike1<'_, u64, AllowTypeChange>,
        feature_uv: PyArrayLikeDyn<'_, f64, AllowTypeChange>,
        camera: &Bound<'_, PyAny>,
        groundtruth_t_ns: Option<PyArrayLike1<'_, i64, TypeMustMatch>>,
        groundtruth: Option<PyArrayLikeDyn<'_, f64, AllowTypeChange>>,
    ) -> PyResult<Self> {
        let camera: CameraConfig = match camera.cast::<PyDataset>() {
            Ok(d) => d.borrow().inner.camera,
            Err(_) => {
                let path: PathBuf = camera.extract().map_err(|_| {
                    PyTypeError::new_err("camera must be the path of a camera.yaml or a VioDataset whose camera to use")
                })?;
                liefuse::vio::files::read_camera(&path).map_err(file_error)?
            }
        };
        let (t, gyr, acc) = (imu_t_ns.as_array(), rows3("gyr", &gyr)?, rows3("acc", &acc)?);
        if t.len() != gyr.len() || t.len() != acc.len() {
            return Err(PyValueError::new_err(format!(
                "imu_t_ns, gyr and acc must have the same length, got {}, {} and {}",
                t.len(),
                gyr.len(),
                acc.len()
            )));
        }
        let imu: Vec<ImuSample<f64>> =
            (0..t.len()).map(|k| ImuSample { t_ns: t[k], gyr_body_rps: gyr[k], acc_body_mps2: acc[k] }).collect();
        let (ft, fid, uv) = (feature_t_ns.as_array(), feature_id.as_array(), rows::<2>("feature_uv", &feature_uv)?);
        if ft.len() != fid.len() || ft.len() != uv.len() {
            return Err(PyValueError::new_err(format!(
                "feature_t_ns, feature_id and feature_uv must have the same length, got {}, {} and {}",
                ft.len(),
                fid.len(),
                uv.len()
            )));
        }
        let features: Vec<(i64, u64, f64, f64)> = (0..ft.len()).map(|k| (ft[k], fid[k], uv[k][0], uv[k][1])).collect();
        let truth: Option<Vec<(i64, [f64; 16])>> = match (groundtruth_t_ns, groundtruth) {
            (None, None) => None,
            (Some(t), Some(g)) => {
                let (t, g) = (t.as_array(), rows::<16>("groundtruth", &g)?);
                if t.len() != g.len() {
                    return Err(PyValueError::new_err("groundtruth_t_ns and groundtruth must have the same length"));
                }
                Some(t.iter().copied().zip(g).collect())
            }
            _ => return Err(PyValueError::new_err("give groundtruth_t_ns and groundtruth together")),
        };
        let inner = Dataset::from_arrays(&imu, &features, camera, truth.as_deref()).map_err(PyValueError::new_err)?;
        Ok(Self { inner, landmarks: None })
    }

    /// Writes the folder (imu.csv, features.csv, camera.yaml, groundtruth.csv), as `liefuse sim-vio` does.
    fn write(&self, path: PathBuf) -> PyResult<()> {
        self.inner.write(&path).map_err(file_error)
    }

    /// The IMU samples: a dict of t_ns (N,) int64, gyr (N, 3) rad/s, acc (N, 3) m/s².
    #[getter]
    fn imu<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let imu = &self.inner.imu;
        let d = PyDict::new(py);
        d.set_item("t_ns", imu.iter().map(|s| s.t_ns).collect::<Vec<_>>().into_pyarray(py))?;
        d.set_item("gyr", Array2::from_shape_fn((imu.len(), 3), |(i, j)| imu[i].gyr_body_rps[j]).into_pyarray(py))?;
        d.set_item("acc", Array2::from_shape_fn((imu.len(), 3), |(i, j)| imu[i].acc_body_mps2[j]).into_pyarray(py))?;
        Ok(d)
    }

    /// The feature observations, one row each: a dict of t_ns (M,) int64 (the image's camera-clock time),
    /// feature_id (M,) uint64, uv (M, 2) px.
    #[getter]
    fn features<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let obs: Vec<(i64, u64, f64, f64)> = self
            .inner
            .frames
            .iter()
            .flat_map(|f| f.observations.iter().map(move |o| (f.t_cam_ns, o.feature_id, o.uv_px.x, o.uv_px.y)))
            .collect();
        let d = PyDict::new(py);
        d.set_item("t_ns", obs.iter().map(|o| o.0).collect::<Vec<_>>().into_pyarray(py))?;
        d.set_item("feature_id", obs.iter().map(|o| o.1).collect::<Vec<_>>().into_pyarray(py))?;
        d.set_item(
            "uv",
            Array2::from_shape_fn((obs.len(), 2), |(i, j)| if j == 0 { obs[i].2 } else { obs[i].3 }).into_pyarray(py),
        )?;
        Ok(d)
    }

    /// The ground truth, or None: a dict of t_ns (K,) and state (K, 16): px py pz qw qx qy qz vx vy vz bgx bgy bgz
    /// bax bay baz (groundtruth.csv's columns after t_s).
    #[getter]
    fn groundtruth<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(gt) = &self.inner.groundtruth else { return Ok(None) };
        let state = |r: &liefuse::vio::files::GroundTruthRow| -> [f64; 16] {
            let (p, q) = (r.world_from_body.translation.vector, r.world_from_body.rotation.quaternion());
            let (v, bg, ba) = (r.vel_world_mps, r.gyro_bias_rps, r.accel_bias_mps2);
            [p.x, p.y, p.z, q.w, q.i, q.j, q.k, v.x, v.y, v.z, bg.x, bg.y, bg.z, ba.x, ba.y, ba.z]
        };
        let rows: Vec<[f64; 16]> = gt.iter().map(state).collect();
        let d = PyDict::new(py);
        d.set_item("t_ns", gt.iter().map(|r| r.t_ns).collect::<Vec<_>>().into_pyarray(py))?;
        d.set_item("state", Array2::from_shape_fn((rows.len(), 16), |(i, j)| rows[i][j]).into_pyarray(py))?;
        Ok(Some(d))
    }

    /// The camera: image size, intrinsics (fx fy cx cy), radial-tangential distortion (k1 k2 p1 p2), imu_from_cam
    /// (4, 4), time offset, pixel noise, IMU noise densities and gravity, as camera.yaml holds them.
    #[getter]
    fn camera<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = &self.inner.camera;
        let k = &c.camera;
        let d = PyDict::new(py);
        d.set_item("image_width", c.image_width)?;
        d.set_item("image_height", c.image_height)?;
        d.set_item("intrinsics", [k.fx, k.fy, k.cx, k.cy])?;
        d.set_item("distortion", k.distortion)?;
        d.set_item("imu_from_cam", matrix_rows(&c.imu_from_cam.to_homogeneous()))?;
        d.set_item("time_offset_s", c.time_offset_s)?;
        d.set_item("pixel_noise_px", c.pixel_noise_px)?;
        d.set_item("gyro_noise_density", c.imu.gyro_noise_density)?;
        d.set_item("accel_noise_density", c.imu.accel_noise_density)?;
        d.set_item("gyro_random_walk", c.imu.gyro_random_walk)?;
        d.set_item("accel_random_walk", c.imu.accel_random_walk)?;
        d.set_item("gravity_mps2", c.gravity_mps2)?;
        Ok(d)
    }

    /// The simulator's landmarks (L, 3) in the world frame (a feature id indexes them); None for a dataset read or
    /// built from arrays.
    #[getter]
    fn landmarks<'py>(&self, py: Python<'py>) -> Option<Bound<'py, numpy::PyArray2<f64>>> {
        self.landmarks.as_ref().map(|l| Array2::from_shape_fn((l.len(), 3), |(i, j)| l[i][j]).into_pyarray(py))
    }

    /// Images with observations.
    #[getter]
    fn frames(&self) -> usize {
        self.inner.frames.len()
    }

    fn __repr__(&self) -> String {
        let d = &self.inner;
        format!(
            "VioDataset({} IMU samples, {} frames, {} observations, ground truth: {})",
            d.imu.len(),
            d.frames.len(),
            d.frames.iter().map(|f| f.observations.len()).sum::<usize>(),
            d.groundtruth.as_ref().map_or("no".to_owned(), |g| format!("{} rows", g.len()))
        )
    }
}

/// Simulates a dataset (as `liefuse sim-vio`): `trajectory` a file of `t px py pz qx qy qz qw` lines or an (N, 8)
/// array of them; `rolling_shutter_s` a rolling shutter's readout time (row `v` at `t + (v/h − ½)·t_r`, which the
/// dataset's camera then states).
#[pyfunction]
#[pyo3(signature = (trajectory, seed=1, *, features_per_frame=100, pixel_noise_px=1.0, imu_rate_hz=400.0,
    camera_rate_hz=10.0, calibration_error=None, rolling_shutter_s=0.0))]
#[allow(clippy::too_many_arguments)]
pub fn simulate(
    py: Python<'_>,
    trajectory: &Bound<'_, PyAny>,
    seed: u64,
    features_per_frame: usize,
    pixel_noise_px: f64,
    imu_rate_hz: f64,
    camera_rate_hz: f64,
    calibration_error: Option<&str>,
    rolling_shutter_s: f64,
) -> PyResult<PyDataset> {
    let value_error = |e: spline::TrajectoryError| PyValueError::new_err(format!("trajectory: {e}"));
    let poses = match trajectory.extract::<PathBuf>() {
        Ok(path) => spline::read_trajectory(&path).map_err(|e| match &e.io {
            Some(io) if io.kind() == std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(e.to_string()),
            Some(_) => PyOSError::new_err(e.to_string()),
            None => value_error(e),
        })?,
        Err(_) => {
            let array: PyArrayLikeDyn<'_, f64, AllowTypeChange> = trajectory.extract()?;
            spline::trajectory_from_rows(&rows::<8>("trajectory", &array)?).map_err(value_error)?
        }
    };
    if !(pixel_noise_px > 0.0 && pixel_noise_px.is_finite()) {
        return Err(PyValueError::new_err("pixel_noise_px must be positive and finite"));
    }
    let mut config = sim::SimConfig { features_per_frame, imu_rate_hz, camera_rate_hz, ..sim::SimConfig::default() };
    config.camera.readout_time_s = rolling_shutter_s;
    config.camera.pixel_noise_px = pixel_noise_px;
    if let Some(which) = calibration_error {
        config.truth =
            Some(sim::SensorTruth::with_errors(&config.camera.camera, seed, which).map_err(PyValueError::new_err)?);
    }
    let s = py.detach(|| sim::simulate(&poses, &config, seed)).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(PyDataset { inner: s.dataset, landmarks: Some(s.landmarks) })
}

/// The default run options (RunOptions's serde form).
fn default_options(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let any = pythonize::pythonize(py, &RunOptions::default()).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(any.cast_into::<PyDict>()?)
}

/// The default options of `run_vio`, as a dict.
#[pyfunction]
pub fn vio_default_options(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    default_options(py)
}

/// Runs the MSCKF on a dataset with options (RunOptions's fields; an unknown one is a TypeError).
#[pyfunction]
#[pyo3(signature = (dataset, **options))]
pub fn run_vio<'py>(
    py: Python<'py>,
    dataset: &Bound<'py, PyDataset>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let options: RunOptions = match options {
        None => RunOptions::default(),
        Some(o) => {
            let known = default_options(py)?;
            for key in o.keys() {
                if !known.contains(&key)? {
                    return Err(PyTypeError::new_err(format!("vio.run got an unexpected option '{key}'")));
                }
            }
            pythonize::depythonize(o.as_any()).map_err(|e| PyValueError::new_err(format!("invalid option: {e}")))?
        }
    };
    let data = dataset.borrow();
    let inner: &Dataset = &data.inner;
    let result = py.detach(|| run::run(inner, &options)).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let n = result.estimates.len();
    let est = &result.estimates;
    let cal = &result.calibration;
    let v3 = |f: &dyn Fn(usize) -> Vector3<f64>| Array2::from_shape_fn((n, 3), |(i, j)| f(i)[j]).into_pyarray(py);
    let d = PyDict::new(py);
    d.set_item("t_ns", est.iter().map(|e| e.state.t_ns).collect::<Vec<_>>().into_pyarray(py))?;
    d.set_item("position", v3(&|i| est[i].state.world_from_body.translation.vector))?;
    let q = |i: usize| *est[i].state.world_from_body.rotation.quaternion();
    d.set_item(
        "quaternions",
        Array2::from_shape_fn((n, 4), |(i, j)| [q(i).w, q(i).i, q(i).j, q(i).k][j]).into_pyarray(py),
    )?;
    d.set_item("velocity", v3(&|i| est[i].state.vel_world_mps))?;
    d.set_item("gyro_bias", v3(&|i| est[i].state.gyro_bias_rps))?;
    d.set_item("accel_bias", v3(&|i| est[i].state.accel_bias_mps2))?;
    d.set_item("orientation_std", v3(&|i| est[i].orientation_std_rad))?;
    d.set_item("position_std", v3(&|i| est[i].position_std_m))?;
    d.set_item("imu_variance", Array2::from_shape_fn((n, 15), |(i, j)| cal[i].imu_variance[j]).into_pyarray(py))?;
    let pose = |c: &Isometry3<f64>| c.to_homogeneous();
    d.set_item(
        "imu_from_cam",
        Array3::from_shape_fn((n, 4, 4), |(i, r, c)| pose(&cal[i].imu_from_cam)[(r, c)]).into_pyarray(py),
    )?;
    d.set_item(
        "imu_from_cam_std",
        Array2::from_shape_fn((n, 6), |(i, j)| cal[i].imu_from_cam_std[j]).into_pyarray(py),
    )?;
    d.set_item("time_offset_s", Array1::from_iter(cal.iter().map(|c| c.time_offset_s)).into_pyarray(py))?;
    d.set_item("time_offset_std_s", Array1::from_iter(cal.iter().map(|c| c.time_offset_std_s)).into_pyarray(py))?;
    d.set_item("readout_time_s", Array1::from_iter(cal.iter().map(|c| c.readout_time_s)).into_pyarray(py))?;
    d.set_item("readout_time_std_s", Array1::from_iter(cal.iter().map(|c| c.readout_time_std_s)).into_pyarray(py))?;
    d.set_item("camera", Array2::from_shape_fn((n, 8), |(i, j)| cal[i].camera.params()[j]).into_pyarray(py))?;
    d.set_item("camera_std", Array2::from_shape_fn((n, 8), |(i, j)| cal[i].camera_std[j]).into_pyarray(py))?;
    d.set_item("imu_shape", Array2::from_shape_fn((n, 27), |(i, j)| cal[i].imu_shape[j]).into_pyarray(py))?;
    d.set_item("imu_shape_std", Array2::from_shape_fn((n, 27), |(i, j)| cal[i].imu_shape_std[j]).into_pyarray(py))?;
    d.set_item("update_ms", PyArray1::from_slice(py, &result.update_ms))?;
    let s = PyDict::new(py);
    s.set_item("frames", result.frames)?;
    s.set_item("start", result.start.to_string())?;
    if let Some(m) = &result.motion_start {
        let ms = PyDict::new(py);
        ms.set_item("t_ns", m.imu.t_ns)?;
        ms.set_item("images", m.images)?;
        ms.set_item("features", m.features)?;
        ms.set_item("rms_px", m.rms_px)?;
        ms.set_item("tilt_std_rad", m.tilt_std_rad)?;
        ms.set_item("velocity_std_mps", m.velocity_std_mps)?;
        ms.set_item("gyro_bias_std_rps", m.gyro_bias_std_rps)?;
        s.set_item("motion_start", ms)?;
    }
    s.set_item("position_rmse_m", result.position_rmse_m)?;
    s.set_item("orientation_rmse_deg", result.orientation_rmse_deg)?;
    s.set_item("nees_orientation", result.nees_orientation)?;
    s.set_item("nees_position", result.nees_position)?;
    s.set_item("update_ms_median", result.update_ms_median)?;
    s.set_item("update_ms_mean", result.update_ms_mean)?;
    s.set_item("update_ms_p99", result.update_ms_p99)?;
    s.set_item("update_ms_max", result.update_ms_max)?;
    s.set_item("tracks", result.stats.tracks)?;
    s.set_item("tracks_used", result.stats.used)?;
    s.set_item("tracks_not_triangulated", result.stats.not_triangulated)?;
    s.set_item("tracks_rejected", result.stats.rejected)?;
    s.set_item("zero_velocity_updates", result.zero_velocity_updates)?;
    s.set_item("iterated_updates", result.iterated_updates)?;
    s.set_item("time_offset_s", result.time_offset_s)?;
    s.set_item("imu_from_cam", matrix_rows(&result.imu_from_cam.to_homogeneous()))?;
    let p = &result.final_imu_covariance;
    s.set_item("final_imu_covariance", Array2::from_shape_fn((15, 15), |(i, j)| p[(i, j)]).into_pyarray(py))?;
    s.set_item("options", pythonize::pythonize(py, &options).map_err(|e| PyValueError::new_err(e.to_string()))?)?;
    d.set_item("summary", s)?;
    Ok(d)
}
