"""OMPL planners on R² with the costmap's flow field as an asymmetric objective.

Concerns are kept apart as OMPL keeps them:

* **state space**: ``RealVectorStateSpace(2)`` bounded by the grid's rectangle [m];
* **validity**: a state is valid when its cell is on the grid and not lethal; motions are
  checked *exactly* by a Python :class:`ompl.base.MotionValidator` that walks every cell the
  segment crosses (:func:`~flowplan.costmap.segment_is_free`), so a path can neither clip a
  wall corner nor jump a thin wall;
* **objective**: a Python :class:`ompl.base.OptimizationObjective` whose ``motionCost`` is
  :func:`~flowplan.costmap.segment_cost`, the same integral of the same multiplier field that
  gives A*'s edge costs; ``isSymmetric()`` is False; ``motionCostHeuristic`` is the Euclidean
  length (admissible because ``m ≥ 1``);
* **planner**: RRT*, Informed RRT*, BIT* or FMT*, run for a time budget, then OMPL's path
  simplifier (kept only if it lowers the cost). FMT* is one batch of samples, not anytime, so
  it runs in doubling batches (100, 200, … samples) while the budget allows the next one, and
  the cheapest finished batch's path is kept.

PRM* is deliberately absent: with a Python objective it deadlocks in OMPL 2.0.1.

Seeding: OMPL seeds every random generator from one process-wide seed that can be set only
before the first generator exists. The first OMPL plan of a process sets it to its ``seed``;
later plans continue that sequence (so the same calls in a fresh process give the same
result) and record ``info["seed_applied"] = False`` if they asked for another seed.

Hygiene: OMPL's Info/Debug logs are silenced (``LOG_WARN``) while planning, and every OMPL
object is released (``ss.clear()``, dropped references, ``gc.collect()``) before returning so
no nanobind "leaked" lines reach the terminal at exit.
"""

from __future__ import annotations

import gc
import math
import time

import numpy as np

from flowplan.costmap import Costmap, path_cost, segment_is_free
from flowplan.errors import InvalidArgumentError, NoPathError, PlannerError

__all__ = ["OMPL_PLANNERS", "motion_callbacks", "plan_ompl"]

OMPL_PLANNERS = {
    "rrtstar": "RRTstar",
    "informed_rrtstar": "InformedRRTstar",
    "bitstar": "BITstar",
    "fmt": "FMT",
}
"""flowplan planner name → OMPL geometric planner class."""

FMT_FIRST_BATCH = 100
"""Samples in FMT*'s first batch; each further batch has twice as many (see
:func:`_solve_fmt_batches`)."""

FMT_GROWTH_FACTOR = 3.0
"""A batch of twice the samples is predicted to take this many times as long (FMT* costs
about ``n log n``, with margin): the next batch runs only if that much time is left."""

FMT_REPEAT_FACTOR = 1.3
"""Margin on a repeated batch of the same size (run only while no path has been found)."""

_SEED: dict[str, int | None] = {"seed": None}


def _import_ompl():
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as exc:  # pragma: no cover - ompl is a declared dependency
        raise PlannerError(f"the OMPL planners need the 'ompl' package ({exc})") from exc
    return ob, og, ou


def _seed_ompl(ou, seed: int) -> bool:
    """Seed OMPL once per process; True when ``seed`` is the process's OMPL seed."""
    if _SEED["seed"] is None:
        ou.RNG.setSeed(int(seed))
        _SEED["seed"] = int(seed)
    return _SEED["seed"] == int(seed)


def plan_ompl(
    cm: Costmap,
    start_xy: tuple[float, float],
    goal_xy: tuple[float, float],
    planner: str,
    *,
    time_budget: float = 2.0,
    seed: int = 1,
    simplify: bool = True,
    planner_range: float | None = None,
) -> tuple[np.ndarray, int, dict]:
    """Plan with an OMPL planner; returns ``(path_xy (N, 2) [m], motion_checks, info)``.

    ``motion_checks`` counts the motions (candidate edges) collision-checked, a
    planner-independent measure of the work done; ``info`` also has ``state_checks`` and
    ``cost_evaluations`` (calls of the objective's ``motionCost``).

    Parameters
    ----------
    cm
        The costmap; ``start_xy`` and ``goal_xy`` [m] must be valid (free) points.
    planner
        A key of :data:`OMPL_PLANNERS`.
    time_budget
        Seconds for the planner's ``solve`` (RRT*, Informed RRT* and BIT* use all of it;
        FMT* stops when its next, doubled batch is predicted not to fit); simplification gets
        up to a quarter of it on top.
    seed
        OMPL's process-wide seed, an integer >= 1 (OMPL reserves 0; see the module
        docstring).
    simplify
        Run OMPL's path simplifier afterwards (the result is kept only if cheaper).
    planner_range
        RRT*/Informed RRT* maximum edge length [m] (default: OMPL's, 20 % of the extent).

    Raises
    ------
    NoPathError
        When the planner finds no exact solution within the budget.
    PlannerError
        For an unknown planner name.
    """
    if planner not in OMPL_PLANNERS:
        raise PlannerError(f"unknown OMPL planner {planner!r}; known: {', '.join(OMPL_PLANNERS)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 1:
        raise InvalidArgumentError(f"an OMPL seed must be an integer >= 1, got {seed!r}")
    ob, og, ou = _import_ompl()
    previous_level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_WARN)
    try:
        return _solve(ob, og, ou, cm, start_xy, goal_xy, planner, time_budget=time_budget,
                      seed=seed, simplify=simplify, planner_range=planner_range)
    finally:
        gc.collect()  # release the nanobind objects now, not at interpreter exit
        ou.setLogLevel(previous_level)


def _solve(ob, og, ou, cm, start_xy, goal_xy, planner, *, time_budget, seed, simplify,
           planner_range):
    seed_applied = _seed_ompl(ou, seed)
    fast = cm._fast
    lethal, rows, cols = fast.lethal, fast.rows, fast.cols
    x0, y0, r = fast.x0, fast.y0, fast.r
    floor = math.floor

    checks = [0]

    def is_valid(state) -> bool:
        checks[0] += 1
        j = floor((state[0] - x0) / r)
        i = floor((state[1] - y0) / r)
        return 0 <= i < rows and 0 <= j < cols and not lethal[i * cols + j]

    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    xmin, ymin, xmax, ymax = cm.grid.bounds
    bounds.setLow(0, xmin)
    bounds.setHigh(0, xmax)
    bounds.setLow(1, ymin)
    bounds.setHigh(1, ymax)
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(is_valid)
    motion_validator_cls, objective_cls = _classes(ob)
    validator = motion_validator_cls(si, cm)
    si.setMotionValidator(validator)
    si.setup()
    ss = og.SimpleSetup(si)
    objective = objective_cls(si, cm)
    ss.setOptimizationObjective(objective)
    start = si.allocState()
    start[0], start[1] = float(start_xy[0]), float(start_xy[1])
    goal = si.allocState()
    goal[0], goal[1] = float(goal_xy[0]), float(goal_xy[1])
    ss.setStartAndGoalStates(start, goal)
    t0 = time.perf_counter()
    if planner == "fmt":
        path_xy, raw_cost, status_text, batches = _solve_fmt_batches(og, si, ss, cm,
                                                                     float(time_budget))
    else:
        algo = getattr(og, OMPL_PLANNERS[planner])(si)
        if planner_range is not None and hasattr(algo, "setRange"):
            algo.setRange(float(planner_range))
        ss.setPlanner(algo)
        ss.setup()
        status = ss.solve(float(time_budget))
        status_text = str(status)
        del status, algo
        path_xy = _states(ss.getSolutionPath()) if ss.haveExactSolutionPath() else None
        raw_cost = path_cost(cm, path_xy) if path_xy is not None else math.nan
        batches = None
    kept_simplified = False
    if path_xy is not None and simplify and len(path_xy) > 2:
        if planner == "fmt":  # the kept batch's path, which the last batch may have replaced
            _set_solution(og, si, ss, path_xy)
        ss.simplifySolution(0.25 * float(time_budget))
        simple = _states(ss.getSolutionPath())
        if segments_free(cm, simple):
            simple_cost = path_cost(cm, simple)
            if simple_cost < raw_cost:
                path_xy = simple
                kept_simplified = True
    elapsed = time.perf_counter() - t0
    # (ob.PlannerData would give vertex counts, but with BIT* it keeps the space alive.)
    counts = {"state_checks": checks[0], "motion_checks": validator.calls,
              "cost_evaluations": objective.calls}
    # Release every OMPL object (and the Python subclasses they hold) before returning.
    ss.clear()
    del ss, objective, validator, si, space, bounds, start, goal
    if path_xy is None:
        hint = ""
        if planner == "fmt":
            sizes = ", ".join(str(b[0]) for b in batches)
            hint = f"; FMT* batches run: {sizes} samples; a larger time budget allows larger ones"
        raise NoPathError(
            f"{planner} found no exact solution from ({start_xy[0]:g}, {start_xy[1]:g}) to "
            f"({goal_xy[0]:g}, {goal_xy[1]:g}) m within {time_budget:g} s ({status_text}{hint})"
        )
    info = {
        "ompl_planner": OMPL_PLANNERS[planner],
        "time_budget_s": float(time_budget),
        "seed": int(seed),
        "seed_applied": seed_applied,
        "raw_cost": raw_cost,
        "simplified": kept_simplified,
        "solve_and_simplify_s": elapsed,
    }
    if batches is not None:
        info["fmt_batches"] = [{"samples": n, "seconds": t, "cost": c, "status": st}
                               for n, t, c, st in batches]
    info.update(counts)
    return path_xy, counts["motion_checks"], info


def _solve_fmt_batches(og, si, ss, cm, time_budget):
    """FMT* in doubling batches within ``time_budget`` s; ``(path_xy or None, cost, status,
    batches)``.

    FMT* is one batch of samples, not anytime: a batch too large for the machine (or the
    map) runs out of time with nothing, one too small gives a poor path or none. So batches of
    :data:`FMT_FIRST_BATCH`, twice that, … samples run while the time left is enough for the
    next one (predicted from the last, :data:`FMT_GROWTH_FACTOR` × its time), and the
    cheapest exact path of a finished batch is kept. While no batch has found a path and the
    doubled one would not fit, a batch of the same size is drawn again if
    :data:`FMT_REPEAT_FACTOR` × the last one's time fits. ``batches`` lists ``(samples, seconds,
    cost or None, OMPL's status)``.
    """
    t_end = time.perf_counter() + time_budget
    best, best_cost, status_text = None, math.inf, "no batch finished"
    batches = []
    n = FMT_FIRST_BATCH
    while True:
        left = max(t_end - time.perf_counter(), 1e-6)  # the first batch runs whatever is left
        ss.clear()
        algo = og.FMT(si)
        algo.setNumSamples(n)
        ss.setPlanner(algo)
        ss.setup()
        t = time.perf_counter()
        status = ss.solve(left)
        took = time.perf_counter() - t
        status_text = str(status)
        del status
        cost = None
        if ss.haveExactSolutionPath():
            path = _states(ss.getSolutionPath())
            cost = path_cost(cm, path)
            if cost < best_cost:
                best, best_cost = path, cost
        batches.append((n, took, cost, status_text))
        del algo
        left = t_end - time.perf_counter()
        if "Timeout" in status_text:
            break
        if FMT_GROWTH_FACTOR * took <= left:
            n *= 2
        elif best is None and FMT_REPEAT_FACTOR * took <= left:
            continue  # nothing yet and no time to double: a fresh draw of the same size
        else:
            break
    ss.clear()
    return best, best_cost, status_text, batches


def _set_solution(og, si, ss, path_xy):
    """Make ``path_xy`` (N, 2) [m] the problem's only solution path (for the simplifier)."""
    pdef = ss.getProblemDefinition()
    pdef.clearSolutionPaths()
    states = []
    for x, y in path_xy:
        st = si.allocState()
        st[0], st[1] = float(x), float(y)
        states.append(st)
    pdef.addSolutionPath(og.PathGeometric(si, states))


def motion_callbacks(cm: Costmap):
    """``(cost(x0, y0, x1, y1), is_free(x0, y0, x1, y1))``: the objective's and the motion
    validator's per-call work, as cheap as Python allows.

    The same cell walk (Amanatides–Woo) and the same arithmetic, in the same order, as
    :func:`~flowplan.costmap.segment_cost` (``strict=False``) and
    :func:`~flowplan.costmap.segment_is_free`, so the values are identical; but the per-cell
    tables (the field's ``a0, a_c, a_s`` and the lethal mask, flat) are bound once here, and
    a call builds no lists: each crossed cell is costed (or checked) as it is reached.
    """
    fast = cm._fast
    a0, ac, as_, lethal = fast.a0, fast.ac, fast.as_, fast.lethal
    rows, cols, gx0, gy0, r = fast.rows, fast.cols, fast.x0, fast.y0, fast.r
    floor, hypot, inf = math.floor, math.hypot, math.inf

    def walk(x0, y0, x1, y1, cost_mode):
        u0 = (x0 - gx0) / r
        v0 = (y0 - gy0) / r
        du = (x1 - gx0) / r - u0
        dv = (y1 - gy0) / r - v0
        norm = hypot(du, dv)
        if norm == 0.0:
            if cost_mode:
                return 0.0
            j, i = floor(u0), floor(v0)
            return 0 <= i < rows and 0 <= j < cols and not lethal[i * cols + j]
        length = norm * r
        ca, sa = du / norm, dv / norm
        j = floor(u0)
        i = floor(v0)
        if du > 0:
            sj, tx, dtx = 1, (j + 1 - u0) / du, 1.0 / du
        elif du < 0:
            sj, tx, dtx = -1, (j - u0) / du, -1.0 / du
        else:
            sj, tx, dtx = 0, inf, inf
        if dv > 0:
            si, ty, dty = 1, (i + 1 - v0) / dv, 1.0 / dv
        elif dv < 0:
            si, ty, dty = -1, (i - v0) / dv, -1.0 / dv
        else:
            si, ty, dty = 0, inf, inf
        total = 0.0
        t = 0.0
        while True:
            tn = tx if tx < ty else ty
            if tn > 1.0:
                tn = 1.0
            if tn > t:
                ln = (tn - t) * length
                inside = 0 <= i < rows and 0 <= j < cols
                if cost_mode:
                    if inside:
                        c = i * cols + j
                        m = a0[c] + ac[c] * ca + as_[c] * sa
                        total += ln * (m if m > 1.0 else 1.0)
                    else:
                        total += ln
                elif ln > 1e-9 and (not inside or lethal[i * cols + j]):
                    return False
            if tn >= 1.0:
                break
            if tx < ty:
                j += sj
                t = tx
                tx += dtx
            elif ty < tx:
                i += si
                t = ty
                ty += dty
            else:
                i += si
                j += sj
                t = tx
                tx += dtx
                ty += dty
        return total if cost_mode else True

    def cost(x0, y0, x1, y1):
        return walk(x0, y0, x1, y1, True)

    def is_free(x0, y0, x1, y1):
        return walk(x0, y0, x1, y1, False)

    return cost, is_free


_CLASSES: list = []


def _classes(ob):
    """The two OMPL subclasses, defined once per process (after the lazy ompl import)."""
    if _CLASSES:
        return _CLASSES
    hypot = math.hypot

    class FlowMotionValidator(ob.MotionValidator):
        """Exact motion check: every cell the segment crosses must be free."""

        def __init__(self, si, cm: Costmap):
            super().__init__(si)
            self._free = motion_callbacks(cm)[1]
            self.calls = 0

        def checkMotion(self, s1, s2):  # noqa: N802 - OMPL's name
            self.calls += 1
            return self._free(s1[0], s1[1], s2[0], s2[1])

    class FlowObjective(ob.PathLengthOptimizationObjective):
        """Asymmetric: the integral of the costmap's multiplier field along the motion.

        Derived from the path-length objective to inherit its admissible cost-to-go
        (distance to the goal) and its direct informed sampler: since ``m >= 1`` a state
        that can improve a solution of cost ``c`` lies within path length ``c``, inside the
        sampler's ellipse, so informed sampling stays exact for this objective.
        """

        def __init__(self, si, cm: Costmap):
            super().__init__(si)
            self._motion = motion_callbacks(cm)[0]
            self._cost = ob.Cost
            self.calls = 0

        def motionCost(self, s1, s2):  # noqa: N802
            self.calls += 1
            return self._cost(self._motion(s1[0], s1[1], s2[0], s2[1]))

        def motionCostHeuristic(self, s1, s2):  # noqa: N802
            return self._cost(hypot(s2[0] - s1[0], s2[1] - s1[1]))

        def isSymmetric(self):  # noqa: N802
            return False

    _CLASSES.extend([FlowMotionValidator, FlowObjective])
    return _CLASSES


def _states(path) -> np.ndarray:
    n = path.getStateCount()
    return np.array([[path.getState(k)[0], path.getState(k)[1]] for k in range(n)],
                    dtype=np.float64)


def segments_free(cm: Costmap, path_xy: np.ndarray) -> bool:
    """Whether every segment of ``path_xy`` is collision-free (exact cell walk)."""
    p = path_xy.tolist()
    return all(segment_is_free(cm, *a, *b) for a, b in zip(p[:-1], p[1:], strict=True))
