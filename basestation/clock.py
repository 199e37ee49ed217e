"""The base station's lockstep simulation clock (part of :class:`fleet_basestation.node.BaseStation`).

Tick k+1 goes out only once every robot the clock waits for has reported its pose for
tick k, so a mission's results never depend on OS scheduling. The clock keeps the tick,
the last tick each robot reported, and whether the mission has ended; it builds the
``fleet.Clock`` messages.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

__all__ = ["Clock"]


@dataclass
class Clock:
    mission: str
    dt: float  # [s] simulation time per tick
    tick: int = -1  # the tick under way (-1: the mission has not started)
    reported: dict = field(default_factory=dict)  # robot index -> last tick reported
    done: bool = False  # the mission has ended: the last clock message said stop

    @property
    def now(self) -> float:
        """[s] sim time of the tick under way (0 before the first)."""
        return max(self.tick, 0) * self.dt

    def heard(self, i: int, tick: int) -> None:
        """Robot ``i`` has reported ``tick`` (a report of an older tick counts for nothing)."""
        self.reported[i] = max(self.reported.get(i, -1), tick)

    def reported_by(self, robots: Iterable[int]) -> bool:
        """Every one of ``robots`` has reported the tick under way."""
        return all(self.reported.get(i, -1) >= self.tick for i in robots)

    def advance(self) -> dict:
        """The next tick's fleet.Clock message."""
        self.tick += 1
        return self._msg(self.tick, False)

    def stop(self) -> dict:
        """The fleet.Clock message that stops every robot: the mission has ended."""
        self.done = True
        return self._msg(max(self.tick, 0), True)

    def _msg(self, tick: int, stop: bool) -> dict:
        return {"mission": self.mission, "tick": tick, "sim_time": tick * self.dt, "dt": self.dt, "stop": stop}
