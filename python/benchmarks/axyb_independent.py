#!/usr/bin/env python3
"""liefuse's AX = YB calibration against OpenCV's calibrateRobotWorldHandEye on the independent generator of issue 17.

Per trial: X and Y with uniform rotations and translations of random direction and length (|p_X| uniform in
[0.05, 0.5] m, |p_Y| in [0.5, 2] m); N uniform in [12, 40]; A_i with uniform rotations and translations of random
direction and length in [0.5, 2] m; B_i = Y^-1 A_i X; then on every A_i and B_i the rotation is right-multiplied by
Exp(N(0, sigma^2 I)) and the translation scaled by (1 + N(0, gamma^2)) — per component (default) or by one factor
(``--scalar``). A solve's error is the larger of its X and Y errors (geodesic angle, and translation norm), so the
worse-determined R_X decides; the tables give medians over the trials. All methods run on the same pairs in this
process, one thread; times are the mean wall time of one call (Python call included), for all N and for N = 40.

Usage: python3 python/benchmarks/axyb_independent.py [--trials 1000] [--seed 17] [--scalar]
"""

from __future__ import annotations

import argparse
import math
import pathlib
import platform
import statistics
import sys
import time

import cv2
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from axyb import opencv, pose, rotation_error_deg, so3_exp, uniform_rotation, unit  # noqa: E402

import liefuse  # noqa: E402

LEVELS = [(0.5, 0.002), (1.8, 0.01), (4.5, 0.025), (9.0, 0.05), (18.0, 0.1)]  # (sigma in degrees, gamma)

METHODS = {
    "liefuse global": lambda A, B: liefuse.calib.solve_axyb(A, B, method="global")[:2],
    "liefuse local": lambda A, B: liefuse.calib.solve_axyb(A, B, method="local")[:2],
    "OpenCV Shah": lambda A, B: opencv(A, B, cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH),
    "OpenCV Li": lambda A, B: opencv(A, B, cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI),
}


def case(rng: np.random.Generator, n: int, sigma: float, gamma: float, scalar: bool):
    X = pose(uniform_rotation(rng), rng.uniform(0.05, 0.5) * unit(rng))
    Y = pose(uniform_rotation(rng), rng.uniform(0.5, 2.0) * unit(rng))
    Yinv = np.linalg.inv(Y)
    A = np.empty((n, 4, 4))
    B = np.empty((n, 4, 4))
    for i in range(n):
        a = pose(uniform_rotation(rng), rng.uniform(0.5, 2.0) * unit(rng))
        b = Yinv @ a @ X
        for out, m in ((A, a), (B, b)):
            scale = 1 + (rng.standard_normal() if scalar else rng.standard_normal(3)) * gamma
            out[i] = pose(m[:3, :3] @ so3_exp(rng.standard_normal(3) * sigma), m[:3, 3] * scale)
    return A, B, X, Y


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=17)
    ap.add_argument("--scalar", action="store_true", help="one scale factor per translation, not one per component")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    print(f"# AX = YB, issue 17's independent generator ({'scalar' if args.scalar else 'per-component'} translation"
          f" scaling), {args.trials} trials per level, seed {args.seed}")
    print(f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, OpenCV {cv2.__version__},"
          f" liefuse {liefuse.__version__}")
    print("sigma, gamma | " + " | ".join(f"{m}: rotation / translation / ms" for m in METHODS))
    times40 = {m: [] for m in METHODS}
    ok = True
    for sigma_deg, gamma in LEVELS:
        err = {m: ([], [], []) for m in METHODS}
        for _ in range(args.trials):
            n = int(rng.integers(12, 41))
            A, B, X, Y = case(rng, n, math.radians(sigma_deg), gamma, args.scalar)
            for name, solve in METHODS.items():
                t0 = time.perf_counter()
                Xe, Ye = solve(A, B)
                dt = time.perf_counter() - t0
                err[name][0].append(max(rotation_error_deg(Xe[:3, :3], X[:3, :3]),
                                        rotation_error_deg(Ye[:3, :3], Y[:3, :3])))
                err[name][1].append(max(np.linalg.norm(Xe[:3, 3] - X[:3, 3]), np.linalg.norm(Ye[:3, 3] - Y[:3, 3])))
                err[name][2].append(1e3 * dt)
                if n == 40:
                    times40[name].append(1e3 * dt)
        med = {m: (statistics.median(e[0]), statistics.median(e[1]), statistics.fmean(e[2])) for m, e in err.items()}
        print(f"{sigma_deg}°, {gamma} | " + " | ".join(f"{r:.3f}° / {1e3 * t:.1f} mm / {ms:.2f}" for r, t, ms in med.values()))
        best_cv = (min(med["OpenCV Shah"][0], med["OpenCV Li"][0]), min(med["OpenCV Shah"][1], med["OpenCV Li"][1]))
        ok &= med["liefuse global"][0] <= best_cv[0] and med["liefuse global"][1] <= best_cv[1]
    print("N = 40, mean ms per solve: " + ", ".join(f"{m} {statistics.fmean(t):.3f}" for m, t in times40.items() if t))
    print("liefuse global at or below the better OpenCV method at every level, rotation and translation:", ok)


if __name__ == "__main__":
    main()
