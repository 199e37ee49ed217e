"""Load: a mission with 50 robot processes on this 2-core machine completes with
nothing dropped from the log (issue "hardening", part 6).

``fleet mission`` of a generated 50-goal office with 50 robots: 52 processes (launcher,
base station, 50 agents) over Zenoh on loopback. The run, the memory sampling and the
log check are ``harness/load.py``'s (``python bench/load.py`` prints the same figures).
About a minute on an idle machine (see docs/benchmarks.md, "Load: 50 robot processes").
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from harness import load
from harness.procs import processes_named

N_ROBOTS = 50
MISSION_TIMEOUT = 240.0  # [s] the base station's loop (--timeout); 41 s measured idle
WALL_LIMIT = 280.0  # [s] the whole run; 59 s measured on an idle machine


@pytest.mark.slow
def test_fifty_robot_processes_complete_with_nothing_dropped(tmp_path):
    scn_path = tmp_path / "load.yaml"
    scn = load.write_scenario(scn_path, N_ROBOTS)
    assert len(scn.robots) == N_ROBOTS
    run = load.run_mission_processes(scn_path, tmp_path / "load.mcap", timeout=MISSION_TIMEOUT, wall_limit=WALL_LIMIT, cwd=tmp_path)
    check = load.check_log(run.log, N_ROBOTS) if run.log.exists() else load.LogCheck(problems=["no log written"])
    print("\n" + load.table(load.figures(run, check, N_ROBOTS)))
    assert run.returncode == 0, run.base_said + run.stderr[-2000:]
    assert len(run.sampler.peaks("robot")) == N_ROBOTS, "not every robot process was seen running"
    assert "mission_done" in check.events
    assert check.ok, check.problems[:20]
    assert check.ticks > 1 and check.poses == N_ROBOTS * check.ticks
    assert not run.leftover, run.leftover
    assert not processes_named(run.mission), processes_named(run.mission)


# ------------------------------------------------------------------ the log check itself


def _synthetic_log(path: Path, n: int, ticks: int, drop=(), result=None) -> Path:
    """A small mission log as check_log reads it: plan round 0 with one leg per robot and
    its path, clock ticks 0..ticks-1 then the stop tick, one pose and one RSS report per
    robot and tick, mission_start ... mission_done. ``drop``: (kind, robot, tick or leg)
    to leave out."""
    from fleet.messages import key_for, schema_for_kind
    from fleet.recording import Recorder

    m = "syn"
    t = [0]

    def put(rec, kind, robot, obj, which=None):
        if (kind, robot, which) in drop:
            return
        t[0] += 1
        rec.write(key_for(m, kind, robot), schema_for_kind(kind), json.dumps(obj).encode(), t[0])

    robots = [f"r{i}" for i in range(n)]
    with Recorder(path) as rec:
        put(rec, "event", None, {"type": "mission_start"})
        for r in robots:
            put(rec, "plan", r, {"robot": r, "seq": 0, "legs": [{"goal": 0}]})
            put(rec, "path", r, {"robot": r, "seq": 0, "leg": 0}, 0)
        for k in range(ticks):
            put(rec, "clock", None, {"tick": k, "stop": False}, k)
            for r in robots:
                put(rec, "pose", r, {"robot": r, "tick": k}, k)
                put(rec, "rss", r, {"robot": r, "tick": k}, k)
        put(rec, "event", None, {"type": "mission_done"})
        put(rec, "clock", None, {"tick": ticks - 1, "stop": True})
        rec.add_metadata("fleet.result", result or {"invalid_messages": "0", "wall_s": "1.0", "startup_s": "0.5"})
    return path


def test_log_check_finds_what_is_missing(tmp_path):
    ok = load.check_log(_synthetic_log(tmp_path / "ok.mcap", 3, 5), 3)
    assert ok.ok, ok.problems
    assert (ok.ticks, ok.poses, ok.plans, ok.paths) == (5, 15, 3, 3)
    # the last tick's RSS report may come after the base station stopped recording
    late = load.check_log(_synthetic_log(tmp_path / "late.mcap", 3, 5, drop={("rss", "r2", 4)}), 3)
    assert late.ok, late.problems

    def problems(name, **kw):
        c = load.check_log(_synthetic_log(tmp_path / f"{name}.mcap", 3, 5, **kw), 3)
        assert not c.ok
        return " | ".join(c.problems)

    assert "r1: poses for 4 of 5 ticks (missing 2" in problems("pose", drop={("pose", "r1", 2)})
    assert "r0: no RSS report for ticks 1" in problems("rss", drop={("rss", "r0", 1)})
    assert "r2: no path for legs [0] of plan 0" in problems("path", drop={("path", "r2", 0)})
    assert "plans for 2 of 3 robots" in problems("plan", drop={("plan", "r0", None)})
    assert "clock ticks are not 0..4" in problems("clock", drop={("clock", None, 3)})
    assert "invalid_messages = 2" in problems("invalid", result={"invalid_messages": "2"})
    # a robot of the scenario that never reported
    assert "r3: poses for 0 of 5 ticks" in " | ".join(load.check_log(_synthetic_log(tmp_path / "four.mcap", 3, 5), 4).problems)
