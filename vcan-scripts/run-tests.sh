#!/usr/bin/env bash
# Run the vcan integration suite (src/cli/tests/vcan.rs) and `rinsw bench-latency` on real SocketCAN:
# directly when this machine's kernel has vcan, otherwise inside a throwaway VM that boots
# Debian's kernel over the host's root filesystem (virtme-ng, CPU emulation; ~30 s to boot).
# Exits with the suite's status; its output (one line of counts per scenario) is printed.
#
#   vcan-scripts/run-tests.sh [test-name-filter]
#
# Environment:
#   RINSW_VCAN_VM=auto|always|never   where to run (default auto: host if it has vcan)
#   RINSW_VM_KERNEL=/boot/vmlinuz-... kernel for the VM (default: newest /boot/vmlinuz-*-amd64)
#   RINSW_VM_TIMEOUT=1800             seconds before the VM is killed
# Needs for the VM: qemu-system-x86, linux-image-amd64, busybox-static, can-utils (apt) and
# virtme-ng (pip); .ci/run installs them.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

# --inside: the part that runs where vcan exists (host or VM). Arguments: test binary, filter.
if [ "${1:-}" = "--inside" ]; then
  shift
  test_bin=$1; shift
  "$root/vcan-scripts/setup-vcan.sh" vcan0 vcan1
  if [ "${RINSW_EMULATED:-}" = 1 ]; then
    # Throwaway VM: let the listener's 4 MiB receive buffer be what it asks for (the default
    # rmem_max, 208 KiB, holds ~200 ms of output frames, less than a stall of an emulated CPU
    # on a busy host).
    sysctl -qw net.core.rmem_max=16777216 || true
  fi
  export RINSW_VCAN_REQUIRED=1 RAYON_NUM_THREADS=1
  rc=0
  "$test_bin" --test-threads=1 --nocapture "$@" || rc=$?
  if [ $# -eq 0 ]; then
    echo "== rinsw bench-latency (release build; 20 s of 100 Hz IMU frames through the daemon on vcan0, then through a bare echo)"
    # One line, the JSON: daemon and echo p50 / p99 / max (µs) and their ratios.
    if json=$("${RINSW_BENCH_BIN:-${RINSW_BIN:-$root/target/debug/rinsw}}" bench-latency --interface vcan0 --seconds 20 --json); then
      echo "bench-latency: $json"
    else
      rc=1
    fi
  fi
  [ -n "${RINSW_VCAN_RC:-}" ] && echo "$rc" > "$RINSW_VCAN_RC"
  exit "$rc"
fi

# Build on the host: the VM sees the same paths, read-only.
echo "== building the daemon and the vcan test binary"
# (Where cargo put it: CARGO_TARGET_DIR may move it out of target/.)
RINSW_BIN=$(cargo build -j2 -p rinsw-cli --bin rinsw --message-format=json \
  | grep '"executable":"' | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | tail -n 1)
if [ -z "$RINSW_BIN" ] || [ ! -x "$RINSW_BIN" ]; then
  echo "run-tests: could not find the rinsw binary" >&2
  exit 1
fi
export RINSW_BIN
# bench-latency measures the binary a vehicle runs: the release build (the suite above uses the
# test profile's, which is faster to build). Only for the whole suite, which is what runs it.
if [ $# -eq 0 ]; then
  echo "== building the release binary for bench-latency"
  RINSW_BENCH_BIN=$(cargo build -j2 --release -p rinsw-cli --bin rinsw --message-format=json \
    | grep '"executable":"' | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | tail -n 1)
  if [ -z "$RINSW_BENCH_BIN" ] || [ ! -x "$RINSW_BENCH_BIN" ]; then
    echo "run-tests: could not find the release rinsw binary" >&2
    exit 1
  fi
  export RINSW_BENCH_BIN
fi
test_bin=$(cargo test -j2 -p rinsw-cli --test vcan --no-run --message-format=json \
  | grep '"name":"vcan"' | grep '"executable":"' \
  | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | tail -n 1)
if [ -z "$test_bin" ] || [ ! -x "$test_bin" ]; then
  echo "run-tests: could not find the vcan test binary" >&2
  exit 1
fi

host_has_vcan() {
  [ -d /sys/module/vcan ] || modprobe vcan 2>/dev/null
}

mode=${RINSW_VCAN_VM:-auto}
if [ "$mode" = never ] || { [ "$mode" = auto ] && host_has_vcan; }; then
  echo "== vcan on this machine's kernel ($(uname -r))"
  if [ "$(id -u)" -eq 0 ]; then
    exec "$0" --inside "$test_bin" "$@"
  else
    exec sudo -E "$0" --inside "$test_bin" "$@"
  fi
fi

# (`|| true`: with no kernel image ls fails, and under set -e / pipefail the script would end
# here with status 2 and no word of why.)
kernel=${RINSW_VM_KERNEL:-$(ls -1 /boot/vmlinuz-*-amd64 2>/dev/null | sort -V | tail -n 1 || true)}
# Everything the VM needs, checked at once, so one message says all that is missing.
missing=()
if [ -z "$kernel" ] || [ ! -r "$kernel" ]; then
  missing+=("a kernel image to boot: apt-get install linux-image-amd64 (or set RINSW_VM_KERNEL)")
fi
command -v vng >/dev/null 2>&1 || missing+=("virtme-ng: pip install virtme-ng")
command -v qemu-system-x86_64 >/dev/null 2>&1 || missing+=("QEMU: apt-get install qemu-system-x86")
command -v busybox >/dev/null 2>&1 || missing+=("busybox (virtme-ng's init): apt-get install busybox-static")
if [ ${#missing[@]} -gt 0 ]; then
  echo "run-tests: this kernel ($(uname -r)) has no vcan, and the VM that would give it cannot start; missing:" >&2
  for m in "${missing[@]}"; do echo "  - $m" >&2; done
  echo "(.ci/run installs all of them)" >&2
  exit 1
fi
rw="$root/target/vcan-vm"
mkdir -p "$rw"
rm -f "$rw/rc"
echo "== no vcan in this kernel ($(uname -r)): running inside a VM with $kernel (CPU emulation: timings are emulated)"
args=""
for a in "$@"; do args="$args $(printf '%q' "$a")"; done
timeout "${RINSW_VM_TIMEOUT:-1800}" vng --run "$kernel" --user root --disable-kvm --cpus 2 --memory 2G \
  --rwdir "$rw" \
  --exec "cd $(printf '%q' "$root") && RINSW_EMULATED=1 RINSW_BIN=$(printf '%q' "$RINSW_BIN") RINSW_BENCH_BIN=$(printf '%q' "${RINSW_BENCH_BIN:-$RINSW_BIN}") RINSW_VCAN_RC=$(printf '%q' "$rw/rc") vcan-scripts/run-tests.sh --inside $(printf '%q' "$test_bin")$args" \
  </dev/null 2>&1 | cat || true
# (Through a pipe: QEMU opens the console as a file on /proc/self/fd/1 and would truncate a
# log file that our stdout is redirected to, losing everything printed before the VM.)
if [ ! -s "$rw/rc" ]; then
  echo "run-tests: the VM ended without a test result (boot failure or timeout)" >&2
  exit 1
fi
rc=$(cat "$rw/rc")
echo "== vcan suite exit status: $rc"
exit "$rc"
