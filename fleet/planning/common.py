"""Shared pieces of the planners: the problem and plan records, the cost of eq. 4, the
link graph, and the (communication-aware) trip planner of Alg. 1.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable, Collection, Iterable
from dataclasses import astuple, dataclass, field
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import NoPathError
from ..fmm import descend, path_length, simplify_path, travel_time_field
from ..grid import Grid, Material, Point, free_components
from ..signal import SignalParams, field_wall_counts, rss_field, rss_from_counts, wall_crossings

__all__ = [
    "point_key",
    "swept_sources",
    "PeerLeg",
    "peer_leg",
    "leg_coverage",
    "point_tuples",
    "Problem",
    "Leg",
    "RobotPlan",
    "Plan",
    "Planner",
    "FieldCache",
    "eq4_cost",
    "hungarian",
]

BLOCK_RADIUS = 0.5  # [m] disc around a standing robot that CA-FMM treats as an obstacle
UNREACHABLE = 1e12  # eq. 4 cost of a pair that no path joins
CA_GAIN = 1.0  # F_c = 1 + CA_GAIN * f: speed gain at full signal (eq. 3)
COVERAGE_CELL = 1.0  # [m] cell of the RSS fields that make CA-FMM's speed map
SWEEP_SPACING = 3.0  # [m] lattice on which teammates' trajectories are sampled as sources
_OFFERS = 64  # strongest fields a planner keeps for reuse (Maxima.offer), the latest
# CA-FMM's first narrow band [s] = LIMIT_STRETCH * straight line + LIMIT_SLACK (see ca_path);
# only speed, never the path, depends on these.
LIMIT_STRETCH = 1.0
LIMIT_SLACK = 5.0
LIMIT_MARGIN_CELLS = 8  # band kept beyond T(start): the descent's stencil reads <= 3 cells out
PLAIN_STRETCH = 1.5  # plain FMM's first band [m] = PLAIN_STRETCH * straight line + PLAIN_SLACK
PLAIN_SLACK = 10.0


def point_key(p: Point) -> tuple[float, float]:
    """A point as the caches key it: (x, y) [m] rounded to 1e-6 m."""
    return (round(float(p[0]), 6), round(float(p[1]), 6))


@dataclass(frozen=True, eq=False)
class Problem:
    """What a planner needs: pure arrays and parameters.

    base: (2,) [m]; goals: (G, 2) [m]; robots: (N, 2) start positions [m];
    speed [m/s], the same for all robots.
    """

    grid: Grid
    signal: SignalParams
    base: np.ndarray
    goals: np.ndarray
    robots: np.ndarray
    speed: float = 1.0


@dataclass
class Leg:
    """One move of a robot: wait where it is until ``depart``, then follow ``path``.

    path: (K, 2) [m], first row the robot's position, last its target.
    kind: 'visit' (``goal`` set) or 'relay' (a relay position, ``goal`` None).
    """

    path: np.ndarray
    depart: float
    kind: str
    goal: int | None = None
    # How the path was made, so that a robot agent can make the same path itself:
    # 'fmm' (shortest) or 'ca-fmm' over the coverage of ``sources`` around ``standing``.
    planner: str = "ca-fmm"
    sources: tuple[tuple[float, float], ...] = ()
    standing: tuple[tuple[float, float], ...] = ()
    # What a robot agent needs to find ``sources`` and ``standing`` itself, from the
    # paths its peers publish (:func:`leg_coverage`): the leg's place in the plan's
    # planning order (every leg of the plan, all robots, 0, 1, ...), and ``relays``:
    # None for "every teammate planned before" (CA-FMM), else the robots (plan
    # indices) whose trajectories relay the target (DP-FMM, DPA-FMM).
    priority: int = 0
    relays: tuple[int, ...] | None = None

    @property
    def length(self) -> float:
        return path_length(self.path)


@dataclass
class RobotPlan:
    start: np.ndarray
    legs: list[Leg] = field(default_factory=list)
    relay_at: np.ndarray | None = None

    @property
    def position(self) -> np.ndarray:
        return self.legs[-1].path[-1] if self.legs else self.start


@dataclass
class Plan:
    """A planner's answer. ``visits`` are derived from the legs by the simulator."""

    algorithm: str
    robots: list[RobotPlan]
    relays: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    tree_parent: list[int] = field(default_factory=list)
    tree_depth: list[int] = field(default_factory=list)
    unserved: tuple[int, ...] = ()
    diagnostics: dict[str, Any] = field(default_factory=dict)


def eq4_cost(grid: Grid, a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Eq. 4: c(x_i, x_j) = d(x_i, x_j) (1 + n_o(x_i, x_j)), for all pairs.

    a: (A, 2), b: (B, 2) [m] -> (A, B) [m]; n_o counts walls and glass crossed.
    """
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1, 2)
    pa = np.repeat(a, len(b), axis=0)
    pb = np.tile(b, (len(a), 1))
    nc, ng = wall_crossings(grid, pa, pb)
    d = np.hypot(*(pb - pa).T)
    return (d * (1 + nc + ng)).reshape(len(a), len(b))


def hungarian(cost: np.ndarray) -> list[tuple[int, int]]:
    """Minimum-cost assignment (rows to columns), rectangular allowed; sorted by row."""
    if cost.size == 0:
        return []
    # Imported here: robot agents never allocate, and scipy.optimize costs them 0.5 s
    # of start-up each.
    from scipy.optimize import linear_sum_assignment

    r, c = linear_sum_assignment(cost)
    return sorted(zip(r.tolist(), c.tolist()))


class FieldCache:
    """RSS fields and plain FMM fields of one grid and signal model, by source point.

    Pass one to several plans of the same map (the four planners of a comparison) so
    that no field is computed twice. Holds no other state.
    """

    def __init__(self, grid: Grid, signal: SignalParams, source: object = None):
        self.grid = grid
        self.signal = signal
        self.source = source  # what the grid was built from (a MapSpec), for checks
        self.rss: dict[tuple[float, float], np.ndarray] = {}
        self.coverage: dict[tuple[float, float], np.ndarray] = {}
        self.plain: dict[tuple[float, float], np.ndarray] = {}
        self.labels: np.ndarray | None = None
        self.coarse: tuple[Grid, np.ndarray, np.ndarray] | None = None
        # The wall counts of the coverage fields (vector maps: what a robot agent sends
        # its peers, Planner.share_coverage), and the sources whose fields the team has
        # (a robot agent's cache: taken from a peer's coverage message or sent in its own).
        self.counts: dict[tuple[float, float], tuple[np.ndarray, np.ndarray]] = {}
        self.shared: set[tuple[float, float]] = set()
        self._id: str | None = None
        self._model: str | None = None

    def fits(self, problem: Problem) -> bool:
        return self.grid is problem.grid and self.signal == problem.signal

    def with_signal(self, signal: SignalParams) -> FieldCache:
        """This cache's grid under ``signal`` (a refitted model): what does not depend on
        the model is kept, shared with this cache (the plain FMM fields, the free regions,
        the coverage grid, the coverage fields' wall counts and which of them the team
        has); the RSS fields are made anew, the coverage ones from the kept counts."""
        if signal == self.signal:
            return self
        out = FieldCache(self.grid, signal, self.source)
        out.plain, out.labels, out.coarse = self.plain, self.labels, self.coarse
        out.counts, out.shared, out._id = self.counts, self.shared, self._id
        return out

    def model_id(self) -> str:
        """16 hex digits that name the signal model (a digest of every
        :class:`SignalParams` value): caches of the same :meth:`coverage_id` and model id
        make the same coverage fields."""
        if self._model is None:  # (cached: a robot agent checks it on every peer's coverage message)
            self._model = hashlib.sha256(np.asarray(astuple(self.signal), dtype=float).tobytes()).hexdigest()[:16]
        return self._model

    def coverage_id(self) -> str:
        """16 hex digits that name the coverage grid of this cache: a digest of the grid
        (cells, resolution, origin, vector walls) and COVERAGE_CELL. Caches with the same
        id count the same walls from the same source (what lets a robot agent take a
        peer's wall counts as its own, whatever signal model it evaluates them with)."""
        if self._id is None:
            g, h = self.grid, hashlib.sha256()
            h.update(np.ascontiguousarray(g.material).tobytes())
            h.update(np.asarray([*g.shape, g.resolution, *g.origin, COVERAGE_CELL], dtype=float).tobytes())
            if g.vector is not None:
                for a in (g.vector.segments, g.vector.materials, g.vector.thickness):
                    h.update(np.ascontiguousarray(a).tobytes())
            self._id = h.hexdigest()[:16]
        return self._id


def _inside_keys(grid: Grid, sources: Iterable[Point]) -> frozenset[tuple[float, float]]:
    keys = {point_key(s) for s in sources}
    return frozenset(k for k in keys if grid.inside(np.asarray(k)))  # no robot stands outside the map


class Maxima:
    """The strongest coarse coverage fields kept for reuse, each with its sources: the
    last speed map's (``last``) and those offered (a peer's :meth:`Planner.strongest`,
    made by the same operations on the same numbers: the caller checks it is of the
    same :meth:`FieldCache.coverage_id` and :meth:`FieldCache.model_id`). A speed map
    over a superset of a kept maximum's sources starts from it."""

    def __init__(self) -> None:
        self.last: tuple[frozenset[tuple[float, float]], np.ndarray] | None = None
        self.offered: list[tuple[frozenset[tuple[float, float]], np.ndarray]] = []  # the latest _OFFERS

    def strongest(self, keys: frozenset[tuple[float, float]], field: Callable[[tuple[float, float]], np.ndarray]) -> np.ndarray:
        """The strongest field over ``keys`` (not empty; ``field`` makes one source's), a
        new array: from a copy of the kept maximum of the most sources among ``keys`` (the
        first of the most: the last speed map's), with the fields of the rest added."""
        kept = [c for c in ([self.last] if self.last is not None else []) + self.offered if c[0] <= keys]
        done: frozenset[tuple[float, float]] = frozenset()
        best: np.ndarray | None = None
        if kept:
            done, start = max(kept, key=lambda c: len(c[0]))
            best = start.copy()
        for k in sorted(keys - done):
            f = field(k)
            best = f.copy() if best is None else np.maximum(best, f, out=best)
        assert best is not None  # keys is not empty: a copy of a kept maximum, or the loop ran
        return best

    def offer(self, sources: Iterable[tuple[float, float]], best: np.ndarray) -> None:
        """Keep the strongest field ``best`` (float64, of the coverage grid's shape: the
        caller's check) over ``sources``: source keys (:func:`point_key`; a point that is
        not one matches no speed map's source, so the field is never used)."""
        self.offered.append((frozenset(sources), best))
        del self.offered[:-_OFFERS]


class Planner:
    """Trip planning on one problem, with the RSS fields and FMM solves cached.

    One instance per plan; ``cache`` may be shared by plans of the same grid and signal.
    """

    def __init__(self, problem: Problem, cache: FieldCache | None = None):
        self.p = problem
        self.grid = problem.grid
        if cache is None or not cache.fits(problem):
            cache = FieldCache(problem.grid, problem.signal)
        self.cache = cache
        self._fields = cache.rss
        self._plain = cache.plain
        ref = problem.signal.tx_power_dbm - problem.signal.l0_db
        self._norm = max(ref - problem.signal.gamma_dbm, 1e-6)
        self.maxima = Maxima()  # see coverage_speed
        ny, nx = self.grid.shape
        r = self.grid.resolution
        self._cx = self.grid.origin[0] + (np.arange(nx) + 0.5) * r
        self._cy = self.grid.origin[1] + (np.arange(ny) + 0.5) * r

    # -- costs ----------------------------------------------------------------
    def cost(self, a: ArrayLike, b: ArrayLike) -> np.ndarray:
        """Eq. 4 costs (A, B) [m]; pairs in different free regions cost UNREACHABLE."""
        c = eq4_cost(self.grid, a, b)
        la = self._labels_of(a)
        lb = self._labels_of(b)
        return np.where(la[:, None] == lb[None, :], c, UNREACHABLE)

    def _labels_of(self, pts: ArrayLike) -> np.ndarray:
        if self.cache.labels is None:
            self.cache.labels = free_components(self.grid)
        i, j = self.grid.cell_of(np.asarray(pts, dtype=float).reshape(-1, 2))
        ny, nx = self.grid.shape
        return self.cache.labels[np.clip(i, 0, ny - 1), np.clip(j, 0, nx - 1)]

    # -- signal ---------------------------------------------------------------
    def field(self, src: Point) -> np.ndarray:
        key = point_key(src)
        f = self._fields.get(key)
        if f is None:
            f = rss_field(self.grid, self.p.signal, np.asarray(key))
            self._fields[key] = f
        return f

    def _coarse(self) -> tuple[Grid, np.ndarray, np.ndarray]:
        """The map at COVERAGE_CELL (a coarse cell is a wall of the strongest material
        under it), with the same vector walls, and the coarse row / column of every
        fine cell."""
        if self.cache.coarse is None:
            g = self.grid
            k = max(int(round(COVERAGE_CELL / g.resolution)), 1)
            ny, nx = g.shape
            cy, cx = -(-ny // k), -(-nx // k)
            mat = np.zeros((cy * k, cx * k), dtype=g.material.dtype)
            mat[:ny, :nx] = g.material
            blocks = mat.reshape(cy, k, cx, k)
            concrete = (blocks == Material.CONCRETE).any(axis=(1, 3))
            glass = (blocks == Material.GLASS).any(axis=(1, 3))
            coarse = np.where(concrete, Material.CONCRETE, np.where(glass, Material.GLASS, Material.FREE)).astype(g.material.dtype)
            # With vector walls the coarse field is exact at its cell centres (the walls
            # are counted from their bodies); on an image map the coarse raster counts.
            self.cache.coarse = (Grid(coarse, g.resolution * k, g.origin, g.vector), np.arange(ny) // k, np.arange(nx) // k)
        return self.cache.coarse

    def coverage_field(self, src: Point) -> np.ndarray:
        """Mean RSS [dBm] of a transmitter at ``src`` on the COVERAGE_CELL grid (it only
        steers CA-FMM; links use the pairwise model). :meth:`coverage_speed` brings it
        to the fine grid."""
        key = point_key(src)
        f = self.cache.coverage.get(key)
        if f is None:
            cg, _, _ = self._coarse()
            if cg.vector is None:
                f = rss_field(cg, self.p.signal, np.asarray(key))
            else:  # (rss_field's two steps: the wall counts are what a robot agent shares)
                f = rss_from_counts(cg, self.p.signal, np.asarray(key), *self._wall_counts(key))
            self.cache.coverage[key] = f
        return f

    def _wall_counts(self, key: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """The coverage field's wall counts from source ``key`` (a vector map), cached."""
        counts = self.cache.counts.get(key)
        if counts is None:
            counts = self.cache.counts[key] = field_wall_counts(self._coarse()[0], np.asarray(key))
        return counts

    def share_coverage(self, points: Iterable[Point]) -> list[tuple[tuple[float, float], tuple[np.ndarray, np.ndarray]]]:
        """The coverage fields of ``points`` that the team has not got (not in
        ``cache.shared``), as (source key, (concrete, glass) wall counts) to send to the
        peers, shared from now on; counted here if not cached (the field is made only if a
        leg needs it). None on an image map (no vector walls: each robot solves them)."""
        if self._coarse()[0].vector is None:
            return []
        out = []
        for k in sorted({point_key(s) for s in points}):
            if k in self.cache.shared or not self.grid.inside(np.asarray(k)):
                continue
            out.append((k, self._wall_counts(k)))
            self.cache.shared.add(k)
        return out

    def adopt_coverage(self, key: tuple[float, float], counts: tuple[np.ndarray, np.ndarray]) -> bool:
        """A peer's wall counts of source ``key`` (as :meth:`share_coverage` gives them,
        int64 arrays of the coverage grid's shape; the caller checks they are of this
        cache's grid, :meth:`FieldCache.coverage_id`) into the cache unless it has them;
        whether it took them. :meth:`coverage_field` makes the same floats from them."""
        k = point_key(key)
        self.cache.shared.add(k)
        if k in self.cache.counts or k in self.cache.coverage:
            return False
        self.cache.counts[k] = counts
        return True

    def coverage_walls(self) -> tuple[int, int]:
        """(concrete, glass) vector walls of the coverage grid: the most of each that a
        segment can cross."""
        ws = self._coarse()[0].vector
        if ws is None:
            return 0, 0
        return int(np.sum(ws.materials == Material.CONCRETE)), int(np.sum(ws.materials == Material.GLASS))

    def coverage_shape(self) -> tuple[int, int]:
        """(rows, columns) of the coverage fields (the COVERAGE_CELL grid)."""
        return self._coarse()[0].shape

    def coverage_speed(self, sources: Iterable[Point]) -> np.ndarray:
        """F_c of eq. 3 on the fine grid: 1 + f, f the RSS above gamma normalised to
        [0, 1] inside the coverage of any source, 0 outside.

        The strongest field over the sources is kept between calls, on the coarse
        grid: a call whose sources include the previous call's only adds the new ones
        (a plan's sources mostly grow leg after leg), as from a peer's (:class:`Maxima`).
        The maximum does not depend on the order, and a fine cell takes its coarse
        cell's value, so the result is the same as from scratch on the fine grid."""
        keys = _inside_keys(self.grid, sources)
        if not keys:
            return np.ones(self.grid.shape)
        best = self.maxima.strongest(keys, self.coverage_field)
        self.maxima.last = (keys, best)
        g = self.p.signal.gamma_dbm
        f = np.clip((best - g) / self._norm, 0.0, 1.0)
        f[best < g] = 0.0
        _, ii, jj = self._coarse()
        return 1.0 + CA_GAIN * f[np.ix_(ii, jj)]

    def strongest(self, sources: Iterable[Point]) -> tuple[tuple[tuple[float, float], ...], np.ndarray] | None:
        """(the sources' keys inside the map, sorted; the strongest coarse field over them)
        for a peer to take (:meth:`Maxima.offer`), kept here too; None without a source."""
        keys = _inside_keys(self.grid, sources)
        if not keys:
            return None
        best = self.maxima.strongest(keys, self.coverage_field)
        self.maxima.offer(keys, best)
        return tuple(sorted(keys)), best

    def blocked(self, standing: Iterable[Point], keep: Collection[Point], source: Point | None = None) -> np.ndarray | None:
        """Discs around standing robots, except those that cover a point in ``keep``.
        The cell of ``source`` (the field's source) stays free: a disc that misses the
        point may still cover its cell's centre."""
        standing = [s for s in standing if all(np.hypot(*(np.asarray(s) - np.asarray(k))) > BLOCK_RADIUS + 1e-6 for k in keep)]
        if not standing:
            return None
        out = np.zeros(self.grid.shape, dtype=bool)
        rr = BLOCK_RADIUS
        for s in standing:
            jm = (self._cx >= s[0] - rr) & (self._cx <= s[0] + rr)
            im = (self._cy >= s[1] - rr) & (self._cy <= s[1] + rr)
            if not jm.any() or not im.any():
                continue
            sub = np.hypot(self._cx[jm][None, :] - s[0], self._cy[im][:, None] - s[1]) <= rr
            out[np.ix_(im, jm)] |= sub
        if source is not None:
            ti, tj = self.grid.cell_of(np.asarray(source, dtype=float))
            if 0 <= ti < out.shape[0] and 0 <= tj < out.shape[1]:
                out[ti, tj] = False
        return out

    # -- paths ----------------------------------------------------------------
    def plain_field(self, target: Point) -> np.ndarray:
        key = point_key(target)
        T = self._plain.get(key)
        if T is None:
            T = travel_time_field(self.grid, target, 1.0)
            self._plain[key] = T
        return T

    def fmm_path(self, start: Point, target: Point) -> np.ndarray:
        """Shortest path (plain FMM, eq. 2) start -> target, (K, 2) [m].

        Without the target's whole field cached, the march stops a band past the start,
        as in :meth:`ca_path` (the geodesic is mostly within PLAIN_STRETCH x the straight
        line + PLAIN_SLACK; else the whole field is solved and cached): the same path."""
        key = point_key(target)
        T = self._plain.get(key)
        if T is None:
            start = np.asarray(start, dtype=float)
            guess = PLAIN_STRETCH * float(np.hypot(*(start - np.asarray(target, float)))) + PLAIN_SLACK
            T = self._banded_field(start, target, 1.0, guess, lambda: self.plain_field(target))
        return self._finish(descend(self.grid, T, start, target))

    def _banded_field(self, start: Point, target: Point, speed: np.ndarray | float, guess: float, full: Callable[[], np.ndarray], blocked: np.ndarray | None = None) -> np.ndarray:
        """Travel time from ``target`` marched only to ``guess`` [s] (scikit-fmm's narrow
        band) when that reaches LIMIT_MARGIN_CELLS past ``start``, else ``full()``.

        The descent from ``start`` reads T only a few cells around the path, all below
        T(start) + margin, and a band holds exactly the full solve's values there, so
        the path is the same as from the full field."""
        si, sj = self.grid.cell_of(start)
        ny, nx = self.grid.shape
        margin = LIMIT_MARGIN_CELLS * self.grid.resolution / float(np.min(speed))
        T = travel_time_field(self.grid, target, speed, blocked=blocked, limit=guess)
        if 0 <= si < ny and 0 <= sj < nx and T[si, sj] + margin < guess:
            return T
        return full()

    def leg_path(self, start: Point, target: Point, planner: str, sources: Iterable[Point] = (), standing: Iterable[Point] = ()) -> np.ndarray:
        """The path of a leg as :class:`Leg` describes it (what a robot agent calls)."""
        if planner == "fmm":
            return self.fmm_path(start, target)
        if planner == "ca-fmm":
            return self.ca_path(start, target, [np.asarray(s, float) for s in sources], [np.asarray(s, float) for s in standing])
        raise ValueError(f"unknown leg planner {planner!r}")

    def ca_path(self, start: Point, target: Point, sources: Iterable[Point], standing: Iterable[Point] = ()) -> np.ndarray:
        """CA-FMM path (eq. 3, Alg. 1): faster through the coverage of ``sources``,
        around robots standing at ``standing``."""
        start = np.asarray(start, dtype=float)
        target = np.asarray(target, dtype=float)
        if np.allclose(start, target):
            return np.array([start, target])
        F = self.coverage_speed(sources)
        blk = self.blocked(standing, keep=(start, target), source=target)
        # The first band is a guess (F >= 1, so T is at most the geodesic length, and
        # the geodesic is mostly within straight line + a few metres); when the start
        # falls outside it, the full field is solved. Same paths, about half the marching.
        guess = LIMIT_STRETCH * float(np.hypot(*(start - target))) + LIMIT_SLACK
        for b in (blk, None) if blk is not None else (None,):
            T = self._banded_field(start, target, F, guess, partial(travel_time_field, self.grid, target, F, blocked=b), blocked=b)
            walls = self.grid.walls if b is None else (self.grid.walls | b)
            try:
                return self._finish(descend(self.grid, T, start, target, walls=walls), walls)
            except NoPathError:
                if b is None:
                    raise
        raise AssertionError("unreachable")

    def _finish(self, path: np.ndarray, walls: np.ndarray | None = None) -> np.ndarray:
        return simplify_path(self.grid, path, tol=0.25 * self.grid.resolution, walls=walls)


def _sweep_samples(path: np.ndarray) -> np.ndarray:
    """The path's first point, then each segment a -> b at a + (b - a) * j / k for
    j = 1..k, k = max(ceil(|b - a| / (SWEEP_SPACING / 2)), 1): every segment at once,
    the same operations on the same numbers as one segment at a time (a robot agent
    samples each predecessor's path; a test keeps the loop as the reference)."""
    d = np.diff(path, axis=0)
    if not len(d):
        return path[:1]
    seg = np.hypot(*d.T)
    k = np.maximum(np.ceil(seg / (0.5 * SWEEP_SPACING)).astype(np.int64), 1)
    row = np.repeat(np.arange(len(d)), k)
    j = np.arange(len(row)) - np.repeat(np.cumsum(k) - k, k) + 1
    t = j / k[row]
    return np.vstack([path[:1], path[:-1][row] + d[row] * t[:, None]])


def swept_sources(planner: Planner, path: np.ndarray) -> set[tuple[float, float]]:
    """Points of a teammate's trajectory as CA-FMM coverage sources (Alg. 1's tau_l):
    the path sampled every SWEEP_SPACING / 2 and snapped to a SWEEP_SPACING lattice, so
    that neighbouring robots share fields. Free points only (a transmitter in a wall
    cell would see every wall around it)."""
    path = np.asarray(path, dtype=float)
    P = _sweep_samples(path)
    x0, y0 = planner.grid.origin
    snap = np.column_stack([
        x0 + (np.floor((P[:, 0] - x0) / SWEEP_SPACING) + 0.5) * SWEEP_SPACING,
        y0 + (np.floor((P[:, 1] - y0) / SWEEP_SPACING) + 0.5) * SWEEP_SPACING,
    ])
    snap = snap[planner.grid.inside(snap) & planner.grid.is_free(snap)]
    return {(round(x, 6), round(y, 6)) for x, y in set(map(tuple, snap.tolist()))}


def point_tuples(points: Iterable[Point]) -> tuple[tuple[float, float], ...]:
    """Points as a tuple of (x, y) floats [m], the form a :class:`Leg` records."""
    return tuple((float(p[0]), float(p[1])) for p in points)


@dataclass(frozen=True, eq=False)
class PeerLeg:
    """A leg planned earlier in a plan's order, as :func:`leg_coverage` needs it: its
    robot (any hashable name), its priority, its path (K, 2) [m] and the path's
    :func:`swept_sources` on ``planner``'s grid (``swept``, computed when first read: a
    robot agent that has no leg left to plan never needs it)."""

    robot: object
    priority: int
    path: np.ndarray
    planner: Planner = field(repr=False)

    @functools.cached_property
    def swept(self) -> frozenset[tuple[float, float]]:
        return frozenset(swept_sources(self.planner, self.path))


def peer_leg(planner: Planner, robot: object, priority: int, path: ArrayLike) -> PeerLeg:
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    return PeerLeg(robot, int(priority), path, planner)


def leg_coverage(base: Point, before: Iterable[PeerLeg], me: object, relays: Iterable[object] | None = None) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The CA-FMM sources and standing robots of a leg of robot ``me``, from the legs
    planned before it (``before``: :class:`PeerLeg`, any order): the one rule that the
    offline planners and the robot agents share, so that an agent fed with its peers'
    published paths plans what the offline planner plans.

    standing: where every other robot with a leg before this one stands, the end of its
    latest such leg (Alg. 1: robots planned before stand at their targets as obstacles).
    sources: the base station and the swept trajectories (Alg. 1's tau_l) of the legs
    before this one: of every teammate when ``relays`` is None (CA-FMM), of the robots
    in ``relays`` only, with the standing robots as sources too, otherwise (DP-FMM and
    DPA-FMM: the robots that relay the target's link to the base station, Alg. 2 l.8).
    Legs of ``me`` itself give no coverage and no obstacle. Returns (sources, standing),
    each sorted, so the result does not depend on the order of ``before``.
    """
    latest: dict[object, PeerLeg] = {}
    swept: set[tuple[float, float]] = set()
    use = None if relays is None else set(relays)
    for leg in sorted(before, key=lambda l: l.priority):
        if leg.robot == me:
            continue
        latest[leg.robot] = leg
        if use is None or leg.robot in use:
            swept |= leg.swept
    standing = sorted({(float(l.path[-1][0]), float(l.path[-1][1])) for l in latest.values()})
    pts = {point_key(base)} | swept
    if use is not None:
        pts |= set(standing)
    return [np.asarray(s) for s in sorted(pts)], [np.asarray(s) for s in standing]
