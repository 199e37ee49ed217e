"""The paper's Table 3 targets (issue: planners that reproduce the paper), printed.

Runs ``fleet experiment --goals 15 20 30 --runs 50 --seed 0`` (or reads the per-run
rows it wrote with --csv) and prints, per goal count, our ratios to FMM next to the
paper's, and every target of the planners issue as met or missed with its figure:

- DP-FMM d_max / FMM within +-0.15 of 1.18 / 1.14 / 1.14;
- DPA-FMM d_tot / FMM below 1.0 and within +-0.15 of 0.95 / 0.82 / 0.72;
- DPA-FMM d_max / FMM within +-0.3 of 1.48 / 1.28 / 1.40;
- DPA-FMM R / N within +-0.1 of 0.73 / 0.65 / 0.57;
- CA-FMM d_tot / FMM between 1.01 and 1.10;
- DP-FMM and DPA-FMM: C_mean >= 0.97, C_min >= 0.80, goal_link 1.0 (raw means).

Usage: python bench/table3.py [--csv runs.csv] [--runs 50] [--seed 0] [--layout office]
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# The paper's Table 3 (d_max, d_tot, R) per N and algorithm.
PAPER = {
    15: {"fmm": (57.7411, 515.2154, 15), "ca-fmm": (62.5775, 533.6519, 15), "dp-fmm": (68.2503, 599.3198, 15), "dpa-fmm": (85.6530, 488.6692, 11)},
    20: {"fmm": (61.1598, 714.9101, 20), "ca-fmm": (66.8139, 746.3166, 20), "dp-fmm": (69.8790, 819.1511, 20), "dpa-fmm": (78.4160, 583.9208, 13)},
    30: {"fmm": (61.3190, 1050.02, 30), "ca-fmm": (66.4488, 1093.3, 30), "dp-fmm": (69.6423, 1162.5, 30), "dpa-fmm": (85.9442, 752.3, 17)},
}
ALGS = ("fmm", "ca-fmm", "dp-fmm", "dpa-fmm")


def _means(rows, n, alg, key):
    v = [float(r[key]) for r in rows if int(r["goals"]) == n and r["algorithm"] == alg and not r.get("error")]
    return sum(v) / len(v) if v else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--csv", help="per-run rows of a finished `fleet experiment --csv` (default: run it now)")
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--layout", default="office")
    a = ap.parse_args()
    path = a.csv
    if path is None:
        path = str(Path(tempfile.mkdtemp()) / "runs.csv")
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "fleet", "experiment", "--goals", "15", "20", "30", "--runs", str(a.runs), "--seed",
                        str(a.seed), "--layout", a.layout, "--csv", path, "--quiet"], check=True)
        print(f"sweep: {time.perf_counter() - t:.0f} s wall")
    rows = list(csv.DictReader(open(path)))
    ns = sorted({int(r["goals"]) for r in rows})
    print(f"\n{'ratio to FMM':<16}" + "".join(f"{'ours ' + str(n):>10}{'paper':>8}" for n in ns))
    ratios = {}
    for alg in ALGS[1:]:
        for key, col in (("d_max", 0), ("d_tot", 1)):
            line = f"{alg + ' ' + key:<16}"
            for n in ns:
                ours = _means(rows, n, alg, key) / _means(rows, n, "fmm", key)
                ratios[(alg, key, n)] = ours
                paper = PAPER[n][alg][col] / PAPER[n]["fmm"][col] if n in PAPER else float("nan")
                line += f"{ours:>10.2f}{paper:>8.2f}"
            print(line)
    line = f"{'dpa-fmm R/N':<16}"
    for n in ns:
        ratios[("dpa-fmm", "R", n)] = _means(rows, n, "dpa-fmm", "R") / n
        line += f"{ratios[('dpa-fmm', 'R', n)]:>10.2f}{(PAPER[n]['dpa-fmm'][2] / n if n in PAPER else float('nan')):>8.2f}"
    print(line)
    # Ours beside them (no paper figure; bench/field.py holds its targets).
    for key in ("d_max", "d_tot"):
        if any(r["algorithm"] == "chain-vrp" for r in rows):
            print(f"{'chain-vrp ' + key:<16}" + "".join(f"{_means(rows, n, 'chain-vrp', key) / _means(rows, n, 'fmm', key):>10.2f}{'-':>8}" for n in ns))
    fm = {n: (_means(rows, n, "fmm", "d_tot") / n, _means(rows, n, "fmm", "d_max")) for n in ns}
    print("FMM mean path per robot / d_max [m]: " + ", ".join(f"N={n}: {p:.1f} / {d:.1f}" for n, (p, d) in fm.items())
          + " (paper: about 35 / 60)")

    checks = []
    for n in ns:
        if n not in PAPER:
            continue
        p = {alg: PAPER[n][alg] for alg in ALGS}
        pr = lambda alg, col, p=p: p[alg][col] / p["fmm"][col]  # noqa: E731
        r = lambda alg, key, n=n: ratios[(alg, key, n)]  # noqa: E731
        checks += [
            (f"N={n} DP-FMM d_max {r('dp-fmm', 'd_max'):.2f} within 0.15 of {pr('dp-fmm', 0):.2f}", abs(r("dp-fmm", "d_max") - pr("dp-fmm", 0)) <= 0.15),
            (f"N={n} DPA-FMM d_tot {r('dpa-fmm', 'd_tot'):.2f} below 1.0", r("dpa-fmm", "d_tot") < 1.0),
            (f"N={n} DPA-FMM d_tot {r('dpa-fmm', 'd_tot'):.2f} within 0.15 of {pr('dpa-fmm', 1):.2f}", abs(r("dpa-fmm", "d_tot") - pr("dpa-fmm", 1)) <= 0.15),
            (f"N={n} DPA-FMM d_max {r('dpa-fmm', 'd_max'):.2f} within 0.3 of {pr('dpa-fmm', 0):.2f}", abs(r("dpa-fmm", "d_max") - pr("dpa-fmm", 0)) <= 0.3),
            (f"N={n} DPA-FMM R/N {ratios[('dpa-fmm', 'R', n)]:.2f} within 0.1 of {p['dpa-fmm'][2] / n:.2f}", abs(ratios[("dpa-fmm", "R", n)] - p["dpa-fmm"][2] / n) <= 0.1),
            (f"N={n} CA-FMM d_tot {r('ca-fmm', 'd_tot'):.3f} in [1.01, 1.10]", 1.01 <= r("ca-fmm", "d_tot") <= 1.10),
        ]
        for alg in ("dp-fmm", "dpa-fmm"):
            c, cm, gl = (_means(rows, n, alg, k) for k in ("C_mean", "C_min", "goal_link"))
            checks += [
                (f"N={n} {alg} C_mean {c:.3f} >= 0.97", c >= 0.97),
                (f"N={n} {alg} C_min {cm:.3f} >= 0.80", cm >= 0.80),
                (f"N={n} {alg} goal_link {gl:.4f} == 1.0", gl >= 1.0 - 1e-9),
            ]
    print()
    for text, ok in checks:
        print(f"  {'met   ' if ok else 'MISSED'}  {text}")
    met = sum(ok for _, ok in checks)
    print(f"\n{met} of {len(checks)} targets met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
