"""The ``fleet`` command line, in-process: scenario generation, planning to JSON, clear
one-line errors on bad input, the experiment sweep, and help."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import yaml

from fleet.experiment import BOUND, ROW_FIELDS
from fleet.generate import random_office
from fleet.names import FEW_ROBOTS
from fleet.planning import ALGORITHMS
from fleet.scenario import scenario_to_dict
from fleet_tools.cli import main

SIGNAL_NAMES = {"tx_power_dbm", "l0_db", "n_los", "n_nlos", "wall_db", "glass_db", "sigma2_los", "sigma2_nlos", "gamma_dbm"}
METRIC_NAMES = ("d_max", "d_tot", "T", "C_mean", "C_min", "O_mean", "R", "goal_link")


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """`scenario new` twice, then `plan --algorithm all --json`."""
    d = tmp_path_factory.mktemp("plan")
    f1, f2 = d / "f.yaml", d / "g.yaml"
    rc1 = main(["scenario", "new", "--goals", "6", "--seed", "3", "-o", str(f1)])
    rc2 = main(["scenario", "new", "--goals", "6", "--seed", "3", "-o", str(f2)])
    out = d / "out.json"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["plan", str(f1), "--algorithm", "all", "--json", str(out)])
    return dict(dir=d, f1=f1, f2=f2, rc_new=(rc1, rc2), rc=rc, stdout=buf.getvalue(), out=out)


def test_scenario_new_is_deterministic(planned):
    assert planned["rc_new"] == (0, 0)
    a, b = planned["f1"].read_bytes(), planned["f2"].read_bytes()
    assert a == b
    d = yaml.safe_load(a)
    assert d["version"] == 1 and len(d["goals"]) == 6


def test_scenario_new_other_seed_differs(tmp_path):
    assert main(["scenario", "new", "--goals", "6", "--seed", "4", "-o", str(tmp_path / "h.yaml")]) == 0
    assert main(["scenario", "new", "--goals", "6", "--seed", "3", "-o", str(tmp_path / "i.yaml")]) == 0
    assert (tmp_path / "h.yaml").read_bytes() != (tmp_path / "i.yaml").read_bytes()


def test_plan_all_prints_the_table(planned):
    assert planned["rc"] == 0
    lines = planned["stdout"].splitlines()
    header = next(line for line in lines if line.startswith("algorithm"))
    for col in METRIC_NAMES:
        assert col in header.split()
    for alg in ALGORITHMS:
        assert any(line.split()[:1] == [alg] for line in lines), alg


def _check_result(r, name):
    for k in ("version", "scenario", "algorithm", "seed", "signal", "metrics", "robots"):
        assert k in r, k
    assert r["version"] == 1
    assert r["scenario"] == name
    assert r["seed"] == 0
    assert set(r["signal"]) == SIGNAL_NAMES
    assert all(isinstance(v, float) and math.isfinite(v) for v in r["signal"].values())
    assert set(METRIC_NAMES) <= set(r["metrics"])
    assert r["robots"]
    for k, rob in enumerate(r["robots"]):
        assert {"id", "trajectory", "visits", "relay_at"} <= set(rob)
        assert rob["id"] == f"r{k}"
        tr = np.asarray(rob["trajectory"], float)
        assert tr.ndim == 2 and tr.shape[1] == 3 and tr[0, 0] == 0.0
        assert (np.diff(tr[:, 0]) >= 0).all()
        assert (np.hypot(*np.diff(tr[:, 1:], axis=0).T) <= 0.5 + 2e-4).all()
        for v in rob["visits"]:
            assert set(v) >= {"goal", "time"}
        assert rob["relay_at"] is None or len(rob["relay_at"]) == 2
    visited = sorted(v["goal"] for rob in r["robots"] for v in rob["visits"])
    assert set(visited) == set(range(6))


def test_plan_all_json_document(planned):
    doc = json.loads(planned["out"].read_text())
    assert doc["version"] == 1
    assert set(doc) == {"version", "results"}
    assert [r["algorithm"] for r in doc["results"]] == list(ALGORITHMS)
    name = yaml.safe_load(planned["f1"].read_text())["name"]
    for r in doc["results"]:
        _check_result(r, name)
    # DP-FMM / DPA-FMM reach every goal connected in this scenario
    by = {r["algorithm"]: r for r in doc["results"]}
    assert by["dp-fmm"]["metrics"]["goal_link"] == 1.0
    assert by["dpa-fmm"]["metrics"]["goal_link"] == 1.0


def test_plan_one_algorithm_writes_one_object(planned, tmp_path, capsys):
    one = tmp_path / "one.json"
    assert main(["plan", str(planned["f1"]), "-a", "dpa-fmm", "--json", str(one)]) == 0
    out = capsys.readouterr().out
    assert "dpa-fmm" in out
    doc = json.loads(one.read_text())
    assert "results" not in doc
    assert doc["algorithm"] == "dpa-fmm"
    _check_result(doc, yaml.safe_load(planned["f1"].read_text())["name"])
    # same result as inside the 'all' document
    alld = json.loads(planned["out"].read_text())
    assert [r for r in alld["results"] if r["algorithm"] == "dpa-fmm"][0] == doc


def test_plan_all_with_fewer_robots_writes_the_results_document(tmp_path, capsys):
    """--algorithm all with fewer robots than goals: only the planners that can plan it
    (DPA-FMM, chain-vrp) do, and the file is still {"version": 1, "results": [...]}
    (docs/contracts.md; with one planner left it was the bare object)."""
    d = scenario_to_dict(random_office(4, 0, width=30.0, height=20.0, resolution=0.5))
    d["robots"] = [d["base_station"]] * 3
    scn, out = tmp_path / "few.yaml", tmp_path / "few.json"
    scn.write_text(yaml.safe_dump(d))
    assert main(["plan", str(scn), "-a", "all", "--json", str(out)]) == 0
    assert "fmm needs one robot per goal" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert set(doc) == {"version", "results"} and doc["version"] == 1
    assert [r["algorithm"] for r in doc["results"]] == [a for a in ALGORITHMS if a in FEW_ROBOTS]
    for r in doc["results"]:
        assert r["scenario"] == d["name"] and len(r["robots"]) == 3
        assert sorted(v["goal"] for rob in r["robots"] for v in rob["visits"]) == [0, 1, 2, 3]


# ------------------------------------------------------------------ bad input

BOX = [[[14.0, 14.0], [18.0, 14.0]], [[18.0, 14.0], [18.0, 18.0]], [[18.0, 18.0], [14.0, 18.0]], [[14.0, 18.0], [14.0, 14.0]]]


def good():
    return {
        "version": 1,
        "name": "small",
        "map": {"width": 20.0, "height": 20.0, "resolution": 0.5, "walls": [[[10.0, 0.0], [10.0, 8.0]]] + BOX},
        "base_station": [2.0, 2.0],
        "goals": [[5.0, 15.0], [15.0, 5.0]],
    }


def _set(d, path, value):
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    cur[path[-1]] = value
    return d


BAD = {
    "unknown-top-key": (lambda d: _set(d, ["colour"], "red"), ["colour"]),
    "unknown-map-key": (lambda d: _set(d, ["map", "depth"], 3.0), ["map.depth"]),
    "goal-in-wall": (lambda d: _set(d, ["goals", 0], [10.0, 4.0]), ["goal 0", "wall"]),
    "goal-outside": (lambda d: _set(d, ["goals", 1], [25.0, 5.0]), ["goal 1", "outside"]),
    "robot-in-wall": (lambda d: _set(d, ["robots"], [[10.0, 4.0], [2.0, 3.0]]), ["robot 0", "wall"]),
    "enclosed-goal": (lambda d: _set(d, ["goals", 1], [16.0, 16.0]), ["goal 1", "enclosed"]),
    "zero-goals": (lambda d: _set(d, ["goals"], []), ["goals"]),
    "resolution-nan": (lambda d: _set(d, ["map", "resolution"], float("nan")), ["map.resolution"]),
    "resolution-negative": (lambda d: _set(d, ["map", "resolution"], -0.5), ["map.resolution"]),
    "missing-image": (lambda d: _set(d, ["map"], {"image": "no_such_floor.yaml"}), ["no_such_floor.yaml"]),
    "version-2": (lambda d: _set(d, ["version"], 2), ["version"]),
    "bad-signal-key": (lambda d: _set(d, ["signal"], {"gama_dbm": -60}), ["signal.gama_dbm"]),
}


def _run_bad(capsys, scenario_path, out):
    rc = main(["plan", str(scenario_path), "-a", "fmm", "--json", str(out)])
    cap = capsys.readouterr()
    return rc, cap.err


def _assert_one_error_line(err, names):
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("fleet: error:"), err
    for n in names:
        assert n in lines[0], (n, lines[0])


def test_good_scenario_plans(tmp_path, capsys):
    p = tmp_path / "good.yaml"
    p.write_text(yaml.safe_dump(good()))
    out = tmp_path / "out.json"
    rc = main(["plan", str(p), "-a", "fmm", "--json", str(out)])
    assert rc == 0
    assert json.loads(out.read_text())["algorithm"] == "fmm"
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenario(tmp_path, capsys, case):
    mutate, names = BAD[case]
    p = tmp_path / "bad.yaml"
    text = yaml.safe_dump(mutate(good()))
    if case == "resolution-nan":
        assert ".nan" in text
    p.write_text(text)
    out = tmp_path / "out.json"
    rc, err = _run_bad(capsys, p, out)
    assert rc == 2
    _assert_one_error_line(err, names)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [p]  # no stray temporary file either


def test_missing_scenario_file(tmp_path, capsys):
    out = tmp_path / "out.json"
    rc, err = _run_bad(capsys, tmp_path / "nope.yaml", out)
    assert rc == 2
    _assert_one_error_line(err, ["nope.yaml"])
    assert not out.exists()


def test_directory_as_scenario(tmp_path, capsys):
    d = tmp_path / "adir"
    d.mkdir()
    out = tmp_path / "out.json"
    rc, err = _run_bad(capsys, d, out)
    assert rc == 2
    _assert_one_error_line(err, ["adir", "directory"])
    assert not out.exists()


def test_empty_file(tmp_path, capsys):
    p = tmp_path / "empty.yaml"
    p.write_text("")
    out = tmp_path / "out.json"
    rc, err = _run_bad(capsys, p, out)
    assert rc == 2
    _assert_one_error_line(err, ["empty.yaml", "empty"])
    assert not out.exists()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_bytes_file(tmp_path, capsys, seed):
    p = tmp_path / "noise.yaml"
    p.write_bytes(np.random.default_rng(seed).integers(0, 256, 2000, dtype=np.uint8).tobytes())
    out = tmp_path / "out.json"
    rc, err = _run_bad(capsys, p, out)
    assert rc == 2
    _assert_one_error_line(err, ["noise.yaml"])
    assert not out.exists()


@pytest.mark.parametrize("text", ["[1, 2, 3]\n", "just a string\n", "version: 1\nmap: {width: [\n"])
def test_yaml_that_is_not_a_scenario(tmp_path, capsys, text):
    p = tmp_path / "odd.yaml"
    p.write_text(text)
    out = tmp_path / "out.json"
    rc, err = _run_bad(capsys, p, out)
    assert rc == 2
    _assert_one_error_line(err, ["odd.yaml"])
    assert not out.exists()


# ------------------------------------------------------------------ experiment


def test_experiment_sweep(tmp_path, capsys):
    c, j = tmp_path / "r.csv", tmp_path / "r.json"
    rc = main(["experiment", "--goals", "4", "--runs", "2", "--seed", "0", "--jobs", "1", "--quiet", "--csv", str(c), "--json", str(j)])
    assert rc == 0
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if line.startswith("algorithm"))
    for col in ("d_max", "d_tot", "C_mean", "goal_link"):
        assert col in header.split()
    for alg in ALGORITHMS:
        assert any(line.split()[:1] == [alg] for line in out.splitlines())
    with c.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    # every planner and the lower bound (fleet.experiment.BOUND), per run
    assert len(rows) == 2 * (len(ALGORITHMS) + 1)
    assert tuple(rows[0].keys()) == tuple(ROW_FIELDS)
    assert sorted((r["run"], r["algorithm"]) for r in rows) == sorted((str(k), a) for k in range(2) for a in (*ALGORITHMS, BOUND))
    assert all(r["goals"] == "4" and r["error"] == "" and r["robots"] == "4" for r in rows)
    assert "lower bound (routing without the connectivity requirement)" in out
    doc = json.loads(j.read_text())
    assert doc["version"] == 1 and len(doc["rows"]) == 2 * (len(ALGORITHMS) + 1)
    for r_csv, r_json in zip(rows, doc["rows"]):
        assert r_csv["algorithm"] == r_json["algorithm"]
        assert float(r_csv["d_tot"]) == pytest.approx(r_json["d_tot"])
        if r_json["algorithm"] != BOUND:
            assert r_json["T_norm"] <= 1.0
        else:
            planners = [r for r in doc["rows"] if r["run"] == r_json["run"] and r["algorithm"] != BOUND]
            assert all(r_json[k] <= r[k] + 1e-9 for r in planners for k in ("d_tot", "d_max", "T"))
    # one scenario per run: the same seed for the four algorithms of a run
    seeds = {}
    for r in doc["rows"]:
        seeds.setdefault(r["run"], set()).add(r["seed"])
    assert all(len(s) == 1 for s in seeds.values()) and len(seeds) == 2


# ------------------------------------------------------------------ help


@pytest.mark.parametrize(
    "argv",
    [["--help"], ["scenario", "--help"], ["scenario", "new", "--help"], ["plan", "--help"], ["experiment", "--help"], ["demo", "--help"]],
)
def test_help_exits_zero(argv, capsys):
    with pytest.raises(SystemExit) as ei:
        main(argv)
    assert ei.value.code == 0
    out = capsys.readouterr().out
    assert "usage:" in out


def test_usage_error_exits_two(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["plan"])
    assert ei.value.code == 2
