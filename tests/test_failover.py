"""A mission survives its base station (issue 20): a standby follows it and takes over.

- real processes over real Zenoh (harness/failover.py: a router process, primary and
  standby base stations, robot agents): the primary killed (SIGKILL) at the first tick,
  mid-mission and one tick before the last visit; killed by its own hook in the middle
  of the replan after a robot was lost (the replan's event and one plan out, the rest
  not); hung (SIGSTOP) until the standby took over, then resumed (SIGCONT): it steps
  down with exit status 6. Without another fault the mission is the same as without
  the fault (trajectories, visits, metrics), read from the standby's log alone;
- the reducer: a standby's replica fed a primary's recorded stream produces, at every
  tick, exactly what the primary published (0 divergences) and ends in its state;
- fencing: a base-station message of a lower term is dropped and counted, never obeyed;
  a forged term (not a positive integer) is refused at the boundary;
- exit codes: every one in --help and in the README.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.fencing import Fence, term_of
from fleet.generate import random_office
from fleet.messages import MessageError, decode, encode, key_for
from fleet.scenario import scenario_to_dict
from fleet_basestation.run import DIE_ENV, EXIT_CODES, EXIT_OK, EXIT_STEPPED_DOWN
from fleet_tools.logdata import read_mission_log
from harness.failover import replica_of_log, run_failover, same_mission

ROOT = Path(__file__).resolve().parent.parent

# One worker for the whole module under pytest-xdist: the reference mission (a fixture)
# runs once, not once per worker.
pytestmark = pytest.mark.xdist_group("test_failover")


@pytest.fixture(scope="module")
def office(tmp_path_factory):
    import yaml

    d = tmp_path_factory.mktemp("failover")
    p = d / "office.yaml"
    p.write_text(yaml.safe_dump(scenario_to_dict(random_office(4, seed=2)), sort_keys=False))
    return p


@pytest.fixture(scope="module")
def reference(office, tmp_path_factory):
    """The mission without a fault (a standby following it to the end)."""
    run = run_failover(str(office), "dpa-fmm", tmp_path_factory.mktemp("ref"))
    assert run.code == EXIT_OK and run.standby_code == EXIT_OK, run.stderr
    return run


def _last_visit_tick(log: Path) -> int:
    ml = read_mission_log(log, rss=False)
    return int(max(v.time for v in ml.visits) / ml.dt)


def _check_takeover(run, reference):
    assert run.code == EXIT_OK, run.stderr
    assert run.robot_codes == [0] * len(run.robot_codes), run.stderr
    assert run.takeover is not None and run.takeover["term"] == 2
    ml = read_mission_log(run.standby_log, rss=False)
    assert any(ev.type == "takeover" for ev in ml.events)
    assert {v.goal for v in ml.visits} == set(range(ml.n_goals))
    assert ml.result is not None and ml.result["term"] == "2"
    if reference is not None:
        assert same_mission(reference.log, run.standby_log) == []


def test_standby_log_alone_is_the_mission(reference):
    """Healthy mission: the standby's log gives the same mission as the primary's, and
    its replica never diverged."""
    assert same_mission(reference.log, reference.standby_log) == []
    ml = read_mission_log(reference.standby_log, rss=False)
    assert ml.result is not None and ml.result["replica_diverged"] == "0"


@pytest.mark.slow
@pytest.mark.parametrize("when", ["first", "mid", "before-last-visit"])
def test_kill_primary(office, reference, tmp_path, when):
    last = _last_visit_tick(reference.log)
    tick = {"first": 0, "mid": last // 2, "before-last-visit": last - 1}[when]
    run = run_failover(str(office), "dpa-fmm", tmp_path, fault="kill", at_tick=tick)
    assert run.primary_code == -9
    _check_takeover(run, reference)
    assert run.takeover_s is not None and run.takeover_s < 5.0
    if when == "mid":
        _check_merge(run, reference, tmp_path)


def _check_merge(run, reference, tmp_path):
    """`fleet recover --merge`: one log, the primary's salvaged part and the standby's, no
    message twice that neither log had twice; the same mission."""
    from collections import Counter

    from fleet.recording import read_log
    from fleet_tools.cli import main

    out = tmp_path / "merged.mcap"
    assert main(["recover", "--merge", str(run.log), str(run.standby_log), "-o", str(out)]) == 0
    merged, p, s = (Counter((m.topic, m.data) for m in read_log(f).messages) for f in (out, run.log, run.standby_log))
    assert merged == p | s  # each message as often as the log that has it most often
    assert not read_log(run.log).complete  # the primary's was salvaged (killed: no footer)
    assert same_mission(reference.log, out) == []


@pytest.mark.slow
def test_die_mid_tick(office, reference, tmp_path):
    """The primary dies with tick 10's plans... its clock not out: the standby sends it."""
    run = run_failover(str(office), "dpa-fmm", tmp_path, die="tick=10,after=0")
    assert run.primary_code == -9
    _check_takeover(run, reference)


@pytest.mark.slow
def test_die_mid_replan_after_robot_lost(office, tmp_path):
    """A robot is lost, the primary replans and dies with the replan's event and one plan
    out: the standby sends the other plans (the robot that has its plan drops the
    repeat) and the mission ends with every goal visited."""
    run = run_failover(str(office), "dpa-fmm", tmp_path, die="seq=1,after=2", lose=("r1", 6))
    assert run.primary_code == -9, run.stderr
    assert run.code == EXIT_OK, run.stderr
    ml = read_mission_log(run.standby_log, rss=False)
    assert any(ev.type == "robot_lost" for ev in ml.events) and any(ev.type == "takeover" for ev in ml.events)
    assert {p.robot for p in ml.plans if p.seq == 1} == {0, 2, 3}
    assert {v.goal for v in ml.visits} == set(range(ml.n_goals))


@pytest.mark.slow
def test_stop_primary_steps_down(office, reference, tmp_path):
    """SIGSTOP until the standby took over (after the lease), SIGCONT: the old primary
    sees the higher term and exits 6; robots obeyed none of its messages (the mission is
    the same as without the fault)."""
    last = _last_visit_tick(reference.log)
    run = run_failover(str(office), "dpa-fmm", tmp_path, fault="stop", at_tick=last // 2)
    assert run.primary_code == EXIT_STEPPED_DOWN, run.stderr["primary"]
    assert "stepped down" in run.stderr["primary"]
    _check_takeover(run, reference)


def test_replica_reduces_the_primary_stream(reference):
    """The reducer: fed the primary's recorded stream, a replica publishes at every tick
    exactly what the primary did, and ends with the primary's state."""
    ticks = []

    def check(rep, clock):
        assert rep.node.tick == clock["tick"] and rep.unconfirmed == [] and rep.unmatched == [] and rep.diverged == 0
        ticks.append(clock["tick"])

    ml = read_mission_log(reference.log, rss=False)
    # The primary's log is in the order its node was fed; the standby's in the order the
    # standby received (samples from robots and from the primary interleaved otherwise).
    for log, chk in ((reference.log, check), (reference.standby_log, None)):
        rep = replica_of_log(log, chk)
        assert rep.node.done and rep.diverged == 0 and rep.unconfirmed == [] and rep.unmatched == [] and rep.early == []
        assert sorted((v.goal, v.robot, v.time) for v in rep.node.visits) == sorted((v.goal, v.robot, v.time) for v in ml.visits)
        assert [r.tolist() for r in rep.node.trajectories()] == [r.tolist() for r in ml.rows]
        assert rep.node.metrics().as_dict() == {k: type(v)(ml.result[k]) for k, v in rep.node.metrics().as_dict().items()}
    assert len(ticks) == len(ml.ticks)


# ------------------------------------------------------------------ fencing


@settings(max_examples=200, deadline=None, database=None)
@given(st.lists(st.one_of(st.none(), st.integers(1, 6)), max_size=40))
def test_fence_obeys_only_the_highest_term(terms):
    fence = Fence()
    high, stale = 1, 0
    for t in terms:
        msg = {} if t is None else {"term": t}
        ok = fence.admit(msg)
        eff = term_of(msg)
        assert ok == (eff >= high)
        stale += not ok
        high = max(high, eff)
        assert fence.term == high
    assert fence.stale == stale


@settings(max_examples=100, deadline=None, database=None)
@given(st.one_of(st.integers(max_value=0), st.floats(allow_nan=False, allow_infinity=False).filter(lambda x: not float(x).is_integer()),
                 st.text(max_size=5), st.booleans(), st.integers(min_value=2**53)))
def test_forged_term_refused(bad):
    clock = {"mission": "m", "tick": 3, "sim_time": 1.5, "dt": 0.5, "stop": False}
    data = json.dumps(clock | {"term": bad}).encode()
    with pytest.raises(MessageError):
        decode(key_for("m", "clock"), data)
    assert decode(key_for("m", "clock"), encode("fleet.Clock", clock | {"term": 3}))["term"] == 3


def test_exit_codes_documented():
    import subprocess
    import sys

    readme = (ROOT / "README.md").read_text()
    from fleet_robot_agent.run import EXIT_CODES as ROBOT_EXIT_CODES

    for cmd, codes in (("basestation", EXIT_CODES), ("mission", EXIT_CODES), ("robot", ROBOT_EXIT_CODES)):
        out = subprocess.run([sys.executable, "-m", "fleet_tools.cli", cmd, "--help"], capture_output=True, text=True, cwd=ROOT, check=True).stdout
        flat = "".join(out.split())  # argparse wraps the epilog, at hyphens too ("--base-\ntimeout")
        for code, what in codes.items():
            assert f"{code}{''.join(what.split())}" in flat, (cmd, code)
    assert "stepped down" in " ".join(readme.split()) and "--takeover-timeout" in readme and "--standby" in readme


@pytest.mark.slow
def test_fleet_mission_standby_survives_kill_in_start_up(office, reference, tmp_path):
    """`fleet mission --standby` as a user runs it, the primary killed -9 as soon as its pid
    is printed (before it is even on the network): the standby starts the mission itself,
    exit 0, the same mission, and `fleet replay` of its log shows the takeover."""
    import re
    import signal
    import subprocess
    import sys
    log = tmp_path / "m.mcap"
    p = subprocess.Popen([sys.executable, "-m", "fleet_tools.cli", "mission", str(office), "-a", "dpa-fmm", "--standby", "--log", str(log)],
                         cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = p.stderr.readline()
        m = re.search(r"primary base station pid (\d+)", line)
        assert m, line
        import os

        os.kill(int(m.group(1)), signal.SIGKILL)
        out, err = p.communicate(timeout=240)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err
    slog = tmp_path / "m-standby.mcap"
    assert "the standby carries on" in err and f"standby log: {slog}" in err
    assert same_mission(reference.log, slog) == []
    replay = subprocess.run([sys.executable, "-m", "fleet_tools.cli", "replay", str(slog)], capture_output=True, text=True, check=True).stdout
    assert "takeover: standby" in replay


@pytest.fixture(scope="module")
def robot_process():
    """A robot agent's process object on a real (unconnected) Zenoh session, joined to a
    mission from its scenario message: what `fleet robot` runs, items fed by hand."""
    from fleet.transport import Bus, TransportConfig
    from fleet_basestation.node import BaseStation
    from fleet_robot_agent.node import AgentConfig, RobotAgent
    from fleet_robot_agent.run import RobotConfig, RobotProcess

    scn = random_office(3, seed=2)
    rp = RobotProcess(RobotConfig("r0", "m"))
    with Bus(TransportConfig()) as bus:
        rp.bus, rp.mission = bus, "m"
        rp.agent = RobotAgent(AgentConfig("r0", "m"))
        rp.agent.on_scenario(decode(key_for("m", "scenario"), encode("fleet.Scenario", BaseStation(scn, "dpa-fmm", "m").scenario_msg())))
        yield rp


@settings(max_examples=60, deadline=None, database=None)
@given(st.lists(st.tuples(st.integers(1, 4), st.integers(0, 30)), min_size=1, max_size=30))
def test_robot_obeys_no_stale_term(robot_process, clocks):
    """Clock ticks of mixed terms into a robot process: one of a term below the highest
    seen is dropped and counted, never obeyed (its tick never reaches the agent); a tick
    it has had already (re-sent after a takeover) is a repeat."""
    from fleet.transport import Inbound

    rp = robot_process
    rp.fence.term, rp.fence.stale, rp.clock_seen = 1, 0, -1
    high, last, stale, obeyed = 1, -1, 0, []
    for term, tick in clocks:
        msg = {"mission": "m", "tick": tick, "sim_time": tick * 0.5, "dt": 0.5, "stop": False, "term": term}
        before = rp.clock_seen
        assert rp._on_item(Inbound("put", key_for("m", "clock"), encode("fleet.Clock", msg))) is None
        if term < high:
            stale += 1
            assert rp.clock_seen == before
        else:
            high = term
            if tick > last:
                last = tick
                obeyed.append(tick)
            assert rp.clock_seen == last
    assert rp.fence.stale == stale and rp.fence.term == high
    # a stale plan is never obeyed either
    seq = rp.agent.seq
    plan = {"mission": "m", "robot": "r0", "seq": seq + 1, "sim_time": 0.0, "algorithm": "dpa-fmm", "start": [1.0, 1.0], "legs": [], "relay_at": None,
            "term": max(1, high - 1)}
    rp._on_item(Inbound("put", key_for("m", "plan", "r0"), encode("fleet.Plan", plan)))
    assert rp.agent.seq == (seq if high > 1 else seq + 1)


@pytest.mark.slow
def test_late_standby_refuses(office, tmp_path):
    """A standby started after the mission began cannot carry it on exactly: it says so and
    exits 1; the mission goes on without it."""
    run = run_failover(str(office), "dpa-fmm", tmp_path, late_standby=5, pace=10.0)  # (at 20 a loaded machine started the standby after the mission ended)
    assert run.primary_code == EXIT_OK, run.stderr
    assert run.standby_code == 1 and "joined after the mission started" in run.stderr["standby"]


@pytest.mark.slow
def test_fleet_mission_standby_live_view_shows_the_takeover(office, tmp_path):
    """`fleet mission --standby --foxglove P`: the primary serves P, the standby P + 1 from
    its own stream, so when the primary dies mid-mission (and its view with it) a viewer
    of P + 1 sees the takeover event and the mission going on."""
    import os
    import subprocess
    import sys

    from fleet.transport import free_port
    from harness.foxglove_watch import Watch

    port = free_port()
    env = {**os.environ, DIE_ENV: "tick=8,after=2"}  # the primary kills itself mid-tick at tick 8
    p = subprocess.Popen([sys.executable, "-m", "fleet_tools.cli", "mission", str(office), "-a", "dpa-fmm", "--standby", "--log", str(tmp_path / "m.mcap"),
                          "--foxglove", str(port)], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    watch = Watch(f"ws://127.0.0.1:{port + 1}", wanted=lambda t: t == "/fleet/events", timeout=240).start()
    try:
        out, err = p.communicate(timeout=240)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        watch.stop()
    assert p.returncode == 0, err
    assert f"ws://127.0.0.1:{port + 1}" in out and "from the standby" in out
    assert "the standby carries on" in err
    texts = [m.payload for m in watch.messages]
    assert any(b"takeover" in t for t in texts), texts[-5:]
    assert any(b"mission_done" in t or b"mission done" in t for t in texts), texts[-5:]
