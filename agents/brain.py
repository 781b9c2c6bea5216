"""What one robot decides each tick: role, whom to track, the strategy when leading.

No Zenoh and no clocks here: the robot process (`agents.robot`) feeds sensor messages, the
poses it heard and the live set, and publishes what `RobotBrain.step` returns. That keeps the
behaviour testable in-process, tick by tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from agents.avoidance import AvoidanceParams, avoid, command_clearance, keeps_clear, reach_m
from swarm.control import (
    ControlGains,
    Limits,
    follow_command,
    formation_error,
    goto_command,
    virtual_follower,
)
from swarm.formation import FormationMatrix, formation_width, library_shape, threshold_ratio
from swarm.guard import max_ticks_per_step
from swarm.kinematics import (
    Pose2D,
    Twist,
    odometry_step,
    unicycle_step,
    wheels_from_body,
    world_to_robot,
    wrap_angle,
)
from swarm.messages import FormationMsg, PoseMsg, SensorsMsg
from swarm.params import Mission
from swarm.perception import NOISE_SIGMAS, PassageReport, measure_passage
from swarm.strategy import (
    BLOCKED,
    HETEROGENEOUS,
    KEEP,
    SCATTER,
    Decision,
    ModeState,
    assign_slots,
    decide_sigma,
    initial_mode,
    step_mode,
)
from swarm.topology import effective_leader, rerooted, successor, supersedes

CRUISE_FRACTION = 0.6  # leader cruise speed as a fraction of v_max: followers need headroom
LAG_SLOW_M = 0.3  # [m] followers' error above which the leader slows down
LAG_STOP_M = 1.5  # [m] ... and at which it waits for them
WAYPOINT_REACHED_M = 1.0  # [m] a route waypoint (not the goal) counts as passed this close
PATIENCE_S = 15.0  # [s] the leader waits for lagging followers at most this long ...
CREEP_FRACTION = 0.3  # ... then creeps on at this fraction of its cruise speed
HEARTBEAT_S = 1.0  # [s] the leader republishes the formation state at least this often
REASSIGN_S = 2.0  # [s] how often the leader reconsiders the slot assignment
REASSIGN_GAIN = 0.7  # a new assignment must cut the squared travel below this fraction
CHAIN_TRUST_M = 0.25  # [m] a chain leader this far off its slot lends its heading only partly
CHAIN_FAR_M = 0.5  # [m] a chain leader this far off its slot is no reference (`_taking_up`)
HEADING_TRUST_SPEED = 0.3  # fraction of v_max below which a chain leader's heading counts less
STALE_S = 1.0  # [s] of simulated time without a pose: that robot is lost ...
STALE_WALL_S = 0.5  # [s] ... if it is also this old in wall-clock time


@dataclass(frozen=True)
class LeaderPlan:
    """What the leader's last planning step decided, for `RobotBrain.act` to drive by."""

    target: tuple[float, float]  # the route waypoint [m] being driven to
    path_dir: float  # [rad] direction from the leader to `target` when planned
    applied: Decision  # the strategy's formation and passage waypoint
    stop: bool  # at the goal or blocked


@dataclass(frozen=True)
class TickOutput:
    wheels: tuple[float, float]  # (w_L, w_R) [rad/s]
    pose: PoseMsg
    formation: FormationMsg | None  # to publish (leader only)
    events: tuple[tuple[str, str], ...]  # (kind, text)


@dataclass
class RobotBrain:
    mission: Mission
    nrid: int
    pose: Pose2D
    gains: ControlGains = field(default_factory=ControlGains)
    formation: FormationMsg | None = None  # the state this robot obeys
    mode: ModeState | None = None  # the strategy state, while leading
    seq: int = 0
    t: float = 0.0
    twist: Twist = field(default_factory=lambda: Twist(0.0, 0.0))
    error: float = 0.0
    _last_publish_t: float = -math.inf
    _published: FormationMsg | None = None
    _last_reassign_t: float = -math.inf
    _nominal: FormationMatrix | None = None
    _waiting_since: float | None = None
    next_in_line: bool = False
    _escape_sign: float = 0.0
    _formation_key: tuple | None = None  # the formation being taken up (`_taking_up`) ...
    _taken_up: bool = False  # ... and whether this robot has reached its slot in it once
    _nominal_key: frozenset[int] = frozenset()
    _passage_xy: np.ndarray | None = None  # the passage waypoint of the last plan (world)
    _plan: LeaderPlan | None = None
    _plan_inputs: tuple[SensorsMsg, dict[int, PoseMsg], set[int]] | None = None  # owed plan
    _last_encoders: tuple[int, int, int] | None = None  # (tick, count_left, count_right)

    def __post_init__(self) -> None:
        p = self.mission.robot
        self.limits = Limits.from_params(p)
        self.avoid_params = AvoidanceParams(
            body_radius_m=p.body_radius_m,
            margin_m=min(p.safety_m, 0.5 * p.body_radius_m + 0.1),
            v_max=p.v_max,
            w_max=p.w_max,
        )
        self.d_r = p.theoretical_width_m
        self._max_ticks = max_ticks_per_step(self.mission)

    def heard_poses(self) -> frozenset[int] | None:
        """Whose poses this robot needs each tick; None: everybody's.

        The formation leader and the robot next in line need everybody's (slot assignment,
        lag, the perception's ignore list; a successor must know where everyone is). A
        follower needs the formation leader's (its heading, its liveness) and its designated
        chain up to the root, in the formation it obeys and in the nominal one the strategy
        returns to: its effective leader and the sight rule's fallbacks are on that chain.
        """
        f = self.formation
        matrix = f.matrix if f is not None else self.mission.formation
        nominal = f.nominal if f is not None else self.mission.formation
        leader = f.leader if f is not None else self.mission.formation.root
        if leader == self.nrid or self.next_in_line:
            return None
        want = {leader}
        for m in (matrix, nominal):
            if self.nrid in m.nrids:
                want.update(m.chain(self.nrid))
        want.discard(self.nrid)
        return frozenset(want)

    # -- the formation state -----------------------------------------------------------------
    def offer_formation(self, msg: FormationMsg) -> bool:
        """Obey `msg` if it wins: highest epoch, ties lowest leader nRID, then newest."""
        if not supersedes(msg, self.formation):
            return False
        if msg.leader != self.nrid:
            self.mode = None  # someone else leads
        self.formation = msg
        return True

    def _nominal_for(self, live: set[int]) -> FormationMatrix:
        m = self.mission
        if m.shape is not None:
            return library_shape(m.shape, sorted(live), m.spacing_m)
        return rerooted(m.formation, live & set(m.formation.nrids))

    # -- one tick ----------------------------------------------------------------------------
    def step(
        self,
        sensors: SensorsMsg,
        peers: dict[int, PoseMsg],
        live_tokens: set[int],
        wall_age_s: dict[int, float] | None = None,
    ) -> TickOutput:
        """One whole tick: `act`, then `plan`, as the robot process runs them."""
        out = self.act(sensors, peers, live_tokens, wall_age_s)
        formation, events = self.plan()
        return replace(out, formation=formation or out.formation, events=out.events + tuple(events))

    @property
    def plan_owed(self) -> bool:
        """True when the last `act` left this tick's planning to `plan` (a leader)."""
        return self._plan_inputs is not None

    def plan(self) -> tuple[FormationMsg | None, list[tuple[str, str]]]:
        """The leader's planning for the tick `act` just commanded: passage ahead, strategy,
        formation state (eq. 25-33). Its decision steers the leader from the next tick on;
        the process runs it after sending the command, off the tick's critical path. Returns
        the formation state to publish (None: nothing new) and events. A no-op for followers,
        and when `act` had to plan before commanding (the first tick of a leadership)."""
        if self._plan_inputs is None:
            return None, []
        sensors, fresh, live = self._plan_inputs
        self._plan_inputs = None
        return self._plan_lead(sensors, fresh, live)

    def advance(self, sensors: SensorsMsg) -> None:
        """Dead reckoning over one step's encoder ticks (eq. 8-11), without acting: for the
        sensors a realtime robot skips to act on the newest.

        Messages the network lost (sensors travel best-effort: a stalled link drops them) are
        made up from the encoders' running counts: the ticks since the last message heard,
        integrated as one step (the arc of constant wheel speeds through the gap). Without,
        their travel was lost to the odometry for good. A difference beyond what the wheels
        can turn in that time (a world resumed from an old checkpoint) is not believed, and
        the step's own ticks are taken."""
        p = self.mission.robot
        n_l, n_r = sensors.ticks_left, sensors.ticks_right
        last = self._last_encoders
        if last is not None and sensors.tick > last[0] + 1:
            d_l, d_r = sensors.count_left - last[1], sensors.count_right - last[2]
            most = self._max_ticks * (sensors.tick - last[0])
            if abs(d_l) <= most and abs(d_r) <= most:
                n_l, n_r = d_l, d_r
        self._last_encoders = (sensors.tick, sensors.count_left, sensors.count_right)
        self.pose = odometry_step(
            self.pose, n_l, n_r, p.wheel_radius_m, p.half_axle_m, p.encoder_lines
        )
        self.t = sensors.t

    def act(
        self,
        sensors: SensorsMsg,
        peers: dict[int, PoseMsg],
        live_tokens: set[int],
        wall_age_s: dict[int, float] | None = None,
    ) -> TickOutput:
        """One tick's odometry, role and command. `peers` are the newest poses heard,
        `live_tokens` the robots whose liveliness token is up, `wall_age_s` how long ago (wall
        clock) each pose arrived: a pose is stale only when it is old in simulated time AND in
        wall time, so a lockstep run at 50x real time does not declare a robot lost over a
        20 ms hiccup. A leader then owes a `plan` for this tick."""
        p = self.mission.robot
        self.advance(sensors)
        ages = wall_age_s or {}
        fresh = {
            n: msg
            for n, msg in peers.items()
            if n in live_tokens
            and n != self.nrid
            and (self.t - msg.t <= STALE_S or ages.get(n, math.inf) <= STALE_WALL_S)
        }
        # A robot whose token is up but whose pose has never been heard counts as live: at
        # start-up nobody seizes the lead before the mesh has formed.
        unheard = {n for n in live_tokens if n not in peers}
        live = set(fresh) | {self.nrid} | (unheard & set(self.mission.nrids))
        events: list[tuple[str, str]] = []
        cur = self.formation
        leader = cur.leader if cur is not None else self.mission.formation.root
        if leader not in live:
            leader = successor(live)
        published = None
        leading = leader == self.nrid
        self._plan_inputs = None
        if leading:
            cur = self.formation
            if self._plan is None or cur is None or cur.leader != self.nrid:
                # The first tick of a leadership: nothing planned to drive by yet.
                published, ev = self._plan_lead(sensors, fresh, live)
                events += ev
            else:
                self._plan_inputs = (sensors, fresh, live)
            twist = self._drive(sensors, fresh)
            tracked = 0
        else:
            self._plan = None
            self._nominal = None  # a leader-to-be assigns afresh
            twist, tracked = self._follow(sensors, fresh, live)
            if tracked == 0:  # no slot yet (just rejoined) or nobody to track: wait in place
                tracked = leader or 0
        self.twist = twist
        # The robot that would lead if the leader went now: its process preloads what leading
        # needs, so a take-over costs a tick, not an import.
        self.next_in_line = not leading and successor(live - {leader}) == self.nrid
        w_l, w_r = wheels_from_body(twist.v, twist.omega, p.wheel_radius_m, p.half_axle_m)
        self.seq += 1
        pose_msg = PoseMsg(
            nrid=self.nrid,
            seq=self.seq,
            t=self.t,
            x=self.pose.x,
            y=self.pose.y,
            theta=self.pose.theta,
            v=twist.v,
            omega=twist.omega,
            role="leader" if leading else "follower",
            leader=tracked,
            epoch=self.formation.epoch if self.formation is not None else 0,
            error=float(self.error),
        )
        return TickOutput((float(w_l), float(w_r)), pose_msg, published, tuple(events))

    # -- follower ----------------------------------------------------------------------------
    def _follow(
        self, sensors: SensorsMsg, fresh: dict[int, PoseMsg], live: set[int]
    ) -> tuple[Twist, int]:
        cur = self.formation
        matrix = cur.matrix if cur is not None else self.mission.formation
        if self.nrid not in matrix.nrids:
            self.error = 0.0
            return self._safe(Twist(0.0, 0.0), None, sensors), 0
        members = live & set(matrix.nrids)
        lead = effective_leader(matrix, self.nrid, members)
        lead = self._visible_leader(matrix, lead, members, fresh, sensors)
        if lead == 0 or lead not in fresh:
            self.error = 0.0
            return self._safe(Twist(0.0, 0.0), None, sensors), 0
        chain_lead, lead = lead, self._taking_up(cur, matrix, lead, fresh)
        lp = fresh[lead]
        # One-tick-old pose: extrapolate it to now along its own twist (eq. 2).
        age = max(0.0, self.t - lp.t)
        x, y, th = unicycle_step(lp.x, lp.y, lp.theta, lp.v, lp.omega, age)
        leader_pose = Pose2D(float(x), float(y), self._reference_heading(float(th), lp, fresh))
        l_d, phi_d = matrix.offset(self.nrid, lead)
        target = virtual_follower(leader_pose, l_d, phi_d)
        self.error = formation_error(self.pose, target)
        if lead != chain_lead and self.error <= CHAIN_TRUST_M:
            self._taken_up = True  # in its slot off the formation leader (`_taking_up`)
        cmd = follow_command(
            self.pose, leader_pose, Twist(lp.v, lp.omega), l_d, phi_d, self.gains, self.limits
        )
        goal = world_to_robot(self.pose, [target.x, target.y])
        return self._safe(cmd, goal, sensors), lead

    def _taking_up(
        self,
        cur: FormationMsg | None,
        matrix: FormationMatrix,
        lead: int,
        fresh: dict[int, PoseMsg],
    ) -> int:
        """The robot to track: the formation leader while this robot takes up a new
        formation (until it is first within CHAIN_TRUST_M of its slot off the formation
        leader) and while `lead` is far off its own slot (the error its pose reports above
        CHAIN_FAR_M); `lead` (its chain) otherwise.

        A chain leader still on its way is no reference: tracking it stacks its error onto
        ours down the chain, and robots turn back for predecessors that are out of place
        themselves. A column of seven took 390 s to form and cross a 10 m passage, and nine
        never formed one (docs/decisions.md). Settled, a robot follows its chain as the
        paper's does: a column then follows the path through turns, where slots off the
        formation leader would cut the corners. The formation leader's pose comes from the
        network, so it needs no line of sight."""
        root = cur.leader if cur is not None else 0
        key = None if cur is None else (cur.epoch, cur.leader, cur.sigma, cur.shape)
        if key != self._formation_key:
            self._formation_key, self._taken_up = key, False
        if lead == root or root not in fresh or root not in matrix.nrids:
            return lead
        if self._taken_up and (lead not in fresh or fresh[lead].error <= CHAIN_FAR_M):
            return lead
        return root  # `_follow` marks the formation taken up once this robot is in its slot

    def _reference_heading(self, heading: float, lp: PoseMsg, fresh: dict[int, PoseMsg]) -> float:
        """Heading that orients the offset (eq. 13's theta_L), blended toward the formation
        leader's heading while the tracked robot is itself far from its slot.

        A converged chain leader's own heading makes a column follow the path through turns;
        a manoeuvring one would swing its follower's target around with every turn it makes
        (the chain amplifies that), so then the formation's heading is the steadier frame.
        """
        root = self.formation.leader if self.formation is not None else 0
        if lp.role == "leader" or root not in fresh:
            return heading
        w = min(max(1.0 - (lp.error - CHAIN_TRUST_M) / CHAIN_TRUST_M, 0.0), 1.0)
        # A robot standing or turning on the spot points anywhere: its heading is a path's
        # tangent only while it drives (a column waiting for its tail swung targets around).
        w *= min(abs(lp.v) / (HEADING_TRUST_SPEED * self.mission.robot.v_max), 1.0)
        base = fresh[root].theta
        return float(wrap_angle(base + w * wrap_angle(heading - base)))

    def _visible_leader(
        self,
        matrix: FormationMatrix,
        lead: int,
        members: set[int],
        fresh: dict[int, PoseMsg],
        sensors: SensorsMsg,
    ) -> int:
        """Paper §3.2.2: a leader out of sensing range or hidden is swapped for a visible one
        further up the chain; if none is visible, the designated one is kept."""
        if lead == 0:
            return lead
        chain = [lead] + [c for c in matrix.chain(lead) if c in members]
        for cand in chain:
            if cand in fresh and self._sees(fresh[cand], sensors):
                return cand
        return lead

    def _sees(self, other: PoseMsg, sensors: SensorsMsg) -> bool:
        p = self.mission.robot
        d = math.hypot(other.x - self.pose.x, other.y - self.pose.y)
        if d > p.sensing_m:
            return False
        spec = p.lidar
        bearing = math.atan2(other.y - self.pose.y, other.x - self.pose.x) - self.pose.theta
        k, off = spec.nearest_beam(bearing)
        if off > (2 * math.pi / max(spec.beams, 1)):
            return True  # outside the lidar's field of view: trust the network
        return float(sensors.ranges[k]) >= d - p.body_radius_m - 0.25

    # -- leader ------------------------------------------------------------------------------
    def _plan_lead(
        self, sensors: SensorsMsg, fresh: dict[int, PoseMsg], live: set[int]
    ) -> tuple[FormationMsg | None, list[tuple[str, str]]]:
        m = self.mission
        events: list[tuple[str, str]] = []
        cur = self.formation
        epoch = cur.epoch if cur is not None else 0
        route_index = cur.route_index if cur is not None else 0
        took_over = cur is None or cur.leader != self.nrid
        if took_over:
            epoch += 1
            events.append(("leader", f"robot {self.nrid} leads, epoch {epoch}"))
        whereabouts = self._whereabouts(fresh, live)
        positions = self._positions(whereabouts)
        key = frozenset(live)
        if took_over or self._nominal is None or self._nominal_key != key:
            # The nominal shape for the live set, rooted at this leader, slots by least travel;
            # kept until the live set changes so decisions do not relabel robots every tick.
            self._nominal = assign_slots(positions, self._nominal_for(live), self.nrid)
            self._nominal_key = key
        nominal = self._nominal
        if took_over and cur is not None and self.mode is None:
            self.mode = self._inherited(cur)
        if self.mode is None or took_over or set(self.mode.applied.matrix.nrids) != live:
            self.mode = self._refit(nominal, live, positions)
        if self.t - self._last_reassign_t >= REASSIGN_S:
            self._last_reassign_t = self.t
            self._reassign(positions)
        waypoints = m.waypoints()
        route_index = min(route_index, len(waypoints) - 1)
        while route_index < len(waypoints) - 1 and (
            math.hypot(
                waypoints[route_index][0] - self.pose.x, waypoints[route_index][1] - self.pose.y
            )
            < WAYPOINT_REACHED_M
        ):
            route_index += 1
        # Teammates are not obstacles, where they are heard or else where they started: on
        # the first tick nobody has been heard, and robots abreast of the leader read as a
        # field of posts (sigma 3, held for seconds).
        teammates = np.array(
            [xy for n, xy in whereabouts.items() if n != self.nrid], dtype=float
        ).reshape(-1, 2)
        ranges = np.asarray(sensors.ranges, dtype=float)
        width = formation_width(nominal, self.d_r)

        def ahead(toward: tuple[float, float]) -> tuple[float, PassageReport]:
            heading = math.atan2(toward[1] - self.pose.y, toward[0] - self.pose.x)
            return heading, measure_passage(
                self.pose,
                ranges,
                m.robot.lidar,
                heading_rad=heading,
                look_ahead_m=m.robot.lidar.range_m,
                robot_width_m=self.d_r,
                formation_width_m=width,
                ignore_xy=teammates,
                ignore_radius_m=m.robot.body_radius_m + 0.15,
            )

        target = waypoints[route_index]
        path_dir, report = ahead(target)
        if report.blocked and route_index < len(waypoints) - 1:
            # A waypoint in a bend lies past the bend's inner corner: once the leader is past
            # that corner, the way on to the waypoint is closed by the outer wall (the opening
            # is beside it, out of the window ahead), while the next leg is open. The
            # waypoint is then as good as passed (a corridor turning by 90° or more was
            # blocked there, a metre short of its waypoint).
            next_dir, next_report = ahead(waypoints[route_index + 1])
            if not next_report.blocked:
                route_index += 1
                target, path_dir, report = waypoints[route_index], next_dir, next_report
        before = self.mode.applied
        if report.undecided:
            # A scan that decides nothing (small hits at the range's fringe) flies the last
            # decision held, never a stop (which would keep those hits at the fringe for
            # good), and a reduced mode's zone goes on to those hits: the way may be narrow.
            end = report.far_end
            decision = replace(
                self.mode.held, waypoint=None if end is None else (float(end[0]), float(end[1]))
            )
        else:
            decision = decide_sigma(nominal, m.shape, m.spacing_m, report, self.d_r, positions)
            report, decision = self._hold_opening(report, decision, nominal, positions)
        self._passage_xy = report.waypoint
        self.mode = step_mode(
            self.mode,
            decision,
            leader_xy=(self.pose.x, self.pose.y),
            path_dir_rad=path_dir,
            follower_xy={n: (q.x, q.y) for n, q in fresh.items()},
            robot_width_m=self.d_r,
            noise_tol_m=NOISE_SIGMAS * m.robot.lidar.noise_m,  # tighter by noise: no tighter
        )
        applied = self.mode.applied
        if (applied.sigma, applied.shape, round(applied.scale, 3)) != (
            before.sigma,
            before.shape,
            round(before.scale, 3),
        ):
            events.append(("mode", f"sigma {applied.sigma}: {applied.reason}"))
        at_goal = (
            route_index == len(waypoints) - 1
            and math.hypot(target[0] - self.pose.x, target[1] - self.pose.y)
            <= 0.5 * m.goal_tolerance_m
        )
        blocked = applied.sigma == BLOCKED
        msg = FormationMsg(
            epoch=epoch,
            leader=self.nrid,
            sigma=applied.sigma,
            rho=applied.rho,
            d_max=applied.d_max,
            scale=applied.scale,
            matrix=applied.matrix,
            shape=applied.shape,
            nominal=nominal,
            nominal_shape=m.shape,
            spacing=m.spacing_m,
            waypoint=applied.waypoint,
            goal=m.goal,
            route=m.route,
            route_index=route_index,
            reason=applied.reason,
            t=self.t,
            stopped=bool(at_goal or blocked),
        )
        changed = (
            self._published is None
            or took_over
            or msg.matrix != self._published.matrix
            or msg.sigma != self._published.sigma
            or msg.stopped != self._published.stopped
            or msg.route_index != self._published.route_index
        )
        out = None
        if changed or self.t - self._last_publish_t >= HEARTBEAT_S:
            out = msg
            self._published = msg
            self._last_publish_t = self.t
        self.formation = msg
        self._plan = LeaderPlan(target, path_dir, applied, bool(at_goal or blocked))
        return out, events

    def _hold_opening(
        self,
        report: PassageReport,
        decision: Decision,
        nominal: FormationMatrix,
        positions: dict[int, np.ndarray],
    ) -> tuple[PassageReport, Decision]:
        """The opening the last plan took, instead of this scan's widest (a detour), while it
        is in sight and makes the same decision (σ and shape). Openings on either side of an
        obstacle otherwise take turns: equal ones with the noise and the beam pattern, and
        any one that drops out of a scan or two (seen past a corner) is replaced by the
        other, which the widest rule then left for it again. Each swap turns the formation
        around; a wider opening is worth one only if it lets a less reduced formation through."""
        m = self.mission
        last, best = self._passage_xy, report.passage
        if not report.detour or last is None or best is None:
            return report, decision
        held = min(report.passages, key=lambda p: math.dist(p.waypoint, last))
        if held is best or math.dist(held.waypoint, last) > self.d_r:
            return report, decision  # the same opening, or the last one is not in sight
        alt = replace(report, passage=held, d_max=held.width_m, waypoint=held.waypoint)
        kept = decide_sigma(nominal, m.shape, m.spacing_m, alt, self.d_r, positions)
        if (kept.sigma, kept.shape) != (decision.sigma, decision.shape):
            return report, decision
        return alt, kept

    def _drive(self, sensors: SensorsMsg, fresh: dict[int, PoseMsg]) -> Twist:
        """The leader's command toward what the last plan decided, from where it is now."""
        assert self._plan is not None
        m = self.mission
        target, path_dir, applied = self._plan.target, self._plan.path_dir, self._plan.applied
        self.error = 0.0
        if self._plan.stop:
            return self._safe(Twist(0.0, 0.0), None, sensors)
        aim = target
        if applied.sigma != SCATTER and applied.waypoint is not None:
            # Put the formation's lateral centre, not the leader, on the passage's centre: an
            # asymmetric shape (a triangle of four) only fits a tight gap that way.
            ys = applied.matrix.slots()[:, 1] - applied.matrix.slot(self.nrid)[1]
            centre = 0.5 * (float(ys.max()) + float(ys.min()))
            wx, wy = applied.waypoint
            shifted = (wx + centre * math.sin(path_dir), wy - centre * math.cos(path_dir))
            if world_to_robot(self.pose, list(shifted))[0] > 0.5:
                aim = shifted
        lag = max((q.error for n, q in fresh.items() if n in applied.matrix.nrids), default=0.0)
        factor = min(max(1.0 - (lag - LAG_SLOW_M) / (LAG_STOP_M - LAG_SLOW_M), 0.0), 1.0)
        # Waiting has a limit: followers that cannot reach slots which only move when the
        # leader does (a dead body or a neighbour in the way) would otherwise wait forever.
        # "Waiting" is any crawl below the creep speed: a lag hovering near LAG_STOP_M gives a
        # speed just above zero that would never count as a stop but never gets anywhere.
        if factor >= CREEP_FRACTION:
            self._waiting_since = None
        elif self._waiting_since is None:
            self._waiting_since = self.t
        elif self.t - self._waiting_since > PATIENCE_S:
            factor = CREEP_FRACTION
        cruise = CRUISE_FRACTION * m.robot.v_max * factor
        cmd = goto_command(self.pose, aim, cruise, self.limits)
        goal = world_to_robot(self.pose, list(aim))
        return self._safe(cmd, goal, sensors)

    def _reassign(self, positions: dict[int, np.ndarray]) -> None:
        """Swap slots when that cuts the formation's total squared travel clearly (the leader
        turned, or robots crossed): a follower never fights its way through the others."""
        assert self.mode is not None and self._nominal is not None
        applied = self.mode.applied
        cur = applied.matrix
        if set(positions) != set(cur.nrids) or cur.n < 3:
            return
        best = assign_slots(positions, cur, self.nrid)
        if (
            _squared_travel(positions, best)
            >= REASSIGN_GAIN * _squared_travel(positions, cur) - 0.5
        ):
            return
        if applied.sigma != HETEROGENEOUS and applied.shape == self.mission.shape:
            # The same shape as the nominal (kept, shrunk or scattered): relabel the nominal
            # too, or the next decision would bring the old labels back.
            self._nominal = assign_slots(positions, self._nominal, self.nrid)
            best = self._nominal if applied.scale == 1.0 else self._nominal.scaled(applied.scale)
        self.mode = replace(
            self.mode,
            applied=replace(applied, matrix=best),
            held=replace(self.mode.held, matrix=best),
        )

    def _whereabouts(
        self, fresh: dict[int, PoseMsg], live: set[int]
    ) -> dict[int, tuple[float, float]]:
        """Every live robot's position (world [m]): its pose heard, this robot's own, or for
        a robot not heard yet its mission start."""
        xy = {n: (q.x, q.y) for n, q in fresh.items()}
        for n in live - set(fresh):
            start = self.pose if n == self.nrid else self.mission.start_of(n)
            xy[n] = (start.x, start.y)
        return xy

    def _positions(self, whereabouts: dict[int, tuple[float, float]]) -> dict[int, np.ndarray]:
        """`_whereabouts` in the leader's frame (for slot assignment)."""
        pts = {n: world_to_robot(self.pose, list(xy)) for n, xy in whereabouts.items()}
        pts[self.nrid] = np.zeros(2)
        return pts

    def _inherited(self, cur: FormationMsg) -> ModeState:
        """The mode the lost leader was flying, so a successor inside a narrow zone keeps the
        reduced formation (and restores it only once past the zone, as the old leader would)."""
        rho_t = threshold_ratio(cur.nominal, self.d_r)
        decision = Decision(
            cur.sigma if cur.sigma != BLOCKED else KEEP,
            cur.rho,
            rho_t,
            cur.d_max,
            cur.matrix,
            cur.scale,
            cur.shape,
            cur.waypoint,
            cur.reason,
        )
        zone = cur.waypoint if cur.sigma != KEEP else None
        if cur.sigma != KEEP and zone is None:
            zone = (self.pose.x, self.pose.y)
        zone_dir = None
        if zone is not None:
            # The old leader's path direction is not on the wire; ours, to the same route
            # target from just behind it, is the nearest estimate of the way through the zone.
            waypoints = self.mission.waypoints()
            tx, ty = waypoints[min(cur.route_index, len(waypoints) - 1)]
            zone_dir = math.atan2(ty - self.pose.y, tx - self.pose.x)
        return ModeState(decision, zone, decision, zone_dir)

    def _refit(
        self, nominal: FormationMatrix, live: set[int], positions: dict[int, np.ndarray]
    ) -> ModeState:
        """Strategy state for a (new) live set: keep the applied shape and scale, re-assign."""
        base = initial_mode(nominal, self.mission.shape, self.mission.spacing_m, self.d_r)
        old = self.mode
        if old is None or old.applied.sigma == KEEP:
            matrix = assign_slots(positions, nominal, self.nrid)
            keep = replace(base.applied, matrix=matrix)
            return replace(base, applied=keep, held=keep)
        shape = old.applied.shape or self.mission.shape
        if shape is None:
            target = rerooted(old.applied.matrix, live)
        else:
            target = library_shape(shape, sorted(live), self.mission.spacing_m * old.applied.scale)
        matrix = assign_slots(positions, target, self.nrid)
        applied: Decision = replace(old.applied, matrix=matrix)
        held: Decision = replace(old.held, matrix=matrix)
        return replace(old, applied=applied, held=held)

    # -- safety --------------------------------------------------------------------------------
    def _safe(self, cmd: Twist, goal_robot, sensors: SensorsMsg) -> Twist:
        spec = self.mission.robot.lidar
        # Only the hits within the avoidance's reach can matter, so only those become points
        # (by a hair more: `avoid` applies the exact bound to each point's norm).
        bound = min(spec.range_m - 1e-6, reach_m(self.avoid_params) * (1.0 + 1e-9))
        units = spec.unit_vectors()
        clearance = command_clearance(sensors.ranges, units, bound, cmd, self.avoid_params)
        if keeps_clear(clearance, self.avoid_params):  # what `avoid` would say, in one call
            self._escape_sign = 0.0
            return cmd
        ranges = np.asarray(sensors.ranges, dtype=float)
        hit = ranges < bound
        pts = ranges[hit, None] * units[hit]
        goal = None if goal_robot is None else np.asarray(goal_robot)
        safe, changed = avoid(cmd, goal, pts, self.avoid_params, self._escape_sign, clearance)
        wedged = changed and safe.v == 0.0 and safe.omega != 0.0
        # Commit to the first escape direction until the robot can drive again.
        self._escape_sign = (self._escape_sign or math.copysign(1.0, safe.omega)) if wedged else 0.0
        return safe


def _squared_travel(positions: dict[int, np.ndarray], matrix: FormationMatrix) -> float:
    """Sum of squared distances [m²] from each robot (leader frame) to its slot in `matrix`."""
    s0 = matrix.slot(matrix.root)
    return float(sum(np.sum((positions[k] - (matrix.slot(k) - s0)) ** 2) for k in matrix.nrids))
