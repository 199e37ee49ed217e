"""The paper's baselines (Sect. 6): FMM and CA-FMM, one robot per goal, robots
allocated to goals by the Hungarian method on the cost of eq. 4.
"""

from __future__ import annotations

import numpy as np

from ..errors import InfeasibleDeployment
from .common import FieldCache, Leg, Plan, Planner, Problem, RobotPlan, eq4_cost, hungarian, link_matrix

__all__ = ["plan_fmm", "plan_ca_fmm"]


def _allocate(problem: Problem, algorithm: str, pl: Planner) -> list[tuple[int, int]]:
    n_goals, n_robots = len(problem.goals), len(problem.robots)
    if n_robots < n_goals:
        raise InfeasibleDeployment(
            f"{algorithm} needs one robot per goal: {n_robots} robots for {n_goals} goals (use dpa-fmm)",
            unserved=tuple(range(n_goals)),
        )
    return hungarian(pl.cost(problem.robots, problem.goals))


def _pts(points) -> tuple:
    return tuple((float(p[0]), float(p[1])) for p in points)


def plan_fmm(problem: Problem, cache: FieldCache | None = None) -> Plan:
    """Shortest paths, no communication awareness, all robots leave at t = 0."""
    pl = Planner(problem, cache)
    robots = [RobotPlan(start=r.copy()) for r in problem.robots]
    for ri, gi in _allocate(problem, "fmm", pl):
        path = pl.fmm_path(problem.robots[ri], problem.goals[gi])
        robots[ri].legs.append(Leg(path, 0.0, "visit", gi, planner="fmm"))
    return Plan("fmm", robots)


def plan_ca_fmm(problem: Problem, cache: FieldCache | None = None) -> Plan:
    """CA-FMM for every robot, without a deployment planner.

    Robots are planned in order of their goal's cost from the base station; each uses
    the coverage of the base station and of the goals of robots planned before it that
    are connected to the base station through each other ("independent relays
    accomplishing their own task", Sect. 6), and treats those robots as obstacles.
    """
    pl = Planner(problem, cache)
    robots = [RobotPlan(start=r.copy()) for r in problem.robots]
    alloc = _allocate(problem, "ca-fmm", pl)
    c_base = eq4_cost(problem.grid, problem.base[None, :], problem.goals)[0]
    alloc.sort(key=lambda rg: (c_base[rg[1]], rg[1]))
    goals = problem.goals
    A = link_matrix(problem.grid, problem.signal, np.vstack([problem.base[None, :], goals]))
    placed: list[int] = []
    for ri, gi in alloc:
        # Goals planned so far that reach the base station through each other.
        conn = {0}
        frontier = [0]
        nodes = [0] + [g + 1 for g in placed]
        while frontier:
            u = frontier.pop()
            for v in nodes:
                if v not in conn and A[u, v]:
                    conn.add(v)
                    frontier.append(v)
        sources = [problem.base] + [goals[v - 1] for v in sorted(conn) if v]
        standing = [goals[g] for g in placed]
        path = pl.ca_path(problem.robots[ri], goals[gi], sources, standing)
        robots[ri].legs.append(Leg(path, 0.0, "visit", gi, "ca-fmm", _pts(sources), _pts(standing)))
        placed.append(gi)
    return Plan("ca-fmm", robots)
