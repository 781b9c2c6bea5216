"""A whole mission in one process: WorldSim + one RobotBrain per robot, lockstep, no Zenoh.

For fast behavioural tests of the agents' logic; the integration tests run the same logic as
real processes over real Zenoh sessions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agents.brain import RobotBrain
from sim_world.physics import WorldSim
from sim_world.report import RunRecorder
from sim_world.scenario import Scenario
from swarm.kinematics import Pose2D
from swarm.messages import FormationMsg, PoseMsg, SensorsMsg
from swarm.topology import supersedes


@dataclass
class InProcessRun:
    scenario: Scenario
    seed: int = 0
    brains: dict[int, RobotBrain] = field(default_factory=dict)
    formation: FormationMsg | None = None
    dead: set[int] = field(default_factory=set)

    def __post_init__(self) -> None:
        m = self.scenario.mission
        starts = np.array([[s.x, s.y, s.theta] for s in m.starts])
        self.sim = WorldSim(
            m.robot,
            list(m.nrids),
            starts,
            self.scenario.polygons,
            self.scenario.circles,
            m.dt_s,
            np.random.default_rng(self.seed),
        )
        self.index = {n: i for i, n in enumerate(m.nrids)}
        for s in m.starts:
            self.brains[s.nrid] = RobotBrain(m, s.nrid, Pose2D(s.x, s.y, s.theta))
        self.peers: dict[int, PoseMsg] = {}
        self.encoder = np.zeros((len(self.index), 2), dtype=np.int64)
        self.counts = np.zeros((len(self.index), 2), dtype=np.int64)
        self.scans = self.sim.scan()
        self.events: list[tuple[float, int, str, str]] = []
        self.history: list[np.ndarray] = []

    def kill(self, nrid: int) -> None:
        self.dead.add(nrid)
        self.sim.mark_dead(nrid)

    def step(self) -> None:
        live = set(self.index) - self.dead
        outs = {}
        pending: list[FormationMsg] = []
        for nrid in sorted(live):
            i = self.index[nrid]
            sensors = SensorsMsg(
                nrid,
                self.sim.tick,
                self.sim.t,
                int(self.encoder[i, 0]),
                int(self.encoder[i, 1]),
                self.scans[i].astype(np.float32),
                int(self.counts[i, 0]),
                int(self.counts[i, 1]),
            )
            out = self.brains[nrid].step(sensors, dict(self.peers), live)
            outs[nrid] = out
            self.sim.set_wheels(nrid, *out.wheels)
            if out.formation is not None:
                pending.append(out.formation)
            for kind, text in out.events:
                self.events.append((self.sim.t, nrid, kind, text))
        for nrid, out in outs.items():
            self.peers[nrid] = out.pose
        for f in pending:
            for nrid in live:
                self.brains[nrid].offer_formation(f)
            cur = self.formation
            if supersedes(f, cur):
                self.formation = f
        res = self.sim.step()
        self.encoder, self.counts, self.scans = res.encoder_ticks, res.encoder_counts, res.scans
        self.history.append(self.sim.poses.copy())

    def run(self, until_s: float | None = None, recorder: RunRecorder | None = None) -> str:
        end = self.scenario.duration_s if until_s is None else until_s
        held = None
        while self.sim.t < end:
            self.step()
            live = set(self.index) - self.dead
            if recorder is not None:
                recorder.tick(self.sim, self.formation, live)
                if recorder.mission_done(self.sim, self.formation, live):
                    held = self.sim.t if held is None else held
                    if self.sim.t - held >= 2.0:
                        return "goal reached"
                else:
                    held = None
            f = self.formation
            if f is not None and f.sigma == -1 and f.stopped:
                return f.reason if f.reason.startswith("blocked") else "blocked: " + f.reason
        return "duration exceeded"


def driving_sim(name: str, wheels: tuple[float, float]) -> tuple[WorldSim, Scenario]:
    """A seeded WorldSim of built-in scenario `name` at its starts, every robot's wheels set
    to `wheels` [rad/s]: a world that moves, for tests of what records it."""
    from sim_world.scenario import load_scenario

    sc = load_scenario(name)
    m = sc.mission
    starts = np.array([[s.x, s.y, s.theta] for s in m.starts])
    sim = WorldSim(
        m.robot, list(m.nrids), starts, sc.polygons, sc.circles, m.dt_s, np.random.default_rng(0)
    )
    for n in m.nrids:
        sim.set_wheels(n, *wheels)
    return sim, sc
