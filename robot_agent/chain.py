"""A robot agent's part of the distributed CA-FMM (paper Alg. 1 and 2): its legs planned
in the plan's priority order, each after the paths of the peers' legs before it.

From its plan (tasks: targets, departure times, each leg's planning priority and relays)
it computes each leg's path itself, CA-FMM or FMM, and publishes it. A CA-FMM leg is
planned once the paths of every leg before it in the plan's priority order have come
from the peers (Alg. 1): the speed map is the coverage of the base station and of those
paths by :func:`fleet.planning.common.leg_coverage`, the offline planners' own rule; its
fields come from the peers that planned those legs where they sent them (a
``coverage`` message before each path, :mod:`fleet_robot_agent.coverage`), else it
solves them. The process bounds the wait; past it the leg is planned from the paths it has, and its log
says so (a ``log`` message: the mission's log and stderr). A peer's leg that comes after
it planned without it makes it replan its legs after it; a changed leg starts one
revision pass per plan round in every robot (:mod:`fleet_robot_agent.plan_round`).
"""

from __future__ import annotations

import collections
import time

import numpy as np

from fleet.messages import PathMsg, PlanMsg, Pose3D, Timestamp
from fleet.planning.common import Planner, leg_coverage, peer_leg

from . import coverage
from .motion import Motion
from .plan_round import PlanRound
from .world import AgentMap

__all__ = ["PeerPathChain"]


class PeerPathChain:
    """This robot's link of the chain: its plan round's legs after the peers' legs.

    State: ``seq``, its current plan (-1 before the first); ``round``, that plan's
    :class:`PlanRound` (None before the first plan); ``heard``, (seq, priority) ->
    PeerLeg, the peers' legs of the plans; ``planner``, the current plan's;
    ``revisions``, legs replanned because a peer's leg changed. ``notes`` and
    ``dropped`` are the agent's (its log lines, the peers' paths it refused)."""

    def __init__(self, robot: str, mission: str, amap: AgentMap, motion: Motion, notes: list, dropped: collections.Counter) -> None:
        self.robot, self.mission = robot, mission
        self.map, self.motion, self.notes, self.dropped = amap, motion, notes, dropped
        self.seq = -1
        self.round: PlanRound | None = None
        self.heard: dict = {}
        self.planner: Planner = amap.first_planner()
        self.revisions = 0
        self.inbox = coverage.CoverageInbox()  # the peers' coverage fields (robot_agent/coverage.py)

    def on_plan(self, plan: PlanMsg, t0: float) -> list[tuple[str, dict]]:
        """A new plan from ``t0`` [s]: its legs planned as far as the peers' paths allow."""
        self.seq = plan.seq
        self.round = PlanRound(plan, t0)
        self.motion.new_plan()
        self.planner = pl = self.map.planner()
        self.inbox.on_plan(pl)
        # (swept on this plan's map: the paths of this plan that came before it)
        self.heard = {key: peer_leg(pl, leg.robot, leg.priority, leg.path) for key, leg in self.heard.items() if key[0] >= self.seq}
        return self._advance()

    @property
    def waiting(self) -> bool:
        """Legs of the current plan are not planned yet (waiting for peers' paths), or its
        revision pass has legs left to publish."""
        if self.round is None:
            return False
        return self.round.planning or bool(self.round.pass_left())

    def missing(self) -> list[int]:
        """Priorities of the peers' legs the next leg to plan (or to publish in the
        revision pass) still waits for."""
        if not self.waiting:
            return []
        rd = self.round
        if rd.planning:
            return self._lacks(rd.plan.legs[len(rd.legs)])
        return rd.revision.lacks(rd.plan.legs[rd.pass_left()[0]], rd.priorities())

    def _lacks(self, leg) -> list[int]:
        if leg.planner != "ca-fmm":
            return []
        mine = self.round.priorities()
        return [q for q in range(leg.priority) if q not in mine and (self.seq, q) not in self.heard]

    def stop_waiting(self, waited: float) -> list[tuple[str, dict]]:
        """The wait for peers' paths is over (``waited`` [s], the process's bound): the
        legs left are planned (or published in the revision pass) with the paths it
        has, and the log says which it lacked."""
        if not self.waiting:
            return []
        lack = self.missing()
        rd = self.round
        if rd.planning:
            k = len(rd.legs)
            note = self._note(f"{self.robot}: plan {self.seq}: waited {waited:.1f} s for peers' paths; plans legs {k}.. "
                              f"without the legs of priorities {lack} (from the peers' paths it has)", 3)
            return [note] + self._advance(force=True)
        note = self._note(f"{self.robot}: plan {self.seq}: waited {waited:.1f} s in the revision pass from priority {rd.revision.start}; "
                          f"publishes legs {rd.pass_left()} without the legs of priorities {lack} (from the peers' paths it has)", 3)
        return [note] + self._pass_advance(force=True)

    def on_peer_path(self, m: PathMsg, path: np.ndarray) -> list[tuple[str, dict]]:
        """A peer's leg ``m`` (its ``path`` (K, 2) [m]), by its place in the plan's
        order; returns the paths it planned (or replanned) because of it."""
        key = (int(m.seq), int(m.priority))
        prev = self.heard.get(key)
        if prev is not None and prev.robot != m.robot:
            self.dropped["priority"] += 1
            raise ValueError(f"{m.robot}: path with priority {key[1]}, which is {prev.robot}'s in plan {key[0]}")
        if prev is not None and np.array_equal(prev.path, path):
            return self._confirmed(key)  # a repeat: the leg is settled in a revision pass
        self.heard[key] = peer_leg(self.planner, m.robot, key[1], path)
        if key[0] != self.seq or self.round is None:
            return []
        rd = self.round
        changed = prev is not None
        late = prev is None and any(key[1] in rd.lacked.get(k, ()) for k in rd.legs)
        if rd.revision is not None and key[1] > rd.revision.start and not changed:
            # (the leg's first path, planned by a robot that was still planning when the
            # change came: it is settled for the pass)
            rd.revision.heard.add(key[1])
        if rd.planning and not (changed and any(rd.plan.legs[k].priority > key[1] for k in rd.legs)):
            return self._advance()
        if changed or late or rd.revision is not None:
            out = self._peer_changed(key[1], late and not changed)
            return out + (self._advance() if rd.planning else [])
        return []

    def _confirmed(self, key: tuple) -> list[tuple[str, dict]]:
        rd = self.round
        if key[0] != self.seq or rd is None:
            return []
        rd.repeats.add(key[1])
        ps = rd.revision
        if ps is not None and key[1] > ps.start:
            ps.heard.add(key[1])
            return self._pass_advance()
        return []

    def _advance(self, force: bool = False) -> list[tuple[str, dict]]:
        """Plan the legs whose peers' paths are in (all of them when ``force``), in order;
        with the last one planned, the trajectory and the revision pass if one began."""
        out = []
        rd = self.round
        legs = rd.plan.legs
        while len(rd.legs) < len(legs):
            lack = self.missing()
            if lack and not force:
                return out
            k = len(rd.legs)
            path, used = self._leg_path(k)
            rd.legs[k], rd.used[k], rd.lacked[k] = path, used, set(lack)
            out += self._leg_out(k, float(legs[k].depart), path, rd.t0)
        self._set_rows()
        return out + self._pass_advance()

    def _pass_advance(self, force: bool = False) -> list[tuple[str, dict]]:
        """Publish the legs of the revision pass whose peers' legs before them are in (all
        of them when ``force``), in order; each replanned when its coverage changed."""
        rd = self.round
        if rd.planning or rd.revision is None:
            return []
        ps, legs, out, changed = rd.revision, rd.plan.legs, [], False
        for k in rd.pass_left():
            leg = legs[k]
            if ps.lacks(leg, rd.priorities()) and not force:
                break
            ps.done.add(k)
            # (a leg begun is not replanned: what it travelled of it is in its poses already)
            if leg.planner == "ca-fmm" and self._begins()[k] >= self.motion.last_t - 1e-9 and self._replan(k):
                changed = True
                out.append(self._note(f"{self.robot}: plan {self.seq}: leg {k} replanned in the revision pass from priority {ps.start}: its coverage changed"))
            out += self._leg_out(k, float(leg.depart), rd.legs[k], max(self.motion.last_t, rd.t0))
        if changed:
            self._set_rows()
        return out

    def _peer_changed(self, p: int, late: bool) -> list[tuple[str, dict]]:
        """The peer's leg of priority ``p`` of the current plan changed, or came after this
        robot planned some of its legs without it (``late``)."""
        rd = self.round
        ps = rd.revision
        if ps is not None:
            if p > ps.start:
                ps.heard.add(p)  # a leg of the pass (replanned)
                return self._pass_advance()
            if not any(legs.priority > p for k, legs in enumerate(rd.plan.legs) if k in ps.done):
                ps.start = p  # (it came after a later one: nothing published yet, the pass starts earlier)
                return self._pass_advance()
            return [self._note(f"{self.robot}: plan {self.seq}: the peer's leg of priority {p} changed after the revision pass from priority "
                               f"{ps.start} began: its legs are not replanned again (one pass per plan round)")]
        if late:
            # It planned legs without this one: once every path it planned without is in,
            # they are replanned, in order, up to the first that changes, which starts
            # the pass (the peers see that change).
            lacked = set().union(*(rd.lacked[k] for k in rd.legs))
            if any((self.seq, q) not in self.heard for q in lacked):
                return []
            first = min(lacked)
            for k in sorted(k for k in rd.legs if rd.plan.legs[k].priority > first):
                leg = rd.plan.legs[k]
                if leg.planner != "ca-fmm" or self._begins()[k] < self.motion.last_t - 1e-9 or not self._replan(k):
                    continue
                path = rd.legs[k]
                rd.start_pass(int(leg.priority))
                rd.revision.done.add(k)
                self._set_rows()
                note = self._note(f"{self.robot}: plan {self.seq}: leg {k} replanned: the peer's leg of priority {p} came after it was planned; "
                                  f"a revision pass from priority {leg.priority} follows")
                return [note] + self._leg_out(k, float(leg.depart), path, max(self.motion.last_t, rd.t0)) + self._pass_advance()
            return []
        if any(l.priority > p for l in rd.plan.legs):
            rd.start_pass(p)
            return self._pass_advance()
        return []

    def _begins(self) -> list[float]:
        return self.round.begins(self.map.scenario.speed)

    def _coverage(self, k: int) -> tuple:
        """(sources, standing) of CA-FMM leg ``k``, from the peers' legs of this plan heard
        so far with a priority below its own."""
        leg = self.round.plan.legs[k]
        before = [pl for (sq, q), pl in self.heard.items() if sq == self.seq and q < leg.priority]
        return leg_coverage(self.map.base, before, self.robot, leg.relays)

    def _leg_path(self, k: int) -> tuple[np.ndarray, tuple]:
        rd = self.round
        return rd.leg_path(self.planner, k, self._coverage(k) if rd.plan.legs[k].planner == "ca-fmm" else None)

    def _replan(self, k: int) -> bool:
        if not self.round.replan(self.planner, k, self._coverage(k)):
            return False
        self.revisions += 1
        return True

    def _set_rows(self) -> None:
        rd = self.round
        self.motion.follow(rd.start, rd.trajectory_legs(), self.map.scenario.speed, rd.t0)

    def on_peer_coverage(self, msg: dict) -> int:
        """A peer's ``fleet.Coverage``: its fields taken (or held for their map's plan)
        if a leg it has left to plan needs them; ValueError for fields that fit no cache."""
        if self.round is not None and msg["seq"] == self.seq and not self.round.wants(msg["priority"]):
            return 0
        try:
            return self.inbox.on_message(self.planner, msg)
        except ValueError:
            self.dropped["coverage"] += 1
            raise

    def _leg_out(self, k: int, depart: float, path: np.ndarray, t: float) -> list[tuple[str, dict]]:
        """Leg ``k``'s path message, after the coverage fields it adds that the team
        lacks (robot_agent/coverage.py; sent first, so a peer has them with the path)."""
        plan, out = self.round.plan, []
        if plan.algorithm != "fmm":
            head = {"mission": self.mission, "robot": self.robot, "seq": self.seq, "leg": k,
                    "priority": int(plan.legs[k].priority), "sim_time": t}
            msg = coverage.leg_message(self.planner, plan, k, path, self.map.base, lambda: self._coverage(k)[0], head)
            if msg is not None:
                out.append(("coverage", msg))
        return out + [("path", self._path_msg(k, depart, path, t))]

    def _path_msg(self, k: int, depart: float, path: np.ndarray, t: float) -> dict:
        return PathMsg(
            timestamp=Timestamp.of(t), frame_id="map", poses=tuple([Pose3D.planar(x, y) for x, y in path]), mission=self.mission, robot=self.robot,
            seq=self.seq, leg=k, priority=int(self.round.plan.legs[k].priority), depart=depart, sim_time=t,
        ).to_dict()

    def _note(self, text: str, level: int = 2) -> tuple[str, dict]:
        """A line for the mission's log (robot/<name>/log, recorded by the base station)
        and the process's stderr; ``level`` as foxglove.Log (2 info, 3 warning)."""
        self.notes.append(text)
        now = time.time_ns()
        t = max(self.motion.last_t, self.round.t0 if self.round is not None else 0.0, 0.0)
        return ("log", {"timestamp": {"sec": now // 10**9, "nsec": now % 10**9}, "level": level, "message": text[:4000],
                        "name": self.robot, "file": "robot_agent/chain.py", "line": 0, "mission": self.mission, "sim_time": t})
