"""CHAIN-VRP (fleet.planning.chains) on seeded random offices, full and small teams:
every goal visited while its chain to the base station stands, relays in place first,
no more robots than given, wall-free paths; determinism (same seed, same bytes; the
solver's time limit changes nothing); the routing against brute force on tiny
instances; the lower bound below every plan."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fleet.errors import InfeasibleDeployment
from fleet.fmm import segment_clear
from fleet.generate import random_office
from fleet.mission import field_cache, problem_of, run_mission
from fleet.planning import chains, plan
from fleet.planning.bounds import lower_bound
from fleet.planning.common import Planner
from fleet.report import dumps, result_to_dict
from fleet.signal import linked
from fleet.simulate import position_at

# (goals, seed, robots): full teams and few robots
CASES = [(8, 0, None), (10, 1, 4), (9, 2, 3), (9, 6, None), (7, 11, 2)]

# One worker for the whole module under pytest-xdist: the chain-vrp plans of CASES (a
# fixture) are computed once, not once per worker.
pytestmark = pytest.mark.xdist_group("test_chains")


def _scn(g, s, k):
    return random_office(g, s, n_robots=k)


@pytest.fixture(scope="module")
def results():
    out = {}
    for g, s, k in CASES:
        scn = _scn(g, s, k)
        out[(g, s, k)] = (scn, run_mission(scn, "chain-vrp"))
    return out


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"g{c[0]}-s{c[1]}-k{c[2]}")
def test_every_goal_visited_while_its_chain_holds(results, case):
    scn, res = results[case]
    p = res.parts[0].plan
    # A goal is left out only when its chain needs more robots than the team has.
    assert set(p.unserved) == set(res.unserved)
    assert all(p.tree_depth[g + 1] > len(scn.robots) or p.tree_depth[g + 1] < 0 for g in p.unserved)
    G = len(scn.goals)
    assert len(res.visits) == G - len(p.unserved)
    assert res.metrics.goal_link == pytest.approx((G - len(p.unserved)) / G)  # every visit connected
    nodes = [np.asarray(scn.base_station, float)] + [scn.goal_array[g] for g in range(len(scn.goals))] + list(p.relays)
    # The relay nodes of the tree, as the plan numbers them (base 0, goals 1..G, relays after).
    relay_nodes = [v for v in range(G + 1, len(p.tree_parent)) if p.tree_depth[v] >= 0]
    node_xy = {0: np.asarray(scn.base_station, float), **{g + 1: scn.goal_array[g] for g in range(G)}}
    for v, xy in zip(relay_nodes, p.relays):
        node_xy[v] = np.asarray(xy)
    assert len(nodes) >= len(node_xy)
    for vis in res.visits:
        v = vis.goal + 1
        at = np.array([position_at(r, vis.time)[0] for r in res.rows])
        assert np.allclose(at[vis.robot], scn.goal_array[vis.goal], atol=1e-6)
        # Every ancestor in the tree is occupied at the visit instant (it arrived before) ...
        chain = []
        u = p.tree_parent[v]
        while u > 0:
            chain.append(u)
            u = p.tree_parent[u]
        for u in chain:
            d = np.hypot(*(at - node_xy[u]).T)
            assert d.min() < 1e-6, f"goal {vis.goal}: its chain node {u} is empty at t = {vis.time}"
        # ... and the links of the chain hold: goal - parent - ... - base station.
        hops = [v, *chain, 0]
        for a, b in zip(hops[:-1], hops[1:]):
            assert linked(scn_grid(res), scn.signal, node_xy[a][None, :], node_xy[b][None, :])[0]


def scn_grid(res):
    return res.epochs[0][1]


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"g{c[0]}-s{c[1]}-k{c[2]}")
def test_no_more_robots_than_given_and_walls_never_crossed(results, case):
    scn, res = results[case]
    p = res.parts[0].plan
    assert len(p.robots) == len(scn.robots)
    assert res.metrics.R <= len(scn.robots)
    grid = scn_grid(res)
    for rp in p.robots:
        for leg in rp.legs:
            assert all(segment_clear(grid, a, b) for a, b in zip(leg.path[:-1], leg.path[1:]))
            assert leg.planner in ("fmm", "ca-fmm")


@pytest.mark.parametrize("case", CASES[:3], ids=lambda c: f"g{c[0]}-s{c[1]}-k{c[2]}")
def test_relays_stand_before_their_goals_are_visited(results, case):
    scn, res = results[case]
    p = res.parts[0].plan
    G = len(scn.goals)
    arrive = {}
    for rp in p.robots:
        t = 0.0
        for leg in rp.legs:
            t = max(t, leg.depart) + leg.length / scn.speed
            if leg.kind == "visit":
                arrive[leg.goal + 1] = t
            else:
                arrive[("relay", tuple(np.round(leg.path[-1], 6)))] = t
    relay_ids = {tuple(np.round(xy, 6)): v for v, xy in zip([v for v in range(G + 1, len(p.tree_parent)) if p.tree_depth[v] >= 0], p.relays)}
    for vis in res.visits:
        u = p.tree_parent[vis.goal + 1]
        while u > 0:
            if u > G:
                key = next(("relay", xy) for xy, w in relay_ids.items() if w == u)
                assert arrive[key] <= vis.time + 1e-6
            else:
                assert arrive[u] <= vis.time + 1e-6
            u = p.tree_parent[u]


def test_same_seed_same_bytes_and_time_limit_changes_nothing(results):
    """A second run of case (10, 1, 4) gives the fixture's bytes; so does a solver budget
    with a tenth of the time limit."""
    scn, first = results[(10, 1, 4)]
    a = dumps(result_to_dict(first, 0))
    b = dumps(result_to_dict(run_mission(scn, "chain-vrp"), 0))
    assert a == b
    prob = problem_of(scn)
    p1 = chains.plan_chain_vrp(prob, None, chains.SolverBudget(solutions=30, time_limit=600.0))
    p2 = chains.plan_chain_vrp(prob, None, chains.SolverBudget(solutions=30, time_limit=60.0))
    legs = lambda p: [(r, l.goal, l.kind, round(l.depart, 9), l.path.tobytes()) for r, rp in enumerate(p.robots) for l in rp.legs]  # noqa: E731
    assert legs(p1) == legs(p2)


def test_paper_planners_refuse_few_robots_chain_vrp_plans():
    scn = _scn(8, 3, 3)
    assert len(scn.robots) == 3 and len(scn.goals) == 8
    full = random_office(8, 3)
    assert np.array_equal(full.goal_array, scn.goal_array)  # the same goals as the full team's
    for alg in ("fmm", "ca-fmm", "dp-fmm"):
        with pytest.raises(InfeasibleDeployment, match="needs one robot per goal"):
            run_mission(scn, alg)
    res = run_mission(scn, "chain-vrp")
    assert res.metrics.goal_link == 1.0 and not res.unserved


def _objective(routes, D, starts_d, cap, speed=1.0):
    """The solver's objective in metres (see chains._route), all robots free at t = 0."""
    tot, lengths = 0.0, []
    for k, seq in enumerate(routes):
        L = starts_d[k]
        pos = None
        for c in seq:
            L += D[k, c] if pos is None else D[pos, c]
            pos = c
        tot += L - starts_d[k]
        lengths.append(L)
    span = max(L - s for L, s in zip(lengths, starts_d)) / speed
    over = sum(max(0.0, L - max(cap, s)) for L, s in zip(lengths, starts_d))
    return tot + chains.SPAN_WEIGHT * span + chains.CAP_PENALTY * over


@pytest.mark.parametrize("g,s,k", [(4, 21, 2), (5, 22, 2), (6, 23, 3), (5, 24, 3)])
def test_routing_matches_brute_force_on_tiny_instances(g, s, k):
    scn = random_office(g, s, n_robots=k)
    prob = problem_of(scn)
    cache = field_cache(scn)
    pl = Planner(prob, cache)
    tree, unserved = chains.relay_tree(prob, pl)
    sched = chains._Schedule(prob, pl, tree)
    clients = list(range(1, g + 1))
    cap = 40.0
    routes = chains._route(sched, list(range(k)), clients, dict.fromkeys(clients, 0.0), cap, chains.SolverBudget())
    assert sorted(v for r in routes for v in r) == clients
    # Brute force over every assignment of the goals to the robots and every order.
    M = sched.geo(clients, [*sched.pos, *(tree.nodes[v] for v in clients)])  # rows: robots, then goals
    Dk = M[:k]  # robot -> goal
    Dg = M[k:]  # goal -> goal
    Dfull = np.zeros((k + g, g))
    Dfull[:k] = Dk
    Dfull[k:] = Dg

    def cost(rs):
        # rows of Dfull: robot k or goal index (offset k)
        tot = 0.0
        lengths = []
        for r, seq in enumerate(rs):
            L, at = 0.0, r
            for c in seq:
                L += Dfull[at, c]
                at = k + c
            tot += L
            lengths.append(L)
        return tot + chains.SPAN_WEIGHT * max(lengths) + chains.CAP_PENALTY * sum(max(0.0, L - cap) for L in lengths)

    best = np.inf
    for assign in itertools.product(range(k), repeat=g):
        groups = [[c for c in range(g) if assign[c] == r] for r in range(k)]
        for orders in itertools.product(*(itertools.permutations(gr) for gr in groups)):
            best = min(best, cost(orders))
    got = cost([[clients.index(v) for v in r] for r in routes])
    # Integer decimetres in the solver: the same optimum up to rounding.
    assert got <= best + 0.1 * (g + 2), (got, best)
    # The lower bound is below the best routing without connectivity's total length.
    b = lower_bound(prob, cache)
    best_len = np.inf
    for assign in itertools.product(range(k), repeat=g):
        groups = [[c for c in range(g) if assign[c] == r] for r in range(k)]
        L = 0.0
        for r, gr in enumerate(groups):
            L += min((sum(Dfull[a, c] for a, c in zip([r, *(k + x for x in o[:-1])], o)) for o in itertools.permutations(gr)), default=0.0)
        best_len = min(best_len, L)
    assert b.d_tot <= best_len + 1e-6


@pytest.mark.parametrize("case", CASES[:4], ids=lambda c: f"g{c[0]}-s{c[1]}-k{c[2]}")
def test_lower_bound_below_every_plan(results, case):
    scn, res = results[case]
    b = lower_bound(problem_of(scn))
    m = res.metrics
    assert 0 < b.d_tot <= m.d_tot and 0 < b.d_max <= m.d_max and 0 < b.T <= m.T


def test_plan_dispatch_and_a_single_robot():
    scn = _scn(6, 11, 2)
    p = plan(problem_of(scn), "chain-vrp")
    assert p.algorithm == "chain-vrp" and p.diagnostics["solver"]["name"] == "ortools-routing"
    # One robot: only the goals the base station links directly; the rest named unserved.
    one = _scn(6, 11, 1)
    res = run_mission(one, "chain-vrp")
    q = res.parts[0].plan
    assert len(q.robots) == 1 and q.diagnostics["hold_cap"] == 0
    assert sorted(q.unserved) == [g for g in range(6) if q.tree_depth[g + 1] != 1]
    assert 0 < len(res.visits) == 6 - len(q.unserved) < 6
    assert res.metrics.goal_link == pytest.approx(len(res.visits) / 6)


def test_scenario_new_and_experiment_robots_flag(tmp_path, capsys):
    from fleet_tools.cli import main

    out = tmp_path / "s.yaml"
    assert main(["scenario", "new", "--goals", "5", "--seed", "3", "--robots", "2", "-o", str(out)]) == 0
    from fleet.scenario import load_scenario

    scn = load_scenario(out)
    assert len(scn.robots) == 2 and len(scn.goals) == 5
    assert main(["scenario", "new", "--goals", "5", "--robots", "6", "-o", str(out)]) == 2
    assert "n_robots must be at most n_goals" in capsys.readouterr().err
    assert main(["experiment", "--goals", "5", "--runs", "1", "--robots", "0", "--quiet"]) == 2
    assert "--robots: must be between 1" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("floor", ["corridor-l", "warehouse"])
def test_hand_drawn_floors(floor):
    """The corridor and the rack warehouse (bench/floors): chain-vrp visits every goal
    connected for less total distance than FMM; on the warehouse, the CA-FMM baseline is
    as connected as FMM (docs/benchmarks.md: the issue's 0.31 against 0.58 not reproduced)."""
    from pathlib import Path

    from fleet.scenario import load_scenario

    scn = load_scenario(Path(__file__).resolve().parents[1] / "bench" / "floors" / f"{floor}.yaml")
    cache = field_cache(scn)
    m = {alg: run_mission(scn, alg, cache).metrics for alg in ("fmm", "ca-fmm", "chain-vrp")}
    assert m["chain-vrp"].goal_link == 1.0
    assert m["chain-vrp"].d_tot <= m["fmm"].d_tot
    assert m["ca-fmm"].C_mean >= m["fmm"].C_mean - 0.01


def test_route_cap_grows_with_goals_per_robot():
    # Full teams: the cap of the paper's regime (d_max near FMM's), unchanged.
    assert chains.route_cap(50.0, 20, 20) == chains.ROUTE_CAP * 50.0
    assert chains.route_cap(50.0, 10, 20) == chains.ROUTE_CAP * 50.0
    # Few robots: every route is about goals-per-robot times one goal's reach.
    assert chains.route_cap(50.0, 60, 8) == pytest.approx(chains.ROUTE_CAP * 50.0 * 7.5)
