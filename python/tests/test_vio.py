"""liefuse.vio: the MSCKF and the simulator from Python, equal to `liefuse vio` and `liefuse sim-vio` (when
LIEFUSE_CLI names the binary; the test command sets it)."""

import json
import os
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

import liefuse

REPO = pathlib.Path(__file__).resolve().parents[2]
DATA = REPO / "tests" / "data"
EXCERPT = DATA / "vio_v1_01_excerpt"
TRAJECTORY = DATA / "trajectories" / "euroc_mav_V1_01_easy.txt"
CLI = os.environ.get("LIEFUSE_CLI")
STRICT = os.environ.get("LIEFUSE_TEST_STRICT") == "1"


def need_cli():
    if not CLI:
        if STRICT:
            pytest.fail("LIEFUSE_CLI is not set")
        pytest.skip("LIEFUSE_CLI is not set")
    return CLI


def short_trajectory(seconds=12.0):
    rows = np.loadtxt(TRAJECTORY, comments="#")[:, :8]
    return rows[rows[:, 0] < rows[0, 0] + seconds]


def test_run_on_a_folder_equals_the_cli(tmp_path):
    cli = need_cli()
    folder = tmp_path / "data"
    shutil.copytree(EXCERPT, folder)
    subprocess.run([cli, "vio", str(folder), "--out", str(tmp_path / "cli.json")], check=True, capture_output=True)
    r = liefuse.vio.run(folder)
    cli_json = json.loads((tmp_path / "cli.json").read_text())
    s = r["summary"]
    assert s["frames"] == cli_json["frames"] == len(r["t_ns"])
    for key in ("position_rmse_m", "orientation_rmse_deg", "nees_orientation", "nees_position", "time_offset_s"):
        assert s[key] == cli_json[key], key
    np.testing.assert_array_equal(r["position"][-1], cli_json["final_position_m"])
    np.testing.assert_array_equal(r["quaternions"][-1], cli_json["final_world_from_body_wxyz"])
    np.testing.assert_array_equal(np.asarray(s["imu_from_cam"]).ravel(), cli_json["imu_from_cam"])
    np.testing.assert_array_equal(r["imu_from_cam_std"][-1], cli_json["imu_from_cam_std"])
    assert r["time_offset_std_s"][-1] == cli_json["time_offset_std_s"]
    # estimate.csv: every number in Rust's shortest round-trip form, so it parses to the same doubles.
    est = np.genfromtxt(folder / "estimate.csv", delimiter=",", skip_header=1)
    assert est.shape[0] == len(r["t_ns"])
    np.testing.assert_array_equal(est[:, 1:4], r["position"])
    np.testing.assert_array_equal(est[:, 4:8], r["quaternions"])
    np.testing.assert_array_equal(est[:, 8:11], r["velocity"])
    np.testing.assert_array_equal(est[:, 11:14], r["gyro_bias"])
    np.testing.assert_array_equal(est[:, 14:17], r["accel_bias"])
    np.testing.assert_array_equal(est[:, 17:20], r["orientation_std"])
    np.testing.assert_array_equal(est[:, 20:23], r["position_std"])


def test_the_result_arrays_are_consistent():
    r = liefuse.vio.run(EXCERPT)
    n = len(r["t_ns"])
    assert n > 10 and np.all(np.diff(r["t_ns"]) > 0)
    for key, shape in (("position", (n, 3)), ("quaternions", (n, 4)), ("imu_variance", (n, 15)),
                       ("imu_from_cam", (n, 4, 4)), ("imu_from_cam_std", (n, 6)), ("time_offset_s", (n,)),
                       ("update_ms", (n,))):
        assert r[key].shape == shape, key
    np.testing.assert_allclose(np.linalg.norm(r["quaternions"], axis=1), 1.0, atol=1e-12)
    # The standard deviations are the square roots of the covariance diagonal.
    np.testing.assert_allclose(r["orientation_std"], np.sqrt(r["imu_variance"][:, 0:3]), rtol=1e-12)
    np.testing.assert_allclose(r["position_std"], np.sqrt(r["imu_variance"][:, 3:6]), rtol=1e-12)
    np.testing.assert_allclose(np.diag(r["summary"]["final_imu_covariance"]), r["imu_variance"][-1], rtol=1e-12)
    assert np.all(np.isfinite(r["imu_from_cam_std"])) and np.all(r["time_offset_std_s"] > 0)
    np.testing.assert_array_equal(r["imu_from_cam"][:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)))
    # The calibration is estimated: its uncertainty shrinks from the prior.
    assert np.all(r["imu_from_cam_std"][-1] < r["imu_from_cam_std"][0])
    fixed = liefuse.vio.run(EXCERPT, estimate_extrinsics=False, estimate_time_offset=False)
    assert np.all(np.isnan(fixed["imu_from_cam_std"])) and np.all(np.isnan(fixed["time_offset_std_s"]))
    np.testing.assert_array_equal(fixed["imu_from_cam"][0], fixed["imu_from_cam"][-1])
    f32 = liefuse.vio.run(EXCERPT, precision="f32", window=7)
    assert f32["summary"]["options"]["precision"] == "f32"
    assert f32["summary"]["position_rmse_m"] < 0.2


def test_arrays_make_the_same_dataset_and_the_same_run():
    read = liefuse.vio.read(EXCERPT)
    imu, feats, gt = read.imu, read.features, read.groundtruth
    built = liefuse.vio.from_arrays(imu["t_ns"], imu["gyr"], imu["acc"], feats["t_ns"], feats["feature_id"],
                                    feats["uv"], EXCERPT / "camera.yaml", gt["t_ns"], gt["state"])
    assert built.frames == read.frames and built.camera == read.camera
    a, b = liefuse.vio.run(read), liefuse.vio.run(built)
    for key in ("t_ns", "position", "quaternions", "imu_variance", "imu_from_cam"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    # The camera of another dataset works too.
    again = liefuse.vio.from_arrays(imu["t_ns"], imu["gyr"], imu["acc"], feats["t_ns"], feats["feature_id"],
                                    feats["uv"], read, gt["t_ns"], gt["state"])
    np.testing.assert_array_equal(liefuse.vio.run(again)["position"], a["position"])


def test_bad_arrays_and_folders_are_clear_errors(tmp_path):
    read = liefuse.vio.read(EXCERPT)
    imu, feats = read.imu, read.features
    t = imu["t_ns"].copy()
    t[5] = t[4]
    with pytest.raises(ValueError, match="imu row 5: .*does not increase"):
        liefuse.vio.from_arrays(t, imu["gyr"], imu["acc"], feats["t_ns"], feats["feature_id"], feats["uv"], read)
    gyr = imu["gyr"].copy()
    gyr[7, 1] = np.nan
    with pytest.raises(ValueError, match="imu row 7: .*not finite"):
        liefuse.vio.from_arrays(imu["t_ns"], gyr, imu["acc"], feats["t_ns"], feats["feature_id"], feats["uv"], read)
    ids = feats["feature_id"].copy()
    ids[1] = ids[0]
    with pytest.raises(ValueError, match="features row 1: feature .* appears twice"):
        liefuse.vio.from_arrays(imu["t_ns"], imu["gyr"], imu["acc"], feats["t_ns"], ids, feats["uv"], read)
    with pytest.raises(ValueError, match="shape"):
        liefuse.vio.from_arrays(imu["t_ns"], imu["gyr"][:, :2], imu["acc"], feats["t_ns"], ids, feats["uv"], read)
    no_truth = liefuse.vio.from_arrays(imu["t_ns"], imu["gyr"], imu["acc"], feats["t_ns"], feats["feature_id"],
                                       feats["uv"], read)
    # Without a ground truth the run starts at rest, else in motion; the excerpt begins 10 s into the flight.
    with pytest.raises(ValueError, match="no initial state: the data do not begin at rest"):
        liefuse.vio.run(no_truth, start="rest")
    started = liefuse.vio.run(no_truth)
    assert started["summary"]["start"] == "motion"
    assert started["summary"]["motion_start"]["features"] >= 15
    assert np.isnan(started["summary"]["position_rmse_m"])
    with pytest.raises(FileNotFoundError):
        liefuse.vio.run(tmp_path / "nothing")
    shutil.copytree(EXCERPT, tmp_path / "bad")
    text = (tmp_path / "bad" / "imu.csv").read_text().splitlines()
    text[3] = "not,a,row"
    (tmp_path / "bad" / "imu.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(ValueError, match="imu.csv:4:"):
        liefuse.vio.run(tmp_path / "bad")
    with pytest.raises(TypeError, match="unexpected option 'windows'"):
        liefuse.vio.run(read, windows=3)
    with pytest.raises(ValueError):
        liefuse.vio.run(read, window=1)


def test_simulate_equals_sim_vio_and_arrays_equal_the_file(tmp_path):
    rows = short_trajectory()
    np.savetxt(tmp_path / "traj.txt", rows, fmt="%.17g")
    from_file = liefuse.vio.simulate(tmp_path / "traj.txt", seed=3)
    from_array = liefuse.vio.simulate(rows, seed=3)
    np.testing.assert_array_equal(from_file.imu["gyr"], from_array.imu["gyr"])
    np.testing.assert_array_equal(from_file.features["uv"], from_array.features["uv"])
    assert from_file.landmarks.shape[1] == 3 and from_file.frames > 50
    other_seed = liefuse.vio.simulate(rows, seed=4)
    assert not np.array_equal(other_seed.imu["gyr"], from_file.imu["gyr"])
    # Wrong sensors (issue 15): the IMU shape changes the readings, not the pixels; the camera the reverse.
    imu_wrong = liefuse.vio.simulate(rows, seed=3, calibration_error="imu")
    camera_wrong = liefuse.vio.simulate(rows, seed=3, calibration_error="camera")
    assert not np.array_equal(imu_wrong.imu["gyr"], from_file.imu["gyr"])
    np.testing.assert_array_equal(imu_wrong.features["uv"], from_file.features["uv"])
    np.testing.assert_array_equal(camera_wrong.imu["gyr"], from_file.imu["gyr"])
    assert not np.array_equal(camera_wrong.features["uv"], from_file.features["uv"])
    with pytest.raises(ValueError, match="give imu, camera or all"):
        liefuse.vio.simulate(rows, calibration_error="lens")
    r = liefuse.vio.run(from_array)
    assert r["summary"]["position_rmse_m"] < 0.5
    # The camera calibrated online (issue 15): its σ below Table 8.4's σ₀, and better than the nominal camera fixed.
    fixed = liefuse.vio.run(camera_wrong)
    calibrated = liefuse.vio.run(camera_wrong, estimate_intrinsics=True, estimate_distortion=True)
    assert calibrated["camera_std"].shape == (calibrated["t_ns"].shape[0], 8)
    assert np.all(np.isnan(fixed["camera_std"]))
    assert np.all(calibrated["camera_std"][-1] < [9, 9, 11, 11, 0.04, 0.04, 0.02, 0.02])
    assert calibrated["summary"]["position_rmse_m"] < fixed["summary"]["position_rmse_m"]
    # A rolling shutter (20 ms readout): its readout time estimated from 0 with Table 8.4's σ₀ of 10 ms.
    rolling = liefuse.vio.simulate(rows, seed=3, rolling_shutter_s=0.02)
    est = liefuse.vio.run(rolling, estimate_readout_time=True, readout_time_s=0.0)
    t_r, t_r_std = est["readout_time_s"][-1], est["readout_time_std_s"][-1]
    assert abs(t_r - 0.02) < 3 * t_r_std and t_r_std < 0.002, (t_r, t_r_std)
    assert np.all(np.isnan(r["readout_time_std_s"])) and np.all(r["readout_time_s"] == 0)
    with pytest.raises(ValueError, match="need at least 4"):
        liefuse.vio.simulate(rows[:3])
    with pytest.raises(ValueError, match="row 1: time"):
        liefuse.vio.simulate(rows[[0, 0, 1, 2, 3]])
    from_file.write(tmp_path / "py")
    if not CLI and not STRICT:
        return
    cli = need_cli()
    subprocess.run([cli, "sim-vio", "--trajectory", str(tmp_path / "traj.txt"), "--seed", "3", "--out",
                    str(tmp_path / "cli")], check=True, capture_output=True)
    for name in ("imu.csv", "features.csv", "camera.yaml", "groundtruth.csv"):
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name


def test_landmarks_from_python_equal_the_cli(tmp_path):
    # The hybrid MSCKF-SLAM options (`landmarks`, `joseph_form`) reach the same estimator as the CLI's flags.
    cli = need_cli()
    folder = tmp_path / "data"
    shutil.copytree(EXCERPT, folder)
    out = tmp_path / "cli.json"
    subprocess.run([cli, "vio", str(folder), "--landmarks", "16", "--no-joseph", "--out", str(out)], check=True,
                   capture_output=True)
    r = liefuse.vio.run(folder, landmarks=16, joseph_form=False)
    cli_json = json.loads(out.read_text())
    assert r["summary"]["options"]["landmarks"] == 16
    for key in ("position_rmse_m", "orientation_rmse_deg", "nees_orientation", "nees_position"):
        assert r["summary"][key] == cli_json[key], key
    np.testing.assert_array_equal(r["position"][-1], cli_json["final_position_m"])
    pure = liefuse.vio.run(folder)
    assert not np.array_equal(pure["position"], r["position"])
    with pytest.raises(ValueError):
        liefuse.vio.run(folder, landmarks=65)
    # Anchored inverse depth: `landmark_parametrization` and the CLI's `--inverse-depth` run the same filter.
    out = tmp_path / "cli_id.json"
    subprocess.run([cli, "vio", str(folder), "--landmarks", "16", "--no-joseph", "--inverse-depth", "--out",
                    str(out)], check=True, capture_output=True)
    a = liefuse.vio.run(folder, landmarks=16, joseph_form=False, landmark_parametrization="anchored_inverse_depth")
    assert a["summary"]["options"]["landmark_parametrization"] == "anchored_inverse_depth"
    np.testing.assert_array_equal(a["position"][-1], json.loads(out.read_text())["final_position_m"])
    assert not np.array_equal(a["position"], r["position"])
    with pytest.raises(ValueError):
        liefuse.vio.run(folder, landmarks=16, landmark_parametrization="inverse")
