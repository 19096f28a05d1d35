"""Maps of Dynamics (MoDs): per-cell orientation histograms and what the paper derives from them.

The formulas are the paper's (§III-B) with the conventions of DESIGN.md §3-4. For a cell ``c``
with orientation histogram ``h_c(b)``, ``b = 0 … B-1``:

* flow ``f_c = Σ_b h_c(b)`` (a count of detections, or a sum of weights);
* dominant direction ``d_c = 2π/B · argmax_b h_c(b)``, stored as ``(cos d_c, sin d_c)``; on a
  tie the **lowest** bin wins (``numpy.argmax`` order);
* entropy ``e_c = −Σ_b p_b log(p_b + ε)`` with ``p_b = h_c(b) / f_c``, natural log,
  ``ε = 1e-12``, clipped to ``[0, log B]`` (the ε can push a one-bin cell a hair below 0).

Bin ``b`` is centred on ``b·2π/B`` and covers the half-open interval
``[b·2π/B − π/B, b·2π/B + π/B)``: an angle exactly on a boundary belongs to the *upper* bin,
and ``α = −π`` and ``α = π`` fall in the same bin.

A cell with ``f_c = 0`` is *unobserved*: ``valid`` is False there, its entropy is 0 and its
direction is ``(0, 0)`` (no direction), never "zero entropy" in the sense of a perfectly
coherent flow. Metrics and planners must use ``valid``.

A MoD either carries its histograms (built from detections) or only the three derived maps
(a network's prediction): :attr:`MapOfDynamics.histograms` is ``None`` in the second case.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from egomod.errors import GridError, InvalidArgumentError, ModFormatError, TrajectoryFormatError
from egomod.grid import MAX_CELLS_ENV, GridSpec, format_bytes, max_cells
from egomod.io import atomic_write, git_sha

DEFAULT_BINS = 8
"""Number of direction bins B (paper Table III)."""

ENTROPY_EPS = 1e-12
"""The ε inside the entropy's logarithm."""

DEFAULT_MIN_DISPLACEMENT = 0.02
"""Default for :meth:`MapOfDynamics.from_trajectories` [m]: consecutive samples of one track
that move less than 2 cm give no direction (standing people jitter by about that much)."""

FILE_FORMAT = "egomod.mod"
FILE_VERSION = 1

_ARRAYS = ("flow", "direction", "entropy", "valid")


# ---------------------------------------------------------------------- helpers
def direction_bins(alpha, bins: int = DEFAULT_BINS) -> np.ndarray:
    """Bin index (int64) of each direction ``alpha`` [rad], as described in the module doc.

    Vectorised; ``alpha`` may be any real angle (it is wrapped). Non-finite angles raise.
    """
    bins = _check_bins(bins)
    a = np.asarray(alpha, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise InvalidArgumentError("direction_bins got non-finite angles (NaN or inf)")
    return _bins_unchecked(a, bins)


def _bins_unchecked(a: np.ndarray, bins: int) -> np.ndarray:
    # floor(α·B/2π + ½) puts the boundary between bins b and b+1 at (b + ½)·2π/B, belonging
    # to b+1; the integer modulo (always ≥ 0 in numpy) wraps any real angle, so α = −π and
    # α = π land together and the top half of the last bin (α → 2π⁻) folds onto bin 0.
    t = a * (bins / (2 * np.pi))
    t += 0.5
    np.floor(t, out=t)
    b = t.astype(np.int64)
    if bins & (bins - 1) == 0:
        b &= bins - 1  # power of two: same as the modulo (two's complement), 4x faster
    else:
        b %= bins
    return b


def bin_centers(bins: int = DEFAULT_BINS) -> np.ndarray:
    """Centre angle [rad] of every bin, ``b·2π/B`` for ``b = 0 … B-1``; shape ``(B,)``."""
    return np.arange(_check_bins(bins)) * (2 * np.pi / bins)


_CHUNK = 1 << 16
"""Detections processed per step by :func:`_accumulate`: small enough that the temporaries
stay in the CPU cache (measured 2x faster than whole-array passes on 10 M detections)."""


def _accumulate(x, y, a, w, grid: GridSpec, bins: int) -> tuple[np.ndarray, int, int]:
    """Histograms ``(rows, cols, bins)`` of detections, kept count, non-finite count.

    The hot loop of :meth:`MapOfDynamics.from_detections`: per chunk, one flat index
    ``(i·cols + j)·B + b`` per detection and one ``bincount``. Dropped detections (off the
    grid, or non-finite) go to a sentinel slot past the end instead of being compacted out.
    """
    sentinel = grid.size * bins
    # The cell budget is sized for DEFAULT_BINS histogram slots per cell; more bins use more.
    if grid.size * bins > max_cells() * DEFAULT_BINS:
        raise GridError(
            f"a histogram of {grid.rows} x {grid.cols} cells x {bins} bins needs "
            f"{format_bytes(8 * grid.size * bins)}, more than the cell budget of {max_cells():,} "
            f"cells allows at {DEFAULT_BINS} bins; use fewer bins or a coarser grid (or raise "
            f"{MAX_CELLS_ENV})")
    h = np.zeros(sentinel + 1)
    n_kept = n_nonfinite = 0
    for s in range(0, x.size, _CHUNK):
        xs, ys, as_ = x[s:s + _CHUNK], y[s:s + _CHUNK], a[s:s + _CHUNK]
        i, j, keep = grid.locate(xs, ys)  # non-finite x or y: not inside
        keep &= np.isfinite(as_)
        ws = None
        if w is not None:
            ws = w[s:s + _CHUNK]
            keep &= np.isfinite(ws)
        flat = i
        flat *= grid.cols
        flat += j
        flat *= bins
        with np.errstate(invalid="ignore"):  # NaN angles make garbage bins, masked below
            flat += _bins_unchecked(as_, bins)
        k = int(np.count_nonzero(keep))
        if k < xs.size:
            drop = ~keep
            flat[drop] = sentinel
            fin = np.isfinite(xs[drop]) & np.isfinite(ys[drop]) & np.isfinite(as_[drop])
            if ws is not None:
                fin &= np.isfinite(ws[drop])
                ws = np.where(keep, ws, 0.0)
            n_nonfinite += int(fin.size - np.count_nonzero(fin))
        n_kept += k
        h += np.bincount(flat, weights=ws, minlength=sentinel + 1)
    return h[:sentinel].reshape(grid.rows, grid.cols, bins), n_kept, n_nonfinite


MAX_BINS = 360
"""Most direction bins a MoD may have (1° each; the design's B is 8). The histogram array is
``rows × cols × B`` float64, which the cell budget (sized for 8 bins) does not cover beyond
that: 20 M cells × 360 bins would be 58 GB."""


def _check_bins(bins) -> int:
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or bins < 2:
        raise InvalidArgumentError(f"bins must be an integer >= 2, got {bins!r}")
    if bins > MAX_BINS:
        raise InvalidArgumentError(f"bins must be <= {MAX_BINS} (1 degree each), got {bins}")
    return int(bins)


def _derive(histograms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """flow, direction, entropy, valid from histograms ``(rows, cols, B)``."""
    bins = histograms.shape[-1]
    flow = histograms.sum(axis=-1)
    valid = flow > 0
    dom = np.argmax(histograms, axis=-1)  # ties → lowest bin (argmax returns the first)
    ang = dom * (2 * np.pi / bins)
    direction = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    direction[~valid] = 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        p = histograms / np.where(valid, flow, 1.0)[..., None]
    entropy = -(p * np.log(p + ENTROPY_EPS)).sum(axis=-1)
    entropy = np.clip(entropy, 0.0, math.log(bins))
    entropy[~valid] = 0.0
    return flow, direction, entropy, valid


DIRECTION_TOL = 1e-6
"""How far from 1 the length of a valid cell's direction ``(cos, sin)`` may be."""

ENTROPY_TOL = 1e-9
"""How far outside ``[0, log B]`` an entropy may lie (float rounding of a computed one)."""


def _cell(idx: tuple) -> str:
    """``"cell (i, j)"``, with ``" bin b"`` for an index into the histograms."""
    return f"cell ({', '.join(str(int(k)) for k in idx[:2])})" + (
        f" bin {int(idx[2])}" if len(idx) > 2 else "")


def _num(v: float, other: float | None = None) -> str:
    """``v`` short, but never printed equal to the bound it is compared with."""
    if math.isnan(v):
        return "NaN"
    s = f"{v:.4g}"
    return repr(float(v)) if other is not None and s == f"{other:.4g}" else s


def _check_physics(mod: MapOfDynamics) -> None:
    """Refuse maps no detections can produce (DESIGN.md §3-4), naming the first bad cell.

    Every array finite; flow and histograms ``>= 0``; entropy in ``[0, log B]`` (within
    :data:`ENTROPY_TOL`); a ``valid`` cell has flow ``> 0`` and a unit direction (within
    :data:`DIRECTION_TOL`); an unobserved cell's direction is no longer than 1 (producers
    store ``(0, 0)`` there). Raises :class:`~egomod.errors.InvalidArgumentError`
    ``"MoD <array> at cell (i, j) is <value> …"``.
    """
    def first(bad: np.ndarray) -> tuple:
        return tuple(int(k) for k in np.unravel_index(int(np.argmax(bad)), bad.shape))

    def refuse(msg: str):
        raise InvalidArgumentError(f"MoD {msg}")

    arrays = [("flow", mod.flow), ("direction", mod.direction), ("entropy", mod.entropy)]
    if mod.histograms is not None:
        arrays.append(("histograms", mod.histograms))
    for name, a in arrays:
        bad = ~np.isfinite(a)
        if np.any(bad):
            k = first(bad)
            if name == "direction":  # name the cell and show its (cos, sin)
                k = k[:2]
                refuse(f"direction at {_cell(k)} is ({', '.join(map(_num, a[k]))}) "
                       "(must be finite)")
            refuse(f"{name} at {_cell(k)} is {_num(a[k])} (must be finite)")
    for name, a in (("flow", mod.flow), ("histograms", mod.histograms)):
        if a is not None and np.any(a < 0):
            k = first(a < 0)
            refuse(f"{name} at {_cell(k)} is {_num(a[k])} < 0 (a count of detections)")
    bad = mod.valid & ~(mod.flow > 0)
    if np.any(bad):
        k = first(bad)
        refuse(f"valid at {_cell(k)} is True but its flow is {_num(mod.flow[k])} "
               "(a valid cell has flow > 0)")
    e_max = math.log(mod.bins)
    if np.any(mod.entropy < -ENTROPY_TOL):
        k = first(mod.entropy < -ENTROPY_TOL)
        refuse(f"entropy at {_cell(k)} is {_num(mod.entropy[k])} < 0")
    if np.any(mod.entropy > e_max + ENTROPY_TOL):
        k = first(mod.entropy > e_max + ENTROPY_TOL)
        refuse(f"entropy at {_cell(k)} is {_num(mod.entropy[k], e_max)} > "
               f"log {mod.bins} = {e_max:.4g}")
    norm = np.hypot(mod.direction[..., 0], mod.direction[..., 1])
    bad = mod.valid & (np.abs(norm - 1.0) > DIRECTION_TOL)
    if np.any(bad):
        k = first(bad)
        refuse(f"direction at {_cell(k)} has length {_num(norm[k], 1.0)}; a valid cell's "
               f"(cos, sin) must have length 1 (within {DIRECTION_TOL:g})")
    bad = ~mod.valid & (norm > 1.0 + DIRECTION_TOL)
    if np.any(bad):
        k = first(bad)
        refuse(f"direction at {_cell(k)} (not valid) has length {_num(norm[k], 1.0)} > 1")


def _overlap_matrix(src0: float, src_r: float, n_src: int, dst0: float, dst_r: float, n_dst: int):
    """``W[k, l]`` = fraction of source cell ``l`` (1-D) that lies in target cell ``k``."""
    s_lo = src0 + np.arange(n_src) * src_r
    d_lo = dst0 + np.arange(n_dst) * dst_r
    lo = np.maximum(d_lo[:, None], s_lo[None, :])
    hi = np.minimum(d_lo[:, None] + dst_r, s_lo[None, :] + src_r)
    return np.clip(hi - lo, 0.0, None) / src_r


# ---------------------------------------------------------------------- the class
@dataclass(frozen=True, eq=False)
class MapOfDynamics:
    """A Map of Dynamics on a :class:`~egomod.grid.GridSpec`.

    Build one with :meth:`from_detections`, :meth:`from_trajectories`,
    :meth:`from_histograms`, :meth:`from_maps` (derived maps only, e.g. a prediction) or
    :meth:`load`. Instances are immutable; every array is read-only.

    Attributes
    ----------
    grid : GridSpec
        The grid; every map below is ``(rows, cols[, …])`` in its convention.
    bins : int
        Number of direction bins B.
    histograms : ndarray of float64, shape (rows, cols, B), or None
        Orientation counts (or summed weights). ``None`` for a MoD given by its maps only.
    flow : ndarray of float64, shape (rows, cols)
        ``Σ_b h(b)`` [detections per cell over the time window], ≥ 0.
    direction : ndarray of float64, shape (rows, cols, 2)
        ``(cos, sin)`` of the dominant direction; ``(0, 0)`` where not ``valid``.
    entropy : ndarray of float64, shape (rows, cols)
        Directional entropy [nats], in ``[0, log B]``; 0 where not ``valid``.
    valid : ndarray of bool, shape (rows, cols)
        Cells with observed motion (``flow > 0``).
    metadata : dict
        JSON-able provenance. Standard keys: ``source`` (str), ``horizon_s`` (float or None),
        ``time_window`` ([t0, t1] in seconds or None), ``n_detections`` (kept),
        ``n_dropped_offgrid``, ``n_dropped_nonfinite``, ``n_dropped_static``.
    mixture : egomod.mixture.Mixture or None
        The motion mixture the histograms were computed from (an imported CLiFF-map,
        :mod:`egomod.formats`), validated on construction and saved with the MoD; None
        otherwise. :meth:`resample`, :meth:`masked` and ``+`` drop it.

    Raises
    ------
    InvalidArgumentError
        On construction (and so on :meth:`load`, as a ``ModFormatError`` naming the file)
        for a wrong shape or dtype, or maps no detections can produce: a non-finite value,
        negative flow or histogram count, entropy outside ``[0, log B]`` (by more than
        :data:`ENTROPY_TOL`), a ``valid`` cell with flow 0 or a direction whose length is not
        1 (within :data:`DIRECTION_TOL`). The message names the array, the first offending
        cell ``(row, col)`` and its value.
    """

    grid: GridSpec
    bins: int
    flow: np.ndarray
    direction: np.ndarray
    entropy: np.ndarray
    valid: np.ndarray
    histograms: np.ndarray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    mixture: Any = None

    def __post_init__(self) -> None:
        if not isinstance(self.grid, GridSpec):
            raise InvalidArgumentError(f"grid must be a GridSpec, got {type(self.grid).__name__}")
        bins = _check_bins(self.bins)
        shape = self.grid.shape
        specs = {
            "flow": (shape, np.float64),
            "direction": ((*shape, 2), np.float64),
            "entropy": (shape, np.float64),
            "valid": (shape, np.bool_),
        }
        if self.histograms is not None:
            specs["histograms"] = ((*shape, bins), np.float64)
        for name, (want, dtype) in specs.items():
            arr = np.asarray(getattr(self, name))
            if arr.shape != want:
                raise InvalidArgumentError(
                    f"MoD {name} must have shape {want} for grid {shape} and {bins} bins, "
                    f"got {arr.shape}"
                )
            if dtype is np.bool_:
                if arr.dtype != np.bool_:
                    raise InvalidArgumentError(f"MoD {name} must be boolean, got {arr.dtype}")
            else:
                if arr.dtype.kind not in "biuf":  # strings, objects, complex: not a measure
                    raise InvalidArgumentError(
                        f"MoD {name} must hold real numbers, got dtype {arr.dtype}")
                arr = arr.astype(np.float64, copy=True)
            arr = np.array(arr, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "bins", bins)
        _check_physics(self)
        if self.mixture is not None:
            from egomod.mixture import Mixture

            if not isinstance(self.mixture, Mixture):
                raise InvalidArgumentError(
                    f"MoD mixture must be an egomod.mixture.Mixture, got "
                    f"{type(self.mixture).__name__}")
            if self.mixture.shape != shape:
                raise InvalidArgumentError(
                    f"MoD mixture index has shape {self.mixture.shape}, not the grid's {shape}")
        object.__setattr__(self, "metadata", json.loads(json.dumps(dict(self.metadata))))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_histograms(
        cls, histograms, *, grid: GridSpec, metadata: Mapping[str, Any] | None = None
    ) -> MapOfDynamics:
        """A MoD from orientation histograms ``(rows, cols, B)`` (counts or weights ≥ 0)."""
        h = np.asarray(histograms, dtype=np.float64)
        if h.ndim != 3:
            raise InvalidArgumentError(
                f"histograms must have shape (rows, cols, bins), got {h.shape}"
            )
        _check_bins(h.shape[-1])
        if h.shape[:2] != grid.shape:
            raise InvalidArgumentError(
                f"histograms of shape {h.shape} do not fit grid shape {grid.shape}"
            )
        bad = ~np.isfinite(h) | (h < 0)
        if np.any(bad):
            k = np.unravel_index(int(np.argmax(bad)), bad.shape)
            raise InvalidArgumentError(
                f"MoD histograms at {_cell(k)} is {_num(h[k])} (must be finite and >= 0)")
        flow, direction, entropy, valid = _derive(h)
        return cls(
            grid=grid,
            bins=h.shape[-1],
            flow=flow,
            direction=direction,
            entropy=entropy,
            valid=valid,
            histograms=h,
            metadata=dict(metadata or {}),
        )

    @classmethod
    def from_maps(
        cls,
        *,
        grid: GridSpec,
        flow,
        direction,
        entropy,
        valid=None,
        bins: int = DEFAULT_BINS,
        metadata: Mapping[str, Any] | None = None,
    ) -> MapOfDynamics:
        """A MoD from its derived maps only (no histograms), e.g. a network's prediction.

        ``direction`` ``(rows, cols, 2)`` is re-normalised to unit length where it is not
        zero; on a ``valid`` cell where it is zero (opposite flows cancelling in
        :meth:`resample`) it becomes ``(1, 0)``, bin 0, as a histogram tie takes the lowest
        bin. ``valid`` defaults to ``flow > 0``; ``entropy`` is clipped to ``[0, log B]``.
        The result is validated like every MoD (``valid`` ⇒ flow > 0, see the class).
        """
        bins = _check_bins(bins)
        flow = np.asarray(flow, dtype=np.float64)
        direction = np.asarray(direction, dtype=np.float64)
        entropy = np.asarray(entropy, dtype=np.float64)
        for name, arr in (("flow", flow), ("direction", direction), ("entropy", entropy)):
            if not np.all(np.isfinite(arr)):
                raise InvalidArgumentError(f"MoD {name} contains NaN or inf")
        if direction.shape != (*grid.shape, 2):
            raise InvalidArgumentError(
                f"MoD direction must have shape {(*grid.shape, 2)}, got {direction.shape}"
            )
        norm = np.linalg.norm(direction, axis=-1, keepdims=True)
        direction = np.where(norm > 0, direction / np.where(norm > 0, norm, 1.0), 0.0)
        if valid is None:
            valid = flow > 0
        valid = np.asarray(valid)
        if valid.shape == grid.shape:
            tie = (valid.astype(bool) & (norm[..., 0] == 0))[..., None]
            direction = np.where(tie, np.array([1.0, 0.0]), direction)
        return cls(
            grid=grid,
            bins=bins,
            flow=np.clip(flow, 0.0, None),
            direction=direction,
            entropy=np.clip(entropy, 0.0, math.log(bins)),
            valid=np.asarray(valid, dtype=bool),
            histograms=None,
            metadata=dict(metadata or {}),
        )

    @classmethod
    def from_detections(
        cls,
        x,
        y,
        alpha,
        *,
        grid: GridSpec,
        bins: int = DEFAULT_BINS,
        weights=None,
        metadata: Mapping[str, Any] | None = None,
    ) -> MapOfDynamics:
        """Accumulate detections ``(x, y, α)`` into orientation histograms.

        Fully vectorised (one ``numpy.bincount``). Detections with a non-finite x, y, α or
        weight are dropped and counted in ``metadata["n_dropped_nonfinite"]``; detections off
        the grid are dropped and counted in ``metadata["n_dropped_offgrid"]``.

        Parameters
        ----------
        x, y : array_like, shape (N,)
            Positions in the world frame [m].
        alpha : array_like, shape (N,)
            Motion directions [rad], counter-clockwise from +x (any real value; wrapped).
        grid : GridSpec
        bins : int, default 8
            Number of direction bins B (≥ 2).
        weights : array_like, shape (N,), optional
            Non-negative weight per detection (default 1: histograms are counts).
        metadata : mapping, optional
            Extra provenance merged into the result's metadata (``source`` defaults to
            ``"detections"``).
        """
        bins = _check_bins(bins)
        x = np.asarray(x, dtype=np.float64).ravel()
        y = np.asarray(y, dtype=np.float64).ravel()
        a = np.asarray(alpha, dtype=np.float64).ravel()
        if not (x.shape == y.shape == a.shape):
            raise InvalidArgumentError(
                f"x, y and alpha must have the same length, got {x.size}, {y.size}, {a.size}"
            )
        w = None
        if weights is not None:
            w = np.asarray(weights, dtype=np.float64).ravel()
            if w.shape != x.shape:
                raise InvalidArgumentError(
                    f"weights must have the same length as x ({x.size}), got {w.size}"
                )
            if np.any(w[np.isfinite(w)] < 0):
                raise InvalidArgumentError("weights must be >= 0")
        h, n_kept, n_nonfinite = _accumulate(x, y, a, w, grid, bins)
        n_offgrid = int(x.size - n_nonfinite - n_kept)
        meta = {
            "source": "detections",
            "horizon_s": None,
            "time_window": None,
            "n_detections": n_kept,
            "n_dropped_offgrid": n_offgrid,
            "n_dropped_nonfinite": n_nonfinite,
        }
        meta.update(dict(metadata or {}))
        return cls.from_histograms(h, grid=grid, metadata=meta)

    @classmethod
    def from_trajectories(
        cls,
        tracks,
        *,
        grid: GridSpec,
        bins: int = DEFAULT_BINS,
        min_displacement: float = DEFAULT_MIN_DISPLACEMENT,
        metadata: Mapping[str, Any] | None = None,
    ) -> MapOfDynamics:
        """A MoD from tracked trajectories (e.g. ETH/UCY, or a simulator's ground truth).

        Each consecutive pair of samples of one id (ordered by time) gives one detection at
        the *later* position with ``α = atan2(Δy, Δx)`` (the paper's centroid displacement).
        Pairs that move less than ``min_displacement`` metres have no defined direction and
        are dropped (``metadata["n_dropped_static"]``); a track's first sample gives none.

        Parameters
        ----------
        tracks : array_like, shape (N, ≥4)
            Rows ``(t [s], id, x [m], y [m], …)``; extra columns are ignored.
        grid : GridSpec
        bins : int, default 8
        min_displacement : float, default 0.02
            Minimum step length [m] for a pair to count, ≥ 0.
        """
        tr = np.asarray(tracks, dtype=np.float64)
        if tr.ndim != 2 or tr.shape[1] < 4:
            raise InvalidArgumentError(
                f"tracks must be an (N, 4) array of (t, id, x, y) rows, got shape {tr.shape}"
            )
        if not (math.isfinite(min_displacement) and min_displacement >= 0):
            raise InvalidArgumentError(
                f"min_displacement must be finite and >= 0 m, got {min_displacement!r}"
            )
        if not np.all(np.isfinite(tr[:, :2])):
            raise InvalidArgumentError("tracks have non-finite time or id values")
        order = np.lexsort((tr[:, 0], tr[:, 1]))  # by id, then time
        t, ids, x, y = (tr[order, k] for k in range(4))
        same = ids[1:] == ids[:-1]
        dx = x[1:] - x[:-1]
        dy = y[1:] - y[:-1]
        with np.errstate(invalid="ignore"):
            step = np.hypot(dx, dy)
            moving = step >= min_displacement
        nonfinite_pair = same & ~np.isfinite(step)
        keep = same & moving & ~nonfinite_pair
        n_static = int(np.count_nonzero(same & np.isfinite(step) & ~moving))
        alpha = np.arctan2(dy[keep], dx[keep])
        meta = {
            "source": "trajectories",
            "time_window": [float(t.min()), float(t.max())] if t.size else None,
            "n_dropped_static": n_static,
            "min_displacement_m": float(min_displacement),
        }
        meta.update(dict(metadata or {}))
        mod = cls.from_detections(
            x[1:][keep], y[1:][keep], alpha, grid=grid, bins=bins, metadata=meta
        )
        if np.any(nonfinite_pair):
            mod.metadata["n_dropped_nonfinite"] += int(np.count_nonzero(nonfinite_pair))
        return mod

    # ------------------------------------------------------------------ operations
    @property
    def has_histograms(self) -> bool:
        """Whether the MoD carries its orientation histograms."""
        return self.histograms is not None

    @property
    def max_entropy(self) -> float:
        """``log B`` [nats], the largest possible entropy."""
        return math.log(self.bins)

    def __add__(self, other: MapOfDynamics) -> MapOfDynamics:
        """Sum of two histogram MoDs on one grid with one bin count (counts add up)."""
        if not isinstance(other, MapOfDynamics):
            return NotImplemented
        self.grid.require_same(other.grid, "MoD grids")
        if self.bins != other.bins:
            raise InvalidArgumentError(f"cannot add MoDs with {self.bins} and {other.bins} bins")
        if self.histograms is None or other.histograms is None:
            raise InvalidArgumentError("only MoDs that carry histograms can be added")
        meta: dict[str, Any] = {"source": "sum"}
        for key in ("n_detections", "n_dropped_offgrid", "n_dropped_nonfinite", "n_dropped_static"):
            if key in self.metadata or key in other.metadata:
                meta[key] = int(self.metadata.get(key) or 0) + int(other.metadata.get(key) or 0)
        windows = [m.metadata.get("time_window") for m in (self, other)]
        if all(windows):
            meta["time_window"] = [min(w[0] for w in windows), max(w[1] for w in windows)]
        meta["parts"] = [self.metadata, other.metadata]
        return MapOfDynamics.from_histograms(
            self.histograms + other.histograms, grid=self.grid, metadata=meta
        )

    def masked(self, mask) -> MapOfDynamics:
        """The MoD restricted to the cells where ``mask`` (bool, ``(rows, cols)``) is True.

        Cells outside become unobserved (flow 0, not valid). Used for field-of-view crops.
        """
        mask = np.asarray(mask)
        if mask.shape != self.grid.shape or mask.dtype != np.bool_:
            raise InvalidArgumentError(
                f"mask must be a boolean array of shape {self.grid.shape}, "
                f"got {mask.dtype} {mask.shape}"
            )
        meta = {**self.metadata, "masked": True}
        if self.histograms is not None:
            return MapOfDynamics.from_histograms(
                np.where(mask[..., None], self.histograms, 0.0), grid=self.grid, metadata=meta
            )
        return MapOfDynamics(
            grid=self.grid,
            bins=self.bins,
            flow=np.where(mask, self.flow, 0.0),
            direction=np.where(mask[..., None], self.direction, 0.0),
            entropy=np.where(mask, self.entropy, 0.0),
            valid=self.valid & mask,
            metadata=meta,
        )

    def resample(self, grid: GridSpec) -> MapOfDynamics:
        """The MoD on another grid, conserving counts (area-weighted).

        Each source cell's histogram (or flow) is spread over the target cells in proportion
        to the area they share with it, as if detections were uniform within a cell; counts
        that fall off the target grid are lost. This works both for coarsening and refining.
        For a MoD without histograms, entropy and direction are averaged over the source
        cells weighted by shared area × flow (direction then re-normalised), and flow is
        spread like a histogram.
        """
        if not isinstance(grid, GridSpec):
            raise InvalidArgumentError(f"grid must be a GridSpec, got {type(grid).__name__}")
        if grid == self.grid:
            return self
        src = self.grid
        wy = _overlap_matrix(src.origin[1], src.resolution, src.rows,
                             grid.origin[1], grid.resolution, grid.rows)
        wx = _overlap_matrix(src.origin[0], src.resolution, src.cols,
                             grid.origin[0], grid.resolution, grid.cols)
        meta = {**self.metadata, "resampled_from": src.to_dict()}

        def spread(a: np.ndarray) -> np.ndarray:  # (rows, cols, K) → (R, C, K)
            return np.einsum("Ii,ijk,Jj->IJk", wy, a, wx, optimize=True)

        if self.histograms is not None:
            h = np.clip(spread(self.histograms), 0.0, None)
            return MapOfDynamics.from_histograms(h, grid=grid, metadata=meta)
        f = self.flow[..., None]
        flow = spread(f)[..., 0]
        num_e = spread(f * self.entropy[..., None])[..., 0]
        vec = spread(f * self.direction)
        with np.errstate(invalid="ignore", divide="ignore"):
            entropy = np.where(flow > 0, num_e / np.where(flow > 0, flow, 1.0), 0.0)
        valid = (spread(self.valid[..., None].astype(np.float64))[..., 0] > 0) & (flow > 0)
        return MapOfDynamics.from_maps(
            grid=grid,
            flow=np.clip(flow, 0.0, None),
            direction=np.where(valid[..., None], vec, 0.0),
            entropy=entropy,
            valid=valid,
            bins=self.bins,
            metadata=meta,
        )

    def summary(self) -> str:
        """A few human-readable lines: grid, detections kept/dropped, valid cells, ranges."""
        g = self.grid
        m = self.metadata
        lines = [
            f"grid        {g.rows} x {g.cols} cells @ {g.resolution:g} m, origin "
            f"({g.origin[0]:g}, {g.origin[1]:g}) m, bins {self.bins}",
        ]
        if "n_detections" in m:
            dropped = ", ".join(
                f"{k[len('n_dropped_'):]} {m[k]}" for k in
                ("n_dropped_offgrid", "n_dropped_nonfinite", "n_dropped_static") if k in m
            )
            lines.append(f"detections  {m['n_detections']} kept; dropped: {dropped or 'none'}")
        if m.get("time_window"):
            t0, t1 = m["time_window"]
            lines.append(f"time window {t0:g} .. {t1:g} s ({t1 - t0:g} s)")
        nv = int(self.valid.sum())
        lines.append(f"valid cells {nv} of {g.size} ({100.0 * nv / g.size:.1f} %)")
        if self.mixture is not None:
            mx = self.mixture
            lines.append(f"mixture     {mx.ids.size} locations, {mx.n_components} components, "
                         f"{int((mx.cell_location >= 0).sum())} cells sampled")
        if nv:
            f = self.flow[self.valid]
            e = self.entropy[self.valid]
            lines.append(
                f"flow        max {f.max():g}, mean over valid {f.mean():.3g}, total {f.sum():g}"
            )
            lines.append(
                f"entropy     mean over valid {e.mean():.3f} nats (max possible "
                f"{self.max_entropy:.3f})"
            )
        return "\n".join(lines)

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> Path:
        """Write one ``.npz`` (atomically) with a versioned JSON header; returns the path.

        The header holds the format name and version, the grid, the bin count, the metadata
        and the git SHA of the writing code. The arrays are ``flow``, ``direction``,
        ``entropy``, ``valid`` and, when present, ``histograms``.
        """
        path = Path(path)
        header = {
            "format": FILE_FORMAT,
            "version": FILE_VERSION,
            "grid": self.grid.to_dict(),
            "bins": self.bins,
            "has_histograms": self.histograms is not None,
            "has_mixture": self.mixture is not None,
            "metadata": self.metadata,
            "git_sha": git_sha(),
        }
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        if self.histograms is not None:
            arrays["histograms"] = self.histograms
        if self.mixture is not None:
            arrays.update(self.mixture.to_arrays())
        with atomic_write(path) as fh:
            np.savez_compressed(fh, header=np.array(json.dumps(header)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> MapOfDynamics:
        """Read a file written by :meth:`save`, and validate it like a constructed MoD.

        Raises :class:`~egomod.errors.ModFormatError`, one line starting with the file name,
        for a missing file; a file that is not a MoD ``.npz`` (``"FILE: not a MoD .npz file
        (…)"``: text, another zip, a truncated or corrupt archive, a bad header); another
        format version; a missing array; and every refusal of the constructor (shape, dtype,
        physics: ``"FILE: entropy at cell (3, 4) is 2.31 > log 8 = 2.079"``).
        """
        path = Path(path)
        if not path.is_file():
            raise ModFormatError(f"{path}: no such MoD file")

        def not_a_mod(why) -> ModFormatError:
            return ModFormatError(f"{path}: not a MoD .npz file ({_one_line(why)})")

        try:
            with path.open("rb") as fh:
                magic = fh.read(4)
        except OSError as exc:
            raise ModFormatError(f"{path}: cannot read MoD file ({exc.strerror or exc})") from exc
        if magic[:2] != b"PK":  # a zip archive (and so an .npz) starts with "PK"
            raise not_a_mod("an empty file" if not magic else
                            f"it starts with {magic!r}, not with a zip archive's b'PK'")
        try:
            with np.load(path, allow_pickle=False) as z:
                if not hasattr(z, "files"):  # np.load gave one array: an .npy file
                    raise not_a_mod("a single .npy array")
                if "header" not in z.files:
                    raise not_a_mod(f"no 'header' array; it holds {sorted(z.files)[:8]}")
                header = json.loads(str(z["header"]))
                if not isinstance(header, dict) or header.get("format") != FILE_FORMAT:
                    fmt = header.get("format") if isinstance(header, dict) else header
                    raise not_a_mod(f"header format {fmt!r}, not {FILE_FORMAT!r}")
                if header.get("version") != FILE_VERSION:
                    raise ModFormatError(
                        f"{path}: MoD file version {header.get('version')!r} is not supported "
                        f"(this egomod reads version {FILE_VERSION})"
                    )
                want = list(_ARRAYS) + (["histograms"] if header.get("has_histograms") else [])
                if header.get("has_mixture"):
                    from egomod.mixture import MIXTURE_ARRAYS

                    want += [f"mixture_{n}" for n in MIXTURE_ARRAYS]
                missing = [n for n in want if n not in z.files]
                if missing:
                    raise ModFormatError(f"{path}: MoD file lacks array(s) {missing}")
                arrays = {n: z[n] for n in want}
        except ModFormatError:
            raise
        except Exception as exc:  # truncated zip (BadZipFile, EOFError, zlib), bad JSON, ...
            raise not_a_mod(f"truncated or corrupt: {type(exc).__name__}: {exc}") from exc
        try:
            grid = GridSpec.from_dict(header["grid"])
            mixture = None
            if header.get("has_mixture"):
                from egomod.mixture import Mixture

                mixture = Mixture.from_arrays(arrays)
            return cls(
                grid=grid,
                bins=header["bins"],
                flow=arrays["flow"],
                direction=arrays["direction"],
                entropy=arrays["entropy"],
                valid=arrays["valid"],
                histograms=arrays.get("histograms"),
                metadata=header.get("metadata", {}),
                mixture=mixture,
            )
        except KeyError as exc:
            raise ModFormatError(f"{path}: MoD header lacks {exc}") from exc
        except (InvalidArgumentError, TypeError, ValueError) as exc:
            msg = _one_line(exc)
            msg = msg[len("MoD "):] if msg.startswith("MoD ") else msg
            raise ModFormatError(f"{path}: {msg}") from exc


def _one_line(text) -> str:
    return " ".join(str(text).split())


# ---------------------------------------------------------------------- trajectory files
def read_trajectories(path: str | os.PathLike, *, frame_rate: float = 25.0) -> np.ndarray:
    """Read pedestrian trajectories as rows ``(t [s], id, x [m], y [m])``.

    Accepted forms (detected from the file itself):

    * **ETH/UCY text**, whitespace/tab separated, no header: 4 columns
      ``frame id x y`` or 5 columns ``frame id label x y`` (the copy in
      ``data/ethucy`` adds an integer label column, ignored). Frames are converted to
      seconds with ``t = frame / frame_rate``; the benchmark's frames are at 25 fps (samples
      every 10 frames = 0.4 s), hence the default.
    * **CSV with a header** naming at least ``t``, ``id``, ``x``, ``y`` (any order; other
      columns such as ``vx, vy`` are ignored); ``t`` is already in seconds.

    Returns
    -------
    ndarray of float64, shape (N, 4)

    Raises
    ------
    TrajectoryFormatError
        Naming the file and line for a wrong column count or a value that is not a number.
    """
    path = Path(path)
    if not (math.isfinite(frame_rate) and frame_rate > 0):
        raise InvalidArgumentError(f"frame_rate must be finite and > 0, got {frame_rate!r}")
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise TrajectoryFormatError(f"{path}: no such trajectory file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryFormatError(f"{path}: cannot read ({exc})") from exc
    lines = [(n, ln) for n, ln in enumerate(text.splitlines(), start=1) if ln.strip()]
    if not lines:
        raise TrajectoryFormatError(f"{path}: the file is empty")
    if not any(_is_number(tok) for tok in lines[0][1].replace(",", " ").split()):
        return _read_csv_with_header(path, lines)  # a header line: no token is a number
    rows = []
    ncols = None
    for n, ln in lines:
        parts = ln.replace(",", " ").split()
        if ncols is None:
            ncols = len(parts)
            if ncols not in (4, 5):
                raise TrajectoryFormatError(
                    f"{path}:{n}: expected 4 columns (frame id x y) or 5 (frame id label x y), "
                    f"got {ncols}"
                )
        elif len(parts) != ncols:
            raise TrajectoryFormatError(
                f"{path}:{n}: expected {ncols} columns like line {lines[0][0]}, got {len(parts)}"
            )
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            raise TrajectoryFormatError(f"{path}:{n}: not a number in {ln.strip()!r}") from None
    arr = np.asarray(rows, dtype=np.float64)
    if ncols == 5:
        arr = arr[:, [0, 1, 3, 4]]
    arr[:, 0] /= frame_rate
    _check_finite_tracks(path, arr)
    return arr


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _read_csv_with_header(path: Path, lines: list[tuple[int, str]]) -> np.ndarray:
    sep = "," if "," in lines[0][1] else None
    names = [c.strip().lower() for c in lines[0][1].split(sep)]
    missing = [c for c in ("t", "id", "x", "y") if c not in names]
    if missing:
        raise TrajectoryFormatError(
            f"{path}:{lines[0][0]}: header {names} lacks column(s) {missing} (need t,id,x,y)"
        )
    idx = [names.index(c) for c in ("t", "id", "x", "y")]
    rows = []
    for n, ln in lines[1:]:
        parts = [p.strip() for p in ln.split(sep)]
        if len(parts) != len(names):
            raise TrajectoryFormatError(
                f"{path}:{n}: expected {len(names)} columns as in the header, got {len(parts)}"
            )
        try:
            rows.append([float(parts[k]) for k in idx])
        except ValueError:
            raise TrajectoryFormatError(f"{path}:{n}: not a number in {ln.strip()!r}") from None
    arr = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
    _check_finite_tracks(path, arr)
    return arr


def _check_finite_tracks(path: Path, arr: np.ndarray) -> None:
    bad = ~np.all(np.isfinite(arr), axis=1)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise TrajectoryFormatError(f"{path}: row {k + 1} has a non-finite value {arr[k].tolist()}")


def write_trajectories_csv(path: str | os.PathLike, tracks, *, columns=("t", "id", "x", "y")):
    """Write trajectory rows as a CSV with a header (atomically); the inverse of the reader."""
    tracks = np.asarray(tracks, dtype=np.float64)
    if tracks.ndim != 2 or tracks.shape[1] != len(columns):
        raise InvalidArgumentError(
            f"tracks must have shape (N, {len(columns)}) for columns {list(columns)}, "
            f"got {tracks.shape}"
        )
    with atomic_write(path, "w") as fh:
        fh.write(",".join(columns) + "\n")
        np.savetxt(fh, tracks, delimiter=",", fmt="%.6g")
