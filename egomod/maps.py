"""Occupancy maps (nav2 map_server format), named places and site geometry.

Three things live here, one home each:

* :class:`OccupancyMap`: a nav2 ``map_server`` map, i.e. a YAML sidecar plus a PGM/PNG image,
  decoded exactly as nav2's ``map_io.cpp`` (``loadMapFromFile``) decodes it into an
  ``OccupancyGrid``-style int8 array (``-1`` unknown, ``0..100``), and written back as a
  trinary PGM the way ``map_saver`` writes one.
* :class:`Place` / :func:`load_places`: the named places of a site (``places.yaml``).
* :class:`SiteGeometry`: a building authored once in metres (``site.yaml``: outline, walls as
  thick polylines, furniture polygons), from which the walkable area for the crowd simulator,
  the wall segments for the egocentric renderer and the occupancy raster are all derived.

Row order: every array here is in :class:`~egomod.grid.GridSpec` order, row 0 = the *lowest*
y. Image files have row 0 at the *top*; :func:`_flip_image_rows` is the one place that turns one
order into the other, on read and on write.

Regenerate a site's committed raster after editing its ``site.yaml``::

    python -m egomod.maps rasterize maps/office
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import sys
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.polygon import orient

from egomod.config import load_yaml_mapping
from egomod.errors import EgoModError, InvalidArgumentError, MapFormatError
from egomod.grid import DEFAULT_RESOLUTION, GridSpec, check_cell_budget
from egomod.io import atomic_write
from egomod.paths import resolve_site

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "Furniture",
    "Nav2MapYaml",
    "OccupancyMap",
    "Place",
    "Site",
    "SiteGeometry",
    "UnknownPlaceError",
    "Wall",
    "decode_nav2_image",
    "load_places",
    "rasterize_site",
    "read_nav2_yaml",
    "resolve_place",
]

# nav2_util/occ_grid_values.hpp
FREE = 0
OCCUPIED = 100
UNKNOWN = -1

MAP_MODES = ("trinary", "scale", "raw")

# map_saver's trinary pixel values.
PGM_FREE = 254
PGM_OCCUPIED = 0
PGM_UNKNOWN = 205

# Thresholds written by :meth:`OccupancyMap.save`. They read back exactly (nav2 load rules,
# negate 0, occ = 1 - shade):
#   254 -> occ = 1/255   = 0.0039 < 0.1                 -> free
#   205 -> occ = 50/255  = 0.1961, 0.1 <= occ <= 0.65   -> unknown
#     0 -> occ = 1.0     > 0.65                         -> occupied
# (map_saver's default free_thresh 0.25 would read its own 205 back as *free*.)
SAVE_OCCUPIED_THRESH = 0.65
SAVE_FREE_THRESH = 0.1

DEFAULT_WALL_THICKNESS = 0.3
"""Wall thickness [m] when ``site.yaml`` gives none (= the default grid resolution)."""

OUTER_GROUP = "outer"
"""Wall group of the building outline's boundary."""

# atomic_write's temporary file is created 0600 (mkstemp); maps are data others read.

# A cell is free iff its walkable fraction exceeds one half by more than this, so that a cell
# cut exactly in half by a wall stays occupied despite floating-point areas.
_HALF_TOL = 1e-9


# ====================================================================== helpers
def _flip_image_rows(a: np.ndarray) -> np.ndarray:
    """Image row order (row 0 at the top) ⇄ grid row order (row 0 = lowest y).

    The one place where the vertical flip happens; it is its own inverse.
    """
    return np.ascontiguousarray(a[::-1])


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite_float(v: Any, where: str) -> float:
    if not _is_number(v) or not math.isfinite(float(v)):
        raise MapFormatError(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def _load_yaml_mapping(path: Path, what: str, *, strings: bool = False) -> dict:
    return load_yaml_mapping(path, what=what, error=MapFormatError, strings=strings)


# nav2 reads its map YAML with yaml-cpp, which keeps every scalar as text and converts it on
# request (``as<double>()``: a C++ stream read of the whole text, or YAML's .inf/.nan), not
# with YAML 1.1's implicit types: ``resolution: 3e-1`` is a number to nav2 and text to PyYAML.
_CPP_DOUBLE = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?[ \t]*")
_YAML_NON_FINITE = re.compile(r"[+-]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN)")
# ``as<int>()``: a stream read with the base taken from the prefix (0x hex, 0 octal).
_CPP_INT = re.compile(r"([+-]?)(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)[ \t]*")
# ``as<bool>()``: these words in lower, UPPER or Capitalised case.
_YAML_CPP_BOOLS = {
    spelling: value
    for true_word, false_word in (("y", "n"), ("yes", "no"), ("true", "false"), ("on", "off"))
    for word, value in ((true_word, True), (false_word, False))
    for spelling in (word, word.upper(), word.capitalize())
}


def _nav2_double(v: Any, where: str) -> float:
    """A finite double from a nav2 YAML scalar, read as yaml-cpp's ``as<double>()`` reads it
    (``0.05``, ``3e-1``, ``1E3``, ``.5``, ``+0.05``, ``5.``); ``abc``, ``.nan``, ``.inf`` and
    ``1e999`` are refused naming ``where``."""
    if _is_number(v):  # a caller's own number (not from the text loader)
        text, x = repr(v), float(v)
    elif isinstance(v, str) and _CPP_DOUBLE.fullmatch(v):
        text, x = v, float(v)
    elif isinstance(v, str) and _YAML_NON_FINITE.fullmatch(v.strip()):
        text, x = v, math.nan
    else:
        raise MapFormatError(f"{where}: expected a finite number, got {v!r}")
    if not math.isfinite(x):
        raise MapFormatError(f"{where}: expected a finite number, got {text!r}")
    return x


def _nav2_negate(v: Any, where: str) -> bool:
    """nav2's ``negate``: read as an integer (``as<int>()``), else as a boolean; only 0 and 1
    are accepted of the integers (nav2 would take any non-zero value as true)."""
    if isinstance(v, bool):
        return v
    if isinstance(v, int):
        n: int | None = v
    elif isinstance(v, str) and (m := _CPP_INT.fullmatch(v)):
        sign, digits = m.groups()
        base = 16 if digits[:2].lower() == "0x" else 8 if len(digits) > 1 else 10
        n = int(digits, base) * (-1 if sign == "-" else 1)
    elif isinstance(v, str) and v.strip() in _YAML_CPP_BOOLS:
        return _YAML_CPP_BOOLS[v.strip()]
    else:
        n = None
    if n not in (0, 1):
        raise MapFormatError(f"{where}: must be 0, 1, true or false, got {v!r}")
    return bool(n)


def _check_keys(d: Mapping, *, where: str, required: set[str], optional: set[str]) -> None:
    unknown = sorted(str(k) for k in d.keys() - required - optional)
    if unknown:
        allowed = sorted(required | optional)
        raise MapFormatError(f"{where}: unknown key(s) {unknown} (allowed: {allowed})")
    missing = sorted(required - d.keys())
    if missing:
        raise MapFormatError(f"{where}: missing key(s) {missing}")


# ====================================================================== nav2 YAML + image
@dataclass(frozen=True)
class Nav2MapYaml:
    """The parsed sidecar of a nav2 map (``map_server`` YAML), validated.

    Attributes
    ----------
    path
        The YAML file.
    image
        The image file, resolved relative to the YAML's folder unless absolute.
    mode
        ``"trinary"`` (default when the key is absent, as in nav2), ``"scale"`` or ``"raw"``.
    resolution
        Cell side [m], > 0.
    origin
        ``(x, y, yaw)``: the pose of the lower-left pixel [m, m, rad]; yaw is always 0 here.
    negate
        Whether dark pixels mean free (nav2 ``negate``).
    occupied_thresh, free_thresh
        Thresholds on the occupancy probability ``occ``, ``0 <= free < occupied <= 1``.
    """

    path: Path
    image: Path
    mode: str
    resolution: float
    origin: tuple[float, float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float


_NAV2_REQUIRED = {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"}


def read_nav2_yaml(yaml_path: str | os.PathLike) -> Nav2MapYaml:
    """Parse and validate a nav2 map YAML.

    Keys as in nav2's ``loadMapYaml``: ``image``, ``resolution``, ``origin``, ``negate``,
    ``occupied_thresh``, ``free_thresh`` are required, ``mode`` is optional (trinary). Other
    keys are ignored, as nav2 ignores them (real ROS maps carry extras such as ``name``).
    Values are read as nav2's yaml-cpp reads them, from the text: ``resolution: 3e-1``,
    ``1E3``, ``.5``, ``+0.05`` are numbers, ``negate`` is an integer (0 or 1 here) or a boolean
    (``true``, ``False``, ``yes``, ``off``, ``y``, ...). A key given twice is refused.

    Raises
    ------
    MapFormatError
        Naming the file and the key for a missing key, a non-positive resolution,
        an origin that is not three numbers or has a non-zero yaw (rotated maps are not
        supported: every grid here is axis-aligned), an unknown mode, or thresholds outside
        ``0 <= free_thresh < occupied_thresh <= 1``. The image file is not checked here.
    """
    path = Path(yaml_path)
    d = _load_yaml_mapping(path, "map YAML", strings=True)  # text scalars, as in yaml-cpp
    _check_keys(d, where=str(path), required=_NAV2_REQUIRED, optional=d.keys() - _NAV2_REQUIRED)

    image = d["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapFormatError(f"{path}: key 'image' must be a non-empty file name, got {image!r}")
    image_path = Path(image)
    if not image_path.is_absolute():
        image_path = path.parent / image_path

    mode = d.get("mode", "trinary")
    if not isinstance(mode, str) or mode.lower() not in MAP_MODES:
        raise MapFormatError(
            f"{path}: key 'mode': unknown map mode {mode!r} (expected one of {list(MAP_MODES)})"
        )
    mode = mode.lower()  # nav2 lower-cases the mode name

    res = _nav2_double(d["resolution"], f"{path}: key 'resolution'")
    if res <= 0:
        raise MapFormatError(f"{path}: key 'resolution' must be > 0 m, got {d['resolution']!r}")

    origin = d["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise MapFormatError(f"{path}: key 'origin' must be [x, y, yaw], got {origin!r}")
    ox, oy, yaw = (_nav2_double(v, f"{path}: key 'origin'") for v in origin)
    if yaw != 0.0:
        raise MapFormatError(
            f"{path}: key 'origin' has yaw {yaw!r} rad; only axis-aligned maps (yaw 0) are "
            "supported (rotate the image instead)"
        )

    negate = _nav2_negate(d["negate"], f"{path}: key 'negate'")

    occ_t = _nav2_double(d["occupied_thresh"], f"{path}: key 'occupied_thresh'")
    free_t = _nav2_double(d["free_thresh"], f"{path}: key 'free_thresh'")
    if not (0.0 <= free_t < occ_t <= 1.0):
        raise MapFormatError(
            f"{path}: keys 'free_thresh' {free_t!r} / 'occupied_thresh' {occ_t!r} must satisfy "
            "0 <= free_thresh < occupied_thresh <= 1"
        )
    return Nav2MapYaml(
        path=path, image=image_path, mode=mode, resolution=res, origin=(ox, oy, 0.0),
        negate=negate, occupied_thresh=occ_t, free_thresh=free_t,
    )


# ====================================================================== image files
_PNM_WHITESPACE = b" \t\r\n\x0b\x0c"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_HEADER_BYTES = 65536  # enough for any header and its comments


@contextlib.contextmanager
def quiet_native_stderr() -> Iterator[list[str]]:
    """Capture what native code (OpenCV, libpng, ffmpeg) writes to file descriptor 2.

    Their warnings would otherwise print ahead of the command line's one error line. Yields a
    list that, once the block has ended, holds the captured non-empty lines, for a message to
    quote (:func:`native_reason`). Python's own ``sys.stderr`` is flushed first, so nothing of
    ours is swallowed.
    """
    lines: list[str] = []
    with contextlib.suppress(Exception):
        sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2 (a daemon): nothing to keep quiet
        yield lines
        return
    try:
        with tempfile.TemporaryFile() as tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                yield lines
            finally:
                os.dup2(saved, 2)
                tmp.seek(0)
                text = tmp.read(_HEADER_BYTES).decode("utf-8", errors="replace")
                lines.extend(ln.strip() for ln in text.splitlines() if ln.strip())
    finally:
        os.close(saved)


def native_reason(lines: Sequence[str]) -> str:
    """The last captured native line without its logger prefixes, e.g. ``'moov atom not
    found'`` from ``'[mov,mp4,m4a @ 0x55...] moov atom not found'``; ``''`` if none."""
    for line in reversed(lines):
        text = re.sub(r"^(?:\[[^\]]*\]\s*)+", "", line)  # [ERROR:0@0.01], [mov @ 0x..]
        text = re.sub(r"^global \S+:\d+ \S+ ", "", text)  # OpenCV's "global file.cpp:296 f"
        if text.strip():
            return " ".join(text.split())[:200]
    return ""


def _pnm_header(head: bytes) -> tuple[bytes, list[int], int]:
    """``(magic, [width, height(, maxval)], raster offset)`` of a PNM header; ValueError."""
    magic = head[:2]
    want = 2 if magic in (b"P1", b"P4") else 3
    tokens: list[int] = []
    pos = 2
    while len(tokens) < want:
        while pos < len(head):  # whitespace and '#' comments between the tokens
            if head[pos] in _PNM_WHITESPACE:
                pos += 1
            elif head[pos:pos + 1] == b"#":
                nl = head.find(b"\n", pos)
                pos = len(head) if nl < 0 else nl + 1
            else:
                break
        begin = pos
        while pos < len(head) and head[pos] not in _PNM_WHITESPACE and head[pos] != ord("#"):
            pos += 1
        token = head[begin:pos]
        if not token.isdigit():
            raise ValueError(f"bad header field {token[:20]!r}" if token else "short header")
        tokens.append(int(token))
    return magic, tokens, pos + 1  # one whitespace byte ends the header


def read_image_header(path: str | os.PathLike, *, what: str = "image") -> tuple[int, int,
                                                                               int | None]:
    """``(width, height, maxval)`` from an image file's header, before any pixel is decoded.

    A PNM (PBM/PGM/PPM) or PNG header is read here; other formats through Pillow's lazy
    ``Image.open`` when it knows them. ``maxval`` is the PNM's full-intensity value (P2, P3,
    P5, P6; nav2's GraphicsMagick scales by it, OpenCV does not), else ``None``.

    Raises
    ------
    MapFormatError
        Naming ``what`` and the file: a PNM/PNG whose header is malformed, a binary PNM shorter
        than its header says (``header says 100000x100000 but the file holds 64 bytes of
        pixels``) or an image above the cell budget (:func:`egomod.grid.check_cell_budget`).
        A format neither reader knows passes unchecked (OpenCV then decides).
    """
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(_HEADER_BYTES)
    size = path.stat().st_size
    maxval = None
    if len(head) >= 2 and head[:1] == b"P" and head[1:2] in b"123456":
        try:
            magic, tokens, offset = _pnm_header(head)
        except ValueError as exc:
            raise MapFormatError(f"{what} {path}: not a valid PNM image ({exc})") from None
        width, height = tokens[:2]
        if magic not in (b"P1", b"P4"):
            maxval = tokens[2]
            if not 1 <= maxval <= 65535:
                raise MapFormatError(f"{what} {path}: bad maxval {maxval} (1..65535)")
        if width < 1 or height < 1:
            raise MapFormatError(f"{what} {path}: header says {width}x{height} pixels")
        if magic in (b"P4", b"P5", b"P6"):  # binary rasters: the size is known exactly
            sample = 1 if magic == b"P4" or maxval < 256 else 2
            need = (-(-width // 8) * height if magic == b"P4" else
                    width * height * sample * (3 if magic == b"P6" else 1))
            have = max(0, size - offset)
            if have < need:
                raise MapFormatError(
                    f"{what} {path}: header says {width}x{height} but the file holds {have:,} "
                    f"bytes of pixels, not {need:,} (truncated?)"
                )
    elif head[:8] == _PNG_SIGNATURE:
        if len(head) < 24 or head[12:16] != b"IHDR":
            raise MapFormatError(f"{what} {path}: not a valid PNG (its first chunk is not IHDR)")
        width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
        if width < 1 or height < 1:
            raise MapFormatError(f"{what} {path}: PNG header says {width}x{height} pixels")
    else:
        try:
            import warnings

            from PIL import Image

            limit, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None  # we judge the size
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    with Image.open(path) as im:
                        width, height = im.size
            finally:
                Image.MAX_IMAGE_PIXELS = limit
        except Exception:  # not a format Pillow knows (or no Pillow): OpenCV decides
            return 0, 0, None
    try:
        check_cell_budget(height, width, what=f"{what} {path}",
                          shape=f"{width}x{height} pixels")
    except EgoModError as exc:
        raise MapFormatError(str(exc)) from None
    return width, height, maxval


def _read_image(path: Path) -> tuple[np.ndarray, int]:
    """Pixels of an image file in *image* row order and the value of full intensity.

    Returns ``(pixels, maxval)``: ``pixels`` is ``(H, W)`` or ``(H, W, C)`` (OpenCV channel
    order, alpha last), uint8 or uint16. The header is checked first
    (:func:`read_image_header`: truncation, the cell budget), and OpenCV's own messages are
    captured into the error, so a bad image is one line.
    """
    import cv2

    if not path.is_file():
        raise MapFormatError(f"map image {path} does not exist")
    _, _, pnm = read_image_header(path, what="map image")
    error = ""
    with quiet_native_stderr() as noise:
        try:
            img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        except cv2.error as exc:  # e.g. above OpenCV's own pixel limit
            m = re.search(r"\)\s*(.+?)\s+in function", str(exc), re.S)
            img, error = None, f"OpenCV: {' '.join((m.group(1) if m else 'error').split())}"
    if img is None:
        reason = error or native_reason(noise)
        raise MapFormatError(f"map image {path} cannot be decoded (not a PGM/PNG/... image?)"
                             + (f": {reason}" if reason else ""))
    if img.dtype == np.uint8:
        maxval = 255
    elif img.dtype == np.uint16:
        maxval = 65535
    else:
        raise MapFormatError(f"map image {path}: unsupported sample type {img.dtype}")
    if pnm is not None:
        maxval = pnm
    return img, maxval


def decode_nav2_image(
    pixels: np.ndarray,
    *,
    mode: str = "trinary",
    negate: bool = False,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
    maxval: int = 255,
) -> np.ndarray:
    """Occupancy values of image pixels, exactly as nav2's ``loadMapFromFile``.

    Parameters
    ----------
    pixels
        ``(H, W)`` grey or ``(H, W, C)`` with ``C`` = 1 (grey), 2 (grey + alpha), 3 (colour) or
        4 (colour + alpha), integer samples in ``[0, maxval]``. The colour channels are
        averaged, so their order does not matter; alpha is the last channel (maxval = opaque).
    mode, negate, occupied_thresh, free_thresh
        As in the map YAML.
    maxval
        Full-intensity sample value (255 for 8-bit, 65535 for 16-bit images).

    Returns
    -------
    numpy.ndarray
        ``(H, W)`` int8 in the *same* row order as ``pixels``: ``-1`` unknown or ``0..100``.

    Notes
    -----
    With ``shade`` the mean of the three colour channels divided by ``maxval`` (a grey pixel
    counts as three equal channels) and ``occ = shade if negate else 1 - shade``:

    * trinary: ``100`` if ``occupied_thresh < occ``, else ``0`` if ``occ < free_thresh``,
      else ``-1``; an image *with* an alpha channel averages alpha in as a fourth channel
      (nav2 keeps this for backward compatibility, so a transparent pixel reads darker);
    * scale: ``-1`` where alpha is not fully opaque, else as trinary but the values between
      the thresholds become ``rint((occ - free) / (occupied - free) * 100)``;
    * raw: ``p = round(shade * 255)`` (half away from zero); ``p`` if ``0 <= p <= 100``, else
      ``-1``. Raw ignores ``negate`` and the thresholds.
    """
    if mode not in MAP_MODES:
        raise InvalidArgumentError(f"mode must be one of {list(MAP_MODES)}, got {mode!r}")
    px = np.asarray(pixels)
    if px.ndim == 2:
        px = px[:, :, None]
    if px.ndim != 3 or px.shape[2] not in (1, 2, 3, 4):
        raise InvalidArgumentError(f"pixels must be (H, W) or (H, W, 1..4), got {px.shape}")
    px = px.astype(np.float64)
    channels = px.shape[2]
    has_alpha = channels in (2, 4)
    alpha = px[:, :, -1] if has_alpha else None
    # Magick gives a grey pixel three equal colour channels; sum them the same way.
    colour_sum = px[:, :, :3].sum(axis=2) if channels >= 3 else 3.0 * px[:, :, 0]

    if mode == "trinary" and has_alpha:
        shade = (colour_sum + alpha) / 4.0 / maxval
    else:
        shade = colour_sum / 3.0 / maxval

    if mode == "raw":
        x = shade * 255.0
        fl = np.floor(x)
        p = np.where(x - fl >= 0.5, fl + 1.0, fl)  # std::round: half away from zero (x >= 0)
        return np.where((p >= FREE) & (p <= OCCUPIED), p, UNKNOWN).astype(np.int8)

    occ = shade if negate else 1.0 - shade
    out = np.full(occ.shape, UNKNOWN, dtype=np.int8)
    is_occ = occupied_thresh < occ
    is_free = ~is_occ & (occ < free_thresh)
    out[is_occ] = OCCUPIED
    out[is_free] = FREE
    if mode == "scale":
        between = ~is_occ & ~is_free
        scaled = np.rint((occ - free_thresh) / (occupied_thresh - free_thresh) * 100.0)
        out[between] = scaled[between].astype(np.int8)
        if has_alpha:
            out[alpha != maxval] = UNKNOWN
    return out


# ====================================================================== OccupancyMap
@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """An occupancy grid: nav2 ``OccupancyGrid`` values on a :class:`~egomod.grid.GridSpec`.

    Parameters
    ----------
    data
        ``(rows, cols)`` int8: ``-1`` unknown, ``0`` free, ``100`` occupied, values between
        are occupancy percentages (scale or raw mode maps). Row 0 is the lowest y. Stored as a
        read-only copy.
    grid
        The grid; ``grid.shape == data.shape``.
    source
        The YAML file the map was loaded from, if any (for messages).

    Notes
    -----
    :attr:`occupied` is ``data == 100`` (nav2 costmap_2d's static layer marks exactly these
    lethal at its default ``lethal_cost_threshold`` 100), :attr:`free` is ``data == 0`` and
    :attr:`unknown` is ``data == -1``. The intermediate values 1..99 of a scale/raw map are
    none of the three; :attr:`occupancy` gives them as probabilities.
    """

    data: np.ndarray
    grid: GridSpec
    source: Path | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.grid, GridSpec):
            raise InvalidArgumentError(f"grid must be a GridSpec, got {type(self.grid).__name__}")
        a = np.asarray(self.data)
        if a.shape != self.grid.shape:
            raise InvalidArgumentError(
                f"occupancy data has shape {a.shape}, grid has shape {self.grid.shape}"
            )
        if a.dtype.kind not in "iu":
            raise InvalidArgumentError(f"occupancy data must be integers, got dtype {a.dtype}")
        bad = (a < UNKNOWN) | (a > OCCUPIED)
        if np.any(bad):
            raise InvalidArgumentError(
                f"occupancy values must be -1 or 0..100, got {np.unique(a[bad])[:5].tolist()}"
            )
        a = a.astype(np.int8, copy=True)
        a.setflags(write=False)
        object.__setattr__(self, "data", a)

    # ------------------------------------------------------------------ views
    @property
    def occupied(self) -> np.ndarray:
        """``(rows, cols)`` bool: lethal cells, ``data == 100``."""
        return self.data == OCCUPIED

    @property
    def free(self) -> np.ndarray:
        """``(rows, cols)`` bool: free cells, ``data == 0``."""
        return self.data == FREE

    @property
    def unknown(self) -> np.ndarray:
        """``(rows, cols)`` bool: unknown cells, ``data == -1``."""
        return self.data == UNKNOWN

    @property
    def occupancy(self) -> np.ndarray:
        """``(rows, cols)`` float64 occupancy probability ``data / 100``; NaN where unknown."""
        p = self.data.astype(np.float64) / 100.0
        p[self.unknown] = np.nan
        return p

    def is_free(self, x, y) -> np.ndarray:
        """Whether world points ``(x, y)`` [m] fall in free cells (False off the grid).

        Vectorised over broadcastable arrays; non-finite points are not free.
        """
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        ok = self.grid.contains(x, y)
        out = np.zeros(x.shape, dtype=bool)
        if np.any(ok):
            i, j = self.grid.world_to_cell(x[ok], y[ok])
            out[ok] = self.free[i, j]
        return out

    def __repr__(self) -> str:
        g = self.grid
        return (
            f"OccupancyMap(shape={g.shape}, resolution={g.resolution}, origin={g.origin}, "
            f"free={int(self.free.sum())}, occupied={int(self.occupied.sum())}, "
            f"unknown={int(self.unknown.sum())})"
        )

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(
        cls, occupied, *, grid: GridSpec, unknown=None
    ) -> OccupancyMap:
        """A trinary map from boolean masks.

        Parameters
        ----------
        occupied
            ``(rows, cols)`` bool, True = occupied (100); the rest is free (0).
        grid
            The grid; its shape must match the masks.
        unknown
            Optional ``(rows, cols)`` bool, True = unknown (-1). Must not overlap ``occupied``.
        """
        occ = np.asarray(occupied)
        if occ.dtype != bool:
            raise InvalidArgumentError(f"occupied must be a bool array, got dtype {occ.dtype}")
        if occ.shape != grid.shape:
            raise InvalidArgumentError(
                f"occupied has shape {occ.shape}, grid has shape {grid.shape}"
            )
        data = np.where(occ, OCCUPIED, FREE).astype(np.int8)
        if unknown is not None:
            unk = np.asarray(unknown)
            if unk.dtype != bool or unk.shape != grid.shape:
                raise InvalidArgumentError(
                    f"unknown must be a bool array of shape {grid.shape}, got {unk.dtype} "
                    f"{unk.shape}"
                )
            if np.any(unk & occ):
                raise InvalidArgumentError(
                    f"{int((unk & occ).sum())} cell(s) are marked both occupied and unknown"
                )
            data[unk] = UNKNOWN
        return cls(data=data, grid=grid)

    @classmethod
    def load(cls, yaml_path: str | os.PathLike) -> OccupancyMap:
        """Load a nav2 ``map_server`` map (YAML sidecar + PGM/PNG/... image).

        The image is decoded by :func:`decode_nav2_image` (nav2's rules) and flipped into grid
        row order; the grid has origin ``(origin[0], origin[1])``, the YAML's resolution and
        shape ``(image height, image width)``.

        Raises
        ------
        MapFormatError
            For a bad YAML (see :func:`read_nav2_yaml`) or a missing/undecodable image.
        """
        meta = read_nav2_yaml(yaml_path)
        pixels, maxval = _read_image(meta.image)
        values = decode_nav2_image(
            pixels, mode=meta.mode, negate=meta.negate, occupied_thresh=meta.occupied_thresh,
            free_thresh=meta.free_thresh, maxval=maxval,
        )
        h, w = values.shape
        grid = GridSpec(origin=meta.origin[:2], resolution=meta.resolution, shape=(h, w))
        return cls(data=_flip_image_rows(values), grid=grid, source=meta.path)

    # ------------------------------------------------------------------ writing
    def to_trinary_image(self) -> np.ndarray:
        """``(rows, cols)`` uint8 map_saver pixels in *image* row order (row 0 at the top).

        free (``data <= 10``) → 254, occupied (``data >= 65``) → 0, everything else (unknown,
        intermediate values) → 205, with map_saver's rule ``rint(thresh * 100)`` on the
        thresholds written by :meth:`save`.
        """
        free_int = round(SAVE_FREE_THRESH * 100)
        occ_int = round(SAVE_OCCUPIED_THRESH * 100)
        d = self.data
        img = np.full(d.shape, PGM_UNKNOWN, dtype=np.uint8)
        img[(d >= 0) & (d <= free_int)] = PGM_FREE
        img[(d >= occ_int) & (d <= OCCUPIED)] = PGM_OCCUPIED
        return _flip_image_rows(img)

    def save(self, yaml_path: str | os.PathLike, image_name: str | None = None) -> Path:
        """Write the map as a nav2 trinary map: a P5 PGM and its YAML sidecar.

        Pixels as map_saver writes them (see :meth:`to_trinary_image`); the YAML has
        ``occupied_thresh`` 0.65 and ``free_thresh`` 0.1 so that the 0/100/-1 cells read back
        identically (map_saver's own ``free_thresh`` 0.25 would read 205 back as free). Both
        files are written atomically; the image goes next to the YAML.

        Parameters
        ----------
        yaml_path
            The YAML file to write; its folder must exist.
        image_name
            File name of the image (default: the YAML's stem + ``.pgm``); a plain name, no
            folder.

        Returns
        -------
        pathlib.Path
            ``yaml_path``.
        """
        yaml_path = Path(yaml_path)
        if image_name is None:
            image_name = yaml_path.stem + ".pgm"
        if not image_name or Path(image_name).name != image_name:
            raise InvalidArgumentError(
                f"image_name must be a plain file name (no folder), got {image_name!r}"
            )
        if not yaml_path.parent.is_dir():
            raise InvalidArgumentError(f"folder {yaml_path.parent} does not exist")
        img = self.to_trinary_image()
        h, w = img.shape
        with atomic_write(yaml_path.parent / image_name, "wb") as fh:
            fh.write(b"P5\n%d %d\n255\n" % (w, h))
            fh.write(img.tobytes())
        g = self.grid
        # repr() of a float is its shortest round-trip form: the YAML reads back bit-exact.
        text = (
            f"image: {image_name}\n"
            "mode: trinary\n"
            f"resolution: {g.resolution!r}\n"
            f"origin: [{g.origin[0]!r}, {g.origin[1]!r}, 0.0]\n"
            "negate: 0\n"
            f"occupied_thresh: {SAVE_OCCUPIED_THRESH!r}\n"
            f"free_thresh: {SAVE_FREE_THRESH!r}\n"
        )
        with atomic_write(yaml_path, "w") as fh:
            fh.write(text)
        return yaml_path


# ====================================================================== places
class UnknownPlaceError(MapFormatError, KeyError):
    """A place name that the site does not define (the message lists the known names)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


@dataclass(frozen=True)
class Place:
    """A named place of a site.

    Attributes
    ----------
    name
        The key in ``places.yaml``.
    x, y
        Position in the world frame [m].
    yaw
        Optional heading [rad], counter-clockwise from +x; ``None`` when not given.
    description
        Free text (may be empty).
    """

    name: str
    x: float
    y: float
    yaw: float | None = None
    description: str = ""

    @property
    def xy(self) -> tuple[float, float]:
        """``(x, y)`` [m]."""
        return (self.x, self.y)


def load_places(path: str | os.PathLike) -> dict[str, Place]:
    """Load a ``places.yaml``: ``name: {x: .., y: .., yaw: .. (rad, optional), description: ..}``.

    Returns
    -------
    dict[str, Place]
        In file order.

    Raises
    ------
    MapFormatError
        Naming the file and the place for an unknown key, a missing ``x``/``y``, a non-finite
        or non-numeric coordinate, or a non-string description.
    """
    path = Path(path)
    doc = _load_yaml_mapping(path, "places")
    places: dict[str, Place] = {}
    for name, entry in doc.items():
        where = f"{path}: place {name!r}"
        if not isinstance(name, str) or not name:
            raise MapFormatError(f"{where}: a place name must be a non-empty string")
        if not isinstance(entry, dict):
            raise MapFormatError(f"{where}: must be a mapping with x, y, got {entry!r}")
        _check_keys(entry, where=where, required={"x", "y"}, optional={"yaw", "description"})
        x = _finite_float(entry["x"], f"{where} key 'x'")
        y = _finite_float(entry["y"], f"{where} key 'y'")
        yaw = entry.get("yaw")
        if yaw is not None:
            yaw = _finite_float(yaw, f"{where} key 'yaw'")
        desc = entry.get("description", "")
        if desc is None:
            desc = ""
        if not isinstance(desc, str):
            raise MapFormatError(f"{where} key 'description' must be text, got {desc!r}")
        places[name] = Place(name=name, x=x, y=y, yaw=yaw, description=desc)
    return places


def resolve_place(places: Mapping[str, Place], name: str) -> Place:
    """The place called ``name``.

    Raises
    ------
    UnknownPlaceError
        (a :class:`MapFormatError` and a :class:`KeyError`) listing the known names.
    """
    try:
        return places[name]
    except KeyError:
        raise UnknownPlaceError(
            f"unknown place {name!r}; known places: {', '.join(sorted(places)) or '(none)'}"
        ) from None


# ====================================================================== site geometry
@dataclass(frozen=True)
class Wall:
    """A wall: a polyline of centre-line points [m] drawn with a thickness [m].

    The ends are flat (cut square at the end points), so a door between two walls on one line
    is exactly as wide as the gap between their end points; corners are mitred. Draw a corner
    inside one polyline, or let one wall end on the other's centre line (a T-joint).
    """

    points: tuple[tuple[float, float], ...]
    thickness: float
    group: str

    @cached_property
    def polygon(self) -> Polygon:
        """The wall's footprint (the buffered polyline)."""
        line = shapely.LineString(self.points)
        return line.buffer(self.thickness / 2.0, cap_style="flat", join_style="mitre")


@dataclass(frozen=True)
class Furniture:
    """A piece of furniture: a polygon [m] with a ``name`` and a ``kind`` (desk, bed, ...)."""

    name: str
    kind: str
    polygon: Polygon


_SITE_KEYS = {"name", "description", "outline", "wall_thickness", "walls", "furniture"}


def _points(v: Any, where: str, *, min_len: int) -> tuple[tuple[float, float], ...]:
    if not isinstance(v, list) or len(v) < min_len:
        raise MapFormatError(f"{where}: expected a list of at least {min_len} [x, y] points")
    pts = []
    for p in v:
        if not isinstance(p, list) or len(p) != 2:
            raise MapFormatError(f"{where}: a point must be [x, y], got {p!r}")
        pts.append((_finite_float(p[0], where), _finite_float(p[1], where)))
    return tuple(pts)


def _name(v: Any, where: str) -> str:
    if not isinstance(v, str) or not v.strip():
        raise MapFormatError(f"{where}: expected a non-empty name, got {v!r}")
    return v


@dataclass(frozen=True, eq=False)
class SiteGeometry:
    """A building in metres: outline, walls and furniture (a ``site.yaml``).

    Attributes
    ----------
    name
        Site name.
    outline
        The building's inside, a polygon [m]; its boundary is the wall group ``"outer"``.
    walls
        Interior walls (thick polylines). Doors are simply the gaps between them.
    furniture
        Obstacles inside the building (desks, beds, chairs, reception desk, ...).
    description
        Free text.
    source
        The ``site.yaml`` the geometry came from, if any.

    Notes
    -----
    ``site.yaml``::

        name: office
        description: ...
        outline: [[0, 0], [14, 0], [14, 9], [0, 9]]     # metres, world frame
        wall_thickness: 0.3                              # default for walls [m]
        walls:
          - {group: partition, points: [[0, 2.85], [1.2, 2.85]], thickness: 0.3}
        furniture:
          - {name: desk_1, kind: desk, box: [1.5, 8.2, 3.1, 9.0]}      # xmin ymin xmax ymax
          - {name: table, kind: table, polygon: [[..], [..], [..]]}

    Every mapping's keys are checked; an unknown key is a :class:`MapFormatError`.
    """

    name: str
    outline: Polygon
    walls: tuple[Wall, ...] = ()
    furniture: tuple[Furniture, ...] = ()
    description: str = ""
    source: Path | None = None

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, site_dir_or_yaml: str | os.PathLike) -> SiteGeometry:
        """Load ``site.yaml`` from a site folder (or the YAML file itself)."""
        p = Path(site_dir_or_yaml)
        if p.is_dir():
            p = p / "site.yaml"
        doc = _load_yaml_mapping(p, "site")
        return cls.from_dict(doc, source=p, default_name=p.parent.name)

    @classmethod
    def from_dict(
        cls, d: Mapping[str, Any], *, source: str | os.PathLike | None = None,
        default_name: str = "site",
    ) -> SiteGeometry:
        """Build from the mapping of a ``site.yaml`` (see the class notes for the keys)."""
        src = str(source) if source is not None else "<site>"
        if not isinstance(d, Mapping):
            raise MapFormatError(f"{src}: a site must be a mapping, got {d!r}")
        _check_keys(d, where=src, required={"outline"}, optional=_SITE_KEYS - {"outline"})
        name = _name(d.get("name", default_name), f"{src}: key 'name'")
        desc = d.get("description", "") or ""
        if not isinstance(desc, str):
            raise MapFormatError(f"{src}: key 'description' must be text")

        outline = Polygon(_points(d["outline"], f"{src}: key 'outline'", min_len=3))
        if not outline.is_valid or outline.area <= 0:
            raise MapFormatError(
                f"{src}: key 'outline' is not a simple polygon with area "
                f"({shapely.is_valid_reason(outline)})"
            )

        default_t = d.get("wall_thickness", DEFAULT_WALL_THICKNESS)
        default_t = _finite_float(default_t, f"{src}: key 'wall_thickness'")
        if default_t <= 0:
            raise MapFormatError(f"{src}: key 'wall_thickness' must be > 0 m, got {default_t}")

        walls_in = d.get("walls", []) or []
        if not isinstance(walls_in, list):
            raise MapFormatError(f"{src}: key 'walls' must be a list")
        walls = []
        for k, w in enumerate(walls_in):
            where = f"{src}: walls[{k}]"
            if not isinstance(w, dict):
                raise MapFormatError(f"{where}: must be a mapping with points and group")
            _check_keys(w, where=where, required={"points", "group"}, optional={"thickness"})
            t = _finite_float(w.get("thickness", default_t), f"{where} key 'thickness'")
            if t <= 0:
                raise MapFormatError(f"{where} key 'thickness' must be > 0 m, got {t}")
            pts = _points(w["points"], f"{where} key 'points'", min_len=2)
            if any(a == b for a, b in zip(pts[:-1], pts[1:], strict=True)):
                raise MapFormatError(f"{where} key 'points' repeats a point")
            walls.append(Wall(points=pts, thickness=t, group=_name(w["group"], where)))

        furn_in = d.get("furniture", []) or []
        if not isinstance(furn_in, list):
            raise MapFormatError(f"{src}: key 'furniture' must be a list")
        furniture = []
        seen: set[str] = set()
        for k, f in enumerate(furn_in):
            where = f"{src}: furniture[{k}]"
            if not isinstance(f, dict):
                raise MapFormatError(f"{where}: must be a mapping with name, kind, box|polygon")
            _check_keys(f, where=where, required={"name", "kind"}, optional={"polygon", "box"})
            fname = _name(f["name"], f"{where} key 'name'")
            where = f"{src}: furniture {fname!r}"
            if fname in seen:
                raise MapFormatError(f"{where}: duplicate furniture name")
            seen.add(fname)
            if ("polygon" in f) == ("box" in f):
                raise MapFormatError(f"{where}: give exactly one of 'box' or 'polygon'")
            if "box" in f:
                b = f["box"]
                if not isinstance(b, list) or len(b) != 4:
                    raise MapFormatError(f"{where} key 'box' must be [xmin, ymin, xmax, ymax]")
                x0, y0, x1, y1 = (_finite_float(v, f"{where} key 'box'") for v in b)
                if not (x1 > x0 and y1 > y0):
                    raise MapFormatError(f"{where} key 'box' needs xmax > xmin, ymax > ymin")
                poly = shapely.box(x0, y0, x1, y1)
            else:
                poly = Polygon(_points(f["polygon"], f"{where} key 'polygon'", min_len=3))
                if not poly.is_valid or poly.area <= 0:
                    raise MapFormatError(f"{where} key 'polygon' is not a simple polygon")
            furniture.append(Furniture(name=fname, kind=_name(f["kind"], where), polygon=poly))
        return cls(
            name=name, outline=outline, walls=tuple(walls), furniture=tuple(furniture),
            description=desc, source=Path(source) if source is not None else None,
        )

    # ------------------------------------------------------------------ derived geometry
    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the outline [m]."""
        return tuple(float(v) for v in self.outline.bounds)

    @cached_property
    def walkable(self) -> Polygon | MultiPolygon:
        """Outline minus walls minus furniture: the free floor (JuPedSim's walkable area).

        Coordinates are snapped to a 1 µm grid so that pieces meant to touch (a desk against a
        wall) leave no floating-point slivers.
        """
        obstacles = [w.polygon for w in self.walls] + [f.polygon for f in self.furniture]
        area = self.outline
        if obstacles:
            area = shapely.difference(area, shapely.union_all(obstacles))
        area = shapely.set_precision(area, 1e-6)
        area = shapely.normalize(area)
        shapely.prepare(area)
        return area

    def is_walkable(self, x, y) -> np.ndarray:
        """Whether points ``(x, y)`` [m] lie strictly inside :attr:`walkable`. Vectorised."""
        return shapely.contains_xy(self.walkable, np.asarray(x, float), np.asarray(y, float))

    def wall_segments(self) -> tuple[np.ndarray, np.ndarray]:
        """The straight edges of the walkable area's boundary and their wall groups.

        Returns
        -------
        segments
            ``(S, 2, 2)`` float64, ``segments[s] = [[x0, y0], [x1, y1]]`` [m], oriented so that
            the walkable floor lies on the *left* of ``p0 → p1`` (outer rings counter-
            clockwise, the rings around obstacles clockwise). Consecutive collinear edges of
            one group are merged into one segment.
        groups
            ``(S,)`` str: ``"outer"`` for the outline, a wall's ``group``, or a furniture's
            ``kind``: the obstacle whose boundary the segment lies on.
        """
        walk = self.walkable
        polys = list(walk.geoms) if isinstance(walk, MultiPolygon) else [walk]
        sources = [self.outline.boundary] + [w.polygon.boundary for w in self.walls]
        sources += [f.polygon.boundary for f in self.furniture]
        names = [OUTER_GROUP] + [w.group for w in self.walls] + [f.kind for f in self.furniture]
        sources_arr = np.asarray(sources, dtype=object)

        out_segs: list[np.ndarray] = []
        out_groups: list[str] = []
        for poly in polys:
            poly = orient(poly, sign=1.0)
            for ring in (poly.exterior, *poly.interiors):
                pts = np.asarray(ring.coords)[:, :2]
                segs = np.stack([pts[:-1], pts[1:]], axis=1)  # (E, 2, 2)
                segs = segs[np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1) > 1e-9]
                if len(segs) == 0:
                    continue
                mids = shapely.points(segs.mean(axis=1))
                # The obstacle that made an edge is the one whose boundary passes its midpoint.
                dist = shapely.distance(mids[:, None], sources_arr[None, :])  # (E, K)
                grp = [names[k] for k in np.argmin(dist, axis=1)]
                merged_s, merged_g = _merge_collinear(segs, grp)
                out_segs.extend(merged_s)
                out_groups.extend(merged_g)
        segs_arr = np.asarray(out_segs, dtype=np.float64).reshape(-1, 2, 2)
        return segs_arr, np.asarray(out_groups, dtype=str)

    # ------------------------------------------------------------------ raster
    def grid(self, resolution: float = DEFAULT_RESOLUTION, *, margin: int = 1) -> GridSpec:
        """The raster grid: outline bounds snapped out to the resolution, plus ``margin`` cells.

        The origin is ``floor(min / r) · r − margin · r`` per axis, so grids of one site at one
        resolution always align; the margin ring holds the outline's walls as occupied cells
        (so an inflation layer sees them, and no free cell touches the map edge).
        """
        r = float(resolution)
        if not (math.isfinite(r) and r > 0):
            raise InvalidArgumentError(f"resolution must be finite and > 0 m, got {resolution!r}")
        if isinstance(margin, bool) or int(margin) != margin or margin < 0:
            raise InvalidArgumentError(f"margin must be an integer >= 0 cells, got {margin!r}")
        xmin, ymin, xmax, ymax = self.bounds
        # The 1e-9 keeps 0.6 / 0.3 = 1.9999999999999998 from flooring to 1.
        i0 = math.floor(xmin / r + 1e-9) - margin
        j0 = math.floor(ymin / r + 1e-9) - margin
        x0, y0 = round(i0 * r, 9), round(j0 * r, 9)
        cols = math.ceil((xmax - x0) / r - 1e-9) + margin
        rows = math.ceil((ymax - y0) / r - 1e-9) + margin
        return GridSpec(origin=(x0, y0), resolution=r, shape=(rows, cols))

    def walkable_fraction(self, grid: GridSpec) -> np.ndarray:
        """``(rows, cols)`` float64: the fraction of each cell's square inside :attr:`walkable`."""
        x0, y0 = grid.origin
        r = grid.resolution
        jj, ii = np.meshgrid(np.arange(grid.cols), np.arange(grid.rows))
        xa, ya = x0 + jj * r, y0 + ii * r
        boxes = shapely.box(xa, ya, xa + r, ya + r)  # (rows, cols)
        walk = self.walkable
        frac = np.zeros(grid.shape, dtype=np.float64)
        inside = shapely.contains(walk, boxes)
        frac[inside] = 1.0
        edge = ~inside & shapely.intersects(walk, boxes)
        if np.any(edge):
            frac[edge] = shapely.area(shapely.intersection(boxes[edge], walk)) / (r * r)
        return frac

    def rasterize(
        self, resolution: float = DEFAULT_RESOLUTION, *, margin: int = 1
    ) -> OccupancyMap:
        """The occupancy raster: a cell is free iff MORE than half its square is walkable.

        Everything else is occupied; there are no unknown cells. The grid is :meth:`grid`.

        Notes
        -----
        No leak through walls: with a wall of thickness ``t >= r`` (the resolution) along an
        axis, a cell that straddles it is at most half walkable, and two cells on opposite
        sides in adjacent rows would need more than ``r/2`` of floor each, i.e. ``t < r``; so
        no two free cells that touch (8-neighbours) lie on opposite sides. The same holds at
        L- and T-joints of such walls, and exactly-half cells count as occupied (with a
        1e-9 tolerance on the area). Oblique walls need ``t >= √2 · r`` for the same
        guarantee with 8-connectivity (a 45° wall of thickness ``r`` lets two diagonal cells
        touch at a corner).
        """
        grid = self.grid(resolution, margin=margin)
        frac = self.walkable_fraction(grid)
        free = frac > 0.5 + _HALF_TOL
        return OccupancyMap.from_arrays(~free, grid=grid)


def _merge_collinear(segs: np.ndarray, groups: list[str]) -> tuple[list[np.ndarray], list[str]]:
    """Merge consecutive collinear same-group edges of one closed ring."""
    n = len(segs)
    d = segs[:, 1] - segs[:, 0]
    u = d / np.linalg.norm(d, axis=1, keepdims=True)

    def joins(a: int, b: int) -> bool:  # does edge b continue edge a straight on?
        cross = u[a, 0] * u[b, 1] - u[a, 1] * u[b, 0]
        return groups[a] == groups[b] and abs(cross) < 1e-9 and float(u[a] @ u[b]) > 0

    # Start at an edge that does not continue its predecessor, so runs do not wrap around.
    # (A closed ring always has such an edge; 0 is a safe fallback.)
    start = next((k for k in range(n) if not joins((k - 1) % n, k)), 0)
    out_s: list[np.ndarray] = []
    out_g: list[str] = []
    order = [(start + m) % n for m in range(n)]
    run_start = order[0]
    prev = order[0]
    for k in order[1:]:
        if joins(prev, k):
            prev = k
            continue
        out_s.append(np.array([segs[run_start, 0], segs[prev, 1]]))
        out_g.append(groups[run_start])
        run_start = prev = k
    out_s.append(np.array([segs[run_start, 0], segs[prev, 1]]))
    out_g.append(groups[run_start])
    return out_s, out_g


# ====================================================================== sites on disk
@dataclass(frozen=True, eq=False)
class Site:
    """A site folder: its geometry, its committed occupancy raster and its places.

    Attributes
    ----------
    name
        The folder name.
    directory
        The site folder (``maps/<site>``).
    geometry
        From ``site.yaml``.
    occupancy
        From ``map.yaml`` (the committed raster of the geometry).
    places
        From ``places.yaml``.
    """

    name: str
    directory: Path
    geometry: SiteGeometry
    occupancy: OccupancyMap
    places: dict[str, Place]

    @classmethod
    def load(cls, site: str | os.PathLike) -> Site:
        """Load a site by shipped name (``"office"``) or by folder path."""
        d = resolve_site(site)
        return cls(
            name=d.name,
            directory=d,
            geometry=SiteGeometry.load(d),
            occupancy=OccupancyMap.load(d / "map.yaml"),
            places=load_places(d / "places.yaml"),
        )

    def place(self, name: str) -> Place:
        """The place called ``name`` (:class:`UnknownPlaceError` lists the known ones)."""
        return resolve_place(self.places, name)


def rasterize_site(
    site_dir: str | os.PathLike, *, resolution: float = DEFAULT_RESOLUTION
) -> OccupancyMap:
    """Regenerate ``map.yaml`` + ``map.pgm`` of a site folder from its ``site.yaml``.

    Returns the raster that was written.
    """
    d = Path(site_dir)
    occ = SiteGeometry.load(d).rasterize(resolution)
    occ.save(d / "map.yaml", image_name="map.pgm")
    return occ


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m egomod.maps rasterize SITE_DIR [--resolution R]``."""
    p = argparse.ArgumentParser(prog="python -m egomod.maps", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("rasterize", help="regenerate map.yaml/map.pgm from site.yaml")
    r.add_argument("site_dir", nargs="+", type=Path)
    r.add_argument("--resolution", type=float, default=DEFAULT_RESOLUTION,
                   help=f"cell side in metres (default {DEFAULT_RESOLUTION})")
    args = p.parse_args(argv)
    try:
        for d in args.site_dir:
            occ = rasterize_site(d, resolution=args.resolution)
            print(f"{d / 'map.yaml'}: {occ!r}")
    except EgoModError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
