"""A mission log as a rosbag2 bag: MCAP storage, ``metadata.yaml``, CDR messages with
their definitions and RIHS01 type hashes inside (``fleet export LOG --rosbag2 DIR``).

The messages are the translated view of :mod:`fleet.ros2.view` (topics, types and
frames there), fed every message of the log in file order, as the base station
recorded them; a damaged log is read up to the damage (:func:`fleet_tools.logdata.read_mission_log`
salvages it), so the bag holds everything whole in it. Every robot pose of the log
goes in (``/fleet/<r>/pose``, one ``PoseStamped`` per logged pose, with ``/tf``).
Timestamps are the mission's simulation time (``sim_time`` [s] from the start): the
bag starts near 0 ns, and ``ros2 bag play --clock`` replays it on that clock (the bag
also carries the mission's own ``/clock``). Written by ``rosbags`` (its rosbag2 writer
with the mcap storage plugin and its CDR serializer); all or nothing (a temporary
writer's folder is removed when the export fails).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import msgspec

from fleet.errors import FleetError
from fleet.messages import MessageError, parse_key
from fleet.ros2 import types as rt
from fleet.ros2.view import ROS2_VIEW_VERSION, Ros2View

from .logdata import MissionLog

__all__ = ["export_rosbag2", "Rosbag2Error"]


class Rosbag2Error(FleetError):
    """The bag cannot be written there."""


def _key(topic: str, pfx: str) -> tuple[str, str | None] | None:
    """(kind, robot) of a log topic of the mission (prefix ``pfx``), None if it has no ROS 2 topic."""
    if not topic.startswith(pfx):
        return None
    try:
        _, kind, robot = parse_key(topic)
    except MessageError:
        return None
    return kind, robot


def export_rosbag2(ml: MissionLog, out) -> dict:
    """Write ``ml`` as a rosbag2 bag (MCAP storage) in the new folder ``out``. Returns
    counts: ``messages`` written, ``by_topic``, ``skipped`` (log messages of no ROS 2
    topic), ``invalid`` (messages that could not be translated: a damaged or hand-made
    message; the rest goes in)."""
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

    out = Path(out)
    if out.exists():
        raise Rosbag2Error(f"{out}: exists already (the bag is a new folder; remove it or choose another)")
    if not out.parent.is_dir():
        raise Rosbag2Error(f"{out}: folder {out.parent} does not exist")
    view = Ros2View()
    ts = rt.typestore()
    conns: dict[str, object] = {}
    counts: dict[str, int] = {}
    stats = {"messages": 0, "skipped": 0, "invalid": 0}
    pfx = f"fleet/{ml.mission}/"
    now = 0.0
    t_last, t_ns = math.nan, 0
    serialize = ts.serialize_cdr
    decode = msgspec.json.decode  # (4 x json.loads on these messages; the same objects)
    try:
        writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        try:
            writer.set_custom_data("fleet.mission", ml.mission)
            writer.set_custom_data("fleet.algorithm", ml.algorithm)
            writer.set_custom_data("fleet.time", "simulation time [s] from the mission start")
            writer.set_custom_data("fleet.ros2_view", str(ROS2_VIEW_VERSION))
            keys: dict[str, tuple[str, str | None] | None] = {"/log": ("log", None)}  # topic -> (kind, robot), None: no ROS 2 topic
            for m in ml.messages:
                topic = m.topic
                try:
                    key = keys[topic]  # (a log has a few topics per robot: each parsed once)
                except KeyError:
                    key = keys[topic] = _key(topic, pfx)
                if key is None:
                    stats["skipped"] += 1
                    continue
                kind, robot = key
                try:
                    outs = view.message(kind, robot, decode(m.data), now)
                except (msgspec.DecodeError, ValueError, KeyError, TypeError, IndexError, AttributeError, FleetError):
                    stats["invalid"] += 1
                    continue
                if kind == "clock" and outs:
                    now = outs[0].t
                if not outs:
                    stats["skipped"] += 1
                for o in outs:
                    conn = conns.get(o.topic)
                    if conn is None:
                        # (definitions and hashes computed once per type, not per topic)
                        conn = conns[o.topic] = writer.add_connection(o.topic, o.msgtype, msgdef=rt.msgdef(o.msgtype), rihs01=rt.type_hash(o.msgtype))
                        counts[o.topic] = 0
                    if o.t != t_last:  # (a tick's messages share their time)
                        t_last, t_ns = o.t, int(round(o.t * 1e9))
                    writer.write(conn, t_ns, serialize(o.msg, o.msgtype))
                    counts[o.topic] += 1
                stats["messages"] += len(outs)
        finally:
            writer.close()
    except (OSError, WriterError) as e:
        shutil.rmtree(out, ignore_errors=True)
        raise Rosbag2Error(f"{out}: cannot write the bag: {e}") from None
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    return {**stats, "by_topic": dict(sorted(counts.items()))}
