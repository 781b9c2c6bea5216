"""`swarm router`: a Zenoh session in router mode, for deployments beyond one LAN (DESIGN.md §1).

Robots and the world connect to it (client mode, or peer mode with a `--connect` to it); it
forwards their traffic between networks. On real sites the same configuration
(deploy/zenoh/router.json5) runs in `zenohd`: this command is Zenoh's own router, not a relay
of ours. It runs until SIGTERM or SIGINT and then closes its session.

    swarm router --listen tcp/10.0.1.1:7447 --listen tcp/10.0.2.1:7447 [--lease-ms 1000]
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
import threading
from collections.abc import Sequence

from swarm.transport import (
    TransportConfigError,
    TransportError,
    ZenohOptions,
    add_zenoh_arguments,
    open_session,
    options_from_args,
)

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def router_options(args: argparse.Namespace) -> ZenohOptions:
    """Validated options of `swarm router`: the shared zenoh flags, mode forced to router.

    Raises TransportConfigError when --mode (or the config file's mode) asks for another mode.
    """
    mode = getattr(args, "mode", None)
    if mode not in (None, "router"):
        raise TransportConfigError(f"--mode: swarm router always runs in router mode, got {mode!r}")
    opts = options_from_args(args)
    if opts.mode != "router" and mode is None and opts.config_file is not None:
        raise TransportConfigError(
            f"--zenoh-config {opts.config_file}: mode is {opts.mode!r}; swarm router needs "
            '"router" (or no mode) in the file'
        )
    return dataclasses.replace(opts, mode="router")


def run_router(opts: ZenohOptions, stop: threading.Event | None = None) -> int:
    """Serve as a Zenoh router until SIGTERM/SIGINT (or `stop` is set); 0 on a clean stop."""
    stop = stop or threading.Event()

    def handler(_signum: int, _frame: object) -> None:
        stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)
    try:
        with open_session(opts) as session:
            listen = ", ".join(opts.listen) or "the config file's endpoints"
            print(f"swarm router {session.zid()}: listening on {listen}", flush=True)
            while not stop.wait(0.2):
                pass
    except TransportConfigError as err:
        print(f"swarm router: {err}", file=sys.stderr)
        return EXIT_USAGE
    except TransportError as err:
        print(f"swarm router: {err}", file=sys.stderr)
        return EXIT_FAILED
    print("swarm router: stopped", flush=True)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm router", description="A Zenoh router joining robots and world across networks."
    )
    add_zenoh_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m launcher.router ...`, the same as `swarm router ...`."""
    args = build_parser().parse_args(argv)
    try:
        opts = router_options(args)
    except TransportConfigError as err:
        print(f"swarm router: {err}", file=sys.stderr)
        return EXIT_USAGE
    return run_router(opts)


if __name__ == "__main__":
    sys.exit(main())
