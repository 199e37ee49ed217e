"""The mission-state reducer (fleet.state.MissionState): fed one message at a time, it
gives the account the offline mission, the base station and the log reader share.

- seeded random message streams (each robot's rows cut into trails of random length,
  robots interleaved, stale rows resent, walls reported again) give exactly the
  trajectories, visits, map epochs and metrics of the offline ``run_mission``;
- rows older than the last one kept are skipped, rows of the same time kept; walls
  already known make no epoch; the same input gives the same state;
- a mission of the real nodes in this process (harness.nodes), recorded as the base
  station records one, reads back (tools.logdata) as the base station's own state:
  rows, visits, epochs and metrics, with the goal_reached events' visit_time and
  without it (a log from before the field), and with a robot cut off and back.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_runtime import FAULT_LAYOUT, FAULT_SCN
from test_tools_logs import _obstacle_near_path

from fleet.generate import random_office
from fleet.messages import decode, encode, key_for, parse_key, schema_for_key
from fleet.metrics import mission_metrics
from fleet.mission import run_mission
from fleet.recording import Recorder, read_log
from fleet.scenario import Wall, scenario_from_dict, scenario_to_dict
from fleet.state import MissionState
from fleet_tools.logdata import mission_log, recompute_metrics
from harness.nodes import LoopbackBus, run_nodes, start_nodes


@pytest.fixture(scope="module")
def obstacle_office():
    """A 4-goal office with an obstacle event (a glass wall beside a robot's path at 10 s)."""
    scn = random_office(4, 1)
    dpa = run_mission(scn, "dpa-fmm")
    sd = scenario_to_dict(scn)
    sd["events"] = [{"time": 10.0, "type": "obstacle", "walls": [_obstacle_near_path(scn, dpa.rows, 10.0)]}]
    return scenario_from_dict(sd)


def _stream(off, rng) -> list[tuple]:
    """Messages telling ``off`` (a MissionResult) in random order: ("pose", robot, trail),
    ("visit", goal, robot, t), ("walls", t, walls). Each robot's rows in order, cut into
    trails of 1 to 7 rows, now and then a stale row (older than the last one sent) in
    front; walls at their epoch's time and again later (known: no new epoch)."""
    per_robot = []
    for i, r in enumerate(off.rows):
        msgs, k = [], 0
        while k < len(r):
            n = int(rng.integers(1, 8))
            trail = r[k : k + n].tolist()
            if k > 0 and rng.random() < 0.3:
                old = r[: k][r[: k, 0] < r[k - 1, 0] - 1e-6]
                if len(old):
                    trail = [old[int(rng.integers(len(old)))].tolist()] + trail
            msgs.append(("pose", i, trail))
            k += n
        per_robot.append(msgs)
    out = []
    while any(per_robot):
        i = int(rng.choice([j for j, m in enumerate(per_robot) if m]))
        out.append(per_robot[i].pop(0))
    for v in off.visits:
        out.insert(int(rng.integers(len(out) + 1)), ("visit", v.goal, v.robot, v.time))
    for (t, _), ev in zip(off.epochs[1:], off.scenario.events):
        walls = list(ev.walls)
        k = int(rng.integers(len(out) + 1))
        out[k:k] = [("walls", t, walls), ("walls", t + 5.0, walls)]  # the same walls again: no new epoch
    return out


def _feed(state: MissionState, msgs) -> MissionState:
    for m in msgs:
        if m[0] == "pose":
            state.pose(m[1], m[2])
        elif m[0] == "visit":
            state.visit(m[1], m[2], m[3])
        else:
            state.walls(m[1], m[2])
    return state


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("algorithm", ["dp-fmm", "dpa-fmm"])
def test_random_streams_give_the_offline_missions_account(obstacle_office, algorithm, seed):
    scn = obstacle_office
    off = run_mission(scn, algorithm)
    assert len(off.epochs) == 2, "the obstacle event should change the plan"
    state = _feed(MissionState(scn), _stream(off, np.random.default_rng(seed)))
    trails = state.trails()
    assert len(trails) == len(off.rows)
    for got, want in zip(trails, off.rows):
        assert np.array_equal(got, want)
    assert state.visits() == off.visits
    epochs = state.map_epochs()
    assert [t for t, _ in epochs] == [t for t, _ in off.epochs]
    for (_, a), (_, b) in zip(epochs, off.epochs):
        assert np.array_equal(a.walls, b.walls) and np.array_equal(a.material, b.material)
    assert state.extra_walls == list(scn.events[0].walls)
    m = mission_metrics(trails, state.visits(), len(scn.goals), np.asarray(scn.base_station, float), scn.world_signal, epochs)
    assert m == off.metrics
    # Same input, same output.
    again = _feed(MissionState(scn), _stream(off, np.random.default_rng(seed)))
    assert again == state


def test_rows_older_than_the_last_are_skipped_rows_of_its_time_kept():
    scn = random_office(2, 0)
    s = MissionState(scn)
    assert s.trail(0).tolist() == [[0.0, *map(float, scn.robots[0])]]  # no rows: its start
    assert s.pose(0, [[0.0, 1.0, 1.0], [1.0, 2.0, 1.0]]) == (0, 2)
    assert s.pose(0, [[0.5, 9.0, 9.0], [1.0 - 1e-13, 3.0, 1.0], [2.0, 4.0, 1.0]]) == (2, 4)  # 0.5 skipped; within 1e-12 kept
    assert s.pose(0, [[1.5, 5.0, 5.0]]) == (4, 4)
    assert s.trail(0).tolist() == [[0.0, 1.0, 1.0], [1.0, 2.0, 1.0], [1.0 - 1e-13, 3.0, 1.0], [2.0, 4.0, 1.0]]
    assert s.trails()[1].shape == (1, 3)


def test_known_walls_make_no_epoch_and_grids_are_built_once():
    scn = random_office(2, 0)
    s = MissionState(scn)
    a, b = Wall((1.0, 1.0), (2.0, 1.0), "glass"), Wall((3.0, 1.0), (4.0, 1.0))
    assert s.walls(5.0, [a, a]) == [a]
    assert s.walls(6.0, [a]) == [] and s.walls(7.0, []) == []
    assert s.walls(8.0, [a, b]) == [b]
    assert s.wall_epochs == [(5.0, (a,)), (8.0, (a, b))]
    g = s.grid()
    assert s.grid() is g and s.map_epochs()[-1][1] is g and s.grid(2) is g
    assert [t for t, _ in s.map_epochs()] == [0.0, 5.0, 8.0]
    with pytest.raises(IndexError):
        s.grid(3)


def test_lost_rejoined_cut_off():
    s = MissionState(random_office(2, 0))
    assert s.lost(1, 2.0) and not s.lost(1, 3.0)
    assert s.lost_at == {1: 2.0}
    assert s.rejoined(1, 5.0) == 2.0 and s.rejoined(1, 6.0) is None
    assert s.lost_at == {} and s.rejoins == [(1, 2.0, 5.0)]
    s.cut_off([3, 1])
    s.cut_off([3])
    assert s.goals_cut_off == {1, 3}


# ------------------------------------------------------------------ a recorded mission


class _RecordingBus(LoopbackBus):
    """Records the mission as the base station does (basestation.run): what the base
    station publishes when it publishes it, each robot message just before the base
    station takes it. ``legacy``: goal_reached events without visit_time (older logs)."""

    legacy = False

    def __init__(self, *a):
        super().__init__(*a)
        self.records: list[tuple[str, bytes]] = []

    def from_base(self, items) -> None:
        items = list(items)
        for kind, robot, obj in items:
            if kind == "event" and self.legacy:
                obj = {k: v for k, v in obj.items() if k != "visit_time"}
            key = key_for(self.mission, kind, robot)
            self.records.append((key, encode(schema_for_key(key), obj)))
        super().from_base(items)

    def taken(self, key: str, data: bytes) -> None:
        if parse_key(key)[1] in ("pose", "path", "obstacle", "rss"):
            self.records.append((key, data))


class _LegacyBus(_RecordingBus):
    legacy = True


@pytest.mark.parametrize("legacy", [False, True], ids=["visit_time", "legacy"])
@pytest.mark.parametrize("obstacle", [False, True], ids=["plain", "obstacle"])
def test_a_recorded_mission_reads_back_as_the_base_stations_state(tmp_path, obstacle_office, obstacle, legacy):
    scn = obstacle_office if obstacle else random_office(4, 1)
    algorithm = "dpa-fmm" if obstacle else "dp-fmm"
    base, bus = run_nodes(scn, algorithm, "rec", bus_cls=_LegacyBus if legacy else _RecordingBus)
    reached = [decode(k, d) for k, d in bus.records if parse_key(k)[1] == "event" and json.loads(d)["type"] == "goal_reached"]
    assert reached and all(("visit_time" in e) != legacy for e in reached)
    path = tmp_path / "rec.mcap"
    with Recorder(path) as rec:
        rec.write_obj(key_for("rec", "scenario"), base.scenario_msg(), 1)
        for k, (key, data) in enumerate(bus.records):
            rec.write(key, schema_for_key(key), data, 2 + k)
        if not legacy:  # no invalid message: the reader's fast path (trails parsed alone)
            rec.add_metadata("fleet.result", {"invalid_messages": "0"})
    ml = mission_log(read_log(path), rss=False)
    assert ml.invalid == 0 and len(ml.rows) == base.n
    for got, want in zip(ml.rows, base.trajectories()):
        assert np.array_equal(got, want)
    assert ml.visits == base.state.visits() and len(ml.visits) == len(scn.goals)
    assert ml.wall_epochs == base.state.wall_epochs and len(ml.wall_epochs) == int(obstacle)
    assert recompute_metrics(ml) == base.metrics()
    off = run_mission(scn, algorithm)
    assert recompute_metrics(ml).as_dict() == off.metrics.as_dict()
    for got, want in zip(ml.rows, off.rows):
        assert got.shape == want.shape and np.allclose(got, want, rtol=0, atol=1e-9)


def test_a_recorded_rejoin_reads_back_the_poses_after_it(tmp_path):
    """r1 cut off at 10 s and back at 20 s (as tests/test_runtime's rejoin): the log's r1
    is the base station's, poses after the rejoin included, and so are the metrics."""
    scn = random_office(*FAULT_SCN, layout=FAULT_LAYOUT)
    mission = "rj"
    base, agents, bus = start_nodes(scn, "dpa-fmm", mission, bus_cls=_RecordingBus)
    for _ in range(10_000):
        if base.done:
            break
        t = base.tick * base.dt
        if t == 10.0:
            bus.cut.add("r1")
            bus.from_base(base.on_gone(1))
        if t == 20.0:
            bus.cut.discard("r1")
            for a in agents.values():
                a.on_peer_alive("r1")
            bus.from_base(base.on_alive(1))
            bus.from_robot("r1", [agents["r1"].hello()])
        bus.from_base(base.next())
        bus.pump()
    assert base.done and base.rejoined == [(1, 10.0, 20.0)]
    path = tmp_path / "rj.mcap"
    with Recorder(path) as rec:
        rec.write_obj(key_for(mission, "scenario"), base.scenario_msg(), 1)
        for k, (key, data) in enumerate(bus.records):
            rec.write(key, schema_for_key(key), data, 2 + k)
    ml = mission_log(read_log(path), rss=False)
    assert ml.rejoined == [(1, 10.0, 20.0)] and ml.lost == {1: 10.0}
    assert ml.rows[1][-1, 0] > 20.0  # its poses after the rejoin count
    for got, want in zip(ml.rows, base.trajectories()):
        assert np.array_equal(got, want)
    assert ml.visits == base.state.visits()
    assert recompute_metrics(ml) == base.metrics()
