"""Zenoh session factory and the shared transport flags (DESIGN.md §8, §9).

The only module of `swarm/` that imports zenoh. Every process builds its session with
`open_session(options_from_args(args))` inside a `with` block, so that callbacks never keep
Python from exiting (DESIGN.md §9).

Discovery on one machine (`local_options`): peer mode, multicast off, the world listens on
``tcp/127.0.0.1:<port>`` and every robot connects only to it and listens on
``tcp/127.0.0.1:0``. Robots still reach each other directly: zenoh's gossip scouting (enabled
by default in peer mode, ``scouting/gossip/enabled``) tells each new peer the locators of the
peers the world already knows, and it connects to them; once connected, robots keep exchanging
data even if the world goes away. With gossip disabled the world does not forward between
peers and robots do not hear each other (measured with eclipse-zenoh 1.10.2).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import random
import re
import socket
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from swarm.keys import validate_swarm_id

# Zenoh's TCP links linger up to 10 s when a peer vanishes (a cut link); with the default two
# receive threads that can stall every message of the process meanwhile. Four receive threads
# keep it flowing (measured in tests/lan; see docs/deployment.md). Zenoh reads it when its
# runtime starts, at the first session (not at import); set only when the user has not chosen
# otherwise.
RUNTIME_DEFAULT = "(rx: (worker_threads: 4))"
# The children of a local low-latency run (a small mesh on loopback, `launcher.up.local_env`):
# one runtime of four threads accepts, dials, polls and reads every link. A link is polled by
# the runtime that opened it, and read by the receive threads: each message on a link a
# process accepted woke the acceptor's thread first, and on a link it dialled (a robot's link
# to the world, which brings its sensors) a `net` thread, which then woke a receive thread
# (docs/decisions.md, "One runtime for a local run's links").
RUNTIME_LOCAL = "(net: (worker_threads: 4), acc: (handover: net), rx: (handover: net))"
# The user's own choice, which always wins (our default, inherited from a parent process of
# ours that imported this module, is none).
USER_RUNTIME = os.environ.get("ZENOH_RUNTIME")
if USER_RUNTIME == RUNTIME_DEFAULT:
    USER_RUNTIME = None
os.environ.setdefault("ZENOH_RUNTIME", RUNTIME_DEFAULT)

MODES = ("peer", "client", "router")
LEASE_MS_MIN = 100  # [ms] shorter leases make healthy links time out
LEASE_MS_MAX = 3_600_000  # [ms]

# <protocol>/<address>[?<metadata>][#<config>] (zenoh's endpoint syntax)
_ENDPOINT = re.compile(r"^(?P<proto>[a-z][a-z0-9-]*)/(?P<addr>[^?#]+)(\?[^#]*)?(#.*)?$")
_HOST_PORT_PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws"})
_HOST_PORT = re.compile(r"^(?P<host>\[[0-9A-Fa-f:.%a-zA-Z0-9]+\]|[^:\[\]]+):(?P<port>\d{1,5})$")


class TransportConfigError(ValueError):
    """Invalid transport options; the one-line message names the flag."""


class TransportError(RuntimeError):
    """A zenoh session could not be opened (for example: the listen port is taken)."""


@dataclass(frozen=True)
class ZenohOptions:
    """Transport options shared by every process (DESIGN.md §8).

    Empty `connect`/`listen` and None values leave the config file's (or zenoh's default)
    setting alone; `mode` is always applied.
    """

    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    swarm_id: str = "default"
    lease_ms: int | None = None  # [ms] transport/link/tx/lease: liveliness detection time
    multicast: bool | None = None  # scouting/multicast/enabled; None = zenoh default
    multicast_interface: str | None = None  # e.g. "127.0.0.1" for loopback (DESIGN.md §9)
    low_latency: bool = False  # Zenoh's low-latency unicast transport (LOW_LATENCY_KEYS)


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the shared zenoh flags to `parser` (read them back with `options_from_args`)."""
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable)",
    )
    g.add_argument(
        "--listen",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "--mode",
        choices=MODES,
        default=None,
        help="zenoh mode (default: the config file's, else peer)",
    )
    g.add_argument("--zenoh-config", metavar="FILE.json5", default=None, help="zenoh config file")
    g.add_argument(
        "--swarm-id",
        metavar="ID",
        default=None,
        help="swarm id (key prefix; default: 'default', or the scenario's for the world)",
    )
    g.add_argument(
        "--lease-ms",
        metavar="MS",
        type=int,
        default=None,
        help="transport lease [ms]: how fast a frozen or cut-off process is declared lost",
    )
    g.add_argument(
        "--no-multicast", action="store_true", default=False, help="disable multicast scouting"
    )
    g.add_argument(
        "--multicast-interface",
        metavar="IFACE",
        default=None,
        help="interface for multicast scouting (127.0.0.1 for loopback)",
    )
    g.add_argument(
        "--low-latency",
        action="store_true",
        default=False,
        help="Zenoh's low-latency transport, as swarm up runs on one machine (no batching, "
        "no QoS; puts above LOW_LATENCY_MAX_PUT_B may be lost)",
    )


def _one_line(e: BaseException) -> str:
    """A zenoh error as one line, without the Rust source location."""
    text = str(e)
    loc = re.search(r"-->\s*(\d+):(\d+)", text)  # json5 syntax error (pest)
    msg = re.search(r"^\s*=\s*(.+)$", text, re.MULTILINE)
    if loc and msg:
        text = f"line {loc.group(1)}, column {loc.group(2)}: {msg.group(1)}"
    serde = re.search(r'msg: "(.*?)", location: Some\(Location \{ line: (\d+), column: (\d+)', text)
    if serde:  # serde error: unknown field, wrong value...
        text = f"line {serde.group(2)}, column {serde.group(3)}: {serde.group(1)}"
    text = re.sub(r"\s+at\s+\S+\.rs:\d+\.?", "", text)
    text = " ".join(text.split())
    return text if len(text) <= 160 else text[:157] + "..."


def validate_endpoint(endpoint: object, flag: str) -> str:
    """Return `endpoint` if it is a zenoh endpoint like tcp/127.0.0.1:7447, else raise."""
    hint = "expected <protocol>/<address>, e.g. tcp/127.0.0.1:7447"
    if not isinstance(endpoint, str) or not endpoint:
        raise TransportConfigError(f"{flag}: invalid endpoint {endpoint!r}: {hint}")
    m = _ENDPOINT.match(endpoint)
    if not m:
        raise TransportConfigError(f"{flag}: invalid endpoint {endpoint!r}: {hint}")
    if m["proto"] in _HOST_PORT_PROTOCOLS:
        hp = _HOST_PORT.match(m["addr"])
        if not hp:
            raise TransportConfigError(
                f"{flag}: invalid endpoint {endpoint!r}: expected {m['proto']}/<host>:<port>"
            )
        if int(hp["port"]) > 65535:
            raise TransportConfigError(
                f"{flag}: invalid endpoint {endpoint!r}: port must be 0..65535"
            )
    try:  # zenoh's own parser has the last word
        zenoh.Config().insert_json5("connect/endpoints", json.dumps([endpoint]))
    except zenoh.ZError as e:
        raise TransportConfigError(
            f"{flag}: invalid endpoint {endpoint!r}: {_one_line(e)}"
        ) from None
    return endpoint


def _load_config_file(path: str) -> zenoh.Config:
    if not os.path.isfile(path):
        raise TransportConfigError(f"--zenoh-config: no such file: {path}")
    try:
        return zenoh.Config.from_file(path)
    except zenoh.ZError as e:
        raise TransportConfigError(f"--zenoh-config {path}: {_one_line(e)}") from None


def options_from_args(args: argparse.Namespace) -> ZenohOptions:
    """Validated `ZenohOptions` from flags added by `add_zenoh_arguments`.

    Raises TransportConfigError with a one-line message naming the flag.
    """
    config_file = getattr(args, "zenoh_config", None)
    mode = getattr(args, "mode", None)
    if config_file is not None:
        conf = _load_config_file(config_file)
        if mode is None:
            mode = json.loads(conf.get_json("mode")) or "peer"
    mode = mode or "peer"
    if mode not in MODES:
        raise TransportConfigError(f"--mode: expected one of {', '.join(MODES)}, got {mode!r}")
    connect = tuple(validate_endpoint(e, "--connect") for e in getattr(args, "connect", []) or [])
    listen = tuple(validate_endpoint(e, "--listen") for e in getattr(args, "listen", []) or [])
    swarm_id = getattr(args, "swarm_id", None)
    if swarm_id is None:
        swarm_id = "default"
    try:
        validate_swarm_id(swarm_id)
    except ValueError as e:
        raise TransportConfigError(f"--swarm-id: {e}") from None
    lease_ms = getattr(args, "lease_ms", None)
    if lease_ms is not None and (
        isinstance(lease_ms, bool)
        or not isinstance(lease_ms, int)
        or not LEASE_MS_MIN <= lease_ms <= LEASE_MS_MAX
    ):
        raise TransportConfigError(
            f"--lease-ms: expected an integer in {LEASE_MS_MIN}..{LEASE_MS_MAX} [ms], "
            f"got {lease_ms!r}"
        )
    no_multicast = bool(getattr(args, "no_multicast", False))
    iface = getattr(args, "multicast_interface", None)
    if iface is not None and (not isinstance(iface, str) or not iface.strip()):
        raise TransportConfigError(f"--multicast-interface: expected an interface, got {iface!r}")
    if no_multicast and iface is not None:
        raise TransportConfigError(
            "--multicast-interface: makes no sense together with --no-multicast"
        )
    return ZenohOptions(
        mode=mode,
        connect=connect,
        listen=listen,
        config_file=config_file,
        swarm_id=swarm_id,
        lease_ms=lease_ms,
        multicast=False if no_multicast else None,
        multicast_interface=iface,
        low_latency=bool(getattr(args, "low_latency", False)),
    )


# Of two peers that discover each other, only the one with the greater Zenoh ID dials. With
# Zenoh's default both dial at once, and the two links of one session carried declarations and
# data out of order: after a healed link, samples were dropped ("unknown scope") or handed to
# the subscriber of another key (tests/lan; docs/decisions.md).
PEER_DIAL_STRATEGY = {"peer": {"to_router": "always", "to_peer": "greater-zid"}}
AUTOCONNECT_STRATEGY_KEYS = (
    "scouting/multicast/autoconnect_strategy",
    "scouting/gossip/autoconnect_strategy",
)


# Zenoh's low-latency unicast transport: each put goes out on its own, without the batching
# and the per-priority queues of the default one (QoS must be off with it). `swarm up` uses it
# on one machine (docs/decisions.md). A peer without it still talks to one with it.
LOW_LATENCY_KEYS = (
    ("transport/unicast/lowlatency", True),
    ("transport/unicast/qos/enabled", False),
)
# It silently lost the first put above ~48 kB (eclipse-zenoh 1.10.2; tests/integration/
# test_transport.py): a run uses it only while its largest put (a robot's sensors, 4 bytes a
# lidar beam) stays below this.
LOW_LATENCY_MAX_PUT_B = 32 * 1024
# With it, a mesh of 50 peers on one host never formed (2 of 2 start-ups: 30 robots' tokens
# unseen after 120 s; benchmarks/bench_scale.py), where the default transport formed it; 10
# and 25 peers formed with either then; later 25 peers failed to come up in 1 of 6 start-ups
# with it (two robots' tokens never seen), and in 0 of 4 with the default transport. A run
# uses it only up to this many robots.
LOW_LATENCY_MAX_ROBOTS = 10


def make_config(opts: ZenohOptions) -> zenoh.Config:
    """zenoh.Config: the config file (if any), then the explicit options on top.

    Keys: mode, connect/endpoints, listen/endpoints, scouting/multicast/enabled,
    scouting/multicast/interface, transport/link/tx/lease [ms], LOW_LATENCY_KEYS with
    `low_latency`. The autoconnect strategies (AUTOCONNECT_STRATEGY_KEYS) are
    PEER_DIAL_STRATEGY unless the file sets them.
    """
    conf = _load_config_file(opts.config_file) if opts.config_file else zenoh.Config()
    for key in AUTOCONNECT_STRATEGY_KEYS:
        if json.loads(conf.get_json(key)) is None:
            conf.insert_json5(key, json.dumps(PEER_DIAL_STRATEGY))
    if opts.low_latency:
        for key, value in LOW_LATENCY_KEYS:
            conf.insert_json5(key, json.dumps(value))
    settings: list[tuple[str, str, object]] = [("mode", "--mode", opts.mode)]
    if opts.connect:
        settings.append(("connect/endpoints", "--connect", list(opts.connect)))
    if opts.listen:
        settings.append(("listen/endpoints", "--listen", list(opts.listen)))
    if opts.multicast is not None:
        settings.append(("scouting/multicast/enabled", "--no-multicast", opts.multicast))
    if opts.multicast_interface is not None:
        settings.append(
            ("scouting/multicast/interface", "--multicast-interface", opts.multicast_interface)
        )
    if opts.lease_ms is not None:
        settings.append(("transport/link/tx/lease", "--lease-ms", opts.lease_ms))
    for key, flag, value in settings:
        try:
            conf.insert_json5(key, json.dumps(value))
        except zenoh.ZError as e:
            raise TransportConfigError(
                f"{flag}: {value!r} rejected by zenoh: {_one_line(e)}"
            ) from None
    return conf


def open_session(opts: ZenohOptions) -> zenoh.Session:
    """Open a zenoh session; use it as ``with open_session(opts) as session:``.

    Raises TransportConfigError for bad options, TransportError when zenoh cannot open.
    """
    conf = make_config(opts)
    zenoh.try_init_log_from_env()  # RUST_LOG=zenoh=debug and the like: Zenoh's own log
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        raise TransportError(
            f"cannot open zenoh session (mode {opts.mode}, listen {list(opts.listen)}, "
            f"connect {list(opts.connect)}): {_one_line(e)}"
        ) from None


LOCAL_CONNECT_RETRY = "retry_period_init_ms=50;retry_period_max_ms=1000"


def local_connect_endpoint(port: int) -> str:
    """tcp/127.0.0.1:<port> to connect to, retried every 50 ms at first (then 100, 200... up
    to 1 s) while nothing listens there yet.

    On one machine the world and the robots start together, and a robot is often ready a
    moment before the world listens. zenoh's default retry (1 s, then 2 s, then 4 s) then kept
    every such robot from the world, so from its mission, for a second or more.
    """
    return f"tcp/127.0.0.1:{int(port)}#{LOCAL_CONNECT_RETRY}"


LOCAL_LISTEN = "tcp/127.0.0.1:0"  # a local robot's own endpoint: loopback, any free port


def local_robot_args(port: int) -> list[str]:
    """The Zenoh flags of `swarm robot` in a local run whose world listens on `port`: connect
    to it, and listen on loopback only.

    Without `--listen` a peer takes Zenoh's default, ``tcp/[::]:0``: it listens on every
    interface of the host, and gossip hands all of its addresses to the other peers, which
    then link to it over the host's external ones (seen in the robots' Zenoh log).
    """
    return ["--connect", local_connect_endpoint(port), "--listen", LOCAL_LISTEN]


def local_options(
    port: int,
    *,
    listen: bool,
    swarm_id: str = "default",
    lease_ms: int = 1000,
    low_latency: bool = True,
) -> ZenohOptions:
    """Options of `swarm up` on one machine (loopback only, no multicast, no router).

    The world (`listen=True`) listens on tcp/127.0.0.1:<port>; a robot connects to it and
    listens on an ephemeral loopback port, which gossip scouting hands to the other robots.
    With `low_latency` (swarm up's choice when its puts are small enough: LOW_LATENCY_MAX_PUT_B)
    the sessions use Zenoh's low-latency transport.
    """
    endpoint = f"tcp/127.0.0.1:{int(port)}"
    return ZenohOptions(
        mode="peer",
        connect=() if listen else (local_connect_endpoint(port),),
        listen=(endpoint,) if listen else (LOCAL_LISTEN,),
        swarm_id=validate_swarm_id(swarm_id),
        lease_ms=lease_ms,
        multicast=False,
        low_latency=low_latency,
    )


EPHEMERAL_RANGE_FILE = "/proc/sys/net/ipv4/ip_local_port_range"
LISTEN_PORT_FLOOR = 10000  # below the ephemeral range, but clear of well-known services
LISTEN_PORT_TRIES = 50


def ephemeral_port_range() -> tuple[int, int] | None:
    """The ports the kernel hands out for port 0 and outgoing connections (Linux), or None."""
    try:
        with open(EPHEMERAL_RANGE_FILE) as f:
            lo, hi = (int(x) for x in f.read().split())
    except (OSError, ValueError):
        return None
    return lo, hi


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago, for a process to listen on soon.

    Taken below the kernel's ephemeral range where there is room: a port from that range (port
    0's answer) could be handed to another process's outgoing connection or `:0` listener
    before ours binds it, and the world then failed to open its session (seen in `make
    test`). Falls back to port 0's answer."""
    rng = ephemeral_port_range()
    if rng is not None and rng[0] > LISTEN_PORT_FLOOR + 1:
        for _ in range(LISTEN_PORT_TRIES):
            port = random.randrange(LISTEN_PORT_FLOOR, rng[0])
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                try:
                    s.bind(("127.0.0.1", port))
                except OSError:
                    continue
                return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


_KEEPS_STATE = threading.local()  # a thread state's own: set once it is kept
_CAN_KEEP_STATE = sys.implementation.name == "cpython" and hasattr(ctypes, "pythonapi")


def keep_thread_state() -> None:
    """Keep the calling (Zenoh) thread's Python thread state after this callback returns.

    zenoh-python enters Python from its threads through PyGILState_Ensure and leaves through
    PyGILState_Release. A thread Python did not start has no thread state of its own, so each
    callback made one, with a fresh frame stack (a new mapping: a page fault), and freed it on
    return: per message 25-55 µs more CPU on this machine (a subscriber's callbacks at 2 kHz,
    `docs/decisions.md`), on every command the world receives and every tick a robot runs.
    One Ensure of our own, never released, keeps the count above zero: the thread's next
    callbacks find their state. It lasts as long as the thread, a few dozen states per
    process. `_KEEPS_STATE` lives in the thread state itself, so a thread that comes after
    one that ended (and may reuse its id) is seen as new."""
    if _CAN_KEEP_STATE and not getattr(_KEEPS_STATE, "kept", False):
        ctypes.pythonapi.PyGILState_Ensure()
        _KEEPS_STATE.kept = True


def direct(callback: Callable[[Any], Any]) -> zenoh.handlers.Callback:
    """A callback run on the Zenoh thread that received the message.

    zenoh-python's default hands every sample to a Python thread of its own first (one more
    wake-up and GIL hand-off per message). Our callbacks decode, check and enqueue, except a
    robot's sensors, whose callback runs the robot's whole tick (`agents.robot.TickHandOff`).
    Never wait in one for another message: the link it came on is not read meanwhile. The
    thread keeps its Python thread state between callbacks (`keep_thread_state`).
    """

    def on_sample(sample: Any) -> Any:
        keep_thread_state()
        return callback(sample)

    return zenoh.handlers.Callback(on_sample, indirect=False)
