"""OMPL planners: valid collision-free paths, comparable costs, the asymmetric objective."""

from __future__ import annotations

import math

import numpy as np
import pytest

from egomod.grid import GridSpec
from egomod.mod import MapOfDynamics
from flowplan import (
    Costmap,
    CostWeights,
    NoPathError,
    PlannerError,
    path_cost,
    path_is_free,
    plan,
)
from flowplan.planners.ompl_backend import OMPL_PLANNERS, plan_ompl

# Continuous paths may beat the 8-connected grid's octile paths by up to ~8 % in length
# (22.5° headings); allow that, and a little more for where they cut through the flow.
CONTINUOUS_ADVANTAGE = 0.12


@pytest.fixture(scope="module")
def walled():
    """8 × 5 m room at 0.25 m with a wall from the floor up to y = 3.5 m at x = 4 m, and a
    westward flow along the top (so going east up there is against it)."""
    occ = np.zeros((20, 32), bool)
    occ[:14, 15:17] = True
    g = GridSpec(origin=(0.0, 0.0), resolution=0.25, shape=occ.shape)
    xs, ys = np.meshgrid(np.arange(0.1, 8.0, 0.1), np.arange(3.6, 5.0, 0.1))
    mod = MapOfDynamics.from_detections(xs.ravel(), ys.ravel(), np.full(xs.size, math.pi),
                                        grid=g)
    return Costmap.from_occupancy(occ, resolution=0.25, mod=mod,
                                  weights=CostWeights(w_up=2.0))


@pytest.mark.parametrize("planner", sorted(OMPL_PLANNERS))
def test_planner_returns_a_valid_comparable_path(walled, planner):
    start, goal = (1.0, 1.0), (7.0, 1.0)
    astar = plan(walled, start, goal)
    # FMT* stops early once a doubled batch would not fit, so its larger budget costs little;
    # it leaves room for a second draw on a busy machine (its 100-sample batch takes ~0.14 s).
    budget = 1.0 if planner == "fmt" else 0.6
    res = plan(walled, start, goal, planner=planner, time_budget=budget, seed=1)
    assert res.planner == planner
    assert res.path_xy[0].tolist() == astar.path_xy[0].tolist()  # same cell centres
    assert res.path_xy[-1].tolist() == astar.path_xy[-1].tolist()
    assert path_is_free(walled, res.path_xy)
    assert not walled.lethal[walled.grid.world_to_cell(*res.path_xy.T)].any()
    assert res.cost == pytest.approx(path_cost(walled, res.path_xy), rel=1e-12)
    assert res.cost >= (1 - CONTINUOUS_ADVANTAGE) * astar.cost
    assert res.cost < 2.0 * astar.cost  # and it did go over the wall, not nowhere
    assert res.length_m <= res.cost + 1e-9
    assert res.expanded > 0 and res.info["cost_evaluations"] > 0


def test_objective_integrates_the_same_field_as_astar(walled):
    # Along the top, east (against the westward flow) costs more than west.
    east = plan(walled, (0.6, 4.4), (7.4, 4.4), planner="bitstar", time_budget=0.4)
    west = plan(walled, (7.4, 4.4), (0.6, 4.4), planner="bitstar", time_budget=0.4)
    assert east.cost > west.cost * 1.3
    a_east = plan(walled, (0.6, 4.4), (7.4, 4.4))
    assert east.cost >= (1 - CONTINUOUS_ADVANTAGE) * a_east.cost


def test_ompl_errors():
    occ = np.zeros((6, 9), bool)
    occ[:, 4] = True
    cm = Costmap.from_occupancy(occ, resolution=0.5)
    with pytest.raises(NoPathError, match="not connected"):
        plan(cm, (0.5, 0.5), (4.0, 0.5), planner="rrtstar", time_budget=0.2)
    with pytest.raises(PlannerError, match="prmstar"):
        plan_ompl(cm, (0.5, 0.5), (1.5, 0.5), "prmstar")
    with pytest.raises(ValueError, match="seed"):
        plan(cm, (0.25, 0.25), (1.25, 0.25), planner="rrtstar", seed=0)
    with pytest.raises(ValueError, match="time_budget"):
        plan(cm, (0.25, 0.25), (1.25, 0.25), planner="rrtstar", time_budget=-1)


def test_fmt_runs_doubling_batches_and_keeps_the_cheapest(walled):
    res = plan(walled, (1.0, 1.0), (7.0, 1.0), planner="fmt", time_budget=1.0, seed=1)
    batches = res.info["fmt_batches"]
    assert batches[0]["samples"] == 100
    for prev, nxt in zip(batches[:-1], batches[1:], strict=True):
        # doubled, or (only while nothing was found) drawn again at the same size
        assert nxt["samples"] == 2 * prev["samples"] or (
            nxt["samples"] == prev["samples"] and prev["cost"] is None)
    finished = [b["cost"] for b in batches if b["cost"] is not None]
    assert finished and res.info["raw_cost"] == min(finished)
    assert res.cost <= res.info["raw_cost"] + 1e-9  # the simplifier's result only if cheaper
    assert sum(b["seconds"] for b in batches) <= 1.3  # within the budget, with OMPL's slack


def test_fmt_with_no_time_for_a_batch_says_so(walled):
    with pytest.raises(NoPathError, match=r"batches run: 100 samples; a larger time budget"):
        plan(walled, (1.0, 1.0), (7.0, 1.0), planner="fmt", time_budget=1e-4, seed=1)
