"""Fast Marching wrapper and path extraction: accuracy, wall clearance, unreachable
targets, and the exact cell walk of segments."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.errors import NoPathError
from fleet.fmm import descend, path_length, segment_cells, segment_clear, simplify_path, travel_time_field
from fleet.generate import random_office
from fleet.grid import Grid, Material, free_components
from fleet.scenario import build_grid

RES = 0.25


def empty_grid(width=40.0, height=30.0, res=RES) -> Grid:
    return Grid(np.zeros((int(round(height / res)), int(round(width / res))), dtype=np.uint8), res)


def plan_path(grid, start, target, speed=1.0):
    T = travel_time_field(grid, target, speed)
    return simplify_path(grid, descend(grid, T, start, target), tol=0.25 * grid.resolution)


def dense_clear(grid: Grid, path: np.ndarray) -> bool:
    """Independent check: samples every resolution / 20 along each segment are all
    inside the map and in free cells."""
    step = grid.resolution / 20.0
    for a, b in zip(path[:-1], path[1:]):
        n = max(int(math.ceil(math.hypot(*(b - a)) / step)), 1)
        t = np.linspace(0.0, 1.0, n + 1)
        pts = a + (b - a) * t[:, None]
        if not grid.is_free(pts).all():
            return False
    return True


# ------------------------------------------------------------------ empty map


@pytest.mark.parametrize("src", [(20.0, 15.0), (3.3, 4.1), (37.05, 26.6)])
def test_travel_time_matches_euclid_in_empty_map(src):
    g = empty_grid()
    T = travel_time_field(g, src)
    assert T.shape == g.shape
    rng = np.random.default_rng(1)
    ii = rng.integers(0, g.shape[0], 3000)
    jj = rng.integers(0, g.shape[1], 3000)
    c = g.center_of(ii, jj)
    d = np.hypot(*(c - np.asarray(src)).T)
    far = d > 3.0
    assert far.sum() > 1000
    rel = np.abs(T[ii, jj][far] - d[far]) / d[far]
    assert rel.max() < 0.02, rel.max()
    # near the source too, the field is the distance from the point (no half-cell offset)
    near = (d > 0.5) & (d <= 3.0)
    # FMM is a first/second-order scheme: within 0.4 cell of the exact distance near the source
    assert np.abs(T[ii, jj][near] - d[near]).max() < 0.1


def test_travel_time_scales_with_speed():
    g = empty_grid()
    T1 = travel_time_field(g, (20.0, 15.0), 1.0)
    T2 = travel_time_field(g, (20.0, 15.0), 2.0)
    np.testing.assert_allclose(T2, T1 / 2.0, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_straight_path_in_empty_map(seed):
    g = empty_grid()
    rng = np.random.default_rng(seed)
    start = rng.uniform([1, 1], [39, 29])
    target = rng.uniform([1, 1], [39, 29])
    while math.hypot(*(target - start)) < 5.0:
        target = rng.uniform([1, 1], [39, 29])
    path = plan_path(g, start, target)
    np.testing.assert_array_equal(path[0], start)
    np.testing.assert_array_equal(path[-1], target)
    L = math.hypot(*(target - start))
    assert path_length(path) <= 1.01 * L
    assert path_length(path) >= L - 1e-9
    assert len(path) <= 6  # simplification leaves (nearly) a straight line


# ------------------------------------------------------------------ offices


@pytest.fixture(scope="module", params=[0, 5, 9])
def office_grid(request):
    scn = random_office(10, request.param)
    return scn, build_grid(scn.map)


def test_paths_never_touch_walls_in_offices(office_grid):
    scn, g = office_grid
    rng = np.random.default_rng(2)
    free = np.argwhere(~g.walls)
    labels = free_components(g)
    targets = [np.asarray(scn.base_station, float), scn.goal_array[0]]
    n_checked = 0
    for target in targets:
        T = travel_time_field(g, target)
        ti, tj = g.cell_of(target)
        for _ in range(12):
            i, j = free[rng.integers(len(free))]
            if labels[i, j] != labels[ti, tj]:
                continue
            start = g.center_of(i, j) + rng.uniform(-0.4, 0.4, 2) * g.resolution
            raw = descend(g, T, start, target)
            path = simplify_path(g, raw, tol=0.25 * g.resolution)
            for pth in (raw, path):
                np.testing.assert_array_equal(pth[0], start)
                np.testing.assert_array_equal(pth[-1], target)
                assert g.inside(pth).all()
                assert all(segment_clear(g, a, b) for a, b in zip(pth[:-1], pth[1:]))
                assert dense_clear(g, pth)
            # the path is no shorter than the straight line and not absurdly long
            assert path_length(path) >= math.hypot(*(target - start)) - 1e-9
            assert path_length(path) <= 1.15 * T[i, j] + 1.0
            n_checked += 1
    assert n_checked >= 15


# ------------------------------------------------------------------ unreachable


@pytest.fixture(scope="module")
def boxed():
    """Empty 30 x 20 m map with a closed concrete box around (22, 10)."""
    g = empty_grid(30.0, 20.0)
    box = [[[18.0, 6.0], [26.0, 6.0]], [[26.0, 6.0], [26.0, 14.0]], [[26.0, 14.0], [18.0, 14.0]], [[18.0, 14.0], [18.0, 6.0]]]
    return g.with_walls(np.asarray(box), np.full(4, Material.CONCRETE, np.uint8))


def test_field_is_inf_in_walls_and_enclosure(boxed):
    g = boxed
    T = travel_time_field(g, (5.0, 10.0))
    assert np.isinf(T[g.walls]).all()
    labels = free_components(g)
    inside = labels == labels[g.cell_of((22.0, 10.0))]
    assert inside.sum() > 500
    assert np.isinf(T[inside]).all()
    outside = ~g.walls & ~inside
    assert np.isfinite(T[outside]).all()
    assert not np.isnan(T).any()


def test_descend_to_enclosed_target_raises(boxed):
    g = boxed
    # field from a source inside the box: nothing outside reaches it
    T_in = travel_time_field(g, (22.0, 10.0))
    assert np.isinf(T_in[g.cell_of((5.0, 10.0))])
    with pytest.raises(NoPathError):
        descend(g, T_in, (5.0, 10.0), (22.0, 10.0))
    # and the other way round
    T_out = travel_time_field(g, (5.0, 10.0))
    with pytest.raises(NoPathError):
        descend(g, T_out, (22.0, 10.0), (5.0, 10.0))


def test_source_in_wall_raises(boxed):
    with pytest.raises(NoPathError):
        travel_time_field(boxed, (18.0, 10.0))
    with pytest.raises(NoPathError):
        travel_time_field(boxed, (-1.0, 10.0))


# ------------------------------------------------------------------ segment cells


def _brute_supercover(grid: Grid, p, q) -> set[tuple[int, int]]:
    """Cells whose closed square meets the segment p-q (Liang-Barsky clipping)."""
    r = grid.resolution
    x0, y0 = (p[0] - grid.origin[0]) / r, (p[1] - grid.origin[1]) / r
    x1, y1 = (q[0] - grid.origin[0]) / r, (q[1] - grid.origin[1]) / r
    out = set()
    for i in range(int(math.floor(min(y0, y1))) - 1, int(math.floor(max(y0, y1))) + 2):
        for j in range(int(math.floor(min(x0, x1))) - 1, int(math.floor(max(x0, x1))) + 2):
            t0, t1 = 0.0, 1.0
            ok = True
            for pk, qk in ((-(x1 - x0), x0 - j), (x1 - x0, j + 1 - x0), (-(y1 - y0), y0 - i), (y1 - y0, i + 1 - y0)):
                if pk == 0:
                    if qk < 0:
                        ok = False
                        break
                    continue
                t = qk / pk
                if pk < 0:
                    t0 = max(t0, t)
                else:
                    t1 = min(t1, t)
            if ok and t0 <= t1:
                out.add((i, j))
    return out


def test_segment_through_a_corner_includes_both_side_cells():
    g = Grid(np.zeros((10, 10), np.uint8), 1.0)
    cells = set(segment_cells(g, (0.5, 0.5), (2.5, 2.5)))
    assert {(0, 1), (1, 0), (1, 2), (2, 1)} <= cells
    assert cells == {(0, 0), (0, 1), (1, 0), (1, 1), (1, 2), (2, 1), (2, 2)}
    # anti-diagonal, through the corner at (3, 2)
    cells = set(segment_cells(g, (3.5, 1.5), (2.5, 2.5)))
    assert cells == {(1, 3), (1, 2), (2, 3), (2, 2)}
    # a wall in one side cell blocks the corner-cutting segment
    mat = np.zeros((10, 10), np.uint8)
    mat[0, 1] = Material.CONCRETE
    assert not segment_clear(g.with_material(mat), (0.5, 0.5), (1.5, 1.5))
    assert segment_clear(g, (0.5, 0.5), (1.5, 1.5))


@pytest.mark.parametrize("kind", ["any", "horizontal", "vertical", "tiny"])
def test_segment_cells_match_brute_force(kind):
    g = Grid(np.zeros((40, 40), np.uint8), 0.25, (-1.0, 2.0))
    rng = np.random.default_rng({"any": 0, "horizontal": 1, "vertical": 2, "tiny": 3}[kind])
    for _ in range(400):
        p = rng.uniform([0.0, 3.0], [8.0, 11.0])
        if kind == "any":
            q = p + rng.uniform(-1.5, 1.5, 2)
        elif kind == "horizontal":
            q = p + [rng.uniform(-1.5, 1.5), 0.0]
        elif kind == "vertical":
            q = p + [0.0, rng.uniform(-1.5, 1.5)]
        else:
            q = p + rng.uniform(-0.1, 0.1, 2)
        got = list(segment_cells(g, p, q))
        assert set(got) == _brute_supercover(g, p, q), (p, q)
        # the walk starts in p's cell and ends in q's cell
        assert got[0] == tuple(int(v) for v in g.cell_of(p))
        assert got[-1] == tuple(int(v) for v in g.cell_of(q))


# ------------------------------------------------------------------ narrow band


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_narrow_band_field_is_the_full_field_below_its_limit(seed):
    """A field marched to ``limit`` holds the full solve's values bit for bit where it
    is finite, covers every cell of the full field below the limit, and the descent
    from a start well inside the band gives the same path (what CA-FMM relies on)."""
    from fleet.fmm import _cropped_gradient, _gradient

    scn = random_office(10, seed)
    g = build_grid(scn.map)
    rng = np.random.default_rng(seed)
    speed = 1.0 + rng.random(g.shape)  # an uneven speed map, as CA-FMM's
    target = np.asarray(scn.goals[0], float)
    full = travel_time_field(g, target, speed)
    limit = float(np.nanpercentile(full[np.isfinite(full)], 30))
    band = travel_time_field(g, target, speed, limit=limit)
    fin = np.isfinite(band)
    assert 0 < fin.sum() < np.isfinite(full).sum()
    assert np.array_equal(band[fin], full[fin])
    assert fin[full < limit].all()
    for a, b in zip(_cropped_gradient(band, g.resolution), _gradient(band, g.resolution)):
        assert np.array_equal(a, b)
    inside = np.flatnonzero((full.ravel() < limit - 3.0) & (full.ravel() > 5.0))
    start = g.center_of(*np.unravel_index(inside[len(inside) // 2], g.shape))
    assert np.array_equal(descend(g, band, start, target), descend(g, full, start, target))
