"""Reading ROS map_server occupancy maps (a YAML file plus a PGM or PNG image).

The YAML follows the ROS ``map_server`` / Nav2 ``map_io`` format::

    image: floor.pgm          # relative to the YAML file's folder
    resolution: 0.05          # [m/cell]
    origin: [-10.0, -5.0, 0.0]  # [m, m, rad]: pose of the lower-left pixel
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196
    mode: trinary             # optional: trinary (default), scale or raw

Only ``image`` and ``resolution`` are required; the others default to the values above
(origin ``[0, 0, 0]``, ``negate: 0``, ``mode: trinary``). A map is reduced to a boolean
occupancy grid: occupied cells, and unknown cells too, are walls. Every failure is a
:class:`~fleet.errors.ScenarioError` whose one-line message names the file.

A fine map can be planned on a coarser grid (:func:`downsample`, the scenario's
``map: {image: ..., resolution: 0.1}``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScenarioError
from .files import read_yaml_file

__all__ = ["load_ros_map", "downsample", "ROBOT_WIDTH"]

ROBOT_WIDTH = 0.5  # [m] narrowest passage a robot goes through, kept open by downsample()

_MODES = ("trinary", "scale", "raw")
_DEFAULT_OCCUPIED = 0.65
_DEFAULT_FREE = 0.196


def _yaml_number(d: dict[str, Any], key: str, path: Path, default: float) -> float:
    if key not in d:
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise ScenarioError(f"{path}: {key}: expected a finite number, got {v!r}")
    return float(v)


def _read_yaml(path: Path) -> dict[str, Any]:
    d = read_yaml_file(path, "ROS map YAML file")
    if d is None:
        raise ScenarioError(f"{path}: empty map YAML, expected a mapping (image, resolution, origin, ...)")
    if not isinstance(d, dict):
        raise ScenarioError(f"{path}: expected a mapping (image, resolution, origin, ...), got {type(d).__name__}")
    return d


def _read_image(img_path: Path, yaml_path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Grey levels (ny, nx) uint8 in image order (row 0 = top), and alpha or None."""
    from PIL import Image, UnidentifiedImageError

    if not img_path.exists():
        raise ScenarioError(f"{yaml_path}: map image {img_path} does not exist")
    if img_path.is_dir():
        raise ScenarioError(f"{yaml_path}: map image {img_path} is a directory")
    try:
        with Image.open(img_path) as im:
            im.load()
            alpha = None
            if im.mode in ("RGBA", "LA", "PA") or (im.mode == "P" and "transparency" in im.info):
                alpha = np.asarray(im.convert("RGBA").getchannel("A"), dtype=np.uint8)
            if im.mode in ("I;16", "I;16B", "I;16L", "I;16N", "I", "F"):
                raise ScenarioError(
                    f"{yaml_path}: map image {img_path} has {im.mode} pixels; only 8-bit grey or colour images are supported"
                )
            grey = np.asarray(im.convert("L"), dtype=np.uint8)
    except ScenarioError:
        raise
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ScenarioError(f"{yaml_path}: cannot read map image {img_path}: {msg}") from None
    if grey.ndim != 2 or grey.shape[0] == 0 or grey.shape[1] == 0:
        raise ScenarioError(f"{yaml_path}: map image {img_path} is empty")
    return grey, alpha


def load_ros_map(path: str | Path) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Read a ROS map_server YAML and its image.

    Returns ``(occupancy, resolution, origin)``:

    * ``occupancy``: (ny, nx) bool, True where a robot cannot go. Row 0 is the LOWEST y
      (the image is flipped vertically, since image row 0 is the top) and column 0 the
      lowest x, so cell (i, j) spans ``origin + (j, i) * resolution`` [m].
    * ``resolution``: cell size [m/cell], > 0.
    * ``origin``: (x, y) [m] of the lower-left corner of the map (the ROS origin pose
      without its yaw, which must be 0: rotated maps are not supported).

    Each pixel's occupancy probability is ``p = (255 - value) / 255``, or
    ``p = value / 255`` with ``negate: 1``. With ``mode: trinary`` (the default) or
    ``scale`` a cell is occupied if ``p > occupied_thresh``, free if
    ``p < free_thresh``; in ``scale`` mode a not fully opaque pixel is unknown. With
    ``mode: raw`` the pixel value is the occupancy in percent (0..100; above 100 means
    unknown) and is compared with the thresholds times 100. Unknown cells (between the
    thresholds) count as occupied: a conservative choice, so that no plan crosses
    unexplored space. Colour and alpha images are read through their luminance
    (Pillow's ``'L'`` conversion).

    Raises :class:`~fleet.errors.ScenarioError` naming the file for a missing or
    malformed YAML, a missing ``image`` or ``resolution`` key, a resolution that is not
    a positive number, a missing or unreadable image, bad thresholds, or a nonzero yaw.
    """
    path = Path(path)
    d = _read_yaml(path)
    # The checks run in this order, so that a file with several faults is always
    # reported by the same first one.
    for key in ("image", "resolution"):
        if key not in d:
            raise ScenarioError(f"{path}: missing key '{key}'")
    res = _resolution(d, path)
    ox, oy = _origin_xy(d, path)
    negate = _negate(d, path)
    free_t = _thresholds(d, path)[1]  # occupied_thresh is only validated (see _free_cells)
    mode = d.get("mode", "trinary")
    if mode not in _MODES:
        raise ScenarioError(f"{path}: mode: unknown map mode {mode!r} (known: {', '.join(_MODES)})")
    grey, alpha = _read_image(_image_path(d, path), path)
    free = _free_cells(grey, alpha, mode, negate, free_t)
    # Occupied (p > occupied_thresh) and unknown (in between) are both walls.
    occupancy = np.ascontiguousarray(~free[::-1, :])
    return occupancy, res, (ox, oy)


def _resolution(d: dict[str, Any], path: Path) -> float:
    """The YAML's ``resolution`` [m/cell], a positive finite number."""
    res = d["resolution"]
    if isinstance(res, bool) or not isinstance(res, (int, float)) or not math.isfinite(float(res)) or float(res) <= 0:
        raise ScenarioError(f"{path}: resolution must be a positive number [m/cell], got {res!r}")
    return float(res)


def _origin_xy(d: dict[str, Any], path: Path) -> tuple[float, float]:
    """(x, y) [m] of the YAML's ``origin`` pose; its yaw, if given, must be 0."""
    origin = d.get("origin", [0.0, 0.0, 0.0])
    if (
        not isinstance(origin, (list, tuple))
        or len(origin) not in (2, 3)
        or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)) for v in origin)
    ):
        raise ScenarioError(f"{path}: origin: expected [x, y, yaw] of finite numbers, got {origin!r}")
    if len(origin) == 3 and float(origin[2]) != 0.0:
        raise ScenarioError(f"{path}: origin yaw is {float(origin[2])} rad: rotated maps are not supported")
    return float(origin[0]), float(origin[1])


def _negate(d: dict[str, Any], path: Path) -> bool:
    """The YAML's ``negate`` flag: 0, 1 or a YAML boolean (1.0 is refused)."""
    negate = d.get("negate", 0)
    if negate in (0, 1, False, True) and not isinstance(negate, float):
        return bool(negate)
    raise ScenarioError(f"{path}: negate: expected 0 or 1, got {negate!r}")


def _thresholds(d: dict[str, Any], path: Path) -> tuple[float, float]:
    """(occupied_thresh, free_thresh), both in [0, 1] and free <= occupied."""
    occ_t = _yaml_number(d, "occupied_thresh", path, _DEFAULT_OCCUPIED)
    free_t = _yaml_number(d, "free_thresh", path, _DEFAULT_FREE)
    if not (0.0 <= free_t <= 1.0 and 0.0 <= occ_t <= 1.0):
        raise ScenarioError(f"{path}: free_thresh {free_t} and occupied_thresh {occ_t} must lie in [0, 1]")
    if free_t > occ_t:
        raise ScenarioError(f"{path}: free_thresh {free_t} is above occupied_thresh {occ_t}")
    return occ_t, free_t


def _image_path(d: dict[str, Any], path: Path) -> Path:
    """The image file the YAML names; a relative name is relative to the YAML's folder."""
    img = d["image"]
    if not isinstance(img, str) or not img:
        raise ScenarioError(f"{path}: image: expected the image file name, got {img!r}")
    img_path = Path(img)
    if not img_path.is_absolute():
        img_path = path.parent / img_path
    return img_path


def _free_cells(grey: np.ndarray, alpha: np.ndarray | None, mode: str, negate: bool, free_t: float) -> np.ndarray:
    """(ny, nx) bool in image order: pixels known to be free under ``mode``.

    Only the free threshold matters: occupied and unknown pixels both become walls,
    so ``occupied_thresh`` only has to be valid, never compared.
    """
    if mode == "raw":
        value = grey.astype(float)
        known = value <= 100.0
        return known & (value < free_t * 100.0)
    value = grey.astype(float) / 255.0
    p = value if negate else 1.0 - value
    free = p < free_t
    if mode == "scale" and alpha is not None:
        free &= alpha == 255
    return free


def downsample(occupancy: np.ndarray, resolution: float, planning_resolution: float, robot_width: float = ROBOT_WIDTH) -> np.ndarray:
    """Occupancy (ny, nx) bool at ``resolution`` [m] seen on a coarser grid of
    ``planning_resolution`` [m] with the same lower-left corner.

    Conservative: a coarse cell is occupied if any fine cell under it (even partly) is
    occupied, or lies outside the image, unless that closes a passage at least
    ``robot_width`` wide: a coarse cell stays free when it covers a fine cell of the
    passage's core, a free cell whose centre is at least ``robot_width / 2`` from every
    occupied cell centre (the core grown by one fine cell, so that it stays 4-connected
    along diagonal passages). Passages narrower than that may close; none wider does.
    """
    from scipy import ndimage

    occ = np.asarray(occupancy, dtype=bool)
    rf, rc = float(resolution), float(planning_resolution)
    ny, nx = occ.shape
    NY = int(np.ceil(ny * rf / rc - 1e-9))
    NX = int(np.ceil(nx * rf / rc - 1e-9))
    clearance = ndimage.distance_transform_edt(~occ) * rf
    core = ndimage.binary_dilation(clearance >= 0.5 * robot_width, structure=np.ones((3, 3), bool))
    core &= ~occ

    def any_under(mask: np.ndarray, outside: bool) -> np.ndarray:
        # Summed-area table; coarse cell I spans fine rows [floor(I rc / rf), ceil((I + 1) rc / rf)).
        S = np.zeros((ny + 1, nx + 1), dtype=np.int64)
        S[1:, 1:] = np.cumsum(np.cumsum(mask, axis=0, dtype=np.int64), axis=1)
        i0 = np.floor(np.arange(NY) * rc / rf + 1e-9).astype(np.int64)
        i1 = np.ceil((np.arange(NY) + 1) * rc / rf - 1e-9).astype(np.int64)
        j0 = np.floor(np.arange(NX) * rc / rf + 1e-9).astype(np.int64)
        j1 = np.ceil((np.arange(NX) + 1) * rc / rf - 1e-9).astype(np.int64)
        out_i, out_j = i1 > ny, j1 > nx
        i0, i1, j0, j1 = (np.minimum(v, n) for v, n in ((i0, ny), (i1, ny), (j0, nx), (j1, nx)))
        cnt = S[i1][:, j1] - S[i0][:, j1] - S[i1][:, j0] + S[i0][:, j0]
        res = cnt > 0
        if outside:
            res |= out_i[:, None] | out_j[None, :]
        return res

    return any_under(occ, True) & ~any_under(core, False)
