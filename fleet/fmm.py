"""Fast Marching (paper Sect. 4.1, eq. 2) through scikit-fmm, wrapped once, and path
extraction by descending the travel-time field.

scikit-fmm's oddities are normalised here and nowhere else:
- the source is the zero contour of ``phi``; we make it a circle of radius ``r0`` (about
  three cells, less next to a wall) around the exact source point, set the cells inside
  to their exact time and add ``r0 / F(source)`` outside, so that the field is the
  travel time from the point itself, not from a contour half a cell away;
- walls are passed as a mask; unreachable cells come back masked with garbage under the
  mask: we return ``inf`` there.

Paths are descended in continuous coordinates along the interpolated gradient and never
enter a wall cell: a step whose segment would touch a wall cell is replaced by a step to
the best free 8-neighbour (no corner cutting), and :func:`segment_clear` checks every
segment cell by cell.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np
import skfmm

from .errors import NoPathError
from .grid import Grid, Point

__all__ = ["travel_time_field", "descend", "path_length", "segment_clear", "segment_cells", "simplify_path", "count_fmm_calls"]

_calls = [0]
SOURCE_RADIUS_CELLS = 3.0


def count_fmm_calls() -> int:
    """How many scikit-fmm solves this process has run (for benchmarks)."""
    return _calls[0]


def travel_time_field(grid: Grid, source: Point, speed: np.ndarray | float = 1.0, blocked: np.ndarray | None = None,
                      limit: float = 0.0) -> np.ndarray:
    """Travel time [s] (or distance [m] at unit speed) from ``source`` (2,) [m] to every cell.

    speed: (ny, nx) float > 0 [m/s] or a scalar. blocked: extra (ny, nx) bool cells to
    treat as walls (other robots, for CA-FMM). Wall and unreachable cells are ``inf``.
    limit: when > 0 [s], the march stops there (scikit-fmm's narrow band): cells
    whose time is below ``limit`` hold exactly the values of a full solve (Fast
    Marching accepts cells in order of time), the rest are ``inf``.
    """
    ny, nx = grid.shape
    r = grid.resolution
    src = np.asarray(source, dtype=float)
    walls = grid.walls if blocked is None else (grid.walls | blocked)
    si, sj = grid.cell_of(src)
    if not (0 <= si < ny and 0 <= sj < nx) or walls[si, sj]:
        raise NoPathError(f"source ({src[0]:g}, {src[1]:g}) is outside the map or inside a wall")
    cx = grid.origin[0] + (np.arange(nx) + 0.5) * r
    cy = grid.origin[1] + (np.arange(ny) + 0.5) * r
    d = np.hypot(cx[None, :] - src[0], cy[:, None] - src[1])
    # Source disc: about three cells (scikit-fmm's start is then accurate to ~1 %,
    # measured), but never reaching a wall cell, so the start never leaks across one.
    w = int(SOURCE_RADIUS_CELLS) + 2
    win = (slice(max(si - w, 0), si + w + 1), slice(max(sj - w, 0), sj + w + 1))
    dw = d[win][walls[win]]
    r0 = SOURCE_RADIUS_CELLS * r
    if dw.size:
        r0 = float(np.clip(dw.min() - 0.25 * r, 0.4 * r, r0))
    # The disc must hold the source's own cell centre, or there is no zero contour.
    r0 = max(r0, float(d[si, sj]) + 1e-9 * r)
    phi = d - r0
    if np.isscalar(speed):
        F = np.full((ny, nx), speed, dtype=float)
    else:
        F = np.asarray(speed, dtype=float)
    f_src = float(F[si, sj])
    mask = walls.copy()
    inner = phi <= 0
    # The source disc must not be cut by a wall mask, or scikit-fmm sees no contour.
    mask[inner & walls] = True
    phi_m = np.ma.MaskedArray(phi, mask)
    _calls[0] += 1
    try:
        T = skfmm.travel_time(phi_m, F, dx=r, order=2, narrow=float(limit))
    except ValueError as e:  # scikit-fmm's own complaints (no zero contour, ...)
        raise NoPathError(f"no travel-time field from ({src[0]:g}, {src[1]:g}): {e}") from None
    out = np.full((ny, nx), np.inf)
    if isinstance(T, np.ma.MaskedArray):
        good = ~np.ma.getmaskarray(T)
        out[good] = np.asarray(T.data)[good] + r0 / f_src
    else:
        out[:] = np.asarray(T) + r0 / f_src
    out[inner & ~walls] = d[inner & ~walls] / f_src
    out[walls] = np.inf
    return out


def segment_cells(grid: Grid, p: Point, q: Point) -> Iterator[tuple[int, int]]:
    """Cells (i, j) a segment p -> q [m] touches, exact (Amanatides-Woo), corners included."""
    r = grid.resolution
    x0 = (p[0] - grid.origin[0]) / r
    y0 = (p[1] - grid.origin[1]) / r
    x1 = (q[0] - grid.origin[0]) / r
    y1 = (q[1] - grid.origin[1]) / r
    i, j = int(math.floor(y0)), int(math.floor(x0))
    iend, jend = int(math.floor(y1)), int(math.floor(x1))
    dx, dy = x1 - x0, y1 - y0
    sj = 1 if dx > 0 else -1
    si = 1 if dy > 0 else -1
    tdx = abs(1.0 / dx) if dx != 0 else math.inf
    tdy = abs(1.0 / dy) if dy != 0 else math.inf
    tmx = ((j + 1 - x0) if dx > 0 else (x0 - j)) * tdx if dx != 0 else math.inf
    tmy = ((i + 1 - y0) if dy > 0 else (y0 - i)) * tdy if dy != 0 else math.inf
    yield i, j
    n = abs(iend - i) + abs(jend - j)
    for _ in range(n + 2):
        if i == iend and j == jend:
            return
        if abs(tmx - tmy) < 1e-12:
            # Through a corner exactly: both side cells count as touched.
            yield i + si, j
            yield i, j + sj
            i += si
            j += sj
            tmx += tdx
            tmy += tdy
        elif tmx < tmy:
            j += sj
            tmx += tdx
        else:
            i += si
            tmy += tdy
        if min(tmx, tmy) > 1.0 + 1e-12 and (i, j) != (iend, jend):
            yield i, j
            return
        yield i, j


def segment_clear(grid: Grid, p: Point, q: Point, walls: np.ndarray | None = None) -> bool:
    """True when the segment p -> q touches no wall cell and stays inside the map."""
    walls = grid.walls if walls is None else walls
    ny, nx = walls.shape
    for i, j in segment_cells(grid, p, q):
        if not (0 <= i < ny and 0 <= j < nx) or walls[i, j]:
            return False
    return True


def path_length(path: np.ndarray) -> float:
    """Length [m] of a polyline (K, 2)."""
    path = np.asarray(path, dtype=float)
    if len(path) < 2:
        return 0.0
    return float(np.hypot(*np.diff(path, axis=0).T).sum())


def _cropped_gradient(T: np.ndarray, res: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_gradient` computed only on the box of finite cells plus one cell (a
    narrow-band field is mostly inf): a cell's gradient reads only its 4 neighbours,
    so the values are those of the whole array; zero elsewhere, as there."""
    rows = np.flatnonzero(np.isfinite(T).any(axis=1))
    gx = np.zeros(T.shape)
    gy = np.zeros(T.shape)
    if rows.size == 0:
        return gx, gy
    cols = np.flatnonzero(np.isfinite(T[rows[0] : rows[-1] + 1]).any(axis=0))
    box = (slice(max(rows[0] - 1, 0), rows[-1] + 2), slice(max(cols[0] - 1, 0), cols[-1] + 2))
    gx[box], gy[box] = _gradient(T[box], res)
    return gx, gy


def _gradient(T: np.ndarray, res: float) -> tuple[np.ndarray, np.ndarray]:
    """Gradient of T with one-sided differences next to inf cells (walls, unreachable)."""
    fin = np.isfinite(T)
    Tz = np.where(fin, T, 0.0)
    g = []
    for axis in (1, 0):
        fwd_ok = np.zeros_like(fin)
        bwd_ok = np.zeros_like(fin)
        fwd = np.zeros_like(Tz)
        bwd = np.zeros_like(Tz)
        sl_a = [slice(None)] * 2
        sl_b = [slice(None)] * 2
        sl_a[axis] = slice(0, -1)
        sl_b[axis] = slice(1, None)
        sa, sb = tuple(sl_a), tuple(sl_b)
        diff = (Tz[sb] - Tz[sa]) / res
        ok = fin[sa] & fin[sb]
        fwd[sa] = diff
        fwd_ok[sa] = ok
        bwd[sb] = diff
        bwd_ok[sb] = ok
        both = fwd_ok & bwd_ok
        gg = np.where(both, 0.5 * (fwd + bwd), np.where(fwd_ok, fwd, np.where(bwd_ok, bwd, 0.0)))
        g.append(np.where(fin, gg, 0.0))
    return g[0], g[1]


_NEIGH = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def descend(grid: Grid, T: np.ndarray, start: Point, source: Point, walls: np.ndarray | None = None, step: float | None = None) -> np.ndarray:
    """Path (K, 2) [m] from ``start`` down the travel-time field ``T`` to ``source``.

    ``T`` comes from :func:`travel_time_field` with the same ``source``; ``walls`` are the
    cells the path must avoid (defaults to the grid's walls). The first row is ``start``,
    the last ``source``. Raises :class:`NoPathError` when ``start`` is unreachable.

    Each step follows the interpolated gradient (:func:`_descent_steps`); where that
    climbs or hits a wall, it moves to the lowest neighbouring cell's centre instead.
    """
    walls = grid.walls if walls is None else walls
    ny, nx = T.shape
    r = grid.resolution
    ox, oy = grid.origin
    h = 0.5 * r if step is None else step
    start = np.asarray(start, dtype=float)
    source = np.asarray(source, dtype=float)
    si, sj = grid.cell_of(start)
    if not (0 <= si < ny and 0 <= sj < nx) or not np.isfinite(T[si, sj]):
        raise NoPathError(f"no path from ({start[0]:g}, {start[1]:g}) to ({source[0]:g}, {source[1]:g})")
    cell, clear, gradient_step, lowest_neighbour = _descent_steps(grid, T, walls, h)
    x, y = float(start[0]), float(start[1])
    tx, ty = float(source[0]), float(source[1])
    pts = [(x, y)]
    budget = 50 * (nx + ny) + 100  # a descent never needs more steps than this
    end_radius = max(1.5 * h, 0.75 * r)
    ci, cj = cell(x, y)
    for _ in range(budget):
        if math.hypot(x - tx, y - ty) <= end_radius and clear(x, y, tx, ty):
            if (x, y) != (tx, ty):
                pts.append((tx, ty))
            return np.asarray(pts)
        moved = gradient_step(x, y, ci, cj)
        if moved is not None:
            x, y, ci, cj = moved
        else:
            best = lowest_neighbour(ci, cj)
            if best is None:
                # At the source cell (local minimum): go straight in if clear.
                if clear(x, y, tx, ty):
                    pts.append((tx, ty))
                    return np.asarray(pts)
                raise NoPathError(f"path descent stuck at ({x:.2f}, {y:.2f}) towards ({tx:g}, {ty:g})")
            ci, cj = best
            x = ox + (cj + 0.5) * r
            y = oy + (ci + 0.5) * r
        pts.append((x, y))
    raise NoPathError(f"path descent from ({start[0]:g}, {start[1]:g}) to ({tx:g}, {ty:g}) did not converge")


_Cell = Callable[[float, float], tuple[int, int]]
_Clear = Callable[[float, float, float, float], bool]
_GradientStep = Callable[[float, float, int, int], "tuple[float, float, int, int] | None"]
_LowestNeighbour = Callable[[int, int], "tuple[int, int] | None"]


def _descent_steps(grid: Grid, T: np.ndarray, walls: np.ndarray, h: float) -> tuple[_Cell, _Clear, _GradientStep, _LowestNeighbour]:
    """The steps of :func:`descend` over one field ``T`` (closures over flat views of
    ``T``, its gradient and ``walls``: scalar reads from Python, no array conversions):

    - ``cell(x, y)``: the (i, j) cell of a point;
    - ``clear(ax, ay, bx, by)``: the segment crosses no wall cell and stays on the grid;
    - ``gradient_step(x, y, ci, cj)``: a step of ``h`` [m] down the interpolated
      gradient (next to a wall, slid along it), as (x, y, i, j); None if every try
      climbs or is blocked;
    - ``lowest_neighbour(ci, cj)``: the 8-neighbour with the lowest T below the cell's
      (no diagonal past a wall corner), or None at a local minimum.
    """
    ny, nx = T.shape
    r = grid.resolution
    ox, oy = grid.origin
    gx, gy = _cropped_gradient(T, r)
    Tf = np.ascontiguousarray(T, dtype=np.float64).ravel().data
    gxf = np.ascontiguousarray(gx, dtype=np.float64).ravel().data
    gyf = np.ascontiguousarray(gy, dtype=np.float64).ravel().data
    wf = np.ascontiguousarray(walls, dtype=np.uint8).ravel().data

    def cell(xx: float, yy: float) -> tuple[int, int]:
        return int(math.floor((yy - oy) / r)), int(math.floor((xx - ox) / r))

    def interp_grad(xx: float, yy: float) -> tuple[float, float]:
        fx = (xx - ox) / r - 0.5
        fy = (yy - oy) / r - 0.5
        j0 = int(math.floor(fx))
        i0 = int(math.floor(fy))
        ax = fx - j0
        ay = fy - i0
        sx = sy = wsum = 0.0
        for di, dj, w in ((0, 0, (1 - ax) * (1 - ay)), (0, 1, ax * (1 - ay)), (1, 0, (1 - ax) * ay), (1, 1, ax * ay)):
            ii, jj = i0 + di, j0 + dj
            if 0 <= ii < ny and 0 <= jj < nx and not wf[ii * nx + jj] and Tf[ii * nx + jj] != math.inf:
                sx += w * gxf[ii * nx + jj]
                sy += w * gyf[ii * nx + jj]
                wsum += w
        if wsum <= 0:
            return 0.0, 0.0
        return sx / wsum, sy / wsum

    def clear(ax_: float, ay_: float, bx_: float, by_: float) -> bool:
        i0, j0 = int(math.floor((ay_ - oy) / r)), int(math.floor((ax_ - ox) / r))
        if (i0, j0) == (int(math.floor((by_ - oy) / r)), int(math.floor((bx_ - ox) / r))):
            # Both ends in one cell: that cell is all segment_cells would walk.
            return 0 <= i0 < ny and 0 <= j0 < nx and not wf[i0 * nx + j0]
        for ii, jj in segment_cells(grid, (ax_, ay_), (bx_, by_)):
            if not (0 <= ii < ny and 0 <= jj < nx) or wf[ii * nx + jj]:
                return False
        return True

    def gradient_step(x: float, y: float, ci: int, cj: int) -> tuple[float, float, int, int] | None:
        gxv, gyv = interp_grad(x, y)
        gn = math.hypot(gxv, gyv)
        if gn <= 1e-12:
            return None
        ux, uy = -gxv / gn, -gyv / gn
        # The gradient step; next to a wall, the step slid along it (its component
        # along each axis), so that the path hugs the wall instead of zig-zagging.
        tries = [(ux, uy)]
        if abs(ux) > 1e-6 and abs(uy) > 1e-6:
            tries += sorted([(math.copysign(1.0, ux), 0.0), (0.0, math.copysign(1.0, uy))], key=lambda v: -abs(v[0] * ux + v[1] * uy))
        for vx, vy in tries:
            nxp = x + h * vx
            nyp = y + h * vy
            ni, nj = cell(nxp, nyp)
            # Accept only if not climbing: T at the new cell no higher than here.
            if 0 <= ni < ny and 0 <= nj < nx and Tf[ni * nx + nj] <= Tf[ci * nx + cj] + 1e-9 and clear(x, y, nxp, nyp):
                return nxp, nyp, ni, nj
        return None

    def lowest_neighbour(ci: int, cj: int) -> tuple[int, int] | None:
        return _lowest_neighbour(Tf, wf, ny, nx, ci, cj)

    return cell, clear, gradient_step, lowest_neighbour


def _lowest_neighbour(Tf: memoryview, wf: memoryview, ny: int, nx: int, ci: int, cj: int) -> tuple[int, int] | None:
    """The 8-neighbour of cell (ci, cj) with the lowest T below its own, on the flat
    views of T and the walls of a (ny, nx) grid; no diagonal past a wall corner."""
    best = None
    bt = Tf[ci * nx + cj]
    for di, dj in _NEIGH:
        ii, jj = ci + di, cj + dj
        if not (0 <= ii < ny and 0 <= jj < nx) or wf[ii * nx + jj]:
            continue
        if di and dj and (wf[(ci + di) * nx + cj] or wf[ci * nx + cj + dj]):
            continue
        if Tf[ii * nx + jj] < bt:
            bt = Tf[ii * nx + jj]
            best = (ii, jj)
    return best


def simplify_path(grid: Grid, path: np.ndarray, tol: float, walls: np.ndarray | None = None) -> np.ndarray:
    """Douglas-Peucker simplification that keeps every segment clear of walls.

    tol: maximum deviation [m] of a dropped point from its replacement segment.
    """
    walls = grid.walls if walls is None else walls
    path = np.asarray(path, dtype=float)
    n = len(path)
    if n <= 2:
        return path
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        a, b = stack.pop()
        if b <= a + 1:
            continue
        p, q = path[a], path[b]
        seg = q - p
        L = math.hypot(*seg)
        mid = path[a + 1 : b]
        if L == 0:
            dist = np.hypot(*(mid - p).T)
        else:
            dist = np.abs(seg[0] * (mid[:, 1] - p[1]) - seg[1] * (mid[:, 0] - p[0])) / L
        k = int(np.argmax(dist))
        if dist[k] > tol or not segment_clear(grid, p, q, walls):
            m = a + 1 + k
            keep[m] = True
            stack.append((a, m))
            stack.append((m, b))
    return path[keep]
