"""What a mission's state is at time t: one reducer, fed one message at a time.

The base station (``fleet_basestation.node``), the log readers (``fleet_tools.logdata``, and
through it ``fleet metrics``, ``replay``, ``figure``, ``fit``) and the offline mission
(:func:`fleet.mission.run_mission`) all keep the same account of a mission: each
robot's trajectory rows, the goal visits, the extra walls and the map epochs they make,
the goals walls shut off, the robots lost and back. :class:`MissionState` is that
account; each caller keeps its own decisions (which goal counts as visited, when to
replan) and tells the state what happened:

- :meth:`MissionState.pose`: the ``trail`` rows of a robot's pose; a row older than the
  robot's last row (by more than 1e-12 s) is skipped (a tick replayed, a trail resent);
- :meth:`MissionState.visit`: a goal visited by a robot at a time;
- :meth:`MissionState.walls`: walls known from time t; those not known yet make a new
  map epoch with every extra wall known so far, a wall already known is ignored;
- :meth:`MissionState.lost`, :meth:`MissionState.rejoined`: a robot's link lost, back;
- :meth:`MissionState.cut_off`: goals the walls shut off from every robot.

Read-outs: :meth:`trails` (per robot (K, 3) [t, x, y], the scenario's start row for a
robot with none), :meth:`visits` (sorted by (time, goal)), :attr:`wall_epochs` ([(t,
walls in force)] after the start), :meth:`map_epochs` ([(t, Grid)], the grids built
once, when first asked for), :attr:`goals_cut_off`, :attr:`lost_at`, :attr:`rejoins`.
Pure: no I/O, no clock; the same messages give the same state.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .grid import Grid
from .scenario import MapSpec, Scenario, Wall, build_grid
from .simulate import Visit

__all__ = ["MissionState", "Row", "TRAIL_SLACK", "epoch_grids"]

TRAIL_SLACK = 1e-12  # [s] a trail row this much older than the last row kept is still kept

Row = tuple[float, float, float]  # [t, x, y] [s, m, m]


def epoch_grids(mp: MapSpec, wall_epochs: Iterable[tuple[float, Sequence[Wall]]], first: Grid | None = None) -> list[tuple[float, Grid]]:
    """[(from time [s], grid)]: the map from 0 (``first`` when given: the same map's
    grid, built already), then with each set of extra walls in force from its time on
    (the ``epochs`` of :func:`fleet.metrics.mission_metrics`)."""
    out = [(0.0, first if first is not None else build_grid(mp))]
    for t, walls in wall_epochs:
        out.append((float(t), build_grid(mp, extra_walls=tuple(walls))))
    return out


@dataclass
class MissionState:
    """A mission's state, updated one message at a time (see the module docstring)."""

    scenario: Scenario
    rows: dict[int, list[Row]] = field(default_factory=dict)  # robot -> rows kept, in order
    visit_log: list[Visit] = field(default_factory=list)  # in the order they were told
    extra_walls: list[Wall] = field(default_factory=list)  # every extra wall known, first told first
    wall_epochs: list[tuple[float, tuple[Wall, ...]]] = field(default_factory=list)  # (from time, extra walls in force)
    lost_at: dict[int, float] = field(default_factory=dict)  # robot -> time lost (while lost)
    rejoins: list[tuple[int, float, float]] = field(default_factory=list)  # (robot, time lost, time back)
    goals_cut_off: set[int] = field(default_factory=set)
    first_grid: Grid | None = field(default=None, repr=False, compare=False)  # the map's grid, when the caller has it
    _grids: list[Grid] = field(default_factory=list, repr=False, compare=False)  # grids of the epochs built so far

    # ------------------------------------------------------------- messages
    def pose(self, robot: int, trail: Iterable[Sequence[float]]) -> tuple[int, int]:
        """A pose's trail rows [t, x, y] for ``robot``; returns the range [a, b) of the
        rows kept in ``rows[robot]`` (rows older than the last kept are skipped)."""
        r = self.rows.setdefault(robot, [])
        a = len(r)
        for t, x, y in trail:
            if r and t < r[-1][0] - TRAIL_SLACK:
                continue
            r.append((float(t), float(x), float(y)))
        return a, len(r)

    def visit(self, goal: int, robot: int, time: float) -> Visit:
        v = Visit(int(goal), int(robot), float(time))
        self.visit_log.append(v)
        return v

    def walls(self, t: float, walls: Iterable[Wall]) -> list[Wall]:
        """Walls known from ``t`` [s]; returns those that were new (none: no new epoch)."""
        known = set(self.extra_walls)
        new = []
        for w in walls:
            if w not in known:
                new.append(w)
                known.add(w)
        if new:
            self.extra_walls.extend(new)
            self.wall_epochs.append((float(t), tuple(self.extra_walls)))
        return new

    def lost(self, robot: int, t: float) -> bool:
        """``robot`` lost at ``t``; False (nothing changes) when it is lost already."""
        if robot in self.lost_at:
            return False
        self.lost_at[robot] = float(t)
        return True

    def rejoined(self, robot: int, t: float) -> float | None:
        """``robot`` back at ``t``; returns the time it was lost (None: it was not lost,
        nothing changes)."""
        if robot not in self.lost_at:
            return None
        t_lost = self.lost_at.pop(robot)
        self.rejoins.append((robot, t_lost, float(t)))
        return t_lost

    def cut_off(self, goals: Iterable[int]) -> None:
        self.goals_cut_off.update(int(g) for g in goals)

    # ------------------------------------------------------------- read-outs
    def trail(self, robot: int) -> np.ndarray:
        """(K, 3) [t, x, y] of ``robot``: its rows, or its start at t = 0 when it has none."""
        r = self.rows.get(robot)
        if not r:
            s = self.scenario.robots[robot]
            return np.array([[0.0, float(s[0]), float(s[1])]])
        return np.asarray(r, float)

    def trails(self) -> list[np.ndarray]:
        """Every robot's :meth:`trail`, in robot order."""
        return [self.trail(i) for i in range(len(self.scenario.robots))]

    def visits(self) -> list[Visit]:
        """The visits, sorted by (time, goal) (a stable sort: ties keep their order)."""
        return sorted(self.visit_log, key=lambda v: (v.time, v.goal))

    def grid(self, epoch: int = -1) -> Grid:
        """The grid of map epoch ``epoch`` (0: the map alone; -1: the latest), built
        once, when first asked for."""
        k = epoch if epoch >= 0 else len(self.wall_epochs) + 1 + epoch
        if not 0 <= k <= len(self.wall_epochs):
            raise IndexError(f"map epoch {epoch} of {len(self.wall_epochs) + 1}")
        while len(self._grids) <= k:
            j = len(self._grids)
            if j == 0:
                self._grids.append(self.first_grid if self.first_grid is not None else build_grid(self.scenario.map))
            else:
                self._grids.append(build_grid(self.scenario.map, extra_walls=self.wall_epochs[j - 1][1]))
        return self._grids[k]

    def map_epochs(self) -> list[tuple[float, Grid]]:
        """[(from time [s], grid)]: the map from 0, then each wall epoch's (see
        :func:`epoch_grids`; the grids are cached)."""
        return [(0.0, self.grid(0))] + [(t, self.grid(k + 1)) for k, (t, _) in enumerate(self.wall_epochs)]
