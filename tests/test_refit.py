"""Online refit (issue 13): a scenario's world radio, the rolling refit of fleet.refit,
the base station's refit and replan (in-process, messages through the real codec), and
``fleet mission --refit`` as real processes recorded to MCAP.

The world of these offices is another building than the prior: walls 6 dB (prior 10),
both exponents 2.0 (1.7, 1.4), L0 4 dB higher: its links are far shorter than the
planner's prior believes.
"""

from __future__ import annotations

import collections
import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import yaml

from fleet.errors import FleetError
from fleet.fit import fit_path_loss
from fleet.generate import random_office
from fleet.messages import TYPED, decode, parse_key
from fleet.mission import run_mission
from fleet.recording import read_log
from fleet.refit import LOSS_PARAMS, CrossingMemo, RefitConfig, SampleWindow, broken_legs, planning_model, refit, refit_due
from fleet.report import dumps, result_to_dict
from fleet.scenario import build_grid, scenario_from_dict, scenario_to_dict
from fleet.signal import linked, measure_rss
from harness.nodes import LoopbackBus
from harness.nodes import run_nodes as _run_nodes

PY = sys.executable
WORLD = {"wall_db": 6.0, "n_los": 2.0, "n_nlos": 2.0, "l0_db": 44.0}


def _world_office(n_goals: int, seed: int, world=WORLD):
    d = scenario_to_dict(random_office(n_goals, seed))
    if world is not None:
        d["world"] = {"signal": dict(world)}
    return scenario_from_dict(d)


@pytest.fixture(scope="module")
def world_run():
    """A 6-goal office whose world is the other building, run with --refit."""
    scn = _world_office(6, 3)
    base, bus = _run_nodes(scn, "dpa-fmm", "refit", refit=RefitConfig())
    return scn, base, bus


# ------------------------------------------------------------------ scenario


@pytest.mark.parametrize(
    "world, needle",
    [
        (5, "world: expected a mapping"),
        ({"signal": {"walls_db": 6}}, "world.signal.walls_db: unknown signal parameter"),
        ({"radio": {}}, "world.radio: unknown key"),
        ({}, "world.signal: missing"),
        ({"signal": {"n_los": "two"}}, "world.signal.n_los: expected a number"),
        ({"signal": {"n_los": 0.1}}, "signal.n_los: must be in"),
    ],
)
def test_bad_world_keys_give_the_usual_one_line_error(tmp_path, world, needle):
    d = scenario_to_dict(random_office(3, 1))
    d["world"] = world
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(d))
    p = subprocess.run([PY, "-m", "fleet", "plan", str(path), "-a", "fmm"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and str(path) in lines[0], p.stderr


def test_world_round_trips_and_overrides_only_what_it_names():
    scn = _world_office(3, 1)
    assert scn.world == replace(scn.signal, **WORLD)
    assert scn.world_signal == scn.world
    back = scenario_from_dict(scenario_to_dict(scn))
    assert back.world == scn.world and back.signal == scn.signal
    plain = _world_office(3, 1, world=None)
    assert plain.world is None and plain.world_signal == plain.signal
    assert "world" not in scenario_to_dict(plain)


def test_a_scenario_without_world_plans_byte_for_byte_as_one_whose_world_is_the_prior():
    plain = _world_office(4, 2, world=None)
    same = _world_office(4, 2, world={})
    for alg in ("ca-fmm", "dpa-fmm"):
        a, b = run_mission(plain, alg), run_mission(same, alg)
        assert a.metrics_prior is None and b.metrics_prior is None
        assert dumps(result_to_dict(a)) == dumps(result_to_dict(b))


def test_metrics_are_judged_under_the_world_and_the_prior_view_is_kept():
    scn = _world_office(8, 1)
    res = run_mission(scn, "dpa-fmm")
    prior = run_mission(replace(scn, world=None), "dpa-fmm")
    # The same trajectories (planning saw only the prior) ...
    assert all(np.array_equal(a, b) for a, b in zip(res.rows, prior.rows))
    # ... the prior's view is the mission without a world; the world's is worse.
    assert res.metrics_prior.as_dict() == prior.metrics.as_dict()
    assert res.metrics.goal_link < res.metrics_prior.goal_link
    d = result_to_dict(res)
    assert d["metrics_prior"] == prior.metrics.as_dict() and d["world_signal"] == scn.world.to_dict()


# ------------------------------------------------------------------ fleet.refit, pure


def test_sample_window_is_bounded_and_keeps_the_newest():
    scn = _world_office(3, 1)
    grid = build_grid(scn.map)
    rng = np.random.default_rng(0)
    w = SampleWindow(100)
    for k in range(7):
        tx = rng.uniform([1, 1], [60, 40], (30, 2))
        rx = rng.uniform([1, 1], [60, 40], (30, 2))
        w.add(grid, tx, rx, rng.normal(-60, 5, 30), np.full(30, float(k)), np.arange(30))
    assert len(w) == 100 and w.total == 210
    d, nw, ng, rss, link, t = w.arrays()
    assert len(d) == 100 and list(t) == sorted(t) and t[0] >= 3 and t[-1] == 6
    los, nlos = w.counts()
    assert los + nlos == 100


def test_refit_is_the_offline_estimator_on_the_window():
    scn = _world_office(3, 1)
    grid = build_grid(scn.map)
    rng = np.random.default_rng(1)
    tx = rng.uniform([1, 1], [69, 49], (3000, 2))
    rx = tx + rng.normal(0, 8, (3000, 2))
    rx = np.clip(rx, 0.5, [69.5, 49.5])
    rss = measure_rss(grid, scn.world, tx, rx, rng)
    w = SampleWindow(5000)
    w.add(grid, tx, rx, rss, np.arange(3000.0), np.zeros(3000, np.int64))
    d, nw, ng, r, link, t = w.arrays()
    got = refit(w, scn.signal)
    want = fit_path_loss(d, nw, ng, r, link=link, order=t, prior=scn.signal)
    assert got.params == want.params
    assert abs(got.params.wall_db - 6.0) < 1.0 and abs(got.params.n_los - 2.0) < 0.15


def test_refit_due_needs_both_classes_and_k_reports_or_s_seconds():
    cfg = RefitConfig(every_reports=10, every_seconds=5.0, min_los=5, min_nlos=5)
    scn = _world_office(3, 1)
    grid = build_grid(scn.map)
    w = SampleWindow(100)
    base = np.asarray(scn.base_station)
    w.add(grid, np.tile(base, (6, 1)), np.tile(base + [0.5, 0.0], (6, 1)), np.full(6, -40.0), np.arange(6.0), np.zeros(6, np.int64))
    assert w.counts() == (6, 0)
    assert not refit_due(cfg, w, 100, 100.0)  # no NLoS samples
    far = np.array([[1.0, 1.0]])
    w.add(grid, np.tile(base, (6, 1)), np.tile(far, (6, 1)), np.full(6, -90.0), np.arange(6.0), np.ones(6, np.int64))
    assert w.counts()[1] == 6
    assert refit_due(cfg, w, 10, 0.0) and refit_due(cfg, w, 0, 5.0)
    assert not refit_due(cfg, w, 9, 4.0)


def test_bad_refit_config_names_the_item():
    with pytest.raises(Exception, match="every_reports"):
        RefitConfig(every_reports=0)
    with pytest.raises(Exception, match="every_seconds"):
        RefitConfig(every_seconds=float("nan"))
    for bad in (-0.5, float("inf"), "1", True, 11.0):
        with pytest.raises(FleetError, match=r"refit margin: expected a number of standard errors in \[0, 10\], got "):
            RefitConfig(margin=bad)


def test_the_planning_model_is_the_fit_made_pessimistic_by_the_margin():
    scn = _world_office(6, 3)
    grid = build_grid(scn.map)
    rng = np.random.default_rng(4)
    w = SampleWindow(5000)
    tx, rx = rng.uniform([2, 2], [68, 48], (3000, 2)), rng.uniform([2, 2], [68, 48], (3000, 2))
    w.add(grid, tx, rx, measure_rss(grid, scn.world, tx, rx, rng), np.arange(3000) * 0.5, np.arange(3000) % 40)
    res = refit(w, scn.signal)
    assert planning_model(res, 0.0) == res.params
    for z in (1.0, 2.5):
        m = planning_model(res, z)
        for k in LOSS_PARAMS:  # each loss term fitted: raised by z standard errors, so every link is weaker
            assert k in res.fitted and getattr(m, k) == pytest.approx(getattr(res.params, k) + z * res.stderr[k], abs=1e-12)
        for k in ("tx_power_dbm", "gamma_dbm", "sigma2_los", "sigma2_nlos"):
            assert getattr(m, k) == getattr(res.params, k)
        p = rng.uniform([2, 2], [68, 48], (2000, 2))
        q = np.clip(p + rng.uniform(-25, 25, (2000, 2)), [1, 1], [69, 49])
        assert not (linked(grid, m, p, q) & ~linked(grid, res.params, p, q)).any()  # no link the fit lacks
        assert (linked(grid, res.params, p, q) & ~linked(grid, m, p, q)).any()  # the edge links go
    # within the model's bounds, however large the standard error
    big = replace(res, stderr=dict(res.stderr, n_nlos=1e6))
    assert planning_model(big, 1.0).n_nlos == 10.0


def test_broken_legs_same_model_breaks_nothing_a_worse_one_breaks_what_it_covers():
    scn = _world_office(6, 3)
    grid = build_grid(scn.map)
    prior = scn.signal
    rng = np.random.default_rng(2)
    base = np.asarray(scn.base_station, float)
    legs = [(rng.uniform([2, 2], [68, 48]), np.vstack([base, rng.uniform([2, 2], [68, 48], (3, 2))])) for _ in range(40)]
    assert broken_legs(grid, legs, prior, prior, base) == []
    worse = replace(prior, l0_db=prior.l0_db + 12.0)

    def reaches(p, target, src):  # a plain search: the target's component holds the base station
        nodes = [tuple(x) for x in src] + [tuple(target)]
        comp, todo = {len(nodes) - 1}, [len(nodes) - 1]
        while todo:
            a = todo.pop()
            for b in range(len(nodes)):
                if b not in comp and linked(grid, p, np.asarray(nodes[a]), np.asarray(nodes[b]))[0]:
                    comp.add(b)
                    todo.append(b)
        return 0 in comp

    covered = [k for k, (t, s) in enumerate(legs) if reaches(prior, t, s)]
    gone = [k for k in covered if not reaches(worse, *legs[k])]
    assert covered and gone and len(gone) < len(covered), "this draw does not test both cases"
    assert broken_legs(grid, legs, prior, worse, base) == gone
    assert broken_legs(grid, [(legs[0][0], np.zeros((0, 2)))], prior, worse, base) == []  # an FMM leg relies on no link
    # The crossings counted for one model serve the next (they do not depend on it): a memo
    # kept across models gives the plain search's answer for each, and counts nothing again.
    memo = CrossingMemo()
    for m in (worse, replace(prior, wall_db=prior.wall_db + 6.0), replace(prior, n_nlos=1.9, glass_db=6.0), replace(prior, l0_db=prior.l0_db - 3.0)):
        want = [k for k in covered if not reaches(m, *legs[k])]
        assert broken_legs(grid, legs, prior, m, base, memo) == want
    n = len(memo)
    assert n and broken_legs(grid, legs, prior, worse, base, memo) == gone and len(memo) == n


# ------------------------------------------------------------------ the base station


def test_refit_converges_to_the_world_on_a_long_mission(world_run):
    scn, base, _ = world_run
    ok = [r for r in base.refits if not r.get("error")]
    assert len(ok) >= 5, f"{len(ok)} refits"
    last = ok[-1]["params"]
    w = scn.world
    assert abs(last["wall_db"] - w.wall_db) <= 1.0
    assert abs(last["n_los"] - w.n_los) <= 0.15 and abs(last["n_nlos"] - w.n_nlos) <= 0.15
    assert abs(last["l0_db"] - w.l0_db) <= 1.0
    assert ok[-1]["samples"] <= RefitConfig().capacity
    # P_tx and gamma are the prior's: the fit cannot identify them
    assert last["tx_power_dbm"] == scn.signal.tx_power_dbm and last["gamma_dbm"] == scn.signal.gamma_dbm


def test_a_refit_that_breaks_a_planned_link_replans_and_the_new_links_hold_in_the_world(world_run):
    scn, base, bus = world_run
    first = next(r for r in base.refits if not r.get("error"))
    assert first["replan"] and first["legs_broken"] > 0
    replans = [e for e in bus.events if e["type"] == "replan"]
    assert replans and replans[0]["detail"].startswith(f"refit {first['seq']} at t = ")
    # Every plan made after that carries its model, and its coverage holds in the world.
    grid = build_grid(scn.map)
    plans = [decode(k, d) for k, d in bus.sent if "/base/plan/" in k]
    later = [p for p in plans if p["seq"] > 0]
    assert later and all("signal" in p for p in later) and all("signal" not in p for p in plans if p["seq"] == 0)
    # ... the fit made pessimistic by the margin (--refit-margin, default 1), which each refit names
    planned = [r["planned"] for r in base.refits if not r.get("error")]
    assert all(p["signal"] in planned for p in later) and all(r["planned"] != r["params"] for r in base.refits if not r.get("error"))
    # (the plan message carries no coverage since message v2: the base station's own
    # legs of its last plan give each leg's sources)
    assert base.plan_legs
    for goal, target, src in base.plan_legs:
        if len(src):
            assert linked(grid, scn.world, np.broadcast_to(target, src.shape), src).any(), (goal, target)
    m = base.metrics()
    before = run_mission(scn, "dpa-fmm").metrics
    assert m.goal_link == 1.0 and m.goal_link > before.goal_link and m.C_mean > before.C_mean


def test_a_refit_that_changes_no_link_does_not_replan_and_the_plans_are_byte_for_byte():
    scn = _world_office(6, 3, world=None)  # the world is the prior: the fit finds it
    base, bus = _run_nodes(scn, "dpa-fmm", "refit", refit=RefitConfig())
    plain, pbus = _run_nodes(scn, "dpa-fmm", "refit")
    ok = [r for r in base.refits if not r.get("error")]
    assert ok and all(not r["replan"] and r["legs_broken"] == 0 for r in ok)
    assert not [e for e in bus.events if e["type"] == "replan"]
    plans = [(k, d) for k, d in bus.sent if "/base/plan/" in k]
    assert plans == [(k, d) for k, d in pbus.sent if "/base/plan/" in k]
    assert base.metrics().as_dict() == plain.metrics().as_dict() == run_mission(scn, "dpa-fmm").metrics.as_dict()
    assert plain.refits == [] and base.refits


class _LateBus(LoopbackBus):
    """The loopback bus with what scheduling can do to a real mission: every RSS report
    reaches the base station only after the tick it is of is complete (just before the
    next clock), and a robot that is not waiting for peers' paths hears them only after
    the next clock (which can overtake them on a loaded machine)."""

    def __init__(self, *a):
        super().__init__(*a)
        self.held_rss: list = []
        self.held_paths: list = []
        self.after_clock = False
        self.late = 0  # paths that came after a clock

    def drops(self, to, msg):
        if not self.agents[to].waiting:
            self.held_paths.append((to, msg))
            return True
        return False

    def taken(self, key, data):
        _, kind, _ = parse_key(key)
        if self.after_clock:
            self.after_clock = False
            held, self.held_paths = self.held_paths, []
            self.late += len(held)
            for to, msg in held:
                self.from_robot(to, self.agents[to].on_peer_path(msg))
        if kind == "clock":
            held, self.held_rss = self.held_rss, []
            for m in held:
                self.base.on_rss(m)
            self.after_clock = True

    def _deliver(self):
        keep = collections.deque()
        while self.q:  # (the reports wait; everything else as it comes)
            key, data = self.q.popleft()
            if parse_key(key)[1] == "rss":
                self.held_rss.append(TYPED["fleet.RssReport"].from_dict(decode(key, data), check=False))
            else:
                keep.append((key, data))
        self.q = keep
        if self.q:
            super()._deliver()
            if self.q:
                self._deliver()


def test_what_a_refit_sees_does_not_depend_on_when_messages_arrive():
    """Reports late, peers' paths late: the same refits, replans and plans as in FIFO order."""
    scn = _world_office(6, 3)
    base, bus = _run_nodes(scn, "dpa-fmm", "refit", refit=RefitConfig())
    late, lbus = _run_nodes(scn, "dpa-fmm", "refit", bus_cls=_LateBus, refit=RefitConfig())
    assert lbus.late > 20, "this draw delays no path"
    assert late.refits == base.refits and len(base.refits) >= 5 and any(r["replan"] for r in base.refits)
    assert [(k, d) for k, d in lbus.sent if "/base/plan/" in k] == [(k, d) for k, d in bus.sent if "/base/plan/" in k]
    assert late.metrics().as_dict() == base.metrics().as_dict()


# ------------------------------------------------------------------ fleet mission --refit


@pytest.mark.slow
def test_fleet_mission_refit_records_each_fit_and_the_replan(tmp_path):
    d = scenario_to_dict(random_office(4, 3))
    d["world"] = {"signal": dict(WORLD)}
    path = tmp_path / "w.yaml"
    path.write_text(yaml.safe_dump(d))
    log = tmp_path / "w.mcap"
    p = subprocess.run([PY, "-m", "fleet", "mission", str(path), "--refit", "--refit-seconds", "4", "--log", str(log), "--timeout", "600"],
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "links judged under the world's radio" in p.stdout and "as the planner's prior sees it" in p.stdout
    assert "refits:" in p.stdout and "world" in p.stdout
    lg = read_log(log)
    assert lg.complete
    fits = [m for m in lg.messages if m.topic.endswith("/base/refit")]
    assert fits and all(m.schema_name == "fleet.Refit" for m in fits)
    objs = [m.decoded() for m in fits]
    assert [o["seq"] for o in objs] == list(range(len(objs)))
    assert all(o["sim_time"] > 0 and o["samples_los"] + o["samples_nlos"] == o["samples"] for o in objs)
    assert any(o["replan"] for o in objs)
    events = [m.decoded() for m in lg.messages if m.topic.endswith("/base/event")]
    assert any(e["type"] == "replan" and e["detail"].startswith("refit ") for e in events)
    # Reproducible: the same fits (samples, models, replans) and the same plans as the nodes
    # in one process, whenever each robot's reports reached the base station.
    scn = scenario_from_dict(d)
    base, bus = _run_nodes(scn, "dpa-fmm", "refit", refit=RefitConfig(every_seconds=4.0))

    def bare(o):
        return {k: v for k, v in o.items() if k not in ("mission", "term")}  # (the process's, not the node's)

    assert [bare(o) for o in objs] == [bare(r) for r in base.refits]
    plans = [bare(m.decoded()) for m in lg.messages if "/base/plan/" in m.topic]
    assert plans == [bare(decode(k, b)) for k, b in bus.sent if "/base/plan/" in k]
    # The offline tools show the refits: the timeline, the final model, the figure.
    rp = subprocess.run([PY, "-m", "fleet", "replay", str(log)], capture_output=True, text=True, timeout=300)
    assert rp.returncode == 0, rp.stderr
    lines = rp.stdout.splitlines()
    fit_lines = [k for k, line in enumerate(lines) if line.split("  ")[-1].startswith("refit ")]
    assert len(fit_lines) == len(objs)
    first = next(o for o in objs if o["replan"])
    k = next(k for k in fit_lines if f"refit {first['seq']}:" in lines[k])
    assert "replans:" in lines[k] and "replan: refit" in lines[k + 1]  # the replan it triggered follows it
    out = tmp_path / "m.json"
    mp = subprocess.run([PY, "-m", "fleet", "metrics", str(log), "--json", str(out)], capture_output=True, text=True, timeout=300)
    assert mp.returncode == 0, mp.stderr
    assert "refits" in mp.stdout and "world" in mp.stdout and "prior" in mp.stdout
    doc = json.loads(out.read_text())["logs"][0]
    assert doc["refit"]["fits"] == len(objs) and doc["refit"]["final"] == objs[-1]["params"]
    if not any(e["type"] == "robot_lost" for e in events):  # (a robot lost under load: the log's poses after it are not read back)
        assert doc["metrics"]["goal_link"] == float(lg.metadata["fleet.result"]["goal_link"])  # judged under the world, as recorded
    import matplotlib  # noqa: F401  (a test extra: never skipped)

    png = tmp_path / "f.png"
    fp = subprocess.run([PY, "-m", "fleet", "figure", str(log), "-o", str(png)], capture_output=True, text=True, timeout=300)
    assert fp.returncode == 0 and png.stat().st_size > 0, fp.stderr


def test_bad_refit_options_are_one_line_errors(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(scenario_to_dict(random_office(3, 1))))
    for args, needle in ((["--refit-every", "5"], "--refit-every: needs --refit"), (["--refit", "--refit-every", "0"], "--refit: refit every_reports"),
                         (["--refit-margin", "1"], "--refit-margin: needs --refit"), (["--refit", "--refit-margin", "-1"], "--refit: refit margin")):
        p = subprocess.run([PY, "-m", "fleet", "mission", str(path), *args], capture_output=True, text=True, timeout=120)
        assert p.returncode == 2, p.stderr
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], p.stderr
