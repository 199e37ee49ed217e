"""Vector walls (fleet.walls): exact crossings on wall bodies, their independence of
the cell size, the motion raster, and the scenario's wall thickness."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fleet.errors import NoPathError, ScenarioError
from fleet.fmm import descend, travel_time_field
from fleet.generate import random_office
from fleet.grid import Grid, Material
from fleet.messages import wall_from_message, wall_message
from fleet.scenario import build_grid, scenario_from_dict, scenario_to_dict
from fleet.signal import SignalParams, linked, wall_crossings
from fleet.walls import WallSet, segment_crossings

C, G = Material.CONCRETE, Material.GLASS


def walled(segments, materials=None, thickness=None, res=0.25, width=40.0, height=20.0) -> Grid:
    segs = np.asarray(segments, float).reshape(-1, 2, 2)
    mats = [C] * len(segs) if materials is None else materials
    g = Grid(np.zeros((int(round(height / res)), int(round(width / res))), np.uint8), res)
    return g.with_walls(segs, mats, thickness)


RACK = [[[10.0, 10.0], [14.0, 10.0]], [[14.0, 10.0], [14.0, 12.0]], [[14.0, 12.0], [10.0, 12.0]], [[10.0, 12.0], [10.0, 10.0]]]


@pytest.mark.parametrize("res", [0.5, 0.25, 0.1])
def test_t_junction_counts_one(res):
    g = walled([[[10.0, 2.0], [10.0, 18.0]], [[10.0, 10.0], [20.0, 10.0]]], res=res)
    # along the stem into the bar, and obliquely through the junction
    assert wall_crossings(g, (15.0, 10.0), (5.0, 10.0)) == (1, 0)
    assert wall_crossings(g, (15.0, 10.6), (5.0, 9.3)) == (1, 0)


@pytest.mark.parametrize("res", [0.5, 0.25, 0.1])
def test_room_counts_two(res):
    room = [[[10.0, 5.0], [20.0, 5.0]], [[20.0, 5.0], [20.0, 15.0]], [[20.0, 15.0], [10.0, 15.0]], [[10.0, 15.0], [10.0, 5.0]]]
    g = walled(room, res=res)
    assert wall_crossings(g, (5.0, 10.0), (25.0, 11.0)) == (2, 0)
    assert wall_crossings(g, (5.0, 2.0), (25.0, 18.0)) == (2, 0)  # through two corners
    assert wall_crossings(g, (12.0, 7.0), (18.0, 13.0)) == (0, 0)  # inside


@pytest.mark.parametrize("res", [0.5, 0.25, 0.1])
def test_ray_clipping_a_hollow_rack_corner_counts_two_a_solid_block_one(res):
    # Enters the bottom wall near the corner, crosses 0.1 m of the hollow inside, and
    # leaves through the side wall: two stretches (the raster of the old model, where
    # the corner cells are one run, counted one).
    a, b = (13.6, 9.5), (14.1, 11.0)
    assert wall_crossings(walled(RACK, res=res), a, b) == (2, 0)
    solid = walled([[[11.0, 11.0], [13.0, 11.0]]], thickness=[2.0], res=res)  # 4 x 2 m block
    assert wall_crossings(solid, a, b) == (1, 0)


def test_walls_closer_than_their_thickness_count_one():
    g = walled([[[10.0, 2.0], [10.0, 18.0]], [[10.15, 2.0], [10.15, 18.0]]])
    assert wall_crossings(g, (5.0, 10.0), (25.0, 10.5)) == (1, 0)
    apart = walled([[[10.0, 2.0], [10.0, 18.0]], [[10.25, 2.0], [10.25, 18.0]]])
    assert wall_crossings(apart, (5.0, 10.0), (25.0, 10.5)) == (2, 0)
    # drawn to touch exactly (centre lines one thickness apart): one body
    touch = walled([[[10.0, 2.0], [10.0, 18.0]], [[10.2, 2.0], [10.2, 18.0]]])
    assert wall_crossings(touch, (5.0, 10.0), (25.0, 10.5)) == (1, 0)


def test_materials_counted_apart_even_where_they_overlap():
    g = walled([[[10.0, 2.0], [10.0, 18.0]], [[10.1, 2.0], [10.1, 18.0]]], [C, G])
    assert wall_crossings(g, (5.0, 10.0), (25.0, 10.0)) == (1, 1)


def _random_walls(seed, n=25):
    rng = np.random.default_rng(seed)
    a = rng.uniform([1, 1], [39, 19], size=(n, 2))
    ang = rng.uniform(0, np.pi, n)
    ln = rng.uniform(0.5, 8.0, n)
    b = a + ln[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
    return np.stack([a, b], 1), rng.choice([C, G], n), rng.uniform(0.1, 0.6, n)


def test_symmetric_and_independent_of_wall_order():
    seg, mat, th = _random_walls(3, 60)
    g = walled(seg, mat, th)
    rng = np.random.default_rng(4)
    p = rng.uniform([0, 0], [40, 20], (3000, 2))
    q = rng.uniform([0, 0], [40, 20], (3000, 2))
    nc, ng = wall_crossings(g, p, q)
    assert nc.max() >= 3 and ng.max() >= 2
    rc, rg = wall_crossings(g, q, p)
    np.testing.assert_array_equal(nc, rc)
    np.testing.assert_array_equal(ng, rg)
    perm = rng.permutation(len(seg))
    g2 = walled(seg[perm], mat[perm], th[perm])
    pc, pg = wall_crossings(g2, p, q)
    np.testing.assert_array_equal(nc, pc)
    np.testing.assert_array_equal(ng, pg)
    # reversed centre lines are the same bodies
    g3 = walled(seg[:, ::-1], mat, th)
    np.testing.assert_array_equal(nc, wall_crossings(g3, p, q)[0])


def _inside(ws: WallSet, pts):
    """(S,) bool per material: sample points inside any body of that material."""
    pcs = ws.pieces
    out = {}
    for m in (C, G):
        inside = np.zeros(len(pts), bool)
        for k in np.flatnonzero(ws.materials == m):
            r = pts - pcs.c[k]
            inside |= (np.abs(r @ pcs.u[k]) <= pcs.hl[k]) & (np.abs(r @ pcs.n[k]) <= pcs.hw[k])
        out[m] = inside
    return out


def _distance_to_boundaries(ws: WallSet, p, q) -> float:
    """Least distance from the segment's end points to body edges, and from body
    corners to the segment: small values are grazing cases that sampling misses."""
    pcs = ws.pieces
    best = np.inf
    d = q - p
    L2 = float(d @ d)
    for k in range(len(ws)):
        corners = pcs.corners[k]
        t = np.clip(((corners - p) @ d) / L2, 0, 1)
        best = min(best, float(np.min(np.hypot(*(p + t[:, None] * d - corners).T))))
        for e in (p, q):
            r = e - pcs.c[k]
            s, w = abs(r @ pcs.u[k]), abs(r @ pcs.n[k])
            best = min(best, abs(s - pcs.hl[k]) if w <= pcs.hw[k] else np.inf, abs(w - pcs.hw[k]) if s <= pcs.hl[k] else np.inf)
    return best


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(1, 12),
    p=st.tuples(st.floats(0, 20), st.floats(0, 20)),
    q=st.tuples(st.floats(0, 20), st.floats(0, 20)),
)
def test_exact_count_equals_dense_sampling(seed, n, p, q):
    rng = np.random.default_rng(seed)
    a = rng.uniform(2, 18, size=(n, 2))
    ang = rng.uniform(0, np.pi, n)
    b = a + rng.uniform(0.3, 6.0, n)[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
    ws = WallSet.of(np.stack([a, b], 1), rng.choice([C, G], n), rng.uniform(0.1, 0.8, n))
    p, q = np.asarray(p), np.asarray(q)
    length = float(np.hypot(*(q - p)))
    assume(length > 0.01)
    # Sampling every 1e-4 m resolves every stretch and gap longer than that; grazing
    # rays (within 1e-3 m of a corner or edge) are where it would not.
    assume(_distance_to_boundaries(ws, p, q) > 1e-3)
    # (and no gap between two bodies shorter than the sampling step along the ray)
    t = np.linspace(0.0, 1.0, int(length / 1e-4) + 2)
    pts = p + t[:, None] * (q - p)
    ins = _inside(ws, pts)
    exact = segment_crossings(ws, p[None], q[None], (C, G))
    for m, got in zip((C, G), exact):
        h = ins[m]
        runs = int(h[0]) + int(np.count_nonzero(h[1:] & ~h[:-1]))
        assert got[0] == runs, (m, got[0], runs)


@pytest.mark.parametrize("seed", [1, 5])
def test_same_links_at_025_and_01(seed):
    """Done-when of issue 10: the same scenario at 0.25 m and 0.1 m relies on the same
    links (goals + base station, all pairs)."""
    scn = random_office(20, seed)
    d = scenario_to_dict(scn)
    d["map"]["resolution"] = 0.1
    fine = scenario_from_dict(d)
    pts = np.vstack([np.asarray(scn.base_station, float)[None], scn.goal_array])
    iu, ju = np.triu_indices(len(pts), 1)
    p = SignalParams()
    a = linked(build_grid(scn.map), p, pts[iu], pts[ju])
    b = linked(build_grid(fine.map), p, pts[iu], pts[ju])
    assert 0.05 < a.mean() < 0.95
    np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------------ motion raster


def _door_grid(res, door=0.9, thickness=0.2):
    # A wall across a 10 x 6 m room at x = 5.03 (not on a cell line), door gap centred
    # at y = 3.0 between the centre-line ends.
    lo, hi = 3.0 - door / 2, 3.0 + door / 2
    segs = [[[5.03, 0.0], [5.03, lo]], [[5.03, hi], [5.03, 6.0]]]
    return walled(segs, thickness=[thickness] * 2, res=res, width=10.0, height=6.0), lo, hi


@pytest.mark.parametrize("res", [0.25, 0.1])
def test_a_09_m_doorway_stays_passable_and_the_wall_blocks(res):
    g, lo, hi = _door_grid(res)
    a, b = np.array([1.0, 1.0]), np.array([9.0, 5.0])
    T = travel_time_field(g, a)
    i, j = g.cell_of(b)
    assert np.isfinite(T[i, j]), "the 0.9 m doorway is closed"
    path = descend(g, T, b, a)
    # The path crosses the wall's line only inside the doorway's free opening, never
    # through a body (which reaches thickness / 2 past each end).
    x = path[:, 0] - 5.03
    k = np.flatnonzero(np.sign(x[:-1]) != np.sign(x[1:]))
    assert len(k) >= 1
    for kk in k:
        t = x[kk] / (x[kk] - x[kk + 1])
        y = path[kk, 1] + t * (path[kk + 1, 1] - path[kk, 1])
        assert lo + 0.1 <= y <= hi - 0.1, y
    # without the door the wall blocks motion
    closed = walled([[[5.03, 0.0], [5.03, 6.0]]], res=res, width=10.0, height=6.0)
    T2 = travel_time_field(closed, a)
    assert not np.isfinite(T2[i, j])
    with pytest.raises(NoPathError):
        descend(closed, T2, b, a)


@pytest.mark.parametrize("res", [0.5, 0.25, 0.1])
def test_a_thin_diagonal_wall_blocks_motion(res):
    g = walled([[[0.0, 0.3], [10.0, 5.9]]], thickness=[0.05], res=res, width=10.0, height=6.0)
    T = travel_time_field(g, (8.0, 1.0))
    i, j = g.cell_of(np.array([1.0, 5.0]))
    assert not np.isfinite(T[i, j])


# ------------------------------------------------------------------ scenario thickness


def _scn(walls):
    return {"version": 1, "map": {"width": 20, "height": 10, "resolution": 0.25, "walls": walls}, "base_station": [2, 2], "goals": [[5, 5]]}


def test_thickness_round_trips_and_reaches_the_grid():
    d = _scn([{"from": [10, 0], "to": [10, 8], "thickness": 0.5}, [[15, 0], [15, 8]]])
    scn = scenario_from_dict(d)
    assert [w.thickness for w in scn.map.walls] == [0.5, 0.2]
    back = scenario_to_dict(scn)
    assert back["map"]["walls"][0]["thickness"] == 0.5
    assert back["map"]["walls"][1] == [[15.0, 0.0], [15.0, 8.0]]
    assert scenario_from_dict(back).map.walls == scn.map.walls
    g = build_grid(scn.map)
    np.testing.assert_array_equal(g.vector.thickness, [0.5, 0.2])
    w = scn.map.walls[0]
    assert wall_from_message(wall_message(w)) == w
    assert "thickness" not in wall_message(scn.map.walls[1])


@pytest.mark.parametrize("bad", [0, -0.1, "thick", float("nan"), 11.0, True])
def test_bad_thickness_names_the_wall(bad):
    d = _scn([[[15, 0], [15, 8]], {"from": [10, 0], "to": [10, 8], "thickness": bad}])
    with pytest.raises(ScenarioError, match=r"map\.walls\[1\]\.thickness"):
        scenario_from_dict(d)


def test_obstacle_walls_extend_the_vector_walls():
    g = walled([[[10.0, 2.0], [10.0, 18.0]]])
    g2 = g.with_walls(np.array([[[20.0, 2.0], [20.0, 18.0]]]), [G])
    assert len(g2.vector) == 2 and len(g.vector) == 1
    assert wall_crossings(g2, (5.0, 10.0), (25.0, 10.0)) == (1, 1)


@pytest.mark.parametrize("seed", range(6))
def test_few_segments_at_once_count_as_the_loop_over_bodies(seed, monkeypatch):
    """segment_crossings tests few segments against every body at once (a robot's RSS
    report each tick) and many in blocks, body by body: the same counts, segment by
    segment, on walls that overlap at corners, T's and crossings (3+ bodies), oblique and
    axis-aligned, both materials, with segments that start, end or run on the bodies'
    edges and corners and some of zero length."""
    import fleet.walls as W

    rng = np.random.default_rng(seed)
    seg, mat, th = _random_walls(seed, 40)
    office = WallSet.of(seg, mat, th)
    if seed % 2:  # and a generated office's axis-aligned walls, as the missions have
        g = build_grid(random_office(6, seed).map)
        office = g.vector
    pc = office.pieces
    corners = pc.corners.reshape(-1, 2)
    p = rng.uniform(0, 40, (400, 2))
    q = rng.uniform(0, 40, (400, 2))
    p[:100] = corners[rng.integers(0, len(corners), 100)]  # from a corner
    q[50:150] = corners[rng.integers(0, len(corners), 100)]  # to a corner
    q[150:170] = p[150:170]  # zero length
    q[170:200, 1] = p[170:200, 1]  # horizontal, some along an edge
    p[180:200, 1] = q[180:200, 1] = corners[rng.integers(0, len(corners), 20), 1]
    codes = (C, G)
    monkeypatch.setattr(W, "_DENSE_PAIRS", 0)
    loop = W.segment_crossings(office, p, q, codes)
    monkeypatch.setattr(W, "_DENSE_PAIRS", 10**9)
    dense = W.segment_crossings(office, p, q, codes)
    assert loop[0].max() >= 2 and (seed % 2 or loop[1].max() >= 1)  # the walls are crossed
    for a, b in zip(loop, dense):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    assert len(pc.overlaps) > 0
    # one segment at a time: what a robot's call with one peer gives
    for k in rng.choice(len(p), 40, replace=False):
        one = W.segment_crossings(office, p[k : k + 1], q[k : k + 1], codes)
        assert [int(x[0]) for x in one] == [int(x[k]) for x in loop]
    # one material only
    only = W.segment_crossings(office, p, q, (G,))
    np.testing.assert_array_equal(only[0], loop[1])


def _clip_arrays(poly, clipper):
    """The array form _clip had (the reference: its vertices are what the pieces were)."""
    out = poly
    n = len(clipper)
    for i in range(n):
        if len(out) == 0:
            break
        a, b = clipper[i], clipper[(i + 1) % n]
        e = b - a
        side = e[0] * (out[:, 1] - a[1]) - e[1] * (out[:, 0] - a[0])
        nxt = np.roll(out, -1, axis=0)
        snx = np.roll(side, -1)
        pts = []
        for k in range(len(out)):
            if side[k] >= 0:
                pts.append(out[k])
            if (side[k] >= 0) != (snx[k] >= 0):
                t = side[k] / (side[k] - snx[k])
                pts.append(out[k] + t * (nxt[k] - out[k]))
        out = np.array(pts).reshape(-1, 2)
    return out


@pytest.mark.parametrize("seed", range(4))
def test_clip_on_floats_gives_the_array_forms_vertices(seed):
    """The overlap pieces are clipped on Python floats: bit for bit the vertices of the
    array form, on every pair and triple of touching bodies of random walls and of an
    office (the pieces' polygons, clipped again by a third body)."""
    import fleet.walls as W

    seg, mat, th = _random_walls(seed, 50)
    pcs = [WallSet.of(seg, mat, th).pieces, build_grid(random_office(8, seed).map).vector.pieces]
    n = 0
    for pc in pcs:
        for S, poly, _, _ in pc.overlaps:
            for k in range(len(pc.corners)):
                if k in S:
                    continue
                got, ref = W._clip(poly, pc.corners[k]), _clip_arrays(poly, pc.corners[k])
                assert got.shape == ref.shape and got.dtype == ref.dtype
                assert got.tobytes() == ref.tobytes()
                n += len(got) > 0
        i, j = (int(x) for x in pc.overlaps[0][0][:2])
        assert W._clip(pc.corners[i], pc.corners[j]).tobytes() == _clip_arrays(pc.corners[i], pc.corners[j]).tobytes()
    assert n >= 10  # some clips are not empty
