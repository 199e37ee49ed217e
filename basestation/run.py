"""The base-station process: wires :class:`fleet_basestation.node.BaseStation` to Zenoh and to
the MCAP recorder. ``run(config)`` is the whole process; ``__main__`` parses arguments.

:class:`BaseStationProcess` is the coordinator; its parts, each with one job:
:class:`~fleet_basestation.outlet.Outlet` (what it publishes and logs),
:class:`~fleet_basestation.inbox.Inbox` (what comes in, routed),
:class:`~fleet_basestation.loop.TickLoop` (the paced clock),
:class:`~fleet_basestation.fence.Fence` (its term, the other base stations'),
:class:`~fleet_basestation.takeover.Follower` (a standby's following and takeover),
:func:`~fleet_basestation.summary.print_summary` (the terminal's account). The exit
statuses are :mod:`fleet_basestation.exits`'.
"""

from __future__ import annotations

import io
import sys
import threading
import time
from pathlib import Path

import yaml

from fleet.interrupt import StopSignals
from fleet.live import live_view, tee
from fleet.messages import STANDBY, key_for
from fleet.names import mission_name
from fleet.planning import preload
from fleet.recording import LogError, Recorder
from fleet.ros2.rmw_zenoh import ros2_live
from fleet.scenario import load_scenario, scenario_to_dict
from fleet.transport import Bus

from .config import BaseConfig
from .exits import EXIT_ABORTED, EXIT_CODES, EXIT_INTERRUPTED, EXIT_OK, EXIT_STEPPED_DOWN, EXIT_UNVISITED, MissionStop, SteppedDown
from .fence import Fence
from .inbox import Inbox
from .loop import TickLoop
from .node import BaseStation
from .outlet import DIE_ENV, Outlet, die_hook_from_env
from .summary import Outcome, print_summary
from .takeover import Follower

__all__ = ["BaseConfig", "BaseStationProcess", "run", "EXIT_OK", "EXIT_ABORTED", "EXIT_UNVISITED", "EXIT_INTERRUPTED", "EXIT_STEPPED_DOWN", "EXIT_CODES", "DIE_ENV"]

_LIVE_WHAT = {False: "the mission", True: "the mission from the standby (it goes on after a takeover)"}  # --foxglove


class BaseStationProcess:
    """One run of the base-station process.

    State: the configuration, the scenario, the :class:`BaseStation` node, the stop flag
    (SIGINT / SIGTERM), the fence (its term) and, in a standby, the follower; while the
    mission runs, the outlet (the Zenoh bus and the recorder, teed to the live views) and
    the inbox (what comes in). :meth:`run` is the whole process.
    """

    def __init__(self, cfg: BaseConfig, out=sys.stdout):
        self.cfg = cfg
        self.out = out
        self.scn = load_scenario(cfg.scenario)
        self.mission = cfg.mission or mission_name(self.scn.name)  # 'office.a' -> 'office-a', as fleet basestation names it
        self.log_path = Path(cfg.log) if cfg.log else Path("logs") / f"{self.mission}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self.node = BaseStation(self.scn, cfg.algorithm, self.mission, cfg.seed, cfg.dt, refit=cfg.refit)
        self.stop = StopSignals()
        self.fence = Fence(cfg.term)
        # (a standby: installs its SIGUSR1 handler before the log file exists, what the launcher waits for)
        self.follower = Follower(self.node) if cfg.standby else None
        self.die_hook = die_hook_from_env(cfg.standby)  # ($FLEET_TEST_DIE: a test hook; never set outside tests)
        self.outlet: Outlet | None = None  # once the log and the bus are open
        self.inbox: Inbox | None = None

    # ------------------------------------------------------------------ the process

    def run(self) -> int:
        cfg = self.cfg
        status = EXIT_OK
        outcome = None
        with self.stop:
            try:
                with live_view(cfg.foxglove, self.out, what=_LIVE_WHAT[cfg.standby]) as live, ros2_live(cfg.ros2, self.out, name="fleet_base") as ros2, \
                        Recorder(self.log_path) as rec, Bus(cfg.transport) as bus:
                    # the live views (if any) are fed every message the log gets
                    self.outlet = outlet = Outlet(self.mission, self.node, bus, rec, tee(tee(rec, live), ros2), self.log_path, self.fence, self.die_hook)
                    self.inbox = Inbox(self.node, outlet, self.fence, self.follower)
                    self._open()
                    # The planners' lazy imports while the robots start (or a standby follows:
                    # a takeover plans at once), not on the first plan's time.
                    threading.Thread(target=preload, name="preload", daemon=True).start()
                    try:
                        outcome = self._stand_by() if cfg.standby else self._drive(self._start_up())
                    except MissionStop as e:
                        if self.node.aborted is None:
                            self.aborted_in_log(str(e))
                        raise
                    except LogError:
                        if self.node.aborted is None:
                            self.aborted_in_log(outlet.recording_failed())  # to the robots and a live view; the log takes no more
                        raise
            except SteppedDown as e:
                print(f"base station: stepped down: {e}", file=sys.stderr, flush=True)
                status = EXIT_STEPPED_DOWN
            except MissionStop as e:
                print(f"base station: mission aborted: {e}", file=sys.stderr, flush=True)
                status = e.code
            except LogError:
                if self.outlet is None:
                    raise  # the log could not be created: nothing started
                # Writing the log failed mid-mission (disk full, the file size limit): the
                # mission stops, as it could not be replayed or checked without its log.
                print(f"base station: mission aborted: {self.outlet.recording_failed()}", file=sys.stderr, flush=True)
                status = EXIT_ABORTED
                outcome = None
        if outcome is not None:
            followed = self.follower is not None and not self.follower.took_over
            out = io.StringIO() if followed else self.out  # (a standby that followed to the end: the primary printed the mission's account)
            status = print_summary(outcome, self.node, self.scn, self.mission, cfg.algorithm, cfg.refit is not None, out)
        print(f"log: {self.log_path}", file=self.out, flush=True)
        return status

    def _open(self) -> None:
        """The log's metadata, the subscriptions, the scenario (queryable and put), the token
        (a standby: its own token, and nothing published)."""
        node, mission, outlet = self.node, self.mission, self.outlet
        bus = outlet.bus
        outlet.rec.add_metadata(
            "fleet.scenario",
            {"yaml": yaml.safe_dump(scenario_to_dict(self.scn), sort_keys=False), "mission": mission, "algorithm": self.cfg.algorithm, "seed": str(self.cfg.seed)},
        )
        pfx = f"fleet/{mission}/"
        scen = outlet.scenario()  # (a standby's: of term 1, the bytes the primary's is)
        bus.subscribe(pfx + "robot/**")
        bus.subscribe(pfx + "base/**", remote_only=True)  # another base station's: a higher term, or the primary a standby follows
        bus.watch_liveliness(pfx + "alive/*")
        outlet.record(key_for(mission, "scenario"), "fleet.Scenario", scen, time.time_ns())
        if self.cfg.standby:
            bus.token(key_for(mission, "alive", STANDBY))
            print(f"base station: standby of mission {mission}, {node.n} robots, {self.cfg.algorithm}, log {self.log_path}", file=self.out, flush=True)
        else:
            outlet.serve()
            bus.put(key_for(mission, "scenario"), scen)
            print(f"base station: mission {mission}, {node.n} robots expected, {self.cfg.algorithm}, log {self.log_path}", file=self.out, flush=True)
        self.inbox.last_progress = time.monotonic()

    def _start_up(self) -> float:
        """Until every robot is alive (its subscriptions are declared before its token);
        returns the wall time it took."""
        node = self.node
        t0 = time.monotonic()
        while len(node.alive) < node.n or (self.cfg.expect_standby and not self.fence.standby_seen):
            if self.stop.stopped:
                raise MissionStop("interrupted during start-up", EXIT_INTERRUPTED)
            if time.monotonic() - t0 > self.cfg.startup_timeout:
                missing = sorted(set(range(node.n)) - node.alive)
                if not missing:
                    raise MissionStop(f"the standby base station (--expect-standby) did not join within {self.cfg.startup_timeout:g} s")
                raise MissionStop(f"robots {[f'r{i}' for i in missing]} did not join within {self.cfg.startup_timeout:g} s")
            item = self.outlet.bus.get(0.2)
            if item is not None:
                self.inbox.handle(item)
        startup = time.monotonic() - t0
        print(f"base station: all {node.n} robots joined in {startup:.1f} s", file=self.out, flush=True)
        return startup

    def _drive(self, startup: float, resume: bool = False, t_start: float | None = None) -> Outcome:
        """The first plan (unless ``resume``: a standby that took over goes on from its
        replica's state), then the clock to the mission's end; its result into the log."""
        node, outlet = self.node, self.outlet
        if not resume:
            outlet.publish([("event", None, node.event("mission_start", None, [], f"{node.n} robots, {len(self.scn.goals)} goals"))])
            outlet.publish(node.plan_round("initial plan"))
            outlet.publish(node.next())
        t_start = time.monotonic() if t_start is None else t_start
        replica = self.follower.replica if self.follower is not None else None
        TickLoop(self.cfg, node, self.inbox, outlet, self.stop, self.out, replica).run(t_start)
        if node.aborted is not None:  # its mission_aborted event is out already
            outlet.log(4, f"mission aborted: {node.aborted}")
            raise MissionStop(node.aborted)
        wall = time.monotonic() - t_start
        outcome = Outcome.of(node, self.scn, wall)
        m = outcome.metrics
        outlet.log(2, f"mission done: {m.as_dict()}")
        outlet.rec.add_metadata("fleet.result", {k: str(v) for k, v in m.as_dict().items()} | {"wall_s": f"{wall:.3f}", "startup_s": f"{startup:.3f}", "invalid_messages": str(node.invalid),
                                                                                            "term": str(self.fence.term), "stale_messages": str(self.fence.stale)})
        return outcome

    def _stand_by(self) -> Outcome:
        """Follow the primary until the mission ends, or its token goes: then take over and
        drive the clock on (start the mission, if the primary went before it started)."""
        sb = self.follower
        t0 = time.monotonic()
        t_start = sb.follow(self.outlet.bus, self.inbox.handle, self.stop, self.cfg.timeout, self.out, t0, self.cfg.startup_timeout)
        if t_start is not None:
            return sb.followed_to_end(t_start, self.scn, self.outlet, self.fence, self.out)
        sb.take_over(self.outlet, self.fence, self.out)
        self.inbox.last_progress = time.monotonic()
        if not sb.replica.started:
            # The primary went before the mission started: this one starts it.
            self.node.alive = set(sb.robots_alive)
            return self._drive(self._start_up())
        return self._drive(time.monotonic() - t0, resume=True, t_start=sb.t_started)

    def aborted_in_log(self, why: str) -> None:
        node = self.node
        try:
            self.outlet.publish([("event", None, node.event("mission_aborted", None, sorted(set(range(len(self.scn.goals))) - node.visited), why))])
            self.outlet.log(4, f"mission aborted: {why}")
        except Exception:
            pass  # the transport may be gone: the stderr line still says it


def run(cfg: BaseConfig, out=sys.stdout) -> int:
    """The base-station process: :meth:`BaseStationProcess.run`."""
    return BaseStationProcess(cfg, out).run()
