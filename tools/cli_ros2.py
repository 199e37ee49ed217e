"""``fleet export``: a mission log for other tools (``--rosbag2 DIR``: a ROS 2 bag)."""

from __future__ import annotations

import math
from pathlib import Path

from fleet.errors import FleetError

__all__ = ["register", "cmd_export", "add_ros2_options", "ros2_from_options", "ros2_args", "serve_ros2", "add_bridge_options", "bridge_from_options"]

_ROS2_HELP = ("also publish {what} as ROS 2 topics in rmw_zenoh's wire format on ROS domain DOMAIN (default 0), through the "
              "Zenoh router of --ros2-router, so that `ros2 topic list/echo` and RViz with RMW_IMPLEMENTATION=rmw_zenoh_cpp "
              "see them (README, Use with ROS 2); the mission's own topics are unchanged")


def add_ros2_options(p, what: str = "the mission") -> None:
    """``--ros2 [DOMAIN]`` and ``--ros2-router ENDPOINT`` on a parser."""
    p.add_argument("--ros2", nargs="?", type=int, const=0, default=None, metavar="DOMAIN", help=_ROS2_HELP.format(what=what))
    p.add_argument("--ros2-router", default=None, metavar="ENDPOINT", help="with --ros2: the Zenoh router ROS 2 nodes use "
                   "(default tcp/127.0.0.1:7447, rmw_zenoh's: ros2 run rmw_zenoh_cpp rmw_zenohd, or fleet router --listen tcp/127.0.0.1:7447)")


def ros2_from_options(a):
    """The :class:`fleet.ros2.rmw_zenoh.Ros2Config` of the options (None without --ros2)."""
    from fleet.ros2.rmw_zenoh import DEFAULT_ROUTER, Ros2Config, check_domain

    if a.ros2 is None:
        if a.ros2_router is not None and getattr(a, "ros2_robot", None) is None:
            raise FleetError("--ros2-router: needs --ros2" + (" or --ros2-robot" if hasattr(a, "ros2_robot") else ""))
        return None
    return Ros2Config(check_domain(a.ros2), a.ros2_router or DEFAULT_ROUTER)


def add_bridge_options(p) -> None:
    """``fleet robot --ros2-robot NAMESPACE`` and its tuning options."""
    p.add_argument("--ros2-robot", metavar="NAMESPACE", help="bridge to a real ROS 2 (Nav2) robot instead of simulating the motion: "
                   "send the plan's next point on NAMESPACE/goal_pose (geometry_msgs/PoseStamped, frame map) and the leg's path on "
                   "NAMESPACE/fleet_path (nav_msgs/Path), take the pose from NAMESPACE/amcl_pose (PoseWithCovarianceStamped) and, "
                   "when the robot publishes one, the RSS from NAMESPACE/fleet_rss (fleet_msgs/RssReport); a tick is answered once "
                   "the robot is within --ros2-tolerance of the plan. ROS domain and router: --ros2 DOMAIN, --ros2-router. "
                   "Exit status 6 when the robot publishes no pose for --ros2-lease seconds (the base station then finds it lost)")
    p.add_argument("--ros2-tolerance", type=float, default=0.5, metavar="M", help="with --ros2-robot: how near the plan's position the robot must be for a tick [m] (default 0.5)")
    p.add_argument("--ros2-lookahead", type=float, default=1.0, metavar="S", help="with --ros2-robot: how far ahead on the plan goal_pose is [s of mission time] (default 1)")
    p.add_argument("--ros2-lease", type=float, default=2.0, metavar="S", help="with --ros2-robot: seconds without a pose from the robot before it counts as lost (default 2)")


def bridge_from_options(a):
    """The :class:`fleet_robot_agent.bridge.BridgeConfig` of ``--ros2-robot`` and its options."""
    from fleet.ros2.rmw_zenoh import DEFAULT_ROUTER, Ros2Config, check_domain
    from fleet_robot_agent.bridge import BridgeConfig

    for name in ("ros2_tolerance", "ros2_lookahead", "ros2_lease"):
        v = getattr(a, name)
        if not math.isfinite(v) or v <= 0:
            raise FleetError(f"--{name.replace('_', '-')}: must be a finite number > 0, got {v}")
    ns = a.ros2_robot
    if not ns or any(c not in "/_" and not c.isalnum() for c in ns) or "//" in ns:
        raise FleetError(f"--ros2-robot: {ns!r} is not a ROS namespace (letters, digits, '_' and '/', e.g. /robot1)")
    ros2 = Ros2Config(check_domain(0 if a.ros2 is None else a.ros2), a.ros2_router or DEFAULT_ROUTER)
    return BridgeConfig("/" + ns.strip("/"), ros2, tolerance=a.ros2_tolerance, lookahead=a.ros2_lookahead, lease=a.ros2_lease)


def ros2_args(a) -> tuple:
    """The --ros2 options again, for a child process (fleet mission -> its base station)."""
    if a.ros2 is None:
        return ()
    return ("--ros2", str(a.ros2)) + (("--ros2-router", a.ros2_router) if a.ros2_router else ())


def serve_ros2(ml, cfg, pace, *, out=None) -> tuple[int, int]:
    """Publish a log's ROS 2 view live (``fleet replay --ros2``), each message when
    ``pace`` (``fleet_tools.cli_logs.paced`` at the replay's speed) lets it through. Returns
    (mission messages fed, ROS 2 messages published)."""
    from fleet.ros2.rmw_zenoh import ros2_live

    items = [(m.topic, m.schema_name, m.data, m.log_time_ns) for m in ml.messages]
    with ros2_live(cfg, out, name="fleet_replay", what=f"the log of mission {ml.mission}", block=True) as live:
        for topic, schema_name, data, t in pace(items):
            live.write(topic, schema_name, data, t)
    return len(items), live.node.published


def cmd_export(a) -> int:
    from .logdata import read_mission_log
    from .rosbag2_export import export_rosbag2

    if a.rosbag2 is None:
        raise FleetError("fleet export: say what to write: --rosbag2 DIR")
    out = Path(a.rosbag2)
    if out.exists():
        raise FleetError(f"--rosbag2 {out}: exists already (the bag is a new folder)")
    ml = read_mission_log(a.log, rss=False)
    stats = export_rosbag2(ml, out)
    damaged = "" if ml.complete else f" (the log is damaged: {ml.error}; exported up to the damage)"
    bad = f", {stats['invalid']} messages that could not be translated left out" if stats["invalid"] else ""
    print(f"wrote {out}: rosbag2 (mcap storage, CDR), {stats['messages']} messages on {len(stats['by_topic'])} topics{bad}{damaged}")
    for topic, n in stats["by_topic"].items():
        print(f"  {topic}: {n}")
    return 0


def register(sub) -> None:
    ex = sub.add_parser(
        "export",
        help="a mission log for other tools: --rosbag2 DIR writes a ROS 2 bag",
        description="Translate a mission log. --rosbag2 DIR writes a rosbag2 bag (MCAP storage, metadata.yaml, CDR, the "
        "message definitions inside) that ros2 bag, RViz (through ros2 bag play) and Foxglove read: /fleet/<robot>/pose "
        "(geometry_msgs/PoseStamped), /fleet/<robot>/path (nav_msgs/Path, one per planned leg), /map (nav_msgs/OccupancyGrid), "
        "/fleet/map_markers and /fleet/links (visualization_msgs/MarkerArray), /tf (map -> <robot>), /rosout "
        "(rcl_interfaces/Log: events and notes), /fleet/<robot>/rss (fleet_msgs/RssReport), /clock. Stamps are the "
        "mission's simulation time. A damaged log is exported up to the damage. Exit status 0 on success, 2 on a bad "
        "argument or a file that is not a mission log, 1 on an unexpected error.",
    )
    ex.add_argument("log", metavar="LOG.mcap", help="mission log (fleet mission --log)")
    ex.add_argument("--rosbag2", metavar="DIR", help="write a rosbag2 bag into the new folder DIR (must not exist)")
    ex.set_defaults(func=cmd_export)
