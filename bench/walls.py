"""Wall crossings and resolution: figures of issue 10 (printed; ratios against
baselines measured in the same run).

- agreement: link decisions (linked(), default signal) of random free point pairs
  counted on the raster of the old model (walls burnt within one cell of the centre
  line, runs along half-cell samples) and on today's model, each against the exact
  geometry of 0.2 m bodies, at 0.5 / 0.25 / 0.1 m; wall counts at 0.25 m. On
  generated offices (fleet.generate.random_office) and on a warehouse of hollow racks
  built here.
- speed: crossings of 1 M random segments against about 100 walls, against the old
  raster count (kept below as the baseline) on the same segments.
- field: one RSS field, one transmitter, 700 x 500 cells at 0.1 m with 60 walls, as a
  multiple of one scikit-fmm travel_time on that grid.

Usage: python bench/walls.py [--pairs 20000] [--segments 1000000] [--only agreement speed field]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from plan import bench_field  # bench/ is on the path when run as a script

from fleet.generate import random_office
from fleet.grid import Grid, Material
from fleet.scenario import MapSpec, Wall, build_grid, scenario_from_dict, scenario_to_dict
from fleet.signal import SignalParams, linked, wall_crossings
from fleet.walls import segment_crossings

P = SignalParams()


# ------------------------------------------------------------------ the old model (baseline)


def old_raster(mp: MapSpec, resolution: float) -> np.ndarray:
    """Material raster of the old model: cells within one cell size of a centre line."""
    ny, nx = int(round(mp.height / resolution)), int(round(mp.width / resolution))
    mat = np.zeros((ny, nx), np.uint8)
    r = resolution
    for w in mp.walls:
        p, q = np.asarray(w.start, float), np.asarray(w.end, float)
        lo, hi = np.minimum(p, q) - r, np.maximum(p, q) + r
        j0, j1 = max(int(np.floor(lo[0] / r)), 0), min(int(np.ceil(hi[0] / r)), nx)
        i0, i1 = max(int(np.floor(lo[1] / r)), 0), min(int(np.ceil(hi[1] / r)), ny)
        if j0 >= j1 or i0 >= i1:
            continue
        jj, ii = np.meshgrid(np.arange(j0, j1), np.arange(i0, i1))
        cx, cy = (jj + 0.5) * r, (ii + 0.5) * r
        d = q - p
        L2 = float(d @ d)
        t = np.zeros_like(cx) if L2 == 0 else np.clip(((cx - p[0]) * d[0] + (cy - p[1]) * d[1]) / L2, 0, 1)
        hit = (cx - p[0] - t * d[0]) ** 2 + (cy - p[1] - t * d[1]) ** 2 <= r * r * (1 + 1e-9)
        sub = mat[i0:i1, j0:j1]
        if w.material == "concrete":
            sub[hit] = Material.CONCRETE
        else:
            sub[hit & (sub == 0)] = Material.GLASS
    return mat


def old_crossings(material: np.ndarray, r: float, p, q, chunk=2_000_000):
    """The old wall_crossings: runs of wall cells along half-cell samples."""
    swap = (p[:, 0] > q[:, 0]) | ((p[:, 0] == q[:, 0]) & (p[:, 1] > q[:, 1]))
    a, b = np.where(swap[:, None], q, p), np.where(swap[:, None], p, q)
    ny, nx = material.shape
    pad = np.pad(material, 1).ravel()
    ax, ay = a[:, 0] / r + 1.0, a[:, 1] / r + 1.0
    dx, dy = b[:, 0] / r + 1.0 - ax, b[:, 1] / r + 1.0 - ay
    nsamp = np.maximum(np.ceil(np.hypot(dx, dy) * 2.0).astype(np.int64), 1) + 1
    order = np.argsort(nsamp, kind="stable")
    m = len(p)
    nc, ng = np.zeros(m, np.int64), np.zeros(m, np.int64)
    k = 0
    while k < m:
        guess = min(k + max(chunk // int(nsamp[order[k]]), 1), m)
        cnt = max(chunk // int(nsamp[order[guess - 1]]), 1)
        idx = order[k : k + cnt]
        s = int(nsamp[idx].max())
        ns = nsamp[idx][:, None].astype(np.float32)
        t = np.minimum(np.arange(s, dtype=np.float32)[None, :] / np.maximum(ns - 1.0, 1.0), 1.0)
        fj = np.clip(ax[idx, None].astype(np.float32) + dx[idx, None].astype(np.float32) * t, 0, nx + 1)
        fi = np.clip(ay[idx, None].astype(np.float32) + dy[idx, None].astype(np.float32) * t, 0, ny + 1)
        codes = pad[fi.astype(np.int32) * (nx + 2) + fj.astype(np.int32)]
        for out, mat in ((nc, Material.CONCRETE), (ng, Material.GLASS)):
            hit = codes == mat
            out[idx] = hit[:, 0] + (hit[:, 1:] & ~hit[:, :-1]).sum(axis=1)
        k += cnt
    return nc, ng


def old_linked(material, r, p, q):
    nc, ng = old_crossings(material, r, p, q)
    d = np.maximum(np.hypot(*(q - p).T), 1.0)
    n = np.where(nc + ng > 0, P.n_nlos, P.n_los)
    rss = P.tx_power_dbm - (P.l0_db + 10 * n * np.log10(d) + nc * P.wall_db + ng * P.glass_db)
    return rss >= P.gamma_dbm


# ------------------------------------------------------------------ maps


def warehouse(width=60.0, height=40.0, rack=(6.0, 1.2), aisle=2.4, res=0.25):
    """A rack-filled warehouse: outer walls, rows of hollow racks (four 0.2 m walls
    each) separated by aisles, an office block of glass at one end."""
    walls = []
    x0, y0, x1, y1 = res, res, width - res, height - res
    for p, q in (((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))):
        walls.append(Wall(p, q))
    rw, rh = rack
    y = 3.0
    while y + rh < height - 3.0:
        x = 10.0
        while x + rw < width - 3.0:
            c = [(x, y), (x + rw, y), (x + rw, y + rh), (x, y + rh)]
            for k in range(4):
                walls.append(Wall(c[k], c[(k + 1) % 4]))
            x += rw + aisle
        y += rh + aisle
    walls += [Wall((7.0, y0), (7.0, 15.0), "glass"), Wall((7.0, 15.0), (x0, 15.0), "glass")]
    d = {"version": 1, "name": "warehouse", "map": {"width": width, "height": height, "resolution": res,
         "walls": [{"from": list(w.start), "to": list(w.end), "material": w.material} for w in walls]},
         "base_station": [5.0, 25.0], "goals": [[5.0, 30.0]]}
    return scenario_from_dict(d)


def at_resolution(scn, res):
    d = scenario_to_dict(scn)
    d["map"]["resolution"] = res
    return scenario_from_dict(d, check=False)


def free_pairs(grid_exact: Grid, n, rng):
    """Random point pairs outside every wall body (and inside the outer walls)."""
    ws = grid_exact.vector
    pts = []
    while sum(len(x) for x in pts) < 2 * n:
        c = rng.uniform([1.0, 1.0], [grid_exact.width - 1.0, grid_exact.height - 1.0], (4 * n, 2))
        nc, ng = segment_crossings(ws, c, c)
        pts.append(c[(nc + ng) == 0])
    pts = np.concatenate(pts)[: 2 * n]
    return pts[:n], pts[n:]


def bench_agreement(n_pairs: int):
    print("== agreement with the exact geometry (0.2 m bodies), random free point pairs")
    print(f"{'map':<22}{'model':<8}{'link decisions that differ at 0.5 / 0.25 / 0.1 m':>52}{'counts differ @0.25':>22}")
    rng = np.random.default_rng(0)
    maps = [(f"office s{s}", random_office(20, s)) for s in (1, 2, 3)] + [("warehouse (racks)", warehouse())]
    for name, scn in maps:
        exact_grid = build_grid(at_resolution(scn, 0.25).map)
        p, q = free_pairs(exact_grid, n_pairs, rng)
        ex_link = linked(exact_grid, P, p, q)
        ex_nc, ex_ng = wall_crossings(exact_grid, p, q)
        rows = {"old": [], "ours": []}
        counts = {}
        for res in (0.5, 0.25, 0.1):
            mp = at_resolution(scn, res).map
            om = old_raster(mp, res)
            rows["old"].append(np.mean(old_linked(om, res, p, q) != ex_link))
            g = build_grid(mp)
            rows["ours"].append(np.mean(linked(g, P, p, q) != ex_link))
            if res == 0.25:
                onc, ong = old_crossings(om, res, p, q)
                counts["old"] = np.mean((onc != ex_nc) | (ong != ex_ng))
                nc, ng = wall_crossings(g, p, q)
                counts["ours"] = np.mean((nc != ex_nc) | (ng != ex_ng))
        for model in ("old", "ours"):
            figs = " / ".join(f"{100 * v:.2f} %" for v in rows[model])
            print(f"{name:<22}{model:<8}{figs:>52}{100 * counts[model]:>20.2f} %")


def bench_speed(n_segments: int, repeat: int = 3):
    scn = random_office(20, 11)
    g = build_grid(scn.map)
    n_walls = len(g.vector)
    rng = np.random.default_rng(1)
    p = rng.uniform([0, 0], [g.width, g.height], (n_segments, 2))
    q = rng.uniform([0, 0], [g.width, g.height], (n_segments, 2))
    print(f"== speed: {n_segments} random segments, office of {n_walls} walls at 0.25 m")
    t_old, t_new = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        old_crossings(g.material, g.resolution, p, q)
        t_old.append(time.perf_counter() - t)
        t = time.perf_counter()
        wall_crossings(g, p, q)
        t_new.append(time.perf_counter() - t)
    a, b = min(t_old), min(t_new)
    print(f"old raster count {a:.2f} s, exact {b:.2f} s = {b / a:.2f} x the raster count "
          f"(target: 1.5 s where the raster takes 2.6 s, i.e. <= 0.58 x)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=20_000)
    ap.add_argument("--segments", type=int, default=1_000_000)
    ap.add_argument("--only", nargs="+", default=["agreement", "speed", "field"])
    a = ap.parse_args()
    if "field" in a.only:
        bench_field()
    if "speed" in a.only:
        bench_speed(a.segments)
    if "agreement" in a.only:
        bench_agreement(a.pairs)


if __name__ == "__main__":
    main()
