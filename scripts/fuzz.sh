#!/usr/bin/env bash
# Runs every cargo-fuzz target (fuzz/fuzz_targets) for SECONDS each (default 60), seeded by the committed corpus
# (fuzz/corpus/TARGET; new finds go to fuzz/work/TARGET, not committed), one after the other, and prints per target the executions, the
# corpus size and whether it crashed. Needs the nightly toolchain and cargo-fuzz:
#   rustup toolchain install nightly && cargo install cargo-fuzz
# A crash input lands in fuzz/artifacts/TARGET/; once fixed, copy it to fuzz/regressions/TARGET/ so that the stable
# test command (tests/fuzz_regressions.rs) keeps it fixed.
# Usage: bash scripts/fuzz.sh [SECONDS] [TARGET...]
# Environment: FUZZ_SANITIZER=none builds without AddressSanitizer (for safe Rust it finds little more than the
# panics, aborts, timeouts and memory limit that libFuzzer checks anyway, and runs 10–30x faster here: the way to the
# issue's ten million executions per target); FUZZ_RUNS=N stops a target after N executions (or SECONDS, whichever
# comes first); FUZZ_TRACE_COMPARES=0 builds without comparison tracing (`--no-trace-compares`: the numeric targets
# attitude_calls, msckf_calls and axyb_inputs run 2–3x faster and lose little, as their branches are on floats rather
# than on magic bytes; the parsers need it).
set -uo pipefail
cd "$(dirname "$0")/../fuzz"
seconds=${1:-60}
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  targets=(replay_mcap decode_messages vio_dataset image_log axyb_inputs attitude_calls msckf_calls motion_start_calls vision_frames)
fi
sanitizer=(-s "${FUZZ_SANITIZER:-address}")
if [ "${FUZZ_TRACE_COMPARES:-1}" = 0 ]; then sanitizer+=(--no-trace-compares --target-dir target/no-trace-compares); fi
runs=()
if [ -n "${FUZZ_RUNS:-}" ]; then runs=(-runs="$FUZZ_RUNS"); fi
cargo +nightly fuzz build -O "${sanitizer[@]}" >/dev/null 2>&1 || { echo "cargo +nightly fuzz build failed"; exit 2; }
printf '| target | sanitizer | seconds | executions | exec/s | corpus files | result |\n| --- | --- | --- | --- | --- | --- | --- |\n'
status=0
for t in "${targets[@]}"; do
  mkdir -p "corpus/$t" "work/$t"
  log=$(mktemp)
  cargo +nightly fuzz run -O "${sanitizer[@]}" "$t" "work/$t" "corpus/$t" -- -max_total_time="$seconds" "${runs[@]}" \
    -rss_limit_mb=2048 -malloc_limit_mb=5000 -timeout=20 \
    -print_final_stats=1 >"$log" 2>&1
  code=$?
  execs=$(grep -m1 'stat::number_of_executed_units' "$log" | awk '{print $2}')
  rate=$(grep -m1 'stat::average_exec_per_sec' "$log" | awk '{print $2}')
  files=$(find "work/$t" "corpus/$t" -type f | wc -l)
  took=$(grep -m1 -o 'Done [0-9]* runs in [0-9]* second' "$log" | awk '{print $5}')
  result=ok
  if [ $code -ne 0 ]; then
    result="CRASH (see fuzz/artifacts/$t/, log $log)"
    status=1
  else
    rm -f "$log"
  fi
  printf '| %s | %s | %s | %s | %s | %s | %s |\n' "$t" "${FUZZ_SANITIZER:-address}" "${took:-$seconds}" "${execs:-?}" "${rate:-?}" "$files" "$result"
done
exit $status
