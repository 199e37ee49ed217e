"""Path-loss fit benchmark: fleet.fit on 1 M simulated RSS samples (docs/benchmarks.md).

A generated office (fleet.generate.random_office), a base station and R robots walking
straight lines to random targets in 0.5 m steps; at every tick each robot measures the
base station and every other robot (fleet.signal.measure_rss, parameters away from the
defaults). Rows (seconds, best of --repeat):
- crossings: fleet.signal.wall_crossings of every sample (classifies LoS / NLoS);
- fit: fleet.fit.fit_path_loss on distances, crossings and RSS (moving average per
  link, multipath variances, weighted least squares, standard errors). Target < 3 s;
- fit + crossings: fleet.fit.fit_measurements from positions, what `fleet fit` does
  after reading its input.
Also prints the recovered parameters against the true ones.

Usage: python bench/fit.py [--samples 1000000] [--robots 10] [--repeat 3] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fleet.fit import fit_measurements, fit_path_loss
from fleet.generate import random_office
from fleet.scenario import build_grid
from fleet.signal import SignalParams, measure_rss, wall_crossings

TRUE = SignalParams(l0_db=42.0, n_los=2.0, n_nlos=1.6, wall_db=8.0, glass_db=3.0, sigma2_los=4.0, sigma2_nlos=2.5)


def walks(rng, robots: int, ticks: int, start, width: float, height: float, step: float = 0.5) -> np.ndarray:
    """(robots, ticks, 2): straight lines to random targets, ``step`` apart."""
    out = np.empty((robots, ticks, 2))
    for r in range(robots):
        p = np.asarray(start, float)
        target = p
        for k in range(ticks):
            if np.hypot(*(target - p)) < step:
                target = rng.uniform([1.0, 1.0], [width - 1.0, height - 1.0])
            v = target - p
            p = p + step * v / np.hypot(*v)
            out[r, k] = p
    return out


def simulate(samples: int, robots: int, seed: int):
    scn = random_office(10, seed)
    grid = build_grid(scn.map)
    rng = np.random.default_rng(seed)
    ticks = -(-samples // (robots * robots))  # each robot: base station + robots - 1 peers
    paths = walks(rng, robots, ticks, scn.base_station, scn.map.width, scn.map.height)
    base = np.broadcast_to(np.asarray(scn.base_station, float), (ticks, 2))
    tx, rx, link = [], [], []
    for i in range(robots):
        for s, q in enumerate([base] + [paths[j] for j in range(robots) if j != i]):
            tx.append(q)
            rx.append(paths[i])
            link.append(np.full(ticks, i * robots + s))
    tx = np.concatenate(tx)[:samples]
    rx = np.concatenate(rx)[:samples]
    link = np.concatenate(link)[:samples]
    t = np.tile(np.arange(ticks) * 0.5, robots * robots)[:samples]
    rss = measure_rss(grid, TRUE, tx, rx, rng)
    return grid, tx, rx, rss, link, t


def best(fn, repeat: int):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()

    t0 = time.perf_counter()
    grid, tx, rx, rss, link, t = simulate(a.samples, a.robots, a.seed)
    print(f"simulated {len(rss)} samples ({a.robots} robots + base station, {grid.shape[1]} x {grid.shape[0]} cells) in {time.perf_counter() - t0:.1f} s")

    t_cross, (nc, ng) = best(lambda: wall_crossings(grid, tx, rx), a.repeat)
    d = np.hypot(*(rx - tx).T)
    t_fit, res = best(lambda: fit_path_loss(d, nc, ng, rss, link=link, order=t), a.repeat)
    t_all, _ = best(lambda: fit_measurements(grid, tx, rx, rss, link=link, order=t), max(1, a.repeat - 1))
    print(f"{'step':<18}{'seconds':>9}")
    print(f"{'crossings':<18}{t_cross:9.3f}")
    print(f"{'fit':<18}{t_fit:9.3f}   target < 3 s: {'ok' if t_fit < 3.0 else 'MISSED'}")
    print(f"{'fit + crossings':<18}{t_all:9.3f}")
    print()
    print(f"LoS {res.n_samples_los}, NLoS {res.n_samples_nlos} samples; RMSE {res.rmse:.3f} dB")
    print(f"{'parameter':<14}{'true':>9}{'fitted':>10}{'std err':>10}")
    for name, val, se, _ in res.table():
        print(f"{name:<14}{getattr(TRUE, name):9.3f}{val:10.3f}{'-' if se is None else f'{se:.4f}':>10}")


if __name__ == "__main__":
    main()
