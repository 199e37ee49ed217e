"""The connectivity part of the deployment planners: the link graph over the base
station, the goals and the relay positions, the min-hop tree through it, and where
relays go (candidate points, Alg. 2 l.11 and DP-FMM's g1' between depths).

Shared by DP-FMM / DPA-FMM (:mod:`fleet.planning.deploy`) and CHAIN-VRP
(:mod:`fleet.planning.chains`); the rules are those of the deploy module's docstring
(steps 1 and 3, and DP-FMM's relays between depths).
"""

from __future__ import annotations

from collections.abc import Collection, Container, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..signal import linked, rss
from .common import Planner, Problem

__all__ = ["LinkGraph", "RelaySites", "min_hop_tree", "hop_matrix", "components", "CANDIDATE_SPACING", "CANDIDATE_CLEARANCE", "HOP_SAVING_MIN"]

CANDIDATE_SPACING = 2.0  # [m] lattice of candidate relay positions
CANDIDATE_CLEARANCE = 0.5  # [m] distance a candidate keeps from any wall cell
HOP_SAVING_MIN = 1  # DP: hops a relay between depths must save, summed over the goals it brings nearer


def components(adj: np.ndarray) -> list[list[int]]:
    """Connected components (sorted node lists) of a boolean adjacency matrix."""
    n = len(adj)
    seen = np.zeros(n, bool)
    comps = []
    for s in range(n):
        if seen[s]:
            continue
        stack = [s]
        seen[s] = True
        comp = []
        while stack:
            u = stack.pop()
            comp.append(u)
            for v in np.flatnonzero(adj[u] & ~seen):
                seen[v] = True
                stack.append(int(v))
        comps.append(sorted(comp))
    return comps


def hop_matrix(adj: np.ndarray) -> np.ndarray:
    """(n, n) hop distances of a boolean adjacency matrix (inf where unreachable)."""
    n = len(adj)
    H = np.full((n, n), np.inf)
    for s in range(n):
        H[s, s] = 0.0
        front = np.zeros(n, bool)
        front[s] = True
        seen = front.copy()
        d = 0
        while front.any():
            d += 1
            nxt = adj[front].any(axis=0) & ~seen
            H[s, nxt] = d
            seen |= nxt
            front = nxt
    return H


class LinkGraph:
    """Nodes of a plan and their links: 0 the base station, 1..G the goals, then the
    relay positions in the order they are added. ``R[u, v]``: mean RSS [dBm] between
    nodes u and v; ``A``: the links, ``R >= gamma``."""

    def __init__(self, problem: Problem):
        self.p = problem
        self.G = len(problem.goals)
        self.nodes: list[np.ndarray] = [problem.base] + [g for g in problem.goals]
        self.A, self.R = self._links(np.asarray(self.nodes))

    def _links(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(pts)
        iu, ju = np.triu_indices(n, 1)
        R = np.full((n, n), -np.inf)
        if len(iu):
            v = rss(self.p.grid, self.p.signal, pts[iu], pts[ju])
            R[iu, ju] = v
            R[ju, iu] = v
        return R >= self.p.signal.gamma_dbm, R

    def add_node(self, xy: ArrayLike) -> int:
        """Add a relay position; returns its node id."""
        xy = np.asarray(xy, dtype=float)
        old = np.asarray(self.nodes)
        r = np.full(len(old), -np.inf)
        r[:] = rss(self.p.grid, self.p.signal, old, np.broadcast_to(xy, old.shape))
        n = len(old)
        R = np.full((n + 1, n + 1), -np.inf)
        R[:n, :n] = self.R
        R[n, :n] = r
        R[:n, n] = r
        self.R = R
        self.A = R >= self.p.signal.gamma_dbm
        self.nodes.append(xy)
        return n

    def is_goal(self, v: int) -> bool:
        return 1 <= v <= self.G

    def nodes_of(self, vs: Sequence[int]) -> np.ndarray:
        """(len(vs), 2) [m] positions of the nodes ``vs``."""
        return np.asarray([self.nodes[v] for v in vs], dtype=float).reshape(-1, 2)


def min_hop_tree(graph: LinkGraph, occupant: Collection[int], held: Container[int], todo: list[int]) -> tuple[dict[int, int], dict[int, int]]:
    """Min-hop tree from the nodes in place (the base station and the nodes of
    ``occupant``, where a robot stands) through the goals ``todo``: (parent, depth) of
    each goal it reaches (step 1 of :mod:`fleet.planning.deploy`)."""
    A, R = graph.A, graph.R
    in_place = sorted({0} | set(occupant))
    depth = {v: 0 for v in in_place}
    parent: dict[int, int] = {}
    frontier = in_place
    d = 0
    left = set(todo)
    while frontier and left:
        d += 1
        nxt = sorted(v for v in left if A[frontier, v].any())
        if not nxt:
            break
        for v in nxt:
            depth[v] = d
        # Parents by greedy set cover: every goal that becomes a parent must keep a
        # robot standing, so use as few as possible. Nodes already occupied come
        # first (held ones before free ones); a child's link to its parent is its
        # strongest among them.
        todo_v = set(nxt)
        occupied = [u for u in frontier if u == 0 or u in occupant]
        for v in sorted(todo_v):
            ups = [u for u in occupied if A[u, v]]
            if ups:
                parent[v] = max(ups, key=lambda u: (u == 0 or u in held, R[u, v], -u))
        todo_v = {v for v in todo_v if v not in parent}
        goal_parents = [u for u in frontier if u not in occupied]
        while todo_v:
            u = max(goal_parents, key=lambda u: (sum(1 for v in todo_v if A[u, v]), -u))
            mine = sorted(v for v in todo_v if A[u, v])
            for v in mine:
                parent[v] = u
            todo_v -= set(mine)
        left -= set(nxt)
        frontier = nxt
    return parent, {v: depth[v] for v in todo if v in depth}


def _candidates(problem: Problem) -> np.ndarray:
    from scipy import ndimage  # here, not at the top: 15 x a bare interpreter to import, and fleet --help loads fleet.planning

    g = problem.grid
    r = g.resolution
    clear = ndimage.distance_transform_edt(~g.walls) * r
    k = max(int(round(CANDIDATE_SPACING / r)), 1)
    ii, jj = np.mgrid[k // 2 : g.shape[0] : k, k // 2 : g.shape[1] : k]
    ok = clear[ii, jj] >= CANDIDATE_CLEARANCE + 0.5 * r
    return g.center_of(ii[ok], jj[ok])


class RelaySites:
    """Where relays go: the candidate points (a lattice of free points with clearance
    that a robot can reach from the base station), their RSS to the nodes of ``graph``
    (cached per plan), and the choice among them."""

    def __init__(self, problem: Problem, planner: Planner, graph: LinkGraph):
        self.p = problem
        self.pl = planner
        self.graph = graph
        self._K: np.ndarray | None = None
        self._krss: dict[int, np.ndarray] = {}  # node -> RSS to every candidate

    def candidates(self) -> np.ndarray:
        """(K, 2) [m] candidate relay positions reachable from the base station."""
        if self._K is None:
            K = _candidates(self.p)
            self._K = K[self.pl._labels_of(K) == self.pl._labels_of(self.p.base[None, :])[0]]
        return self._K

    def cand_rss(self, v: int) -> np.ndarray:
        """(K,) mean RSS [dBm] between every candidate and node v (cached per plan)."""
        got = self._krss.get(v)
        if got is None:
            self.prefetch([v])
            got = self._krss[v]
        return got

    def prefetch(self, vs: Sequence[int]) -> None:
        """Compute :meth:`cand_rss` of the nodes ``vs`` not cached yet in one call (the
        wall crossings of many segments at once cost a fraction of one call each; each
        segment's count is its own, so the values are the same)."""
        todo = sorted({int(v) for v in vs} - set(self._krss))
        if not todo:
            return
        K = self.candidates()
        nodes = self.graph.nodes
        P = np.vstack([np.broadcast_to(nodes[v], K.shape) for v in todo])
        vals = rss(self.p.grid, self.p.signal, np.tile(K, (len(todo), 1)), P).reshape(len(todo), len(K))
        for v, row in zip(todo, vals):
            self._krss[v] = row

    def choose(self, S: list[int], U: list[int], robots_at: Sequence[ArrayLike], limit: int, held: Container[int]) -> list[tuple[np.ndarray, int]]:
        """Relay positions for the goals ``U``, greedily, linked to the nodes ``S`` (or
        to relays chosen before them; a node of ``held``, whose robot stays, is the
        preferred parent): [(position, parent)], parent a node id, or -1 - k for the
        k-th position of the list. At most ``limit``; ties go to the candidate nearest
        to ``robots_at``. See the deploy module's docstring, step 3."""
        prob, pl, A, nodes = self.p, self.pl, self.graph.A, self.graph.nodes
        K = self.candidates()
        if not len(K) or not U or limit < 1:
            return []
        self.prefetch(list(S) + list(U))
        linkS = np.zeros(len(K), bool)
        par = np.full(len(K), -1)
        best_r = np.full(len(K), -np.inf)
        for s in S:
            rs = self.cand_rss(s)
            ok = rs >= prob.signal.gamma_dbm
            pref = rs + np.where(s == 0 or s in held, 1e3, 0.0)
            better = ok & (pref > best_r)
            par[better] = s
            best_r[better] = pref[better]
            linkS |= ok
        LU = np.zeros((len(K), len(U)), bool)
        for c, u in enumerate(U):
            LU[:, c] = self.cand_rss(u) >= prob.signal.gamma_dbm
        AU = A[np.ix_(U, U)]
        H = hop_matrix(AU)
        near = np.min([np.hypot(*(K - np.asarray(p)).T) for p in robots_at], axis=0)
        chosen: list[tuple[np.ndarray, int]] = []
        left = list(range(len(U)))
        dist_to_U = None
        for _ in range(limit):
            if not left:
                break
            comps = components(AU[np.ix_(left, left)])
            M = np.zeros((len(left), len(comps)), bool)
            for ci, comp in enumerate(comps):
                M[comp, ci] = True
            touched = (LU[:, left].astype(np.int32) @ M.astype(np.int32)) > 0
            gain = touched.astype(np.int32) @ np.array([len(c) for c in comps])
            gain = np.where(linkS, gain, -1)
            if gain.max() > 0:
                # Among the candidates of most gain: most hops saved (a goal it links
                # directly is one hop from a node in place, the others of its group as
                # many hops further as they are from those), then the nearest robot.
                best = np.flatnonzero(gain == gain.max())
                Hl = H[np.ix_(left, left)]
                direct = LU[np.ix_(best, np.asarray(left, dtype=np.intp))]
                hop = np.where(direct[:, :, None], Hl[None, :, :], np.inf).min(axis=1) + 1.0
                saved = np.where(np.isfinite(hop), len(left) + 1.0 - hop, 0.0).sum(axis=1)
                k = int(best[np.lexsort((near[best], -saved))[0]])
                newly: set[int] = set()
                for ci in np.flatnonzero(touched[k]).tolist():
                    newly.update(left[i] for i in comps[ci])
            else:
                # Chain extension towards the nearest unreachable goal.
                if dist_to_U is None or dist_to_U[1] != tuple(left):
                    fields = [pl.plain_field(nodes[U[c]]) for c in left]
                    dmin = np.min(fields, axis=0)
                    i, j = prob.grid.cell_of(K)
                    dist_to_U = (dmin[i, j], tuple(left))
                d = np.where(linkS, dist_to_U[0], np.inf)
                k = int(np.argmin(d))
                placed = [nodes[s] for s in S] + [c[0] for c in chosen]
                current = min(float(dist_to_U[0][int(np.argmin(np.hypot(*(K - s).T)))]) for s in placed)
                if not np.isfinite(d[k]) or d[k] >= current - 1e-6:
                    break
                newly = set()
            chosen.append((K[k].copy(), int(par[k])))
            lk = linked(prob.grid, prob.signal, K, np.broadcast_to(K[k], K.shape))
            fresh = lk & ~linkS
            par[fresh] = -len(chosen)
            linkS |= lk
            left = [c for c in left if c not in newly]
        return chosen

    def between_depths(
        self, pool: list[int], todo: list[int], placed: list[int], hops: dict[int, int], pos: Sequence[np.ndarray], node_of: Sequence[int | None], held: Container[int]
    ) -> tuple[int, np.ndarray, int] | None:
        """DP-FMM's relay between depths (Sect. 2.2, Fig. 2(d), g1'): the best (robot,
        position, parent) for one robot of ``pool`` to move to, or None. ``placed``: the
        nodes in place, ``hops[u]`` each one's hops to the base station along its tree
        parents; ``pos`` / ``node_of``: where each robot is and the node it stands on.
        Candidates are scored by the goals of ``todo`` newly linked, then the hops saved
        the goals already linked, then the robot's displacement; the robot's own node
        stops being a link, so no goal may lose its link; one must link a new goal or
        save HOP_SAVING_MIN hops."""
        K = self.candidates()
        if not len(K):
            return None
        g = self.p.signal.gamma_dbm
        A = self.graph.A
        H = hop_matrix(A[np.ix_(todo, todo)])  # hops among the goals still to visit

        def via(L: np.ndarray) -> np.ndarray:
            """Depth of each todo goal through sources that link the goals L (.., n)."""
            Hm = np.where(L[..., :, None], H, np.inf)
            return 1.0 + Hm.min(axis=-2)

        # Hops counted from the base station (n(x_g) of Sect. 2.2): a node in place is
        # as many hops from it as its chain of tree parents.
        self.prefetch(todo + placed)
        da = np.array([hops[u] for u in placed], dtype=float)
        D = {u: da[i] + via(A[u, todo]) for i, u in enumerate(placed)}
        d_old = np.min([D[u] for u in placed], axis=0)
        LK = np.column_stack([self.cand_rss(v) >= g for v in todo])  # (K, n)
        DK = via(LK)  # (K, n): hops from the candidate
        KP = np.column_stack([self.cand_rss(u) >= g for u in placed])  # (K, |placed|)
        best = None
        for r in pool:
            q = node_of[r]
            rest = [i for i, u in enumerate(placed) if u != q]
            if not rest:
                continue
            d_rest = np.min([D[placed[i]] for i in rest], axis=0)
            dk = np.where(KP[:, rest], da[rest][None, :], np.inf).min(axis=1) + 1.0  # (K,) the candidate's own hops
            ok = np.isfinite(dk)
            d_new = np.where(ok[:, None], np.minimum(d_rest[None, :], np.where(ok, dk, 0.0)[:, None] + DK), d_rest[None, :])
            fin_old = np.isfinite(d_old)[None, :]
            fin_new = np.isfinite(d_new)
            lost = (fin_old & ~fin_new).any(axis=1)
            newly = (~fin_old & fin_new).sum(axis=1)
            both = fin_old & fin_new
            saved = np.where(both, np.where(both, d_old[None, :], 0.0) - np.where(both, d_new, 0.0), 0.0).sum(axis=1)
            good = ok & ~lost & ((newly > 0) | (saved >= HOP_SAVING_MIN))
            if not good.any():
                continue
            disp = np.hypot(*(K - pos[r]).T)
            for k in np.flatnonzero(good).tolist():
                key = (-int(newly[k]), -float(saved[k]), float(disp[k]), r, int(k))
                if best is None or key < best[0]:
                    best = (key, r, int(k), rest)
        if best is None:
            return None
        _, r, k, rest = best
        ups = [placed[i] for i in rest if KP[k, i]]
        low = min(hops[u] for u in ups)
        up = max((u for u in ups if hops[u] == low), key=lambda u: (u == 0 or u in held, float(self.cand_rss(u)[k]), -u))
        return r, K[k], up
