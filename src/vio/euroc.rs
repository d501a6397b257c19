//! The EuRoC / ASL folder layout (feature `std`), which EuRoC MAV, TUM-VI and many tools use, read and written:
//!
//! ```text
//! mav0/cam0/data.csv        #timestamp [ns],filename        (one row per image, times increasing)
//! mav0/cam0/data/*.png      8-bit grey (16-bit, grey+alpha, RGB and RGBA are converted to 8-bit grey)
//! mav0/cam0/sensor.yaml     T_BS (camera in the body frame, row-major 4×4 under `data:`), resolution,
//!                           camera_model: pinhole, intrinsics [fu, fv, cu, cv],
//!                           distortion_model: radial-tangential, distortion_coefficients [k1, k2, p1, p2]
//! mav0/imu0/data.csv        #timestamp [ns],w_RS_S_x,w_RS_S_y,w_RS_S_z,a_RS_S_x,a_RS_S_y,a_RS_S_z   (rad/s, m/s²)
//! mav0/imu0/sensor.yaml     T_BS, gyroscope_noise_density, gyroscope_random_walk,
//!                           accelerometer_noise_density, accelerometer_random_walk (continuous, SI)
//! mav0/state_groundtruth_estimate0/data.csv   (optional) #timestamp, p_RS_R (3), q_RS (w x y z), v_RS_R (3),
//!                           b_w_RS_S (3), b_a_RS_S (3): the IMU's pose in the world, Hamilton, w first
//! ```
//!
//! The CSV headers are checked for their leading `#` and their column count, not their exact names (writers
//! differ in spaces and units). The YAML files may begin with OpenCV's `%YAML:1.0` line, which is not YAML 1.2
//! and is skipped. The camera's pose in the IMU frame is `imu_T_BS⁻¹ · cam_T_BS`. The layout holds no time
//! offset, pixel noise or gravity: they are 0 s, [`DEFAULT_PIXEL_NOISE_PX`] and [`DEFAULT_GRAVITY_MPS2`].
//!
//! Images are read one at a time ([`read_gray_png`]); a corrupt or truncated one is an error naming its file, and
//! the callers ([`super::frontend`]) go on without that frame.

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix4};
use serde::Deserialize;

use super::files::{
    create, error, io, io_error, read_csv_checked, read_imu_rows, state_row_at, CameraConfig, FileError, GroundTruthRow,
};
use crate::camera::PinholeRadTan;
use crate::imu::{ImuNoise, ImuSample};
use crate::lie::se3::pose_from_matrix;

/// The pixel noise assumed for tracked corners (the layout has none), px: 0.5, as Basalt assumes for its KLT
/// tracks (`vio_obs_std_dev`). Our tracker's error against the true positions on the rendered rooms is 0.12–0.37 px
/// RMS over the estimator's window, and with 0.5 px the estimator's NEES on those tracks stays at or below its NEES
/// on ideal tracks of stated noise (BENCHMARKS.md, "Issue 16"); OpenVINS assumes 1 px. `liefuse vio --pixel-noise`
/// sets another.
pub const DEFAULT_PIXEL_NOISE_PX: f64 = 0.5;
/// The gravity assumed (the layout has none), m/s².
pub const DEFAULT_GRAVITY_MPS2: f64 = 9.81;
/// The largest image the reader decodes, bytes of decoded pixels (a 16-bit RGBA 4096×4096 image).
pub const MAX_IMAGE_BYTES: usize = 128 << 20;
/// The largest camera accepted, pixels (4096 × 4096): the front end's buffers are sized from it once.
pub const MAX_IMAGE_PIXELS: u64 = 4096 * 4096;

/// One image of `cam0/data.csv`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImageEntry {
    /// Time stamp, ns (camera clock).
    pub t_ns: i64,
    /// The file, `cam0/data/` joined with the row's file name.
    pub path: PathBuf,
}

/// A `mav0` folder read (images not decoded).
#[derive(Debug, Clone, PartialEq)]
pub struct Euroc {
    /// `imu0/data.csv`.
    pub imu: Vec<ImuSample<f64>>,
    /// `cam0/data.csv`, in time order.
    pub images: Vec<ImageEntry>,
    /// The camera and IMU from the two `sensor.yaml` (time offset 0, [`DEFAULT_PIXEL_NOISE_PX`],
    /// [`DEFAULT_GRAVITY_MPS2`]).
    pub camera: CameraConfig,
    /// `state_groundtruth_estimate0/data.csv`, when the folder has one.
    pub groundtruth: Option<Vec<GroundTruthRow>>,
}

/// A decoded grey image that owns its pixels (row-major, stride = width).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OwnedGray {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `width × height` grey levels.
    pub pixels: Vec<u8>,
}

#[derive(Deserialize)]
struct MatrixYaml {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

#[derive(Deserialize)]
struct CamSensorYaml {
    #[serde(rename = "T_BS")]
    t_bs: MatrixYaml,
    resolution: Vec<u32>,
    camera_model: String,
    intrinsics: Vec<f64>,
    distortion_model: String,
    distortion_coefficients: Vec<f64>,
    /// liefuse's extension: a rolling shutter's readout time, s (absent: a global shutter).
    #[serde(default)]
    readout_time_s: f64,
}

#[derive(Deserialize)]
struct ImuSensorYaml {
    #[serde(rename = "T_BS")]
    t_bs: Option<MatrixYaml>,
    gyroscope_noise_density: f64,
    gyroscope_random_walk: f64,
    accelerometer_noise_density: f64,
    accelerometer_random_walk: f64,
}

/// The text of a YAML file without OpenCV's `%YAML:1.0` directive (not YAML 1.2).
fn yaml_text(path: &Path) -> Result<String, FileError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, None, "cannot open", e))?;
    Ok(text.lines().filter(|l| !l.trim_start().starts_with("%YAML")).collect::<Vec<_>>().join("\n"))
}

fn pose(path: &Path, m: &MatrixYaml) -> Result<Isometry3<f64>, FileError> {
    if m.rows != 4 || m.cols != 4 || m.data.len() != 16 {
        return Err(error(
            path,
            None,
            format!("T_BS must be 4×4 with 16 numbers, got {}×{} with {}", m.rows, m.cols, m.data.len()),
        ));
    }
    if m.data.iter().any(|v| !v.is_finite()) {
        return Err(error(path, None, "T_BS has a value that is not finite"));
    }
    pose_from_matrix(&Matrix4::from_row_slice(&m.data))
        .map_err(|e| error(path, None, format!("T_BS is not a rigid motion: {e}")))
}

/// What a camera's `sensor.yaml` holds: image size, intrinsics and distortion, and its pose in the body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CamSensor {
    /// Image width, pixels.
    pub image_width: u32,
    /// Image height, pixels.
    pub image_height: u32,
    /// Intrinsics and distortion.
    pub camera: PinholeRadTan<f64>,
    /// `T_BS`: the camera's pose in the body frame.
    pub body_from_cam: Isometry3<f64>,
    /// `readout_time_s`, liefuse's extension for a rolling shutter (row `v` read at `t + (v/height − ½)·t_r`); 0
    /// when the file has none (a global shutter).
    pub readout_time_s: f64,
}

/// What an IMU's `sensor.yaml` holds: its noise densities and its pose in the body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSensor {
    /// The four continuous densities.
    pub noise: ImuNoise<f64>,
    /// `T_BS` (the identity when the file has none).
    pub body_from_imu: Isometry3<f64>,
}

/// Reads a camera's `sensor.yaml` (`cam0/sensor.yaml`).
pub fn read_cam_sensor(cam_yaml: &Path) -> Result<CamSensor, FileError> {
    let c: CamSensorYaml =
        serde_saphyr::from_str(&yaml_text(cam_yaml)?).map_err(|e| error(cam_yaml, None, e.to_string()))?;
    let bad = |m: String| Err(error(cam_yaml, None, m));
    if c.camera_model != "pinhole" {
        return bad(format!("camera_model `{}` is not supported (pinhole only)", c.camera_model));
    }
    if c.distortion_model != "radial-tangential" && c.distortion_model != "radtan" {
        return bad(format!("distortion_model `{}` is not supported (radial-tangential only)", c.distortion_model));
    }
    if c.resolution.len() != 2
        || c.resolution.contains(&0)
        || u64::from(c.resolution[0]) * u64::from(c.resolution[1]) > MAX_IMAGE_PIXELS
    {
        return bad(format!(
            "resolution must be [width, height], both positive, at most {MAX_IMAGE_PIXELS} pixels, got {:?}",
            c.resolution
        ));
    }
    let k = &c.intrinsics;
    if k.len() != 4 || k.iter().any(|v| !v.is_finite()) || k[0] <= 0.0 || k[1] <= 0.0 {
        return bad(format!("intrinsics must be [fu, fv, cu, cv] with fu, fv > 0, got {k:?}"));
    }
    let d = &c.distortion_coefficients;
    if d.len() != 4 || d.iter().any(|v| !v.is_finite()) {
        return bad(format!("distortion_coefficients must be 4 finite numbers [k1, k2, p1, p2], got {d:?}"));
    }
    if !(c.readout_time_s.is_finite() && c.readout_time_s.abs() < 1.0) {
        return bad(format!("readout_time_s must be finite and shorter than 1 s, got {}", c.readout_time_s));
    }
    Ok(CamSensor {
        image_width: c.resolution[0],
        image_height: c.resolution[1],
        camera: PinholeRadTan { fx: k[0], fy: k[1], cx: k[2], cy: k[3], distortion: [d[0], d[1], d[2], d[3]] },
        body_from_cam: pose(cam_yaml, &c.t_bs)?,
        readout_time_s: c.readout_time_s,
    })
}

/// Reads an IMU's `sensor.yaml` (`imu0/sensor.yaml`).
pub fn read_imu_sensor(imu_yaml: &Path) -> Result<ImuSensor, FileError> {
    let i: ImuSensorYaml =
        serde_saphyr::from_str(&yaml_text(imu_yaml)?).map_err(|e| error(imu_yaml, None, e.to_string()))?;
    for (name, v) in [
        ("gyroscope_noise_density", i.gyroscope_noise_density),
        ("gyroscope_random_walk", i.gyroscope_random_walk),
        ("accelerometer_noise_density", i.accelerometer_noise_density),
        ("accelerometer_random_walk", i.accelerometer_random_walk),
    ] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(error(imu_yaml, None, format!("{name} must be positive and finite, got {v}")));
        }
    }
    Ok(ImuSensor {
        noise: ImuNoise {
            gyro_noise_density: i.gyroscope_noise_density,
            accel_noise_density: i.accelerometer_noise_density,
            gyro_random_walk: i.gyroscope_random_walk,
            accel_random_walk: i.accelerometer_random_walk,
        },
        body_from_imu: match &i.t_bs {
            Some(m) => pose(imu_yaml, m)?,
            None => Isometry3::identity(),
        },
    })
}

/// The [`CameraConfig`] of a camera and an IMU with the layout's assumptions (time offset 0,
/// [`DEFAULT_PIXEL_NOISE_PX`], [`DEFAULT_GRAVITY_MPS2`]), for a camera posed `imu_from_cam` in the IMU frame.
pub fn camera_config(
    image_width: u32,
    image_height: u32,
    camera: PinholeRadTan<f64>,
    imu_from_cam: Isometry3<f64>,
    imu: ImuNoise<f64>,
) -> CameraConfig {
    CameraConfig {
        image_width,
        image_height,
        camera,
        imu_from_cam,
        time_offset_s: 0.0,
        readout_time_s: 0.0,
        imu_shape: None,
        pixel_noise_px: DEFAULT_PIXEL_NOISE_PX,
        imu,
        gravity_mps2: DEFAULT_GRAVITY_MPS2,
    }
}

/// Reads `cam0/sensor.yaml` and `imu0/sensor.yaml` into a [`CameraConfig`].
pub fn read_sensors(cam_yaml: &Path, imu_yaml: &Path) -> Result<CameraConfig, FileError> {
    let c = read_cam_sensor(cam_yaml)?;
    let i = read_imu_sensor(imu_yaml)?;
    let imu_from_cam = i.body_from_imu.inverse() * c.body_from_cam;
    let config = camera_config(c.image_width, c.image_height, c.camera, imu_from_cam, i.noise);
    Ok(CameraConfig { readout_time_s: c.readout_time_s, ..config })
}

/// A header line that starts with `#` and has `columns` fields.
fn header(columns: usize) -> impl FnOnce(&str) -> Result<(), String> {
    move |first: &str| {
        let n = first.split(',').count();
        if first.trim_start().starts_with('#') && n == columns {
            Ok(())
        } else {
            Err(format!("header `{}` is not a `#` line of {columns} columns", first.trim()))
        }
    }
}

fn timestamp(field: &str) -> Result<i64, String> {
    field.parse::<i64>().map_err(|_| format!("timestamp `{field}` is not an integer number of nanoseconds"))
}

/// Reads `imu0/data.csv`.
pub fn read_imu(path: &Path) -> Result<Vec<ImuSample<f64>>, FileError> {
    let names = [["w_RS_S_x", "w_RS_S_y", "w_RS_S_z"], ["a_RS_S_x", "a_RS_S_y", "a_RS_S_z"]];
    read_imu_rows(path, header(7), 7, timestamp, names)
}

/// Reads `cam0/data.csv`: times strictly increasing, file names relative to `cam0/data/` (no `..`, not absolute).
pub fn read_image_list(path: &Path) -> Result<Vec<ImageEntry>, FileError> {
    let dir = path.parent().unwrap_or(Path::new(".")).join("data");
    let mut out: Vec<ImageEntry> = Vec::new();
    read_csv_checked(path, header(2), 2, |_, f| {
        let t_ns = timestamp(f[0])?;
        if let Some(last) = out.last().filter(|l| t_ns <= l.t_ns) {
            return Err(format!("timestamp {t_ns} does not increase (previous {})", last.t_ns));
        }
        let name = Path::new(f[1]);
        if f[1].is_empty()
            || name.is_absolute()
            || name.components().any(|c| matches!(c, std::path::Component::ParentDir))
        {
            return Err(format!("file name `{}` is not a plain name under cam0/data", f[1]));
        }
        out.push(ImageEntry { t_ns, path: dir.join(name) });
        Ok(())
    })?;
    if out.is_empty() {
        return Err(error(path, None, "no images"));
    }
    Ok(out)
}

/// Reads `state_groundtruth_estimate0/data.csv` (17 columns; quaternions of unit norm within 1e-6).
pub fn read_groundtruth(path: &Path) -> Result<Vec<GroundTruthRow>, FileError> {
    let mut out: Vec<GroundTruthRow> = Vec::new();
    read_csv_checked(path, header(17), 17, |_, f| {
        out.push(state_row_at(timestamp(f[0])?, "timestamp", f, out.last().map(|r| r.t_ns))?);
        Ok(())
    })?;
    if out.is_empty() {
        return Err(error(path, None, "no rows"));
    }
    Ok(out)
}

impl Euroc {
    /// Reads a `mav0` folder (module documentation). The images are listed, not decoded.
    pub fn read(mav0: &Path) -> Result<Self, FileError> {
        let gt = mav0.join("state_groundtruth_estimate0/data.csv");
        Ok(Euroc {
            imu: read_imu(&mav0.join("imu0/data.csv"))?,
            images: read_image_list(&mav0.join("cam0/data.csv"))?,
            camera: read_sensors(&mav0.join("cam0/sensor.yaml"), &mav0.join("imu0/sensor.yaml"))?,
            groundtruth: if gt.exists() { Some(read_groundtruth(&gt)?) } else { None },
        })
    }

    /// Writes the folder's CSV and YAML files (not the images: [`write_gray_png`] each to its entry's path). The
    /// IMU is the body frame (`imu0` `T_BS` the identity); a time offset or pixel noise is not written (the layout
    /// has no place for them).
    pub fn write(&self, mav0: &Path) -> Result<(), FileError> {
        for sub in ["cam0/data", "imu0", "state_groundtruth_estimate0"] {
            let d = mav0.join(sub);
            std::fs::create_dir_all(&d).map_err(|e| io_error(&d, None, "cannot create", e))?;
        }
        let p = mav0.join("imu0/data.csv");
        write_lines(&p, "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]", self.imu.iter().map(|s| {
            let (g, a) = (s.gyr_body_rps, s.acc_body_mps2);
            format!("{},{},{},{},{},{},{}", s.t_ns, g.x, g.y, g.z, a.x, a.y, a.z)
        }))?;
        let p = mav0.join("cam0/data.csv");
        write_lines(
            &p,
            "#timestamp [ns],filename",
            self.images.iter().map(|i| {
                let name = i.path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                format!("{},{name}", i.t_ns)
            }),
        )?;
        if let Some(gt) = &self.groundtruth {
            let p = mav0.join("state_groundtruth_estimate0/data.csv");
            write_lines(&p, "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]", gt.iter().map(|r| {
                let p = r.world_from_body.translation.vector;
                let q = r.world_from_body.rotation.quaternion();
                let (v, bg, ba) = (r.vel_world_mps, r.gyro_bias_rps, r.accel_bias_mps2);
                let values = [p.x, p.y, p.z, q.w, q.i, q.j, q.k, v.x, v.y, v.z, bg.x, bg.y, bg.z, ba.x, ba.y, ba.z];
                let mut line = r.t_ns.to_string();
                for x in values {
                    line.push(',');
                    line.push_str(&x.to_string());
                }
                line
            }))?;
        }
        let c = &self.camera;
        let m = c.imu_from_cam.to_homogeneous();
        let t: Vec<String> = (0..16).map(|k| m[(k / 4, k % 4)].to_string()).collect();
        let k = &c.camera;
        let d = k.distortion;
        let cam = format!(
            "%YAML:1.0\n---\n# written by liefuse (liefuse::vio::euroc)\nsensor_type: camera\ncomment: cam0\n\
             T_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\nrate_hz: 0\nresolution: [{}, {}]\ncamera_model: pinhole\n\
             intrinsics: [{}, {}, {}, {}] #fu, fv, cu, cv\ndistortion_model: radial-tangential\n\
             distortion_coefficients: [{}, {}, {}, {}]\n{}",
            t.join(", "),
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
            if c.readout_time_s == 0.0 {
                String::new()
            } else {
                format!(
                    "readout_time_s: {} # liefuse: rolling shutter, row v read at t + (v/height - 1/2)*this\n",
                    c.readout_time_s
                )
            }
        );
        let p = mav0.join("cam0/sensor.yaml");
        std::fs::write(&p, cam).map_err(io(&p))?;
        let n = &c.imu;
        let imu = format!(
            "%YAML:1.0\n---\nsensor_type: imu\ncomment: imu0\nT_BS:\n  cols: 4\n  rows: 4\n  \
             data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\nrate_hz: 0\n\
             gyroscope_noise_density: {}\ngyroscope_random_walk: {}\naccelerometer_noise_density: {}\n\
             accelerometer_random_walk: {}\n",
            n.gyro_noise_density, n.gyro_random_walk, n.accel_noise_density, n.accel_random_walk
        );
        let p = mav0.join("imu0/sensor.yaml");
        std::fs::write(&p, imu).map_err(io(&p))
    }
}

fn write_lines(path: &Path, header: &str, lines: impl Iterator<Item = String>) -> Result<(), FileError> {
    let mut w = create(path)?;
    let run = |w: &mut BufWriter<File>| -> std::io::Result<()> {
        writeln!(w, "{header}")?;
        for l in lines {
            writeln!(w, "{l}")?;
        }
        w.flush()
    };
    run(&mut w).map_err(io(path))
}

/// The grey level of an RGB pixel, `(299 R + 587 G + 114 B) / 1000` rounded (ITU-R BT.601), as the PNG and the
/// ROS image readers convert colour.
pub fn gray_from_rgb(r: u8, g: u8, b: u8) -> u8 {
    ((299 * u32::from(r) + 587 * u32::from(g) + 114 * u32::from(b) + 500) / 1000) as u8
}

/// Decodes a PNG file into 8-bit grey ([`decode_gray_png`]). Any failure (missing file, not a PNG, truncated
/// data, a bad checksum) is an error that names the file.
pub fn read_gray_png(path: &Path) -> Result<OwnedGray, String> {
    let name = path.display();
    let file = File::open(path).map_err(|e| format!("{name}: cannot open: {e}"))?;
    decode_gray_png(BufReader::new(file)).map_err(|e| format!("{name}: {e}"))
}

/// Decodes a PNG stream into 8-bit grey: 16-bit samples keep their high byte, grey+alpha and RGBA drop the alpha,
/// RGB becomes [`gray_from_rgb`], palettes are expanded. At most [`MAX_IMAGE_BYTES`] decoded.
pub fn decode_gray_png<R: std::io::Read>(source: R) -> Result<OwnedGray, String> {
    let mut decoder = png::Decoder::new(source);
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    decoder.set_limits(png::Limits { bytes: MAX_IMAGE_BYTES });
    let mut reader = decoder.read_info().map_err(|e| format!("not a readable PNG: {e}"))?;
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(|e| format!("corrupt or truncated PNG: {e}"))?;
    let (width, height) = (info.width as usize, info.height as usize);
    let line = info.line_size;
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => return Err("a palette image was not expanded".to_owned()),
    };
    if info.bit_depth != png::BitDepth::Eight {
        return Err(format!("{:?} bits per sample after conversion, expected 8", info.bit_depth));
    }
    let mut pixels = Vec::with_capacity(width * height);
    for y in 0..height {
        let row = &buf[y * line..y * line + width * channels];
        match channels {
            1 => pixels.extend_from_slice(row),
            2 => pixels.extend(row.chunks_exact(2).map(|p| p[0])),
            _ => pixels.extend(row.chunks_exact(channels).map(|p| gray_from_rgb(p[0], p[1], p[2]))),
        }
    }
    Ok(OwnedGray { width, height, pixels })
}

/// Writes 8-bit grey pixels (`width × height`, row-major) as a PNG.
pub fn write_gray_png(path: &Path, width: usize, height: usize, pixels: &[u8]) -> Result<(), FileError> {
    if pixels.len() != width * height || width == 0 || height == 0 {
        return Err(error(path, None, format!("{} pixels for a {width}×{height} image", pixels.len())));
    }
    let (w32, h32) = match (u32::try_from(width), u32::try_from(height)) {
        (Ok(w), Ok(h)) => (w, h),
        _ => return Err(error(path, None, "image too large for PNG")),
    };
    let file = create(path)?;
    let mut encoder = png::Encoder::new(file, w32, h32);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Fast);
    let png_error = |e: png::EncodingError| error(path, None, format!("cannot write the PNG: {e}"));
    let mut writer = encoder.write_header().map_err(png_error)?;
    writer.write_image_data(pixels).map_err(png_error)?;
    writer.finish().map_err(png_error)
}
