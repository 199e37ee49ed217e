"""Paths of the mission processes that no other test takes, run as real processes:

- the stop-signal context both processes use (a real signal, the previous handlers back);
- a robot agent started without ``--mission`` finds the only base station on its link,
  and with two missions on the network asks for one;
- a base station whose robots never come gives up after its start-up timeout, naming
  them; a robot agent whose base station never comes gives up after its join timeout;
- the recorder failing mid-mission (the log hits the file size limit, as on a full disk);
- ``--pace`` > 0: the clock runs at the pace asked, with the same metrics;
- ``fleet experiment --jobs 2`` gives the rows of ``--jobs 1``;
- ``fleet fit --mission``: one mission of a log that holds two.

Every subprocess is bounded by timeouts and killed in a ``finally``.
"""

from __future__ import annotations

import csv
import os
import resource
import signal
import subprocess
import sys
import time
import uuid

import pytest
import yaml

from fleet.generate import random_office
from fleet.interrupt import StopSignals
from fleet.messages import decode, encode, key_for
from fleet.mission import run_mission
from fleet.planning import ALGORITHMS
from fleet.recording import Recorder, read_log
from fleet.scenario import load_scenario, scenario_to_dict
from fleet.transport import Bus, TransportConfig, free_port
from fleet_basestation.launch import LaunchConfig, spawn_base, spawn_robot
from fleet_tools.cli import main
from harness.procs import processes_named, reap, wait_listening, wait_scenario

# One worker for the whole module under pytest-xdist: its module/session fixture runs once.
pytestmark = pytest.mark.xdist_group("test_processes")


def _handler_a(signum, frame):  # installed, never called
    raise AssertionError("the stop context's handler should be the one in force")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_stop_signals_set_the_flag_and_put_the_previous_handlers_back(signum):
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        signal.signal(signal.SIGTERM, _handler_a)
        with StopSignals() as stop:
            assert not stop.stopped and stop.signum is None
            os.kill(os.getpid(), signum)  # its handler runs in this thread before the next line
            assert stop.stopped and stop.signum == signum
            os.kill(os.getpid(), signal.SIGINT if signum == signal.SIGTERM else signal.SIGTERM)
            assert stop.signum == signum  # the first one is kept
        assert signal.getsignal(signal.SIGTERM) is _handler_a
        assert signal.getsignal(signal.SIGINT) is before[signal.SIGINT]
        # Restored on the way out of an exception too.
        with pytest.raises(RuntimeError), StopSignals():
            assert signal.getsignal(signal.SIGTERM) is not _handler_a
            raise RuntimeError("boom")
        assert signal.getsignal(signal.SIGTERM) is _handler_a
    finally:
        for s, h in before.items():
            signal.signal(s, h)


# ------------------------------------------------------------------ helpers

PY = sys.executable
METRICS = ("d_max", "d_tot", "T", "C_mean", "C_min", "O_mean", "R", "goal_link")


def _unique(tag: str) -> str:
    return f"tp-{tag}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


@pytest.fixture(scope="module")
def office(tmp_path_factory):
    """(yaml path, scenario, offline dpa-fmm result): the tree office of the runtime's
    fault tests (3 goals, 3 robots, a 64.5 s mission, about a second of wall time)."""
    path = tmp_path_factory.mktemp("scn") / "office.yaml"
    path.write_text(yaml.safe_dump(scenario_to_dict(random_office(3, 4, layout="tree"))))
    scn = load_scenario(path)
    return path, scn, run_mission(scn, "dpa-fmm")


def _events(lg) -> list[dict]:
    return [decode(m.topic, m.data) for m in sorted(lg.messages, key=lambda m: m.log_time_ns) if m.topic.endswith("/base/event")]


def _python(code: str, **kw) -> subprocess.Popen:
    """A process running ``code`` (for the settings the command line does not expose)."""
    return subprocess.Popen([PY, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _robot(robot: str, port: int, *extra, stderr=None) -> subprocess.Popen:
    """`fleet robot` as `fleet mission` starts it, but without --mission unless in ``extra``."""
    return subprocess.Popen([PY, "-m", "fleet_robot_agent", "--id", robot, "--mode", "client", "--connect", f"tcp/127.0.0.1:{port}", *extra],
                            stdout=subprocess.DEVNULL, stderr=stderr)


# ------------------------------------------------------------------ joining


def test_robots_without_mission_find_the_only_base_station(tmp_path, office):
    """No --mission: each robot asks the network for base-station tokens, finds the one
    mission there and runs it to the end (as `fleet plan` plans it)."""
    scn_path, scn, off = office
    port, mission, log = free_port(), _unique("find"), tmp_path / "m.mcap"
    procs = [spawn_base(LaunchConfig(str(scn_path), timeout=60.0), port, mission, str(log), extra=("--quiet",))]
    try:
        wait_listening(port, procs[0], timeout=60)
        errs = [open(tmp_path / f"r{i}.err", "w+") for i in range(len(scn.robots))]
        procs += [_robot(f"r{i}", port, stderr=errs[i]) for i in range(len(scn.robots))]
        code = procs[0].wait(timeout=60)
        robots = [p.wait(timeout=20) for p in procs[1:]]
    finally:
        reap(procs)
    assert code == 0
    assert robots == [0] * len(scn.robots), [(tmp_path / f"r{i}.err").read_text() for i in range(len(scn.robots))]
    lg = read_log(log)
    assert lg.complete, lg.error
    assert {f"fleet/{mission}/robot/r{i}/pose" for i in range(len(scn.robots))} <= set(lg.topics)
    res = lg.metadata["fleet.result"]
    assert {k: res[k] for k in METRICS} == {k: str(v) for k, v in off.metrics.as_dict().items()}
    assert not processes_named(mission)


def test_a_robot_without_mission_on_a_network_of_two_missions_asks_for_one(tmp_path, office):
    """Two base stations, clients of one router (the field set-up with zenohd): a robot
    without --mission sees both, joins neither and says to pass --mission."""
    scn_path, _, _ = office
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    missions = [_unique("two"), _unique("two")]
    procs = [subprocess.Popen([PY, "-m", "fleet", "router", "--listen", ep], stdout=subprocess.DEVNULL)]
    try:
        wait_listening(port, procs[0], timeout=60)
        procs += [subprocess.Popen([PY, "-m", "fleet_basestation", str(scn_path), "--mission", m, "--log", str(tmp_path / f"{m}.mcap"), "--mode", "client",
                                    "--connect", ep, "--quiet"], stdout=subprocess.DEVNULL) for m in missions]
        with Bus(TransportConfig(mode="client", connect=(ep,))) as bus:
            for m in missions:
                wait_scenario(bus, m, timeout=60, alive=procs)
        r = subprocess.run([PY, "-m", "fleet_robot_agent", "--id", "r0", "--mode", "client", "--connect", ep], capture_output=True, text=True, timeout=60)
        bases_running = all(p.poll() is None for p in procs[1:])
    finally:
        reap(procs)
    assert r.returncode == 1, r.stderr
    assert f"robot: several missions on this network ({sorted(missions)}): pass --mission" in r.stderr, r.stderr
    assert bases_running  # both still up while it looked (the answer was not one of them gone)


def test_a_robot_that_finds_no_base_station_gives_up_after_its_join_timeout():
    """Exit status 3 after the join timeout: nothing on the network (no --mission), or a
    named mission whose base station never answers."""
    for mission, says in ((None, "r0: no base station found within 2 s"), (_unique("none"), "r0: no scenario from mission ")):
        p = _python("import sys; from fleet_robot_agent.run import RobotConfig, run; "
                    f"sys.exit(run(RobotConfig('r0', mission={mission!r}, join_timeout=2.0)))")
        t0 = time.monotonic()
        try:
            out, err = p.communicate(timeout=30)
        finally:
            reap([p])
        took = time.monotonic() - t0
        assert p.returncode == 3, err
        assert says in err, err
        assert 2.0 <= took < 15, took


def test_a_standby_that_sees_no_primary_stops_after_its_start_up_timeout(tmp_path, office):
    """A standby started when no primary is there (its mission ended, or another network)
    says so and exits 1 after the start-up timeout, rather than waiting out the mission's
    wall-time limit; its log is whole."""
    scn_path, _, _ = office
    port, mission, log = free_port(), _unique("nop"), tmp_path / "nop.mcap"
    sb = _python("import sys; from fleet_basestation.run import BaseConfig, run; from fleet.transport import TransportConfig; "
                 f"sys.exit(run(BaseConfig({str(scn_path)!r}, mission={mission!r}, log={str(log)!r}, progress=False, standby=True, startup_timeout=3.0, "
                 f"transport=TransportConfig(mode='router', listen=('tcp/127.0.0.1:{port}',)))))")
    try:
        out, err = sb.communicate(timeout=90)
    finally:
        reap([sb])
    assert sb.returncode == 1, err
    assert "no primary base station of this mission was seen within 3 s" in err, err
    assert read_log(log).complete


def test_a_base_station_whose_robots_never_come_aborts_after_its_start_up_timeout(tmp_path, office):
    """r0 joins, r1 and r2 never do: after the start-up timeout the base station exits
    with status 1, names the robots missing (only those), and closes a log that says so."""
    scn_path, scn, _ = office
    port, mission, log = free_port(), _unique("late"), tmp_path / "late.mcap"
    base = _python("import sys; from fleet_basestation.run import BaseConfig, run; from fleet.transport import TransportConfig; "
                   f"sys.exit(run(BaseConfig({str(scn_path)!r}, mission={mission!r}, log={str(log)!r}, progress=False, startup_timeout=4.0, "
                   f"transport=TransportConfig(mode='router', listen=('tcp/127.0.0.1:{port}',)))))")
    procs = [base]
    try:
        wait_listening(port, base, timeout=60)
        t0 = time.monotonic()
        procs.append(spawn_robot("r0", port, mission))
        out, err = base.communicate(timeout=40)
        took = time.monotonic() - t0
        r0_running = procs[1].poll() is None  # it holds position until --base-timeout (30 s)
    finally:
        reap(procs)
    assert base.returncode == 1, err
    assert "base station: mission aborted: robots ['r1', 'r2'] did not join within 4 s" in err, err
    assert took < 20, took
    assert r0_running
    assert f"log: {log}" in out
    lg = read_log(log)
    assert lg.complete, lg.error
    ev = _events(lg)
    assert [e["type"] for e in ev] == ["mission_aborted"], ev
    assert ev[-1]["detail"] == "robots ['r1', 'r2'] did not join within 4 s" and ev[-1]["goals"] == list(range(len(scn.goals)))
    assert not processes_named(mission)


# ------------------------------------------------------------------ the recorder fails


LOG_LIMIT = 40_000  # [bytes] the file size limit: the whole mission's log is about 92 kB


def _limit_file_size():
    resource.setrlimit(resource.RLIMIT_FSIZE, (LOG_LIMIT, LOG_LIMIT))


def test_a_recorder_that_fails_mid_mission_stops_it_with_a_clear_error_and_a_readable_log(tmp_path, office):
    """The log hits the file size limit (what a full disk does to a write, without root:
    RLIMIT_FSIZE, writes past it fail with EFBIG) about 25 s into the mission. The base
    station stops the mission (status 1, as an aborted one), says why in one line with
    how to read what was written, no traceback; the log holds the mission up to then
    and `fleet recover` makes it whole. (Before: a traceback from closing the file and
    no word of the log.)"""
    scn_path, scn, _ = office
    mission, log = _unique("full"), tmp_path / "full.mcap"
    # --pace 8: the mission lasts about 8 s, so the limit is hit while it runs.
    p = subprocess.Popen([PY, "-m", "fleet", "mission", str(scn_path), "--mission", mission, "--log", str(log), "--timeout", "60", "--pace", "8"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_limit_file_size)
    try:
        out, err = p.communicate(timeout=60)
    finally:
        reap([p])
    assert p.returncode == 1, err
    assert "Traceback" not in err, err
    assert f"base station: mission aborted: recording to {log} failed ([Errno 27] File too large); what it holds up to then is readable (fleet recover {log} -o FIXED.mcap)" in err, err
    assert f"log: {log}" in out
    assert log.stat().st_size == LOG_LIMIT
    lg = read_log(log)
    assert not lg.complete and lg.error.startswith("truncated after 40000 bytes"), lg.error
    topics = set(lg.topics)
    assert {f"fleet/{mission}/base/clock", f"fleet/{mission}/base/plan/r0", f"fleet/{mission}/robot/r0/pose"} <= topics
    ticks = [decode(m.topic, m.data)["sim_time"] for m in lg.messages if m.topic.endswith("/base/clock")]
    assert 5.0 < max(ticks) < 60.0, max(ticks)  # well into the mission, not to its end
    for m in lg.messages:
        if m.topic.startswith("fleet/"):
            decode(m.topic, m.data)  # every whole message decodes
    assert "mission_done" not in {e["type"] for e in _events(lg)}
    fixed = tmp_path / "fixed.mcap"
    assert main(["recover", str(log), "-o", str(fixed)]) == 0
    rec = read_log(fixed)
    assert rec.complete and len(rec.messages) == len(lg.messages)
    assert not processes_named(mission)


# ------------------------------------------------------------------ --pace


PACE = 16.0  # simulated s per wall s: the 64.5 s mission takes about 4 s


@pytest.fixture(scope="module")
def paced(tmp_path_factory, office):
    """`fleet mission --pace 16` on the office: (returncode, stdout, stderr, log, mission)."""
    scn_path, _, _ = office
    mission, log = _unique("pace"), tmp_path_factory.mktemp("pace") / "paced.mcap"
    p = subprocess.Popen([PY, "-m", "fleet", "mission", str(scn_path), "--mission", mission, "--log", str(log), "--timeout", "60", "--pace", str(PACE)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = p.communicate(timeout=90)
    finally:
        reap([p])
    return p.returncode, out, err, log, mission


def test_pace_runs_the_clock_at_the_pace_asked_with_the_same_metrics(paced, office):
    _, scn, off = office
    code, out, err, log, mission = paced
    assert code == 0, err
    lg = read_log(log)
    assert lg.complete, lg.error
    res = lg.metadata["fleet.result"]
    assert {k: res[k] for k in METRICS} == {k: str(v) for k, v in off.metrics.as_dict().items()}
    clock = sorted((m.log_time_ns, decode(m.topic, m.data)["sim_time"]) for m in lg.messages if m.topic == f"fleet/{mission}/base/clock")
    dt = clock[1][1] - clock[0][1]
    gaps = [(b[0] - a[0]) / 1e9 for a, b in zip(clock, clock[1:])]
    # No tick sooner than dt / pace after the one before (a little slack: the log's
    # times are wall-clock times, the pacing is on the monotonic clock).
    assert min(gaps) >= 0.9 * dt / PACE, (min(gaps), dt / PACE)
    span = (clock[-1][0] - clock[0][0]) / 1e9
    want = (clock[-1][1] - clock[0][1]) / PACE
    assert want * 0.98 <= span < want * 1.5 + 1.0, (span, want)  # (before: 2.5 x as long, the pace was about 6)
    assert float(res["wall_s"]) >= want * 0.98


# ------------------------------------------------------------------ fleet fit --mission


def _two_missions(src, dst, names) -> None:
    """A log holding the RSS, plans and scenario of ``src``'s mission twice, under each of
    ``names`` (as a recorder listening to two missions would have them)."""
    lg = read_log(src)
    with Recorder(dst) as rec:
        for name in names:
            for m in lg.messages:
                if m.schema_name not in ("fleet.Scenario", "fleet.RssReport", "fleet.Plan"):
                    continue
                obj = decode(m.topic, m.data)
                obj["mission"] = name
                parts = m.topic.split("/")  # fleet/<mission>/base/scenario, .../base/plan/<r>, .../robot/<r>/rss
                kind = {"fleet.Scenario": "scenario", "fleet.RssReport": "rss", "fleet.Plan": "plan"}[m.schema_name]
                robot = None if kind == "scenario" else (parts[4] if kind == "plan" else parts[3])
                rec.write(key_for(name, kind, robot), m.schema_name, encode(m.schema_name, obj), m.log_time_ns)


def test_fit_mission_picks_one_mission_of_a_log_that_holds_several(paced, tmp_path, capsys):
    code, _, _, log, mission = paced
    assert code == 0
    assert main(["fit", str(log), "-o", str(tmp_path / "one.yaml")]) == 0
    one_out = capsys.readouterr().out
    assert f"mission {mission}" in one_out
    assert main(["fit", str(log), "--mission", mission, "-o", str(tmp_path / "named.yaml")]) == 0
    assert capsys.readouterr().out.replace("named.yaml", "one.yaml") == one_out
    both = tmp_path / "both.mcap"
    _two_missions(log, both, ("alpha", "beta"))
    assert main(["fit", str(both)]) == 2
    assert "the log holds RSS of several missions (alpha, beta); pick one with --mission" in capsys.readouterr().err
    fitted = {}
    for name in ("alpha", "beta"):
        assert main(["fit", str(both), "--mission", name, "-o", str(tmp_path / f"{name}.yaml")]) == 0
        out = capsys.readouterr().out
        assert f"mission {name}" in out and ("alpha" if name == "beta" else "beta") not in out
        fitted[name] = yaml.safe_load((tmp_path / f"{name}.yaml").read_text())
    # Each is the one mission's data: the fit of the single-mission log.
    assert fitted["alpha"] == fitted["beta"] == yaml.safe_load((tmp_path / "one.yaml").read_text())
    assert main(["fit", str(both), "--mission", "gamma"]) == 2
    assert "no mission 'gamma' in the log (missions: alpha, beta)" in capsys.readouterr().err


# ------------------------------------------------------------------ fleet experiment --jobs


def _experiment(tmp_path, jobs: int):
    path = tmp_path / f"jobs{jobs}.csv"
    r = subprocess.run([PY, "-m", "fleet", "experiment", "--goals", "4", "--runs", "2", "--seed", "0", "--jobs", str(jobs), "--csv", str(path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    with path.open(newline="") as f:
        return r.stdout.replace(str(path), "CSV"), r.stderr, list(csv.DictReader(f))


def test_experiment_on_two_local_processes_gives_the_rows_of_one(tmp_path):
    out1, err1, rows1 = _experiment(tmp_path, 1)
    out2, err2, rows2 = _experiment(tmp_path, 2)
    assert "scenarios on 1 local process" in err1 and "scenarios on 2 local processes" in err2, (err1, err2)
    assert len(rows1) == 2 * (len(ALGORITHMS) + 1) and all(r["error"] == "" for r in rows1)
    assert rows2 == rows1  # every metric of every run, in the same order
    assert out2 == out1
