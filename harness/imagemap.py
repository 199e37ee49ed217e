"""A generated office as an image map (shared by tests/test_coverage.py and bench/fields.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from PIL import Image

from fleet.generate import random_office
from fleet.grid import Material
from fleet.scenario import Scenario, build_grid, load_scenario, scenario_to_dict


def image_office(root: Path, n: int, seed: int) -> Scenario:
    """``random_office(n, seed)`` drawn as a ROS map image in ``root`` (its wall cells
    black, at the office's grid resolution and origin) and loaded as a scenario of that
    image map: the same goals and base station, no vector walls (so no wall counts to
    share, and coverage fields are rastered)."""
    root = Path(root)
    scn = random_office(n, seed)
    g = build_grid(scn.map)
    px = np.where(g.material[::-1] == Material.FREE, 254, 0).astype(np.uint8)  # (image row 0 is the top)
    Image.fromarray(px, mode="L").save(root / "floor.pgm")
    meta = {"image": "floor.pgm", "resolution": float(g.resolution), "origin": [float(g.origin[0]), float(g.origin[1]), 0.0],
            "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
    (root / "floor.yaml").write_text(yaml.safe_dump(meta))
    d = scenario_to_dict(scn)
    d["map"] = {"image": "floor.yaml"}
    (root / "scenario.yaml").write_text(yaml.safe_dump(d))
    return load_scenario(root / "scenario.yaml")
