"""A robot agent's map of the mission: the scenario, the plans' signal model and the
world's, the plan's grid (the building with the walls its plan carries) and the grid of
the world as it is at a time (scripted obstacles included, reported or not)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from fleet.grid import Grid
from fleet.mission import problem_of
from fleet.planning.common import FieldCache, Planner
from fleet.scenario import Scenario, build_grid, scenario_from_message
from fleet.signal import SignalParams
from fleet.walls import Wall

__all__ = ["AgentMap", "walls_key"]


def walls_key(walls: Iterable[Wall]) -> tuple:
    """A set of walls as a key: each as a message carries it (floats)."""
    return tuple(sorted(((float(w.start[0]), float(w.start[1])), (float(w.end[0]), float(w.end[1])), w.material, float(w.thickness)) for w in walls))


@dataclass
class AgentMap:
    """What a robot agent knows of the building. ``signal`` shapes the paths (the prior,
    or the base station's refit that came with a plan); ``world`` draws the RSS (the
    scenario's ``world.signal``, else the prior). ``grid`` is the plan's map: the
    scenario's walls and ``extra_walls``, the obstacles its plan carries."""

    scenario: Scenario
    signal: SignalParams
    world: SignalParams
    grid: Grid
    cache: FieldCache  # fields of ``grid`` under ``signal``
    base: np.ndarray  # (2,) [m] the base station
    extra_walls: tuple = ()
    _true: tuple = (None, None)  # (walls key, grid) of the world as it is

    @classmethod
    def from_message(cls, msg: Mapping) -> AgentMap:
        scenario = scenario_from_message(msg)
        signal = SignalParams(**msg["signal"])
        # The building's own radio draws the RSS (scenario world.signal); the plans' model
        # (``signal``, the prior or the base station's refit) only shapes the paths.
        world = scenario.world if scenario.world is not None else signal
        grid = build_grid(scenario.map)
        return cls(scenario, signal, world, grid, FieldCache(grid, signal), np.asarray(scenario.base_station, float))

    def adopt(self, walls: tuple, signal: Mapping | None) -> None:
        """A plan's model and walls become the map's (``signal`` None: the model stays)."""
        if signal is not None and SignalParams(**signal) != self.signal:
            # The base station replanned with a model refitted to the RSS (--refit):
            # this plan's coverage is that model's.
            self.signal = SignalParams(**signal)
            self.cache = self.cache.with_signal(self.signal)  # (the wall counts and plain fields kept)
        if walls_key(walls) != walls_key(self.extra_walls):
            self.extra_walls = walls
            self.grid = build_grid(self.scenario.map, extra_walls=self.extra_walls)
            self.cache = FieldCache(self.grid, self.signal)

    def first_planner(self) -> Planner:
        """The planner before any plan (the scenario's own model): it sweeps the peers'
        paths that come before this robot's first plan."""
        return Planner(problem_of(self.scenario, self.grid), self.cache)

    def planner(self) -> Planner:
        """A planner on the plan's map and model."""
        return Planner(replace(problem_of(self.scenario, self.grid), signal=self.signal), self.cache)

    def true_grid(self, t: float) -> Grid:
        """The map with every wall that exists at ``t``: the plan's and the scripted
        obstacles' (what the radio sees, whether reported or not); the plan's grid
        itself when that is all."""
        walls = set(self.extra_walls) | {w for ev in self.scenario.events if ev.time <= t for w in ev.walls}
        if walls == set(self.extra_walls):
            return self.grid
        key = frozenset(walls)
        if self._true[0] != key:
            self._true = (key, build_grid(self.scenario.map, extra_walls=tuple(sorted(walls, key=lambda w: (w.start, w.end, w.material)))))
        return self._true[1]
