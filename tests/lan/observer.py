"""A passive Zenoh peer for the LAN tests: writes what it hears, with wall-clock times, as JSONL.

    python -m tests.lan.observer OUT.jsonl [zenoh options]

Lines: {"w": wall time (time.time()), "k": kind, ...} with kind
  "ready"                          the session is open and subscribed
  "clock"  t                       world clock, at most every 0.2 s of wall time
  "event"  t, source, kind, text   every EventMsg
  "formation" t, epoch, leader     every FormationMsg
  "pose"   nrid, t, role, epoch    every PoseMsg
  "alive"  nrid, up                liveliness tokens of the robots
It declares no liveliness token, so robots never count it as one of them. SIGTERM/SIGINT end
it with the session closed.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

import zenoh

from swarm.keys import Keys, nrid_from_key
from swarm.messages import (
    ClockMsg,
    DecodeError,
    EventMsg,
    FormationMsg,
    PoseMsg,
    decode,
)
from swarm.transport import add_zenoh_arguments, open_session, options_from_args

CLOCK_EVERY_S = 0.2  # [s] wall clock between two "clock" lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="observer")
    parser.add_argument("out")
    add_zenoh_arguments(parser)
    args = parser.parse_args(argv)
    opts = options_from_args(args)
    keys = Keys(opts.swarm_id)
    stop = threading.Event()
    lock = threading.Lock()
    last_clock = [0.0]

    def handler(_s: int, _f: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    with open(args.out, "a", buffering=1) as fh:

        def write(line_kind: str, /, **fields: object) -> None:
            line = json.dumps({"w": time.time(), "k": line_kind, **fields})
            with lock:
                fh.write(line + "\n")

        def on_clock(sample: zenoh.Sample) -> None:
            now = time.monotonic()
            if now - last_clock[0] < CLOCK_EVERY_S:
                return
            last_clock[0] = now
            try:
                msg = decode(ClockMsg, sample.payload.to_bytes())
            except DecodeError:
                return
            write("clock", t=msg.t)

        def on_event(sample: zenoh.Sample) -> None:
            try:
                m = decode(EventMsg, sample.payload.to_bytes())
            except DecodeError:
                return
            write("event", t=m.t, source=m.source, kind=m.kind, text=m.text)

        def on_formation(sample: zenoh.Sample) -> None:
            try:
                m = decode(FormationMsg, sample.payload.to_bytes())
            except DecodeError:
                return
            write("formation", t=m.t, epoch=m.epoch, leader=m.leader)

        def on_pose(sample: zenoh.Sample) -> None:
            try:
                m = decode(PoseMsg, sample.payload.to_bytes())
            except DecodeError:
                return
            write("pose", nrid=m.nrid, t=m.t, role=m.role, epoch=m.epoch)

        def on_alive(sample: zenoh.Sample) -> None:
            nrid = nrid_from_key(str(sample.key_expr))
            write("alive", nrid=nrid, up=sample.kind != zenoh.SampleKind.DELETE)

        with open_session(opts) as session:
            entities = [
                session.declare_subscriber(keys.clock, on_clock),
                session.declare_subscriber(keys.events, on_event),
                session.declare_subscriber(keys.formation, on_formation),
                session.declare_subscriber(keys.all_poses, on_pose),
                session.liveliness().declare_subscriber(keys.all_alive, on_alive, history=True),
            ]
            write("ready")
            try:
                while not stop.wait(0.1):
                    pass
            finally:
                for ent in entities:
                    ent.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main())
