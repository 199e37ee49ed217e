"""The team's side of a deployment plan while DP-FMM's / DPA-FMM's rounds run: where
each robot is and when it is free, which nodes are in place and which robots must stay
on theirs, and every leg planned so far (see :mod:`fleet.planning.deploy`)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from .clusters import REUSE_BOUND, longest_direct_trip
from .common import Leg, PeerLeg, Planner, Problem, RobotPlan, leg_coverage, peer_leg, point_tuples
from .links import LinkGraph

__all__ = ["TeamSchedule"]

_FRESH_TIE = 1e-3  # [m] DPA: ties go to robots already in use
_OVER_BOUND = 1e9  # [m] cost of a task past REUSE_BOUND (taken only when nothing else can)


class TeamSchedule:
    """The robots' plans as they are built, node by node of ``graph``.

    ``t_in[v]``: time [s] node v is in place (its robot arrived); ``occupant[v]``: the
    robot standing on node v; ``held``: occupied nodes whose robot must stay;
    ``parent_of[v]``: v's tree parent when it was reached; ``free_at[r]``: when robot
    r is free (None: standing as a relay). ``mode`` "dp": DP-FMM's rules (a robot's
    primary goal first, waiting counts in the allocation), "dpa": DPA-FMM's.
    ``round_hold``: the nodes of the current round that others hang from (a robot whose
    task ends on one stays there).
    """

    def __init__(self, problem: Problem, planner: Planner, graph: LinkGraph, mode: str):
        self.p = problem
        self.pl = planner
        self.graph = graph
        self.mode = mode
        self.G = len(problem.goals)
        N = len(problem.robots)
        self.t_in: dict[int, float] = {0: 0.0}
        self.occupant: dict[int, int] = {}  # node -> robot standing on it
        self.held: set[int] = set()  # occupied nodes whose robot must stay
        self.visited: set[int] = set()  # goal nodes done
        self.unserved: set[int] = set()
        self.parent_of: dict[int, int] = {}  # node -> tree parent when it was reached
        self.robots = [RobotPlan(start=problem.robots[r].copy()) for r in range(N)]
        self.pos = [problem.robots[r].copy() for r in range(N)]
        self.free_at: list[float | None] = [0.0] * N  # None: standing as a relay
        self.node_of: list[int | None] = [None] * N
        self.route = [0.0] * N  # straight-line length of the route so far [m]
        self.primary: dict[int, int] = {}  # DP: goal node -> its robot
        self.round_hold: set[int] = set()  # nodes of this round that others hang from
        self.before: list[PeerLeg] = []  # every leg planned so far, in planning order
        self.d_ref = longest_direct_trip(problem)

    def hops_to_base(self, v: int) -> int:
        """Hops from node v in place to the base station along its tree parents."""
        d, guard = 0, 0
        while v > 0 and v in self.parent_of and guard <= len(self.graph.nodes):
            v = self.parent_of[v]
            d += 1
            guard += 1
        return d

    def todo(self) -> list[int]:
        return [v for v in range(1, self.G + 1) if v not in self.visited and v not in self.unserved]

    # -- legs -------------------------------------------------------------------
    def relays_of(self, v: int, parent: dict[int, int]) -> tuple[int, ...]:
        """The robots on node v's chain of links to the base station (its relays r_l of
        Alg. 2 l.8, CA-FMM(x_j, x_j+1, tau_rl)): whose trajectories, with the base
        station and every node a robot stands on, cover a leg to v (the rule of
        :func:`~fleet.planning.common.leg_coverage`)."""
        chain: list[int] = []
        u, guard = parent.get(v, self.parent_of.get(v, 0)), 0
        while u > 0 and guard <= len(self.graph.nodes):
            r = self.occupant.get(u)
            if r is not None and r not in chain:
                chain.append(r)
            u = parent.get(u, self.parent_of.get(u, 0))
            guard += 1
        return tuple(sorted(chain))

    def run_task(self, r: int, seq: list[int], parent: dict[int, int]) -> None:
        """Robot r visits the nodes ``seq`` in order, each no earlier than its parent is
        in place, and stays on the last one."""
        t = self.free_at[r]
        assert t is not None
        pos = self.pos[r]
        speed = self.p.speed
        held = self.node_of[r]
        if held is not None:
            self.occupant.pop(held, None)
            self.node_of[r] = None
        for v in seq:
            target = self.graph.nodes[v]
            relays = self.relays_of(v, parent)
            src, stand = leg_coverage(self.p.base, self.before, r, relays)
            sources = point_tuples(src)
            standing = point_tuples(stand)
            path = self.pl.leg_path(pos, target, "ca-fmm", sources, standing)
            travel = float(np.hypot(*np.diff(path, axis=0).T).sum()) / speed
            up = parent[v]
            depart = max(t, self.t_in[up] - travel)
            kind = "visit" if self.graph.is_goal(v) else "relay"
            k = len(self.before)
            self.robots[r].legs.append(Leg(path, depart, kind, v - 1 if kind == "visit" else None, "ca-fmm", sources, standing, k, relays))
            self.before.append(peer_leg(self.pl, r, k, path))
            self.route[r] += float(np.hypot(*(target - pos)))
            t = depart + travel
            self.t_in[v] = t
            self.parent_of[v] = up
            if up != 0:
                self.held.add(up)
            if kind == "visit":
                self.visited.add(v)
            pos = target
        last = seq[-1]
        if last in self.round_hold:
            self.held.add(last)
        self.pos[r] = pos.copy()
        self.node_of[r] = last
        self.occupant[last] = r
        self.free_at[r] = t
        self.refresh()

    def refresh(self) -> None:
        """Robots on held nodes stand as relays; the others are free."""
        for v, r in self.occupant.items():
            if v in self.held:
                self.free_at[r] = None
                self.robots[r].relay_at = self.graph.nodes[v].copy()
            else:
                self.robots[r].relay_at = None

    def release(self) -> bool:
        """Out of robots: take back relays whose dependants are all in place (the nodes
        below them lose their link once they leave, so only now)."""
        done = False
        kids: dict[int, list[int]] = {}
        for v, u in self.parent_of.items():
            kids.setdefault(u, []).append(v)
        todo = self.todo()
        for v in sorted(self.held):
            r = self.occupant.get(v)
            if r is None or not self.graph.is_goal(v) and not kids.get(v):
                continue
            sub, stack = [], list(kids.get(v, []))
            while stack:
                u = stack.pop()
                sub.append(u)
                stack.extend(kids.get(u, []))
            if todo and self.graph.A[np.ix_([v, *sub], todo)].any():
                continue  # goals still to visit may hang from it or from below it
            if all(u in self.t_in for u in sub):
                self.held.discard(v)
                self.free_at[r] = max([self.t_in[v]] + [self.t_in[u] for u in sub])
                self.robots[r].relay_at = None
                done = True
        return done

    def _waiting(self) -> set[int]:
        """DP-FMM: robots whose primary goal is still to visit."""
        return {r for g, r in self.primary.items() if g not in self.visited}

    def pool(self) -> list[int]:
        """Robots free for a task now."""
        out = []
        for r in range(len(self.robots)):
            if self.free_at[r] is None:
                continue
            if self.mode == "dp" and r in self._waiting():
                continue  # DP-FMM: its primary goal comes first
            out.append(r)
        return out

    def pool_or_release(self) -> list[int]:
        """Robots free for a task now; when none, those that :meth:`release` frees."""
        return self.pool() or (self.pool() if self.release() else [])

    def task_costs(self, pool: list[int], tasks: list[list[int]], parent: dict[int, int]) -> np.ndarray:
        firsts = self.graph.nodes_of([s[0] for s in tasks])
        C = self.pl.cost(np.asarray([self.pos[r] for r in pool]), firsts)
        lengths = [float(np.hypot(*np.diff(self.graph.nodes_of(s), axis=0).T).sum()) if len(s) > 1 else 0.0 for s in tasks]
        for a, r in enumerate(pool):
            used = bool(self.robots[r].legs)
            for b, s in enumerate(tasks):
                if self.mode == "dp":
                    # DP-FMM minimises time: waiting counts, as distance.
                    ready = self.t_in.get(parent[s[0]], 0.0)
                    free = self.free_at[r]
                    assert free is not None  # the pool holds free robots only
                    C[a, b] += self.p.speed * max(0.0, free - ready)
                if not used:
                    C[a, b] += _FRESH_TIE
                elif self.route[r] + float(np.hypot(*(firsts[b] - self.pos[r]))) + lengths[b] > REUSE_BOUND * self.d_ref:
                    C[a, b] += _OVER_BOUND
        return C

    def give_up(self, vs: Iterable[int]) -> None:
        for v in vs:
            if self.graph.is_goal(v):
                self.unserved.add(v)
