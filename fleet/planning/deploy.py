"""Deployment planning: DP-FMM (Sect. 2.2, 5.1) and DPA-FMM (Sect. 5.2, eq. 5, Alg. 2).

Our reading of the paper, step by step:

1. Link graph over the base station and the goals (both directions >= gamma); goals
   not connected to the base station through it need relays.
2. Relay positions, greedily (fewest relays): among candidate points (a lattice of free
   points with clearance) linked to what is already connected, take the one that
   connects the most unconnected goals (counting goals it reaches through each other);
   when none connects any, extend a chain: take the linked candidate nearest (FMM
   distance) to an unconnected goal. The paper's condition d(tau_f) / d_cov <= N is
   computed and reported.
3. Min-hop tree over base station + goals + relay positions (BFS). Among the nodes one
   hop nearer, parents are chosen to make as few goals relays as possible (greedy set
   cover; the base station and relay positions first). A node's depth n(g) is its
   hop count.
4. Depth by depth, tasks are handed to robots with the Hungarian method on the cost of
   eq. 4 (plus the time a robot still has to wait, as distance). DP-FMM: one node per
   task, and goals prefer robots that have not visited a goal (one robot per goal).
   DPA-FMM: goals of a depth are clustered by least detour (eq. 5) to the destinations
   of that depth (relay positions and goals that other goals hang from); the waypoints
   of a cluster are visited in the order of least eq. 4 cost, exact up to
   ``EXACT_ORDER_LIMIT`` waypoints, nearest-neighbour + 2-opt above.
5. A robot arrives at a node no earlier than the node's parent is in place (it waits
   where it is: "robots wait where their relay is late"). A robot on a node that other
   nodes hang from stays there for the rest of the mission, so that the robots that
   stop below it stay connected; a robot on a leaf is free for a new task (DP-FMM:
   "after visiting g1 the robot is free and moves to g1'"). Only when no robot is
   free (fewer robots than the plan needs) a relay whose whole subtree is in place is
   taken back. Paths
   are CA-FMM (eq. 3) over the coverage of the base station and the nodes held, with
   the robots standing there as obstacles.

Hence at each goal's visit instant the chain of tree links to the base station is in
place, which is what ``goal_link`` measures.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from ..errors import InfeasibleDeployment
from ..signal import linked, los_range, rss
from .common import UNREACHABLE, FieldCache, Leg, Plan, Planner, Problem, RobotPlan, hungarian

__all__ = ["relay_positions", "deployment_tree", "dp_condition", "plan_dp_fmm", "plan_dpa_fmm", "EXACT_ORDER_LIMIT"]

EXACT_ORDER_LIMIT = 8  # 8! = 40320 orders, evaluated at once with numpy in a few ms
CANDIDATE_SPACING = 1.0  # [m] lattice of candidate relay positions
CANDIDATE_CLEARANCE = 0.5  # [m] distance a candidate keeps from any wall cell


def _candidates(problem: Problem) -> np.ndarray:
    from scipy import ndimage

    g = problem.grid
    r = g.resolution
    clear = ndimage.distance_transform_edt(~g.walls) * r
    k = max(int(round(CANDIDATE_SPACING / r)), 1)
    ii, jj = np.mgrid[k // 2 : g.shape[0] : k, k // 2 : g.shape[1] : k]
    ok = clear[ii, jj] >= CANDIDATE_CLEARANCE + 0.5 * r
    pts = g.center_of(ii[ok], jj[ok])
    # Only candidates a robot can reach from the base station's region.
    return pts


def _components(adj: np.ndarray) -> list[list[int]]:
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


def _link_matrix(problem: Problem, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = len(pts)
    iu, ju = np.triu_indices(n, 1)
    R = np.full((n, n), -np.inf)
    if len(iu):
        v = rss(problem.grid, problem.signal, pts[iu], pts[ju])
        R[iu, ju] = v
        R[ju, iu] = v
    return R >= problem.signal.gamma_dbm, R


def relay_positions(problem: Problem, planner: Planner) -> tuple[np.ndarray, tuple[int, ...]]:
    """Relay positions (M, 2) [m] that connect every goal the map allows, and the goals
    (indices) that no chain of relays can connect."""
    base, goals = problem.base, problem.goals
    nodes = np.vstack([base[None, :], goals])
    A, _ = _link_matrix(problem, nodes)
    conn_comp = [c for c in _components(A) if 0 in c][0]
    U = sorted(set(range(1, len(nodes))) - set(conn_comp))
    if not U:
        return np.zeros((0, 2)), ()
    K = _candidates(problem)
    lab_ok = planner._labels_of(K) == planner._labels_of(base[None, :])[0]
    K = K[lab_ok]
    S = [nodes[v] for v in conn_comp]
    linkS = np.zeros(len(K), bool)
    for s in S:
        linkS |= linked(problem.grid, problem.signal, K, np.broadcast_to(s, K.shape))
    LU = np.zeros((len(K), len(U)), bool)
    for c, u in enumerate(U):
        LU[:, c] = linked(problem.grid, problem.signal, K, np.broadcast_to(nodes[u], K.shape))
    chosen: list[np.ndarray] = []
    dist_to_U = None
    dbase = np.hypot(*(K - base).T)
    for _ in range(len(goals) + 200):
        if not U:
            break
        sub = A[np.ix_(U, U)]
        comps = _components(sub)
        M = np.zeros((len(U), len(comps)), bool)
        for ci, comp in enumerate(comps):
            M[comp, ci] = True
        touched = (LU.astype(np.int32) @ M.astype(np.int32)) > 0
        gain = touched.astype(np.int32) @ np.array([len(c) for c in comps])
        gain = np.where(linkS, gain, -1)
        if gain.max() > 0:
            best = np.flatnonzero(gain == gain.max())
            k = int(best[np.argmin(dbase[best])])
            newly = set()
            for ci in np.flatnonzero(touched[k]):
                newly.update(U[i] for i in comps[ci])
        else:
            # Chain extension towards the nearest unconnected goal.
            if dist_to_U is None or dist_to_U[1] != tuple(U):
                fields = [planner.plain_field(nodes[u]) for u in U]
                dmin = np.min(fields, axis=0)
                i, j = problem.grid.cell_of(K)
                dist_to_U = (dmin[i, j], tuple(U))
            d = np.where(linkS, dist_to_U[0], np.inf)
            k = int(np.argmin(d))
            current = min([float(dist_to_U[0][int(np.argmin(np.hypot(*(K - s).T)))]) for s in S])
            if not np.isfinite(d[k]) or d[k] >= current - 1e-6:
                break
            newly = set()
        chosen.append(K[k])
        S.append(K[k])
        linkS |= linked(problem.grid, problem.signal, K, np.broadcast_to(K[k], K.shape))
        keep = [c for c, u in enumerate(U) if u not in newly]
        U = [U[c] for c in keep]
        LU = LU[:, keep]
    unserved = tuple(u - 1 for u in U)
    return np.asarray(chosen, dtype=float).reshape(-1, 2), unserved


def deployment_tree(problem: Problem, relays: np.ndarray) -> tuple[np.ndarray, list[int], list[int]]:
    """Min-hop tree over [base] + goals + relays.

    Returns node positions (1 + G + M, 2), parent (base: -1, unconnected: -2) and depth
    (base 0, unconnected -1).
    """
    nodes = np.vstack([problem.base[None, :], problem.goals, relays.reshape(-1, 2)])
    A, R = _link_matrix(problem, nodes)
    n = len(nodes)
    depth = [-1] * n
    parent = [-2] * n
    depth[0] = 0
    parent[0] = -1
    frontier = [0]
    d = 0
    n_goals = len(problem.goals)
    while frontier:
        d += 1
        nxt = [int(v) for v in np.flatnonzero(A[frontier].any(axis=0)) if depth[int(v)] == -1]
        for v in nxt:
            depth[v] = d
        # Parents by greedy set cover: every goal that becomes a parent must keep a
        # robot standing (a relay), so use as few as possible. The base station and
        # relay positions are occupied anyway and come first; then the goal that takes
        # the most children; a child's link to its parent is its strongest among them.
        todo = set(nxt)
        free_parents = [u for u in frontier if u == 0 or u > n_goals]
        goal_parents = [u for u in frontier if 0 < u <= n_goals]
        for v in sorted(todo):
            ups = [u for u in free_parents if A[u, v]]
            if ups:
                parent[v] = max(ups, key=lambda u: (R[u, v], -u))
        todo = {v for v in todo if parent[v] == -2}
        while todo:
            u = max(goal_parents, key=lambda u: (sum(1 for v in todo if A[u, v]), -u))
            mine = sorted(v for v in todo if A[u, v])
            for v in mine:
                parent[v] = u
            todo -= set(mine)
        frontier = sorted(nxt)
    return nodes, parent, depth


def dp_condition(problem: Problem, planner: Planner) -> dict:
    """The paper's condition d(tau_f) / d_cov <= N (Sect. 5.1).

    tau_f: shortest (FMM) path from the base station to the farthest goal; d_cov: the
    line-of-sight link range, the distance at which a link always holds in free space.
    """
    T = planner.plain_field(problem.base)
    i, j = problem.grid.cell_of(problem.goals)
    d = T[i, j]
    d_f = float(np.max(d)) if len(d) else 0.0
    d_cov = los_range(problem.signal)
    n = len(problem.robots)
    ratio = d_f / d_cov if d_cov > 0 else math.inf
    return {"d_tau_f": round(d_f, 3), "d_cov": round(d_cov, 3), "N": n, "ratio": round(ratio, 4), "holds": bool(ratio <= n)}


# ----------------------------------------------------------------- visit order


def _order_cost(C: np.ndarray, start: int, seq, end: int | None) -> float:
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


# ----------------------------------------------------------------- scheduling


class _Schedule:
    def __init__(self, problem: Problem, planner: Planner, nodes, parent, depth, n_goals, mode):
        self.p = problem
        self.pl = planner
        self.nodes = nodes
        self.parent = parent
        self.depth = depth
        self.n_goals = n_goals
        self.mode = mode
        n = len(nodes)
        self.children = [[] for _ in range(n)]
        for v in range(1, n):
            if parent[v] >= 0:
                self.children[parent[v]].append(v)
        self.subtree = [self._sub(v) for v in range(n)]
        self.t_in = [None] * n
        self.t_in[0] = 0.0
        self.occupant = [None] * n
        self.unserved: set[int] = {v for v in range(1, n) if depth[v] < 0}
        N = len(problem.robots)
        self.robots = [RobotPlan(start=problem.robots[r].copy()) for r in range(N)]
        self.pos = [problem.robots[r].copy() for r in range(N)]
        self.free_at: list[float | None] = [0.0] * N
        self.held: list[int | None] = [None] * N
        self.visited_goal = [False] * N

    def _sub(self, v):
        out, stack = [], list(self.children[v])
        while stack:
            u = stack.pop()
            out.append(u)
            stack.extend(self.children[u])
        return out

    def is_goal(self, v):
        return 1 <= v <= self.n_goals

    def _release(self):
        for r, v in enumerate(self.held):
            if v is None:
                continue
            sub = [u for u in self.subtree[v] if u not in self.unserved]
            if all(self.t_in[u] is not None for u in sub):
                self.free_at[r] = max([self.t_in[v]] + [self.t_in[u] for u in sub])
                self.held[r] = None
                self.occupant[v] = None

    def _sources(self):
        return [self.p.base] + [self.nodes[v] for v in range(1, len(self.nodes)) if self.occupant[v] is not None]

    def _standing(self):
        return [self.nodes[v] for v in range(1, len(self.nodes)) if self.occupant[v] is not None]

    def run_task(self, r: int, seq: list[int]):
        t = self.free_at[r]
        pos = self.pos[r]
        speed = self.p.speed
        for v in seq:
            target = self.nodes[v]
            sources = tuple((float(p[0]), float(p[1])) for p in self._sources())
            standing = tuple((float(p[0]), float(p[1])) for p in self._standing())
            path = self.pl.leg_path(pos, target, "ca-fmm", sources, standing)
            travel = float(np.hypot(*np.diff(path, axis=0).T).sum()) / speed
            ready = self.t_in[self.parent[v]]
            depart = max(t, ready - travel)
            kind = "visit" if self.is_goal(v) else "relay"
            self.robots[r].legs.append(Leg(path, depart, kind, v - 1 if kind == "visit" else None, "ca-fmm", sources, standing))
            t = depart + travel
            self.t_in[v] = t
            pos = target
            if kind == "visit":
                self.visited_goal[r] = True
        last = seq[-1]
        self.pos[r] = pos.copy()
        live_children = [u for u in self.children[last] if u not in self.unserved]
        if live_children:
            self.held[r] = last
            self.occupant[last] = r
            self.free_at[r] = None
            self.robots[r].relay_at = self.nodes[last].copy()
        else:
            self.free_at[r] = t
            self.robots[r].relay_at = None

    def assign(self, tasks: list[list[int]]):
        pending = list(tasks)
        for _ in range(len(tasks) + len(self.robots) + 2):
            if not pending:
                return
            pool = [r for r in range(len(self.robots)) if self.free_at[r] is not None]
            if not pool:
                # Out of robots: take back relays whose whole subtree is in place. The
                # nodes below them lose their link once they leave, so only now.
                self._release()
                pool = [r for r in range(len(self.robots)) if self.free_at[r] is not None]
            if not pool:
                self._give_up(pending)
                return
            firsts = np.array([self.nodes[seq[0]] for seq in pending])
            C = self.pl.cost(np.array([self.pos[r] for r in pool]), firsts)
            for a, r in enumerate(pool):
                for b, seq in enumerate(pending):
                    ready = self.t_in[self.parent[seq[0]]]
                    C[a, b] += self.p.speed * max(0.0, self.free_at[r] - ready)
                    goal_task = any(self.is_goal(v) for v in seq)
                    if self.mode == "dp" and goal_task and self.visited_goal[r]:
                        C[a, b] += 1e6  # one robot per goal while unused robots remain
                    if self.mode == "dpa" and not self.robots[r].legs:
                        C[a, b] += 1e-3  # ties go to robots already in use
            done = []
            for a, b in hungarian(C):
                if C[a, b] >= UNREACHABLE:
                    continue
                self.run_task(pool[a], pending[b])
                done.append(b)
            if not done:
                self._give_up(pending)
                return
            pending = [s for b, s in enumerate(pending) if b not in done]

    def _give_up(self, pending):
        """No robot can take these tasks: their nodes and everything below are unserved."""
        for seq in pending:
            for v in seq:
                self.unserved.add(v)
                self.unserved.update(self.subtree[v])

    def level_nodes(self, L):
        return [v for v in range(1, len(self.nodes)) if self.depth[v] == L and v not in self.unserved]


def _plan(problem: Problem, mode: str, cache: FieldCache | None = None) -> Plan:
    pl = Planner(problem, cache)
    n_goals = len(problem.goals)
    algorithm = "dp-fmm" if mode == "dp" else "dpa-fmm"
    if mode == "dp" and len(problem.robots) < n_goals:
        raise InfeasibleDeployment(
            f"dp-fmm needs one robot per goal: {len(problem.robots)} robots for {n_goals} goals (use dpa-fmm)",
            unserved=tuple(range(n_goals)),
        )
    relays, cut_off = relay_positions(problem, pl)
    nodes, parent, depth = deployment_tree(problem, relays)
    sch = _Schedule(problem, pl, nodes, parent, depth, n_goals, mode)
    max_depth = max(depth)
    for L in range(1, max_depth + 1):
        level = sch.level_nodes(L)
        if not level:
            continue
        if mode == "dp":
            tasks = [[v] for v in level]
        else:
            tasks = _clusters(sch, level)
        sch.assign(tasks)
    unserved = tuple(sorted(v - 1 for v in sch.unserved if 1 <= v <= n_goals))
    diag = {
        "dp_condition": dp_condition(problem, pl),
        "relay_positions": int(len(relays)),
        "tree_depth_max": int(max_depth),
        "goal_depth": [int(d) for d in depth[1 : n_goals + 1]],
        "unserved_goals": list(unserved),
    }
    return Plan(algorithm, sch.robots, relays, parent, depth, unserved, diag)


def _clusters(sch: _Schedule, level: list[int]) -> list[list[int]]:
    """Eq. 5 clustering of one depth's nodes into visit sequences.

    Nodes are grouped by their link l (tree parent): the robots come from l's
    direction, following its signal. Within a group, destinations are the nodes that
    must stay occupied (relay positions and goals other nodes hang from); every other
    goal is a waypoint, put in the cluster of the destination i with the least detour
    (c_lp + c_pi) - c_li. A group without destinations is one open cluster from l.
    Each cluster is (ordered waypoints..., destination).
    """
    by_link: dict[int, list[int]] = {}
    for v in level:
        by_link.setdefault(sch.parent[v], []).append(v)
    tasks = []
    for l in sorted(by_link):
        group = by_link[l]
        dests = [v for v in group if not sch.is_goal(v) or any(u not in sch.unserved for u in sch.children[v])]
        way = [v for v in group if v not in dests]
        ids = [l] + group
        pos = {v: i for i, v in enumerate(ids)}
        C = sch.pl.cost(sch.nodes[ids], sch.nodes[ids])
        if not dests:
            order = best_order(C, 0, [pos[v] for v in way], None)
            tasks.append([ids[k] for k in order])
            continue
        members: dict[int, list[int]] = {i: [] for i in dests}
        for p in way:
            det = [C[0, pos[p]] + C[pos[p], pos[i]] - C[0, pos[i]] for i in dests]
            members[dests[int(np.argmin(det))]].append(p)
        for i in dests:
            order = best_order(C, 0, [pos[v] for v in members[i]], pos[i])
            tasks.append([ids[k] for k in order] + [i])
    return tasks


def plan_dp_fmm(problem: Problem, cache: FieldCache | None = None) -> Plan:
    """DP-FMM: the deployment planner with CA-FMM paths, one robot per goal."""
    return _plan(problem, "dp", cache)


def plan_dpa_fmm(problem: Problem, cache: FieldCache | None = None) -> Plan:
    """DPA-FMM: DP-FMM plus eq. 5 clustering, so fewer robots serve the goals."""
    return _plan(problem, "dpa", cache)
