"""The one grid convention of the project: :class:`GridSpec`.

A grid is an axis-aligned raster over the world frame (metres, x right, y up):

* ``origin = (x0, y0)`` is the *lower-left corner* of cell ``(0, 0)``;
* ``resolution = r`` is the side of a square cell in metres;
* ``shape = (rows, cols)``; cell ``(i, j)`` covers ``x ∈ [x0 + j·r, x0 + (j+1)·r)`` and
  ``y ∈ [y0 + i·r, y0 + (i+1)·r)``. Row 0 is the **lowest** y (the nav2 PGM image has row 0 at
  the top; :mod:`egomod.maps` flips on read and write, and nowhere else does).

Every array that lives on a grid (occupancy, MoD flow, costs) is indexed ``[i, j]`` = ``[row,
col]`` = ``[y, x]`` in this convention.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from egomod.errors import GridError

DEFAULT_RESOLUTION = 0.30
"""Default cell side in metres (the paper's grid cell size, Table III)."""

MAX_CELLS = 20_000_000
"""The cell budget: the most cells a grid (or a decoded map image) may have.

Checked before anything is allocated, so an absurd grid (a resolution of 0.1 mm, one point
a thousand kilometres away, an image header claiming 100000 x 100000 pixels) is refused in
one line instead of failing with ``MemoryError``. The largest consumer of a grid is the
planner's costmap: about :data:`BYTES_PER_CELL` = 512 bytes per cell at its peak (8 float64
layers of 8 moves each: multipliers, edge costs and their temporaries, the A* slot tables;
measured: 493 bytes per cell planning on a 2000 x 2000 map with a MoD). On the 24 GB machine
this project targets, 20 M cells x 512 B = 10.2 GB leaves room for the OS and a second job;
50 M cells would need 25.6 GB, more than the machine has. A 4472 x 4472 map fits, a nav2 map
of 6000 x 6000 (36 M cells, 18.4 GB) is refused up front.

The environment variable ``EGOMOD_MAX_CELLS`` (a whole number of cells) overrides it, e.g.
``EGOMOD_MAX_CELLS=40000000`` on a 64 GB machine; see :func:`max_cells`.
"""

MAX_CELLS_ENV = "EGOMOD_MAX_CELLS"
"""The environment variable that overrides :data:`MAX_CELLS`."""

BYTES_PER_CELL = 512
"""Peak memory [bytes] a costmap needs per grid cell (see :data:`MAX_CELLS`)."""


def max_cells() -> int:
    """The cell budget in force: ``$EGOMOD_MAX_CELLS`` if set, else :data:`MAX_CELLS`.

    Read on every call, so a test (or a long-lived process) can change it.

    Raises
    ------
    GridError
        When the environment variable is not a whole number >= 1 (``5e7`` is accepted).
    """
    text = os.environ.get(MAX_CELLS_ENV, "").strip()
    if not text:
        return int(MAX_CELLS)
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v >= 1 and v == int(v)):
        raise GridError(f"{MAX_CELLS_ENV} must be a whole number of cells >= 1, got {text!r}")
    return int(v)


def format_bytes(n: float) -> str:
    """``n`` bytes in decimal units: ``'18.4 GB'``, ``'512 B'``."""
    for unit, size in (("EB", 1e18), ("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6),
                       ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def check_cell_budget(rows: int, cols: int, what: str = "grid", *,
                      shape: str | None = None) -> None:
    """Refuse a ``rows x cols`` raster above the cell budget (:func:`max_cells`).

    Parameters
    ----------
    rows, cols
        The raster's shape (Python integers: they may be far beyond int64 here).
    what
        Names the raster in the message (``"grid"``, ``"map image m.pgm"``).
    shape
        The shape as the message gives it (default ``"R rows x C columns"``; an image says
        ``"W x H pixels"``).

    Raises
    ------
    GridError
        One line: the shape, the cell count, the memory a costmap of it would need
        (:data:`BYTES_PER_CELL` per cell) and how to raise the budget.
    """
    cells = int(rows) * int(cols)
    limit = max_cells()
    if cells > limit:
        shape = shape or f"{rows} rows x {cols} columns"
        raise GridError(
            f"{what} of {shape} = {cells:,} cells exceeds the cell budget of "
            f"{limit:,} cells (a costmap of it needs about {format_bytes(cells * BYTES_PER_CELL)}"
            f" at {BYTES_PER_CELL} B per cell); use a coarser resolution or a smaller area, or "
            f"raise the budget with {MAX_CELLS_ENV}=N if this machine has the memory"
        )


@dataclass(frozen=True)
class GridSpec:
    """An axis-aligned grid: lower-left ``origin`` [m], cell side ``resolution`` [m], ``shape``.

    Parameters
    ----------
    origin
        ``(x0, y0)`` in metres: the lower-left corner of cell ``(0, 0)``.
    resolution
        Cell side in metres, finite and > 0.
    shape
        ``(rows, cols)``, both positive integers, with at most :func:`max_cells` cells
        (the cell budget, :data:`MAX_CELLS`).

    Examples
    --------
    >>> g = GridSpec(origin=(0.0, 0.0), resolution=0.5, shape=(2, 4))
    >>> g.world_to_cell(1.2, 0.7)
    (array(1), array(2))
    >>> g.cell_to_world(1, 2)
    (array(1.25), array(0.75))
    """

    origin: tuple[float, float]
    resolution: float
    shape: tuple[int, int]

    def __post_init__(self) -> None:
        try:
            x0, y0 = (float(v) for v in self.origin)
        except (TypeError, ValueError):
            raise GridError(
                f"grid origin must be two numbers (x0, y0), got {self.origin!r}"
            ) from None
        if not (math.isfinite(x0) and math.isfinite(y0)):
            raise GridError(f"grid origin must be finite, got {self.origin!r}")
        try:
            r = float(self.resolution)
        except (TypeError, ValueError):
            raise GridError(f"grid resolution must be a number, got {self.resolution!r}") from None
        if not (math.isfinite(r) and r > 0):
            raise GridError(f"grid resolution must be finite and > 0 m, got {self.resolution!r}")
        try:
            rows, cols = self.shape
        except (TypeError, ValueError):
            raise GridError(f"grid shape must be (rows, cols), got {self.shape!r}") from None
        for name, v in (("rows", rows), ("cols", cols)):
            if isinstance(v, bool) or int(v) != v or int(v) <= 0:
                raise GridError(f"grid {name} must be a positive integer, got {v!r}")
        check_cell_budget(int(rows), int(cols))
        # Normalise the types so that equality and hashing compare values, not types.
        object.__setattr__(self, "origin", (x0, y0))
        object.__setattr__(self, "resolution", r)
        object.__setattr__(self, "shape", (int(rows), int(cols)))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_bounds(
        cls,
        xmin: float,
        ymin: float,
        xmax: float,
        ymax: float,
        resolution: float = DEFAULT_RESOLUTION,
    ) -> GridSpec:
        """The smallest grid with origin ``(xmin, ymin)`` whose cells cover the rectangle.

        ``shape`` is ``ceil((max - min) / resolution)`` per axis (at least one cell), so the
        far edge may overhang the rectangle by less than one cell. A shape above the cell
        budget (:func:`max_cells`) is a :class:`GridError` that says what it would need.
        """
        for name, v in (("xmin", xmin), ("ymin", ymin), ("xmax", xmax), ("ymax", ymax)):
            if not math.isfinite(float(v)):
                raise GridError(f"grid bound {name} must be finite, got {v!r}")
        if not (xmax > xmin and ymax > ymin):
            raise GridError(
                f"grid bounds must satisfy xmax > xmin and ymax > ymin, got "
                f"x [{xmin}, {xmax}], y [{ymin}, {ymax}]"
            )
        if not (math.isfinite(float(resolution)) and resolution > 0):
            raise GridError(f"grid resolution must be finite and > 0 m, got {resolution!r}")
        # The small tolerance keeps 3.0 / 0.3 from becoming 11 cells through rounding.
        fx, fy = (xmax - xmin) / resolution, (ymax - ymin) / resolution
        if not (math.isfinite(fx) and math.isfinite(fy)):  # e.g. 1e308 m at 0.1 m: no int
            raise GridError(
                f"grid bounds x [{xmin}, {xmax}], y [{ymin}, {ymax}] m at resolution "
                f"{resolution} m give more cells than a float can count (cell budget "
                f"{max_cells():,} cells)"
            )
        cols = max(1, math.ceil(fx - 1e-9))
        rows = max(1, math.ceil(fy - 1e-9))
        return cls(origin=(xmin, ymin), resolution=resolution, shape=(rows, cols))

    # ------------------------------------------------------------------ properties
    @property
    def rows(self) -> int:
        """Number of rows (cells along y)."""
        return self.shape[0]

    @property
    def cols(self) -> int:
        """Number of columns (cells along x)."""
        return self.shape[1]

    @property
    def size(self) -> int:
        """Number of cells, ``rows * cols``."""
        return self.shape[0] * self.shape[1]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the covered rectangle in metres."""
        x0, y0 = self.origin
        return (x0, y0, x0 + self.cols * self.resolution, y0 + self.rows * self.resolution)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)``: matplotlib's ``imshow(..., origin="lower")`` extent."""
        xmin, ymin, xmax, ymax = self.bounds
        return (xmin, xmax, ymin, ymax)

    # ------------------------------------------------------------------ conversions
    def world_to_cell(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices ``(i, j)`` (int64 arrays) of world points ``(x, y)`` [m].

        Vectorised over arrays of any (broadcastable) shape. No bounds check: points off the
        grid give indices outside ``[0, rows) × [0, cols)``; use :meth:`in_bounds` or
        :meth:`contains`. Non-finite coordinates raise :class:`~egomod.errors.GridError`.
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise GridError("world_to_cell got non-finite coordinates (NaN or inf)")
        j = np.floor((x - self.origin[0]) / self.resolution).astype(np.int64)
        i = np.floor((y - self.origin[1]) / self.resolution).astype(np.int64)
        return i, j

    def cell_to_world(self, i, j) -> tuple[np.ndarray, np.ndarray]:
        """World coordinates ``(x, y)`` [m] of the *centres* of cells ``(i, j)``.

        Vectorised; indices need not be in bounds (the formula extends the grid).
        """
        i = np.asarray(i, dtype=np.float64)
        j = np.asarray(j, dtype=np.float64)
        x = self.origin[0] + (j + 0.5) * self.resolution
        y = self.origin[1] + (i + 0.5) * self.resolution
        return x, y

    def in_bounds(self, i, j) -> np.ndarray:
        """Boolean mask: which cell indices lie inside ``[0, rows) × [0, cols)``."""
        i = np.asarray(i)
        j = np.asarray(j)
        return (i >= 0) & (i < self.rows) & (j >= 0) & (j < self.cols)

    def locate(self, x, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell indices of world points plus a mask of the points that lie on the grid.

        The fast path for large batches of detections: one pass, no exception for
        non-finite input (NaN or inf points are simply *not inside*).

        Returns
        -------
        i, j : ndarray of int64
            Cell indices; meaningful only where ``inside`` is True.
        inside : ndarray of bool
            Points that fall in a cell of this grid (the far edges are open).
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        inv = 1.0 / self.resolution
        # A point near the float limit overflows to inf (not inside); NaN compares False.
        with np.errstate(over="ignore", invalid="ignore"):
            fx = x - self.origin[0]
            fx *= inv
            fy = y - self.origin[1]
            fy *= inv
            inside = (fx >= 0) & (fx < self.cols) & (fy >= 0) & (fy < self.rows)
            # fx ∈ [0, cols) inside, so truncation is the floor; outside values are don't-care.
            j = fx.astype(np.int64)
            i = fy.astype(np.int64)
        return i, j, inside

    def contains(self, x, y) -> np.ndarray:
        """Boolean mask: which world points ``(x, y)`` [m] fall in a cell of this grid.

        Non-finite points are simply *not* contained (no error), so this doubles as the
        filter for raw detections.
        """
        return self.locate(x, y)[2]

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """``(X, Y)``, each ``(rows, cols)``: the world coordinates of every cell centre [m]."""
        i, j = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        return self.cell_to_world(i, j)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict: ``{"origin": [x0, y0], "resolution": r, "shape": [rows, cols]}``."""
        return {
            "origin": [self.origin[0], self.origin[1]],
            "resolution": self.resolution,
            "shape": [self.rows, self.cols],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GridSpec:
        """Inverse of :meth:`to_dict`; a missing or unknown key is a :class:`GridError`."""
        if not isinstance(d, dict):
            raise GridError(f"a grid must be a mapping with origin/resolution/shape, got {d!r}")
        keys = {"origin", "resolution", "shape"}
        missing = keys - d.keys()
        unknown = d.keys() - keys
        if missing:
            raise GridError(f"grid is missing key(s) {sorted(missing)}")
        if unknown:
            raise GridError(f"grid has unknown key(s) {sorted(unknown)}")
        return cls(origin=tuple(d["origin"]), resolution=d["resolution"], shape=tuple(d["shape"]))

    def to_json(self) -> str:
        """JSON text of :meth:`to_dict`."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> GridSpec:
        """Inverse of :meth:`to_json`."""
        return cls.from_dict(json.loads(text))

    def require_same(self, other: GridSpec, what: str = "grids") -> None:
        """Raise :class:`GridError` naming both grids unless ``other == self``."""
        if other != self:
            raise GridError(f"{what} differ: {self.to_dict()} vs {other.to_dict()}")
