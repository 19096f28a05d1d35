"""Any-angle shortcuts, planning at a coarser resolution, MoD alignment, route metrics gating."""

from __future__ import annotations

import math

import numpy as np
import pytest

from egomod.grid import GridSpec
from egomod.maps import OccupancyMap
from egomod.mod import MapOfDynamics
from flowplan import Costmap, CostWeights, plan
from flowplan.anyangle import shortcut_path
from flowplan.costmap import path_cost, path_is_free, path_length
from flowplan.errors import InvalidArgumentError, ModMismatchError
from flowplan.metrics import route_metrics


def random_case(rng, rows=18, cols=22):
    occ = rng.random((rows, cols)) < 0.18
    g = GridSpec(origin=(0.0, 0.0), resolution=0.5, shape=(rows, cols))
    h = rng.random((rows, cols, 8)) ** 4 * (rng.random((rows, cols, 1)) < 0.6) * 10
    mod = MapOfDynamics.from_histograms(h, grid=g)
    cm = Costmap.from_occupancy(occ, resolution=0.5, mod=mod, inflation_radius=0.0)
    return cm


def test_shortcut_is_never_dearer_nor_longer_and_stays_clear():
    rng = np.random.default_rng(5)
    checked = shorter = 0
    for _ in range(8):
        cm = random_case(rng)
        free = np.argwhere(~cm.lethal & (cm.components == np.bincount(
            cm.components.ravel())[1:].argmax() + 1))
        for _ in range(5):
            a, b = free[rng.choice(len(free), 2, replace=False)]
            raw = plan(cm, cm.center_of(a), cm.center_of(b), any_angle=False)
            res = plan(cm, cm.center_of(a), cm.center_of(b))
            assert res.cost <= raw.cost + 1e-9 * raw.cost
            assert res.length_m <= raw.length_m + 1e-9
            assert res.info["grid_cost"] == pytest.approx(raw.cost, rel=1e-12)
            assert res.info["grid_length_m"] == pytest.approx(raw.length_m, rel=1e-12)
            assert path_is_free(cm, res.path_xy)
            assert res.path_xy[0].tolist() == raw.path_xy[0].tolist()
            assert res.path_xy[-1].tolist() == raw.path_xy[-1].tolist()
            checked += 1
            shorter += res.length_m < raw.length_m - 1e-9
    assert checked == 40 and shorter > 10


def test_open_map_without_flow_gives_the_straight_line():
    cm = Costmap.from_occupancy(np.zeros((5, 8), bool), resolution=1.0)
    res = plan(cm, (0.5, 0.5), (6.5, 3.5))
    assert res.path_xy.tolist() == [[0.5, 0.5], [6.5, 3.5]]
    assert res.length_m == pytest.approx(math.hypot(6, 3))
    # the grid path: 3 diagonal + 3 straight moves
    assert res.info["grid_length_m"] == pytest.approx(3 * math.sqrt(2) + 3)


def test_no_slipping_between_cells_that_touch_at_a_corner():
    occ = np.zeros((4, 4), bool)
    occ[2, 1] = occ[1, 2] = True  # touch at the corner (2, 2)
    cm = Costmap.from_occupancy(occ, resolution=1.0)
    res = plan(cm, (0.5, 0.5), (3.5, 3.5))
    assert path_is_free(cm, res.path_xy)
    assert res.length_m > math.hypot(3, 3) + 1e-6  # the diagonal through the corner is barred
    line = np.array([[0.5, 0.5], [3.5, 3.5]])
    assert len(shortcut_path(cm, np.array([[0.5, 0.5], [1.5, 1.5], [3.5, 3.5]]))) >= 2
    assert path_is_free(cm, line)  # the plain check lets a corner pass: why the extra check


def test_shortcut_keeps_a_detour_that_avoids_a_dear_flow():
    # a strong westward flow fills the middle row; going east the grid path skirts it
    g = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(3, 9))
    h = np.zeros((3, 9, 8))
    h[1, 2:7, 4] = 10
    mod = MapOfDynamics.from_histograms(h, grid=g)
    w = CostWeights(w_up=50, flow_percentile=100, flow_inflation=0.0)
    cm = Costmap.from_occupancy(np.zeros((3, 9), bool), resolution=1.0, mod=mod, weights=w)
    raw = plan(cm, (0.5, 1.5), (8.5, 1.5), any_angle=False)
    res = plan(cm, (0.5, 1.5), (8.5, 1.5))
    assert res.cost <= raw.cost + 1e-12
    assert res.cost < path_cost(cm, [[0.5, 1.5], [8.5, 1.5]])  # not the straight line


# ---------------------------------------------------------------------- planning resolution
@pytest.fixture()
def fine_map(tmp_path):
    occ = np.zeros((30, 41), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[14:16, 4:33] = True  # a wall with a gap at the east end
    occ[5, 20] = occ[22, 9] = True  # two one-cell pillars
    grid = GridSpec(origin=(-1.0, 2.0), resolution=0.1, shape=occ.shape)
    return OccupancyMap.from_arrays(occ, grid=grid).save(tmp_path / "m.yaml")


def test_coarsening_is_conservative_and_routes_are_checked_on_the_fine_map(fine_map):
    fine = Costmap.from_map(fine_map, inflation_radius=0.1)
    coarse = Costmap.from_map(fine_map, inflation_radius=0.1, resolution=0.3)
    assert coarse.grid.resolution == pytest.approx(0.3) and coarse.grid.origin == (-1.0, 2.0)
    assert coarse.grid.shape == (10, 14)  # ⌈30/3⌉, ⌈41/3⌉
    assert coarse.fine is not None and coarse.fine.grid == fine.grid
    # every fine cell of a free coarse cell is free at the map's resolution
    cx, cy = fine.grid.cell_centers()
    ci, cj = coarse.grid.world_to_cell(cx, cy)
    assert not np.any(~coarse.lethal[ci, cj] & fine.lethal)
    assert coarse.lethal[5 // 3, 20 // 3]  # a one-cell pillar blocks its whole coarse cell
    for a, b in (((-0.5, 2.45), (2.75, 4.5)), ((2.75, 2.45), (-0.5, 4.5))):  # round the wall
        res = plan(coarse, a, b)
        assert res.info["fine_map_checked"] and path_is_free(fine, res.path_xy)
        assert res.info["grid_length_m"] >= res.length_m
    with pytest.raises(InvalidArgumentError, match="whole multiple"):
        Costmap.from_map(fine_map, resolution=0.25)


def test_misaligned_mod_is_refused_naming_the_offset():
    g = GridSpec(origin=(0.15, 0.0), resolution=0.3, shape=(4, 6))  # half a cell east
    mod = MapOfDynamics.from_detections([1.0], [0.5], [0.0], grid=g)
    with pytest.raises(ModMismatchError, match=r"offset by \(\+0.15, \+0\) m"):
        Costmap.from_occupancy(np.zeros((4, 6), bool), resolution=0.3, mod=mod)


# ---------------------------------------------------------------------- metrics
def test_against_flow_is_reported_gated_and_ungated():
    # one row, flow east in every cell; cell 1 uncertain (κ low), cell 2 confident
    g = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(1, 3))
    h = np.zeros((1, 3, 8))
    h[0, :, 0] = 10
    h[0, 1, :] += 1.3  # spread: entropy high, resultant along east ≈ 0.5 → κ ≤ 0.5
    mod = MapOfDynamics.from_histograms(h, grid=g)
    cm = Costmap.from_occupancy(np.zeros((1, 3), bool), resolution=1.0, mod=mod,
                                weights=CostWeights(flow_percentile=100, flow_inflation=0.0))
    assert cm.kappa[0, 0] == 1.0 and cm.kappa[0, 1] <= 0.5
    m = route_metrics(cm, [[3.0, 0.5], [0.0, 0.5]])  # westward, against the flow
    assert m.against_flow_ungated_m == pytest.approx(3.0)  # every cell
    assert m.against_flow_m == pytest.approx(2.0)  # only the confident cells 0 and 2
    assert m.against_flow_ungated_share == pytest.approx(1.0)
    assert path_length([[3.0, 0.5], [0.0, 0.5]]) == 3.0
