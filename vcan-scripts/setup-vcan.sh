#!/usr/bin/env bash
# Create virtual CAN interfaces and bring them up; idempotent (an existing interface is only
# brought up). Needs root and a kernel with the vcan module.
#
#   sudo vcan-scripts/setup-vcan.sh            # vcan0 and vcan1
#   sudo vcan-scripts/setup-vcan.sh vcan5      # just vcan5
set -euo pipefail

ifaces=("$@")
[ ${#ifaces[@]} -eq 0 ] && ifaces=(vcan0 vcan1)

if [ ! -d /sys/module/vcan ]; then
  if ! modprobe vcan 2>/dev/null; then
    echo "setup-vcan: cannot load the vcan module (this kernel has no CAN support?);" >&2
    echo "            vcan-scripts/run-tests.sh runs the vcan suite in a VM instead" >&2
    exit 1
  fi
fi
for i in "${ifaces[@]}"; do
  if ! ip link show dev "$i" >/dev/null 2>&1; then
    ip link add dev "$i" type vcan
  fi
  ip link set up dev "$i"
  echo "setup-vcan: $i up"
done
