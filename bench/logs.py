"""Log-tool benchmarks: rates in messages/s against a bare mcap read of the same file in
the same run.

- bare read: ``mcap.reader.make_reader(f).iter_messages()``, nothing decoded (baseline);
- metrics recompute: ``fleet metrics`` without printing: read the log
  (``fleet_tools.logdata.read_mission_log``, no RSS), rebuild trajectories, visits and map
  epochs, ``fleet.metrics.mission_metrics``;
- replay -> rerun: read the log, write the ``.rrd`` (``fleet_tools.rerun_export.export_rerun``:
  map, RSS heatmap, poses, link graph per tick, plans, events); also with the measured
  RSS series (``fleet replay --rerun --rss``: every RSS report parsed);
- ``fleet replay --rerun``: the whole command (timeline, summaries, metrics, export).
Each figure is the best of ``--repeat`` runs. Target: metrics and replay >= 0.3 x bare.
The last rows split out what the fleet core's link evaluation (``fleet.metrics``, the
signal model over every robot pair at every sample) and the reading alone cost.

The log is a real mission (``fleet mission``, processes over Zenoh) on a random office,
unless ``--log`` names one.

Usage: python bench/logs.py [--goals 4 10] [--algorithm dp-fmm] [--repeat 5] [--log FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml


def best(fn, repeat: int) -> float:
    b = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        b = min(b, time.perf_counter() - t)
    return b


def make_log(tmp: Path, goals: int, seed: int, algorithm: str) -> Path:
    from fleet.generate import random_office
    from fleet.scenario import scenario_to_dict

    scn = random_office(goals, seed)
    path = tmp / f"bench-g{goals}.yaml"
    path.write_text(yaml.safe_dump(scenario_to_dict(scn), sort_keys=False))
    log = tmp / f"bench-g{goals}.mcap"
    p = subprocess.run([sys.executable, "-m", "fleet", "mission", str(path), "-a", algorithm, "--log", str(log)], capture_output=True, text=True, timeout=900)
    if p.returncode != 0:
        raise SystemExit(f"mission failed:\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    return log


def bench_log(log: Path, repeat: int, tmp: Path) -> None:
    from mcap.reader import make_reader

    from fleet_tools.cli import main
    from fleet_tools.logdata import link_states, map_epochs, read_mission_log, recompute_metrics, tick_times
    from fleet_tools.rerun_export import export_rerun

    def bare():
        with open(log, "rb") as f:
            return sum(1 for _ in make_reader(f).iter_messages())

    def metrics():
        return recompute_metrics(read_mission_log(log, rss=False))

    out = tmp / "bench.rrd"

    def to_rerun(rss=False):
        ml = read_mission_log(log, rss=rss)
        export_rerun(ml, out, epochs=map_epochs(ml.scenario, ml.wall_epochs))

    def cli():
        with contextlib.redirect_stdout(io.StringIO()):
            assert main(["replay", str(log), "--rerun", str(out)]) == 0

    n = bare()
    ml = read_mission_log(log, rss=False)
    epochs = map_epochs(ml.scenario, ml.wall_epochs)
    ticks = tick_times(ml)
    to_rerun()  # first call pays rerun's start-up; not what the rate is about
    print(f"== {log.name}: {n} messages, {ml.n_robots} robots, {ml.n_goals} goals, {ml.end_time:.1f} s simulated, {log.stat().st_size / 1e6:.2f} MB")
    rows = [
        ("bare mcap read", best(bare, repeat)),
        ("metrics recompute", best(metrics, repeat)),
        ("replay -> rerun", best(to_rerun, repeat)),
        ("replay -> rerun with RSS", best(lambda: to_rerun(True), repeat)),
        ("fleet replay --rerun", best(cli, repeat)),
    ]
    # The parts spent in the fleet core (link evaluation of the signal model), for the split.
    core = [
        ("  of metrics: mission_metrics", best(lambda: recompute_metrics(ml, epochs), repeat)),
        ("  of replay: links per tick", best(lambda: link_states(ml.rows, ticks, epochs, ml.base, ml.signal, with_links=True), repeat)),
        ("  reading: read_mission_log", best(lambda: read_mission_log(log, rss=False), repeat)),
    ]
    t_bare = rows[0][1]
    print(f"{'what':<30} {'best s':>8} {'messages/s':>11} {'x bare':>7}")
    for name, t in rows + core:
        print(f"{name:<30} {t:>8.4f} {n / t:>11.0f} {t_bare / t:>7.2f}")
    print(f"rrd size {out.stat().st_size / 1e6:.2f} MB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--goals", type=int, nargs="+", default=[4, 10], help="goal counts of the generated missions (default 4 10)")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--algorithm", default="dp-fmm", help="planner of the generated missions (default dp-fmm: one robot per goal)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--log", action="append", help="benchmark this log instead (repeatable)")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        logs = [Path(p) for p in a.log] if a.log else [make_log(tmp, g, a.seed, a.algorithm) for g in a.goals]
        for log in logs:
            bench_log(log, a.repeat, tmp)
            print()


if __name__ == "__main__":
    main()
