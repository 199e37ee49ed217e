"""The base station's online refit of the signal model (``--refit``; part of
:class:`fleet_basestation.node.BaseStation`).

The robots' RSS reports fill a sample window (:mod:`fleet.refit`); when a refit is due
the path-loss model is fitted to it and published (``fleet.Refit``), the planning rounds
plan with the latest fit from then on, and the remaining goals are replanned at once
when the fit breaks the coverage of a leg the current plan relies on.

What a refit sees does not depend on when messages arrive: the step after tick k takes
the reports of ticks before k, in (tick, robot) order. A robot sends its report of tick
k-1 before its pose of tick k, on the same session, and the step after tick k waits for
every pose of tick k, so those reports are all in; reports of tick k itself may still be
on the way, and wait for the next step. The same seed gives the same fits, the same
replans and the same log, in processes as in one process (``harness.nodes``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fleet.fit import FitError, report_samples
from fleet.refit import LOSS_PARAMS, CrossingMemo, RefitConfig, SampleWindow, broken_legs, planning_model, refit, refit_due
from fleet.signal import SignalParams
from fleet.state import MissionState

from .clock import Clock
from .rounds import PlanRounds

__all__ = ["OnlineRefit"]

_NOTE = 512  # [chars] of a fit note in a fleet.Refit message


@dataclass
class OnlineRefit:
    cfg: RefitConfig
    prior: SignalParams  # the scenario's model, the fit's prior
    state: MissionState
    clock: Clock
    rounds: PlanRounds  # plans with the latest fit; its plan in force is what a fit is checked against
    ask_replan: Callable[[str], None]  # asks for a replan at the next round, saying why
    refits: list = field(default_factory=list)  # the fleet.Refit messages sent
    reports_since: int = 0  # RSS reports since the last refit
    last_refit_t: float = 0.0  # [s]
    rss_pending: list = field(default_factory=list)  # report dicts as they came, of ticks not yet stepped past
    rss_waiting: list = field(default_factory=list)  # report dicts counted, in (tick, robot) order, not yet in the window
    link_ids: dict = field(default_factory=dict)
    pairs: CrossingMemo = field(default_factory=CrossingMemo)  # wall crossings of the plans' node pairs (fleet.refit.broken_legs)
    plan_ticks: list = field(default_factory=list)  # the ticks of the last 64 plans (CurrentPlan.tick: made after it, in force from the next)

    def __post_init__(self) -> None:
        self.samples = SampleWindow(self.cfg.capacity)

    def add(self, report: dict) -> None:
        """A robot's RSS report (taken in at the step after its tick's, in one batch
        when a refit may be due, by fleet.fit.report_samples, which reads report dicts)."""
        self.rss_pending.append(report)

    def step(self) -> list:
        """A refit when one is due: the fleet.Refit message, and a replan of the remaining
        goals (asked for the next round) when the fit breaks a leg the plan relies on."""
        t = self.clock.now
        cfg = self.cfg
        ready = self._ready()
        self.reports_since += len(ready)
        self.rss_waiting.extend(ready)
        if self.reports_since < cfg.every_reports and t - self.last_refit_t < cfg.every_seconds - 1e-9:
            return []
        if self.rss_waiting:
            tx, rx, rss, ts, link = report_samples(self.rss_waiting, self.link_ids)
            self.samples.add(self.state.grid(), tx, rx, rss, ts, link)
            self.rss_waiting = []
        if not refit_due(cfg, self.samples, self.reports_since, t - self.last_refit_t):
            return []
        self.reports_since = 0
        self.last_refit_t = t
        n_los, n_nlos = self.samples.counts()
        msg = {
            "mission": self.clock.mission,
            "sim_time": t,
            "seq": len(self.refits),
            "samples": len(self.samples),
            "samples_los": n_los,
            "samples_nlos": n_nlos,
            "samples_total": int(self.samples.total),
            "prior": self.prior.to_dict(),
        }
        try:
            res = refit(self.samples, self.prior, cfg.window)
        except FitError as e:
            msg.update(params=self.rounds.signal.to_dict(), stderr={}, fitted=[], rmse=0.0, notes=[], legs_checked=0, legs_broken=0, replan=False,
                       error=str(e)[:4000], detail=f"refit {msg['seq']} at t = {t:g} s failed: {e}; planning keeps the model it had")
            self.refits.append(msg)
            return [("refit", None, msg)]
        new = planning_model(res, cfg.margin)  # (the model plans use from now on: pessimistic by the margin)
        legs_checked, broken, why, replan_now = self._judge(new, res.params, msg["seq"], t)
        msg.update(
            params=res.params.to_dict(),
            planned=new.to_dict(),
            stderr={k: (None if v is None or not np.isfinite(v) else float(v)) for k, v in res.stderr.items()},
            fitted=list(res.fitted),
            rmse=float(res.rmse),
            notes=[n[:_NOTE] for n in res.notes][:50],
            legs_checked=legs_checked,
            legs_broken=broken,
            replan=replan_now,
            detail=(why if replan_now else why + ("; no goal left to replan" if broken else "; no replan"))[:4000],
        )
        self.rounds.adopt(new)
        self.refits.append(msg)
        return [("refit", None, msg)]

    def _ready(self) -> list:
        """The pending reports of ticks before the one under way, in (tick, robot)
        order, taken out of the pending list (the rest wait for a later step); those of
        the two ticks after a plan without their peers' measurements."""
        tick = self.clock.tick
        if self.rounds.current.tick not in self.plan_ticks:
            self.plan_ticks = self.plan_ticks[-63:] + [self.rounds.current.tick]
        ready = [r for r in self.rss_pending if int(r["tick"]) < tick]
        if not ready:
            return []
        self.rss_pending = [r for r in self.rss_pending if int(r["tick"]) >= tick]
        ready.sort(key=lambda r: (int(r["tick"]), str(r["robot"])))
        # In the two ticks after a plan, which peers' new paths had reached a robot (and so
        # which peers it measured, and where) can depend on scheduling; from the third on
        # every path of the plan has reached every robot. The base station's own is fixed.
        return [r if self._settled(int(r["tick"])) else dict(r, measurements=[m for m in r["measurements"] if m["peer"] == "base"]) for r in ready]

    def _settled(self, tick: int) -> bool:
        """Tick ``tick`` is the third of its plan in force or later (a plan made after
        tick p is in force from p + 1)."""
        return tick >= max((p for p in self.plan_ticks if p < tick), default=-1) + 3

    def _judge(self, new: SignalParams, fit: SignalParams, seq: int, t: float) -> tuple[int, int, str, bool]:
        """(legs checked, legs broken, why, replan now) of the plan in force under ``new``,
        the planning model of the ``fit``; a replan is asked for when a leg is broken and
        goals are left."""
        rounds = self.rounds
        legs = [(g, tgt, src) for g, tgt, src in rounds.current.coverage if g is None or g not in rounds.visited]
        broken = [legs[k] for k in broken_legs(self.state.grid(), [(tgt, src) for _, tgt, src in legs], rounds.current.signal, new, rounds.base, self.pairs)]
        remaining = [g for g in range(len(rounds.scn.goals)) if g not in rounds.visited and g not in self.state.goals_cut_off and g not in rounds.unserved]
        replan_now = bool(broken) and bool(remaining)
        def terms(m: SignalParams) -> str:
            return ", ".join(f"{k} {getattr(m, k):.2f}" for k in LOSS_PARAMS)

        fit_text = terms(fit) + ("" if new == fit else f"; planning with {self.cfg.margin:g} standard errors of margin: {terms(new)}")
        if broken:
            goals = sorted(g for g, _, _ in broken if g is not None)
            relays = sum(1 for g, _, _ in broken if g is None)
            what = ", ".join(x for x in (f"goals {goals}" if goals else "", f"{relays} relay positions" if relays else "") if x)
            why = (f"refit {seq} at t = {t:g} s ({fit_text}; {len(self.samples)} samples): "
                   f"the plan's coverage of {len(broken)} of {len(legs)} legs does not hold under it ({what})")
        else:
            why = f"refit {seq} at t = {t:g} s ({fit_text}; {len(self.samples)} samples): every link the plan relies on holds ({len(legs)} legs)"
        if replan_now:
            self.ask_replan(why)
        return len(legs), len(broken), why, replan_now
