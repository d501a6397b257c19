"""liefuse.calib.camera_imu on a recording written here (the folder format of ../shared/data/euroc-imu-april) from a
known motion and mounting; equal to `liefuse calib-cam-imu` when LIEFUSE_CLI names the binary."""

import json
import os
import subprocess

import numpy as np
import pytest

from liefuse import calib

FX, FY, CX, CY = 458.654, 457.296, 367.215, 248.375
DIST = (-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05)
CLI = os.environ.get("LIEFUSE_CLI")


def hat(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def exp_so3(v):
    th = np.linalg.norm(v)
    if th < 1e-12:
        return np.eye(3) + hat(v)
    k = hat(v / th)
    return np.eye(3) + np.sin(th) * k + (1 - np.cos(th)) * k @ k


def log_so3(r):
    th = np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return w / 2 if th < 1e-9 else w * th / (2 * np.sin(th))


# The mounting: EuRoC's T_imu_cam0 (p_imu = T p_cam).
IMU_FROM_CAM = np.array([
    [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
    [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
    [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
    [0, 0, 0, 1.0],
])


def target_from_cam(t):
    pos = np.array([0.33, 0.33, 0.0]) + np.array(
        [0.25 * np.sin(0.9 * t), 0.2 * np.sin(1.3 * t + 0.4), -1.0 - 0.25 * np.cos(0.7 * t)])
    wob = np.array([0.25 * np.sin(2.1 * t), 0.25 * np.sin(1.7 * t + 1.0), 0.5 * np.sin(1.1 * t)])
    m = np.eye(4)
    m[:3, :3] = exp_so3(wob)
    m[:3, 3] = pos
    return m


def project(p_cam):
    x, y = p_cam[0] / p_cam[2], p_cam[1] / p_cam[2]
    k1, k2, p1, p2 = DIST
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return FX * xd + CX, FY * yd + CY


def write_recording(folder, seconds=40.0, t_d=0.002, seed=3):
    rng = np.random.default_rng(seed)
    cam_from_imu = np.linalg.inv(IMU_FROM_CAM)
    target_from_imu = lambda t: target_from_cam(t) @ cam_from_imu
    g = np.array([0.0, -9.81, 0.0])
    h = 1e-5
    t0 = 1_000_000_000_000
    rows = ["t_ns,gyr_x_rps,gyr_y_rps,gyr_z_rps,acc_x_mps2,acc_y_mps2,acc_z_mps2"]
    for k in range(int(seconds * 200)):
        t = k / 200
        m, mp, mm = target_from_imu(t), target_from_imu(t + h), target_from_imu(t - h)
        acc = (mp[:3, 3] - 2 * m[:3, 3] + mm[:3, 3]) / h**2
        rate = log_so3(mm[:3, :3].T @ mp[:3, :3]) / (2 * h)
        gyr = rate + rng.normal(0, 0.0024, 3)
        f = m[:3, :3].T @ (acc - g) + rng.normal(0, 0.028, 3)
        rows.append(f"{t0 + k * 5_000_000}," + ",".join(repr(float(v)) for v in (*gyr, *f)))
    (folder / "imu.csv").write_text("\n".join(rows) + "\n")
    rows = ["t_ns,tag_id,corner_id,target_x_m,target_y_m,target_z_m,u_px,v_px"]
    for k in range(1, int(seconds * 20) - 1):
        cam_from_target = np.linalg.inv(target_from_cam(k / 20 + t_d))
        for tag in range(36):
            x0, y0 = (tag % 6) * 0.1144, (tag // 6) * 0.1144
            for c, (dx, dy) in enumerate([(0, 0), (0.088, 0), (0.088, 0.088), (0, 0.088)]):
                p = cam_from_target @ np.array([x0 + dx, y0 + dy, 0.0, 1.0])
                u, v = project(p[:3])
                if 0 < u < 752 and 0 < v < 480:
                    u, v = float(u + rng.normal(0, 0.3)), float(v + rng.normal(0, 0.3))
                    rows.append(f"{t0 + k * 50_000_000},{tag},{c},{x0 + dx!r},{y0 + dy!r},0,{u!r},{v!r}")
    (folder / "corners_cam0.csv").write_text("\n".join(rows) + "\n")
    (folder / "camera_cam0.yaml").write_text(
        f"camera: cam0\ncamera_model: pinhole\nresolution: [752, 480]\nintrinsics: [{FX}, {FY}, {CX}, {CY}]\n"
        f"distortion_model: radtan\ndistortion_coeffs: [{DIST[0]}, {DIST[1]}, {DIST[2]}, {DIST[3]}]\nrate_hz: 20.0\n")
    # The noise above as densities (σ·√(1/200 s)).
    (folder / "imu.yaml").write_text(
        f"rate_hz: 200.0\ngyroscope_noise_density: {0.0024 / 200 ** 0.5!r}\n"
        f"accelerometer_noise_density: {0.028 / 200 ** 0.5!r}\n")


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rec")
    write_recording(folder)
    return folder


@pytest.mark.parametrize("method", ["gray-box", "closed-form"])
def test_camera_imu_recovers_the_mounting(recording, method):
    r = calib.camera_imu(recording, method=method)
    assert r["method"] == method
    rot_err = log_so3(r["imu_from_cam"][:3, :3].T @ IMU_FROM_CAM[:3, :3])
    assert np.all(np.abs(rot_err) < 4 * r["rotation_std_rad"]), (rot_err, r["rotation_std_rad"])
    lever_err = r["lever_arm_m"] - IMU_FROM_CAM[:3, 3]
    assert np.all(np.abs(lever_err) < 4 * r["lever_arm_std_m"] + 2e-3), (lever_err, r["lever_arm_std_m"])
    assert abs(r["time_offset_s"] - 0.002) < 4 * r["time_offset_std_s"] + 1e-4
    np.testing.assert_allclose(r["rotation_interval99_rad"], 2.5758 * r["rotation_std_rad"])
    assert r["images_used"] == r["images"] and r["pose_rms_px"] < 0.5
    if method == "gray-box":
        g = r["gray_box"]
        assert g["covariance_544"].shape == (16, 16) and g["iterations"] >= 1
        assert abs(g["cost_final"] - 1) < 0.1
        v = g["validation"]
        assert abs(v["std"] - 1) < 0.1 and len(v["normalised"]) > 1000
        # The refinement is better determined than the closed forms.
        assert np.all(r["lever_arm_std_m"] < r["closed_form"]["lever_arm_std_m"])
    else:
        assert "gray_box" not in r


def test_camera_imu_equals_the_cli(recording, tmp_path):
    if not CLI:
        if os.environ.get("LIEFUSE_TEST_STRICT") == "1":
            pytest.fail("LIEFUSE_CLI is not set")
        pytest.skip("LIEFUSE_CLI is not set")
    subprocess.run([CLI, "calib-cam-imu", str(recording), "--out", str(tmp_path / "r.json")], check=True,
                   capture_output=True)
    cli = json.loads((tmp_path / "r.json").read_text())
    r = calib.camera_imu(recording)
    np.testing.assert_array_equal(np.asarray(cli["imu_from_cam"]).reshape(4, 4), r["imu_from_cam"])
    assert cli["time_offset_s"] == r["time_offset_s"]
    np.testing.assert_array_equal(cli["lever_arm_std_m"], r["lever_arm_std_m"])
    assert cli["method"] == r["method"] == "gray-box"
    assert cli["gray_box"]["iterations"] == r["gray_box"]["iterations"]
    np.testing.assert_array_equal(np.asarray(cli["closed_form"]["imu_from_cam"]).reshape(4, 4),
                                  r["closed_form"]["imu_from_cam"])


def test_bad_folders_are_clear_errors(recording, tmp_path):
    with pytest.raises(OSError, match="cannot open"):
        calib.camera_imu(tmp_path / "nothing")
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("imu.csv", "corners_cam0.csv", "camera_cam0.yaml"):
        (bad / name).write_bytes((recording / name).read_bytes())
    text = (bad / "imu.csv").read_text().splitlines()
    text[5] = text[5] + ",7"
    (bad / "imu.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(ValueError, match="imu.csv:6: 8 fields"):
        calib.camera_imu(bad)
    with pytest.raises(ValueError):
        calib.camera_imu(recording, lever_arm_stride=0)
    with pytest.raises(ValueError, match="method"):
        calib.camera_imu(recording, method="kalibr")
    with pytest.raises(ValueError, match="imu_noise_scale"):
        calib.camera_imu(recording, imu_noise_scale=-1.0)
    # Without imu.yaml the gray box has no noise model; the closed forms still run.
    (bad / "imu.csv").write_bytes((recording / "imu.csv").read_bytes())
    with pytest.raises(ValueError, match="imu.yaml"):
        calib.camera_imu(bad)
    assert calib.camera_imu(bad, method="closed-form")["method"] == "closed-form"
