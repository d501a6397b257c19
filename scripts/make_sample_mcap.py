#!/usr/bin/env python3
"""Write MCAP logs of IMU data with an independent writer (the `mcap` and `mcap-ros2-support` Python packages).

From the bundled BROAD excerpt (CC BY 4.0, see tests/data/README.md) it writes, under tests/data/:
  broad_06_excerpt_ros2.mcap   ROS 2 sensor_msgs/msg/Imu on /imu and sensor_msgs/msg/MagneticField on /mag
                               (CDR, ros2msg schemas, zstd chunks), header stamps from the excerpt's clock;
  broad_06_excerpt_json.mcap   the same fields as JSON messages (jsonschema), for logs not written by ROS;
  imu_out_of_order.mcap        a short ROS 2 log whose stamps go backwards once;
  imu_other_schema.mcap        a log with only a std_msgs/msg/String channel.
The magnetometer is converted from µT to tesla, as sensor_msgs/MagneticField requires.

Usage: python3 scripts/make_sample_mcap.py [--seconds 20]    (pip install mcap mcap-ros2-support)
       python3 scripts/make_sample_mcap.py --long OUT.mcap --repeat 60
           writes a long log for the streaming benchmark: the excerpt repeated, stamps continuing.
"""
import argparse
import json
import pathlib

import numpy as np
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer

REPO = pathlib.Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"

HEADER = """std_msgs/Header header
"""
DEPENDENCIES = """
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
VECTOR3 = """
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""
QUATERNION = """
================================================================================
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
"""
IMU = (
    HEADER
    + """geometry_msgs/Quaternion orientation
float64[9] orientation_covariance
geometry_msgs/Vector3 angular_velocity
float64[9] angular_velocity_covariance
geometry_msgs/Vector3 linear_acceleration
float64[9] linear_acceleration_covariance
"""
    + DEPENDENCIES
    + QUATERNION
    + VECTOR3
)
MAGNETIC_FIELD = (
    HEADER
    + """geometry_msgs/Vector3 magnetic_field
float64[9] magnetic_field_covariance
"""
    + DEPENDENCIES
    + VECTOR3
)


def load(seconds: float):
    d = np.genfromtxt(DATA / "broad_06_fast_rotation_excerpt.csv", delimiter=",", comments="#", skip_header=5)
    d = d[d[:, 0] < seconds]
    return d[:, 0], d[:, 1:4], d[:, 4:7], d[:, 7:10] * 1e-6


def stamp(t_ns: int):
    return {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}


def imu_message(t_ns, g, a):
    nan9 = [0.0] * 9
    nan9[0] = -1.0  # orientation not provided (REP 145)
    return {
        "header": {"stamp": stamp(t_ns), "frame_id": "imu"},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        "orientation_covariance": nan9,
        "angular_velocity": {"x": g[0], "y": g[1], "z": g[2]},
        "angular_velocity_covariance": [0.0] * 9,
        "linear_acceleration": {"x": a[0], "y": a[1], "z": a[2]},
        "linear_acceleration_covariance": [0.0] * 9,
    }


def mag_message(t_ns, m):
    return {
        "header": {"stamp": stamp(t_ns), "frame_id": "imu"},
        "magnetic_field": {"x": m[0], "y": m[1], "z": m[2]},
        "magnetic_field_covariance": [0.0] * 9,
    }


def write_ros2(path, t, gyr, acc, mag, t0_ns=1_700_000_000_000_000_000, swap_at=None):
    with open(path, "wb") as f:
        w = Ros2Writer(f)
        imu_schema = w.register_msgdef("sensor_msgs/msg/Imu", IMU)
        mag_schema = w.register_msgdef("sensor_msgs/msg/MagneticField", MAGNETIC_FIELD)
        for k in range(len(t)):
            kk = k
            if swap_at is not None and k in (swap_at, swap_at + 1):
                kk = swap_at + 1 if k == swap_at else swap_at  # two stamps exchanged: time goes backwards once
            t_ns = t0_ns + int(round(t[kk] * 1e9))
            w.write_message("/imu", imu_schema, imu_message(t_ns, gyr[k], acc[k]), log_time=t_ns, publish_time=t_ns)
            w.write_message("/mag", mag_schema, mag_message(t_ns, mag[k]), log_time=t_ns, publish_time=t_ns)
        w.finish()


def write_json(path, t, gyr, acc, mag, t0_ns=1_700_000_000_000_000_000):
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start(profile="", library="make_sample_mcap.py")
        imu_schema = w.register_schema("sensor_msgs/msg/Imu", "jsonschema", json.dumps({"type": "object"}).encode())
        mag_schema = w.register_schema(
            "sensor_msgs/msg/MagneticField", "jsonschema", json.dumps({"type": "object"}).encode()
        )
        imu = w.register_channel("/imu", "json", imu_schema)
        mag_ch = w.register_channel("/mag", "json", mag_schema)
        for k in range(len(t)):
            t_ns = t0_ns + int(round(t[k] * 1e9))
            w.add_message(imu, t_ns, json.dumps(imu_message(t_ns, gyr[k], acc[k])).encode(), t_ns)
            w.add_message(mag_ch, t_ns, json.dumps(mag_message(t_ns, mag[k])).encode(), t_ns)
        w.finish()


def write_other_schema(path):
    with open(path, "wb") as f:
        w = Ros2Writer(f)
        schema = w.register_msgdef("std_msgs/msg/String", "string data\n")
        for k in range(10):
            w.write_message("/chatter", schema, {"data": f"hello {k}"}, log_time=k * 1000, publish_time=k * 1000)
        w.finish()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--long", type=pathlib.Path, default=None)
    ap.add_argument("--repeat", type=int, default=60)
    args = ap.parse_args()
    t, gyr, acc, mag = load(args.seconds)
    if args.long is not None:
        period = t[-1] + (t[1] - t[0])
        reps = args.repeat
        tt = np.concatenate([t + k * period for k in range(reps)])
        write_ros2(args.long, tt, np.tile(gyr, (reps, 1)), np.tile(acc, (reps, 1)), np.tile(mag, (reps, 1)))
        print(args.long, args.long.stat().st_size, "bytes,", 2 * len(tt), "messages")
        return
    write_ros2(DATA / "broad_06_excerpt_ros2.mcap", t, gyr, acc, mag)
    write_json(DATA / "broad_06_excerpt_json.mcap", t, gyr, acc, mag)
    n = 600
    write_ros2(DATA / "imu_out_of_order.mcap", t[:n], gyr[:n], acc[:n], mag[:n], swap_at=400)
    write_other_schema(DATA / "imu_other_schema.mcap")
    for p in sorted(DATA.glob("*.mcap")):
        print(p.name, p.stat().st_size, "bytes")


if __name__ == "__main__":
    main()
