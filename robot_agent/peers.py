"""Where a robot agent's peers are: their trajectories from the paths they publish.

Paths are published once per plan, poses every tick by every robot (N^2 messages a
tick): from its peers' legs a robot knows where each peer is at any tick without
hearing its poses. A peer whose liveliness token went away is gone until it is back.
"""

from __future__ import annotations

import collections

import numpy as np

from fleet.messages import PathMsg, robot_index
from fleet.planning.common import Leg
from fleet.simulate import positions_at, robot_rows

from .world import AgentMap

__all__ = ["PeerTracks"]


class PeerTracks:
    """State: ``peers``, robot -> its planned trajectory ({"seq", "legs", "t0",
    "base_rows", "rows" (None until read after a new leg), "speed"}); ``gone``, the peers whose liveliness token went away;
    ``dropped``, the peers' paths refused, by reason (shared with the agent's CA-FMM)."""

    def __init__(self, robot: str, dropped: collections.Counter) -> None:
        self.robot = robot
        self.peers: dict = {}
        self.gone: set = set()
        self.dropped = dropped

    def on_path(self, m: PathMsg, amap: AgentMap, seq: int) -> np.ndarray | None:
        """The peer's trajectory with leg ``m``; returns the leg's path (K, 2) [m], None
        when the peer is gone. A path this robot cannot use is dropped and counted with a
        ValueError: from itself or a robot outside the mission, off the map, of an older
        plan than the peer's last or this robot's ``seq``."""
        try:
            k = robot_index(m.robot)
        except ValueError:
            k = None
        if k is None or m.robot == self.robot or k >= len(amap.scenario.robots):
            self.dropped["robot"] += 1
            raise ValueError(f"{m.robot}: a path from a robot that is not a peer of {self.robot} in this mission")
        if m.robot in self.gone:
            return None
        path = np.array(m.points, dtype=float).reshape(-1, 2)
        if len(path) == 0 or not amap.grid.inside(path).all():
            self.dropped["map"] += 1
            raise ValueError(f"{m.robot}: path leg {m.leg} is empty or leaves the map")
        peer = self.peers.setdefault(m.robot, {"seq": -1, "legs": {}, "t0": 0.0, "base_rows": None, "rows": None, "speed": amap.scenario.speed})
        if m.seq < peer["seq"] or m.seq < seq:
            self.dropped["stale"] += 1
            raise ValueError(f"{m.robot}: path of plan {m.seq}, older than plan {max(peer['seq'], seq)}")
        t0 = float(m.sim_time)
        if m.seq > peer["seq"]:
            old = _rows(peer)
            if old is None:
                s = np.asarray(amap.scenario.robots[k], float)
                old = np.array([[0.0, s[0], s[1]]])
            keep = old[old[:, 0] < t0]
            peer.update(seq=m.seq, legs={}, t0=t0, base_rows=keep)
        peer["legs"][m.leg] = Leg(path, float(m.depart), "relay")
        peer["rows"] = None  # (made when read: the paths of a plan round come one after the other)
        return path

    def names(self) -> list[str]:
        """The peers it has trajectories of, in robot order."""
        return sorted(self.peers, key=robot_index)

    def positions(self, robots: list[str], t: float) -> np.ndarray:
        """(len(robots), 2) [m]: where the peers are at ``t`` on their published legs."""
        return positions_at([_rows(self.peers[n]) for n in robots], t)[0]

    def on_gone(self, robot: str) -> None:
        self.peers.pop(robot, None)
        self.gone.add(robot)

    def on_alive(self, robot: str) -> None:
        """A peer lost earlier is back: its paths of the next plan count again."""
        self.gone.discard(robot)


def _rows(peer: dict) -> np.ndarray | None:
    """The peer's trajectory rows [t, x, y]: before its plan's legs (``base_rows``), then
    along them; None before its first path."""
    if peer["rows"] is None and peer["legs"]:
        legs = [peer["legs"][i] for i in sorted(peer["legs"])]
        new_rows, _ = robot_rows(legs[0].path[0], legs, peer["speed"], peer["t0"])
        peer["rows"] = np.vstack([peer["base_rows"], new_rows]) if len(peer["base_rows"]) else new_rows
    return peer["rows"]
