"""`swarm up` keeps to loopback: every process it starts listens on 127.0.0.1 only.

A peer given no `--listen` takes Zenoh's default, tcp/[::]:0: it listens on every interface
and gossip hands the host's external addresses to the other peers, which then link to it
over them. The check reads the listening sockets of each process from /proc (Linux).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.integration.conftest import ROOT, _kill_children

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(not Path("/proc/self/net/tcp").exists(), reason="needs Linux /proc"),
]
UP_WAIT_S = 60.0  # [s] for every process to be up and listening
LISTEN = "0A"  # TCP_LISTEN in /proc/net/tcp{,6}


def _address(hex_addr: str) -> str:
    """/proc/net/tcp's address (host-order 32-bit words, hex) as text."""
    raw = bytes.fromhex(hex_addr)
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
    return socket.inet_ntop(socket.AF_INET if len(raw) == 4 else socket.AF_INET6, words)


def listening_addresses(pid: int) -> set[str]:
    """The local addresses of the TCP sockets process `pid` listens on."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):
            link = os.readlink(fd)
            if link.startswith("socket:["):
                inodes.add(link[len("socket:[") : -1])
    out = set()
    for table in ("tcp", "tcp6"):
        path = Path(f"/proc/{pid}/net/{table}")
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if state == LISTEN and inode in inodes:
                out.add(_address(local.split(":")[0]))
    return out


def test_address_decoding_reads_both_tables() -> None:
    assert _address("0100007F") == "127.0.0.1"
    assert _address("00000000000000000000000000000000") == "::"
    assert _address("00000000000000000000000001000000") == "::1"


@pytest.mark.timeout(120)
def test_swarm_up_listens_on_loopback_only(tmp_path: Path) -> None:
    out = tmp_path / "run"
    up = subprocess.Popen(
        [sys.executable, "-m", "launcher.cli", "up", "--scenario", "open-field", "--realtime",
         "--quiet", "--out", str(out)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + UP_WAIT_S
        found: dict[str, set[str]] = {}
        while time.monotonic() < deadline and up.poll() is None:
            with contextlib.suppress(OSError, ValueError):
                pids = json.loads((out / "pids.json").read_text())
                found = {name: listening_addresses(pid) for name, pid in pids.items()}
                if len(found) == 7 and all(found.values()):  # launcher, world, 5 robots
                    break
            time.sleep(0.1)  # polling /proc with a deadline
        assert len(found) == 7 and all(found.values()), f"not all listening: {found}"
        assert all(addrs == {"127.0.0.1"} for addrs in found.values()), found
    finally:
        if up.poll() is None:
            up.send_signal(signal.SIGTERM)
            try:
                up.wait(timeout=20)
            except subprocess.TimeoutExpired:
                up.kill()
                up.wait(timeout=10)
                _kill_children(out)  # the launcher could not end them itself
