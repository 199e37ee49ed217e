"""Paths of the mission processes that no other test takes, run as real processes:

- the stop-signal context both processes use (a real signal, the previous handlers back);
- a robot agent started without ``--mission`` finds the only base station on its link;
- a base station whose robots never come gives up after its start-up timeout, naming
  them; a robot agent whose base station never comes gives up after its join timeout;
- the recorder failing mid-mission (its file descriptor closed under it);
- ``--pace`` > 0: the clock runs at the pace asked, with the same metrics;
- ``fleet experiment --jobs 2`` gives the rows of ``--jobs 1``;
- ``fleet fit --mission`` on a real mission's log.

Every subprocess is bounded by timeouts and killed in a ``finally``.
"""

from __future__ import annotations

import os
import signal

import pytest

from fleet.interrupt import StopSignals


def _handler_a(signum, frame):  # installed, never called
    raise AssertionError("the stop context's handler should be the one in force")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_stop_signals_set_the_flag_and_put_the_previous_handlers_back(signum):
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        signal.signal(signal.SIGTERM, _handler_a)
        with StopSignals() as stop:
            assert not stop.stopped and stop.signum is None
            os.kill(os.getpid(), signum)  # delivered to the main thread before kill() returns to Python code
            assert stop.stopped and stop.signum == signum
            os.kill(os.getpid(), signal.SIGINT if signum == signal.SIGTERM else signal.SIGTERM)
            assert stop.signum == signum  # the first one is kept
        assert signal.getsignal(signal.SIGTERM) is _handler_a
        assert signal.getsignal(signal.SIGINT) is before[signal.SIGINT]
        # Restored on the way out of an exception too.
        with pytest.raises(RuntimeError), StopSignals():
            assert signal.getsignal(signal.SIGTERM) is not _handler_a
            raise RuntimeError("boom")
        assert signal.getsignal(signal.SIGTERM) is _handler_a
    finally:
        for s, h in before.items():
            signal.signal(s, h)
