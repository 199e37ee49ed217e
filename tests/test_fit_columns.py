"""``fleet fit`` on RSS files as people write them: other column names (rssi_dbm,
time_s, ...), a UTF-8 byte-order mark and CRLF line ends, ``--columns`` for anything
else, wall-clock timestamps, Parquet; the output names the columns it used, and bad
input is one line naming the column or the row.

Each variant is written to a real file from the same measurements, and must give the
very same fitted parameters as the canonical CSV.
"""

from __future__ import annotations

import sys
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest
from test_fit import TRUE, office, run, survey  # noqa: F401  (office is a fixture)

from fleet.signal import measure_rss

CANON = ("tx_x", "tx_y", "rx_x", "rx_y", "rss_dbm", "time")


@pytest.fixture(scope="module")
def samples(office):  # noqa: F811
    tx, rx, t, rng = survey(office, ticks=1500, seed=11)
    rss = measure_rss(office["grid"], TRUE, tx, rx, rng)
    return tx, rx, rss, t


def text_rows(samples, time_cells=None):
    tx, rx, rss, t = samples
    times = time_cells if time_cells is not None else [f"{x:g}" for x in t]
    return [
        [f"{tx[k, 0]:.3f}", f"{tx[k, 1]:.3f}", f"{rx[k, 0]:.3f}", f"{rx[k, 1]:.3f}", f"{rss[k]:.3f}", times[k]]
        for k in range(len(rss))
    ]


def write(path, header, rows, eol="\n", bom=False):
    body = eol.join(",".join(r) for r in [list(header)] + rows) + eol
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + body.encode())
    return path


def fitted(argv, capsys, out):
    rc, stdout, err = run([*argv, "-o", out], capsys)
    assert rc == 0, err
    return stdout, out.read_text().split("\n", 1)[1]  # the YAML, less the comment naming the source


@pytest.fixture(scope="module")
def reference(office, samples, tmp_path_factory):  # noqa: F811
    d = tmp_path_factory.mktemp("cols")
    src = write(d / "canonical.csv", CANON, text_rows(samples))
    rc_out = d / "canonical.yaml"
    from fleet_tools.cli import main

    assert main(["fit", str(src), "--map", str(office["path"]), "-o", str(rc_out)]) == 0
    return rc_out.read_text().split("\n", 1)[1]


def test_ble_file_with_bom_crlf_and_other_names_fits_like_the_canonical_one(office, samples, reference, tmp_path, capsys):  # noqa: F811
    src = write(tmp_path / "ble.csv", ("tx_x", "tx_y", "rx_x", "rx_y", "rssi_dbm", "time_s"), text_rows(samples), eol="\r\n", bom=True)
    assert src.read_bytes().startswith(b"\xef\xbb\xbftx_x,") and b"\r\n" in src.read_bytes()
    stdout, yaml_text = fitted(["fit", src, "--map", office["path"]], capsys, tmp_path / "f.yaml")
    assert "columns used: transmitter tx_x, tx_y; receiver rx_x, rx_y; RSS [dBm] rssi_dbm; time [s] time_s; link none" in stdout
    assert "per transmitter position in time order" in stdout  # the time column was used
    assert yaml_text == reference


@pytest.mark.parametrize(
    "rss, time",
    [("RSSI", "Timestamp"), ("rss", "t"), ("Rss_dBm", "TIME_S"), (" rssi ", " time ")],
)
def test_every_accepted_name_in_any_case(rss, time, office, samples, reference, tmp_path, capsys):  # noqa: F811
    src = write(tmp_path / "s.csv", ("TX_X", "tx_y", "rx_x", "RX_Y", rss, time), text_rows(samples))
    stdout, yaml_text = fitted(["fit", src, "--map", office["path"]], capsys, tmp_path / "f.yaml")
    assert f"RSS [dBm] {rss.strip()}; time [s] {time.strip()};" in stdout
    assert yaml_text == reference


def test_columns_option_maps_any_other_names(office, samples, reference, tmp_path, capsys):  # noqa: F811
    header = ("src x", "src y", "dst x", "dst y", "SIGNAL", "T_ms_since_start", "note")
    rows = [r + ["x"] for r in text_rows(samples)]
    src = write(tmp_path / "lab.csv", header, rows)
    spec = "tx_x=src x,tx_y=SRC Y,rx_x=dst x,rx_y=dst y,rss=signal,time=T_ms_since_start"
    stdout, yaml_text = fitted(["fit", src, "--map", office["path"], "--columns", spec], capsys, tmp_path / "f.yaml")
    assert "transmitter src x, src y; receiver dst x, dst y; RSS [dBm] SIGNAL; time [s] T_ms_since_start; link none" in stdout
    assert yaml_text == reference


def test_wall_clock_timestamps_are_seconds_from_the_first(office, samples, reference, tmp_path, capsys):  # noqa: F811
    t0 = datetime(2024, 5, 17, 9, 30, tzinfo=timezone.utc)
    iso = [(t0 + timedelta(seconds=float(x))).isoformat().replace("+00:00", "Z") for x in samples[3]]
    src = write(tmp_path / "iso.csv", ("tx_x", "tx_y", "rx_x", "rx_y", "rssi", "timestamp"), text_rows(samples, iso))
    stdout, yaml_text = fitted(["fit", src, "--map", office["path"]], capsys, tmp_path / "f.yaml")
    assert "wall-clock timestamps in timestamp" in stdout
    assert yaml_text == reference


def test_parquet_fits_like_the_csv(office, samples, reference, tmp_path, capsys):  # noqa: F811
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    tx, rx, rss, t = samples
    r = lambda v: np.round(v, 3)  # the CSV holds 3 decimals  # noqa: E731
    table = pa.table({"tx_x": r(tx[:, 0]), "tx_y": r(tx[:, 1]), "rx_x": r(rx[:, 0]), "rx_y": r(rx[:, 1]), "RSSI_dBm": r(rss), "time_s": t})
    src = tmp_path / "survey.parquet"
    pq.write_table(table, src)
    stdout, yaml_text = fitted(["fit", src, "--map", office["path"]], capsys, tmp_path / "f.yaml")
    assert "RSS [dBm] RSSI_dBm; time [s] time_s;" in stdout
    assert yaml_text == reference
    # A missing cell is named by its record.
    rss_null = pa.array([float(x) for x in r(rss)[:2]] + [None] + [float(x) for x in r(rss)[3:]])
    bad = tmp_path / "gap.parquet"
    pq.write_table(table.set_column(4, "RSSI_dBm", rss_null), bad)
    rc, _, err = run(["fit", bad, "--map", office["path"]], capsys)
    assert rc == 2 and "gap.parquet: row 3, column RSSI_dBm: empty, expected a number" in err, err


def test_parquet_without_pyarrow_says_what_to_install(office, tmp_path, capsys, monkeypatch):  # noqa: F811
    src = tmp_path / "survey.parquet"
    src.write_bytes(b"PAR1" + b"\0" * 16 + b"PAR1")
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow now raises ImportError
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    rc, _, err = run(["fit", src, "--map", office["path"]], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "reading Parquet needs pyarrow, which is not installed: pip install pyarrow" in err, err


@pytest.mark.parametrize(
    "header, extra, message",
    [
        (("tx_x", "tx_y", "rx_x", "rx_y", "rss", "rssi_dbm", "time"), [],
         "columns rss and rssi_dbm could each be the rss_dbm column; pick one with --columns rss=NAME"),
        (("tx_x", "tx_y", "rx_x", "rx_y", "level", "time"), [],
         "missing column rss_dbm (the header has tx_x, tx_y, rx_x, rx_y, level, time; needed: tx_x, tx_y, rx_x, rx_y, rss_dbm, "
         "optional time, link; rss_dbm may be called rss_dbm/rssi_dbm/rss/rssi; map other names with --columns"),
        (("tx_x", "tx_y", "rx_x", "rx_y", "level", "time"), ["--columns", "rss=signal"],
         "--columns rss=signal: no column signal in"),
        (("tx_x", "tx_y", "rx_x", "rx_y", "level", "time"), ["--columns", "power=level"],
         "--columns power=level: unknown role 'power' (roles: tx_x, tx_y, rx_x, rx_y, rss_dbm, time, link, rss)"),
        (("tx_x", "tx_y", "rx_x", "rx_y", "level", "time"), ["--columns", "rss"],
         "--columns: expected ROLE=NAME[,ROLE=NAME...], got 'rss'"),
        (("tx_x", "tx_y", "rx_x", "rx_y", "level", "time"), ["--columns", "rss=level,time=level"],
         "column level is mapped to both rss_dbm and time"),
        (("tx_x", "tx_y", "rx_x", "rx_y", "RSSI_dBm", "time"), ["bad-cell"],
         "row 4, column RSSI_dBm: 'weak' is not a number"),
    ],
)
def test_bad_columns_are_one_line_naming_the_item(header, extra, message, office, samples, tmp_path, capsys):  # noqa: F811
    rows = text_rows(samples)[:40]
    if header[5] == "rssi_dbm":  # one more column
        rows = [r[:5] + r[4:] for r in rows]
    if extra == ["bad-cell"]:
        rows[2][4], extra = "weak", []
    src = write(tmp_path / "bad.csv", header, rows, eol="\r\n", bom=True)
    rc, stdout, err = run(["fit", src, "--map", office["path"], *extra, "-o", tmp_path / "o.yaml"], capsys)
    assert rc == 2 and err.startswith("fleet: error:") and len(err.strip().splitlines()) == 1, err
    assert message in err, err
    assert not (tmp_path / "o.yaml").exists()
