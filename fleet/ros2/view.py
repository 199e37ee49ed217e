"""The mission as ROS 2 messages: mission records in, ROS 2 message objects out (pure).

"Map, do not fork": the mission's own topics stay JSON with Foxglove schemas; this is
the translated view that the rosbag2 export (``fleet export --rosbag2``) and the live
rmw_zenoh topics (``--ros2``) both give. One :class:`Ros2View` per mission is fed each
mission message (its kind, its robot id, its decoded JSON object, as
:func:`fleet.messages.parse_key` and :func:`fleet.messages.decode` give them) and
returns the ROS 2 messages it maps to, each an :class:`Out`:

====================================  ===========================================  =====================
topic                                  type                                         from
====================================  ===========================================  =====================
``/clock``                             ``rosgraph_msgs/msg/Clock``                  ``base/clock``
``/map``                               ``nav_msgs/msg/OccupancyGrid``               ``base/scenario``
``/fleet/map_markers``                 ``visualization_msgs/msg/MarkerArray``       ``base/scenario``, obstacles:
                                                                                    walls, glass, goals (reached
                                                                                    ones grey), base station
``/fleet/links``                       ``visualization_msgs/msg/MarkerArray``       ``base/clock``: the links each
                                                                                    robot last measured >= gamma
``/fleet/<r>/pose``                    ``geometry_msgs/msg/PoseStamped``            ``robot/<r>/pose``
``/tf``                                ``tf2_msgs/msg/TFMessage``                   ``robot/<r>/pose``: map -> <r>
``/fleet/<r>/path``                    ``nav_msgs/msg/Path``                        ``robot/<r>/path`` (one per leg)
``/fleet/<r>/rss``                     ``fleet_msgs/msg/RssReport``                 ``robot/<r>/rss``
``/rosout``                            ``rcl_interfaces/msg/Log``                   ``base/event``, ``robot/<r>/log``
                                                                                    and the base station's ``/log``
====================================  ===========================================  =====================

Frames: ``map`` (the scenario's metres, x right, y up, z 0), and one frame per robot
named by its id (``r0``), its pose in ``map``. Stamps are the mission's simulation time
(``sim_time`` [s] from the start), never the wall clock.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

import numpy as np

from ..walls import Wall
from .types import RSS_REPORT, cls, make, stamp

__all__ = ["Out", "Ros2View", "TOPIC_TYPES", "robot_topics", "MAP_FRAME", "ROS2_VIEW_VERSION"]

ROS2_VIEW_VERSION = 1  # the topics, types and frames below (docs/contracts.md, "ROS 2 view")

MAP_FRAME = "map"
POSE = "geometry_msgs/msg/PoseStamped"
PATH = "nav_msgs/msg/Path"
GRID = "nav_msgs/msg/OccupancyGrid"
MARKERS = "visualization_msgs/msg/MarkerArray"
TF = "tf2_msgs/msg/TFMessage"
LOG = "rcl_interfaces/msg/Log"
CLOCK = "rosgraph_msgs/msg/Clock"

# topic -> type of the fixed topics (the robots' own: robot_topics)
TOPIC_TYPES = {"/clock": CLOCK, "/map": GRID, "/fleet/map_markers": MARKERS, "/fleet/links": MARKERS, "/tf": TF, "/rosout": LOG}

# rcl_interfaces/msg/Log levels of foxglove.Log levels (0 unknown .. 5 fatal)
# the classes of the hot paths, looked up once (called with positional fields, in
# their definitions' order: faster than keywords; the export's speed is these paths)
_POINT = cls("geometry_msgs/msg/Point")  # (x, y, z)
_QUAT = cls("geometry_msgs/msg/Quaternion")  # (x, y, z, w)
_POSE = cls("geometry_msgs/msg/Pose")  # (position, orientation)
_VEC3 = cls("geometry_msgs/msg/Vector3")  # (x, y, z)
_TRANSFORM = cls("geometry_msgs/msg/Transform")  # (translation, rotation)
_TF_STAMPED = cls("geometry_msgs/msg/TransformStamped")  # (header, child_frame_id, transform)
_TF_MSG = cls(TF)  # (transforms)
_POSE_STAMPED = cls(POSE)  # (header, pose)
_HEADER = cls("std_msgs/msg/Header")  # (stamp, frame_id)
_CLOCK = cls(CLOCK)  # (clock)
_RSS = cls(RSS_REPORT)

_LEVELS = {0: 20, 1: 10, 2: 20, 3: 30, 4: 40, 5: 50}
_WARN_EVENTS = {"robot_lost", "mission_aborted", "obstacle"}
_ADD, _LINE_LIST, _SPHERE_LIST, _CUBE = 0, 5, 7, 1


def robot_topics(robot: str) -> dict[str, str]:
    """topic -> type of one robot's topics."""
    return {f"/fleet/{robot}/pose": POSE, f"/fleet/{robot}/path": PATH, f"/fleet/{robot}/rss": RSS_REPORT}


class Out(NamedTuple):
    """One ROS 2 message of the view: on ``topic``, of ``msgtype``, at sim time ``t`` [s]."""

    topic: str
    msgtype: str
    msg: Any
    t: float


def _header(t: float, frame: str = MAP_FRAME) -> Any:
    return _HEADER(stamp(t), frame)


def _point(x: float, y: float, z: float = 0.0) -> Any:
    return _POINT(x=float(x), y=float(y), z=float(z))


def _color(r: float, g: float, b: float, a: float = 1.0) -> Any:
    return make("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a)


def _pose(d: Mapping[str, Any]) -> Any:
    """``geometry_msgs/msg/Pose`` of a Foxglove ``Pose`` dict."""
    p, q = d["position"], d["orientation"]
    return _POSE(_POINT(float(p["x"]), float(p["y"]), float(p.get("z", 0.0))), _QUAT(float(q["x"]), float(q["y"]), float(q["z"]), float(q["w"])))


def _marker(t: float, ns: str, ident: int, kind: int, points: Iterable[Any], color: Any, scale: float, at: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Any:
    return make(
        "visualization_msgs/msg/Marker",
        header=_header(t), ns=ns, id=ident, type=kind, action=_ADD,
        pose=make("geometry_msgs/msg/Pose", position=_point(*at), orientation=make("geometry_msgs/msg/Quaternion", w=1.0)),
        scale=make("geometry_msgs/msg/Vector3", x=scale, y=scale, z=scale),
        color=color, points=list(points), frame_locked=True,
    )


def _wall_points(walls: Iterable[Wall]) -> list[Any]:
    out = []
    for w in walls:
        out += [_point(*w.start), _point(*w.end)]
    return out


class Ros2View:
    """The translated view of one mission (see the module docstring). Keeps what the
    map markers need across messages (the scenario, the obstacle walls, the goals
    reached) and nothing else; :meth:`message` is the one entry."""

    def __init__(self) -> None:
        self.scenario: Any = None  # fleet.scenario.Scenario, once its message came
        self.obstacles: list[Wall] = []
        self.reached: set[int] = set()
        self.gamma = -70.0  # [dBm] the links drawn are those measured at or above it
        self._hdr: tuple[float, Any] = (math.nan, None)
        self.links: dict[str, list[tuple[Any, Any]]] = {}  # robot -> [(its Point, the peer's)] of its last measured links
        self._topics: dict[str, tuple[str, str, str]] = {}  # robot -> its (pose, path, rss) topics
        self._peer_ids: dict[str, int] = {}  # an RSS report's peer ("base", "r3") -> its id in RssReport.peers (-1, 3)

    def message(self, kind: str, robot: str | None, obj: Mapping[str, Any], t: float | None = None) -> list[Out]:
        """The ROS 2 messages of one mission message: ``kind`` and ``robot`` as
        :func:`fleet.messages.parse_key` gives them (``"log"`` with robot None: the base
        station's ``/log``), ``obj`` its JSON object; ``t`` [s] the current sim time for
        a message without its own. Kinds without a ROS 2 counterpart give []. A message
        that lacks a field it must have raises KeyError / TypeError / ValueError."""
        st = float(obj.get("sim_time", t if t is not None else 0.0))
        if kind == "pose" and robot is not None:
            return self._pose(robot, obj, st)
        if kind == "rss" and robot is not None:
            return self._rss(robot, obj, st)
        if kind == "path" and robot is not None:
            header = _header(st)
            return [Out(self._robot_topics(robot)[1], PATH, make(PATH, header=header, poses=[make(POSE, header=header, pose=_pose(p)) for p in obj["poses"]]), st)]
        if kind == "clock":
            out = [Out("/clock", CLOCK, _CLOCK(stamp(st)), st)]
            if self.links:
                out.append(self._links(st))
            return out
        if kind == "scenario":
            return self._scenario(obj, st)
        if kind == "event":
            return self._event(obj, st)
        if kind == "log":
            name = str(obj.get("name") or (robot or "fleet_base"))
            return [self._log(st, _LEVELS.get(int(obj.get("level", 2)), 20), name, str(obj.get("message", "")))]
        if kind == "obstacle":
            from ..messages import wall_from_message

            new = [w for w in (wall_from_message(x) for x in obj["walls"]) if w not in self.obstacles]
            if new:
                self.obstacles += new
                return [self._map_markers(st)]
        return []

    # -- per kind

    def _pose(self, robot: str, obj: Mapping[str, Any], st: float) -> list[Out]:
        pose = _pose(obj["pose"])
        p = pose.position
        header = self._header(st)
        tf = _TF_STAMPED(header, robot, _TRANSFORM(_VEC3(p.x, p.y, p.z), pose.orientation))
        return [Out(self._robot_topics(robot)[0], POSE, _POSE_STAMPED(header, pose), st), Out("/tf", TF, _TF_MSG([tf]), st)]

    def _rss(self, robot: str, obj: Mapping[str, Any], st: float) -> list[Out]:
        ms = obj["measurements"]
        x, y = obj["position"]
        x, y = float(x), float(y)
        ids = self._peer_ids
        try:
            peers = [ids[m["peer"]] for m in ms]
        except KeyError:  # a peer not seen before (a few per mission)
            for m in ms:
                if m["peer"] not in ids:
                    ids[m["peer"]] = -1 if m["peer"] == "base" else int(m["peer"][1:])
            peers = [ids[m["peer"]] for m in ms]
        pos = [m["position"] for m in ms]
        cols = np.array([[q[0] for q in pos], [q[1] for q in pos], [m["rss_dbm"] for m in ms]], float)  # rows contiguous
        here = _POINT(x, y, 0.0)
        report = _RSS(
            header=self._header(st), mission=str(obj.get("mission", "")), robot=robot, tick=int(obj.get("tick", 0)),
            position=here, peers=np.array(peers, np.int16), peer_x=cols[0], peer_y=cols[1], rss_dbm=cols[2],
        )
        me = int(robot[1:])
        gamma = self.gamma
        px, py, rss = cols.tolist()  # (Python floats: numpy scalars are slow to index and compare one by one)
        # each pair once (a robot and the base station, or a robot and a higher-numbered one)
        self.links[robot] = [(here, _POINT(qx, qy, 0.0)) for qx, qy, r, k in zip(px, py, rss, peers) if r >= gamma and k < me]
        return [Out(self._robot_topics(robot)[2], RSS_REPORT, report, st)]

    def _links(self, st: float) -> Out:
        """Every robot's links as it last measured them (>= gamma), one LINE_LIST."""
        pts = [p for seg in self.links.values() for pair in seg for p in pair]  # (the points are never mutated: shared)
        marker = _marker(st, "links", 0, _LINE_LIST, pts, _color(0.24, 0.78, 0.35, 0.8), 0.05, at=(0.0, 0.0, 0.05))
        return Out("/fleet/links", MARKERS, make(MARKERS, markers=[marker]), st)

    def _scenario(self, obj: Mapping[str, Any], st: float) -> list[Out]:
        from ..scenario import build_grid, scenario_from_message

        scn = scenario_from_message(obj)
        self.scenario = scn
        self.gamma = float(scn.signal.gamma_dbm)
        grid = build_grid(scn.map)
        ny, nx = grid.shape
        occ = np.where(grid.walls, 100, 0).astype(np.int8).reshape(-1)  # row-major from the lower-left cell, as ROS maps
        info = make(
            "nav_msgs/msg/MapMetaData", map_load_time=stamp(st), resolution=float(grid.resolution), width=nx, height=ny,
            origin=make("geometry_msgs/msg/Pose", position=_point(grid.origin[0], grid.origin[1]), orientation=make("geometry_msgs/msg/Quaternion", w=1.0)),
        )
        return [Out("/map", GRID, make(GRID, header=_header(st), info=info, data=occ), st), self._map_markers(st)]

    def _event(self, obj: Mapping[str, Any], st: float) -> list[Out]:
        typ = str(obj["type"])
        who = obj.get("robot")
        goals = list(obj.get("goals") or [])
        out = [self._log(st, 30 if typ in _WARN_EVENTS else 20, "fleet_base", f"{typ}{'' if who is None else ' ' + str(who)}{f' goals {goals}' if goals else ''}: {obj.get('detail', '')}")]
        if typ == "goal_reached" and goals and self.scenario is not None:
            self.reached.add(int(goals[0]))
            out.append(self._map_markers(st))
        return out

    # -- shared

    def _robot_topics(self, robot: str) -> tuple[str, str, str]:
        t = self._topics.get(robot)
        if t is None:
            t = self._topics[robot] = (f"/fleet/{robot}/pose", f"/fleet/{robot}/path", f"/fleet/{robot}/rss")
        return t

    def _header(self, st: float) -> Any:
        """The ``map`` header at ``st``, one per sim time (every robot's messages of a tick
        share it: messages are built, serialized and dropped, never mutated)."""
        if self._hdr[0] != st:
            self._hdr = (st, _header(st))
        return self._hdr[1]

    def _log(self, st: float, level: int, name: str, text: str) -> Out:
        return Out("/rosout", LOG, make(LOG, stamp=stamp(st), level=level, name=name, msg=text, file="", function="", line=0), st)

    def _map_markers(self, st: float) -> Out:
        scn = self.scenario
        ms = []
        if scn is not None:
            concrete = [w for w in scn.map.walls if w.material != "glass"]
            glass = [w for w in scn.map.walls if w.material == "glass"]
            ms.append(_marker(st, "walls", 0, _LINE_LIST, _wall_points(concrete), _color(0.24, 0.24, 0.24), 0.2))
            ms.append(_marker(st, "glass", 0, _LINE_LIST, _wall_points(glass), _color(0.55, 0.75, 0.9, 0.8), 0.1))
            todo = [g for k, g in enumerate(scn.goals) if k not in self.reached]
            done = [g for k, g in enumerate(scn.goals) if k in self.reached]
            ms.append(_marker(st, "goals", 0, _SPHERE_LIST, [_point(*g) for g in todo], _color(0.16, 0.31, 0.86), 0.6))
            ms.append(_marker(st, "goals_reached", 0, _SPHERE_LIST, [_point(*g) for g in done], _color(0.6, 0.6, 0.6), 0.6))
            bx, by = scn.base_station
            ms.append(_marker(st, "base_station", 0, _CUBE, [], _color(0.12, 0.63, 0.24), 0.8, at=(float(bx), float(by), 0.4)))
        ms.append(_marker(st, "obstacles", 0, _LINE_LIST, _wall_points(self.obstacles), _color(0.78, 0.24, 0.08), 0.2))
        return Out("/fleet/map_markers", MARKERS, make(MARKERS, markers=ms), st)
