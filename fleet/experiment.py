"""The paper's Table 3 sweep: random offices x goal counts x the four planners.

``run_case`` is one scenario with every algorithm (pure; a worker process runs it);
``aggregate`` averages the rows the way Table 3 does: T, C and O are normalised per
scenario to the largest value among the algorithms (Sect. 6, "normalized to the maximum
value of all the algorithms"); the rows keep the raw values too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from .errors import FleetError
from .generate import random_office
from .mission import field_cache, run_mission
from .names import METRICS
from .planning import ALGORITHMS, PAPER_ALGORITHMS

__all__ = ["Case", "case_seed", "run_case", "aggregate", "ROW_FIELDS", "NORMALISED", "BOUND", "BOUND_METRICS"]

BOUND = "lower-bound"  # the row of fleet.planning.bounds.lower_bound (routing without connectivity)
BOUND_METRICS = ("d_max", "d_tot", "T")

NORMALISED = ("T", "C_mean", "C_min", "O_mean")  # normalised per scenario, as the paper does
ROW_FIELDS = ("goals", "run", "seed", "layout", "robots", "algorithm", *METRICS, *(f"{k}_norm" for k in NORMALISED), "error")


@dataclass(frozen=True)
class Case:
    goals: int
    run: int
    seed: int
    layout: str = "office"
    robots: int | None = None  # team size (None: one robot per goal)


def case_seed(base_seed: int, goals: int, run: int) -> int:
    """Scenario seed of run ``run`` with ``goals`` goals: distinct, stable, documented."""
    return base_seed * 1_000_003 + goals * 10_007 + run


def run_case(case: Case, algorithms: Sequence[str] = ALGORITHMS) -> list[dict[str, Any]]:
    scn = random_office(case.goals, case.seed, layout=case.layout, n_robots=case.robots)
    cache = field_cache(scn)
    rows: list[dict[str, Any]] = []
    for alg in algorithms:
        row = {"goals": case.goals, "run": case.run, "seed": case.seed, "layout": case.layout, "robots": len(scn.robots), "algorithm": alg, "error": ""}
        try:
            row.update(run_mission(scn, alg, cache).metrics.as_dict())
        except FleetError as e:
            row["error"] = str(e)
        rows.append(row)
    # Normalised to the largest of the paper's four planners, as the paper's Table 3 is, so
    # adding a planner of ours does not move their figures; chain-vrp is scaled by the same top.
    paper = [r for r in rows if r["algorithm"] in PAPER_ALGORITHMS] or rows
    for k in NORMALISED:
        top = max([r[k] for r in paper if k in r] + [0.0])
        for r in rows:
            if k in r:
                r[f"{k}_norm"] = round(r[k] / top, 4) if top > 0 else 1.0
    # The relaxation's bound, after the normalisation (it is no planner).
    from .mission import problem_of
    from .planning.bounds import lower_bound

    b = lower_bound(problem_of(scn, cache.grid), cache)
    rows.append({"goals": case.goals, "run": case.run, "seed": case.seed, "layout": case.layout, "robots": len(scn.robots), "algorithm": BOUND, "error": "", **b.as_dict()})
    return rows


def aggregate(rows: list[dict[str, Any]]) -> list[tuple[int, str, dict[str, Any], int]]:
    """Mean metrics per (goals, algorithm): [(goals, algorithm, means, n_ok)]; the
    lower bound (algorithm :data:`BOUND`, its :data:`BOUND_METRICS` only) last."""
    out = []
    keys = (*METRICS, *(f"{k}_norm" for k in NORMALISED))
    for n in sorted({r["goals"] for r in rows}):
        for alg in (*ALGORITHMS, BOUND):
            sel = [r for r in rows if r["goals"] == n and r["algorithm"] == alg and not r.get("error")]
            if not sel:
                continue
            means = {k: sum(r[k] for r in sel) / len(sel) for k in (BOUND_METRICS if alg == BOUND else keys)}
            out.append((n, alg, means, len(sel)))
    return out
