//! `liefuse.vision`: the front end's tracker (`liefuse::vision::Tracker`) on numpy images, and the renderer of a
//! textured plane with known geometry (`liefuse::vio::render::PlaneScene`) for tests and benchmarks.

use liefuse::camera::PinholeRadTan;
use liefuse::nalgebra::{Quaternion, UnitQuaternion, Vector2, Vector3};
use liefuse::vio::render::PlaneScene;
use liefuse::vision::{GrayImage, TrackReport, Tracker, TrackerConfig};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The most tracks a Python tracker holds.
const CAPACITY: usize = 1024;

fn camera_from(camera: (f64, f64, f64, f64), distortion: Option<[f64; 4]>) -> PinholeRadTan<f64> {
    let (fx, fy, cx, cy) = camera;
    PinholeRadTan { fx, fy, cx, cy, distortion: distortion.unwrap_or([0.0; 4]) }
}

fn quaternion(wxyz: [f64; 4], name: &str) -> PyResult<UnitQuaternion<f64>> {
    let q = Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
    let n = q.norm();
    if !(n.is_finite() && (n - 1.0).abs() < 1e-6) {
        return Err(PyValueError::new_err(format!("{name} must be a unit quaternion (w, x, y, z), norm {n}")));
    }
    Ok(UnitQuaternion::new_normalize(q))
}

fn report_dict<'py>(py: Python<'py>, r: &TrackReport) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("kept", r.kept)?;
    d.set_item("new", r.new)?;
    d.set_item("lost_out_of_image", r.lost_out_of_image)?;
    d.set_item("lost_no_match", r.lost_no_match)?;
    d.set_item("rejected_forward_backward", r.rejected_forward_backward)?;
    d.set_item("rejected_ransac", r.rejected_ransac)?;
    d.set_item("ransac_ran", r.ransac_ran)?;
    Ok(d)
}

/// The feature tracker (FAST-9 on a grid, pyramidal KLT, forward-backward check, two-point RANSAC on the gyro
/// rotation) for 8-bit grayscale images of one size.
#[pyclass(name = "Tracker", module = "liefuse._liefuse")]
pub struct PyTracker {
    inner: Tracker<Vec<u8>, CAPACITY>,
    last_report: Option<TrackReport>,
}

#[pymethods]
impl PyTracker {
    /// camera: (fx, fy, cx, cy) pixels; distortion: (k1, k2, p1, p2) or None; options: the fields of
    /// `TrackerConfig` (see `Tracker.default_options`).
    #[new]
    #[pyo3(signature = (camera, width, height, distortion=None, **options))]
    fn new(
        camera: (f64, f64, f64, f64),
        width: usize,
        height: usize,
        distortion: Option<[f64; 4]>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let camera = camera_from(camera, distortion).cast::<f32>();
        let mut config = TrackerConfig::new(camera, width, height);
        if let Some(options) = options {
            let py = options.py();
            let current = pythonize::pythonize(py, &config).map_err(|e| PyValueError::new_err(e.to_string()))?;
            let current = current.cast_into::<PyDict>()?;
            for (key, value) in options.iter() {
                let name: String = key.extract()?;
                if matches!(name.as_str(), "camera" | "width" | "height") || !current.contains(&key)? {
                    return Err(PyTypeError::new_err(format!("Tracker got an unexpected option '{name}'")));
                }
                current.set_item(key, value)?;
            }
            config = pythonize::depythonize(current.as_any())
                .map_err(|e| PyValueError::new_err(format!("invalid option: {e}")))?;
        }
        let inner = Tracker::with_buffers(config).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(Self { inner, last_report: None })
    }

    /// The default options (the fields of `TrackerConfig` other than the camera and the image size).
    #[staticmethod]
    fn default_options(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
        let camera = PinholeRadTan { fx: 1.0f32, fy: 1.0, cx: 0.0, cy: 0.0, distortion: [0.0; 4] };
        let d = pythonize::pythonize(py, &TrackerConfig::new(camera, 0, 0))
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let d = d.cast_into::<PyDict>()?;
        for key in ["camera", "width", "height"] {
            d.del_item(key)?;
        }
        Ok(d)
    }

    /// Tracks into `image` ((height, width) uint8, any strides of whole rows), taken at `t_ns` (after the previous
    /// image), with `rotation` the camera's rotation since the previous image (w, x, y, z: the camera now from the
    /// camera then) or None. Returns what the frame did (a dict); releases the GIL.
    #[pyo3(signature = (image, t_ns, rotation=None))]
    fn track<'py>(
        &mut self,
        py: Python<'py>,
        image: PyReadonlyArray2<'py, u8>,
        t_ns: i64,
        rotation: Option<[f64; 4]>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let prior = rotation.map(|q| quaternion(q, "rotation")).transpose()?.map(|q| q.cast::<f32>());
        let view = image.as_array();
        let (height, width) = view.dim();
        let owned;
        let (pixels, stride) = match view.as_slice() {
            Some(p) => (p, width),
            None => {
                owned = view.iter().copied().collect::<Vec<u8>>();
                (&owned[..], width)
            }
        };
        let image = GrayImage::new(pixels, width, height, stride).map_err(|e| PyValueError::new_err(e.to_string()))?;
        let tracker = &mut self.inner;
        let report = py
            .detach(|| tracker.track(&image, t_ns, prior.as_ref()))
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        self.last_report = Some(report);
        report_dict(py, &report)
    }

    /// The tracks in the latest image: a dict of ``id`` (N,) uint64, ``uv_px`` (N, 2) float64 (distorted pixels),
    /// ``xy_normalized`` (N, 2) float64 (undistorted, X/Z and Y/Z) and ``length`` (N,) uint32 (frames seen).
    #[getter]
    fn tracks<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = self.inner.tracks();
        let d = PyDict::new(py);
        d.set_item("id", Array1::from_iter(t.iter().map(|k| k.id)).into_pyarray(py))?;
        let pairs = |f: fn(&liefuse::vision::Track) -> Vector2<f32>| {
            Array2::from_shape_fn((t.len(), 2), |(i, j)| f64::from(f(&t[i])[j]))
        };
        d.set_item("uv_px", pairs(|k| k.uv_px).into_pyarray(py))?;
        d.set_item("xy_normalized", pairs(|k| k.xy_normalized).into_pyarray(py))?;
        d.set_item("length", Array1::from_iter(t.iter().map(|k| k.length)).into_pyarray(py))?;
        Ok(d)
    }

    /// What the last frame did (the dict `track` returned), or None.
    #[getter]
    fn last_report<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.last_report.as_ref().map(|r| report_dict(py, r)).transpose()
    }
}

/// The image of a textured plane `distance_m` in front of a first camera, seen by the pinhole camera
/// (fx, fy, cx, cy) with orientation `cam_from_first` (w, x, y, z; None: the first camera's) and centre `centre_m`
/// in the first camera's frame (None: its origin): (height, width) uint8 (`liefuse::vio::render::PlaneScene`).
#[pyfunction]
#[pyo3(signature = (camera, width, height, cam_from_first=None, centre_m=None, distance_m=4.0, texture_unit_m=0.01, gain=1.0))]
#[allow(clippy::too_many_arguments)] // (the Python signature)
pub fn render_plane<'py>(
    py: Python<'py>,
    camera: (f64, f64, f64, f64),
    width: usize,
    height: usize,
    cam_from_first: Option<[f64; 4]>,
    centre_m: Option<[f64; 3]>,
    distance_m: f64,
    texture_unit_m: f64,
    gain: f64,
) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let scene = scene(camera, width, height, distance_m, texture_unit_m)?;
    let r = quaternion(cam_from_first.unwrap_or([1.0, 0.0, 0.0, 0.0]), "cam_from_first")?;
    let c = Vector3::from(centre_m.unwrap_or([0.0; 3]));
    let pixels = py.detach(|| scene.render(&r, &c, gain));
    let array = Array2::from_shape_vec((height, width), pixels).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(array.into_pyarray(py))
}

/// Where the points seen at pixels `uv_first` ((N, 2)) by the first camera appear in the camera at the pose of
/// `render_plane`: (N, 2) float64 pixels.
#[pyfunction]
#[pyo3(signature = (uv_first, camera, cam_from_first=None, centre_m=None, distance_m=4.0))]
pub fn reproject_plane<'py>(
    py: Python<'py>,
    uv_first: PyReadonlyArray2<'py, f64>,
    camera: (f64, f64, f64, f64),
    cam_from_first: Option<[f64; 4]>,
    centre_m: Option<[f64; 3]>,
    distance_m: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let scene = scene(camera, 1, 1, distance_m, 0.01)?;
    let r = quaternion(cam_from_first.unwrap_or([1.0, 0.0, 0.0, 0.0]), "cam_from_first")?;
    let c = Vector3::from(centre_m.unwrap_or([0.0; 3]));
    let uv = uv_first.as_array();
    if uv.ncols() != 2 {
        return Err(PyValueError::new_err(format!("uv_first must have shape (N, 2), got {:?}", uv.shape())));
    }
    let out = Array2::from_shape_fn((uv.nrows(), 2), |(i, j)| {
        scene.reproject(&Vector2::new(uv[(i, 0)], uv[(i, 1)]), &r, &c)[j]
    });
    Ok(out.into_pyarray(py))
}

fn scene(
    camera: (f64, f64, f64, f64),
    width: usize,
    height: usize,
    distance_m: f64,
    texture_unit_m: f64,
) -> PyResult<PlaneScene> {
    let camera = camera_from(camera, None);
    camera.validate().map_err(|e| PyValueError::new_err(e.to_string()))?;
    if !(distance_m > 0.0 && distance_m.is_finite() && texture_unit_m > 0.0 && texture_unit_m.is_finite()) {
        return Err(PyValueError::new_err("distance_m and texture_unit_m must be finite and > 0"));
    }
    Ok(PlaneScene { camera, width, height, distance_m, texture_unit_m })
}
