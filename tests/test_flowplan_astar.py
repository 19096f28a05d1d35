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
        res = plan(cm, cm.center_of(s), cm.center_of(t), any_angle=False)
        assert res.cost == pytest.approx(res.info["graph_cost"], rel=1e-9)
        short = plan(cm, cm.center_of(s), cm.center_of(t))  # any-angle: never dearer
        assert short.cost <= res.cost + 1e-12 and short.length_m <= res.length_m + 1e-12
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


# ---------------------------------------------------------------- the compiled search
def test_astar_equals_the_scipy_reference_and_networkx_on_random_queries():
    from flowplan.planners.astar import scipy_astar_cells

    rng = np.random.default_rng(21)
    checked = 0
    for _ in range(8):
        cm = random_costmap(rng, int(rng.integers(10, 25)), int(rng.integers(10, 25)),
                            p_occ=0.15)
        cells = free_cells(cm)
        G = cm.to_networkx()
        for _ in range(8):
            s, t = (cells[k] for k in rng.choice(len(cells), 2, replace=False))
            if not nx.has_path(G, s, t):
                continue
            want = nx.astar_path_length(G, s, t, weight="weight")
            for lm in (True, False):
                ours = astar_cells(cm, s, t, landmarks=lm)
                ref = scipy_astar_cells(cm, s, t, landmarks=lm)
                assert abs(ours.cost - want) <= 1e-9 * max(1.0, want)
                assert abs(ours.cost - ref.cost) <= 1e-9 * max(1.0, want)
                assert ours.tries == 1
            checked += 1
    assert checked > 30


def test_astar_stops_when_the_goal_is_popped():
    cm = Costmap.from_occupancy(np.zeros((200, 200), bool), resolution=0.1)
    res = astar_cells(cm, (100, 100), (100, 103))
    assert res.cost == pytest.approx(0.3) and res.cells.tolist() == [[100, j] for j in
                                                                         range(100, 104)]
    assert res.expanded == 4  # the three cells before the goal and the goal: nothing else


def test_ties_go_to_the_larger_g():
    # An empty map: every cell of the parallelogram between start and goal has f = C*, and
    # deeper nodes first settles just one of the many optimal paths.
    cm = Costmap.from_occupancy(np.zeros((40, 40), bool), resolution=1.0)
    res = astar_cells(cm, (2, 2), (22, 37), landmarks=False)
    assert res.cost == pytest.approx(35 + 20 * (math.sqrt(2) - 1))
    assert res.expanded == len(res.cells)


def test_the_workspace_is_reused_across_many_queries_with_identical_results():
    import flowplan.planners.astar as astar

    rng = np.random.default_rng(3)
    cm = random_costmap(rng, 30, 30, p_occ=0.15)
    cells = free_cells(cm)
    comp = cm.components
    pairs = []
    while len(pairs) < 60:
        s, t = (cells[k] for k in rng.choice(len(cells), 2, replace=False))
        if comp[s] == comp[t]:
            pairs.append((s, t))
    shared = astar.planner_for(cm)
    assert astar.planner_for(cm) is shared  # one workspace per costmap
    first = [astar_cells(cm, s, t) for s, t in pairs]
    again = [astar_cells(cm, s, t) for s, t in pairs[::-1]][::-1]
    for (s, t), a, b in zip(pairs, first, again, strict=True):
        fresh = astar.GridAStar(cm).search(s, t)
        assert a.cost == b.cost == fresh.cost
        assert a.expanded == b.expanded == fresh.expanded
        np.testing.assert_array_equal(a.cells, fresh.cells)
        np.testing.assert_array_equal(b.cells, fresh.cells)
    # the int32 generation stamps wrap around without a stale cell counting as touched
    shared._ws.generation = 2**30 - 2
    for (s, t), a in zip(pairs[:6], first[:6], strict=True):
        b = astar_cells(cm, s, t)
        assert b.cost == a.cost and b.expanded == a.expanded
    assert shared._ws.generation < 10


def test_the_kernel_reports_an_unreachable_goal_and_start_equals_goal():
    import flowplan.planners.astar as astar

    occ = np.zeros((5, 7), bool)
    occ[:, 3] = True
    cm = Costmap.from_occupancy(occ, resolution=1.0)
    p = astar.planner_for(cm)
    cost, expanded, path = p._run(0, 6, *p._no_lm)  # across the wall: the kernel itself
    assert cost == math.inf and path.size == 0 and expanded == 15  # the west part, settled
    with pytest.raises(NoPathError, match=r"cell \(0, 0\) to cell \(0, 6\)"):
        astar_cells(cm, (0, 0), (0, 6))
    res = astar_cells(cm, (2, 1), (2, 1))
    assert res.cost == 0.0 and res.cells.tolist() == [[2, 1]]


def test_min_multiplier_scales_the_heuristic_admissibly():
    occ = np.zeros((6, 20), bool)
    g = GridSpec(origin=(0.0, 0.0), resolution=0.5, shape=occ.shape)
    hist = np.zeros((6, 20, 8))
    hist[..., 4] = 5.0  # everyone walks west, everywhere: every cell has flow
    mod = MapOfDynamics.from_histograms(hist, grid=g)
    cm = Costmap.from_occupancy(occ, resolution=0.5, mod=mod)
    assert cm.min_multiplier > 1.0
    G = cm.to_networkx()
    for s, t in [((0, 0), (5, 19)), ((5, 19), (0, 0)), ((3, 2), (3, 17))]:
        want = nx.dijkstra_path_length(G, s, t, weight="weight")
        assert astar_cells(cm, s, t, landmarks=False).cost == pytest.approx(want, rel=1e-12)
    plain = Costmap.from_occupancy(occ, resolution=0.5)
    assert plain.min_multiplier == 1.0


# ---------------------------------------------------------------- costmap build at scale
def _inflate_reference(fld, radius_cells):
    """The former offset scan of the flow inflation (``O(cells · radius²)``)."""
    n = int(math.floor(radius_cells + 1e-9))
    rows, cols = fld.shape[:2]
    strength = fld[..., 0] - 1.0 + np.hypot(fld[..., 1], fld[..., 2])
    pad_s = np.full((rows + 2 * n, cols + 2 * n), -1.0)
    pad_s[n:n + rows, n:n + cols] = strength
    pad_f = np.zeros((rows + 2 * n, cols + 2 * n, 3))
    pad_f[n:n + rows, n:n + cols] = fld
    best_s, best_f = strength.copy(), fld.copy()
    for di in range(-n, n + 1):
        for dj in range(-n, n + 1):
            if (di or dj) and di * di + dj * dj <= radius_cells * radius_cells + 1e-9:
                s = pad_s[n + di:n + di + rows, n + dj:n + dj + cols]
                better = s > best_s
                best_s = np.where(better, s, best_s)
                best_f = np.where(better[..., None],
                                  pad_f[n + di:n + di + rows, n + dj:n + dj + cols], best_f)
    return best_f


@pytest.mark.parametrize("radius", [1.0, 1.5, 2.0, 3.3, 6.0])
def test_compiled_flow_inflation_equals_the_offset_scan(radius):
    from flowplan.costmap import _inflate_field

    rng = np.random.default_rng(int(radius * 10))
    rows, cols = 17, 23
    fld = np.zeros((rows, cols, 3))
    # few distinct strengths, so that ties between different fields are common
    fld[..., 0] = 1.0 + rng.integers(0, 3, (rows, cols)) * 0.5
    ang = rng.integers(0, 4, (rows, cols)) * (np.pi / 2)
    amp = rng.integers(0, 2, (rows, cols)) * 0.25
    fld[..., 0] += amp
    fld[..., 1], fld[..., 2] = -amp * np.cos(ang), -amp * np.sin(ang)
    np.testing.assert_array_equal(_inflate_field(fld, radius), _inflate_reference(fld, radius))


def test_edge_costs_and_multipliers_match_the_whole_array_formula():
    from flowplan.costmap import MOVE_ANGLES

    rng = np.random.default_rng(9)
    cm = random_costmap(rng, 12, 15, p_occ=0.2)
    fld = cm.field
    mult = np.maximum(fld[..., 0:1] + fld[..., 1:2] * np.cos(MOVE_ANGLES)
                      + fld[..., 2:3] * np.sin(MOVE_ANGLES), 1.0)
    np.testing.assert_array_equal(cm.multipliers, mult)  # bit-identical, move by move
    rows, cols = cm.shape
    for (i, j) in free_cells(cm)[:40]:
        for k in range(8):
            a, b = i + int(MOVE_DI[k]), j + int(MOVE_DJ[k])
            c = cm.edge_costs[i, j, k]
            if math.isfinite(c):
                length = 0.3 * (math.sqrt(2) if k % 2 else 1.0)
                assert c == length * 0.5 * (mult[i, j, k] + mult[a, b, k])


def test_with_weights_reuses_the_layers_and_equals_a_fresh_build():
    rng = np.random.default_rng(4)
    cm = random_costmap(rng, 14, 16, p_occ=0.2)
    cm.components  # noqa: B018 - cached before, shared after
    w = CostWeights(w_up=1.5, w_flow=0.1, flow_inflation=0.6)
    other = cm.with_weights(w)
    fresh = Costmap.from_occupancy(cm.occupied, resolution=0.3, mod=cm.mod, weights=w)
    assert other.lethal is cm.lethal and other.components is cm.components
    np.testing.assert_array_equal(other.field, fresh.field)
    np.testing.assert_array_equal(other.edge_costs, fresh.edge_costs)
    assert other.weights == w and other.flow_scale == fresh.flow_scale
    with pytest.raises(Exception, match="weights must be a CostWeights"):
        cm.with_weights({"w_up": 1.0})


# ---------------------------------------------------------------- OMPL's per-call callbacks
def test_ompl_motion_callbacks_equal_the_segment_integrals():
    from flowplan.costmap import segment_cost, segment_is_free
    from flowplan.planners.ompl_backend import motion_callbacks

    rng = np.random.default_rng(12)
    cm = random_costmap(rng, 12, 16, p_occ=0.2)
    cost, is_free = motion_callbacks(cm)
    x0, y0, x1, y1 = cm.grid.bounds
    pts = rng.uniform([x0 - 0.5, y0 - 0.5], [x1 + 0.5, y1 + 0.5], (400, 2))
    pts[::7] = np.round(pts[::7] / 0.3) * 0.3  # cell corners and edges
    segs = list(zip(pts[:-1].tolist(), pts[1:].tolist(), strict=True))
    segs += [((1.5, 1.5), (1.5, 1.5)), ((0.3, 0.3), (1.2, 1.2)), ((0.45, 0.15), (0.45, 2.85))]
    for (a, b), (c, d) in segs:
        assert cost(a, b, c, d) == segment_cost(cm, a, b, c, d, strict=False)
        inside = all(cm.grid.contains(x, y) for x, y in ((a, b), (c, d)))
        if inside:
            assert is_free(a, b, c, d) == segment_is_free(cm, a, b, c, d)


def test_build_landmarks_on_a_map_above_the_automatic_limit(monkeypatch):
    # above LANDMARK_MAX_CELLS the tables are not built by themselves; build_landmarks() makes
    # them anyway, and A* then finds the same cost settling no more cells
    import flowplan.costmap as costmap_module
    from flowplan.planners.astar import astar_cells

    monkeypatch.setattr(costmap_module, "LANDMARK_MAX_CELLS", 10)
    occ = np.zeros((30, 40), bool)
    occ[5:25, 20] = True
    cm = Costmap.from_occupancy(occ, resolution=0.3)
    assert cm.landmarks is None
    plain = astar_cells(cm, (15, 2), (15, 37))
    lm = cm.build_landmarks()
    assert lm is not None and cm.landmarks is lm and cm.build_landmarks() is lm
    alt = astar_cells(cm, (15, 2), (15, 37))
    assert abs(alt.cost - plain.cost) <= 1e-9 * plain.cost
    assert alt.expanded <= plain.expanded


def test_one_workspace_answers_many_queries_as_the_reference():
    # the C workspace keeps its per-cell state across queries (generation stamps, no reset):
    # interleaved queries on one planner must agree with the scipy reference and with
    # themselves when repeated
    from flowplan.planners.astar import astar_cells, scipy_astar_cells

    occ = np.zeros((20, 30), bool)
    occ[3:17, 12] = occ[10, 12:25] = True
    cm = Costmap.from_occupancy(occ, resolution=0.3)
    first = astar_cells(cm, (1, 1), (18, 28))
    rng = np.random.default_rng(5)
    free = np.argwhere(~cm.lethal)
    for a, b in rng.integers(0, len(free), (25, 2)):
        s, t = tuple(int(v) for v in free[a]), tuple(int(v) for v in free[b])
        if cm.components[s] != cm.components[t]:
            continue
        got, ref = astar_cells(cm, s, t), scipy_astar_cells(cm, s, t)
        assert abs(got.cost - ref.cost) <= 1e-9 * max(1.0, ref.cost)
    again = astar_cells(cm, (1, 1), (18, 28))
    assert again.cost == first.cost and np.array_equal(again.cells, first.cells)
    assert again.expanded == first.expanded


def test_workspace_refuses_bad_arguments():
    # the C entry point checks what it is given rather than reading out of bounds
    from flowplan._kernels import Workspace
    from flowplan.costmap import MOVE_DI, MOVE_DJ

    rows, cols = 2, 3
    ec = np.ones((rows, cols, 8))
    with pytest.raises(ValueError, match=r"move \(1, -1\) from cell \(0, 0\) leaves the grid"):
        Workspace(ec.reshape(-1), rows, cols, 1.0, 1.0, MOVE_DI, MOVE_DJ)
    for k in range(8):  # the moves that leave the grid cost inf, as a costmap's do
        ii, jj = np.arange(rows)[:, None] + MOVE_DI[k], np.arange(cols)[None, :] + MOVE_DJ[k]
        ec[..., k][(ii < 0) | (ii >= rows) | (jj < 0) | (jj >= cols)] = np.inf
    ec = ec.reshape(-1)
    with pytest.raises(ValueError, match="48 entries"):
        Workspace(np.ones(5 * 8), 2, 3, 1.0, 1.0, MOVE_DI, MOVE_DJ)
    with pytest.raises(ValueError, match="8 moves"):
        Workspace(ec, 2, 3, 1.0, 1.0, MOVE_DI[:7], MOVE_DJ)
    ws = Workspace(ec, 2, 3, 1.0, 1.0, MOVE_DI, MOVE_DJ)
    none = np.zeros((0, 1))
    with pytest.raises(IndexError, match="outside the grid"):
        ws.search(0, 6, none, none, 3)
    with pytest.raises(ValueError, match="columns"):
        ws.search(0, 5, np.zeros((1, 4)), np.zeros((1, 4)), 3)
    cost, settled, path = ws.search(0, 5, none, none, 3)  # (0, 0) -> (1, 2), unit edge costs
    assert cost == 2.0 and np.frombuffer(path, np.int64).reshape(-1, 2)[-1].tolist() == [1, 2]


def test_unbuilt_extension_is_one_line(monkeypatch):
    # a checkout that never ran `pip install -e .` has no compiled module: say how to build it
    import sys

    from flowplan._kernels import KernelsNotBuiltError, load

    monkeypatch.setitem(sys.modules, "flowplan._gridsearch", None)
    with pytest.raises(KernelsNotBuiltError, match="pip install -e") as err:
        load()
    assert "\n" not in str(err.value)
