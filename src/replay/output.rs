//! The replay's output: an MCAP file with two channels of estimates (CDR, `ros2msg` schemas).

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use super::messages::{self, Header, Pose, PoseStamped, Quaternion, Time, Vector3, Vector3Stamped};
use super::{ReplayError, BIAS_TOPIC, POSE_TOPIC};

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

    pub(super) fn write(
        &mut self,
        stamp_ns: u64,
        log_ns: u64,
        q_wxyz: [f64; 4],
        bias: [f64; 3],
    ) -> Result<(), ReplayError> {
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

    pub(super) fn finish(mut self) -> Result<W, ReplayError> {
        self.writer.finish().map_err(ReplayError::Write)?;
        Ok(self.writer.into_inner())
    }
}
