"""pytest tests of the liefuse Python wheel: the batch API, input handling and errors."""

import ast
import copy
import math
import pickle
import pathlib
import threading
import time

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
        # The time column has six decimals: rounding to whole ns recovers the exact clock.
        "t_ns": np.round(data[:, 0] * 1e9).astype(np.int64),
        "gyr": data[:, 1:4],
        "acc": data[:, 4:7],
        "mag": data[:, 7:10],
        "quat": data[:, 10:14],
        "movement": data[:, 14],
    }


def test_batch_equals_a_loop_of_updates_exactly(excerpt):
    n = 3000
    batch = liefuse.AttitudeFilter()
    q_batch = batch.update_batch(excerpt["t_ns"][:n], excerpt["gyr"][:n], excerpt["acc"][:n], excerpt["mag"][:n])
    loop = liefuse.AttitudeFilter()
    q_loop = np.empty((n, 4))
    for k in range(n):
        loop.update(int(excerpt["t_ns"][k]), excerpt["gyr"][k], excerpt["acc"][k], excerpt["mag"][k])
        q_loop[k] = loop.quat
    assert q_batch.shape == (n, 4) and q_batch.dtype == np.float64
    np.testing.assert_array_equal(q_batch, q_loop)
    np.testing.assert_array_equal(batch.gyro_bias, loop.gyro_bias)
    np.testing.assert_array_equal(batch.covariance, loop.covariance)


def test_batch_in_two_calls_equals_one_call(excerpt):
    n = 2000
    one = liefuse.AttitudeFilter().update_batch(excerpt["t_ns"][:n], excerpt["gyr"][:n], excerpt["acc"][:n], excerpt["mag"][:n])
    f = liefuse.AttitudeFilter()
    a = f.update_batch(excerpt["t_ns"][:700], excerpt["gyr"][:700], excerpt["acc"][:700], excerpt["mag"][:700])
    b = f.update_batch(excerpt["t_ns"][700:n], excerpt["gyr"][700:n], excerpt["acc"][700:n], excerpt["mag"][700:n])
    np.testing.assert_array_equal(np.vstack([a, b]), one)


def test_any_memory_order_and_float_dtype_is_accepted(excerpt):
    n = 1000
    t, g, a, m = excerpt["t_ns"][:n], excerpt["gyr"][:n], excerpt["acc"][:n], excerpt["mag"][:n]
    ref = liefuse.AttitudeFilter().update_batch(t, g, a, m)
    fortran = liefuse.AttitudeFilter().update_batch(t, np.asfortranarray(g), np.asfortranarray(a), np.asfortranarray(m))
    np.testing.assert_array_equal(fortran, ref)
    strided = np.zeros((n, 6))
    strided[:, ::2] = g
    np.testing.assert_array_equal(liefuse.AttitudeFilter().update_batch(t, strided[:, ::2], a, m), ref)
    np.testing.assert_array_equal(liefuse.AttitudeFilter().update_batch(list(t), g, a, m), ref)
    f32 = liefuse.AttitudeFilter().update_batch(t, g.astype(np.float32), a.astype(np.float32), m.astype(np.float32))
    assert np.max(np.abs(f32 - ref)) < 1e-3


def test_float_times_are_refused_not_truncated(excerpt):
    f = liefuse.AttitudeFilter()
    with pytest.raises(TypeError):
        f.update_batch(excerpt["t_ns"][:10].astype(np.float64), excerpt["gyr"][:10], excerpt["acc"][:10])
    assert not f.initialized


def test_outputs_are_w_first_unit_quaternions_and_spd_covariance(excerpt):
    f = liefuse.AttitudeFilter()
    assert f.quat is None and f.gyro_bias is None and f.t_ns is None and not f.initialized
    q = f.update_batch(excerpt["t_ns"][:500], excerpt["gyr"][:500], excerpt["acc"][:500], excerpt["mag"][:500])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert f.t_ns == excerpt["t_ns"][499]
    # At rest at the start of the trial the sensor is nearly level: w dominates, as body-to-ENU w-first says.
    assert abs(q[-1, 0]) > 0.9
    p = f.covariance
    assert p.shape == (6, 6)
    np.testing.assert_array_equal(p, p.T)
    assert np.all(np.linalg.eigvalsh(p) > 0)
    # Samples are gathered between the 60 Hz updates: a gathered sample reports no measurement (dof 0), the sample
    # an update falls on reports gravity (2) plus the heading-only magnetometer update (1) of the default
    # configuration, the sensor level and the field far from vertical.
    k = 500
    while f.last_report["acc"] == "pending":
        assert (f.last_report["mag"], f.last_report["dof"]) == ("pending", 0)
        f.update(int(excerpt["t_ns"][k]), excerpt["gyr"][k], excerpt["acc"][k], excerpt["mag"][k])
        k += 1
    report = f.last_report
    assert (report["acc"], report["mag"], report["dof"]) == ("used", "used", 3)


def test_six_axis_mode(excerpt):
    f = liefuse.AttitudeFilter(update_rate_hz=None)
    q = f.update_batch(excerpt["t_ns"][:500], excerpt["gyr"][:500], excerpt["acc"][:500])
    assert np.all(np.isfinite(q)) and f.last_report["mag"] == "absent" and f.last_report["dof"] == 2


def test_updates_run_at_the_configured_rate(excerpt):
    # 285.7 Hz samples, updates at `update_rate_hz` (30 Hz by default): about that many of the samples of one second
    # carry an update.
    rate = liefuse.AttitudeFilter.default_options()["update_rate_hz"]
    f = liefuse.AttitudeFilter()
    n = 286
    kinds = []
    for k in range(n):
        f.update(int(excerpt["t_ns"][k]), excerpt["gyr"][k], excerpt["acc"][k], excerpt["mag"][k])
        kinds.append(f.last_report["acc"])
    used = kinds.count("used")
    assert 0.9 * rate <= used <= 1.1 * rate + 1 and kinds.count("pending") == n - used  # the first: the initialisation
    # Over the whole excerpt, the decimated updates and updates at every sample are two computations of the same
    # estimate: they must agree within the project's criterion for that, 0.1° (the firmware's f32 filter against
    # the host's f64 one, scripts/test.sh), far below the filter's error against the reference (about 3°).
    t, g, a, m = excerpt["t_ns"], excerpt["gyr"], excerpt["acc"], excerpt["mag"]
    q_dec = liefuse.AttitudeFilter().update_batch(t, g, a, m)
    q_all = liefuse.AttitudeFilter(update_rate_hz=None).update_batch(t, g, a, m)
    dot = np.abs(np.sum(q_dec[1:] * q_all[1:], axis=1))
    angle_deg = np.degrees(2 * np.arccos(np.clip(dot, None, 1.0)))
    assert np.sqrt(np.mean(angle_deg**2)) < 0.1


@pytest.mark.parametrize(
    "t_ns, gyr, acc, mag, message",
    [
        (None, np.zeros((5, 2)), np.ones((5, 3)), None, "shape"),
        (None, np.zeros(5), np.ones((5, 3)), None, "shape"),
        (None, np.zeros((5, 3)), np.ones((4, 3)), None, "same number of rows"),
        (None, np.zeros((5, 3)), np.ones((5, 3)), np.ones((6, 3)), "same number of rows"),
        (np.arange(4), np.zeros((5, 3)), np.ones((5, 3)), None, "same number of rows"),
        (np.array([1, 2, 2, 3, 4]), np.zeros((5, 3)), np.ones((5, 3)), None, "increase strictly"),
        (None, np.full((5, 3), np.nan), np.ones((5, 3)), None, "not finite"),
        (None, np.zeros((5, 3)), np.full((5, 3), np.inf), None, "not finite"),
        (None, np.zeros((5, 3)), np.zeros((5, 3)), None, "zero vector"),
        (None, np.zeros((5, 3)), np.ones((5, 3)), np.zeros((5, 3)), "zero vector"),
        (np.arange(5), np.zeros((5, 3)), np.ones((5, 3)), None, "time did not advance"),
    ],
)
def test_bad_batches_raise_value_error_and_change_nothing(excerpt, t_ns, gyr, acc, mag, message):
    f = liefuse.AttitudeFilter()
    f.update_batch(excerpt["t_ns"][:100], excerpt["gyr"][:100], excerpt["acc"][:100], excerpt["mag"][:100])
    if t_ns is None:
        t_ns = excerpt["t_ns"][100] + np.arange(5, dtype=np.int64) * 3_500_000
    before = (f.quat.copy(), f.gyro_bias.copy(), f.covariance.copy(), f.t_ns)
    with pytest.raises(ValueError, match=message):
        f.update_batch(np.asarray(t_ns, dtype=np.int64), gyr, acc, mag)
    np.testing.assert_array_equal(f.quat, before[0])
    np.testing.assert_array_equal(f.gyro_bias, before[1])
    np.testing.assert_array_equal(f.covariance, before[2])
    assert f.t_ns == before[3]


def test_bad_single_samples_raise_value_error():
    f = liefuse.AttitudeFilter()
    with pytest.raises(ValueError, match="shape"):
        f.update(0, [0, 0], [0, 0, 9.81])
    with pytest.raises(ValueError, match="not finite"):
        f.update(0, [0, 0, math.nan], [0, 0, 9.81])
    with pytest.raises(ValueError, match="zero norm"):
        f.update(0, [0, 0, 0], [0, 0, 0])
    assert not f.initialized
    f.update(0, [0, 0, 0], [0, 0, 9.81])
    with pytest.raises(ValueError, match="time did not advance"):
        f.update(0, [0, 0, 0], [0, 0, 9.81])
    with pytest.raises(ValueError, match="max_dt_s"):
        f.update(2_000_000_000, [0, 0, 0], [0, 0, 9.81])
    assert f.t_ns == 0


def test_options_mirror_the_rust_config():
    defaults = liefuse.AttitudeFilter.default_options()
    assert defaults["acc_norm_gate"] == pytest.approx(0.2) and defaults["mean_iterations"] == 3
    f = liefuse.AttitudeFilter(gyro_noise_density=1e-3, acc_norm_gate=None)
    assert f.options["gyro_noise_density"] == 1e-3 and f.options["acc_norm_gate"] is None
    with pytest.raises(TypeError, match="unexpected option"):
        liefuse.AttitudeFilter(no_such_option=1.0)
    with pytest.raises(ValueError, match="gyro_noise_density"):
        liefuse.AttitudeFilter(gyro_noise_density=-1.0)


def _stub_keys(name):
    """The keys of a TypedDict in the hand-written stubs."""
    tree = ast.parse((REPO / "python" / "liefuse" / "_liefuse.pyi").read_text())
    for node in tree.body:
        if isinstance(node, ast.ClassDef) and node.name == name:
            return {n.target.id for n in node.body if isinstance(n, ast.AnnAssign)}
    raise AssertionError(f"no class {name} in the stubs")


def test_the_stubs_list_exactly_the_config_fields():
    # default_options() is the serde form of AttitudeConfig, so these are the Rust fields; the stubs cannot drift.
    defaults = liefuse.AttitudeFilter.default_options()
    assert _stub_keys("Options") == set(defaults.keys())
    assert _stub_keys("RestDetection") == set(defaults["rest_detection"].keys())
    assert _stub_keys("FaultDetection") == set(defaults["faults"].keys())
    assert _stub_keys("HardIron") == set(liefuse.AttitudeFilter(hard_iron={}).options["hard_iron"].keys())
    f = liefuse.AttitudeFilter()
    f.update(0, [0, 0, 0], [0, 0, 9.81])
    assert _stub_keys("UpdateReport") == set(f.last_report.keys())


def test_options_round_trip_and_nested_defaults():
    defaults = liefuse.AttitudeFilter.default_options()
    assert liefuse.AttitudeFilter(**defaults).options == defaults
    assert defaults["mag_update"] == "heading"
    f = liefuse.AttitudeFilter(rest_detection={"min_duration_s": 3.0}, mag_update="wahba")
    rest = f.options["rest_detection"]
    assert rest["min_duration_s"] == 3.0
    assert rest["gyro_threshold_rps"] == defaults["rest_detection"]["gyro_threshold_rps"]
    assert f.options["mag_update"] == "wahba"
    assert liefuse.AttitudeFilter(rest_detection=None).options["rest_detection"] is None
    with pytest.raises(ValueError, match="invalid option"):
        liefuse.AttitudeFilter(rest_detection={"no_such_field": 1.0})
    with pytest.raises(ValueError, match="invalid option"):
        liefuse.AttitudeFilter(mag_update="compass")
    with pytest.raises(ValueError, match="invalid option"):
        liefuse.AttitudeFilter(gyro_noise_density="small")
    with pytest.raises(ValueError, match="rest_detection.min_duration_s"):
        liefuse.AttitudeFilter(rest_detection={"min_duration_s": -1.0})


def test_hard_iron_options_and_the_unexplained_use(excerpt):
    assert liefuse.AttitudeFilter.default_options()["hard_iron"] is None
    f = liefuse.AttitudeFilter(hard_iron={"nis_gate": 25.0})
    assert f.options["hard_iron"]["nis_gate"] == 25.0
    assert "rejected_unexplained" in liefuse._liefuse.vector_use_names()
    with pytest.raises(ValueError, match="hard_iron.noise"):
        liefuse.AttitudeFilter(hard_iron={"noise": 0.0})
    # A body-fixed offset of twice the field's norm added to the excerpt's magnetometer: with the estimator the
    # orientation stays finite and unit, and the estimator's state is in the pickled state.
    offset = 2.0 * np.linalg.norm(excerpt["mag"][0]) * np.array([0.6, -0.3, 0.74]) / np.linalg.norm([0.6, -0.3, 0.74])
    q = f.update_batch(excerpt["t_ns"], excerpt["gyr"], excerpt["acc"], excerpt["mag"] + offset)
    assert np.all(np.isfinite(q)) and np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert f.__getstate__()["state"]["aux"]["hard_iron"] is not None


def test_offline_smoothing_leaves_the_filter_where_the_causal_filter_ends(excerpt):
    n = 4000
    args = (excerpt["t_ns"][:n], excerpt["gyr"][:n], excerpt["acc"][:n], excerpt["mag"][:n])
    causal = liefuse.AttitudeFilter()
    q_causal = causal.update_batch(*args)
    offline = liefuse.AttitudeFilter()
    q_offline = offline.update_batch(*args, offline=True)
    assert q_offline.shape == (n, 4) and np.allclose(np.linalg.norm(q_offline, axis=1), 1.0)
    # The filter is left as the causal pass leaves it (the smoothing runs on a second pass over the zero-phase
    # low-passed accelerometer, whose estimates differ from the causal ones at the end too).
    np.testing.assert_array_equal(offline.quat, causal.quat)
    np.testing.assert_array_equal(offline.covariance, causal.covariance)
    # Without the low-pass there is one pass, and the smoothed estimate at the end is the filter's.
    one_pass = liefuse.AttitudeFilter(acc_lowpass_time_s=None)
    q_one = one_pass.update_batch(*args, offline=True)
    q_one_causal = liefuse.AttitudeFilter(acc_lowpass_time_s=None).update_batch(*args)
    assert abs(abs(float(q_one[-1] @ q_one_causal[-1])) - 1.0) < 1e-12
    # Earlier estimates differ: they use later samples.
    assert np.max(np.abs(q_offline[: n // 2] - q_causal[: n // 2])) > 1e-4
    with pytest.raises(ValueError, match="sample 1"):
        liefuse.AttitudeFilter().update_batch(np.array([0, 2_000_000_000]), np.zeros((2, 3)), np.tile([0, 0, 9.81], (2, 1)), offline=True)


def test_two_threads_give_the_sequential_results(excerpt):
    # Two filters in two threads give the same results as sequentially (the call is re-entrant).
    t, g, a, m = excerpt["t_ns"], excerpt["gyr"], excerpt["acc"], excerpt["mag"]
    expected = liefuse.AttitudeFilter().update_batch(t, g, a, m)
    results = {}

    def work(key):
        results[key] = liefuse.AttitudeFilter().update_batch(t, g, a, m)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert len(results) == 2
    for r in results.values():
        np.testing.assert_array_equal(r, expected)


def test_update_batch_releases_the_gil(excerpt):
    # A Python thread counts (and notes the time of each count) while a long batch runs on this thread. Python
    # code runs only under the GIL: if the batch held it, no count could happen while it runs, except in the few
    # switch intervals (5 ms) around its entry and exit. So counts in the middle half of the batch prove the GIL
    # was released.
    reps = 30
    t, g, a, m = excerpt["t_ns"], excerpt["gyr"], excerpt["acc"], excerpt["mag"]
    period = t[-1] - t[0] + 3_500_000
    t_long = np.concatenate([t + r * period for r in range(reps)])
    g_long, a_long, m_long = np.tile(g, (reps, 1)), np.tile(a, (reps, 1)), np.tile(m, (reps, 1))
    stamps = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            stamps.append(time.perf_counter())

    counter = threading.Thread(target=count)
    counter.start()
    try:
        start = time.perf_counter()
        liefuse.AttitudeFilter().update_batch(t_long, g_long, a_long, m_long)
        end = time.perf_counter()
    finally:
        stop.set()
        counter.join()
    span = end - start
    assert span > 0.05, f"the batch took {span * 1e3:.1f} ms, too short to tell"
    middle = [s for s in stamps if start + 0.25 * span < s < end - 0.25 * span]
    assert len(middle) > 0, f"no count during the middle of a {span * 1e3:.0f} ms batch: the GIL was held"


def test_a_pickled_filter_continues_exactly(excerpt):
    # Shipped mid-stream (pickle, as multiprocessing and Dask do; and copy.deepcopy), the filter continues on the
    # rest of the samples exactly as the original: the same orientations, bit for bit, and the same report.
    t, g, a, m = excerpt["t_ns"], excerpt["gyr"], excerpt["acc"], excerpt["mag"]
    half = len(t) // 2
    original = liefuse.AttitudeFilter()  # the default gathers samples between updates: that is state too
    original.update_batch(t[:half], g[:half], a[:half], m[:half])
    shipped = pickle.loads(pickle.dumps(original))
    copied = copy.deepcopy(original)
    assert shipped.options == original.options and shipped.t_ns == original.t_ns
    rest = original.update_batch(t[half:], g[half:], a[half:], m[half:])
    for other in (shipped, copied):
        assert np.array_equal(other.update_batch(t[half:], g[half:], a[half:], m[half:]), rest)
        assert np.array_equal(other.covariance, original.covariance)
        assert other.last_report["nis"] == original.last_report["nis"]
    # An uninitialised filter round-trips too, and a damaged state is refused.
    fresh = pickle.loads(pickle.dumps(liefuse.AttitudeFilter()))
    assert not fresh.initialized
    state = original.__getstate__()
    covariance = state["state"]["covariance"]
    state["state"]["covariance"] = [float("nan")] * len(covariance)
    with pytest.raises(ValueError):
        liefuse.AttitudeFilter().__setstate__(state)
