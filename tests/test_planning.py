"""Planner invariants on seeded random offices: wall-free paths, coverage of CA-FMM,
connected goal visits of DP-FMM / DPA-FMM, trajectories, determinism, infeasible
teams, replanning at obstacle events, the Hungarian allocation and the visit order."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from fleet.errors import InfeasibleDeployment
from fleet.fmm import path_length, segment_clear
from fleet.generate import random_office
from fleet.grid import free_components
from fleet.mission import field_cache, problem_of, run_mission
from fleet.planning import ALGORITHMS
from fleet.planning.clusters import EXACT_ORDER_LIMIT, best_order
from fleet.planning.common import Planner, eq4_cost
from fleet.report import dumps, result_to_dict
from fleet.scenario import build_grid, scenario_from_dict, scenario_to_dict
from fleet.signal import linked
from fleet.simulate import MAX_STEP, SENSING_RANGE, TICK, position_at, positions_at, segment_distance

# One worker for the whole module under pytest-xdist: its module/session fixture runs once.
pytestmark = pytest.mark.xdist_group("test_planning")

# (goals, seed): 8-15 goals, several seeds
SCENARIOS = [(10, 0), (12, 1), (8, 2), (15, 3), (9, 6), (13, 7), (11, 8)]
DEPLOY = ("dp-fmm", "dpa-fmm")


@pytest.fixture(scope="module")
def missions():
    """{(goals, seed): {algorithm: MissionResult}} for every algorithm."""
    out = {}
    for n, s in SCENARIOS:
        scn = random_office(n, s)
        out[(n, s)] = {alg: run_mission(scn, alg) for alg in ALGORITHMS}
    return out


def _epoch_grid(res, t):
    return [g for t0, g in res.epochs if t0 <= t][-1]


def _part_nodes(res, part):
    """Tree node positions of a part: [base, the part's goals, its relays]."""
    scn = res.scenario
    return np.vstack([np.asarray(scn.base_station, float)[None, :], scn.goal_array[part.goals], np.asarray(part.plan.relays).reshape(-1, 2)])


def _positions(res, t):
    return np.array([position_at(r, t)[0] for r in res.rows])


def _reaches_base(grid, params, base, pos, who):
    """Independent BFS over links (fleet.signal.linked) from the base station."""
    nodes = np.vstack([np.asarray(base, float)[None, :], pos])
    n = len(nodes)
    adj = np.zeros((n, n), bool)
    for a in range(n):
        adj[a] = linked(grid, params, np.broadcast_to(nodes[a], nodes.shape), nodes)
    np.fill_diagonal(adj, False)
    seen = {0}
    stack = [0]
    while stack:
        u = stack.pop()
        for v in np.flatnonzero(adj[u]):
            if int(v) not in seen:
                seen.add(int(v))
                stack.append(int(v))
    return (who + 1) in seen


# ------------------------------------------------------------------ walls


@pytest.mark.slow
@pytest.mark.parametrize("alg", ALGORITHMS)
def test_paths_never_cross_a_wall(missions, alg):
    n_legs = 0
    for key, by_alg in missions.items():
        res = by_alg[alg]
        for part in res.parts:
            grid = _epoch_grid(res, part.start)
            for ri, rp in enumerate(part.plan.robots):
                for leg in rp.legs:
                    path = np.asarray(leg.path)
                    assert grid.is_free(path).all(), (key, ri)
                    for a, b in zip(path[:-1], path[1:]):
                        assert segment_clear(grid, a, b), (key, alg, ri, a, b)
                    n_legs += 1
    assert n_legs >= sum(n for n, _ in SCENARIOS)


# ------------------------------------------------------------------ CA-FMM coverage


def _in_map_fraction(grid, F, path, step=0.02):
    """Fraction of a polyline's length inside the coverage of the speed map F (F > 1)."""
    inside = total = 0.0
    for a, b in zip(path[:-1], path[1:]):
        L = math.hypot(*(b - a))
        k = max(int(math.ceil(L / step)), 1)
        t = (np.arange(k) + 0.5) / k
        i, j = grid.cell_of(a + (b - a) * t[:, None])
        inside += float((F[i, j] > 1.0).sum()) * L / k
        total += L
    return inside / total if total else 1.0


def test_ca_fmm_uses_the_coverage_of_teammates_trajectories():
    """Alg. 1: each robot's CA-FMM leg is planned over the coverage of the robots
    planned before it, along their trajectories; it keeps at least as much of its path
    in that coverage as the FMM path from the same start (1 % of the path as
    discretisation noise)."""
    from fleet.planning import plan_ca_fmm

    checked = worse = 0
    for seed in range(2):
        scn = random_office(8, 40 + seed)
        prob = problem_of(scn)
        p = plan_ca_fmm(prob)
        pl = Planner(prob)
        counts = sorted(len(rp.legs[0].sources) for rp in p.robots)
        assert counts[0] == 1 and counts[-1] > 8, counts  # the first robot has the base only
        for rp in p.robots:
            leg = rp.legs[0]
            F = pl.coverage_speed([np.asarray(s) for s in leg.sources])
            fm = pl.fmm_path(rp.start, prob.goals[leg.goal])
            ca, fmc = _in_map_fraction(prob.grid, F, leg.path), _in_map_fraction(prob.grid, F, fm)
            worse += ca < fmc - 0.01
            checked += 1
    assert checked == 16 and worse == 0


def _time_under(grid, F, path, step=0.02):
    """Travel time of a polyline through the speed map F."""
    tot = 0.0
    for a, b in zip(path[:-1], path[1:]):
        L = math.hypot(*(b - a))
        k = max(int(math.ceil(L / step)), 1)
        t = (np.arange(k) + 0.5) / k
        i, j = grid.cell_of(a + (b - a) * t[:, None])
        tot += float((L / k / F[i, j]).sum())
    return tot


@pytest.fixture(scope="module")
def ca_vs_fmm():
    """Per (seed, goal): CA-FMM and FMM paths from the base station, their coverage
    fractions, lengths and travel times under the CA-FMM speed map."""
    rows = []
    for seed in range(4):
        scn = random_office(12, seed)
        prob = problem_of(scn)
        pl = Planner(prob)
        F = pl.coverage_speed([prob.base])
        for gi, goal in enumerate(prob.goals):
            ca = pl.ca_path(prob.base, goal, [prob.base])
            fm = pl.fmm_path(prob.base, goal)
            rows.append(
                dict(
                    seed=seed,
                    goal=gi,
                    ca_cov=_in_map_fraction(prob.grid, F, ca),
                    fmm_cov=_in_map_fraction(prob.grid, F, fm),
                    ca_len=path_length(ca),
                    fmm_len=path_length(fm),
                    ca_time=_time_under(prob.grid, F, ca),
                    fmm_time=_time_under(prob.grid, F, fm),
                    ends=(np.allclose(ca[0], prob.base) and np.allclose(ca[-1], goal)),
                )
            )
    return rows


def test_ca_fmm_keeps_at_least_fmm_coverage(ca_vs_fmm):
    assert all(r["ends"] for r in ca_vs_fmm)
    # Per goal, a CA path that runs almost on the FMM path may differ from it by a
    # fraction of a cell in or out of coverage: 1 % of the path is the noise allowed.
    worse = [(r["seed"], r["goal"], round(r["ca_cov"], 4), round(r["fmm_cov"], 4)) for r in ca_vs_fmm if r["ca_cov"] < r["fmm_cov"] - 0.01]
    assert not worse, f"CA-FMM path less in the coverage of its speed map than FMM (seed, goal, ca, fmm): {worse}"
    assert any(r["ca_cov"] > r["fmm_cov"] + 1e-9 for r in ca_vs_fmm)
    assert np.mean([r["ca_cov"] for r in ca_vs_fmm]) > np.mean([r["fmm_cov"] for r in ca_vs_fmm])


def test_ca_fmm_path_is_no_slower_than_fmm_path_under_its_own_speed_map(ca_vs_fmm):
    # CA-FMM minimises travel time through F_c (eq. 3), so the shortest path can be
    # no faster through F_c; and FMM minimises length, so the CA path is no shorter.
    # 1 % slack for the discretisation.
    slow = [(r["seed"], r["goal"], round(r["ca_time"], 3), round(r["fmm_time"], 3)) for r in ca_vs_fmm if r["ca_time"] > 1.01 * r["fmm_time"]]
    assert not slow, f"CA-FMM path slower through F_c than the FMM path (seed, goal, ca, fmm): {slow}"
    longer = [(r["seed"], r["goal"], round(r["ca_len"], 3), round(r["fmm_len"], 3)) for r in ca_vs_fmm if r["fmm_len"] > 1.01 * r["ca_len"]]
    assert not longer, f"FMM path longer than the CA-FMM path (seed, goal, ca, fmm): {longer}"


# ------------------------------------------------------------------ DP / DPA connectivity


@pytest.mark.slow
@pytest.mark.parametrize("alg", DEPLOY)
def test_goal_link_is_one_when_dp_condition_holds(missions, alg):
    for key, by_alg in missions.items():
        res = by_alg[alg]
        cond = res.parts[0].plan.diagnostics["dp_condition"]
        assert cond["holds"] is True, (key, cond)
        assert cond["N"] == len(res.scenario.robots)
        assert cond["ratio"] <= cond["N"]
        assert res.metrics.goal_link == 1.0, (key, alg, res.metrics.goal_link)


@pytest.mark.slow
@pytest.mark.parametrize("alg", DEPLOY)
def test_every_tree_link_holds_at_the_visit_instant(missions, alg):
    checked = 0
    for key, by_alg in missions.items():
        res = by_alg[alg]
        scn = res.scenario
        base = np.asarray(scn.base_station, float)
        part = res.parts[0]
        plan = part.plan
        nodes = _part_nodes(res, part)
        assert len(plan.tree_parent) == len(nodes) == len(plan.tree_depth)
        assert plan.tree_parent[0] == -1 and plan.tree_depth[0] == 0
        for v in res.visits:
            grid = _epoch_grid(res, v.time)
            pos = _positions(res, v.time)
            g_node = part.goals.index(v.goal) + 1
            goal_xy = nodes[g_node]
            # the visiting robot is at its goal
            assert np.hypot(*(pos[v.robot] - goal_xy)) < 1e-6, (key, v)
            # ... and reaches the base station through links at that instant
            assert _reaches_base(grid, scn.signal, base, pos, v.robot), (key, alg, v)
            # the tree edge the plan relies on holds, and its upper end is in place
            par = plan.tree_parent[g_node]
            assert par >= 0, (key, v, par)
            assert plan.tree_depth[g_node] == plan.tree_depth[par] + 1
            assert linked(grid, scn.signal, goal_xy, nodes[par])[0], (key, alg, v, par)
            if par != 0:
                d = np.hypot(*(pos - nodes[par]).T)
                assert d.min() <= 1e-6, (key, alg, v, par, d.min())
            checked += 1
    assert checked == sum(n for n, _ in SCENARIOS)


@pytest.mark.slow
def test_dpa_uses_no_more_robots_and_travels_less_on_average(missions):
    dp_tot, dpa_tot = [], []
    for key, by_alg in missions.items():
        dp, dpa = by_alg["dp-fmm"].metrics, by_alg["dpa-fmm"].metrics
        assert dpa.R <= dp.R, (key, dpa.R, dp.R)
        dp_tot.append(dp.d_tot)
        dpa_tot.append(dpa.d_tot)
    assert np.mean(dpa_tot) <= np.mean(dp_tot), (dpa_tot, dp_tot)
    # and DPA really saves robots somewhere
    assert any(by_alg["dpa-fmm"].metrics.R < by_alg["dp-fmm"].metrics.R for by_alg in missions.values())


@pytest.mark.slow
@pytest.mark.parametrize("alg", DEPLOY)
def test_every_goal_visited_once(missions, alg):
    for key, by_alg in missions.items():
        res = by_alg[alg]
        diag = res.parts[0].plan.diagnostics
        assert diag["unserved_goals"] == []
        assert res.unserved == []
        goals = [v.goal for v in res.visits]
        assert sorted(set(goals)) == list(range(len(res.scenario.goals))), key
        assert len(goals) == len(res.scenario.goals), (key, sorted(goals))
        # visits are in time order
        ts = [v.time for v in res.visits]
        assert ts == sorted(ts)


@pytest.mark.slow
@pytest.mark.parametrize("alg", ALGORITHMS)
def test_trajectories_are_dense_timed_and_start_at_the_start(missions, alg):
    for key, by_alg in missions.items():
        res = by_alg[alg]
        assert len(res.rows) == len(res.scenario.robots)
        for ri, rows in enumerate(res.rows):
            assert rows.ndim == 2 and rows.shape[1] == 3
            assert rows[0, 0] == 0.0
            np.testing.assert_allclose(rows[0, 1:], res.scenario.robots[ri], atol=1e-12)
            assert (np.diff(rows[:, 0]) >= 0).all(), (key, ri)
            step = np.hypot(*np.diff(rows[:, 1:], axis=0).T)
            assert (step <= MAX_STEP + 1e-9).all(), (key, ri, step.max())
            # speed never exceeds the scenario's speed
            dt = np.diff(rows[:, 0])
            moving = step > 1e-12
            assert (step[moving] <= res.scenario.speed * dt[moving] + 1e-9).all()
        # every visit happens where the visiting robot stands at that time
        for v in res.visits:
            p = position_at(res.rows[v.robot], v.time)[0]
            assert np.hypot(*(p - res.scenario.goals[v.goal])) < 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("alg", ("fmm", "ca-fmm"))
def test_baselines_send_one_robot_to_each_goal(missions, alg):
    for by_alg in missions.values():
        res = by_alg[alg]
        assert sorted(v.goal for v in res.visits) == list(range(len(res.scenario.goals)))
        assert len({v.robot for v in res.visits}) == len(res.scenario.goals)
        assert res.metrics.R == len(res.scenario.goals)


# ------------------------------------------------------------------ determinism


def test_same_scenario_same_json():
    scn = random_office(8, 11)
    for alg in ALGORITHMS:
        a = dumps(result_to_dict(run_mission(scn, alg)))
        b = dumps(result_to_dict(run_mission(random_office(8, 11), alg)))
        assert a == b, alg


@pytest.mark.slow
def test_shared_field_cache_changes_nothing(missions):
    # the CLI and the sweep share one field cache between the four planners; results
    # must not depend on it, nor on the order in which the planners fill it
    key = SCENARIOS[2]
    scn = missions[key]["fmm"].scenario
    cache = field_cache(scn)
    for alg in reversed(ALGORITHMS):
        with_cache = dumps(result_to_dict(run_mission(scn, alg, cache)))
        assert with_cache == dumps(result_to_dict(missions[key][alg])), alg


def test_field_cache_of_another_scenario_is_refused():
    """A cache made for another map would plan paths through this one's walls."""
    a, b = random_office(6, 1), random_office(6, 2)
    with pytest.raises(ValueError, match="field cache was made for another scenario's map"):
        run_mission(b, "fmm", field_cache(a))


# ------------------------------------------------------------------ fewer robots


def _with_robots(scn, robots, **extra):
    d = scenario_to_dict(scn)
    d["robots"] = [list(map(float, r)) for r in robots]
    d.update(extra)
    return scenario_from_dict(d)


def _robots_near_base(scn, k):
    grid = build_grid(scn.map)
    bx, by = scn.base_station
    out = []
    for dx in np.arange(0.0, 5.0, 0.5):
        for sx in (1, -1):
            p = (round(bx + sx * dx, 2), by)
            if grid.is_free(p) and p not in out:
                out.append(p)
            if len(out) == k:
                return out
    raise AssertionError("no room for the robots")


@pytest.fixture(scope="module")
def small_team():
    scn = random_office(8, 5)
    return _with_robots(scn, _robots_near_base(scn, 4))


@pytest.mark.parametrize("alg", ("fmm", "ca-fmm", "dp-fmm"))
def test_fewer_robots_than_goals_infeasible_for_one_robot_per_goal(small_team, alg):
    assert len(small_team.robots) == 4 and len(small_team.goals) == 8
    with pytest.raises(InfeasibleDeployment) as ei:
        run_mission(small_team, alg)
    msg = str(ei.value)
    assert "one robot per goal" in msg
    assert "4 robots" in msg and "8 goals" in msg


def test_fewer_robots_than_goals_dpa_plans(small_team):
    res = run_mission(small_team, "dpa-fmm")
    G = len(small_team.goals)
    visited = {v.goal for v in res.visits}
    assert visited | set(res.unserved) == set(range(G))
    assert not visited & set(res.unserved)
    assert set(res.parts[0].plan.diagnostics["unserved_goals"]) == set(res.unserved)
    assert len(visited) >= 1
    assert res.metrics.R <= 4
    # whatever is visited is visited connected
    assert res.metrics.goal_link == pytest.approx(len(visited) / G)


# ------------------------------------------------------------------ obstacle event


def _event_case():
    """A dp-fmm mission and an obstacle event: a 2 m wall across a robot's route,
    appearing while that robot is still on its way, enclosing nothing."""
    scn = random_office(10, 1)
    res = run_mission(scn, "dp-fmm")
    grid = build_grid(scn.map)
    # After the first visit, while goals remain (robots wait for their relays, so
    # the first visits come late in some offices).
    times = sorted(v.time for v in res.visits)
    t_e = max(0.25 * res.metrics.T, times[0] + 0.5)
    assert t_e < times[-1] - 10.0
    visits_after = [v for v in res.visits if v.time > t_e + 5.0]
    avoid = np.vstack([scn.goal_array, [scn.base_station], _positions(res, t_e)])
    for v in visits_after:
        rows = res.rows[v.robot]
        seg = rows[(rows[:, 0] > t_e + 2.0) & (rows[:, 0] < v.time - 2.0)]
        for k in range(1, len(seg) - 1, 2):
            c = seg[k, 1:]
            d = seg[k + 1, 1:] - seg[k - 1, 1:]
            if np.hypot(*d) < 1e-9 or np.hypot(*(avoid - c).T).min() < 2.5:
                continue
            n = np.array([-d[1], d[0]]) / np.hypot(*d)
            a, b = np.round(c - n, 2), np.round(c + n, 2)
            new = grid.with_walls(np.array([[a, b]]), np.array([1], np.uint8))
            labels = free_components(new)
            if labels.max() != 1:
                continue
            d_ev = scenario_to_dict(scn)
            d_ev["events"] = [{"time": float(t_e), "type": "obstacle", "walls": [[a.tolist(), b.tolist()]]}]
            return scn, scenario_from_dict(d_ev), t_e, res
    raise AssertionError("no place for the obstacle")


@pytest.fixture(scope="module")
def event_mission():
    """(scenario with the event, the replan time, the mission without, the mission with):
    the mission replans at the first tick at or after the event at which a robot is
    within sensing range of the wall, as the robot agents report it."""
    scn, scn_ev, t_e, res0 = _event_case()
    (w,) = scn_ev.events[0].walls
    P = positions_at(res0.rows, TICK * np.arange(0, int(res0.metrics.T / TICK) + 2))
    near = (segment_distance(P, w.start, w.end) <= SENSING_RANGE).any(axis=1)
    k = int(np.flatnonzero(near & (TICK * np.arange(len(near)) >= t_e - 1e-9))[0])
    t_s = TICK * k
    assert t_e <= t_s < t_e + 30.0
    return scn_ev, t_s, res0, run_mission(scn_ev, "dp-fmm")


def test_obstacle_event_replans_the_remaining_goals(event_mission):
    scn, t_e, res0, res = event_mission
    assert scn.events[0].time <= t_e
    assert len(res.parts) == 2
    assert [t for t, _ in res.epochs] == [0.0, t_e]
    done_before = {v.goal for v in res0.visits if v.time <= t_e}
    assert 0 < len(done_before) < len(scn.goals)
    assert res.parts[1].start == t_e
    assert sorted(res.parts[1].goals) == sorted(set(range(len(scn.goals))) - done_before)
    assert res.parts[1].walls_added == 1
    # visits before the event are kept, every goal is visited
    assert {v.goal for v in res.visits if v.time <= t_e} == done_before
    assert sorted(v.goal for v in res.visits) == list(range(len(scn.goals)))


def test_obstacle_event_paths_avoid_the_new_wall(event_mission):
    scn, t_e, res0, res = event_mission
    new_grid = res.epochs[1][1]
    old_grid = res.epochs[0][1]
    added = new_grid.walls & ~old_grid.walls
    assert added.sum() >= 4
    for rp in res.parts[1].plan.robots:
        for leg in rp.legs:
            for a, b in zip(leg.path[:-1], leg.path[1:]):
                assert segment_clear(new_grid, a, b)
    # the trajectories after the event never enter the new wall either
    for rows in res.rows:
        after = rows[rows[:, 0] >= t_e]
        i, j = new_grid.cell_of(after[:, 1:])
        assert not added[i, j].any()
    # the wall really was in the way of the original plan after t_e
    blocked = False
    for rows in res0.rows:
        after = rows[rows[:, 0] >= t_e]
        i, j = new_grid.cell_of(after[:, 1:])
        blocked |= bool(added[i, j].any())
        for a, b in zip(after[:-1, 1:], after[1:, 1:]):
            blocked |= not segment_clear(new_grid, a, b) and segment_clear(old_grid, a, b)
    assert blocked


def test_obstacle_event_dp_goal_link_stays_one(event_mission):
    scn, t_e, res0, res = event_mission
    assert res.metrics.goal_link == 1.0
    assert res.parts[1].plan.diagnostics["unserved_goals"] == []


# ------------------------------------------------------------------ Hungarian


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("alg", ("fmm", "ca-fmm"))
def test_baseline_allocation_is_the_eq4_optimum(seed, alg):
    scn = random_office(4, 20 + seed)
    grid = build_grid(scn.map)
    rng = np.random.default_rng(seed)
    free = np.argwhere(~grid.walls & (free_components(grid) == free_components(grid)[grid.cell_of(scn.base_station)]))
    robots = [tuple(np.round(grid.center_of(*free[k]), 2)) for k in rng.choice(len(free), 4, replace=False)]
    scn = _with_robots(scn, robots)
    res = run_mission(scn, alg)
    C = eq4_cost(grid, scn.robot_array, scn.goal_array)
    assign = {}
    for ri, rp in enumerate(res.parts[0].plan.robots):
        for leg in rp.legs:
            assign[ri] = leg.goal
    assert sorted(assign) == [0, 1, 2, 3] and sorted(assign.values()) == [0, 1, 2, 3]
    got = sum(C[r, g] for r, g in assign.items())
    best = min(sum(C[r, perm[r]] for r in range(4)) for perm in itertools.permutations(range(4)))
    assert got == pytest.approx(best, rel=1e-12, abs=1e-9)


# ------------------------------------------------------------------ visit order


def _brute_order_cost(C, start, way, end):
    best = math.inf
    for perm in itertools.permutations(way):
        c = C[start, perm[0]] + sum(C[a, b] for a, b in zip(perm[:-1], perm[1:]))
        if end is not None:
            c += C[perm[-1], end]
        best = min(best, c)
    return best


def _cost(C, start, seq, end):
    c = C[start, seq[0]] + sum(C[a, b] for a, b in zip(seq[:-1], seq[1:]))
    return c + (C[seq[-1], end] if end is not None else 0.0)


def _nearest_neighbour(C, start, way):
    rest, order, cur = list(way), [], start
    while rest:
        nxt = min(rest, key=lambda v: (C[cur, v], v))
        order.append(nxt)
        rest.remove(nxt)
        cur = nxt
    return order


@pytest.mark.parametrize("k", range(1, EXACT_ORDER_LIMIT + 1))
@pytest.mark.parametrize("with_end", [False, True])
def test_best_order_exact_up_to_the_limit(k, with_end):
    rng = np.random.default_rng(100 * k + with_end)
    for trial in range(3 if k >= 7 else 10):
        n = k + 2
        if trial % 2:
            C = rng.uniform(1.0, 50.0, (n, n))  # asymmetric
        else:
            pts = rng.uniform(0, 30, (n, 2))
            C = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        start = 0
        end = n - 1 if with_end else None
        way = list(range(1, k + 1))
        order = best_order(C, start, way, end)
        assert sorted(order) == way
        assert _cost(C, start, order, end) == pytest.approx(_brute_order_cost(C, start, way, end), rel=1e-12)


@pytest.mark.parametrize("k", [EXACT_ORDER_LIMIT + 1, EXACT_ORDER_LIMIT + 4, 20])
@pytest.mark.parametrize("with_end", [False, True])
def test_best_order_above_the_limit_no_worse_than_nearest_neighbour(k, with_end):
    rng = np.random.default_rng(k + 7 * with_end)
    better = 0
    for trial in range(6):
        n = k + 2
        pts = rng.uniform(0, 30, (n, 2))
        C = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        if trial % 2:
            C = C * rng.uniform(1.0, 3.0, C.shape)  # asymmetric, eq. 4-like factors
        end = n - 1 if with_end else None
        way = list(rng.permutation(np.arange(1, k + 1)).tolist())
        order = best_order(C, 0, way, end)
        assert sorted(order) == sorted(way)
        nn = _cost(C, 0, _nearest_neighbour(C, 0, way), end)
        got = _cost(C, 0, order, end)
        assert got <= nn + 1e-9
        better += got < nn - 1e-9
    assert better >= 1  # the local search does improve on nearest neighbour


# ------------------------------------------------------------------ DP-FMM: dual use (Sect. 1, 5.1)


def _base_links_a_goal(scn) -> bool:
    grid = build_grid(scn.map)
    return bool(linked(grid, scn.signal, np.asarray(scn.base_station, float), scn.goal_array).any())


@pytest.mark.slow
def test_dp_every_robot_visits_exactly_one_goal_first(missions):
    """With N robots for N goals, every robot visits exactly one goal, and that goal is
    its first task: relays come only after ("the priority of the robots is to reach the
    goals first")."""
    checked = 0
    for key, by_alg in missions.items():
        res = by_alg["dp-fmm"]
        if not _base_links_a_goal(res.scenario):
            continue  # the one documented exception: the first relay goes ahead
        plan = res.parts[0].plan
        assert len(plan.robots) == len(res.scenario.goals)
        for ri, rp in enumerate(plan.robots):
            kinds = [leg.kind for leg in rp.legs]
            assert kinds and kinds[0] == "visit", (key, ri, kinds)
            assert kinds.count("visit") == 1, (key, ri, kinds)
        checked += 1
    assert checked >= len(SCENARIOS) // 2, checked


@pytest.mark.slow
def test_dp_relays_only_by_robots_that_finished_their_goal(missions):
    relays = 0
    for key, by_alg in missions.items():
        plan = by_alg["dp-fmm"].parts[0].plan
        if not _base_links_a_goal(by_alg["dp-fmm"].scenario):
            continue
        for ri, rp in enumerate(plan.robots):
            t_goal = None
            t = 0.0
            for leg in rp.legs:
                depart = max(leg.depart, t)
                t = depart + leg.length / by_alg["dp-fmm"].scenario.speed
                if leg.kind == "visit":
                    t_goal = t
                else:
                    relays += 1
                    assert t_goal is not None and depart >= t_goal - 1e-9, (key, ri)
    assert relays >= 1


@pytest.mark.slow
def test_dpa_travels_no_more_than_dp(missions):
    """DPA-FMM clusters goals so that fewer robots travel: its d_tot is never above
    DP-FMM's, and it never uses more robots."""
    for key, by_alg in missions.items():
        dp, dpa = by_alg["dp-fmm"].metrics, by_alg["dpa-fmm"].metrics
        assert dpa.d_tot <= dp.d_tot + 1e-6, (key, dpa.d_tot, dp.d_tot)
        assert dpa.R <= dp.R, key


def test_office_layout_robots_start_apart_from_the_base_station():
    scn = random_office(12, 5)
    assert scn.robots_given and len(scn.robots) == 12
    d = np.hypot(*(scn.robot_array - np.asarray(scn.base_station)).T)
    assert d.min() > 5.0
    grid = build_grid(scn.map)
    assert grid.is_free(scn.robot_array).all()


def test_dp_serves_every_goal_when_the_base_station_links_none():
    """The one exception to "primary goal first": no goal is in reach of the base
    station, so one robot goes ahead as the first relay; its goal passes to a robot
    freed later, and every goal is still visited connected (office seed 150110 of the
    Table 3 sweep, where a goal was left unserved before)."""
    scn = random_office(15, 150110)
    assert not _base_links_a_goal(scn)
    res = run_mission(scn, "dp-fmm")
    plan = res.parts[0].plan
    assert plan.unserved == ()
    assert res.metrics.goal_link == 1.0
    firsts = [rp.legs[0].kind for rp in plan.robots if rp.legs]
    assert firsts.count("relay") == 1 and len(firsts) == 15


@pytest.mark.slow
@pytest.mark.parametrize("n, seed", [(15, 100), (20, 101), (30, 102)])
def test_dp_relays_between_depths_shorten_the_chains(n, seed, monkeypatch):
    """Fig. 2(d), g1': between depths, robots done with their goal move to relay
    positions that bring goals fewer hops from the base station. On seeded offices the
    hops of the goals (summed) and the deepest goal are no more than when relays come
    only for goals out of reach, and fewer in sum; every goal is still visited
    connected."""
    from fleet.mission import field_cache, problem_of
    from fleet.planning import links, plan

    scn = random_office(n, seed)
    cache = field_cache(scn)
    prob = problem_of(scn, cache.grid)
    with_hops = plan(prob, "dp-fmm", cache)
    monkeypatch.setattr(links, "HOP_SAVING_MIN", 10**9)  # relays only where a goal is newly linked
    without = plan(prob, "dp-fmm", cache)
    a, b = with_hops.diagnostics["goal_depth"], without.diagnostics["goal_depth"]
    assert min(a) >= 1 and min(b) >= 1
    assert sum(a) < sum(b), (sum(a), sum(b))
    assert max(a) <= max(b), (max(a), max(b))
    assert with_hops.diagnostics["hop_relays"] > without.diagnostics["hop_relays"] >= 0
    assert with_hops.unserved == ()
    assert run_mission(scn, "dp-fmm", cache).metrics.goal_link == 1.0


def test_ca_fmm_leg_to_a_target_next_to_a_standing_robot():
    """A robot standing 0.5-0.7 m from a leg's target: its disc misses the target point
    but covers the target cell's centre, which must stay free (the field's source).
    Office of the Table 3 sweep (goals 20, run 24), where DP-FMM failed on this."""
    from fleet.experiment import case_seed

    scn = random_office(20, case_seed(0, 20, 24))
    res = run_mission(scn, "dp-fmm")
    assert res.parts[0].plan.unserved == ()
    assert res.metrics.goal_link == 1.0


def test_positions_at_one_time_is_np_interp_bit_for_bit():
    """positions_at answers a single time before the first row or after the last
    without interpolating: the same bytes as np.interp, at, before, after and between
    the rows (with repeated times, as a wait gives), for many seeded trajectories."""
    rng = np.random.default_rng(7)
    rows = []
    for _ in range(40):
        k = int(rng.integers(1, 8))
        ts = np.sort(rng.uniform(0, 50, k))
        ts[rng.random(k) < 0.3] = ts[0]  # repeated times
        rows.append(np.column_stack([np.sort(ts), rng.uniform(-5, 60, (k, 2))]))
    probes = [-1.0, 0.0, 25.0, 60.0, np.nan] + [float(r[j, 0]) for r in rows[:10] for j in (0, -1)] + list(rng.uniform(-5, 55, 30))
    for t in probes:
        got = positions_at(rows, t)
        ref = np.array([[[np.interp(t, r[:, 0], r[:, 1]), np.interp(t, r[:, 0], r[:, 2])] for r in rows]])
        assert got.tobytes() == ref.tobytes(), t
    many = positions_at(rows, probes)  # several times at once: the same as one by one
    assert many.tobytes() == np.concatenate([positions_at(rows, t) for t in probes]).tobytes()
