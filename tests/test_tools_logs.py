"""The offline log tools on real logs of real missions (processes over Zenoh): metrics
recomputed from a log equal the mission's own record and the in-process run; the
replay timeline agrees with an independent link check; the Rerun recording holds the
poses at the ticks; a Zenoh replay delivers every message under a new mission name;
figures; truncated logs salvaged and recovered; one-line errors on bad input.

Two missions for the whole file (session fixture): a DP-FMM mission on a random office,
and a DPA-FMM mission on the same office with an obstacle that appears during the
mission (so a replan and a second map epoch).
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import io
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
import yaml

from fleet.generate import random_office
from fleet.messages import decode, encode, key_for, parse_key, timestamp
from fleet.mission import run_mission
from fleet.planning import ALGORITHMS
from fleet.recording import Recorder, read_log
from fleet.scenario import build_grid, scenario_from_dict, scenario_to_dict
from fleet.signal import linked
from fleet.simulate import position_at
from fleet.transport import Bus, TransportConfig, free_port
from fleet_tools.cli import main
from fleet_tools.logdata import (
    link_states,
    map_epochs,
    mission_log,
    planning_entries,
    read_mission_log,
    recompute_metrics,
    tick_times,
    timeline,
)

# One worker for the whole module under pytest-xdist: its module/session fixture runs once.
pytestmark = pytest.mark.xdist_group("test_tools_logs")

METRICS = ("d_max", "d_tot", "T", "C_mean", "C_min", "O_mean", "R", "goal_link")
SEED = 1


def _run(argv):
    """tools.cli.main in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def _obstacle_near_path(scn, rows, t_e: float):
    """A short glass wall 1.5 m beside the longest-travelling robot's path just after
    t_e: the robot senses it (3 m range) without the wall blocking anything."""
    i = int(np.argmax([r[-1, 0] for r in rows]))
    p = position_at(rows[i], t_e + 2.0)[0]
    q = position_at(rows[i], t_e + 3.0)[0]
    d = (q - p) / np.linalg.norm(q - p)
    nrm = np.array([-d[1], d[0]])
    grid = build_grid(scn.map)
    for side in (1.0, -1.0):
        c = p + side * 1.5 * nrm
        a, b = c - d, c + d
        pts = a + (b - a) * np.linspace(0, 1, 20)[:, None]
        if grid.inside(pts).all() and grid.is_free(pts).all():
            return {"from": [round(float(a[0]), 2), round(float(a[1]), 2)], "to": [round(float(b[0]), 2), round(float(b[1]), 2)], "material": "glass"}
    raise AssertionError("no free spot for the test obstacle")


# These missions are compared with the offline run: no robot may plan without a slow peer's
# path on a loaded machine (a true behaviour past --peer-wait, not the one under test).
_PATIENT = ("--peer-wait", "60")


@pytest.fixture(scope="session")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    scn = random_office(4, SEED)
    plain = d / "office.yaml"
    plain.write_text(yaml.safe_dump(scenario_to_dict(scn)))
    offline = run_mission(scn, "dp-fmm")
    rc_a, out_a, _ = _run(["mission", plain, "-a", "dp-fmm", "--log", d / "dp.mcap", *_PATIENT])
    # Second mission: the same office with an obstacle event.
    dpa = run_mission(scn, "dpa-fmm")
    sd = scenario_to_dict(scn)
    sd["events"] = [{"time": 10.0, "type": "obstacle", "walls": [_obstacle_near_path(scn, dpa.rows, 10.0)]}]
    scenario_from_dict(sd)  # still a valid scenario
    obs = d / "office-obstacle.yaml"
    obs.write_text(yaml.safe_dump(sd))
    rc_b, out_b, _ = _run(["mission", obs, "-a", "dpa-fmm", "--log", d / "dpa-obstacle.mcap", *_PATIENT])
    assert (rc_a, rc_b) == (0, 0), (out_a[-2000:], out_b[-2000:])
    for log in (d / "dp.mcap", d / "dpa-obstacle.mcap"):
        # A robot lost to its 2 s liveliness lease means the machine was overloaded
        # (the missions run real processes): say so rather than fail obscurely later.
        lost = read_mission_log(log, rss=False).lost
        assert not lost, f"{log.name}: robots lost {lost} (machine overloaded?)"
    return {"dir": d, "scn": scn, "plain": plain, "obstacle": obs, "offline": offline, "dp": d / "dp.mcap", "dpa": d / "dpa-obstacle.mcap"}


def _recorded(path):
    return read_log(path).metadata["fleet.result"]


# ------------------------------------------------------------------ metrics


@pytest.mark.slow
def test_recomputed_metrics_equal_the_mission_record_and_the_offline_run(logs):
    ml = read_mission_log(logs["dp"])
    m = recompute_metrics(ml).as_dict()
    rec = _recorded(logs["dp"])
    assert m == {k: (int(rec[k]) if k == "R" else float(rec[k])) for k in METRICS}
    assert m == logs["offline"].metrics.as_dict()
    assert ml.complete and ml.error is None and ml.invalid == 0
    # per robot: the trajectories rebuilt from the pose trails are the offline ones
    for a, b in zip(ml.rows, logs["offline"].rows):
        assert a.shape == b.shape and np.allclose(a, b, atol=1e-9)
    assert [(v.goal, v.robot) for v in ml.visits] == [(v.goal, v.robot) for v in logs["offline"].visits]
    assert np.allclose([v.time for v in ml.visits], [v.time for v in logs["offline"].visits], atol=1e-9)


@pytest.mark.slow
def test_obstacle_mission_epochs_and_metrics(logs):
    ml = read_mission_log(logs["dpa"])
    assert any(e.type == "replan" for e in ml.events) and any(e.type == "obstacle" for e in ml.events)
    # one epoch, at the sim_time of the first plan carrying the new walls, with those walls
    assert len(ml.wall_epochs) == 1
    t, walls = ml.wall_epochs[0]
    first = min((p for p in ml.plans if p.walls), key=lambda p: p.sim_time)
    assert first.sim_time == t and set(first.walls) == set(walls)
    assert [w.material for w in walls] == ["glass"]
    m = recompute_metrics(ml).as_dict()
    rec = _recorded(logs["dpa"])
    assert m == {k: (int(rec[k]) if k == "R" else float(rec[k])) for k in METRICS}
    # the walls are the scenario event's, reported by a robot that came near them
    (ev,) = ml.scenario.events
    assert set(walls) == set(ev.walls) and t >= ev.time
    (report,) = ml.obstacle_reports
    assert report[0] == t and set(report[2]) == set(ev.walls)


def test_the_fast_reads_of_a_valid_log_give_what_the_records_give(logs):
    """A log that says it saw no invalid message is read without checking the schemas,
    poses' trails and RSS reports straight from their JSON (tools.logdata._trail,
    _rss_fast); without its fleet.result every message is decoded into its record."""
    import dataclasses

    read = read_log(logs["dpa"])
    assert read.metadata["fleet.result"]["invalid_messages"] == "0"
    a = mission_log(read)  # fast
    b = mission_log(dataclasses.replace(read, metadata={k: v for k, v in read.metadata.items() if k != "fleet.result"}))  # checked
    assert len(a.rss) > 100 and sum(len(r) for r in a.rows) > 100 and a.paths and a.plans
    assert [r.tolist() for r in a.rows] == [r.tolist() for r in b.rows]
    assert a.visits == b.visits and a.wall_epochs == b.wall_epochs and a.obstacle_reports == b.obstacle_reports
    assert a.plans == b.plans and a.events == b.events
    assert [(p.robot, p.seq, p.leg, p.depart, p.points.tolist()) for p in a.paths] == [(p.robot, p.seq, p.leg, p.depart, p.points.tolist()) for p in b.paths]
    for col in ("t", "robot", "position", "peer_position", "rss_dbm"):
        assert getattr(a.rss, col).tolist() == getattr(b.rss, col).tolist(), col
    assert a.rss.peer == b.rss.peer and a.invalid == b.invalid == 0
    # The robots' coverage messages (robot_agent/coverage.py) are counted per plan round
    # both ways: fields and bytes, as the timeline says them.
    assert a.coverage == b.coverage and a.coverage and all(n > 0 and size > 100 * n for n, size in a.coverage.values()), a.coverage
    line = next(e.text for e in planning_entries(a) if e.text.startswith("plan 0:"))
    n0, size0 = a.coverage[0]
    assert f"; {n0} coverage fields shared by the robots that solved them ({size0 / 1024:.0f} KiB)" in line, line
    assert a.strongest == b.strongest == {}  # (DPA-FMM: no strongest field; a CA-FMM round's count is said too)
    line = next(e.text for e in planning_entries(dataclasses.replace(a, strongest={0: 4})) if e.text.startswith("plan 0:"))
    assert f"; {n0} coverage fields shared by the robots that solved them and 4 strongest coverage fields, each for the next leg ({size0 / 1024:.0f} KiB)" in line, line
    ca = dataclasses.replace(a, strongest={0: 4}, coverage={0: [0, size0]})  # (CA-FMM's messages: a strongest field, no fields)
    line = next(e.text for e in planning_entries(ca) if e.text.startswith("plan 0:"))
    assert line.endswith(f"; 4 strongest coverage fields, each for the next leg ({size0 / 1024:.0f} KiB)"), line


@pytest.mark.slow
def test_metrics_command_side_by_side_json_csv_and_groups(logs, tmp_path):
    j, c = tmp_path / "m.json", tmp_path / "m.csv"
    rc, out, err = _run(["metrics", logs["dp"], logs["dpa"], "--json", j, "--csv", c, "--group-by", "goals"])
    assert rc == 0, err
    lines = out.split("\n\n")[0].splitlines()  # the side-by-side table, before the groups
    header = next(line for line in lines if line.startswith("algorithm"))
    assert all(col in header.split() for col in METRICS)
    rows = {line.split()[0]: line.split() for line in lines if line.split()[:1] in (["dp-fmm"], ["dpa-fmm"])}
    assert set(rows) == {"dp-fmm", "dpa-fmm"}
    rec = _recorded(logs["dp"])
    assert rows["dp-fmm"][1] == f"{float(rec['d_max']):.2f}"
    assert "N = 4 goals" in out and "differs" not in out
    doc = json.loads(j.read_text())
    assert doc["version"] == 1 and [e["algorithm"] for e in doc["logs"]] == ["dp-fmm", "dpa-fmm"]
    for e, path in zip(doc["logs"], (logs["dp"], logs["dpa"])):
        r = _recorded(path)
        assert e["metrics"] == {k: (int(r[k]) if k == "R" else float(r[k])) for k in METRICS}
        assert len(e["per_robot"]) == 4
    assert {(g["goals"], g["algorithm"], g["logs"]) for g in doc["groups"]} == {(4, "dp-fmm", 1), (4, "dpa-fmm", 1)}
    # T normalised per scenario (both logs are the same office)
    t = {e["algorithm"]: e["metrics"]["T"] for e in doc["logs"]}
    tn = {e["algorithm"]: e["T_norm"] for e in doc["logs"]}
    assert tn == {a: round(v / max(t.values()), 4) for a, v in t.items()}
    with open(c) as f:
        crows = list(csv.DictReader(f))
    assert [r["algorithm"] for r in crows] == ["dp-fmm", "dpa-fmm"]
    assert float(crows[0]["C_mean"]) == doc["logs"][0]["metrics"]["C_mean"]


@pytest.mark.slow
def test_metrics_labels_by_file_when_the_algorithm_repeats(logs, tmp_path):
    copy = tmp_path / "again.mcap"
    shutil.copy(logs["dp"], copy)
    rc, out, _ = _run(["metrics", logs["dp"], copy])
    assert rc == 0
    table = {line.split()[0]: line.split()[1:] for line in out.splitlines()[3:5]}
    assert set(table) == {"dp.mcap", "again.mcap"} and table["dp.mcap"] == table["again.mcap"]


# ------------------------------------------------------------------ replay


def _reached_independently(scn, signal, epochs, rows, t):
    """Robots reaching the base station at time t: pairwise fleet.signal.linked and a
    networkx BFS (independent of fleet.metrics' vectorised adjacency)."""
    grid = [g for t0, g in epochs if t0 <= t][-1]
    pos = [np.asarray(scn.base_station, float)] + [position_at(r, t)[0] for r in rows]
    G = nx.Graph()
    G.add_nodes_from(range(len(pos)))
    for a in range(len(pos)):
        for b in range(a + 1, len(pos)):
            if linked(grid, signal, pos[a], pos[b])[0]:
                G.add_edge(a, b)
    comp = nx.node_connected_component(G, 0)
    return np.array([k + 1 in comp for k in range(len(rows))])


@pytest.mark.slow
def test_replay_timeline_and_summaries(logs):
    rc, out, err = _run(["replay", logs["dpa"]])
    assert rc == 0, err
    ml = read_mission_log(logs["dpa"])
    for text in ("mission start", "plan: initial plan", "obstacle: 1 new walls reported", "replan: obstacle reported", "mission done"):
        assert text in out, text
    for v in ml.visits:
        assert f"goal {v.goal} reached by r{v.robot}" in out
    body = out.split("\n\n")[0].splitlines()[2:]
    times = [float(line.split()[0]) for line in body]
    assert times == sorted(times)
    # link changes agree with an independent check at the ticks around them
    epochs = map_epochs(ml.scenario, ml.wall_epochs)
    ticks = tick_times(ml)
    entries = timeline(ml, epochs)
    changes = [e for e in entries if e.kind == "link"]
    for e in changes:
        k = int(np.searchsorted(ticks, e.t))
        now = _reached_independently(ml.scenario, ml.signal, epochs, ml.rows, ticks[k])[e.robot]
        assert now == ("regains" in e.text)
        if k > 0:
            assert _reached_independently(ml.scenario, ml.signal, epochs, ml.rows, ticks[k - 1])[e.robot] != now
    for k in range(0, len(ticks), 25):  # and where nothing changes
        assert (link_states(ml.rows, ticks[k : k + 1], epochs, ml.base, ml.signal)[0] == _reached_independently(ml.scenario, ml.signal, epochs, ml.rows, ticks[k])).all()
    # per-robot summaries: distance, connected fraction, goals
    m = recompute_metrics(ml, epochs)
    summary = {line.split()[0]: line for line in out.split("\n\n")[1].splitlines()[1:]}
    assert sorted(summary) == [f"r{i}" for i in range(ml.n_robots)]
    for i in range(ml.n_robots):
        row = summary[f"r{i}"].split()
        assert float(row[1]) == pytest.approx(m.per_robot[i]["d"], abs=0.006)
        assert float(row[2]) == pytest.approx(m.per_robot[i]["C"], abs=0.0006)
        assert float(row[3]) == pytest.approx(m.per_robot[i]["O"], abs=0.0006)
        goals = [v.goal for v in ml.visits if v.robot == i]
        assert summary[f"r{i}"].rstrip().endswith(", ".join(map(str, goals)) or "-")


def _rerun_cli():
    exe = Path(sys.executable).parent / "rerun"
    return exe if exe.exists() else None


@pytest.mark.slow
def test_replay_to_rerun(logs, tmp_path):
    out = tmp_path / "mission.rrd"
    rc, text, err = _run(["replay", logs["dp"], "--rerun", out, "--rss"])
    assert rc == 0, err
    assert out.is_file() and out.stat().st_size > 10_000
    assert f"wrote {out}" in text
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary file left behind
    exe = _rerun_cli()
    if exe is not None:
        subprocess.run([exe, "analytics", "disable"], capture_output=True, timeout=60)
        p = subprocess.run([exe, "rrd", "verify", out], capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stderr[-2000:]
    try:
        from rerun.chunk import RrdReader
    except ImportError:
        pytest.skip("this rerun-sdk has no rerun.chunk.RrdReader: the recording was written (and verified, "
                    "with the rerun CLI) but its content is not read back")
    ml = read_mission_log(logs["dp"])
    ticks = tick_times(ml)
    chunks = {}
    for ch in RrdReader(out).stream():
        chunks.setdefault(str(ch.entity_path), []).append(ch)
    for name in ("/map/walls/concrete", "/map/walls/glass", "/map/rss_base", "/map/base", "/map/goals", "/links", "/events", "/rss/r0"):
        assert name in chunks, name
    for i in range(ml.n_robots):
        temporal = [c for c in chunks[f"/robots/r{i}"] if not c.is_static]
        rb = temporal[0].to_record_batch()
        t = np.array([x.total_seconds() for x in rb.column("sim_time").to_pylist()], float)
        pos = np.array([p[0] for p in rb.column("Points2D:positions").to_pylist()], float)
        assert np.allclose(t, ticks)
        assert np.allclose(pos, position_at(ml.rows[i], ticks), atol=1e-4)


@pytest.mark.slow
def test_replay_over_zenoh_under_a_new_mission_name(logs):
    ml = read_mission_log(logs["dp"])
    expected = [m for m in ml.messages if m.topic.startswith("fleet/")]
    port = free_port()
    with Bus(TransportConfig(listen=(f"tcp/127.0.0.1:{port}",))) as bus:
        bus.subscribe("fleet/**")
        rc, out, err = _run(["replay", logs["dp"], "--zenoh", "--speed", "max", "--mission", "copy-1", "--connect", f"tcp/127.0.0.1:{port}", "--wait", "5"])
        assert rc == 0, err
        assert f"republished {len(expected)} messages on fleet/copy-1/**" in out
        got = []
        deadline = time.monotonic() + 10.0
        while len(got) < len(expected) and time.monotonic() < deadline:
            item = bus.get(0.2)
            if item is not None:
                got.append(item)
    assert len(got) == len(expected)
    for item in got:
        assert parse_key(item.key)[0] == "copy-1"
        assert decode(item.key, item.payload)["mission"] == "copy-1"  # the payload was rewritten too
    # per key, the payloads arrive in log order and carry the same content
    by_key = {}
    for item in got:
        by_key.setdefault(item.key.replace("fleet/copy-1/", f"fleet/{ml.mission}/"), []).append(json.loads(item.payload))
    for m in expected:
        obj = by_key[m.topic].pop(0)
        assert obj == dict(m.obj, mission="copy-1")


@pytest.mark.slow
def test_replay_over_zenoh_is_paced_by_the_log_times(logs):
    ml = read_mission_log(logs["dp"])
    ts = [m.log_time_ns for m in ml.messages if m.topic.startswith("fleet/")]
    span = (ts[-1] - ts[0]) / 1e9
    port = free_port()
    with Bus(TransportConfig(listen=(f"tcp/127.0.0.1:{port}",))) as bus:
        bus.subscribe("fleet/**")
        rc, out, err = _run(["replay", logs["dp"], "--zenoh", "--speed", "10", "--connect", f"tcp/127.0.0.1:{port}", "--wait", "5"])
        assert rc == 0, err
        recv = []
        deadline = time.monotonic() + 10.0
        while len(recv) < len(ts) and time.monotonic() < deadline:
            item = bus.get(0.2)
            if item is not None:
                recv.append(item.recv_ns)
    assert len(recv) == len(ts)
    spread = (max(recv) - min(recv)) / 1e9
    assert span / 10 * 0.9 <= spread <= span / 10 + 1.0
    assert "at 10x the logged pace" in out


# ------------------------------------------------------------------ figure


def _has_matplotlib():
    return importlib.util.find_spec("matplotlib") is not None


def _check_png(path, rows):
    from PIL import Image

    with Image.open(path) as im:
        assert im.format == "PNG"
        w, h = im.size
    assert w > 800 and h > 300 * rows


@pytest.mark.slow
def test_figure_of_a_plan_json_and_of_a_log(logs, tmp_path):
    plan = tmp_path / "plan.json"
    assert _run(["plan", logs["plain"], "--algorithm", "all", "--json", plan])[0] == 0
    fig_plan, fig_log = tmp_path / "plan.png", tmp_path / "log.png"
    rc1, out1, err1 = _run(["figure", plan, "--scenario", logs["plain"], "-o", fig_plan])
    rc2, out2, err2 = _run(["figure", logs["dpa"], "-o", fig_log])
    if _has_matplotlib():
        assert (rc1, rc2) == (0, 0), (err1, err2)
        _check_png(fig_plan, len(ALGORITHMS))
        _check_png(fig_log, 1)
        assert f"{len(ALGORITHMS)} panels ({', '.join(ALGORITHMS)})" in out1
    else:
        assert (rc1, rc2) == (2, 2)
        assert "pip install matplotlib" in err1 and len(err1.strip().splitlines()) == 1
        assert not fig_plan.exists() and not fig_log.exists()
    # a plan JSON holds no map
    rc, _, err = _run(["figure", plan, "-o", tmp_path / "x.png"])
    assert rc == 2 and "--scenario" in err and not (tmp_path / "x.png").exists()


@pytest.mark.slow
def test_figure_dashed_stretches_are_the_disconnected_time(logs):
    from fleet_tools.figure import load_panels

    panels, _ = load_panels(logs["dp"])
    (p,) = panels
    ml = read_mission_log(logs["dp"])
    epochs = map_epochs(ml.scenario, ml.wall_epochs)
    rng = np.random.default_rng(0)
    dashed = 0
    for i, (r, conn) in enumerate(zip(p.rows, p.connected)):
        assert len(conn) == len(r) - 1
        dashed += int((~conn).sum())
        # away from the changes, a segment is dashed exactly when the robot is cut off
        steady = [j for j in range(1, len(conn) - 1) if conn[j - 1] == conn[j] == conn[j + 1] and r[j + 1, 0] > r[j, 0]]
        for j in rng.choice(steady, size=min(8, len(steady)), replace=False) if steady else ():
            t = 0.5 * (r[j, 0] + r[j + 1, 0])
            assert conn[j] == _reached_independently(ml.scenario, ml.signal, epochs, ml.rows, t)[i]
    m = recompute_metrics(ml, epochs)
    assert (dashed > 0) == (m.C_min < 1.0)
    relays = {pl.robot: pl.relay_at for pl in ml.plans if pl.relay_at is not None}
    assert len(p.relays) == len(relays) and len(relays) > 0


def test_figure_without_matplotlib_says_how_to_install_it(tmp_path, monkeypatch):
    log = tmp_path / "tiny.mcap"
    _tiny_log(log)
    for name in ("matplotlib", "matplotlib.figure", "matplotlib.backends", "matplotlib.backends.backend_agg"):
        monkeypatch.setitem(sys.modules, name, None)
    rc, out, err = _run(["figure", log, "-o", tmp_path / "f.png"])
    assert rc == 2
    assert err.strip() == "fleet: error: fleet figure needs matplotlib, which is not installed: pip install matplotlib"
    assert not (tmp_path / "f.png").exists()


# ------------------------------------------------------------------ damaged logs


@pytest.mark.slow
def test_truncated_log_is_read_up_to_the_damage_and_recovered(logs, tmp_path):
    data = logs["dpa"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    full = read_mission_log(logs["dpa"])
    part = read_mission_log(cut)
    assert not part.complete and part.error and part.result is None
    assert 0 < part.n_messages < full.n_messages
    for a, b in zip(part.rows, full.rows):  # a prefix of each trajectory
        assert np.array_equal(a, b[: len(a)])
    assert part.visits == full.visits[: len(part.visits)]
    for cmd in (["metrics", cut], ["replay", cut]):
        rc, out, err = _run(cmd)
        assert rc == 0, err
        warn = [line for line in err.splitlines() if "damaged log" in line]
        assert len(warn) == 1 and str(part.n_messages) in warn[0] and part.error in warn[0]
    rc, out, _ = _run(["metrics", cut])
    assert "no fleet.result" in out
    assert "log ends: no mission_done event (the log is cut short)" in _run(["replay", cut])[1]
    fixed = tmp_path / "fixed.mcap"
    rc, out, err = _run(["recover", cut, "-o", fixed])
    assert rc == 0, err
    assert f"recovered {part.n_messages} messages" in out
    assert "lost: everything after byte" in out and part.error in out
    again = read_mission_log(fixed)
    assert again.complete and again.n_messages == part.n_messages
    assert recompute_metrics(again).as_dict() == recompute_metrics(part).as_dict()
    # never over an existing file
    before = fixed.read_bytes()
    rc, _, err = _run(["recover", cut, "-o", fixed])
    assert rc == 2 and "already exists" in err and fixed.read_bytes() == before
    rc, out, _ = _run(["recover", logs["dp"], "-o", tmp_path / "whole.mcap"])
    assert rc == 0 and "nothing lost" in out


# ------------------------------------------------------------------ small synthetic logs


MISSION = "tiny"


def _tiny_scenario():
    return {
        "version": 1, "name": "tiny",
        "map": {"width": 20.0, "height": 10.0, "resolution": 0.25, "walls": [[[10.0, 0.0], [10.0, 6.0]]]},
        "base_station": [2.0, 2.0], "goals": [[6.0, 2.0], [16.0, 2.0]], "robots": [[2.0, 3.0], [2.0, 4.0]],
    }


def _pose(robot, tick, trail):
    x, y = trail[-1][1], trail[-1][2]
    return {"timestamp": timestamp(tick * 0.5), "frame_id": "map",
            "pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "mission": MISSION, "robot": robot, "tick": tick, "sim_time": tick * 0.5, "state": "moving", "trail": trail}


def _event(t, type_, robot=None, goals=(), detail=""):
    return {"mission": MISSION, "sim_time": t, "type": type_, "robot": robot, "goals": list(goals), "detail": detail}


def _tiny_log(path, invalid: bool = False):
    """A hand-made mission log: r0 reaches goal 0 at t = 0.8 between two ticks, r1 is
    lost at t = 1.0 and its later pose must be ignored, like an invalid pose."""
    from fleet.signal import SignalParams

    scn = _tiny_scenario()
    T0 = 1_700_000_000_000_000_000
    msgs = [
        ("scenario", None, {"mission": MISSION, "sim_time": 0.0, "scenario": scn, "signal": SignalParams().to_dict(), "algorithm": "fmm", "seed": 3}),
        ("event", None, _event(0.0, "mission_start", detail="2 robots, 2 goals")),
        ("clock", None, {"mission": MISSION, "tick": 0, "sim_time": 0.0, "dt": 0.5, "stop": False}),
        ("pose", "r0", _pose("r0", 0, [[0.0, 2.0, 3.0]])),
        ("pose", "r1", _pose("r1", 0, [[0.0, 2.0, 4.0]])),
        ("clock", None, {"mission": MISSION, "tick": 1, "sim_time": 0.5, "dt": 0.5, "stop": False}),
        ("pose", "r0", _pose("r0", 1, [[0.5, 4.0, 2.5]])),
        ("pose", "r1", _pose("r1", 1, [[0.5, 3.0, 4.0]])),
        ("clock", None, {"mission": MISSION, "tick": 2, "sim_time": 1.0, "dt": 0.5, "stop": False}),
        ("pose", "r0", _pose("r0", 2, [[0.8, 6.0, 2.0], [1.0, 6.0, 2.0]])),
        ("event", None, _event(1.0, "goal_reached", "r0", [0], "goal 0 reached by r0 at t = 0.8 s")),
        ("event", None, _event(1.0, "robot_lost", "r1", [1], "r1 lost at t = 1 s")),
        ("pose", "r1", _pose("r1", 2, [[1.0, 9.0, 9.0]])),
        ("event", None, _event(1.0, "mission_done", None, [0], "1 of 2 goals visited")),
    ]
    with Recorder(path) as rec:
        rec.add_metadata("fleet.scenario", {"yaml": yaml.safe_dump(scn), "mission": MISSION, "algorithm": "fmm", "seed": "3"})
        for k, (kind, robot, obj) in enumerate(msgs):
            key = key_for(MISSION, kind, robot)
            from fleet.messages import schema_for_kind

            rec.write(key, schema_for_kind(kind), encode(schema_for_kind(kind), obj), T0 + k * 1000)
            if invalid and k == 6:  # an r0 pose for another mission, recorded but dropped
                bad = dict(_pose("r0", 1, [[0.6, 15.0, 9.0]]), mission="other")
                rec.write(key, "foxglove.PoseInFrame", json.dumps(bad).encode(), T0 + k * 1000 + 1)
        rec.add_metadata("fleet.result", {"invalid_messages": "1" if invalid else "0"})


@pytest.mark.parametrize("invalid", [False, True])
def test_log_is_replayed_the_way_the_base_station_processed_it(tmp_path, invalid):
    path = tmp_path / "tiny.mcap"
    _tiny_log(path, invalid)
    ml = read_mission_log(path)
    assert (ml.mission, ml.algorithm, ml.seed, ml.n_robots, ml.dt) == (MISSION, "fmm", 3, 2, 0.5)
    assert ml.rows[0].tolist() == [[0.0, 2.0, 3.0], [0.5, 4.0, 2.5], [0.8, 6.0, 2.0], [1.0, 6.0, 2.0]]
    assert ml.rows[1].tolist() == [[0.0, 2.0, 4.0], [0.5, 3.0, 4.0]]  # the pose after robot_lost is ignored
    assert ml.invalid == (1 if invalid else 0)
    assert [(v.goal, v.robot, v.time) for v in ml.visits] == [(0, 0, 0.8)]  # the row's time, not the tick's
    assert ml.lost == {1: 1.0}
    kinds = [e.kind for e in timeline(ml)]
    assert kinds[0] == "mission_start" and kinds[-1] == "mission_done" and "robot_lost" in kinds
    m = recompute_metrics(ml)
    assert m.R == 2 and m.goal_link == 0.5 and m.T == 1.0


def test_mission_log_is_pure_over_what_was_read(tmp_path):
    path = tmp_path / "tiny.mcap"
    _tiny_log(path)
    read = read_log(path)
    a, b = mission_log(read), mission_log(read)
    assert [r.tolist() for r in a.rows] == [r.tolist() for r in b.rows] and a.visits == b.visits


# ------------------------------------------------------------------ bad input


def _only_log_topic(path):
    with Recorder(path) as rec:
        obj = {"timestamp": {"sec": 1, "nsec": 0}, "level": 2, "message": "hello", "name": "x", "file": "f.py", "line": 1}
        rec.write("/log", "foxglove.Log", encode("foxglove.Log", obj), 1)


BAD = {
    "not-mcap": lambda p: p.write_text("version: 1\n"),
    "only-log-topic": _only_log_topic,
    "missing": lambda p: None,
    "directory": lambda p: p.mkdir(),
}


@pytest.mark.parametrize("tool", ["metrics", "replay", "figure", "recover", "replay-rerun"])
@pytest.mark.parametrize("bad", sorted(BAD))
def test_bad_input_is_one_line_naming_the_file_and_writes_nothing(tmp_path, tool, bad):
    src = tmp_path / "in" / "input.mcap"
    src.parent.mkdir()
    BAD[bad](src)
    out = tmp_path / "out"
    out.mkdir()
    argv = {
        "metrics": ["metrics", src, "--json", out / "m.json", "--csv", out / "m.csv"],
        "replay": ["replay", src],
        "replay-rerun": ["replay", src, "--rerun", out / "r.rrd"],
        "figure": ["figure", src, "-o", out / "f.png"],
        "recover": ["recover", src, "-o", out / "fixed.mcap"],
    }[tool]
    rc, stdout, err = _run(argv)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fleet: error: ") and str(src) in lines[0], err
    assert list(out.iterdir()) == []


def test_replay_option_errors(tmp_path):
    log = tmp_path / "tiny.mcap"
    _tiny_log(log)
    for argv, text in (
        (["replay", log, "--mission", "x"], "--zenoh"),
        (["replay", log, "--zenoh", "--mission", "bad/name"], "mission name"),
        (["replay", log, "--zenoh", "--speed", "0"], "--speed"),
        (["replay", log, "--zenoh", "--speed", "fast"], "--speed"),
        (["replay", log, "--rss"], "--rerun"),
        (["replay", log, "--rerun", tmp_path / "nowhere" / "x.rrd"], "does not exist"),
        (["figure", log, "-o", tmp_path / "f.gif"], "format"),
        (["metrics", log, "--json", tmp_path], "directory"),
    ):
        rc, out, err = _run(argv)
        assert rc == 2 and text in err and len(err.strip().splitlines()) == 1, (argv, err)


# ------------------------------------------------------------------ logs of message version 1

V1_LOG = Path(__file__).parent / "data" / "mission-message-v1.mcap"  # fleet mission, 2 goals, dpa-fmm, written before message version 2


def test_a_message_version_1_log_reads_as_version_2():
    """A log written with message version 1 (plans carried the CA-FMM coverage, paths no
    priority): its plans and paths are upgraded as read (fleet.messages.upgrade), none
    is counted invalid, and the metrics are the ones its base station computed."""
    from fleet.messages import MESSAGE_VERSION, PlanMsg, stored_version, upgrade
    from fleet.recording import read_log
    from fleet_tools.logdata import log_version

    log = read_log(V1_LOG)
    assert log_version(log) == 1 < MESSAGE_VERSION
    assert {stored_version(info.data) for info in log.schemas.values()} == {1}
    ml = mission_log(log)
    assert ml.invalid == 0 and len(ml.plans) == 2 and len(ml.paths) == 3
    assert [p.goals for p in sorted(ml.plans, key=lambda p: p.robot)] == [(None,), (1, 0)]
    assert [leg.priority for leg in ml.plans[1].legs] == [0, 1] and all(leg.relays is None for leg in ml.plans[1].legs)
    m = recompute_metrics(ml).as_dict()
    assert {k: float(v) for k, v in ml.result.items() if k in m} == pytest.approx(m, abs=1e-4)
    # the upgrade is pure and leaves a current message alone
    v1 = next(msg.obj for msg in log.messages if msg.topic.endswith("/base/plan/r1"))
    assert "sources" in v1["legs"][0] and "priority" not in v1["legs"][0]
    up = PlanMsg.from_dict(upgrade("fleet.Plan", v1, 1))
    assert up.to_dict() == upgrade("fleet.Plan", up.to_dict(), MESSAGE_VERSION)
    rc, out, err = _run(["replay", V1_LOG])
    assert rc == 0 and "goal 0 reached by r1" in out and "invalid" not in out + err, out + err


def test_replay_over_zenoh_without_a_subscriber_and_without_wait_says_so():
    """No --wait and nobody subscribed: the replay waits its default 2 s, publishes
    anyway and says that no subscriber showed up (it crashed with a TypeError, formatting
    the missing --wait). A real Zenoh peer listens on loopback; it subscribes to nothing."""
    port = free_port()
    with Bus(TransportConfig(listen=(f"tcp/127.0.0.1:{port}",))):
        rc, out, err = _run(["replay", V1_LOG, "--zenoh", "--speed", "max", "--connect", f"tcp/127.0.0.1:{port}"])
    assert rc == 0, err
    assert "no subscriber showed up within 2 s" in out, out


def test_replay_says_the_robots_planned_their_paths_in_priority_order(logs):
    """Reading a mission log shows the distributed planning: each plan round's leg paths
    came from the robots' own topics, every CA-FMM leg after the legs before it."""
    import dataclasses

    ml = read_mission_log(logs["dp"])
    rounds = planning_entries(ml)
    seqs = sorted({p.seq for p in ml.plans if p.legs})
    assert [e.text.split(":")[0] for e in rounds] == [f"plan {s}" for s in seqs]
    for s, e in zip(seqs, rounds):
        n = sum(len(p.legs) for p in ml.plans if p.seq == s)
        assert e.text.startswith(f"plan {s}: {n} leg paths planned by the robots themselves, in priority order"), e.text
    assert any(e.kind == "paths" for e in timeline(ml))
    # the same paths in reverse order: the line says which leg came too early
    rev = dataclasses.replace(ml, paths=ml.paths[::-1])
    assert "not in priority order" in planning_entries(rev)[0].text
