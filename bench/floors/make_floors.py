"""Writes the two hand-drawn floors of issue 21 (bench/floors/*.yaml): run from the repository root."""
import yaml


def dump(d, path):
    open(path, "w").write(yaml.safe_dump(d, sort_keys=False, default_flow_style=None, width=120))

# Rack warehouse: 100 x 40 m, 21 rack rows running north-south (metal shelving, as concrete: 10 dB)
# every 4.2 m from x = 8, cut by a cross aisle at y = 18..22; base station at the west end, 25 robots
# beside it, 25 goals in the aisles between the racks.
walls = []
for k in range(21):
    x = round(8.0 + 4.2 * k, 2)
    walls.append([[x, 3.0], [x, 18.0]])
    walls.append([[x, 22.0], [x, 37.0]])
goals = []
for k in range(20):
    x = round(10.1 + 4.2 * k, 2)
    for y in (6.0, 12.0, 28.0, 34.0):
        if (k * 4 + int(y)) % 3 == 0 and len(goals) < 25:
            goals.append([x, y])
robots = [[2.0 + 1.0 * (i % 3), 16.0 + 1.0 * (i // 3)] for i in range(25)]
dump({"version": 1, "name": "warehouse-racks", "map": {"width": 100.0, "height": 40.0, "resolution": 0.25, "walls": walls},
      "base_station": [1.5, 20.0], "goals": goals, "robots": robots}, "bench/floors/warehouse.yaml")

# L-shaped long corridor: 3 m wide, 85 m east then 45 m north; rooms off it are not modelled.
W = 3.0
walls = [[[0.0, W], [85.0 - W, W]], [[85.0 - W, W], [85.0 - W, 50.0]]]  # inner side of the L
goals = [[x, 1.5] for x in (12.0, 22.0, 32.0, 42.0, 52.0, 62.0, 72.0, 80.0)] + [[83.5, y] for y in (10.0, 18.0, 26.0, 34.0, 42.0, 48.5)]
robots = [[1.0 + 0.9 * i, 0.7 if i % 2 else 2.3] for i in range(len(goals))]
dump({"version": 1, "name": "corridor-l", "map": {"width": 85.0, "height": 50.0, "resolution": 0.25, "walls": walls},
      "base_station": [0.8, 1.5], "goals": goals, "robots": robots}, "bench/floors/corridor-l.yaml")
