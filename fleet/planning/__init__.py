"""The four planners of the paper: FMM, CA-FMM (Sect. 4), DP-FMM (Sect. 5.1), DPA-FMM (Sect. 5.2);
and ours, CHAIN-VRP (:mod:`fleet.planning.chains`)."""

from ..names import ALGORITHMS, PAPER_ALGORITHMS
from .baselines import plan_ca_fmm, plan_fmm
from .chains import plan_chain_vrp
from .common import FieldCache, Leg, Plan, Problem, RobotPlan
from .deploy import plan_dp_fmm, plan_dpa_fmm

__all__ = ["ALGORITHMS", "PAPER_ALGORITHMS", "plan_chain_vrp", "FieldCache", "Leg", "Plan", "Problem", "RobotPlan", "plan", "plan_fmm", "plan_ca_fmm", "plan_dp_fmm", "plan_dpa_fmm", "preload"]

_PLANNERS = {"fmm": plan_fmm, "ca-fmm": plan_ca_fmm, "dp-fmm": plan_dp_fmm, "dpa-fmm": plan_dpa_fmm, "chain-vrp": plan_chain_vrp}


def plan(problem: Problem, algorithm: str, cache: FieldCache | None = None) -> Plan:
    """Plan ``problem`` with one of :data:`ALGORITHMS`."""
    try:
        fn = _PLANNERS[algorithm]
    except KeyError:
        raise ValueError(f"unknown algorithm {algorithm!r} (known: {', '.join(ALGORITHMS)})") from None
    return fn(problem, cache)


def preload() -> None:
    """Import what the planners import on first use (scipy's assignment, image and graph
    modules: ~0.5 s on the project's machine, kept out of the modules' tops so that a
    robot agent and ``fleet --help`` do not pay it). A base station calls it while its
    robots join, so that its first plan does not wait for the imports."""
    import scipy.ndimage  # noqa: F401
    import scipy.optimize  # noqa: F401
    import scipy.sparse.csgraph  # noqa: F401
