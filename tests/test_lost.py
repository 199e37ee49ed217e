"""A lost robot never ends a feasible mission (issue 11).

- fleet.replan: with fewer robots than goals FMM, CA-FMM and DP-FMM give way to DPA-FMM's
  clustering, and the replan says so;
- real processes (base station, robot agents over Zenoh on loopback): a robot killed
  before the first visit (each planner), two robots killed at once, the robot holding a
  relay that deeper goals depend on. Each: every goal visited, exit 0, the events in
  the log, no process left;
- exit codes: a mission that ends with goals unvisited exits 5 and names them;
- recovery, signal only (the network stays up): a scripted obstacle that no robot senses
  shadows the robot on its way to its goal; with ``--recover back`` it drives back to its
  last connected point, twice, and the goal is named shadowed (exit 5); with ``hold`` it
  goes on out of coverage and visits it (exit 0). The cut link (namespaces) is
  ``shadow-cut`` in tests/test_netns.py.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from test_runtime import FAULT_LAYOUT, FAULT_SCN, _assert_all_ended, _events, _mission, _unique, _write_scenario

from fleet.generate import random_office
from fleet.mission import problem_of, run_mission
from fleet.names import FEW_ROBOTS
from fleet.planning import ALGORITHMS
from fleet.recording import read_log
from fleet.replan import FALLBACK_METHOD, replan
from fleet.scenario import scenario_from_dict
from fleet.simulate import robot_rows, segment_distance, simulate
from fleet_basestation.node import BaseStation
from fleet_basestation.run import EXIT_OK, EXIT_UNVISITED
from harness.faultlab import SHADOW
from harness.nodes import run_nodes as _run_nodes
from harness.procs import processes_named, reap

# The clock's pace (simulated s per wall s) of a mission with a kill: as fast as keeps
# KILL_SLACK_S of wall time between the kill and the first visit it must come before (in
# the offline plan), between 8 and 20. The kill comes within milliseconds of the tick the
# test waits for (a Zenoh subscriber in this process); a CPU-starved clock only runs slower.
KILL_SLACK_S = 1.0
PACE_RANGE = (8.0, 20.0)


def _first_visit(scn, algorithm: str, robots=None) -> float:
    """The first visit [s] of the offline plan, by one of ``robots`` (default any)."""
    plan = run_mission(scn, algorithm).parts[0].plan
    return min(v.time for v in simulate(plan, scn.speed).visits if robots is None or v.robot in robots)


def _pace(first: float, t_kill: float) -> str:
    """--pace for a kill at ``t_kill`` before a visit at ``first`` [s]."""
    assert first - t_kill >= PACE_RANGE[0] * KILL_SLACK_S / 2, f"kill at {t_kill} s, first visit at {first:.1f} s: under half a wall second at pace 8"
    return f"{min(max((first - t_kill) / KILL_SLACK_S, PACE_RANGE[0]), PACE_RANGE[1]):g}"


TWO_SCN = (5, 0)  # 5 goals, 5 robots; dpa-fmm puts a robot at a relay that deeper goals hang from (see _relay_victim)


# ------------------------------------------------------------------ pure


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_replan_with_fewer_robots_than_goals_uses_dpa_clustering(algorithm):
    scn = random_office(*FAULT_SCN, layout=FAULT_LAYOUT)
    prob = problem_of(scn)
    full = replan(prob, algorithm)
    assert full.method == algorithm and full.why == "" and not full.plan.unserved
    fewer = type(prob)(prob.grid, prob.signal, prob.base, prob.goals, prob.robots[:2], prob.speed)
    r = replan(fewer, algorithm)
    if algorithm in FEW_ROBOTS:  # dpa-fmm, chain-vrp: they plan with fewer robots than goals
        assert r.method == algorithm and r.why == ""
    else:
        assert r.method == FALLBACK_METHOD and f"{algorithm} needs one robot per goal: 2 robots for 3 goals" in r.why
    assert r.plan.algorithm == (algorithm if algorithm in FEW_ROBOTS else "dpa-fmm") and len(r.plan.robots) == 2
    visited = sorted(leg.goal for rp in r.plan.robots for leg in rp.legs if leg.goal is not None)
    assert visited == [0, 1, 2] and not r.plan.unserved


def test_no_robot_left_ends_with_goals_unvisited_named():
    """Node level: every robot lost before a visit: the mission ends, the last event names
    the goals left in ``unserved`` and says why."""
    scn = random_office(*FAULT_SCN, layout=FAULT_LAYOUT)
    base = BaseStation(scn, "dp-fmm", "m")
    for i in range(base.n):
        base.on_alive(i)
    base.plan_round("initial plan")
    base.next()
    for i in range(base.n):
        base.on_gone(i)
    out = base.next()
    ev = [o for k, _, o in out if k == "event"]
    assert [e["type"] for e in ev] == ["replan", "mission_done"], ev
    assert ev[0]["unserved"] == [0, 1, 2] and "no robot left" in ev[0]["detail"]
    assert ev[1]["unserved"] == [0, 1, 2] and "goals not visited: [0, 1, 2]" in ev[1]["detail"]
    assert base.unvisited() == [0, 1, 2]


# ------------------------------------------------------------------ real processes


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory):
    d = tmp_path_factory.mktemp("lost")
    return {"fault": _write_scenario(d / "fault.yaml", *FAULT_SCN, layout=FAULT_LAYOUT), "two": _write_scenario(d / "two.yaml", *TWO_SCN, layout=FAULT_LAYOUT)}


def _kill_and_finish(m, victims, at: float):
    """Kill ``victims`` (robot indices) once the clock passes ``at``; the base station's
    exit code and the others'."""
    w = m["watch"]
    w.wait_sim_time(at, timeout=60, alive=m["procs"])
    for v in victims:
        os.kill(m["robots"][v].pid, signal.SIGKILL)
    code = m["base"].wait(timeout=90)
    others = [p.wait(timeout=20) for k, p in enumerate(m["robots"]) if k not in victims]
    return code, others


def _check_completed(m, n_goals: int, victims, method: str | None):
    """The log: each victim lost before any goal it had was visited, a replan after the
    losses naming ``method``, every goal reached, mission_done last with nothing unserved."""
    lg = read_log(m["log"])
    assert lg.complete, lg.error
    ev = _events(lg)
    story = "\n".join(f"  {e['type']} {e['robot']} {e['detail'][:140]}" for _, e in ev)
    lost = {e["robot"]: t for t, e in ev if e["type"] == "robot_lost"}
    assert set(lost) == {f"r{v}" for v in victims}, story
    t_lost = max(lost.values())
    replans = [e for t, e in ev if e["type"] == "replan" and t >= t_lost]
    assert replans, story
    if method is not None:
        assert replans[0]["method"] == method, story
    reached = {e["goals"][0]: (t, e["robot"]) for t, e in ev if e["type"] == "goal_reached"}
    assert set(reached) == set(range(n_goals)), story
    assert all(who not in lost for _, who in reached.values()), story
    assert ev[-1][1]["type"] == "mission_done" and ev[-1][1]["unserved"] == [], story
    return ev, reached, lost


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["fmm", "chain-vrp"])
def test_kill_before_the_first_visit_completes_with_the_robots_left(tmp_path, scenarios, algorithm, capfd):
    """Issue 11's report: r1 killed at t ~ 1 s, before any visit; 2 robots for 3 goals.

    Real processes under two planners, one of each kind of replan: fmm needs one robot
    per goal and gives way to DPA-FMM's clustering, chain-vrp plans the robots left
    itself. What every planner's replan does is checked in-process
    (test_replan_with_fewer_robots_than_goals_uses_dpa_clustering); the early loss under
    fmm, ca-fmm, dp-fmm and dpa-fmm as processes, multi-host, in tests/test_netns.py
    (kill-early, cut-early)."""
    scn = random_office(*FAULT_SCN, layout=FAULT_LAYOUT)
    with _mission(tmp_path, scenarios["fault"], len(scn.robots), algorithm, base_extra=("--pace", _pace(_first_visit(scn, algorithm), 1.0))) as m:
        code, others = _kill_and_finish(m, [1], 1.0)
    out = capfd.readouterr().out
    assert code == EXIT_OK, out
    assert others == [0, 0]
    assert "goals not visited" not in out, out
    ev, reached, lost = _check_completed(m, len(scn.goals), [1], algorithm if algorithm in FEW_ROBOTS else FALLBACK_METHOD)
    assert min(t for t, _ in reached.values()) > lost["r1"], "a goal was visited before the kill: it came too late"
    _assert_all_ended(m["procs"], m["mission"])


@pytest.mark.slow
def test_two_robots_killed_at_once(tmp_path, scenarios):
    scn = random_office(*TWO_SCN, layout=FAULT_LAYOUT)
    with _mission(tmp_path, scenarios["two"], len(scn.robots), "dp-fmm", base_extra=("--pace", _pace(_first_visit(scn, "dp-fmm", robots=(0, 1)), 1.0))) as m:
        code, others = _kill_and_finish(m, [0, 1], 1.0)
    assert code == EXIT_OK
    assert others == [0, 0, 0]
    _check_completed(m, len(scn.goals), [0, 1], FALLBACK_METHOD)
    _assert_all_ended(m["procs"], m["mission"])


def _relay_victim(scn):
    """From the offline dpa-fmm plan of ``scn``: (robot, kill time, relay position, goals
    that hang from the relay, the first visit of those goals) for a robot that ends at a relay of the tree (a leg of kind
    'relay' to a point of ``plan.relays``) with goals below that relay node
    (``plan.tree_parent``), and visits nothing itself before the kill. The kill comes
    once it stands there, at least 8 simulated s before the first of those goals is
    visited (_pace keeps a wall second of it)."""
    plan = run_mission(scn, "dpa-fmm").parts[0].plan
    n_goals = len(scn.goals)
    off_visits = {v.goal: v.time for v in simulate(plan, scn.speed).visits}

    def below(node):  # the goals whose path to the base station passes through node
        out = []
        for g in range(n_goals):
            k = g + 1
            while k > 0:
                k = plan.tree_parent[k]
                if k == node:
                    out.append(g)
                    break
        return out

    for ri, rp in enumerate(plan.robots):
        if not rp.legs or rp.legs[-1].kind != "relay":
            continue
        at = rp.legs[-1].path[-1]
        js = [j for j, q in enumerate(plan.relays) if np.allclose(q, at)]
        if not js:
            continue
        deep = below(1 + n_goals + js[0])
        if not deep:
            continue
        rows, own = robot_rows(rp.start, rp.legs, scn.speed)
        t_there, t_deep = float(rows[-1, 0]), min(off_visits[g] for g in deep)
        t_kill = float(np.ceil(t_there)) + 2.0
        if t_deep - t_kill < 8.0 or any(t <= t_kill for _, t in own):
            continue
        return ri, t_kill, np.asarray(at, float), deep, t_deep
    return None


@pytest.mark.slow
def test_the_robot_holding_a_relay_is_killed(tmp_path, scenarios):
    """dpa-fmm on TWO_SCN: a robot stands as the relay that deeper goals hang from (chosen
    from the offline plan); killed once there, before any of them is visited: the replan
    puts another robot there."""
    scn = random_office(*TWO_SCN, layout=FAULT_LAYOUT)
    found = _relay_victim(scn)
    assert found is not None, f"TWO_SCN {TWO_SCN}: the dpa-fmm plan has no robot at a relay with goals below it (choose another office)"
    v, t_kill, relay_at, deep, t_deep = found
    with _mission(tmp_path, scenarios["two"], len(scn.robots), "dpa-fmm", base_extra=("--pace", _pace(t_deep, t_kill))) as m:
        code, others = _kill_and_finish(m, [v], t_kill)
    assert code == EXIT_OK
    assert others == [0] * (len(scn.robots) - 1)
    ev, reached, lost = _check_completed(m, len(scn.goals), [v], "dpa-fmm")
    assert all(reached[g][0] > lost[f"r{v}"] for g in deep), "a goal below the relay was visited before the relay was lost"
    # the relay was lost while in place: its last pose was at its relay position
    lg = read_log(m["log"])
    poses = [msg.obj for msg in lg.messages if msg.topic.endswith(f"/robot/r{v}/pose")]
    last = poses[-1]["pose"]["position"]
    assert np.hypot(last["x"] - relay_at[0], last["y"] - relay_at[1]) < 1e-6, (last, relay_at)
    _assert_all_ended(m["procs"], m["mission"])


@pytest.mark.slow
def test_every_robot_killed_exits_goals_unvisited(tmp_path, scenarios, capfd):
    """Nothing left to serve the goals: exit 5, the output and the log name them."""
    scn = random_office(*FAULT_SCN, layout=FAULT_LAYOUT)
    with _mission(tmp_path, scenarios["fault"], len(scn.robots), "fmm", base_extra=("--pace", _pace(_first_visit(scn, "fmm"), 1.0))) as m:
        m["watch"].wait_sim_time(1.0, timeout=60, alive=m["procs"])
        for p in m["robots"]:
            p.kill()
        code = m["base"].wait(timeout=60)
    out = capfd.readouterr().out
    assert code == EXIT_UNVISITED, out  # (a stalled clock would have ended it with 1, aborted)
    assert "goals not visited: [0, 1, 2]" in out and "cannot be served connected by the robots left: [0, 1, 2]" in out, out
    ev = _events(read_log(m["log"]))
    assert ev[-1][1]["type"] == "mission_done" and ev[-1][1]["unserved"] == [0, 1, 2]
    _assert_all_ended(m["procs"], m["mission"])


# ------------------------------------------------------------------ recovery, signal only


def _shadow_nodes(recover: str):
    """The SHADOW mission in process (robot and base station on a loopback bus)."""
    base, bus = _run_nodes(scenario_from_dict(SHADOW), "dpa-fmm", "s", recover)
    return base.scn, base, bus.agents["r0"], bus.events


def test_a_shadowed_robot_drives_back_to_its_last_connected_point():
    scn, base, agent, events = _shadow_nodes("back")
    rec = [e for e in events if e["type"] == "recovery"]
    assert [e["detail"].split(":")[0].split(" at t")[0] for e in rec] == ["r0 out of coverage", "r0 back in coverage"] * 2, rec
    # it was in coverage at its last connected point (by the walls that exist), and it
    # ended there; the true map with the shadow, its plan's map without
    t_c, xc, yc = agent.last_connected
    end = agent.rows[-1]
    assert np.allclose(end[1:], [xc, yc]) and agent.in_coverage(end[0], end[1:], agent._true_grid(end[0]))
    assert not agent.in_coverage(40.0, np.asarray(scn.goals[0]), agent._true_grid(40.0))
    assert agent.in_coverage(40.0, np.asarray(scn.goals[0]), agent.grid)
    # the drive back retraces its own path: every point of it is a point it passed
    rows = np.asarray(base.rows[0])
    t0 = rec[0]["sim_time"]
    out = rows[rows[:, 0] <= t0 + 1e-9]
    back = rows[(rows[:, 0] > t0) & (rows[:, 0] <= rec[1]["sim_time"] + 1e-9)]
    def on_path(p):
        return min(float(segment_distance(p, a, b)) for a, b in zip(out[:-1, 1:], out[1:, 1:])) < 1e-6

    assert len(back) and all(on_path(p) for p in back[:, 1:])
    assert np.array_equal(np.unique(rows, axis=0), np.unique(agent.rows, axis=0))
    done = events[-1]
    assert done["type"] == "mission_done" and done["unserved"] == [0] and "shadowed" in done["detail"], done
    assert base.shadowed() == {0} and base.unvisited() == [0]


def test_a_shadowed_robot_that_holds_goes_on_out_of_coverage():
    _, base, agent, events = _shadow_nodes("hold")
    assert not [e for e in events if e["type"] == "recovery"]
    assert base.visited == {0} and events[-1]["unserved"] == []
    assert agent.last_connected is not None and agent.recovery is None


@pytest.mark.slow
@pytest.mark.parametrize("recover,code", [("back", EXIT_UNVISITED), ("hold", EXIT_OK)])
def test_fleet_mission_recover_flag(tmp_path, recover, code):
    """``fleet mission --recover``: passed to every robot, in every pose of the log, and
    the drive back in the log's events."""
    import yaml

    scn_path = tmp_path / "shadow.yaml"
    scn_path.write_text(yaml.safe_dump(SHADOW))
    mission = _unique("rec")
    log = tmp_path / "m.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "fleet", "mission", str(scn_path), "--log", str(log), "--mission", mission, "--timeout", "60",
                             "--recover", recover], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        out, err = proc.communicate(timeout=90)
    finally:
        reap([proc])
    assert proc.returncode == code, out + err
    assert not processes_named(mission)
    lg = read_log(log)
    assert lg.complete, lg.error
    poses = [m.obj for m in lg.messages if m.topic.endswith("/robot/r0/pose")]
    assert poses and {p["recover"] for p in poses} == {recover}
    ev = [e for _, e in _events(lg)]
    rec = [e for e in ev if e["type"] == "recovery"]
    if recover == "back":
        assert len(rec) == 4 and "--recover back" in rec[0]["detail"], rec
        assert any(p["state"] == "recovering" for p in poses)
        assert "goals not visited: [0]" in out and "shadowed" in out, out
    else:
        assert not rec and "goals not visited" not in out, out


# ------------------------------------------------------------------ exit codes


@pytest.mark.parametrize("command", ["mission", "basestation"])
def test_exit_codes_are_in_the_help(command):
    from fleet_tools.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices[command]
    text = " ".join(sub.format_help().split())
    for part in ("0 every goal visited", "1 aborted", "2 usage error", "5 ended with goals unvisited", "130 interrupted"):
        assert part in text, text


def test_basestation_interrupted_exits_130(tmp_path):
    """`fleet basestation` Ctrl-C'd while it waits for its robots: 130, not 'aborted'."""
    from fleet.transport import free_port
    from fleet_basestation.launch import wait_listening

    scn_path = _write_scenario(tmp_path / "s.yaml", *FAULT_SCN, layout=FAULT_LAYOUT)
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "fleet_basestation", str(scn_path), "--mode", "router", "--listen", f"tcp/127.0.0.1:{port}",
                             "--mission", _unique("int"), "--log", str(tmp_path / "b.mcap"), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_listening(port, proc, timeout=60)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        reap([proc])
    assert proc.returncode == 130, err
    assert "interrupted" in err
    assert read_log(tmp_path / "b.mcap").complete
