"""rmw_zenoh's wire format, and a thin ROS 2 node over a Zenoh session that speaks it.

What a ROS 2 process with ``RMW_IMPLEMENTATION=rmw_zenoh_cpp`` sends and expects, as
ros2/rmw_zenoh implements it (``docs/design.md``; ``rmw_zenoh_cpp/src/detail/``
``liveliness_utils.cpp``, ``attachment_helpers.cpp``, ``rmw_publisher_data.cpp``,
``qos.cpp``), for the zenoh 1.x releases (Jazzy and later):

- data of a topic on ``<domain>/<topic without its leading and trailing '/'>/<DDS type
  name>/<RIHS01 type hash>``, e.g. ``0/fleet/r0/pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_10f3...``
  (:func:`topic_key`); the payload is the CDR message with its 4-byte encapsulation
  header;
- each sample carries an attachment: int64 sequence number (from 1, per publisher),
  int64 source timestamp [ns, system clock], then the 16-byte publisher gid as a
  zenoh-ext sequence (its length, 16, as one LEB128 byte, then the bytes), all little
  endian (:func:`attachment`);
- each node and each publisher / subscription holds a liveliness token
  ``@ros2_lv/<domain>/<session zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/<namespace>/<node name>``
  with, for a publisher or subscription, ``/<topic>/<DDS type>/<type hash>/<qos>``;
  every name has its '/' replaced by '%' (so the root namespace and enclave are ``%``
  and ``/fleet/r0/pose`` is ``%fleet%r0%pose``); a node's entity id is its node id; ids
  count from 0 per session (:func:`node_token`, :func:`entity_token`);
- the QoS part lists reliability, durability, history,depth, deadline sec,nsec,
  lifespan sec,nsec, liveliness kind,sec,nsec, each empty where it is rmw_zenoh's
  default (reliable, volatile, keep last 42, infinite durations, automatic):
  ``::,10:,:,:,,`` for rclcpp's default "reliable, volatile, keep last 10" (:func:`qos_key`);
- an entity's gid is the XXH3-128 hash of its liveliness key, low 64 bits then high
  64 bits, each little endian (:func:`gid`).

:class:`Ros2Node` is the adapter: it declares its node token, a token and a Zenoh
publisher per topic on first use, and puts each message with its attachment; it can
also subscribe (a token and a Zenoh subscriber, samples handed to a queue). Type
names and hashes come from :mod:`fleet.ros2.types` (``rosbags``). :class:`Ros2Live` is
the live view of ``--ros2``: fed what the log gets (as :class:`fleet.live.LiveView`),
it translates (:class:`fleet.ros2.view.Ros2View`) and publishes on its own thread.
"""

from __future__ import annotations

import json
import queue
import struct
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from ..errors import FleetError
from . import types as rt

__all__ = [
    "ADMIN_SPACE",
    "DEFAULT_ROUTER",
    "Ros2Config",
    "Ros2Node",
    "Ros2Live",
    "ros2_live",
    "mangle",
    "qos_key",
    "topic_key",
    "node_token",
    "entity_token",
    "gid",
    "attachment",
    "parse_attachment",
    "check_domain",
]

ADMIN_SPACE = "@ros2_lv"
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"  # where rmw_zenoh's router (ros2 run rmw_zenoh_cpp rmw_zenohd) listens
QUEUE_SIZE = 20_000
LATCH_INTERVAL = 2.0  # [s] wall time between repeats of the map (rmw_zenoh keeps no history for volatile topics)
_DEFAULT_QOS = {"reliability": 1, "durability": 2, "history": 1, "depth": 42}  # rmw_zenoh's defaults (qos.cpp)


class Ros2Error(FleetError):
    """The ROS 2 view cannot start (bad domain, no Zenoh session)."""


def check_domain(domain: int) -> int:
    """A ROS domain id (0 to 232, as ROS 2 allows); Ros2Error naming it otherwise."""
    if isinstance(domain, bool) or not isinstance(domain, int) or not 0 <= domain <= 232:
        raise Ros2Error(f"--ros2: the ROS domain id must be an integer from 0 to 232, got {domain!r}")
    return domain


@dataclass(frozen=True)
class Ros2Config:
    """``--ros2 [DOMAIN]``: publish the mission's ROS 2 view in rmw_zenoh's format on
    ROS domain ``domain``, through the Zenoh router at ``router`` (rmw_zenoh's default)."""

    domain: int = 0
    router: str = DEFAULT_ROUTER


# ------------------------------------------------------------------ the format (pure)


def mangle(name: str) -> str:
    """A name as a liveliness key part: every '/' as '%'."""
    return name.replace("/", "%")


def qos_key(reliability: int = 1, durability: int = 2, history: int = 1, depth: int = 10) -> str:
    """The QoS part of a liveliness token (values of rmw/types.h: reliability 1 reliable,
    2 best effort; durability 1 transient local, 2 volatile; history 1 keep last, 2
    keep all); deadline, lifespan and liveliness at their defaults."""
    d = _DEFAULT_QOS

    def part(v: int, default: int) -> str:
        return "" if v == default else str(v)

    return f"{part(reliability, d['reliability'])}:{part(durability, d['durability'])}:{part(history, d['history'])},{part(depth, d['depth'])}:,:,:,,"


def topic_key(domain: int, topic: str, msgtype: str) -> str:
    """The key expression a topic's samples travel on."""
    return f"{domain}/{topic.strip('/')}/{rt.dds_type_name(msgtype)}/{rt.type_hash(msgtype)}"


def node_token(domain: int, zid: str, node_id: int, name: str, namespace: str = "/", enclave: str = "/") -> str:
    """The liveliness key of a node."""
    return f"{ADMIN_SPACE}/{domain}/{zid}/{node_id}/{node_id}/NN/{mangle(enclave)}/{mangle(namespace)}/{mangle(name)}"


def entity_token(domain: int, zid: str, node_id: int, entity_id: int, kind: str, name: str, topic: str, msgtype: str,
                 qos: str, namespace: str = "/", enclave: str = "/") -> str:
    """The liveliness key of a publisher (``kind`` "MP") or subscription ("MS")."""
    return (f"{ADMIN_SPACE}/{domain}/{zid}/{node_id}/{entity_id}/{kind}/{mangle(enclave)}/{mangle(namespace)}/{mangle(name)}/"
            f"{mangle(topic)}/{mangle(rt.dds_type_name(msgtype))}/{mangle(rt.type_hash(msgtype))}/{qos}")


def gid(token: str) -> bytes:
    """The 16-byte gid of the entity whose liveliness key is ``token``."""
    import xxhash

    h = xxhash.xxh3_128_intdigest(token.encode())
    return (h & (2**64 - 1)).to_bytes(8, "little") + (h >> 64).to_bytes(8, "little")


def attachment(seq: int, source_timestamp_ns: int, gid_: bytes) -> bytes:
    """A sample's attachment (zenoh-ext serialization of int64, int64, uint8[16])."""
    if len(gid_) != 16:
        raise ValueError(f"a gid has 16 bytes, got {len(gid_)}")
    return struct.pack("<qqB", seq, source_timestamp_ns, 16) + gid_


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp [ns], gid) of an attachment; ValueError if malformed."""
    if len(data) != 33 or data[16] != 16:
        raise ValueError(f"not an rmw_zenoh attachment ({len(data)} bytes)")
    seq, ts = struct.unpack_from("<qq", data)
    return seq, ts, bytes(data[17:])


# ------------------------------------------------------------------ the adapter


class Ros2Node:
    """One ROS 2 node on a Zenoh session (an open ``zenoh.Session``; several nodes may
    share one, as several nodes share an rmw_zenoh context)."""

    _ids: dict[int, int] = {}  # id(session) -> next entity id (per session, as rmw_zenoh counts per context)
    _lock = threading.Lock()

    def __init__(self, session: Any, name: str, *, domain: int = 0, namespace: str = "/", depth: int = 10):
        self.session = session
        self.domain = check_domain(domain)
        self.name = name
        self.namespace = namespace
        self.zid = str(session.info.zid())
        self.qos = qos_key(depth=depth)
        self.node_id = self._next_id()
        self.token = node_token(domain, self.zid, self.node_id, name, namespace)
        self._tokens = [session.liveliness().declare_token(self.token)]
        self._pubs: dict[str, tuple[Any, bytes, list[int], str]] = {}  # topic -> (publisher, gid, [seq], type)
        self._subs: list[Any] = []
        self.published = 0

    def _next_id(self) -> int:
        with Ros2Node._lock:
            k = id(self.session)
            n = Ros2Node._ids.get(k, 0)
            Ros2Node._ids[k] = n + 1
            return n

    def publisher_token(self, topic: str) -> str:
        return self._pubs[topic][3]

    def _publisher(self, topic: str, msgtype: str) -> tuple[Any, bytes, list[int], str]:
        pub = self._pubs.get(topic)
        if pub is None:
            eid = self._next_id()
            tok = entity_token(self.domain, self.zid, self.node_id, eid, "MP", self.name, topic, msgtype, self.qos, self.namespace)
            self._tokens.append(self.session.liveliness().declare_token(tok))
            pub = self._pubs[topic] = (self.session.declare_publisher(topic_key(self.domain, topic, msgtype)), gid(tok), [1], tok)
        return pub

    def publish(self, topic: str, msgtype: str, msg: Any) -> None:
        """Put one message (a :mod:`fleet.ros2.types` message object) on ``topic``."""
        self.publish_cdr(topic, msgtype, rt.serialize(msg, msgtype))

    def publish_cdr(self, topic: str, msgtype: str, cdr: bytes) -> None:
        pub, g, seq, _ = self._publisher(topic, msgtype)
        pub.put(cdr, attachment=attachment(seq[0], time.time_ns(), g))
        seq[0] += 1
        self.published += 1

    def subscribe(self, topic: str, msgtype: str, inbox: queue.Queue) -> None:
        """Subscribe to ``topic``: each sample's message goes to ``inbox`` as (topic,
        message) (a sample that does not decode is dropped)."""
        eid = self._next_id()
        tok = entity_token(self.domain, self.zid, self.node_id, eid, "MS", self.name, topic, msgtype, self.qos, self.namespace)
        self._tokens.append(self.session.liveliness().declare_token(tok))

        def on_sample(sample: Any) -> None:  # (a Zenoh callback: decode and hand on, nothing more)
            try:
                inbox.put((topic, rt.deserialize(bytes(sample.payload.to_bytes()), msgtype)))
            except Exception:  # a foreign or damaged sample
                pass

        self._subs.append(self.session.declare_subscriber(topic_key(self.domain, topic, msgtype), on_sample))

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        for p, *_ in self._pubs.values():
            p.undeclare()
        for t in self._tokens:
            t.undeclare()
        self._subs, self._pubs, self._tokens = [], {}, []


def open_session(cfg: Ros2Config) -> Any:
    """A Zenoh peer session connected to the router of ``cfg`` (multicast scouting off)."""
    import zenoh

    from ..transport import TransportConfig

    try:
        return zenoh.open(TransportConfig(mode="peer", connect=(cfg.router,)).zenoh_config())
    except FleetError:
        raise
    except Exception as e:
        raise Ros2Error(f"--ros2: cannot open a Zenoh session to {cfg.router}: {str(e).splitlines()[0]}") from None


class Ros2Live:
    """The live ROS 2 view of ``--ros2``: :meth:`write` takes what
    :meth:`fleet.recording.Recorder.write` takes and never blocks (a bounded queue, the
    overflow dropped and counted); a thread translates each message
    (:class:`fleet.ros2.view.Ros2View`) and publishes it as node ``name``. The map and
    its markers are published again every :data:`LATCH_INTERVAL` seconds, for ROS 2
    tools that join late. A context manager."""

    def __init__(self, cfg: Ros2Config, name: str = "fleet", *, session: Any = None, queue_size: int = QUEUE_SIZE, block: bool = False):
        from .view import Ros2View

        check_domain(cfg.domain)
        self.cfg = cfg
        self._own = session is None
        self.session = open_session(cfg) if session is None else session
        self.node = Ros2Node(self.session, name, domain=cfg.domain)
        self.view = Ros2View()
        self.dropped = 0
        self.invalid = 0
        self._block = block  # write waits for room (a replay) rather than drop (a mission)
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._stop = threading.Event()
        self._latched: dict[str, tuple[str, bytes]] = {}
        self._thread = threading.Thread(target=self._loop, name="fleet-ros2", daemon=True)
        self._thread.start()

    def __enter__(self) -> Ros2Live:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def write(self, topic: str, schema_name: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        try:
            self._queue.put((topic, bytes(payload)), block=self._block)
        except queue.Full:
            self.dropped += 1

    def close(self, timeout: float = 30.0) -> None:
        """Publish what is queued (for up to ``timeout`` seconds), then undeclare."""
        if self._thread.is_alive():
            self._stop.set()
            self._thread.join(timeout)
        self.node.close()
        if self._own:
            self.session.close()

    def _loop(self) -> None:
        last_latch = time.monotonic()
        while True:
            try:
                item = self._queue.get(timeout=0.2)
            except queue.Empty:
                item = None
            if item is not None:
                self._publish(*item)
            now = time.monotonic()
            if now - last_latch >= LATCH_INTERVAL:
                last_latch = now
                for topic, (msgtype, cdr) in list(self._latched.items()):
                    self.node.publish_cdr(topic, msgtype, cdr)
            if item is None and self._stop.is_set():
                return

    def _publish(self, topic: str, payload: bytes) -> None:
        from ..messages import MessageError, parse_key

        try:
            if topic == "/log":
                kind, robot = "log", None
            else:
                _, kind, robot = parse_key(topic)
            outs = self.view.message(kind, robot, json.loads(payload))
        except (MessageError, ValueError, KeyError, TypeError, IndexError, AttributeError, FleetError):
            self.invalid += 1
            return
        for o in outs:
            cdr = rt.serialize(o.msg, o.msgtype)
            self.node.publish_cdr(o.topic, o.msgtype, cdr)
            if o.topic in ("/map", "/fleet/map_markers"):
                self._latched[o.topic] = (o.msgtype, cdr)


@contextmanager
def ros2_live(cfg: Ros2Config | None, out: Any = None, *, name: str = "fleet", what: str = "the mission", block: bool = False) -> Iterator[Ros2Live | None]:
    """A :class:`Ros2Live` for ``cfg`` with a line on ``out`` saying where; None when
    ``cfg`` is None (no ``--ros2``)."""
    if cfg is None:
        yield None
        return
    with Ros2Live(cfg, name, block=block) as live:
        print(f"ROS 2 view of {what}: node /{name} on ROS domain {cfg.domain}, rmw_zenoh format through the Zenoh router "
              f"{cfg.router} (RMW_IMPLEMENTATION=rmw_zenoh_cpp ros2 topic list)", file=out, flush=True)
        yield live
