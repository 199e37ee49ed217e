"""The robot-agent process: wires :class:`robot_agent.node.RobotAgent` to Zenoh.
``run(config)`` is the whole process; ``__main__`` parses arguments.
"""

from __future__ import annotations

import signal
import sys
import time
from dataclasses import dataclass, field

from fleet.errors import FleetError
from fleet.messages import MessageError, decode, encode, key_for, parse_key, schema_for_kind
from fleet.transport import Bus, TransportConfig

from .node import AgentConfig, RobotAgent

__all__ = ["RobotConfig", "run", "EXIT_OK", "EXIT_BASE_LOST", "EXIT_NO_MISSION"]

EXIT_OK = 0
EXIT_NO_MISSION = 3  # no base station answered
EXIT_BASE_LOST = 4  # the base station went away; the robot held its position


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


def run(cfg: RobotConfig) -> int:
    stop = {"flag": False}

    def on_signal(signum, frame):
        stop["flag"] = True

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    me = cfg.robot
    with Bus(cfg.transport) as bus:
        deadline = time.monotonic() + cfg.join_timeout
        mission = cfg.mission or _discover(bus, deadline)
        if mission is None:
            print(f"{me}: no base station found within {cfg.join_timeout:g} s", file=sys.stderr)
            return EXIT_NO_MISSION
        agent = RobotAgent(AgentConfig(me, mission, cfg.seed, recover=cfg.recover))
        pfx = f"fleet/{mission}/"
        bus.subscribe(pfx + "base/**")
        # Peers' paths (where they are, for the RSS reports) and obstacle reports only:
        # every robot decoding every peer's pose and RSS report would cost N^2 a tick.
        bus.subscribe(pfx + "robot/*/path")
        bus.subscribe(pfx + "robot/*/obstacle")
        bus.watch_liveliness(pfx + "alive/*")
        while not agent.ready:
            if stop["flag"] or time.monotonic() > deadline:
                print(f"{me}: no scenario from mission {mission}", file=sys.stderr)
                return EXIT_NO_MISSION
            data = bus.query(key_for(mission, "scenario"), timeout=1.0)
            if data is not None:
                try:
                    agent.on_scenario(decode(key_for(mission, "scenario"), data))
                except (MessageError, ValueError) as e:
                    print(f"{me}: bad scenario from the base station: {e}", file=sys.stderr)
                    return EXIT_NO_MISSION
        bus.token(key_for(mission, "alive", me))

        def publish(items):
            for kind, obj in items:
                bus.put(key_for(mission, kind, me), encode(schema_for_kind(kind), obj))

        # A link that drops and comes back is Zenoh's business: the session reconnects
        # by itself (to the router, or to the base station's peer) and re-declares its
        # token, subscriptions and liveliness interest, so the base station sees this
        # robot rejoin and this robot sees the base station again.
        code = _loop(cfg, agent, bus, publish, stop)
        if bus.dropped_by_hook:
            print(f"{me}: the transport's test hook dropped {bus.dropped_by_hook} messages", file=sys.stderr, flush=True)
        if agent.dropped:
            print(f"{me}: peers' paths dropped: {dict(sorted(agent.dropped.items()))}", file=sys.stderr, flush=True)
        return code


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


def _loop(cfg: RobotConfig, agent: RobotAgent, bus: Bus, publish, stop) -> int:
    me = cfg.robot
    base_lost_at = None
    last_clock = time.monotonic()
    invalid = 0
    pace = _Pace()
    # Driving back while cut off from the clock: (wall time it is there, sim time it is there)
    back = None
    waiting_since = None  # wall time its plan began to wait for peers' paths

    def say():
        for line in agent.notes:
            print(line, file=sys.stderr, flush=True)
        agent.notes.clear()

    while not stop["flag"]:
        now = time.monotonic()
        if agent.waiting:
            waiting_since = now if waiting_since is None else waiting_since
            if now - waiting_since > cfg.peer_wait:
                publish(agent.stop_waiting(now - waiting_since))  # and says so (its notes)
                say()
        waiting_since = waiting_since if agent.waiting else None
        if back is not None and now >= back[0]:
            x, y = agent.recovery["to"] if agent.recovery else agent.position(back[1])
            print(f"{me}: back at its last connected point ({x:.2f}, {y:.2f}) at {time.time():.3f}; waiting for the base station", file=sys.stderr, flush=True)
            back = None
            base_lost_at = now  # --base-timeout counts from here
        if base_lost_at is not None and back is None and now - base_lost_at > cfg.base_timeout:
            print(f"{me}: base station lost; held position for {cfg.base_timeout:g} s, exiting", file=sys.stderr)
            return EXIT_BASE_LOST
        if now - last_clock > cfg.idle_timeout:
            print(f"{me}: no clock for {cfg.idle_timeout:g} s, exiting", file=sys.stderr)
            return EXIT_BASE_LOST
        # (driving back on its own clock: wake up when it is there, not up to 0.2 s later)
        wait = 0.2 if back is None else max(0.0, min(0.2, back[0] - now))
        if waiting_since is not None:
            wait = max(0.0, min(wait, waiting_since + cfg.peer_wait - now + 1e-3))
        item = bus.get(wait)
        if item is None:
            continue
        try:
            _, kind, who = parse_key(item.key)
        except MessageError:
            invalid += 1
            continue
        if item.kind in ("alive", "gone"):
            if kind == "alive" and who is None:
                if item.kind == "gone" and base_lost_at is None:
                    base_lost_at = time.monotonic()
                    print(f"{me}: base station lost at {time.time():.3f}; holding position for up to {cfg.base_timeout:g} s", file=sys.stderr, flush=True)
                    if agent.seq >= 0:
                        # No clock while cut off: it drives back on its own wall clock at
                        # the mission's pace (the sim time of the drive is its own motion).
                        d = agent.recovery["end"] - agent.last_t if agent.recovery else agent.begin_recovery(agent.last_t, "base station lost")
                        if d > 0:
                            back = (time.monotonic() + d / pace.rate(), agent.last_t + d)
                            print(f"{me}: driving back {agent.recovery['distance']:.1f} m to its last connected point ({d:.1f} s at pace {pace.rate():.1f})", file=sys.stderr, flush=True)
                elif item.kind == "alive" and (base_lost_at is not None or back is not None):
                    print(f"{me}: base station back at {time.time():.3f}", file=sys.stderr, flush=True)
                    base_lost_at = back = None
                    publish([agent.hello()])  # (ignored by a base station that did not miss it)
            elif kind == "alive" and who != me:
                (agent.on_peer_gone if item.kind == "gone" else agent.on_peer_alive)(who)
            continue
        try:
            msg = decode(item.key, item.payload)
        except MessageError:
            invalid += 1  # counted and dropped, never a crash
            continue
        try:
            if kind == "plan" and who == me:
                publish(agent.on_plan(msg))
                waiting_since = time.monotonic() if agent.waiting else None
            elif kind == "clock":
                last_clock = time.monotonic()
                if msg["stop"]:
                    return EXIT_OK
                pace.tick(float(msg["sim_time"]))
                publish(agent.on_clock(msg))
            elif kind == "path" and who != me:  # (its own come back on robot/*/path)
                publish(agent.on_peer_path(msg))  # its legs that waited for this one
                # The bound is on silence: the planning before it is a chain (robot k
                # waits for k - 1, which waited for k - 2, ...), so each path restarts it.
                waiting_since = time.monotonic() if agent.waiting else None
            elif kind == "obstacle":
                agent.on_obstacle(msg)
        except (FleetError, ValueError) as e:
            # A well-formed message the robot cannot act on: counted, said, dropped.
            invalid += 1
            print(f"{me}: dropped {kind} message: {e}", file=sys.stderr)
        say()
    return EXIT_OK
