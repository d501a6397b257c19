#!/usr/bin/env bash
# MSCKF accuracy and speed on the simulator, beside OpenVINS's figures of the MSCKF issue: the three trajectories,
# seeds 1-5, default settings (11 clones, 100 features per frame, extrinsics and time offset estimated), and
# OpenVINS's own simulator run in ../shared/data/openvins-sim. Prints one line per run and the means.
set -euo pipefail
# Extra options for `liefuse vio` (e.g. VIO_OPTS=--no-iterate); the seeds (VIO_SEEDS="$(seq 1 20)" for more).
opts=${VIO_OPTS:-}
seeds=${VIO_SEEDS:-1 2 3 4 5}
cd "$(dirname "$0")/.."
cargo build -q --release --features mcap --bin liefuse
bin=target/release/liefuse
data=../shared/data
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
printf '%-40s %5s %10s %9s %9s %9s %9s %9s\n' trajectory seed "pos RMSE" "ori RMSE" "NEES ori" "NEES pos" "med ms" "p99 ms"
for traj in sim_tum_corridor1_512_16_okvis.txt sim_udel_gore.txt euroc_mav_V1_01_easy.txt; do
  for seed in $seeds; do
    "$bin" sim-vio --trajectory "$data/trajectories/$traj" --seed "$seed" --out "$work/d" >/dev/null
    "$bin" vio "$work/d" --out "$work/r.json" $opts >/dev/null
    python3 - "$traj" "$seed" "$work/r.json" <<'PY' | tee -a "$work/all.txt"
import json, sys
r = json.load(open(sys.argv[3]))
print(f"{sys.argv[1]:<40} {sys.argv[2]:>5} {r['position_rmse_m']:>10.4f} {r['orientation_rmse_deg']:>9.3f} {r['nees_orientation']:>9.2f} {r['nees_position']:>9.2f} {r['update_ms_median']:>9.3f} {r['update_ms_p99']:>9.3f}")
PY
  done
done
python3 - "$work/all.txt" "$(echo $seeds | tr ' ' ',')" <<'PY'
import sys, collections
rows = collections.defaultdict(list)
for line in open(sys.argv[1]):
    f = line.split()
    rows[f[0]].append([float(x) for x in f[2:]])
seeds = sys.argv[2].split(",")
print(f"\nmeans over seeds {seeds[0]}-{seeds[-1]}:" if len(seeds) > 1 else f"\nseed {seeds[0]}:")
for t, v in rows.items():
    m = [sum(c) / len(c) for c in zip(*v)]
    print(f"{t:<40} pos {m[0]:.4f} m, ori {m[1]:.3f} deg, NEES ori {m[2]:.2f} pos {m[3]:.2f}, update median {m[4]:.3f} ms p99 {m[5]:.3f} ms")
PY
echo
echo "OpenVINS's simulator run (../shared/data/openvins-sim/udel_gore_s1), our estimator on its files:"
src=$data/openvins-sim/udel_gore_s1
mkdir -p "$work/ov"
for f in imu features groundtruth; do gzip -dc "$src/$f.csv.gz" > "$work/ov/$f.csv"; done
cp "$src/camera.yaml" "$work/ov/"
"$bin" vio "$work/ov" $opts
echo "OpenVINS on the same files ($src/openvins_summary.txt):"
cat "$src/openvins_summary.txt"
