"""Tests of egomod.losses: hand-computed values on 3×3 maps (paper §III-C, Table III)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from egomod.errors import ConfigError, InvalidArgumentError
from egomod.losses import (
    LossConfig,
    angle_loss,
    direction_loss,
    egomod_loss,
    gradient_loss,
    smooth_huber,
    weight_map,
    weighted_huber,
)

W_VALID, W_BG, BETA = 5.0, 0.95, 0.1


def _valid_center() -> torch.Tensor:
    """A 3×3 map whose only cell with motion is the centre (1, 1)."""
    v = torch.zeros(3, 3, dtype=torch.bool)
    v[1, 1] = True
    return v


# ---------------------------------------------------------------------- config
def test_loss_config_defaults_are_table_iii():
    c = LossConfig()
    assert (c.w_valid, c.w_bg, c.huber_beta, c.lambda_grad) == (5.0, 0.95, 0.1, 1.0)
    assert (c.flow_weight, c.entropy_weight, c.direction_weight) == (1.0, 1.0, 1.0)


def test_loss_config_round_trip_and_errors():
    c = LossConfig(w_valid=3, lambda_grad=0.5)
    assert LossConfig.from_dict(c.to_dict()) == c
    with pytest.raises(ConfigError, match="unknown key.*w_vaild"):
        LossConfig.from_dict({"w_vaild": 5.0})
    with pytest.raises(ConfigError, match="huber_beta"):
        LossConfig(huber_beta=0.0)
    with pytest.raises(ConfigError, match="w_bg"):
        LossConfig(w_bg=-1.0)
    with pytest.raises(ConfigError, match="lambda_grad"):
        LossConfig(lambda_grad=float("nan"))


# ---------------------------------------------------------------------- weight map
def test_weight_map_values():
    w = weight_map(_valid_center())
    expected = torch.full((3, 3), 0.95)
    expected[1, 1] = 5.0
    assert w.dtype == torch.float32
    torch.testing.assert_close(w, expected)
    w = weight_map(_valid_center().float(), w_valid=2.0, w_bg=0.5)  # 0/1 floats accepted
    assert w[1, 1] == 2.0 and w[0, 0] == 0.5
    with pytest.raises(InvalidArgumentError, match="boolean"):
        weight_map(torch.full((3, 3), 0.5))


# ---------------------------------------------------------------------- Huber
def test_smooth_huber_branches_by_hand():
    d = torch.tensor([0.05, -0.05, 0.3, -0.3, 0.1])
    expected = torch.tensor(
        [
            0.5 * 0.05**2,  # |d| = 0.05 <= β: quadratic
            0.5 * 0.05**2,
            0.1 * 0.3 - 0.5 * 0.1**2,  # |d| = 0.3 > β: β|d| − ½β² = 0.025
            0.1 * 0.3 - 0.5 * 0.1**2,
            0.5 * 0.1**2,  # |d| = β: both branches give ½β² = 0.005
        ]
    )
    torch.testing.assert_close(smooth_huber(d, BETA), expected)
    # The paper's formula is torch's huber_loss(delta=β), not smooth_l1_loss(beta=β) (÷ β).
    torch.testing.assert_close(
        smooth_huber(d, BETA), F.huber_loss(d, torch.zeros(5), reduction="none", delta=BETA)
    )
    sl1 = F.smooth_l1_loss(d, torch.zeros(5), reduction="none", beta=BETA)
    torch.testing.assert_close(sl1 * BETA, expected)
    with pytest.raises(InvalidArgumentError, match="beta"):
        smooth_huber(d, 0.0)


def test_weighted_huber_3x3_by_hand():
    # Centre (valid, w 5.0) is off by 0.05; corner (0, 2) (background, w 0.95) by 0.3.
    target = torch.zeros(3, 3)
    target[1, 1] = 0.55
    target[0, 2] = 0.3
    pred = torch.zeros(3, 3)
    pred[1, 1] = 0.50
    w = weight_map(_valid_center())
    expected = (5.0 * (0.5 * 0.05**2) + 0.95 * (0.1 * 0.3 - 0.5 * 0.1**2)) / 9  # = 0.03 / 9
    got = weighted_huber(pred, target, w, beta=BETA)
    assert got.shape == ()
    assert got.item() == pytest.approx(expected, rel=1e-5)
    assert expected == pytest.approx(0.03 / 9)
    # A batch of two copies averages to the same value.
    got2 = weighted_huber(pred.expand(2, 3, 3), target.expand(2, 3, 3), w.expand(2, 3, 3))
    assert got2.item() == pytest.approx(expected, rel=1e-5)


def test_weighted_huber_shape_mismatch():
    with pytest.raises(InvalidArgumentError, match=r"\(3, 3\).*\(3, 4\)"):
        weighted_huber(torch.zeros(3, 3), torch.zeros(3, 4), torch.ones(3, 3))


# ---------------------------------------------------------------------- gradient loss
def test_gradient_loss_single_difference():
    # A 1×2 map has exactly one difference, ∇x between columns 0 and 1.
    pred = torch.tensor([[0.0, 0.0]])
    target = torch.tensor([[0.0, 0.1]])
    w = torch.tensor([[0.95, 5.0]])
    # (max(0.95, 5.0) · 0.1²) / |M| = 5 · 0.01 / 2
    assert gradient_loss(pred, target, w).item() == pytest.approx(5.0 * 0.01 / 2)


def test_gradient_loss_centre_error_3x3_by_hand():
    # Error 0.2 at the valid centre: four differences touch it (two ∇x, two ∇y), each
    # (±0.2)² = 0.04, each weighted max(w_bg, w_valid) = 5.0; the other 8 differences are 0.
    target = torch.zeros(3, 3)
    target[1, 1] = 0.2
    pred = torch.zeros(3, 3)
    w = weight_map(_valid_center())
    expected = 4 * 5.0 * 0.2**2 / 9
    assert gradient_loss(pred, target, w).item() == pytest.approx(expected, rel=1e-5)


def test_gradient_loss_corner_and_row_conventions():
    w = weight_map(_valid_center())  # corners and edges are background (0.95)
    # Error 0.3 at the last cell (2, 2): it has no forward difference of its own; it appears in
    # ∇x[2, 1] and ∇y[1, 2] only.
    target = torch.zeros(3, 3)
    target[2, 2] = 0.3
    expected = 2 * 0.95 * 0.3**2 / 9
    assert gradient_loss(torch.zeros(3, 3), target, w).item() == pytest.approx(expected, rel=1e-5)
    # Error 0.1 on the whole top row (i = 2, highest y): no ∇x changes; the three ∇y between
    # rows 1 and 2 do, weighted max(w[1, j], w[2, j]) = (0.95, 5.0, 0.95).
    target = torch.zeros(3, 3)
    target[2, :] = 0.1
    expected = (0.95 + 5.0 + 0.95) * 0.1**2 / 9
    assert gradient_loss(torch.zeros(3, 3), target, w).item() == pytest.approx(expected, rel=1e-5)
    # A constant offset has no gradient error.
    assert gradient_loss(torch.zeros(3, 3), torch.full((3, 3), 0.7), w).item() == 0.0


# ---------------------------------------------------------------------- direction
def test_direction_losses_3x3_by_hand():
    # Valid centre: target (1, 0) (0 rad), predicted (0, 1) (90°): ½[(1−0)² + (0−1)²] = 1 =
    # 1 − cos 90°. Background cell (0, 0): target (0, 0), predicted (0.3, −0.4): ½(0.09 + 0.16).
    target = torch.zeros(1, 2, 3, 3)
    target[0, 0, 1, 1] = 1.0
    pred = torch.zeros(1, 2, 3, 3)
    pred[0, 1, 1, 1] = 1.0
    pred[0, :, 0, 0] = torch.tensor([0.3, -0.4])
    w = weight_map(_valid_center()).unsqueeze(0)  # (1, 3, 3)
    expected_angle = (5.0 * 1.0 + 0.95 * 0.5 * (0.3**2 + 0.4**2)) / 9
    assert angle_loss(pred, target, w).item() == pytest.approx(expected_angle, rel=1e-5)
    # Gradient term, the mean of the two components' gradient losses. Each channel has error
    # ∓1 at the centre → 4 differences of 1², weight 5; and an error at the background corner
    # (0, 0) (cos −0.3, sin +0.4) → ∇x[0, 0] and ∇y[0, 0], weight 0.95 (none touch the centre).
    cos_grad = (4 * 5.0 * 1.0**2 + 2 * 0.95 * 0.3**2) / 9
    sin_grad = (4 * 5.0 * 1.0**2 + 2 * 0.95 * 0.4**2) / 9
    assert gradient_loss(pred[0, 0], target[0, 0], w[0]).item() == pytest.approx(cos_grad)
    assert gradient_loss(pred[0, 1], target[0, 1], w[0]).item() == pytest.approx(sin_grad)
    expected_grad = 0.5 * (cos_grad + sin_grad)
    got = direction_loss(pred, target, w, lambda_grad=0.5)
    assert got.item() == pytest.approx(expected_angle + 0.5 * expected_grad, rel=1e-5)


def test_direction_shape_errors():
    with pytest.raises(InvalidArgumentError, match=r"\(B, 2, H, W\)"):
        angle_loss(torch.zeros(1, 3, 3, 2), torch.zeros(1, 3, 3, 2), torch.ones(1, 3, 3))
    with pytest.raises(InvalidArgumentError, match="weight map"):
        angle_loss(torch.zeros(1, 2, 3, 3), torch.zeros(1, 2, 3, 3), torch.ones(3, 3))


# ---------------------------------------------------------------------- total
def _batch(b: int = 2, h: int = 3, w: int = 3, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    valid = torch.rand(b, h, w, generator=g) > 0.5
    ang = torch.rand(b, h, w, generator=g) * 6.28
    direction = torch.stack([ang.cos(), ang.sin()], dim=1) * valid.unsqueeze(1)
    target = {
        "flow": torch.rand(b, h, w, generator=g) * valid,
        "entropy": torch.rand(b, h, w, generator=g) * valid,
        "direction": direction,
        "valid": valid,
    }
    pred = {
        "flow": torch.rand(b, h, w, generator=g),
        "entropy": torch.rand(b, h, w, generator=g),
        "direction": torch.rand(b, 2, h, w, generator=g) * 2 - 1,
    }
    return pred, target


def test_egomod_loss_zero_for_perfect_prediction():
    _, target = _batch()
    pred = {k: target[k].clone() for k in ("flow", "entropy", "direction")}
    total, parts = egomod_loss(pred, target)
    assert total.item() == 0.0
    assert all(v.item() == 0.0 for v in parts.values())


def test_egomod_loss_is_the_weighted_sum_of_its_parts():
    pred, target = _batch()
    cfg = LossConfig(lambda_grad=0.5, flow_weight=2.0, entropy_weight=0.5, direction_weight=3.0)
    total, parts = egomod_loss(pred, target, cfg)
    w = weight_map(target["valid"])
    flow = weighted_huber(pred["flow"], target["flow"], w) + 0.5 * gradient_loss(
        pred["flow"], target["flow"], w
    )
    ent = weighted_huber(pred["entropy"], target["entropy"], w) + 0.5 * gradient_loss(
        pred["entropy"], target["entropy"], w
    )
    dirl = direction_loss(pred["direction"], target["direction"], w, lambda_grad=0.5)
    torch.testing.assert_close(parts["flow"], flow)
    torch.testing.assert_close(parts["entropy"], ent)
    torch.testing.assert_close(parts["direction"], dirl)
    torch.testing.assert_close(total, 2.0 * flow + 0.5 * ent + 3.0 * dirl)
    torch.testing.assert_close(parts["total"], total)
    torch.testing.assert_close(
        parts["direction"], parts["direction_angle"] + 0.5 * parts["direction_grad"]
    )
    assert not any(v.requires_grad for v in parts.values())


def test_egomod_loss_decreases_along_minus_gradient():
    pred, target = _batch(b=2, h=4, w=5, seed=1)
    leaves = {k: v.clone().requires_grad_(True) for k, v in pred.items()}
    total, _ = egomod_loss(leaves, target)
    total.backward()
    with torch.no_grad():
        stepped = {k: v - 0.5 * v.grad for k, v in leaves.items()}  # one SGD step, lr 0.5
    total2, _ = egomod_loss(stepped, target)
    assert total2.item() < total.item()


def test_egomod_loss_input_errors():
    pred, target = _batch()
    with pytest.raises(InvalidArgumentError, match="lacks key.*valid"):
        egomod_loss(pred, {k: v for k, v in target.items() if k != "valid"})
    bad = dict(pred, flow=torch.zeros(2, 3, 4))
    with pytest.raises(InvalidArgumentError, match=r"pred\['flow'\].*\(2, 3, 4\)"):
        egomod_loss(bad, target)
    bad = dict(target, direction=target["direction"].permute(0, 2, 3, 1))  # (B, H, W, 2)
    with pytest.raises(InvalidArgumentError, match=r"\(B, 2, H, W\)"):
        egomod_loss(pred, bad)
    with pytest.raises(InvalidArgumentError, match="LossConfig"):
        egomod_loss(pred, target, {"w_valid": 5.0})
