"""The paper's two baselines (§V-E, Table I), Mean-MoD and Local-StefMap, and a third reader.

Both return predictions in the layout of :func:`egomod.train.targets_from_histograms` — a
dict of float32 ``flow`` and ``entropy`` (K, H, W) in ``[0, 1]`` (``min(f / flow_scale, 1)``
and ``e / log B``), ``direction`` (K, 2, H, W) ``(cos, sin)`` with ``(0, 0)`` for "no
direction", bool ``valid`` (K, H, W) (``flow > 0``) — plus bool ``predicted`` (K, H, W): the
cells where the method makes a prediction at all, which :func:`egomod.metrics.ecr` uses to
decide whether its ECR is available in a scope. They go straight into
:func:`egomod.metrics.evaluate_maps`.

* :class:`MeanMoD` — no input: the per-cell average of the training targets, the same map for
  every sample.
* :class:`LocalStefMap` — after Molina et al. (2021): a MoD of the robot's *own* detections
  during the clip, kept only inside its field of view, and nothing outside it.
* :class:`SceneRetrieval` — not in the paper: which training scenes does the clip look like?
  A Bayesian posterior over the training scenes from the clip's detections, and their MoDs
  weighted by it. A clip reader without a network, to compare EgoMoD's reading against
  (``benchmarks/follow_the_clip.py``); it returns a MoD's histograms, not the layout above.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

from egomod.errors import InvalidArgumentError
from egomod.grid import GridSpec
from egomod.mod import DEFAULT_BINS, MapOfDynamics

_KEYS = ("flow", "entropy", "direction", "valid")


def _check_targets(t: Mapping, where: str) -> tuple[np.ndarray, ...]:
    if not isinstance(t, Mapping):
        raise InvalidArgumentError(f"{where} must be a mapping of arrays, got {type(t).__name__}")
    missing = [k for k in _KEYS if k not in t]
    if missing:
        raise InvalidArgumentError(f"{where} lacks key(s) {missing} (has {sorted(t)})")
    flow = np.asarray(t["flow"], dtype=np.float64)
    entropy = np.asarray(t["entropy"], dtype=np.float64)
    direction = np.asarray(t["direction"], dtype=np.float64)
    valid = np.asarray(t["valid"])
    if flow.ndim != 3:
        raise InvalidArgumentError(f"{where}: flow must have shape (K, H, W), got {flow.shape}")
    k, h, w = flow.shape
    for name, arr, want in (("entropy", entropy, (k, h, w)), ("valid", valid, (k, h, w)),
                            ("direction", direction, (k, 2, h, w))):
        if arr.shape != want:
            raise InvalidArgumentError(
                f"{where}: {name} must have shape {want} like flow, got {arr.shape}"
            )
    if valid.dtype != np.bool_:
        raise InvalidArgumentError(f"{where}: valid must be boolean, got dtype {valid.dtype}")
    for name, arr in (("flow", flow), ("entropy", entropy), ("direction", direction)):
        if not np.all(np.isfinite(arr)):
            raise InvalidArgumentError(f"{where}: {name} contains NaN or inf")
    return flow, entropy, direction, valid


# ---------------------------------------------------------------------- Mean-MoD
class MeanMoD:
    """Mean-MoD: the per-cell training average, one constant map per head, no input.

    * flow and entropy: the arithmetic mean of the normalised targets over **all** training
      samples; a sample without motion in a cell contributes 0 there (the target's own value,
      so the prediction is the expected target);
    * direction: the per-cell circular mean — the mean of the unit vectors ``(cos, sin)`` over
      the samples where the cell is GT-valid, re-normalised to unit length; ``(0, 0)`` where
      the cell is never valid, or where the directions cancel exactly (resultant length 0).

    Attributes (after :meth:`fit`)
    ------------------------------
    flow, entropy : ndarray of float64, shape (H, W)
    direction : ndarray of float64, shape (2, H, W)
    resultant_length : ndarray of float64, shape (H, W)
        Length of the mean direction vector over the valid samples, in ``[0, 1]`` (1: the cell
        always had the same direction); 0 where never valid.
    n_samples : int
        Training samples seen.

    Examples
    --------
    >>> base = MeanMoD().fit(train_targets)          # doctest: +SKIP
    >>> pred = base.predict(len(test_targets["flow"]))  # doctest: +SKIP
    """

    def __init__(self) -> None:
        self.flow: np.ndarray | None = None
        self.entropy: np.ndarray | None = None
        self.direction: np.ndarray | None = None
        self.resultant_length: np.ndarray | None = None
        self.n_samples = 0

    def fit(self, targets: Mapping | Iterable[Mapping]) -> MeanMoD:
        """Average training targets; returns ``self``.

        Parameters
        ----------
        targets : mapping or iterable of mappings
            ``flow``, ``entropy`` (K, H, W), ``direction`` (K, 2, H, W), ``valid`` (K, H, W)
            as from :func:`egomod.train.targets_from_histograms`; an iterable (e.g. one
            mapping per scene) is accumulated part by part, so the training set need not fit
            in memory at once. Every part must have the same (H, W).
        """
        parts = [targets] if isinstance(targets, Mapping) else targets
        s_flow = s_ent = s_dir = n_valid = None
        n = 0
        for idx, t in enumerate(parts):
            flow, entropy, direction, valid = _check_targets(t, f"targets part {idx}")
            if s_flow is None:
                shape = flow.shape[1:]
                s_flow, s_ent = np.zeros(shape), np.zeros(shape)
                s_dir, n_valid = np.zeros((2, *shape)), np.zeros(shape)
            elif flow.shape[1:] != s_flow.shape:
                raise InvalidArgumentError(
                    f"targets part {idx} has maps of shape {flow.shape[1:]}, the first part "
                    f"{s_flow.shape}"
                )
            s_flow += flow.sum(axis=0)
            s_ent += entropy.sum(axis=0)
            # Unit vectors of the valid samples only (the targets have (0, 0) elsewhere anyway).
            norm = np.hypot(direction[:, 0], direction[:, 1])[:, None]
            unit = np.divide(direction, norm, out=np.zeros_like(direction), where=norm > 0)
            s_dir += (unit * valid[:, None]).sum(axis=0)
            n_valid += valid.sum(axis=0)
            n += len(flow)
        if n == 0:
            raise InvalidArgumentError("MeanMoD.fit got no training samples")
        self.flow = s_flow / n
        self.entropy = s_ent / n
        length = np.hypot(s_dir[0], s_dir[1])
        ok = length > 1e-9 * np.maximum(n_valid, 1)  # exact cancellation: no direction
        self.direction = np.where(ok, s_dir / np.where(ok, length, 1.0), 0.0)
        self.resultant_length = np.where(n_valid > 0, length / np.maximum(n_valid, 1), 0.0)
        self.n_samples = n
        return self

    def fit_dataset(self, dataset, horizon_s: float, *, scenes: Iterable[str] | None = None
                    ) -> MeanMoD:
        """Fit on a :class:`~egomod.sim.dataset.Dataset`'s targets, one shard at a time.

        ``scenes`` defaults to the dataset's *train* scenes (those EgoMoD is trained on; never
        a validation or test scene). The targets are normalised with the manifest's
        ``flow_scale`` for ``horizon_s``.
        """
        from egomod.train import targets_from_histograms

        key, scale, bins = _dataset_horizon(dataset, horizon_s)
        if scenes is None:
            scenes = dataset.splits["train"]
        parts = (targets_from_histograms(dataset.load_shard(s, [key])[key], flow_scale=scale,
                                         bins=bins) for s in scenes)
        return self.fit(parts)

    def predict(self, n: int | None = None) -> dict:
        """The fitted maps, for ``n`` samples (the same for each), or unbatched if ``n`` is None.

        Returns
        -------
        dict
            float32 ``flow``, ``entropy`` (n, H, W), ``direction`` (n, 2, H, W); bool
            ``valid`` (mean flow > 0) and ``predicted`` (all True) (n, H, W). Without ``n``
            the leading axis is absent.
        """
        if self.flow is None:
            raise InvalidArgumentError("MeanMoD.predict called before fit")
        maps = {
            "flow": self.flow.astype(np.float32),
            "entropy": self.entropy.astype(np.float32),
            "direction": self.direction.astype(np.float32),
            "valid": self.flow > 0,
            "predicted": np.ones(self.flow.shape, dtype=bool),
        }
        if n is None:
            return maps
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise InvalidArgumentError(f"n must be a non-negative integer, got {n!r}")
        return {k: np.repeat(v[None], int(n), axis=0) for k, v in maps.items()}


# ---------------------------------------------------------------------- Local-StefMap
class LocalStefMap:
    """Local-StefMap (after Molina et al. 2021): a MoD of the robot's own detections, in view.

    For one sample, the robot's egocentric detections ``(t, x, y, α)`` during the clip are
    accumulated into orientation histograms (:meth:`egomod.mod.MapOfDynamics.from_detections`);
    detections in cells outside the field of view ``fov`` (the dataset's mask at the clip's
    end) are discarded, and nothing is predicted outside it: flow 0, entropy 0, direction
    ``(0, 0)``, ``predicted = fov`` (so the global ECR is not available).

    **Counts vs horizon.** The clip lasts ``n`` (2 s) while the targets count detections over
    the horizon ``T`` (10 or 20 s). A cell's histogram is multiplied by ``count_scale`` before
    the flow is normalised: ``flow = min(count_scale · f / flow_scale, 1)``. With
    ``count_scale = T / n`` (what :meth:`for_dataset` uses by default) the flow is the count
    expected over ``T`` if the motion seen during the clip went on unchanged — the
    "persistence" forecast a map of the observed cells makes; with ``count_scale = 1`` it is
    the raw clip count, ``T/n`` times smaller than any target by construction. The robot's
    detection probability (0.9 in the simulator) is *not* corrected for: the baseline knows
    only what it saw. Direction and entropy do not depend on ``count_scale``.

    Parameters
    ----------
    grid : GridSpec
        The dataset's grid.
    flow_scale : float
        The targets' flow normalisation for the horizon (``manifest["normalisation"]
        ["flow_scale"][str(T)]``), detections per cell.
    bins : int, default 8
    count_scale : float, default 1
        Multiplies the clip's counts (see above).
    """

    def __init__(self, grid: GridSpec, *, flow_scale: float, bins: int = DEFAULT_BINS,
                 count_scale: float = 1.0) -> None:
        if not isinstance(grid, GridSpec):
            raise InvalidArgumentError(f"grid must be a GridSpec, got {type(grid).__name__}")
        for name, v in (("flow_scale", flow_scale), ("count_scale", count_scale)):
            if isinstance(v, bool) or not math.isfinite(float(v)) or float(v) <= 0:
                raise InvalidArgumentError(f"{name} must be finite and > 0, got {v!r}")
        if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or bins < 2:
            raise InvalidArgumentError(f"bins must be an integer >= 2, got {bins!r}")
        self.grid = grid
        self.flow_scale = float(flow_scale)
        self.bins = int(bins)
        self.count_scale = float(count_scale)

    @classmethod
    def for_dataset(cls, dataset, horizon_s: float, *, rescale: bool = True) -> LocalStefMap:
        """The baseline for one horizon of a :class:`~egomod.sim.dataset.Dataset`.

        Grid, bins and ``flow_scale`` from the dataset; ``count_scale = T / n`` (horizon over
        the clip duration) if ``rescale``, else 1.
        """
        _, scale, bins = _dataset_horizon(dataset, horizon_s)
        count = float(horizon_s) / dataset.config.clip_duration_s if rescale else 1.0
        return cls(dataset.grid(), flow_scale=scale, bins=bins, count_scale=count)

    def predict(self, ego_rows, fov) -> dict:
        """The prediction for one sample.

        Parameters
        ----------
        ego_rows : array_like, shape (N, 4)
            The sample's egocentric detections ``(t [s], x [m], y [m], α [rad])`` (the
            dataset's ``ego[ego_offsets[k]:ego_offsets[k+1]]``); rows with a non-finite value
            or off the grid are dropped.
        fov : array_like of bool, shape (H, W)
            The field of view at the clip's end.

        Returns
        -------
        dict
            float32 ``flow``, ``entropy`` (H, W), ``direction`` (2, H, W); bool ``valid``
            (cells with an in-view detection) and ``predicted`` (= ``fov``) (H, W).
        """
        fov = np.asarray(fov)
        if fov.dtype != np.bool_ or fov.shape != self.grid.shape:
            raise InvalidArgumentError(
                f"fov must be a boolean array of the grid's shape {self.grid.shape}, got "
                f"{fov.dtype} {fov.shape}"
            )
        rows = np.asarray(ego_rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != 4:
            raise InvalidArgumentError(
                f"ego_rows must have shape (N, 4) (t, x, y, alpha), got {rows.shape}"
            )
        mod = MapOfDynamics.from_detections(rows[:, 1], rows[:, 2], rows[:, 3], grid=self.grid,
                                            bins=self.bins)
        hist = mod.histograms * fov[..., None]  # out of view: discarded, not predicted
        mod = MapOfDynamics.from_histograms(hist, grid=self.grid)
        return {
            "flow": np.minimum(self.count_scale * mod.flow / self.flow_scale, 1.0)
            .astype(np.float32),
            "entropy": (mod.entropy / math.log(self.bins)).astype(np.float32),
            "direction": np.moveaxis(mod.direction, -1, 0).astype(np.float32),
            "valid": mod.valid.copy(),
            "predicted": fov.copy(),
        }

    def predict_batch(self, ego, ego_offsets, fov) -> dict:
        """Predictions for K samples stored the dataset's way.

        Parameters
        ----------
        ego : array_like, shape (D, 4)
            All samples' egocentric detections, concatenated.
        ego_offsets : array_like of int, shape (K + 1,)
            Sample ``k`` owns rows ``ego_offsets[k]:ego_offsets[k + 1]``.
        fov : array_like of bool, shape (K, H, W)

        Returns
        -------
        dict
            As :meth:`predict`, with a leading sample axis K.
        """
        ego = np.asarray(ego)
        off = np.asarray(ego_offsets)
        fov = np.asarray(fov)
        if fov.ndim != 3:
            raise InvalidArgumentError(f"fov must have shape (K, H, W), got {fov.shape}")
        if (off.ndim != 1 or len(off) != len(fov) + 1 or not np.issubdtype(off.dtype, np.integer)
                or off[0] != 0 or off[-1] != len(ego) or np.any(np.diff(off) < 0)):
            raise InvalidArgumentError(
                f"ego_offsets must be K + 1 = {len(fov) + 1} non-decreasing integers from 0 to "
                f"len(ego) = {len(ego)}, got shape {off.shape}"
                + (f" from {off[0]} to {off[-1]}" if off.ndim == 1 and len(off) else "")
            )
        per = [self.predict(ego[off[k]:off[k + 1]], fov[k]) for k in range(len(fov))]
        if not per:
            h, w = self.grid.shape
            return {"flow": np.zeros((0, h, w), np.float32),
                    "entropy": np.zeros((0, h, w), np.float32),
                    "direction": np.zeros((0, 2, h, w), np.float32),
                    "valid": np.zeros((0, h, w), bool), "predicted": np.zeros((0, h, w), bool)}
        return {k: np.stack([p[k] for p in per]) for k in per[0]}


def _dataset_horizon(dataset, horizon_s: float) -> tuple[str, float, int]:
    """The shard key, flow scale and bins of one horizon of a dataset."""
    cfg = dataset.config
    h = float(horizon_s)
    if h not in cfg.horizons_s:
        raise InvalidArgumentError(
            f"horizon_s {horizon_s!r} is not one of the dataset's horizons {list(cfg.horizons_s)}"
        )
    scale = float(dataset.manifest["normalisation"]["flow_scale"][f"{h:g}"])
    return cfg.horizon_key(h), scale, cfg.bins


class SceneRetrieval:
    """Scene retrieval: the training scenes' MoDs, weighted by how well each explains the clip.

    Each training scene ``s`` has a MoD: the mean over its clips of their future histograms,
    ``H_s`` (rows, cols, B). Read as a per-cell heading distribution ``p_s(b | c)`` — the
    histogram blurred over ``blur_m`` and mixed, with ``prior_weight`` pseudo-counts, with the
    site's mean distribution where the scene itself saw little — it gives each of the clip's
    detections a likelihood. The posterior over the scenes,

        w_s ∝ exp(τ · Σ_d log p_s(b_d | c_d))      (uniform prior over the scenes),

    weights their MoDs: the prediction is ``Σ_s w_s H_s``. ``τ = 1`` is plain Bayes with the
    detections independent (one person seen in several frames counts several times; ``τ < 1``
    tempers that); without detections, or with ``τ = 0``, it is the plain mean of the scenes'
    MoDs. It needs what EgoMoD's world preset needs: the training scenes' targets and the
    robot's person detections during the clip.

    Parameters
    ----------
    blur_m : float
        Gaussian blur of the scenes' histograms [m] (σ), >= 0.
    tau : float
        Likelihood temperature, >= 0.
    prior_weight : float
        Pseudo-counts of the site's mean heading distribution per cell, > 0.

    Examples
    --------
    >>> ret = SceneRetrieval().fit_dataset(dataset, 10.0)          # doctest: +SKIP
    >>> mod = ret.predict_mod(ego_rows)                            # doctest: +SKIP
    """

    _FLOOR = 1e-3
    """A uniform pseudo-count per (cell, bin) on top, so that no heading is impossible."""

    def __init__(self, *, blur_m: float = 1.0, tau: float = 1.0, prior_weight: float = 1.0):
        for name, v, lo_ok in (("blur_m", blur_m, True), ("tau", tau, True),
                               ("prior_weight", prior_weight, False)):
            if (isinstance(v, bool) or not math.isfinite(float(v)) or float(v) < 0
                    or (float(v) == 0 and not lo_ok)):
                raise InvalidArgumentError(f"SceneRetrieval {name} must be finite and "
                                           f"{'>=' if lo_ok else '>'} 0, got {v!r}")
        self.blur_m, self.tau, self.prior_weight = float(blur_m), float(tau), float(prior_weight)
        self.histograms: np.ndarray | None = None
        self.grid: GridSpec | None = None
        self._log_p: np.ndarray | None = None

    def fit(self, histograms, grid: GridSpec) -> SceneRetrieval:
        """Fit on the scenes' MoDs ``histograms`` (S, rows, cols, B), counts >= 0, on ``grid``."""
        from scipy.ndimage import gaussian_filter

        h = np.asarray(histograms, dtype=np.float64)
        if not isinstance(grid, GridSpec):
            raise InvalidArgumentError(f"grid must be a GridSpec, got {type(grid).__name__}")
        if h.ndim != 4 or h.shape[1:3] != grid.shape or h.shape[-1] < 2 or len(h) < 1:
            raise InvalidArgumentError(f"histograms must be (S >= 1, {grid.shape[0]}, "
                                       f"{grid.shape[1]}, B >= 2), got {h.shape}")
        if not np.all(np.isfinite(h)) or np.any(h < 0):
            raise InvalidArgumentError("histograms must be finite and >= 0")
        sigma = self.blur_m / grid.resolution
        blurred = gaussian_filter(h, (0, sigma, sigma, 0)) if sigma > 0 else h
        site = blurred.mean(axis=0)
        site_p = site / np.maximum(site.sum(axis=-1, keepdims=True), 1e-300)
        counts = blurred + self.prior_weight * site_p[None] + self._FLOOR
        self._log_p = np.log(counts / counts.sum(axis=-1, keepdims=True)).astype(np.float32)
        self.histograms, self.grid = h, grid
        return self

    def fit_dataset(self, dataset, horizon_s: float, *, scenes: Iterable[str] | None = None
                    ) -> SceneRetrieval:
        """Fit on a :class:`~egomod.sim.dataset.Dataset`: each scene's mean future histogram
        over its clips, for ``horizon_s``; ``scenes`` defaults to the *train* scenes."""
        key, _, _ = _dataset_horizon(dataset, horizon_s)
        scenes = list(dataset.splits["train"] if scenes is None else scenes)
        if not scenes:
            raise InvalidArgumentError("SceneRetrieval.fit_dataset needs at least one scene")
        return self.fit(np.stack([dataset.load_shard(s, [key])[key].mean(axis=0)
                                  for s in scenes]), dataset.grid())

    def posterior(self, ego_rows) -> np.ndarray:
        """``(S,)`` weights of the training scenes given the clip's detections ``ego_rows``
        (N, 4) ``(t [s], x [m], y [m], α [rad])``; rows off the grid are dropped."""
        from egomod.mod import direction_bins

        if self._log_p is None:
            raise InvalidArgumentError("SceneRetrieval used before fit")
        rows = np.asarray(ego_rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != 4 or not np.all(np.isfinite(rows)):
            raise InvalidArgumentError(f"ego_rows must be finite (N, 4) rows (t, x, y, alpha), "
                                       f"got shape {rows.shape}")
        i, j = self.grid.world_to_cell(rows[:, 1], rows[:, 2])
        ok = self.grid.in_bounds(i, j)
        ll = np.zeros(len(self._log_p))
        if ok.any() and self.tau > 0:
            b = direction_bins(rows[ok, 3], self._log_p.shape[-1])
            ll = self.tau * self._log_p[:, i[ok], j[ok], b].astype(np.float64).sum(axis=1)
        w = np.exp(ll - ll.max())
        return w / w.sum()

    def predict_histograms(self, ego_rows) -> np.ndarray:
        """The predicted MoD's histograms ``Σ_s w_s H_s``, (rows, cols, B) float64."""
        return np.tensordot(self.posterior(ego_rows), self.histograms, axes=1)

    def predict_mod(self, ego_rows) -> MapOfDynamics:
        """The prediction as a :class:`~egomod.mod.MapOfDynamics`."""
        return MapOfDynamics.from_histograms(self.predict_histograms(ego_rows), grid=self.grid,
                                             metadata={"source": "scene retrieval",
                                                       "blur_m": self.blur_m, "tau": self.tau,
                                                       "prior_weight": self.prior_weight,
                                                       "scenes": len(self.histograms)})
