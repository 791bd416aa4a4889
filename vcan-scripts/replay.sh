#!/usr/bin/env bash
# Replay a candump -L log onto a (v)CAN interface with the log's own timing.
#
#   vcan-scripts/replay.sh drive.log [vcan0] [--bus can1] [--pace fast]
#
# Every frame goes to the one interface, whatever interface the log names (use --bus to keep
# only one of the logged buses). Uses `rinsw play`; the binary is $RINSW, else the one on
# PATH, else target/release/rinsw or target/debug/rinsw of this checkout. With can-utils,
# `canplayer -I drive.log vcan0=can0` does the same for a single-bus log.
set -euo pipefail

if [ $# -lt 1 ] || [ "$1" = "-h" ] || [ "$1" = "--help" ]; then
  sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
fi
log=$1; shift
iface=vcan0
if [ $# -gt 0 ] && [ "${1#-}" = "$1" ]; then iface=$1; shift; fi

here=$(cd "$(dirname "$0")/.." && pwd)
bin=${RINSW:-}
if [ -z "$bin" ]; then
  if command -v rinsw >/dev/null 2>&1; then bin=$(command -v rinsw)
  elif [ -x "$here/target/release/rinsw" ]; then bin=$here/target/release/rinsw
  elif [ -x "$here/target/debug/rinsw" ]; then bin=$here/target/debug/rinsw
  else echo "replay: no rinsw binary (cargo build --release, or set RINSW)" >&2; exit 1
  fi
fi
exec "$bin" play "$log" --interface "$iface" "$@"
