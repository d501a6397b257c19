//! MCAP log replay (feature `mcap`): a thin `std` adapter that streams IMU and magnetometer messages from an MCAP
//! file through the attitude filter and writes the estimates to an MCAP file that ROS 2 tools and Foxglove open.
//!
//! Input channels: `sensor_msgs/msg/Imu` and `sensor_msgs/msg/MagneticField`, CDR-encoded with `ros2msg` schemas
//! (ROS 2 bags) or JSON-encoded with the same field names. Topics are found by schema name unless given. Each IMU
//! message is one filter step; its time is the header stamp (the log time when the stamp is zero, and the summary
//! says which was used); the latest magnetometer message within 0.1 s is paired with it, once.
//!
//! Output channels (CDR, `ros2msg`): `geometry_msgs/msg/PoseStamped` on `/liefuse/pose` (orientation body-to-ENU,
//! position zero) and `geometry_msgs/msg/Vector3Stamped` on `/liefuse/gyro_bias` (rad/s), one message each per IMU
//! sample once the filter is initialised, with the input's stamps.
//!
//! The input is read as a stream (memory scales with the largest chunk, not with the file). Damage stops the
//! replay with an error in the summary: a truncated or corrupt file, an undecodable message, a stamp that does not
//! increase, a non-finite value. The output file is finished properly in every case and holds every estimate
//! produced before the damage.

pub mod messages;
pub mod plot;

use std::collections::BTreeMap;
use std::fmt;
use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Vector3 as NVector3;

use crate::attitude::{AttitudeConfig, AttitudeError, AttitudeFilter, VectorUse};
use crate::imu::ImuSample;
use crate::ConfigError;
use messages::{Encoding, Header, Imu, MagneticField, Pose, PoseStamped, Quaternion, Time, Vector3, Vector3Stamped};

/// Schema names recognised as IMU messages.
const IMU_SCHEMAS: [&str; 2] = ["sensor_msgs/msg/Imu", "sensor_msgs/Imu"];
/// Schema names recognised as magnetometer messages.
const MAG_SCHEMAS: [&str; 2] = ["sensor_msgs/msg/MagneticField", "sensor_msgs/MagneticField"];
/// The largest distance in time between a magnetometer message and the IMU message it is paired with.
const MAG_PAIRING_NS: u64 = 100_000_000;
/// Topic of the orientation estimates.
pub const POSE_TOPIC: &str = "/liefuse/pose";
/// Topic of the gyro-bias estimates.
pub const BIAS_TOPIC: &str = "/liefuse/gyro_bias";

/// What to replay and how.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// The IMU topic; `None` finds it by schema.
    pub imu_topic: Option<String>,
    /// The magnetometer topic; `None` finds it by schema.
    pub mag_topic: Option<String>,
    /// Use the magnetometer (9D); `false` runs the 6D filter.
    pub use_mag: bool,
    /// The filter's configuration.
    pub config: AttitudeConfig<f64>,
    /// Draw orientation and gyro bias over time into this PNG file (also after damage, up to it).
    pub plot: Option<std::path::PathBuf>,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self { imu_topic: None, mag_topic: None, use_mag: true, config: AttitudeConfig::default(), plot: None }
    }
}

/// Why a replay stopped early or could not start.
#[derive(Debug)]
pub enum ReplayError {
    /// The input or output file could not be opened or created.
    Open {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The output MCAP file could not be written.
    Write(mcap::McapError),
    /// An estimate could not be encoded as CDR.
    Encode(cdr::Error),
    /// The filter configuration is invalid.
    Config(ConfigError),
    /// A configuration file could not be read ([`load_config`]).
    ConfigFile {
        /// The file.
        path: PathBuf,
        /// Why.
        error: ConfigFileError,
    },
    /// The MCAP reader failed: a truncated or corrupt file (after `messages` messages).
    Mcap {
        /// Messages read before the failure.
        messages: u64,
        /// The reader's error.
        source: mcap::McapError,
    },
    /// No channel with an IMU schema (the channels seen are listed).
    NoImuTopic(Vec<String>),
    /// A topic given on the command line is not in the file.
    TopicNotFound(String),
    /// A channel's schema or encoding is not one the replay reads.
    UnsupportedSchema {
        /// The topic.
        topic: String,
        /// Its schema name.
        schema: String,
        /// Its message encoding.
        encoding: String,
    },
    /// A message could not be decoded.
    Decode {
        /// The topic.
        topic: String,
        /// Index of the message on its topic.
        index: u64,
        /// The decoder's message.
        error: String,
    },
    /// The stamps of the IMU messages do not increase (out of order or duplicate).
    TimeNotIncreasing {
        /// Index of the IMU message.
        index: u64,
        /// The previous stamp, ns.
        previous_ns: u64,
        /// This stamp, ns.
        stamp_ns: u64,
    },
    /// An IMU stamp beyond the filter's clock (`i64` nanoseconds, the year 2262).
    StampOutOfRange {
        /// Index of the IMU message.
        index: u64,
        /// The stamp, ns.
        stamp_ns: u64,
    },
    /// The filter rejected a sample (non-finite value, zero vector, gap).
    Filter {
        /// Index of the IMU message.
        index: u64,
        /// The filter's error.
        error: AttitudeError,
    },
}

impl fmt::Display for ReplayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Open { path, source } => write!(f, "{}: {source}", path.display()),
            Self::Write(e) => write!(f, "writing the output MCAP file: {e}"),
            Self::Encode(e) => write!(f, "encoding an estimate as CDR: {e}"),
            Self::Config(e) => e.fmt(f),
            Self::ConfigFile { path, error } => write!(f, "{}: {error}", path.display()),
            Self::Mcap { messages, source } => {
                write!(f, "the MCAP file is truncated or corrupt after {messages} messages: {source}")
            }
            Self::NoImuTopic(topics) => write!(
                f,
                "no channel with a sensor_msgs/msg/Imu schema (channels: {}); give one with --imu-topic",
                if topics.is_empty() { "none".to_owned() } else { topics.join(", ") }
            ),
            Self::TopicNotFound(t) => write!(f, "topic {t} is not in the file"),
            Self::UnsupportedSchema { topic, schema, encoding } => write!(
                f,
                "topic {topic} has schema {schema} with encoding {encoding}; the replay reads sensor_msgs/msg/Imu \
                 and sensor_msgs/msg/MagneticField as CDR or JSON"
            ),
            Self::Decode { topic, index, error } => write!(f, "message {index} on {topic} cannot be decoded: {error}"),
            Self::TimeNotIncreasing { index, previous_ns, stamp_ns } => write!(
                f,
                "IMU message {index}: stamp {stamp_ns} ns does not come after the previous {previous_ns} ns \
                 (out of order or duplicate)"
            ),
            Self::StampOutOfRange { index, stamp_ns } => {
                write!(f, "IMU message {index}: stamp {stamp_ns} ns is beyond the i64 nanosecond clock")
            }
            Self::Filter { index, error } => write!(f, "IMU message {index} rejected by the filter: {error}"),
        }
    }
}

impl std::error::Error for ReplayError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Open { source, .. } => Some(source),
            Self::Write(e) | Self::Mcap { source: e, .. } => Some(e),
            Self::Encode(e) => Some(e),
            Self::Config(e) => Some(e),
            Self::ConfigFile { error, .. } => Some(error),
            Self::Filter { error, .. } => Some(error),
            _ => None,
        }
    }
}

/// Why a configuration file could not be read.
#[derive(Debug)]
pub enum ConfigFileError {
    /// The file could not be read.
    Read(std::io::Error),
    /// The YAML (`.yaml`, `.yml`) is not a valid configuration (boxed: the parser's error is large).
    Yaml(Box<serde_saphyr::Error>),
    /// The JSON (`.json`) is not a valid configuration.
    Json(serde_json::Error),
    /// The extension is none of `.yaml`, `.yml`, `.json`.
    Extension,
}

impl fmt::Display for ConfigFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Read(e) => e.fmt(f),
            Self::Yaml(e) => write!(f, "not a valid attitude configuration (YAML): {e}"),
            Self::Json(e) => write!(f, "not a valid attitude configuration (JSON): {e}"),
            Self::Extension => f.write_str("a configuration file must end in .yaml, .yml or .json"),
        }
    }
}

impl std::error::Error for ConfigFileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Read(e) => Some(e),
            Self::Yaml(e) => Some(&**e),
            Self::Json(e) => Some(e),
            Self::Extension => None,
        }
    }
}

/// Reads an attitude configuration from a YAML (`.yaml`, `.yml`) or JSON (`.json`) file: the serde form of
/// [`AttitudeConfig`], its field names; a field left out keeps its default, an unknown one is an error. The
/// result is validated.
pub fn load_config(path: &Path) -> Result<AttitudeConfig<f64>, ReplayError> {
    let fail = |error| ReplayError::ConfigFile { path: path.to_owned(), error };
    let extension = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let yaml = match extension.as_deref() {
        Some("yaml" | "yml") => true,
        Some("json") => false,
        _ => return Err(fail(ConfigFileError::Extension)),
    };
    let text = std::fs::read_to_string(path).map_err(|e| fail(ConfigFileError::Read(e)))?;
    let config: AttitudeConfig<f64> = if yaml {
        serde_saphyr::from_str(&text).map_err(|e| fail(ConfigFileError::Yaml(Box::new(e))))?
    } else {
        serde_json::from_str(&text).map_err(|e| fail(ConfigFileError::Json(e)))?
    };
    config.validate().map_err(ReplayError::Config)?;
    Ok(config)
}

/// What a replay did.
#[derive(Debug, Default)]
pub struct Summary {
    /// Messages read, on all channels.
    pub messages_read: u64,
    /// IMU messages read.
    pub imu_messages: u64,
    /// Magnetometer messages read.
    pub mag_messages: u64,
    /// Magnetometer messages paired with an IMU sample.
    pub mag_used: u64,
    /// Estimates written (each a pose and a bias message).
    pub estimates_written: u64,
    /// The IMU topic used.
    pub imu_topic: Option<String>,
    /// The magnetometer topic used.
    pub mag_topic: Option<String>,
    /// IMU samples timed by their header stamp.
    pub header_stamps: u64,
    /// IMU samples timed by the log time (zero header stamp).
    pub log_times: u64,
    /// First and last IMU time, ns.
    pub span_ns: Option<(u64, u64)>,
    /// How the filter's updates used the accelerometer, by kind.
    pub acc_use: BTreeMap<&'static str, u64>,
    /// How they used the magnetometer, by kind.
    pub mag_use: BTreeMap<&'static str, u64>,
    /// Wall time of the replay, s.
    pub elapsed_s: f64,
    /// Why the replay stopped early, if it did (the output holds every estimate before it).
    pub failure: Option<ReplayError>,
    /// Why the plot could not be drawn, if one was asked for and failed.
    pub plot_error: Option<String>,
}

impl Summary {
    /// Messages processed per second of wall time.
    pub fn rate_per_s(&self) -> f64 {
        self.messages_read as f64 / self.elapsed_s.max(1e-9)
    }
}

fn vector_use_name(u: VectorUse) -> &'static str {
    match u {
        VectorUse::Used => "used",
        VectorUse::Absent => "absent",
        VectorUse::RejectedNorm => "rejected: norm or dip gate",
        VectorUse::RejectedParallel => "rejected: parallel to gravity",
        VectorUse::RejectedInnovation => "rejected: innovation gate",
        VectorUse::NotUsable => "not usable (accelerometer rejected)",
        VectorUse::Pending => "gathered for the next update",
    }
}

fn open_error(path: &Path) -> impl FnOnce(std::io::Error) -> ReplayError + '_ {
    move |source| ReplayError::Open { path: path.to_owned(), source }
}

/// The output MCAP file: two channels of estimates.
struct Output {
    writer: mcap::Writer<BufWriter<File>>,
    pose_channel: u16,
    bias_channel: u16,
    sequence: u32,
}

impl Output {
    fn create(path: &Path) -> Result<Self, ReplayError> {
        let file = File::create(path).map_err(open_error(path))?;
        let mut writer = mcap::Writer::new(BufWriter::new(file)).map_err(ReplayError::Write)?;
        let pose_schema = writer
            .add_schema("geometry_msgs/msg/PoseStamped", "ros2msg", messages::schemas::pose_stamped().as_bytes())
            .map_err(ReplayError::Write)?;
        let bias_schema = writer
            .add_schema("geometry_msgs/msg/Vector3Stamped", "ros2msg", messages::schemas::vector3_stamped().as_bytes())
            .map_err(ReplayError::Write)?;
        let pose_channel =
            writer.add_channel(pose_schema, POSE_TOPIC, "cdr", &BTreeMap::new()).map_err(ReplayError::Write)?;
        let bias_channel =
            writer.add_channel(bias_schema, BIAS_TOPIC, "cdr", &BTreeMap::new()).map_err(ReplayError::Write)?;
        Ok(Self { writer, pose_channel, bias_channel, sequence: 0 })
    }

    fn write(&mut self, stamp_ns: u64, log_ns: u64, q_wxyz: [f64; 4], bias: [f64; 3]) -> Result<(), ReplayError> {
        let header = Header { stamp: Time::from_ns(stamp_ns), frame_id: "enu".to_owned() };
        let pose = PoseStamped {
            header: header.clone(),
            pose: Pose {
                position: Vector3::default(),
                orientation: Quaternion { x: q_wxyz[1], y: q_wxyz[2], z: q_wxyz[3], w: q_wxyz[0] },
            },
        };
        let bias = Vector3Stamped { header, vector: Vector3 { x: bias[0], y: bias[1], z: bias[2] } };
        self.sequence = self.sequence.wrapping_add(1);
        for (channel_id, data) in [
            (self.pose_channel, messages::encode_cdr(&pose).map_err(ReplayError::Encode)?),
            (self.bias_channel, messages::encode_cdr(&bias).map_err(ReplayError::Encode)?),
        ] {
            let header = mcap::records::MessageHeader {
                channel_id,
                sequence: self.sequence,
                log_time: log_ns,
                publish_time: log_ns,
            };
            self.writer.write_to_known_channel(&header, &data).map_err(ReplayError::Write)?;
        }
        Ok(())
    }

    fn finish(mut self) -> Result<(), ReplayError> {
        self.writer.finish().map_err(ReplayError::Write)?;
        Ok(())
    }
}

/// What a channel is to the replay.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Role {
    Imu(Encoding),
    Mag(Encoding),
    Other,
}

fn role_of(channel: &mcap::Channel, options: &ReplayOptions) -> Result<Role, ReplayError> {
    let schema = channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
    let encoding = Encoding::of(&channel.message_encoding);
    let unsupported = || ReplayError::UnsupportedSchema {
        topic: channel.topic.clone(),
        schema: schema.clone(),
        encoding: channel.message_encoding.clone(),
    };
    let is_imu = IMU_SCHEMAS.contains(&schema.as_str());
    let is_mag = MAG_SCHEMAS.contains(&schema.as_str());
    let wanted_imu = options.imu_topic.as_deref().map_or(is_imu, |t| t == channel.topic);
    let wanted_mag = options.use_mag && options.mag_topic.as_deref().map_or(is_mag, |t| t == channel.topic);
    if wanted_imu {
        return match (is_imu, encoding) {
            (true, Some(e)) => Ok(Role::Imu(e)),
            _ => Err(unsupported()),
        };
    }
    if wanted_mag {
        return match (is_mag, encoding) {
            (true, Some(e)) => Ok(Role::Mag(e)),
            _ => Err(unsupported()),
        };
    }
    Ok(Role::Other)
}

/// Decodes message `index` of `topic`.
fn decode<T: for<'de> serde::Deserialize<'de>>(
    encoding: Encoding,
    data: &[u8],
    topic: &str,
    index: u64,
) -> Result<T, ReplayError> {
    encoding.decode(data).map_err(|error| ReplayError::Decode { topic: topic.to_owned(), index, error })
}

/// Replays `input` through the filter into `output`. `progress` is called with the number of messages read from
/// time to time. Returns an error only when the replay cannot start (the files); damage met on the way is in
/// [`Summary::failure`].
pub fn replay(
    input: &Path,
    output: &Path,
    options: &ReplayOptions,
    mut progress: impl FnMut(u64),
) -> Result<Summary, ReplayError> {
    let started = Instant::now();
    let file = File::open(input).map_err(open_error(input))?;
    let mut out = Output::create(output)?;
    let mut filter = AttitudeFilter::new(options.config).map_err(ReplayError::Config)?;
    let mut summary = Summary::default();
    let mut roles: BTreeMap<u16, Role> = BTreeMap::new();
    let mut topics_seen: Vec<String> = Vec::new();
    let mut latest_mag: Option<(u64, NVector3<f64>)> = None;
    let mut previous_ns: Option<u64> = None;
    let mut series = plot::Series::new(4000);
    let failure = (|| -> Result<(), ReplayError> {
        for message in mcap::io::MessageReader::new(BufReader::new(file)) {
            let message = message.map_err(|source| ReplayError::Mcap { messages: summary.messages_read, source })?;
            summary.messages_read += 1;
            if summary.messages_read % 4096 == 0 {
                progress(summary.messages_read);
            }
            let channel = &message.channel;
            let role = match roles.get(&channel.id) {
                Some(r) => *r,
                None => {
                    topics_seen.push(channel.topic.clone());
                    let r = role_of(channel, options)?;
                    match r {
                        Role::Imu(_) if summary.imu_topic.is_none() => summary.imu_topic = Some(channel.topic.clone()),
                        Role::Mag(_) if summary.mag_topic.is_none() => summary.mag_topic = Some(channel.topic.clone()),
                        _ => {}
                    }
                    // A second channel of the same kind found by schema is left alone.
                    let r = match r {
                        Role::Imu(_) if summary.imu_topic.as_deref() != Some(channel.topic.as_str()) => Role::Other,
                        Role::Mag(_) if summary.mag_topic.as_deref() != Some(channel.topic.as_str()) => Role::Other,
                        r => r,
                    };
                    roles.insert(channel.id, r);
                    r
                }
            };
            match role {
                Role::Other => {}
                Role::Mag(encoding) => {
                    let index = summary.mag_messages;
                    summary.mag_messages += 1;
                    let m: MagneticField = decode(encoding, &message.data, &channel.topic, index)?;
                    let t = m.header.stamp.to_ns().unwrap_or(message.log_time);
                    let f = m.magnetic_field;
                    latest_mag = Some((t, NVector3::new(f.x, f.y, f.z)));
                }
                Role::Imu(encoding) => {
                    let index = summary.imu_messages;
                    summary.imu_messages += 1;
                    let imu: Imu = decode(encoding, &message.data, &channel.topic, index)?;
                    let stamp_ns = match imu.header.stamp.to_ns() {
                        Some(t) => {
                            summary.header_stamps += 1;
                            t
                        }
                        None => {
                            summary.log_times += 1;
                            message.log_time
                        }
                    };
                    if let Some(p) = previous_ns {
                        if stamp_ns <= p {
                            return Err(ReplayError::TimeNotIncreasing { index, previous_ns: p, stamp_ns });
                        }
                    }
                    let mag =
                        latest_mag.take().and_then(|(t, m)| (t.abs_diff(stamp_ns) <= MAG_PAIRING_NS).then_some(m));
                    summary.mag_used += u64::from(mag.is_some());
                    let (g, a) = (imu.angular_velocity, imu.linear_acceleration);
                    let sample = ImuSample {
                        t_ns: i64::try_from(stamp_ns).map_err(|_| ReplayError::StampOutOfRange { index, stamp_ns })?,
                        gyr_body_rps: NVector3::new(g.x, g.y, g.z),
                        acc_body_mps2: NVector3::new(a.x, a.y, a.z),
                    };
                    let report =
                        filter.step(&sample, mag.as_ref()).map_err(|error| ReplayError::Filter { index, error })?;
                    previous_ns = Some(stamp_ns);
                    summary.span_ns = Some((summary.span_ns.map_or(stamp_ns, |s| s.0), stamp_ns));
                    *summary.acc_use.entry(vector_use_name(report.acc)).or_default() += 1;
                    if options.use_mag {
                        *summary.mag_use.entry(vector_use_name(report.mag)).or_default() += 1;
                    }
                    if let Some(state) = filter.state() {
                        let b = state.gyro_bias_rps;
                        out.write(stamp_ns, message.log_time, state.world_from_body_wxyz(), [b.x, b.y, b.z])?;
                        summary.estimates_written += 1;
                        if options.plot.is_some() {
                            let (roll, pitch, yaw) = state.current_world_from_body().euler_angles();
                            let t = (stamp_ns - summary.span_ns.map_or(stamp_ns, |s| s.0)) as f64 * 1e-9;
                            series.push([
                                t,
                                roll.to_degrees(),
                                pitch.to_degrees(),
                                yaw.to_degrees(),
                                b.x.to_degrees(),
                                b.y.to_degrees(),
                                b.z.to_degrees(),
                            ]);
                        }
                    }
                }
            }
        }
        if let Some(t) = &options.imu_topic {
            if summary.imu_topic.is_none() {
                return Err(ReplayError::TopicNotFound(t.clone()));
            }
        }
        if summary.imu_topic.is_none() {
            return Err(ReplayError::NoImuTopic(topics_seen.clone()));
        }
        if let (Some(t), true) = (&options.mag_topic, options.use_mag) {
            if summary.mag_topic.is_none() {
                return Err(ReplayError::TopicNotFound(t.clone()));
            }
        }
        Ok(())
    })()
    .err();
    progress(summary.messages_read);
    out.finish()?;
    if let Some(path) = &options.plot {
        summary.plot_error = plot::draw(&series, path).err();
    }
    summary.failure = failure;
    summary.elapsed_s = started.elapsed().as_secs_f64();
    Ok(summary)
}

/// One channel of a file, as `info` reports it.
#[derive(Clone, Debug)]
pub struct ChannelInfo {
    /// Topic.
    pub topic: String,
    /// Schema name (empty without a schema).
    pub schema: String,
    /// Message encoding.
    pub encoding: String,
    /// Messages on it.
    pub messages: u64,
    /// First and last log time, ns.
    pub span_ns: (u64, u64),
}

/// What is in an MCAP file: its channels, and the error that stopped the reading if the file is damaged.
pub fn info(input: &Path) -> Result<(Vec<ChannelInfo>, Option<ReplayError>), ReplayError> {
    let file = File::open(input).map_err(open_error(input))?;
    let mut channels: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
    for (read, message) in mcap::io::MessageReader::new(BufReader::new(file)).enumerate() {
        let message = match message {
            Ok(m) => m,
            Err(e) => {
                let error = ReplayError::Mcap { messages: read as u64, source: e };
                return Ok((channels.into_values().collect(), Some(error)));
            }
        };
        let c = &message.channel;
        let entry = channels.entry(c.id).or_insert_with(|| ChannelInfo {
            topic: c.topic.clone(),
            schema: c.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
            encoding: c.message_encoding.clone(),
            messages: 0,
            span_ns: (message.log_time, message.log_time),
        });
        entry.messages += 1;
        entry.span_ns.0 = entry.span_ns.0.min(message.log_time);
        entry.span_ns.1 = entry.span_ns.1.max(message.log_time);
    }
    Ok((channels.into_values().collect(), None))
}

/// Whether a channel is one the replay would use by schema, and as what.
pub fn detected_role(channel: &ChannelInfo) -> Option<&'static str> {
    let readable = Encoding::of(&channel.encoding).is_some();
    if readable && IMU_SCHEMAS.contains(&channel.schema.as_str()) {
        Some("IMU")
    } else if readable && MAG_SCHEMAS.contains(&channel.schema.as_str()) {
        Some("magnetometer")
    } else {
        None
    }
}
