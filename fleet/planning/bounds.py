"""A lower bound on d_tot, d_max and T of any plan that visits every goal: the routing
problem with the connectivity requirement dropped (a relaxation).

- d_tot: the robots' routes, with all start positions merged into one node, connect that
  node to every goal, so their total length is at least the minimum spanning tree of
  {starts} + goals under geodesic distances.
- d_max: the goal farthest from every start must be reached by some robot.
- T: the longest route at the robots' speed, at least d_max's bound and the spanning
  tree shared by the K robots (its length / K).

Distances are plain FMM travel times at unit speed (eq. 2). First-order FMM errs
by a few per cent across the grid (it over-estimates diagonals); ``FMM_SLACK`` is
taken off every distance so that the bound stays below any real path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .common import FieldCache, Planner, Problem

__all__ = ["Bound", "lower_bound", "FMM_SLACK"]

FMM_SLACK = 0.03  # share of a geodesic distance taken off for FMM's discretisation error


@dataclass(frozen=True)
class Bound:
    d_tot: float  # [m]
    d_max: float  # [m]
    T: float  # [s]

    def as_dict(self, ndigits: int = 4) -> dict[str, float]:
        return {"d_tot": round(self.d_tot, ndigits), "d_max": round(self.d_max, ndigits), "T": round(self.T, ndigits)}


def lower_bound(problem: Problem, cache: FieldCache | None = None, goals: list[int] | None = None) -> Bound:
    """The relaxation's bound for ``problem`` (only the goals ``goals``, default all,
    e.g. the ones a planner could serve). Goals no path reaches are left out."""
    from scipy.sparse.csgraph import minimum_spanning_tree

    pl = Planner(problem, cache)
    ids = list(range(len(problem.goals))) if goals is None else list(goals)
    if not ids:
        return Bound(0.0, 0.0, 0.0)
    P = np.vstack([problem.robots, problem.goals[ids]])
    i, j = problem.grid.cell_of(P)
    ny, nx = problem.grid.shape
    i, j = np.clip(i, 0, ny - 1), np.clip(j, 0, nx - 1)
    D = np.empty((len(P), len(ids)))
    for c, g in enumerate(ids):
        D[:, c] = pl.plain_field(problem.goals[g])[i, j]
    D *= 1.0 - FMM_SLACK
    K = len(problem.robots)
    from_starts = D[:K].min(axis=0)  # (G,)
    ok = np.isfinite(from_starts)
    from_starts, Dg = from_starts[ok], D[K:][np.ix_(ok, ok)]
    if not len(from_starts):
        return Bound(0.0, 0.0, 0.0)
    n = len(from_starts) + 1  # node 0: every start
    W = np.zeros((n, n))
    W[0, 1:] = from_starts
    Dg = np.minimum(Dg, Dg.T)  # FMM is a little asymmetric: the smaller is still a bound
    W[1:, 1:] = np.where(np.isfinite(Dg), Dg, 0.0)
    W = np.maximum(W, W.T)
    # csgraph reads 0 as "no edge": coincident points get a tiny positive weight.
    W[(W == 0) & ~np.eye(n, dtype=bool)] = 1e-9
    mst = float(minimum_spanning_tree(W).sum())
    far = float(from_starts.max())
    mst = max(mst, far)  # the tree reaches the farthest goal too (FMM's asymmetry aside)
    return Bound(mst, far, max(far, mst / K) / problem.speed)
