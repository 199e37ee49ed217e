"""DPA-FMM's clustering (eq. 5) and visit order: which goals of a round one robot
visits on its way to a destination, and in which order (see the deploy module's
docstring, DPA-FMM)."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import numpy as np

from .common import Planner, Problem
from .links import LinkGraph

__all__ = ["Clustering", "best_order", "longest_direct_trip", "EXACT_ORDER_LIMIT", "OPEN_DETOUR", "REUSE_BOUND"]

EXACT_ORDER_LIMIT = 8  # 8! = 40320 orders, evaluated at once with numpy in a few ms
OPEN_DETOUR = 1.5  # open tour length <= OPEN_DETOUR x direct cost to its farthest member
REUSE_BOUND = 1.5  # DPA: a used robot's route <= REUSE_BOUND x the longest direct trip

_Route = Callable[[int, list[int], "int | None"], tuple[float, list[int]]]


def _order_cost(C: np.ndarray, start: int, seq: Sequence[int], end: int | None) -> float:
    c = C[start, seq[0]] + sum(C[a, b] for a, b in zip(seq[:-1], seq[1:]))
    if end is not None:
        c += C[seq[-1], end]
    return float(c)


def best_order(C: np.ndarray, start: int, way: list[int], end: int | None) -> list[int]:
    """Order of the waypoints ``way`` from ``start`` (to ``end``, if given) of least
    total cost under the matrix C. Exact up to EXACT_ORDER_LIMIT waypoints; above,
    nearest neighbour followed by 2-opt (a local optimum, not guaranteed best)."""
    k = len(way)
    if k <= 1:
        return list(way)
    w = np.asarray(way)
    if k <= EXACT_ORDER_LIMIT:
        perms = np.array(list(itertools.permutations(range(k))), dtype=np.int64)
        seq = w[perms]
        tot = C[start, seq[:, 0]] + C[seq[:, :-1], seq[:, 1:]].sum(axis=1)
        if end is not None:
            tot = tot + C[seq[:, -1], end]
        return [int(x) for x in seq[int(np.argmin(tot))]]
    rest = list(way)
    order = []
    cur = start
    while rest:
        nxt = min(rest, key=lambda v: (C[cur, v], v))
        order.append(nxt)
        rest.remove(nxt)
        cur = nxt
    improved = True
    rounds = 0
    while improved and rounds < 50:
        improved = False
        rounds += 1
        best = _order_cost(C, start, order, end)
        for a in range(k - 1):
            for b in range(a + 1, k):
                cand = order[:a] + order[a : b + 1][::-1] + order[b + 1 :]
                c = _order_cost(C, start, cand, end)
                if c < best - 1e-9:
                    order, best, improved = cand, c, True
    return order


def longest_direct_trip(problem: Problem) -> float:
    """[m] The longest straight-line trip from a start position to a goal (each goal
    from its nearest start): what REUSE_BOUND multiplies."""
    d = np.hypot(problem.goals[:, None, 0] - problem.robots[None, :, 0], problem.goals[:, None, 1] - problem.robots[None, :, 1])
    return float(d.min(axis=1).max()) if d.size else 0.0


def _subtree(kids: dict[int, list[int]], u: int) -> list[int]:
    out: list[int] = []
    stack = list(kids.get(u, []))
    while stack:
        w = stack.pop()
        out.append(w)
        stack.extend(kids.get(w, []))
    return out


class Clustering:
    """Eq. 5 clustering of a round's nodes into visit sequences, and each sequence's
    visit order from its robot. Stateless between rounds: ``clusters`` returns the
    round's destinations (the nodes that must stay occupied) with its sequences."""

    def __init__(self, problem: Problem, planner: Planner, graph: LinkGraph):
        self.p = problem
        self.pl = planner
        self.graph = graph
        self.budget = REUSE_BOUND * longest_direct_trip(problem)

    def clusters(self, reached: list[int], parent: dict[int, int]) -> tuple[list[list[int]], set[int]]:
        """The round's nodes ``reached`` (tree ``parent``) as visit sequences, each
        ending at its destination (or an open tour), and the set of destinations."""
        kids: dict[int, list[int]] = {}
        for v in reached:
            kids.setdefault(parent[v], []).append(v)
        hold = {v for v in reached if kids.get(v) or not self.graph.is_goal(v)}
        dests = [v for v in reached if v in hold]
        way = [v for v in reached if v not in hold]
        ids = sorted(set(reached) | {parent[v] for v in reached})
        pos = {v: i for i, v in enumerate(ids)}
        nodes_of = self.graph.nodes_of
        C = self.pl.cost(nodes_of(ids), nodes_of(ids))
        P = nodes_of(ids)
        E = np.hypot(P[:, None, 0] - P[None, :, 0], P[:, None, 1] - P[None, :, 1])
        starts = self.p.robots
        reach = np.hypot(P[:, None, 0] - starts[None, :, 0], P[:, None, 1] - starts[None, :, 1]).min(axis=1)
        budget = self.budget

        def route(l: int, seq: list[int], end: int | None) -> tuple[float, list[int]]:
            """Straight-line route from the nearest start through l, seq (in the
            order of least eq. 4 cost) and end: what REUSE_BOUND bounds."""
            order = best_order(C, pos[l], [pos[u] for u in seq], None if end is None else pos[end])
            chain = [pos[l]] + order + ([] if end is None else [pos[end]])
            return reach[pos[l]] + float(sum(E[a, b] for a, b in zip(chain[:-1], chain[1:]))), order

        members: dict[int, list[int]] = {i: [] for i in dests}
        open_groups: dict[int, list[int]] = {}
        joins = []
        for p in way:
            l = parent[p]
            cand = [i for i in _subtree(kids, l) if i in hold]
            if cand:
                det = [C[pos[l], pos[p]] + C[pos[p], pos[i]] - C[pos[l], pos[i]] for i in cand]
                joins.append((float(min(det)), p, cand[int(np.argmin(det))]))
            else:
                open_groups.setdefault(l, []).append(p)
        # Least detour first; a waypoint that would take its destination's route past
        # the bound goes to the open tours of its link instead.
        for _, p, i in sorted(joins):
            if route(parent[i], members[i] + [p], i)[0] <= budget or not members[i] and route(parent[i], [p], i)[0] <= route(parent[p], [p], None)[0]:
                members[i].append(p)
            else:
                open_groups.setdefault(parent[p], []).append(p)
        tasks = []
        for i in sorted(dests, key=lambda i: (len(_subtree(kids, i)) == 0, i)):
            order = route(parent[i], members[i], i)[1]
            tasks.append([ids[k] for k in order] + [i])
        for l in sorted(open_groups):
            tasks.extend(self._open_tours(C, pos, ids, l, open_groups[l], route, budget))
        return tasks, hold

    @staticmethod
    def _open_tours(C: np.ndarray, pos: dict[int, int], ids: list[int], l: int, group: list[int], route: _Route, budget: float) -> list[list[int]]:
        """Split the waypoints of link l that have no destination into open tours from
        l: each within OPEN_DETOUR x the direct cost to its farthest member, and its
        straight-line route within the REUSE_BOUND budget."""
        rest = sorted(group, key=lambda v: (-C[pos[l], pos[v]], v))
        tours = []
        while rest:
            anchor = rest.pop(0)
            tour = [anchor]
            limit = OPEN_DETOUR * C[pos[l], pos[anchor]]
            while rest:
                best = None
                for v in rest:
                    length, order = route(l, tour + [v], None)
                    c = _order_cost(C, pos[l], order, None)
                    if c <= limit and length <= budget and (best is None or c < best[0]):
                        best = (c, v)
                if best is None:
                    break
                tour.append(best[1])
                rest.remove(best[1])
            tours.append([ids[k] for k in route(l, tour, None)[1]])
        return tours

    def ordered(self, start: np.ndarray, seq: list[int], hold: set[int]) -> list[int]:
        """The sequence's visit order of least eq. 4 cost from ``start`` [m] (a last
        node of ``hold`` stays last)."""
        dest = seq[-1] if seq[-1] in hold else None
        way = seq[:-1] if dest is not None else list(seq)
        if len(way) <= 1:
            return seq
        tail = [dest] if dest is not None else []
        pts = np.vstack([start[None, :], self.graph.nodes_of(way + tail)])
        C = self.pl.cost(pts, pts)
        idx = best_order(C, 0, list(range(1, len(way) + 1)), len(way) + 1 if tail else None)
        return [way[i - 1] for i in idx] + tail
