"""The base station's state machine, without Zenoh: messages in, messages (dicts) out.

- Plans centrally with the chosen planner (DP tree, relay positions, allocation, DPA
  clustering) and sends each robot its tasks (``fleet.Plan``): targets, departure
  times, each leg's planning priority and relays, no paths and no coverage; the robots
  plan their CA-FMM paths from each other's published paths.
- Drives the simulation clock in lockstep: tick k+1 goes out only once every live
  robot has reported its pose for tick k, so results never depend on OS scheduling.
- Rebuilds every robot's trajectory from the rows its poses carry, detects goal visits,
  and ends the mission when every goal is visited and every robot has stopped.
- Replans when a robot is lost, a lost robot rejoins, or an obstacle is reported: goals
  already reached leave the list and the planner runs again from the current positions
  (paper Sect. 5.2).
- With ``refit`` (``--refit``), refits the path-loss model to the robots' RSS reports
  (:mod:`fleet.refit`), publishes each fit (``fleet.Refit``), plans with the latest fit
  from then on, and replans the remaining goals at once when the fit breaks the
  coverage of a leg the current plan relies on.
- Judges the mission's links (metrics, the progress line) under the world's radio
  (scenario ``world.signal``, else the prior).

The node is a thin coordinator of parts, each with one job and its own state:
:class:`~fleet_basestation.clock.Clock` (the lockstep ticks),
:class:`~fleet_basestation.roster.Roster` (robots alive, lost, rejoining),
:class:`~fleet_basestation.rounds.PlanRounds` (the planning rounds, the plan in force, the
goals visited), :class:`~fleet_basestation.recovery.DriveBacks` (robots driving back into
coverage) and :class:`~fleet_basestation.refitting.OnlineRefit` (``--refit``); the
mission's account is :class:`fleet.state.MissionState`.

Methods return ``[(kind, robot_or_None, obj)]`` to publish (``obj`` a message dict,
built from its record in :mod:`fleet.messages` where the message has one); the process
in ``fleet_basestation.run`` wires them to the transport and the recorder. The ``on_*``
methods take the robots' messages as records (``PoseMsg``, ``PathMsg``, ...) or as the
dicts :func:`fleet.messages.decode` returns, and read them through the records.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from operator import attrgetter

import numpy as np

from fleet.messages import EventMsg, ObstacleMsg, PathMsg, PoseMsg, RssMsg, as_record
from fleet.metrics import MissionMetrics, mission_metrics
from fleet.names import mission_robot, robot_id
from fleet.refit import RefitConfig
from fleet.scenario import Scenario, scenario_message_fields
from fleet.simulate import TICK
from fleet.state import MissionState

from .clock import Clock
from .recovery import DriveBacks
from .refitting import OnlineRefit
from .roster import Roster
from .rounds import PlanRounds

__all__ = ["BaseStation", "DT"]

DT = TICK  # [s] simulation time per clock tick (fleet.simulate.TICK)


_r = robot_id


def _index(name, n: int) -> int | None:
    """Robot index of ``name`` when it is one of this mission's r0..r{n-1}, else None."""
    return mission_robot(name, n)


def _part(part: str, name: str, doc: str) -> property:
    """The attribute ``name`` of the part ``part`` (a dotted path from the node), read
    and set as the node's own: what callers and tests read stays where it was."""
    get = attrgetter(part)
    return property(lambda self: getattr(get(self), name), lambda self, v: setattr(get(self), name, v), doc=doc)


@dataclass
class BaseStation:
    scn: Scenario
    algorithm: str
    mission: str
    seed: int = 0
    dt: float = DT
    refit: RefitConfig | None = None  # online refit of the signal model (--refit); None: plan with the prior throughout
    invalid: int = 0  # messages dropped as invalid (paths off the map here; the process counts the rest)
    pending_replan: list = field(default_factory=list)  # why a replan is asked for, for the next round

    def __post_init__(self):
        self.n = len(self.scn.robots)
        # The mission's account (trajectory rows, visits, walls and map epochs, goals shut
        # off, robots lost and back): the reducer every reader of a log shares.
        self.state = MissionState(self.scn)
        self.clock = Clock(self.mission, self.dt)
        ask = self.ask_replan
        self.roster = Roster(self.scn, self.state, self.clock, self.event, ask)
        self.rounds = PlanRounds(self.scn, self.algorithm, self.mission, self.state, self.clock, self.event)
        self.drivebacks = DriveBacks(self.rounds, self.event, ask)
        self.refitter = None if self.refit is None else OnlineRefit(self.refit, self.scn.signal, self.state, self.clock, self.rounds, ask)
        self.grid = self.rounds.grid
        self.base = self.rounds.base

    # ------------------------------------------------------------- the parts' state
    tick = _part("clock", "tick", "The tick under way (-1 before the mission starts).")
    done = _part("clock", "done", "The mission has ended.")
    reported = _part("clock", "reported", "Robot index -> last tick reported.")
    alive = _part("roster", "alive", "The robots whose liveliness token is up.")
    pos = _part("roster", "pos", "Robot index -> (2,) [m] where it was last seen.")
    seq = _part("rounds", "seq", "The planning round under way (-1 before the first plan).")
    visited = _part("rounds", "visited", "The goals visited.")
    unserved = _part("rounds", "unserved", "Goals no plan could serve connected.")
    aborted = _part("rounds", "aborted", "Why the mission was aborted (a base-station error), else None.")
    recovering = _part("drivebacks", "recovering", "Robot -> goals it had when it started to drive back.")
    recoveries = _part("drivebacks", "recoveries", "Goal -> times a robot sent to it had to drive back.")

    pending_paths = _part("rounds.current", "pending", "(robot, leg) paths of the plan in force not yet heard of.")
    expected = _part("rounds.current", "expected", "Robot -> [(goal, visit time)] its plan's paths make.")
    plan_legs = _part("rounds.current", "coverage", "(goal or None, target (2,), sources (S, 2)) of each leg of the plan in force.")
    rows = _part("state", "rows", "Robot index -> its trajectory rows [(t, x, y)] so far.")
    visits = _part("state", "visit_log", "The goal visits (fleet.simulate.Visit), in the order they were found.")
    walls = _part("state", "extra_walls", "The obstacle walls reported so far (beyond the scenario's map).")
    cut_off = _part("state", "goals_cut_off", "Goals walls shut off from every live robot.")
    lost = _part("state", "lost_at", "Robot index -> sim time lost (while lost).")
    rejoined = _part("state", "rejoins", "(robot index, sim time lost, sim time back) of each rejoin.")

    @property
    def refits(self) -> list:
        """The fleet.Refit messages sent."""
        return [] if self.refitter is None else self.refitter.refits

    @property
    def epochs(self) -> list:
        """[(from time [s], grid)] of the map, one per set of walls reported."""
        return self.state.map_epochs()

    # ------------------------------------------------------------- messages
    def scenario_msg(self) -> dict:
        return {
            "mission": self.mission,
            "sim_time": 0.0,
            **scenario_message_fields(self.scn),
            "signal": self.scn.signal.to_dict(),
            "algorithm": self.algorithm,
            "seed": int(self.seed),
        }

    def event(self, type_: str, robot: int | None = None, goals=(), detail: str = "", method: str | None = None, unserved=None, visit_time: float | None = None) -> dict:
        """A fleet.Event; ``method`` (the planning method) and ``unserved`` (goals left
        unvisited) are optional fields, set on plan, replan and mission_done events;
        ``visit_time`` [s] on goal_reached events (the visit instant; ``sim_time`` is the tick)."""
        return EventMsg(
            mission=self.mission,
            sim_time=self.clock.now,
            type=type_,
            robot=None if robot is None else _r(robot),
            goals=tuple(int(g) for g in goals),
            detail=detail[:4000],
            method=method,
            unserved=None if unserved is None else tuple(int(g) for g in unserved),
            visit_time=None if visit_time is None else float(visit_time),
        ).to_dict()

    # ------------------------------------------------------------- planning
    def ask_replan(self, why: str) -> None:
        """A replan at the next round (:meth:`next`), saying ``why``."""
        self.pending_replan.append(why)

    def plan_round(self, reason: str) -> list:
        """Plan the goals not yet visited with the live robots from where they are."""
        live = self.roster.plannable()
        self.drivebacks.replanned(live)
        return self.rounds.plan_round(reason, live, self.roster.pos, self.drivebacks.shadowed())

    def on_path(self, msg: PathMsg | Mapping) -> None:
        """A robot's planned leg (:meth:`CurrentPlan.heard <fleet_basestation.rounds.CurrentPlan.heard>`)."""
        m = as_record(PathMsg, msg)
        i = _index(m.robot, self.n)
        if i is None or m.seq != self.seq or not self.rounds.current.has_leg(i, m.leg):
            return
        # (a leg heard before again: the robot replanned it, a peer's path came late)
        path = np.array(m.points, dtype=float).reshape(-1, 2)
        if len(path) == 0 or not self.grid.inside(path).all():
            self.invalid += 1  # a path off the map is no path: the tick waits for a valid one
            return
        self.rounds.current.heard(i, m.leg, float(m.depart), path, self.scn.speed)

    # ------------------------------------------------------------- robots
    def on_alive(self, i: int) -> list:
        """A robot's liveliness token appeared (:meth:`Roster.on_alive <fleet_basestation.roster.Roster.on_alive>`)."""
        return self.roster.on_alive(i)

    def on_gone(self, i: int) -> list:
        if not self.roster.gone(i):
            return []
        self.drivebacks.recovering.pop(i, None)
        t = self.clock.now
        out = [("event", None, self.event("robot_lost", i, self.rounds.goals_of(i), f"r{i} lost at t = {t:g} s"))]
        if self.tick >= 0 and not self.done:
            self.ask_replan(f"r{i} lost")
        return out

    def on_pose(self, msg: PoseMsg | Mapping) -> list:
        m = as_record(PoseMsg, msg)
        i = _index(m.robot, self.n)
        if i is not None and m.rejoin:
            self.roster.hello(i, m)
            return []
        if i is None or i not in self.alive:
            return []
        if m.state == "recovering" and m.back_to is None:
            # (the schema leaves back_to optional: checked here, before anything changes)
            raise ValueError(f"{m.robot}: a recovering pose without back_to (the point it drives back to)")
        if m.recover is not None:
            self.drivebacks.modes[i] = m.recover
        self.roster.posed(i)
        a, b = self.state.pose(i, m.trail)
        out = self.rounds.reached(i, self.state.rows[i][a:b])
        self.roster.pos[i] = np.array(m.pose.xy)
        self.clock.heard(i, int(m.tick))
        return out + self.drivebacks.on_pose(i, m)

    def shadowed(self) -> set[int]:
        """Goals whose robots had to drive back out of the shadow twice: unservable."""
        return self.drivebacks.shadowed()

    # ------------------------------------------------------------- refit
    def on_rss(self, msg: RssMsg | Mapping) -> None:
        """A robot's RSS report: its samples join the refit window (with --refit)."""
        if self.refitter is None or self.done:
            return
        m = as_record(RssMsg, msg)
        if _index(m.robot, self.n) is None:
            return
        self.refitter.add(m.to_dict() if isinstance(msg, RssMsg) else msg)

    def on_obstacle(self, msg: ObstacleMsg | Mapping) -> list:
        m = as_record(ObstacleMsg, msg)
        who = _index(m.robot, self.n)
        if who is None:
            return []
        t = self.clock.now
        new = self.state.walls(t, m.walls)
        if not new:
            return []
        self.ask_replan(f"obstacle reported by {m.robot}")
        return [("event", None, self.event("obstacle", who, [], f"{len(new)} new walls reported by {m.robot} at t = {t:g} s"))]

    # ------------------------------------------------------------- clock
    def tick_complete(self) -> bool:
        """Every live robot has reported the current tick."""
        live = self.roster.clocked()
        return self.clock.reported_by(live) and not self.rounds.current.waits_on(live)

    def finished(self) -> bool:
        t = self.clock.now
        goals_done = all(g in self.visited or g in self.cut_off or g in self.unserved for g in range(len(self.scn.goals)))
        # A plan just sent: its stop times are known once its paths are in, and the
        # robots' trajectories bend where they were at its tick (a row their next
        # poses carry), so the mission ends a tick after it at the earliest.
        cur = self.rounds.current
        planned = (self.tick > cur.tick or not self.alive) and not cur.waits_on(self.alive)
        stopped = planned and all(cur.ends.get(i, 0.0) <= t + 1e-9 for i in self.alive) and not self.recovering
        return goals_done and stopped

    def next(self) -> list:
        """After a complete tick: replan if asked, then the next clock tick (or the end)."""
        out = []
        if self.refitter is not None and not self.done and self.tick >= 0:
            out += self.refitter.step()
        if self.pending_replan and not self.done:
            reason = "; ".join(self.pending_replan)
            self.pending_replan.clear()
            out += self.plan_round(reason)
        if self.aborted is not None:  # the mission_aborted event is out: stop every robot
            out.append(("clock", None, self.clock.stop()))
            return out
        if self.tick >= 0 and self.finished():
            out.append(("event", None, self.event("mission_done", None, sorted(self.visited), self._done_detail(), unserved=self.unvisited())))
            out.append(("clock", None, self.clock.stop()))
            return out
        out.append(("clock", None, self.clock.advance()))
        return out

    def _done_detail(self) -> str:
        detail = f"{len(self.visited)} of {len(self.scn.goals)} goals visited"
        left = self.unvisited()
        if left:
            shadow = self.shadowed()
            why = [f"{name}: {g}" for name, g in (("cannot be served connected by the robots left", sorted(self.unserved - self.visited - shadow)),
                                                 ("shut off by walls", sorted(self.cut_off - self.visited)),
                                                 ("shadowed: its robots drove back out of coverage twice", sorted(shadow))) if g]
            detail += f"; goals not visited: {left} ({'; '.join(why)})"
        return detail

    # ------------------------------------------------------------- result
    def unvisited(self) -> list[int]:
        """Goals (scenario indices) no robot has visited."""
        return sorted(set(range(len(self.scn.goals))) - self.visited)

    def trajectories(self) -> list[np.ndarray]:
        return self.state.trails()

    def metrics(self, signal=None) -> MissionMetrics:
        """The mission's metrics, links judged under ``signal`` (default: the world's
        radio, scenario ``world.signal``, else the prior)."""
        signal = self.scn.world_signal if signal is None else signal
        return mission_metrics(self.trajectories(), self.state.visits(), len(self.scn.goals), self.base, signal, self.state.map_epochs())

    def connected_now(self) -> tuple[int, int]:
        """(robots reaching the base station, live robots) at the current tick."""
        from fleet.metrics import adjacency, connectivity

        live = sorted(self.alive)
        if not live:
            return 0, 0
        P = np.array([[self.roster.pos[i] for i in live]])
        rc, _ = connectivity(adjacency(self.state.grid(), self.scn.world_signal, self.base, P))
        return int(rc[0, 1:].sum()), len(live)
