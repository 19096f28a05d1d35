"""The frozen-encoder interface (:class:`VideoEncoder`) and the helpers every encoder shares.

An encoder turns what the robot recorded during one clip into ``N = g·g`` tokens of width
``D``, once (the network learns on cached tokens). Video encoders read the frames only; the
world-frame encoders (:mod:`egomod.encoders.detections`, :mod:`egomod.encoders.egoflow`) also
read the robot's poses during the clip and the site they run on, listed in their
:attr:`VideoEncoder.inputs`.
"""

from __future__ import annotations

import abc
import json
import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from egomod.config import from_mapping
from egomod.errors import InvalidArgumentError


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
    inputs: ClassVar[tuple[str, ...]] = ("frames",)
    """The per-clip arrays the encoder reads (the names of a dataset shard's arrays):
    ``frames`` (T, H, W, 3) uint8; world-frame encoders also ``frame_poses`` (T, 7) float
    (the robot pose at each frame) and ``ego`` (n, 4) float (the robot's own person
    detections during the clip, rows ``(t, x, y, α)`` in the world frame)."""
    version: ClassVar[int | None] = None
    """Bumped when an encoder's computation changes under the same config, so that
    :func:`~egomod.encoders.cache.cache_key` (which hashes :meth:`identity`) no longer finds
    features made by the old code. None: not part of the identity (flowstats, vjepa2)."""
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

    @classmethod
    def config_of_version(cls, config: Mapping[str, Any], version: int | None
                          ) -> dict[str, Any] | None:
        """``config`` (as :meth:`to_dict` wrote it) from a checkpoint trained on tokens of
        encoder ``version`` (None: written before checkpoints recorded it), made to read clips
        as that version did; None where this encoder cannot. Here: as it is, for the current
        version or an unrecorded one; an encoder whose later versions only changed what a
        default does fills the old defaults in (``egoflow``)."""
        return dict(config) if version is None or version == cls.version else None

    def identity(self) -> dict[str, Any]:
        """What :func:`cache_key` hashes: :meth:`to_dict` without :attr:`location_keys`, with
        :attr:`version` when set."""
        ident = {k: v for k, v in self.to_dict().items() if k not in self.location_keys}
        if self.version is not None:
            ident["version"] = self.version
        return ident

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

    def encode_inputs(self, batch: Mapping[str, Any]) -> np.ndarray:
        """Tokens of a batch given as ``{input name: per-clip data}`` (see :attr:`inputs`).

        ``batch["frames"]`` is ``(B, T, H, W, 3)`` uint8, ``batch["frame_poses"]`` ``(B, T,
        7)``, ``batch["ego"]`` a list of ``B`` arrays ``(n_b, 4)``. A video encoder reads the
        frames only (:meth:`encode_batch`); world-frame encoders override this.

        Returns
        -------
        ndarray of float32, shape (B, N, D)
        """
        missing = [k for k in self.inputs if k not in batch]
        if missing:
            raise InvalidArgumentError(f"{self.name}: needs the inputs {list(self.inputs)}, "
                                       f"missing {missing}")
        return self.encode_batch(batch["frames"])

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
        from egomod.encoders.cache import cache_key

        return (f"{type(self).__name__}(grid={self.grid}, dim={self.dim}, frames={self.frames}, "
                f"key={cache_key(self)!r})")
