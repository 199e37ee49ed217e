"""Mission isolation and Zenoh user/password authentication, with real processes.

- two missions at once on one machine, each on its own port, and both on ONE Zenoh
  network (a ``fleet router`` that both base stations and all robots are clients of,
  as with one zenohd in the field): both complete, each log holds only its own mission's topics, each mission's
  metrics are the offline ``run_mission`` metrics of its scenario;
- Zenoh 1.x ``transport/auth/usrpwd`` in the installed zenoh-python wheel: matching
  credentials connect and a put arrives, a wrong password or no credentials are refused;
- a mission with authentication on (``--zenoh-config``): the robots with the right
  credentials complete it; rogue sessions with a wrong password or none, dialling the
  base station's port and every robot's listener, connect to nobody, and nothing they
  publish (a stop clock, a plan for r0, a valid pose of a robot r7, a marked payload)
  reaches the mission: not the log, not the robots, not the metrics.

All traffic on 127.0.0.1. Every subprocess is bounded by timeouts and killed in a
``finally``. See docs/security.md.
"""

from __future__ import annotations

import collections
import json
import os
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import psutil
import pytest
import yaml

from fleet.errors import FleetError
from fleet.generate import random_office
from fleet.messages import decode, encode, key_for
from fleet.mission import run_mission
from fleet.recording import read_log
from fleet.scenario import load_scenario, scenario_to_dict
from fleet.transport import Bus, TransportConfig, free_port
from fleet_basestation.launch import LaunchConfig, config_mode, peer_mesh, spawn_base, spawn_robot
from fleet_basestation.node import BaseStation
from harness.procs import processes_named, reap
from harness.procs import wait_listening as _wait_listening
from harness.procs import wait_scenario as _wait_scenario

METRICS = ("d_max", "d_tot", "T", "C_mean", "C_min", "O_mean", "R", "goal_link")
# Two small offices (goals, seed), as in tests/test_runtime.py.
SCN_A, SCN_B = (3, 4), (4, 1)
USER, PASSWORD = "fleet-robot", "correct horse battery staple"


# ------------------------------------------------------------------ helpers (small copies of tests/test_runtime.py's)


def _unique(tag: str) -> str:
    return f"iso-{tag}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def _write_scenario(path: Path, n_goals: int, seed: int) -> Path:
    path.write_text(yaml.safe_dump(scenario_to_dict(random_office(n_goals, seed))))
    return path


_reap = reap
_processes_named = processes_named


def _metrics(lg) -> dict:
    res = lg.metadata["fleet.result"]
    return {k: res[k] for k in METRICS}


def _offline(off) -> dict:
    return {k: str(v) for k, v in off.metrics.as_dict().items()}


# These missions are compared with the offline run, so no robot may give up waiting for a
# peer's path: on a loaded machine (CI runs two workers) the last robot to join can take
# longer than the default 5 s to publish its first path, and a robot that plans without
# it takes other legs (a true behaviour, but not the one under test here).
_PATIENT = ("--peer-wait", "60")


def _listen_ports(pid: int) -> list[int]:
    """TCP ports process ``pid`` listens on (a robot agent's own Zenoh listener)."""
    p = psutil.Process(pid)
    conns = p.net_connections(kind="tcp") if hasattr(p, "net_connections") else p.connections(kind="tcp")
    return sorted({c.laddr.port for c in conns if c.status == psutil.CONN_LISTEN})


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory):
    """{label: (yaml path, offline dpa-fmm result)} of the two offices."""
    d = tmp_path_factory.mktemp("scn")
    out = {}
    for label, (g, s) in (("a", SCN_A), ("b", SCN_B)):
        p = _write_scenario(d / f"{label}.yaml", g, s)
        out[label] = (p, run_mission(load_scenario(p), "dpa-fmm"))
    return out


# ------------------------------------------------------------------ 1. two missions at once


@pytest.mark.slow
@pytest.mark.parametrize("shared", [False, True], ids=["own-ports", "one-network"])
def test_two_missions_at_once_stay_apart(tmp_path, scenarios, shared):
    labels = ("a", "b")
    missions = {k: _unique(k) for k in labels}
    ports = {k: free_port() for k in labels}
    logs = {k: tmp_path / f"{missions[k]}.mcap" for k in labels}
    bases, robots, procs, buses = {}, {k: [] for k in labels}, [], []
    try:
        hub = free_port()
        if shared:
            # One network: a Zenoh router (fleet router, as zenohd in the field) that both
            # base stations and all robots are clients of.
            router = subprocess.Popen([sys.executable, "-m", "fleet", "router", "--listen", f"tcp/127.0.0.1:{hub}"], stdout=subprocess.DEVNULL)
            procs.append(router)
            _wait_listening(hub, router, timeout=60)
        for k in labels:
            cfg = LaunchConfig(str(scenarios[k][0]), "dpa-fmm", timeout=90.0)
            extra = ("--quiet",)
            if shared:
                extra += ("--mode", "client", "--connect", f"tcp/127.0.0.1:{hub}")
            bases[k] = spawn_base(cfg, ports[k], missions[k], str(logs[k]), extra=extra)
            procs.append(bases[k])
            if not shared:
                _wait_listening(ports[k], bases[k], timeout=60)
        # Every session of the shared variant dials the router only.
        dial = {k: hub if shared else ports[k] for k in labels}
        for k in labels:
            bus = Bus(TransportConfig(connect=(f"tcp/127.0.0.1:{dial[k]}",))).__enter__()
            buses.append(bus)
            _wait_scenario(bus, missions[k], timeout=30, alive=procs)
            if shared:
                bus.subscribe("fleet/**")  # sees both missions if the key spaces meet
        for k in labels:
            n = len(load_scenario(scenarios[k][0]).robots)
            for i in range(n):
                r = spawn_robot(f"r{i}", dial[k], missions[k], extra=_PATIENT)
                robots[k].append(r)
                procs.append(r)
        codes = {k: bases[k].wait(timeout=90) for k in labels}
        rcodes = {k: [r.wait(timeout=20) for r in robots[k]] for k in labels}
        seen = set()
        for bus in buses:
            item = bus.get(0.0)
            while item is not None:
                seen.add(item.key.split("/")[1])
                item = bus.get(0.0)
    finally:
        _reap(procs)
        for bus in buses:
            bus.close()
    assert codes == {"a": 0, "b": 0}, codes
    assert all(c == [0] * len(c) for c in rcodes.values()), rcodes
    if shared:
        assert set(missions.values()) <= seen, f"one network: a session on a's port saw missions {seen}"
    for k in labels:
        lg = read_log(logs[k])
        assert lg.complete, lg.error
        pfx = f"fleet/{missions[k]}/"
        foreign = sorted({t for t in lg.topics if not (t.startswith(pfx) or t == "/log")})
        assert not foreign, f"mission {k}'s log has topics of another mission: {foreign}"
        assert all(m.topic.startswith(pfx) or m.topic == "/log" for m in lg.messages)
        other = missions["b" if k == "a" else "a"]
        assert not any(other.encode() in m.data for m in lg.messages), f"mission {k}'s log mentions mission {other}"
        assert lg.metadata["fleet.result"]["invalid_messages"] == "0"
        assert _metrics(lg) == _offline(scenarios[k][1]), k
    for k in labels:
        assert not _processes_named(missions[k]), _processes_named(missions[k])


# ------------------------------------------------------------------ 2. user/password authentication


def _zenoh_file(path: Path, *, listen=(), connect=(), user=None, password=None, dictionary=None) -> Path:
    """A Zenoh JSON5 config: peer mode, multicast scouting off, 2 s lease, optional usrpwd."""
    usrpwd = {}
    if user is not None:
        usrpwd.update(user=user, password=password)
    if dictionary is not None:
        usrpwd["dictionary_file"] = str(dictionary)
    cfg = {
        "mode": "peer",
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": 2000}}, **({"auth": {"usrpwd": usrpwd}} if usrpwd else {})},
    }
    path.write_text("// written by tests/test_isolation_auth.py\n" + json.dumps(cfg, indent=2) + "\n")
    return path


def _credentials(tmp_path: Path) -> dict:
    """The dictionary and the configs: base (listener, checks the dictionary), robot
    (right credentials, its own listener checks the dictionary too), rogues."""
    d = tmp_path / "zenoh"
    d.mkdir(exist_ok=True)
    dic = d / "credentials.txt"
    dic.write_text(f"{USER}:{PASSWORD}\n")
    dic.chmod(0o600)
    return dict(
        dictionary=dic,
        base=_zenoh_file(d / "base.json5", user=USER, password=PASSWORD, dictionary=dic),
        robot=_zenoh_file(d / "robot.json5", listen=["tcp/127.0.0.1:0"], user=USER, password=PASSWORD, dictionary=dic),
        watch=_zenoh_file(d / "watch.json5", user=USER, password=PASSWORD, dictionary=dic),
        wrong=_zenoh_file(d / "wrong.json5", user=USER, password="guessed"),
        none=_zenoh_file(d / "none.json5"),
    )


def test_usrpwd_is_supported_by_the_zenoh_wheel(tmp_path):
    """Right credentials connect and a put arrives; a wrong password or none is refused
    (zenoh.open does not raise: the link is closed in the handshake, no peer, no sample)."""
    c = _credentials(tmp_path)
    port = free_port()
    got = []
    with Bus(TransportConfig(config_file=str(c["base"]), listen=(f"tcp/127.0.0.1:{port}",))) as server:
        server.session.declare_subscriber("auth/**", lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
        results = {}
        for name in ("robot", "wrong", "none"):
            with Bus(TransportConfig(config_file=str(c[name]), connect=(f"tcp/127.0.0.1:{port}",))) as client:
                deadline = time.monotonic() + (5.0 if name == "robot" else 2.0)
                while not list(client.session.info.peers_zid()) and time.monotonic() < deadline:
                    time.sleep(0.05)
                peers = list(client.session.info.peers_zid())
                client.put(f"auth/{name}", name.encode())
                deadline = time.monotonic() + (5.0 if name == "robot" else 3.0)
                while time.monotonic() < deadline and not any(k == f"auth/{name}" for k, _ in got):
                    time.sleep(0.05)
                results[name] = (len(peers), any(k == f"auth/{name}" for k, _ in got))
    assert results["robot"] == (1, True), f"right credentials: (peers, put received) = {results['robot']}"
    assert results["wrong"] == (0, False), f"wrong password: (peers, put received) = {results['wrong']}"
    assert results["none"] == (0, False), f"no credentials: (peers, put received) = {results['none']}"


def _rogue_messages(scn, mission: str, marker: str) -> list[tuple[str, bytes]]:
    """What a rogue would send: a stop clock (any robot that gets it leaves the mission),
    a schema-valid plan for r0 (r1's real plan, readdressed), a schema-valid pose of r7
    at a distinctive spot, and marked garbage on keys the base station records."""
    node = BaseStation(scn, "dpa-fmm", mission)
    for i in range(node.n):
        node.on_alive(i)
    plans = {robot: obj for kind, robot, obj in node.plan_round("forged") if kind == "plan"}
    out = [
        (key_for(mission, "clock"), encode("fleet.Clock", {"mission": mission, "tick": 1, "sim_time": 0.5, "dt": 0.5, "stop": True})),
        (key_for(mission, "plan", "r0"), encode("fleet.Plan", dict(plans["r1"], robot="r0"))),
        (key_for(mission, "pose", "r7"), _pose(mission, "r7", 6.789)),
    ]
    for robot in ("r0", "r7"):
        for kind in ("pose", "rss", "obstacle", "path"):
            out.append((key_for(mission, kind, robot), marker.encode()))
    out.append((key_for(mission, "plan", "r0"), marker.encode()))
    return out


def _pose(mission: str, robot: str, x: float) -> bytes:
    return encode("foxglove.PoseInFrame", {
        "timestamp": {"sec": 1, "nsec": 0}, "frame_id": "map",
        "pose": {"position": {"x": x, "y": 2.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        "mission": mission, "robot": robot, "tick": 1, "sim_time": 0.5, "state": "moving", "trail": [[0.5, x, 2.0]],
    })


def _wait_robot_ports(robots, timeout: float) -> list[int]:
    """The robots' own Zenoh listener ports, once every robot has one."""
    deadline = time.monotonic() + timeout
    while True:
        ports = [_listen_ports(r.pid) for r in robots]
        if all(ports):
            return [p for ps in ports for p in ps]
        assert time.monotonic() < deadline, f"robots without a listener after {timeout} s: {ports}"
        assert all(r.poll() is None for r in robots), "a robot ended during start-up"
        time.sleep(0.1)


@pytest.mark.slow
def test_mission_with_authentication_refuses_rogues(tmp_path, scenarios):
    """The base station waits for its last robot while rogues (wrong password, none)
    dial it and the other robots' listeners and keep publishing until the end."""
    scn_path, off = scenarios["a"]
    scn = load_scenario(scn_path)
    n = len(scn.robots)
    c = _credentials(tmp_path)
    port = free_port()
    mission = _unique("auth")
    log = tmp_path / f"{mission}.mcap"
    marker = f"ROGUE-{uuid.uuid4().hex}"
    msgs = _rogue_messages(scn, mission, marker)
    cfg = LaunchConfig(str(scn_path), "dpa-fmm", timeout=90.0)
    # A static mesh: each robot listens on a port of its own and dials the others'
    # (security.md, "A peer mesh"). Links that gossip alone opens were seen never to
    # open under load (3 of 12 runs: one robot never heard another within 30 s, and the
    # clock stalled on the path it waited for); a `connect` endpoint is redialled.
    mesh = peer_mesh([free_port() for _ in range(n)])

    def robot_extra(i: int) -> tuple:
        return ("--zenoh-config", str(c["robot"]), *mesh[i], *_PATIENT)

    procs, buses, rogues, watched = [], [], {}, []
    stop = threading.Event()
    sent = collections.Counter()

    def flood():
        while not stop.is_set():
            for name, rogue in rogues.items():
                for key, data in msgs:
                    rogue.put(key, data)
                    sent[name] += 1
            stop.wait(0.1)

    flooder = threading.Thread(target=flood, daemon=True)
    try:
        base = spawn_base(cfg, port, mission, str(log), extra=("--quiet", "--zenoh-config", str(c["base"])))
        procs.append(base)
        _wait_listening(port, base, timeout=60)
        watch = Bus(TransportConfig(config_file=str(c["watch"]), connect=(f"tcp/127.0.0.1:{port}",))).__enter__()
        buses.append(watch)
        _wait_scenario(watch, mission, timeout=30, alive=procs)
        watch.subscribe(f"fleet/{mission}/**")
        # All robots but the last: the mission cannot start yet.
        robots = [spawn_robot(f"r{i}", port, mission, extra=robot_extra(i)) for i in range(n - 1)]
        procs += robots
        endpoints = [f"tcp/127.0.0.1:{port}"] + [f"tcp/127.0.0.1:{p}" for p in _wait_robot_ports(robots, timeout=60)]
        for name in ("wrong", "none"):
            rogues[name] = Bus(TransportConfig(config_file=str(c[name]), connect=tuple(endpoints))).__enter__()
            buses.append(rogues[name])
        flooder.start()
        # The positive control: an authenticated session's valid pose of r7 is recorded.
        watch.put(key_for(mission, "pose", "r7"), _pose(mission, "r7", 4.321))
        t_flood = time.monotonic() + 2.0
        while time.monotonic() < t_flood:
            assert all(p.poll() is None for p in procs), "a process ended while the rogues published"
            time.sleep(0.1)
        robots.append(spawn_robot(f"r{n - 1}", port, mission, extra=robot_extra(n - 1)))
        procs.append(robots[-1])
        code = base.wait(timeout=90)
        rcodes = [r.wait(timeout=20) for r in robots]
        stop.set()
        flooder.join(timeout=10)
        rogue_peers = {name: len(list(r.session.info.peers_zid())) for name, r in rogues.items()}
        item = watch.get(0.0)
        while item is not None:
            watched.append(item)
            item = watch.get(0.0)
    finally:
        stop.set()
        _reap(procs)
        for bus in buses:
            bus.close()
    assert min(sent.values()) > 10 * len(msgs), sent
    assert rogue_peers == {"wrong": 0, "none": 0}, f"rogue sessions were accepted by {rogue_peers} peers"
    assert code == 0, "the authenticated mission did not complete"
    assert rcodes == [0] * n, rcodes
    lg = read_log(log)
    assert lg.complete, lg.error
    assert not [m.topic for m in lg.messages if marker.encode() in m.data], "a rogue's payload reached the base station"
    r7 = [decode(m.topic, m.data)["pose"]["position"]["x"] for m in lg.messages if m.topic == key_for(mission, "pose", "r7")]
    assert r7 == [4.321], f"r7 poses in the log (4.321 the authenticated control, 6.789 the rogues'): {r7}"
    # No rogue message reached the authenticated watcher either (it saw the mission's own).
    forged = {d for _, d in msgs}
    assert any(it.key == key_for(mission, "clock") for it in watched)
    assert not [it.key for it in watched if it.payload in forged], "a rogue's message reached an authenticated peer"
    assert lg.metadata["fleet.result"]["invalid_messages"] == "0"
    assert _metrics(lg) == _offline(off)
    assert not _processes_named(mission), _processes_named(mission)


# ------------------------------------------------------------------ 3. fleet mission with a peer-mode file


def test_peer_mesh_gives_each_robot_its_port_and_the_others(tmp_path):
    opts = peer_mesh([7001, 7002, 7003])
    for i, o in enumerate(opts):
        assert o[:2] == ("--listen", f"tcp/127.0.0.1:{7001 + i}")
        dialled = [o[k + 1] for k in range(2, len(o), 2) if o[k] == "--connect"]
        assert sorted(dialled) == sorted(f"tcp/127.0.0.1:{p}" for p in (7001, 7002, 7003) if p != 7001 + i)
    c = _credentials(tmp_path)
    assert config_mode(str(c["robot"])) == "peer"
    (tmp_path / "client.json5").write_text('{mode: "client"}')
    (tmp_path / "none.json5").write_text("{}")
    (tmp_path / "bad.json5").write_text("{mode: ")
    assert config_mode(str(tmp_path / "client.json5")) == "client"
    assert config_mode(str(tmp_path / "none.json5")) == "peer"  # Zenoh's default
    with pytest.raises(FleetError, match="bad.json5: not a valid Zenoh config"):
        config_mode(str(tmp_path / "bad.json5"))


@pytest.mark.slow
def test_fleet_mission_with_a_peer_auth_file_dials_a_static_mesh(tmp_path, scenarios):
    """`fleet mission --zenoh-config` with a peer-mode user/password file: every robot
    listens on a port of its own and dials every other robot's (and the base station's),
    and the mission completes with the offline metrics."""
    scn_path, off = scenarios["a"]
    n = len(load_scenario(scn_path).robots)
    c = _credentials(tmp_path)
    mission, log = _unique("mesh"), tmp_path / "mesh.mcap"
    p = subprocess.Popen([sys.executable, "-m", "fleet", "mission", str(scn_path), "--zenoh-config", str(c["robot"]), "--mission", mission,
                          "--log", str(log), "--timeout", "90"], stdout=subprocess.PIPE, text=True)
    try:
        deadline, cmds = time.monotonic() + 60, []
        while time.monotonic() < deadline and p.poll() is None and len(cmds) < n:
            cmds = [cmd.split() for _, cmd in _processes_named(mission) if "fleet_robot_agent" in cmd]
            time.sleep(0.1)
        out, _ = p.communicate(timeout=120)
    finally:
        _reap([p])
    assert p.returncode == 0, out
    assert len(cmds) == n, cmds
    listens = [cmd[cmd.index("--listen") + 1] for cmd in cmds]
    assert len(set(listens)) == n
    for cmd, own in zip(cmds, listens):
        dialled = {cmd[k + 1] for k, a in enumerate(cmd) if a == "--connect"}
        assert set(listens) - {own} <= dialled and own not in dialled, (own, dialled)
    assert _metrics(read_log(log)) == _offline(off)
