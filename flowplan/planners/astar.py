"""Grid A* on a :class:`~flowplan.costmap.Costmap`: 8-connected, admissible heuristic, optimal.

How it is fast
--------------
A compiled (C, ``flowplan/_gridsearch.c`` via :mod:`flowplan._kernels`) goal-directed A*
on the costmap's own edge costs (:attr:`~flowplan.costmap.Costmap.edge_costs`, 8 slots per
cell, ``inf`` = no move):

* an open list of ``(f, g, cell)`` with lazy deletion, ordered by ``f = g + h`` and, on
  equal ``f``, by the *larger* ``g`` (deeper nodes first: fewer nodes on plateaus): a radix
  heap on ``f`` quantised to ``1e-13·h(start)`` (the keys of a consistent heuristic never
  decrease), its lowest bucket sorted by ``g``;
* the search stops when the goal is popped;
* the heuristic is evaluated only on the cells the search touches: the octile distance times
  the costmap's smallest multiplier (``m_min ≥ 1``; every move costs at least
  ``length · m_min``, so this stays admissible and consistent), raised by the ALT landmark
  bounds where the costmap has landmarks (maps up to
  :data:`~flowplan.costmap.LANDMARK_MAX_CELLS` cells; the 3 best for the query's start);
* the per-cell arrays (g, h, parent, a generation stamp) live in a :class:`GridAStar`
  workspace kept per costmap and reused by every query: a cell's entries count only where its
  stamp is this query's, so no query initialises the whole map.

So a query costs time in proportion to the cells it settles, with no whole-map term.
Unreachable goals are rejected from the costmap's connected components before searching.
The returned cost is ``g(goal)``: the sum of the edge costs along the path, in path order.

The previous implementation (reduced costs over the whole map + a limited
:func:`scipy.sparse.csgraph.dijkstra`) is kept as :func:`scipy_astar_cells`, the reference of
the tests and the benchmark only.
"""

from __future__ import annotations

import math
import threading
import weakref
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csgraph

from flowplan._kernels import Workspace
from flowplan.costmap import ACTIVE_LANDMARKS, MOVE_DI, MOVE_DJ, Costmap
from flowplan.errors import NoPathError

__all__ = ["GridAStar", "GridSearchResult", "astar_cells", "planner_for", "scipy_astar_cells"]

_INITIAL_LIMIT_FRACTION = 0.1
_LIMIT_GROWTH = 2.0
"""First limit on the reduced goal distance, as a fraction of ``h(start)`` (reference only)."""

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
        Nodes settled (popped and closed) by the search.
    tries : int
        Searches run: 1 (0 for ``start == goal``); the scipy reference counts its limit tries.
    """

    cells: np.ndarray
    cost: float
    expanded: int
    tries: int


def _flat_endpoints(comp: np.ndarray, cols: int, start, goal) -> tuple[int, int]:
    """Flat indices of cells ``start`` and ``goal``; :class:`NoPathError` (naming both) unless
    they lie in one connected component of free cells (``comp``, flat, 0 = not free)."""
    s = int(start[0]) * cols + int(start[1])
    t = int(goal[0]) * cols + int(goal[1])
    if comp[s] == 0 or comp[s] != comp[t]:
        raise NoPathError(
            f"no path from cell {tuple(start)} to cell {tuple(goal)}: they are not connected "
            "through free cells"
        )
    return s, t


class GridAStar:
    """A* on one costmap, with a workspace reused by every query.

    Holds 28 bytes per cell (stamp int32; g, h float64 and parent int32, padded to 24) plus
    an open list that grows with the largest search so far, all in C. Queries on one instance
    are serialised by a lock (the workspace is shared), so it may be used from several
    threads; the search itself runs without the GIL.

    Parameters
    ----------
    cm
        The costmap; its :attr:`~flowplan.costmap.Costmap.edge_costs` are read once here.
    """

    def __init__(self, cm: Costmap):
        rows, cols = cm.shape
        self.cm = cm
        # kept referenced here: the C workspace reads this buffer in every query
        self._ec = np.ascontiguousarray(cm.edge_costs, dtype=np.float64).reshape(-1)
        # The smallest multiplier over every heading: min(a0 - |(a_c, a_s)|), at least 1;
        # above 1 shaved by 1e-14 so that rounding never makes the heuristic overestimate.
        m = cm.min_multiplier
        self._hscale = 1.0 if m <= 1.0 else m * (1.0 - 1e-14)
        self._ws = Workspace(self._ec, rows, cols, float(cm.grid.resolution), self._hscale,
                             MOVE_DI, MOVE_DJ)
        self._lock = threading.Lock()
        self._no_lm = np.zeros((0, 1)), np.zeros((0, 1))
        self._comp = cm.components.reshape(-1)
        self._cols = cols

    def _run(self, s: int, t: int, fwd, back):
        """``(cost, settled, path (L, 2) int64)`` of the compiled search from flat ``s`` to
        ``t``; ``fwd``/``back`` the landmark tables, (L, n) float64 (L = 0: none)."""
        with self._lock:
            cost, expanded, path = self._ws.search(s, t, fwd, back, ACTIVE_LANDMARKS)
        return cost, expanded, np.frombuffer(path, np.int64).reshape(-1, 2)

    def search(self, start: tuple[int, int], goal: tuple[int, int], *,
               landmarks: bool = True) -> GridSearchResult:
        """The cheapest move sequence from cell ``start`` to cell ``goal`` (see
        :func:`astar_cells`)."""
        s, t = _flat_endpoints(self._comp, self._cols, start, goal)
        if s == t:
            return GridSearchResult(np.array([start], dtype=np.int64), 0.0, 1, 0)
        lm = self.cm.landmarks if landmarks else None
        tables = self._no_lm if lm is None else (lm.from_landmark, lm.to_landmark)
        cost, expanded, cells = self._run(s, t, *tables)
        if not math.isfinite(cost):  # cannot happen for a goal in the start's component
            raise NoPathError(f"no path from cell {tuple(start)} to cell {tuple(goal)}")
        return GridSearchResult(cells=cells, cost=float(cost), expanded=int(expanded), tries=1)


_PLANNERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_PLANNERS_LOCK = threading.Lock()


def planner_for(cm: Costmap) -> GridAStar:
    """The :class:`GridAStar` of ``cm``, created on first use and kept while ``cm`` lives."""
    p = _PLANNERS.get(cm)
    if p is None:
        with _PLANNERS_LOCK:
            p = _PLANNERS.get(cm)
            if p is None:
                p = _PLANNERS[cm] = GridAStar(cm)
    return p


def astar_cells(
    cm: Costmap, start: tuple[int, int], goal: tuple[int, int], *, landmarks: bool = True
) -> GridSearchResult:
    """The cheapest 8-connected move sequence from cell ``start`` to cell ``goal``.

    Both cells must be free (the caller validates them; see :func:`flowplan.plan`). Runs on
    the costmap's :func:`planner_for` workspace.

    Parameters
    ----------
    landmarks
        Use the ALT landmark bounds in the heuristic where the costmap has them; False: the
        octile heuristic (times the smallest multiplier) only.

    Raises
    ------
    NoPathError
        When ``goal`` is not reachable from ``start`` (naming both cells).
    """
    return planner_for(cm).search(start, goal, landmarks=landmarks)


def scipy_astar_cells(
    cm: Costmap, start: tuple[int, int], goal: tuple[int, int], *, landmarks: bool = True
) -> GridSearchResult:
    """The former implementation, kept as the tests' and the benchmark's reference.

    A* as Dijkstra on reduced costs: :func:`scipy.sparse.csgraph.dijkstra` with a limit that
    doubles until the goal is reached, on the whole map's reduced-cost CSR (rebuilt per query).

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
    cols = cm.shape[1]
    s, t = _flat_endpoints(cm.components.ravel(), cols, start, goal)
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
