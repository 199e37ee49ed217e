"""The base station and the robot agents as state machines in this process, on a
loopback bus that carries every message through the real codec (encode on the way out,
decode on the way in): a whole mission without Zenoh or processes (tests/test_runtime,
tests/test_state). The base station reads the robots' messages as records
(:data:`fleet.messages.TYPED`), the robot agents as dicts."""

from __future__ import annotations

import collections

from fleet.messages import TYPED, decode, encode, key_for, parse_key, schema_for_kind
from fleet_basestation.node import BaseStation
from fleet_robot_agent.node import AgentConfig, RobotAgent


class LoopbackBus:
    """Delivers every message, as bytes on its Zenoh key, in publication order (FIFO), to
    the subscribers the processes have: the base station (robot/**) and every agent
    (base/** and robot/**). encode on the way out, decode on the way in. A robot in
    ``cut`` is off the network: what it sends goes nowhere, it hears nothing.
    ``records``: the base station gets each robot message as its record (else as the
    decoded dict, as ``fleet_basestation.run`` hands it on)."""

    records = True

    def __init__(self, base: BaseStation, agents: dict, mission: str):
        self.base, self.agents, self.mission = base, agents, mission
        self.q = collections.deque()
        self.decoded = collections.Counter()
        self.events: list[dict] = []  # every fleet.Event the base station sent
        self.sent: list[tuple[str, bytes]] = []  # every message the base station sent, as (key, bytes)
        self.cut: set[str] = set()

    def drops(self, to: str, msg: dict) -> bool:
        """Whether the path ``msg`` is lost on its way to robot ``to`` (none here)."""
        return False

    def from_base(self, items) -> None:
        for kind, robot, obj in items:
            if kind == "event":
                self.events.append(obj)
            self.q.append((key_for(self.mission, kind, robot), encode(schema_for_kind(kind), obj)))
            self.sent.append(self.q[-1])

    def from_robot(self, robot: str, items) -> None:
        if robot in self.cut:
            return
        for kind, obj in items:
            self.q.append((key_for(self.mission, kind, robot), encode(schema_for_kind(kind), obj)))

    def taken(self, key: str, data: bytes) -> None:
        """Every message as it is delivered (a recorder's hook; nothing here)."""

    def pump(self) -> None:
        saved = self.agents
        self.agents = {k: v for k, v in saved.items() if k not in self.cut}
        try:
            self._deliver()
        finally:
            self.agents = saved

    def _deliver(self) -> None:
        while self.q:
            key, data = self.q.popleft()
            self.taken(key, data)
            _, kind, who = parse_key(key)
            msg = decode(key, data)
            self.decoded[kind] += 1
            # (decode checked it: the record is built without checking again)
            rec = TYPED[schema_for_kind(kind)].from_dict(msg, check=False) if self.records and kind in ("path", "pose", "obstacle", "rss") else msg
            if kind == "plan":
                if who in self.agents:
                    self.from_robot(who, self.agents[who].on_plan(msg))
            elif kind == "clock":
                if msg["stop"]:
                    continue
                for name, agent in self.agents.items():
                    self.from_robot(name, agent.on_clock(msg))
            elif kind == "path":
                self.base.on_path(rec)
                for name, agent in list(self.agents.items()):
                    if name != who and not self.drops(name, msg):
                        self.from_robot(name, agent.on_peer_path(msg))
            elif kind == "coverage":  # (never lost here: without it a robot solves the fields itself)
                for name, agent in list(self.agents.items()):
                    if name != who:
                        agent.on_peer_coverage(msg)
            elif kind == "pose":
                self.from_base(self.base.on_pose(rec))
            elif kind == "obstacle":
                self.from_base(self.base.on_obstacle(rec))
                for name, agent in self.agents.items():
                    if name != who:
                        agent.on_obstacle(msg)
            elif kind == "rss":
                self.base.on_rss(rec)  # (a no-op unless the base station refits)
            # event, refit: recorded by the base station, acted on by nobody


def start_nodes(scn, algorithm: str, mission: str = "equiv", recover: str = "back", bus_cls=None, refit=None):
    """(base station, agents by id, bus) of a mission started as basestation/run.py
    starts one: every robot joined, the first plan and the first tick delivered."""
    base = BaseStation(scn, algorithm, mission, refit=refit)
    agents = {f"r{i}": RobotAgent(AgentConfig(f"r{i}", mission, 0, recover=recover)) for i in range(base.n)}
    scen_key = key_for(mission, "scenario")
    scen = encode("fleet.Scenario", base.scenario_msg())
    for agent in agents.values():
        agent.on_scenario(decode(scen_key, scen))
    for i in range(base.n):
        assert base.on_alive(i) == []
    bus = (bus_cls or LoopbackBus)(base, agents, mission)
    # As basestation/run.py: the plan round, the first tick, then a tick whenever complete.
    bus.from_base(base.plan_round("initial plan"))
    bus.from_base(base.next())
    bus.pump()
    return base, agents, bus


def run_nodes(scn, algorithm: str, mission: str = "equiv", recover: str = "back", bus_cls=None, refit=None):
    """The mission with the nodes in this process on a loopback bus (``bus_cls``, default
    :class:`LoopbackBus`). A tick that cannot complete with every message delivered
    fails, unless the bus's ``stalled()`` (when it has one) unblocks it."""
    base, _, bus = start_nodes(scn, algorithm, mission, recover, bus_cls, refit)
    for _ in range(100_000):
        if base.done:
            break
        for _ in range(1000):  # (each stall: one robot's bound on waiting runs out)
            if base.tick_complete() or not hasattr(bus, "stalled"):
                break
            bus.stalled()
            bus.pump()
        assert base.tick_complete(), f"tick {base.tick} incomplete with every message delivered"
        bus.from_base(base.next())
        bus.pump()
    assert base.done, "the mission did not end"
    return base, bus
