"""Tests of egomod.encoders: the interface, flowstats, the V-JEPA 2 adapter, the feature cache."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest

from egomod.encoders import (
    FLOWSTATS_CHANNELS,
    FlowStatsConfig,
    FlowStatsEncoder,
    cache_key,
    encode_dataset,
    encoder_from_config,
    features_dir,
    load_features,
    make_encoder,
    tokens_to_grid,
)
from egomod.errors import CheckpointError, ConfigError, DatasetError, InvalidArgumentError
from egomod.io import atomic_write

CH = {name: i for i, (name, _) in enumerate(FLOWSTATS_CHANNELS)}
MOTION = slice(0, 22)  # channels 0-21 are motion cues
CTX_MOTION = slice(31, 53)


def moving_square(direction=(1, 0), *, size=128, side=32, step=12, frames=8, row=48, col=8,
                  moving=None):
    """A bright square on a dark background moving ``step`` px per frame along ``direction``.

    ``moving`` (a boolean per frame interval) freezes it where False.
    """
    clip = np.full((frames, size, size, 3), 60, np.uint8)
    moving = np.ones(frames - 1, bool) if moving is None else np.asarray(moving)
    pos = np.concatenate([[0], np.cumsum(moving)]) * step
    for t in range(frames):
        r = row + direction[1] * pos[t]
        c = col + direction[0] * pos[t]
        clip[t, r:r + side, c:c + side] = 230
    return clip


@pytest.fixture(scope="module")
def flowstats():
    return make_encoder("flowstats")


# ---------------------------------------------------------------------- flowstats
def test_flowstats_shapes_and_dtype(flowstats):
    rng = np.random.default_rng(0)
    clips = rng.integers(0, 256, (3, 8, 128, 128, 3), dtype=np.uint8)
    assert (flowstats.grid, flowstats.dim, flowstats.frames, flowstats.tokens) == (8, 64, 8, 64)
    one = flowstats.encode(clips[0])
    assert one.shape == (64, 64) and one.dtype == np.float32
    batch = flowstats.encode_batch(clips)
    assert batch.shape == (3, 64, 64) and batch.dtype == np.float32
    np.testing.assert_array_equal(batch[0], one)
    assert np.isfinite(batch).all()
    # Any frame size (resized to the working size), and an empty batch.
    assert flowstats.encode(clips[0, :, :48, :80]).shape == (64, 64)
    assert flowstats.encode_batch(clips[:0]).shape == (0, 64, 64)
    small = make_encoder("flowstats", grid=4, work_size=32)
    assert small.encode(clips[0]).shape == (16, 64)


def test_flowstats_deterministic(flowstats):
    clip = moving_square()
    a = flowstats.encode(clip)
    b = make_encoder("flowstats").encode(clip.copy())
    np.testing.assert_array_equal(a, b)


def test_motion_channels_follow_a_square_moving_right(flowstats):
    # 32-px square on rows 48-80 (patch rows 3-4 at 16 px per patch), moving 12 px/frame
    # (6 px/frame at the 64-px working size) from column 8 to 124.
    f = flowstats.encode(moving_square((1, 0))).reshape(8, 8, 64)
    dx, dy = f[..., CH["dx"]], f[..., CH["dy"]]
    assert (dx[3:5] > 0.3).all()  # every patch the square crosses moves right
    assert np.abs(dx[[0, 1, 7]]).max() < 1e-3  # far rows: nothing moves
    assert np.abs(dy).max() < 0.25 * dx.max()
    # The residual (camera-compensated) flow sees it too (the square is a small part of the
    # frame, so the median flow is 0), and its direction histogram puts it in bin 0 (right).
    np.testing.assert_allclose(f[..., CH["rdx"]], dx, atol=1e-6)
    hist = f[3:5, :, CH["rhist_0"]:CH["rhist_0"] + 8]  # (2, 8, 8)
    assert (hist.argmax(-1) == 0).all()
    assert (f[3:5, :, CH["moving"]] > 0).all() and (f[[0, 1, 7], :, CH["moving"]] == 0).all()

    left = flowstats.encode(moving_square((-1, 0), col=96)).reshape(8, 8, 64)
    assert (left[3:5, 1:7, CH["dx"]] < -0.3).all()
    down = flowstats.encode(moving_square((0, 1), row=8, col=48)).reshape(8, 8, 64)
    assert (down[1:7, 3:5, CH["dy"]] > 0.3).all()  # + = downwards (image rows)
    assert (down[1:7, 3:5, CH["rhist_2"]] > down[1:7, 3:5, CH["rhist_6"]]).all()


def test_halves_see_when_the_motion_happens(flowstats):
    late = moving_square(moving=[0, 0, 0, 0, 1, 1, 1], step=16, col=40)
    f = flowstats.encode(late).reshape(8, 8, 64)
    first, second = f[3:5, :, CH["dx_first"]], f[3:5, :, CH["dx_second"]]
    assert np.abs(first).max() < 1e-3  # fields 0-3: still
    assert second.max() > 0.5


def test_static_clip_has_no_motion(flowstats):
    clip = np.full((8, 128, 128, 3), 60, np.uint8)
    clip[:, 40:70, 30:60] = (200, 40, 40)
    f = flowstats.encode(clip)
    np.testing.assert_array_equal(f[:, MOTION], 0.0)
    np.testing.assert_array_equal(f[:, CTX_MOTION], 0.0)


def test_appearance_channels_hand_computed(flowstats):
    red = np.zeros((8, 64, 64, 3), np.uint8)
    red[..., 0] = 255
    f = flowstats.encode(red)
    c = FlowStatsConfig()
    np.testing.assert_allclose(f[:, CH["r_last"]], (1 - c.colour_mean) / c.colour_scale)
    np.testing.assert_allclose(f[:, CH["g_clip"]], (0 - c.colour_mean) / c.colour_scale)
    np.testing.assert_allclose(f[:, CH["saturation"]], 1 / c.saturation_scale)
    np.testing.assert_allclose(f[:, CH["grey_std"]], 0.0, atol=1e-6)
    np.testing.assert_allclose(f[:, CH["edges"]], 0.0, atol=1e-6)
    # Positional channels: patch centres in [-1, 1], row-major, row 0 at the top.
    uv = f[:, CH["u"]:CH["v"] + 1].reshape(8, 8, 2)
    np.testing.assert_allclose(uv[0, 0], [-7 / 8, -7 / 8])
    np.testing.assert_allclose(uv[0, 7], [7 / 8, -7 / 8])
    np.testing.assert_allclose(uv[7, 0], [-7 / 8, 7 / 8])


def test_context_channels_are_neighbourhood_means(flowstats):
    rng = np.random.default_rng(1)
    f = flowstats.encode(rng.integers(0, 256, (8, 64, 64, 3), dtype=np.uint8)).reshape(8, 8, 64)
    fine, ctx = f[..., :31], f[..., 31:62]
    np.testing.assert_allclose(ctx[0, 0], fine[:2, :2].mean((0, 1)), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ctx[4, 5], fine[3:6, 4:7].mean((0, 1)), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ctx[7, 3], fine[6:8, 2:5].mean((0, 1)), rtol=1e-5, atol=1e-6)


def test_channel_table_is_complete():
    assert len(FLOWSTATS_CHANNELS) == 64
    assert len({n for n, _ in FLOWSTATS_CHANNELS}) == 64


# ---------------------------------------------------------------------- validation, config
@pytest.mark.parametrize("shape, dtype, match", [
    ((7, 32, 32, 3), np.uint8, r"T = 8 frames, got 7 frames \(shape \(7, 32, 32, 3\)\)"),
    ((8, 32, 32), np.uint8, r"\(8, 32, 32\)"),
    ((8, 32, 32, 4), np.uint8, r"\(8, 32, 32, 4\)"),
    ((8, 32, 32, 3), np.float32, "float32"),
])
def test_input_validation(flowstats, shape, dtype, match):
    with pytest.raises(InvalidArgumentError, match=match):
        flowstats.encode(np.zeros(shape, dtype))


def test_batch_validation(flowstats):
    with pytest.raises(InvalidArgumentError, match=r"\(8, 32, 32, 3\)"):
        flowstats.encode_batch(np.zeros((8, 32, 32, 3), np.uint8))
    with pytest.raises(InvalidArgumentError, match="int64"):
        flowstats.encode_batch(np.zeros((1, 8, 32, 32, 3), np.int64))


def test_config_errors():
    with pytest.raises(ConfigError, match="unknown encoder 'nope'"):
        make_encoder("nope")
    with pytest.raises(ConfigError, match="unknown key"):
        make_encoder("flowstats", gird=8)
    with pytest.raises(ConfigError, match="divide work_size"):
        make_encoder("flowstats", grid=7)
    with pytest.raises(ConfigError, match="frames"):
        make_encoder("flowstats", frames=1)
    with pytest.raises(ConfigError, match="name"):
        encoder_from_config({"grid": 8})


def test_round_trip_and_cache_key(flowstats):
    d = flowstats.to_dict()
    assert d["name"] == "flowstats" and d["grid"] == 8
    d = json.loads(json.dumps(d))  # JSON-able, as stored in a checkpoint
    again = encoder_from_config(d)
    assert isinstance(again, FlowStatsEncoder)
    assert again.to_dict() == flowstats.to_dict()
    assert cache_key(again) == cache_key(flowstats)
    clip = moving_square()
    np.testing.assert_array_equal(again.encode(clip), flowstats.encode(clip))
    key = cache_key(flowstats)
    assert key.startswith("flowstats-") and len(key) == len("flowstats-") + 12
    assert cache_key(make_encoder("flowstats", winsize=11)) != key
    assert cache_key(make_encoder("flowstats", **FlowStatsConfig().to_dict())) == key


# ---------------------------------------------------------------------- the feature cache
@pytest.fixture()
def dataset(tmp_path):
    from egomod.sim.dataset import DatasetConfig, generate

    out = tmp_path / "ds"
    generate(DatasetConfig(site="office", scenes=("office_base", "office_sparse"),
                           clips_per_scene=3, clip_stride_s=1.0, horizons_s=(3.0, 5.0),
                           warmup_s=2.0, camera={"width_px": 32, "height_px": 32}),
             out, progress=False)
    return out


def _counting(monkeypatch, enc):
    calls = []
    original = enc.encode_batch

    def counted(clips):
        calls.append(len(clips))
        return original(clips)

    monkeypatch.setattr(enc, "encode_batch", counted)
    return calls


def _rewrite_shard(path, scene):
    """Change a shard's frames and record its new SHA-256 in the manifest (a regeneration)."""
    from egomod.io import file_sha256

    shard = path / f"shard_{scene}.npz"
    with np.load(shard) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["frames"] = 255 - arrays["frames"]
    with atomic_write(shard) as fh:
        np.savez_compressed(fh, **arrays)
    man = json.loads((path / "manifest.json").read_text())
    man["shards"][scene]["sha256"] = file_sha256(shard)
    (path / "manifest.json").write_text(json.dumps(man))


def test_cache_computed_once_and_loaded(dataset, monkeypatch):
    from egomod.sim.dataset import Dataset

    enc = make_encoder("flowstats", grid=4, work_size=32)
    calls = _counting(monkeypatch, enc)
    out = encode_dataset(dataset, enc, batch_size=2, progress=False)
    assert out == features_dir(dataset, enc) == dataset / "features" / cache_key(enc)
    assert calls == [2, 1, 2, 1]  # 3 clips per scene, batches of 2
    meta = json.loads((out / "meta.json").read_text())
    assert meta["encoder"] == enc.to_dict() and meta["cache_key"] == cache_key(enc)
    assert (meta["grid"], meta["tokens"], meta["dim"], meta["dtype"]) == (4, 16, 64, "<f2")
    ds = Dataset(dataset)
    for scene in ds.scenes:
        entry = meta["scenes"][scene]
        assert entry["shard_sha256"] == ds.manifest["shards"][scene]["sha256"]
        assert entry["shape"] == [3, 16, 64]
        stored = np.load(out / entry["file"])
        assert stored.dtype == np.float16
        feats = load_features(dataset, enc, scene)
        assert feats.dtype == np.float32 and feats.shape == (3, 16, 64)
        np.testing.assert_array_equal(feats, stored.astype(np.float32))
        direct = enc.encode_batch(ds.load_shard(scene, ["frames"])["frames"])
        np.testing.assert_allclose(feats, direct, rtol=1e-3, atol=1e-3)  # float16 storage
        np.testing.assert_array_equal(load_features(dataset, cache_key(enc), scene), feats)
        assert load_features(dataset, enc, scene, mmap=True).dtype == np.float16

    calls.clear()
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert encode_dataset(dataset, enc, progress=False) == out
    assert calls == []  # the second call encodes nothing and writes nothing
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == mtimes


def test_cache_recomputes_a_changed_shard_only(dataset, monkeypatch):
    enc = make_encoder("flowstats", grid=4, work_size=32)
    out = encode_dataset(dataset, enc, progress=False)
    before = {s: load_features(dataset, enc, s) for s in ("office_base", "office_sparse")}
    sparse_mtime = (out / "office_sparse.npy").stat().st_mtime_ns

    _rewrite_shard(dataset, "office_base")
    with pytest.raises(DatasetError, match="older shard"):
        load_features(dataset, enc, "office_base")  # stale features are never served
    calls = _counting(monkeypatch, enc)
    encode_dataset(dataset, enc, batch_size=16, progress=False)
    assert calls == [3]  # one scene, one batch
    assert (out / "office_sparse.npy").stat().st_mtime_ns == sparse_mtime
    assert not np.array_equal(load_features(dataset, enc, "office_base"), before["office_base"])
    np.testing.assert_array_equal(load_features(dataset, enc, "office_sparse"),
                                  before["office_sparse"])

    # A truncated feature file is noticed (size check) and recomputed.
    f = out / "office_sparse.npy"
    f.write_bytes(f.read_bytes()[:-10])
    calls.clear()
    encode_dataset(dataset, enc, progress=False)
    assert calls == [3]
    np.testing.assert_array_equal(load_features(dataset, enc, "office_sparse"),
                                  before["office_sparse"])


def test_cache_errors(dataset, flowstats):
    with pytest.raises(DatasetError, match="run encode_dataset first"):
        load_features(dataset, flowstats, "office_base")
    enc = make_encoder("flowstats", grid=4, work_size=32)
    encode_dataset(dataset, enc, progress=False)
    with pytest.raises(DatasetError, match="no scene 'hall'"):
        load_features(dataset, enc, "hall")
    with pytest.raises(InvalidArgumentError, match="batch_size"):
        encode_dataset(dataset, enc, batch_size=0, progress=False)
    with pytest.raises(DatasetError, match="takes 4"):
        encode_dataset(dataset, make_encoder("flowstats", frames=4), progress=False)
    with pytest.raises(DatasetError, match="manifest"):
        encode_dataset(dataset / "nowhere", enc, progress=False)


# ---------------------------------------------------------------------- V-JEPA 2
TINY = dict(hidden_size=64, num_hidden_layers=2, num_attention_heads=4, crop_size=64,
            frames_per_clip=8, patch_size=16, tubelet_size=2, pred_hidden_size=32,
            pred_num_hidden_layers=1, pred_num_attention_heads=4, num_pooler_layers=1)


def tiny_model(seed=0):
    torch = pytest.importorskip("torch")
    transformers = pytest.importorskip("transformers")
    torch.manual_seed(seed)
    return transformers.VJEPA2Model(transformers.VJEPA2Config(**TINY))


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("vjepa2") / "tiny"
    tiny_model(0).save_pretrained(path)
    return path


def test_tokens_to_grid_layouts():
    # Tokens in V-JEPA's (t, i, j) order for T' = 4 slices of 4 × 4 patches; the value says
    # which token it is: 100·t + 10·i + j.
    t, i, j = np.meshgrid(np.arange(4), np.arange(4), np.arange(4), indexing="ij")
    tok = (100 * t + 10 * i + j).reshape(1, 64, 1).astype(np.float32)
    inter = tokens_to_grid(tok, temporal=4, height=4, width=4).reshape(8, 8)
    # Patch (i, j) is the 2 × 2 block at (2i, 2j); slice t at offset (t // 2, t % 2).
    assert inter[0, 0] == 0 and inter[0, 1] == 100 and inter[1, 0] == 200
    assert inter[1, 1] == 300
    assert inter[2 * 2 + 1, 2 * 3 + 0] == 200 + 10 * 2 + 3
    for r in range(8):
        for c in range(8):
            assert inter[r, c] == 100 * (2 * (r % 2) + c % 2) + 10 * (r // 2) + c // 2
    tile = tokens_to_grid(tok, temporal=4, height=4, width=4, layout="tile").reshape(8, 8)
    for r in range(8):
        for c in range(8):
            assert tile[r, c] == 100 * (2 * (r // 4) + c // 4) + 10 * (r % 4) + c % 4
    torch = pytest.importorskip("torch")
    np.testing.assert_array_equal(
        tokens_to_grid(torch.from_numpy(tok), temporal=4, height=4, width=4).numpy(),
        inter.reshape(1, 64, 1))
    with pytest.raises(InvalidArgumentError, match="square"):
        tokens_to_grid(np.zeros((1, 48, 1)), temporal=3, height=4, width=4)


def test_vjepa2_tiny_shapes_layout_and_frozen():
    torch = pytest.importorskip("torch")
    from egomod.encoders import VJEPA2Encoder

    model = tiny_model(0)
    enc = VJEPA2Encoder.from_model(model, device="cpu")
    assert (enc.grid, enc.dim, enc.tokens, enc.frames) == (8, 64, 64, 8)  # 4·4·4 = 8²
    assert not model.training and not any(p.requires_grad for p in model.parameters())
    rng = np.random.default_rng(0)
    clips = rng.integers(0, 256, (2, 8, 32, 32, 3), dtype=np.uint8)
    out = enc.encode_batch(clips)
    assert out.shape == (2, 64, 64) and out.dtype == np.float32
    np.testing.assert_array_equal(enc.encode(clips[1]), out[1])  # deterministic, batch-free
    # The encoder's tokens are the model's tokens, re-arranged by tokens_to_grid.
    x = enc.preprocess(clips)
    assert tuple(x.shape) == (2, 8, 3, 64, 64)
    with torch.no_grad():
        raw = model.get_vision_features(pixel_values_videos=x)  # (2, 64, 64), (t, i, j) order
    expected = tokens_to_grid(raw, temporal=4, height=4, width=4).numpy()
    np.testing.assert_allclose(out, expected, rtol=1e-5, atol=1e-5)
    with pytest.raises(CheckpointError, match="model_dir"):
        encoder_from_config(enc.to_dict())
    with pytest.raises(ConfigError, match="square number"):
        VJEPA2Encoder.from_model(model, frames=6, device="cpu")


def test_vjepa2_preprocessing_normalises_like_the_processor():
    from egomod.encoders import VJEPA2Encoder

    enc = VJEPA2Encoder.from_model(tiny_model(0), device="cpu")
    cfg = enc.config
    assert cfg["resize_shortest_edge"] == int(64 * 256 / 224)  # the processor's rule
    clip = np.full((1, 8, 32, 48, 3), 128, np.uint8)  # non-square: short side 32
    x = enc.preprocess(clip).numpy()
    assert x.shape == (1, 8, 3, 64, 64)
    want = (128 / 255 - np.array(cfg["image_mean"])) / np.array(cfg["image_std"])
    np.testing.assert_allclose(x[0, 0, :, 10, 10], want, rtol=1e-5)


def test_vjepa2_local_dir_round_trip(tiny_dir, tmp_path, monkeypatch):
    import shutil

    from egomod.encoders import VJEPA2Encoder

    def no_network(*args, **kwargs):
        raise AssertionError("tried to open a network connection")

    monkeypatch.setattr(socket.socket, "connect", no_network)
    enc = make_encoder("vjepa2", model_dir=str(tiny_dir), device="cpu")
    assert isinstance(enc, VJEPA2Encoder) and (enc.grid, enc.dim) == (8, 64)
    ref = VJEPA2Encoder.from_model(tiny_model(0), device="cpu")
    rng = np.random.default_rng(3)
    clips = rng.integers(0, 256, (2, 8, 32, 32, 3), dtype=np.uint8)
    np.testing.assert_allclose(enc.encode_batch(clips), ref.encode_batch(clips),
                               rtol=1e-5, atol=1e-5)

    d = json.loads(json.dumps(enc.to_dict()))
    assert d["name"] == "vjepa2" and d["model_dir"] == str(tiny_dir) and d["fingerprint"]
    again = encoder_from_config(d, device="cpu")
    assert again.to_dict() == enc.to_dict() and cache_key(again) == cache_key(enc)
    np.testing.assert_array_equal(again.encode_batch(clips), enc.encode_batch(clips))

    # Moving the checkpoint keeps the cache key; other weights change it, and a checkpoint
    # config refuses weights other than its own.
    moved = tmp_path / "moved"
    shutil.copytree(tiny_dir, moved)
    assert cache_key(encoder_from_config(d, model_dir=str(moved), device="cpu")) == cache_key(enc)
    other = tmp_path / "other"
    tiny_model(1).save_pretrained(other)
    assert cache_key(make_encoder("vjepa2", model_dir=str(other), device="cpu")) != cache_key(enc)
    with pytest.raises(CheckpointError, match="fingerprint"):
        encoder_from_config(d, model_dir=str(other), device="cpu")


def test_vjepa2_missing_local_dir(tmp_path):
    pytest.importorskip("transformers")
    with pytest.raises(CheckpointError, match="never downloaded"):
        make_encoder("vjepa2", model_dir=str(tmp_path / "absent"))
    with pytest.raises(CheckpointError, match="never downloaded"):
        make_encoder("vjepa2", model_dir="facebook/vjepa2-vitg-fpc64-384")  # a hub id
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match="no config.json"):
        make_encoder("vjepa2", model_dir=str(tmp_path / "empty"))
    with pytest.raises(ConfigError, match="layout"):
        make_encoder("vjepa2", model_dir=str(tmp_path / "absent"), layout="spiral")
