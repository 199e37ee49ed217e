"""Fitting the path-loss model of eq. 1 to measured RSS, as the paper's Sect. 3 does it.

Pure core: numpy arrays in, dataclasses out, no I/O (``fleet fit`` in
:mod:`fleet_tools.cli_fit` reads logs and CSV files and prints).

The model (:mod:`fleet.signal`)::

    RSS = P_tx - (L0 + 10 n log10(max(d, 1)) + n_walls a_wall + n_glass a_glass + M)

with n = n_LoS when the segment crosses nothing and n_NLoS otherwise, M ~ N(0, sigma^2
of LoS or NLoS). The fit follows the paper (Sect. 3, Fig. 4):

1. **Moving average.** Each link's RSS series (one receiver, one peer, in time order) is
   smoothed by a centred moving average of ``window`` W samples (default
   :data:`DEFAULT_WINDOW` = 9, odd). A series is cut where the wall crossings change, so
   that no window straddles the step of a wall; near the ends of a cut the window
   shrinks symmetrically (k = 2h + 1 samples, so a linear trend is not biased), and the
   end samples themselves (k = 1) carry no information.
2. **Multipath variance.** The fast fading is raw - smoothed. For iid noise,
   var(raw - MA_k) = sigma^2 (1 - 1/k), so per class sigma^2 = sum r_i^2 / sum (1 - 1/k_i)
   (exactly "divide by 1 - 1/W" where every window is whole). Before smoothing, the
   fitted model mean is taken out of the series (the residual e = raw - model is
   smoothed instead of raw), which removes what the moving average makes of the model's
   own curvature (log d near a peer, a peer moving) and leaves the same fast fading
   otherwise. Where a class has fewer than :data:`MIN_SMOOTHED` usable samples (no
   series, no repeats), sigma^2 comes from the regression residuals instead,
   sum r^2 / (n - sum of leverages); the result says which.
3. **Path loss by least squares.** P_tx and L0 are not separately identifiable; the fit
   estimates a = P_tx - L0 and reports L0 = P_tx - a with P_tx from the prior. One
   linear least squares over both classes, columns
   ``[1, -10 log10 d * is_los, -10 log10 d * is_nlos, -n_walls, -n_glass]`` (a shared by
   LoS and NLoS), weighted by 1 / sigma^2 of each sample's class (the classes differ in
   variance; with equal variances this is ordinary least squares). Standard errors are
   from the covariance of the estimate, s^2 (X^T W X)^-1 with s^2 the weighted residual
   variance (sigma_resid^2 (X^T X)^-1 for equal weights). A column the data cannot
   identify (no glass crossed, no NLoS samples, collinear with the others) keeps its
   prior value, and a wall or glass attenuation that comes out negative is held at 0;
   the result's notes say so.

Everything is vectorised: one sort, cumulative sums, a 5 x 5 normal matrix; about a
second for a million samples (``bench/fit.py``). Computing the wall crossings of the
samples (:func:`crossings`, :func:`fleet.signal.wall_crossings`) is the larger cost.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, DTypeLike

from .errors import FleetError, ScenarioError
from .grid import Grid
from .signal import SignalParams, wall_crossings

__all__ = [
    "DEFAULT_WINDOW",
    "MIN_SMOOTHED",
    "FitError",
    "FitSamples",
    "FitResult",
    "PARAM_NAMES",
    "moving_average",
    "fit_path_loss",
    "fit_measurements",
    "crossings",
    "pair_links",
    "transmitter_links",
    "model_rss",
    "first_outside",
    "report_samples",
]

DEFAULT_WINDOW = 9  # [samples] of the moving average (odd)
MIN_SMOOTHED = 30  # samples with a window of >= 3 a class needs for the moving-average variance
MAX_STEP = 2.0  # [m] a receiver jump that cuts a transmitter's series (transmitter_links)

PARAM_NAMES = tuple(f.name for f in fields(SignalParams))
_COLS = ("l0_db", "n_los", "n_nlos", "wall_db", "glass_db")  # unknowns of the regression (l0 via a)


class FitError(FleetError):
    """The measurements cannot be fitted (too few, not finite, no decay with distance)."""


@dataclass(frozen=True, eq=False)
class FitSamples:
    """Per-sample values behind a fit (input order, all (N,)), for figures like Fig. 4(b).

    ``smoothed`` is the moving average of the raw RSS (equal to ``rss`` where the window
    is 1 sample); ``model`` the fitted mean RSS.
    """

    distance: np.ndarray
    n_walls: np.ndarray
    n_glass: np.ndarray
    rss: np.ndarray
    smoothed: np.ndarray
    window: np.ndarray  # samples in each sample's moving-average window
    model: np.ndarray

    @property
    def los(self) -> np.ndarray:
        return (self.n_walls + self.n_glass) == 0


@dataclass(frozen=True, eq=False)
class FitResult:
    """A fitted signal model.

    params: the fitted :class:`SignalParams` (P_tx and gamma from the prior, and every
    parameter the data could not identify). stderr: standard error per parameter name,
    ``None`` where the value is not fitted. fitted: the names fitted from the data.
    sigma2_method: per class ("los", "nlos") "moving average", "regression residuals" or
    "prior". rmse: root mean square of raw RSS - fitted mean [dB].
    """

    params: SignalParams
    prior: SignalParams
    stderr: Mapping[str, float | None]
    fitted: tuple[str, ...]
    rmse: float
    n_samples: int
    n_samples_los: int
    n_samples_nlos: int
    window: int
    sigma2_method: Mapping[str, str]
    notes: tuple[str, ...] = ()
    held: tuple[str, ...] = ()  # parameters held at a bound (an attenuation fitted < 0 -> 0)
    samples: FitSamples | None = field(default=None, repr=False)

    def table(self) -> list[tuple[str, float, float | None, float]]:
        """Rows (name, fitted, std err or None, prior) in :data:`PARAM_NAMES` order."""
        p, q = asdict(self.params), asdict(self.prior)
        return [(k, float(p[k]), self.stderr.get(k), float(q[k])) for k in PARAM_NAMES]


# --------------------------------------------------------------------------- helpers


def _as_1d(name: str, v: ArrayLike, n: int | None = None, dtype: DTypeLike = float) -> np.ndarray:
    a = np.asarray(v, dtype=dtype).reshape(-1) if np.ndim(v) <= 1 else None
    if a is None:
        raise FitError(f"{name}: expected a 1-d array, got shape {np.shape(v)}")
    if n is not None and a.shape[0] != n:
        raise FitError(f"{name}: {a.shape[0]} values, expected {n}")
    return a


def _points(name: str, v: ArrayLike) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2:
        raise FitError(f"{name}: expected an (N, 2) array of points, got shape {a.shape}")
    return a


def model_rss(params: SignalParams, distance: ArrayLike, n_walls: ArrayLike, n_glass: ArrayLike) -> np.ndarray:
    """Mean RSS [dBm] of eq. 1 for given distances [m] and wall crossings."""
    d = np.maximum(np.asarray(distance, float), 1.0)
    nw = np.asarray(n_walls)
    ng = np.asarray(n_glass)
    n = np.where((nw + ng) > 0, params.n_nlos, params.n_los)
    return params.tx_power_dbm - (params.l0_db + 10.0 * n * np.log10(d) + nw * params.wall_db + ng * params.glass_db)


def crossings(grids: Sequence[Grid], epoch: ArrayLike, tx: ArrayLike, rx: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Concrete and glass crossings (two (N,) int arrays) of each segment tx -> rx on the
    grid in force for it: ``grids[epoch[i]]`` (obstacle walls appear during a mission)."""
    tx = _points("tx", tx)
    rx = _points("rx", rx)
    n = tx.shape[0]
    epoch = _as_1d("epoch", epoch, n, np.int64)
    nc = np.zeros(n, np.int64)
    ng = np.zeros(n, np.int64)
    for k, g in enumerate(grids):
        sel = np.flatnonzero(epoch == k)
        if len(sel):
            nc[sel], ng[sel] = wall_crossings(g, tx[sel], rx[sel])
    return nc, ng


def report_samples(
    reports: Sequence[Mapping[str, Any]], ids: dict[tuple[str, str], int] | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The samples of RSS reports (``fleet.RssReport`` dicts), one per measurement:
    transmitter = the peer, receiver = the reporting robot.

    Returns tx (M, 2), rx (M, 2) [m], rss (M,) [dBm], time (M,) [s] and link (M,) int:
    one series per (receiving robot, peer). ``ids`` maps (robot, peer) to its link id
    and is extended in place, so that calls on successive reports (an online refit)
    number the series as one call on all of them would.
    """
    ids = {} if ids is None else ids
    m = sum(len(r["measurements"]) for r in reports)
    tx = np.empty((m, 2))
    rx = np.empty((m, 2))
    rss = np.empty(m)
    t = np.empty(m)
    link = np.empty(m, np.int64)
    k = 0
    for r in reports:
        pos = r["position"]
        for meas in r["measurements"]:
            tx[k] = meas["position"]
            rx[k] = pos
            rss[k] = meas["rss_dbm"]
            t[k] = r["sim_time"]
            link[k] = ids.setdefault((r["robot"], meas["peer"]), len(ids))
            k += 1
    return tx, rx, rss, t, link


def first_outside(width: float, height: float, origin: Sequence[float], points: ArrayLike) -> int | None:
    """Index of the first point (N, 2) outside the map rectangle (borders included in
    the map), or None."""
    p = np.asarray(points, float).reshape(-1, 2)
    x0, y0 = float(origin[0]), float(origin[1])
    bad = ~((p[:, 0] >= x0) & (p[:, 0] <= x0 + width) & (p[:, 1] >= y0) & (p[:, 1] <= y0 + height))
    idx = np.flatnonzero(bad)
    return int(idx[0]) if len(idx) else None


def _group_ids(keys: np.ndarray) -> np.ndarray:
    """Integer id per row of ``keys`` (N, K): equal rows, equal ids."""
    if keys.shape[0] == 0:
        return np.zeros(0, np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    return inv.reshape(-1).astype(np.int64)


def pair_links(tx: ArrayLike, rx: ArrayLike, decimals: int = 2) -> np.ndarray:
    """Link ids for measurements without time: one per (transmitter, receiver) pair of
    positions rounded to ``decimals`` (default cm); repeated samples of a pair form its
    series (in input order)."""
    tx = _points("tx", tx)
    rx = _points("rx", rx)
    return _group_ids(np.round(np.hstack([tx, rx]), decimals))


def transmitter_links(tx: ArrayLike, rx: ArrayLike, time: ArrayLike, max_step: float = MAX_STEP, decimals: int = 2) -> np.ndarray:
    """Link ids for timed measurements without a link column: the samples of one
    transmitter position (a fixed access point, as in the paper's survey, Fig. 4(a)) in
    time order, cut wherever the receiver jumps more than ``max_step`` [m] between
    consecutive samples (another walk, another receiver)."""
    tx = _points("tx", tx)
    rx = _points("rx", rx)
    n = tx.shape[0]
    time = _as_1d("time", time, n)
    g = _group_ids(np.round(tx, decimals))
    idx = np.lexsort((np.arange(n), time, g))
    start = np.ones(n, bool)
    if n > 1:
        gs = g[idx]
        r = rx[idx]
        jump = np.hypot(*(r[1:] - r[:-1]).T) > max_step
        start[1:] = (gs[1:] != gs[:-1]) | jump
    out = np.empty(n, np.int64)
    out[idx] = np.cumsum(start) - 1
    return out


# --------------------------------------------------------------------------- smoothing


@dataclass(frozen=True, eq=False)
class _Smoothing:
    order: np.ndarray  # permutation: samples sorted by (link, order)
    run: np.ndarray  # run id per sorted position
    h: np.ndarray  # half window per sorted position
    cut: np.ndarray  # bool per sorted position: a run starts here


def _runs(link: np.ndarray, order: np.ndarray, window: int, breaks: np.ndarray | None, symmetric: bool) -> _Smoothing:
    n = link.shape[0]
    idx = np.lexsort((np.arange(n), order, link))
    start = np.ones(n, bool)
    if n > 1:
        ls = link[idx]
        start[1:] = ls[1:] != ls[:-1]
        if breaks is not None:
            bs = breaks[idx]
            start[1:] |= bs[1:] != bs[:-1]
    run = np.cumsum(start) - 1
    first = np.flatnonzero(start)
    end = np.append(first[1:], n)  # exclusive
    i = np.arange(n)
    before = i - first[run]
    after = end[run] - 1 - i
    half = window // 2
    if symmetric:
        h = np.minimum(np.minimum(before, after), half)
        return _Smoothing(idx, run, h, start)
    # Truncated windows (series without a trend: repeats of one pair): lo/hi per side.
    return _Smoothing(idx, run, np.stack([np.minimum(before, half), np.minimum(after, half)]), start)


def _apply(sm: _Smoothing, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(smoothed (N,), window size (N,)) in input order."""
    n = values.shape[0]
    v = values[sm.order]
    cs = np.concatenate(([0.0], np.cumsum(v - v.mean() if n else v)))
    i = np.arange(n)
    if sm.h.ndim == 1:
        lo, hi = sm.h, sm.h
    else:
        lo, hi = sm.h[0], sm.h[1]
    k = lo + hi + 1
    s = (cs[i + hi + 1] - cs[i - lo]) / k + (v.mean() if n else 0.0)
    out = np.empty(n)
    out[sm.order] = s
    size = np.empty(n, np.int64)
    size[sm.order] = k
    return out, size


def moving_average(
    values: ArrayLike, link: ArrayLike, order: ArrayLike | None = None, window: int = DEFAULT_WINDOW, breaks: ArrayLike | None = None, symmetric: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Centred moving average of ``values`` along each series.

    link: (N,) int series id; order: (N,) sort key within a series (time; default input
    order); breaks: optional (N,) int code, a series is also cut where it changes between
    consecutive samples (the wall crossings). ``symmetric`` windows shrink evenly near
    the ends of a run (no bias on a linear trend; k = 1 at the ends); otherwise they are
    truncated at the ends. Returns (smoothed (N,), window size k (N,) int).
    """
    v = _as_1d("values", values)
    n = v.shape[0]
    link = _as_1d("link", link, n, np.int64)
    order = np.arange(n, dtype=float) if order is None else _as_1d("order", order, n)
    if breaks is not None:
        breaks = _as_1d("breaks", breaks, n, np.int64)
    _check_window(window)
    return _apply(_runs(link, order, window, breaks, symmetric), v)


def _check_window(window: object) -> None:
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 3 or window % 2 == 0:
        raise FitError(f"window: the moving average needs an odd number of samples >= 3, got {window!r}")


# --------------------------------------------------------------------------- regression


def _identify(G: np.ndarray, free: list[int]) -> tuple[list[int], list[int]]:
    """Columns of ``free`` (in order) kept while they add rank to the normal matrix G;
    the rest are collinear with those before them."""
    d = np.sqrt(np.maximum(np.diag(G), 0.0))
    keep: list[int] = []
    drop: list[int] = []
    for c in free:
        if d[c] <= 0:
            drop.append(c)
            continue
        trial = keep + [c]
        sub = G[np.ix_(trial, trial)] / np.outer(d[trial], d[trial])
        if np.linalg.eigvalsh(sub)[0] > 1e-9:
            keep = trial
        else:
            drop.append(c)
    return keep, drop


def _wls(X: np.ndarray, y: np.ndarray, w: np.ndarray, free: list[int], beta_fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least squares over columns ``free``; the others fixed at beta_fixed."""
    fixed = [c for c in range(X.shape[1]) if c not in free]
    target = y - X[:, fixed] @ beta_fixed[fixed] if fixed else y
    Xf = X[:, free]
    Xw = Xf * w[:, None]
    G = Xw.T @ Xf
    Ginv = np.linalg.inv(G)
    bf = Ginv @ (Xw.T @ target)
    beta = beta_fixed.copy()
    beta[free] = bf
    return beta, Ginv


def _class_sigma2_smoothed(e: np.ndarray, size: np.ndarray, sm_order: np.ndarray, mask: np.ndarray) -> tuple[float, float, int] | None:
    """Moving-average variance of one class: (sigma2, stderr, samples used) or None."""
    use = mask & (size >= 3)
    m = int(use.sum())
    if m < MIN_SMOOTHED:
        return None
    r2 = e[use] ** 2
    c = 1.0 - 1.0 / size[use]
    s2 = float(r2.sum() / c.sum())
    # Standard error by batch means over the series order: neighbouring residuals of a
    # moving average are correlated, so the iid chi-square formula would be too small.
    srt = use[sm_order]
    seq = sm_order[srt]
    b = min(20, m // 50)
    if b >= 5:
        parts = np.array_split(np.arange(m), b)
        r2s = e[seq] ** 2
        cs = 1.0 - 1.0 / size[seq]
        ratios = np.array([r2s[p].sum() / cs[p].sum() for p in parts])
        se = float(ratios.std(ddof=1) / math.sqrt(b))
    else:
        se = s2 * math.sqrt(2.0 / c.sum())
    return s2, se, m


@dataclass(frozen=True, eq=False)
class _Data:
    """Stage 0, the validated measurements: (N,) arrays and the LoS / NLoS split."""

    d: np.ndarray  # distance [m]
    nw: np.ndarray  # concrete crossings (int)
    ng: np.ndarray  # glass crossings (int)
    rss: np.ndarray  # [dBm]
    los: np.ndarray  # bool: the segment crosses nothing
    nlos: np.ndarray

    @property
    def n(self) -> int:
        return int(self.rss.shape[0])

    @property
    def n_los(self) -> int:
        return int(self.los.sum())

    @property
    def n_nlos(self) -> int:
        return int(self.nlos.sum())


def _validate(distance: ArrayLike, n_walls: ArrayLike, n_glass: ArrayLike, rss: ArrayLike) -> _Data:
    r = _as_1d("rss", rss)
    n = r.shape[0]
    d = _as_1d("distance", distance, n)
    nw = _as_1d("n_walls", n_walls, n, np.int64)
    ng = _as_1d("n_glass", n_glass, n, np.int64)
    for name, a in (("rss", r), ("distance", d)):
        bad = np.flatnonzero(~np.isfinite(a))
        if len(bad):
            raise FitError(f"{name}: sample {int(bad[0])} is not a finite number")
    if (d < 0).any() or (nw < 0).any() or (ng < 0).any():
        raise FitError("distances and wall crossings must be >= 0")
    if n < 3:
        raise FitError(f"{n} measurements: at least 3 are needed to fit the path loss")
    nlos = (nw + ng) > 0
    return _Data(d, nw, ng, r, ~nlos, nlos)


@dataclass(frozen=True, eq=False)
class _Identified:
    """Stage 1, what the data can identify: the design matrix and the columns fitted."""

    X: np.ndarray  # (N, 5) columns of _COLS: [1, -10 log10 d * LoS, -10 log10 d * NLoS, -n_walls, -n_glass]
    beta_prior: np.ndarray  # (5,) the prior's value per column (a = P_tx - L0 first)
    free: tuple[int, ...]  # columns fitted from the data, in order
    notes: tuple[str, ...]  # why each other column keeps the prior


def _identify_parameters(data: _Data, prior: SignalParams) -> _Identified:
    """The design matrix, and which of its columns the data identify: what the data say
    nothing about (no sample of the kind, collinear with the columns before) keeps the prior."""
    n, los, nlos, nw, ng = data.n, data.los, data.nlos, data.nw, data.ng
    L = -10.0 * np.log10(np.maximum(data.d, 1.0))
    X = np.empty((n, 5))
    X[:, 0] = 1.0
    X[:, 1] = L * los
    X[:, 2] = L * nlos
    X[:, 3] = -nw
    X[:, 4] = -ng
    beta_prior = np.array([prior.tx_power_dbm - prior.l0_db, prior.n_los, prior.n_nlos, prior.wall_db, prior.glass_db])
    notes: list[str] = []
    candidates = []
    reasons = {
        1: "no LoS samples" if data.n_los == 0 else None,
        2: "no NLoS samples" if data.n_nlos == 0 else None,
        3: "no sample crosses a concrete wall" if not (nw > 0).any() else None,
        4: "no glass crossings" if not (ng > 0).any() else None,
    }
    for c in range(5):
        if reasons.get(c):
            notes.append(f"{_COLS[c]}: {reasons[c]}; kept the prior {beta_prior[c]:g}")
        else:
            candidates.append(c)
    free, collinear = _identify(X.T @ X, candidates)
    for c in collinear:
        notes.append(f"{_COLS[c]}: not separable from the other parameters in these data; kept the prior {beta_prior[c]:g}")
    if 0 not in free:
        raise FitError("the measurements do not determine the transmit power budget P_tx - L0")
    if n - len(free) < 2:
        raise FitError(f"{n} measurements are too few to fit {len(free)} parameters")
    return _Identified(X, beta_prior, tuple(free), tuple(notes))


def _series(data: _Data, link: ArrayLike | None, order: ArrayLike | None, window: int, symmetric: bool) -> _Smoothing | None:
    """The series of the moving average (None without ``link``), cut where the wall crossings change."""
    if link is None:
        return None
    n = data.n
    link_a = _as_1d("link", link, n, np.int64)
    order_a = np.arange(n, dtype=float) if order is None else _as_1d("order", order, n)
    if not np.isfinite(order_a).all():
        raise FitError("order: times must be finite")
    breaks = data.nw * (int(data.ng.max()) + 1) + data.ng
    return _runs(link_a, order_a, window, breaks, symmetric)


@dataclass(frozen=True, eq=False)
class _Solution:
    """Stage 2, one weighted least-squares solution."""

    beta: np.ndarray  # (5,) every column: fitted, or its (prior or held) fixed value
    Ginv: np.ndarray  # inverse normal matrix of the free columns
    free: tuple[int, ...]
    w: np.ndarray  # (N,) the weights it was solved with


class _Solver:
    """Weighted least squares with the attenuations bounded below by 0.

    State: the columns still free, the fixed value of each other column, the columns
    held at 0 (a wall or glass attenuation that came out negative leaves the free set
    for good, so later solves keep it at 0) and the notes saying so.
    """

    def __init__(self, ident: _Identified, y: np.ndarray) -> None:
        self.X = ident.X
        self.y = y
        self.fixed = ident.beta_prior.copy()
        self.free = list(ident.free)
        self.held: list[int] = []
        self.notes: list[str] = []

    def solve(self, w: np.ndarray) -> _Solution:
        while True:
            beta, Ginv = _wls(self.X, self.y, w, self.free, np.where(np.isin(np.arange(5), self.free), 0.0, self.fixed))
            neg = [c for c in self.free if c in (3, 4) and beta[c] < 0]
            if not neg:
                return _Solution(beta, Ginv, tuple(self.free), w)
            c = neg[0]
            self.notes.append(f"{_COLS[c]}: the least-squares value {beta[c]:.3g} dB is negative; held at 0")
            self.free = [f for f in self.free if f != c]
            self.fixed[c] = 0.0
            self.held.append(c)


@dataclass(frozen=True)
class _Variances:
    """Stage 3, the multipath variance per class ("los", "nlos"): value, standard error, method."""

    sigma2: dict[str, float]
    se2: dict[str, float | None]
    method: dict[str, str]

    def weights(self, los: np.ndarray) -> np.ndarray:
        # Noise-free data (sigma2 = 0) would give infinite weights: floor them.
        return np.where(los, 1.0 / max(self.sigma2["los"], 1e-12), 1.0 / max(self.sigma2["nlos"], 1e-12))


def _variances(data: _Data, X: np.ndarray, sol: _Solution, sm: _Smoothing | None, prior: SignalParams, window: int) -> _Variances:
    """sigma2, se2 and method per class, from the residuals of the fit ``sol``: the
    moving average of the residual series (raw - model, so that the model's own trend
    is not smoothed into the fading), else the regression residuals, else the prior."""
    sigma2 = {"los": prior.sigma2_los, "nlos": prior.sigma2_nlos}
    se2: dict[str, float | None] = {"los": None, "nlos": None}
    method = {"los": "prior", "nlos": "prior"}
    n = data.n
    resid = data.rss - X @ sol.beta
    size = np.ones(n, np.int64)
    e_fast = np.zeros(n)
    if sm is not None:
        smooth_e, size = _apply(sm, resid)
        e_fast = resid - smooth_e
    Xf = X[:, list(sol.free)]
    lev = np.einsum("ij,jk,ik->i", Xf, sol.Ginv, Xf) * sol.w
    for cls, mask, cnt in (("los", data.los, data.n_los), ("nlos", data.nlos, data.n_nlos)):
        if cnt == 0:
            continue
        got = _class_sigma2_smoothed(e_fast, size, sm.order, mask) if sm is not None else None
        if got is not None:
            sigma2[cls], se2[cls], used = got
            method[cls] = f"moving average (W = {window}, {used} samples)"
            continue
        dof = float(cnt - lev[mask].sum())
        if dof >= 2:
            s2 = float((resid[mask] ** 2).sum() / dof)
            sigma2[cls] = s2
            se2[cls] = s2 * math.sqrt(2.0 / dof)
            method[cls] = "regression residuals"
    return _Variances(sigma2, se2, method)


@dataclass(frozen=True, eq=False)
class _Estimate:
    """Stage 4, the final solution's standard errors and fitted mean."""

    se_beta: dict[int, float]  # standard error per free column
    model: np.ndarray  # (N,) fitted mean RSS
    resid: np.ndarray  # (N,) raw - model


def _standard_errors(data: _Data, X: np.ndarray, sol: _Solution) -> _Estimate:
    """s^2 (X^T W X)^-1 with s^2 the weighted residual variance."""
    model = X @ sol.beta
    resid = data.rss - model
    dof = data.n - len(sol.free)
    s2w = float((sol.w * resid**2).sum() / dof)
    cov = s2w * sol.Ginv
    se_beta = {c: float(math.sqrt(max(cov[k, k], 0.0))) for k, c in enumerate(sol.free)}
    return _Estimate(se_beta, model, resid)


def _fitted_params(beta: np.ndarray, free: tuple[int, ...], sigma2: Mapping[str, float], prior: SignalParams) -> SignalParams:
    for c, name in ((1, "n_los"), (2, "n_nlos")):
        if c in free and beta[c] <= 0:
            raise FitError(
                f"{name}: the fitted exponent {beta[c]:.3g} is not positive: the RSS does not fall with distance "
                "(are the transmitter and receiver positions right?)"
            )
    p_tx = prior.tx_power_dbm
    vals = dict(
        tx_power_dbm=p_tx,
        l0_db=float(p_tx - beta[0]),
        n_los=float(beta[1]),
        n_nlos=float(beta[2]),
        wall_db=float(beta[3]),
        glass_db=float(beta[4]),
        sigma2_los=float(sigma2["los"]),
        sigma2_nlos=float(sigma2["nlos"]),
        gamma_dbm=prior.gamma_dbm,
    )
    try:
        return SignalParams(**vals)
    except ScenarioError as e:
        # A salvaged or short log can identify a model no building has (an exponent
        # near 0): say so as a fit failure, which the tools report with the file.
        raise FitError(f"the fitted model is outside the physical range ({e}): the data cannot identify it") from None


def _variance_notes(data: _Data, var: _Variances, smoothed: bool, prior: SignalParams) -> list[str]:
    notes = []
    for cls, cnt in (("los", data.n_los), ("nlos", data.n_nlos)):
        label = "LoS" if cls == "los" else "NLoS"
        if var.method[cls] == "regression residuals":
            why = f"fewer than {MIN_SMOOTHED} {label} samples in smoothed series" if smoothed else "no series or repeated samples to smooth"
            notes.append(f"sigma2_{cls}: {why}; estimated from the regression residuals instead")
        elif var.method[cls] == "prior":
            why = f"no {label} samples" if cnt == 0 else f"too few {label} samples"
            notes.append(f"sigma2_{cls}: {why}; kept the prior {getattr(prior, 'sigma2_' + cls):g}")
    return notes


def fit_path_loss(
    distance: ArrayLike,
    n_walls: ArrayLike,
    n_glass: ArrayLike,
    rss: ArrayLike,
    *,
    link: ArrayLike | None = None,
    order: ArrayLike | None = None,
    prior: SignalParams | None = None,
    window: int = DEFAULT_WINDOW,
    symmetric: bool = True,
) -> FitResult:
    """Fit eq. 1 to N measurements (see the module docstring for the method).

    distance [m], n_walls, n_glass (crossings of each segment), rss [dBm]: (N,) arrays.
    link: (N,) int series id (one per receiver and peer; None: no series, sigma^2 from
    the regression residuals); order: (N,) time within a series (default input order);
    symmetric: shrink windows evenly near the ends of a series (for series in time; use
    False for repeats of one position pair, which have no trend). prior: P_tx, gamma and
    whatever the data cannot identify (default :class:`SignalParams`).

    Stages: validate, identify (design matrix, columns the data determine), the series
    of the moving average, then 1) ordinary least squares, 2) the multipath variance
    per class from its residuals, 3) the fit weighted by it (once more when a variance
    came from the regression residuals, which depend on the fit), 4) standard errors.
    """
    prior = prior or SignalParams()
    _check_window(window)
    data = _validate(distance, n_walls, n_glass, rss)
    ident = _identify_parameters(data, prior)
    sm = _series(data, link, order, window, symmetric)
    solver = _Solver(ident, data.rss)
    sol = solver.solve(np.ones(data.n))
    var = _variances(data, ident.X, sol, sm, prior, window)
    sol = solver.solve(var.weights(data.los))
    if any(m == "regression residuals" for m in var.method.values()):
        var = _variances(data, ident.X, sol, sm, prior, window)  # residual variances of the final fit
        sol = solver.solve(var.weights(data.los))
    est = _standard_errors(data, ident.X, sol)
    params = _fitted_params(sol.beta, sol.free, var.sigma2, prior)

    stderr: dict[str, float | None] = {k: None for k in PARAM_NAMES}
    fitted = []
    for c in sol.free:
        stderr[_COLS[c]] = est.se_beta[c]
        fitted.append(_COLS[c])
    for cls in ("los", "nlos"):
        if var.method[cls] != "prior":
            stderr[f"sigma2_{cls}"] = var.se2[cls]
            fitted.append(f"sigma2_{cls}")
    if sm is not None:
        smoothed, size = _apply(sm, data.rss)
    else:
        smoothed, size = data.rss.copy(), np.ones(data.n, np.int64)
    return FitResult(
        params=params,
        prior=prior,
        stderr=stderr,
        fitted=tuple(k for k in PARAM_NAMES if k in fitted),
        rmse=float(math.sqrt(np.mean(est.resid**2))),
        n_samples=data.n,
        n_samples_los=data.n_los,
        n_samples_nlos=data.n_nlos,
        window=int(window),
        sigma2_method=dict(var.method),
        notes=ident.notes + tuple(solver.notes) + tuple(_variance_notes(data, var, sm is not None, prior)),
        held=tuple(_COLS[c] for c in solver.held),
        samples=FitSamples(data.d, data.nw, data.ng, data.rss, smoothed, size, est.model),
    )


def fit_measurements(
    grids: Grid | Sequence[Grid],
    tx: ArrayLike,
    rx: ArrayLike,
    rss: ArrayLike,
    *,
    epoch: ArrayLike | None = None,
    link: ArrayLike | None = None,
    order: ArrayLike | None = None,
    prior: SignalParams | None = None,
    window: int = DEFAULT_WINDOW,
    symmetric: bool = True,
) -> FitResult:
    """:func:`fit_path_loss` of measurements given as positions: transmitter ``tx`` and
    receiver ``rx`` (N, 2) [m], the wall crossings counted on ``grids[epoch[i]]`` (a
    single grid: all samples on it)."""
    tx = _points("tx", tx)
    rx = _points("rx", rx)
    if tx.shape != rx.shape:
        raise FitError(f"tx and rx: {tx.shape[0]} and {rx.shape[0]} points")
    if isinstance(grids, Grid):
        grids = [grids]
    if epoch is None:
        epoch = np.zeros(tx.shape[0], np.int64)
    nc, ng = crossings(grids, epoch, tx, rx)
    d = np.hypot(*(rx - tx).T)
    return fit_path_loss(d, nc, ng, rss, link=link, order=order, prior=prior, window=window, symmetric=symmetric)
