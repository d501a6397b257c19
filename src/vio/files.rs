//! Readers and writers of the four dataset files (formats in the [module documentation](super)).
//!
//! Readers are strict: the exact header, the exact number of fields, finite numbers, increasing times, a rigid
//! `T_imu_cam`, positive intrinsics and noise; the first violation is an error naming the file and the line.

use std::collections::HashSet;
use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix4, Quaternion, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::Deserialize;

use crate::camera::PinholeRadTan;
use crate::imu::{parse_seconds_as_ns, ImuNoise, ImuSample};
use crate::lie::se3::pose_from_matrix;
use crate::msckf::vio::{FeatureObservation, Frame};

/// Header of `imu.csv`.
pub const IMU_HEADER: &str = "t_s,gx,gy,gz,ax,ay,az";
/// Header of `features.csv`.
pub const FEATURES_HEADER: &str = "t_s,feature_id,u,v";
/// Header of `groundtruth.csv`.
pub const GROUNDTRUTH_HEADER: &str = "t_s,px,py,pz,qw,qx,qy,qz,vx,vy,vz,bgx,bgy,bgz,bax,bay,baz";
/// Header of the estimator's `estimate.csv`: the ground truth's columns, then the standard deviations of the
/// orientation error (world frame, rad) and of the position (m) from the filter's covariance.
pub const ESTIMATE_HEADER: &str =
    "t_s,px,py,pz,qw,qx,qy,qz,vx,vy,vz,bgx,bgy,bgz,bax,bay,baz,std_rx,std_ry,std_rz,std_px,std_py,std_pz";

/// A file that could not be read or written, with the line (1-based) where the problem is.
#[derive(Debug)]
pub struct FileError {
    /// The file.
    pub path: PathBuf,
    /// The line, when the problem is on one.
    pub line: Option<usize>,
    /// What is wrong.
    pub message: String,
    /// The operating system's error, when reading or writing failed.
    pub io: Option<std::io::Error>,
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "{}:{}: {}", self.path.display(), line, self.message),
            None => write!(f, "{}: {}", self.path.display(), self.message),
        }
    }
}

impl std::error::Error for FileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.io.as_ref().map(|e| e as _)
    }
}

pub(crate) fn error(path: &Path, line: Option<usize>, message: impl Into<String>) -> FileError {
    FileError { path: path.to_path_buf(), line, message: message.into(), io: None }
}

/// An I/O failure: `what` (e.g. "cannot open") with the operating system's error kept as the source.
pub(crate) fn io_error(path: &Path, line: Option<usize>, what: &str, e: std::io::Error) -> FileError {
    FileError { path: path.to_path_buf(), line, message: format!("{what}: {e}"), io: Some(e) }
}

/// The observations of one image, as a file holds them.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    /// Time of the image, ns (camera clock).
    pub t_cam_ns: i64,
    /// Its observations, in file order.
    pub observations: Vec<FeatureObservation<f64>>,
}

impl FrameRecord {
    /// The image as the estimator takes it.
    pub fn as_frame(&self) -> Frame<'_, f64> {
        Frame { t_cam_ns: self.t_cam_ns, observations: &self.observations }
    }
}

/// `camera.yaml`'s `imu:` map (continuous time, SI).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
struct ImuYaml {
    gyro_noise_density: f64,
    accel_noise_density: f64,
    gyro_random_walk: f64,
    accel_random_walk: f64,
    gravity_mps2: f64,
}

/// Seconds with nine decimals, exactly, for a time in ns.
pub fn format_ns_as_seconds(t_ns: i64) -> String {
    let sign = if t_ns < 0 { "-" } else { "" };
    let a = t_ns.unsigned_abs();
    format!("{sign}{}.{:09}", a / 1_000_000_000, a % 1_000_000_000)
}

/// The contents of `camera.yaml`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraConfig {
    /// Image width, pixels.
    pub image_width: u32,
    /// Image height, pixels.
    pub image_height: u32,
    /// Intrinsics and distortion.
    pub camera: PinholeRadTan<f64>,
    /// The camera's pose in the IMU frame, `p_imu = imu_from_cam · p_cam`.
    pub imu_from_cam: Isometry3<f64>,
    /// `t_imu = t_cam + time_offset_s`.
    pub time_offset_s: f64,
    /// The rolling shutter's readout time, s: row `v` of an image is read at `t + (v/image_height − ½)·t_r`, `t` its
    /// stamp; 0 (or absent from `camera.yaml`) for a global shutter.
    pub readout_time_s: f64,
    /// The IMU's shape matrices when `camera.yaml` states them (`imu_shape:` with `gyro_shape`,
    /// `gyro_g_sensitivity`, `accel_shape`, 9 numbers each, row-major): fixed in the estimator, or the start of
    /// their estimate with `--calibrate imu`; `None`: the ideal IMU.
    pub imu_shape: Option<crate::msckf::imu_shape::ImuShape<f64>>,
    /// Standard deviation of the pixel noise, pixels.
    pub pixel_noise_px: f64,
    /// IMU noise densities.
    pub imu: ImuNoise<f64>,
    /// Gravity magnitude, m/s².
    pub gravity_mps2: f64,
}

#[derive(Deserialize)]
struct CameraYaml {
    image_width: u32,
    image_height: u32,
    intrinsics: Vec<f64>,
    distortion: Vec<f64>,
    #[serde(rename = "T_imu_cam")]
    t_imu_cam: Vec<f64>,
    time_offset_s: f64,
    #[serde(default)]
    readout_time_s: f64,
    #[serde(default)]
    imu_shape: Option<ImuShapeYaml>,
    pixel_noise_px: f64,
    imu: ImuYaml,
}

#[derive(Deserialize)]
struct ImuShapeYaml {
    gyro_shape: Vec<f64>,
    gyro_g_sensitivity: Vec<f64>,
    accel_shape: Vec<f64>,
}

/// A row-major 3×3 from 9 finite numbers.
fn matrix_rows(v: &[f64]) -> Option<[[f64; 3]; 3]> {
    (v.len() == 9 && v.iter().all(|x| x.is_finite()))
        .then(|| core::array::from_fn(|i| [v[3 * i], v[3 * i + 1], v[3 * i + 2]]))
}

/// One row of `groundtruth.csv` (or `estimate.csv`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruthRow {
    /// Time, ns (IMU clock).
    pub t_ns: i64,
    /// Body (IMU) pose in the world frame.
    pub world_from_body: Isometry3<f64>,
    /// Body velocity in the world frame, m/s.
    pub vel_world_mps: Vector3<f64>,
    /// Gyro bias, rad/s.
    pub gyro_bias_rps: Vector3<f64>,
    /// Accelerometer bias, m/s².
    pub accel_bias_mps2: Vector3<f64>,
}

/// One row of the estimator's `estimate.csv`: the estimated state at an image and its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateRow {
    /// The state (same fields as the ground truth).
    pub state: GroundTruthRow,
    /// Standard deviations of the orientation error `δθ` (world frame), rad.
    pub orientation_std_rad: Vector3<f64>,
    /// Standard deviations of the position, m.
    pub position_std_m: Vector3<f64>,
}

/// A dataset folder read whole.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// `imu.csv`.
    pub imu: Vec<ImuSample<f64>>,
    /// `features.csv`, one entry per image.
    pub frames: Vec<FrameRecord>,
    /// `camera.yaml`.
    pub camera: CameraConfig,
    /// `groundtruth.csv`, when the folder has one.
    pub groundtruth: Option<Vec<GroundTruthRow>>,
}

/// Reads the lines of a CSV file with the given header; calls `row` with the 1-based line number and the fields.
pub(crate) fn read_csv(
    path: &Path,
    header: &str,
    row: impl FnMut(usize, &[&str]) -> Result<(), String>,
) -> Result<(), FileError> {
    let columns = header.split(',').count();
    let check = |first: &str| {
        if first.trim() == header {
            Ok(())
        } else {
            Err(format!("header is `{}`, expected `{header}`", first.trim()))
        }
    };
    read_csv_checked(path, check, columns, row)
}

/// Reads the lines of a CSV file whose first line `check_header` accepts (else its message is the error, on line 1)
/// and whose other lines have `columns` fields each; calls `row` with the 1-based line number and the fields.
pub(crate) fn read_csv_checked(
    path: &Path,
    check_header: impl FnOnce(&str) -> Result<(), String>,
    columns: usize,
    mut row: impl FnMut(usize, &[&str]) -> Result<(), String>,
) -> Result<(), FileError> {
    let file = File::open(path).map_err(|e| {
        let gz = path.with_extension("csv.gz");
        let what = if gz.exists() {
            format!("cannot open ({} exists: decompress it first)", gz.display())
        } else {
            "cannot open".to_string()
        };
        io_error(path, None, &what, e)
    })?;
    let mut lines = BufReader::new(file).lines();
    let first = match lines.next() {
        Some(line) => line.map_err(|e| io_error(path, Some(1), "cannot read", e))?,
        None => return Err(error(path, None, "empty file; expected a header line")),
    };
    check_header(first.trim_end_matches('\r')).map_err(|m| error(path, Some(1), m))?;
    for (k, line) in lines.enumerate() {
        let number = k + 2;
        let line = line.map_err(|e| io_error(path, Some(number), "cannot read", e))?;
        let line = line.trim_end_matches('\r');
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != columns {
            return Err(error(path, Some(number), format!("{} fields, expected {columns}", fields.len())));
        }
        row(number, &fields).map_err(|m| error(path, Some(number), m))?;
    }
    Ok(())
}

pub(crate) fn number(field: &str, name: &str) -> Result<f64, String> {
    let v: f64 = field.parse().map_err(|_| format!("{name} = `{field}` is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("{name} = `{field}` is not finite"))
    }
}

fn time_ns(field: &str) -> Result<i64, String> {
    parse_seconds_as_ns(field).ok_or_else(|| format!("t_s = `{field}` is not a finite time in seconds"))
}

pub(crate) fn vec3(fields: &[&str], names: [&str; 3]) -> Result<Vector3<f64>, String> {
    Ok(Vector3::new(number(fields[0], names[0])?, number(fields[1], names[1])?, number(fields[2], names[2])?))
}

/// Reads `imu.csv`: times strictly increasing.
pub fn read_imu(path: &Path) -> Result<Vec<ImuSample<f64>>, FileError> {
    let columns = IMU_HEADER.split(',').count();
    let header = |first: &str| {
        if first.trim() == IMU_HEADER {
            Ok(())
        } else {
            Err(format!("header is `{}`, expected `{IMU_HEADER}`", first.trim()))
        }
    };
    read_imu_rows(path, header, columns, time_ns, [["gx", "gy", "gz"], ["ax", "ay", "az"]])
}

/// Reads IMU rows `time, 3 angular rates, 3 specific forces` after a header that `header` accepts; `time` parses
/// the first field to ns; `names` are the other columns' names (for the messages).
pub(crate) fn read_imu_rows(
    path: &Path,
    header: impl FnOnce(&str) -> Result<(), String>,
    columns: usize,
    time: fn(&str) -> Result<i64, String>,
    names: [[&str; 3]; 2],
) -> Result<Vec<ImuSample<f64>>, FileError> {
    let mut out: Vec<ImuSample<f64>> = Vec::new();
    read_csv_checked(path, header, columns, |_, f| {
        let sample = ImuSample {
            t_ns: time(f[0])?,
            gyr_body_rps: vec3(&f[1..4], names[0])?,
            acc_body_mps2: vec3(&f[4..7], names[1])?,
        };
        push_imu(&mut out, sample, f[0])
    })?;
    if out.is_empty() {
        return Err(error(path, None, "no samples"));
    }
    Ok(out)
}

/// Reads `features.csv`: rows grouped by image time, images in increasing time, each feature once per image,
/// pixel coordinates finite.
pub fn read_features(path: &Path) -> Result<Vec<FrameRecord>, FileError> {
    let mut frames = FrameGrouper::default();
    read_csv(path, FEATURES_HEADER, |_, f| {
        let t = time_ns(f[0])?;
        let id: u64 = f[1].parse().map_err(|_| format!("feature_id = `{}` is not a non-negative integer", f[1]))?;
        frames.push(t, id, Vector2::new(number(f[2], "u")?, number(f[3], "v")?), f[0])
    })?;
    Ok(frames.frames)
}

/// Appends an IMU sample: finite values, time strictly after the previous sample's; `t_text` is its time as the
/// input wrote it (for the message).
pub(crate) fn push_imu(out: &mut Vec<ImuSample<f64>>, sample: ImuSample<f64>, t_text: &str) -> Result<(), String> {
    if let Some(last) = out.last().filter(|last| sample.t_ns <= last.t_ns) {
        return Err(format!("t_s = {t_text} does not increase (previous {})", format_ns_as_seconds(last.t_ns)));
    }
    if !sample.gyr_body_rps.iter().chain(sample.acc_body_mps2.iter()).all(|v| v.is_finite()) {
        return Err(format!("the sample at t_s = {t_text} is not finite"));
    }
    out.push(sample);
    Ok(())
}

/// Groups feature observations into frames: rows grouped by image time, images in increasing time, each feature
/// once per image, pixel coordinates finite.
#[derive(Default)]
struct FrameGrouper {
    frames: Vec<FrameRecord>,
    seen: HashSet<u64>,
}

impl FrameGrouper {
    /// Adds an observation; `t_text` is its time as the input wrote it (for the messages).
    fn push(&mut self, t: i64, id: u64, uv: Vector2<f64>, t_text: &str) -> Result<(), String> {
        if !uv.iter().all(|v| v.is_finite()) {
            return Err(format!("feature {id} at t_s = {t_text}: pixel coordinates not finite"));
        }
        match self.frames.last_mut() {
            Some(frame) if frame.t_cam_ns == t => {
                if !self.seen.insert(id) {
                    return Err(format!("feature {id} appears twice in the image at t_s = {t_text}"));
                }
                frame.observations.push(FeatureObservation { feature_id: id, uv_px: uv });
            }
            Some(frame) if t < frame.t_cam_ns => {
                return Err(format!(
                    "t_s = {t_text} is earlier than the previous image ({}); rows must be grouped by image in time order",
                    format_ns_as_seconds(frame.t_cam_ns)
                ));
            }
            _ => {
                self.seen.clear();
                self.seen.insert(id);
                self.frames.push(FrameRecord {
                    t_cam_ns: t,
                    observations: vec![FeatureObservation { feature_id: id, uv_px: uv }],
                });
            }
        }
        Ok(())
    }
}

/// Reads `camera.yaml`.
pub fn read_camera(path: &Path) -> Result<CameraConfig, FileError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, None, "cannot open", e))?;
    let y: CameraYaml = serde_saphyr::from_str(&text).map_err(|e| error(path, None, e.to_string()))?;
    let bad = |m: String| Err(error(path, None, m));
    if y.image_width == 0 || y.image_height == 0 {
        return bad(format!("image size {}x{} must be positive", y.image_width, y.image_height));
    }
    if y.intrinsics.len() != 4
        || y.intrinsics.iter().any(|v| !v.is_finite())
        || y.intrinsics[0] <= 0.0
        || y.intrinsics[1] <= 0.0
    {
        return bad(format!("intrinsics must be [fx, fy, cx, cy] with fx, fy > 0, got {:?}", y.intrinsics));
    }
    if y.distortion.len() != 4 || y.distortion.iter().any(|v| !v.is_finite()) {
        return bad(format!("distortion must be 4 finite numbers [k1, k2, p1, p2], got {:?}", y.distortion));
    }
    if y.t_imu_cam.len() != 16 {
        return bad(format!("T_imu_cam must have 16 numbers (row-major 4x4), got {}", y.t_imu_cam.len()));
    }
    let m = Matrix4::from_row_slice(&y.t_imu_cam);
    let imu_from_cam =
        pose_from_matrix(&m).map_err(|e| error(path, None, format!("T_imu_cam is not a rigid motion: {e}")))?;
    if !y.time_offset_s.is_finite() {
        return bad("time_offset_s must be finite".into());
    }
    if !(y.readout_time_s.is_finite() && y.readout_time_s.abs() < 1.0) {
        return bad(format!("readout_time_s must be finite and shorter than 1 s, got {}", y.readout_time_s));
    }
    let imu_shape = match &y.imu_shape {
        None => None,
        Some(m) => {
            let (Some(g), Some(s), Some(a)) =
                (matrix_rows(&m.gyro_shape), matrix_rows(&m.gyro_g_sensitivity), matrix_rows(&m.accel_shape))
            else {
                return bad("imu_shape: gyro_shape, gyro_g_sensitivity and accel_shape must be 9 finite numbers each (row-major)".into());
            };
            let shape = crate::msckf::imu_shape::ImuShape { gyro_shape: g, gyro_g_sensitivity: s, accel_shape: a };
            if shape.inverses().is_none() {
                return bad("imu_shape: gyro_shape and accel_shape must be well conditioned (smallest singular value above 0.1)".into());
            }
            Some(shape)
        }
    };
    if !(y.pixel_noise_px > 0.0 && y.pixel_noise_px.is_finite()) {
        return bad(format!("pixel_noise_px must be positive, got {}", y.pixel_noise_px));
    }
    let n = &y.imu;
    for (name, v) in [
        ("gyro_noise_density", n.gyro_noise_density),
        ("accel_noise_density", n.accel_noise_density),
        ("gyro_random_walk", n.gyro_random_walk),
        ("accel_random_walk", n.accel_random_walk),
        ("gravity_mps2", n.gravity_mps2),
    ] {
        if !(v > 0.0 && v.is_finite()) {
            return bad(format!("imu.{name} must be positive and finite, got {v}"));
        }
    }
    let i = &y.intrinsics;
    let d = &y.distortion;
    Ok(CameraConfig {
        image_width: y.image_width,
        image_height: y.image_height,
        camera: PinholeRadTan { fx: i[0], fy: i[1], cx: i[2], cy: i[3], distortion: [d[0], d[1], d[2], d[3]] },
        imu_from_cam,
        time_offset_s: y.time_offset_s,
        readout_time_s: y.readout_time_s,
        imu_shape,
        pixel_noise_px: y.pixel_noise_px,
        imu: ImuNoise {
            gyro_noise_density: n.gyro_noise_density,
            accel_noise_density: n.accel_noise_density,
            gyro_random_walk: n.gyro_random_walk,
            accel_random_walk: n.accel_random_walk,
        },
        gravity_mps2: n.gravity_mps2,
    })
}

/// Reads `groundtruth.csv`: times strictly increasing, quaternions of unit norm within 1e-6
/// (then normalised).
pub fn read_groundtruth(path: &Path) -> Result<Vec<GroundTruthRow>, FileError> {
    let mut out: Vec<GroundTruthRow> = Vec::new();
    read_csv(path, GROUNDTRUTH_HEADER, |_, f| {
        out.push(state_row(f, out.last().map(|r| r.t_ns))?);
        Ok(())
    })?;
    if out.is_empty() {
        return Err(error(path, None, "no rows"));
    }
    Ok(out)
}

/// Reads an `estimate.csv` (as [`read_groundtruth`], and positive finite standard deviations).
pub fn read_estimates(path: &Path) -> Result<Vec<EstimateRow>, FileError> {
    let mut out: Vec<EstimateRow> = Vec::new();
    read_csv(path, ESTIMATE_HEADER, |_, f| {
        let state = state_row(f, out.last().map(|r| r.state.t_ns))?;
        let orientation_std_rad = vec3(&f[17..20], ["std_rx", "std_ry", "std_rz"])?;
        let position_std_m = vec3(&f[20..23], ["std_px", "std_py", "std_pz"])?;
        if orientation_std_rad.iter().chain(position_std_m.iter()).any(|s| *s < 0.0) {
            return Err("a standard deviation is negative".into());
        }
        out.push(EstimateRow { state, orientation_std_rad, position_std_m });
        Ok(())
    })?;
    if out.is_empty() {
        return Err(error(path, None, "no rows"));
    }
    Ok(out)
}

/// `q` normalised, or kept bit for bit when it is unit to rounding (so that a file written from what was read reads
/// back to the same values).
fn unit_quaternion(q: Quaternion<f64>) -> UnitQuaternion<f64> {
    if (q.norm() - 1.0).abs() <= 4.0 * f64::EPSILON {
        UnitQuaternion::new_unchecked(q)
    } else {
        UnitQuaternion::new_normalize(q)
    }
}

/// The 17 state columns of a ground-truth or estimate row; times strictly after `previous_ns`, quaternions of unit
/// norm within 1e-6 (then normalised).
fn state_row(f: &[&str], previous_ns: Option<i64>) -> Result<GroundTruthRow, String> {
    state_row_at(time_ns(f[0])?, "t_s", f, previous_ns)
}

/// [`state_row`] with the time `t_ns` already read from `f[0]` (a column named `time_name`).
pub(crate) fn state_row_at(
    t_ns: i64,
    time_name: &str,
    f: &[&str],
    previous_ns: Option<i64>,
) -> Result<GroundTruthRow, String> {
    if let Some(last) = previous_ns.filter(|last| t_ns <= *last) {
        return Err(format!("{time_name} = {} does not increase (previous {})", f[0], format_ns_as_seconds(last)));
    }
    let p = vec3(&f[1..4], ["px", "py", "pz"])?;
    let q = Quaternion::new(number(f[4], "qw")?, number(f[5], "qx")?, number(f[6], "qy")?, number(f[7], "qz")?);
    if (q.norm() - 1.0).abs() > 1e-6 {
        return Err(format!("quaternion norm {} is not 1", q.norm()));
    }
    Ok(GroundTruthRow {
        t_ns,
        world_from_body: Isometry3::from_parts(Translation3::from(p), unit_quaternion(q)),
        vel_world_mps: vec3(&f[8..11], ["vx", "vy", "vz"])?,
        gyro_bias_rps: vec3(&f[11..14], ["bgx", "bgy", "bgz"])?,
        accel_bias_mps2: vec3(&f[14..17], ["bax", "bay", "baz"])?,
    })
}

impl Dataset {
    /// Reads `imu.csv`, `features.csv` and `camera.yaml` from a folder, and `groundtruth.csv` when present.
    pub fn read(dir: &Path) -> Result<Self, FileError> {
        let gt = dir.join("groundtruth.csv");
        Ok(Dataset {
            imu: read_imu(&dir.join("imu.csv"))?,
            frames: read_features(&dir.join("features.csv"))?,
            camera: read_camera(&dir.join("camera.yaml"))?,
            groundtruth: if gt.exists() || dir.join("groundtruth.csv.gz").exists() {
                Some(read_groundtruth(&gt)?)
            } else {
                None
            },
        })
    }

    /// A dataset from arrays, checked as the readers check the files (the first violation is an error naming the
    /// array and the row): `imu` samples; `features` rows `(t_cam_ns, feature_id, u, v)` grouped by image in time
    /// order; ground-truth rows `(t_ns, [px py pz qw qx qy qz vx vy vz bgx bgy bgz bax bay baz])`.
    pub fn from_arrays(
        imu: &[ImuSample<f64>],
        features: &[(i64, u64, f64, f64)],
        camera: CameraConfig,
        groundtruth: Option<&[(i64, [f64; 16])]>,
    ) -> Result<Self, String> {
        let mut samples = Vec::with_capacity(imu.len());
        for (k, s) in imu.iter().enumerate() {
            push_imu(&mut samples, *s, &format_ns_as_seconds(s.t_ns)).map_err(|m| format!("imu row {k}: {m}"))?;
        }
        if samples.is_empty() {
            return Err("imu: no samples".into());
        }
        let mut frames = FrameGrouper::default();
        for (k, &(t, id, u, v)) in features.iter().enumerate() {
            let t_text = format_ns_as_seconds(t);
            frames.push(t, id, Vector2::new(u, v), &t_text).map_err(|m| format!("features row {k}: {m}"))?;
        }
        let groundtruth = match groundtruth {
            None => None,
            Some(rows) => {
                let mut out: Vec<GroundTruthRow> = Vec::with_capacity(rows.len());
                for (k, (t_ns, v)) in rows.iter().enumerate() {
                    let fields: Vec<String> =
                        std::iter::once(format_ns_as_seconds(*t_ns)).chain(v.iter().map(|x| x.to_string())).collect();
                    let fields: Vec<&str> = fields.iter().map(String::as_str).collect();
                    let row = state_row(&fields, out.last().map(|r| r.t_ns))
                        .map_err(|m| format!("groundtruth row {k}: {m}"))?;
                    out.push(row);
                }
                if out.is_empty() {
                    return Err("groundtruth: no rows".into());
                }
                Some(out)
            }
        };
        Ok(Dataset { imu: samples, frames: frames.frames, camera, groundtruth })
    }

    /// Writes the four files into a folder (created if missing).
    pub fn write(&self, dir: &Path) -> Result<(), FileError> {
        std::fs::create_dir_all(dir).map_err(|e| io_error(dir, None, "cannot create", e))?;
        write_imu(&dir.join("imu.csv"), &self.imu)?;
        write_features(&dir.join("features.csv"), &self.frames)?;
        write_camera(&dir.join("camera.yaml"), &self.camera)?;
        if let Some(gt) = &self.groundtruth {
            write_groundtruth(&dir.join("groundtruth.csv"), gt)?;
        }
        Ok(())
    }
}

pub(crate) fn create(path: &Path) -> Result<BufWriter<File>, FileError> {
    File::create(path).map(BufWriter::new).map_err(|e| io_error(path, None, "cannot create", e))
}

pub(crate) fn io(path: &Path) -> impl Fn(std::io::Error) -> FileError + '_ {
    move |e| io_error(path, None, "write failed", e)
}

/// Writes `imu.csv` (shortest round-trip decimal for every number).
pub fn write_imu(path: &Path, rows: &[ImuSample<f64>]) -> Result<(), FileError> {
    let mut w = create(path)?;
    let run = |w: &mut BufWriter<File>| -> std::io::Result<()> {
        writeln!(w, "{IMU_HEADER}")?;
        for r in rows {
            let (g, a) = (r.gyr_body_rps, r.acc_body_mps2);
            writeln!(w, "{},{},{},{},{},{},{}", format_ns_as_seconds(r.t_ns), g.x, g.y, g.z, a.x, a.y, a.z)?;
        }
        w.flush()
    };
    run(&mut w).map_err(io(path))
}

/// Writes `features.csv`.
pub fn write_features(path: &Path, frames: &[FrameRecord]) -> Result<(), FileError> {
    let mut w = create(path)?;
    let run = |w: &mut BufWriter<File>| -> std::io::Result<()> {
        writeln!(w, "{FEATURES_HEADER}")?;
        for f in frames {
            for o in &f.observations {
                writeln!(w, "{},{},{},{}", format_ns_as_seconds(f.t_cam_ns), o.feature_id, o.uv_px.x, o.uv_px.y)?;
            }
        }
        w.flush()
    };
    run(&mut w).map_err(io(path))
}

/// Writes `camera.yaml`.
pub fn write_camera(path: &Path, c: &CameraConfig) -> Result<(), FileError> {
    let m = c.imu_from_cam.to_homogeneous();
    let t: Vec<String> =
        (0..4).flat_map(|i| (0..4).map(move |j| (i, j))).map(|(i, j)| format!("{}", m[(i, j)])).collect();
    let k = &c.camera;
    let d = k.distortion;
    let text = format!(
        "# Camera and IMU of a liefuse VIO dataset (formats: liefuse::vio).\n\
         image_width: {}\nimage_height: {}\n\
         intrinsics: [{}, {}, {}, {}]  # fx, fy, cx, cy (px)\n\
         distortion: [{}, {}, {}, {}]  # k1, k2, p1, p2 (OpenCV radtan)\n\
         # camera pose in the IMU frame, p_imu = T_imu_cam * p_cam, row-major\n\
         T_imu_cam: [{}]\n\
         time_offset_s: {}  # t_imu = t_cam + time_offset_s\n\
         readout_time_s: {}  # rolling shutter: row v read at t + (v/image_height - 1/2)*readout_time_s; 0: global\n\
         pixel_noise_px: {}\n\
         imu:  # continuous-time densities, SI\n  gyro_noise_density: {}\n  accel_noise_density: {}\n  \
         gyro_random_walk: {}\n  accel_random_walk: {}\n  gravity_mps2: {}\n{}",
        c.image_width,
        c.image_height,
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        d[0],
        d[1],
        d[2],
        d[3],
        t.join(", "),
        c.time_offset_s,
        c.readout_time_s,
        c.pixel_noise_px,
        c.imu.gyro_noise_density,
        c.imu.accel_noise_density,
        c.imu.gyro_random_walk,
        c.imu.accel_random_walk,
        c.gravity_mps2,
        c.imu_shape.map_or(String::new(), |m| {
            let rows = |m: &[[f64; 3]; 3]| m.iter().flatten().map(|v| v.to_string()).collect::<Vec<_>>().join(", ");
            format!(
                "imu_shape:  # the IMU's scale and misalignment (Shelley 2014 Ch. 4), row-major\n  gyro_shape: [{}]\n  \
                 gyro_g_sensitivity: [{}]  # rad/s per m/s^2\n  accel_shape: [{}]\n",
                rows(&m.gyro_shape),
                rows(&m.gyro_g_sensitivity),
                rows(&m.accel_shape)
            )
        })
    );
    std::fs::write(path, text).map_err(io(path))
}

/// The 17 state columns of a row, comma-separated (shortest round-trip decimals, the time exact in ns).
fn state_columns(r: &GroundTruthRow) -> String {
    let p = r.world_from_body.translation.vector;
    let q = r.world_from_body.rotation.quaternion();
    let (v, bg, ba) = (r.vel_world_mps, r.gyro_bias_rps, r.accel_bias_mps2);
    let values = [p.x, p.y, p.z, q.w, q.i, q.j, q.k, v.x, v.y, v.z, bg.x, bg.y, bg.z, ba.x, ba.y, ba.z];
    let mut line = format_ns_as_seconds(r.t_ns);
    for x in values {
        line.push(',');
        line.push_str(&x.to_string());
    }
    line
}

/// Writes `groundtruth.csv`.
pub fn write_groundtruth(path: &Path, rows: &[GroundTruthRow]) -> Result<(), FileError> {
    let mut w = create(path)?;
    let run = |w: &mut BufWriter<File>| -> std::io::Result<()> {
        writeln!(w, "{GROUNDTRUTH_HEADER}")?;
        for r in rows {
            writeln!(w, "{}", state_columns(r))?;
        }
        w.flush()
    };
    run(&mut w).map_err(io(path))
}

/// Writes the estimator's `estimate.csv`.
pub fn write_estimates(path: &Path, rows: &[EstimateRow]) -> Result<(), FileError> {
    let mut w = create(path)?;
    let run = |w: &mut BufWriter<File>| -> std::io::Result<()> {
        writeln!(w, "{ESTIMATE_HEADER}")?;
        for r in rows {
            let (sr, sp) = (r.orientation_std_rad, r.position_std_m);
            writeln!(w, "{},{},{},{},{},{},{}", state_columns(&r.state), sr.x, sr.y, sr.z, sp.x, sp.y, sp.z)?;
        }
        w.flush()
    };
    run(&mut w).map_err(io(path))
}
