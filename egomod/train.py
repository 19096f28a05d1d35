"""Training EgoMoD (paper §IV, Table III): cached frozen-encoder tokens + pose → future MoD.

``egomod train --data data/hospital --out runs/hospital_10s --horizon 10`` trains one model
for one horizon on the *train* scenes of a dataset and picks the best epoch on its *val*
scenes (the split is by whole scene, in the manifest; test scenes are never read). A dataset
without validation scenes (fewer than 3 scenes) keeps the last epoch as ``best.pt``.

* Optimiser: AdamW (lr 1e-4, weight decay 1e-4), polynomial learning-rate decay to 0 over the
  run, batch 8 — Table III. The ``cpu`` preset keeps these except where its config says.
* Augmentation (§IV-A): patch dropout 0.2 (whole tokens zeroed), multiplicative feature noise
  ``x·(1 + 0.1·ε)``, feature dropout 0.01 (single values zeroed), pose translation uniform in
  ±0.2 m (x and y) and yaw rotation uniform in ±5°. Targets are not moved with the pose:
  the perturbation teaches the model not to lean on the exact pose.
* Reproducible: every random draw comes from a generator seeded by ``(seed, epoch, step)``
  (the transformer's dropout also by the rank), so a run resumed from a checkpoint continues
  exactly as an uninterrupted one, and a 2-process DDP run (``torchrun --nproc_per_node 2 -m
  egomod.cli train --ddp``) sees the same global batches and the same augmented inputs as a
  1-process run (only the transformer's dropout masks differ between ranks).
* Outputs in ``--out``: ``checkpoint.pt`` (last epoch, atomic), ``best.pt`` (lowest validation
  loss), ``metrics.csv`` and ``metrics.json`` (one row per epoch), ``config.json``.
* One run per folder: a folder that holds a run is refused unless ``--resume`` (continue it)
  or ``--force`` (start over: its run files are removed first); one process writes a folder at
  a time (``.lock``, :func:`egomod.io.exclusive_lock`). Every checkpoint records the content
  hash of the dataset's site (``site_hash``); a resume on a dataset of another or an edited
  site is refused (a checkpoint or dataset from before the hash existed is not checked).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from egomod.config import from_mapping, load_yaml_mapping
from egomod.errors import (
    CheckpointError,
    ConfigError,
    DatasetError,
    InvalidArgumentError,
    LockedError,
)
from egomod.io import atomic_write, exclusive_lock, git_sha

CHECKPOINT_FORMAT = "egomod.checkpoint"
CHECKPOINT_VERSION = 1

RUN_FILES = ("checkpoint.pt", "best.pt", "metrics.csv", "metrics.json", "config.json")
"""What a run writes in its folder (``--force`` removes these, and nothing else, first)."""


# ---------------------------------------------------------------------- config
@dataclass(frozen=True)
class TrainConfig:
    """Everything that determines a training run (saved in every checkpoint).

    Attributes
    ----------
    horizon_s : float
        Which target horizon of the dataset to learn (10 or 20 s in the paper).
    preset : str
        Model preset, ``"cpu"``, ``"paper"`` or ``"world"``
        (:meth:`egomod.model.ModelConfig.preset`). ``"world"``: world-frame tokens, on top of
        the training scenes' Mean-MoD, with the motion gate.
    model : dict
        Overrides of the preset's :class:`~egomod.model.ModelConfig`.
    loss : dict
        Overrides of :class:`~egomod.losses.LossConfig`.
    encoder : dict
        The frozen encoder, ``{"name": ..., **config}`` (:func:`egomod.encoders.make_encoder`).
    epochs, batch_size, lr, weight_decay, lr_power : training schedule; the learning rate
        decays as ``lr·(1 − step/total)^lr_power``. ``epochs`` and ``lr`` default by preset:
        the paper's 50 epochs at 1e-4 for ``paper`` (Table III); 40 epochs at 1e-3 for
        ``cpu`` (a small network trained from scratch on flowstats tokens: at 1e-4 its loss
        had barely moved after 6 epochs on the hospital).
    adam_eps : float
        AdamW's ε (PyTorch's default 1e-8).
    seed : int
    patch_dropout, feature_noise, feature_dropout, pose_translation_m, pose_yaw_deg : float
        The augmentations (0 switches one off). ``patch_dropout`` defaults to 0.2, and to 0
        for ``world`` (its tokens are sparse: most clips see one or two people, and dropping
        the patch that saw them leaves nothing to read).
    """

    horizon_s: float = 10.0
    preset: str = "cpu"
    model: dict = field(default_factory=dict)
    loss: dict = field(default_factory=dict)
    encoder: dict | None = None
    epochs: int | None = None
    batch_size: int = 8
    lr: float | None = None
    weight_decay: float = 1e-4
    lr_power: float = 1.0
    adam_eps: float = 1e-8
    seed: int = 0
    patch_dropout: float | None = None
    feature_noise: float = 0.1
    feature_dropout: float = 0.01
    pose_translation_m: float = 0.2
    pose_yaw_deg: float = 5.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "model", dict(self.model))
        object.__setattr__(self, "loss", dict(self.loss))
        if self.preset not in ("cpu", "paper", "world"):
            raise ConfigError(f"train config: preset must be 'cpu', 'paper' or 'world', got "
                              f"{self.preset!r}")
        if self.encoder is None:
            object.__setattr__(self, "encoder", {"name": "detections" if self.preset == "world"
                                                 else "flowstats"})
        object.__setattr__(self, "encoder", dict(self.encoder))
        if self.patch_dropout is None:  # world tokens are sparse: a dropped patch may be
            # the only one that saw anybody
            object.__setattr__(self, "patch_dropout", 0.0 if self.preset == "world" else 0.2)
        if self.epochs is None:
            object.__setattr__(self, "epochs", {"paper": 50, "cpu": 40, "world": 20}[self.preset])
        if self.lr is None:
            object.__setattr__(self, "lr", 1e-4 if self.preset == "paper" else 1e-3)
        for key in ("epochs", "batch_size"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"train config: {key} must be a positive integer, got {v!r}")
        for key in ("lr", "horizon_s", "adam_eps"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"train config: {key} must be > 0, got {v!r}")
        for key in ("weight_decay", "lr_power", "feature_noise", "pose_translation_m",
                    "pose_yaw_deg"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"train config: {key} must be >= 0, got {v!r}")
        for key in ("patch_dropout", "feature_dropout"):
            v = getattr(self, key)
            if not (0 <= v < 1):
                raise ConfigError(f"train config: {key} must be in [0, 1), got {v!r}")
        if "name" not in self.encoder:
            raise ConfigError("train config: encoder needs a 'name'")
        from egomod.encoders import ENCODERS  # checked here: before any data is read

        if self.encoder["name"] not in ENCODERS:
            raise ConfigError(f"train config: unknown encoder {self.encoder['name']!r} "
                              f"(known: {sorted(ENCODERS)})")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, where: str = "train config") -> TrainConfig:
        return from_mapping(cls, d, where=where)

    @classmethod
    def from_yaml(cls, path: str | os.PathLike) -> TrainConfig:
        return cls.from_dict(load_yaml_mapping(path, what="train config"), where=str(path))


# ---------------------------------------------------------------------- targets
def targets_from_histograms(hist: np.ndarray, *, flow_scale: float, bins: int) -> dict:
    """Network targets from target histograms ``(K, rows, cols, B)``.

    Returns float32 arrays: ``flow`` (K, H, W) = min(flow / flow_scale, 1); ``entropy``
    (K, H, W) = entropy / log B; ``direction`` (K, 2, H, W) = (cos, sin) of the dominant
    direction, (0, 0) where no motion; ``valid`` (K, H, W) bool.
    """
    from egomod.mod import _derive

    h = np.asarray(hist, dtype=np.float64)
    flow, direction, entropy, valid = _derive(h)
    return {
        "flow": np.clip(flow / flow_scale, 0.0, 1.0).astype(np.float32),
        "entropy": (entropy / math.log(bins)).astype(np.float32),
        "direction": np.moveaxis(direction, -1, 1).astype(np.float32),
        "valid": valid,
    }


@dataclass
class TrainingData:
    """The cached tokens, poses and targets of a set of scenes, in memory.

    Attributes
    ----------
    tokens : float32 (K, N, D)
    poses : float32 (K, 7)
    flow, entropy : float32 (K, H, W)
    direction : float32 (K, 2, H, W)
    valid : bool (K, H, W)
    fov : bool (K, H, W)
    scene : (K,) scene name of each sample
    """

    tokens: np.ndarray
    poses: np.ndarray
    flow: np.ndarray
    entropy: np.ndarray
    direction: np.ndarray
    valid: np.ndarray
    fov: np.ndarray
    scene: np.ndarray

    def __len__(self) -> int:
        return len(self.poses)


def load_training_data(dataset, encoder, horizon_s: float, scenes) -> TrainingData:
    """Tokens (from the feature cache; computed once if missing), poses and targets."""
    from egomod.encoders import encode_dataset, load_features

    encode_dataset(dataset.path, encoder, progress=False)
    cfg = dataset.config
    if float(horizon_s) not in cfg.horizons_s:
        raise DatasetError(
            f"{dataset.path}: no targets for horizon {horizon_s:g} s (has {list(cfg.horizons_s)})"
        )
    key = cfg.horizon_key(float(horizon_s))
    scale = float(dataset.manifest["normalisation"]["flow_scale"][f"{float(horizon_s):g}"])
    parts = []
    for s in scenes:
        sh = dataset.load_shard(s, ["poses", key, "fov"])
        tg = targets_from_histograms(sh[key], flow_scale=scale, bins=cfg.bins)
        parts.append(dict(tokens=load_features(dataset.path, encoder, s).astype(np.float32),
                          poses=sh["poses"].astype(np.float32), fov=sh["fov"],
                          scene=np.array([s] * len(sh["poses"])), **tg))
    return TrainingData(**{k: np.concatenate([p[k] for p in parts]) for k in parts[0]})


# ---------------------------------------------------------------------- augmentation
def augment(tokens, poses, cfg: TrainConfig, gen):
    """Apply the training augmentations to a batch (torch tensors); returns new tensors.

    tokens (B, N, D), poses (B, 7); ``gen`` is a seeded ``torch.Generator``.
    """
    import torch

    b, n, d = tokens.shape
    x = tokens
    if cfg.patch_dropout > 0:
        keep = torch.rand(b, n, 1, generator=gen) >= cfg.patch_dropout  # (B, N, 1)
        x = x * keep
    if cfg.feature_noise > 0:
        x = x * (1.0 + cfg.feature_noise * torch.randn(b, n, d, generator=gen))
    if cfg.feature_dropout > 0:
        x = x * (torch.rand(b, n, d, generator=gen) >= cfg.feature_dropout)
    p = poses.clone()
    if cfg.pose_translation_m > 0:
        p[:, :2] += (torch.rand(b, 2, generator=gen) * 2 - 1) * cfg.pose_translation_m
    if cfg.pose_yaw_deg > 0:
        dyaw = (torch.rand(b, generator=gen) * 2 - 1) * math.radians(cfg.pose_yaw_deg)
        # q' = q_z(dyaw) ⊗ q: rotate about the world's vertical axis
        cz, sz = torch.cos(dyaw / 2), torch.sin(dyaw / 2)
        qx, qy, qz, qw = p[:, 3:7].clone().unbind(1)  # copies: p is written below
        p[:, 3] = cz * qx - sz * qy
        p[:, 4] = cz * qy + sz * qx
        p[:, 5] = cz * qz + sz * qw
        p[:, 6] = cz * qw - sz * qz
    return x, p


# ---------------------------------------------------------------------- checkpoints
def save_checkpoint(path: str | os.PathLike, payload: dict) -> Path:
    """``torch.save`` to a temporary file and rename: a killed run never leaves half a file."""
    import torch

    path = Path(path)
    buf = io.BytesIO()
    torch.save(payload, buf)
    with atomic_write(path) as fh:
        fh.write(buf.getbuffer())
    return path


def load_checkpoint(path: str | os.PathLike, *, grid=None) -> dict:
    """Read a checkpoint written by :func:`train`; validate format, version and grid.

    Raises :class:`~egomod.errors.CheckpointError` naming the file for a missing, truncated
    or foreign file, another version, or (when ``grid`` is given) another site's grid.
    """
    import torch

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # truncated zip, not a torch file
        raise CheckpointError(f"{path}: cannot read checkpoint ({type(exc).__name__}: {exc})") \
            from exc
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not an egomod checkpoint")
    if ck.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint version {ck.get('version')!r} is not supported (this egomod "
            f"reads version {CHECKPOINT_VERSION})"
        )
    for key in ("model_config", "model_state", "grid", "normalisation", "encoder", "train"):
        if key not in ck:
            raise CheckpointError(f"{path}: checkpoint lacks {key!r}")
    if grid is not None:
        from egomod.grid import GridSpec

        theirs = GridSpec.from_dict(ck["grid"])
        if theirs != grid:
            raise CheckpointError(
                f"{path}: checkpoint is for another grid ({theirs.to_dict()}, site "
                f"{ck.get('site')!r}), not {grid.to_dict()}"
            )
    return ck


# ---------------------------------------------------------------------- the loop
class _Dist:
    """Rank and world size; a no-op stand-in when not running under DDP."""

    def __init__(self, ddp: bool):
        self.ddp = ddp
        self.rank, self.world = 0, 1
        if ddp:
            import torch
            import torch.distributed as dist

            if "RANK" not in os.environ:
                raise InvalidArgumentError(
                    "--ddp needs torchrun's environment (RANK, WORLD_SIZE, ...): launch with "
                    "torchrun --nproc_per_node N -m egomod.cli train --ddp ..."
                )
            backend = "nccl" if torch.cuda.is_available() else "gloo"
            dist.init_process_group(backend=backend)
            self.rank, self.world = dist.get_rank(), dist.get_world_size()
            self.device = (torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
                           if backend == "nccl" else torch.device("cpu"))
        else:
            import torch

            self.device = torch.device("cuda" if torch.cuda.is_available() else "cpu")

    @property
    def main(self) -> bool:
        return self.rank == 0

    def mean(self, value: float) -> float:
        if not self.ddp:
            return value
        import torch
        import torch.distributed as dist

        t = torch.tensor([value], dtype=torch.float64, device=self.device)
        dist.all_reduce(t)
        return float(t.item()) / self.world

    def barrier(self) -> None:
        if self.ddp:
            import torch.distributed as dist

            dist.barrier()

    def close(self) -> None:
        if self.ddp:
            import torch.distributed as dist

            dist.destroy_process_group()


def _batch(data: TrainingData, idx, device):
    import torch

    t = lambda a: torch.from_numpy(np.ascontiguousarray(a[idx])).to(device)  # noqa: E731
    target = {"flow": t(data.flow), "entropy": t(data.entropy),
              "direction": t(data.direction), "valid": t(data.valid)}
    return t(data.tokens), t(data.poses), target


WORLD_ENCODERS = ("detections", "egoflow")
"""Encoders whose config names the site (and, for egoflow, the camera) they run on."""


def _site_encoder(enc: dict, ds) -> dict:
    """The encoder config with the dataset's site (and camera) where a world encoder needs
    them and the config does not say."""
    enc = dict(enc)
    if enc.get("name") in WORLD_ENCODERS:
        enc.setdefault("site", ds.config.site)
        enc.setdefault("frames", ds.config.clip_frames)
        if enc["name"] == "egoflow":
            enc.setdefault("camera", dict(ds.config.camera))
            enc.setdefault("clip_duration_s", ds.config.clip_duration_s)
    return enc


def fit_prior(data: TrainingData, idx, *, gated: bool, direction_bins: int = 0) -> dict:
    """The per-cell prior of a ``prior`` model from the samples ``idx`` (the train scenes).

    Gated: ``motion`` = the share of samples with motion in the cell, and ``flow``,
    ``entropy``, ``direction`` their means over those samples (given motion; cells that never
    see motion get the mean over all motion cells). Ungated: the plain means (Mean-MoD).
    Either way the model's expected flow starts at the Mean-MoD flow. With
    ``direction_bins`` B, ``direction`` is instead (B, H, W): per cell the share of its motion
    samples whose dominant direction falls in each bin, add-one smoothed (uniform where the
    cell never sees motion).
    """
    idx = np.asarray(idx)
    h, w = data.flow.shape[1:]
    n = np.zeros((h, w))
    sums = {"flow": np.zeros((h, w)), "entropy": np.zeros((h, w)),
            "direction": np.zeros((2, h, w))}
    for s in range(0, len(idx), 256):  # chunks: the arrays are (K, H, W) each
        b = idx[s:s + 256]
        v = data.valid[b]
        n += v.sum(axis=0)
        for key in ("flow", "entropy"):
            a = data.__dict__[key][b].astype(np.float64)
            sums[key] += (a * v).sum(axis=0) if gated else a.sum(axis=0)
        d = data.direction[b].astype(np.float64)  # (k, 2, H, W), (0, 0) without motion
        sums["direction"] += d.sum(axis=0)
    k = max(len(idx), 1)
    if not gated:
        return {key: v / k for key, v in sums.items()}
    seen = n > 0
    out = {}
    for key in ("flow", "entropy"):
        cond = np.divide(sums[key], n, out=np.zeros((h, w)), where=seen)
        cond[~seen] = cond[seen].mean() if seen.any() else 0.5
        out[key] = cond
    out["direction"] = np.divide(sums["direction"], n, out=np.zeros((2, h, w)),
                                 where=seen[None])
    out["motion"] = n / k
    if direction_bins:
        out["direction"] = dominant_bin_shares(data, idx, direction_bins)
    return out


def dominant_bin_shares(data: TrainingData, idx, bins: int) -> np.ndarray:
    """``(bins, H, W)``: per cell, the share of each bin among the dominant directions of the
    samples ``idx`` that see motion there, add-one smoothed (uniform where none does)."""
    from egomod.metrics import direction_classes

    idx = np.asarray(idx)
    counts = np.ones((bins,) + data.valid.shape[1:])  # add-one smoothing
    for s in range(0, len(idx), 256):  # chunks: the arrays are (K, H, W) each
        b = idx[s:s + 256]
        cls = np.where(data.valid[b], direction_classes(data.direction[b], bins=bins), -1)
        for c in range(bins):
            counts[c] += (cls == c).sum(axis=0)
    return counts / counts.sum(axis=0, keepdims=True)


SCENE_HEAD_MAX_FEATURES = 16384
"""Largest flattened token width ``N·D`` the scene head fits (its ridge solves a square system
of that size: the world encoders' 256 × 16 = 4,096; a V-JEPA 2 clip's 3.2 million is not)."""

SCENE_HEAD_LAMBDAS = (1e2, 1e3, 1e4, 1e5)
"""Ridge penalties the scene head tries; the one with the lowest error on the validation
scenes' coefficients is kept (1e4 without validation scenes)."""


def scene_direction_fields(data: TrainingData, idx, bins: int) -> tuple[np.ndarray, list]:
    """``(S, B·H·W)`` direction fields of the scenes of samples ``idx``, and the scene names.

    A scene's field is the log of :func:`dominant_bin_shares` over its own samples: the
    scene-level counterpart of the direction prior (:func:`fit_prior`).
    """
    idx = np.asarray(idx)
    names = list(dict.fromkeys(data.scene[idx]))  # first-seen order
    fields = [np.log(dominant_bin_shares(data, idx[data.scene[idx] == n], bins)).ravel()
              for n in names]
    return np.stack(fields), names


def fit_scene_head(data: TrainingData, train_idx, val_idx, *, components: int, bins: int,
                   lambdas=SCENE_HEAD_LAMBDAS) -> dict:
    """Fit the scene head of ``ModelConfig.scene_components`` (closed form, like the prior).

    1. The training scenes' direction fields (:func:`scene_direction_fields`), centred over
       the ``S`` scenes, are decomposed ``U Σ Vᵀ``; the top ``K = components`` components,
       scaled to one standard deviation of the scenes along each, are the head's ``fields``,
       and each training sample's target is its scene's coefficients (unit variance over the
       scenes).
    2. A ridge regression from the sample's flattened tokens (standardised over the training
       samples) to those coefficients; ``λ`` from ``lambdas``, scored on the validation
       scenes' own fields projected on the components.
    3. The weights are rescaled so that each coefficient has unit variance over the training
       samples: the ridge's shrunk estimate would barely move the logits, and the route
       needs the decision (benchmarks/results/follow_the_clip).

    Returns
    -------
    dict
        ``mean``, ``scale`` (N·D,), ``weights`` (N·D, K), ``fields`` (K, B, H, W) for
        :meth:`egomod.model.EgoMoD.set_scene_head`, and ``info``: ``lambda``, ``val_r2``
        (per component, on the validation samples; empty without them), ``explained``
        (share of the scenes' variance per component).

    Raises
    ------
    ConfigError
        ``K`` not below the number of training scenes, or tokens too wide
        (:data:`SCENE_HEAD_MAX_FEATURES`).
    """
    train_idx, val_idx = np.asarray(train_idx), np.asarray(val_idx)
    k = int(components)
    n_feat = int(np.prod(data.tokens.shape[1:]))
    if n_feat > SCENE_HEAD_MAX_FEATURES:
        raise ConfigError(f"scene_components: the flattened tokens are {n_feat} wide, the "
                          f"scene head fits at most {SCENE_HEAD_MAX_FEATURES} (a world encoder)")
    fields, names = scene_direction_fields(data, train_idx, bins)
    if not 0 < k < len(names):
        raise ConfigError(f"scene_components = {k} needs at least {max(k, 0) + 1} training "
                          f"scenes (K components of their differences), the dataset has "
                          f"{len(names)}")
    centre = fields.mean(axis=0)
    _, sv, vt = np.linalg.svd(fields - centre, full_matrices=False)
    sd = sv[:k] / math.sqrt(len(names))  # one standard deviation of the scenes along each
    sd = np.where(sd > 0, sd, 1.0)

    def coefficients(f, n):  # each scene's coefficients on the components, by name
        return dict(zip(n, (f - centre) @ vt[:k].T / sd, strict=True))

    coef = coefficients(fields, names)

    x = data.tokens[train_idx].reshape(len(train_idx), -1).astype(np.float64)
    mean = x.mean(axis=0)
    scale = x.std(axis=0) + 1e-6
    x = (x - mean) / scale
    z = np.stack([coef[n] for n in data.scene[train_idx]])
    gram, xtz = x.T @ x, x.T @ z
    lam, r2 = 1e4, np.zeros(0)
    if len(val_idx):
        vcoef = coefficients(*scene_direction_fields(data, val_idx, bins))
        xv = (data.tokens[val_idx].reshape(len(val_idx), -1) - mean) / scale
        zv = np.stack([vcoef[n] for n in data.scene[val_idx]])
        best = math.inf
        for cand in lambdas:
            w = np.linalg.solve(gram + cand * np.eye(len(gram)), xtz)
            err = ((xv @ w - zv) ** 2).mean(axis=0)
            if err.mean() < best:
                best, lam = float(err.mean()), float(cand)
                r2 = 1.0 - err / np.maximum((zv ** 2).mean(axis=0), 1e-12)
    w = np.linalg.solve(gram + lam * np.eye(len(gram)), xtz)
    w /= np.maximum((x @ w).std(axis=0), 1e-12)
    return {"mean": mean, "scale": scale, "weights": w,
            "fields": (vt[:k] * sd[:, None]).reshape((k, bins) + data.valid.shape[1:]),
            "info": {"lambda": lam, "val_r2": [float(v) for v in r2],
                     "explained": [float(v) for v in (sv[:k] ** 2 / (sv ** 2).sum())]}}


def _evaluate_loss(model, data: TrainingData, idx, batch_size, loss_cfg, device) -> dict:
    import torch

    from egomod.losses import egomod_loss

    model.eval()
    sums: dict[str, float] = {}
    n = 0
    with torch.no_grad():
        for s in range(0, len(idx), batch_size):
            b = idx[s:s + batch_size]
            tokens, poses, target = _batch(data, b, device)
            pred = model(tokens, poses)
            total, parts = egomod_loss(pred, target, loss_cfg)
            mae = (pred["flow"] - target["flow"]).abs().mean()
            for k, v in {"loss": total, "flow_mae": mae, **parts}.items():
                sums[k] = sums.get(k, 0.0) + float(v) * len(b)
            n += len(b)
    return {k: v / max(n, 1) for k, v in sums.items()}


def train(
    data_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    config: TrainConfig,
    *,
    resume: bool = False,
    force: bool = False,
    ddp: bool = False,
    progress: bool = True,
) -> dict:
    """Train EgoMoD; returns the final metrics row. See the module doc for what is written.

    Parameters
    ----------
    data_dir
        A dataset folder (``egomod simulate``).
    out_dir
        Run folder: new, or one without a run (no ``checkpoint.pt``/``best.pt``); with
        ``resume`` it must hold a ``checkpoint.pt`` of the same config and dataset site.
    config
        The run's :class:`TrainConfig`.
    resume
        Continue from ``out_dir/checkpoint.pt`` (the next epoch).
    force
        Start over in a folder that holds a run: its :data:`RUN_FILES` are removed first.
    ddp
        Run as one process of a ``torchrun`` group (gloo on CPU, NCCL on GPUs); rank 0 holds
        the folder's lock.

    Raises
    ------
    egomod.errors.LockedError
        Another process is writing ``out_dir``.
    egomod.errors.CheckpointError
        ``out_dir`` holds a run and neither ``resume`` nor ``force`` is given; or, resuming,
        its checkpoint is of another config, grid or site (hash) than the dataset's.
    """
    import torch

    from egomod.encoders import encoder_from_config
    from egomod.losses import LossConfig, egomod_loss
    from egomod.model import EgoMoD, ModelConfig
    from egomod.sim.dataset import Dataset

    if resume and force:
        raise InvalidArgumentError("give --resume (continue the run) or --force (start it "
                                   "over), not both")
    dist = _Dist(ddp)
    lock = contextlib.ExitStack()
    try:
        ds = Dataset(data_dir)
        out = Path(out_dir)
        refused = None
        if dist.main:
            try:
                lock.enter_context(exclusive_lock(out, what="egomod train"))
            except LockedError as exc:
                refused = exc
        # every rank learns of rank 0's refusal (else they would wait for it forever)
        if dist.mean(0.0 if refused is None else 1.0) > 0:
            raise refused or LockedError(f"{out}: rank 0 could not lock it")
        _check_run_dir(out, resume=resume, force=force)
        if force and dist.main:
            for name in RUN_FILES:
                with contextlib.suppress(FileNotFoundError):
                    (out / name).unlink()
        grid = ds.grid()
        encoder = encoder_from_config(_site_encoder(config.encoder, ds))
        split = ds.splits  # by whole scene: validation clips are not near-copies of training
        if dist.main:  # one process fills the feature cache; the others then read it
            from egomod.encoders import encode_dataset

            encode_dataset(ds.path, encoder, progress=progress)
        dist.barrier()
        data = load_training_data(ds, encoder, config.horizon_s, split["train"] + split["val"])
        is_val = np.isin(data.scene, split["val"])
        val_idx, train_idx = np.flatnonzero(is_val), np.flatnonzero(~is_val)
        if len(train_idx) < config.batch_size:
            raise DatasetError(
                f"{data_dir}: only {len(train_idx)} training samples for batch size "
                f"{config.batch_size}"
            )
        if config.batch_size % dist.world:
            raise ConfigError(
                f"batch_size {config.batch_size} must be divisible by the {dist.world} processes"
            )
        per_rank = config.batch_size // dist.world
        model_cfg = ModelConfig.preset(config.preset, grid=grid, token_grid=encoder.grid,
                                       token_dim=encoder.dim, **config.model)
        loss_cfg = LossConfig(**config.loss)
        torch.manual_seed(config.seed)  # identical initial weights on every rank
        model = EgoMoD(model_cfg)
        if model_cfg.prior:  # the Mean-MoD of the train scenes: where the model starts
            model.set_prior(**fit_prior(data, train_idx, gated=model_cfg.gate,
                                        direction_bins=model_cfg.direction_bins))
        scene_head = None
        if model_cfg.scene_components:  # fitted once, like the prior, and stored in the model
            scene_head = fit_scene_head(data, train_idx, val_idx,
                                        components=model_cfg.scene_components,
                                        bins=model_cfg.direction_bins)
            model.set_scene_head(**{k: v for k, v in scene_head.items() if k != "info"})
        model = model.to(dist.device)
        opt = torch.optim.AdamW(model.parameters(), lr=config.lr, eps=config.adam_eps,
                                weight_decay=config.weight_decay)
        steps_per_epoch = len(train_idx) // config.batch_size  # drop_last: equal global batches
        total_steps = steps_per_epoch * config.epochs
        sched = torch.optim.lr_scheduler.LambdaLR(
            opt, lambda s: max(0.0, 1.0 - s / total_steps) ** config.lr_power)
        history: list[dict] = []
        start_epoch = 0
        best = math.inf
        if resume:
            ck = load_checkpoint(out / "checkpoint.pt", grid=grid)
            _check_same_site(ck, ds, out)
            if ck["train"] != config.to_dict():
                diff = sorted(k for k in config.to_dict()
                              if ck["train"].get(k) != config.to_dict()[k])
                raise CheckpointError(
                    f"{out / 'checkpoint.pt'}: was trained with another config "
                    f"(first difference: {diff[0]!r}); resume with the same settings"
                )
            model.load_state_dict(ck["model_state"])
            opt.load_state_dict(ck["optimizer_state"])
            sched.load_state_dict(ck["scheduler_state"])
            start_epoch = ck["epoch"] + 1
            history = ck["history"]
            best = min((h["val_loss"] for h in history), default=math.inf)
        net = model
        if ddp:
            net = torch.nn.parallel.DistributedDataParallel(model)
        payload_base = {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "site": ds.manifest["site"],
            "site_hash": ds.site_hash,
            "dataset": str(Path(data_dir)),
            "dataset_manifest_sha": {k: v["sha256"] for k, v in ds.manifest["shards"].items()},
            "test_scene": ds.test_scene,
            "splits": split,
            "grid": grid.to_dict(),
            "bins": ds.config.bins,
            "horizon_s": config.horizon_s,
            "camera_size": list(ds.load_shard(ds.scenes[0], ["frames"])["frames"].shape[2:4]),
            "normalisation": {
                "flow_scale": float(
                    ds.manifest["normalisation"]["flow_scale"][f"{config.horizon_s:g}"]),
                "entropy_scale": float(ds.manifest["normalisation"]["entropy_scale"]),
            },
            "encoder": encoder.to_dict(),
            "encoder_version": encoder.version,  # its tokens change with it (Predictor)
            "model_config": model_cfg.to_dict(),
            "loss_config": asdict(loss_cfg),
            "train": config.to_dict(),
            "git_sha": git_sha(),
        }
        if scene_head is not None:
            payload_base["scene_head"] = scene_head["info"]
        if dist.main:
            with atomic_write(out / "config.json", "w") as fh:
                json.dump({k: v for k, v in payload_base.items()
                           if k not in ("dataset_manifest_sha",)}, fh, indent=1)
        step = start_epoch * steps_per_epoch
        bar = None
        if progress and dist.main:
            from tqdm import tqdm

            bar = tqdm(total=total_steps, initial=step, unit="step", desc="train")
        row: dict = history[-1] if history else {}
        if model_cfg.prior and not resume and len(val_idx):
            # the untrained model *is* the prior: an epoch must beat it to become best.pt
            best = _evaluate_loss(model, data, val_idx, 32, loss_cfg, dist.device)["loss"]
            payload_base["prior_val_loss"] = best  # every checkpoint of the run records it
            if dist.main:
                save_checkpoint(out / "best.pt", {**payload_base, "epoch": -1, "history": [],
                                                  "model_state": model.state_dict(),
                                                  "optimizer_state": None,
                                                  "scheduler_state": None})
        for epoch in range(start_epoch, config.epochs):
            t_epoch = time.perf_counter()
            net.train()
            order = np.random.default_rng([config.seed, epoch]).permutation(train_idx)
            run_loss = 0.0
            for k in range(steps_per_epoch):
                glob = order[k * config.batch_size:(k + 1) * config.batch_size]
                # Augment the *global* batch with one generator, then take this rank's slice:
                # a DDP run sees exactly the inputs of a single-process run.
                gen = torch.Generator().manual_seed(
                    int(np.random.default_rng([config.seed, epoch, k]).integers(2**62)))
                tokens, poses, target = _batch(data, glob, torch.device("cpu"))
                tokens, poses = augment(tokens, poses, config, gen)
                mine = slice(dist.rank * per_rank, (dist.rank + 1) * per_rank)
                tokens, poses = tokens[mine].to(dist.device), poses[mine].to(dist.device)
                target = {key: v[mine].to(dist.device) for key, v in target.items()}
                # dropout inside the transformer draws from torch's global generator
                torch.manual_seed(int(np.random.default_rng(
                    [config.seed, epoch, k, dist.rank]).integers(2**62)))
                pred = net(tokens, poses)
                loss, _ = egomod_loss(pred, target, loss_cfg)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                sched.step()
                run_loss += float(loss.detach())
                step += 1
                if bar is not None:
                    bar.update()
                    bar.set_postfix(epoch=epoch, loss=f"{float(loss.detach()):.4f}")
            val = _evaluate_loss(model, data, val_idx, 32, loss_cfg, dist.device) \
                if len(val_idx) else {}
            row = {
                "epoch": epoch,
                "step": step,
                "lr": sched.get_last_lr()[0],
                "train_loss": dist.mean(run_loss / steps_per_epoch),
                "val_loss": val.get("loss", float("nan")),
                "val_flow_mae": val.get("flow_mae", float("nan")),
                **{f"val_{k}": v for k, v in val.items() if k not in ("loss", "flow_mae")},
                "seconds": round(time.perf_counter() - t_epoch, 2),
            }
            history.append(row)
            if dist.main:
                payload = {**payload_base, "epoch": epoch, "history": history,
                           "model_state": model.state_dict(),
                           "optimizer_state": opt.state_dict(),
                           "scheduler_state": sched.state_dict()}
                save_checkpoint(out / "checkpoint.pt", payload)
                if row["val_loss"] < best or not len(val_idx):
                    best = row["val_loss"]
                    save_checkpoint(out / "best.pt", {**payload, "optimizer_state": None,
                                                      "scheduler_state": None})
                _write_history(out, history)
        if bar is not None:
            bar.close()
        # Wait for rank 0 to finish writing: a rank that tears gloo down while its peer is
        # still connected can be aborted (SIGABRT) at exit. Not in `finally`: after an error
        # on one rank the others would wait here forever.
        dist.barrier()
        return row
    finally:
        lock.close()
        dist.close()


def _check_run_dir(out: Path, *, resume: bool, force: bool) -> None:
    """Refuse to train over a run in ``out`` unless told to continue it or start it over."""
    held = [name for name in ("checkpoint.pt", "best.pt") if (out / name).is_file()]
    if not held or resume or force:
        return
    if held[0] != "checkpoint.pt":  # a run killed before its first epoch ended, or trimmed
        raise CheckpointError(f"{out} already holds a run (best.pt, no checkpoint.pt to "
                              "resume); use --force to overwrite")
    try:
        ck = load_checkpoint(out / "checkpoint.pt")
        done, total = ck["epoch"] + 1, ck["train"].get("epochs")
        what = f"epoch {done} of {total}" + (", finished" if done == total else "")
    except (CheckpointError, KeyError, TypeError):
        what = "unreadable"
    raise CheckpointError(f"{out} already holds a run (checkpoint.pt, {what}); use --resume to "
                          "continue it or --force to overwrite")


def _check_same_site(ck: dict, ds, out: Path) -> None:
    """Refuse to resume a run on a dataset of another site, or of its site since edited.

    A checkpoint or dataset without ``site_hash`` (made before it was recorded) is checked by
    site name only.
    """
    theirs, ours = ck.get("site"), ds.manifest.get("site")
    old, new = ck.get("site_hash"), ds.site_hash
    if theirs != ours or (old is not None and new is not None and old != new):
        h_old = f" with hash {old[:12]}…" if old else ""
        h_new = f" with hash {new[:12]}…" if new else ""
        raise CheckpointError(
            f"{out} was trained on site {theirs!r}{h_old}; the dataset {ds.path} is of site "
            f"{ours!r}{h_new} (a different or edited site): use a new --out")


def _write_history(out: Path, history: list[dict]) -> None:
    with atomic_write(out / "metrics.json", "w") as fh:
        json.dump(history, fh, indent=1)
    keys = list(dict.fromkeys(k for row in history for k in row))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(history)
    with atomic_write(out / "metrics.csv", "w") as fh:
        fh.write(buf.getvalue())
