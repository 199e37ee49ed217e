"""``fleet export``: a mission log for other tools (``--rosbag2 DIR``: a ROS 2 bag)."""

from __future__ import annotations

from pathlib import Path

from fleet.errors import FleetError

__all__ = ["register", "cmd_export"]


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
