"""--ros2: the mission's ROS 2 view in rmw_zenoh's wire format, checked by a subscriber
that follows the rmw_zenoh design (docs/design.md and rmw_zenoh_cpp/src/detail of
ros2/rmw_zenoh) on its own: it parses the keys itself, decodes the CDR with
mcap-ros2-support's decoder (not rosbags, which encodes), recomputes each type hash
with zenoh-ros2-sdk's own REP 2011 code (not rosbags, which computed it), checks each
attachment's bytes and that every publisher holds a liveliness token whose hash is
its gid. Real Zenoh sessions (a router, the publisher, the subscriber) on loopback."""

from __future__ import annotations

import contextlib
import json
import queue
import re
import struct
import time
from pathlib import Path

import pytest
import xxhash
import zenoh

from fleet.ros2 import types as rt
from fleet.ros2.rmw_zenoh import Ros2Config, Ros2Live, attachment, parse_attachment, qos_key, topic_key
from fleet.transport import TransportConfig, free_port

DATA = Path(__file__).parent / "data" / "mission-message-v1.mcap"
_DDS = re.compile(r"^([A-Za-z0-9_]+)::msg::dds_::([A-Za-z0-9_]+)_$")
_HASH = re.compile(r"^RIHS01_[0-9a-f]{64}$")


def _session(mode: str, **kw):
    return zenoh.open(TransportConfig(mode=mode, **kw).zenoh_config())


@contextlib.contextmanager
def _ros2_peer(data_key: str, with_tokens: bool = True):
    """A router on a free loopback port and a subscriber peer on it: yields (port, data
    queue of (key, payload, attachment), token queue of (kind, key)); closes all."""
    port = free_port()
    router = _session("router", listen=(f"tcp/127.0.0.1:{port}",))
    sub = _session("peer", connect=(f"tcp/127.0.0.1:{port}",))
    samples: queue.Queue = queue.Queue()
    tokens: queue.Queue = queue.Queue()
    decls = [sub.declare_subscriber(data_key, lambda s: samples.put((str(s.key_expr), bytes(s.payload.to_bytes()), None if s.attachment is None else bytes(s.attachment.to_bytes()))))]
    if with_tokens:
        decls.append(sub.liveliness().declare_subscriber("@ros2_lv/0/**", lambda s: tokens.put((str(s.kind), str(s.key_expr))), history=True))
    try:
        yield port, samples, tokens
        time.sleep(0.5)  # the last samples on their way
    finally:
        for d in decls:
            d.undeclare()
        sub.close()
        router.close()


def _drain(q: queue.Queue) -> list:
    out = []
    while not q.empty():
        out.append(q.get())
    return out


def _definitions(msgtype: str) -> tuple[str, dict[str, str]]:
    """(own text, {dependency type: text}) of a type's ros2msg definition as a bag stores it."""
    blocks = rt.msgdef(msgtype).split("=" * 80 + "\n")
    deps = {}
    for b in blocks[1:]:
        head, _, body = b.partition("\n")
        pkg, name = head[len("MSG: "):].strip().split("/")[0], head.strip().split("/")[-1]
        deps[f"{pkg}/msg/{name}"] = body
    return blocks[0], deps


def _decoder(msgtype: str):
    from mcap_ros2._dynamic import generate_dynamic

    return generate_dynamic(msgtype.replace("/msg/", "/"), rt.msgdef(msgtype))[msgtype.replace("/msg/", "/")]


def test_format_pieces_follow_the_design():
    # rclcpp's default QoS (reliable, volatile, keep last 10): only the depth differs from rmw_zenoh's
    assert qos_key() == "::,10:,:,:,,"
    assert qos_key(reliability=2, durability=1, depth=42) == "2:1:,:,:,:,,"
    assert topic_key(3, "/fleet/r0/pose", "geometry_msgs/msg/PoseStamped").startswith("3/fleet/r0/pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_")
    g = bytes(range(16))
    a = attachment(7, 123456789, g)
    assert a == struct.pack("<q", 7) + struct.pack("<q", 123456789) + bytes([16]) + g
    assert parse_attachment(a) == (7, 123456789, g)
    with pytest.raises(ValueError):
        parse_attachment(a[:-1])
    # a type hash is REP 2011's: the one ROS 2 Jazzy gives std_msgs/msg/String
    assert rt.type_hash("std_msgs/msg/String") == "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"


@pytest.mark.slow
def test_live_topics_decode_independently_with_tokens_and_attachments():
    from zenoh_ros2_sdk.utils import compute_type_hash_from_msg

    from fleet.recording import read_log

    log = read_log(DATA)
    sent_poses = {}
    with _ros2_peer("0/**") as (port, samples, tokens):
        with Ros2Live(Ros2Config(0, f"tcp/127.0.0.1:{port}"), "fleet_test") as live:
            node = live.node.token
            seen: set[str] = set()
            deadline = time.monotonic() + 20
            while node not in seen and time.monotonic() < deadline:  # start-up handshake: the node's token came
                try:
                    seen.add(tokens.get(timeout=0.2)[1])
                except queue.Empty:
                    pass
            assert node in seen, "the node's liveliness token never arrived"
            t0 = time.time_ns()
            for m in log.messages:
                live.write(m.topic, m.schema_name, m.data, m.log_time_ns)
                parts = m.topic.split("/")
                if len(parts) == 5 and parts[4] == "pose":
                    o = json.loads(m.data)
                    sent_poses.setdefault(parts[3], []).append((o["sim_time"], o["pose"]["position"]["x"], o["pose"]["position"]["y"]))
            deadline = time.monotonic() + 30
            while live._queue.qsize() and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(1.0)
            assert live.dropped == 0 and live.invalid == 0
        # counted once the view is closed: its thread repeats the latched map and markers
        # every 2 s, so a count taken while it runs can miss a repeat the peer then gets
        published = live.node.published
        deadline = time.monotonic() + 10
        while samples.qsize() < published and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)  # (anything past the count would arrive now)
    got = _drain(samples)
    toks = _drain(tokens)
    assert len(got) == published > 100
    # -- liveliness: the node, and one publisher token per data key (parsed as the design says)
    pubs = {}
    for kind, key in toks:
        p = key.split("/")
        assert p[0] == "@ros2_lv" and p[1] == "0" and all(p), key
        if p[5] == "NN":
            assert len(p) == 9 and p[3] == p[4] and p[6] == "%" and p[7] == "%" and p[8] == "fleet_test"
        elif kind == "PUT" or kind == "SampleKind.PUT":
            assert p[5] == "MP" and len(p) == 13, key
            topic, dds, h, qos = p[9].replace("%", "/"), p[10], p[11], p[12]
            assert qos == "::,10:,:,:,,"
            pubs[(topic, dds, h)] = key
    by_key: dict[str, list] = {}
    for key, payload, att in got:
        by_key.setdefault(key, []).append((payload, att))
    poses: dict[str, list] = {}
    for key, items in by_key.items():
        p = key.split("/")
        assert p[0] == "0"
        topic, dds, h = "/" + "/".join(p[1:-2]), p[-2], p[-1]
        m = _DDS.match(dds)
        assert m and _HASH.match(h), key
        msgtype = f"{m.group(1)}/msg/{m.group(2)}"
        own, deps = _definitions(msgtype)
        assert compute_type_hash_from_msg(msgtype, own, deps) == h, f"{msgtype}: the key's hash is not REP 2011's"
        tok = pubs.get((topic, dds, h))
        assert tok is not None, f"no publisher token for {key}"
        gid = xxhash.xxh3_128_intdigest(tok.encode()).to_bytes(16, "little")  # low 64 bits first, each little endian
        decode = _decoder(msgtype)
        for k, (payload, att) in enumerate(items):
            assert att is not None and len(att) == 33 and att[16] == 16
            seq, ts = struct.unpack_from("<qq", att)
            assert seq == k + 1 and t0 - 10**9 <= ts <= time.time_ns()
            assert att[17:] == gid
            assert payload[:2] == b"\x00\x01"  # CDR little endian encapsulation
            msg = decode(payload)
            if topic.endswith("/pose"):
                st = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                poses.setdefault(topic.split("/")[2], []).append((round(st, 6), msg.pose.position.x, msg.pose.position.y))
    assert {t for t, _, _ in pubs} >= {"/map", "/tf", "/rosout", "/clock", "/fleet/map_markers", "/fleet/r0/pose", "/fleet/r0/rss", "/fleet/r0/path"}
    assert sorted(poses) == sorted(sent_poses)
    for r in poses:
        assert poses[r] == [(round(t, 6), x, y) for t, x, y in sent_poses[r]], r


@pytest.mark.slow
def test_fleet_mission_ros2_shows_every_robot(tmp_path):
    """fleet mission --ros2 (real processes): a ROS 2 peer on the router sees the base
    station's node, every robot's pose topic, and as many poses as the log holds."""
    import subprocess
    import sys

    import yaml

    from fleet.generate import random_office
    from fleet.scenario import scenario_to_dict

    scn = random_office(3, 5)
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(scenario_to_dict(scn)))
    hash_ = rt.type_hash("geometry_msgs/msg/PoseStamped")
    with _ros2_peer(f"0/fleet/*/pose/geometry_msgs::msg::dds_::PoseStamped_/{hash_}") as (port, poses, tokens):
        p = subprocess.run([sys.executable, "-m", "fleet", "mission", str(tmp_path / "s.yaml"), "-a", "dp-fmm", "--log", str(tmp_path / "m.mcap"),
                            "--ros2", "--ros2-router", f"tcp/127.0.0.1:{port}"], capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, (p.stdout[-2000:], p.stderr[-2000:])
        assert "ROS 2 view of the mission" in p.stdout
    toks = [key for _, key in _drain(tokens)]
    assert any(t.split("/")[5] == "NN" and t.split("/")[8] == "fleet_base" for t in toks)
    decode = _decoder("geometry_msgs/msg/PoseStamped")
    got: dict[str, int] = {}
    for key, payload, _ in _drain(poses):
        decode(payload)
        r = key.split("/")[2]
        got[r] = got.get(r, 0) + 1
    logged = {}
    from fleet.recording import read_log

    for m in read_log(tmp_path / "m.mcap").messages:
        parts = m.topic.split("/")
        if len(parts) == 5 and parts[4] == "pose":
            logged[parts[3]] = logged.get(parts[3], 0) + 1
    assert got == logged and len(got) == len(scn.robots)


@pytest.mark.slow
def test_fleet_replay_ros2_publishes_every_pose(tmp_path):
    from fleet.recording import read_log
    from fleet_tools.cli import main

    with _ros2_peer("0/fleet/*/pose/**", with_tokens=False) as (port, poses, _):
        assert main(["replay", str(DATA), "--ros2", "--ros2-router", f"tcp/127.0.0.1:{port}", "--speed", "max"]) == 0
    logged = sum(1 for m in read_log(DATA).messages if m.topic.endswith("/pose"))
    assert poses.qsize() == logged > 0


def test_bad_ros2_options_exit_2(tmp_path):
    from fleet_tools.cli import main

    assert main(["replay", str(DATA), "--ros2", "300"]) == 2
    assert main(["replay", str(DATA), "--ros2-router", "tcp/127.0.0.1:1"]) == 2


@pytest.mark.slow
def test_zenoh_ros2_sdk_lists_the_topics_with_their_types():
    """A second, independent peer: zenoh-ros2-sdk's `ros2 topic list --show-types`
    (it discovers topics from the liveliness tokens alone)."""
    from zenoh_ros2_sdk import get_topic_names_and_types

    from fleet.recording import read_log

    want = {"/clock": "rosgraph_msgs/msg/Clock", "/map": "nav_msgs/msg/OccupancyGrid", "/tf": "tf2_msgs/msg/TFMessage", "/rosout": "rcl_interfaces/msg/Log",
            "/fleet/map_markers": "visualization_msgs/msg/MarkerArray", "/fleet/r0/pose": "geometry_msgs/msg/PoseStamped",
            "/fleet/r0/path": "nav_msgs/msg/Path", "/fleet/r0/rss": "fleet_msgs/msg/RssReport"}
    port = free_port()
    router = _session("router", listen=(f"tcp/127.0.0.1:{port}",))
    try:
        with Ros2Live(Ros2Config(0, f"tcp/127.0.0.1:{port}"), "fleet_test") as live:
            for m in read_log(DATA).messages[:300]:
                live.write(m.topic, m.schema_name, m.data, m.log_time_ns)
            deadline = time.monotonic() + 20
            while live._queue.qsize() and time.monotonic() < deadline:
                time.sleep(0.05)
            # (a discovery is a liveliness query from a fresh session: on a loaded machine
            # one may end before every reply came, as `ros2 topic list` can; ask again)
            deadline = time.monotonic() + 30
            while True:
                topics = dict(get_topic_names_and_types(domain_id=0, router_ip="127.0.0.1", router_port=port, timeout=2.0))
                if set(want) <= set(topics) or time.monotonic() > deadline:
                    break
            assert get_topic_names_and_types(domain_id=1, router_ip="127.0.0.1", router_port=port, timeout=1.0) == []  # another domain sees none
    finally:
        router.close()
    for topic, typ in want.items():
        assert topics.get(topic) == [typ], (topic, topics.get(topic))
