"""The start-up gate: a robot's first messages wait until it can hear every peer.

The base station starts a mission once it sees every robot's liveliness token. In a
star (robots as clients of one router, what ``fleet mission`` starts) every message goes
through the router, so a robot the base station sees is one every peer reaches. In a
peer mesh (``mode: "peer"`` in a ``--zenoh-config``) each pair of robots has a link of
its own, and the last robot to join dials the others only after it has reached the base
station: the base station can see its token, and send the first plan, before those
links are up. A path published then is lost for the peers it has no link to yet, and a
peer waiting for it stalls the clock (seen: a loaded machine, 11 of 40 first puts lost).

A peer's token arrives over the same link as its subscriptions, declared before it, so
a robot that has seen a peer's token reaches it. The gate holds what the robot publishes
(all of it, in order, so nothing is reordered) until it has seen the token of every
peer of the mission not known to be gone, or until ``bound`` seconds have passed since
the first message it held; then it opens for good. It is open from the start for a
process that joins a mission under way (its first plan is not at t = 0): the peers lost
before it joined would never show a token.

Pure state: times come in as arguments; the process publishes what it returns.
"""

from __future__ import annotations

__all__ = ["StartGate"]


class StartGate:
    """State: ``peers``, the mission's other robots; ``seen`` and ``gone``, the peers
    whose token came and went; ``held``, the items waiting; ``since``, when the first
    was held; ``open``."""

    def __init__(self, me: str, robots: list[str], bound: float):
        self.peers = [r for r in robots if r != me]
        self.bound = bound
        self.seen: set[str] = set()
        self.gone: set[str] = set()
        self.held: list = []
        self.since: float | None = None
        self.open = not self.peers

    def missing(self) -> list[str]:
        """The peers it still waits for, in robot order."""
        return [r for r in self.peers if r not in self.seen and r not in self.gone]

    def on_token(self, robot: str, alive: bool) -> list:
        """A peer's token came (``alive``) or went; returns the items it releases."""
        if alive:
            self.seen.add(robot)
            self.gone.discard(robot)
        else:
            self.gone.add(robot)
        return self._release_if_ready()

    def on_plan(self, sim_time: float) -> list:
        """A plan for this robot came: one after t = 0 is of a mission under way, and the
        gate opens (returns what was held)."""
        return self._open() if sim_time > 0.0 else []

    def on_clock(self, tick: int) -> list:
        """A clock tick came: tick 0 waits for every robot's answer, so a later one before
        the gate opened is a mission under way, and the gate opens (returns what was held)."""
        return self._open() if tick > 0 else []

    def pass_through(self, items: list, now: float) -> list:
        """The items to publish now, of ``items`` and those held before."""
        if self.open:
            return list(items)
        if items and self.since is None:
            self.since = now
        self.held += items
        return self._release_if_ready()

    def due(self, now: float, say=None) -> list:
        """At ``now``: everything held, when the bound has run out (``say(note)`` is told
        whom it did not hear)."""
        if self.open or self.since is None or now - self.since < self.bound:
            return []
        if say is not None:
            say(f"no token from {self.missing()} within {self.bound:g} s of its first message (no link to them yet?); publishing what it held")
        return self._open()

    def deadline(self) -> float | None:
        """When the bound runs out (None: nothing held)."""
        return None if self.open or self.since is None else self.since + self.bound

    def wait(self, now: float, wait: float) -> float:
        """``wait`` [s], or less when the bound runs out sooner."""
        end = self.deadline()
        return wait if end is None else max(0.0, min(wait, end - now + 1e-3))

    def _release_if_ready(self) -> list:
        return self._open() if not self.missing() else []

    def _open(self) -> list:
        self.open = True
        out, self.held = self.held, []
        return out
