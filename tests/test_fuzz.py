"""Property-based fuzzing (hypothesis, bounded) of the input boundaries:

- scenario mappings mutated from a valid office: scenario_from_dict returns a Scenario
  or raises a one-line ScenarioError, nothing else; the same through YAML files and
  `fleet plan` (exit 0 or 2, one 'fleet: error:' line, no JSON written on 2);
- message payloads on every key of the mission key space: decode raises MessageError or
  returns a dict that re-validates against the key's schema;
- the node state machines (BaseStation, RobotAgent) under schema-valid adversarial
  messages: no exception (RobotAgent: none but FleetError/ValueError), invariants hold.

The number of cases hypothesis ran per property is printed at the end of the module
(``pytest -s tests/test_fuzz.py``) and kept in ``CASES``.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from fleet.errors import FleetError, ScenarioError
from fleet.generate import random_office
from fleet.messages import (
    MessageError,
    decode,
    encode,
    key_for,
    parse_key,
    schema_for_key,
    schema_for_kind,
    timestamp,
    validate,
)
from fleet.scenario import Scenario, scenario_from_dict, scenario_to_dict
from fleet_tools.cli import main

CASES: Counter = Counter()
# No example database (nothing written to .hypothesis/) and no shrinking: a failure is
# reported as first found, which keeps the module's run time bounded (< 60 s) even when a
# property fails. The bugs found so far also have explicit @example / fixed tests below.
FUZZ = settings(
    deadline=None,
    suppress_health_check=list(HealthCheck),
    database=None,
    phases=(Phase.explicit, Phase.generate),
)


@pytest.fixture(scope="module", autouse=True)
def _report_cases():
    yield
    sys.__stderr__.write("\nhypothesis cases tried per property: " + json.dumps(dict(CASES), sort_keys=True) + "\n")
    sys.__stderr__.write("RobotAgent refusals seen: " + json.dumps(dict(AGENT_ERRORS.most_common(20)), indent=1) + "\n")


BASE_SCN = random_office(4, 0)
BASE_DICT = scenario_to_dict(BASE_SCN)

# ------------------------------------------------------------------ junk values

JUNK_SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e300, -1e300, 1e12, 2**63, float("nan"), float("inf"), -float("inf")]),
    st.text(max_size=12),
    st.sampled_from(["", "concrete", "glass", "obstacle", "1", "a b", "x/y", "image.yaml"]),
)
JUNK = st.recursive(
    JUNK_SCALARS,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=10,
)
COORD_NEAR = st.floats(min_value=-30.0, max_value=120.0, allow_nan=False)
UNKNOWN_KEYS = st.one_of(st.text(min_size=1, max_size=10), st.sampled_from(["image", "origin", "speed", "extra", "walls", "from", "Version"]))


def _paths(obj, prefix=()):
    """Every (path) inside a nested dict/list, the root excluded."""
    out = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.append(prefix + (k,))
            out += _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.append(prefix + (i,))
            out += _paths(v, prefix + (i,))
    return out


def _get(obj, path):
    for p in path:
        obj = obj[p]
    return obj


def _containers(obj):
    return [()] + [p for p in _paths(obj) if isinstance(_get(obj, p), (dict, list))]


@st.composite
def mutated_scenario(draw, base=BASE_DICT):
    d = copy.deepcopy(base)
    n_mut = draw(st.integers(min_value=1, max_value=4))
    for _ in range(n_mut):
        op = draw(
            st.sampled_from(
                ["drop", "unknown", "junk", "point_len", "wall", "goal_move", "resolution", "huge_map", "events", "signal", "robots", "image", "toplevel"]
            )
        )
        if op in ("drop", "junk"):
            paths = _paths(d)
            if not paths:
                continue
            # favour the top-level and map keys: they are few against hundreds of wall coordinates
            short = [p for p in paths if len(p) <= 2]
            path = draw(st.sampled_from(short if draw(st.booleans()) else paths))
            parent = _get(d, path[:-1])
            if op == "drop":
                del parent[path[-1]]
            else:
                parent[path[-1]] = draw(JUNK)
        elif op == "unknown":
            cont = [p for p in _containers(d) if isinstance(_get(d, p), dict)]
            if cont:
                target = _get(d, draw(st.sampled_from(cont)))
                target[draw(UNKNOWN_KEYS)] = draw(JUNK)
        elif op == "point_len":
            where = draw(st.sampled_from(["base_station", "goals", "robots"]))
            pt = draw(st.lists(st.floats(min_value=0, max_value=50), max_size=5).filter(lambda v: len(v) != 2))
            if where == "base_station":
                d["base_station"] = pt
            else:
                lst = d.setdefault(where, [list(d.get("base_station", [1, 1]))])
                if isinstance(lst, list) and lst:
                    lst[draw(st.integers(0, len(lst) - 1))] = pt
        elif op == "wall":
            mp = d.get("map")
            if isinstance(mp, dict):
                walls = mp.setdefault("walls", [])
                if isinstance(walls, list):
                    bad = draw(
                        st.one_of(
                            JUNK,
                            st.lists(st.lists(COORD_NEAR, max_size=3), max_size=4),
                            st.fixed_dictionaries({"from": st.lists(COORD_NEAR, max_size=3)}, optional={"to": JUNK, "material": JUNK, "extra": JUNK}),
                            st.fixed_dictionaries({"from": st.tuples(COORD_NEAR, COORD_NEAR).map(list), "to": st.tuples(COORD_NEAR, COORD_NEAR).map(list),
                                                  "material": st.sampled_from(["concrete", "glass", "wood", "", None])}),
                            # a valid wall at an arbitrary place: may cut a goal off or land on one
                            st.tuples(COORD_NEAR, COORD_NEAR, COORD_NEAR, COORD_NEAR).map(lambda t: [[t[0], t[1]], [t[2], t[3]]]),
                        )
                    )
                    if walls and draw(st.booleans()):
                        walls[draw(st.integers(0, len(walls) - 1))] = bad
                    else:
                        walls.append(bad)
        elif op == "goal_move":
            goals = d.get("goals")
            if isinstance(goals, list) and goals:
                k = draw(st.integers(0, len(goals) - 1))
                goals[k] = draw(
                    st.one_of(
                        st.tuples(COORD_NEAR, COORD_NEAR).map(list),
                        # on a wall of the map
                        st.sampled_from([[0.25, 0.25], [10.0, 22.0], [9.75, 5.0], [69.75, 30.0], [70.0, 50.0], [-1.0, 3.0], [35.0, 50.0]]).map(list),
                    )
                )
        elif op == "resolution":
            if isinstance(d.get("map"), dict):
                d["map"]["resolution"] = draw(st.sampled_from([0, 0.0, -0.25, -1, 1e-9, 1e-3, 0.001, 5.0, 17.5, 100.0, 1e300, float("nan"), float("inf"), True, "0.25", None]))
        elif op == "huge_map":
            if isinstance(d.get("map"), dict):
                d["map"][draw(st.sampled_from(["width", "height"]))] = draw(st.sampled_from([1e6, 1e12, 1e300, 2**64, 0, -70.0, 0.5, 3.0, 5000.0, float("inf")]))
        elif op == "events":
            d["events"] = draw(
                st.one_of(
                    JUNK,
                    st.lists(
                        st.fixed_dictionaries(
                            {"time": st.one_of(st.floats(min_value=-10, max_value=100), JUNK), "type": st.sampled_from(["obstacle", "fire", None])},
                            optional={"walls": st.one_of(JUNK, st.lists(st.tuples(COORD_NEAR, COORD_NEAR, COORD_NEAR, COORD_NEAR).map(lambda t: [[t[0], t[1]], [t[2], t[3]]]), max_size=2)), "x": JUNK},
                        ),
                        max_size=3,
                    ),
                )
            )
        elif op == "signal":
            names = ["tx_power_dbm", "l0_db", "n_los", "n_nlos", "wall_db", "glass_db", "sigma2_los", "sigma2_nlos", "gamma_dbm", "bogus"]
            d["signal"] = draw(st.one_of(JUNK, st.dictionaries(st.sampled_from(names), st.one_of(st.floats(allow_nan=True, allow_infinity=True), JUNK), max_size=4)))
        elif op == "robots":
            d["robots"] = draw(st.one_of(JUNK, st.lists(st.tuples(COORD_NEAR, COORD_NEAR).map(list), max_size=6)))
        elif op == "image":
            if isinstance(d.get("map"), dict):
                if draw(st.booleans()):
                    d["map"] = {"image": draw(JUNK)}
                else:
                    d["map"]["image"] = draw(st.one_of(JUNK, st.just("/nonexistent/floor.yaml")))
        elif op == "toplevel":
            d = draw(st.one_of(JUNK, st.just(d)))
            if not isinstance(d, dict):
                return d
    return d


def _check_scenario_outcome(d):
    try:
        scn = scenario_from_dict(d)
    except ScenarioError as e:
        msg = str(e)
        assert msg and "\n" not in msg and "\r" not in msg, f"multi-line ScenarioError: {msg!r}"
        return "error"
    assert isinstance(scn, Scenario)
    return "ok"


_MAT_LIST = copy.deepcopy(BASE_DICT)
_MAT_LIST["map"]["walls"].append({"from": [1.0, 1.0], "to": [2.0, 1.0], "material": []})


@settings(FUZZ, max_examples=400)
@given(mutated_scenario())
@example(_MAT_LIST)  # wall material [] (unhashable): TypeError from scenario_from_dict
@example(dict(BASE_DICT, **{"x\ny": 1}))  # unknown key with a newline: two-line error
def test_scenario_from_dict_mutations(d):
    CASES["scenario_from_dict/mutations"] += 1
    CASES["scenario_from_dict/" + _check_scenario_outcome(d)] += 1


@settings(FUZZ, max_examples=150)
@given(JUNK)
@example({"\n": None})
def test_scenario_from_dict_junk(d):
    CASES["scenario_from_dict/junk"] += 1
    _check_scenario_outcome(d)


def _plan_payload():
    return st.one_of(
        mutated_scenario().map(lambda d: yaml.safe_dump(d, sort_keys=False).encode()),
        st.text(max_size=300).map(lambda s: s.encode("utf-8", "surrogatepass")),
        st.binary(max_size=300),
        st.just(b""),
        mutated_scenario().map(lambda d: json.dumps(d, allow_nan=True).encode()),
    )


@settings(FUZZ, max_examples=60)
@given(_plan_payload())
@example(yaml.safe_dump(_MAT_LIST).encode())
def test_plan_cli_on_fuzzed_files(payload):
    CASES["plan_cli/files"] += 1
    with tempfile.TemporaryDirectory() as td:
        src = Path(td) / "s.yaml"
        src.write_bytes(payload)
        out = Path(td) / "out.json"
        err, so = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(so):
            code = main(["plan", str(src), "-a", "fmm", "--json", str(out)])
        assert code in (0, 2), (code, err.getvalue())
        CASES[f"plan_cli/exit{code}"] += 1
        if code == 2:
            lines = err.getvalue().splitlines()
            assert len(lines) == 1 and lines[0].startswith("fleet: error:"), err.getvalue()
            assert not out.exists()
            assert sorted(p.name for p in Path(td).iterdir()) == ["s.yaml"]
        else:
            assert out.exists()


# ------------------------------------------------------------------ messages

MISSION = "office-a_1"
LONG = "M" * 64
POSE = {"position": {"x": 35.0, "y": 24.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def examples(mission: str, robot: str) -> dict[str, dict]:
    """kind -> a valid message for ``mission`` / ``robot`` (as tests/test_messages.py)."""
    return {
        "plan": {
            "mission": mission, "robot": robot, "seq": 2, "sim_time": 12.5, "algorithm": "dpa-fmm", "start": [35.0, 24.0],
            "legs": [
                {"kind": "visit", "goal": 4, "target": [5.0, 45.0], "depart": 0.0, "planner": "ca-fmm", "priority": 1, "relays": ["r1"]},
                {"kind": "relay", "goal": None, "target": [40.0, 30.0], "depart": 31.25, "planner": "fmm", "priority": 3, "relays": None},
            ],
            "relay_at": [40.0, 30.0],
            "walls": [{"from": [1.0, 1.0], "to": [2.0, 1.0], "material": "glass"}],
        },
        "clock": {"mission": mission, "tick": 25, "sim_time": 12.5, "dt": 0.5, "stop": False},
        "event": {"mission": mission, "sim_time": 30.0, "type": "robot_lost", "robot": "r1", "goals": [2, 7], "detail": "no pose for 3 s"},
        "path": {"timestamp": timestamp(12.5), "frame_id": "map", "poses": [POSE, copy.deepcopy(POSE)], "mission": mission, "robot": robot, "seq": 2, "leg": 0,
                 "priority": 0, "depart": 0.0, "sim_time": 12.5},
        "pose": {"timestamp": timestamp(12.5), "frame_id": "map", "pose": copy.deepcopy(POSE), "mission": mission, "robot": robot, "tick": 25, "sim_time": 12.5, "state": "moving",
                 "trail": [[12.0, 34.5, 24.0], [12.5, 35.0, 24.0]]},
        "rss": {"mission": mission, "robot": robot, "tick": 25, "sim_time": 12.5, "position": [35.0, 24.0],
                "measurements": [{"peer": "base", "position": [35.0, 25.0], "rss_dbm": -48.2}, {"peer": "r1", "position": [10.0, 5.0], "rss_dbm": -77.9}]},
        "obstacle": {"mission": mission, "robot": robot, "sim_time": 30.0, "walls": [{"from": [30.0, 20.0], "to": [30.0, 30.0], "material": "concrete"}]},
        "coverage": {"mission": mission, "robot": robot, "seq": 2, "leg": 0, "priority": 4, "sim_time": 12.5, "map": "0123456789abcdef", "shape": [2, 3],
                     "fields": [{"source": [34.5, 24.5], "concrete": "eJxjYGAEQhBgYgAAACIABQ==", "glass": "eJxjYEAAAAAMAAE="}]},
        "scenario": {"mission": mission, "sim_time": 0.0, "scenario": {"version": 1, "name": "a", "map": {"width": 70.0, "height": 50.0, "resolution": 0.25},
                                                                     "base_station": [35.0, 25.0], "goals": [[5.0, 45.0]]},
                     "signal": {"tx_power_dbm": 0.0, "l0_db": 44.0, "n_los": 1.7, "n_nlos": 1.4, "wall_db": 10.0, "glass_db": 2.5, "sigma2_los": 3.45, "sigma2_nlos": 3.25, "gamma_dbm": -70.0},
                     "algorithm": "dp-fmm", "seed": 7},
    }


MSG_KINDS = ("plan", "clock", "event", "scenario", "path", "pose", "rss", "obstacle", "coverage")
ROBOT_KINDS = ("plan", "path", "pose", "rss", "obstacle", "coverage")
MISSIONS = (MISSION, LONG, "m", "0")
ROBOTS = ("r3", "r0", "R" * 64, "base_", "Base", "x-y_z")


@st.composite
def keys(draw):
    """(key, mission, kind, robot or None); some keys name robot 'base' (invalid)."""
    kind = draw(st.sampled_from(MSG_KINDS))
    mission = draw(st.sampled_from(MISSIONS))
    robot = draw(st.sampled_from(ROBOTS)) if kind in ROBOT_KINDS else None
    if robot is not None and draw(st.integers(0, 9)) == 0:
        # robot 'base' (reserved), and a 65-char name: built by hand, key_for refuses them
        bad = draw(st.sampled_from(["base", "r" * 65, "a b", "", "r0\n"]))
        key = f"fleet/{mission}/base/plan/{bad}" if kind == "plan" else f"fleet/{mission}/robot/{bad}/{kind}"
        return key, mission, kind, bad
    return key_for(mission, kind, robot), mission, kind, robot


JSON_SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(2**64), max_value=2**64),
    st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=20),
    st.sampled_from([MISSION, LONG, "r3", "base", "map", "visit", "relay", "fmm", "ca-fmm", "concrete", "moving", 0, -1, 2**53, 1e10, 1e11, -1e7]),
)
JSON_VALUES = st.recursive(
    JSON_SCALARS,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=10), inner, max_size=5)),
    max_leaves=15,
)


@st.composite
def mutated_message(draw, mission, kind, robot):
    obj = copy.deepcopy(examples(mission, robot if robot is not None else "r3")[kind])
    for _ in range(draw(st.integers(0, 4))):
        op = draw(st.sampled_from(["junk", "drop", "add", "mission", "robot", "nothing"]))
        paths = _paths(obj)
        if op == "junk" and paths:
            path = draw(st.sampled_from(paths))
            _get(obj, path[:-1])[path[-1]] = draw(st.one_of(JSON_VALUES, st.floats(allow_nan=True, allow_infinity=True)))
        elif op == "drop" and paths:
            path = draw(st.sampled_from(paths))
            del _get(obj, path[:-1])[path[-1]]
        elif op == "add":
            cont = [p for p in _containers(obj) if isinstance(_get(obj, p), dict)]
            _get(obj, draw(st.sampled_from(cont)))[draw(st.text(max_size=8))] = draw(JSON_VALUES)
        elif op == "mission":
            obj["mission"] = draw(st.sampled_from(MISSIONS + ("other", "a/b", "")))
        elif op == "robot":
            obj["robot"] = draw(st.sampled_from(ROBOTS + ("base", "r4", None, 3)))
    return obj


@st.composite
def keyed_payloads(draw):
    key, mission, kind, robot = draw(keys())
    how = draw(st.sampled_from(["bytes", "json", "mutated", "mutated", "mutated"]))
    if how == "bytes":
        payload = draw(st.one_of(st.binary(max_size=200), st.sampled_from([b"", b"{}", b"[]", b"null", b"NaN", b'{"a":1,"a":2}', b"1" * 50, b"[" * 5000, b"\xff\xfe"])))
    elif how == "json":
        payload = json.dumps(draw(JSON_VALUES)).encode()
    else:
        obj = draw(mutated_message(mission, kind, robot))
        payload = json.dumps(obj, allow_nan=True, ensure_ascii=draw(st.booleans())).encode("utf-8", "surrogatepass")
    return key, mission, kind, robot, how, payload


@settings(FUZZ, max_examples=1500)
@given(keyed_payloads())
def test_decode_raises_message_error_or_returns_a_valid_message(case):
    key, mission, kind, robot, how, payload = case
    CASES["decode/" + how] += 1
    try:
        obj = decode(key, payload)
    except MessageError as e:
        assert "\n" not in str(e)
        CASES["decode/rejected"] += 1
        return
    CASES["decode/accepted"] += 1
    assert isinstance(obj, dict)
    validate(schema_for_key(key), obj)
    m, k, r = parse_key(key)
    assert (m, k) == (mission, kind) and obj["mission"] == mission
    if r is not None and "robot" in obj:
        assert obj["robot"] == r


@pytest.mark.parametrize("kind", MSG_KINDS)
def test_unmutated_examples_decode(kind):
    for mission in MISSIONS:
        robot = "R" * 64 if kind in ROBOT_KINDS else None
        key = key_for(mission, kind, robot)
        obj = examples(mission, robot or "r3")[kind]
        assert decode(key, encode(schema_for_kind(kind), obj)) == obj
        if "mission" in obj:
            wrong = dict(obj, mission="other")
            with pytest.raises(MessageError):
                decode(key, json.dumps(wrong).encode())
        if robot is not None:
            with pytest.raises(MessageError):
                decode(key, json.dumps(dict(obj, robot="r1")).encode())
            with pytest.raises(MessageError):
                decode(f"fleet/{mission}/robot/base/{kind}" if kind != "plan" else f"fleet/{mission}/base/plan/base", json.dumps(dict(obj, robot="base")).encode())


# ------------------------------------------------------------------ node state machines

SMALL = random_office(3, 0, width=20.0, height=20.0, resolution=0.5)
W, H = SMALL.map.width, SMALL.map.height
NODE_MISSION = "fuzz"

ANY_COORD = st.one_of(
    st.floats(min_value=0.0, max_value=W, allow_nan=False),
    st.floats(min_value=-1e7, max_value=1e7, allow_nan=False),
    st.sampled_from([0.0, W, -0.0, 1e7, -1e7, 1e-300]),
)
IN_MAP = st.floats(min_value=0.0, max_value=W, allow_nan=False)
# The schemas' simulation-time range is Foxglove's: [0, 2**32 - 1] s.
TIME = st.one_of(st.floats(min_value=0.0, max_value=100.0, allow_nan=False), st.floats(min_value=0.0, max_value=2.0**32 - 1, allow_nan=False), st.sampled_from([0.0, 2.0**32 - 1, 2.0**32 - 1.5]))
COUNT = st.one_of(st.integers(0, 100), st.integers(0, 2**53 - 1))
POINT = st.tuples(ANY_COORD, ANY_COORD).map(list)
# Planning targets/sources for the robot agent: in the map or up to 50 m outside it. Far
# away (schema allows +-1e7 m) is its own test below: the agent then allocates
# unbounded memory (see test_robot_agent_plan_with_a_far_source_is_bounded).
NEAR = st.floats(min_value=-50.0, max_value=W + 50.0, allow_nan=False)
NEAR_POINT = st.tuples(NEAR, NEAR).map(list)
IN_POINT = st.tuples(IN_MAP, IN_MAP).map(list)
ROBOT_NAMES = st.one_of(st.sampled_from(["r0", "r1", "r2", "r3", "r99", "r999999", "base_", "x", "R" * 64, "r01"]), st.from_regex(r"\A[A-Za-z0-9_-]{1,64}\Z").filter(lambda s: s != "base"))
WALL = st.fixed_dictionaries({"from": IN_POINT, "to": IN_POINT, "material": st.sampled_from(["concrete", "glass"])})
POSE_ST = st.builds(lambda x, y: {"position": {"x": x, "y": y, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}, ANY_COORD, ANY_COORD)
_NEAR_C = st.floats(min_value=-50.0, max_value=W + 50.0, allow_nan=False)
# Path poses stay within 50 m of the map here: a path segment of 1e7 m (schema-valid) is
# resampled every 0.5 m into ~3e7 rows (see test_far_coordinates_are_bounded below).
PATH_POSE_ST = st.builds(lambda x, y: {"position": {"x": x, "y": y, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}, _NEAR_C, _NEAR_C)


def _checked(kind: str, obj: dict, robot: str | None) -> dict:
    """What a node receives: the message through encode and decode on its key."""
    key = key_for(NODE_MISSION, kind, robot)
    return decode(key, encode(schema_for_kind(kind), obj))


def pose_msg(robot):
    def build(pose, tick, t, state, trail, back_to):
        d = {"timestamp": timestamp(min(t, 2.0**32 - 1)), "frame_id": "map", "pose": pose, "mission": NODE_MISSION, "robot": robot,
             "tick": tick, "sim_time": t, "state": state, "trail": trail}
        return d if back_to is None else {**d, "back_to": back_to}

    return st.builds(
        build, POSE_ST, COUNT, TIME, st.sampled_from(["moving", "waiting", "idle", "lost", "recovering"]),
        st.lists(st.tuples(TIME, ANY_COORD, ANY_COORD).map(list), max_size=6), st.one_of(st.none(), IN_POINT),
    )


def path_msg(robot, seq, leg):
    return st.builds(
        lambda poses, s, lg, depart, t: {"timestamp": timestamp(min(t, 2.0**32 - 1)), "frame_id": "map", "poses": poses, "mission": NODE_MISSION, "robot": robot,
                                          "seq": s, "leg": lg, "priority": lg, "depart": depart, "sim_time": t},
        st.lists(PATH_POSE_ST, max_size=6), st.one_of(st.just(seq), COUNT), st.one_of(st.just(leg), st.integers(0, 5), st.integers(0, 2**31 - 1)), TIME, TIME,
    )


def obstacle_msg(robot):
    return st.builds(lambda walls, t: {"mission": NODE_MISSION, "robot": robot, "sim_time": t, "walls": walls}, st.lists(WALL, max_size=3), TIME)


def _check_out(items):
    """Everything a node returns must be publishable: a valid key and a schema-valid message."""
    for kind, robot, obj in items:
        encode(schema_for_kind(kind), obj)
        key_for(NODE_MISSION, kind, robot)


def _fresh_base():
    from fleet_basestation.node import BaseStation

    base = BaseStation(SMALL, "dpa-fmm", NODE_MISSION)
    for i in range(base.n):
        base.on_alive(i)
    _check_out(base.plan_round("initial plan"))
    _check_out(base.next())
    return base


@settings(FUZZ, max_examples=150)
@given(st.data())
def test_basestation_under_adversarial_messages(data):
    CASES["basestation/runs"] += 1
    base = _fresh_base()
    G, N = len(SMALL.goals), base.n
    last_tick = base.tick
    for _ in range(data.draw(st.integers(1, 12), label="steps")):
        action = data.draw(st.sampled_from(["pose", "pose", "path", "path", "obstacle", "next", "gone", "alive"]), label="action")
        robot = data.draw(st.one_of(st.sampled_from([f"r{i}" for i in range(N)]), ROBOT_NAMES), label="robot")
        CASES["basestation/" + action] += 1
        if action == "pose":
            msg = _checked("pose", data.draw(pose_msg(robot)), robot)
            try:
                _check_out(base.on_pose(msg))
            except ValueError:
                # (dropped and counted by the process, basestation.run: only a recovering
                # pose without its back_to point is refused here)
                assert msg["state"] == "recovering" and "back_to" not in msg, msg
                CASES["basestation/pose refused"] += 1
        elif action == "path":
            pend = sorted(base.pending_paths)
            i, leg = data.draw(st.sampled_from(pend)) if pend and data.draw(st.booleans()) else (0, 0)
            if pend and data.draw(st.booleans()):
                robot = f"r{i}"
            base.on_path(_checked("path", data.draw(path_msg(robot, max(base.seq, 0), leg)), robot))
        elif action == "obstacle":
            _check_out(base.on_obstacle(_checked("obstacle", data.draw(obstacle_msg(robot)), robot)))
        elif action == "next":
            out = base.next()
            _check_out(out)
            assert any(k == "clock" for k, _, _ in out)
        elif action == "gone":
            _check_out(base.on_gone(data.draw(st.integers(0, N - 1))))
        elif action == "alive":
            base.on_alive(data.draw(st.integers(0, N - 1)))
        base.tick_complete()
        assert base.visited <= set(range(G)), base.visited
        for v in base.visits:
            assert 0 <= v.robot < N and 0 <= v.goal < G, v
        assert base.tick >= last_tick
        last_tick = base.tick
    out = base.next()
    _check_out(out)
    assert any(k == "clock" for k, _, _ in out)
    base.connected_now()


def _fresh_agent(name="r0"):
    from fleet_basestation.node import BaseStation
    from fleet_robot_agent.node import AgentConfig, RobotAgent

    base = BaseStation(SMALL, "dpa-fmm", NODE_MISSION)
    agent = RobotAgent(AgentConfig(name, NODE_MISSION, 0))
    agent.on_scenario(_checked("scenario", base.scenario_msg(), None))
    return agent


LEG = st.fixed_dictionaries(
    {
        "kind": st.sampled_from(["visit", "relay"]),
        "goal": st.one_of(st.none(), st.integers(0, 5), st.integers(0, 2**31 - 1)),
        "target": st.one_of(IN_POINT, NEAR_POINT),
        "depart": TIME,
        "planner": st.sampled_from(["fmm", "ca-fmm"]),
        "priority": st.one_of(st.integers(0, 5), st.integers(0, 2**31 - 1)),
        "relays": st.one_of(st.none(), st.lists(st.sampled_from(["r0", "r1", "r2", "r9", "scout"]), max_size=3)),
    }
)


def plan_msg(robot):
    return st.fixed_dictionaries(
        {
            "mission": st.just(NODE_MISSION), "robot": st.just(robot), "seq": COUNT, "sim_time": TIME,
            "algorithm": st.sampled_from(["fmm", "ca-fmm", "dp-fmm", "dpa-fmm"]), "start": st.one_of(IN_POINT, NEAR_POINT),
            "legs": st.lists(LEG, max_size=3), "relay_at": st.one_of(st.none(), POINT),
        },
        optional={"walls": st.lists(WALL, max_size=3)},
    )


def clock_msg():
    return st.fixed_dictionaries(
        {"mission": st.just(NODE_MISSION), "tick": COUNT, "sim_time": TIME, "dt": st.one_of(st.just(0.5), st.floats(min_value=1e-9, max_value=1e6)), "stop": st.booleans()}
    )


@st.composite
def coverage_msg(draw, agent, robot):
    """A fleet.Coverage for ``agent``'s map (or another), of real wall counts of it
    mutated: cut or padded streams, too many or too few counts, more walls than the map
    has, junk text, wrong shapes."""
    import base64
    import zlib

    from fleet_robot_agent import coverage

    pl = agent.chain.planner
    src = (round(draw(IN_MAP), 3), round(draw(IN_MAP), 3))
    pl.coverage_field(src)
    msg = coverage.message(pl, [(src, pl.cache.counts[src])],
                           {"mission": NODE_MISSION, "robot": robot, "seq": draw(COUNT), "leg": 0, "priority": draw(st.integers(0, 5)), "sim_time": draw(TIME)})
    item = msg["fields"][0]
    name = draw(st.sampled_from(["concrete", "glass"]))
    how = draw(st.sampled_from(["as is", "map", "shape", "cut", "counts", "walls", "junk"]))
    if how == "map":
        msg["map"] = draw(st.sampled_from(["0" * 16, "f" * 16]))
    elif how == "shape":
        msg["shape"] = [draw(st.integers(1, 100)), draw(st.integers(1, 100))]
    elif how == "cut":
        raw = base64.b64decode(item[name])
        item[name] = base64.b64encode(raw[: draw(st.integers(0, len(raw)))] + draw(st.binary(max_size=4))).decode()
    elif how == "counts":
        ny, nx = msg["shape"]
        n = ny * nx + draw(st.sampled_from([-1, 1, 1000]))
        item[name] = base64.b64encode(zlib.compress(np.zeros(max(n, 0), "<u2").tobytes())).decode()
    elif how == "walls":
        ny, nx = msg["shape"]
        item[name] = base64.b64encode(zlib.compress(np.full(ny * nx, draw(st.integers(0, 0xFFFF)), "<u2").tobytes())).decode()
    elif how == "junk":
        item[name] = draw(st.text(max_size=12))
    return msg


AGENT_ERRORS: Counter = Counter()


def _agent_call(fn, msg):
    """Call a RobotAgent handler; FleetError (NoPathError, MessageError, ...) and ValueError
    are its documented refusals, anything else fails the test."""
    try:
        out = fn(msg)
    except (FleetError, ValueError) as e:
        AGENT_ERRORS[f"{type(e).__name__}: {str(e)[:90]}"] += 1
        return None
    return out


@settings(FUZZ, max_examples=150)
@given(st.data())
def test_robot_agent_under_adversarial_messages(data):
    CASES["robot_agent/runs"] += 1
    agent = _fresh_agent("r0")
    others = {f"r{i}" for i in range(1, len(SMALL.robots))}
    last_seq = agent.seq
    for _ in range(data.draw(st.integers(1, 8), label="steps")):
        action = data.draw(st.sampled_from(["plan", "clock", "clock", "peer_path", "peer_path", "obstacle", "peer_gone", "peer_coverage"]), label="action")
        CASES["robot_agent/" + action] += 1
        if action == "plan":
            msg = _checked("plan", data.draw(plan_msg("r0")), "r0")
            out = _agent_call(agent.on_plan, msg)
            if out:
                for kind, obj in out:
                    encode(schema_for_kind(kind), obj)
        elif action == "clock":
            msg = _checked("clock", data.draw(clock_msg()), None)
            out = _agent_call(agent.on_clock, msg)
            if out:
                for kind, obj in out:
                    encode(schema_for_kind(kind), obj)
        elif action == "peer_path":
            robot = data.draw(st.one_of(st.sampled_from(["r0", "r1", "r2", "r3"]), ROBOT_NAMES))
            msg = _checked("path", data.draw(path_msg(robot, max(agent.seq, 0), 0)), robot)
            _agent_call(agent.on_peer_path, msg)
        elif action == "peer_coverage":
            robot = data.draw(st.sampled_from(["r0", "r1", "r2", "x"]))
            msg = data.draw(coverage_msg(agent, robot))
            before = dict(agent.chain.planner.cache.counts)
            if _agent_call(agent.on_peer_coverage, _checked("coverage", msg, robot)) is None:
                assert agent.chain.planner.cache.counts == before  # refused: nothing taken
        elif action == "obstacle":
            robot = data.draw(st.sampled_from(["r1", "r2", "x"]))
            _agent_call(agent.on_obstacle, _checked("obstacle", data.draw(obstacle_msg(robot)), robot))
        elif action == "peer_gone":
            gone = data.draw(st.sampled_from(["r1", "r2", "r7"]))
            agent.on_peer_gone(gone)
            assert gone not in agent.peers
        # A plan is taken only when newer; peers are the scenario's other robots, not gone.
        assert agent.seq >= last_seq
        last_seq = agent.seq
        assert set(agent.peers) <= others - agent.gone, (sorted(agent.peers), sorted(agent.gone))


def test_basestation_obstacle_near_the_base_station():
    """Found by the fuzz: one reported wall passing 0.8 m from the base station (8.5, 9.5)
    makes the replan raise scikit-fmm's ValueError out of BaseStation.next()."""
    base = _fresh_base()
    ob = {"mission": NODE_MISSION, "robot": "r0", "sim_time": 0.0, "walls": [{"from": [7.0, 4.0], "to": [12.5, 17.0], "material": "concrete"}]}
    _check_out(base.on_obstacle(_checked("obstacle", ob, "r0")))
    out = base.next()
    _check_out(out)
    assert any(k == "clock" for k, _, _ in out)


def test_basestation_recovering_pose_without_back_to_is_refused_before_any_change():
    """Found by review: a schema-valid pose that says ``recovering`` without ``back_to``
    crashed the base station process (a TypeError its message loop does not catch). It is
    refused with a ValueError (dropped and counted by the process), the node unchanged."""
    import copy

    base = _fresh_base()
    pose = {"timestamp": timestamp(0.5), "frame_id": "map", "pose": {"position": {"x": 1.0, "y": 1.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "mission": NODE_MISSION, "robot": "r0", "tick": 0, "sim_time": 0.0, "state": "recovering", "trail": []}
    before = (copy.deepcopy(base.recovering), copy.deepcopy(base.expected), dict(base.recoveries), dict(base.reported))
    with pytest.raises(ValueError, match="back_to"):
        base.on_pose(_checked("pose", pose, "r0"))
    assert (base.recovering, base.expected, base.recoveries, base.reported) == before
    out = base.on_pose(_checked("pose", dict(pose, back_to=[1.0, 1.0]), "r0"))
    assert base.recovering and [e["type"] for _, _, e in out] == ["recovery"]


def test_robot_agent_peer_path_without_poses():
    """Found by the fuzz: a schema-valid peer path with no poses -> IndexError."""
    agent = _fresh_agent("r0")
    msg = {"timestamp": timestamp(0.0), "frame_id": "map", "poses": [], "mission": NODE_MISSION, "robot": "r1", "seq": 0, "leg": 0, "priority": 0, "depart": 0.0, "sim_time": 0.0}
    with pytest.raises(ValueError, match="r1: path leg 0 is empty"):
        agent.on_peer_path(_checked("path", msg, "r1"))
    assert "r1" not in agent.peers


def test_robot_agent_ca_fmm_leg_without_sources():
    """Found by the fuzz: a ca-fmm leg with an empty sources list -> TypeError (None - float).
    The fuzz's case (a target in a wall) is refused; the same leg to a free target is a
    path from the start to the target."""
    from fleet.errors import NoPathError

    agent = _fresh_agent("r0")
    leg = {"kind": "visit", "goal": None, "target": [0.0, 0.0], "depart": 0.0, "planner": "ca-fmm", "priority": 0, "relays": None}
    msg = {"mission": NODE_MISSION, "robot": "r0", "seq": 0, "sim_time": 0.0, "algorithm": "fmm", "start": [19.92282582077668, 0.0], "legs": [leg], "relay_at": None}
    with pytest.raises(NoPathError):
        agent.on_plan(_checked("plan", msg, "r0"))
    start, goal = [float(v) for v in SMALL.robots[0]], [float(v) for v in SMALL.goals[0]]
    msg = dict(msg, seq=1, start=start, legs=[dict(leg, goal=0, target=goal)])
    out = agent.on_plan(_checked("plan", msg, "r0"))
    (kind, path), = out
    assert kind == "path"
    ends = [[p["position"]["x"], p["position"]["y"]] for p in (path["poses"][0], path["poses"][-1])]
    assert ends == [start, goal]


_FAR_PRELUDE = r"""
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (3 * 2**30, 3 * 2**30))
sys.path.insert(0, "tests")
import test_fuzz as F
from fleet.messages import timestamp
P = lambda x, y: {"position": {"x": x, "y": y, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
far_path = {"timestamp": timestamp(0.0), "frame_id": "map", "poses": [P(1.0, 1.0), P(1e7, 1e7)], "mission": "fuzz",
            "robot": "r1", "seq": 0, "leg": 0, "priority": 0, "depart": 0.0, "sim_time": 0.0}
def attempt(fn):
    import time
    t = time.perf_counter()
    try:
        fn()
    except MemoryError as e:
        print("MemoryError", str(e)[:200]); sys.exit(3)
    except (F.FleetError, ValueError) as e:
        print("refused", type(e).__name__, e)
    dt = time.perf_counter() - t
    if dt > 2.0:
        print(f"one message took {dt:.1f} s"); sys.exit(4)
    print("ok")
"""

FAR_CASES = {
    # a ca-fmm coverage source 13.5 km off the 20 m map: rss_field allocates (226975, 54188) float32
    "agent-plan-far-source": """
agent = F._fresh_agent("r0")
msg = {"mission": "fuzz", "robot": "r0", "seq": 0, "sim_time": 0.0, "algorithm": "fmm", "start": [0.0, 19.92282582077668],
       "legs": [{"kind": "visit", "goal": None, "target": [0.0, 0.0], "depart": 0.0,
                 "planner": "ca-fmm", "priority": 0, "relays": None}], "relay_at": None}
attempt(lambda: agent.on_plan(F._checked("plan", msg, "r0")))
""",
    # a peer path with a 1.4e7 m segment: robot_rows resamples it every 0.5 m (~2.8e7 rows)
    "agent-peer-path-far-pose": """
agent = F._fresh_agent("r0")
attempt(lambda: agent.on_peer_path(F._checked("path", far_path, "r1")))
""",
    # a ca-fmm leg of priority 2**31 - 1 (schema-valid): the robot listed every priority
    # below it that it lacked, 2**31 of them (an xdist worker grew to 24 GB and was killed)
    "agent-plan-huge-priority": """
agent = F._fresh_agent("r0")
msg = {"mission": "fuzz", "robot": "r0", "seq": 0, "sim_time": 0.0, "algorithm": "dpa-fmm", "start": [1.0, 1.0],
       "legs": [{"kind": "visit", "goal": None, "target": [2.0, 2.0], "depart": 0.0,
                 "planner": "ca-fmm", "priority": 2**31 - 1, "relays": None}], "relay_at": None}
attempt(lambda: agent.on_plan(F._checked("plan", msg, "r0")))
""",
    "basestation-path-far-pose": """
base = F._fresh_base()
legs = sorted(l for (i, l) in base.pending_paths if i == 0)
def go():
    for l in legs:
        base.on_path(F._checked("path", dict(far_path, robot="r0", seq=base.seq, leg=l), "r0"))
attempt(go)
""",
}


@pytest.mark.parametrize("case", sorted(FAR_CASES))
def test_far_coordinates_are_bounded(case):
    """Schema-valid coordinates (within +-1e7 m) far off the map must not make a node
    allocate unbounded memory or time. Run in a subprocess under a 3 GiB address-space limit,
    so a failure cannot exhaust the machine; exit 3 means MemoryError, exit 4 that the
    one message took over 2 s."""
    import subprocess

    r = subprocess.run([sys.executable, "-c", _FAR_PRELUDE + FAR_CASES[case]], capture_output=True, text=True, timeout=120, cwd=str(Path(__file__).parent.parent))
    assert r.returncode == 0, f"exit {r.returncode}: {r.stdout[-500:]} {r.stderr[-1500:]}"

