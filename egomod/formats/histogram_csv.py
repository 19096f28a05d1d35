"""Orientation histograms as CSV (STeF-map style): one row per cell, ``x, y, h_0 … h_{B−1}``.

``x, y`` [m] is the centre of a cell of a regular grid, ``h_b`` the (non-negative) mass of
direction bin ``b`` (bin ``b`` centred on ``b·2π/B``, the MoD convention of
:mod:`egomod.mod`). An optional first line names the columns (any line whose first field is
not a number). The grid is inferred from the centres: its resolution is the smallest spacing
between distinct x (or y) values and every centre must lie on that lattice.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egomod.errors import GridError, ImportFormatError
from egomod.grid import GridSpec
from egomod.io import atomic_write
from egomod.mod import MAX_BINS

__all__ = ["HistogramTable", "read_histogram_csv", "write_histogram_csv"]


@dataclass(frozen=True, eq=False)
class HistogramTable:
    """Histograms at cell centres.

    Attributes
    ----------
    xy : ndarray of float64, (N, 2)
        Cell centres [m].
    histograms : ndarray of float64, (N, B)
        Bin masses, ``>= 0``.
    source : str or None
    """

    xy: np.ndarray
    histograms: np.ndarray
    source: str | None = None

    @property
    def bins(self) -> int:
        return int(self.histograms.shape[1])

    def grid(self) -> tuple[GridSpec, np.ndarray, np.ndarray]:
        """``(grid, i, j)``: the lattice the centres lie on and each row's cell.

        Raises :class:`ImportFormatError` when the centres are not on one regular lattice.
        """
        where = self.source or "histogram table"
        res = []
        for axis in (0, 1):
            u = np.unique(self.xy[:, axis])
            d = np.diff(u)
            res.append(float(d.min()) if d.size else math.nan)
        finite = [r for r in res if math.isfinite(r)]
        if not finite:
            raise ImportFormatError(f"{where}: one centre only; the grid's resolution is unknown")
        r = min(finite)
        x0 = float(self.xy[:, 0].min()) - r / 2
        y0 = float(self.xy[:, 1].min()) - r / 2
        fj = (self.xy[:, 0] - x0) / r - 0.5
        fi = (self.xy[:, 1] - y0) / r - 0.5
        off = np.maximum(np.abs(fj - np.round(fj)), np.abs(fi - np.round(fi)))
        if np.any(off > 1e-6):
            k = int(np.argmax(off))
            raise ImportFormatError(
                f"{where}: row {k + 1} centre ({self.xy[k, 0]:g}, {self.xy[k, 1]:g}) m is off the "
                f"{r:g} m lattice through ({x0 + r / 2:g}, {y0 + r / 2:g}) m")
        i = np.round(fi).astype(np.int64)
        j = np.round(fj).astype(np.int64)
        try:
            grid = GridSpec(origin=(x0, y0), resolution=r,
                            shape=(int(i.max()) + 1, int(j.max()) + 1))
        except GridError as exc:
            raise ImportFormatError(f"{where}: {exc}") from None
        flat = i * grid.cols + j
        if np.unique(flat).size != flat.size:
            k = int(np.flatnonzero(np.bincount(flat) > 1)[0])
            raise ImportFormatError(f"{where}: cell ({k // grid.cols}, {k % grid.cols}) is listed "
                                    "twice")
        return grid, i, j


def read_histogram_csv(path: str | os.PathLike) -> HistogramTable:
    """Read a histogram CSV (layout in the module docstring).

    Raises :class:`~egomod.errors.ImportFormatError`, one line naming the file and line, for a
    missing file, rows of unequal length, fewer than 2 bins, a field that is not a number, or a
    negative or non-finite value.
    """
    path = Path(path)
    if not path.is_file():
        raise ImportFormatError(f"{path}: no such histogram CSV file")
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ImportFormatError(f"{path}: cannot read ({exc})") from None
    rows, width = [], None
    for n, line in enumerate(lines, start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = [s.strip() for s in line.split(",")]
        try:
            vals = [float(s) for s in parts]
        except ValueError:
            if not rows and width is None:
                width = len(parts)  # the header
                continue
            raise ImportFormatError(f"{path}:{n}: not a number in {line.strip()!r}") from None
        if width is None:
            width = len(parts)
        if len(parts) != width:
            raise ImportFormatError(f"{path}:{n}: {len(parts)} fields, the file has {width}")
        if not all(math.isfinite(v) for v in vals):
            raise ImportFormatError(f"{path}:{n}: non-finite value in {line.strip()!r}")
        rows.append(vals)
    if width is None or not rows:
        raise ImportFormatError(f"{path}: no data rows")
    bins = width - 2
    if bins < 2 or bins > MAX_BINS:
        raise ImportFormatError(f"{path}: rows need x, y and 2..{MAX_BINS} bins, got {width} "
                                "fields")
    a = np.asarray(rows, dtype=np.float64)
    neg = a[:, 2:] < 0
    if np.any(neg):
        k, b = (int(v) for v in np.unravel_index(int(np.argmax(neg)), neg.shape))
        raise ImportFormatError(f"{path}: data row {k + 1} bin {b} is {a[k, 2 + b]:g} < 0")
    return HistogramTable(xy=a[:, :2].copy(), histograms=a[:, 2:].copy(), source=str(path))


def write_histogram_csv(path: str | os.PathLike, table: HistogramTable) -> Path:
    """Write ``table`` as CSV with a header ``x,y,h0,…`` (atomically)."""
    head = ",".join(["x", "y", *(f"h{b}" for b in range(table.bins))])
    with atomic_write(path, "w") as fh:
        fh.write(head + "\n")
        for (x, y), h in zip(table.xy, table.histograms, strict=True):
            fh.write(",".join(repr(float(v)) for v in (x, y, *h)) + "\n")
    return Path(path)
