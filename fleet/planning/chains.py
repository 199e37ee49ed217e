"""CHAIN-VRP: our planner beyond the paper. A tree of relay chains, then few robots
routed through many goals by a routing solver, with "chain in place before the visit"
as a release time, and freed relays reassigned.

The paper's DPA-FMM (Sect. 5.2) mixes three decisions in one greedy loop: where the
relays stand, which robot visits which goal, and in which order. Its own Sect. 7 asks
for fewer robots than goals, freed robots reassigned, and a real (mTSP-like) solver
for the order. This planner splits the three:

1. **Relay structure: a tree of chains.** The link graph (both directions >= gamma,
   the paper's Sect. 2.2 rule and the same mean signal model the metrics judge) over
   the base station and the goals. Goals no chain reaches get relay positions, chosen
   as DPA-FMM chooses them (:meth:`~fleet.planning.links.RelaySites.choose`: the
   candidate that links the most unreachable goals, else a chain extension towards the
   nearest), until every goal is linked or none can be. A min-hop tree (BFS from the
   base station; in each layer the parents by greedy set cover, so that as few nodes as
   possible must keep a robot standing) gives each goal its chain: its ancestors. A
   goal's visit needs every ancestor occupied at that instant (``goal_link`` 1.0 by
   construction). A chain of goals can be long (goal linked to goal across a floor): goals
   deeper than ``CHAIN_SHARE`` x K get relay positions that shortcut their chain, kept
   while they shorten it, since every hop is a robot standing. Relays with no goal below
   are dropped.

2. **Phases of the tree, so that K robots suffice.** The inner nodes (relay positions,
   and goals that others hang from) are taken in depth-first order and cut into phases:
   a phase holds an ancestor-closed set of at most ``HOLD_SHARE`` x K inner nodes (at
   least the deepest chain; a chain longer than K - 1 cannot be served, its goals are
   reported unserved). Depth-first keeps each phase one region of the floor, and a node
   stays in consecutive phases only, so its robot stands once and then is free.

3. **Routing per phase, by OR-Tools.** The robots that hold nothing in the phase
   (visitors), each from where and when it is free, visit the phase's leaf goals. That
   is a vehicle-routing problem with open routes, several start points, per-goal
   release times (the instant the goal's chain is complete: "chain in place before the
   visit", waiting allowed) and a soft cap on each robot's route length. We use
   OR-Tools routing rather than PyVRP because its time dimension takes release times,
   per-vehicle start times and a global span cost (the makespan T: what few robots
   are short of) in one model, and its search is deterministic with a fixed solution
   budget (``solution_limit``); PyVRP would need its own seed and a duration objective
   it does not have. Objective: total distance (d_tot) + ``SPAN_WEIGHT`` x (goals per
   robot) x makespan (few robots: T is what they are short of; one goal per robot:
   distance is) + ``CAP_PENALTY`` x route length over ``ROUTE_CAP`` x the farthest goal's
   distance, times the goals per robot when there are fewer robots than goals (keeps d_max
   near FMM's when robots are plenty; with few robots every route is goals-per-robot times
   longer, and a cap at one goal's reach made the robots that had driven far cost 5 x per
   metre, so a phase's goals went to one fresh robot while the others idled and T grew).
   Costs are geodesic distances
   (plain FMM fields, eq. 2) between the goals and the robots' positions, in decimetres.
   A budget of solutions found (``SolverBudget``, 30: guided local search adds nothing
   measured past about 20 and slows down) decides; the time limit is a safety net only.

4. **Freed robots reassigned.** Between phases, a robot whose inner node is not in the
   next phase is free from the instant the last goal hanging from its node is visited;
   the next phase's new inner nodes take robots by the Hungarian method on arrival time
   (where it is, when it is free, how far), and every robot left becomes a visitor.

Paths are CA-FMM legs (eq. 3, Alg. 1) over the coverage of the base station and of the
robots holding nodes (``relays``: the holders; the rule the robot agents share,
:func:`~fleet.planning.common.leg_coverage`), which keeps a visitor in coverage between
goals more often than a shortest path would; above ``CA_LEGS_MAX_GOALS`` goals they are
plain FMM legs (``planner='fmm'``), whose fields the routing has solved already. Departures are set from the real path lengths:
a robot leaves so that it reaches a goal no earlier than the goal's chain is in place
(it waits where it is), and a holder leaves its node only after the last goal below it
is visited. The plan is the same record as the paper's planners (legs, departures,
relays), so the runtime, the metrics and the robot agents need no special case.
Deterministic: no randomness, a solution budget and never a wall-clock limit decides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InfeasibleDeployment
from ..fmm import path_length
from .common import UNREACHABLE, FieldCache, Leg, PeerLeg, Plan, Planner, Problem, RobotPlan, hungarian, leg_coverage, peer_leg, point_tuples
from .links import LinkGraph, RelaySites

__all__ = ["plan_chain_vrp", "SolverBudget", "SPAN_WEIGHT", "ROUTE_CAP", "route_cap", "CAP_PENALTY", "HOLD_SHARE", "relay_tree"]

SPAN_WEIGHT = 1.0  # cost of a metre of makespan against a metre of total distance
ROUTE_CAP = 1.4  # soft cap on a route: ROUTE_CAP x the farthest goal's geodesic distance from the starts (x goals per robot when > 1)
CAP_PENALTY = 4  # cost per metre of route over the cap
CHAIN_SHARE = 0.5  # chains longer than this share of the robots are shortened with relays where possible
HOLD_SHARE = 0.5  # a phase holds at most this share of the robots as relays (at least the deepest chain)
CA_LEGS_MAX_GOALS = 100  # above: plain FMM legs (their fields are solved for the routing anyway; a CA-FMM solve per leg would double the time)
METAHEURISTIC = "GUIDED_LOCAL_SEARCH"  # OR-Tools local search metaheuristic
_SCALE = 10  # solver units per metre (integers: decimetres)


@dataclass(frozen=True)
class SolverBudget:
    """The routing solver's budget: ``solutions`` (OR-Tools ``solution_limit``) decides;
    ``time_limit`` [s] is only a safety net far above what the budget takes, so that the
    result never depends on the machine's speed (a test checks that changing it changes
    nothing)."""

    solutions: int = 30
    time_limit: float = 600.0


@dataclass
class _Tree:
    nodes: list[np.ndarray]
    parent: dict[int, int]
    depth: dict[int, int]
    children: dict[int, list[int]] = field(default_factory=dict)

    def ancestors(self, v: int) -> list[int]:
        """Inner nodes from v's parent up to (not including) the base station."""
        out = []
        u = self.parent.get(v, 0)
        while u > 0:
            out.append(u)
            u = self.parent[u]
        return out


def _bfs_tree(A: np.ndarray, R: np.ndarray, nodes: list[int]) -> tuple[dict[int, int], dict[int, int]]:
    """Min-hop tree from node 0 over ``nodes``; each layer's parents by greedy set cover
    of the previous layer (fewest standing robots), a child's link its strongest."""
    depth = {0: 0}
    parent: dict[int, int] = {}
    frontier = [0]
    left = set(nodes) - {0}
    d = 0
    while frontier and left:
        d += 1
        nxt = sorted(v for v in left if A[frontier, v].any())
        if not nxt:
            break
        todo = set(nxt)
        if 0 in frontier:
            for v in sorted(todo):
                if A[0, v]:
                    parent[v] = 0
            todo = {v for v in todo if v not in parent}
        chosen: list[int] = []
        while todo:
            u = max((u for u in frontier if u != 0), key=lambda u: (sum(1 for v in todo if A[u, v]), -u))
            chosen.append(u)
            todo -= {v for v in todo if A[u, v]}
        for v in nxt:
            if v not in parent:
                parent[v] = max((u for u in chosen if A[u, v]), key=lambda u: (R[u, v], -u))
            depth[v] = d
        left -= set(nxt)
        frontier = nxt
    return parent, depth


def relay_tree(problem: Problem, pl: Planner, max_depth: int | None = None) -> tuple[_Tree, list[int]]:
    """Step 1 of the module docstring: the tree of chains over the base station (node 0),
    the goals (1..G) and relay positions (G+1..); and the goals (indices) no chain
    reaches. With ``max_depth``, goals deeper than it get relay positions that shorten
    their chains (linked to nodes at most ``max_depth`` - 2 hops out), while that helps."""
    G = len(problem.goals)
    graph = LinkGraph(problem)
    sites = RelaySites(problem, pl, graph)
    nodes = list(range(G + 1))
    for _ in range(G + 1):
        parent, depth = _bfs_tree(graph.A, graph.R, nodes)
        U = [v for v in range(1, G + 1) if v not in depth]
        if not U:
            break
        S = sorted(depth)
        chosen = sites.choose(S, U, [problem.base], len(U), held=())
        if not chosen:
            break
        for xy, _up in chosen:
            nodes.append(graph.add_node(xy))
    if max_depth is not None and max_depth >= 2:
        for _ in range(G + 1):
            parent, depth = _bfs_tree(graph.A, graph.R, nodes)
            deep = [v for v in range(1, G + 1) if depth.get(v, 0) > max_depth]
            if not deep:
                break
            S = sorted(v for v, d in depth.items() if d <= max_depth - 2)
            chosen = sites.choose(S, deep, [problem.base], len(deep), held=())
            if not chosen:
                break
            before = sum(depth[v] for v in deep)
            added = [graph.add_node(xy) for xy, _up in chosen]
            _, d2 = _bfs_tree(graph.A, graph.R, nodes + added)
            if sum(d2[v] for v in deep) >= before:
                break  # no shorter chain: the relays stay out of the tree
            nodes += added
    parent, depth = _bfs_tree(graph.A, graph.R, nodes)
    # Drop relays with no goal below them (repeat: a chain of such relays).
    while True:
        kids: dict[int, list[int]] = {}
        for v, u in parent.items():
            kids.setdefault(u, []).append(v)
        dead = [v for v in parent if v > G and not kids.get(v)]
        if not dead:
            break
        for v in dead:
            parent.pop(v)
            depth.pop(v)
    children: dict[int, list[int]] = {}
    for v in sorted(parent):
        children.setdefault(parent[v], []).append(v)
    unserved = [v - 1 for v in range(1, G + 1) if v not in depth]
    return _Tree([np.asarray(p, float) for p in graph.nodes], parent, depth, children), unserved


def _phases(tree: _Tree, cap: int) -> tuple[list[list[int]], set[int]]:
    """Step 2: the inner nodes in depth-first order cut into ancestor-closed hold sets
    of at most ``cap`` nodes (or the one chain that needs more, when ``cap`` is below
    it but the chain fits ``limit``); and the inner nodes too deep to serve."""
    inner = [v for v in _dfs(tree) if v != 0 and tree.children.get(v)]
    phases: list[list[int]] = []
    cur: list[int] = []
    too_deep: set[int] = set()
    for v in inner:
        need = [*reversed(tree.ancestors(v)), v]
        if len(need) > cap:
            too_deep.add(v)
            continue
        merged = cur + [u for u in need if u not in cur]
        if len(merged) > cap and cur:
            phases.append(cur)
            merged = list(need)
        cur = merged
    if cur:
        phases.append(cur)
    return phases, too_deep


def _dfs(tree: _Tree) -> list[int]:
    out, stack = [], [0]
    while stack:
        v = stack.pop()
        out.append(v)
        stack.extend(reversed(tree.children.get(v, [])))
    return out


class _Schedule:
    """Robots' positions, free times and legs while the phases are planned."""

    def __init__(self, problem: Problem, pl: Planner, tree: _Tree):
        self.p, self.pl, self.tree = problem, pl, tree
        K = len(problem.robots)
        self.pos = [problem.robots[r].astype(float).copy() for r in range(K)]
        self.free = [0.0] * K
        self.dist = [0.0] * K  # route length so far [m]
        self.robots = [RobotPlan(start=problem.robots[r].copy()) for r in range(K)]
        self.holding: dict[int, int] = {}  # node -> robot standing on it
        self.t_in: dict[int, float] = {0: 0.0}
        self.visit_t: dict[int, float] = {}  # goal node -> visit time
        self.order = 0
        self.ca = len(problem.goals) <= CA_LEGS_MAX_GOALS
        self.before: list[PeerLeg] = []

    def geo(self, targets: list[int], starts: list[np.ndarray]) -> np.ndarray:
        """(len(starts), len(targets)) geodesic distances [m] (plain FMM fields of the targets)."""
        out = np.empty((len(starts), len(targets)))
        P = np.asarray(starts, float).reshape(-1, 2)
        i, j = self.p.grid.cell_of(P)
        ny, nx = self.p.grid.shape
        i, j = np.clip(i, 0, ny - 1), np.clip(j, 0, nx - 1)
        for c, v in enumerate(targets):
            T = self.pl.plain_field(self.tree.nodes[v])
            out[:, c] = np.where(np.isfinite(T[i, j]), T[i, j], UNREACHABLE)
        return out

    def go(self, r: int, v: int, not_before: float, kind: str) -> float:
        """Robot r moves to node v, arriving no earlier than ``not_before`` (a visit) or
        leaving no earlier than it (a holder: the chain grows outwards, each link from
        a node in place, so that it drives in coverage); returns the arrival."""
        target = self.tree.nodes[v]
        k = self.order
        if self.ca:
            relays = tuple(sorted(q for q in self.holding.values() if q != r))
            src, stand = leg_coverage(self.p.base, self.before, r, relays)
            sources, standing = point_tuples(src), point_tuples(stand)
            path = self.pl.leg_path(self.pos[r], target, "ca-fmm", sources, standing)
        else:
            relays, sources, standing = None, (), ()
            path = self.pl.fmm_path(self.pos[r], target)
        travel = path_length(path) / self.p.speed
        depart = max(self.free[r], not_before - travel)
        G = len(self.p.goals)
        goal = v - 1 if 1 <= v <= G else None
        self.robots[r].legs.append(Leg(path, depart, "visit" if goal is not None else "relay", goal, "ca-fmm" if self.ca else "fmm", sources, standing, k, relays))
        self.before.append(peer_leg(self.pl, r, k, path))
        self.order += 1
        self.pos[r] = target.copy()
        self.dist[r] += path_length(path)
        self.free[r] = depart + travel
        if goal is not None:
            self.visit_t[v] = self.free[r]
        return self.free[r]

    def ready(self, v: int) -> float:
        """When v's whole chain is in place."""
        return max([self.t_in[u] for u in self.tree.ancestors(v)] + [0.0])

    def release(self, u: int) -> None:
        """The robot on inner node u is free once every goal below u is visited."""
        r = self.holding.pop(u)
        below, stack = [], list(self.tree.children.get(u, []))
        while stack:
            w = stack.pop()
            below.append(w)
            stack.extend(self.tree.children.get(w, []))
        self.free[r] = max([self.free[r]] + [self.visit_t[w] for w in below if w in self.visit_t])


def _route(sched: _Schedule, vehicles: list[int], clients: list[int], release: dict[int, float], cap_m: float, budget: SolverBudget) -> list[list[int]]:
    """Step 3: open routes of ``vehicles`` through ``clients`` (node ids) by OR-Tools."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    if not clients:
        return [[] for _ in vehicles]
    nv, nc = len(vehicles), len(clients)
    starts = [sched.pos[r] for r in vehicles]
    pts = starts + [sched.tree.nodes[v] for v in clients]
    D = sched.geo(clients, pts)  # (nv + nc, nc)
    n = nv + nc + 1  # + one shared end node: routes are open
    end = n - 1
    M = np.zeros((n, n), dtype=np.int64)
    big = int(1e9)
    Dm = np.where(D >= UNREACHABLE, big / _SCALE, D)
    M[: nv + nc, nv : nv + nc] = np.rint(Dm * _SCALE).astype(np.int64)
    M[:, :nv] = big  # nothing returns to a start
    M[end, :] = big
    M[:, end] = 0
    np.fill_diagonal(M, 0)
    speed = sched.p.speed
    Tm = np.rint(M / speed).astype(np.int64) if speed != 1.0 else M
    mgr = pywrapcp.RoutingIndexManager(n, nv, list(range(nv)), [end] * nv)
    rm = pywrapcp.RoutingModel(mgr)
    # Matrices go to the solver's C++ side (a Python callback per arc costs more than the search).
    dcb = rm.RegisterTransitMatrix(M.tolist())
    tcb = rm.RegisterTransitMatrix(Tm.tolist())
    rm.SetArcCostEvaluatorOfAllVehicles(dcb)
    horizon = int(min(4e8, (max(sched.free) + max(release.values(), default=0.0) + float(Dm.sum()) / speed + 10) * _SCALE))
    rm.AddDimension(tcb, horizon, 2 * horizon, False, "time")
    td = rm.GetDimensionOrDie("time")
    # A metre of makespan weighs as much as the goals each robot has to share it (few robots:
    # T is what they are short of; one goal per robot: distance is).
    td.SetGlobalSpanCostCoefficient(max(int(round(SPAN_WEIGHT * max(1.0, nc / nv) * speed)), 0))
    for k, r in enumerate(vehicles):
        t0 = int(round(sched.free[r] * _SCALE))
        td.CumulVar(rm.Start(k)).SetRange(t0, t0)
    for c, v in enumerate(clients):
        td.CumulVar(mgr.NodeToIndex(nv + c)).SetMin(int(math.ceil(release[v] * _SCALE)))
    rm.AddDimension(dcb, 0, 2 * big, False, "dist")
    dd = rm.GetDimensionOrDie("dist")
    cap = int(round(cap_m * _SCALE))
    for k, r in enumerate(vehicles):
        d0 = int(round(sched.dist[r] * _SCALE))
        dd.CumulVar(rm.Start(k)).SetRange(d0, d0)
        dd.SetCumulVarSoftUpperBound(rm.End(k), max(cap, d0), CAP_PENALTY)
    prm = pywrapcp.DefaultRoutingSearchParameters()
    prm.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PARALLEL_CHEAPEST_INSERTION
    prm.local_search_metaheuristic = getattr(routing_enums_pb2.LocalSearchMetaheuristic, METAHEURISTIC)
    prm.solution_limit = int(budget.solutions)
    prm.time_limit.FromMilliseconds(int(budget.time_limit * 1000))
    sol = rm.SolveWithParameters(prm)
    if sol is None:
        raise InfeasibleDeployment("chain-vrp: the routing solver found no routes", unserved=tuple(v - 1 for v in clients))
    routes = []
    for k in range(nv):
        idx = sol.Value(rm.NextVar(rm.Start(k)))
        seq = []
        while not rm.IsEnd(idx):
            seq.append(clients[mgr.IndexToNode(idx) - nv])
            idx = sol.Value(rm.NextVar(idx))
        routes.append(seq)
    return routes


def _phase_leaves(tree: _Tree, phases: list[list[int]], phase_of: dict[int, int], served: list[int]) -> list[list[int]]:
    """The leaves (goals ``served`` that no phase holds) each phase visits: a goal's
    leaves go with its parent's first phase; goals hanging from the base station join
    the phase of the nearest inner node."""
    leaves: list[list[int]] = [[] for _ in range(max(len(phases), 1))]
    inner_goals = {u for H in phases for u in H}
    base_leaves = [v for v in served if v not in inner_goals and tree.parent[v] == 0]
    if phases and base_leaves:
        H_nodes = [u for H in phases for u in H]
        Dn = np.array([[float(np.hypot(*(tree.nodes[v] - tree.nodes[u]))) for u in H_nodes] for v in base_leaves])
        flat = [phase_of[u] for u in H_nodes]
        for a, v in enumerate(base_leaves):
            leaves[flat[int(np.argmin(Dn[a]))]].append(v)
    elif base_leaves:
        leaves[0].extend(base_leaves)
    for v in served:
        if v not in inner_goals and tree.parent[v] != 0:
            leaves[phase_of[tree.parent[v]]].append(v)
    return leaves


def _hold_phase(sched: _Schedule, tree: _Tree, H: list[int], K: int, speed: float) -> None:
    """Start a phase: release the inner nodes it does not hold; its new inner nodes,
    shallowest first, take robots by arrival time (Hungarian)."""
    for u in sorted(sched.holding):
        if u not in H:
            sched.release(u)
    new = [u for u in H if u not in sched.holding]
    new.sort(key=lambda u: (tree.depth[u], H.index(u)))
    while new:
        layer = [u for u in new if all(a in sched.holding for a in tree.ancestors(u))]
        if not layer:
            raise AssertionError("chain-vrp: a hold set is not ancestor-closed")  # _phases builds them closed
        idle = [r for r in range(K) if r not in sched.holding.values()]
        C = sched.geo(layer, [sched.pos[r] for r in idle]) / speed + np.asarray([sched.free[r] for r in idle])[:, None]
        for a, b in hungarian(C):
            r, u = idle[a], layer[b]
            sched.t_in[u] = sched.go(r, u, sched.ready(u), "hold")
            sched.holding[u] = r
        new = [u for u in new if u not in sched.holding]


def route_cap(far: float, goals: int, robots: int) -> float:
    """The soft cap on a robot's whole route [m]: ``ROUTE_CAP`` x ``far`` (the farthest
    goal's geodesic distance from the starts [m]), times the goals per robot when there
    are fewer robots than goals. The cap keeps d_max near FMM's when robots are plenty;
    with few robots every route is about goals-per-robot times longer, and a cap at one
    goal's reach made every robot that had driven far cost ``CAP_PENALTY`` + 1 per metre,
    so a phase's goals went to the one robot still under it while the others idled."""
    return ROUTE_CAP * far * max(1.0, goals / max(robots, 1))


def _schedule(problem: Problem, pl: Planner, tree: _Tree, phases: list[list[int]], too_deep: set[int], cap: int, unserved0: list[int], budget: SolverBudget) -> tuple[_Schedule, list[int]]:
    """Steps 3 and 4 for one cut of the tree into ``phases``: the schedule, and the goals
    (indices) left unserved."""
    K, G = len(problem.robots), len(problem.goals)
    # Goals below an inner node too deep to hold are unserved (the node itself, a goal,
    # is still visited: that needs only its ancestors).
    lost: set[int] = set()
    for v in range(1, G + 1):
        if v in tree.depth and (len(tree.ancestors(v)) > cap or any(u in too_deep for u in tree.ancestors(v))):
            lost.add(v)
    unserved = sorted(set(unserved0) | {v - 1 for v in lost})
    phase_of: dict[int, int] = {}
    for k, H in enumerate(phases):
        for u in H:
            phase_of.setdefault(u, k)  # the phase that brings it in
    sched = _Schedule(problem, pl, tree)
    served = [v for v in range(1, G + 1) if v in tree.depth and v not in lost]
    leaves = _phase_leaves(tree, phases, phase_of, served)
    far = sched.geo(served, [problem.robots[r] for r in range(K)]).min(axis=0).max() if served else 0.0
    cap_m = route_cap(float(far), G, K)
    for k in range(len(leaves)):
        _hold_phase(sched, tree, phases[k] if k < len(phases) else [], K, problem.speed)
        vehicles = [r for r in range(K) if r not in sched.holding.values()]
        clients = sorted(leaves[k])
        release = {v: sched.ready(v) for v in clients}
        routes = _route(sched, vehicles, clients, release, cap_m, budget)
        for r, seq in zip(vehicles, routes):
            for v in seq:
                sched.go(r, v, release[v], "visit")
    return sched, unserved


def plan_chain_vrp(problem: Problem, cache: FieldCache | None = None, budget: SolverBudget | None = None) -> Plan:
    """CHAIN-VRP (see the module docstring): any number of robots >= 1."""
    budget = budget or SolverBudget()
    pl = Planner(problem, cache)
    K, G = len(problem.robots), len(problem.goals)
    if K < 1:
        raise InfeasibleDeployment("chain-vrp needs at least one robot", unserved=tuple(range(G)))
    tree, unserved0 = relay_tree(problem, pl, max(2, int(math.ceil(CHAIN_SHARE * K))))
    # Inner nodes held per phase: a share of the team, at least the deepest chain, and one
    # robot always left to visit.
    deepest = max((len(tree.ancestors(v)) for v in range(1, G + 1) if v in tree.depth), default=0)
    cap = min(K - 1, max(int(math.floor(HOLD_SHARE * K)), deepest))
    phases, too_deep = _phases(tree, cap)
    sched, unserved = _schedule(problem, pl, tree, phases, too_deep, cap, unserved0, budget)
    for u in sorted(sched.holding):
        sched.robots[sched.holding[u]].relay_at = tree.nodes[u].copy()
    n = len(tree.nodes)
    tree_parent = [-1] + [tree.parent.get(v, -2) for v in range(1, n)]
    tree_depth = [0] + [tree.depth.get(v, -1) for v in range(1, n)]
    relays = np.asarray([tree.nodes[v] for v in range(G + 1, n) if v in sched.t_in], dtype=float).reshape(-1, 2)
    diag: dict[str, Any] = {
        "relay_positions": int(len(relays)),
        "inner_nodes": int(sum(1 for v in tree.children if v != 0)),
        "phases": int(len(phases)),
        "hold_cap": int(cap),
        "tree_depth_max": int(max(tree_depth)),
        "goal_depth": [int(d) for d in tree_depth[1 : G + 1]],
        "unserved_goals": [int(g) for g in unserved],
        "solver": {"name": "ortools-routing", "solution_limit": int(budget.solutions)},
    }
    return Plan("chain-vrp", sched.robots, relays, tree_parent, tree_depth, tuple(unserved), diag)
