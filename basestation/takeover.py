"""A standby base station's part of the process (``fleet basestation --standby``): it follows
the primary (its replica, :mod:`fleet_basestation.standby`, fed what the primary's node was
fed, every message recorded) until the mission ends, or the primary goes: then it takes over
under the next term and sends what the primary did not get out.
"""

from __future__ import annotations

import os
import signal
import socket
import time
from collections.abc import Callable

from fleet.interrupt import StopSignals
from fleet.scenario import Scenario
from fleet.transport import Bus

from .exits import EXIT_INTERRUPTED, MissionStop
from .fence import Fence
from .node import BaseStation
from .outlet import Outlet
from .standby import Replica
from .summary import Outcome

__all__ = ["Follower"]

_GRACE = 0.03  # [s] a standby takes in what is still in flight from the primary before it takes over


class Follower:
    """The standby's watch on the primary and its takeover.

    State: the replica; ``following`` (it has not taken over) and ``took_over``;
    ``primary_gone`` (monotonic time the primary's token went, or its process was seen to
    end: the cue) and ``gone_how``; ``primary_exited`` (SIGUSR1: the primary's process ended);
    ``robots_alive`` (the robots whose tokens this process sees while it follows);
    ``t_started`` (monotonic time it saw the mission start).
    """

    def __init__(self, node: BaseStation):
        self.node = node
        self.replica = Replica(node)
        self.following = True
        self.took_over = False
        self.primary_gone: float | None = None
        self.gone_how = ""
        self.primary_exited = False
        self.robots_alive: set[int] = set()
        self.t_started: float | None = None
        self.primary_seen = False  # the primary's token or one of its messages came
        # SIGUSR1: the primary's process is known to have ended (fleet mission saw it
        # exit), also when it never got as far as its token (killed in its start-up).
        # Installed before the log file exists: what the launcher waits for.
        signal.signal(signal.SIGUSR1, lambda *_: setattr(self, "primary_exited", True))

    def primary_went(self, how: str) -> None:
        """The cue (the first one counts): the primary's token went, or its process ended."""
        if self.primary_gone is None:
            self.primary_gone = time.monotonic()
            self.gone_how = how

    def on_robot_token(self, i: int, alive: bool) -> None:
        (self.robots_alive.add if alive else self.robots_alive.discard)(i)

    def follow(self, bus: Bus, handle: Callable, stop: StopSignals, timeout: float, out, t0: float, startup_timeout: float = 120.0) -> float | None:
        """Take in what comes until the primary ends the mission (returns the monotonic time
        it started, or ``t0`` if it never saw it start) or goes (returns None: take over).
        Raises :class:`MissionStop` on a stop signal, the wall-time limit, a late join,
        the primary's abort, or no sign of a primary within ``startup_timeout`` seconds
        (a standby started after its mission ended, or on another network)."""
        rep = self.replica
        t_start = None
        while True:
            if self.primary_exited:
                self.primary_went("fleet mission saw the primary's process end")
            if stop.stopped:
                raise MissionStop("interrupted while standing by", EXIT_INTERRUPTED)
            if time.monotonic() - t0 > timeout:
                raise MissionStop(f"the mission ran past its {timeout:g} s wall-time limit (standby)")
            if not self.primary_seen and self.primary_gone is None and time.monotonic() - t0 > startup_timeout:
                raise MissionStop(f"no primary base station of this mission was seen within {startup_timeout:g} s: nothing to stand by for "
                                  "(is the primary running, on this network and mission? a mission that has ended cannot be joined)")
            item = bus.get(0.05)
            while item is not None:
                handle(item)
                item = bus.get(0.0)
            if rep.late:
                # What the primary's node was fed before it joined is gone: it could not carry
                # the mission on exactly, so it does not pretend to stand by.
                raise MissionStop("this standby joined after the mission started: it cannot take over (start it before the mission: "
                                  "fleet basestation --expect-standby makes the primary wait for it)")
            if rep.started and t_start is None:
                t_start = self.t_started = time.monotonic()
                print(f"base station: standby: the mission started; following the primary (term {rep.term})", file=out, flush=True)
            if rep.ended == "aborted":
                raise MissionStop("the primary aborted the mission (see its log); the standby does not take over an aborted mission")
            if rep.ended == "done":
                return t_start or t0
            if self.primary_gone is not None and time.monotonic() - self.primary_gone >= _GRACE:
                return None

    def followed_to_end(self, t_start: float, scn: Scenario, outlet: Outlet, fence: Fence, out) -> Outcome:
        """The primary ended the mission: its result, with the replica's, into the log."""
        node, rep = self.node, self.replica
        wall = time.monotonic() - t_start
        outcome = Outcome.of(node, scn, wall)
        m = outcome.metrics
        outlet.log(2, f"standby: the primary ended the mission; replica diverged {rep.diverged} times; mission done: {m.as_dict()}")
        outlet.rec.add_metadata("fleet.result", {k: str(v) for k, v in m.as_dict().items()} | {"wall_s": f"{wall:.3f}", "startup_s": "0.000", "invalid_messages": str(node.invalid),
                                                                                            "term": str(rep.term), "stale_messages": str(fence.stale),
                                                                                            "replica_diverged": str(rep.diverged)})
        print(f"base station: standby: the primary ended the mission (replica diverged {rep.diverged} times)", file=out, flush=True)
        return outcome

    def take_over(self, outlet: Outlet, fence: Fence, out) -> None:
        """The primary went: this process becomes the primary under the next term, serves the
        scenario, sends what the primary did not get out and squares the robots with its own
        view of their tokens. The caller drives the clock on."""
        node, rep = self.node, self.replica
        assert self.primary_gone is not None
        gone_for = time.monotonic() - self.primary_gone
        since_last = (time.time_ns() - rep.last_primary_ns) / 1e9 if rep.last_primary_ns else float("nan")
        self.following = False
        self.took_over = True
        outlet.sent_already = rep.already_sent
        fence.term = rep.term + 1
        outlet.serve()
        t = max(node.tick, 0) * node.dt
        who = f"standby {socket.gethostname()}:{os.getpid()}"
        detail = f"{who} took over as the base station under term {fence.term} at t = {t:g} s (tick {node.tick}), {gone_for:.3f} s after {self.gone_how}"
        detail += f", {since_last:.3f} s after its last message" if rep.last_primary_ns else " (the primary had not started the mission)"
        if rep.diverged:
            detail += f"; its replica diverged {rep.diverged} times from the primary ({rep.divergence[0]})"
        outlet.publish([("event", None, node.event("takeover", None, [], detail))])
        outlet.log(3, detail)
        print(f"base station: {detail}", file=out, flush=True)
        outlet.publish(rep.takeover_items())
        # What its own view says of the robots from here on (a robot lost in the gap).
        for i in sorted(node.alive - self.robots_alive):
            items = node.on_gone(i)
            for _, _, ev in items:
                outlet.log(3, ev["detail"])
            outlet.publish(items)
        for i in sorted(self.robots_alive & set(node.lost)):
            outlet.publish(node.on_alive(i))
