"""Term fencing of the base station's messages (docs/contracts.md, "Terms").

Every message a base station publishes under ``fleet/<mission>/base/...`` carries its
``term``: 1 for the mission's first primary, one more at each takeover by a standby
(``fleet basestation --standby``). A receiver obeys only the highest term it has seen:
a message of a lower term comes from a base station that has been replaced (a primary
that was hung or cut off and came back) and is dropped and counted, never obeyed. A
base station that sees a higher term than its own steps down.

Pure bookkeeping over message dicts, no I/O: the robot agent and the base-station
process both wrap it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["BASE_KINDS", "FIRST_TERM", "Fence", "term_of"]

BASE_KINDS = frozenset(("plan", "clock", "event", "scenario", "refit"))
"""The message kinds a base station publishes (``fleet/<mission>/base/...``): the fenced ones."""
FIRST_TERM = 1
"""The term of a mission's first primary, and of a message without a ``term`` (older logs)."""


def term_of(msg: Mapping[str, Any]) -> int:
    """The term of a base-station message dict (``FIRST_TERM`` when it has none)."""
    t = msg.get("term")
    return FIRST_TERM if t is None else int(t)


@dataclass
class Fence:
    """What one receiver knows of the terms: the highest seen and what it dropped.

    ``admit(msg)`` says whether to obey a base-station message: False for one of a lower
    term than the highest seen (counted in ``stale``, the first one also in ``first_stale``
    for a single log line); True otherwise, raising ``term`` when the message's is higher
    (``raised`` counts how often: each is a takeover seen).
    """

    term: int = FIRST_TERM
    stale: int = 0
    raised: int = 0
    first_stale: tuple[int, int] | None = None  # (its term, the term then) of the first stale message

    def admit(self, msg: Mapping[str, Any]) -> bool:
        t = term_of(msg)
        if t < self.term:
            self.stale += 1
            if self.first_stale is None:
                self.first_stale = (t, self.term)
            return False
        if t > self.term:
            self.term = t
            self.raised += 1
        return True
