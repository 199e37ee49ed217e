"""random_office: deterministic, valid, and needing relays under the default signal model."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from fleet.errors import ScenarioError
from fleet.generate import random_office
from fleet.grid import free_components
from fleet.scenario import build_grid, load_scenario, scenario_from_dict, scenario_to_dict
from fleet.signal import SignalParams, linked

SEEDS = range(10)
N_GOALS = 20


@pytest.fixture(scope="module")
def offices():
    """(scenario, grid) for seeds 0..9 with 20 goals."""
    out = []
    for s in SEEDS:
        scn = random_office(N_GOALS, s)
        out.append((scn, build_grid(scn.map)))
    return out


def coverage(scn, grid) -> float:
    return float(linked(grid, SignalParams(), np.array(scn.base_station), scn.goal_array).mean())


def test_same_seed_same_scenario():
    a, b = random_office(15, 7), random_office(15, 7)
    assert scenario_to_dict(a) == scenario_to_dict(b)
    assert yaml.safe_dump(scenario_to_dict(a)) == yaml.safe_dump(scenario_to_dict(b))


def test_different_seeds_differ(offices):
    dumps = [yaml.safe_dump(scenario_to_dict(scn)) for scn, _ in offices]
    assert len(set(dumps)) == len(dumps)
    walls = [tuple(scn.map.walls) for scn, _ in offices]
    assert len(set(walls)) == len(walls)


def test_no_global_randomness():
    np.random.seed(1)
    a = scenario_to_dict(random_office(10, 3))
    np.random.seed(2)
    b = scenario_to_dict(random_office(10, 3))
    assert a == b


def test_shape_of_scenario(offices):
    for scn, grid in offices:
        assert len(scn.goals) == N_GOALS
        assert scn.robots_given and len(scn.robots) == N_GOALS  # office: robots at the entrance
        assert grid.is_free(scn.robot_array).all()
        assert scn.signal == SignalParams()
        assert (scn.map.width, scn.map.height, scn.map.resolution) == (70.0, 50.0, 0.25)
        assert grid.shape == (200, 280)
        assert "goals" in scenario_to_dict(scn) and "robots" in scenario_to_dict(scn)
        bx, by = scn.base_station
        assert abs(bx - 35.0) < 6.0 and abs(by - 25.0) < 3.0
        assert grid.is_free(scn.base_station)
        for v in [bx, by, *np.ravel(scn.goals)]:
            assert abs(v * 100 - round(v * 100)) < 1e-6


def test_outer_walls_and_materials(offices):
    for scn, grid in offices:
        w = grid.walls
        assert w[0, :].all() and w[-1, :].all() and w[:, 0].all() and w[:, -1].all()
        assert {wall.material for wall in scn.map.walls} <= {"concrete", "glass"}
    with_glass = sum(any(wall.material == "glass" for wall in scn.map.walls) for scn, _ in offices)
    assert with_glass >= 8


def test_all_free_space_connected(offices):
    for scn, grid in offices:
        labels = free_components(grid)
        assert labels.max() == 1, scn.name
        assert (labels > 0).sum() > 0.5 * labels.size


def test_goals_free_clear_reachable_spaced(offices):
    for scn, grid in offices:
        labels = free_components(grid)
        base_label = labels[grid.cell_of(scn.base_station)]
        goals = scn.goal_array
        assert grid.is_free(goals).all()
        gi, gj = grid.cell_of(goals)
        assert (labels[gi, gj] == base_label).all()
        # No wall cell centre within 0.75 m of a goal.
        centres = grid.center_of(*np.nonzero(grid.walls))
        for g in goals:
            near = centres[(np.abs(centres[:, 0] - g[0]) < 1.0) & (np.abs(centres[:, 1] - g[1]) < 1.0)]
            if near.size:
                assert np.hypot(*(near - g).T).min() >= 0.75 - 1e-9, (scn.name, g)
        pts = np.vstack([[scn.base_station], goals])
        d = np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])
        np.fill_diagonal(d, np.inf)
        assert d.min() >= 2.0 - 1e-9


def test_base_station_covers_a_minority(offices):
    fr = np.array([coverage(scn, grid) for scn, grid in offices])
    assert 0.0 < fr.mean() < 0.5
    assert fr.max() <= 0.6


def test_base_station_coverage_seeds_0_to_19():
    fr = []
    for s in range(20):
        scn = random_office(N_GOALS, s)
        fr.append(coverage(scn, build_grid(scn.map)))
    fr = np.array(fr)
    # A minority, not none: office floors with L0 = 40 dB give 0.13 (0 to 0.3).
    assert 0.05 <= fr.mean() <= 0.45
    assert fr.max() <= 0.6


def test_yaml_round_trip(offices, tmp_path):
    for scn, _ in offices[:4]:
        d = scenario_to_dict(scn)
        text = yaml.safe_dump(d, sort_keys=False)
        back = yaml.safe_load(text)
        assert back == d
        assert scenario_to_dict(scenario_from_dict(back)) == d
        p = tmp_path / f"{scn.name}.yaml"
        p.write_text(text)
        assert scenario_to_dict(load_scenario(p)) == d


def test_options():
    scn = random_office(5, 2, width=40.0, height=30.0, resolution=0.2, name="small_floor")
    assert scn.name == "small_floor"
    assert (scn.map.width, scn.map.height, scn.map.resolution) == (40.0, 30.0, 0.2)
    grid = build_grid(scn.map)
    assert free_components(grid).max() == 1
    assert grid.is_free(scn.goal_array).all()


@pytest.mark.parametrize("n", [0, -3])
def test_no_goals_rejected(n):
    with pytest.raises(ScenarioError, match="n_goals"):
        random_office(n, 0)


def test_too_many_goals_rejected():
    with pytest.raises(ScenarioError) as ei:
        random_office(150, 0, width=20.0, height=20.0)
    msg = str(ei.value)
    assert "150" in msg and "tries" in msg


def test_tree_layout_is_the_old_family():
    scn = random_office(10, 4, layout="tree")
    assert scn.name == "tree-s4-g10"
    assert not scn.robots_given
    assert scn.robots == tuple(scn.base_station for _ in scn.goals)


def test_unknown_layout_rejected():
    with pytest.raises(ScenarioError, match="layout"):
        random_office(5, 0, layout="castle")


def test_office_fmm_distances_as_calibrated():
    """The office family is calibrated to the paper's FMM distances (mean path per
    robot about 35 m, d_max about 60 m on 70 x 50 m): each robot's shortest path to
    goal in the FMM plan, over a few seeds, stays in a band around them."""
    from fleet.mission import run_mission

    m = [run_mission(random_office(15, 1000 + s), "fmm").metrics for s in range(3)]
    mean_path = np.mean([x.d_tot / x.R for x in m])
    d_max = np.mean([x.d_max for x in m])
    assert 25.0 <= mean_path <= 42.0, mean_path
    assert 45.0 <= d_max <= 75.0, d_max
