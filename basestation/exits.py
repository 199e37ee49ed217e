"""How a base-station process ends: its exit statuses (those of ``fleet basestation`` and of
``fleet mission``, which returns the base station's) and the two exceptions that end a run
with one. :mod:`fleet_basestation.run` re-exports the statuses, where the command line and
the launcher find them.
"""

from __future__ import annotations

__all__ = ["EXIT_OK", "EXIT_ABORTED", "EXIT_UNVISITED", "EXIT_INTERRUPTED", "EXIT_STEPPED_DOWN", "EXIT_CODES", "MissionStop", "SteppedDown"]

# A robot agent has its own: 3 no mission found, 4 base station lost.
EXIT_OK = 0  # the mission ended with every goal visited
EXIT_ABORTED = 1  # aborted: robots never came, a stalled tick, the wall-time limit, a base-station error (the log failing too)
EXIT_UNVISITED = 5  # the mission ended with goals unvisited (no robot left can serve them connected, or walls shut them off)
EXIT_STEPPED_DOWN = 6  # a base station of a higher term took over (fencing): this one stepped down, publishing nothing more
EXIT_INTERRUPTED = 130  # Ctrl-C (SIGINT) or SIGTERM
EXIT_CODES = {EXIT_OK: "every goal visited", EXIT_ABORTED: "aborted (robots did not join, a stall, the wall-time limit, a base-station error)",
              2: "usage error (bad arguments or input file)", EXIT_UNVISITED: "ended with goals unvisited (the output and the log name them and say why)",
              EXIT_STEPPED_DOWN: "stepped down: a standby took over under a higher term (this base station was hung or cut off)",
              EXIT_INTERRUPTED: "interrupted (Ctrl-C)"}


class SteppedDown(Exception):
    """A base station of a higher term is publishing: this one must stop at once."""


class MissionStop(Exception):
    """The mission ends before its end (a stop signal, a stall, a limit, what the primary
    did): ``code`` is the process's exit status."""

    def __init__(self, why: str, code: int = EXIT_ABORTED):
        super().__init__(why)
        self.code = code
