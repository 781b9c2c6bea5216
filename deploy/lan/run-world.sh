#!/usr/bin/env bash
# The world process on its own host of the LAN.
#
#   deploy/lan/run-world.sh SCENARIO [extra `swarm world` flags, e.g. --realtime --speed 1]
#
# Discovery: Zenoh multicast scouting (deploy/zenoh/peer-lan.json5), nothing to configure.
# Environment (all optional):
#   SWARM_OUT              run folder (default runs/lan-SCENARIO)
#   SWARM_ZENOH_CONFIG     Zenoh profile (default deploy/zenoh/peer-lan.json5)
#   SWARM_LISTEN           an endpoint to listen on, e.g. tcp/10.0.0.10:7447 (for robots that
#                          connect explicitly: deploy/zenoh/peer-static.json5)
#   SWARM_STARTUP_TIMEOUT  seconds to wait for every robot of the scenario (default 300)
#   SWARM                  the swarm command (default: swarm on PATH, else .venv/bin/swarm)
# Exit code: 0 when the mission succeeded, 1 when it failed, 2 on bad input.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
if [[ $# -lt 1 || "$1" == -* ]]; then
    echo "usage: $(basename "$0") SCENARIO [swarm world flags...]" >&2
    exit 2
fi
SCENARIO="$1"
shift
args=(world --scenario "$SCENARIO" --out "${SWARM_OUT:-runs/lan-$(basename "$SCENARIO" .yaml)}"
      --zenoh-config "$SWARM_ZENOH_CONFIG"
      --startup-timeout "${SWARM_STARTUP_TIMEOUT:-300}")
if [[ -n "${SWARM_LISTEN:-}" ]]; then
    args+=(--listen "$SWARM_LISTEN")
fi
exec "$SWARM" "${args[@]}" "$@"
