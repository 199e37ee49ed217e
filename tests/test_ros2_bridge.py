"""fleet robot --ros2-robot: missions of robot agents bridged to stand-in Nav2 robots
(harness/nav2_standin.py: goal_pose in, amcl_pose out, rmw_zenoh wire format only),
every one a real process: the base station, the bridged agents, the stand-ins, and a
Zenoh router for the ROS 2 side in this process. Every goal is visited, the poses the
log holds are the stand-ins' own; a robot whose pose stops for a lease is lost and its
goals go to the others, as for any robot process that dies."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
import zenoh

from fleet.transport import TransportConfig, free_port
from fleet_tools.logdata import read_mission_log
from harness.procs import reap, wait_listening

ROOT = Path(__file__).resolve().parents[1]
PACE = 4.0  # simulated s per wall s: the stand-ins drive at PACE x the plan's 1 m/s, and more
SCENARIO = {
    "version": 1,
    "name": "bridge",
    "map": {"width": 20.0, "height": 12.0, "resolution": 0.25, "walls": [[[10.0, 0.0], [10.0, 4.0]], [[10.0, 8.0], [10.0, 12.0]]]},
    "base_station": [3.0, 6.0],
    "goals": [[16.0, 9.0], [16.0, 3.0], [6.0, 10.0]],
    "robots": [[3.5, 6.0], [3.5, 5.0]],
}


def _mission(tmp: Path, silent: dict | None = None):
    """Run the bridged mission; (base station exit, bridge exits, the log, its output,
    how many of r0's poses the ROS 2 side got)."""
    silent = silent or {}
    (tmp / "s.yaml").write_text(yaml.safe_dump(SCENARIO))
    ros_port, port = free_port(), free_port()
    router = zenoh.open(TransportConfig(mode="router", listen=(f"tcp/127.0.0.1:{ros_port}",)).zenoh_config())
    ros_router = f"tcp/127.0.0.1:{ros_port}"
    seen: list[str] = []  # r0 runs with --ros2 too: its own pose, published as a ROS 2 topic
    sub = router.declare_subscriber("0/fleet/r0/pose/**", lambda s: seen.append(str(s.key_expr)))
    log = tmp / "m.mcap"
    procs = []
    try:
        base = subprocess.Popen([sys.executable, "-m", "fleet", "basestation", str(tmp / "s.yaml"), "-a", "dpa-fmm", "--mission", "bridge", "--log", str(log),
                                 "--mode", "router", "--listen", f"tcp/127.0.0.1:{port}", "--pace", str(PACE), "--quiet", "--timeout", "240"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        procs.append(base)
        wait_listening(port, base, 120)
        bridges = []
        for i, (x, y) in enumerate(SCENARIO["robots"]):
            extra = ["--silent-after", str(silent[i])] if i in silent else []
            procs.append(subprocess.Popen([sys.executable, str(ROOT / "harness" / "nav2_standin.py"), "--namespace", f"/robot{i}", "--start", str(x), str(y),
                                           "--router", ros_router, "--speed", str(PACE * 1.6), "--timeout", "240", *extra]))
            b = subprocess.Popen([sys.executable, "-m", "fleet", "robot", "--id", f"r{i}", "--mission", "bridge", "--mode", "client", "--connect", f"tcp/127.0.0.1:{port}",
                                  "--ros2-robot", f"/robot{i}", "--ros2-router", ros_router, *(["--ros2", "0"] if i == 0 else [])],
                                 stderr=open(tmp / f"r{i}.err", "w"))
            procs.append(b)
            bridges.append(b)
        out, _ = base.communicate(timeout=300)
        codes = []
        for b in bridges:
            try:
                codes.append(b.wait(timeout=30))
            except subprocess.TimeoutExpired:
                codes.append(None)
        out += "".join(f"\n--- r{i} stderr:\n" + (tmp / f"r{i}.err").read_text()[-1500:] for i in range(len(bridges)))
        return base.returncode, codes, read_mission_log(log), out, len(seen)
    finally:
        reap(procs)
        sub.undeclare()
        router.close()


@pytest.mark.slow
def test_bridged_mission_visits_every_goal(tmp_path):
    code, bridges, ml, out, ros2_r0 = _mission(tmp_path)
    assert code == 0, out[-3000:]
    assert bridges == [0, 0]
    assert sorted(v.goal for v in ml.visits) == [0, 1, 2]
    assert not ml.lost
    logged_r0 = sum(1 for m in ml.messages if m.topic == "fleet/bridge/robot/r0/pose")
    assert ros2_r0 == logged_r0 > 0  # fleet robot --ros2: every pose it sent, on ROS 2 too
    # the poses logged are the stand-ins' (the plan's within the tolerance, never equal all along)
    for i in range(2):
        poses = [m.obj for m in ml.messages if m.topic == f"fleet/bridge/robot/r{i}/pose"]
        assert len(poses) > 5
        with_trail = [p for p in poses if p["trail"]]
        real = np.array([[p["pose"]["position"]["x"], p["pose"]["position"]["y"]] for p in with_trail])
        plan = np.array([p["trail"][-1][1:] for p in with_trail])  # the plan's position at the tick
        gap = np.hypot(*(real - plan).T)
        # at a tick the robot is within the tolerance (0.5 m) of the plan at or after the
        # tick's time, and at most the lookahead (1 s at 1 m/s) ahead of it
        assert gap.max() <= 0.5 + 1.0 + 1e-6, f"r{i}: {gap.max():.2f} m from its plan"
        assert gap.max() > 1e-3, f"r{i}: its poses are the plan's, not the robot's"
        assert np.hypot(*(real[-1] - real[0])) > 2.0, f"r{i} did not move"


@pytest.mark.slow
def test_a_robot_whose_pose_stops_is_lost(tmp_path):
    code, bridges, ml, out, _ = _mission(tmp_path, silent={1: 3.0})
    assert bridges[1] == 6, bridges  # the bridge gave up on its robot
    assert 1 in ml.lost, out[-3000:]
    assert code in (0, 5), out[-3000:]
    assert any(e.type == "robot_lost" and e.robot == 1 for e in ml.events)
    if code == 0:
        assert sorted(v.goal for v in ml.visits) == [0, 1, 2]
