#!/usr/bin/env bash
# Images end to end (issue 16), per trajectory of ../shared/data/trajectories (or the files given): `liefuse sim-vio
# --render` (the room, seed 1), `liefuse vio` from the images (front end + MSCKF) and from the same room's ideal
# tracks (exact projections + 1 px noise, `--no-images`), and python/benchmarks/frontend.py --euroc (our tracker
# beside OpenCV on the first 400 images). EXPOSURE=S blurs the motion over S seconds (default 0). Prints one Markdown
# row per trajectory; the JSON files stay in $WORK.
# Needs the wheel and OpenCV in the Python at $PYTHON (default python3). Usage: bash scripts/vio_images_bench.sh [TRAJ...]
set -euo pipefail
cd "$(dirname "$0")/.."
work=${WORK:-/tmp/liefuse-render}
python=${PYTHON:-python3}
mkdir -p "$work"
cargo build --release --features mcap -q
trajectories=("$@")
if [ ${#trajectories[@]} -eq 0 ]; then trajectories=(../shared/data/trajectories/*.txt); fi
printf '| trajectory | images | pos. RMSE images / ideal (m) | orient. RMSE images / ideal (deg) | tracks per image | front end ms (mean) | estimator ms (mean) | pipeline ms (mean) | KLT RMS ages 1-10 ours / OpenCV (px) | OpenCV ms |\n'
printf '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n'
for traj in "${trajectories[@]}"; do
  name=$(basename "$traj" .txt)
  dir="$work/$name"
  rm -rf "$dir"
  target/release/liefuse sim-vio --trajectory "$traj" --seed 1 --out "$dir" --render --exposure "${EXPOSURE:-0}" >"$dir.sim.log" 2>&1 || { echo "| $name | sim-vio failed: $(tail -1 "$dir.sim.log") |"; continue; }
  target/release/liefuse vio "$dir" --out "$dir/images.json" --plot "$dir/plot.png" >"$dir/images.log" 2>&1 || true
  target/release/liefuse vio "$dir" --no-images --out "$dir/ideal.json" >"$dir/ideal.log" 2>&1 || true
  "$python" python/benchmarks/frontend.py --euroc "$dir/mav0" --frames 400 --json "$dir/frontend.json" >"$dir/frontend.log" 2>&1 || true
  "$python" - "$dir" "$name" <<'PY'
import json, sys, os
d, name = sys.argv[1], sys.argv[2]
def load(f):
    try:
        return json.load(open(os.path.join(d, f)))
    except Exception:
        return None
i, g, f = load("images.json"), load("ideal.json"), load("frontend.json")
if i is None or g is None:
    print(f"| {name} | the run failed (see {d}/images.log, ideal.log) |")
    sys.exit(0)
fe = i["frontend"]
ours = opencv = None
if f:
    ours = next(v for k, v in f.items() if k.startswith("liefuse"))
    opencv = next(v for k, v in f.items() if k.startswith("OpenCV"))
klt = f"{ours['rms_age_1_10_px']:.3f} / {opencv['rms_age_1_10_px']:.3f}" if f else "-"
cv_ms = f"{opencv['ms_per_frame_mean']:.2f}" if f else "-"
print(f"| {name} | {fe['tracked']} | {i['position_rmse_m']:.4f} / {g['position_rmse_m']:.4f} | "
      f"{i['orientation_rmse_deg']:.3f} / {g['orientation_rmse_deg']:.3f} | {fe['tracks_per_image_mean']:.1f} | "
      f"{fe['track_ms_mean']:.2f} | {i['update_ms_mean']:.2f} | {fe['pipeline_ms_mean']:.2f} | {klt} | {cv_ms} |")
PY
  rm -rf "$dir/mav0/cam0/data"
done
