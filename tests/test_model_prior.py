"""EgoMoD on top of a prior, with the motion gate and the token skip (the world preset)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from egomod.errors import InvalidArgumentError
from egomod.losses import egomod_loss
from egomod.model import EgoMoD, ModelConfig
from egomod.train import TrainingData, fit_prior

SHAPE = (20, 12)


def world(**kw) -> EgoMoD:
    torch.manual_seed(0)
    return EgoMoD(ModelConfig.preset("world", map_shape=SHAPE, token_grid=4, **kw))


def prior_maps(rng, bins: int = 0):
    h, w = SHAPE
    ang = rng.uniform(-np.pi, np.pi, (h, w))
    if bins:  # a clear winner per cell: bin (i + j) % bins at 0.6, the rest share 0.4
        win = (np.arange(h)[:, None] + np.arange(w)[None]) % bins
        direction = np.full((bins, h, w), 0.4 / (bins - 1))
        np.put_along_axis(direction, win[None], 0.6, axis=0)
    else:
        direction = 0.8 * np.stack([np.cos(ang), np.sin(ang)])
    return {"flow": rng.uniform(0.1, 0.9, (h, w)), "entropy": rng.uniform(0.1, 0.9, (h, w)),
            "direction": direction, "motion": rng.uniform(0.05, 0.6, (h, w))}


@pytest.mark.parametrize("bins", [8, 0])
def test_an_untrained_prior_model_predicts_its_prior(bins):
    kw = {} if bins else {"direction_bins": 0, "global_maps": 0}
    m = world(**kw)
    p = prior_maps(np.random.default_rng(1), bins)
    m.set_prior(**p)
    m.eval()
    with torch.no_grad():
        out = m(torch.randn(3, 16, 16), torch.randn(3, 7))
    assert set(out) == {"flow", "entropy", "direction", "motion", "flow_given_motion",
                        "entropy_given_motion"} | ({"direction_logits"} if bins else set())
    # the heads and the site-wide maps start (almost) at zero: the output is the prior,
    # whatever the tokens; expected flow = P · flow
    np.testing.assert_allclose(out["motion"][0].numpy(), p["motion"], atol=0.02)
    np.testing.assert_allclose(out["flow_given_motion"][1].numpy(), p["flow"], atol=0.02)
    np.testing.assert_allclose(out["flow"][2].numpy(), p["motion"] * p["flow"], atol=0.02)
    np.testing.assert_allclose(out["entropy_given_motion"][0].numpy(), p["entropy"], atol=0.02)
    np.testing.assert_allclose(out["entropy"][0].numpy(), p["motion"] * p["entropy"], atol=0.02)
    if bins:  # the centre of the most likely bin
        a = p["direction"].argmax(axis=0) * (2 * np.pi / bins)
        expect = np.stack([np.cos(a), np.sin(a)])
    else:
        expect = p["direction"]
    np.testing.assert_allclose(out["direction"][0].numpy(), expect, atol=0.02)
    # the prior lives in the state dict: a checkpoint carries it
    m2 = world(**kw)
    m2.load_state_dict(m.state_dict())
    assert torch.equal(m2.prior_motion, m.prior_motion)
    assert torch.equal(m2.prior_direction, m.prior_direction)


def test_the_site_wide_maps_carry_one_token_to_the_whole_map():
    # one token far from a cell changes that cell only through the site-wide maps
    m = world()
    m.set_prior(**prior_maps(np.random.default_rng(4), 8))
    with torch.no_grad():
        m.global_bank.normal_()
    m.eval()
    tok = torch.zeros(2, 16, 16)
    tok[1, 0, 0] = 3.0  # a detection in the first token (a corner of the map)
    with torch.no_grad():
        out = m(tok, torch.zeros(2, 7) + torch.tensor([0, 0, 0, 0, 0, 0, 1.0]))
    far = (slice(SHAPE[0] - 3, None), slice(SHAPE[1] - 3, None))  # the opposite corner
    diff = (out["direction_logits"][1] - out["direction_logits"][0])[:, far[0], far[1]]
    with torch.no_grad():
        m.global_bank.zero_()
        out0 = m(tok, torch.zeros(2, 7) + torch.tensor([0, 0, 0, 0, 0, 0, 1.0]))
    diff0 = (out0["direction_logits"][1] - out0["direction_logits"][0])[:, far[0], far[1]]
    # without the maps the far corner hears of the token only through the near-zero heads
    assert diff.abs().max() > 1e-3 and diff.abs().max() > 100 * diff0.abs().max()


def test_direction_bin_loss_by_hand():
    from egomod.losses import direction_bin_loss

    logits = torch.zeros(1, 4, 1, 2)
    logits[0, 1, 0, 0] = 2.0  # cell 0 favours bin 1 (north)
    # (1, 2, 1, 2): the cos row, the sin row; cell 0 north (0, 1), cell 1 east (1, 0)
    target = torch.stack([torch.tensor([[0.0, 1.0]]), torch.tensor([[1.0, 0.0]])])[None]
    w = torch.tensor([[[5.0, 0.0]]])  # only cell 0 has motion (weight w_valid = 5)
    ce0 = -np.log(np.exp(2.0) / (np.exp(2.0) + 3))  # cell 0's GT bin: 1 (angle π/2, 4 bins)
    expect = 5.0 * ce0 / 2  # summed weighted CE over the B·H·W = 2 cells
    assert float(direction_bin_loss(logits, target, w)) == pytest.approx(expect, rel=1e-6)


def test_set_prior_checks_its_maps():
    m = world()
    p = prior_maps(np.random.default_rng(2), 8)
    with pytest.raises(InvalidArgumentError, match=r"direction must be finite with shape "
                       r"\(8, 20, 12\)"):
        m.set_prior(**prior_maps(np.random.default_rng(2)))  # (cos, sin) for a bins model
    with pytest.raises(InvalidArgumentError, match="needs the motion prior"):
        m.set_prior(**{k: v for k, v in p.items() if k != "motion"})
    with pytest.raises(InvalidArgumentError, match="flow must be finite with shape"):
        m.set_prior(**{**p, "flow": np.zeros((3, 3))})
    plain = EgoMoD(ModelConfig.preset("cpu", map_shape=SHAPE))
    with pytest.raises(InvalidArgumentError, match="has no prior"):
        plain.set_prior(**p)


def test_old_configs_keep_their_exact_dict():
    cfg = ModelConfig.preset("cpu", map_shape=SHAPE)
    d = cfg.to_dict()
    assert not {"embed_dim", "prior", "gate", "token_skip"} & set(d)  # first-release dicts
    assert ModelConfig.from_dict(d) == cfg
    w = ModelConfig.preset("world", map_shape=SHAPE)
    assert ModelConfig.from_dict(w.to_dict()) == w and w.width == 64


def test_the_gated_loss_reads_flow_given_motion_on_motion_cells_only():
    b, (h, w) = 2, SHAPE
    rng = np.random.default_rng(3)
    valid = torch.from_numpy(rng.random((b, h, w)) < 0.2)
    tgt = {"flow": torch.rand(b, h, w) * valid, "entropy": torch.rand(b, h, w) * valid,
           "direction": torch.rand(b, 2, h, w) * valid[:, None], "valid": valid}
    motion = torch.full((b, h, w), 0.3)
    cond = torch.rand(b, h, w)
    ent = torch.rand(b, h, w)
    pred = {"motion": motion, "flow_given_motion": cond, "flow": motion * cond,
            "entropy_given_motion": ent, "entropy": motion * ent,
            "direction": torch.rand(b, 2, h, w)}
    total, parts = egomod_loss(pred, tgt)
    # BCE of a constant 0.3 against the motion mask, by hand
    v = valid.float()
    bce = -(v * np.log(0.3) + (1 - v) * np.log(0.7)).mean()
    assert float(parts["motion"]) == pytest.approx(float(bce), rel=1e-5)
    # changing flow-given-motion where there is no motion leaves its Huber term alone
    pred2 = dict(pred, flow_given_motion=torch.where(valid, cond, cond + 0.5))
    _, parts2 = egomod_loss(pred2, tgt)
    assert float(parts2["flow_huber"]) == pytest.approx(float(parts["flow_huber"]))
    assert float(total) == pytest.approx(sum(float(parts[k]) for k in
                                             ("motion", "flow", "entropy", "direction")))
    # the entropy terms read the entropy given motion, not the expected entropy
    _, parts3 = egomod_loss(dict(pred, entropy=pred["entropy"] + 0.3), tgt)
    assert float(parts3["entropy"]) == pytest.approx(float(parts["entropy"]))


def test_fit_prior_by_hand():
    k, (h, w) = 4, (2, 3)
    valid = np.zeros((k, h, w), bool)
    valid[:2, 0, 0] = True  # cell (0, 0): motion in 2 of 4 samples
    flow = np.zeros((k, h, w), np.float32)
    flow[0, 0, 0], flow[1, 0, 0] = 0.2, 0.6
    direction = np.zeros((k, 2, h, w), np.float32)
    direction[0, :, 0, 0] = (1.0, 0.0)
    direction[1, :, 0, 0] = (0.0, 1.0)
    data = TrainingData(tokens=np.zeros((k, 1, 1), np.float32), poses=np.zeros((k, 7)),
                        flow=flow, entropy=flow.copy(), direction=direction, valid=valid,
                        fov=np.zeros((k, h, w), bool), scene=np.array(["s"] * k))
    p = fit_prior(data, np.arange(k), gated=True)
    assert p["motion"][0, 0] == pytest.approx(0.5) and p["motion"][1, 1] == 0.0
    assert p["flow"][0, 0] == pytest.approx(0.4)  # the mean over the two samples with motion
    assert p["flow"][1, 2] == pytest.approx(0.4)  # never moving: the motion cells' mean
    np.testing.assert_allclose(p["direction"][:, 0, 0], [0.5, 0.5])
    # over 4 bins: cell (0, 0) saw east once and north once, add-one smoothed -> 2/6 each
    pb = fit_prior(data, np.arange(k), gated=True, direction_bins=4)
    np.testing.assert_allclose(pb["direction"][:, 0, 0], [2 / 6, 2 / 6, 1 / 6, 1 / 6])
    np.testing.assert_allclose(pb["direction"][:, 1, 1], [0.25] * 4)  # never moving: uniform
    plain = fit_prior(data, np.arange(k), gated=False)
    assert plain["flow"][0, 0] == pytest.approx(0.2)  # Mean-MoD: (0.2 + 0.6) / 4
    # gated: motion x flow given motion is the Mean-MoD flow
    assert p["motion"][0, 0] * p["flow"][0, 0] == pytest.approx(plain["flow"][0, 0])


def test_the_token_skip_hands_each_cell_its_own_region():
    m = world()
    m.eval()
    tok = torch.zeros(1, 16, 16)
    tok2 = tok.clone()
    tok2[0, 0, :] = 5.0  # token (0, 0): the map's lowest-y, lowest-x region
    with torch.no_grad():
        a, b = m(tok, torch.zeros(1, 7)), m(tok2, torch.zeros(1, 7))
    diff = (a["flow"] - b["flow"]).abs()[0]
    assert diff[:5, :3].mean() > diff[-5:, -3:].mean()  # the change starts where its token is


def test_bad_world_options_are_one_line_config_errors():
    from egomod.errors import ConfigError

    with pytest.raises(ConfigError, match="direction_bins needs gate=True"):
        ModelConfig.preset("cpu", map_shape=SHAPE, direction_bins=8)
    with pytest.raises(ConfigError, match="direction_bins must be 0 or an integer >= 2"):
        ModelConfig.preset("world", map_shape=SHAPE, direction_bins=1)
    with pytest.raises(ConfigError, match="global_maps must be an integer >= 0"):
        ModelConfig.preset("world", map_shape=SHAPE, global_maps=-1)


# ---------------------------------------------------------------------- the scene head
def _east_west_scenes(rng, per_scene=5, shape=(2, 3)):
    """Six training and two validation scenes: every cell's flow goes east (bin 0 of 4) in
    the "e" scenes and west (bin 2) in the "w" scenes; token feature [0, 0] says which (+1 /
    −1, plus noise), every other feature is noise."""
    names = [f"{s}{i}" for i in range(4) for s in "ew"]  # e0 w0 e1 w1 ... (val: e3, w3)
    k = per_scene * len(names)
    scene = np.repeat(names, per_scene)
    east = np.char.startswith(scene.astype(str), "e")
    direction = np.zeros((k, 2) + shape, np.float32)
    direction[:, 0] = np.where(east, 1.0, -1.0)[:, None, None]
    tokens = rng.normal(0.0, 0.1, (k, 4, 3)).astype(np.float32)
    tokens[:, 0, 0] += np.where(east, 1.0, -1.0)
    data = TrainingData(tokens=tokens, poses=np.zeros((k, 7)), flow=np.ones((k,) + shape),
                        entropy=np.zeros((k,) + shape), direction=direction,
                        valid=np.ones((k,) + shape, bool), fov=np.ones((k,) + shape, bool),
                        scene=scene)
    is_val = np.isin(scene, ["e3", "w3"])
    return data, np.flatnonzero(~is_val), np.flatnonzero(is_val), east


def test_fit_scene_head_by_hand():
    from egomod.train import SCENE_HEAD_LAMBDAS, fit_scene_head, scene_direction_fields

    data, tr, va, east = _east_west_scenes(np.random.default_rng(0))
    fields, names = scene_direction_fields(data, tr, 4)
    assert names[:2] == ["e0", "w0"] and fields.shape == (6, 4 * 2 * 3)
    # an "e" scene: 5 of 5 samples in bin 0, add-one smoothed -> log(6/9) there, log(1/9) else
    np.testing.assert_allclose(fields[0].reshape(4, 2, 3)[:, 1, 2],
                               np.log([6 / 9, 1 / 9, 1 / 9, 1 / 9]))
    # 30 training clips: the default penalties (made for thousands) would shrink it to nothing
    head = fit_scene_head(data, tr, va, components=1, bins=4, lambdas=(0.1, 1e2, 1e4))
    # the scenes differ along one direction only: east minus west, ± half of it per scene
    assert head["info"]["explained"][0] == pytest.approx(1.0)
    comp = head["fields"][0]  # (4, 2, 3)
    half = np.log(6.0) / 2
    np.testing.assert_allclose(np.abs(comp[[0, 2]]), half, rtol=1e-6)
    np.testing.assert_allclose(comp[[1, 3]], 0.0, atol=1e-9)
    np.testing.assert_allclose(comp[0], -comp[2], rtol=1e-9)
    assert head["info"]["lambda"] == 0.1 and head["info"]["val_r2"][0] > 0.5
    assert fit_scene_head(data, tr, va, components=1, bins=4)["info"]["lambda"] \
        in SCENE_HEAD_LAMBDAS
    no_val = fit_scene_head(data, tr, va[:0], components=1, bins=4)["info"]
    assert no_val["lambda"] == 1e4 and no_val["val_r2"] == []
    # held-out clips: the head raises east over west exactly for the "e" scene's clips
    x = (data.tokens[va].reshape(len(va), -1) - head["mean"]) / head["scale"]
    z = x @ head["weights"][:, 0]
    lift = z * (comp[0, 0, 0] - comp[2, 0, 0])  # logit(east) - logit(west) it adds
    assert np.all((lift > 0) == east[va])
    # unit variance over the training clips (the decision, not the ridge's shrunk estimate)
    ztr = ((data.tokens[tr].reshape(len(tr), -1) - head["mean"]) / head["scale"]
           ) @ head["weights"]
    assert ztr.std() == pytest.approx(1.0, rel=1e-6)


def test_a_feature_the_training_clips_never_show_gets_no_weight():
    """A token channel that is 0 in every training clip (nobody ever seen there) must not
    move the head when a test clip lights it up: its ridge weight is exactly 0."""
    from egomod.train import fit_scene_head

    data, tr, va, _ = _east_west_scenes(np.random.default_rng(0))
    data.tokens[:, 3, 2] = 0.0
    head = fit_scene_head(data, tr, va, components=1, bins=4)
    assert np.all(head["weights"].reshape(4, 3, 1)[3, 2] == 0.0)


def test_fit_scene_head_refuses_what_it_cannot_fit():
    from egomod.errors import ConfigError
    from egomod.train import fit_scene_head

    data, tr, va, _ = _east_west_scenes(np.random.default_rng(0))
    with pytest.raises(ConfigError, match="scene_components = 6 needs at least 7 training "
                                          "scenes.*has 6"):
        fit_scene_head(data, tr, va, components=6, bins=4)
    wide = TrainingData(**{**data.__dict__,
                           "tokens": np.zeros((len(data), 2304, 8), np.float32)})
    with pytest.raises(ConfigError, match="18432 wide"):
        fit_scene_head(wide, tr, va, components=1, bins=4)


def test_the_scene_head_adds_its_fields_to_the_direction_logits():
    rng = np.random.default_rng(2)
    m = world(scene_components=2)
    m.set_prior(**prior_maps(rng, 8))
    m.eval()
    tok, pose = torch.randn(3, 16, 16), torch.zeros(3, 7)
    with torch.no_grad():
        before = m(tok, pose)["direction_logits"].numpy()  # zero weights: no effect yet
    nd, (h, w) = 16 * 16, SHAPE
    head = {"mean": rng.normal(size=nd), "scale": rng.uniform(0.5, 2.0, nd),
            "weights": rng.normal(size=(nd, 2)) / 16, "fields": rng.normal(size=(2, 8, h, w))}
    m.set_scene_head(**head)
    with torch.no_grad():
        after = m(tok, pose)["direction_logits"].numpy()
    z = ((tok.numpy().reshape(3, -1) - head["mean"]) / head["scale"]) @ head["weights"]
    np.testing.assert_allclose(after - before, np.einsum("bk,kchw->bchw", z, head["fields"]),
                               atol=1e-4)
    m2 = world(scene_components=2)  # the head lives in the state dict: a checkpoint carries it
    m2.load_state_dict(m.state_dict())
    m2.eval()
    with torch.no_grad():
        np.testing.assert_allclose(m2(tok, pose)["direction_logits"].numpy(), after)


def test_bad_scene_head_options_are_one_line_errors():
    from egomod.errors import ConfigError

    with pytest.raises(ConfigError, match="scene_components needs prior=True and direction_bins"):
        ModelConfig.preset("world", map_shape=SHAPE, direction_bins=0, global_maps=0,
                           scene_components=2)
    with pytest.raises(ConfigError, match="scene_components must be an integer >= 0"):
        ModelConfig.preset("world", map_shape=SHAPE, scene_components=-1)
    with pytest.raises(InvalidArgumentError, match="has no scene head"):
        world().set_scene_head(mean=0, scale=1, weights=0, fields=0)
    with pytest.raises(InvalidArgumentError, match=r"weights must be finite with shape \(256, 2\)"):
        world(scene_components=2).set_scene_head(mean=np.zeros(256), scale=np.ones(256),
                                                  weights=np.zeros((256, 3)),
                                                  fields=np.zeros((2, 8) + SHAPE))
    with pytest.raises(InvalidArgumentError, match="scale must be > 0"):
        world(scene_components=1).set_scene_head(mean=np.zeros(256), scale=np.zeros(256),
                                                  weights=np.zeros((256, 1)),
                                                  fields=np.zeros((1, 8) + SHAPE))
