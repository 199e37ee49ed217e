"""Bad input to every command-line tool: a missing file, a directory, an empty file, a
file of random bytes, and conflicting or invalid flags. Each must exit 2 with one line on
stderr ('fleet: error: ...'; argparse usage errors print the usage first and end with the
'fleet ...: error: ...' line) and write no output file.

No process is ever started here: `mission`, `basestation` and `robot` only get input that
must be refused before the launch, and an autouse fixture replaces the launchers with
stubs that fail the test if they are reached.
"""

from __future__ import annotations

import random

import pytest
import yaml

import fleet_basestation.launch
import fleet_basestation.run
import fleet_robot_agent.run
from fleet.generate import random_office
from fleet.scenario import scenario_to_dict
from fleet_tools.cli import main

RANDOM_BYTES = random.Random(20261213).randbytes(4096)
RANDOM_TEXT = "".join(random.Random(7).choice("{}[]:,-#&*!|>'\"%@` \n\tab01") for _ in range(2000))


class _Started(Exception):
    pass


@pytest.fixture(autouse=True)
def no_processes(monkeypatch, tmp_path):
    """Run in tmp_path (default log folders land there) and refuse to start anything."""
    def refuse(*a, **k):
        raise _Started("a mission/base station/robot process would have started")

    # fleet mission's launcher checks everything before it spawns (check_launch): the
    # spawning is what is stubbed, so those checks are under test too.
    monkeypatch.setattr(fleet_basestation.launch, "spawn_base", refuse)
    monkeypatch.setattr(fleet_basestation.launch, "spawn_robot", refuse)
    # basestation.run.run loads the scenario first (that is where a bad file is refused),
    # then opens the log and the Zenoh session: those two are stubbed.
    monkeypatch.setattr(fleet_basestation.run, "Recorder", refuse)
    monkeypatch.setattr(fleet_basestation.run, "Bus", refuse)
    monkeypatch.setattr(fleet_robot_agent.run, "run", refuse)
    monkeypatch.chdir(tmp_path)


@pytest.fixture(scope="module")
def valid_scenario_text():
    scn = random_office(2, 0, width=20.0, height=20.0, resolution=0.5)
    return yaml.safe_dump(scenario_to_dict(scn), sort_keys=False)


def _files(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def _run(argv, capsys):
    """(exit code, stdout, stderr, from argparse?)"""
    try:
        code = main(argv)
        via_argparse = False
    except SystemExit as e:
        code = e.code
        via_argparse = True
    out, err = capsys.readouterr()
    return code, out, err, via_argparse


def _assert_refused(argv, capsys, root, before=None):
    before = _files(root) if before is None else before
    code, out, err, via_argparse = _run(argv, capsys)
    lines = err.splitlines()
    assert code == 2, f"fleet {' '.join(argv)}: exit {code!r}, stderr {err!r}"
    if via_argparse:
        assert lines, f"fleet {' '.join(argv)}: no stderr"
        assert lines[-1].startswith("fleet") and "error" in lines[-1], lines
    else:
        assert len(lines) == 1, f"fleet {' '.join(argv)}: stderr is {len(lines)} lines: {err!r}"
        assert lines[0].startswith("fleet: error:"), lines[0]
        assert "Traceback" not in err
    after = _files(root)
    assert after == before, f"fleet {' '.join(argv)} wrote {sorted(set(after) - set(before))}"
    return err


# ------------------------------------------------------------ bad files everywhere

BAD_KINDS = ("missing", "directory", "empty", "random-bytes", "random-text", "yaml-list", "json-garbage")


def _make_bad(tmp_path, kind):
    p = tmp_path / f"in-{kind}.dat"
    if kind == "missing":
        return p
    if kind == "directory":
        p.mkdir()
    elif kind == "empty":
        p.write_bytes(b"")
    elif kind == "random-bytes":
        p.write_bytes(RANDOM_BYTES)
    elif kind == "random-text":
        p.write_text(RANDOM_TEXT)
    elif kind == "yaml-list":
        p.write_text("- 1\n- [2, 3]\n- {a: b}\n")
    elif kind == "json-garbage":
        p.write_text('{"version": 1, "results": [1, 2, {"x": null}]}\n')
    return p


# {IN} is the bad file, {OUT} an output path in tmp_path.
FILE_COMMANDS = {
    "plan": ["plan", "{IN}", "-a", "fmm", "--json", "{OUT}.json"],
    "plan-all": ["plan", "{IN}", "--json", "{OUT}.json"],
    "metrics": ["metrics", "{IN}", "--json", "{OUT}.json", "--csv", "{OUT}.csv"],
    "replay": ["replay", "{IN}"],
    "replay-rerun": ["replay", "{IN}", "--rerun", "{OUT}.rrd"],
    "figure": ["figure", "{IN}", "-o", "{OUT}.png"],
    "recover": ["recover", "{IN}", "-o", "{OUT}.mcap"],
    "fit": ["fit", "{IN}", "-o", "{OUT}.yaml"],
    "mission": ["mission", "{IN}", "--log", "{OUT}.mcap"],
    "mission-default-log": ["mission", "{IN}"],
    "basestation": ["basestation", "{IN}", "--log", "{OUT}.mcap"],
    "basestation-default-log": ["basestation", "{IN}"],
}


@pytest.mark.parametrize("kind", BAD_KINDS)
@pytest.mark.parametrize("command", sorted(FILE_COMMANDS))
def test_bad_input_file(command, kind, tmp_path, capsys):
    bad = _make_bad(tmp_path, kind)
    out = tmp_path / "out"
    argv = [a.replace("{IN}", str(bad)).replace("{OUT}", str(out)) for a in FILE_COMMANDS[command]]
    _assert_refused(argv, capsys, tmp_path)


@pytest.mark.parametrize("kind", BAD_KINDS)
def test_plan_bad_signal_file(kind, tmp_path, capsys, valid_scenario_text):
    scn = tmp_path / "s.yaml"
    scn.write_text(valid_scenario_text)
    bad = _make_bad(tmp_path, kind)
    _assert_refused(["plan", str(scn), "-a", "fmm", "--signal", str(bad), "--json", str(tmp_path / "o.json")], capsys, tmp_path)


@pytest.mark.parametrize("kind", BAD_KINDS)
def test_figure_bad_scenario_for_a_plan_json(kind, tmp_path, capsys):
    bad = _make_bad(tmp_path, kind)
    plan = tmp_path / "plan.json"
    plan.write_text('{"version": 1, "results": []}\n')
    _assert_refused(["figure", str(plan), "--scenario", str(bad), "-o", str(tmp_path / "f.png")], capsys, tmp_path)


@pytest.mark.parametrize("kind", BAD_KINDS)
def test_fit_csv_with_bad_map(kind, tmp_path, capsys):
    bad = _make_bad(tmp_path, kind)
    data = tmp_path / "m.csv"
    data.write_text("tx_x,tx_y,rx_x,rx_y,rss_dbm\n1,1,2,2,-50\n")
    _assert_refused(["fit", str(data), "--map", str(bad), "-o", str(tmp_path / "fit.yaml")], capsys, tmp_path)


# ------------------------------------------------------------ bad flags


def _argv(template, tmp_path, scenario):
    return [a.replace("{T}", str(tmp_path)).replace("{S}", str(scenario)) for a in template]


BAD_FLAGS = {
    # argparse: exit 2 through SystemExit
    "plan-algorithm-nope": ["plan", "{S}", "--algorithm", "nope"],
    "plan-seed-not-int": ["plan", "{S}", "--seed", "x"],
    "mission-algorithm-all": ["mission", "{S}", "--algorithm", "all"],
    "scenario-new-goals-abc": ["scenario", "new", "--goals", "abc", "-o", "{T}/n.yaml"],
    "scenario-new-no-output": ["scenario", "new", "--goals", "3"],
    "metrics-group-by-bogus": ["metrics", "{S}", "--group-by", "robots"],
    "robot-no-id": ["robot"],
    "basestation-dt-text": ["basestation", "{S}", "--dt", "fast"],
    "no-command": [],
    "unknown-command": ["frobnicate"],
    # our own checks: exit 2 with one 'fleet: error:' line
    "experiment-runs-0": ["experiment", "--runs", "0", "--quiet"],
    "experiment-runs-neg": ["experiment", "--runs", "-1", "--quiet"],
    "experiment-goals-0": ["experiment", "--goals", "0", "--runs", "1", "--quiet"],
    "experiment-goals-neg": ["experiment", "--goals", "5", "-3", "--runs", "1", "--quiet"],
    "experiment-csv-missing-dir": ["experiment", "--goals", "3", "--runs", "1", "--quiet", "--csv", "{T}/nodir/r.csv"],
    "experiment-json-missing-dir": ["experiment", "--goals", "3", "--runs", "1", "--quiet", "--json", "{T}/nodir/r.json"],
    "experiment-jobs-neg": ["experiment", "--goals", "3", "--runs", "1", "--quiet", "--jobs", "-1"],
    "scenario-new-goals-0": ["scenario", "new", "--goals", "0", "-o", "{T}/n.yaml"],
    "scenario-new-goals-neg": ["scenario", "new", "--goals", "-3", "-o", "{T}/n.yaml"],
    "scenario-new-width-neg": ["scenario", "new", "--goals", "3", "--width", "-70", "-o", "{T}/n.yaml"],
    "scenario-new-width-small": ["scenario", "new", "--goals", "3", "--width", "5", "-o", "{T}/n.yaml"],
    "scenario-new-height-0": ["scenario", "new", "--goals", "3", "--height", "0", "-o", "{T}/n.yaml"],
    "scenario-new-width-inf": ["scenario", "new", "--goals", "3", "--width", "inf", "-o", "{T}/n.yaml"],
    "scenario-new-width-nan": ["scenario", "new", "--goals", "3", "--width", "nan", "-o", "{T}/n.yaml"],
    "scenario-new-resolution-0": ["scenario", "new", "--goals", "3", "--resolution", "0", "-o", "{T}/n.yaml"],
    "scenario-new-resolution-neg": ["scenario", "new", "--goals", "3", "--resolution", "-0.25", "-o", "{T}/n.yaml"],
    "scenario-new-resolution-nan": ["scenario", "new", "--goals", "3", "--resolution", "nan", "-o", "{T}/n.yaml"],
    "scenario-new-resolution-huge": ["scenario", "new", "--goals", "3", "--resolution", "30", "-o", "{T}/n.yaml"],
    "scenario-new-resolution-tiny": ["scenario", "new", "--goals", "3", "--resolution", "1e-6", "-o", "{T}/n.yaml"],
    "scenario-new-bad-name": ["scenario", "new", "--goals", "3", "--name", "a b/c", "-o", "{T}/n.yaml"],
    "scenario-new-output-dir": ["scenario", "new", "--goals", "3", "-o", "{T}/adir"],
    "scenario-new-output-missing-dir": ["scenario", "new", "--goals", "3", "-o", "{T}/nodir/n.yaml"],
    "plan-json-missing-dir": ["plan", "{S}", "-a", "fmm", "--json", "{T}/nodir/p.json"],
    "plan-json-is-dir": ["plan", "{S}", "-a", "fmm", "--json", "{T}/adir"],
    "mission-existing-log": ["mission", "{S}", "--log", "{T}/existing.mcap"],
    "mission-bad-name": ["mission", "{S}", "--mission", "bad/name"],
    "mission-name-base-space": ["mission", "{S}", "--mission", "a b"],
    "robot-id-x1": ["robot", "--id", "x1"],
    "robot-id-r012": ["robot", "--id", "r012"],
    "robot-id-base": ["robot", "--id", "base"],
    "robot-bad-mission": ["robot", "--id", "r0", "--mission", "a/b"],
    "basestation-dt-0": ["basestation", "{S}", "--dt", "0"],
    "basestation-dt-neg": ["basestation", "{S}", "--dt", "-0.5"],
    "basestation-dt-nan": ["basestation", "{S}", "--dt", "nan"],
    "basestation-dt-inf": ["basestation", "{S}", "--dt", "inf"],
    "basestation-bad-mission": ["basestation", "{S}", "--mission", "no spaces"],
    "basestation-pace-neg": ["basestation", "{S}", "--pace", "-1"],
    "basestation-pace-nan": ["basestation", "{S}", "--pace", "nan"],
    "basestation-stall-0": ["basestation", "{S}", "--stall-timeout", "0"],
    "mission-stall-inf": ["mission", "{S}", "--stall-timeout", "inf"],
    "mission-pace-text": ["mission", "{S}", "--pace", "fast"],
    "robot-base-timeout-0": ["robot", "--id", "r0", "--base-timeout", "0"],
    "robot-base-timeout-nan": ["robot", "--id", "r0", "--base-timeout", "nan"],
    "router-no-listen": ["router"],
    "router-lease-text": ["router", "--listen", "tcp/127.0.0.1:1", "--lease-ms", "x"],
    "fit-window-even": ["fit", "{T}/m.csv", "--map", "{S}", "--window", "4"],
    "fit-window-small": ["fit", "{T}/m.csv", "--map", "{S}", "--window", "1"],
    "fit-tx-power-nan": ["fit", "{T}/m.csv", "--map", "{S}", "--tx-power", "nan"],
    "fit-same-outputs": ["fit", "{T}/m.csv", "--map", "{S}", "-o", "{T}/x.png", "--png", "{T}/x.png"],
    "fit-output-is-input": ["fit", "{T}/m.csv", "--map", "{S}", "-o", "{S}"],
    "figure-bad-extension": ["figure", "{S}", "-o", "{T}/f.txt"],
    "figure-output-missing-dir": ["figure", "{S}", "-o", "{T}/nodir/f.png"],
    "recover-existing-output": ["recover", "{S}", "-o", "{T}/existing.mcap"],
    "recover-output-missing-dir": ["recover", "{S}", "-o", "{T}/nodir/f.mcap"],
    "replay-mission-without-zenoh": ["replay", "{S}", "--mission", "x"],
    "replay-rss-without-rerun": ["replay", "{S}", "--rss"],
    "replay-wait-neg": ["replay", "{S}", "--zenoh", "--wait", "-1"],
    "replay-speed-bogus": ["replay", "{S}", "--zenoh", "--speed", "warp"],
    "replay-rerun-missing-dir": ["replay", "{S}", "--rerun", "{T}/nodir/x.rrd"],
    "metrics-json-missing-dir": ["metrics", "{S}", "--json", "{T}/nodir/m.json"],
}


@pytest.mark.parametrize("case", sorted(BAD_FLAGS))
def test_bad_flags(case, tmp_path, capsys, valid_scenario_text):
    scn = tmp_path / "s.yaml"
    scn.write_text(valid_scenario_text)
    (tmp_path / "existing.mcap").write_bytes(b"keep me")
    (tmp_path / "adir").mkdir()
    (tmp_path / "m.csv").write_text("tx_x,tx_y,rx_x,rx_y,rss_dbm\n1,1,2,2,-50\n")
    before = _files(tmp_path)
    _assert_refused(_argv(BAD_FLAGS[case], tmp_path, scn), capsys, tmp_path, before)
    assert (tmp_path / "existing.mcap").read_bytes() == b"keep me"
    assert scn.read_text() == valid_scenario_text
