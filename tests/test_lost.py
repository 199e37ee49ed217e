"""A lost robot never ends a feasible mission (issue 11).

- fleet.replan: with fewer robots than goals FMM, CA-FMM and DP-FMM give way to DPA-FMM's
  clustering, and the replan says so;
- real processes (base station, robot agents over Zenoh on loopback): a robot killed
  before the first visit (each planner), two robots killed at once, the robot holding a
  relay that deeper goals depend on. Each: every goal visited, exit 0, the events in
  the log, no process left;
- exit codes: a mission that ends with goals unvisited exits 5 and names them.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from test_runtime import FAULT_SCN, _assert_all_ended, _events, _mission, _write_scenario

from basestation.node import BaseStation
from basestation.run import EXIT_OK, EXIT_UNVISITED
from fleet.generate import random_office
from fleet.mission import problem_of, run_mission
from fleet.planning import ALGORITHMS
from fleet.recording import read_log
from fleet.replan import FALLBACK_METHOD, replan

PACE = "20"  # simulated s per wall s: a kill at t = 1 s lands well before the first visit (t > 20 s)
TWO_SCN = (5, 0)  # dpa-fmm: r0 is a pure relay (at t = 22.9 s) for the depth-2 goals 0, 2, 3 (t >= 30.3 s)


# ------------------------------------------------------------------ pure


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_replan_with_fewer_robots_than_goals_uses_dpa_clustering(algorithm):
    scn = random_office(*FAULT_SCN)
    prob = problem_of(scn)
    full = replan(prob, algorithm)
    assert full.method == algorithm and full.why == "" and not full.plan.unserved
    fewer = type(prob)(prob.grid, prob.signal, prob.base, prob.goals, prob.robots[:2], prob.speed)
    r = replan(fewer, algorithm)
    if algorithm == "dpa-fmm":
        assert r.method == "dpa-fmm" and r.why == ""
    else:
        assert r.method == FALLBACK_METHOD and f"{algorithm} needs one robot per goal: 2 robots for 3 goals" in r.why
    assert r.plan.algorithm == "dpa-fmm" and len(r.plan.robots) == 2
    visited = sorted(leg.goal for rp in r.plan.robots for leg in rp.legs if leg.goal is not None)
    assert visited == [0, 1, 2] and not r.plan.unserved


def test_no_robot_left_ends_with_goals_unvisited_named():
    """Node level: every robot lost before a visit: the mission ends, the last event names
    the goals left in ``unserved`` and says why."""
    scn = random_office(*FAULT_SCN)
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
    return {"fault": _write_scenario(d / "fault.yaml", *FAULT_SCN), "two": _write_scenario(d / "two.yaml", *TWO_SCN)}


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
@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_kill_before_the_first_visit_completes_with_the_robots_left(tmp_path, scenarios, algorithm, capfd):
    """Issue 11's report: r1 killed at t ~ 1 s, before any visit; 2 robots for 3 goals."""
    scn = random_office(*FAULT_SCN)
    with _mission(tmp_path, scenarios["fault"], len(scn.robots), algorithm, base_extra=("--pace", PACE)) as m:
        code, others = _kill_and_finish(m, [1], 1.0)
    out = capfd.readouterr().out
    assert code == EXIT_OK, out
    assert others == [0, 0]
    assert "goals not visited" not in out, out
    ev, reached, lost = _check_completed(m, len(scn.goals), [1], "dpa-fmm" if algorithm == "dpa-fmm" else FALLBACK_METHOD)
    assert min(t for t, _ in reached.values()) > lost["r1"], "a goal was visited before the kill: it came too late"
    _assert_all_ended(m["procs"], m["mission"])


@pytest.mark.slow
def test_two_robots_killed_at_once(tmp_path, scenarios):
    scn = random_office(*TWO_SCN)
    with _mission(tmp_path, scenarios["two"], len(scn.robots), "dp-fmm", base_extra=("--pace", PACE)) as m:
        code, others = _kill_and_finish(m, [0, 1], 1.0)
    assert code == EXIT_OK
    assert others == [0, 0, 0]
    _check_completed(m, len(scn.goals), [0, 1], FALLBACK_METHOD)
    _assert_all_ended(m["procs"], m["mission"])


@pytest.mark.slow
def test_the_robot_holding_a_relay_is_killed(tmp_path, scenarios):
    """dpa-fmm on TWO_SCN: r0 stands as the relay of goals 0, 2, 3 (depth 2) from t = 22.9 s;
    killed at t = 25 s, before any of them is visited: the replan puts another robot there."""
    scn = random_office(*TWO_SCN)
    off = run_mission(scn, "dpa-fmm")
    r0 = off.parts[0].plan.robots[0]
    assert r0.relay_at is not None and all(leg.kind == "relay" for leg in r0.legs)
    deep = [g for g, d in enumerate(off.parts[0].plan.diagnostics["goal_depth"]) if d == 2]
    assert min(v.time for v in off.visits if v.goal in deep) > 26.0
    with _mission(tmp_path, scenarios["two"], len(scn.robots), "dpa-fmm", base_extra=("--pace", PACE)) as m:
        code, others = _kill_and_finish(m, [0], 25.0)
    assert code == EXIT_OK
    assert others == [0] * 4
    ev, reached, lost = _check_completed(m, len(scn.goals), [0], "dpa-fmm")
    assert all(reached[g][0] > lost["r0"] for g in deep), "a deep goal was visited before the relay was lost"
    # the relay was lost while in place: its last pose was at its relay position
    lg = read_log(m["log"])
    poses = [msg.obj for msg in lg.messages if msg.topic.endswith("/robot/r0/pose")]
    last = poses[-1]["pose"]["position"]
    assert np.hypot(last["x"] - r0.relay_at[0], last["y"] - r0.relay_at[1]) < 1e-6, (last, r0.relay_at)
    _assert_all_ended(m["procs"], m["mission"])


@pytest.mark.slow
def test_every_robot_killed_exits_goals_unvisited(tmp_path, scenarios, capfd):
    """Nothing left to serve the goals: exit 5, the output and the log name them."""
    scn = random_office(*FAULT_SCN)
    with _mission(tmp_path, scenarios["fault"], len(scn.robots), "fmm", base_extra=("--pace", PACE)) as m:
        m["watch"].wait_sim_time(1.0, timeout=60, alive=m["procs"])
        for p in m["robots"]:
            p.kill()
        t0 = time.monotonic()
        code = m["base"].wait(timeout=60)
    out = capfd.readouterr().out
    assert code == EXIT_UNVISITED, out
    assert time.monotonic() - t0 < 20
    assert "goals not visited: [0, 1, 2]" in out and "cannot be served connected by the robots left: [0, 1, 2]" in out, out
    ev = _events(read_log(m["log"]))
    assert ev[-1][1]["type"] == "mission_done" and ev[-1][1]["unserved"] == [0, 1, 2]
    _assert_all_ended(m["procs"], m["mission"])
