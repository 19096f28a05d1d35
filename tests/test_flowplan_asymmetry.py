"""The headline: on the office, A→B goes with the flow through the short (west) door, B→A
takes the other (east) door, longer and less against the flow; without flow weights the two
directions are the same length."""

from __future__ import annotations

import pytest
from test_flowplan_support import OFFICE, crossing_x, loop_mod

from egomod.mod import MapOfDynamics
from flowplan import Costmap, CostWeights, compare, path_cost, plan

WEST_DOOR = (1.2, 2.4)  # x range [m] of the doors in the partition at y = 2.85 m
EAST_DOOR = (11.6, 12.8)
ZERO = CostWeights(w_flow=0.0, w_up=0.0, w_ent=0.0)


@pytest.fixture(scope="module", params=["shipped", "synthetic"])
def office(request):
    """The office costmap with the default weights and its shipped (or a synthetic) MoD."""
    if request.param == "shipped":
        mod = MapOfDynamics.load(OFFICE / "mod.npz")
    else:
        mod = loop_mod(Costmap.from_map(OFFICE).grid)
    return Costmap.from_map(OFFICE, mod=mod)


def door_of(path_xy) -> str:
    x = crossing_x(path_xy)
    if WEST_DOOR[0] <= x <= WEST_DOOR[1]:
        return "west"
    if EAST_DOOR[0] <= x <= EAST_DOOR[1]:
        return "east"
    raise AssertionError(f"the route crosses the partition at x = {x:.2f} m, not at a door")


def check_asymmetry(cm, comparison, detour_m: float = 2.0):
    fwd, back = comparison.forward, comparison.backward
    assert door_of(fwd.result.path_xy) == "west"
    assert door_of(back.result.path_xy) == "east"
    assert back.metrics.length_m > fwd.metrics.length_m + detour_m
    # the direct way back (the shortest path, through the west door) runs against the flow
    direct = compare(cm.with_weights(ZERO), "A", "B").backward
    assert door_of(direct.result.path_xy) == "west"
    assert back.metrics.against_flow_m < direct.metrics.against_flow_m
    assert direct.metrics.against_flow_share > 0.1
    # A -> B is less against the flow than the direct way back (the shipped prediction, A*:
    # 34.6 % vs 37.0 %; its corridor cells mix the door loop with the other flows)
    assert fwd.metrics.against_flow_share < direct.metrics.against_flow_share


def test_astar_asymmetry(office):
    c = compare(office, "A", "B")
    check_asymmetry(office, c)
    assert c.forward.label == "A_to_B" and c.backward.label == "B_to_A"
    # going back the direct way would cost more than the detour A* chose
    forced = plan(office.with_weights(ZERO), "B", "A").path_xy
    assert path_cost(office, forced) > c.backward.result.cost


def test_bitstar_asymmetry(office):
    # BIT* is anytime on a 1 s wall-clock budget, so on a busy machine it stops earlier: its
    # A -> B once came out 11.82 m (A*: 11.51 m) and the way back 1.79 m longer, not 2.7 m.
    # The doors are the asymmetry; the detour only has to be there.
    check_asymmetry(office, compare(office, "A", "B", planner="bitstar", time_budget=1.0),
                    detour_m=1.0)


def test_without_flow_weights_both_directions_are_equally_long(office):
    # the grid paths (any-angle shortcuts are greedy from one end: 10.83 vs 10.53 m here)
    c = compare(office.with_weights(ZERO), "A", "B", any_angle=False)
    assert c.forward.metrics.length_m == pytest.approx(c.backward.metrics.length_m, abs=1e-9)
    assert c.forward.result.cost == pytest.approx(c.forward.metrics.length_m, abs=1e-9)
    assert door_of(c.forward.result.path_xy) == door_of(c.backward.result.path_xy) == "west"
