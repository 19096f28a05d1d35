"""Registration: external MoD data onto a MoD grid aligned with a nav2 map.

* The MoD grid shares the map's origin and has cells of ``resolution`` metres, an integer
  multiple or divisor of the map's cells (so every MoD cell edge is a map cell edge or splits
  map cells evenly). It covers the map: ``⌈extent / resolution⌉`` cells per axis.
* **Point-valued** data (CLiFF locations) are *sampled*, not area-resampled: each MoD cell takes
  the mixture of the **nearest** location (Chebyshev distance from the cell centre), provided
  it lies within half a location spacing (``step``) of the centre; farther cells get none.
  With cells coarser than ``step`` a cell thus sees one location, not an average.
* **Area-valued** data (an intensity grid, a histogram CSV's grid) must align with the MoD
  grid: same origin lattice and an integer ratio of cell sizes. Otherwise the import is refused
  with one line naming the offset, unless ``resample=True`` (``--resample``), which
  area-averages (intensity) or area-resamples (histograms, counts conserved).

Conversion of a mixture to a histogram (docs/mod.md gives the formulas): for a cell ``c`` whose
location ``ℓ`` has motion ratio ``p_ℓ`` and components ``k`` with weight ``P_k``, heading mean
``μ_k`` and heading variance ``σ_k² = e_11``::

    h_c(b) = I_c · p_ℓ · Σ_k P_k · Pr_k(b)

with ``Pr_k(b)`` the exact bin integral of the wrapped normal heading marginal
(:func:`egomod.mixture.wrapped_normal_bins`) and ``I_c`` the cell's intensity (1 when no
intensity map is given).
"""

from __future__ import annotations

import math

import numpy as np

from egomod.errors import ImportFormatError
from egomod.formats.cliff import CliffMap, first_outside
from egomod.formats.histogram_csv import HistogramTable
from egomod.formats.intensity import IntensityMap
from egomod.grid import GridSpec
from egomod.mixture import Mixture, wrapped_normal_bins
from egomod.mod import DEFAULT_BINS, MapOfDynamics, _check_bins, _derive, _overlap_matrix

__all__ = ["alignment_offset", "cliff_to_mod", "histograms_to_mod", "mod_grid_for_map"]

_TOL = 1e-6
"""Relative tolerance (of the smaller cell) of the alignment checks."""


def mod_grid_for_map(map_grid: GridSpec, resolution: float) -> GridSpec:
    """The MoD grid of ``resolution`` metres aligned with ``map_grid`` and covering it.

    Raises :class:`ImportFormatError` when ``resolution`` is not an integer multiple or
    divisor of the map's cell size.
    """
    r = float(resolution)
    if not (math.isfinite(r) and r > 0):
        raise ImportFormatError(f"--resolution must be finite and > 0 m, got {resolution!r}")
    rm = map_grid.resolution
    ratio = max(r, rm) / min(r, rm)
    if abs(ratio - round(ratio)) > _TOL * ratio:
        raise ImportFormatError(
            f"--resolution {r:g} m is neither a multiple nor a divisor of the map's {rm:g} m "
            f"cells (ratio {ratio:.4g}); the MoD grid would not align with the map")
    x0, y0, x1, y1 = map_grid.bounds
    rows = max(1, int(math.ceil((y1 - y0) / r - _TOL)))
    cols = max(1, int(math.ceil((x1 - x0) / r - _TOL)))
    return GridSpec(origin=map_grid.origin, resolution=r, shape=(rows, cols))


def alignment_offset(src: GridSpec, dst: GridSpec) -> tuple[float, float] | None:
    """``None`` when the cell edges of ``src`` and ``dst`` line up, else the offset [m].

    Aligned means: the cell sizes have an integer ratio and the origins differ by a whole
    number of the smaller cells. The offset returned is the origin difference modulo that
    cell, folded into ``(−r/2, r/2]``; for a non-integer size ratio it is ``(nan, nan)``.
    """
    r = min(src.resolution, dst.resolution)
    ratio = max(src.resolution, dst.resolution) / r
    if abs(ratio - round(ratio)) > _TOL * ratio:
        return (math.nan, math.nan)
    off = []
    for a, b in zip(src.origin, dst.origin, strict=True):
        d = (a - b) / r
        f = d - round(d)
        off.append(f * r)
    if all(abs(o) <= _TOL * r for o in off):
        return None
    return (off[0], off[1])


def _require_aligned(src: GridSpec, dst: GridSpec, what: str, resample: bool) -> None:
    off = alignment_offset(src, dst)
    if off is None or resample:
        return
    if math.isnan(off[0]):
        raise ImportFormatError(
            f"{what}'s {src.resolution:g} m cells do not divide the MoD's {dst.resolution:g} m "
            "cells evenly (pass --resample to area-resample it)")
    raise ImportFormatError(
        f"{what}'s grid is offset by ({off[0]:+.4g}, {off[1]:+.4g}) m from the MoD grid "
        f"(origin {src.origin} vs {dst.origin}, cells {src.resolution:g} / {dst.resolution:g} m); "
        "pass --resample to area-resample it")


def intensity_on(imap: IntensityMap, grid: GridSpec, *, resample: bool = False) -> np.ndarray:
    """``(rows, cols)`` intensity on ``grid``: the area-weighted mean over each MoD cell.

    Parts of a cell outside the intensity map count as 0. Refused (one line naming the
    offset) when the grids do not align, unless ``resample``.
    """
    src = imap.grid
    _require_aligned(src, grid, f"intensity map {imap.source or ''}".strip(), resample)
    wy = _overlap_matrix(src.origin[1], src.resolution, src.rows,
                         grid.origin[1], grid.resolution, grid.rows)
    wx = _overlap_matrix(src.origin[0], src.resolution, src.cols,
                         grid.origin[0], grid.resolution, grid.cols)
    # W[k, l] = fraction of source cell l inside target k; × (src area / target area) = mean.
    scale = (src.resolution / grid.resolution) ** 2
    return np.clip(wy @ imap.values @ wx.T * scale, 0.0, None)


def _location_spacing(cmap: CliffMap) -> float:
    step = cmap.parameters.get("step", math.nan)
    if math.isfinite(step) and step > 0:
        return float(step)
    xy = cmap.mixture.xy
    if len(xy) < 2:
        return math.inf
    from scipy.spatial import cKDTree

    d, _ = cKDTree(xy).query(xy, k=2, p=np.inf)
    return float(np.median(d[:, 1]))


def cliff_to_mod(
    cmap: CliffMap,
    grid: GridSpec,
    *,
    bins: int = DEFAULT_BINS,
    intensity: IntensityMap | None = None,
    resample: bool = False,
    map_grid: GridSpec | None = None,
) -> MapOfDynamics:
    """The MoD of a CLiFF-map on ``grid`` (see the module docstring), with its mixture kept.

    Parameters
    ----------
    cmap
        From :func:`~egomod.formats.cliff.read_cliff`.
    grid
        The MoD grid (:func:`mod_grid_for_map`).
    bins
        Direction bins B of the histograms.
    intensity
        Optional intensity map; multiplies each cell's histogram (area mean over the cell).
    resample
        Accept an intensity grid that does not align with ``grid``.
    map_grid
        The nav2 map's grid (default ``grid``): a location outside it is refused.

    Raises
    ------
    ImportFormatError
        For a location outside the map, or a misaligned intensity map without ``resample``.
    """
    bins = _check_bins(bins)
    mx = cmap.mixture
    bounds = (map_grid or grid).bounds
    xy = mx.xy
    a = first_outside(xy, bounds, 1e-9)
    if a is not None:
        raise ImportFormatError(
            f"{cmap.source or 'CLiFF-map'}: location id {int(mx.ids[a])} at ({xy[a, 0]:g}, "
            f"{xy[a, 1]:g}) m is outside the map (x [{bounds[0]:g}, {bounds[2]:g}] "
            f"y [{bounds[1]:g}, {bounds[3]:g}] m)")
    from scipy.spatial import cKDTree

    spacing = _location_spacing(cmap)
    cx, cy = grid.cell_centers()
    centres = np.stack([cx.ravel(), cy.ravel()], axis=1)
    dist, idx = cKDTree(xy).query(centres, k=1, p=np.inf,
                                  distance_upper_bound=0.5 * spacing + 1e-9 * max(spacing, 1.0))
    cell_location = np.where(np.isfinite(dist), idx, -1).reshape(grid.shape).astype(np.int64)
    # Histogram of each location: p · Σ_k P_k · Pr_k(b)
    prob = wrapped_normal_bins(mx.heading, mx.cov[..., 0, 0], bins)  # (L, K, B)
    loc_h = mx.p[:, None] * np.einsum("lk,lkb->lb", mx.weight, prob)
    hist = np.zeros((*grid.shape, bins))
    has = cell_location >= 0
    hist[has] = loc_h[cell_location[has]]
    if intensity is not None:
        hist *= intensity_on(intensity, grid, resample=resample)[..., None]
    np.clip(hist, 0.0, None, out=hist)
    mixture = Mixture(cell_location=cell_location, weight=mx.weight, heading=mx.heading,
                      speed=mx.speed, cov=mx.cov, p=mx.p, q=mx.q, xy=mx.xy, ids=mx.ids)
    meta = {
        "source": "cliff-map",
        "cliff_file": cmap.source,
        "intensity_file": intensity.source if intensity is not None else None,
        "sampling": "nearest location (Chebyshev), within half a location spacing",
        "location_spacing_m": spacing if math.isfinite(spacing) else None,
        "n_locations": int(mx.ids.size),
        "n_components": mixture.n_components,
        "n_cells_sampled": int(has.sum()),
        "intensity_resampled": bool(resample and intensity is not None
                                    and alignment_offset(intensity.grid, grid) is not None),
    }
    flow, direction, entropy, valid = _derive(hist)  # what from_histograms does, built once
    return MapOfDynamics(grid=grid, bins=bins, flow=flow, direction=direction, entropy=entropy,
                         valid=valid, histograms=hist, metadata=meta, mixture=mixture)


def histograms_to_mod(
    table: HistogramTable,
    grid: GridSpec,
    *,
    resample: bool = False,
    intensity: IntensityMap | None = None,
) -> MapOfDynamics:
    """The MoD of a histogram CSV on ``grid``.

    The table's own grid (inferred from its centres) must align with ``grid`` unless
    ``resample``; on the same lattice at another cell size (or with ``resample``) it is
    area-resampled (:meth:`MapOfDynamics.resample`, counts conserved). An intensity map, if
    given, multiplies each cell's histogram like for a CLiFF-map.
    """
    src, i, j = table.grid()
    _require_aligned(src, grid, f"histogram CSV {table.source or ''}".strip(), resample)
    h = np.zeros((*src.shape, table.bins))
    h[i, j] = table.histograms
    mod = MapOfDynamics.from_histograms(
        h, grid=src, metadata={"source": "histogram-csv", "histogram_file": table.source})
    mod = mod.resample(grid)
    if intensity is not None:
        hist = mod.histograms * intensity_on(intensity, grid, resample=resample)[..., None]
        mod = MapOfDynamics.from_histograms(
            hist, grid=grid, metadata={**mod.metadata, "intensity_file": intensity.source})
    return mod
