#!/usr/bin/env python3
"""Cut a short excerpt of a BROAD trial into a CSV file that the examples, tests and firmware read.

The excerpt keeps every sample (no resampling) from `--rest-s` seconds before the first movement phase for
`--duration-s` seconds. Columns: t_s, gyr (rad/s), acc (m/s²), mag (µT), the optical reference quaternion
(w, x, y, z, body-to-ENU; NaN where the optical system lost the body) and the movement flag.

Usage: python3 scripts/make_broad_excerpt.py ../shared/data/broad/06_undisturbed_fast_rotation_A.mat \
           tests/data/broad_06_fast_rotation_excerpt.csv --rest-s 10 --duration-s 40

BROAD: D. Laidig, M. Caruso, A. Cereatti, T. Seel, "BROAD - A Benchmark for Robust Inertial Orientation
Estimation", Data 6(7):72, 2021, doi:10.3390/data6070072, licensed CC BY 4.0. The excerpt is a derived work under
the same licence and its header says so.
"""
import argparse
import pathlib

import numpy as np
import scipy.io


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mat", type=pathlib.Path)
    ap.add_argument("out", type=pathlib.Path)
    ap.add_argument("--rest-s", type=float, default=10.0)
    ap.add_argument("--duration-s", type=float, default=40.0)
    args = ap.parse_args()

    d = scipy.io.loadmat(args.mat, squeeze_me=True)
    rate = float(d["sampling_rate"])
    movement = np.asarray(d["movement"]).astype(int)
    first_move = int(np.argmax(movement > 0))
    start = max(0, first_move - int(round(args.rest_s * rate)))
    stop = min(len(movement), start + int(round(args.duration_s * rate)))
    sl = slice(start, stop)
    t = (np.arange(start, stop) - start) / rate
    cols = [t[:, None], d["imu_gyr"][sl], d["imu_acc"][sl], d["imu_mag"][sl], d["opt_quat"][sl], movement[sl, None]]
    table = np.hstack(cols)
    header = (
        f"# Excerpt of BROAD trial {args.mat.stem}, samples {start}..{stop} of the original at {rate:.6f} Hz.\n"
        "# BROAD: D. Laidig, M. Caruso, A. Cereatti, T. Seel, BROAD - A Benchmark for Robust Inertial Orientation\n"
        "# Estimation, Data 6(7):72, 2021, doi:10.3390/data6070072. Licence CC BY 4.0; this excerpt is a derived work\n"
        "# under the same licence, made by scripts/make_broad_excerpt.py (no change but the cut and the time column).\n"
        "t_s,gx,gy,gz,ax,ay,az,mx,my,mz,qw,qx,qy,qz,movement\n"
    )
    with open(args.out, "w") as f:
        f.write(header)
        for row in table:
            f.write(
                f"{row[0]:.6f},"
                + ",".join(f"{x:.7g}" for x in row[1:14])
                + f",{int(row[14])}\n"
            )
    print(f"wrote {args.out}: {stop - start} samples, {movement[sl].mean():.2f} in motion")


if __name__ == "__main__":
    main()
