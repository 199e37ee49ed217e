"""The bridge to a real robot (``fleet robot --ros2-robot NAMESPACE``): the robot agent
plans and reports as it does, but a Nav2 robot moves, not its simulation.

A :class:`BridgeProcess` is a :class:`fleet_robot_agent.run.RobotProcess` with one seam
changed, the clock tick: the agent's plan says where the robot should be at each
simulation time (its timed trajectory, planned as always), and the bridge

- publishes where the robot should go next, the plan's point ``lookahead`` seconds of
  simulation time ahead, as ``geometry_msgs/msg/PoseStamped`` on ``NAMESPACE/goal_pose``
  (the topic Nav2's bt_navigator takes goals from), again whenever it moves on; and the
  current leg's planned path as ``nav_msgs/msg/Path`` on ``NAMESPACE/fleet_path``
  (both in frame ``map``, the scenario's coordinates, stamped with the wall clock);
- takes the robot's pose from ``NAMESPACE/amcl_pose``
  (``geometry_msgs/msg/PoseWithCovarianceStamped``);
- answers a clock tick only once the robot is within ``tolerance`` of where the plan
  puts it at that tick (lockstep: the mission's clock waits for the real robot, as it
  waits for every simulated one), with the robot's own position in its pose message
  and the plan's rows in its trail (so visits, links and metrics are the plan's,
  within ``tolerance`` of the real path);
- takes its RSS from ``NAMESPACE/fleet_rss`` (``fleet_msgs/msg/RssReport``: ``peers``
  -1 for the base station, k for robot rk, ``rss_dbm``) when the robot publishes one
  (the last 2 s), else from the signal model at the robot's position;
- gives up when the robot publishes no pose for ``lease`` seconds: it exits
  (:data:`EXIT_ROBOT_SILENT`), its liveliness token goes, and the base station finds
  the robot lost and replans, as for any robot process that dies.

All ROS 2 traffic is rmw_zenoh's wire format (:mod:`fleet.ros2.rmw_zenoh`) on the
router of ``--ros2-router``; the mission's own traffic is unchanged.
"""

from __future__ import annotations

import math
import queue
import sys
import time
from dataclasses import dataclass

import numpy as np

from fleet.ros2 import types as rt
from fleet.ros2.rmw_zenoh import Ros2Config, Ros2Node, open_session

from .run import RobotConfig, RobotProcess

__all__ = ["BridgeConfig", "BridgeProcess", "run_bridge", "EXIT_ROBOT_SILENT"]

EXIT_ROBOT_SILENT = 6  # the real robot published no pose for a lease
POSE = "geometry_msgs/msg/PoseStamped"
AMCL = "geometry_msgs/msg/PoseWithCovarianceStamped"
PATH = "nav_msgs/msg/Path"


@dataclass(frozen=True)
class BridgeConfig:
    namespace: str  # the Nav2 robot's namespace, e.g. /robot1 ("/" for none)
    ros2: Ros2Config = Ros2Config()
    tolerance: float = 0.5  # [m] how near the plan's position the robot must be for a tick
    lookahead: float = 1.0  # [s of sim time] how far ahead on the plan its goal_pose is
    lease: float = 2.0  # [s] without a pose from the robot before the bridge gives up
    rss_fresh: float = 2.0  # [s] a robot's RSS report older than this is not used


def _ns(namespace: str, name: str) -> str:
    ns = "/" + namespace.strip("/")
    return f"{ns.rstrip('/')}/{name}"


class BridgeProcess(RobotProcess):
    """A robot-agent process whose motion is a real robot's (see the module docstring)."""

    def __init__(self, cfg: RobotConfig, bridge: BridgeConfig):
        super().__init__(cfg)
        self.bridge = bridge
        self.inbox: queue.Queue = queue.Queue()
        self.real: tuple[float, float] | None = None  # the robot's last pose [m]
        self.real_at: float | None = None  # monotonic time it came
        self.robot_rss: tuple[float, object] | None = None  # (monotonic time, RssReport) of the robot's own
        self.pending: dict | None = None  # the clock tick waiting for the robot
        self.goal: tuple[float, float] | None = None  # the last goal_pose sent
        self.leg_sent: tuple | None = None  # (plan seq, leg start time) of the last path sent
        self.node: Ros2Node | None = None

    def run(self) -> int:
        b = self.bridge
        session = open_session(b.ros2)
        try:
            self.node = Ros2Node(session, f"fleet_bridge_{self.me}", domain=b.ros2.domain)
            self.node.subscribe(_ns(b.namespace, "amcl_pose"), AMCL, self.inbox)
            self.node.subscribe(_ns(b.namespace, "fleet_rss"), rt.RSS_REPORT, self.inbox)
            print(f"{self.me}: bridged to the ROS 2 robot {b.namespace} (goal_pose, amcl_pose) on ROS domain {b.ros2.domain} through {b.ros2.router}",
                  file=sys.stderr, flush=True)
            return super().run()
        finally:
            if self.node is not None:
                self.node.close()
            session.close()

    # -- the seams

    def _wait(self, now: float) -> float:
        return min(super()._wait(now), 0.05)  # a waiting tick is checked against new poses often

    def _on_time(self, now: float) -> int | None:
        self._drain(now)
        if self.real_at is not None and now - self.real_at > self.bridge.lease:
            print(f"{self.me}: the robot {self.bridge.namespace} published no pose for {self.bridge.lease:g} s: giving up (it is lost)", file=sys.stderr, flush=True)
            return EXIT_ROBOT_SILENT
        if self.real_at is None and self.pending is not None and now - self.last_clock > 30.0:
            print(f"{self.me}: no pose from the robot {self.bridge.namespace} on {_ns(self.bridge.namespace, 'amcl_pose')}", file=sys.stderr, flush=True)
            return EXIT_ROBOT_SILENT
        self._try_tick()
        return super()._on_time(now)

    def _on_message(self, kind: str, who: str | None, msg: dict) -> int | None:
        if kind == "clock" and not msg["stop"]:
            self.last_clock = time.monotonic()
            self.pace.tick(float(msg["sim_time"]))
            self._send(self.gate.on_clock(int(msg["tick"])))
            self.pending = msg  # answered when the robot is where the plan says (_try_tick)
            self._try_tick()
            return None
        return super()._on_message(kind, who, msg)

    # -- the robot

    def _drain(self, now: float) -> None:
        while True:
            try:
                topic, msg = self.inbox.get_nowait()
            except queue.Empty:
                return
            if topic.endswith("/amcl_pose"):
                p = msg.pose.pose.position
                self.real, self.real_at = (float(p.x), float(p.y)), now
            else:
                self.robot_rss = (now, msg)

    def _try_tick(self) -> None:
        msg, agent = self.pending, self.agent
        if msg is None or agent is None or self.real is None:
            return
        if agent.seq < 0 or agent.waiting:
            self.pending = None
            self.publish(agent.on_clock(msg))  # (a hello, or held by the agent itself)
            return
        t = float(msg["sim_time"])
        self._steer(t)
        if reached(agent.rows, self.real, t, self.bridge.tolerance, self.bridge.lookahead) < t:
            return  # the tick waits for the robot
        self.pending = None
        out = agent.on_clock(msg)
        for kind, obj in out:
            if kind == "pose":
                obj["pose"]["position"]["x"], obj["pose"]["position"]["y"] = self.real
            elif kind == "rss":
                self._robot_rss(obj)
        self.publish(out)
        self._steer(t)

    def _steer(self, t: float) -> None:
        """goal_pose: the plan's point ``lookahead`` ahead of ``t``; the leg's path once per leg."""
        agent, node, ns = self.agent, self.node, self.bridge.namespace
        r = agent.rows
        ahead = agent.position(t + self.bridge.lookahead)
        goal = (float(ahead[0]), float(ahead[1]))
        if self.goal is None or math.hypot(goal[0] - self.goal[0], goal[1] - self.goal[1]) > 1e-6:
            d = (goal[0] - self.real[0], goal[1] - self.real[1])
            yaw = math.atan2(d[1], d[0]) if math.hypot(*d) > 1e-9 else 0.0
            node.publish(_ns(ns, "goal_pose"), POSE, _pose_stamped(goal, yaw))
            self.goal = goal
        # the leg under way: the plan's rows from where it last stood to where it stops next
        moving = np.hypot(np.diff(r[:, 1]), np.diff(r[:, 2])) > 1e-9  # row k -> k + 1 moves
        k = min(max(int(np.searchsorted(r[:, 0], t, side="right")) - 1, 0), len(r) - 1)
        start, end = k, k
        while start > 0 and moving[start - 1]:
            start -= 1
        while end < len(moving) and moving[end]:
            end += 1
        key = (agent.seq, start)
        if end > start and key != self.leg_sent:
            node.publish(_ns(ns, "fleet_path"), PATH, rt.make(PATH, header=_header(), poses=[_pose_stamped((x, y), 0.0) for x, y in r[start:end + 1, 1:]]))
            self.leg_sent = key

    def _robot_rss(self, obj: dict) -> None:
        """The robot's own RSS for the report's peers, when it published one lately."""
        if self.robot_rss is None or time.monotonic() - self.robot_rss[0] > self.bridge.rss_fresh:
            return
        rep = self.robot_rss[1]
        got = {(-1 if int(p) < 0 else int(p)): float(v) for p, v in zip(rep.peers, rep.rss_dbm)}
        for m in obj["measurements"]:
            k = -1 if m["peer"] == "base" else int(m["peer"][1:])
            if k in got:
                m["rss_dbm"] = got[k]


def reached(rows: np.ndarray, xy: tuple[float, float], t: float, tolerance: float, lookahead: float) -> float:
    """How far along its plan a robot at ``xy`` is: the latest time [s] in
    [t - 2 lookahead, t + 2 lookahead] at which the plan's trajectory ``rows`` (K, 3)
    [t, x, y] passes within ``tolerance`` [m] of it, less the time the plan takes for
    ``tolerance`` (so a robot ``tolerance`` short of the plan's point counts as there);
    -inf when the plan passes nowhere near it then."""
    lo, hi = t - 2 * lookahead, t + 2 * lookahead
    if rows[-1, 0] < hi:  # the plan's robot stands at its last point from then on
        rows = np.vstack([rows, [hi, rows[-1, 1], rows[-1, 2]]])
    k0 = max(int(np.searchsorted(rows[:, 0], lo, side="right")) - 1, 0)
    k1 = min(int(np.searchsorted(rows[:, 0], hi, side="left")) + 1, len(rows))
    seg = rows[k0:k1]
    if len(seg) == 1:
        return t if math.hypot(seg[0, 1] - xy[0], seg[0, 2] - xy[1]) <= tolerance else -math.inf
    a, b = seg[:-1], seg[1:]
    d = b[:, 1:] - a[:, 1:]
    L2 = np.einsum("ij,ij->i", d, d)
    u = np.clip(np.einsum("ij,ij->i", np.asarray(xy) - a[:, 1:], d) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    near = np.hypot(*(a[:, 1:] + u[:, None] * d - np.asarray(xy)).T) <= tolerance
    if not near.any():
        return -math.inf
    # the latest instant near it: a segment's end when its end is near, else where it leaves
    dur = b[:, 0] - a[:, 0]
    speed = np.where(dur > 0, np.sqrt(L2) / np.where(dur > 0, dur, 1.0), 0.0)
    slack = np.where(speed > 0, tolerance / np.where(speed > 0, speed, 1.0), np.inf)
    latest = np.minimum(b[:, 0], a[:, 0] + u * dur + slack)
    return float(np.max(latest[near]))


def _header():
    # The robot's clock, not the mission's: a Nav2 robot runs on wall time.
    return rt.make("std_msgs/msg/Header", stamp=rt.stamp(time.time()), frame_id="map")


def _pose_stamped(xy: tuple[float, float], yaw: float):
    q = rt.make("geometry_msgs/msg/Quaternion", z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    return rt.make(POSE, header=_header(), pose=rt.make("geometry_msgs/msg/Pose", position=rt.make("geometry_msgs/msg/Point", x=float(xy[0]), y=float(xy[1])), orientation=q))


def run_bridge(cfg: RobotConfig, bridge: BridgeConfig) -> int:
    """The bridged robot-agent process: :meth:`BridgeProcess.run`."""
    return BridgeProcess(cfg, bridge).run()
