"""Occupancy / material grid of a map, and world <-> cell conversion.

Walls are straight segments with a material; a cell is a wall cell of that material
when its centre lies within one cell size of the segment, so that every rasterised wall
is 4-connected and at least one cell thick (a straight line sampled every half cell
cannot hop over it, and neither can an FMM front). Cell (i, j) is row i (y) and column
j (x); its centre is ``origin + ((j + 0.5) * res, (i + 0.5) * res)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

__all__ = ["Material", "Grid", "rasterize_walls", "free_components"]


class Material(IntEnum):
    FREE = 0
    CONCRETE = 1
    GLASS = 2


@dataclass(frozen=True, eq=False)
class Grid:
    """A map as a material grid.

    material: (ny, nx) uint8 of :class:`Material` codes.
    resolution: cell size [m]; origin: world position of the lower-left corner [m].
    """

    material: np.ndarray
    resolution: float
    origin: tuple[float, float] = (0.0, 0.0)

    @property
    def shape(self) -> tuple[int, int]:
        return self.material.shape

    @property
    def width(self) -> float:
        return self.material.shape[1] * self.resolution

    @property
    def height(self) -> float:
        return self.material.shape[0] * self.resolution

    @property
    def walls(self) -> np.ndarray:
        """(ny, nx) bool: cells a robot cannot enter (any wall material)."""
        return self.material != Material.FREE

    def cell_of(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """Row and column indices of world points ``xy`` (..., 2) [m]; not clipped."""
        xy = np.asarray(xy, dtype=float)
        j = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        i = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return i, j

    def center_of(self, i, j) -> np.ndarray:
        """World centre (..., 2) [m] of cells (i, j)."""
        i = np.asarray(i, dtype=float)
        j = np.asarray(j, dtype=float)
        return np.stack(
            [self.origin[0] + (j + 0.5) * self.resolution, self.origin[1] + (i + 0.5) * self.resolution],
            axis=-1,
        )

    def inside(self, xy) -> np.ndarray:
        """Bool (...,): point lies inside the map rectangle."""
        xy = np.asarray(xy, dtype=float)
        x0, y0 = self.origin
        return (
            (xy[..., 0] >= x0) & (xy[..., 0] < x0 + self.width)
            & (xy[..., 1] >= y0) & (xy[..., 1] < y0 + self.height)
        )

    def material_at(self, xy) -> np.ndarray:
        """Material code (...,) at world points; points outside the map count as FREE."""
        i, j = self.cell_of(xy)
        ny, nx = self.shape
        ok = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
        out = np.zeros(np.shape(i), dtype=np.uint8)
        out[ok] = self.material[i[ok], j[ok]]
        return out

    def is_free(self, xy) -> np.ndarray:
        """Bool (...,): inside the map and not in a wall cell."""
        i, j = self.cell_of(xy)
        ny, nx = self.shape
        ok = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
        out = np.zeros(np.shape(i), dtype=bool)
        out[ok] = self.material[i[ok], j[ok]] == Material.FREE
        return out

    def with_walls(self, segments, materials) -> "Grid":
        """A new grid with extra wall segments (N, 2, 2) [m] burnt in."""
        mat = self.material.copy()
        rasterize_walls(mat, self.resolution, self.origin, segments, materials)
        return Grid(mat, self.resolution, self.origin)

    def with_material(self, material: np.ndarray) -> "Grid":
        return Grid(material, self.resolution, self.origin)


def rasterize_walls(material: np.ndarray, resolution: float, origin, segments, materials) -> None:
    """Burn wall segments into ``material`` in place.

    segments: (N, 2, 2) float [m]; materials: (N,) Material codes. Concrete wins over
    glass where both cover a cell.
    """
    segments = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    ny, nx = material.shape
    r = resolution
    for (p, q), m in zip(segments, materials):
        lo = np.minimum(p, q) - r
        hi = np.maximum(p, q) + r
        j0 = max(int(np.floor((lo[0] - origin[0]) / r)), 0)
        j1 = min(int(np.ceil((hi[0] - origin[0]) / r)), nx)
        i0 = max(int(np.floor((lo[1] - origin[1]) / r)), 0)
        i1 = min(int(np.ceil((hi[1] - origin[1]) / r)), ny)
        if j0 >= j1 or i0 >= i1:
            continue
        jj, ii = np.meshgrid(np.arange(j0, j1), np.arange(i0, i1))
        cx = origin[0] + (jj + 0.5) * r
        cy = origin[1] + (ii + 0.5) * r
        d = q - p
        L2 = float(d @ d)
        if L2 == 0.0:
            t = np.zeros_like(cx)
        else:
            t = np.clip(((cx - p[0]) * d[0] + (cy - p[1]) * d[1]) / L2, 0.0, 1.0)
        dist2 = (cx - p[0] - t * d[0]) ** 2 + (cy - p[1] - t * d[1]) ** 2
        hit = dist2 <= r * r * (1.0 + 1e-9)
        sub = material[i0:i1, j0:j1]
        if int(m) == Material.CONCRETE:
            sub[hit] = Material.CONCRETE
        else:
            sub[hit & (sub == Material.FREE)] = int(m)


def free_components(grid: Grid) -> np.ndarray:
    """(ny, nx) int labels of 4-connected free regions (0 = wall), as FMM sees them."""
    from scipy import ndimage

    labels, _ = ndimage.label(~grid.walls)
    return labels
