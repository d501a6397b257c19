"""Sensor calibration: two-frame AX = YB calibration on SE(3) (Kang 2018, Ch. 3).

``A_i X = Y B_i`` for N >= 3 pairs of rigid motions given as (N, 4, 4) homogeneous matrices. In robot-world /
hand-eye calibration ``A_i`` is ``cam_from_world`` (the target seen by the camera) and ``B_i`` is
``gripper_from_base`` (the robot's kinematics, inverted); then ``X = world_from_base`` and ``Y = cam_from_gripper``,
which is the convention of OpenCV's ``calibrateRobotWorldHandEye``.

``camera_imu(folder)`` calibrates a camera against an IMU from a recording over a planar target (the folder format
of ``liefuse calib-cam-imu``: ``imu.csv``, ``corners_cam0.csv``, ``camera_cam0.yaml``, ``imu.yaml``), by Hol 2008's
kinematic relations (5.12) and (5.3) (``method="closed-form"``) refined by default by its Algorithm 6.2 (the
prediction error method through an EKF, ``method="gray-box"``, which needs ``imu.yaml``'s noise densities): a dict
with ``imu_from_cam`` (4, 4) (``p_imu = T p_cam``), the lever arm, the time offset ``t_imu = t_cam + t_d``, their
standard deviations (correlation-robust for the gray box) and 99% intervals, ``closed_form`` (the same for the
closed forms) and ``gray_box`` (the covariances (5.44) and robust, iterations, costs, the IMU noise scale chosen by the
held-out likelihood, and ``validation``: the held-out normalised innovations, their moments and autocorrelation);
``OSError`` for a file that cannot be read, ``ValueError`` for one that is malformed or data that do not determine the
calibration.
"""

from __future__ import annotations

from typing import Any, Tuple

import numpy as np
import numpy.typing as npt

from ._liefuse import AxybResult, axyb_residuals, camera_imu
from ._liefuse import solve_axyb as _solve_axyb

__all__ = ["AxybResult", "camera_imu", "solve_axyb", "residuals", "cross_validate"]


def solve_axyb(
    A: npt.ArrayLike, B: npt.ArrayLike, *, method: str = "global", **options: Any
) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], AxybResult]:
    """Solve ``A_i X = Y B_i`` in the least-squares sense ``min 1/2 sum ||A_i X - Y B_i||^2``.

    Args:
        A, B: (N, 4, 4) rigid motions, N >= 3 (each checked: finite, orthonormal rotation with det +1, last row
            0 0 0 1).
        method: ``"global"`` (stochastic global search on SO(3) x SO(3) with a Bayesian stopping rule, which also
            runs the local descent from the closed-form guess) or ``"local"`` (that local descent only).
        **options: ``translation_weight`` (zeta of the cost, 1 with metres; the first solve's weight),
            ``estimate_translation_weight`` (default True: re-estimate zeta from the residuals and solve again,
            which makes the result independent of the length unit; False is the thesis's fixed zeta), ``seed``, ``batch_size``,
            ``max_samples``, ``expected_minima_slack``, ``unobserved_basin_fraction``, ``same_minimum_rad``,
            ``direction`` ('newton' or 'steepest_descent'), ``max_iterations``, ``newton_polish``,
            ``step_tolerance_rad``, ``min_axis_spread``, ``dual_certificate`` (default True: no random starts when the
            local minimum is certified globally optimal by Lagrangian duality).

    Returns:
        ``(X, Y, result)``: X and Y as (4, 4) arrays and an :class:`AxybResult` (cost, iterations, whether the
        global search certified its minimum, residuals, ...).

    Raises:
        ValueError: too few pairs, mismatched lengths, non-rigid or non-finite matrices, or degenerate motion
            (all relative rotations about one axis), with the reason.
    """
    return _solve_axyb(A, B, method, **options)


def residuals(
    A: npt.ArrayLike, B: npt.ArrayLike, X: npt.ArrayLike, Y: npt.ArrayLike
) -> Tuple[float, float]:
    """Validation errors of X and Y on pairs (Kang 2018 Eqs. (3.6.22)-(3.6.23)).

    Returns ``(mean ||log(R_A R_X (R_Y R_B)^-1)|| in rad, mean ||R_A p_X + p_A - R_Y p_B - p_Y||)``.
    """
    return axyb_residuals(A, B, X, Y)


def cross_validate(
    A: npt.ArrayLike,
    B: npt.ArrayLike,
    n_estimate: int,
    repeats: int,
    *,
    seed: int = 0,
    method: str = "global",
    **options: Any,
) -> npt.NDArray[np.float64]:
    """The two-step validation of Kang 2018 Sec. 3.6: ``repeats`` times (N_e), estimate X and Y on ``n_estimate``
    (N_0) pairs drawn at random and evaluate (3.6.22)-(3.6.23) on the remaining pairs.

    Returns a (repeats, 2) array of (rotation error in rad, translation error); its column means are the figures
    of the thesis's Tables 3.1 and 3.2. Draws whose estimation subset is degenerate are redrawn (up to 10 times).
    """
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    n_total = len(A)
    if len(B) != n_total:
        raise ValueError(f"A and B must hold the same number of poses, got {len(A)} and {len(B)}")
    if not 3 <= n_estimate < n_total:
        raise ValueError(f"need 3 <= n_estimate < N = {n_total}, got {n_estimate}")
    if repeats < 1:
        raise ValueError("repeats must be at least 1")
    rng = np.random.default_rng(seed)
    out = np.empty((repeats, 2))
    for k in range(repeats):
        for attempt in range(10):
            chosen = rng.permutation(n_total)
            est, val = chosen[:n_estimate], chosen[n_estimate:]
            try:
                X, Y, _ = _solve_axyb(A[est], B[est], method, **options)
                break
            except ValueError:
                if attempt == 9:
                    raise
        out[k] = axyb_residuals(A[val], B[val], X, Y)
    return out
