"""A robot agent's recovery (paper Sect. 7).

``recover="back"``: it keeps the last point of its path where it was in coverage
(linked to the base station, directly or through peers, by the signal model of the
walls that exist, scripted obstacles included; while no scripted obstacle the plan's map
lacks exists, its RSS report decides: a link to the base station or to a peer). When it
finds itself out of coverage where its plan's map says it should be in (an obstacle the
map lacks shadows it) for ``coverage_ticks`` ticks, or when it loses the base station
(:meth:`Recovery.begin`, from the process), it drives back along its own path to that
point; its poses say ``recovering`` until it is there, and the base station then replans
its goals. ``recover="hold"``: it stands where it is.
"""

from __future__ import annotations

import numpy as np

from fleet.grid import Grid
from fleet.messages import RssMsg
from fleet.signal import linked

from .motion import Motion
from .peers import PeerTracks
from .world import AgentMap

__all__ = ["Recovery"]


class Recovery:
    """State: ``last_connected``, (t, x, y) of the last tick in coverage; ``out_ticks``,
    consecutive ticks out of coverage where its map says it is in; ``drive``, while it
    drives back: {"since", "end", "to", "why", "distance"}; ``drove_back``, its rows are
    a drive back, not its plan (until the next plan); ``recovered_seqs``, the plans it
    already drove back from."""

    def __init__(self, recover: str, coverage_ticks: int, amap: AgentMap, peers: PeerTracks, motion: Motion) -> None:
        self.recover, self.coverage_ticks = recover, coverage_ticks
        self.map, self.peers, self.motion = amap, peers, motion
        self.last_connected: tuple | None = None
        self.out_ticks = 0
        self.drive: dict | None = None
        self.drove_back = False
        self.recovered_seqs: set = set()

    def new_plan(self) -> None:
        """A plan: its rows are the plan's again."""
        self.drove_back = False
        self.drive = None

    def recovering(self, t: float) -> bool:
        """Driving back at ``t``; once it is there the drive is over (it waits for a plan)."""
        if self.drive is None:
            return False
        if t < self.drive["end"] - 1e-9:
            return True
        self.drive = None
        return False

    def back_to(self) -> tuple[float, float]:
        """(x, y) [m] where it drives back to."""
        return (float(self.drive["to"][0]), float(self.drive["to"][1]))

    def in_coverage(self, t: float, pos: np.ndarray, grid: Grid) -> bool:
        """Linked to the base station at ``t``, directly or through live peers (at their
        planned positions), on ``grid`` by the signal model (no multipath draw).

        A search outwards from this robot, one vectorised link test per hop: most ticks
        end at the first (a direct link), so 50 peers cost little more than one."""
        nodes = np.vstack([self.map.base[None], self.peers.positions(self.peers.names(), t)])
        todo = np.ones(len(nodes), bool)  # not reached yet; node 0 is the base station
        frontier = np.asarray(pos, float).reshape(1, 2)
        while len(frontier) and todo.any():
            idx = np.flatnonzero(todo)
            a = np.repeat(frontier, len(idx), axis=0)
            b = np.tile(nodes[idx], (len(frontier), 1))
            hit = linked(grid, self.map.signal, a, b).reshape(len(frontier), len(idx)).any(axis=0)
            if hit[0] and idx[0] == 0:
                return True
            todo[idx[hit]] = False
            frontier = nodes[idx[hit]]
        return False

    def watch(self, t: float, pos: np.ndarray, rss: RssMsg, seq: int) -> None:
        """The tick at ``t`` at ``pos`` (its RSS report ``rss``, of plan ``seq``): in
        coverage, or out of it where its map says it is in (and then it may drive back)."""
        if self.drive is not None:
            return
        grid = self.map.true_grid(t)
        if grid is self.map.grid:
            # Nothing the plan's map lacks: it cannot be out of coverage unexpectedly, and
            # the search (4x an RSS report's cost with 50 peers) is not needed each tick;
            # its RSS report says whether it is linked to the base station or a peer.
            if any(m.rss_dbm >= self.map.signal.gamma_dbm for m in rss.measurements):
                self.last_connected = (t, float(pos[0]), float(pos[1]))
            self.out_ticks = 0
            return
        if self.in_coverage(t, pos, grid):
            self.last_connected = (t, float(pos[0]), float(pos[1]))
            self.out_ticks = 0
            return
        # Out of coverage where the plan's map says it is in: something the map lacks.
        self.out_ticks = self.out_ticks + 1 if self.in_coverage(t, pos, self.map.grid) else 0
        if self.recover == "back" and self.out_ticks >= self.coverage_ticks and seq not in self.recovered_seqs:
            self.begin(t, "out of coverage", seq)

    def begin(self, t: float, why: str, seq: int) -> float:
        """Drive back from where it is at ``t`` along its own path to its last connected
        point, at its speed; returns the drive's sim duration [s] (0: it is there, or
        ``recover="hold"``, or it never was connected: it holds)."""
        if self.recover != "back" or self.last_connected is None or self.drive is not None:
            return 0.0
        back = self.motion.drive_back(t, self.last_connected, self.map.scenario.speed)
        if back is None:
            return 0.0
        end, distance = back
        self.drive = {"since": t, "end": end, "to": self.last_connected[1:], "why": why, "distance": distance}
        self.drove_back = True
        self.out_ticks = 0
        self.recovered_seqs.add(seq)
        return end - t
