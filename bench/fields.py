"""Coverage fields solved in the team against the offline planner (issue 23, item 1).

CA-FMM's speed map is the strongest coverage of the sources before a leg (the base
station and the swept points of earlier legs, ``fleet.planning.common.coverage_speed``),
one coarse RSS field a source. The offline planner solves each field once; in the
distributed chain each robot solves, in its own cache, the fields of every predecessor's
trajectory it needs. This counts the coarse RSS solves (their costly part, the wall
counts ``fleet.signal.field_wall_counts`` on the COVERAGE_CELL grid) and their CPU time:

- offline: ``run_mission`` of the scenario;
- the team: the first plan round of the same mission with its nodes in this process on a
  loopback bus (``harness.nodes.start_nodes``: the base station, which plans every path
  itself too, and every robot agent), pumped until every robot has planned.

The excess, team minus offline minus the base station's own share (its count is the
offline one: it plans every path as the offline planner does), is what "each field
computed once in the team" takes away (robot_agent/coverage.py: the robot that plans a
leg sends the fields it adds). Generated offices, seed 2 (as bench/mission.py).

Also the robots' planning CPU: the CPU time of every robot agent's plan, peer-path and
peer-coverage handlers in that round (the codec and transport not counted: they are the
bus's; nor the clock ticks a robot held while it planned, which a peer-path handler
releases: they sense, not plan), summed over the team, against the central planner's (``plan`` of the problem on a
fresh cache), in this process, one after the other, ``--repeats`` times (the medians).
Issue 23's target: <= 1.3 x.

``--image``: the same offices drawn as image maps (no fields go as wall counts; the
fields counted are the planners' rastered RSS solves).

Usage: python bench/fields.py [--robots 10 30] [--algorithms ca-fmm dpa-fmm] [--repeats 5] [--image]
"""

from __future__ import annotations

import argparse
import collections
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # harness/

import fleet.planning.common as common  # noqa: E402
from fleet.generate import random_office  # noqa: E402
from fleet.mission import problem_of, run_mission  # noqa: E402
from fleet.planning import plan  # noqa: E402
from fleet.scenario import build_grid  # noqa: E402
from fleet_robot_agent.node import RobotAgent  # noqa: E402
from harness.imagemap import image_office  # noqa: E402
from harness.nodes import start_nodes  # noqa: E402

_calls: collections.Counter = collections.Counter()
_secs: collections.Counter = collections.Counter()


def _counting(solve):
    """``solve`` (a coverage field's costly part: its wall counts; on an image map, with
    --image, the rastered field) with its calls and CPU time counted."""
    def counted(*args):
        t = time.thread_time()
        out = solve(*args)
        _calls["coarse"] += 1
        _secs["coarse"] += time.thread_time() - t
        return out
    return counted


_handler_cpu = [0.0]
_depth = [0]


def _timed(fn, sign: float = 1.0):
    """``fn`` with its CPU time added to the handlers' (``sign`` -1: taken off it, for
    the clock ticks a peer-path handler releases: sensing, not planning)."""
    def wrapper(*args, **kwargs):
        if sign < 0 and not _depth[0]:
            return fn(*args, **kwargs)  # (a tick of its own: not within a handler)
        _depth[0] += 1
        t = time.thread_time()
        try:
            return fn(*args, **kwargs)
        finally:
            _handler_cpu[0] += sign * (time.thread_time() - t)
            _depth[0] -= 1
    return wrapper


def count(n: int, algorithm: str, repeats: int = 1, image: Path | None = None) -> tuple[int, float, int, float, float, float]:
    """(fields, CPU s) offline and in the team's first round, for ``n`` robots and goals,
    then the central planner's CPU s and the robots' planning CPU s: of ``repeats``
    rounds each (central and team alternating), the medians. ``image``: the office
    drawn as an image map in that folder (harness/imagemap.py)."""
    scn = random_office(n, 2) if image is None else image_office(image, n, 2)
    _calls.clear()
    _secs.clear()
    run_mission(scn, algorithm)
    off = (_calls["coarse"], _secs["coarse"])
    central, robots, team = [], [], []
    for _ in range(repeats):
        t = time.thread_time()
        plan(problem_of(scn, build_grid(scn.map)), algorithm)
        central.append(time.thread_time() - t)
        _calls.clear()
        _secs.clear()
        _handler_cpu[0] = 0.0
        _, _, bus = start_nodes(scn, algorithm, "fields", "back", None, None)
        for _ in range(50):  # the round's messages, delivered until every robot has planned
            bus.pump()
        robots.append(_handler_cpu[0])
        team.append((_calls["coarse"], _secs["coarse"]))
    return off[0], off[1], team[-1][0], statistics.median(s for _, s in team), statistics.median(central), statistics.median(robots)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[10, 30], help="team sizes (one robot a goal; default 10 30)")
    ap.add_argument("--algorithms", nargs="+", default=["ca-fmm", "dpa-fmm"], help="planners (default ca-fmm dpa-fmm)")
    ap.add_argument("--repeats", type=int, default=5, help="rounds of the central planner and of the team, alternating; "
                    "the CPU figures are their medians (default 5: one round's figure swings by 2 x on a shared machine)")
    ap.add_argument("--image", action="store_true", help="the offices drawn as image maps (harness/imagemap.py): no wall "
                    "counts to share, every coverage field rastered; the fields counted are the planners' RSS solves")
    a = ap.parse_args(argv)
    common.field_wall_counts = _counting(common.field_wall_counts)  # the planners look it up in the module at each call
    if a.image:
        common.rss_field = _counting(common.rss_field)
    tmp = tempfile.TemporaryDirectory() if a.image else None
    for name in ("on_plan", "on_peer_path", "on_peer_coverage"):
        setattr(RobotAgent, name, _timed(getattr(RobotAgent, name)))
    RobotAgent.on_clock = _timed(RobotAgent.on_clock, -1.0)  # type: ignore[method-assign]
    print("== coverage fields (coarse RSS solves): offline planner vs the team's first plan round (base station + robots)")
    print("   and the robots' planning CPU (their handlers, summed) against the central planner's CPU (target <= 1.3 x)")
    print(f"{'robots':>6} {'algorithm':>9} {'offline':>8} {'CPU s':>6} {'team':>6} {'CPU s':>6} {'robots excess':>13} "
          f"{'robots/offline':>14} {'central CPU s':>13} {'robots CPU s':>12} {'ratio':>6}")
    for n in a.robots:
        for alg in a.algorithms:
            f_off, s_off, f_team, s_team, central, robots = count(n, alg, a.repeats, None if tmp is None else Path(tmp.name))
            excess = f_team - 2 * f_off  # the base station solves the offline count itself
            print(f"{n:>6} {alg:>9} {f_off:>8} {s_off:>6.2f} {f_team:>6} {s_team:>6.2f} {excess:>13} {(f_team - f_off) / max(f_off, 1):>14.1f} "
                  f"{central:>13.2f} {robots:>12.2f} {robots / central:>6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
