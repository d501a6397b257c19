"""Writes tests/data/euroc_tiny/mav0: a tiny folder in the EuRoC / ASL layout, by writers independent of liefuse
(OpenCV's cv2.imwrite for the PNGs, Python's csv for the tables), for tests/vio_images.rs.

The sensor.yaml files copy the layout, comments and values of the EuRoC MAV dataset's V1_01_easy (ETH Zurich ASL,
Burri et al., "The EuRoC micro aerial vehicle datasets", IJRR 2016), with the camera's resolution and intrinsics
scaled down to 96 x 64 pixels. Images (pixel value (7x + 13y) mod 256, or that in the high byte / in R = G = B):
  0 grey 8-bit, 1 grey 16-bit, 2 RGB, 3 a PNG cut in half (truncated), 4 listed but missing, 5 grey 8-bit.
Run: python tests/data/euroc_tiny/make_fixture.py (needs numpy and opencv-python-headless).
"""
import csv
import math
import os

import cv2
import numpy as np

root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "mav0")
W, H = 96, 64
for sub in ["cam0/data", "imu0", "state_groundtruth_estimate0"]:
    os.makedirs(os.path.join(root, sub), exist_ok=True)

yy, xx = np.mgrid[0:H, 0:W]
pattern = ((7 * xx + 13 * yy) % 256).astype(np.uint8)
t0 = 1403715273262142976
stamps = [t0 + k * 50_000_000 for k in range(6)]
names = [f"{t}.png" for t in stamps]
data = os.path.join(root, "cam0/data")
cv2.imwrite(os.path.join(data, names[0]), pattern)
cv2.imwrite(os.path.join(data, names[1]), pattern.astype(np.uint16) * 256 + 77)
cv2.imwrite(os.path.join(data, names[2]), np.dstack([pattern] * 3))  # BGR order, all three equal
ok, encoded = cv2.imencode(".png", pattern)
with open(os.path.join(data, names[3]), "wb") as f:
    f.write(encoded.tobytes()[: len(encoded) // 2])
# names[4] is listed and not written.
cv2.imwrite(os.path.join(data, names[5]), pattern)

with open(os.path.join(root, "cam0/data.csv"), "w", newline="") as f:
    f.write("#timestamp [ns],filename\r\n")
    for t, n in zip(stamps, names):
        f.write(f"{t},{n}\r\n")

with open(os.path.join(root, "imu0/data.csv"), "w", newline="") as f:
    w = csv.writer(f, lineterminator="\r\n")
    w.writerow(["#timestamp [ns]", "w_RS_S_x [rad s^-1]", "w_RS_S_y [rad s^-1]", "w_RS_S_z [rad s^-1]",
                "a_RS_S_x [m s^-2]", "a_RS_S_y [m s^-2]", "a_RS_S_z [m s^-2]"])
    for k in range(0, 60):  # 200 Hz from 50 ms before the first image past the last one
        t = t0 - 50_000_000 + k * 5_000_000
        w.writerow([t, 0.1, -0.2, 0.3, 9.81, 0.0, 0.0])

with open(os.path.join(root, "state_groundtruth_estimate0/data.csv"), "w", newline="") as f:
    w = csv.writer(f, lineterminator="\r\n")
    w.writerow(["#timestamp", " p_RS_R_x [m]", " p_RS_R_y [m]", " p_RS_R_z [m]", " q_RS_w []", " q_RS_x []",
                " q_RS_y []", " q_RS_z []", " v_RS_R_x [m s^-1]", " v_RS_R_y [m s^-1]", " v_RS_R_z [m s^-1]",
                " b_w_RS_S_x [rad s^-1]", " b_w_RS_S_y [rad s^-1]", " b_w_RS_S_z [rad s^-1]",
                " b_a_RS_S_x [m s^-2]", " b_a_RS_S_y [m s^-2]", " b_a_RS_S_z [m s^-2]"])
    for k in range(4):
        a = 0.1 * k
        w.writerow([t0 + k * 100_000_000, 0.878612, 2.142470, 0.947262 + 0.01 * k, math.cos(a / 2), 0.0, 0.0,
                    math.sin(a / 2), 0.009474, -0.014009, -0.002145, -0.002229, 0.020700, 0.076350, -0.012492,
                    0.547666, 0.069073])

s = W / 752.0
with open(os.path.join(root, "cam0/sensor.yaml"), "w") as f:
    f.write(f"""%YAML:1.0
---
# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,
         0.0, 0.0, 0.0, 1.0]

# Camera specific definitions.
rate_hz: 20
resolution: [{W}, {H}]
camera_model: pinhole
intrinsics: [{458.654 * s:.6f}, {457.296 * s:.6f}, {367.215 * s:.6f}, {248.375 * s:.6f}] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
""")
with open(os.path.join(root, "imu0/sensor.yaml"), "w") as f:
    f.write("""%YAML:1.0
---
#Default imu sensor yaml file
sensor_type: imu
comment: VI-Sensor IMU (ADIS16448)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.0,
         0.0, 1.0, 0.0, 0.0,
         0.0, 0.0, 1.0, 0.0,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 200

# inertial sensor noise model parameters (static)
gyroscope_noise_density: 1.6968e-04     # [ rad / s / sqrt(Hz) ]   ( gyro "white noise" )
gyroscope_random_walk: 1.9393e-05       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )
accelerometer_noise_density: 2.0000e-3  # [ m / s^2 / sqrt(Hz) ]   ( accel "white noise" )
accelerometer_random_walk: 3.0000e-3    # [ m / s^3 / sqrt(Hz) ]   ( accel bias diffusion )
""")
