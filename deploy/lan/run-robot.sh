#!/usr/bin/env bash
# One robot process on its own host of the LAN: it needs nothing but its nRID.
#
#   deploy/lan/run-robot.sh NRID [IFACE] [extra `swarm robot` flags]
#
# IFACE (optional): the network interface for multicast scouting, e.g. eth0 or wlan0, when the
# host has more than one (default: Zenoh's "auto", the first multicast-capable interface).
# The robot waits for the world's mission (SWARM_MISSION_TIMEOUT seconds, default 300), so
# hosts can start in any order. SIGTERM or Ctrl-C stop it cleanly.
# Environment (all optional):
#   SWARM_ZENOH_CONFIG     Zenoh profile (default deploy/zenoh/peer-lan.json5; without multicast:
#                          deploy/zenoh/peer-static.json5 plus --connect tcp/<world>:7447)
#   SWARM_MISSION_TIMEOUT  seconds to wait for the world (default 300)
#   SWARM                  the swarm command (default: swarm on PATH, else .venv/bin/swarm)
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
if [[ $# -lt 1 || ! "$1" =~ ^[0-9]+$ ]]; then
    echo "usage: $(basename "$0") NRID [IFACE] [swarm robot flags...]" >&2
    exit 2
fi
NRID="$1"
shift
args=(robot --nrid "$NRID" --zenoh-config "$SWARM_ZENOH_CONFIG"
      --mission-timeout "${SWARM_MISSION_TIMEOUT:-300}")
if [[ $# -ge 1 && "$1" != -* ]]; then
    args+=(--multicast-interface "$1")
    shift
fi
exec "$SWARM" "${args[@]}" "$@"
