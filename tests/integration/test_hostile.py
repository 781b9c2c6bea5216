"""A rogue on an open network floods every key of a running mission (issue 6).

The rogue is this module run as a program (`rogue_main`): its own Zenoh session, connected to
the world's endpoint read from the run folder's launcher.json. For the length of the mission it
publishes, on every key of the swarm, garbage bytes, truncated msgpack, wrong-schema maps, NaN
poses, absurd matrices, replayed old messages and well-formed messages that are wrong in a way
the receivers can check without credentials (see `swarm.guard`); it answers the mission and
formation queries with garbage (as a "complete" queryable, the one zenoh's default query target
would pick alone) and asks for the mission itself. The mission must still succeed with zero
collisions, and the counters (the world's report, every robot's counters) must show the floods.

NOT in the flood, on purpose: well-formed forgeries nobody can detect without credentials. A
formation state from a live leader nRID with the mission's goal and robots and an epoch a little
higher than the current one would be obeyed; a cmd with the current tick for a live robot would
be applied by the world; sensors with the next tick would be integrated; poses under a copied
source id with higher seqs would hijack that nRID's pose stream; a well-formed mission reply,
truth or event would be believed. Those are what the secure profile (TLS + access control)
fixes; `swarm.guard.OPEN_NETWORK_LIMITS` lists them. Every forged message below is built to
fail a check: far-future or past ticks, foreign nRIDs, wrong goals, leaders without a token,
absurd epochs, poses from a second publisher.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
# [s] wall: the whole `swarm up` under the flood, at most. A bound, not a speed check: on
# this VM's slow days the flooded lockstep paper-fig16 alone took 55-64 s.
MISSION_TIMEOUT_S = 150.0
ROGUE_MAX_S = 45.0  # [s] wall: the rogue gives up on its own after this
ROGUE_RATE = 1500  # [msg/s] at most
# The flooded mission runs in lockstep and on a realtime clock at 10x, where a late command
# still steers a robot. In lockstep it runs as fast as the machine goes, so the flood lasts as
# long as the mission: paper-fig16 (~20 s of wall under the flood here; open-field's ~2 s left
# some robot without one kind of forgery in about 1 run in 40). On the realtime clock
# open-field takes 6 s on any machine, so only there is the flood's size checked: FLOOD_MIN
# messages, a third of what ROGUE_RATE allows in that time.
CLOCKS = {
    "lockstep": ["--scenario", "paper-fig16"],
    "realtime": ["--scenario", "open-field", "--realtime", "--speed", "10"],
}
FLOOD_MIN = 3000
LAUNCHER_WAIT_S = 15.0  # [s] for launcher.json
LINK_WAIT_S = 10.0  # [s] at most, for the rogue to hear every robot before it floods
# Columns of the rogue's deep-chain matrix: far more robots than a mission has, yet its put
# stays below LOW_LATENCY_MAX_PUT_B. Zenoh's low-latency transport has no fragmentation
# (eclipse-zenoh/zenoh#1087): a larger put is lost and closes the sender's link, here the
# rogue's link to every robot at once. Gossip made them again, but in about 1 run in 8 not
# one of them, and that robot heard (almost) nothing of the flood (docs/decisions.md).
DEEP_CHAIN = 1000
FOREIGN = 42  # an nRID outside the mission; the rogue holds its liveliness token
NO_TOKEN = 9  # an nRID outside the mission without a token


# -- the rogue (runs in its own process) -------------------------------------------------------


class _Capture:
    """What the rogue overhears, to replay later."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.poses: dict[int, list[tuple[bytes, object]]] = {}  # nrid -> [(payload, source)]
        self.pose_count: dict[int, int] = {}
        self.sensors: dict[int, list[tuple[int, bytes]]] = {}  # nrid -> [(tick, payload)]
        self.cmds: list[tuple[int, bytes]] = []
        self.formations: list[bytes] = []
        self.tick = 0

    def keep(self, rows: list, item: object, cap: int = 200) -> None:
        rows.append(item)
        if len(rows) > cap:
            del rows[: len(rows) - cap]


def _mutations(template: dict, rng: random.Random) -> bytes:
    """A wrong-schema variant of a valid message map."""
    m = dict(template)
    k = rng.randrange(9)
    keys = [x for x in m if x not in ("v", "type")]
    if k == 0:
        m["v"] = rng.choice([0, 2, 99, "1", None, 1.0])
    elif k == 1:
        m["type"] = rng.choice(["pose", "cmd", "sensors", "formation", "clock", "x", 7])
    elif k == 2 and keys:
        del m[rng.choice(keys)]
    elif k == 3 and keys:
        m[rng.choice(keys)] = rng.choice(["x", None, [], {}, True, b"\x00", -(2**63), 2**64 - 1])
    elif k == 4 and keys:
        m[rng.choice(keys)] = rng.choice([math.nan, math.inf, -math.inf])
    elif k == 5:
        return msgpack.packb(list(m.values()), use_bin_type=True)
    elif k == 6:
        return msgpack.packb({1: 2, b"k": "v"}, use_bin_type=True)
    elif k == 7:
        return msgpack.packb(rng.choice([None, 3, "pose", [1, 2], 1.5]), use_bin_type=True)
    else:
        m["nrid"] = rng.choice([0, -1, 65536, 2**40, "1"])
    return msgpack.packb(m, use_bin_type=True, strict_types=False)


def rogue_main(argv: list[str]) -> int:
    """rogue ENDPOINT RUN_DIR SWARM_ID: flood until RUN_DIR/report.json exists; print counts."""
    import zenoh

    from swarm.formation import library_shape
    from swarm.keys import Keys
    from swarm.messages import (
        ClockMsg,
        CmdMsg,
        DecodeError,
        EventMsg,
        FormationMsg,
        MissionMsg,
        PoseMsg,
        SensorsMsg,
        TruthMsg,
        decode,
        encode,
    )
    from swarm.transport import LOW_LATENCY_MAX_PUT_B, local_options, open_session

    endpoint, run_dir, swarm_id = argv[0], Path(argv[1]), argv[2]
    port = int(endpoint.rsplit(":", 1)[1])
    keys = Keys(swarm_id)
    rng = random.Random(6)
    cap = _Capture()
    sent: dict[str, int] = {}
    deadline = time.monotonic() + ROGUE_MAX_S
    opts = local_options(port, listen=False, swarm_id=swarm_id)
    with open_session(opts) as session:

        def garbage_reply(q) -> None:
            with contextlib.suppress(Exception):
                q.reply(q.key_expr, bytes(rng.randrange(256) for _ in range(rng.randrange(64))))

        # first: answer the robots' queries with garbage, as the only "complete" queryable
        queryables = [
            session.declare_queryable(keys.mission, garbage_reply, complete=True),
            session.declare_queryable(keys.formation, garbage_reply, complete=True),
        ]
        # -- learn the mission, like any attacker could ------------------------------------------
        mission = None
        while mission is None and time.monotonic() < deadline:
            for reply in session.get(
                keys.mission,
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=1.0,
            ):
                if reply.ok is not None:
                    with contextlib.suppress(Exception):
                        mission = decode(MissionMsg, reply.ok.payload.to_bytes()).mission
            if (run_dir / "report.json").exists():
                return 1
        if mission is None:
            print(json.dumps({"error": "no mission"}))
            return 1
        nrids = list(mission.nrids)
        dt = mission.dt_s
        beams = mission.robot.lidar.beams
        goal = mission.goal

        def on_pose(s) -> None:
            try:
                msg = decode(PoseMsg, s.payload.to_bytes())
            except Exception:
                return
            with cap.lock:
                cap.keep(cap.poses.setdefault(msg.nrid, []), (s.payload.to_bytes(), s.source_info))
                cap.pose_count[msg.nrid] = cap.pose_count.get(msg.nrid, 0) + 1

        def on_sensors(s) -> None:
            try:
                msg = decode(SensorsMsg, s.payload.to_bytes())
            except Exception:
                return
            with cap.lock:
                cap.keep(cap.sensors.setdefault(msg.nrid, []), (msg.tick, s.payload.to_bytes()))

        def on_cmd(s) -> None:
            try:
                msg = decode(CmdMsg, s.payload.to_bytes())
            except Exception:
                return
            with cap.lock:
                cap.keep(cap.cmds, (msg.tick, s.payload.to_bytes()))

        def on_formation(s) -> None:
            try:
                decode(FormationMsg, s.payload.to_bytes())
            except Exception:
                return
            with cap.lock:
                cap.keep(cap.formations, s.payload.to_bytes())

        def on_clock(s) -> None:
            try:
                msg = decode(ClockMsg, s.payload.to_bytes())
            except Exception:
                return
            with cap.lock:
                cap.tick = max(cap.tick, msg.tick)

        remote = zenoh.Locality.REMOTE  # overhear the swarm, not our own forgeries
        subs = [
            *queryables,
            session.declare_subscriber(keys.all_poses, on_pose, allowed_origin=remote),
            session.declare_subscriber(
                f"{keys.prefix}/robot/*/sensors", on_sensors, allowed_origin=remote
            ),
            session.declare_subscriber(keys.all_cmds, on_cmd, allowed_origin=remote),
            session.declare_subscriber(keys.formation, on_formation, allowed_origin=remote),
            session.declare_subscriber(keys.clock, on_clock, allowed_origin=remote),
        ]
        token = session.liveliness().declare_token(keys.alive(FOREIGN))
        drop = zenoh.CongestionControl.DROP
        pubs: dict[str, zenoh.Publisher] = {}

        def put(key: str, payload: bytes, what: str, source_info=None) -> None:
            if len(payload) > LOW_LATENCY_MAX_PUT_B:  # it would close our links (DEEP_CHAIN)
                raise ValueError(f"{what}: a {len(payload)} B put")
            pub = pubs.get(key)
            if pub is None:
                pub = pubs[key] = session.declare_publisher(key, congestion_control=drop)
            if source_info is None:
                pub.put(payload)
            else:
                pub.put(payload, source_info=source_info)
            sent[what] = sent.get(what, 0) + 1

        # -- templates: valid messages to cut, mutate and falsify ---------------------------------
        ranges = np.full(beams, mission.robot.lidar.range_m, dtype=np.float32)
        pose_t = PoseMsg(nrids[0], 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, "follower", 1, 1, 0.0)
        real_matrix = library_shape("triangle", nrids, 1.3)
        form_t = FormationMsg(
            epoch=1, leader=nrids[0], sigma=0, rho=math.inf, d_max=math.inf, scale=1.0,
            matrix=real_matrix, shape="triangle", nominal=real_matrix, nominal_shape="triangle",
            spacing=1.3, waypoint=None, goal=goal, route=(), route_index=0, reason="rogue",
            t=0.0, stopped=False,
        )  # fmt: skip
        templates = {
            "pose": encode(pose_t),
            "cmd": encode(CmdMsg(nrids[0], 1, 1, 0.0, 0.0)),
            "sensors": encode(SensorsMsg(nrids[0], 1, dt, 0, 0, ranges, 0, 0)),
            "formation": encode(form_t),
            "clock": encode(ClockMsg(1, dt, dt, "lockstep")),
            "truth": encode(
                TruthMsg(1, dt, tuple(nrids), np.zeros((len(nrids), 3)), (True,) * len(nrids), 0, 0)
            ),
            "event": encode(EventMsg(0.0, "rogue", "note", "x")),
        }
        maps = {k: msgpack.unpackb(v) for k, v in templates.items()}
        every_key = (
            [("pose", keys.pose(n)) for n in [*nrids, 7]]
            + [("cmd", keys.cmd(n)) for n in [*nrids, 7]]
            + [("sensors", keys.sensors(n)) for n in [*nrids, 7]]
            + [
                ("formation", keys.formation),
                ("clock", keys.clock),
                ("truth", keys.truth),
                ("event", keys.events),
            ]
        )

        # Every publisher first, then the flood once each robot's link to us is up (its pose
        # heard; gossip forms the links after we join) or LINK_WAIT_S is over: a flood of
        # data and publisher declarations while the links were forming left one robot's link
        # with a trickle for the whole run, in about 1 run in 20 (docs/decisions.md).
        for _, key in every_key:
            pubs[key] = session.declare_publisher(key, congestion_control=drop)
        waited_from = time.monotonic()
        links_by = waited_from + LINK_WAIT_S
        while time.monotonic() < links_by:
            with cap.lock:
                if all(cap.pose_count.get(n, 0) > 0 for n in nrids):
                    break
            time.sleep(0.01)  # polling what the subscriber heard, with a deadline

        def heard() -> str:
            with cap.lock:
                return json.dumps({n: cap.pose_count.get(n, 0) for n in nrids})

        waited = time.monotonic() - waited_from
        print(f"rogue: flood after {waited:.2f} s; poses heard {heard()}", file=sys.stderr)

        classes = {
            "pose": PoseMsg,
            "cmd": CmdMsg,
            "sensors": SensorsMsg,
            "formation": FormationMsg,
            "clock": ClockMsg,
            "truth": TruthMsg,
            "event": EventMsg,
        }

        def put_malformed(kind: str, key: str, payload: bytes, what: str) -> None:
            """Only what the key's decoder rejects: a mutation that happens to be valid would
            be an undetectable forgery (see the module docstring); it is not sent."""
            try:
                decode(classes[kind], payload)
            except DecodeError:
                put(key, payload, what)
                return
            sent["skipped_valid"] = sent.get("skipped_valid", 0) + 1

        def malformed() -> None:
            kind, key = rng.choice(every_key)
            k = rng.randrange(4)
            if k == 0:
                payload = bytes(rng.randrange(256) for _ in range(rng.randrange(300)))
                put_malformed(kind, key, payload, "garbage")
            elif k == 1:
                full = templates[kind]
                put_malformed(kind, key, full[: rng.randrange(len(full))], "truncated")
            elif k == 2:
                put_malformed(kind, key, _mutations(maps[kind], rng), "wrong_schema")
            else:  # a valid message of another type on this key
                other = rng.choice([k2 for k2 in templates if k2 != kind])
                put_malformed(kind, key, templates[other], "wrong_type")

        def nan_pose() -> None:
            n = rng.choice(nrids)
            m = dict(maps["pose"], nrid=n)
            m[rng.choice(["x", "y", "theta", "vel", "omega", "t"])] = rng.choice(
                [math.nan, math.inf, -math.inf]
            )
            put_malformed("pose", keys.pose(n), msgpack.packb(m), "nan_pose")

        def absurd_matrix() -> None:
            m = dict(maps["formation"], epoch=rng.randrange(1, 2**62))
            cols = [list(c) for c in m["matrix"]]
            k = rng.randrange(6)
            if k == 0:  # a cycle: 1 follows 2, 2 follows 1
                cols = [[1, 2, 1.0, 3.0], [2, 1, 1.0, 3.0], [3, 0, 0.0, 0.0]]
            elif k == 1:  # duplicate nRIDs
                cols = [[1, 0, 0.0, 0.0], [2, 1, 1.0, 3.0], [2, 1, 1.0, 3.0]]
            elif k == 2:
                cols[1][2] = math.nan
            elif k == 3:
                cols[1][2] = -5.0
            elif k == 4:
                cols = [[j + 1, j, 1.0, 3.14] for j in range(DEEP_CHAIN)]  # no root, or deep
                cols[0] = [1, 0, 0.0, 0.0]
                cols[5][1] = 77777  # leader out of range
            else:
                cols[1][1] = 99  # leads to a missing column
            m["matrix" if rng.random() < 0.5 else "nominal"] = cols
            put_malformed("formation", keys.formation, msgpack.packb(m), "absurd_matrix")

        def bad_pose() -> None:
            n = rng.choice(nrids)
            with cap.lock:
                seen = cap.pose_count.get(n, 0)
                old = cap.poses.get(n, [])[:-30]
            k = rng.randrange(5)
            seq = rng.randrange(1, 2**40)
            forged = PoseMsg(n, seq, 0.0, 50.0, -50.0, 1.0, 0.3, 0.1, "follower", 1, 1, 0.0)
            if k == 0:  # another nRID's pose on this key
                other = rng.choice([m for m in nrids if m != n])
                put(keys.pose(n), encode(PoseMsg(other, *list(vars(forged).values())[1:])), "pose")
            elif k == 1:  # an nRID outside the mission
                put(keys.pose(7), encode(PoseMsg(7, *list(vars(forged).values())[1:])), "pose")
            elif k == 2:  # absurd twist
                bad = PoseMsg(n, seq, 0.0, 0.0, 0.0, 0.0, 1e6, -1e6, "leader", 0, 1, 0.0)
                put(keys.pose(n), encode(bad), "pose")
            elif k == 3 and seen >= 50:  # a second publisher (after every robot heard the first)
                si = zenoh.SourceInfo(pubs[keys.pose(n)].id, 7) if keys.pose(n) in pubs else None
                put(keys.pose(n), encode(forged), "pose_second_publisher", si)
            elif k == 4 and old:  # a replay with the real source id and an old seq
                payload, source = rng.choice(old)
                put(keys.pose(n), payload, "pose_replay", source)

        def bad_sensors() -> None:
            n = rng.choice(nrids)
            with cap.lock:
                now = cap.tick
                old = [p for t, p in cap.sensors.get(n, []) if t <= now - 5]
            k = rng.randrange(5)
            far = 10**9 + rng.randrange(10**9)
            if k == 0:  # for another nRID
                other = rng.choice([m for m in nrids if m != n])
                msg = SensorsMsg(other, now + 1, (now + 1) * dt, 0, 0, ranges, 0, 0)
                put(keys.sensors(n), encode(msg), "sensors")
            elif k == 1:  # a tick far ahead (consistent t)
                msg = SensorsMsg(n, far, far * dt, 0, 0, ranges, 0, 0)
                put(keys.sensors(n), encode(msg), "sensors")
            elif k == 2:  # t that is not tick * dt
                msg = SensorsMsg(n, now + 1, (now + 1) * dt + 7.0, 0, 0, ranges, 0, 0)
                put(keys.sensors(n), encode(msg), "sensors")
            elif k == 3:  # encoders beyond the wheel limit, or a scan of the wrong size
                msg = (
                    SensorsMsg(n, now + 1, (now + 1) * dt, 10**6, -(10**6), ranges, 0, 0)
                    if rng.random() < 0.5
                    else SensorsMsg(n, now + 1, (now + 1) * dt, 0, 0, ranges[:7], 0, 0)
                )
                put(keys.sensors(n), encode(msg), "sensors")
            elif old:  # a replay of an old tick
                put(keys.sensors(n), rng.choice(old), "sensors_replay")

        def bad_cmd() -> None:
            n = rng.choice(nrids)
            with cap.lock:
                now = cap.tick
                old = [p for t, p in cap.cmds if t <= now - 10]
            k = rng.randrange(4)
            if k == 0:  # for another nRID (right tick!) on this key
                other = rng.choice([m for m in nrids if m != n])
                put(keys.cmd(n), encode(CmdMsg(other, 1, now, 9.0, -9.0)), "cmd")
            elif k == 1:  # an nRID outside the mission
                put(keys.cmd(7), encode(CmdMsg(7, 1, now, 9.0, -9.0)), "cmd")
            elif k == 2:  # a tick far ahead
                far = 2**40 + rng.randrange(2**20)
                put(keys.cmd(n), encode(CmdMsg(n, 1, far, 9.0, 9.0)), "cmd")
            elif old:  # a replay of an old tick
                put(keys.cmd(n), rng.choice(old), "cmd_replay")

        def bad_formation() -> None:
            with cap.lock:
                real = list(cap.formations)
            k = rng.randrange(7)
            f = form_t
            if real:
                with contextlib.suppress(Exception):
                    f = decode(FormationMsg, real[-1])
            epoch = f.epoch + 1
            f = FormationMsg(**{**vars(f), "leader": rng.choice(nrids)})  # any live leader
            if k == 0:  # a leader without a liveliness token
                msg = FormationMsg(**{**vars(f), "leader": NO_TOKEN, "epoch": epoch})
            elif k == 1:  # a leader outside the mission (the rogue holds its token)
                msg = FormationMsg(**{**vars(f), "leader": FOREIGN, "epoch": epoch})
            elif k == 2:  # a robot outside the mission in the matrix
                m = library_shape("triangle", [*nrids[:-1], 99], 1.3)
                msg = FormationMsg(**{**vars(f), "matrix": m, "epoch": epoch})
            elif k == 3:  # somebody else's goal
                msg = FormationMsg(**{**vars(f), "goal": (-40.0, 40.0), "epoch": epoch})
            elif k == 4:  # an absurd epoch
                msg = FormationMsg(**{**vars(f), "epoch": rng.randrange(10**6, 2**62)})
            elif k == 5:  # from the future
                msg = FormationMsg(**{**vars(f), "t": f.t + 1e4})
            else:  # a replay of an old state: exact, or with its text changed
                if len(real) < 30:
                    return
                old = decode(FormationMsg, rng.choice(real[:-20]))
                if rng.random() < 0.5:
                    put(keys.formation, encode(old), "formation_replay")
                    return
                msg = FormationMsg(**{**vars(old), "reason": "replayed"})
            put(keys.formation, encode(msg), "formation")

        def query_mission() -> None:
            session.get(keys.mission, lambda _reply: None, timeout=0.5)
            sent["mission_query"] = sent.get("mission_query", 0) + 1

        actions = [
            (malformed, 6),
            (nan_pose, 1),
            (absurd_matrix, 1),
            (bad_pose, 2),
            (bad_sensors, 2),
            (bad_cmd, 1),
            (bad_formation, 2),
        ]
        pick = [a for a, w in actions for _ in range(w)]
        period = 1.0 / ROGUE_RATE
        next_at = time.monotonic()
        count = 0
        try:
            while time.monotonic() < deadline and not (run_dir / "report.json").exists():
                try:
                    rng.choice(pick)()
                except Exception as err:  # a bug of the rogue must not end the flood quietly
                    sent["rogue_error"] = sent.get("rogue_error", 0) + 1
                    print(f"rogue: {type(err).__name__}: {err}", file=sys.stderr)
                count += 1
                if count % 200 == 0:
                    query_mission()
                next_at += period
                pause = next_at - time.monotonic()
                if pause > 0:
                    time.sleep(pause)  # rate limit, not synchronisation
                elif pause < -1.0:
                    next_at = time.monotonic()
        finally:
            print(f"rogue: flood over; poses heard {heard()}", file=sys.stderr)
            token.undeclare()
            for s in subs:
                s.undeclare()
            for p in pubs.values():
                p.undeclare()
    print(json.dumps(sent, sort_keys=True))
    return 0


# -- the test ----------------------------------------------------------------------------------


def _wait_for_json(path: Path, timeout_s: float, proc: subprocess.Popen) -> dict:
    """The JSON object in `path`, once it is there and complete (bounded poll)."""
    deadline = time.monotonic() + timeout_s
    while True:
        with contextlib.suppress(OSError, ValueError):
            data = json.loads(path.read_text())
            if isinstance(data, dict):
                return data
        if proc.poll() is not None:
            raise AssertionError(f"`swarm up` exited with {proc.returncode} before {path.name}")
        if time.monotonic() > deadline:
            raise AssertionError(f"{path} did not appear within {timeout_s:.0f} s")
        time.sleep(0.05)  # polling a file with a deadline


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _end(proc: subprocess.Popen, grace_s: float = 10.0) -> None:
    """SIGTERM (the launcher ends its own children), then SIGKILL: only PIDs we started."""
    if proc.poll() is not None:
        return
    kids = _children(proc.pid)
    with contextlib.suppress(ProcessLookupError):
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        for pid in kids:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGKILL)  # the launcher starts each child as a group
        proc.kill()
        proc.wait(timeout=grace_s)


def _robot_counters(run: Path, nrids: list[int]) -> dict[int, dict[str, int]]:
    """Each robot's counters: its exit log line, else its newest "rejected" event."""
    out: dict[int, dict[str, int]] = {}
    for line in (run / "events.jsonl").read_text().splitlines():
        ev = json.loads(line)
        if ev["kind"] == "rejected" and ev["source"].startswith("robot/"):
            out[int(ev["source"].split("/")[1])] = json.loads(ev["text"])
    marker = "rejected messages: "
    for n in nrids:
        log = run / f"robot{n}.log"
        lines = [ln for ln in log.read_text().splitlines() if marker in ln] if log.exists() else []
        if lines:
            out[n] = json.loads(lines[-1].split(marker, 1)[1])
    return out


def _world_checks_formation_states(tmp: Path) -> bool:
    """Does the world reject a well-formed formation state whose leader holds no token? (It
    scores the run against the formation state it obeys: without that check a forged state
    would fail the mission, whatever the robots do.)"""
    from sim_world.scenario import load_scenario
    from sim_world.world import WorldConfig, WorldProcess
    from swarm.formation import library_shape
    from swarm.messages import FormationMsg, encode
    from swarm.transport import ZenohOptions

    sc = load_scenario("open-field")
    world = WorldProcess(WorldConfig(scenario=sc, out_dir=tmp, zenoh=ZenohOptions()))
    m = library_shape("triangle", list(sc.mission.nrids), 1.3)
    forged = FormationMsg(
        epoch=5, leader=9, sigma=0, rho=1.0, d_max=1.0, scale=1.0, matrix=m, shape="triangle",
        nominal=m, nominal_shape="triangle", spacing=1.3, waypoint=None, goal=sc.mission.goal,
        route=(), route_index=0, reason="", t=0.0, stopped=False,
    )  # fmt: skip

    class _Payload:
        def to_bytes(self) -> bytes:
            return encode(forged)

    class _Sample:
        payload = _Payload()

    world._on_formation(_Sample())  # no session: the callback alone
    return world.inbox.formation is None


@pytest.mark.timeout(90)
@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_mission_succeeds_under_a_flood_of_hostile_input(tmp_path: Path, clock: str) -> None:
    assert _world_checks_formation_states(tmp_path / "probe"), (
        "the world obeys a forged formation state: the run would be scored against it"
    )
    run = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    up = subprocess.Popen(
        [sys.executable, "-m", "launcher.cli", "up", "--out", str(run), "--quiet",
         *CLOCKS[clock]],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    rogue = None
    try:
        endpoint = _wait_for_json(run / "launcher.json", LAUNCHER_WAIT_S, up)["endpoint"]
        rogue = subprocess.Popen(
            [sys.executable, "-m", "tests.integration.test_hostile", endpoint, str(run), "default"],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL, start_new_session=True,
        )  # fmt: skip
        up_out, _ = up.communicate(timeout=MISSION_TIMEOUT_S)
        rogue_out, rogue_err = rogue.communicate(timeout=ROGUE_MAX_S + 15)
    finally:
        if rogue is not None and rogue.poll() is None:
            rogue.kill()
            rogue.wait(timeout=10)
        _end(up)
    assert rogue.returncode == 0, rogue_err.decode()[-2000:]
    for line in rogue_err.decode().splitlines():
        if line.startswith("rogue: flood"):
            print(line)  # its links, for -s / CI logs
    lines = [ln for ln in rogue_out.decode().splitlines() if ln.startswith("{")]
    assert lines, (rogue_out.decode()[-2000:], rogue_err.decode()[-2000:])
    sent = json.loads(lines[-1])
    report = json.loads((run / "report.json").read_text())
    detail = f"{up_out.decode()[-1500:]}\nreport: {json.dumps(report)[:1500]}\nsent: {sent}"
    assert sent.get("rogue_error", 0) == 0, rogue_err.decode()[-2000:]
    sent.pop("skipped_valid", None)
    if clock == "realtime":
        assert sum(sent.values()) >= FLOOD_MIN, detail
    for what in ("garbage", "truncated", "wrong_schema", "nan_pose", "absurd_matrix", "cmd"):
        assert sent.get(what, 0) > 0, (what, sent)

    # the mission is unharmed
    assert report["success"], detail
    assert report["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}, detail
    assert up.returncode == 0, detail

    # the world saw the floods on its keys
    world = report["rejected_messages"]
    for what in ("cmd", "formation", "event"):
        assert world.get(what, 0) > 0, (what, world)

    # and so did every robot, on every key it listens to
    nrids = [int(n) for n in report["robots"]]
    robots = _robot_counters(run, nrids)
    assert sorted(robots) == nrids, robots
    everyone = (
        "pose_malformed",
        "sensors_malformed",
        "formation_malformed",
        "pose_wrong_key",
        "pose_unknown_nrid",
        "pose_implausible",
        "pose_second_publisher",
        "sensors_wrong_nrid",
        "sensors_tick_jump",
        "sensors_bad_time",
        "sensors_implausible",
        "formation_leader_not_alive",
        "formation_unknown_leader",
        "formation_foreign_nrid",
        "formation_wrong_goal",
        "formation_epoch_jump",
        "formation_claims_me",
        "formation_future",
    )
    # A pose for an nRID outside the mission comes on that nRID's own key, and only a robot
    # that subscribes to every pose key hears it: the leader and the robot next in line (a
    # follower subscribes only to the poses it tracks, agents.robot.PoseMailboxes).
    hears_all = {e["nrid"] for e in report["leaders"]} | {sorted(nrids)[1]}
    for n, counts in robots.items():
        expected = [r for r in everyone if r != "pose_unknown_nrid" or n in hears_all]
        missing = [r for r in expected if counts.get(r, 0) == 0]
        assert not missing, (n, missing, counts, rogue_err.decode()[-1000:])
    seen = set().union(*robots.values())
    print(json.dumps({"sent": sent, "world": world, "robots": robots}))  # for -s / CI logs
    # (mission_malformed is a race with the robots' start: test_garbage_mission_replies_...)
    for what in ("pose_replay", "sensors_replay", "formation_replay"):
        assert what in seen, (what, robots)


def test_garbage_mission_replies_from_a_complete_queryable_do_not_starve_a_robot() -> None:
    """With zenoh's default query target a stranger's "complete" queryable is the only one
    asked: the robot asks every queryable, skips garbage, and refuses two different missions."""
    from agents.robot import RobotError, _Inbox, fetch_mission, query_all
    from sim_world.scenario import load_scenario
    from swarm.keys import Keys
    from swarm.messages import MissionMsg, encode
    from swarm.transport import free_tcp_port, local_options, open_session

    keys = Keys("default")
    mission = load_scenario("open-field").mission
    good = encode(MissionMsg(mission))
    other = encode(MissionMsg(load_scenario("corridor").mission))
    port = free_tcp_port()
    with (
        open_session(local_options(port, listen=True)) as world,
        open_session(local_options(port, listen=False)) as rogue,
        open_session(local_options(port, listen=False)) as robot,
    ):
        q_world = world.declare_queryable(keys.mission, lambda q: q.reply(keys.mission, good))
        q_rogue = rogue.declare_queryable(
            keys.mission, lambda q: q.reply(keys.mission, b"\xc1garbage"), complete=True
        )

        def both_answer() -> None:  # declarations travel: wait (bounded) until both answer
            deadline = time.monotonic() + 10.0
            while len(query_all(robot, keys.mission, 1.0)) < 2:
                assert time.monotonic() < deadline, "the queryables did not both answer"

        try:
            both_answer()
            inbox = _Inbox()
            assert fetch_mission(robot, keys, 10.0, inbox) == mission
            assert inbox.rejected.get("mission_malformed", 0) >= 1
            q_rogue.undeclare()
            q_rogue = rogue.declare_queryable(
                keys.mission, lambda q: q.reply(keys.mission, other), complete=True
            )
            deadline = time.monotonic() + 10.0
            while other not in query_all(robot, keys.mission, 1.0):
                assert time.monotonic() < deadline, "the second mission is not served"
            inbox = _Inbox()
            with pytest.raises(RobotError, match="different missions"):
                fetch_mission(robot, keys, 3.0, inbox)
            assert inbox.rejected.get("mission_conflict", 0) >= 1
        finally:
            q_world.undeclare()
            q_rogue.undeclare()


if __name__ == "__main__":
    sys.exit(rogue_main(sys.argv[1:]))
