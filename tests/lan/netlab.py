"""A virtual LAN of network namespaces for the tests of tests/lan/ (needs root).

Each host is a network namespace with its own loopback and one veth leg per bridge it sits
on (named eth0, eth1 ... inside the namespace); bridges live in the root namespace and carry
no address, so the root namespace takes no part in the traffic. Every name holds this test
run's tag (PID and a counter), so a leftover of a crashed run never collides with a new one.
Addresses are the ones the test assigns, in 10.77.0.0/16, on bridges the test created.

`NetLab.close()` ends every process it started (by the PID it holds: SIGCONT + SIGTERM to its
process group, SIGKILL after a grace period), then deletes the namespaces (which deletes their
veth legs), the bridges and /etc/netns/<ns>/.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PYTHON = sys.executable
IP_TIMEOUT_S = 10.0  # [s] for one `ip` command
TERM_GRACE_S = 5.0  # [s] after SIGTERM before SIGKILL
_counter = itertools.count()


def lab_unavailable_reason() -> str | None:
    """Why network namespaces cannot be built here (None: they can)."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return "tests/lan needs root to create network namespaces, veth pairs and bridges"
    if shutil.which("ip") is None:
        return "tests/lan needs iproute2 (`ip`) on PATH"
    probe = f"swp{os.getpid():x}"[:15]
    try:
        done = subprocess.run(
            ["ip", "netns", "add", probe], capture_output=True, text=True, timeout=IP_TIMEOUT_S
        )
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"`ip netns add` failed: {e}"
    if done.returncode != 0:
        return f"cannot create a network namespace: {done.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True, timeout=IP_TIMEOUT_S)
    return None


def ip(*args: str, ns: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
    """Run `ip ARGS` (in namespace `ns`); raise with ip's message when it fails."""
    cmd = ["ip", *(("-n", ns) if ns else ()), *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=IP_TIMEOUT_S)
    if check and done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {done.stderr.strip()}")
    return done


@dataclass
class Host:
    """One network namespace: `legs` maps the bridge's logical name to (ifname, address)."""

    name: str
    ns: str
    legs: dict[str, tuple[str, str]] = field(default_factory=dict)
    outer: dict[str, str] = field(default_factory=dict)  # bridge -> root-side veth name

    def addr(self, bridge: str | None = None) -> str:
        """This host's address on `bridge` (default: its first leg)."""
        leg = self.legs[bridge] if bridge else next(iter(self.legs.values()))
        return leg[1]

    def ifname(self, bridge: str | None = None) -> str:
        leg = self.legs[bridge] if bridge else next(iter(self.legs.values()))
        return leg[0]


class NetLab:
    """Bridges, hosts and processes of one test; use as a context manager."""

    def __init__(self) -> None:
        self.tag = f"{os.getpid():x}{next(_counter):x}"
        self.bridges: dict[str, str] = {}  # logical name -> kernel name
        self.hosts: dict[str, Host] = {}
        self.procs: list[subprocess.Popen] = []
        self._veths = itertools.count()

    def __enter__(self) -> NetLab:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- topology ----------------------------------------------------------------------------
    def bridge(self, name: str) -> str:
        """Create a bridge (logical `name`); returns its kernel name (<= 15 characters: the
        name's first five, this run's tag, an index)."""
        kname = f"{name[:5]}{self.tag}{len(self.bridges)}"[:15]
        ip("link", "add", kname, "type", "bridge")
        self.bridges[name] = kname
        # Linux bridges wait 15 s in "listening/learning" with STP; there is no STP here.
        ip("link", "set", kname, "type", "bridge", "forward_delay", "0")
        ip("link", "set", kname, "up")
        return kname

    def host(
        self,
        name: str,
        legs: Sequence[tuple[str, str]],
        hosts_file: dict[str, str] | None = None,
    ) -> Host:
        """A namespace with one veth leg per (bridge, address/prefix) in `legs`.

        `hosts_file` (name -> address) becomes /etc/netns/<ns>/hosts, which `ip netns exec`
        bind-mounts over /etc/hosts: service names resolve as in a compose network.
        """
        ns = f"swarm-{self.tag}-{name}"
        ip("netns", "add", ns)
        host = Host(name, ns)
        self.hosts[name] = host
        ip("link", "set", "lo", "up", ns=ns)
        # IPv6 off: each leg then advertises exactly one address (no tentative link-local).
        self.sysctl(host, "net.ipv6.conf.all.disable_ipv6", "1")
        for i, (bridge, cidr) in enumerate(legs):
            outer = f"swv{self.tag}{next(self._veths)}"[:15]
            inner = f"eth{i}"
            ip("link", "add", outer, "type", "veth", "peer", "name", inner, "netns", ns)
            ip("link", "set", outer, "master", self.bridges[bridge], "up")
            ip("addr", "add", cidr, "dev", inner, ns=ns)
            ip("link", "set", inner, "up", ns=ns)
            host.legs[bridge] = (inner, cidr.split("/")[0])
            host.outer[bridge] = outer
        if hosts_file is not None:
            etc = Path("/etc/netns") / ns
            etc.mkdir(parents=True, exist_ok=True)
            lines = ["127.0.0.1 localhost"] + [f"{a} {n}" for n, a in hosts_file.items()]
            (etc / "hosts").write_text("\n".join(lines) + "\n")
        return host

    def sysctl(self, host: Host, key: str, value: str) -> None:
        done = subprocess.run(
            ["ip", "netns", "exec", host.ns, "sysctl", "-q", "-w", f"{key}={value}"],
            capture_output=True,
            text=True,
            timeout=IP_TIMEOUT_S,
        )
        if done.returncode != 0:
            raise RuntimeError(f"sysctl {key} in {host.ns}: {done.stderr.strip()}")

    def set_link(self, host: Host, up: bool, bridge: str | None = None) -> float:
        """Take `host`'s leg on `bridge` down or up (inside its namespace); returns the wall
        clock (time.time()) right after the change took effect."""
        ip("link", "set", host.ifname(bridge), "up" if up else "down", ns=host.ns)
        return time.time()

    def run(self, host: Host, argv: Sequence[str]) -> subprocess.CompletedProcess:
        """Run a short command inside `host`'s namespace and wait for it."""
        return subprocess.run(
            ["ip", "netns", "exec", host.ns, *argv],
            capture_output=True,
            text=True,
            timeout=IP_TIMEOUT_S,
        )

    # -- processes ---------------------------------------------------------------------------
    def popen(
        self,
        host: Host,
        argv: Sequence[str],
        log_path: Path,
        env: dict[str, str] | None = None,
        cwd: Path = ROOT,
    ) -> subprocess.Popen:
        """Start `argv` inside `host`'s namespace (ip netns exec execs it: the PID is the
        process itself), in its own process group, output to `log_path`."""
        log_path.parent.mkdir(parents=True, exist_ok=True)
        full_env = dict(os.environ)
        full_env["PYTHONUNBUFFERED"] = "1"
        if env:
            full_env.update(env)
        with log_path.open("wb") as log:
            proc = subprocess.Popen(
                ["ip", "netns", "exec", host.ns, *argv],
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                cwd=str(cwd),
                env=full_env,
            )
        self.procs.append(proc)
        return proc

    def swarm(
        self, host: Host, args: Sequence[str], log_path: Path, env: dict[str, str] | None = None
    ) -> subprocess.Popen:
        """`swarm ARGS` in `host` (python -m launcher.cli, the console script's module)."""
        return self.popen(host, [PYTHON, "-m", "launcher.cli", *args], log_path, env)

    def end(self, proc: subprocess.Popen, grace_s: float = TERM_GRACE_S) -> int | None:
        """SIGCONT + SIGTERM to the process group we started, SIGKILL after `grace_s`."""
        if proc.poll() is None:
            for sig in (signal.SIGCONT, signal.SIGTERM):
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, sig)
            try:
                proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                print(
                    f"netlab: {' '.join(map(str, proc.args[3:]))} ignored SIGTERM for "
                    f"{grace_s:.1f} s: SIGKILL",
                    file=sys.stderr,
                )
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=grace_s)
        return proc.returncode

    def close(self) -> None:
        errors: list[str] = []
        for proc in self.procs:
            try:
                self.end(proc)
            except Exception as e:  # keep tearing down
                errors.append(f"pid {proc.pid}: {e}")
        for host in self.hosts.values():
            for outer in host.outer.values():  # synchronous, unlike the namespace's own clean-up
                ip("link", "del", outer, check=False)
            done = ip("netns", "del", host.ns, check=False)
            if done.returncode != 0:
                errors.append(f"netns del {host.ns}: {done.stderr.strip()}")
            shutil.rmtree(Path("/etc/netns") / host.ns, ignore_errors=True)
        for kname in self.bridges.values():
            done = ip("link", "del", kname, check=False)
            if done.returncode != 0:
                errors.append(f"link del {kname}: {done.stderr.strip()}")
        self.procs.clear()
        self.hosts.clear()
        self.bridges.clear()
        if errors:
            raise RuntimeError("tear-down left something behind: " + "; ".join(errors))


# -- waiting ----------------------------------------------------------------------------------
def wait_for(
    cond: Callable[[], object], timeout_s: float, what: str, poll_s: float = 0.05
) -> object:
    """Poll `cond` until it returns a truthy value (returned) or `timeout_s` passes (raise)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(poll_s)


def read_jsonl(path: Path) -> list[dict]:
    """The complete lines of a JSONL file written by another process (a partial last line is
    skipped)."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            out.append(json.loads(line))
    return out


def wait_exit(proc: subprocess.Popen, timeout_s: float, what: str, logs: Iterable[Path]) -> int:
    """Wait for `proc` to exit; on timeout raise with the tail of `logs`."""
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise TimeoutError(
            f"{what} did not finish within {timeout_s:.0f} s\n" + tails(logs)
        ) from None


def tails(logs: Iterable[Path], n: int = 15) -> str:
    parts = []
    for p in logs:
        if p.exists():
            lines = p.read_text(errors="replace").splitlines()[-n:]
            parts.append(f"--- {p.name}\n" + "\n".join(lines))
    return "\n".join(parts)
