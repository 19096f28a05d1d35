"""``vjepa2``: the paper's V-JEPA 2 backbone through ``transformers``, local weights only.

Nothing is ever downloaded: the model is loaded from a local checkpoint directory, and its
fingerprint (not its path) enters the feature-cache key.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from egomod.encoders.base import VideoEncoder, _config_from_mapping, _is_int, _is_real
from egomod.errors import CheckpointError, ConfigError, InvalidArgumentError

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


def _vjepa2_model_class():
    """``transformers.VJEPA2Model``, or a one-line error naming the extra to install."""
    try:
        from transformers import VJEPA2Model
    except ImportError as exc:
        raise ConfigError(
            "the vjepa2 encoder needs the 'transformers' package (>= 4.53), which is not "
            f"installed ({exc}); install it with: pip install -e \".[vjepa2]\"") from None
    return VJEPA2Model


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
        VJEPA2Model = _vjepa2_model_class()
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
