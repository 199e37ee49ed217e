"""Planning a fine image map at a coarser planning resolution (issue 10, item 4).

Nav2's warehouse.yaml (0.03 m, 1006 x 1674 cells) is not shipped with the project, so
this writes a comparable one: a 50.2 x 30.2 m warehouse at 0.03 m (1006 x 1674 cells)
with rows of solid racks, 2.4 m aisles, an office corner with 0.1 m walls and 0.9 m
doors, as a ROS map_server PGM + YAML. The same scenario is planned with all four
planners (plan + offline simulation, as `fleet plan --algorithm all`) on the image's
own grid and with `map: {image: ..., resolution: 0.1}`.

Usage: python bench/imagemap.py [--goals 12] [--out DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from PIL import Image

from fleet.grid import free_components
from fleet.mission import field_cache, run_mission
from fleet.scenario import build_grid, load_scenario

FINE = 0.03
NY, NX = 1006, 1674


def warehouse_image() -> np.ndarray:
    """Occupancy (NY, NX) bool, row 0 = lowest y."""
    occ = np.zeros((NY, NX), bool)

    def box(x0, y0, x1, y1):
        occ[int(y0 / FINE) : int(np.ceil(y1 / FINE)), int(x0 / FINE) : int(np.ceil(x1 / FINE))] = True

    W, H = NX * FINE, NY * FINE
    t = 0.15
    box(0, 0, W, t), box(0, H - t, W, H), box(0, 0, t, H), box(W - t, 0, W, H)
    # Rack rows: 1.0 m deep, 7.5 m long, 2.4 m aisles, a 3 m cross aisle every two racks.
    y = 2.5
    while y + 1.0 < H - 2.5:
        x = 12.0
        k = 0
        while x + 7.5 < W - 1.5:
            box(x, y, x + 7.5, y + 1.0)
            x += 7.5 + (3.0 if k % 2 else 0.6)
            k += 1
        y += 1.0 + 2.4
    # Office corner: 0.1 m walls, rooms 4 m wide, 0.9 m doors onto a corridor at y = 12.
    box(0, 12.0, 10.0, 12.1)
    for x in (4.0, 8.0):
        box(x, 0, x + 0.1, 12.0)
    for x0 in (0.15, 4.1, 8.1):
        occ[int(12.0 / FINE) : int(12.1 / FINE) + 1, int((x0 + 1.0) / FINE) : int((x0 + 1.9) / FINE)] = False
    box(10.0, 0, 10.1, 12.1)
    occ[0 : int(12.1 / FINE), int(10.0 / FINE) : int(10.1 / FINE) + 1][int(5.0 / FINE) : int(5.9 / FINE)] = False
    return occ


def write(out: Path, n_goals: int, seed: int = 0) -> tuple[Path, Path]:
    occ = warehouse_image()
    Image.fromarray(np.where(occ[::-1], 0, 254).astype(np.uint8), mode="L").save(out / "warehouse.pgm")
    (out / "warehouse.yaml").write_text(yaml.safe_dump({"image": "warehouse.pgm", "resolution": FINE, "origin": [0.0, 0.0, 0.0], "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}))
    # Goals: aisle points at least 0.6 m from anything, reachable at both resolutions.
    from scipy import ndimage

    clear = ndimage.distance_transform_edt(~occ) * FINE
    rng = np.random.default_rng(seed)
    ii, jj = np.nonzero(clear > 0.6)
    goals = []
    while len(goals) < n_goals:
        k = int(rng.integers(len(ii)))
        g = [round(float(jj[k] + 0.5) * FINE, 2), round(float(ii[k] + 0.5) * FINE, 2)]
        if all(np.hypot(g[0] - a, g[1] - b) > 4.0 for a, b in goals):
            goals.append(g)
    paths = []
    for name, res in (("native", None), ("coarse", 0.1)):
        m = {"image": "warehouse.yaml"} if res is None else {"image": "warehouse.yaml", "resolution": res}
        d = {"version": 1, "name": f"warehouse-{name}", "map": m, "base_station": [11.0, 14.0], "goals": goals}
        p = out / f"warehouse-{name}.yaml"
        p.write_text(yaml.safe_dump(d))
        paths.append(p)
    return paths[0], paths[1]


def run(path: Path):
    scn = load_scenario(path)
    grid = build_grid(scn.map)
    lab = free_components(grid)
    base = lab[grid.cell_of(np.asarray(scn.base_station))]
    reach = [int(lab[grid.cell_of(np.asarray(g))] == base) for g in scn.goals]
    t = time.perf_counter()
    cache = field_cache(scn)
    served = {}
    for alg in ("fmm", "ca-fmm", "dp-fmm", "dpa-fmm"):
        res = run_mission(scn, alg, cache)
        served[alg] = len(scn.goals) - len(res.unserved)
    return time.perf_counter() - t, grid.shape, reach, served


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--goals", type=int, default=12)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix="fleet-warehouse-"))
    out.mkdir(parents=True, exist_ok=True)
    native, coarse = write(out, a.goals)
    print(f"== image map {NX} x {NY} cells at {FINE} m, {a.goals} goals, all four planners ({out})")
    figs = {}
    for name, p in (("0.03 m (image)", native), ("0.1 m (planning)", coarse)):
        s, shape, reach, served = run(p)
        figs[name] = s
        print(f"{name:<18} grid {shape[1]} x {shape[0]}: {s:7.1f} s, goals reachable {sum(reach)}/{len(reach)} {reach}, served {served}")
    a_, b_ = figs.values()
    print(f"0.1 m takes {b_ / a_:.3f} x the time at 0.03 m (target <= 0.2)")


if __name__ == "__main__":
    main()
