"""Egocentric RGB renderer: a ray-cast first-person view of walls, furniture and pedestrians.

The scene is 2.5-D: walls are vertical planes through 2-D segments, from the floor (z = 0) to
the ceiling (``RenderStyle.wall_height_m``); furniture is convex prisms ("solids") from the
floor to their own height, with a visible top; pedestrians are two stacked upright cylinders
(body and a narrower head). The camera is :class:`~egomod.sim.camera.CameraConfig`: pinhole,
mounted ``height_m`` above the pose and pitched down by ``pitch_rad``.

How a frame is made (all numpy, no per-pixel Python):

1. **Rays.** Each pixel's ray has a horizontal bearing and a slope ``k = dz / d(horizontal)``.
   With zero pitch every pixel of a column shares one bearing; with pitch the bearing varies
   slightly along a column, so the renderer casts ``K`` horizontal rays on the columns' grid
   in ``tan(bearing)`` (one per column at zero pitch, a few more with pitch) and every pixel
   uses the ray nearest to its own bearing (an error below half a column). The slope is the
   pixel's exact one, so the vertical projection (camera height, pitch) is exact.
2. **Walls.** The ``K`` rays are cast against the wall segments (:mod:`egomod.sim.raycast`);
   a pixel shows the wall where the wall is nearer than the floor or ceiling point of its ray.
   Colour per wall group, shaded by the angle between ray and wall, with panel seams every
   ``wall_panel_m`` along the wall and a dark skirting board, so motion along a wall shows.
3. **Floor and ceiling.** Each pixel's floor (ray going down) or ceiling point is
   ``t = Δz / |k|`` away; a world-anchored tile grid (``floor_tile_m``) with faint
   checkering moves under the robot as it drives; lines fade with the pixel footprint.
4. **Solids and pedestrians** go into the same depth buffer (horizontal distance along the
   ray), so walls, furniture and pedestrians occlude one another exactly; pedestrians are
   drawn nearest first (ties by id). Each pedestrian has deterministic colours from its id
   (trousers, shirt, skin, hair) and a shading by the cylinder's normal.
5. **Range.** Everything fades towards the background colour with ``(t / max_range)²`` and
   nothing beyond ``camera.max_range_m`` is drawn.

Rendering is deterministic: the same inputs give the same bytes.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from egomod.errors import ConfigError, InvalidArgumentError
from egomod.sim.camera import CameraConfig, _check_pose, pixel_rays, yaw_from_pose
from egomod.sim.raycast import _cast, _check_segments, _near_segments

__all__ = [
    "DEFAULT_FURNITURE_HEIGHT_M",
    "FURNITURE_HEIGHTS_M",
    "GROUP_COLOURS",
    "RenderStyle",
    "Renderer",
    "Solid",
    "agent_colours",
    "group_colours",
    "walls_and_solids",
]

RGB = tuple[int, int, int]

GROUP_COLOURS: dict[str, RGB] = {
    # walls (pale, so that people stand out)
    "outer": (206, 197, 178),
    "partition": (146, 178, 206),
    "corridor": (156, 200, 168),
    "ward": (214, 178, 148),
    "service": (172, 166, 204),
    "lobby": (204, 164, 178),
    "day_room": (214, 204, 136),
    # furniture kinds
    "desk": (150, 104, 62),
    "table": (124, 86, 52),
    "bed": (222, 228, 238),
    "chair": (52, 92, 112),
    "sofa": (146, 58, 52),
    "cabinet": (112, 112, 124),
    "reception_desk": (178, 124, 70),
}
"""Colours [RGB 0-255] of the wall groups and furniture kinds of the shipped sites."""

_FALLBACK_COLOURS: tuple[RGB, ...] = (
    (120, 160, 150), (190, 150, 110), (140, 140, 190), (190, 190, 160), (170, 120, 150),
    (110, 150, 190), (160, 180, 110), (200, 140, 140), (130, 110, 90), (150, 200, 200),
    (200, 170, 200), (100, 120, 110),
)

FURNITURE_HEIGHTS_M: dict[str, float] = {
    "desk": 0.75, "table": 0.75, "bed": 0.6, "chair": 0.85, "sofa": 0.8, "cabinet": 1.9,
    "reception_desk": 1.1,
}
"""Height [m] of the furniture kinds of the shipped sites (see :func:`walls_and_solids`)."""

DEFAULT_FURNITURE_HEIGHT_M = 0.9
"""Height [m] of a furniture kind not in :data:`FURNITURE_HEIGHTS_M`."""

_FLOOR_RGB = (150, 142, 128)
_CEILING_RGB = (214, 214, 220)
_BACKGROUND_RGB = (28, 28, 34)
_TROUSERS = ((34, 40, 62), (28, 28, 30), (78, 78, 84), (82, 62, 44), (48, 66, 92),
             (60, 72, 50))
_SKIN = ((236, 200, 170), (214, 168, 130), (180, 130, 95), (132, 90, 62), (96, 64, 44))
_HAIR = ((30, 24, 20), (70, 46, 28), (120, 90, 50), (170, 170, 170), (20, 20, 20))


# ====================================================================== configuration
@dataclass(frozen=True)
class RenderStyle:
    """What the renderer draws, in metres (everything but the camera).

    Parameters
    ----------
    wall_height_m
        Height of walls = the ceiling [m]; the camera must be below it.
    agent_radius_m
        Pedestrian body radius [m].
    agent_height_m
        Pedestrian height [m] (top of the head).
    head_radius_m
        Radius of the head cylinder [m] (from ``shoulder_height_m`` to ``agent_height_m``).
    shoulder_height_m
        Top of the body cylinder [m].
    hip_height_m
        Legs/torso colour split [m].
    floor_tile_m
        Side of the world-anchored floor and ceiling tiles [m].
    wall_panel_m
        Spacing of the wall panel seams [m].
    solid_layers
        How many furniture pieces per ray are drawn (the nearest ones), >= 1.
    """

    wall_height_m: float = 2.6
    agent_radius_m: float = 0.25
    agent_height_m: float = 1.7
    head_radius_m: float = 0.11
    shoulder_height_m: float = 1.45
    hip_height_m: float = 0.85
    floor_tile_m: float = 1.0
    wall_panel_m: float = 1.2
    solid_layers: int = 3

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"render style {f.name} must be a finite number, got {v!r}")
            if v <= 0:
                raise ConfigError(f"render style {f.name} must be > 0, got {v!r}")
        if int(self.solid_layers) != self.solid_layers:
            raise ConfigError(f"render style solid_layers must be an integer, got "
                              f"{self.solid_layers!r}")
        if not self.hip_height_m < self.shoulder_height_m < self.agent_height_m:
            raise ConfigError(
                "render style needs hip_height_m < shoulder_height_m < agent_height_m, got "
                f"{self.hip_height_m}, {self.shoulder_height_m}, {self.agent_height_m}"
            )
        if self.head_radius_m > self.agent_radius_m:
            raise ConfigError(
                f"render style head_radius_m {self.head_radius_m} must be <= agent_radius_m "
                f"{self.agent_radius_m}"
            )

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (YAML/JSON-able)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> RenderStyle:
        """Build from a mapping of field names; an unknown key is a :class:`ConfigError`."""
        d = dict(d or {})
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(str(k) for k in d if k not in known)
        if unknown:
            raise ConfigError(f"unknown render style key(s) {unknown} (allowed: {sorted(known)})")
        return cls(**d)


@dataclass(frozen=True)
class Solid:
    """A convex prism from the floor to ``height_m``: a piece of furniture.

    Parameters
    ----------
    ring
        The footprint's vertices ``((x, y), ...)`` [m], convex, in either order, without
        repeating the first vertex; stored counter-clockwise.
    height_m
        Top of the prism [m], > 0.
    group
        Colour group (the furniture kind).
    """

    ring: tuple[tuple[float, float], ...]
    height_m: float
    group: str

    def __post_init__(self) -> None:
        pts = np.asarray(self.ring, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3 or not np.all(np.isfinite(pts)):
            raise InvalidArgumentError(
                f"solid {self.group!r}: ring must be >= 3 finite (x, y) vertices, got "
                f"{self.ring!r}"
            )
        e = np.roll(pts, -1, axis=0) - pts
        if np.any(np.hypot(e[:, 0], e[:, 1]) < 1e-12):
            raise InvalidArgumentError(f"solid {self.group!r}: ring repeats a vertex")
        area2 = float(np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1)
                             * pts[:, 1]))
        if abs(area2) < 1e-12:
            raise InvalidArgumentError(f"solid {self.group!r}: ring has no area")
        if area2 < 0:
            pts = pts[::-1]
            e = np.roll(pts, -1, axis=0) - pts
        turn = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
        if np.any(turn < -1e-9 * max(1.0, float(np.max(np.abs(pts))))):
            raise InvalidArgumentError(f"solid {self.group!r}: ring is not convex")
        h = self.height_m
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not (h > 0):
            raise InvalidArgumentError(f"solid {self.group!r}: height_m must be > 0, got {h!r}")
        object.__setattr__(self, "ring", tuple((float(x), float(y)) for x, y in pts))
        object.__setattr__(self, "height_m", float(h))


# ====================================================================== colours
def group_colours(groups: Sequence[str], palette: Mapping[str, Sequence[int]] | None = None
                  ) -> dict[str, RGB]:
    """Deterministic, distinct colours for colour groups (wall groups, furniture kinds).

    ``palette`` entries win, then :data:`GROUP_COLOURS`; the remaining groups take colours
    from a fixed list in sorted-name order (distinct from each other for up to 12 such
    groups, then golden-angle hues).

    Raises
    ------
    InvalidArgumentError
        For a palette colour that is not three integers in 0..255.
    """
    out: dict[str, RGB] = {}
    pal = dict(palette or {})
    for g, c in pal.items():
        try:
            rgb = tuple(int(v) for v in c)
        except (TypeError, ValueError):
            raise InvalidArgumentError(f"palette colour of {g!r} must be (r, g, b), got {c!r}"
                                       ) from None
        if len(rgb) != 3 or any(v < 0 or v > 255 for v in rgb) or any(
                float(v) != int(v) for v in c):
            raise InvalidArgumentError(
                f"palette colour of {g!r} must be three integers in 0..255, got {c!r}")
        out[str(g)] = rgb  # type: ignore[assignment]
    rest = sorted({str(g) for g in groups} - out.keys())
    k = 0
    for g in rest:
        if g in GROUP_COLOURS:
            out[g] = GROUP_COLOURS[g]
            continue
        if k < len(_FALLBACK_COLOURS):
            out[g] = _FALLBACK_COLOURS[k]
        else:
            h = (k * 0.618033988749895) % 1.0
            out[g] = _hsv_to_rgb(h, 0.35, 0.8)
        k += 1
    return {g: out[g] for g in sorted(out)}


def _hsv_to_rgb(h: float, s: float, v: float) -> RGB:
    i = int(h * 6.0) % 6
    f = h * 6.0 - int(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    r, g, b = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]
    return (round(r * 255), round(g * 255), round(b * 255))


def _mix64(x: np.ndarray) -> np.ndarray:
    """splitmix64 finaliser: a fixed, well-spread 64-bit hash of integers (vectorised)."""
    z = x.astype(np.uint64) + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def agent_colours(agent_ids) -> np.ndarray:
    """``(A, 4, 3)`` uint8 colours (trousers, shirt, skin, hair) of pedestrians, from their ids.

    A fixed hash of the id, so an agent keeps its look across frames, runs and machines.
    """
    ids = np.asarray(agent_ids)
    if ids.ndim != 1 or (ids.size and ids.dtype.kind not in "iu"):
        raise InvalidArgumentError(f"agent_ids must be a (A,) integer array, got {ids.dtype} "
                                   f"{ids.shape}")
    h = _mix64(ids.astype(np.int64).view(np.uint64))
    out = np.empty((len(ids), 4, 3), dtype=np.uint8)
    for a, hv in enumerate(h.tolist()):
        hue = (hv & 0xFFFF) / 65536.0
        sat = 0.55 + 0.4 * ((hv >> 16) & 0xFF) / 255.0
        val = 0.62 + 0.33 * ((hv >> 24) & 0xFF) / 255.0
        out[a, 0] = _TROUSERS[(hv >> 32) % len(_TROUSERS)]
        out[a, 1] = _hsv_to_rgb(hue, sat, val)
        out[a, 2] = _SKIN[(hv >> 40) % len(_SKIN)]
        out[a, 3] = _HAIR[(hv >> 48) % len(_HAIR)]
    return out


def _to_rgb(img: np.ndarray) -> np.ndarray:
    """The renderer's ``(3, H, W)`` float32 image as ``(H, W, 3)`` uint8 RGB (rounded)."""
    img += 0.5
    np.minimum(img, 255.0, out=img)  # every term is >= 0; shading may exceed 1 a little
    return np.ascontiguousarray(img.astype(np.uint8).transpose(1, 2, 0))


# ====================================================================== site geometry
def walls_and_solids(geometry, *, heights: Mapping[str, float] | None = None
                     ) -> tuple[np.ndarray, np.ndarray, list[Solid]]:
    """Split a :class:`~egomod.maps.SiteGeometry` into full-height walls and furniture prisms.

    Parameters
    ----------
    geometry
        The site.
    heights
        Height [m] per furniture kind, over :data:`FURNITURE_HEIGHTS_M`; other kinds get
        :data:`DEFAULT_FURNITURE_HEIGHT_M`.

    Returns
    -------
    segments : numpy.ndarray
        ``(S, 2, 2)`` boundary edges of the floor *without* furniture (outline − walls), the
        walls the camera cannot see over (also the occluders for
        :func:`~egomod.sim.raycast.fov_mask`).
    groups : numpy.ndarray
        ``(S,)`` str wall group per segment.
    solids : list of Solid
        Every furniture piece clipped to the floor, split into convex pieces.
    """
    import shapely

    h = dict(FURNITURE_HEIGHTS_M)
    h.update(heights or {})
    bare = dataclasses.replace(geometry, furniture=())
    segs, groups = bare.wall_segments()
    floor = bare.walkable
    solids: list[Solid] = []
    for f in geometry.furniture:
        height = float(h.get(f.kind, DEFAULT_FURNITURE_HEIGHT_M))
        part = shapely.intersection(f.polygon, floor)
        for poly in shapely.get_parts(part):
            if poly.geom_type != "Polygon" or poly.area <= 1e-9:
                continue
            if poly.convex_hull.area - poly.area <= 1e-9 * max(1.0, poly.area):
                pieces = [poly]
            else:  # a non-convex footprint (an L-shaped desk): convex triangles
                pieces = list(shapely.get_parts(shapely.constrained_delaunay_triangles(poly)))
            for piece in pieces:
                ring = np.asarray(piece.exterior.coords)[:-1, :2]
                solids.append(Solid(tuple(map(tuple, ring)), height, f.kind))
    return segs, groups, solids


# ====================================================================== renderer
class Renderer:
    """Renders egocentric RGB frames of a 2.5-D scene.

    Parameters
    ----------
    segments
        ``(S, 2, 2)`` wall segments [m] (floor to ceiling).
    segment_groups
        ``(S,)`` wall group names (one colour per group).
    camera
        The camera.
    palette
        Optional ``{group: (r, g, b)}`` colours over :func:`group_colours`' defaults.
    solids
        Furniture prisms (see :func:`walls_and_solids`).
    style
        Scene dimensions (:class:`RenderStyle`).

    Examples
    --------
    >>> from egomod.maps import SiteGeometry
    >>> from egomod.sim.camera import pose_from_xy_yaw
    >>> r = Renderer.from_geometry(SiteGeometry.load("maps/office"), CameraConfig())
    >>> img = r.render(pose_from_xy_yaw(4.5, 6.0, 0.0), [[7.0, 6.0]], [0])  # (H, W, 3) uint8
    """

    def __init__(
        self,
        segments,
        segment_groups: Sequence[str],
        camera: CameraConfig,
        *,
        palette: Mapping[str, Sequence[int]] | None = None,
        solids: Sequence[Solid] = (),
        style: RenderStyle | None = None,
    ) -> None:
        if not isinstance(camera, CameraConfig):
            raise InvalidArgumentError(f"camera must be a CameraConfig, got "
                                       f"{type(camera).__name__}")
        style = RenderStyle() if style is None else style
        if not isinstance(style, RenderStyle):
            raise InvalidArgumentError(f"style must be a RenderStyle, got {type(style).__name__}")
        segs = _check_segments(segments)
        groups = [str(g) for g in np.asarray(segment_groups, dtype=object).reshape(-1)]
        if len(groups) != len(segs):
            raise InvalidArgumentError(
                f"segment_groups has {len(groups)} names for {len(segs)} segments"
            )
        solids = list(solids)
        for s in solids:
            if not isinstance(s, Solid):
                raise InvalidArgumentError(f"solids must be Solid objects, got {type(s).__name__}")
        if camera.height_m >= style.wall_height_m:
            raise InvalidArgumentError(
                f"camera height {camera.height_m} m must be below the ceiling "
                f"(wall_height_m {style.wall_height_m} m)"
            )
        self.camera = camera
        self.style = style
        self.colours = group_colours(groups + [s.group for s in solids], palette)
        names = list(self.colours)
        gidx = {g: k for k, g in enumerate(names)}
        self._rgb = np.array([self.colours[g] for g in names], dtype=np.float32).reshape(-1, 3)

        # walls
        self.segments = segs
        self.segment_groups = np.asarray(groups, dtype=str)
        self._p0 = segs[:, 0].copy()
        self._e = segs[:, 1] - segs[:, 0]
        ln = np.hypot(self._e[:, 0], self._e[:, 1])
        self._u = self._e / np.maximum(ln, 1e-12)[:, None]  # unit along each segment
        seg_rgb = self._rgb[[gidx[g] for g in groups]] if groups else np.zeros((0, 3))
        self._seg_rgbT = np.ascontiguousarray(seg_rgb.T, dtype=np.float32)  # (3, S)

        # solids, padded to a common edge count (padding edges constrain nothing)
        self.solids = tuple(solids)
        n_s = len(solids)
        ne = max((len(s.ring) for s in solids), default=3)
        self._sv = np.zeros((n_s, ne, 2))
        self._sn = np.zeros((n_s, ne, 2))
        self._spad = np.ones((n_s, ne), dtype=bool)
        for k, s in enumerate(solids):
            v = np.asarray(s.ring)
            e = np.roll(v, -1, axis=0) - v
            n = np.stack([e[:, 1], -e[:, 0]], axis=1)  # outward normal of a CCW ring
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            self._sv[k, : len(v)] = v
            self._sn[k, : len(v)] = n
            self._spad[k, : len(v)] = False
        self._sh = np.array([s.height_m for s in solids], dtype=np.float64)
        s_rgb = (self._rgb[[gidx[s.group] for s in solids]] if solids
                 else np.zeros((0, 3), dtype=np.float32))
        self._s_rgbT = np.ascontiguousarray(s_rgb.T, dtype=np.float32)  # (3, n_s)
        if n_s:
            real = ~self._spad
            cnt = real.sum(axis=1, keepdims=True)
            self._sc = (self._sv * real[..., None]).sum(axis=1) / cnt  # (n_s, 2)
            self._sr = np.max(np.where(real, np.linalg.norm(self._sv - self._sc[:, None], axis=2),
                                       0.0), axis=1)
        else:
            self._sc = np.zeros((0, 2))
            self._sr = np.zeros(0)

        self._setup_rays()
        self._plane_cache: tuple[float, tuple[np.ndarray, ...]] | None = None
        self._pal_cache: dict[int, np.ndarray] = {}
        self._bg = np.float32(_BACKGROUND_RGB)[:, None, None]  # (3, 1, 1)

    @classmethod
    def from_geometry(
        cls,
        geometry,
        camera: CameraConfig,
        *,
        palette: Mapping[str, Sequence[int]] | None = None,
        furniture_heights: Mapping[str, float] | None = None,
        style: RenderStyle | None = None,
    ) -> Renderer:
        """A renderer of a :class:`~egomod.maps.SiteGeometry`: walls plus furniture prisms."""
        segs, groups, solids = walls_and_solids(geometry, heights=furniture_heights)
        return cls(segs, groups, camera, palette=palette, solids=solids, style=style)

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration (JSON-able), to save next to rendered data."""
        return {
            "camera": self.camera.to_dict(),
            "style": self.style.to_dict(),
            "colours": {g: list(c) for g, c in self.colours.items()},
            "segments": len(self.segments),
            "solids": [{"group": s.group, "height_m": s.height_m, "ring": [list(p) for p in s.ring]}
                       for s in self.solids],
        }

    # ------------------------------------------------------------------ camera tables
    def _setup_rays(self) -> None:
        cam = self.camera
        H, W = cam.height_px, cam.width_px
        rays = pixel_rays(cam)  # (H, W, 3) base frame: forward, left, up
        fwd, left, up = rays[..., 0], rays[..., 1], rays[..., 2]
        lh = np.hypot(fwd, left)
        self._slope = (up / lh).astype(np.float64)  # (H, W) dz per horizontal metre
        self._pix_f = (fwd / lh).astype(np.float32)  # (H, W) horizontal unit dir, base frame
        self._pix_l = (left / lh).astype(np.float32)
        # Rays on the columns' grid in tan(bearing to the right): tau_j = (j + 0.5 - W/2)/fx,
        # so that with zero pitch ray j is exactly column j.
        tau = -left / fwd  # (H, W)
        j = np.rint(tau * cam.fx - 0.5 + W / 2.0).astype(np.int64)
        j0, j1 = int(j.min()), int(j.max())
        self._idx = (j - j0).astype(np.intp)  # (H, W) ray of each pixel
        tj = (np.arange(j0, j1 + 1) + 0.5 - W / 2.0) / cam.fx  # (K,)
        nrm = np.sqrt(1.0 + tj * tj)
        self._ray_f = 1.0 / nrm  # (K,) base-frame forward component
        self._ray_l = -tj / nrm  # (K,) left component
        self._half = float(np.max(np.abs(np.arctan(tj)))) + 1e-6  # half-angle of the ray fan
        K = len(tj)
        uu = np.broadcast_to(np.arange(W), (H, W))
        self._ucol_min = np.full(K, W, dtype=np.int64)
        self._ucol_max = np.full(K, -1, dtype=np.int64)
        np.minimum.at(self._ucol_min, self._idx.ravel(), uu.ravel())
        np.maximum.at(self._ucol_max, self._idx.ravel(), uu.ravel())
        # Slopes decrease down every column; the per-row extremes bound which rows can see
        # a height range at a distance.
        self._row_kmin = self._slope.min(axis=1)  # (H,) decreasing in v
        self._row_kmax = self._slope.max(axis=1)

    @property
    def n_rays(self) -> int:
        """Number of horizontal rays cast per frame (= image width at zero pitch)."""
        return len(self._ray_f)

    def _rows_for_slopes(self, lo: float, hi: float) -> tuple[int, int]:
        """Row range ``[v0, v1)`` holding every pixel whose slope lies in ``[lo, hi]``."""
        # rows with kmax >= lo are v < v1; rows with kmin <= hi are v >= v0 (both monotone)
        v1 = int(np.searchsorted(-self._row_kmax, -lo, side="right"))
        v0 = int(np.searchsorted(-self._row_kmin, -hi, side="left"))
        return v0, max(v0, v1)

    def _cols_for_rays(self, k0: int, k1: int) -> tuple[int, int]:
        """Column range ``[u0, u1)`` of the pixels that use rays ``k0..k1`` (inclusive)."""
        u0 = int(self._ucol_min[k0 : k1 + 1].min())
        u1 = int(self._ucol_max[k0 : k1 + 1].max()) + 1
        return u0, max(u0, u1)

    def _planes(self, cam_h: float) -> tuple[np.ndarray, ...]:
        """Per-pixel floor/ceiling tables for a camera height (cached for the last height).

        Returns ``(t, base, ab, inv_w, amp_line, amp_chk)``: the horizontal distance to the
        floor (rays going down) or ceiling (up) point, inf for level rays; the planar
        ``(3, H, W)`` base colour; ``(H, W, 2)`` the plane point relative to the camera in
        base-frame tile units (forward, left); and the tile-line filter: ``1 / line width``
        [1/tile], the line and checker contrasts (both fade with the pixel footprint).
        """
        if self._plane_cache is not None and self._plane_cache[0] == cam_h:
            return self._plane_cache[1]
        st = self.style
        k = self._slope
        ceil_dz = st.wall_height_m - cam_h
        with np.errstate(divide="ignore"):
            t = np.where(k < 0, cam_h / -k, np.where(k > 0, ceil_dz / k, np.inf))  # (H, W)
        floor = k < 0
        tc = np.minimum(t, self.camera.max_range_m)
        dz = np.where(floor, cam_h, ceil_dz)
        # pixel footprint on the plane [m]: across the ray t/fx, along it t^2 / (fy dz)
        fp = np.maximum(tc / self.camera.fx, tc * tc / (self.camera.fy * dz))
        base = np.where(floor, np.float32(_FLOOR_RGB)[:, None, None],
                        np.float32(_CEILING_RGB)[:, None, None])  # (3, H, W)
        ab = np.stack([self._pix_f * tc, self._pix_l * tc], axis=-1) / st.floor_tile_m
        # A 2.5 cm line box-filtered over the footprint: width max(line, fp), contrast
        # line/width; the checker fades out once the footprint reaches half a tile.
        line = 0.025
        wl = np.maximum(fp, line)
        inv_w = st.floor_tile_m / wl
        amp_line = 0.45 * line / wl
        amp_chk = 0.07 * np.clip(1.0 - fp * (2.0 / st.floor_tile_m), 0.0, 1.0)
        out = (t, base.astype(np.float32), ab.astype(np.float32), inv_w.astype(np.float32),
               amp_line.astype(np.float32), amp_chk.astype(np.float32))
        self._plane_cache = (cam_h, out)
        return out

    def _palettes(self, ids: np.ndarray) -> np.ndarray:
        """``(3, A, 4)`` float32 agent colours (planar), cached per id."""
        cache = self._pal_cache
        missing = [i for i in ids.tolist() if i not in cache]
        if missing:
            if len(cache) > 100_000:  # bounded: ids grow with respawns over long runs
                cache.clear()
            for i, pal in zip(missing, agent_colours(np.asarray(missing, dtype=np.int64)),
                              strict=True):
                cache[i] = pal.astype(np.float32)
        pals = np.stack([cache[i] for i in ids.tolist()])  # (A, 4, 3)
        return np.ascontiguousarray(pals.transpose(2, 0, 1))

    # ------------------------------------------------------------------ rendering
    def render(self, pose, agents_xy=None, agent_ids=None) -> np.ndarray:
        """One RGB frame at ``pose`` with pedestrians at ``agents_xy``.

        Parameters
        ----------
        pose
            ``(7,)`` robot pose ``(x, y, z, qx, qy, qz, qw)``, yaw-only (unit quaternion).
        agents_xy
            ``(A, 2)`` pedestrian positions [m] (cylinder axes); ``None`` or empty for none.
        agent_ids
            ``(A,)`` integer ids (they fix each pedestrian's colours).

        Returns
        -------
        numpy.ndarray
            ``(H, W, 3)`` uint8 RGB.

        Raises
        ------
        InvalidArgumentError
            For a bad pose (shape, non-unit quaternion), a camera outside floor..ceiling, or
            agents/ids of the wrong shape.
        """
        img, _ = self._frame(pose, agents_xy, agent_ids)  # (3, H, W)
        return _to_rgb(img)

    def depth(self, pose) -> np.ndarray:
        """The static scene's depth at ``pose``: what a depth camera would see with nobody there.

        Returns
        -------
        numpy.ndarray
            ``(H, W)`` float32: per pixel the *horizontal* distance [m] along its ray to the
            first wall, furniture, floor or ceiling point (the renderer's depth buffer); inf
            where nothing is within ``camera.max_range_m``.
        """
        _, depth = self._frame(pose, None, None)
        return self._to_depth(depth)

    def _to_depth(self, depth: np.ndarray) -> np.ndarray:
        """The depth buffer as float32 [m], inf beyond ``camera.max_range_m``."""
        out = depth.astype(np.float32)
        out[~(out <= self.camera.max_range_m)] = np.inf
        return out

    def render_rgbd(self, pose, agents_xy=None, agent_ids=None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`render`'s frame and what a depth camera would see with it.

        Returns
        -------
        rgb : numpy.ndarray
            ``(H, W, 3)`` uint8, identical to :meth:`render`.
        depth : numpy.ndarray
            ``(H, W)`` float32: per pixel the horizontal distance [m] along its ray to the
            first surface, pedestrians included (:meth:`depth` is the same with nobody
            there); inf where nothing is within ``camera.max_range_m``.
        """
        img, depth = self._frame(pose, agents_xy, agent_ids)  # (3, H, W)
        return _to_rgb(img), self._to_depth(depth)

    def walker_mask(self, pose, agents_xy, agent_ids) -> np.ndarray:
        """``(H, W)`` bool: the pixels where a pedestrian is the nearest thing the camera sees.

        The renderer's own segmentation of :meth:`render`'s frame (the pixels it painted with
        a pedestrian): ground truth for a person or motion detector run on that frame
        (``benchmarks/probe_egoflow_masks.py``). Arguments as :meth:`render`.
        """
        _, with_people = self._frame(pose, agents_xy, agent_ids)
        _, static = self._frame(pose, None, None)
        return with_people < static

    def _frame(self, pose, agents_xy, agent_ids) -> tuple[np.ndarray, np.ndarray]:
        """Checked inputs → ``(img (3, H, W) float32, depth (H, W))`` of one frame."""
        p = _check_pose(pose)
        if p.shape != (7,):
            raise InvalidArgumentError(f"pose must be (7,), got shape {p.shape}")
        yaw = yaw_from_pose(p)
        xy, ids = self._check_agents(agents_xy, agent_ids)
        cam_h = float(p[2]) + self.camera.height_m
        if not 0.0 < cam_h < self.style.wall_height_m:
            raise InvalidArgumentError(
                f"camera height {cam_h} m (pose z {p[2]} + {self.camera.height_m}) must be "
                f"between the floor and the ceiling ({self.style.wall_height_m} m)"
            )
        # inf/NaN arise by design (rays that hit nothing); one errstate for the whole frame
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return self._render(float(p[0]), float(p[1]), cam_h, yaw, xy, ids)

    def _render(self, ox, oy, cam_h, yaw, xy, ids) -> tuple[np.ndarray, np.ndarray]:
        st = self.style
        R = self.camera.max_range_m
        c, s = math.cos(yaw), math.sin(yaw)
        dx = c * self._ray_f - s * self._ray_l  # (K,) world ray directions (unit)
        dy = s * self._ray_f + c * self._ray_l
        idx = self._idx

        t_plane, base, ab, inv_w, amp_line, amp_chk = self._planes(cam_h)

        # ---- floor and ceiling: world-anchored tiles, lines box-filtered over the footprint
        inv_tile = 1.0 / st.floor_tile_m
        m = np.array([[c, -s, ox * inv_tile], [s, c, oy * inv_tile]], dtype=np.float32)
        g = cv2.transform(ab, m)  # (H, W, 2) plane point in world tile units
        fl = np.floor(g)
        par = fl[..., 0] + fl[..., 1]
        g -= fl
        np.minimum(g, 1.0 - g, out=g)  # distance to the nearest tile line, per axis
        dl = np.minimum(g[..., 0], g[..., 1])
        dl *= inv_w
        np.subtract(1.0, dl, out=dl)
        np.maximum(dl, 0.0, out=dl)
        dl *= amp_line
        par -= 2.0 * np.floor(0.5 * par)  # 0 / 1 checker
        par -= 0.5
        par *= 2.0 * amp_chk
        par += 1.0
        shade = (1.0 - dl) * par  # (H, W)
        img = base * shade  # (3, H, W)

        # ---- walls: one cast per ray; a pixel shows the wall if it is nearer than its plane
        dist, wall_rgb = self._cast_walls(ox, oy, yaw, dx, dy)  # (K,), (3, K)
        dw = dist[idx]  # (H, W), inf where no wall in range
        wall_px = dw < t_plane
        depth = np.where(wall_px, dw, t_plane)  # (H, W) horizontal distance to the surface
        zw = self._slope * dw
        zw += cam_h  # height of the wall point seen [m]
        trim = np.where(zw < 0.12, np.float32(0.5),
                        np.where(zw > st.wall_height_m - 0.08, np.float32(0.85), np.float32(1)))
        wall_img = np.take(wall_rgb, idx, axis=1, mode="clip")  # (3, H, W)
        wall_img *= trim
        np.copyto(img, wall_img, where=wall_px)

        # ---- furniture and pedestrians into the same depth buffer
        if len(self.solids):
            self._draw_solids(img, depth, ox, oy, cam_h, yaw, dx, dy)
        if len(xy):
            self._draw_agents(img, depth, ox, oy, cam_h, yaw, dx, dy, xy, ids)

        # ---- range: fade to the background, nothing beyond max_range
        fog = np.minimum(depth * np.float32(1.0 / R), np.float32(1.0)).astype(np.float32)
        fog *= fog
        fog[~(depth <= R)] = 1.0
        img -= self._bg
        img *= 1.0 - fog
        img += self._bg
        return img, depth

    def _cast_walls(self, ox, oy, yaw, dx, dy) -> tuple[np.ndarray, np.ndarray]:
        """Per ray: distance to the wall hit (inf if none in range), shaded colour (3, K)."""
        st = self.style
        R = self.camera.max_range_m
        n_k = len(dx)
        if len(self._p0) == 0:
            return np.full(n_k, np.inf), np.zeros((3, n_k), dtype=np.float32)
        near = _near_segments(ox, oy, self._p0, self._e, R, yaw, self._half)
        dist, hit = _cast(ox, oy, dx, dy, self._p0[near], self._e[near], R)
        seg = near[np.maximum(hit, 0)] if len(near) else np.zeros(n_k, dtype=np.int64)
        ux, uy = self._u[seg, 0], self._u[seg, 1]  # misses point at some segment, unused
        cos_inc = np.abs(ux * dy - uy * dx)  # |sin(ray, wall)| = cos to the wall's normal
        dfin = np.where(np.isfinite(dist), dist, 0.0)
        along = ((ox + dfin * dx - self._p0[seg, 0]) * ux
                 + (oy + dfin * dy - self._p0[seg, 1]) * uy)  # [m] from the segment start
        ph = along / st.wall_panel_m
        d_seam = np.abs(ph - np.rint(ph)) * st.wall_panel_m
        # A 2 cm seam, box-filtered over the pixel footprint so it fades instead of aliasing.
        w = np.maximum(0.02, dfin / self.camera.fx)
        seam = (0.02 / w) * np.clip(1.0 - d_seam / w, 0.0, 1.0)
        shade = (0.42 + 0.58 * cos_inc) * (1.0 - 0.45 * seam)
        return dist, (self._seg_rgbT[:, seg] * shade).astype(np.float32)

    def _check_agents(self, agents_xy, agent_ids) -> tuple[np.ndarray, np.ndarray]:
        if agents_xy is None:
            if agent_ids is not None and len(agent_ids):
                raise InvalidArgumentError("agent_ids given without agents_xy")
            return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
        xy = np.asarray(agents_xy, dtype=np.float64)
        if xy.size == 0:
            xy = xy.reshape(0, 2)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise InvalidArgumentError(f"agents_xy must be (A, 2), got shape {xy.shape}")
        if not np.all(np.isfinite(xy)):
            raise InvalidArgumentError("agents_xy contains non-finite positions")
        if agent_ids is None:
            raise InvalidArgumentError("agent_ids are required with agents_xy (they fix colours)")
        ids = np.asarray(agent_ids)
        if ids.size == 0:
            ids = ids.astype(np.int64)
        if ids.shape != (len(xy),) or ids.dtype.kind not in "iu":
            raise InvalidArgumentError(
                f"agent_ids must be {len(xy)} integers, got {ids.dtype} {ids.shape}"
            )
        return xy, ids.astype(np.int64)

    def _draw_solids(self, img, depth, ox, oy, cam_h, yaw, dx, dy) -> None:
        R = self.camera.max_range_m
        rel = self._sc - (ox, oy)  # (n_s, 2)
        dc = np.hypot(rel[:, 0], rel[:, 1])
        bearing = np.arctan2(rel[:, 1], rel[:, 0]) - yaw
        bearing = np.abs((bearing + math.pi) % (2 * math.pi) - math.pi)
        spread = np.arcsin(np.clip(self._sr / dc, 0.0, 1.0))
        keep = np.flatnonzero((dc - self._sr <= R)
                              & ((bearing <= self._half + spread) | (dc <= self._sr)))
        if len(keep) == 0:
            return
        v = self._sv[keep]  # (O, E, 2)
        n = self._sn[keep]
        # Cyrus-Beck: face e is n·(P - v_e) = 0; the ray o + t d enters it where n·d < 0.
        num = n[..., 0] * (ox - v[..., 0]) + n[..., 1] * (oy - v[..., 1])  # (O, E)
        num = np.where(self._spad[keep], -1.0, num)  # padding faces constrain nothing
        den = dx[:, None, None] * n[None, :, :, 0] + dy[:, None, None] * n[None, :, :, 1]
        tt = -num[None] / den  # (K, O, E)
        t_in_e = np.where(den < 0, tt, -np.inf)
        e_in = np.argmax(t_in_e, axis=2)[..., None]  # (K, O, 1) the face the ray enters by
        t_in = np.take_along_axis(t_in_e, e_in, axis=2)[..., 0]  # (K, O)
        t_out = np.min(np.where(den > 0, tt, np.inf), axis=2)
        outside_slab = np.any((den == 0) & (num[None] > 0), axis=2)
        ok = (t_in <= t_out) & (t_in > 0) & (t_in <= R) & ~outside_slab
        if not np.any(ok):
            return
        cos_in = -np.take_along_axis(den, e_in, axis=2)[..., 0]  # (K, O)
        t_in = np.where(ok, t_in, np.inf)
        n_o = len(keep)
        L = min(int(self.style.solid_layers), n_o)
        if L < n_o:
            order = np.argpartition(t_in, L - 1, axis=1)[:, :L]  # (K, L) nearest L solids
        else:
            order = np.broadcast_to(np.arange(n_o), (len(dx), n_o))
        rk = np.arange(len(dx))[:, None]
        lay_tin = np.ascontiguousarray(t_in[rk, order].T)  # (L, K)
        lay_tout = np.ascontiguousarray(t_out[rk, order].T)
        lay_shade = (0.45 + 0.5 * cos_in[rk, order].T).astype(np.float32)
        lay_sid = np.ascontiguousarray(keep[order].T)  # (L, K) solid index
        for lyr in range(L):
            tin_k = lay_tin[lyr]
            hit_k = np.flatnonzero(np.isfinite(tin_k))
            if len(hit_k) == 0:
                continue
            k0, k1 = int(hit_k[0]), int(hit_k[-1])
            u0, u1 = self._cols_for_rays(k0, k1)
            sid_k = lay_sid[lyr]
            hmax = float(self._sh[sid_k[hit_k]].max())
            tmin = float(tin_k[hit_k].min())
            tmax = float(lay_tout[lyr, hit_k].max())
            # rows whose slope can meet heights 0..hmax at distances tmin..tmax
            hi = (hmax - cam_h) / (tmin if hmax >= cam_h else tmax)
            v0, v1 = self._rows_for_slopes(-cam_h / tmin, hi)
            if v0 >= v1 or u0 >= u1:
                continue
            kk = self._idx[v0:v1, u0:u1]
            ks = self._slope[v0:v1, u0:u1]
            dsub = depth[v0:v1, u0:u1]
            tin = tin_k[kk]
            sid = sid_k[kk]
            hgt = self._sh[sid]
            z = ks * tin
            z += cam_h
            front = z <= hgt  # (the floor in the depth buffer hides z < 0)
            t_hit = np.where(front, tin, np.inf)
            if cam_h > float(self._sh[sid_k[hit_k]].min()):  # a top can show
                t_top = (hgt - cam_h) / ks
                top = ~front & (ks < 0) & (t_top <= lay_tout[lyr][kk])
                t_hit = np.where(top, t_top, t_hit)
            vis = t_hit < dsub
            if not vis.any():
                continue
            shade = np.where(front, lay_shade[lyr][kk], np.float32(1.0))
            col = np.take(self._s_rgbT, sid, axis=1)  # (3, h, w)
            col *= shade
            np.copyto(img[:, v0:v1, u0:u1], col, where=vis)
            np.copyto(dsub, t_hit, where=vis)

    def _draw_agents(self, img, depth, ox, oy, cam_h, yaw, dx, dy, xy, ids) -> None:
        st = self.style
        R = self.camera.max_range_m
        r, rh = st.agent_radius_m, st.head_radius_m
        rel = xy - (ox, oy)  # (A, 2)
        d = np.hypot(rel[:, 0], rel[:, 1])
        bearing = np.arctan2(rel[:, 1], rel[:, 0]) - yaw
        bearing = np.abs((bearing + math.pi) % (2 * math.pi) - math.pi)
        spread = np.arcsin(np.clip(r / d, 0.0, 1.0))
        # An agent the camera is inside of is not drawn.
        sel = np.flatnonzero((d > r) & (d - r <= R) & (bearing <= self._half + spread))
        if len(sel) == 0:
            return
        sel = sel[np.lexsort((ids[sel], d[sel]))]  # nearest first, ties by id
        rel = rel[sel]
        d2 = (d[sel] ** 2)[:, None]
        tcl = rel[:, 0:1] * dx[None] + rel[:, 1:2] * dy[None]  # (A', K) closest approach
        perp2 = d2 - tcl * tcl
        hb = r * r - perp2
        hh = rh * rh - perp2
        hit_b = (hb > 0) & (tcl > 0)
        sqb = np.sqrt(np.maximum(hb, 0.0))
        sqh = np.sqrt(np.maximum(hh, 0.0))
        tin_b = np.where(hit_b, tcl - sqb, np.inf)
        tout_b = tcl + sqb
        tin_h = np.where((hh > 0) & (tcl > 0), tcl - sqh, np.inf)
        tout_h = tcl + sqh
        cos_b = (0.35 + 0.65 * sqb / r).astype(np.float32)  # shading by the surface normal
        cos_h = (0.35 + 0.65 * sqh / rh).astype(np.float32)
        pal = self._palettes(ids[sel])  # (3, A', 4)
        z_hip, z_sh = st.hip_height_m, st.shoulder_height_m
        z_top = st.agent_height_m
        z_hair = z_top - 0.07
        for a in range(len(sel)):
            ks_hit = np.flatnonzero(hit_b[a])
            if len(ks_hit) == 0:
                continue
            ta = float(tin_b[a, ks_hit[0]:ks_hit[-1] + 1].min())
            if ta > R:
                continue
            tb = float(tout_b[a, ks_hit[0]:ks_hit[-1] + 1].max())
            u0, u1 = self._cols_for_rays(int(ks_hit[0]), int(ks_hit[-1]))
            v0, v1 = self._rows_for_slopes(min(-cam_h / ta, -cam_h / tb),
                                           max((z_top - cam_h) / ta, (z_top - cam_h) / tb))
            if v0 >= v1 or u0 >= u1:
                continue
            kk = self._idx[v0:v1, u0:u1]
            ks = self._slope[v0:v1, u0:u1]
            tb_ = tin_b[a][kk]
            zb = ks * tb_
            zb += cam_h
            t_body = np.where((zb >= 0.0) & (zb <= z_sh), tb_, np.inf)
            th_ = tin_h[a][kk]
            zh = ks * th_
            zh += cam_h
            t_head = np.where((zh >= z_sh) & (zh <= z_top), th_, np.inf)
            if cam_h > z_sh:  # shoulders seen from above
                tt = (z_sh - cam_h) / ks
                cap = (zb > z_sh) & (ks < 0) & (tt <= tout_b[a][kk]) & np.isinf(t_body)
                t_body = np.where(cap, tt, t_body)
            if cam_h > z_top:  # top of the head seen from above
                tt = (z_top - cam_h) / ks
                cap = (zh > z_top) & (ks < 0) & (tt <= tout_h[a][kk]) & np.isinf(t_head)
                t_head = np.where(cap, tt, t_head)
            use_head = t_head < t_body
            t_hit = np.minimum(t_head, t_body)
            dsub = depth[v0:v1, u0:u1]
            vis = (t_hit < dsub) & (t_hit <= R)
            if not vis.any():
                continue
            z = ks * t_hit
            z += cam_h
            part = ((z >= z_hip).view(np.int8) + (z >= z_sh).view(np.int8)
                    + (z >= z_hair).view(np.int8))  # 0 legs, 1 torso, 2 skin, 3 hair
            col = np.take(pal[:, a], part, axis=1, mode="clip")  # (3, h, w)
            col *= np.where(use_head, cos_h[a][kk], cos_b[a][kk])
            np.copyto(img[:, v0:v1, u0:u1], col, where=vis)
            np.copyto(dsub, t_hit, where=vis)
