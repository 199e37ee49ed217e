"""A robot agent's motion: its timed trajectory and where it is on it.

The trajectory is rows (M, 3) [t s, x m, y m], driven at the scenario's speed: what was
travelled up to a plan's start time, then that plan's legs (or a drive back to its last
connected point). Each clock tick passes some rows, which go out with the tick's pose.
"""

from __future__ import annotations

import numpy as np

from fleet.planning.common import Leg
from fleet.simulate import position_at, robot_rows

__all__ = ["Motion"]


class Motion:
    """State: ``rows`` (None before the scenario); ``last_t``, the sim time of its last
    tick [s] (-1 before the first); ``synced_t``, the sim time up to which the rows
    follow the base station's clock or plan [s]; ``kept``, the rows travelled before the
    current plan's start (taken with its first trajectory, None until then)."""

    def __init__(self) -> None:
        self.rows: np.ndarray | None = None
        self.last_t = -1.0
        self.synced_t = -1.0
        self.kept: np.ndarray | None = None

    def position(self, t: float) -> np.ndarray:
        return position_at(self.rows, t)[0]

    def hold(self, t: float) -> None:
        """The clock went on without this robot (its link was cut, it was hung): it stood
        where it was at its last tick, and the rest of its old plan is void."""
        r = self.rows
        here = self.position(self.last_t)
        self.rows = np.vstack([r[r[:, 0] <= self.last_t], [[t, here[0], here[1]]]])

    def advance(self, t: float) -> np.ndarray:
        """The rows passed since the last tick, up to the tick at ``t``, which becomes the last."""
        r = self.rows
        trail = r[(r[:, 0] > self.last_t) & (r[:, 0] <= t)] if self.last_t >= 0 else r[r[:, 0] <= t]
        self.last_t = t
        return trail

    def state(self, t: float, pos: np.ndarray) -> str:
        """``idle`` past its last row, else ``moving`` or ``waiting`` (standing until a
        leg's departure)."""
        r = self.rows
        if t >= float(r[-1, 0]):
            return "idle"
        nxt = r[r[:, 0] > t][0]
        return "moving" if np.hypot(nxt[1] - pos[0], nxt[2] - pos[1]) > 1e-12 else "waiting"

    def new_plan(self) -> None:
        self.kept = None

    def follow(self, start: np.ndarray, legs: list[Leg], speed: float, t0: float) -> None:
        """The rows become the plan's (``legs`` from ``start`` at ``t0``) after what was travelled."""
        new_rows, _ = robot_rows(start, legs, speed, t0)
        # Keep what was travelled up to t0, then the new plan (as fleet.mission does).
        # A process that joins a mission under way (restarted mid-mission) has no past:
        # it is where the base station last saw it, the plan's start.
        if self.kept is None:
            if self.rows is None or self.last_t < 0.0:
                self.kept = np.zeros((0, 3))
            elif t0 <= 0.0:
                # A new plan at t = 0 after its first pose: that pose's row (its start)
                # stays the first, as the base station has it.
                self.kept = np.array([[t0, *self.position(t0)]])
            else:
                # The row at t0 goes out with the next pose, so that the base station's
                # copy of the trajectory bends where this one does.
                self.last_t = min(self.last_t, t0 - 1e-9)
                here = self.position(t0)
                self.kept = np.vstack([self.rows[self.rows[:, 0] < t0], [[t0, here[0], here[1]]]])
        self.rows = new_rows if not len(self.kept) else np.vstack([self.kept, new_rows[1:]])

    def drive_back(self, t: float, to: tuple, speed: float) -> tuple[float, float] | None:
        """From where it is at ``t`` back along its own rows to ``to`` = (t, x, y), a point
        it passed, at ``speed``; returns (the time it is there [s], the distance [m]), or
        None (and the rows unchanged) when it is there already."""
        t_c, xc, yc = to
        r = self.rows
        here = self.position(t)
        past = r[(r[:, 0] > t_c) & (r[:, 0] < t)]
        pts = np.vstack([[here], past[::-1, 1:], [[xc, yc]]])
        keep = np.r_[True, np.hypot(*np.diff(pts, axis=0).T) > 1e-9]
        pts = pts[keep]
        if len(pts) < 2:
            return None
        s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]
        back = np.column_stack([t + s / speed, pts])
        self.rows = np.vstack([r[r[:, 0] < t], back])
        self.last_t = min(self.last_t, t - 1e-9)  # its first row goes out with the next pose
        return float(back[-1, 0]), float(s[-1])
