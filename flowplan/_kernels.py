"""Compiled kernels: the grid A* search and the flow layer's disk inflation.

Both live in the C extension :mod:`flowplan._gridsearch` (``flowplan/_gridsearch.c``), which
``pip install`` compiles from the source with the machine's C compiler (``setup.py``,
``ext_modules``). This module loads it and gives the Python side its
arguments' shapes and dtypes; a checkout whose extension was not built gets one line saying
how to build it instead of an ``ImportError`` deep in a query.

Why C rather than numba (the first implementation): numba's import and the load of its cached
kernels took ~0.8 s of every fresh process (cProfile of a cold ``flowplan plan``), more than
the whole 1 s budget of a cold start, and its kernels had to be compiled once per machine
(6.6 s measured). The extension imports in ~1 ms, its search is faster (a radix-heap open
list, see the C file; docs/flowplan.md has the figures), and it needs no dependency beyond a
C compiler at install time.
"""

from __future__ import annotations

import importlib

import numpy as np

from flowplan.errors import FlowPlanError

__all__ = ["Workspace", "inflate_disk", "load"]


class KernelsNotBuiltError(FlowPlanError, ImportError):
    """The C extension ``flowplan._gridsearch`` is missing (a checkout never installed)."""


def load():
    """The extension module :mod:`flowplan._gridsearch`.

    Raises
    ------
    KernelsNotBuiltError
        When it was not compiled (one line: how to build it).
    """
    try:
        _gridsearch = importlib.import_module("flowplan._gridsearch")
    except ImportError as exc:
        raise KernelsNotBuiltError(
            "flowplan's compiled A* (flowplan._gridsearch, from flowplan/_gridsearch.c) is not "
            f"built ({exc}); install the checkout with `pip install -e .`, which compiles it"
        ) from None
    return _gridsearch


def Workspace(edge_costs: np.ndarray, rows: int, cols: int, resolution: float, hscale: float,
              mdi, mdj):
    """A :class:`flowplan._gridsearch.Workspace`: the reusable A* state of one grid.

    Parameters
    ----------
    edge_costs : ndarray of float64, (rows·cols·8,)
        C-contiguous edge costs [m], slot ``k`` of cell ``u`` = the move ``(mdi[k], mdj[k])``
        (``inf``: no move). Referenced, not copied: it must not change while the workspace
        lives.
    rows, cols : int
        Grid shape [cells].
    resolution : float
        Cell size [m].
    hscale : float
        Multiplier of the octile heuristic (the costmap's smallest multiplier, ``>= 1``).
    mdi, mdj : sequence of 8 int
        The moves' row and column steps.

    The workspace's ``search(s, t, fwd, back, nactive)`` returns ``(cost [m], settled,
    path)``; ``path`` is a bytearray of int64 ``(i, j)`` pairs, start to goal.
    """
    return load().Workspace(edge_costs, int(rows), int(cols), float(resolution), float(hscale),
                            [int(x) for x in mdi], [int(x) for x in mdj])


def inflate_disk(strength: np.ndarray, radius2: float, n: int) -> np.ndarray:
    """Index of the cell each cell takes its flow field from: the strongest within the disk.

    ``strength`` (rows, cols) float64 ``>= 0``; the disk holds the offsets ``(di, dj)`` with
    ``di² + dj² <= radius2`` and ``|di|, |dj| <= n``. A cell keeps its own field unless some
    cell in its disk is strictly stronger; then it takes the first strongest in ``(di, dj)``
    lexicographic order. Computed row offset by row offset with a sliding-window maximum, so
    the work is ``O(rows·cols·(2n + 1))`` instead of ``O(rows·cols·n²)``.

    Returns the flat source index (rows, cols) int64.
    """
    strength = np.ascontiguousarray(strength, dtype=np.float64)
    out = np.empty(strength.shape, np.int64)
    load().inflate_disk(strength, float(radius2), int(n), out)
    return out
