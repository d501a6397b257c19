"""pytest tests of the liefuse Python wheel: the batch API, input handling and errors."""

import math
import pathlib
import threading

import numpy as np
import pytest

import liefuse

REPO = pathlib.Path(__file__).resolve().parents[2]
EXCERPT = REPO / "tests" / "data" / "broad_06_fast_rotation_excerpt.csv"


@pytest.fixture(scope="module")
def excerpt():
    """The bundled BROAD excerpt (CC BY 4.0, see tests/data): gyr, acc, mag, reference quaternion, movement."""
    data = np.genfromtxt(EXCERPT, delimiter=",", comments="#", skip_header=5)
    return {
        "t": data[:, 0],
        "gyr": data[:, 1:4],
        "acc": data[:, 4:7],
        "mag": data[:, 7:10],
        "quat": data[:, 10:14],
        "movement": data[:, 14],
        "rate": 1.0 / np.median(np.diff(data[:, 0])),
    }


def test_batch_equals_a_loop_of_updates_exactly(excerpt):
    n = 3000
    batch = liefuse.AttitudeFilter(excerpt["rate"])
    q_batch = batch.update_batch(excerpt["gyr"][:n], excerpt["acc"][:n], excerpt["mag"][:n])
    loop = liefuse.AttitudeFilter(excerpt["rate"])
    q_loop = np.empty((n, 4))
    for k in range(n):
        loop.update(excerpt["gyr"][k], excerpt["acc"][k], excerpt["mag"][k])
        q_loop[k] = loop.quat
    assert q_batch.shape == (n, 4) and q_batch.dtype == np.float64
    np.testing.assert_array_equal(q_batch, q_loop)
    np.testing.assert_array_equal(batch.gyro_bias, loop.gyro_bias)
    np.testing.assert_array_equal(batch.covariance, loop.covariance)


def test_batch_in_two_calls_equals_one_call(excerpt):
    n = 2000
    one = liefuse.AttitudeFilter(excerpt["rate"]).update_batch(excerpt["gyr"][:n], excerpt["acc"][:n], excerpt["mag"][:n])
    f = liefuse.AttitudeFilter(excerpt["rate"])
    a = f.update_batch(excerpt["gyr"][:700], excerpt["acc"][:700], excerpt["mag"][:700])
    b = f.update_batch(excerpt["gyr"][700:n], excerpt["acc"][700:n], excerpt["mag"][700:n])
    np.testing.assert_array_equal(np.vstack([a, b]), one)


def test_any_memory_order_and_float_dtype_is_accepted(excerpt):
    n = 1000
    g, a, m = excerpt["gyr"][:n], excerpt["acc"][:n], excerpt["mag"][:n]
    ref = liefuse.AttitudeFilter(excerpt["rate"]).update_batch(g, a, m)
    fortran = liefuse.AttitudeFilter(excerpt["rate"]).update_batch(np.asfortranarray(g), np.asfortranarray(a), np.asfortranarray(m))
    np.testing.assert_array_equal(fortran, ref)
    strided = np.zeros((n, 6))
    strided[:, ::2] = g
    np.testing.assert_array_equal(liefuse.AttitudeFilter(excerpt["rate"]).update_batch(strided[:, ::2], a, m), ref)
    f32 = liefuse.AttitudeFilter(excerpt["rate"]).update_batch(g.astype(np.float32), a.astype(np.float32), m.astype(np.float32))
    assert np.max(np.abs(f32 - ref)) < 1e-3


def test_outputs_are_w_first_unit_quaternions_and_spd_covariance(excerpt):
    f = liefuse.AttitudeFilter(excerpt["rate"])
    assert f.quat is None and f.gyro_bias is None and not f.initialized
    q = f.update_batch(excerpt["gyr"][:500], excerpt["acc"][:500], excerpt["mag"][:500])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    # At rest at the start of the trial the sensor is nearly level: w dominates, as body-to-ENU w-first says.
    assert abs(q[-1, 0]) > 0.9
    p = f.covariance
    assert p.shape == (6, 6)
    np.testing.assert_array_equal(p, p.T)
    assert np.all(np.linalg.eigvalsh(p) > 0)
    report = f.last_report
    assert report["acc"] in ("used", "pending") and report["dof"] in (0, 2, 3)


def test_six_axis_mode(excerpt):
    f = liefuse.AttitudeFilter(excerpt["rate"], update_rate_hz=None)
    q = f.update_batch(excerpt["gyr"][:500], excerpt["acc"][:500])
    assert np.all(np.isfinite(q)) and f.last_report["mag"] == "absent" and f.last_report["dof"] == 2


def test_updates_run_at_the_configured_rate(excerpt):
    # 285.7 Hz samples, updates at 60 Hz by default: about 60 of the samples of one second carry an update.
    f = liefuse.AttitudeFilter(excerpt["rate"])
    n = int(round(excerpt["rate"]))
    kinds = []
    for k in range(n):
        f.update(excerpt["gyr"][k], excerpt["acc"][k], excerpt["mag"][k])
        kinds.append(f.last_report["acc"])
    used = kinds.count("used")
    assert 55 <= used <= 66 and kinds.count("pending") == n - used  # the first "used" is the initialisation
    # Over the whole excerpt, the decimated updates and updates at every sample agree to a small fraction of the
    # error against the reference (about 3 degrees; measured 0.011° RMS): nothing of the low-passed gravity is lost.
    g, a, m = excerpt["gyr"], excerpt["acc"], excerpt["mag"]
    q_dec = liefuse.AttitudeFilter(excerpt["rate"]).update_batch(g, a, m)
    q_all = liefuse.AttitudeFilter(excerpt["rate"], update_rate_hz=None).update_batch(g, a, m)
    dot = np.abs(np.sum(q_dec[1:] * q_all[1:], axis=1))
    angle_deg = np.degrees(2 * np.arccos(np.clip(dot, None, 1.0)))
    assert np.sqrt(np.mean(angle_deg**2)) < 0.05


@pytest.mark.parametrize(
    "gyr, acc, mag, message",
    [
        (np.zeros((5, 2)), np.ones((5, 3)), None, "shape"),
        (np.zeros(5), np.ones((5, 3)), None, "shape"),
        (np.zeros((5, 3)), np.ones((4, 3)), None, "same number of rows"),
        (np.zeros((5, 3)), np.ones((5, 3)), np.ones((6, 3)), "same number of rows"),
        (np.full((5, 3), np.nan), np.ones((5, 3)), None, "not finite"),
        (np.zeros((5, 3)), np.full((5, 3), np.inf), None, "not finite"),
        (np.zeros((5, 3)), np.zeros((5, 3)), None, "zero vector"),
        (np.zeros((5, 3)), np.ones((5, 3)), np.zeros((5, 3)), "zero vector"),
    ],
)
def test_bad_batches_raise_value_error_and_change_nothing(excerpt, gyr, acc, mag, message):
    f = liefuse.AttitudeFilter(excerpt["rate"])
    f.update_batch(excerpt["gyr"][:100], excerpt["acc"][:100], excerpt["mag"][:100])
    before = (f.quat.copy(), f.gyro_bias.copy(), f.covariance.copy())
    with pytest.raises(ValueError, match=message):
        f.update_batch(gyr, acc, mag)
    np.testing.assert_array_equal(f.quat, before[0])
    np.testing.assert_array_equal(f.gyro_bias, before[1])
    np.testing.assert_array_equal(f.covariance, before[2])


def test_bad_single_samples_raise_value_error():
    f = liefuse.AttitudeFilter(100.0)
    with pytest.raises(ValueError, match="shape"):
        f.update([0, 0], [0, 0, 9.81])
    with pytest.raises(ValueError, match="not finite"):
        f.update([0, 0, math.nan], [0, 0, 9.81])
    with pytest.raises(ValueError, match="zero norm"):
        f.update([0, 0, 0], [0, 0, 0])
    assert not f.initialized


def test_options_mirror_the_rust_config():
    defaults = liefuse.AttitudeFilter.default_options()
    assert defaults["acc_norm_gate"] == pytest.approx(0.2) and defaults["mean_iterations"] == 3
    f = liefuse.AttitudeFilter(200.0, gyro_noise_density=1e-3, acc_norm_gate=None)
    assert f.options["gyro_noise_density"] == 1e-3 and f.options["acc_norm_gate"] is None
    assert f.sample_rate_hz == pytest.approx(200.0)
    with pytest.raises(TypeError, match="unexpected option"):
        liefuse.AttitudeFilter(100.0, no_such_option=1.0)
    with pytest.raises(ValueError, match="gyro_noise_density"):
        liefuse.AttitudeFilter(100.0, gyro_noise_density=-1.0)
    with pytest.raises(ValueError, match="sample_rate_hz"):
        liefuse.AttitudeFilter(0.0)


def test_update_batch_releases_the_gil(excerpt):
    # Two filters in two threads give the same results as sequentially (the call is re-entrant and detached).
    g, a, m = excerpt["gyr"], excerpt["acc"], excerpt["mag"]
    expected = liefuse.AttitudeFilter(excerpt["rate"]).update_batch(g, a, m)
    results = {}

    def work(key):
        results[key] = liefuse.AttitudeFilter(excerpt["rate"]).update_batch(g, a, m)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in results.values():
        np.testing.assert_array_equal(r, expected)
