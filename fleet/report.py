"""Plan/result JSON (contract v1, docs/contracts.md) and the paper-style metrics tables.

Pure formatting: results in, plain dicts and strings out.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any, SupportsFloat

import numpy as np

from .mission import MissionResult
from .names import METRICS, PAPER_ALGORITHMS

__all__ = ["RESULT_VERSION", "result_to_dict", "results_document", "dumps", "metrics_table", "METRIC_COLUMNS", "paper_trends"]

RESULT_VERSION = 1
METRIC_COLUMNS = METRICS


def _r(x: SupportsFloat, nd: int = 4) -> float:
    return round(float(x), nd)


def result_to_dict(res: MissionResult, seed: int = 0) -> dict[str, Any]:
    """One algorithm's result as the v1 plan/result object."""
    last_plan = res.parts[-1].plan
    robots = []
    for i, rows in enumerate(res.rows):
        rp = last_plan.robots[i] if i < len(last_plan.robots) else None
        pr = res.metrics.per_robot[i]
        robots.append(
            {
                "id": f"r{i}",
                "start": [_r(rows[0, 1]), _r(rows[0, 2])],
                "trajectory": [[_r(t), _r(x), _r(y)] for t, x, y in rows],
                "visits": [{"goal": v.goal, "time": _r(v.time)} for v in res.visits if v.robot == i],
                "relay_at": None if rp is None or rp.relay_at is None else [_r(rp.relay_at[0]), _r(rp.relay_at[1])],
                "d": _r(pr["d"]),
                "C": _r(pr["C"]),
                "O": _r(pr["O"]),
            }
        )
    parts = []
    for p in res.parts:
        parts.append(
            {
                "start": _r(p.start),
                "goals": list(p.goals),
                "walls_added": p.walls_added,
                "cut_off_goals": list(p.cut_off),
                "relays": [[_r(x), _r(y)] for x, y in np.asarray(p.plan.relays).reshape(-1, 2)],
                "diagnostics": p.plan.diagnostics,
            }
        )
    return {
        "version": RESULT_VERSION,
        "scenario": res.scenario.name,
        "algorithm": res.algorithm,
        "seed": int(seed),
        "signal": res.scenario.signal.to_dict(),
        "speed": res.scenario.speed,
        "metrics": res.metrics.as_dict(),
        **_world_fields(res),
        "unserved_goals": res.unserved,
        "parts": parts,
        "robots": robots,
    }


def _world_fields(res: MissionResult) -> dict[str, Any]:
    """Optional v1 keys, only when the scenario's world radio differs from its prior:
    the world's model and the metrics under the planning prior (``metrics`` is judged
    under the world's)."""
    if res.metrics_prior is None:
        return {}
    return {"world_signal": res.scenario.world_signal.to_dict(), "metrics_prior": res.metrics_prior.as_dict()}


def results_document(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The document of ``--algorithm all``: ``{"version": 1, "results": [...]}``, also
    when only one planner gave a result (fewer robots than goals: DPA-FMM alone)."""
    return {"version": RESULT_VERSION, "results": results}


def dumps(doc: object) -> str:
    """Deterministic JSON text (sorted nothing, fixed separators, trailing newline)."""
    return json.dumps(doc, separators=(",", ":")) + "\n"


def _fmt(v: float | None, col: str) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if col == "R":
        return f"{v:.1f}" if isinstance(v, float) and not float(v).is_integer() else f"{int(v)}"
    if col in ("d_max", "d_tot", "T"):
        return f"{v:.2f}"
    return f"{v:.3f}"


def metrics_table(rows: Sequence[tuple[str, Mapping[str, Any] | None]], title: str | None = None, t_norm: bool = True) -> str:
    """Rows of (label, metrics dict) as a fixed-width table in the form of the paper's
    Table 1; with ``t_norm`` a T_norm column shows T over the largest T of the rows."""
    cols = list(METRIC_COLUMNS)
    if t_norm:
        cols.insert(3, "T_norm")
        tmax = max([m["T"] for _, m in rows if m and m.get("T") is not None] + [0.0])
    header = ["algorithm"] + cols
    table = []
    for label, m in rows:
        if m is None:
            table.append([label] + ["-"] * len(cols))
            continue
        line = [label]
        for c in cols:
            if c == "T_norm":
                line.append(f"{m['T'] / tmax:.3f}" if tmax > 0 else "-")
            else:
                line.append(_fmt(m.get(c), c))
        table.append(line)
    w = [max(len(str(r[k])) for r in [header] + table) for k in range(len(header))]
    out = []
    if title:
        out.append(title)
    out.append("  ".join(h.ljust(w[0]) if k == 0 else h.rjust(w[k]) for k, h in enumerate(header)))
    out.append("  ".join("-" * x for x in w))
    for r in table:
        out.append("  ".join(str(v).ljust(w[0]) if k == 0 else str(v).rjust(w[k]) for k, v in enumerate(r)))
    return "\n".join(out)


def paper_trends(metrics: Mapping[str, Mapping[str, Any]]) -> list[tuple[bool, str]]:
    """The trends of the paper's Sect. 6 (Tables 1 and 3) checked on one comparison.

    metrics: algorithm -> metrics dict (as in the plan JSON) for the four planners.
    Returns (holds, sentence) per trend, with the figures that decide it.
    """
    m = metrics
    need = PAPER_ALGORITHMS
    if any(a not in m or m[a] is None for a in need):
        return [(False, "the four planners are needed to compare trends (" + ", ".join(a for a in need if not m.get(a)) + " missing)")]
    fmm, ca, dp, dpa = (m[a] for a in need)
    others = (fmm, ca, dp)
    return [
        (all(dpa["d_tot"] < o["d_tot"] for o in others),
         f"DPA-FMM travels the least in total: d_tot {dpa['d_tot']:.1f} m against FMM {fmm['d_tot']:.1f}, CA-FMM {ca['d_tot']:.1f}, DP-FMM {dp['d_tot']:.1f}"),
        (all(dpa["R"] < o["R"] for o in others),
         f"DPA-FMM uses the fewest robots: R {dpa['R']} against {fmm['R']} / {ca['R']} / {dp['R']}"),
        (dpa["d_max"] > fmm["d_max"] and dpa["T"] >= max(o["T"] for o in others),
         f"DPA-FMM pays with d_max and T: d_max {dpa['d_max']:.1f} m against FMM {fmm['d_max']:.1f}, T {dpa['T']:.1f} s the longest"),
        (dp["C_mean"] >= max(fmm["C_mean"], ca["C_mean"]) and dp["C_min"] >= max(fmm["C_min"], ca["C_min"]) and dp["goal_link"] == 1.0,
         f"DP-FMM keeps the team connected: C_mean {dp['C_mean']:.3f}, C_min {dp['C_min']:.3f}, goal_link {dp['goal_link']:.2f} "
         f"against FMM {fmm['C_mean']:.3f} / {fmm['C_min']:.3f} / {fmm['goal_link']:.2f}"),
        (dp["d_tot"] > fmm["d_tot"] and dp["d_tot"] <= 1.3 * fmm["d_tot"],
         f"... for a little more distance than FMM: d_tot {dp['d_tot']:.1f} m, {dp['d_tot'] / fmm['d_tot']:.2f} x FMM's"),
        (fmm["d_max"] <= min(o["d_max"] for o in (ca, dp, dpa)),
         f"FMM has the shortest longest trip: d_max {fmm['d_max']:.1f} m against {ca['d_max']:.1f} / {dp['d_max']:.1f} / {dpa['d_max']:.1f}"),
    ]


def bound_lines(bound: Mapping[str, float], rows: Sequence[tuple[str, Mapping[str, Any] | None]]) -> list[str]:
    """The lower bound (routing without connectivity, :mod:`fleet.planning.bounds`) and
    each planner's gap to it: (value / bound - 1) for d_tot, d_max and T."""
    keys = ("d_tot", "d_max", "T")
    out = ["lower bound (routing without the connectivity requirement): " + ", ".join(f"{k} >= {bound[k]:.1f}" for k in keys)]
    for label, m in rows:
        if not m:
            continue
        gaps = ", ".join(f"{k} {100 * (m[k] / bound[k] - 1):+.0f} %" if bound[k] > 0 else f"{k} -" for k in keys)
        if m.get("goal_link", 1.0) < 1.0:
            gaps += f" (goal_link {m['goal_link']:.2f}: not every goal visited connected)"
        out.append(f"  gap of {label}: {gaps}")
    return out
