"""Scenario contract (YAML ``version: 1``, see docs/contracts.md) and its validation.

Parsing turns a plain mapping into frozen dataclasses and reports every problem as a
:class:`~fleet.errors.ScenarioError` naming the key or the item; nothing is half-loaded.
Reading the YAML file itself and the ROS map image happen in :func:`load_scenario`, the
only I/O here.
"""

from __future__ import annotations

import base64
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScenarioError, key_name
from .files import read_yaml_file
from .grid import Grid, Material, free_components
from .mapimage import downsample, load_ros_map
from .messages import wall_message  # the one wall <-> message conversion (wall_to_obj writes non-default walls as messages do)
from .signal import SignalParams, signal_from_mapping
from .walls import DEFAULT_THICKNESS, Wall, WallSet, rasterize_bodies

__all__ = [
    "Wall",
    "MapSpec",
    "Event",
    "Scenario",
    "scenario_from_dict",
    "scenario_to_dict",
    "load_scenario",
    "build_grid",
    "wall_set",
    "wall_to_obj",
    "check_positions",
    "read_yaml_file",
    "scenario_message_fields",
    "scenario_from_message",
]

SCENARIO_VERSION = 1
_MATERIALS = {"concrete": Material.CONCRETE, "glass": Material.GLASS}


@dataclass(frozen=True, eq=False)
class MapSpec:
    """The map: either a rectangle with wall segments, or an occupancy image.

    ``occupancy`` (ny, nx) bool, row 0 at the lowest y, is set when the map came from a
    ROS map_server image; its occupied cells are concrete walls. ``resolution`` is the
    planning grid's; ``image_resolution`` the image's own when the file named it
    (planning on a coarser grid than the image: :func:`fleet.mapimage.downsample`).
    """

    width: float
    height: float
    resolution: float
    walls: tuple[Wall, ...] = ()
    origin: tuple[float, float] = (0.0, 0.0)
    image: str | None = None
    occupancy: np.ndarray | None = None
    image_resolution: float | None = None


@dataclass(frozen=True)
class Event:
    """A scripted change during a mission: at ``time`` [s] new walls appear."""

    time: float
    type: str
    walls: tuple[Wall, ...] = ()


@dataclass(frozen=True, eq=False)
class Scenario:
    name: str
    map: MapSpec
    base_station: tuple[float, float]
    goals: tuple[tuple[float, float], ...]
    robots: tuple[tuple[float, float], ...]
    signal: SignalParams = field(default_factory=SignalParams)
    speed: float = 1.0
    events: tuple[Event, ...] = ()
    robots_given: bool = False
    world: SignalParams | None = None  # the simulated building's own radio (``world: {signal}``); None: the prior

    @property
    def world_signal(self) -> SignalParams:
        """The signal model of the simulated world: ``world.signal`` when the scenario
        gives one, else the planning prior ``signal`` (the robots' RSS is drawn from it,
        the metrics judge links under it)."""
        return self.signal if self.world is None else self.world

    @property
    def goal_array(self) -> np.ndarray:
        """(G, 2) float [m]."""
        return np.asarray(self.goals, dtype=float).reshape(-1, 2)

    @property
    def robot_array(self) -> np.ndarray:
        """(N, 2) float [m]."""
        return np.asarray(self.robots, dtype=float).reshape(-1, 2)


# ---------------------------------------------------------------- parsing helpers


def _number(v: object, where: str, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise ScenarioError(f"{where}: expected a finite number, got {v!r}")
    v = float(v)
    if positive and v <= 0:
        raise ScenarioError(f"{where}: must be > 0, got {v}")
    if nonneg and v < 0:
        raise ScenarioError(f"{where}: must be >= 0, got {v}")
    return v


def _point(v: object, where: str) -> tuple[float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise ScenarioError(f"{where}: expected a point [x, y], got {v!r}")
    return (_number(v[0], f"{where}[0]"), _number(v[1], f"{where}[1]"))


def _points(v: object, where: str) -> tuple[tuple[float, float], ...]:
    if not isinstance(v, (list, tuple)):
        raise ScenarioError(f"{where}: expected a list of points [[x, y], ...], got {v!r}")
    return tuple(_point(p, f"{where}[{k}]") for k, p in enumerate(v))


def _keys(d: object, allowed: set[str], where: str) -> None:
    if not isinstance(d, dict):
        raise ScenarioError(f"{where}: expected a mapping, got {type(d).__name__}")
    for k in d:
        if k not in allowed:
            raise ScenarioError(f"{where + '.' if where else ''}{key_name(k)}: unknown key (allowed: {', '.join(sorted(allowed))})")


MAX_THICKNESS = 10.0  # [m]: a thicker "wall" is a drawing error, not a wall


def _wall(v: object, where: str) -> Wall:
    if isinstance(v, dict):
        _keys(v, {"from", "to", "material", "thickness"}, where)
        for k in ("from", "to"):
            if k not in v:
                raise ScenarioError(f"{where}.{k}: missing")
        mat = v.get("material", "concrete")
        if not isinstance(mat, str) or mat not in _MATERIALS:
            raise ScenarioError(f"{where}.material: unknown material {mat!r} (known: {', '.join(_MATERIALS)})")
        th = _number(v.get("thickness", DEFAULT_THICKNESS), f"{where}.thickness", positive=True)
        if th > MAX_THICKNESS:
            raise ScenarioError(f"{where}.thickness: {th} m is over the {MAX_THICKNESS:g} m limit")
        return Wall(_point(v["from"], f"{where}.from"), _point(v["to"], f"{where}.to"), mat, th)
    if isinstance(v, (list, tuple)) and len(v) == 2:
        return Wall(_point(v[0], f"{where}[0]"), _point(v[1], f"{where}[1]"), "concrete")
    raise ScenarioError(f"{where}: expected [[x0, y0], [x1, y1]] or {{from, to, material}}, got {v!r}")


def _walls(v: object, where: str) -> tuple[Wall, ...]:
    if v is None:
        return ()
    if not isinstance(v, (list, tuple)):
        raise ScenarioError(f"{where}: expected a list of walls, got {v!r}")
    return tuple(_wall(w, f"{where}[{k}]") for k, w in enumerate(v))


def _map(d: Any, base_dir: Path | None) -> MapSpec:
    _keys(d, {"width", "height", "resolution", "walls", "image"}, "map")
    if "image" in d:
        for k in ("width", "height", "walls"):
            if k in d:
                raise ScenarioError(f"map.{k}: not allowed together with map.image (the image defines the map)")

        img = d["image"]
        if not isinstance(img, str) or not img:
            raise ScenarioError(f"map.image: expected a path to a ROS map_server YAML, got {img!r}")
        path = Path(img)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        occ, res, origin = load_ros_map(path)
        r = res
        if "resolution" in d:
            r = _number(d["resolution"], "map.resolution", positive=True)
            if r < res - 1e-9:
                raise ScenarioError(f"map.resolution: {r} m is finer than the image's {res} m ({path}); plan at {res} m or coarser")
            if abs(r - res) <= 1e-9:
                r = res
            else:
                occ = downsample(occ, res, r)
        ny, nx = occ.shape
        return MapSpec(nx * r, ny * r, r, (), origin, img, occ, res)
    for k in ("width", "height", "resolution"):
        if k not in d:
            raise ScenarioError(f"map.{k}: missing")
    width = _number(d["width"], "map.width", positive=True)
    height = _number(d["height"], "map.height", positive=True)
    res = _number(d["resolution"], "map.resolution", positive=True)
    if width / res * height / res > 25_000_000:
        raise ScenarioError(f"map.resolution: {res} m gives {width / res:.0f} x {height / res:.0f} cells, over the 25 M cell limit")
    if width / res < 4 or height / res < 4:
        raise ScenarioError(f"map.resolution: {res} m leaves fewer than 4 cells across the map")
    return MapSpec(width, height, res, _walls(d.get("walls"), "map.walls"))


def _events(v: object) -> tuple[Event, ...]:
    if v is None:
        return ()
    if not isinstance(v, (list, tuple)):
        raise ScenarioError(f"events: expected a list, got {v!r}")
    out = []
    for k, e in enumerate(v):
        where = f"events[{k}]"
        _keys(e, {"time", "type", "walls"}, where)
        if e.get("type") != "obstacle":
            raise ScenarioError(f"{where}.type: unknown event type {e.get('type')!r} (known: obstacle)")
        if "time" not in e:
            raise ScenarioError(f"{where}.time: missing")
        out.append(Event(_number(e["time"], f"{where}.time", nonneg=True), "obstacle", _walls(e.get("walls"), f"{where}.walls")))
    return tuple(sorted(out, key=lambda ev: ev.time))


def _world(v: Any, prior: SignalParams) -> SignalParams:
    """``world: {signal: {...}}``: the simulated building's radio, the keys of ``signal``
    overriding the prior's (what it does not name is as the prior has it)."""
    _keys(v, {"signal"}, "world")
    if "signal" not in v:
        raise ScenarioError("world.signal: missing (the world's signal parameters, the same keys as signal)")
    return signal_from_mapping(v["signal"], base=prior, where="world.signal")


def scenario_from_dict(d: Any, base_dir: Path | None = None, check: bool = True) -> Scenario:
    """Validate a scenario mapping and return a :class:`Scenario`.

    With ``check`` the positions are also checked against the map (inside, not in a
    wall, reachable); see :func:`check_positions`.
    """
    _keys(d, {"version", "name", "map", "base_station", "goals", "robots", "signal", "world", "motion", "events"}, "")
    if d.get("version") != SCENARIO_VERSION:
        raise ScenarioError(f"version: expected {SCENARIO_VERSION}, got {d.get('version')!r}")
    for k in ("map", "base_station", "goals"):
        if k not in d:
            raise ScenarioError(f"{k}: missing")
    name = d.get("name", "scenario")
    if not isinstance(name, str) or not name or any(c in name for c in "/*?$# "):
        raise ScenarioError(f"name: expected a word without '/', '*', '?', '$', '#' or spaces, got {name!r}")
    mp = _map(d["map"], base_dir)
    base = _point(d["base_station"], "base_station")
    goals = _points(d["goals"], "goals")
    if not goals:
        raise ScenarioError("goals: the scenario has no goals")
    robots_given = d.get("robots") is not None
    robots = _points(d["robots"], "robots") if robots_given else tuple(base for _ in goals)
    if robots_given and not robots:
        raise ScenarioError("robots: the list is empty (leave the key out for one robot per goal at the base station)")
    signal = signal_from_mapping(d.get("signal"), where="signal")
    motion = d.get("motion") or {}
    _keys(motion, {"speed"}, "motion")
    speed = _number(motion.get("speed", 1.0), "motion.speed", positive=True)
    world = _world(d.get("world"), signal) if "world" in d else None
    scn = Scenario(name, mp, base, goals, robots, signal, speed, _events(d.get("events")), robots_given, world)
    if check:
        check_positions(scn, build_grid(scn.map))
    return scn


def wall_set(walls: Sequence[Wall]) -> WallSet:
    """The :class:`~fleet.walls.WallSet` of a sequence of :class:`Wall`."""
    seg = np.array([[w.start, w.end] for w in walls], dtype=float).reshape(-1, 2, 2)
    mats = np.array([_MATERIALS[w.material] for w in walls], dtype=np.uint8)
    return WallSet.of(seg, mats, [w.thickness for w in walls])


def build_grid(mp: MapSpec, extra_walls: Iterable[Wall] = ()) -> Grid:
    """The grid of a map, with optional extra walls (events) added.

    A map drawn with walls gives a grid that carries them as vector walls (the signal
    model counts on them) and their motion raster; an image map gives its cells, with
    extra walls burnt in.
    """
    ny = int(round(mp.height / mp.resolution))
    nx = int(round(mp.width / mp.resolution))
    ws = wall_set(tuple(mp.walls) + tuple(extra_walls))
    if mp.occupancy is not None:
        material = np.where(mp.occupancy, Material.CONCRETE, Material.FREE).astype(np.uint8)
        rasterize_bodies(material, mp.resolution, mp.origin, ws)
        return Grid(material, mp.resolution, (mp.origin[0], mp.origin[1]))
    material = np.zeros((ny, nx), dtype=np.uint8)
    # The raster is burnt from the grid's own WallSet: its bodies and overlaps, computed
    # once and cached on it, serve the signal model's wall crossings too.
    rasterize_bodies(material, mp.resolution, mp.origin, ws)
    return Grid(material, mp.resolution, (mp.origin[0], mp.origin[1]), ws)


def check_positions(scn: Scenario, grid: Grid) -> None:
    """Every goal, robot and the base station inside the map and in free space, and
    every goal reachable (same 4-connected free region as some robot)."""
    labels = free_components(grid)

    def where_bad(p: tuple[float, float], what: str) -> str | None:
        if not grid.inside(p):
            return f"{what} at ({p[0]:g}, {p[1]:g}) is outside the map"
        if not grid.is_free(p):
            return f"{what} at ({p[0]:g}, {p[1]:g}) is inside a wall"
        return None

    msg = where_bad(scn.base_station, "base_station")
    if msg:
        raise ScenarioError(msg)
    for k, r in enumerate(scn.robots):
        msg = where_bad(r, f"robot {k}")
        if msg:
            raise ScenarioError(msg)
    robot_regions = {int(labels[grid.cell_of(r)]) for r in scn.robots}
    for k, g in enumerate(scn.goals):
        msg = where_bad(g, f"goal {k}")
        if msg:
            raise ScenarioError(msg)
        if int(labels[grid.cell_of(g)]) not in robot_regions:
            raise ScenarioError(f"goal {k} at ({g[0]:g}, {g[1]:g}) is enclosed: no path from any robot reaches it")


def wall_to_obj(w: Wall) -> list[list[float]] | dict[str, Any]:
    """A wall as the scenario file writes it (inverse of parsing): a bare pair of points
    for a concrete wall of the default thickness, else as messages carry it."""
    if w.material == "concrete" and w.thickness == DEFAULT_THICKNESS:
        return [list(w.start), list(w.end)]
    return wall_message(w)


def scenario_to_dict(scn: Scenario) -> dict[str, Any]:
    """The mapping that :func:`scenario_from_dict` reads back to an equal scenario."""
    m: dict[str, Any]
    if scn.map.image is not None:
        m = {"image": scn.map.image}
        if scn.map.image_resolution is None or scn.map.resolution != scn.map.image_resolution:
            m["resolution"] = scn.map.resolution
    else:
        m = {
            "width": scn.map.width,
            "height": scn.map.height,
            "resolution": scn.map.resolution,
            "walls": [wall_to_obj(w) for w in scn.map.walls],
        }
    d: dict[str, Any] = {"version": SCENARIO_VERSION, "name": scn.name, "map": m, "base_station": list(scn.base_station), "goals": [list(g) for g in scn.goals]}
    if scn.robots_given:
        d["robots"] = [list(r) for r in scn.robots]
    defaults = SignalParams().to_dict()
    overrides = {k: v for k, v in scn.signal.to_dict().items() if v != defaults[k]}
    if overrides:
        d["signal"] = overrides
    if scn.world is not None:
        prior = scn.signal.to_dict()
        d["world"] = {"signal": {k: v for k, v in scn.world.to_dict().items() if v != prior[k]}}
    if scn.speed != 1.0:
        d["motion"] = {"speed": scn.speed}
    if scn.events:
        d["events"] = [{"time": e.time, "type": e.type, "walls": [wall_to_obj(w) for w in e.walls]} for e in scn.events]
    return d


def load_scenario(path: str | os.PathLike[str], signal_override: SignalParams | None = None) -> Scenario:
    """Read and validate a scenario YAML file."""
    path = Path(path)
    d = read_yaml_file(path)
    if d is None:
        raise ScenarioError(f"{path}: empty file")
    if not isinstance(d, dict):
        raise ScenarioError(f"{path}: expected a mapping at the top level")
    try:
        scn = scenario_from_dict(d, base_dir=path.parent)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None
    if signal_override is not None:
        scn = replace(scn, signal=signal_override)
    return scn


def scenario_message_fields(scn: Scenario) -> dict[str, Any]:
    """What a ``fleet.Scenario`` message carries of a scenario: the file mapping and,
    for a map from an image, the occupancy itself (so that a robot on another machine,
    or a log alone, has the map without the image file)."""
    out: dict[str, Any] = {"scenario": scenario_to_dict(scn)}
    if scn.map.occupancy is not None:
        occ = np.asarray(scn.map.occupancy, dtype=bool)
        out["map_image"] = {
            "width": int(occ.shape[1]),
            "height": int(occ.shape[0]),
            "resolution": float(scn.map.resolution),
            "origin": [float(scn.map.origin[0]), float(scn.map.origin[1])],
            "bits": base64.b64encode(np.packbits(occ.ravel()).tobytes()).decode("ascii"),
        }
    return out


def scenario_from_message(obj: Mapping[str, Any], base_dir: Path | None = None) -> Scenario:
    """The scenario of a ``fleet.Scenario`` message (inverse of scenario_message_fields)."""
    img = obj.get("map_image")
    if img is None:
        return scenario_from_dict(obj["scenario"], base_dir=base_dir, check=False)

    nx, ny = int(img["width"]), int(img["height"])
    try:
        bits = np.frombuffer(base64.b64decode(img["bits"], validate=True), dtype=np.uint8)
    except ValueError as e:
        raise ScenarioError(f"map_image.bits: not base64: {e}") from None
    occ = np.unpackbits(bits)[: nx * ny]
    if occ.size != nx * ny:
        raise ScenarioError(f"map_image.bits: {occ.size} cells for a {nx} x {ny} map")
    res = float(img["resolution"])
    d = dict(obj["scenario"])
    # Read the map from the message, not from the image file the mapping names.
    d["map"] = {"width": nx * res, "height": ny * res, "resolution": res, "walls": []}
    scn = scenario_from_dict(d, check=False)
    mp = MapSpec(nx * res, ny * res, res, (), tuple(img["origin"]), obj["scenario"]["map"].get("image"), occ.reshape(ny, nx).astype(bool))
    return replace(scn, map=mp)
