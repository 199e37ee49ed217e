"""Online refit of the path-loss model while the robots deploy (the paper's closing
outlook, Sect. 8: "fit the signal propagation parameters while the robots are
deploying").

The base station keeps the robots' RSS samples in a rolling window and refits eq. 1
with the estimator of ``fleet fit`` (:func:`fleet.fit.fit_path_loss`: moving average
per (receiving robot, peer) series, joint weighted least squares, the prior for what
the data cannot identify). The work per refit is bounded by the window: each sample's
distance and wall crossings are computed once, when it arrives
(:meth:`SampleWindow.add`), and a refit is one fit over at most ``capacity`` samples.

A refit matters to the mission only through the links its remaining plan relies on:
:func:`broken_legs` says which legs of the plan lose their coverage (their target no
longer reaches the base station through the leg's coverage sources) under the fitted
model; the base station replans the remaining goals when there are any.

Pure: arrays and dataclasses in, dataclasses out; no I/O, no clocks.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from .errors import FleetError
from .fit import DEFAULT_WINDOW, FitResult, fit_path_loss
from .grid import Grid
from .signal import SIGNAL_BOUNDS, SignalParams, linked_from_counts, max_link_range, wall_crossings

__all__ = ["RefitConfig", "CrossingMemo", "SampleWindow", "refit", "refit_due", "planning_model", "broken_legs", "DEFAULT_CAPACITY", "LOSS_PARAMS"]

DEFAULT_CAPACITY = 20_000  # [samples] in the rolling window
_SEEN_MAX = 200_000  # segments whose crossings are remembered


@dataclass(frozen=True)
class RefitConfig:
    """When and on what the base station refits (``--refit``).

    every_reports: K, refit after K RSS reports (one per robot and tick) since the last;
    every_seconds: S, or after S simulated seconds, whichever comes first;
    min_los, min_nlos: samples of each class the window needs before any refit;
    capacity: samples kept (the oldest leave first); window: the moving average's W;
    margin: Z, the plans made with a fit use it made pessimistic by Z standard errors
    (:func:`planning_model`; 0: the fit itself).
    """

    every_reports: int = 200
    every_seconds: float = 5.0
    min_los: int = 100
    min_nlos: int = 100
    capacity: int = DEFAULT_CAPACITY
    window: int = DEFAULT_WINDOW
    margin: float = 1.0

    def __post_init__(self) -> None:
        for name in ("every_reports", "min_los", "min_nlos", "capacity"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise FleetError(f"refit {name}: expected an integer >= 1, got {v!r}")
        if not (isinstance(self.every_seconds, (int, float)) and math.isfinite(self.every_seconds) and self.every_seconds > 0):
            raise FleetError(f"refit every_seconds: expected a finite number > 0, got {self.every_seconds!r}")
        if isinstance(self.margin, bool) or not (isinstance(self.margin, (int, float)) and math.isfinite(self.margin) and 0 <= self.margin <= 10):
            raise FleetError(f"refit margin: expected a number of standard errors in [0, 10], got {self.margin!r}")
        if self.capacity < self.min_los + self.min_nlos:
            raise FleetError(f"refit capacity: {self.capacity} samples cannot hold min_los + min_nlos = {self.min_los + self.min_nlos}")


class CrossingMemo:
    """Wall crossings (:func:`fleet.signal.wall_crossings`) by exact segment, each counted
    once on the grid it was counted on; a new grid, or more than ``_SEEN_MAX`` segments
    kept, and they are counted anew. The counts do not depend on the signal model."""

    def __init__(self) -> None:
        self._grid: Grid | None = None
        self._seen: dict[bytes, tuple[int, int]] = {}

    def __len__(self) -> int:
        return len(self._seen)

    def counts(self, grid: Grid, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(concrete, glass) crossings, two (M,) int64 arrays, of the segments p -> q (M, 2)."""
        if grid is not self._grid or len(self._seen) > _SEEN_MAX:
            self._grid, self._seen = grid, {}
        keys = [a.tobytes() + b.tobytes() for a, b in zip(p, q)]
        new: dict[bytes, int] = {}
        for k, key in enumerate(keys):
            if key not in self._seen:
                new.setdefault(key, k)
        if new:
            idx = list(new.values())
            nc, ng = wall_crossings(grid, p[idx], q[idx])
            self._seen.update(zip(new, zip(nc.tolist(), ng.tolist())))
        got = np.array([self._seen[key] for key in keys], np.int64).reshape(-1, 2)
        return got[:, 0], got[:, 1]


class SampleWindow:
    """The last ``capacity`` RSS samples, with their distance and wall crossings.

    A ring buffer: adding is O(samples added) plus their wall crossings; the arrays a
    refit reads are at most ``capacity`` long, whatever the mission's length.
    """

    def __init__(self, capacity: int = DEFAULT_CAPACITY):
        self.capacity = int(capacity)
        self.d = np.zeros(self.capacity)
        self.nw = np.zeros(self.capacity, np.int64)
        self.ng = np.zeros(self.capacity, np.int64)
        self.rss = np.zeros(self.capacity)
        self.link = np.zeros(self.capacity, np.int64)
        self.t = np.zeros(self.capacity)
        self.total = 0  # samples ever added
        # Robots that stand (relays, robots waiting) repeat the same segments tick after tick.
        self._crossings = CrossingMemo()

    def __len__(self) -> int:
        return min(self.total, self.capacity)

    def add(self, grid: Grid, tx: ArrayLike, rx: ArrayLike, rss: ArrayLike, t: ArrayLike, link: ArrayLike) -> None:
        """Samples: transmitter and receiver (M, 2) [m], rss (M,) [dBm], time (M,) [s],
        link (M,) int series id; the crossings are counted on ``grid``."""
        tx = np.asarray(tx, float).reshape(-1, 2)
        rx = np.asarray(rx, float).reshape(-1, 2)
        m = tx.shape[0]
        if m == 0:
            return
        nc, ng = self._crossings.counts(grid, tx, rx)
        d = np.hypot(*(rx - tx).T)
        cols: tuple[np.ndarray, ...] = (d, nc, ng, np.asarray(rss, float), np.asarray(link, np.int64), np.asarray(t, float))
        if m > self.capacity:  # only the newest fit
            cols = tuple(c[-self.capacity :] for c in cols)
            m = self.capacity
        pos = (self.total + np.arange(m)) % self.capacity
        for store, c in zip((self.d, self.nw, self.ng, self.rss, self.link, self.t), cols):
            store[pos] = c
        self.total += m

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(distance, n_walls, n_glass, rss, link, time) of the samples held, oldest first."""
        n = len(self)
        if self.total <= self.capacity:
            idx = np.arange(n)
        else:
            idx = (self.total + np.arange(n)) % self.capacity
        return self.d[idx], self.nw[idx], self.ng[idx], self.rss[idx], self.link[idx], self.t[idx]

    def counts(self) -> tuple[int, int]:
        """(LoS samples, NLoS samples) held."""
        n = len(self)
        nlos = int(((self.nw[:n] + self.ng[:n]) > 0).sum())
        return n - nlos, nlos


def refit_due(cfg: RefitConfig, samples: SampleWindow, reports_since: int, seconds_since: float) -> bool:
    """Whether a refit is due: K reports or S seconds since the last, and enough LoS and
    NLoS samples held."""
    if reports_since < cfg.every_reports and seconds_since < cfg.every_seconds - 1e-9:
        return False
    los, nlos = samples.counts()
    return los >= cfg.min_los and nlos >= cfg.min_nlos


def refit(samples: SampleWindow, prior: SignalParams, window: int = DEFAULT_WINDOW) -> FitResult:
    """:func:`fleet.fit.fit_path_loss` of the samples held (series per link in time
    order, symmetric windows, as ``fleet fit`` fits a mission log). Raises
    :class:`fleet.fit.FitError` when the samples cannot identify a model."""
    d, nw, ng, rss, link, t = samples.arrays()
    return fit_path_loss(d, nw, ng, rss, link=link, order=t, prior=prior, window=window, symmetric=True)


LOSS_PARAMS = ("l0_db", "n_los", "n_nlos", "wall_db", "glass_db")  # eq. 1's loss terms: each larger is a weaker link
_UPPER = {name: hi for name, _, hi in SIGNAL_BOUNDS}


def planning_model(fit: FitResult, margin: float) -> SignalParams:
    """The model to plan with from ``fit``: each fitted loss term of eq. 1 (L0, the two
    exponents, the wall and glass losses) raised by ``margin`` standard errors, so that
    a link the plan relies on holds unless the fit is off by more than that; the rest is
    the fit's. A plan made with the fit itself relies on links it finds just above
    gamma, and a fit a few tenths of a dB optimistic there loses them (docs/benchmarks.md,
    "Online refit")."""
    shift = {}
    for k in LOSS_PARAMS:
        se = fit.stderr.get(k)
        if k in fit.fitted and se is not None and math.isfinite(se) and margin > 0:
            shift[k] = min(getattr(fit.params, k) + margin * float(se), _UPPER[k])  # (within the model's bounds)
    return replace(fit.params, **shift) if shift else fit.params


def broken_legs(
    grid: Grid,
    legs: Iterable[tuple[ArrayLike, ArrayLike]],
    old: SignalParams,
    new: SignalParams,
    base: ArrayLike,
    memo: CrossingMemo | None = None,
) -> list[int]:
    """Indices of the legs whose coverage the plan relies on and ``new`` breaks.

    legs: sequence of (target (2,) [m], sources (S, 2) [m]); base (2,) [m]. A leg's target
    is covered when it reaches the base station through links among itself and the leg's
    coverage sources (the base station, the robots standing, the relay chain: what
    CA-FMM's coverage of Alg. 2 is made of), each link judged by
    :func:`fleet.signal.linked`. A leg covered under ``old`` (the plan's model) and not
    under ``new`` is broken. Legs without sources (FMM) rely on no link.

    The wall crossings of the pairs do not depend on either model: they are counted
    once, for all legs and both models, in ``memo`` (the caller's keeps them for later
    calls on the same plan).
    """
    base = np.asarray(base, float).reshape(2)
    memo = CrossingMemo() if memo is None else memo
    reach = max(max_link_range(old), max_link_range(new))
    legs_pairs = []
    for k, (target, sources) in enumerate(legs):
        s = np.asarray(sources, float).reshape(-1, 2)
        if len(s) == 0:
            continue
        nodes = np.vstack([base, s, np.asarray(target, float).reshape(1, 2)])
        iu, ju = np.triu_indices(len(nodes), 1)
        d = np.hypot(*(nodes[ju] - nodes[iu]).T)
        legs_pairs.append((k, nodes, iu, ju, d, np.flatnonzero(d <= reach)))
    if not legs_pairs:
        return []
    # (the pairs a link may span, of every leg, in one batch)
    nc_near, ng_near = memo.counts(grid, np.vstack([n[iu[near]] for _, n, iu, _, _, near in legs_pairs]),
                                   np.vstack([n[ju[near]] for _, n, _, ju, _, near in legs_pairs]))
    out = []
    at = 0
    for k, nodes, iu, ju, d, near in legs_pairs:
        nc = np.zeros(len(d), np.int64)
        ng = np.zeros(len(d), np.int64)
        nc[near], ng[near] = nc_near[at : at + len(near)], ng_near[at : at + len(near)]
        at += len(near)
        if _reaches(nodes, iu, ju, linked_from_counts(old, d, nc, ng)) and not _reaches(nodes, iu, ju, linked_from_counts(new, d, nc, ng)):
            out.append(k)
    return out


def _reaches(nodes: np.ndarray, iu: np.ndarray, ju: np.ndarray, links: np.ndarray) -> bool:
    """Whether the last node reaches the first through ``links`` (bool, one per pair
    (iu, ju) of ``nodes`` (M, 2))."""
    m = len(nodes)
    A = np.zeros((m, m), bool)
    A[iu, ju] = links
    A |= A.T
    seen = np.zeros(m, bool)
    seen[-1] = True
    frontier = seen.copy()
    while frontier.any():
        nxt = A[frontier].any(axis=0) & ~seen
        seen |= nxt
        frontier = nxt
    return bool(seen[0] or (np.hypot(*(nodes[1:] - nodes[0]).T)[seen[1:]] < 1e-9).any())
