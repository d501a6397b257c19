//! ROS 2 image logs (feature `mcap`): the visual-inertial input of a robot's MCAP recording, read for the front end
//! and the estimator, and written (for tests, and by `liefuse sim-vio --render --mcap`).
//!
//! **Read.** Channels are found by schema, CDR-encoded (`ros2msg` schemas, as `ros2 bag record` writes them):
//!
//! - images: `sensor_msgs/msg/Image` with encoding `mono8`, `8UC1`, `mono16`, `16UC1` (high byte kept), `rgb8`,
//!   `bgr8`, `8UC3` (as BGR), `rgba8`, `bgra8` (colour to grey by [`gray_from_rgb`]), or
//!   `sensor_msgs/msg/CompressedImage` holding PNG or JPEG (its luma); one topic (the first found, or [`LogOptions::image_topic`]);
//! - the camera model: `sensor_msgs/msg/CameraInfo` (the topic beside the image topic, e.g. `/cam0/camera_info`
//!   for `/cam0/image_raw`, else the only one, or [`LogOptions::camera_info_topic`]): `k` gives `fx, fy, cx, cy`,
//!   `d` with `distortion_model` `plumb_bob` (or `radtan`) gives `k1, k2, p1, p2` (a nonzero `k3` is refused:
//!   the model has none); the first valid message is used;
//! - the IMU: `sensor_msgs/msg/Imu` (CDR or JSON, as the attitude replay reads it), ordered by stamp, duplicate
//!   stamps and non-finite readings dropped and counted;
//! - the camera's pose in the IMU frame: `tf2_msgs/msg/TFMessage` on `/tf_static` (ROS's convention: a transform
//!   is the child frame's pose in its parent, `p_parent = T · p_child`), from the IMU message's `frame_id` to the
//!   image's, through any chain of frames with a common root.
//!
//! [`LogOptions::camera_yaml`] (a EuRoC `cam0/sensor.yaml`) replaces the camera model and the extrinsics;
//! [`LogOptions::imu_yaml`] (a EuRoC `imu0/sensor.yaml`) gives the IMU's noise densities, which ROS messages do
//! not carry: without it they are [`DEFAULT_IMU_NOISE`]. Time offset 0, pixel noise and gravity as
//! [`super::euroc`]. Stamps are the header stamps (the log time when a stamp is zero), on one clock.
//!
//! The log is read twice: once for everything but the pixels ([`ImageLog::read`]), then image by image through the
//! front end ([`ImageLog::track`]), so memory holds one image at a time. An image that cannot be decoded (an
//! unsupported encoding, fewer bytes than its rows, a corrupt PNG) is left out with a reason that names its topic
//! and index, and the run goes on. A truncated or corrupt file stops the reading where the damage is: everything
//! before it is used, and [`ImageLog::failure`] says why it stopped.
//!
//! **Write.** [`write_image_log`] writes a [`Euroc`] folder as such a log (mono8 images on `/cam0/image_raw`,
//! `/cam0/camera_info` with each image, `/imu0`, one `/tf_static` from `imu0` to `cam0`), and [`write_pose_log`]
//! the estimator's poses as `geometry_msgs/msg/PoseStamped` on [`POSE_TOPIC`] (frame `world`, z up).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Isometry3, Quaternion as NQuaternion, Translation3, UnitQuaternion, Vector3 as NVector3};
use serde::Serialize;

use super::euroc::{
    camera_config, decode_gray_png, gray_from_rgb, read_cam_sensor, read_gray_png, read_imu_sensor, Euroc, OwnedGray,
    MAX_IMAGE_BYTES, MAX_IMAGE_PIXELS,
};
use super::files::{CameraConfig, EstimateRow, FileError};
use super::frontend::{camera_tracker_config, FrontendRun, FrontendRunner};
use crate::camera::PinholeRadTan;
use crate::imu::{ImuNoise, ImuSample};
use crate::replay::messages::{self, Encoding, Header, Imu, Pose, PoseStamped, Quaternion, Time, Vector3};
use crate::vision::VisionError;

/// Topic of the pose estimates written by [`write_pose_log`].
pub const POSE_TOPIC: &str = "/liefuse/pose";
/// The IMU noise densities assumed without [`LogOptions::imu_yaml`]: EuRoC MAV's ADIS16448 (its `imu0/sensor.yaml`).
pub const DEFAULT_IMU_NOISE: ImuNoise<f64> = ImuNoise {
    gyro_noise_density: 1.6968e-4,
    accel_noise_density: 2.0e-3,
    gyro_random_walk: 1.9393e-5,
    accel_random_walk: 3.0e-3,
};
/// The largest MCAP record read (also inside a compressed chunk), bytes: the bound on memory.
pub const MAX_RECORD_BYTES: usize = 256 << 20;

const IMAGE_SCHEMAS: [&str; 2] = ["sensor_msgs/msg/Image", "sensor_msgs/Image"];
const COMPRESSED_SCHEMAS: [&str; 2] = ["sensor_msgs/msg/CompressedImage", "sensor_msgs/CompressedImage"];
const CAMERA_INFO_SCHEMAS: [&str; 2] = ["sensor_msgs/msg/CameraInfo", "sensor_msgs/CameraInfo"];
const IMU_SCHEMAS: [&str; 2] = ["sensor_msgs/msg/Imu", "sensor_msgs/Imu"];
const TF_SCHEMAS: [&str; 2] = ["tf2_msgs/msg/TFMessage", "tf2_msgs/TFMessage"];

/// What to read from a log and what to assume.
#[derive(Clone, Debug, Default)]
pub struct LogOptions {
    /// The image topic (`sensor_msgs/msg/Image` or `CompressedImage`); `None` takes the first found.
    pub image_topic: Option<String>,
    /// The `CameraInfo` topic; `None` takes the one beside the image topic, or the only one.
    pub camera_info_topic: Option<String>,
    /// The IMU topic; `None` takes the first found.
    pub imu_topic: Option<String>,
    /// A EuRoC `cam0/sensor.yaml` replacing `CameraInfo` and `/tf_static` (intrinsics, distortion, `T_BS`).
    pub camera_yaml: Option<PathBuf>,
    /// A EuRoC `imu0/sensor.yaml`: the IMU's noise densities (and its `T_BS`, with `camera_yaml`).
    pub imu_yaml: Option<PathBuf>,
}

/// Why a log cannot be used.
#[derive(Debug)]
pub enum LogError {
    /// The file could not be opened or created.
    Open {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A sensor file given in the options could not be read.
    Sensors(FileError),
    /// The log lacks what the run needs, or holds it in a form that cannot be used (the message says which).
    Unusable(String),
    /// The log could not be written.
    Write(mcap::McapError),
    /// A message could not be encoded as CDR.
    Encode(cdr::Error),
}

impl core::fmt::Display for LogError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Open { path, source } => write!(f, "{}: {source}", path.display()),
            Self::Sensors(e) => write!(f, "{e}"),
            Self::Unusable(m) => write!(f, "{m}"),
            Self::Write(e) => write!(f, "cannot write the MCAP file: {e}"),
            Self::Encode(e) => write!(f, "cannot encode a message as CDR: {e}"),
        }
    }
}

impl std::error::Error for LogError {}

/// Where each part of the camera configuration came from, for the user.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Sources {
    /// The camera model: the `CameraInfo` topic or the YAML file.
    pub intrinsics: String,
    /// The extrinsics: the frames joined through `/tf_static`, or the YAML file.
    pub extrinsics: String,
    /// The IMU noise: the YAML file or the default.
    pub imu_noise: String,
}

/// A log read for a run, without its pixels.
#[derive(Clone, Debug)]
pub struct ImageLog {
    /// The file.
    pub path: PathBuf,
    /// IMU samples, stamps strictly increasing.
    pub imu: Vec<ImuSample<f64>>,
    /// The camera, its pose in the IMU frame and the IMU noise.
    pub camera: CameraConfig,
    /// Where they came from.
    pub sources: Sources,
    /// The image topic.
    pub image_topic: String,
    /// Image messages on it.
    pub images: usize,
    /// The IMU topic.
    pub imu_topic: String,
    /// Messages left out while reading (not images: those are in the front end's run), by cause.
    pub skipped: BTreeMap<&'static str, u64>,
    /// Why the reading stopped before the end of the file, if it did.
    pub failure: Option<String>,
    image_channel: u16,
    compressed: bool,
}

/// What [`ImageLog::track`] made: the front end's run, and why the reading stopped early if it did.
#[derive(Debug, Default)]
pub struct LogRun {
    /// The tracks and the images left out.
    pub frontend: FrontendRun,
    /// Why the second reading stopped before the end of the file.
    pub failure: Option<String>,
}

/// A CDR reader over one message: the encapsulation header, then fields aligned to their size from its end.
struct Cdr<'a> {
    data: &'a [u8],
    at: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    fn new(data: &'a [u8]) -> Result<Self, String> {
        match data {
            [0, kind @ (0 | 1), _, _, ..] => Ok(Self { data, at: 4, little: *kind == 1 }),
            [a, b, _, _, ..] => Err(format!("CDR encapsulation {a:#04x}{b:02x} is not plain CDR (BE or LE)")),
            _ => Err(format!("{} bytes is too short for a CDR message", data.len())),
        }
    }

    fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8], String> {
        let start = 4 + (self.at - 4).next_multiple_of(align);
        let end = start.checked_add(n).filter(|&e| e <= self.data.len()).ok_or_else(|| {
            format!("the message ends at byte {} where {n} more bytes are due at {start}", self.data.len())
        })?;
        self.at = end;
        Ok(&self.data[start..end])
    }

    fn u32(&mut self) -> Result<u32, String> {
        let b: [u8; 4] = self.take(4, 4)?.try_into().map_err(|_| "CDR: u32".to_owned())?;
        Ok(if self.little { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) })
    }

    fn f64(&mut self) -> Result<f64, String> {
        let b: [u8; 8] = self.take(8, 8)?.try_into().map_err(|_| "CDR: f64".to_owned())?;
        Ok(if self.little { f64::from_le_bytes(b) } else { f64::from_be_bytes(b) })
    }

    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1, 1)?[0])
    }

    /// A sequence of `size`-byte elements: its length, checked against what the message holds.
    fn sequence(&mut self, size: usize) -> Result<usize, String> {
        let n = self.u32()? as usize;
        let room = self.data.len() - self.at;
        if n.saturating_mul(size) > room {
            return Err(format!("a sequence claims {n} elements of {size} bytes, the message has {room} left"));
        }
        Ok(n)
    }

    fn bytes(&mut self) -> Result<&'a [u8], String> {
        let n = self.sequence(1)?;
        self.take(n, 1)
    }

    fn string(&mut self) -> Result<String, String> {
        let raw = self.bytes()?;
        let raw = raw.strip_suffix(&[0]).unwrap_or(raw);
        String::from_utf8(raw.to_vec()).map_err(|_| "a string is not UTF-8".to_owned())
    }

    fn f64s<const N: usize>(&mut self) -> Result<[f64; N], String> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }

    /// `std_msgs/msg/Header`: the stamp (`None` when zero or negative) and the frame.
    fn header(&mut self) -> Result<(Option<u64>, String), String> {
        let sec = self.u32()? as i32;
        let nanosec = self.u32()?;
        let stamp = Time { sec, nanosec }.to_ns();
        Ok((stamp, self.string()?))
    }
}

/// A decoded `sensor_msgs/msg/Image` or `CompressedImage`, pixels borrowed.
struct ImageMessage<'a> {
    stamp_ns: Option<u64>,
    frame_id: String,
    /// `(width, height, encoding, big endian, step)` of a raw image; `None` for a compressed one.
    raw: Option<(u32, u32, String, bool, u32)>,
    /// The compressed image's format.
    format: String,
    data: &'a [u8],
}

fn decode_image(data: &[u8], compressed: bool) -> Result<ImageMessage<'_>, String> {
    let mut c = Cdr::new(data)?;
    let (stamp_ns, frame_id) = c.header()?;
    if compressed {
        let format = c.string()?;
        return Ok(ImageMessage { stamp_ns, frame_id, raw: None, format, data: c.bytes()? });
    }
    let height = c.u32()?;
    let width = c.u32()?;
    let encoding = c.string()?;
    let big = c.u8()? != 0;
    let step = c.u32()?;
    Ok(ImageMessage {
        stamp_ns,
        frame_id,
        raw: Some((width, height, encoding, big, step)),
        format: String::new(),
        data: c.bytes()?,
    })
}

/// The grey image of a message (module documentation for the encodings).
fn image_to_gray(m: &ImageMessage<'_>) -> Result<OwnedGray, String> {
    let Some((width, height, encoding, big, step)) = &m.raw else {
        let format = m.format.to_ascii_lowercase();
        if format.contains("png") {
            return decode_gray_png(std::io::Cursor::new(m.data));
        }
        if format.contains("jpeg") || format.contains("jpg") {
            return decode_gray_jpeg(m.data);
        }
        return Err(format!("compressed format `{}` is not supported (PNG or JPEG)", m.format));
    };
    let (w, h, step) = (*width as usize, *height as usize, *step as usize);
    let channels = match encoding.as_str() {
        "mono8" | "8UC1" => 1,
        "mono16" | "16UC1" => 2,
        "rgb8" | "bgr8" | "8UC3" => 3,
        "rgba8" | "bgra8" | "8UC4" => 4,
        other => {
            return Err(format!(
                "encoding `{other}` is not supported (mono8, mono16, rgb8, bgr8, rgba8, bgra8, 8UC1, 16UC1, 8UC3, 8UC4)"
            ))
        }
    };
    if w == 0 || h == 0 || w.saturating_mul(h).saturating_mul(channels) > MAX_IMAGE_BYTES {
        return Err(format!("{w}×{h} is empty or larger than {MAX_IMAGE_BYTES} bytes"));
    }
    if step < w * channels {
        return Err(format!("step {step} is shorter than a row of {w} {encoding} pixels"));
    }
    let needed = step * (h - 1) + w * channels;
    if m.data.len() < needed {
        return Err(format!("truncated: {} bytes for {h} rows of step {step} ({needed} needed)", m.data.len()));
    }
    let bgr = encoding.starts_with("bgr") || encoding.starts_with("8UC");
    let mut pixels = Vec::with_capacity(w * h);
    for y in 0..h {
        let row = &m.data[y * step..y * step + w * channels];
        match channels {
            1 => pixels.extend_from_slice(row),
            2 => pixels.extend(row.chunks_exact(2).map(|p| if *big { p[0] } else { p[1] })),
            _ if bgr => pixels.extend(row.chunks_exact(channels).map(|p| gray_from_rgb(p[2], p[1], p[0]))),
            _ => pixels.extend(row.chunks_exact(channels).map(|p| gray_from_rgb(p[0], p[1], p[2]))),
        }
    }
    Ok(OwnedGray { width: w, height: h, pixels })
}

/// Decodes a JPEG into its luma channel (a colour JPEG's Y, as libjpeg's grey output is), strictly (a truncated
/// or corrupt stream is an error, not grey fill), at most
/// [`MAX_IMAGE_PIXELS`].
fn decode_gray_jpeg(data: &[u8]) -> Result<OwnedGray, String> {
    use zune_core::{bytestream::ZCursor, colorspace::ColorSpace, options::DecoderOptions};
    let side = MAX_IMAGE_PIXELS.isqrt() as usize;
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::Luma)
        .set_max_width(side)
        .set_max_height(side)
        .set_strict_mode(true);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(data), options);
    let pixels = decoder.decode().map_err(|e| format!("corrupt or truncated JPEG: {e:?}"))?;
    let info = decoder.info().ok_or("a JPEG without its header")?;
    let (width, height) = (usize::from(info.width), usize::from(info.height));
    if pixels.len() != width * height {
        return Err(format!("the JPEG decoded to {} bytes for {width}×{height} grey pixels", pixels.len()));
    }
    Ok(OwnedGray { width, height, pixels })
}

/// What a `CameraInfo` message gives the run.
#[derive(Clone, Debug, PartialEq)]
struct CameraInfo {
    frame_id: String,
    width: u32,
    height: u32,
    camera: PinholeRadTan<f64>,
}

fn decode_camera_info(data: &[u8]) -> Result<CameraInfo, String> {
    let mut c = Cdr::new(data)?;
    let (_, frame_id) = c.header()?;
    let height = c.u32()?;
    let width = c.u32()?;
    let model = c.string()?;
    let n = c.sequence(8)?;
    let mut d = Vec::with_capacity(n);
    for _ in 0..n {
        d.push(c.f64()?);
    }
    let k: [f64; 9] = c.f64s()?;
    if !matches!(model.as_str(), "plumb_bob" | "radtan" | "radial-tangential") {
        return Err(format!("distortion_model `{model}` is not supported (plumb_bob: k1, k2, p1, p2)"));
    }
    if !(4..=5).contains(&d.len()) || d.get(4).is_some_and(|&k3| k3 != 0.0) {
        return Err(format!("d must be [k1, k2, p1, p2] or with k3 = 0, got {d:?}"));
    }
    let (fx, fy, cx, cy) = (k[0], k[4], k[2], k[5]);
    let pixels = u64::from(width) * u64::from(height);
    if !(fx > 0.0 && fy > 0.0) || k.iter().chain(&d).any(|v| !v.is_finite()) || pixels == 0 || pixels > MAX_IMAGE_PIXELS
    {
        return Err(format!(
            "k {k:?} and d {d:?} must be finite with fx, fy > 0, and the size {width}×{height} positive, at most {MAX_IMAGE_PIXELS} pixels"
        ));
    }
    Ok(CameraInfo {
        frame_id,
        width,
        height,
        camera: PinholeRadTan { fx, fy, cx, cy, distortion: [d[0], d[1], d[2], d[3]] },
    })
}

/// The transforms of a `TFMessage`: `(parent, child, parent_from_child)`.
fn decode_tf(data: &[u8]) -> Result<Vec<(String, String, Isometry3<f64>)>, String> {
    let mut c = Cdr::new(data)?;
    // Each transform takes at least 8 (stamp) + 4 + 4 (two strings) + 56 (seven f64) bytes.
    let n = c.sequence(72)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let (_, parent) = c.header()?;
        let child = c.string()?;
        let [x, y, z]: [f64; 3] = c.f64s()?;
        let [qx, qy, qz, qw]: [f64; 4] = c.f64s()?;
        let q = NQuaternion::new(qw, qx, qy, qz);
        let norm = q.norm();
        let unit = (norm - 1.0).abs() < 1e-3;
        if ![x, y, z].iter().all(|v| v.is_finite()) || !unit {
            return Err(format!("the transform {parent} → {child} is not finite or its quaternion not of unit norm"));
        }
        out.push((
            parent,
            child,
            Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_quaternion(q)),
        ));
    }
    Ok(out)
}

/// The pose of frame `to` in frame `from` (`p_from = T · p_to`) through a tree of `(parent, child, T)` transforms.
fn frame_pose(tree: &[(String, String, Isometry3<f64>)], from: &str, to: &str) -> Result<Isometry3<f64>, String> {
    // The pose of `frame` in each of its ancestors, nearest first (the frame itself with the identity).
    let chain = |frame: &str| {
        let mut out = vec![(frame.to_owned(), Isometry3::identity())];
        while out.len() <= tree.len() {
            let (last, pose) = out[out.len() - 1].clone();
            let Some((parent, _, t)) = tree.iter().rev().find(|(_, c, _)| *c == last) else { break };
            out.push((parent.clone(), t * pose));
        }
        out
    };
    let (up_from, up_to) = (chain(from), chain(to));
    for (ancestor, root_from_to) in &up_to {
        if let Some((_, root_from_from)) = up_from.iter().find(|(a, _)| a == ancestor) {
            return Ok(root_from_from.inverse() * root_from_to);
        }
    }
    Err(format!("no chain of /tf_static transforms joins `{from}` and `{to}`"))
}

/// What a channel is to the image reader.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Role {
    Image { compressed: bool },
    CameraInfo,
    Imu(Encoding),
    Tf,
    Other,
}

fn role_of(channel: &mcap::Channel) -> Role {
    let schema = channel.schema.as_ref().map(|s| s.name.as_str()).unwrap_or_default();
    let cdr = channel.message_encoding == "cdr";
    match schema {
        s if cdr && IMAGE_SCHEMAS.contains(&s) => Role::Image { compressed: false },
        s if cdr && COMPRESSED_SCHEMAS.contains(&s) => Role::Image { compressed: true },
        s if cdr && CAMERA_INFO_SCHEMAS.contains(&s) => Role::CameraInfo,
        s if cdr && TF_SCHEMAS.contains(&s) && channel.topic.ends_with("tf_static") => Role::Tf,
        s if IMU_SCHEMAS.contains(&s) => Encoding::of(&channel.message_encoding).map_or(Role::Other, Role::Imu),
        _ => Role::Other,
    }
}

fn open(path: &Path) -> Result<BufReader<File>, LogError> {
    File::open(path).map(BufReader::new).map_err(|source| LogError::Open { path: path.to_owned(), source })
}

/// The messages of a file, with the record-length bound.
fn messages(path: &Path) -> Result<impl Iterator<Item = Result<mcap::Message<'static>, mcap::McapError>>, LogError> {
    Ok(crate::replay::message_reader(open(path)?, MAX_RECORD_BYTES))
}

/// The namespace of a topic: everything before its last `/`.
fn namespace(topic: &str) -> &str {
    topic.rsplit_once('/').map_or("", |(ns, _)| ns)
}

impl ImageLog {
    /// Reads everything of `path` but the pixels (module documentation).
    pub fn read(path: &Path, options: &LogOptions) -> Result<Self, LogError> {
        let unusable = |m: String| LogError::Unusable(format!("{}: {m}", path.display()));
        let mut roles: BTreeMap<u16, Role> = BTreeMap::new();
        let mut topics: BTreeMap<u16, (String, String)> = BTreeMap::new();
        let mut image: Option<(u16, String, bool)> = None;
        let (mut images, mut image_frame) = (0usize, None::<String>);
        let mut imu_channel: Option<(u16, String)> = None;
        let (mut imu, mut imu_frame) = (Vec::<ImuSample<f64>>::new(), None::<String>);
        let mut infos: BTreeMap<String, Result<CameraInfo, String>> = BTreeMap::new();
        let mut tf: Vec<(String, String, Isometry3<f64>)> = Vec::new();
        let mut skipped: BTreeMap<&'static str, u64> = BTreeMap::new();
        let mut failure = None;
        for (read, message) in messages(path)?.enumerate() {
            let message = match message {
                Ok(m) => m,
                Err(e) => {
                    failure = Some(format!("{}: the reading stopped after {read} messages: {e}", path.display()));
                    break;
                }
            };
            let channel = &message.channel;
            let role = *roles.entry(channel.id).or_insert_with(|| {
                let schema = channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
                topics.insert(channel.id, (channel.topic.clone(), schema));
                role_of(channel)
            });
            let topic = channel.topic.as_str();
            let stamp = |s: Option<u64>| s.unwrap_or(message.log_time);
            match role {
                Role::Image { compressed } => {
                    let wanted = options.image_topic.as_deref().is_none_or(|t| t == topic);
                    if image.is_none() && wanted {
                        image = Some((channel.id, topic.to_owned(), compressed));
                    }
                    if image.as_ref().is_some_and(|i| i.0 == channel.id) {
                        images += 1;
                        if image_frame.is_none() {
                            image_frame = decode_image(&message.data, compressed).ok().map(|m| m.frame_id);
                        }
                    }
                }
                Role::CameraInfo => {
                    let slot = infos.entry(topic.to_owned()).or_insert_with(|| Err("no valid message".to_owned()));
                    if slot.is_err() {
                        *slot = decode_camera_info(&message.data);
                    }
                }
                Role::Tf => match decode_tf(&message.data) {
                    Ok(t) => tf.extend(t),
                    Err(_) => *skipped.entry("undecodable /tf_static message").or_default() += 1,
                },
                Role::Imu(encoding) => {
                    let wanted = options.imu_topic.as_deref().is_none_or(|t| t == topic);
                    if imu_channel.is_none() && wanted {
                        imu_channel = Some((channel.id, topic.to_owned()));
                    }
                    if imu_channel.as_ref().is_none_or(|i| i.0 != channel.id) {
                        continue;
                    }
                    let m: Imu = match encoding.decode(&message.data) {
                        Ok(m) => m,
                        Err(_) => {
                            *skipped.entry("undecodable IMU message").or_default() += 1;
                            continue;
                        }
                    };
                    imu_frame.get_or_insert_with(|| m.header.frame_id.clone());
                    let (g, a) = (m.angular_velocity, m.linear_acceleration);
                    let (gyr, acc) = (NVector3::new(g.x, g.y, g.z), NVector3::new(a.x, a.y, a.z));
                    let t = i64::try_from(stamp(m.header.stamp.to_ns())).ok();
                    match t {
                        Some(t_ns) if gyr.iter().chain(acc.iter()).all(|v| v.is_finite()) => {
                            imu.push(ImuSample { t_ns, gyr_body_rps: gyr, acc_body_mps2: acc });
                        }
                        _ => *skipped.entry("IMU reading not finite, or stamp beyond the i64 clock").or_default() += 1,
                    }
                }
                Role::Other => {}
            }
        }
        let seen = || topics.values().map(|(t, s)| format!("{t} ({s})")).collect::<Vec<_>>().join(", ");
        let Some((image_channel, image_topic, compressed)) = image else {
            return Err(unusable(match &options.image_topic {
                Some(t) => format!("no CDR Image or CompressedImage topic `{t}`; the topics are {}", seen()),
                None => format!("no CDR sensor_msgs/msg/Image or CompressedImage topic; the topics are {}", seen()),
            }));
        };
        let Some((_, imu_topic)) = imu_channel else {
            return Err(unusable(format!("no sensor_msgs/msg/Imu topic (CDR or JSON); the topics are {}", seen())));
        };
        imu.sort_by_key(|s| s.t_ns);
        let before = imu.len();
        imu.dedup_by_key(|s| s.t_ns);
        if imu.len() < before {
            *skipped.entry("duplicate IMU stamp").or_default() += (before - imu.len()) as u64;
        }
        if imu.len() < 2 {
            return Err(unusable(format!("{imu_topic} holds {} usable IMU messages", imu.len())));
        }
        let imu_sensor = options.imu_yaml.as_deref().map(read_imu_sensor).transpose().map_err(LogError::Sensors)?;
        let (noise, imu_noise) = match &imu_sensor {
            Some(s) => (s.noise, format!("{}", options.imu_yaml.as_deref().unwrap_or(Path::new("")).display())),
            None => (DEFAULT_IMU_NOISE, "the default (EuRoC MAV's ADIS16448; give --imu-yaml)".to_owned()),
        };
        let (camera, sources) = if let Some(yaml) = &options.camera_yaml {
            let c = read_cam_sensor(yaml).map_err(LogError::Sensors)?;
            let body_from_imu = imu_sensor.map_or(Isometry3::identity(), |s| s.body_from_imu);
            let name = yaml.display().to_string();
            let sources = Sources { intrinsics: name.clone(), extrinsics: name, imu_noise };
            (
                camera_config(
                    c.image_width,
                    c.image_height,
                    c.camera,
                    body_from_imu.inverse() * c.body_from_cam,
                    noise,
                ),
                sources,
            )
        } else {
            let info_topic = match &options.camera_info_topic {
                Some(t) => t.clone(),
                None => {
                    let beside: Vec<&String> =
                        infos.keys().filter(|t| namespace(t) == namespace(&image_topic)).collect();
                    match (beside.as_slice(), infos.len()) {
                        ([t], _) => (*t).clone(),
                        (_, 1) => infos.keys().next().cloned().unwrap_or_default(),
                        _ => {
                            return Err(unusable(format!(
                                "cannot tell which CameraInfo topic belongs to {image_topic} among [{}]; name it, or give --camera-yaml",
                                infos.keys().cloned().collect::<Vec<_>>().join(", ")
                            )))
                        }
                    }
                }
            };
            let info = match infos.get(&info_topic) {
                Some(Ok(i)) => i.clone(),
                Some(Err(e)) => return Err(unusable(format!("{info_topic}: {e}"))),
                None => return Err(unusable(format!("no CameraInfo on `{info_topic}`; give --camera-yaml"))),
            };
            let cam_frame = image_frame.filter(|f| !f.is_empty()).unwrap_or(info.frame_id.clone());
            let imu_frame = imu_frame.unwrap_or_default();
            let imu_from_cam = frame_pose(&tf, &imu_frame, &cam_frame).map_err(|e| {
                unusable(format!("the camera's pose in the IMU frame: {e} (IMU frame of {imu_topic}, camera frame of {image_topic}); give --camera-yaml"))
            })?;
            let sources = Sources {
                intrinsics: info_topic,
                extrinsics: format!("/tf_static, `{imu_frame}` to `{cam_frame}`"),
                imu_noise,
            };
            (camera_config(info.width, info.height, info.camera, imu_from_cam, noise), sources)
        };
        Ok(Self {
            path: path.to_owned(),
            imu,
            camera,
            sources,
            image_topic,
            images,
            imu_topic,
            skipped,
            failure,
            image_channel,
            compressed,
        })
    }

    /// Reads the images again, one at a time: `each(index, t_ns, name, image, decode_ms)` with the image's index
    /// on its topic, its stamp (ns), its name for messages (`TOPIC image INDEX`), the grey image or why it could
    /// not be decoded, and the time its decoding took. Returns why the reading stopped early, if it did.
    pub fn for_each_image(
        &self,
        mut each: impl FnMut(usize, i64, &str, Result<OwnedGray, String>, f64),
    ) -> Result<Option<String>, LogError> {
        let mut index = 0usize;
        for message in messages(&self.path)? {
            let message = match message {
                Ok(m) => m,
                Err(e) => {
                    return Ok(Some(format!("{}: the reading stopped after image {index}: {e}", self.path.display())))
                }
            };
            if message.channel.id != self.image_channel {
                continue;
            }
            let name = format!("{} image {index}", self.image_topic);
            let started = Instant::now();
            let decoded = decode_image(&message.data, self.compressed);
            let t_ns = decoded.as_ref().ok().and_then(|m| m.stamp_ns).unwrap_or(message.log_time);
            let t_ns = i64::try_from(t_ns).unwrap_or(i64::MAX);
            let gray = decoded.and_then(|m| image_to_gray(&m));
            each(index, t_ns, &name, gray, started.elapsed().as_secs_f64() * 1e3);
            index += 1;
        }
        Ok(None)
    }

    /// Reads the images again, one at a time, and tracks them (the tracker's defaults for the log's camera); an
    /// image of another size than the camera's is left out. `progress(done, total)` after each image.
    pub fn track(&self, mut progress: impl FnMut(usize, usize)) -> Result<LogRun, LogError> {
        let config = camera_tracker_config(&self.camera);
        let vision = |e: VisionError| LogError::Unusable(format!("the tracker's configuration: {e}"));
        let mut runner = FrontendRunner::new(&config, &self.imu, &self.camera).map_err(vision)?;
        let (w, h) = (self.camera.image_width as usize, self.camera.image_height as usize);
        let failure = self.for_each_image(|index, t_ns, name, gray, decode_ms| {
            match gray {
                Ok(g) if (g.width, g.height) == (w, h) => runner.push(index, t_ns, name, &g, decode_ms),
                Ok(g) => {
                    runner.skip(index, t_ns, format!("{name}: {}×{} where the camera is {w}×{h}", g.width, g.height))
                }
                Err(e) => runner.skip(index, t_ns, format!("{name}: {e}")),
            }
            progress(index + 1, self.images);
        })?;
        Ok(LogRun { frontend: runner.finish(), failure })
    }
}

// ---- writing ----

#[derive(Serialize)]
struct ImageOut<'a> {
    header: Header,
    height: u32,
    width: u32,
    encoding: &'a str,
    is_bigendian: u8,
    step: u32,
    data: &'a [u8],
}

#[derive(Serialize)]
struct Roi {
    x_offset: u32,
    y_offset: u32,
    height: u32,
    width: u32,
    do_rectify: bool,
}

#[derive(Serialize)]
struct CameraInfoOut<'a> {
    header: Header,
    height: u32,
    width: u32,
    distortion_model: &'a str,
    d: Vec<f64>,
    k: [f64; 9],
    r: [f64; 9],
    p: [f64; 12],
    binning_x: u32,
    binning_y: u32,
    roi: Roi,
}

#[derive(Serialize)]
struct Transform {
    translation: Vector3,
    rotation: Quaternion,
}

#[derive(Serialize)]
struct TransformStamped {
    header: Header,
    child_frame_id: String,
    transform: Transform,
}

#[derive(Serialize)]
struct TfMessage {
    transforms: Vec<TransformStamped>,
}

/// The `ros2msg` schema texts of the messages written here, with their dependencies.
mod schemas {
    const SEPARATOR: &str = "================================================================================\n";
    const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
    const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
    const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";
    const QUATERNION: &str = "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";

    fn with(body: &str, dependencies: &[&str]) -> String {
        let mut s = String::from(body);
        for d in dependencies {
            s.push_str(SEPARATOR);
            s.push_str(d);
        }
        s
    }

    pub fn image() -> String {
        with(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
            &[HEADER, TIME],
        )
    }

    pub fn camera_info() -> String {
        with(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
            &[HEADER, TIME, "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"],
        )
    }

    pub fn imu() -> String {
        with(
            "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
            &[HEADER, TIME, QUATERNION, VECTOR3],
        )
    }

    pub fn tf_message() -> String {
        with(
            "geometry_msgs/TransformStamped[] transforms\n",
            &[
                "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\nTransform transform\n",
                HEADER,
                TIME,
                "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n",
                VECTOR3,
                QUATERNION,
            ],
        )
    }
}

fn create(path: &Path) -> Result<mcap::Writer<BufWriter<File>>, LogError> {
    let file = File::create(path).map_err(|source| LogError::Open { path: path.to_owned(), source })?;
    mcap::Writer::new(BufWriter::new(file)).map_err(LogError::Write)
}

fn channel(w: &mut mcap::Writer<BufWriter<File>>, name: &str, text: &str, topic: &str) -> Result<u16, LogError> {
    let schema = w.add_schema(name, "ros2msg", text.as_bytes()).map_err(LogError::Write)?;
    w.add_channel(schema, topic, "cdr", &BTreeMap::new()).map_err(LogError::Write)
}

fn put<T: Serialize>(
    w: &mut mcap::Writer<BufWriter<File>>,
    channel_id: u16,
    sequence: u32,
    t_ns: i64,
    message: &T,
) -> Result<(), LogError> {
    let data = messages::encode_cdr(message).map_err(LogError::Encode)?;
    let log_time = u64::try_from(t_ns).unwrap_or(0);
    let header = mcap::records::MessageHeader { channel_id, sequence, log_time, publish_time: log_time };
    w.write_to_known_channel(&header, &data).map_err(LogError::Write)
}

fn header(t_ns: i64, frame_id: &str) -> Header {
    Header { stamp: Time::from_ns(u64::try_from(t_ns).unwrap_or(0)), frame_id: frame_id.to_owned() }
}

fn ros_quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }
}

/// Writes `euroc` (its images decoded from their files) as a ROS 2 log at `path` (module documentation); messages
/// in time order, an image after the IMU samples of its stamp. Its ground truth is not written.
pub fn write_image_log(euroc: &Euroc, path: &Path) -> Result<(), LogError> {
    let mut w = create(path)?;
    let image_ch = channel(&mut w, "sensor_msgs/msg/Image", &schemas::image(), "/cam0/image_raw")?;
    let info_ch = channel(&mut w, "sensor_msgs/msg/CameraInfo", &schemas::camera_info(), "/cam0/camera_info")?;
    let imu_ch = channel(&mut w, "sensor_msgs/msg/Imu", &schemas::imu(), "/imu0")?;
    let tf_ch = channel(&mut w, "tf2_msgs/msg/TFMessage", &schemas::tf_message(), "/tf_static")?;
    let c = &euroc.camera;
    let t0 = euroc.imu.first().map_or(0, |s| s.t_ns).min(euroc.images.first().map_or(0, |i| i.t_ns));
    let t = c.imu_from_cam.translation.vector;
    let tf = TfMessage {
        transforms: vec![TransformStamped {
            header: header(t0, "imu0"),
            child_frame_id: "cam0".to_owned(),
            transform: Transform {
                translation: Vector3 { x: t.x, y: t.y, z: t.z },
                rotation: ros_quaternion(&c.imu_from_cam.rotation),
            },
        }],
    };
    put(&mut w, tf_ch, 0, t0, &tf)?;
    let k = &c.camera;
    let imu_message = |s: &ImuSample<f64>| {
        let (g, a) = (s.gyr_body_rps, s.acc_body_mps2);
        Imu {
            header: header(s.t_ns, "imu0"),
            orientation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 },
            orientation_covariance: [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            angular_velocity: Vector3 { x: g.x, y: g.y, z: g.z },
            angular_velocity_covariance: [0.0; 9],
            linear_acceleration: Vector3 { x: a.x, y: a.y, z: a.z },
            linear_acceleration_covariance: [0.0; 9],
        }
    };
    let mut imu = euroc.imu.iter().enumerate().peekable();
    for (sequence, entry) in euroc.images.iter().enumerate() {
        while let Some((n, s)) = imu.next_if(|(_, s)| s.t_ns <= entry.t_ns) {
            put(&mut w, imu_ch, n as u32, s.t_ns, &imu_message(s))?;
        }
        let gray = read_gray_png(&entry.path).map_err(LogError::Unusable)?;
        let (width, height) = (gray.width as u32, gray.height as u32);
        let image = ImageOut {
            header: header(entry.t_ns, "cam0"),
            height,
            width,
            encoding: "mono8",
            is_bigendian: 0,
            step: width,
            data: &gray.pixels,
        };
        put(&mut w, image_ch, sequence as u32, entry.t_ns, &image)?;
        let info = CameraInfoOut {
            header: header(entry.t_ns, "cam0"),
            height: c.image_height,
            width: c.image_width,
            distortion_model: "plumb_bob",
            d: vec![k.distortion[0], k.distortion[1], k.distortion[2], k.distortion[3], 0.0],
            k: [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            binning_x: 0,
            binning_y: 0,
            roi: Roi { x_offset: 0, y_offset: 0, height: 0, width: 0, do_rectify: false },
        };
        put(&mut w, info_ch, sequence as u32, entry.t_ns, &info)?;
    }
    for (n, s) in imu {
        put(&mut w, imu_ch, n as u32, s.t_ns, &imu_message(s))?;
    }
    w.finish().map_err(LogError::Write)?;
    Ok(())
}

/// Writes the estimator's poses as `geometry_msgs/msg/PoseStamped` on [`POSE_TOPIC`] (frame `world`; the body's
/// pose, orientation body to world), stamped and logged at each estimate's time.
pub fn write_pose_log(path: &Path, estimates: &[EstimateRow]) -> Result<(), LogError> {
    let mut w = create(path)?;
    let ch = channel(&mut w, "geometry_msgs/msg/PoseStamped", &messages::schemas::pose_stamped(), POSE_TOPIC)?;
    for (k, e) in estimates.iter().enumerate() {
        let p = e.state.world_from_body.translation.vector;
        let pose = PoseStamped {
            header: header(e.state.t_ns, "world"),
            pose: Pose {
                position: Vector3 { x: p.x, y: p.y, z: p.z },
                orientation: ros_quaternion(&e.state.world_from_body.rotation),
            },
        };
        put(&mut w, ch, k as u32, e.state.t_ns, &pose)?;
    }
    w.finish().map_err(LogError::Write)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iso(x: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, 0.2, -0.1), UnitQuaternion::from_euler_angles(0.1, -0.2, yaw))
    }

    #[test]
    fn frame_pose_joins_two_branches_of_a_tree() {
        let (base_from_imu, base_from_cam) = (iso(0.1, 0.3), iso(-0.4, 1.2));
        let tree = vec![
            ("base".to_owned(), "imu".to_owned(), base_from_imu),
            ("base".to_owned(), "cam".to_owned(), base_from_cam),
        ];
        let imu_from_cam = frame_pose(&tree, "imu", "cam").unwrap();
        let expected = base_from_imu.inverse() * base_from_cam;
        assert!((imu_from_cam.to_homogeneous() - expected.to_homogeneous()).abs().max() < 1e-12);
        let direct = frame_pose(&tree[1..], "base", "cam").unwrap();
        assert!((direct.to_homogeneous() - base_from_cam.to_homogeneous()).abs().max() < 1e-12);
        assert!(frame_pose(&tree, "imu", "lidar").is_err());
        // A cycle ends the search.
        let cycle =
            vec![("a".to_owned(), "b".to_owned(), iso(0.0, 0.0)), ("b".to_owned(), "a".to_owned(), iso(1.0, 0.0))];
        assert!(frame_pose(&cycle, "a", "c").is_err());
    }

    #[test]
    fn cdr_lengths_past_the_message_are_refused_before_allocation() {
        // An Image whose data claims 4 GiB.
        let mut m = vec![0u8, 1, 0, 0];
        m.extend(1u32.to_le_bytes()); // sec
        m.extend(0u32.to_le_bytes()); // nanosec
        m.extend(1u32.to_le_bytes()); // frame_id ""
        m.extend([0, 0, 0, 0]);
        m.extend(2u32.to_le_bytes()); // height
        m.extend(2u32.to_le_bytes()); // width
        m.extend(6u32.to_le_bytes());
        m.extend(b"mono8\0");
        m.extend([0, 0]); // is_bigendian, padding
        m.extend(2u32.to_le_bytes()); // step
        m.extend(u32::MAX.to_le_bytes());
        let e = decode_image(&m, false).err().unwrap();
        assert!(e.contains("claims 4294967295"), "{e}");
        assert!(Cdr::new(&[0, 2, 0, 0]).is_err());
        assert!(decode_tf(&[0, 1, 0, 0, 255, 255, 255, 0]).is_err());
    }
}
