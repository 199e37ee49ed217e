"""The base station's robot roster (part of :class:`fleet_basestation.node.BaseStation`).

Which robots are in the mission and where each was last seen: a robot joins when its
liveliness token appears, is lost when the token goes, and rejoins when it comes back.
A robot back may have moved while cut off (``--recover back``: it drove back into
coverage), so it is planned for again only from a pose it sent since: it says hello when
it sees the base station again (a pose with ``rejoin``; until then the clock does not
wait for it), the next tick's pose says where it is, and the replan follows. A hello in
state ``lost`` is a new process with no past: it is where it was last seen and is
replanned at once. (The times lost and back are :class:`fleet.state.MissionState`'s.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fleet.messages import PoseMsg
from fleet.scenario import Scenario
from fleet.state import MissionState

from .clock import Clock

__all__ = ["Roster"]


@dataclass
class Roster:
    scn: Scenario
    state: MissionState
    clock: Clock
    event: Callable[..., dict]  # builds a fleet.Event (BaseStation.event)
    ask_replan: Callable[[str], None]  # asks for a replan at the next round, saying why
    alive: set = field(default_factory=set)
    awaiting: set = field(default_factory=set)  # rejoined robots not heard from yet (the clock does not wait for them)
    rejoining: set = field(default_factory=set)  # rejoined robots whose first pose since is not in yet
    stash: dict = field(default_factory=dict)  # robot -> a rejoin pose that came before its token

    def __post_init__(self) -> None:
        self.pos = {i: np.asarray(p, float) for i, p in enumerate(self.scn.robots)}  # robot index -> (2,) [m] last seen

    def clocked(self) -> set:
        """The robots the clock waits for."""
        return self.alive - self.awaiting

    def plannable(self) -> list:
        """The robots a plan made now can use (a rejoining robot: from its next pose)."""
        return sorted(self.alive - self.awaiting - self.rejoining)

    def on_alive(self, i: int) -> list:
        """Robot ``i``'s liveliness token appeared: before the mission starts that is a
        robot joining; a robot lost earlier (its link was cut, it was hung) rejoins."""
        if i not in self.state.lost_at:
            self.alive.add(i)
            return []
        if self.clock.done or self.clock.tick < 0:
            return []
        t = self.clock.tick * self.clock.dt
        t_lost = self.state.rejoined(i, t)
        self.alive.add(i)
        self.awaiting.add(i)
        self.clock.heard(i, self.clock.tick)
        if i in self.stash:
            self.hello(i, self.stash.pop(i))
        return [("event", None, self.event("robot_rejoined", i, [], f"r{i} rejoined at t = {t:g} s (lost at t = {t_lost:g} s)"))]

    def hello(self, i: int, msg: PoseMsg) -> None:
        """Robot ``i`` sees the base station again (a pose with ``rejoin``)."""
        if i in self.state.lost_at:
            if not self.clock.done:
                self.stash[i] = msg  # ahead of its token
            return
        if i not in self.awaiting:
            return
        self.awaiting.discard(i)
        # The tick under way may have gone out before it was back: its next one counts.
        self.clock.heard(i, self.clock.tick)
        if msg.state == "lost":
            self.ask_replan(f"r{i} rejoined")
        else:
            self.rejoining.add(i)

    def posed(self, i: int) -> None:
        """Robot ``i``'s pose came in: a rejoining robot's first says where to replan it from."""
        if i in self.rejoining:
            self.rejoining.discard(i)
            self.ask_replan(f"r{i} rejoined")

    def gone(self, i: int) -> bool:
        """Robot ``i``'s token went: it is lost now (False: it was not in the mission)."""
        if i not in self.alive:
            return False
        self.alive.discard(i)
        self.awaiting.discard(i)
        self.rejoining.discard(i)
        self.state.lost(i, self.clock.now)
        return True
