"""Live view: serve a mission over the Foxglove WebSocket protocol while it runs.

An adapter, like :mod:`fleet.recording`, and fed the same way: :meth:`LiveView.write`
takes what :meth:`fleet.recording.Recorder.write` takes (topic, schema name, payload
bytes, log time), so the base station hands it every message it records and
``fleet replay --foxglove`` every message of a log. It serves, through the
``foxglove-sdk`` WebSocket server:

- every recorded topic as it is in the log: the Zenoh key, the schema name
  (``foxglove.PoseInFrame`` poses, ``foxglove.PosesInFrame`` planned paths,
  ``foxglove.Log`` on ``/log``, ``fleet.*``), JSON messages with their JSON schema;
- ``/fleet/map``: the map as a ``foxglove.Grid`` (concrete dark, glass light blue);
- ``/fleet/scene``: a ``foxglove.SceneUpdate`` with the walls (obstacles too), the
  base station, the goals (reached ones grey), the relay positions of the plans and
  the links each robot measured, as lines coloured by RSS (red below γ, to green at
  γ + 20 dB);
- ``/fleet/events``: each ``fleet.Event`` as a ``foxglove.Log`` line.

It never blocks its caller: :meth:`write` only puts the message on a bounded queue
(dropping it, and counting, when the queue is full); a thread decodes, keeps the scene
and hands messages to the SDK, whose server keeps a bounded backlog per client and
drops the oldest for a slow one. A viewer that subscribes late to a topic is sent
what it missed: the map, the scene, or that topic's latest message (the scenario,
a plan, a planned path).
"""

from __future__ import annotations

import json
import queue
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from urllib.parse import quote

import numpy as np

from .errors import FleetError
from .messages import EventMsg, PlanMsg, RssMsg, schema_json
from .scenario import build_grid, scenario_from_message

__all__ = ["LiveView", "live_view", "tee", "parse_address", "foxglove_address", "DEFAULT_HOST", "rss_color"]

DEFAULT_HOST = "127.0.0.1"
QUEUE_SIZE = 8192  # messages waiting for the server thread; more are dropped
SCENE_INTERVAL = 0.5  # [s] wall time between scene updates while messages arrive
BATCH_INTERVAL = 0.05  # [s] the server thread wakes this often and serves all that is queued
FLUSH_LINGER = 0.5  # [s] the server stays up after the last message, so the SDK can send it
CATCH_UP_DELAY = 0.2  # [s] after a subscription, before its topic's latest message is sent again
REFRESH_INTERVAL = 3.0  # [s] the scene is sent again at least this often
LINK_SPAN_DB = 20.0  # [dB] above γ at which a link is drawn fully green
INSTALL_HINT = "pip install 'fleet-deploy[live]' (or pip install foxglove-sdk)"


def parse_address(text: str, option: str = "--foxglove") -> tuple[str, int]:
    """``[HOST:]PORT`` as (host, port); the host is 127.0.0.1 unless given. Port 0: any free one."""
    host, sep, port = str(text).rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    host = host.strip("[]") or DEFAULT_HOST
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not 0 <= p <= 65535:
        raise FleetError(f"{option} {text}: expected [HOST:]PORT with a port in 0..65535 (e.g. 8765 or 0.0.0.0:8765)")
    return host, p


def foxglove_address(text: str | None) -> tuple[str, int] | None:
    """(host, port) of a ``--foxglove [HOST:]PORT`` option, or None when it is not given;
    :class:`FleetError` for a bad address or when foxglove-sdk is not installed, so a
    command can say so before it starts anything."""
    if text is None:
        return None
    address = parse_address(text)
    try:
        import foxglove  # noqa: F401
    except ImportError:
        raise FleetError(f"--foxglove needs foxglove-sdk, which is not installed: {INSTALL_HINT}") from None
    return address


def rss_color(rss_dbm: float, gamma_dbm: float) -> tuple[float, float, float]:
    """(r, g, b) in [0, 1] of a link: red below γ, yellow at γ, green from γ + 20 dB."""
    if rss_dbm < gamma_dbm:
        return (0.9, 0.1, 0.1)
    t = min(1.0, (rss_dbm - gamma_dbm) / LINK_SPAN_DB)
    return (1.0 - t, 0.8, 0.1)


@dataclass
class _Scene:
    """What the scene shows, kept from the messages seen so far."""

    walls: list = field(default_factory=list)  # [((x0, y0), (x1, y1), material)]
    extra_walls: dict = field(default_factory=dict)  # key -> wall, from the plans (obstacles)
    base: tuple | None = None
    goals: list = field(default_factory=list)
    reached: set = field(default_factory=set)
    relays: dict = field(default_factory=dict)  # robot -> (x, y) or None
    links: dict = field(default_factory=dict)  # robot -> [((x, y), (x, y), rss)]
    rss_pending: dict = field(default_factory=dict)  # topic -> the latest RSS report not parsed yet
    gamma: float = -70.0
    grid: object = None  # fleet.grid.Grid of the scenario
    changed: bool = False
    map_changed: bool = False

    def update(self, schema_name: str, payload: bytes) -> str | None:
        """Take one message in (a scenario, plan or event); return a log line for an
        event, else None. A plan or event that does not decode raises MessageError."""
        if schema_name == "fleet.Scenario":
            self._scenario(json.loads(payload))
        elif schema_name == "fleet.Plan":
            plan = PlanMsg.decode(payload)
            self.relays[plan.robot] = plan.relay_at
            for w in plan.walls or ():
                key = (w.start, w.end, w.material)
                self.extra_walls.setdefault(key, key)
        elif schema_name == "fleet.Event":
            ev = EventMsg.decode(payload)
            if ev.type == "goal_reached":
                self.reached.update(ev.goals)
            self.changed = True
            who = f" {ev.robot}" if ev.robot else ""
            goals = f" goals {list(ev.goals)}" if ev.goals else ""
            return f"t = {ev.sim_time:g} s: {ev.type}{who}{goals}: {ev.detail}".rstrip(": ")
        else:
            return None
        self.changed = True
        return None

    def parse_rss(self) -> None:
        """The links of the RSS reports kept since the last scene (parsed only now: a
        scene every SCENE_INTERVAL, not every report, costs the CPU)."""
        pending, self.rss_pending = self.rss_pending, {}
        for payload in pending.values():
            rss = RssMsg.decode(payload)
            self.links[rss.robot] = [(rss.position, m.position, float(m.rss_dbm)) for m in rss.measurements]

    def _scenario(self, obj: dict) -> None:
        scn = scenario_from_message(obj)
        self.walls = [(w.start, w.end, w.material) for w in scn.map.walls]
        self.base = scn.base_station
        self.goals = list(scn.goals)
        self.gamma = float(obj["signal"]["gamma_dbm"])
        self.grid = build_grid(scn.map)
        self.map_changed = True


def _grid_message(grid, stamp):
    from foxglove import messages as fm

    # RGBA per cell: free transparent, concrete dark grey, glass light blue.
    palette = np.array([[0, 0, 0, 0], [60, 60, 60, 255], [120, 190, 230, 200]], np.uint8)
    rgba = palette[np.clip(grid.material, 0, 2)]
    ny, nx = grid.material.shape
    u8 = fm.PackedElementFieldNumericType.Uint8
    return fm.Grid(
        timestamp=stamp,
        frame_id="map",
        pose=fm.Pose(position=fm.Vector3(x=float(grid.origin[0]), y=float(grid.origin[1]), z=-0.01), orientation=fm.Quaternion(w=1.0)),
        column_count=nx,
        cell_size=fm.Vector2(x=grid.resolution, y=grid.resolution),
        row_stride=4 * nx,
        cell_stride=4,
        fields=[fm.PackedElementField(name=n, offset=i, type=u8) for i, n in enumerate(("red", "green", "blue", "alpha"))],
        data=rgba.tobytes(),
    )


def _scene_message(s: _Scene, stamp):
    from foxglove import messages as fm

    def pose(x, y, z=0.0):
        return fm.Pose(position=fm.Vector3(x=float(x), y=float(y), z=z), orientation=fm.Quaternion(w=1.0))

    def pt(p, z=0.05):
        return fm.Point3(x=float(p[0]), y=float(p[1]), z=z)

    def entity(id_, **prims):
        return fm.SceneEntity(timestamp=stamp, frame_id="map", id=id_, **prims)

    line_list = fm.LinePrimitiveLineType.LineList
    ents = []
    walls = s.walls + list(s.extra_walls.values())
    for material, color in (("concrete", fm.Color(r=0.25, g=0.25, b=0.25, a=1.0)), ("glass", fm.Color(r=0.45, g=0.75, b=0.9, a=1.0))):
        pts = [pt(p, 0.1) for a, b, m in walls if m == material for p in (a, b)]
        ents.append(entity(f"walls/{material}", lines=[fm.LinePrimitive(type=line_list, thickness=0.2, points=pts, color=color)] if pts else []))
    if s.base is not None:
        ents.append(entity("base_station", cubes=[fm.CubePrimitive(pose=pose(s.base[0], s.base[1], 0.4), size=fm.Vector3(x=0.8, y=0.8, z=0.8), color=fm.Color(r=0.1, g=0.7, b=0.2, a=1.0))]))
    goal_spheres, goal_texts = [], []
    for i, g in enumerate(s.goals):
        c = fm.Color(r=0.6, g=0.6, b=0.6, a=0.8) if i in s.reached else fm.Color(r=0.15, g=0.35, b=0.95, a=1.0)
        goal_spheres.append(fm.SpherePrimitive(pose=pose(g[0], g[1], 0.3), size=fm.Vector3(x=0.6, y=0.6, z=0.6), color=c))
        goal_texts.append(fm.TextPrimitive(pose=pose(g[0], g[1], 0.9), billboard=True, font_size=14.0, scale_invariant=True, color=c, text=f"g{i}"))
    ents.append(entity("goals", spheres=goal_spheres, texts=goal_texts))
    relay = [r for r in s.relays.values() if r is not None]
    ents.append(entity("relays", spheres=[fm.SpherePrimitive(pose=pose(r[0], r[1], 0.2), size=fm.Vector3(x=1.2, y=1.2, z=0.4), color=fm.Color(r=0.9, g=0.2, b=0.2, a=0.5)) for r in relay]))
    pts, colors = [], []
    for rows in s.links.values():
        for a, b, rss in rows:
            r, g, bl = rss_color(rss, s.gamma)
            c = fm.Color(r=r, g=g, b=bl, a=0.9)
            pts += [pt(a, 0.5), pt(b, 0.5)]
            colors += [c, c]
    ents.append(entity("links", lines=[fm.LinePrimitive(type=line_list, thickness=3.0, scale_invariant=True, points=pts, colors=colors)] if pts else []))
    return fm.SceneUpdate(entities=ents)


def _listener(viewer: threading.Event, subscribed: queue.SimpleQueue):
    """Server callbacks: note that a viewer came and which topic it subscribed to (the
    server thread then sends that topic's latest message: never work in a callback)."""
    from foxglove import ServerListener

    class _Listener(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            viewer.set()
            subscribed.put((channel.topic, time.monotonic()))

    return _Listener()


class LiveView:
    """A Foxglove WebSocket server fed with recorded messages (a context manager).

    ``LiveView(host, port)`` starts serving at once (port 0: any free port; see
    :attr:`url`). Raises :class:`FleetError` when foxglove-sdk is not installed or the
    address cannot be bound.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = 8765, *, name: str = "fleet", queue_size: int = QUEUE_SIZE):
        try:
            import foxglove
        except ImportError:
            raise FleetError(f"--foxglove needs foxglove-sdk, which is not installed: {INSTALL_HINT}") from None
        self._fg = foxglove
        self._ctx = foxglove.Context()  # our own channels, not the SDK's global ones
        self._viewer = threading.Event()
        self._subscribed: queue.SimpleQueue = queue.SimpleQueue()  # (topic, when) a viewer just subscribed to
        self._catching_up: list[tuple[str, float]] = []
        try:
            listener = _listener(self._viewer, self._subscribed)
            self._server = foxglove.start_server(name=name, host=host, port=port, context=self._ctx, server_listener=listener)
        except Exception as e:  # the SDK raises RuntimeError (address in use, bad host)
            raise FleetError(f"--foxglove {host}:{port}: cannot serve there: {e}") from None
        self.host = host
        self.port = int(self._server.port)
        self.dropped = 0  # messages the queue had no room for
        self.served = 0  # messages handed to the server
        self.invalid = 0  # messages that could not be decoded for the scene
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._stop = threading.Event()
        self._channels: dict[str, object] = {}
        self._lock = threading.Lock()  # the channels, created by the caller (advertise) or the server thread
        for topic, kind in (("/fleet/map", "GridChannel"), ("/fleet/scene", "SceneUpdateChannel"), ("/fleet/events", "LogChannel")):
            self._typed(topic, kind)
        self._scene = _Scene()
        self._latest: dict[str, tuple[str, bytes]] = {}  # topic -> its last (schema name, payload)
        self._latest_at: dict[str, float] = {}  # topic -> when (monotonic) its last message was served
        self._thread = threading.Thread(target=self._loop, name="fleet-live-view", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """What to open in the Foxglove app (Open connection > Foxglove WebSocket)."""
        host = "127.0.0.1" if self.host in ("0.0.0.0", "::", "") else self.host
        return f"ws://{host}:{self.port}"

    @property
    def app_url(self) -> str:
        """A link that opens this connection in the Foxglove web app."""
        return f"https://app.foxglove.dev/?ds=foxglove-websocket&ds.url={quote(self.url, safe='')}"

    def wait_for_viewer(self, timeout: float) -> bool:
        """Whether a viewer subscribed to a channel within ``timeout`` seconds."""
        return self._viewer.wait(timeout)

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def write(self, topic: str, schema_name: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Serve one message (the arguments of :meth:`Recorder.write`); never blocks."""
        try:
            self._queue.put_nowait((topic, schema_name, bytes(payload), int(log_time_ns)))
        except queue.Full:
            self.dropped += 1

    def close(self, timeout: float = 2.0) -> None:
        """Serve what is queued (for up to ``timeout`` seconds), then stop the server."""
        if not self._thread.is_alive():
            return
        self._stop.set()
        self._thread.join(timeout)
        if self.served:
            # The SDK sends on its own threads: messages logged just now may still be on
            # their way to a viewer, and stopping the server drops them (a replay's last
            # poses went missing about once in three runs).
            time.sleep(FLUSH_LINGER)
        self._server.stop()

    # -- the server thread

    def _loop(self) -> None:
        # Woken by a timer, not by each message: waking per message would hand the GIL
        # back and forth with the base station's loop at every write.
        last_scene = 0.0
        while True:
            stopping = self._stop.wait(BATCH_INTERVAL)
            for _ in range(self._queue.maxsize or QUEUE_SIZE):
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                self._serve(*item)
            if stopping:
                self._send_scene(time.time_ns(), with_map=False)
                return
            self._catch_up()
            now = time.monotonic()
            if self._scene.map_changed or (self._scene.changed and now - last_scene >= SCENE_INTERVAL) or now - last_scene >= REFRESH_INTERVAL:
                self._send_scene(time.time_ns(), with_map=self._scene.map_changed)
                last_scene = now

    def _catch_up(self) -> None:
        """Send a viewer that just subscribed to a topic what it missed: the map, the
        scene, or the topic's latest message (a plan, a path, the scenario sent once)."""
        while True:
            try:
                self._catching_up.append(self._subscribed.get_nowait())
            except queue.Empty:
                break
        # The callback may come before the SDK routes the channel to that viewer: wait a little.
        settled = time.monotonic() - CATCH_UP_DELAY
        due = [(t, when) for t, when in self._catching_up if when <= settled]
        self._catching_up = [(t, when) for t, when in self._catching_up if when > settled]
        since = {t: when for t, when in due}
        for topic in dict.fromkeys(t for t, _ in due):
            now = time.time_ns()
            if topic == "/fleet/map":
                self._send_scene(now, with_map=True, with_scene=False)
            elif topic == "/fleet/scene":
                self._send_scene(now, with_map=False)
            elif topic in self._latest:
                if self._latest_at[topic] > since[topic] + CATCH_UP_DELAY:
                    continue  # served since the channel reached the viewer: it has it
                schema_name, payload = self._latest[topic]
                self._channel(topic, schema_name).log(payload, log_time=now)

    def advertise(self, topics) -> None:
        """Offer the channels of ``topics`` ((topic, schema name) pairs) before any message
        arrives on them, so that a viewer can subscribe to them already (a replay)."""
        for topic, schema_name in topics:
            self._channel(topic, schema_name)

    def _channel(self, topic: str, schema_name: str):
        with self._lock:
            ch = self._channels.get(topic)
            if ch is None:
                fg = self._fg
                schema = fg.Schema(name=schema_name, encoding="jsonschema", data=schema_json(schema_name))
                ch = self._channels[topic] = fg.Channel(topic, schema=schema, message_encoding="json", context=self._ctx)
            return ch

    def _typed(self, topic: str, kind: str):
        with self._lock:
            ch = self._channels.get(topic)
            if ch is None:
                ch = self._channels[topic] = getattr(self._fg.channels, kind)(topic, context=self._ctx)
            return ch

    def _serve(self, topic: str, schema_name: str, payload: bytes, log_time_ns: int) -> None:
        try:
            self._channel(topic, schema_name).log(payload, log_time=log_time_ns)
            self._latest[topic] = (schema_name, payload)
            self._latest_at[topic] = time.monotonic()
            self.served += 1
            if schema_name == "fleet.RssReport":
                self._scene.rss_pending[topic] = payload
                self._scene.changed = True
            elif schema_name in ("fleet.Scenario", "fleet.Plan", "fleet.Event"):
                line = self._scene.update(schema_name, payload)
                if line is not None:
                    self._log_event(line, log_time_ns)
        except (ValueError, KeyError, TypeError, IndexError, FleetError):
            self.invalid += 1  # a damaged message in a replayed log: the rest still shows

    def _log_event(self, text: str, log_time_ns: int) -> None:
        from foxglove import messages as fm

        level = fm.LogLevel.Warning if ("lost" in text or "aborted" in text) else fm.LogLevel.Info
        msg = fm.Log(timestamp=fm.Timestamp(log_time_ns // 10**9, log_time_ns % 10**9), level=level, message=text, name="fleet", file="", line=0)
        self._typed("/fleet/events", "LogChannel").log(msg, log_time=log_time_ns)

    def _send_scene(self, now_ns: int, with_map: bool, with_scene: bool = True) -> None:
        from foxglove import messages as fm

        s = self._scene
        stamp = fm.Timestamp(now_ns // 10**9, now_ns % 10**9)
        if with_map and s.grid is not None:
            self._typed("/fleet/map", "GridChannel").log(_grid_message(s.grid, stamp), log_time=now_ns)
            s.map_changed = False
        if with_scene and (s.grid is not None or s.changed):
            try:
                s.parse_rss()
            except (ValueError, KeyError, TypeError, IndexError):
                self.invalid += 1
            self._typed("/fleet/scene", "SceneUpdateChannel").log(_scene_message(s, stamp), log_time=now_ns)
            s.changed = False


class _Tee:
    """A recorder that also hands every message it writes to a live view."""

    def __init__(self, recorder, live: LiveView):
        self._recorder = recorder
        self._live = live

    def write(self, topic, schema_name, payload, log_time_ns, publish_time_ns=None):
        self._recorder.write(topic, schema_name, payload, log_time_ns, publish_time_ns)
        self._live.write(topic, schema_name, payload, log_time_ns)

    def __getattr__(self, name):
        return getattr(self._recorder, name)


def tee(recorder, live: LiveView | None):
    """``recorder``, or one whose :meth:`write` also feeds ``live`` (when there is one)."""
    return recorder if live is None else _Tee(recorder, live)


@contextmanager
def live_view(address: tuple[str, int] | None, out=None, *, what: str = "the mission"):
    """A :class:`LiveView` at ``address`` ((host, port), from :func:`parse_address`), with
    the URL to open printed on ``out``; ``None`` when ``address`` is None."""
    if address is None:
        yield None
        return
    with LiveView(*address) as live:
        where = "this machine only (127.0.0.1); --foxglove HOST:PORT serves elsewhere" if live.host == DEFAULT_HOST else f"{live.host}"
        print(f"live view of {what}: open {live.url} in Foxglove (Open connection > Foxglove WebSocket), or {live.app_url}; "
              f"serving on {where}", file=out, flush=True)
        yield live
