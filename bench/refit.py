"""Online refit benchmark (issue 13): a building the prior got wrong, with and without
``fleet mission --refit``.

Generated offices (seeds 0..N-1, ``--goals`` goals, ``--robots-per-goal`` robots a goal at
the base station: with one a goal, DPA-FMM's relay chains in this building are too short
for the far goals, which stay unserved) whose world is
another building: walls 6 dB, both exponents 2.0, L0 4 dB above the prior's. DPA-FMM
plans from the prior (the scenario's ``signal``). Each office runs twice as real
processes over Zenoh (``fleet mission``), without and with ``--refit``; the metrics are
the base station's, judged under the world's model. Printed, per office and on average:

- goal_link and C_mean under the world's model, without and with refit
  (targets: goal_link >= 0.98 on average with refit; C_mean higher than without), and,
  for reference, the oracle: DPA-FMM planned with the world's model from the start
  (offline, ``run_mission``), what a perfect refit at t = 0 would give;
- the last fit's error against the world: |wall_db|, |n_los|, |n_nlos|, |l0_db|
  (targets: walls within 1 dB, exponents within 0.15);
- mission wall time (the mission loop, after every robot joined), end to end, and the
  CPU time of all the mission's processes, with refit over without (target <= 1.3),
  and the simulated mission time T of each (a connected deployment takes longer);
- the refit's own cost per 10 k samples: wall crossings of new segments, and one fit
  (on the RSS reports of the first office's refit log).

With ``--seeds S [S ...]``, instead: the same offices with refit in one process
(``harness.nodes``, whose refits are the processes' message for message), once per mission
seed, with the refit margin (``RefitConfig.margin``, ``--refit-margin``) at 1 and at 0:
goal_link, C_mean, T summed over the offices and the replans, per seed and margin.

Usage: python bench/refit.py [--offices 20] [--goals 6] [--robots-per-goal 2] [--quick] [--seeds 0 1 2]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleet.fit import report_samples  # noqa: E402
from fleet.generate import random_office  # noqa: E402
from fleet.mission import run_mission as offline_mission  # noqa: E402
from fleet.recording import read_log  # noqa: E402
from fleet.refit import SampleWindow, refit  # noqa: E402
from fleet.scenario import build_grid, scenario_from_dict, scenario_to_dict  # noqa: E402


def world_office(n_goals: int, seed: int, robots_per_goal: int = 2) -> dict:
    """The generated office as a scenario mapping whose world is the other building, with
    ``robots_per_goal`` robots a goal at the base station (in this building a connected
    chain to the far goals needs more relays than one robot a goal gives)."""
    d = scenario_to_dict(random_office(n_goals, seed))
    d["robots"] = [list(d["base_station"]) for _ in range(robots_per_goal * n_goals)]
    prior = scenario_from_dict(d, check=False).signal
    d["world"] = {"signal": {"wall_db": 6.0, "n_los": 2.0, "n_nlos": 2.0, "l0_db": prior.l0_db + 4.0}}
    return d


def run_mission(path: Path, log: Path, refit_on: bool) -> dict:
    argv = [sys.executable, "-m", "fleet", "mission", str(path), "-a", "dpa-fmm", "--log", str(log), "--timeout", "1800"]
    if refit_on:
        argv.append("--refit")
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    p = subprocess.run(argv, capture_output=True, text=True, timeout=2400)
    total = time.perf_counter() - t
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode not in (0, 5):
        raise SystemExit(f"{path}: fleet mission{' --refit' if refit_on else ''} failed ({p.returncode}):\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    lg = read_log(log)
    res = lg.metadata["fleet.result"]
    fits = [m.obj for m in lg.messages if m.topic.endswith("/base/refit")]
    ok = [f for f in fits if not f.get("error")]
    return {
        "goal_link": float(res["goal_link"]),
        "C_mean": float(res["C_mean"]),
        "T": float(res["T"]),
        "wall": float(res["wall_s"]),
        "total": total,
        "cpu": (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime),
        "refits": len(fits),
        "replans": sum(1 for f in ok if f["replan"]),
        "last": ok[-1]["params"] if ok else None,
        "log": log,
    }


def refit_cost(scn_dict: dict, log: Path, n: int = 10_000) -> tuple[float, float, float, int]:
    """(crossings s, fit s, fit s at the full 20 k window, samples used) per ``n`` samples of a mission's RSS."""
    scn = scenario_from_dict(scn_dict)
    grid = build_grid(scn.map)
    reps = [m.obj for m in read_log(log).messages if m.topic.endswith("/rss")]
    tx, rx, rss, t, link = report_samples(reps)
    m = min(n, len(rss))
    w = SampleWindow(20_000)
    t0 = time.perf_counter()
    w.add(grid, tx[:m], rx[:m], rss[:m], t[:m], link[:m])
    t_cross = time.perf_counter() - t0
    t0 = time.perf_counter()
    refit(w, scn.signal)
    t_fit = time.perf_counter() - t0
    w.add(grid, tx[m:], rx[m:], rss[m:], t[m:], link[m:])
    t0 = time.perf_counter()
    refit(w, scn.signal)
    t_full = time.perf_counter() - t0
    return t_cross * n / m, t_fit * n / m, t_full * n / max(len(w), 1), m


def by_seed(offices: int, goals: int, robots_per_goal: int, seeds: list[int]) -> None:
    """The refit in one process per mission seed, with margin 1 and 0 (see the module doc)."""
    import functools

    sys.path.insert(0, str(ROOT))  # the repository root: harness/
    import harness.nodes as nodes
    from fleet.refit import RefitConfig
    from fleet_basestation.node import BaseStation

    print(f"== refit in one process: {offices} offices x {goals} goals, {robots_per_goal * goals} robots, by mission seed and refit margin")
    print(f"{'seed':>4} {'margin':>6} {'goal_link':>9} {'offices < 1':>12} {'C_mean':>7} {'T sum s':>8} {'replans':>7}")
    scns = [scenario_from_dict(world_office(goals, k, robots_per_goal)) for k in range(offices)]
    made = nodes.BaseStation
    try:
        for seed in seeds:
            nodes.BaseStation = functools.partial(BaseStation, seed=seed)
            for margin in (1.0, 0.0):
                gl, c, t, rep, low = [], [], 0.0, 0, []
                for k, scn in enumerate(scns):
                    base, _ = nodes.run_nodes(scn, "dpa-fmm", f"seed{seed}", refit=RefitConfig(margin=margin))
                    m = base.metrics()
                    gl.append(m.goal_link)
                    c.append(m.C_mean)
                    t += m.T
                    rep += sum(1 for r in base.refits if r.get("replan"))
                    if m.goal_link < 1.0:
                        low.append(k)
                print(f"{seed:>4} {margin:>6g} {statistics.fmean(gl):>9.3f} {str(low or '-'):>12} {statistics.fmean(c):>7.3f} {t:>8.1f} {rep:>7}", flush=True)
    finally:
        nodes.BaseStation = made


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--offices", type=int, default=20, help="generated offices, seeds 0..N-1 (default 20)")
    ap.add_argument("--goals", type=int, default=6, help="goals per office (default 6)")
    ap.add_argument("--robots-per-goal", type=int, default=2, help="robots a goal, at the base station (default 2)")
    ap.add_argument("--quick", action="store_true", help="4 offices")
    ap.add_argument("--seeds", type=int, nargs="+", metavar="S", help="instead: the refit in one process per mission seed, with refit margin 1 and 0")
    a = ap.parse_args()
    if a.quick:
        a.offices = 4
    if a.seeds:
        by_seed(a.offices, a.goals, a.robots_per_goal, a.seeds)
        return 0
    print(f"== refit: {a.offices} offices x {a.goals} goals, {a.robots_per_goal * a.goals} robots; world walls 6 dB, n 2.0 / 2.0, L0 +4 dB; "
          "DPA-FMM from the prior")
    print(f"{'seed':>4} {'gl off':>6} {'gl on':>6} {'gl orc':>6} {'C off':>6} {'C on':>6} {'C orc':>6} {'|dwall|':>7} {'|dnlos|':>7} {'|dnnlos|':>8} {'|dL0|':>6} "
          f"{'refits':>6} {'replans':>7} {'T off':>6} {'T on':>6} {'wall off':>8} {'wall on':>7} {'ratio':>5} {'cpu ratio':>9}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cost = None
        for s in range(a.offices):
            d = world_office(a.goals, s, a.robots_per_goal)
            world = d["world"]["signal"]
            path = Path(tmp) / f"w{s}.yaml"
            path.write_text(yaml.safe_dump(d, sort_keys=False))
            off = run_mission(path, Path(tmp) / f"w{s}-off.mcap", False)
            on = run_mission(path, Path(tmp) / f"w{s}-on.mcap", True)
            oracle = offline_mission(scenario_from_dict(dict(d, signal=dict(d.get("signal") or {}, **world))), "dpa-fmm").metrics
            on["oracle_gl"], on["oracle_C"] = oracle.goal_link, oracle.C_mean
            last = on["last"] or {}
            err = {k: abs(last[k] - world[k]) if k in last else float("nan") for k in ("wall_db", "n_los", "n_nlos", "l0_db")}
            rows.append((off, on, err))
            print(f"{s:>4} {off['goal_link']:>6.3f} {on['goal_link']:>6.3f} {on['oracle_gl']:>6.3f} {off['C_mean']:>6.3f} {on['C_mean']:>6.3f} {on['oracle_C']:>6.3f} "
                  f"{err['wall_db']:>7.3f} "
                  f"{err['n_los']:>7.3f} {err['n_nlos']:>8.3f} {err['l0_db']:>6.3f} {on['refits']:>6} {on['replans']:>7} {off['T']:>6.1f} {on['T']:>6.1f} "
                  f"{off['wall']:>8.1f} {on['wall']:>7.1f} {on['wall'] / off['wall']:>5.2f} {on['cpu'] / off['cpu']:>9.2f}", flush=True)
            if cost is None:
                cost = refit_cost(d, on["log"])

    def mean(xs):
        return statistics.fmean(xs)

    gl_off, gl_on = mean([r[0]["goal_link"] for r in rows]), mean([r[1]["goal_link"] for r in rows])
    c_off, c_on = mean([r[0]["C_mean"] for r in rows]), mean([r[1]["C_mean"] for r in rows])
    errs = {k: max(r[2][k] for r in rows) for k in ("wall_db", "n_los", "n_nlos", "l0_db")}
    wall = sum(r[1]["wall"] for r in rows) / sum(r[0]["wall"] for r in rows)
    total = sum(r[1]["total"] for r in rows) / sum(r[0]["total"] for r in rows)
    cpu = sum(r[1]["cpu"] for r in rows) / sum(r[0]["cpu"] for r in rows)
    per_sim = (sum(r[1]["wall"] for r in rows) / sum(r[1]["T"] for r in rows)) / (sum(r[0]["wall"] for r in rows) / sum(r[0]["T"] for r in rows))
    t_ratio = sum(r[1]["T"] for r in rows) / sum(r[0]["T"] for r in rows)
    print()
    gl_orc, c_orc = mean([r[1]["oracle_gl"] for r in rows]), mean([r[1]["oracle_C"] for r in rows])
    print(f"goal_link (world) mean: without refit {gl_off:.3f}, with {gl_on:.3f} (oracle {gl_orc:.3f})   target with >= 0.98: {'met' if gl_on >= 0.98 else 'MISSED'}")
    print(f"C_mean (world) mean:    without refit {c_off:.3f}, with {c_on:.3f} (oracle {c_orc:.3f})   target higher with: {'met' if c_on > c_off else 'MISSED'}")
    ok_p = errs["wall_db"] <= 1.0 and errs["n_los"] <= 0.15 and errs["n_nlos"] <= 0.15
    print(f"last fit, worst office: |wall_db| {errs['wall_db']:.3f} dB, |n_los| {errs['n_los']:.3f}, |n_nlos| {errs['n_nlos']:.3f}, |l0_db| {errs['l0_db']:.3f} dB   "
          f"target walls <= 1 dB, exponents <= 0.15: {'met' if ok_p else 'MISSED'}")
    print(f"mission wall time with / without refit: mission loop {wall:.2f}, end to end {total:.2f}, CPU of all processes {cpu:.2f}   "
          f"target <= 1.3 (mission loop): {'met' if wall <= 1.3 else 'MISSED'}")
    print(f"  simulated mission time T with / without: {t_ratio:.2f}; mission-loop wall time per simulated second with / without: {per_sim:.2f}")
    if cost is not None:
        t_cross, t_fit, t_full, m = cost
        print(f"refit cost per 10 k samples (from {m} samples of office 0's mission): wall crossings {t_cross:.3f} s, "
              f"fit {t_fit:.3f} s (fit of the full 20 k window: {t_full:.3f} s per 10 k)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
