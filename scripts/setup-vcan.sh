#!/usr/bin/env bash
# Create the SocketCAN virtual bus vcan0 that csched-sil uses by default where it exists.
# Needs root and a kernel with the vcan module (many containers and hosted CI runners lack it;
# there use `csched-sil --interface udp_multicast --netns` as root, or `--interface virtual`).
#   scripts/setup-vcan.sh          create and bring up vcan0
#   scripts/setup-vcan.sh --down   remove it again
set -euo pipefail
IFACE="${VCAN_IFACE:-vcan0}"

if [ "$(id -u)" -ne 0 ]; then
    echo "setup-vcan.sh: needs root (try: sudo $0 $*)" >&2
    exit 2
fi
if [ "${1:-}" = "--down" ]; then
    ip link del dev "$IFACE" 2>/dev/null && echo "removed $IFACE" || echo "$IFACE was not present"
    exit 0
fi
if ip link show "$IFACE" >/dev/null 2>&1; then
    echo "$IFACE already exists"
else
    modprobe vcan 2>/dev/null || true
    if ! ip link add dev "$IFACE" type vcan 2>/dev/null; then
        echo "setup-vcan.sh: this kernel cannot create a vcan interface (no vcan module)." >&2
        echo "  use: csched-sil POLICY --interface udp_multicast --netns   (root)" >&2
        echo "   or: csched-sil POLICY --interface virtual                 (no root)" >&2
        exit 1
    fi
fi
ip link set up "$IFACE"
echo "$IFACE is up: csched-sil now uses socketcan on it by default"
