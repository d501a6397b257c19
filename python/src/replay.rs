//! `liefuse.replay`: the CLI's MCAP replay (`liefuse::replay`) with the estimates returned as numpy arrays.

use std::fs::File;
use std::io::{BufReader, BufWriter, Cursor, Read, Seek, Write};
use std::path::PathBuf;

use liefuse::replay::{self, Discard, Estimate, ReplayError, ReplayOptions, Summary};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyPermissionError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use crate::{config_from_options, vector_use, VECTOR_USES};

/// A replay error that stops the replay before it starts: `OSError` (its subclass for a missing file or a
/// permission) for files, `ValueError` for the rest; the message is the one the CLI prints after `error: `.
fn start_error(e: ReplayError) -> PyErr {
    match &e {
        ReplayError::Open { source, .. } => match source.kind() {
            std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(e.to_string()),
            std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(e.to_string()),
            _ => PyOSError::new_err(e.to_string()),
        },
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// The estimates, column by column.
#[derive(Default)]
struct Columns {
    t_ns: Vec<i64>,
    log_time_ns: Vec<i64>,
    quaternions: Vec<f64>,
    gyro_bias: Vec<f64>,
    acc_use: Vec<u8>,
    mag_use: Vec<u8>,
    epoch: Vec<i64>,
}

impl Columns {
    fn push(&mut self, e: &Estimate) {
        let code = |u| VECTOR_USES.iter().position(|&v| v == u).unwrap_or(0) as u8;
        // Stamps beyond i64 are refused by the replay before they reach the filter; log times saturate.
        self.t_ns.push(i64::try_from(e.stamp_ns).unwrap_or(i64::MAX));
        self.log_time_ns.push(i64::try_from(e.log_ns).unwrap_or(i64::MAX));
        self.quaternions.extend_from_slice(&e.world_from_body_wxyz);
        self.gyro_bias.extend_from_slice(&e.gyro_bias_rps);
        self.acc_use.push(code(e.acc));
        self.mag_use.push(code(e.mag));
        self.epoch.push(i64::try_from(e.epoch).unwrap_or(i64::MAX));
    }
}

/// The summary as a dict (the CLI's figures, with the causes and uses keyed by the CLI's wording).
fn summary_dict<'py>(py: Python<'py>, s: &Summary) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("messages_read", s.messages_read)?;
    d.set_item("imu_messages", s.imu_messages)?;
    d.set_item("mag_messages", s.mag_messages)?;
    d.set_item("mag_paired", s.mag_used)?;
    d.set_item("estimates", s.estimates_written)?;
    d.set_item("imu_topic", s.imu_topic.as_deref())?;
    d.set_item("mag_topic", s.mag_topic.as_deref())?;
    d.set_item("header_stamps", s.header_stamps)?;
    d.set_item("log_times", s.log_times)?;
    d.set_item("span_ns", s.span_ns)?;
    d.set_item("duration_s", s.span_ns.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9))?;
    d.set_item("acc_use", s.acc_use.clone())?;
    d.set_item("mag_use", s.mag_use.clone())?;
    d.set_item("skipped", s.skipped.clone())?;
    d.set_item("skipped_total", s.skipped_total())?;
    d.set_item("skip_examples", s.skip_examples.iter().map(ToString::to_string).collect::<Vec<_>>())?;
    d.set_item("reinitialised", s.reinitialised)?;
    d.set_item("filter_resets", s.filter_resets)?;
    d.set_item("gyro_clipped", s.gyro_clipped)?;
    d.set_item("final_gyro_bias", s.last_estimate.map(|e| e.gyro_bias_rps.to_vec()))?;
    d.set_item("elapsed_s", s.elapsed_s)?;
    d.set_item("failure", s.failure.as_ref().map(ToString::to_string))?;
    d.set_item("plot_error", s.plot_error.as_deref())?;
    Ok(d)
}

/// Where the input comes from.
enum Source {
    Path(PathBuf),
    Bytes(Vec<u8>),
}

/// Runs the replay on `input` into `output`, collecting the estimates, with the GIL released.
fn run<R: Read + Send, W: Write + Seek + Send>(
    py: Python<'_>,
    input: R,
    output: W,
    options: &ReplayOptions,
) -> Result<(Summary, W, Columns), ReplayError> {
    py.detach(|| {
        let mut columns = Columns::default();
        let (summary, sink) = replay::replay_stream_with(input, output, options, |_| {}, |e| columns.push(e))?;
        Ok((summary, sink, columns))
    })
}

/// The compiled replay (the Python wrapper `liefuse.replay` documents it): returns `(result, output_bytes)`; the
/// result's `failure` says why the replay stopped early, if it did.
#[pyfunction]
#[pyo3(signature = (source, output=None, *, return_output=false, use_mag=true, imu_topic=None, mag_topic=None,
    strict=false, max_record_mib=64, reorder_window_s=0.05, plot=None, **filter_options))]
#[allow(clippy::too_many_arguments)]
pub fn replay_log<'py>(
    py: Python<'py>,
    source: &Bound<'py, PyAny>,
    output: Option<PathBuf>,
    return_output: bool,
    use_mag: bool,
    imu_topic: Option<String>,
    mag_topic: Option<String>,
    strict: bool,
    max_record_mib: usize,
    reorder_window_s: f64,
    plot: Option<PathBuf>,
    filter_options: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, PyDict>, Option<Bound<'py, PyBytes>>)> {
    let source = match source.cast::<PyBytes>() {
        Ok(b) => Source::Bytes(b.as_bytes().to_vec()),
        Err(_) => Source::Path(source.extract()?),
    };
    if !(reorder_window_s.is_finite() && (0.0..=60.0).contains(&reorder_window_s)) {
        return Err(PyValueError::new_err(format!("reorder_window_s must be in [0, 60] s, got {reorder_window_s}")));
    }
    if max_record_mib == 0 {
        return Err(PyValueError::new_err("max_record_mib must be positive"));
    }
    if output.is_some() && return_output {
        return Err(PyValueError::new_err("give output or return_output, not both"));
    }
    let options = ReplayOptions {
        imu_topic,
        mag_topic,
        use_mag,
        config: config_from_options("replay", filter_options)?,
        plot,
        strict,
        reorder_window_ns: (reorder_window_s * 1e9).round() as u64,
        max_record_bytes: max_record_mib.saturating_mul(1 << 20),
    };
    let reader = |path: &PathBuf| -> PyResult<BufReader<File>> {
        File::open(path)
            .map(BufReader::new)
            .map_err(|source| start_error(ReplayError::Open { path: path.clone(), source }))
    };
    let input: Box<dyn Read + Send> = match &source {
        Source::Path(p) => Box::new(reader(p)?),
        Source::Bytes(b) => Box::new(Cursor::new(b.as_slice())),
    };
    let (summary, columns, bytes) = match (&output, return_output) {
        (Some(path), _) => {
            let file =
                File::create(path).map_err(|source| start_error(ReplayError::Open { path: path.clone(), source }))?;
            let (summary, mut sink, columns) = run(py, input, BufWriter::new(file), &options).map_err(start_error)?;
            sink.flush().map_err(|source| start_error(ReplayError::Open { path: path.clone(), source }))?;
            (summary, columns, None)
        }
        (None, true) => {
            let (summary, sink, columns) = run(py, input, Cursor::new(Vec::new()), &options).map_err(start_error)?;
            (summary, columns, Some(PyBytes::new(py, sink.get_ref())))
        }
        (None, false) => {
            let (summary, _, columns) = run(py, input, Discard::default(), &options).map_err(start_error)?;
            (summary, columns, None)
        }
    };
    let n = columns.t_ns.len();
    let shape_error = |e: numpy::ndarray::ShapeError| PyValueError::new_err(e.to_string());
    let d = PyDict::new(py);
    d.set_item("t_ns", columns.t_ns.into_pyarray(py))?;
    d.set_item("log_time_ns", columns.log_time_ns.into_pyarray(py))?;
    d.set_item(
        "quaternions",
        Array2::from_shape_vec((n, 4), columns.quaternions).map_err(shape_error)?.into_pyarray(py),
    )?;
    d.set_item("gyro_bias", Array2::from_shape_vec((n, 3), columns.gyro_bias).map_err(shape_error)?.into_pyarray(py))?;
    d.set_item("acc_use_code", PyArray1::from_vec(py, columns.acc_use))?;
    d.set_item("mag_use_code", PyArray1::from_vec(py, columns.mag_use))?;
    d.set_item("epoch", columns.epoch.into_pyarray(py))?;
    d.set_item("summary", summary_dict(py, &summary)?)?;
    Ok((d, bytes))
}

/// The names of the sensor-use codes of `replay_log`'s `acc_use_code` / `mag_use_code` (index = code).
#[pyfunction]
pub fn vector_use_names() -> Vec<&'static str> {
    VECTOR_USES.iter().map(|&u| vector_use(u)).collect()
}

/// The name of a log's output in a folder of outputs (`run_07.mcap` → `run_07.liefuse.mcap`), as the CLI names it.
#[pyfunction]
pub fn output_name(input: PathBuf) -> PyResult<String> {
    Ok(replay::output_name(&input).to_string_lossy().into_owned())
}
