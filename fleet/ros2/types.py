"""The ROS 2 message types of the translated view, from ``rosbags``.

One type store (ROS 2 Jazzy's standard messages, plus ``fleet_msgs/msg/RssReport``, our
one type of our own), and what a ROS 2 peer needs of each type: its CDR bytes, its
message definition text, its RIHS01 type hash (REP 2011, computed by
``rosbags.typesys.Typestore.hash_rihs01`` from the type description, not a table) and
its DDS type name (``geometry_msgs::msg::dds_::PoseStamped_``), which rmw_zenoh puts in
its key expressions. :func:`make` builds a message with every field not given at its
zero value, as a ROS 2 message constructor does.
"""

from __future__ import annotations

from functools import cache, lru_cache
from typing import Any

import numpy as np

__all__ = [
    "RSS_REPORT",
    "RSS_REPORT_MSG",
    "DISTRO",
    "typestore",
    "make",
    "serialize",
    "deserialize",
    "type_hash",
    "msgdef",
    "dds_type_name",
    "stamp",
    "cls",
]

DISTRO = "jazzy"  # the ROS 2 release whose message definitions (and so type hashes) we use
RSS_REPORT = "fleet_msgs/msg/RssReport"
RSS_REPORT_MSG = """\
# The RSS one robot measured at one tick (the mission's fleet.RssReport, flattened).
std_msgs/Header header                # stamp: the tick's sim time; frame_id: map
string mission
string robot                          # r0 .. rN-1
uint32 tick
geometry_msgs/Point position          # the robot's position [m]
int16[] peers                         # per measurement: -1 the base station, k robot rk
float64[] peer_x                      # per measurement: the peer's position [m]
float64[] peer_y
float64[] rss_dbm                     # per measurement: the RSS measured [dBm]
"""


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The type store: ROS 2 Jazzy's types and ``fleet_msgs/msg/RssReport``."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    ts.register(get_types_from_msg(RSS_REPORT_MSG, RSS_REPORT))
    return ts


_NUMPY = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}


def _zero(desc: Any) -> Any:
    kind, rest = desc
    name = getattr(kind, "name", str(kind))
    if name == "BASE":
        typ = rest[0]
        return "" if typ == "string" else (False if typ == "bool" else (0.0 if typ.startswith("float") else 0))
    if name == "NAME":
        return _defaults_msg(rest)
    sub, count = rest
    if sub[0].name == "BASE" and sub[1][0] != "string":
        return np.zeros(count if name == "ARRAY" else 0, _NUMPY[sub[1][0]])
    return [_zero(sub) for _ in range(count)] if name == "ARRAY" else []


@cache
def _defaults(msgtype: str) -> dict[str, Any]:
    # Shared zero values: messages are built, serialized and dropped, never mutated.
    fields = typestore().fielddefs[msgtype][1]
    return {name: _zero(desc) for name, desc in fields}


def _defaults_msg(msgtype: str) -> Any:
    return typestore().types[msgtype](**_defaults(msgtype))


def make(msgtype: str, **fields: Any) -> Any:
    """A ``msgtype`` message (e.g. ``"geometry_msgs/msg/PoseStamped"``) with ``fields``,
    every other field at its zero value. An unknown field raises TypeError."""
    return _classes()[msgtype](**{**_defaults(msgtype), **fields})


@lru_cache(maxsize=1)
def _classes() -> dict[str, Any]:
    return dict(typestore().types)


def cls(msgtype: str) -> Any:
    """The message class of ``msgtype`` (every field must then be given)."""
    return _classes()[msgtype]


def serialize(msg: Any, msgtype: str) -> bytes:
    """CDR bytes of ``msg``, with the 4-byte encapsulation header (little endian)."""
    return bytes(typestore().serialize_cdr(msg, msgtype))


def deserialize(data: bytes, msgtype: str) -> Any:
    return typestore().deserialize_cdr(data, msgtype)


@cache
def type_hash(msgtype: str) -> str:
    """The RIHS01 type hash of ``msgtype`` (``RIHS01_<64 hex>``, REP 2011)."""
    return str(typestore().hash_rihs01(msgtype))


@cache
def msgdef(msgtype: str) -> str:
    """The ``ros2msg`` definition of ``msgtype`` with its dependencies (as rosbag2 stores it)."""
    return str(typestore().generate_msgdef(msgtype, ros_version=2)[0])


def dds_type_name(msgtype: str) -> str:
    """The DDS name of a ROS 2 type: ``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_``."""
    pkg, sub, name = msgtype.split("/")
    return f"{pkg}::{sub}::dds_::{name}_"


def stamp(t: float) -> Any:
    """``builtin_interfaces/msg/Time`` of ``t`` [s] (a sim time, >= 0)."""
    ns = int(round(float(t) * 1e9))
    return _time_class()(*divmod(ns, 1_000_000_000))  # (sec, nanosec)


@lru_cache(maxsize=1)
def _time_class() -> Any:
    return _classes()["builtin_interfaces/msg/Time"]
