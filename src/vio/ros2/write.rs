//! Writing ROS 2 logs: a EuRoC folder as an image log (Image, CameraInfo, Imu, `/tf_static`), and the
//! estimator's poses as `PoseStamped`.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use nalgebra::UnitQuaternion;
use serde::Serialize;

use super::{LogError, POSE_TOPIC};
use crate::imu::ImuSample;
use crate::replay::messages::{self, Header, Imu, Pose, PoseStamped, Quaternion, Time, Vector3};
use crate::vio::euroc::{read_gray_png, Euroc};
use crate::vio::files::EstimateRow;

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
