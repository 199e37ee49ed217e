"""A robot's first messages wait until it hears every peer (robot_agent/gate.py).

In a peer mesh the base station can see the last robot's token, and send the first
plan, before that robot's links to the other robots are up; what it publishes then is
lost for them, and a peer waiting for its path stalls the clock (CI, stop 25: tick 0
stalled for 30 s in tests/test_isolation_auth.py). The gate holds a robot's messages,
in order, until it has seen every peer's token or its bound runs out.

- the gate's invariants on seeded random event sequences: nothing is dropped,
  duplicated or reordered; nothing goes out while a peer not gone is unheard and the
  bound has not run out; once open it stays open;
- a real robot process on a real Zenoh session (items fed by hand, its puts read back
  from the session): its first plan's paths go out only once the last peer's token
  comes; the bound lets them out and says whom it did not hear; a process joining a
  mission under way (its first plan after t = 0) is not held.
"""

from __future__ import annotations

import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.generate import random_office
from fleet.messages import decode, encode, key_for
from fleet.transport import Bus, Inbound, TransportConfig
from fleet_basestation.node import BaseStation
from fleet_robot_agent.gate import StartGate
from fleet_robot_agent.node import AgentConfig, RobotAgent
from fleet_robot_agent.run import RobotConfig, RobotProcess

ROBOTS = ["r0", "r1", "r2", "r3"]

_event = st.one_of(
    st.tuples(st.just("token"), st.sampled_from(ROBOTS), st.booleans()),
    st.tuples(st.just("items"), st.integers(0, 3), st.just(None)),
    st.tuples(st.just("time"), st.floats(0.0, 1.0), st.just(None)),
)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(ROBOTS), st.lists(_event, max_size=40), st.floats(0.1, 2.0))
def test_gate_never_drops_reorders_or_leaks(me, events, bound):
    gate = StartGate(me, ROBOTS, bound)
    now, made, out, was_open = 0.0, 0, [], False
    for kind, a, b in events:
        before = len(out)
        if kind == "token":
            if a != me:
                out += gate.on_token(a, b)
        elif kind == "items":
            out += gate.pass_through(list(range(made, made + a)), now)
            made += a
        else:
            now += a
            out += gate.due(now)
        if len(out) > before and not was_open:
            # released: every peer not gone is heard, or the bound ran out, or ...
            heard_all = not [r for r in ROBOTS if r != me and r not in gate.seen and r not in gate.gone]
            timed = gate.since is not None and now - gate.since >= bound
            assert heard_all or timed, (gate.seen, gate.gone, now, gate.since)
        assert not was_open or gate.open, "the gate closed again"
        was_open = gate.open
        if gate.open:
            assert gate.held == []
    assert out + gate.held == list(range(made)), "items dropped, duplicated or reordered"


@pytest.fixture
def session():
    with Bus(TransportConfig()) as bus:  # a real, unconnected Zenoh session
        yield bus


def _first_planner(scn) -> tuple[str, dict]:
    """The robot whose initial plan publishes a path at once (its first leg waits for no
    peer), and that plan."""
    node = BaseStation(scn, "dpa-fmm", "m")
    for i in range(node.n):
        node.on_alive(i)
    plans = {robot: obj for kind, robot, obj in node.plan_round("initial plan") if kind == "plan"}
    scen = encode("fleet.Scenario", node.scenario_msg())
    for robot, plan in sorted(plans.items()):
        agent = RobotAgent(AgentConfig(robot, "m"))
        agent.on_scenario(decode(key_for("m", "scenario"), scen))
        if any(kind == "path" for kind, _ in agent.on_plan(plan)):
            return robot, plan
    raise AssertionError("no robot plans a leg without its peers' paths")


def _process(bus: Bus, scn, me: str, peer_wait: float) -> RobotProcess:
    """A robot process joined to mission "m" on ``bus`` (what _join does, without the query)."""
    rp = RobotProcess(RobotConfig(me, "m", peer_wait=peer_wait))
    rp.bus, rp.mission = bus, "m"
    rp.agent = RobotAgent(AgentConfig(me, "m"))
    rp.agent.on_scenario(decode(key_for("m", "scenario"), encode("fleet.Scenario", BaseStation(scn, "dpa-fmm", "m").scenario_msg())))
    rp.gate = StartGate(me, [f"r{i}" for i in range(len(scn.robots))], peer_wait / 2)
    rp.last_clock = time.monotonic()  # (what _loop sets: the idle timeout counts from it)
    bus.subscribe("fleet/m/robot/**")  # its own puts come back here
    return rp


def _puts(bus: Bus, wait: float) -> list[str]:
    """The keys of what the session put, within ``wait`` seconds."""
    keys, deadline = [], time.monotonic() + wait
    while time.monotonic() < deadline:
        item = bus.get(0.05)
        if item is not None and item.kind == "put":
            keys.append(item.key)
    return keys


def _plan_item(plan: dict) -> Inbound:
    return Inbound("put", key_for("m", "plan", plan["robot"]), encode("fleet.Plan", plan))


def _token(robot: str, alive: bool = True) -> Inbound:
    return Inbound("alive" if alive else "gone", key_for("m", "alive", robot), b"")


def test_first_paths_wait_for_every_peer_token(session):
    scn = random_office(4, seed=3)
    me, plan = _first_planner(scn)
    rp = _process(session, scn, me, peer_wait=60.0)
    peers = [f"r{i}" for i in range(len(scn.robots)) if f"r{i}" != me]
    assert len(peers) >= 2
    rp._on_item(_plan_item(plan))
    held = [kind for kind, _ in rp.gate.held]
    assert "path" in held
    assert _puts(session, 0.3) == [], "a path went out before any peer's token"
    for p in peers[:-1]:
        rp._on_item(_token(p))
    assert _puts(session, 0.3) == [], f"a path went out without {peers[-1]}'s token"
    rp._on_item(_token(peers[-1]))
    keys = _puts(session, 2.0)
    assert [k.split("/")[-1] for k in keys] == held and rp.gate.open
    assert all(k == key_for("m", "path", me) for k, kind in zip(keys, held) if kind == "path")


def test_a_peer_gone_is_not_waited_for_and_the_bound_lets_out(session, capfd):
    scn = random_office(4, seed=3)
    me, plan = _first_planner(scn)
    rp = _process(session, scn, me, peer_wait=0.8)  # bound 0.4 s
    peers = [f"r{i}" for i in range(len(scn.robots)) if f"r{i}" != me]
    rp._on_item(_token(peers[0], alive=False))  # gone: not waited for
    rp._on_item(_plan_item(plan))
    n_held = len(rp.gate.held)
    assert n_held and rp.gate.missing() == peers[1:]
    assert rp._on_time(time.monotonic()) is None and not rp.gate.open
    time.sleep(0.45)
    assert rp._on_time(time.monotonic()) is None and rp.gate.open
    assert len(_puts(session, 1.0)) == n_held
    assert f"{me}: no token from {peers[1:]} within 0.4 s" in capfd.readouterr().err


def test_a_process_joining_under_way_is_not_held(session):
    scn = random_office(4, seed=3)
    me, plan = _first_planner(scn)
    rp = _process(session, scn, me, peer_wait=60.0)
    rp._on_item(_plan_item(dict(plan, sim_time=12.5)))
    assert rp.gate.open and rp.gate.held == []
    assert any(k == key_for("m", "path", me) for k in _puts(session, 1.0))
