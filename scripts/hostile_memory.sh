#!/usr/bin/env bash
# Peak memory (resident set, /usr/bin/time) of `liefuse replay` on each crafted hostile MCAP file of
# tests/replay_hostile.rs. Usage: bash scripts/hostile_memory.sh [DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:-/tmp/liefuse-hostile}
rm -rf "$dir"
LIEFUSE_HOSTILE_DIR="$dir" cargo test -q --release --features mcap --test replay_hostile >/dev/null
cargo build -q --release --features mcap --bin liefuse
printf '| file | bytes | exit | peak RSS (MB) | first line of the error or summary |\n| --- | --- | --- | --- | --- |\n'
for f in "$dir"/*.mcap; do
  set +e
  extra=()
  case "$(basename "$f")" in
    nested_json_strict.mcap) extra=(--imu-topic /imu_json --strict) ;;
    nested_json.mcap) extra=(--imu-topic /imu_json) ;;
    *_bound_1_mib.mcap) extra=(--max-record-mib 1) ;;
  esac
  /usr/bin/time -f '%M' -o "$dir/rss" target/release/liefuse replay "$f" -o "$dir/out.mcap" "${extra[@]}" \
    >"$dir/stdout" 2>"$dir/stderr"
  code=$?
  set -e
  msg=$(grep -m1 '^error' "$dir/stderr" || grep -m1 '^skipped' "$dir/stdout" || head -1 "$dir/stdout")
  printf '| %s | %s | %s | %.1f | %s |\n' "$(basename "$f")" "$(stat -c %s "$f")" "$code" \
    "$(echo "$(tail -1 "$dir/rss") / 1024" | bc -l)" "${msg:0:110}"
done
