"""`swarm router` (launcher/router.py): options and a clean start and stop, on loopback."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from launcher.router import build_parser, router_options
from swarm.transport import TransportConfigError, free_tcp_port
from tests.lan.netlab import ROOT, wait_for

ROUTER_JSON5 = ROOT / "deploy" / "zenoh" / "router.json5"
CLIENT_JSON5 = ROOT / "deploy" / "zenoh" / "client-router.json5"


def opts(argv: list[str]):
    return router_options(build_parser().parse_args(argv))


def test_router_mode_is_forced() -> None:
    o = opts(["--listen", "tcp/127.0.0.1:7447", "--lease-ms", "1000"])
    assert o.mode == "router"
    assert o.listen == ("tcp/127.0.0.1:7447",)
    assert opts(["--zenoh-config", str(ROUTER_JSON5)]).mode == "router"


def test_router_refuses_another_mode() -> None:
    with pytest.raises(TransportConfigError, match="--mode"):
        opts(["--mode", "peer"])
    with pytest.raises(TransportConfigError, match=r"client-router\.json5: mode is 'client'"):
        opts(["--zenoh-config", str(CLIENT_JSON5)])


def test_router_runs_until_sigterm_and_closes(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    log = tmp_path / "router.log"
    with log.open("wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "launcher.router", "--listen", endpoint, "--no-multicast"],
            cwd=ROOT,
            stdout=fh,
            stderr=subprocess.STDOUT,
        )
    try:
        wait_for(lambda: "listening on" in log.read_text(), 20.0, "the router to listen")
        t0 = time.monotonic()
        proc.terminate()
        assert proc.wait(timeout=10) == 0
        assert time.monotonic() - t0 < 5.0
        assert "swarm router: stopped" in log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def test_router_reports_a_listen_failure() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "launcher.router", "--listen", "tcp/nonsense", "--no-multicast"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=20,
    )
    assert done.returncode == 2
    assert "--listen" in done.stderr
