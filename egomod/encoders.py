"""Frozen video encoders behind one interface, and the feature cache (paper §III-C, §IV).

EgoMoD never trains its video encoder: a clip of ``T = 8`` RGB frames becomes ``N = g·g``
tokens of width ``D`` once, and the network learns on those tokens. This module holds

* :class:`VideoEncoder`, the interface: ``encode(clip (T, H, W, 3) uint8) -> (N, D) float32``
  and ``encode_batch(clips (B, T, H, W, 3)) -> (B, N, D)``; tokens are in row-major order of
  a ``g × g`` spatial layout (token ``n`` sits at row ``n // g``, column ``n % g``; row 0 is
  the *top* of the image);
* :class:`FlowStatsEncoder` (``"flowstats"``, the default): dense Farneback optical flow and
  appearance statistics pooled on an 8 × 8 patch grid, 64 channels, no weights;
* :class:`VJEPA2Encoder` (``"vjepa2"``): the paper's V-JEPA 2 backbone through
  ``transformers``, from a *local* checkpoint directory only (nothing is ever downloaded);
* :func:`make_encoder` / :func:`encoder_from_config`: build an encoder from its name and
  config, so that a checkpoint rebuilds its encoder from the file alone
  (``encoder_from_config(enc.to_dict())``);
* the feature cache: :func:`encode_dataset` computes the tokens of every clip of a dataset
  once, under ``<dataset>/features/<cache_key>/``; :func:`load_features` reads them back.

See ``docs/encoders.md`` for the channel table of ``flowstats`` and the measured speed.
"""

from __future__ import annotations

import abc
import hashlib
import json
import math
import os
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from egomod.config import from_mapping
from egomod.errors import CheckpointError, ConfigError, DatasetError, InvalidArgumentError
from egomod.io import atomic_write, git_sha

__all__ = [
    "VideoEncoder",
    "FlowStatsConfig",
    "FlowStatsEncoder",
    "FLOWSTATS_CHANNELS",
    "VJEPA2EncoderConfig",
    "VJEPA2Encoder",
    "tokens_to_grid",
    "ENCODERS",
    "make_encoder",
    "encoder_from_config",
    "cache_key",
    "features_dir",
    "encode_dataset",
    "load_features",
    "FEATURES_DIR",
    "FEATURE_DTYPE",
]

FEATURES_DIR = "features"
"""Sub-folder of a dataset directory that holds the feature caches."""

FEATURE_DTYPE = np.dtype("<f2")
"""Storage type of cached features: float16 halves the disk and page-cache footprint (a V-JEPA
2 scene of 185 clips is 1.2 GB in float16); :func:`load_features` returns float32."""

META = "meta.json"
META_FORMAT = "egomod.features"
META_VERSION = 1

_FLOAT16_MAX = float(np.finfo(np.float16).max)


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) \
        and math.isfinite(float(v))


def _canonical_json(d: Mapping[str, Any]) -> str:
    return json.dumps(d, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _config_from_mapping(cls, d: Mapping[str, Any], where: str):
    """Build the frozen dataclass ``cls`` from ``d``; unknown keys are a ConfigError."""
    return from_mapping(cls, d, where=where)


# ---------------------------------------------------------------------- the interface
class VideoEncoder(abc.ABC):
    """A frozen video encoder: one clip ``(T, H, W, 3)`` uint8 RGB → ``(N, D)`` float32 tokens.

    Attributes
    ----------
    name : str
        Registry name (:data:`ENCODERS`), the ``"name"`` of :meth:`to_dict`.
    frames : int
        Frames per clip ``T`` the encoder takes (the paper's ``f = 8``).
    grid : int
        Token grid side ``g``; ``N = g·g`` tokens in row-major order of a ``g × g`` layout.
    dim : int
        Token width ``D``.
    config : dict
        JSON-able, resolved: everything that changes the output.

    Subclasses implement :meth:`_encode_batch` on validated input and set ``frames``,
    ``grid``, ``dim`` and ``config``.
    """

    name: ClassVar[str] = ""
    location_keys: ClassVar[tuple[str, ...]] = ()
    """Config keys that say *where* something is (a weights folder), not what it computes:
    left out of :func:`cache_key`, so moving a checkpoint does not invalidate a cache."""

    frames: int
    grid: int
    dim: int

    @property
    @abc.abstractmethod
    def config(self) -> dict[str, Any]:
        """The resolved, JSON-able configuration (everything that changes the output)."""

    @property
    def tokens(self) -> int:
        """``N = g·g``."""
        return self.grid * self.grid

    def to_dict(self) -> dict[str, Any]:
        """``{"name": ..., **config}``; :func:`encoder_from_config` rebuilds the encoder."""
        return {"name": self.name, **self.config}

    def identity(self) -> dict[str, Any]:
        """What :func:`cache_key` hashes: :meth:`to_dict` without :attr:`location_keys`."""
        return {k: v for k, v in self.to_dict().items() if k not in self.location_keys}

    def encode(self, clip: np.ndarray) -> np.ndarray:
        """Tokens of one clip.

        Parameters
        ----------
        clip : ndarray of uint8, shape (T, H, W, 3)
            RGB frames, oldest first; ``T == frames``; any ``H, W`` (resized internally).

        Returns
        -------
        ndarray of float32, shape (N, D)

        Raises
        ------
        InvalidArgumentError
            Wrong number of dimensions, frames or channels, or a dtype other than uint8.
        """
        clip = self._validate(clip, batch=False)
        return self._run(clip[None])[0]

    def encode_batch(self, clips: np.ndarray) -> np.ndarray:
        """Tokens of a batch of clips.

        Parameters
        ----------
        clips : ndarray of uint8, shape (B, T, H, W, 3)

        Returns
        -------
        ndarray of float32, shape (B, N, D)
        """
        return self._run(self._validate(clips, batch=True))

    def _run(self, clips: np.ndarray) -> np.ndarray:
        if len(clips) == 0:
            return np.zeros((0, self.tokens, self.dim), dtype=np.float32)
        out = self._encode_batch(clips)
        if out.shape != (len(clips), self.tokens, self.dim) or out.dtype != np.float32:
            raise RuntimeError(  # a bug in the subclass, not bad input
                f"{self.name}: produced {out.dtype} {out.shape}, expected float32 "
                f"{(len(clips), self.tokens, self.dim)}")
        return out

    def _validate(self, clips: np.ndarray, *, batch: bool = True) -> np.ndarray:
        """Check a batch ``(B, T, H, W, 3)`` (or one clip ``(T, H, W, 3)``) of uint8 RGB."""
        clips = np.asarray(clips)
        what = "clips must have shape (B, T, H, W, 3)" if batch else \
            "a clip must have shape (T, H, W, 3)"
        if clips.dtype != np.uint8:
            raise InvalidArgumentError(
                f"{self.name}: frames must be uint8 RGB (0..255), got dtype {clips.dtype}")
        if clips.ndim != (5 if batch else 4) or clips.shape[-1] != 3:
            raise InvalidArgumentError(f"{self.name}: {what}, got shape {clips.shape}")
        frames = clips.shape[1 if batch else 0]
        if frames != self.frames:
            raise InvalidArgumentError(
                f"{self.name}: {what} with T = {self.frames} frames, got {frames} frames "
                f"(shape {clips.shape})")
        if clips.shape[-3] < 1 or clips.shape[-2] < 1:
            raise InvalidArgumentError(f"{self.name}: empty frames, shape {clips.shape}")
        return np.ascontiguousarray(clips)

    @abc.abstractmethod
    def _encode_batch(self, clips: np.ndarray) -> np.ndarray:
        """``(B, T, H, W, 3)`` uint8 (validated, contiguous, B ≥ 1) → ``(B, N, D)`` float32."""

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(grid={self.grid}, dim={self.dim}, frames={self.frames}, "
                f"key={cache_key(self)!r})")


# ---------------------------------------------------------------------- flowstats
FLOWSTATS_DIM = 64

_FINE = (
    # name, what (units before scaling)
    ("dx", "mean horizontal flow over the clip, + = rightwards [px/frame]"),
    ("dy", "mean vertical flow over the clip, + = downwards [px/frame]"),
    ("dx_first", "mean horizontal flow over the first ceil((T-1)/2) fields [px/frame]"),
    ("dy_first", "mean vertical flow over the first ceil((T-1)/2) fields [px/frame]"),
    ("dx_second", "mean horizontal flow over the last ceil((T-1)/2) fields [px/frame]"),
    ("dy_second", "mean vertical flow over the last ceil((T-1)/2) fields [px/frame]"),
    ("mag_mean", "mean flow magnitude [px/frame]"),
    ("mag_std", "std of the flow magnitude over the patch's pixels and the fields [px/frame]"),
    ("moving", "share of pixels whose flow magnitude exceeds moving_px [0..1]"),
    ("tdiff", "temporal difference energy: mean |grey(t+1) - grey(t)| [0..1 of 255]"),
    ("rdx", "mean residual horizontal flow (flow minus the field's median) [px/frame]"),
    ("rdy", "mean residual vertical flow [px/frame]"),
    ("rmag_mean", "mean residual flow magnitude [px/frame]"),
    ("rmoving", "share of pixels whose residual magnitude exceeds moving_px [0..1]"),
    *((f"rhist_{b}", f"residual flow direction histogram, bin {b}: centred on {45 * b} deg of "
       "atan2(dy, dx), y down (90 deg = downwards); magnitude-weighted mean [px/frame]")
      for b in range(8)),
    ("r_last", "mean red of the last frame [0..1]"),
    ("g_last", "mean green of the last frame [0..1]"),
    ("b_last", "mean blue of the last frame [0..1]"),
    ("r_clip", "mean red over the clip [0..1]"),
    ("g_clip", "mean green over the clip [0..1]"),
    ("b_clip", "mean blue over the clip [0..1]"),
    ("grey_std", "std of the grey level of the last frame [0..1]"),
    ("edges", "edge density: mean Sobel gradient magnitude of the last frame, /4 [0..~1.4]"),
    ("saturation", "mean HSV saturation of the last frame [0..1]"),
)
N_FINE = len(_FINE)  # 31

FLOWSTATS_CHANNELS: tuple[tuple[str, str], ...] = (
    *_FINE,
    *((f"ctx_{n}", f"3x3-patch neighbourhood mean of channel {i} ({n})")
      for i, (n, _) in enumerate(_FINE)),
    ("u", "patch centre column, -1 (left) .. +1 (right)"),
    ("v", "patch centre row, -1 (top) .. +1 (bottom)"),
)
"""``(name, meaning)`` of the 64 ``flowstats`` channels, in order (before scaling)."""

assert len(FLOWSTATS_CHANNELS) == FLOWSTATS_DIM


_FLOWSTATS_REALS = ("pyr_scale", "poly_sigma", "moving_px", "flow_scale_px", "hist_scale_px",
                    "tdiff_scale", "colour_mean", "colour_scale", "grey_std_scale", "edge_scale",
                    "saturation_scale")


@dataclass(frozen=True)
class FlowStatsConfig:
    """Everything that changes the output of :class:`FlowStatsEncoder` (its ``config``).

    Attributes
    ----------
    frames : int
        Frames per clip ``T`` (≥ 2; flow is computed between consecutive frames, ``T − 1``
        fields).
    grid : int
        Patch grid side ``g`` (``N = g·g`` tokens); must divide ``work_size``.
    work_size : int
        Frames are resized (``INTER_AREA``) to ``work_size × work_size`` [px] before anything
        else; all pixel quantities are in pixels of this size.
    pyr_scale, levels, winsize, iterations, poly_n, poly_sigma : Farneback parameters
        Passed to ``cv2.calcOpticalFlowFarneback`` (flags 0). ``winsize`` 9 gave the lowest
        photometric warp error on the hospital set at 64 px.
    moving_px : float
        Flow magnitude above which a pixel counts as moving [px/frame].
    flow_scale_px : float
        Divides every flow channel [px/frame] (dx…mag_std, rdx…rmag_mean).
    hist_scale_px : float
        Divides the 8 residual direction-histogram bins [px/frame] (they sum to rmag_mean).
    tdiff_scale : float
        Divides the temporal difference energy.
    colour_mean, colour_scale : float
        Colour channels in [0, 1] become ``(c − colour_mean) / colour_scale``.
    grey_std_scale, edge_scale, saturation_scale : float
        Divide grey_std, edges and saturation.

    The scales are fixed constants (chosen once so that each channel's spread on the hospital
    set is of order 1), never fitted to the data being encoded: the encoder stays frozen.
    """

    frames: int = 8
    grid: int = 8
    work_size: int = 64
    pyr_scale: float = 0.5
    levels: int = 3
    winsize: int = 9
    iterations: int = 3
    poly_n: int = 5
    poly_sigma: float = 1.1
    moving_px: float = 1.0
    flow_scale_px: float = 2.0
    hist_scale_px: float = 1.0
    tdiff_scale: float = 0.03
    colour_mean: float = 0.5
    colour_scale: float = 0.25
    grey_std_scale: float = 0.1
    edge_scale: float = 0.05
    saturation_scale: float = 0.25

    def __post_init__(self) -> None:
        for key in ("frames", "grid", "work_size", "levels", "winsize", "iterations", "poly_n"):
            v = getattr(self, key)
            if not (_is_int(v) and v >= 1):
                raise ConfigError(f"flowstats config: {key} must be a positive integer, got {v!r}")
            object.__setattr__(self, key, int(v))
        for key in _FLOWSTATS_REALS:
            v = getattr(self, key)
            if not _is_real(v):
                raise ConfigError(f"flowstats config: {key} must be a finite number, got {v!r}")
            object.__setattr__(self, key, float(v))
        if self.frames < 2:
            raise ConfigError(f"flowstats config: frames must be >= 2 (flow needs two frames), "
                              f"got {self.frames}")
        if self.work_size % self.grid:
            raise ConfigError(f"flowstats config: grid {self.grid} must divide work_size "
                              f"{self.work_size} (equal square patches)")
        if not (0 < self.pyr_scale < 1):
            raise ConfigError(f"flowstats config: pyr_scale must be in (0, 1), got "
                              f"{self.pyr_scale}")
        if self.poly_n not in (5, 7):
            raise ConfigError(f"flowstats config: poly_n must be 5 or 7, got {self.poly_n}")
        positive = ("poly_sigma", "flow_scale_px", "hist_scale_px", "tdiff_scale",
                    "colour_scale", "grey_std_scale", "edge_scale", "saturation_scale")
        for key in positive:
            if getattr(self, key) <= 0:
                raise ConfigError(f"flowstats config: {key} must be > 0, got "
                                  f"{getattr(self, key)}")
        if self.moving_px < 0:
            raise ConfigError(f"flowstats config: moving_px must be >= 0, got {self.moving_px}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, where: str = "flowstats config"
                  ) -> FlowStatsConfig:
        return _config_from_mapping(cls, d, where)


class FlowStatsEncoder(VideoEncoder):
    """Optical-flow and appearance statistics on a ``g × g`` patch grid (no weights).

    Frames are resized to ``work_size²`` (64² by default), turned grey, and dense Farneback
    flow is computed between consecutive frames (``T − 1`` fields, pixels per frame
    interval; x right, y *down*, as in OpenCV). The *residual* flow subtracts each field's
    median flow over the whole frame: that removes the camera's pan (the robot turning), so
    what is left is mostly parallax of the forward motion and the motion of people. Each
    ``p × p`` patch (``p = work_size / g``) gives the 31 statistics of
    :data:`FLOWSTATS_CHANNELS` (0-30); channels 31-61 repeat them averaged over the patch's
    3 × 3 neighbourhood (in-bounds patches only), a fixed second pooling scale; 62-63 are the
    patch centre. Scaling is a fixed affine map per channel (:class:`FlowStatsConfig`): motion
    channels are only divided, so a static clip gives exactly 0 in every motion channel.

    ===== ============ =============================================================
    ch    name         meaning (before scaling) → scaling
    ===== ============ =============================================================
    0-1   dx, dy       mean flow over the clip [px/frame] → /flow_scale_px
    2-3   dx/dy_first  mean flow over the first ⌈(T−1)/2⌉ fields → /flow_scale_px
    4-5   dx/dy_second mean flow over the last ⌈(T−1)/2⌉ fields → /flow_scale_px
    6     mag_mean     mean flow magnitude → /flow_scale_px
    7     mag_std      std of the magnitude over pixels and fields → /flow_scale_px
    8     moving       share of pixels with magnitude > moving_px [0..1]
    9     tdiff        mean |grey(t+1) − grey(t)| / 255 → /tdiff_scale
    10-11 rdx, rdy     mean residual flow → /flow_scale_px
    12    rmag_mean    mean residual magnitude → /flow_scale_px
    13    rmoving      share of pixels with residual magnitude > moving_px [0..1]
    14-21 rhist_0..7   residual direction histogram, bin b centred on b·45° of
                       atan2(dy, dx) (0 right, 2 down, 4 left, 6 up), magnitude-
                       weighted mean (the bins sum to rmag_mean) → /hist_scale_px
    22-24 rgb_last     mean R, G, B of the last frame [0..1] → (c − colour_mean)/colour_scale
    25-27 rgb_clip     mean R, G, B over the clip → same
    28    grey_std     grey-level std of the last frame [0..1] → /grey_std_scale
    29    edges        mean Sobel (3 × 3) gradient magnitude of the last frame / 4
                       → /edge_scale
    30    saturation   mean HSV saturation of the last frame [0..1] → /saturation_scale
    31-61 ctx_*        3 × 3-neighbourhood mean of channels 0-30 (scaled)
    62-63 u, v         patch centre, column and row, in [−1, 1] (row −1 = top)
    ===== ============ =============================================================

    Parameters
    ----------
    config : FlowStatsConfig, optional
        Defaults to ``FlowStatsConfig()``; ``**overrides`` replace single fields.
    """

    name = "flowstats"

    def __init__(self, config: FlowStatsConfig | None = None, **overrides: Any):
        import cv2  # noqa: F401  (fail here, not at the first clip, if OpenCV is missing)

        base = (config or FlowStatsConfig()).to_dict()
        self._cfg = FlowStatsConfig.from_dict({**base, **overrides})
        c = self._cfg
        self.frames, self.grid, self.dim = c.frames, c.grid, FLOWSTATS_DIM
        g, s = c.grid, c.work_size
        self._patch = s // g
        # Per-pixel patch index (row-major) for the direction histogram's bincount.
        rows = np.arange(s) // self._patch
        self._patch_index = (rows[:, None] * g + rows[None, :]).astype(np.int64)  # (S, S)
        # Fixed affine map of the 31 fine channels: x → (x − offset) / scale.
        fs, hs = c.flow_scale_px, c.hist_scale_px
        scale = np.array([fs] * 8 + [1.0, c.tdiff_scale] + [fs] * 3 + [1.0] + [hs] * 8
                         + [c.colour_scale] * 6
                         + [c.grey_std_scale, c.edge_scale, c.saturation_scale])
        offset = np.zeros(N_FINE)
        offset[22:28] = c.colour_mean
        self._scale = scale.astype(np.float32)
        self._offset = offset.astype(np.float32)
        # Neighbourhood counts (in-bounds 3 × 3 patches) and the positional channels.
        ones = np.pad(np.ones((g, g), np.float32), 1)
        self._ctx_count = sum(ones[1 + a:1 + a + g, 1 + b:1 + b + g]
                              for a in (-1, 0, 1) for b in (-1, 0, 1))[..., None]  # (g, g, 1)
        centre = ((np.arange(g) + 0.5) / g * 2 - 1).astype(np.float32)
        self._uv = np.stack(np.meshgrid(centre, centre, indexing="xy"), axis=-1)  # (g, g, 2)

    @classmethod
    def from_config(cls, config: Mapping[str, Any], *, device: str | None = None
                    ) -> FlowStatsEncoder:
        """From a config mapping; ``device`` is ignored (OpenCV runs on the CPU)."""
        return cls(FlowStatsConfig.from_dict(config))

    @property
    def config(self) -> dict[str, Any]:
        return self._cfg.to_dict()

    def _pool(self, a: np.ndarray) -> np.ndarray:
        """Mean over each patch: ``(..., S, S)`` → ``(..., g, g)``."""
        g, p = self.grid, self._patch
        return a.reshape(*a.shape[:-2], g, p, g, p).mean(axis=(-3, -1))

    def _encode_batch(self, clips: np.ndarray) -> np.ndarray:
        return np.stack([self._encode_clip(c) for c in clips])

    def _encode_clip(self, clip: np.ndarray) -> np.ndarray:
        import cv2

        c, g = self._cfg, self.grid
        s, t = c.work_size, len(clip)
        if clip.shape[1:3] == (s, s):
            small = clip
        else:
            small = np.stack([cv2.resize(f, (s, s), interpolation=cv2.INTER_AREA)
                              for f in clip])  # (T, S, S, 3) uint8
        grey = np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in small])  # (T, S, S)
        flow = np.stack([
            cv2.calcOpticalFlowFarneback(grey[k], grey[k + 1], None, c.pyr_scale, c.levels,
                                         c.winsize, c.iterations, c.poly_n, c.poly_sigma, 0)
            for k in range(t - 1)])  # (T−1, S, S, 2) [px/frame], x right, y down
        nf = t - 1
        half = (nf + 1) // 2  # first half = fields [0, half), second = [nf − half, nf)

        # Every statistic is a patch mean of a per-pixel map, and means commute: reduce over
        # the fields first, pool all (S, S) maps in one go.
        mag = np.hypot(flow[..., 0], flow[..., 1])  # (T−1, S, S)
        gf = grey.astype(np.float32) * (1 / 255)
        # Residual flow: each field minus its median over the frame (the camera's pan).
        med = np.median(flow.reshape(nf, -1, 2), axis=1)  # (T−1, 2)
        res = flow - med[:, None, None, :]
        rmag = np.hypot(res[..., 0], res[..., 1])
        rgb = small.astype(np.float32) * (1 / 255)  # (T, S, S, 3)
        last = gf[-1]
        sx = cv2.Sobel(last, cv2.CV_32F, 1, 0, ksize=3)
        sy = cv2.Sobel(last, cv2.CV_32F, 0, 1, ksize=3)
        sat = cv2.cvtColor(small[-1], cv2.COLOR_RGB2HSV)[..., 1].astype(np.float32) * (1 / 255)
        maps = np.concatenate([
            np.moveaxis(flow.mean(0), -1, 0),  # 0-1 dx, dy
            np.moveaxis(flow[:half].mean(0), -1, 0),  # 2-3 first half
            np.moveaxis(flow[nf - half:].mean(0), -1, 0),  # 4-5 second half
            np.stack([mag.mean(0), (mag * mag).mean(0),  # 6-7 E[m], E[m²]
                      (mag > c.moving_px).mean(0),  # 8
                      np.abs(np.diff(gf, axis=0)).mean(0)]),  # 9 tdiff
            np.moveaxis(res.mean(0), -1, 0),  # 10-11 rdx, rdy
            np.stack([rmag.mean(0), (rmag > c.moving_px).mean(0)]),  # 12-13
            np.moveaxis(rgb[-1], -1, 0), np.moveaxis(rgb.mean(0), -1, 0),  # 14-19 colours
            np.stack([last, last * last, np.hypot(sx, sy) * 0.25, sat]),  # 20-23
        ]).astype(np.float32)  # (24, S, S)
        pm = self._pool(maps)  # (24, g, g)
        mag_std = np.sqrt(np.maximum(pm[7] - pm[6] * pm[6], 0.0))
        grey_std = np.sqrt(np.maximum(pm[21] - pm[20] * pm[20], 0.0))
        # Direction histogram of the residual flow, magnitude-weighted: bin b centred on b·45°.
        ang = np.arctan2(res[..., 1], res[..., 0])  # (T−1, S, S) in (−π, π]
        b = np.rint(ang * (4 / math.pi)).astype(np.int64) % 8
        idx = (self._patch_index[None] * 8 + b).ravel()
        hist = np.bincount(idx, weights=rmag.ravel(), minlength=g * g * 8)
        hist = (hist / (nf * self._patch ** 2)).reshape(g, g, 8)

        fine = np.concatenate([
            pm[0:7], mag_std[None], pm[8:14],  # 0-13
            np.moveaxis(hist, -1, 0),  # 14-21
            pm[14:20], grey_std[None], pm[22:24],  # 22-30
        ]).astype(np.float32)  # (31, g, g)
        fine = (np.moveaxis(fine, 0, -1) - self._offset) / self._scale  # (g, g, 31)
        pad = np.pad(fine, ((1, 1), (1, 1), (0, 0)))
        ctx = sum(pad[1 + a:1 + a + g, 1 + b:1 + b + g]
                  for a in (-1, 0, 1) for b in (-1, 0, 1)) / self._ctx_count
        feats = np.concatenate([fine, ctx, self._uv], axis=-1)  # (g, g, 64)
        return feats.reshape(g * g, FLOWSTATS_DIM).astype(np.float32)


# ---------------------------------------------------------------------- V-JEPA 2
_LAYOUTS = ("interleave", "tile")
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)
_DTYPES = ("float32", "bfloat16", "float16")


def tokens_to_grid(tokens, *, temporal: int, height: int, width: int,
                   layout: str = "interleave"):
    """Arrange V-JEPA 2 tokens ``(B, T'·h·w, D)`` on a square ``g × g`` grid, row-major.

    The encoder emits tokens in ``(t, i, j)`` order (temporal slice ``t`` of ``T'`` tubelets,
    patch row ``i`` of ``h``, column ``j`` of ``w``). With ``T' = s²`` and ``h = w``, the grid
    side is ``g = s·h`` (ViT-G/384, 8 frames: ``T' = 4``, ``h = 24`` → 48):

    * ``"interleave"`` (default): patch ``(i, j)`` becomes the ``s × s`` block of cells
      ``(s·i + a, s·j + b)``, cell ``(a, b)`` holding temporal slice ``t = s·a + b``. The
      grid stays aligned with the image (cell ``(r, c)`` lies on patch ``(r // s, c // s)``),
      so the decoder's 3 × 3 convolutions mix spatial neighbours, never far-apart image
      regions across a tile seam.
    * ``"tile"``: the ``T'`` slices as ``s × s`` tiles, slice ``t`` in tile ``(t // s, t % s)``
      (cell ``(h·(t // s) + i, w·(t % s) + j)``).

    Works on numpy arrays and torch tensors alike (reshape/transpose only).

    Returns
    -------
    (B, g·g, D), same type as ``tokens``.
    """
    s = math.isqrt(temporal)
    if s * s != temporal or height != width:
        raise InvalidArgumentError(
            f"tokens_to_grid: needs a square number of temporal slices and square patch "
            f"grids, got T'={temporal}, h={height}, w={width}")
    if layout not in _LAYOUTS:
        raise InvalidArgumentError(f"tokens_to_grid: layout must be one of {_LAYOUTS}, "
                                   f"got {layout!r}")
    b, n, d = tokens.shape
    if n != temporal * height * width:
        raise InvalidArgumentError(
            f"tokens_to_grid: {n} tokens, expected T'·h·w = {temporal}·{height}·{width}")
    x = tokens.reshape(b, s, s, height, width, d)  # (B, a, b, i, j, D), t = s·a + b
    perm = (0, 3, 1, 4, 2, 5) if layout == "interleave" else (0, 1, 3, 2, 4, 5)
    x = x.permute(*perm) if hasattr(x, "permute") else x.transpose(perm)
    return x.reshape(b, n, d)


@dataclass(frozen=True)
class VJEPA2EncoderConfig:
    """The config of :class:`VJEPA2Encoder` (resolved when the model is loaded).

    Attributes
    ----------
    model_dir : str or None
        Local folder of a ``save_pretrained`` copy (``config.json`` + weights). None only for
        an in-memory model (:meth:`VJEPA2Encoder.from_model`), which cannot be rebuilt.
    frames : int
        Frames per clip (the paper's 8); a multiple of the tubelet size.
    layout : str
        ``"interleave"`` or ``"tile"``, see :func:`tokens_to_grid`.
    dtype : str
        Compute dtype of the model: ``"float32"``, ``"bfloat16"`` or ``"float16"``.
    resize_shortest_edge : int or None
        Frames are resized (bilinear) so that their shorter side has this length, then
        centre-cropped to the model's ``crop_size``. None = the checkpoint's video processor
        config, else the processor's rule ``int(crop_size · 256 / 224)``.
    image_mean, image_std : tuple of 3 floats or None
        Normalisation after scaling to [0, 1]; None = the processor config, else ImageNet.
    fingerprint : str or None
        Identity of the weights (config + sampled weight bytes, see
        :func:`_dir_fingerprint`); filled in on load, checked when given.
    """

    model_dir: str | None = None
    frames: int = 8
    layout: str = "interleave"
    dtype: str = "float32"
    resize_shortest_edge: int | None = None
    image_mean: tuple[float, ...] | None = None
    image_std: tuple[float, ...] | None = None
    fingerprint: str | None = None

    def __post_init__(self) -> None:
        if self.model_dir is not None:
            object.__setattr__(self, "model_dir", os.fspath(self.model_dir))
        if not (_is_int(self.frames) and self.frames >= 1):
            raise ConfigError(f"vjepa2 config: frames must be a positive integer, got "
                              f"{self.frames!r}")
        if self.layout not in _LAYOUTS:
            raise ConfigError(f"vjepa2 config: layout must be one of {_LAYOUTS}, got "
                              f"{self.layout!r}")
        if self.dtype not in _DTYPES:
            raise ConfigError(f"vjepa2 config: dtype must be one of {_DTYPES}, got "
                              f"{self.dtype!r}")
        r = self.resize_shortest_edge
        if r is not None and not (_is_int(r) and r >= 1):
            raise ConfigError(f"vjepa2 config: resize_shortest_edge must be a positive integer, "
                              f"got {r!r}")
        for key in ("image_mean", "image_std"):
            v = getattr(self, key)
            if v is None:
                continue
            if not (isinstance(v, (list, tuple)) and len(v) == 3 and all(map(_is_real, v))):
                raise ConfigError(f"vjepa2 config: {key} must be 3 numbers, got {v!r}")
            if key == "image_std" and min(v) <= 0:
                raise ConfigError(f"vjepa2 config: image_std must be > 0, got {v!r}")
            object.__setattr__(self, key, tuple(float(x) for x in v))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("image_mean", "image_std"):
            if d[key] is not None:
                d[key] = list(d[key])
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, where: str = "vjepa2 config"
                  ) -> VJEPA2EncoderConfig:
        return _config_from_mapping(cls, d, where)


def _dir_fingerprint(path: Path, *, samples: int = 16, chunk: int = 1 << 16) -> str:
    """A short SHA-256 of a checkpoint folder: ``config.json`` in full, and for every weight
    file its name, size and ``samples`` chunks of ``chunk`` bytes spread evenly over it.

    Sampling keeps this to milliseconds for a multi-GB ViT-G while still telling apart two
    trainings (or two random initialisations) of the same architecture, whose bytes differ
    everywhere. Files under ``samples · chunk`` bytes (1 MiB) are hashed whole.
    """
    h = hashlib.sha256()
    h.update((path / "config.json").read_bytes())
    weights = sorted(p for p in path.iterdir()
                     if p.is_file() and p.suffix in (".safetensors", ".bin", ".pt", ".pth"))
    for p in weights:
        size = p.stat().st_size
        h.update(f"{p.name}:{size};".encode())
        with p.open("rb") as fh:
            if size <= samples * chunk:
                h.update(fh.read())
                continue
            for k in range(samples):
                fh.seek((size - chunk) * k // (samples - 1))
                h.update(fh.read(chunk))
    return h.hexdigest()[:16]


def _model_fingerprint(model) -> str:
    """SHA-256 of an in-memory model's config and all its parameters and buffers."""
    import torch

    h = hashlib.sha256(model.config.to_json_string(use_diff=False).encode())
    for name, t in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().view(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()[:16]


def _processor_settings(path: Path | None) -> dict[str, Any]:
    """``shortest_edge``, ``image_mean``, ``image_std`` from a checkpoint's processor config."""
    if path is None:
        return {}
    for name in ("video_preprocessor_config.json", "preprocessor_config.json"):
        f = path / name
        if f.is_file():
            try:
                d = json.loads(f.read_text())
            except json.JSONDecodeError as exc:
                raise CheckpointError(f"{f}: not valid JSON ({exc})") from exc
            out = {}
            size = d.get("size")
            if isinstance(size, Mapping) and "shortest_edge" in size:
                out["shortest_edge"] = int(size["shortest_edge"])
            for key in ("image_mean", "image_std"):
                if key in d:
                    out[key] = tuple(float(x) for x in d[key])
            return out
    return {}


def _check_local_dir(model_dir: str | os.PathLike) -> Path:
    path = Path(model_dir).expanduser()
    if not path.is_dir():
        raise CheckpointError(
            f"V-JEPA 2 checkpoint folder {os.fspath(model_dir)!r} does not exist; weights are "
            "read only from a local folder (a save_pretrained() copy) and never downloaded")
    if not (path / "config.json").is_file():
        raise CheckpointError(
            f"{path}: no config.json; not a transformers checkpoint folder (weights are read "
            "only from a local folder and never downloaded)")
    return path


class VJEPA2Encoder(VideoEncoder):
    """The paper's frozen V-JEPA 2 backbone (``transformers.VJEPA2Model``), from a local folder.

    Frames are prepared as ``VJEPA2VideoProcessor`` does: resized (bilinear, antialiased,
    rounded to 0..255 as for uint8 images) so that the shorter side is
    ``resize_shortest_edge``, centre-cropped to the model's ``crop_size``, scaled to [0, 1]
    and normalised by ``image_mean`` / ``image_std``. ``model.get_vision_features``
    (``pixel_values_videos (B, T, C, H, W)``) gives ``N' = T/tubelet · (crop/patch)²``
    tokens of width ``hidden_size`` in ``(t, i, j)`` order; :func:`tokens_to_grid` arranges
    them on the ``g × g`` grid (ViT-G/384, 8 frames: 4 · 24 · 24 = 2304 tokens = 48 × 48,
    ``D = 1408``). The model runs in eval mode, ``requires_grad_(False)``, under
    ``torch.no_grad()``.

    Parameters
    ----------
    model_dir : str or path
        Local checkpoint folder (``save_pretrained``); loaded with ``local_files_only=True``.
    frames, layout, dtype, resize_shortest_edge, image_mean, image_std, fingerprint
        See :class:`VJEPA2EncoderConfig`.
    device : str, optional
        Where the model runs (``"cuda"`` when available, else ``"cpu"``). Not part of the
        config: it does not change what is computed (beyond float rounding).

    Raises
    ------
    CheckpointError
        The folder does not exist, is not a checkpoint, cannot be loaded, or its weights do
        not match ``fingerprint``.
    ConfigError
        The model and the options do not give a square token grid.
    """

    name = "vjepa2"
    location_keys = ("model_dir",)

    def __init__(self, model_dir: str | os.PathLike, *, frames: int = 8,
                 layout: str = "interleave", dtype: str = "float32",
                 resize_shortest_edge: int | None = None,
                 image_mean: tuple[float, ...] | None = None,
                 image_std: tuple[float, ...] | None = None,
                 fingerprint: str | None = None, device: str | None = None):
        cfg = VJEPA2EncoderConfig(model_dir=os.fspath(model_dir), frames=frames, layout=layout,
                                  dtype=dtype, resize_shortest_edge=resize_shortest_edge,
                                  image_mean=image_mean, image_std=image_std,
                                  fingerprint=fingerprint)
        path = _check_local_dir(model_dir)
        actual = _dir_fingerprint(path)
        if fingerprint is not None and fingerprint != actual:
            raise CheckpointError(
                f"{path}: weights fingerprint {actual} differs from {fingerprint}, the one "
                "this encoder config was made with (another checkpoint in that folder?)")
        from transformers import VJEPA2Model

        try:
            model = VJEPA2Model.from_pretrained(str(path), local_files_only=True)
        except (OSError, ValueError, RuntimeError) as exc:
            raise CheckpointError(f"{path}: cannot load a V-JEPA 2 model ({exc})") from exc
        self._setup(model, cfg, path=path, fingerprint=actual, device=device)

    @classmethod
    def from_model(cls, model, *, frames: int = 8, layout: str = "interleave",
                   dtype: str = "float32", resize_shortest_edge: int | None = None,
                   image_mean: tuple[float, ...] | None = None,
                   image_std: tuple[float, ...] | None = None,
                   device: str | None = None) -> VJEPA2Encoder:
        """Wrap an in-memory ``VJEPA2Model`` (tests, notebooks). Its ``to_dict`` has
        ``model_dir=None``; such an encoder cannot be rebuilt by :func:`encoder_from_config`.
        """
        self = cls.__new__(cls)
        cfg = VJEPA2EncoderConfig(model_dir=None, frames=frames, layout=layout, dtype=dtype,
                                  resize_shortest_edge=resize_shortest_edge,
                                  image_mean=image_mean, image_std=image_std)
        self._setup(model, cfg, path=None, fingerprint=_model_fingerprint(model), device=device)
        return self

    @classmethod
    def from_config(cls, config: Mapping[str, Any], *, device: str | None = None
                    ) -> VJEPA2Encoder:
        cfg = VJEPA2EncoderConfig.from_dict(config)
        if cfg.model_dir is None:
            raise CheckpointError(
                "vjepa2 encoder config has no model_dir (it was made from an in-memory model); "
                "pass model_dir=<local checkpoint folder>")
        d = cfg.to_dict()
        return cls(d.pop("model_dir"), **d, device=device)

    def _setup(self, model, cfg: VJEPA2EncoderConfig, *, path: Path | None, fingerprint: str,
               device: str | None) -> None:
        import torch

        mc = model.config
        if cfg.frames % mc.tubelet_size:
            raise ConfigError(f"vjepa2: frames {cfg.frames} must be a multiple of the model's "
                              f"tubelet_size {mc.tubelet_size}")
        if mc.crop_size % mc.patch_size:
            raise ConfigError(f"vjepa2: the model's crop_size {mc.crop_size} is not a multiple "
                              f"of its patch_size {mc.patch_size}")
        self._temporal = cfg.frames // mc.tubelet_size
        self._side = mc.crop_size // mc.patch_size
        s = math.isqrt(self._temporal)
        if s * s != self._temporal:
            raise ConfigError(
                f"vjepa2: {cfg.frames} frames / tubelet {mc.tubelet_size} = {self._temporal} "
                "temporal slices; a square token grid needs a square number (1, 4, 9, ...)")
        proc = _processor_settings(path)
        self._crop = int(mc.crop_size)
        short = cfg.resize_shortest_edge or proc.get("shortest_edge") \
            or int(self._crop * 256 / 224)
        if short < self._crop:
            raise ConfigError(f"vjepa2: resize_shortest_edge {short} is below the crop size "
                              f"{self._crop}")
        mean = cfg.image_mean or proc.get("image_mean") or _IMAGENET_MEAN
        std = cfg.image_std or proc.get("image_std") or _IMAGENET_STD
        self._cfg = VJEPA2EncoderConfig(
            model_dir=cfg.model_dir, frames=cfg.frames, layout=cfg.layout, dtype=cfg.dtype,
            resize_shortest_edge=int(short), image_mean=tuple(mean), image_std=tuple(std),
            fingerprint=fingerprint)
        self.frames = cfg.frames
        self.grid = s * self._side
        self.dim = int(mc.hidden_size)
        if device is None:
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self._torch_dtype = getattr(torch, cfg.dtype)
        self.device = torch.device(device)
        # Frozen: eval mode (no dropout), no gradients ever.
        self.model = model.to(device=self.device, dtype=self._torch_dtype).eval()
        self.model.requires_grad_(False)
        self._mean = torch.tensor(mean, device=self.device).view(1, 3, 1, 1)
        self._std = torch.tensor(std, device=self.device).view(1, 3, 1, 1)

    @property
    def config(self) -> dict[str, Any]:
        return self._cfg.to_dict()

    def preprocess(self, clips: np.ndarray):
        """``(B, T, H, W, 3)`` uint8 → ``pixel_values_videos (B, T, 3, crop, crop)`` tensor."""
        import torch
        import torch.nn.functional as F

        clips = self._validate(clips)
        b, t, h, w, _ = clips.shape
        short = self._cfg.resize_shortest_edge
        # The processor's shortest-edge rule: the short side becomes `short`, the long side
        # int(short · long / short_in).
        nh, nw = (short, int(short * w / h)) if h <= w else (int(short * h / w), short)
        x = torch.from_numpy(clips).to(self.device)
        x = x.permute(0, 1, 4, 2, 3).reshape(b * t, 3, h, w).float()  # (B·T, 3, H, W)
        if (nh, nw) != (h, w):
            x = F.interpolate(x, size=(nh, nw), mode="bilinear", align_corners=False,
                              antialias=True).round_().clamp_(0, 255)
        c = self._crop
        top, left = int(round((nh - c) / 2.0)), int(round((nw - c) / 2.0))
        x = x[:, :, top:top + c, left:left + c]
        x = (x / 255.0 - self._mean) / self._std
        return x.reshape(b, t, 3, c, c).to(self._torch_dtype)  # (B, T, 3, crop, crop)

    def _encode_batch(self, clips: np.ndarray) -> np.ndarray:
        import torch

        x = self.preprocess(clips)
        with torch.no_grad():
            tok = self.model.get_vision_features(pixel_values_videos=x)  # (B, N', D)
        expected = self._temporal * self._side ** 2
        if tok.shape[1] != expected or tok.shape[2] != self.dim:
            raise CheckpointError(
                f"vjepa2: the model returned tokens of shape {tuple(tok.shape)}, expected "
                f"(B, {expected}, {self.dim}); is this a V-JEPA 2 checkpoint?")
        grid = tokens_to_grid(tok, temporal=self._temporal, height=self._side,
                              width=self._side, layout=self._cfg.layout)  # (B, g·g, D)
        return grid.float().cpu().numpy()


# ---------------------------------------------------------------------- the registry
ENCODERS: dict[str, type[VideoEncoder]] = {
    FlowStatsEncoder.name: FlowStatsEncoder,
    VJEPA2Encoder.name: VJEPA2Encoder,
}
"""Encoder classes by name; each has ``from_config(config, *, device=None)``."""


def make_encoder(name: str, *, device: str | None = None, **config: Any) -> VideoEncoder:
    """Build an encoder from its registry name and config keys.

    Parameters
    ----------
    name : str
        ``"flowstats"`` or ``"vjepa2"``.
    device : str, optional
        Where a neural encoder runs (ignored by ``flowstats``); not part of the config.
    **config
        Fields of :class:`FlowStatsConfig` or :class:`VJEPA2EncoderConfig` (``vjepa2`` needs
        ``model_dir``).

    Raises
    ------
    ConfigError
        Unknown name, unknown key or bad value.
    CheckpointError
        ``vjepa2``: the local checkpoint folder is missing or unreadable.
    """
    if name not in ENCODERS:
        raise ConfigError(f"unknown encoder {name!r} (known: {sorted(ENCODERS)})")
    return ENCODERS[name].from_config(config, device=device)


def encoder_from_config(d: Mapping[str, Any], *, device: str | None = None,
                        **overrides: Any) -> VideoEncoder:
    """Rebuild an encoder from ``enc.to_dict()`` (e.g. from a checkpoint).

    ``overrides`` replace keys, e.g. ``model_dir=`` where the weights now live on this machine
    (the fingerprint still has to match).
    """
    if not isinstance(d, Mapping) or "name" not in d:
        raise ConfigError(f"encoder config must be a mapping with a 'name', got {d!r}")
    rest = {k: v for k, v in d.items() if k != "name"}
    return make_encoder(str(d["name"]), device=device, **{**rest, **overrides})


def cache_key(encoder: VideoEncoder) -> str:
    """``<name>-<12 hex digits>``: the name and a short SHA-256 of the canonical JSON config.

    Keys listed in the encoder's ``location_keys`` (the V-JEPA 2 ``model_dir``) are left out:
    its weights enter through their fingerprint instead.
    """
    if not isinstance(encoder, VideoEncoder):
        raise InvalidArgumentError(f"cache_key needs a VideoEncoder, got {type(encoder).__name__}")
    digest = hashlib.sha256(_canonical_json(encoder.identity()).encode()).hexdigest()
    return f"{encoder.name}-{digest[:12]}"


# ---------------------------------------------------------------------- the feature cache
def _key_of(encoder_or_key: VideoEncoder | str) -> str:
    if isinstance(encoder_or_key, VideoEncoder):
        return cache_key(encoder_or_key)
    if isinstance(encoder_or_key, str) and encoder_or_key and "/" not in encoder_or_key \
            and encoder_or_key not in (".", ".."):
        return encoder_or_key
    raise InvalidArgumentError(
        f"expected a VideoEncoder or a cache key string, got {encoder_or_key!r}")


def features_dir(dataset_path: str | os.PathLike, encoder_or_key: VideoEncoder | str) -> Path:
    """``<dataset>/features/<cache_key>``, where an encoder's features of a dataset live."""
    return Path(dataset_path) / FEATURES_DIR / _key_of(encoder_or_key)


def _read_meta(out: Path) -> dict | None:
    f = out / META
    if not f.is_file():
        return None
    try:
        meta = json.loads(f.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{f}: corrupt feature-cache metadata ({exc}); delete {out}") from exc
    if meta.get("format") != META_FORMAT or meta.get("version") != META_VERSION:
        raise DatasetError(f"{f}: not an egomod feature cache of version {META_VERSION}")
    if meta.get("cache_key") != out.name:
        raise DatasetError(f"{f}: holds cache key {meta.get('cache_key')!r}, not {out.name!r}")
    return meta


def _write_meta(out: Path, meta: dict) -> None:
    with atomic_write(out / META, "w") as fh:
        json.dump(meta, fh, indent=1)
        fh.write("\n")


def _scene_is_current(out: Path, meta: dict, scene: str, shard_sha: str,
                      shape: tuple[int, int, int]) -> bool:
    """The cached features of ``scene`` exist, are complete and match the shard's SHA-256."""
    entry = meta.get("scenes", {}).get(scene)
    if not entry or entry.get("shard_sha256") != shard_sha:
        return False
    if tuple(entry.get("shape", ())) != shape:
        return False
    f = out / entry["file"]
    try:
        return f.stat().st_size == entry["bytes"]
    except (FileNotFoundError, KeyError):
        return False


def _npy_header(shape: tuple[int, ...], dtype: np.dtype) -> bytes:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
              "shape": tuple(int(s) for s in shape)})
    return buf.getvalue()


def encode_dataset(dataset_path: str | os.PathLike, encoder: VideoEncoder, *,
                   batch_size: int = 16, progress: bool = True) -> Path:
    """Compute ``encoder``'s tokens for every clip of a dataset, once; returns the cache folder.

    Layout: ``<dataset>/features/<cache_key>/`` with one ``<scene>.npy`` per scene, shape
    ``(K, N, D)`` float16 (:data:`FEATURE_DTYPE`), clip ``k`` = sample ``k`` of the scene's
    shard, and ``meta.json`` (the encoder's ``to_dict``, the cache key, the token grid, and
    per scene the shard's SHA-256 from the dataset manifest, the shape and the byte size).

    A scene is (re)computed only when its entry is missing, its file is missing or of the
    wrong size, or the manifest's SHA-256 of its shard changed (the shard was regenerated); a
    second call with the same encoder reads ``meta.json``, stats the files and returns. Files
    are written atomically (streamed batch by batch into a temporary file, then renamed) and
    ``meta.json`` is rewritten after every scene, so a killed run keeps finished scenes.

    Parameters
    ----------
    dataset_path
        A finished dataset folder (:class:`egomod.sim.dataset.Dataset`).
    encoder
        Any :class:`VideoEncoder`; its ``frames`` must equal the dataset's ``clip_frames``.
    batch_size
        Clips per ``encode_batch`` call.
    progress
        Show a ``tqdm`` bar over clips.

    Raises
    ------
    DatasetError
        Not a finished dataset, a corrupt cache, or frames the encoder cannot take.
    InvalidArgumentError
        Bad ``batch_size``, not an encoder, or features that are non-finite or beyond the
        float16 range (±65504).

    Notes
    -----
    Under DDP call it on one rank first (then a barrier): the others find the cache complete.
    """
    from egomod.sim.dataset import Dataset

    if not isinstance(encoder, VideoEncoder):
        raise InvalidArgumentError(f"encode_dataset needs a VideoEncoder, got "
                                   f"{type(encoder).__name__}")
    if not (_is_int(batch_size) and batch_size >= 1):
        raise InvalidArgumentError(f"batch_size must be a positive integer, got {batch_size!r}")
    ds = Dataset(dataset_path)
    if ds.config.clip_frames != encoder.frames:
        raise DatasetError(f"{ds.path}: clips have {ds.config.clip_frames} frames, encoder "
                           f"{encoder.name} takes {encoder.frames}")
    key = cache_key(encoder)
    out = ds.path / FEATURES_DIR / key
    meta = _read_meta(out) if out.is_dir() else None
    shards = ds.manifest["shards"]
    n, d = encoder.tokens, encoder.dim
    todo = [s for s in ds.scenes if meta is None or not _scene_is_current(
        out, meta, s, shards[s]["sha256"], (int(shards[s]["samples"]), n, d))]
    if not todo:
        return out
    out.mkdir(parents=True, exist_ok=True)
    if meta is None:
        meta = {"format": META_FORMAT, "version": META_VERSION, "cache_key": key,
                "scenes": {}}
    meta.update({"encoder": encoder.to_dict(), "grid": encoder.grid, "tokens": n, "dim": d,
                 "dtype": FEATURE_DTYPE.str, "dataset_site": ds.manifest.get("site"),
                 "git_sha": git_sha()})
    _write_meta(out, meta)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sum(int(shards[s]["samples"]) for s in todo), unit="clip",
                   desc=f"encode {key}")
    try:
        for scene in todo:
            t0 = time.perf_counter()
            frames = ds.load_shard(scene, ["frames"])["frames"]  # (K, T, H, W, 3) uint8
            k = len(frames)
            if k != int(shards[scene]["samples"]):
                raise DatasetError(f"{ds.path}: shard {scene!r} has {k} clips, the manifest "
                                   f"says {shards[scene]['samples']}")
            path = out / f"{scene}.npy"
            with atomic_write(path) as fh:
                fh.write(_npy_header((k, n, d), FEATURE_DTYPE))
                for i in range(0, k, batch_size):
                    feats = encoder.encode_batch(frames[i:i + batch_size])  # (b, N, D)
                    _check_storable(feats, encoder, scene, i)
                    fh.write(feats.astype(FEATURE_DTYPE).tobytes())
                    if bar is not None:
                        bar.update(len(feats))
            meta["scenes"][scene] = {
                "file": path.name,
                "shard_sha256": shards[scene]["sha256"],
                "samples": k,
                "shape": [k, n, d],
                "bytes": path.stat().st_size,
                "seconds": round(time.perf_counter() - t0, 2),
            }
            _write_meta(out, meta)
    finally:
        if bar is not None:
            bar.close()
    return out


def _check_storable(feats: np.ndarray, encoder: VideoEncoder, scene: str, start: int) -> None:
    finite = np.isfinite(feats)
    big = float(np.abs(feats[finite]).max()) if finite.any() else 0.0
    if not finite.all() or big > _FLOAT16_MAX:
        raise InvalidArgumentError(
            f"{encoder.name}: features of scene {scene!r} (clips from {start}) are "
            f"{'non-finite' if not finite.all() else f'beyond the float16 range ({big:.3g})'};"
            " they cannot be cached as float16")


def load_features(dataset_path: str | os.PathLike, encoder_or_key: VideoEncoder | str,
                  scene: str, *, mmap: bool = False) -> np.ndarray:
    """The cached tokens of one scene, ``(K, N, D)`` float32 (sample order of the shard).

    Parameters
    ----------
    dataset_path
        The dataset folder.
    encoder_or_key
        The encoder or its :func:`cache_key`.
    scene
        A scene of the dataset.
    mmap
        Return the read-only float16 memory map instead of a float32 copy (for V-JEPA 2
        caches that do not fit in memory as float32).

    Raises
    ------
    DatasetError
        No cache for this encoder, no such scene, or features computed from an older shard
        (run :func:`encode_dataset` again).
    """
    from egomod.sim.dataset import Dataset

    ds = Dataset(dataset_path)
    out = features_dir(ds.path, encoder_or_key)
    meta = _read_meta(out) if out.is_dir() else None
    if meta is None:
        raise DatasetError(f"{ds.path}: no features for encoder {out.name!r} "
                           f"(expected {out / META}); run encode_dataset first")
    if scene not in ds.scenes:
        raise DatasetError(f"{ds.path}: no scene {scene!r} (scenes: {ds.scenes})")
    entry = meta["scenes"].get(scene)
    if entry is None:
        raise DatasetError(f"{out}: no features for scene {scene!r}; run encode_dataset")
    if entry["shard_sha256"] != ds.manifest["shards"][scene]["sha256"]:
        raise DatasetError(f"{out}: features of scene {scene!r} were computed from an older "
                           "shard (SHA-256 differs); run encode_dataset again")
    f = out / entry["file"]
    try:
        arr = np.load(f, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{f}: cannot read cached features ({exc})") from exc
    if list(arr.shape) != entry["shape"]:
        raise DatasetError(f"{f}: shape {arr.shape}, meta.json says {entry['shape']}")
    return arr if mmap else np.asarray(arr, dtype=np.float32)

