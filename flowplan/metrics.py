"""Route metrics, and :func:`compare`: plan A→B and B→A and report them side by side.

All metrics walk the route exactly through the grid cells, the same walk as
:func:`~flowplan.costmap.path_cost`, and use the MoD as it is (not the inflated flow layer):

* ``length_m``: Euclidean length [m];
* ``cost``: :func:`~flowplan.costmap.path_cost` [m];
* ``against_flow_m`` / ``against_flow_share``: length [m] / fraction of the length moved
  *against a confident flow*, i.e. inside cells with ``κ > 0.5`` and ``f̂ > 0.1`` while
  heading more than 90° away from the cell's dominant direction (``cos(α − d) < −1e-9``: a
  perpendicular crossing is not against, whatever the rounding of ``cos``);
* ``with_flow_m``: the same cells, heading within 90° of the flow;
* ``against_flow_ungated_m`` / ``against_flow_ungated_share``: the same without the
  confidence gate: every cell with ``f̂ > 0.1``, whatever ``κ`` (on smooth real maps, where
  ``κ`` is low almost everywhere, the gated share can read 0 % while a route walks into the
  crowd);
* ``flow_crossed``: ``∫ f̂ ds`` [m], how much of the route runs through busy cells (a metre
  in a cell at the normalisation flow counts 1);
* ``mean_multiplier``: ``cost / length_m``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from flowplan.costmap import Costmap, _as_path, _walk
from flowplan.errors import InvalidArgumentError, OutOfMapError
from flowplan.planning import DEFAULT_TIME_BUDGET, PlanResult, plan

__all__ = [
    "AGAINST_MIN_FLOW",
    "AGAINST_MIN_KAPPA",
    "Comparison",
    "Route",
    "RouteMetrics",
    "compare",
    "format_table",
    "nearest_place",
    "route_metrics",
]

AGAINST_MIN_KAPPA = 0.5
"""A cell's flow counts as confident above this ``κ``."""
AGAINST_MIN_FLOW = 0.1
"""... and as a flow at all above this normalised flow ``f̂``."""


@dataclass(frozen=True)
class RouteMetrics:
    """Metrics of one route (see the module docstring for their definitions)."""

    length_m: float
    cost: float
    against_flow_m: float
    against_flow_share: float
    with_flow_m: float
    flow_crossed: float
    mean_multiplier: float
    against_flow_ungated_m: float = 0.0
    against_flow_ungated_share: float = 0.0

    def to_dict(self) -> dict[str, float]:
        """The fields as a dict."""
        return asdict(self)


def route_metrics(
    cm: Costmap,
    path_xy,
    *,
    min_kappa: float = AGAINST_MIN_KAPPA,
    min_flow: float = AGAINST_MIN_FLOW,
) -> RouteMetrics:
    """:class:`RouteMetrics` of the polyline ``path_xy`` (N, 2) [m] on ``cm``.

    Raises :class:`~flowplan.errors.OutOfMapError` if the route leaves the grid.
    """
    pts = _as_path(path_xy).tolist()
    fast = cm._fast
    a0, ac, as_ = fast.a0, fast.ac, fast.as_
    fhat = cm.flow_norm.ravel().tolist()
    kappa = cm.kappa.ravel().tolist()
    if cm.mod is not None:
        dx = cm.mod.direction[..., 0].ravel().tolist()
        dy = cm.mod.direction[..., 1].ravel().tolist()
    else:
        dx = dy = [0.0] * (cm.grid.size)
    length = cost = against = with_flow = crossed = ungated = 0.0
    for (xa, ya), (xb, yb) in zip(pts[:-1], pts[1:], strict=True):
        cells, lens, ca, sa = _walk(fast, xa, ya, xb, yb)
        for c, ln in zip(cells, lens, strict=True):
            if c < 0:
                raise OutOfMapError(f"route segment ({xa:g}, {ya:g}) -> ({xb:g}, {yb:g}) m "
                                    "leaves the map")
            length += ln
            m = a0[c] + ac[c] * ca + as_[c] * sa
            cost += ln * (m if m > 1.0 else 1.0)
            f = fhat[c]
            crossed += ln * f
            if f > min_flow:
                # a hair below 0 is a perpendicular crossing (cos 3π/2 = -1.8e-16), not against
                up = ca * dx[c] + sa * dy[c] < -1e-9
                if up:
                    ungated += ln
                if kappa[c] > min_kappa:
                    if up:
                        against += ln
                    else:
                        with_flow += ln
    share = against / length if length > 0 else 0.0
    return RouteMetrics(
        length_m=length,
        cost=cost,
        against_flow_m=against,
        against_flow_share=share,
        with_flow_m=with_flow,
        flow_crossed=crossed,
        mean_multiplier=cost / length if length > 0 else 1.0,
        against_flow_ungated_m=ungated,
        against_flow_ungated_share=ungated / length if length > 0 else 0.0,
    )


@dataclass(frozen=True, eq=False)
class Route:
    """One direction of a :class:`Comparison`: its label, plan and metrics."""

    label: str
    result: PlanResult
    metrics: RouteMetrics


@dataclass(frozen=True, eq=False)
class Comparison:
    """A→B and B→A planned on the same costmap with the same planner.

    Attributes
    ----------
    forward, backward : Route
        ``forward.label`` is ``"A_to_B"`` for places ``A``, ``B`` (``"a_to_b"`` for points),
        safe in a rerun entity path.
    """

    forward: Route
    backward: Route

    @property
    def routes(self) -> tuple[Route, Route]:
        """``(forward, backward)``."""
        return (self.forward, self.backward)

    def table(self) -> str:
        """A short plain-text table: direction, planner, length, cost, against-flow (gated and
        ungated), time."""
        return format_table(list(self.routes))

    def to_dict(self) -> dict:
        """JSON-able: per direction the plan summary and the metrics."""
        return {r.label: {**r.result.to_dict(), "metrics": r.metrics.to_dict()}
                for r in self.routes}


def nearest_place(path_xy, places) -> str:
    """The name of the place a route passes nearest to: which door or corridor it takes.

    Parameters
    ----------
    path_xy : array_like, shape (P, 2)
        The route's waypoints [m].
    places : mapping of str to (x, y)
        Candidate places [m], e.g. a site's doors.

    Returns
    -------
    str
        ``argmin over places of min over the path of the distance`` (ties: the first).
    """
    p = np.asarray(path_xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or not len(p):
        raise InvalidArgumentError(f"path_xy must be a non-empty (P, 2) array, got {p.shape}")
    if not places:
        raise InvalidArgumentError("nearest_place needs at least one place")
    return min(places, key=lambda g: float(np.min(np.hypot(p[:, 0] - places[g][0],
                                                           p[:, 1] - places[g][1]))))


def endpoint_name(p, default: str) -> str:
    """``p`` if it is a place name usable in an entity path, else ``default``."""
    if isinstance(p, str) and p.replace("_", "").replace("-", "").isalnum():
        return p
    return default


def format_table(routes: list[Route]) -> str:
    """The plain-text table of :meth:`Comparison.table` for any list of routes.

    Columns: direction, planner, length [m], cost, against flow (the gated share), ungated
    (the share against any flow with ``f̂ > 0.1``, whatever ``κ``), time [ms].
    """
    head = ("direction", "planner", "length [m]", "cost", "against flow", "ungated",
            "time [ms]")
    rows = []
    for r in routes:
        res, m = r.result, r.metrics
        rows.append((
            f"{res.start.label} -> {res.goal.label}",
            res.planner,
            f"{m.length_m:.2f}",
            f"{m.cost:.2f}",
            f"{100.0 * m.against_flow_share:.1f} %",
            f"{100.0 * m.against_flow_ungated_share:.1f} %",
            f"{1e3 * res.planning_time_s:.1f}",
        ))
    widths = [max(len(h), *(len(row[k]) for row in rows)) for k, h in enumerate(head)]

    def line(cells):
        out = [cells[0].ljust(widths[0]), cells[1].ljust(widths[1])]
        out += [c.rjust(w) for c, w in zip(cells[2:], widths[2:], strict=True)]
        return "  ".join(out).rstrip()

    return "\n".join([line(head), *(line(r) for r in rows)])


def compare(
    cm: Costmap,
    a,
    b,
    *,
    planner: str = "astar",
    snap_radius: float | None = None,
    time_budget: float = DEFAULT_TIME_BUDGET,
    seed: int = 1,
    simplify: bool = True,
    any_angle: bool = True,
) -> Comparison:
    """Plan ``a → b`` and ``b → a`` with ``planner`` and measure both routes.

    Parameters are those of :func:`flowplan.plan`; ``a`` and ``b`` are place names or
    ``(x, y)`` [m].
    """
    na, nb = endpoint_name(a, "a"), endpoint_name(b, "b")
    routes = []
    for (s, t), label in (((a, b), f"{na}_to_{nb}"), ((b, a), f"{nb}_to_{na}")):
        res = plan(cm, s, t, planner, snap_radius=snap_radius, time_budget=time_budget,
                   seed=seed, simplify=simplify, any_angle=any_angle)
        routes.append(Route(label, res, route_metrics(cm, res.path_xy)))
    return Comparison(forward=routes[0], backward=routes[1])

