"""The base station's planning rounds (part of :class:`fleet_basestation.node.BaseStation`).

A round plans the goals left (not visited, not shut off by walls, not shadowed) with the
robots the plan can use, from where they are, and sends each robot its tasks
(``fleet.Plan``: targets, departure times, each leg's planning priority and relays, no
paths and no coverage). The first round runs the mission's planner as asked; a replan
uses the robots left, with DPA-FMM's clustering when the planner cannot (paper Sect.
5.2). The robots plan their CA-FMM paths and publish them; with a robot's paths in, the
plan in force (:class:`CurrentPlan`) knows when it stops and when it visits each goal,
and its poses are matched against those visits.

The goal account lives here too: the goals visited and the goals no plan can serve
connected (``unserved``); the goals walls shut off are :class:`fleet.state.MissionState`'s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fleet.errors import FleetError, InfeasibleDeployment
from fleet.grid import Grid
from fleet.messages import Leg as PlanLeg
from fleet.messages import PlanMsg
from fleet.mission import cut_off_goals, snap_free
from fleet.names import robot_id
from fleet.planning import Plan, Problem, plan
from fleet.planning.common import FieldCache, Leg
from fleet.replan import Replan, replan
from fleet.scenario import Scenario
from fleet.signal import SignalParams
from fleet.simulate import robot_rows
from fleet.state import MissionState

from .clock import Clock

__all__ = ["CurrentPlan", "PlanRounds"]

_r = robot_id


@dataclass
class CurrentPlan:
    """The plan in force: made at ``t0`` [s] (tick ``tick``) with ``signal``, for the
    robots ``start`` names; its legs, the paths heard of, and what they make of it."""

    t0: float = 0.0
    tick: int = -1  # (-1: no plan yet)
    signal: SignalParams | None = None  # the model the plan was made with
    start: dict = field(default_factory=dict)  # robot index -> where its plan starts (a free cell)
    legs: dict = field(default_factory=dict)  # robot index -> [goal or None] of each leg
    pending: set = field(default_factory=set)  # (robot, leg) paths not yet heard of
    paths: dict = field(default_factory=dict)  # robot -> leg -> (depart, path)
    expected: dict = field(default_factory=dict)  # robot -> [(goal, visit time)]
    ends: dict = field(default_factory=dict)  # robot index -> planned stop time
    coverage: list = field(default_factory=list)  # (goal or None, target (2,), sources (S, 2)) of each leg

    @classmethod
    def made(cls, t0: float, tick: int, signal: SignalParams, start: dict) -> CurrentPlan:
        """A new plan for the robots of ``start``, none of its legs in yet: each robot
        stops where it is until its paths say otherwise."""
        return cls(t0, tick, signal, dict(start), legs={i: [] for i in start}, paths={i: {} for i in start},
                   expected={i: [] for i in start}, ends={i: t0 for i in start})

    def has_leg(self, i: int, leg: int) -> bool:
        return 0 <= leg < len(self.legs.get(i, []))

    def heard(self, i: int, leg: int, depart: float, path: np.ndarray, speed: float) -> None:
        """Robot ``i``'s path for ``leg``. With all its legs in, its timed trajectory is
        known here as the robot computes it: when it stops, and when it visits each
        goal (the end of each visit leg, as fleet.simulate counts it)."""
        self.pending.discard((i, leg))
        self.paths[i][leg] = (depart, path)
        if len(self.paths[i]) == len(self.legs[i]):
            legs = [Leg(self.paths[i][k][1], self.paths[i][k][0], "visit" if g is not None else "relay", g) for k, g in enumerate(self.legs[i])]
            rows, visits = robot_rows(self.start[i], legs, speed, self.t0)
            self.ends[i] = float(rows[-1, 0])
            self.expected[i] = visits

    def waits_on(self, robots: set) -> bool:
        """A path of one of ``robots`` is not in yet."""
        return any(i in robots for i, _ in self.pending)


@dataclass
class PlanRounds:
    scn: Scenario
    algorithm: str
    mission: str
    state: MissionState
    clock: Clock
    event: Callable[..., dict]  # builds a fleet.Event (BaseStation.event)
    seq: int = -1  # the round under way (-1: none yet)
    visited: set = field(default_factory=set)
    unserved: set = field(default_factory=set)  # goals no plan could serve connected
    aborted: str | None = None  # why the mission was aborted (a base-station error)

    def __post_init__(self) -> None:
        self.grid = self.state.grid(0)
        self.base = np.asarray(self.scn.base_station, float)
        self.signal = self.scn.signal  # the model the next plan uses: the prior, or the latest refit
        self.cache = FieldCache(self.grid, self.signal, source=self.scn.map)
        self.current = CurrentPlan(signal=self.signal)

    def adopt(self, signal: SignalParams) -> None:
        """Plan with ``signal`` from the next round on (a refit)."""
        if signal != self.signal:
            self.signal = signal
            self.cache = self.cache.with_signal(signal)  # (what does not depend on the model kept)

    def goals_of(self, i: int) -> list:
        """The goals robot ``i``'s plan has that no robot has visited."""
        return [g for g in self.current.legs.get(i, []) if g is not None and g not in self.visited]

    # ------------------------------------------------------------- a round
    def plan_round(self, reason: str, live: list, pos: dict, shadow: set) -> list:
        """Plan the goals not yet visited (nor ``shadow``ed) with the ``live`` robots from
        where they are (``pos``): the plan or replan event, then each robot's plan."""
        grid = self.state.grid()
        here = {i: snap_free(grid, pos[i]) for i in live}
        remaining, cut = self._goals_left(grid, live, here, shadow)
        self.seq += 1
        self.current = CurrentPlan.made(self.clock.now, self.clock.tick, self.signal, here)
        out: list = []
        method = None
        if remaining and live:
            try:
                r = self._solve(grid, remaining, live, here)
            except InfeasibleDeployment as e:  # too few robots for the first plan: nothing to do
                self.unserved.update(remaining)
                return [("event", None, self.event("plan", None, remaining, f"{reason}: infeasible: {e}", method=self.algorithm, unserved=remaining))]
            except Exception as e:  # a node must not die of a plan: report it and end
                self.aborted = f"{reason}: planning failed: " + (str(e) if isinstance(e, FleetError) else f"{type(e).__name__}: {e}")
                return [("event", None, self.event("mission_aborted", None, remaining, self.aborted))]
            method = r.method
            self.unserved = {remaining[g] for g in r.plan.unserved}
            out = self._tasks(r.plan, remaining, live, here)
            detail = self._detail(reason, r, remaining, live)
        elif remaining:
            self.unserved.update(remaining)
            detail = f"{reason}: no robot left for goals {remaining}"
        else:
            detail = f"{reason}: nothing left to plan"
            # Every robot stops where it is (its old plan may go on towards a goal a
            # wall has shut off): a plan without legs.
            out = [("plan", _r(i), self._plan_msg(i, here[i], [], None)) for i in live]
        detail += self._left_out(cut, shadow)
        left = sorted(set(cut) | (self.unserved & set(remaining)) | shadow)
        out.insert(0, ("event", None, self.event("plan" if self.seq == 0 else "replan", None, remaining, detail, method=method, unserved=left)))
        return out

    def _goals_left(self, grid: Grid, live: list, here: dict, shadow: set) -> tuple[list, list]:
        """(the goals to plan, the goals walls have shut off from every live robot now)."""
        remaining = [g for g in range(len(self.scn.goals)) if g not in self.visited and g not in self.state.goals_cut_off and g not in shadow]
        # With no robot left nothing is shut off by walls: the goals are just unserved.
        cut = cut_off_goals(grid, np.array([here[i] for i in live]), self.scn.goal_array, remaining) if live else []
        self.state.cut_off(cut)
        return [g for g in remaining if g not in cut], cut

    def _solve(self, grid: Grid, remaining: list, live: list, here: dict) -> Replan:
        prob = Problem(grid, self.signal, self.base, self.scn.goal_array[remaining], np.array([here[i] for i in live]), self.scn.speed)
        cache = self.cache if grid is self.grid else None
        # The first plan is the mission's planner as asked; a replan uses the robots
        # left, with DPA-FMM's clustering when the planner cannot.
        return Replan(plan(prob, self.algorithm, cache), self.algorithm) if self.seq == 0 else replan(prob, self.algorithm, cache)

    def _tasks(self, p: Plan, remaining: list, live: list, here: dict) -> list:
        """Each live robot's fleet.Plan; the plan in force learns its legs."""
        out = []
        cur = self.current
        for k, i in enumerate(live):
            rp = p.robots[k]
            legs = []
            for leg in rp.legs:
                goal = None if leg.goal is None else remaining[leg.goal]
                legs.append(
                    PlanLeg(
                        kind=leg.kind,
                        goal=goal,
                        target=(float(leg.path[-1][0]), float(leg.path[-1][1])),
                        depart=cur.t0 + float(leg.depart),
                        # no coverage: the robot plans it from its peers' paths
                        planner=leg.planner,
                        priority=int(leg.priority),
                        relays=None if leg.relays is None else tuple(_r(live[k]) for k in leg.relays),
                    )
                )
                cur.legs[i].append(goal)
                cur.pending.add((i, len(cur.legs[i]) - 1))
                cur.coverage.append((goal, np.asarray(leg.path[-1], float), np.asarray(leg.sources, float).reshape(-1, 2)))
            out.append(("plan", _r(i), self._plan_msg(i, here[i], legs, rp.relay_at)))
        return out

    def _detail(self, reason: str, r: Replan, remaining: list, live: list) -> str:
        """The plan event's detail: what was planned, by which method, how it holds."""
        detail = f"{reason}: {len(remaining)} goals, {len(live)} robots"
        if r.why:
            detail += f", {r.method} ({r.why})"
        c = r.plan.diagnostics.get("dp_condition")
        if c:
            detail += f", d(tau_f)/d_cov = {c['ratio']} (N = {c['N']}, {'holds' if c['holds'] else 'does not hold'})"
        if self.unserved:
            detail += f", goals that cannot be served connected: {sorted(self.unserved)}"
        return detail

    def _left_out(self, cut: list, shadow: set) -> str:
        """The detail's tail on the goals the round left out; shadowed goals become unserved."""
        detail = ""
        if cut:
            detail += f", goals shut off by walls: {cut}"
        if shadow:
            self.unserved |= shadow
            detail += f", goals whose robots drove back out of coverage twice (an obstacle the map lacks shadows them): {sorted(shadow)}"
        return detail

    def _plan_msg(self, i: int, start: np.ndarray, legs: list[PlanLeg], relay_at: np.ndarray | None) -> dict:
        return PlanMsg(
            mission=self.mission,
            robot=_r(i),
            seq=self.seq,
            sim_time=self.current.t0,
            algorithm=self.algorithm,
            start=(float(start[0]), float(start[1])),
            legs=tuple(legs),
            relay_at=None if relay_at is None else (float(relay_at[0]), float(relay_at[1])),
            walls=tuple(self.state.extra_walls),
            # (a plan made with a refitted model says which)
            signal=self.signal.to_dict() if self.signal != self.scn.signal else None,
        ).to_dict()

    # ------------------------------------------------------------- visits
    def reached(self, i: int, rows: list) -> list:
        """The goals robot ``i`` visits on its new trajectory ``rows`` [(t, x, y)]: a goal
        is visited when the robot ends its visit leg there, at the time its own
        trajectory says (not when it merely passes the point)."""
        out = []
        for t, x, y in rows:
            for g, tv in self.current.expected.get(i, []):
                if g in self.visited or abs(t - tv) > 1e-9:
                    continue
                gx, gy = self.scn.goals[g]
                if abs(x - gx) < 1e-6 and abs(y - gy) < 1e-6:
                    self.visited.add(g)
                    v = self.state.visit(g, i, t)
                    out.append(("event", None, self.event("goal_reached", i, [g], f"goal {g} reached by r{i} at t = {t:g} s", visit_time=v.time)))
        return out
