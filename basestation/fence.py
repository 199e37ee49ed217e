"""Fencing for a base-station process (the terms of :mod:`fleet.fencing`): its own term,
what it makes of another base station's messages and of the standby's token."""

from __future__ import annotations

from collections.abc import Callable

from .exits import SteppedDown
from .node import BaseStation

__all__ = ["Fence"]


class Fence:
    """This base station's term and what it has seen of the others.

    State: ``term`` (every message it publishes carries it; a standby that takes over takes
    the primary's + 1), ``stale`` (base-station messages of a lower term it ignored: an old
    primary's), ``standby_seen`` (a standby's token is up) and ``had_standby`` (it was up
    once: a primary alone with it gone and every robot gone is the one cut off).
    """

    def __init__(self, term: int):
        self.term = term
        self.stale = 0
        self.standby_seen = False
        self.had_standby = False

    def on_active(self, kind: str, t: int, log: Callable[[int, str], None]) -> None:
        """Another base station's message of term ``t`` while this one is active: a higher
        term has taken over (step down), a lower one is an old primary's (ignored)."""
        if t > self.term:
            raise SteppedDown(f"a base station of term {t} has taken over (this one is of term {self.term}): it publishes nothing more")
        self.count_stale(kind, t, self.term, log)

    def count_stale(self, kind: str, t: int, now: int, log: Callable[[int, str], None]) -> None:
        """A message of term ``t`` below ``now`` ignored; the first one is said in the log."""
        self.stale += 1
        if self.stale == 1:
            log(3, f"ignored a {kind} message of term {t} (the term now is {now}): a replaced base station; further ones counted")

    def on_standby_token(self, alive: bool) -> None:
        self.standby_seen = alive
        self.had_standby = self.had_standby or alive

    def alone_without(self, node: BaseStation, i: int) -> bool:
        """Robot ``i``'s token going leaves an active primary that had a standby with neither
        the standby nor any robot (so far in the mission)."""
        return self.had_standby and not self.standby_seen and node.alive == {i} and node.tick >= 0

    def check_cut_off(self, node: BaseStation, following: bool, last: int | None = None) -> None:
        """A primary that had a standby and sees it and every robot go at once is the one
        cut off (its own link is down): the standby takes over, and this one steps down
        rather than end the mission alone with no robot (what it would do next)."""
        if following or not self.had_standby or self.standby_seen or node.tick < 0 or node.done:
            return
        if last is None and node.alive:
            return
        raise SteppedDown("cut off: the standby and every robot went at once (this base station's own link is down); the standby takes over")
