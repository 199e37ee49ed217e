"""The distributed runtime: base station and robot agents as state machines (in-process,
messages through the real codec) and as real OS processes over Zenoh, recorded to MCAP.

- node-level equivalence with the offline ``run_mission`` (every planner, two offices);
- ``fleet mission`` end to end: metrics as ``fleet plan``, a complete log whose every
  message decodes, the mission's events, the scenario in the log's metadata;
- faults: kill -9 and SIGSTOP of a robot (lost, replanned, mission completed), kill -9
  of the base station (robots leave by themselves, the log is salvaged and recovered),
  invalid payloads from a rogue Zenoh session, Ctrl-C of ``fleet mission``.

Process tests are marked slow. Every subprocess is bounded by timeouts and killed in a
``finally``; each test checks at its end that no process it started is left.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.generate import random_office
from fleet.messages import decode, encode, key_for
from fleet.mission import run_mission
from fleet.planning import ALGORITHMS
from fleet.recording import read_log, recover
from fleet.scenario import load_scenario, scenario_from_dict, scenario_to_dict
from fleet.transport import Bus, TransportConfig, free_port
from fleet_basestation.launch import LaunchConfig, spawn_base, spawn_robot
from fleet_basestation.node import BaseStation
from fleet_robot_agent.node import AgentConfig, RobotAgent
from fleet_tools.cli import main as cli_main
from fleet_tools.logdata import read_mission_log
from harness.nodes import run_nodes as _run_nodes
from harness.nodes import start_nodes as _start_nodes
from harness.procs import Watch, processes_named, reap
from harness.procs import wait_listening as _wait_listening

PY = sys.executable
METRICS = ("d_max", "d_tot", "T", "C_mean", "C_min", "O_mean", "R", "goal_link")

# Small offices. (3 goals, seed 4) with dpa-fmm: r1 visits goals 1 and 2 (t = 62 s and
# 104 s), and after r1 is lost at any time before its first visit the two remaining
# robots can still serve every goal connected (checked in-process for kills between
# t = 1 s and t = 60 s), so the fault tests can demand that the replan completes.
FAULT_SCN = (3, 4)
# The fault tests' timings (cut at 20 s, back at 45 s, ...) were laid out on this
# office of the tree layout, where the mission runs 64 s; the equivalence tests use
# the default office layout.
FAULT_LAYOUT = "tree"
FAULT_ROBOT = 1
EQUIV_SCNS = [(4, 1), (3, 4)]


# ------------------------------------------------------------------ helpers


def _unique(tag: str) -> str:
    return f"rt-{tag}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def _write_scenario(path: Path, n_goals: int, seed: int, layout: str = "office") -> Path:
    scn = random_office(n_goals, seed, layout=layout)
    path.write_text(yaml.safe_dump(scenario_to_dict(scn)))
    return path


@pytest.fixture(scope="module")
def fault_scenario(tmp_path_factory):
    """(yaml path, scenario, offline dpa-fmm result) of the fault-test office."""
    p = _write_scenario(tmp_path_factory.mktemp("scn") / "fault.yaml", *FAULT_SCN, layout=FAULT_LAYOUT)
    scn = load_scenario(p)
    return p, scn, run_mission(scn, "dpa-fmm")


_reap = reap
_processes_named = processes_named


def _kill_named(text: str) -> None:
    for pid, _ in _processes_named(text):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def _events(log) -> list:
    """(log_time_ns, event dict) of every fleet.Event in the log, in log-time order."""
    out = [(m.log_time_ns, decode(m.topic, m.data)) for m in log.messages if m.topic.endswith("/base/event")]
    return sorted(out, key=lambda e: e[0])


@contextlib.contextmanager
def _mission(tmp_path, scn_path, n_robots, algorithm="dpa-fmm", base_extra=(), robot_extra=(), robot_env=None):
    """A base station, a Watch on it, then ``n_robots`` robot agents, on a free loopback port.
    Everything is killed on the way out, before the Watch closes (a Zenoh session close
    waits for a stopped peer)."""
    port = free_port()
    mission = _unique("m")
    log = tmp_path / f"{mission}.mcap"
    cfg = LaunchConfig(str(scn_path), algorithm, timeout=90.0)
    procs = []
    try:
        procs.append(spawn_base(cfg, port, mission, str(log), extra=("--quiet", *base_extra)))
        _wait_listening(port, procs[0], timeout=60)
        watch = Watch(f"tcp/127.0.0.1:{port}", mission).__enter__()
        try:
            watch.wait_connected(timeout=30, alive=procs)
            for i in range(n_robots):
                procs.append(spawn_robot(f"r{i}", port, mission, extra=robot_extra, env=(robot_env or {}).get(f"r{i}")))
            yield dict(port=port, mission=mission, log=log, base=procs[0], robots=procs[1:], procs=procs, watch=watch)
        finally:
            _reap(procs)
            watch.__exit__(None, None, None)
    finally:
        _reap(procs)


def _assert_all_ended(procs, mission: str) -> None:
    assert all(p.returncode is not None for p in procs), [p.args[:5] for p in procs if p.returncode is None]
    assert not _processes_named(mission), _processes_named(mission)


# ------------------------------------------------------------------ 1. node-level equivalence


def _assert_same_visits(base: BaseStation, off, label: str = "") -> None:
    """The base station's visits are the offline ones: same goals, robots, order, times (1e-9 s)."""
    got = [(v.goal, v.robot, v.time) for v in sorted(base.visits, key=lambda v: (v.time, v.goal))]
    want = [(v.goal, v.robot, v.time) for v in sorted(off.visits, key=lambda v: (v.time, v.goal))]
    ok = len(got) == len(want) and all(a[:2] == b[:2] and abs(a[2] - b[2]) <= 1e-9 for a, b in zip(got, want))
    assert ok, f"{label} visits (goal, robot, t): runtime {got} != offline {want}"
    assert sorted(base.visited) == sorted(g for g, _, _ in want)


@pytest.fixture(scope="module")
def equiv_scenarios():
    return {k: random_office(*k) for k in EQUIV_SCNS}


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("which", EQUIV_SCNS, ids=lambda k: f"g{k[0]}s{k[1]}")
def test_nodes_in_process_equal_offline_mission(equiv_scenarios, which, algorithm):
    scn = equiv_scenarios[which]
    base, bus = _run_nodes(scn, algorithm)
    off = run_mission(scn, algorithm)
    assert base.metrics().as_dict() == off.metrics.as_dict()
    _assert_same_visits(base, off)
    for i, (got, want) in enumerate(zip(base.trajectories(), off.rows)):
        assert got.shape == want.shape and np.allclose(got, want, rtol=0, atol=1e-9), f"r{i}: trajectory differs from the offline one"
    # every kind of message went through the codec
    assert {"plan", "clock", "event", "pose", "rss"} <= set(bus.decoded)
    assert bus.decoded["path"] > 0


def test_nodes_equal_offline_when_a_robot_starts_on_a_goal():
    """Robots listed in the scenario, one of them standing on goal 0 from the start.
    Offline, DPA-FMM has that robot wait and visit goal 0 when its relay is in place
    (t ~ 35 s, connected); the distributed run must record the same visit."""
    d = scenario_to_dict(random_office(4, 1))
    d["robots"] = [list(d["goals"][0])] + [list(d["base_station"])] * 4
    scn = scenario_from_dict(d)
    for algorithm in ALGORITHMS:
        base, _ = _run_nodes(scn, algorithm)
        off = run_mission(scn, algorithm)
        _assert_same_visits(base, off, algorithm)
        assert base.metrics().as_dict() == off.metrics.as_dict(), algorithm


@pytest.mark.parametrize("cut_at,back_at,restart", [(2.0, 6.0, False), (10.0, 10.5, False), (20.0, 45.0, False), (10.0, 20.0, True)])
def test_a_robot_cut_off_and_back_rejoins_the_mission(fault_scenario, cut_at, back_at, restart):
    """Node level: r1's link is cut at t = cut_at (the base station sees its token go)
    and restored at back_at. While cut r1 stands still; back, it is planned for again,
    the two copies of its trajectory (its own, the base station's) agree, and the
    mission ends with every goal visited. ``restart``: r1 comes back as a new process
    (no memory of its past), which starts where the base station last saw it."""
    _, scn, _ = fault_scenario
    mission = "rejoin"
    base, agents, bus = _start_nodes(scn, "dpa-fmm", mission)  # (bus.cut: robots off the network)
    scen = encode("fleet.Scenario", base.scenario_msg())
    events = []
    seq_at_back = None
    for _ in range(10_000):
        if base.done:
            break
        t = base.tick * base.dt
        if t == cut_at:
            seen = base.pos[1].copy()  # its pose of this tick: where the base station last saw it
            bus.cut.add("r1")
            out = base.on_gone(1)
            events += out
            bus.from_base(out)
        if t == back_at:
            if restart:
                old = agents["r1"]
                agents["r1"] = RobotAgent(AgentConfig("r1", mission, 0))
                agents["r1"].on_scenario(decode(key_for(mission, "scenario"), scen))
                before = np.asarray(base.rows[1])
            bus.cut.discard("r1")
            for a in agents.values():
                a.on_peer_alive("r1")
            out = base.on_alive(1)
            events += out
            bus.from_base(out)
            bus.from_robot("r1", [agents["r1"].hello()])  # as robot_agent.run does on seeing the base station again
            seq_at_back = base.seq
        assert base.tick_complete(), f"tick {base.tick} incomplete"
        out = base.next()
        events += out
        bus.from_base(out)
        bus.pump()
    assert base.done, "the mission did not end"
    types = [(o["type"], o["robot"]) for k, _, o in events if k == "event"]
    assert ("robot_lost", "r1") in types and ("robot_rejoined", "r1") in types, types
    assert base.rejoined == [(1, cut_at, back_at)] and base.lost == {}
    replans = [o["detail"] for k, _, o in events if k == "event" and o["type"] == "replan"]
    assert any(d.startswith("r1 rejoined") for d in replans), replans
    # back in the plan: the first plan after the rejoin has a message for r1
    assert any(k == "plan" and who == "r1" and o["seq"] > seq_at_back for k, who, o in events), "r1 got no plan after rejoining"
    assert base.visited == set(range(len(scn.goals))), base.visited
    rows = np.asarray(base.rows[1])
    # (replanned from the pose of the first tick after its hello: one tick after back_at)
    during = rows[(rows[:, 0] >= cut_at - 1e-9) & (rows[:, 0] <= back_at + base.dt + 1e-9)]
    assert len(during) >= 1 and np.ptp(during[:, 1:], axis=0).max() == 0.0, during
    assert rows[:, 0].min() == 0.0 and (np.diff(rows[:, 0]) >= 0).all()
    own = agents["r1"].rows
    own = own[own[:, 0] <= base.tick * base.dt]
    if restart:
        # the new process knows only its life since back_at; before, the old one's rows
        # (its first plan comes with the tick after its hello). It starts at the pose the
        # base station last saw (the old process's position at cut_at), which need not
        # be a row of the trajectory: rows are the path's vertices, and at cut_at the
        # robot may be between two.
        t_new = own[0, 0]
        assert np.allclose(seen, old.position(cut_at), atol=1e-9), (seen, old.position(cut_at))
        assert back_at <= t_new <= back_at + base.dt and np.array_equal(own[0, 1:], seen), (own[:2], seen, before[-1])
        assert np.array_equal(np.unique(own, axis=0), np.unique(rows[rows[:, 0] >= t_new], axis=0))
        assert np.array_equal(rows[rows[:, 0] < back_at], before[before[:, 0] < back_at])
    else:
        assert np.array_equal(np.unique(own, axis=0), np.unique(rows, axis=0)), "the base station's copy of r1's trajectory differs from r1's own"
    m = base.metrics()
    assert 0.0 <= m.C_min <= m.C_mean <= 1.0


# ------------------------------------------------------------------ 2. fleet mission end to end


def _table(text: str, label: str) -> dict:
    """The row ``label`` of a metrics table printed by fleet.report.metrics_table."""
    lines = text.splitlines()
    for k, line in enumerate(lines):
        if line.split()[:1] == ["algorithm"]:
            header = line.split()
            for row in lines[k + 2 :]:
                cells = row.split()
                if cells[:1] == [label]:
                    assert len(cells) == len(header), row
                    return dict(zip(header[1:], cells[1:]))
    raise AssertionError(f"no table row {label!r} in:\n{text}")


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["dpa-fmm"])
def test_fleet_mission_end_to_end(tmp_path, fault_scenario, capsys, algorithm):
    """``fleet mission`` gives ``fleet plan``'s trajectories and metrics, with each robot's
    CA-FMM paths computed in its own process from its peers' published paths, in the
    plan's priority order (the log's path messages, by receive time).

    One planner as processes: dpa-fmm, the default, whose plan here has four CA-FMM legs
    and a robot with two of them. Every planner's nodes give the offline mission
    in-process (test_nodes_in_process_equal_offline_mission, through the real codec), and
    tests/test_distributed.py checks the priority order of every CA-FMM planner's legs."""
    scn_path, scn, _ = fault_scenario
    off = run_mission(scn, algorithm)
    mission = _unique("cli")
    log = tmp_path / "m.mcap"
    proc = subprocess.Popen(
        [PY, "-m", "fleet", "mission", str(scn_path), "-a", algorithm, "--log", str(log), "--mission", mission, "--timeout", "90"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
    )
    try:
        out, err = proc.communicate(timeout=120)
    finally:
        _reap([proc])
        _kill_named(mission)
    assert proc.returncode == 0, err
    assert cli_main(["plan", str(scn_path), "-a", algorithm]) == 0
    planned = capsys.readouterr().out
    assert _table(out, algorithm) == _table(planned, algorithm), (out, planned)
    ml = read_mission_log(log, rss=False)
    assert len(ml.rows) == len(off.rows)
    for i, (got, want) in enumerate(zip(ml.rows, off.rows)):
        assert got.shape == want.shape and np.allclose(got, want, rtol=0, atol=1e-9), f"r{i}: trajectory differs from fleet plan's"

    lg = read_log(log)
    assert lg.complete, lg.error
    pfx = f"fleet/{mission}/"
    topics = set(lg.topics)
    plans = {}
    for i in range(len(scn.robots)):
        for t in (f"base/plan/r{i}", f"robot/r{i}/pose", f"robot/r{i}/rss"):
            assert pfx + t in topics, t
    for t in ("base/clock", "base/event", "base/scenario"):
        assert pfx + t in topics, t
    for m in lg.messages:
        if m.topic.startswith(pfx):
            obj = decode(m.topic, m.data)
            if "/base/plan/" in m.topic:
                plans[obj["robot"]] = obj
        else:
            m.decoded()  # /log: foxglove.Log
    movers = [r for r, p in plans.items() if p["legs"]]
    assert movers and all(pfx + f"robot/{r}/path" in topics for r in movers)
    # Priority order: a CA-FMM leg reached the log after every other robot's leg before it.
    heard: set[int] = set()
    for m in sorted((m for m in lg.messages if m.topic.endswith("/path") and m.topic.startswith(pfx)), key=lambda m: m.log_time_ns):
        p = decode(m.topic, m.data)
        legs = plans[p["robot"]]["legs"]
        if legs[p["leg"]]["planner"] == "ca-fmm":
            lack = set(range(p["priority"])) - heard - {l["priority"] for l in legs}
            assert not lack, f"{p['robot']}'s leg of priority {p['priority']} logged before those of priorities {sorted(lack)}"
        heard.add(p["priority"])
    assert len(heard) == sum(len(p["legs"]) for p in plans.values())
    ev = [e for _, e in _events(lg)]
    types = [e["type"] for e in ev]
    assert types[0] == "mission_start" and "plan" in types and types[-1] == "mission_done", types
    reached = [e["goals"][0] for e in ev if e["type"] == "goal_reached"]
    assert sorted(reached) == list(range(len(scn.goals)))  # one per goal
    assert "fleet.scenario" in lg.metadata
    assert yaml.safe_load(lg.metadata["fleet.scenario"]["yaml"]) == scenario_to_dict(scn)
    assert lg.metadata["fleet.result"]["invalid_messages"] == "0"
    assert {k: lg.metadata["fleet.result"][k] for k in METRICS} == {k: str(v) for k, v in off.metrics.as_dict().items()}
    assert not _processes_named(mission)


@pytest.mark.slow
@pytest.mark.parametrize("module", ["fleet_basestation", "fleet_robot_agent"])
def test_process_help(module):
    r = subprocess.run([PY, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "usage" in r.stdout.lower()


# ------------------------------------------------------------------ 3./4. a robot lost


def _robot_lost_checks(lg, victim: str, t_fault_ns: int, bound_s: float):
    """Events of a mission where ``victim`` was lost: returns (detection s, lost goals)."""
    ev = _events(lg)
    lost = [(t, e) for t, e in ev if e["type"] == "robot_lost"]
    assert [e["robot"] for _, e in lost] == [victim], [e for _, e in lost]
    t_lost, e_lost = lost[0]
    detect = (t_lost - t_fault_ns) / 1e9
    assert 0 <= detect < bound_s, f"robot_lost {detect:.3f} s after the fault"
    replans = [(t, e) for t, e in ev if e["type"] == "replan" and t >= t_lost]
    assert replans, "no replan after robot_lost"
    _, e_re = replans[0]
    assert f"{victim} lost" in e_re["detail"]
    assert ev[-1][1]["type"] == "mission_done"
    lost_goals = set(e_lost["goals"])
    assert lost_goals, f"{victim} had no unvisited goal when it was lost: the fault came too late"
    # the goals the replan leaves unvisited (unservable connected, shut off, shadowed): its field
    feasible = (set(e_re["goals"]) - set(e_re.get("unserved", ()))) & lost_goals
    # In this office the two remaining robots can serve every goal (see FAULT_SCN).
    assert feasible == lost_goals, e_re["detail"]
    after = {e["goals"][0]: e["robot"] for t, e in ev if e["type"] == "goal_reached" and t >= t_lost}
    for g in feasible:
        assert g in after, f"goal {g} of {victim} never reached after the replan"
        assert after[g] != victim
    return detect, lost_goals


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["kill", "stop"])
def test_robot_lost_mid_mission_is_replanned(tmp_path, fault_scenario, capfd, fault):
    scn_path, scn, _ = fault_scenario
    victim = f"r{FAULT_ROBOT}"
    with _mission(tmp_path, scn_path, len(scn.robots)) as m:
        v, w = m["robots"][FAULT_ROBOT], m["watch"]
        w.wait_sim_time(2.0, timeout=60, alive=m["procs"])
        os.kill(v.pid, signal.SIGKILL if fault == "kill" else signal.SIGSTOP)
        t_fault = time.time_ns()
        code = m["base"].wait(timeout=60)
        others = [p.wait(timeout=20) for k, p in enumerate(m["robots"]) if k != FAULT_ROBOT]
    procs = m["procs"]
    out = capfd.readouterr().out
    assert code == 0, out
    assert others == [0] * len(others)
    assert re.search(rf"robots lost: {victim} at t = ", out), out
    assert "goals not visited" not in out, out
    lg = read_log(m["log"])
    assert lg.complete, lg.error
    bound = 2.5 if fault == "kill" else 5.0
    detect, lost_goals = _robot_lost_checks(lg, victim, t_fault, bound)
    print(f"\n{fault}: robot_lost {detect * 1000:.0f} ms after the fault; goals taken over: {sorted(lost_goals)}")
    reached = {e["goals"][0] for _, e in _events(lg) if e["type"] == "goal_reached"}
    assert reached == set(range(len(scn.goals)))
    assert "fleet.result" in lg.metadata
    _assert_all_ended(procs, m["mission"])


# ------------------------------------------------------------------ 5. the base station killed


@pytest.mark.slow
def test_base_station_killed_robots_leave_and_log_is_salvaged(tmp_path, fault_scenario):
    scn_path, scn, _ = fault_scenario
    # dt 0.1 s: five times the ticks, so the kill finds the recorder in full flow; paced at
    # 20 simulated seconds a second, so the ~65 s mission outlasts the two seconds before
    # the kill however fast the ticks are (unpaced, it took 1.6 s on 2026-12-25).
    with _mission(tmp_path, scn_path, len(scn.robots), base_extra=("--dt", "0.1", "--pace", "20"), robot_extra=("--base-timeout", "5")) as m:
        w = m["watch"]
        w.wait_sim_time(0.0, timeout=60, alive=m["procs"])
        t_start = time.monotonic()
        while time.monotonic() - t_start < 2.0:  # two seconds of mission
            w.pump(0.05)
            assert m["base"].poll() is None, "the base station ended before the kill"
        before = w.sim_time
        m["base"].kill()
        t_kill = time.time_ns()
        t0 = time.monotonic()
        w.pump(0.0)
        codes = [r.wait(timeout=max(0.1, 15 - (time.monotonic() - t0))) for r in m["robots"]]
        m["base"].wait(timeout=10)
    procs = m["procs"]
    assert before < 100.0, f"the mission was nearly over (t = {before} s) when the base station was killed"
    assert codes == [4] * len(codes), codes
    lg = read_log(m["log"])
    assert not lg.complete and lg.error
    assert len(lg.messages) > 0
    for msg in lg.messages:
        msg.decoded()
    # Crash safety: what the base station published over a second before the kill is in the file.
    salvaged = {(msg.topic, msg.data) for msg in lg.messages}
    old = [(k, p) for ns, k, p in w.seen if ns < t_kill - 1_500_000_000]
    assert old, "nothing published 1.5 s before the kill"
    missing = [k for k, p in old if (k, p) not in salvaged]
    assert not missing, f"{len(missing)} of {len(old)} messages published > 1.5 s before the kill are not in the log"
    assert "fleet.scenario" in lg.metadata
    dst = tmp_path / "recovered.mcap"
    n = recover(m["log"], dst)
    assert n == len(lg.messages)
    rec = read_log(dst)
    assert rec.complete, rec.error
    assert [(x.topic, x.data, x.log_time_ns) for x in rec.messages] == [(x.topic, x.data, x.log_time_ns) for x in lg.messages]
    assert rec.metadata["fleet.recovery"]["complete"] == "false"
    assert rec.metadata["fleet.scenario"] == lg.metadata["fleet.scenario"]
    _assert_all_ended(procs, m["mission"])


# ------------------------------------------------------------------ 6. invalid payloads


def _rogue_payloads(mission: str) -> list[tuple[str, bytes]]:
    rnd = random.Random(7)
    pose = {
        "timestamp": {"sec": 1, "nsec": 0}, "frame_id": "map",
        "pose": {"position": {"x": 1.0, "y": 2.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        "mission": mission, "robot": "r0", "tick": 2, "sim_time": 1.0, "state": "moving", "trail": [[1.0, 1.0, 2.0]],
    }
    out = []
    for robot in ("r0", "r9"):
        key = key_for(mission, "pose", robot)
        p = dict(pose, robot=robot)
        bad = [
            dict(p, mission="someone-else"),  # valid pose, wrong mission
            dict(p, tick="3"),  # wrong types
            dict(p, pose={"position": {"x": "1", "y": 2.0, "z": 0.0}, "orientation": p["pose"]["orientation"]}),
            dict(p, trail=[[1.0, "x", 2.0]]),
            dict(p, extra=1),  # not in the closed schema
        ]
        if robot == "r0":
            bad.append(dict(p, robot="r1"))  # robot not the key's
        for obj in bad:
            out.append((key, json.dumps(obj).encode()))
        out += [
            (key, b""),
            (key, b"\xff\xfe\x00garbage"),
            (key, b"[" * 50_000 + b"]" * 50_000),
            (key, b'{"mission": NaN}'),
            (key, json.dumps([1, 2, 3]).encode()),
            (key, json.dumps(dict(p, sim_time=-5.0)).encode()),  # out of range
        ]
        while len(out) < (25 if robot == "r0" else 50):
            out.append((key, bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 300)))))
    return out


@pytest.mark.slow
def test_invalid_payloads_are_dropped_and_counted(tmp_path, fault_scenario):
    scn_path, scn, off = fault_scenario
    with _mission(tmp_path, scn_path, len(scn.robots)) as m:
        rogue, w = _rogue_payloads(m["mission"]), m["watch"]
        w.wait_sim_time(0.5, timeout=60, alive=m["procs"])
        for k, (key, data) in enumerate(rogue):
            w.bus.put(key, data)
            if k % 10 == 9:
                w.pump(0.01)
        code = m["base"].wait(timeout=60)
        robots = [p.wait(timeout=20) for p in m["robots"]]
    procs = m["procs"]
    assert code == 0 and robots == [0] * len(robots)
    lg = read_log(m["log"])
    assert lg.complete, lg.error
    res = lg.metadata["fleet.result"]
    assert {k: res[k] for k in METRICS} == {k: str(v) for k, v in off.metrics.as_dict().items()}
    rogue_topics = {key for key, _ in rogue}
    bad_in_log = 0
    for msg in lg.messages:
        if msg.topic in rogue_topics:
            try:
                decode(msg.topic, msg.data)
            except Exception:
                bad_in_log += 1
    dropped = [msg for msg in lg.messages if msg.topic == "/log" and msg.obj["message"].startswith("dropped")]
    assert bad_in_log == len(dropped) == len(rogue), (bad_in_log, len(dropped), len(rogue))
    assert int(res["invalid_messages"]) >= len(dropped)
    assert int(res["invalid_messages"]) == len(rogue)
    _assert_all_ended(procs, m["mission"])


def _foreign_messages(mission: str) -> list[tuple[str, bytes]]:
    """Schema-valid, mission-correct messages from robots that are not in the mission:
    'r9' (the scenario has 3 robots) and 'scout' (a valid robot name, not r<N>)."""
    out = []
    for robot in ("r9", "scout"):
        pose = {
            "timestamp": {"sec": 1, "nsec": 0}, "frame_id": "map",
            "pose": {"position": {"x": 1.0, "y": 2.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "mission": mission, "robot": robot, "tick": 1, "sim_time": 0.5, "state": "moving", "trail": [[0.5, 1.0, 2.0]],
        }
        path = {
            "timestamp": {"sec": 0, "nsec": 0}, "frame_id": "map", "poses": [pose["pose"], pose["pose"]],
            "mission": mission, "robot": robot, "seq": 0, "leg": 0, "priority": 0, "depart": 0.0, "sim_time": 0.0,
        }
        out.append((key_for(mission, "pose", robot), encode("foxglove.PoseInFrame", pose)))
        out.append((key_for(mission, "path", robot), encode("foxglove.PosesInFrame", path)))
    return out


@pytest.mark.slow
def test_valid_messages_from_robots_outside_the_mission_are_ignored(tmp_path, fault_scenario):
    scn_path, scn, off = fault_scenario
    with _mission(tmp_path, scn_path, len(scn.robots)) as m:
        foreign, w = _foreign_messages(m["mission"]), m["watch"]
        w.wait_sim_time(0.5, timeout=60, alive=m["procs"])
        for key, data in foreign:
            w.bus.put(key, data)
        code = m["base"].wait(timeout=60)
        robots = [p.wait(timeout=20) for p in m["robots"]]
    procs = m["procs"]
    assert code == 0, "the base station did not complete the mission"
    assert robots == [0] * len(robots), robots
    lg = read_log(m["log"])
    assert lg.complete, lg.error
    res = lg.metadata["fleet.result"]
    assert {k: res[k] for k in METRICS} == {k: str(v) for k, v in off.metrics.as_dict().items()}
    _assert_all_ended(procs, m["mission"])


# ------------------------------------------------------------------ 7. Ctrl-C


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a shell's background job or nohup starts it


@pytest.mark.slow
@pytest.mark.parametrize("inherited", ["default", "ignored"])
def test_ctrl_c_stops_every_process_and_leaves_a_readable_log(tmp_path, fault_scenario, inherited):
    """Ctrl-C (SIGINT to the launcher's process group) stops the mission in order: exit
    130, no process left, a complete log. Also when ``fleet mission`` was started with
    SIGINT ignored (a background job of a script, nohup): it was then ignored for good."""
    scn_path, scn, _ = fault_scenario
    mission = _unique("sigint")
    log = tmp_path / "c.mcap"
    with open(tmp_path / "out.txt", "w") as fo, open(tmp_path / "err.txt", "w") as fe:
        proc = subprocess.Popen(
            # --pace 4: the 64 s mission lasts ~16 s of wall time, so the Ctrl-C at 5 s
            # lands mid-mission (unpaced, a fast machine finished the mission before the
            # watcher saw t = 5 s: exit 0; at --pace 8, once the pace was kept exactly,
            # a loaded machine's watcher joined late, near the end)
            [PY, "-m", "fleet", "mission", str(scn_path), "--log", str(log), "--mission", mission, "--timeout", "90", "--pace", "4"],
            stdout=fo, stderr=fe, cwd=tmp_path, start_new_session=True, preexec_fn=_ignore_sigint if inherited == "ignored" else None,
        )
    try:
        # the base station's port, from its command line
        port = None
        deadline = time.monotonic() + 30
        while port is None:
            assert time.monotonic() < deadline and proc.poll() is None, "no base station process"
            for _, cmd in _processes_named(mission):
                mm = re.search(r"-m fleet_basestation .*--listen tcp/127\.0\.0\.1:(\d+)", cmd)
                if mm:
                    port = int(mm.group(1))
            time.sleep(0.05)
        _wait_listening(port, proc, timeout=60)
        with Watch(f"tcp/127.0.0.1:{port}", mission) as w:
            seen = w.wait_sim_time(5.0, timeout=60, alive=[proc])
            os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
            t0 = time.monotonic()
            assert seen < 40.0, f"the watcher first saw t = {seen} s: too late for a Ctrl-C mid-mission (machine overloaded)"
        code = proc.wait(timeout=20)
        took = time.monotonic() - t0
    finally:
        _reap([proc])
        left = _processes_named(mission)
        _kill_named(mission)
    assert took < 20
    assert code == 130, (seen, (tmp_path / "err.txt").read_text(), (tmp_path / "out.txt").read_text()[-2000:])
    assert not left, left
    lg = read_log(log)
    assert len(lg.messages) > 0
    assert lg.complete, lg.error  # the base station closed its log
    types = [e["type"] for _, e in _events(lg)]
    assert "mission_start" in types and "mission_done" not in types, types
    assert proc.returncode is not None


# ------------------------------------------------------------------ 8. a robot alive but silent


@pytest.mark.slow
def test_a_silent_robot_stalls_the_mission_which_ends_with_a_clear_report(tmp_path, fault_scenario):
    """r2 is 'alive' (its liveliness token is there) but never reports: an impostor
    session holds the token instead of a robot agent. Nothing detects it as lost, so the
    base station aborts after --stall-timeout, says why on stderr and records a
    mission_aborted event and a /log line before it closes the log."""
    scn_path, scn, _ = fault_scenario
    with _mission(tmp_path, scn_path, 0, base_extra=("--stall-timeout", "3")) as m:
        w = m["watch"]
        impostor = Bus(TransportConfig(connect=(f"tcp/127.0.0.1:{m['port']}",))).__enter__()
        try:
            impostor.token(key_for(m["mission"], "alive", "r2"))
            for i in (0, 1):
                m["procs"].append(spawn_robot(f"r{i}", m["port"], m["mission"]))
            t0 = time.monotonic()
            code = m["base"].wait(timeout=60)
            took = time.monotonic() - t0
        finally:
            _reap(m["procs"])
            impostor.close()
        w.pump(0.0)
    assert code == 1, code
    lg = read_log(m["log"])
    assert lg.complete, lg.error  # closed properly, not salvaged
    ev = _events(lg)
    assert ev[-1][1]["type"] == "mission_aborted", [e["type"] for _, e in ev]
    detail = ev[-1][1]["detail"]
    assert "stalled for 3 s" in detail and "'r2'" in detail, detail
    assert "r0" not in detail and "r1" not in detail, detail
    assert set(ev[-1][1]["goals"]) == set(range(len(scn.goals))) - {e["goals"][0] for _, e in ev if e["type"] == "goal_reached"}
    logs = [msg.obj["message"] for msg in lg.messages if msg.topic == "/log"]
    assert any(t.startswith("mission aborted: tick") for t in logs), logs
    assert took < 30, took
    _assert_all_ended(m["procs"], m["mission"])
