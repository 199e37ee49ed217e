"""The base station's state machine, without Zenoh: messages in, messages (dicts) out.

- Plans centrally with the chosen planner (DP tree, relay positions, allocation, DPA
  clustering) and sends each robot its tasks (``fleet.Plan``): targets, departure
  times, each leg's planning priority and relays, no paths and no coverage; the robots
  plan their CA-FMM paths from each other's published paths.
- Drives the simulation clock in lockstep: tick k+1 goes out only once every live
  robot has reported its pose for tick k, so results never depend on OS scheduling.
- Rebuilds every robot's trajectory from the rows its poses carry, detects goal visits,
  and ends the mission when every goal is visited and every robot has stopped.
- Replans when a robot is lost, a lost robot rejoins, or an obstacle is reported: goals
  already reached leave the list and the planner runs again from the current positions
  (paper Sect. 5.2).
- With ``refit`` (``--refit``), refits the path-loss model to the robots' RSS reports
  (:mod:`fleet.refit`), publishes each fit (``fleet.Refit``), plans with the latest fit
  from then on, and replans the remaining goals at once when the fit breaks the
  coverage of a leg the current plan relies on.
- Judges the mission's links (metrics, the progress line) under the world's radio
  (scenario ``world.signal``, else the prior).

Methods return ``[(kind, robot_or_None, obj)]`` to publish (``obj`` a message dict,
built from its record in :mod:`fleet.messages` where the message has one); the process
in ``fleet_basestation.run`` wires them to the transport and the recorder. The ``on_*``
methods take the robots' messages as records (``PoseMsg``, ``PathMsg``, ...) or as the
dicts :func:`fleet.messages.decode` returns, and read them through the records.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from fleet.errors import FleetError, InfeasibleDeployment
from fleet.fit import FitError, report_samples
from fleet.messages import EventMsg, ObstacleMsg, PathMsg, PlanMsg, PoseMsg, RssMsg, as_record
from fleet.messages import Leg as PlanLeg
from fleet.metrics import MissionMetrics, mission_metrics
from fleet.mission import cut_off_goals, snap_free
from fleet.names import mission_robot, robot_id
from fleet.planning import Problem, plan
from fleet.planning.common import FieldCache, Leg
from fleet.refit import RefitConfig, SampleWindow, broken_legs, refit, refit_due
from fleet.replan import Replan, replan
from fleet.scenario import Scenario, scenario_message_fields
from fleet.simulate import TICK, Visit, robot_rows
from fleet.state import MissionState

__all__ = ["BaseStation", "DT"]

DT = TICK  # [s] simulation time per clock tick (fleet.simulate.TICK)
_NOTE = 512  # [chars] of a fit note in a fleet.Refit message


_r = robot_id


def _index(name, n: int) -> int | None:
    """Robot index of ``name`` when it is one of this mission's r0..r{n-1}, else None."""
    return mission_robot(name, n)


@dataclass
class BaseStation:
    scn: Scenario
    algorithm: str
    mission: str
    seed: int = 0
    dt: float = DT
    # --- state
    tick: int = -1
    alive: set = field(default_factory=set)
    seq: int = -1
    reported: dict = field(default_factory=dict)  # robot index -> last tick reported
    legs: dict = field(default_factory=dict)  # robot index -> [(goal, target)] of current plan
    visited: set = field(default_factory=set)
    unserved: set = field(default_factory=set)
    pending_replan: list = field(default_factory=list)
    ends: dict = field(default_factory=dict)  # robot index -> planned stop time
    done: bool = False
    invalid: int = 0
    pending_paths: set = field(default_factory=set)  # (robot, leg) paths not yet heard of
    paths: dict = field(default_factory=dict)  # robot -> leg -> (depart, path)
    expected: dict = field(default_factory=dict)  # robot -> [(goal, visit time)]
    plan_start: dict = field(default_factory=dict)
    plan_t0: float = 0.0
    plan_tick: int = -1  # the tick the current plan was made at
    aborted: str | None = None  # why the mission was aborted (a base-station error)
    awaiting: set = field(default_factory=set)  # rejoined robots not heard from yet (the clock does not wait for them)
    rejoining: set = field(default_factory=set)  # rejoined robots whose first pose since is not in yet
    stash: dict = field(default_factory=dict)  # robot -> a rejoin pose that came before its token
    recovering: dict = field(default_factory=dict)  # robot -> goals it had when it started to drive back
    recoveries: dict = field(default_factory=dict)  # goal -> times a robot sent to it had to drive back
    modes: dict = field(default_factory=dict)  # robot -> its --recover mode, as its poses say
    refit: RefitConfig | None = None  # online refit of the signal model (--refit); None: plan with the prior throughout
    refits: list = field(default_factory=list)  # the fleet.Refit messages sent

    def __post_init__(self):
        self.n = len(self.scn.robots)
        # The mission's account (trajectory rows, visits, walls and map epochs, goals shut
        # off, robots lost and back): the reducer every reader of a log shares.
        self.state = MissionState(self.scn)
        self.grid = self.state.grid(0)
        self.cache = FieldCache(self.grid, self.scn.signal, source=self.scn.map)
        self.signal = self.scn.signal  # the model the next plan uses: the prior, or the latest refit
        self.plan_signal = self.scn.signal  # the model the current plan was made with
        self.plan_legs: list = []  # (goal or None, target (2,), sources (S, 2)) of the current plan
        if self.refit is not None:
            self.samples = SampleWindow(self.refit.capacity)
            self.link_ids: dict = {}
            self.reports_since = 0
            self.last_refit_t = 0.0
            self.rss_pending: list = []
        self.base = np.asarray(self.scn.base_station, float)
        self.pos = {i: np.asarray(self.scn.robots[i], float) for i in range(self.n)}
        self.last_plan = None

    # ------------------------------------------------------------- state (fleet.state)
    @property
    def rows(self) -> dict:
        """Robot index -> its trajectory rows [(t, x, y)] so far."""
        return self.state.rows

    @property
    def visits(self) -> list[Visit]:
        """The goal visits, in the order they were found."""
        return self.state.visit_log

    @property
    def walls(self) -> list:
        """The obstacle walls reported so far (beyond the scenario's map)."""
        return self.state.extra_walls

    @property
    def epochs(self) -> list:
        """[(from time [s], grid)] of the map, one per set of walls reported."""
        return self.state.map_epochs()

    @property
    def cut_off(self) -> set:
        """Goals walls shut off from every live robot."""
        return self.state.goals_cut_off

    @property
    def lost(self) -> dict:
        """Robot index -> sim time lost (while lost)."""
        return self.state.lost_at

    @property
    def rejoined(self) -> list:
        """(robot index, sim time lost, sim time back) of each rejoin."""
        return self.state.rejoins

    # ------------------------------------------------------------- messages
    def scenario_msg(self) -> dict:
        return {
            "mission": self.mission,
            "sim_time": 0.0,
            **scenario_message_fields(self.scn),
            "signal": self.scn.signal.to_dict(),
            "algorithm": self.algorithm,
            "seed": int(self.seed),
        }

    def event(self, type_: str, robot: int | None = None, goals=(), detail: str = "", method: str | None = None, unserved=None, visit_time: float | None = None) -> dict:
        """A fleet.Event; ``method`` (the planning method) and ``unserved`` (goals left
        unvisited) are optional fields, set on plan, replan and mission_done events;
        ``visit_time`` [s] on goal_reached events (the visit instant; ``sim_time`` is the tick)."""
        return EventMsg(
            mission=self.mission,
            sim_time=max(self.tick, 0) * self.dt,
            type=type_,
            robot=None if robot is None else _r(robot),
            goals=tuple(int(g) for g in goals),
            detail=detail[:4000],
            method=method,
            unserved=None if unserved is None else tuple(int(g) for g in unserved),
            visit_time=None if visit_time is None else float(visit_time),
        ).to_dict()

    # ------------------------------------------------------------- planning
    def plan_round(self, reason: str) -> list:
        """Plan the goals not yet visited with the live robots from where they are."""
        t_now = max(self.tick, 0) * self.dt
        live = sorted(self.alive - self.awaiting - self.rejoining)  # (a rejoining robot: from its next pose)
        remaining = [g for g in range(len(self.scn.goals)) if g not in self.visited and g not in self.cut_off and g not in self.shadowed()]
        grid = self.state.grid()
        here = {i: snap_free(grid, self.pos[i]) for i in live}
        # With no robot left nothing is shut off by walls: the goals are just unserved.
        cut = cut_off_goals(grid, np.array([here[i] for i in live]), self.scn.goal_array, remaining) if live else []
        self.state.cut_off(cut)
        remaining = [g for g in remaining if g not in cut]
        self.seq += 1
        out = []
        self.pending_paths = set()
        self.legs = {i: [] for i in live}
        self.paths = {i: {} for i in live}
        self.expected = {i: [] for i in live}
        self.plan_start = {i: here[i] for i in live}
        self.plan_t0 = t_now
        self.plan_tick = self.tick
        self.ends = {i: t_now for i in live}
        self.recovering = {i: g for i, g in self.recovering.items() if i not in live}  # a new plan ends a drive back
        self.plan_signal = self.signal
        self.plan_legs = []
        method = None
        if remaining and live:
            prob = Problem(grid, self.signal, self.base, self.scn.goal_array[remaining], np.array([here[i] for i in live]), self.scn.speed)
            cache = self.cache if grid is self.grid else None
            try:
                # The first plan is the mission's planner as asked; a replan uses the
                # robots left, with DPA-FMM's clustering when the planner cannot.
                r = Replan(plan(prob, self.algorithm, cache), self.algorithm) if self.seq == 0 else replan(prob, self.algorithm, cache)
            except InfeasibleDeployment as e:  # too few robots for the first plan: nothing to do
                self.unserved.update(remaining)
                return [("event", None, self.event("plan", None, remaining, f"{reason}: infeasible: {e}", method=self.algorithm, unserved=remaining))]
            except Exception as e:  # a node must not die of a plan: report it and end
                self.aborted = f"{reason}: planning failed: " + (str(e) if isinstance(e, FleetError) else f"{type(e).__name__}: {e}")
                return [("event", None, self.event("mission_aborted", None, remaining, self.aborted))]
            p, method = r.plan, r.method
            self.last_plan = p
            self.unserved = {remaining[g] for g in p.unserved}
            for k, i in enumerate(live):
                rp = p.robots[k]
                legs = []
                for leg in rp.legs:
                    goal = None if leg.goal is None else remaining[leg.goal]
                    legs.append(
                        PlanLeg(
                            kind=leg.kind,
                            goal=goal,
                            target=(float(leg.path[-1][0]), float(leg.path[-1][1])),
                            depart=t_now + float(leg.depart),
                            # no coverage: the robot plans it from its peers' paths
                            planner=leg.planner,
                            priority=int(leg.priority),
                            relays=None if leg.relays is None else tuple(_r(live[k]) for k in leg.relays),
                        )
                    )
                    self.legs[i].append(goal)
                    self.pending_paths.add((i, len(self.legs[i]) - 1))
                    self.plan_legs.append((goal, np.asarray(leg.path[-1], float), np.asarray(leg.sources, float).reshape(-1, 2)))
                out.append(("plan", _r(i), self._plan_msg(i, here[i], legs, rp.relay_at)))
            diag = p.diagnostics
            detail = f"{reason}: {len(remaining)} goals, {len(live)} robots"
            if r.why:
                detail += f", {method} ({r.why})"
            if diag.get("dp_condition"):
                c = diag["dp_condition"]
                detail += f", d(tau_f)/d_cov = {c['ratio']} (N = {c['N']}, {'holds' if c['holds'] else 'does not hold'})"
            if self.unserved:
                detail += f", goals that cannot be served connected: {sorted(self.unserved)}"
        elif remaining:
            self.unserved.update(remaining)
            detail = f"{reason}: no robot left for goals {remaining}"
        else:
            detail = f"{reason}: nothing left to plan"
            # Every robot stops where it is (its old plan may go on towards a goal a
            # wall has shut off): a plan without legs.
            out += [("plan", _r(i), self._plan_msg(i, here[i], [], None)) for i in live]
        if cut:
            detail += f", goals shut off by walls: {cut}"
        shadow = self.shadowed()
        if shadow:
            self.unserved |= shadow
            detail += f", goals whose robots drove back out of coverage twice (an obstacle the map lacks shadows them): {sorted(shadow)}"
        left = sorted(set(cut) | (self.unserved & set(remaining)) | shadow)
        out.insert(0, ("event", None, self.event("plan" if self.seq == 0 else "replan", None, remaining, detail, method=method, unserved=left)))
        return out

    def _plan_msg(self, i: int, start: np.ndarray, legs: list[PlanLeg], relay_at) -> dict:
        return PlanMsg(
            mission=self.mission,
            robot=_r(i),
            seq=self.seq,
            sim_time=self.plan_t0,
            algorithm=self.algorithm,
            start=(float(start[0]), float(start[1])),
            legs=tuple(legs),
            relay_at=None if relay_at is None else (float(relay_at[0]), float(relay_at[1])),
            walls=tuple(self.walls),
            # (a plan made with a refitted model says which)
            signal=self.signal.to_dict() if self.signal != self.scn.signal else None,
        ).to_dict()

    def on_path(self, msg: PathMsg | Mapping) -> None:
        """A robot's planned leg. With all its legs in, the robot's timed trajectory is
        known here as the robot computes it: when it stops, and when it visits each goal
        (the end of each visit leg, as fleet.simulate counts it)."""
        m = as_record(PathMsg, msg)
        i = _index(m.robot, self.n)
        if i is None or m.seq != self.seq or not 0 <= m.leg < len(self.legs.get(i, [])):
            return
        # (a leg heard before again: the robot replanned it, a peer's path came late)
        path = np.array(m.points, dtype=float).reshape(-1, 2)
        if len(path) == 0 or not self.grid.inside(path).all():
            self.invalid += 1  # a path off the map is no path: the tick waits for a valid one
            return
        self.pending_paths.discard((i, m.leg))
        self.paths[i][m.leg] = (float(m.depart), path)
        if len(self.paths[i]) == len(self.legs[i]):
            legs = [Leg(self.paths[i][k][1], self.paths[i][k][0], "visit" if g is not None else "relay", g) for k, g in enumerate(self.legs[i])]
            rows, visits = robot_rows(self.plan_start[i], legs, self.scn.speed, self.plan_t0)
            self.ends[i] = float(rows[-1, 0])
            self.expected[i] = visits

    # ------------------------------------------------------------- robots
    def on_alive(self, i: int) -> list:
        """A robot's liveliness token appeared. Before the mission starts that is a robot
        joining; a robot lost earlier (its link was cut, it was hung) that comes back
        rejoins. It may have moved while cut off (``--recover back``: it drove back into
        coverage), so it is planned for again only from a pose it sent since: it says
        hello when it sees the base station again (a pose with ``rejoin``; until then
        the clock does not wait for it), the next tick's pose says where it is, and the
        replan follows. A hello in state ``lost`` is a new process with no past: it is
        where it was last seen and is replanned at once."""
        if i not in self.lost:
            self.alive.add(i)
            return []
        if self.done or self.tick < 0:
            return []
        t = self.tick * self.dt
        t_lost = self.state.rejoined(i, t)
        self.alive.add(i)
        self.awaiting.add(i)
        self.reported[i] = max(self.reported.get(i, -1), self.tick)
        if i in self.stash:
            self._hello(i, self.stash.pop(i))
        return [("event", None, self.event("robot_rejoined", i, [], f"r{i} rejoined at t = {t:g} s (lost at t = {t_lost:g} s)"))]

    def _hello(self, i: int, msg: PoseMsg) -> None:
        if i in self.lost:
            if not self.done:
                self.stash[i] = msg  # ahead of its token
            return
        if i not in self.awaiting:
            return
        self.awaiting.discard(i)
        # The tick under way may have gone out before it was back: its next one counts.
        self.reported[i] = max(self.reported.get(i, -1), self.tick)
        if msg.state == "lost":
            self.pending_replan.append(f"r{i} rejoined")
        else:
            self.rejoining.add(i)

    def on_gone(self, i: int) -> list:
        if i not in self.alive:
            return []
        self.alive.discard(i)
        self.awaiting.discard(i)
        self.rejoining.discard(i)
        self.recovering.pop(i, None)
        t = max(self.tick, 0) * self.dt
        self.state.lost(i, t)
        out = [("event", None, self.event("robot_lost", i, [g for g in self.legs.get(i, []) if g is not None and g not in self.visited], f"r{i} lost at t = {t:g} s"))]
        if self.tick >= 0 and not self.done:
            self.pending_replan.append(f"r{i} lost")
        return out

    def on_pose(self, msg: PoseMsg | Mapping) -> list:
        m = as_record(PoseMsg, msg)
        i = _index(m.robot, self.n)
        if i is not None and m.rejoin:
            self._hello(i, m)
            return []
        if i is None or i not in self.alive:
            return []
        if m.state == "recovering" and m.back_to is None:
            # (the schema leaves back_to optional: checked here, before anything changes)
            raise ValueError(f"{m.robot}: a recovering pose without back_to (the point it drives back to)")
        if m.recover is not None:
            self.modes[i] = m.recover
        if i in self.rejoining:
            self.rejoining.discard(i)
            self.pending_replan.append(f"r{i} rejoined")
        out = []
        a, b = self.state.pose(i, m.trail)
        for t, x, y in self.state.rows[i][a:b]:
            # A goal is visited when the robot ends its visit leg there, at the time its
            # own trajectory says (not when it merely passes the point).
            for g, tv in self.expected.get(i, []):
                if g in self.visited or abs(t - tv) > 1e-9:
                    continue
                gx, gy = self.scn.goals[g]
                if abs(x - gx) < 1e-6 and abs(y - gy) < 1e-6:
                    self.visited.add(g)
                    v = self.state.visit(g, i, t)
                    out.append(("event", None, self.event("goal_reached", i, [g], f"goal {g} reached by r{i} at t = {t:g} s", visit_time=v.time)))
        self.pos[i] = np.array(m.pose.xy)
        self.reported[i] = max(self.reported.get(i, -1), int(m.tick))
        return out + self._recovery(i, m)

    def _recovery(self, i: int, msg: PoseMsg) -> list:
        """A robot out of coverage drives back to its last connected point (its poses say
        ``recovering`` with the point); once there, its remaining goals are replanned. A
        goal whose robots had to drive back twice is shadowed by something the map
        lacks: it leaves the plan (unserved)."""
        t = float(msg.sim_time)
        if msg.state == "recovering" and i not in self.recovering:
            goals = [g for g in self.legs.get(i, []) if g is not None and g not in self.visited]
            self.recovering[i] = goals
            for g in goals:
                self.recoveries[g] = self.recoveries.get(g, 0) + 1
            self.expected[i] = []  # its old plan is void
            x, y = msg.back_to
            return [("event", None, self.event("recovery", i, goals, f"r{i} out of coverage at t = {t:g} s: drives back to its last connected point "
                                               f"({x:.2f}, {y:.2f}) (--recover {self.modes.get(i, 'back')})"))]
        if msg.state != "recovering" and i in self.recovering:
            goals = self.recovering.pop(i)
            self.pending_replan.append(f"r{i} back in coverage")
            x, y = msg.pose.xy
            return [("event", None, self.event("recovery", i, goals, f"r{i} back in coverage at t = {t:g} s at ({x:.2f}, {y:.2f})"))]
        return []

    def shadowed(self) -> set[int]:
        """Goals whose robots had to drive back out of the shadow twice: unservable."""
        return {g for g, k in self.recoveries.items() if k >= 2 and g not in self.visited}

    # ------------------------------------------------------------- refit
    def on_rss(self, msg: RssMsg | Mapping) -> None:
        """A robot's RSS report: its samples join the refit window (with --refit)."""
        if self.refit is None or self.done:
            return
        m = as_record(RssMsg, msg)
        if _index(m.robot, self.n) is None:
            return
        # (counted in one batch when a refit may be due, by fleet.fit.report_samples,
        # which reads report dicts)
        self.rss_pending.append(m.to_dict() if isinstance(msg, RssMsg) else msg)
        self.reports_since += 1

    def _refit_step(self) -> list:
        """A refit when one is due: the fleet.Refit message, and a replan of the remaining
        goals (asked for the next round) when the fit breaks a leg the plan relies on."""
        t = max(self.tick, 0) * self.dt
        cfg = self.refit
        if self.reports_since < cfg.every_reports and t - self.last_refit_t < cfg.every_seconds - 1e-9:
            return []
        if self.rss_pending:
            tx, rx, rss, ts, link = report_samples(self.rss_pending, self.link_ids)
            self.samples.add(self.state.grid(), tx, rx, rss, ts, link)
            self.rss_pending = []
        if not refit_due(cfg, self.samples, self.reports_since, t - self.last_refit_t):
            return []
        self.reports_since = 0
        self.last_refit_t = t
        n_los, n_nlos = self.samples.counts()
        msg = {
            "mission": self.mission,
            "sim_time": t,
            "seq": len(self.refits),
            "samples": len(self.samples),
            "samples_los": n_los,
            "samples_nlos": n_nlos,
            "samples_total": int(self.samples.total),
            "prior": self.scn.signal.to_dict(),
        }
        try:
            res = refit(self.samples, self.scn.signal, cfg.window)
        except FitError as e:
            msg.update(params=self.signal.to_dict(), stderr={}, fitted=[], rmse=0.0, notes=[], legs_checked=0, legs_broken=0, replan=False,
                       error=str(e)[:4000], detail=f"refit {msg['seq']} at t = {t:g} s failed: {e}; planning keeps the model it had")
            self.refits.append(msg)
            return [("refit", None, msg)]
        new = res.params
        grid = self.state.grid()
        legs = [(g, tgt, src) for g, tgt, src in self.plan_legs if g is None or g not in self.visited]
        broken = [legs[k] for k in broken_legs(grid, [(tgt, src) for _, tgt, src in legs], self.plan_signal, new, self.base)]
        remaining = [g for g in range(len(self.scn.goals)) if g not in self.visited and g not in self.cut_off and g not in self.unserved]
        replan_now = bool(broken) and bool(remaining)
        fit_text = ", ".join(f"{k} {getattr(new, k):.2f}" for k in ("l0_db", "n_los", "n_nlos", "wall_db", "glass_db"))
        if broken:
            goals = sorted(g for g, _, _ in broken if g is not None)
            relays = sum(1 for g, _, _ in broken if g is None)
            what = ", ".join(x for x in (f"goals {goals}" if goals else "", f"{relays} relay positions" if relays else "") if x)
            why = (f"refit {msg['seq']} at t = {t:g} s ({fit_text}; {len(self.samples)} samples): "
                   f"the plan's coverage of {len(broken)} of {len(legs)} legs does not hold under it ({what})")
        else:
            why = f"refit {msg['seq']} at t = {t:g} s ({fit_text}; {len(self.samples)} samples): every link the plan relies on holds ({len(legs)} legs)"
        if replan_now:
            self.pending_replan.append(why)
        msg.update(
            params=new.to_dict(),
            stderr={k: (None if v is None or not np.isfinite(v) else float(v)) for k, v in res.stderr.items()},
            fitted=list(res.fitted),
            rmse=float(res.rmse),
            notes=[n[:_NOTE] for n in res.notes][:50],
            legs_checked=len(legs),
            legs_broken=len(broken),
            replan=replan_now,
            detail=(why if replan_now else why + ("; no goal left to replan" if broken else "; no replan"))[:4000],
        )
        if new != self.signal:
            self.signal = new
            self.cache = FieldCache(self.grid, new, source=self.scn.map)
        self.refits.append(msg)
        return [("refit", None, msg)]

    def on_obstacle(self, msg: ObstacleMsg | Mapping) -> list:
        m = as_record(ObstacleMsg, msg)
        who = _index(m.robot, self.n)
        if who is None:
            return []
        t = max(self.tick, 0) * self.dt
        new = self.state.walls(t, m.walls)
        if not new:
            return []
        self.pending_replan.append(f"obstacle reported by {m.robot}")
        return [("event", None, self.event("obstacle", who, [], f"{len(new)} new walls reported by {m.robot} at t = {t:g} s"))]

    # ------------------------------------------------------------- clock
    def tick_complete(self) -> bool:
        """Every live robot has reported the current tick."""
        live = self.alive - self.awaiting
        return all(self.reported.get(i, -1) >= self.tick for i in live) and not any(i in live for i, _ in self.pending_paths)

    def finished(self) -> bool:
        t = max(self.tick, 0) * self.dt
        goals_done = all(g in self.visited or g in self.cut_off or g in self.unserved for g in range(len(self.scn.goals)))
        # A plan just sent: its stop times are known once its paths are in, and the
        # robots' trajectories bend where they were at its tick (a row their next
        # poses carry), so the mission ends a tick after it at the earliest.
        planned = (self.tick > self.plan_tick or not self.alive) and not any(i in self.alive for i, _ in self.pending_paths)
        stopped = planned and all(self.ends.get(i, 0.0) <= t + 1e-9 for i in self.alive) and not self.recovering
        return goals_done and stopped

    def next(self) -> list:
        """After a complete tick: replan if asked, then the next clock tick (or the end)."""
        out = []
        if self.refit is not None and not self.done and self.tick >= 0:
            out += self._refit_step()
        if self.pending_replan and not self.done:
            reason = "; ".join(self.pending_replan)
            self.pending_replan = []
            out += self.plan_round(reason)
        if self.aborted is not None:  # the mission_aborted event is out: stop every robot
            self.done = True
            out.append(("clock", None, {"mission": self.mission, "tick": max(self.tick, 0), "sim_time": max(self.tick, 0) * self.dt, "dt": self.dt, "stop": True}))
            return out
        if self.tick >= 0 and self.finished():
            self.done = True
            left = self.unvisited()
            detail = f"{len(self.visited)} of {len(self.scn.goals)} goals visited"
            if left:
                shadow = self.shadowed()
                why = [f"{name}: {g}" for name, g in (("cannot be served connected by the robots left", sorted(self.unserved - self.visited - shadow)),
                                                     ("shut off by walls", sorted(self.cut_off - self.visited)),
                                                     ("shadowed: its robots drove back out of coverage twice", sorted(shadow))) if g]
                detail += f"; goals not visited: {left} ({'; '.join(why)})"
            out.append(("event", None, self.event("mission_done", None, sorted(self.visited), detail, unserved=left)))
            out.append(("clock", None, {"mission": self.mission, "tick": self.tick, "sim_time": self.tick * self.dt, "dt": self.dt, "stop": True}))
            return out
        self.tick += 1
        out.append(("clock", None, {"mission": self.mission, "tick": self.tick, "sim_time": self.tick * self.dt, "dt": self.dt, "stop": False}))
        return out

    # ------------------------------------------------------------- result
    def unvisited(self) -> list[int]:
        """Goals (scenario indices) no robot has visited."""
        return sorted(set(range(len(self.scn.goals))) - self.visited)

    def trajectories(self) -> list[np.ndarray]:
        return self.state.trails()

    def metrics(self, signal=None) -> MissionMetrics:
        """The mission's metrics, links judged under ``signal`` (default: the world's
        radio, scenario ``world.signal``, else the prior)."""
        signal = self.scn.world_signal if signal is None else signal
        return mission_metrics(self.trajectories(), self.state.visits(), len(self.scn.goals), self.base, signal, self.state.map_epochs())

    def connected_now(self) -> tuple[int, int]:
        """(robots reaching the base station, live robots) at the current tick."""
        from fleet.metrics import adjacency, connectivity

        live = sorted(self.alive)
        if not live:
            return 0, 0
        P = np.array([[self.pos[i] for i in live]])
        rc, _ = connectivity(adjacency(self.state.grid(), self.scn.world_signal, self.base, P))
        return int(rc[0, 1:].sum()), len(live)
