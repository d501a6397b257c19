#!/usr/bin/env bash
# Makes tests/data/vio_v1_01_excerpt: 6 s of the simulator (seed 1, default settings: EuRoC cam0, ADIS16448 noise,
# 100 features per frame) on the EuRoC V1_01 trajectory from 10 s after its start (in flight). The firmware's
# MSCKF check embeds it, and the test command runs the host estimator on the same files.
set -euo pipefail
cd "$(dirname "$0")/.."
traj=$(mktemp)
python3 - tests/data/trajectories/euroc_mav_V1_01_easy.txt "$traj" <<'PY'
import sys
lines = open(sys.argv[1]).read().splitlines()
poses = [l for l in lines if l.strip() and not l.startswith("#")]
t0 = float(poses[0].split()[0])
keep = [l for l in poses if t0 + 10.0 <= float(l.split()[0]) < t0 + 16.0]
open(sys.argv[2], "w").write("# EuRoC V1_01, 10-16 s (liefuse scripts/make_vio_excerpt.sh)\n" + "\n".join(keep) + "\n")
PY
cargo run -q --release --features mcap --bin liefuse -- sim-vio --trajectory "$traj" --seed 1 --out tests/data/vio_v1_01_excerpt
rm -f "$traj"
