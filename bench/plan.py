"""Planning and signal-field benchmarks (figures printed, ratios against t_fmm).

t_fmm: one scikit-fmm travel_time on the scenario's grid, measured in this run.
- DP-FMM and DPA-FMM plan time for 15 / 30 / 60 / 100 goals (70 x 50 m at 0.25 m).
  Targets: 30 goals <= 100 t_fmm, 100 goals <= 400 t_fmm, growth about linear.
- One RSS field, one transmitter, 700 x 500 cells, 60 walls. Target: <= 1 t_fmm there.

Usage: python bench/plan.py [--goals 15 30 60 100] [--repeat 3] [--only field|plan]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import skfmm

from fleet.fmm import count_fmm_calls
from fleet.generate import random_office
from fleet.grid import Grid
from fleet.mission import problem_of
from fleet.planning import plan
from fleet.scenario import build_grid
from fleet.signal import SignalParams, rss_field


def t_fmm(shape, res, repeat=7) -> float:
    phi = np.ones(shape)
    phi[shape[0] // 2, shape[1] // 2] = -1
    speed = np.ones(shape)
    skfmm.travel_time(phi, speed, dx=res)
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        skfmm.travel_time(phi, speed, dx=res)
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def bench_plan(goal_counts, repeat):
    print("== plan: DP-FMM / DPA-FMM, 70 x 50 m at 0.25 m (280 x 200 cells)")
    tf = t_fmm((200, 280), 0.25)
    print(f"t_fmm = {tf * 1e3:.2f} ms")
    print(f"{'goals':>5} {'algorithm':>9} {'seconds':>8} {'x t_fmm':>8} {'fmm solves':>10} {'target':>8}")
    out = {}
    for n in goal_counts:
        scn = random_office(n, 7)
        prob = problem_of(scn, build_grid(scn.map))
        for alg in ("dp-fmm", "dpa-fmm"):
            ts = []
            for _ in range(repeat):
                c0 = count_fmm_calls()
                t = time.perf_counter()
                plan(prob, alg)
                ts.append(time.perf_counter() - t)
                calls = count_fmm_calls() - c0
            s = statistics.median(ts)
            target = {30: 100, 100: 400}.get(n)
            out[(n, alg)] = s / tf
            print(f"{n:>5} {alg:>9} {s:>8.3f} {s / tf:>8.1f} {calls:>10} {('<= ' + str(target)) if target else '':>8}")
    for alg in ("dp-fmm", "dpa-fmm"):
        ns = [n for n in goal_counts if (n, alg) in out]
        if len(ns) >= 2:
            a, b = ns[0], ns[-1]
            print(f"{alg}: {b} / {a} goals = {b / a:.1f} x the goals, {out[(b, alg)] / out[(a, alg)]:.1f} x the time")


def field_grid() -> Grid:
    """700 x 500 cells at 0.1 m with 60 random walls (vector walls, default thickness)."""
    rng = np.random.default_rng(0)
    res, ny, nx = 0.1, 500, 700
    segs = []
    for k in range(60):
        if k % 2:
            x, y0 = rng.uniform(0, 70), rng.uniform(0, 40)
            segs.append([[x, y0], [x, y0 + rng.uniform(3, 15)]])
        else:
            y, x0 = rng.uniform(0, 50), rng.uniform(0, 60)
            segs.append([[x0, y], [x0 + rng.uniform(3, 15), y]])
    return Grid(np.zeros((ny, nx), np.uint8), res).with_walls(np.array(segs), rng.choice([1, 2], 60, p=[0.7, 0.3]))


def bench_field(repeat=9):
    print("== coverage: one RSS field, 700 x 500 cells at 0.1 m, 60 walls")
    g = field_grid()
    p = SignalParams()
    tx = np.array([35.05, 25.03])
    phi = np.ones(g.shape)
    phi[g.shape[0] // 2, g.shape[1] // 2] = -1
    speed = np.ones(g.shape)
    # The same cells as an image map (no vector walls): the ray-casting raster rule.
    raster = g.with_material(g.material)
    runs = {
        "t_fmm": lambda: skfmm.travel_time(phi, speed, dx=g.resolution),
        "exact (vector walls)": lambda: rss_field(g, p, tx),
        "raster (image map)": lambda: rss_field(raster, p, tx),
    }
    ts: dict[str, list[float]] = {k: [] for k in runs}
    for f in runs.values():
        f()
    # Interleaved, so that a loaded machine slows t_fmm and the fields alike.
    for _ in range(repeat):
        for name, f in runs.items():
            t = time.perf_counter()
            f()
            ts[name].append(time.perf_counter() - t)
    tf = statistics.median(ts.pop("t_fmm"))
    for name, v in ts.items():
        s = statistics.median(v)
        print(f"{name}: t_fmm = {tf * 1e3:.1f} ms, field = {s * 1e3:.1f} ms = {s / tf:.2f} x t_fmm (target <= 1)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--goals", type=int, nargs="+", default=[15, 30, 60, 100])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", choices=["field", "plan"], help="run one of the two benchmarks")
    a = ap.parse_args()
    if a.only != "plan":
        bench_field()
    if a.only != "field":
        bench_plan(a.goals, a.repeat)


if __name__ == "__main__":
    main()
