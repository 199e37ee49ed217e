"""Occupancy / material grid of a map, and world <-> cell conversion.

The material grid is the motion raster that FMM plans on. A map drawn with vector walls
also keeps the walls themselves (:class:`~fleet.walls.WallSet`, ``Grid.vector``): the
signal model counts crossings on those bodies, exactly, whatever the cell size; the
raster only decides where a robot may go (:func:`~fleet.walls.rasterize_bodies` states
how it relates to the wall thickness). A map from an occupancy image has no vector
walls and its cells are the only geometry. Cell (i, j) is row i (y) and column j (x);
its centre is ``origin + ((j + 0.5) * res, (i + 0.5) * res)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike

from .walls import WallSet, rasterize_bodies

Point = Sequence[float] | np.ndarray  # a point (x, y) [m]

__all__ = ["Material", "Grid", "rasterize_walls", "free_components"]


class Material(IntEnum):
    FREE = 0
    CONCRETE = 1
    GLASS = 2


@dataclass(frozen=True, eq=False)
class Grid:
    """A map as a material grid.

    material: (ny, nx) uint8 of :class:`Material` codes (the motion raster).
    resolution: cell size [m]; origin: world position of the lower-left corner [m].
    vector: the vector walls the raster was made from, or None for an image map (whose
    cells are then also what the signal model counts).
    """

    material: np.ndarray
    resolution: float
    origin: tuple[float, float] = (0.0, 0.0)
    vector: WallSet | None = None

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

    def cell_of(self, xy: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Row and column indices of world points ``xy`` (..., 2) [m]; not clipped."""
        xy = np.asarray(xy, dtype=float)
        j = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        i = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return i, j

    def center_of(self, i: ArrayLike, j: ArrayLike) -> np.ndarray:
        """World centre (..., 2) [m] of cells (i, j)."""
        i = np.asarray(i, dtype=float)
        j = np.asarray(j, dtype=float)
        return np.stack(
            [self.origin[0] + (j + 0.5) * self.resolution, self.origin[1] + (i + 0.5) * self.resolution],
            axis=-1,
        )

    def inside(self, xy: ArrayLike) -> np.ndarray:
        """Bool (...,): point lies inside the map rectangle."""
        xy = np.asarray(xy, dtype=float)
        x0, y0 = self.origin
        return (
            (xy[..., 0] >= x0) & (xy[..., 0] < x0 + self.width)
            & (xy[..., 1] >= y0) & (xy[..., 1] < y0 + self.height)
        )

    def material_at(self, xy: ArrayLike) -> np.ndarray:
        """Material code (...,) at world points; points outside the map count as FREE."""
        i, j = self.cell_of(xy)
        ny, nx = self.shape
        ok = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
        out = np.zeros(np.shape(i), dtype=np.uint8)
        out[ok] = self.material[i[ok], j[ok]]
        return out

    def is_free(self, xy: ArrayLike) -> np.ndarray:
        """Bool (...,): inside the map and not in a wall cell."""
        i, j = self.cell_of(xy)
        ny, nx = self.shape
        ok = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
        out = np.zeros(np.shape(i), dtype=bool)
        out[ok] = self.material[i[ok], j[ok]] == Material.FREE
        return out

    def with_walls(self, segments: ArrayLike, materials: ArrayLike, thickness: ArrayLike | None = None) -> Grid:
        """A new grid with extra wall segments (N, 2, 2) [m] of ``materials`` (N,) and
        ``thickness`` (N,) [m] (default 0.2) added.

        A grid with vector walls, or with no wall at all (an empty map), keeps them as
        vector walls; on an image map they are burnt into the cells only.
        """
        walls = WallSet.of(segments, materials, thickness)
        mat = self.material.copy()
        rasterize_bodies(mat, self.resolution, self.origin, walls)
        vec = self.vector
        if vec is None and not self.material.any():
            vec = walls
        elif vec is not None:
            vec = vec.extended(walls.segments, walls.materials, walls.thickness)
        return Grid(mat, self.resolution, self.origin, vec)

    def with_material(self, material: np.ndarray) -> Grid:
        """A raster-only grid of these cells (its vector walls, if any, are dropped)."""
        return Grid(material, self.resolution, self.origin)


def rasterize_walls(material: np.ndarray, resolution: float, origin: Point, segments: ArrayLike, materials: ArrayLike, thickness: ArrayLike | None = None) -> None:
    """Burn wall segments (N, 2, 2) [m] of ``materials`` (N,) and ``thickness`` (N,) [m]
    (default 0.2) into the motion raster ``material`` in place; see
    :func:`~fleet.walls.rasterize_bodies` for the rule."""
    rasterize_bodies(material, resolution, origin, WallSet.of(segments, materials, thickness))


def free_components(grid: Grid) -> np.ndarray:
    """(ny, nx) int labels of 4-connected free regions (0 = wall), as FMM sees them."""
    from scipy import ndimage

    labels, _ = ndimage.label(~grid.walls)
    return labels
