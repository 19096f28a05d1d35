"""Intensity maps as XML: how much motion each cell of a regular grid sees.

Layout::

    <map>
      <parameters>
        <cell_size/> <x_min/> <y_min/> <x_max/> <y_max/>      [m]
      </parameters>
      <cells>
        <cell><row/><col/><value/></cell>                      zero or more
      </cells>
    </map>

Convention (the format does not fix one; this is the project's, stated in docs/mod.md): rows
count along +y and columns along +x from 0, so cell ``(row, col)`` covers
``[x_min + col·cell_size, x_min + (col+1)·cell_size) × [y_min + row·cell_size, …)`` — the
:class:`~egomod.grid.GridSpec` convention. The grid has
``round((y_max − y_min)/cell_size)`` rows and ``round((x_max − x_min)/cell_size)`` columns;
cells not listed have intensity 0. Values are ``>= 0`` (a rate or count; only ratios matter to
the flow layer, which normalises by a percentile).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egomod.errors import GridError, ImportFormatError
from egomod.formats._xml import fmt, number, parse
from egomod.grid import GridSpec
from egomod.io import atomic_write

__all__ = ["IntensityMap", "read_intensity", "write_intensity"]


@dataclass(frozen=True, eq=False)
class IntensityMap:
    """An intensity grid.

    Attributes
    ----------
    grid : GridSpec
        Origin ``(x_min, y_min)``, resolution ``cell_size``.
    values : ndarray of float64, (rows, cols)
        Intensity of each cell, ``>= 0``.
    source : str or None
    """

    grid: GridSpec
    values: np.ndarray
    source: str | None = None


def read_intensity(path: str | os.PathLike) -> IntensityMap:
    """Read an intensity XML file (layout in the module docstring).

    Raises :class:`~egomod.errors.ImportFormatError`, one line naming the file, for a missing
    or malformed file, a bad ``cell_size`` or bounds, a cell outside the grid, a cell listed
    twice, or a negative or non-finite value.
    """
    path = Path(path)
    root = parse(path, "intensity map")
    if root.tag != "map":
        raise ImportFormatError(f"{path}: the root element is <{root.tag}>, not <map>")
    prm = root.find("parameters")
    if prm is None:
        raise ImportFormatError(f"{path}: no <parameters> element")
    cell = number(path, prm, "cell_size", "<parameters>")
    x0, y0, x1, y1 = (number(path, prm, k, "<parameters>")
                      for k in ("x_min", "y_min", "x_max", "y_max"))
    if not cell > 0:
        raise ImportFormatError(f"{path}: <cell_size> must be > 0, got {cell:g}")
    if not (x1 > x0 and y1 > y0):
        raise ImportFormatError(f"{path}: bounds x [{x0:g}, {x1:g}] y [{y0:g}, {y1:g}] are empty")
    rows = int(round((y1 - y0) / cell))
    cols = int(round((x1 - x0) / cell))
    try:
        grid = GridSpec(origin=(x0, y0), resolution=cell, shape=(max(rows, 1), max(cols, 1)))
    except GridError as exc:
        raise ImportFormatError(f"{path}: {exc}") from None
    values = np.zeros(grid.shape)
    seen = np.zeros(grid.shape, bool)
    cells = root.find("cells")
    for n, c in enumerate(cells.findall("cell") if cells is not None else [], start=1):
        where = f"cell #{n}"
        i = int(number(path, c, "row", where, integer=True))
        j = int(number(path, c, "col", where, integer=True))
        v = number(path, c, "value", where)
        if not (0 <= i < grid.rows and 0 <= j < grid.cols):
            raise ImportFormatError(f"{path}: {where} (row {i}, col {j}) is outside the "
                                    f"{grid.rows} x {grid.cols} grid of the file's bounds")
        if v < 0:
            raise ImportFormatError(f"{path}: {where} (row {i}, col {j}) has value {v:g} < 0")
        if seen[i, j]:
            raise ImportFormatError(f"{path}: {where} (row {i}, col {j}) is listed twice")
        seen[i, j] = True
        values[i, j] = v
    values.setflags(write=False)
    return IntensityMap(grid=grid, values=values, source=str(path))


def write_intensity(path: str | os.PathLike, imap: IntensityMap) -> Path:
    """Write ``imap`` as intensity XML (atomically); cells of value 0 are left out."""
    g = imap.grid
    x0, y0, x1, y1 = g.bounds
    out = ["<?xml version=\"1.0\" encoding=\"utf-8\"?>", "<map>", "  <parameters>",
           f"    <cell_size>{fmt(g.resolution)}</cell_size>",
           f"    <x_min>{fmt(x0)}</x_min>", f"    <y_min>{fmt(y0)}</y_min>",
           f"    <x_max>{fmt(x1)}</x_max>", f"    <y_max>{fmt(y1)}</y_max>",
           "  </parameters>", "  <cells>"]
    for i, j in zip(*np.nonzero(imap.values), strict=True):
        out.append(f"    <cell><row>{int(i)}</row><col>{int(j)}</col>"
                   f"<value>{fmt(imap.values[i, j])}</value></cell>")
    out += ["  </cells>", "</map>", ""]
    with atomic_write(path, "w") as fh:
        fh.write("\n".join(out))
    return Path(path)
