"""The terminal's account of a mission that ran to its end, and its exit status
(every goal visited, or which were not and why)."""

from __future__ import annotations

from dataclasses import dataclass

from fleet.metrics import MissionMetrics
from fleet.scenario import Scenario

from .exits import EXIT_OK, EXIT_UNVISITED
from .node import BaseStation

__all__ = ["Outcome", "refit_summary", "print_summary"]


@dataclass(frozen=True)
class Outcome:
    """A mission that ran to its end (every goal visited or not)."""

    metrics: MissionMetrics
    metrics_prior: MissionMetrics | None  # the same plan judged under the prior, when the world's radio differs
    wall: float  # [s] from the first plan to the end

    @classmethod
    def of(cls, node: BaseStation, scn: Scenario, wall: float) -> Outcome:
        """The node's metrics at the mission's end (and under the prior, when the world's radio differs)."""
        m = node.metrics()
        return cls(m, None if scn.world_signal == scn.signal else node.metrics(scn.signal), wall)


def refit_summary(refits: list, prior, world=None) -> str:
    """What --refit did, for the terminal: refits, replans, the last model next to the prior
    (and the world's, when the scenario gives it)."""
    ok = [r for r in refits if not r.get("error")]
    lines = [f"refits: {len(refits)} ({len(refits) - len(ok)} failed), replans they triggered: {sum(1 for r in ok if r['replan'])}"]
    if ok:
        last = ok[-1]
        lines.append(f"  last fit at t = {last['sim_time']:g} s, {last['samples']} samples ({last['samples_los']} LoS, {last['samples_nlos']} NLoS):")
        for k in ("l0_db", "n_los", "n_nlos", "wall_db", "glass_db", "sigma2_los", "sigma2_nlos"):
            se = last["stderr"].get(k)
            w = f"   world {getattr(world, k):8.3f}" if world is not None else ""
            lines.append(f"    {k:<12} {last['params'][k]:8.3f} {f'+- {se:.3f}' if se is not None else '(prior)':>10}   prior {getattr(prior, k):8.3f}{w}")
    return "\n".join(lines)


def print_summary(outcome: Outcome, node: BaseStation, scn: Scenario, mission: str, algorithm: str, refit: bool, out) -> int:
    """The mission's metrics table(s), what --refit did (``refit``), the robots lost and back,
    the goals not visited and why, the messages dropped, to ``out``; the exit status."""
    from fleet.report import metrics_table

    m, m_prior = outcome.metrics, outcome.metrics_prior
    status = EXIT_OK
    world = " (links judged under the world's radio, scenario world.signal)" if m_prior is not None else ""
    print(metrics_table([(algorithm, m.as_dict())], title=f"mission {mission}: {len(scn.goals)} goals, {node.n} robots, {outcome.wall:.1f} s wall time{world}"), file=out)
    if m_prior is not None:
        print(metrics_table([(algorithm, m_prior.as_dict())], title="the same mission as the planner's prior sees it (scenario signal)"), file=out)
    if refit:
        print(refit_summary(node.refits, scn.signal, scn.world_signal if scn.world is not None else None), file=out)
    lost = ", ".join(f"r{i} at t = {t:g} s" for i, t in sorted(node.lost.items()))
    if lost:
        print(f"robots lost: {lost}", file=out)
    back = ", ".join(f"r{i} lost at t = {a:g} s, back at t = {b:g} s" for i, a, b in node.rejoined)
    if back:
        print(f"robots rejoined: {back}", file=out)
    left = node.unvisited()
    if left:
        print(f"goals not visited: {left}", file=out)
        shadow = node.shadowed()
        for name, goals in (("cannot be served connected by the robots left", node.unserved - shadow), ("shut off by walls", node.cut_off),
                            ("shadowed (its robots drove back out of coverage twice)", shadow)):
            if goals - node.visited:
                print(f"  {name}: {sorted(goals - node.visited)}", file=out)
        status = EXIT_UNVISITED
    if node.invalid:
        print(f"invalid messages dropped: {node.invalid}", file=out)
    return status
