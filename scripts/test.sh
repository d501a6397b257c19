#!/usr/bin/env bash
# The project's one test command (README.md, "Test"). It installs what it needs on a fresh machine with Rust,
# Python 3.11 and gcc: the rustfmt/clippy components, the thumbv7em-none-eabihf target, qemu-system-arm, and the
# Python packages for the wheel's tests (maturin comes through pip's build isolation, numpy and pytest).
set -euo pipefail
cd "$(dirname "$0")/.."

start_s=$SECONDS
step() { printf '\n==> [%4d s] %s\n' "$((SECONDS - start_s))" "$*"; }

# Release builds here (the CLI, the examples, the wheel; not the firmware, whose size and instruction counts are
# printed as built) skip the release profile's fat LTO and single codegen unit: the same code and floating-point
# results (LTO changes inlining, not arithmetic), several minutes less on 2 cores. The figures in BENCHMARKS.md
# are measured with the release profile as Cargo.toml has it.
export CARGO_PROFILE_RELEASE_LTO=false CARGO_PROFILE_RELEASE_CODEGEN_UNITS=16

step "toolchain: rustfmt, clippy, thumbv7em-none-eabihf"
rustup component add rustfmt clippy >/dev/null 2>&1 || true
rustup target add thumbv7em-none-eabihf >/dev/null
if ! command -v qemu-system-arm >/dev/null 2>&1; then
  step "installing qemu-system-arm (Debian)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq qemu-system-arm >/dev/null
fi

step "formatting"
cargo fmt --all --check
(cd examples/firmware && unset CARGO_PROFILE_RELEASE_LTO CARGO_PROFILE_RELEASE_CODEGEN_UNITS && cargo fmt --check)

step "clippy (warnings denied): host with std, and the no_std core for thumbv7em-none-eabihf"
# The whole workspace at once (the Python wrapper too), with the features unified: one check of the dependencies.
cargo clippy --workspace --all-targets --features liefuse/std,liefuse/glam,liefuse/mcap -- -D warnings
cargo clippy --no-default-features --target thumbv7em-none-eabihf -- -D warnings
cargo clippy --no-default-features --features glam,serde --target thumbv7em-none-eabihf -- -D warnings

step "tests (unit, integration, property, doc)"
cargo test --features std,glam,mcap

step "the slow test, ignored in the quick run: the MSCKF Monte-Carlo NEES"
cargo test --features std,glam,mcap --test msckf_filter -- --ignored

step "documentation builds without warnings (broken links, missing docs)"
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --features std,glam,mcap

step "no_std core built for thumbv7em-none-eabihf"
cargo build --release --no-default-features --target thumbv7em-none-eabihf

step "firmware: a #![no_std] binary linking liefuse, run under qemu-system-arm (mps2-an386, Cortex-M4F)"
(cd examples/firmware && unset CARGO_PROFILE_RELEASE_LTO CARGO_PROFILE_RELEASE_CODEGEN_UNITS && cargo clippy --release -- -D warnings && cargo build --release)
out=$(cd examples/firmware && unset CARGO_PROFILE_RELEASE_LTO CARGO_PROFILE_RELEASE_CODEGEN_UNITS && timeout 300 cargo run --release 2>&1) || { echo "$out"; echo "firmware run failed"; exit 1; }
echo "$out" | grep -v "^ *\(Finished\|Running\|Compiling\)"
echo "$out" | grep -q '^samples 2285$' || { echo "firmware did not process the 2285 embedded samples"; exit 1; }
echo "$out" | grep -q '^OK$' || { echo "firmware did not report OK"; exit 1; }

step "firmware with a faulty stream (feature faults): bad calls refused untouched, drops, a clipped gyro"
(cd examples/firmware && unset CARGO_PROFILE_RELEASE_LTO CARGO_PROFILE_RELEASE_CODEGEN_UNITS && cargo clippy --release --features faults -- -D warnings)
out_faults=$(cd examples/firmware && unset CARGO_PROFILE_RELEASE_LTO CARGO_PROFILE_RELEASE_CODEGEN_UNITS && timeout 300 cargo run --release --features faults 2>&1) || { echo "$out_faults"; echo "firmware faults run failed"; exit 1; }
echo "$out_faults" | grep '^faults'
echo "$out_faults" | grep -q '^faults OK$' || { echo "firmware: the faulty stream did not pass"; exit 1; }

step "firmware with AX = YB calibration (feature axyb): the global search in f32 on the Cortex-M4F"
(cd examples/firmware && unset CARGO_PROFILE_RELEASE_LTO CARGO_PROFILE_RELEASE_CODEGEN_UNITS && cargo clippy --release --features axyb -- -D warnings)
out_axyb=$(cd examples/firmware && unset CARGO_PROFILE_RELEASE_LTO CARGO_PROFILE_RELEASE_CODEGEN_UNITS && timeout 300 cargo run --release --features axyb 2>&1) || { echo "$out_axyb"; echo "firmware axyb run failed"; exit 1; }
echo "$out_axyb" | grep '^axyb'
echo "$out_axyb" | grep -q '^axyb OK$' || { echo "firmware AX = YB calibration did not report OK"; exit 1; }

step "firmware with the MSCKF estimator (feature msckf): f32, 8 clones, without and with 16 landmarks, on the Cortex-M4F, against the host's f64"
(cd examples/firmware && unset CARGO_PROFILE_RELEASE_LTO CARGO_PROFILE_RELEASE_CODEGEN_UNITS && cargo clippy --release --features msckf -- -D warnings)
out_msckf=$(cd examples/firmware && unset CARGO_PROFILE_RELEASE_LTO CARGO_PROFILE_RELEASE_CODEGEN_UNITS && timeout 600 cargo run --release --features msckf 2>&1) || { echo "$out_msckf"; echo "firmware msckf run failed"; exit 1; }
echo "$out_msckf" | grep '^msckf'
echo "$out_msckf" | grep -q '^msckf OK$' || { echo "firmware MSCKF did not report OK"; exit 1; }
echo "$out_msckf" | grep -q '^msckf16 OK$' || { echo "firmware MSCKF with landmarks did not report OK"; exit 1; }
# The start in motion in f32 on the excerpt's first second: gravity and velocity within 3σ of the truth.
echo "$out_msckf" | grep '^motion_start'
echo "$out_msckf" | grep -q '^motion_start OK$' || { echo "firmware start in motion did not report OK"; exit 1; }
# The host's f64 estimator on the same files with the same window (7 kept, 8 clones), for the pure MSCKF (`msckf`
# lines) and with 16 landmarks (`msckf16`): the final estimates must differ by less than half the f64 filter's
# standard deviation (tests/vio_estimator.rs says why).
vio_fw=$(mktemp -d)
cp tests/data/vio_v1_01_excerpt/* "$vio_fw/"
for run in "msckf:" "msckf16:--landmarks 16 --no-joseph"; do
prefix=${run%%:*}
# shellcheck disable=SC2086
cargo run -q --release --features mcap --bin liefuse -- vio "$vio_fw" --window 7 ${run#*:} --out "$vio_fw/host.json" >/dev/null
python3 - "$vio_fw/host.json" "$out_msckf" "$prefix" <<'PY'
import json, math, sys
host = json.load(open(sys.argv[1]))
lines = sys.argv[2].splitlines()
pre = sys.argv[3] + " "
get = lambda prefix: [float(x) for x in next(l for l in lines if l.startswith(pre + prefix))[len(pre + prefix):].split()]
t_fw = int(next(l for l in lines if l.startswith(pre + "final t_ns")).split()[-1])
p_fw, q_fw = get("final position"), get("final world_from_body")
p_h, q_h = host["final_position_m"], host["final_world_from_body_wxyz"]
e_p = math.dist(p_fw, p_h)
dot = abs(sum(a * b for a, b in zip(q_fw, q_h))) / math.sqrt(sum(a * a for a in q_fw) * sum(b * b for b in q_h))
e_r = 2 * math.acos(min(1.0, dot))
sp, sr = host["final_position_std_m"], host["final_orientation_std_rad"]
print(f"{pre}firmware f32 vs host f64 after {host['frames']} frames: position {e_p:.4f} m (host sigma {sp:.4f}), "
      f"orientation {e_r:.5f} rad (host sigma {sr:.5f}); image times {t_fw} / {host['final_t_ns']} ns")
sys.exit(0 if e_p < 0.5 * sp and e_r < 0.5 * sr else 1)
PY
done
rm -rf "$vio_fw"

step "firmware f32 result against the host f64 filter on the same samples (must agree within 0.1°)"
# (The test profile, optimised, with the features of the tests above: the example they built is reused.)
host=$(cargo run -q --profile test --features std,glam,mcap --example broad_excerpt -- --from 6 --to 14)
echo "$host"
fw_q=$(echo "$out" | sed -n 's/^world_from_body //p')
host_q=$(echo "$host" | sed -n 's/^final world_from_body //p')
python3 - "$fw_q" "$host_q" <<'PY'
import math, sys
a = [float(x) for x in sys.argv[1].split()]
b = [float(x) for x in sys.argv[2].split()]
na, nb = math.sqrt(sum(x * x for x in a)), math.sqrt(sum(x * x for x in b))
dot = abs(sum(x * y for x, y in zip(a, b))) / (na * nb)
angle = math.degrees(2 * math.acos(min(1.0, dot)))
print(f"firmware f32 vs host f64: {angle:.5f} deg")
sys.exit(0 if angle < 0.1 else 1)
PY

step "Python wheel: built by maturin for the stable ABI (abi3), installed into a fresh virtual environment, pytest there"
export PIP_ROOT_USER_ACTION=ignore PIP_DISABLE_PIP_VERSION_CHECK=1
wheel_dir=$(mktemp -d)
python3 -m pip wheel --quiet --no-deps -w "$wheel_dir" ./python
wheel=$(ls "$wheel_dir"/liefuse-*.whl)
echo "built $(basename "$wheel")"
case "$(basename "$wheel")" in *-abi3-*) ;; *) echo "the wheel is not tagged for the stable ABI (abi3)"; exit 1 ;; esac
venv=$(mktemp -d)/venv
python3 -m venv "$venv"
# OpenCV (headless) is the peer of the AX = YB tests (calibrateRobotWorldHandEye); mypy checks the stubs.
# Dask distributed and fsspec are the `fleet` extra (liefuse.fleet on a LocalCluster, fsspec URLs).
"$venv/bin/python" -m pip install --quiet "$wheel" "pytest>=7" "opencv-python-headless>=4.8" "mypy==2.4.1" \
  "dask[distributed]>=2024.1" "fsspec>=2023.1" "scipy>=1.10"
# The Python replay and fleet tests compare with the CLI (built by the steps above); nothing is skipped here.
cargo build -q --release --features mcap --bin liefuse
export LIEFUSE_CLI="$(pwd)/target/release/liefuse" LIEFUSE_TEST_STRICT=1
repo=$(pwd)
allowlist="$repo/python/stubtest-allowlist.txt"
# Outside the source tree, so that `import liefuse` can only find the installed wheel.
(
  cd "$(mktemp -d)"
  "$venv/bin/python" -c "import liefuse, sys; print('liefuse', liefuse.__version__, 'from', liefuse.__file__); sys.exit(0 if liefuse.__file__.startswith('$venv') else 1)"
  "$venv/bin/python" -m pytest -q -p no:cacheprovider --import-mode=importlib "$repo/python/tests"
  # The hand-written stubs against the compiled module (mypy's stubtest, as pydantic-core does).
  "$venv/bin/python" -m mypy.stubtest liefuse._liefuse --allowlist "$allowlist"
)

step "attitude on the BROAD trials (../shared, when it is beside the repository): 1% magnetometer noise moves no trial's RMSE by > 0.2°, no scored sample by > 1°"
# The 17 trials (60 MB) are not bundled: a copy of the repository alone skips this measurement, and says so.
if [ -d ../shared/data/broad ]; then
  "$venv/bin/python" python/benchmarks/continuity.py ../shared/data/broad --check | tail -4
else
  echo "skipped: ../shared/data/broad is not beside the repository"
fi

step "MCAP replay: README's main command, and its output read by the independent ROS 2 decoder (mcap-ros2-support)"
python3 -m pip install --quiet "mcap>=1.2" "mcap-ros2-support>=0.5"
out_mcap=$(mktemp -d)/estimates.mcap
cargo run -q --release --features mcap --bin liefuse -- replay tests/data/broad_06_excerpt_ros2.mcap -o "$out_mcap"
python3 - "$out_mcap" <<'PY'
import math, sys
from mcap_ros2.reader import read_ros2_messages
count = 0
for m in read_ros2_messages(sys.argv[1], topics=["/liefuse/pose"]):
    q = m.ros_msg.pose.orientation
    assert abs(math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w) - 1.0) < 1e-9, "unit quaternion"
    count += 1
print(f"mcap-ros2-support decoded {count} PoseStamped estimates")
sys.exit(0 if count == 5715 else 1)
PY

step "VIO: README's sim-vio and vio commands, and the estimator on OpenVINS's simulator files"
vio_dir=$(mktemp -d)
cargo run -q --release --features mcap --bin liefuse -- sim-vio --trajectory tests/data/trajectories/sim_udel_gore.txt --seed 1 --out "$vio_dir/sim"
cargo run -q --release --features mcap --bin liefuse -- vio "$vio_dir/sim" --out "$vio_dir/result.json"
test -s "$vio_dir/sim/estimate.csv" || { echo "vio wrote no estimate.csv"; exit 1; }
# OpenVINS's simulator files: the bundled excerpt of udel_gore_s1 (tests/data/README.md).
cp -r tests/data/openvins_udel_gore_excerpt "$vio_dir/ov"
cargo run -q --release --features mcap --bin liefuse -- vio "$vio_dir/ov"
rm -rf "$vio_dir"

step "all checks passed"
