"""Prediction: a trained checkpoint + an 8-frame egocentric clip + a pose → a global MoD.

``egomod predict --checkpoint CK --clip CLIP.npz --out mod.npz`` (or ``--video FILE.mp4`` /
``--frames DIR`` with ``--pose x,y,z,qx,qy,qz,qw``) writes a
:class:`~egomod.mod.MapOfDynamics` that ``flowplan`` reads directly.

The network's outputs are turned back into MoD units with the normalisation stored in the
checkpoint: flow = sigmoid output × ``flow_scale`` (detections per cell over the horizon),
entropy = output × log B, direction = the (cos, sin) output re-normalised. A cell is ``valid``
(predicted to see motion) where the predicted flow is at least ``valid_threshold`` (default
0.05) of ``flow_scale``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from egomod.errors import CheckpointError, EgoModError, InvalidArgumentError
from egomod.grid import GridSpec, check_cell_budget
from egomod.mod import MapOfDynamics

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")


def check_pose(pose, *, where: str = "pose") -> np.ndarray:
    """A pose ``(x, y, z, qx, qy, qz, qw)`` as float32 (7,); the quaternion must be unit."""
    p = np.asarray(pose, dtype=np.float64).reshape(-1)
    if p.shape != (7,) or not np.all(np.isfinite(p)):
        raise InvalidArgumentError(
            f"{where} must be 7 finite numbers (x, y, z, qx, qy, qz, qw), got {p.tolist()}")
    norm = float(np.linalg.norm(p[3:]))
    if abs(norm - 1.0) > 1e-3:
        raise InvalidArgumentError(
            f"{where}: quaternion {p[3:].tolist()} is not a unit quaternion (norm {norm:.4f})")
    return p.astype(np.float32)


def sample_indices(n_available: int, n: int) -> np.ndarray:
    """``n`` frame indices spread evenly over ``n_available`` frames (first and last kept)."""
    if n_available < n:
        raise InvalidArgumentError(f"need at least {n} frames, got {n_available}")
    return np.round(np.linspace(0, n_available - 1, n)).astype(np.int64)


CLIP_EXTRAS = ("frame_poses", "ego", "depth")
"""What a clip ``.npz`` may hold beside ``frames`` and ``pose`` for the world-frame encoders
(:meth:`Predictor.tokens`), under these names."""


def read_clip(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Everything a clip ``.npz`` holds for prediction: ``frames`` (T, H, W, 3) uint8 and, if
    stored, ``pose`` (7,), ``frame_poses`` (T, 7), ``ego`` (n, 4) detections and ``depth``
    (T, H, W) depth images [m]."""
    path = Path(path)
    frames, pose = read_clip_npz(path)
    out = {"frames": frames}
    if pose is not None:
        out["pose"] = pose
    with np.load(path, allow_pickle=False) as z:
        for key in CLIP_EXTRAS:
            if key in z.files:
                out[key] = z[key]
    return out


def read_clip_npz(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """``frames`` (T, H, W, 3) uint8 and, if stored, ``pose`` (7,) from a clip ``.npz``."""
    path = Path(path)
    if not path.is_file():
        raise InvalidArgumentError(f"{path}: no such clip file")
    try:
        with np.load(path, allow_pickle=False) as z:
            if "frames" not in z.files:
                raise InvalidArgumentError(f"{path}: a clip .npz needs a 'frames' array")
            frames = z["frames"]
            pose = z["pose"] if "pose" in z.files else None
    except InvalidArgumentError:
        raise
    except Exception as exc:
        raise InvalidArgumentError(f"{path}: cannot read clip ({exc})") from exc
    return frames, pose


def read_video(path: str | os.PathLike, n: int = 8) -> np.ndarray:
    """``n`` RGB frames (n, H, W, 3) uint8 sampled evenly from a video file (OpenCV).

    Two passes: the first counts the frames (``grab`` only), the second keeps the ``n``
    sampled ones, so memory stays ``n`` frames however long the video. A frame above the
    cell budget (:func:`egomod.grid.check_cell_budget`) is refused before decoding, and
    OpenCV's and ffmpeg's own messages are captured into the one error line.
    """
    import cv2

    from egomod.maps import native_reason, quiet_native_stderr

    path = Path(path)
    if not path.is_file():
        raise InvalidArgumentError(f"{path}: no such video file")
    problem = None
    with quiet_native_stderr() as noise:
        cap = cv2.VideoCapture(str(path))
        try:
            if not cap.isOpened():
                problem = "OpenCV cannot open it as a video"
            else:
                w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
                h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
                if w > 0 and h > 0:
                    _check_frame_budget(h, w, path)
                count = 0
                while cap.grab():
                    count += 1
        finally:
            cap.release()
        if problem is None and count == 0:
            problem = "OpenCV could not read any frame"
        elif problem is None and count < n:
            problem = f"has {count} frames, needs at least {n}"
        frames = [] if problem else _video_frames(cv2, path, sample_indices(count, n))
        if problem is None and len(frames) < n:
            problem = f"frame {len(frames)} of the {n} sampled could not be decoded"
    if problem is not None:
        reason = native_reason(noise)
        raise InvalidArgumentError(f"{path}: {problem}" + (f" ({reason})" if reason else ""))
    return np.stack(frames)


def _check_frame_budget(h: int, w: int, path: Path) -> None:
    try:
        check_cell_budget(h, w, what=f"a frame of {path}", shape=f"{w}x{h} pixels")
    except EgoModError as exc:
        raise InvalidArgumentError(str(exc)) from None


def _video_frames(cv2, path: Path, wanted: np.ndarray) -> list[np.ndarray]:
    """The frames at the sorted indices ``wanted`` (RGB), decoding only those."""
    out: list[np.ndarray] = []
    keep = set(int(i) for i in wanted)
    cap = cv2.VideoCapture(str(path))
    try:
        k = 0
        while len(out) < len(wanted) and cap.grab():
            if k in keep:
                ok, bgr = cap.retrieve()
                if not ok:
                    break
                out.extend([cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)] * int(np.sum(wanted == k)))
            k += 1
    finally:
        cap.release()
    return out


def read_frames_dir(path: str | os.PathLike, n: int = 8) -> np.ndarray:
    """``n`` RGB frames sampled evenly from the images of a folder (sorted by name)."""
    import cv2

    from egomod.maps import native_reason, quiet_native_stderr, read_image_header

    path = Path(path)
    if not path.is_dir():
        raise InvalidArgumentError(f"{path}: no such folder")
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if len(files) < n:
        raise InvalidArgumentError(f"{path}: needs at least {n} images, has {len(files)}")
    out = []
    for i in sample_indices(len(files), n):
        try:
            read_image_header(files[i], what="frame")  # truncated or above the cell budget
        except EgoModError as exc:
            raise InvalidArgumentError(str(exc)) from None
        with quiet_native_stderr() as noise:
            bgr = cv2.imread(str(files[i]), cv2.IMREAD_COLOR)
        if bgr is None:
            reason = native_reason(noise)
            raise InvalidArgumentError(f"{files[i]}: not an image OpenCV can read"
                                       + (f" ({reason})" if reason else ""))
        out.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    shapes = {f.shape for f in out}
    if len(shapes) > 1:
        raise InvalidArgumentError(f"{path}: images have different sizes {sorted(shapes)}")
    return np.stack(out)


def mod_from_normalised(maps: dict, *, grid: GridSpec, normalisation: dict, bins: int,
                        valid_threshold: float = 0.05, metadata: dict | None = None
                        ) -> MapOfDynamics:
    """A :class:`~egomod.mod.MapOfDynamics` from normalised maps (a network's or Mean-MoD's).

    Parameters
    ----------
    maps : dict
        ``flow``, ``entropy`` (H, W) in [0, 1] and ``direction`` (2, H, W) (cos, sin).
    normalisation : dict
        ``flow_scale`` [people/cell per horizon] and ``entropy_scale`` [nats] (a dataset's
        or checkpoint's ``normalisation`` for one horizon).
    valid_threshold : float
        Cells with normalised flow below it carry no motion (direction and entropy zeroed).
    """
    flow_n = np.asarray(maps["flow"], dtype=np.float64)
    # flow > 0 too: with valid_threshold 0 (or a zero flow_scale) a cell predicted empty
    # would be "valid", which a MoD refuses (valid ⇒ flow > 0).
    valid = (flow_n >= valid_threshold) & (flow_n * float(normalisation["flow_scale"]) > 0)
    direction = np.moveaxis(np.asarray(maps["direction"], dtype=np.float64), 0, -1)  # (H, W, 2)
    return MapOfDynamics.from_maps(
        grid=grid,
        flow=flow_n * float(normalisation["flow_scale"]),
        direction=np.where(valid[..., None], direction, 0.0),
        entropy=np.where(valid, np.asarray(maps["entropy"], dtype=np.float64)
                         * float(normalisation["entropy_scale"]), 0.0),
        valid=valid, bins=bins, metadata=dict(metadata or {}))


class Predictor:
    """A checkpoint's encoder + network, ready to predict MoDs.

    ``Predictor.from_checkpoint(path)`` rebuilds both from the file alone.
    """

    def __init__(self, checkpoint: dict, *, source: str = "checkpoint"):
        import torch

        from egomod.encoders import ENCODERS, encoder_from_config
        from egomod.model import EgoMoD, ModelConfig

        self.checkpoint = checkpoint
        self.source = source
        self.grid = GridSpec.from_dict(checkpoint["grid"])
        self.bins = int(checkpoint.get("bins", 8))
        encoder = dict(checkpoint["encoder"])
        trained = checkpoint.get("encoder_version")  # written since egoflow version 3
        name = encoder.get("name")
        if name in ENCODERS:
            cls = ENCODERS[name]
            as_trained = cls.config_of_version(encoder, trained)
            if as_trained is None:
                raise CheckpointError(
                    f"{source}: trained on {name} version {trained} tokens, but this egomod's "
                    f"{name} is version {cls.version} and cannot read clips as that version "
                    f"did: retrain on its tokens, or predict with the egomod that trained it")
            encoder = as_trained
        self.encoder = encoder_from_config(encoder)
        self.model = EgoMoD(ModelConfig.from_dict(checkpoint["model_config"]))
        self.model.load_state_dict(checkpoint["model_state"])
        self.model.eval()
        self.frames = int(getattr(self.encoder, "frames", 8))
        self.frame_size = tuple(checkpoint.get("camera_size", (128, 128)))  # (H, W)
        self._torch = torch

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, *, grid: GridSpec | None = None):
        from egomod.paths import portable_path
        from egomod.train import load_checkpoint

        # The MoD's metadata records the checkpoint as given (a shipped site's as
        # maps/<site>/<file>), never the machine's absolute install path.
        return cls(load_checkpoint(path, grid=grid), source=portable_path(path))

    def check_on_site(self, pose, *, where: str = "pose") -> None:
        """Refuse a pose whose (x, y) lies outside the checkpoint's site grid: the model
        has never seen the robot there, and its prediction would be the prior's guess."""
        p = check_pose(pose, where=where)
        x0, y0, x1, y1 = self.grid.bounds
        if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1):
            site = self.checkpoint.get("site") or "the checkpoint's site"
            raise InvalidArgumentError(
                f"{where} ({p[0]:g}, {p[1]:g}) m lies outside {site} (x {x0:g}..{x1:g}, "
                f"y {y0:g}..{y1:g} m): this model predicts for that site only")

    def prepare(self, frames: np.ndarray) -> np.ndarray:
        """Validate a clip and resize it to the training camera's size (H, W)."""
        import cv2

        f = np.asarray(frames)
        if f.dtype != np.uint8:
            raise InvalidArgumentError(f"clip frames must be uint8 RGB, got dtype {f.dtype}")
        if f.ndim != 4 or f.shape[-1] != 3:
            raise InvalidArgumentError(f"clip must have shape (T, H, W, 3), got {f.shape}")
        if f.shape[0] != self.frames:
            raise InvalidArgumentError(
                f"clip has {f.shape[0]} frames; this model takes {self.frames}")
        h, w = self.frame_size
        if f.shape[1:3] != (h, w):
            f = np.stack([cv2.resize(x, (w, h), interpolation=cv2.INTER_AREA) for x in f])
        return f

    def tokens(self, frames: np.ndarray | None, pose, *, frame_poses=None, ego=None,
               depth=None) -> np.ndarray:
        """The encoder's ``(N, D)`` tokens of one clip.

        A video encoder reads ``frames`` only; the world-frame encoders also need
        ``frame_poses`` (T, 7), the robot pose at each frame (default: ``pose`` at every
        frame, a robot standing still), and ``detections`` the robot's person detections
        during the clip, ``ego`` (n, 4) rows ``(t, x, y, α)`` (default: none); ``egoflow``
        with ``mask: depth`` the clip's depth images ``depth`` (T, H, W) [m].
        """
        inputs = self.encoder.inputs
        batch: dict = {}
        if "frames" in inputs:
            if frames is None:
                raise InvalidArgumentError(f"encoder {self.encoder.name} needs the clip's "
                                           f"frames")
            batch["frames"] = self.prepare(frames)[None]
        if "frame_poses" in inputs:
            fp = (np.stack([check_pose(pose)] * self.frames) if frame_poses is None
                  else np.stack([check_pose(q, where=f"frame_poses[{k}]")
                                 for k, q in enumerate(np.asarray(frame_poses))]))
            if len(fp) != self.frames:
                raise InvalidArgumentError(f"frame_poses has {len(fp)} poses; this model "
                                           f"takes {self.frames} frames")
            batch["frame_poses"] = fp[None]
        if "ego" in inputs:
            e = np.zeros((0, 4)) if ego is None else np.asarray(ego, dtype=np.float64)
            if e.ndim != 2 or e.shape[1] != 4 or not np.all(np.isfinite(e)):
                raise InvalidArgumentError(f"ego detections must be finite (n, 4) rows "
                                           f"(t, x, y, alpha), got shape {e.shape}")
            batch["ego"] = [e]
        if "depth" in inputs:
            if depth is None:
                raise InvalidArgumentError(f"encoder {self.encoder.name} reads a depth camera: "
                                           f"the clip needs its 'depth' images (T, H, W)")
            batch["depth"] = np.asarray(depth)[None]
        return self.encoder.encode_inputs(batch)[0]

    def predict_maps(self, frames: np.ndarray | None, pose, *, frame_poses=None, ego=None,
                     depth=None, tokens: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The network's raw outputs for one clip: flow, entropy (H, W), direction (2, H, W)
        (and, for a gated model, motion and flow given motion). ``tokens`` (N, D), when
        given, are used instead of encoding the clip (e.g. cached features)."""
        torch = self._torch
        p = check_pose(pose)
        self.check_on_site(p)
        if tokens is None:
            tokens = self.tokens(frames, pose, frame_poses=frame_poses, ego=ego,
                                 depth=depth)  # (N, D)
        tokens = np.asarray(tokens, dtype=np.float32)
        with torch.no_grad():
            out = self.model(torch.from_numpy(tokens[None]), torch.from_numpy(p[None]))
        return {k: v[0].numpy() for k, v in out.items()}

    def predict(self, frames: np.ndarray | None, pose, *, valid_threshold: float = 0.05,
                frame_poses=None, ego=None, depth=None, tokens: np.ndarray | None = None):
        """A :class:`~egomod.mod.MapOfDynamics` predicted from one clip and its end pose
        (see :meth:`tokens` for what the world-frame encoders need beside the frames)."""
        if not (0 <= valid_threshold < 1):
            raise InvalidArgumentError(f"valid_threshold must be in [0, 1), got {valid_threshold}")
        raw = self.predict_maps(frames, pose, frame_poses=frame_poses, ego=ego, depth=depth,
                                tokens=tokens)
        if "entropy_given_motion" in raw:  # a gated model: the MoD's entropy is where people
            raw = {**raw, "entropy": raw["entropy_given_motion"]}  # walk
        return mod_from_normalised(
            raw, grid=self.grid, normalisation=self.checkpoint["normalisation"],
            bins=self.bins, valid_threshold=valid_threshold,
            metadata={
                "source": "egomod prediction",
                "checkpoint": self.source,
                "site": self.checkpoint.get("site"),
                "horizon_s": self.checkpoint.get("horizon_s"),
                "pose": [float(v) for v in check_pose(pose)],
                "valid_threshold": valid_threshold,
                "git_sha": self.checkpoint.get("git_sha"),
                "max_entropy": math.log(self.bins),
            },
        )
