"""A learned person segmenter: the pixels of the people in an RGB frame, for ``egoflow``.

``egoflow``'s motion tests find what moved by itself, but a walker's flat-coloured body
matches itself from frame to frame, so its blobs are rarely whole bodies (pixel precision
0.44, recall 0.74 for the one-sided test; docs/encoders.md), and on a perfect mask of the
people the same read-out reaches the probe's target (the oracle row there). A real robot
runs a person detector or segmenter on its camera; this module is that, small enough to
train on the CPU in minutes from the simulator's own labels:

* :class:`SegmenterNet`: a three-level U-Net (``widths`` channels per level) from three
  consecutive frames ``f − 1, f, f + 1`` (9 channels: the neighbours let it use motion as
  well as appearance; at a clip's ends the missing one mirrored, :func:`neighbours`) to a
  person logit per pixel of frame ``f``;
* :class:`PersonSegmenter`: the trained net with the record of how it was trained; segments
  every frame of a clip, saves and loads itself (atomically; a file that is not one names
  itself in the error);
* :func:`train_person_segmenter`: trains one on a dataset's training scenes. The labels are
  the renderer's own pixels of the people (:meth:`egomod.sim.render.Renderer.walker_mask`,
  from each scene's crowd simulated again exactly as the dataset did): simulator internals
  at training time only, as any detector is trained on labelled images; at inference the
  segmenter sees the frames alone.

``egoflow`` uses it with ``mask="segmenter"`` (the site's shipped
``maps/<site>/person_segmenter.pt`` by default); ``egomod train-segmenter`` trains one.
"""

from __future__ import annotations

import io
import math
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from egomod.errors import ConfigError, InvalidArgumentError
from egomod.io import atomic_write

SEGMENTER_FORMAT = 1
"""Version of the file :meth:`PersonSegmenter.save` writes."""

DEFAULT_WIDTHS = (12, 24, 32)
"""Channels of the U-Net's three levels."""

SEGMENTER_FILE = "person_segmenter.pt"
"""A site's shipped segmenter: ``maps/<site>/person_segmenter.pt``."""


def _block(i: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(i, o, 3, padding=1), nn.ReLU(inplace=True),
                         nn.Conv2d(o, o, 3, padding=1), nn.ReLU(inplace=True))


class SegmenterNet(nn.Module):
    """Three-level U-Net: ``(B, 9, H, W)`` frames ``f − 1, f, f + 1`` in [−0.5, 0.5] →
    ``(B, H, W)`` person logits of frame ``f``. ``H`` and ``W`` must be multiples of 4."""

    def __init__(self, widths: Sequence[int] = DEFAULT_WIDTHS):
        super().__init__()
        a, b, c = (int(w) for w in widths)
        self.e1, self.e2, self.e3 = _block(9, a), _block(a, b), _block(b, c)
        self.d2, self.d1 = _block(c + b, b), _block(b + a, a)
        self.out = nn.Conv2d(a, 1, 1)
        self.pool = nn.MaxPool2d(2)
        self.up = nn.Upsample(scale_factor=2, mode="nearest")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x1 = self.e1(x)
        x2 = self.e2(self.pool(x1))
        x3 = self.e3(self.pool(x2))
        y2 = self.d2(torch.cat([self.up(x3), x2], 1))
        y1 = self.d1(torch.cat([self.up(y2), x1], 1))
        return self.out(y1)[:, 0]


def neighbours(f: int, frames: int) -> list[int]:
    """The frames the segmenter reads for frame ``f`` of a clip of ``frames``: ``f − 1, f,
    f + 1``, the missing one mirrored at the clip's ends (``1, 0, 1`` for the first frame,
    ``T − 2, T − 1, T − 2`` for the last), so that every frame has a mask."""
    before = f - 1 if f > 0 else f + 1
    after = f + 1 if f < frames - 1 else f - 1
    return [before, f, after]


def net_inputs(clips: np.ndarray, f: int):
    """``(B, T, H, W, 3)`` uint8 clips → ``(B, 9, H, W)`` float32 tensor of frames
    :func:`neighbours` of ``f``, scaled to [−0.5, 0.5]."""
    x = torch.from_numpy(np.ascontiguousarray(clips[:, neighbours(f, clips.shape[1])])
                         ).float().div_(255.0)
    b, t, h, w, c = x.shape
    return x.permute(0, 1, 4, 2, 3).reshape(b, t * c, h, w) - 0.5


class PersonSegmenter:
    """A trained :class:`SegmenterNet` and the record of its training.

    Parameters
    ----------
    net
        The network (eval mode is set here).
    widths
        Its channels per level.
    meta
        JSON-able record: the dataset, scenes, steps, seed, validation pixel scores.
    """

    def __init__(self, net, widths: Sequence[int], meta: dict[str, Any] | None = None):
        self.net = net.eval()
        self.widths = tuple(int(w) for w in widths)
        self.meta = dict(meta or {})

    def logits(self, clips: np.ndarray, f: int) -> np.ndarray:
        """``(B, H, W)`` float32 person logits of frame ``f`` (0 ≤ f ≤ T − 1; the first and
        last read their one neighbour twice, :func:`neighbours`) of ``clips`` ``(B, T, H, W,
        3)`` uint8, T ≥ 2."""
        clips = np.asarray(clips)
        if clips.ndim != 5 or clips.shape[-1] != 3 or clips.dtype != np.uint8:
            raise InvalidArgumentError(f"person segmenter: clips must be (B, T, H, W, 3) uint8, "
                                       f"got {clips.shape} {clips.dtype}")
        if clips.shape[1] < 2:
            raise InvalidArgumentError(f"person segmenter: a clip needs >= 2 frames, got "
                                       f"{clips.shape[1]}")
        if not 0 <= f <= clips.shape[1] - 1:
            raise InvalidArgumentError(f"person segmenter: frame {f} is not in a "
                                       f"{clips.shape[1]}-frame clip")
        if clips.shape[2] % 4 or clips.shape[3] % 4:
            raise InvalidArgumentError(f"person segmenter: frames must be a multiple of 4 px "
                                       f"high and wide, got {clips.shape[2]} x {clips.shape[3]}")
        with torch.no_grad():
            return self.net(net_inputs(clips, f)).numpy()

    def segment(self, clip: np.ndarray) -> np.ndarray:
        """``(T, H, W)`` bool: the people's pixels in each frame of ``clip`` ``(T, H, W, 3)``
        uint8 (logit > 0). (One frame per pass: batching the frames measured no faster.)"""
        clip = np.asarray(clip)
        if clip.ndim != 4 or len(clip) < 2:
            raise InvalidArgumentError(f"person segmenter: a clip must be (T >= 2, H, W, 3) "
                                       f"uint8, got {clip.shape} {clip.dtype}")
        out = np.zeros(clip.shape[:3], dtype=bool)
        for f in range(len(clip)):
            out[f] = self.logits(clip[None], f)[0] > 0
        return out

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> Path:
        """Write the segmenter to ``path`` atomically (temp file + rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        torch.save({"format": SEGMENTER_FORMAT, "widths": list(self.widths),
                    "state_dict": self.net.state_dict(), "meta": self.meta}, buf)
        with atomic_write(path) as fh:
            fh.write(buf.getbuffer())
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> PersonSegmenter:
        """Read a segmenter :meth:`save` wrote; ``ConfigError`` naming the file otherwise."""
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"person segmenter {path} does not exist (train one with "
                              f"`egomod train-segmenter --data DATASET --out {path}`)")
        try:
            d = torch.load(path, map_location="cpu", weights_only=True)
            if d.get("format") != SEGMENTER_FORMAT:
                raise ValueError(f"format {d.get('format')!r}, expected {SEGMENTER_FORMAT}")
            net = SegmenterNet(d["widths"])
            net.load_state_dict(d["state_dict"])
        except Exception as exc:  # any unreadable file is the same error for the user
            raise ConfigError(f"{path} is not a person segmenter file: {exc}") from None
        return cls(net, d["widths"], d.get("meta"))


# ---------------------------------------------------------------------- training
def scene_labels(data: str | os.PathLike, scene: str) -> tuple[np.ndarray, np.ndarray]:
    """A scene's frames and the renderer's masks of its people: ``(n, T, H, W, 3)`` uint8 and
    ``(n, T, H, W)`` bool, the crowd simulated again as the dataset did (a few seconds)."""
    from egomod.maps import Site
    from egomod.probe import dataset_crowd
    from egomod.sim.camera import CameraConfig
    from egomod.sim.dataset import Dataset, positions_at
    from egomod.sim.render import Renderer

    ds = Dataset(data)
    cfg = ds.config
    site = Site.load(cfg.site)
    camera = CameraConfig.from_dict({**CameraConfig.for_site(site.directory).to_dict(),
                                     **dict(cfg.camera)})
    renderer = Renderer.from_geometry(site.geometry, camera)
    crowd = dataset_crowd(ds, scene)
    sh = ds.load_shard(scene, ["frames", "frame_poses", "t_end"])
    dur, nf = cfg.clip_duration_s, cfg.clip_frames
    masks = np.zeros(sh["frames"].shape[:4], dtype=bool)
    for k, (poses, t_end) in enumerate(zip(sh["frame_poses"], sh["t_end"], strict=True)):
        t_frames = t_end - dur + dur * (np.arange(nf) + 1) / nf  # as the dataset rendered
        for f in range(nf):
            ids, xy = positions_at(crowd.data, crowd.record_dt, float(t_frames[f]))
            masks[k, f] = renderer.walker_mask(poses[f], xy, ids)
    return np.asarray(sh["frames"]), masks


def _blob_weights(mask: np.ndarray, small_blob_px: float) -> tuple[np.ndarray, np.ndarray]:
    """A label mask's people: ``(k, 2)`` the centroid ``(row, col)`` of each blob (8-connected),
    and ``(H, W)`` float32 pixel weights, ``max(1, small_blob_px / area)`` on a blob's pixels
    and 1 elsewhere, so that a far walker of a few pixels counts about as much as a near one
    (its foot row decides its range to within 1.5 m at 10 m)."""
    import cv2

    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask.astype(np.uint8),
                                                                   connectivity=8)
    weight = np.ones(mask.shape, dtype=np.float32)
    if n <= 1:
        return np.zeros((0, 2), dtype=np.int64), weight
    area = stats[:, cv2.CC_STAT_AREA].astype(np.float32)
    per_blob = np.maximum(1.0, small_blob_px / np.maximum(area, 1.0))
    per_blob[0] = 1.0  # the background
    weight = per_blob[labels].astype(np.float32)
    rows_cols = np.rint(centroids[1:, ::-1]).astype(np.int64)  # cv2 gives (x, y)
    return rows_cols, weight


def draw_window(rng: np.random.Generator, masks: np.ndarray, crop: int, small_blob_px: float
                ) -> tuple[int, int, int, int, np.ndarray]:
    """One training window of a scene: ``(clip, frame, row0, col0, weights)``.

    The clip and the frame are uniform over all of ``masks`` ``(n, T, H, W)``, the clip's
    first and last frames included (``egoflow`` reads them, their neighbour mirrored). With
    probability 0.6, if the frame shows anyone, the ``crop`` × ``crop`` window is placed
    around a random person's centroid (at least ``min(8, crop // 4)`` px inside it, where
    the frame allows): people cover ~3 % of a frame, and a draw per *person*, not per pixel,
    brings far walkers as often as near ones. Otherwise it is uniform over the frame.
    ``weights`` is the frame's ``(H, W)`` pixel weights (:func:`_blob_weights`), uncropped.
    """
    n, t, h, w = masks.shape
    margin = min(8, crop // 4)
    c, f = int(rng.integers(n)), int(rng.integers(t))
    blobs, weight = _blob_weights(masks[c, f], small_blob_px)
    if len(blobs) and rng.random() < 0.6:
        i, j = blobs[rng.integers(len(blobs))]
        i0 = int(np.clip(i - rng.integers(margin, crop - margin), 0, h - crop))
        j0 = int(np.clip(j - rng.integers(margin, crop - margin), 0, w - crop))
    else:
        i0, j0 = int(rng.integers(0, h - crop + 1)), int(rng.integers(0, w - crop + 1))
    return c, f, i0, j0, weight


def pixel_counts(seg: PersonSegmenter, frames: np.ndarray, masks: np.ndarray
                 ) -> tuple[int, int, int]:
    """``(true positives, false positives, false negatives)``: pixels of ``seg``'s masks of
    every frame of ``frames`` ``(n, T, H, W, 3)`` against ``masks`` ``(n, T, H, W)``."""
    tp = fp = fn = 0
    for f in range(frames.shape[1]):
        p = seg.logits(frames, f) > 0
        t = masks[:, f]
        tp += int((p & t).sum())
        fp += int((p & ~t).sum())
        fn += int((~p & t).sum())
    return tp, fp, fn


def pixel_scores(tp: int, fp: int, fn: int) -> dict[str, float]:
    """Pixel precision, recall and IoU from :func:`pixel_counts`' counts."""
    return {"precision": tp / max(tp + fp, 1), "recall": tp / max(tp + fn, 1),
            "iou": tp / max(tp + fp + fn, 1)}


def train_person_segmenter(
    data: str | os.PathLike,
    *,
    train_scenes: int = 40,
    train_offset: int = 0,
    val_scenes: int = 5,
    steps: int = 3000,
    batch: int = 16,
    crop: int = 64,
    lr: float = 3e-3,
    pos_weight: float = 3.0,
    small_blob_px: float = 100.0,
    widths: Sequence[int] = DEFAULT_WIDTHS,
    seed: int = 0,
    workers: int = 2,
    progress: bool = True,
) -> PersonSegmenter:
    """Train a :class:`PersonSegmenter` on ``train_scenes`` of a dataset's training scenes.

    Each step draws ``batch`` random ``crop`` × ``crop`` windows of random frames (a clip's
    first and last too, their neighbour mirrored, so that ``egoflow`` can read them: meta
    ``edge_frames``; 60 % of the windows around a random person's centroid: people cover ~3 %
    of a frame) with random left-right flips, and takes an Adam step (one-cycle schedule to
    ``lr``) on the pixels' binary cross-entropy, people weighted ``pos_weight``, and the pixels
    of a blob of fewer than ``small_blob_px`` pixels (a far walker) ``small_blob_px / area``
    times as much on top: every walker counts about the same, not every pixel. Scored
    afterwards on every frame of the first ``val_scenes`` validation scenes (pixel
    precision, recall, IoU; in ``meta``).

    Parameters
    ----------
    data
        A dataset folder (``egomod simulate``).
    train_scenes, train_offset
        Its training scenes ``train_offset … train_offset + train_scenes − 1`` (in the
        split's order). An offset keeps them apart from scenes something else fits on (the
        probe of ``benchmarks/probe_encoders.py`` fits on the first 40).
    val_scenes
        How many of its validation scenes to score on (may be 0).
    steps, batch, crop
        Optimiser steps, windows per step, window side [px] (a multiple of 4).
    widths
        The U-Net's channels per level, three integers >= 1 (default
        :data:`DEFAULT_WIDTHS`; the file records them).
    seed
        Seeds the window draws and torch's initialisation.
    workers
        Processes that simulate the scenes' crowds again for the labels.
    progress
        A progress bar on stderr.

    Raises
    ------
    ConfigError
        For a bad setting (named) or a dataset without enough scenes.
    """
    from tqdm.auto import tqdm

    from egomod.sim.dataset import Dataset

    for name, v, lo in (("train_scenes", train_scenes, 1), ("train_offset", train_offset, 0),
                        ("val_scenes", val_scenes, 0),
                        ("steps", steps, 1), ("batch", batch, 1), ("crop", crop, 4),
                        ("workers", workers, 1)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ConfigError(f"train_person_segmenter: {name} must be an integer >= {lo}, "
                              f"got {v!r}")
    if crop % 4:
        raise ConfigError(f"train_person_segmenter: crop must be a multiple of 4, got {crop}")
    for name, v in (("lr", lr), ("pos_weight", pos_weight), ("small_blob_px", small_blob_px)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                math.isfinite(v) and v > 0):
            raise ConfigError(f"train_person_segmenter: {name} must be > 0, got {v!r}")
    if (isinstance(widths, (str, bytes)) or not isinstance(widths, Sequence)
            or len(widths) != 3 or any(isinstance(w, bool) or not isinstance(w, int) or w < 1
                                       for w in widths)):
        raise ConfigError("train_person_segmenter: widths must be three integers >= 1 (the "
                          f"U-Net's channels per level), got {widths!r}")
    ds = Dataset(data)
    split = ds.splits
    if (len(split["train"]) < train_offset + train_scenes
            or len(split["val"]) < val_scenes):
        raise ConfigError(f"{ds.path}: asked for train scenes {train_offset} … "
                          f"{train_offset + train_scenes - 1} and {val_scenes} val scenes, "
                          f"the dataset has {len(split['train'])} / {len(split['val'])}")
    scenes = (split["train"][train_offset:train_offset + train_scenes]
              + split["val"][:val_scenes])
    t0 = time.perf_counter()
    bar = tqdm(total=len(scenes), desc="labels (crowds again)", disable=not progress)
    labelled = []
    with ProcessPoolExecutor(workers) if workers > 1 else nullcontext() as pool:
        mapper = pool.map if pool is not None else map
        for out in mapper(scene_labels, [str(ds.path)] * len(scenes), scenes):
            labelled.append(out)
            bar.update()
    bar.close()
    train, val = labelled[:train_scenes], labelled[train_scenes:]
    h, w = train[0][0].shape[2:4]
    if crop > min(h, w):
        raise ConfigError(f"train_person_segmenter: crop {crop} px is larger than the "
                          f"{h} x {w} px frames")
    n_frames = train[0][0].shape[1]
    if n_frames < 2:
        raise ConfigError(f"{ds.path}: clips of {n_frames} frame have no neighbour frame")

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = SegmenterNet(widths)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps)
    losses = []
    bar = tqdm(range(steps), desc="segmenter", disable=not progress)
    for _ in bar:
        xs, ys, ws = [], [], []
        for _ in range(batch):
            frames, masks = train[rng.integers(len(train))]
            c, f, i0, j0, weight = draw_window(rng, masks, crop, small_blob_px)
            xs.append(net_inputs(frames[c:c + 1, :, i0:i0 + crop, j0:j0 + crop], f))
            ys.append(torch.from_numpy(masks[c, f, i0:i0 + crop, j0:j0 + crop].copy())[None])
            ws.append(torch.from_numpy(weight[i0:i0 + crop, j0:j0 + crop].copy())[None])
        x, y, wt = torch.cat(xs), torch.cat(ys).float(), torch.cat(ws)
        if rng.random() < 0.5:  # a mirrored corridor is as plausible as the corridor
            x, y, wt = x.flip(-1), y.flip(-1), wt.flip(-1)
        per_px = torch.nn.functional.binary_cross_entropy_with_logits(
            net(x), y, weight=wt, pos_weight=torch.tensor(float(pos_weight)),
            reduction="none")
        loss = per_px.mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(loss.item())
        bar.set_postfix(loss=f"{np.mean(losses[-50:]):.4f}")
    bar.close()
    meta = {
        "dataset": str(ds.path.name), "site": ds.config.site,
        "train_scenes": scenes[:train_scenes], "val_scenes": scenes[train_scenes:],
        "steps": steps, "batch": batch, "crop": crop, "lr": lr, "pos_weight": pos_weight,
        "small_blob_px": small_blob_px,
        "edge_frames": True,  # trained on every frame, the ends with a mirrored neighbour
        "seed": seed, "frame_px": [int(h), int(w)],
        "first_loss": float(np.mean(losses[:10])),  # means over 10 steps
        "final_loss": float(np.mean(losses[-10:])),
        "train_seconds": round(time.perf_counter() - t0, 1),
    }
    seg = PersonSegmenter(net, widths, meta)
    if val:
        counts = np.sum([pixel_counts(seg, fr, m) for fr, m in val], axis=0)
        seg.meta["val"] = pixel_scores(*(int(c) for c in counts))
    return seg
