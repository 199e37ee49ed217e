"""A whole offline mission: plan, simulate, replan at obstacle events (Sect. 5.2 end,
Fig. 7), and measure. Pure: a Scenario in, a MissionResult out.

Planning uses the scenario's ``signal`` (the prior); the metrics judge the links under
the world's radio (``world.signal`` when the scenario gives one): what the team really
had. ``MissionResult.metrics_prior`` holds the planner's own view when they differ.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .grid import Grid, free_components
from .metrics import MissionMetrics, mission_metrics
from .planning import FieldCache, Plan, Problem, plan
from .replan import replan
from .scenario import Event, Scenario, build_grid
from .simulate import SENSING_RANGE, TICK, Visit, first_sensed, position_at, robot_rows, simulate
from .state import MissionState

__all__ = ["Part", "MissionResult", "run_mission", "problem_of", "field_cache", "snap_free", "cut_off_goals"]


@dataclass
class Part:
    """One planning round: from ``start`` [s], the goals (scenario indices) it planned."""

    start: float
    goals: list[int]
    plan: Plan
    walls_added: int = 0
    cut_off: list[int] = field(default_factory=list)  # goals a new wall shut off


@dataclass
class MissionResult:
    scenario: Scenario
    algorithm: str
    rows: list[np.ndarray]
    visits: list[Visit]
    metrics: MissionMetrics
    parts: list[Part] = field(default_factory=list)
    epochs: list[tuple[float, Grid]] = field(default_factory=list)
    # The metrics under the planning model (the scenario's signal), when the scenario's
    # world radio differs from it; ``metrics`` is judged under the world's model.
    metrics_prior: MissionMetrics | None = None

    @property
    def unserved(self) -> list[int]:
        seen = {v.goal for v in self.visits}
        return [g for g in range(len(self.scenario.goals)) if g not in seen]


def problem_of(scn: Scenario, grid: Grid | None = None) -> Problem:
    grid = grid if grid is not None else build_grid(scn.map)
    return Problem(grid, scn.signal, np.asarray(scn.base_station, float), scn.goal_array, scn.robot_array, scn.speed)


def snap_free(grid: Grid, p: np.ndarray) -> np.ndarray:
    """The nearest free cell centre to p (a robot caught by a new wall steps out)."""
    if grid.is_free(p):
        return p
    free = np.argwhere(~grid.walls)
    c = grid.center_of(free[:, 0], free[:, 1])
    return c[int(np.argmin(np.hypot(*(c - p).T)))]


def field_cache(scn: Scenario) -> FieldCache:
    """A field cache for comparing several planners on ``scn`` (see run_mission)."""
    return FieldCache(build_grid(scn.map), scn.signal, source=scn.map)


def run_mission(scn: Scenario, algorithm: str, cache: FieldCache | None = None, *, tick: float = TICK, sensing_range: float = SENSING_RANGE) -> MissionResult:
    """Plan ``scn`` with ``algorithm``, simulate it, replan when a robot senses the walls
    of an obstacle event, as a mission of processes does (``fleet mission`` gives the
    same trajectories and metrics):

    - an event's walls are known from the first clock tick (``tick`` [s]) at or after
      the event's time at which some robot is within ``sensing_range`` [m] of one of
      them (:func:`fleet.simulate.first_sensed`); events no robot comes near before
      the mission ends are never known. Events sensed at the same tick make one replan;
    - the replan is :func:`fleet.replan.replan` of the goals not yet visited from where
      the robots are (DPA-FMM's clustering when the mission's planner cannot serve them).

    cache: from :func:`field_cache` of the same scenario, shared between planners.
    """
    if cache is not None and cache.source is not scn.map:
        raise ValueError("run_mission: the field cache was made for another scenario's map (use field_cache(scn))")
    grid = cache.grid if cache is not None and cache.signal == scn.signal else build_grid(scn.map)
    # The mission's account (fleet.state, as the base station keeps it): rows and visits
    # are told to it as they happen, i.e. up to each obstacle event; ``ahead`` holds
    # what the current plan says comes after (its rows, its visits).
    state = MissionState(scn, first_grid=grid)
    prob = problem_of(scn, grid)
    goal_ids = list(range(len(scn.goals)))
    p = plan(prob, algorithm, cache)
    traj = simulate(p, scn.speed)
    parts = [Part(0.0, list(goal_ids), p)]
    ahead = list(traj.rows)
    ahead_visits = [Visit(goal_ids[v.goal], v.robot, v.time) for v in traj.visits]
    pending = list(scn.events)
    while pending:
        rows = _rows_now(state, ahead)
        sensed = _next_sensed(rows, pending, tick, sensing_range)
        if sensed is None:
            break  # no robot comes near the walls left: the mission never learns of them
        t_e, now, pending = sensed
        done_before = {v.goal for v in state.visit_log + ahead_visits if v.time <= t_e}
        new_walls = state.walls(t_e, [w for ev in now for w in ev.walls])
        if not new_walls:
            continue  # walls known already: the base station does not replan for them
        grid = state.grid()
        remaining = [g for g in range(len(scn.goals)) if g not in done_before]
        at = np.array([position_at(r, t_e)[0] for r in rows])  # where the robots are
        here = np.array([snap_free(grid, q) for q in at])  # where their new plan starts (a free cell)
        cut = cut_off_goals(grid, here, scn.goal_array, remaining)
        state.cut_off(cut)
        remaining = [g for g in remaining if g not in cut]
        # What happened up to the sensing tick is told; what the old plan had after it
        # is void.
        _tell_until(state, ahead, ahead_visits, at, t_e)
        ahead, ahead_visits = [np.zeros((0, 3)) for _ in ahead], []
        if not remaining:
            parts.append(Part(t_e, [], Plan(algorithm, []), len(new_walls), cut))
            continue
        sub = Problem(grid, scn.signal, prob.base, scn.goal_array[remaining], here, scn.speed)
        p2 = replan(sub, algorithm).plan
        parts.append(Part(t_e, remaining, p2, len(new_walls), cut))
        ahead, ahead_visits = _timed_from(p2, remaining, len(ahead), scn.speed, t_e)
    return _result(scn, algorithm, state, prob.base, ahead, ahead_visits, parts)


def _rows_now(state: MissionState, ahead: list[np.ndarray]) -> list[np.ndarray]:
    """Each robot's whole trajectory as known now: the rows told to ``state``, then
    the rows its current plan has ``ahead``."""
    return [np.vstack([np.asarray(state.rows[i], float), a]) if state.rows.get(i) else a for i, a in enumerate(ahead)]


def _next_sensed(rows: list[np.ndarray], pending: list[Event], tick: float, sensing_range: float) -> tuple[float, list[Event], list[Event]] | None:
    """The first tick at which a robot on ``rows`` senses the walls of a ``pending``
    event, the events sensed at that tick (one replan for them all) and the events
    still pending; None when no robot senses any before the mission ends."""
    # The mission's last tick: every robot at its end (the base station's finished()).
    end = tick * np.ceil(max(float(r[-1, 0]) for r in rows) / tick - 1e-9) if rows else 0.0
    sensed = first_sensed(rows, [(ev.time, [(w.start, w.end) for w in ev.walls]) for ev in pending], end, tick, sensing_range)
    known = [t for t in sensed if t is not None]
    if not known:
        return None
    t_e = min(known)
    now = [ev for ev, t in zip(pending, sensed) if t == t_e]
    later = [ev for ev, t in zip(pending, sensed) if t != t_e]
    return t_e, now, later


def cut_off_goals(grid: Grid, here: np.ndarray, goal_array: np.ndarray, remaining: list[int]) -> list[int]:
    """The goals of ``remaining`` in no free region that a robot (at ``here``, (N, 2)
    [m], free cells) is in.

    A new wall may shut goals off from every robot: they leave the plan and the part
    says so, instead of the replan failing on them. The base station's replans apply
    the same rule (with no robot at all every goal would be cut off: it asks only with
    robots).
    """
    labels = free_components(grid)
    robot_regions = {int(labels[grid.cell_of(h)]) for h in here}
    return [g for g in remaining if int(labels[grid.cell_of(goal_array[g])]) not in robot_regions]


def _tell_until(state: MissionState, ahead: list[np.ndarray], ahead_visits: list[Visit], at: np.ndarray, t_e: float) -> None:
    """Tell ``state`` the rows and visits of the current plan before the sensing tick
    ``t_e``. The trajectory bends where the robot is (``at``): its new plan's first
    leg goes on from the plan's start, a free cell, as a robot agent's does."""
    for i, (a, h) in enumerate(zip(ahead, at)):
        state.pose(i, np.vstack([a[a[:, 0] < t_e], [[t_e, h[0], h[1]]]]))
    for v in ahead_visits:
        if v.time <= t_e:
            state.visit(v.goal, v.robot, v.time)


def _timed_from(p2: Plan, remaining: list[int], n_robots: int, speed: float, t_e: float) -> tuple[list[np.ndarray], list[Visit]]:
    """The rows ahead of each of ``n_robots`` robots and the visits (scenario goal
    indices) under the replan ``p2`` of the goals ``remaining``, from ``t_e`` [s]."""
    ahead = [np.zeros((0, 3)) for _ in range(n_robots)]
    visits: list[Visit] = []
    for ri, rp in enumerate(p2.robots):
        # Timed from t_e with the legs' departures as the plan message gives them
        # (t_e + depart): the arithmetic of the robot agents and the base station.
        b, vs = robot_rows(rp.start, [replace(leg, depart=t_e + float(leg.depart)) for leg in rp.legs], speed, t_e)
        ahead[ri] = b[1:]
        visits += [Visit(remaining[g], ri, t) for g, t in vs]
    return ahead, visits


def _result(scn: Scenario, algorithm: str, state: MissionState, base: np.ndarray, ahead: list[np.ndarray], ahead_visits: list[Visit],
            parts: list[Part]) -> MissionResult:
    """Tell ``state`` what the last plan has left to do, then judge the whole mission
    under the world's radio (and under the planner's, when the two differ)."""
    for i, a in enumerate(ahead):
        state.pose(i, a)
    for v in ahead_visits:
        state.visit(v.goal, v.robot, v.time)
    rows, visits, epochs = state.trails(), state.visits(), state.map_epochs()
    m = mission_metrics(rows, visits, len(scn.goals), base, scn.world_signal, epochs)
    m_prior = None if scn.world_signal == scn.signal else mission_metrics(rows, visits, len(scn.goals), base, scn.signal, epochs)
    return MissionResult(scn, algorithm, rows, visits, m, parts, epochs, m_prior)
