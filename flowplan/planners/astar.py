"""Grid A* on a :class:`~flowplan.costmap.Costmap`: 8-connected, admissible heuristic, optimal.

How it is fast
--------------
A* with a consistent heuristic ``h`` is exactly Dijkstra's algorithm on the *reduced* costs
``c'(u, v) = c(u, v) − h(u) + h(v) ≥ 0``: the reduced distance of a node is
``g(v) + h(v) − h(s)``, so settling nodes in order of reduced distance is settling them in
order of ``f = g + h``, and the nodes settled before the goal are those with ``f < C*``, the
A* set. This module therefore computes the reduced costs with numpy, in the costmap's fixed
8-slots-per-cell CSR layout (shifted slices, no gathers), and runs the compiled
:func:`scipy.sparse.csgraph.dijkstra` on them with a ``limit``: only nodes with reduced
distance ``<= limit`` are explored. The reduced distance of the goal, ``C* − h(s)``, is not
known in advance, so the limit starts at 10 % of ``h(s)`` and doubles until the goal is
reached (each try costs about twice the last, so the total stays within a small factor of
one search). Reachability is decided first from the costmap's connected components, so an
unreachable goal is reported without searching.

The heuristic is :meth:`~flowplan.costmap.Costmap.heuristic`: the octile distance raised by
ALT landmark bounds where the costmap has landmarks (maps up to
:data:`~flowplan.costmap.LANDMARK_MAX_CELLS` cells); a route via a landmark also bounds
``C*`` from above and so caps the limit.

Measured (benchmarks/RESULTS.md, 2-core machine): a pure-Python ``heapq`` A* with flat arrays
and lazy deletion runs at ~250k expansions/s, 3–5× faster than ``networkx.astar_path`` and
1.2 s across the 1.7 M-cell nav2 warehouse; this one is 7–12× faster than networkx on the
hospital and takes 0.39 s across the warehouse.

The path is rebuilt from Dijkstra's predecessors and its cost is re-summed with the original
edge costs (the reduced costs only order the search), so the cost is the plain sum of
:attr:`~flowplan.costmap.Costmap.edge_costs` along the moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csgraph

from flowplan.costmap import MOVE_DI, MOVE_DJ, Costmap
from flowplan.errors import NoPathError

__all__ = ["GridSearchResult", "astar_cells"]

_INITIAL_LIMIT_FRACTION = 0.1
_LIMIT_GROWTH = 2.0
"""First limit on the reduced goal distance, as a fraction of ``h(start)``."""


@dataclass(frozen=True)
class GridSearchResult:
    """What :func:`astar_cells` returns.

    Attributes
    ----------
    cells : ndarray of int64, (N, 2)
        ``(i, j)`` of every cell from start to goal (both included).
    cost : float
        Sum of the edge costs along the moves [m].
    expanded : int
        Nodes settled by the search, summed over the limit's tries.
    tries : int
        Number of Dijkstra runs (limit doublings + 1).
    """

    cells: np.ndarray
    cost: float
    expanded: int
    tries: int


def astar_cells(
    cm: Costmap, start: tuple[int, int], goal: tuple[int, int], *, landmarks: bool = True
) -> GridSearchResult:
    """The cheapest 8-connected move sequence from cell ``start`` to cell ``goal``.

    Both cells must be free (the caller validates them; see :func:`flowplan.plan`).

    Parameters
    ----------
    landmarks
        Use the ALT landmark bounds in the heuristic (and their upper bound on the cost to
        cap the search limit) where the costmap has them; False: the octile heuristic only.

    Raises
    ------
    NoPathError
        When ``goal`` is not reachable from ``start`` (naming both cells).
    """
    rows, cols = cm.shape
    s = start[0] * cols + start[1]
    t = goal[0] * cols + goal[1]
    comp = cm.components.ravel()
    if comp[s] == 0 or comp[s] != comp[t]:
        raise NoPathError(
            f"no path from cell {tuple(start)} to cell {tuple(goal)}: they are not connected "
            "through free cells"
        )
    if s == t:
        return GridSearchResult(np.array([start], dtype=np.int64), 0.0, 1, 0)
    h = cm.heuristic(goal, start=start, landmarks=landmarks)
    graph = _reduced_graph(cm, h)
    h = h.ravel()
    # Any route via a landmark bounds the cost from above: a limit that surely suffices.
    cap = math.inf
    lm = cm.landmarks if landmarks else None
    if lm is not None:
        ok = np.isfinite(lm.from_landmark[:, t]) & np.isfinite(lm.to_landmark[:, s])
        if np.any(ok):
            upper = float(np.min(lm.to_landmark[ok, s] + lm.from_landmark[ok, t]))
            cap = upper - h[s] + 1e-9 * max(1.0, upper)
    limit = min(cap, max(_INITIAL_LIMIT_FRACTION * h[s], 4.0 * cm.grid.resolution))
    expanded = 0
    tries = 0
    while True:
        tries += 1
        dist, pred = csgraph.dijkstra(
            graph, directed=True, indices=s, return_predecessors=True, limit=limit
        )
        expanded += int(np.count_nonzero(np.isfinite(dist)))
        if np.isfinite(dist[t]):
            break
        if limit == math.inf:  # cannot happen for a goal in the start's component
            raise NoPathError(f"no path from cell {tuple(start)} to cell {tuple(goal)}")
        # The goal is reachable, so the landmark cap (an upper bound) suffices; should
        # rounding ever make it a hair too small, the try after it has no limit at all.
        limit = math.inf if limit >= cap else min(cap, _LIMIT_GROWTH * limit)
    path = [t]
    node = t
    while node != s:
        node = int(pred[node])
        path.append(node)
    flat = np.array(path[::-1], dtype=np.int64)
    cells = np.stack(np.divmod(flat, cols), axis=1)
    # Re-sum with the original costs along the moves (in order, start -> goal).
    moves = _moves_of(cells)
    cost = float(np.sum(cm.edge_costs[cells[:-1, 0], cells[:-1, 1], moves]))
    return GridSearchResult(cells=cells, cost=cost, expanded=expanded, tries=tries)


# Move index of a step (di, dj), looked up at (di + 1) * 3 + (dj + 1); -1: not a move.
_MOVE_LUT = np.full(9, -1, dtype=np.int64)
for _k, (_di, _dj) in enumerate(zip(MOVE_DI.tolist(), MOVE_DJ.tolist(), strict=True)):
    _MOVE_LUT[(_di + 1) * 3 + (_dj + 1)] = _k


def _moves_of(cells: np.ndarray) -> np.ndarray:
    """Move index ``k`` of each step of a cell sequence (N, 2) → (N − 1,)."""
    d = np.diff(cells, axis=0)
    return _MOVE_LUT[(d[:, 0] + 1) * 3 + (d[:, 1] + 1)]


def _reduced_graph(cm: Costmap, h: np.ndarray):
    """The CSR of reduced costs ``c(u, k) + h(v) − h(u)`` in the costmap's 8-slot layout.

    ``h`` is ``(rows, cols)``. The differences ``h(v) − h(u)`` are shifted slices of ``h``
    (edge-padded; the padding only feeds slots whose cost is ``inf``). Reduced costs are
    ``>= 0`` by consistency; rounding can leave ``-1e-13``, clipped away.
    """
    from scipy import sparse

    rows, cols = cm.shape
    hp = np.empty((rows + 2, cols + 2))
    hp[1:-1, 1:-1] = h
    hp[0, 1:-1], hp[-1, 1:-1] = h[0], h[-1]
    hp[:, 0], hp[:, -1] = hp[:, 1], hp[:, -2]
    rc = np.empty((rows, cols, 8))
    for k in range(8):
        a, b = int(MOVE_DI[k]), int(MOVE_DJ[k])
        np.subtract(hp[1 + a:rows + 1 + a, 1 + b:cols + 1 + b], h, out=rc[..., k])
    np.add(rc, cm.edge_costs, out=rc)
    np.maximum(rc, 0.0, out=rc)
    indptr, indices = cm._slots
    n = rows * cols
    return sparse.csr_matrix((rc.ravel(), indices, indptr), shape=(n, n))
