"""SIGINT and SIGTERM as a stop request, for the base-station and robot-agent processes.

:class:`StopSignals` is a context manager: while it is open the two signals set its
``stopped`` flag (a process loop polls it and ends in order: its log closed, its Zenoh
session closed) instead of raising ``KeyboardInterrupt`` somewhere in the middle; on exit
the handlers in force before are put back, however the block ends.
:class:`InterruptSignals` makes both raise ``KeyboardInterrupt`` instead (a launcher
that stops its children in order when interrupted), whatever this process inherited: a
process started in the background of a shell, or under ``nohup``, inherits SIGINT
ignored, and Python then leaves it ignored.
"""

from __future__ import annotations

import signal
from types import FrameType, TracebackType
from typing import Any

__all__ = ["StopSignals", "InterruptSignals", "STOP_SIGNALS"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignals:
    """``with StopSignals() as stop: while not stop.stopped: ...``.

    ``signum`` is the first stop signal received (None before). Signals can only be
    handled in the main thread; enter it there.
    """

    def __init__(self, signals: tuple[signal.Signals, ...] = STOP_SIGNALS) -> None:
        self.signals = signals
        self.stopped = False
        self.signum: int | None = None
        self._previous: dict[signal.Signals, Any] = {}

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.stopped = True
        if self.signum is None:
            self.signum = signum

    def __enter__(self) -> StopSignals:
        for s in self.signals:
            self._previous[s] = signal.signal(s, self._on_signal)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        previous, self._previous = self._previous, {}
        for s, handler in previous.items():
            signal.signal(s, handler)


class InterruptSignals(StopSignals):
    """``with InterruptSignals(): ...``: SIGINT and SIGTERM raise ``KeyboardInterrupt`` in
    the main thread while the block runs (even where they were ignored); the handlers in
    force before are put back on exit."""

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        super()._on_signal(signum, frame)
        raise KeyboardInterrupt
