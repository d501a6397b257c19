#!/usr/bin/env bash
# Flash and RAM footprint of the attitude filter on thumbv7em-none-eabihf: the firmware example built with and
# without the filter (feature `baseline`), measured with arm-none-eabi-size (Debian's binutils-arm-none-eabi,
# installed when missing). The difference of .text is the filter's code, libm and soft-float helpers included.
set -euo pipefail
cd "$(dirname "$0")/../examples/firmware"
if ! command -v arm-none-eabi-size >/dev/null 2>&1; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq binutils-arm-none-eabi >/dev/null
fi
cargo build --release -q
cargo build --release -q --features baseline --target-dir target/baseline
full=target/thumbv7em-none-eabihf/release/liefuse-firmware
base=target/baseline/thumbv7em-none-eabihf/release/liefuse-firmware
arm-none-eabi-size "$full" "$base"
read -r t1 d1 b1 _ < <(arm-none-eabi-size "$full" | tail -n 1)
read -r t0 d0 b0 _ < <(arm-none-eabi-size "$base" | tail -n 1)
echo "filter flash (text+data difference): $(( (t1 + d1) - (t0 + d0) )) bytes"
echo "static RAM difference (data+bss): $(( (d1 + b1) - (d0 + b0) )) bytes (the filter itself lives on the stack of main)"
