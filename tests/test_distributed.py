"""Distributed CA-FMM (Alg. 1) in the robot agents: each robot plans its legs in the
plan's priority order from the paths its peers publish (issue 15).

Node level (the state machines of this process, every message through the codec):
- every robot publishes a CA-FMM leg only after the paths of every leg before it, and
  the paths are the offline planner's, leg by leg, for every planner;
- after an obstacle the new plan round is planned once more in priority order: no leg
  published twice in a round;
- a peer's path lost on its way: a bounded wait, a plan from the paths it has and a
  note saying so; the lost path coming late makes that robot replan and starts one
  revision pass in priority order in every robot: the final paths are the offline ones
  and no leg goes out more than twice;
- with obstacle events (sensed, reported, replanned) the mission of nodes gives the
  offline mission's trajectories and metrics for every planner;
- fuzzed peer paths (a robot outside the mission, points off the map, a stale plan,
  another robot's priority) are dropped and counted, and change nothing.

Process level (slow): a path dropped by the transport's test hook in one robot process
(``FLEET_TEST_DROP``): that robot waits ``--peer-wait`` (a bound on silence: each
peer's path restarts it), plans from the other paths, says so on stderr, and the
mission ends; its line is in the mission's MCAP log (robot/<name>/log) and in
``fleet replay``'s timeline.
"""

from __future__ import annotations

import collections
import os
import re

import numpy as np
import pytest
from test_runtime import FAULT_LAYOUT, FAULT_SCN, _mission, _write_scenario
from test_tools_logs import _obstacle_near_path

from fleet.generate import random_office
from fleet.messages import decode, encode, key_for, schema_for_kind
from fleet.mission import problem_of, run_mission
from fleet.planning import plan
from fleet.recording import read_log
from fleet.scenario import build_grid, load_scenario, scenario_from_dict, scenario_to_dict
from fleet.simulate import position_at
from fleet.transport import DROP_ENV, MISS_ENV
from fleet_tools.logdata import read_mission_log, timeline
from harness.nodes import LoopbackBus as _LoopbackBus
from harness.nodes import run_nodes as _run_nodes

CA_PLANNERS = ("ca-fmm", "dp-fmm", "dpa-fmm")


class _OrderBus(_LoopbackBus):
    """A loopback bus that keeps every path published, in order: (robot, msg)."""

    def __init__(self, *a):
        super().__init__(*a)
        self.paths: list[tuple[str, dict]] = []
        self.plans: dict[tuple[int, str], dict] = {}

    def from_robot(self, robot, items):
        items = list(items)
        for kind, obj in items:
            if kind == "path":
                self.paths.append((robot, obj))
        super().from_robot(robot, items)

    def from_base(self, items):
        items = list(items)
        for kind, robot, obj in items:
            if kind == "plan":
                self.plans[(obj["seq"], robot)] = obj
        super().from_base(items)


def _assert_priority_order(bus: _OrderBus) -> None:
    """Each CA-FMM leg went out after every leg before it in its plan round."""
    seen: dict[int, set[int]] = collections.defaultdict(set)
    for robot, msg in bus.paths:
        leg = bus.plans[(msg["seq"], robot)]["legs"][msg["leg"]]
        assert leg["priority"] == msg["priority"]
        if leg["planner"] == "ca-fmm":
            missing = set(range(msg["priority"])) - seen[msg["seq"]] - {l["priority"] for l in bus.plans[(msg["seq"], robot)]["legs"]}
            assert not missing, f"{robot} published priority {msg['priority']} of plan {msg['seq']} before {sorted(missing)}"
        seen[msg["seq"]].add(msg["priority"])


@pytest.mark.parametrize("algorithm", CA_PLANNERS)
def test_agents_plan_in_priority_order_the_offline_paths(algorithm):
    scn = random_office(6, 2)
    base, bus = _run_nodes(scn, algorithm, bus_cls=_OrderBus)
    off = plan(problem_of(scn, build_grid(scn.map)), algorithm)
    _assert_priority_order(bus)
    got = {(robot, m["leg"]): np.array([[p["position"]["x"], p["position"]["y"]] for p in m["poses"]]) for robot, m in bus.paths if m["seq"] == 0}
    want = {(f"r{i}", k): leg.path for i, rp in enumerate(off.robots) for k, leg in enumerate(rp.legs)}
    assert got.keys() == want.keys()
    for key in want:
        assert np.array_equal(got[key], want[key]), f"{key}: the agent's path is not the offline one"
    # the planning order really is a chain: some leg waited for a peer's path
    assert sum(leg.planner == "ca-fmm" for rp in off.robots for leg in rp.legs) >= 3
    assert base.metrics().as_dict() == run_mission(scn, algorithm).metrics.as_dict()


def _obstacle_office():
    """random_office(4, 1) with a glass wall beside a path at t = 10 s (sensed, reported,
    replanned)."""
    scn = random_office(4, 1)
    sd = scenario_to_dict(scn)
    sd["events"] = [{"time": 10.0, "type": "obstacle", "walls": [_obstacle_near_path(scn, run_mission(scn, "dpa-fmm").rows, 10.0)]}]
    return scenario_from_dict(sd)


@pytest.mark.parametrize("algorithm", ["ca-fmm", "dpa-fmm"])
def test_after_an_obstacle_every_leg_is_planned_once_more_in_priority_order(algorithm):
    """The obstacle's replan is a new plan round: the robots plan it again, in priority
    order, from each other's new paths; no leg goes out twice in a round (no cascade)."""
    scn = _obstacle_office()
    base, bus = _run_nodes(scn, algorithm, bus_cls=_OrderBus)
    assert base.seq >= 1 and any(e["type"] == "obstacle" for e in bus.events)
    _assert_priority_order(bus)
    sent = collections.Counter((robot, m["seq"], m["leg"]) for robot, m in bus.paths)
    assert max(sent.values()) == 1, [k for k, n in sent.items() if n > 1]
    assert sum(a.revisions for a in bus.agents.values()) == 0
    with_legs = {s for (s, r), p in bus.plans.items() if p["legs"]}
    assert {s for _, s, _ in sent} == with_legs and len(with_legs) >= 2
    assert base.metrics().as_dict() == run_mission(scn, algorithm).metrics.as_dict()


def _random_obstacles(seed: int):
    """A seeded office with 1-3 obstacle events at random times: a concrete or glass
    wall 3 m long across a point some robot's offline path passes 1 s after the event."""
    rng = np.random.default_rng(seed)
    scn = random_office(int(rng.integers(3, 7)), seed)
    rows = run_mission(scn, "dpa-fmm").rows
    events = []
    for _ in range(int(rng.integers(1, 4))):
        r = rows[int(rng.integers(len(rows)))]
        t_e = float(rng.uniform(0.0, r[-1, 0]))
        p = position_at(r, t_e + 1.0)[0]
        ang = rng.uniform(0.0, np.pi)
        d = 1.5 * np.array([np.cos(ang), np.sin(ang)])
        a, b = p - d, p + d
        wall = {"from": [round(float(a[0]), 2), round(float(a[1]), 2)], "to": [round(float(b[0]), 2), round(float(b[1]), 2)], "material": str(rng.choice(["glass", "concrete"]))}
        events.append({"time": round(t_e, 2), "type": "obstacle", "walls": [wall]})
    sd = scenario_to_dict(scn)
    sd["events"] = events
    return scenario_from_dict(sd)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["fmm", "ca-fmm", "dp-fmm", "dpa-fmm"])
def test_lockstep_equals_offline_with_obstacle_events(algorithm):
    """With obstacle events the mission of nodes gives the offline mission's trajectories,
    visits and metrics exactly: the offline mission replans at the tick a robot comes
    within sensing range of a new wall, as the robots report it. (Seeds where no link
    breaks before the wall is sensed: a robot that loses coverage to a wall nobody has
    reported drives back, which the offline mission does not simulate.)

    One seeded office per planner: seed 4, whose three obstacle events are each sensed
    and replanned for under every planner. (Seed 18, two more events in another office,
    ran too until CI had to finish in 10 minutes: the same property on a second sample.)"""
    replans = 0
    # Seed 4 replans 3 times under every planner (18: twice; 2 and 3: once or never).
    for seed in (4,):
        scn = _random_obstacles(seed)
        off = run_mission(scn, algorithm)
        base, bus = _run_nodes(scn, algorithm)
        assert not [e for e in bus.events if e["type"] == "recovery"], seed
        tr = base.trajectories()
        assert [r.shape for r in tr] == [r.shape for r in off.rows], seed
        for a, b in zip(tr, off.rows):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
        visits = sorted(base.visits, key=lambda v: (v.time, v.goal))
        assert [(v.goal, v.robot) for v in visits] == [(v.goal, v.robot) for v in off.visits], seed
        np.testing.assert_allclose([v.time for v in visits], [v.time for v in off.visits], rtol=0, atol=1e-9)
        assert base.metrics().as_dict() == off.metrics.as_dict(), seed
        # one map epoch per replan, from the tick the walls were sensed
        assert sorted({t for t, _ in base.epochs}) == [p.start for p in off.parts], seed
        replans += len(off.parts) - 1
    assert replans >= 3  # the obstacles were sensed and replanned for


def _chain(scn, algorithm):
    """(first, last): the robot of priority 0 and the robot of the last CA-FMM leg that
    is not its own, in the offline plan."""
    off = plan(problem_of(scn, build_grid(scn.map)), algorithm)
    legs = sorted((leg.priority, f"r{i}") for i, rp in enumerate(off.robots) for leg in rp.legs)
    first = legs[0][1]
    last = [r for _, r in legs if r != first][-1]
    return first, last


class _DropBus(_OrderBus):
    """Loses the paths of plan 0 from ``src`` to ``dst``; on a stall the waiting robots
    stop waiting (as their process does past --peer-wait), and with ``late`` the lost
    paths are then delivered."""

    src = dst = None
    late = False

    def __init__(self, *a):
        super().__init__(*a)
        self.lost: list[dict] = []
        self.stalls = 0

    def drops(self, to, msg):
        if to == self.dst and msg["robot"] == self.src and msg["seq"] == 0:
            self.lost.append(msg)
            return True
        return False

    def stalled(self):
        # As the processes' bound on silence (each path heard restarts it): the robot at
        # the head of the chain of waits gives up first; the others then hear its path.
        self.stalls += 1
        waiting = [(min(a.missing()), name) for name, a in self.agents.items() if a.waiting and a.missing()]
        if waiting:
            name = min(waiting)[1]
            self.from_robot(name, self.agents[name].stop_waiting(5.0))
        if self.late:
            agent = self.agents[self.dst]
            for msg in self.lost:
                self.from_robot(self.dst, agent.on_peer_path(msg))
            self.lost = []


@pytest.mark.parametrize("late", [False, True], ids=["lost", "late"])
@pytest.mark.parametrize("algorithm", ["ca-fmm", "dp-fmm"])
def test_a_lost_peer_path_gives_a_bounded_wait_and_a_plan_from_the_others(algorithm, late):
    scn = random_office(6, 2)
    src, dst = _chain(scn, algorithm)
    bus_cls = type("Bus", (_DropBus,), {"src": src, "dst": dst, "late": late})
    base, bus = _run_nodes(scn, algorithm, bus_cls=bus_cls)
    agent = bus.agents[dst]
    assert bus.stalls >= 1 and base.done and base.seq == 0
    said = [n for n in agent.notes if "waited" in n]
    assert len(said) == 1 and f"{dst}: plan 0" in said[0], agent.notes
    off = plan(problem_of(scn, build_grid(scn.map)), algorithm)
    first = min(m["leg"] for r, m in bus.paths if r == dst)
    leg = off.robots[int(dst[1:])].legs[first]
    sent = collections.Counter((r, m["leg"]) for r, m in bus.paths)
    if not late:
        # planned from the other paths: not the offline coverage (the lost one's is not in it)
        assert agent.round.used[first] != (leg.sources, leg.standing)
        assert agent.revisions == 0 and max(sent.values()) == 1
    else:
        # The late path: the legs planned without it are planned again with it (the
        # coverage is the offline one), each leg published at most twice in the round.
        assert agent.round.used[first] == (leg.sources, leg.standing)
        assert max(sent.values()) <= 2, sent
        # It came before the leg began (right after the wait gave up): the mission is
        # the offline one again.
        assert base.metrics().as_dict() == run_mission(scn, algorithm).metrics.as_dict()


def _final_paths(bus, seq=0):
    """(robot, leg) -> the last path published for it in plan ``seq``."""
    return {(r, m["leg"]): np.array([[p["position"]["x"], p["position"]["y"]] for p in m["poses"]]) for r, m in bus.paths if m["seq"] == seq}


@pytest.mark.parametrize("algorithm, n_goals, seed, src, dst", [("dp-fmm", 5, 4, "r1", "r3"), ("dp-fmm", 5, 7, "r1", "r0"), ("dpa-fmm", 6, 8, "r0", "r1"), ("ca-fmm", 5, 7, "r4", "r0")])
def test_a_late_path_starts_one_revision_pass_in_priority_order(algorithm, n_goals, seed, src, dst):
    """A path that comes after a robot planned without it: that robot replans its legs
    after it, and its changed leg starts one revision pass in every robot: each leg after
    the change is published once more, in priority order (after the pass's paths of every
    leg between), replanned when its coverage changed. Every final path is the offline
    planner's, no leg goes out more than twice, and the robots' log lines say so."""
    scn = random_office(n_goals, seed)
    base, bus = _run_nodes(scn, algorithm, bus_cls=type("Bus", (_DropBus,), {"src": src, "dst": dst, "late": True}))
    assert bus.stalls >= 1 and base.done and base.seq == 0
    passes = {r: a.round.revision.start for r, a in bus.agents.items() if a.round.revision is not None}
    assert dst in passes and len(passes) >= 2, passes  # the revision reached robots after it
    off = plan(problem_of(scn, build_grid(scn.map)), algorithm)
    final = _final_paths(bus)
    for i, rp in enumerate(off.robots):
        for k, leg in enumerate(rp.legs):
            assert np.array_equal(final[(f"r{i}", k)], leg.path), (f"r{i}", k)
    sent = collections.Counter((r, m["leg"]) for r, m in bus.paths if m["seq"] == 0)
    assert max(sent.values()) == 2, sent
    # Priority order: when a leg's second path went out, every other robot's leg between
    # its robot's pass start and it had its final path out already (it was planned from
    # the settled paths before it).
    owner = {leg.priority: (f"r{i}", k) for i, rp in enumerate(off.robots) for k, leg in enumerate(rp.legs)}
    now, seen = {}, collections.Counter()
    for r, m in bus.paths:
        key = (r, m["leg"])
        seen[key] += 1
        now[key] = np.array([[p["position"]["x"], p["position"]["y"]] for p in m["poses"]])
        if seen[key] == 2:
            q = m["priority"]
            for p in range(passes[r] + 1, q):
                if owner[p][0] != r:
                    assert owner[p] in now and np.array_equal(now[owner[p]], final[owner[p]]), (r, q, p)
    assert any("revision pass" in n for n in bus.agents[dst].notes), bus.agents[dst].notes
    assert base.metrics().as_dict() == run_mission(scn, algorithm).metrics.as_dict()


def _path_msg(agent_name, seq, leg, priority, points):
    def pose(x, y):
        return {"position": {"x": x, "y": y, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}

    return {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "map", "poses": [pose(*p) for p in points], "mission": "equiv",
            "robot": agent_name, "seq": seq, "leg": leg, "priority": priority, "depart": 0.0, "sim_time": 0.0}


def test_fuzzed_peer_paths_are_dropped_and_counted():
    """After a mission with a replan: paths from robots outside the mission or from
    itself, points off the map, an older plan, another robot's priority are dropped
    (ValueError) and counted by reason; the peers' legs it holds do not change."""
    scn = _obstacle_office()
    base, bus = _run_nodes(scn, "ca-fmm")
    name, agent = "r0", bus.agents["r0"]
    seq = agent.seq
    assert seq >= 1
    before = {k: v.path.copy() for k, v in agent.heard.items()}
    peer, q = next((v.robot, k[1]) for k, v in agent.heard.items() if k[0] == seq)
    other = next(f"r{i}" for i in range(len(scn.robots)) if f"r{i}" not in (peer, name))
    inside = [list(scn.robots[1]), list(scn.goals[0])]
    cases = {
        "robot": [_path_msg(f"r{len(scn.robots)}", seq, 0, q, inside), _path_msg("scout", seq, 0, q, inside), _path_msg(name, seq, 0, q, inside)],
        "map": [_path_msg(peer, seq, 0, q, [inside[0], [1e5, 1e5]]), _path_msg(peer, seq, 0, q, [])],
        "stale": [_path_msg(peer, seq - 1, 0, q, inside), _path_msg(other, 0, 0, 0, inside)],
        "priority": [_path_msg(other, seq, 0, q, inside)],
    }
    for reason, msgs in cases.items():
        for m in msgs:
            m = decode(key_for("equiv", "path", m["robot"]), encode(schema_for_kind("path"), m))
            with pytest.raises(ValueError):
                agent.on_peer_path(m)
        assert agent.dropped[reason] == len(msgs), (reason, agent.dropped)
    assert agent.heard.keys() == before.keys()
    assert all(np.array_equal(agent.heard[k].path, before[k]) for k in before)


def _mission_losing_paths(tmp_path, hook: str, peer_wait: str):
    """A CA-FMM mission of processes where the robot of the last CA-FMM leg loses the
    paths of the robot of priority 0 by the transport's test hook ``hook`` (DROP_ENV or
    MISS_ENV): (scenario, that robot, the base station's exit, the robots', the log)."""
    scn_path = _write_scenario(tmp_path / "s.yaml", *FAULT_SCN, layout=FAULT_LAYOUT)
    scn = load_scenario(scn_path)
    src, dst = _chain(scn, "ca-fmm")
    env = dict(os.environ, **{hook: f"fleet/*/robot/{src}/path"})
    with _mission(tmp_path, scn_path, len(scn.robots), algorithm="ca-fmm", robot_extra=("--peer-wait", peer_wait), robot_env={dst: env}) as m:
        code = m["base"].wait(timeout=120)
        robots = [p.wait(timeout=30) for p in m["robots"]]
    return scn, dst, code, robots, m["log"]


@pytest.mark.slow
def test_a_robot_that_missed_a_path_asks_its_peers_and_plans_the_offline_leg(tmp_path, capfd):
    """Real processes: the robot of the last CA-FMM leg misses every path sample of the
    robot of priority 0 (the transport's test hook: as if they were put before it
    subscribed, a late join or a restart mid-round). Its leg waits half a second, it
    queries its peers (robot_agent.catchup), gets the path from that robot, and plans
    the offline planner's leg: no bounded wait, no line saying it planned without it."""
    scn, dst, code, robots, log_path = _mission_losing_paths(tmp_path, MISS_ENV, "30")
    err = capfd.readouterr().err
    off = plan(problem_of(scn, build_grid(scn.map)), "ca-fmm")
    assert code == 0 and robots == [0] * len(robots), (code, robots, err[-3000:])
    assert f"{dst}: the transport's test hook dropped" in err  # it did miss the samples
    assert "waited" not in err, err[-3000:]
    paths = [msg.obj for msg in read_log(log_path).messages if msg.topic.endswith(f"/robot/{dst}/path") and msg.obj["seq"] == 0]
    want = off.robots[int(dst[1:])].legs
    assert sorted(p["leg"] for p in paths) == list(range(len(want))), paths
    for p in paths:
        got = np.array([[q["position"]["x"], q["position"]["y"]] for q in p["poses"]])
        assert np.array_equal(got, np.asarray(want[p["leg"]].path)), p["leg"]


@pytest.mark.slow
def test_a_path_dropped_by_the_transport_hook_gives_a_bounded_wait(tmp_path, capfd):
    """Real processes: the robot of the last CA-FMM leg drops every path of the robot
    of priority 0 (the transport's test hook; its catch-up query gets no answer from that
    robot either); it waits --peer-wait (3 s) past the last path it heard, plans from
    the paths it has, says so on stderr, and the mission ends."""
    _, dst, code, robots, log_path = _mission_losing_paths(tmp_path, DROP_ENV, "3")
    err = capfd.readouterr().err
    assert code in (0, 5) and robots == [0] * len(robots), (code, robots, err[-3000:])
    said = [line for line in err.splitlines() if line.startswith(f"{dst}: plan 0: waited")]
    assert len(said) == 1, err[-3000:]
    m = re.search(r"waited ([0-9.]+) s .* without the legs of priorities \[([0-9, ]*)\]", said[0])
    assert m and 3.0 <= float(m.group(1)) < 6.0 and 0 in [int(v) for v in m.group(2).split(",")], said
    assert f"{dst}: the transport's test hook dropped" in err
    # ... and into the mission's log: the robot's own line on robot/<dst>/log, in replay's timeline
    ml = read_mission_log(log_path)
    lines = [ln for ln in ml.logs if ln.name == dst and "waited" in ln.message]
    assert len(lines) == 1 and lines[0].level == 3 and lines[0].message == said[0], [ln.message for ln in ml.logs]
    assert any(e.kind == "warning" and e.robot == int(dst[1:]) and "waited" in e.text for e in timeline(ml))
    # every CA-FMM leg's coverage message carried its strongest field, and the log reader counts them
    n_legs = sum(len(p.legs) for p in ml.plans if p.seq == 0)
    assert ml.strongest.get(0, 0) >= n_legs > 0, (ml.strongest, n_legs)
