"""One entry point for every planner: :func:`plan` → :class:`PlanResult`.

Start and goal are world points ``(x, y)`` [m] or, when the costmap came from a site with a
``places.yaml``, place names. Every planner starts and ends at the *centres* of the start and
goal cells (the point is quantised to its cell), so the costs of all planners refer to the
same two points and compare directly; the requested points are kept in the result.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flowplan.costmap import Costmap, path_cost, path_length
from flowplan.errors import (
    BlockedError,
    InvalidArgumentError,
    NoPathError,
    OutOfMapError,
    PlannerError,
    UnknownPlaceError,
)
from flowplan.planners.astar import astar_cells, planner_for
from flowplan.planners.ompl_backend import OMPL_PLANNERS, plan_ompl

__all__ = [
    "PLANNERS",
    "Endpoint",
    "PlanResult",
    "check_seed",
    "check_snap_radius",
    "check_time_budget",
    "plan",
    "resolve_endpoint",
]

PLANNERS = ("astar", *OMPL_PLANNERS)
"""Planner names accepted by :func:`plan`."""

DEFAULT_TIME_BUDGET = 2.0
"""Seconds given to an OMPL planner by default."""


@dataclass(frozen=True)
class Endpoint:
    """A resolved start or goal.

    Attributes
    ----------
    label : str
        The place name, or ``"(x, y)"``.
    requested : tuple[float, float]
        The point asked for [m].
    cell : tuple[int, int]
        The free cell planned from/to (after snapping).
    xy : tuple[float, float]
        That cell's centre [m], where the path starts/ends.
    snapped_m : float
        Distance [m] from ``requested`` to ``xy`` when snapping moved the point, else 0.
    """

    label: str
    requested: tuple[float, float]
    cell: tuple[int, int]
    xy: tuple[float, float]
    snapped_m: float = 0.0


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A planned route.

    Attributes
    ----------
    path_xy : ndarray of float64, (N, 2)
        Waypoints [m], from the start cell's centre to the goal cell's centre.
    cost : float
        :func:`~flowplan.costmap.path_cost` of ``path_xy`` [m] (same integrator for every
        planner).
    length_m : float
        Euclidean length of ``path_xy`` [m].
    expanded : int
        A*: nodes settled; OMPL: motions (candidate edges) collision-checked.
    planning_time_s : float
        Wall time of the search [s] (A*: the compiled search; OMPL: solve and
        simplification), excluding building the costmap and its cached tables (edge costs,
        components, A*'s landmarks and workspace: built once per costmap, on first use) and
        loading A*'s compiled kernel (once per process).
    planner : str
        One of :data:`PLANNERS`.
    start, goal : Endpoint
    cells : ndarray of int64, (N, 2), or None
        A*'s cell sequence ``(i, j)``; None for OMPL.
    info : dict
        Planner details (A*: ``graph_cost``, ``tries``, ``grid_length_m`` and ``grid_cost`` of
        the grid path before the any-angle shortcut, ``any_angle``; OMPL: ``time_budget_s``,
        ``seed``, ``raw_cost``, ...; ``fine_map_checked`` when the costmap was built at a
        coarser planning resolution and the path was checked against the map's own cells).
    """

    path_xy: np.ndarray
    cost: float
    length_m: float
    expanded: int
    planning_time_s: float
    planner: str
    start: Endpoint
    goal: Endpoint
    cells: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        return (f"PlanResult({self.planner}: {self.start.label} -> {self.goal.label}, "
                f"cost={self.cost:.4g}, length_m={self.length_m:.4g}, "
                f"{len(self.path_xy)} waypoints, {1e3 * self.planning_time_s:.1f} ms)")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able summary (path as a list of ``[x, y]``)."""
        return {
            "planner": self.planner,
            "start": _endpoint_dict(self.start),
            "goal": _endpoint_dict(self.goal),
            "cost": self.cost,
            "length_m": self.length_m,
            "expanded": self.expanded,
            "planning_time_s": self.planning_time_s,
            "path_xy": self.path_xy.tolist(),
            "info": {k: v for k, v in self.info.items()
                     if isinstance(v, (str, int, float, bool, type(None)))},
        }


def _endpoint_dict(e: Endpoint) -> dict[str, Any]:
    return {"label": e.label, "requested": list(e.requested), "cell": list(e.cell),
            "xy": list(e.xy), "snapped_m": e.snapped_m}


def check_snap_radius(cm: Costmap, snap_radius, *, name: str = "snap_radius") -> float | None:
    """``snap_radius`` [m] as a float (``None`` stays ``None``), or an error naming ``name``.

    It must be finite, ``>= 0`` and at most the map's diagonal: a larger radius cannot find
    a cell a smaller one misses for any point near the map, so it is a slip (``1e308``)
    rather than a request.
    """
    if snap_radius is None:
        return None
    try:
        v = float(snap_radius)
    except (TypeError, ValueError):
        raise InvalidArgumentError(f"{name} must be a number of metres, got {snap_radius!r}") \
            from None
    if not (math.isfinite(v) and v >= 0):
        raise InvalidArgumentError(f"{name} must be finite and >= 0 m, got {v:g}")
    g = cm.grid
    diagonal = math.hypot(g.rows * g.resolution, g.cols * g.resolution)
    if v > diagonal:
        raise InvalidArgumentError(
            f"{name} {v:g} m is larger than the map itself (diagonal {diagonal:.4g} m)"
        )
    return v


def check_time_budget(time_budget, *, name: str = "time_budget") -> float:
    """``time_budget`` [s] as a float; finite and > 0, or an error naming ``name``."""
    try:
        v = float(time_budget)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise InvalidArgumentError(
            f"{name} must be a positive number of seconds, got {time_budget!r}"
        )
    return v


def check_seed(seed, *, name: str = "seed") -> int:
    """``seed`` as an int >= 1 (OMPL reserves 0), or an error naming ``name``."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 1:
        raise InvalidArgumentError(f"{name} must be an integer >= 1, got {seed!r}")
    return int(seed)


def resolve_endpoint(
    cm: Costmap, point, *, snap_radius: float | None = None, what: str = "start"
) -> Endpoint:
    """Turn a place name or ``(x, y)`` [m] into a free cell of ``cm``.

    Parameters
    ----------
    point
        A place name (``str``, looked up in ``cm.places``) or ``(x, y)`` [m].
    snap_radius
        If given [m], a point off the map or in a lethal cell moves to the nearest free cell
        whose centre lies within this distance (ties: the lowest row, then column); finite,
        ``>= 0`` and at most the map's diagonal (:func:`check_snap_radius`).
    what
        ``"start"`` or ``"goal"``, for messages.

    Raises
    ------
    UnknownPlaceError
        For a name the site does not define (the message lists the known ones).
    OutOfMapError, BlockedError
        For a point off the map or in a lethal cell (with no free cell within
        ``snap_radius``).
    InvalidArgumentError
        For a bad ``snap_radius``.
    """
    snap_radius = check_snap_radius(cm, snap_radius)
    if isinstance(point, str):
        if point not in cm.places:
            known = ", ".join(cm.places) if cm.places else "(none: this map has no places.yaml)"
            raise UnknownPlaceError(
                f"unknown place {point!r} for the {what}; known places: {known}"
            )
        label = point
        p = cm.places[point]
        x, y = float(p.x), float(p.y)
    else:
        try:
            x, y = (float(v) for v in point)
        except (TypeError, ValueError):
            raise InvalidArgumentError(
                f"{what} must be a place name or a pair (x, y) of numbers, got {point!r}"
            ) from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InvalidArgumentError(f"{what} ({x}, {y}) is not finite")
        label = f"({x:g}, {y:g})"
    g = cm.grid
    inside = bool(g.contains(x, y))
    if inside:
        i, j = (int(v) for v in g.world_to_cell(x, y))
        if not cm.lethal[i, j]:
            return Endpoint(label, (x, y), (i, j), cm.center_of((i, j)))
    if snap_radius is not None:
        cell = _nearest_free(cm, x, y, snap_radius)
        if cell is not None:
            cx, cy = cm.center_of(cell)
            return Endpoint(label, (x, y), cell, (cx, cy), snapped_m=math.hypot(cx - x, cy - y))
    hint = (f" (no free cell within snap_radius {snap_radius:g} m)" if snap_radius is not None
            else " (snap_radius, --snap-radius in the CLI, moves it to the nearest free cell)")
    if not inside:
        xmin, ymin, xmax, ymax = g.bounds
        raise OutOfMapError(
            f"{what} {label} is off the map (x [{xmin:g}, {xmax:g}], y [{ymin:g}, {ymax:g}] m)"
            f"{hint}"
        )
    kind = ("an obstacle" if cm.occupied[i, j] else
            "unknown space" if cm.unknown[i, j] else
            f"the inflation zone ({cm.inflation_radius:g} m) of an obstacle")
    raise BlockedError(f"{what} {label} lies in {kind}, cell {(i, j)}{hint}")


def _window(v: float, radius: float, lo: float, r: float, n: int) -> tuple[int, int]:
    """Indices ``[a, b)`` of the cells along one axis whose centres may lie within ``radius``
    of ``v`` (one cell of slack each side). Clamped to ``[0, n]`` while still floats, so a
    far point or a huge radius (``inf`` after the division) never becomes an int."""
    a = (v - radius - lo) / r - 1.0
    b = (v + radius - lo) / r + 2.0
    return (int(math.floor(min(max(a, 0.0), float(n)))),
            int(math.floor(min(max(b, 0.0), float(n)))))


def _nearest_free(cm: Costmap, x: float, y: float, radius: float) -> tuple[int, int] | None:
    g = cm.grid
    r = g.resolution
    i0, i1 = _window(y, radius, g.origin[1], r, g.rows)
    j0, j1 = _window(x, radius, g.origin[0], r, g.cols)
    if i0 >= i1 or j0 >= j1:
        return None
    ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), indexing="ij")
    cx, cy = g.cell_to_world(ii, jj)
    d = np.hypot(cx - x, cy - y)
    ok = ~cm.lethal[i0:i1, j0:j1] & (d <= radius + 1e-12)
    if not np.any(ok):
        return None
    d = np.where(ok, d, np.inf)
    k = int(np.argmin(d))  # row-major: ties go to the lowest row, then column
    return int(ii.flat[k]), int(jj.flat[k])


def plan(
    cm: Costmap,
    start,
    goal,
    planner: str = "astar",
    *,
    snap_radius: float | None = None,
    time_budget: float = DEFAULT_TIME_BUDGET,
    seed: int = 1,
    simplify: bool = True,
    planner_range: float | None = None,
    any_angle: bool = True,
) -> PlanResult:
    """Plan a route on ``cm`` from ``start`` to ``goal``.

    Parameters
    ----------
    cm
        The :class:`~flowplan.costmap.Costmap`.
    start, goal
        ``(x, y)`` [m], or place names when ``cm`` came from a site with places.
    planner
        ``"astar"`` (optimal on the 8-connected grid), ``"rrtstar"``,
        ``"informed_rrtstar"``, ``"bitstar"`` or ``"fmt"`` (OMPL, continuous R²).
    snap_radius
        [m] move a start/goal that is off the map or blocked to the nearest free cell within
        this distance (default: no snapping, such a point is an error).
    time_budget
        Seconds for an OMPL planner, finite and > 0 (checked for every planner, used by
        OMPL only).
    seed
        OMPL's seed, an integer >= 1 (see :mod:`flowplan.planners.ompl_backend`; checked
        for every planner, used by OMPL only).
    simplify
        Run OMPL's path simplifier (ignored by A*).
    planner_range
        RRT*'s maximum edge length [m] (default OMPL's).
    any_angle
        A*: return the line-of-sight shortcut of the grid path
        (:func:`flowplan.anyangle.shortcut_path`: clear of lethal cells, never dearer);
        ``False`` returns the grid path itself (``--raw-grid-path``). Either way ``info``
        holds ``grid_length_m`` and ``grid_cost`` of the grid path. Ignored by OMPL.

    Returns
    -------
    PlanResult

    Raises
    ------
    UnknownPlaceError, OutOfMapError, BlockedError
        For a bad start or goal (see :func:`resolve_endpoint`).
    NoPathError
        When the goal is unreachable (or, for OMPL, not reached within the budget).
    PlannerError
        For an unknown planner name.
    """
    if planner not in PLANNERS:
        raise PlannerError(f"unknown planner {planner!r}; known planners: {', '.join(PLANNERS)}")
    if not isinstance(cm, Costmap):
        raise InvalidArgumentError(f"cm must be a Costmap, got {type(cm).__name__}")
    budget = check_time_budget(time_budget)
    seed = check_seed(seed)
    snap_radius = check_snap_radius(cm, snap_radius)
    s = resolve_endpoint(cm, start, snap_radius=snap_radius, what="start")
    t = resolve_endpoint(cm, goal, snap_radius=snap_radius, what="goal")
    if cm.components[s.cell] != cm.components[t.cell]:
        raise NoPathError(
            f"no path from {s.label} to {t.label}: they are not connected through free cells "
            f"(cells {s.cell} and {t.cell})"
        )
    if planner == "astar":
        # Tables built once per costmap on first use are not part of this query's time.
        cm.landmarks  # noqa: B018
        planner_for(cm)  # the reused workspace, and the compiled kernel loaded once
        t0 = time.perf_counter()
        res = astar_cells(cm, s.cell, t.cell)
        elapsed = time.perf_counter() - t0
        xs, ys = cm.grid.cell_to_world(res.cells[:, 0], res.cells[:, 1])
        path_xy = np.stack([xs, ys], axis=1)
        info = {"graph_cost": res.cost, "tries": res.tries,
                "grid_length_m": path_length(path_xy), "grid_cost": path_cost(cm, path_xy),
                "any_angle": bool(any_angle)}
        if any_angle and len(path_xy) > 2:
            from flowplan.anyangle import shortcut_path

            t1 = time.perf_counter()
            path_xy = shortcut_path(cm, path_xy)
            info["shortcut_time_s"] = time.perf_counter() - t1
        cells, expanded = res.cells, res.expanded
    else:
        t0 = time.perf_counter()
        if s.cell == t.cell:
            path_xy, expanded, info = np.array([s.xy]), 1, {}
        else:
            path_xy, expanded, info = plan_ompl(
                cm, s.xy, t.xy, planner, time_budget=budget, seed=seed, simplify=simplify,
                planner_range=planner_range,
            )
        elapsed = time.perf_counter() - t0
        cells = None
    fine = getattr(cm, "fine", None)
    if fine is not None:  # planned at a coarser resolution: check against the map's own cells
        from flowplan.costmap import path_is_free

        ok = path_is_free(fine, path_xy)
        if not ok and cells is not None and info.get("any_angle"):
            xs, ys = cm.grid.cell_to_world(cells[:, 0], cells[:, 1])
            path_xy = np.stack([xs, ys], axis=1)
            ok = path_is_free(fine, path_xy)
            info["any_angle"] = False
        if not ok:
            raise NoPathError(
                f"the route planned at {cm.grid.resolution:g} m crosses a lethal cell of the "
                f"{fine.grid.resolution:g} m map; plan at the map's resolution")
        info["fine_map_checked"] = True
    path_xy = np.asarray(path_xy, dtype=np.float64)
    path_xy.setflags(write=False)
    return PlanResult(
        path_xy=path_xy,
        cost=path_cost(cm, path_xy),
        length_m=path_length(path_xy),
        expanded=int(expanded),
        planning_time_s=elapsed,
        planner=planner,
        start=s,
        goal=t,
        cells=cells,
        info=info,
    )
