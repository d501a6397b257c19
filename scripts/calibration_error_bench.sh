#!/usr/bin/env bash
# What a wrong calibration costs the MSCKF when it is not estimated (issue 15), per trajectory of
# ../shared/data/trajectories (or the files given): `liefuse sim-vio` (seed 1) with the sensors as camera.yaml states
# them, and with `--calibration-error imu|camera|all` (Shelley 2014 Table 8.4: truth = nominal + N(0, σ₀²) from the
# same seed, the other noise streams unchanged), then `liefuse vio` started from the truth with the nominal values
# fixed. Prints one Markdown row per trajectory; the logs stay in $WORK. Usage: bash scripts/calibration_error_bench.sh [TRAJ...]
set -euo pipefail
cd "$(dirname "$0")/.."
work=${WORK:-/tmp/liefuse-calibration-error}
mkdir -p "$work"
cargo build --release --features mcap -q --bin liefuse
trajectories=("$@")
if [ ${#trajectories[@]} -eq 0 ]; then trajectories=(../shared/data/trajectories/*.txt); fi
printf '| trajectory | position RMSE (m): nominal = truth / IMU shape wrong / intrinsics wrong / both | orientation RMSE (deg), same order | NEES position, same order |\n'
printf '| --- | --- | --- | --- |\n'
for traj in "${trajectories[@]}"; do
  name=$(basename "$traj" .txt)
  for case in none imu camera all; do
    dir="$work/$name-$case"
    rm -rf "$dir"
    extra=()
    if [ "$case" != none ]; then extra=(--calibration-error "$case"); fi
    target/release/liefuse sim-vio --trajectory "$traj" --seed 1 --out "$dir" "${extra[@]}" >"$dir.sim.log" 2>&1
    target/release/liefuse vio "$dir" --out "$dir/result.json" >"$dir/vio.log" 2>&1 || true
  done
  python3 - "$work" "$name" <<'PY'
import json, sys, os
work, name = sys.argv[1], sys.argv[2]
rows = []
for case in ["none", "imu", "camera", "all"]:
    try:
        rows.append(json.load(open(os.path.join(work, f"{name}-{case}", "result.json"))))
    except Exception:
        rows.append(None)
f = lambda key, fmt: " / ".join("failed" if r is None or r.get(key) is None else format(r[key], fmt) for r in rows)
print(f"| {name} | {f('position_rmse_m', '.4f')} | {f('orientation_rmse_deg', '.3f')} | {f('nees_position', '.1f')} |")
PY
done
