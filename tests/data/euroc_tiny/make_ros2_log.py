"""Writes tests/data/euroc_tiny/ros2_images.mcap: a tiny ROS 2 log of the euroc_tiny camera and IMU, by writers
independent of liefuse (the Python `mcap` and `mcap-ros2-support` packages, OpenCV's imencode for the PNG), for the
MCAP image reader's tests in tests/vio_ros2.rs.

Pixel value p = (7x + 13y) mod 256 as in make_fixture.py. Topics:
  /cam0/image_raw    sensor_msgs/msg/Image, 7 images 50 ms apart:
                     0 mono8 p; 1 mono16 little-endian p*256+77; 2 bgr8 (B, G, R) = (p, 255-p, 3p mod 256);
                     3 rgb8 (R, G, B) = (p, 255-p, 3p mod 256) with 8 bytes of padding per row (step 296);
                     4 mono8 with half its bytes (truncated); 5 bayer_rggb8 (not supported); 6 mono8 p
  /cam0/camera_info  sensor_msgs/msg/CameraInfo with each image: plumb_bob, the euroc_tiny intrinsics, k3 = 0
  /cam1/image_png    sensor_msgs/msg/CompressedImage, 2 PNG images of p (format "mono8; png compressed")
  /cam1/camera_info  a CameraInfo of another camera (fx 10), which /cam0 must not take
  /cam2/image_jpeg   sensor_msgs/msg/CompressedImage, 3 JPEGs (quality 90) of a colour image (B, G, R) =
                     (2x, 3y, x + y): two whole, the third cut in half; /cam2/expected holds, as mono8 Images, what
                     OpenCV's imdecode(IMREAD_GRAYSCALE) makes of the two whole ones (libjpeg-turbo's luma)
  /imu0              sensor_msgs/msg/Imu at 200 Hz from 50 ms before the first image (gyro 0.1, -0.2, 0.3;
                     specific force 9.81, 0, 0), frame imu0; one IMU message duplicated (same stamp)
  /tf_static         tf2_msgs/msg/TFMessage: body -> imu0 (x 0.1 m, 90 deg about z) and body -> cam0
                     (EuRoC V1_01's cam0 T_BS, as its quaternion)
Also writes the same log uncompressed as the seed of the fuzz target image_log (fuzz/corpus/image_log/).
Run: python tests/data/euroc_tiny/make_ros2_log.py (pip install numpy opencv-python-headless mcap mcap-ros2-support).
"""
import math
import os

import cv2
import numpy as np
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer

HERE = os.path.dirname(os.path.abspath(__file__))
W, H = 96, 64
T0 = 1403715273262142976
S = W / 752.0
K = [458.654 * S, 457.296 * S, 367.215 * S, 248.375 * S]
D = [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0]
T_BS_CAM = np.array([[0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
                     [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
                     [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949]])

SEP = "=" * 80 + "\n"
HEADER = SEP + "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n" + SEP + \
    "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
VECTOR3 = SEP + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
QUATERNION = SEP + "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
IMAGE = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\n" \
    "uint8[] data\n" + HEADER
COMPRESSED = "std_msgs/Header header\nstring format\nuint8[] data\n" + HEADER
CAMERA_INFO = "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n" \
    "float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\n" \
    "sensor_msgs/RegionOfInterest roi\n" + HEADER + SEP + "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\n" \
    "uint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
IMU = "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n" \
    "geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n" \
    "geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n" + HEADER + \
    QUATERNION + VECTOR3
TF = "geometry_msgs/TransformStamped[] transforms\n" + SEP + "MSG: geometry_msgs/TransformStamped\n" \
    "std_msgs/Header header\nstring child_frame_id\nTransform transform\n" + HEADER + SEP + \
    "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n" + VECTOR3 + QUATERNION


def header(t_ns, frame):
    return {"stamp": {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9}, "frame_id": frame}


def quaternion_xyzw(r):
    """Shepperd's method: the unit quaternion of a rotation matrix, as (x, y, z, w)."""
    w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return x / n, y / n, z / n, w / n


def transform(t_ns, parent, child, xyz, xyzw):
    return {"header": header(t_ns, parent), "child_frame_id": child,
            "transform": {"translation": dict(zip("xyz", xyz)), "rotation": dict(zip("xyzw", xyzw))}}


def camera_info(t_ns, frame, k):
    fx, fy, cx, cy = k
    return {"header": header(t_ns, frame), "height": H, "width": W, "distortion_model": "plumb_bob", "d": D,
            "k": [fx, 0, cx, 0, fy, cy, 0, 0, 1], "r": [1, 0, 0, 0, 1, 0, 0, 0, 1],
            "p": [fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


def image(t_ns, encoding, step, data):
    return {"header": header(t_ns, "cam0"), "height": H, "width": W, "encoding": encoding, "is_bigendian": 0,
            "step": step, "data": bytes(data)}


def main(path, compression, crcs=True):
    yy, xx = np.mgrid[0:H, 0:W]
    p = ((7 * xx + 13 * yy) % 256).astype(np.uint8)
    q = (255 - p).astype(np.uint8)
    r3 = ((3 * p.astype(np.int64)) % 256).astype(np.uint8)
    padded = np.zeros((H, W * 3 + 8), np.uint8)
    padded[:, : W * 3] = np.dstack([p, q, r3]).reshape(H, W * 3)
    images = [
        ("mono8", W, p.tobytes()),
        ("mono16", 2 * W, (p.astype("<u2") * 256 + 77).astype("<u2").tobytes()),
        ("bgr8", 3 * W, np.dstack([p, q, r3]).tobytes()),
        ("rgb8", 3 * W + 8, padded.tobytes()),
        ("mono8", W, p.tobytes()[: W * H // 2]),
        ("bayer_rggb8", W, p.tobytes()),
        ("mono8", W, p.tobytes()),
    ]
    stamps = [T0 + k * 50_000_000 for k in range(len(images))]
    imu_stamps = [T0 - 50_000_000 + k * 5_000_000 for k in range(80)]
    with open(path, "wb") as f:
        w = Writer(f, compression=compression, enable_crcs=crcs)
        s_image = w.register_msgdef("sensor_msgs/msg/Image", IMAGE)
        s_png = w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED)
        s_info = w.register_msgdef("sensor_msgs/msg/CameraInfo", CAMERA_INFO)
        s_imu = w.register_msgdef("sensor_msgs/msg/Imu", IMU)
        s_tf = w.register_msgdef("tf2_msgs/msg/TFMessage", TF)
        half = math.sqrt(0.5)
        tf = {"transforms": [transform(T0, "body", "imu0", (0.1, 0.0, 0.0), (0.0, 0.0, half, half)),
                             transform(T0, "body", "cam0", T_BS_CAM[:, 3], quaternion_xyzw(T_BS_CAM[:, :3]))]}
        w.write_message("/tf_static", s_tf, tf, log_time=imu_stamps[0], publish_time=imu_stamps[0])
        events = [(t, 0, k) for k, t in enumerate(imu_stamps)] + [(t, 1, k) for k, t in enumerate(stamps)]
        for t, kind, k in sorted(events):
            if kind == 0:
                m = {"header": header(t, "imu0"), "orientation": {"x": 0, "y": 0, "z": 0, "w": 1},
                     "orientation_covariance": [-1] + [0] * 8,
                     "angular_velocity": {"x": 0.1, "y": -0.2, "z": 0.3}, "angular_velocity_covariance": [0] * 9,
                     "linear_acceleration": {"x": 9.81, "y": 0.0, "z": 0.0},
                     "linear_acceleration_covariance": [0] * 9}
                for _ in range(2 if k == 30 else 1):
                    w.write_message("/imu0", s_imu, m, log_time=t, publish_time=t)
                continue
            encoding, step, data = images[k]
            w.write_message("/cam0/image_raw", s_image, image(t, encoding, step, data), log_time=t, publish_time=t)
            w.write_message("/cam0/camera_info", s_info, camera_info(t, "cam0", K), log_time=t, publish_time=t)
            if k < 3:
                colour = np.dstack([2 * xx, 3 * yy, xx + yy]).clip(0, 255).astype(np.uint8)
                colour[:, :, 0] = np.roll(colour[:, :, 0], 9 * k, axis=1)
                ok, jpg = cv2.imencode(".jpg", colour, [cv2.IMWRITE_JPEG_QUALITY, 90])
                data = jpg.tobytes() if k < 2 else jpg.tobytes()[: len(jpg) // 2]
                m = {"header": header(t, "cam0"), "format": "bgr8; jpeg compressed bgr8", "data": data}
                w.write_message("/cam2/image_jpeg", s_png, m, log_time=t, publish_time=t)
                if k < 2:
                    grey = cv2.imdecode(jpg, cv2.IMREAD_GRAYSCALE)
                    w.write_message("/cam2/expected", s_image, image(t, "mono8", W, grey.tobytes()), log_time=t,
                                    publish_time=t)
            if k < 2:
                ok, png = cv2.imencode(".png", p)
                m = {"header": header(t, "cam0"), "format": "mono8; png compressed", "data": png.tobytes()}
                w.write_message("/cam1/image_png", s_png, m, log_time=t, publish_time=t)
                w.write_message("/cam1/camera_info", s_info, camera_info(t, "cam1", [10.0, 10.0, 48.0, 32.0]),
                                log_time=t, publish_time=t)
        w.finish()


if __name__ == "__main__":
    main(os.path.join(HERE, "ros2_images.mcap"), CompressionType.ZSTD)
    # The fuzz target image_log's seed: the same log without compression or CRCs, so that mutations reach the
    # messages instead of failing a checksum.
    corpus = os.path.join(HERE, "..", "..", "..", "fuzz", "corpus", "image_log")
    os.makedirs(corpus, exist_ok=True)
    main(os.path.join(corpus, "ros2_images_uncompressed.mcap"), CompressionType.NONE, crcs=False)
