"""Message contracts of the distributed runtime: Zenoh keys, JSON schemas, encode/decode.

Pure adapter (no I/O, no clocks). Every message is one UTF-8 JSON object on one key of
the mission's key space (docs/contracts.md, "Zenoh key space and messages")::

    fleet/<mission>/base/plan/<robot>       fleet.Plan
    fleet/<mission>/base/clock              fleet.Clock
    fleet/<mission>/base/event              fleet.Event
    fleet/<mission>/base/scenario           fleet.Scenario   (once, into the log)
    fleet/<mission>/base/refit              fleet.Refit      (with --refit: each fitted model)
    fleet/<mission>/robot/<robot>/path      foxglove.PosesInFrame (+ fleet fields)
    fleet/<mission>/robot/<robot>/pose      foxglove.PoseInFrame  (+ fleet fields)
    fleet/<mission>/robot/<robot>/rss       fleet.RssReport
    fleet/<mission>/robot/<robot>/obstacle  fleet.Obstacle
    fleet/<mission>/robot/<robot>/log       foxglove.Log     (how it planned: waits, revisions)
    fleet/<mission>/robot/<robot>/coverage  fleet.Coverage   (the coverage fields its legs add)
    fleet/<mission>/alive/<robot|base>      liveliness token, no payload

The schemas are JSON Schema draft-07 and are what the MCAP log stores
(:func:`schema_json`, schema encoding ``jsonschema``); :data:`STRUCTS` says the same as
``msgspec.Struct`` types, with which :func:`decode` and :func:`encode` validate. The ``foxglove.*`` types keep the
Foxglove field layout (timestamps ``{"sec", "nsec"}``) so Foxglove shows them, plus our
fields; ``foxglove.Log`` is the Foxglove layout with optional ``mission``/``sim_time``.
Every object is closed (``additionalProperties: false``), every number is finite and
bounded, every string and array is bounded.

:func:`decode` is the network boundary: whatever the bytes, it returns a validated dict
or raises :class:`MessageError` with a one-line reason, never another exception.
Breaking a schema needs a new :data:`MESSAGE_VERSION`.
"""

from __future__ import annotations

import copy
import functools
import json
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal, TypeVar

import msgspec
from msgspec import UNSET, Meta, UnsetType

from .errors import FleetError
from .names import ALGORITHMS, robot_index  # re-exported: fleet.messages has always offered them
from .walls import DEFAULT_THICKNESS, Wall

__all__ = [
    "MESSAGE_VERSION",
    "MAX_PAYLOAD_BYTES",
    "ALGORITHMS",
    "KINDS",
    "MESSAGE_TYPES",
    "MessageError",
    "MessageType",
    "STRUCTS",
    "key_for",
    "parse_key",
    "schema_for_key",
    "schema_for_kind",
    "schema",
    "schema_json",
    "encode",
    "decode",
    "decode_as",
    "stored_version",
    "upgrade",
    "as_record",
    "validate",
    "timestamp",
    "from_timestamp",
    "check_name",
    "robot_index",
    "wall_message",
    "wall_from_message",
    "Timestamp",
    "Vector3",
    "Quaternion",
    "Pose3D",
    "Leg",
    "PlanMsg",
    "EventMsg",
    "PathMsg",
    "PoseMsg",
    "RssMeasurement",
    "RssMsg",
    "ObstacleMsg",
    "TYPED",
]

MESSAGE_VERSION = 2
"""2: a plan's legs carry no coverage (``sources``, ``standing``) but a ``priority`` and
``relays``, and a path says its leg's ``priority``: the robot agents plan CA-FMM from
their peers' published paths (:func:`fleet.planning.common.leg_coverage`)."""
MAX_PAYLOAD_BYTES = 4 * 1024 * 1024
"""Largest payload :func:`encode` produces and :func:`decode` accepts (4 MiB)."""


class MessageError(FleetError, ValueError):
    """A key, name or payload is outside the message contract; the text says why, on one line."""


# --------------------------------------------------------------------------- names, keys

_NAME_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
BASE = "base"  # the base station's name in alive/<...> and as an RSS peer; no robot may use it
STANDBY = "standby"  # alive/standby: the token of a standby base station (fleet basestation --standby)

# JSON Schema patterns are searched (re.search) and Python's `$` also matches before a
# final "\n": `(?![\s\S])` is an end-of-string anchor that ECMA-262 and Python agree on.
_NAME_PATTERN = r"^[A-Za-z0-9_-]{1,64}(?![\s\S])"
_ROBOT_PATTERN = r"^(?!base(?![\s\S]))[A-Za-z0-9_-]{1,64}(?![\s\S])"

_BASE_KINDS = ("clock", "event", "scenario", "refit")
_ROBOT_KINDS = ("path", "pose", "rss", "obstacle", "log", "coverage")
KINDS = ("plan",) + _BASE_KINDS + _ROBOT_KINDS + ("alive",)
"""Every kind of key :func:`key_for` builds."""


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    text = text.replace("\n", "\\n").replace("\r", "\\r")
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_name(value: Any, what: str = "name") -> str:
    """Return ``value`` if it is a valid mission or robot name ([A-Za-z0-9_-]{1,64})."""
    if not isinstance(value, str) or _NAME_RE.fullmatch(value) is None:
        raise MessageError(f"invalid {what} {_short(value)}: expected 1 to 64 of [A-Za-z0-9_-]")
    return value


def _check_robot(value: Any) -> str:
    check_name(value, "robot name")
    if value == BASE:
        raise MessageError(f"invalid robot name {value!r}: reserved for the base station")
    return value


def key_for(mission: str, kind: str, robot: str | None = None) -> str:
    """The Zenoh key of ``kind`` in ``mission`` (see the module docstring).

    ``plan`` and the robot kinds need ``robot``; the base kinds refuse one; ``alive``
    takes a robot, or ``None`` (or ``"base"``) for the base station.
    """
    check_name(mission, "mission name")
    if kind == "plan":
        if robot is None:
            raise MessageError("key kind 'plan' needs a robot")
        return f"fleet/{mission}/base/plan/{_check_robot(robot)}"
    if kind in _BASE_KINDS:
        if robot is not None:
            raise MessageError(f"key kind {kind!r} takes no robot, got {_short(robot)}")
        return f"fleet/{mission}/base/{kind}"
    if kind in _ROBOT_KINDS:
        if robot is None:
            raise MessageError(f"key kind {kind!r} needs a robot")
        return f"fleet/{mission}/robot/{_check_robot(robot)}/{kind}"
    if kind == "alive":
        if robot is None or robot == BASE:
            return f"fleet/{mission}/alive/{BASE}"
        return f"fleet/{mission}/alive/{_check_robot(robot)}"
    raise MessageError(f"unknown key kind {_short(kind)} (known: {', '.join(KINDS)})")


def parse_key(key: Any) -> tuple[str, str, str | None]:
    """``(mission, kind, robot or None)`` of a key built by :func:`key_for`.

    ``alive/base`` gives robot ``None``. Any other key raises :class:`MessageError`.
    """
    if not isinstance(key, str):
        raise MessageError(f"key must be a string, got {type(key).__name__}")
    parts = key.split("/")
    bad = f"key {_short(key)} is outside the fleet key space"
    if len(parts) < 4 or parts[0] != "fleet":
        raise MessageError(bad)
    mission = parts[1]
    if _NAME_RE.fullmatch(mission) is None:
        raise MessageError(f"{bad}: invalid mission name {_short(mission)}")
    rest = parts[2:]
    try:
        if rest[0] == "base":
            if len(rest) == 2 and rest[1] in _BASE_KINDS:
                return mission, rest[1], None
            if len(rest) == 3 and rest[1] == "plan":
                return mission, "plan", _check_robot(rest[2])
        elif rest[0] == "robot":
            if len(rest) == 3 and rest[2] in _ROBOT_KINDS:
                return mission, rest[2], _check_robot(rest[1])
        elif rest[0] == "alive" and len(rest) == 2:
            if rest[1] == BASE:
                return mission, "alive", None
            return mission, "alive", _check_robot(rest[1])
    except MessageError as e:
        raise MessageError(f"{bad}: {e}") from None
    raise MessageError(bad)


_KIND_SCHEMA = {
    "plan": "fleet.Plan",
    "clock": "fleet.Clock",
    "event": "fleet.Event",
    "scenario": "fleet.Scenario",
    "path": "foxglove.PosesInFrame",
    "pose": "foxglove.PoseInFrame",
    "rss": "fleet.RssReport",
    "obstacle": "fleet.Obstacle",
    "refit": "fleet.Refit",
    "log": "foxglove.Log",
    "coverage": "fleet.Coverage",
}


def schema_for_kind(kind: str) -> str:
    """Schema name of the messages on keys of ``kind``."""
    if kind == "alive":
        raise MessageError("alive keys are liveliness tokens and carry no message")
    try:
        return _KIND_SCHEMA[kind]
    except (KeyError, TypeError):
        raise MessageError(f"unknown key kind {_short(kind)} (known: {', '.join(KINDS)})") from None


def schema_for_key(key: str) -> str:
    """Schema name of the messages on ``key``."""
    return schema_for_kind(parse_key(key)[1])


# --------------------------------------------------------------------------- schemas

_MAX_ITEMS = 10_000  # arrays
_MAX_ID = 64
_MAX_SHORT = 256
_MAX_TEXT = 4096
_MAX_LOG_TEXT = 65536
_MAX_INT = 2**53 - 1  # integers exact in every JSON reader

# Bounded, finite numbers (non-finite numbers are refused before validation too).
_COORD = {"type": "number", "minimum": -1e7, "maximum": 1e7}  # [m]
_TIME = {"type": "number", "minimum": 0, "maximum": 2**32 - 1}  # simulation seconds (Foxglove time range)
_NUMBER = {"type": "number", "minimum": -1e12, "maximum": 1e12}
_DBM = {"type": "number", "minimum": -1000, "maximum": 1000}
_COUNT = {"type": "integer", "minimum": 0, "maximum": _MAX_INT}
_INDEX = {"type": "integer", "minimum": 0, "maximum": 2**31 - 1}
# The base station's term (fencing, docs/contracts.md): 1 for the first primary, one more at
# each takeover; optional and additive to version 2 (a message without it is of term 1).
_TERM = {"type": "integer", "minimum": 1, "maximum": _MAX_INT}
_MISSION = {"type": "string", "pattern": _NAME_PATTERN, "maxLength": _MAX_ID}
_ROBOT = {"type": "string", "pattern": _ROBOT_PATTERN, "maxLength": _MAX_ID}
_PEER = {"type": "string", "pattern": _NAME_PATTERN, "maxLength": _MAX_ID}
_POINT = {"type": "array", "items": _COORD, "minItems": 2, "maxItems": 2}


def _array(items: dict[str, Any], max_items: int = _MAX_ITEMS) -> dict[str, Any]:
    return {"type": "array", "items": items, "maxItems": max_items}


def _obj(properties: dict[str, Any], required: list[str] | None = None, **extra: Any) -> dict[str, Any]:
    out = {
        "type": "object",
        "properties": properties,
        "required": list(properties) if required is None else required,
        "additionalProperties": False,
    }
    out.update(extra)
    return out


_TIMESTAMP = _obj(
    {
        "sec": {"type": "integer", "minimum": 0, "maximum": 2**32 - 1},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
    title="time",
)
_VECTOR3 = _obj({"x": _NUMBER, "y": _NUMBER, "z": _NUMBER}, title="foxglove.Vector3")
_QUATERNION = _obj(
    {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER, "w": _NUMBER}, title="foxglove.Quaternion"
)
_POSE = _obj({"position": _VECTOR3, "orientation": _QUATERNION}, title="foxglove.Pose")
_FRAME_ID = {"type": "string", "maxLength": _MAX_SHORT}

_SIGNAL_NAMES = (
    "tx_power_dbm", "l0_db", "n_los", "n_nlos", "wall_db", "glass_db",
    "sigma2_los", "sigma2_nlos", "gamma_dbm",
)
_EVENT_TYPES = (
    "mission_start", "plan", "replan", "robot_lost", "robot_rejoined", "obstacle",
    "goal_reached", "mission_done", "mission_aborted", "recovery", "takeover",
)
_POSE_STATES = ("moving", "waiting", "idle", "lost", "recovering")
_RECOVER_MODES = ("back", "hold")

_LEG = _obj(
    {
        "kind": {"enum": ["visit", "relay"]},
        "goal": {"anyOf": [_INDEX, {"type": "null"}]},
        "target": _POINT,
        "depart": _TIME,
        "planner": {"enum": ["fmm", "ca-fmm"]},
        # the leg's place in the plan's planning order (all robots' legs: 0, 1, ...); a
        # CA-FMM leg is planned from the paths of every leg before it
        "priority": _INDEX,
        # whose trajectories cover it: null, every teammate (CA-FMM); else these
        # robots, the relays of its target (DP-FMM, DPA-FMM)
        "relays": {"anyOf": [_array(_ROBOT), {"type": "null"}]},
    }
)

_WALL = _obj(
    {"from": _POINT, "to": _POINT, "material": {"enum": ["concrete", "glass"]},
     "thickness": {"type": "number", "exclusiveMinimum": 0, "maximum": 10.0}},
    required=["from", "to", "material"],
)

_BODIES: dict[str, tuple[str, dict[str, Any]]] = {
    "fleet.Plan": (
        "Tasks of one robot: legs in order (goal visits, relay placement), from the base station.",
        _obj(
            {
                "mission": _MISSION,
                "robot": _ROBOT,
                "seq": _COUNT,
                "sim_time": _TIME,
                "algorithm": {"enum": list(ALGORITHMS)},
                "start": _POINT,
                "legs": _array(_LEG),
                "relay_at": {"anyOf": [_POINT, {"type": "null"}]},
                "walls": _array(_WALL),
                # optional (added in v1): the signal model the plan was made with, when
                # the base station refitted it to the robots' RSS (--refit)
                "signal": _obj({name: _NUMBER for name in _SIGNAL_NAMES}),
                "term": _TERM,
            },
            required=["mission", "robot", "seq", "sim_time", "algorithm", "start", "legs", "relay_at"],
        ),
    ),
    "fleet.Clock": (
        "Simulation tick from the base station.",
        _obj(
            {
                "mission": _MISSION,
                "tick": _COUNT,
                "sim_time": _TIME,
                "dt": {"type": "number", "exclusiveMinimum": 0, "maximum": 1e6},
                "stop": {"type": "boolean"},
                "term": _TERM,
            },
            required=["mission", "tick", "sim_time", "dt", "stop"],
        ),
    ),
    "fleet.Event": (
        "Mission event: start, plan, replan, robot lost, obstacle, goal reached, end.",
        _obj(
            {
                "mission": _MISSION,
                "sim_time": _TIME,
                "type": {"enum": list(_EVENT_TYPES)},
                "robot": {"anyOf": [_ROBOT, {"type": "null"}]},
                "goals": _array(_INDEX),
                "detail": {"type": "string", "maxLength": _MAX_TEXT},
                # optional (added in v1, readers ignore what they lack): the planning
                # method of a plan/replan; the goals a plan or the mission leaves unvisited
                "method": {"type": "string", "maxLength": _MAX_SHORT},
                "unserved": _array(_INDEX),
                # optional (added in v2): of a goal_reached event, the visit instant [s]
                # (the trajectory row's time; sim_time is the tick's)
                "visit_time": _TIME,
                "term": _TERM,
            },
            required=["mission", "sim_time", "type", "robot", "goals", "detail"],
        ),
    ),
    "foxglove.PosesInFrame": (
        "Planned path of one robot (Foxglove PosesInFrame plus fleet fields).",
        _obj(
            {
                "timestamp": _TIMESTAMP,
                "frame_id": _FRAME_ID,
                "poses": _array(_POSE),
                "mission": _MISSION,
                "robot": _ROBOT,
                "seq": _COUNT,
                "leg": _INDEX,
                "priority": _INDEX,
                "depart": _TIME,
                "sim_time": _TIME,
            }
        ),
    ),
    "foxglove.PoseInFrame": (
        "Pose of one robot at one tick (Foxglove PoseInFrame plus fleet fields); trail holds "
        "the [t, x, y] trajectory rows passed since the previous tick.",
        _obj(
            {
                "timestamp": _TIMESTAMP,
                "frame_id": _FRAME_ID,
                "pose": _POSE,
                "mission": _MISSION,
                "robot": _ROBOT,
                "tick": _COUNT,
                "sim_time": _TIME,
                "state": {"enum": list(_POSE_STATES)},
                "trail": _array(
                    {
                        "type": "array",
                        "items": [_TIME, _COORD, _COORD],
                        "additionalItems": False,
                        "minItems": 3,
                    }
                ),
                # optional: the robot's recovery mode (--recover), and while it recovers
                # the point it drives back to (its last connected point)
                "recover": {"enum": list(_RECOVER_MODES)},
                "back_to": _POINT,
                # optional: true on the hello a robot sends when it sees the base station
                # again (it rejoins; state "lost": a new process without a past)
                "rejoin": {"type": "boolean"},
            },
            required=["timestamp", "frame_id", "pose", "mission", "robot", "tick", "sim_time", "state", "trail"],
        ),
    ),
    "fleet.RssReport": (
        "RSS one robot measured to each peer and to the base station [dBm].",
        _obj(
            {
                "mission": _MISSION,
                "robot": _ROBOT,
                "tick": _COUNT,
                "sim_time": _TIME,
                "position": _POINT,
                "measurements": _array(
                    _obj({"peer": _PEER, "position": _POINT, "rss_dbm": _DBM})
                ),
            }
        ),
    ),
    "fleet.Obstacle": (
        "Walls one robot newly detected.",
        _obj(
            {
                "mission": _MISSION,
                "robot": _ROBOT,
                "sim_time": _TIME,
                "walls": _array(_WALL),
            }
        ),
    ),
    "fleet.Scenario": (
        "The scenario mapping and the signal parameters of the mission (written once into the log).",
        _obj(
            {
                "mission": _MISSION,
                "sim_time": _TIME,
                "scenario": {"type": "object"},
                "map_image": _obj(
                    {
                        "width": {"type": "integer", "minimum": 1, "maximum": 100_000},
                        "height": {"type": "integer", "minimum": 1, "maximum": 100_000},
                        "resolution": {"type": "number", "exclusiveMinimum": 0, "maximum": 1e3},
                        "origin": _POINT,
                        "bits": {"type": "string", "maxLength": 4_000_000},
                    }
                ),
                "signal": _obj({name: _NUMBER for name in _SIGNAL_NAMES}),
                "algorithm": {"enum": list(ALGORITHMS)},
                "seed": {"type": "integer", "minimum": 0, "maximum": 2**64 - 1},
                "term": _TERM,
            },
            required=["mission", "sim_time", "scenario", "signal", "algorithm", "seed"],
        ),
    ),
    "fleet.Refit": (
        "A path-loss model the base station refitted to the robots' RSS while they deploy (--refit): "
        "the fit, its standard errors and sample counts, the model plans use from then on (planned), and whether it "
        "replanned the remaining goals.",
        _obj(
            {
                "mission": _MISSION,
                "sim_time": _TIME,
                "seq": _COUNT,
                "samples": _COUNT,
                "samples_los": _COUNT,
                "samples_nlos": _COUNT,
                "samples_total": _COUNT,
                "params": _obj({name: _NUMBER for name in _SIGNAL_NAMES}),
                "prior": _obj({name: _NUMBER for name in _SIGNAL_NAMES}),
                "stderr": _obj({name: {"anyOf": [_NUMBER, {"type": "null"}]} for name in _SIGNAL_NAMES}, required=[]),
                "fitted": _array({"enum": list(_SIGNAL_NAMES)}, 16),
                "rmse": {"type": "number", "minimum": 0, "maximum": 1e6},
                "notes": _array({"type": "string", "maxLength": 512}, 64),
                "legs_checked": _COUNT,
                "legs_broken": _COUNT,
                "replan": {"type": "boolean"},
                "detail": {"type": "string", "maxLength": _MAX_TEXT},
                # optional: why the fit failed (params are then the model planning keeps)
                "error": {"type": "string", "maxLength": _MAX_TEXT},
                # optional: the model the plans use from this fit on (params made pessimistic by --refit-margin)
                "planned": _obj({name: _NUMBER for name in _SIGNAL_NAMES}),
                "term": _TERM,
            },
            required=["mission", "sim_time", "seq", "samples", "samples_los", "samples_nlos", "samples_total", "params", "prior",
                      "stderr", "fitted", "rmse", "notes", "legs_checked", "legs_broken", "replan", "detail"],
        ),
    ),
    "fleet.Coverage": (
        "Coverage fields one robot solved for a leg it planned (CA-FMM's speed map, paper eq. 3), for its peers to take "
        "instead of solving them: for each source, the concrete and the glass walls crossed from it to every cell centre of "
        "the coverage grid (shape: rows, columns), each the base64 of the zlib stream of a row-major little-endian uint16 "
        "array; the receiver evaluates eq. 1 on them with its own model. map names the grid "
        "(fleet.planning.common.FieldCache.coverage_id). Optional strongest (CA-FMM): the strongest coverage field over "
        "sources (the leg's own sources and its swept trajectory), the base64 of the zlib stream of a row-major "
        "little-endian float64 array of shape, evaluated with the signal model that model names "
        "(fleet.planning.common.FieldCache.model_id), for the next leg to start its speed map from.",
        _obj(
            {
                "mission": _MISSION,
                "robot": _ROBOT,
                "seq": _COUNT,
                "leg": _INDEX,
                "priority": _INDEX,
                "sim_time": _TIME,
                "map": {"type": "string", "pattern": "^[0-9a-f]{16}(?![\\s\\S])", "maxLength": 16},
                "shape": {"type": "array", "items": {"type": "integer", "minimum": 1, "maximum": 100_000}, "minItems": 2, "maxItems": 2},
                "fields": _array(
                    _obj({"source": _POINT, "concrete": {"type": "string", "maxLength": 4_000_000},
                          "glass": {"type": "string", "maxLength": 4_000_000}}),
                    1000,
                ),
                # optional (CA-FMM legs): the strongest field over sources, for the next leg
                "strongest": _obj({
                    "sources": _array(_POINT, 100_000),
                    "model": {"type": "string", "pattern": "^[0-9a-f]{16}(?![\\s\\S])", "maxLength": 16},
                    "rss": {"type": "string", "maxLength": 4_000_000},
                }),
            },
            required=["mission", "robot", "seq", "leg", "priority", "sim_time", "map", "shape", "fields"],
        ),
    ),
    "foxglove.Log": (
        "A log line (Foxglove Log; level 0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal).",
        _obj(
            {
                "timestamp": _TIMESTAMP,
                "level": {"type": "integer", "enum": [0, 1, 2, 3, 4, 5]},
                "message": {"type": "string", "maxLength": _MAX_LOG_TEXT},
                "name": {"type": "string", "maxLength": _MAX_SHORT},
                "file": {"type": "string", "maxLength": _MAX_TEXT},
                "line": {"type": "integer", "minimum": 0, "maximum": 2**32 - 1},
                "mission": _MISSION,
                "sim_time": _TIME,
            },
            required=["timestamp", "level", "message", "name", "file", "line"],
        ),
    ),
}


def _build_schema(name: str, description: str, body: dict[str, Any]) -> dict[str, Any]:
    out = {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "$id": f"urn:fleet:message:v{MESSAGE_VERSION}:{name}",
        "title": name,
        "description": description,
    }
    out.update(copy.deepcopy(body))
    return out


@dataclass(frozen=True)
class MessageType:
    """One registered message type: its schema name, JSON Schema and key kind (or None)."""

    name: str
    schema: Mapping[str, Any]
    kind: str | None
    schema_bytes: bytes


def _registry() -> Mapping[str, MessageType]:
    kind_of = {v: k for k, v in _KIND_SCHEMA.items()}
    out = {}
    for name, (description, body) in _BODIES.items():
        sch = _build_schema(name, description, body)
        data = json.dumps(sch, separators=(",", ":"), ensure_ascii=True).encode("ascii")
        out[name] = MessageType(name, MappingProxyType(sch), kind_of.get(name), data)
    return MappingProxyType(out)


MESSAGE_TYPES: Mapping[str, MessageType] = _registry()
"""Schema name -> :class:`MessageType`, for every message type."""


def _type_of(schema_name: Any) -> MessageType:
    try:
        return MESSAGE_TYPES[schema_name]
    except (KeyError, TypeError):
        raise MessageError(
            f"unknown schema {_short(schema_name)} (known: {', '.join(MESSAGE_TYPES)})"
        ) from None


def schema(schema_name: str) -> dict[str, Any]:
    """A fresh copy of the JSON Schema of ``schema_name``."""
    return copy.deepcopy(dict(_type_of(schema_name).schema))


def schema_json(schema_name: str) -> bytes:
    """The exact schema bytes stored in MCAP (schema encoding ``jsonschema``)."""
    return _type_of(schema_name).schema_bytes


# --------------------------------------------------------------------------- validation
#
# Each schema above as msgspec Structs: msgspec.json.Decoder(struct) checks a payload's
# bytes against it in one pass in C (a pose in ~1 us, against ~10 us for the code
# fastjsonschema generated). The schemas stay what the log stores (byte for byte, so old
# logs and Foxglove read them as before); tests/test_messages.py checks that every struct
# says what its schema says (msgspec.json.schema of the struct, normalised). The structs
# only validate: :func:`decode` returns the dict the bytes carry, as they carry it (an
# integer stays an integer where a number is allowed).


_ITEMS = Meta(max_length=_MAX_ITEMS)
_SCoord = Annotated[float, Meta(ge=-1e7, le=1e7)]
_STime = Annotated[float, Meta(ge=0, le=2**32 - 1)]
_SNumber = Annotated[float, Meta(ge=-1e12, le=1e12)]
_SDbm = Annotated[float, Meta(ge=-1000, le=1000)]
_SCount = Annotated[int, Meta(ge=0, le=_MAX_INT)]
_SIndex = Annotated[int, Meta(ge=0, le=2**31 - 1)]
_STerm = Annotated[int, Meta(ge=1, le=_MAX_INT)]
_SMission = Annotated[str, Meta(max_length=_MAX_ID, pattern=_NAME_PATTERN)]
_SRobot = Annotated[str, Meta(max_length=_MAX_ID, pattern=_ROBOT_PATTERN)]
_SPeer = _SMission
_SPoint = tuple[_SCoord, _SCoord]
_SFrameId = Annotated[str, Meta(max_length=_MAX_SHORT)]
_SText = Annotated[str, Meta(max_length=_MAX_TEXT)]
_SShort = _SFrameId
_SOptNumber = _SNumber | None | UnsetType
if TYPE_CHECKING:  # the enums of the schemas (mypy takes no Literal of a tuple)
    _SAlgorithm = str
    _SEventType = str
    _SPoseState = str
    _SRecover = str
    _SSignalName = str
else:
    _SAlgorithm = Literal[ALGORITHMS]
    _SEventType = Literal[_EVENT_TYPES]
    _SPoseState = Literal[_POSE_STATES]
    _SRecover = Literal[_RECOVER_MODES]
    _SSignalName = Literal[_SIGNAL_NAMES]


class _Closed(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A closed JSON object (``additionalProperties: false``)."""


class _STimestamp(_Closed):
    sec: Annotated[int, Meta(ge=0, le=2**32 - 1)]
    nsec: Annotated[int, Meta(ge=0, le=999_999_999)]


class _SVector3(_Closed):
    x: _SNumber
    y: _SNumber
    z: _SNumber


class _SQuaternion(_Closed):
    x: _SNumber
    y: _SNumber
    z: _SNumber
    w: _SNumber


class _SPose(_Closed):
    position: _SVector3
    orientation: _SQuaternion


class _SLeg(_Closed):
    kind: Literal["visit", "relay"]
    goal: _SIndex | None
    target: _SPoint
    depart: _STime
    planner: Literal["fmm", "ca-fmm"]
    priority: _SIndex
    relays: Annotated[tuple[_SRobot, ...], _ITEMS] | None


class _SWall(_Closed):
    from_: _SPoint = msgspec.field(name="from")
    to: _SPoint
    material: Literal["concrete", "glass"]
    thickness: Annotated[float, Meta(gt=0, le=10.0)] | UnsetType = UNSET


# The signal model's parameters, all required (signal, params, prior) or each optional and
# nullable (a fit's stderr), one field a name of _SIGNAL_NAMES.
if TYPE_CHECKING:
    _SSignal = Any
    _SStderr = Any
else:
    _SSignal = msgspec.defstruct("_SSignal", [(n, _SNumber) for n in _SIGNAL_NAMES], bases=(_Closed,))
    _SStderr = msgspec.defstruct("_SStderr", [(n, _SOptNumber, UNSET) for n in _SIGNAL_NAMES], bases=(_Closed,))


class _SPlan(_Closed):
    mission: _SMission
    robot: _SRobot
    seq: _SCount
    sim_time: _STime
    algorithm: _SAlgorithm
    start: _SPoint
    legs: Annotated[tuple[_SLeg, ...], _ITEMS]
    relay_at: _SPoint | None
    walls: Annotated[tuple[_SWall, ...], _ITEMS] | UnsetType = UNSET
    signal: _SSignal | UnsetType = UNSET
    term: _STerm | UnsetType = UNSET


class _SClock(_Closed):
    mission: _SMission
    tick: _SCount
    sim_time: _STime
    dt: Annotated[float, Meta(gt=0, le=1e6)]
    stop: bool
    term: _STerm | UnsetType = UNSET


class _SEvent(_Closed):
    mission: _SMission
    sim_time: _STime
    type: _SEventType
    robot: _SRobot | None
    goals: Annotated[tuple[_SIndex, ...], _ITEMS]
    detail: _SText
    method: _SShort | UnsetType = UNSET
    unserved: Annotated[tuple[_SIndex, ...], _ITEMS] | UnsetType = UNSET
    visit_time: _STime | UnsetType = UNSET
    term: _STerm | UnsetType = UNSET


class _SPosesInFrame(_Closed):
    timestamp: _STimestamp
    frame_id: _SFrameId
    poses: Annotated[tuple[_SPose, ...], _ITEMS]
    mission: _SMission
    robot: _SRobot
    seq: _SCount
    leg: _SIndex
    priority: _SIndex
    depart: _STime
    sim_time: _STime


class _SPoseInFrame(_Closed):
    timestamp: _STimestamp
    frame_id: _SFrameId
    pose: _SPose
    mission: _SMission
    robot: _SRobot
    tick: _SCount
    sim_time: _STime
    state: _SPoseState
    trail: Annotated[tuple[tuple[_STime, _SCoord, _SCoord], ...], _ITEMS]
    recover: _SRecover | UnsetType = UNSET
    back_to: _SPoint | UnsetType = UNSET
    rejoin: bool | UnsetType = UNSET


class _SMeasurement(_Closed):
    peer: _SPeer
    position: _SPoint
    rss_dbm: _SDbm


class _SRssReport(_Closed):
    mission: _SMission
    robot: _SRobot
    tick: _SCount
    sim_time: _STime
    position: _SPoint
    measurements: Annotated[tuple[_SMeasurement, ...], _ITEMS]


class _SObstacle(_Closed):
    mission: _SMission
    robot: _SRobot
    sim_time: _STime
    walls: Annotated[tuple[_SWall, ...], _ITEMS]


class _SMapImage(_Closed):
    width: Annotated[int, Meta(ge=1, le=100_000)]
    height: Annotated[int, Meta(ge=1, le=100_000)]
    resolution: Annotated[float, Meta(gt=0, le=1e3)]
    origin: _SPoint
    bits: Annotated[str, Meta(max_length=4_000_000)]


class _SScenario(_Closed, kw_only=True):
    mission: _SMission
    sim_time: _STime
    scenario: dict[str, Any]
    map_image: _SMapImage | UnsetType = UNSET
    signal: _SSignal
    algorithm: _SAlgorithm
    seed: Annotated[int, Meta(ge=0)]  # msgspec takes no bound over int64; it refuses any int over 2**64 - 1
    term: _STerm | UnsetType = UNSET


class _SRefit(_Closed):
    mission: _SMission
    sim_time: _STime
    seq: _SCount
    samples: _SCount
    samples_los: _SCount
    samples_nlos: _SCount
    samples_total: _SCount
    params: _SSignal
    prior: _SSignal
    stderr: _SStderr
    fitted: Annotated[tuple[_SSignalName, ...], Meta(max_length=16)]
    rmse: Annotated[float, Meta(ge=0, le=1e6)]
    notes: Annotated[tuple[Annotated[str, Meta(max_length=512)], ...], Meta(max_length=64)]
    legs_checked: _SCount
    legs_broken: _SCount
    replan: bool
    detail: _SText
    error: _SText | UnsetType = UNSET
    planned: _SSignal | UnsetType = UNSET
    term: _STerm | UnsetType = UNSET


class _SLog(_Closed):
    timestamp: _STimestamp
    level: Literal[0, 1, 2, 3, 4, 5]
    message: Annotated[str, Meta(max_length=_MAX_LOG_TEXT)]
    name: _SShort
    file: _SText
    line: Annotated[int, Meta(ge=0, le=2**32 - 1)]
    mission: _SMission | UnsetType = UNSET
    sim_time: _STime | UnsetType = UNSET


class _SCoverageField(_Closed):
    source: _SPoint
    concrete: Annotated[str, Meta(max_length=4_000_000)]
    glass: Annotated[str, Meta(max_length=4_000_000)]


class _SStrongest(_Closed):
    sources: Annotated[tuple[_SPoint, ...], Meta(max_length=100_000)]
    model: Annotated[str, Meta(max_length=16, pattern="^[0-9a-f]{16}(?![\\s\\S])")]
    rss: Annotated[str, Meta(max_length=4_000_000)]


class _SCoverage(_Closed):
    mission: _SMission
    robot: _SRobot
    seq: _SCount
    leg: _SIndex
    priority: _SIndex
    sim_time: _STime
    map: Annotated[str, Meta(max_length=16, pattern="^[0-9a-f]{16}(?![\\s\\S])")]
    shape: tuple[Annotated[int, Meta(ge=1, le=100_000)], Annotated[int, Meta(ge=1, le=100_000)]]
    fields: Annotated[tuple[_SCoverageField, ...], Meta(max_length=1000)]
    strongest: _SStrongest | UnsetType = UNSET


STRUCTS: Mapping[str, type[msgspec.Struct]] = MappingProxyType({
    "fleet.Plan": _SPlan,
    "fleet.Clock": _SClock,
    "fleet.Event": _SEvent,
    "foxglove.PosesInFrame": _SPosesInFrame,
    "foxglove.PoseInFrame": _SPoseInFrame,
    "fleet.RssReport": _SRssReport,
    "fleet.Obstacle": _SObstacle,
    "fleet.Scenario": _SScenario,
    "fleet.Refit": _SRefit,
    "foxglove.Log": _SLog,
    "fleet.Coverage": _SCoverage,
})
"""Schema name -> the msgspec Struct that validates its messages (the schema's fields,
types and bounds; a test checks them against :data:`MESSAGE_TYPES`)."""

_DECODERS: dict[str, msgspec.json.Decoder[Any]] = {name: msgspec.json.Decoder(s) for name, s in STRUCTS.items()}
_RAW = msgspec.json.Decoder()
_RAW_ENCODE = msgspec.json.Encoder().encode
_AT = re.compile(r" - at `\$((?:\.\w+|\[\d+\])*)[^`]*`$")


def _schema_error(schema_name: str, err: msgspec.ValidationError) -> str:
    """msgspec's ``Expected `int`, got `str` - at `$.legs[0].goal``` as ``fleet.Plan at
    legs/0/goal: Expected `int`, got `str```, one line, at most ~200 characters."""
    text = str(err)
    m = _AT.search(text)
    where = "(top level)"
    if m is not None:
        text = text[: m.start()]
        path = re.sub(r"\[(\d+)\]", r".\1", m.group(1)).strip(".").replace(".", "/")
        where = path or where
    text = text.replace("\n", " ").replace("\r", " ")
    if len(text) > 200:
        text = text[:197] + "..."
    return f"{schema_name} at {where}: {text}"


def _validation_error(schema_name: str, obj: Any) -> str | None:
    """Why ``obj`` (parsed JSON) does not fit ``schema_name``, or None."""
    try:
        msgspec.convert(obj, STRUCTS[schema_name])
    except msgspec.ValidationError as err:
        return _schema_error(schema_name, err)
    return None


def validate(schema_name: str, obj: Any) -> None:
    """Raise :class:`MessageError` unless ``obj`` (parsed JSON) fits ``schema_name``."""
    reason = _validation_error(_type_of(schema_name).name, obj)
    if reason is not None:
        raise MessageError(reason)

# --------------------------------------------------------------------------- JSON codec


class _Reject(Exception):
    """Raised from the json hooks; turned into a MessageError."""


def _parse_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _Reject(f"number {text[:40]} is out of the finite range")
    return value


def _parse_int(text: str) -> int:
    if len(text) > 40:
        raise _Reject(f"integer literal of {len(text)} digits")
    return int(text)


def _parse_constant(text: str) -> None:
    raise _Reject(f"{text} is not a JSON number")


def _object_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out = dict(pairs)
    if len(out) != len(pairs):
        seen: set[str] = set()
        for k, _ in pairs:
            if k in seen:
                raise _Reject(f"duplicate key {_short(k, 40)}")
            seen.add(k)
    return out


def _loads(text: str) -> Any:
    return json.loads(
        text,
        parse_float=_parse_float,
        parse_int=_parse_int,
        parse_constant=_parse_constant,
        object_pairs_hook=_object_pairs,
    )


def _default(value: Any) -> Any:
    # numpy scalars and arrays (and anything else with tolist()), without importing numpy
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


# What json.dumps(obj, allow_nan=False, separators=(",", ":"), ensure_ascii=False,
# default=_default) does, without building an encoder each call (a third of its time
# for a pose). The wire format is these bytes: msgspec.json.encode spells some floats
# otherwise (1e16 for 1e+16, 0.00001 for 1e-05) and writes NaN as null.
_JSON_ENCODE = json.JSONEncoder(allow_nan=False, separators=(",", ":"), ensure_ascii=False, default=_default).encode


def encode(schema_name: str, obj: Mapping[str, Any]) -> bytes:
    """Validate ``obj`` against ``schema_name`` and return compact UTF-8 JSON.

    What is validated is the JSON the bytes carry (tuples become arrays, numpy values
    plain numbers), so whatever :func:`encode` returns, :func:`decode` accepts on the
    right key.
    """
    mt = _type_of(schema_name)
    try:
        data = _JSON_ENCODE(obj).encode("utf-8")
    except (TypeError, ValueError, RecursionError, UnicodeError) as e:
        raise MessageError(f"{mt.name}: cannot encode as JSON: {_one_line(e)}") from None
    if len(data) > MAX_PAYLOAD_BYTES:
        raise MessageError(f"{mt.name}: encoded message is {len(data)} bytes, over {MAX_PAYLOAD_BYTES}")
    # What is checked is what the bytes carry, by the struct decoder that decode uses.
    try:
        _DECODERS[mt.name].decode(data)
    except msgspec.ValidationError as err:
        raise MessageError(_schema_error(mt.name, err)) from None
    except (msgspec.DecodeError, RecursionError) as e:
        raise MessageError(f"{mt.name}: cannot encode as JSON: {_one_line(e)}") from None
    return data


def _one_line(e: BaseException) -> str:
    text = str(e).replace("\n", " ").replace("\r", " ")
    if len(text) > 200:
        text = text[:197] + "..."
    return text or type(e).__name__


def _payload_bytes(payload: Any, what: str) -> bytes:
    if isinstance(payload, (bytearray, memoryview)):
        payload = bytes(payload)
    if not isinstance(payload, bytes):
        raise MessageError(f"{what}: payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError(f"{what}: payload of {len(payload)} bytes is over {MAX_PAYLOAD_BYTES}")
    return payload


def _parse_payload(payload: bytes, what: str) -> Any:
    """The Python parser, with the hooks that refuse non-finite numbers, huge integer
    literals and duplicate keys, each in its own words."""
    try:
        text = payload.decode("utf-8")
    except UnicodeDecodeError as e:
        raise MessageError(f"{what}: payload is not UTF-8 (byte {e.start})") from None
    try:
        return _loads(text)
    except _Reject as e:
        raise MessageError(f"{what}: invalid JSON: {_one_line(e)}") from None
    except json.JSONDecodeError as e:
        raise MessageError(f"{what}: invalid JSON: {e.msg} at char {e.pos}") from None
    except RecursionError:
        raise MessageError(f"{what}: invalid JSON: nested too deeply") from None
    except (ValueError, TypeError, OverflowError) as e:
        raise MessageError(f"{what}: invalid JSON: {_one_line(e)}") from None


def _checked(schema_name: str, payload: Any, key: str | None = None) -> dict[str, Any]:
    """The message dict of ``payload`` (received on ``key``, if given), validated
    against ``schema_name``.

    Fast path (every payload :func:`encode` writes): msgspec parses the bytes, the
    dict re-encodes to the payload byte for byte, which proves that no key was repeated
    (msgspec keeps the last of duplicates), and the schema's struct takes the dict.
    Anything else (spaces, other number spellings, bad JSON) goes through the Python
    parser, whose refusals keep their wording; JSON errors come before schema errors.
    """
    what = schema_name if key is None else f"{schema_name} on {key}"
    payload = _payload_bytes(payload, what)
    canonical = False
    if schema_name != "fleet.Scenario":  # its free-form scenario: the Python parser's limits apply
        try:
            obj = _RAW.decode(payload)
            canonical = _RAW_ENCODE(obj) == payload
        except (msgspec.DecodeError, msgspec.ValidationError, msgspec.EncodeError, RecursionError, OverflowError):
            pass
    if not canonical:
        obj = _parse_payload(payload, what)
    try:
        msgspec.convert(obj, STRUCTS[schema_name])
    except msgspec.ValidationError as err:
        if canonical:  # what the Python parser refuses (an integer of over 40 digits) it refuses first
            _parse_payload(payload, what)
        raise MessageError(_schema_error(schema_name, err) + ("" if key is None else f" (on {key})")) from None
    return obj  # the struct took it: a JSON object


@functools.lru_cache(maxsize=4096)
def _key_info(key: str) -> tuple[str, str | None, str]:
    """(mission, robot or None, schema name) of a message key; cached: a node decodes
    the same few keys every tick."""
    mission, kind, robot = parse_key(key)
    return mission, robot, schema_for_kind(kind)


def decode(key: str, payload: bytes) -> dict[str, Any]:
    """Parse and check a payload received on ``key``; return the message dict.

    Checks: size <= :data:`MAX_PAYLOAD_BYTES`, UTF-8, JSON (no NaN/Infinity, no
    out-of-range numbers, no duplicate keys), the schema ``key`` implies, and that the
    message's ``mission`` (and ``robot``, where the key names one) match the key.
    Any failure raises :class:`MessageError`; no other exception escapes.
    """
    try:
        mission, robot, schema_name = _key_info(key) if type(key) is str else _key_info.__wrapped__(key)
        obj = _checked(schema_name, payload, key)
        if obj["mission"] != mission:
            raise MessageError(
                f"{schema_name} on {key}: mission {obj['mission']!r} does not match the key's {mission!r}"
            )
        if robot is not None and "robot" in obj and obj["robot"] != robot:
            raise MessageError(
                f"{schema_name} on {key}: robot {obj['robot']!r} does not match the key's {robot!r}"
            )
        return obj
    except MessageError:
        raise
    except Exception as e:  # the network boundary: nothing else may escape
        raise MessageError(f"cannot decode message on {_short(key)}: {type(e).__name__}: {_one_line(e)}") from None


_VERSION_ID = re.compile(r"urn:fleet:message:v([0-9]{1,6}):")


def stored_version(schema_data: bytes) -> int | None:
    """The message version of a schema as a log stores it (its ``$id``,
    ``urn:fleet:message:v<N>:<name>``); None for a schema that is not one of ours."""
    try:
        sid = json.loads(schema_data).get("$id", "")
    except (ValueError, AttributeError, RecursionError):
        return None
    m = _VERSION_ID.match(sid) if isinstance(sid, str) else None
    return int(m.group(1)) if m else None


def upgrade(schema_name: str, obj: Any, version: int) -> Any:
    """A message of message version ``version`` as the current version has it, for
    reading old logs (pure; the result is checked as any message is). Version 1 -> 2:
    a plan's legs lose ``sources`` and ``standing`` (the CA-FMM coverage the base
    station chose: version-2 robots plan it from their peers' paths) and get ``relays``
    null and ``priority`` their place in the robot's own plan (version 1 had no
    planning order across robots); a path gets ``priority`` its leg index."""
    if version >= MESSAGE_VERSION or not isinstance(obj, dict):
        return obj
    if version == 1 and schema_name == "fleet.Plan" and isinstance(obj.get("legs"), list):
        legs = []
        for k, leg in enumerate(obj["legs"]):
            if isinstance(leg, dict):
                leg = {f: v for f, v in leg.items() if f not in ("sources", "standing")}
                leg.setdefault("priority", k)
                leg.setdefault("relays", None)
            legs.append(leg)
        return {**obj, "legs": legs}
    if version == 1 and schema_name == "foxglove.PosesInFrame" and "leg" in obj:
        return {**obj, "priority": obj.get("priority", obj["leg"])}
    return obj


def decode_as(schema_name: str, payload: bytes) -> dict[str, Any]:
    """Like :func:`decode` for a payload known only by schema name (e.g. from a log topic
    outside the key space): no key checks, same parsing and validation."""
    try:
        mt = _type_of(schema_name)
        return _checked(mt.name, payload)
    except MessageError:
        raise
    except Exception as e:
        raise MessageError(f"cannot decode {_short(schema_name)}: {type(e).__name__}: {_one_line(e)}") from None


# --------------------------------------------------------------------------- timestamps

_MAX_SEC = 2**32 - 1


def timestamp(sim_time: float) -> dict[str, int]:
    """Foxglove time ``{"sec", "nsec"}`` of a simulation time in seconds (to the ns)."""
    if isinstance(sim_time, bool) or not isinstance(sim_time, (int, float)):
        raise MessageError(f"sim_time must be a number, got {_short(sim_time)}")
    if not math.isfinite(sim_time) or sim_time < 0 or sim_time >= _MAX_SEC + 1:
        raise MessageError(f"sim_time must be finite and in [0, 2**32) s, got {sim_time!r}")
    sec = math.floor(sim_time)
    nsec = round((sim_time - sec) * 1e9)
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    if sec > _MAX_SEC:
        sec, nsec = _MAX_SEC, 999_999_999
    return {"sec": int(sec), "nsec": int(nsec)}


def from_timestamp(ts: Mapping[str, int]) -> float:
    """Seconds of a Foxglove time ``{"sec", "nsec"}`` (inverse of :func:`timestamp`)."""
    try:
        sec, nsec = ts["sec"], ts["nsec"]
    except (KeyError, TypeError):
        raise MessageError(f"timestamp must be {{'sec', 'nsec'}}, got {_short(ts)}") from None
    for name, v, hi in (("sec", sec, _MAX_SEC), ("nsec", nsec, 999_999_999)):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= hi:
            raise MessageError(f"timestamp {name} must be an integer in [0, {hi}], got {_short(v)}")
    return sec + nsec / 1e9


# --------------------------------------------------------------------------- typed messages
#
# Frozen msgspec Structs over the dicts above, for the code that builds or reads messages.
# The wire format is the dicts': ``X.to_dict()`` gives the fields in schema order, a
# field that is optional in the schema only when it is set (optional fields default to
# None, so adding one to a schema is one line here), and keeps every value as it was
# (an integer stays an integer, a float a float): ``X.decode(p).encode() == p`` for
# every payload the nodes publish. Arrays become tuples, nested objects records, walls
# :class:`fleet.walls.Wall`.

_R = TypeVar("_R", bound="_Record")
_M = TypeVar("_M", bound="_Message")


def _tuples(value: Any) -> Any:
    """JSON arrays (nested) as tuples."""
    if isinstance(value, (list, tuple)):
        return tuple([_tuples(v) if isinstance(v, (list, tuple)) else v for v in value])
    return value


def _lists(value: Any) -> Any:
    """Tuples (nested) as JSON arrays."""
    return [_lists(v) for v in value] if isinstance(value, (list, tuple)) else value


_Codec = tuple[Callable[[Any], Any], Callable[[Any], Any]]
"""How a field's JSON value becomes its attribute and back (None, a JSON null or an
absent optional field, passes through both untouched)."""

_ARRAY: _Codec = (_tuples, _lists)


def _one(cls: type[_Record]) -> _Codec:
    return (cls._build, lambda r: r.to_dict())


def _many(cls: type[_Record]) -> _Codec:
    build = cls._build
    return (lambda v: tuple([build(x) for x in v]), lambda rs: [r.to_dict() for r in rs])


_Spec = tuple[frozenset[str], tuple[tuple[str, bool, Callable[[Any], Any] | None, Callable[[Any], Any] | None], ...], bool]
_SPECS: dict[type, _Spec] = {}  # record class -> _Record._fields()


class _Record(msgspec.Struct, frozen=True):
    """A message object (or part of one) as a frozen msgspec Struct: :meth:`from_dict` /
    :meth:`to_dict`. A field with default None is optional: absent from the dict when
    None. A field without a default is required (its value may still be None where the
    schema allows null). ``_CODECS``: the fields whose JSON values are converted."""

    _CODECS: ClassVar[Mapping[str, _Codec]] = {}

    @classmethod
    def _fields(cls) -> _Spec:
        """(field names, (name, required, reader, writer) per field, leaf: every field
        required and none converted), worked out once per class: a log tool builds a
        record per message."""
        spec = _SPECS.get(cls)
        if spec is None:
            names = cls.__struct_fields__
            n_required = len(names) - len(cls.__struct_defaults__)
            codecs = cls._CODECS
            rows = []
            for k, name in enumerate(names):
                read, write = codecs[name] if name in codecs else (None, None)
                rows.append((name, k < n_required, read, write))
            spec = (frozenset(names), tuple(rows), not codecs and n_required == len(names))
            _SPECS[cls] = spec
        return spec

    @classmethod
    def _build(cls: type[_R], d: Mapping[str, Any]) -> _R:
        names, spec, leaf = cls._fields()
        if leaf and type(d) is dict and len(d) == len(names):
            try:
                return cls(**d)  # every field, none converted: what the loop below does
            except TypeError:
                pass  # (a key that is not a field: the loop names it)
        if not isinstance(d, Mapping):
            raise MessageError(f"{cls.__name__}: expected an object, got {type(d).__name__}")
        if not names.issuperset(d):
            k = next(k for k in d if k not in names)
            raise MessageError(f"{cls.__name__} at {k}: unknown field (known: {', '.join(sorted(names))})")
        kw: dict[str, Any] = {}
        for name, required, read, _ in spec:
            if name in d:
                v = d[name]
                kw[name] = v if v is None or read is None else read(v)
            elif required:
                raise MessageError(f"{cls.__name__} at {name}: missing")
        return cls(**kw)

    @classmethod
    def from_dict(cls: type[_R], d: Mapping[str, Any]) -> _R:
        """The record of a message dict (as :func:`decode` returns it)."""
        return cls._build(d)

    def to_dict(self) -> dict[str, Any]:
        """The message dict: JSON-ready, fields in schema order, unset optional fields left out."""
        out: dict[str, Any] = {}
        for name, required, _, write in self._fields()[1]:
            v = getattr(self, name)
            if v is None:
                if required:
                    out[name] = None
            else:
                out[name] = v if write is None else write(v)
        return out


class _Message(_Record, frozen=True):
    """A whole message: its schema (``SCHEMA``), key kind (``KIND``), encode/decode."""

    SCHEMA: ClassVar[str]
    KIND: ClassVar[str]
    if TYPE_CHECKING:  # every message has one (a field of each subclass)
        mission: str

    @classmethod
    def from_dict(cls: type[_M], d: Mapping[str, Any], *, check: bool = True) -> _M:
        """The record of a message dict, validated against the schema first
        (:class:`MessageError` naming the bad field). ``check=False`` skips the schema
        for a dict :func:`decode` returned (a node handed what the transport decoded):
        the fields are still matched, an unknown or missing one still raises."""
        if check:
            validate(cls.SCHEMA, d)
        return cls._build(d)

    @classmethod
    def decode(cls: type[_M], payload: bytes, key: str | None = None) -> _M:
        """The record of a payload: :func:`decode` on ``key`` (the key must be of this
        message's kind), or without a key :func:`decode_as` this message's schema."""
        schema_name = cls.SCHEMA
        if key is None:
            obj = decode_as(schema_name, payload)
        else:
            if schema_for_key(key) != schema_name:
                raise MessageError(f"{cls.__name__}: key {_short(key)} carries {schema_for_key(key)}, not {schema_name}")
            obj = decode(key, payload)
        return cls._build(obj)

    def encode(self) -> bytes:
        """The payload (:func:`encode`: validated, compact UTF-8 JSON)."""
        return encode(self.SCHEMA, self.to_dict())

    def key(self) -> str:
        """The key the message goes out on."""
        robot = getattr(self, "robot", None) if self.KIND in ("plan",) + _ROBOT_KINDS else None
        return key_for(self.mission, self.KIND, robot)


def wall_message(w: Wall) -> dict[str, Any]:
    """A :class:`fleet.walls.Wall` as messages carry it (``fleet.Plan`` /
    ``fleet.Obstacle`` walls): floats, ``thickness`` only when it is not the default.
    The one conversion; :func:`wall_from_message` is its inverse."""
    out: dict[str, Any] = {"from": [float(w.start[0]), float(w.start[1])], "to": [float(w.end[0]), float(w.end[1])], "material": w.material}
    if w.thickness != DEFAULT_THICKNESS:
        out["thickness"] = float(w.thickness)
    return out


def wall_from_message(obj: Mapping[str, Any]) -> Wall:
    """The :class:`fleet.walls.Wall` of a message's wall (validated by its schema)."""
    return Wall(
        (float(obj["from"][0]), float(obj["from"][1])),
        (float(obj["to"][0]), float(obj["to"][1])),
        obj.get("material", "concrete"),
        float(obj.get("thickness", DEFAULT_THICKNESS)),
    )


_WALLS: _Codec = (lambda v: tuple(wall_from_message(w) for w in v), lambda ws: [wall_message(w) for w in ws])


class Timestamp(_Record, frozen=True):
    """Foxglove time (:func:`timestamp`, :func:`from_timestamp`)."""

    sec: int
    nsec: int

    @classmethod
    def of(cls, sim_time: float) -> Timestamp:
        return cls(**timestamp(sim_time))

    @property
    def seconds(self) -> float:
        return from_timestamp({"sec": self.sec, "nsec": self.nsec})


class Vector3(_Record, frozen=True):
    x: float
    y: float
    z: float


class Quaternion(_Record, frozen=True):
    x: float
    y: float
    z: float
    w: float


class Pose3D(_Record, frozen=True):
    """A Foxglove pose (``foxglove.Pose``): position and orientation."""

    position: Vector3
    orientation: Quaternion
    _CODECS: ClassVar[Mapping[str, _Codec]] = {"position": _one(Vector3), "orientation": _one(Quaternion)}

    @classmethod
    def planar(cls, x: float, y: float) -> Pose3D:
        """The pose the robots publish: at (x, y, 0), unrotated."""
        return cls(Vector3(float(x), float(y), 0.0), Quaternion(0.0, 0.0, 0.0, 1.0))

    @property
    def xy(self) -> tuple[float, float]:
        return (self.position.x, self.position.y)


def _read_poses(v: Any) -> tuple[Pose3D, ...]:
    """JSON poses as Pose3D records: each pose of exactly its two fields built in one
    expression (a path's 30-120 poses, in every robot for every peer's path: 3.5 x the
    field loop's speed), the same records as :meth:`_Record._build` makes; any other
    (a missing, unknown or misspelt field) by the field loop, which names it."""
    try:
        out = tuple([Pose3D(Vector3(**x["position"]), Quaternion(**x["orientation"])) for x in v if len(x) == 2])
        if len(out) == len(v):
            return out
    except (TypeError, KeyError):
        pass
    build = Pose3D._build
    return tuple([build(x) for x in v])


_POSES: _Codec = (_read_poses, _many(Pose3D)[1])


class Leg(_Record, frozen=True):
    """One leg of a plan (``fleet.Plan`` ``legs``)."""

    kind: str  # "visit" or "relay"
    goal: int | None
    target: tuple[float, float]
    depart: float
    planner: str  # "fmm" or "ca-fmm"
    priority: int
    relays: tuple[str, ...] | None
    _CODECS: ClassVar[Mapping[str, _Codec]] = {"target": _ARRAY, "relays": _ARRAY}


class PlanMsg(_Message, frozen=True):
    """``fleet.Plan``: one robot's legs, from the base station."""

    SCHEMA: ClassVar[str] = "fleet.Plan"
    KIND: ClassVar[str] = "plan"

    mission: str
    robot: str
    seq: int
    sim_time: float
    algorithm: str
    start: tuple[float, float]
    legs: tuple[Leg, ...]
    relay_at: tuple[float, float] | None
    walls: tuple[Wall, ...] | None = None
    signal: dict[str, float] | None = None
    term: int | None = None
    _CODECS: ClassVar[Mapping[str, _Codec]] = {"start": _ARRAY, "legs": _many(Leg), "relay_at": _ARRAY, "walls": _WALLS}


class EventMsg(_Message, frozen=True):
    """``fleet.Event``: a mission event from the base station."""

    SCHEMA: ClassVar[str] = "fleet.Event"
    KIND: ClassVar[str] = "event"

    mission: str
    sim_time: float
    type: str
    robot: str | None
    goals: tuple[int, ...]
    detail: str
    method: str | None = None
    unserved: tuple[int, ...] | None = None
    visit_time: float | None = None
    term: int | None = None
    _CODECS: ClassVar[Mapping[str, _Codec]] = {"goals": _ARRAY, "unserved": _ARRAY}


class PathMsg(_Message, frozen=True):
    """``foxglove.PosesInFrame``: one planned leg of a robot."""

    SCHEMA: ClassVar[str] = "foxglove.PosesInFrame"
    KIND: ClassVar[str] = "path"

    timestamp: Timestamp
    frame_id: str
    poses: tuple[Pose3D, ...]
    mission: str
    robot: str
    seq: int
    leg: int
    priority: int
    depart: float
    sim_time: float
    _CODECS: ClassVar[Mapping[str, _Codec]] = {"timestamp": _one(Timestamp), "poses": _POSES}

    @property
    def points(self) -> tuple[tuple[float, float], ...]:
        """The (x, y) of the poses."""
        return tuple(p.xy for p in self.poses)


class PoseMsg(_Message, frozen=True):
    """``foxglove.PoseInFrame``: a robot's pose at one tick, with the trail since the last."""

    SCHEMA: ClassVar[str] = "foxglove.PoseInFrame"
    KIND: ClassVar[str] = "pose"

    timestamp: Timestamp
    frame_id: str
    pose: Pose3D
    mission: str
    robot: str
    tick: int
    sim_time: float
    state: str
    trail: tuple[tuple[float, float, float], ...]  # (t, x, y) rows
    recover: str | None = None
    back_to: tuple[float, float] | None = None
    rejoin: bool | None = None
    _CODECS: ClassVar[Mapping[str, _Codec]] = {"timestamp": _one(Timestamp), "pose": _one(Pose3D), "trail": _ARRAY, "back_to": _ARRAY}


class RssMeasurement(_Record, frozen=True):
    """One RSS a robot measured to a peer (a robot, or ``"base"``) [dBm]."""

    peer: str
    position: tuple[float, float]
    rss_dbm: float
    _CODECS: ClassVar[Mapping[str, _Codec]] = {"position": _ARRAY}


class RssMsg(_Message, frozen=True):
    """``fleet.RssReport``: the RSS one robot measured at one tick."""

    SCHEMA: ClassVar[str] = "fleet.RssReport"
    KIND: ClassVar[str] = "rss"

    mission: str
    robot: str
    tick: int
    sim_time: float
    position: tuple[float, float]
    measurements: tuple[RssMeasurement, ...]
    _CODECS: ClassVar[Mapping[str, _Codec]] = {"position": _ARRAY, "measurements": _many(RssMeasurement)}


class ObstacleMsg(_Message, frozen=True):
    """``fleet.Obstacle``: walls one robot newly detected."""

    SCHEMA: ClassVar[str] = "fleet.Obstacle"
    KIND: ClassVar[str] = "obstacle"

    mission: str
    robot: str
    sim_time: float
    walls: tuple[Wall, ...]
    _CODECS: ClassVar[Mapping[str, _Codec]] = {"walls": _WALLS}


TYPED: Mapping[str, type[_Message]] = MappingProxyType({c.SCHEMA: c for c in (PlanMsg, EventMsg, PathMsg, PoseMsg, RssMsg, ObstacleMsg)})


def as_record(cls: type[_M], msg: Any) -> _M:
    """``msg`` as a ``cls`` record: a record as it is; a dict as :func:`decode` returned
    it (the processes hand those on), built into one without checking its schema again."""
    return msg if isinstance(msg, cls) else cls.from_dict(msg, check=False)
"""Schema name -> the record class of its messages, for the types that have one."""
