"""A fleet.Scenario message carries the whole map, image maps included."""

import numpy as np
from PIL import Image

from fleet.generate import random_office
from fleet.messages import decode, encode, key_for
from fleet.scenario import build_grid, load_scenario, scenario_from_message, scenario_message_fields


def _msg(scn):
    obj = {"mission": "m", "sim_time": 0.0, **scenario_message_fields(scn), "signal": scn.signal.to_dict(), "algorithm": "dp-fmm", "seed": 0}
    return decode(key_for("m", "scenario"), encode("fleet.Scenario", obj))


def test_wall_map_round_trip():
    scn = random_office(6, 3)
    back = scenario_from_message(_msg(scn))
    assert np.array_equal(build_grid(back.map).material, build_grid(scn.map).material)
    assert back.goals == scn.goals and back.robots == scn.robots


def test_image_map_travels_in_the_message(tmp_path):
    occ = np.full((37, 53), 254, np.uint8)
    occ[[0, -1], :] = 0
    occ[:, [0, -1]] = 0
    occ[5:30, 20] = 0
    Image.fromarray(occ).save(tmp_path / "floor.png")
    (tmp_path / "floor.yaml").write_text("image: floor.png\nresolution: 0.25\norigin: [1.0, 2.0, 0.0]\n")
    (tmp_path / "s.yaml").write_text("version: 1\nname: img\nmap: {image: floor.yaml}\nbase_station: [3, 4]\ngoals: [[10, 8]]\n")
    scn = load_scenario(tmp_path / "s.yaml")
    msg = _msg(scn)
    for f in ("floor.png", "floor.yaml", "s.yaml"):
        (tmp_path / f).unlink()  # the message alone must be enough
    back = scenario_from_message(msg)
    g0, g1 = build_grid(scn.map), build_grid(back.map)
    assert g1.origin == g0.origin == (1.0, 2.0)
    assert np.array_equal(g1.material, g0.material)
    assert g1.material.sum() > 0
