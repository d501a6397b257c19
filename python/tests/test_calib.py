"""pytest tests of liefuse.calib: AX = YB calibration from numpy arrays, its errors, and OpenCV beside it."""

import math

import numpy as np
import pytest

import liefuse
from liefuse import calib


def rotation(rng):
    q = rng.standard_normal(4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def so3_exp(v):
    theta = np.linalg.norm(v)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    if theta < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + math.sin(theta) / theta * k + (1 - math.cos(theta)) / theta**2 * k @ k


def pose(r, p):
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = p
    return m


def simulate(seed, n=20, gamma=0.0):
    """Kang 2018 Sec. 3.5.1: ||p_X|| = 0.1, ||p_Y|| = 1, B_i = Y^-1 A_i X, noise of level gamma."""
    rng = np.random.default_rng(seed)
    unit = lambda: (lambda v: v / np.linalg.norm(v))(rng.standard_normal(3))  # noqa: E731
    X = pose(rotation(rng), 0.1 * unit())
    Y = pose(rotation(rng), unit())
    A = np.empty((n, 4, 4))
    B = np.empty((n, 4, 4))
    for i in range(n):
        a = pose(rotation(rng), 1.2 * unit())
        b = np.linalg.inv(Y) @ a @ X
        for out, m in ((A, a), (B, b)):
            r = m[:3, :3] @ so3_exp(rng.standard_normal(3) * gamma * math.pi)
            out[i] = pose(r, m[:3, 3] * (1 + gamma * rng.standard_normal(3)))
    return A, B, X, Y


def angle_deg(r1, r2):
    return math.degrees(math.acos(min(1.0, max(-1.0, (np.trace(r1.T @ r2) - 1) / 2))))


@pytest.mark.parametrize("method", ["global", "local"])
def test_noise_free_pairs_are_solved_exactly(method):
    A, B, X, Y = simulate(1)
    Xe, Ye, res = calib.solve_axyb(A, B, method=method)
    assert Xe.shape == (4, 4) and Ye.shape == (4, 4) and Xe.dtype == np.float64
    np.testing.assert_allclose(Xe, X, atol=1e-12)
    np.testing.assert_allclose(Ye, Y, atol=1e-12)
    np.testing.assert_array_equal(res.X, Xe)
    np.testing.assert_array_equal(res.Y, Ye)
    assert res.cost < 1e-24 and res.converged and res.method == method
    assert res.mean_rotation_residual_rad < 1e-12 and res.mean_translation_residual < 1e-12
    if method == "global":
        # Exact pairs: the local minimum is certified global by duality, so no random start is drawn; without the
        # certificate the thesis's sampling runs and certifies by its stopping rules.
        assert res.certified and res.dual_certified and res.samples == 0
        _, _, sampled = calib.solve_axyb(A, B, method=method, dual_certificate=False)
        assert sampled.certified and sampled.samples >= 15 and sampled.local_minima >= 1
    else:
        assert not res.certified and not res.dual_certified and res.samples == 0
    assert res.hessian_eigenvalues.shape == (6,) and res.hessian_eigenvalues[0] > 0
    assert "AxybResult(method=" in repr(res)


def test_lists_and_float32_are_accepted():
    A, B, X, _ = simulate(2)
    Xe, _, _ = calib.solve_axyb(A.astype(np.float32), B.astype(np.float32).tolist())
    assert angle_deg(Xe[:3, :3], X[:3, :3]) < 1e-3


def test_bad_input_raises_value_error_with_the_reason():
    A, B, _, _ = simulate(3, n=12)
    with pytest.raises(ValueError, match="shape"):
        calib.solve_axyb(A[:, :3, :], B[:, :3, :])
    with pytest.raises(ValueError, match="at least 3"):
        calib.solve_axyb(A[:2], B[:2])
    with pytest.raises(ValueError, match="A has 12 poses but B has 11"):
        calib.solve_axyb(A, B[:11])
    bad = A.copy()
    bad[4, 0, 0] = np.nan
    with pytest.raises(ValueError, match=r"A\[4\] is not a rigid motion: an entry is not finite"):
        calib.solve_axyb(bad, B)
    bad = B.copy()
    bad[7, :3, :3] *= 1.01
    with pytest.raises(ValueError, match=r"B\[7\] is not a rigid motion: the rotation block is not orthonormal"):
        calib.solve_axyb(A, bad)
    bad = B.copy()
    bad[1, :3, 2] *= -1
    with pytest.raises(ValueError, match="reflection"):
        calib.solve_axyb(A, bad)
    with pytest.raises(ValueError, match="method"):
        calib.solve_axyb(A, B, method="fast")
    with pytest.raises(TypeError, match="unexpected keyword argument 'zeta'"):
        calib.solve_axyb(A, B, zeta=1.0)
    with pytest.raises(ValueError, match="translation_weight"):
        calib.solve_axyb(A, B, translation_weight=-1.0)


def test_motion_about_one_axis_is_rejected():
    rng = np.random.default_rng(4)
    X = pose(rotation(rng), [0.1, 0, 0])
    Y = pose(rotation(rng), [0, 1, 0])
    A = np.stack([pose(so3_exp(np.array([0, 0, rng.uniform(-3, 3)])), rng.standard_normal(3)) for _ in range(20)])
    B = np.stack([np.linalg.inv(Y) @ a @ X for a in A])
    with pytest.raises(ValueError, match="degenerate motion"):
        calib.solve_axyb(A, B)


def test_residuals_and_cross_validation():
    A, B, X, Y = simulate(5, n=28)
    rot, trans = calib.residuals(A, B, X, Y)
    assert rot < 1e-12 and trans < 1e-12
    errors = calib.cross_validate(A, B, 7, 10, seed=1)
    assert errors.shape == (10, 2) and np.all(errors < 1e-9)
    A, B, X, Y = simulate(6, n=28, gamma=0.02)
    errors = calib.cross_validate(A, B, 7, 10, seed=1)
    assert np.all(np.isfinite(errors)) and np.all(errors > 0)
    # Held-out error of the true X and Y is the noise floor; the fitted ones are in its range.
    floor = calib.residuals(A, B, X, Y)
    assert errors[:, 0].mean() < 3 * floor[0]
    with pytest.raises(ValueError, match="n_estimate"):
        calib.cross_validate(A, B, 2, 10)


def test_thesis_cost_is_at_or_below_opencv_on_noisy_pairs():
    # With the thesis's fixed zeta = 1, liefuse minimises 1/2 sum ||A X - Y B||^2 globally; OpenCV's two
    # closed-form methods cannot do better on that cost.
    cv2 = pytest.importorskip("cv2")

    def cost(A, B, X, Y):
        return 0.5 * sum(np.sum((a @ X - Y @ b)[:3, :] ** 2) for a, b in zip(A, B))

    for seed in range(10):
        A, B, _, _ = simulate(100 + seed, n=25, gamma=0.05)
        Xe, Ye, res = calib.solve_axyb(A, B, estimate_translation_weight=False)
        assert res.translation_weight == 1.0
        ours = cost(A, B, Xe, Ye)
        assert abs(ours - res.cost) < 1e-9 * ours
        for method in (cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI):
            r_bw, t_bw, r_gc, t_gc = cv2.calibrateRobotWorldHandEye(
                [a[:3, :3] for a in A], [a[:3, 3:] for a in A], [b[:3, :3] for b in B], [b[:3, 3:] for b in B],
                method=method,
            )
            theirs = cost(A, B, pose(r_bw, t_bw.ravel()), pose(r_gc, t_gc.ravel()))
            assert ours <= theirs * (1 + 1e-12), f"seed {seed}: ours {ours} vs OpenCV {theirs}"


def test_estimated_weight_is_reported_and_seed_reproducible():
    A, B, _, _ = simulate(7, n=30, gamma=0.05)
    X1, Y1, r1 = calib.solve_axyb(A, B, seed=3)
    X2, Y2, r2 = calib.solve_axyb(A, B, seed=3)
    np.testing.assert_array_equal(X1, X2)
    np.testing.assert_array_equal(Y1, Y2)
    assert r1.translation_weight > 1.0 and r1.translation_weight == r2.translation_weight
    assert liefuse.calib is calib
