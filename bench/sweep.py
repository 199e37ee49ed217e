"""The Table 3 sweep locally and on a Dask cluster: wall time of each, and their ratio.

Runs the same ``fleet experiment`` twice in this process: ``--jobs W`` (the local
process pool) and ``--scheduler`` of a ``LocalCluster`` of W single-thread worker
processes on 127.0.0.1, started here (its start-up is not counted: users bring a
running cluster). Checks that the two give the same rows. Target: the cluster run
within 1.3 x the local one on the same machine (the overhead of Dask itself).

Usage: python bench/sweep.py [--goals 15 20 30] [--runs 50] [--workers 2]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import tempfile
import time
from pathlib import Path

from fleet.transport import free_port
from fleet_tools.cli import main


def timed(argv: list[str]) -> tuple[float, str]:
    out = io.StringIO()
    t = time.perf_counter()
    with contextlib.redirect_stdout(out):
        rc = main(argv)
    assert rc == 0, out.getvalue()
    return time.perf_counter() - t, out.getvalue()


def bench(goals: list[int], runs: int, workers: int, seed: int) -> None:
    from distributed import LocalCluster

    base = ["experiment", "--goals", *map(str, goals), "--runs", str(runs), "--seed", str(seed), "--quiet"]
    n = len(goals) * runs
    print(f"== sweep: goals {' '.join(map(str, goals))} x {runs} runs = {n} scenarios x 4 algorithms, {workers} workers")
    with tempfile.TemporaryDirectory() as d:
        loc_csv, dask_csv = Path(d) / "local.csv", Path(d) / "dask.csv"
        t_local, _ = timed(base + ["--jobs", str(workers), "--csv", str(loc_csv)])
        print(f"local pool (--jobs {workers}):          {t_local:8.1f} s  ({t_local / n:.2f} s per scenario)")
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                          scheduler_port=free_port(), dashboard_address=None) as cluster:
            t_dask, _ = timed(base + ["--scheduler", cluster.scheduler_address, "--csv", str(dask_csv)])
        print(f"Dask LocalCluster ({workers} workers):      {t_dask:8.1f} s  ({t_dask / n:.2f} s per scenario)")
        same = loc_csv.read_text().splitlines()[1:] == dask_csv.read_text().splitlines()[1:]
        ratio = t_dask / t_local
        print(f"ratio Dask / local: {ratio:.2f} (target <= 1.3: {'met' if ratio <= 1.3 else 'NOT met'}); "
              f"same rows: {'yes' if same else 'NO'}")


def _main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--goals", type=int, nargs="+", default=[15, 20, 30])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    bench(a.goals, a.runs, a.workers, a.seed)


if __name__ == "__main__":
    _main()
