"""EgoMoD's training losses (paper §III-C "Loss Function", Table III).

Every term is weighted by a map ``w`` that is ``w_valid`` (5.0) on cells with motion and
``w_bg`` (0.95) elsewhere, and averaged over *all* ``|M| = H·W`` cells of a map, then over the
batch (and, for direction, over its two channels)::

    L_flow      = L_huber(F, F̂, W) + λ_grad · L_grad(F, F̂, W)
    L_entropy   = L_huber(E, Ê, W) + λ_grad · L_grad(E, Ê, W)
    L_direction = L_angle(D, D̂, W) + λ_grad · L_grad(D, D̂, W)     (on cos and sin)
    L           = a_flow · L_flow + a_entropy · L_entropy + a_direction · L_direction

with ``L_huber = 1/|M| Σ_c w_c · smooth(f_c − f̂_c)``, ``smooth(d) = ½d²`` if ``|d| ≤ β`` else
``β|d| − ½β²`` (the paper's eq.; this is ``torch.nn.functional.huber_loss(delta=β)``, *not*
``smooth_l1_loss(beta=β)``, which divides by β), and the finite-difference convention of
:func:`gradient_loss`. Maps are indexed ``[..., i, j]`` = ``[row, col]`` = ``[y, x]`` as in
:mod:`egomod.grid`. Targets are the network's normalised ones: flow / flow_scale and entropy /
log B in [0, 1], direction ``(cos, sin)`` with ``(0, 0)`` where there is no motion.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import torch

from egomod.config import from_mapping
from egomod.errors import ConfigError, InvalidArgumentError

__all__ = [
    "LossConfig",
    "weight_map",
    "smooth_huber",
    "weighted_huber",
    "gradient_loss",
    "angle_loss",
    "direction_loss",
    "egomod_loss",
]


@dataclass(frozen=True)
class LossConfig:
    """Loss weights (paper Table III; the per-head weights are ours, all 1.0 by default).

    Parameters
    ----------
    w_valid : float
        Weight of cells with motion (``valid``), >= 0 (paper: 5.0).
    w_bg : float
        Weight of background cells, >= 0 (paper: 0.95).
    huber_beta : float
        β of the Huber loss, > 0, in normalised target units (paper: 0.1).
    lambda_grad : float
        Weight λ_grad of the gradient (structural) term, >= 0 (paper: 1.0).
    flow_weight, entropy_weight, direction_weight : float
        Weights of the three heads' losses in the total, >= 0 (the paper sums them: 1.0).
    motion_weight : float
        Weight of the motion head's cross-entropy (gated models only, not in the paper).
    """

    w_valid: float = 5.0
    w_bg: float = 0.95
    huber_beta: float = 0.1
    lambda_grad: float = 1.0
    flow_weight: float = 1.0
    entropy_weight: float = 1.0
    direction_weight: float = 1.0
    motion_weight: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if not ok or v < 0 or (f.name == "huber_beta" and v == 0):
                bound = "> 0" if f.name == "huber_beta" else ">= 0"
                raise ConfigError(f"loss config: {f.name} must be finite and {bound}, got {v!r}")
            object.__setattr__(self, f.name, float(v))

    def to_dict(self) -> dict[str, float]:
        """A JSON/YAML-friendly dict that :meth:`from_dict` reads back."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, where: str = "loss config") -> LossConfig:
        """Build from a mapping; unknown keys are a :class:`~egomod.errors.ConfigError`."""
        return from_mapping(cls, d, where=where)


# ---------------------------------------------------------------------- checks
def _check_tensor(name: str, t: Any) -> torch.Tensor:
    if not isinstance(t, torch.Tensor):
        raise InvalidArgumentError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
    return t


def _check_same(pred: torch.Tensor, target: torch.Tensor, w: torch.Tensor) -> None:
    _check_tensor("pred", pred)
    _check_tensor("target", target)
    _check_tensor("w", w)
    if pred.dim() < 2:
        raise InvalidArgumentError(f"maps must have shape (..., H, W), got {tuple(pred.shape)}")
    if pred.shape != target.shape or pred.shape != w.shape:
        raise InvalidArgumentError(
            f"pred {tuple(pred.shape)}, target {tuple(target.shape)} and w {tuple(w.shape)} "
            f"must have the same shape"
        )


# ---------------------------------------------------------------------- terms
def weight_map(valid: torch.Tensor, *, w_valid: float = 5.0, w_bg: float = 0.95) -> torch.Tensor:
    """The paper's weight map ``W``: ``w_valid`` on cells with motion, ``w_bg`` elsewhere.

    Parameters
    ----------
    valid : Tensor of bool, any shape, e.g. (B, H, W)
        True where the target saw motion (``flow > 0``). A 0/1 float tensor is accepted.
    w_valid, w_bg : float
        The two weights (paper Table III: 5.0, 0.95).

    Returns
    -------
    Tensor, float32, same shape as ``valid``
    """
    valid = _check_tensor("valid", valid)
    if valid.dtype != torch.bool:
        if not bool(((valid == 0) | (valid == 1)).all()):
            raise InvalidArgumentError("valid must be boolean (or 0/1), got other values")
        valid = valid != 0
    hi = torch.tensor(float(w_valid), dtype=torch.float32, device=valid.device)
    lo = torch.tensor(float(w_bg), dtype=torch.float32, device=valid.device)
    return torch.where(valid, hi, lo)  # same shape as valid


def smooth_huber(d: torch.Tensor, beta: float) -> torch.Tensor:
    """The paper's ``L_smooth``: ``½d²`` if ``|d| ≤ β``, else ``β|d| − ½β²`` (element-wise).

    Continuous with a continuous derivative at ``|d| = β`` (both branches give ``½β²`` and
    slope ``β``). Equals ``F.huber_loss(..., delta=β, reduction="none")``.
    """
    if not (beta > 0 and math.isfinite(beta)):
        raise InvalidArgumentError(f"huber beta must be finite and > 0, got {beta!r}")
    a = d.abs()
    return torch.where(a <= beta, 0.5 * d * d, beta * a - 0.5 * beta * beta)


def weighted_huber(
    pred: torch.Tensor, target: torch.Tensor, w: torch.Tensor, *, beta: float = 0.1
) -> torch.Tensor:
    """``L_huber = 1/|M| Σ_c w_c · smooth(m_c − m̂_c)``, averaged over the leading dims.

    Parameters
    ----------
    pred, target, w : Tensor, shape (..., H, W)
        Prediction, ground truth and weight map (same shape; e.g. (B, H, W)).
    beta : float
        The quadratic→linear transition β (paper: 0.1), > 0.

    Returns
    -------
    Tensor, shape ()
        ``Σ w·smooth / numel``: the per-map ``1/|M| Σ_c`` of the paper with ``|M| = H·W``,
        averaged over the batch.
    """
    _check_same(pred, target, w)
    return (w * smooth_huber(target - pred, beta)).sum() / pred.numel()


def gradient_loss(pred: torch.Tensor, target: torch.Tensor, w: torch.Tensor, *,
                  pairs: str = "max") -> torch.Tensor:
    """The structural term ``1/|M| Σ_c w_c (|∇x m_c − ∇x m̂_c|² + |∇y m_c − ∇y m̂_c|²)``.

    Convention (forward differences, no padding):

    * ``∇x m[i, j] = m[i, j+1] − m[i, j]`` for columns ``j = 0 … W−2`` (along +x);
    * ``∇y m[i, j] = m[i+1, j] − m[i, j]`` for rows ``i = 0 … H−2`` (along +y: row 0 is the
      lowest y);
    * a difference is weighted by the *larger* weight of its two cells,
      ``max(w[i, j], w[i, j+1])`` (resp. ``max(w[i, j], w[i+1, j])``), so the edge of a motion
      region counts with ``w_valid`` on every side (a one-sided ``w[i, j]`` would weight the
      left/lower edges of a region by ``w_bg`` and the right/upper ones by ``w_valid``);
    * the last column has no ``∇x`` and the last row no ``∇y`` (they contribute 0), and the
      sum is still divided by ``|M| = H·W``, all cells of the map.

    ``pairs="min"`` weights a difference by the *smaller* weight instead: for maps that mean
    something only where there is motion (a gated model's flow given motion), a difference
    across the edge of a motion region compares with nothing and is left out.

    Parameters
    ----------
    pred, target, w : Tensor, shape (..., H, W)
        Prediction, ground truth and weight map (same shape).

    Returns
    -------
    Tensor, shape ()
        Averaged over the leading dims (batch, channels).
    """
    _check_same(pred, target, w)
    e = target - pred  # (..., H, W): ∇m − ∇m̂ = ∇(m − m̂)
    dx = e[..., :, 1:] - e[..., :, :-1]  # (..., H, W-1)
    dy = e[..., 1:, :] - e[..., :-1, :]  # (..., H-1, W)
    if pairs not in ("max", "min"):
        raise InvalidArgumentError(f"pairs must be 'max' or 'min', got {pairs!r}")
    pick = torch.maximum if pairs == "max" else torch.minimum
    wx = pick(w[..., :, 1:], w[..., :, :-1])  # (..., H, W-1)
    wy = pick(w[..., 1:, :], w[..., :-1, :])  # (..., H-1, W)
    return ((wx * dx * dx).sum() + (wy * dy * dy).sum()) / pred.numel()


def _check_direction(pred: Any, target: Any, w: Any) -> torch.Tensor:
    """Check (B, 2, H, W) maps and a (B, H, W) weight map; the weights per channel."""
    _check_tensor("pred", pred)
    _check_tensor("target", target)
    _check_tensor("w", w)
    if pred.dim() != 4 or pred.shape[1] != 2 or pred.shape != target.shape:
        raise InvalidArgumentError(
            f"direction pred and target must both have shape (B, 2, H, W) (channels cos, sin), "
            f"got {tuple(pred.shape)} and {tuple(target.shape)}"
        )
    if w.shape != pred.shape[:1] + pred.shape[2:]:
        raise InvalidArgumentError(
            f"direction weight map must have shape (B, H, W) = "
            f"{tuple(pred.shape[:1] + pred.shape[2:])}, got {tuple(w.shape)}"
        )
    return w.unsqueeze(1).expand_as(pred)  # (B, 2, H, W)


def angle_loss(pred: torch.Tensor, target: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """``L_angle = 1/|M| Σ_c w_c · ½[(cos_c − ĉos_c)² + (sin_c − ŝin_c)²]``.

    The *mean* of the two components' weighted MSEs (not their sum): for unit vectors it is
    ``w_c (1 − cos Δθ_c)``, so a unit of direction loss is comparable to one of flow or entropy.

    Parameters
    ----------
    pred, target : Tensor, shape (B, 2, H, W)
        ``(cos, sin)`` channels; the target is ``(0, 0)`` where there is no motion.
    w : Tensor, shape (B, H, W)
        Weight map, shared by both channels.

    Returns
    -------
    Tensor, shape ()
        Averaged over the batch.
    """
    w2 = _check_direction(pred, target, w)  # (B, 2, H, W)
    e = target - pred  # (B, 2, H, W)
    return (w2 * e * e).sum() / pred.numel()


def direction_loss(
    pred: torch.Tensor, target: torch.Tensor, w: torch.Tensor, *, lambda_grad: float = 1.0
) -> torch.Tensor:
    """``L_direction = L_angle + λ_grad · L_grad`` (paper §III-C).

    ``L_angle`` is :func:`angle_loss`; ``L_grad`` is :func:`gradient_loss` on the cos and on
    the sin component, averaged over the two (consistent with ``L_angle``'s mean).

    Parameters
    ----------
    pred, target : Tensor, shape (B, 2, H, W)
        ``(cos, sin)`` channels.
    w : Tensor, shape (B, H, W)
        Weight map.
    lambda_grad : float
        Weight of the gradient term, >= 0 (paper: 1.0).

    Returns
    -------
    Tensor, shape ()
    """
    if not (lambda_grad >= 0 and math.isfinite(lambda_grad)):
        raise InvalidArgumentError(f"lambda_grad must be finite and >= 0, got {lambda_grad!r}")
    w2 = _check_direction(pred, target, w)  # (B, 2, H, W)
    return angle_loss(pred, target, w) + lambda_grad * gradient_loss(pred, target, w2)


def egomod_loss(
    pred: Mapping[str, torch.Tensor],
    target: Mapping[str, torch.Tensor],
    cfg: LossConfig | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The total EgoMoD loss of a batch and its parts.

    Parameters
    ----------
    pred : mapping
        :meth:`egomod.model.EgoMoD.forward`'s output: ``flow`` (B, H, W), ``entropy``
        (B, H, W), ``direction`` (B, 2, H, W).
    target : mapping
        The same keys and shapes (normalised targets) plus ``valid`` (B, H, W) bool, the cells
        with motion. Note the channel-first ``direction``: a MoD's ``(H, W, 2)`` array is
        ``permute(0, 3, 1, 2)``-ed by the data pipeline.
    cfg : LossConfig, optional
        Weights; default ``LossConfig()`` (paper Table III).

    Returns
    -------
    total : Tensor, shape ()
        ``Σ_head a_head · (L_pixel + λ_grad · L_grad)``, differentiable.
    parts : dict of Tensor
        Detached scalars for logging: ``flow_huber``, ``flow_grad``, ``flow``,
        ``entropy_huber``, ``entropy_grad``, ``entropy``, ``direction_angle``,
        ``direction_grad``, ``direction``, ``total`` (the head values are unweighted by
        ``a_head``).

    Raises
    ------
    InvalidArgumentError
        A missing key or mismatched shapes (the message names them).
    """
    cfg = LossConfig() if cfg is None else cfg
    if not isinstance(cfg, LossConfig):
        raise InvalidArgumentError(f"cfg must be a LossConfig, got {type(cfg).__name__}")
    for name, d, keys in (
        ("pred", pred, ("flow", "entropy", "direction")),
        ("target", target, ("flow", "entropy", "direction", "valid")),
    ):
        missing = [k for k in keys if k not in d]
        if missing:
            raise InvalidArgumentError(f"{name} lacks key(s) {missing} (has {sorted(d)})")
    valid = _check_tensor("target['valid']", target["valid"])
    if valid.dim() != 3:
        raise InvalidArgumentError(f"target['valid'] must be (B, H, W), got {tuple(valid.shape)}")
    for key in ("flow", "entropy"):
        for name, d in (("pred", pred), ("target", target)):
            t = _check_tensor(f"{name}[{key!r}]", d[key])
            if t.shape != valid.shape:
                raise InvalidArgumentError(
                    f"{name}[{key!r}] has shape {tuple(t.shape)}, target['valid'] "
                    f"{tuple(valid.shape)}: both must be (B, H, W)"
                )

    # Losses in float32 whatever the prediction's dtype: under bf16/fp16 autocast, sums over
    # B·H·W cells lose most of their digits.
    w = weight_map(valid, w_valid=cfg.w_valid, w_bg=cfg.w_bg)  # (B, H, W) float32
    if "motion" in pred:
        return _gated_loss(pred, target, cfg, valid, w)
    parts: dict[str, torch.Tensor] = {}
    total = w.new_zeros(())
    for key, weight in (("flow", cfg.flow_weight), ("entropy", cfg.entropy_weight)):
        p, t = pred[key].float(), target[key].float()  # (B, H, W)
        hub = weighted_huber(p, t, w, beta=cfg.huber_beta)
        grad = gradient_loss(p, t, w)
        head = hub + cfg.lambda_grad * grad
        parts[f"{key}_huber"], parts[f"{key}_grad"], parts[key] = hub, grad, head
        total = total + weight * head
    p, t = pred["direction"].float(), target["direction"].float()  # (B, 2, H, W)
    angle = angle_loss(p, t, w)
    grad = gradient_loss(p, t, _check_direction(p, t, w))
    head = angle + cfg.lambda_grad * grad
    parts["direction_angle"], parts["direction_grad"], parts["direction"] = angle, grad, head
    total = total + cfg.direction_weight * head
    parts["total"] = total
    return total, {k: v.detach() for k, v in parts.items()}


def direction_bin_loss(logits: torch.Tensor, target: torch.Tensor, w: torch.Tensor
                       ) -> torch.Tensor:
    """Cross-entropy of the dominant-direction bin, ``1/(B·H·W) Σ_c w_c · CE_c``.

    Parameters
    ----------
    logits : Tensor, shape (B, nb, H, W)
        Per-cell logits over the ``nb`` direction bins (bin ``b`` centred on ``b·2π/nb``).
    target : Tensor, shape (B, 2, H, W)
        ``(cos, sin)`` of the GT dominant direction (a bin centre; (0, 0) without motion).
    w : Tensor, shape (B, H, W)
        Weight map (zero where the cell has no motion).

    Returns
    -------
    Tensor, shape ()
    """
    import torch.nn.functional as F

    nb = logits.shape[1]
    angle = torch.atan2(target[:, 1], target[:, 0])  # (B, H, W)
    cls = torch.floor(angle * (nb / (2 * math.pi)) + 0.5).long() % nb  # as mod.direction_bins
    ce = F.cross_entropy(logits, cls, reduction="none")  # (B, H, W)
    return (w * ce).sum() / ce.numel()


def _gated_loss(pred, target, cfg: LossConfig, valid: torch.Tensor, w: torch.Tensor):
    """The loss of a gated model (``motion`` and ``flow_given_motion`` in ``pred``).

    ``motion``: binary cross-entropy against ``valid`` over every cell (calibrated P(motion),
    so that the expected flow ``motion × flow_given_motion`` is what MSE rewards). Flow given
    motion, entropy and direction: the paper's Huber / angle terms on motion cells only
    (weight ``w_valid``), their gradient terms over pairs of motion cells; plus the gradient
    term of the expected flow map with the paper's weights (its structure, background
    included).
    """
    import torch.nn.functional as F

    if "flow_given_motion" not in pred:
        raise InvalidArgumentError("a gated prediction needs 'flow_given_motion' beside 'motion'")
    m = valid.float() * cfg.w_valid  # (B, H, W)
    parts: dict[str, torch.Tensor] = {}
    p_motion = pred["motion"].float().clamp(1e-6, 1 - 1e-6)
    parts["motion"] = F.binary_cross_entropy(p_motion, valid.float())
    p, t = pred["flow_given_motion"].float(), target["flow"].float()
    hub = weighted_huber(p, t, m, beta=cfg.huber_beta)
    grad = gradient_loss(pred["flow"].float(), t, w)
    parts["flow_huber"], parts["flow_grad"] = hub, grad
    parts["flow"] = hub + cfg.lambda_grad * grad
    p = pred.get("entropy_given_motion", pred["entropy"]).float()
    t = target["entropy"].float()
    hub = weighted_huber(p, t, m, beta=cfg.huber_beta)
    grad = gradient_loss(p, t, m, pairs="min")
    parts["entropy_huber"], parts["entropy_grad"] = hub, grad
    parts["entropy"] = hub + cfg.lambda_grad * grad
    if "direction_logits" in pred:  # classification over the bins: cross-entropy, no gradient
        parts["direction_ce"] = direction_bin_loss(pred["direction_logits"].float(),
                                                   target["direction"].float(), m)
        parts["direction"] = parts["direction_ce"]
    else:
        p, t = pred["direction"].float(), target["direction"].float()
        angle = angle_loss(p, t, m)
        grad = gradient_loss(p, t, _check_direction(p, t, m), pairs="min")
        parts["direction_angle"], parts["direction_grad"] = angle, grad
        parts["direction"] = angle + cfg.lambda_grad * grad
    total = (cfg.motion_weight * parts["motion"] + cfg.flow_weight * parts["flow"]
             + cfg.entropy_weight * parts["entropy"] + cfg.direction_weight * parts["direction"])
    parts["total"] = total
    return total, {k: v.detach() for k, v in parts.items()}
