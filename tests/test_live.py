"""The live view (``--foxglove``): a real WebSocket client speaking the Foxglove
protocol (harness/foxglove_watch.py, on ``websockets``) subscribes to the channels and
checks what arrives: from a :class:`fleet.live.LiveView` fed by hand, during a running
``fleet mission`` (real processes over Zenoh), and during a ``fleet replay --foxglove``
of that mission's log, whose poses must arrive byte for byte as logged.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time

# foxglove-sdk and websockets are test extras, always installed: imported, not skipped
# (a skip could only hide a broken install)
import foxglove  # noqa: F401
import pytest
import websockets  # noqa: F401

from fleet.errors import FleetError
from fleet.live import LiveView, parse_address, rss_color
from fleet.messages import encode, key_for
from fleet.recording import read_log
from fleet.transport import free_port
from fleet_tools.cli import main
from harness.foxglove_watch import Watch
from harness.procs import reap

# One worker for the whole module under pytest-xdist: its module/session fixture runs once.
pytestmark = pytest.mark.xdist_group("test_live")

MISSION_TIMEOUT = 240.0  # [s] a 4-goal mission takes about 30 s here, alone


def wait_for(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out after {timeout} s waiting for {what}"
        time.sleep(0.05)


def fleet_cmd(*args) -> list[str]:
    return [sys.executable, "-m", "fleet", *map(str, args)]


# --------------------------------------------------------------------------- in process


@pytest.mark.parametrize(
    "text, expected",
    [("8765", ("127.0.0.1", 8765)), ("0.0.0.0:9000", ("0.0.0.0", 9000)), ("[::1]:0", ("::1", 0)), ("localhost:1", ("localhost", 1))],
)
def test_address_defaults_to_loopback(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("text", ["", "http", "host:", "70000", "-1", "a:b"])
def test_bad_address_names_the_option(text):
    with pytest.raises(FleetError, match=r"--foxglove .*expected \[HOST:\]PORT"):
        parse_address(text)


def test_link_colour_goes_from_red_below_gamma_to_green():
    assert rss_color(-80.0, -70.0) == (0.9, 0.1, 0.1)
    assert rss_color(-70.0, -70.0)[0] == 1.0 and rss_color(-50.0, -70.0)[0] == 0.0
    assert rss_color(-40.0, -70.0) == rss_color(-50.0, -70.0)


def _scenario_msg():
    from fleet.generate import random_office
    from fleet.scenario import scenario_message_fields

    scn = random_office(3, 4)
    return scn, dict(scenario_message_fields(scn), mission="m1", sim_time=0.0, signal=scn.signal.to_dict(), algorithm="dpa-fmm", seed=0)


def _pose(k: int) -> dict:
    return {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "map", "pose": {"position": {"x": 1.0 + k, "y": 2.0, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}, "mission": "m1", "robot": "r0", "tick": k,
            "sim_time": 0.5 * k, "state": "moving", "trail": [[0.5 * k, 1.0 + k, 2.0]]}


def test_the_scene_reads_plans_events_and_rss_as_typed_messages():
    from fleet.live import _Scene
    from fleet.messages import MessageError, wall_message
    from fleet.walls import Wall

    s = _Scene()
    glass = Wall((1.0, 1.0), (2.0, 1.0), "glass", 0.3)
    plan = {"mission": "m1", "robot": "r0", "seq": 0, "sim_time": 0.0, "algorithm": "dpa-fmm", "start": [1.0, 2.0], "legs": [],
            "relay_at": [3.0, 4.0], "walls": [wall_message(glass)]}
    assert s.update("fleet.Plan", encode("fleet.Plan", plan)) is None
    assert s.relays == {"r0": (3.0, 4.0)} and list(s.extra_walls) == [((1.0, 1.0), (2.0, 1.0), "glass")]
    ev = {"mission": "m1", "sim_time": 12.5, "type": "goal_reached", "robot": "r0", "goals": [1, 3], "detail": ""}
    assert s.update("fleet.Event", encode("fleet.Event", ev)) == "t = 12.5 s: goal_reached r0 goals [1, 3]"
    assert s.reached == {1, 3}
    s.rss_pending["t"] = encode("fleet.RssReport", {"mission": "m1", "robot": "r0", "tick": 3, "sim_time": 1.5, "position": [1.0, 2.0],
                                                     "measurements": [{"peer": "base", "position": [5.0, 6.0], "rss_dbm": -50.5}]})
    s.parse_rss()
    assert s.links == {"r0": [((1.0, 2.0), (5.0, 6.0), -50.5)]}
    # what does not fit its schema is refused, naming the field (the view counts it invalid)
    with pytest.raises(MessageError, match="fleet.Plan at relay_at"):
        s.update("fleet.Plan", json.dumps(dict(plan, relay_at="here")).encode())


def test_a_viewer_gets_poses_the_scene_the_map_and_events(tmp_path):
    scn, smsg = _scenario_msg()
    with LiveView("127.0.0.1", 0) as live:
        assert live.url == f"ws://127.0.0.1:{live.port}" and live.port > 0
        assert live.app_url == f"https://app.foxglove.dev/?ds=foxglove-websocket&ds.url=ws%3A%2F%2F127.0.0.1%3A{live.port}"
        # Sent before anyone watches: a late viewer still gets the scenario, map and scene.
        live.write(key_for("m1", "scenario"), "fleet.Scenario", encode("fleet.Scenario", smsg), time.time_ns())
        watch = Watch(live.url, timeout=30).start()
        wait_for(lambda: "fleet/m1/base/scenario" in watch.topics() and "/fleet/map" in watch.topics(), 15, "the scenario and the map")
        # The pose channel offered first, so the viewer is subscribed before the first pose.
        live.advertise([(key_for("m1", "pose", "r0"), "foxglove.PoseInFrame")])
        wait_for(lambda: any(c["topic"] == "fleet/m1/robot/r0/pose" for c in watch.channels.values()), 10, "the pose channel")
        time.sleep(0.5)
        poses = [encode("foxglove.PoseInFrame", _pose(k)) for k in range(5)]
        for k, data in enumerate(poses):
            live.write(key_for("m1", "pose", "r0"), "foxglove.PoseInFrame", data, time.time_ns())
            wait_for(lambda k=k: len([m for m in watch.messages if m.topic.endswith("/pose")]) > k, 10, f"pose {k}")
        rss = {"mission": "m1", "robot": "r0", "tick": 1, "sim_time": 0.5, "position": [1.0, 2.0],
               "measurements": [{"peer": "base", "position": list(scn.base_station), "rss_dbm": -55.0}]}
        live.write(key_for("m1", "rss", "r0"), "fleet.RssReport", encode("fleet.RssReport", rss), time.time_ns())
        ev = {"mission": "m1", "sim_time": 3.0, "type": "goal_reached", "robot": "r0", "goals": [1], "detail": "goal 1"}
        live.write(key_for("m1", "event"), "fleet.Event", encode("fleet.Event", ev), time.time_ns())
        wait_for(lambda: "/fleet/events" in watch.topics(), 10, "the event as a log line")
        n_scene = len([m for m in watch.messages if m.topic == "/fleet/scene"])
        wait_for(lambda: len([m for m in watch.messages if m.topic == "/fleet/scene"]) > n_scene, 10, "a scene update")
        watch.stop()
    got = [m for m in watch.messages if m.topic == "fleet/m1/robot/r0/pose"]
    assert [m.payload for m in got] == poses  # the logged bytes, in order
    assert got[0].schema_name == "foxglove.PoseInFrame"
    ch = {c["topic"]: c for c in watch.channels.values()}
    assert ch["fleet/m1/robot/r0/pose"]["encoding"] == "json" and ch["fleet/m1/robot/r0/pose"]["schemaEncoding"] == "jsonschema"
    assert ch["/fleet/scene"]["schemaName"] == "foxglove.SceneUpdate" and ch["/fleet/map"]["schemaName"] == "foxglove.Grid"
    assert ch["/fleet/events"]["schemaName"] == "foxglove.Log"
    event_log = [m for m in watch.messages if m.topic == "/fleet/events"][0].payload
    assert b"goal_reached r0 goals [1]" in event_log
    assert live.dropped == 0 and live.invalid == 0


def test_writing_never_blocks_it_drops_when_the_queue_is_full():
    _, smsg = _scenario_msg()
    data = encode("fleet.Scenario", smsg)
    # What a write costs its caller is measured by bench/live.py (a ratio to a bare put).
    with LiveView("127.0.0.1", 0, queue_size=4) as live:
        for _ in range(2000):
            live.write("fleet/m1/base/scenario", "fleet.Scenario", data, time.time_ns())
    assert live.dropped > 0 and live.served + live.dropped == 2000


def test_an_address_in_use_is_one_line(tmp_path, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(FleetError, match=f"--foxglove 127.0.0.1:{port}: cannot serve there"):
            LiveView("127.0.0.1", port)


def test_without_foxglove_sdk_the_cli_says_what_to_install(tmp_path, monkeypatch, capsys):
    scn = tmp_path / "s.yaml"
    assert main(["scenario", "new", "--goals", "2", "--seed", "1", "-o", str(scn)]) == 0
    monkeypatch.setitem(sys.modules, "foxglove", None)
    capsys.readouterr()
    rc = main(["mission", str(scn), "--foxglove", "0", "--log", str(tmp_path / "m.mcap")])
    err = capsys.readouterr().err
    assert rc == 2 and "--foxglove needs foxglove-sdk, which is not installed: pip install 'fleet-deploy[live]'" in err
    assert not (tmp_path / "m.mcap").exists()


# --------------------------------------------------------------------------- processes


@pytest.fixture(scope="module")
def mission(tmp_path_factory):
    """A 4-goal mission as processes with --foxglove, watched while it runs."""
    d = tmp_path_factory.mktemp("live")
    scn = d / "s4.yaml"
    subprocess.run(fleet_cmd("scenario", "new", "--goals", 4, "--seed", 1, "-o", scn), check=True, capture_output=True, timeout=60)
    log, port = d / "m.mcap", free_port()
    p = subprocess.Popen(fleet_cmd("mission", scn, "--log", log, "--mission", "live1", "--foxglove", port),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watch = Watch(f"ws://127.0.0.1:{port}", wanted=lambda t: t.endswith("/pose"), timeout=MISSION_TIMEOUT).start()
    try:
        first_pose_while_running = None
        deadline = time.monotonic() + MISSION_TIMEOUT
        while p.poll() is None and time.monotonic() < deadline:
            if first_pose_while_running is None and watch.messages:
                first_pose_while_running = len(watch.messages)
            time.sleep(0.05)
        out, err = p.communicate(timeout=30)
    finally:
        reap([p])
        watch.stop()
    return dict(p=p, out=out, err=err, log=log, watch=watch, during=first_pose_while_running, port=port)


def test_poses_arrive_while_the_mission_runs(mission):
    assert mission["p"].returncode == 0, mission["err"][-2000:]
    assert f"live view of the mission: open ws://127.0.0.1:{mission['port']} in Foxglove" in mission["out"]
    assert "this machine only (127.0.0.1)" in mission["out"]
    assert mission["during"], "no pose arrived while the mission ran"
    logged = [m for m in read_log(mission["log"]).messages if m.topic.endswith("/pose")]
    got = mission["watch"].messages
    assert {m.topic for m in got} == {f"fleet/live1/robot/r{i}/pose" for i in range(4)}
    # The viewer joined during start-up: what a robot published before the viewer's
    # subscription reached it is not sent again, but from the first pose it got on a
    # topic on, it got every logged pose of that topic, byte for byte, in order.
    assert {m.payload for m in got} <= {m.data for m in logged}
    for i in range(4):
        topic = f"fleet/live1/robot/r{i}/pose"
        L = [m.data for m in logged if m.topic == topic]
        G = [m.payload for m in got if m.topic == topic]
        # (a catch-up may resend a topic's latest pose to a viewer that just subscribed:
        # a repeat of the one before it, not a loss)
        G = [g for j, g in enumerate(G) if j == 0 or g != G[j - 1]]
        k = L.index(G[0])
        assert G == L[k:], (topic, k, len(G), len(L))
        assert k <= len(L) // 4, (topic, k, len(L))  # joined during start-up, not late in the mission


def test_poses_arrive_during_a_replay_as_logged(mission):
    port = free_port()
    p = subprocess.Popen(fleet_cmd("replay", mission["log"], "--foxglove", port, "--speed", "20", "--wait", "60"),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watch = Watch(f"ws://127.0.0.1:{port}", wanted=lambda t: t.endswith("/pose"), timeout=120).start()
    try:
        wait_for(lambda: watch.messages or p.poll() is not None, 120, "a replayed pose")
        assert p.poll() is None, "the replay ended before any pose arrived"
        out, err = p.communicate(timeout=120)
    finally:
        reap([p])
        watch.stop()
    assert p.returncode == 0, err[-2000:]
    assert f"live view of the log of mission live1: open ws://127.0.0.1:{port}" in out
    logged = [m for m in read_log(mission["log"]).messages if m.topic.endswith("/pose")]
    served = int(out.split("served ")[1].split()[0])
    assert served == len(read_log(mission["log"]).messages)
    # The replay waited for the viewer: every pose, in the logged order per robot.
    for i in range(4):
        topic = f"fleet/live1/robot/r{i}/pose"
        assert [m.payload for m in watch.messages if m.topic == topic] == [m.data for m in logged if m.topic == topic]
    assert json.loads(watch.messages[0].payload)["frame_id"] == "map"


@pytest.mark.parametrize("cmd", ["mission", "basestation", "replay"])
def test_a_bad_address_is_one_line_before_anything_starts(cmd, tmp_path, capsys):
    scn = tmp_path / "s.yaml"
    assert main(["scenario", "new", "--goals", "2", "--seed", "1", "-o", str(scn)]) == 0
    src = scn
    if cmd == "replay":
        src = tmp_path / "m.mcap"
        from fleet.recording import Recorder

        with Recorder(src) as rec:
            rec.write("/log", "foxglove.Log", encode("foxglove.Log", {"timestamp": {"sec": 0, "nsec": 0}, "level": 2, "message": "x", "name": "t", "file": "", "line": 0}), 1)
    capsys.readouterr()
    rc = main([cmd, str(src), "--foxglove", "localhost:99999"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "--foxglove localhost:99999: expected [HOST:]PORT with a port in 0..65535" in err
