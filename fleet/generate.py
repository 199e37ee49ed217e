"""Random office floors resembling the paper's experimental setting (Fig. 6).

:func:`random_office` lays out a rectangular floor [m]: outer concrete walls on the map
boundary, a horizontal corridor across the middle (and, in about half the maps, a
vertical one crossing it), and on each side of the corridors blocks of rooms separated
by concrete walls. Every room has a door (a gap of 1.25-1.5 m in a wall) onto the
corridor or onto the room in front of it; some room fronts and partitions are glass,
and some floors have one or two open-plan areas. All free space is one connected
region. The base station sits in the corridor near the centre of the map; the goals
are random points in free space, clear of walls, spaced apart and reachable.

With the default :class:`~fleet.signal.SignalParams` the base station alone links to
only a minority of the goals (about a quarter on average, rarely over half), so relays
are needed.

Only ``numpy.random.default_rng(seed)`` is used: a seed always gives the same scenario.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from .errors import ScenarioError
from .fmm import travel_time_field
from .grid import Grid, Point, free_components
from .scenario import SCENARIO_VERSION, Scenario, build_grid, scenario_from_dict

__all__ = ["random_office", "LAYOUTS"]

LAYOUTS = ("office", "tree")

_SNAP = 0.25  # wall coordinates are multiples of this [m]
_GOAL_CLEARANCE = 0.75  # [m] from a goal to the centre of any wall cell
_GOAL_SPACING = 2.0  # [m] between goals, and from a goal to the base station
_LAYOUT_TRIES = 20
_GOAL_TRIES_PER_GOAL = 200

# Layout knobs, tuned so that the base station alone covers about a quarter of the
# goals (seeds 0..19 with 20 goals: mean 26 %, range 5-45 %).
_P_VERTICAL = 0.5  # a vertical corridor crossing the horizontal one
_P_FRONT_GLASS = 0.15  # a room's corridor front is glass
_P_DIVIDER_GLASS = 0.4  # a wall between two neighbouring rooms is glass
_P_SPLIT_GLASS = 0.25  # a wall between a front room and the room behind it is glass
_P_SIDE_DOOR = 0.5  # a back room next to the vertical corridor has a door onto it
_P_SPLIT2 = 0.5  # a deep room is split into three rooms in series
_P_SPLIT1 = 0.5  # ... into two (else it stays one deep room)
_ROOM_WIDTH = (5.0, 10.0)  # [m] range of room widths along the corridor
# ``office`` layout only:
_P_DIVIDER_DOOR = 0.6  # a wall between neighbouring rooms has a door (per room in series)
_P_SIDE_DOOR_OFFICE = 0.6  # a room next to a vertical corridor has a door onto it
_ROBOT_SPACING = 1.0  # [m] between robots' start positions at the entrance
_ENTRANCE_DEPTH = 3.0  # [m] from a crossing along the central passage to the entrance


def _snap(v: float) -> float:
    return round(round(v / _SNAP) * _SNAP, 2)


WallItem = tuple[float, float, float, float, str]  # x0, y0, x1, y1 [m], material
Box = tuple[float, float, float, float]  # x0, y0, x1, y1 [m]
ToWorld = Callable[[float, float], tuple[float, float]]


class _Walls:
    """Wall segments in world coordinates [m], each (x0, y0, x1, y1, material)."""

    def __init__(self) -> None:
        self.items: list[WallItem] = []

    def add(self, p: Point, q: Point, material: str = "concrete") -> None:
        x0, y0 = round(float(p[0]), 2), round(float(p[1]), 2)
        x1, y1 = round(float(q[0]), 2), round(float(q[1]), 2)
        if (x0, y0) != (x1, y1):
            self.items.append((x0, y0, x1, y1, material))

    def add_line(self, to_world: ToWorld, fixed: float, a: float, b: float, along_u: bool, doors: Iterable[tuple[float, float]], material: str) -> None:
        """A wall in block coordinates from a to b, at u = fixed or v = fixed, with
        door gaps [(start, end), ...] (sorted, inside (a, b))."""
        t = a
        for d0, d1 in doors:
            if d0 > t:
                self._add_block(to_world, fixed, t, d0, along_u, material)
            t = d1
        if b > t:
            self._add_block(to_world, fixed, t, b, along_u, material)

    def _add_block(self, to_world: ToWorld, fixed: float, s: float, e: float, along_u: bool, material: str) -> None:
        if along_u:
            self.add(to_world(s, fixed), to_world(e, fixed), material)
        else:
            self.add(to_world(fixed, s), to_world(fixed, e), material)


def _door(rng: np.random.Generator, a: float, b: float, extra: float) -> tuple[float, float]:
    """A door gap (start, end) [m] inside the wall stretch (a, b), clear of its ends.

    The gap is 1.25 or 1.5 m plus ``extra`` (> 0 on coarse grids, whose wall ends
    reach a whole cell past the segment ends)."""
    width = float(rng.choice([1.25, 1.5])) + extra
    lo, hi = a + 0.75, b - 0.75 - width
    start = _snap(rng.uniform(lo, hi)) if hi > lo else _snap((a + b - width) / 2.0)
    start = min(max(start, a + 0.5), b - 0.5 - width)
    return (round(start, 2), round(start + width, 2))


def _columns(rng: np.random.Generator, a: float, b: float) -> list[float]:
    """Room boundaries a = u0 < u1 < ... < un = b along a block (see _ROOM_WIDTH)."""
    lo, hi = _ROOM_WIDTH
    cuts = [a]
    while b - cuts[-1] >= hi + lo:
        cuts.append(_snap(cuts[-1] + rng.uniform(lo, hi)))
    rest = b - cuts[-1]
    if rest >= hi:
        cuts.append(_snap(cuts[-1] + rest / 2.0))
    cuts.append(b)
    return cuts


def _block(rng: np.random.Generator, walls: _Walls, u_a: float, u_b: float, y_corr: float, side: int, depth: float, open_plan: bool, side_corridor: str | None,
           extra: float, divider_door: float = 0.0, side_door: float = _P_SIDE_DOOR, front_side_door: bool = False) -> None:
    """Rooms between a corridor wall (v = 0, world y = y_corr) and the outer wall
    (v = depth), for u in [u_a, u_b]. ``side`` is +1 when the block lies above the
    corridor, -1 below. ``side_corridor`` ('a', 'b' or 'ab') marks the ends of the block
    that border a vertical corridor: their walls are emitted here, with doors (each
    room in series with probability ``side_door``; the front room too when
    ``front_side_door``). ``divider_door`` is the probability that a wall between two
    neighbouring rooms has a door at each room of the series (a second way out: the
    ``office`` layout's rooms with two doors). ``extra`` [m] widens every door (see
    :func:`_door`)."""

    def to_world(u: float, v: float) -> tuple[float, float]:
        return (u, y_corr + side * v)

    cuts = _columns(rng, u_a, u_b)
    n = len(cuts) - 1
    # Optionally merge 2-3 neighbouring columns into one open-plan area.
    merged = set()
    if open_plan and n >= 3:
        k = int(rng.integers(2, min(3, n - 1) + 1))
        first = int(rng.integers(0, n - k + 1))
        merged = set(range(first + 1, first + k))  # cut indices that disappear
    rooms = []  # (u0, u1, is_open)
    start = 0
    for c in range(1, n + 1):
        if c in merged:
            continue
        rooms.append((cuts[start], cuts[c], any(m in merged for m in range(start + 1, c))))
        start = c
    side_corridor = side_corridor or ""
    side_rooms: dict[str, list[tuple[float, float]]] = {}  # end -> (v0, v1) of the rooms in series that touch it
    for r, (u0, u1, is_open) in enumerate(rooms):
        # Corridor front with one door (two for an open-plan area).
        if is_open:
            mid = _snap((u0 + u1) / 2.0)
            doors = [_door(rng, u0, mid, extra), _door(rng, mid, u1, extra)]
            front = "glass" if rng.random() < 0.5 else "concrete"
        else:
            doors = [_door(rng, u0, u1, extra)]
            front = "glass" if rng.random() < _P_FRONT_GLASS else "concrete"
        walls.add_line(to_world, 0.0, u0, u1, True, doors, front)
        # Rooms in series away from the corridor, each with a door into the one before.
        splits = [0.0]
        if not is_open:
            x = rng.random()
            nsplit = 2 if depth >= 18.0 and x < _P_SPLIT2 else (1 if depth >= 9.0 and x < _P_SPLIT2 + _P_SPLIT1 else 0)
            if nsplit == 1:
                splits.append(_snap(depth * rng.uniform(0.3, 0.6)))
            elif nsplit == 2:
                v1 = _snap(depth * rng.uniform(0.25, 0.4))
                splits += [v1, _snap(v1 + (depth - v1) * rng.uniform(0.4, 0.6))]
            for v in splits[1:]:
                mat = "glass" if rng.random() < _P_SPLIT_GLASS else "concrete"
                walls.add_line(to_world, v, u0, u1, True, [_door(rng, u0, u1, extra)], mat)
        splits.append(depth)
        series = [(splits[k], splits[k + 1]) for k in range(len(splits) - 1)]
        for end, last in (("a", 0), ("b", len(rooms) - 1)):
            if end in side_corridor and r == last:
                side_rooms[end] = series
        # Wall to the next room (full depth).
        if r < len(rooms) - 1:
            mat = "glass" if rng.random() < _P_DIVIDER_GLASS else "concrete"
            doors = []
            if divider_door > 0.0:
                doors = [_door(rng, v0, v1, extra) for v0, v1 in series if v1 - v0 >= 3.5 and rng.random() < divider_door]
            walls.add_line(to_world, u1, 0.0, depth, False, doors, mat)
    for end in ("a", "b"):
        if end not in side_corridor:
            continue
        u_side = u_a if end == "a" else u_b
        first = 0 if front_side_door else 1
        doors = [_door(rng, v0, v1, extra) for k, (v0, v1) in enumerate(side_rooms.get(end, [])) if k >= first and rng.random() < side_door]
        walls.add_line(to_world, u_side, 0.0, depth, False, doors, "concrete")


def _frame(rng: np.random.Generator, walls: _Walls, width: float, height: float, resolution: float) -> tuple[float, Box, float, float, tuple[float, float]]:
    """What both layouts start with: the outer walls and the horizontal corridor across
    the middle. Returns the door widening, the inner rectangle, the corridor's width,
    centre line and two sides."""
    # Doors wider on grids coarser than 0.25 m (kept so generated floors stay as they were;
    # the motion raster keeps a doorway open without it).
    extra = _snap(max(0.0, 2.0 * resolution - 0.5))
    inner = _outer(walls, width, height, resolution)
    cw = float(rng.choice([2.5, 3.0, 3.5]))
    cy = _snap(height / 2.0 + rng.uniform(-0.05, 0.05) * height)
    return extra, inner, cw, cy, (round(cy - cw / 2.0, 2), round(cy + cw / 2.0, 2))


def _layout_tree(rng: np.random.Generator, width: float, height: float, resolution: float) -> tuple[list[WallItem], tuple[float, float]]:
    """Walls and base station of one ``tree`` floor (the layout before ``office``)."""
    walls = _Walls()
    extra, (x0, y0, x1, y1), cw, cy, (ylo, yhi) = _frame(rng, walls, width, height, resolution)
    vertical = rng.random() < _P_VERTICAL
    if vertical:
        vw = float(rng.choice([2.5, 3.0]))
        cx = _snap(width / 2.0 + rng.uniform(-0.08, 0.08) * width)
        xlo, xhi = round(cx - vw / 2.0, 2), round(cx + vw / 2.0, 2)
        spans: list[tuple[float, float, str | None]] = [(x0, xlo, "b"), (xhi, x1, "a")]
    else:
        cx = _snap(width / 2.0 + rng.uniform(-0.04, 0.04) * width)
        spans = [(x0, x1, None)]
    blocks = [(ua, ub, sc, yc, side, d) for (ua, ub, sc) in spans
              for (yc, side, d) in ((ylo, -1, ylo - y0), (yhi, +1, y1 - yhi))]
    n_open = int(rng.integers(0, 3))
    open_blocks = set(rng.choice(len(blocks), size=n_open, replace=False).tolist()) if n_open else set()
    for b, (ua, ub, sc, yc, side, d) in enumerate(blocks):
        _block(rng, walls, ua, ub, yc, side, d, b in open_blocks, sc, extra)
    _ensure_glass(rng, walls)
    base = (round(cx, 2), round(cy, 2))
    return walls.items, base


def _ensure_glass(rng: np.random.Generator, walls: _Walls) -> None:
    """Keep at least one glass partition on every floor: turn a room divider to glass."""
    if not any(m == "glass" for *_, m in walls.items):
        dividers = [k for k, (ax, ay, bx, by, m) in enumerate(walls.items[4:], start=4) if ax == bx and m == "concrete"]
        if dividers:
            k = dividers[int(rng.integers(len(dividers)))]
            walls.items[k] = walls.items[k][:4] + ("glass",)


def _outer(walls: _Walls, width: float, height: float, resolution: float) -> Box:
    """Outer walls one cell in from the boundary (they cover the boundary cells, so no
    free strip is left outside them); returns the inner rectangle."""
    inset = round(resolution, 2)
    x0, y0, x1, y1 = inset, inset, round(width - inset, 2), round(height - inset, 2)
    for p, q in (((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))):
        walls.add(p, q, "concrete")
    return x0, y0, x1, y1


def _layout_office(rng: np.random.Generator, width: float, height: float, resolution: float) -> tuple[list[WallItem], tuple[float, float], tuple[float, float]]:
    """Walls, base station and robot entrance of one ``office`` floor.

    A central passage (a horizontal corridor across the middle) crossed by two vertical
    corridors at about a third and two thirds of the width, so a wall across the
    central passage (the paper's Fig. 7 obstacle) leaves ways round. The six blocks
    between the corridors hold rooms with two doors (one onto a corridor, one onto a
    neighbouring room or the vertical corridor) or, for one to three of them, open-plan
    areas. The base station stands in the central passage at the middle of the floor;
    the robots start at an entrance in the central passage beyond one crossing.
    """
    walls = _Walls()
    extra, (x0, y0, x1, y1), cw, cy, (ylo, yhi) = _frame(rng, walls, width, height, resolution)
    vw = float(rng.choice([2.5, 3.0]))
    xs = [_snap(width * f + rng.uniform(-0.04, 0.04) * width) for f in (1.0 / 3.0, 2.0 / 3.0)]
    (xa_lo, xa_hi), (xb_lo, xb_hi) = [(round(x - vw / 2.0, 2), round(x + vw / 2.0, 2)) for x in xs]
    spans = [(x0, xa_lo, "b"), (xa_hi, xb_lo, "ab"), (xb_hi, x1, "a")]
    blocks = [(ua, ub, sc, yc, side, d) for (ua, ub, sc) in spans
              for (yc, side, d) in ((ylo, -1, ylo - y0), (yhi, +1, y1 - yhi))]
    n_open = int(rng.integers(1, 4))
    open_blocks = set(rng.choice(len(blocks), size=n_open, replace=False).tolist())
    for b, (ua, ub, sc, yc, side, d) in enumerate(blocks):
        _block(rng, walls, ua, ub, yc, side, d, b in open_blocks, sc, extra,
               divider_door=_P_DIVIDER_DOOR, side_door=_P_SIDE_DOOR_OFFICE, front_side_door=True)
    _ensure_glass(rng, walls)
    base = (_snap((xa_hi + xb_lo) / 2.0), cy)
    # The entrance: the central passage just beyond one of its crossings, on the far
    # side from the base station (the stairs and lifts of the floor, where the team is
    # brought in: in sight of the base station down the passage).
    west = rng.random() < 0.5
    door = (round(xa_lo - _ENTRANCE_DEPTH, 2) if west else round(xb_hi + _ENTRANCE_DEPTH, 2), cy)
    return walls.items, base, door


def _entrance_robots(grid: Grid, door: Point, n: int) -> list[tuple[float, float]]:
    """Start positions of ``n`` robots at the entrance ``door`` of an ``office`` floor:
    the free points of a ``_ROBOT_SPACING`` lattice, clear of walls, nearest to it along
    free space."""
    from scipy import ndimage

    door = np.asarray(door, dtype=float)
    xc = float(door[0])
    r = grid.resolution
    clear = ndimage.distance_transform_edt(~grid.walls) * r - r * math.sqrt(0.5)
    T = travel_time_field(grid, door, 1.0)
    k = max(int(round(_ROBOT_SPACING / r)), 1)
    ox = int(round((xc - grid.origin[0]) / r - 0.5)) % k
    ii, jj = np.mgrid[0 : grid.shape[0] : k, ox : grid.shape[1] : k]
    ok = (clear[ii, jj] >= 0.5) & np.isfinite(T[ii, jj])
    pts = np.round(grid.center_of(ii[ok], jj[ok]), 2)
    d = T[ii[ok], jj[ok]]
    order = np.lexsort((pts[:, 0], pts[:, 1], np.round(d, 6)))[:n]
    return [(float(x), float(y)) for x, y in pts[order]]


def _map_dict(items: list[WallItem], width: float, height: float, resolution: float) -> dict[str, Any]:
    wl: list[list[list[float]] | dict[str, Any]] = []
    for ax, ay, bx, by, m in items:
        if m == "concrete":
            wl.append([[ax, ay], [bx, by]])
        else:
            wl.append({"from": [ax, ay], "to": [bx, by], "material": m})
    return {"width": float(width), "height": float(height), "resolution": float(resolution), "walls": wl}


def _place_goals(rng: np.random.Generator, grid: Grid, avoid: Sequence[Point], n_goals: int) -> list[tuple[float, float]]:
    """Goals in the base station's free region, ``_GOAL_SPACING`` from each other and
    from the points ``avoid`` (the base station first, then the robots' starts)."""
    from scipy import ndimage

    free = ~grid.walls
    labels = free_components(grid)
    base = avoid[0]
    bi, bj = grid.cell_of(base)
    region = labels == labels[bi, bj]
    # Distance from a cell centre to the nearest wall-cell centre [m]; any point of the
    # cell is then at least that minus half a cell diagonal away from it.
    clearance = ndimage.distance_transform_edt(free) * grid.resolution - grid.resolution * math.sqrt(0.5)
    ok = region & (clearance >= _GOAL_CLEARANCE)
    cand_i, cand_j = np.nonzero(ok)
    max_tries = _GOAL_TRIES_PER_GOAL * n_goals
    if cand_i.size == 0:
        raise ScenarioError(f"random_office: no free space at least {_GOAL_CLEARANCE} m from walls for goals")
    # The first rows are the points to avoid; goals follow. Each try is one candidate point.
    n_avoid = len(avoid)
    pts = np.empty((n_goals + n_avoid, 2))
    pts[:n_avoid] = avoid
    count = n_avoid - 1
    tries = 0
    r = grid.resolution
    ox, oy = grid.origin
    while count - n_avoid + 1 < n_goals and tries < max_tries:
        batch = min(max(4 * (n_goals - count + n_avoid - 1), 16), max_tries - tries)
        k = rng.integers(0, cand_i.size, size=batch)
        jit = rng.uniform(0.05, 0.95, size=(batch, 2))
        xs = np.round(ox + (cand_j[k] + jit[:, 0]) * r, 2)
        ys = np.round(oy + (cand_i[k] + jit[:, 1]) * r, 2)
        ci, cj = grid.cell_of(np.stack([xs, ys], axis=1))
        good = ok[ci, cj]  # rounding may move a point into an unsuitable neighbour cell
        for x, y, g in zip(xs.tolist(), ys.tolist(), good.tolist()):
            tries += 1
            if not g:
                continue
            near = pts[: count + 1]
            if np.min((near[:, 0] - x) ** 2 + (near[:, 1] - y) ** 2) < _GOAL_SPACING**2:
                continue
            count += 1
            pts[count] = (x, y)
            if count - n_avoid + 1 == n_goals:
                break
    if count - n_avoid + 1 < n_goals:
        raise ScenarioError(
            f"random_office: the free space holds only {count - n_avoid + 1} of {n_goals} goals "
            f"{_GOAL_SPACING} m apart (gave up after {max_tries} tries)"
        )
    return [(float(x), float(y)) for x, y in pts[n_avoid:]]


def _check_office_args(n_goals: int, seed: int, width: float, height: float, resolution: float, layout: str, n_robots: int | None) -> None:
    """Raise ScenarioError naming the first bad argument of :func:`random_office` (its
    arguments as the caller gave them, of any type)."""
    if isinstance(n_goals, bool) or not isinstance(n_goals, (int, np.integer)) or n_goals < 1:
        raise ScenarioError(f"random_office: n_goals must be an integer >= 1, got {n_goals!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ScenarioError(f"random_office: seed must be an integer >= 0, got {seed!r}")
    for key, v in (("width", width), ("height", height), ("resolution", resolution)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise ScenarioError(f"random_office: {key} must be a finite number, got {v!r}")
    if width < 20.0 or height < 20.0:
        raise ScenarioError(f"random_office: the map must be at least 20 x 20 m, got {width} x {height} m")
    if not 0.0 < resolution <= 0.5:
        raise ScenarioError(f"random_office: resolution must be in (0, 0.5] m, got {resolution}")
    if layout not in LAYOUTS:
        raise ScenarioError(f"random_office: unknown layout {layout!r} (known: {', '.join(LAYOUTS)})")
    if n_robots is not None and (isinstance(n_robots, bool) or not isinstance(n_robots, (int, np.integer)) or n_robots < 1):
        raise ScenarioError(f"random_office: n_robots must be an integer >= 1, got {n_robots!r}")
    if n_robots is not None and n_robots > int(n_goals):
        raise ScenarioError(f"random_office: n_robots must be at most n_goals ({int(n_goals)}; one start position per goal), got {n_robots}")


def _connected_floor(rng: np.random.Generator, layout: str, name: str, width: float, height: float,
                     resolution: float) -> tuple[dict[str, Any], Grid, tuple[float, float], tuple[float, float] | None]:
    """(scenario mapping with the base station as its one goal, its grid, base station,
    entrance or None): the first of ``_LAYOUT_TRIES`` drawn floors whose free space is one
    component holding the base station."""
    entrance = None
    for _ in range(_LAYOUT_TRIES):
        if layout == "office":
            items, base, entrance = _layout_office(rng, float(width), float(height), float(resolution))
        else:
            items, base = _layout_tree(rng, float(width), float(height), float(resolution))
        mp = _map_dict(items, width, height, resolution)
        d = {"version": SCENARIO_VERSION, "name": name, "map": mp, "base_station": list(base), "goals": [list(base)]}
        grid = build_grid(scenario_from_dict(d, check=False).map)
        labels = free_components(grid)
        if labels.max() == 1 and grid.is_free(base):
            break
    else:
        raise ScenarioError(
            f"random_office: no connected layout of a {width} x {height} m floor at {resolution} m "
            f"in {_LAYOUT_TRIES} tries"
        )
    return d, grid, base, entrance


def random_office(
    n_goals: int,
    seed: int,
    *,
    width: float = 70.0,
    height: float = 50.0,
    resolution: float = 0.25,
    name: str | None = None,
    layout: str = "office",
    n_robots: int | None = None,
) -> Scenario:
    """A random office floor scenario with ``n_goals`` goals.

    width, height: map size [m] (at least 20 x 20); resolution: cell size [m]
    (0 < resolution <= 0.5); layout: one of :data:`LAYOUTS` (see the module docstring).
    The base station is in the corridor near the map centre; goals are at least 0.75 m
    from any wall cell, 2 m from each other, from the base station and from the robots'
    start positions, and reachable from it. ``office``: one robot per goal, listed, at
    the entrance; ``tree``: robots not listed (one per goal at the base station). Signal
    parameters are the defaults. Coordinates are multiples of 0.01 m.

    n_robots: the team size (default: one robot per goal). The floor and the goals are
    those of the full team (same seed, same goals); the team is its first ``n_robots``
    start positions (``office``: the first at the entrance; ``tree``: listed, at the
    base station); at most ``n_goals``.

    The scenario is built as a mapping and validated by
    :func:`~fleet.scenario.scenario_from_dict`, exactly like a file, so
    ``scenario_to_dict`` of the result reproduces it. Raises
    :class:`~fleet.errors.ScenarioError` for ``n_goals < 1``, bad sizes, or when the
    free space cannot hold the goals.
    """
    _check_office_args(n_goals, seed, width, height, resolution, layout, n_robots)
    n_goals = int(n_goals)
    if name is None:
        name = f"{layout}-s{int(seed)}-g{n_goals}"
    rng = np.random.default_rng(int(seed))
    d, grid, base, entrance = _connected_floor(rng, layout, name, width, height, resolution)
    robots: list[tuple[float, float]] = []
    if entrance is not None:
        robots = _entrance_robots(grid, entrance, n_goals)
        if len(robots) < n_goals:
            raise ScenarioError(f"random_office: the floor holds only {len(robots)} of {n_goals} robots {_ROBOT_SPACING} m apart")
    goals = _place_goals(rng, grid, [base, *robots], n_goals)
    d["goals"] = [[x, y] for x, y in goals]
    if n_robots is not None:
        robots = (robots or [(float(base[0]), float(base[1]))] * n_goals)[: int(n_robots)]
    if robots:
        d["robots"] = [[x, y] for x, y in robots]
    return scenario_from_dict(d)
