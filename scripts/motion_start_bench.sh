#!/usr/bin/env bash
# Starts in motion (issue 16), per trajectory of ../shared/data/trajectories (or the files given): `liefuse sim-vio`
# (seed 1, the ideal tracks: exact projections + 1 px noise), then `liefuse vio` on its data from SKIP seconds in
# (default 20, in flight) started from the truth and started in motion (`--start motion`: the first window of
# images and IMU that makes gravity and velocity observable), both scored after the alignment of heading and
# origin. Prints one Markdown row per trajectory; the logs stay in $WORK. Usage: bash scripts/motion_start_bench.sh [TRAJ...]
set -euo pipefail
cd "$(dirname "$0")/.."
work=${WORK:-/tmp/liefuse-motion-start}
skip=${SKIP:-20}
mkdir -p "$work"
cargo build --release --features mcap -q --bin liefuse
trajectories=("$@")
if [ ${#trajectories[@]} -eq 0 ]; then trajectories=(../shared/data/trajectories/*.txt); fi
printf '| trajectory | from the truth: pos. (m) / orient. (deg), aligned | in motion: pos. (m) / orient. (deg), aligned | start: delay (s), images, features, gravity σ (deg), velocity σ (m/s) |\n'
printf '| --- | --- | --- | --- |\n'
for traj in "${trajectories[@]}"; do
  name=$(basename "$traj" .txt)
  dir="$work/$name"
  rm -rf "$dir"
  target/release/liefuse sim-vio --trajectory "$traj" --seed 1 --out "$dir" >"$dir.sim.log" 2>&1 || { echo "| $name | sim-vio failed: $(tail -1 "$dir.sim.log") |"; continue; }
  target/release/liefuse vio "$dir" --skip "$skip" --start rest >/dev/null 2>&1 && echo "note: $name is at rest at ${skip} s" >&2
  # "Aligned" for the truth start too: the same metric on both.
  target/release/liefuse vio "$dir" --skip "$skip" --start truth --out "$dir/truth.json" >"$dir/truth.log" 2>&1 || true
  target/release/liefuse vio "$dir" --skip "$skip" --start motion --out "$dir/motion.json" >"$dir/motion.log" 2>&1 || true
  python3 - "$dir" "$name" "$skip" <<'PY'
import json, sys, os
d, name, skip = sys.argv[1], sys.argv[2], float(sys.argv[3])
def load(f):
    try:
        return json.load(open(os.path.join(d, f)))
    except Exception:
        return None
t, m = load("truth.json"), load("motion.json")
if t is None or m is None:
    print(f"| {name} | the run failed (see {d}/truth.log, motion.log) |")
    sys.exit(0)
s = m["motion_start"]
print(f"| {name} | {t['aligned_position_rmse_m']:.4f} / {t['aligned_orientation_rmse_deg']:.3f} | "
      f"{m['position_rmse_m']:.4f} / {m['orientation_rmse_deg']:.3f} | "
      f"{(s['t_ns'] - t['first_imu_t_ns']) * 1e-9:.2f}, {s['images']}, {s['features']}, "
      f"{s['tilt_std_rad'] * 57.29578:.3f}, {s['velocity_std_mps']:.4f} |")
PY
done
