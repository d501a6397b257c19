//! Why a replay stops or cannot start, and the configuration files it reads.

use std::fmt;
use std::path::{Path, PathBuf};

use crate::attitude::{AttitudeConfig, AttitudeError};
use crate::ConfigError;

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

pub(super) fn open_error(path: &Path) -> impl FnOnce(std::io::Error) -> ReplayError + '_ {
    move |source| ReplayError::Open { path: path.to_owned(), source }
}
