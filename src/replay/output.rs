//! The replay's output: an MCAP file with two channels of estimates (CDR, `ros2msg` schemas).

use std::collections::BTreeMap;
use std::io::{Seek, SeekFrom, Write};

use crate::attitude::VectorUse;

use super::messages::{self, Header, Pose, PoseStamped, Quaternion, Time, Vector3, Vector3Stamped};
use super::{ReplayError, BIAS_TOPIC, POSE_TOPIC};

/// One estimate of a replay: what the output file's pose and bias messages hold, and how the update used the
/// sensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// The IMU message's stamp (the log time when its stamp is zero), ns.
    pub stamp_ns: u64,
    /// The IMU message's log time, ns.
    pub log_ns: u64,
    /// Orientation, body to ENU world, Hamilton, w first.
    pub world_from_body_wxyz: [f64; 4],
    /// Gyro bias, rad/s.
    pub gyro_bias_rps: [f64; 3],
    /// How the update used the accelerometer.
    pub acc: VectorUse,
    /// How it used the magnetometer.
    pub mag: VectorUse,
    /// The epoch: how many times the filter had been initialised again before it (a gap or a clock jump).
    pub epoch: u64,
}

/// A sink that keeps nothing: the replay's output when only the estimates handed to the caller are wanted. It
/// follows the writer's seeks, so the MCAP writer works on it unchanged.
#[derive(Clone, Copy, Debug, Default)]
pub struct Discard {
    position: u64,
    len: u64,
}

impl Discard {
    /// The bytes the output would have had.
    pub fn len(&self) -> u64 {
        self.len
    }

    /// Whether nothing was written.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl Write for Discard {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.position += buf.len() as u64;
        self.len = self.len.max(self.position);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for Discard {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let target = match to {
            SeekFrom::Start(p) => Some(p),
            SeekFrom::End(d) => self.len.checked_add_signed(d),
            SeekFrom::Current(d) => self.position.checked_add_signed(d),
        };
        self.position = target.ok_or_else(|| std::io::Error::other("seek before the start"))?;
        Ok(self.position)
    }
}

/// The output MCAP file: two channels of estimates.
pub(super) struct Output<W: Write + Seek> {
    writer: mcap::Writer<W>,
    pose_channel: u16,
    bias_channel: u16,
    sequence: u32,
}

impl<W: Write + Seek> Output<W> {
    pub(super) fn create(sink: W) -> Result<Self, ReplayError> {
        let mut writer = mcap::Writer::new(sink).map_err(ReplayError::Write)?;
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

    pub(super) fn write(&mut self, estimate: &Estimate) -> Result<(), ReplayError> {
        let (q_wxyz, bias, log_ns) = (estimate.world_from_body_wxyz, estimate.gyro_bias_rps, estimate.log_ns);
        let header = Header { stamp: Time::from_ns(estimate.stamp_ns), frame_id: "enu".to_owned() };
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

    pub(super) fn finish(mut self) -> Result<W, ReplayError> {
        self.writer.finish().map_err(ReplayError::Write)?;
        Ok(self.writer.into_inner())
    }
}
