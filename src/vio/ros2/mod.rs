//! ROS 2 image logs (feature `mcap`): the visual-inertial input of a robot's MCAP recording, read for the front end
//! and the estimator, and written (for tests, and by `liefuse sim-vio --render --mcap`).
//!
//! **Read.** Channels are found by schema, CDR-encoded (`ros2msg` schemas, as `ros2 bag record` writes them):
//!
//! - images: `sensor_msgs/msg/Image` with encoding `mono8`, `8UC1`, `mono16`, `16UC1` (high byte kept), `rgb8`,
//!   `bgr8`, `8UC3` (as BGR), `rgba8`, `bgra8` (colour to grey by [`gray_from_rgb`](super::euroc::gray_from_rgb)), or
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
//! **Write.** [`write_image_log`] writes a [`Euroc`](super::euroc::Euroc) folder as such a log (mono8 images on `/cam0/image_raw`,
//! `/cam0/camera_info` with each image, `/imu0`, one `/tf_static` from `imu0` to `cam0`), and [`write_pose_log`]
//! the estimator's poses as `geometry_msgs/msg/PoseStamped` on [`POSE_TOPIC`] (frame `world`, z up).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Isometry3, Vector3 as NVector3};

use super::euroc::{camera_config, read_cam_sensor, read_imu_sensor, OwnedGray};
use super::files::{CameraConfig, FileError};
use super::frontend::{camera_tracker_config, FrontendRun, FrontendRunner};
use crate::imu::{ImuNoise, ImuSample};
use crate::replay::messages::{Encoding, Imu};
use crate::vision::VisionError;

mod decode;
mod write;

use decode::{decode_camera_info, decode_image, decode_tf, frame_pose, image_to_gray, CameraInfo};
pub use write::{write_image_log, write_pose_log};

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
