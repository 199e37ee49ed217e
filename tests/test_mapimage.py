"""load_ros_map: ROS map_server YAML + PGM/PNG images, and maps used by scenarios."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from PIL import Image

from fleet.errors import ScenarioError
from fleet.mapimage import ROBOT_WIDTH, downsample, load_ros_map
from fleet.scenario import build_grid, load_scenario

WHITE, BLACK = 254, 0


def write_map(tmp_path, pixels, image="floor.pgm", yaml_name="floor.yaml", pil_mode="L", **keys):
    """Write ``pixels`` (image order: row 0 = top) and a map YAML; return the YAML path."""
    Image.fromarray(np.asarray(pixels, dtype=np.uint8), mode=pil_mode).save(tmp_path / image)
    d = {"image": image, "resolution": 0.5, "origin": [0.0, 0.0, 0.0], "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
    d.update(keys)
    d = {k: v for k, v in d.items() if v is not None}
    path = tmp_path / yaml_name
    path.write_text(yaml.safe_dump(d))
    return path


def top_block_image(ny=8, nx=10):
    px = np.full((ny, nx), WHITE, dtype=np.uint8)
    px[0:2, 0:3] = BLACK  # top-left corner of the picture
    return px


def test_orientation_top_of_image_is_high_y(tmp_path):
    occ, res, origin = load_ros_map(write_map(tmp_path, top_block_image()))
    assert occ.shape == (8, 10) and occ.dtype == bool
    assert res == 0.5 and isinstance(res, float)
    assert origin == (0.0, 0.0)
    expected = np.zeros((8, 10), dtype=bool)
    expected[6:8, 0:3] = True  # rows 6, 7 are the highest y
    np.testing.assert_array_equal(occ, expected)


def test_png_rgb_and_rgba_read_as_grey(tmp_path):
    grey = top_block_image()
    rgb = np.repeat(grey[:, :, None], 3, axis=2)
    rgba = np.concatenate([rgb, np.full(grey.shape + (1,), 255, np.uint8)], axis=2)
    occ_rgb, _, _ = load_ros_map(write_map(tmp_path, rgb, image="rgb.png", yaml_name="rgb.yaml", pil_mode="RGB"))
    occ_rgba, _, _ = load_ros_map(write_map(tmp_path, rgba, image="rgba.png", yaml_name="rgba.yaml", pil_mode="RGBA"))
    occ_l, _, _ = load_ros_map(write_map(tmp_path, grey, image="l.png", yaml_name="l.yaml"))
    expected = np.zeros((8, 10), dtype=bool)
    expected[6:8, 0:3] = True
    for occ in (occ_rgb, occ_rgba, occ_l):
        np.testing.assert_array_equal(occ, expected)


def test_thresholds_and_unknown_is_occupied(tmp_path):
    # p = (255 - v) / 255: v=0 -> 1.0, v=100 -> 0.608, v=128 -> 0.498, v=230 -> 0.098, v=254 -> 0.004
    px = np.array([[0, 100, 128, 230, 254]], dtype=np.uint8)
    occ, _, _ = load_ros_map(write_map(tmp_path, px))
    # default-ish thresholds 0.65 / 0.196: 0.608 and 0.498 are unknown -> occupied
    np.testing.assert_array_equal(occ[0], [True, True, True, False, False])
    occ, _, _ = load_ros_map(write_map(tmp_path, px, yaml_name="t2.yaml", occupied_thresh=0.6, free_thresh=0.55))
    np.testing.assert_array_equal(occ[0], [True, True, False, False, False])
    occ, _, _ = load_ros_map(write_map(tmp_path, px, yaml_name="t3.yaml", occupied_thresh=0.99, free_thresh=0.05))
    np.testing.assert_array_equal(occ[0], [True, True, True, True, False])


def test_negate_swaps_black_and_white(tmp_path):
    px = np.array([[0, 254, 255, 128]], dtype=np.uint8)
    occ, _, _ = load_ros_map(write_map(tmp_path, px, negate=1))
    # p = v / 255: 0 -> free, 254/255 -> occupied, 128 -> unknown -> occupied
    np.testing.assert_array_equal(occ[0], [False, True, True, True])
    occ, _, _ = load_ros_map(write_map(tmp_path, px, yaml_name="plain.yaml", negate=0))
    np.testing.assert_array_equal(occ[0], [True, False, False, True])


def test_origin_and_resolution(tmp_path):
    occ, res, origin = load_ros_map(write_map(tmp_path, top_block_image(), resolution=0.05, origin=[-3.5, 2, 0]))
    assert res == 0.05
    assert origin == (-3.5, 2.0) and all(isinstance(v, float) for v in origin)


def test_optional_keys_default(tmp_path):
    path = write_map(tmp_path, top_block_image(), origin=None, negate=None, occupied_thresh=None, free_thresh=None)
    occ, res, origin = load_ros_map(path)
    assert origin == (0.0, 0.0)
    assert occ[7, 0] and not occ[0, 0]


def test_raw_mode_reads_percent(tmp_path):
    px = np.array([[0, 10, 50, 100, 255]], dtype=np.uint8)
    occ, _, _ = load_ros_map(write_map(tmp_path, px))
    # trinary (default): 0, 10, 50, 100 are dark -> occupied; 255 free
    np.testing.assert_array_equal(occ[0], [True, True, True, True, False])
    occ, _, _ = load_ros_map(write_map(tmp_path, px, yaml_name="raw.yaml", mode="raw"))
    # raw: the value is the occupancy in percent (free below 19.6); 255 is unknown
    np.testing.assert_array_equal(occ[0], [False, False, True, True, True])


def test_unknown_mode_rejected(tmp_path):
    p = write_map(tmp_path, top_block_image(), yaml_name="m.yaml", mode="fancy")
    assert_error(p, "m.yaml", "fancy")


# ------------------------------------------------------------------------ errors


def assert_error(path, *needles):
    with pytest.raises(ScenarioError) as ei:
        load_ros_map(path)
    msg = str(ei.value)
    assert "\n" not in msg
    for n in needles:
        assert n in msg, (n, msg)
    return msg


def test_missing_yaml(tmp_path):
    assert_error(tmp_path / "nope.yaml", "nope.yaml")


def test_yaml_not_a_mapping(tmp_path):
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n- 2\n")
    assert_error(p, "list.yaml", "mapping")


def test_yaml_syntax_error(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("image: [unclosed\n")
    assert_error(p, "bad.yaml")


@pytest.mark.parametrize("key", ["image", "resolution"])
def test_missing_key(tmp_path, key):
    write_map(tmp_path, top_block_image())
    d = yaml.safe_load((tmp_path / "floor.yaml").read_text())
    del d[key]
    p = tmp_path / "nokey.yaml"
    p.write_text(yaml.safe_dump(d))
    assert_error(p, "nokey.yaml", f"'{key}'")


@pytest.mark.parametrize("res", ["0", "-0.5", ".nan", "'fine'", ".inf"])
def test_bad_resolution(tmp_path, res):
    write_map(tmp_path, top_block_image())
    p = tmp_path / "res.yaml"
    p.write_text(f"image: floor.pgm\nresolution: {res}\norigin: [0, 0, 0]\n")
    assert_error(p, "res.yaml", "resolution")


def test_image_missing(tmp_path):
    p = tmp_path / "floor.yaml"
    p.write_text("image: missing_floor.pgm\nresolution: 0.05\n")
    assert_error(p, "floor.yaml", "missing_floor.pgm")


def test_image_unreadable(tmp_path):
    (tmp_path / "junk.pgm").write_bytes(b"this is not an image at all\x00\x01")
    p = tmp_path / "junk.yaml"
    p.write_text("image: junk.pgm\nresolution: 0.05\n")
    assert_error(p, "junk.yaml", "junk.pgm")


def test_rotated_map_rejected(tmp_path):
    p = write_map(tmp_path, top_block_image(), yaml_name="rot.yaml", origin=[0.0, 0.0, 0.3])
    assert_error(p, "rot.yaml", "rotated maps are not supported")


def test_bad_thresholds(tmp_path):
    p = write_map(tmp_path, top_block_image(), yaml_name="thr.yaml", occupied_thresh=0.2, free_thresh=0.6)
    assert_error(p, "thr.yaml", "free_thresh")


def test_errors_are_value_errors_too(tmp_path):
    with pytest.raises(ValueError):
        load_ros_map(tmp_path / "nope.yaml")


# --------------------------------------------------------------- through scenarios


def floor_with_wall(tmp_path):
    """20 x 10 cells at 0.5 m (10 x 5 m), origin (-2, 1): a wall column at x in [3, 3.5)
    with a gap in its top two rows, drawn black in the image."""
    px = np.full((10, 20), WHITE, dtype=np.uint8)
    px[2:, 10] = BLACK  # image rows 2..9 = the lower 8 rows of the map
    return write_map(tmp_path, px, resolution=0.5, origin=[-2.0, 1.0, 0.0])


def write_scenario(tmp_path, goals, name="scn.yaml"):
    d = {"version": 1, "name": "img", "map": {"image": "floor.yaml"}, "base_station": [-1.0, 2.0], "goals": goals}
    p = tmp_path / name
    p.write_text(yaml.safe_dump(d))
    return p


def test_scenario_with_image_map_end_to_end(tmp_path):
    floor_with_wall(tmp_path)
    scn = load_scenario(write_scenario(tmp_path, [[6.5, 2.0], [0.0, 5.5]]))
    assert scn.map.image == "floor.yaml"
    assert scn.map.resolution == 0.5
    assert scn.map.origin == (-2.0, 1.0)
    assert (scn.map.width, scn.map.height) == (10.0, 5.0)
    grid = build_grid(scn.map)
    assert grid.shape == (10, 20)
    # The wall is at column 10 (x in [3, 3.5)) on the lower rows, open at the top.
    assert not grid.is_free((3.2, 2.0))
    assert not grid.is_free((3.2, 4.9))
    assert grid.is_free((3.2, 5.6))
    assert grid.is_free(scn.goals[0]) and grid.is_free(scn.base_station)


def test_scenario_goal_in_occupied_cell(tmp_path):
    floor_with_wall(tmp_path)
    with pytest.raises(ScenarioError) as ei:
        load_scenario(write_scenario(tmp_path, [[3.2, 2.0]], name="bad_goal.yaml"))
    assert "goal 0" in str(ei.value)
    assert "bad_goal.yaml" in str(ei.value)


def test_scenario_with_missing_map_image(tmp_path):
    with pytest.raises(ScenarioError) as ei:
        load_scenario(write_scenario(tmp_path, [[1.0, 2.0]]))
    assert "floor.yaml" in str(ei.value)


# ------------------------------------------------------------------ planning resolution


def _corridor_map(width_m, fine=0.05, x0=0.65):
    """6 x 3 m at ``fine`` m: solid except a vertical corridor of ``width_m`` from x0,
    and free bands at the top and bottom that it joins (occupancy, row 0 = low y)."""
    ny, nx = int(round(3.0 / fine)), int(round(6.0 / fine))
    occ = np.ones((ny, nx), bool)
    occ[: int(0.8 / fine)] = False
    occ[-int(0.8 / fine) :] = False
    j0, j1 = int(round(x0 / fine)), int(round((x0 + width_m) / fine))
    occ[:, j0:j1] = False
    return occ


def _joined(occ):
    from scipy import ndimage

    lab, _ = ndimage.label(~occ)
    return lab[0, 0] != 0 and lab[0, 0] == lab[-1, 0]


@pytest.mark.parametrize("coarse", [0.1, 0.3])
def test_downsample_keeps_a_robot_wide_corridor_open(coarse):
    # 0.5 m (= ROBOT_WIDTH) between x = 0.65 and 1.15: at 0.3 m no coarse column lies
    # wholly inside it, so "any fine cell occupied" alone would close it.
    fine = _corridor_map(ROBOT_WIDTH)
    assert _joined(fine)
    occ = downsample(fine, 0.05, coarse)
    assert occ.shape == (int(np.ceil(3.0 / coarse - 1e-9)), int(np.ceil(6.0 / coarse - 1e-9)))
    assert _joined(occ)
    if coarse == 0.3:
        plain = downsample(fine, 0.05, coarse, robot_width=100.0)  # no passage counts as robot-wide
        assert not _joined(plain)


def test_downsample_is_conservative_elsewhere():
    # A 0.2 m gap (narrower than a robot) closes at 0.3 m, and every coarse cell over an
    # occupied fine cell is occupied unless it holds a robot-wide passage's core.
    fine = _corridor_map(0.2)
    occ = downsample(fine, 0.05, 0.3)
    assert not _joined(occ)
    # walls never vanish: a solid block stays occupied
    assert occ[int(1.5 / 0.3), int(4.0 / 0.3)]


def test_scenario_planning_resolution(tmp_path):
    fine = _corridor_map(ROBOT_WIDTH, fine=0.05)
    px = np.where(fine[::-1], BLACK, WHITE).astype(np.uint8)
    write_map(tmp_path, px, resolution=0.05)
    d = {"version": 1, "name": "img", "map": {"image": "floor.yaml", "resolution": 0.3}, "base_station": [3.0, 0.3], "goals": [[3.0, 2.7]]}
    p = tmp_path / "scn.yaml"
    p.write_text(yaml.safe_dump(d))
    scn = load_scenario(p)
    assert scn.map.resolution == 0.3 and scn.map.image_resolution == 0.05
    g = build_grid(scn.map)
    assert g.shape == (10, 20) and g.vector is None
    from fleet.scenario import scenario_to_dict

    assert scenario_to_dict(scn)["map"] == {"image": "floor.yaml", "resolution": 0.3}
    d["map"]["resolution"] = 0.01
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ScenarioError, match="map.resolution"):
        load_scenario(p)
