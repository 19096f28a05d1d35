"""Per-cell motion mixtures (CLiFF-map style) kept alongside a MoD's histograms.

A CLiFF-map (Kucner et al.) describes the motion at each *location* by a mixture of
semi-wrapped normal components over ``(θ, r)``: heading ``θ`` [rad] (wrapped) and speed ``r``
[m/s] (linear), each with a mixing weight ``P``, a mean ``(th, r)`` and a 2×2 covariance. A
histogram keeps only the heading marginal binned into B bins; :class:`Mixture` keeps the
components themselves, for costs that need them (``upstream="mixture"`` in
:class:`flowplan.costmap.CostWeights`).

Layout: ``L`` locations with up to ``K`` components each (padding components have weight 0),
and a ``(rows, cols)`` index from every MoD cell to the location it was sampled from
(``-1``: none). The MoD's grid is what ``cell_location`` is shaped like.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from egomod.errors import InvalidArgumentError

__all__ = ["Mixture", "MIXTURE_ARRAYS"]

MIXTURE_ARRAYS = ("cell_location", "weight", "heading", "speed", "cov", "p", "q", "xy", "ids")
"""Array names of a :class:`Mixture` (saved in a MoD ``.npz`` as ``mixture_<name>``)."""


@dataclass(frozen=True, eq=False)
class Mixture:
    """Mixture components per location and the cell → location index.

    Attributes
    ----------
    cell_location : ndarray of int64, (rows, cols)
        Location index of each cell, ``-1`` where no location was sampled.
    weight : ndarray of float64, (L, K)
        Mixing weight ``P`` of each component, ``>= 0`` (0 for padding).
    heading : ndarray of float64, (L, K)
        Mean heading ``th`` [rad].
    speed : ndarray of float64, (L, K)
        Mean speed ``r`` [m/s], ``>= 0``.
    cov : ndarray of float64, (L, K, 2, 2)
        Covariance of ``(θ, r)`` [rad², rad·m/s, (m/s)²], symmetric positive definite for
        every component with weight > 0.
    p, q : ndarray of float64, (L,)
        Motion ratio and observation ratio in ``[0, 1]`` (1 and 0 where the file left them
        empty).
    xy : ndarray of float64, (L, 2)
        Location positions [m].
    ids : ndarray of int64, (L,)
        Location ids as in the source file.

    Raises
    ------
    InvalidArgumentError
        On construction, for wrong shapes, non-finite values, negative weights or speeds,
        ratios outside ``[0, 1]``, a covariance that is not symmetric positive definite or an
        index out of range, naming the first offending location.
    """

    cell_location: np.ndarray
    weight: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    cov: np.ndarray
    p: np.ndarray
    q: np.ndarray
    xy: np.ndarray
    ids: np.ndarray

    def __post_init__(self) -> None:
        w = np.asarray(self.weight, dtype=np.float64)
        if w.ndim != 2:
            raise InvalidArgumentError(f"mixture weight must have shape (L, K), got {w.shape}")
        n_loc, k = w.shape
        want = {"weight": (n_loc, k), "heading": (n_loc, k), "speed": (n_loc, k),
                "cov": (n_loc, k, 2, 2), "p": (n_loc,), "q": (n_loc,), "xy": (n_loc, 2),
                "ids": (n_loc,)}
        for name in MIXTURE_ARRAYS:
            raw = np.asarray(getattr(self, name))
            if raw.dtype.kind not in "biuf":
                raise InvalidArgumentError(f"mixture {name} must hold numbers, got {raw.dtype}")
            kind = np.int64 if name in ("cell_location", "ids") else np.float64
            arr = np.array(raw, dtype=kind, copy=True)
            if name in want and arr.shape != want[name]:
                raise InvalidArgumentError(
                    f"mixture {name} must have shape {want[name]}, got {arr.shape}")
            if name == "cell_location" and arr.ndim != 2:
                raise InvalidArgumentError(
                    f"mixture cell_location must be (rows, cols), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                loc = _first(~np.isfinite(arr))
                raise InvalidArgumentError(f"mixture {name} is not finite at {_where(name, loc)}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        self._check_physics(n_loc)

    def _check_physics(self, n_loc: int) -> None:
        def refuse(what: str, loc: int):
            raise InvalidArgumentError(
                f"mixture location id {int(self.ids[loc])}: {what}")

        if np.any(self.weight < 0):
            loc, kk = _first(self.weight < 0)
            refuse(f"component {kk} has weight P = {self.weight[loc, kk]:g} < 0", loc)
        if np.any(self.speed < 0):
            loc, kk = _first(self.speed < 0)
            refuse(f"component {kk} has speed r = {self.speed[loc, kk]:g} < 0", loc)
        for name in ("p", "q"):
            a = getattr(self, name)
            if np.any((a < 0) | (a > 1)):
                (loc,) = _first((a < 0) | (a > 1))
                refuse(f"{name} = {a[loc]:g} is outside [0, 1]", loc)
        c = self.cov
        e11, e12, e21, e22 = c[..., 0, 0], c[..., 0, 1], c[..., 1, 0], c[..., 1, 1]
        live = self.weight > 0
        asym = live & (np.abs(e12 - e21) > 1e-9 * (1.0 + np.abs(e12)))
        if np.any(asym):
            loc, kk = _first(asym)
            refuse(f"component {kk} covariance is not symmetric (e_12 = {e12[loc, kk]:g}, "
                   f"e_21 = {e21[loc, kk]:g})", loc)
        det = e11 * e22 - e12 * e21
        not_pd = live & ~((e11 > 0) & (det > 0))
        if np.any(not_pd):
            loc, kk = _first(not_pd)
            refuse(f"component {kk} covariance is not positive definite (e_11 = "
                   f"{e11[loc, kk]:g}, e_22 = {e22[loc, kk]:g}, determinant "
                   f"{det[loc, kk]:g})", loc)
        idx = self.cell_location
        if np.any((idx < -1) | (idx >= n_loc)):
            i, j = _first((idx < -1) | (idx >= n_loc))
            raise InvalidArgumentError(
                f"mixture cell_location at cell ({i}, {j}) is {int(idx[i, j])}, not in "
                f"[-1, {n_loc})")

    # ------------------------------------------------------------------ derived
    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the MoD grid the index belongs to."""
        return tuple(self.cell_location.shape)

    @property
    def n_components(self) -> int:
        """Number of components with weight > 0."""
        return int(np.count_nonzero(self.weight > 0))

    def heading_resultant(self) -> np.ndarray:
        """``(rows, cols, 2)``: the mean resultant vector of each cell's heading distribution.

        For one wrapped normal component ``E[(cos θ, sin θ)] = e^{−σ²/2} (cos μ, sin μ)`` with
        ``σ² = e_11``; for the mixture, the ``P``-weighted mean over components divided by
        ``Σ P``. Its length is in ``[0, 1]`` (1: every motion heads the same way); zero on
        cells without a location or without components.
        """
        w = self.weight
        tot = w.sum(axis=1)
        damp = np.exp(-0.5 * self.cov[..., 0, 0])
        with np.errstate(invalid="ignore", divide="ignore"):
            vx = np.where(tot > 0, (w * damp * np.cos(self.heading)).sum(axis=1) / tot, 0.0)
            vy = np.where(tot > 0, (w * damp * np.sin(self.heading)).sum(axis=1) / tot, 0.0)
        out = np.zeros((*self.shape, 2))
        has = self.cell_location >= 0
        loc = self.cell_location[has]
        out[has, 0] = vx[loc]
        out[has, 1] = vy[loc]
        return out

    def to_arrays(self, prefix: str = "mixture_") -> dict[str, np.ndarray]:
        """The arrays, named ``prefix + name`` (for ``numpy.savez``)."""
        return {prefix + n: getattr(self, n) for n in MIXTURE_ARRAYS}

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "mixture_") -> Mixture:
        """Inverse of :meth:`to_arrays`."""
        return cls(**{n: arrays[prefix + n] for n in MIXTURE_ARRAYS})


def _first(bad: np.ndarray) -> tuple[int, ...]:
    return tuple(int(v) for v in np.unravel_index(int(np.argmax(bad)), bad.shape))


def _where(name: str, idx: tuple[int, ...]) -> str:
    if name == "cell_location":
        return f"cell {idx}"
    return f"location index {idx[0]}" + (f" component {idx[1]}" if len(idx) > 1 else "")


def wrapped_normal_bins(mean, var, bins: int) -> np.ndarray:
    """Exact probability of each of ``bins`` heading bins under a wrapped normal.

    Bin ``b`` is ``[b·2π/B − π/B, b·2π/B + π/B)`` (the MoD convention). With
    ``σ = √var``::

        P(b) = Σ_n [Φ((hi_b + 2πn − μ)/σ) − Φ((lo_b + 2πn − μ)/σ)]

    summed over the wraps ``n = −N … N``, ``N = ⌈(8σ + π)/2π⌉ + 1``: the terms left out lie
    beyond 8σ, below 1e-15 of the mass. ``mean`` and ``var`` broadcast; returns
    ``(*shape, bins)`` that sums to 1 (up to rounding).
    """
    from scipy.special import ndtr

    mu = np.asarray(mean, dtype=np.float64)[..., None]
    sd = np.sqrt(np.asarray(var, dtype=np.float64))[..., None]
    width = 2 * math.pi / bins
    lo = np.arange(bins) * width - width / 2
    n_wrap = int(math.ceil((8 * float(np.max(sd, initial=0.0)) + math.pi) / (2 * math.pi))) + 1
    out = np.zeros(np.broadcast_shapes(mu.shape, sd.shape)[:-1] + (bins,))
    # Centre the mean in [−π, π) so the wrap window is symmetric around it.
    mu = (mu + math.pi) % (2 * math.pi) - math.pi
    for n in range(-n_wrap, n_wrap + 1):
        shift = 2 * math.pi * n
        out += ndtr((lo + width + shift - mu) / sd) - ndtr((lo + shift - mu) / sd)
    return out
