"""2-D ray casting against wall segments: distances, line of sight and the camera's field of view.

All functions are vectorised numpy over rays × segments (chunked where the product can be
large). Segments are ``(S, 2, 2)`` float arrays ``[[x0, y0], [x1, y1]]`` in metres, e.g. from
:meth:`egomod.maps.SiteGeometry.wall_segments` (or, for walls only without the furniture,
:func:`egomod.sim.render.walls_and_solids`).

Conventions
-----------
* A ray hits a segment where it crosses it at a distance ``t > 0``; the segment's end points
  count (with a relative tolerance of 1e-9, so that a ray through the shared corner of two
  segments cannot slip between them). A ray *parallel* to a segment never hits it (grazing
  along a wall is not a hit; the wall's end face, a segment of its own, is).
* A sight line from ``o`` to ``p`` is *blocked* when a segment crosses it strictly between the
  two (``0 < u < 1`` along the line, same end-point tolerance on the segment); a target lying
  exactly on a segment is therefore visible, a target behind one is not.
"""

from __future__ import annotations

import math

import numpy as np

from egomod.errors import InvalidArgumentError
from egomod.grid import GridSpec
from egomod.sim.camera import CameraConfig, yaw_from_pose

__all__ = ["cast_rays", "fov_mask", "line_of_sight"]

_S_TOL = 1e-9  # relative tolerance on the segment parameter s ∈ [0, 1]
_U_TOL = 1e-9  # relative tolerance on the sight-line parameter u ∈ (0, 1)
_CHUNK = 1 << 19  # elements per (rays × targets × segments) block


def _check_segments(segments) -> np.ndarray:
    s = np.asarray(segments, dtype=np.float64)
    if s.size == 0:
        return np.zeros((0, 2, 2))
    if s.ndim != 3 or s.shape[1:] != (2, 2):
        raise InvalidArgumentError(f"segments must be (S, 2, 2), got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise InvalidArgumentError("segments contain non-finite coordinates")
    return s


def _check_points(p, name: str) -> np.ndarray:
    a = np.asarray(p, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise InvalidArgumentError(f"{name} must be (N, 2), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidArgumentError(f"{name} contain non-finite coordinates")
    return a


def _check_range(max_range) -> float:
    r = float(max_range)
    if not (r > 0 and not math.isnan(r)):
        raise InvalidArgumentError(f"max_range must be > 0 m, got {max_range!r}")
    return r


# ====================================================================== core kernels
def _cast(
    ox: float, oy: float, dx: np.ndarray, dy: np.ndarray, p0: np.ndarray, e: np.ndarray,
    max_range: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hits of rays ``o + t·d`` (``d`` unit, (R,)) on segments ``p0 + s·e`` ((S, 2)).

    Returns ``(t (R,), index (R,))``: ``t = inf`` and ``index = -1`` where no segment is hit
    within ``max_range``. Ties go to the lowest segment index.
    """
    n_r = len(dx)
    if len(p0) == 0 or n_r == 0:
        return np.full(n_r, np.inf), np.full(n_r, -1, dtype=np.int64)
    qx = p0[:, 0] - ox  # (S,)
    qy = p0[:, 1] - oy
    ex, ey = e[:, 0], e[:, 1]
    # o + t d = p0 + s e  =>  t = (q × e) / (d × e),  s = (q × d) / (d × e)
    num_t = qx * ey - qy * ex  # (S,)
    den = dx[:, None] * ey - dy[:, None] * ex  # (R, S)
    num_s = qx * dy[:, None] - qy * dx[:, None]  # (R, S)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / den
        t = num_t * inv
        s = num_s * inv
    ok = (t > 0.0) & (t <= max_range) & (s >= -_S_TOL) & (s <= 1.0 + _S_TOL)
    t = np.where(ok, t, np.inf)
    idx = np.argmin(t, axis=1)
    dist = t[np.arange(n_r), idx]
    idx = np.where(np.isfinite(dist), idx, -1)
    return dist, idx


def _near_segments(
    ox: float, oy: float, p0: np.ndarray, e: np.ndarray, max_range: float,
    yaw: float | None = None, half_angle: float | None = None,
) -> np.ndarray:
    """Indices of the segments that can matter to rays from ``o`` within ``max_range``.

    Drops segments farther than ``max_range`` and, when ``yaw``/``half_angle`` are given
    (``half_angle < π/2``), segments lying wholly outside one edge of the view cone (a convex
    cone: no sight line inside it can reach them).
    """
    qx = p0[:, 0] - ox
    qy = p0[:, 1] - oy
    ee = e[:, 0] ** 2 + e[:, 1] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip(-(qx * e[:, 0] + qy * e[:, 1]) / ee, 0.0, 1.0)
    s = np.where(ee > 0, s, 0.0)
    cx = qx + s * e[:, 0]
    cy = qy + s * e[:, 1]
    keep = cx * cx + cy * cy <= max_range * max_range
    if yaw is not None and half_angle is not None:
        rx, ry = math.cos(yaw - half_angle), math.sin(yaw - half_angle)  # right edge
        lx, ly = math.cos(yaw + half_angle), math.sin(yaw + half_angle)  # left edge
        ax, ay = qx, qy
        bx, by = qx + e[:, 0], qy + e[:, 1]
        right_of_right = ((rx * ay - ry * ax) < 0) & ((rx * by - ry * bx) < 0)
        left_of_left = ((ax * ly - ay * lx) < 0) & ((bx * ly - by * lx) < 0)
        keep &= ~(right_of_right | left_of_left)
    return np.flatnonzero(keep)


# ====================================================================== public API
def cast_rays(origin, angles, segments, max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Distance along each ray to the first segment it hits.

    Parameters
    ----------
    origin
        ``(2,)`` ray origin ``(x, y)`` [m].
    angles
        ``(R,)`` ray directions [rad], counter-clockwise from +x.
    segments
        ``(S, 2, 2)`` segments [m].
    max_range
        Largest distance considered [m], > 0.

    Returns
    -------
    distance : numpy.ndarray
        ``(R,)`` float64 [m]: the distance to the first hit, ``max_range`` where nothing is hit
        within range.
    index : numpy.ndarray
        ``(R,)`` int64: the index of the segment hit, ``-1`` where none.
    """
    o = np.asarray(origin, dtype=np.float64)
    if o.shape != (2,) or not np.all(np.isfinite(o)):
        raise InvalidArgumentError(f"origin must be a finite (2,) point, got {origin!r}")
    a = np.asarray(angles, dtype=np.float64)
    if a.ndim != 1 or not np.all(np.isfinite(a)):
        raise InvalidArgumentError(f"angles must be a finite (R,) array, got shape {a.shape}")
    segs = _check_segments(segments)
    r = _check_range(max_range)
    p0 = segs[:, 0]
    e = segs[:, 1] - segs[:, 0]
    near = _near_segments(o[0], o[1], p0, e, r)
    dist, idx = _cast(o[0], o[1], np.cos(a), np.sin(a), p0[near], e[near], r)
    idx = np.where(idx >= 0, near[np.maximum(idx, 0)] if len(near) else -1, -1)
    return np.where(np.isfinite(dist), dist, r), idx.astype(np.int64)


def line_of_sight(origins, targets, segments) -> np.ndarray:
    """Whether the straight line from each origin to each target is free of segments.

    Parameters
    ----------
    origins
        ``(2,)`` one origin, or ``(M, 2)`` [m].
    targets
        ``(N, 2)`` [m].
    segments
        ``(S, 2, 2)`` [m].

    Returns
    -------
    numpy.ndarray
        bool, ``(N,)`` for one origin, ``(M, N)`` for several: True where no segment crosses
        the open sight line (see the module notes for touching cases).
    """
    o_in = np.asarray(origins, dtype=np.float64)
    single = o_in.ndim == 1
    o = _check_points(o_in[None] if single else o_in, "origins")
    t = _check_points(targets, "targets")
    segs = _check_segments(segments)
    m, n, ns = len(o), len(t), len(segs)
    free = np.ones((m, n), dtype=bool)
    if ns == 0 or n == 0 or m == 0:
        return free[0] if single else free
    p0 = segs[:, 0]
    ex = segs[:, 1, 0] - segs[:, 0, 0]  # (S,)
    ey = segs[:, 1, 1] - segs[:, 0, 1]
    qx = p0[None, :, 0] - o[:, 0:1]  # (M, S)
    qy = p0[None, :, 1] - o[:, 1:2]
    num_u = (qx * ey - qy * ex)[:, None, :]  # (M, 1, S)
    step = max(1, _CHUNK // max(1, m * ns))
    for k0 in range(0, n, step):
        k1 = min(n, k0 + step)
        dx = (t[None, k0:k1, 0] - o[:, 0:1])[..., None]  # (M, n, 1)
        dy = (t[None, k0:k1, 1] - o[:, 1:2])[..., None]
        den = dx * ey - dy * ex  # (M, n, S)
        num_s = qx[:, None, :] * dy - qy[:, None, :] * dx
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / den
            u = num_u * inv
            s = num_s * inv
        hit = (u > _U_TOL) & (u < 1.0 - _U_TOL) & (s >= -_S_TOL) & (s <= 1.0 + _S_TOL)
        free[:, k0:k1] = ~hit.any(axis=2)
    return free[0] if single else free


def fov_mask(grid: GridSpec, pose, camera: CameraConfig, segments) -> np.ndarray:
    """The grid cells the camera sees at a pose: the robot's local field of view.

    A cell is in view when its centre is within the horizontal FOV (``|bearing − yaw| <=
    hfov/2``), within ``camera.max_range_m`` (horizontal distance from the robot) and its
    sight line from the robot is not blocked by a segment. The near blind zone under the
    camera (rows below the image) is *not* removed; the cell holding the camera itself is in
    view when its centre coincides with it.

    Parameters
    ----------
    grid
        The grid (e.g. ``OccupancyMap.grid`` or a MoD's grid).
    pose
        ``(7,)`` robot pose (yaw-only).
    camera
        FOV and range.
    segments
        ``(S, 2, 2)`` occluding segments [m] (walls; low furniture usually does not block a
        camera at 1 m, so pass walls only if that is what you mean).

    Returns
    -------
    numpy.ndarray
        ``(rows, cols)`` bool.
    """
    if not isinstance(grid, GridSpec):
        raise InvalidArgumentError(f"grid must be a GridSpec, got {type(grid).__name__}")
    yaw = yaw_from_pose(pose)
    p = np.asarray(pose, dtype=np.float64)
    ox, oy = float(p[0]), float(p[1])
    segs = _check_segments(segments)
    r = camera.max_range_m
    half = camera.hfov_rad / 2.0

    X, Y = grid.cell_centers()  # (rows, cols) each
    dx = X - ox
    dy = Y - oy
    d2 = dx * dx + dy * dy
    bearing = np.arctan2(dy, dx) - yaw
    bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
    cand = (d2 <= r * r) & ((np.abs(bearing) <= half) | (d2 < 1e-18))
    mask = np.zeros(grid.shape, dtype=bool)
    ii, jj = np.nonzero(cand)
    if len(ii) == 0:
        return mask
    if len(segs):
        e = segs[:, 1] - segs[:, 0]
        near = _near_segments(ox, oy, segs[:, 0], e, r, yaw, half)
        targets = np.stack([X[ii, jj], Y[ii, jj]], axis=1)
        vis = line_of_sight(np.array([ox, oy]), targets, segs[near])
    else:
        vis = np.ones(len(ii), dtype=bool)
    mask[ii[vis], jj[vis]] = True
    return mask
