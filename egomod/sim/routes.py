"""Predefined robot routes (``maps/<site>/routes.yaml``) and driving along them.

A route is a polyline of waypoints in the world frame; the robot drives it at constant speed
with its camera looking along the current segment, turning smoothly at corners. The dataset
records egocentric clips along these routes (paper §V-C: "a mobile robot explores the
environment along predefined trajectories").

``routes.yaml``::

    routes:
      - name: corridor                       # unique
        description: "west-east along the corridor"
        closed: false                        # default false; true joins last -> first
        waypoints: [[0.6, 1.35], B, [13.4, 1.35]]   # [x, y] in metres or a place name

Place names resolve against the site's ``places.yaml`` (next to ``routes.yaml``, or the
``places`` given to :func:`load_routes`). Every key is checked; unknown keys, duplicate names,
repeated consecutive waypoints and (with a geometry) segments that leave the walkable floor
are :class:`~egomod.errors.ConfigError` naming the file, the route and the field or segment.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from egomod.config import safe_load_unique
from egomod.errors import ConfigError, InvalidArgumentError
from egomod.io import one_line
from egomod.sim.camera import pose_from_xy_yaw

__all__ = ["ROUTES_FILE", "Route", "check_route", "drive", "load_routes"]

ROUTES_FILE = "routes.yaml"
"""Name of a site's route file."""

_ROUTE_KEYS = {"name", "description", "closed", "waypoints"}


@dataclass(frozen=True)
class Route:
    """A robot route: a polyline of waypoints [m] in the world frame.

    Parameters
    ----------
    name
        Unique name within the site.
    waypoints
        ``((x, y), ...)`` at least two points, no two consecutive ones equal (nor the last
        and the first of a closed route).
    closed
        Whether the route returns from the last waypoint to the first (a loop).
    description
        Free text.

    Raises
    ------
    InvalidArgumentError
        For fewer than two waypoints, non-finite coordinates or a zero-length segment.
    """

    name: str
    waypoints: tuple[tuple[float, float], ...]
    closed: bool = False
    description: str = ""

    def __post_init__(self) -> None:
        try:
            pts = np.asarray(self.waypoints, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidArgumentError(
                f"route {self.name!r}: waypoints must be (x, y) pairs, got {self.waypoints!r}"
            ) from None
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise InvalidArgumentError(
                f"route {self.name!r}: needs at least two (x, y) waypoints, got shape {pts.shape}"
            )
        if not np.all(np.isfinite(pts)):
            raise InvalidArgumentError(f"route {self.name!r}: waypoints must be finite")
        object.__setattr__(self, "waypoints", tuple((float(x), float(y)) for x, y in pts))
        object.__setattr__(self, "closed", bool(self.closed))
        for k, (a, b) in enumerate(self.segments()):
            if a == b:
                raise InvalidArgumentError(
                    f"route {self.name!r}: segment {k} has zero length (waypoint {list(a)} "
                    "repeated)"
                )

    def segments(self) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        """The straight legs ``(start, end)``, including last → first for a closed route."""
        w = self.waypoints
        segs = list(zip(w[:-1], w[1:], strict=True))
        if self.closed:
            segs.append((w[-1], w[0]))
        return segs

    @property
    def length_m(self) -> float:
        """Length of the polyline [m] (with the closing leg for a closed route)."""
        return float(sum(math.dist(a, b) for a, b in self.segments()))

    def to_dict(self) -> dict[str, Any]:
        """A YAML-able dict (waypoints as ``[x, y]`` lists)."""
        return {"name": self.name, "description": self.description, "closed": self.closed,
                "waypoints": [list(p) for p in self.waypoints]}


# ====================================================================== loading
def _place_xy(places: Mapping[str, Any]) -> dict[str, tuple[float, float]]:
    out = {}
    for name, p in places.items():
        if hasattr(p, "x") and hasattr(p, "y"):
            out[str(name)] = (float(p.x), float(p.y))
        else:
            x, y = p
            out[str(name)] = (float(x), float(y))
    return out


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def load_routes(
    path: str | os.PathLike,
    geometry=None,
    *,
    places: Mapping[str, Any] | None = None,
    clearance_m: float = 0.0,
) -> dict[str, Route]:
    """Load a ``routes.yaml``.

    Parameters
    ----------
    path
        The routes file.
    geometry
        Optional :class:`~egomod.maps.SiteGeometry`; when given, every segment must lie in its
        walkable floor (see :func:`check_route`).
    places
        ``{name: Place or (x, y)}`` for place-name waypoints; default: the ``places.yaml``
        next to ``path`` if there is one.
    clearance_m
        With a geometry: the least distance [m] every segment must keep from walls and
        furniture.

    Returns
    -------
    dict[str, Route]
        In file order.

    Raises
    ------
    ConfigError
        Naming the file and the route for an unknown key, a missing ``name``/``waypoints``, a
        duplicate name, an unknown place, a malformed waypoint, a zero-length segment, or a
        segment that leaves the walkable floor.
    """
    path = Path(path)
    try:
        doc = safe_load_unique(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"routes file {path} does not exist") from None
    except OSError as e:
        raise ConfigError(f"cannot read routes file {path}: {e}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {one_line(e)}") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: a routes file must be a mapping with key 'routes'")
    unknown = sorted(str(k) for k in doc if k != "routes")
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {unknown} (allowed: ['routes'])")
    items = doc.get("routes")
    if not isinstance(items, list) or not items:
        raise ConfigError(f"{path}: key 'routes' must be a non-empty list of routes")

    if places is None:
        pfile = path.parent / "places.yaml"
        if pfile.is_file():
            from egomod.maps import load_places

            places = load_places(pfile)
        else:
            places = {}
    pxy = _place_xy(places)

    routes: dict[str, Route] = {}
    for k, item in enumerate(items):
        where = f"{path}: routes[{k}]"
        if not isinstance(item, dict):
            raise ConfigError(f"{where}: a route must be a mapping, got {item!r}")
        name = item.get("name")
        if not isinstance(name, str) or not name.strip():
            raise ConfigError(f"{where}: key 'name' must be a non-empty string, got {name!r}")
        where = f"{path}: route {name!r}"
        bad = sorted(str(key) for key in item if key not in _ROUTE_KEYS)
        if bad:
            raise ConfigError(f"{where}: unknown key(s) {bad} (allowed: {sorted(_ROUTE_KEYS)})")
        if name in routes:
            raise ConfigError(f"{where}: duplicate route name")
        closed = item.get("closed", False)
        if not isinstance(closed, bool):
            raise ConfigError(f"{where}: key 'closed' must be true or false, got {closed!r}")
        desc = item.get("description", "") or ""
        if not isinstance(desc, str):
            raise ConfigError(f"{where}: key 'description' must be text, got {desc!r}")
        raw = item.get("waypoints")
        if not isinstance(raw, list) or len(raw) < 2:
            raise ConfigError(f"{where}: key 'waypoints' must be a list of >= 2 points")
        pts = []
        for m, w in enumerate(raw):
            if isinstance(w, str):
                if w not in pxy:
                    raise ConfigError(
                        f"{where}: waypoints[{m}] is the unknown place {w!r}; known places: "
                        f"{', '.join(sorted(pxy)) or '(none)'}"
                    )
                pts.append(pxy[w])
            elif isinstance(w, list) and len(w) == 2 and all(_is_number(v) for v in w):
                pts.append((float(w[0]), float(w[1])))
            else:
                raise ConfigError(
                    f"{where}: waypoints[{m}] must be [x, y] (metres) or a place name, got {w!r}"
                )
        try:
            route = Route(name=name, waypoints=tuple(pts), closed=closed, description=desc)
        except InvalidArgumentError as e:
            raise ConfigError(f"{path}: {e}") from None
        if geometry is not None:
            check_route(route, geometry, clearance_m=clearance_m, source=path)
        routes[name] = route
    return routes


def check_route(route: Route, geometry, *, clearance_m: float = 0.0,
                source: str | os.PathLike | None = None) -> None:
    """Check that every segment of ``route`` lies in ``geometry.walkable``.

    Parameters
    ----------
    route
        The route.
    geometry
        Anything with a shapely ``walkable`` area (a :class:`~egomod.maps.SiteGeometry`; its
        ``walls`` and ``furniture`` are used to name what a bad segment hits).
    clearance_m
        The least distance [m] to keep from the floor's boundary (0: touching is allowed).
    source
        File to name in the message.

    Raises
    ------
    ConfigError
        Naming the route, the segment index, its end points and what it runs into.
    """
    import shapely

    if not (clearance_m >= 0 and math.isfinite(clearance_m)):
        raise InvalidArgumentError(f"clearance_m must be >= 0 m, got {clearance_m!r}")
    area = geometry.walkable
    if clearance_m > 0:
        area = area.buffer(-clearance_m)
    segs = route.segments()
    lines = shapely.linestrings([[a, b] for a, b in segs])
    ok = shapely.covers(area, lines)
    if np.all(ok):
        return
    k = int(np.flatnonzero(~ok)[0])
    a, b = segs[k]
    line = lines[k]
    what = "leaves the walkable floor"
    for w in getattr(geometry, "walls", ()):
        if line.intersects(w.polygon):
            what = f"passes through a wall (group {w.group!r})"
            break
    else:
        for f in getattr(geometry, "furniture", ()):
            if line.intersects(f.polygon):
                what = f"passes through furniture {f.name!r} ({f.kind})"
                break
        else:
            outline = getattr(geometry, "outline", None)
            if outline is not None and not outline.covers(line):
                what = "leaves the building outline"
            elif clearance_m > 0:
                what = f"comes closer than {clearance_m} m to a wall or obstacle"
    src = f"{source}: " if source is not None else ""
    raise ConfigError(
        f"{src}route {route.name!r} segment {k} ({list(a)} -> {list(b)}) {what}"
    )


# ====================================================================== driving
def _smoothstep(u: np.ndarray) -> np.ndarray:
    return u * u * (3.0 - 2.0 * u)


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def drive(
    route: Route,
    *,
    speed: float = 0.8,
    dt: float = 0.1,
    loop: bool = True,
    start_offset_m: float = 0.0,
    duration_s: float | None = None,
    turn_blend_m: float = 0.4,
) -> tuple[np.ndarray, np.ndarray]:
    """Poses of the robot driving ``route`` at constant speed, sampled every ``dt``.

    The position moves along the polyline at ``speed``: sample ``k`` is ``start_offset_m +
    k·speed·dt`` metres along it (so consecutive samples on one segment are exactly
    ``speed·dt`` apart). The heading is the current segment's direction, blended over
    ``turn_blend_m`` before and after each corner (a smoothstep in arc length, the shorter
    way round; a U-turn turns left) so the camera does not snap; z is 0.

    Parameters
    ----------
    route
        The route.
    speed
        [m/s], > 0.
    dt
        Sampling period [s], > 0.
    loop
        True: drive a cycle forever — a closed route round and round, an open route there and
        back again (a U-turn at each end). False: drive once, from ``start_offset_m`` to the
        end (a closed route: back to its first waypoint).
    start_offset_m
        Where to start, in metres along the path (for ``loop``: along the cycle, taken modulo
        its length; otherwise in ``[0, length)``).
    duration_s
        How long to drive [s]. None: one full cycle (``loop``; the last sample is the one
        before returning to the start, so cycles concatenate seamlessly) or up to the end
        (not ``loop``). With ``loop=False`` the samples stop at the end of the route even if
        ``duration_s`` is longer.
    turn_blend_m
        Half-length [m] of the heading blend at corners (0: headings snap); clipped to half of
        each adjacent segment.

    Returns
    -------
    t : numpy.ndarray
        ``(K,)`` times [s], ``k·dt``.
    poses : numpy.ndarray
        ``(K, 7)`` poses ``(x, y, 0, 0, 0, sin(yaw/2), cos(yaw/2))``.
    """
    if not isinstance(route, Route):
        raise InvalidArgumentError(f"route must be a Route, got {type(route).__name__}")
    for name, v in (("speed", speed), ("dt", dt)):
        if not (_is_number(v) and v > 0):
            raise InvalidArgumentError(f"{name} must be > 0, got {v!r}")
    if not (_is_number(turn_blend_m) and turn_blend_m >= 0):
        raise InvalidArgumentError(f"turn_blend_m must be >= 0 m, got {turn_blend_m!r}")
    if not _is_number(start_offset_m):
        raise InvalidArgumentError(f"start_offset_m must be a finite number, got "
                                   f"{start_offset_m!r}")
    if duration_s is not None and not (_is_number(duration_s) and duration_s >= 0):
        raise InvalidArgumentError(f"duration_s must be >= 0 s, got {duration_s!r}")

    w = np.asarray(route.waypoints)
    if route.closed:
        verts = np.vstack([w, w[:1]])
    elif loop:
        verts = np.vstack([w, w[-2::-1]])  # there and back
    else:
        verts = w
    cyclic = loop or route.closed  # the heading blends across the start/end vertex too
    seg = np.diff(verts, axis=0)  # (n, 2)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    heading = np.arctan2(seg[:, 1], seg[:, 0])  # (n,)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])  # (n + 1,)
    total = float(cum[-1])
    n = len(seg)

    step = speed * dt
    if loop:
        s0 = start_offset_m % total
        if duration_s is None:
            count = max(1, math.ceil(total / step - 1e-9))
        else:
            count = math.floor(duration_s / dt + 1e-9) + 1
        s = s0 + step * np.arange(count)
        s = np.mod(s, total)
    else:
        if not 0.0 <= start_offset_m < total:
            raise InvalidArgumentError(
                f"start_offset_m must be in [0, {total:.3f}) m for route {route.name!r} "
                f"without loop, got {start_offset_m!r}"
            )
        count = math.floor((total - start_offset_m) / step + 1e-9) + 1
        if duration_s is not None:
            count = min(count, math.floor(duration_s / dt + 1e-9) + 1)
        s = start_offset_m + step * np.arange(count)
        s = np.minimum(s, total)
    t = dt * np.arange(count)

    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, n - 1)  # segment of each sample
    a = s - cum[i]  # arc length into the segment
    frac = a / seg_len[i]
    xy = verts[i] + frac[:, None] * seg[i]
    yaw = heading[i].copy()

    if turn_blend_m > 0 and n > 1:
        # corner c sits at the start of segment c, between segments c-1 and c
        prev = np.arange(n) - 1
        b = np.minimum(turn_blend_m, 0.5 * np.minimum(seg_len, seg_len[prev]))  # (n,)
        turn = _wrap(heading - heading[prev])
        turn = np.where(np.isclose(np.abs(turn), math.pi), math.pi, turn)  # U-turn: left
        if not cyclic:
            b[0] = 0.0  # no corner before the first segment of an open path
        # near the start of segment i: the blend of corner i, second half
        in_start = a < b[i]
        u = (a + b[i]) / np.where(b[i] > 0, 2.0 * b[i], 1.0)
        yaw_start = heading[prev[i]] + _smoothstep(u) * turn[i]
        # near the end of segment i: the blend of corner i+1, first half
        nxt = (i + 1) % n
        b_next = np.where((i + 1 < n) | cyclic, b[nxt], 0.0)
        in_end = (seg_len[i] - a) < b_next
        u = (a - (seg_len[i] - b_next)) / np.where(b_next > 0, 2.0 * b_next, 1.0)
        yaw_end = heading[i] + _smoothstep(u) * turn[nxt]
        yaw = np.where(in_start, yaw_start, np.where(in_end, yaw_end, yaw))
    yaw = _wrap(yaw)
    return t, pose_from_xy_yaw(xy[:, 0], xy[:, 1], yaw)
