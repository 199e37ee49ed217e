"""Mission metrics on hand-built trajectories (docs/metrics.md)."""

from __future__ import annotations

import numpy as np
import pytest

from fleet.grid import Grid, Material
from fleet.metrics import DT, connectivity, mission_metrics
from fleet.signal import SignalParams, los_range
from fleet.simulate import Visit

# 0 dBm - 40 dB - (-57 dBm) = 17 dB = 10 n_los log10(10 m): links hold up to 10 m in LoS
PARAMS = SignalParams(tx_power_dbm=0.0, l0_db=40.0, n_los=1.7, gamma_dbm=-57.0)
BASE = np.array([5.0, 5.0])
RANGE = 10.0


@pytest.fixture(scope="module")
def grid():
    return Grid(np.zeros((40, 200), dtype=np.uint8), 0.25)  # 50 x 10 m, empty


def test_range_is_ten_metres():
    assert los_range(PARAMS) == pytest.approx(RANGE, rel=1e-12)


def move(x0, x1, t0=0.0, speed=1.0, step=0.5, t_end=None, y=5.0):
    """Rows [t, x, y] of a robot standing at x0 until t0, then driving to x1 along y."""
    L = abs(x1 - x0)
    k = int(round(L / step))
    s = np.linspace(0.0, L, k + 1)
    x = x0 + np.sign(x1 - x0) * s
    t = t0 + s / speed
    rows = [[0.0, x0, y]] if t0 > 0 else []
    rows += [[ti, xi, y] for ti, xi in zip(t, x)]
    if t_end is not None and t_end > rows[-1][0]:
        rows.append([t_end, x1, y])
    return np.asarray(rows, dtype=float)


def metrics(grid, rows, visits=(), n_goals=1, dt=DT):
    return mission_metrics(rows, list(visits), n_goals, BASE, PARAMS, [(0.0, grid)], dt=dt)


def test_single_robot_driving_away(grid):
    rows = [move(5.0, 25.0)]  # 20 m at 1 m/s from the base station
    m = metrics(grid, rows, [Visit(0, 0, 20.0)])
    assert m.T == pytest.approx(20.0)
    assert m.d_max == pytest.approx(20.0) and m.d_tot == pytest.approx(20.0)
    assert m.R == 1
    tol = DT / m.T
    assert abs(m.C_mean - 0.5) <= tol and abs(m.C_min - 0.5) <= tol
    assert m.per_robot[0]["C"] == pytest.approx(m.C_mean)
    assert m.O_mean == 0.0
    assert m.goal_link == 0.0  # the visit at 20 m is out of range


def test_c_follows_the_sampling_step(grid):
    rows = [move(5.0, 25.0)]
    for dt in (0.1, 0.5, 1.0):
        m = metrics(grid, rows, dt=dt)
        assert abs(m.C_mean - 0.5) <= dt / 20.0 + 1e-12


@pytest.mark.parametrize("x_visit,expect", [(9.0, 1.0), (14.9, 1.0), (15.1, 0.0), (24.0, 0.0)])
def test_goal_link_inside_and_outside_range(grid, x_visit, expect):
    rows = [move(5.0, 25.0)]
    t = x_visit - 5.0
    m = metrics(grid, rows, [Visit(0, 0, t)])
    assert m.goal_link == expect


def test_goal_link_counts_unvisited_goals_as_zero(grid):
    rows = [move(5.0, 25.0)]
    m = metrics(grid, rows, [Visit(0, 0, 3.0), Visit(1, 0, 18.0)], n_goals=3)
    assert m.goal_link == pytest.approx(1.0 / 3.0)
    # a goal visited twice counts by its first visit
    m2 = metrics(grid, rows, [Visit(0, 0, 18.0), Visit(0, 0, 3.0)], n_goals=1)
    assert m2.goal_link == 1.0


def test_goal_link_through_a_relay(grid):
    relay = move(5.0, 13.0, t_end=16.0)
    far = move(5.0, 21.0)
    m = metrics(grid, [relay, far], [Visit(0, 1, 16.0)])
    assert m.goal_link == 1.0  # 16 m from the base station, 8 m from the relay
    m_alone = metrics(grid, [far], [Visit(0, 0, 16.0)])
    assert m_alone.goal_link == 0.0


def test_relay_keeps_the_second_robot_connected(grid):
    # relay drives to 8 m and stands; the second robot drives on to 16 m
    relay = move(5.0, 13.0, t_end=16.0)
    far = move(5.0, 21.0)
    m = metrics(grid, [relay, far])
    assert m.T == pytest.approx(16.0)
    tol = DT / m.T
    assert m.per_robot[1]["C"] == 1.0
    assert m.per_robot[0]["C"] == 1.0
    assert m.C_min == 1.0
    # the relay is an inner node exactly while the second robot is beyond 10 m: t in (10, 16]
    assert abs(m.per_robot[0]["O"] - 6.0 / 16.0) <= tol
    assert m.per_robot[1]["O"] == 0.0
    assert m.O_mean == pytest.approx((m.per_robot[0]["O"] + 0.0) / 2)
    assert m.d_tot == pytest.approx(8.0 + 16.0) and m.d_max == pytest.approx(16.0)
    assert m.R == 2
    # without the relay the second robot is connected only for its first 10 m
    m1 = metrics(grid, [far])
    assert abs(m1.C_mean - 10.0 / 16.0) <= tol


def test_a_wall_breaks_the_link(grid):
    # a concrete wall at x = 8 m cuts the 10 m LoS range down to
    # 10 ** ((17 - 10) / 14) = 3.16 m: past the wall a robot is disconnected
    walled = grid.with_walls(np.array([[[8.0, 0.5], [8.0, 9.5]]]), np.array([Material.CONCRETE], np.uint8))
    rows = [np.array([[0.0, 5.0, 5.0], [5.0, 10.0, 5.0]])]
    m_free = mission_metrics(rows, [Visit(0, 0, 5.0)], 1, BASE, PARAMS, [(0.0, grid)])
    m_wall = mission_metrics(rows, [Visit(0, 0, 5.0)], 1, BASE, PARAMS, [(0.0, walled)])
    assert m_free.goal_link == 1.0 and m_free.C_mean == 1.0
    assert m_wall.goal_link == 0.0
    assert m_wall.C_mean < 0.75
    # and an epoch switch to the walled map mid-mission applies from its time on
    m_epoch = mission_metrics(rows, [Visit(0, 0, 5.0)], 1, BASE, PARAMS, [(0.0, grid), (4.0, walled)])
    assert m_epoch.goal_link == 0.0
    assert m_wall.C_mean < m_epoch.C_mean < 1.0


def test_unused_robot_is_excluded(grid):
    mover = move(5.0, 25.0)
    idle_far = np.array([[0.0, 45.0, 5.0]])  # never moves, never visits, disconnected
    # near the base station but behind it: connected all the time (C = 1 would raise
    # C_mean if it counted), and no help as a relay for the mover
    idle_near = np.array([[0.0, 4.0, 5.0], [20.0, 4.0, 5.0]])
    base_m = metrics(grid, [mover])
    for idle in (idle_far, idle_near):
        m = metrics(grid, [mover, idle])
        assert m.R == 1
        assert m.C_mean == pytest.approx(base_m.C_mean)
        assert m.C_min == pytest.approx(base_m.C_min)
        assert m.d_tot == pytest.approx(base_m.d_tot)
        assert m.d_max == pytest.approx(base_m.d_max)
        assert m.O_mean == pytest.approx(base_m.O_mean)
        assert m.T == pytest.approx(base_m.T)
    assert metrics(grid, [mover, idle_far]).per_robot[1]["C"] == 0.0
    assert metrics(grid, [mover, idle_near]).per_robot[1]["C"] == 1.0


def test_r_counts_robots_that_leave_their_start(grid):
    out_and_back = np.vstack([move(5.0, 9.0), move(9.0, 5.0, t0=0.0)[1:] + [4.0, 0.0, 0.0]])
    assert (np.diff(out_and_back[:, 0]) >= 0).all()
    stand = np.array([[0.0, 7.0, 5.0], [8.0, 7.0, 5.0]])
    m = metrics(grid, [out_and_back, stand, move(5.0, 10.0)])
    assert m.R == 2
    assert m.d_tot == pytest.approx(8.0 + 5.0)
    # a robot that visits a goal at its start counts as used (C over it), not as moved
    m2 = metrics(grid, [move(5.0, 10.0), np.array([[0.0, 30.0, 5.0]])], [Visit(0, 1, 0.0)])
    assert m2.R == 1
    assert m2.C_min == 0.0


def test_connectivity_routes():
    # chain base - 1 - 2 - 3, plus 4 linked to 1 and 2
    A = np.zeros((1, 5, 5), bool)
    for a, b in ((0, 1), (1, 2), (2, 3), (1, 4), (2, 4)):
        A[0, a, b] = A[0, b, a] = True
    reached, inner = connectivity(A)
    assert reached[0].tolist() == [True] * 5
    # 2's route goes through 1; 3's through 2; 4 is a leaf next to 1 (depth 2)
    assert inner[0].tolist() == [False, True, True, False, False]
    A[0, 2, 3] = A[0, 3, 2] = False
    reached, inner = connectivity(A)
    assert reached[0].tolist() == [True, True, True, False, True]
    assert inner[0].tolist() == [False, True, False, False, False]
