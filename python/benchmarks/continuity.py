#!/usr/bin/env python3
"""Continuity of the attitude filter on BROAD (issue 14): small changes of the magnetometer input must not flip a
decision that moves the estimate by degrees.

For every trial it runs the wheel's default filter (9D) on the recording and on two perturbed copies:
  - **noise**: white noise of 1% of each sample's norm added to the magnetometer (fixed seed);
  - **shift**: the magnetometer one sample late (3.5 ms at 286 Hz).
and reports, per trial, the change of the total RMSE and the largest change of an output sample over the samples
the metric scores (``movement == 1``). With ``--check`` it fails (exit 1) if the noise changes a trial's RMSE by more
than 0.2° or a scored sample by more than 1°. The shift is reported, not checked: a reading 3.5 ms late is off by
``‖ω‖·3.5 ms`` (1.4° at the 7 rad/s of the fast trials), a real change of the input, which VQF (run beside, when
installed) follows as well.

Usage: python3 python/benchmarks/continuity.py [FOLDER] [--check] [--options JSON]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import broad  # noqa: E402

import liefuse  # noqa: E402

MAX_RMSE_CHANGE_DEG = 0.2
MAX_SAMPLE_CHANGE_DEG = 1.0


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(a * b, axis=1)), 0.0, 1.0)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", type=pathlib.Path, default=broad.DEFAULT_FOLDER)
    ap.add_argument("--check", action="store_true", help="fail if the noise criteria do not hold")
    ap.add_argument("--options", type=json.loads, default={}, help="liefuse filter options as JSON")
    args = ap.parse_args()
    try:
        from vqf import VQF
    except ImportError:
        VQF = None
    files = sorted(args.folder.glob("[0-9][0-9]_*.mat"))
    if not files:
        print(f"no BROAD trials (NN_*.mat) in {args.folder}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(14)
    worst = {"noise": [0.0, 0.0], "shift": [0.0, 0.0], "vqf shift": [0.0, 0.0]}
    print(f"{'trial':<34} {'RMSE':>6} {'noise: ΔRMSE':>12} {'max Δ':>6} {'shift: ΔRMSE':>12} {'max Δ':>6} {'VQF shift':>10} {'max Δ':>6}")
    for path in files:
        t = broad.load(path)
        t_ns = np.round(np.arange(len(t["gyr"])) * (1e9 / t["rate"])).astype(np.int64)
        scored = t["movement"] == 1
        norm = np.linalg.norm(t["mag"], axis=1, keepdims=True)
        perturbed = {
            "noise": t["mag"] + rng.normal(size=t["mag"].shape) * (0.01 / np.sqrt(3)) * norm,
            "shift": np.ascontiguousarray(np.vstack([t["mag"][:1], t["mag"][:-1]])),
        }

        def ours(mag):
            return liefuse.AttitudeFilter(**args.options).update_batch(t_ns, t["gyr"], t["acc"], mag)

        q0 = ours(t["mag"])
        e0 = broad.broad_errors(q0, t["quat"], t["movement"])["total"]
        cells = []
        for name, mag in perturbed.items():
            q = ours(mag)
            de = broad.broad_errors(q, t["quat"], t["movement"])["total"] - e0
            dmax = float(angle_deg(q, q0)[scored].max())
            worst[name] = [max(worst[name][0], abs(de)), max(worst[name][1], dmax)]
            cells.append(f"{de:+12.3f} {dmax:6.2f}")
        if VQF is not None:
            v0 = VQF(1.0 / t["rate"]).updateBatch(t["gyr"], t["acc"], t["mag"])["quat9D"]
            v1 = VQF(1.0 / t["rate"]).updateBatch(t["gyr"], t["acc"], perturbed["shift"])["quat9D"]
            de = broad.broad_errors(v1, t["quat"], t["movement"])["total"] - broad.broad_errors(v0, t["quat"], t["movement"])["total"]
            dmax = float(angle_deg(v1, v0)[scored].max())
            worst["vqf shift"] = [max(worst["vqf shift"][0], abs(de)), max(worst["vqf shift"][1], dmax)]
            cells.append(f"{de:+10.3f} {dmax:6.2f}")
        print(f"{path.stem[:34]:<34} {e0:6.2f} " + " ".join(cells))
    print()
    for name, (de, dmax) in worst.items():
        if name != "vqf shift" or VQF is not None:
            print(f"worst over the trials, {name}: RMSE change {de:.3f}°, scored sample change {dmax:.2f}°")
    ok = worst["noise"][0] <= MAX_RMSE_CHANGE_DEG and worst["noise"][1] <= MAX_SAMPLE_CHANGE_DEG
    if args.check:
        print(f"noise criteria (≤ {MAX_RMSE_CHANGE_DEG}° RMSE, ≤ {MAX_SAMPLE_CHANGE_DEG}° per scored sample): {'hold' if ok else 'FAIL'}")
        return 0 if ok else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
