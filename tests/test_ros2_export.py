"""fleet export --rosbag2: a recorded mission (real processes) as a rosbag2 bag, read
back with rosbags' AnyReader and with mcap-ros2-support's decoder (two independent CDR
decoders), every pose compared with the log's own JSON; a damaged log exports up to
the damage; the message types carry their definitions and RIHS01 hashes."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import breakup_chunk
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader

from fleet.generate import random_office
from fleet.scenario import scenario_to_dict
from fleet_tools.cli import main

SEED = 11

# One worker for the whole module under pytest-xdist: its mission (a fixture) runs once.
pytestmark = pytest.mark.xdist_group("test_ros2_export")


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def _json_poses(path: Path) -> dict[str, list[tuple[float, float, float]]]:
    """robot -> [(sim_time, x, y)] of every whole pose message in the log, read with
    mcap's own reader (not through tools.logdata), up to any damage."""
    out: dict[str, list] = {}
    topics: dict[int, str] = {}

    def take(rec) -> None:
        if isinstance(rec, Channel):
            topics[rec.id] = rec.topic
        elif isinstance(rec, Message):
            parts = topics[rec.channel_id].split("/")
            if len(parts) == 5 and parts[2] == "robot" and parts[4] == "pose":
                o = json.loads(rec.data)
                out.setdefault(parts[3], []).append((o["sim_time"], o["pose"]["position"]["x"], o["pose"]["position"]["y"]))

    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f).records:
                if isinstance(rec, Chunk):
                    for r in breakup_chunk(rec):
                        take(r)
                else:
                    take(rec)
        except Exception:  # the damage (a truncated record): what came before it counts
            pass
    return out


@pytest.fixture(scope="module")
def mission(tmp_path_factory):
    d = tmp_path_factory.mktemp("ros2")
    scn = random_office(4, SEED)
    sd = scenario_to_dict(scn)
    (d / "office.yaml").write_text(yaml.safe_dump(sd))
    rc, out, err = _run(["mission", d / "office.yaml", "-a", "dp-fmm", "--log", d / "m.mcap"])
    assert rc == 0, (out[-2000:], err[-2000:])
    return {"dir": d, "log": d / "m.mcap", "scn": scn}


def _bag_poses_rosbags(bag: Path):
    from rosbags.highlevel import AnyReader

    from fleet.ros2.types import typestore

    poses: dict[str, list] = {}
    n = 0
    with AnyReader([bag], default_typestore=typestore()) as reader:
        conns = {c.topic: c for c in reader.connections}
        for conn, t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)  # every message decodes
            n += 1
            if conn.topic.endswith("/pose"):
                robot = conn.topic.split("/")[2]
                st = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                assert t == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec  # bag time = sim time
                assert msg.header.frame_id == "map"
                poses.setdefault(robot, []).append((st, msg.pose.position.x, msg.pose.position.y))
    return poses, n, conns


def _bag_poses_mcap_ros2(bag: Path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (mcap_file,) = bag.glob("*.mcap")
    poses: dict[str, list] = {}
    n = 0
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _message, msg in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            n += 1
            if channel.topic.endswith("/pose"):
                st = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                poses.setdefault(channel.topic.split("/")[2], []).append((st, msg.pose.position.x, msg.pose.position.y))
    return poses, n


def _same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for r in a:
        x, y = np.array(sorted(a[r]), float), np.array(sorted(b[r]), float)
        assert x.shape == y.shape, f"{r}: {len(x)} poses in the bag, {len(y)} in the log"
        assert np.allclose(x, y, atol=1e-9, rtol=0), r


@pytest.mark.slow
def test_bag_round_trip_every_pose_both_decoders(mission, tmp_path):
    bag = tmp_path / "bag"
    rc, out, err = _run(["export", mission["log"], "--rosbag2", bag])
    assert rc == 0, err
    assert (bag / "metadata.yaml").exists()
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    logged = _json_poses(mission["log"])
    assert len(logged) == len(mission["scn"].robots) and all(len(v) > 10 for v in logged.values())
    poses, n, conns = _bag_poses_rosbags(bag)
    _same(poses, logged)
    assert n == meta["message_count"]
    poses2, n2 = _bag_poses_mcap_ros2(bag)
    _same(poses2, logged)
    assert n2 == n
    # The types: standard ones where one fits, ours with its definition in the bag
    want = {"/map": "nav_msgs/msg/OccupancyGrid", "/tf": "tf2_msgs/msg/TFMessage", "/rosout": "rcl_interfaces/msg/Log",
            "/fleet/map_markers": "visualization_msgs/msg/MarkerArray", "/fleet/links": "visualization_msgs/msg/MarkerArray",
            "/fleet/r0/pose": "geometry_msgs/msg/PoseStamped", "/fleet/r0/path": "nav_msgs/msg/Path", "/fleet/r0/rss": "fleet_msgs/msg/RssReport"}
    for topic, typ in want.items():
        assert conns[topic].msgtype == typ, topic
    assert "float64[] rss_dbm" in conns["/fleet/r0/rss"].msgdef.data
    # the hashes stored are those of the definitions stored (REP 2011), recomputed from
    # the bag's own text by a fresh type store
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    fresh = get_typestore(Stores.EMPTY)
    for c in conns.values():
        fresh.register(get_types_from_msg(c.msgdef.data, c.msgtype) | _subtypes(c.msgdef.data))
    for c in conns.values():
        assert fresh.hash_rihs01(c.msgtype) == c.digest, c.topic


def _subtypes(text: str) -> dict:
    from rosbags.typesys import get_types_from_msg

    out: dict = {}
    for block in text.split("=" * 80 + "\n")[1:]:
        head, _, body = block.partition("\n")
        assert head.startswith("MSG: ")
        name = head[5:].strip()
        pkg, typ = name.split("/")[0], name.split("/")[-1]
        out.update(get_types_from_msg(body, f"{pkg}/msg/{typ}"))
    return out


@pytest.mark.slow
def test_map_and_markers_say_what_the_scenario_says(mission, tmp_path):
    from rosbags.highlevel import AnyReader

    from fleet.ros2.types import typestore
    from fleet.scenario import build_grid

    bag = tmp_path / "bag"
    assert _run(["export", mission["log"], "--rosbag2", bag])[0] == 0
    grid = build_grid(mission["scn"].map)
    with AnyReader([bag], default_typestore=typestore()) as reader:
        got = {}
        for conn, _, raw in reader.messages(connections=[c for c in reader.connections if c.topic in ("/map", "/fleet/map_markers", "/tf")]):
            got.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    (occ,) = got["/map"]
    assert (occ.info.width, occ.info.height) == (grid.shape[1], grid.shape[0]) and occ.info.resolution == pytest.approx(grid.resolution)
    assert np.array_equal(np.asarray(occ.data).reshape(grid.shape) == 100, grid.walls)
    first = {m.ns: m for m in got["/fleet/map_markers"][0].markers}
    assert len(first["goals"].points) == len(mission["scn"].goals)
    assert len(first["walls"].points) + len(first["glass"].points) == 2 * len(mission["scn"].map.walls)
    last = {m.ns: m for m in got["/fleet/map_markers"][-1].markers}
    assert len(last["goals_reached"].points) == len(mission["scn"].goals)  # every goal reached, shown grey
    frames = {t.child_frame_id for m in got["/tf"] for t in m.transforms}
    assert frames == {f"r{i}" for i in range(len(mission["scn"].robots))}


@pytest.mark.slow
def test_damaged_log_exports_up_to_the_damage(mission, tmp_path):
    cut = tmp_path / "cut.mcap"
    data = mission["log"].read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    bag = tmp_path / "bag"
    rc, out, err = _run(["export", cut, "--rosbag2", bag])
    assert rc == 0, err
    assert "damaged" in out
    logged = _json_poses(cut)
    poses, _, _ = _bag_poses_rosbags(bag)
    _same(poses, logged)
    full = _json_poses(mission["log"])
    assert sum(map(len, logged.values())) < sum(map(len, full.values()))


def test_bad_arguments_exit_2_and_name_the_item(tmp_path):
    (tmp_path / "there").mkdir()
    rc, _, err = _run(["export", tmp_path / "none.mcap", "--rosbag2", tmp_path / "bag"])
    assert rc == 2 and "none.mcap" in err
    rc, _, err = _run(["export", tmp_path / "none.mcap", "--rosbag2", tmp_path / "there"])
    assert rc == 2 and "there" in err and "exists" in err
    rc, _, err = _run(["export", tmp_path / "none.mcap"])
    assert rc == 2 and "--rosbag2" in err
    assert not (tmp_path / "bag").exists()
