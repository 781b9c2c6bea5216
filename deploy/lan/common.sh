# Shared by run-world.sh and run-robot.sh (sourced, not run).
# SWARM: the swarm command. Default: `swarm` on PATH, else the checkout's .venv/bin/swarm.
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
if [[ -z "${SWARM:-}" ]]; then
    if command -v swarm >/dev/null 2>&1; then
        SWARM="$(command -v swarm)"
    elif [[ -x "$REPO/.venv/bin/swarm" ]]; then
        SWARM="$REPO/.venv/bin/swarm"
    else
        echo "$(basename "$0"): no swarm command (run 'make demo' once, or set SWARM)" >&2
        exit 2
    fi
fi
# The Zenoh profile: multicast discovery with a 1 s lease by default.
SWARM_ZENOH_CONFIG="${SWARM_ZENOH_CONFIG:-$REPO/deploy/zenoh/peer-lan.json5}"
if [[ ! -f "$SWARM_ZENOH_CONFIG" ]]; then
    echo "$(basename "$0"): SWARM_ZENOH_CONFIG: no such file: $SWARM_ZENOH_CONFIG" >&2
    exit 2
fi
# Zenoh's TCP links close with SO_LINGER 10 s (compiled in): when a peer's link is cut, the
# receive thread that drops the dead socket blocks for up to 10 s, and with zenoh's default of
# 2 receive threads two dead links (peers often hold an inbound and an outbound one) stall all
# traffic of this process for 10 s. More receive threads keep the others flowing (measured in
# tests/lan: stalls in about half the cuts with 2 threads, none with 4).
export ZENOH_RUNTIME="${ZENOH_RUNTIME:-(rx: (worker_threads: 4))}"
