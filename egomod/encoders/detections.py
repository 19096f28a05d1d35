"""``detections``: tokens from the robot's own person detector, in the world frame.

A real robot has a person detector (and localisation): during a clip it knows where people
were and which way they walked, in the world frame. This encoder pools that output — the
dataset's ``ego`` rows ``(t, x, y, α)``, the robot's detections of the people its camera saw
during the clip (2.5 Hz detector, detection probability 0.9, 0.1 m noise, α from
nearest-neighbour association: :func:`egomod.sim.detections.egocentric_detections`) — onto the
world token grid of :mod:`egomod.encoders.world`. No simulator internals: no ids, no positions
of people the camera did not see.

Channels (``D = 16``), per token:

=======  ==================================================================================
0 – 7    ``log1p`` of the detections whose heading α falls in bin ``b`` (centred on b·45°,
         counter-clockwise from +x, world frame), b = 0 … 7
8        ``log1p`` of all detections in the token
9, 10    mean ``cos α``, mean ``sin α`` of those detections (0 without any)
11       their mean resultant length (1: all one way; 0: none or opposed)
12, 13   ``Σ cos α``, ``Σ sin α``: the heading sums (summed over tokens they are the clip's
         whole evidence, a linear read-out of which way the people in view went)
14, 15   :data:`~egomod.encoders.world.CONTEXT_CHANNELS`: seen, robot
=======  ==================================================================================

"Nobody here" is information too: a token the camera covered (``seen`` > 0) with no
detection says the place was empty during the clip.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from egomod.encoders.base import VideoEncoder, _config_from_mapping
from egomod.encoders.world import CONTEXT_CHANNELS, WorldTokens
from egomod.errors import ConfigError, InvalidArgumentError

BINS = 8

DETECTIONS_CHANNELS: tuple[tuple[str, str], ...] = (
    *((f"bin_{b}", f"log1p(detections heading in bin {b}, centred on {45 * b} deg)")
      for b in range(BINS)),
    ("count", "log1p(all detections in the token)"),
    ("cos", "mean cos(alpha) of the token's detections (0 without any)"),
    ("sin", "mean sin(alpha) of the token's detections (0 without any)"),
    ("resultant", "mean resultant length of the token's headings [0..1]"),
    ("sum_cos", "sum of cos(alpha) over the token's detections"),
    ("sum_sin", "sum of sin(alpha) over the token's detections"),
    *CONTEXT_CHANNELS,
)
"""``(name, meaning)`` of the 16 channels, in order."""


@dataclass(frozen=True)
class DetectionsConfig:
    """Configuration of :class:`DetectionsEncoder`.

    Attributes
    ----------
    site : str
        The site the robot is localised in (name or folder): its map gives the token layout,
        its walls and camera the ``seen`` channel.
    grid : int
        Tokens per side ``g`` (default 16: 3.5 m × 1.7 m tokens on the hospital).
    frames : int
        Frames per clip ``T`` (the robot poses come one per frame).
    """

    site: str = "hospital"
    grid: int = 16
    frames: int = 8

    def __post_init__(self) -> None:
        for key in ("grid", "frames"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"detections config: {key} must be a positive integer, "
                                  f"got {v!r}")
        if not isinstance(self.site, str) or not self.site:
            raise ConfigError(f"detections config: site must be a site name or folder, got "
                              f"{self.site!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class DetectionsEncoder(VideoEncoder):
    """World-frame tokens of the robot's person detections during a clip (module doc)."""

    name = "detections"
    version = 2  # 2: heading sums replace the token centre (u, v)
    inputs = ("frame_poses", "ego")
    location_keys = ()

    def __init__(self, config: DetectionsConfig | None = None, **overrides: Any):
        cfg = config or DetectionsConfig()
        if overrides:
            cfg = DetectionsConfig(**{**cfg.to_dict(), **overrides})
        self.cfg = cfg
        self.frames = cfg.frames
        self.grid = cfg.grid
        self.dim = len(DETECTIONS_CHANNELS)
        self.world = WorldTokens(cfg.site, cfg.grid)

    @classmethod
    def from_config(cls, config: Mapping[str, Any], *, device: str | None = None
                    ) -> DetectionsEncoder:
        return cls(_config_from_mapping(DetectionsConfig, config, "detections config"))

    @property
    def config(self) -> dict[str, Any]:
        return self.cfg.to_dict()

    def _encode_batch(self, clips: np.ndarray) -> np.ndarray:
        raise InvalidArgumentError(
            "detections: reads the robot's poses and person detections, not frames; call "
            "encode_inputs({'frame_poses': ..., 'ego': ...})")

    def encode_inputs(self, batch: Mapping[str, Any]) -> np.ndarray:
        missing = [k for k in self.inputs if k not in batch]
        if missing:
            raise InvalidArgumentError(f"detections: needs the inputs {list(self.inputs)}, "
                                       f"missing {missing}")
        poses = np.asarray(batch["frame_poses"], dtype=np.float64)
        ego = batch["ego"]
        if poses.ndim != 3 or poses.shape[1:] != (self.frames, 7):
            raise InvalidArgumentError(f"detections: frame_poses must be (B, {self.frames}, "
                                       f"7), got {poses.shape}")
        if len(ego) != len(poses):
            raise InvalidArgumentError(f"detections: {len(ego)} detection arrays for "
                                       f"{len(poses)} clips")
        return np.stack([self.tokens_of(p, e) for p, e in zip(poses, ego, strict=True)]) \
            if len(poses) else np.zeros((0, self.tokens, self.dim), dtype=np.float32)

    def tokens_of(self, frame_poses: np.ndarray, ego: np.ndarray) -> np.ndarray:
        """The ``(N, 16)`` tokens of one clip: its ``(T, 7)`` poses, its ``(n, 4)`` detections."""
        det = np.asarray(ego, dtype=np.float64).reshape(-1, 4)
        if not np.all(np.isfinite(det)):
            raise InvalidArgumentError("detections: non-finite detection rows")
        n = self.tokens
        out = np.zeros((n, self.dim), dtype=np.float32)
        pool = self.world.heading_pool(det[:, 1], det[:, 2], det[:, 3], bins=BINS)
        total, c, s = pool["count"], pool["sum_cos"], pool["sum_sin"]
        mean_c = np.divide(c, total, out=np.zeros(n), where=total > 0)
        mean_s = np.divide(s, total, out=np.zeros(n), where=total > 0)
        out[:, :BINS] = np.log1p(pool["hist"])
        out[:, BINS] = np.log1p(total)
        out[:, BINS + 1] = mean_c
        out[:, BINS + 2] = mean_s
        out[:, BINS + 3] = np.hypot(mean_c, mean_s)
        out[:, BINS + 4] = c
        out[:, BINS + 5] = s
        out[:, BINS + 6:] = self.world.context(frame_poses)
        return out
