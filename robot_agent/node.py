"""The robot agent's state machine, without Zenoh: messages in, messages out.

Each method takes one decoded message and returns the messages to publish as
``(kind, obj)`` pairs (kind as in :func:`fleet.messages.key_for`; ``obj`` the message
dict, built from its record: :data:`fleet.messages.TYPED`). Plans and peers' paths and
obstacles are read through their records (``PlanMsg``, ``PathMsg``, ``ObstacleMsg``),
given as records or as the dicts :func:`fleet.messages.decode` returns (what
``fleet_robot_agent.run`` hands on). The process in ``fleet_robot_agent.run`` wires it to the
transport; tests drive it directly.

What the agent does (paper Alg. 1 and 2, distributed part), each by one part that
:class:`RobotAgent` composes:
- its map of the building, the plans' signal model and the world's
  (:class:`~fleet_robot_agent.world.AgentMap`);
- from its plan it computes each leg's path itself, CA-FMM or FMM, after the peers'
  legs before it in the plan's priority order, and publishes it; a changed leg starts
  one revision pass per plan round (:class:`~fleet_robot_agent.chain.PeerPathChain`,
  :mod:`fleet_robot_agent.plan_round`);
- where its peers are, from the paths they publish (:class:`~fleet_robot_agent.peers.PeerTracks`);
- on each clock tick it moves along its timed trajectory
  (:class:`~fleet_robot_agent.motion.Motion`), publishes its pose with the exact
  trajectory rows passed since the last tick, an RSS report to the base station and to
  every live peer, and a scripted obstacle (scenario ``events``) once it exists and it
  comes within sensing range (:class:`~fleet_robot_agent.senses.Senses`);
- recovery (paper Sect. 7): out of coverage where its plan's map says it should be in,
  or when it loses the base station, it drives back along its own path to its last
  connected point (``recover="back"``), or stands where it is (``recover="hold"``)
  (:class:`~fleet_robot_agent.recovery.Recovery`).
"""

from __future__ import annotations

import collections
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from fleet.messages import ObstacleMsg, PathMsg, PlanMsg, Pose3D, PoseMsg, Timestamp, as_record, robot_index
from fleet.signal import SignalParams
from fleet.simulate import SENSING_RANGE

from .chain import PeerPathChain
from .motion import Motion
from .peers import PeerTracks
from .plan_round import PlanRound
from .recovery import Recovery
from .senses import Senses
from .world import AgentMap

__all__ = ["AgentConfig", "RobotAgent", "robot_index"]

RECOVER_MODES = ("back", "hold")
# A leg's priority is its place in the team's planning order of the round: the planners
# give a few legs per goal and robot, so 10 000 is far above any plan. A higher one is
# refused (a robot would wait for every lower priority: 2**31 of them exhausts memory).
MAX_PRIORITY = 10_000


@dataclass(frozen=True)
class AgentConfig:
    robot: str
    mission: str
    seed: int = 0
    sensing_range: float = SENSING_RANGE
    recover: str = "back"  # one of RECOVER_MODES
    coverage_ticks: int = 2  # ticks out of coverage (unexpectedly) before it drives back

    def __post_init__(self):
        if self.recover not in RECOVER_MODES:
            raise ValueError(f"recover: {self.recover!r} is not one of {RECOVER_MODES}")


class RobotAgent:
    """The robot agent: the parts above, composed; the handlers the process calls.

    State of its own: ``cfg``; ``tick``, the last clock tick's; ``said_hello`` (a
    process without a plan says hello on its first tick); ``held_clock``, the ticks that
    came while its legs were being planned; ``notes``, log lines for the process to
    print (how it planned); ``dropped``, the peers' paths it refused, by reason. The
    parts that need the scenario are made by :meth:`on_scenario`."""

    def __init__(self, cfg: AgentConfig) -> None:
        self.cfg = cfg
        self.tick = -1
        self.said_hello = False
        self.held_clock: list = []
        self.notes: list = []
        self.dropped: collections.Counter = collections.Counter()
        self.motion = Motion()
        self.peer_tracks = PeerTracks(cfg.robot, self.dropped)
        self.map: AgentMap | None = None
        self.chain: PeerPathChain | None = None
        self.senses: Senses | None = None
        self.recovery_part: Recovery | None = None

    # ------------------------------------------------------------- set-up
    def on_scenario(self, msg: dict) -> None:
        self.map = amap = AgentMap.from_message(msg)
        idx = robot_index(self.cfg.robot)
        if idx >= len(amap.scenario.robots):
            raise ValueError(f"{self.cfg.robot}: the scenario has only {len(amap.scenario.robots)} robots")
        self.start = np.asarray(amap.scenario.robots[idx], float)
        self.motion.rows = np.array([[0.0, self.start[0], self.start[1]]])
        # Multipath drawn per tick, keyed by the mission seed and the robot index.
        key = (int(msg.get("seed", self.cfg.seed)), idx)
        self.senses = Senses(self.cfg.robot, self.cfg.mission, self.cfg.sensing_range, amap, self.peer_tracks, key)
        self.recovery_part = Recovery(self.cfg.recover, self.cfg.coverage_ticks, amap, self.peer_tracks, self.motion)
        self.chain = PeerPathChain(self.cfg.robot, self.cfg.mission, amap, self.motion, self.notes, self.dropped)

    @property
    def ready(self) -> bool:
        return self.map is not None

    # ------------------------------------------------------------- the parts' state, as callers read it
    @property
    def scenario(self):
        return self.map.scenario if self.map is not None else None

    @property
    def grid(self):
        return self.map.grid

    @property
    def signal(self) -> SignalParams:
        return self.map.signal

    @property
    def rows(self) -> np.ndarray | None:
        return self.motion.rows

    @property
    def last_t(self) -> float:
        return self.motion.last_t

    @property
    def seq(self) -> int:
        return self.chain.seq if self.chain is not None else -1

    @property
    def round(self) -> PlanRound | None:
        return self.chain.round if self.chain is not None else None

    @property
    def heard(self) -> dict:
        return self.chain.heard if self.chain is not None else {}

    @property
    def revisions(self) -> int:
        return self.chain.revisions if self.chain is not None else 0

    @property
    def peers(self) -> dict:
        return self.peer_tracks.peers

    @property
    def gone(self) -> set:
        return self.peer_tracks.gone

    @property
    def last_connected(self) -> tuple | None:
        return self.recovery_part.last_connected if self.recovery_part is not None else None

    @property
    def recovery(self) -> dict | None:
        """While driving back: {"since", "end", "to", "why", "distance"}."""
        return self.recovery_part.drive if self.recovery_part is not None else None

    def position(self, t: float) -> np.ndarray:
        return self.motion.position(t)

    def _true_grid(self, t: float):
        return self.map.true_grid(t)

    def in_coverage(self, t: float, pos: np.ndarray, grid) -> bool:
        return self.recovery_part.in_coverage(t, pos, grid)

    # ------------------------------------------------------------- plan
    def on_plan(self, msg: PlanMsg | Mapping) -> list[tuple[str, dict]]:
        """A new plan: its legs are planned in priority order (Alg. 1), each CA-FMM leg
        once the paths of every leg before it in the plan have come from the peers
        (:meth:`on_peer_path`), or when the wait is given up (:meth:`stop_waiting`).
        Returns the paths it can plan now; clock ticks wait until every leg is planned."""
        plan = as_record(PlanMsg, msg)
        if plan.seq <= self.seq:
            return []  # a repeat or an old plan
        self.map.adopt(plan.walls or (), plan.signal)
        pts = [plan.start] + [leg.target for leg in plan.legs]
        if not self.map.grid.inside(np.asarray(pts, float).reshape(-1, 2)).all():
            raise ValueError(f"plan {plan.seq}: a start or target point lies outside the map")
        mine = [leg.priority for leg in plan.legs]
        if len(set(mine)) != len(mine):
            raise ValueError(f"plan {plan.seq}: two legs with the same priority {mine}")
        if mine and max(mine) >= MAX_PRIORITY:
            raise ValueError(f"plan {plan.seq}: leg priority {max(mine)} is not below {MAX_PRIORITY} (a leg's place in the team's planning order)")
        t0 = float(plan.sim_time)
        mo, rec = self.motion, self.recovery_part
        if 0.0 <= mo.last_t < t0 - 1e-9 and not rec.drove_back:
            mo.hold(t0)  # a plan for a robot that missed ticks: it rejoined
        rec.new_plan()
        mo.synced_t = max(mo.synced_t, t0)
        return self.chain.on_plan(plan, t0) + self._release()

    @property
    def waiting(self) -> bool:
        """Legs of the current plan are not planned yet (waiting for peers' paths), or its
        revision pass has legs left to publish."""
        return self.chain is not None and self.chain.waiting

    def missing(self) -> list[int]:
        """Priorities of the peers' legs the next leg to plan (or to publish in the
        revision pass) still waits for."""
        return self.chain.missing() if self.chain is not None else []

    def stop_waiting(self, waited: float) -> list[tuple[str, dict]]:
        """The wait for peers' paths is over (``waited`` [s], the process's bound): the
        legs left are planned (or published in the revision pass) with the paths it
        has, and the log says which it lacked."""
        if not self.waiting:
            return []
        return self.chain.stop_waiting(waited) + self._release()

    def _release(self) -> list[tuple[str, dict]]:
        """The clock ticks that waited for its legs, once they are all out."""
        out: list[tuple[str, dict]] = []
        if self.waiting:
            return out
        held, self.held_clock = self.held_clock, []
        for msg in held:
            out += self.on_clock(msg)
        return out

    # ------------------------------------------------------------- peers
    def on_peer_path(self, msg: PathMsg | Mapping) -> list[tuple[str, dict]]:
        """A peer's planned leg. It feeds this robot's CA-FMM (a leg of the current
        plan, by its priority: :meth:`on_plan`), and with its legs this robot knows
        where the peer is at any tick without hearing its poses.

        A path this robot cannot use is dropped and counted (``dropped``, by reason)
        with a ValueError: from itself or a robot outside the mission, off the map, of
        an older plan than the peer's last. Returns the paths it planned (or replanned)
        because of it."""
        m = as_record(PathMsg, msg)
        path = self.peer_tracks.on_path(m, self.map, self.seq)
        if path is None:
            return []  # (a peer that is gone)
        return self.chain.on_peer_path(m, path) + self._release()

    def on_peer_coverage(self, msg: Mapping) -> int:
        """A peer's ``fleet.Coverage`` (robot_agent/coverage.py): the fields taken."""
        return 0 if msg["robot"] == self.cfg.robot or self.chain is None else self.chain.on_peer_coverage(dict(msg))

    def on_peer_gone(self, robot: str) -> None:
        self.peer_tracks.on_gone(robot)

    def on_peer_alive(self, robot: str) -> None:
        """A peer lost earlier is back: its paths of the next plan count again."""
        self.peer_tracks.on_alive(robot)

    def on_obstacle(self, msg: ObstacleMsg | Mapping) -> None:
        self.senses.on_report(as_record(ObstacleMsg, msg).walls)

    # ------------------------------------------------------------- tick
    def on_clock(self, msg: dict) -> list[tuple[str, dict]]:
        if self.waiting:
            # Its legs are not all planned (peers' paths to come): the tick waits for them.
            self.held_clock.append(msg)
            return []
        if self.seq < 0:
            # No plan yet (a new process joining a mission under way): nothing true to
            # report, but a hello once, so that the base station plans for it.
            if self.said_hello:
                return []
            self.said_hello = True
            return [self.hello()]
        t = float(msg["sim_time"])
        mo, rec = self.motion, self.recovery_part
        if mo.last_t >= 0.0 and t > max(mo.last_t, mo.synced_t) + 1.5 * float(msg["dt"]) and not rec.drove_back:
            mo.hold(t)  # ticks missed while cut off; a new plan follows
        mo.synced_t = max(mo.synced_t, t)
        self.tick = int(msg["tick"])
        trail = mo.advance(t)
        pos = mo.position(t)
        rss = self.senses.rss(t, pos, self.tick)
        rec.watch(t, pos, rss, self.seq)
        recovering = rec.recovering(t)
        state = "recovering" if recovering else mo.state(t, pos)
        back_to = rec.back_to() if recovering else None
        out = [
            ("pose", self._pose_msg(t, pos, state, trail, back_to=back_to)),
            ("rss", rss.to_dict()),
        ]
        out += self.senses.obstacles(t, pos)
        return out

    def begin_recovery(self, t: float, why: str) -> float:
        """Drive back from where it is at ``t`` along its own path to its last connected
        point, at its speed; returns the drive's sim duration [s] (0: it is there, or
        ``recover="hold"``, or it never was connected: it holds)."""
        return self.recovery_part.begin(t, why, self.seq)

    def hello(self) -> tuple[str, dict]:
        """The pose it sends on seeing the base station (again): ``rejoin`` set, no trail;
        state ``lost`` when it has no plan (a new process: no past to tell)."""
        t = max(self.motion.last_t, 0.0)
        pos = self.position(t) if self.rows is not None else np.zeros(2)
        return ("pose", self._pose_msg(t, pos, "lost" if self.seq < 0 else "waiting", [], rejoin=True))

    def _pose_msg(self, t: float, pos: np.ndarray, state: str, trail, back_to: tuple[float, float] | None = None, rejoin: bool | None = None) -> dict:
        return PoseMsg(
            timestamp=Timestamp.of(t),
            frame_id="map",
            pose=Pose3D.planar(pos[0], pos[1]),
            mission=self.cfg.mission,
            robot=self.cfg.robot,
            tick=max(self.tick, 0),
            sim_time=t,
            state=state,
            trail=tuple([(float(a), float(b), float(c)) for a, b, c in trail]),
            recover=self.cfg.recover,
            back_to=back_to,
            rejoin=rejoin,
        ).to_dict()
