"""Signal model (eq. 1): values by hand, wall-crossing counts, links, the RSS field
and simulated measurements."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.errors import ScenarioError
from fleet.generate import random_office
from fleet.grid import Grid, Material
from fleet.scenario import build_grid
from fleet.signal import (
    SignalParams,
    linked,
    los_range,
    max_link_range,
    measure_rss,
    rss,
    rss_field,
    signal_from_mapping,
    wall_crossings,
)

RES = 0.25
P = SignalParams()


def empty_grid(width=80.0, height=20.0, res=RES) -> Grid:
    return Grid(np.zeros((int(round(height / res)), int(round(width / res))), dtype=np.uint8), res)


def grid_with(segments, materials, width=40.0, height=20.0) -> Grid:
    return empty_grid(width, height).with_walls(np.asarray(segments, float), np.asarray(materials, np.uint8))


@pytest.fixture(scope="module")
def office():
    scn = random_office(15, 4)
    return scn, build_grid(scn.map)


# ------------------------------------------------------------------ eq. 1 by hand


@pytest.mark.parametrize("d", [1.0, 2.5, 7.0, 19.3, 33.0])
def test_los_value_by_hand(d):
    g = empty_grid()
    p = np.array([5.0, 10.0])
    q = p + np.array([d, 0.0])
    expect = P.tx_power_dbm - P.l0_db - 10.0 * P.n_los * math.log10(d)
    assert rss(g, P, p, q) == pytest.approx(expect, abs=1e-9)
    # a diagonal of the same length gives the same value
    q2 = p + d * np.array([math.cos(0.7), math.sin(0.7)])
    if q2[1] < g.height:
        assert rss(g, P, p, q2) == pytest.approx(expect, abs=1e-9)


@pytest.mark.parametrize("params", [P, SignalParams(tx_power_dbm=5.0, l0_db=35.0, n_los=2.0, n_nlos=3.1, wall_db=7.0, glass_db=1.5)])
@pytest.mark.parametrize("material,loss_attr", [(Material.CONCRETE, "wall_db"), (Material.GLASS, "glass_db")])
def test_one_wall_value_by_hand(params, material, loss_attr):
    g = grid_with([[[20.0, 2.0], [20.0, 18.0]]], [material])
    p, q = np.array([12.0, 10.0]), np.array([27.0, 10.0])
    d = 15.0
    expect = params.tx_power_dbm - params.l0_db - 10.0 * params.n_nlos * math.log10(d) - getattr(params, loss_attr)
    assert rss(g, params, p, q) == pytest.approx(expect, abs=1e-9)
    # the LoS exponent is not used once something is crossed
    los = params.tx_power_dbm - params.l0_db - 10.0 * params.n_los * math.log10(d)
    assert abs(rss(g, params, p, q) - los) > 1e-3


@pytest.mark.parametrize("d", [0.0, 0.1, 0.5, 0.999])
def test_short_distances_clamp_to_one_metre(d):
    g = empty_grid()
    p = np.array([10.0, 10.0])
    expect = P.tx_power_dbm - P.l0_db  # log10(1) = 0
    assert rss(g, P, p, p + [d, 0.0]) == pytest.approx(expect, abs=1e-12)
    assert rss(g, P, p, p + [1.0, 0.0]) == pytest.approx(expect, abs=1e-12)


# ------------------------------------------------------------------ wall crossings


def test_thick_wall_counts_once():
    g = empty_grid(40.0, 20.0)
    mat = g.material.copy()
    mat[:, 80:92] = Material.CONCRETE  # 12 cells = 3 m thick
    g = g.with_material(mat)
    assert wall_crossings(g, (10.0, 10.0), (30.0, 10.0)) == (1, 0)
    assert wall_crossings(g, (10.0, 3.0), (30.0, 17.0)) == (1, 0)


def test_parallel_segments_count_as_one_wall_only_where_their_bodies_overlap():
    # five parallel segments 0.25 m apart: 0.3 m thick they overlap into one solid
    # wall; 0.2 m thick they are five walls with 5 cm gaps, whatever the cell size
    segs = [[[20.0 + 0.25 * k, 1.0], [20.0 + 0.25 * k, 19.0]] for k in range(5)]
    g = empty_grid(40.0, 20.0)
    thick = g.with_walls(np.asarray(segs), [Material.CONCRETE] * 5, [0.3] * 5)
    assert wall_crossings(thick, (10.0, 10.0), (30.0, 10.0)) == (1, 0)
    thin = g.with_walls(np.asarray(segs), [Material.CONCRETE] * 5)
    assert wall_crossings(thin, (10.0, 10.0), (30.0, 10.0)) == (5, 0)


def test_two_walls_of_a_room_count_two():
    g = grid_with([[[15.0, 2.0], [15.0, 18.0]], [[25.0, 2.0], [25.0, 18.0]]], [Material.CONCRETE] * 2)
    assert wall_crossings(g, (10.0, 10.0), (30.0, 10.0)) == (2, 0)
    assert wall_crossings(g, (10.0, 10.0), (20.0, 10.0)) == (1, 0)
    assert wall_crossings(g, (16.0, 10.0), (24.0, 12.0)) == (0, 0)


def test_touching_collinear_segments_count_once_at_the_junction():
    g = grid_with([[[20.0, 2.0], [20.0, 10.0]], [[20.0, 10.0], [20.0, 18.0]]], [Material.CONCRETE] * 2)
    # straight through the junction point, and obliquely through it
    assert wall_crossings(g, (10.0, 10.0), (30.0, 10.0)) == (1, 0)
    assert wall_crossings(g, (12.0, 6.0), (28.0, 14.0)) == (1, 0)
    # overlapping collinear segments too
    g2 = grid_with([[[20.0, 2.0], [20.0, 12.0]], [[20.0, 8.0], [20.0, 18.0]]], [Material.CONCRETE] * 2)
    assert wall_crossings(g2, (10.0, 10.0), (30.0, 10.0)) == (1, 0)


def test_glass_counted_separately_from_concrete():
    g = grid_with(
        [[[15.0, 2.0], [15.0, 18.0]], [[25.0, 2.0], [25.0, 18.0]], [[30.0, 2.0], [30.0, 18.0]]],
        [Material.GLASS, Material.CONCRETE, Material.GLASS],
    )
    assert wall_crossings(g, (10.0, 10.0), (35.0, 10.0)) == (1, 2)
    assert wall_crossings(g, (10.0, 10.0), (20.0, 10.0)) == (0, 1)
    assert wall_crossings(g, (20.0, 10.0), (28.0, 10.0)) == (1, 0)
    d = 25.0
    expect = P.tx_power_dbm - P.l0_db - 10 * P.n_nlos * math.log10(d) - P.wall_db - 2 * P.glass_db
    assert rss(g, P, (10.0, 10.0), (35.0, 10.0)) == pytest.approx(expect, abs=1e-9)


def _random_segments(grid, n, seed):
    rng = np.random.default_rng(seed)
    p = rng.uniform([0, 0], [grid.width, grid.height], size=(n, 2))
    q = rng.uniform([0, 0], [grid.width, grid.height], size=(n, 2))
    return p, q


def test_crossings_symmetric(office):
    _, g = office
    p, q = _random_segments(g, 2000, 11)
    a = wall_crossings(g, p, q)
    b = wall_crossings(g, q, p)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[0].max() >= 3  # the segments really cross walls
    assert a[1].max() >= 1
    np.testing.assert_array_equal(rss(g, P, p, q), rss(g, P, q, p))


def test_crossings_independent_of_the_batch(office):
    _, g = office
    p, q = _random_segments(g, 300, 12)
    # mix lengths a lot: short segments next to long ones
    q[::3] = p[::3] + np.random.default_rng(1).uniform(-1, 1, size=q[::3].shape)
    nc, ng = wall_crossings(g, p, q)
    single = [wall_crossings(g, p[k], q[k]) for k in range(len(p))]
    assert all(isinstance(c, int) for c, _ in single)
    np.testing.assert_array_equal(nc, [c for c, _ in single])
    np.testing.assert_array_equal(ng, [c for _, c in single])
    # a reversed-order batch agrees too
    nc2, ng2 = wall_crossings(g, p[::-1], q[::-1])
    np.testing.assert_array_equal(nc2[::-1], nc)
    np.testing.assert_array_equal(ng2[::-1], ng)


# ------------------------------------------------------------------ links


def test_linked_symmetric_and_equals_threshold(office):
    _, g = office
    p, q = _random_segments(g, 3000, 13)
    lk = linked(g, P, p, q)
    np.testing.assert_array_equal(lk, linked(g, P, q, p))
    np.testing.assert_array_equal(lk, rss(g, P, p, q) >= P.gamma_dbm)
    assert 0.05 < lk.mean() < 0.95  # both outcomes occur


def test_pairs_beyond_max_link_range_never_linked(office):
    _, g = office
    # budget 0 - 50 + 70 = 20 dB: 15 m in LoS, so many pairs in the office are beyond it
    weak = SignalParams(tx_power_dbm=0.0, l0_db=50.0, gamma_dbm=-70.0)
    R = max_link_range(weak)
    assert 5.0 < R < 40.0
    p, q = _random_segments(g, 3000, 14)
    d = np.hypot(*(q - p).T)
    far = d > R
    assert far.sum() > 500
    assert not linked(g, weak, p[far], q[far]).any()
    # the bound is a true bound of the model, not just a shortcut
    assert (rss(g, weak, p[far], q[far]) < weak.gamma_dbm).all()
    # in free space and through one glass pane, beyond the range nothing reaches gamma
    e = empty_grid(80.0, 20.0)
    a = np.array([2.0, 10.0])
    assert rss(e, weak, a, a + [R * 1.001, 0.0]) < weak.gamma_dbm
    gl = grid_with([[[4.0, 1.0], [4.0, 19.0]]], [Material.GLASS], width=80.0)
    assert rss(gl, weak, a, a + [R * 1.001, 0.0]) < weak.gamma_dbm


@pytest.mark.parametrize(
    "params",
    [P, SignalParams(tx_power_dbm=0.0, l0_db=40.0, gamma_dbm=-57.0), SignalParams(tx_power_dbm=3.0, l0_db=40.0, n_los=2.2)],
)
def test_los_range_is_the_free_space_link_edge(params):
    L = los_range(params)
    assert L > 1.0
    g = empty_grid(width=max(80.0, 1.1 * L + 4.0))
    a = np.array([1.0, 10.0])
    assert linked(g, params, a, a + [0.99 * L, 0.0])[0]
    assert not linked(g, params, a, a + [1.01 * L, 0.0])[0]
    assert rss(g, params, a, a + [L, 0.0]) == pytest.approx(params.gamma_dbm, abs=1e-9)


def test_los_range_by_hand():
    # budget P_tx - L0 - gamma = 17 dB over 10 n_los = 17 dB/decade: one decade
    assert los_range(SignalParams(tx_power_dbm=0.0, l0_db=40.0, n_los=1.7, gamma_dbm=-57.0)) == pytest.approx(10.0, rel=1e-12)
    assert los_range(SignalParams(tx_power_dbm=0.0, l0_db=40.0, n_los=1.7, gamma_dbm=-74.0)) == pytest.approx(100.0, rel=1e-12)


# ------------------------------------------------------------------ RSS field


@pytest.mark.parametrize("which", ["base", "room"])
@pytest.mark.parametrize("kind", ["vector", "image"])
def test_rss_field_agrees_with_rss(office, which, kind):
    scn, g = office
    if kind == "image":
        g = g.with_material(g.material)  # the same cells, no vector walls: raster rule
        assert g.vector is None
    rng = np.random.default_rng(15)
    if which == "base":
        tx = np.asarray(scn.base_station, float)
    else:
        tx = scn.goal_array[3]
    F = rss_field(g, P, tx)
    assert F.shape == g.shape
    free = np.argwhere(~g.walls)
    pick = free[rng.choice(len(free), size=5000, replace=False)]
    c = g.center_of(pick[:, 0], pick[:, 1])
    exact = rss(g, P, np.broadcast_to(tx, c.shape), c)
    field = F[pick[:, 0], pick[:, 1]]
    same = np.isclose(field, exact, rtol=0.0, atol=1e-6)
    link_same = (field >= P.gamma_dbm) == (exact >= P.gamma_dbm)
    if kind == "vector":
        # The field is the pairwise model itself: every cell, not most.
        assert same.all(), np.flatnonzero(~same)[:10]
    else:
        # Rays, not each cell's own segment: a ray grazing a cell corner can count one
        # wall off (measured 97-99 % on generated offices).
        assert same.mean() >= 0.95, same.mean()
        assert link_same.mean() >= 0.995, link_same.mean()
    # both outcomes occur (the test is not vacuous)
    assert 0.02 < (exact >= P.gamma_dbm).mean() < 0.98


def _reference_raster_field(grid, params, tx):
    """rss_field on an image map in its plain formulation (fleet 0.x before issue 23):
    every ray sampled to the far corner, the run starts of each material marked on
    all samples, one cumulative sum. Returns (field, concrete runs, glass runs)."""
    from fleet.signal import RAY_SPACING, SAMPLES_PER_CELL, _loss, _padded

    tx = np.asarray(tx, dtype=float)
    ny, nx = grid.shape
    r = grid.resolution
    x0, y0 = grid.origin
    tj = (tx[0] - x0) / r + 1.0
    ti = (tx[1] - y0) / r + 1.0
    corners = np.array([[1.0, 1.0], [nx + 1.0, 1.0], [1.0, ny + 1.0], [nx + 1.0, ny + 1.0]])
    rmax = float(np.hypot(corners[:, 0] - tj, corners[:, 1] - ti).max()) + 1.0
    nsamp = int(np.ceil(rmax * SAMPLES_PER_CELL)) + 1
    nrays = max(int(np.ceil(2.0 * np.pi * rmax / RAY_SPACING)), 8)
    theta = np.arange(nrays, dtype=np.float64) * (2.0 * np.pi / nrays)
    dist = np.arange(nsamp, dtype=np.float32) / np.float32(SAMPLES_PER_CELL)
    fj = np.float32(tj) + np.cos(theta).astype(np.float32)[:, None] * dist
    fi = np.float32(ti) + np.sin(theta).astype(np.float32)[:, None] * dist
    np.clip(fj, 0, nx + 1, out=fj)
    np.clip(fi, 0, ny + 1, out=fi)
    codes = _padded(grid)[fi.astype(np.int32) * (nx + 2) + fj.astype(np.int32)]
    dxc, dyc = np.meshgrid((np.arange(nx) + 1.5) - tj, (np.arange(ny) + 1.5) - ti)
    dcell = np.hypot(dxc, dyc)
    ray = np.rint(np.arctan2(dyc, dxc) * (nrays / (2.0 * np.pi))).astype(np.int64) % nrays
    k = np.minimum(np.rint(dcell * SAMPLES_PER_CELL).astype(np.int64), nsamp - 1)
    counts = []
    for m in (Material.CONCRETE, Material.GLASS):
        hit = codes == m
        start = np.concatenate([hit[:, :1], hit[:, 1:] & ~hit[:, :-1]], axis=1)
        counts.append(np.cumsum(start, axis=1)[ray, k])
    return params.tx_power_dbm - _loss(dcell * r, counts[0], counts[1], params), counts[0], counts[1]


def _random_raster(rng):
    """A seeded random image-map grid: speckle, or wall strokes of both materials, and
    now and then an unknown code (it counts as free)."""
    ny, nx = (int(v) for v in rng.integers(1, 90, 2))
    mat = np.zeros((ny, nx), np.uint8)
    if rng.random() < 0.5:
        mat[rng.random((ny, nx)) < rng.uniform(0, 0.4)] = Material.CONCRETE
        mat[rng.random((ny, nx)) < rng.uniform(0, 0.2)] = Material.GLASS
    else:
        for _ in range(int(rng.integers(0, 12))):
            i, j = int(rng.integers(0, ny)), int(rng.integers(0, nx))
            h, w = (int(rng.integers(1, 30)), int(rng.integers(1, 3)))[:: 1 if rng.random() < 0.5 else -1]
            mat[i : i + h, j : j + w] = rng.integers(1, 3)
    if rng.random() < 0.15:
        mat[rng.random((ny, nx)) < 0.05] = 3
    res = float(rng.choice([0.05, 0.1, 0.25, 0.3, 1.0]))
    return Grid(mat, res, tuple(float(v) for v in rng.uniform(-10, 10, 2)))


def test_raster_field_equals_the_plain_formulation_on_random_maps():
    # The blocked, trimmed ray casting counts the same runs as the plain one, cell by
    # cell, and gives the same field bit for bit (tx inside, on the edge, outside).
    from fleet.signal import _raster_runs

    rng = np.random.default_rng(2323)
    seen = np.zeros(2, np.int64)
    for trial in range(80):
        g = _random_raster(rng)
        ny, nx = g.shape
        p = SignalParams(wall_db=float(rng.uniform(0, 20)), glass_db=float(rng.uniform(0, 5)), n_nlos=float(rng.uniform(1, 3)))
        for tx in (
            np.asarray(g.origin) + rng.uniform(-0.3, 1.3, 2) * [g.width, g.height],
            np.asarray(g.origin) + [0.0, g.height],
        ):
            want, wc, wg = _reference_raster_field(g, p, tx)
            runs, _ = _raster_runs(g, tx)
            np.testing.assert_array_equal(runs & 0xFFFF, wc, err_msg=f"concrete, trial {trial}")
            np.testing.assert_array_equal(runs >> 16, wg, err_msg=f"glass, trial {trial}")
            got = rss_field(g, p, tx)
            assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), trial
            seen += [wc.max(), wg.max()]
    assert (seen > 0).all()  # both materials were crossed


def _reference_raster_crossings(grid, a, b):
    """wall_crossings on an image map in its plain formulation (before issue 23): the
    segments a -> b (already ordered) sampled in one block, runs of each material."""
    from fleet.signal import SAMPLES_PER_CELL, _padded

    r = grid.resolution
    ny, nx = grid.shape
    x0, y0 = grid.origin
    ax, ay = (a[:, 0] - x0) / r + 1.0, (a[:, 1] - y0) / r + 1.0
    dx, dy = (b[:, 0] - x0) / r + 1.0 - ax, (b[:, 1] - y0) / r + 1.0 - ay
    ns = np.maximum(np.ceil(np.hypot(dx, dy) * SAMPLES_PER_CELL).astype(np.int64), 1) + 1
    t = np.minimum(np.arange(ns.max(), dtype=np.float32)[None, :] / np.maximum(ns[:, None].astype(np.float32) - 1.0, 1.0), 1.0)
    fj = np.clip(ax[:, None].astype(np.float32) + dx[:, None].astype(np.float32) * t, 0, nx + 1)
    fi = np.clip(ay[:, None].astype(np.float32) + dy[:, None].astype(np.float32) * t, 0, ny + 1)
    codes = _padded(grid)[fi.astype(np.int32) * (nx + 2) + fj.astype(np.int32)]
    out = []
    for m in (Material.CONCRETE, Material.GLASS):
        hit = codes == m
        out.append(hit[:, 0] + (hit[:, 1:] & ~hit[:, :-1]).sum(axis=1))
    return out


def test_raster_wall_crossings_equal_the_plain_formulation_on_random_maps():
    # Blocks in cache, samples along the first axis: the same counts, segment by segment,
    # for segments of every length (zero, inside, leaving the map, far outside).
    rng = np.random.default_rng(2324)
    seen = np.zeros(2, np.int64)
    for trial in range(60):
        g = _random_raster(rng)
        o, size = np.asarray(g.origin), np.array([g.width, g.height])
        m = int(rng.integers(1, 3000))
        p = o + rng.uniform(-0.2, 1.2, (m, 2)) * size
        q = p + rng.normal(0, 1, (m, 2)) * size * rng.choice([0.0, 0.05, 0.5, 2.0], (m, 1))
        nc, ng = wall_crossings(g, p, q)
        swap = (p[:, 0] > q[:, 0]) | ((p[:, 0] == q[:, 0]) & (p[:, 1] > q[:, 1]))
        a, b = np.where(swap[:, None], q, p), np.where(swap[:, None], p, q)
        wc, wg = _reference_raster_crossings(g, a, b)
        np.testing.assert_array_equal(nc, wc, err_msg=f"concrete, trial {trial}")
        np.testing.assert_array_equal(ng, wg, err_msg=f"glass, trial {trial}")
        assert wall_crossings(g, p[0], q[0]) == (int(wc[0]), int(wg[0]))
        seen += [wc.max(), wg.max()]
    assert (seen > 0).all()


def test_raster_field_equals_the_plain_formulation_on_an_office(office):
    # A real floor plan's cells, large enough for many blocks of rays.
    scn, g = office
    img = g.with_material(g.material)
    for tx in (np.asarray(scn.base_station, float), scn.goal_array[3], np.array([-4.0, 3.0])):
        want, wc, wg = _reference_raster_field(img, P, tx)
        assert wc.max() > 2 and wg.max() > 0
        assert rss_field(img, P, tx).tobytes() == want.tobytes()


# ------------------------------------------------------------------ measurements


def test_measure_rss_seeded():
    g = empty_grid()
    p = np.array([[5.0, 5.0]] * 50)
    q = np.array([[15.0, 12.0]] * 50)
    a = measure_rss(g, P, p, q, np.random.default_rng(7))
    b = measure_rss(g, P, p, q, np.random.default_rng(7))
    c = measure_rss(g, P, p, q, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.std(a) > 0.5  # fading is really drawn


def test_measure_rss_given_draws_are_the_generators_and_each_pair_its_own():
    g = grid_with([[[20.0, 1.0], [20.0, 19.0]]], [Material.CONCRETE])
    p = np.array([[12.0, 10.0], [12.0, 10.0], [3.0, 3.0]])
    q = np.array([[27.0, 10.0], [18.0, 4.0], [25.0, 16.0]])
    z = np.random.default_rng(5).normal(0.0, 1.0, size=3)
    np.testing.assert_array_equal(measure_rss(g, P, p, q, z=z), measure_rss(g, P, p, q, np.random.default_rng(5)))
    # a pair's value depends on its own draw only (robot_agent.senses: one draw per robot)
    np.testing.assert_array_equal(measure_rss(g, P, p[[0, 2]], q[[0, 2]], z=z[[0, 2]]), measure_rss(g, P, p, q, z=z)[[0, 2]])
    with pytest.raises(ValueError, match=r"z has shape \(2,\), the pairs \(3,\)"):
        measure_rss(g, P, p, q, z=z[:2])
    with pytest.raises(TypeError, match="give rng or z"):
        measure_rss(g, P, p, q)


@pytest.mark.parametrize("through_wall", [False, True])
def test_measure_rss_statistics(through_wall):
    g = grid_with([[[20.0, 1.0], [20.0, 19.0]]], [Material.CONCRETE])
    p = np.array([12.0, 10.0])
    q = np.array([27.0, 10.0]) if through_wall else np.array([18.0, 4.0])
    n = 20000
    x = measure_rss(g, P, np.broadcast_to(p, (n, 2)), np.broadcast_to(q, (n, 2)), np.random.default_rng(3))
    mean = rss(g, P, p, q)
    assert abs(x.mean() - mean) < 0.1
    s2 = P.sigma2_nlos if through_wall else P.sigma2_los
    assert x.var() == pytest.approx(s2, rel=0.05)


def test_measure_rss_variance_follows_params():
    g = empty_grid()
    params = SignalParams(sigma2_los=9.0)
    n = 20000
    x = measure_rss(g, params, np.broadcast_to([5.0, 5.0], (n, 2)), np.broadcast_to([9.0, 5.0], (n, 2)), np.random.default_rng(4))
    assert x.var() == pytest.approx(9.0, rel=0.05)
    zero = measure_rss(g, SignalParams(sigma2_los=0.0), np.array([[5.0, 5.0]]), np.array([[9.0, 5.0]]), np.random.default_rng(4))
    assert zero[0] == pytest.approx(rss(g, params, (5.0, 5.0), (9.0, 5.0)), abs=1e-12)


# ------------------------------------------------------------------ parameters


@pytest.mark.parametrize(
    "mapping,name",
    [
        ({"gamma_dbm": float("nan")}, "gamma_dbm"),
        ({"l0_db": float("inf")}, "l0_db"),
        ({"sigma2_los": -1.0}, "sigma2_los"),
        ({"sigma2_nlos": -0.5}, "sigma2_nlos"),
        ({"wall_db": -3.0}, "wall_db"),
        ({"n_los": 0.0}, "n_los"),
        ({"gama_dbm": -70.0}, "gama_dbm"),
        ({"tx_power_dbm": "loud"}, "tx_power_dbm"),
        ({"n_nlos": True}, "n_nlos"),
        ({"\rgain": 1.0}, "'\\rgain'"),  # a control character is shown, not printed (the fuzz test found it)
    ],
)
def test_signal_from_mapping_rejects(mapping, name):
    with pytest.raises(ScenarioError) as ei:
        signal_from_mapping(mapping)
    assert name in str(ei.value)
    assert str(ei.value).isprintable(), repr(str(ei.value))


def test_signal_from_mapping_overrides_and_defaults():
    s = signal_from_mapping({"gamma_dbm": -65, "glass_db": 3.0})
    assert s.gamma_dbm == -65.0 and s.glass_db == 3.0
    assert s.n_los == P.n_los and s.wall_db == P.wall_db
    assert signal_from_mapping(None) == P
    assert set(P.to_dict()) == {
        "tx_power_dbm", "l0_db", "n_los", "n_nlos", "wall_db", "glass_db", "sigma2_los", "sigma2_nlos", "gamma_dbm",
    }
    with pytest.raises(ScenarioError):
        SignalParams(sigma2_los=float("nan"))
