"""flowplan: flow-aware route planning on Maps of Dynamics.

>>> from flowplan import Costmap, CostWeights, plan, compare
>>> cm = Costmap.from_map("office", mod="maps/office/mod.npz")          # doctest: +SKIP
>>> res = plan(cm, "A", "B")                                              # doctest: +SKIP
>>> res.path_xy, res.cost, res.length_m                                   # doctest: +SKIP

A :class:`Costmap` turns an occupancy map and a :class:`~egomod.mod.MapOfDynamics` into
asymmetric 8-connected edge costs (``cost = length × m``, ``m ≥ 1`` higher against the
crowd); :func:`plan` runs grid A* (optimal) or an OMPL planner on it; :func:`compare` plans
both directions and reports :class:`RouteMetrics`. Drawing lives in :mod:`flowplan.viz`.
See docs/flowplan.md.
"""

from flowplan.costmap import (
    DEFAULT_INFLATION_RADIUS,
    MOVE_ANGLES,
    MOVE_NAMES,
    Costmap,
    CostWeights,
    default_mod_path,
    path_cost,
    path_is_free,
    path_length,
    segment_cost,
)
from flowplan.errors import (
    BlockedError,
    FlowPlanError,
    ModMismatchError,
    NoPathError,
    OutOfMapError,
    PlannerError,
    UnknownPlaceError,
    ViewerError,
    WeightsError,
)
from flowplan.metrics import Comparison, RouteMetrics, compare, route_metrics
from flowplan.planning import PLANNERS, Endpoint, PlanResult, plan

__all__ = [
    "DEFAULT_INFLATION_RADIUS",
    "MOVE_ANGLES",
    "MOVE_NAMES",
    "PLANNERS",
    "BlockedError",
    "Comparison",
    "CostWeights",
    "Costmap",
    "Endpoint",
    "FlowPlanError",
    "ModMismatchError",
    "NoPathError",
    "OutOfMapError",
    "PlanResult",
    "PlannerError",
    "RouteMetrics",
    "UnknownPlaceError",
    "ViewerError",
    "WeightsError",
    "compare",
    "default_mod_path",
    "path_cost",
    "path_is_free",
    "path_length",
    "plan",
    "route_metrics",
    "segment_cost",
]
