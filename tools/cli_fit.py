"""``fleet fit``: fit the path-loss model (eq. 1) to the RSS that robots measured.

I/O and printing only; the fit itself is :mod:`fleet.fit` (the paper's Sect. 3 method:
moving average per link, multipath variance from raw - smoothed, path-loss exponents and
wall attenuations by least squares, separately for LoS and NLoS samples).

Input is either a mission's MCAP log (the scenario, the signal parameters in use and
the robots' ``fleet.RssReport`` messages are in it; obstacle walls from the robots'
``fleet.Obstacle`` reports, from the tick of each report on, the base station's map
epochs: :func:`fleet_tools.logdata.obstacle_epochs`) or a CSV of measurements
with ``--map SCENARIO.yaml`` for the walls. Output: a table of fitted vs prior
parameters, ``-o`` a YAML ``signal:`` file that ``fleet plan --signal`` reads, ``--png``
a figure like the paper's Fig. 4(b) (needs matplotlib).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import yaml

from fleet.errors import FleetError, ScenarioError
from fleet.files import write_atomic as _write_atomic
from fleet.fit import (
    DEFAULT_WINDOW,
    PARAM_NAMES,
    FitError,
    FitResult,
    first_outside,
    fit_measurements,
    model_rss,
    pair_links,
    report_samples,
    transmitter_links,
)
from fleet.messages import MessageError
from fleet.recording import LogError, read_log
from fleet.scenario import build_grid, load_scenario, scenario_from_message
from fleet.signal import SignalParams

from .logdata import map_epochs, obstacle_epochs

__all__ = ["register", "cmd_fit"]

CSV_REQUIRED = ("tx_x", "tx_y", "rx_x", "rx_y", "rss_dbm")
MCAP_MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
PLOT_POINTS = 20_000  # per panel at most

_DESCRIPTION = """\
Fit the path-loss model of eq. 1 to measured RSS, as the paper's Sect. 3 does: a
centred moving average of W samples (--window, default 9) along each link's RSS series
(cut where the wall crossings change) removes the fast fading; the multipath variance
of LoS and of NLoS samples is the variance of raw - smoothed, corrected for the moving
average's own share (var(raw - MA_W) = sigma2 (1 - 1/W)), with the fitted mean taken
out of the series first so that the curvature of the path loss itself (a robot
passing near its peer) does not count as fading; the path-loss exponents n_LoS,
n_NLoS and the wall and glass attenuations come from one least-squares fit over both
classes (weighted by 1/sigma2 of each class), with L0 - P_tx shared (P_tx and L0 are
not separable: P_tx stays at the prior's, or --tx-power, and L0 is reported).
Parameters the data cannot determine (no glass crossed, no NLoS samples, ...) keep
their prior value and the output says so.

INPUT is a mission's MCAP log (the walls and the prior come from the scenario recorded
in it; obstacle walls from the robots' obstacle reports; a truncated log is fitted from what is whole) or
a CSV file with a header row: tx_x, tx_y, rx_x, rx_y, rss_dbm [m, dBm], optional time
[s] and link (any label), names in any case, other columns ignored; the RSS column may
also be called rss, rssi or rssi_dbm, the time column time_s, timestamp or t (seconds,
or ISO 8601 wall-clock times: seconds from the first row's); any other names with
--columns rss=SIGNAL,time=T,... . A UTF-8 byte-order mark and CRLF line ends are fine;
rows are counted as in a spreadsheet (the header is row 1); the output names the
columns it used. A .parquet file with the same columns is read too (needs pyarrow;
records counted from 1). A CSV or Parquet file needs --map SCENARIO.yaml for the
walls and the prior. Series for the moving average: per link label in time (or file)
order; with time but no link, per transmitter position in time order, cut where the
receiver jumps more than 2 m; with neither, the repeated samples of each (transmitter,
receiver) position pair. Without any series to smooth, the multipath variance comes
from the regression residuals instead (the output says which).
"""


def register(sub) -> None:
    """Add ``fit`` to the ``fleet`` subparsers ``sub``."""
    p = sub.add_parser(
        "fit",
        help="fit the path-loss model to measured RSS (mission log or CSV)",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("input", metavar="INPUT", help="mission log (.mcap), CSV or Parquet file of measurements")
    p.add_argument("--map", metavar="SCENARIO.yaml", help="scenario file with the walls (and the prior signal parameters); required for CSV input, overrides the log's scenario for a log")
    p.add_argument("-o", "--output", metavar="FITTED.yaml", help="write the fitted parameters as a YAML signal: mapping (for fleet plan --signal)")
    p.add_argument("--png", metavar="FIG.png", help="draw measured (smoothed) and model RSS against distance, LoS and NLoS (needs matplotlib)")
    p.add_argument("--window", type=int, default=DEFAULT_WINDOW, metavar="W", help=f"moving-average window in samples, odd, >= 3 (default {DEFAULT_WINDOW})")
    p.add_argument("--tx-power", type=float, metavar="DBM", help="transmit power P_tx [dBm] to report L0 against (default: the prior's)")
    p.add_argument("--mission", help="the mission to fit, when a log holds several")
    p.add_argument(
        "--columns", metavar="ROLE=NAME,...",
        help="CSV/Parquet column names other than the accepted ones, e.g. rss=SIGNAL,time=T "
        "(roles: tx_x, tx_y, rx_x, rx_y, rss, time, link)",
    )
    p.set_defaults(func=cmd_fit)


# --------------------------------------------------------------------------- input


@dataclass
class _Data:
    """Measurements ready for :func:`fleet.fit.fit_measurements`."""

    source: str
    tx: np.ndarray
    rx: np.ndarray
    rss: np.ndarray
    link: np.ndarray | None
    order: np.ndarray | None
    symmetric: bool
    grids: list
    epoch: np.ndarray
    prior: SignalParams
    prior_from: str
    series: str  # how the series for the moving average were formed
    lines: list[str] = field(default_factory=list)  # what the reader has to say


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def _map_text(mp) -> str:
    return f"{mp.width:g} x {mp.height:g} m map"


def _pt(p) -> str:
    return f"({round(float(p[0]), 3)!r}, {round(float(p[1]), 3)!r})"


def _outside_error(mp, tx, rx, where, source: str) -> None:
    """FleetError naming the first measurement with a point outside the map."""
    a = first_outside(mp.width, mp.height, mp.origin, tx)
    b = first_outside(mp.width, mp.height, mp.origin, rx)
    if a is None and b is None:
        return
    if b is None or (a is not None and a <= b):
        k, what, p = a, "transmitter", tx[a]
    else:
        k, what, p = b, "receiver", rx[b]
    raise FleetError(f"{source}: the measurements do not match the map: {where(k)} {what} {_pt(p)} outside the {_map_text(mp)}")


def _load_map(path: str):
    return load_scenario(path)


# Accepted header names of each column (any case, surrounding blanks ignored); the first
# is the name the fit reports. Anything else is mapped with --columns ROLE=NAME.
COLUMN_NAMES = {
    "tx_x": ("tx_x",),
    "tx_y": ("tx_y",),
    "rx_x": ("rx_x",),
    "rx_y": ("rx_y",),
    "rss_dbm": ("rss_dbm", "rssi_dbm", "rss", "rssi"),
    "time": ("time", "time_s", "timestamp", "t"),
    "link": ("link",),
}
# --columns roles: the column names above, and the short ones people type.
COLUMN_ROLES = {**{k: k for k in COLUMN_NAMES}, "rss": "rss_dbm", "rssi": "rss_dbm"}
PARQUET_MAGIC = b"PAR1"


@dataclass
class _Table:
    """A table of measurements as read: the header and a way to get a column's cells."""

    header: list[str]  # as written, blanks stripped
    n_rows: int
    cells: Callable[[int], list]  # header index -> its n_rows cells (str, number, datetime or None)
    row: Callable[[int], str]  # record index -> the row as the user counts it ("row 12")


def parse_columns(spec: str | None) -> dict[str, str]:
    """``--columns rss=SIGNAL,time=T`` as {canonical role: header name}; FleetError naming the bad item."""
    if spec is None:
        return {}
    out: dict[str, str] = {}
    for item in spec.split(","):
        role, eq, name = item.partition("=")
        role, name = role.strip().lower(), name.strip()
        if not eq or not role or not name:
            raise FleetError(f"--columns: expected ROLE=NAME[,ROLE=NAME...], got {item.strip()!r}")
        if role not in COLUMN_ROLES:
            raise FleetError(f"--columns {item.strip()}: unknown role {role!r} (roles: {', '.join(k for k in COLUMN_ROLES if k != 'rssi')})")
        canon = COLUMN_ROLES[role]
        if canon in out:
            raise FleetError(f"--columns: role {role} is given twice")
        out[canon] = name
    return out


def _read_csv_table(path: Path) -> _Table:
    try:
        # utf-8-sig drops the byte-order mark that spreadsheets write; csv reads CRLF too.
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise FleetError(f"{path}: not a text CSV file (byte {e.start} is not UTF-8); a mission log must be an MCAP file") from None
    except OSError as e:
        raise FleetError(f"{path}: cannot read: {e.strerror or e}") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader, None)
        while header is not None and not any(c.strip() for c in header):
            header = next(reader, None)
        if header is None:
            raise FleetError(f"{path}: empty file, expected a header row ({', '.join(CSV_REQUIRED)}[, time, link])")
        rows, lines = [], []
        for row in reader:
            if not any(c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise FleetError(f"{path}: row {reader.line_num}: {len(row)} fields, the header has {len(header)}")
            rows.append(row)
            lines.append(reader.line_num)
    except csv.Error as e:
        raise FleetError(f"{path}: row {reader.line_num}: not valid CSV: {e}") from None
    return _Table(
        header=[h.strip() for h in header],
        n_rows=len(rows),
        cells=lambda k: [r[k] for r in rows],
        row=lambda i: f"row {lines[i]}",
    )


def _read_parquet_table(path: Path) -> _Table:
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise FleetError(
            f"{path}: reading Parquet needs pyarrow, which is not installed: pip install pyarrow "
            "(or pip install 'fleet-deploy[parquet]'), or save the table as CSV"
        ) from None
    try:
        table = pq.read_table(path)
    except (OSError, ValueError) as e:  # pyarrow's ArrowInvalid is a ValueError
        raise FleetError(f"{path}: not a readable Parquet file: {e}") from None
    return _Table(
        header=[str(n).strip() for n in table.column_names],
        n_rows=table.num_rows,
        cells=lambda k: table.column(k).to_pylist(),
        row=lambda i: f"row {i + 1}",  # records counted from 1, no header row in Parquet
    )


def _is_parquet(path: Path) -> bool:
    return _is_kind(path, (".parquet", ".pq"), PARQUET_MAGIC)


def _pick_columns(path: Path, tab: _Table, given: dict[str, str]) -> dict[str, int]:
    """{canonical role: header index} from the accepted names and ``--columns``."""
    names = [h.lower() for h in tab.header]
    dup = sorted({n for n in names if n and names.count(n) > 1})
    if dup:
        raise FleetError(f"{path}: column {dup[0]} appears twice in the header")
    shown = ", ".join(tab.header) or "nothing"
    col: dict[str, int] = {}
    for role, name in given.items():
        if name.lower() not in names:
            raise FleetError(f"--columns {role if role != 'rss_dbm' else 'rss'}={name}: no column {name} in {path} (the header has {shown})")
        col[role] = names.index(name.lower())
    for role, accepted in COLUMN_NAMES.items():
        if role in col:
            continue
        found = sorted((n for n in accepted if n in names and names.index(n) not in col.values()), key=names.index)
        if len(found) > 1:
            short = "rss" if role == "rss_dbm" else role
            raise FleetError(
                f"{path}: columns {' and '.join(tab.header[names.index(n)] for n in found)} could each be the {role} column; "
                f"pick one with --columns {short}=NAME"
            )
        if found:
            col[role] = names.index(found[0])
    missing = [c for c in CSV_REQUIRED if c not in col]
    if missing:
        alias = {c: "/".join(COLUMN_NAMES[c]) for c in missing if len(COLUMN_NAMES[c]) > 1}
        raise FleetError(
            f"{path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
            f"(the header has {shown}; needed: {', '.join(CSV_REQUIRED)}, optional time, link"
            + "".join(f"; {c} may be called {v}" for c, v in alias.items())
            + "; map other names with --columns rss=NAME,time=NAME,...)"
        )
    taken = [r for r in col if list(col.values()).count(col[r]) > 1]
    if taken:
        raise FleetError(f"{path}: column {tab.header[col[taken[0]]]} is mapped to both {taken[0]} and {taken[1]}")
    return col


def _columns_line(tab: _Table, col: dict[str, int]) -> str:
    def name(role):
        return tab.header[col[role]] if role in col else "none"

    return (
        f"columns used: transmitter {name('tx_x')}, {name('tx_y')}; receiver {name('rx_x')}, {name('rx_y')}; "
        f"RSS [dBm] {name('rss_dbm')}; time [s] {name('time')}; link {name('link')}"
    )


def _numbers(path: Path, tab: _Table, col: dict[str, int], role: str) -> np.ndarray:
    """The column of ``role`` as (n,) float; FleetError naming the row and the column."""
    k = col[role]
    cells = tab.cells(k)
    try:
        v = np.asarray(cells, dtype=float)
    except (ValueError, TypeError):
        v = None
    if v is not None and np.isfinite(v).all():
        return v
    for i, c in enumerate(cells):
        where = f"{path}: {tab.row(i)}, column {tab.header[k]}"
        if c is None:
            raise FleetError(f"{where}: empty, expected a number")
        try:
            x = float(c)
        except (ValueError, TypeError):
            raise FleetError(f"{where}: {str(c).strip()!r} is not a number") from None
        if not math.isfinite(x):
            raise FleetError(f"{where}: {str(c).strip()!r} is not a finite number")
    raise AssertionError("unreachable: a non-finite cell was not found")


def _clock_times(cells) -> np.ndarray | None:
    """Wall-clock timestamps (ISO 8601 text or datetimes) as seconds from the first; None if they are not."""
    out = []
    for c in cells:
        if isinstance(c, str):
            try:
                c = datetime.fromisoformat(c.strip().replace("Z", "+00:00"))
            except ValueError:
                return None
        if not isinstance(c, datetime):
            return None
        out.append(c if c.tzinfo else c.replace(tzinfo=timezone.utc))
    return np.asarray([(d - out[0]).total_seconds() for d in out], float)


def _read_csv(path: Path, a) -> _Data:
    if not a.map:
        raise FleetError(f"{path}: {'Parquet' if _is_parquet(path) else 'CSV'} input needs --map SCENARIO.yaml (the walls, and the prior signal parameters)")
    given = parse_columns(a.columns)
    scn = _load_map(a.map)
    tab = _read_parquet_table(path) if _is_parquet(path) else _read_csv_table(path)
    col = _pick_columns(path, tab, given)
    if tab.n_rows == 0:
        raise FleetError(f"{path}: no measurements (only a header row)")
    lines = [_columns_line(tab, col)]
    vals = {n: _numbers(path, tab, col, n) for n in CSV_REQUIRED if n in col}
    if "time" in col:
        clock = _clock_times(tab.cells(col["time"]))
        if clock is None:
            vals["time"] = _numbers(path, tab, col, "time")
        else:
            vals["time"] = clock
            lines.append(f"time: wall-clock timestamps in {tab.header[col['time']]}, as seconds from the first row's")
    tx = np.column_stack([vals["tx_x"], vals["tx_y"]])
    rx = np.column_stack([vals["rx_x"], vals["rx_y"]])
    _outside_error(scn.map, tx, rx, tab.row, str(path))
    time = vals.get("time")
    if "link" in col:
        labels = [str(c).strip() for c in tab.cells(col["link"])]
        ids = {}
        link = np.asarray([ids.setdefault(s, len(ids)) for s in labels], np.int64)
        order = time
        symmetric = True
        series = f"{len(ids)} links (link column), in {'time' if time is not None else 'file'} order"
    elif time is not None:
        link = transmitter_links(tx, rx, time)
        order = time
        symmetric = True
        series = "per transmitter position in time order (no link column), cut at receiver jumps > 2 m"
    else:
        link = pair_links(tx, rx)
        order = None
        symmetric = False
        series = "repeated samples of each (transmitter, receiver) position pair (no time column)"
    return _Data(
        source=str(path),
        tx=tx,
        rx=rx,
        rss=vals["rss_dbm"],
        link=link,
        order=order,
        symmetric=symmetric,
        grids=[build_grid(scn.map)],
        epoch=np.zeros(tab.n_rows, np.int64),
        prior=scn.signal,
        prior_from=f"the scenario {a.map}",
        series=series,
        lines=lines,
    )


@dataclass
class _LogContent:
    """What a log holds for a fit, per mission (the ``mission`` field of each message)."""

    scenarios: dict[str, dict] = field(default_factory=dict)  # the first fleet.Scenario
    reports: dict[str, list] = field(default_factory=dict)  # fleet.RssReport, in file order
    invalid: int = 0  # messages of these schemas that do not decode

    def add(self, schema_name: str, obj: dict) -> None:
        mission = obj["mission"]
        if schema_name == "fleet.Scenario":
            self.scenarios.setdefault(mission, obj)
        elif schema_name == "fleet.RssReport":
            self.reports.setdefault(mission, []).append(obj)


def _log_content(log) -> _LogContent:
    content = _LogContent()
    for m in log.messages:
        if m.schema_name not in ("fleet.Scenario", "fleet.RssReport"):
            continue
        try:
            obj = m.decoded()
        except (MessageError, LogError):
            content.invalid += 1
            continue
        content.add(m.schema_name, obj)
    return content


def _pick_mission(path: Path, a, content: _LogContent) -> str | None:
    """--mission, else the one mission with RSS reports (None: none has)."""
    if a.mission is not None:
        if a.mission not in content.scenarios and a.mission not in content.reports:
            known = sorted(set(content.scenarios) | set(content.reports))
            raise FleetError(f"{path}: no mission {a.mission!r} in the log (missions: {', '.join(known) or 'none'})")
        return a.mission
    with_rss = sorted(content.reports)
    if len(with_rss) > 1:
        raise FleetError(f"{path}: the log holds RSS of several missions ({', '.join(with_rss)}); pick one with --mission")
    return with_rss[0] if with_rss else None


def _map_and_prior(path: Path, a, content: _LogContent, mission: str | None, damage: str):
    """(scenario, prior, where the prior comes from): --map, else the mission's scenario message."""
    if a.map:
        scn = _load_map(a.map)
        return scn, scn.signal, f"the scenario {a.map} (--map)"
    sobj = content.scenarios.get(mission)
    if sobj is None:
        raise FleetError(f"{path}: no fleet.Scenario message of mission {mission!r} in the log, so the walls are unknown; give --map SCENARIO.yaml{damage}")
    try:
        scn = scenario_from_message(sobj, base_dir=path.parent)
    except ScenarioError as e:
        raise FleetError(f"{path}: the scenario recorded in the log is not valid: {e}") from None
    try:
        prior = SignalParams(**{k: float(v) for k, v in sobj["signal"].items()})
    except (TypeError, ScenarioError) as e:
        raise FleetError(f"{path}: the signal parameters recorded in the log are not valid: {e}") from None
    return scn, prior, "the log (the parameters the mission ran with)"


def _wall_epochs(path: Path, a, log, content: _LogContent, mission: str | None, scn) -> tuple[list[float], list, int]:
    """Obstacle walls: in force from the tick a robot reported them, the map epochs of the
    base station (tools.logdata.obstacle_epochs; which robots count: the log's scenario's).
    Returns the times from which each further grid holds, the grids (the map's first) and
    the number of walls added."""
    robots_of = scn
    if a.map and mission in content.scenarios:
        with contextlib.suppress(ScenarioError):
            robots_of = scenario_from_message(content.scenarios[mission], base_dir=path.parent)
    wall_epochs = obstacle_epochs(log, mission, robots_of)
    epoch_times = [t for t, _ in wall_epochs]
    grids = [g for _, g in map_epochs(scn, wall_epochs)]
    n_extra = len(wall_epochs[-1][1]) if wall_epochs else 0
    return epoch_times, grids, n_extra


def _read_mcap(path: Path, a) -> _Data:
    log = read_log(path)  # LogError: not an MCAP file at all
    content = _log_content(log)
    damage = "" if log.complete else f"; the log is damaged ({log.error})"
    mission = _pick_mission(path, a, content)
    rep = content.reports.get(mission, []) if mission is not None else []
    n_meas = sum(len(r["measurements"]) for r in rep)
    if n_meas == 0:
        what = "no RSS reports" if not rep else "RSS reports without measurements"
        raise FleetError(
            f"{path}: {what} in the log (no fleet.RssReport measurements on fleet/<mission>/robot/<id>/rss"
            f"{' of mission ' + repr(mission) if mission else ''}); nothing to fit{damage}"
        )
    scn, prior, prior_from = _map_and_prior(path, a, content, mission, damage)
    epoch_times, grids, n_extra = _wall_epochs(path, a, log, content, mission, scn)
    # The samples: transmitter = the peer, receiver = the reporting robot.
    ids: dict = {}
    tx, rx, rss, t, link = report_samples(rep, ids)
    who = [(r["robot"], float(r["sim_time"])) for r in rep]
    starts = np.cumsum([0] + [len(r["measurements"]) for r in rep])

    def where(k):
        j = int(np.searchsorted(starts, k, side="right") - 1)
        robot, st = who[j]
        peer = rep[j]["measurements"][k - starts[j]]["peer"]
        return f"robot {robot} at t = {st:g} s (peer {peer}):"

    _outside_error(scn.map, tx, rx, where, str(path))
    epoch = np.searchsorted(np.asarray(epoch_times, float), t, side="right").astype(np.int64)
    lines = []
    robots = sorted({r["robot"] for r in rep})
    lines.append(f"{len(rep)} RSS reports of {len(robots)} robot{'s' if len(robots) != 1 else ''} ({', '.join(robots)}), mission {mission}, t = {t.min():g} .. {t.max():g} s")
    if len(grids) > 1:
        lines.append(f"obstacle walls from the robots' reports: {n_extra} extra wall{'s' if n_extra != 1 else ''}, in force from t = {', '.join(f'{x:g}' for x in epoch_times)} s")
    if content.invalid:
        invalid = content.invalid
        lines.append(f"skipped {invalid} message{'s' if invalid != 1 else ''} that do not match their schema")
    if not log.complete:
        lost = log.file_size - log.bytes_salvaged
        pct = 100.0 * lost / log.file_size if log.file_size else 0.0
        lines.append(
            f"log damaged: {log.error}; fitted what is whole: {log.bytes_salvaged} of {log.file_size} bytes; "
            f"lost: the last {lost} bytes ({pct:.1f} % of the file) and whatever was recorded after the last "
            f"whole RSS report, at t = {t.max():g} s"
        )
    return _Data(
        source=str(path),
        tx=tx,
        rx=rx,
        rss=rss,
        link=link,
        order=t,
        symmetric=True,
        grids=grids,
        epoch=epoch,
        prior=prior,
        prior_from=prior_from,
        series=f"{len(ids)} links (receiving robot, peer), in time order",
        lines=lines,
    )


def _is_kind(path: Path, suffixes: tuple[str, ...], magic: bytes) -> bool:
    """Whether ``path`` has one of the ``suffixes`` or starts with the ``magic`` bytes."""
    if path.suffix.lower() in suffixes:
        return True
    try:
        with open(path, "rb") as f:
            return f.read(len(magic)) == magic
    except OSError:
        return False


def _is_mcap(path: Path) -> bool:
    return _is_kind(path, (".mcap",), MCAP_MAGIC)


# --------------------------------------------------------------------------- output


def _check_output(opt: str, out: str | None, inputs: list[Path]) -> Path | None:
    if out is None:
        return None
    p = Path(out)
    for i in inputs:
        if _same_file(p, i):
            raise FleetError(f"{opt} {out}: is an input file ({i}); refusing to overwrite it")
    if p.is_dir():
        raise FleetError(f"{opt} {out}: is a directory")
    if not p.parent.exists():
        raise FleetError(f"{opt} {out}: folder {p.parent} does not exist")
    return p


def _fmt(v: float | None, width: int = 10) -> str:
    return f"{'-':>{width}}" if v is None else f"{v:{width}.3f}"


def _report(res: FitResult, data: _Data) -> str:
    out = []
    out.append(f"fleet fit: {data.source}: {res.n_samples} RSS samples (LoS {res.n_samples_los}, NLoS {res.n_samples_nlos})")
    out.extend(data.lines)
    out.append(f"series for the moving average (W = {res.window}): {data.series}")
    out.append(f"prior: {data.prior_from}")
    out.append("")
    out.append(f"{'parameter':<14}{'fitted':>10}  {'± std err':>10}{'prior':>10}  source")
    for name, val, se, pri in res.table():
        if name in res.fitted:
            src = "fitted"
        elif name in res.held:
            src = "held at 0 (fit < 0)"
        elif name == "tx_power_dbm":
            src = "prior (only L0 - P_tx is identifiable)"
        elif name == "gamma_dbm":
            src = "prior (link threshold, not fitted)"
        else:
            src = "prior (not identifiable)"
        err = f"{'-':>10}" if se is None else f"± {se:8.3f}"
        out.append(f"{name:<14}{_fmt(val)}  {err}{_fmt(pri)}  {src}")
    out.append("")
    out.append(f"fit RMSE: {res.rmse:.3f} dB (raw RSS - fitted mean, all {res.n_samples} samples)")
    out.append(
        "multipath variance from: "
        + "; ".join(f"{'LoS' if c == 'los' else 'NLoS'} {m}" for c, m in res.sigma2_method.items())
    )
    for n in res.notes:
        out.append(f"note: {n}")
    return "\n".join(out)


def _signal_yaml(res: FitResult, source: str) -> bytes:
    vals = {k: round(float(v), 4) for k, v in res.params.to_dict().items()}
    kept = [k for k in PARAM_NAMES if k not in res.fitted]
    head = (
        f"# fleet fit of {source}: {res.n_samples} RSS samples (LoS {res.n_samples_los}, NLoS {res.n_samples_nlos}), "
        f"fit RMSE {res.rmse:.3f} dB, moving average W = {res.window}\n"
        f"# not fitted (from the prior): {', '.join(kept) or 'none'}\n"
    )
    return (head + yaml.safe_dump({"signal": vals}, sort_keys=False)).encode()


def _need_matplotlib() -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise FleetError("--png needs matplotlib, which is not installed: pip install matplotlib") from None


def _png(res: FitResult) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    s = res.samples
    p = res.params
    fig = Figure(figsize=(11, 4.4), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2, sharey=True)
    los = s.los
    for ax, mask, title, var in ((axes[0], los, "LoS", p.sigma2_los), (axes[1], ~los, "NLoS", p.sigma2_nlos)):
        idx = np.flatnonzero(mask & (s.window >= 3))
        if not len(idx):
            idx = np.flatnonzero(mask)
        if len(idx) > PLOT_POINTS:
            idx = idx[np.linspace(0, len(idx) - 1, PLOT_POINTS).astype(np.int64)]
        n_cls = int(mask.sum())
        if n_cls == 0:
            ax.text(0.5, 0.5, f"no {title} samples", transform=ax.transAxes, ha="center")
        else:
            ax.scatter(s.distance[idx], s.smoothed[idx], s=3, c="tab:blue", alpha=0.35, linewidths=0, label="measured (moving average)")
            if title == "LoS":
                dd = np.linspace(max(float(s.distance[mask].min()), 0.0), float(s.distance[mask].max()), 300)
                ax.plot(dd, model_rss(p, dd, 0, 0), color="tab:red", lw=1.5, label=f"model eq. (1), n = {p.n_los:.2f}")
            else:
                ax.scatter(s.distance[idx], s.model[idx], s=3, c="tab:red", alpha=0.35, linewidths=0,
                           label=f"model eq. (1), n = {p.n_nlos:.2f}, {p.wall_db:.1f} dB/wall, {p.glass_db:.1f} dB/glass")
        ax.axhline(p.gamma_dbm, color="tab:green", lw=1, ls="--", label=f"γ = {p.gamma_dbm:g} dBm")
        ax.set_title(f"{title}: {n_cls} samples, σ² = {var:.2f} dB²")
        ax.set_xlabel("distance [m]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, markerscale=3)
    axes[0].set_ylabel("RSS [dBm]")
    fig.suptitle(f"Measured vs model RSS (fit RMSE {res.rmse:.2f} dB)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


# --------------------------------------------------------------------------- command


def cmd_fit(a) -> int:
    src = Path(a.input)
    if not src.exists():
        raise FleetError(f"{src}: no such file")
    if src.is_dir():
        raise FleetError(f"{src}: is a directory, expected a mission log (.mcap) or a CSV file")
    if isinstance(a.window, bool) or a.window < 3 or a.window % 2 == 0:
        raise FleetError(f"--window: the moving average needs an odd number of samples >= 3, got {a.window}")
    if a.tx_power is not None and not math.isfinite(a.tx_power):
        raise FleetError(f"--tx-power: expected a finite number, got {a.tx_power}")
    inputs = [src] + ([Path(a.map)] if a.map else [])
    out = _check_output("-o", a.output, inputs)
    png = _check_output("--png", a.png, inputs)
    if out is not None and png is not None and _same_file(out, png):
        raise FleetError(f"-o and --png: both name {a.output}")
    if png is not None:
        _need_matplotlib()
    given = parse_columns(a.columns)  # a bad --columns is an error before anything is read
    if _is_mcap(src):
        if given:
            raise FleetError(f"--columns: applies to CSV and Parquet input; {src} is a mission log")
        data = _read_mcap(src, a)
    else:
        data = _read_csv(src, a)
    prior = data.prior
    if a.tx_power is not None:
        prior = replace(prior, tx_power_dbm=float(a.tx_power))
    try:
        res = fit_measurements(
            data.grids, data.tx, data.rx, data.rss,
            epoch=data.epoch, link=data.link, order=data.order, prior=prior,
            window=a.window, symmetric=data.symmetric,
        )
    except FitError as e:
        raise FitError(f"{data.source}: {e}") from None
    text = _report(res, data)
    yaml_bytes = _signal_yaml(res, data.source) if out is not None else None
    png_bytes = _png(res) if png is not None else None
    if png is not None:
        _write_atomic(png, png_bytes)
    if out is not None:
        _write_atomic(out, yaml_bytes)
    print(text)
    if out is not None:
        print(f"wrote {out}")
    if png is not None:
        print(f"wrote {png}")
    return 0
