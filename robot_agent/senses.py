"""What a robot agent senses each tick: the RSS to the base station and to every live
peer (at the peer's position on its published legs), by the world's signal model with
multipath drawn from its own seeded generator; and a scripted obstacle (scenario
``events``) once it exists and the robot comes within sensing range."""

from __future__ import annotations

import numpy as np

from fleet.messages import ObstacleMsg, RssMeasurement, RssMsg
from fleet.names import robot_index
from fleet.signal import measure_rss
from fleet.simulate import segment_distance
from fleet.walls import Wall

from .peers import PeerTracks
from .world import AgentMap, walls_key

__all__ = ["Senses"]


class Senses:
    """State: ``seed``, the key of the robot's multipath draws (the mission seed, the
    robot index); ``reported``, the walls keys of the obstacles already reported (by
    anyone)."""

    def __init__(self, robot: str, mission: str, sensing_range: float, amap: AgentMap, peers: PeerTracks, seed: tuple[int, int]) -> None:
        self.robot, self.mission, self.sensing_range = robot, mission, sensing_range
        self.map, self.peers, self.seed = amap, peers, seed
        self.reported: set = set()

    def rss(self, t: float, pos: np.ndarray, tick: int) -> RssMsg:
        """The tick's report: to the base station and to every peer it has legs of.
        The multipath of each is drawn from a generator of the tick, one draw per robot
        of the mission whether measured or not: which peers' paths have come by a tick
        can depend on scheduling, and must not change what the others measure."""
        names = ["base"] + self.peers.names()
        q = np.vstack([self.map.base[None], self.peers.positions(names[1:], t)])
        z = np.random.default_rng([*self.seed, tick]).standard_normal(len(self.map.scenario.robots) + 1)
        z = z[[0] + [robot_index(n) + 1 for n in names[1:]]]
        vals = measure_rss(self.map.grid, self.map.world, np.broadcast_to(pos, q.shape), q, z=z)
        return RssMsg(
            mission=self.mission,
            robot=self.robot,
            tick=tick,
            sim_time=t,
            position=(float(pos[0]), float(pos[1])),
            measurements=tuple([RssMeasurement(n, (float(a), float(b)), float(v)) for n, (a, b), v in zip(names, q, vals)]),
        )

    def obstacles(self, t: float, pos: np.ndarray) -> list[tuple[str, dict]]:
        """The obstacle reports it makes at ``t`` from ``pos``."""
        out = []
        for ev in self.map.scenario.events:
            if ev.time > t:
                continue
            key = walls_key(ev.walls)
            if key in self.reported:
                continue
            if any(segment_distance(pos, w.start, w.end) <= self.sensing_range for w in ev.walls):
                self.reported.add(key)
                out.append(("obstacle", ObstacleMsg(mission=self.mission, robot=self.robot, sim_time=t, walls=tuple(ev.walls)).to_dict()))
        return out

    def on_report(self, walls: tuple[Wall, ...]) -> None:
        """An obstacle someone reported: it is not reported again."""
        self.reported.add(walls_key(walls))
