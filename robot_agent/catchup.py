"""A robot's wait for its peers' paths, and the catch-up query that shortens it.

A CA-FMM leg is planned once the peers' legs before it (the plan's priority order) are
heard. A robot that missed some of those paths — it joined late, it restarted
mid-round, a path was lost on the way — used to wait ``--peer-wait`` and then plan
without them, so its leg differed from the offline planner's. Now every robot answers
queries on its own ``robot/<me>/path`` key with the paths it published for its latest
plan, and a robot whose leg has waited :data:`QUERY_AFTER` without a peer's path asks
its peers for theirs, once a plan: those of the plan it is in that it has not heard come
through the same checks as a sample. ``--peer-wait`` still bounds the wait when no peer
has the path (a path published after the query comes by the subscription, as before).
A query costs a round trip and one reply a peer's leg.

:class:`PeerWait` is pure state; the process (``run.RobotProcess``) does the Zenoh calls.
"""

from __future__ import annotations

__all__ = ["PeerWait", "QUERY_AFTER", "QUERY_TIMEOUT"]

QUERY_AFTER = 0.5  # [s] a leg waits this long (or half --peer-wait, if less) before it asks
QUERY_TIMEOUT = 1.0  # [s] for the peers' replies (they come within a round trip)


class PeerWait:
    """Since when the robot's plan waits for peers' paths (``since``, wall seconds, None
    while it does not), the bound (``limit``, --peer-wait), the query's schedule
    (``asked``: the last plan asked for) and the paths this robot
    published for its latest plan (``mine``: leg -> payload; replaced, never mutated, as
    Zenoh's thread reads it to answer queries)."""

    def __init__(self, limit: float) -> None:
        self.limit = limit
        self.ask_after = min(QUERY_AFTER, limit / 2)  # [s] of the wait before it asks
        self.since: float | None = None
        self.asked = -1
        self.mine: dict[int, bytes] = {}
        self._seq = -1

    def update(self, waiting: bool, now: float) -> None:
        """The plan waits (``waiting``) at ``now``, or no longer does."""
        self.since = (now if self.since is None else self.since) if waiting else None

    def restart(self, waiting: bool, now: float) -> None:
        """A plan or a peer's path came: the wait (the bound is on silence) starts anew."""
        self.since = now if waiting else None

    def over(self, now: float) -> bool:
        """The wait has run past --peer-wait: plan with the paths it has."""
        return self.since is not None and now - self.since > self.limit

    def waited(self, now: float) -> float:
        return 0.0 if self.since is None else now - self.since

    def ask(self, seq: int, lacks: list[int], now: float) -> bool:
        """Time to query the peers for the paths of plan ``seq`` (it ``lacks`` some): once a plan."""
        if self.since is None or not lacks or seq <= self.asked or now - self.since < self.ask_after:
            return False
        self.asked = seq
        return True

    def deadline(self, now: float, wait: float) -> float:
        """``wait`` [s], cut to wake up when the bound or the query is due."""
        if self.since is None:
            return wait
        due = [self.since + self.limit - now + 1e-3]
        if now - self.since < self.ask_after:
            due.append(self.since + self.ask_after - now + 1e-3)
        return max(0.0, min([wait, *due]))

    def sent(self, seq: int, leg: int, payload: bytes) -> None:
        """This robot published leg ``leg`` of plan ``seq``: what it answers from now on."""
        if seq > self._seq:
            self._seq, self.mine = seq, {}
        if seq == self._seq:
            self.mine = {**self.mine, leg: payload}

    def answer(self) -> list[bytes]:
        """The replies to a peer's query (called in Zenoh's thread: reads prepared bytes)."""
        return list(self.mine.values())
