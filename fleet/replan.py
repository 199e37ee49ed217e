"""Replanning with the robots that are left (paper Sect. 5.2 end; Sect. 7, recovering a
member of the team).

FMM, CA-FMM and DP-FMM give each goal a robot of its own: after a loss that leaves
fewer robots than goals they cannot plan at all, and a DP-FMM relay tree may need more
robots than remain. A mission must not end for that: :func:`replan` then plans the
goals with DPA-FMM's clustering and visit order (each robot visits several goals of a
depth level in turn), which serves every goal the relay chain can still reach. Only the
goals DPA-FMM itself reports unserved are truly out of reach of the robots left.

Pure: a :class:`fleet.planning.Problem` in, a :class:`Replan` out.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import InfeasibleDeployment
from .names import FEW_ROBOTS
from .planning import FieldCache, Plan, Problem, plan

__all__ = ["Replan", "replan", "FALLBACK", "FALLBACK_METHOD"]

FALLBACK = "dpa-fmm"
FALLBACK_METHOD = "dpa-fmm clustering"
"""The ``method`` a replan event names when the mission's planner gave way to DPA-FMM."""


@dataclass(frozen=True)
class Replan:
    """A plan and the method that made it: the mission's algorithm, or
    :data:`FALLBACK_METHOD` (``why`` says what the mission's algorithm could not do)."""

    plan: Plan
    method: str
    why: str = ""


def replan(problem: Problem, algorithm: str, cache: FieldCache | None = None) -> Replan:
    """Plan ``problem`` with ``algorithm``, or with DPA-FMM's clustering when the
    algorithm needs one robot per goal and fewer remain, or when its plan leaves goals
    unserved that DPA-FMM serves.

    Raises what :func:`fleet.planning.plan` raises for DPA-FMM (a map on which no plan
    exists); never :class:`InfeasibleDeployment` for too few robots.
    """
    n_robots, n_goals = len(problem.robots), len(problem.goals)
    if algorithm == FALLBACK:
        return Replan(plan(problem, algorithm, cache), algorithm)
    if n_robots < n_goals and algorithm not in FEW_ROBOTS:
        why = f"{algorithm} needs one robot per goal: {n_robots} robots for {n_goals} goals"
        return Replan(plan(problem, FALLBACK, cache), FALLBACK_METHOD, why)
    try:
        p = plan(problem, algorithm, cache)
    except InfeasibleDeployment as e:
        return Replan(plan(problem, FALLBACK, cache), FALLBACK_METHOD, f"{algorithm}: {e}")
    if not p.unserved:
        return Replan(p, algorithm)
    q = plan(problem, FALLBACK, cache)
    if len(q.unserved) < len(p.unserved):
        why = f"{algorithm} leaves {len(p.unserved)} goals unserved with {n_robots} robots"
        return Replan(q, FALLBACK_METHOD, why)
    return Replan(p, algorithm)
