"""Field workloads of issue 21: chain-vrp against DPA-FMM (and FMM), every target met or
missed with its figure, ratios measured in one run, and the gap to the lower bound.

1. Full teams: ``fleet experiment --goals 15 20 30 --runs R --seed 0``: d_tot <= 0.90 x
   DPA-FMM's, d_max <= DPA-FMM's, goal_link 1.0, C_min >= DPA-FMM's - 0.02 (means per N).
2. Few robots: ``--goals 30 60 --robots 8 --runs R2 --seed 0``: T <= 0.75 x DPA-FMM's,
   d_tot <= DPA-FMM's, goal_link 1.0.
3. Hand-drawn floors (bench/floors/corridor-l.yaml, warehouse.yaml): d_tot <= FMM's.
4. Planning time at 30 goals <= 2 x DPA-FMM's (each planner from a cold field cache,
   the same scenarios, alternating); 300 goals, 30 robots, 140 x 100 m (seed 2): plan in
   <= 60 s, T <= 0.75 x DPA-FMM's.

Usage: python bench/field.py [--runs 50] [--runs-few 20] [--skip-sweeps] [--skip-big] [--jobs N]
       [--csv-full runs.csv] [--csv-few few.csv] [--only floors|timing|big]
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
OURS, DPA = "chain-vrp", "dpa-fmm"


def _sweep(goals, runs, robots, jobs, csv_in=None):
    if csv_in:
        return list(csv.DictReader(open(csv_in)))
    path = str(Path(tempfile.mkdtemp()) / "runs.csv")
    argv = [sys.executable, "-m", "fleet", "experiment", "--goals", *map(str, goals), "--runs", str(runs), "--seed", "0", "--csv", path, "--quiet"]
    if robots:
        argv += ["--robots", str(robots)]
    if jobs:
        argv += ["--jobs", str(jobs)]
    t = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
    print(f"  ({' '.join(argv[3:-3])}: {time.perf_counter() - t:.0f} s wall, shared machine)")
    return list(csv.DictReader(open(path)))


def _mean(rows, n, alg, key):
    v = [float(r[key]) for r in rows if int(r["goals"]) == n and r["algorithm"] == alg and not r.get("error")]
    return sum(v) / len(v) if v else float("nan")


def _check(results, text, ok):
    results.append(ok)
    print(f"  {'MET   ' if ok else 'MISSED'} {text}")


def _gap_lines(rows, n):
    b = {k: _mean(rows, n, "lower-bound", k) for k in ("d_tot", "d_max", "T")}
    print(f"  N={n} lower bound: d_tot {b['d_tot']:.1f} m, d_max {b['d_max']:.1f} m, T {b['T']:.1f} s")
    for alg in ("fmm", DPA, OURS):
        if _mean(rows, n, alg, "d_tot") == _mean(rows, n, alg, "d_tot"):
            print(f"    gap of {alg:<10}" + ", ".join(f"{k} {100 * (_mean(rows, n, alg, k) / b[k] - 1):+.0f} %" for k in b)
                  + f"  (goal_link {_mean(rows, n, alg, 'goal_link'):.3f})")


def full_teams(results, runs, jobs, csv_in=None):
    print(f"\n1. full teams, --goals 15 20 30 --runs {runs} --seed 0" + (f" (rows of {csv_in})" if csv_in else ""))
    rows = _sweep([15, 20, 30], runs, None, jobs, csv_in)
    for n in (15, 20, 30):
        m = {k: (_mean(rows, n, OURS, k), _mean(rows, n, DPA, k)) for k in ("d_tot", "d_max", "goal_link", "C_min", "T", "R")}
        print(f"  N={n}: ours / DPA-FMM: d_tot {m['d_tot'][0]:.1f} / {m['d_tot'][1]:.1f}, d_max {m['d_max'][0]:.1f} / {m['d_max'][1]:.1f}, "
              f"T {m['T'][0]:.1f} / {m['T'][1]:.1f}, C_min {m['C_min'][0]:.3f} / {m['C_min'][1]:.3f}, R {m['R'][0]:.1f} / {m['R'][1]:.1f}")
        _check(results, f"N={n} d_tot ratio {m['d_tot'][0] / m['d_tot'][1]:.3f} <= 0.90", m["d_tot"][0] <= 0.90 * m["d_tot"][1])
        _check(results, f"N={n} d_max {m['d_max'][0]:.1f} <= DPA-FMM's {m['d_max'][1]:.1f}", m["d_max"][0] <= m["d_max"][1])
        _check(results, f"N={n} goal_link {m['goal_link'][0]:.4f} == 1.0", m["goal_link"][0] >= 1.0 - 1e-9)
        _check(results, f"N={n} C_min {m['C_min'][0]:.3f} >= DPA-FMM's - 0.02 = {m['C_min'][1] - 0.02:.3f}", m["C_min"][0] >= m["C_min"][1] - 0.02)
        _gap_lines(rows, n)


def few_robots(results, runs, jobs, csv_in=None):
    print(f"\n2. few robots, --goals 30 60 --robots 8 --runs {runs} --seed 0" + (f" (rows of {csv_in})" if csv_in else ""))
    rows = _sweep([30, 60], runs, 8, jobs, csv_in)
    for n in (30, 60):
        m = {k: (_mean(rows, n, OURS, k), _mean(rows, n, DPA, k)) for k in ("d_tot", "T", "goal_link", "C_min")}
        print(f"  N={n}: ours / DPA-FMM: T {m['T'][0]:.1f} / {m['T'][1]:.1f}, d_tot {m['d_tot'][0]:.1f} / {m['d_tot'][1]:.1f}, "
              f"goal_link {m['goal_link'][0]:.3f} / {m['goal_link'][1]:.3f}, C_min {m['C_min'][0]:.3f} / {m['C_min'][1]:.3f}")
        _check(results, f"N={n} T ratio {m['T'][0] / m['T'][1]:.3f} <= 0.75 (all runs)", m["T"][0] <= 0.75 * m["T"][1])
        _check(results, f"N={n} d_tot ratio {m['d_tot'][0] / m['d_tot'][1]:.3f} <= 1.0 (all runs)", m["d_tot"][0] <= m["d_tot"][1])
        _check(results, f"N={n} goal_link {m['goal_link'][0]:.4f} == 1.0", m["goal_link"][0] >= 1.0 - 1e-9)
        # Like with like: a planner that serves fewer goals is not better for its shorter T.
        served = (n * m["goal_link"][0], n * m["goal_link"][1])
        print(f"  N={n}: goals visited connected per run: ours {served[0]:.1f}, DPA-FMM {served[1]:.1f} of {n}; d_tot per goal so served: "
              f"{m['d_tot'][0] / served[0]:.1f} / {m['d_tot'][1] / served[1]:.1f} m (ratio {m['d_tot'][0] / served[0] / (m['d_tot'][1] / served[1]):.3f}, not a target)")
        # DPA-FMM leaves goals unserved with 8 robots: its T and d_tot are then those of a
        # smaller job. The same ratios on the runs where it visits every goal connected:
        full = {r["run"] for r in rows if int(r["goals"]) == n and r["algorithm"] == DPA and not r.get("error") and float(r["goal_link"]) >= 1.0 - 1e-9}
        sub = [r for r in rows if r["run"] in full]
        if full:
            t = (_mean(sub, n, OURS, "T"), _mean(sub, n, DPA, "T"))
            d = (_mean(sub, n, OURS, "d_tot"), _mean(sub, n, DPA, "d_tot"))
            print(f"  N={n}, the {len(full)} runs where DPA-FMM visits every goal connected: T {t[0]:.1f} / {t[1]:.1f}, d_tot {d[0]:.1f} / {d[1]:.1f}")
            _check(results, f"N={n} T ratio {t[0] / t[1]:.3f} <= 0.75 (runs DPA-FMM serves whole)", t[0] <= 0.75 * t[1])
            _check(results, f"N={n} d_tot ratio {d[0] / d[1]:.3f} <= 1.0 (runs DPA-FMM serves whole)", d[0] <= d[1])
        else:
            print(f"  N={n}: DPA-FMM leaves goals unserved on every run")
        _gap_lines(rows, n)


def floors(results):
    from fleet.mission import field_cache, run_mission
    from fleet.scenario import load_scenario

    print("\n3. hand-drawn floors")
    for name in ("corridor-l", "warehouse"):
        scn = load_scenario(HERE / "floors" / f"{name}.yaml")
        cache = field_cache(scn)
        m = {alg: run_mission(scn, alg, cache).metrics for alg in ("fmm", "ca-fmm", DPA, OURS)}
        print(f"  {name}: d_tot FMM {m['fmm'].d_tot:.1f}, DPA-FMM {m[DPA].d_tot:.1f}, ours {m[OURS].d_tot:.1f}; C_mean FMM {m['fmm'].C_mean:.3f}, "
              f"CA-FMM {m['ca-fmm'].C_mean:.3f}; goal_link ours {m[OURS].goal_link:.3f}")
        _check(results, f"{name} d_tot {m[OURS].d_tot:.1f} <= FMM's {m['fmm'].d_tot:.1f}", m[OURS].d_tot <= m["fmm"].d_tot)


def _plan_time(scn, alg):
    from fleet.mission import field_cache, problem_of
    from fleet.planning import plan

    cache = field_cache(scn)
    prob = problem_of(scn, cache.grid)
    t, c = time.perf_counter(), time.process_time()
    p = plan(prob, alg, cache)
    # CPU seconds too: on a shared machine the load swings within a run, so the wall-clock
    # ratio of two planners run one after the other swings with it.
    return time.perf_counter() - t, time.process_time() - c, p


def timing(results, big, small=True):
    from fleet.generate import random_office

    print("\n4. planning time (cold field cache each; shared, loaded machine: ratios only)")
    if not small:
        tot = {OURS: 1.0, DPA: 1.0}
        big_only(results)
        return
    tot = {OURS: 0.0, DPA: 0.0}
    for s in range(5):
        scn = random_office(30, 100 + s)
        for alg in (DPA, OURS) if s % 2 else (OURS, DPA):
            tot[alg] += _plan_time(scn, alg)[0]
    r = tot[OURS] / tot[DPA]
    _check(results, f"30 goals: planning time ratio ours / DPA-FMM {r:.2f} <= 2.0 (5 offices)", r <= 2.0)
    if big:
        big_only(results)


def big_only(results):
    from fleet.generate import random_office
    from fleet.metrics import mission_metrics
    from fleet.simulate import simulate

    scn = random_office(300, 2, width=140.0, height=100.0, n_robots=30)
    m, t, cpu = {}, {}, {}
    for alg in (OURS, DPA):
        t[alg], cpu[alg], p = _plan_time(scn, alg)
        tr = simulate(p, scn.speed)
        from fleet.scenario import build_grid

        m[alg] = mission_metrics(tr.rows, tr.visits, len(scn.goals), scn.base_station, scn.signal, [(0.0, build_grid(scn.map))])
        print(f"  {alg}: planned in {t[alg]:.1f} s", flush=True)
    mo, md = m[OURS], m[DPA]
    print(f"  300 goals, 30 robots, 140 x 100 m: plan {t[OURS]:.1f} s (DPA-FMM {t[DPA]:.1f} s, ratio {t[OURS] / t[DPA]:.2f}); T {mo.T:.0f} / {md.T:.0f} s, "
          f"d_max {mo.d_max:.0f} / {md.d_max:.0f} m, d_tot {mo.d_tot:.0f} / {md.d_tot:.0f} m, goal_link {mo.goal_link:.3f} / {md.goal_link:.3f}")
    print(f"  CPU time: chain-vrp {cpu[OURS]:.1f} s, DPA-FMM {cpu[DPA]:.1f} s (ratio {cpu[OURS] / cpu[DPA]:.2f}; the wall ratio swings with the load)")
    _check(results, f"300 goals: plan {t[OURS]:.1f} s <= 60 s (loaded machine)", t[OURS] <= 60.0)
    _check(results, f"300 goals: T ratio {mo.T / md.T:.3f} <= 0.75", mo.T <= 0.75 * md.T)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--runs-few", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=0)
    ap.add_argument("--skip-sweeps", action="store_true")
    ap.add_argument("--skip-big", action="store_true")
    ap.add_argument("--only", choices=("floors", "timing", "big"), help="run one part only")
    ap.add_argument("--csv-full", help="rows of a finished `fleet experiment --goals 15 20 30 --csv` instead of running it")
    ap.add_argument("--csv-few", help="rows of a finished `fleet experiment --goals 30 60 --robots 8 --csv` instead of running it")
    a = ap.parse_args()
    results: list[bool] = []
    if a.only:
        {"floors": lambda: floors(results), "timing": lambda: timing(results, False), "big": lambda: big_only(results)}[a.only]()
        print(f"\n{sum(results)} of {len(results)} targets met")
        return 0
    if not a.skip_sweeps:
        full_teams(results, a.runs, a.jobs, a.csv_full)
        few_robots(results, a.runs_few, a.jobs, a.csv_few)
    floors(results)
    timing(results, not a.skip_big)
    print(f"\n{sum(results)} of {len(results)} targets met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
