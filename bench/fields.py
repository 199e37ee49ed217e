"""Coverage fields solved in the team against the offline planner (issue 23, item 1).

CA-FMM's speed map is the strongest coverage of the sources before a leg (the base
station and the swept points of earlier legs, ``fleet.planning.common.coverage_speed``),
one coarse RSS field a source. The offline planner solves each field once; in the
distributed chain each robot solves, in its own cache, the fields of every predecessor's
trajectory it needs. This counts the coarse RSS solves (``rss_field`` on the
COVERAGE_CELL grid) and their CPU time:

- offline: ``run_mission`` of the scenario;
- the team: the first plan round of the same mission with its nodes in this process on a
  loopback bus (``harness.nodes.start_nodes``: the base station, which plans every path
  itself too, and every robot agent), pumped until every robot has planned.

The excess, team minus offline minus the base station's own share (its count is the
offline one: it plans every path as the offline planner does), is what "each field
computed once in the team" would take away. Generated offices, seed 2 (as bench/mission.py).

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
from fleet.mission import run_mission  # noqa: E402
from harness.nodes import start_nodes  # noqa: E402

_calls: collections.Counter = collections.Counter()
_secs: collections.Counter = collections.Counter()
_solve = common.rss_field


def _counted(grid, signal, src):
    t = time.thread_time()
    out = _solve(grid, signal, src)
    if grid.resolution >= common.COVERAGE_CELL - 1e-9:
        _calls["coarse"] += 1
        _secs["coarse"] += time.thread_time() - t
    return out


def count(n: int, algorithm: str) -> tuple[int, float, int, float]:
    """(fields, CPU s) offline and in the team's first round, for ``n`` robots and goals."""
    scn = random_office(n, 2)
    _calls.clear()
    _secs.clear()
    run_mission(scn, algorithm)
    off = (_calls["coarse"], _secs["coarse"])
    _calls.clear()
    _secs.clear()
    _, _, bus = start_nodes(scn, algorithm, "fields", "back", None, None)
    for _ in range(50):  # the round's messages, delivered until every robot has planned
        bus.pump()
    return off[0], off[1], _calls["coarse"], _secs["coarse"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[10, 30], help="team sizes (one robot a goal; default 10 30)")
    ap.add_argument("--algorithms", nargs="+", default=["ca-fmm", "dpa-fmm"], help="planners (default ca-fmm dpa-fmm)")
    a = ap.parse_args(argv)
    common.rss_field = _counted  # the planners look it up in the module at each call
    print("== coverage fields (coarse RSS solves): offline planner vs the team's first plan round (base station + robots)")
    print(f"{'robots':>6} {'algorithm':>9} {'offline':>8} {'CPU s':>6} {'team':>6} {'CPU s':>6} {'robots excess':>13} {'robots/offline':>14}")
    for n in a.robots:
        for alg in a.algorithms:
            f_off, s_off, f_team, s_team = count(n, alg)
            excess = f_team - 2 * f_off  # the base station solves the offline count itself
            print(f"{n:>6} {alg:>9} {f_off:>8} {s_off:>6.2f} {f_team:>6} {s_team:>6.2f} {excess:>13} {(f_team - f_off) / max(f_off, 1):>14.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
