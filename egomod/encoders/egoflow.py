"""``egoflow``: the frames with the robot's own motion removed, lifted into the world frame.

Dense optical flow of an egocentric clip is dominated by the robot's own motion: walls and
floor stream past, and a walker's few pixels move little differently (the first wave measured
2.11 px/frame on pedestrians against 2.13 on the background). The robot knows its own motion —
its pose at every frame, localised in a known map — so it knows how the *static* world moves
in its images. This encoder

1. predicts, for every pixel of frame ``f``, where the static world seen there was in frames
   ``f ∓ 3``: the flow from the two camera poses and the pixel's static depth, ray-cast from
   the site geometry the robot is localised in (:meth:`egomod.sim.render.Renderer.depth`; on
   a real robot the same map and localisation, or a depth image), and warps those frames
   into frame ``f`` with it;
2. marks the pixels that differ from *either* warped frame: what moved by itself. This
   keeps the walker at frame ``f`` and its two *ghosts*, the background where it stood at
   ``f ∓ 3``; each of the three moves with the walker from frame to frame, so each gives
   its velocity. The stricter test (``residual_test="both"``, version 1 of this encoder)
   keeps only pixels that differ from both: no ghosts, but a walker whose flat-coloured
   body overlaps its own outline 0.75 s earlier or later (one walking along the line of
   sight) leaves almost nothing (on the hospital family the probe reads the walkers'
   north–south direction better from the one-sided test's tokens, 0.656 against 0.594:
   docs/encoders.md). A pixel is compared with a warped frame only where the static point
   it sees is visible from that frame's pose (``check_visibility``): one the robot's motion
   uncovers, beside furniture or a wall corner, has nothing to be predicted from;
3. back-projects the foot of every blob of such pixels onto the floor plane: a walker's
   floor point in the world frame, per inner frame (with the segmenter and depth masks, per
   frame: ``edge_frames``, version 5). A blob holds the walker and its ghosts;
   its foot is the walker's at frame ``f`` (``current_foot``, version 4): of the lowest
   rows of its pixels that differ from frame ``f − 3`` and of those that differ from
   ``f + 3`` (each the lower of the walker's foot and one ghost's), the higher (version 3
   took the blob's lowest row: the nearest silhouette's foot, up to 0.75 s of walking
   nearer, and its mask's opening moved every blob a pixel down, ``shifted_opening``). A
   blob whose floor point would lie behind the wall or furniture the map shows at that
   pixel is no walker's foot and is dropped (``check_foot``: what is left on walls, whose
   shading changes with the view). Version 3 added both checks (version 2 had neither: on
   drives through the empty office, 2.4 false detections per clip against 0.3,
   benchmarks/egoflow_empty_drives.py);
4. matches floor points between consecutive frames by nearest neighbour (the paper's trivial
   association): a world position, heading and speed per match (*flow detections*;
   ``readout="tracks"`` chains the matches over the clip and fits one velocity per chain,
   ``head_range`` ranges a walker from its head as well as its foot: better on a clean mask
   only, docs/encoders.md);
5. pools them onto the world token grid of :mod:`egomod.encoders.world`.

No simulator internals: the input is the frames, the robot's poses and the site map. What it
cannot see: a walker moving with the camera (walking away from a robot that follows it at
about its speed) barely changes the image, as it would barely change for any flow method.

Channels (``D = 16``), per token:

=======  ==================================================================================
0 – 7    ``log1p`` of the flow detections whose world heading falls in bin ``b`` (centred on
         b·45°, counter-clockwise from +x), b = 0 … 7
8        ``log1p`` of all flow detections in the token
9, 10    their mean ``cos α``, ``sin α``
11, 12   ``Σ cos α``, ``Σ sin α``
13       their mean speed [m/s]
14, 15   :data:`~egomod.encoders.world.CONTEXT_CHANNELS`: seen, robot
=======  ==================================================================================
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from egomod.encoders.base import VideoEncoder, _config_from_mapping
from egomod.encoders.world import CONTEXT_CHANNELS, WorldTokens
from egomod.errors import ConfigError, InvalidArgumentError

BINS = 8

RESIDUAL_TESTS = ("either", "both")
"""Values of :attr:`EgoFlowConfig.residual_test`."""

READOUTS = ("pairs", "tracks")
"""Values of :attr:`EgoFlowConfig.readout`."""

MASKS = ("residual", "depth", "segmenter")
"""Values of :attr:`EgoFlowConfig.mask`."""

VISIBILITY_TOLERANCE = (0.05, 0.03)
"""``(absolute [m], relative)``: a static point is visible from another pose when its
horizontal range from there is at most that pose's static depth around where it lands (the
farthest of the four nearest pixels) plus ``0.05 m + 3 %`` of the range (``check_visibility``)."""

FOOT_TOLERANCE = (0.1, 0.05)
"""``(absolute [m], relative)``: with ``check_foot`` a blob's floor point may be at most this
much (``0.1 m + 5 %``) farther than the static surface the map puts at its lowest pixel."""

VERSION_2_CHECKS = {"check_visibility": False, "check_foot": False}
"""The config keys that make this encoder read clips as version 2 did (a checkpoint written
before version 3 records no ``encoder_version`` and lacks these keys:
:meth:`EgoFlowEncoder.config_of_version` adds them)."""

VERSION_3_KEYS = {"current_foot": False, "shifted_opening": True}
"""The config keys that make this encoder read clips as version 3 did (with
:data:`VERSION_2_CHECKS`, as version 2 did); a checkpoint of version 3 or before lacks them."""

VERSION_4_KEYS = {"edge_frames": False}
"""The config keys that make this encoder read clips as version 4 did; a checkpoint of
version 4 or before lacks them."""

HEAD_RANGE_AGREEMENT = 0.35
"""``head_range`` uses the head's range only where it is within this fraction of the foot's
(a blob whose top is not a head, a fragment, gives a range far from its foot's)."""

EGOFLOW_CHANNELS: tuple[tuple[str, str], ...] = (
    *((f"bin_{b}", f"log1p(flow detections heading in bin {b}, centred on {45 * b} deg)")
      for b in range(BINS)),
    ("count", "log1p(all flow detections in the token)"),
    ("cos", "mean cos(alpha) of the token's flow detections"),
    ("sin", "mean sin(alpha) of the token's flow detections"),
    ("sum_cos", "sum of cos(alpha) over the token's flow detections"),
    ("sum_sin", "sum of sin(alpha) over the token's flow detections"),
    ("speed", "mean speed of the token's flow detections [m/s]"),
    *CONTEXT_CHANNELS,
)
"""``(name, meaning)`` of the 16 channels, in order."""


@dataclass(frozen=True)
class EgoFlowConfig:
    """Configuration of :class:`EgoFlowEncoder`.

    Attributes
    ----------
    site : str
        The site the robot is localised in (name or folder): map, walls, furniture, camera.
    camera : dict
        Overrides of the site's camera (as the dataset's ``camera``): the clip's frames must
        have been taken with this camera.
    grid : int
        World tokens per side ``g``.
    frames : int
        Frames per clip ``T``.
    clip_duration_s : float
        The clip interval ``n`` [s]: frame ``k`` is ``n/T`` after frame ``k − 1``.
    residual_grey : float
        A pixel moved by itself when it differs by more than this [0..255] from the frames
        next to it (see ``residual_test``), warped by the static world's flow.
    residual_test : {"either", "both"}
        ``"either"``: a pixel that differs from either warped neighbour moved by itself (the
        walker and its ghosts); ``"both"``: only one that differs from both (the walker,
        without ghosts; version 1's test).
    check_visibility : bool
        Compare a pixel with a neighbour frame only where the static point it sees is visible
        from that frame's pose (not hidden there behind a wall corner or furniture): a pixel
        the robot's motion uncovers has nothing to be predicted from. Without it (version 2)
        such pixels count as moving, along every occluding edge the robot drives past.
    check_foot : bool
        Keep a blob only where the floor point under its lowest pixel is not behind the static
        surface the map puts at that pixel (:data:`FOOT_TOLERANCE`): a person whose foot is
        there would be hidden by it. Drops what is left on walls and furniture (their shading
        changes with the view; their edges), which back-projects onto floor behind them.
    current_foot : bool
        With the one-sided test: take a blob's foot where the walker stands at frame ``f``,
        not at the nearest of its ghosts. A blob holds the walker and its ghosts; its pixels
        that differ from frame ``f − gap`` end at the lower of two feet (the walker's at ``f``
        and at ``f − gap``), those that differ from ``f + gap`` at the lower of the walker's at
        ``f`` and at ``f + gap``; for a walker whose range changes one way over the gap the
        higher of the two rows is the foot at ``f``. Without it (version 3) the blob's lowest
        row: the foot of whichever silhouette is nearest, up to ``gap`` frames of walking
        nearer than the walker. No effect on the two-sided test or the depth mask.
    shifted_opening : bool
        Reproduce versions 1–3's clean-up of the residual mask: OpenCV's morphological
        opening with a 2 × 2 kernel, which dilates with the kernel unreflected and so moves
        every blob one pixel down and right (floor points one pixel nearer: 1.5 m at 10 m).
        Off (version 4): the opening proper, the union of the 2 × 2 squares inside the mask.
    reference_gap : int
        Frames between a frame and the two it is compared with.
    min_blob_px : int
        Smallest blob of such pixels that counts as a walker [px].
    min_speed, max_speed : float
        Flow detections outside this speed range [m/s] are dropped (noise; mismatches).
    mask : {"residual", "depth", "segmenter"}
        Where the moving pixels come from. ``"residual"``: the frames against their
        neighbours warped by the static world's flow (``residual_test``). ``"depth"``: a
        depth camera beside the RGB one (input ``depth``, ``(T, H, W)`` horizontal distance
        [m], inf beyond range): a pixel nearer than the map's static depth by more than
        ``depth_margin_m`` is someone there (people, or anything the map lacks).
        ``"segmenter"``: a learned person segmenter on the RGB frames
        (:mod:`egomod.encoders.person_segmenter`, file ``segmenter``): the people's pixels,
        standing or walking, whole bodies where the motion tests find pieces.
    segmenter : str
        With ``mask="segmenter"``: the segmenter file, or ``"site"`` for the site's shipped
        ``maps/<site>/person_segmenter.pt``. Where it is, not what it computes: left out of
        the cache key (``segmenter_sha256`` is in it).
    segmenter_sha256 : str
        SHA-256 of the segmenter file, filled in when the encoder is built; when given (a
        checkpoint's record) the file must match it.
    depth_margin_m : float
        How much nearer than the map a depth pixel must be to count [m] (depth noise; the
        map's own error).
    readout : {"pairs", "tracks"}
        How floor points become velocities. ``"pairs"``: each match between consecutive
        frames is one detection (0.25 s of walking). ``"tracks"``: matches chained over the
        frames read (:meth:`EgoFlowEncoder.read_frames`; gate ``track_gate_m``); a chain of at
        least ``min_track_points`` points gets one least-squares velocity, given to each of
        its points. Better only on a clean mask (docs/encoders.md, "Mask or read-out?").
    head_range : bool
        Range a walker from its blob's top row as well as its foot: where the two ranges (the
        head taken ``person_height_m`` tall) agree within 35 %, their mean, else the foot's.
        Halves the noise of far floor points when the blob is the whole body.
    person_height_m : float
        The height assumed of a person for ``head_range`` [m].
    edge_frames : bool
        With ``mask="segmenter"`` or ``"depth"``: find the walkers in the clip's first and
        last frames as well as in its inner ones (all 8 frames, 1.75 s, instead of 6,
        1.25 s: a least-squares track velocity over them has 0.65× the noise; the
        probe's walkers are those in view at all 8 frames). The residual test needs a frame
        on both sides, so it reads the inner frames whatever this says. Off (version 4):
        the inner frames with every mask. A segmenter file must have been trained on the
        edge frames too (``egomod train-segmenter`` since version 5 of this encoder).
    track_gate_m : float
        Farthest [m] a chained floor point may be from the chain's last one.
    min_track_points : int
        Fewest floor points a chain needs for a velocity (>= 2).
    """

    site: str = "hospital"
    camera: dict = field(default_factory=dict)
    grid: int = 16
    frames: int = 8
    clip_duration_s: float = 2.0
    residual_grey: float = 30.0
    residual_test: str = "either"
    check_visibility: bool = True
    check_foot: bool = True
    current_foot: bool = True
    shifted_opening: bool = False
    reference_gap: int = 3
    min_blob_px: int = 6
    min_speed: float = 0.25
    max_speed: float = 3.0
    mask: str = "residual"
    depth_margin_m: float = 0.1
    readout: str = "pairs"
    head_range: bool = False
    person_height_m: float = 1.7
    track_gate_m: float = 1.2
    min_track_points: int = 3
    edge_frames: bool = True
    segmenter: str = "site"
    segmenter_sha256: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "camera", dict(self.camera))
        for key in ("grid", "frames", "min_blob_px", "reference_gap", "min_track_points"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"egoflow config: {key} must be a positive integer, got {v!r}")
        for key in ("clip_duration_s", "residual_grey", "max_speed", "person_height_m",
                    "track_gate_m", "depth_margin_m"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"egoflow config: {key} must be > 0, got {v!r}")
        for key, allowed in (("residual_test", RESIDUAL_TESTS), ("mask", MASKS),
                             ("readout", READOUTS)):
            if getattr(self, key) not in allowed:
                raise ConfigError(f"egoflow config: {key} must be one of {allowed}, got "
                                  f"{getattr(self, key)!r}")
        for key in ("head_range", "check_visibility", "check_foot", "current_foot",
                    "shifted_opening", "edge_frames"):
            if not isinstance(getattr(self, key), bool):
                raise ConfigError(f"egoflow config: {key} must be true or false, got "
                                  f"{getattr(self, key)!r}")
        if self.min_track_points < 2:
            raise ConfigError(f"egoflow config: min_track_points must be >= 2, got "
                              f"{self.min_track_points}")
        if not (0 <= self.min_speed < self.max_speed):
            raise ConfigError(f"egoflow config: need 0 <= min_speed < max_speed, got "
                              f"{self.min_speed}, {self.max_speed}")
        if self.frames < 4:
            raise ConfigError("egoflow config: frames must be >= 4 (walkers are found in the "
                              "inner frames and matched between two of them)")
        for key in ("segmenter", "segmenter_sha256"):
            if not isinstance(getattr(self, key), str):
                raise ConfigError(f"egoflow config: {key} must be a string, got "
                                  f"{getattr(self, key)!r}")
        if self.mask == "segmenter" and not self.segmenter:
            raise ConfigError("egoflow config: mask='segmenter' needs a segmenter file (or "
                              "'site' for the site's shipped one)")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if self.mask != "segmenter":  # no segmenter: the configs (and cache keys) of before
            del d["segmenter"], d["segmenter_sha256"]
        if self.mask == "residual":  # reads the inner frames whatever edge_frames says
            del d["edge_frames"]
        return d


class EgoFlowEncoder(VideoEncoder):
    """World-frame tokens of what moved by itself in an egocentric clip (module doc)."""

    name = "egoflow"
    # 2: the one-sided residual test by default (residual_test="either");
    # 3: the visibility check on the warp and the foot check by default (check_visibility,
    #    check_foot)
    # 4: a blob's foot is the walker's at the frame, not its nearest ghost's (current_foot);
    #    the mask's opening no longer moves it a pixel down and right (shifted_opening)
    # 5: the segmenter and depth masks read the clip's first and last frames too
    #    (edge_frames)
    version = 5
    inputs = ("frames", "frame_poses")
    location_keys = ("segmenter",)

    def __init__(self, config: EgoFlowConfig | None = None, **overrides: Any):
        from egomod.maps import Site
        from egomod.sim.camera import CameraConfig, pixel_rays
        from egomod.sim.render import Renderer, walls_and_solids

        cfg = config or EgoFlowConfig()
        if overrides:
            cfg = EgoFlowConfig(**{**cfg.to_dict(), **overrides})
        self._segmenter = None
        if cfg.mask == "segmenter":
            self._segmenter, cfg = _load_segmenter(cfg)
        self.cfg = cfg
        # a depth camera's images join the inputs when the mask comes from them
        self.inputs = ("frames", "frame_poses") + (("depth",) if cfg.mask == "depth" else ())
        self.frames = cfg.frames
        self.grid = cfg.grid
        self.dim = len(EGOFLOW_CHANNELS)
        self.world = WorldTokens(cfg.site, cfg.grid)
        site = Site.load(cfg.site)
        self.camera = CameraConfig.from_dict({**CameraConfig.for_site(site.directory).to_dict(),
                                              **cfg.camera})
        segments, groups, solids = walls_and_solids(site.geometry)
        self._renderer = Renderer(segments, groups, self.camera, solids=solids)
        rays = pixel_rays(self.camera)  # (H, W, 3) base frame: x forward, y left, z up
        self._rays = rays / np.hypot(rays[..., 0], rays[..., 1])[..., None]  # unit horizontal
        h, w = self.camera.height_px, self.camera.width_px
        self._uv = np.stack(np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5), axis=-1)
        self._depths: dict[bytes, np.ndarray] = {}  # _static_depth's last few poses

    @classmethod
    def from_config(cls, config: Mapping[str, Any], *, device: str | None = None
                    ) -> EgoFlowEncoder:
        return cls(_config_from_mapping(EgoFlowConfig, config, "egoflow config"))

    @property
    def config(self) -> dict[str, Any]:
        return self.cfg.to_dict()

    @classmethod
    def config_of_version(cls, config: Mapping[str, Any], version: int | None
                          ) -> dict[str, Any] | None:
        # each version turned on a new key by default; its predecessors read clips without
        # it. A checkpoint that recorded no version was written by version 2.
        version = 2 if version is None else version
        if not 2 <= version <= cls.version:
            return None
        older = {}
        if version < 3:
            older.update(VERSION_2_CHECKS)
        if version < 4:
            older.update(VERSION_3_KEYS)
        if version < 5:
            older.update(VERSION_4_KEYS)
        return {**older, **config}

    def _encode_batch(self, clips: np.ndarray) -> np.ndarray:
        raise InvalidArgumentError(
            "egoflow: needs the robot's pose at every frame as well as the frames; call "
            "encode_inputs({'frames': ..., 'frame_poses': ...})")

    def encode_inputs(self, batch: Mapping[str, Any]) -> np.ndarray:
        missing = [k for k in self.inputs if k not in batch]
        if missing:
            raise InvalidArgumentError(f"egoflow: needs the inputs {list(self.inputs)}, "
                                       f"missing {missing}")
        clips = self._validate(batch["frames"], batch=True)
        poses = np.asarray(batch["frame_poses"], dtype=np.float64)
        if poses.shape != (len(clips), self.frames, 7):
            raise InvalidArgumentError(f"egoflow: frame_poses must be ({len(clips)}, "
                                       f"{self.frames}, 7), got {poses.shape}")
        want = (self.camera.height_px, self.camera.width_px)
        if clips.shape[2:4] != want:
            raise InvalidArgumentError(
                f"egoflow: frames are {clips.shape[2]} x {clips.shape[3]} px, the camera "
                f"(site {self.cfg.site!r} + overrides {self.cfg.camera}) is {want[0]} x "
                f"{want[1]}: give the dataset's camera in the encoder config")
        if self.cfg.mask != "depth":
            return np.stack([self.tokens_of(c, p) for c, p in zip(clips, poses, strict=True)])
        depth = np.asarray(batch["depth"], dtype=np.float32)
        if depth.shape != clips.shape[:4]:
            raise InvalidArgumentError(f"egoflow: depth must be {clips.shape[:4]} (one depth "
                                       f"image per frame), got {depth.shape}")
        if np.isnan(depth).any() or (depth < 0).any():
            raise InvalidArgumentError("egoflow: depth must be distances >= 0 [m] (inf where "
                                       "nothing is in range), got NaN or negative values")
        return np.stack([self.tokens_of(c, p, depth=d)
                         for c, p, d in zip(clips, poses, depth, strict=True)])

    # ------------------------------------------------------------------ one clip
    def moving_mask(self, clip: np.ndarray, frame_poses: np.ndarray, f: int,
                    depth: np.ndarray | None = None) -> np.ndarray:
        """``(H, W)`` bool: the pixels of frame ``f`` that moved by themselves.

        With ``mask="depth"``: the pixels whose measured ``depth[f]`` is nearer than the map's
        static depth (:meth:`egomod.sim.render.Renderer.depth`) by more than
        ``depth_margin_m`` — someone standing or walking there. Otherwise the residual test:

        Frames ``f ∓ reference_gap`` (clamped to the clip) are warped into frame ``f`` by the
        flow the static world shows between the poses (:meth:`static_flow`; with
        ``check_visibility`` not where the point is hidden from the other pose: no
        prediction, no test); a pixel differs from a prediction where something moved in the
        world between the two frames. With
        ``residual_test="either"`` a pixel that differs from one of the two predictions
        counts: the walker at frame ``f`` and its ghosts (the background where it was at
        ``f ∓ gap``), all three of which move on with the walker. With ``"both"`` it must
        differ from both: the intersection keeps the walker and drops its ghosts, but only
        where the walker has moved more than its own width in the gap (0.75 s at 8 frames
        over 2 s), since its uniformly coloured body matches itself.
        """
        return self.masks_of(clip, frame_poses, f, depth)[0]

    def masks_of(self, clip: np.ndarray, frame_poses: np.ndarray, f: int,
                 depth: np.ndarray | None = None
                 ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
        """:meth:`moving_mask` of frame ``f`` and, for the one-sided residual test, its two
        halves: ``(H, W)`` bool each, the mask's pixels that differ from frame ``f − gap``
        and those that differ from ``f + gap`` (warped); None for the other masks. The
        halves tell a walker from its ghosts (``current_foot``)."""
        if self.cfg.mask == "segmenter":
            return self._segmenter.logits(np.asarray(clip)[None], f)[0] > 0, None
        if self.cfg.mask == "depth":
            d = self._static_depth(frame_poses[f])
            if depth is None:
                raise InvalidArgumentError("egoflow with mask='depth' needs the clip's depth "
                                           "images")
            return np.asarray(depth[f], dtype=np.float32) < d - self.cfg.depth_margin_m, None
        halves = [np.nan_to_num(diff, nan=0.0) > self.cfg.residual_grey
                  for diff in self.residuals(clip, frame_poses, f)]
        both = self.cfg.residual_test == "both"
        mask = halves[0] & halves[1] if both else halves[0] | halves[1]
        # thin lines along tile and wall edges (the static prediction's aliasing) go away
        mask = self._opened(mask)
        if both:
            return mask, None
        return mask, (halves[0] & mask, halves[1] & mask)

    def residuals(self, clip: np.ndarray, frame_poses: np.ndarray, f: int
                  ) -> tuple[np.ndarray, np.ndarray]:
        """How much frame ``f`` differs from frames ``f − gap`` and ``f + gap`` (clamped to
        the clip) warped into it by the static world's flow (:meth:`static_flow`): two
        ``(H, W)`` float32 arrays, the largest absolute difference over the colour channels
        [0..255] at each pixel; NaN where there is no prediction: nothing in the camera's
        range at the pixel (no static depth, so no static flow; a person standing in front
        of a corridor that runs on beyond range is never tested), the point leaves the other
        frame's view (the image's outermost pixels, whose interpolation reaches past the
        edge, included) or, with ``check_visibility``, is hidden from the other pose. The
        residual test (:meth:`masks_of`) marks the pixels above ``residual_grey``."""
        import cv2

        d = self._static_depth(frame_poses[f])
        img = clip[f].astype(np.float32)
        gap = self.cfg.reference_gap
        out = []
        for g in (max(0, f - gap), min(len(clip) - 1, f + gap)):
            # the static depth at g tells which of frame f's points frame g saw at all
            dg = self._static_depth(frame_poses[g]) if self.cfg.check_visibility else None
            st = self.static_flow(d, frame_poses[f], frame_poses[g], depth1=dg)
            mx = (self._uv[..., 0] + st[..., 0] - 0.5).astype(np.float32)
            my = (self._uv[..., 1] + st[..., 1] - 0.5).astype(np.float32)
            pred = cv2.remap(clip[g].astype(np.float32), mx, my, cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
            out.append(np.abs(img - pred).max(axis=-1))
        return out[0], out[1]

    def foot_points(self, clip: np.ndarray, frame_poses: np.ndarray, f: int,
                    depth: np.ndarray | None = None) -> np.ndarray:
        """World ``(x, y)`` [m] of the walkers in frame ``f``: the floor under each blob of
        self-moving pixels (its foot, :meth:`blob_feet`, back-projected onto the floor; with
        ``check_foot`` only where that floor point is not behind the static surface the map
        puts at the pixel), ``(n, 2)``; ``depth`` the clip's depth images (``mask="depth"``
        only)."""
        from egomod.sim.camera import camera_centre

        static = self._static_depth(frame_poses[f]) if self.cfg.check_foot else None
        centre = camera_centre(frame_poses[f], self.camera)
        tol_m, tol_rel = FOOT_TOLERANCE
        out = []
        for row, cols, (top, left, right) in self.blob_feet(
                *self.masks_of(clip, frame_poses, f, depth)):
            p = self._floor_point(float(np.median(cols)) + 0.5, float(row) + 1.0,
                                  frame_poses[f])
            if p is not None and self.cfg.check_foot:
                # a foot this far away would be behind the wall or furniture seen there
                behind = static[row, cols].max() * (1 + tol_rel) + tol_m
                if math.hypot(p[0] - centre[0], p[1] - centre[1]) > behind:
                    p = None
            if p is not None and self.cfg.head_range:
                p = self._head_ranged(p, 0.5 * (left + right + 1), float(top), frame_poses[f])
            if p is not None:
                out.append(p)
        return np.array(out, dtype=np.float64).reshape(-1, 2)

    def blob_feet(self, mask: np.ndarray,
                  halves: tuple[np.ndarray, np.ndarray] | None = None
                  ) -> list[tuple[int, np.ndarray, tuple[int, int, int]]]:
        """The feet of ``mask``'s blobs (8-connected, at least ``min_blob_px`` pixels):
        ``(row, columns, (top, left, right))`` per blob whose foot is in view (not on the
        image's last row): the foot is its lowest row and ``top`` its highest or, given the
        one-sided test's ``halves`` (:meth:`masks_of`) and ``current_foot``, the walker's at
        the frame (:meth:`_current_foot`); ``left`` and ``right`` bound the blob [px]."""
        import cv2

        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8),
                                                               connectivity=8)
        out = []
        for k in range(1, n):
            if stats[k, cv2.CC_STAT_AREA] < self.cfg.min_blob_px:
                continue
            top = int(stats[k, cv2.CC_STAT_TOP])
            bottom = top + int(stats[k, cv2.CC_STAT_HEIGHT]) - 1
            current = (self._current_foot(labels, k, stats[k], halves)
                       if halves is not None and self.cfg.current_foot else None)
            if current is None:
                current = bottom, np.flatnonzero(labels[bottom] == k), top
            row, cols, top = current
            if row >= mask.shape[0] - 1:
                continue  # cut by the image border: its foot is not in view
            left = int(stats[k, cv2.CC_STAT_LEFT])
            out.append((row, cols, (top, left, left + int(stats[k, cv2.CC_STAT_WIDTH]) - 1)))
        return out

    def _opened(self, mask: np.ndarray) -> np.ndarray:
        """``mask`` ``(H, W)`` bool opened by a 2 × 2 square: the union of the 2 × 2 squares
        of pixels inside it (``shifted_opening``: as OpenCV's ``MORPH_OPEN``, one pixel down
        and right of that)."""
        import cv2

        square = np.ones((2, 2), np.uint8)
        m = mask.astype(np.uint8)
        if self.cfg.shifted_opening:
            return cv2.morphologyEx(m, cv2.MORPH_OPEN, square).astype(bool)
        # the erosion marks each square by its bottom-right pixel (the default anchor; nothing
        # outside the image counts), the dilation grows the mark back up and left over it
        marks = cv2.erode(m, square, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        return cv2.dilate(marks, square, anchor=(0, 0)).astype(bool)

    @staticmethod
    def _current_foot(labels: np.ndarray, k: int, box: np.ndarray,
                      halves: tuple[np.ndarray, np.ndarray]
                      ) -> tuple[int, np.ndarray, int] | None:
        """``(row, columns, top)`` of blob ``k`` at its frame (``current_foot``): its foot
        is, of the lowest rows of its pixels in each half of the mask, the higher one (with
        that half's pixels there); its top, of their highest rows, the lower one (the head
        of the nearest silhouette is the highest). None where a half has none of its
        pixels (the blob is one silhouette)."""
        import cv2

        top, left = box[cv2.CC_STAT_TOP], box[cv2.CC_STAT_LEFT]
        window = (slice(top, top + box[cv2.CC_STAT_HEIGHT]),
                  slice(left, left + box[cv2.CC_STAT_WIDTH]))
        blob = labels[window] == k
        ends = []
        for half in halves:
            inside = half[window] & blob
            rows = np.flatnonzero(inside.any(axis=1))
            if len(rows) == 0:
                return None
            ends.append((rows[-1], rows[0], inside))
        row, _, inside = min(ends, key=lambda e: e[0])
        return (int(top + row), left + np.flatnonzero(inside[row]),
                int(top + max(e[1] for e in ends)))

    def _head_ranged(self, foot: np.ndarray, u: float, v_top: float, pose: np.ndarray
                     ) -> np.ndarray:
        """``foot`` moved along its line of sight to the mean of its range and the range at
        which a head ``person_height_m`` tall would be seen at row ``v_top``, column ``u``
        (where the two agree within :data:`HEAD_RANGE_AGREEMENT`; else ``foot``)."""
        from egomod.sim.camera import camera_centre

        fwd, left, up = self._pixel_ray(u, v_top)
        centre = camera_centre(pose, self.camera)
        rise = self.cfg.person_height_m - centre[2]
        if rise <= 0 or up <= 1e-6:
            return foot  # a head below the camera, or a ray that does not rise
        head = math.hypot(fwd, left) * rise / up
        rel = foot - centre[:2]
        r_foot = math.hypot(rel[0], rel[1])
        if r_foot <= 0 or abs(head - r_foot) > HEAD_RANGE_AGREEMENT * r_foot:
            return foot
        return centre[:2] + rel * (0.5 * (head + r_foot) / r_foot)

    def read_frames(self, frames: int) -> range:
        """The frames of a ``frames``-frame clip the walkers are found in: all of them with
        ``edge_frames`` and a mask that reads one frame at a time (segmenter, depth), else
        the inner ones (the residual test compares a frame with one on each side)."""
        if self.cfg.edge_frames and self.cfg.mask in ("segmenter", "depth"):
            return range(frames)
        return range(1, frames - 1)

    def flow_detections(self, clip: np.ndarray, frame_poses: np.ndarray,
                        depth: np.ndarray | None = None) -> np.ndarray:
        """World-frame detections from the clip's ego-motion-compensated frames: rows
        ``(x, y, α, speed)``.

        The walkers' floor points of every frame read (:meth:`read_frames`,
        :meth:`foot_points`), matched between consecutive frames by nearest neighbour
        (one-to-one, gate ``max_speed`` × the frame interval: the paper's trivial
        association), give one detection per match at the later point: heading α [rad] and
        speed [m/s] of the displacement (``readout="pairs"``); with ``readout="tracks"`` the
        matches are chained over the clip and each chain's points share its least-squares
        velocity.
        """
        from egomod.sim.detections import associate_nearest

        dt = self.cfg.clip_duration_s / self.frames
        feet = [self.foot_points(clip, frame_poses, f, depth)
                for f in self.read_frames(len(clip))]
        if self.cfg.readout == "tracks":
            return self._track_detections(feet, dt)
        rows = []
        for a, b in zip(feet, feet[1:], strict=False):
            ia, ib = associate_nearest(a, b, max_distance=self.cfg.max_speed * dt)
            for i, j in zip(ia, ib, strict=True):
                v = (b[j] - a[i]) / dt
                speed = float(np.hypot(v[0], v[1]))
                if self.cfg.min_speed <= speed <= self.cfg.max_speed:
                    rows.append((b[j, 0], b[j, 1], math.atan2(v[1], v[0]), speed))
        return np.array(rows, dtype=np.float64).reshape(-1, 4)

    def _track_detections(self, feet: list[np.ndarray], dt: float) -> np.ndarray:
        """``readout="tracks"``: the floor points of consecutive frames chained by
        nearest-neighbour matches (gate ``track_gate_m``); each chain of at least
        ``min_track_points`` points gets the least-squares velocity of its points over time,
        and each point becomes a detection with it (rows as :meth:`flow_detections`)."""
        from egomod.sim.detections import associate_nearest

        chains = [[(0, p)] for p in feet[0]]
        live = list(range(len(chains)))  # the chains that reached the last frame
        for f in range(1, len(feet)):
            ends = np.array([chains[c][-1][1] for c in live]).reshape(-1, 2)
            ia, ib = associate_nearest(ends, feet[f], max_distance=self.cfg.track_gate_m)
            extended = set(ib.tolist())
            next_live = []
            for i, j in zip(ia, ib, strict=True):
                chains[live[i]].append((f, feet[f][j]))
                next_live.append(live[i])
            for j in range(len(feet[f])):
                if j not in extended:
                    chains.append([(f, feet[f][j])])
                    next_live.append(len(chains) - 1)
            live = next_live
        rows = []
        for chain in chains:
            if len(chain) < self.cfg.min_track_points:
                continue
            t = np.array([f for f, _ in chain], dtype=np.float64) * dt
            p = np.array([q for _, q in chain])
            tc = t - t.mean()
            v = tc @ (p - p.mean(axis=0)) / (tc @ tc)
            speed = float(np.hypot(v[0], v[1]))
            if self.cfg.min_speed <= speed <= self.cfg.max_speed:
                heading = math.atan2(v[1], v[0])
                rows.extend((q[0], q[1], heading, speed) for q in p)
        return np.array(rows, dtype=np.float64).reshape(-1, 4)

    def tokens_of(self, clip: np.ndarray, frame_poses: np.ndarray,
                  depth: np.ndarray | None = None) -> np.ndarray:
        """The ``(N, 16)`` tokens of one clip ``(T, H, W, 3)`` with its ``(T, 7)`` poses (and,
        for ``mask="depth"``, its ``(T, H, W)`` depth images)."""
        det = self.flow_detections(clip, frame_poses, depth)
        n = self.tokens
        out = np.zeros((n, self.dim), dtype=np.float32)
        pool = self.world.heading_pool(det[:, 0], det[:, 1], det[:, 2], bins=BINS)
        total, c, s = pool["count"], pool["sum_cos"], pool["sum_sin"]
        sp = np.bincount(pool["token"], det[pool["keep"], 3], minlength=n)
        div = np.maximum(total, 1)
        out[:, :BINS] = np.log1p(pool["hist"])
        out[:, BINS] = np.log1p(total)
        out[:, BINS + 1] = c / div
        out[:, BINS + 2] = s / div
        out[:, BINS + 3] = c
        out[:, BINS + 4] = s
        out[:, BINS + 5] = sp / div
        out[:, BINS + 6:] = self.world.context(frame_poses)
        return out

    # ------------------------------------------------------------------ geometry
    def _static_depth(self, pose: np.ndarray) -> np.ndarray:
        """The map's static depth at ``pose`` (:meth:`egomod.sim.render.Renderer.depth`),
        remembered for the last 16 poses: a clip's frames each need it up to four times
        (as the frame tested, as two frames' reference, for the foot check). Read only."""
        key = np.asarray(pose, dtype=np.float64).tobytes()
        d = self._depths.get(key)
        if d is None:
            if len(self._depths) >= 16:
                self._depths.pop(next(iter(self._depths)))
            d = self._depths[key] = self._renderer.depth(pose)
            d.setflags(write=False)
        return d

    def static_flow(self, depth: np.ndarray, pose0: np.ndarray, pose1: np.ndarray,
                    depth1: np.ndarray | None = None) -> np.ndarray:
        """``(H, W, 2)`` flow [px] the static world shows from ``pose0`` to ``pose1``.

        ``depth`` is the static depth at ``pose0`` (``(H, W)``, horizontal [m]). NaN where it
        is unknown (nothing in range) and, given ``depth1`` (the static depth at ``pose1``),
        where the point is hidden from ``pose1``: its horizontal range from there exceeds
        ``depth1`` around where it lands by more than :data:`VISIBILITY_TOLERANCE` (a nearer
        wall or piece of furniture is in the way there; :meth:`_visible_from`).
        """
        from egomod.sim.camera import project_points

        pts = self.static_points(depth, pose0)
        ok = np.isfinite(depth)
        uv = np.full(depth.shape + (2,), np.nan)
        if ok.any():
            proj, z = project_points(pts[ok], pose1, self.camera)
            proj[z <= 0.05] = np.nan
            uv[ok] = proj
        if depth1 is not None:
            uv[~self._visible_from(pts, uv, pose1, depth1)] = np.nan
        return uv - self._uv

    def static_points(self, depth: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """``(H, W, 3)`` world points [m] seen at each pixel from ``pose`` at horizontal
        distances ``depth`` ``(H, W)`` (inf / NaN where the depth is)."""
        from egomod.sim.camera import camera_centre, yaw_from_pose

        yaw = float(yaw_from_pose(pose))
        c, s = math.cos(yaw), math.sin(yaw)
        r = self._rays  # base frame, horizontal part of unit length
        world = np.stack([c * r[..., 0] - s * r[..., 1], s * r[..., 0] + c * r[..., 1],
                          r[..., 2]], axis=-1)  # (H, W, 3), horizontal norm 1
        return camera_centre(pose, self.camera) + world * depth[..., None]

    def _visible_from(self, pts: np.ndarray, uv: np.ndarray, pose: np.ndarray,
                      depth: np.ndarray) -> np.ndarray:
        """``(H, W)`` bool: the world points ``pts`` ``(H, W, 3)``, seen at continuous pixels
        ``uv`` ``(H, W, 2)`` from ``pose``, are not behind the static depth ``depth`` there
        (False where ``uv`` is NaN or off the image).

        "There" is the farthest of the four pixel centres around ``uv``: a surface seen at a
        grazing angle changes depth by a lot from one pixel to the next, and a point between
        two of them is visible if it is in front of either.
        """
        from egomod.sim.camera import camera_centre

        h, w = depth.shape
        with np.errstate(invalid="ignore"):
            inside = ((uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0)
                      & (uv[..., 1] < h))
        u = np.where(inside, uv[..., 0] - 0.5, 0.0)
        v = np.where(inside, uv[..., 1] - 0.5, 0.0)
        u0 = np.clip(np.floor(u), 0, w - 1).astype(int)
        v0 = np.clip(np.floor(v), 0, h - 1).astype(int)
        u1, v1 = np.minimum(u0 + 1, w - 1), np.minimum(v0 + 1, h - 1)
        there = np.maximum(np.maximum(depth[v0, u0], depth[v0, u1]),
                           np.maximum(depth[v1, u0], depth[v1, u1]))
        centre = camera_centre(pose, self.camera)
        rng = np.hypot(pts[..., 0] - centre[0], pts[..., 1] - centre[1])
        tol_m, tol_rel = VISIBILITY_TOLERANCE
        with np.errstate(invalid="ignore"):
            return inside & (rng <= there + tol_m + tol_rel * rng)

    def _pixel_ray(self, u: float, v: float) -> tuple[float, float, float]:
        """``(forward, left, up)``: the base-frame ray through continuous pixel ``(u, v)``, as
        :func:`egomod.sim.camera.pixel_rays` (not normalised)."""
        cam = self.camera
        sx, ty = (u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy
        cp, sp = math.cos(cam.pitch_rad), math.sin(cam.pitch_rad)
        return cp - ty * sp, -sx, -sp - ty * cp

    def _floor_point(self, u: float, v: float, pose: np.ndarray) -> np.ndarray | None:
        """World ``(x, y)`` [m] of the floor seen at continuous pixel ``(u, v)``, or None when
        that ray does not go down to the floor within range."""
        from egomod.sim.camera import camera_centre, yaw_from_pose

        cam = self.camera
        fwd, left, up = self._pixel_ray(u, v)
        if up >= -1e-6:
            return None
        centre = camera_centre(pose, cam)
        t = -centre[2] / up  # the ray's parameter at the floor
        if math.hypot(fwd, left) * t > cam.max_range_m:
            return None
        yaw = float(yaw_from_pose(pose))
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([centre[0] + t * (c * fwd - s * left),
                         centre[1] + t * (s * fwd + c * left)])


def _load_segmenter(cfg: EgoFlowConfig):
    """The person segmenter ``cfg`` names, and ``cfg`` with its file's SHA-256 filled in (a
    given ``segmenter_sha256`` must match: a checkpoint trained on another segmenter's
    tokens would read these ones wrongly)."""
    from pathlib import Path

    from egomod.encoders.person_segmenter import SEGMENTER_FILE, PersonSegmenter
    from egomod.io import file_sha256
    from egomod.maps import Site

    path = (Site.load(cfg.site).directory / SEGMENTER_FILE if cfg.segmenter == "site"
            else Path(cfg.segmenter))
    seg = PersonSegmenter.load(path)
    if cfg.edge_frames and not seg.meta.get("edge_frames", False):
        raise ConfigError(f"egoflow: the person segmenter {path} was trained on the clips' "
                          f"inner frames only: train it again (egomod train-segmenter) or "
                          f"set edge_frames: false")
    sha = file_sha256(path)
    if cfg.segmenter_sha256 and cfg.segmenter_sha256 != sha:
        raise ConfigError(f"egoflow: the person segmenter {path} (sha256 {sha[:12]}…) is not "
                          f"the one this config was made with ({cfg.segmenter_sha256[:12]}…)")
    return seg, EgoFlowConfig(**{**cfg.to_dict(), "segmenter_sha256": sha})
