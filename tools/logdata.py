"""A mission's MCAP log as plain data, and what can be recomputed from it alone.

:func:`read_mission_log` is the only I/O here (one :func:`fleet.recording.read_log` of
the file); :func:`mission_log` turns what was read into a :class:`MissionLog`, and the
other functions are pure: the epochs of the map (obstacle walls in force), the mission
metrics (docs/metrics.md), the link state of every robot at given times, and a
timeline of what happened.

The log is replayed the way the base station processed it (``basestation.node``), in
file order, which is the base station's processing order (it records each robot
message just before handling it, and what it publishes right after):

- trajectories: the ``trail`` rows of each robot's poses concatenated, skipping rows
  older than the last one kept (``BaseStation.on_pose``); poses of a robot after its
  ``robot_lost`` event are ignored, as the base station ignores them; a robot that
  never reported keeps its start row;
- visits: one per ``goal_reached`` event, at the time of the trajectory row that
  reached the goal (the event's own ``sim_time`` is the tick, not the visit instant);
- epochs: each robot ``obstacle`` message that names walls not yet known adds an epoch
  at the current tick's time, with every extra wall known so far
  (``BaseStation.on_obstacle``; the replan that follows carries the same walls in its
  ``fleet.Plan`` messages, at the same ``sim_time``);
- robot messages the base station dropped as invalid are dropped here too: they are
  checked against their schema (:func:`fleet.messages.decode`) unless the log's
  ``fleet.result`` says the mission saw no invalid message, in which case parsing the
  JSON is enough (and about three times faster).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fleet.errors import FleetError
from fleet.grid import Grid
from fleet.messages import MessageError, decode, parse_key
from fleet.metrics import MissionMetrics, adjacency, connectivity, mission_metrics
from fleet.names import mission_robot
from fleet.recording import LogRead, read_log
from fleet.scenario import Scenario, Wall, build_grid, scenario_from_message, wall_from_message
from fleet.signal import SignalParams
from fleet.simulate import Visit

__all__ = [
    "LogDataError",
    "MissionLog",
    "PlanRecord",
    "PathRecord",
    "EventRecord",
    "LogLine",
    "RssTable",
    "TimelineEntry",
    "RobotSummary",
    "read_mission_log",
    "mission_log",
    "mission_of",
    "map_epochs",
    "recompute_metrics",
    "link_states",
    "tick_times",
    "timeline",
    "robot_summaries",
    "relay_robots",
]

DEFAULT_DT = 0.5  # [s] tick of the base station when the log holds no clock message


class LogDataError(FleetError):
    """A file is an MCAP log but not a readable fleet mission log."""


@dataclass(frozen=True)
class PlanRecord:
    """One ``fleet.Plan``: the tasks robot ``robot`` got at ``sim_time`` [s]."""

    sim_time: float
    robot: int
    seq: int
    goals: tuple  # goal index (or None for a relay leg) of each leg, in order
    relay_at: tuple[float, float] | None
    walls: tuple[Wall, ...]  # obstacle walls in force when planned
    legs: tuple  # the legs as logged (dicts)


@dataclass(frozen=True)
class PathRecord:
    """One planned leg a robot published: ``points`` (K, 2) [m]."""

    sim_time: float
    robot: int
    seq: int
    leg: int
    depart: float
    points: np.ndarray


@dataclass(frozen=True)
class EventRecord:
    """A ``fleet.Event`` of the base station (robot as an index or None)."""

    sim_time: float
    type: str
    robot: int | None
    goals: tuple[int, ...]
    detail: str


@dataclass(frozen=True)
class LogLine:
    """A ``foxglove.Log`` line, with the simulation time of the tick it was written in."""

    log_time_ns: int
    sim_time: float
    level: int
    name: str
    message: str


@dataclass(frozen=True)
class RssTable:
    """Every RSS measurement the robots reported, one row each: time [s], robot index,
    peer name ('base' or 'r<k>'), robot and peer positions (M, 2) [m], RSS [dBm]."""

    t: np.ndarray
    robot: np.ndarray
    peer: tuple[str, ...]
    position: np.ndarray
    peer_position: np.ndarray
    rss_dbm: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class MissionLog:
    """Everything a mission log says, as plain values (see the module docstring)."""

    path: Path
    mission: str
    algorithm: str
    seed: int
    scenario: Scenario
    signal: SignalParams
    dt: float  # [s] per clock tick
    rows: list[np.ndarray]  # per robot (K_i, 3) [t, x, y]
    visits: list[Visit]  # sorted by (time, goal)
    wall_epochs: list[tuple[float, tuple[Wall, ...]]]  # (from time, extra walls in force)
    plans: list[PlanRecord]
    paths: list[PathRecord]
    events: list[EventRecord]
    logs: list[LogLine]
    ticks: np.ndarray  # sim times [s] of the clock ticks, in order
    lost: dict[int, float]  # robot -> sim time of its robot_lost event
    obstacle_reports: list[tuple[float, int, tuple[Wall, ...]]]  # (time, robot, walls)
    rss: RssTable | None  # None unless read with rss=True
    result: dict[str, str] | None  # the "fleet.result" metadata (None: mission unfinished)
    complete: bool  # the file was a complete MCAP
    error: str | None  # what the salvage lost (LogRead.error)
    n_messages: int
    invalid: int  # robot messages dropped as invalid (as the base station dropped them)
    other_topics: int  # messages outside this mission's key space (and not /log)
    messages: list = field(default_factory=list, repr=False)  # the LogMessages, file order
    refits: list = field(default_factory=list)  # the fleet.Refit messages (--refit), in order

    @property
    def world_signal(self) -> SignalParams:
        """The radio the links are judged under: the scenario's ``world.signal`` when it
        gives one, else the mission's signal (as the base station judged them)."""
        return self.scenario.world if self.scenario.world is not None else self.signal

    @property
    def n_robots(self) -> int:
        return len(self.rows)

    @property
    def n_goals(self) -> int:
        return len(self.scenario.goals)

    @property
    def base(self) -> np.ndarray:
        return np.asarray(self.scenario.base_station, float)

    @property
    def end_time(self) -> float:
        """Last simulation time the log reaches [s]."""
        ends = [float(r[-1, 0]) for r in self.rows] + [v.time for v in self.visits]
        if len(self.ticks):
            ends.append(float(self.ticks[-1]))
        return max(ends + [0.0])


# --------------------------------------------------------------------------- reading


def read_mission_log(path, *, rss: bool = True) -> MissionLog:
    """Read the mission log at ``path`` (salvaging a damaged file).

    Raises :class:`fleet.recording.LogError` when ``path`` is not an MCAP file at all
    (missing, a directory, bad magic) and :class:`LogDataError` when it is an MCAP file
    without a fleet mission in it. ``rss=False`` skips the RSS reports (faster).
    """
    return mission_log(read_log(path), rss=rss)


def mission_of(log: LogRead) -> tuple[str, dict, dict]:
    """(mission name, scenario message dict, scenario metadata) of a log; LogDataError
    when the log holds no mission (no ``fleet/<mission>/base/scenario`` topic and no
    ``fleet.scenario`` metadata)."""
    path = log.path
    meta = log.metadata.get("fleet.scenario") or {}
    found = {}
    for m in log.messages:
        if m.topic.startswith("fleet/") and m.topic.endswith("/base/scenario"):
            try:
                mission, kind, _ = parse_key(m.topic)
            except MessageError:
                continue
            if kind == "scenario" and mission not in found:
                found[mission] = m
    if len(found) > 1:
        raise LogDataError(f"{path}: holds several missions ({', '.join(sorted(found))}); tools read one mission per log")
    if found:
        mission, m = next(iter(found.items()))
        try:
            obj = m.obj
        except FleetError as e:
            raise LogDataError(f"{path}: the scenario message is damaged: {e}") from None
        if not isinstance(obj, dict) or not isinstance(obj.get("scenario"), dict):
            raise LogDataError(f"{path}: the scenario message on {m.topic} holds no scenario mapping")
        return mission, obj, meta
    if meta.get("yaml") and meta.get("mission"):
        import yaml

        try:
            d = yaml.safe_load(meta["yaml"])
        except yaml.YAMLError as e:
            raise LogDataError(f"{path}: the fleet.scenario metadata is not YAML: {str(e).splitlines()[0]}") from None
        if not isinstance(d, dict):
            raise LogDataError(f"{path}: the fleet.scenario metadata holds no scenario mapping")
        obj = {"scenario": d, "algorithm": meta.get("algorithm", "?"), "seed": meta.get("seed", "0")}
        return meta["mission"], obj, meta
    topics = log.topics
    shown = ", ".join(topics[:5]) + (", ..." if len(topics) > 5 else "")
    raise LogDataError(
        f"{path}: not a fleet mission log (no fleet/<mission>/base/scenario topic and no fleet.scenario metadata; "
        f"topics: {shown or 'none'})"
    )


_index = mission_robot  # the one rule for robot ids (fleet.names)


def _wall_of(w) -> Wall:
    return wall_from_message(w)


_VISIT_AT = re.compile(r"at t = ([0-9.eE+-]+) s")


def mission_log(log: LogRead, *, rss: bool = True) -> MissionLog:
    """The :class:`MissionLog` of what :func:`fleet.recording.read_log` read (pure)."""
    path = log.path
    mission, sobj, meta = mission_of(log)
    try:
        scn = scenario_from_message(sobj)
    except FleetError as e:
        raise LogDataError(f"{path}: the scenario in the log is not valid: {e}") from None
    signal = scn.signal
    if isinstance(sobj.get("signal"), dict):
        try:
            signal = SignalParams(**sobj["signal"])
        except (TypeError, FleetError) as e:
            raise LogDataError(f"{path}: the signal parameters in the log are not valid: {e}") from None
    algorithm = str(sobj.get("algorithm") or meta.get("algorithm") or "?")
    try:
        seed = int(sobj.get("seed", meta.get("seed", 0)))
    except (TypeError, ValueError):
        seed = 0
    result = log.metadata.get("fleet.result")
    check = result is None or result.get("invalid_messages") != "0"

    n = len(scn.robots)
    goals = scn.goals
    pfx = f"fleet/{mission}/"
    rows: dict[int, list] = {}
    last_added: dict[int, tuple[int, int]] = {}
    used_rows: set = set()
    lost: dict[int, float] = {}
    visits: list[Visit] = []
    plans, paths, events, logs = [], [], [], []
    obstacle_reports = []
    known_walls: list[Wall] = []
    known_keys: set = set()
    wall_epochs: list[tuple[float, tuple[Wall, ...]]] = []
    ticks = []
    dt = None
    now = 0.0
    invalid = 0
    other = 0
    rss_t, rss_r, rss_peer, rss_p, rss_q, rss_v = [], [], [], [], [], []
    refits = []

    for m in log.messages:
        try:
            topic = m.topic
            if not topic.startswith(pfx):
                if topic == "/log":
                    try:
                        o = m.obj
                        logs.append(LogLine(m.log_time_ns, float(o.get("sim_time", now)), int(o.get("level", 0)), str(o.get("name", "")), str(o.get("message", ""))))
                    except (FleetError, AttributeError, TypeError, ValueError):
                        invalid += 1
                else:
                    other += 1
                continue
            rest = topic[len(pfx):]
            if rest.startswith("robot/"):
                parts = rest.split("/")
                if len(parts) != 3:
                    other += 1
                    continue
                i = _index(parts[1])
                kind = parts[2]
                if i is None or i >= n:
                    continue  # not one of the mission's robots: the base station ignores it
                if kind == "rss" and not rss:
                    continue
                if kind == "pose" and i in lost:
                    continue
                try:
                    if check:
                        obj = decode(topic, m.data)
                        trail = obj.get("trail")
                    elif kind == "pose":
                        obj, trail = None, _trail(m.data)
                    else:
                        obj = json.loads(m.data)
                except (MessageError, ValueError, KeyError):
                    invalid += 1
                    continue
                if kind == "pose":
                    r = rows.setdefault(i, [])
                    a = len(r)
                    for t, x, y in trail:
                        if r and t < r[-1][0] - 1e-12:
                            continue
                        r.append((float(t), float(x), float(y)))
                    last_added[i] = (a, len(r))
                elif kind == "path":
                    pts = np.array([[p["position"]["x"], p["position"]["y"]] for p in obj["poses"]], float).reshape(-1, 2)
                    paths.append(PathRecord(float(obj["sim_time"]), i, int(obj["seq"]), int(obj["leg"]), float(obj["depart"]), pts))
                elif kind == "obstacle":
                    walls = tuple(_wall_of(w) for w in obj["walls"])
                    obstacle_reports.append((now, i, walls))
                    new = False
                    for w in walls:
                        key = w
                        if key not in known_keys:
                            known_keys.add(key)
                            known_walls.append(w)
                            new = True
                    if new:
                        wall_epochs.append((now, tuple(known_walls)))
                elif kind == "rss":
                    ms = obj["measurements"]
                    k = len(ms)
                    # all columns computed before any grows, so they stay aligned
                    peer, q, v = [x["peer"] for x in ms], [x["position"] for x in ms], [float(x["rss_dbm"]) for x in ms]
                    t, p = [float(obj["sim_time"])] * k, [obj["position"]] * k
                    rss_t += t
                    rss_r += [i] * k
                    rss_p += p
                    rss_peer += peer
                    rss_q += q
                    rss_v += v
                continue
            # Base-station messages: written by the base station after encoding (validated).
            try:
                obj = m.obj
            except FleetError:
                invalid += 1
                continue
            if rest == "base/clock":
                now = float(obj["sim_time"])
                ticks.append(now)
                if dt is None:
                    dt = float(obj.get("dt", DEFAULT_DT))
            elif rest == "base/event":
                robot = _index(obj.get("robot"))
                ev = EventRecord(float(obj["sim_time"]), str(obj["type"]), robot, tuple(int(g) for g in obj.get("goals", ())), str(obj.get("detail", "")))
                events.append(ev)
                if ev.type == "robot_lost" and robot is not None and robot not in lost:
                    lost[robot] = ev.sim_time
                elif ev.type == "goal_reached" and robot is not None and ev.goals and 0 <= ev.goals[0] < len(goals) and robot < n:
                    visits.append(Visit(ev.goals[0], robot, _visit_time(ev, goals[ev.goals[0]], rows.get(robot, []), last_added.get(robot), used_rows)))
            elif rest == "base/refit":
                refits.append(obj)
            elif rest.startswith("base/plan/"):
                i = _index(obj.get("robot"))
                if i is None:
                    continue
                ra = obj.get("relay_at")
                plans.append(
                    PlanRecord(
                        float(obj["sim_time"]),
                        i,
                        int(obj["seq"]),
                        tuple(leg.get("goal") for leg in obj.get("legs", ())),
                        None if ra is None else (float(ra[0]), float(ra[1])),
                        tuple(_wall_of(w) for w in obj.get("walls", ())),
                        tuple(obj.get("legs", ())),
                    )
                )
        except (KeyError, TypeError, ValueError, IndexError, AttributeError):
            # A message that parses but lacks what its schema promises (a foreign or
            # hand-made log): counted, never a crash.
            invalid += 1
    out_rows = []
    for i in range(n):
        r = rows.get(i)
        if not r:
            s = scn.robots[i]
            r = [(0.0, float(s[0]), float(s[1]))]
        out_rows.append(np.asarray(r, float))
    visits.sort(key=lambda v: (v.time, v.goal))
    table = None
    if rss:
        table = RssTable(
            np.asarray(rss_t, float),
            np.asarray(rss_r, np.int64),
            tuple(rss_peer),
            np.asarray(rss_p, float).reshape(-1, 2),
            np.asarray(rss_q, float).reshape(-1, 2),
            np.asarray(rss_v, float),
        )
    return MissionLog(
        path=Path(path),
        mission=mission,
        algorithm=algorithm,
        seed=seed,
        scenario=scn,
        signal=signal,
        dt=dt if dt is not None else DEFAULT_DT,
        rows=out_rows,
        visits=visits,
        wall_epochs=wall_epochs,
        plans=plans,
        paths=paths,
        events=events,
        logs=logs,
        ticks=np.asarray(ticks, float),
        lost=lost,
        obstacle_reports=obstacle_reports,
        rss=table,
        result=dict(result) if result is not None else None,
        complete=log.complete,
        error=log.error,
        n_messages=len(log.messages),
        invalid=invalid,
        other_topics=other,
        messages=log.messages,
        refits=refits,
    )


_DECODER = json.JSONDecoder()


def _trail(data: bytes) -> list:
    """The ``trail`` of a pose payload known to be valid, parsing just that array.

    In valid JSON the bytes ``,"trail":`` can only be a key (a quote inside a string is
    escaped), and a closed schema has one such key; anything else parses in full.
    """
    s = data.decode("utf-8")
    k = s.find(',"trail":')
    if k >= 0 and s.find(',"trail":', k + 1) < 0:
        try:
            return _DECODER.raw_decode(s, k + 9)[0]
        except ValueError:
            pass
    return json.loads(s)["trail"]


def _visit_time(ev: EventRecord, goal, rows: list, added, used: set) -> float:
    """The time of the trajectory row that reached ``goal`` (within the rows that the
    robot's last pose added, where the base station found it)."""
    gx, gy = goal
    if added is not None:
        for k in range(added[0], added[1]):
            t, x, y = rows[k]
            if abs(x - gx) < 1e-9 and abs(y - gy) < 1e-9 and (ev.robot, k) not in used:
                used.add((ev.robot, k))
                return float(t)
    m = _VISIT_AT.search(ev.detail)
    if m:
        try:
            return float(m.group(1))
        except ValueError:
            pass
    return ev.sim_time


# --------------------------------------------------------------------------- derived


def map_epochs(scn: Scenario, wall_epochs) -> list[tuple[float, Grid]]:
    """[(from time [s], grid)]: the scenario's map from 0, then with each set of extra
    walls from its time on (the ``epochs`` of :func:`fleet.metrics.mission_metrics`)."""
    out = [(0.0, build_grid(scn.map))]
    for t, walls in wall_epochs:
        out.append((float(t), build_grid(scn.map, extra_walls=tuple(walls))))
    return out


def recompute_metrics(ml: MissionLog, epochs=None) -> MissionMetrics:
    """The mission's metrics from the log alone (no planner): what the base station
    computed at the end of the mission, for a complete log."""
    if epochs is None:
        epochs = map_epochs(ml.scenario, ml.wall_epochs)
    return mission_metrics(ml.rows, ml.visits, ml.n_goals, ml.base, ml.world_signal, epochs)


def _positions(rows, t: np.ndarray) -> np.ndarray:
    out = np.empty((len(t), len(rows), 2))
    for i, r in enumerate(rows):
        out[:, i, 0] = np.interp(t, r[:, 0], r[:, 1])
        out[:, i, 1] = np.interp(t, r[:, 0], r[:, 2])
    return out


def link_states(rows, times, epochs, base, signal: SignalParams, *, with_links: bool = False):
    """Link state of every robot at ``times`` (K,) [s].

    Returns reached (K, N) bool: the robot reaches the base station through links (as
    for C_i); with ``with_links`` also the adjacency (K, N+1, N+1) bool, node 0 the base
    station. Positions are interpolated from ``rows`` (per robot (K_i, 3) [t, x, y]);
    the grid is the one of ``epochs`` in force at each time.
    """
    times = np.asarray(times, float)
    N = len(rows)
    K = len(times)
    reached = np.zeros((K, N), bool)
    links = np.zeros((K, N + 1, N + 1), bool) if with_links else None
    bounds = [e[0] for e in epochs[1:]] + [np.inf]
    # Larger chunks let adjacency evaluate standing pairs once; bound the memory.
    per_chunk = max(50, 200_000 // max(1, (N + 1) * N // 2))
    for k, ((t0, grid), t1) in enumerate(zip(epochs, bounds)):
        sel = np.flatnonzero(((times >= t0) | (k == 0)) & (times < t1))
        if not len(sel):
            continue
        for chunk in np.array_split(sel, max(1, len(sel) // per_chunk)):
            A = adjacency(grid, signal, base, _positions(rows, times[chunk]))
            rc, _ = connectivity(A)
            reached[chunk] = rc[:, 1:]
            if with_links:
                links[chunk] = A
    return (reached, links) if with_links else reached


def relay_robots(ml: MissionLog) -> dict[int, tuple[float, float]]:
    """Robots whose last plan gives them a relay position -> their final position [m]."""
    last = {}
    for p in ml.plans:
        last[p.robot] = p
    return {i: (float(ml.rows[i][-1, 1]), float(ml.rows[i][-1, 2])) for i, p in sorted(last.items()) if p.relay_at is not None}


@dataclass(frozen=True)
class TimelineEntry:
    """One line of a mission's timeline: at ``t`` [s], ``kind``, a readable ``text``."""

    t: float
    kind: str
    robot: int | None
    text: str


def refit_text(r: dict) -> str:
    """One line of a fleet.Refit: the fitted parameters (+- standard error), the samples,
    and the replan it triggered or why not."""
    if r.get("error"):
        return f"refit {r['seq']} failed ({r['samples']} samples): {r['error']}"
    p, se = r["params"], r.get("stderr", {})

    def val(k, nd):
        e = se.get(k)
        return f"{k} {p[k]:.{nd}f}" + (f" +- {e:.{nd}f}" if e is not None else " (prior)")

    head = ", ".join(val(k, nd) for k, nd in (("l0_db", 2), ("n_los", 3), ("n_nlos", 3), ("wall_db", 2), ("glass_db", 2)))
    what = f"replans: {r['legs_broken']} of {r['legs_checked']} legs lose their coverage" if r["replan"] else (
        f"no replan ({r['legs_broken']} of {r['legs_checked']} legs lose their coverage, no goal left)" if r["legs_broken"] else f"no replan: the plan's {r['legs_checked']} legs keep their coverage")
    return f"refit {r['seq']}: {head}; {r['samples']} samples ({r['samples_los']} LoS, {r['samples_nlos']} NLoS); {what}"


def tick_times(ml: MissionLog) -> np.ndarray:
    """The clock tick times of the log [s], sorted, unique (just 0 without a clock)."""
    return np.unique(ml.ticks) if len(ml.ticks) else np.array([0.0])


def timeline(ml: MissionLog, epochs=None, reached=None) -> list[TimelineEntry]:
    """What happened, in time order: the base station's events (start, plans and
    replans with their detail, goals reached at their visit instant, robots lost,
    obstacles, the end), warnings it logged, and every moment a robot loses or regains
    the link to the base station (sampled at the clock ticks, through relays as for C_i)."""
    if epochs is None:
        epochs = map_epochs(ml.scenario, ml.wall_epochs)
    out: list[TimelineEntry] = []
    visit_of = {}
    for v in ml.visits:
        visit_of.setdefault((v.goal, v.robot), v.time)
    for ev in ml.events:
        who = "" if ev.robot is None else f"r{ev.robot}"
        t = ev.sim_time
        if ev.type == "mission_start":
            text = f"mission start: {ev.detail}"
        elif ev.type in ("plan", "replan"):
            text = f"{ev.type}: {ev.detail}"
        elif ev.type == "goal_reached":
            g = ev.goals[0] if ev.goals else None
            t = visit_of.get((g, ev.robot), t)
            text = f"goal {g} reached by {who}"
        elif ev.type == "robot_lost":
            text = f"{who} lost" + (f" (its goals {list(ev.goals)} go back to the planner)" if ev.goals else "")
        elif ev.type == "obstacle":
            text = f"obstacle: {ev.detail}"
        elif ev.type == "mission_done":
            text = f"mission done: {ev.detail}"
        elif ev.type == "mission_aborted":
            text = f"mission aborted: {ev.detail}"
        else:
            text = f"{ev.type}: {ev.detail}"
        out.append(TimelineEntry(t, ev.type, ev.robot, text))
    details = {ev.detail for ev in ml.events}
    for line in ml.logs:
        if line.level >= 3 and line.message not in details:  # not a repeat of an event
            out.append(TimelineEntry(line.sim_time, "warning", None, f"{line.name or 'log'}: {line.message}"))
    times = tick_times(ml)
    if reached is None:
        reached = link_states(ml.rows, times, epochs, ml.base, ml.world_signal)
    for r in ml.refits:
        out.append(TimelineEntry(float(r["sim_time"]), "refit", None, refit_text(r)))
    for i in range(ml.n_robots):
        stop = ml.lost.get(i, np.inf)
        if not reached[0, i]:
            out.append(TimelineEntry(float(times[0]), "link", i, f"r{i} starts out of reach of the base station"))
        for k in range(1, len(times)):
            if times[k] > stop:
                break
            if reached[k, i] != reached[k - 1, i]:
                text = f"r{i} regains the link to the base station" if reached[k, i] else f"r{i} loses the link to the base station"
                out.append(TimelineEntry(float(times[k]), "link", i, text))
    if not any(ev.type == "mission_done" for ev in ml.events):
        why = "the log is cut short" if not ml.complete else "the mission did not finish"
        out.append(TimelineEntry(ml.end_time, "log_end", None, f"log ends: no mission_done event ({why})"))
    # Same instant: the base station's events in log order, then link changes and
    # warnings, then the mission's end (sort is stable).
    rank = {"refit": -1, "link": 1, "warning": 1, "mission_done": 2, "mission_aborted": 2, "log_end": 3}
    out.sort(key=lambda e: (e.t, rank.get(e.kind, 0)))
    return out


@dataclass(frozen=True)
class RobotSummary:
    robot: int
    d: float  # [m] travelled
    goals: tuple[int, ...]  # visited, in order
    C: float  # fraction of [0, T] connected to the base station
    O: float  # fraction of [0, T] relaying another robot's route
    relay: bool  # its last plan gives it a relay position
    lost_at: float | None
    end: tuple[float, float]  # final position [m]


def robot_summaries(ml: MissionLog, metrics: MissionMetrics) -> list[RobotSummary]:
    relays = relay_robots(ml)
    out = []
    for i in range(ml.n_robots):
        pr = metrics.per_robot[i]
        out.append(
            RobotSummary(
                i,
                pr["d"],
                tuple(v.goal for v in ml.visits if v.robot == i),
                pr["C"],
                pr["O"],
                i in relays,
                ml.lost.get(i),
                (float(ml.rows[i][-1, 1]), float(ml.rows[i][-1, 2])),
            )
        )
    return out
