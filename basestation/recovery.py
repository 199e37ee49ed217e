"""The base station's account of robots driving back into coverage (part of
:class:`fleet_basestation.node.BaseStation`).

A robot out of coverage drives back to its last connected point (its poses say
``recovering`` with the point); once there, its remaining goals are replanned. A goal
whose robots had to drive back twice is shadowed by something the map lacks: it leaves
the plan (unserved).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from fleet.messages import PoseMsg

from .rounds import PlanRounds

__all__ = ["DriveBacks"]


@dataclass
class DriveBacks:
    rounds: PlanRounds  # the plan in force and the goals visited
    event: Callable[..., dict]  # builds a fleet.Event (BaseStation.event)
    ask_replan: Callable[[str], None]  # asks for a replan at the next round, saying why
    recovering: dict = field(default_factory=dict)  # robot -> goals it had when it started to drive back
    recoveries: dict = field(default_factory=dict)  # goal -> times a robot sent to it had to drive back
    modes: dict = field(default_factory=dict)  # robot -> its --recover mode, as its poses say

    def on_pose(self, i: int, msg: PoseMsg) -> list:
        """The recovery events robot ``i``'s pose starts or ends."""
        t = float(msg.sim_time)
        if msg.state == "recovering" and i not in self.recovering:
            goals = self.rounds.goals_of(i)
            self.recovering[i] = goals
            for g in goals:
                self.recoveries[g] = self.recoveries.get(g, 0) + 1
            self.rounds.current.expected[i] = []  # its old plan is void
            x, y = msg.back_to
            return [("event", None, self.event("recovery", i, goals, f"r{i} out of coverage at t = {t:g} s: drives back to its last connected point "
                                               f"({x:.2f}, {y:.2f}) (--recover {self.modes.get(i, 'back')})"))]
        if msg.state != "recovering" and i in self.recovering:
            goals = self.recovering.pop(i)
            self.ask_replan(f"r{i} back in coverage")
            x, y = msg.pose.xy
            return [("event", None, self.event("recovery", i, goals, f"r{i} back in coverage at t = {t:g} s at ({x:.2f}, {y:.2f})"))]
        return []

    def shadowed(self) -> set[int]:
        """Goals whose robots had to drive back out of the shadow twice: unservable."""
        return {g for g, k in self.recoveries.items() if k >= 2 and g not in self.rounds.visited}

    def replanned(self, robots: list) -> None:
        """A new plan for ``robots`` ends their drives back."""
        self.recovering = {i: g for i, g in self.recovering.items() if i not in robots}
