//! ROS 2 message layouts read and written by the replay (serde structs whose field order is the CDR order), and
//! their decoding from CDR (`ros2msg` schemas) or JSON (the same field names).

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, below one second.
    pub nanosec: u32,
}

impl Time {
    /// The time in nanoseconds, or `None` for a zero (unset) stamp or a negative one.
    pub fn to_ns(self) -> Option<u64> {
        let ns = i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec);
        (ns > 0).then_some(ns as u64)
    }

    /// A time from nanoseconds (saturating at the largest representable second).
    pub fn from_ns(ns: u64) -> Self {
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        Self { sec, nanosec: (ns % 1_000_000_000) as u32 }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// The stamp of the measurement.
    pub stamp: Time,
    /// The frame of the data.
    pub frame_id: String,
}

/// `geometry_msgs/msg/Vector3` (also the layout of `geometry_msgs/msg/Point`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion` (x, y, z, w in ROS's order).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

/// `sensor_msgs/msg/Imu`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Imu {
    /// Header.
    pub header: Header,
    /// Orientation (not used by the replay).
    pub orientation: Quaternion,
    /// Its covariance.
    pub orientation_covariance: [f64; 9],
    /// Angular rate, rad/s.
    pub angular_velocity: Vector3,
    /// Its covariance.
    pub angular_velocity_covariance: [f64; 9],
    /// Specific force, m/s².
    pub linear_acceleration: Vector3,
    /// Its covariance.
    pub linear_acceleration_covariance: [f64; 9],
}

/// `sensor_msgs/msg/MagneticField` (tesla).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MagneticField {
    /// Header.
    pub header: Header,
    /// Field, T.
    pub magnetic_field: Vector3,
    /// Its covariance.
    pub magnetic_field_covariance: [f64; 9],
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position (a `geometry_msgs/msg/Point`).
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Header.
    pub header: Header,
    /// Pose.
    pub pose: Pose,
}

/// `geometry_msgs/msg/Vector3Stamped`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Vector3Stamped {
    /// Header.
    pub header: Header,
    /// Vector.
    pub vector: Vector3,
}

/// The `ros2msg` schema texts of the messages the replay writes (with their dependencies, in the layout ROS 2
/// tools write).
pub mod schemas {
    const SEPARATOR: &str = "================================================================================\n";

    fn with_dependencies(body: &str, dependencies: &[(&str, &str)]) -> String {
        let mut s = String::from(body);
        for (name, text) in dependencies {
            s.push_str(SEPARATOR);
            s.push_str("MSG: ");
            s.push_str(name);
            s.push('\n');
            s.push_str(text);
        }
        s
    }

    const HEADER: (&str, &str) = ("std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n");
    const TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n");
    const VECTOR3: (&str, &str) = ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n");
    const POINT: (&str, &str) = ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n");
    const QUATERNION: (&str, &str) =
        ("geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n");
    const POSE: (&str, &str) = ("geometry_msgs/Pose", "Point position\nQuaternion orientation\n");

    /// `geometry_msgs/msg/PoseStamped`.
    pub fn pose_stamped() -> String {
        with_dependencies("std_msgs/Header header\nPose pose\n", &[HEADER, TIME, POSE, POINT, QUATERNION])
    }

    /// `geometry_msgs/msg/Vector3Stamped`.
    pub fn vector3_stamped() -> String {
        with_dependencies("std_msgs/Header header\nVector3 vector\n", &[HEADER, TIME, VECTOR3])
    }
}

/// How a channel's messages are encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// CDR (little or big endian, with the 4-byte encapsulation header), from a `ros2msg` schema.
    Cdr,
    /// JSON with the ROS field names.
    Json,
}

impl Encoding {
    /// The encoding of an MCAP channel, from its message encoding.
    pub fn of(message_encoding: &str) -> Option<Self> {
        match message_encoding {
            "cdr" => Some(Self::Cdr),
            "json" => Some(Self::Json),
            _ => None,
        }
    }

    /// Decodes one message (every message the replay reads starts with a `std_msgs/msg/Header`).
    pub fn decode<T: for<'de> Deserialize<'de>>(self, data: &[u8]) -> Result<T, String> {
        match self {
            Self::Cdr => {
                check_cdr_header_string(data)?;
                cdr::deserialize(data).map_err(|e| format!("CDR: {e}"))
            }
            Self::Json => serde_json::from_slice(data).map_err(|e| format!("JSON: {e}")),
        }
    }
}

/// The CDR decoder allocates a string's claimed length before it reads it: a corrupt length would ask for up to
/// 4 GiB. So the header's `frame_id` length (after the 4-byte encapsulation and the 8-byte stamp) is checked
/// against the message's size first.
fn check_cdr_header_string(data: &[u8]) -> Result<(), String> {
    const LENGTH_AT: usize = 12;
    let Some(bytes) = data.get(LENGTH_AT..LENGTH_AT + 4) else {
        return Err(format!("CDR: {} bytes is too short for a message with a header", data.len()));
    };
    let bytes = [bytes[0], bytes[1], bytes[2], bytes[3]];
    // The encapsulation's second byte: 0 big-endian, 1 little-endian (CDR_BE, CDR_LE).
    let length = if data[1] == 0 { u32::from_be_bytes(bytes) } else { u32::from_le_bytes(bytes) };
    let room = data.len() - (LENGTH_AT + 4);
    if length as usize > room {
        return Err(format!("CDR: the header's frame_id claims {length} bytes, the message has {room} left"));
    }
    Ok(())
}

/// Encodes a message as little-endian CDR with its encapsulation header.
pub fn encode_cdr<T: Serialize>(message: &T) -> Result<Vec<u8>, cdr::Error> {
    cdr::serialize::<_, _, cdr::CdrLe>(message, cdr::Infinite)
}
