"""How crowd-like a Map of Dynamics is: two long-run measures compared against real data.

Real people do not walk on rails. Over a long recording, a corridor's flow is a *stream* several
cells wide, and almost every cell sees more than one heading (people drift, avoid each other,
cut corners, walk the other way). A simulator that sends every agent exactly through the same
waypoints produces one-cell lines with a single heading. The two measures below tell the two
apart; ``benchmarks/bench_realism.py`` prints them for every simulated scene and for the
ETH/UCY recordings.

Both are computed over **motion cells**: cells with at least ``min_detections`` (default 10)
detections in the long-run MoD.

* **zero-entropy share** — the share of motion cells whose 8-bin histogram has entropy
  exactly 0 (all detections in one bin). Real crowds (ETH/UCY): 0.00–0.03.
* **perpendicular support** — ``Σ_c min(n̄_c, f_c) / Σ_c f_c`` over motion cells ``c``, where
  ``f_c`` is the cell's detection count and ``n̄_c`` the mean count of the two neighbours
  *across* the cell's dominant direction (the 8-neighbours at ±90° from it; off the grid
  counts 0). A one-cell line scores ≈ 0, a stream wider than three cells ≈ 1. Real crowds:
  0.46–0.75.

For a simulated scene the long-run MoD is what the training targets see: the sum of the
scene's clips' future histograms for one horizon (:func:`summed_window_mod`, the 20 s
horizon by default), so a detection counts once for every clip whose future window holds it.
For a real recording it is the MoD of the whole recording, each detection once.
"""

from __future__ import annotations

import numpy as np

from egomod.errors import InvalidArgumentError
from egomod.mod import MapOfDynamics

DEFAULT_MIN_DETECTIONS = 10
"""A cell is a motion cell with at least this many detections in the long-run MoD."""


def motion_cells(mod: MapOfDynamics, *, min_detections: float = DEFAULT_MIN_DETECTIONS
                 ) -> np.ndarray:
    """Boolean mask ``(rows, cols)`` of the cells with ``flow >= min_detections``."""
    if not (np.isfinite(min_detections) and min_detections > 0):
        raise InvalidArgumentError(f"min_detections must be > 0, got {min_detections!r}")
    return mod.flow >= min_detections


def zero_entropy_share(mod: MapOfDynamics, *, min_detections: float = DEFAULT_MIN_DETECTIONS
                       ) -> float:
    """Share of motion cells whose histogram has a single non-empty bin (entropy exactly 0).

    NaN when the MoD has no motion cell.
    """
    cells = motion_cells(mod, min_detections=min_detections)
    if not cells.any():
        return float("nan")
    nonempty = (mod.histograms[cells] > 0).sum(axis=-1)  # (C,)
    return float(np.mean(nonempty == 1))


def perpendicular_offsets(bins: int) -> np.ndarray:
    """Cell offsets ``(d_row, d_col)`` of the neighbour at +90° from each bin's centre, ``(B, 2)``.

    Bin ``b`` is centred on ``b·2π/B``; its perpendicular neighbours are at ``±offset`` (the
    offset rounded to the 8-neighbourhood; exact for B = 4 and 8).
    """
    phi = np.arange(bins) * 2 * np.pi / bins + np.pi / 2
    return np.column_stack([np.rint(np.sin(phi)), np.rint(np.cos(phi))]).astype(np.int64)


def perpendicular_support(mod: MapOfDynamics, *,
                          min_detections: float = DEFAULT_MIN_DETECTIONS) -> float:
    """``Σ min(mean of the two cross-flow neighbours' counts, own count) / Σ own count``.

    Over the motion cells; the cross-flow neighbours of a cell are the 8-neighbours at ±90° from
    its dominant bin (``argmax`` of its histogram, the first on a tie, as
    :attr:`MapOfDynamics.direction`). NaN when the MoD has no motion cell.
    """
    cells = motion_cells(mod, min_detections=min_detections)
    if not cells.any():
        return float("nan")
    flow = mod.flow.astype(np.float64)
    rows, cols = flow.shape
    padded = np.zeros((rows + 2, cols + 2))
    padded[1:-1, 1:-1] = flow
    ii, jj = np.nonzero(cells)
    dom = np.argmax(mod.histograms[ii, jj], axis=-1)  # (C,)
    off = perpendicular_offsets(mod.bins)[dom]  # (C, 2)
    left = padded[ii + 1 + off[:, 0], jj + 1 + off[:, 1]]
    right = padded[ii + 1 - off[:, 0], jj + 1 - off[:, 1]]
    own = flow[ii, jj]
    return float(np.minimum(0.5 * (left + right), own).sum() / own.sum())


def summed_window_mod(detections: np.ndarray, t_ends, horizon_s: float, *, grid,
                      bins: int = 8) -> MapOfDynamics:
    """The sum of the future MoDs ``(t_end_k, t_end_k + horizon_s]`` of clips ending at ``t_ends``.

    Equal to adding :func:`egomod.sim.dataset.window_mod` over the clips, computed in one pass:
    a detection at time ``t`` is weighted by the number of windows that hold it.

    Parameters
    ----------
    detections : ndarray, shape (N, 4)
        Rows ``(t [s], x [m], y [m], α [rad])``.
    t_ends : array_like, shape (K,)
        The clips' end times [s].
    horizon_s : float
        The target horizon ``T`` [s].
    """
    d = np.asarray(detections, dtype=np.float64).reshape(-1, 4)
    ends = np.sort(np.asarray(t_ends, dtype=np.float64).ravel())
    # windows holding t: t_end < t <= t_end + T  <=>  t - T <= t_end < t
    w = (np.searchsorted(ends, d[:, 0], side="left")
         - np.searchsorted(ends, d[:, 0] - horizon_s, side="left"))
    keep = w > 0
    return MapOfDynamics.from_detections(
        d[keep, 1], d[keep, 2], d[keep, 3], grid=grid, bins=bins, weights=w[keep],
        metadata={"source": "summed clip futures", "horizon_s": float(horizon_s),
                  "clips": int(len(ends))})


def measures(mod: MapOfDynamics, *, min_detections: float = DEFAULT_MIN_DETECTIONS) -> dict:
    """Both measures and the motion-cell count of one long-run MoD, as a dict."""
    return {
        "motion_cells": int(motion_cells(mod, min_detections=min_detections).sum()),
        "zero_entropy_share": zero_entropy_share(mod, min_detections=min_detections),
        "perpendicular_support": perpendicular_support(mod, min_detections=min_detections),
    }
