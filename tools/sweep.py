"""Where the cases of ``fleet experiment`` run: in local processes, or on a Dask cluster.

An edge module: it starts processes or talks to a scheduler, and shows progress; the
work of one case is :func:`fleet.experiment.run_case` (pure), the same function
whatever runs it. Cases are independent: a case travels as three integers
(goals, run, seed), the worker builds that scenario's map grid and fields once and
runs the four planners on them, and only the rows come back. The rows are put in case
order before anyone aggregates them, so the table does not depend on which worker
finished first, nor on how many there were.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Sequence

from fleet.errors import FleetError
from fleet.experiment import Case, run_case

__all__ = ["run_cases", "case_order"]

_ALGORITHM_ORDER = {a: i for i, a in enumerate(("fmm", "ca-fmm", "dp-fmm", "dpa-fmm"))}
CONNECT_TIMEOUT = 10.0  # [s] to reach the scheduler


def case_order(row: dict) -> tuple:
    """Sort key of a result row: goal count, run, then the paper's algorithm order."""
    return (row["goals"], row["run"], _ALGORITHM_ORDER.get(row["algorithm"], len(_ALGORITHM_ORDER)), row["algorithm"])


def run_cases(cases: Sequence[Case], *, jobs: int = 1, scheduler: str | None = None, quiet: bool = False) -> list[dict]:
    """Every case's rows, in case order.

    ``scheduler``: a Dask scheduler address (``tcp://HOST:8786``) whose workers run the
    cases (each worker needs fleet-deploy installed); otherwise ``jobs`` local
    processes (1: in this process).
    """
    from tqdm import tqdm

    if scheduler is not None:
        results, where = _on_cluster(cases, scheduler)
    else:
        results, where = _local(cases, jobs), f"{jobs} local process{'es' if jobs != 1 else ''}"
    rows: list[dict] = []
    with tqdm(total=len(cases), desc=f"scenarios on {where}", unit="scn", disable=quiet, file=sys.stderr) as bar:
        for r in results:
            rows.extend(r)
            bar.update()
    rows.sort(key=case_order)
    return rows


def _local(cases: Sequence[Case], jobs: int) -> Iterator[list[dict]]:
    if jobs == 1:
        yield from map(run_case, cases)
        return
    import multiprocessing as mp

    ctx = mp.get_context("spawn" if sys.platform == "darwin" else "fork")
    with ctx.Pool(jobs) as pool:
        yield from pool.imap_unordered(run_case, cases)


def _on_cluster(cases: Sequence[Case], address: str) -> tuple[Iterator[list[dict]], str]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise FleetError(
            "--scheduler needs dask.distributed, which is not installed: pip install 'fleet-deploy[cluster]' "
            "(or pip install 'dask[distributed]')"
        ) from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as e:
        raise FleetError(f"--scheduler {address}: cannot reach a Dask scheduler there: {e}") from None
    n_workers = len(client.scheduler_info().get("workers", {}))
    if n_workers == 0:
        client.close()
        raise FleetError(f"--scheduler {address}: the scheduler has no workers")
    _check_workers(client, address)
    where = f"{n_workers} Dask worker{'s' if n_workers != 1 else ''} at {address}"
    return _gather(client, as_completed, cases, address), where


def _gather(client, as_completed: Callable, cases: Sequence[Case], address: str) -> Iterator[list[dict]]:
    try:
        # pure=False: a case is cheap to name and must run even if an equal one ran before.
        futures = client.map(run_case, list(cases), pure=False)
        with client.as_current():  # as_completed looks for "the" client; this one, not a global
            for fut in as_completed(futures):
                yield fut.result()
    finally:
        client.close()


def _check_workers(client, address: str) -> None:
    """FleetError unless every worker imports the same fleet as this process."""
    from importlib.metadata import PackageNotFoundError, version

    def _fleet_version() -> str:
        try:
            import fleet.experiment  # noqa: F401
        except ImportError as e:
            return f"missing ({e})"
        try:
            return version("fleet-deploy")
        except PackageNotFoundError:
            return "unknown"

    try:
        mine = version("fleet-deploy")
    except PackageNotFoundError:
        mine = "unknown"
    theirs = client.run(_fleet_version)
    bad = {w: v for w, v in theirs.items() if v != mine}
    if bad:
        client.close()
        w, v = sorted(bad.items())[0]
        raise FleetError(
            f"--scheduler {address}: worker {w} has fleet-deploy {v}, this machine {mine}; "
            f"install the same fleet-deploy on every worker ({len(bad)} of {len(theirs)} differ)"
        )
