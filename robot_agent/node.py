"""The robot agent's state machine, without Zenoh: messages in, messages out.

Each method takes one decoded message and returns the messages to publish as
``(kind, obj)`` pairs (kind as in :func:`fleet.messages.key_for`; ``obj`` the message
dict, built from its record: :data:`fleet.messages.TYPED`). Plans and peers' paths and
obstacles are read through their records (``PlanMsg``, ``PathMsg``, ``ObstacleMsg``),
given as records or as the dicts :func:`fleet.messages.decode` returns (what
``fleet_robot_agent.run`` hands on). The process in ``fleet_robot_agent.run`` wires it to the
transport; tests drive it directly.

What the agent does (paper Alg. 1 and 2, distributed part):
- from its plan (tasks: targets, departure times, each leg's planning priority and
  relays) it computes each leg's path itself, CA-FMM or FMM, and publishes it. A CA-FMM
  leg is planned once the paths of every leg before it in the plan's priority order have
  come from the peers (Alg. 1): the speed map is the coverage of the base station and of
  those paths by :func:`fleet.planning.common.leg_coverage`, the offline planners' own
  rule. The process bounds the wait; past it the leg is planned from the paths it has,
  and its log says so (a ``log`` message: the mission's log and stderr). A peer's leg
  that comes after it planned without it makes it replan its legs after it; a changed
  leg starts one revision pass per plan round in every robot (:meth:`_peer_changed`):
  each leg after the change is published once more in priority order, replanned when
  its coverage changed, so replans cannot cascade and the plans end as the offline ones;
- on each clock tick it moves along its timed trajectory, publishes its pose with the
  exact trajectory rows passed since the last tick, and an RSS report: the signal model
  to the base station and to every live peer, at the peer's position on its published
  legs, with multipath drawn from its own seeded generator; the model is the world's
  (scenario ``world.signal``, else the planning prior);
- it reports a scripted obstacle (scenario ``events``) once the obstacle exists and it
  comes within sensing range;
- recovery (paper Sect. 7, ``recover="back"``): it keeps the last point of its path
  where it was in coverage (linked to the base station, directly or through peers, by
  the signal model of the walls that exist, scripted obstacles included; while no
  scripted obstacle the plan's map lacks exists, its RSS report decides: a link to the
  base station or to a peer). When it finds
  itself out of coverage where its plan's map says it should be in (an obstacle the
  map lacks shadows it) for ``coverage_ticks`` ticks, or when it loses the base station
  (``begin_recovery``, from the process), it drives back along its own path to that
  point; its poses say ``recovering`` until it is there, and the base station then
  replans its goals. ``recover="hold"``: it stands where it is.
"""

from __future__ import annotations

import collections
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from fleet.messages import Leg as PlanLeg
from fleet.messages import ObstacleMsg, PathMsg, PlanMsg, Pose3D, PoseMsg, RssMeasurement, RssMsg, Timestamp, as_record, robot_index
from fleet.mission import problem_of
from fleet.planning.common import FieldCache, Leg, Planner, leg_coverage, peer_leg, point_tuples
from fleet.scenario import build_grid, scenario_from_message
from fleet.signal import SignalParams, linked, measure_rss
from fleet.simulate import SENSING_RANGE, position_at, positions_at, robot_rows, segment_distance
from fleet.walls import Wall

__all__ = ["AgentConfig", "RobotAgent", "robot_index"]

RECOVER_MODES = ("back", "hold")


@dataclass(frozen=True)
class AgentConfig:
    robot: str
    mission: str
    seed: int = 0
    sensing_range: float = SENSING_RANGE
    recover: str = "back"  # one of RECOVER_MODES
    coverage_ticks: int = 2  # ticks out of coverage (unexpectedly) before it drives back

    def __post_init__(self):
        if self.recover not in RECOVER_MODES:
            raise ValueError(f"recover: {self.recover!r} is not one of {RECOVER_MODES}")


def _walls_key(walls: Iterable[Wall]) -> tuple:
    """A set of walls as a key: each as a message carries it (floats)."""
    return tuple(sorted(((float(w.start[0]), float(w.start[1])), (float(w.end[0]), float(w.end[1])), w.material, float(w.thickness)) for w in walls))


@dataclass
class RobotAgent:
    cfg: AgentConfig
    scenario: object = None
    rows: np.ndarray | None = None
    seq: int = -1
    last_t: float = -1.0
    tick: int = -1
    synced_t: float = -1.0  # sim time up to which the rows follow the base station's clock or plan
    peers: dict = field(default_factory=dict)  # robot -> its planned trajectory
    gone: set = field(default_factory=set)  # peers whose liveliness token went away
    reported: set = field(default_factory=set)  # walls keys already reported by anyone
    extra_walls: tuple = ()
    last_connected: tuple | None = None  # (t, x, y): the last tick it was in coverage
    out_ticks: int = 0  # consecutive ticks out of coverage where its map says it is in
    recovery: dict | None = None  # while driving back: {"since", "end", "to", "why"}
    drove_back: bool = False  # its rows are a drive back, not its plan (until the next plan)
    recovered_seqs: set = field(default_factory=set)  # plans it already drove back from
    said_hello: bool = False  # (a process without a plan says hello on its first tick)
    round: dict = field(default_factory=dict)  # the current plan's legs as planned so far (on_plan)
    heard: dict = field(default_factory=dict)  # (seq, priority) -> PeerLeg: the peers' legs of the plans
    held_clock: list = field(default_factory=list)  # ticks that came while its legs were being planned
    notes: list = field(default_factory=list)  # log lines for the process to print (how it planned)
    dropped: collections.Counter = field(default_factory=collections.Counter)  # peers' paths dropped, by reason
    revisions: int = 0  # legs replanned because a peer's leg changed
    _planner: object = None
    _true: tuple = (None, None)  # (walls key, grid) of the world as it is

    # ------------------------------------------------------------- set-up
    def on_scenario(self, msg: dict) -> None:
        self.scenario = scenario_from_message(msg)
        self.signal = SignalParams(**msg["signal"])
        # The building's own radio draws the RSS (scenario world.signal); the plans' model
        # (``signal``, the prior or the base station's refit) only shapes the paths.
        self.world = self.scenario.world if self.scenario.world is not None else self.signal
        self.grid = build_grid(self.scenario.map)
        self.cache = FieldCache(self.grid, self.signal)
        self.base = np.asarray(self.scenario.base_station, float)
        idx = robot_index(self.cfg.robot)
        if idx >= len(self.scenario.robots):
            raise ValueError(f"{self.cfg.robot}: the scenario has only {len(self.scenario.robots)} robots")
        self.start = np.asarray(self.scenario.robots[idx], float)
        self.rows = np.array([[0.0, self.start[0], self.start[1]]])
        # One generator per robot, seeded from the mission seed and the robot index.
        self.rng = np.random.default_rng([int(msg.get("seed", self.cfg.seed)), idx])
        self._planner = Planner(problem_of(self.scenario, self.grid), self.cache)

    @property
    def ready(self) -> bool:
        return self.scenario is not None

    def position(self, t: float) -> np.ndarray:
        return position_at(self.rows, t)[0]

    # ------------------------------------------------------------- plan
    def on_plan(self, msg: PlanMsg | Mapping) -> list[tuple[str, dict]]:
        """A new plan: its legs are planned in priority order (Alg. 1), each CA-FMM leg
        once the paths of every leg before it in the plan have come from the peers
        (:meth:`on_peer_path`), or when the wait is given up (:meth:`stop_waiting`).
        Returns the paths it can plan now; clock ticks wait until every leg is planned."""
        plan = as_record(PlanMsg, msg)
        if plan.seq <= self.seq:
            return []  # a repeat or an old plan
        walls = plan.walls or ()
        if plan.signal is not None and SignalParams(**plan.signal) != self.signal:
            # The base station replanned with a model refitted to the RSS (--refit):
            # this plan's coverage is that model's.
            self.signal = SignalParams(**plan.signal)
            self.cache = FieldCache(self.grid, self.signal)
        if _walls_key(walls) != _walls_key(self.extra_walls):
            self.extra_walls = walls
            self.grid = build_grid(self.scenario.map, extra_walls=self.extra_walls)
            self.cache = FieldCache(self.grid, self.signal)
        pts = [plan.start] + [leg.target for leg in plan.legs]
        if not self.grid.inside(np.asarray(pts, float).reshape(-1, 2)).all():
            raise ValueError(f"plan {plan.seq}: a start or target point lies outside the map")
        mine = [leg.priority for leg in plan.legs]
        if len(set(mine)) != len(mine):
            raise ValueError(f"plan {plan.seq}: two legs with the same priority {mine}")
        self.seq = plan.seq
        t0 = float(plan.sim_time)
        if 0.0 <= self.last_t < t0 - 1e-9 and not self.drove_back:
            self._hold(t0)  # a plan for a robot that missed ticks: it rejoined
        self.drove_back = False
        self.recovery = None
        self.synced_t = max(self.synced_t, t0)
        self.round = {"plan": plan, "t0": t0, "start": np.asarray(plan.start, float), "legs": {}, "used": {}, "revised": set(), "kept": None,
                      "lacked": {}, "repeats": set(), "pass": None}
        self._planner = pl = Planner(replace(problem_of(self.scenario, self.grid), signal=self.signal), self.cache)
        # (swept on this plan's map: the paths of this plan that came before it)
        self.heard = {key: peer_leg(pl, leg.robot, leg.priority, leg.path) for key, leg in self.heard.items() if key[0] >= self.seq}
        return self._advance()

    @property
    def waiting(self) -> bool:
        """Legs of the current plan are not planned yet (waiting for peers' paths), or its
        revision pass has legs left to publish."""
        if not self.round:
            return False
        return self._planning or bool(self._pass_left())

    @property
    def _planning(self) -> bool:
        return len(self.round["legs"]) < len(self.round["plan"].legs)

    def missing(self) -> list[int]:
        """Priorities of the peers' legs the next leg to plan (or to publish in the
        revision pass) still waits for."""
        if not self.waiting:
            return []
        rd = self.round
        if self._planning:
            return self._lacks(rd["plan"].legs[len(rd["legs"])])
        return self._pass_lacks(rd["plan"].legs[self._pass_left()[0]])

    def _lacks(self, leg: PlanLeg) -> list[int]:
        if leg.planner != "ca-fmm":
            return []
        mine = {l.priority for l in self.round["plan"].legs}
        return [q for q in range(leg.priority) if q not in mine and (self.seq, q) not in self.heard]

    def stop_waiting(self, waited: float) -> list[tuple[str, dict]]:
        """The wait for peers' paths is over (``waited`` [s], the process's bound): the
        legs left are planned (or published in the revision pass) with the paths it
        has, and the log says which it lacked."""
        if not self.waiting:
            return []
        lack = self.missing()
        rd = self.round
        if self._planning:
            k = len(rd["legs"])
            note = self._note(f"{self.cfg.robot}: plan {self.seq}: waited {waited:.1f} s for peers' paths; plans legs {k}.. "
                              f"without the legs of priorities {lack} (from the peers' paths it has)", 3)
            return [note] + self._advance(force=True)
        note = self._note(f"{self.cfg.robot}: plan {self.seq}: waited {waited:.1f} s in the revision pass from priority {rd['pass']['from']}; "
                          f"publishes legs {self._pass_left()} without the legs of priorities {lack} (from the peers' paths it has)", 3)
        return [note] + self._pass_advance(force=True)

    # ------------------------------------------------------------- revision pass
    # A peer's leg of the current plan that changes (or one that comes after this robot
    # planned without it) starts ONE revision pass per plan round, in priority order,
    # in every robot: each leg after it is published once more, after the pass's paths
    # of every leg between (replanned when its coverage changed, else as it was: the
    # robots after it know it is settled). Legs before the pass's start are final, so
    # replans cannot cascade: at most one more path per leg per plan round.
    def _pass_left(self) -> list[int]:
        rd = self.round
        ps = rd["pass"]
        if ps is None:
            return []
        return [k for k, leg in enumerate(rd["plan"].legs) if leg.priority > ps["from"] and k not in ps["done"]]

    def _pass_lacks(self, leg: PlanLeg) -> list[int]:
        ps = self.round["pass"]
        mine = {l.priority for l in self.round["plan"].legs}
        return [q for q in range(ps["from"] + 1, leg.priority) if q not in mine and q not in ps["heard"]]

    def _begins(self) -> list[float]:
        """When each leg of the current plan begins [s], with the paths it has now."""
        rd = self.round
        t, out = rd["t0"], []
        for k, leg in enumerate(rd["plan"].legs):
            begin = max(float(leg.depart), t)
            out.append(begin)
            t = begin + float(np.hypot(*np.diff(rd["legs"][k], axis=0).T).sum()) / self.scenario.speed
        return out

    def _start_pass(self, p: int) -> None:
        rd = self.round
        rd["pass"] = {"from": p, "heard": {q for q in rd["repeats"] if q > p}, "done": set()}

    def _pass_advance(self, force: bool = False) -> list[tuple[str, dict]]:
        """Publish the legs of the revision pass whose peers' legs before them are in (all
        of them when ``force``), in order; each replanned when its coverage changed."""
        rd = self.round
        if self._planning or rd["pass"] is None:
            return []
        ps, legs, out, changed = rd["pass"], rd["plan"].legs, [], False
        for k in self._pass_left():
            leg = legs[k]
            if self._pass_lacks(leg) and not force:
                break
            ps["done"].add(k)
            # (a leg begun is not replanned: what it travelled of it is in its poses already)
            if leg.planner == "ca-fmm" and self._begins()[k] >= self.last_t - 1e-9 and self._replan(k):
                changed = True
                out.append(self._note(f"{self.cfg.robot}: plan {self.seq}: leg {k} replanned in the revision pass from priority {ps['from']}: its coverage changed"))
            out.append(("path", self._path_msg(k, float(leg.depart), rd["legs"][k], max(self.last_t, rd["t0"]))))
        if changed:
            self._set_rows()
        return out + self._release()

    def _release(self) -> list[tuple[str, dict]]:
        """The clock ticks that waited for its legs, once they are all out."""
        out: list[tuple[str, dict]] = []
        if self.waiting:
            return out
        held, self.held_clock = self.held_clock, []
        for msg in held:
            out += self.on_clock(msg)
        return out

    def _peer_changed(self, p: int, late: bool) -> list[tuple[str, dict]]:
        """The peer's leg of priority ``p`` of the current plan changed, or came after this
        robot planned some of its legs without it (``late``)."""
        rd = self.round
        ps = rd["pass"]
        if ps is not None:
            if p > ps["from"]:
                ps["heard"].add(p)  # a leg of the pass (replanned)
                return self._pass_advance()
            if not any(legs.priority > p for k, legs in enumerate(rd["plan"].legs) if k in ps["done"]):
                ps["from"] = p  # (it came after a later one: nothing published yet, the pass starts earlier)
                return self._pass_advance()
            return [self._note(f"{self.cfg.robot}: plan {self.seq}: the peer's leg of priority {p} changed after the revision pass from priority "
                               f"{ps['from']} began: its legs are not replanned again (one pass per plan round)")]
        if late:
            # It planned legs without this one: once every path it planned without is in,
            # they are replanned, in order, up to the first that changes, which starts
            # the pass (the peers see that change).
            lacked = set().union(*(rd["lacked"][k] for k in rd["legs"]))
            if any((self.seq, q) not in self.heard for q in lacked):
                return []
            first = min(lacked)
            for k in sorted(k for k in rd["legs"] if rd["plan"].legs[k].priority > first):
                leg = rd["plan"].legs[k]
                if leg.planner != "ca-fmm" or self._begins()[k] < self.last_t - 1e-9 or not self._replan(k):
                    continue
                path = rd["legs"][k]
                self._start_pass(int(leg.priority))
                rd["pass"]["done"].add(k)
                self._set_rows()
                note = self._note(f"{self.cfg.robot}: plan {self.seq}: leg {k} replanned: the peer's leg of priority {p} came after it was planned; "
                                  f"a revision pass from priority {leg.priority} follows")
                return [note, ("path", self._path_msg(k, float(leg.depart), path, max(self.last_t, rd["t0"])))] + self._pass_advance()
            return []
        if any(l.priority > p for l in rd["plan"].legs):
            self._start_pass(p)
            return self._pass_advance()
        return []

    def _before(self, priority: int) -> list:
        """The peers' legs of this plan heard so far with a priority below ``priority``."""
        return [leg for (sq, q), leg in self.heard.items() if sq == self.seq and q < priority]

    def _coverage(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(sources, standing) of CA-FMM leg ``k``, from the peers' legs heard before it."""
        leg = self.round["plan"].legs[k]
        return leg_coverage(self.base, self._before(leg.priority), self.cfg.robot, leg.relays)

    def _leg_path(self, k: int, coverage: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, tuple]:
        """Leg ``k``'s path and the coverage it used (``coverage``: :meth:`_coverage`, if known)."""
        legs = self.round["plan"].legs
        leg = legs[k]
        pos = self.round["start"] if k == 0 else np.asarray(legs[k - 1].target, float)
        target = np.asarray(leg.target, float)
        if leg.planner != "ca-fmm":
            return self._planner.leg_path(pos, target, leg.planner), ()
        sources, standing = self._coverage(k) if coverage is None else coverage
        path = self._planner.leg_path(pos, target, "ca-fmm", sources, standing)
        return path, (point_tuples(sources), point_tuples(standing))

    def _replan(self, k: int) -> bool:
        """CA-FMM leg ``k`` planned again if its coverage changed (solved only then); True
        when its path changed."""
        rd = self.round
        coverage = self._coverage(k)
        used = (point_tuples(coverage[0]), point_tuples(coverage[1]))
        if used == rd["used"][k]:
            return False
        rd["used"][k] = used
        path, _ = self._leg_path(k, coverage)
        if np.array_equal(path, rd["legs"][k]):
            return False
        rd["legs"][k] = path
        rd["revised"].add(k)
        self.revisions += 1
        return True

    def _advance(self, force: bool = False) -> list[tuple[str, dict]]:
        """Plan the legs whose peers' paths are in (all of them when ``force``), in order;
        with the last one planned, the trajectory, the revision pass if one began, and
        any clock tick that waited."""
        out = []
        rd = self.round
        legs = rd["plan"].legs
        while len(rd["legs"]) < len(legs):
            lack = self.missing()
            if lack and not force:
                return out
            k = len(rd["legs"])
            path, used = self._leg_path(k)
            rd["legs"][k], rd["used"][k], rd["lacked"][k] = path, used, set(lack)
            out.append(("path", self._path_msg(k, float(legs[k].depart), path, rd["t0"])))
        self._set_rows()
        return out + self._pass_advance() + self._release()

    def _set_rows(self) -> None:
        rd = self.round
        legs = [Leg(rd["legs"][k], float(l.depart), l.kind, l.goal, l.planner) for k, l in enumerate(rd["plan"].legs)]
        t0 = rd["t0"]
        new_rows, _ = robot_rows(rd["start"], legs, self.scenario.speed, t0)
        # Keep what was travelled up to t0, then the new plan (as fleet.mission does).
        # A process that joins a mission under way (restarted mid-mission) has no past:
        # it is where the base station last saw it, the plan's start.
        if rd["kept"] is None:
            if self.rows is None or self.last_t < 0.0:
                rd["kept"] = np.zeros((0, 3))
            elif t0 <= 0.0:
                # A new plan at t = 0 after its first pose: that pose's row (its start)
                # stays the first, as the base station has it.
                rd["kept"] = np.array([[t0, *self.position(t0)]])
            else:
                # The row at t0 goes out with the next pose, so that the base station's
                # copy of the trajectory bends where this one does.
                self.last_t = min(self.last_t, t0 - 1e-9)
                here = self.position(t0)
                rd["kept"] = np.vstack([self.rows[self.rows[:, 0] < t0], [[t0, here[0], here[1]]]])
        self.rows = new_rows if not len(rd["kept"]) else np.vstack([rd["kept"], new_rows[1:]])

    def _path_msg(self, k: int, depart: float, path: np.ndarray, t: float) -> dict:
        return PathMsg(
            timestamp=Timestamp.of(t),
            frame_id="map",
            poses=tuple([Pose3D.planar(x, y) for x, y in path]),
            mission=self.cfg.mission,
            robot=self.cfg.robot,
            seq=self.seq,
            leg=k,
            priority=int(self.round["plan"].legs[k].priority),
            depart=depart,
            sim_time=t,
        ).to_dict()

    # ------------------------------------------------------------- peers
    def on_peer_path(self, msg: PathMsg | Mapping) -> list[tuple[str, dict]]:
        """A peer's planned leg. It feeds this robot's CA-FMM (a leg of the current
        plan, by its priority: :meth:`on_plan`), and with its legs this robot knows
        where the peer is at any tick without hearing its poses (paths are published
        once per plan, poses every tick by every robot: N^2 messages a tick).

        A path this robot cannot use is dropped and counted (``dropped``, by reason)
        with a ValueError: from itself or a robot outside the mission, off the map, of
        an older plan than the peer's last. Returns the paths it planned (or replanned)
        because of it."""
        m = as_record(PathMsg, msg)
        try:
            k = robot_index(m.robot)
        except ValueError:
            k = None
        if k is None or m.robot == self.cfg.robot or k >= len(self.scenario.robots):
            self.dropped["robot"] += 1
            raise ValueError(f"{m.robot}: a path from a robot that is not a peer of {self.cfg.robot} in this mission")
        if m.robot in self.gone:
            return []
        path = np.array(m.points, dtype=float).reshape(-1, 2)
        if len(path) == 0 or not self.grid.inside(path).all():
            self.dropped["map"] += 1
            raise ValueError(f"{m.robot}: path leg {m.leg} is empty or leaves the map")
        peer = self.peers.setdefault(m.robot, {"seq": -1, "legs": {}, "t0": 0.0, "base_rows": None, "rows": None})
        if m.seq < peer["seq"] or m.seq < self.seq:
            self.dropped["stale"] += 1
            raise ValueError(f"{m.robot}: path of plan {m.seq}, older than plan {max(peer['seq'], self.seq)}")
        t0 = float(m.sim_time)
        if m.seq > peer["seq"]:
            old = peer["rows"]
            if old is None:
                s = np.asarray(self.scenario.robots[k], float)
                old = np.array([[0.0, s[0], s[1]]])
            keep = old[old[:, 0] < t0]
            peer.update(seq=m.seq, legs={}, t0=t0, base_rows=keep)
        peer["legs"][m.leg] = Leg(path, float(m.depart), "relay")
        legs = [peer["legs"][i] for i in sorted(peer["legs"])]
        new_rows, _ = robot_rows(legs[0].path[0], legs, self.scenario.speed, peer["t0"])
        peer["rows"] = np.vstack([peer["base_rows"], new_rows]) if len(peer["base_rows"]) else new_rows
        # For CA-FMM: the leg by its place in the plan's order.
        key = (int(m.seq), int(m.priority))
        prev = self.heard.get(key)
        if prev is not None and prev.robot != m.robot:
            self.dropped["priority"] += 1
            raise ValueError(f"{m.robot}: path with priority {key[1]}, which is {prev.robot}'s in plan {key[0]}")
        if prev is not None and np.array_equal(prev.path, path):
            return self._confirmed(key)  # a repeat: the leg is settled in a revision pass
        self.heard[key] = peer_leg(self._planner, m.robot, key[1], path)
        if key[0] != self.seq or not self.round:
            return []
        rd = self.round
        changed = prev is not None
        late = prev is None and any(key[1] in rd["lacked"].get(k, ()) for k in rd["legs"])
        if rd["pass"] is not None and key[1] > rd["pass"]["from"] and not changed:
            # (the leg's first path, planned by a robot that was still planning when the
            # change came: it is settled for the pass)
            rd["pass"]["heard"].add(key[1])
        if self._planning and not (changed and any(rd["plan"].legs[k].priority > key[1] for k in rd["legs"])):
            return self._advance()
        if changed or late or rd["pass"] is not None:
            out = self._peer_changed(key[1], late and not changed)
            return out + (self._advance() if self._planning else [])
        return []

    def _confirmed(self, key: tuple) -> list[tuple[str, dict]]:
        rd = self.round
        if key[0] != self.seq or not rd:
            return []
        rd["repeats"].add(key[1])
        ps = rd["pass"]
        if ps is not None and key[1] > ps["from"]:
            ps["heard"].add(key[1])
            return self._pass_advance()
        return []

    def _note(self, text: str, level: int = 2) -> tuple[str, dict]:
        """A line for the mission's log (robot/<name>/log, recorded by the base station)
        and the process's stderr; ``level`` as foxglove.Log (2 info, 3 warning)."""
        self.notes.append(text)
        now = time.time_ns()
        t = max(self.last_t, self.round["t0"] if self.round else 0.0, 0.0)
        return ("log", {"timestamp": {"sec": now // 10**9, "nsec": now % 10**9}, "level": level, "message": text[:4000],
                        "name": self.cfg.robot, "file": "robot_agent/node.py", "line": 0, "mission": self.cfg.mission, "sim_time": t})

    def peer_positions(self, robots: list[str], t: float) -> np.ndarray:
        """(len(robots), 2) [m]: where the peers are at ``t`` on their published legs."""
        return positions_at([self.peers[n]["rows"] for n in robots], t)[0]

    def on_peer_gone(self, robot: str) -> None:
        self.peers.pop(robot, None)
        self.gone.add(robot)

    def on_peer_alive(self, robot: str) -> None:
        """A peer lost earlier is back: its paths of the next plan count again."""
        self.gone.discard(robot)

    def _hold(self, t: float) -> None:
        """The clock went on without this robot (its link was cut, it was hung): it stood
        where it was at its last tick, and the rest of its old plan is void."""
        r = self.rows
        here = self.position(self.last_t)
        self.rows = np.vstack([r[r[:, 0] <= self.last_t], [[t, here[0], here[1]]]])

    def on_obstacle(self, msg: ObstacleMsg | Mapping) -> None:
        self.reported.add(_walls_key(as_record(ObstacleMsg, msg).walls))

    # ------------------------------------------------------------- tick
    def on_clock(self, msg: dict) -> list[tuple[str, dict]]:
        if self.waiting:
            # Its legs are not all planned (peers' paths to come): the tick waits for them.
            self.held_clock.append(msg)
            return []
        if self.seq < 0:
            # No plan yet (a new process joining a mission under way): nothing true to
            # report, but a hello once, so that the base station plans for it.
            if self.said_hello:
                return []
            self.said_hello = True
            return [self.hello()]
        t = float(msg["sim_time"])
        if self.last_t >= 0.0 and t > max(self.last_t, self.synced_t) + 1.5 * float(msg["dt"]) and not self.drove_back:
            self._hold(t)  # ticks missed while cut off; a new plan follows
        self.synced_t = max(self.synced_t, t)
        self.tick = int(msg["tick"])
        r = self.rows
        trail = r[(r[:, 0] > self.last_t) & (r[:, 0] <= t)] if self.last_t >= 0 else r[r[:, 0] <= t]
        self.last_t = t
        pos = self.position(t)
        rss = self._rss(t, pos)
        self._watch_coverage(t, pos, rss)
        state = self._state(t, pos)
        back_to = (float(self.recovery["to"][0]), float(self.recovery["to"][1])) if state == "recovering" else None
        out = [
            ("pose", self._pose_msg(t, pos, state, trail, back_to=back_to)),
            ("rss", rss.to_dict()),
        ]
        out += self._sense(t, pos)
        return out

    def _state(self, t: float, pos: np.ndarray) -> str:
        if self.recovery is not None:
            if t < self.recovery["end"] - 1e-9:
                return "recovering"
            self.recovery = None  # back at its last connected point: it waits for a plan
        r = self.rows
        if t >= float(r[-1, 0]):
            return "idle"
        nxt = r[r[:, 0] > t][0]
        return "moving" if np.hypot(nxt[1] - pos[0], nxt[2] - pos[1]) > 1e-12 else "waiting"

    # ------------------------------------------------------------- recovery
    def _true_grid(self, t: float):
        """The map with every wall that exists at ``t``: the plan's and the scripted
        obstacles' (what the radio sees, whether reported or not); the plan's grid
        itself when that is all."""
        walls = set(self.extra_walls) | {w for ev in self.scenario.events if ev.time <= t for w in ev.walls}
        if walls == set(self.extra_walls):
            return self.grid
        key = frozenset(walls)
        if self._true[0] != key:
            self._true = (key, build_grid(self.scenario.map, extra_walls=tuple(sorted(walls, key=lambda w: (w.start, w.end, w.material)))))
        return self._true[1]

    def in_coverage(self, t: float, pos: np.ndarray, grid) -> bool:
        """Linked to the base station at ``t``, directly or through live peers (at their
        planned positions), on ``grid`` by the signal model (no multipath draw).

        A search outwards from this robot, one vectorised link test per hop: most ticks
        end at the first (a direct link), so 50 peers cost little more than one."""
        nodes = np.vstack([self.base[None], self.peer_positions(sorted(self.peers, key=robot_index), t)])
        todo = np.ones(len(nodes), bool)  # not reached yet; node 0 is the base station
        frontier = np.asarray(pos, float).reshape(1, 2)
        while len(frontier) and todo.any():
            idx = np.flatnonzero(todo)
            a = np.repeat(frontier, len(idx), axis=0)
            b = np.tile(nodes[idx], (len(frontier), 1))
            hit = linked(grid, self.signal, a, b).reshape(len(frontier), len(idx)).any(axis=0)
            if hit[0] and idx[0] == 0:
                return True
            todo[idx[hit]] = False
            frontier = nodes[idx[hit]]
        return False

    def _watch_coverage(self, t: float, pos: np.ndarray, rss: RssMsg) -> None:
        if self.recovery is not None:
            return
        grid = self._true_grid(t)
        if grid is self.grid:
            # Nothing the plan's map lacks: it cannot be out of coverage unexpectedly, and
            # the search (4x an RSS report's cost with 50 peers) is not needed each tick;
            # its RSS report says whether it is linked to the base station or a peer.
            if any(m.rss_dbm >= self.signal.gamma_dbm for m in rss.measurements):
                self.last_connected = (t, float(pos[0]), float(pos[1]))
            self.out_ticks = 0
            return
        if self.in_coverage(t, pos, grid):
            self.last_connected = (t, float(pos[0]), float(pos[1]))
            self.out_ticks = 0
            return
        # Out of coverage where the plan's map says it is in: something the map lacks.
        self.out_ticks = self.out_ticks + 1 if self.in_coverage(t, pos, self.grid) else 0
        if self.cfg.recover == "back" and self.out_ticks >= self.cfg.coverage_ticks and self.seq not in self.recovered_seqs:
            self.begin_recovery(t, "out of coverage")

    def begin_recovery(self, t: float, why: str) -> float:
        """Drive back from where it is at ``t`` along its own path to its last connected
        point, at its speed; returns the drive's sim duration [s] (0: it is there, or
        ``recover="hold"``, or it never was connected: it holds)."""
        if self.cfg.recover != "back" or self.last_connected is None or self.recovery is not None:
            return 0.0
        t_c, xc, yc = self.last_connected
        r = self.rows
        here = self.position(t)
        past = r[(r[:, 0] > t_c) & (r[:, 0] < t)]
        pts = np.vstack([[here], past[::-1, 1:], [[xc, yc]]])
        keep = np.r_[True, np.hypot(*np.diff(pts, axis=0).T) > 1e-9]
        pts = pts[keep]
        if len(pts) < 2:
            return 0.0
        s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]
        back = np.column_stack([t + s / self.scenario.speed, pts])
        self.rows = np.vstack([r[r[:, 0] < t], back])
        self.last_t = min(self.last_t, t - 1e-9)  # its first row goes out with the next pose
        self.recovery = {"since": t, "end": float(back[-1, 0]), "to": (xc, yc), "why": why, "distance": float(s[-1])}
        self.drove_back = True
        self.out_ticks = 0
        self.recovered_seqs.add(self.seq)
        return float(back[-1, 0] - t)

    def hello(self) -> tuple[str, dict]:
        """The pose it sends on seeing the base station (again): ``rejoin`` set, no trail;
        state ``lost`` when it has no plan (a new process: no past to tell)."""
        t = max(self.last_t, 0.0)
        pos = self.position(t) if self.rows is not None else np.zeros(2)
        return ("pose", self._pose_msg(t, pos, "lost" if self.seq < 0 else "waiting", [], rejoin=True))

    def _pose_msg(self, t: float, pos: np.ndarray, state: str, trail, back_to: tuple[float, float] | None = None, rejoin: bool | None = None) -> dict:
        return PoseMsg(
            timestamp=Timestamp.of(t),
            frame_id="map",
            pose=Pose3D.planar(pos[0], pos[1]),
            mission=self.cfg.mission,
            robot=self.cfg.robot,
            tick=max(self.tick, 0),
            sim_time=t,
            state=state,
            trail=tuple([(float(a), float(b), float(c)) for a, b, c in trail]),
            recover=self.cfg.recover,
            back_to=back_to,
            rejoin=rejoin,
        ).to_dict()

    def _rss(self, t: float, pos: np.ndarray) -> RssMsg:
        names = ["base"] + sorted(self.peers, key=robot_index)
        q = np.vstack([self.base[None], self.peer_positions(names[1:], t)])
        vals = measure_rss(self.grid, self.world, np.broadcast_to(pos, q.shape), q, self.rng)
        return RssMsg(
            mission=self.cfg.mission,
            robot=self.cfg.robot,
            tick=self.tick,
            sim_time=t,
            position=(float(pos[0]), float(pos[1])),
            measurements=tuple([RssMeasurement(n, (float(a), float(b)), float(v)) for n, (a, b), v in zip(names, q, vals)]),
        )

    def _sense(self, t: float, pos: np.ndarray) -> list[tuple[str, dict]]:
        out = []
        for ev in self.scenario.events:
            if ev.time > t:
                continue
            key = _walls_key(ev.walls)
            if key in self.reported:
                continue
            if any(segment_distance(pos, w.start, w.end) <= self.cfg.sensing_range for w in ev.walls):
                self.reported.add(key)
                out.append(("obstacle", ObstacleMsg(mission=self.cfg.mission, robot=self.cfg.robot, sim_time=t, walls=tuple(ev.walls)).to_dict()))
        return out

