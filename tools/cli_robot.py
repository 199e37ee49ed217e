"""``fleet robot``: one robot-agent process, and the one way every entry point runs a
parsed command (:func:`run_command`: a user error is one line on stderr and exit status 2).

A module of its own so that ``python -m fleet_robot_agent`` imports what a robot runs and
no more: the rest of the command line (the planners' commands, the experiment runner, the
offline tools) costs a robot process 0.2 s of CPU at start-up, and a mission on one
machine starts a robot process per robot (``fleet mission`` of 50 robots: 10 s).
"""

from __future__ import annotations

import argparse
import math
import sys

from fleet.errors import FleetError
from fleet.messages import check_name, robot_index
from fleet.transport import add_transport_options, transport_from_options
from fleet_robot_agent import run as robot_run
from fleet_robot_agent.bridge import EXIT_ROBOT_SILENT, run_bridge

from .cli_ros2 import add_bridge_options, add_ros2_options, bridge_from_options, ros2_from_options

__all__ = ["RECOVER_HELP", "add_robot_command", "cmd_robot", "main", "run_command"]

EXIT_USAGE = 2


def run_command(parser: argparse.ArgumentParser, argv=None) -> int:
    """Parse ``argv`` with ``parser`` and run the chosen command: its exit status, 2 on a
    :class:`FleetError` (one line on stderr), 130 on Ctrl-C."""
    a = parser.parse_args(argv)
    try:
        return a.func(a)
    except FleetError as e:
        print(f"fleet: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("fleet: interrupted", file=sys.stderr)
        return 130


def cmd_robot(a) -> int:
    if a.mission is not None:
        check_name(a.mission, "mission name")
    try:
        robot_index(a.id)
    except ValueError as e:
        raise FleetError(f"--id: {e}") from None
    if not math.isfinite(a.base_timeout) or a.base_timeout <= 0:
        raise FleetError(f"--base-timeout: must be a finite number > 0, got {a.base_timeout}")
    if not math.isfinite(a.peer_wait) or a.peer_wait < 0:
        raise FleetError(f"--peer-wait: must be a finite number >= 0, got {a.peer_wait}")
    if not math.isfinite(a.takeover_timeout) or a.takeover_timeout <= 0:
        raise FleetError(f"--takeover-timeout: must be a finite number > 0, got {a.takeover_timeout}")
    cfg = robot_run.RobotConfig(a.id, a.mission, transport_from_options(a), a.seed, base_timeout=a.base_timeout, recover=a.recover, peer_wait=a.peer_wait,
                                takeover_timeout=a.takeover_timeout, ros2=ros2_from_options(a))
    if a.ros2_robot is not None:
        return run_bridge(cfg, bridge_from_options(a))
    return robot_run.run(cfg)


def _exit_codes_help() -> str:
    codes = {**robot_run.EXIT_CODES, EXIT_ROBOT_SILENT: "(bridged with --ros2-robot) its real robot published no pose for a lease"}
    return "exit status: " + "; ".join(f"{code} {what}" for code, what in sorted(codes.items())) + "."


RECOVER_HELP = ("what a robot does when it loses its link (the base station's liveliness gone, or its own coverage "
                 "check says it is out of coverage where its map says it is in): back = drive back along its own path to the last point where it was "
                 "connected, rejoin there and get its remaining goals replanned; hold = stand where it is (default back)")


def add_robot_command(sub) -> None:
    """``fleet robot``: one robot-agent process."""
    rb = sub.add_parser("robot", help="one robot-agent process (field set-up)", description="Join a mission: fetch the "
                        "scenario from the base station, compute its own CA-FMM paths from the tasks it gets and its peers' "
                        "published paths (in the plan's priority order), move on the "
                        "base station's clock, publish pose, path and RSS reports, report new obstacles.", epilog=_exit_codes_help())
    rb.add_argument("--id", required=True, help="robot id, r0 .. rN-1 (its index in the scenario's robots)")
    rb.add_argument("--mission", help="mission name (default: the only base station found)")
    rb.add_argument("--seed", type=int, default=0, help="mission seed for the multipath draws (default 0)")
    rb.add_argument("--base-timeout", type=float, default=30.0, metavar="S", help="seconds to wait for the base station after "
                    "losing it (with --recover back: once back at its last connected point) before giving up (exit status 4); "
                    "if the link comes back sooner the robot rejoins the mission (default 30)")
    rb.add_argument("--recover", choices=("back", "hold"), default="back", help=RECOVER_HELP)
    rb.add_argument("--takeover-timeout", type=float, default=10.0, metavar="S", help="with a standby base station up, seconds to wait "
                    "for it to take over after the base station is lost, holding still (the clock stops meanwhile); past that, or "
                    "with no standby, the robot does what --recover and --base-timeout say (default 10)")
    rb.add_argument("--peer-wait", type=float, default=5.0, metavar="S", help="seconds without a new path from a peer that a "
                    "CA-FMM leg waits for the paths of the peers' legs planned before it (the plan's priority order; after 0.5 s "
                    "(half of S if less) it asks the peers for the paths it lacks, once a plan); past "
                    "that it is planned from the paths it has, and the robot says so on stderr (default 5)")
    add_transport_options(rb, "Zenoh endpoint to listen on (default tcp/127.0.0.1:<any>)", "Zenoh endpoint of the base station or router, e.g. tcp/HOST:7447")
    add_ros2_options(rb, "this robot's pose, paths and RSS")
    add_bridge_options(rb)
    rb.set_defaults(func=cmd_robot)


def main(argv=None) -> int:
    """``python -m fleet_robot_agent ARGS``: ``fleet robot ARGS``, parsed by a ``fleet``
    parser that knows that one command (the same usage, help and errors)."""
    p = argparse.ArgumentParser(prog="fleet")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    add_robot_command(sub)
    return run_command(p, ["robot", *(sys.argv[1:] if argv is None else argv)])
