"""``fleet experiment --scheduler``: the sweep on a Dask cluster (a real LocalCluster of
two worker processes on loopback) gives the same rows and the same table as the local
run of the same seed; a scheduler that is not there is a one-line error.
"""

from __future__ import annotations

import csv

import distributed  # noqa: F401  (dask[distributed] is a test extra: imported, not skipped)
import pytest

import fleet_tools.sweep
from fleet.planning import ALGORITHMS
from fleet.transport import free_port
from fleet_tools.cli import main

SWEEP = ["experiment", "--goals", "5", "--runs", "2", "--seed", "3", "--quiet"]


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        scheduler_port=free_port(), dashboard_address=None,
    ) as c:
        yield c


def sweep(argv, path, capsys):
    rc = main([*SWEEP, *argv, "--csv", str(path)])
    out = capsys.readouterr().out
    assert rc == 0
    with path.open(newline="") as f:
        return out, list(csv.DictReader(f))


def test_cluster_gives_the_local_table(cluster, tmp_path, capsys):
    assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    local_out, local_rows = sweep(["--jobs", "1"], tmp_path / "local.csv", capsys)
    dask_out, dask_rows = sweep(["--scheduler", cluster.scheduler_address], tmp_path / "dask.csv", capsys)
    assert len(local_rows) == 2 * (len(ALGORITHMS) + 1) and all(r["error"] == "" for r in local_rows)
    assert dask_rows == local_rows  # every metric of every run, in the same order
    assert dask_out.replace(str(tmp_path / "dask.csv"), "X") == local_out.replace(str(tmp_path / "local.csv"), "X")
    # The cluster really had two workers to spread the two cases over.
    assert len(cluster.scheduler_info["workers"]) == 2


def test_jobs_and_scheduler_together_is_an_error(cluster, capsys):
    rc = main([*SWEEP, "--jobs", "2", "--scheduler", cluster.scheduler_address])
    err = capsys.readouterr().err
    assert rc == 2 and "--jobs: counts local processes; with --scheduler" in err


def test_no_scheduler_there_is_one_line(monkeypatch, capsys):
    monkeypatch.setattr(fleet_tools.sweep, "CONNECT_TIMEOUT", 2.0)
    address = f"tcp://127.0.0.1:{free_port()}"
    rc = main([*SWEEP, "--scheduler", address])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert f"--scheduler {address}: cannot reach a Dask scheduler there" in err
