"""Frozen encoders behind one interface, and the feature cache (paper §III-C, §IV).

EgoMoD never trains its encoder: what the robot recorded during one clip (``T = 8`` RGB
frames, and for the world-frame encoders its poses and its person detector's output) becomes
``N = g·g`` tokens of width ``D`` once, and the network learns on those tokens. One file per
encoder:

* :mod:`~egomod.encoders.base`: :class:`VideoEncoder`, the interface:
  ``encode(clip (T, H, W, 3) uint8) -> (N, D) float32``, ``encode_batch(clips (B, T, H, W,
  3)) -> (B, N, D)`` and, for every encoder, ``encode_inputs({name: batch array}) -> (B, N,
  D)`` over the shard arrays it lists in ``inputs``;
* :mod:`~egomod.encoders.flowstats` (``"flowstats"``): dense Farneback optical flow and
  appearance statistics pooled on an 8 × 8 patch grid, 64 channels, no weights (image frame:
  tokens in row-major order of the image, row 0 at its top);
* :mod:`~egomod.encoders.vjepa2` (``"vjepa2"``): the paper's V-JEPA 2 backbone through
  ``transformers``, from a *local* checkpoint directory only (nothing is ever downloaded);
* :mod:`~egomod.encoders.detections` (``"detections"``): the robot's own person detections
  during the clip, pooled onto a world token grid over the site
  (:mod:`~egomod.encoders.world`);
* :mod:`~egomod.encoders.egoflow` (``"egoflow"``): the frames with the robot's own motion
  removed (the static world's flow from its poses and the map's depth), walkers lifted onto
  the floor in the world frame, on the same world token grid;
* :mod:`~egomod.encoders.cache`: :func:`encode_dataset` computes the tokens of every clip of
  a dataset once, under ``<dataset>/features/<cache_key>/``; :func:`load_features` reads them;
* :func:`make_encoder` / :func:`encoder_from_config` (here): build an encoder from its name and
  config, so that a checkpoint rebuilds its encoder from the file alone.

See ``docs/encoders.md`` for the channels and the measured speed of each encoder.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from egomod.encoders.base import VideoEncoder
from egomod.encoders.cache import (
    FEATURE_DTYPE,
    FEATURES_DIR,
    cache_key,
    encode_dataset,
    features_dir,
    load_features,
)
from egomod.encoders.detections import DETECTIONS_CHANNELS, DetectionsConfig, DetectionsEncoder
from egomod.encoders.egoflow import EGOFLOW_CHANNELS, EgoFlowConfig, EgoFlowEncoder
from egomod.encoders.flowstats import FLOWSTATS_CHANNELS, FlowStatsConfig, FlowStatsEncoder
from egomod.encoders.vjepa2 import VJEPA2Encoder, VJEPA2EncoderConfig, tokens_to_grid
from egomod.errors import ConfigError

__all__ = [
    "VideoEncoder",
    "FlowStatsConfig",
    "FlowStatsEncoder",
    "FLOWSTATS_CHANNELS",
    "VJEPA2EncoderConfig",
    "VJEPA2Encoder",
    "tokens_to_grid",
    "DetectionsConfig",
    "DetectionsEncoder",
    "DETECTIONS_CHANNELS",
    "EgoFlowConfig",
    "EgoFlowEncoder",
    "EGOFLOW_CHANNELS",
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


# ---------------------------------------------------------------------- the registry
ENCODERS: dict[str, type[VideoEncoder]] = {
    FlowStatsEncoder.name: FlowStatsEncoder,
    VJEPA2Encoder.name: VJEPA2Encoder,
    DetectionsEncoder.name: DetectionsEncoder,
    EgoFlowEncoder.name: EgoFlowEncoder,
}
"""Encoder classes by name; each has ``from_config(config, *, device=None)``."""


def make_encoder(name: str, *, device: str | None = None, **config: Any) -> VideoEncoder:
    """Build an encoder from its registry name and config keys.

    Parameters
    ----------
    name : str
        A key of :data:`ENCODERS`: ``"flowstats"``, ``"vjepa2"``, ``"detections"``,
        ``"egoflow"``.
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
