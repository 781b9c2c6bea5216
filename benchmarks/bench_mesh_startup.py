"""How often a swarm's peer mesh forms completely at start-up, per zenoh transport.

One "world" session (this process) listens on loopback; N robot processes connect to it, as
`swarm up` starts them, declare a liveliness token and wait up to --wait-s for every robot's
token (gossip scouting links them to each other). A start-up fails when some robot never sees
another's token. Runs --reps start-ups with zenoh's default unicast transport and as many with
its low-latency one (`transport/unicast/lowlatency`, QoS off), alternating, both with swarm's
dial strategy (`swarm.transport.PEER_DIAL_STRATEGY`). Before that strategy the low-latency
transport failed 4 of 15 start-ups; see "swarm up runs Zenoh's low-latency transport" in
docs/decisions.md. Every process runs Zenoh's runtime as --runtime says: `local`, the one of
`swarm up`'s low-latency runs (`swarm.transport.RUNTIME_LOCAL`), or `default`
(`RUNTIME_DEFAULT`), or the ZENOH_RUNTIME of the environment when one is set. A robot that
hangs counts as a failed start-up.

    .venv/bin/python benchmarks/bench_mesh_startup.py [--robots 5] [--reps 15] [--wait-s 5]
        [--runtime local|default]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from swarm.transport import (  # noqa: E402
    RUNTIME_DEFAULT,
    RUNTIME_LOCAL,
    USER_RUNTIME,
    free_tcp_port,
    local_options,
    make_config,
)

ROBOT = r"""
import json, sys, threading, time, zenoh
from swarm.transport import local_options, make_config
port, me, n = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
low, wait_s = sys.argv[4] == "1", float(sys.argv[5])
conf = make_config(local_options(port, listen=False, low_latency=low))
seen, everyone = set(), threading.Event()
def on_token(sample):
    seen.add(str(sample.key_expr).rsplit("/", 1)[1])
    if len(seen) >= n:
        everyone.set()
with zenoh.open(conf) as s:
    s.liveliness().declare_subscriber("mesh/alive/*", on_token, history=True)
    token = s.liveliness().declare_token(f"mesh/alive/{me}")
    everyone.wait(wait_s)
    print(json.dumps(sorted(seen)), flush=True)
    time.sleep(1.0)  # stay up while the others still look for our token
"""


def startup(n: int, low: bool, wait_s: float) -> bool:
    """One start-up of `n` robots; True when every robot saw every robot's token."""
    import json

    import zenoh

    port = free_tcp_port()
    conf = make_config(local_options(port, listen=True, low_latency=low))
    with zenoh.open(conf):
        args = [str(port), "", str(n), str(int(low)), str(wait_s)]
        procs = []
        for k in range(1, n + 1):
            args[1] = str(k)
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-c", ROBOT, *args],
                    cwd=ROOT,
                    stdout=subprocess.PIPE,
                    text=True,
                )
            )
        try:
            seen = [json.loads(p.communicate(timeout=wait_s + 30)[0] or "[]") for p in procs]
        except subprocess.TimeoutExpired:
            return False  # a robot hung: its mesh never formed
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait(10)
    return all(len(s) == n for s in seen)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=5)
    ap.add_argument("--reps", type=int, default=15)
    ap.add_argument("--wait-s", type=float, default=5.0)
    ap.add_argument("--runtime", choices=("local", "default"), default="local")
    args = ap.parse_args()
    runtime = {"local": RUNTIME_LOCAL, "default": RUNTIME_DEFAULT}[args.runtime]
    # before this process's first session; the robots inherit it
    os.environ["ZENOH_RUNTIME"] = USER_RUNTIME or runtime
    print(f"ZENOH_RUNTIME={os.environ['ZENOH_RUNTIME']}")
    failed = {False: 0, True: 0}
    for _ in range(args.reps):
        for low in (False, True):
            failed[low] += not startup(args.robots, low, args.wait_s)
    for low, name in ((False, "default"), (True, "low-latency")):
        print(
            f"{name:>11} transport: {failed[low]} of {args.reps} start-ups of {args.robots} "
            f"robots left some pair unlinked after {args.wait_s:.0f} s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
