"""A mission's MCAP log as plain data, and what can be recomputed from it alone.

:func:`read_mission_log` is the only I/O here (one :func:`fleet.recording.read_log` of
the file); :func:`mission_log` turns what was read into a :class:`MissionLog`, and the
other functions are pure: the epochs of the map (obstacle walls in force), the mission
metrics (docs/metrics.md), the link state of every robot at given times, and a
timeline of what happened.

The log is replayed the way the base station processed it (``fleet_basestation.node``), in
file order, which is the base station's processing order (it records each robot
message just before handling it, and what it publishes right after):

- trajectories: the ``trail`` rows of each robot's poses concatenated, skipping rows
  older than the last one kept (``BaseStation.on_pose``); poses of a robot between its
  ``robot_lost`` event and its ``robot_rejoined`` event are ignored, as the base
  station ignores them; a robot that never reported keeps its start row;
- the state (trajectories, visits, wall epochs, lost and rejoined robots) is a
  :class:`fleet.state.MissionState` fed as the base station fed its own, one handler
  per message kind (``_on_pose``, ``_on_event``, ...);
- visits: one per ``goal_reached`` event, at its ``visit_time`` (the event's own
  ``sim_time`` is the tick, not the visit instant); a log written before the field
  gets the time of the trajectory row that reached the goal (``_legacy_visit_time``);
- epochs: each robot ``obstacle`` message that names walls not yet known adds an epoch
  at the current tick's time, with every extra wall known so far
  (``BaseStation.on_obstacle``; the replan that follows carries the same walls in its
  ``fleet.Plan`` messages, at the same ``sim_time``);
- robot messages the base station dropped as invalid are dropped here too: they are
  checked against their schema (``X.decode`` of their :mod:`fleet.messages` record)
  unless the log's ``fleet.result`` says the mission saw no invalid message, in which
  case parsing the JSON is enough (and about three times faster; a pose's ``trail`` is
  then all that is parsed of it, :func:`_trail`);
- every message with a record (plan, event, path, RSS report, obstacle) is read through
  it; one that does not fit its record (a hand-made message that lacks a field) counts
  as invalid. A log of an older message version (its schemas' ``$id``) has its plans
  and paths upgraded as read (:func:`fleet.messages.upgrade`), then checked.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from fleet.errors import FleetError
from fleet.grid import Grid
from fleet.messages import MESSAGE_VERSION, EventMsg, Leg, MessageError, ObstacleMsg, PathMsg, PlanMsg, PoseMsg, RssMsg, decode, parse_key, stored_version, upgrade
from fleet.metrics import MissionMetrics, adjacency, connectivity, mission_metrics
from fleet.names import mission_robot
from fleet.recording import LogRead, read_log
from fleet.scenario import Scenario, scenario_from_message
from fleet.signal import SignalParams
from fleet.simulate import Visit, positions_at
from fleet.state import MissionState, epoch_grids
from fleet.walls import Wall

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
    "obstacle_epochs",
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
    legs: tuple[Leg, ...]  # the legs as logged


@dataclass(frozen=True)
class PathRecord:
    """One planned leg a robot published: ``points`` (K, 2) [m]."""

    sim_time: float
    robot: int
    seq: int
    leg: int
    depart: float
    points: np.ndarray
    priority: int = -1  # the leg's place in its plan's planning order (-1: unknown)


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
    lost: dict[int, float]  # robot -> sim time of its first robot_lost event (it may have rejoined since)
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
    rejoined: list = field(default_factory=list)  # (robot, sim time lost, sim time back) per robot_rejoined event
    coverage: dict = field(default_factory=dict)  # plan seq -> [coverage fields the robots shared, their bytes]
    strongest: dict = field(default_factory=dict)  # plan seq -> strongest fields the robots sent (CA-FMM)
    state: MissionState | None = field(default=None, repr=False)  # the reducer that read it (map epochs cached)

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


@dataclass
class _Reader:
    """What :func:`mission_log` has read so far: the mission's state
    (:class:`fleet.state.MissionState`, the base station's own account) and the records
    of each kind. One handler per message kind updates it."""

    scn: Scenario
    state: MissionState
    rss: bool  # keep the RSS reports
    check: bool  # validate robot messages against their schema
    now: float = 0.0  # sim time of the last clock tick
    dt: float | None = None
    ticks: list = field(default_factory=list)
    plans: list = field(default_factory=list)
    paths: list = field(default_factory=list)
    events: list = field(default_factory=list)
    logs: list = field(default_factory=list)
    obstacle_reports: list = field(default_factory=list)
    refits: list = field(default_factory=list)
    coverage: dict = field(default_factory=dict)  # plan seq -> [fields shared, bytes]
    strongest: dict = field(default_factory=dict)  # plan seq -> strongest fields sent
    rss_cols: tuple = field(default_factory=lambda: ([], [], [], [], [], []))  # t, robot, peer, position, peer position, rss
    ever_lost: dict = field(default_factory=dict)  # robot -> time of its first robot_lost event
    last_added: dict = field(default_factory=dict)  # robot -> rows its last pose added [a, b) (legacy visit times)
    used_rows: set = field(default_factory=set)  # (robot, row) taken by a legacy visit time
    invalid: int = 0
    other: int = 0
    version: int = MESSAGE_VERSION  # the log's message version (older ones are upgraded as read)


# --- robot messages (robot index i, the record; of a pose its trail)


def _on_pose(rd: _Reader, i: int, trail) -> None:
    # A lost robot's poses are ignored until it rejoins, as the base station ignores them.
    if i not in rd.state.lost_at:
        rd.last_added[i] = rd.state.pose(i, trail)


def _on_path(rd: _Reader, i: int, obj: PathMsg) -> None:
    pts = np.array(obj.points, float).reshape(-1, 2)
    rd.paths.append(PathRecord(float(obj.sim_time), i, int(obj.seq), int(obj.leg), float(obj.depart), pts, int(obj.priority)))


def _on_obstacle(rd: _Reader, i: int, obj: ObstacleMsg) -> None:
    rd.obstacle_reports.append((rd.now, i, obj.walls))
    rd.state.walls(rd.now, obj.walls)  # at the current tick's time, as BaseStation.on_obstacle


def _rss_of(obj: RssMsg) -> tuple:
    """What :func:`_on_rss` reads of a report: (time, position, peers, peer positions, RSS)."""
    ms = obj.measurements
    return float(obj.sim_time), obj.position, [x.peer for x in ms], [x.position for x in ms], [float(x.rss_dbm) for x in ms]


def _rss_fast(data: bytes) -> tuple:
    """:func:`_rss_of` of a report payload known to be valid, from its JSON without the
    record: reading a log's RSS takes half the time (17 ms instead of 30 for the 1064
    reports of a 4-robot mission)."""
    obj = json.loads(data)
    ms = obj["measurements"]
    return float(obj["sim_time"]), obj["position"], [x["peer"] for x in ms], [x["position"] for x in ms], [float(x["rss_dbm"]) for x in ms]


def _on_rss(rd: _Reader, i: int, report: tuple) -> None:
    st, position, peer, q, v = report
    k = len(peer)
    # all columns computed before any grows, so they stay aligned
    t, p = [st] * k, [position] * k
    ct, cr, cpeer, cp, cq, cv = rd.rss_cols
    ct += t
    cr += [i] * k
    cp += p
    cpeer += peer
    cq += q
    cv += v


# --- base-station messages (validated when written)


def _on_clock(rd: _Reader, obj) -> None:
    rd.now = float(obj["sim_time"])
    rd.ticks.append(rd.now)
    if rd.dt is None:
        rd.dt = float(obj.get("dt", DEFAULT_DT))


def _on_event(rd: _Reader, obj: EventMsg) -> None:
    robot = _index(obj.robot)
    ev = EventRecord(float(obj.sim_time), str(obj.type), robot, tuple(int(g) for g in obj.goals), str(obj.detail))
    rd.events.append(ev)
    n, goals = len(rd.scn.robots), rd.scn.goals
    if robot is None or robot >= n:
        return
    if ev.type == "robot_lost":
        rd.state.lost(robot, ev.sim_time)
        rd.ever_lost.setdefault(robot, ev.sim_time)
    elif ev.type == "robot_rejoined":
        rd.state.rejoined(robot, ev.sim_time)
    elif ev.type == "goal_reached" and ev.goals and 0 <= ev.goals[0] < len(goals):
        vt = obj.visit_time
        if vt is None:  # a log from before the field
            vt = _legacy_visit_time(ev, goals[ev.goals[0]], rd.state.rows.get(robot, []), rd.last_added.get(robot), rd.used_rows)
        rd.state.visit(ev.goals[0], robot, float(vt))


def _on_refit(rd: _Reader, obj) -> None:
    rd.refits.append(obj)


def _on_plan(rd: _Reader, obj: PlanMsg) -> None:
    i = _index(obj.robot)
    if i is None:
        return
    ra = obj.relay_at
    rd.plans.append(
        PlanRecord(
            float(obj.sim_time),
            i,
            int(obj.seq),
            tuple(leg.goal for leg in obj.legs),
            None if ra is None else (float(ra[0]), float(ra[1])),
            obj.walls or (),
            obj.legs,
        )
    )


def _on_log(rd: _Reader, m) -> None:
    try:
        o = m.obj
        rd.logs.append(LogLine(m.log_time_ns, float(o.get("sim_time", rd.now)), int(o.get("level", 0)), str(o.get("name", "")), str(o.get("message", ""))))
    except (FleetError, AttributeError, TypeError, ValueError):
        rd.invalid += 1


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


def _trail_of(obj: PoseMsg) -> tuple:
    return obj.trail


# kind -> (handler, record class, what the handler reads of the record (None: the record),
# the same from a payload known to be valid (None: the record, unchecked))
_ROBOT_HANDLERS = {
    "pose": (_on_pose, PoseMsg, _trail_of, _trail),
    "path": (_on_path, PathMsg, None, None),
    "obstacle": (_on_obstacle, ObstacleMsg, None, None),
    "rss": (_on_rss, RssMsg, _rss_of, _rss_fast),
}
# clock and refit messages have no record: the handlers read their dicts
_BASE_HANDLERS = {"base/clock": (_on_clock, None), "base/event": (_on_event, EventMsg), "base/refit": (_on_refit, None)}


def _feed(rd: _Reader, m, pfx: str, kinds=None) -> None:
    """One logged message into ``rd``, as the base station processed it (robot messages
    of other ids, or invalid ones, dropped as it dropped them). ``kinds``: only these
    robot message kinds and base topics (None: all)."""
    topic = m.topic
    if not topic.startswith(pfx):
        if topic == "/log":
            if kinds is None:
                _on_log(rd, m)
        else:
            rd.other += 1
        return
    rest = topic[len(pfx):]
    if rest.startswith("robot/"):
        parts = rest.split("/")
        if len(parts) != 3:
            rd.other += 1
            return
        i = _index(parts[1])
        kind = parts[2]
        if i is None or i >= len(rd.scn.robots) or (kinds is not None and kind not in kinds):
            return  # not one of the mission's robots: the base station ignores it
        if kind == "log":  # a robot's own log line (how it planned: waits, revision passes)
            _on_log(rd, m)
            return
        if kind == "coverage":  # fields for the robots' own planning: nothing the metrics read
            try:
                obj = decode(topic, m.data) if rd.check else json.loads(m.data)
                seq = int(obj["seq"])
                got = rd.coverage.setdefault(seq, [0, 0])
                got[0] += len(obj["fields"])
                got[1] += len(m.data)
                if "strongest" in obj:
                    rd.strongest[seq] = rd.strongest.get(seq, 0) + 1
            except (MessageError, ValueError, KeyError, TypeError):
                rd.invalid += 1  # (the base station dropped it as invalid too)
            return
        if (kind == "rss" and not rd.rss) or (kind == "pose" and i in rd.state.lost_at):
            return
        entry = _ROBOT_HANDLERS.get(kind)
        if entry is None:  # outside the key space: the base station dropped it as invalid
            rd.invalid += rd.check
            return
        handler, cls, read, fast = entry
        try:
            if rd.version < MESSAGE_VERSION and kind == "path":
                # (a path of an older message version, as the current version has it)
                rec = cls.from_dict(upgrade(cls.SCHEMA, json.loads(m.data), rd.version))
                arg = rec if read is None else read(rec)
            elif not rd.check and fast is not None:
                arg = fast(m.data)
            else:
                rec = cls.decode(m.data, topic) if rd.check else cls.from_dict(json.loads(m.data), check=False)
                arg = rec if read is None else read(rec)
        except (MessageError, ValueError, KeyError):
            rd.invalid += 1
            return
        handler(rd, i, arg)
        return
    if rest.startswith("base/plan/"):
        handler, cls = _on_plan, PlanMsg
    else:
        handler, cls = _BASE_HANDLERS.get(rest, (None, None))
    if kinds is not None and rest not in kinds:
        return
    # Base-station messages: written by the base station after encoding (validated).
    try:
        obj = m.obj
    except FleetError:
        rd.invalid += 1
        return
    if handler is not None:
        if cls is not None and rd.version < MESSAGE_VERSION:
            obj = cls.from_dict(upgrade(cls.SCHEMA, obj, rd.version))  # (checked as upgraded)
        elif cls is not None:
            obj = cls.from_dict(obj, check=False)
        handler(rd, obj)


def _read(log: LogRead, mission: str, scn: Scenario, *, rss: bool, check: bool, kinds=None) -> _Reader:
    rd = _Reader(scn, MissionState(scn), rss, check, version=log_version(log))
    pfx = f"fleet/{mission}/"
    for m in log.messages:
        try:
            _feed(rd, m, pfx, kinds)
        except (KeyError, TypeError, ValueError, IndexError, AttributeError):
            # A message that parses but lacks what its schema promises (a foreign or
            # hand-made log): counted, never a crash.
            rd.invalid += 1
    return rd


def log_version(log: LogRead) -> int:
    """The message version a log was written with (its schemas' ``$id``): the current
    one for a log that stores no schema of ours."""
    versions = {v for v in (stored_version(info.data) for info in log.schemas.values()) if v is not None}
    return min(versions) if versions else MESSAGE_VERSION


def obstacle_epochs(log: LogRead, mission: str, scn: Scenario) -> list[tuple[float, tuple[Wall, ...]]]:
    """The wall epochs of ``mission`` in ``log`` (a log may hold several missions):
    [(from time, extra walls in force)], from the robots' obstacle reports at the
    clock's time, as the base station made them (see the module docstring)."""
    return _read(log, mission, scn, rss=False, check=True, kinds=("obstacle", "base/clock")).state.wall_epochs


def mission_log(log: LogRead, *, rss: bool = True) -> MissionLog:
    """The :class:`MissionLog` of what :func:`fleet.recording.read_log` read (pure):
    each message fed, in file order, to the handler of its kind."""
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
    rd = _read(log, mission, scn, rss=rss, check=check)
    table = None
    if rss:
        rss_t, rss_r, rss_peer, rss_p, rss_q, rss_v = rd.rss_cols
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
        dt=rd.dt if rd.dt is not None else DEFAULT_DT,
        rows=rd.state.trails(),
        visits=rd.state.visits(),
        wall_epochs=list(rd.state.wall_epochs),
        plans=rd.plans,
        paths=rd.paths,
        events=rd.events,
        logs=rd.logs,
        ticks=np.asarray(rd.ticks, float),
        lost=dict(rd.ever_lost),
        obstacle_reports=rd.obstacle_reports,
        rss=table,
        result=dict(result) if result is not None else None,
        complete=log.complete,
        error=log.error,
        n_messages=len(log.messages),
        invalid=rd.invalid,
        other_topics=rd.other,
        messages=log.messages,
        refits=rd.refits,
        rejoined=list(rd.state.rejoins),
        coverage=rd.coverage,
        strongest=rd.strongest,
        state=rd.state,
    )


_VISIT_AT = re.compile(r"at t = ([0-9.eE+-]+) s")


def _legacy_visit_time(ev: EventRecord, goal, rows: list, added, used: set) -> float:
    """The visit time of a ``goal_reached`` event without ``visit_time`` (logs written
    before the field): the time of the trajectory row that reached ``goal`` within the
    rows the robot's last pose added (where the base station found it), else the time
    the event's text names ("... at t = 12.5 s"), else the event's tick. The only
    reading of event text; newer logs carry the field."""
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
    return epoch_grids(scn.map, wall_epochs)


def recompute_metrics(ml: MissionLog, epochs=None) -> MissionMetrics:
    """The mission's metrics from the log alone (no planner): what the base station
    computed at the end of the mission, for a complete log."""
    if epochs is None:
        epochs = map_epochs(ml.scenario, ml.wall_epochs)
    return mission_metrics(ml.rows, ml.visits, ml.n_goals, ml.base, ml.world_signal, epochs)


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
            A = adjacency(grid, signal, base, positions_at(rows, times[chunk]))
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
        robot = _index(line.name)  # a robot's own line: how it planned (waits, revision passes)
        if (line.level >= 3 or robot is not None) and line.message not in details:  # not a repeat of an event
            out.append(TimelineEntry(line.sim_time, "warning" if line.level >= 3 else "planning", robot, f"{line.name or 'log'}: {line.message}"))
    out += planning_entries(ml)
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


def planning_entries(ml: MissionLog) -> list[TimelineEntry]:
    """One timeline line per plan round: how many leg paths the robots published from
    their own processes (each on its own topic), whether every CA-FMM leg came after the
    paths of every leg before it in the plan's priority order (Alg. 1), and which legs
    went out again in a revision pass."""
    planner = {(p.seq, p.robot, k): getattr(leg, "planner", "ca-fmm") for p in ml.plans for k, leg in enumerate(p.legs)}
    out = []
    for seq in sorted({p.seq for p in ml.paths}):
        rows = [p for p in ml.paths if p.seq == seq]
        seen: set[int] = set()
        again: list[int] = []
        late = None
        legs = {p.priority for p in rows}
        for p in rows:
            if p.priority in seen:
                again.append(p.priority)
                continue
            if late is None and planner.get((seq, p.robot, p.leg)) == "ca-fmm":
                missing = sorted(q for q in legs if q < p.priority and q not in seen)
                if missing:
                    late = f"r{p.robot}'s leg of priority {p.priority} before {missing}"
            seen.add(p.priority)
        text = f"plan {seq}: {len(seen)} leg paths planned by the robots themselves, " + (
            "in priority order" if late is None else f"not in priority order ({late}: a wait given up)")
        if again:
            text += f"; published again in a revision pass: priorities {sorted(set(again))}"
        if seq in ml.coverage:
            n, size = ml.coverage[seq]
            k = ml.strongest.get(seq, 0)
            said = [f"{n} coverage fields shared by the robots that solved them"] if n or not k else []
            said += [f"{k} strongest coverage fields, each for the next leg"] if k else []
            text += f"; {' and '.join(said)} ({size / 1024:.0f} KiB)"
        out.append(TimelineEntry(min(p.sim_time for p in rows), "paths", None, text))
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
