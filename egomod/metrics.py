"""The paper's evaluation metrics (§V-D, Table I) on normalised Maps of Dynamics.

Every function works on one map ``(H, W)`` or a batch ``(K, H, W)`` (directions
``(2, H, W)`` / ``(K, 2, H, W)``, the layout of :func:`egomod.train.targets_from_histograms`).
A batch is reduced **per sample first, then over samples**: each sample's metric is computed
over its own evaluated cells, and the result is the mean of the per-sample values, skipping
samples that have no evaluated cell (``per_sample=True`` returns the ``(K,)`` values instead).

Units. Maps are in the network's normalised units: flow ``min(f / flow_scale, 1)`` and
entropy ``e / log B``, both in ``[0, 1]``. MSE and MAE are computed on the maps multiplied
by ``scale`` (default 1: plain normalised values; ``scale=100`` gives numbers that read like
the paper's Table I, i.e. MSE × 10⁴ and MAE × 100). SSIM, accuracy, IoU and ECR are
dimensionless and do not depend on ``scale``.

Scopes. ``mask=None`` is the paper's *global* scope (the whole map); a boolean ``mask``
(the dataset's ``fov``) is the *local* scope (the robot's field of view).

* MSE, MAE: over the cells of the scope (all cells, with or without motion).
* SSIM (Wang et al. 2004; Gaussian window σ = 1.5 truncated at 3.5 σ = 11 × 11, K1 = 0.01,
  K2 = 0.03, population covariances, ``data_range`` 1, reflected borders): the SSIM *map* is
  computed on the full map, then averaged over the cells of the scope (over every cell for
  global; scikit-image's ``structural_similarity`` averages over the map minus a 5-cell border
  instead, otherwise it is the same formula).
* Direction accuracy, mean IoU and ECR: over the *GT-valid* cells (cells with motion in the
  ground truth) of the scope.

Directions are discretised into the ``B`` bins of :func:`egomod.mod.direction_bins` applied to
``atan2(sin, cos)``. A prediction of ``(0, 0)`` (norm ≤ :data:`NO_DIRECTION_NORM`) is *no
direction*: it matches no bin, so it is wrong for accuracy, adds to the union (not the
intersection) of the GT class for IoU and is never an ECR hit.

"Not available" is ``NaN``: a sample with no evaluated cell gives ``NaN`` (and is skipped by
the mean), and ECR is ``NaN`` when the prediction does not cover the scope (see :func:`ecr`);
tables print ``NaN`` as "–".
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from egomod.errors import InvalidArgumentError
from egomod.mod import DEFAULT_BINS, direction_bins

NO_DIRECTION_NORM = 1e-9
"""A direction vector ``(cos, sin)`` at most this long is "no direction" (a method that makes
no prediction in a cell writes ``(0, 0)`` there)."""

ECR_ENTROPY_THRESHOLD = 1.0 / 3.0
"""ECR's confidence bar on the normalised entropy: ⅓ of the maximum ``log B`` (paper §V-D)."""

ECR_MAX_ANGLE = math.pi / 4
"""ECR's direction tolerance [rad]: within 45° of the ground truth (inclusive)."""

_TOL = 1e-6  # of ECR's two comparisons (normalised entropy; radians), see ecr()

SSIM_SIGMA = 1.5
SSIM_TRUNCATE = 3.5  # radius int(3.5·1.5 + 0.5) = 5: the 11 × 11 window of Wang et al.
SSIM_K1 = 0.01
SSIM_K2 = 0.03

METRIC_NAMES = (
    "flow_mse", "flow_mae", "flow_ssim",
    "entropy_mse", "entropy_mae", "entropy_ssim",
    "dir_acc", "dir_iou", "ecr", "dir_acc_all",
)
"""The keys of :func:`evaluate_maps`, in the order of the paper's Table I (then the second
reading of direction accuracy, over all cells: :func:`direction_accuracy_all`)."""

MOTION_THRESHOLD = 0.05
"""Normalised flow at or above which a predicted cell has motion (the MoD's ``valid``)."""


# ---------------------------------------------------------------------- input handling
def _as_maps(a, name: str) -> np.ndarray:
    """A scalar map as float64 ``(K, H, W)`` (a single ``(H, W)`` map becomes ``K = 1``)."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3:
        raise InvalidArgumentError(f"{name} must have shape (H, W) or (K, H, W), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidArgumentError(f"{name} contains NaN or inf")
    return arr


def _as_directions(a, name: str) -> np.ndarray:
    """A direction field as float64 ``(K, 2, H, W)``."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 3:
        arr = arr[None]
    if arr.ndim != 4 or arr.shape[1] != 2:
        raise InvalidArgumentError(
            f"{name} must have shape (2, H, W) or (K, 2, H, W) (cos, sin), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidArgumentError(f"{name} contains NaN or inf")
    return arr


def _as_mask(m, shape: tuple[int, int, int], name: str) -> np.ndarray:
    """A boolean ``(H, W)`` or ``(K, H, W)`` mask broadcast to ``shape`` = ``(K, H, W)``."""
    arr = np.asarray(m)
    if arr.dtype != np.bool_:
        raise InvalidArgumentError(f"{name} must be a boolean array, got dtype {arr.dtype}")
    if arr.shape == shape[1:]:
        arr = np.broadcast_to(arr, shape)
    if arr.shape != shape:
        raise InvalidArgumentError(
            f"{name} must have shape {shape[1:]} or {shape} like the maps, got {arr.shape}"
        )
    return arr


def _same_shape(a: np.ndarray, b: np.ndarray, names: str) -> None:
    if a.shape != b.shape:
        raise InvalidArgumentError(f"{names} must have the same shape, got {a.shape} and {b.shape}")


def _scope(shape, mask) -> np.ndarray:
    """The scope's cells ``(K, H, W)``: all cells when ``mask`` is None."""
    if mask is None:
        return np.ones(shape, dtype=bool)
    return _as_mask(mask, shape, "mask")


def _reduce(per_sample: np.ndarray, keep: bool):
    """Mean over samples, skipping NaN (no evaluated cell); NaN when no sample has a value."""
    if keep:
        return per_sample
    if np.all(np.isnan(per_sample)):
        return float("nan")
    return float(np.nanmean(per_sample))


def _masked_mean(values: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Per-sample mean of ``values`` (K, H, W) over ``cells`` (K, H, W); NaN where none."""
    n = cells.sum(axis=(1, 2))
    s = np.where(cells, values, 0.0).sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, s / np.where(n > 0, n, 1), np.nan)


def _check_scale(scale) -> float:
    s = float(scale)
    if not (math.isfinite(s) and s > 0):
        raise InvalidArgumentError(f"scale must be finite and > 0, got {scale!r}")
    return s


# ---------------------------------------------------------------------- flow and entropy maps
def mse(pred, gt, *, mask=None, scale: float = 1.0, per_sample: bool = False):
    """Mean squared error between two scalar maps (flow or entropy).

    Parameters
    ----------
    pred, gt : array_like, shape (H, W) or (K, H, W)
        Normalised maps (flow or entropy in ``[0, 1]``).
    mask : array_like of bool, shape (H, W) or (K, H, W), optional
        The local scope (field of view); ``None`` = global (every cell).
    scale : float, default 1
        Both maps are multiplied by ``scale`` first (the result scales by ``scale²``);
        ``100`` reads like the paper's Table I.
    per_sample : bool, default False
        Return the ``(K,)`` per-sample values instead of their mean.

    Returns
    -------
    float or ndarray of shape (K,)
        ``mean_c (scale·(p_c − g_c))²`` over the scope's cells, averaged over samples;
        ``NaN`` for a sample whose scope is empty.
    """
    p, g = _as_maps(pred, "pred"), _as_maps(gt, "gt")
    _same_shape(p, g, "pred and gt")
    s = _check_scale(scale)
    return _reduce(_masked_mean((s * (p - g)) ** 2, _scope(p.shape, mask)), per_sample)


def mae(pred, gt, *, mask=None, scale: float = 1.0, per_sample: bool = False):
    """Mean absolute error between two scalar maps; arguments as for :func:`mse`.

    Returns ``mean_c |scale·(p_c − g_c)|`` over the scope's cells, averaged over samples.
    """
    p, g = _as_maps(pred, "pred"), _as_maps(gt, "gt")
    _same_shape(p, g, "pred and gt")
    s = _check_scale(scale)
    return _reduce(_masked_mean(np.abs(s * (p - g)), _scope(p.shape, mask)), per_sample)


def ssim_map(pred, gt, *, data_range: float = 1.0, sigma: float = SSIM_SIGMA) -> np.ndarray:
    """The per-cell SSIM of Wang et al. (2004) with a Gaussian window.

    ``S = (2 μp μg + C1)(2 σpg + C2) / ((μp² + μg² + C1)(σp² + σg² + C2))`` with Gaussian-
    weighted local means and *population* (co)variances, ``C1 = (0.01 R)²``,
    ``C2 = (0.03 R)²``, ``R = data_range``; the window is a Gaussian of ``sigma`` [cells]
    truncated at 3.5 σ (11 × 11 for σ = 1.5), with reflected borders. Identical to
    scikit-image's ``structural_similarity(..., gaussian_weights=True, sigma=1.5,
    use_sample_covariance=False, data_range=R, full=True)[1]``.

    Parameters
    ----------
    pred, gt : array_like, shape (H, W) or (K, H, W)
        Each ``(H, W)`` slice is filtered on its own.
    data_range : float, default 1
        The value range of the maps (1 for normalised maps).
    sigma : float, default 1.5
        Standard deviation of the window [cells].

    Returns
    -------
    ndarray of float64, same shape as ``pred``
        SSIM of every cell, in ``[-1, 1]``; 1 where the maps agree.
    """
    from scipy.ndimage import gaussian_filter

    p_in = np.asarray(pred)
    p, g = _as_maps(pred, "pred"), _as_maps(gt, "gt")
    _same_shape(p, g, "pred and gt")
    r = float(data_range)
    if not (math.isfinite(r) and r > 0):
        raise InvalidArgumentError(f"data_range must be finite and > 0, got {data_range!r}")
    if not (math.isfinite(float(sigma)) and sigma > 0):
        raise InvalidArgumentError(f"sigma must be finite and > 0 cells, got {sigma!r}")

    def filt(a):  # sigma 0 on the batch axis: no mixing between samples
        return gaussian_filter(a, sigma=(0.0, sigma, sigma), truncate=SSIM_TRUNCATE,
                               mode="reflect")

    mp, mg = filt(p), filt(g)
    vp = filt(p * p) - mp * mp
    vg = filt(g * g) - mg * mg
    cpg = filt(p * g) - mp * mg
    c1, c2 = (SSIM_K1 * r) ** 2, (SSIM_K2 * r) ** 2
    s = (2 * mp * mg + c1) * (2 * cpg + c2) / ((mp * mp + mg * mg + c1) * (vp + vg + c2))
    return s.reshape(p_in.shape)


def ssim(pred, gt, *, mask=None, data_range: float = 1.0, sigma: float = SSIM_SIGMA,
         per_sample: bool = False):
    """Structural similarity of two scalar maps, averaged over the scope's cells.

    The SSIM map (:func:`ssim_map`) is computed on the *full* map, so a local score still sees
    the structure around the field of view's edge; it is then averaged over the cells of
    ``mask`` (local) or over every cell (global), per sample, then over samples.

    Parameters
    ----------
    pred, gt : array_like, shape (H, W) or (K, H, W)
    mask : array_like of bool, shape (H, W) or (K, H, W), optional
    data_range, sigma : float
        As for :func:`ssim_map`.
    per_sample : bool, default False

    Returns
    -------
    float or ndarray of shape (K,)
    """
    s = ssim_map(_as_maps(pred, "pred"), _as_maps(gt, "gt"), data_range=data_range, sigma=sigma)
    return _reduce(_masked_mean(s, _scope(s.shape, mask)), per_sample)


# ---------------------------------------------------------------------- directions
def direction_classes(direction, *, bins: int = DEFAULT_BINS) -> np.ndarray:
    """Bin index of every cell's direction, ``-1`` where there is no direction.

    Parameters
    ----------
    direction : array_like, shape (2, H, W) or (K, 2, H, W)
        ``(cos, sin)`` per cell (any length; only the angle counts). A vector of norm at most
        :data:`NO_DIRECTION_NORM` is "no direction".
    bins : int, default 8

    Returns
    -------
    ndarray of int64, shape (K, H, W)
        :func:`egomod.mod.direction_bins` of ``atan2(sin, cos)``, or ``-1``.
    """
    d = _as_directions(direction, "direction")
    c, s = d[:, 0], d[:, 1]
    cls = direction_bins(np.arctan2(s, c), bins)
    cls[np.hypot(c, s) <= NO_DIRECTION_NORM] = -1
    return cls


def _direction_inputs(pred_dir, gt_dir, gt_valid, mask, bins):
    p = direction_classes(pred_dir, bins=bins)
    g = direction_classes(gt_dir, bins=bins)
    _same_shape(p, g, "pred and gt directions")
    cells = _as_mask(gt_valid, p.shape, "gt_valid") & _scope(p.shape, mask)
    return p, g, cells


def direction_accuracy(pred_dir, gt_dir, gt_valid, *, mask=None, bins: int = DEFAULT_BINS,
                       per_sample: bool = False):
    """Share of the evaluated cells whose predicted direction bin equals the GT's.

    Evaluated cells: ``gt_valid`` (cells with motion in the ground truth) ∩ ``mask``. A cell
    the prediction leaves without direction counts as wrong.

    Parameters
    ----------
    pred_dir, gt_dir : array_like, shape (2, H, W) or (K, 2, H, W)
        ``(cos, sin)`` maps.
    gt_valid : array_like of bool, shape (H, W) or (K, H, W)
    mask : array_like of bool, shape (H, W) or (K, H, W), optional
        The local scope; ``None`` = global.
    bins : int, default 8
    per_sample : bool, default False

    Returns
    -------
    float or ndarray of shape (K,)
        In ``[0, 1]``; ``NaN`` for a sample without evaluated cells.
    """
    p, g, cells = _direction_inputs(pred_dir, gt_dir, gt_valid, mask, bins)
    return _reduce(_masked_mean((p == g).astype(np.float64), cells), per_sample)


def direction_accuracy_all(pred_dir, pred_flow, gt_dir, gt_valid, *, mask=None,
                           bins: int = DEFAULT_BINS, flow_threshold: float = MOTION_THRESHOLD,
                           per_sample: bool = False):
    """Direction accuracy over **all** cells of the scope, "no motion" being a class of its own.

    A cell's GT class is its dominant direction bin where ``gt_valid``, else "no motion"; the
    predicted class is the predicted direction's bin where the predicted normalised flow is
    at least ``flow_threshold`` (the predicted MoD's ``valid``), else "no motion". The score
    is the share of cells whose two classes agree. This is the likely reading of the paper's
    Table I (its Mean-MoD scores 0.69–0.73, which the motion-cells reading of
    :func:`direction_accuracy` does not give on our data); on sparse ground truth it is
    dominated by the empty cells, so both readings are reported.

    Parameters
    ----------
    pred_dir, gt_dir : array_like, shape (2, H, W) or (K, 2, H, W)
    pred_flow : array_like, shape (H, W) or (K, H, W)
        Predicted normalised flow.
    gt_valid : array_like of bool, shape (H, W) or (K, H, W)
    mask : array_like of bool, optional
        The local scope; ``None`` = global.
    bins, flow_threshold, per_sample
        As above; ``flow_threshold`` in [0, 1).

    Returns
    -------
    float or ndarray of shape (K,)
    """
    if not (0 <= float(flow_threshold) < 1):
        raise InvalidArgumentError(f"flow_threshold must be in [0, 1), got {flow_threshold!r}")
    p = direction_classes(pred_dir, bins=bins)
    g = direction_classes(gt_dir, bins=bins)
    _same_shape(p, g, "pred and gt directions")
    f = _as_maps(pred_flow, "pred_flow")
    _same_shape(f, p, "pred_flow and directions")
    p = np.where(f >= float(flow_threshold), p, -1)
    g = np.where(_as_mask(gt_valid, p.shape, "gt_valid"), g, -1)
    cells = _scope(p.shape, mask)
    return _reduce(_masked_mean((p == g).astype(np.float64), cells), per_sample)


def direction_miou(pred_dir, gt_dir, gt_valid, *, mask=None, bins: int = DEFAULT_BINS,
                   per_sample: bool = False):
    """Mean intersection over union of the direction classes over the evaluated cells.

    For each bin ``b``, over the evaluated cells (``gt_valid`` ∩ ``mask``):
    ``IoU_b = |P = b ∧ G = b| / |P = b ∨ G = b|``; the sample's mIoU is the mean of ``IoU_b``
    over the bins *present* in ``P ∪ G`` (a bin neither predicted nor in the ground truth
    there is skipped, not counted as 0 or 1). Cells without predicted direction belong to no
    predicted class (they enlarge the union of their GT class only).

    Arguments and returns as for :func:`direction_accuracy`.
    """
    p, g, cells = _direction_inputs(pred_dir, gt_dir, gt_valid, mask, bins)
    b = int(bins)
    inter = np.zeros((len(p), b))
    union = np.zeros((len(p), b))
    for k in range(b):  # B is small: one pass per class keeps memory at one (K, H, W) mask
        pk = (p == k) & cells
        gk = (g == k) & cells
        inter[:, k] = (pk & gk).sum(axis=(1, 2))
        union[:, k] = (pk | gk).sum(axis=(1, 2))
    present = union > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(present, inter / np.where(present, union, 1), 0.0)
        n = present.sum(axis=1)
        per = np.where(n > 0, iou.sum(axis=1) / np.where(n > 0, n, 1), np.nan)
    return _reduce(per, per_sample)


def ecr(pred_entropy, pred_dir, gt_dir, gt_valid, *, mask=None, predicted=None,
        entropy_threshold: float = ECR_ENTROPY_THRESHOLD, max_angle: float = ECR_MAX_ANGLE,
        per_sample: bool = False):
    """Entropy-Calibrated direction hit Rate (paper §V-D).

    The share of evaluated cells (``gt_valid`` ∩ ``mask``) where the prediction is *confident*
    — predicted normalised entropy strictly below ``entropy_threshold`` (⅓ of the maximum
    ``log B``) — and *right* — the predicted direction is within ``max_angle`` (45°,
    inclusive) of the GT dominant direction. The angle is the predicted vector's own (not its
    bin), so a prediction on a neighbouring bin centre is exactly 45° off and still a hit.
    Both comparisons use a tolerance of 1e-6: an entropy within 1e-6 of the bar is *not*
    below it (a cell with two equal bins, ``e = ⅓ log 8`` exactly, is never confident) and an
    angle within 1e-6 rad of 45° is within it. A cell without predicted direction is never a
    hit.

    Parameters
    ----------
    pred_entropy : array_like, shape (H, W) or (K, H, W)
        Predicted entropy, normalised (``e / log B``).
    pred_dir, gt_dir : array_like, shape (2, H, W) or (K, 2, H, W)
    gt_valid : array_like of bool, shape (H, W) or (K, H, W)
    mask : array_like of bool, optional
        The local scope; ``None`` = global.
    predicted : array_like of bool, shape (H, W) or (K, H, W), optional
        Cells where the method makes a prediction at all (Local-StefMap: its field of view).
        If, in any sample, some cell of the scope is not predicted, the method has no ECR for
        this scope and the result is ``NaN`` ("–" in the paper's table). ``None`` = every cell
        is predicted.
    entropy_threshold : float, default 1/3
    max_angle : float, default π/4 [rad]
    per_sample : bool, default False

    Returns
    -------
    float or ndarray of shape (K,)
        In ``[0, 1]``, or ``NaN`` (no evaluated cell in a sample; or not available at all).
    """
    e = _as_maps(pred_entropy, "pred_entropy")
    p = _as_directions(pred_dir, "pred_dir")
    g = _as_directions(gt_dir, "gt_dir")
    _same_shape(p, g, "pred_dir and gt_dir")
    if e.shape != (p.shape[0], *p.shape[2:]):
        raise InvalidArgumentError(
            f"pred_entropy of shape {e.shape} does not fit directions of shape {p.shape}"
        )
    for name, v in (("entropy_threshold", entropy_threshold), ("max_angle", max_angle)):
        if not math.isfinite(float(v)) or v < 0:
            raise InvalidArgumentError(f"{name} must be finite and >= 0, got {v!r}")
    scope = _scope(e.shape, mask)
    if predicted is not None and not np.all(_as_mask(predicted, e.shape, "predicted")[scope]):
        out = np.full(len(e), np.nan)
        return out if per_sample else float("nan")
    cells = _as_mask(gt_valid, e.shape, "gt_valid") & scope
    pc, ps, gc, gs = p[:, 0], p[:, 1], g[:, 0], g[:, 1]
    has_dir = np.hypot(pc, ps) > NO_DIRECTION_NORM
    # Angle between the two vectors from atan2(cross, dot): exact for any vector lengths.
    angle = np.abs(np.arctan2(pc * gs - ps * gc, pc * gc + ps * gs))
    # Tolerances: float32 maps put a neighbouring bin centre at 45° ± 1e-7 rad, and a cell with
    # two equal bins has an entropy of exactly ⅓·log 8 that float32 or the entropy's ε would
    # otherwise put on either side of the bar at random.
    hit = has_dir & (e < entropy_threshold - _TOL) & (angle <= max_angle + _TOL)
    return _reduce(_masked_mean(hit.astype(np.float64), cells), per_sample)


# ---------------------------------------------------------------------- everything at once
def evaluate_maps(pred: Mapping, gt: Mapping, *, mask=None, scale: float = 1.0,
                  bins: int = DEFAULT_BINS, per_sample: bool = False) -> dict:
    """All the metrics of the paper's Table I for one method, one horizon and one scope.

    Parameters
    ----------
    pred : mapping
        ``flow`` and ``entropy`` (K, H, W) normalised, ``direction`` (K, 2, H, W) (cos, sin);
        optionally ``predicted`` (bool, (H, W) or (K, H, W)): the cells the method predicts
        (see :func:`ecr`). Other keys (e.g. ``valid``) are ignored. Unbatched ``(H, W)`` /
        ``(2, H, W)`` maps are accepted too.
    gt : mapping
        ``flow``, ``entropy``, ``direction`` and ``valid`` (bool) as returned by
        :func:`egomod.train.targets_from_histograms`.
    mask : array_like of bool, shape (H, W) or (K, H, W), optional
        ``None`` = global scope; the dataset's ``fov`` = local scope.
    scale : float, default 1
        Multiplies the flow and entropy maps before MSE and MAE (see the module doc).
    bins : int, default 8
    per_sample : bool, default False
        Return ``(K,)`` arrays of per-sample values instead of means over samples.

    Returns
    -------
    dict
        ``flow_mse, flow_mae, flow_ssim, entropy_mse, entropy_mae, entropy_ssim, dir_acc,
        dir_iou, ecr, dir_acc_all`` (:data:`METRIC_NAMES`); each the mean over samples of the
        per-sample value (samples without evaluated cells skipped), ``NaN`` where not available.
    """
    for name, d, keys in (("pred", pred, ("flow", "entropy", "direction")),
                          ("gt", gt, ("flow", "entropy", "direction", "valid"))):
        if not isinstance(d, Mapping):
            raise InvalidArgumentError(f"{name} must be a mapping of arrays, got {type(d)}")
        missing = [k for k in keys if k not in d]
        if missing:
            raise InvalidArgumentError(f"{name} lacks key(s) {missing} (has {sorted(d)})")
    out = {}
    for q in ("flow", "entropy"):
        out[f"{q}_mse"] = mse(pred[q], gt[q], mask=mask, scale=scale, per_sample=per_sample)
        out[f"{q}_mae"] = mae(pred[q], gt[q], mask=mask, scale=scale, per_sample=per_sample)
        out[f"{q}_ssim"] = ssim(pred[q], gt[q], mask=mask, per_sample=per_sample)
    args = (pred["direction"], gt["direction"], gt["valid"])
    out["dir_acc"] = direction_accuracy(*args, mask=mask, bins=bins, per_sample=per_sample)
    out["dir_iou"] = direction_miou(*args, mask=mask, bins=bins, per_sample=per_sample)
    out["ecr"] = ecr(pred["entropy"], *args, mask=mask, predicted=pred.get("predicted"),
                     per_sample=per_sample)
    out["dir_acc_all"] = direction_accuracy_all(pred["direction"], pred["flow"], gt["direction"],
                                                gt["valid"], mask=mask, bins=bins,
                                                per_sample=per_sample)
    return out


def format_metric(value, *, digits: int = 2) -> str:
    """A metric for a table: ``"–"`` for ``None`` or ``NaN`` (not available), else fixed-point."""
    if value is None:
        return "–"
    v = float(value)
    if math.isnan(v):
        return "–"
    return f"{v:.{digits}f}"

