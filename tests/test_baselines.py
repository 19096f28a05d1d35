import math

import numpy as np
import pytest

from egomod.baselines import LocalStefMap, MeanMoD, SceneRetrieval
from egomod.errors import InvalidArgumentError
from egomod.grid import GridSpec
from egomod.metrics import evaluate_maps
from egomod.sim.dataset import Dataset, DatasetConfig, generate
from egomod.train import targets_from_histograms

S = math.sqrt(0.5)


def _toy_targets():
    """Two samples on a 1 × 4 grid.

    cell 0: valid in both, 0° then 90°  → circular mean 45°;
    cell 1: valid in sample 0 only, 180° → 180°;
    cell 2: never valid                 → (0, 0);
    cell 3: 0° then 180°                → the directions cancel: (0, 0).
    """
    flow = np.array([[[0.5, 0.2, 0.0, 1.0]], [[0.1, 0.0, 0.0, 1.0]]], np.float32)
    entropy = np.array([[[0.0, 0.4, 0.0, 0.2]], [[0.6, 0.0, 0.0, 0.0]]], np.float32)
    valid = flow > 0
    direction = np.zeros((2, 2, 1, 4), np.float32)
    direction[0, :, 0, 0] = [1, 0]
    direction[1, :, 0, 0] = [0, 1]
    direction[0, :, 0, 1] = [-1, 0]
    direction[0, :, 0, 3] = [1, 0]
    direction[1, :, 0, 3] = [-1, 0]
    return {"flow": flow, "entropy": entropy, "direction": direction, "valid": valid}


# ------------------------------------------------------------------ Mean-MoD
def test_mean_mod_equals_the_hand_computed_mean():
    m = MeanMoD().fit(_toy_targets())
    assert m.n_samples == 2
    # arithmetic means over *all* samples (no motion counts as 0)
    np.testing.assert_allclose(m.flow, [[0.3, 0.1, 0.0, 1.0]], atol=1e-7)
    np.testing.assert_allclose(m.entropy, [[0.3, 0.2, 0.0, 0.1]], atol=1e-7)
    np.testing.assert_allclose(m.direction[:, 0, 0], [S, S], atol=1e-7)  # 0° and 90° → 45°
    np.testing.assert_allclose(m.direction[:, 0, 1], [-1, 0], atol=1e-7)
    assert m.direction[:, 0, 2].tolist() == [0.0, 0.0]
    assert m.direction[:, 0, 3].tolist() == [0.0, 0.0]
    np.testing.assert_allclose(m.resultant_length, [[S, 1.0, 0.0, 0.0]], atol=1e-7)


def test_mean_mod_predicts_the_same_maps_for_every_sample():
    m = MeanMoD().fit(_toy_targets())
    p = m.predict(3)
    assert p["flow"].shape == (3, 1, 4) and p["direction"].shape == (3, 2, 1, 4)
    assert p["flow"].dtype == np.float32
    for k in range(3):
        np.testing.assert_array_equal(p["flow"][k], m.flow.astype(np.float32))
        np.testing.assert_array_equal(p["direction"][k], m.direction.astype(np.float32))
    assert p["valid"][0].tolist() == [[True, True, False, True]]
    assert p["predicted"].all()
    one = m.predict()
    assert one["entropy"].shape == (1, 4)
    with pytest.raises(InvalidArgumentError, match="n must be"):
        m.predict(-1)
    with pytest.raises(InvalidArgumentError, match="before fit"):
        MeanMoD().predict(1)


def test_mean_mod_fit_in_parts_equals_fit_at_once():
    t = _toy_targets()
    rng = np.random.default_rng(0)
    more = {k: np.concatenate([v, v[::-1]]) for k, v in t.items()}
    more["flow"] = (more["flow"] * rng.random(more["flow"].shape)).astype(np.float32)
    whole = MeanMoD().fit(more)
    parts = MeanMoD().fit(iter([{k: v[:1] for k, v in more.items()},
                                {k: v[1:] for k, v in more.items()}]))
    for name in ("flow", "entropy", "direction", "resultant_length"):
        np.testing.assert_allclose(getattr(parts, name), getattr(whole, name), atol=1e-12)
    with pytest.raises(InvalidArgumentError, match="no training samples"):
        MeanMoD().fit([])
    with pytest.raises(InvalidArgumentError, match="shape"):
        MeanMoD().fit([t, {k: np.concatenate([v, v], axis=-1) for k, v in t.items()}])
    with pytest.raises(InvalidArgumentError, match=r"lacks key\(s\) \['valid'\]"):
        MeanMoD().fit({k: v for k, v in t.items() if k != "valid"})


# ------------------------------------------------------------------ Local-StefMap
G = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(4, 4))
FOV = np.zeros((4, 4), bool)
FOV[:, :2] = True  # x < 2 m is in view


def test_local_stefmap_sees_nothing_outside_its_field_of_view():
    base = LocalStefMap(G, flow_scale=2.0, count_scale=5.0)
    # every detection lies at x > 2 m (outside the view), in several cells and directions
    rows = np.array([[0.1, 2.5, 0.5, 0.0], [0.2, 3.5, 3.5, math.pi / 2],
                     [0.3, 2.1, 1.9, math.pi], [0.4, 3.9, 2.2, -1.0]])
    p = base.predict(rows, FOV)
    assert not p["flow"].any() and not p["entropy"].any() and not p["direction"].any()
    assert not p["valid"].any()
    np.testing.assert_array_equal(p["predicted"], FOV)
    assert p["flow"].shape == (4, 4) and p["direction"].shape == (2, 4, 4)


def test_local_stefmap_counts_detections_in_view():
    base = LocalStefMap(G, flow_scale=40.0, count_scale=5.0)
    rows = np.array([
        [0.0, 1.5, 1.5, 0.0], [0.1, 1.2, 1.1, 0.1], [0.2, 1.9, 1.8, -0.1],  # cell (1,1), east
        [0.3, 1.5, 1.5, math.pi / 2],                                      # cell (1,1), north
        [0.4, 0.5, 3.5, math.pi],                                          # cell (3,0), west
        [0.5, 3.5, 1.5, 0.0], [0.6, 3.5, 1.5, 0.0],                        # (1,3): out of view
        [0.7, np.nan, 1.5, 0.0], [0.8, 9.0, 1.5, 0.0],                     # dropped
    ])
    p = base.predict(rows, FOV)
    want_flow = np.zeros((4, 4))
    want_flow[1, 1] = 4 * 5 / 40  # count × count_scale / flow_scale
    want_flow[3, 0] = 1 * 5 / 40
    np.testing.assert_allclose(p["flow"], want_flow, atol=1e-7)
    e = -(0.75 * math.log(0.75) + 0.25 * math.log(0.25)) / math.log(8)
    assert p["entropy"][1, 1] == pytest.approx(e, abs=1e-6)
    assert p["entropy"][3, 0] == 0.0
    np.testing.assert_allclose(p["direction"][:, 1, 1], [1, 0], atol=1e-7)
    np.testing.assert_allclose(p["direction"][:, 3, 0], [-1, 0], atol=1e-7)
    assert p["valid"].sum() == 2
    # the flow saturates at 1 like the targets
    assert LocalStefMap(G, flow_scale=2.0, count_scale=5.0).predict(rows, FOV)["flow"][1, 1] == 1


def test_local_stefmap_batch_splits_by_offsets():
    base = LocalStefMap(G, flow_scale=1.0)
    ego = np.array([[0, 0.5, 0.5, 0.0], [0, 0.5, 0.5, 0.0], [0, 1.5, 2.5, math.pi]], np.float32)
    fov = np.stack([FOV, FOV, np.ones((4, 4), bool)])
    p = base.predict_batch(ego, np.array([0, 2, 2, 3]), fov)
    assert p["flow"].shape == (3, 4, 4) and p["direction"].shape == (3, 2, 4, 4)
    assert p["flow"][0, 0, 0] == 1.0 and p["flow"][0].sum() == 1.0
    assert not p["flow"][1].any()
    assert p["flow"][2, 2, 1] == 1.0 and p["flow"][2].sum() == 1.0
    np.testing.assert_array_equal(p["predicted"], fov)
    with pytest.raises(InvalidArgumentError, match="ego_offsets"):
        base.predict_batch(ego, np.array([0, 2, 3]), fov)
    with pytest.raises(InvalidArgumentError, match="fov must be a boolean"):
        base.predict(ego, FOV.astype(int))
    with pytest.raises(InvalidArgumentError, match="flow_scale"):
        LocalStefMap(G, flow_scale=0.0)


# ------------------------------------------------------------------ on a generated dataset
TINY = dict(site="office", scenes=("office_base", "office_sparse"), clips_per_scene=3,
            clip_stride_s=1.0, horizons_s=(3.0, 5.0), warmup_s=2.0,
            camera={"width_px": 16, "height_px": 16})


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("baselines") / "ds"
    generate(DatasetConfig(**TINY), out, progress=False)
    return Dataset(out)


def test_baselines_on_a_generated_dataset(tiny):
    T = 5.0
    key = tiny.config.horizon_key(T)
    scale = float(tiny.manifest["normalisation"]["flow_scale"]["5"])
    train = [s for s in tiny.scenes if s != tiny.test_scene]
    # Mean-MoD.fit_dataset uses the training scenes only, with the manifest's flow scale
    m = MeanMoD().fit_dataset(tiny, T)
    hist = np.concatenate([tiny.load_shard(s, [key])[key] for s in train])
    want = targets_from_histograms(hist, flow_scale=scale, bins=tiny.config.bins)
    np.testing.assert_allclose(m.flow, want["flow"].mean(axis=0), atol=1e-6)
    assert m.n_samples == len(hist)

    base = LocalStefMap.for_dataset(tiny, T)
    assert base.count_scale == pytest.approx(T / tiny.config.clip_duration_s)
    assert base.flow_scale == scale
    assert LocalStefMap.for_dataset(tiny, T, rescale=False).count_scale == 1.0
    sh = tiny.load_shard(tiny.test_scene, [key, "fov", "ego", "ego_offsets"])
    pred = base.predict_batch(sh["ego"], sh["ego_offsets"], sh["fov"])
    assert not pred["flow"][~sh["fov"]].any()
    gt = targets_from_histograms(sh[key], flow_scale=scale, bins=tiny.config.bins)
    glob = evaluate_maps(pred, gt)
    assert math.isnan(glob["ecr"])  # Local-StefMap has no global ECR ("–")
    local = evaluate_maps(pred, gt, mask=sh["fov"])
    assert all(not math.isnan(local[k]) for k in ("flow_mse", "flow_ssim"))
    assert not math.isnan(evaluate_maps(m.predict(len(gt["flow"])), gt)["ecr"])
    with pytest.raises(InvalidArgumentError, match="horizon_s"):
        LocalStefMap.for_dataset(tiny, 7.0)


# ------------------------------------------------------------------ scene retrieval
def _two_scenes():
    """A 1 × 2 grid (1 m cells): scene A saw 3 people walk east in cell 0, scene B 3 west."""
    grid = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(1, 2))
    h = np.zeros((2, 1, 2, 8))
    h[0, 0, 0, 0] = 3.0  # bin 0: east
    h[1, 0, 0, 4] = 3.0  # bin 4: west
    return h, grid


def test_scene_retrieval_posterior_by_hand():
    h, grid = _two_scenes()
    ret = SceneRetrieval(blur_m=0.0, tau=1.0, prior_weight=1.0).fit(h, grid)
    # cell 0's site distribution is half east, half west; a 1e-3 floor on every bin:
    # p_A(east) = (3 + 0.5 + 0.001) / (3 + 1 + 0.008), p_B(east) = (0.5 + 0.001) / 4.008
    pa, pb = 3.501 / 4.008, 0.501 / 4.008
    east = [[0.0, 0.5, 0.5, 0.0]]  # (t, x, y, alpha): in cell 0, heading east
    np.testing.assert_allclose(ret.posterior(east), [pa / (pa + pb), pb / (pa + pb)])
    two = [[0.0, 0.5, 0.5, 0.0], [0.2, 0.5, 0.5, 0.1]]
    np.testing.assert_allclose(ret.posterior(two), [pa**2 / (pa**2 + pb**2),
                                                    pb**2 / (pa**2 + pb**2)])
    hist = ret.predict_histograms(east)
    np.testing.assert_allclose(hist[0, 0, [0, 4]], [3 * pa / (pa + pb), 3 * pb / (pa + pb)])
    # a west walker reads scene B; no detections, one off the grid, or tau 0: no preference
    assert ret.posterior([[0.0, 0.5, 0.5, np.pi]])[1] == pytest.approx(pa / (pa + pb))
    for rows in (np.zeros((0, 4)), [[0.0, 5.0, 0.5, 0.0]]):
        np.testing.assert_allclose(ret.posterior(rows), [0.5, 0.5])
    flat = SceneRetrieval(blur_m=0.0, tau=0.0).fit(h, grid)
    np.testing.assert_allclose(flat.posterior(east), [0.5, 0.5])
    half = SceneRetrieval(blur_m=0.0, tau=0.5).fit(h, grid)
    np.testing.assert_allclose(half.posterior(east)[0], pa**0.5 / (pa**0.5 + pb**0.5))
    mod = ret.predict_mod([[0.0, 0.5, 0.5, np.pi]])
    assert mod.valid[0, 0] and not mod.valid[0, 1]
    assert math.atan2(mod.direction[0, 0, 1], mod.direction[0, 0, 0]) == pytest.approx(math.pi)


def test_scene_retrieval_refuses_bad_input():
    h, grid = _two_scenes()
    with pytest.raises(InvalidArgumentError, match="before fit"):
        SceneRetrieval().posterior(np.zeros((0, 4)))
    with pytest.raises(InvalidArgumentError, match="blur_m"):
        SceneRetrieval(blur_m=-1.0)
    with pytest.raises(InvalidArgumentError, match="prior_weight"):
        SceneRetrieval(prior_weight=0.0)
    with pytest.raises(InvalidArgumentError, match=r"\(S >= 1, 1, 2, B >= 2\)"):
        SceneRetrieval().fit(h[:, :, :1], grid)
    with pytest.raises(InvalidArgumentError, match="finite and >= 0"):
        SceneRetrieval().fit(-h, grid)
    ret = SceneRetrieval().fit(h, grid)
    with pytest.raises(InvalidArgumentError, match=r"\(N, 4\)"):
        ret.posterior([[0.5, 0.5, 0.0]])


def test_scene_retrieval_on_a_generated_dataset(tiny):
    T = 5.0
    key = tiny.config.horizon_key(T)
    train = tiny.splits["train"]
    ret = SceneRetrieval().fit_dataset(tiny, T)
    assert ret.histograms.shape == (len(train), *tiny.grid().shape, tiny.config.bins)
    np.testing.assert_allclose(ret.histograms[0], tiny.load_shard(train[0], [key])[key].mean(0))
    sh = tiny.load_shard(tiny.test_scene, ["ego", "ego_offsets"])
    w = ret.posterior(sh["ego"][sh["ego_offsets"][0]:sh["ego_offsets"][1]])
    assert w.shape == (len(train),) and w.sum() == pytest.approx(1.0) and np.all(w >= 0)
    mod = ret.predict_mod(sh["ego"])
    assert mod.grid.shape == tiny.grid().shape and mod.metadata["scenes"] == len(train)
