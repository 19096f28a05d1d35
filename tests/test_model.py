"""Tests of egomod.model: shapes, ranges, conditioning, configs and a tiny overfit run."""

from __future__ import annotations

import json
import time

import pytest
import torch

from egomod.errors import ConfigError, InvalidArgumentError
from egomod.grid import GridSpec
from egomod.losses import egomod_loss
from egomod.model import EgoMoD, ModelConfig, count_parameters, decoder_sizes


@pytest.fixture(autouse=True)
def _one_thread():
    """Run on one intra-op thread: on a shared 2-core machine, torch's 2 OpenMP threads
    competing with other processes made these tests ~30× slower (0.7 s → 21 s measured)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _inputs(cfg: ModelConfig, b: int = 2, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    tokens = torch.randn(b, cfg.num_tokens, cfg.token_dim, generator=g)  # (B, N, D)
    pose = torch.randn(b, 7, generator=g)  # (B, 7)
    return tokens, pose


def _model(cfg: ModelConfig, seed: int = 0) -> EgoMoD:
    torch.manual_seed(seed)
    return EgoMoD(cfg)


def _expected_parameters(cfg: ModelConfig) -> int:
    """The parameter count of EgoMoD written out layer by layer."""
    d, f, p = cfg.token_dim, cfg.ff_dim, cfg.proj_dim
    n = 7 * cfg.pose_hidden + cfg.pose_hidden  # Linear 7 → 128
    n += cfg.pose_hidden * cfg.pose_embed + cfg.pose_embed  # Linear 128 → 64
    n += 2 * cfg.pose_embed  # LayerNorm
    n += cfg.pose_embed * d + d  # pose token projection 64 → D
    n += cfg.num_tokens * d if cfg.pos_embed else 0  # positional embedding
    # Per layer: in_proj 3D² + 3D, out_proj D² + D, FF D·F + F + F·D + D, two LayerNorms 4D.
    n += cfg.layers * (4 * d * d + 4 * d + 2 * d * f + f + d + 4 * d)
    n += d * p + p  # Linear D → P
    sizes = decoder_sizes(cfg.token_grid, cfg.map_shape, len(cfg.decoder_channels))
    ch = [cfg.decoder_channels[min(s, len(cfg.decoder_channels) - 1)] for s in range(len(sizes))]
    c_in = p
    for c_out in ch:
        n += 9 * c_in * c_out + 2 * c_out  # conv3×3 without bias + GroupNorm
        c_in = c_out
    for k in (1, 1, 2):  # flow, entropy, direction heads: conv3×3 (bias) + conv1×1 (bias)
        n += 9 * c_in * c_in + c_in + c_in * k + k
    return n


# ---------------------------------------------------------------------- shapes and ranges
@pytest.mark.parametrize("map_shape", [(189, 89), (7, 5)])
def test_forward_shapes_and_ranges_cpu_preset(map_shape):
    cfg = ModelConfig.preset("cpu", map_shape=map_shape)
    model = _model(cfg)
    tokens, pose = _inputs(cfg, b=2)
    out = model(tokens, pose)
    h, w = map_shape
    assert set(out) == {"flow", "entropy", "direction"}
    assert out["flow"].shape == (2, h, w)
    assert out["entropy"].shape == (2, h, w)
    assert out["direction"].shape == (2, 2, h, w)
    for key in ("flow", "entropy"):
        assert out[key].min() >= 0.0 and out[key].max() <= 1.0
    assert out["direction"].min() >= -1.0 and out["direction"].max() <= 1.0
    assert all(torch.isfinite(v).all() for v in out.values())


def test_decoder_sizes():
    assert decoder_sizes(8, (189, 89), 3) == [(16, 16), (32, 32), (64, 64), (128, 89), (189, 89)]
    assert decoder_sizes(48, (189, 89), 3) == [(96, 89), (189, 89), (189, 89)]
    assert decoder_sizes(8, (7, 5), 1) == [(7, 5)]
    assert decoder_sizes(8, (16, 16), 1) == [(16, 16)]
    assert decoder_sizes(8, (17, 3), 2) == [(16, 3), (17, 3)]


def test_pose_token_is_dropped_before_the_decoder():
    cfg = ModelConfig.preset("cpu", map_shape=(12, 10))
    model = _model(cfg).eval()
    seen = {}
    model.proj.register_forward_hook(lambda m, args, out: seen.update(inp=args[0].shape))
    model.decoder[0].register_forward_hook(lambda m, args, out: seen.update(dec=args[0].shape))
    model(*_inputs(cfg, b=3))
    assert seen["inp"] == (3, cfg.num_tokens, cfg.token_dim)  # N = 64 patches, not 1 + N
    assert seen["dec"] == (3, cfg.proj_dim, cfg.token_grid, cfg.token_grid)


# ---------------------------------------------------------------------- conditioning
def test_pose_and_tokens_reach_the_output_in_eval_mode():
    cfg = ModelConfig.preset("cpu", map_shape=(12, 10))
    model = _model(cfg).eval()
    tokens, pose = _inputs(cfg, b=1)
    with torch.no_grad():
        base = model(tokens, pose)
        moved = pose.clone()
        moved[0, 0] += 1.0  # 1 m along x
        other_pose = model(tokens, moved)
        other_tokens = model(tokens + 0.5 * torch.randn_like(tokens), pose)
    for key in base:
        assert (base[key] - other_pose[key]).abs().max() > 1e-6, key
        assert (base[key] - other_tokens[key]).abs().max() > 1e-6, key


def test_eval_is_deterministic_and_train_mode_uses_dropout():
    cfg = ModelConfig.preset("cpu", map_shape=(12, 10))
    model = _model(cfg)
    tokens, pose = _inputs(cfg)
    model.eval()
    with torch.no_grad():
        a, b = model(tokens, pose), model(tokens, pose)
    for key in a:
        assert torch.equal(a[key], b[key])
    model.train()
    with torch.no_grad():
        c = model(tokens, pose)
    assert not torch.equal(a["flow"], c["flow"])  # dropout 0.2 is active in training


def test_patch_dropout_only_in_training():
    cfg = ModelConfig.preset("cpu", map_shape=(12, 10), patch_dropout=0.5)
    model = _model(cfg).eval()
    tokens, pose = _inputs(cfg)
    with torch.no_grad():
        assert torch.equal(model(tokens, pose)["flow"], model(tokens, pose)["flow"])


def test_pose_normalisation():
    grid = GridSpec(origin=(-3.0, 2.0), resolution=0.5, shape=(10, 20))  # x [-3, 7], y [2, 7]
    cfg = ModelConfig.preset("cpu", grid=grid)
    assert cfg.map_shape == (10, 20)
    assert cfg.pose_center == (2.0, 4.5)
    assert cfg.pose_scale == 5.0  # half the larger side (10 m)
    model = EgoMoD(cfg)
    pose = torch.tensor([[7.0, 2.0, 1.2, 0.0, 0.0, 0.6, 0.8]])
    expected = torch.tensor([[1.0, -0.5, 1.2, 0.0, 0.0, 0.6, 0.8]])  # z, quaternion unchanged
    torch.testing.assert_close(model.normalise_pose(pose), expected)


# ---------------------------------------------------------------------- sizes
def test_parameter_counts_match_the_layer_by_layer_formula():
    cfg = ModelConfig.preset("cpu", map_shape=(189, 89))
    assert count_parameters(_model(cfg)) == _expected_parameters(cfg)
    no_pos = ModelConfig.preset("cpu", map_shape=(189, 89), pos_embed=False)
    assert count_parameters(EgoMoD(no_pos)) == _expected_parameters(cfg) - 64 * 64


def test_paper_preset_instantiates_and_runs_on_a_tiny_map():
    cfg = ModelConfig.preset("paper", map_shape=(16, 12))
    assert (cfg.token_grid, cfg.token_dim, cfg.proj_dim) == (48, 1408, 256)
    assert (cfg.layers, cfg.heads, cfg.ff_dim, cfg.dropout) == (2, 8, 512, 0.2)
    assert (cfg.pose_hidden, cfg.pose_embed) == (128, 64)
    model = _model(cfg).eval()
    n = count_parameters(model)
    print(f"paper preset (16×12 map): {n:,} parameters")
    assert n == _expected_parameters(cfg)
    hospital = ModelConfig.preset("paper", map_shape=(189, 89))
    print(f"paper preset (189×89 map): {_expected_parameters(hospital):,} parameters")
    tokens, pose = _inputs(cfg, b=1)  # (1, 2304, 1408)
    t0 = time.perf_counter()
    with torch.inference_mode():
        out = model(tokens, pose)
    print(f"paper preset forward, B = 1, 2304 tokens: {time.perf_counter() - t0:.2f} s")
    assert out["flow"].shape == (1, 16, 12)
    assert out["direction"].shape == (1, 2, 16, 12)


# ---------------------------------------------------------------------- configs
def test_config_round_trip_through_json():
    cfg = ModelConfig.preset("cpu", map_shape=(189, 89), pose_center=(1.0, 2.0), pose_scale=20)
    again = ModelConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg
    assert isinstance(again.decoder_channels, tuple) and isinstance(again.map_shape, tuple)
    assert cfg.with_map_shape((7, 5)).map_shape == (7, 5)
    assert ModelConfig.preset("paper", map_shape=(4, 4)) == ModelConfig(map_shape=(4, 4))
    # A checkpoint (config + state dict) rebuilds the same network.
    model = _model(cfg).eval()
    rebuilt = EgoMoD(again)
    rebuilt.load_state_dict(model.state_dict())
    rebuilt.eval()
    tokens, pose = _inputs(cfg, b=1)
    with torch.no_grad():
        assert torch.equal(model(tokens, pose)["flow"], rebuilt(tokens, pose)["flow"])


def test_config_errors():
    with pytest.raises(ConfigError, match="unknown key.*layer_count"):
        ModelConfig.from_dict({"map_shape": [4, 4], "layer_count": 3})
    with pytest.raises(ConfigError, match=r"missing key\(s\) \['map_shape'\]"):
        ModelConfig.from_dict({"layers": 2})
    with pytest.raises(ConfigError, match="unknown model preset 'gpu'"):
        ModelConfig.preset("gpu", map_shape=(4, 4))
    with pytest.raises(ConfigError, match="needs map_shape"):
        ModelConfig.preset("cpu")
    with pytest.raises(ConfigError, match="unknown key.*hidden"):
        ModelConfig.preset("cpu", map_shape=(4, 4), hidden=3)
    with pytest.raises(ConfigError, match="divisible by heads"):
        ModelConfig.preset("cpu", map_shape=(4, 4), heads=7)
    with pytest.raises(ConfigError, match="map_shape.*\\(0, 4\\)"):
        ModelConfig(map_shape=(0, 4))
    with pytest.raises(ConfigError, match="dropout"):
        ModelConfig(map_shape=(4, 4), dropout=1.0)
    with pytest.raises(ConfigError, match="pose_scale"):
        ModelConfig(map_shape=(4, 4), pose_scale=0.0)
    with pytest.raises(ConfigError, match="disagrees"):
        ModelConfig.preset(
            "cpu", map_shape=(3, 3), grid=GridSpec(origin=(0, 0), resolution=1, shape=(4, 4))
        )


def test_wrong_input_shapes_are_named():
    cfg = ModelConfig.preset("cpu", map_shape=(12, 10))
    model = EgoMoD(cfg)
    tokens, pose = _inputs(cfg)
    with pytest.raises(InvalidArgumentError, match=r"\(B, 64, 64\).*\(2, 63, 64\)"):
        model(tokens[:, :63], pose)
    with pytest.raises(InvalidArgumentError, match=r"\(2, 64, 32\)"):
        model(tokens[..., :32], pose)
    with pytest.raises(InvalidArgumentError, match=r"\(B, 7\).*\(2, 6\)"):
        model(tokens, pose[:, :6])
    with pytest.raises(InvalidArgumentError, match="batch sizes"):
        model(tokens, pose[:1])
    with pytest.raises(InvalidArgumentError, match="floating point"):
        model(tokens.long(), pose)
    with pytest.raises(InvalidArgumentError, match="ModelConfig"):
        EgoMoD({"map_shape": (4, 4)})


# ---------------------------------------------------------------------- learning
def test_a_few_steps_overfit_one_tiny_batch():
    cfg = ModelConfig.preset("cpu", map_shape=(12, 10))
    model = _model(cfg, seed=0)
    tokens, pose = _inputs(cfg, b=2, seed=1)
    # A target with a moving corridor along +x in row band 4..6 (sample 0) and +y (sample 1).
    valid = torch.zeros(2, 12, 10, dtype=torch.bool)
    valid[0, 4:7, :] = True
    valid[1, :, 3:6] = True
    direction = torch.zeros(2, 2, 12, 10)
    direction[0, 0][valid[0]] = 1.0
    direction[1, 1][valid[1]] = 1.0
    target = {
        "flow": valid.float() * 0.8,
        "entropy": valid.float() * 0.2,
        "direction": direction,
        "valid": valid,
    }
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3, weight_decay=1e-4)
    losses = []
    for _ in range(40):
        total, _ = egomod_loss(model(tokens, pose), target)
        opt.zero_grad()
        total.backward()
        opt.step()
        losses.append(total.item())
    assert losses[-1] < 0.3 * losses[0], losses
