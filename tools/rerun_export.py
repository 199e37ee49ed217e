"""A mission log as a Rerun recording (``.rrd``), on one timeline ``sim_time`` [s].

Entities (2-D, metres, map coordinates; Rerun's 2-D view draws +y downwards, so the
map appears mirrored top to bottom against ``fleet figure``):

- ``map/walls/concrete``, ``map/walls/glass``: the scenario's walls (static);
  ``map/obstacles``: walls reported during the mission, from the time they count;
- ``map/rss_base``: heatmap of the base station's mean RSS (``fleet.signal.rss_field``),
  transparent below gamma and on walls (static, scaled to the cell size);
- ``map/base``, ``map/goals``, ``map/starts``: the base station, the goals, the start
  positions (static, labelled);
- ``robots/r<i>``: each robot's position at every clock tick; ``trajectories/r<i>``:
  the whole trajectory (static); ``plans/r<i>``: the legs of its current plan and
  ``plans/r<i>/relay`` its relay position, from each plan's time;
- ``links``: the live link graph (pairs whose mean RSS is >= gamma) at every tick;
- ``rss/r<i>``: the RSS robot i measured to the base station [dBm];
- ``events``, ``log``: the base station's events and log lines as text logs.

Bulk data (poses, links, RSS) goes out with ``send_columns``, one call per entity.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from fleet.grid import Material
from fleet.signal import rss_field
from fleet.simulate import positions_at

from .logdata import MissionLog, link_states, map_epochs, tick_times

__all__ = ["export_rerun", "ROBOT_COLORS", "rss_rgba"]

ROBOT_COLORS = np.array(
    [
        [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
        [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207],
    ],
    np.uint8,
)
_VIRIDIS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)
_CONCRETE = [60, 60, 60]
_GLASS = [140, 190, 230]
_OBSTACLE = [200, 60, 20]


def rss_rgba(field: np.ndarray, gamma: float, walls: np.ndarray) -> np.ndarray:
    """(ny, nx, 4) uint8 heatmap of an RSS field [dBm]: viridis from gamma to the
    strongest value, transparent below gamma and on wall cells."""
    top = float(np.max(field))
    span = max(top - gamma, 1e-9)
    u = np.clip((field - gamma) / span, 0.0, 1.0) * (len(_VIRIDIS) - 1)
    k = np.minimum(u.astype(np.int64), len(_VIRIDIS) - 2)
    f = (u - k)[..., None]
    rgb = _VIRIDIS[k] * (1 - f) + _VIRIDIS[k + 1] * f
    out = np.empty(field.shape + (4,), np.uint8)
    out[..., :3] = np.rint(rgb).astype(np.uint8)
    out[..., 3] = np.where((field >= gamma) & ~walls, 150, 0).astype(np.uint8)
    return out


def _wall_strips(walls):
    segs = np.array([[w.start, w.end] for w in walls], float).reshape(-1, 2, 2)
    return segs


def export_rerun(ml: MissionLog, out, *, epochs=None, links=None, application_id: str = "fleet") -> dict:
    """Write ``ml`` as a Rerun recording to ``out`` (all or nothing: a temporary file
    beside it, renamed at the end). Returns counts of what was logged.

    links: ``link_states(..., with_links=True)`` at :func:`fleet_tools.logdata.tick_times`, if
    already computed. The measured RSS goes in when ``ml`` was read with ``rss=True``.
    """
    import rerun as rr  # rerun-sdk takes a while to import: only when a recording is asked for

    out = Path(out)
    if epochs is None:
        epochs = map_epochs(ml.scenario, ml.wall_epochs)
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    stats = {"robot_poses": 0, "links": 0, "events": 0, "plans": 0, "rss": 0}
    rec = rr.RecordingStream(application_id, recording_id=f"{ml.mission}")
    try:
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        rec.save(str(tmp))
        rec.send_recording_name(f"{ml.mission} ({ml.algorithm})")
        _log_map(rr, rec, ml, epochs[0][1])
        _log_obstacles(rr, rec, ml)
        times = tick_times(ml)
        tcol = rr.TimeColumn("sim_time", duration=times)
        if links is None:
            links = link_states(ml.rows, times, epochs, ml.base, ml.world_signal, with_links=True)
        P = positions_at(ml.rows, times)  # (K, N, 2)
        stats["robot_poses"] = _log_robots(rr, rec, ml, P, tcol)
        stats["links"] = _log_links(rr, rec, ml, P, links[1], tcol)
        stats["plans"] = _log_plans(rr, rec, ml)
        stats["rss"] = _log_rss(rr, rec, ml)
        stats["events"] = _log_text(rr, rec, ml)
        rec.flush()
        rec.disconnect()
        os.replace(tmp, out)
    except BaseException:
        try:
            rec.disconnect()
        finally:
            tmp.unlink(missing_ok=True)
        raise
    return stats


def _log_map(rr, rec, ml: MissionLog, grid0) -> None:
    """The static map: walls, the base station's RSS heatmap, base, goals, starts."""
    scn = ml.scenario
    for mat, color, name in (("concrete", _CONCRETE, "concrete"), ("glass", _GLASS, "glass")):
        segs = _wall_strips([w for w in scn.map.walls if w.material == mat])
        if len(segs):
            rec.log(f"map/walls/{name}", rr.LineStrips2D(segs, colors=[color], radii=[0.06 if mat == "concrete" else 0.04]), static=True)
    if scn.map.occupancy is not None:
        occ = np.argwhere(scn.map.occupancy)
        if len(occ):
            rec.log("map/walls/concrete", rr.Points2D(grid0.center_of(occ[:, 0], occ[:, 1]), colors=[_CONCRETE], radii=[grid0.resolution / 2]), static=True)
    field = rss_field(grid0, ml.signal, ml.base)
    rec.log("map/rss_base", rr.Image(rss_rgba(field, ml.signal.gamma_dbm, grid0.material != Material.FREE), color_model="RGBA", draw_order=-10.0), static=True)
    rec.log("map/rss_base", rr.Transform3D(translation=[grid0.origin[0], grid0.origin[1], 0.0], scale=grid0.resolution), static=True)
    rec.log("map/base", rr.Points2D([ml.base], colors=[[30, 160, 60]], radii=[0.6], labels=["base station"]), static=True)
    rec.log("map/goals", rr.Points2D(scn.goal_array, colors=[[40, 80, 220]], radii=[0.4], labels=[f"g{k}" for k in range(ml.n_goals)]), static=True)
    rec.log("map/starts", rr.Points2D(scn.robot_array, colors=[[220, 30, 30]], radii=[0.2]), static=True)


def _log_obstacles(rr, rec, ml: MissionLog) -> None:
    """The walls reported during the mission, from the time they count."""
    for t, walls in ml.wall_epochs:
        rec.set_time("sim_time", duration=float(t))
        rec.log("map/obstacles", rr.LineStrips2D(_wall_strips(walls), colors=[_OBSTACLE], radii=[0.08]))


def _log_robots(rr, rec, ml: MissionLog, P: np.ndarray, tcol) -> int:
    """Each robot's position at the ticks (``P``: (K, N, 2) [m]) and its whole
    trajectory; returns the poses logged."""
    n = 0
    for i, r in enumerate(ml.rows):
        color = ROBOT_COLORS[i % len(ROBOT_COLORS)]
        pos = np.ascontiguousarray(P[:, i])
        rec.log(f"robots/r{i}", rr.Points2D.from_fields(labels=[f"r{i}"], colors=[color], radii=[0.5]), static=True)
        rec.send_columns(f"robots/r{i}", indexes=[tcol], columns=rr.Points2D.columns(positions=pos))
        n += len(P)
        rec.log(f"trajectories/r{i}", rr.LineStrips2D([r[:, 1:]], colors=[color], radii=[0.05]), static=True)
    return n


def _log_links(rr, rec, ml: MissionLog, P: np.ndarray, A: np.ndarray, tcol) -> int:
    """The live link graph at every tick (``A``: (K, N+1, N+1) bool, node 0 the base
    station); returns the links logged."""
    nodes_t = np.concatenate([np.broadcast_to(ml.base, (len(P), 1, 2)), P], axis=1)
    iu, ju = np.triu_indices(A.shape[1], 1)
    lk = A[:, iu, ju]  # (K, pairs)
    counts = lk.sum(axis=1)
    kk, pp = np.nonzero(lk)
    strips = np.stack([nodes_t[kk, iu[pp]], nodes_t[kk, ju[pp]]], axis=1)
    if len(strips):
        rec.log("links", rr.LineStrips2D.from_fields(colors=[[60, 200, 90]], radii=[0.04]), static=True)
        rec.send_columns("links", indexes=[tcol], columns=rr.LineStrips2D.columns(strips=strips).partition(counts))
    return int(counts.sum())


def _log_plans(rr, rec, ml: MissionLog) -> int:
    """The legs and relay position of each (robot, seq) plan from the plan's time;
    returns the plans logged."""
    legs: dict = {}
    for p in ml.paths:
        legs.setdefault((p.robot, p.seq), []).append(p)
    for pl in ml.plans:
        rec.set_time("sim_time", duration=pl.sim_time)
        color = ROBOT_COLORS[pl.robot % len(ROBOT_COLORS)]
        got = sorted(legs.get((pl.robot, pl.seq), []), key=lambda p: p.leg)
        strips_p = [p.points for p in got if len(p.points) >= 2]
        if strips_p:
            rec.log(f"plans/r{pl.robot}", rr.LineStrips2D(strips_p, colors=[color], radii=[0.03]))
        else:
            rec.log(f"plans/r{pl.robot}", rr.Clear(recursive=False))
        if pl.relay_at is not None:
            rec.log(f"plans/r{pl.robot}/relay", rr.Points2D([pl.relay_at], colors=[[220, 30, 30]], radii=[0.45], labels=[f"relay r{pl.robot}"]))
        else:
            rec.log(f"plans/r{pl.robot}/relay", rr.Clear(recursive=False))
    return len(ml.plans)


def _log_rss(rr, rec, ml: MissionLog) -> int:
    """The RSS each robot measured to the base station [dBm]; returns the samples logged."""
    if ml.rss is None or not len(ml.rss):
        return 0
    n = 0
    base_rows = np.array([p == "base" for p in ml.rss.peer])
    for i in range(ml.n_robots):
        sel = base_rows & (ml.rss.robot == i)
        if sel.any():
            rec.send_columns(f"rss/r{i}", indexes=[rr.TimeColumn("sim_time", duration=ml.rss.t[sel])], columns=rr.Scalars.columns(scalars=ml.rss.rss_dbm[sel]))
            n += int(sel.sum())
    return n


def _log_text(rr, rec, ml: MissionLog) -> int:
    """The base station's events and the log lines as text logs; returns the events logged."""
    warn = {"robot_lost", "mission_aborted", "obstacle"}
    for ev in ml.events:
        rec.set_time("sim_time", duration=ev.sim_time)
        who = "" if ev.robot is None else f" r{ev.robot}"
        goals = f" goals {list(ev.goals)}" if ev.goals else ""
        rec.log("events", rr.TextLog(f"{ev.type}{who}{goals}: {ev.detail}", level=rr.TextLogLevel.WARN if ev.type in warn else rr.TextLogLevel.INFO))
    levels = {0: rr.TextLogLevel.TRACE, 1: rr.TextLogLevel.DEBUG, 2: rr.TextLogLevel.INFO, 3: rr.TextLogLevel.WARN, 4: rr.TextLogLevel.ERROR, 5: rr.TextLogLevel.CRITICAL}
    for line in ml.logs:
        rec.set_time("sim_time", duration=line.sim_time)
        rec.log("log", rr.TextLog(f"{line.name}: {line.message}", level=levels.get(line.level, rr.TextLogLevel.INFO)))
    return len(ml.events)
