"""The paper's baselines (Sect. 6): FMM and CA-FMM, one robot per goal, robots
allocated to goals by the Hungarian method on the cost of eq. 4.
"""

from __future__ import annotations

from ..errors import InfeasibleDeployment
from .common import FieldCache, Leg, PeerLeg, Plan, Planner, Problem, RobotPlan, eq4_cost, hungarian, leg_coverage, peer_leg, point_tuples

__all__ = ["plan_fmm", "plan_ca_fmm"]


def _allocate(problem: Problem, algorithm: str, pl: Planner) -> list[tuple[int, int]]:
    n_goals, n_robots = len(problem.goals), len(problem.robots)
    if n_robots < n_goals:
        raise InfeasibleDeployment(
            f"{algorithm} needs one robot per goal: {n_robots} robots for {n_goals} goals (use dpa-fmm)",
            unserved=tuple(range(n_goals)),
        )
    return hungarian(pl.cost(problem.robots, problem.goals))


def plan_fmm(problem: Problem, cache: FieldCache | None = None) -> Plan:
    """Shortest paths, no communication awareness, all robots leave at t = 0."""
    pl = Planner(problem, cache)
    robots = [RobotPlan(start=r.copy()) for r in problem.robots]
    for k, (ri, gi) in enumerate(_allocate(problem, "fmm", pl)):
        path = pl.fmm_path(problem.robots[ri], problem.goals[gi])
        robots[ri].legs.append(Leg(path, 0.0, "visit", gi, planner="fmm", priority=k))
    return Plan("fmm", robots)


def plan_ca_fmm(problem: Problem, cache: FieldCache | None = None) -> Plan:
    """CA-FMM for every robot (Alg. 1), without a deployment planner.

    Robots are planned in order of their goal's cost from the base station; each uses
    the coverage of the base station and of the trajectories of every robot planned
    before it (Alg. 1's tau_l, swept along the path: the rule of
    :func:`~fleet.planning.common.leg_coverage`, which the robot agents apply to the
    paths their peers publish), connected or not: "independent
    relays accomplishing their own task" (Sect. 6), which is what can lead a robot out
    of coverage. Robots planned before it stand at their goals as obstacles.
    """
    pl = Planner(problem, cache)
    robots = [RobotPlan(start=r.copy()) for r in problem.robots]
    alloc = _allocate(problem, "ca-fmm", pl)
    c_base = eq4_cost(problem.grid, problem.base[None, :], problem.goals)[0]
    alloc.sort(key=lambda rg: (c_base[rg[1]], rg[1]))
    before: list[PeerLeg] = []
    for k, (ri, gi) in enumerate(alloc):
        sources, standing = leg_coverage(problem.base, before, ri)
        path = pl.ca_path(problem.robots[ri], problem.goals[gi], sources, standing)
        robots[ri].legs.append(Leg(path, 0.0, "visit", gi, "ca-fmm", point_tuples(sources), point_tuples(standing), k))
        before.append(peer_leg(pl, ri, k, path))
    return Plan("ca-fmm", robots)
