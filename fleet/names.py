"""The names every layer shares, in one place: planner names, metric names, robot ids,
mission names.

No imports beyond the standard library, so the message adapter, the planners, the
reports and the tools can all use it.
"""

from __future__ import annotations

import re
from typing import Any

__all__ = ["ALGORITHMS", "PAPER_ALGORITHMS", "FEW_ROBOTS", "METRICS", "robot_id", "robot_index", "mission_robot", "mission_name", "RECOVER_MODES"]

PAPER_ALGORITHMS = ("fmm", "ca-fmm", "dp-fmm", "dpa-fmm")
"""The paper's four planners, in the paper's order."""

ALGORITHMS = (*PAPER_ALGORITHMS, "chain-vrp")
"""Every planner: the paper's four, then ours (fleet.planning.chains)."""

FEW_ROBOTS = ("dpa-fmm", "chain-vrp")
"""The planners that plan with fewer robots than goals (the others need one per goal)."""

METRICS = ("d_max", "d_tot", "T", "C_mean", "C_min", "O_mean", "R", "goal_link")
"""A mission's metrics (docs/metrics.md), in the order of the paper's tables."""

RECOVER_MODES = ("back", "hold")
"""What a robot does when it loses its link (``--recover``)."""

_ROBOT_ID = re.compile(r"r(0|[1-9][0-9]{0,5})")


def robot_id(index: int) -> str:
    """The id of the robot at ``index`` of the scenario's robots: 12 -> 'r12'."""
    return f"r{int(index)}"


def robot_index(robot: Any) -> int:
    """Index of a mission robot id: 'r12' -> 12; anything else (also 'r012') ValueError."""
    if not isinstance(robot, str) or _ROBOT_ID.fullmatch(robot) is None:
        text = repr(robot).replace("\n", "\\n").replace("\r", "\\r")
        text = text if len(text) <= 80 else text[:77] + "..."
        raise ValueError(f"robot id must look like r0, r1, ...: got {text}")
    return int(robot[1:])


def mission_robot(name: Any, n: int | None = None) -> int | None:
    """The index of ``name`` when it is a robot id (and below ``n`` when given), else None."""
    try:
        i = robot_index(name)
    except ValueError:
        return None
    return i if n is None or i < n else None


_NOT_IN_NAME = re.compile(r"[^A-Za-z0-9_-]+")
_NAME_MAX = 64  # the key space's limit on a mission name (fleet.messages.check_name)


def mission_name(scenario: str, suffix: str = "") -> str:
    """A mission name (1 to 64 of ``[A-Za-z0-9_-]``, what the key space allows) made from
    a scenario name, which may hold other characters ('.', non-ASCII letters): each run
    of them becomes '-', and the name is cut so that ``-suffix`` fits after it.
    ``mission_name("office.a", "18541")`` -> ``'office-a-18541'``; a scenario name that
    is already a mission name stays as it is."""
    tail = f"-{suffix}" if suffix else ""
    if _NOT_IN_NAME.search(tail[1:]) or len(tail) >= _NAME_MAX:
        raise ValueError(f"mission name suffix must be 1 to {_NAME_MAX - 2} of [A-Za-z0-9_-]: got {suffix!r}")
    base = _NOT_IN_NAME.sub("-", scenario) or "scenario"
    return base[: _NAME_MAX - len(tail)] + tail
