"""Vector walls as bodies, and exact wall crossings of straight segments (eq. 1's n_walls).

A wall is a body: the rectangle of its ``thickness`` around its centre line, with square
caps (it reaches thickness / 2 past each end), so walls meeting at a corner are one
solid body. A segment crosses a wall stretch each time it enters and leaves the union of
the bodies of one material: the separate stretches of the segment inside that union are
counted, concrete and glass apart (the signal model of fleet/signal.py). Bodies that touch or overlap
are one stretch; the two walls of a room are two.

How it is counted, without sorting or sampling: the segment meets each body in a closed
interval, and the number of separate stretches of a union of closed intervals is its
Euler characteristic, which the nerve theorem gives from the intersections of the
bodies themselves::

    n = sum over sets S of bodies of one material with a common point
        (-1) ** (|S| + 1) * [segment meets the convex polygon  B_S = intersection of S]

The pieces B_S (the bodies, the overlap of two bodies at a corner or a T, of three at a
crossing, ...) are convex polygons computed once per wall set. A segment meets a convex
polygon unless a separating axis exists (an edge normal of the polygon, or the segment's
own normal): exact closed tests, no tolerance. For one transmitter and every cell centre
(:func:`field_crossings`) the cells whose segment meets a piece form a convex region
(the wedge the piece subtends, beyond its front edges), which is filled row by row.

Every body is grown by ``EPS`` (1 um) so that walls drawn to touch exactly (a corner
drawn end to end, two walls exactly one thickness apart) overlap and count once.

The motion raster (:func:`rasterize_bodies`) is a separate, coarser object for FMM; see
there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .errors import ScenarioError

__all__ = ["DEFAULT_THICKNESS", "Wall", "WallSet", "segment_crossings", "field_crossings", "rasterize_bodies"]

DEFAULT_THICKNESS = 0.2  # [m] of a wall whose scenario entry gives none
EPS = 1e-6  # [m] every body is grown by this, so that walls drawn to touch overlap
MAX_OVERLAP = 12  # bodies of one material through one point: more is a drawing error
_CHUNK = 65_536  # segments per block in segment_crossings
_DENSE_PAIRS = 120_000  # segment-body pairs up to which segment_crossings tests all at once (faster below ~300 k)


@dataclass(frozen=True)
class Wall:
    """A straight wall [m] of a material ('concrete' or 'glass'): a body of
    ``thickness`` [m] around the centre line start -> end, with square caps.

    The scenario's walls and the walls messages carry (``fleet.messages.wall_message``);
    :class:`WallSet` holds many as arrays for the geometry."""

    start: tuple[float, float]
    end: tuple[float, float]
    material: str = "concrete"
    thickness: float = DEFAULT_THICKNESS


@dataclass(frozen=True, eq=False)
class WallSet:
    """Vector walls: segments (N, 2, 2) [m], materials (N,) uint8 Material codes,
    thickness (N,) [m] > 0."""

    segments: np.ndarray
    materials: np.ndarray
    thickness: np.ndarray

    @staticmethod
    def of(segments: ArrayLike, materials: ArrayLike, thickness: ArrayLike | None = None) -> WallSet:
        seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
        mat = np.asarray(materials, dtype=np.uint8).reshape(-1)
        if thickness is None:
            th = np.full(len(seg), DEFAULT_THICKNESS)
        else:
            th = np.broadcast_to(np.asarray(thickness, dtype=float), (len(seg),)).copy()
        if len(mat) != len(seg):
            raise ScenarioError(f"walls: {len(seg)} segments but {len(mat)} materials")
        bad = np.flatnonzero(~(th > 0) | ~np.isfinite(th))
        if bad.size:
            raise ScenarioError(f"wall {int(bad[0])}: thickness {float(th[bad[0]])!r}, expected > 0")
        return WallSet(seg, mat, th)

    def __len__(self) -> int:
        return len(self.segments)

    def extended(self, segments: ArrayLike, materials: ArrayLike, thickness: ArrayLike | None = None) -> WallSet:
        """This set plus more walls (a new object; this one is unchanged)."""
        more = WallSet.of(segments, materials, thickness)
        return WallSet(
            np.concatenate([self.segments, more.segments]),
            np.concatenate([self.materials, more.materials]),
            np.concatenate([self.thickness, more.thickness]),
        )

    @property
    def pieces(self) -> _Pieces:
        """The bodies and their overlaps (computed once, cached on the object)."""
        pc = getattr(self, "_pieces", None)
        if pc is None:
            pc = _Pieces(self)
            object.__setattr__(self, "_pieces", pc)
        return pc


# ------------------------------------------------------------------ convex polygons


def _clip(poly: np.ndarray, clipper: np.ndarray) -> np.ndarray:
    """Convex polygon ``poly`` (k, 2) ccw clipped by convex ``clipper`` (ccw).

    On Python floats (a polygon has a handful of vertices: numpy's per-call cost was
    most of a wall set's set-up, which every robot agent pays at start): the same
    operations on the same doubles as the array form, so the same vertices."""
    out = [(float(x), float(y)) for x, y in poly]
    cl = [(float(x), float(y)) for x, y in clipper]
    n = len(cl)
    for i in range(n):
        if not out:
            break
        ax, ay = cl[i]
        bx, by = cl[(i + 1) % n]
        ex, ey = bx - ax, by - ay
        side = [ex * (y - ay) - ey * (x - ax) for x, y in out]  # >= 0: inside
        m = len(out)
        pts = []
        for k in range(m):
            sk, sn = side[k], side[(k + 1) % m]
            if sk >= 0:
                pts.append(out[k])
            if (sk >= 0) != (sn >= 0):
                t = sk / (sk - sn)
                (x, y), (x2, y2) = out[k], out[(k + 1) % m]
                pts.append((x + t * (x2 - x), y + t * (y2 - y)))
        out = pts
    return np.array(out, dtype=float).reshape(-1, 2)


def _area(poly: np.ndarray) -> float:
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


class _Pieces:
    """Bodies as rectangles, and the nerve pieces B_S with their signs, per material."""

    def __init__(self, ws: WallSet):
        seg = ws.segments
        a, b = seg[:, 0], seg[:, 1]
        d = b - a
        L = np.hypot(d[:, 0], d[:, 1])
        u = np.where(L[:, None] > 0, d / np.where(L > 0, L, 1.0)[:, None], [1.0, 0.0])
        self._padded: tuple[np.ndarray, ...] | None = None  # by _padded_pieces, on first use
        self._overlap_arr: tuple[np.ndarray, ...] | None = None  # by _overlap_arrays, on first use
        self._slots: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}  # by _slots, per material codes
        self.c = 0.5 * (a + b)
        self.u = u
        self.n = np.stack([-u[:, 1], u[:, 0]], axis=1)
        self.hl = 0.5 * L + 0.5 * ws.thickness + EPS
        self.hw = 0.5 * ws.thickness + EPS
        self.material = ws.materials
        self.corners = np.stack(
            [
                self.c - self.hl[:, None] * u - self.hw[:, None] * self.n,
                self.c + self.hl[:, None] * u - self.hw[:, None] * self.n,
                self.c + self.hl[:, None] * u + self.hw[:, None] * self.n,
                self.c - self.hl[:, None] * u + self.hw[:, None] * self.n,
            ],
            axis=1,
        )  # (N, 4, 2), counter-clockwise
        self.bbox = np.concatenate([self.corners.min(axis=1), self.corners.max(axis=1)], axis=1)  # (N, 4)
        # Axis-aligned bodies are their bounding box: the box test is half the exact test.
        self.aligned = (np.abs(u[:, 0]) < 1e-12) | (np.abs(u[:, 1]) < 1e-12)
        self.clusters = _clusters(self.bbox)
        # Overlap pieces: (bodies S, polygon, sign, material), |S| >= 2.
        self.overlaps: list[tuple[tuple[int, ...], np.ndarray, int, int]] = []
        n = len(seg)
        if n < 2:
            return
        bb = self.bbox
        touch = (
            (bb[:, None, 0] <= bb[None, :, 2]) & (bb[:, None, 2] >= bb[None, :, 0])
            & (bb[:, None, 1] <= bb[None, :, 3]) & (bb[:, None, 3] >= bb[None, :, 1])
            & (self.material[:, None] == self.material[None, :])
        )
        np.fill_diagonal(touch, False)
        level: list[tuple[tuple[int, ...], np.ndarray]] = []
        for i, j in zip(*np.nonzero(np.triu(touch))):
            poly = _clip(self.corners[i], self.corners[j])
            if _area(poly) > 0:
                level.append(((int(i), int(j)), poly))
        size = 2
        while level:
            if size > MAX_OVERLAP:
                raise ScenarioError(f"walls {', '.join(map(str, level[0][0]))} overlap at one place: more than {MAX_OVERLAP} bodies")
            sign = 1 if size % 2 else -1
            nxt = []
            for S, poly in level:
                self.overlaps.append((S, poly, sign, int(self.material[S[0]])))
                common = np.logical_and.reduce(touch[list(S)], axis=0)
                for k in np.flatnonzero(common[S[-1] + 1 :]) + S[-1] + 1:
                    p2 = _clip(poly, self.corners[k])
                    if _area(p2) > 0:
                        nxt.append((S + (int(k),), p2))
            level = nxt
            size += 1


def _clusters(bbox: np.ndarray, size: int = 8) -> list[tuple[np.ndarray, np.ndarray]]:
    """Bodies grouped by position (k-d split on their centres, about ``size`` each):
    (indices, bounding box of the group). A segment is tested against a group's box
    before its members' (the spatial index of :func:`segment_crossings`)."""
    out = []
    stack = [np.arange(len(bbox))]
    while stack:
        idx = stack.pop()
        if len(idx) == 0:
            continue
        box = np.concatenate([bbox[idx, :2].min(axis=0), bbox[idx, 2:].max(axis=0)])
        if len(idx) <= size:
            out.append((idx, box))
            continue
        cen = 0.5 * (bbox[idx, :2] + bbox[idx, 2:])
        ax = int(np.argmax(box[2:] - box[:2]))
        order = idx[np.argsort(cen[:, ax], kind="stable")]
        half = len(order) // 2
        stack += [order[:half], order[half:]]
    return out


# ------------------------------------------------------------------ segments


def _rect_hit(pc: _Pieces, k: int, px: np.ndarray, py: np.ndarray, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Bool: segments p -> p + d meet body k (closed), by its two axes and the
    segment's normal."""
    cx, cy = pc.c[k]
    ux, uy = pc.u[k]
    nx, ny = pc.n[k]
    return _rect_axes(px - cx, py - cy, dx, dy, ux, uy, nx, ny, pc.hl[k], pc.hw[k])


def _rect_axes(rx: Any, ry: Any, dx: Any, dy: Any, ux: Any, uy: Any, nx: Any, ny: Any, hl: Any, hw: Any) -> np.ndarray:
    """Bool: segments from r (relative to a body's centre) by d meet the body of axes
    u, n and half sizes hl, hw (closed); any broadcastable arrays."""
    s0 = rx * ux + ry * uy
    ds = dx * ux + dy * uy
    w0 = rx * nx + ry * ny
    dw = dx * nx + dy * ny
    s1 = s0 + ds
    w1 = w0 + dw
    ok = (np.minimum(s0, s1) <= hl) & (np.maximum(s0, s1) >= -hl)
    ok &= (np.minimum(w0, w1) <= hw) & (np.maximum(w0, w1) >= -hw)
    # The four corners relative to the segment's line are A +- hl |dw| +- hw |ds|.
    ok &= np.abs(dy * rx - dx * ry) <= hl * np.abs(dw) + hw * np.abs(ds)
    return ok


def _polygons_met(A: np.ndarray, E: np.ndarray, H: np.ndarray, px: np.ndarray, py: np.ndarray, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Bool (n,): segment i (p (n, 1) -> p + d) meets convex polygon i (closed), each
    polygon as :func:`_overlap_arrays` gives its edges: start vertices A (n, K, 2),
    edge vectors E, offsets H (n, K). No edge may have both ends beyond it, and the
    polygon's vertices may not all lie on one side of the segment's line."""
    ex, ey = E[..., 0], E[..., 1]
    qx, qy = px + dx, py + dy
    inside = ~((ey * px - ex * py > H) & (ey * qx - ex * qy > H))  # (outward normal (ey, -ex))
    cr = dx * (A[..., 1] - py) - dy * (A[..., 0] - px)
    return inside.all(axis=1) & (cr >= 0).any(axis=1) & (cr <= 0).any(axis=1)


def _normal_hit(rx: Any, ry: Any, dx: Any, dy: Any, hx: Any, hy: Any) -> np.ndarray:
    """Bool: segments from r (relative to an axis-aligned body's centre) by d meet the
    body of half sizes hx, hy, given that their boxes meet: the segment's normal axis."""
    return np.abs(dy * rx - dx * ry) <= hx * np.abs(dy) + hy * np.abs(dx)


def _box(b: np.ndarray, xlo: ArrayLike, xhi: ArrayLike, ylo: ArrayLike, yhi: ArrayLike) -> np.ndarray:
    return (xlo <= b[2]) & (xhi >= b[0]) & (ylo <= b[3]) & (yhi >= b[1])


def segment_crossings(ws: WallSet, p: np.ndarray, q: np.ndarray, codes: tuple[int, ...] = (1, 2)) -> list[np.ndarray]:
    """Separate wall stretches of each material in ``codes`` crossed by segments p -> q.

    p, q: (M, 2) [m]. Returns one (M,) int64 array per material code. Segments are
    culled against groups of nearby bodies, then against each body's bounding box,
    before the exact test; the overlap pieces are tested only on segments that meet
    every body of the piece.
    """
    pc = ws.pieces
    m = len(p)
    if 0 < m * len(pc.material) <= _DENSE_PAIRS:
        return _few_crossings(pc, p, q, codes)
    out = [np.zeros(m, dtype=np.int64) for _ in codes]
    slot, mat = _slots(pc, codes)
    if pc.overlaps:
        _, A, E, H, _, _ = _overlap_arrays(pc)
    for s in range(0, m, _CHUNK):
        px, py = p[s : s + _CHUNK, 0], p[s : s + _CHUNK, 1]
        dx, dy = q[s : s + _CHUNK, 0] - px, q[s : s + _CHUNK, 1] - py
        xlo, xhi = np.minimum(px, px + dx), np.maximum(px, px + dx)
        ylo, yhi = np.minimum(py, py + dy), np.maximum(py, py + dy)
        hits: dict[int, np.ndarray] = {}
        for members, gbox in pc.clusters:
            g = np.flatnonzero(_box(gbox, xlo, xhi, ylo, yhi))
            if g.size == 0:
                continue
            gx, gy, gdx, gdy = px[g], py[g], dx[g], dy[g]
            gxlo, gxhi, gylo, gyhi = xlo[g], xhi[g], ylo[g], yhi[g]
            for k in members:
                if mat[k] < 0:
                    continue
                c = np.flatnonzero(_box(pc.bbox[k], gxlo, gxhi, gylo, gyhi))
                if c.size == 0:
                    continue
                if pc.aligned[k]:
                    # The box test was the two axes; what is left is the segment's normal.
                    cx, cy = pc.c[k]
                    hx = 0.5 * (pc.bbox[k, 2] - pc.bbox[k, 0])
                    hy = 0.5 * (pc.bbox[k, 3] - pc.bbox[k, 1])
                    ok = _normal_hit(gx[c] - cx, gy[c] - cy, gdx[c], gdy[c], hx, hy)
                else:
                    ok = _rect_hit(pc, k, gx[c], gy[c], gdx[c], gdy[c])
                idx = g[c[ok]]
                if idx.size:
                    hits[int(k)] = idx
                    out[mat[k]][s + idx] += 1
        for o, (S, _, sign, mt) in enumerate(pc.overlaps):
            if slot[mt] < 0 or S[0] not in hits:
                continue
            idx = hits[S[0]]
            for j in S[1:]:
                if j not in hits:
                    idx = idx[:0]
                    break
                idx = np.intersect1d(idx, hits[j], assume_unique=True)
            if idx.size:
                idx = idx[_polygons_met(A[o][None], E[o][None], H[o][None], px[idx, None], py[idx, None], dx[idx, None], dy[idx, None])]
                out[slot[mt]][s + idx] += sign
    return out


def _overlap_arrays(pc: _Pieces) -> tuple[np.ndarray, ...]:
    """The overlap pieces as arrays for :func:`_few_crossings`: their bodies (O, S) padded
    with the index one past the last body, their polygons' edges as :func:`_polygons_met`
    reads them, (start vertex, edge vector, offset h), padded to one edge count with
    zero-length edges at the last vertex (which change no test), signs (O,), materials
    (O,). Cached."""
    if pc._overlap_arr is not None:
        return pc._overlap_arr
    n, ov = len(pc.material), pc.overlaps
    S = max((len(s) for s, _, _, _ in ov), default=1)
    K = max((len(poly) for _, poly, _, _ in ov), default=1)
    members = np.full((len(ov), S), n, dtype=np.intp)
    A = np.zeros((len(ov), K, 2))
    E = np.zeros((len(ov), K, 2))
    for o, (s, poly, _, _) in enumerate(ov):
        members[o, : len(s)] = s
        k = len(poly)
        for i in range(k):
            a, b = poly[i], poly[(i + 1) % k]
            A[o, i] = a
            E[o, i] = b - a
        A[o, k:] = poly[k - 1]  # its cross product is the last vertex's again
    H = E[..., 1] * A[..., 0] - E[..., 0] * A[..., 1]
    sign = np.array([sg for _, _, sg, _ in ov], dtype=np.int64)
    mat = np.array([mt for _, _, _, mt in ov], dtype=np.int64)
    pc._overlap_arr = (members, A, E, H, sign, mat)
    return pc._overlap_arr


def _slots(pc: _Pieces, codes: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(slot of each material code, slot of each body's material), -1 for a material not
    in ``codes``; cached per codes."""
    got = pc._slots.get(codes)
    if got is None:
        slot = np.full(256, -1, dtype=np.int64)
        for i, c in enumerate(codes):
            slot[int(c)] = i
        got = pc._slots[codes] = (slot, slot[pc.material.astype(np.int64)])
    return got


def _few_crossings(pc: _Pieces, p: np.ndarray, q: np.ndarray, codes: tuple[int, ...]) -> list[np.ndarray]:
    """:func:`segment_crossings` of few segments: every segment against every body at
    once, (M, N) box tests and the exact tests on the pairs whose boxes meet, instead of
    a Python loop over the bodies (a robot's RSS report each tick: a few dozen
    segments). The same tests on the same numbers, in the same order of operations, so
    the same counts."""
    m = len(p)
    ncodes = len(codes)
    slot, mat = _slots(pc, codes)
    px, py = p[:, 0:1], p[:, 1:2]
    dx, dy = q[:, 0:1] - px, q[:, 1:2] - py
    xlo, xhi = np.minimum(px, px + dx), np.maximum(px, px + dx)
    ylo, yhi = np.minimum(py, py + dy), np.maximum(py, py + dy)
    bb = pc.bbox
    # The pairs whose boxes meet, then the exact tests of the loop on those pairs: the
    # normal test for axis-aligned bodies (their box test was the two axes), _rect_hit's
    # three axes for the others.
    si, bk = np.nonzero(_box(bb.T[:, None, :], xlo, xhi, ylo, yhi) & (mat >= 0))
    gx, gy, gdx, gdy = px[si, 0], py[si, 0], dx[si, 0], dy[si, 0]
    cx, cy = pc.c[bk, 0], pc.c[bk, 1]
    hx = 0.5 * (bb[bk, 2] - bb[bk, 0])
    hy = 0.5 * (bb[bk, 3] - bb[bk, 1])
    ok = _normal_hit(gx - cx, gy - cy, gdx, gdy, hx, hy)
    oblique = ~pc.aligned[bk]
    if oblique.any():
        o = np.flatnonzero(oblique)
        k = bk[o]
        ok[o] = _rect_axes(gx[o] - cx[o], gy[o] - cy[o], gdx[o], gdy[o], pc.u[k, 0], pc.u[k, 1], pc.n[k, 0], pc.n[k, 1], pc.hl[k], pc.hw[k])
    si, bk = si[ok], bk[ok]
    hit = np.zeros((m, len(mat) + 1), dtype=bool)  # and a column of True, for padding
    hit[si, bk] = True
    hit[:, -1] = True
    out = [np.bincount(si[mat[bk] == i], minlength=m).astype(np.int64) for i in range(ncodes)]
    if pc.overlaps:
        members, A, E, H, sign, omat = _overlap_arrays(pc)
        oslot = slot[omat]
        cand = hit[:, members].all(axis=2) & (oslot >= 0)  # (M, O): meets every body of the piece
        si, oi = np.nonzero(cand)
        if si.size:
            met = _polygons_met(A[oi], E[oi], H[oi], px[si], py[si], dx[si], dy[si])
            for i in range(ncodes):
                sel = met & (oslot[oi] == i)
                if sel.any():
                    out[i] += np.bincount(si[sel], weights=sign[oi[sel]], minlength=m).astype(np.int64)
    return out


# ------------------------------------------------------------------ one transmitter, every cell


def _padded_pieces(pc: _Pieces) -> tuple[np.ndarray, ...]:
    """Every piece (bodies, then overlaps) as a polygon padded to the same vertex count
    by repeating its last vertex: vertices (P, K, 2), edge normals (P, K, 2) (zero on
    padding edges), offsets (P, K), signs (P,), materials (P,). Cached."""
    got = getattr(pc, "_padded", None)
    if got is not None:
        return got
    polys = list(pc.corners) + [poly for _, poly, _, _ in pc.overlaps]
    K = max((len(v) for v in polys), default=4)
    V = np.array([np.concatenate([v, np.repeat(v[-1:], K - len(v), axis=0)]) for v in polys]).reshape(-1, K, 2)
    E = np.roll(V, -1, axis=1) - V
    for row, v in zip(E, polys):
        row[len(v) - 1] = v[0] - v[-1]  # the closing edge of a padded polygon
        row[len(v) :] = 0.0
    nrm = np.stack([E[..., 1], -E[..., 0]], axis=-1)  # outward for counter-clockwise
    h = np.einsum("pkd,pkd->pk", nrm, V)
    sign = np.concatenate([np.ones(len(pc.corners), np.int32), np.array([sg for _, _, sg, _ in pc.overlaps], np.int32)])
    mat = np.concatenate([pc.material.astype(np.int32), np.array([mt for _, _, _, mt in pc.overlaps], np.int32)])
    got = (V, nrm, h, sign, mat)
    pc._padded = got
    return got


def field_crossings(ws: WallSet, tx: ArrayLike, xs: np.ndarray, ys: np.ndarray, codes: tuple[int, ...] = (1, 2)) -> list[np.ndarray]:
    """Crossings of segments from ``tx`` (2,) [m] to every point of the lattice
    ``xs`` (nx,) x ``ys`` (ny,) [m], evenly spaced: one (ny, nx) int array per material,
    equal to :func:`segment_crossings` on each point.

    For each piece, the points q whose segment tx -> q meets it (closed) are the wedge
    the piece subtends from tx, beyond its front edges (those tx lies beyond): a convex
    region, or everything when tx is inside the piece. Each region is filled row by
    row into a difference array, all pieces at once.
    """
    tx = np.asarray(tx, dtype=float)
    nx, ny = len(xs), len(ys)
    out = [np.zeros((ny, nx), dtype=np.int64) for _ in codes]
    if len(ws) == 0 or nx == 0 or ny == 0:
        return out
    V, nrm, h, sign, mat = _padded_pieces(ws.pieces)
    slot = np.full(max(int(mat.max()), max(codes)) + 1, -1)
    for i, code in enumerate(codes):
        slot[code] = i
    keep = slot[mat] >= 0
    V, nrm, h, sign, mat = V[keep], nrm[keep], h[keep], sign[keep], slot[mat[keep]]
    P = len(V)
    front = nrm @ tx > h  # (P, K)
    inside = ~front.any(axis=1)
    # Front edges: q must not lie beyond them either (a x + b y <= c); other edges: no
    # constraint (0 <= 1).
    a = np.where(front, nrm[..., 0], 0.0)
    b = np.where(front, nrm[..., 1], 0.0)
    c = np.where(front, h, 1.0)
    # The wedge between the extreme vertices seen from tx.
    v = V - tx
    mid = v.mean(axis=1, keepdims=True)
    ang = np.arctan2(mid[..., 0] * v[..., 1] - mid[..., 1] * v[..., 0], np.einsum("pkd,pkd->pk", np.broadcast_to(mid, v.shape), v))
    ar = np.arange(P)
    wr, wl = v[ar, np.argmin(ang, axis=1)], v[ar, np.argmax(ang, axis=1)]
    # sgn * cross(w, q - tx) >= 0  <=>  sgn w_y x - sgn w_x y <= sgn (w_y tx_x - w_x tx_y)
    wa = np.stack([wr[:, 1], -wl[:, 1]], axis=1)
    wb = np.stack([-wr[:, 0], wl[:, 0]], axis=1)
    wc = np.stack([wr[:, 1] * tx[0] - wr[:, 0] * tx[1], -(wl[:, 1] * tx[0] - wl[:, 0] * tx[1])], axis=1)
    A = np.concatenate([a, wa], axis=1)[:, :, None]  # (P, K + 2, 1)
    B = np.concatenate([b, wb], axis=1)[:, :, None]
    Cc = np.concatenate([c, wc], axis=1)[:, :, None]
    A[inside], B[inside], Cc[inside] = 0.0, 0.0, 1.0
    rhs = Cc - B * ys[None, None, :]  # (P, K + 2, ny): A x <= rhs
    tiny = np.abs(A) < 1e-15
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = rhs / np.where(tiny, 1.0, A)
    lo = np.max(np.where(~tiny & (A < 0), bound, -np.inf), axis=1)  # (P, ny)
    hi = np.min(np.where(~tiny & (A > 0), bound, np.inf), axis=1)
    ok = np.all(~tiny | (rhs >= 0), axis=1)
    x0 = float(xs[0])
    r = float(xs[1] - xs[0]) if nx > 1 else 1.0
    jlo = np.maximum(np.ceil(np.clip((lo - x0) / r, -1.0, nx + 1.0) - 1e-9).astype(np.int64), 0)
    jhi = np.minimum(np.floor(np.clip((hi - x0) / r, -1.0, nx + 1.0) + 1e-9).astype(np.int64), nx - 1)
    ok &= jlo <= jhi
    pi, ri = np.nonzero(ok)
    W = nx + 1
    base = (mat[pi] * ny + ri) * W
    wts = sign[pi].astype(np.float64)
    size = len(codes) * ny * W
    acc = np.bincount(base + jlo[pi, ri], wts, size) - np.bincount(base + jhi[pi, ri] + 1, wts, size)
    acc = np.rint(acc).astype(np.int64).reshape(len(codes), ny, W)
    cum = np.cumsum(acc, axis=2)[:, :, :nx]
    return [cum[i] for i in range(len(codes))]


# ------------------------------------------------------------------ motion raster


def rasterize_bodies(material: np.ndarray, resolution: float, origin: Sequence[float] | np.ndarray, ws: WallSet) -> None:
    """Burn wall bodies into the motion raster ``material`` (ny, nx) in place.

    A cell is a wall cell of a body's material when its centre lies in the body grown
    to ``e = max(thickness / 2, r (|cos a| + |sin a|) / 2)`` on every side of the centre
    line and past each end (a: the wall's direction, r: the cell size). For a wall at
    least a cell thick that is the body itself, rounded to cell centres; a thinner wall
    is raised to the cells its centre line passes through, so every point of every
    centre line lies in a wall cell: an FMM front (4-connected) never crosses a wall,
    and a path that keeps out of wall cells never crosses a body. Walls are not
    lengthened beyond that: a doorway of width w between two wall ends keeps
    ``w - 2 e`` of free cell centres (0.9 m leaves 0.65 m at 0.25 m, 0.7 m at 0.1 m).
    Concrete wins over glass where both cover a cell.
    """
    pc = ws.pieces
    ny, nx = material.shape
    r = float(resolution)
    x0, y0 = float(origin[0]), float(origin[1])
    for k in range(len(ws)):
        ux, uy = pc.u[k]
        e = max(float(ws.thickness[k]) / 2.0, r * (abs(ux) + abs(uy)) / 2.0) * (1.0 + 1e-9)
        L2 = float(pc.hl[k] - ws.thickness[k] / 2.0 - EPS) + e  # half-length grown by e
        W2 = e
        ext = abs(ux) * L2 + abs(uy) * W2, abs(uy) * L2 + abs(ux) * W2
        cx, cy = pc.c[k]
        j0 = max(int(np.floor((cx - ext[0] - x0) / r)), 0)
        j1 = min(int(np.ceil((cx + ext[0] - x0) / r)) + 1, nx)
        i0 = max(int(np.floor((cy - ext[1] - y0) / r)), 0)
        i1 = min(int(np.ceil((cy + ext[1] - y0) / r)) + 1, ny)
        if j0 >= j1 or i0 >= i1:
            continue
        X = x0 + (np.arange(j0, j1) + 0.5) * r - cx
        Y = y0 + (np.arange(i0, i1) + 0.5) * r - cy
        s = np.abs(X[None, :] * ux + Y[:, None] * uy)
        w = np.abs(X[None, :] * -uy + Y[:, None] * ux)
        hit = (s <= L2) & (w <= W2)
        sub = material[i0:i1, j0:j1]
        m = int(ws.materials[k])
        if m == 1:
            sub[hit] = m
        else:
            sub[hit & (sub == 0)] = m
