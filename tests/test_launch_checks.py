"""``fleet mission`` checks everything before it starts a process, and names a mission
after any valid scenario name.

A scenario name may hold what a mission name (the Zenoh key space's 1 to 64 of
``[A-Za-z0-9_-]``) may not ('.', non-ASCII letters): the launcher derives the mission
name (``fleet.names.mission_name``) instead of starting 30 robots under a name the base
station then refuses. A bad argument is refused before any child process exists: a
thread watches this process's children (psutil) while the launcher runs.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import psutil
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.errors import FleetError
from fleet.generate import random_office
from fleet.messages import check_name
from fleet.names import mission_name
from fleet.recording import read_log
from fleet.scenario import scenario_from_dict, scenario_to_dict
from fleet_basestation.launch import LaunchConfig, check_launch, launch
from fleet_basestation.run import BaseConfig, BaseStationProcess

# ------------------------------------------------------------------ the name


def test_mission_name_of_scenario_names():
    assert mission_name("office.a", "18541") == "office-a-18541"
    assert mission_name("office-a", "7") == "office-a-7"  # a valid name is kept
    assert mission_name("office-a") == "office-a"
    assert mission_name("büro..2") == "b-ro-2"
    assert mission_name("x" * 100, "123") == "x" * 60 + "-123"
    with pytest.raises(ValueError, match="suffix"):
        mission_name("office", "a.b")


_SCENARIO_NAME = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="/*?$# "), min_size=1, max_size=90)


_TINY = {"version": 1, "map": {"width": 4.0, "height": 4.0, "resolution": 1.0}, "base_station": [1.5, 1.5], "goals": [[2.5, 2.5]]}


@settings(deadline=None)
@given(name=_SCENARIO_NAME, pid=st.integers(1, 4_194_304))
def test_every_valid_scenario_name_gives_a_valid_mission_name(name, pid):
    d = dict(_TINY, name=name)
    scn = scenario_from_dict(d)  # the scenario contract allows this name
    got = mission_name(scn.name, str(pid))
    assert check_name(got, "mission name") == got and got.endswith(f"-{pid}")
    assert mission_name(got) == got  # a mission name is its own mission name


# ------------------------------------------------------------------ refused before any process starts


class _Children:
    """The most child processes this process had at once while the block ran, besides
    those it had before (a multiprocessing resource tracker that an earlier test of this
    worker left); polled every 5 ms: a Python child lives far longer than that before it
    could fail."""

    def __enter__(self):
        self.most, self._stop = 0, threading.Event()
        me = psutil.Process()
        before = {p.pid for p in me.children(recursive=True)}

        def watch():
            while not self._stop.is_set():
                self.most = max(self.most, len([p for p in me.children(recursive=True) if p.pid not in before]))
                self._stop.wait(0.005)

        self._t = threading.Thread(target=watch, daemon=True)
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join(5.0)


@pytest.fixture(scope="module")
def office_a(tmp_path_factory):
    """A 2-goal office named 'office.a' (allowed by the scenario contract)."""
    d = scenario_to_dict(random_office(2, 0))
    d["name"] = "office.a"
    p = tmp_path_factory.mktemp("scn") / "office.a.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def _bad_configs(scn: Path, tmp: Path):
    (tmp / "taken.mcap").write_bytes(b"")
    return [
        (dict(algorithm="a-star"), "--algorithm"),
        (dict(mission="bad.name"), "mission name"),
        (dict(pace=-1.0), "--pace"),
        (dict(stall_timeout=float("nan")), "--stall-timeout"),
        (dict(timeout=0.0), "--timeout"),
        (dict(recover="panic"), "--recover"),
        (dict(zenoh_config=str(tmp / "missing.json5")), "missing.json5"),
        (dict(foxglove="host:notaport"), "foxglove"),
        (dict(refit=("--refit", "--refit-every", "0")), "--refit"),
        (dict(log=str(tmp / "taken.mcap")), "already exists"),
        (dict(scenario=str(tmp / "nowhere.yaml")), "nowhere.yaml"),
    ]


def test_a_bad_launch_is_refused_before_any_process_starts(office_a, tmp_path):
    for change, text in _bad_configs(office_a, tmp_path):
        cfg = LaunchConfig(**{"scenario": str(office_a), "log": str(tmp_path / "m.mcap"), "timeout": 60.0, **change})
        with _Children() as seen, pytest.raises(FleetError) as e:
            launch(cfg)
        assert text in str(e.value), (change, e.value)
        assert seen.most == 0, f"{change}: {seen.most} processes started before the refusal"
    assert not (tmp_path / "m.mcap").exists()


def test_fleet_mission_refuses_a_bad_argument_in_one_line_and_starts_nothing(office_a, tmp_path):
    with _Children() as seen:
        r = subprocess.run([sys.executable, "-m", "fleet", "mission", str(office_a), "--pace", "-1"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2 and "--pace" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert seen.most == 1  # the fleet command itself, nothing under it
    assert not (tmp_path / "logs").exists()


def test_check_launch_names_the_mission_after_the_scenario(office_a):
    scn, mission, log = check_launch(LaunchConfig(str(office_a)))
    assert scn.name == "office.a" and mission == f"office-a-{os.getpid()}"
    assert log == str(Path("logs") / f"{mission}.mcap")


# ------------------------------------------------------------------ a mission under a derived name


@pytest.mark.slow
def test_a_scenario_named_office_a_runs_as_a_mission(office_a, tmp_path):
    r = subprocess.run([sys.executable, "-m", "fleet", "mission", str(office_a), "-a", "dp-fmm", "--timeout", "120"],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    logs = list((tmp_path / "logs").glob("office-a-*.mcap"))
    assert len(logs) == 1, r.stdout[-2000:]
    log = read_log(logs[0])
    mission = logs[0].stem
    assert log.metadata["fleet.scenario"]["mission"] == mission
    assert yaml.safe_load(log.metadata["fleet.scenario"]["yaml"])["name"] == "office.a"
    assert any(m.topic.startswith(f"fleet/{mission}/robot/r1/pose") for m in log.messages)
    assert "Traceback" not in r.stderr


def test_fleet_basestation_names_its_mission_after_a_dotted_scenario(office_a, tmp_path):
    """fleet basestation without --mission: the scenario's name made a mission name (it
    exited 2, 'invalid mission name', on a scenario named office.a)."""
    p = subprocess.Popen([sys.executable, "-m", "fleet", "basestation", str(office_a), "--listen", "tcp/127.0.0.1:0", "--quiet"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        first = p.stdout.readline()  # its first line names the mission; then it waits for robots
    finally:
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    assert first.startswith("base station: mission office-a,"), (first, err)
    assert list((tmp_path / "logs").glob("office-a-*.mcap")), out + err


def test_a_base_station_process_names_its_mission_after_a_dotted_scenario(tmp_path):
    """BaseConfig without a mission (the Python API, not the CLI): the process names the
    mission as fleet basestation does ('office.a' -> 'office-a'); it used the scenario's
    name as it was, which the key space refuses."""
    d = scenario_to_dict(random_office(2, 0, width=30.0, height=20.0, resolution=0.5))
    d["name"] = "office.a"
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(d))
    proc = BaseStationProcess(BaseConfig(str(p), log=str(tmp_path / "m.mcap")))
    assert proc.mission == "office-a" and check_name(proc.mission, "mission") == "office-a"


def test_the_missions_processes_get_one_blas_thread_unless_told_otherwise(monkeypatch):
    """fleet mission starts its processes with numpy's BLAS on one thread (30 processes
    on a few cores: a thread pool each would cost ~80 ms of CPU at start and spin beside
    the others); a value the user set is kept, and the rest of the environment too."""
    from fleet_basestation.launch import one_blas_thread

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("FLEET_TEST_MARK", "kept")
    env = one_blas_thread()
    assert env["OPENBLAS_NUM_THREADS"] == "1" and env["FLEET_TEST_MARK"] == "kept"
    given = {"PATH": "/bin", "OPENBLAS_NUM_THREADS": "4"}
    assert one_blas_thread(given) == given and one_blas_thread({"PATH": "/bin"}) == {"PATH": "/bin", "OPENBLAS_NUM_THREADS": "1"}
    assert given == {"PATH": "/bin", "OPENBLAS_NUM_THREADS": "4"}  # not changed in place
