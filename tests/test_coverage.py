"""Coverage sharing (robot_agent/coverage.py, issue 23 item 1): a robot that plans a leg
sends the coverage fields it adds; its peers take them instead of solving them, and plan
the same paths, bit for bit.

Invariants on seeded offices: a speed map made from peers' fields equals the one made
from the robot's own solves; under CA-FMM no field is solved by two robots of a team
(the in-process nodes on a loopback bus that carries every message through the codec),
and the team's paths are the offline planner's; a field that fits no map of the robot's
is refused with a reason that names it, and nothing is taken from it."""

from __future__ import annotations

import base64
import collections
import copy
import dataclasses
import zlib

import numpy as np
import pytest

import fleet.planning.common as common
from fleet.generate import random_office
from fleet.messages import decode, encode, key_for
from fleet.mission import problem_of
from fleet.planning import plan
from fleet.planning.common import Planner, swept_sources
from fleet.scenario import build_grid
from fleet.signal import rss_field
from fleet_robot_agent import coverage
from harness.imagemap import image_office
from harness.nodes import start_nodes


def _planner(scn):
    return Planner(problem_of(scn, build_grid(scn.map)))


def _head(robot="r1"):
    return {"mission": "m", "robot": robot, "seq": 0, "leg": 0, "priority": 0, "sim_time": 0.0}


def _wire(msg):
    """The message as a peer receives it: through encode and decode on its key."""
    return decode(key_for("m", "coverage", msg["robot"]), encode("fleet.Coverage", msg))


@pytest.mark.parametrize("seed", [1, 4, 7])
def test_fields_from_peers_wall_counts_are_the_robots_own_bit_for_bit(seed):
    scn = random_office(8, seed)
    rng = np.random.default_rng(seed)
    sender, receiver, alone = _planner(scn), _planner(scn), _planner(scn)
    assert sender.cache.coverage_id() == receiver.cache.coverage_id() == alone.cache.coverage_id()
    goals = np.asarray(scn.goals)
    path = np.vstack([scn.base_station, goals[rng.choice(len(goals), 3, replace=False)]])
    fields = coverage.share(sender, path, np.asarray(scn.base_station), swept=True, end=True)
    assert len(fields) >= 3 and len({k for k, _ in fields}) == len(fields)
    assert coverage.share(sender, path, np.asarray(scn.base_station), swept=True, end=True) == []  # shared once
    msg = coverage.message(sender, fields, _head())
    assert coverage.CoverageInbox().on_message(receiver, _wire(msg)) == len(fields)
    for k, _ in fields:
        assert k in receiver.cache.counts and k in receiver.cache.coverage  # (made as it comes)
        assert np.array_equal(receiver.coverage_field(k), alone.coverage_field(k))
        assert np.array_equal(receiver.coverage_field(k), rss_field(alone._coarse()[0], scn.signal, np.asarray(k)))
    # The speed maps of any set of sources among them (and others, solved) are equal, bit for bit.
    keys = [k for k, _ in fields]
    extra = sorted(swept_sources(alone, np.vstack([scn.base_station, goals[:2]])))
    for _ in range(4):
        pick = [keys[i] for i in rng.choice(len(keys), max(1, len(keys) // 2), replace=False)] + extra[:2]
        assert np.array_equal(receiver.coverage_speed(pick), alone.coverage_speed(pick))
    # Compact: a field's counts take a few hundred bytes, against 8 a cell as floats.
    per_field = len(encode("fleet.Coverage", msg)) / len(fields)
    assert per_field < 0.25 * 8 * np.prod(sender.coverage_shape()), per_field


def test_a_receiver_with_another_model_evaluates_the_counts_with_its_own():
    scn = random_office(6, 3)
    other = dataclasses.replace(scn, signal=dataclasses.replace(scn.signal, wall_db=scn.signal.wall_db + 4.0, n_los=2.0))
    sender, receiver = _planner(scn), _planner(other)
    assert sender.cache.coverage_id() == receiver.cache.coverage_id()  # the same walls: the same counts
    fields = coverage.share(sender, np.vstack([scn.base_station, scn.goals[0]]), np.asarray(scn.base_station), True, True)
    coverage.CoverageInbox().on_message(receiver, _wire(coverage.message(sender, fields, _head())))
    for k, _ in fields:
        assert np.array_equal(receiver.coverage_field(k), _planner(other).coverage_field(k))


def _solves(monkeypatch):
    """Counter of coverage solves (their wall counts, the costly part) by (id of the
    coarse grid, source)."""
    calls = collections.Counter()
    solve = common.field_wall_counts

    def counted(grid, src):
        calls[(id(grid), round(float(src[0]), 6), round(float(src[1]), 6))] += 1
        return solve(grid, src)

    monkeypatch.setattr(common, "field_wall_counts", counted)
    return calls


@pytest.mark.parametrize("n,seed", [(6, 3), (10, 2)])
def test_a_ca_fmm_team_solves_each_field_once_and_plans_the_offline_paths(monkeypatch, n, seed):
    scn = random_office(n, seed)
    calls = _solves(monkeypatch)
    offline = plan(problem_of(scn, build_grid(scn.map)), "ca-fmm")
    n_offline = sum(calls.values())
    calls.clear()
    base, agents, bus = start_nodes(scn, "ca-fmm", "cov")
    for _ in range(20):
        bus.pump()
    mine = {id(a.chain.planner.cache.coarse[0]): name for name, a in agents.items() if a.chain.planner.cache.coarse is not None}
    by_source = collections.Counter()
    for (g, x, y), k in calls.items():
        if g in mine:
            by_source[(x, y)] += k
    assert by_source and max(by_source.values()) == 1, by_source.most_common(3)  # each field once among the robots
    # What the robots solve is the base station's field and their trajectories' (the last
    # legs' too, which no later leg needs: so a few more than the offline planner solves).
    pl = _planner(scn)
    allowed = {tuple(float(v) for v in scn.base_station)}.union(*(swept_sources(pl, leg.path) for rp in offline.robots for leg in rp.legs))
    assert set(by_source) <= allowed and len(by_source) >= n_offline
    # Each robot's leg starts from its predecessor's strongest field (the fields sent
    # with it are not taken), so each field is evaluated (eq. 1) once in the team: by
    # the robot that solved it.
    firsts = [name for name, a in agents.items() if a.chain.round.plan.legs[0].priority == 0]
    assert len(firsts) == 1 and all(a.chain.inbox.strongest >= 1 for name, a in agents.items() if name not in firsts)
    assert sum(a.chain.inbox.taken for a in agents.values()) == 0  # (no field goes as counts under CA-FMM)
    made = collections.Counter(k for a in agents.values() for k in a.chain.planner.cache.coverage)
    assert made and max(made.values()) == 1 and set(made) == set(by_source), made.most_common(3)
    # The paths are the offline planner's, leg by leg.
    for r, rp in enumerate(offline.robots):
        got = agents[f"r{r}"].chain.round.legs
        assert len(got) == len(rp.legs)
        for k, leg in enumerate(rp.legs):
            assert np.array_equal(got[k], leg.path), (r, k)


def _good(scn):
    sender = _planner(scn)
    path = np.vstack([scn.base_station, scn.goals[0]])
    return sender, _wire(coverage.message(sender, coverage.share(sender, path, np.asarray(scn.base_station), True, True), _head()))


def _b64(raw: bytes) -> str:
    return base64.b64encode(raw).decode()


def _z(counts) -> str:
    return _b64(zlib.compress(np.asarray(counts, "<u2").tobytes()))


@pytest.mark.parametrize("edit,words", [
    (lambda m: m["fields"][0].update(concrete=m["fields"][0]["concrete"][:-8]), ["concrete", "zlib stream is cut short"]),
    (lambda m: m["fields"][0].update(glass=_z(np.zeros(m["shape"][0] * m["shape"][1] - 1))), ["glass", "counts, expected"]),
    (lambda m: m["fields"][0].update(glass=_z(np.zeros(m["shape"][0] * m["shape"][1] + 1))), ["glass", "counts, expected"]),
    (lambda m: m["fields"][0].update(concrete=_b64(zlib.compress(np.zeros(m["shape"][0] * m["shape"][1], "<u2").tobytes()) + b"x")), ["concrete", "1 bytes after the zlib stream"]),
    (lambda m: m["fields"][0].update(concrete="not base64!"), ["not base64"]),
    (lambda m: m["fields"][0].update(concrete=_z(np.full(m["shape"][0] * m["shape"][1], 9999))), ["walls crossed, the map has"]),
    (lambda m: m["fields"][-1].update(glass=_b64(zlib.compress(bytes(10_000_000)))), ["more than 3500 counts"]),  # a zlib bomb
    (lambda m: m.update(shape=[m["shape"][0] + 1, m["shape"][1]]), ["shape"]),
])
def test_bad_fields_are_refused_naming_them_and_nothing_is_taken(edit, words):
    scn = random_office(5, 2)
    _, msg = _good(scn)
    bad = copy.deepcopy(msg)
    edit(bad)
    receiver = _planner(scn)
    with pytest.raises(ValueError) as ei:
        coverage.CoverageInbox().on_message(receiver, bad)
    text = str(ei.value)
    assert "\n" not in text and all(w in text for w in words), text
    assert receiver.cache.counts == {} and receiver.cache.shared == set()  # all checked before any is taken


def test_fields_of_another_map_wait_for_its_plan_and_the_agent_counts_refusals():
    scn = random_office(5, 2)
    sender, msg = _good(scn)
    other = dict(msg, map="f" * 16)
    inbox = coverage.CoverageInbox()
    receiver = _planner(scn)
    assert inbox.on_message(receiver, other) == 0 and inbox.held == len(msg["fields"])  # held, not taken
    assert receiver.cache.counts == {}
    assert inbox.on_plan(receiver) == 0 and inbox.held == 0  # not this plan's map: dropped
    assert inbox.on_message(receiver, msg) == len(msg["fields"])
    assert inbox.on_message(receiver, msg) == 0  # a repeat takes nothing
    # The robot agent: its own message is ignored, a bad one counted and refused.
    from fleet_basestation.node import BaseStation
    from fleet_robot_agent.node import AgentConfig, RobotAgent

    agent = RobotAgent(AgentConfig("r0", "m", 0))
    agent.on_scenario(decode(key_for("m", "scenario"), encode("fleet.Scenario", BaseStation(scn, "ca-fmm", "m").scenario_msg())))
    assert agent.on_peer_coverage(dict(msg, robot="r0")) == 0
    assert agent.on_peer_coverage(msg) == len(msg["fields"])
    with pytest.raises(ValueError, match="not base64 of a zlib stream"):
        bad = copy.deepcopy(msg)
        bad["fields"][0]["concrete"] = "AAAA"
        agent.on_peer_coverage(dict(bad, robot="r2"))
    assert agent.dropped["coverage"] == 1


def test_a_message_stops_at_half_the_payload_limit():
    scn = random_office(5, 2)
    sender = _planner(scn)
    rng = np.random.default_rng(0)
    shape = sender.coverage_shape()
    noisy = [((float(i), 0.5), (rng.integers(0, 3, shape), rng.integers(0, 3, shape))) for i in range(1000)]  # (incompressible)
    msg = coverage.message(sender, noisy, _head())
    assert 0 < len(msg["fields"]) < 1000
    assert len(encode("fleet.Coverage", msg)) <= coverage.MAX_PAYLOAD_BYTES // 2 + 1000
    assert coverage.message(sender, [], _head()) is None
    too_many = np.full(shape, 70_000)
    assert coverage.message(sender, [((0.5, 0.5), (too_many, too_many))], _head()) is None  # (over uint16: solved where needed)


def test_an_image_map_shares_nothing():
    scn = random_office(5, 2)
    pl = _planner(scn)
    img = Planner(dataclasses.replace(pl.p, grid=pl.grid.with_material(pl.grid.material)))
    assert img.share_coverage([scn.base_station]) == [] and img.cache.shared == set()


def test_a_refitted_model_keeps_the_wall_counts_and_makes_the_same_fields_as_a_fresh_cache():
    """FieldCache.with_signal (a refit): the counts, plain fields and free regions are kept,
    and every field and path under the new model is what a fresh cache gives."""
    scn = random_office(6, 5)
    pl = _planner(scn)
    goals = np.asarray(scn.goals)
    src = sorted(swept_sources(pl, np.vstack([scn.base_station, goals[:3]])))
    pl.coverage_speed(src)
    pl.fmm_path(scn.robots[0], goals[0])
    pl.plain_field(goals[1])
    fitted = dataclasses.replace(scn.signal, wall_db=6.0, n_los=2.0, n_nlos=2.0, l0_db=44.0)
    kept = pl.cache.with_signal(fitted)
    assert kept.counts is pl.cache.counts and kept.plain is pl.cache.plain and kept.coverage == {} and kept.rss == {}
    assert pl.cache.with_signal(scn.signal) is pl.cache
    other = dataclasses.replace(scn, signal=fitted)
    refit, fresh = Planner(problem_of(other, pl.grid), kept), Planner(problem_of(other, pl.grid))
    assert refit.cache is kept
    assert np.array_equal(refit.coverage_speed(src), fresh.coverage_speed(src))
    for g in goals[:3]:
        assert np.array_equal(refit.ca_path(scn.robots[1], g, src), fresh.ca_path(scn.robots[1], g, src))


def _sweep_loop(path):
    """swept_sources' samples one segment at a time (the reference the array form keeps)."""
    seg = np.hypot(*np.diff(path, axis=0).T)
    pts = [path[:1]]
    for a, b, L in zip(path[:-1], path[1:], seg):
        k = max(int(np.ceil(L / (0.5 * common.SWEEP_SPACING))), 1)
        t = np.arange(1, k + 1) / k
        pts.append(a + (b - a) * t[:, None])
    return np.vstack(pts)


@pytest.mark.parametrize("seed", [0, 3, 11])
def test_sweep_samples_of_all_segments_at_once_are_the_loops_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    scn = random_office(10, seed)
    pl = _planner(scn)
    paths = [np.asarray(scn.base_station, dtype=float)[None, :]]  # one point: no segment
    for _ in range(30):
        n = int(rng.integers(2, 40))
        p = rng.uniform([0.0, 0.0], [40.0, 30.0], (n, 2)) * rng.choice([0.01, 0.3, 1.0])
        p[rng.random(n) < 0.2] = p[0]  # repeated points: zero-length segments
        paths.append(np.cumsum(p, axis=0) if rng.random() < 0.5 else p)
    paths += [np.asarray(leg.path) for rp in plan(problem_of(scn, build_grid(scn.map)), "ca-fmm").robots for leg in rp.legs]
    for path in paths:
        got, want = common._sweep_samples(path), _sweep_loop(path)
        assert got.shape == want.shape and got.tobytes() == want.tobytes()
    assert sum(len(swept_sources(pl, p)) for p in paths) > 50  # the sources themselves come from these samples


def _leg_msg(scn, sender, k=0):
    """A coverage message of a leg from the base station to goal ``k`` with its fields
    and its strongest field (this project's robots send the one or the other: another
    implementation may send both), as a peer receives it."""
    path = np.vstack([scn.base_station, scn.goals[k]])
    own = swept_sources(sender, path)
    fields = coverage.share(sender, path, np.asarray(scn.base_station), True, False)
    best = coverage.strongest(sender, [scn.base_station, *own])
    return _wire(coverage.message(sender, fields, _head(), best)), own


@pytest.mark.parametrize("seed", [2, 6])
def test_a_speed_map_from_a_peers_strongest_field_is_the_robots_own_bit_for_bit(monkeypatch, seed):
    scn = random_office(8, seed)
    rng = np.random.default_rng(seed)
    sender, receiver, alone = _planner(scn), _planner(scn), _planner(scn)
    msg, own = _leg_msg(scn, sender)
    assert msg["strongest"]["model"] == receiver.cache.model_id() and len(msg["fields"]) >= 2
    inbox = coverage.CoverageInbox()
    assert inbox.on_message(receiver, msg) == 0 and inbox.strongest == 1  # the fields are not taken...
    assert receiver.cache.counts == {} and {tuple(f["source"]) for f in msg["fields"]} <= receiver.cache.shared  # ...nor sent again
    calls = _solves(monkeypatch)
    extra = [tuple(p) for p in np.asarray(scn.goals)[rng.choice(len(scn.goals), 2, replace=False)]]
    for srcs in ([scn.base_station, *own], [scn.base_station, *own, *extra]):  # the sender's sources, and more
        got, want = receiver.coverage_speed(srcs), alone.coverage_speed(srcs)
        assert got.tobytes() == want.tobytes()
    solved = {(x, y) for (g, x, y) in calls if g == id(receiver._coarse()[0])}
    assert solved == {common.point_key(p) for p in extra} - set(common.point_key(p) for p in [scn.base_station, *own])
    # A map whose sources are not all among a leg's is not used: the leg makes its own.
    fewer = [scn.base_station, *sorted(own)[:-1]]
    assert receiver.coverage_speed(fewer).tobytes() == alone.coverage_speed(fewer).tobytes()


def test_a_strongest_field_of_another_model_is_not_used_and_its_fields_are_taken():
    scn = random_office(6, 3)
    sender = _planner(scn)
    msg, own = _leg_msg(scn, sender)
    other = dataclasses.replace(scn, signal=dataclasses.replace(scn.signal, wall_db=7.0))
    receiver = Planner(problem_of(other, build_grid(other.map)))
    assert receiver.cache.model_id() != sender.cache.model_id() and receiver.cache.coverage_id() == sender.cache.coverage_id()
    inbox = coverage.CoverageInbox()
    assert inbox.on_message(receiver, msg) == len(msg["fields"]) and inbox.strongest == 0
    srcs = [scn.base_station, *own]
    assert receiver.coverage_speed(srcs).tobytes() == Planner(problem_of(other, build_grid(other.map))).coverage_speed(srcs).tobytes()


@pytest.mark.parametrize("edit,words", [
    (lambda b, n: b.update(rss=b["rss"][:-8]), ["strongest", "zlib stream is cut short"]),
    (lambda b, n: b.update(rss=_b64(zlib.compress(np.zeros(n - 1, "<f8").tobytes()))), ["strongest", "values, expected"]),
    (lambda b, n: b.update(rss=_b64(zlib.compress(np.full(n, np.nan, "<f8").tobytes()))), ["strongest", f"{0} values are not finite"]),
    (lambda b, n: b.update(rss=_b64(zlib.compress(bytes(100_000_000)))), ["strongest", "more than"]),  # a zlib bomb
    (lambda b, n: b.update(sources=b["sources"] + b["sources"][:1]), ["a source is given twice"]),
])
def test_a_bad_strongest_field_is_refused_naming_it_and_nothing_is_taken(edit, words):
    scn = random_office(5, 2)
    msg, _ = _leg_msg(scn, _planner(scn))
    bad = copy.deepcopy(msg)
    ny, nx = msg["shape"]
    edit(bad["strongest"], ny * nx)
    words = [w.replace("0 values", f"{ny * nx} values") for w in words]
    receiver = _planner(scn)
    with pytest.raises(ValueError) as ei:
        coverage.CoverageInbox().on_message(receiver, bad)
    text = str(ei.value)
    assert "\n" not in text and all(w in text for w in words), text
    assert receiver.cache.counts == {} and receiver.cache.shared == set() and receiver.maxima.offered == []


@pytest.mark.slow
def test_an_image_map_ca_fmm_team_solves_each_field_once_from_the_strongest_fields(tmp_path, monkeypatch):
    """On an image map no field goes as counts; with the strongest field each robot
    solves only its own trajectory's fields (before, each solved all its predecessors'),
    and the paths are the offline planner's."""
    scn = image_office(tmp_path, 8, 3)
    assert build_grid(scn.map).vector is None
    offline = plan(problem_of(scn, build_grid(scn.map)), "ca-fmm")
    solves = collections.Counter()
    field = common.rss_field

    def counted(grid, params, tx):
        solves[(id(grid), round(float(tx[0]), 6), round(float(tx[1]), 6))] += 1
        return field(grid, params, tx)

    monkeypatch.setattr(common, "rss_field", counted)
    base, agents, bus = start_nodes(scn, "ca-fmm", "img")
    for _ in range(20):
        bus.pump()
    mine = {id(a.chain.planner.cache.coarse[0]) for a in agents.values() if a.chain.planner.cache.coarse is not None}
    by_source = collections.Counter()
    for (g, x, y), k in solves.items():
        if g in mine:
            by_source[(x, y)] += k
    assert by_source and max(by_source.values()) == 1, by_source.most_common(3)
    assert sum(a.chain.inbox.strongest for a in agents.values()) >= len(agents) - 1
    for r, rp in enumerate(offline.robots):
        got = agents[f"r{r}"].chain.round.legs
        assert len(got) == len(rp.legs) and all(np.array_equal(got[k], leg.path) for k, leg in enumerate(rp.legs)), r
