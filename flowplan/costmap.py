"""The cost builder: occupancy + Map of Dynamics → asymmetric 8-connected edge costs.

Layers, nav2 ``costmap_2d`` style, all on one :class:`~egomod.grid.GridSpec`:

* **occupancy** (:attr:`Costmap.obstacles`): occupied cells are lethal; unknown cells are
  lethal too unless ``unknown_is_lethal=False``;
* **inflation** (:attr:`Costmap.inflated`): every cell whose centre lies within
  ``inflation_radius`` metres (``<=``) of the centre of an obstacle cell is lethal as well
  (the robot's radius; a Euclidean distance transform,
  :func:`scipy.ndimage.distance_transform_edt`);
* **flow** (:attr:`Costmap.multipliers`): a direction-dependent multiplier ``m ≥ 1`` per cell
  and move, from the MoD (DESIGN.md §4).

The flow layer
--------------
For a motion with heading ``α`` through cell ``c`` (``f̂`` = normalised flow, ``κ`` =
confidence, ``d`` = dominant direction)::

    m(c, α) = 1 + w_flow·f̂ + w_up·f̂·κ·(1 − cos(α − d))/2 + w_ent·f̂·(1 − κ)        (dominant)
    m(c, α) = 1 + w_flow·f̂ + w_up·f̂·Σ_b p_b (1 − cos(α − θ_b))/2 + w_ent·f̂·(1 − κ)  (histogram)
    m(c, α) = 1 + w_flow·f̂ + w_up·f̂·(1 − v·(cos α, sin α))/2 + w_ent·f̂·(1 − κ)       (mixture)

* ``f̂ = min(1, flow / F)`` on valid cells (0 elsewhere), where ``F`` is the
  ``flow_percentile``-th percentile of the flow over the MoD's valid cells (default the 95th:
  robust to a few crowded cells; :attr:`Costmap.flow_scale` holds the ``F`` used);
* ``κ`` (:func:`direction_confidence`, ``CostWeights.confidence``, default ``"auto"``): the
  larger of the entropy ramp ``clip((kappa_zero − e/log B) / (kappa_zero − kappa_full), 0, 1)``
  (1 where the entropy ``e`` is at most ``kappa_full·log B``, default ⅙, 0 from
  ``kappa_zero·log B`` on, default ⅓, the ECR threshold) and, for a MoD with histograms, the
  ramp ``clip((R_d − resultant_zero) / (resultant_full − resultant_zero), 0, 1)`` on the mean
  resultant along the dominant direction (:func:`resultant_length`; defaults 0.25, 0.75),
  which sees the direction of smooth real maps whose entropy is high everywhere; 0 on
  unobserved cells;
* in the ``"mixture"`` variant ``v`` is the mean resultant heading vector of the MoD's motion
  mixture (:meth:`egomod.mixture.Mixture.heading_resultant`): the term is the expectation of
  ``(1 − cos(α − θ))/2`` under the mixture's heading distribution;
* in the ``"histogram"`` variant ``p_b`` is the cell's normalised histogram and ``θ_b = b·2π/B``;
  the histogram's spread already expresses the (un)certainty, so ``κ`` does not multiply it
  (a uniform histogram costs ``w_up·f̂/2`` in every direction).

All variants are ``a0 + a_c·cos α + a_s·sin α`` per cell with ``a0 − |(a_c, a_s)| ≥ 1``, so
``m ≥ 1`` for every heading: moves never cost less than their length and the octile
heuristic stays admissible and consistent. :attr:`Costmap.field` stores ``(a0, a_c, a_s)``;
the same coefficients give the 8 grid moves (:attr:`Costmap.multipliers`) and any heading of a
continuous motion (:func:`path_cost`, used by the OMPL objective), so the two agree.

Moves and edge costs
--------------------
Move ``k = 0 … 7`` has heading ``α_k = k·π/4``: ``k = 0`` east (+x, ``(di, dj) = (0, +1)``),
then counter-clockwise (1 north-east, 2 north = +y = +row, 3 north-west, 4 west, 5 south-west,
6 south, 7 south-east), the centres of the 8 MoD direction bins. Its length is ``ℓ = r`` for
even ``k`` and ``r·√2`` for odd ``k`` (``r`` = resolution). The cost of moving from cell ``u``
to its neighbour ``v`` along move ``k`` is::

    cost(u, k) = ℓ_k · (m(u, α_k) + m(v, α_k)) / 2

the mean of the source's and the target's multiplier: the straight segment between the two
cell centres runs half its length in ``u`` and half in ``v``, so this is *exactly* the
integral of the piecewise-constant field along it, which is what :func:`path_cost` computes
for any polyline. A move exists when both cells are free (not lethal) and, for a diagonal
move, both orthogonal neighbours it passes are free too (no corner cutting).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from egomod.grid import DEFAULT_RESOLUTION, GridSpec
from egomod.mod import MapOfDynamics, bin_centers
from flowplan.errors import (
    InvalidArgumentError,
    ModMismatchError,
    OutOfMapError,
    WeightsError,
)

__all__ = [
    "DEFAULT_INFLATION_RADIUS",
    "MAX_FLOW_INFLATION",
    "MAX_WEIGHT",
    "MOVE_ANGLES",
    "MOVE_DI",
    "MOVE_DJ",
    "MOVE_NAMES",
    "CostWeights",
    "Costmap",
    "path_cost",
    "path_is_free",
    "segment_cost",
]

MOVE_DI = np.array([0, 1, 1, 1, 0, -1, -1, -1], dtype=np.int64)
"""Row step of move ``k`` (row = +y)."""
MOVE_DJ = np.array([1, 1, 0, -1, -1, -1, 0, 1], dtype=np.int64)
"""Column step of move ``k`` (column = +x)."""
MOVE_ANGLES = np.arange(8) * (np.pi / 4)
"""Heading ``α_k = k·π/4`` [rad] of move ``k``."""
MOVE_NAMES = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")
"""Compass name of move ``k`` (north = +y)."""

DEFAULT_INFLATION_RADIUS = 0.3
"""Default inflation radius [m] of :meth:`Costmap.from_map` and the CLI: a robot of 0.3 m
radius, one cell of clearance on the shipped 0.30 m maps (a 1.2 m door keeps 2 free cells).
:meth:`Costmap.from_occupancy` defaults to 0 (plain arrays, no robot assumed)."""

LANDMARK_COUNT = 8
"""ALT landmarks per costmap (:attr:`Costmap.landmarks`)."""
ACTIVE_LANDMARKS = 3
"""Landmarks used per query (those with the best bound at the start)."""
LANDMARK_MAX_CELLS = 250_000
"""Maps with more cells use the octile heuristic alone (the tables would take 2·K·8 bytes
per cell, and building them 2·K whole-map Dijkstra runs)."""

MAX_WEIGHT = 1e3
"""Upper bound of ``w_flow``, ``w_up`` and ``w_ent``. With ``f̂, κ ≤ 1`` the multiplier is at
most ``1 + w_flow + w_up + w_ent`` (≤ 3001 here), so every edge cost and any path's sum stay
finite and comparable; at 1e3 a metre against a full, confident flow already costs a
kilometre of detour, and larger weights only turn flow into a wall (the occupancy layer's
job) while pushing costs toward overflow (``w_up = 1e308`` gave 7.8e306)."""

MAX_FLOW_INFLATION = 5.0
"""Upper bound [m] of ``flow_inflation``: ten body widths (people occupy about 0.5 m); the
inflation costs ``2·radius / resolution + 1`` compiled whole-map passes (a sliding-window
maximum per row offset of the disk)."""

_UPSTREAM = ("dominant", "histogram", "mixture")
_CONFIDENCE = ("auto", "entropy", "resultant")
_SQRT2 = math.sqrt(2.0)
_COS = np.cos(np.arange(8) * (np.pi / 4))
_SIN = np.sin(np.arange(8) * (np.pi / 4))
"""``cos α_k``, ``sin α_k`` of the 8 moves (the values of ``np.cos(MOVE_ANGLES)``)."""


# ====================================================================== weights
@dataclass(frozen=True)
class CostWeights:
    """Weights and normalisation of the flow layer (see the module docstring's formula).

    Parameters
    ----------
    w_flow
        Penalty per unit of normalised flow ``f̂`` whatever the heading (crowded cells cost
        more). Default 0.25. ``w_flow``, ``w_up`` and ``w_ent`` each lie in
        ``[0, MAX_WEIGHT]`` = ``[0, 1000]``, so ``1 <= m <= 1 + w_flow + w_up + w_ent``.
    w_up
        Upstream penalty: against a fully confident flow (``f̂ = κ = 1``) a metre costs
        ``1 + w_flow + w_up``, with it ``1 + w_flow``. Default 4.0.
    w_ent
        Penalty per unit of ``f̂·(1 − κ)``: crowded cells whose direction is uncertain.
        Default 0.5.
    upstream
        ``"dominant"`` (default; works with every MoD, including predicted ones),
        ``"histogram"`` (the full-histogram upstream term; needs a MoD with histograms) or
        ``"mixture"`` (the upstream term's expectation under the MoD's motion mixture, an
        imported CLiFF-map's; needs :attr:`~egomod.mod.MapOfDynamics.mixture` on the
        costmap's grid).
    flow_percentile
        ``f̂ = min(1, flow / P)`` with ``P`` this percentile (in ``(0, 100]``) of the flow over
        the MoD's valid cells. Default 95.
    kappa_full, kappa_zero
        The confidence ramp on ``e / log B``: ``κ = 1`` at or below ``kappa_full``, ``0`` at or
        above ``kappa_zero``, linear between; ``0 <= kappa_full < kappa_zero <= 1``.
        Defaults ⅙ and ⅓ (the ECR threshold of the paper).
    flow_inflation
        Radius [m] of the flow layer's inflation: every cell takes the flow field of the cell
        within this distance (centre to centre, itself included) whose penalty
        ``max_α m − 1`` is the largest. People are detected at their centroid but occupy
        about half a metre, and a robot does not squeeze past a stream one cell away; without
        it a one-cell lane through a four-cell door can be side-stepped. Default 0.3 m (the
        4-neighbours at 0.3 m cells); 0 disables it; at most :data:`MAX_FLOW_INFLATION` (5 m).
    confidence
        Where ``κ`` comes from: ``"entropy"`` (the ramp above), ``"resultant"`` (a ramp on
        the cell's mean resultant along its dominant direction, ``R_d``, below) or ``"auto"``
        (default): the larger of the two where the MoD has histograms, the entropy ramp
        otherwise (a prediction). Smooth real maps (CLiFF-maps) have high entropy everywhere
        yet a clear mean direction, which only ``R_d`` sees.
    resultant_zero, resultant_full
        The ramp on ``R_d = max(0, d·Σ_b p_b (cos θ_b, sin θ_b))`` (:func:`resultant_length`):
        ``κ = 0`` at or below
        ``resultant_zero`` (default 0.25: a 62.5/37.5 split into opposite directions), 1 at
        or above ``resultant_full`` (default 0.75: one wrapped normal heading of σ ≈ 0.72 rad,
        41°, binned into 8 bins);
        ``0 <= resultant_zero < resultant_full <= 1``.

    Raises
    ------
    WeightsError
        For a non-finite weight, one outside its range (``[0, 1000]`` for the three
        weights, ``[0, 5]`` m for ``flow_inflation``), an unknown ``upstream`` or a bad ramp,
        naming the field and the value.
    """

    w_flow: float = 0.25
    w_up: float = 4.0
    w_ent: float = 0.5
    upstream: str = "dominant"
    flow_percentile: float = 95.0
    kappa_full: float = 1.0 / 6.0
    kappa_zero: float = 1.0 / 3.0
    flow_inflation: float = 0.3
    confidence: str = "auto"
    resultant_zero: float = 0.25
    resultant_full: float = 0.75

    def __post_init__(self) -> None:
        for name in ("w_flow", "w_up", "w_ent", "flow_percentile", "kappa_full", "kappa_zero",
                     "flow_inflation", "resultant_zero", "resultant_full"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise WeightsError(f"cost weight {name} must be a number, got {v!r}")
            if not math.isfinite(float(v)):
                raise WeightsError(f"cost weight {name} must be finite, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("w_flow", "w_up", "w_ent", "flow_inflation"):
            if getattr(self, name) < 0:
                raise WeightsError(
                    f"cost weight {name} must be >= 0 (m >= 1 keeps A* optimal), "
                    f"got {getattr(self, name)!r}"
                )
        for name, top, unit in (("w_flow", MAX_WEIGHT, ""), ("w_up", MAX_WEIGHT, ""),
                                ("w_ent", MAX_WEIGHT, ""),
                                ("flow_inflation", MAX_FLOW_INFLATION, " m")):
            if getattr(self, name) > top:
                raise WeightsError(
                    f"cost weight {name} must be <= {top:g}{unit}, got {getattr(self, name)!r}"
                )
        if self.upstream not in _UPSTREAM:
            raise WeightsError(
                f"cost weight upstream must be one of {list(_UPSTREAM)}, got {self.upstream!r}"
            )
        if self.confidence not in _CONFIDENCE:
            raise WeightsError(
                f"cost weight confidence must be one of {list(_CONFIDENCE)}, got "
                f"{self.confidence!r}"
            )
        if not 0.0 <= self.resultant_zero < self.resultant_full <= 1.0:
            raise WeightsError(
                "cost weights need 0 <= resultant_zero < resultant_full <= 1, got "
                f"resultant_zero={self.resultant_zero!r}, resultant_full={self.resultant_full!r}"
            )
        if not 0.0 < self.flow_percentile <= 100.0:
            raise WeightsError(
                f"cost weight flow_percentile must be in (0, 100], got {self.flow_percentile!r}"
            )
        if not 0.0 <= self.kappa_full < self.kappa_zero <= 1.0:
            raise WeightsError(
                "cost weights need 0 <= kappa_full < kappa_zero <= 1, got "
                f"kappa_full={self.kappa_full!r}, kappa_zero={self.kappa_zero!r}"
            )

    @classmethod
    def known_keys(cls) -> list[str]:
        """The field names, in declaration order."""
        return [f.name for f in fields(cls)]

    @classmethod
    def from_overrides(
        cls, overrides: Mapping[str, Any], *, base: CostWeights | None = None
    ) -> CostWeights:
        """``base`` (default: the defaults) with some fields replaced.

        Values may be strings (as from ``--weights w_up=2``): numeric fields are parsed with
        ``float``. An unknown key is a :class:`WeightsError` listing the known keys.
        """
        base = base if base is not None else cls()
        known = cls.known_keys()
        values = asdict(base)
        for key, v in dict(overrides).items():
            if key not in known:
                raise WeightsError(
                    f"unknown cost weight {key!r}; known keys: {', '.join(known)}"
                )
            if key not in ("upstream", "confidence") and isinstance(v, str):
                try:
                    v = float(v)
                except ValueError:
                    raise WeightsError(
                        f"cost weight {key} must be a number, got {v!r}"
                    ) from None
            values[key] = v
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a JSON-able dict."""
        return asdict(self)

    @property
    def flow_free(self) -> bool:
        """True when all three flow weights are zero (every move costs its length)."""
        return self.w_flow == 0.0 and self.w_up == 0.0 and self.w_ent == 0.0


# ====================================================================== the field
def flow_normalisation(mod: MapOfDynamics, percentile: float) -> tuple[np.ndarray, float]:
    """``(f̂, F)``: flow normalised to ``[0, 1]`` by its ``percentile`` over valid cells.

    ``F`` is that percentile (falling back to the maximum if the percentile is 0); ``f̂`` is 0
    on unobserved cells and everywhere when no cell is valid (then ``F = 0``).
    """
    valid = mod.valid
    if not np.any(valid):
        return np.zeros(mod.grid.shape), 0.0
    f = mod.flow[valid]
    scale = float(np.percentile(f, percentile))
    if scale <= 0.0:
        scale = float(f.max())
    fhat = np.where(valid, np.clip(mod.flow / scale, 0.0, 1.0), 0.0)
    return fhat, scale


PREDICTION_WEIGHTS = CostWeights(kappa_full=0.0, kappa_zero=1.0)
"""Cost weights for an EgoMoD *prediction* (``flowplan plan --clip``): confidence falls
linearly with the entropy from 1 at 0 to 0 at ``log B``. A 10 s forecast of a corridor with
25–45 % counter-walkers is rarely below ⅓·log B, and the default ramp (full confidence up to
⅙·log B, none from ⅓·log B) would ignore every predicted direction; the same holds for a
scene's summed ground truth, which mixes both directions of its counter-flows."""


def confidence(mod: MapOfDynamics, kappa_full: float, kappa_zero: float) -> np.ndarray:
    """``κ`` (rows, cols) in ``[0, 1]``: the linear confidence ramp on ``entropy / log B``."""
    rho = mod.entropy / math.log(mod.bins)
    kappa = np.clip((kappa_zero - rho) / (kappa_zero - kappa_full), 0.0, 1.0)
    return np.where(mod.valid, kappa, 0.0)


def resultant_length(mod: MapOfDynamics) -> np.ndarray | None:
    """``R_d`` (rows, cols) in ``[0, 1]``: the histogram's mean resultant along ``d``.

    ``R_d = max(0, v·d)`` with ``v = Σ_b p_b (cos θ_b, sin θ_b)`` the mean resultant vector of
    the normalised histogram (``|v|`` is its mean resultant length) and ``d`` the dominant
    direction: how much of the mean motion goes the way the upstream term assumes. For a
    unimodal cell ``v ∥ d`` and ``R_d = |v|``; a 50/50 split 90° apart gives 0.5, opposite
    flows ``|p_1 − p_2|``. 0 on unobserved cells; None for a MoD without histograms.
    """
    if mod.histograms is None:
        return None
    with np.errstate(invalid="ignore", divide="ignore"):
        p = mod.histograms / np.where(mod.valid, mod.flow, 1.0)[..., None]
    theta = bin_centers(mod.bins)
    r = (p @ np.cos(theta)) * mod.direction[..., 0] + (p @ np.sin(theta)) * mod.direction[..., 1]
    return np.where(mod.valid, np.clip(r, 0.0, 1.0), 0.0)


def direction_confidence(mod: MapOfDynamics, w: CostWeights) -> np.ndarray:
    """``κ`` (rows, cols) in ``[0, 1]`` as ``w.confidence`` chooses (see :class:`CostWeights`)."""
    kappa = confidence(mod, w.kappa_full, w.kappa_zero)
    if w.confidence == "entropy":
        return kappa
    r = resultant_length(mod)
    if r is None:
        if w.confidence == "resultant":
            raise ModMismatchError(
                "cost weight confidence='resultant' needs a MoD with histograms; this MoD has "
                "only its derived maps (use confidence='entropy' or 'auto')")
        return kappa
    k_r = np.clip((r - w.resultant_zero) / (w.resultant_full - w.resultant_zero), 0.0, 1.0)
    k_r = np.where(mod.valid, k_r, 0.0)
    return k_r if w.confidence == "resultant" else np.maximum(kappa, k_r)


def _field(mod: MapOfDynamics | None, shape, w: CostWeights):
    """``(field (rows, cols, 3), f̂, κ, F)`` with ``m(α) = a0 + a_c cos α + a_s sin α``."""
    if mod is None:
        z = np.zeros(shape)
        fld = np.zeros((*shape, 3))
        fld[..., 0] = 1.0
        return fld, z, z.copy(), 0.0
    fhat, scale = flow_normalisation(mod, w.flow_percentile)
    kappa = direction_confidence(mod, w)
    a0 = 1.0 + w.w_flow * fhat + w.w_ent * fhat * (1.0 - kappa)
    if w.upstream == "dominant":
        amp = 0.5 * w.w_up * fhat * kappa
        vx, vy = mod.direction[..., 0], mod.direction[..., 1]
    elif w.upstream == "mixture":
        if mod.mixture is None:
            raise ModMismatchError(
                "cost weight upstream='mixture' needs a MoD that carries its motion mixture "
                "(an imported CLiFF-map, `egomod mod import --cliff`) on the costmap's grid; "
                "a resampled MoD drops it (plan at the MoD's resolution, --plan-resolution)"
            )
        # E[(1 - cos(α - θ))/2] under the mixture's heading = (1 - v·(cos α, sin α))/2 with v
        # the heading's mean resultant vector (Σ P e^{-σ²/2}(cos μ, sin μ) / Σ P), |v| <= 1.
        v = mod.mixture.heading_resultant()
        vx = np.where(mod.valid, v[..., 0], 0.0)
        vy = np.where(mod.valid, v[..., 1], 0.0)
        amp = 0.5 * w.w_up * fhat
    else:
        if mod.histograms is None:
            raise ModMismatchError(
                "cost weight upstream='histogram' needs a MoD with histograms; this MoD has "
                "only its derived maps (use upstream='dominant')"
            )
        h = mod.histograms
        with np.errstate(invalid="ignore", divide="ignore"):
            p = np.where(mod.valid[..., None], h / np.where(mod.valid, mod.flow, 1.0)[..., None],
                         0.0)
        theta = bin_centers(mod.bins)
        vx = p @ np.cos(theta)  # the histogram's mean resultant vector, |v| <= 1
        vy = p @ np.sin(theta)
        amp = 0.5 * w.w_up * fhat
    fld = np.empty((*shape, 3))
    fld[..., 0] = a0 + amp
    fld[..., 1] = -amp * vx
    fld[..., 2] = -amp * vy
    if w.flow_inflation > 0:
        fld = _inflate_field(fld, w.flow_inflation / mod.grid.resolution)
    return fld, fhat, kappa, scale


def _move_multiplier(fld: np.ndarray, k: int) -> np.ndarray:
    """``m(c, α_k) = max(1, a0 + a_c cos α_k + a_s sin α_k)`` (rows, cols) float64 of move ``k``.

    One move at a time, so no ``(rows, cols, 8)`` temporary is made; the arithmetic is the
    same, in the same order, as for the whole array (bit-identical values).
    """
    m = fld[..., 1] * _COS[k]
    np.add(fld[..., 0], m, out=m)
    m += fld[..., 2] * _SIN[k]
    # a0 - |(a_c, a_s)| >= 1 holds exactly; the clip only removes rounding below 1.
    np.maximum(m, 1.0, out=m)
    return m


def _check_multipliers(fld: np.ndarray, w: CostWeights) -> None:
    """Refuse a flow layer outside ``[1, 1 + w_flow + w_up + w_ent]`` (or not finite).

    A validated MoD (unit directions, ``f̂, κ`` in ``[0, 1]``) and validated weights cannot
    leave that range; this is the last guard before a planner sums the costs, so that a MoD
    that bypassed validation gives an error and never an ``inf`` or 1e306 route. Checked move
    by move on the field (no ``(rows, cols, 8)`` array).
    """
    top = (1.0 + w.w_flow + w.w_up + w.w_ent) * (1.0 + 1e-9)
    for k in range(8):
        mult = _move_multiplier(fld, k)
        bad = ~np.isfinite(mult) | (mult > top)
        if np.any(bad):
            i, j = np.unravel_index(int(np.argmax(bad)), bad.shape)
            raise InvalidArgumentError(
                f"flow multiplier of cell ({i}, {j}) move {MOVE_NAMES[k]} is "
                f"{mult[i, j]:.4g}, outside [1, 1 + w_flow + w_up + w_ent = {top:.6g}]: the "
                "MoD's flow or direction is out of range"
            )


def _inflate_field(fld: np.ndarray, radius_cells: float) -> np.ndarray:
    """Each cell takes the coefficients of the strongest cell within ``radius_cells``.

    Strength is ``max_α m − 1 = a0 − 1 + |(a_c, a_s)|``; a neighbour replaces a cell only if
    strictly stronger (ties keep the cell's own field; among equally strong neighbours the
    first in ``(di, dj)`` order wins). Copying whole coefficient triples keeps ``m ≥ 1`` and
    the cosine form. Compiled (:func:`flowplan._kernels.inflate_disk`): a sliding-window
    maximum per row offset, ``O(cells · (2·radius + 1))`` whatever the radius in cells.
    """
    n = int(math.floor(radius_cells + 1e-9))
    if n < 1:
        return fld
    strength = fld[..., 0] - 1.0 + np.hypot(fld[..., 1], fld[..., 2])
    radius2 = radius_cells * radius_cells + 1e-9
    from flowplan._kernels import inflate_disk

    src = inflate_disk(strength, radius2, n)
    del strength
    return fld.reshape(-1, 3)[src.reshape(-1)].reshape(fld.shape)


def _fit_mod(mod: MapOfDynamics, grid: GridSpec) -> MapOfDynamics:
    """The MoD on ``grid``: as is, or area-resampled when it covers the same area.

    Resampling is exact only between aligned grids (cell sizes in an integer ratio, origins a
    whole number of cells apart); a MoD whose cells are shifted against the map's (a half
    cell passes the coverage check) is refused with the offset, rather than smeared.
    """
    if not isinstance(mod, MapOfDynamics):
        raise ModMismatchError(f"mod must be a MapOfDynamics, got {type(mod).__name__}")
    if mod.grid == grid:
        return mod
    tol = max(mod.grid.resolution, grid.resolution) + 1e-9
    if any(abs(a - b) > tol for a, b in zip(mod.grid.bounds, grid.bounds, strict=True)):
        raise ModMismatchError(
            f"the MoD's grid (shape {mod.grid.shape} at {mod.grid.resolution:g} m, origin "
            f"{mod.grid.origin}, bounds {_fmt_bounds(mod.grid)}) does not cover the map's "
            f"(shape {grid.shape} at {grid.resolution:g} m, origin {grid.origin}, bounds "
            f"{_fmt_bounds(grid)})"
        )
    from egomod.formats.registration import alignment_offset

    off = alignment_offset(mod.grid, grid)
    if off is not None:
        what = (f"is offset by ({off[0]:+.4g}, {off[1]:+.4g}) m from" if math.isfinite(off[0])
                else f"has {mod.grid.resolution:g} m cells that do not divide evenly into")
        raise ModMismatchError(
            f"the MoD's grid (origin {mod.grid.origin}, {mod.grid.resolution:g} m cells) {what} "
            f"the map's (origin {grid.origin}, {grid.resolution:g} m cells); resample it onto "
            "the map's grid first (egomod mod import --resample, MapOfDynamics.resample)"
        )
    return mod.resample(grid)


def _coarsening_factor(map_resolution: float, resolution) -> int:
    """The integer ``resolution / map_resolution`` (>= 1), or an error naming both."""
    try:
        r = float(resolution)
    except (TypeError, ValueError):
        raise InvalidArgumentError(
            f"planning resolution must be a number of metres, got {resolution!r}") from None
    if not (math.isfinite(r) and r > 0):
        raise InvalidArgumentError(f"planning resolution must be finite and > 0 m, got {r:g}")
    f = r / map_resolution
    if round(f) < 1 or abs(f - round(f)) > 1e-6 * f:
        raise InvalidArgumentError(
            f"planning resolution {r:g} m must be a whole multiple (1, 2, 3, ...) of the map's "
            f"{map_resolution:g} m cells (ratio {f:.4g})")
    return int(round(f))


def _coarsen_lethal(lethal: np.ndarray, grid: GridSpec, factor: int):
    """``(blocked, coarse grid)``: a coarse cell is blocked if any of its fine cells is lethal.

    The coarse grid shares the origin and covers the fine one (``⌈rows / factor⌉`` rows);
    the part of a border cell past the map counts as lethal.
    """
    rows, cols = grid.shape
    rc, cc = -(-rows // factor), -(-cols // factor)
    pad = np.ones((rc * factor, cc * factor), bool)
    pad[:rows, :cols] = lethal
    blocked = pad.reshape(rc, factor, cc, factor).any(axis=(1, 3))
    coarse = GridSpec(origin=grid.origin, resolution=grid.resolution * factor, shape=(rc, cc))
    return blocked, coarse


def _fmt_bounds(g: GridSpec) -> str:
    x0, y0, x1, y1 = g.bounds
    return f"x [{x0:g}, {x1:g}] y [{y0:g}, {y1:g}] m"


# ====================================================================== the costmap
@dataclass(frozen=True)
class _Fast:
    """Flat views of the field for the pure-Python segment walker (Python floats/ints)."""

    a0: memoryview
    ac: memoryview
    as_: memoryview
    lethal: bytes
    rows: int
    cols: int
    x0: float
    y0: float
    r: float


@dataclass(frozen=True, eq=False)
class Costmap:
    """An asymmetric 8-connected costmap: lethal cells plus a flow multiplier field.

    Build one with :meth:`from_occupancy` (arrays) or :meth:`from_map` (a site or a nav2
    YAML). Every array is ``(rows, cols[, …])`` in the :class:`~egomod.grid.GridSpec`
    convention (row 0 = lowest y) and read-only.

    Attributes
    ----------
    grid : GridSpec
    occupied : ndarray of bool, (rows, cols)
        The occupied cells as given.
    unknown : ndarray of bool, (rows, cols)
        The map's unknown cells (whether or not they are lethal).
    unknown_is_lethal : bool
        Whether unknown cells belong to the obstacles.
    obstacles : ndarray of bool, (rows, cols)
        The occupancy layer: occupied cells, and unknown ones when ``unknown_is_lethal``.
    inflated : ndarray of bool, (rows, cols)
        Cells made lethal by the inflation layer only (within ``inflation_radius`` of an
        obstacle cell, centre to centre).
    lethal : ndarray of bool, (rows, cols)
        ``obstacles | inflated``: cells a path may not enter.
    inflation_radius : float
        [m].
    weights : CostWeights
    mod : MapOfDynamics or None
        The MoD on this grid (resampled if it came on another), or None (no flow layer).
    flow_norm : ndarray of float64, (rows, cols)
        ``f̂`` in ``[0, 1]``.
    kappa : ndarray of float64, (rows, cols)
        The confidence ``κ`` in ``[0, 1]``.
    flow_scale : float
        The flow count ``F`` that maps to ``f̂ = 1`` (0 without a MoD).
    field : ndarray of float64, (rows, cols, 3)
        ``(a0, a_c, a_s)``: ``m(c, α) = max(1, a0 + a_c cos α + a_s sin α)``.
    multipliers : ndarray of float64, (rows, cols, 8)
        ``m(c, α_k)`` for the 8 moves, all ``>= 1``: derived from ``field`` on first use
        (a cached property; building the costmap and planning on it never need it).
    places : dict[str, egomod.maps.Place]
        Named places (from the site's ``places.yaml``), possibly empty.
    source : str or None
        Where the map came from (a path), for messages.
    fine : Costmap or None
        Built at a planning resolution (:meth:`from_map` with ``resolution``): the costmap of
        the map's own cells (occupancy and inflation, no flow layer), which
        :func:`flowplan.plan` checks every route against; None otherwise.
    """

    grid: GridSpec
    occupied: np.ndarray
    unknown: np.ndarray
    unknown_is_lethal: bool
    obstacles: np.ndarray
    inflated: np.ndarray
    lethal: np.ndarray
    inflation_radius: float
    weights: CostWeights
    mod: MapOfDynamics | None
    flow_norm: np.ndarray
    kappa: np.ndarray
    flow_scale: float
    field: np.ndarray
    places: dict
    source: str | None
    fine: Costmap | None = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def build(
        cls,
        occupied,
        grid: GridSpec,
        *,
        unknown=None,
        unknown_is_lethal: bool = True,
        inflation_radius: float = 0.0,
        mod: MapOfDynamics | None = None,
        weights: CostWeights | None = None,
        places: Mapping | None = None,
        source: str | None = None,
    ) -> Costmap:
        """The costmap of boolean ``occupied`` (and ``unknown``) masks on ``grid``.

        See :meth:`from_occupancy` for the parameters.
        """
        if not isinstance(grid, GridSpec):
            raise InvalidArgumentError(f"grid must be a GridSpec, got {type(grid).__name__}")
        occ = _bool_mask(occupied, grid.shape, "occupied")
        unk = (np.zeros(grid.shape, bool) if unknown is None
               else _bool_mask(unknown, grid.shape, "unknown"))
        try:
            radius = float(inflation_radius)
        except (TypeError, ValueError):
            raise InvalidArgumentError(
                f"inflation_radius must be a number of metres, got {inflation_radius!r}"
            ) from None
        if not (math.isfinite(radius) and radius >= 0):
            raise InvalidArgumentError(
                f"inflation_radius must be finite and >= 0 m, got {inflation_radius!r}"
            )
        weights = weights if weights is not None else CostWeights()
        if not isinstance(weights, CostWeights):
            raise InvalidArgumentError(
                f"weights must be a CostWeights, got {type(weights).__name__}"
            )
        obstacles = occ | unk if unknown_is_lethal else occ.copy()
        inflated = np.zeros(grid.shape, bool)
        if radius > 0 and np.any(obstacles) and not np.all(obstacles):
            # Distance from each free cell centre to the nearest obstacle cell centre [m].
            dist = ndimage.distance_transform_edt(~obstacles)
            dist *= grid.resolution  # in place: no second (rows, cols) float64
            inflated = (dist <= radius + 1e-9) & ~obstacles
        lethal = obstacles | inflated
        if mod is not None:
            mod = _fit_mod(mod, grid)
        fld, fhat, kappa, scale = _field(mod, grid.shape, weights)
        _check_multipliers(fld, weights)
        if np.any(occ & unk):
            raise InvalidArgumentError(
                f"{int((occ & unk).sum())} cell(s) are marked both occupied and unknown"
            )
        arrays = {
            "occupied": occ, "obstacles": obstacles, "inflated": inflated, "lethal": lethal,
            "unknown": unk,
            "flow_norm": fhat, "kappa": kappa, "field": fld,
        }
        for a in arrays.values():
            a.setflags(write=False)
        return cls(
            grid=grid,
            unknown_is_lethal=bool(unknown_is_lethal),
            inflation_radius=radius,
            weights=weights,
            mod=mod,
            flow_scale=float(scale),
            places=dict(places or {}),
            source=source,
            **arrays,
        )

    @classmethod
    def from_occupancy(
        cls,
        occupied,
        *,
        resolution: float = DEFAULT_RESOLUTION,
        origin: tuple[float, float] = (0.0, 0.0),
        inflation_radius: float = 0.0,
        mod: MapOfDynamics | None = None,
        weights: CostWeights | None = None,
        unknown=None,
        unknown_is_lethal: bool = True,
        places: Mapping | None = None,
    ) -> Costmap:
        """The costmap of a boolean occupancy array.

        Parameters
        ----------
        occupied
            ``(rows, cols)`` bool, True = obstacle, in GridSpec order (row 0 = lowest y).
        resolution
            Cell side [m].
        origin
            ``(x0, y0)`` [m], the lower-left corner of cell ``(0, 0)``.
        inflation_radius
            Robot radius [m]: cells whose centre is within it of an obstacle cell's centre
            become lethal. Default 0 (no inflation; :meth:`from_map` defaults to
            :data:`DEFAULT_INFLATION_RADIUS`).
        mod
            A :class:`~egomod.mod.MapOfDynamics`; on another grid it is area-resampled
            (:meth:`~egomod.mod.MapOfDynamics.resample`) if it covers the same area.
            ``None``: no flow layer, every move costs its length.
        weights
            The flow layer's :class:`CostWeights` (default: the documented defaults).
        unknown
            Optional ``(rows, cols)`` bool of unknown cells.
        unknown_is_lethal
            Treat unknown cells as obstacles (default True, nav2's ``track_unknown_space``).
        places
            Optional ``{name: Place}`` for planning between named places.

        Raises
        ------
        InvalidArgumentError
            For a mask of the wrong shape or dtype, or a bad radius.
        ModMismatchError
            For a MoD that covers another area, or ``upstream="histogram"`` without
            histograms.
        """
        occ = np.asarray(occupied)
        if occ.ndim != 2:
            raise InvalidArgumentError(
                f"occupied must be a 2-D (rows, cols) bool array, got shape {occ.shape}"
            )
        grid = GridSpec(origin=origin, resolution=resolution, shape=occ.shape)
        return cls.build(
            occ, grid, unknown=unknown, unknown_is_lethal=unknown_is_lethal,
            inflation_radius=inflation_radius, mod=mod, weights=weights, places=places,
            source=None,
        )

    @classmethod
    def from_map(
        cls,
        site_or_yaml: str | os.PathLike,
        *,
        mod: MapOfDynamics | str | os.PathLike | None = None,
        weights: CostWeights | None = None,
        inflation_radius: float = DEFAULT_INFLATION_RADIUS,
        unknown_is_lethal: bool = True,
        resolution: float | None = None,
    ) -> Costmap:
        """The costmap of a site folder, a nav2 map YAML, or a shipped site's name.

        Parameters
        ----------
        site_or_yaml
            A ``.yaml`` file (nav2 ``map_server`` format), a site folder holding ``map.yaml``
            (its ``places.yaml``, if present, gives the named places), or a shipped site's
            name. A bare name (``"office"``) is always the shipped site; a folder in the
            working directory is given as a path (``"./office"``), see
            :func:`resolve_map_path`.
        mod
            A :class:`~egomod.mod.MapOfDynamics`, a path to a MoD ``.npz``, or ``None`` (no
            flow layer; a site's shipped ``mod.npz`` is *not* loaded implicitly, see
            :func:`default_mod_path`).
        weights, unknown_is_lethal
            As in :meth:`from_occupancy`.
        inflation_radius
            Robot radius [m], default :data:`DEFAULT_INFLATION_RADIUS` (0.3 m).
        resolution
            Plan on cells of this side [m], an integer multiple of the map's, instead of the
            map's own (default). The coarsening is conservative: a coarse cell is lethal when
            any of its map cells is lethal at the map's resolution (obstacle, unknown when
            lethal, or within ``inflation_radius``), so the coarse costmap's ``occupied``
            layer holds all of them and its own inflation is 0; cells past the map's edge are
            lethal. :attr:`fine` keeps the map-resolution costmap, and :func:`flowplan.plan`
            checks each route against it. The MoD is fitted to the coarse grid.

        Raises
        ------
        egomod.errors.MapFormatError
            For a missing site, a YAML/image that does not parse, or a bad ``places.yaml``.
        egomod.errors.ModFormatError
            For a MoD file that cannot be read.
        ModMismatchError
            For a MoD on another area (naming the MoD file when ``mod`` is a path).
        """
        from egomod.maps import OccupancyMap, load_places

        yaml_path, site_dir = resolve_map_path(site_or_yaml)
        occ_map = OccupancyMap.load(yaml_path)
        places = {}
        if site_dir is not None and (site_dir / "places.yaml").is_file():
            places = load_places(site_dir / "places.yaml")
        mod_path = None
        if mod is not None and not isinstance(mod, MapOfDynamics):
            mod_path, mod = mod, MapOfDynamics.load(mod)
        try:
            if resolution is not None:
                fine = cls.build(
                    occ_map.occupied, occ_map.grid, unknown=occ_map.unknown,
                    unknown_is_lethal=unknown_is_lethal, inflation_radius=inflation_radius,
                    places=places, source=str(yaml_path),
                )
                factor = _coarsening_factor(occ_map.grid.resolution, resolution)
                if factor > 1:
                    blocked, grid = _coarsen_lethal(fine.lethal, occ_map.grid, factor)
                    coarse = cls.build(blocked, grid, unknown_is_lethal=unknown_is_lethal,
                                       mod=mod, weights=weights, places=places,
                                       source=str(yaml_path))
                    return dataclasses.replace(coarse, fine=fine)
            return cls.build(
                occ_map.occupied, occ_map.grid, unknown=occ_map.unknown,
                unknown_is_lethal=unknown_is_lethal, inflation_radius=inflation_radius,
                mod=mod, weights=weights, places=places, source=str(yaml_path),
            )
        except ModMismatchError as exc:
            if mod_path is None:
                raise
            raise ModMismatchError(f"{mod_path}: {exc}") from None

    # ------------------------------------------------------------------ derived layers
    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self.grid.shape

    @property
    def has_flow(self) -> bool:
        """Whether a MoD with at least one valid cell feeds the flow layer."""
        return self.mod is not None and bool(np.any(self.mod.valid))

    def with_weights(self, weights: CostWeights) -> Costmap:
        """The same map and MoD with other flow weights.

        Only the flow layer is recomputed: the occupancy and inflation layers, the fitted
        MoD and the connected components (none depends on the weights) are shared with this
        costmap; edge costs, landmarks and the A* workspace follow on first use.
        """
        import dataclasses

        if not isinstance(weights, CostWeights):
            raise InvalidArgumentError(
                f"weights must be a CostWeights, got {type(weights).__name__}"
            )
        fld, fhat, kappa, scale = _field(self.mod, self.shape, weights)
        _check_multipliers(fld, weights)
        for a in (fld, fhat, kappa):
            a.setflags(write=False)
        new = dataclasses.replace(self, weights=weights, flow_norm=fhat, kappa=kappa, field=fld,
                                  flow_scale=float(scale), places=dict(self.places))
        if "components" in self.__dict__:  # a cached_property already computed
            new.__dict__["components"] = self.components
        return new

    @cached_property
    def multipliers(self) -> np.ndarray:
        """``(rows, cols, 8)`` float64 ``m(c, α_k) >= 1`` of the 8 moves (see the class doc)."""
        out = np.empty((*self.shape, 8))
        for k in range(8):
            out[..., k] = _move_multiplier(self.field, k)
        out.setflags(write=False)
        return out

    @cached_property
    def edge_costs(self) -> np.ndarray:
        """``(rows, cols, 8)`` float64: ``cost(u, k)`` [m], ``inf`` where move ``k`` is absent.

        See the module docstring for the formula, the move order and the corner rule.
        Computed move by move from :attr:`field` (``(rows, cols)`` temporaries only).
        """
        rows, cols = self.shape
        free = np.zeros((rows + 2, cols + 2), bool)  # a lethal border: no move leaves the grid
        free[1:-1, 1:-1] = ~self.lethal
        here = free[1:-1, 1:-1]
        flow = self.mod is not None
        out = np.empty((rows, cols, 8))
        mp = np.ones((rows + 2, cols + 2)) if flow else None
        r = self.grid.resolution
        for k in range(8):
            a, b = int(MOVE_DI[k]), int(MOVE_DJ[k])
            ok = here & free[1 + a:rows + 1 + a, 1 + b:cols + 1 + b]
            if a and b:
                ok &= free[1 + a:rows + 1 + a, 1:cols + 1] & free[1:rows + 1, 1 + b:cols + 1 + b]
            length = r * (_SQRT2 if a and b else 1.0)
            if flow:
                m = _move_multiplier(self.field, k)
                mp[1:-1, 1:-1] = m
                m += mp[1 + a:rows + 1 + a, 1 + b:cols + 1 + b]
                m *= 0.5
                cost = np.multiply(m, length, out=m)  # length · ((m_u + m_v) / 2)
            else:
                cost = np.full((rows, cols), length * 0.5 * (1.0 + 1.0))
            out[..., k] = np.where(ok, cost, np.inf)
        out.setflags(write=False)
        return out

    def edge_cost(self, cell: tuple[int, int], move: int) -> float:
        """Cost [m] of move ``move`` (0…7, see :data:`MOVE_NAMES`) out of ``cell = (i, j)``.

        ``inf`` when the move is not allowed (a lethal cell, the map's edge, a cut corner).
        """
        i, j = _cell_tuple(cell)
        if not (0 <= i < self.grid.rows and 0 <= j < self.grid.cols):
            raise OutOfMapError(f"cell {(i, j)} is outside the grid of shape {self.shape}")
        if isinstance(move, bool) or not isinstance(move, (int, np.integer)) or not 0 <= move < 8:
            raise InvalidArgumentError(f"move must be an integer 0..7, got {move!r}")
        return float(self.edge_costs[i, j, int(move)])

    @cached_property
    def graph(self) -> CsrGraph:
        """The edges as a compressed sparse row graph over flat cell indices ``i·cols + j``."""
        rows, cols = self.shape
        n = rows * cols
        ec = self.edge_costs.reshape(n, 8)
        src, k = np.nonzero(np.isfinite(ec))  # row-major: sorted by source, then move
        offsets = MOVE_DI * cols + MOVE_DJ
        dst = (src + offsets[k]).astype(np.int32)
        counts = np.bincount(src, minlength=n)
        indptr = np.zeros(n + 1, dtype=np.int32)
        np.cumsum(counts, out=indptr[1:])
        return CsrGraph(
            n=n, indptr=indptr, indices=dst, src=src.astype(np.int32),
            move=k.astype(np.int8), weights=ec[src, k],
        )

    @cached_property
    def _slots(self) -> tuple[np.ndarray, np.ndarray]:
        """``(indptr, indices)`` of a CSR with 8 slots per cell, one per move, in move order.

        Slot ``8·u + k`` points at the neighbour along move ``k``, or back at ``u`` itself
        where the move does not exist (its weight is then ``inf``, which no finite search
        limit admits). A fixed layout lets A* write its reduced costs straight from the
        ``(rows, cols, 8)`` arrays, without gathering edges.
        """
        rows, cols = self.shape
        n = rows * cols
        u = np.arange(n, dtype=np.int64)[:, None]
        v = u + (MOVE_DI * cols + MOVE_DJ)[None, :]
        ok = np.isfinite(self.edge_costs.reshape(n, 8))
        indices = np.where(ok, v, u).astype(np.int32).ravel()
        indptr = np.arange(0, 8 * n + 1, 8, dtype=np.int32)
        return indptr, indices

    @cached_property
    def min_multiplier(self) -> float:
        """The smallest multiplier over every cell and heading, ``min(a0 − |(a_c, a_s)|)``,
        at least 1: every move costs at least its length times this (A*'s heuristic scale)."""
        fld = self.field
        m = float(np.min(fld[..., 0] - np.hypot(fld[..., 1], fld[..., 2])))
        return max(1.0, m)

    @cached_property
    def components(self) -> np.ndarray:
        """``(rows, cols)`` int32 connected-component label of each free cell (0 = lethal).

        With the no-corner-cutting rule every diagonal move has an orthogonal detour, so
        8-connected reachability equals 4-connectivity of the free cells.
        """
        labels, _ = ndimage.label(~self.lethal)
        labels = labels.astype(np.int32)
        labels.setflags(write=False)
        return labels

    def octile(self, goal: tuple[int, int]) -> np.ndarray:
        """``(rows, cols)`` octile distance [m] from every cell to ``goal = (i, j)``.

        ``r·(max(|Δi|, |Δj|) + (√2 − 1)·min(|Δi|, |Δj|))``: the cost of the cheapest move
        sequence in an empty map, a lower bound everywhere because every multiplier is ``≥ 1``
        (admissible), and consistent: ``h(u) <= cost(u, k) + h(v)`` for every move.
        """
        gi, gj = _cell_tuple(goal)
        di = np.abs(np.arange(self.grid.rows) - gi)[:, None]
        dj = np.abs(np.arange(self.grid.cols) - gj)[None, :]
        return self.grid.resolution * (np.maximum(di, dj) + (_SQRT2 - 1.0) * np.minimum(di, dj))

    def heuristic(
        self, goal: tuple[int, int], *, start: tuple[int, int] | None = None,
        landmarks: bool = True,
    ) -> np.ndarray:
        """``(rows, cols)`` A*'s lower bound [m] on the cost from every cell to ``goal``.

        The larger of :meth:`octile` and, when :attr:`landmarks` exist (``landmarks=True``),
        the ALT bounds of every landmark ``L`` with ``goal`` in its component (triangle
        inequality, Goldberg & Harrelson 2005)::

            d(v, t) >= d(L, t) − d(L, v)        d(v, t) >= d(v, L) − d(t, L)

        Each bound is admissible and consistent, so their maximum is too. Off the goal's
        component the octile distance is used. With ``start`` given, only the
        :data:`ACTIVE_LANDMARKS` landmarks with the best bound at ``start`` take part (the
        usual ALT economy: the others rarely help along this query's search).
        """
        h = self.octile(goal)
        lm = self.landmarks if landmarks else None
        if lm is None:
            return h
        gi, gj = _cell_tuple(goal)
        t = gi * self.grid.cols + gj
        flat = h.reshape(-1)
        tmp = np.empty_like(flat)
        fwd, back = lm.from_landmark, lm.to_landmark
        active = np.flatnonzero(np.isfinite(fwd[:, t]))
        if start is not None and active.size > ACTIVE_LANDMARKS:
            si, sj = _cell_tuple(start)
            u = si * self.grid.cols + sj
            bound = np.maximum(fwd[active, t] - fwd[active, u], back[active, u] - back[active, t])
            active = active[np.argsort(-bound, kind="stable")[:ACTIVE_LANDMARKS]]
        for k in active:
            # Off the landmark's component from_landmark is +inf and to_landmark -inf, so
            # both bounds are -inf there and the octile distance stands.
            np.subtract(fwd[k, t], fwd[k], out=tmp)
            np.maximum(flat, tmp, out=flat)
            np.subtract(back[k], back[k, t], out=tmp)
            np.maximum(flat, tmp, out=flat)
        return h

    @cached_property
    def landmarks(self) -> Landmarks | None:
        """ALT landmark distance tables, or None for maps above :data:`LANDMARK_MAX_CELLS`.

        :data:`LANDMARK_COUNT` landmarks in the largest free component, chosen by
        farthest-point selection on the graph distance (each the cell farthest from those
        already chosen); for each, the exact costs from it and to it (compiled Dijkstra on the
        graph and its transpose). Built once per costmap on first use.
        """
        if self.grid.size > LANDMARK_MAX_CELLS:
            return None
        return self._compute_landmarks()

    def build_landmarks(self) -> Landmarks | None:
        """Build the ALT landmark tables now, whatever the map's size, and keep them.

        :attr:`landmarks` builds them by itself only up to :data:`LANDMARK_MAX_CELLS` cells.
        On a larger map that answers many queries the one-time cost pays: on the nav2
        warehouse (1.68 M cells) 6–10 s and 2 × 108 MB, after which the corner-to-corner
        query settles 67 k cells in 15–21 ms instead of 479 k in 170 ms (docs/flowplan.md).
        Returns the tables (None only for a map without free cells).
        """
        if self.__dict__.get("landmarks") is None:
            self.__dict__["landmarks"] = self._compute_landmarks()  # the cached_property's slot
        return self.__dict__["landmarks"]

    def _compute_landmarks(self) -> Landmarks | None:
        n = self.grid.size
        comp = self.components.ravel()
        if LANDMARK_COUNT < 1 or not np.any(comp):
            return None
        from scipy.sparse import csgraph

        g = self.graph.to_scipy()
        gt = g.T.tocsr()
        big = int(np.argmax(np.bincount(comp)[1:])) + 1
        cells = np.flatnonzero(comp == big)
        d0 = csgraph.dijkstra(g, directed=True, indices=int(cells[0]))
        pick = int(cells[np.argmax(d0[cells])])
        nearest = np.full(n, np.inf)
        chosen, fwd, back = [], [], []
        for _ in range(LANDMARK_COUNT):
            f = csgraph.dijkstra(g, directed=True, indices=pick)
            b = csgraph.dijkstra(gt, directed=True, indices=pick)
            b[~np.isfinite(b)] = -np.inf  # see Landmarks.to_landmark
            chosen.append(pick)
            fwd.append(f)
            back.append(b)
            np.minimum(nearest, f, out=nearest)
            far = cells[np.argmax(nearest[cells])]
            if not nearest[far] > 0:  # every cell is a landmark already (tiny maps)
                break
            pick = int(far)
        return Landmarks(cells=np.array(chosen, dtype=np.int64), from_landmark=np.array(fwd),
                         to_landmark=np.array(back))

    def to_networkx(self):
        """A :class:`networkx.DiGraph` of the free cells and moves.

        Nodes are cell tuples ``(i, j)`` with attributes ``x``, ``y`` (centre [m]); every
        allowed move ``u → v`` is an edge with ``weight`` = its cost [m] and ``move`` = ``k``.
        For users and cross-checks (``networkx.astar_path_length`` equals the A* cost).
        """
        import networkx as nx

        g = nx.DiGraph()
        cols = self.grid.cols
        fi, fj = np.nonzero(~self.lethal)
        xs, ys = self.grid.cell_to_world(fi, fj)
        g.add_nodes_from(
            ((int(i), int(j)), {"x": float(x), "y": float(y)})
            for i, j, x, y in zip(fi, fj, xs, ys, strict=True)
        )
        gr = self.graph
        si, sj = np.divmod(gr.src, cols)
        di, dj = np.divmod(gr.indices, cols)
        g.add_edges_from(
            ((int(a), int(b)), (int(c), int(d)), {"weight": float(w), "move": int(k)})
            for a, b, c, d, w, k in zip(si, sj, di, dj, gr.weights, gr.move, strict=True)
        )
        return g

    # ------------------------------------------------------------------ points
    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """The cell ``(i, j)`` holding the world point ``(x, y)`` [m].

        Raises :class:`OutOfMapError` (naming the point and the map's bounds) off the grid.
        """
        x, y = float(x), float(y)
        if not (math.isfinite(x) and math.isfinite(y)):
            raise OutOfMapError(f"point ({x}, {y}) is not finite")
        if not bool(self.grid.contains(x, y)):
            raise OutOfMapError(
                f"point ({x:g}, {y:g}) m is off the map ({_fmt_bounds(self.grid)})"
            )
        i, j = self.grid.world_to_cell(x, y)
        return int(i), int(j)

    def center_of(self, cell: tuple[int, int]) -> tuple[float, float]:
        """World coordinates [m] of the centre of ``cell``."""
        i, j = _cell_tuple(cell)
        x, y = self.grid.cell_to_world(i, j)
        return float(x), float(y)

    def multiplier_at(self, x: float, y: float, alpha: float) -> float:
        """``m`` at world point ``(x, y)`` [m] for heading ``alpha`` [rad] (any heading)."""
        i, j = self.cell_of(x, y)
        a0, ac, as_ = self.field[i, j]
        return max(1.0, float(a0 + ac * math.cos(alpha) + as_ * math.sin(alpha)))

    @cached_property
    def _fast(self) -> _Fast:
        fld = np.ascontiguousarray(self.field)
        a0 = np.ascontiguousarray(fld[..., 0]).ravel()
        ac = np.ascontiguousarray(fld[..., 1]).ravel()
        as_ = np.ascontiguousarray(fld[..., 2]).ravel()
        return _Fast(
            a0=memoryview(a0), ac=memoryview(ac), as_=memoryview(as_),
            lethal=self.lethal.astype(np.uint8).tobytes(),
            rows=self.grid.rows, cols=self.grid.cols,
            x0=self.grid.origin[0], y0=self.grid.origin[1], r=self.grid.resolution,
        )

    def __repr__(self) -> str:
        return f"Costmap({self.summary()}, source={self.source!r})"

    def summary(self) -> str:
        """One line: shape, lethal cells, inflation, flow layer."""
        g = self.grid
        parts = [
            f"{g.rows} x {g.cols} cells @ {g.resolution:g} m",
            f"{int(self.lethal.sum())} lethal ({int(self.inflated.sum())} by inflation "
            f"{self.inflation_radius:g} m)",
        ]
        if self.mod is None:
            parts.append("no flow layer")
        else:
            parts.append(
                f"flow layer from {int(self.mod.valid.sum())} MoD cells (f̂ = 1 at flow "
                f"{self.flow_scale:g}), m in [{self.multipliers.min():.3g}, "
                f"{self.multipliers.max():.3g}]"
            )
        return ", ".join(parts)


@dataclass(frozen=True, eq=False)
class Landmarks:
    """ALT landmark tables (see :attr:`Costmap.landmarks`).

    Attributes
    ----------
    cells : ndarray of int64, (K,)
        Flat cell index ``i·cols + j`` of each landmark.
    from_landmark : ndarray of float64, (K, rows·cols)
        ``d(L, v)`` [m]: the cheapest cost from landmark ``L`` to every cell (inf: unreachable).
    to_landmark : ndarray of float64, (K, rows·cols)
        ``d(v, L)`` [m]: from every cell to ``L`` (costs are asymmetric, so both are kept);
        ``-inf`` where ``L`` cannot be reached, so that its bound ``d(v, L) − d(t, L)`` is
        void there rather than infinite.
    """

    cells: np.ndarray
    from_landmark: np.ndarray
    to_landmark: np.ndarray


@dataclass(frozen=True, eq=False)
class CsrGraph:
    """The costmap's edges in CSR form (flat cell index ``i·cols + j``).

    Attributes
    ----------
    n : int
        Number of cells (free or not).
    indptr : ndarray of int32, (n + 1,)
    indices : ndarray of int32, (E,)
        Target cell of each edge.
    src : ndarray of int32, (E,)
        Source cell of each edge (sorted).
    move : ndarray of int8, (E,)
        Move ``k`` of each edge.
    weights : ndarray of float64, (E,)
        Edge cost [m].
    """

    n: int
    indptr: np.ndarray
    indices: np.ndarray
    src: np.ndarray
    move: np.ndarray
    weights: np.ndarray

    def to_scipy(self, weights: np.ndarray | None = None):
        """A :class:`scipy.sparse.csr_matrix` ``(n, n)`` with these (or other) weights."""
        from scipy import sparse

        w = self.weights if weights is None else weights
        return sparse.csr_matrix((w, self.indices, self.indptr), shape=(self.n, self.n))


def resolve_map_path(site_or_yaml: str | os.PathLike) -> tuple[Path, Path | None]:
    """``(map YAML, site folder or None)`` of a site name, a site folder or a map YAML file.

    The rule of :func:`egomod.paths.resolve_site`: a bare name (``office``) is a shipped
    site, looked up among the shipped sites only (never in the working folder); anything with
    a path separator, a leading ``.``/``~`` or a ``.yaml`` ending is a path (``./office``,
    ``maps/office``, ``my_map.yaml``). A YAML file named ``map.yaml`` counts as its folder's
    site map (the folder's ``places.yaml`` then gives the places).

    Raises :class:`egomod.errors.MapFormatError` when nothing matches.
    """
    from egomod.errors import MapFormatError
    from egomod.paths import is_site_name, resolve_site

    if is_site_name(site_or_yaml):
        site = resolve_site(site_or_yaml)
    else:
        p = Path(site_or_yaml).expanduser()
        if p.is_file() and p.suffix.lower() in (".yaml", ".yml"):
            return p, (p.parent if p.name == "map.yaml" else None)
        if p.is_file():
            raise MapFormatError(f"{p}: not a map YAML (expected a .yaml file or a site folder)")
        if p.suffix.lower() in (".yaml", ".yml"):
            raise MapFormatError(f"map file {str(site_or_yaml)!r} does not exist")
        site = resolve_site(p)
    yaml_path = site / "map.yaml"
    if not yaml_path.is_file():
        raise MapFormatError(f"site folder {site} has no map.yaml")
    return yaml_path, site


def default_mod_path(site_or_yaml: str | os.PathLike) -> Path | None:
    """The site's shipped MoD, ``<site>/mod.npz``, if it exists (else None)."""
    _, site = resolve_map_path(site_or_yaml)
    if site is None:
        return None
    p = site / "mod.npz"
    return p if p.is_file() else None


# ====================================================================== integration
def _bool_mask(a, shape, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.dtype != np.bool_:
        raise InvalidArgumentError(f"{name} must be a bool array, got dtype {arr.dtype}")
    if arr.shape != tuple(shape):
        raise InvalidArgumentError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    return arr.copy()


def _cell_tuple(cell) -> tuple[int, int]:
    try:
        i, j = cell
        return int(i), int(j)
    except (TypeError, ValueError):
        raise InvalidArgumentError(
            f"a cell must be a pair (i, j) of integers, got {cell!r}"
        ) from None


def _walk(fast: _Fast, x0: float, y0: float, x1: float, y1: float):
    """Cells crossed by the segment and the length [m] inside each (Amanatides–Woo).

    Returns ``(cells, lengths, cos α, sin α)``: flat indices (``-1`` for a piece off the grid)
    and lengths, zero-length pieces (a segment through a cell corner) dropped.
    """
    r = fast.r
    u0 = (x0 - fast.x0) / r
    v0 = (y0 - fast.y0) / r
    du = (x1 - fast.x0) / r - u0
    dv = (y1 - fast.y0) / r - v0
    norm = math.hypot(du, dv)
    if norm == 0.0:
        return [], [], 1.0, 0.0
    length = norm * r
    j = math.floor(u0)
    i = math.floor(v0)
    inf = math.inf
    if du > 0:
        sj, tx, dtx = 1, (j + 1 - u0) / du, 1.0 / du
    elif du < 0:
        sj, tx, dtx = -1, (j - u0) / du, -1.0 / du
    else:
        sj, tx, dtx = 0, inf, inf
    if dv > 0:
        si, ty, dty = 1, (i + 1 - v0) / dv, 1.0 / dv
    elif dv < 0:
        si, ty, dty = -1, (i - v0) / dv, -1.0 / dv
    else:
        si, ty, dty = 0, inf, inf
    rows, cols = fast.rows, fast.cols
    cells: list[int] = []
    lens: list[float] = []
    t = 0.0
    while True:
        tn = tx if tx < ty else ty
        if tn > 1.0:
            tn = 1.0
        if tn > t:
            cells.append(i * cols + j if (0 <= i < rows and 0 <= j < cols) else -1)
            lens.append((tn - t) * length)
        if tn >= 1.0:
            break
        if tx < ty:
            j += sj
            t = tx
            tx += dtx
        elif ty < tx:
            i += si
            t = ty
            ty += dty
        else:  # exactly through a corner: step both (the corner cells get zero length)
            i += si
            j += sj
            t = tx
            tx += dtx
            ty += dty
    return cells, lens, du / norm, dv / norm


def segment_cost(
    cm: Costmap, x0: float, y0: float, x1: float, y1: float, *, strict: bool = True
) -> float:
    """Cost [m] of the straight motion ``(x0, y0) → (x1, y1)`` [m] through the flow field.

    The exact integral of the piecewise-constant field: ``Σ_c ℓ_c · m(c, α)`` over the cells
    ``c`` the segment crosses, ``ℓ_c`` the length inside ``c``, ``α`` the segment's heading
    (the limit of sampling the field at ever finer sub-steps, each costing its length times
    ``m`` at its point for the segment's heading). Between two neighbouring cell centres
    this is the edge cost of :attr:`Costmap.edge_costs`: half the move lies in each cell.

    Raises :class:`OutOfMapError` if the segment leaves the grid; with ``strict=False`` the
    part off the grid costs its length instead (the OMPL objective must never raise).
    """
    fast = cm._fast
    cells, lens, ca, sa = _walk(fast, x0, y0, x1, y1)
    a0, ac, as_ = fast.a0, fast.ac, fast.as_
    total = 0.0
    for c, ln in zip(cells, lens, strict=True):
        if c < 0:
            if strict:
                raise OutOfMapError(
                    f"segment ({x0:g}, {y0:g}) -> ({x1:g}, {y1:g}) m leaves the map "
                    f"({_fmt_bounds(cm.grid)})"
                )
            total += ln
            continue
        m = a0[c] + ac[c] * ca + as_[c] * sa
        total += ln * (m if m > 1.0 else 1.0)
    return total


def segment_is_free(cm: Costmap, x0: float, y0: float, x1: float, y1: float) -> bool:
    """Whether the segment stays inside the grid and enters no lethal cell's interior.

    Exact (every crossed cell is checked); a piece shorter than 1 nm, i.e. a pass through a
    cell corner, does not count.
    """
    fast = cm._fast
    cells, lens, _, _ = _walk(fast, x0, y0, x1, y1)
    if not cells:
        c = _flat_cell(fast, x0, y0)
        return c >= 0 and not fast.lethal[c]
    lethal = fast.lethal
    for c, ln in zip(cells, lens, strict=True):
        if ln > 1e-9 and (c < 0 or lethal[c]):
            return False
    return True


def _flat_cell(fast: _Fast, x: float, y: float) -> int:
    j = math.floor((x - fast.x0) / fast.r)
    i = math.floor((y - fast.y0) / fast.r)
    return i * fast.cols + j if (0 <= i < fast.rows and 0 <= j < fast.cols) else -1


def _as_path(path_xy) -> np.ndarray:
    p = np.asarray(path_xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 1:
        raise InvalidArgumentError(f"a path must have shape (N >= 1, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InvalidArgumentError("a path contains NaN or inf")
    return p


def path_cost(cm: Costmap, path_xy) -> float:
    """Cost [m] of a polyline ``path_xy`` (N, 2) [m]: the sum of its :func:`segment_cost`.

    The one integrator of the project: A* results, OMPL results and the OMPL objective all
    use it, so their costs compare directly. For a path along grid moves between cell
    centres it equals the sum of :attr:`Costmap.edge_costs` along the moves.
    """
    p = _as_path(path_xy)
    pts = p.tolist()
    total = 0.0
    for (xa, ya), (xb, yb) in zip(pts[:-1], pts[1:], strict=True):
        total += segment_cost(cm, xa, ya, xb, yb)
    if len(pts) == 1 and _flat_cell(cm._fast, *pts[0]) < 0:
        raise OutOfMapError(f"point {tuple(pts[0])} m is off the map ({_fmt_bounds(cm.grid)})")
    return total


def path_is_free(cm: Costmap, path_xy) -> bool:
    """Whether every segment of ``path_xy`` (N, 2) [m] is :func:`segment_is_free`."""
    p = _as_path(path_xy).tolist()
    if len(p) == 1:
        return segment_is_free(cm, *p[0], *p[0])
    return all(
        segment_is_free(cm, xa, ya, xb, yb)
        for (xa, ya), (xb, yb) in zip(p[:-1], p[1:], strict=True)
    )


def path_length(path_xy) -> float:
    """Euclidean length [m] of a polyline (N, 2)."""
    p = _as_path(path_xy)
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T))) if len(p) > 1 else 0.0
