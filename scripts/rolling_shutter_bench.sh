#!/usr/bin/env bash
# The rolling shutter in the MSCKF (issue 15), per trajectory of ../shared/data/trajectories (or the files given):
# `liefuse sim-vio --rolling-shutter=T` (seed 1; camera.yaml states T as readout_time_s), then `liefuse vio` from the
# truth (extrinsics and time offset estimated as always) four ways: the same seed with a global shutter, the readout
# left out (--readout-time=0), known (camera.yaml's), and estimated from 0 with Table 8.4's σ₀ of 10 ms
# (--readout-time=0 --calibrate extrinsics,time-offset,rolling-shutter). Prints one Markdown row per trajectory with
# position RMSE / orientation RMSE / position NEES, and the estimate of T with its σ; the logs stay in $WORK.
# Usage: READOUT=0.03 bash scripts/rolling_shutter_bench.sh [TRAJ...]
set -euo pipefail
cd "$(dirname "$0")/.."
work=${WORK:-/tmp/liefuse-rolling-shutter}
readout=${READOUT:-0.03}
mkdir -p "$work"
[ -n "${NO_BUILD:-}" ] || cargo build --release --features mcap -q --bin liefuse
trajectories=("$@")
if [ ${#trajectories[@]} -eq 0 ]; then trajectories=(../shared/data/trajectories/*.txt); fi
printf '| trajectory | global shutter | t_r = %s s left out | known | estimated from 0 | t_r estimate ± σ (ms) | update ms/frame: known / estimated |\n' "$readout"
printf '| --- | --- | --- | --- | --- | --- | --- |\n'
for traj in "${trajectories[@]}"; do
  name=$(basename "$traj" .txt)
  global="$work/$name-global" rolling="$work/$name-rolling"
  rm -rf "$global" "$rolling"
  target/release/liefuse sim-vio --trajectory "$traj" --seed 1 --out "$global" >"$global.sim.log" 2>&1
  target/release/liefuse sim-vio --trajectory "$traj" --seed 1 --out "$rolling" --rolling-shutter="$readout" >"$rolling.sim.log" 2>&1
  target/release/liefuse vio "$global" --out "$work/$name-global.json" >"$work/$name-global.log" 2>&1 || true
  target/release/liefuse vio "$rolling" --readout-time=0 --out "$work/$name-ignored.json" >"$work/$name-ignored.log" 2>&1 || true
  target/release/liefuse vio "$rolling" --out "$work/$name-known.json" >"$work/$name-known.log" 2>&1 || true
  target/release/liefuse vio "$rolling" --readout-time=0 --calibrate extrinsics,time-offset,rolling-shutter \
    --out "$work/$name-estimated.json" >"$work/$name-estimated.log" 2>&1 || true
  python3 - "$work" "$name" <<'PY'
import json, sys, os
work, name = sys.argv[1], sys.argv[2]
def load(case):
    try:
        return json.load(open(os.path.join(work, f"{name}-{case}.json")))
    except Exception:
        return None
cells = []
for case in ["global", "ignored", "known", "estimated"]:
    r = load(case)
    cells.append("failed" if r is None else
                 f"{r['position_rmse_m']:.4f} m / {r['orientation_rmse_deg']:.3f}° / {r['nees_position']:.1f}")
e, k = load("estimated"), load("known")
c = None if e is None else e["calibration"]
tr = "failed" if c is None else f"{1e3 * c['readout_time_s']:.3f} ± {1e3 * c['readout_time_std_s']:.3f}"
ms = " / ".join("-" if r is None else f"{r['update_ms_mean']:.2f}" for r in (k, e))
print(f"| {name} | " + " | ".join(cells) + f" | {tr} | {ms} |")
PY
done
