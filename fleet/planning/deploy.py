"""Deployment planning: DP-FMM (Sect. 2.2, 5.1) and DPA-FMM (Sect. 5.2, eq. 5, Alg. 2).

Our reading of the paper, step by step. Both planners run the same rounds:

1. Link graph over the base station, the goals and the relay positions placed so far
   (both directions >= gamma). A min-hop tree (BFS) is grown from the nodes that are in
   place (the base station and every node a robot stands on) through the goals not yet
   visited; among the nodes one hop nearer, parents are chosen so that as few goals as
   possible must keep a robot standing (greedy set cover; nodes already occupied first).
   A node's depth n(g) is its hop count. Nodes a robot has left cannot be parents.
2. Every goal the tree reaches is visited in this round (DP-FMM: by its own robot;
   DPA-FMM: by clusters, below). A robot arrives at a node no earlier than the node's
   tree parent is in place: it waits where it is ("robots wait where their relay is
   late"). A robot on a node that later nodes hang from stays there for the rest of
   the mission; the others are free once their task is done.
3. When no goal left is reachable, relay positions are placed (Alg. 2 l.11, "tree
   update for new relay positions"): among candidate points (a 2 m lattice of free
   points with clearance) linked to a node in place, greedily the one that links the
   most unreachable goals (counting goals it reaches through each other), ties broken
   by the hops it saves the goals it links and then by the distance of the nearest
   available robot; when none links any, a chain is extended: the linked candidate
   nearest (FMM distance) to an unreachable goal. The available robots are allocated
   to the relay positions with the Hungarian method on the cost of eq. 4 (plus the
   time a robot still has to wait, as distance). Then the next round.

DP-FMM: every robot is first allocated exactly one primary goal (Hungarian method on
eq. 4 from the start positions; with N robots for N goals, each visits one goal). Its
rounds go depth by depth: a round visits the goals one hop from the nodes in place, and
before each round the robots that have finished their primary goal may move to relay
positions (Sect. 2.2, Fig. 2(d), g1'): a candidate (position, robot) is scored by the
goals it newly links, then by the hops to the base station it saves the goals already
linked (the robot's own node stops being a link, and no goal may lose its link), then
by the robot's displacement; one relay at a time, the tree recomputed after each, while
one saves at least ``HOP_SAVING_MIN`` hops. Relay positions are served only by robots
that have finished their primary goal (or have none, when robots outnumber goals); only
when none is free a relay whose dependants are all in place is taken back. The paper's
condition d(tau_f) / d_cov <= N is computed and reported.

DPA-FMM: the goals a round reaches are clustered (eq. 5), together with the relay
positions that the goals still out of reach need (chosen as in step 3, linked to the
nodes in place or to the round's goals). Destinations are the nodes that must stay
occupied (those relay positions and goals other goals hang from); every other goal is a waypoint
and joins the destination i of least detour (c_lp + c_pi) - c_li anywhere in the subtree
of its link l (its tree parent), so waypoints lie on the way to a destination (Fig. 5).
Waypoints with no destination below their link are split into open tours from l: a
tour takes waypoints (nearest first) while its length stays within ``OPEN_DETOUR``
times the direct cost from l to its farthest member. Clusters are allocated with the
Hungarian method from where the robots are, and each cluster's visit order is then the
best from its robot's own position (exact up to ``EXACT_ORDER_LIMIT`` waypoints,
nearest neighbour + 2-opt above). A robot that has done a task takes another only
while its route (straight-line lengths) stays within ``REUSE_BOUND`` times the longest
straight-line trip from a start position to a goal; past that a fresh robot is used,
if one is left.

Paths are CA-FMM (eq. 3, Alg. 1) over the coverage of the base station, of the nodes
in place and of the trajectories of the robots that relay the target's link to the base
station (Alg. 2 l.8: "r_l is the relay of the goals of s_i"; see
:func:`~fleet.planning.common.leg_coverage`, the rule the robot agents share), with
the robots standing at nodes as obstacles. The baseline CA-FMM, without a deployment planner, uses every teammate's
trajectory instead. Hence at each goal's visit instant the chain of tree links to the base
station is in place, which is what ``goal_link`` measures.

The parts: the link graph, the min-hop tree and where relays go (``HOP_SAVING_MIN``,
the candidate lattice) are :mod:`fleet.planning.links`; the clustering and visit
order (``OPEN_DETOUR``, ``EXACT_ORDER_LIMIT``, ``REUSE_BOUND``) :mod:`fleet.planning.clusters`;
this module runs the rounds over them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import InfeasibleDeployment
from ..signal import los_range
from .clusters import Clustering
from .common import UNREACHABLE, FieldCache, Plan, Planner, Problem, hungarian
from .links import LinkGraph, RelaySites, min_hop_tree
from .team import TeamSchedule

__all__ = ["dp_condition", "plan_dp_fmm", "plan_dpa_fmm"]


# ----------------------------------------------------------------- the rounds


class _Deploy:
    """The rounds of one DP-FMM / DPA-FMM plan (see the module docstring): a thin
    coordinator over the link graph and relay sites (:mod:`.links`), the clustering
    (:mod:`.clusters`) and the team's schedule (:mod:`.team`)."""

    def __init__(self, problem: Problem, planner: Planner, mode: str):
        self.p = problem
        self.pl = planner
        self.mode = mode
        self.graph = LinkGraph(problem)
        self.sites = RelaySites(problem, planner, self.graph)
        self.clustering = Clustering(problem, planner, self.graph)
        self.team = TeamSchedule(problem, planner, self.graph, mode)
        self.hop_relays = 0  # DP: relays placed between depths (hop_relay)
        self.rounds = 0

    def tree(self) -> tuple[dict[int, int], dict[int, int]]:
        """Min-hop tree from the nodes in place through the goals still to visit:
        (parent, depth) of each goal it reaches."""
        return min_hop_tree(self.graph, self.team.occupant, self.team.held, self.team.todo())

    def run(self) -> None:
        """Rounds until every goal is visited or given up."""
        team, dp = self.team, self.mode == "dp"
        for rounds in range(1, 3 * self.graph.G + 200):
            self.rounds = rounds
            U = team.todo()
            if not U:
                break
            parent, depth = self.tree()
            if dp and self.hop_relay(depth):
                continue  # a relay moved in: the tree changes
            reached = [v for v in U if v in depth]
            if dp:
                reached = [v for v in reached if depth[v] == 1]  # depth by depth (hop_relay between)
            # A robot standing where this round's goals hang from stays there: it must not
            # take another task of the round and leave before they are visited.
            team.held |= {u for v, u in parent.items() if v in depth and u in team.occupant}
            team.refresh()
            if reached:
                if dp:
                    if not self.visit_dp(reached, parent, depth):
                        team.give_up(reached)  # no robot can come for them: nothing would change
                else:
                    self.visit_dpa(reached, parent, [v for v in U if v not in depth])
            elif not self.place_relays(U):
                team.give_up(U)
                break

    # -- a round's goals ---------------------------------------------------------
    def visit_dp(self, reached: list[int], parent: dict[int, int], depth: dict[int, int]) -> int:
        team = self.team
        team.round_hold = {parent[v] for v in reached}
        ran = 0
        # Goals whose robot went ahead as the first relay (see place_relays) come last,
        # when this round's robots are free: the nearest free robot takes each.
        for v in sorted(reached, key=lambda v: (v not in team.primary, depth[v], v)):
            if parent[v] not in team.t_in:
                continue  # it hangs from one of those: a later round
            r = team.primary.get(v)
            if r is None:
                pool = team.pool_or_release()
                if not pool:
                    continue  # a later round, when a robot is free
                C = team.task_costs(pool, [[v]], parent)
                r = pool[int(np.argmin(C[:, 0]))]
            team.run_task(r, [v], parent)
            ran += 1
        return ran

    def visit_dpa(self, reached: list[int], parent: dict[int, int], unreached: list[int]) -> None:
        """DPA-FMM's round: the relay positions that the goals still out of reach need
        are chosen first, linked to the nodes in place or to goals of this round, so
        that they are destinations of clusters like the goals that others hang from
        (Fig. 2(f): {g4, g3, g2, g2'}); then the round's nodes are clustered (eq. 5) and
        served wave by wave."""
        team = self.team
        relays: list[int] = []
        if unreached:
            S = sorted({0} | team.held | set(reached))
            for xy, up in self.sites.choose(S, unreached, list(team.pos), len(unreached), team.held):
                v = self.graph.add_node(xy)
                parent[v] = up if up >= 0 else relays[-up - 1]
                relays.append(v)
        tasks, team.round_hold = self.clustering.clusters(reached + relays, parent)
        pending = list(tasks)
        for _ in range(len(tasks) + len(team.robots) + 2):
            if not pending:
                return
            ready = [s for s in pending if all(parent[v] in team.t_in or _before(s, parent[v], v) for v in s)]
            if not ready:
                break
            pool = team.pool_or_release()
            if not pool:
                break
            C = team.task_costs(pool, ready, parent)
            done = []
            for a, b in hungarian(C):
                if C[a, b] >= UNREACHABLE:
                    continue
                r = pool[a]
                team.run_task(r, self.clustering.ordered(team.pos[r], ready[b], team.round_hold), parent)
                done.append(id(ready[b]))
            if not done:
                break
            pending = [s for s in pending if id(s) not in done]
        team.give_up([v for s in pending for v in s])

    # -- relays -------------------------------------------------------------------
    def hop_relay(self, depth: dict[int, int]) -> bool:
        """DP-FMM, between depths (Sect. 2.2, Fig. 2(d), g1'): a robot that has done its
        primary goal moves to a relay position that links goals out of reach, or that
        brings goals already linked fewer hops from the nodes in place (chosen by
        :meth:`~fleet.planning.links.RelaySites.between_depths`). One relay per call
        (the tree is then recomputed). False when no candidate links a new goal or
        saves HOP_SAVING_MIN hops."""
        team = self.team
        pool = team.pool()  # DP: robots that have done their primary goal (or have none)
        todo = team.todo()
        if not pool or not todo or not any(d >= 2 for d in depth.values()) and len(depth) == len(todo):
            return False
        placed = sorted({0} | set(team.occupant))
        hops = {u: team.hops_to_base(u) for u in placed}
        got = self.sites.between_depths(pool, todo, placed, hops, team.pos, team.node_of, team.held)
        if got is None:
            return False
        r, xy, up = got
        v = self.graph.add_node(xy)
        team.run_task(r, [v], {v: up})
        team.held.add(v)
        team.refresh()
        self.hop_relays += 1
        return True

    def _relay_pool(self) -> list[int]:
        """Robots that may go to relay positions now (DP-FMM: see place_relays)."""
        team = self.team
        pool = team.pool()
        if not pool and team.release():
            pool = team.pool()
        if not pool and self.mode == "dp":
            # No goal is reachable and no robot has visited one (the base station
            # links to no goal): the only exception to "primary goal first". The robot
            # of the goal nearest to the base station goes ahead as the first relay and
            # its goal passes to a robot freed later.
            waiting = sorted((g for g, r in team.primary.items() if not team.robots[r].legs), key=lambda g: (float(np.hypot(*(self.graph.nodes[g] - self.p.base))), g))
            if waiting:
                r = team.primary.pop(waiting[0])
                pool = [r]
        return pool

    def place_relays(self, U: list[int]) -> bool:
        """Relay positions for the goals ``U`` no node in place reaches, served by the
        robots free now; False when none could be placed."""
        team = self.team
        pool = self._relay_pool()
        if not pool:
            return False
        S = sorted({0} | {v for v in team.occupant if team.occupant[v] not in pool or v in team.held})
        chosen = self.sites.choose(S, U, [team.pos[r] for r in pool], len(pool), team.held)
        held_parents = {team.occupant.get(up) for _, up in chosen if up > 0}
        movers = [r for r in pool if r not in held_parents]
        if not chosen or not movers:
            return False
        chosen = chosen[: len(movers)]
        C = self.pl.cost(np.asarray([team.pos[r] for r in movers]), np.asarray([c[0] for c in chosen]))
        for a, r in enumerate(movers):
            free = team.free_at[r]
            assert free is not None  # movers are free robots
            C[a] += self.p.speed * free
        take = {b: movers[a] for a, b in hungarian(C) if C[a, b] < UNREACHABLE}
        ids: list[int] = []
        for b, (xy, up) in enumerate(chosen):
            if b not in take or (up < 0 and -up - 1 >= len(ids)):
                break
            v = self.graph.add_node(xy)
            ids.append(v)
            parent = {v: up if up >= 0 else ids[-up - 1]}
            team.run_task(take[b], [v], parent)
            team.held.add(v)
            team.refresh()
        return bool(ids)


def _before(seq: list[int], u: int, v: int) -> bool:
    """Node u comes before node v in the visit sequence ``seq``."""
    return u in seq and seq.index(u) < seq.index(v)


def _plan(problem: Problem, mode: str, cache: FieldCache | None = None) -> Plan:
    pl = Planner(problem, cache)
    G = len(problem.goals)
    algorithm = "dp-fmm" if mode == "dp" else "dpa-fmm"
    if mode == "dp" and len(problem.robots) < G:
        raise InfeasibleDeployment(
            f"dp-fmm needs one robot per goal: {len(problem.robots)} robots for {G} goals (use dpa-fmm)",
            unserved=tuple(range(G)),
        )
    dep = _Deploy(problem, pl, mode)
    team = dep.team
    if mode == "dp":
        for r, g in hungarian(pl.cost(problem.robots, problem.goals)):
            team.primary[g + 1] = r
    dep.run()
    unserved = tuple(sorted(v - 1 for v in team.unserved))
    n = len(dep.graph.nodes)
    tree_parent = [-1] + [team.parent_of.get(v, -2) for v in range(1, n)]
    tdepth = [0] * n
    for v in range(1, n):
        d, u, guard = 0, v, 0
        while u > 0 and u in team.parent_of and guard < n:
            u = team.parent_of[u]
            d += 1
            guard += 1
        tdepth[v] = d if v in team.parent_of else -1
    # Relay positions a robot reached (a DPA-FMM proposal no robot was left for is not one).
    relays = np.asarray([dep.graph.nodes[v] for v in range(G + 1, n) if v in team.t_in], dtype=float).reshape(-1, 2)
    diag = {
        "dp_condition": dp_condition(problem, pl),
        "relay_positions": int(len(relays)),
        "hop_relays": int(dep.hop_relays),
        "tree_depth_max": int(max(tdepth)),
        "goal_depth": [int(d) for d in tdepth[1 : G + 1]],
        "unserved_goals": list(unserved),
        "rounds": int(dep.rounds),
    }
    return Plan(algorithm, team.robots, relays, tree_parent, tdepth, unserved, diag)


def plan_dp_fmm(problem: Problem, cache: FieldCache | None = None) -> Plan:
    """DP-FMM: the deployment planner with CA-FMM paths, one primary goal per robot."""
    return _plan(problem, "dp", cache)


def plan_dpa_fmm(problem: Problem, cache: FieldCache | None = None) -> Plan:
    """DPA-FMM: DP-FMM plus eq. 5 clustering, so fewer robots serve the goals."""
    return _plan(problem, "dpa", cache)


def dp_condition(problem: Problem, planner: Planner) -> dict[str, Any]:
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
