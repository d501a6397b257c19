#!/usr/bin/env python3
"""liefuse's AX = YB calibration against OpenCV's calibrateRobotWorldHandEye, side by side in one process.

The simulation of Kang 2018 Sec. 3.5.1, with a fixed seed: for each trial, true R_X and R_Y uniform on SO(3),
||p_X|| = 0.1, ||p_Y|| = 1 (random directions); N drawn uniformly in [12, 40]; A_i with uniform rotations and
translations on a sphere whose radius is drawn per trial in [0.5, 2] (the thesis does not give the radii);
B_i = Y^-1 A_i X; then the noise of level gamma: R <- R Exp(v) with v ~ N(0, (gamma pi)^2 I) on every A_i and B_i,
and p <- p + p * w (element-wise) with w ~ N(0, gamma^2 I) on every A_i and B_i (the thesis prints p_A in the B
update, erratum 8 of the digest; we use p_B). The cost weight is zeta = 1, as in the thesis.

Methods, on the same pairs:
  - liefuse global: ``liefuse.calib.solve_axyb(A, B, method="global")`` (stochastic global search, Bayesian stop,
    translation weight re-estimated from the residuals: the default);
  - liefuse local: ``method="local"`` (Park-Martin guess, then the local geometric descent; weight re-estimated);
  - liefuse thesis: the global search with the thesis's fixed zeta = 1 (``estimate_translation_weight=False``);
  - OpenCV Shah and OpenCV Li: ``cv2.calibrateRobotWorldHandEye`` with ``CALIB_ROBOT_WORLD_HAND_EYE_SHAH`` / ``_LI``
    (OpenCV solves A X = Z B with A = cam_from_world, X = world_from_base, Z = cam_from_gripper,
    B = gripper_from_base, which is our A, X, Y, B).
Errors: geodesic angle (degrees) between the estimated and true rotations of X and of Y, and the norm of the
translation error of X and of Y (metres); medians over the trials of each noise level. Time per solve is the
median wall time of one call (single thread), for all N and separately for N = 40 at gamma = 0.1 (the thesis's
Fig. 3.7(b) setting).

Usage: python3 python/benchmarks/axyb.py [--trials 200] [--seed 2016] [--plot axyb.png] [--json axyb.json]
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import platform
import statistics
import time

import cv2
import numpy as np

import liefuse

GAMMAS = [0.0, 0.01, 0.025, 0.05, 0.1, 0.15, 0.2]


def hat(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def so3_exp(v: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(v)
    k = hat(v)
    if theta < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + math.sin(theta) / theta * k + (1 - math.cos(theta)) / theta**2 * (k @ k)


def uniform_rotation(rng: np.random.Generator) -> np.ndarray:
    """Kang 2018 Algorithm 2 with the reflection fixed: R = -(I - 2 x x^T) Rx(theta)."""
    theta = rng.uniform(0, 2 * math.pi)
    z = rng.uniform(-1, 1)
    az = rng.uniform(0, 2 * math.pi)
    r = math.sqrt(max(0.0, 1 - z * z))
    v = np.array([r * math.cos(az), r * math.sin(az), z])
    d = np.array([1.0, 0.0, 0.0]) - v
    x = d / np.linalg.norm(d)
    c, s = math.cos(theta), math.sin(theta)
    rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return -(np.eye(3) - 2 * np.outer(x, x)) @ rx


def pose(r: np.ndarray, p: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = p
    return m


def unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def thesis_case(rng: np.random.Generator, n: int, gamma: float):
    X = pose(uniform_rotation(rng), 0.1 * unit(rng))
    Y = pose(uniform_rotation(rng), 1.0 * unit(rng))
    radius = rng.uniform(0.5, 2.0)
    Yinv = np.linalg.inv(Y)
    A = np.empty((n, 4, 4))
    B = np.empty((n, 4, 4))
    for i in range(n):
        a = pose(uniform_rotation(rng), radius * unit(rng))
        b = Yinv @ a @ X
        for out, m in ((A, a), (B, b)):
            r = m[:3, :3] @ so3_exp(rng.standard_normal(3) * gamma * math.pi)
            p = m[:3, 3] + m[:3, 3] * rng.standard_normal(3) * gamma
            out[i] = pose(r, p)
    return A, B, X, Y


def rotation_error_deg(r_est: np.ndarray, r_true: np.ndarray) -> float:
    c = (np.trace(r_est.T @ r_true) - 1) / 2
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def opencv(A: np.ndarray, B: np.ndarray, method: int):
    R_w2c = [a[:3, :3] for a in A]
    t_w2c = [a[:3, 3].reshape(3, 1) for a in A]
    R_b2g = [b[:3, :3] for b in B]
    t_b2g = [b[:3, 3].reshape(3, 1) for b in B]
    R_b2w, t_b2w, R_g2c, t_g2c = cv2.calibrateRobotWorldHandEye(R_w2c, t_w2c, R_b2g, t_b2g, method=method)
    return pose(R_b2w, t_b2w.ravel()), pose(R_g2c, t_g2c.ravel())


METHODS = {
    "liefuse global": lambda A, B: liefuse.calib.solve_axyb(A, B, method="global"),
    "liefuse local": lambda A, B: liefuse.calib.solve_axyb(A, B, method="local")[:2],
    "liefuse thesis": lambda A, B: liefuse.calib.solve_axyb(A, B, method="global", estimate_translation_weight=False),
    "OpenCV Shah": lambda A, B: opencv(A, B, cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH),
    "OpenCV Li": lambda A, B: opencv(A, B, cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI),
}


def cost(A, B, X, Y) -> float:
    total = 0.0
    for a, b in zip(A, B):
        d = a @ X - Y @ b
        total += np.sum(d[:3, :3] ** 2) + np.sum(d[:3, 3] ** 2)
    return 0.5 * total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200, help="trials (trajectory + noise draw) per noise level")
    ap.add_argument("--seed", type=int, default=2016)
    ap.add_argument("--plot", type=pathlib.Path, default=pathlib.Path("axyb.png"))
    ap.add_argument("--json", type=pathlib.Path, default=None)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    rng_boot = np.random.default_rng(args.seed + 1)

    rows = []
    times = {m: [] for m in METHODS}
    improved = {}
    for gamma in GAMMAS:
        errs = {m: {"rx": [], "ry": [], "tx": [], "ty": [], "rot": [], "trans": [], "cost": []} for m in METHODS}
        n_improved = {"liefuse global": 0, "liefuse thesis": 0}
        for _ in range(args.trials):
            n = int(rng.integers(12, 41))
            A, B, X, Y = thesis_case(rng, n, gamma)
            for name, solve in METHODS.items():
                t0 = time.perf_counter()
                out = solve(A, B)
                times[name].append(time.perf_counter() - t0)
                Xe, Ye = out[0], out[1]
                if name in n_improved:
                    n_improved[name] += out[2].improved_on_initial_guess
                e = errs[name]
                e["rx"].append(rotation_error_deg(Xe[:3, :3], X[:3, :3]))
                e["ry"].append(rotation_error_deg(Ye[:3, :3], Y[:3, :3]))
                e["tx"].append(float(np.linalg.norm(Xe[:3, 3] - X[:3, 3])))
                e["ty"].append(float(np.linalg.norm(Ye[:3, 3] - Y[:3, 3])))
                e["rot"].append(0.5 * (e["rx"][-1] + e["ry"][-1]))
                e["trans"].append(0.5 * (e["tx"][-1] + e["ty"][-1]))
                e["cost"].append(cost(A, B, Xe, Ye))
        improved[gamma] = {m: k / args.trials for m, k in n_improved.items()}
        row = {"gamma": gamma}
        for name, e in errs.items():
            row[name] = {k: statistics.median(v) for k, v in e.items()}
            row[name]["mean_rx"] = statistics.fmean(e["rx"])
            row[name]["mean_ry"] = statistics.fmean(e["ry"])
        # Paired comparison on R_X alone, where every method is near the information limit of the rotation pairs:
        # the median over trials of (ours - better OpenCV of the trial's two), with a bootstrap 95% interval.
        ours = np.array(errs["liefuse global"]["rx"])
        cv_best = np.minimum(np.array(errs["OpenCV Shah"]["rx"]), np.array(errs["OpenCV Li"]["rx"]))
        li = np.array(errs["OpenCV Li"]["rx"])
        d = ours - li
        boot = np.median(d[rng_boot.integers(0, len(d), (2000, len(d)))], axis=1)
        row["rx_paired_vs_li"] = {"median": float(np.median(d)), "ci95": [float(np.percentile(boot, 2.5)),
                                  float(np.percentile(boot, 97.5))], "ours_below_best_opencv": float(np.mean(ours <= cv_best))}
        rows.append(row)

    # Time per solve for N = 40 at gamma = 0.1 (thesis Fig. 3.7(b)).
    t40 = {m: [] for m in METHODS}
    for _ in range(50):
        A, B, _, _ = thesis_case(rng, 40, 0.1)
        for name, solve in METHODS.items():
            t0 = time.perf_counter()
            solve(A, B)
            t40[name].append(time.perf_counter() - t0)

    print(f"# AX = YB, Kang 2018 Sec. 3.5.1 simulation: {args.trials} trials per noise level, seed {args.seed}")
    print(f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, OpenCV {cv2.__version__},"
          f" liefuse {liefuse.__version__}")
    def table(title, keys):
        """One line per noise level, a column per method: one median, or two (X / Y)."""
        print("\n" + title)
        print("gamma  " + "".join(f"{m:>16}" if len(keys) == 1 else f"{m:>23} " for m in METHODS))
        for row in rows:
            cells = (f"{row[m][keys[0]]:>16.4g}" if len(keys) == 1
                     else f"{row[m][keys[0]]:>11.4g} /{row[m][keys[1]]:>10.4g}" for m in METHODS)
            print(f"{row['gamma']:<6} " + "".join(cells))

    table("Median over trials of the rotation error, degrees (mean of the X and Y geodesic errors of a solve):",
          ["rot"])
    table("Median over trials of the translation error, metres (mean of the X and Y errors of a solve):", ["trans"])
    table("Median rotation error, degrees (X / Y):", ["rx", "ry"])
    table("Median translation error, metres (X / Y):", ["tx", "ty"])
    print("\nR_X alone, liefuse global - OpenCV Li, paired per trial: median difference (deg) [bootstrap 95%],"
          " and the fraction of trials where ours is at or below the better OpenCV method:")
    for row in rows:
        p = row["rx_paired_vs_li"]
        print(f"  gamma {row['gamma']:<6} {p['median']:+.4f} [{p['ci95'][0]:+.4f}, {p['ci95'][1]:+.4f}]"
              f"  {p['ours_below_best_opencv']:.3f}")
    print("\nMedian cost 1/2 sum ||A X - Y B||^2 at each method's answer:")
    for row in rows:
        print(f"{row['gamma']:<6} " + "".join(f"{row[m]['cost']:>24.6g}" for m in METHODS))
    print("\nFraction of trials where the global search found a lower minimum than the local descent from the guess:")
    for m in ("liefuse global", "liefuse thesis"):
        print(f"  {m}: " + ", ".join(f"gamma {g}: {f[m]:.3f}" for g, f in improved.items()))
    print("\nTime per solve, median, ms (all N | N = 40 at gamma = 0.1):")
    for m in METHODS:
        print(f"  {m:<16} {1e3 * statistics.median(times[m]):8.3f} | {1e3 * statistics.median(t40[m]):8.3f}")

    # Verdict: liefuse global at or below the better OpenCV method at every level, on the rotation and translation
    # errors of a solve (X and Y together), with a rounding allowance at gamma = 0 where every method is exact;
    # then the same per part, printed for information.
    ok = True
    for row in rows:
        for key in ("rot", "trans"):
            best_cv = min(row["OpenCV Shah"][key], row["OpenCV Li"][key])
            ours = row["liefuse global"][key]
            if ours > best_cv and ours > 1e-9:
                ok = False
                print(f"  liefuse global behind OpenCV at gamma {row['gamma']} on {key}: {ours:.4g} vs {best_cv:.4g}")
    print("\nliefuse global at or below the better OpenCV method at every noise level (rotation, translation):",
          "yes" if ok else "NO")
    for row in rows:
        for key in ("rx", "ry", "tx", "ty"):
            best_cv = min(row["OpenCV Shah"][key], row["OpenCV Li"][key])
            ours = row["liefuse global"][key]
            if ours > best_cv and ours > 1e-9:
                print(f"  per part: behind at gamma {row['gamma']} on {key}: {ours:.4g} vs {best_cv:.4g}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(17, 4))
    styles = {"liefuse global": "o-", "liefuse local": "x--", "liefuse thesis": "d:", "OpenCV Shah": "s-", "OpenCV Li": "^-"}
    for ax, (key, label) in zip(axes, [("rx", "R_X error (deg)"), ("ry", "R_Y error (deg)"),
                                       ("tx", "p_X error (m)"), ("ty", "p_Y error (m)")]):
        for m in METHODS:
            ax.plot(GAMMAS[1:], [r[m][key] for r in rows[1:]], styles[m], label=m, markersize=4)
        ax.set_xlabel("noise level gamma")
        ax.set_title("median " + label)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(f"AX = YB, Kang 2018 Sec. 3.5.1 simulation, {args.trials} trials per level (seed {args.seed})")
    fig.tight_layout()
    fig.savefig(args.plot, dpi=110)
    print(f"plot written to {args.plot}")
    if args.json:
        args.json.write_text(json.dumps({
            "trials": args.trials, "seed": args.seed, "rows": rows, "global_improved_fraction": improved,
            "ms_per_solve_median": {m: 1e3 * statistics.median(v) for m, v in times.items()},
            "ms_per_solve_n40_median": {m: 1e3 * statistics.median(v) for m, v in t40.items()},
        }, indent=1))


if __name__ == "__main__":
    main()
