"""Training: checkpoints, resume, DDP equivalence, prediction from a checkpoint (tiny data)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from egomod.errors import CheckpointError, ConfigError, InvalidArgumentError
from egomod.grid import GridSpec
from egomod.mod import MapOfDynamics
from egomod.predict import Predictor, check_pose, read_frames_dir, read_video
from egomod.sim.dataset import Dataset, DatasetConfig, generate
from egomod.train import TrainConfig, augment, load_checkpoint, train

# No dropout anywhere, so that a 2-process run must equal a 1-process run; the augmentations
# stay on (they are drawn per global batch). A large Adam ε makes the optimiser behave like
# SGD with momentum: plain Adam's first steps move every weight by ±lr whatever the size of
# its gradient, which would turn float rounding of near-zero gradients into 1e-3 differences.
TINY = dict(horizon_s=3.0, epochs=2, batch_size=4, lr=0.01, adam_eps=1.0,
            model={"dropout": 0.0})


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "office"
    generate(DatasetConfig(site="office", scenes=("office_base", "office_sparse", "office_fast"),
                           clips_per_scene=8, clip_stride_s=1.0, horizons_s=(3.0, 5.0),
                           warmup_s=2.0, camera={"width_px": 32, "height_px": 32}),
             out, progress=False)
    return out


@pytest.fixture(scope="module")
def trained(tiny_data, tmp_path_factory):
    torch.set_num_threads(1)
    run = tmp_path_factory.mktemp("run") / "r"
    train(tiny_data, run, TrainConfig(**TINY), progress=False)
    return run


def _state(path):
    return torch.load(path, map_location="cpu", weights_only=False)["model_state"]


def test_outputs_and_checkpoint_contents(trained, tiny_data):
    for name in ("checkpoint.pt", "best.pt", "metrics.csv", "metrics.json", "config.json"):
        assert (trained / name).is_file()
    ck = load_checkpoint(trained / "checkpoint.pt")
    ds = Dataset(tiny_data)
    assert ck["grid"] == ds.grid().to_dict() and ck["site"] == "office"
    assert ck["test_scene"] == ds.test_scene and ck["epoch"] == 1
    assert ck["train"]["lr"] == 0.01 and ck["encoder"]["name"] == "flowstats"
    assert len(ck["history"]) == 2 and ck["history"][1]["lr"] == 0.0  # polynomial decay to 0
    assert (trained / "metrics.csv").read_text().count("\n") == 3


def test_resume_refuses_another_config(trained, tiny_data, tmp_path):
    import shutil as sh

    run = tmp_path / "r"
    sh.copytree(trained, run)
    with pytest.raises(CheckpointError, match="another config.*'lr'"):
        train(tiny_data, run, TrainConfig(**{**TINY, "lr": 5e-4}), resume=True, progress=False)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        train(tiny_data, tmp_path / "empty", TrainConfig(**TINY), resume=True, progress=False)


def test_resume_after_a_kill_matches_uninterrupted(tiny_data, trained, tmp_path):
    torch.set_num_threads(1)
    run = tmp_path / "killed"
    calls = {"n": 0}
    import egomod.train as T

    real = T.save_checkpoint

    def kill_after_first(path, payload):  # die right after the first epoch's checkpoint
        real(path, payload)
        if Path(path).name == "best.pt":
            calls["n"] += 1
            if calls["n"] == 1:
                raise KeyboardInterrupt

    T.save_checkpoint = kill_after_first
    try:
        with pytest.raises(KeyboardInterrupt):
            train(tiny_data, run, TrainConfig(**TINY), progress=False)
    finally:
        T.save_checkpoint = real
    assert load_checkpoint(run / "checkpoint.pt")["epoch"] == 0
    train(tiny_data, run, TrainConfig(**TINY), resume=True, progress=False)
    a, b = _state(run / "checkpoint.pt"), _state(trained / "checkpoint.pt")
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_ddp_two_processes_equal_one(tiny_data, trained, tmp_path):
    run = tmp_path / "ddp"
    torchrun = Path(sys.executable).with_name("torchrun")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [str(torchrun), "--standalone", "--nproc_per_node", "2", "-m", "egomod.cli", "train",
           "--ddp", "--data", str(tiny_data), "--out", str(run), "--horizon", "3",
           "--epochs", "2", "--batch-size", "4", "--lr", "0.01", "--config",
           str(_write(tmp_path / "c.yaml", "model: {dropout: 0.0}\nadam_eps: 1.0\n"))]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    a, b = _state(run / "checkpoint.pt"), _state(trained / "checkpoint.pt")
    # Float sums over 2 ranks differ from sums over 1 in the last bits, and 6 steps amplify
    # that (measured: 7e-5 at lr 0.05, 8e-4 at lr 0.5 — it scales with lr; here lr 0.01); the
    # gradients themselves agree to 1e-5 (next test).
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-2, atol=3e-4, msg=k)


def _ddp_grad_worker(rank, port, out):
    import torch.distributed as dist

    from egomod.losses import egomod_loss

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=2)
    model, (x, p, tg) = _grad_case()
    ddp = torch.nn.parallel.DistributedDataParallel(model)
    half = slice(2 * rank, 2 * rank + 2)
    loss, _ = egomod_loss(ddp(x[half], p[half]), {k: v[half] for k, v in tg.items()})
    loss.backward()
    if rank == 0:
        torch.save({n: q.grad for n, q in model.named_parameters()}, out)
    # as train() does: a rank that tears gloo down while its peer is still writing can be
    # aborted (SIGABRT, "terminate called without an active exception"; seen once in CI)
    dist.barrier()
    dist.destroy_process_group()


def _grad_case():
    from egomod.model import EgoMoD, ModelConfig

    torch.manual_seed(0)
    model = EgoMoD(ModelConfig.preset("cpu", map_shape=(12, 9), dropout=0.0))
    g = torch.Generator().manual_seed(1)
    x, p = torch.randn(4, 64, 64, generator=g), torch.randn(4, 7, generator=g)
    tg = {"flow": torch.rand(4, 12, 9, generator=g), "entropy": torch.rand(4, 12, 9, generator=g),
          "direction": torch.rand(4, 2, 12, 9, generator=g),
          "valid": torch.rand(4, 12, 9, generator=g) > 0.8}
    return model, (x, p, tg)


def test_ddp_gradients_equal_the_full_batch_gradient(tmp_path):
    import socket

    import torch.multiprocessing as mp

    from egomod.losses import egomod_loss

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "g.pt"
    mp.spawn(_ddp_grad_worker, args=(port, str(out)), nprocs=2)
    torch.set_num_threads(1)  # the workers' setting: the same float reduction order
    model, (x, p, tg) = _grad_case()
    loss, _ = egomod_loss(model(x, p), tg)
    loss.backward()
    got = torch.load(out)
    for n, q in model.named_parameters():
        # a missing all-reduce would give one half's gradient: off by O(1), not 1e-3
        torch.testing.assert_close(got[n], q.grad, rtol=1e-3, atol=1e-5, msg=n)


def _write(p, text):
    p.write_text(text)
    return p


def test_bad_checkpoints(trained, tmp_path):
    data = (trained / "best.pt").read_bytes()
    (tmp_path / "t.pt").write_bytes(data[: len(data) // 3])
    with pytest.raises(CheckpointError, match="t.pt: cannot read"):
        load_checkpoint(tmp_path / "t.pt")
    ck = torch.load(trained / "best.pt", weights_only=False)
    torch.save({**ck, "version": 99}, tmp_path / "v.pt")
    with pytest.raises(CheckpointError, match="version 99"):
        load_checkpoint(tmp_path / "v.pt")
    other = GridSpec(origin=(0.0, 0.0), resolution=0.3, shape=(10, 10))
    with pytest.raises(CheckpointError, match="another grid"):
        load_checkpoint(trained / "best.pt", grid=other)
    with pytest.raises(CheckpointError, match="no such"):
        load_checkpoint(tmp_path / "none.pt")


def test_predict_from_checkpoint(trained, tiny_data, tmp_path):
    import cv2

    pred = Predictor.from_checkpoint(trained / "best.pt")
    sh = Dataset(tiny_data).load_shard("office_base", ["frames", "poses"])
    mod = pred.predict(sh["frames"][0], sh["poses"][0])
    assert isinstance(mod, MapOfDynamics) and mod.grid == pred.grid
    assert mod.histograms is None and np.all(mod.entropy <= mod.max_entropy)
    assert mod.metadata["horizon_s"] == 3.0
    # the same clip as a folder of images and as a video gives a prediction too
    d = tmp_path / "frames"
    d.mkdir()
    for k, f in enumerate(sh["frames"][0]):
        cv2.imwrite(str(d / f"{k:03d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    frames = read_frames_dir(d)
    assert np.array_equal(frames, sh["frames"][0])  # png is lossless
    vid = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(vid), cv2.VideoWriter_fourcc(*"MJPG"), 4, (32, 32))
    for _ in range(3):
        for f in sh["frames"][0]:
            w.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    w.release()
    assert read_video(vid).shape == (8, 32, 32, 3)
    # bad clips and poses
    with pytest.raises(InvalidArgumentError, match="7 frames"):
        pred.predict(sh["frames"][0][:7], sh["poses"][0])
    with pytest.raises(InvalidArgumentError, match="uint8"):
        pred.predict(sh["frames"][0].astype(np.float32), sh["poses"][0])
    with pytest.raises(InvalidArgumentError, match="not a unit quaternion"):
        check_pose([0, 0, 0, 0, 0, 0.5, 0.5])
    x0, y0, x1, y1 = pred.grid.bounds
    off = np.array([x1 + 5.0, (y0 + y1) / 2, 0, 0, 0, 0, 1])
    with pytest.raises(InvalidArgumentError, match=r"lies outside office \(x "):
        pred.predict(sh["frames"][0], off)
    # the CLI says it in one line and exits 2
    clip = tmp_path / "off.npz"
    np.savez(clip, frames=sh["frames"][0], pose=off)
    r = subprocess.run([sys.executable, "-m", "egomod.cli", "predict", "--checkpoint",
                        str(trained / "best.pt"), "--clip", str(clip), "--out",
                        str(tmp_path / "m.npz")], capture_output=True, text=True)
    assert r.returncode == 2 and "lies outside office" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "m.npz").exists()


def test_augment_perturbs_within_bounds():
    cfg = TrainConfig()
    gen = torch.Generator().manual_seed(0)
    tokens = torch.ones(64, 16, 8)
    yaw = 0.3
    pose = torch.tensor([[1.0, 2.0, 0.0, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]]).repeat(64, 1)
    x, p = augment(tokens, pose, cfg, gen)
    dropped = (x == 0).all(dim=-1).float().mean()
    assert 0.1 < float(dropped) < 0.3  # patch dropout 0.2
    assert float((p[:, :2] - pose[:, :2]).abs().max()) <= 0.2 + 1e-6
    new_yaw = 2 * torch.atan2(p[:, 5], p[:, 6])
    assert float((new_yaw - yaw).abs().max()) <= np.radians(5) + 1e-6
    torch.testing.assert_close(p[:, 3:].norm(dim=1), torch.ones(64, dtype=p.dtype))


def test_bad_train_configs(tiny_data, tmp_path):
    with pytest.raises(ConfigError, match="unknown key"):
        TrainConfig.from_dict({"epoch": 3})
    with pytest.raises(ConfigError, match="preset"):
        TrainConfig(preset="large")
    from egomod.errors import DatasetError

    with pytest.raises(DatasetError, match="horizon 7"):
        train(tiny_data, tmp_path / "x", TrainConfig(horizon_s=7.0, epochs=1), progress=False)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DatasetError, match="no manifest"):
        train(empty, tmp_path / "y", TrainConfig(), progress=False)
    shutil.rmtree(empty)


def test_schedule_defaults_follow_the_preset():
    assert (TrainConfig().epochs, TrainConfig().lr) == (40, 1e-3)
    assert (TrainConfig(preset="paper").epochs, TrainConfig(preset="paper").lr) == (50, 1e-4)
    cfg = TrainConfig(epochs=3, lr=5e-4)
    assert (cfg.epochs, cfg.lr) == (3, 5e-4)
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg  # the resolved values round-trip


@pytest.mark.parametrize("lr", [1e-3, 5.0])
def test_a_prior_model_is_best_only_where_it_beats_its_prior(tiny_data, tmp_path, lr):
    run = tmp_path / "world"
    train(tiny_data, run, TrainConfig(horizon_s=3.0, preset="world", epochs=2, batch_size=4,
                                      lr=lr), progress=False)
    best = torch.load(run / "best.pt", map_location="cpu", weights_only=False)
    prior = best["prior_val_loss"]
    history = torch.load(run / "checkpoint.pt", map_location="cpu",
                         weights_only=False)["history"]
    val = [h["val_loss"] for h in history]
    if min(val) < prior:  # the best epoch beat the prior
        assert best["epoch"] == int(np.argmin(val))
    else:  # no epoch did (a wild learning rate): best.pt is the untrained prior model
        assert best["epoch"] == -1 and best["history"] == []
    assert best["optimizer_state"] is None


def test_a_scene_head_is_fitted_stored_and_used(tmp_path):
    from egomod.encoders import load_features
    from egomod.train import SCENE_HEAD_LAMBDAS

    data = tmp_path / "office4"  # 2 train scenes, 1 val, 1 test
    generate(DatasetConfig(site="office", scenes=("office_base", "office_sparse", "office_fast",
                                                  "office_dense"),
                           clips_per_scene=8, clip_stride_s=1.0, horizons_s=(3.0,),
                           warmup_s=2.0, camera={"width_px": 32, "height_px": 32}),
             data, progress=False)
    run = tmp_path / "scene"
    train(data, run, TrainConfig(horizon_s=3.0, preset="world", epochs=1, batch_size=4,
                                 model={"scene_components": 1}), progress=False)
    best = torch.load(run / "best.pt", map_location="cpu", weights_only=False)
    info = best["scene_head"]  # the penalty chosen on the validation scene
    assert info["lambda"] in SCENE_HEAD_LAMBDAS and len(info["val_r2"]) == 1
    assert info["explained"] == [pytest.approx(1.0)]  # two scenes differ along one direction
    fields = best["model_state"]["scene_fields"]
    assert fields.shape[:2] == (1, 8) and float(fields.abs().max()) > 0
    pred = Predictor.from_checkpoint(run / "best.pt")
    scene = Dataset(data).splits["test"][0]
    tokens = load_features(data, pred.encoder, scene)[0]
    pose = Dataset(data).load_shard(scene, ["poses"])["poses"][0]
    with_head = pred.predict_maps(None, pose, tokens=tokens)["direction_logits"]
    z = pred.model.scene_coefficients(torch.from_numpy(tokens[None]))
    pred.model.scene_fields.zero_()
    without = pred.predict_maps(None, pose, tokens=tokens)["direction_logits"]
    np.testing.assert_allclose(with_head - without,
                               float(z[0, 0]) * fields[0].numpy(), atol=1e-4)
    with pytest.raises(ConfigError, match="scene_components = 2 needs at least 3 training "
                                          "scenes.*has 2"):
        train(data, tmp_path / "too_many", TrainConfig(
            horizon_s=3.0, preset="world", epochs=1, batch_size=4,
            model={"scene_components": 2}), progress=False)
