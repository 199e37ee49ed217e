"""Message contracts: key space, schemas, encode/decode round trips, and decode's refusal
of every malformed payload with a MessageError (never another exception)."""

from __future__ import annotations

import collections
import copy
import json
import random

import jsonschema
import numpy as np
import pytest

from fleet import messages as M
from fleet.errors import FleetError
from fleet.messages import (
    MAX_PAYLOAD_BYTES,
    MESSAGE_TYPES,
    MessageError,
    decode,
    decode_as,
    encode,
    from_timestamp,
    key_for,
    parse_key,
    schema_for_key,
    schema_json,
    timestamp,
)

MISSION = "office-a_1"
POSE = {"position": {"x": 35.0, "y": 24.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def examples() -> dict[str, tuple[str | None, dict]]:
    """schema name -> (key, a valid message), one per message type."""
    return {
        "fleet.Plan": (
            key_for(MISSION, "plan", "r3"),
            {
                "mission": MISSION, "robot": "r3", "seq": 2, "sim_time": 12.5, "algorithm": "dpa-fmm",
                "start": [35.0, 24.0],
                "legs": [
                    {"kind": "visit", "goal": 4, "target": [5.0, 45.0], "depart": 0.0,
                     "planner": "ca-fmm", "priority": 1, "relays": ["r1"]},
                    {"kind": "relay", "goal": None, "target": [40.0, 30.0], "depart": 31.25,
                     "planner": "fmm", "priority": 3, "relays": None},
                ],
                "relay_at": [40.0, 30.0],
            },
        ),
        "fleet.Clock": (key_for(MISSION, "clock"), {"mission": MISSION, "tick": 25, "sim_time": 12.5, "dt": 0.5, "stop": False}),
        "fleet.Event": (
            key_for(MISSION, "event"),
            {"mission": MISSION, "sim_time": 30.0, "type": "robot_lost", "robot": "r1", "goals": [2, 7], "detail": "no pose for 3 s"},
        ),
        "foxglove.PosesInFrame": (
            key_for(MISSION, "path", "r3"),
            {"timestamp": timestamp(12.5), "frame_id": "map", "poses": [POSE, copy.deepcopy(POSE)],
             "mission": MISSION, "robot": "r3", "seq": 2, "leg": 0, "priority": 0, "depart": 0.0, "sim_time": 12.5},
        ),
        "foxglove.PoseInFrame": (
            key_for(MISSION, "pose", "r3"),
            {"timestamp": timestamp(12.5), "frame_id": "map", "pose": POSE, "mission": MISSION, "robot": "r3",
             "tick": 25, "sim_time": 12.5, "state": "moving", "trail": [[12.0, 34.5, 24.0], [12.5, 35.0, 24.0]]},
        ),
        "fleet.RssReport": (
            key_for(MISSION, "rss", "r3"),
            {"mission": MISSION, "robot": "r3", "tick": 25, "sim_time": 12.5, "position": [35.0, 24.0],
             "measurements": [{"peer": "base", "position": [35.0, 25.0], "rss_dbm": -48.2},
                              {"peer": "r1", "position": [10.0, 5.0], "rss_dbm": -77.9}]},
        ),
        "fleet.Obstacle": (
            key_for(MISSION, "obstacle", "r3"),
            {"mission": MISSION, "robot": "r3", "sim_time": 30.0,
             "walls": [{"from": [30.0, 20.0], "to": [30.0, 30.0], "material": "concrete"},
                       {"from": [1.0, 1.0], "to": [2.0, 1.0], "material": "glass"}]},
        ),
        "fleet.Scenario": (
            key_for(MISSION, "scenario"),
            {"mission": MISSION, "sim_time": 0.0,
             "scenario": {"version": 1, "name": "office-a", "map": {"width": 70.0, "height": 50.0, "resolution": 0.25,
                          "walls": [[[10.0, 0.0], [10.0, 20.0]]]}, "base_station": [35.0, 25.0], "goals": [[5.0, 45.0]]},
             "signal": {"tx_power_dbm": 0.0, "l0_db": 44.0, "n_los": 1.7, "n_nlos": 1.4, "wall_db": 10.0, "glass_db": 2.5,
                        "sigma2_los": 3.45, "sigma2_nlos": 3.25, "gamma_dbm": -70.0},
             "algorithm": "dp-fmm", "seed": 7},
        ),
        "fleet.Refit": (
            key_for(MISSION, "refit"),
            {"mission": MISSION, "sim_time": 20.0, "seq": 3, "samples": 4010, "samples_los": 900, "samples_nlos": 3110, "samples_total": 4010,
             "params": {"tx_power_dbm": 0.0, "l0_db": 43.98, "n_los": 2.0, "n_nlos": 1.99, "wall_db": 6.08, "glass_db": 2.5,
                        "sigma2_los": 3.3, "sigma2_nlos": 3.2, "gamma_dbm": -70.0},
             "prior": {"tx_power_dbm": 0.0, "l0_db": 40.0, "n_los": 1.7, "n_nlos": 1.4, "wall_db": 10.0, "glass_db": 2.5,
                       "sigma2_los": 3.45, "sigma2_nlos": 3.25, "gamma_dbm": -70.0},
             "stderr": {"l0_db": 0.05, "n_los": 0.007, "tx_power_dbm": None},
             "fitted": ["l0_db", "n_los", "n_nlos", "wall_db", "glass_db"], "rmse": 1.9, "notes": [],
             "legs_checked": 14, "legs_broken": 2, "replan": True, "detail": "refit-3"},
        ),
        "fleet.Coverage": (
            key_for(MISSION, "coverage", "r3"),
            {"mission": MISSION, "robot": "r3", "seq": 2, "leg": 0, "priority": 4, "sim_time": 12.5, "map": "0123456789abcdef",
             "shape": [2, 3],
             "fields": [{"source": [34.5, 24.5], "concrete": "eJxjYGAEQhBgYgAAACIABQ==", "glass": "eJxjYEAAAAAMAAE="}]},
        ),
        "foxglove.Log": (
            None,
            {"timestamp": timestamp(3.25), "level": 3, "message": "relay late", "name": "basestation",
             "file": "basestation/node.py", "line": 120, "mission": MISSION, "sim_time": 3.25},
        ),
    }


EXAMPLES = examples()
KEYED = {name: kv for name, kv in EXAMPLES.items() if kv[0] is not None}


def test_every_type_has_an_example_and_a_valid_draft_07_schema():
    assert set(EXAMPLES) == set(MESSAGE_TYPES)
    for name in MESSAGE_TYPES:
        sch = json.loads(schema_json(name))
        assert sch["$schema"] == "http://json-schema.org/draft-07/schema#"
        assert sch["title"] == name
        jsonschema.Draft7Validator.check_schema(sch)
        assert sch == M.schema(name)


def test_every_object_in_every_schema_is_closed():
    def walk(node, where):
        if isinstance(node, dict):
            if node.get("type") == "object" and "properties" in node:
                assert node.get("additionalProperties") is False, where
            for k, v in node.items():
                walk(v, f"{where}/{k}")
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, f"{where}/{i}")

    for name in MESSAGE_TYPES:
        walk(json.loads(schema_json(name)), name)


def test_foxglove_layouts():
    pose = json.loads(schema_json("foxglove.PoseInFrame"))
    assert {"timestamp", "frame_id", "pose"} <= set(pose["required"])
    assert set(pose["properties"]["timestamp"]["properties"]) == {"sec", "nsec"}
    assert set(pose["properties"]["pose"]["properties"]) == {"position", "orientation"}
    assert set(pose["properties"]["pose"]["properties"]["orientation"]["properties"]) == {"x", "y", "z", "w"}
    path = json.loads(schema_json("foxglove.PosesInFrame"))
    assert {"timestamp", "frame_id", "poses"} <= set(path["required"])
    log = json.loads(schema_json("foxglove.Log"))
    assert set(log["required"]) == {"timestamp", "level", "message", "name", "file", "line"}


@pytest.mark.parametrize("name", ["foxglove.PoseInFrame", "foxglove.PosesInFrame", "foxglove.Log"])
def test_foxglove_types_keep_the_official_layout(name):
    """Every field of the official Foxglove message (foxglove-sdk's descriptor of it) is a
    required property of ours, of the same kind in Foxglove's JSON form (a time as
    ``{sec, nsec}``, an enum as its integer values), so Foxglove reads the messages as its
    own; ours add the fleet's fields."""
    # (test dependencies, not optional: a missing one fails here rather than skip the check)
    import foxglove.messages as official
    from google.protobuf import descriptor_pb2
    fd_set = descriptor_pb2.FileDescriptorSet.FromString(getattr(official, name.split(".")[1]).get_schema().data)
    protos = {f".{f.package}.{m.name}": m for f in fd_set.file for m in f.message_type}
    F = descriptor_pb2.FieldDescriptorProto

    def check(msg, node, where):
        assert node["type"] == "object" and node["additionalProperties"] is False, where
        for fd in msg.field:
            at = f"{where}/{fd.name}"
            assert fd.name in node["required"], at
            sub = node["properties"][fd.name]
            if fd.label == F.LABEL_REPEATED:
                assert sub["type"] == "array", at
                sub = sub["items"]
            if fd.type_name == ".google.protobuf.Timestamp":
                assert set(sub["properties"]) == set(sub["required"]) == {"sec", "nsec"}, at
                assert all(p["type"] == "integer" and p["minimum"] == 0 for p in sub["properties"].values()), at
            elif fd.type == F.TYPE_MESSAGE:
                check(protos[fd.type_name], sub, at)
            elif fd.type == F.TYPE_ENUM:
                (enum,) = [e for e in msg.enum_type if fd.type_name.endswith("." + e.name)]
                assert sub["enum"] == [v.number for v in enum.value], at
            else:
                kind = {F.TYPE_DOUBLE: "number", F.TYPE_STRING: "string", F.TYPE_FIXED32: "integer", F.TYPE_UINT32: "integer"}[fd.type]
                assert sub["type"] == kind, at

    check(protos[".foxglove." + name.split(".")[1]], json.loads(schema_json(name)), name)


def _shape(node: dict, defs: dict | None = None):
    """A JSON Schema node, ours or msgspec's, as a comparable value: what it accepts,
    without titles, descriptions and defaults, ``$ref`` resolved, a fixed-length array
    (our ``items`` + ``minItems``/``maxItems``, msgspec's ``prefixItems``) as a tuple."""
    if "$ref" in node:
        return _shape(defs[node["$ref"].rsplit("/", 1)[1]], defs)
    if "enum" in node:
        return ("enum", frozenset(node["enum"]))
    if "anyOf" in node:
        return ("anyOf", frozenset(_shape(n, defs) for n in node["anyOf"]))
    t = node["type"]
    if t == "object":
        if "properties" not in node:
            return ("object",)
        assert node["additionalProperties"] is False, node
        props = frozenset((k, _shape(v, defs)) for k, v in node["properties"].items())
        return ("object", props, frozenset(node.get("required", ())))
    if t == "array":
        items = node.get("prefixItems", node["items"])
        if isinstance(items, list):
            assert node.get("additionalItems", node.get("items")) is False and node["minItems"] == len(items), node
            return ("tuple", tuple(_shape(n, defs) for n in items))
        if node.get("minItems", 0) == node.get("maxItems"):
            return ("tuple", (_shape(items, defs),) * node["maxItems"])
        return ("array", _shape(items, defs), node.get("minItems", 0), node["maxItems"])
    if t == "integer":  # msgspec sets no bound over int64, and refuses any int over 2**64 - 1
        return ("integer", node["minimum"], node.get("maximum", 2**64 - 1))
    if t == "number":
        lo = ("exclusive", node["exclusiveMinimum"]) if "exclusiveMinimum" in node else node["minimum"]
        return ("number", lo, node["maximum"])
    if t == "string":
        return ("string", node["maxLength"], node.get("pattern"))
    assert t in ("boolean", "null"), node
    return (t,)


@pytest.mark.parametrize("name", sorted(MESSAGE_TYPES))
def test_every_struct_accepts_what_its_recorded_schema_accepts(name):
    """decode validates with msgspec Structs, the log records the JSON schemas (and
    Foxglove reads them): the schema msgspec generates from each struct says the same."""
    import msgspec

    generated = msgspec.json.schema(M.STRUCTS[name])
    assert _shape(generated, generated["$defs"]) == _shape(json.loads(schema_json(name)))


@pytest.mark.parametrize("name, index", [("r0", 0), ("r7", 7), ("r12", 12), ("r012", None), ("r", None), ("R1", None),
                                         ("r-1", None), ("base", None), (12, None), (None, None), ("r1 ", None)])
def test_one_rule_for_robot_ids(name, index):
    """The base station, the robot agents and the log reader read robot ids alike."""
    from fleet.names import mission_robot, robot_id
    from fleet_basestation import node as base_node
    from fleet_tools import logdata

    assert mission_robot(name) == index
    assert logdata._index(name) == index
    assert base_node._index(name, 100) == index
    if index is None:
        with pytest.raises(ValueError, match="robot id must look like r0, r1"):
            M.robot_index(name)
    else:
        assert M.robot_index(name) == index and robot_id(index) == name
        assert mission_robot(name, index) is None and base_node._index(name, index) is None  # not one of the first `index` robots


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_round_trip(name):
    key, obj = EXAMPLES[name]
    data = encode(name, obj)
    assert isinstance(data, bytes)
    assert b" " not in data.replace(b"no pose for 3 s", b"").replace(b"relay late", b"")  # compact
    assert json.loads(data) == obj
    back = decode(key, data) if key is not None else decode_as(name, data)
    assert back == obj
    if key is not None:
        assert schema_for_key(key) == name


def test_encode_accepts_tuples_and_numpy_values():
    import numpy as np  # (a dependency of the package: never skipped)
    key, obj = EXAMPLES["fleet.RssReport"]
    obj = copy.deepcopy(obj)
    obj["position"] = np.array([35.0, 24.0])
    obj["tick"] = np.int64(25)
    obj["measurements"][0]["position"] = (35.0, 25.0)
    obj["measurements"][0]["rss_dbm"] = np.float64(-48.2)
    assert decode(key, encode("fleet.RssReport", obj)) == EXAMPLES["fleet.RssReport"][1]


def _mutated(name, edit):
    key, obj = EXAMPLES[name]
    obj = copy.deepcopy(obj)
    edit(obj)
    return key, json.dumps(obj).encode()


def _rejects(key, payload, *words):
    with pytest.raises(MessageError) as ei:
        decode(key, payload)
    text = str(ei.value)
    assert "\n" not in text
    for w in words:
        assert w in text, text
    return text


@pytest.mark.parametrize("name", sorted(KEYED))
def test_decode_rejects_wrong_mission(name):
    key, payload = _mutated(name, lambda o: o.__setitem__("mission", "other"))
    _rejects(key, payload, "mission", "other")


@pytest.mark.parametrize("name", sorted(n for n in KEYED if "robot" in KEYED[n][1] and n != "fleet.Event"))
def test_decode_rejects_wrong_robot(name):
    key, payload = _mutated(name, lambda o: o.__setitem__("robot", "r9"))
    _rejects(key, payload, "robot", "r9")


@pytest.mark.parametrize("name", sorted(KEYED))
def test_decode_rejects_missing_and_extra_fields(name):
    key, obj = KEYED[name]
    for field in obj:
        _rejects(*_mutated(name, lambda o, field=field: o.pop(field)), field)
    _rejects(*_mutated(name, lambda o: o.__setitem__("extra", 1)), "extra")


@pytest.mark.parametrize(
    "name, edit, word",
    [
        ("fleet.Clock", lambda o: o.__setitem__("tick", "25"), "tick"),
        ("fleet.Clock", lambda o: o.__setitem__("tick", 25.0), "tick"),  # JSON integers only
        ("fleet.Clock", lambda o: o.__setitem__("tick", True), "tick"),
        ("fleet.Clock", lambda o: o.__setitem__("tick", -1), "tick"),
        ("fleet.Clock", lambda o: o.__setitem__("dt", 0.0), "dt"),
        ("fleet.Clock", lambda o: o.__setitem__("stop", 0), "stop"),
        ("fleet.Clock", lambda o: o.__setitem__("sim_time", -0.5), "sim_time"),
        ("fleet.Clock", lambda o: o.__setitem__("sim_time", 10**30), "sim_time"),
        ("fleet.Plan", lambda o: o.__setitem__("start", [1.0]), "start"),
        ("fleet.Plan", lambda o: o.__setitem__("start", [1.0, 2.0, 3.0]), "start"),
        ("fleet.Plan", lambda o: o.__setitem__("start", [1.0, "2"]), "start"),
        ("fleet.Plan", lambda o: o.__setitem__("algorithm", "astar"), "algorithm"),
        ("fleet.Plan", lambda o: o["legs"][0].__setitem__("kind", "wander"), "legs/0/kind"),
        ("fleet.Plan", lambda o: o["legs"][0].__setitem__("goal", -1), "legs/0/goal"),
        ("fleet.Plan", lambda o: o["legs"][1].__setitem__("planner", "dp-fmm"), "legs/1/planner"),
        ("fleet.Plan", lambda o: o["legs"][0].__setitem__("junk", 1), "legs/0"),
        ("fleet.Plan", lambda o: o.__setitem__("relay_at", [1.0, None]), "relay_at"),
        ("fleet.Event", lambda o: o.__setitem__("type", "party"), "type"),
        ("fleet.Event", lambda o: o.__setitem__("robot", "base"), "robot"),
        ("fleet.Event", lambda o: o.__setitem__("goals", [1.5]), "goals/0"),
        ("fleet.Event", lambda o: o.__setitem__("detail", "x" * 4097), "detail"),
        ("fleet.Obstacle", lambda o: o["walls"][0].__setitem__("material", "wood"), "walls/0/material"),
        ("fleet.Scenario", lambda o: o["signal"].pop("gamma_dbm"), "gamma_dbm"),
        ("fleet.Scenario", lambda o: o["signal"].__setitem__("extra_db", 1.0), "extra_db"),
        ("fleet.Scenario", lambda o: o.__setitem__("scenario", [1, 2]), "scenario"),
        ("foxglove.PoseInFrame", lambda o: o.__setitem__("state", "dancing"), "state"),
        ("foxglove.PoseInFrame", lambda o: o["timestamp"].__setitem__("nsec", 10**9), "timestamp/nsec"),
        ("foxglove.PoseInFrame", lambda o: o["pose"]["orientation"].pop("w"), "orientation"),
        ("foxglove.PoseInFrame", lambda o: o.__setitem__("trail", [[1.0, 2.0]]), "trail/0"),
        ("foxglove.PoseInFrame", lambda o: o.__setitem__("trail", [[1.0, 2.0, 3.0, 4.0]]), "trail/0"),
        ("foxglove.PoseInFrame", lambda o: o.__setitem__("frame_id", "m" * 257), "frame_id"),
        ("foxglove.PosesInFrame", lambda o: o.__setitem__("poses", [{"position": {}}]), "poses/0"),
        ("fleet.RssReport", lambda o: o["measurements"][1].__setitem__("peer", "r 1"), "measurements/1/peer"),
        ("fleet.RssReport", lambda o: o["measurements"][1].__setitem__("peer", "r" * 65), "measurements/1/peer"),
    ],
)
def test_decode_rejects_wrong_values(name, edit, word):
    key, payload = _mutated(name, edit)
    _rejects(key, payload, word)


def test_decode_rejects_too_many_items():
    key, payload = _mutated("fleet.Event", lambda o: o.__setitem__("goals", [0] * 10_001))
    _rejects(key, payload, "goals")


def test_names_in_payloads_are_anchored():
    key, payload = _mutated("fleet.Clock", lambda o: o.__setitem__("mission", MISSION + "\n"))
    _rejects(key, payload)


@pytest.mark.parametrize("text", ["NaN", "Infinity", "-Infinity", "1e999", "-1e400"])
def test_decode_rejects_non_finite_numbers(text):
    key, obj = EXAMPLES["fleet.Clock"]
    payload = json.dumps(obj).replace('"sim_time": 12.5', f'"sim_time": {text}').encode()
    assert text.encode() in payload
    _rejects(key, payload, "JSON")


def test_encode_rejects_nan_and_non_json():
    name, obj = "fleet.Clock", EXAMPLES["fleet.Clock"][1]
    with pytest.raises(MessageError, match="fleet.Clock"):
        encode(name, dict(obj, sim_time=float("nan")))
    with pytest.raises(MessageError):
        encode(name, dict(obj, sim_time=float("inf")))
    with pytest.raises(MessageError):
        encode(name, dict(obj, stop=object()))
    with pytest.raises(MessageError, match="unknown schema"):
        encode("fleet.Nope", obj)
    with pytest.raises(MessageError):
        encode(name, dict(obj, tick=-1))
    loop: dict = {}
    loop["me"] = loop
    with pytest.raises(MessageError):
        encode(name, loop)


def test_decode_rejects_duplicate_keys():
    key, obj = EXAMPLES["fleet.Clock"]
    payload = json.dumps(obj)[:-1] + ', "mission": "evil"}'
    _rejects(key, payload.encode(), "duplicate")


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"null",
        b"[]",
        b"42",
        b'"text"',
        b"{",
        b"\xff\xfe{}",
        b"\xed\xa0\x80",  # UTF-8 encoded surrogate
        b"[" * 100_000 + b"]" * 100_000,
        b'{"a":' * 50_000 + b"1" + b"}" * 50_000,
        b"1" * 5000,
        b'{"mission": ' + b"9" * 5000 + b"}",
        b'{"mission":"' + "é".encode() * 10 + b'"}',
    ],
)
def test_decode_rejects_malformed_payloads(payload):
    _rejects(key_for(MISSION, "clock"), payload)


def test_decode_rejects_huge_payload():
    key, obj = EXAMPLES["fleet.Event"]
    payload = json.dumps(dict(obj, detail="x" * (MAX_PAYLOAD_BYTES + 10))).encode()
    _rejects(key, payload, "over")
    with pytest.raises(MessageError):
        encode("fleet.Event", dict(obj, detail="é" * (MAX_PAYLOAD_BYTES // 2 + 1)))  # > 4 MiB as UTF-8


def test_decode_rejects_non_bytes_and_bad_keys():
    key, obj = EXAMPLES["fleet.Clock"]
    data = encode("fleet.Clock", obj)
    assert decode(key, bytearray(data)) == obj
    assert decode(key, memoryview(data)) == obj
    for bad in (data.decode(), None, 12):
        with pytest.raises(MessageError):
            decode(key, bad)
    for bad_key in ("fleet/x/base/nope", key_for(MISSION, "alive", "r1"), None, 3):
        with pytest.raises(MessageError):
            decode(bad_key, data)


def test_decode_on_the_wrong_key_is_refused():
    _, obj = EXAMPLES["fleet.Clock"]
    with pytest.raises(MessageError):
        decode(key_for(MISSION, "event"), encode("fleet.Clock", obj))


from hypothesis import HealthCheck, given, settings  # noqa: E402 (in the [test] extra)
from hypothesis import strategies as st  # noqa: E402

_fuzz = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

@_fuzz
@given(st.binary(max_size=2048))
def test_decode_random_bytes_raise_only_message_error(data):
    for key in (key_for(MISSION, "clock"), key_for(MISSION, "pose", "r3")):
        try:
            obj = decode(key, data)
        except MessageError as e:
            assert str(e) and "\n" not in str(e)  # one line
        else:
            assert isinstance(obj, dict) and obj.get("mission") == MISSION

_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=20),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=10), children, max_size=5),
    max_leaves=30,
)

@_fuzz
@given(st.dictionaries(st.sampled_from(["mission", "robot", "tick", "sim_time", "dt", "stop", "x"]), _json_values))
def test_decode_random_json_objects_raise_only_message_error(obj):
    payload = json.dumps(obj).encode()  # may hold NaN / Infinity
    for key in (key_for(MISSION, "clock"), key_for(MISSION, "rss", "r3")):
        try:
            out = decode(key, payload)
        except MessageError:
            continue
        assert out["mission"] == MISSION



def test_decode_seeded_random_and_mutated_bytes():
    rng = random.Random(1234)
    valid = [(k, encode(n, o)) for n, (k, o) in KEYED.items()]
    accepted = 0
    for i in range(3000):
        key, data = valid[i % len(valid)]
        if i % 3 == 0:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(200)))
        else:  # flip, drop or insert a few bytes of a valid message
            b = bytearray(data)
            for _ in range(rng.randrange(1, 4)):
                op, p = rng.randrange(3), rng.randrange(len(b))
                if op == 0:
                    b[p] = rng.randrange(256)
                elif op == 1:
                    del b[p]
                else:
                    b.insert(p, rng.randrange(256))
            data = bytes(b)
        try:
            out = decode(key, data)
        except MessageError:
            continue
        accepted += 1
        jsonschema.Draft7Validator(json.loads(schema_json(schema_for_key(key)))).validate(out)
    assert accepted < 3000


def test_message_error_is_a_fleet_error():
    assert issubclass(MessageError, FleetError)


# --------------------------------------------------------------------------- keys


@pytest.mark.parametrize(
    "kind, robot, key",
    [
        ("plan", "r3", f"fleet/{MISSION}/base/plan/r3"),
        ("clock", None, f"fleet/{MISSION}/base/clock"),
        ("event", None, f"fleet/{MISSION}/base/event"),
        ("scenario", None, f"fleet/{MISSION}/base/scenario"),
        ("path", "r3", f"fleet/{MISSION}/robot/r3/path"),
        ("pose", "r3", f"fleet/{MISSION}/robot/r3/pose"),
        ("rss", "r3", f"fleet/{MISSION}/robot/r3/rss"),
        ("obstacle", "r3", f"fleet/{MISSION}/robot/r3/obstacle"),
        ("alive", "r3", f"fleet/{MISSION}/alive/r3"),
        ("alive", None, f"fleet/{MISSION}/alive/base"),
    ],
)
def test_key_for_and_parse_key_round_trip(kind, robot, key):
    assert key_for(MISSION, kind, robot) == key
    assert parse_key(key) == (MISSION, kind, robot)


def test_alive_base_spellings():
    assert key_for(MISSION, "alive", "base") == key_for(MISSION, "alive") == f"fleet/{MISSION}/alive/base"
    with pytest.raises(MessageError, match="liveliness"):
        schema_for_key(key_for(MISSION, "alive"))


@pytest.mark.parametrize("bad", ["", "a b", "a/b", "*", "**", "r3\n", "é", "x" * 65, None, 3])
def test_key_for_rejects_bad_names(bad):
    with pytest.raises(MessageError) as ei:
        key_for(bad, "clock")
    assert "mission" in str(ei.value) and repr(bad)[:20] in str(ei.value)
    with pytest.raises(MessageError, match="robot"):
        key_for(MISSION, "pose", bad)


def test_key_for_rejects_bad_kinds_and_robot_usage():
    with pytest.raises(MessageError, match="unknown key kind"):
        key_for(MISSION, "telemetry", "r1")
    with pytest.raises(MessageError, match="needs a robot"):
        key_for(MISSION, "pose")
    with pytest.raises(MessageError, match="needs a robot"):
        key_for(MISSION, "plan")
    with pytest.raises(MessageError, match="takes no robot"):
        key_for(MISSION, "clock", "r1")
    with pytest.raises(MessageError, match="reserved"):
        key_for(MISSION, "pose", "base")
    assert key_for("x" * 64, "pose", "R_-9" * 16) == f"fleet/{'x' * 64}/robot/{'R_-9' * 16}/pose"


@pytest.mark.parametrize(
    "key",
    [
        "",
        "fleet",
        "fleet/m",
        "fleet/m/base",
        "fleet/m/base/clock/extra",
        "fleet/m/base/plan",
        "fleet/m/base/plan/r1/x",
        "fleet/m/base/pose",
        "fleet/m/robot/r1",
        "fleet/m/robot/r1/clock",
        "fleet/m/robot/base/pose",
        "fleet/m/robot/r1/pose/",
        "fleet/m/alive",
        "fleet/m/alive/r 1",
        "fleet/*/base/clock",
        "fleet/m/robot/*/pose",
        "fleet//base/clock",
        "/fleet/m/base/clock",
        "Fleet/m/base/clock",
        "other/m/base/clock",
        "fleet/m/base/clock\n",
    ],
)
def test_parse_key_rejects_keys_outside_the_space(key):
    with pytest.raises(MessageError) as ei:
        parse_key(key)
    assert "key" in str(ei.value)
    with pytest.raises(MessageError):
        schema_for_key(key)


# --------------------------------------------------------------------------- timestamps


@pytest.mark.parametrize("t", [0.0, 0.1, 1.5, 2.3, 12.999999999, 3600.25, 1e6 + 0.123456789, 4294967295.5])
def test_timestamp_round_trip(t):
    ts = timestamp(t)
    assert set(ts) == {"sec", "nsec"} and 0 <= ts["nsec"] <= 999_999_999
    assert ts["sec"] == int(t) or (ts["sec"] == int(t) + 1 and ts["nsec"] == 0)
    assert abs(from_timestamp(ts) - t) <= 1e-9 * max(1.0, t) * 2
    jsonschema.Draft7Validator(json.loads(schema_json("foxglove.Log"))["properties"]["timestamp"]).validate(ts)


def test_timestamp_exact_cases_and_rejections():
    assert timestamp(0) == {"sec": 0, "nsec": 0}
    assert timestamp(1.5) == {"sec": 1, "nsec": 500_000_000}
    assert timestamp(0.9999999999) == {"sec": 1, "nsec": 0}
    assert from_timestamp({"sec": 2, "nsec": 300_000_000}) == 2.3
    for bad in (-1.0, float("nan"), float("inf"), 2.0**32, True, "1", None):
        with pytest.raises(MessageError):
            timestamp(bad)
    for bad in ({"sec": 1}, {"sec": -1, "nsec": 0}, {"sec": 1, "nsec": 10**9}, {"sec": 1.0, "nsec": 0}, None):
        with pytest.raises(MessageError):
            from_timestamp(bad)


# --------------------------------------------------------------------------- typed messages

from fleet.messages import TYPED, PlanMsg, PoseMsg, wall_from_message, wall_message  # noqa: E402
from fleet.walls import DEFAULT_THICKNESS, Wall  # noqa: E402

_NAME = st.from_regex(r"[A-Za-z0-9_-]{1,8}", fullmatch=True)


def _valid(node: dict, walls: bool = False):
    """A hypothesis strategy of the JSON values that fit a schema node of fleet.messages
    (the subset of draft-07 the schemas use; arrays of at most 3 items). Inside a wall
    (``walls``), numbers are floats and a thickness is never the default: the form
    wall_message writes, which a record keeps byte for byte."""
    if "enum" in node:
        return st.sampled_from(node["enum"])
    if "anyOf" in node:
        return st.one_of([_valid(n, walls) for n in node["anyOf"]])
    t = node["type"]
    if t == "null":
        return st.none()
    if t == "boolean":
        return st.booleans()
    if t == "integer":
        return st.integers(node.get("minimum", 0), min(node.get("maximum", 2**31), 2**31))
    if t == "number":
        lo, excl = (node["exclusiveMinimum"], True) if "exclusiveMinimum" in node else (node.get("minimum"), False)
        floats = st.floats(lo, node.get("maximum"), allow_nan=False, exclude_min=excl)
        if walls:
            return floats
        return st.one_of(floats, st.integers(int(lo) + 1 if excl else int(lo), int(node["maximum"])))
    if t == "string":
        pattern = node.get("pattern")
        if pattern is None:
            return st.text(max_size=min(node.get("maxLength", 10), 10))
        return _NAME.filter(lambda s: s != "base") if pattern.startswith("^(?!base") else _NAME
    if t == "array":
        if isinstance(node["items"], list):
            return st.tuples(*(_valid(n, walls) for n in node["items"])).map(list)
        return st.lists(_valid(node["items"], walls), min_size=node.get("minItems", 0), max_size=min(node.get("maxItems", 3), 3))
    assert t == "object", node
    props = node["properties"]
    in_wall = walls or set(props) == {"from", "to", "material", "thickness"}
    strategies = {k: _valid(v, in_wall) for k, v in props.items()}
    if in_wall and "thickness" in strategies:
        strategies["thickness"] = strategies["thickness"].filter(lambda th: th != DEFAULT_THICKNESS)
    required = {k: s for k, s in strategies.items() if k in node["required"]}
    optional = {k: s for k, s in strategies.items() if k not in node["required"]}
    # in schema order, as the nodes write them
    return st.fixed_dictionaries(required, optional=optional).map(lambda d: {k: d[k] for k in props if k in d})


def _typed_message():
    return st.sampled_from(sorted(TYPED)).flatmap(lambda name: st.tuples(st.just(name), _valid(M.schema(name))))


def test_every_keyed_record_type_is_registered():
    assert set(TYPED) == {"fleet.Plan", "fleet.Event", "foxglove.PosesInFrame", "foxglove.PoseInFrame", "fleet.RssReport", "fleet.Obstacle"}
    for name, cls in TYPED.items():
        key, obj = EXAMPLES[name]
        x = cls.from_dict(obj)
        assert x.key() == key and x.encode() == encode(name, obj)
        assert cls.decode(x.encode(), key) == x == cls.decode(x.encode())


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_typed_message())
def test_typed_round_trip_dict_record_bytes_record(item):
    name, obj = item
    cls = TYPED[name]
    x = cls.from_dict(obj)
    assert x.to_dict() == obj  # same fields, same values
    data = x.encode()
    assert data == encode(name, obj)  # the bytes the dict gives: the wire format is the dicts'
    assert cls.decode(data) == x
    assert cls.decode(data, x.key()) == x
    assert cls.decode(data).encode() == data


def _nodes(obj, path=()):
    """Every (path, value) below the top of a message dict."""
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        yield path + (k,), v
        yield from _nodes(v, path + (k,))


def _replaced(obj, path, value):
    out = copy.deepcopy(obj)
    node = out
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return out


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_typed_message(), st.data())
def test_typed_decode_rejects_a_bad_field_and_names_it(item, data):
    name, obj = item
    cls = TYPED[name]
    path = data.draw(st.sampled_from(list(_nodes(obj))))[0]
    # an object fits no field of these messages: every object is closed, every leaf is not one
    bad = _replaced(obj, path, {"?": None})
    where = "/".join(map(str, path))
    with pytest.raises(MessageError) as e1:
        cls.from_dict(bad)
    with pytest.raises(MessageError) as e2:
        cls.decode(json.dumps(bad).encode())
    for e in (e1, e2):
        text = str(e.value)
        assert text.startswith(f"{name} at ") and "\n" not in text, text
        # the field itself, or (inside an anyOf: a point or null) the field that holds it
        named = text[len(f"{name} at "):].split(":", 1)[0]
        assert (where + "/").startswith(named + "/"), (where, text)


def test_typed_decode_refuses_another_kinds_key_and_a_foreign_mission():
    key, obj = EXAMPLES["fleet.Plan"]
    data = encode("fleet.Plan", obj)
    with pytest.raises(MessageError, match="carries fleet.Plan, not foxglove.PoseInFrame"):
        PoseMsg.decode(data, key)
    with pytest.raises(MessageError, match="mission"):
        PlanMsg.decode(data, key_for("other", "plan", "r3"))
    with pytest.raises(MessageError, match="Leg at speed: unknown field"):
        PlanMsg._build(dict(obj, legs=[dict(obj["legs"][0], speed=1.0)]))


def test_optional_fields_are_left_out_when_unset_and_kept_when_set():
    key, obj = EXAMPLES["fleet.Event"]
    ev = M.EventMsg.from_dict(obj)
    assert ev.method is None and ev.unserved is None and "method" not in ev.to_dict()
    withs = dict(obj, method="dpa-fmm clustering", unserved=[3])
    ev2 = M.EventMsg.from_dict(withs)
    assert ev2.unserved == (3,) and ev2.to_dict() == withs and list(ev2.to_dict())[-2:] == ["method", "unserved"]
    # a required field that may be null stays, as null
    assert M.EventMsg.from_dict(dict(obj, robot=None)).to_dict()["robot"] is None


@pytest.mark.parametrize("w", [Wall((1.0, 2.0), (3.0, 4.0)), Wall((1, 2), (3, 4), "glass", 0.05), Wall((0.5, 0.0), (0.5, 9.0), "concrete", 0.4)])
def test_the_wall_conversion(w):
    m = wall_message(w)
    assert wall_from_message(m) == w and all(isinstance(v, float) for v in m["from"] + m["to"])
    assert ("thickness" in m) == (w.thickness != DEFAULT_THICKNESS)
    ob = M.ObstacleMsg("m", "r0", 1.0, (w,))
    assert M.ObstacleMsg.decode(ob.encode(), ob.key()).walls == (w,)


def test_records_built_by_hand_give_the_nodes_bytes():
    key, obj = EXAMPLES["foxglove.PoseInFrame"]
    pose = M.PoseMsg(M.Timestamp.of(12.5), "map", M.Pose3D.planar(35, 24), MISSION, "r3", 25, 12.5, "moving", ((12.0, 34.5, 24.0), (12.5, 35.0, 24.0)))
    assert pose.encode() == encode("foxglove.PoseInFrame", obj) and pose.key() == key
    assert pose.timestamp.seconds == 12.5 and pose.pose.xy == (35.0, 24.0)
    key, obj = EXAMPLES["foxglove.PosesInFrame"]
    path = M.PathMsg.decode(encode("foxglove.PosesInFrame", obj), key)
    assert path.points == ((35.0, 24.0), (35.0, 24.0))
    assert M.EventMsg("m", 1.0, "mission_done", None, (), "").key() == key_for("m", "event")


def _recording(base_cls):
    class Recording(base_cls):
        """The loopback bus of test_runtime, keeping every (key, payload) the nodes sent."""

        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            self.seen: list[tuple[str, bytes]] = []

        def from_base(self, items):
            n = len(self.q)
            super().from_base(items)
            self.seen.extend(list(self.q)[n:])

        def from_robot(self, robot, items):
            n = len(self.q)
            super().from_robot(robot, items)
            self.seen.extend(list(self.q)[n:])

    return Recording


def _node_missions(records: bool = True) -> list[tuple[str, bytes]]:
    """Every message the base station and the robot agents (in this process) publish in
    two missions with a wall that appears at t = 5 s: one where it cuts links before a
    robot reports it (recoveries: poses with ``back_to``), one in another building with
    --refit where the wall is glass, thicker than the default (plans with walls and a
    ``signal``). ``records``: the base station reads the robots' messages as records
    (else as the decoded dicts basestation.run hands it)."""
    from fleet.generate import random_office
    from fleet.refit import RefitConfig
    from fleet.scenario import scenario_from_dict, scenario_to_dict
    from harness.nodes import LoopbackBus as _LoopbackBus
    from harness.nodes import run_nodes as _run_nodes

    d = scenario_to_dict(random_office(4, 1))
    bx, by = d["base_station"]
    a, b = [bx - 3.0, by - 2.0], [bx - 2.0, by - 2.0]
    cut = dict(d, events=[{"time": 5.0, "type": "obstacle", "walls": [[a, b]]}])
    refit = dict(d, events=[{"time": 5.0, "type": "obstacle", "walls": [{"from": a, "to": b, "material": "glass", "thickness": 0.3}]}],
                 world={"signal": {"wall_db": 6.0, "n_los": 2.0, "n_nlos": 2.0, "l0_db": 44.0}})
    bus_cls = type("Bus", (_recording(_LoopbackBus),), {"records": records})
    out = []
    for scn, config in ((cut, None), (refit, RefitConfig())):
        _, bus = _run_nodes(scenario_from_dict(scn), "dpa-fmm", "typed", bus_cls=bus_cls, refit=config)
        out += bus.seen
    return out


@pytest.fixture(scope="module")
def node_payloads():
    return _node_missions()


@pytest.mark.slow
@pytest.mark.xdist_group("node_payloads")  # one worker: the fixture (in-process missions) runs once
def test_the_base_station_reads_records_and_decoded_dicts_alike(node_payloads):
    """basestation.run hands the base station decoded dicts, the loopback bus records:
    the same missions send the same bytes either way."""
    assert _node_missions(records=False) == node_payloads


@pytest.mark.slow
@pytest.mark.xdist_group("node_payloads")  # one worker: the fixture (in-process missions) runs once
def test_typed_records_reproduce_every_payload_the_nodes_publish(node_payloads):
    kinds, optional = collections.Counter(), set()
    for key, data in node_payloads:
        name = M.schema_for_key(key)
        cls = TYPED.get(name)
        if cls is None:
            continue
        x = cls.decode(data, key)
        assert x.encode() == data, key
        assert x.to_dict() == decode(key, data)
        kinds[name] += 1
        optional |= {f for f in ("walls", "signal", "method", "unserved", "recover", "back_to", "rejoin") if getattr(x, f, None)}
        if name == "fleet.Plan":
            optional |= {"thickness"} if any(w.thickness != DEFAULT_THICKNESS for w in x.walls or ()) else set()
    assert set(kinds) == set(TYPED), kinds
    assert optional >= {"walls", "thickness", "signal", "method", "unserved", "recover", "back_to"}, optional


def test_leaf_records_from_dicts_build_and_refuse_as_the_field_loop():
    """Records whose fields are all required and unconverted (Vector3, Quaternion,
    Timestamp) are built in one call when the dict has as many keys as fields: the
    same record, and the same refusals naming the bad key."""
    v = M.Vector3._build({"x": 1.0, "y": 2, "z": -0.5})
    assert v == M.Vector3(1.0, 2, -0.5) and type(v.y) is int  # values as given, none converted
    q = M.Quaternion._build({"w": 1.0, "z": 0.0, "y": 0.0, "x": 0.0})  # any key order
    assert q == M.Quaternion(0.0, 0.0, 0.0, 1.0)
    with pytest.raises(M.MessageError, match=r"Vector3 at q: unknown field"):
        M.Vector3._build({"x": 1.0, "y": 2.0, "q": 0.0})  # as many keys, one unknown
    with pytest.raises(M.MessageError, match=r"Vector3 at z: missing"):
        M.Vector3._build({"x": 1.0, "y": 2.0})
    with pytest.raises(M.MessageError, match=r"Vector3: expected an object, got list"):
        M.Vector3._build([1.0, 2.0, 3.0])
    p = M.Pose3D._build({"position": {"x": 1.0, "y": 2.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})
    assert p == M.Pose3D.planar(1.0, 2.0)


def test_a_paths_poses_build_as_the_field_loop_and_refuse_in_its_words():
    """PathMsg's poses are built in one expression when every pose has exactly its two
    fields (fleet.messages._read_poses): the same records as the field loop, on seeded
    random poses; any other pose goes through the loop and is refused in its words."""
    rng = np.random.default_rng(5)
    loop = M._many(M.Pose3D)[0]
    for n in (0, 1, 30, 120):
        poses = [{"position": {"x": float(x), "y": float(y), "z": 0}, "orientation": {"w": 1.0, "x": 0.0, "y": 0.0, "z": float(z)}}
                 for x, y, z in rng.normal(size=(n, 3))]
        got, want = M._read_poses(poses), loop(poses)
        assert got == want and [type(p.position.z) for p in got] == [type(p.position.z) for p in want]  # (values as given)
    good = {"position": {"x": 1.0, "y": 2.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
    bad = [
        {**good, "extra": 1},  # a third field
        {"position": good["position"]},  # one missing
        {"position": {"x": 1.0, "y": 2.0, "q": 0.0}, "orientation": good["orientation"]},  # a misspelt key
        {"position": {"x": 1.0, "y": 2.0}, "orientation": good["orientation"]},
        {"position": good["position"], "orient": good["orientation"]},
        [1.0, 2.0],
        "ab",
    ]
    for b in bad:
        with pytest.raises(M.MessageError) as fast:
            M._read_poses([good, b])
        with pytest.raises(M.MessageError) as slow:
            loop([good, b])
        assert str(fast.value) == str(slow.value), b
    path = M.PathMsg(timestamp=M.Timestamp.of(1.0), frame_id="map", poses=tuple(M.Pose3D.planar(0.5 * k, 0.25 * k) for k in range(30)),
                     mission="m", robot="r1", seq=0, leg=0, priority=0, depart=0.0, sim_time=1.0)
    assert M.PathMsg.decode(path.encode(), path.key()) == path
