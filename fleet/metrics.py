"""Mission metrics exactly as docs/metrics.md defines them, from timed trajectories alone.

- d_i: length robot i travels; d_max, d_tot over the robots used.
- T: time at which every goal has been visited and every robot has stopped [s].
- Links: RSS of the mean model >= gamma both ways, between robots or robot and base.
- C_i: fraction of [0, T] robot i reaches the base station through links.
- O_i: fraction of [0, T] robot i is an inner node of the min-hop route of another
  robot (min-hop routes by BFS from the base station; a node's route parent is the base
  station when linked to it, else its lowest-index neighbour one hop nearer).
- R: robots that leave their start; goal_link: fraction of goals whose visiting robot
  reaches the base station at the visit instant (an unvisited goal counts as 0).

Time fractions are evaluated at the midpoints of ``ceil(T / dt)`` equal steps.
Obstacle events change the map: ``epochs`` gives the grid in force from each time on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .grid import Grid
from .signal import SignalParams, max_link_range, rss
from .simulate import Visit, positions_at

__all__ = ["MissionMetrics", "mission_metrics", "connectivity", "adjacency"]

DT = 0.25  # [s] sampling step of the time fractions


@dataclass(frozen=True)
class MissionMetrics:
    d_max: float
    d_tot: float
    T: float
    C_mean: float
    C_min: float
    O_mean: float
    R: int
    goal_link: float
    per_robot: dict[int, dict[str, float]]  # robot index -> {"d", "C", "O"}

    def as_dict(self, ndigits: int = 4) -> dict[str, Any]:
        return {
            "d_max": round(self.d_max, ndigits),
            "d_tot": round(self.d_tot, ndigits),
            "T": round(self.T, ndigits),
            "C_mean": round(self.C_mean, ndigits),
            "C_min": round(self.C_min, ndigits),
            "O_mean": round(self.O_mean, ndigits),
            "R": int(self.R),
            "goal_link": round(self.goal_link, ndigits),
        }


def adjacency(grid: Grid, params: SignalParams, base: ArrayLike, P: np.ndarray) -> np.ndarray:
    """(K, N+1, N+1) bool link adjacency, node 0 the base station, for positions P (K, N, 2)."""
    K, N, _ = P.shape
    nodes = np.concatenate([np.broadcast_to(np.asarray(base, float), (K, 1, 2)), P], axis=1)
    iu, ju = np.triu_indices(N + 1, 1)
    a = nodes[:, iu].reshape(-1, 2)
    b = nodes[:, ju].reshape(-1, 2)
    d = np.hypot(*(b - a).T)
    ok = d <= max_link_range(params)
    lk = np.zeros(len(a), bool)
    if ok.any():
        # Standing robots repeat the same pairs at many instants: evaluate each
        # bit-identical segment once (a lexsort of the float bits; np.unique(axis=0)
        # sorts structured rows, several times slower).
        seg = np.ascontiguousarray(np.column_stack([a[ok], b[ok]]))
        bits = seg.view(np.int64)
        order = np.lexsort(bits.T[::-1])
        sb = bits[order]
        first = np.ones(len(sb), bool)
        first[1:] = np.any(sb[1:] != sb[:-1], axis=1)
        group = np.cumsum(first) - 1
        reps = seg[order[first]]
        val = rss(grid, params, reps[:, :2], reps[:, 2:]) >= params.gamma_dbm
        out = np.empty(len(seg), bool)
        out[order] = val[group]
        lk[ok] = out
    A = np.zeros((K, N + 1, N + 1), bool)
    A[:, iu, ju] = lk.reshape(K, -1)
    A[:, ju, iu] = lk.reshape(K, -1)
    return A


def connectivity(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """BFS from node 0 on adjacency A (K, M, M).

    Returns reached (K, M) bool and inner (K, M) bool: node is the route parent of
    another node.
    """
    K, M, _ = A.shape
    depth = np.full((K, M), -1, dtype=np.int64)
    depth[:, 0] = 0
    frontier = np.zeros((K, M), bool)
    frontier[:, 0] = True
    for d in range(1, M):
        nxt = np.einsum("km,kmn->kn", frontier, A) & (depth < 0)
        if not nxt.any():
            break
        depth[nxt] = d
        frontier = nxt
    reached = depth >= 0
    inner = np.zeros((K, M), bool)
    # Route parent of node v: base if linked, else lowest-index neighbour at depth-1.
    for v in range(1, M):
        dv = depth[:, v]
        has = dv >= 2
        if not has.any():
            continue
        cand = A[:, v, :] & (depth == (dv[:, None] - 1))
        cand[:, 0] = False
        first = np.argmax(cand, axis=1)
        ks = np.flatnonzero(has & cand.any(axis=1))
        inner[ks, first[ks]] = True
    inner[:, 0] = False
    return reached, inner


def mission_metrics(
    rows: list[np.ndarray],
    visits: Sequence[Visit],
    n_goals: int,
    base: ArrayLike,
    params: SignalParams,
    epochs: list[tuple[float, Grid]],
    dt: float = DT,
) -> MissionMetrics:
    """Metrics of one mission from its trajectories (see the module docstring).

    rows: per robot (K_i, 3) [t, x, y]; visits: objects with goal, robot, time;
    epochs: [(t_from, grid), ...] sorted, the first at t = 0.
    """
    N = len(rows)
    d = np.array([float(np.hypot(*np.diff(r[:, 1:], axis=0).T).sum()) if len(r) > 1 else 0.0 for r in rows])
    moved = np.array([bool(np.any(np.hypot(*(r[:, 1:] - r[0, 1:]).T) > 1e-9)) for r in rows])
    visitors = {v.robot for v in visits}
    used = np.array([moved[i] or i in visitors for i in range(N)])
    T = max([float(r[-1, 0]) for r in rows] + [v.time for v in visits] + [0.0])
    K = max(int(np.ceil(T / dt)), 1)
    ts = (np.arange(K) + 0.5) * (T / K)
    conn = np.zeros((K, N), bool)
    inner = np.zeros((K, N), bool)
    bounds = [e[0] for e in epochs[1:]] + [np.inf]
    for (t0, grid), t1 in zip(epochs, bounds):
        sel = (ts >= t0) & (ts < t1)
        if not sel.any():
            continue
        for chunk in np.array_split(np.flatnonzero(sel), max(1, int(sel.sum()) // 200)):
            A = adjacency(grid, params, base, positions_at(rows, ts[chunk]))
            rc, ic = connectivity(A)
            conn[chunk] = rc[:, 1:]
            inner[chunk] = ic[:, 1:]
    C = conn.mean(axis=0) if T > 0 else np.ones(N)
    O = inner.mean(axis=0) if T > 0 else np.zeros(N)
    # goal_link at the visit instants
    first_visit: dict[int, Visit] = {}
    for v in sorted(visits, key=lambda v: v.time):
        first_visit.setdefault(v.goal, v)
    ok = 0
    vs = list(first_visit.values())
    for k, ((t0, grid), t1) in enumerate(zip(epochs, bounds)):
        # All visit instants of one map epoch in one batch.
        batch = [v for v in vs if t0 <= v.time and (v.time < t1 or k == len(epochs) - 1)]
        if not batch:
            continue
        P = positions_at(rows, np.array([v.time for v in batch]))
        rc, _ = connectivity(adjacency(grid, params, base, P))
        ok += int(sum(bool(rc[n, 1 + v.robot]) for n, v in enumerate(batch)))
    u = np.flatnonzero(used)
    if len(u) == 0:
        u = np.arange(N)
    per = {int(i): {"d": float(d[i]), "C": float(C[i]), "O": float(O[i])} for i in range(N)}
    return MissionMetrics(
        d_max=float(d[u].max()) if len(u) else 0.0,
        d_tot=float(d[u].sum()),
        T=T,
        C_mean=float(C[u].mean()),
        C_min=float(C[u].min()),
        O_mean=float(O[u].mean()),
        R=int(moved.sum()),
        goal_link=ok / n_goals if n_goals else 1.0,
        per_robot=per,
    )
