"""Coverage sharing (issue 23, item 1): each CA-FMM coverage field solved once in the team.

A CA-FMM leg's speed map is the strongest coverage of the base station and of the legs
planned before it (:func:`fleet.planning.common.leg_coverage`), one coarse RSS field a
source point. Without sharing, every robot solved the fields of all its predecessors'
trajectories in its own cache (a 30-robot CA-FMM round: 1615 solves where the offline
planner makes 98). Now the robot that plans a leg sends, just before its path, the
fields its leg adds that the team has not got (``fleet.Coverage`` on
``robot/<robot>/coverage``), and its peers take them into their caches instead of
solving them:

- which points: the leg's swept trajectory (every leg of a CA-FMM plan; under the
  relay-based planners the legs of a robot with a relay leg, whose trajectory relays),
  its end (a standing robot is a source of a relayed leg), and the base station, less
  the fields the team has (``FieldCache.shared``: sent or received already);
- what a field is sent as: its wall counts, the costly part of a field (the concrete
  and the glass walls crossed from the source to every cell centre of the coverage grid,
  ``fleet.signal.field_wall_counts``), small integers that compress to a few hundred
  bytes; the receiver evaluates eq. 1 on them with its own model
  (``fleet.signal.rss_from_counts``), the same operations on the same numbers as its
  own solve, so the paths are the same bit for bit whether fields are taken or solved.
  They are taken on a cache of the same ``coverage_id`` (the message's ``map``; another
  map's wait, a few at most, for the plan of that map), and evaluated as they come,
  while the robot waits for its turn, by a robot with a CA-FMM leg left to plan after
  the sender's leg (the others skip them);
- a field that did not come (a lost message, a robot that joined late, an image map,
  whose fields are not counted from vector walls) is solved where it is needed, as
  before: sharing changes what a robot solves, never a path;
- under CA-FMM the message carries instead the strongest field over the leg's own
  sources and its swept trajectory (``strongest``: raw RSS, float64), which are the next
  leg's sources: that leg's speed map starts from it (``fleet.planning.common.Maxima``)
  instead of taking the maximum of all its predecessors' fields, and needs none of
  their fields. So each field is solved and evaluated once in the team, by the robot
  whose trajectory it is of (a 30-robot CA-FMM round: 196 evaluations of eq. 1 where
  each later robot made its predecessors' too, 1615), and the robots not next in the
  chain only unpack one array a message. Image maps send it too. A robot that takes a
  strongest field from a message that also has fields (another implementation's)
  leaves the fields alone.

Pure of I/O: the chain publishes the :func:`message` of what :func:`share` returns and
hands what comes to a :class:`CoverageInbox`.
"""

from __future__ import annotations

import base64
import binascii
import collections
import zlib
from collections.abc import Callable, Iterable, Mapping

import numpy as np

from fleet.messages import MAX_PAYLOAD_BYTES
from fleet.planning.common import Planner, point_key, swept_sources

__all__ = ["CoverageInbox", "share", "strongest", "leg_message", "message", "counts_of", "strongest_of"]

_BUDGET = MAX_PAYLOAD_BYTES // 2  # a message's fields stop here; the rest are solved where needed
_PENDING_FIELDS = 4000  # fields of other maps kept for a plan not yet here (~1 KB each)


def share(planner: Planner, path: np.ndarray, base: np.ndarray, swept: bool, end: bool) -> list[tuple[tuple[float, float], tuple[np.ndarray, np.ndarray]]]:
    """The coverage fields a leg on ``path`` adds that the team lacks: of its swept
    points when ``swept``, of its end when ``end``, and of the base station ``base``;
    each as :meth:`~fleet.planning.common.Planner.share_coverage` gives them (its wall
    counts)."""
    pts: set = {(float(base[0]), float(base[1]))}
    if swept:
        pts |= swept_sources(planner, path)
    if end:
        pts.add((float(path[-1][0]), float(path[-1][1])))
    return planner.share_coverage(pts)


def leg_message(planner: Planner, plan, k: int, path: np.ndarray, base: np.ndarray, sources: Callable[[], list], head: Mapping) -> dict | None:
    """The ``fleet.Coverage`` message a robot sends before the path of leg ``k`` of
    ``plan`` (a :class:`fleet.messages.PlanMsg` of a relay-based planner or CA-FMM) on
    ``path``, or None. Under CA-FMM: the strongest field over the leg's ``sources()``
    and its swept trajectory, which are the next leg's sources (every robot's trajectory
    is a CA-FMM source; a robot has one leg), so the next leg needs none of their fields.
    Under the relay-based planners: the fields the leg adds that the team lacks, of its
    swept trajectory in a plan with a relay leg (it relays later legs) and of its end."""
    if plan.algorithm == "ca-fmm" and plan.legs[k].planner == "ca-fmm":
        return message(planner, [], head, strongest(planner, [*sources(), *swept_sources(planner, path)]))
    swept = plan.algorithm == "ca-fmm" or any(leg.kind == "relay" for leg in plan.legs)
    return message(planner, share(planner, path, base, swept=swept, end=plan.algorithm != "ca-fmm"), head)


def _pack(values: np.ndarray, dtype: str = "<u2") -> str:
    """Base64 of the zlib stream of ``values`` as a row-major array of ``dtype``."""
    return base64.b64encode(zlib.compress(np.ascontiguousarray(values, dtype=dtype).tobytes(), 6)).decode("ascii")


def strongest(planner: Planner, sources: Iterable) -> dict | None:
    """The ``strongest`` of a ``fleet.Coverage`` message: the strongest coverage field
    over ``sources`` (:meth:`~fleet.planning.common.Planner.strongest`: a CA-FMM leg's
    own sources and its swept trajectory, what the next leg's speed map starts from),
    with the model it was evaluated with; None without a source."""
    got = planner.strongest(sources)
    if got is None:
        return None
    keys, best = got
    return {"sources": [[x, y] for x, y in keys], "model": planner.cache.model_id(), "rss": _pack(best, "<f8")}


def message(planner: Planner, fields: Iterable[tuple[tuple[float, float], tuple[np.ndarray, np.ndarray]]], head: Mapping,
            best: dict | None = None) -> dict | None:
    """The ``fleet.Coverage`` message of ``fields`` (``head``: mission, robot, seq, leg,
    priority, sim_time) and of the strongest field ``best`` (:func:`strongest`), or None
    with neither. Past half the payload limit the rest of the fields are left out
    (their receivers solve them), as is a field with a count over 65535."""
    out, size = [], 0 if best is None else len(best["rss"]) + 40 * len(best["sources"])
    for (x, y), (nc, ng) in fields:
        if max(int(nc.max(initial=0)), int(ng.max(initial=0))) > 0xFFFF:
            continue
        item = {"source": [x, y], "concrete": _pack(nc), "glass": _pack(ng)}
        size += len(item["concrete"]) + len(item["glass"]) + 80
        if size > _BUDGET:
            break
        out.append(item)
    if not out and best is None:
        return None
    ny, nx = planner.coverage_shape()
    msg = {**head, "map": planner.cache.coverage_id(), "shape": [ny, nx], "fields": out}
    if best is not None:
        msg["strongest"] = best
    return msg


def _unpack(text: str, shape: tuple[int, int], what: str, dtype: str = "<u2", unit: str = "counts") -> np.ndarray:
    ny, nx = shape
    size = np.dtype(dtype).itemsize
    try:
        data = base64.b64decode(text, validate=True)
        z = zlib.decompressobj()
        raw = z.decompress(data, size * ny * nx + 1)  # (bounded: a zlib bomb stops here)
    except (binascii.Error, ValueError, zlib.error) as e:
        raise ValueError(f"{what}: not base64 of a zlib stream ({e})") from None
    want = f"expected {ny} x {nx} = {ny * nx}"
    if len(raw) > size * ny * nx:
        raise ValueError(f"{what}: more than {ny * nx} {unit}, {want}")
    if not z.eof:
        raise ValueError(f"{what}: the zlib stream is cut short ({len(raw) // size} {unit} in it, {want})")
    if z.unused_data:
        raise ValueError(f"{what}: {len(z.unused_data)} bytes after the zlib stream")
    if len(raw) != size * ny * nx:
        raise ValueError(f"{what}: {len(raw) / size:g} {unit}, {want}")
    return np.frombuffer(raw, dtype=dtype).reshape(ny, nx)  # (read-only: the caller converts)


def strongest_of(item: Mapping, shape: tuple[int, int]) -> tuple[frozenset[tuple[float, float]], np.ndarray]:
    """The (sources, field) of a ``fleet.Coverage`` message's ``strongest``; ValueError
    saying what is wrong (not base64 of zlib, the wrong number of values, a value that is
    not a finite RSS, a source twice)."""
    what = "strongest coverage field"
    best = _unpack(item["rss"], shape, what, "<f8", "values").astype(np.float64)
    if not np.isfinite(best).all():
        raise ValueError(f"{what}: {int(np.sum(~np.isfinite(best)))} values are not finite")
    sources = frozenset(map(tuple, item["sources"]))  # (keys as the sender rounded them: point_key)
    if len(sources) != len(item["sources"]):
        raise ValueError(f"{what}: a source is given twice")
    return sources, best


def counts_of(item: Mapping, shape: tuple[int, int], walls: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The (concrete, glass) wall counts of one field of a ``fleet.Coverage`` message as
    int64 (rows, columns) arrays; ValueError naming the field and what is wrong (not
    base64 of zlib, the wrong number of counts, more walls than the map has)."""
    what = f"coverage field at {tuple(item['source'])}"
    out = []
    for name, most in zip(("concrete", "glass"), walls):
        c = _unpack(item[name], shape, f"{what}: {name}").astype(np.int64)
        if c.size and int(c.max()) > most:
            raise ValueError(f"{what}: {name}: {int(c.max())} walls crossed, the map has {most}")
        out.append(c)
    return out[0], out[1]


class CoverageInbox:
    """The peers' coverage messages as a robot takes them: into the current plan's
    cache when of its map, else held (bounded) for the plan of theirs."""

    def __init__(self) -> None:
        self.pending: collections.OrderedDict = collections.OrderedDict()  # map id -> [messages]
        self.held = 0  # fields in pending
        self.taken = 0  # fields taken into a cache
        self.strongest = 0  # strongest fields offered to a planner

    def on_message(self, planner: Planner, msg: Mapping) -> int:
        """A peer's message: the number of fields taken (0 when held for another map);
        ValueError (nothing taken) for a message that cannot be of any cache."""
        if msg["map"] != planner.cache.coverage_id():
            self.pending.setdefault(msg["map"], []).append(msg)
            self.held += len(msg["fields"])
            while self.held > _PENDING_FIELDS and self.pending:
                _, old = self.pending.popitem(last=False)
                self.held -= sum(len(m["fields"]) for m in old)
            return 0
        return self._take(planner, msg)

    def on_plan(self, planner: Planner) -> int:
        """A new plan's planner: the fields held for its map taken (the rest dropped)."""
        got = self.pending.pop(planner.cache.coverage_id(), [])
        self.pending.clear()
        self.held = 0
        return sum(self._take(planner, m) for m in got)

    def _take(self, planner: Planner, msg: Mapping) -> int:
        shape = planner.coverage_shape()
        if tuple(msg["shape"]) != shape:
            raise ValueError(f"coverage of {msg['robot']}: shape {tuple(msg['shape'])}, where map {msg['map']} has {shape}")
        best = msg.get("strongest")
        if best is not None and best["model"] == planner.cache.model_id():
            # The next leg starts its speed map from the strongest field, which covers
            # the fields sent with it: they are not taken (nor checked); a speed map that
            # lacks one of them (a leg of the sender's sources but not of all of them)
            # solves it. The team has them: this robot does not send them again.
            planner.maxima.offer(*strongest_of(best, shape))
            planner.cache.shared.update(point_key(it["source"]) for it in msg["fields"])
            self.strongest += 1
            return 0
        walls = planner.coverage_walls()
        fields = [(tuple(it["source"]), counts_of(it, shape, walls)) for it in msg["fields"]]  # all checked first
        n = 0
        for k, c in fields:
            if planner.adopt_coverage(k, c):
                # Made now, while the robot waits (its turn in the chain comes later):
                # the critical path then only takes the maximum of the fields.
                planner.coverage_field(k)
                n += 1
        self.taken += n
        return n
