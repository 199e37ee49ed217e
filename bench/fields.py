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
bus's), summed over the team, against the central planner's (``plan`` of the problem on a
fresh cache), in this process, one after the other. Issue 23's target: <= 1.3 x.

Usage: python bench/fields.py [--robots 10 30] [--algorithms ca-fmm dpa-fmm]
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # harness/

import fleet.planning.common as common  # noqa: E402
from fleet.generate import random_office  # noqa: E402
from fleet.mission import problem_of, run_mission  # noqa: E402
from fleet.planning import plan  # noqa: E402
from fleet.scenario import build_grid  # noqa: E402
from fleet_robot_agent.node import RobotAgent  # noqa: E402
from harness.nodes import start_nodes  # noqa: E402

_calls: collections.Counter = collections.Counter()
_secs: collections.Counter = collections.Counter()
_solve = common.field_wall_counts


def _counted(grid, src):
    t = time.thread_time()
    out = _solve(grid, src)
    _calls["coarse"] += 1
    _secs["coarse"] += time.thread_time() - t
    return out


_handler_cpu = [0.0]


def _timed(fn):
    def wrapper(*args, **kwargs):
        t = time.thread_time()
        try:
            return fn(*args, **kwargs)
        finally:
            _handler_cpu[0] += time.thread_time() - t
    return wrapper


def count(n: int, algorithm: str) -> tuple[int, float, int, float, float, float]:
    """(fields, CPU s) offline and in the team's first round, for ``n`` robots and goals,
    then the central planner's CPU s and the robots' planning CPU s."""
    scn = random_office(n, 2)
    _calls.clear()
    _secs.clear()
    run_mission(scn, algorithm)
    off = (_calls["coarse"], _secs["coarse"])
    t = time.thread_time()
    plan(problem_of(scn, build_grid(scn.map)), algorithm)
    central = time.thread_time() - t
    _calls.clear()
    _secs.clear()
    _handler_cpu[0] = 0.0
    _, _, bus = start_nodes(scn, algorithm, "fields", "back", None, None)
    for _ in range(50):  # the round's messages, delivered until every robot has planned
        bus.pump()
    return off[0], off[1], _calls["coarse"], _secs["coarse"], central, _handler_cpu[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[10, 30], help="team sizes (one robot a goal; default 10 30)")
    ap.add_argument("--algorithms", nargs="+", default=["ca-fmm", "dpa-fmm"], help="planners (default ca-fmm dpa-fmm)")
    a = ap.parse_args(argv)
    common.field_wall_counts = _counted  # the planners look it up in the module at each call
    for name in ("on_plan", "on_peer_path", "on_peer_coverage"):
        setattr(RobotAgent, name, _timed(getattr(RobotAgent, name)))
    print("== coverage fields (coarse RSS solves): offline planner vs the team's first plan round (base station + robots)")
    print("   and the robots' planning CPU (their handlers, summed) against the central planner's CPU (target <= 1.3 x)")
    print(f"{'robots':>6} {'algorithm':>9} {'offline':>8} {'CPU s':>6} {'team':>6} {'CPU s':>6} {'robots excess':>13} "
          f"{'robots/offline':>14} {'central CPU s':>13} {'robots CPU s':>12} {'ratio':>6}")
    for n in a.robots:
        for alg in a.algorithms:
            f_off, s_off, f_team, s_team, central, robots = count(n, alg)
            excess = f_team - 2 * f_off  # the base station solves the offline count itself
            print(f"{n:>6} {alg:>9} {f_off:>8} {s_off:>6.2f} {f_team:>6} {s_team:>6.2f} {excess:>13} {(f_team - f_off) / max(f_off, 1):>14.1f} "
                  f"{central:>13.2f} {robots:>12.2f} {robots / central:>6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
