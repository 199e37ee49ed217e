"""The robot-agent process: wires :class:`fleet_robot_agent.node.RobotAgent` to Zenoh.
``run(config)`` is the whole process; ``__main__`` parses arguments.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field

from fleet.errors import FleetError
from fleet.fencing import BASE_KINDS, Fence
from fleet.interrupt import StopSignals
from fleet.messages import STANDBY, MessageError, decode, encode, key_for, parse_key, schema_for_kind
from fleet.ros2.rmw_zenoh import Ros2Config, ros2_live
from fleet.transport import Bus, TransportConfig

from .catchup import QUERY_TIMEOUT, PeerWait
from .gate import StartGate
from .node import AgentConfig, RobotAgent

__all__ = ["RobotConfig", "RobotProcess", "run", "EXIT_OK", "EXIT_BASE_LOST", "EXIT_NO_MISSION", "EXIT_CODES", "WALL_ENV"]

EXIT_OK = 0
EXIT_NO_MISSION = 3  # no base station answered
EXIT_BASE_LOST = 4  # the base station went away (and no standby took over in time); the robot held its position
EXIT_CODES = {EXIT_OK: "the mission ended (the base station's clock stopped)", 1: "several missions on the network and no --mission (it names them)",
              2: "usage error: bad arguments, nothing started", EXIT_NO_MISSION: "no mission (no base station answered)",
              EXIT_BASE_LOST: "base station lost: no standby took over within --takeover-timeout, then --base-timeout ran out (or no clock for 120 s)"}


WALL_ENV = "FLEET_TEST_WALL"  # test hook: lines about the link end with [wall <epoch>] (harness/faultlab)


def _wall() -> str:
    """The wall-clock stamp at the end of a line about the link, for a harness that
    measures detection times from it (``$FLEET_TEST_WALL`` set); people read the mission
    time that leads the line, and get no epoch."""
    return f" [wall {time.time():.3f}]" if os.environ.get(WALL_ENV) else ""


def say(line: str) -> None:
    """One whole line on stderr in one write (robots sharing a terminal never mix lines)."""
    sys.stderr.write(line.rstrip("\n") + "\n")
    sys.stderr.flush()


@dataclass(frozen=True)
class RobotConfig:
    robot: str
    mission: str | None = None
    transport: TransportConfig = field(default_factory=TransportConfig)
    seed: int = 0
    join_timeout: float = 120.0  # [s] to find the mission and its scenario
    base_timeout: float = 30.0  # [s] holding position after the base station is lost
    idle_timeout: float = 120.0  # [s] without a clock tick before giving up
    recover: str = "back"  # on losing the link: "back" drives back to its last connected point, "hold" stands
    peer_wait: float = 5.0  # [s] without a new peer's path while a CA-FMM leg waits for some
    ros2: Ros2Config | None = None  # --ros2: its own messages also as ROS 2 topics (rmw_zenoh format)
    takeover_timeout: float = 10.0  # [s] waiting for a standby base station to take over, when one was seen


def _discover(bus: Bus, deadline: float) -> str | None:
    """The mission whose base station is alive, when exactly one is."""
    while time.monotonic() < deadline:
        names = set()
        for reply in bus.session.liveliness().get("fleet/*/alive/base", timeout=1.0):
            if reply.ok is not None:
                names.add(str(reply.ok.key_expr).split("/")[1])
        if len(names) == 1:
            return names.pop()
        if len(names) > 1:
            raise SystemExit(f"robot: several missions on this network ({sorted(names)}): pass --mission")
        time.sleep(0.2)
    return None


def _fetch_scenario(bus: Bus, agent: RobotAgent, stop: StopSignals, deadline: float) -> bool:
    """Query the mission's scenario until the agent has it (True), or say why not."""
    me, mission = agent.cfg.robot, agent.cfg.mission
    while not agent.ready:
        if stop.stopped or time.monotonic() > deadline:
            say(f"{me}: no scenario from mission {mission}")
            return False
        data = bus.query(key_for(mission, "scenario"), timeout=1.0)
        if data is not None:
            try:
                agent.on_scenario(decode(key_for(mission, "scenario"), data))
            except (MessageError, ValueError) as e:
                say(f"{me}: bad scenario from the base station: {e}")
                return False
    return True


def _catch_up(bus: Bus, mission: str, heard, on_path) -> int:
    """Ask the peers for the paths of their latest plans (robot_agent.catchup): each leg
    not ``heard`` goes, decoded, to ``on_path(sender, path)``; the count of invalid replies."""
    invalid = 0
    for key, payload in bus.query_all(f"fleet/{mission}/robot/*/path", timeout=QUERY_TIMEOUT):
        try:
            m = decode(key, payload)
        except MessageError:
            invalid += 1
            continue
        if (int(m["seq"]), int(m["priority"])) not in heard:
            on_path(parse_key(key)[2], m)
    return invalid


class _Pace:
    """Simulated seconds per wall second of the base station's clock, from the last ticks:
    a robot cut off from the clock drives back on its own wall clock at this rate."""

    def __init__(self, n: int = 20):
        self.ticks: list[tuple[float, float]] = []  # (wall, sim)
        self.n = n

    def tick(self, sim_t: float) -> None:
        self.ticks = (self.ticks + [(time.monotonic(), sim_t)])[-self.n :]

    def rate(self) -> float:
        if len(self.ticks) < 2 or self.ticks[-1][0] <= self.ticks[0][0]:
            return 1.0
        return max((self.ticks[-1][1] - self.ticks[0][1]) / (self.ticks[-1][0] - self.ticks[0][0]), 1e-3)


class RobotProcess:
    """One run of the robot-agent process.

    State: the configuration, the Zenoh bus, the stop flag (SIGINT / SIGTERM) and, once
    it has joined, the mission and its :class:`RobotAgent`; while the mission runs, what
    the loop keeps between items: when the base station was lost, the last clock tick,
    the invalid messages, the clock's pace, a drive back on its own clock, since when
    its plan waits for peers' paths. :meth:`run` is the whole process.
    """

    def __init__(self, cfg: RobotConfig):
        self.cfg = cfg
        self.me = cfg.robot
        self.stop = StopSignals()
        self.bus: Bus | None = None
        self.mission: str | None = None
        self.agent: RobotAgent | None = None
        self.base_lost_at: float | None = None  # monotonic time the base station went (or it got back to its point)
        self.last_clock = 0.0  # monotonic time of the last clock tick
        self.invalid = 0
        self.pace = _Pace()
        self.back: tuple[float, float] | None = None  # driving back cut off from the clock: (wall time it is there, sim time it is there)
        self.peers = PeerWait(cfg.peer_wait)  # since when its plan waits for peers' paths, and its catch-up query
        self.ros2 = None  # its ROS 2 view (--ros2), fed what it publishes
        self.fence = Fence()  # the highest base-station term seen; stale messages dropped (fleet.fencing)
        self.standby = False  # a standby base station's token is up: a lost base station is waited for
        self.takeover_wait: float | None = None  # monotonic time it began to wait for a takeover
        self.clock_seen = -1  # the highest clock tick received (a tick re-sent after a takeover is a repeat)
        self.gate = StartGate(self.me, [], 0.0)  # its first messages wait for the peers' tokens (robot_agent.gate); open until it joins

    def run(self) -> int:
        cfg, me = self.cfg, self.me
        with self.stop, Bus(cfg.transport) as bus, ros2_live(cfg.ros2, sys.stderr, name=f"fleet_{me}", what=f"robot {me}") as ros2:
            self.bus = bus
            self.ros2 = ros2
            code = self._join()
            if code is not None:
                return code
            # A link that drops and comes back is Zenoh's business: the session reconnects
            # by itself (to the router, or to the base station's peer) and re-declares its
            # token, subscriptions and liveliness interest, so the base station sees this
            # robot rejoin and this robot sees the base station again.
            code = self._loop()
            if bus.dropped_by_hook:
                say(f"{me}: the transport's test hook dropped {bus.dropped_by_hook} messages")
            if self.agent.dropped:
                say(f"{me}: peers' paths dropped: {dict(sorted(self.agent.dropped.items()))}")
            if self.fence.stale:
                say(f"{me}: dropped {self.fence.stale} stale base-station messages (of a term below {self.fence.term})")
            return code

    def _join(self) -> int | None:
        """Find the mission, subscribe, get the scenario, show its token; an exit status
        when it cannot."""
        cfg, me, bus = self.cfg, self.me, self.bus
        deadline = time.monotonic() + cfg.join_timeout
        mission = cfg.mission or _discover(bus, deadline)
        if mission is None:
            say(f"{me}: no base station found within {cfg.join_timeout:g} s")
            return EXIT_NO_MISSION
        self.mission = mission
        agent = self.agent = RobotAgent(AgentConfig(me, mission, cfg.seed, recover=cfg.recover))
        pfx = f"fleet/{mission}/"
        bus.subscribe(pfx + "base/**")
        _subscribe_peers(bus, pfx)
        bus.watch_liveliness(pfx + "alive/*")
        bus.queryable_all(key_for(mission, "path", me), self.peers.answer)  # for a peer that missed them
        if not _fetch_scenario(bus, agent, self.stop, deadline):
            return EXIT_NO_MISSION
        self.gate = StartGate(me, [f"r{i}" for i in range(len(agent.map.scenario.robots))], cfg.peer_wait / 2)
        bus.token(key_for(mission, "alive", me))
        return None

    def publish(self, items) -> None:
        """Its messages, once the start-up gate is open (until then they wait, in order)."""
        self._send(self.gate.pass_through(list(items), time.monotonic()))

    def _send(self, items) -> None:
        for kind, obj in items:
            key, payload = key_for(self.mission, kind, self.me), encode(schema_for_kind(kind), obj)
            self.bus.put(key, payload)
            if kind == "path":
                self.peers.sent(int(obj["seq"]), int(obj["leg"]), payload)
            if self.ros2 is not None:
                self.ros2.write(key, "", payload, 0)

    def say(self) -> None:
        """The agent's notes, on stderr."""
        for line in self.agent.notes:
            say(line)
        self.agent.notes.clear()

    def _loop(self) -> int:
        self.last_clock = time.monotonic()
        while not self.stop.stopped:
            now = time.monotonic()
            code = self._on_time(now)
            if code is not None:
                return code
            item = self.bus.get(self._wait(now))
            if item is None:
                continue
            code = self._on_item(item)
            if code is not None:
                return code
        return EXIT_OK

    def _on_time(self, now: float) -> int | None:
        """What the wall clock decides before the next item: the peer wait's bound, the
        end of a drive back, --base-timeout, the idle timeout (an exit status)."""
        cfg, me, agent = self.cfg, self.me, self.agent
        self.peers.update(agent.waiting, now)
        if self.peers.ask(agent.seq, agent.missing(), now):
            self.invalid += _catch_up(self.bus, self.mission, agent.heard, lambda who, m: self._on_decoded("path", who, m))
        if agent.waiting and self.peers.over(now):
            self.publish(agent.stop_waiting(self.peers.waited(now)))  # and says so (its notes)
            self.say()
        self.peers.update(agent.waiting, now)
        self._send(self.gate.due(now, lambda note: say(f"{me}: {note}")))
        if self.back is not None and now >= self.back[0]:
            x, y = agent.recovery["to"] if agent.recovery else agent.position(self.back[1])
            say(f"{me}: back at its last connected point ({x:.2f}, {y:.2f}) at t = {self.back[1]:g} s; waiting for the base station{_wall()}")
            self.back = None
            self.base_lost_at = now  # --base-timeout counts from here
        if self.takeover_wait is not None and now - self.takeover_wait > cfg.takeover_timeout:
            # No standby took over in time: what a robot does without one.
            say(f"{me}: no base station took over within {cfg.takeover_timeout:g} s (--takeover-timeout)")
            self.takeover_wait = None
            self._base_lost()
        if self.base_lost_at is not None and self.back is None and now - self.base_lost_at > cfg.base_timeout:
            say(f"{me}: base station lost; held position for {cfg.base_timeout:g} s, exiting")
            return EXIT_BASE_LOST
        if now - self.last_clock > cfg.idle_timeout:
            say(f"{me}: no clock for {cfg.idle_timeout:g} s, exiting")
            return EXIT_BASE_LOST
        return None

    def _wait(self, now: float) -> float:
        """How long to wait for the next item: up to 0.2 s, less when a drive back ends or the peer wait runs out sooner."""
        # (driving back on its own clock: wake up when it is there, not up to 0.2 s later)
        wait = 0.2 if self.back is None else max(0.0, min(0.2, self.back[0] - now))
        return self.gate.wait(now, self.peers.deadline(now, wait))

    def _on_item(self, item) -> int | None:
        try:
            _, kind, who = parse_key(item.key)
        except MessageError:
            self.invalid += 1
            return None
        if item.kind in ("alive", "gone"):
            self._on_liveliness(item.kind, kind, who)
            return None
        try:
            msg = decode(item.key, item.payload)
        except MessageError:
            self.invalid += 1  # counted and dropped, never a crash
            return None
        return self._on_decoded(kind, who, msg)

    def _on_decoded(self, kind: str, who: str | None, msg: dict) -> int | None:
        """A valid message: the fence's terms, then what it means (or counted and dropped)."""
        if kind in BASE_KINDS:
            if not self.fence.admit(msg):
                if self.fence.stale == 1:
                    t, now = self.fence.first_stale
                    say(f"{self.me}: dropped a {kind} message of term {t}: a base station of term {now} has taken over (further ones counted)")
                return None
            if self.takeover_wait is not None:
                self._taken_over(f"its {kind} of term {self.fence.term} came")
        try:
            code = self._on_message(kind, who, msg)
            if code is not None:
                return code
        except (FleetError, ValueError) as e:
            # A well-formed message the robot cannot act on: counted, said, dropped.
            self.invalid += 1
            say(f"{self.me}: dropped {kind} message: {e}")
        self.say()
        return None

    def _on_liveliness(self, change: str, kind: str, who: str | None) -> None:
        """A token came (``change`` "alive") or went ("gone"): the base station's, a standby's or a peer's."""
        me, agent = self.me, self.agent
        if kind == "alive" and who == STANDBY:
            self.standby = change == "alive"
        elif kind == "alive" and who is None:
            if change == "gone" and self.base_lost_at is None and self.takeover_wait is None:
                if self.standby:
                    # A standby follows the mission: it takes over under a higher term, and
                    # the clock goes on where it stopped. Nothing moves meanwhile (lockstep).
                    self.takeover_wait = time.monotonic()
                    say(f"{me}: base station lost at t = {max(agent.last_t, 0.0):g} s; waiting up to {self.cfg.takeover_timeout:g} s for the standby to take over{_wall()}")
                else:
                    self._base_lost()
            elif change == "alive" and self.takeover_wait is not None:
                self._taken_over("its token is back")
            elif change == "alive" and (self.base_lost_at is not None or self.back is not None):
                say(f"{me}: base station back at t = {max(agent.last_t, 0.0):g} s")
                self.base_lost_at = self.back = None
                self.publish([agent.hello()])  # (ignored by a base station that did not miss it)
        elif kind == "alive" and who != me:
            (agent.on_peer_gone if change == "gone" else agent.on_peer_alive)(who)
            self._send(self.gate.on_token(who, change == "alive"))

    def _base_lost(self) -> None:
        """The base station is gone and no standby takes over: hold, or drive back (--recover back)."""
        me, agent, cfg = self.me, self.agent, self.cfg
        self.base_lost_at = time.monotonic()
        say(f"{me}: base station lost at t = {max(agent.last_t, 0.0):g} s; holding position for up to {cfg.base_timeout:g} s{_wall()}")
        if agent.seq >= 0:
            # No clock while cut off: it drives back on its own wall clock at
            # the mission's pace (the sim time of the drive is its own motion).
            d = agent.recovery["end"] - agent.last_t if agent.recovery else agent.begin_recovery(agent.last_t, "base station lost")
            if d > 0:
                self.back = (time.monotonic() + d / self.pace.rate(), agent.last_t + d)
                say(f"{me}: driving back {agent.recovery['distance']:.1f} m to its last connected point ({d:.1f} s at pace {self.pace.rate():.1f})")

    def _taken_over(self, how: str) -> None:
        if self.takeover_wait is not None:
            say(f"{self.me}: a standby took over ({how}) after {time.monotonic() - self.takeover_wait:.2f} s; going on at t = {max(self.agent.last_t, 0.0):g} s")
            self.takeover_wait = None

    def _on_message(self, kind: str, who: str | None, msg: dict) -> int | None:
        """A decoded message from the base station or a peer; EXIT_OK at the clock's stop."""
        me, agent = self.me, self.agent
        if kind == "plan" and who == me:
            self._send(self.gate.on_plan(float(msg["sim_time"])))
            self.publish(agent.on_plan(msg))
            self.peers.restart(agent.waiting, time.monotonic())
        elif kind == "clock":
            self.last_clock = time.monotonic()
            if msg["stop"]:
                return EXIT_OK
            if int(msg["tick"]) <= self.clock_seen:
                return None  # a tick re-sent by a base station that took over: answered already
            self.clock_seen = int(msg["tick"])
            self._send(self.gate.on_clock(self.clock_seen))
            self.pace.tick(float(msg["sim_time"]))
            self.publish(agent.on_clock(msg))
        elif kind == "path" and who != me:  # (its own come back on robot/*/path)
            self.publish(agent.on_peer_path(msg))  # its legs that waited for this one
            # The bound is on silence: the planning before it is a chain (robot k
            # waits for k - 1, which waited for k - 2, ...), so each path restarts it.
            self.peers.restart(agent.waiting, time.monotonic())
        elif kind == "coverage" and who != me:
            agent.on_peer_coverage(msg)
        elif kind == "obstacle":
            agent.on_obstacle(msg)
        return None


def _subscribe_peers(bus, pfx: str) -> None:
    """Peers' paths (where they are, for the RSS reports), coverage fields (taken, not
    solved: robot_agent/coverage.py) and obstacle reports only: every robot decoding
    every peer's pose and RSS report would cost N^2 a tick."""
    for kind in ("path", "coverage", "obstacle"):
        bus.subscribe(pfx + f"robot/*/{kind}")


def run(cfg: RobotConfig) -> int:
    """The robot-agent process: :meth:`RobotProcess.run`."""
    return RobotProcess(cfg).run()
