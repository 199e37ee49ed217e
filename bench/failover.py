"""Base-station failover campaign (issue 20's targets; real processes on loopback).

Every run is what ``fleet mission --standby`` starts (harness/failover.py): a router
process, a primary and a standby base station, the robots. Over planners x seeds of
generated offices:

- kill: the primary SIGKILLed at a random tick before the last visit (seeded); the
  mission must complete (exit 0, every goal visited) with the same trajectories,
  visits and metrics as the same mission without the fault (run just before it);
  kill -> first tick under the new term (observer receive time);
- stop: the primary SIGSTOPped at a random tick and SIGCONTed once the standby took
  over: the old primary must exit 6 (stepped down), no message of the old term obeyed
  (the same mission as without the fault); SIGSTOP -> first new tick vs the lease;
- cost: a healthy mission of ``--cost-robots`` robots with and without a standby, the
  ratio of the base station's mission wall times (``fleet.result`` ``wall_s``), both
  measured in this run.

Usage: python bench/failover.py [--planners dpa-fmm ...] [--seeds 10] [--first-seed 0]
                                [--goals 5] [--stops 10] [--cost-robots 30] [--json FILE]
The machine may be loaded by other work: the timings say so next to them.
"""

from __future__ import annotations

import argparse
import json
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: harness/

from fleet.generate import random_office  # noqa: E402
from fleet.planning import ALGORITHMS  # noqa: E402
from fleet.scenario import scenario_to_dict  # noqa: E402
from fleet_tools.logdata import read_mission_log  # noqa: E402
from harness.failover import run_failover, same_mission  # noqa: E402

LEASE_S = 2.0  # the link lease of the defaults (fleet.transport)


def _office(d: Path, goals: int, seed: int, robots: int | None = None) -> str:
    scn = scenario_to_dict(random_office(goals, seed=seed))
    if robots is not None:
        x, y = scn["robots"][0] if scn.get("robots") else scn["base_station"]
        scn["robots"] = [[x, y] for _ in range(robots)]
    p = d / f"office-g{goals}-s{seed}-{robots or 'n'}.yaml"
    p.write_text(yaml.safe_dump(scn, sort_keys=False))
    return str(p)


def _last_visit_tick(log: Path) -> int:
    ml = read_mission_log(log, rss=False)
    return int(max(v.time for v in ml.visits) / ml.dt) if ml.visits else 1


def _complete(run) -> bool:
    ml = read_mission_log(run.standby_log, rss=False)
    return run.code == 0 and {v.goal for v in ml.visits} == set(range(ml.n_goals))


def _reference(scn: str, alg: str, d: Path):
    """The mission without a fault; one where the standby took over all the same (the
    loaded machine starved the primary past its lease: a real hang) is no reference, and is
    run again (twice at most)."""
    for k in range(3):
        ref = run_failover(scn, alg, d / f"try{k}")
        if ref.takeover is None and ref.primary_code == 0:
            return ref, k
    return ref, k


def _stats(xs: list[float]) -> str:
    return f"median {statistics.median(xs):.3f} s, max {max(xs):.3f} s (n = {len(xs)})" if xs else "-"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planners", nargs="+", choices=tuple(ALGORITHMS), default=list(ALGORITHMS))
    ap.add_argument("--seeds", type=int, default=10, help="generated offices per planner (seeds 0..N-1, default 10)")
    ap.add_argument("--first-seed", type=int, default=0, help="start the seeds (and the SIGSTOP runs' seeds) here, to extend an earlier run (default 0)")
    ap.add_argument("--goals", type=int, default=5, help="goals per office (default 5)")
    ap.add_argument("--stops", type=int, default=10, help="SIGSTOP/SIGCONT runs (seeds 0..N-1, planner dpa-fmm; default 10)")
    ap.add_argument("--cost-robots", type=int, default=30, help="robots of the healthy mission the standby's cost is measured on (0: skip)")
    ap.add_argument("--json", metavar="FILE", help="write every run as JSON")
    a = ap.parse_args(argv)
    rows: list[dict] = []
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        refs: dict = {}
        for alg in a.planners:
            for seed in range(a.first_seed, a.first_seed + a.seeds):
                scn = _office(d, a.goals, seed)
                ref, retried = _reference(scn, alg, d / f"ref-{alg}-{seed}")
                if retried:
                    print(f"ref   {alg:<8} seed {seed}: {retried} reference run(s) had a takeover without a fault (the primary starved past its lease); run again", flush=True)
                refs[(alg, seed)] = (scn, ref)
                tick = random.Random(f"{alg}-{seed}").randrange(0, max(1, _last_visit_tick(ref.log)))
                run = run_failover(scn, alg, d / f"kill-{alg}-{seed}", fault="kill", at_tick=tick)
                diff = same_mission(ref.log, run.standby_log)
                row = {"case": "kill", "planner": alg, "seed": seed, "tick": tick, "code": run.code, "complete": _complete(run),
                       "same": not diff, "diff": diff, "takeover_s": run.takeover_s, "announce_s": run.announce_s, "ref_code": ref.code}
                rows.append(row)
                print(f"kill  {alg:<8} seed {seed}  tick {tick:4d}  exit {run.code}  complete {row['complete']}  same {row['same']}  "
                      f"kill->new tick {run.takeover_s if run.takeover_s is None else round(run.takeover_s, 3)} s  "
                      f"kill->takeover event {run.announce_s if run.announce_s is None else round(run.announce_s, 3)} s", flush=True)
        for seed in range(a.first_seed, a.first_seed + a.stops):
            alg = "dpa-fmm"
            scn, ref = refs.get((alg, seed)) or (None, None)
            if scn is None:
                scn = _office(d, a.goals, seed)
                ref, _ = _reference(scn, alg, d / f"ref-{alg}-{seed}")
            tick = random.Random(f"stop-{seed}").randrange(0, max(1, _last_visit_tick(ref.log)))
            run = run_failover(scn, alg, d / f"stop-{seed}", fault="stop", at_tick=tick)
            diff = same_mission(ref.log, run.standby_log)
            row = {"case": "stop", "planner": alg, "seed": seed, "tick": tick, "code": run.code, "old_primary_code": run.primary_code,
                   "complete": _complete(run), "same": not diff, "diff": diff, "takeover_s": run.takeover_s, "old_term_seen_after": run.old_term_after}
            rows.append(row)
            print(f"stop  {alg:<8} seed {seed}  tick {tick:4d}  exit {run.code}  old primary exit {run.primary_code}  same {row['same']}  "
                  f"stop->new tick {run.takeover_s if run.takeover_s is None else round(run.takeover_s, 3)} s  "
                  f"old-term messages on the wire after the takeover {run.old_term_after} (none obeyed: same mission)", flush=True)
        cost = None
        if a.cost_robots:
            scn = _office(d, a.goals, 0, robots=a.cost_robots)
            walls = {}
            for standby in (False, True, False, True):
                r = run_failover(scn, "dpa-fmm", d / f"cost-{standby}-{len(walls)}", standby=standby, timeout=900.0)
                ml = read_mission_log(r.log, rss=False)
                walls.setdefault(standby, []).append(float(ml.result["wall_s"]) if ml.result else float("nan"))
            cost = {"robots": a.cost_robots, "without": walls[False], "with": walls[True],
                    "ratio": statistics.mean(walls[True]) / statistics.mean(walls[False])}
            print(f"cost  {a.cost_robots} robots: mission wall time with a standby / without = {cost['ratio']:.3f} "
                  f"(mean of 2 each, interleaved, same run)", flush=True)
    kills = [r for r in rows if r["case"] == "kill"]
    stops = [r for r in rows if r["case"] == "stop"]
    print()
    print("| target | figure |")
    print("|---|---|")
    print(f"| SIGKILL of the primary at a random tick: every mission completes, every goal visited | "
          f"{sum(r['complete'] for r in kills)} of {len(kills)} ({len(a.planners)} planners x {a.seeds} seeds, {a.goals} goals) |")
    print(f"| ... trajectories, visits and metrics identical to the run without the fault | {sum(r['same'] for r in kills)} of {len(kills)} |")
    print(f"| kill -> first tick under the new term (target: median <= 0.3 s, max <= 1 s) | {_stats([r['takeover_s'] for r in kills if r['takeover_s'] is not None])} |")
    print(f"| kill -> the takeover event (the standby leads; the tick then waits for the robots' answers to the tick under way) | "
          f"{_stats([r['announce_s'] for r in kills if r.get('announce_s') is not None])} |")
    print(f"| SIGSTOP -> first tick under the new term (target <= lease {LEASE_S:g} s + 1 s) | {_stats([r['takeover_s'] for r in stops if r['takeover_s'] is not None])} |")
    print(f"| SIGSTOP/SIGCONT: old primary exits 6 (stepped down), no old-term message obeyed | "
          f"{sum(r['old_primary_code'] == 6 and r['same'] for r in stops)} of {len(stops)} |")
    if cost:
        print(f"| a standby's cost on a healthy {cost['robots']}-robot mission (target <= 1.1 x) | {cost['ratio']:.3f} x |")
    print(f"\n{len(rows)} fault runs in {time.monotonic() - t0:.0f} s (a shared, loaded machine: timings are indicative)")
    if a.json:
        Path(a.json).write_text(json.dumps({"runs": rows, "cost": cost}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
