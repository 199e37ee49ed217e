"""A stand-in for a Nav2 robot, speaking only rmw_zenoh's wire format (fleet.ros2.rmw_zenoh).

It subscribes to ``NAMESPACE/goal_pose`` (geometry_msgs/PoseStamped), drives straight
towards the latest goal at ``--speed`` [m/s of wall time], and publishes where it is on
``NAMESPACE/amcl_pose`` (geometry_msgs/PoseWithCovarianceStamped, frame map) at
``--rate`` Hz. ``--silent-after S``: it stops publishing its pose after S seconds (a
robot whose localisation died), and keeps running. Bounded: it exits after
``--timeout`` seconds, or at SIGINT / SIGTERM.

Usage: python harness/nav2_standin.py --namespace /r0 --start X Y --router tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse
import math
import queue
import signal
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fleet.ros2 import types as rt  # noqa: E402
from fleet.ros2.rmw_zenoh import Ros2Config, Ros2Node, open_session  # noqa: E402

POSE = "geometry_msgs/msg/PoseStamped"
AMCL = "geometry_msgs/msg/PoseWithCovarianceStamped"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--namespace", required=True)
    ap.add_argument("--start", type=float, nargs=2, required=True, metavar=("X", "Y"))
    ap.add_argument("--router", default="tcp/127.0.0.1:7447")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--speed", type=float, default=1.0, help="[m/s] (default 1)")
    ap.add_argument("--rate", type=float, default=20.0, help="amcl_pose per second (default 20)")
    ap.add_argument("--silent-after", type=float, default=None, metavar="S")
    ap.add_argument("--timeout", type=float, default=600.0)
    a = ap.parse_args()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    ns = "/" + a.namespace.strip("/")
    session = open_session(Ros2Config(a.domain, a.router))
    node = Ros2Node(session, "nav2_standin", domain=a.domain, namespace=ns)
    goals: queue.Queue = queue.Queue()
    node.subscribe(f"{ns}/goal_pose", POSE, goals)
    x, y = a.start
    goal = None
    t0 = last = time.monotonic()
    try:
        while not stop.is_set() and time.monotonic() - t0 < a.timeout:
            time.sleep(1.0 / a.rate)
            while not goals.empty():
                p = goals.get().__getitem__(1).pose.position
                goal = (p.x, p.y)
            now = time.monotonic()
            dt, last = now - last, now
            if goal is not None:
                dx, dy = goal[0] - x, goal[1] - y
                d = math.hypot(dx, dy)
                step = min(d, a.speed * dt)
                if d > 1e-9:
                    x, y = x + dx / d * step, y + dy / d * step
            if a.silent_after is not None and now - t0 > a.silent_after:
                continue
            pose = rt.make("geometry_msgs/msg/Pose", position=rt.make("geometry_msgs/msg/Point", x=x, y=y), orientation=rt.make("geometry_msgs/msg/Quaternion", w=1.0))
            msg = rt.make(AMCL, header=rt.make("std_msgs/msg/Header", stamp=rt.stamp(time.time()), frame_id="map"),
                          pose=rt.make("geometry_msgs/msg/PoseWithCovariance", pose=pose))
            node.publish(f"{ns}/amcl_pose", AMCL, msg)
    finally:
        node.close()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
