"""Is the secure profile in force in a deployment? Run from a stranger's host on its network.

    python -m tests.lan.acl_probe WORLD.json5 ROBOT.json5 MONITOR.json5

The arguments are the zenoh configs of world, a robot and the monitor in the per-process
folders written by ``python -m launcher.secure bundles`` (each next to its certificate, key
and the CA certificate). With
the swarm's own processes gone and its router still up, it checks through that router:

- ``no-certificate``: a client that trusts the CA but presents no certificate gets no session;
- ``monitor-formation``: a formation state put with the monitor's certificate reaches no
  subscriber, while the same put with the robot's certificate does (positive control; the
  order is proved by a query round trip, as in tests/integration/test_secure.py).

Prints one JSON line per check ({"check", "ok", "detail"}); exit 0 when every check passed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import zenoh

from launcher import secure
from tests.integration.test_secure import formation_puts_seen_by


def _config(path: Path) -> zenoh.Config:
    return zenoh.Config.from_file(str(path))


def no_certificate(monitor: Path) -> tuple[bool, str]:
    """The monitor's config without its certificate: the CA and the router's endpoint."""
    endpoints = json.loads(monitor.read_text())["connect"]["endpoints"]
    conf = secure.client_config(monitor.parent, None, endpoints)
    try:
        zenoh.open(zenoh.Config.from_json5(json.dumps(conf))).close()
    except zenoh.ZError as e:
        return "Unable to connect" in str(e), " ".join(str(e).split())[:200]
    return False, "a client without a certificate opened a session"


def monitor_formation(world: Path, robot: Path, monitor: Path) -> tuple[bool, str]:
    with (
        zenoh.open(_config(world)) as world_s,
        zenoh.open(_config(monitor)) as bad_s,
        zenoh.open(_config(robot)) as good_s,
    ):
        got = formation_puts_seen_by(world_s, bad=bad_s, good=good_s)
    return b"from monitor" not in got, f"the world's subscriber received {got!r}"


def main(argv: list[str]) -> int:
    world, robot, monitor = (Path(a) for a in argv)
    results = [
        ("no-certificate", *no_certificate(monitor)),
        ("monitor-formation", *monitor_formation(world, robot, monitor)),
    ]
    for check, ok, detail in results:
        print(json.dumps({"check": check, "ok": ok, "detail": detail}), flush=True)
    return 0 if all(ok for _, ok, _ in results) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
