#!/usr/bin/env python3
"""A clipped gyro, liefuse beside VQF, on synthetic data with known truth (issue 18).

The body rests 2 s, then spins for SPIN seconds at 10 rad/s about one body axis (with a 1 rad/s wobble about a second
axis) and moves slowly for 8 s more; a gyro of range 7.36 rad/s (a common MEMS full scale, the one of the issue's real
recording) reads the spin axis pinned at the limit. Accelerometer and magnetometer are clean but noisy (no
linear acceleration: the sensor sits on the spin axis). Two spins: about the body z axis held vertical (gravity
cannot see the missing rate, only the field can) and about the body x axis held horizontal (gravity sees it).

Filters, in the same process on the same arrays, 200 Hz, 9D:
  - liefuse defaults (clipping found as pinned readings),
  - liefuse with the range given (``faults={"gyro_range_rps": 7.36}``),
  - liefuse without fault handling (``faults=None``),
  - VQF 2.1.2 (``updateBatch``, defaults).
Figures: total orientation error, degrees: RMS during the clipping, at its end, worst 2–8 s after it; and the same
filters on the unclipped readings.

Usage: python3 python/benchmarks/clipping.py [--spin 7] [--seed 1]
"""
from __future__ import annotations

import argparse

import numpy as np
from vqf import VQF

import liefuse

RATE = 200.0
RANGE = 7.36


def quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def exp(v):
    a = np.linalg.norm(v)
    if a < 1e-12:
        return np.array([1.0, *(0.5 * v)])
    return np.array([np.cos(a / 2), *(np.sin(a / 2) * v / a)])


def rotate_inv(q, v):
    """R(q)ᵀ·v."""
    w, x, y, z = q
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return r.T @ v


def simulate(spin_axis: int, wobble_axis: int, start: np.ndarray, spin_s: float, seed: int):
    rng = np.random.default_rng(seed)
    n = int((2 + spin_s + 8) * RATE)
    q = start.copy()
    truth, gyr, acc, mag = [], [], [], []
    bias = np.array([0.01, -0.008, 0.005])
    m_world = np.array([0.0, 20.0, -40.0])
    for k in range(n):
        t = k / RATE
        w = np.zeros(3)
        if 2.0 <= t < 2.0 + spin_s:
            w[spin_axis] = 10.0
            w[wobble_axis] = np.sin(3 * t)
        else:
            w[:] = [0.2 * np.sin(0.7 * t), 0.1 * np.cos(0.5 * t), 0.1 * np.sin(0.3 * t)]
        if k:
            q = quat_mul(q, exp(w / RATE))
            q /= np.linalg.norm(q)
        truth.append(q)
        gyr.append(w + bias + rng.normal(0, 0.003, 3))
        acc.append(rotate_inv(q, np.array([0, 0, 9.81])) + rng.normal(0, 0.02, 3))
        mag.append(rotate_inv(q, m_world) + rng.normal(0, 0.3, 3))
    return np.array(truth), np.array(gyr), np.array(acc), np.array(mag)


def error_deg(est, truth):
    # e = est ⊗ truth⁻¹, total angle 2·acos|e_w|.
    w = np.abs(np.sum(est * truth, axis=1))
    return np.degrees(2 * np.arccos(np.clip(w, 0, 1)))


def run_all(gyr, acc, mag):
    t_ns = (np.arange(len(gyr)) * (1e9 / RATE)).astype(np.int64)
    out = {}
    for name, options in [("liefuse (pinned)", {}), ("liefuse (range given)", {"faults": {"gyro_range_rps": RANGE}}),
                          ("liefuse (no handling)", {"faults": None})]:
        out[name] = liefuse.AttitudeFilter(**options).update_batch(t_ns, gyr, acc, mag)
    v = VQF(1.0 / RATE)
    out["VQF 2.1.2"] = v.updateBatch(np.ascontiguousarray(gyr), np.ascontiguousarray(acc),
                                     np.ascontiguousarray(mag))["quat9D"]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spin", type=float, default=7.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    cases = [("spin about vertical z", 2, 0, np.array([1.0, 0, 0, 0])),
             ("spin about horizontal x", 0, 1, np.array([1.0, 0, 0, 0]))]
    for title, axis, wobble, start in cases:
        truth, gyr, acc, mag = simulate(axis, wobble, start, args.spin, args.seed)
        clipped = np.clip(gyr, -RANGE, RANGE)
        k0, k1 = int(2 * RATE), int((2 + args.spin) * RATE)
        after = slice(k1 + int(2 * RATE), k1 + int(8 * RATE) - 1)
        print(f"\n{title}: {args.spin} s at 10 rad/s, gyro range {RANGE} rad/s "
              f"({np.mean(np.abs(clipped[k0:k1, axis]) >= RANGE) * 100:.0f}% of the spin's samples pinned)")
        print(f"{'filter':<24} {'clipped: RMS during':>20} {'at its end':>11} {'worst 2-8 s after':>18} "
              f"{'unclipped: worst after':>23}")
        res_c, res_u = run_all(clipped, acc, mag), run_all(gyr, acc, mag)
        for name in res_c:
            e, u = error_deg(res_c[name], truth), error_deg(res_u[name], truth)
            rms = np.sqrt(np.nanmean(e[k0:k1] ** 2))
            print(f"{name:<24} {rms:20.2f} {e[k1 - 1]:11.2f} {np.nanmax(e[after]):18.2f} {np.nanmax(u[after]):23.2f}")


if __name__ == "__main__":
    main()
