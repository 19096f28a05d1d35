"""``flowstats``: dense Farneback optical flow and appearance statistics, no weights.

The default encoder of the first release (docs/encoders.md has the channel table and the
measured speed). It reads the frames only, in image coordinates: it cannot tell the robot's
own motion from the crowd's (see :mod:`egomod.encoders.egoflow` for the encoder that can).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from egomod.encoders.base import VideoEncoder, _config_from_mapping, _is_int, _is_real
from egomod.errors import ConfigError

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
