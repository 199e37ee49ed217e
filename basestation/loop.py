"""The mission's clock in a base-station process: the node's next tick once every robot
answered the last (with ``--pace``, no sooner than dt / pace after it), until the mission
ends; a stop signal, a stalled tick or the wall-time limit stop it.
"""

from __future__ import annotations

import time

from fleet.interrupt import StopSignals

from .config import BaseConfig
from .exits import EXIT_INTERRUPTED, MissionStop
from .inbox import Inbox
from .node import BaseStation
from .outlet import Outlet
from .standby import Replica

__all__ = ["TickLoop"]


class TickLoop:
    """Paces the node's ticks and takes in the bus between them.

    State (of one run): ``t_start`` (monotonic time the clock started: the wall-time limit
    counts from it), ``t_tick`` (of the last tick: the stall and the pace count from it, or
    from the inbox's last progress), ``last_print`` (of the last progress line). The replica
    is a standby's that took over (None in a primary): robot messages it held as early are
    acted on once their tick has come.
    """

    def __init__(self, cfg: BaseConfig, node: BaseStation, inbox: Inbox, outlet: Outlet, stop: StopSignals, out, replica: Replica | None):
        self.cfg = cfg
        self.node = node
        self.inbox = inbox
        self.outlet = outlet
        self.stop = stop
        self.out = out
        self.replica = replica
        self.t_start = 0.0
        self.t_tick = 0.0
        self.last_print = 0.0

    def run(self, t_start: float) -> None:
        """Ticks until the node is done (its mission ended or aborted); raises
        :class:`MissionStop` on a stop signal, the wall-time limit or a stall."""
        cfg, node = self.cfg, self.node
        self.t_start = self.t_tick = t_start
        self.last_print = 0.0
        while not node.done:
            self._check()
            wait = 0.05
            if cfg.pace > 0 and node.tick_complete():
                # --pace: the tick is complete and only its time is to come: wait until
                # then, not a whole 0.05 s for messages that will not come before it
                wait = max(0.0, min(wait, self.t_tick + node.dt / cfg.pace - time.monotonic()))
            self._take_in(wait)
            if node.tick_complete():
                # --pace: a tick no sooner than dt / pace after the previous one
                due = self.t_tick + node.dt / cfg.pace if cfg.pace > 0 else 0.0
                now = time.monotonic()  # (read once: read again, it could be past due, and a negative sleep raises)
                if now >= due:
                    self._tick()
                else:
                    time.sleep(min(0.01, due - now))
            if cfg.progress and (time.monotonic() - self.last_print > 1.0 or node.done):
                self.last_print = time.monotonic()
                c, n = node.connected_now()
                print(f"  t = {node.tick * node.dt:7.1f} s   goals {len(node.visited)}/{len(node.scn.goals)}   connected {c}/{n}   lost {len(node.lost)}", file=self.out, flush=True)

    def _check(self) -> None:
        cfg, node = self.cfg, self.node
        if self.stop.stopped:
            raise MissionStop("interrupted", EXIT_INTERRUPTED)
        now = time.monotonic()
        if now - self.t_start > cfg.timeout:
            raise MissionStop(f"mission ran past its {cfg.timeout:g} s wall-time limit")
        if now - max(self.t_tick, self.inbox.last_progress) > cfg.stall_timeout:
            late = sorted(i for i in node.alive if node.reported.get(i, -1) < node.tick)
            raise MissionStop(f"tick {node.tick} stalled for {cfg.stall_timeout:g} s waiting for {[f'r{i}' for i in late]}")

    def _take_in(self, wait: float) -> None:
        """What comes within ``wait`` [s], then what is queued: all of it before deciding on the tick."""
        item = self.outlet.bus.get(wait)
        if item is not None:
            self.inbox.handle(item)
            while True:
                more = self.outlet.bus.get(0.0)
                if more is None:
                    break
                self.inbox.handle(more)

    def _tick(self) -> None:
        items = self.node.next()
        self.outlet.publish(items)
        if self.replica is not None and self.replica.early:
            for kind, msg in self.replica.ready():  # (came before the primary's tick they answer, which never came)
                self.inbox.act(kind, msg)
        for kind, _, obj in items:
            if kind == "refit":
                self.outlet.log(3 if obj.get("error") else 2, obj["detail"])
        self.t_tick = time.monotonic()
