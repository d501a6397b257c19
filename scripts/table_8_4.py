#!/usr/bin/env python3
"""Shelley 2014 Table 8.4 reproduced (issue 15; digest ../shared/specs/shelley-2014-msckf.md §9.3 and test D3).

For every trajectory (default: ../shared/data/trajectories/*.txt) and seed, `liefuse sim-vio --calibration-error
all` draws the true IMU shape and camera model as nominal + N(0, σ₀²) with the table's σ₀; this script also draws
the true time offset and camera position in the IMU frame (the simulator's camera.yaml states them: it rewrites them
as nominal = truth − N(0, σ₀²)) and starts the IMU state with an error drawn from the table's σ₀ for the biases
(`initial_error_seed`). `liefuse vio --calibrate LIST` then runs from the nominal values with σ₀. Per parameter the
table gives, as the thesis does, the dimension with the highest final error: its error and σ (the median over the
runs), beside the fraction of all its entries within 3σ and the largest σ/σ₀.

The readout time of a rolling shutter is drawn as N(0, σ₀²) too (nominal 0, a global shutter) and simulated
(`sim-vio --rolling-shutter`); `--no-rolling-shutter` leaves it out.

Each run is also repeated with the true sensors given (the same seed without the calibration error: the same noise
and landmarks) and with the nominal values fixed, for the RMSE comparison.

Standard library only; the logs stay in WORK (default /tmp/liefuse-table-8-4).
Usage: python3 scripts/table_8_4.py [--seeds N] [--calibrate LIST] [--work DIR] [TRAJ ...]
"""

import argparse
import glob
import json
import math
import os
import random
import re
import statistics
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "target", "release", "liefuse")

# Table 8.4 (thesis): σ₀, final error, final σ; ours in the same units. k has k1, k2 here (no k3).
THESIS = {
    "b_g": ("rad/s", 0.001, 0.3192e-3, 0.3796e-3),
    "b_a": ("m/s²", 0.01, 0.7782e-4, 0.1824e-3),
    "T_g": ("", 0.02, 0.0014, 0.0018),
    "T_s": ("s·rad/m", 0.001, 0.3888e-5, 0.1434e-4),
    "T_a": ("", 0.02, 0.0011, 0.3768e-3),
    "f": ("px", 9.0, 0.4783, 0.2074),
    "o": ("px", 11.0, 0.6335, 0.2887),
    "k": ("", 0.04, 0.0134, 0.0093),
    "t": ("", 0.02, 0.0005, 0.0001),
    "t_r": ("s", 0.01, 0.3663e-4, 0.1041e-3),
    "t_d": ("s", 0.01, 0.9841e-4, 0.4222e-4),
    "B_p_C": ("m", 0.001, 0.0012, 0.8726e-3),
}

INITIAL_STD = {
    "orientation_rad": 0.017,
    "position_m": 0.05,
    "velocity_mps": 0.01,
    "gyro_bias_rps": 0.001,
    "accel_bias_mps2": 0.01,
    "extrinsic_rotation_rad": 0.005,
    "extrinsic_translation_m": 0.001,
    "time_offset_s": 0.01,
    "focal_px": 9.0,
    "principal_point_px": 11.0,
    "radial_distortion": 0.04,
    "tangential_distortion": 0.02,
    "gyro_shape": 0.02,
    "gyro_g_sensitivity": 0.001,
    "accel_shape": 0.02,
    "readout_time_s": 0.01,
}


def sh(*args):
    out = subprocess.run(args, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(args)}: {out.stderr.strip()[-400:]}")
    return out.stdout


def perturb_camera_yaml(path, rng):
    """Rewrites the time offset and the camera position as nominal = truth − N(0, σ₀²); returns the truth."""
    text = open(path).read()
    t_d = float(re.search(r"^time_offset_s:\s*([-0-9.eE+]+)", text, re.M).group(1))
    m = re.search(r"^T_imu_cam:\s*\[([^\]]*)\]", text, re.M)
    t = [float(v) for v in m.group(1).split(",")]
    truth = {"t_d": t_d, "B_p_C": [t[3], t[7], t[11]]}
    t_nominal = t_d - rng.gauss(0.0, THESIS["t_d"][1])
    for i in (3, 7, 11):
        t[i] -= rng.gauss(0.0, THESIS["B_p_C"][1])
    text = re.sub(r"^time_offset_s:\s*[-0-9.eE+]+", f"time_offset_s: {t_nominal!r}", text, flags=re.M)
    text = text.replace(m.group(0), "T_imu_cam: [" + ", ".join(repr(v) for v in t) + "]")
    open(path, "w").write(text)
    return truth


def groups(result, truth_json, truth_extra):
    """(error list, σ list) per Table 8.4 row of one run."""
    c = result["calibration"]
    shape_truth = [v for key in ("gyro_shape", "gyro_g_sensitivity_rad_s_per_m_s2", "accel_shape")
                   for row in truth_json[key] for v in row]
    cam = truth_json["camera"]
    cam_truth = [cam["fx"], cam["fy"], cam["cx"], cam["cy"]] + cam["distortion_k1_k2_p1_p2"]
    imu = result["final_imu"]
    std = imu["std"]
    pose = result["imu_from_cam"]  # row-major 4×4
    p_bc = [pose[3], pose[7], pose[11]]

    def pick(est, tru, sd, idx):
        return [est[i] - tru[i] for i in idx], [sd[i] for i in idx]

    out = {
        "b_g": (imu["bias_error"]["gyro_rps"], std[9:12]),
        "b_a": (imu["bias_error"]["accel_mps2"], std[12:15]),
        "T_g": pick(c["imu_shape"], shape_truth, c["imu_shape_std"], range(0, 9)),
        "T_s": pick(c["imu_shape"], shape_truth, c["imu_shape_std"], range(9, 18)),
        "T_a": pick(c["imu_shape"], shape_truth, c["imu_shape_std"], range(18, 27)),
        "f": pick(c["camera"], cam_truth, c["camera_std"], [0, 1]),
        "o": pick(c["camera"], cam_truth, c["camera_std"], [2, 3]),
        "k": pick(c["camera"], cam_truth, c["camera_std"], [4, 5]),
        "t": pick(c["camera"], cam_truth, c["camera_std"], [6, 7]),
        "t_r": ([c["readout_time_s"] - truth_extra["t_r"]], [c["readout_time_std_s"]]),
        "t_d": ([result["time_offset_s"] - truth_extra["t_d"]], [result["time_offset_std_s"]]),
        "B_p_C": ([p_bc[i] - truth_extra["B_p_C"][i] for i in range(3)], result["imu_from_cam_std"][3:6]),
    }
    return {k: v for k, v in out.items() if all(s is not None for s in v[1])}


def chi2_quantile(p, k):
    """The χ² quantile (Wilson–Hilferty; within 0.1% for k ≥ 30)."""
    z = statistics.NormalDist().inv_cdf(p)
    return k * (1 - 2 / (9 * k) + z * math.sqrt(2 / (9 * k))) ** 3


def nees_band(results):
    """The Monte-Carlo consistency test (Bar-Shalom): at each frame index up to the shortest run, the mean of the
    runs' NEES (3 dof) against the 95% band [χ²₀.₀₂₅(3N)/N, χ²₀.₉₇₅(3N)/N] of N runs; the fraction of frames inside,
    below and above, and the mean. None without per-frame NEES."""
    n = len(results)
    series = [r.get("nees_per_frame") for r in results]
    if n == 0 or any(s is None for s in series):
        return None
    lo, hi = chi2_quantile(0.025, 3 * n) / n, chi2_quantile(0.975, 3 * n) / n
    out = []
    for key in ("position", "orientation"):
        frames = min(len(s[key]) for s in series)
        means = []
        for k in range(frames):
            v = [s[key][k] for s in series]
            if all(x is not None for x in v):
                means.append(statistics.fmean(v))
        if not means:
            continue
        inside = sum(lo <= m <= hi for m in means) / len(means)
        below = sum(m < lo for m in means) / len(means)
        out.append(f"{key} {100 * inside:.0f}% of {len(means)} frames inside [{lo:.2f}, {hi:.2f}] "
                   f"({100 * below:.0f}% below, {100 * (1 - inside - below):.0f}% above), mean {statistics.fmean(means):.2f}")
    return f"{n} runs: " + "; ".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("trajectories", nargs="*")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--calibrate", default="imu,intrinsics,distortion,extrinsic-translation,time-offset,rolling-shutter")
    ap.add_argument("--no-rolling-shutter", action="store_true",
                    help="simulate a global shutter (default: a readout time drawn from N(0, σ₀²) per run, stated in "
                         "the true sensors' camera.yaml; the calibrating and the nominal runs start from 0)")
    ap.add_argument("--work", default="/tmp/liefuse-table-8-4")
    ap.add_argument("--imu-noise", default="0.001,0.008,0.0001,0.0001",
                    help="sim-vio --imu-noise (default Shelley 2014 §8.3's; 'euroc' for the simulator's ADIS16448)")
    ap.add_argument("--first-update-clones", type=int, default=None,
                    help="RunOptions.first_update_clones of the calibrating run (default: the estimator's)")
    ap.add_argument("--no-build", action="store_true")
    args = ap.parse_args()
    trajectories = args.trajectories or sorted(glob.glob(os.path.join(ROOT, "..", "shared", "data", "trajectories", "*.txt")))
    if not args.no_build:
        subprocess.run(["cargo", "build", "--release", "-q", "--features", "mcap", "--bin", "liefuse"], cwd=ROOT, check=True)
    os.makedirs(args.work, exist_ok=True)
    noise = [] if args.imu_noise == "euroc" else ["--imu-noise", args.imu_noise]
    options = os.path.join(args.work, "options.json")
    runs, rmse, failures = [], [], []
    for traj in trajectories:
        name = os.path.splitext(os.path.basename(traj))[0]
        for seed in range(1, args.seeds + 1):
            base = os.path.join(args.work, f"{name}-{seed}")
            d_cal, d_true = base + "-cal", base + "-true"
            try:
                # (Drawn per trajectory and seed: the seed alone would give every trajectory the same three values.)
                draw = random.Random(f"{name}-{seed}-readout")
                t_r = 0.0 if args.no_rolling_shutter else draw.gauss(0.0, THESIS["t_r"][1])
                shutter = [f"--rolling-shutter={t_r!r}"]
                sh(CLI, "sim-vio", "--trajectory", traj, "--seed", str(seed), "--out", d_cal, "--calibration-error", "all",
                   *noise, *shutter)
                sh(CLI, "sim-vio", "--trajectory", traj, "--seed", str(seed), "--out", d_true, *noise, *shutter)
                truth_extra = perturb_camera_yaml(os.path.join(d_cal, "camera.yaml"), random.Random(1000 * seed + 7))
                truth_extra["t_r"] = t_r
                # The true sensors given: the same draws of t_d and p_bc applied to the truth run's camera.yaml
                # would change its truth; it keeps the simulator's (true) values and estimates the same blocks
                # from them.
                json.dump({"initial_std": INITIAL_STD, "initial_error_seed": seed}, open(options, "w"))
                options_cal = os.path.join(args.work, "options_cal.json")
                extra = {} if args.first_update_clones is None else {"first_update_clones": args.first_update_clones}
                json.dump({"initial_std": INITIAL_STD, "initial_error_seed": seed, **extra}, open(options_cal, "w"))
                r_cal = os.path.join(base + "-cal.json")
                # The nominal readout time is 0 (a global shutter), as the thesis starts t_r.
                sh(CLI, "vio", d_cal, "--config", options_cal, "--calibrate", args.calibrate, "--readout-time=0", "--out", r_cal)
                r_true = os.path.join(base + "-true.json")
                sh(CLI, "vio", d_true, "--config", options, "--calibrate", "extrinsic-translation,time-offset", "--out", r_true)
                r_fixed = os.path.join(base + "-fixed.json")
                sh(CLI, "vio", d_cal, "--config", options, "--calibrate", "extrinsic-translation,time-offset", "--readout-time=0",
                   "--out", r_fixed)
            except RuntimeError as e:
                failures.append(f"{name} seed {seed}: {e}")
                continue
            res = json.load(open(r_cal))
            truth = json.load(open(os.path.join(d_cal, "calibration_truth.json")))
            runs.append(groups(res, truth, truth_extra))
            rt, rf = json.load(open(r_true)), json.load(open(r_fixed))
            rmse.append((name, seed, res, rt, rf))
            print(f"{name} seed {seed}: position {res['position_rmse_m']:.4f} m (true sensors {rt['position_rmse_m']:.4f}, "
                  f"nominal fixed {rf['position_rmse_m']:.4f}), orientation {res['orientation_rmse_deg']:.3f}° "
                  f"({rt['orientation_rmse_deg']:.3f}, {rf['orientation_rmse_deg']:.3f}), NEES {res['nees_position']:.2f} / "
                  f"{res['nees_orientation']:.2f}, {res['update_ms_median']:.2f} ms per frame", file=sys.stderr)
    n = len(runs)
    print(f"\n{n} runs ({len(trajectories)} trajectories × {args.seeds} seeds), --calibrate {args.calibrate}, "
          f"IMU noise {args.imu_noise}\n")
    print("| parameter | units | σ₀ | thesis final error | ours (median) | thesis final σ | ours (median) | "
          "entries within 3σ | largest σ/σ₀ |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for key, (units, s0, t_err, t_sd) in THESIS.items():
        rows = [r[key] for r in runs if key in r]
        if not rows:
            print(f"| {key} | {units} | {s0:g} | {t_err:.3g} | not estimated | {t_sd:.3g} | | | |")
            continue
        worst = [max(zip(e, s), key=lambda es: abs(es[0])) for e, s in rows]
        err = statistics.median(abs(w[0]) for w in worst)
        sd = statistics.median(w[1] for w in worst)
        inside = sum(abs(x) < 3 * y for e, s in rows for x, y in zip(e, s))
        total = sum(len(e) for e, _ in rows)
        ratio = max(y / s0 for _, s in rows for y in s)
        print(f"| {key} | {units} | {s0:g} | {t_err:.3g} | {err:.3g} | {t_sd:.3g} | {sd:.3g} | "
              f"{inside}/{total} ({100 * inside / total:.0f}%) | {ratio:.3f} |")
    if rmse:
        mean = lambda f: statistics.fmean(f(x) for x in rmse)
        print(f"\nMean over the runs: position RMSE {mean(lambda x: x[2]['position_rmse_m']):.4f} m calibrated, "
              f"{mean(lambda x: x[3]['position_rmse_m']):.4f} m with the true sensors, "
              f"{mean(lambda x: x[4]['position_rmse_m']):.4f} m with the nominal values fixed; orientation "
              f"{mean(lambda x: x[2]['orientation_rmse_deg']):.3f}° / {mean(lambda x: x[3]['orientation_rmse_deg']):.3f}° / "
              f"{mean(lambda x: x[4]['orientation_rmse_deg']):.3f}°.")
        nees_p = [x[2]["nees_position"] for x in rmse]
        nees_r = [x[2]["nees_orientation"] for x in rmse]
        print(f"NEES (3 dof, mean over frames, then over runs): position {statistics.fmean(nees_p):.2f}, orientation "
              f"{statistics.fmean(nees_r):.2f}; per run position {min(nees_p):.2f}–{max(nees_p):.2f}, orientation "
              f"{min(nees_r):.2f}–{max(nees_r):.2f}.")
        ratio_p = [x[2]["position_rmse_m"] / x[3]["position_rmse_m"] for x in rmse]
        ratio_r = [x[2]["orientation_rmse_deg"] / x[3]["orientation_rmse_deg"] for x in rmse]
        print(f"Per run, calibrated / true sensors: position median {statistics.median(ratio_p):.2f}× "
              f"({sum(r <= 1.2 for r in ratio_p)} of {len(ratio_p)} within 1.2×), orientation median "
              f"{statistics.median(ratio_r):.2f}× ({sum(r <= 1.2 for r in ratio_r)} within 1.2×).")
        for x, rp in zip(rmse, ratio_p):
            if rp > 5:
                print(f"Diverged: {x[0]} seed {x[1]}: {x[2]['position_rmse_m']:.4g} m against {x[3]['position_rmse_m']:.4g} m "
                      f"({x[2]['tracks_used']} tracks used of {x[2]['tracks']}).")
        diverged = {(x[0], x[1]) for x, rp in zip(rmse, ratio_p) if rp > 5}
        for label, pick in (("calibrating", 2), ("true sensors", 3)):
            for scope, runs_in in (("all runs", rmse), ("converged runs", [x for x in rmse if (x[0], x[1]) not in diverged])):
                band = nees_band([x[pick] for x in runs_in])
                if band:
                    print(f"NEES band, {label}, {scope}: {band}")
        ms = [x[2]["update_ms_median"] for x in rmse]
        ms_true = [x[3]["update_ms_median"] for x in rmse]
        print(f"Time per frame (median of the runs' medians): {statistics.median(ms):.2f} ms calibrating, "
              f"{statistics.median(ms_true):.2f} ms with translation and time offset only.")
    for f in failures:
        print(f"failed: {f}")


if __name__ == "__main__":
    main()
