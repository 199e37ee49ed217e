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
from .scenario import Scenario, Wall, build_grid
from .simulate import Visit, position_at, simulate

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
    epochs = [(0.0, grid)]
    prob = problem_of(scn, grid)
    goal_ids = list(range(len(scn.goals)))
    p = plan(prob, algorithm, cache)
    traj = simulate(p, scn.speed)
    parts = [Part(0.0, list(goal_ids), p)]
    rows = traj.rows
    visits = [Visit(goal_ids[v.goal], v.robot, v.time) for v in traj.visits]
    extra: list[Wall] = []
    for ev in scn.events:
        t_e = ev.time
        done_before = {v.goal for v in visits if v.time <= t_e}
        end = max(float(r[-1, 0]) for r in rows) if rows else 0.0
        if t_e >= end and len(done_before) == len({v.goal for v in visits}):
            continue  # the mission was over before the event
        extra.extend(ev.walls)
        grid = build_grid(scn.map, extra_walls=tuple(extra))
        epochs.append((t_e, grid))
        remaining = [g for g in range(len(scn.goals)) if g not in done_before]
        here = np.array([snap_free(grid, position_at(r, t_e)[0]) for r in rows])
        # A new wall may shut goals off from every robot: they leave the plan and the
        # part says so, instead of the replan failing on them.
        labels = free_components(grid)
        robot_regions = {int(labels[grid.cell_of(h)]) for h in here}
        cut = [g for g in remaining if int(labels[grid.cell_of(scn.goal_array[g])]) not in robot_regions]
        remaining = [g for g in remaining if g not in cut]
        cut_rows = []
        for r, h in zip(rows, here):
            keep = r[r[:, 0] < t_e]
            cut_rows.append(np.vstack([keep, [[t_e, h[0], h[1]]]]))
        visits = [v for v in visits if v.time <= t_e]
        if not remaining:
            rows = cut_rows
            parts.append(Part(t_e, [], Plan(algorithm, []), len(ev.walls), cut))
            continue
        sub = Problem(grid, scn.signal, prob.base, scn.goal_array[remaining], here, scn.speed)
        p2 = plan(sub, algorithm)
        parts.append(Part(t_e, remaining, p2, len(ev.walls), cut))
        tr2 = simulate(p2, scn.speed)
        rows = []
        for a, b in zip(cut_rows, tr2.rows):
            b = b.copy()
            b[:, 0] += t_e
            rows.append(np.vstack([a, b[1:]]) if len(b) > 1 else a)
        visits += [Visit(remaining[v.goal], v.robot, v.time + t_e) for v in tr2.visits]
    visits.sort(key=lambda v: (v.time, v.goal))
    m = mission_metrics(rows, visits, len(scn.goals), prob.base, scn.world_signal, epochs)
    m_prior = None if scn.world_signal == scn.signal else mission_metrics(rows, visits, len(scn.goals), prob.base, scn.signal, epochs)
    return MissionResult(scn, algorithm, rows, visits, m, parts, epochs, m_prior)
