#!/usr/bin/env python3
"""liefuse against VQF and imufusion on BROAD, side by side in one process.

Runs every trial (``NN_*.mat``) of a BROAD folder through:
  - liefuse ``AttitudeFilter.update_batch`` (9D, and 6D without the magnetometer), one parameter set for all trials;
  - VQF 2.1.2 ``VQF.updateBatch`` (causal; 9D and 6D);
  - imufusion 1.3.3 (Fusion AHRS, gain 0.5, rejection on, ENU), sample by sample.
and computes the BROAD metric exactly as ``../shared/data/broad/README.md`` defines it: with ``e = q_est ⊗ q_ref⁻¹``
(both body-to-ENU, w first), total ``2·acos(min(1, |e_w|))``, heading ``2·atan(|e_z / e_w|)``, inclination
``2·acos(min(1, √(e_w² + e_z²)))``; each trial's figure is the RMSE in degrees over the samples with ``movement == 1``
(samples whose optical reference is NaN, i.e. lost by the cameras, are left out). It prints a table per trial, the
means per group (from ``trials.json`` when present), the per-sample times of the batch calls, and saves a PNG plot.

Usage: python3 python/benchmarks/broad.py [FOLDER] [--plot broad.png] [--json results.json]
FOLDER defaults to ../shared/data/broad beside the repository.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import numpy as np
import scipy.io

import liefuse

REPO = pathlib.Path(__file__).resolve().parents[2]
DEFAULT_FOLDER = REPO.parent / "shared" / "data" / "broad"


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (N, 4) w-first quaternions."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=1,
    )


def broad_errors(q_est: np.ndarray, q_ref: np.ndarray, movement: np.ndarray) -> dict[str, float]:
    """RMSE (degrees) of the total, heading and inclination errors over the movement samples."""
    q_est = q_est / np.linalg.norm(q_est, axis=1, keepdims=True)
    q_ref = q_ref / np.linalg.norm(q_ref, axis=1, keepdims=True)
    inv_ref = q_ref * np.array([1.0, -1.0, -1.0, -1.0])
    e = quat_mul(q_est, inv_ref)
    ew, ez = np.abs(e[:, 0]), np.abs(e[:, 3])
    total = 2 * np.arccos(np.clip(ew, None, 1.0))
    heading = 2 * np.arctan2(ez, ew)
    inclination = 2 * np.arccos(np.clip(np.sqrt(ew**2 + ez**2), None, 1.0))
    mask = (movement == 1) & np.all(np.isfinite(q_ref), axis=1) & np.all(np.isfinite(q_est), axis=1)
    rms = lambda x: math.degrees(math.sqrt(float(np.mean(x[mask] ** 2))))  # noqa: E731
    return {"total": rms(total), "heading": rms(heading), "inclination": rms(inclination), "samples": int(mask.sum())}


def load(path: pathlib.Path) -> dict[str, np.ndarray]:
    d = scipy.io.loadmat(path, squeeze_me=True)
    for key in ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "movement", "sampling_rate"):
        if key not in d:
            raise ValueError(f"{path}: not a BROAD trial (no '{key}')")
    return {
        "gyr": np.ascontiguousarray(d["imu_gyr"], dtype=np.float64),
        "acc": np.ascontiguousarray(d["imu_acc"], dtype=np.float64),
        "mag": np.ascontiguousarray(d["imu_mag"], dtype=np.float64),
        "quat": np.asarray(d["opt_quat"], dtype=np.float64),
        "movement": np.asarray(d["movement"]).astype(int),
        "rate": float(d["sampling_rate"]),
    }


OPTIONS: dict = {}


def run_liefuse(t: dict, use_mag: bool) -> tuple[np.ndarray, float]:
    f = liefuse.AttitudeFilter(**OPTIONS)
    # BROAD gives a sample rate, not times: sample k at k/rate s, rounded to the ns clock.
    t_ns = np.round(np.arange(len(t["gyr"])) * (1e9 / t["rate"])).astype(np.int64)
    start = time.perf_counter()
    q = f.update_batch(t_ns, t["gyr"], t["acc"], t["mag"] if use_mag else None)
    return q, time.perf_counter() - start


def run_vqf(t: dict, use_mag: bool) -> tuple[np.ndarray, float]:
    from vqf import VQF

    v = VQF(1.0 / t["rate"])
    start = time.perf_counter()
    out = v.updateBatch(t["gyr"], t["acc"], t["mag"]) if use_mag else v.updateBatch(t["gyr"], t["acc"])
    elapsed = time.perf_counter() - start
    return out["quat9D" if use_mag else "quat6D"], elapsed


def run_imufusion(t: dict) -> np.ndarray:
    import imufusion

    settings = imufusion.AhrsSettings()
    settings.convention = imufusion.CONVENTION_ENU
    settings.gain = 0.5
    settings.gyroscope_range = 2000.0  # deg/s
    settings.acceleration_rejection = 10.0  # degrees
    settings.magnetic_rejection = 10.0  # degrees
    settings.rejection_timeout = 5.0 * t["rate"]  # samples
    settings.sample_rate = t["rate"]
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(settings)
    ahrs.set_sample_period(1.0 / t["rate"])
    gyr_dps = np.degrees(t["gyr"])
    acc_g = t["acc"] / 9.81
    out = np.empty((len(gyr_dps), 4))
    for k in range(len(gyr_dps)):
        ahrs.update(gyr_dps[k], acc_g[k], t["mag"][k])
        out[k] = ahrs.get_quaternion()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", type=pathlib.Path, default=DEFAULT_FOLDER)
    ap.add_argument("--plot", type=pathlib.Path, default=pathlib.Path("broad.png"))
    ap.add_argument("--json", type=pathlib.Path, default=None)
    ap.add_argument("--no-imufusion", action="store_true", help="skip imufusion (its Python loop is slow)")
    ap.add_argument("--options", type=json.loads, default={}, help="liefuse filter options as JSON (experiments)")
    args = ap.parse_args()
    OPTIONS.update(args.options)

    files = sorted(args.folder.glob("[0-9][0-9]_*.mat"))
    if not files:
        print(f"no BROAD trials (NN_*.mat) in {args.folder}", file=sys.stderr)
        return 2
    groups_of: dict[str, list[str]] = {}
    trials_json = args.folder / "trials.json"
    if trials_json.exists():
        groups_of = {k: v["groups"] for k, v in json.loads(trials_json.read_text())["trials"].items()}

    rows = []
    time_lf = time_vqf = 0.0
    n_samples = 0
    header = f"{'trial':<42} {'lf 9D':>7} {'head':>6} {'incl':>6} {'VQF 9D':>7} {'Fusion':>7} {'lf 6D inc':>9} {'VQF 6D inc':>10}"
    print(header)
    for path in files:
        t = load(path)
        q_lf9, dt_lf = run_liefuse(t, True)
        q_vqf9, dt_vqf = run_vqf(t, True)
        q_lf6, _ = run_liefuse(t, False)
        q_vqf6, _ = run_vqf(t, False)
        time_lf += dt_lf
        time_vqf += dt_vqf
        n_samples += len(t["gyr"])
        row = {
            "trial": path.stem,
            "groups": groups_of.get(path.stem, []),
            "liefuse_9d": broad_errors(q_lf9, t["quat"], t["movement"]),
            "vqf_9d": broad_errors(q_vqf9, t["quat"], t["movement"]),
            "liefuse_6d": broad_errors(q_lf6, t["quat"], t["movement"]),
            "vqf_6d": broad_errors(q_vqf6, t["quat"], t["movement"]),
        }
        if not args.no_imufusion:
            row["imufusion_9d"] = broad_errors(run_imufusion(t), t["quat"], t["movement"])
        rows.append(row)
        fusion = row.get("imufusion_9d", {}).get("total", float("nan"))
        print(
            f"{path.stem:<42} {row['liefuse_9d']['total']:7.2f} {row['liefuse_9d']['heading']:6.2f} "
            f"{row['liefuse_9d']['inclination']:6.2f} {row['vqf_9d']['total']:7.2f} {fusion:7.2f} "
            f"{row['liefuse_6d']['inclination']:9.2f} {row['vqf_6d']['inclination']:10.2f}"
        )

    def mean(key: str, metric: str, subset: list[dict]) -> float:
        vals = [r[key][metric] for r in subset if key in r]
        return float(np.mean(vals)) if vals else float("nan")

    print()
    print(f"{'group (trials)':<42} {'lf 9D':>7} {'VQF 9D':>7} {'Fusion':>7} {'lf 6D inc':>9} {'VQF 6D inc':>10}")
    group_names = ["all"] + sorted({g for r in rows for g in r["groups"] if g != "all_trials"})
    summary = {}
    for g in group_names:
        subset = rows if g == "all" else [r for r in rows if g in r["groups"]]
        s = {
            "trials": len(subset),
            "liefuse_9d_total": mean("liefuse_9d", "total", subset),
            "vqf_9d_total": mean("vqf_9d", "total", subset),
            "imufusion_9d_total": mean("imufusion_9d", "total", subset),
            "liefuse_6d_inclination": mean("liefuse_6d", "inclination", subset),
            "vqf_6d_inclination": mean("vqf_6d", "inclination", subset),
        }
        summary[g] = s
        print(
            f"{g + f' ({len(subset)})':<42} {s['liefuse_9d_total']:7.2f} {s['vqf_9d_total']:7.2f} "
            f"{s['imufusion_9d_total']:7.2f} {s['liefuse_6d_inclination']:9.2f} {s['vqf_6d_inclination']:10.2f}"
        )
    us_lf = 1e6 * time_lf / n_samples
    us_vqf = 1e6 * time_vqf / n_samples
    print()
    print(f"per-sample time of the 9D batch call: liefuse update_batch {us_lf:.3f} µs, VQF updateBatch {us_vqf:.3f} µs "
          f"({us_lf / us_vqf:.2f}×), over {n_samples} samples")

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(12, 5))
        x = np.arange(len(rows))
        series = [("liefuse 9D", "liefuse_9d"), ("VQF 9D", "vqf_9d")]
        if not args.no_imufusion:
            series.append(("imufusion 9D", "imufusion_9d"))
        width = 0.8 / len(series)
        for i, (label, key) in enumerate(series):
            ax.bar(x + (i - (len(series) - 1) / 2) * width, [r[key]["total"] for r in rows], width, label=label)
        ax.set_xticks(x, [r["trial"][:2] for r in rows])
        ax.set_xlabel("BROAD trial")
        ax.set_ylabel("total RMSE (°)")
        ax.set_ylim(0, max(10.0, 1.1 * max(r["liefuse_9d"]["total"] for r in rows)))
        ax.set_title(
            f"BROAD, one parameter set: mean total RMSE liefuse {summary['all']['liefuse_9d_total']:.2f}°, "
            f"VQF {summary['all']['vqf_9d_total']:.2f}°"
        )
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print(f"plot: {args.plot}")
    except ImportError:
        print("matplotlib missing: no plot")
    if args.json:
        args.json.write_text(json.dumps({"trials": rows, "summary": summary, "us_per_sample": {"liefuse": us_lf, "vqf": us_vqf}}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
