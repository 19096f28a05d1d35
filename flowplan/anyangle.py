"""Any-angle routes: line-of-sight shortcuts of a grid path that never raise its flow cost.

An 8-connected A* path turns only at multiples of 45°, so in open space it is 2.5–8 % longer
than the straight line it approximates. :func:`shortcut_path` replaces runs of its waypoints by
straight segments when

* the segment is **clear**: it enters no lethal cell of the costmap (obstacles, unknown space
  and the inflation zone, :attr:`~flowplan.costmap.Costmap.lethal`), and neither do its two
  copies shifted sideways by 1e-6 of a cell, so that, like A*'s no-corner-cutting rule, it
  never slips between two lethal cells that touch at a corner; and
* it is **not dearer**: its cost by the project's one integrator
  (:func:`~flowplan.costmap.segment_cost`, the exact integral of the flow field) is at most
  the cost of the waypoints it replaces.

So the result's :func:`~flowplan.costmap.path_cost` is never above the grid path's, up to
float rounding (1e-12 relative; checked once more at the end, the grid path is returned
otherwise), and its
length never above the grid path's either (a straight segment is the shortest way between its
ends).

Search per anchor waypoint: the farthest waypoint in sight is found by galloping then bisecting
(sight along a grid path is nearly monotone), and the first of the candidates ``j_far,
i + (j_far − i)/2, …`` that is not dearer is taken; three passes, anchored alternately at
the start, the goal and the start. Each check walks the cells the
segment crosses, so the work is about ``waypoints · log(waypoints) · segment cells``.
"""

from __future__ import annotations

import math

import numpy as np

from flowplan.costmap import Costmap, _as_path, path_cost, segment_cost, segment_is_free

__all__ = ["shortcut_path"]

_SIDE = 1e-6
"""Sideways shift of the two extra clearance checks, in cells."""
_ROUND = 1e-12
"""Relative slack of the cost comparisons: the same integral summed in another order differs
by rounding (~1e-16 per cell), which must not veto a merge of equal cost."""


def _collinear_compress(p: np.ndarray) -> np.ndarray:
    """Drop waypoints in the middle of straight runs (same heading in and out)."""
    if len(p) <= 2:
        return p
    d = np.diff(p, axis=0)
    n = np.hypot(d[:, 0], d[:, 1])
    keep_seg = n > 0
    p = np.concatenate([p[:1], p[1:][keep_seg]])
    if len(p) <= 2:
        return p
    d = np.diff(p, axis=0)
    cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
    dot = d[:-1, 0] * d[1:, 0] + d[:-1, 1] * d[1:, 1]
    scale = np.hypot(d[:-1, 0], d[:-1, 1]) * np.hypot(d[1:, 0], d[1:, 1])
    turn = (np.abs(cross) > 1e-12 * scale) | (dot <= 0)
    return np.concatenate([p[:1], p[1:-1][turn], p[-1:]])


def _clear(cm: Costmap, a, b) -> bool:
    if not segment_is_free(cm, a[0], a[1], b[0], b[1]):
        return False
    dx, dy = b[0] - a[0], b[1] - a[1]
    norm = math.hypot(dx, dy)
    if norm == 0.0:
        return True
    s = _SIDE * cm.grid.resolution / norm
    ox, oy = -dy * s, dx * s
    return (segment_is_free(cm, a[0] + ox, a[1] + oy, b[0] + ox, b[1] + oy)
            and segment_is_free(cm, a[0] - ox, a[1] - oy, b[0] - ox, b[1] - oy))


def _shortcut_pass(cm: Costmap, n: int, ends, sub) -> list[int]:
    """One greedy pass over waypoints ``0..n-1`` anchored at index 0; the kept indices.

    ``ends(i, j)`` (``i < j``) gives the candidate segment's endpoints in the direction of
    travel, ``sub(i, j)`` the cost of the waypoints it would replace.
    """
    out = [0]
    i = 0
    while i < n - 1:
        # gallop, then bisect, to the farthest waypoint in sight
        lo, step = i + 1, 1
        while lo + step < n and _clear(cm, *ends(i, lo + step)):
            lo += step
            step *= 2
        hi = min(lo + step, n)  # not in sight (or past the end)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if _clear(cm, *ends(i, mid)):
                lo = mid
            else:
                hi = mid
        j = lo
        while j > i + 1:
            a, b = ends(i, j)
            if segment_cost(cm, *a, *b) <= sub(i, j) * (1.0 + _ROUND):
                break
            j = i + 1 + (j - i - 1) // 2
        out.append(j)
        i = j
    return out


def _one_pass(cm: Costmap, pts: list, prefix: list) -> list:
    """:func:`_shortcut_pass` anchored at the start."""
    keep = _shortcut_pass(cm, len(pts), lambda i, j: (pts[i], pts[j]),
                          lambda i, j: prefix[j] - prefix[i])
    return [pts[k] for k in keep]


def _one_pass_backward(cm: Costmap, rev: list) -> list:
    """:func:`_shortcut_pass` anchored at the goal: ``rev`` is the path reversed; each
    candidate segment ``rev[j] → rev[i]`` is costed in the direction of travel."""
    n = len(rev)
    prefix_fwd = _prefix_costs(cm, rev[::-1])
    keep = _shortcut_pass(cm, n, lambda i, j: (rev[j], rev[i]),
                          lambda i, j: prefix_fwd[n - 1 - i] - prefix_fwd[n - 1 - j])
    return [rev[k] for k in keep]


def _prefix_costs(cm: Costmap, pts: list) -> list:
    acc = [0.0]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        acc.append(acc[-1] + segment_cost(cm, *a, *b))
    return acc


def shortcut_path(cm: Costmap, path_xy, *, passes: int = 3) -> np.ndarray:
    """The any-angle version of the polyline ``path_xy`` (N, 2) [m] on ``cm``.

    Returns a new ``(M, 2)`` float64 array with the same first and last point, ``M <= N``,
    whose :func:`~flowplan.costmap.path_cost` and length are at most those of ``path_xy``,
    and which stays clear of ``cm.lethal`` (see the module docstring). A path that is not
    clear to begin with is returned unchanged (compressed).
    """
    p = _as_path(path_xy)
    base = _collinear_compress(p)
    if len(base) <= 2:
        return base.copy()
    pts = [tuple(map(float, q)) for q in base]
    for k in range(max(1, int(passes))):
        # alternate the anchor's side: greedy string pulling from one end leaves kinks near
        # the other; a backward pass (anchored at the goal, costs still in travel direction)
        # removes most of them
        if k % 2:
            rev = pts[::-1]
            new = _one_pass_backward(cm, rev)[::-1]
        else:
            new = _one_pass(cm, pts, _prefix_costs(cm, pts))
        if len(new) == len(pts) and k:
            break
        pts = new
    out = np.array(pts, dtype=np.float64)
    if path_cost(cm, out) > path_cost(cm, p) * (1.0 + _ROUND):  # never a dearer path
        return p.copy()
    return out
