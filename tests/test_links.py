"""The connectivity part of the deployment planners (fleet.planning.links), the seam
DP-FMM / DPA-FMM and CHAIN-VRP share: the link graph is the RSS rule, the tree is
min-hop and grows only along links, and every relay position chosen links to its
parent. Seeded offices, with goals the base station does not reach."""

from __future__ import annotations

import numpy as np
import pytest

from fleet.generate import random_office
from fleet.mission import field_cache, problem_of
from fleet.planning.common import Planner
from fleet.planning.links import LinkGraph, RelaySites, hop_matrix, min_hop_tree
from fleet.signal import linked, rss


@pytest.fixture(scope="module", params=[3, 4, 5])
def office(request):
    scn = random_office(8, request.param)
    cache = field_cache(scn)
    prob = problem_of(scn, cache.grid)
    return prob, Planner(prob, cache)


def test_link_graph_is_the_rss_rule_and_grows_consistently(office):
    prob, _ = office
    g = LinkGraph(prob)
    n = len(g.nodes)
    assert n == len(prob.goals) + 1 and g.G == len(prob.goals)
    assert np.array_equal(g.R, g.R.T) and np.array_equal(g.A, g.R >= prob.signal.gamma_dbm)
    assert not g.A.diagonal().any()
    xy = (prob.base + prob.goals[0]) / 2
    v = g.add_node(xy)
    assert v == n and g.R.shape == (n + 1, n + 1) and not g.is_goal(v) and g.is_goal(1)
    direct = rss(prob.grid, prob.signal, np.asarray(g.nodes[:n]), np.broadcast_to(xy, (n, 2)))
    assert np.array_equal(g.R[v, :n], direct) and np.array_equal(g.R[:n, v], direct)
    assert np.array_equal(g.A, g.R >= prob.signal.gamma_dbm)


def test_min_hop_tree_follows_links_at_least_hops(office):
    prob, _ = office
    g = LinkGraph(prob)
    todo = list(range(1, g.G + 1))
    parent, depth = min_hop_tree(g, {}, set(), todo)
    H = hop_matrix(g.A[np.ix_([0, *todo], [0, *todo])])
    for v in todo:
        if v in depth:
            u = parent[v]
            assert g.A[u, v]
            assert depth[v] == (0 if u == 0 else depth[u]) + 1
            assert depth[v] == H[0, v]  # node ids are their index here
        else:
            assert not np.isfinite(H[0, v])


def test_relay_positions_link_to_their_parents_and_reach_goals(office):
    prob, pl = office
    g = LinkGraph(prob)
    sites = RelaySites(prob, pl, g)
    todo = list(range(1, g.G + 1))
    _, depth = min_hop_tree(g, {}, set(), todo)
    U = [v for v in todo if v not in depth]
    assert U, "the seeded office should leave goals out of the base station's reach"
    chosen = sites.choose([0, *sorted(depth)], U, [prob.base], len(U), held=())
    assert chosen
    K = sites.candidates()
    for k, (xy, up) in enumerate(chosen):
        assert (np.abs(K - xy).sum(axis=1) == 0).any()  # a candidate point
        other = g.nodes[up] if up >= 0 else chosen[-up - 1][0]
        assert up >= 0 or -up - 1 < k  # parents come first
        assert linked(prob.grid, prob.signal, np.asarray([xy]), np.asarray([other]))[0]
    # Placed as nodes, the relays bring goals out of reach into the tree.
    for xy, _ in chosen:
        g.add_node(xy)
    _, depth2 = min_hop_tree(g, {}, set(), todo + list(range(g.G + 1, len(g.nodes))))
    assert sum(1 for v in U if v in depth2) > 0
