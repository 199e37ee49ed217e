"""A whole offline mission: plan, simulate, replan at obstacle events (Sect. 5.2 end,
Fig. 7), and measure. Pure: a Scenario in, a MissionResult out.

Planning uses the scenario's ``signal`` (the prior); the metrics judge the links under
the world's radio (``world.signal`` when the scenario gives one): what the team really
had. ``MissionResult.metrics_prior`` holds the planner's own view when they differ.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .grid import Grid, free_components
from .metrics import MissionMetrics, mission_metrics
from .planning import FieldCache, Plan, Problem, plan
from .scenario import Scenario, build_grid
from .simulate import Visit, position_at, simulate
from .state import MissionState

__all__ = ["Part", "MissionResult", "run_mission", "problem_of", "field_cache", "snap_free"]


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


def run_mission(scn: Scenario, algorithm: str, cache: FieldCache | None = None) -> MissionResult:
    """Plan ``scn`` with ``algorithm``, simulate it, replan at each obstacle event.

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

    def rows_now() -> list[np.ndarray]:
        return [np.vstack([np.asarray(state.rows[i], float), a]) if state.rows.get(i) else a for i, a in enumerate(ahead)]

    for ev in scn.events:
        t_e = ev.time
        visits = state.visit_log + ahead_visits
        done_before = {v.goal for v in visits if v.time <= t_e}
        rows = rows_now()
        end = max(float(r[-1, 0]) for r in rows) if rows else 0.0
        if t_e >= end and len(done_before) == len({v.goal for v in visits}):
            continue  # the mission was over before the event
        if not state.walls(t_e, ev.walls):
            continue  # walls known already: the map and the plan stay as they are
        grid = state.grid()
        remaining = [g for g in range(len(scn.goals)) if g not in done_before]
        here = np.array([snap_free(grid, position_at(r, t_e)[0]) for r in rows])
        # A new wall may shut goals off from every robot: they leave the plan and the
        # part says so, instead of the replan failing on them.
        labels = free_components(grid)
        robot_regions = {int(labels[grid.cell_of(h)]) for h in here}
        cut = [g for g in remaining if int(labels[grid.cell_of(scn.goal_array[g])]) not in robot_regions]
        state.cut_off(cut)
        remaining = [g for g in remaining if g not in cut]
        # What happened up to the event is told; what the old plan had after it is void.
        for i, a in enumerate(ahead):
            state.pose(i, a[a[:, 0] < t_e])
        for v in ahead_visits:
            if v.time <= t_e:
                state.visit(v.goal, v.robot, v.time)
        ahead = [np.array([[t_e, h[0], h[1]]]) for h in here]
        ahead_visits = []
        if not remaining:
            parts.append(Part(t_e, [], Plan(algorithm, []), len(ev.walls), cut))
            continue
        sub = Problem(grid, scn.signal, prob.base, scn.goal_array[remaining], here, scn.speed)
        p2 = plan(sub, algorithm)
        parts.append(Part(t_e, remaining, p2, len(ev.walls), cut))
        tr2 = simulate(p2, scn.speed)
        for i, b in enumerate(tr2.rows):
            b = b.copy()
            b[:, 0] += t_e
            if len(b) > 1:
                ahead[i] = np.vstack([ahead[i], b[1:]])
        ahead_visits = [Visit(remaining[v.goal], v.robot, v.time + t_e) for v in tr2.visits]
    for i, a in enumerate(ahead):
        state.pose(i, a)
    for v in ahead_visits:
        state.visit(v.goal, v.robot, v.time)
    rows, visits, epochs = state.trails(), state.visits(), state.map_epochs()
    m = mission_metrics(rows, visits, len(scn.goals), prob.base, scn.world_signal, epochs)
    m_prior = None if scn.world_signal == scn.signal else mission_metrics(rows, visits, len(scn.goals), prob.base, scn.signal, epochs)
    return MissionResult(scn, algorithm, rows, visits, m, parts, epochs, m_prior)
