"""Wall-aware log-distance signal model (paper Sect. 3, eq. 1).

    RSS = P_tx - (L0 + 10 n log10(d) + n_walls * a_wall + n_glass * a_glass + M)

n is n_LoS when the straight segment crosses nothing and n_NLoS otherwise. M is
multipath fading, M ~ N(0, sigma^2), drawn only by :func:`measure_rss` (simulated
measurements) through an explicit generator, never in the planner's mean model.

Wall crossings are counted as separate stretches of wall, not cells: each separate
stretch of the segment inside walls of one material counts once (a thick wall, or walls
that touch or overlap into one solid piece, count once; the two walls of a room count
two), concrete and glass apart. Where the map has vector walls (``Grid.vector``) the
count comes from the wall bodies themselves, exactly (:mod:`fleet.walls`), so it does
not depend on the cell size. An image map has only cells: its connected occupied cells
are the bodies, and the segment is sampled at most a quarter cell apart, each run of
consecutive samples in cells of one material counting once. Distances below 1 m are
clamped to 1 m, the reference distance of L0.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .errors import ScenarioError, key_name
from .grid import Grid, Material
from .walls import field_crossings, segment_crossings

__all__ = [
    "SignalParams",
    "SIGNAL_BOUNDS",
    "wall_crossings",
    "rss",
    "linked",
    "linked_from_counts",
    "rss_field",
    "field_wall_counts",
    "rss_from_counts",
    "measure_rss",
    "los_range",
    "max_link_range",
    "signal_from_mapping",
]


SIGNAL_BOUNDS = (  # (name, lowest, highest) a model may take
    ("tx_power_dbm", -100.0, 100.0),
    ("l0_db", -100.0, 200.0),
    ("n_los", 0.5, 10.0),
    ("n_nlos", 0.5, 10.0),
    ("wall_db", 0.0, 200.0),
    ("glass_db", 0.0, 200.0),
    ("sigma2_los", 0.0, 1000.0),
    ("sigma2_nlos", 0.0, 1000.0),
    ("gamma_dbm", -200.0, 100.0),
)


@dataclass(frozen=True)
class SignalParams:
    """Parameters of eq. 1. Powers in [dBm], losses in [dB], variances in [dB^2].

    Defaults follow the paper (Sect. 3, Fig. 4) where it gives a value. It leaves P_tx
    and L0 open: P_tx = 0 dBm, and L0 = 40 dB, the free-space path loss at 1 m of
    2.4 GHz WiFi (20 log10(4 pi / 0.125 m) = 40.05 dB), the technology the paper
    emulates. Under them the base station of a generated 70 x 50 m office links to
    about a fifth of the goals.
    """

    tx_power_dbm: float = 0.0
    l0_db: float = 40.0
    n_los: float = 1.7
    n_nlos: float = 1.4
    wall_db: float = 10.0
    glass_db: float = 2.5
    sigma2_los: float = 3.45
    sigma2_nlos: float = 3.25
    gamma_dbm: float = -70.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ScenarioError(f"signal.{f.name}: expected a finite number, got {v!r}")
        # Physically meaningful ranges (and no overflow in 10 ** (budget / 10 n)).
        for name, lo, hi in SIGNAL_BOUNDS:
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise ScenarioError(f"signal.{name}: must be in [{lo:g}, {hi:g}], got {v:g}")

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def signal_from_mapping(mapping: Any, base: SignalParams | None = None, where: str = "signal") -> SignalParams:
    """SignalParams from a dict of overrides; unknown keys are errors naming the key."""
    base = base or SignalParams()
    if mapping is None:
        return base
    if not isinstance(mapping, dict):
        raise ScenarioError(f"{where}: expected a mapping of signal parameters, got {type(mapping).__name__}")
    known = {f.name for f in fields(SignalParams)}
    for k in mapping:
        if k not in known:
            raise ScenarioError(f"{where}.{key_name(k)}: unknown signal parameter (known: {', '.join(sorted(known))})")
    vals = asdict(base)
    for k, v in mapping.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ScenarioError(f"{where}.{k}: expected a number, got {v!r}")
        vals[k] = float(v)
    return SignalParams(**vals)


def _loss(d: ArrayLike, n_concrete: np.ndarray, n_glass: np.ndarray, p: SignalParams) -> np.ndarray:
    d = np.maximum(np.asarray(d, dtype=float), 1.0)
    nlos = (n_concrete + n_glass) > 0
    n = np.where(nlos, p.n_nlos, p.n_los)
    return p.l0_db + 10.0 * n * np.log10(d) + n_concrete * p.wall_db + n_glass * p.glass_db


_CHUNK = 1 << 16  # image maps: samples per block of segments (the block's arrays stay in cache)
SAMPLES_PER_CELL = 4.0  # image maps: samples at most a quarter cell apart


def _padded(grid: Grid) -> np.ndarray:
    """Material grid with a one-cell FREE border, flattened (cached on the grid)."""
    pad = getattr(grid, "_padded_flat", None)
    if pad is None:
        pad = np.pad(grid.material, 1).ravel()
        object.__setattr__(grid, "_padded_flat", pad)
    return pad


def _raster_codes(grid: Grid) -> np.ndarray:
    """:func:`_padded` with CONCRETE and GLASS kept and every other code FREE (the only
    materials whose runs count), flattened, uint8 (cached on the grid)."""
    pad = getattr(grid, "_padded_codes", None)
    if pad is None:
        p = _padded(grid)
        pad = np.where((p == Material.CONCRETE) | (p == Material.GLASS), p, Material.FREE).astype(np.uint8)
        object.__setattr__(grid, "_padded_codes", pad)
    return pad


def wall_crossings(grid: Grid, p: ArrayLike, q: ArrayLike) -> tuple[Any, Any]:
    """Concrete and glass wall stretches crossed by segments p -> q.

    p, q: (M, 2) or (2,) [m]. Returns two (M,) int arrays (or ints for (2,) input).
    Each segment is counted on its own (the count never depends on other segments in
    the call) from its lexicographically smaller end point, so the count is exactly
    symmetric in p and q. Exact on the wall bodies when the grid has vector walls; on
    the cells, sampled every quarter cell, for an image map.
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    scalar = p.ndim == 1 and q.ndim == 1
    p, q = np.broadcast_arrays(np.atleast_2d(p), np.atleast_2d(q))
    if p.shape[0] == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    # Both directions of a segment are counted from the same end: exact symmetry.
    swap = (p[:, 0] > q[:, 0]) | ((p[:, 0] == q[:, 0]) & (p[:, 1] > q[:, 1]))
    a = np.where(swap[:, None], q, p)
    b = np.where(swap[:, None], p, q)
    if grid.vector is not None:
        nc, ng = segment_crossings(grid.vector, a, b, (Material.CONCRETE, Material.GLASS))
    else:
        nc, ng = _raster_crossings(grid, a, b)
    if scalar:
        return int(nc[0]), int(ng[0])
    return nc, ng


class _Scratch(NamedTuple):
    """Flat buffers of one image-map call, allocated once and reused by each of its
    blocks of samples: float32 sample positions [cells], int32 flat and column
    indices, uint8 material codes and run starts, bool code changes."""

    fj: np.ndarray
    fi: np.ndarray
    lin: np.ndarray
    col: np.ndarray
    codes: np.ndarray
    st: np.ndarray
    ne: np.ndarray

    @staticmethod
    def of(n: int) -> _Scratch:
        """Buffers for blocks of at most ``n`` samples."""
        fj, fi = np.empty(n, np.float32), np.empty(n, np.float32)
        lin, col = np.empty(n, np.int32), np.empty(n, np.int32)
        return _Scratch(fj, fi, lin, col, np.empty(n, np.uint8), np.empty(n, np.uint8), np.empty(n, bool))


def _material_codes(pad: np.ndarray, nx: int, ny: int, fj: np.ndarray, fi: np.ndarray, lin: np.ndarray, col: np.ndarray, codes: np.ndarray) -> None:
    """Fill ``codes`` with the padded grid's code (:func:`_raster_codes` ``pad``) under
    each sample at column ``fj``, row ``fi`` [cells of the padded grid], all of one
    shape. fj and fi are clipped in place (the one-cell border is FREE, so a clipped
    sample reads FREE); lin and col are scratch of the same shape."""
    np.clip(fj, 0, nx + 1, out=fj)
    np.clip(fi, 0, ny + 1, out=fi)
    np.copyto(lin, fi, casting="unsafe")
    lin *= nx + 2
    np.copyto(col, fj, casting="unsafe")
    lin += col
    np.take(pad, lin, out=codes, mode="clip")  # in range: "clip" only skips the check


def _raster_crossings(grid: Grid, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`wall_crossings` on an image map, for segments a -> b (M, 2) [m], M >= 1:
    runs of consecutive samples in concrete and in glass, two (M,) int64 arrays."""
    m = a.shape[0]
    nc = np.zeros(m, dtype=np.int64)
    ng = np.zeros(m, dtype=np.int64)
    ny, nx = grid.shape
    ax, ay, dx, dy, nsamp = _cell_segments(grid, a, b)
    order = np.argsort(nsamp, kind="stable")
    pad = _raster_codes(grid)
    n_max = min(max(_CHUNK, int(nsamp.max())), m * int(nsamp.max()))
    t_b = np.empty(n_max, np.float32)
    buf = _Scratch.of(n_max)
    k = 0
    while k < m:
        # Sorted by length: size the block by its longest member.
        guess = min(k + max(_CHUNK // int(nsamp[order[k]]), 1), m)
        cnt = max(_CHUNK // int(nsamp[order[guess - 1]]), 1)
        idx = order[k : k + cnt]
        fj, fi = _segment_samples(ax, ay, dx, dy, nsamp, idx, t_b, buf)
        n, shape = fj.size, fj.shape
        codes = buf.codes[:n].reshape(shape)
        _material_codes(pad, nx, ny, fj, fi, buf.lin[:n].reshape(shape), buf.col[:n].reshape(shape), codes)
        both, glass = _runs_after_first(codes, buf)
        nc[idx] = both - 2 * glass + (codes[0] == Material.CONCRETE)
        ng[idx] = glass + (codes[0] == Material.GLASS)
        k += cnt
    return nc, ng


def _cell_segments(grid: Grid, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Segments a -> b (M, 2) [m] in cells of the padded grid: start column ax and row
    ay, extents dx and dy (M,) float64, and each segment's number of samples (M,) int64
    (at most a quarter cell apart, both ends included)."""
    r = grid.resolution
    x0, y0 = grid.origin
    # One-cell border, so that clipping lands on FREE: column = x / r + 1.
    ax = (a[:, 0] - x0) / r + 1.0
    ay = (a[:, 1] - y0) / r + 1.0
    dx = (b[:, 0] - x0) / r + 1.0 - ax
    dy = (b[:, 1] - y0) / r + 1.0 - ay
    length = np.hypot(dx, dy)  # in cells
    nsamp = np.maximum(np.ceil(length * SAMPLES_PER_CELL).astype(np.int64), 1) + 1
    return ax, ay, dx, dy, nsamp


def _segment_samples(ax: np.ndarray, ay: np.ndarray, dx: np.ndarray, dy: np.ndarray, nsamp: np.ndarray, idx: np.ndarray,
                     t_b: np.ndarray, buf: _Scratch) -> tuple[np.ndarray, np.ndarray]:
    """Float32 sample positions (column, row) [cells] of the segments ``idx`` (sorted by
    length), views into ``buf`` of shape (samples of the longest, len(idx)); ``t_b`` is
    scratch for the parameters along the segments."""
    rows = len(idx)
    s = int(nsamp[idx[-1]])
    n = rows * s
    ns = nsamp[idx][None, :].astype(np.float32)
    # Sample j of segment i at [j, i] (samples along the first axis: the sums of
    # _runs_after_first run over long rows whatever the segments' length). Padding
    # repeats the end point, which cannot start a new run; t >= 0, so clip is min(t, 1).
    shape = (s, rows)
    t = t_b[:n].reshape(shape)
    np.divide(np.arange(s, dtype=np.float32)[:, None], np.maximum(ns - 1.0, 1.0), out=t)
    np.clip(t, 0.0, 1.0, out=t)
    fj, fi = buf.fj[:n].reshape(shape), buf.fi[:n].reshape(shape)
    np.multiply(dx[None, idx].astype(np.float32), t, out=fj)
    fj += ax[None, idx].astype(np.float32)
    np.multiply(dy[None, idx].astype(np.float32), t, out=fi)
    fi += ay[None, idx].astype(np.float32)
    return fj, fi


def _runs_after_first(codes: np.ndarray, buf: _Scratch) -> tuple[np.ndarray, np.ndarray]:
    """Runs starting after the first sample of each column of ``codes`` (samples, M):
    (M,) int32 concrete + 2 glass, and (M,) int32 glass."""
    s, rows = codes.shape
    n = s * rows
    # st = the code where it differs from the one before, else 0: its sum is
    # concrete + 2 glass, and the sum of (st >> 1) is glass.
    ne = buf.ne[: n - rows].reshape(s - 1, rows)
    np.not_equal(codes[1:], codes[:-1], out=ne)
    st = buf.st[: n - rows].reshape(s - 1, rows)
    np.multiply(codes[1:], ne, out=st)
    both = st.sum(axis=0, dtype=np.int32)
    np.right_shift(st, 1, out=st)
    glass = st.sum(axis=0, dtype=np.int32)
    return both, glass


def rss(grid: Grid, params: SignalParams, p: ArrayLike, q: ArrayLike) -> Any:
    """Mean RSS [dBm] at q of a transmitter at p (no multipath), (M,) or scalar."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    nc, ng = wall_crossings(grid, p, q)
    d = np.hypot(*(np.atleast_2d(q) - np.atleast_2d(p)).T)
    out = params.tx_power_dbm - _loss(d, np.asarray(nc), np.asarray(ng), params)
    if p.ndim == 1 and q.ndim == 1:
        return float(out[0])
    return out


def linked(grid: Grid, params: SignalParams, p: ArrayLike, q: ArrayLike) -> np.ndarray:
    """Bool (M,): RSS >= gamma in both directions (the paper's link, Sect. 2.2).

    The model is reciprocal (one transmit power, symmetric crossings), so both
    directions give the same figure; pairs beyond :func:`max_link_range` are rejected
    without sampling.
    """
    p = np.atleast_2d(np.asarray(p, dtype=float))
    q = np.atleast_2d(np.asarray(q, dtype=float))
    p, q = np.broadcast_arrays(p, q)
    d = np.hypot(*(q - p).T)
    nc = np.zeros(p.shape[0], dtype=np.int64)
    ng = np.zeros(p.shape[0], dtype=np.int64)
    near = d <= max_link_range(params)
    if near.any():
        nc[near], ng[near] = wall_crossings(grid, p[near], q[near])
    return linked_from_counts(params, d, nc, ng)


def linked_from_counts(params: SignalParams, d: ArrayLike, n_concrete: ArrayLike, n_glass: ArrayLike) -> np.ndarray:
    """Bool (M,): :func:`linked` of pairs given their length ``d`` [m] and the walls
    they cross (:func:`wall_crossings`), which do not depend on the model: the same
    figure as :func:`linked` on the pairs themselves (counts of pairs beyond
    :func:`max_link_range` are not read)."""
    d = np.asarray(d, dtype=float)
    out = np.zeros(d.shape[0], dtype=bool)
    near = d <= max_link_range(params)
    if near.any():
        fwd = params.tx_power_dbm - _loss(d[near], np.asarray(n_concrete)[near], np.asarray(n_glass)[near], params)
        out[near] = fwd >= params.gamma_dbm
    return out


def los_range(params: SignalParams) -> float:
    """Distance [m] up to which a link holds in line of sight (d_cov of Sect. 5.1)."""
    budget = params.tx_power_dbm - params.l0_db - params.gamma_dbm
    if budget < 0:
        return 0.0
    return max(10.0 ** (budget / (10.0 * params.n_los)), 1.0)


def max_link_range(params: SignalParams) -> float:
    """Upper bound [m] on the length of any link (LoS, or NLoS through one glass pane)."""
    budget = params.tx_power_dbm - params.l0_db - params.gamma_dbm
    if budget < 0:
        return 0.0
    nlos_budget = budget - min(params.glass_db, params.wall_db)
    r = 10.0 ** (budget / (10.0 * params.n_los))
    if nlos_budget >= 0:
        r = max(r, 10.0 ** (nlos_budget / (10.0 * params.n_nlos)))
    return max(r, 1.0) * (1.0 + 1e-9)


RAY_SPACING = 0.75  # [cells] image maps: largest gap between neighbouring rays, at the far corner
_BLOCK_SAMPLES = 1 << 16  # image maps: ray samples per block (the block's arrays stay in cache)
_BLOCK_CELLS = 1 << 15  # image maps: cells per block of rows


def rss_field(grid: Grid, params: SignalParams, tx: ArrayLike) -> np.ndarray:
    """Mean RSS [dBm] of a transmitter at ``tx`` (2,) [m] over every cell centre, (ny, nx).

    With vector walls it is exactly :func:`rss` from ``tx`` to each cell centre: the
    cells whose segment meets a wall body (or an overlap of bodies) form a convex
    region, filled row by row (:func:`fleet.walls.field_crossings`). On an image map it
    casts rays from ``tx`` at most 0.75 cell apart at the far corner, sampled every
    quarter cell like :func:`wall_crossings`, and each cell reads the runs counted
    along its nearest ray up to its own distance (a ray grazing a cell corner can count
    one wall off). Feeds CA-FMM's speed map and the pictures; planning decisions use
    :func:`rss` / :func:`linked`.
    """
    tx = np.asarray(tx, dtype=float)
    if grid.vector is not None:
        return rss_from_counts(grid, params, tx, *field_wall_counts(grid, tx))
    return _raster_field(grid, params, tx)


def _centres(grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    ny, nx = grid.shape
    r = grid.resolution
    x0, y0 = grid.origin
    return x0 + (np.arange(nx) + 0.5) * r, y0 + (np.arange(ny) + 0.5) * r


def field_wall_counts(grid: Grid, tx: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The concrete and the glass walls crossed from ``tx`` (2,) [m] to every cell centre
    of a grid with vector walls: two (ny, nx) int64 arrays, the costly part of
    :func:`rss_field` (:func:`fleet.walls.field_crossings`), which
    :func:`rss_from_counts` turns into the field."""
    if grid.vector is None:
        raise ValueError("wall counts need a grid with vector walls (an image map has none)")
    xs, ys = _centres(grid)
    nc, ng = field_crossings(grid.vector, np.asarray(tx, dtype=float), xs, ys, (Material.CONCRETE, Material.GLASS))
    return nc, ng


def rss_from_counts(grid: Grid, params: SignalParams, tx: ArrayLike, n_concrete: np.ndarray, n_glass: np.ndarray) -> np.ndarray:
    """:func:`rss_field` of a grid with vector walls from its :func:`field_wall_counts`,
    bit for bit (the same operations on the same numbers): eq. 1 at every cell centre."""
    tx = np.asarray(tx, dtype=float)
    xs, ys = _centres(grid)
    d = np.hypot(xs[None, :] - tx[0], ys[:, None] - tx[1])
    return params.tx_power_dbm - _loss(d, n_concrete, n_glass, params)


def _raster_field(grid: Grid, params: SignalParams, tx: np.ndarray) -> np.ndarray:
    """:func:`rss_field` on an image map: eq. 1 as :func:`_loss` computes it, by rows."""
    runs, logd = _raster_runs(grid, tx)
    ny, nx = grid.shape
    res = np.empty((ny, nx), np.float64)
    tn_los, tn_nlos = 10.0 * params.n_los, 10.0 * params.n_nlos
    rows = max(_BLOCK_CELLS // nx, 1)
    for i0 in range(0, ny, rows):
        n = runs[i0 : i0 + rows]
        o = res[i0 : i0 + rows]
        np.multiply(np.where(n > 0, tn_nlos, tn_los), logd[i0 : i0 + rows], out=o)
        np.add(params.l0_db, o, out=o)
        o += (n & 0xFFFF) * params.wall_db
        o += (n >> 16) * params.glass_db
        np.subtract(params.tx_power_dbm, o, out=o)
    return res


def _raster_runs(grid: Grid, tx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wall runs from ``tx`` to every cell centre of an image map along its nearest ray
    (:func:`rss_field`): (ny, nx) int32, concrete in the low 16 bits and glass in the
    high ones; and log10 of each cell's distance [m], clamped to 1 m.

    The runs are counted by array operations on blocks of rays (each block's arrays
    small enough to stay in cache), each block sampled only as far as the farthest
    cell that reads one of its rays. The samples, their float32 positions and the
    counts are those of the plain formulation (every ray sampled to the far corner,
    one cumulative sum over all), bit for bit: tests/test_signal.py keeps that as the
    reference.
    """
    rays = _ray_fan(grid, tx)
    ray, k, logd = _nearest_samples(grid, rays)
    block, kb, first, ray_at = _ray_blocks(ray, k, rays.nrays, rays.nsamp)
    cum = np.empty(int(first[-1]), np.int32)  # each ray's running counts, block after block
    pad = _raster_codes(grid)
    ny, nx = grid.shape
    buf = _Scratch.of(block * int(kb.max()))
    tjf, tif = np.float32(rays.tj), np.float32(rays.ti)
    for b in range(len(kb)):
        r0, r1 = b * block, min((b + 1) * block, rays.nrays)
        K = int(kb[b])
        n = (r1 - r0) * K
        shape = (r1 - r0, K)
        fj, fi = buf.fj[:n].reshape(shape), buf.fi[:n].reshape(shape)
        np.multiply(rays.cos[r0:r1], rays.dist[:K], out=fj)
        fj += tjf
        np.multiply(rays.sin[r0:r1], rays.dist[:K], out=fi)
        fi += tif
        lin, col = buf.lin[:n].reshape(shape), buf.col[:n].reshape(shape)
        codes = buf.codes[:n].reshape(shape)
        _material_codes(pad, nx, ny, fj, fi, lin, col, codes)
        ne = buf.ne[: n - (r1 - r0)].reshape(r1 - r0, K - 1)
        _cumulative_runs(codes, buf.st[:n].reshape(shape), ne, col, cum[first[b] : first[b] + n].reshape(shape))
    return cum[ray_at[ray] + k], logd


class _RayFan(NamedTuple):
    """The rays of :func:`_raster_runs` from a transmitter at column ``tj``, row ``ti``
    [cells of the padded grid]: ``nrays`` directions (float32 ``cos``, ``sin``, (nrays, 1))
    sampled at float32 distances ``dist`` (nsamp,) [cells] out to past the far corner."""

    tj: float
    ti: float
    nrays: int
    nsamp: int
    cos: np.ndarray
    sin: np.ndarray
    dist: np.ndarray


def _ray_fan(grid: Grid, tx: np.ndarray) -> _RayFan:
    """The rays from ``tx`` (2,) [m]: at most RAY_SPACING cells apart at the far corner."""
    ny, nx = grid.shape
    r = grid.resolution
    x0, y0 = grid.origin
    # Work in cell units of the padded grid.
    tj = (tx[0] - x0) / r + 1.0
    ti = (tx[1] - y0) / r + 1.0
    corners = np.array([[1.0, 1.0], [nx + 1.0, 1.0], [1.0, ny + 1.0], [nx + 1.0, ny + 1.0]])
    rmax = float(np.hypot(corners[:, 0] - tj, corners[:, 1] - ti).max()) + 1.0
    nsamp = int(np.ceil(rmax * SAMPLES_PER_CELL)) + 1
    nrays = max(int(np.ceil(2.0 * np.pi * rmax / RAY_SPACING)), 8)
    theta = np.arange(nrays, dtype=np.float64) * (2.0 * np.pi / nrays)
    dist = np.arange(nsamp, dtype=np.float32) / np.float32(SAMPLES_PER_CELL)
    cos = np.cos(theta).astype(np.float32)[:, None]
    sin = np.sin(theta).astype(np.float32)[:, None]
    return _RayFan(tj, ti, nrays, nsamp, cos, sin, dist)


def _nearest_samples(grid: Grid, rays: _RayFan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per cell (ny, nx): its nearest ray and the sample on it nearest its centre
    (intp), and log10 of its distance [m] to the transmitter, clamped to 1 m (float64).
    By blocks of rows, whose arrays stay in cache."""
    ny, nx = grid.shape
    nrays, nsamp = rays.nrays, rays.nsamp
    cj = (np.arange(nx, dtype=np.float64) + 1.5) - rays.tj
    ci = (np.arange(ny, dtype=np.float64) + 1.5) - rays.ti
    ray = np.empty((ny, nx), np.intp)
    k = np.empty((ny, nx), np.intp)
    logd = np.empty((ny, nx), np.float64)
    rows = max(_BLOCK_CELLS // nx, 1)
    fbuf = np.empty((rows, nx))
    dbuf = np.empty((rows, nx))
    for i0 in range(0, ny, rows):
        i1 = min(i0 + rows, ny)
        f, d = fbuf[: i1 - i0], dbuf[: i1 - i0]
        np.arctan2(ci[i0:i1, None], cj[None, :], out=f)
        f *= nrays / (2.0 * np.pi)
        np.rint(f, out=f)
        rr = ray[i0:i1]
        np.copyto(rr, f, casting="unsafe")
        np.add(rr, nrays, out=rr, where=rr < 0)  # % nrays: rint(...) lies in [-nrays / 2, nrays / 2]
        np.hypot(cj[None, :], ci[i0:i1, None], out=d)
        np.multiply(d, SAMPLES_PER_CELL, out=f)
        np.rint(f, out=f)
        np.minimum(f, nsamp - 1, out=f)
        np.copyto(k[i0:i1], f, casting="unsafe")
        d *= grid.resolution
        np.maximum(d, 1.0, out=d)
        np.log10(d, out=logd[i0:i1])
    return ray, k, logd


def _ray_blocks(ray: np.ndarray, k: np.ndarray, nrays: int, nsamp: int) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """How the rays are cast in blocks of ``block`` rays, each block sampled only up to
    the farthest sample ``k`` a cell reads on one of its rays (``ray``): ``kb`` samples
    per ray of each block (nb,), each block's first index in the flat counts (nb + 1,)
    int64, and each ray's first index there (nb * block,)."""
    block = max(_BLOCK_SAMPLES // nsamp, 1)
    nb = -(-nrays // block)
    need = np.zeros(nb * block, np.intp)
    np.maximum.at(need, ray.ravel(), k.ravel())  # one dtype: ufunc.at's fast loop
    kb = need.reshape(nb, block).max(axis=1) + 1
    first = np.zeros(nb + 1, np.int64)
    np.cumsum(kb * block, out=first[1:])
    # The block's rays are rows of kb[b] samples.
    ray_at = (first[:-1, None] + np.arange(block)[None, :] * kb[:, None]).ravel()
    return block, kb, first, ray_at


def _cumulative_runs(codes: np.ndarray, st: np.ndarray, ne: np.ndarray, col: np.ndarray, out: np.ndarray) -> None:
    """``out`` (rays, K) int32: the runs each ray (a row of ``codes``) has entered up to
    each sample, concrete in the low 16 bits and glass in the high ones. st (rays, K),
    ne (rays, K - 1) and col (rays, K) are scratch."""
    # A run of material m starts where the code is m and the previous one is not:
    # st = m there, else 0; its weight is 1 for concrete, 1 << 16 for glass.
    np.not_equal(codes[:, 1:], codes[:, :-1], out=ne)
    np.multiply(codes[:, 1:], ne, out=st[:, 1:])
    st[:, 0] = codes[:, 0]
    np.copyto(out, st)
    np.right_shift(out, 1, out=col)
    col *= (1 << 16) - 2
    out += col
    np.cumsum(out, axis=1, out=out)


def measure_rss(
    grid: Grid, params: SignalParams, p: ArrayLike, q: ArrayLike, rng: np.random.Generator | None = None, z: ArrayLike | None = None
) -> np.ndarray:
    """Simulated RSS measurement [dBm]: the mean model plus multipath M ~ N(0, sigma^2),
    sigma * z with ``z`` standard normal draws, one per pair: given, or drawn from ``rng``."""
    p = np.atleast_2d(np.asarray(p, dtype=float))
    q = np.atleast_2d(np.asarray(q, dtype=float))
    nc, ng = wall_crossings(grid, p, q)
    d = np.hypot(*(q - p).T)
    mean = params.tx_power_dbm - _loss(d, nc, ng, params)
    sigma2 = np.where(nc + ng > 0, params.sigma2_nlos, params.sigma2_los)
    if z is None:
        if rng is None:
            raise TypeError("measure_rss: give rng or z")
        z = rng.normal(0.0, 1.0, size=mean.shape)
    z = np.asarray(z, dtype=float)
    if z.shape != mean.shape:
        raise ValueError(f"measure_rss: z has shape {z.shape}, the pairs {mean.shape}")
    return mean - z * np.sqrt(sigma2)
