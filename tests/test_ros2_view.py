"""fleet.ros2.view, the pure translation: seeded random mission messages in, ROS 2
messages out, each checked against what it was made from (and through a CDR round trip,
so every message built is one rosbags can serialize)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.generate import random_office
from fleet.messages import wall_message
from fleet.ros2 import types as rt
from fleet.ros2.view import Ros2View
from fleet.scenario import build_grid, scenario_message_fields
from fleet.walls import Wall


def _roundtrip(outs):
    for o in outs:
        back = rt.deserialize(rt.serialize(o.msg, o.msgtype), o.msgtype)
        assert type(back).__name__ == type(o.msg).__name__
    return outs


def _pose(rng, robot: str, t: float) -> dict:
    x, y, yaw = rng.uniform(0, 50), rng.uniform(0, 40), rng.uniform(-math.pi, math.pi)
    return {"timestamp": {"sec": int(t), "nsec": 0}, "frame_id": "map",
            "pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}},
            "mission": "m", "robot": robot, "tick": int(t * 2), "sim_time": t, "state": "moving", "trail": [[t, x, y]]}


@pytest.mark.parametrize("seed", range(5))
def test_pose_is_a_pose_stamped_and_a_transform(seed):
    rng = np.random.default_rng(seed)
    v = Ros2View()
    for k in range(20):
        robot, t = f"r{rng.integers(0, 30)}", k * 0.5
        d = _pose(rng, robot, t)
        ps, tf = _roundtrip(v.message("pose", robot, d))
        assert (ps.topic, ps.msgtype, tf.topic) == (f"/fleet/{robot}/pose", "geometry_msgs/msg/PoseStamped", "/tf")
        p, q = d["pose"]["position"], d["pose"]["orientation"]
        assert (ps.msg.pose.position.x, ps.msg.pose.position.y) == (p["x"], p["y"])
        assert ps.msg.header.stamp.sec + ps.msg.header.stamp.nanosec * 1e-9 == pytest.approx(t, abs=1e-9)
        (tr,) = tf.msg.transforms
        assert (tr.header.frame_id, tr.child_frame_id) == ("map", robot)
        assert (tr.transform.translation.x, tr.transform.translation.y, tr.transform.rotation.z, tr.transform.rotation.w) == (p["x"], p["y"], q["z"], q["w"])


@pytest.mark.parametrize("seed", range(5))
def test_rss_report_keeps_every_measurement_and_links_are_those_above_gamma_once(seed):
    rng = np.random.default_rng(seed)
    v = Ros2View()
    n = 6
    pos = rng.uniform(0, 40, (n, 2))
    base = (20.0, 20.0)
    sent = {}
    for i in range(n):
        peers = ["base"] + [f"r{j}" for j in range(n) if j != i]
        ms = [{"peer": p, "position": list(base if p == "base" else pos[int(p[1:])]), "rss_dbm": float(rng.uniform(-90, -50))} for p in peers]
        d = {"mission": "m", "robot": f"r{i}", "tick": 3, "sim_time": 1.5, "position": list(pos[i]), "measurements": ms}
        (o,) = _roundtrip(v.message("rss", f"r{i}", d))
        assert o.topic == f"/fleet/r{i}/rss" and o.msgtype == rt.RSS_REPORT
        assert list(o.msg.peers) == [-1 if p == "base" else int(p[1:]) for p in peers]
        assert np.array_equal(o.msg.rss_dbm, [m["rss_dbm"] for m in ms])
        assert np.array_equal(np.c_[o.msg.peer_x, o.msg.peer_y], [m["position"] for m in ms])
        sent[i] = ms
    clock, links = _roundtrip(v.message("clock", None, {"sim_time": 1.5, "tick": 3, "dt": 0.5, "stop": False}))
    assert clock.topic == "/clock" and links.topic == "/fleet/links"
    (marker,) = links.msg.markers
    pts = [(p.x, p.y) for p in marker.points]
    segs = {tuple(sorted([pts[k], pts[k + 1]])) for k in range(0, len(pts), 2)}
    want = set()
    for i, ms in sent.items():
        for m in ms:
            j = -1 if m["peer"] == "base" else int(m["peer"][1:])
            if m["rss_dbm"] >= v.gamma and j < i:  # each pair once: from the higher-numbered end
                want.add(tuple(sorted([tuple(pos[i]), tuple(m["position"])])))
    assert segs == want and len(pts) == 2 * len(want)


@pytest.mark.parametrize("seed", range(3))
def test_hot_paths_equal_messages_built_by_field_name(seed):
    """The view builds poses, transforms, RSS reports and the clock with positional fields
    (for the export's speed): their CDR bytes are those of the same messages built by
    field name, every field distinct, so a field given in the wrong place shows."""
    rng = np.random.default_rng(seed)
    v = Ros2View()
    ser, mk = rt.serialize, rt.make
    for k in range(10):
        robot, t = f"r{rng.integers(0, 30)}", float(rng.uniform(0, 500))
        x, y, z = rng.uniform(-50, 50, 3)
        qx, qy, qz, qw = rng.normal(size=4)
        d = {"pose": {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}, "sim_time": t}
        ps, tf = v.message("pose", robot, d)
        header = mk("std_msgs/msg/Header", stamp=rt.stamp(t), frame_id="map")
        pose = mk("geometry_msgs/msg/Pose", position=mk("geometry_msgs/msg/Point", x=x, y=y, z=z),
                  orientation=mk("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw))
        want_tf = mk("tf2_msgs/msg/TFMessage", transforms=[mk(
            "geometry_msgs/msg/TransformStamped", header=header, child_frame_id=robot,
            transform=mk("geometry_msgs/msg/Transform", translation=mk("geometry_msgs/msg/Vector3", x=x, y=y, z=z), rotation=pose.orientation))])
        assert ser(ps.msg, ps.msgtype) == ser(mk(ps.msgtype, header=header, pose=pose), ps.msgtype)
        assert ser(tf.msg, tf.msgtype) == ser(want_tf, tf.msgtype)
        n = int(rng.integers(0, 6))
        ms = [{"peer": "base" if j == 0 else f"r{j}", "position": list(rng.uniform(0, 40, 2)), "rss_dbm": float(rng.uniform(-90, -50))} for j in range(n)]
        (o,) = v.message("rss", robot, {"mission": "m", "robot": robot, "tick": k, "sim_time": t, "position": [x, y], "measurements": ms})
        want = mk(rt.RSS_REPORT, header=header, mission="m", robot=robot, tick=k, position=mk("geometry_msgs/msg/Point", x=x, y=y),
                  peers=np.array([-1 if m["peer"] == "base" else int(m["peer"][1:]) for m in ms], np.int16),
                  peer_x=np.array([m["position"][0] for m in ms], float), peer_y=np.array([m["position"][1] for m in ms], float),
                  rss_dbm=np.array([m["rss_dbm"] for m in ms], float))
        assert ser(o.msg, o.msgtype) == ser(want, o.msgtype)
        clock = v.message("clock", None, {"sim_time": t})[0]
        assert ser(clock.msg, clock.msgtype) == ser(mk(clock.msgtype, clock=rt.stamp(t)), clock.msgtype)


def test_scenario_map_markers_obstacles_and_reached_goals():
    scn = random_office(5, 3)
    obj = scenario_message_fields(scn)
    v = Ros2View()
    grid_out, markers = _roundtrip(v.message("scenario", None, obj))
    grid = build_grid(scn.map)
    assert (grid_out.msg.info.width, grid_out.msg.info.height) == (grid.shape[1], grid.shape[0])
    assert np.array_equal(np.asarray(grid_out.msg.data).reshape(grid.shape) == 100, grid.walls)
    ns = {m.ns: m for m in markers.msg.markers}
    assert len(ns["goals"].points) == 5 and not ns["obstacles"].points
    assert (ns["base_station"].pose.position.x, ns["base_station"].pose.position.y) == tuple(map(float, scn.base_station))
    w = Wall((1.0, 1.0), (3.0, 1.0), "glass", 0.1)
    (m2,) = _roundtrip(v.message("obstacle", "r1", {"mission": "m", "robot": "r1", "sim_time": 4.0, "walls": [wall_message(w)]}))
    ob = {m.ns: m for m in m2.msg.markers}["obstacles"]
    assert [(p.x, p.y) for p in ob.points] == [(1.0, 1.0), (3.0, 1.0)]
    assert v.message("obstacle", "r2", {"mission": "m", "robot": "r2", "sim_time": 5.0, "walls": [wall_message(w)]}) == []  # known already
    log, m3 = _roundtrip(v.message("event", None, {"mission": "m", "sim_time": 6.0, "type": "goal_reached", "robot": "r1", "goals": [2], "detail": "goal 2"}))
    assert log.topic == "/rosout" and log.msg.level == 20 and "goal_reached r1 goals [2]" in log.msg.msg
    ns = {m.ns: m for m in m3.msg.markers}
    assert len(ns["goals"].points) == 4 and [(p.x, p.y) for p in ns["goals_reached"].points] == [tuple(map(float, scn.goals[2]))]
    (lost,) = v.message("event", None, {"mission": "m", "sim_time": 7.0, "type": "robot_lost", "robot": "r0", "goals": [], "detail": "r0 lost"})
    assert lost.msg.level == 30  # a warning


def test_messages_without_a_ros2_counterpart_and_damaged_ones():
    v = Ros2View()
    assert v.message("plan", "r0", {"sim_time": 0.0}) == []
    assert v.message("refit", None, {"sim_time": 0.0}) == []
    with pytest.raises(KeyError):
        v.message("pose", "r0", {"sim_time": 1.0})  # no pose in it
