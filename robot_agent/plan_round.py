"""One plan round of a robot agent: its plan's legs as planned so far, and the round's
revision pass.

A peer's leg of the current plan that changes (or one that comes after this robot
planned without it) starts ONE revision pass per plan round, in priority order, in every
robot: each leg after it is published once more, after the pass's paths of every leg
between (replanned when its coverage changed, else as it was: the robots after it know
it is settled). Legs before the pass's start are final, so replans cannot cascade: at
most one more path per leg per plan round.
"""

from __future__ import annotations

import numpy as np

from fleet.messages import Leg as PlanLeg
from fleet.messages import PlanMsg
from fleet.planning.common import Leg, Planner, point_tuples

__all__ = ["PlanRound", "RevisionPass"]


class RevisionPass:
    """State: ``start``, the priority it starts after (the changed leg's); ``heard``, the
    priorities of the peers' legs of the pass that are in; ``done``, the indices of this
    robot's legs it published."""

    def __init__(self, start: int, heard: set) -> None:
        self.start = start
        self.heard = heard
        self.done: set = set()

    def left(self, legs: tuple[PlanLeg, ...]) -> list[int]:
        """Indices of this robot's ``legs`` the pass has still to publish."""
        return [k for k, leg in enumerate(legs) if leg.priority > self.start and k not in self.done]

    def lacks(self, leg: PlanLeg, mine: set) -> list[int]:
        """Priorities of the peers' legs of the pass that ``leg`` waits for (``mine``: this robot's)."""
        return [q for q in range(self.start + 1, leg.priority) if q not in mine and q not in self.heard]


class PlanRound:
    """State: ``plan``, ``t0`` [s] and ``start`` (2,) [m]; ``legs``, k -> the path (K, 2)
    [m] of leg k planned so far; ``used``, k -> the coverage it was planned with (CA-FMM:
    sources and standing robots as point tuples; () for FMM); ``lacked``, k -> the
    priorities of the peers' legs it was planned without; ``revised``, the legs
    replanned; ``repeats``, the priorities of the peers' legs heard again unchanged;
    ``revision``, its revision pass (None until one begins)."""

    def __init__(self, plan: PlanMsg, t0: float) -> None:
        self.plan, self.t0 = plan, t0
        self.start = np.asarray(plan.start, float)
        self.legs: dict = {}
        self.used: dict = {}
        self.revised: set = set()
        self.lacked: dict = {}
        self.repeats: set = set()
        self.revision: RevisionPass | None = None

    def wants(self, priority: int) -> bool:
        """Whether a CA-FMM leg of its own that is left to plan comes after ``priority``
        (and so needs the coverage of that leg)."""
        return any(leg.planner == "ca-fmm" and leg.priority > priority for k, leg in enumerate(self.plan.legs) if k not in self.legs)

    @property
    def planning(self) -> bool:
        """Legs of the plan are not planned yet."""
        return len(self.legs) < len(self.plan.legs)

    def priorities(self) -> set:
        """This robot's legs' priorities."""
        return {l.priority for l in self.plan.legs}

    def start_pass(self, p: int) -> None:
        self.revision = RevisionPass(p, {q for q in self.repeats if q > p})

    def pass_left(self) -> list[int]:
        return [] if self.revision is None else self.revision.left(self.plan.legs)

    def begins(self, speed: float) -> list[float]:
        """When each leg begins [s], with the paths it has now (``speed`` [m/s])."""
        t, out = self.t0, []
        for k, leg in enumerate(self.plan.legs):
            begin = max(float(leg.depart), t)
            out.append(begin)
            t = begin + float(np.hypot(*np.diff(self.legs[k], axis=0).T).sum()) / speed
        return out

    def leg_path(self, planner: Planner, k: int, coverage: tuple | None) -> tuple[np.ndarray, tuple]:
        """Leg ``k``'s path and the coverage it used (``coverage``: (sources, standing), for CA-FMM)."""
        legs = self.plan.legs
        leg = legs[k]
        pos = self.start if k == 0 else np.asarray(legs[k - 1].target, float)
        target = np.asarray(leg.target, float)
        if leg.planner != "ca-fmm":
            return planner.leg_path(pos, target, leg.planner), ()
        sources, standing = coverage
        path = planner.leg_path(pos, target, "ca-fmm", sources, standing)
        return path, (point_tuples(sources), point_tuples(standing))

    def replan(self, planner: Planner, k: int, coverage: tuple) -> bool:
        """CA-FMM leg ``k`` planned again if its ``coverage`` changed (solved only then);
        True when its path changed."""
        used = (point_tuples(coverage[0]), point_tuples(coverage[1]))
        if used == self.used[k]:
            return False
        self.used[k] = used
        path, _ = self.leg_path(planner, k, coverage)
        if np.array_equal(path, self.legs[k]):
            return False
        self.legs[k] = path
        self.revised.add(k)
        return True

    def trajectory_legs(self) -> list[Leg]:
        """The legs as the trajectory drives them."""
        return [Leg(self.legs[k], float(l.depart), l.kind, l.goal, l.planner) for k, l in enumerate(self.plan.legs)]
