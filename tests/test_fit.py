"""Path-loss fitting (paper Sect. 3): the pure core on simulated arrays, and ``fleet fit``
through CSV files and real MCAP logs (a truncated one too), the fitted file feeding
``fleet plan --signal``, the figure, and one-line errors on bad input.

The measurements are simulated with :func:`fleet.signal.measure_rss` on a generated
office, with parameters away from the defaults (the prior), along robot-like
trajectories (small steps along random lines), so the moving average is meaningful.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
import yaml

from fleet.fit import FitError, fit_measurements, fit_path_loss, moving_average, pair_links, transmitter_links
from fleet.generate import random_office
from fleet.messages import encode, key_for
from fleet.recording import Recorder
from fleet.scenario import Wall, build_grid, scenario_to_dict
from fleet.signal import SignalParams, measure_rss, signal_from_mapping, wall_crossings
from fleet_tools.cli import main

TRUE = SignalParams(
    tx_power_dbm=0.0, l0_db=42.0, n_los=2.0, n_nlos=1.6, wall_db=8.0, glass_db=3.0,
    sigma2_los=4.0, sigma2_nlos=2.5, gamma_dbm=-70.0,
)
MISSION = "fit1"
DT = 0.5  # [s] per tick
STEP = 0.5  # [m] per tick (1 m/s)
T0_NS = 1_700_000_000_000_000_000
OBSTACLE_T = 400.0  # [s] a new wall appears (r0 reports it at this tick; the plans carry it from then on)
OBSTACLE = Wall((20.0, 8.0), (20.0, 42.0), "concrete")


def assert_recovered(p: SignalParams, sigma2: bool = True):
    assert abs(p.n_los - TRUE.n_los) <= 0.1, p
    assert abs(p.n_nlos - TRUE.n_nlos) <= 0.1, p
    assert abs(p.wall_db - TRUE.wall_db) <= 1.5, p
    assert abs(p.glass_db - TRUE.glass_db) <= 1.5, p
    assert abs(p.l0_db - TRUE.l0_db) <= 1.5, p
    if sigma2:
        assert abs(p.sigma2_los / TRUE.sigma2_los - 1) <= 0.25, p
        assert abs(p.sigma2_nlos / TRUE.sigma2_nlos - 1) <= 0.25, p


def walk(rng, n, start, width, height, step=STEP, margin=1.0):
    """(n, 2) positions: straight lines to random targets in the map, ``step`` apart."""
    out = np.empty((n, 2))
    p = np.asarray(start, float)
    target = p
    for k in range(n):
        if np.hypot(*(target - p)) < step:
            target = rng.uniform([margin, margin], [width - margin, height - margin])
        v = target - p
        p = p + step * v / np.hypot(*v)
        out[k] = p
    return out


@pytest.fixture(scope="module")
def office(tmp_path_factory):
    scn = random_office(4, 2)
    d = tmp_path_factory.mktemp("fit")
    path = d / "office.yaml"
    path.write_text(yaml.safe_dump(scenario_to_dict(scn), sort_keys=False, default_flow_style=None))
    return dict(scn=scn, grid=build_grid(scn.map), path=path, dir=d)


def mission_samples(office, ticks=1500, robots=3, seed=1):
    """Robots r0.. walking from the base station; at every tick each measures the base
    station and every other robot. The obstacle wall is in the grid from OBSTACLE_T on."""
    scn, grid = office["scn"], office["grid"]
    rng = np.random.default_rng(seed)
    base = np.asarray(scn.base_station, float)
    paths = [walk(rng, ticks, base, scn.map.width, scn.map.height) for _ in range(robots)]
    t = np.arange(ticks) * DT
    grid2 = build_grid(scn.map, extra_walls=(OBSTACLE,))
    rss = np.empty((robots, robots, ticks))  # [receiver, peer slot (0 = base), tick]
    peers = []
    for i in range(robots):
        names = ["base"] + [f"r{j}" for j in range(robots) if j != i]
        where = [np.broadcast_to(base, (ticks, 2))] + [paths[j] for j in range(robots) if j != i]
        peers.append((names, where))
        for s, q in enumerate(where):
            for g, sel in ((grid, t < OBSTACLE_T), (grid2, t >= OBSTACLE_T)):
                rss[i, s, sel] = measure_rss(g, TRUE, paths[i][sel], q[sel], rng)
    return dict(paths=paths, t=t, peers=peers, rss=rss)


def write_log(path, office, sim, with_rss=True):
    scn = office["scn"]
    with Recorder(path) as rec:
        def put(kind, obj, t, robot=None):
            key = key_for(MISSION, kind, robot)
            name = {"scenario": "fleet.Scenario", "rss": "fleet.RssReport", "plan": "fleet.Plan", "clock": "fleet.Clock", "obstacle": "fleet.Obstacle"}[kind]
            rec.write(key, name, encode(name, obj), T0_NS + int(t * 1e9))

        put("scenario", {"mission": MISSION, "sim_time": 0.0, "scenario": scenario_to_dict(scn),
                         "signal": scn.signal.to_dict(), "algorithm": "dpa-fmm", "seed": 0}, 0.0)
        if not with_rss:
            return
        robots = len(sim["paths"])
        plans_sent = False
        wall = {"from": list(OBSTACLE.start), "to": list(OBSTACLE.end), "material": OBSTACLE.material}
        for k, t in enumerate(sim["t"]):
            # As a base station records a mission: the tick, the robots' messages of the
            # tick (an obstacle report first seen), then its replan.
            put("clock", {"mission": MISSION, "tick": k, "sim_time": float(t), "dt": DT, "stop": False}, float(t))
            if t >= OBSTACLE_T and not plans_sent:
                put("obstacle", {"mission": MISSION, "robot": "r0", "sim_time": float(t), "walls": [wall]}, float(t), "r0")
                for i in range(robots):
                    put("plan", {"mission": MISSION, "robot": f"r{i}", "seq": 1, "sim_time": float(t), "algorithm": "dpa-fmm",
                                 "start": sim["paths"][i][k].tolist(), "legs": [], "relay_at": None,
                                 "walls": [wall]},
                        float(t), f"r{i}")
                plans_sent = True
            for i in range(robots):
                names, where = sim["peers"][i]
                put("rss", {"mission": MISSION, "robot": f"r{i}", "tick": k, "sim_time": float(t),
                            "position": sim["paths"][i][k].tolist(),
                            "measurements": [{"peer": n, "position": where[s][k].tolist(), "rss_dbm": float(sim["rss"][i, s, k])}
                                             for s, n in enumerate(names)]}, float(t), f"r{i}")


@pytest.fixture(scope="module")
def mission_log(office):
    sim = mission_samples(office)
    path = office["dir"] / "mission.mcap"
    write_log(path, office, sim)
    return dict(path=path, sim=sim)


def survey(office, ticks=6000, seed=5):
    """Fixed transmitters (the base station and the goals), one robot walking: (tx, rx, t)."""
    scn = office["scn"]
    rng = np.random.default_rng(seed)
    aps = np.array([scn.base_station] + list(scn.goals[:2]), float)
    rx = walk(rng, ticks, scn.base_station, scn.map.width, scn.map.height)
    t = np.arange(ticks) * DT
    tx = np.repeat(aps, ticks, axis=0)
    return tx, np.tile(rx, (len(aps), 1)), np.tile(t, len(aps)), rng


def write_csv(path, tx, rx, rss, t=None, header=("tx_x", "tx_y", "rx_x", "rx_y", "rss_dbm", "time")):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header if t is not None else header[:5])
        for k in range(len(rss)):
            row = [f"{tx[k, 0]:.3f}", f"{tx[k, 1]:.3f}", f"{rx[k, 0]:.3f}", f"{rx[k, 1]:.3f}", f"{rss[k]:.3f}"]
            w.writerow(row + [f"{t[k]:g}"] if t is not None else row)


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


# --------------------------------------------------------------------------- core


def test_moving_average_matches_a_direct_window():
    rng = np.random.default_rng(0)
    v = rng.normal(size=40)
    link = np.repeat([3, 1], 20)
    order = np.concatenate([np.arange(20), np.arange(20)[::-1]]).astype(float)  # second series reversed
    sm, k = moving_average(v, link, order, window=5)
    for lk in (3, 1):
        idx = np.flatnonzero(link == lk)
        idx = idx[np.argsort(order[idx])]
        for pos, i in enumerate(idx):
            h = min(2, pos, len(idx) - 1 - pos)
            assert k[i] == 2 * h + 1
            assert sm[i] == pytest.approx(v[idx[pos - h: pos + h + 1]].mean())
    # Breaks cut a series: no window straddles a change of the code.
    brk = (np.arange(40) % 20 >= 10).astype(int)
    sm2, k2 = moving_average(v, np.zeros(40, int), None, window=5, breaks=brk + 2 * (np.arange(40) >= 20))
    assert k2[9] == 1 and k2[10] == 1 and sm2[12] == pytest.approx(v[10:15].mean())
    # Truncated (not symmetric) windows: the first sample averages itself and two more.
    sm3, k3 = moving_average(v[:6], np.zeros(6, int), window=5, symmetric=False)
    assert k3.tolist() == [3, 4, 5, 5, 4, 3] and sm3[0] == pytest.approx(v[:3].mean())
    with pytest.raises(FitError, match="odd"):
        moving_average(v, link, order, window=4)


def test_core_recovers_the_parameters_from_trajectories(office):
    sim = mission_samples(office, ticks=1500, robots=3, seed=11)
    tx, rx, rss, link, t, epoch = [], [], [], [], [], []
    n = 0
    for i, (_names, where) in enumerate(sim["peers"]):
        for s, q in enumerate(where):
            tx.append(q)
            rx.append(sim["paths"][i])
            rss.append(sim["rss"][i, s])
            link.append(np.full(len(sim["t"]), n))
            t.append(sim["t"])
            epoch.append((sim["t"] >= OBSTACLE_T).astype(int))
            n += 1
    tx, rx, rss, link, t, epoch = map(np.concatenate, (tx, rx, rss, link, t, epoch))
    grids = [office["grid"], build_grid(office["scn"].map, extra_walls=(OBSTACLE,))]
    res = fit_measurements(grids, tx, rx, rss, epoch=epoch, link=link, order=t, prior=SignalParams())
    assert_recovered(res.params)
    assert res.n_samples == len(rss) == res.n_samples_los + res.n_samples_nlos
    assert res.n_samples_los > 300
    assert set(res.fitted) == {"l0_db", "n_los", "n_nlos", "wall_db", "glass_db", "sigma2_los", "sigma2_nlos"}
    assert res.stderr["tx_power_dbm"] is None and res.stderr["gamma_dbm"] is None
    assert 0 < res.stderr["n_los"] < 0.05 and 0 < res.stderr["wall_db"] < 0.2
    assert all(m.startswith("moving average") for m in res.sigma2_method.values())
    # The RMSE of raw RSS against the mean is the multipath spread.
    assert np.sqrt(TRUE.sigma2_nlos) * 0.8 < res.rmse < np.sqrt(TRUE.sigma2_los) * 1.2
    assert res.params.tx_power_dbm == 0.0 and res.params.gamma_dbm == -70.0
    # P_tx is not identifiable apart from L0: another P_tx shifts L0 by as much.
    res2 = fit_measurements(grids, tx, rx, rss, epoch=epoch, link=link, order=t, prior=SignalParams(tx_power_dbm=20.0))
    assert res2.params.l0_db == pytest.approx(res.params.l0_db + 20.0)
    assert res2.params.n_los == pytest.approx(res.params.n_los)


def test_core_keeps_the_prior_for_what_the_data_cannot_identify():
    rng = np.random.default_rng(3)
    n = 4000
    d = rng.uniform(1.0, 40.0, n)
    nw = rng.integers(0, 3, n)
    ng = np.zeros(n, int)  # no glass crossed
    from fleet.fit import model_rss

    rss = model_rss(TRUE, d, nw, ng) + rng.normal(size=n) * np.where(nw > 0, np.sqrt(TRUE.sigma2_nlos), np.sqrt(TRUE.sigma2_los))
    prior = SignalParams()
    res = fit_path_loss(d, nw, ng, rss, prior=prior)
    assert res.params.glass_db == prior.glass_db and res.stderr["glass_db"] is None
    assert any("glass_db: no glass crossings; kept the prior" in x for x in res.notes)
    assert abs(res.params.wall_db - TRUE.wall_db) < 0.5
    # No series: the variance comes from the regression residuals, and it says so.
    assert res.sigma2_method == {"los": "regression residuals", "nlos": "regression residuals"}
    assert any("regression residuals" in x for x in res.notes)
    assert abs(res.params.sigma2_los / TRUE.sigma2_los - 1) < 0.15
    # Only LoS samples: everything NLoS keeps the prior.
    los = nw == 0
    res = fit_path_loss(d[los], nw[los], ng[los], rss[los], prior=prior)
    for name in ("n_nlos", "wall_db", "glass_db", "sigma2_nlos"):
        assert getattr(res.params, name) == getattr(prior, name) and res.stderr[name] is None, name
    assert abs(res.params.n_los - TRUE.n_los) < 0.1 and res.n_samples_nlos == 0
    assert any("no NLoS samples" in x for x in res.notes)
    # An attenuation the data put below 0 is held at 0.
    res = fit_path_loss(d, nw, ng, rss + 9.0 * nw, prior=prior)
    assert res.params.wall_db == 0.0 and res.held == ("wall_db",)
    with pytest.raises(FitError, match="at least 3"):
        fit_path_loss(d[:2], nw[:2], ng[:2], rss[:2])
    with pytest.raises(FitError, match="does not fall with distance"):
        fit_path_loss(d, nw, ng, -model_rss(TRUE, d, nw, ng) + rng.normal(size=n))


def test_link_grouping_helpers():
    tx = np.array([[0, 0], [0, 0], [0, 0], [5, 5], [0, 0]], float)
    rx = np.array([[1, 1], [1.5, 1], [9, 9], [1, 1], [1.001, 1]], float)
    ids = pair_links(tx, rx)
    assert ids[0] == ids[4] and len(set(ids.tolist())) == 4
    t = np.array([0, 1, 2, 0, 3], float)
    ids = transmitter_links(tx, rx, t)
    assert ids[0] == ids[1]  # 0.5 m step: one walk
    assert ids[2] != ids[1]  # a jump of 11 m: another series
    assert ids[3] not in (ids[0], ids[2], ids[4])  # another transmitter


# --------------------------------------------------------------------------- CSV


@pytest.fixture(scope="module")
def survey_csv(office):
    tx, rx, t, rng = survey(office)
    nc, ng = wall_crossings(office["grid"], tx, rx)
    rss = measure_rss(office["grid"], TRUE, tx, rx, rng)
    path = office["dir"] / "survey.csv"
    # Header names in mixed case are accepted.
    write_csv(path, tx, rx, rss, t, header=("TX_X", "Tx_Y", "rx_x", "RX_Y", "RSS_dBm", "Time"))
    return dict(path=path, n=len(rss), n_los=int(((nc + ng) == 0).sum()))


def test_csv_with_time_fits_and_feeds_the_planner(office, survey_csv, tmp_path, capsys):
    out = tmp_path / "fitted.yaml"
    rc, stdout, err = run(["fit", survey_csv["path"], "--map", office["path"], "-o", out], capsys)
    assert rc == 0, err
    assert f"{survey_csv['n']} RSS samples" in stdout and "per transmitter position in time order" in stdout
    for name in ("n_los", "n_nlos", "wall_db", "glass_db", "sigma2_los", "sigma2_nlos", "fit RMSE"):
        assert name in stdout
    assert "moving average (W = 9" in stdout
    doc = yaml.safe_load(out.read_text())
    assert set(doc) == {"signal"} and len(doc["signal"]) == 9
    fitted = signal_from_mapping(doc["signal"])
    assert_recovered(fitted)
    assert fitted.gamma_dbm == -70.0 and fitted.tx_power_dbm == 0.0
    rc, stdout, err = run(["plan", office["path"], "--signal", out, "-a", "fmm"], capsys)
    assert rc == 0, err


def test_csv_without_time_uses_the_repeats_of_each_pair(office, tmp_path, capsys):
    scn, grid = office["scn"], office["grid"]
    rng = np.random.default_rng(8)
    stops = walk(rng, 2400, scn.base_station, scn.map.width, scn.map.height, step=1.5)
    aps = np.array([scn.base_station] + list(scn.goals[:2]), float)
    tx = np.repeat(np.repeat(aps, len(stops), axis=0), 4, axis=0)  # 4 samples at every stop
    rx = np.repeat(np.tile(stops, (len(aps), 1)), 4, axis=0)
    rss = measure_rss(grid, TRUE, tx, rx, rng)
    path = tmp_path / "stops.csv"
    write_csv(path, tx, rx, rss)
    out = tmp_path / "f.yaml"
    rc, stdout, err = run(["fit", path, "--map", office["path"], "-o", out], capsys)
    assert rc == 0, err
    assert "repeated samples of each (transmitter, receiver) position pair" in stdout
    assert "regression residuals" not in stdout
    assert_recovered(signal_from_mapping(yaml.safe_load(out.read_text())["signal"]))
    # Without repeats the variance comes from the regression residuals, and it says so.
    one = np.arange(0, len(rss), 4)
    path1 = tmp_path / "once.csv"
    write_csv(path1, tx[one], rx[one], rss[one])
    rc, stdout, err = run(["fit", path1, "--map", office["path"], "-o", out], capsys)
    assert rc == 0, err
    assert "LoS regression residuals" in stdout and "estimated from the regression residuals instead" in stdout
    assert_recovered(signal_from_mapping(yaml.safe_load(out.read_text())["signal"]))


def test_png_figure_or_a_clear_error(office, survey_csv, tmp_path, capsys):
    png = tmp_path / "fig.png"
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        have = False
    else:
        have = True
    rc, stdout, err = run(["fit", survey_csv["path"], "--map", office["path"], "--png", png, "-o", tmp_path / "f.yaml"], capsys)
    if have:
        assert rc == 0, err
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
        assert (tmp_path / "f.yaml").exists()
    else:
        assert rc == 2 and err.startswith("fleet: error:") and "pip install matplotlib" in err
        assert len(err.strip().splitlines()) == 1
        assert not png.exists() and not (tmp_path / "f.yaml").exists()


# --------------------------------------------------------------------------- MCAP logs


def test_log_fit_writes_a_signal_file_the_planner_accepts(office, mission_log, tmp_path, capsys):
    out = tmp_path / "fitted.yaml"
    rc, stdout, err = run(["fit", mission_log["path"], "-o", out], capsys)
    assert rc == 0, err
    assert "4500 RSS reports of 3 robots (r0, r1, r2), mission fit1" in stdout
    assert "13500 RSS samples" in stdout
    assert "obstacle walls from the robots' reports: 1 extra wall, in force from t = 400 s" in stdout
    assert "prior: the log" in stdout and "log damaged" not in stdout
    doc = yaml.safe_load(out.read_text())
    fitted = signal_from_mapping(doc["signal"])
    assert_recovered(fitted)
    # The prior column is the log's signal (the defaults here).
    line = next(x for x in stdout.splitlines() if x.startswith("n_los "))
    assert line.split()[-1] == "fitted" and float(line.split()[4]) == pytest.approx(SignalParams().n_los)
    rc, stdout, err = run(["plan", office["path"], "--signal", out, "-a", "fmm"], capsys)
    assert rc == 0, err


def test_truncated_log_fits_what_is_whole_and_says_what_was_lost(office, mission_log, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    data = mission_log["path"].read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    out = tmp_path / "cut.yaml"
    rc, stdout, err = run(["fit", cut, "-o", out], capsys)
    assert rc == 0, err
    line = next(x for x in stdout.splitlines() if x.startswith("log damaged"))
    assert "truncated" in line and f"of {int(len(data) * 0.6)} bytes" in line and "% of the file)" in line
    assert "after the last whole RSS report, at t = " in line
    n = int(stdout.split(" RSS samples")[0].split()[-1])
    assert 0.4 * 13500 < n < 13500 and n % 3 == 0
    p = signal_from_mapping(yaml.safe_load(out.read_text())["signal"])
    assert abs(p.n_nlos - TRUE.n_nlos) <= 0.1 and abs(p.wall_db - TRUE.wall_db) <= 1.5


# --------------------------------------------------------------------------- bad input


def _bad_csv(office, d, kind):
    tx, rx, t, rng = survey(office, ticks=30)
    rss = measure_rss(office["grid"], TRUE, tx, rx, rng)
    p = d / f"{kind}.csv"
    write_csv(p, tx, rx, rss, t)
    lines = p.read_text().splitlines()
    if kind == "missing":
        lines = [",".join(x.split(",")[:1] + x.split(",")[2:4] + x.split(",")[5:]) for x in lines]  # drop tx_y, rss_dbm
    elif kind == "text":
        cells = lines[11].split(",")
        cells[4] = "strong"
        lines[11] = ",".join(cells)
    elif kind == "outside":
        cells = lines[11].split(",")
        cells[2], cells[3] = "80.0", "3.0"
        lines[11] = ",".join(cells)
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.mark.parametrize(
    "kind, message",
    [
        ("missing", "missing columns tx_y, rss_dbm"),
        ("text", "row 12, column rss_dbm: 'strong' is not a number"),
        ("outside", "the measurements do not match the map: row 12 receiver (80.0, 3.0) outside the 70 x 50 m map"),
        ("no-map", "CSV input needs --map SCENARIO.yaml"),
        ("no-rss", "no RSS reports in the log"),
        ("not-mcap", "not an MCAP file"),
        ("overwrite", "refusing to overwrite it"),
        ("window", "--window: the moving average needs an odd number"),
    ],
)
def test_bad_input_is_one_line_exit_2_nothing_written(kind, message, office, tmp_path, capsys):
    out = tmp_path / "out.yaml"
    extra = ["--map", office["path"]]
    if kind in ("missing", "text", "outside"):
        src = _bad_csv(office, tmp_path, kind)
    elif kind in ("no-map", "window"):
        src = _bad_csv(office, tmp_path, "ok")
        extra = [] if kind == "no-map" else extra + ["--window", "4"]
    elif kind == "no-rss":
        src = tmp_path / "empty.mcap"
        write_log(src, office, None, with_rss=False)
        extra = []
    elif kind == "not-mcap":
        src = tmp_path / "notes.mcap"
        src.write_text("tx_x,tx_y\n1,2\n")
        extra = []
    elif kind == "overwrite":
        src = _bad_csv(office, tmp_path, "ok")
        out = src
    before = src.read_bytes()
    rc, stdout, err = run(["fit", src, *extra, "-o", out, "--png", tmp_path / "fig.png"], capsys)
    assert rc == 2
    assert err.startswith("fleet: error:") and len(err.strip().splitlines()) == 1, err
    assert message in err, err
    assert src.read_bytes() == before
    assert not (tmp_path / "fig.png").exists()
    if kind != "overwrite":
        assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp files left


def test_outside_map_in_a_log_names_the_robot(office, tmp_path, capsys):
    sim = mission_samples(office, ticks=40, robots=2, seed=2)
    sim["paths"][1][17] = (80.0, 3.0)
    src = tmp_path / "bad.mcap"
    write_log(src, office, sim)
    rc, stdout, err = run(["fit", src, "-o", tmp_path / "o.yaml"], capsys)
    assert rc == 2 and not (tmp_path / "o.yaml").exists()
    # r0 reports first at that tick, with r1 as its transmitter.
    assert "the measurements do not match the map: robot r0 at t = 8.5 s (peer r1): transmitter (80.0, 3.0) outside the 70 x 50 m map" in err
