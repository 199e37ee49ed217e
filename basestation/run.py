"""The base-station process: wires :class:`fleet_basestation.node.BaseStation` to Zenoh and to
the MCAP recorder. ``run(config)`` is the whole process; ``__main__`` parses arguments.
"""

from __future__ import annotations

import io
import os
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from fleet.errors import FleetError
from fleet.fencing import term_of
from fleet.interrupt import StopSignals
from fleet.live import live_view, tee
from fleet.messages import STANDBY, MessageError, decode, encode, key_for, parse_key, schema_for_kind
from fleet.metrics import MissionMetrics
from fleet.names import mission_name
from fleet.recording import LogError, Recorder
from fleet.refit import RefitConfig
from fleet.ros2.rmw_zenoh import Ros2Config, ros2_live
from fleet.scenario import load_scenario, scenario_to_dict
from fleet.transport import Bus, TransportConfig

from .node import DT, BaseStation, _index
from .standby import Replica

__all__ = ["BaseConfig", "BaseStationProcess", "run", "EXIT_OK", "EXIT_ABORTED", "EXIT_UNVISITED", "EXIT_INTERRUPTED", "EXIT_STEPPED_DOWN", "EXIT_CODES"]

# The exit status of `fleet basestation` and of `fleet mission` (which returns the base
# station's). A robot agent has its own: 3 no mission found, 4 base station lost.
EXIT_OK = 0  # the mission ended with every goal visited
EXIT_ABORTED = 1  # aborted: robots never came, a stalled tick, the wall-time limit, a base-station error (the log failing too)
EXIT_UNVISITED = 5  # the mission ended with goals unvisited (no robot left can serve them connected, or walls shut them off)
EXIT_STEPPED_DOWN = 6  # a base station of a higher term took over (fencing): this one stepped down, publishing nothing more
EXIT_INTERRUPTED = 130  # Ctrl-C (SIGINT) or SIGTERM
EXIT_CODES = {EXIT_OK: "every goal visited", EXIT_ABORTED: "aborted (robots did not join, a stall, the wall-time limit, a base-station error)",
              2: "usage error (bad arguments or input file)", EXIT_UNVISITED: "ended with goals unvisited (the output and the log name them and say why)",
              EXIT_STEPPED_DOWN: "stepped down: a standby took over under a higher term (this base station was hung or cut off)",
              EXIT_INTERRUPTED: "interrupted (Ctrl-C)"}


@dataclass(frozen=True)
class BaseConfig:
    scenario: str
    algorithm: str = "dpa-fmm"
    mission: str | None = None
    transport: TransportConfig = field(default_factory=TransportConfig)
    log: str | None = None
    seed: int = 0
    dt: float = DT
    startup_timeout: float = 120.0  # [s] wall time to wait for every robot
    stall_timeout: float = 30.0  # [s] wall time without a pose or path from any robot before the mission is aborted
    timeout: float = 3600.0  # [s] wall time of the whole mission
    progress: bool = True
    pace: float = 0.0  # simulated seconds per wall-clock second; 0: as fast as the robots go
    foxglove: tuple[str, int] | None = None  # (host, port) of a live view, fed what the log gets
    refit: RefitConfig | None = None  # --refit: refit the signal model to the robots' RSS, replan when it breaks the plan
    ros2: Ros2Config | None = None  # --ros2: the mission's ROS 2 view (rmw_zenoh format), fed what the log gets
    standby: bool = False  # --standby: follow the primary base station, take over when its token goes
    expect_standby: bool = False  # --expect-standby: the start-up also waits for a standby's token
    term: int = 1  # this base station's term (fleet.fencing); a standby takes the primary's + 1


_GRACE = 0.03  # [s] a standby takes in what is still in flight from the primary before it takes over
_LIVE_WHAT = {False: "the mission", True: "the mission from the standby (it goes on after a takeover)"}  # --foxglove
DIE_ENV = "FLEET_TEST_DIE"  # test hook: "tick=T,after=J" or "seq=S,after=J" (BaseStationProcess._maybe_die)


class _SteppedDown(Exception):
    """A base station of a higher term is publishing: this one must stop at once."""


class _Stop(Exception):
    def __init__(self, why: str, code: int = EXIT_ABORTED):
        super().__init__(why)
        self.code = code


def refit_summary(refits: list, prior, world=None) -> str:
    """What --refit did, for the terminal: refits, replans, the last model next to the prior
    (and the world's, when the scenario gives it)."""
    ok = [r for r in refits if not r.get("error")]
    lines = [f"refits: {len(refits)} ({len(refits) - len(ok)} failed), replans they triggered: {sum(1 for r in ok if r['replan'])}"]
    if ok:
        last = ok[-1]
        lines.append(f"  last fit at t = {last['sim_time']:g} s, {last['samples']} samples ({last['samples_los']} LoS, {last['samples_nlos']} NLoS):")
        for k in ("l0_db", "n_los", "n_nlos", "wall_db", "glass_db", "sigma2_los", "sigma2_nlos"):
            se = last["stderr"].get(k)
            w = f"   world {getattr(world, k):8.3f}" if world is not None else ""
            lines.append(f"    {k:<12} {last['params'][k]:8.3f} {f'+- {se:.3f}' if se is not None else '(prior)':>10}   prior {getattr(prior, k):8.3f}{w}")
    return "\n".join(lines)


@dataclass(frozen=True)
class _Outcome:
    """A mission that ran to its end (every goal visited or not)."""

    metrics: MissionMetrics
    metrics_prior: MissionMetrics | None  # the same plan judged under the prior, when the world's radio differs
    wall: float  # [s] from the first plan to the end


class BaseStationProcess:
    """One run of the base-station process.

    State: the configuration, the scenario and the :class:`BaseStation` node; while the
    mission runs, the recorder (teed to the live view), the Zenoh bus, the stop flag
    (SIGINT / SIGTERM) and the wall time of the last pose or path from a robot (what
    ``--stall-timeout`` counts from). :meth:`run` is the whole process.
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
        self.recorder: Recorder | None = None  # the log, once it is open
        self.rec = None  # the recorder teed to the live view, what every message goes to
        self.bus: Bus | None = None
        self.last_progress = 0.0  # [s] monotonic time of the last pose or path from a robot
        self.term = cfg.term  # fencing: every message it publishes carries it
        self.stale = 0  # base-station messages of a lower term it ignored (an old primary's)
        self.standby_seen = False  # a standby's token is up
        self.had_standby = False  # a standby's token was up once (a primary alone with it gone and every robot gone is cut off)
        self.following = cfg.standby  # a standby that has not taken over
        self.replica = Replica(self.node) if cfg.standby else None
        self.primary_gone: float | None = None  # monotonic time the primary's token went (a standby's cue)
        self.robots_alive: set[int] = set()  # (while following) the robots whose tokens this process sees
        self.took_over = False
        self.primary_exited = False  # (a standby) SIGUSR1: the primary's process ended
        self.gone_how = ""  # how the standby learnt the primary was gone
        self.t_started: float | None = None  # (a standby) monotonic time it saw the mission start
        if cfg.standby:
            # SIGUSR1: the primary's process is known to have ended (fleet mission saw it
            # exit), also when it never got as far as its token (killed in its start-up).
            # Installed before the log file exists: what the launcher waits for.
            signal.signal(signal.SIGUSR1, lambda *_: setattr(self, "primary_exited", True))
        # ($FLEET_TEST_DIE: a test hook, see _maybe_die; never set outside tests)
        hook = os.environ.get(DIE_ENV, "") if not cfg.standby else ""
        self.die_hook = {k: int(v) for k, v in (kv.split("=") for kv in hook.split(","))} if hook else None

    # ------------------------------------------------------------------ the process

    def run(self) -> int:
        cfg = self.cfg
        status = EXIT_OK
        outcome = None
        with self.stop:
            try:
                with live_view(cfg.foxglove, self.out, what=_LIVE_WHAT[cfg.standby]) as live, ros2_live(cfg.ros2, self.out, name="fleet_base") as ros2, \
                        Recorder(self.log_path) as rec, Bus(cfg.transport) as bus:
                    self.recorder = rec
                    self.rec = tee(tee(rec, live), ros2)  # the live views (if any) are fed every message the log gets
                    self.bus = bus
                    self._open()
                    try:
                        if cfg.standby:
                            outcome = self._stand_by()
                        else:
                            startup = self._start_up()
                            outcome = self._drive(startup)
                    except _Stop as e:
                        if self.node.aborted is None:
                            self.aborted_in_log(str(e))
                        raise
                    except LogError:
                        if self.node.aborted is None:
                            self.aborted_in_log(self._recording_failed())  # to the robots and a live view; the log takes no more
                        raise
            except _SteppedDown as e:
                print(f"base station: stepped down: {e}", file=sys.stderr, flush=True)
                status = EXIT_STEPPED_DOWN
            except _Stop as e:
                print(f"base station: mission aborted: {e}", file=sys.stderr, flush=True)
                status = e.code
            except LogError:
                if self.recorder is None:
                    raise  # the log could not be created: nothing started
                # Writing the log failed mid-mission (disk full, the file size limit): the
                # mission stops, as it could not be replayed or checked without its log.
                print(f"base station: mission aborted: {self._recording_failed()}", file=sys.stderr, flush=True)
                status = EXIT_ABORTED
                outcome = None
        if outcome is not None:
            if self.cfg.standby and not self.took_over:
                out, self.out = self.out, io.StringIO()  # the primary printed the mission's account
                status = self._report(outcome)
                self.out = out
            else:
                status = self._report(outcome)
        print(f"log: {self.log_path}", file=self.out, flush=True)
        return status

    def _open(self) -> None:
        """The log's metadata, the subscriptions, the scenario (queryable and put), the token
        (a standby: its own token, and nothing published)."""
        node, mission, bus, rec = self.node, self.mission, self.bus, self.rec
        rec.add_metadata(
            "fleet.scenario",
            {"yaml": yaml.safe_dump(scenario_to_dict(self.scn), sort_keys=False), "mission": mission, "algorithm": self.cfg.algorithm, "seed": str(self.cfg.seed)},
        )
        pfx = f"fleet/{mission}/"
        scen = self._scenario_bytes()  # (a standby's: of term 1, the bytes the primary's is)
        bus.subscribe(pfx + "robot/**")
        bus.subscribe(pfx + "base/**", remote_only=True)  # another base station's: a higher term, or the primary a standby follows
        bus.watch_liveliness(pfx + "alive/*")
        rec.write(key_for(mission, "scenario"), "fleet.Scenario", scen, time.time_ns())
        if self.cfg.standby:
            bus.token(key_for(mission, "alive", STANDBY))
            print(f"base station: standby of mission {mission}, {node.n} robots, {self.cfg.algorithm}, log {self.log_path}", file=self.out, flush=True)
        else:
            self._serve()
            bus.put(key_for(mission, "scenario"), scen)
            print(f"base station: mission {mission}, {node.n} robots expected, {self.cfg.algorithm}, log {self.log_path}", file=self.out, flush=True)
        self.last_progress = time.monotonic()

    def _scenario_bytes(self) -> bytes:
        return encode("fleet.Scenario", {**self.node.scenario_msg(), "term": self.term})

    def _serve(self) -> None:
        """What an active base station offers: the scenario to late joiners, its token."""
        scen = self._scenario_bytes()
        self.bus.queryable(key_for(self.mission, "scenario"), lambda: scen)
        self.bus.token(key_for(self.mission, "alive"))

    def _start_up(self) -> float:
        """Until every robot is alive (its subscriptions are declared before its token);
        returns the wall time it took."""
        node = self.node
        t0 = time.monotonic()
        while len(node.alive) < node.n or (self.cfg.expect_standby and not self.standby_seen):
            if self.stop.stopped:
                raise _Stop("interrupted during start-up", EXIT_INTERRUPTED)
            if time.monotonic() - t0 > self.cfg.startup_timeout:
                missing = sorted(set(range(node.n)) - node.alive)
                if not missing:
                    raise _Stop(f"the standby base station (--expect-standby) did not join within {self.cfg.startup_timeout:g} s")
                raise _Stop(f"robots {[f'r{i}' for i in missing]} did not join within {self.cfg.startup_timeout:g} s")
            item = self.bus.get(0.2)
            if item is not None:
                self.handle(item)
        startup = time.monotonic() - t0
        print(f"base station: all {node.n} robots joined in {startup:.1f} s", file=self.out, flush=True)
        return startup

    def _drive(self, startup: float, resume: bool = False, t_start: float | None = None) -> _Outcome:
        """The first plan (unless ``resume``: a standby that took over goes on from its
        replica's state), then the clock to the mission's end; its result into the log."""
        cfg, node, scn, bus = self.cfg, self.node, self.scn, self.bus
        if not resume:
            self.publish([("event", None, node.event("mission_start", None, [], f"{node.n} robots, {len(scn.goals)} goals"))])
            self.publish(node.plan_round("initial plan"))
            self.publish(node.next())
        t_start = time.monotonic() if t_start is None else t_start
        t_tick = t_start
        last_print = 0.0
        while not node.done:
            if self.stop.stopped:
                raise _Stop("interrupted", EXIT_INTERRUPTED)
            now = time.monotonic()
            if now - t_start > cfg.timeout:
                raise _Stop(f"mission ran past its {cfg.timeout:g} s wall-time limit")
            if now - max(t_tick, self.last_progress) > cfg.stall_timeout:
                late = sorted(i for i in node.alive if node.reported.get(i, -1) < node.tick)
                raise _Stop(f"tick {node.tick} stalled for {cfg.stall_timeout:g} s waiting for {[f'r{i}' for i in late]}")
            wait = 0.05
            if cfg.pace > 0 and node.tick_complete():
                # --pace: the tick is complete and only its time is to come: wait until
                # then, not a whole 0.05 s for messages that will not come before it
                wait = max(0.0, min(wait, t_tick + node.dt / cfg.pace - time.monotonic()))
            item = bus.get(wait)
            if item is not None:
                self.handle(item)
                # Drain what is queued before deciding on the tick.
                while True:
                    more = bus.get(0.0)
                    if more is None:
                        break
                    self.handle(more)
            if node.tick_complete():
                # --pace: a tick no sooner than dt / pace after the previous one
                due = t_tick + node.dt / cfg.pace if cfg.pace > 0 else 0.0
                if time.monotonic() >= due:
                    items = node.next()
                    self.publish(items)
                    if self.replica is not None and self.replica.early:
                        for kind, msg in self.replica.ready():  # (came before the primary's tick they answer, which never came)
                            self._act(kind, msg)
                    for kind, _, obj in items:
                        if kind == "refit":
                            self.log(3 if obj.get("error") else 2, obj["detail"])
                    t_tick = time.monotonic()
                else:
                    time.sleep(min(0.01, due - time.monotonic()))
            if cfg.progress and (time.monotonic() - last_print > 1.0 or node.done):
                last_print = time.monotonic()
                c, n = node.connected_now()
                print(f"  t = {node.tick * node.dt:7.1f} s   goals {len(node.visited)}/{len(scn.goals)}   connected {c}/{n}   lost {len(node.lost)}", file=self.out, flush=True)
        if node.aborted is not None:  # its mission_aborted event is out already
            self.log(4, f"mission aborted: {node.aborted}")
            raise _Stop(node.aborted)
        wall = time.monotonic() - t_start
        m = node.metrics()
        m_prior = None if scn.world_signal == scn.signal else node.metrics(scn.signal)
        self.log(2, f"mission done: {m.as_dict()}")
        self.rec.add_metadata("fleet.result", {k: str(v) for k, v in m.as_dict().items()} | {"wall_s": f"{wall:.3f}", "startup_s": f"{startup:.3f}", "invalid_messages": str(node.invalid),
                                                                                          "term": str(self.term), "stale_messages": str(self.stale)})
        return _Outcome(m, m_prior, wall)

    # ------------------------------------------------------------------ standby

    def _stand_by(self) -> _Outcome:
        """Follow the primary (its replica fed what its node was fed, every message
        recorded) until the mission ends, or its token goes: then take over."""
        cfg, rep, bus = self.cfg, self.replica, self.bus
        t0 = time.monotonic()
        t_start = None
        while True:
            if self.primary_exited and self.primary_gone is None:
                self.primary_gone = time.monotonic()
                self.gone_how = "fleet mission saw the primary's process end"
            if self.stop.stopped:
                raise _Stop("interrupted while standing by", EXIT_INTERRUPTED)
            if time.monotonic() - t0 > cfg.timeout:
                raise _Stop(f"the mission ran past its {cfg.timeout:g} s wall-time limit (standby)")
            item = bus.get(0.05)
            while item is not None:
                self.handle(item)
                item = bus.get(0.0)
            if rep.late:
                # What the primary's node was fed before it joined is gone: it could not carry
                # the mission on exactly, so it does not pretend to stand by.
                raise _Stop("this standby joined after the mission started: it cannot take over (start it before the mission: "
                            "fleet basestation --expect-standby makes the primary wait for it)")
            if rep.started and t_start is None:
                t_start = self.t_started = time.monotonic()
                print(f"base station: standby: the mission started; following the primary (term {rep.term})", file=self.out, flush=True)
            if rep.ended == "aborted":
                raise _Stop("the primary aborted the mission (see its log); the standby does not take over an aborted mission")
            if rep.ended == "done":
                return self._followed_to_end(t_start or t0)
            if self.primary_gone is not None and time.monotonic() - self.primary_gone >= _GRACE:
                return self._take_over(t0)

    def _followed_to_end(self, t_start: float) -> _Outcome:
        node, scn = self.node, self.scn
        wall = time.monotonic() - t_start
        m = node.metrics()
        m_prior = None if scn.world_signal == scn.signal else node.metrics(scn.signal)
        self.log(2, f"standby: the primary ended the mission; replica diverged {self.replica.diverged} times; mission done: {m.as_dict()}")
        self.rec.add_metadata("fleet.result", {k: str(v) for k, v in m.as_dict().items()} | {"wall_s": f"{wall:.3f}", "startup_s": "0.000", "invalid_messages": str(node.invalid),
                                                                                          "term": str(self.replica.term), "stale_messages": str(self.stale),
                                                                                          "replica_diverged": str(self.replica.diverged)})
        print(f"base station: standby: the primary ended the mission (replica diverged {self.replica.diverged} times)", file=self.out, flush=True)
        return _Outcome(m, m_prior, wall)

    def _take_over(self, t0: float) -> _Outcome:
        """The primary's token went: this process becomes the primary under the next term,
        sends what the primary did not get out, and drives the clock on."""
        node, rep = self.node, self.replica
        gone_for = time.monotonic() - self.primary_gone
        since_last = (time.time_ns() - rep.last_primary_ns) / 1e9 if rep.last_primary_ns else float("nan")
        self.following = False
        self.took_over = True
        self.term = rep.term + 1
        self._serve()
        t = max(node.tick, 0) * node.dt
        who = f"standby {socket.gethostname()}:{os.getpid()}"
        detail = f"{who} took over as the base station under term {self.term} at t = {t:g} s (tick {node.tick}), {gone_for:.3f} s after {self.gone_how}"
        detail += f", {since_last:.3f} s after its last message" if rep.last_primary_ns else " (the primary had not started the mission)"
        if rep.diverged:
            detail += f"; its replica diverged {rep.diverged} times from the primary ({rep.divergence[0]})"
        self.publish([("event", None, node.event("takeover", None, [], detail))])
        self.log(3, detail)
        print(f"base station: {detail}", file=self.out, flush=True)
        self.publish(rep.takeover_items())
        # What its own view says of the robots from here on (a robot lost in the gap).
        for i in sorted(node.alive - self.robots_alive):
            items = node.on_gone(i)
            for _, _, ev in items:
                self.log(3, ev["detail"])
            self.publish(items)
        for i in sorted(self.robots_alive & set(node.lost)):
            self.publish(node.on_alive(i))
        self.last_progress = time.monotonic()
        if not rep.started:
            # The primary went before the mission started: this one starts it.
            node.alive = set(self.robots_alive)
            return self._drive(self._start_up())
        return self._drive(time.monotonic() - t0, resume=True, t_start=self.t_started)

    def _report(self, outcome: _Outcome) -> int:
        """The terminal's account of a mission that ran to its end; its exit status."""
        from fleet.report import metrics_table

        cfg, node, scn, out = self.cfg, self.node, self.scn, self.out
        m, m_prior = outcome.metrics, outcome.metrics_prior
        status = EXIT_OK
        world = " (links judged under the world's radio, scenario world.signal)" if m_prior is not None else ""
        print(metrics_table([(cfg.algorithm, m.as_dict())], title=f"mission {self.mission}: {len(scn.goals)} goals, {node.n} robots, {outcome.wall:.1f} s wall time{world}"), file=out)
        if m_prior is not None:
            print(metrics_table([(cfg.algorithm, m_prior.as_dict())], title="the same mission as the planner's prior sees it (scenario signal)"), file=out)
        if cfg.refit is not None:
            print(refit_summary(node.refits, scn.signal, scn.world_signal if scn.world is not None else None), file=out)
        lost = ", ".join(f"r{i} at t = {t:g} s" for i, t in sorted(node.lost.items()))
        if lost:
            print(f"robots lost: {lost}", file=out)
        back = ", ".join(f"r{i} lost at t = {a:g} s, back at t = {b:g} s" for i, a, b in node.rejoined)
        if back:
            print(f"robots rejoined: {back}", file=out)
        left = node.unvisited()
        if left:
            print(f"goals not visited: {left}", file=out)
            shadow = node.shadowed()
            for name, goals in (("cannot be served connected by the robots left", node.unserved - shadow), ("shut off by walls", node.cut_off),
                                ("shadowed (its robots drove back out of coverage twice)", shadow)):
                if goals - node.visited:
                    print(f"  {name}: {sorted(goals - node.visited)}", file=out)
            status = EXIT_UNVISITED
        if node.invalid:
            print(f"invalid messages dropped: {node.invalid}", file=out)
        return status

    def _recording_failed(self) -> str:
        return (f"recording to {self.log_path} failed ({self.recorder.failure}); what it holds up to then is readable "
                f"(fleet recover {self.log_path} -o FIXED.mcap)")

    # ------------------------------------------------------------------ what the closures were

    def publish(self, items) -> None:
        """Put each (kind, robot, message) on the bus and into the log."""
        for kind, robot, obj in items:
            if self.die_hook is not None:
                self._maybe_die(kind, obj)
            if self.took_over and self.replica.already_sent(kind, obj):
                continue
            key = key_for(self.mission, kind, robot)
            data = encode(schema_for_kind(kind), {**obj, "term": self.term})
            self.bus.put(key, data)
            self.rec.write(key, schema_for_kind(kind), data, time.time_ns())

    def _maybe_die(self, kind: str, obj: dict) -> None:
        """Test hook ($FLEET_TEST_DIE, harness/failover.py): SIGKILL itself in the middle of
        a step, ``tick=T,after=J`` (J messages out once the clock is at T) or ``seq=S,after=J``
        (J messages out once plan S is being sent): a primary dying mid-tick or mid-plan-round."""
        hook = self.die_hook
        if "seq" in hook and kind == "plan" and int(obj["seq"]) >= hook["seq"]:
            hook["armed"] = True
        if "tick" in hook and self.node.tick >= hook["tick"]:
            hook["armed"] = True
        if hook.get("armed"):
            if hook["after"] <= 0:
                os.kill(os.getpid(), signal.SIGKILL)
            hook["after"] -= 1

    def log(self, level: int, text: str) -> None:
        """A line of the base station's own on the log's /log topic (foxglove.Log)."""
        now = time.time_ns()
        obj = {"timestamp": {"sec": now // 10**9, "nsec": now % 10**9}, "level": level, "message": text[:4000], "name": "basestation", "file": "basestation/run.py", "line": 0}
        self.rec.write("/log", "foxglove.Log", encode("foxglove.Log", obj), now)

    def aborted_in_log(self, why: str) -> None:
        node = self.node
        try:
            self.publish([("event", None, node.event("mission_aborted", None, sorted(set(range(len(self.scn.goals))) - node.visited), why))])
            self.log(4, f"mission aborted: {why}")
        except Exception:
            pass  # the transport may be gone: the stderr line still says it

    def handle(self, item) -> None:
        """One item from the bus: a token, a message from a robot, or another base station's."""
        if item.kind in ("alive", "gone"):
            self._on_liveliness(item)
        elif "/base/" in item.key:
            self._on_base(item)
        else:
            self._on_message(item)

    def _on_base(self, item) -> None:
        """Another base station's message: the primary's (a standby follows it), an old
        primary's (a lower term: ignored) or a new one's (a higher term: step down)."""
        try:
            _, kind, _ = parse_key(item.key)
            msg = decode(item.key, item.payload)
        except MessageError as e:
            self.node.invalid += 1
            self.log(3, f"dropped invalid base-station message: {e}")
            return
        t = term_of(msg)
        if self.following:
            rep = self.replica
            if t < rep.term:
                self._stale(kind, t, rep.term)
                return
            self.rec.write(item.key, schema_for_kind(kind), item.payload, item.recv_ns)
            rep.on_primary(kind, msg, item.recv_ns)
            return
        if t > self.term:
            raise _SteppedDown(f"a base station of term {t} has taken over (this one is of term {self.term}): it publishes nothing more")
        self._stale(kind, t, self.term)

    def _stale(self, kind: str, t: int, now: int) -> None:
        self.stale += 1
        if self.stale == 1:
            self.log(3, f"ignored a {kind} message of term {t} (the term now is {now}): a replaced base station; further ones counted")

    def _on_liveliness(self, item) -> None:
        node = self.node
        try:
            _, _, who = parse_key(item.key)
        except MessageError:
            return
        if who == STANDBY:
            self.standby_seen = item.kind == "alive"
            self.had_standby = self.had_standby or self.standby_seen
            self._cut_off()
            return
        if who is None:
            if self.following and item.kind == "gone" and self.primary_gone is None:
                self.primary_gone = time.monotonic()
                self.gone_how = "the primary's token went"
            return
        i = _index(who, node.n)
        if i is None:
            return
        if self.following:
            # The primary's node decides when a robot is lost (its robot_lost event);
            # this process's own view counts from a takeover on.
            (self.robots_alive.add if item.kind == "alive" else self.robots_alive.discard)(i)
            return
        if item.kind == "gone" and not self.following and self.had_standby and not self.standby_seen and node.alive == {i} and node.tick >= 0:
            self._cut_off(last=i)
        items = node.on_alive(i) if item.kind == "alive" else node.on_gone(i)
        for _, _, ev in items:
            self.log(3 if item.kind == "gone" else 2, ev["detail"])
        self.publish(items)

    def _cut_off(self, last: int | None = None) -> None:
        """A primary that had a standby and sees it and every robot go at once is the one
        cut off (its own link is down): the standby takes over, and this one steps down
        rather than end the mission alone with no robot (what it would do next)."""
        node = self.node
        if self.following or not self.had_standby or self.standby_seen or node.tick < 0 or node.done:
            return
        if last is None and node.alive:
            return
        raise _SteppedDown("cut off: the standby and every robot went at once (this base station's own link is down); the standby takes over")

    def _on_message(self, item) -> None:
        node = self.node
        try:
            _, kind, who = parse_key(item.key)
            schema = schema_for_kind(kind)
        except MessageError as e:
            node.invalid += 1
            self.log(3, f"dropped message: {e}")
            return
        self.rec.write(item.key, schema, item.payload, item.recv_ns)
        try:
            msg = decode(item.key, item.payload)
        except MessageError as e:
            node.invalid += 1
            self.log(3, f"dropped invalid message: {e}")
            return
        if self.following:
            try:
                self.replica.on_robot(kind, msg)
            except (FleetError, ValueError) as e:
                node.invalid += 1
                self.log(3, f"dropped {kind} message it cannot act on: {e}")
            return
        self._act(kind, msg)

    def _act(self, kind: str, msg: dict) -> None:
        """What the node does with a robot's decoded message; what it says goes out."""
        node = self.node
        try:
            if kind == "pose":
                self.publish(node.on_pose(msg))
                self.last_progress = time.monotonic()
            elif kind == "path":
                node.on_path(msg)
                self.last_progress = time.monotonic()
            elif kind == "obstacle":
                self.publish(node.on_obstacle(msg))
            elif kind == "rss":
                node.on_rss(msg)
        except (FleetError, ValueError) as e:
            node.invalid += 1
            self.log(3, f"dropped {kind} message it cannot act on: {e}")


def run(cfg: BaseConfig, out=sys.stdout) -> int:
    """The base-station process: :meth:`BaseStationProcess.run`."""
    return BaseStationProcess(cfg, out).run()
