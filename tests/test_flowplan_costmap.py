"""Cost builder: weights, hand-computed multipliers, edges, layers, the field integrator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_flowplan_support import OFFICE, uniform_mod

from egomod.errors import MapFormatError
from egomod.grid import GridSpec
from egomod.mod import MapOfDynamics
from flowplan import (
    MOVE_ANGLES,
    Costmap,
    CostWeights,
    ModMismatchError,
    OutOfMapError,
    WeightsError,
    path_cost,
    segment_cost,
)
from flowplan.costmap import MOVE_DI, MOVE_DJ, path_is_free, segment_is_free

S2 = math.sqrt(2.0)
# w_flow 0.5, w_up 2, w_ent 1; f̂ = flow / max; no flow inflation: every number by hand.
W = CostWeights(w_flow=0.5, w_up=2.0, w_ent=1.0, flow_percentile=100.0, flow_inflation=0.0)


def grid(rows, cols, r=1.0):
    return GridSpec(origin=(0.0, 0.0), resolution=r, shape=(rows, cols))


def mod_from_hist(g, hist):
    return MapOfDynamics.from_histograms(np.asarray(hist, float), grid=g)


# ---------------------------------------------------------------------- weights
def test_weights_defaults_are_documented_values():
    w = CostWeights()
    assert (w.w_flow, w.w_up, w.w_ent, w.upstream) == (0.25, 4.0, 0.5, "dominant")
    assert (w.flow_percentile, w.kappa_full, w.kappa_zero, w.flow_inflation) == (
        95.0, 1 / 6, 1 / 3, 0.3)


@pytest.mark.parametrize("key", ["w_flow", "w_up", "w_ent", "flow_inflation"])
def test_negative_weight_is_an_error_naming_it(key):
    with pytest.raises(WeightsError, match=key):
        CostWeights(**{key: -0.1})


def test_unknown_override_key_lists_the_known_keys():
    with pytest.raises(WeightsError) as e:
        CostWeights.from_overrides({"w_upp": 2})
    msg = str(e.value)
    assert "w_upp" in msg and all(k in msg for k in CostWeights.known_keys())


def test_overrides_parse_strings_and_validate():
    w = CostWeights.from_overrides({"w_up": "2", "upstream": "histogram"})
    assert w.w_up == 2.0 and w.upstream == "histogram" and w.w_flow == 0.25
    with pytest.raises(WeightsError, match="w_up must be a number"):
        CostWeights.from_overrides({"w_up": "lots"})
    with pytest.raises(WeightsError, match="upstream"):
        CostWeights(upstream="sideways")
    with pytest.raises(WeightsError, match="kappa_full"):
        CostWeights(kappa_full=0.5, kappa_zero=0.4)
    with pytest.raises(WeightsError, match="flow_percentile"):
        CostWeights(flow_percentile=0.0)
    with pytest.raises(WeightsError, match="finite"):
        CostWeights(w_up=float("nan"))


# ---------------------------------------------------------------------- multipliers by hand
def test_move_convention():
    assert MOVE_DI.tolist() == [0, 1, 1, 1, 0, -1, -1, -1]  # row = +y
    assert MOVE_DJ.tolist() == [1, 1, 0, -1, -1, -1, 0, 1]  # col = +x
    np.testing.assert_allclose(np.cos(MOVE_ANGLES), MOVE_DJ / np.hypot(MOVE_DI, MOVE_DJ),
                               atol=1e-15)
    np.testing.assert_allclose(np.sin(MOVE_ANGLES), MOVE_DI / np.hypot(MOVE_DI, MOVE_DJ),
                               atol=1e-15)


def test_one_by_two_multipliers_and_edges_by_hand():
    # Cell (0, 0): 10 people heading east (bin 0): f̂ = 1, κ = 1. Cell (0, 1): nobody.
    g = grid(1, 2)
    h = np.zeros((1, 2, 8))
    h[0, 0, 0] = 10
    cm = Costmap.from_occupancy(np.zeros((1, 2), bool), resolution=1.0, mod=mod_from_hist(g, h),
                                weights=W)
    # m = 1 + 0.5·1 + 2·1·1·(1 − cos α)/2 + 1·1·0 = 2.5 − cos α
    want = [1.5, 2.5 - S2 / 2, 2.5, 2.5 + S2 / 2, 3.5, 2.5 + S2 / 2, 2.5, 2.5 - S2 / 2]
    np.testing.assert_allclose(cm.multipliers[0, 0], want, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(cm.multipliers[0, 1], np.ones(8))
    # with the flow: east, ℓ = 1, mean of source 1.5 and target 1 → 1.25
    assert cm.edge_cost((0, 0), 0) == pytest.approx(1.25, abs=1e-12)
    # against it: west from (0, 1), (1 + 3.5) / 2 = 2.25
    assert cm.edge_cost((0, 1), 4) == pytest.approx(2.25, abs=1e-12)
    # every other move leaves the 1 × 2 map
    assert all(math.isinf(cm.edge_cost((0, 0), k)) for k in range(1, 8))
    assert all(math.isinf(cm.edge_cost((0, 1), k)) for k in (0, 1, 2, 3, 5, 6, 7))


def test_three_by_three_all_moves_by_hand():
    # Centre (1, 1): 10 people heading north (bin 2); everything else empty. r = 0.5 m.
    g = grid(3, 3, r=0.5)
    h = np.zeros((3, 3, 8))
    h[1, 1, 2] = 10
    cm = Costmap.from_occupancy(np.zeros((3, 3), bool), resolution=0.5, mod=mod_from_hist(g, h),
                                weights=W)
    m_centre = [1.5 + (1 - math.cos(a - math.pi / 2)) for a in np.arange(8) * math.pi / 4]
    np.testing.assert_allclose(cm.multipliers[1, 1], m_centre, atol=1e-12)
    for k in range(8):
        ell = 0.5 * (S2 if k % 2 else 1.0)
        # out of the centre: mean of the centre's m and the neighbour's 1
        assert cm.edge_cost((1, 1), k) == pytest.approx(ell * (m_centre[k] + 1) / 2, abs=1e-12)
        # into the centre from the opposite neighbour, same heading
        src = (1 - MOVE_DI[k], 1 - MOVE_DJ[k])
        assert cm.edge_cost(src, k) == pytest.approx(ell * (1 + m_centre[k]) / 2, abs=1e-12)
    # north (with the flow) is the cheapest way out, south (against it) the dearest
    assert cm.edge_cost((1, 1), 2) == pytest.approx(0.5 * (1.5 + 1) / 2)
    assert cm.edge_cost((1, 1), 6) == pytest.approx(0.5 * (3.5 + 1) / 2)


def test_uncertain_cell_gets_the_entropy_term_and_no_direction():
    # Half east, half north: entropy log 2 = ⅓ log 8 → κ = 0 (by the entropy ramp; "auto"
    # also takes the resultant along east, 0.5, into account → κ 0.5).
    g = grid(1, 1)
    h = np.zeros((1, 1, 8))
    h[0, 0, 0] = h[0, 0, 2] = 5
    mod = mod_from_hist(g, h)
    we = CostWeights(**{**W.to_dict(), "confidence": "entropy"})
    cm = Costmap.from_occupancy(np.zeros((1, 1), bool), resolution=1.0, mod=mod, weights=we)
    assert cm.kappa[0, 0] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(cm.multipliers[0, 0], 1 + 0.5 + 1.0, atol=1e-9)
    # the histogram variant: 2·Σ p_b (1 − cos(α − θ_b))/2 = 1 − (cos α + sin α)/2
    wh = CostWeights(**{**we.to_dict(), "upstream": "histogram"})
    cmh = Costmap.from_occupancy(np.zeros((1, 1), bool), resolution=1.0, mod=mod, weights=wh)
    want = [2.5 + 1 - (math.cos(a) + math.sin(a)) / 2 for a in MOVE_ANGLES]
    np.testing.assert_allclose(cmh.multipliers[0, 0], want, atol=1e-9)


def test_confidence_ramp_between_a_sixth_and_a_third():
    g = grid(1, 3)
    h = np.zeros((1, 3, 8))
    h[0, 0, 0], h[0, 0, 1] = 9, 1  # e/log 8 ≈ 0.156 → κ = 1
    h[0, 1, 0], h[0, 1, 1] = 8, 2  # ≈ 0.241 → inside the ramp
    h[0, 2, :] = 1  # uniform → κ = 0
    mod = mod_from_hist(g, h)
    # the entropy ramp alone ("auto" also takes the resultant ramp: 8/2 gives R_d 0.94 → κ 1)
    we = CostWeights(**{**W.to_dict(), "confidence": "entropy"})
    cm = Costmap.from_occupancy(np.zeros((1, 3), bool), resolution=1.0, mod=mod, weights=we)
    e = -(0.8 * math.log(0.8) + 0.2 * math.log(0.2)) / math.log(8)
    np.testing.assert_allclose(cm.kappa[0], [1.0, (1 / 3 - e) / (1 / 6), 0.0], atol=1e-9)


def test_flow_normalisation_by_percentile():
    g = grid(1, 4)
    h = np.zeros((1, 4, 8))
    h[0, :, 0] = [1, 2, 4, 100]  # one crowded cell
    mod = mod_from_hist(g, h)
    w = CostWeights(**{**W.to_dict(), "flow_percentile": 50.0})
    cm = Costmap.from_occupancy(np.zeros((1, 4), bool), resolution=1.0, mod=mod, weights=w)
    assert cm.flow_scale == pytest.approx(3.0)  # median of 1, 2, 4, 100
    np.testing.assert_allclose(cm.flow_norm[0], [1 / 3, 2 / 3, 1.0, 1.0])


def test_multipliers_at_least_one_and_zero_weights_give_lengths():
    g = grid(6, 7, r=0.3)
    rng = np.random.default_rng(3)
    mod = mod_from_hist(g, rng.integers(0, 5, (6, 7, 8)))
    for upstream in ("dominant", "histogram"):
        w = CostWeights(w_flow=2, w_up=7, w_ent=3, upstream=upstream)
        cm = Costmap.from_occupancy(np.zeros((6, 7), bool), resolution=0.3, mod=mod, weights=w)
        assert cm.multipliers.min() >= 1.0
        a0, ac, as_ = np.moveaxis(cm.field, -1, 0)
        assert np.all(a0 - np.hypot(ac, as_) >= 1.0 - 1e-12)
    cm0 = Costmap.from_occupancy(np.zeros((6, 7), bool), resolution=0.3, mod=mod,
                                 weights=CostWeights(w_flow=0, w_up=0, w_ent=0))
    np.testing.assert_array_equal(cm0.multipliers, 1.0)
    ec = cm0.edge_costs[2, 3]
    np.testing.assert_allclose(ec, 0.3 * np.where(np.arange(8) % 2, S2, 1.0))


def test_flow_inflation_spreads_a_lane_to_its_neighbours():
    g = grid(1, 5, r=0.3)
    h = np.zeros((1, 5, 8))
    h[0, 2, 2] = 10  # a one-cell northbound lane in the middle
    mod = mod_from_hist(g, h)
    base = {**W.to_dict()}
    plain = Costmap.from_occupancy(np.zeros((1, 5), bool), resolution=0.3, mod=mod,
                                   weights=CostWeights(**base))
    wide = Costmap.from_occupancy(np.zeros((1, 5), bool), resolution=0.3, mod=mod,
                                  weights=CostWeights(**{**base, "flow_inflation": 0.3}))
    np.testing.assert_array_equal(plain.multipliers[0, 1], 1.0)
    np.testing.assert_allclose(wide.multipliers[0, 1], wide.multipliers[0, 2])
    np.testing.assert_allclose(wide.multipliers[0, 3], wide.multipliers[0, 2])
    np.testing.assert_array_equal(wide.multipliers[0, [0, 4]], 1.0)  # two cells away
    np.testing.assert_array_equal(wide.flow_norm, plain.flow_norm)  # f̂ itself is not inflated


# ---------------------------------------------------------------------- layers and edges
def test_no_corner_cutting_and_lethal_cells():
    occ = np.array([[False, True], [False, False]])  # (0, 1) occupied
    cm = Costmap.from_occupancy(occ, resolution=1.0)
    assert math.isinf(cm.edge_cost((0, 0), 1))  # NE would cut the corner of (0, 1)
    assert math.isinf(cm.edge_cost((1, 1), 5))  # SW likewise
    assert math.isinf(cm.edge_cost((0, 0), 0))  # east into the obstacle
    assert cm.edge_cost((0, 0), 2) == 1.0  # north is fine
    assert cm.edge_cost((1, 0), 0) == 1.0
    assert math.isinf(cm.edge_cost((0, 1), 2))  # nothing leaves an obstacle


def test_inflation_is_a_distance_transform_and_unknown_is_lethal_by_default():
    occ = np.zeros((7, 7), bool)
    occ[3, 3] = True
    cm = Costmap.from_occupancy(occ, resolution=0.3, inflation_radius=0.45)
    want = np.zeros((7, 7), bool)
    want[2:5, 2:5] = True  # centre distances 0.3 and 0.42 <= 0.45; 0.6 is not
    want[3, 3] = False
    np.testing.assert_array_equal(cm.inflated, want)
    np.testing.assert_array_equal(cm.lethal, want | occ)
    unk = np.zeros((7, 7), bool)
    unk[0, 0] = True
    assert Costmap.from_occupancy(occ, unknown=unk).lethal[0, 0]
    assert not Costmap.from_occupancy(occ, unknown=unk, unknown_is_lethal=False).lethal[0, 0]


def test_networkx_export_matches_edge_costs():
    occ = np.zeros((4, 5), bool)
    occ[1, 2] = True
    g = grid(4, 5, r=0.3)
    cm = Costmap.from_occupancy(occ, resolution=0.3, mod=uniform_mod(g, math.pi), weights=W)
    G = cm.to_networkx()
    assert G.number_of_nodes() == int((~cm.lethal).sum())
    assert G.number_of_edges() == int(np.isfinite(cm.edge_costs).sum())
    for u, v, d in G.edges(data=True):
        assert d["weight"] == cm.edge_cost(u, d["move"])
        assert (v[0] - u[0], v[1] - u[1]) == (MOVE_DI[d["move"]], MOVE_DJ[d["move"]])


def test_bad_inputs_to_the_builder():
    with pytest.raises(ValueError, match="bool"):
        Costmap.from_occupancy(np.zeros((2, 2), int))
    with pytest.raises(ValueError, match="inflation_radius"):
        Costmap.from_occupancy(np.zeros((2, 2), bool), inflation_radius=-1)
    with pytest.raises(OutOfMapError):
        Costmap.from_occupancy(np.zeros((2, 2), bool)).edge_cost((5, 0), 0)


def test_mod_on_another_grid_is_resampled_or_rejected():
    occ = np.zeros((4, 6), bool)
    fine = GridSpec(origin=(0.0, 0.0), resolution=0.15, shape=(8, 12))
    cm = Costmap.from_occupancy(occ, resolution=0.3, mod=uniform_mod(fine, 0.0))
    assert cm.mod.grid == cm.grid
    assert cm.mod.flow.sum() == pytest.approx(8 * 12 * 10)  # counts are conserved
    elsewhere = GridSpec(origin=(50.0, 0.0), resolution=0.3, shape=(4, 6))
    with pytest.raises(ModMismatchError, match="does not cover"):
        Costmap.from_occupancy(occ, resolution=0.3, mod=uniform_mod(elsewhere, 0.0))
    small = GridSpec(origin=(0.0, 0.0), resolution=0.3, shape=(2, 2))
    with pytest.raises(ModMismatchError):
        Costmap.from_occupancy(occ, resolution=0.3, mod=uniform_mod(small, 0.0))
    pred = MapOfDynamics.from_maps(grid=cm.grid, flow=np.ones((4, 6)),
                                   direction=np.tile([1.0, 0.0], (4, 6, 1)),
                                   entropy=np.zeros((4, 6)))
    with pytest.raises(ModMismatchError, match="histograms"):
        Costmap.from_occupancy(occ, resolution=0.3, mod=pred,
                               weights=CostWeights(upstream="histogram"))


def test_from_map_loads_the_site_and_its_places():
    cm = Costmap.from_map(OFFICE)
    assert cm.grid.resolution == 0.3 and {"A", "B"} <= set(cm.places)
    assert cm.inflation_radius == 0.3 and cm.inflated.any()
    assert Costmap.from_map("office").grid == cm.grid  # by shipped name
    assert Costmap.from_map(OFFICE / "map.yaml").grid == cm.grid  # by YAML
    with pytest.raises(MapFormatError, match="no shipped site"):
        Costmap.from_map("no_such_site_anywhere")


# ---------------------------------------------------------------------- the integrator
def test_segment_cost_of_a_grid_move_is_its_edge_cost():
    g = grid(3, 3, r=0.5)
    h = np.zeros((3, 3, 8))
    h[1, 1, 2] = 10
    h[2, 2, 5] = 4
    cm = Costmap.from_occupancy(np.zeros((3, 3), bool), resolution=0.5,
                                mod=mod_from_hist(g, h), weights=W)
    for k in range(8):
        x0, y0 = cm.center_of((1, 1))
        x1, y1 = cm.center_of((1 + MOVE_DI[k], 1 + MOVE_DJ[k]))
        assert segment_cost(cm, x0, y0, x1, y1) == pytest.approx(cm.edge_cost((1, 1), k),
                                                                 rel=1e-12)


def test_segment_cost_is_asymmetric_and_exact_for_any_heading():
    g = grid(1, 3)
    h = np.zeros((1, 3, 8))
    h[0, :, 0] = 10  # eastbound everywhere
    cm = Costmap.from_occupancy(np.zeros((1, 3), bool), resolution=1.0, mod=mod_from_hist(g, h),
                                weights=W)
    assert segment_cost(cm, 0.2, 0.5, 2.7, 0.5) == pytest.approx(2.5 * 1.5)
    assert segment_cost(cm, 2.7, 0.5, 0.2, 0.5) == pytest.approx(2.5 * 3.5)
    # a slanted motion: m = 2.5 − cos α at its own heading, inside the three cells
    a = math.atan2(0.6, 2.0)
    assert segment_cost(cm, 0.5, 0.2, 2.5, 0.8) == pytest.approx(
        math.hypot(2.0, 0.6) * (2.5 - math.cos(a)))
    with pytest.raises(OutOfMapError):
        segment_cost(cm, 0.5, 0.5, 5.0, 0.5)
    assert segment_cost(cm, 0.5, 0.5, 5.0, 0.5, strict=False) == pytest.approx(
        2.5 * 1.5 + 2.0)


def test_path_cost_and_freedom_of_polylines():
    occ = np.zeros((3, 3), bool)
    occ[1, 1] = True
    cm = Costmap.from_occupancy(occ, resolution=1.0)
    around = [(0.5, 0.5), (2.5, 0.5), (2.5, 2.5)]
    assert path_cost(cm, around) == pytest.approx(4.0)
    assert path_is_free(cm, around)
    assert not path_is_free(cm, [(0.5, 0.5), (2.5, 2.5)])  # straight through (1, 1)
    assert not segment_is_free(cm, 0.5, 1.5, 2.5, 1.5)
    assert segment_is_free(cm, 0.5, 0.5, 2.5, 0.5)
    assert not path_is_free(cm, [(0.5, 0.5), (0.5, 3.5)])  # leaves the map


def _inflate_disk_scan(strength: np.ndarray, radius2: float, n: int) -> np.ndarray:
    """The rule of the compiled inflation, as a plain scan over the disk's offsets in (di, dj)
    order, replacing only on strictly stronger: the reference of the test below."""
    rows, cols = strength.shape
    pad = np.full((rows + 2 * n, cols + 2 * n), -np.inf)
    pad[n:n + rows, n:n + cols] = strength
    idx = np.full(pad.shape, -1, np.int64)
    idx[n:n + rows, n:n + cols] = np.arange(rows * cols).reshape(rows, cols)
    best = strength.copy()
    src = idx[n:n + rows, n:n + cols].copy()
    for di in range(-n, n + 1):
        for dj in range(-n, n + 1):
            if (di or dj) and di * di + dj * dj <= radius2:
                s = pad[n + di:n + di + rows, n + dj:n + dj + cols]
                better = s > best
                best[better] = s[better]
                src[better] = idx[n + di:n + di + rows, n + dj:n + dj + cols][better]
    return src


def test_compiled_inflation_equals_the_offset_scan():
    # the compiled sliding-window kernel must pick the same source cell as the plain scan
    # everywhere, ties included (integer strengths make many)
    from flowplan._kernels import inflate_disk

    rng = np.random.default_rng(3)
    for _ in range(60):
        rows, cols = (int(v) for v in rng.integers(1, 25, 2))
        strength = rng.integers(0, 4, (rows, cols)).astype(float)
        radius = float(rng.uniform(1.0, 4.0))
        n, r2 = int(np.floor(radius + 1e-9)), radius * radius + 1e-9
        assert np.array_equal(_inflate_disk_scan(strength, r2, n), inflate_disk(strength, r2, n))
