"""Offline mission simulation: a plan's legs become timed trajectories.

All robots move at one speed. A robot stands still until its leg's departure time,
then follows the leg's path; trajectory rows are ``[t, x, y]`` no more than
``MAX_STEP`` apart in space, with a row at every departure and arrival, so that the
metrics can be recomputed from the rows alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .grid import Point
from .planning.common import Leg, Plan

__all__ = ["Visit", "Trajectories", "simulate", "robot_rows", "position_at", "positions_at", "MAX_STEP", "TICK", "SENSING_RANGE", "segment_distance", "first_sensed"]

MAX_STEP = 0.5  # [m] largest distance between trajectory rows
TICK = 0.5  # [s] simulation time per clock tick of a mission (the base station's default --dt)
SENSING_RANGE = 3.0  # [m] distance at which a robot notices a wall the map lacks


@dataclass(frozen=True)
class Visit:
    goal: int
    robot: int
    time: float


@dataclass
class Trajectories:
    """rows[i]: (K_i, 3) float [s, m, m] of robot i, times non-decreasing."""

    rows: list[np.ndarray]
    visits: list[Visit]


def _resample(path: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    seg = np.hypot(*np.diff(path, axis=0).T)
    pts = [path[:1]]
    s_out = [np.zeros(1)]
    s0 = 0.0
    for a, b, L in zip(path[:-1], path[1:], seg):
        if L == 0:
            continue
        k = int(np.ceil(L / step))
        t = np.arange(1, k + 1) / k
        pts.append(a + (b - a) * t[:, None])
        s_out.append(s0 + L * t)
        s0 += L
    return np.vstack(pts), np.concatenate(s_out)


def robot_rows(start: Point, legs: Sequence[Leg], speed: float, t0: float = 0.0) -> tuple[np.ndarray, list[tuple[int, float]]]:
    """Trajectory rows (K, 3) [s, m, m] of one robot from ``t0`` at ``start``, following
    ``legs`` (each waits until its ``depart``), and its visits [(goal, time)]."""
    t = float(t0)
    out = [np.array([[t, start[0], start[1]]], dtype=float)]
    visits = []
    for leg in legs:
        depart = max(float(leg.depart), t)
        pts, s = _resample(np.asarray(leg.path, dtype=float), MAX_STEP)
        if depart > t:
            out.append(np.array([[depart, pts[0, 0], pts[0, 1]]]))
        times = depart + s / speed
        out.append(np.column_stack([times[1:], pts[1:]]))
        t = float(times[-1])
        if leg.kind == "visit" and leg.goal is not None:
            visits.append((int(leg.goal), t))
    return np.vstack(out), visits


def simulate(plan: Plan, speed: float) -> Trajectories:
    """Timed trajectories of every robot of ``plan`` from t = 0."""
    rows = []
    visits: list[Visit] = []
    for ri, rp in enumerate(plan.robots):
        r, vs = robot_rows(rp.start, rp.legs, speed)
        rows.append(r)
        visits.extend(Visit(g, ri, t) for g, t in vs)
    visits.sort(key=lambda v: (v.time, v.goal))
    return Trajectories(rows, visits)


def positions_at(rows: Sequence[np.ndarray], t: ArrayLike) -> np.ndarray:
    """Positions (len(t), N, 2) [m] of N robots, trajectories ``rows`` (per robot
    (K_i, 3) [t, x, y]), at times t [s]: linear between rows, held before the first
    and after the last (the one interpolation of trajectories everywhere)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    out = np.empty((len(t), len(rows), 2))
    one = float(t[0]) if len(t) == 1 else None
    for i, r in enumerate(rows):
        # One time before the first row or after the last (a robot that has not set
        # out, or has arrived): np.interp's own answer, the end row, without the call.
        if one is not None and (one > r[-1, 0] or one < r[0, 0]):
            out[0, i] = r[-1, 1:] if one > r[-1, 0] else r[0, 1:]
            continue
        out[:, i, 0] = np.interp(t, r[:, 0], r[:, 1])
        out[:, i, 1] = np.interp(t, r[:, 0], r[:, 2])
    return out


def position_at(rows: np.ndarray, t: ArrayLike) -> np.ndarray:
    """Positions (len(t), 2) [m] of one robot at times t [s], linear between rows."""
    return positions_at([rows], t)[:, 0]


def segment_distance(p: ArrayLike, a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Distance [m] of the points ``p`` (..., 2) to the segment a-b."""
    p, a, b = (np.asarray(v, dtype=float) for v in (p, a, b))
    d = b - a
    L2 = float(d @ d)
    s = np.zeros(p.shape[:-1]) if L2 == 0 else np.clip((p - a) @ d / L2, 0.0, 1.0)
    e = p - a - s[..., None] * d
    return np.hypot(e[..., 0], e[..., 1])


def first_sensed(rows: Sequence[np.ndarray], walls: Sequence[tuple[float, Sequence[tuple[Point, Point]]]], until: float,
                 tick: float = TICK, sensing_range: float = SENSING_RANGE) -> list[float | None]:
    """For each ``(after, segments)`` of ``walls``: the first clock tick t = k * ``tick``
    with ``after`` <= t <= ``until`` at which some robot (trajectory ``rows``) is within
    ``sensing_range`` of one of the segments; None when no robot comes that near. This
    is when a mission learns of a wall its map lacks: the robot agents check it at every
    tick (robot_agent ``_sense``). The robots' positions are sampled once for all."""
    if not rows or not walls:
        return [None] * len(walls)
    k0 = int(np.ceil(min(a for a, _ in walls) / tick - 1e-9))
    k1 = int(np.floor(until / tick + 1e-9))
    ts = tick * np.arange(k0, max(k0, k1 + 1))
    P = positions_at(rows, ts)  # (K, R, 2)
    out: list[float | None] = []
    for after, segments in walls:
        due = ts >= tick * np.ceil(after / tick - 1e-9) - 1e-9
        hit = np.zeros(len(ts), dtype=bool)
        for a, b in segments:
            hit |= (segment_distance(P, a, b) <= sensing_range).any(axis=1)
        k = np.flatnonzero(due & hit)
        out.append(float(ts[k[0]]) if len(k) else None)
    return out
