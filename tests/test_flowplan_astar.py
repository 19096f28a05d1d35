"""Grid A*: optimality against networkx, corner rule, heuristic, errors, snapping."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest
from test_flowplan_support import OFFICE

from egomod.grid import GridSpec
from egomod.mod import MapOfDynamics
from flowplan import (
    BlockedError,
    Costmap,
    CostWeights,
    NoPathError,
    OutOfMapError,
    PlannerError,
    UnknownPlaceError,
    path_cost,
    plan,
)
from flowplan.costmap import MOVE_DI, MOVE_DJ
from flowplan.planners.astar import astar_cells


def random_costmap(rng, rows, cols, *, p_occ=0.25, upstream="dominant"):
    occ = rng.random((rows, cols)) < p_occ
    g = GridSpec(origin=(0.0, 0.0), resolution=0.3, shape=(rows, cols))
    hist = rng.integers(0, 6, (rows, cols, 8)) * (rng.random((rows, cols, 1)) < 0.6)
    mod = MapOfDynamics.from_histograms(hist.astype(float), grid=g)
    w = CostWeights(w_flow=float(rng.uniform(0, 1)), w_up=float(rng.uniform(0, 6)),
                    w_ent=float(rng.uniform(0, 2)), upstream=upstream,
                    flow_inflation=float(rng.choice([0.0, 0.3])))
    return Costmap.from_occupancy(occ, resolution=0.3, mod=mod, weights=w)


def free_cells(cm):
    return [tuple(int(v) for v in c) for c in np.argwhere(~cm.lethal)]


@pytest.mark.parametrize("upstream", ["dominant", "histogram"])
def test_astar_cost_equals_networkx_on_random_maps(upstream):
    rng = np.random.default_rng(7 if upstream == "dominant" else 8)
    checked = unreachable = 0
    for _ in range(25):
        cm = random_costmap(rng, int(rng.integers(4, 14)), int(rng.integers(4, 14)),
                            upstream=upstream)
        cells = free_cells(cm)
        if len(cells) < 2:
            continue
        G = cm.to_networkx()
        for _ in range(4):
            s, t = (cells[k] for k in rng.choice(len(cells), 2, replace=False))
            try:
                want = nx.dijkstra_path_length(G, s, t, weight="weight")
            except nx.NetworkXNoPath:
                with pytest.raises(NoPathError):
                    astar_cells(cm, s, t)
                unreachable += 1
                continue
            res = astar_cells(cm, s, t)
            assert res.cost == pytest.approx(want, rel=1e-9, abs=1e-12)
            plain = astar_cells(cm, s, t, landmarks=False)  # octile heuristic only
            assert plain.cost == pytest.approx(want, rel=1e-9, abs=1e-12)
            assert tuple(res.cells[0]) == s and tuple(res.cells[-1]) == t
            # the path is a chain of existing edges whose costs add up to the result
            steps = list(zip(map(tuple, res.cells[:-1]), map(tuple, res.cells[1:]),
                             strict=True))
            assert all(G.has_edge(u, v) for u, v in steps)
            assert sum(G[u][v]["weight"] for u, v in steps) == pytest.approx(res.cost,
                                                                               rel=1e-12)
            checked += 1
    assert checked > 40 and unreachable > 0  # both branches were exercised


def test_plan_cost_is_the_integrated_cost_of_the_path():
    rng = np.random.default_rng(11)
    cm = random_costmap(rng, 20, 20, p_occ=0.15)
    cells = free_cells(cm)
    G = cm.to_networkx()
    for _ in range(10):
        s, t = (cells[k] for k in rng.choice(len(cells), 2, replace=False))
        if not nx.has_path(G, s, t):
            continue
        res = plan(cm, cm.center_of(s), cm.center_of(t))
        assert res.cost == pytest.approx(res.info["graph_cost"], rel=1e-9)
        assert res.cost == pytest.approx(path_cost(cm, res.path_xy), rel=1e-12)
        assert res.cost == pytest.approx(nx.astar_path_length(G, s, t, weight="weight"),
                                         rel=1e-9)
        assert res.length_m <= res.cost + 1e-12  # m >= 1


def test_no_corner_cutting():
    occ = np.array([[False, True], [True, False]])
    cm = Costmap.from_occupancy(occ, resolution=1.0)
    with pytest.raises(NoPathError):
        plan(cm, (0.5, 0.5), (1.5, 1.5))
    # with one orthogonal neighbour open the route goes around the corner (two moves)
    occ = np.array([[False, True], [False, False]])
    res = plan(Costmap.from_occupancy(occ, resolution=1.0), (0.5, 0.5), (1.5, 1.5))
    assert res.cells.tolist() == [[0, 0], [1, 0], [1, 1]] and res.cost == pytest.approx(2.0)
    for a, b in zip(res.cells[:-1], res.cells[1:], strict=True):
        di, dj = b - a
        if di and dj:  # any diagonal step must have both orthogonal cells free
            assert not occ[a[0] + di, a[1]] and not occ[a[0], a[1] + dj]


@pytest.mark.parametrize("kind", ["octile", "landmarks", "active landmarks"])
def test_heuristic_is_admissible_and_consistent(kind):
    rng = np.random.default_rng(5)
    cm = random_costmap(rng, 15, 18, p_occ=0.2)
    cells = free_cells(cm)
    goal, start = cells[-1], cells[0]
    if kind == "octile":
        h = cm.octile(goal)
    else:
        assert cm.landmarks is not None and len(cm.landmarks.cells) == 8
        h = cm.heuristic(goal, start=start if kind == "active landmarks" else None)
        assert np.all(h >= cm.octile(goal))
    G = cm.to_networkx()
    dist = nx.single_source_dijkstra_path_length(G.reverse(copy=False), goal, weight="weight")
    assert len(dist) > 20
    for node, d in dist.items():
        assert h[node] <= d + 1e-9
    for u, v, w in G.edges(data="weight"):
        assert h[u] <= w + h[v] + 1e-9
    if kind == "landmarks":  # the landmark bounds are exact at the landmarks themselves
        for cell in cm.landmarks.cells:
            node = divmod(int(cell), cm.shape[1])
            if node in dist:
                assert h[node] == pytest.approx(dist[node], abs=1e-9)


@pytest.mark.parametrize("landmarks", [True, False])
def test_heuristic_prunes_the_search(landmarks):
    cm = Costmap.from_occupancy(np.zeros((60, 60), bool), resolution=0.3)
    res = astar_cells(cm, (5, 5), (54, 9), landmarks=landmarks)
    assert res.cost == pytest.approx(0.3 * (49 + (math.sqrt(2) - 1) * 4))
    # Dijkstra would settle every cell closer than 49 cells (nearly the whole square)
    assert res.expanded < 0.25 * 60 * 60


def test_landmarks_are_skipped_on_big_maps(monkeypatch):
    import flowplan.costmap as costmap

    monkeypatch.setattr(costmap, "LANDMARK_MAX_CELLS", 100)
    cm = Costmap.from_occupancy(np.zeros((20, 20), bool), resolution=0.3)
    assert cm.landmarks is None
    assert astar_cells(cm, (0, 0), (19, 5)).cost == pytest.approx(0.3 * (19 + 5 * 0.41421356))


def test_start_equals_goal():
    cm = Costmap.from_occupancy(np.zeros((3, 3), bool), resolution=1.0)
    res = plan(cm, (1.2, 1.7), (1.5, 1.5))
    assert res.cost == 0.0 and res.length_m == 0.0 and res.path_xy.tolist() == [[1.5, 1.5]]


def test_errors_off_map_blocked_unreachable_unknown():
    occ = np.zeros((5, 7), bool)
    occ[:, 3] = True  # a wall splits the map
    cm = Costmap.from_occupancy(occ, resolution=1.0)
    with pytest.raises(OutOfMapError, match="start .* off the map"):
        plan(cm, (-1.0, 2.0), (1.5, 1.5))
    with pytest.raises(OutOfMapError, match="goal"):
        plan(cm, (0.5, 0.5), (0.5, 9.0))
    with pytest.raises(BlockedError, match="obstacle"):
        plan(cm, (3.5, 2.5), (0.5, 0.5))
    with pytest.raises(NoPathError, match="not connected"):
        plan(cm, (0.5, 0.5), (6.5, 4.5))
    with pytest.raises(UnknownPlaceError, match="no places"):
        plan(cm, "A", (0.5, 0.5))
    with pytest.raises(PlannerError, match="prmstar"):
        plan(cm, (0.5, 0.5), (1.5, 0.5), planner="prmstar")
    inflated = Costmap.from_occupancy(occ, resolution=1.0, inflation_radius=1.0)
    with pytest.raises(BlockedError, match="inflation"):
        plan(inflated, (2.5, 2.5), (0.5, 0.5))


def test_unknown_place_lists_the_known_ones():
    cm = Costmap.from_map(OFFICE)
    with pytest.raises(UnknownPlaceError) as e:
        plan(cm, "kitchen", "B")
    assert "kitchen" in str(e.value) and "door_west" in str(e.value)
    res = plan(cm, "A", "B")
    assert res.start.label == "A" and res.start.requested == (4.5, 6.0)
    assert res.path_xy[0].tolist() == list(cm.center_of(res.start.cell))


def test_snap_radius_moves_to_the_nearest_free_cell():
    occ = np.zeros((5, 5), bool)
    occ[2, 1:4] = True
    cm = Costmap.from_occupancy(occ, resolution=1.0)
    with pytest.raises(BlockedError, match="snap_radius"):
        plan(cm, (2.4, 2.5), (0.5, 0.5))
    res = plan(cm, (2.4, 2.6), (0.5, 0.5), snap_radius=1.0)
    assert res.start.cell == (3, 2)  # centre (2.5, 3.5) is 0.9 m away; (1, 2) is 1.1 m
    assert res.start.snapped_m == pytest.approx(math.hypot(0.1, 0.9))
    with pytest.raises(BlockedError, match="within snap_radius 0.5"):
        plan(cm, (2.4, 2.6), (0.5, 0.5), snap_radius=0.5)
    res = plan(cm, (-0.4, 0.5), (4.5, 4.5), snap_radius=1.0)  # off the map, 0.9 m away
    assert res.start.cell == (0, 0)
    with pytest.raises(OutOfMapError):
        plan(cm, (-3.0, 0.5), (4.5, 4.5), snap_radius=1.0)


def test_path_moves_are_grid_moves_between_centres():
    cm = Costmap.from_map(OFFICE)
    res = plan(cm, "A", "B")
    d = np.diff(res.cells, axis=0)
    assert set(map(tuple, d.tolist())) <= set(zip(MOVE_DI.tolist(), MOVE_DJ.tolist(),
                                                  strict=True))
    assert not cm.lethal[res.cells[:, 0], res.cells[:, 1]].any()
