"""Figures like the paper's Fig. 6: the robots' paths on the map, and per-robot bars of
d (normalised to the longest), C and O (Fig. 6(e)-(h)).

:func:`load_panels` turns a plan/result JSON (v1, one panel per algorithm) or a mission
log into :class:`Panel` values (pure apart from reading the files); :func:`render`
draws them with matplotlib, an optional dependency imported only there.

Paths are drawn from the trajectory rows, solid where the robot reaches the base
station through links and dashed where it does not, the link state sampled every
0.25 s as the metrics sample it (``fleet.metrics``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fleet.errors import FleetError
from fleet.files import atomic_path
from fleet.metrics import DT, mission_metrics
from fleet.recording import MAGIC
from fleet.scenario import Scenario, Wall, load_scenario
from fleet.signal import SignalParams
from fleet.simulate import Visit
from fleet.state import MissionState

from .logdata import link_states, map_epochs, read_mission_log, recompute_metrics, relay_robots

__all__ = ["Panel", "load_panels", "panel_from_log", "panels_from_plan", "connected_segments", "render", "MATPLOTLIB_HINT"]

MATPLOTLIB_HINT = "fleet figure needs matplotlib, which is not installed: pip install matplotlib"


@dataclass(frozen=True)
class Panel:
    """One row of the figure: a mission's paths and per-robot bars."""

    title: str
    scenario: Scenario
    obstacles: tuple[Wall, ...]  # walls added during the mission
    rows: list  # per robot (K_i, 3) [t, x, y]
    connected: list  # per robot (K_i - 1,) bool: segment travelled reaching the base station
    relays: list  # [(x, y)] relay positions [m]
    per_robot: list  # [(d [m], C, O)] per robot
    refits: tuple = ()  # the mission's fleet.Refit messages (--refit), for the refit strip


def connected_segments(rows, epochs, base, signal: SignalParams, dt: float = DT) -> list[np.ndarray]:
    """Per robot, (K_i - 1,) bool: whether the robot reaches the base station at the
    middle of each trajectory segment (link state sampled every ``dt`` seconds)."""
    T = max([float(r[-1, 0]) for r in rows] + [0.0])
    K = max(int(np.ceil(T / dt)), 1)
    ts = (np.arange(K + 1)) * (T / K)
    reached = link_states(rows, ts, epochs, base, signal)
    out = []
    for i, r in enumerate(rows):
        if len(r) < 2:
            out.append(np.zeros(0, bool))
            continue
        mid = 0.5 * (r[:-1, 0] + r[1:, 0])
        k = np.clip(np.rint(mid / (T / K)).astype(np.int64), 0, K) if T > 0 else np.zeros(len(mid), np.int64)
        out.append(reached[k, i])
    return out


def panel_from_log(ml) -> Panel:
    """The panel of a mission log (metrics recomputed from the log)."""
    epochs = map_epochs(ml.scenario, ml.wall_epochs)
    m = recompute_metrics(ml, epochs)
    md = m.as_dict()
    title = f"{ml.algorithm}: mission {ml.mission} ({ml.scenario.name}), d_max {md['d_max']:.1f} m, T {md['T']:.1f} s, C_mean {md['C_mean']:.3f}, O_mean {md['O_mean']:.3f}"
    if ml.scenario.world is not None:
        title += f",\ngoal_link {md['goal_link']:.2f}, links judged under the world's radio (scenario world.signal)"
    if ml.refits:
        title += f"; {len(ml.refits)} refits, {sum(1 for r in ml.refits if r.get('replan'))} replans"
    return Panel(
        title,
        ml.scenario,
        ml.wall_epochs[-1][1] if ml.wall_epochs else (),
        ml.rows,
        connected_segments(ml.rows, epochs, ml.base, ml.world_signal),
        list(relay_robots(ml).values()),
        [(m.per_robot[i]["d"], m.per_robot[i]["C"], m.per_robot[i]["O"]) for i in range(ml.n_robots)],
        tuple(r for r in ml.refits if not r.get("error")),
    )


def _plan_epochs(scn: Scenario, parts) -> tuple[list, tuple]:
    """Map epochs of a plan result, and the walls added: each part after the first
    starts where scenario obstacle events added walls (``fleet.mission.run_mission``),
    told to the mission state (:class:`fleet.state.MissionState`) as run_mission does."""
    state = MissionState(scn)
    events = list(scn.events)
    for p in parts[1:]:
        start = float(p.get("start", 0.0))
        while events and events[0].time <= start + 1e-3:
            ev = events.pop(0)
            if abs(ev.time - start) <= 1e-3:
                state.walls(start, ev.walls)
    return state.map_epochs(), tuple(state.extra_walls)


def panels_from_plan(doc, scn: Scenario, where: str = "plan") -> list[Panel]:
    """Panels of a plan/result JSON v1 document (one result, or ``{"results": [...]}``)."""
    if not isinstance(doc, dict) or doc.get("version") != 1:
        raise FleetError(f"{where}: not a plan/result JSON v1 (no \"version\": 1)")
    results = doc["results"] if "results" in doc else [doc]
    if not isinstance(results, list) or not results:
        raise FleetError(f"{where}: no results in the plan JSON")
    panels = []
    for k, r in enumerate(results):
        at = f"{where}: results[{k}]" if "results" in doc else where
        if not isinstance(r, dict) or not isinstance(r.get("robots"), list) or not r["robots"]:
            raise FleetError(f"{at}: no robots with trajectories")
        if r.get("scenario") not in (None, scn.name):
            raise FleetError(f"{at}: is a plan of scenario {r.get('scenario')!r}, but --scenario holds {scn.name!r}")
        try:
            rows = [np.asarray(rob["trajectory"], float).reshape(-1, 3) for rob in r["robots"]]
            signal = SignalParams(**r["signal"]) if isinstance(r.get("signal"), dict) else scn.signal
        except (KeyError, TypeError, ValueError) as e:
            raise FleetError(f"{at}: malformed robots or signal ({type(e).__name__}: {e})") from None
        if any(len(x) == 0 for x in rows):
            raise FleetError(f"{at}: a robot has an empty trajectory")
        epochs, extra = _plan_epochs(scn, r.get("parts") or [])
        base = np.asarray(scn.base_station, float)
        if all(all(k2 in rob for k2 in ("d", "C", "O")) for rob in r["robots"]):
            per = [(float(rob["d"]), float(rob["C"]), float(rob["O"])) for rob in r["robots"]]
        else:
            visits = sorted((Visit(int(v["goal"]), i, float(v["time"])) for i, rob in enumerate(r["robots"]) for v in rob.get("visits", ())), key=lambda v: (v.time, v.goal))
            m = mission_metrics(rows, visits, len(scn.goals), base, signal, epochs)
            per = [(m.per_robot[i]["d"], m.per_robot[i]["C"], m.per_robot[i]["O"]) for i in range(len(rows))]
        relays = [tuple(rob["relay_at"]) for rob in r["robots"] if rob.get("relay_at") is not None]
        md = r.get("metrics") or {}
        shown = (("d_max", "d_max", 1, " m"), ("T", "T", 1, " s"), ("C_mean", "C_mean", 3, ""), ("O_mean", "O_mean", 3, ""))
        stats = ", ".join(f"{name} {md[key]:.{nd}f}{unit}" for key, name, nd, unit in shown if isinstance(md.get(key), (int, float)))
        title = f"{r.get('algorithm', '?')}: {scn.name}" + (f", {stats}" if stats else "")
        panels.append(Panel(title, scn, extra, rows, connected_segments(rows, epochs, base, signal), relays, per))
    return panels


def load_panels(path, scenario_path=None, loader=None) -> tuple[list[Panel], list[str]]:
    """Panels of ``path``: a mission log (by its MCAP magic) or a plan JSON (which needs
    ``scenario_path``). ``loader(path)`` reads a log (default
    :func:`fleet_tools.logdata.read_mission_log`). Returns (panels, notes)."""
    p = Path(path)
    if not p.exists():
        raise FleetError(f"{p}: no such file")
    if p.is_dir():
        raise FleetError(f"{p}: is a directory, expected a plan JSON or an MCAP log")
    try:
        with open(p, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError as e:
        raise FleetError(f"{p}: cannot read: {e.strerror or e}") from None
    notes = []
    if head == MAGIC:
        if loader is None:
            loader = read_mission_log
        ml = loader(p)
        if scenario_path:
            notes.append(f"--scenario {scenario_path} ignored: the log carries its scenario")
        return [panel_from_log(ml)], notes
    try:
        doc = json.loads(p.read_text())
    except (UnicodeDecodeError, ValueError):
        raise FleetError(f"{p}: neither a plan/result JSON nor an MCAP log") from None
    if not scenario_path:
        raise FleetError(f"{p}: a plan JSON holds no map: pass the scenario with --scenario FILE")

    scn = load_scenario(scenario_path)
    return panels_from_plan(doc, scn, where=str(p)), notes


# --------------------------------------------------------------------------- drawing

_PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf", "#d62728"]


def _runs(mask: np.ndarray):
    """(start, end, value) of the runs of equal values in a 1-D bool array."""
    if len(mask) == 0:
        return []
    cut = np.flatnonzero(mask[1:] != mask[:-1]) + 1
    starts = np.concatenate([[0], cut])
    ends = np.concatenate([cut, [len(mask)]])
    return [(int(a), int(b), bool(mask[a])) for a, b in zip(starts, ends)]


def _draw_map(ax, panel: Panel, legend: bool):
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    scn = panel.scenario
    mp = scn.map
    x0, y0 = mp.origin
    if mp.occupancy is not None:
        ax.imshow(np.where(mp.occupancy, 0.2, 1.0), cmap="gray", vmin=0, vmax=1, origin="lower", extent=(x0, x0 + mp.width, y0, y0 + mp.height), interpolation="nearest")
    for mat, color, lw in (("concrete", "#2b2b2b", 1.6), ("glass", "#8ecae6", 2.2)):
        segs = [[w.start, w.end] for w in mp.walls if w.material == mat]
        if segs:
            ax.add_collection(LineCollection(segs, colors=color, linewidths=lw, zorder=2))
    if panel.obstacles:
        ax.add_collection(LineCollection([[w.start, w.end] for w in panel.obstacles], colors="#b5361f", linewidths=2.4, zorder=2))
    for i, (r, conn) in enumerate(zip(panel.rows, panel.connected)):
        color = _PALETTE[i % len(_PALETTE)]
        for a, b, ok in _runs(conn):
            pts = r[a : b + 1, 1:]
            ax.plot(pts[:, 0], pts[:, 1], color=color, lw=1.5, ls="-" if ok else (0, (3.0, 2.0)), zorder=3)
    starts = np.unique(scn.robot_array, axis=0)
    ax.plot(starts[:, 0], starts[:, 1], "x", color="#d62728", ms=7, mew=1.8, zorder=8)
    g = scn.goal_array
    ax.plot(g[:, 0], g[:, 1], "o", color="#1f4fd6", ms=6, zorder=5)
    for k, (gx, gy) in enumerate(g):
        ax.annotate(str(k), (gx, gy), xytext=(3, 3), textcoords="offset points", fontsize=6, color="#1f4fd6")
    if panel.relays:
        rel = np.asarray(panel.relays, float).reshape(-1, 2)
        ax.plot(rel[:, 0], rel[:, 1], "o", mfc="none", mec="#d62728", ms=11, mew=1.8, zorder=6)
    bx, by = scn.base_station
    ax.plot([bx], [by], "s", color="#2a9d3c", ms=10, zorder=7)
    ax.set_xlim(x0, x0 + mp.width)
    ax.set_ylim(y0, y0 + mp.height)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(panel.title, fontsize=8)
    if legend:
        handles = [
            Line2D([], [], color="#2b2b2b", lw=1.6, label="concrete wall"),
            Line2D([], [], color="#8ecae6", lw=2.2, label="glass wall"),
            Line2D([], [], marker="s", color="#2a9d3c", ls="", ms=8, label="base station"),
            Line2D([], [], marker="x", color="#d62728", ls="", ms=7, mew=1.8, label="start"),
            Line2D([], [], marker="o", color="#1f4fd6", ls="", ms=6, label="goal"),
            Line2D([], [], marker="o", mfc="none", mec="#d62728", ls="", ms=10, mew=1.8, label="relay"),
            Line2D([], [], color="#555555", lw=1.5, label="connected"),
            Line2D([], [], color="#555555", lw=1.5, ls=(0, (3.0, 2.0)), label="disconnected"),
        ]
        if panel.obstacles:
            handles.insert(2, Line2D([], [], color="#b5361f", lw=2.4, label="obstacle"))
        ax.legend(handles=handles, fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0), framealpha=0.9)


def _draw_bars(ax, panel: Panel):
    per = np.asarray(panel.per_robot, float).reshape(-1, 3)
    n = len(per)
    x = np.arange(n)
    dmax = per[:, 0].max() if n and per[:, 0].max() > 0 else 1.0
    w = 0.27
    ax.bar(x - w, per[:, 0] / dmax, w, color="#6c757d", label="d / d_max")
    ax.bar(x, per[:, 1], w, color="#2a9d8f", label="C")
    ax.bar(x + w, per[:, 2], w, color="#e9c46a", label="O")
    ax.set_xticks(x)
    ax.set_xticklabels([f"r{i}" for i in range(n)], fontsize=7, rotation=90 if n > 12 else 0)
    ax.set_ylim(0, 1.22)
    ax.set_yticks([0, 0.2, 0.4, 0.6, 0.8, 1.0])
    ax.set_xlim(-0.6, max(n - 0.4, 0.6))
    ax.set_title("per robot", fontsize=8)
    ax.legend(fontsize=6, loc="upper center", ncol=3)
    ax.tick_params(axis="y", labelsize=7)


def _draw_refits(ax, panel: Panel):
    """The refit history: fitted attenuations [dB] (left) and exponents (right) over the
    mission's time, the prior dashed, a replan as a red vertical line."""
    rs = panel.refits
    t = [float(r["sim_time"]) for r in rs]
    prior = rs[0]["prior"]
    ax2 = ax.twinx()
    for k, color, axis in (("wall_db", "#2b2b2b", ax), ("glass_db", "#8ecae6", ax), ("n_los", "#2a9d8f", ax2), ("n_nlos", "#e76f51", ax2)):
        axis.plot(t, [r["params"][k] for r in rs], "o-", color=color, ms=3, lw=1.2, label=k)
        axis.axhline(prior[k], color=color, ls=(0, (3.0, 2.0)), lw=0.9)
    for r in rs:
        if r["replan"]:
            ax.axvline(float(r["sim_time"]), color="#d62728", lw=1.0, alpha=0.7)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("attenuation [dB]", fontsize=7)
    ax2.set_ylabel("exponent", fontsize=7)
    ax.set_title("refits (dashed: prior; red: replan)", fontsize=8)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=6, loc="upper right")
    ax.tick_params(labelsize=7)
    ax2.tick_params(labelsize=7)


def render(panels: list[Panel], out, *, fmt: str = "png", dpi: int = 150) -> None:
    """Draw ``panels`` (one row each: map and bars) into ``out`` (all or nothing).
    Raises FleetError(:data:`MATPLOTLIB_HINT`) when matplotlib is missing."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise FleetError(MATPLOTLIB_HINT) from None
    out = Path(out)
    n = len(panels)
    sc = panels[0].scenario.map
    aspect = sc.height / sc.width if sc.width > 0 else 0.7
    strip = any(p.refits for p in panels)  # a third column: the refit history
    fig = Figure(figsize=(17.0 if strip else 12.0, max(3.0, 7.0 * aspect + 0.9) * n))
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(n, 3 if strip else 2, width_ratios=[2.4, 1.0, 1.3] if strip else [2.4, 1.0], wspace=0.35, hspace=0.3)
    for k, p in enumerate(panels):
        _draw_map(fig.add_subplot(gs[k, 0]), p, legend=True)
        _draw_bars(fig.add_subplot(gs[k, 1]), p)
        if p.refits:
            _draw_refits(fig.add_subplot(gs[k, 2]), p)

    with atomic_path(out) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight")
