"""liefuse.replay (the CLI's MCAP reader, estimates as arrays) and liefuse.fleet (many logs, serial or on Dask).

The comparisons with the CLI run when LIEFUSE_CLI names the `liefuse` binary (the test command sets it, and
LIEFUSE_TEST_STRICT=1 so that neither the CLI nor Dask can be skipped there)."""

import os
import pathlib
import shutil
import subprocess
import csv
import importlib

import numpy as np
import pytest

import liefuse

REPO = pathlib.Path(__file__).resolve().parents[2]
DATA = REPO / "tests" / "data"
SAMPLE = DATA / "broad_06_excerpt_ros2.mcap"
STRICT = os.environ.get("LIEFUSE_TEST_STRICT") == "1"
CLI = os.environ.get("LIEFUSE_CLI")


def need(module):
    """The optional module (the `fleet` extra), skipped when it is missing, except in the test command."""
    return importlib.import_module(module) if STRICT else pytest.importorskip(module)


def need_cli():
    if not CLI:
        if STRICT:
            pytest.fail("LIEFUSE_CLI is not set")
        pytest.skip("LIEFUSE_CLI is not set")
    return CLI


def test_the_arrays_are_the_filter_on_the_logged_samples():
    """The sample was written from the bundled CSV excerpt (scripts/make_sample_mcap.py: stamps t0 + round(t·1e9),
    the field in tesla); the replay pairs each field with the IMU sample of its stamp, so its estimates are the
    batch API's on those samples, bit for bit."""
    r = liefuse.replay(SAMPLE)
    d = np.genfromtxt(DATA / "broad_06_fast_rotation_excerpt.csv", delimiter=",", comments="#", skip_header=5)
    d = d[d[:, 0] < 20.0]
    t_ns = 1_700_000_000_000_000_000 + np.round(d[:, 0] * 1e9).astype(np.int64)
    q = liefuse.AttitudeFilter().update_batch(t_ns, d[:, 1:4], d[:, 4:7], d[:, 7:10] * 1e-6)
    assert r["quaternions"].shape == (len(d), 4)
    np.testing.assert_array_equal(r["t_ns"], t_ns)
    np.testing.assert_array_equal(r["quaternions"], q)
    assert r["gyro_bias"].shape == (len(d), 3)
    assert set(r["acc_use"]) == {"used", "pending"} and set(r["mag_use"]) == {"used", "pending"}
    s = r["summary"]
    assert s["estimates"] == len(d) and s["failure"] is None and s["imu_topic"] == "/imu"
    assert s["acc_use"]["used"] == int(np.sum(r["acc_use"] == "used"))
    np.testing.assert_array_equal(s["final_gyro_bias"], r["gyro_bias"][-1])
    np.testing.assert_array_equal(r["epoch"], 0)


def test_bytes_paths_and_file_urls_give_the_same_result(tmp_path):
    a = liefuse.replay(SAMPLE)
    b = liefuse.replay(SAMPLE.read_bytes())
    c = liefuse.replay("file://" + str(SAMPLE))
    for other in (b, c):
        for key in ("t_ns", "quaternions", "gyro_bias", "acc_use", "mag_use"):
            np.testing.assert_array_equal(a[key], other[key])
    # The JSON twin holds the same samples.
    j = liefuse.replay(DATA / "broad_06_excerpt_json.mcap")
    np.testing.assert_array_equal(a["quaternions"], j["quaternions"])


def test_fsspec_urls_in_and_out():
    fsspec = need("fsspec")
    fs = fsspec.filesystem("memory")
    fs.pipe("/logs/run.mcap", SAMPLE.read_bytes())
    r = liefuse.replay("memory://logs/run.mcap", "memory://out/run.liefuse.mcap")
    assert len(r["t_ns"]) == 5715
    written = fs.cat("/out/run.liefuse.mcap")
    local = liefuse._liefuse.replay_log(str(SAMPLE), return_output=True)[1]
    assert written == local


def test_errors_carry_the_clis_message_and_the_estimates_before_the_damage(tmp_path):
    with pytest.raises(FileNotFoundError, match="no/such.mcap"):
        liefuse.replay(tmp_path / "no/such.mcap")
    cut = SAMPLE.read_bytes()[:300_000]
    with pytest.raises(liefuse.ReplayError, match="truncated or corrupt") as e:
        liefuse.replay(cut)
    partial = e.value.result
    whole = liefuse.replay(SAMPLE)
    n = len(partial["t_ns"])
    assert 0 < n < len(whole["t_ns"])
    np.testing.assert_array_equal(partial["quaternions"], whole["quaternions"][:n])
    returned = liefuse.replay(cut, on_damage="return")
    assert returned["summary"]["failure"] == str(e.value)
    with pytest.raises(liefuse.ReplayError, match="out of order or duplicate"):
        liefuse.replay(DATA / "imu_out_of_order.mcap", strict=True)
    with pytest.raises(liefuse.ReplayError, match="no channel with a sensor_msgs/msg/Imu schema"):
        liefuse.replay(DATA / "imu_other_schema.mcap")
    with pytest.raises(TypeError, match="unexpected option 'bogus'"):
        liefuse.replay(SAMPLE, bogus=1)
    with pytest.raises(ValueError):
        liefuse.replay(SAMPLE, reorder_window_s=-1.0)
    with pytest.raises(ValueError):
        liefuse.replay(SAMPLE, gyro_noise_density=-1.0)
    if CLI:
        out = subprocess.run([CLI, "replay", "-o", str(tmp_path / "x.mcap"), "--strict",
                              str(DATA / "imu_out_of_order.mcap")], capture_output=True, text=True)
        assert out.returncode == 1
        with pytest.raises(liefuse.ReplayError) as strict:
            liefuse.replay(DATA / "imu_out_of_order.mcap", strict=True)
        assert f"error: {strict.value}" in out.stderr.splitlines()


def test_options_reach_the_filter():
    six = liefuse.replay(SAMPLE, use_mag=False)
    assert six["summary"]["mag_topic"] is None and set(six["mag_use"]) == {"absent"}
    assert not np.array_equal(six["quaternions"], liefuse.replay(SAMPLE)["quaternions"])
    every = liefuse.replay(SAMPLE, update_rate_hz=None)
    assert set(every["acc_use"]) == {"used"}


def test_the_output_file_equals_the_clis_byte_for_byte(tmp_path):
    cli = need_cli()
    subprocess.run([cli, "replay", str(SAMPLE), "-o", str(tmp_path / "cli.mcap")], check=True, capture_output=True)
    liefuse.replay(SAMPLE, tmp_path / "py.mcap")
    assert (tmp_path / "py.mcap").read_bytes() == (tmp_path / "cli.mcap").read_bytes()


@pytest.fixture(scope="module")
def eight_logs(tmp_path_factory):
    """The sample, its JSON twin, four cuts of it, a log whose clock goes back once, and one without IMU."""
    d = tmp_path_factory.mktemp("logs")
    data = SAMPLE.read_bytes()
    files = {"a_sample.mcap": data, "b_json.mcap": (DATA / "broad_06_excerpt_json.mcap").read_bytes()}
    for pct in (20, 40, 60, 80):
        files[f"c_cut{pct}.mcap"] = data[: len(data) * pct // 100]
    files["g_out_of_order.mcap"] = (DATA / "imu_out_of_order.mcap").read_bytes()
    files["h_other_schema.mcap"] = (DATA / "imu_other_schema.mcap").read_bytes()
    paths = []
    for name, content in files.items():
        (d / name).write_bytes(content)
        paths.append(str(d / name))
    return paths


def same_rows(a, b):
    assert list(a) == list(liefuse.fleet.COLUMNS) == list(b)
    for c in liefuse.fleet.COLUMNS:
        if c == "output":
            continue
        if a[c].dtype == object:
            assert list(a[c]) == list(b[c]), c
        else:
            np.testing.assert_array_equal(a[c], b[c], err_msg=c)


def test_fleet_serial_rows(eight_logs, tmp_path):
    table = liefuse.fleet.process(eight_logs + [str(tmp_path / "missing.mcap")], client="serial",
                                  out_dir=tmp_path / "out")
    assert list(table["status"]) == ["ok", "ok"] + ["damaged"] * 4 + ["ok", "damaged", "failed"]
    assert table["imu_messages"][0] == 5715 and table["estimates"][-1] == -1
    assert "No such file" in table["error"][-1]
    assert (tmp_path / "out" / "a_sample.liefuse.mcap").exists()
    with pytest.raises(ValueError, match="would both be written"):
        liefuse.fleet.process([eight_logs[0], eight_logs[0]], client="serial", out_dir=tmp_path / "o2")


def test_fleet_on_a_local_dask_cluster_equals_serial_and_the_cli(eight_logs, tmp_path):
    distributed = need("dask.distributed")
    serial = liefuse.fleet.process(eight_logs, client="serial", out_dir=tmp_path / "serial")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        with distributed.Client(cluster) as client:
            parallel = liefuse.fleet.process(eight_logs, client, out_dir=tmp_path / "dask")
    finally:
        cluster.close()
    same_rows(serial, parallel)
    for name in os.listdir(tmp_path / "serial"):
        assert (tmp_path / "serial" / name).read_bytes() == (tmp_path / "dask" / name).read_bytes(), name
    assert len(os.listdir(tmp_path / "dask")) == 8
    if not CLI and not STRICT:
        return
    cli = need_cli()
    run = subprocess.run([cli, "replay", *eight_logs, "-o", str(tmp_path / "cli"), "--jobs", "2", "--table",
                          str(tmp_path / "table.csv")], capture_output=True, text=True)
    assert run.returncode == 1, run.stderr
    with open(tmp_path / "table.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["log"] for r in rows] == list(serial["log"])
    for k, r in enumerate(rows):
        assert r["status"] == serial["status"][k] and r["error"] == serial["error"][k]
        for c in ("imu_messages", "mag_messages", "mag_paired", "acc_used", "mag_used", "estimates", "skipped",
                  "reinitialised"):
            assert int(r[c]) == serial[c][k], c
        for c in ("gyro_bias_x_rps", "gyro_bias_y_rps", "gyro_bias_z_rps"):
            assert float(r[c] or "nan") == serial[c][k] or (r[c] == "" and np.isnan(serial[c][k])), c
    for name in os.listdir(tmp_path / "cli"):
        assert (tmp_path / "cli" / name).read_bytes() == (tmp_path / "serial" / name).read_bytes(), name
    # And the table written from Python reads back as the CLI's.
    liefuse.fleet.write_csv(serial, tmp_path / "py.csv")
    with open(tmp_path / "py.csv") as f:
        py_rows = list(csv.DictReader(f))
    assert [r["status"] for r in py_rows] == [r["status"] for r in rows]
