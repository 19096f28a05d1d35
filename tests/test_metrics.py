import math

import numpy as np
import pytest

from egomod.errors import InvalidArgumentError
from egomod.metrics import (
    METRIC_NAMES,
    direction_accuracy,
    direction_accuracy_all,
    direction_classes,
    direction_miou,
    ecr,
    evaluate_maps,
    format_metric,
    mae,
    mse,
    ssim,
    ssim_map,
)
from egomod.train import targets_from_histograms


def _dirs(angles_deg) -> np.ndarray:
    """(…, 2, H, W) float32 (cos, sin) from angles [deg] (…, H, W); NaN → (0, 0)."""
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    d = np.stack([np.cos(a), np.sin(a)], axis=-3)
    d[np.isnan(d)] = 0.0
    return d.astype(np.float32)


def _rotate(direction, deg) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    x, y = direction[:, 0], direction[:, 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=1).astype(np.float32)


def _hand_gt():
    """Two 12 × 12 samples; GT-valid cells with hand-chosen entropies and directions.

    Sample 0: 4 valid cells, entropies 0, 0.2, 0.5, 1/3 → 2 below the bar (1/3 is not below).
    Sample 1: 3 valid cells, entropies 0.1, 0.9, 0.3 → 2 below.
    """
    k, h, w = 2, 12, 12
    valid = np.zeros((k, h, w), bool)
    entropy = np.zeros((k, h, w), np.float32)
    ang = np.full((k, h, w), np.nan)
    cells = {0: [((2, 3), 0.0, 0), ((2, 4), 0.2, 45), ((5, 5), 0.5, 180), ((7, 1), 1 / 3, 315)],
             1: [((1, 1), 0.1, 90), ((3, 3), 0.9, 270), ((9, 9), 0.3, 135)]}
    for s, lst in cells.items():
        for (i, j), e, a in lst:
            valid[s, i, j] = True
            entropy[s, i, j] = e
            ang[s, i, j] = a
    rng = np.random.default_rng(0)
    flow = np.where(valid, rng.uniform(0.1, 1.0, (k, h, w)), 0.0).astype(np.float32)
    return {"flow": flow, "entropy": entropy, "direction": _dirs(ang), "valid": valid}


# ------------------------------------------------------------------ perfect and rotated
def test_perfect_prediction():
    gt = _hand_gt()
    m = evaluate_maps(gt, gt)
    assert set(m) == set(METRIC_NAMES)
    for q in ("flow", "entropy"):
        assert m[f"{q}_mse"] == 0.0 and m[f"{q}_mae"] == 0.0
        assert m[f"{q}_ssim"] == pytest.approx(1.0, abs=1e-12)
    assert m["dir_acc"] == 1.0 and m["dir_iou"] == 1.0
    # ECR of the GT itself: the share of GT-valid cells with low GT entropy, per sample:
    # (2/4 + 2/3) / 2
    assert m["ecr"] == pytest.approx((2 / 4 + 2 / 3) / 2)
    per = evaluate_maps(gt, gt, per_sample=True)
    np.testing.assert_allclose(per["ecr"], [0.5, 2 / 3])


def test_rotating_every_direction_by_90_degrees_is_always_wrong():
    gt = _hand_gt()
    pred = {**gt, "direction": _rotate(gt["direction"], 90)}
    m = evaluate_maps(pred, gt)
    assert m["dir_acc"] == 0.0
    assert m["dir_iou"] == 0.0
    assert m["ecr"] == 0.0
    assert m["flow_mse"] == 0.0  # the scalar maps are untouched


def test_ecr_45_degrees_is_within_and_46_is_not():
    gt = _hand_gt()
    perfect = evaluate_maps(gt, gt)["ecr"]
    m45 = evaluate_maps({**gt, "direction": _rotate(gt["direction"], 45)}, gt)
    assert m45["dir_acc"] == 0.0  # neighbouring bin
    assert m45["ecr"] == pytest.approx(perfect)  # ... but within 45° (inclusive)
    m46 = evaluate_maps({**gt, "direction": _rotate(gt["direction"], -46)}, gt)
    assert m46["ecr"] == 0.0


def test_ecr_on_targets_from_real_histograms():
    # cell (0,0): 3 east → e = 0; (0,1): 2 east + 1 north → e/log 8 = 0.306 < 1/3;
    # (0,2): one east, one west → e = log 2 = exactly 1/3 · log 8: not below the bar.
    hist = np.zeros((1, 1, 4, 8), np.uint16)
    hist[0, 0, 0, 0] = 3
    hist[0, 0, 1, [0, 2]] = [2, 1]
    hist[0, 0, 2, [0, 4]] = [1, 1]
    gt = targets_from_histograms(hist, flow_scale=3.0, bins=8)
    assert gt["entropy"][0, 0, 1] == pytest.approx(
        -(2 / 3 * math.log(2 / 3) + 1 / 3 * math.log(1 / 3)) / math.log(8), abs=1e-6)
    assert evaluate_maps(gt, gt)["ecr"] == pytest.approx(2 / 3)


def test_ecr_entropy_must_be_strictly_below_a_third():
    # one GT-valid cell per sample, predicted direction right; only the entropy differs:
    # exactly 1/3 (float64), the two-equal-bins entropy with the ε inside the log (a hair
    # below 1/3: still "on" the bar), and clearly below.
    e = np.array([1 / 3, -2 * 0.5 * math.log(0.5 + 1e-12) / math.log(8), 0.3333])
    assert e[1] < 1 / 3
    d = _dirs(np.zeros((3, 1, 1)))
    valid = np.ones((3, 1, 1), bool)
    hits = ecr(e.reshape(3, 1, 1), d, d, valid, per_sample=True)
    assert hits.tolist() == [0.0, 0.0, 1.0]


def test_no_predicted_direction_is_wrong_and_never_a_hit():
    gt = _hand_gt()
    pred = {**gt, "direction": np.zeros_like(gt["direction"]),
            "entropy": np.zeros_like(gt["entropy"])}
    m = evaluate_maps(pred, gt)
    assert m["dir_acc"] == 0.0 and m["dir_iou"] == 0.0 and m["ecr"] == 0.0


# ------------------------------------------------------------------ hand-computed values
P33 = np.array([[0.0, 0.5, 1.0], [0.2, 0.2, 0.2], [0.0, 0.0, 0.0]])
G33 = np.array([[0.0, 0.0, 0.5], [0.2, 0.4, 0.0], [0.0, 0.0, 1.0]])


def test_mse_mae_by_hand_on_3x3():
    # differences 0 .5 .5 / 0 -.2 .2 / 0 0 -1
    assert mse(P33, G33) == pytest.approx((0.25 + 0.25 + 0.04 + 0.04 + 1.0) / 9)
    assert mae(P33, G33) == pytest.approx((0.5 + 0.5 + 0.2 + 0.2 + 1.0) / 9)
    top = np.zeros((3, 3), bool)
    top[0] = True
    assert mse(P33, G33, mask=top) == pytest.approx(0.5 / 3)
    assert mae(P33, G33, mask=top) == pytest.approx(1.0 / 3)
    # scale multiplies the maps: MSE by scale², MAE by scale
    assert mse(P33, G33, scale=100) == pytest.approx(1e4 * 1.58 / 9)
    assert mae(P33, G33, scale=100) == pytest.approx(100 * 2.4 / 9)


def test_batches_are_averaged_per_sample_then_over_samples():
    # sample 0: 1 evaluated cell, right; sample 1: 10 cells, 5 right; sample 2: 5 cells, 1
    # right. Per-sample mean (1 + 0.5 + 0.2)/3, not the pooled 7/16 (nor the median 0.5).
    gt_ang = np.full((3, 4, 4), np.nan)
    gt_ang[0, 0, 0] = 0
    gt_ang[1].flat[:10] = 90
    gt_ang[2].flat[:5] = 270
    pred_ang = gt_ang.copy()
    pred_ang[1].flat[:5] = 180
    pred_ang[2].flat[:4] = 0
    valid = ~np.isnan(gt_ang)
    acc = direction_accuracy(_dirs(pred_ang), _dirs(gt_ang), valid)
    assert acc == pytest.approx(1.7 / 3)
    # a sample with no evaluated cell is skipped (NaN per sample)
    valid0 = valid.copy()
    valid0[0] = False
    per = direction_accuracy(_dirs(pred_ang), _dirs(gt_ang), valid0, per_sample=True)
    assert math.isnan(per[0]) and per[1:] == pytest.approx([0.5, 0.2])
    assert direction_accuracy(_dirs(pred_ang), _dirs(gt_ang), valid0) == pytest.approx(0.35)
    nothing = np.zeros_like(valid)
    assert math.isnan(direction_accuracy(_dirs(pred_ang), _dirs(gt_ang), nothing))


def test_miou_by_hand_on_2x2():
    # GT bins [[0, 0], [2, 4]]; prediction [[0, 2], [2, none]]
    gt = _dirs([[0, 0], [90, 180]])
    pred = _dirs([[0, 90], [90, np.nan]])
    valid = np.ones((2, 2), bool)
    # class 0: I = 1, U = 2; class 2: I = 1, U = |{(0,1), (1,0)}| = 2; class 4: I = 0, U = 1
    assert direction_miou(pred, gt, valid) == pytest.approx((0.5 + 0.5 + 0.0) / 3)
    assert direction_accuracy(pred, gt, valid) == pytest.approx(0.5)
    # a class only predicted counts too: GT [0, 0], prediction [0, 1] → (1/2 + 0) / 2
    g1, p1 = _dirs([[0, 0]]), _dirs([[0, 45]])
    assert direction_miou(p1, g1, np.ones((1, 2), bool)) == pytest.approx(0.25)
    # cells outside gt_valid do not count, even if the classes differ there
    v = np.array([[True, False], [True, False]])
    assert direction_miou(pred, gt, v) == pytest.approx(1.0)


def test_direction_classes():
    centres = np.arange(8) * 45.0
    cls = direction_classes(_dirs(centres[None, :]))  # float32 bin centres
    assert cls.tolist() == [[list(range(8))]]
    d = np.zeros((2, 1, 3))
    d[:, 0, 1] = [2.0, 2.0]  # not unit length: only the angle counts
    d[:, 0, 2] = [-1e-3, 0.0]
    assert direction_classes(d).tolist() == [[[-1, 1, 4]]]


# ------------------------------------------------------------------ local scope
def _random_pair(seed, shape=(2, 16, 16)):
    rng = np.random.default_rng(seed)
    valid = rng.random(shape) < 0.4

    def maps():
        return {"flow": np.where(valid, rng.random(shape), 0).astype(np.float32),
                "entropy": np.where(valid, rng.random(shape), 0).astype(np.float32),
                "direction": _dirs(np.where(valid, rng.integers(0, 8, shape) * 45.0, np.nan)),
                "valid": valid}

    return maps(), maps()


def test_values_outside_the_mask_do_not_change_local_metrics():
    pred, gt = _random_pair(1)
    mask = np.zeros((16, 16), bool)
    mask[:8] = True
    local = evaluate_maps(pred, gt, mask=mask)
    glob = evaluate_maps(pred, gt)
    rng = np.random.default_rng(2)
    p2, g2 = {k: v.copy() for k, v in pred.items()}, {k: v.copy() for k, v in gt.items()}
    for d in (p2, g2):
        d["flow"][:, 8:] = rng.random((2, 8, 16))
        d["entropy"][:, 8:] = rng.random((2, 8, 16))
        d["direction"][:, :, 8:] = _rotate(d["direction"], 135)[:, :, 8:]
    g2["valid"][:, 8:] = rng.random((2, 8, 16)) < 0.7
    local2 = evaluate_maps(p2, g2, mask=mask)
    glob2 = evaluate_maps(p2, g2)
    for name in ("flow_mse", "flow_mae", "entropy_mse", "entropy_mae", "dir_acc", "dir_iou",
                 "ecr"):
        assert local2[name] == pytest.approx(local[name], abs=1e-12), name
        assert glob2[name] != pytest.approx(glob[name], abs=1e-6), name
    # SSIM is computed on the full map (11 × 11 window, radius 5): cells within 5 rows of the
    # mask change the local value, cells further away do not.
    p3 = {k: v.copy() for k, v in pred.items()}
    p3["flow"][:, 13:] = 1.0 - p3["flow"][:, 13:]
    assert evaluate_maps(p3, gt, mask=mask)["flow_ssim"] == pytest.approx(local["flow_ssim"])
    p3["flow"][:, 8] = 1.0 - p3["flow"][:, 8]
    assert evaluate_maps(p3, gt, mask=mask)["flow_ssim"] != pytest.approx(local["flow_ssim"])
    s = ssim_map(pred["flow"], gt["flow"])
    assert local["flow_ssim"] == pytest.approx(np.mean([s[k][mask].mean() for k in range(2)]))


def test_a_per_sample_mask_is_used_per_sample():
    pred, gt = _random_pair(3)
    mask = np.zeros((2, 16, 16), bool)
    mask[0, :4] = True
    mask[1, :, :4] = True
    per = mse(pred["flow"], gt["flow"], mask=mask, per_sample=True)
    np.testing.assert_allclose(per, [mse(pred["flow"][0], gt["flow"][0], mask=mask[0]),
                                     mse(pred["flow"][1], gt["flow"][1], mask=mask[1])])


def test_ecr_is_not_available_where_the_method_predicts_nothing():
    gt = _hand_gt()
    fov = np.zeros((12, 12), bool)
    fov[:6] = True
    pred = {**gt, "predicted": fov}
    glob = evaluate_maps(pred, gt)
    assert math.isnan(glob["ecr"])
    assert not math.isnan(glob["dir_acc"])  # the other metrics are still computed
    local = evaluate_maps(pred, gt, mask=fov)
    # in view: sample 0 has cells (2,3) e=0, (2,4) e=.2, (5,5) e=.5 → 2/3; sample 1 has
    # (1,1) e=.1, (3,3) e=.9 → 1/2
    assert local["ecr"] == pytest.approx((2 / 3 + 1 / 2) / 2)
    assert np.isnan(ecr(gt["entropy"], gt["direction"], gt["direction"], gt["valid"],
                        predicted=fov, per_sample=True)).all()
    assert format_metric(glob["ecr"]) == "–" and format_metric(None) == "–"
    assert format_metric(local["ecr"]) == "0.58"


# ------------------------------------------------------------------ SSIM
def test_ssim_equals_scikit_image():
    metrics = pytest.importorskip(
        "skimage.metrics", reason="scikit-image (test-only cross-check) is not installed")
    rng = np.random.default_rng(4)
    gt = rng.random((3, 30, 25))
    pred = np.clip(gt + rng.normal(0, 0.2, gt.shape), 0, 1)
    pred[1] = rng.random((30, 25))  # unrelated
    pred[2, 10:20] = 0.0  # a structural hole
    ours = ssim_map(pred, gt)
    interior = np.zeros((30, 25), bool)
    interior[5:-5, 5:-5] = True  # scikit-image's mean ignores the window radius at the edges
    for k in range(3):
        mean, full = metrics.structural_similarity(
            pred[k], gt[k], gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
            data_range=1.0, full=True)
        np.testing.assert_allclose(ours[k], full, atol=1e-6, rtol=0)
        assert ssim(pred[k], gt[k], mask=interior) == pytest.approx(mean, abs=1e-6)
    assert ssim_map(pred[0], gt[0]).shape == (30, 25)


def test_ssim_is_one_only_for_equal_maps():
    rng = np.random.default_rng(5)
    gt = rng.random((20, 20))
    assert ssim(gt, gt) == pytest.approx(1.0, abs=1e-12)
    assert ssim(np.zeros((20, 20)), np.zeros((20, 20))) == pytest.approx(1.0, abs=1e-12)
    assert ssim(1 - gt, gt) < 0.0  # anti-correlated
    assert 0.0 < ssim(np.clip(gt + 0.1, 0, 1), gt) < 1.0


# ------------------------------------------------------------------ bad input
def test_bad_input_is_named():
    gt = _hand_gt()
    with pytest.raises(InvalidArgumentError, match="same shape"):
        mse(np.zeros((3, 3)), np.zeros((3, 4)))
    with pytest.raises(InvalidArgumentError, match="mask must be a boolean"):
        mse(P33, G33, mask=np.ones((3, 3), int))
    with pytest.raises(InvalidArgumentError, match=r"mask must have shape \(3, 3\)"):
        mae(P33, G33, mask=np.ones((2, 2), bool))
    with pytest.raises(InvalidArgumentError, match="NaN"):
        mse(np.full((3, 3), np.nan), G33)
    with pytest.raises(InvalidArgumentError, match="scale"):
        mse(P33, G33, scale=0)
    with pytest.raises(InvalidArgumentError, match=r"lacks key\(s\) \['valid'\]"):
        evaluate_maps(gt, {k: v for k, v in gt.items() if k != "valid"})
    with pytest.raises(InvalidArgumentError, match="direction must have shape"):
        direction_classes(np.zeros((3, 4, 4)))
    with pytest.raises(InvalidArgumentError, match="data_range"):
        ssim_map(P33, G33, data_range=-1)


def test_direction_accuracy_over_all_cells_by_hand():
    # 1 x 4 map: GT motion east in cells 0 and 1, none in 2 and 3
    gt_dir = _dirs([[0, 0, np.nan, np.nan]])
    gt_valid = np.array([[True, True, False, False]])
    # prediction: east (flow 0.5), north (flow 0.5), east with flow 0.01 (below 0.05: no
    # motion), east with flow 0.2 (motion where there is none)
    pred_dir = _dirs([[0, 90, 0, 0]])
    flow = np.array([[0.5, 0.5, 0.01, 0.2]])
    # cells: hit, wrong bin, both "no motion" (hit), motion vs none (miss) -> 2 / 4
    assert direction_accuracy_all(pred_dir, flow, gt_dir, gt_valid) == pytest.approx(0.5)
    # over motion cells only: 1 / 2
    assert direction_accuracy(pred_dir, gt_dir, gt_valid) == pytest.approx(0.5)
    # the local scope restricts the cells: cells 2 and 3 -> 1 / 2; cell 0 alone -> 1
    mask = np.array([[False, False, True, True]])
    assert direction_accuracy_all(pred_dir, flow, gt_dir, gt_valid, mask=mask) == 0.5
    mask = np.array([[True, False, False, False]])
    assert direction_accuracy_all(pred_dir, flow, gt_dir, gt_valid, mask=mask) == 1.0
    # an all-zero prediction is right exactly on the empty cells
    assert direction_accuracy_all(np.zeros_like(pred_dir), np.zeros_like(flow), gt_dir,
                                  gt_valid) == 0.5
    with pytest.raises(InvalidArgumentError, match="flow_threshold"):
        direction_accuracy_all(pred_dir, flow, gt_dir, gt_valid, flow_threshold=1.5)
