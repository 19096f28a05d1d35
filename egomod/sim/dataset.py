"""The EgoMoD training set: egocentric clips, poses and future MoD targets, in shards.

One **sample** (paper §III-C, §V-C) is

* ``frames``: ``F = 8`` RGB frames ``(F, H, W, 3)`` uint8 over the clip interval ``n``
  (default 2 s), frame ``k`` at ``t0 + n·(k + 1)/F``, so the last frame is at the clip's end
  ``t_end = t0 + n``;
* ``pose``: the robot pose at ``t_end``, the paper's 7-vector ``(x, y, z, qx, qy, qz, qw)``,
  and ``frame_poses``: the pose at every frame (what a localised robot knows; encoders that
  undo the robot's own motion need it);
* ``hist_<T>``: the target MoD histograms ``(rows, cols, B)`` for every horizon ``T``
  (default 10 s and 20 s), accumulated from the privileged detections with
  ``t_end < t ≤ t_end + T`` (``n ≪ T``: the network forecasts, it does not copy);
* ``fov``: the robot's field-of-view mask ``(rows, cols)`` at ``t_end`` (the paper's "local
  observability" crop);
* ``ego``: the egocentric detections ``(t, x, y, α)`` of the clip (Local-StefMap's input);
* ``depth`` (only with ``depth_frames: true``): what a depth camera beside the RGB one saw,
  ``(F, H, W)`` float16, per pixel the horizontal distance [m] to the first surface, people
  included, inf beyond range (:meth:`egomod.sim.render.Renderer.render_rgbd`; the input of
  ``egoflow`` with ``mask: depth``).

A dataset directory holds one shard per scene (``shard_<scene>.npz``, written atomically)
and ``manifest.json`` (site, the site's content hash, scenes, seed, resolved config, git SHA,
every scene file's YAML and SHA-256, shard list with sample counts and SHA-256, per-scene OOD
statistics, the split by scene, the paper's held-out scene and the normalisation constants).
Generation is resumable: a killed run keeps every finished shard; running the same command
again verifies them against the manifest and generates only what is missing. A resume refuses
a folder made from another site, or from the same site since edited (its content hash,
:func:`egomod.paths.site_hash`, differs), so one dataset never mixes shards of two sites; a
manifest written before the hash existed has none and resumes unchecked. One process writes a
folder at a time (``.lock``, :func:`egomod.io.exclusive_lock`); parallel scene workers end with
their parent, ``kill -9`` included.

Scenes come from the site (``maps/<site>/scenes``, the hand-made "paper" scenes), from a
folder of scene files (``scenes_dir``, e.g. a family written by ``egomod scenes generate``),
or from a family drawn on the spot into ``<out>/scenes`` (``family_count``).

**Splits are by whole scene** (:func:`split_scenes`): *test* scenes are never trained on
(the paper's held-out scene, chosen by its out-of-distribution criterion, is always one of
them), *validation* scenes pick the best checkpoint, *train* scenes are the rest. Clips of
one scene are 1.5–3 s apart with overlapping targets, so a split by clip would validate on
near-copies of training samples.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from egomod.config import from_mapping, load_yaml_mapping
from egomod.errors import ConfigError, DatasetError
from egomod.io import atomic_write, exclusive_lock, file_sha256, git_sha
from egomod.mod import DEFAULT_BINS, MapOfDynamics

MANIFEST = "manifest.json"
FORMAT = "egomod.dataset"
VERSION = 1


# ---------------------------------------------------------------------- config
@dataclass(frozen=True)
class DatasetConfig:
    """Everything that determines a dataset (saved, resolved, in its manifest).

    Attributes
    ----------
    site : str
        Site name or folder (``maps/<site>``).
    scenes : tuple of str
        Scene names (file stems); empty = all scenes of the source below.
    scenes_dir : str or None
        A folder of scene files to simulate (e.g. a family from ``egomod scenes generate``);
        None = the site's own ``scenes/`` (unless ``family_count`` is set).
    family_count : int
        > 0: draw a family of this many scenes from the site's flow template with ``seed``
        into ``<out>/scenes`` and simulate it (exclusive with ``scenes_dir``).
    seed : int
        Master seed; scene ``k`` is simulated with ``seed + k`` and its robot starts are drawn
        from ``numpy.random.default_rng([seed, k])``.
    clips_per_scene : int or None
        Samples per scene. None: 185 for the site's own scenes (the paper's 2,500 clips over
        14 scenes), 60 for a scene folder or family (hundreds of scenes).
    clip_stride_s : float or None
        Time between the starts of consecutive clips of one scene [s]. None: 1.5 s for the
        site's own scenes, 3 s for a scene folder or family (60 clips then span 200 s of
        crowd).
    clip_frames : int
        Frames per clip ``F`` (the paper's 8).
    clip_duration_s : float
        The clip interval ``n`` [s].
    horizons_s : tuple of float
        Target horizons ``T`` [s] (the paper's 10 and 20).
    bins : int
        Direction bins ``B``.
    resolution : float
        Target grid cell [m] (the paper's 0.30 m); the grid is the site raster's.
    robot_speed : float
        Robot speed along its routes [m/s].
    camera : dict
        Overrides of the site's :class:`egomod.sim.camera.CameraConfig` (its ``camera.yaml``),
        e.g. ``{"width_px": 64, "height_px": 64}``.
    warmup_s : float or None
        Crowd warm-up before the first clip [s]; None = the scene's own.
    ego_p_detect, ego_noise_std : float
        Detection probability and position noise [m] of the robot's own person detector.
    ego_rate_hz : float
        Rate of that detector [Hz]. At 10 Hz a walker moves less between frames than two
        noisy positions differ, and α would be noise; 2.5 Hz gives usable directions.
    test_scenes, val_scenes : int
        Scenes held out for testing and for validation (default 20 each), fewer in a small
        dataset (see :func:`split_scenes`).
    depth_frames : bool
        Also store each frame's depth image (``depth``, float16, about 2 bytes a pixel
        before compression): for ``egoflow`` with ``mask: depth`` (a robot with an RGB-D
        camera).
    """

    site: str = "hospital"
    scenes: tuple[str, ...] = ()
    scenes_dir: str | None = None
    family_count: int = 0
    seed: int = 0
    clips_per_scene: int | None = None
    clip_stride_s: float | None = None
    clip_frames: int = 8
    clip_duration_s: float = 2.0
    horizons_s: tuple[float, ...] = (10.0, 20.0)
    bins: int = DEFAULT_BINS
    resolution: float = 0.3
    robot_speed: float = 0.8
    camera: dict = field(default_factory=dict)
    warmup_s: float | None = None
    ego_p_detect: float = 0.9
    ego_noise_std: float = 0.1
    ego_rate_hz: float = 2.5
    test_scenes: int = 20
    val_scenes: int = 20
    depth_frames: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "scenes", tuple(str(s) for s in self.scenes))
        if not isinstance(self.depth_frames, bool):
            raise ConfigError(f"dataset config: depth_frames must be true or false, got "
                              f"{self.depth_frames!r}")
        for key in ("family_count", "test_scenes", "val_scenes"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ConfigError(f"dataset config: {key} must be an integer >= 0, got {v!r}")
        if self.family_count and self.scenes_dir is not None:
            raise ConfigError("dataset config: give scenes_dir or family_count, not both")
        if self.scenes_dir is not None:
            object.__setattr__(self, "scenes_dir", str(self.scenes_dir))
        many = self.family_count > 0 or self.scenes_dir is not None
        if self.clips_per_scene is None:
            object.__setattr__(self, "clips_per_scene", 60 if many else 185)
        if self.clip_stride_s is None:
            object.__setattr__(self, "clip_stride_s", 3.0 if many else 1.5)
        object.__setattr__(self, "horizons_s", tuple(float(h) for h in self.horizons_s))
        object.__setattr__(self, "camera", dict(self.camera))
        positive = {
            "clips_per_scene": self.clips_per_scene,
            "clip_stride_s": self.clip_stride_s,
            "clip_frames": self.clip_frames,
            "clip_duration_s": self.clip_duration_s,
            "resolution": self.resolution,
            "robot_speed": self.robot_speed,
        }
        for key, v in positive.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"dataset config: {key} must be > 0, got {v!r}")
        if self.clip_frames < 2:
            raise ConfigError(f"dataset config: clip_frames must be >= 2, got {self.clip_frames}")
        if not self.horizons_s or any(not (h > self.clip_duration_s) for h in self.horizons_s):
            raise ConfigError(
                f"dataset config: horizons_s {self.horizons_s} must be non-empty and each longer "
                f"than the clip ({self.clip_duration_s} s): the targets forecast, n << T"
            )
        if not (self.ego_rate_hz > 0):
            raise ConfigError(f"dataset config: ego_rate_hz must be > 0, got {self.ego_rate_hz}")
        if not (0 <= self.ego_p_detect <= 1) or self.ego_noise_std < 0:
            raise ConfigError("dataset config: ego_p_detect must be in [0, 1], ego_noise_std >= 0")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["scenes"] = list(self.scenes)
        d["horizons_s"] = list(self.horizons_s)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, where: str = "dataset config") -> DatasetConfig:
        return from_mapping(cls, d, where=where)

    @classmethod
    def from_yaml(cls, path: str | os.PathLike) -> DatasetConfig:
        return cls.from_dict(load_yaml_mapping(path, what="dataset config"), where=str(path))

    def horizon_key(self, h: float) -> str:
        """The array name of a horizon's targets, e.g. ``hist_10`` for 10 s."""
        return f"hist_{h:g}".replace(".", "p")


# ---------------------------------------------------------------------- helpers
def positions_at(tracks: np.ndarray, record_dt: float, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Agent ids and positions at time ``t`` [s], linearly interpolated between records.

    Agents present in both neighbouring records are interpolated; an agent present in only
    one of them (it entered or left in between) is taken from the nearer one.

    Returns
    -------
    ids : ndarray of int64, shape (A,)
    xy : ndarray of float64, shape (A, 2)
    """
    times = tracks[:, 0]
    t_lo = times[0] + math.floor((t - times[0]) / record_dt + 1e-9) * record_dt
    lo = tracks[np.abs(times - t_lo) < 1e-6]
    hi = tracks[np.abs(times - (t_lo + record_dt)) < 1e-6]
    w = (t - t_lo) / record_dt
    if w < 1e-9 or len(hi) == 0:
        return lo[:, 1].astype(np.int64), lo[:, 2:4].copy()
    ids_lo, ids_hi = lo[:, 1], hi[:, 1]
    common, ia, ib = np.intersect1d(ids_lo, ids_hi, return_indices=True)
    xy = (1 - w) * lo[ia, 2:4] + w * hi[ib, 2:4]
    near = lo if w < 0.5 else hi
    only = near[~np.isin(near[:, 1], common)]
    ids = np.concatenate([common, only[:, 1]]).astype(np.int64)
    return ids, np.concatenate([xy, only[:, 2:4]])


def window_mod(detections: np.ndarray, t_start: float, t_stop: float, *, grid,
               bins: int = DEFAULT_BINS) -> MapOfDynamics:
    """The MoD of the detections ``(t, x, y, α)`` with ``t_start < t ≤ t_stop``.

    ``detections`` must be sorted by time (as :func:`~egomod.sim.detections.
    privileged_detections` returns them). This is the paper's supervision: accumulate the
    next ``T`` seconds after the clip.
    """
    t = detections[:, 0]
    d = detections[np.searchsorted(t, t_start, side="right"):
                   np.searchsorted(t, t_stop, side="right")]
    return MapOfDynamics.from_detections(
        d[:, 1], d[:, 2], d[:, 3], grid=grid, bins=bins,
        metadata={"source": "privileged detections", "time_window": [t_start, t_stop],
                  "horizon_s": t_stop - t_start})


def split_statistics(flows: np.ndarray) -> dict[str, float]:
    """The paper's out-of-distribution statistics of one scene's GT flow maps.

    Parameters
    ----------
    flows : ndarray, shape (K, rows, cols)
        Normalised GT flow maps of the scene's samples (one horizon).

    Returns
    -------
    dict
        ``flow_std``: the per-cell standard deviation across samples, averaged over the cells
        that see motion in at least one sample; ``mean_corr``: the mean Pearson correlation
        between each sample's map and the scene's mean map (over the same cells).
    """
    flows = np.asarray(flows, dtype=np.float64)
    active = flows.max(axis=0) > 0
    if not np.any(active) or len(flows) < 2:
        return {"flow_std": 0.0, "mean_corr": 1.0}
    f = flows[:, active]  # (K, C)
    std = float(f.std(axis=0).mean())
    mean = f.mean(axis=0)
    fc = f - f.mean(axis=1, keepdims=True)
    mc = mean - mean.mean()
    denom = np.linalg.norm(fc, axis=1) * np.linalg.norm(mc)
    corr = np.divide(fc @ mc, denom, out=np.zeros(len(f)), where=denom > 0)
    return {"flow_std": std, "mean_corr": float(corr.mean())}


def split_scenes(names: Sequence[str], stats: dict[str, dict[str, float]], *, test: int,
                 val: int, seed: int) -> dict[str, list[str]]:
    """Split scenes into ``train``, ``val`` and ``test`` lists (disjoint, each sorted).

    The paper's held-out scene (:func:`choose_test_scene` on ``stats``) is always a test
    scene. With ``n`` scenes, ``min(test, max(1, n // 5))`` are test scenes and
    ``min(val, max(1, n // 7))`` validation scenes (none with fewer than 2 and 3 scenes);
    the others than the paper's are drawn with ``numpy.random.default_rng([seed, 7])``. 14
    scenes give 2 / 2 / 10, 100 give 20 / 14 / 66, 200 give 20 / 20 / 160 (test / val /
    train).
    """
    names = sorted(names)
    n = len(names)
    n_test = min(test, max(1, n // 5)) if n >= 2 and test > 0 else 0
    n_val = min(val, max(1, n // 7)) if n >= 3 and val > 0 else 0
    out: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    if n_test:
        first = choose_test_scene({k: stats[k] for k in names})
        rest = [s for s in names if s != first]
        order = [rest[i] for i in np.random.default_rng([seed, 7]).permutation(len(rest))]
        out["test"] = sorted([first, *order[:n_test - 1]])
        out["val"] = sorted(order[n_test - 1:n_test - 1 + n_val])
        out["train"] = sorted(order[n_test - 1 + n_val:])
    else:
        out["train"] = names
    return out


def choose_test_scene(stats: dict[str, dict[str, float]]) -> str:
    """The held-out scene by the paper's criterion: highest flow std, lowest mean correlation.

    When no scene is best on both, the one with the best sum of the two ranks wins (ties:
    the higher std).
    """
    names = sorted(stats)
    by_std = sorted(names, key=lambda s: -stats[s]["flow_std"])
    by_corr = sorted(names, key=lambda s: stats[s]["mean_corr"])
    if by_std[0] == by_corr[0]:
        return by_std[0]
    rank = {s: by_std.index(s) + by_corr.index(s) for s in names}
    return min(names, key=lambda s: (rank[s], -stats[s]["flow_std"]))


# ---------------------------------------------------------------------- one scene
def generate_scene(
    config: DatasetConfig, scene_index: int, scene_name: str, *, progress: bool = False,
    scene_path: str | os.PathLike | None = None,
) -> dict[str, np.ndarray]:
    """Simulate one scene and build its samples (the unit of work of a shard).

    ``scene_path`` is the scene file (default ``<site>/scenes/<scene_name>.yaml``). Returns the
    shard's arrays (see the module doc); deterministic in ``(config, scene_index)`` and the
    scene file.
    """
    from egomod.maps import Site
    from egomod.sim.camera import CameraConfig
    from egomod.sim.detections import egocentric_detections, privileged_detections
    from egomod.sim.raycast import fov_mask
    from egomod.sim.render import Renderer, walls_and_solids
    from egomod.sim.routes import drive, load_routes
    from egomod.sim.scene import load_scene

    site = Site.load(config.site)
    geometry = site.geometry
    grid = site.occupancy.grid
    if abs(grid.resolution - config.resolution) > 1e-12:
        grid = geometry.grid(config.resolution)
    if scene_path is None:
        scene_path = site.directory / "scenes" / f"{scene_name}.yaml"
    scene = load_scene(scene_path, places=site.places, geometry=geometry)
    # The shard records the scene by file name (its text and SHA-256 are in the manifest):
    # the same dataset made in another folder, or on another machine, is byte-identical.
    scene = dataclasses.replace(scene, source=Path(scene_path).name)
    routes = list(load_routes(site.directory / "routes.yaml", geometry=geometry).values())
    camera = CameraConfig.from_dict({**CameraConfig.for_site(site.directory).to_dict(),
                                     **config.camera})
    # Full-height walls occlude the view (and detections); furniture is drawn but low.
    segments, groups, solids = walls_and_solids(geometry)
    renderer = Renderer(segments, groups, camera, solids=solids)

    n, nf = config.clip_duration_s, config.clip_frames
    traj = scene_crowd(config, scene_index, scene, geometry, progress=progress)
    data = traj.data
    t_first = float(data[0, 0])
    detections = privileged_detections(data)  # (D, 4) t, x, y, α sorted by t; no ids used

    rng = np.random.default_rng([config.seed, scene_index])
    k_clips = config.clips_per_scene
    frames = np.zeros((k_clips, nf, camera.height_px, camera.width_px, 3), dtype=np.uint8)
    depth = (np.zeros((k_clips, nf, camera.height_px, camera.width_px), dtype=np.float16)
             if config.depth_frames else None)
    poses = np.zeros((k_clips, 7), dtype=np.float32)
    frame_poses = np.zeros((k_clips, nf, 7), dtype=np.float32)
    t_end = np.zeros(k_clips)
    route_idx = np.zeros(k_clips, dtype=np.int16)
    hists = {h: np.zeros((k_clips, *grid.shape, config.bins), dtype=np.uint16)
             for h in config.horizons_s}
    fov = np.zeros((k_clips, *grid.shape), dtype=bool)
    ego_rows, ego_offsets = [], [0]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=k_clips, desc=f"clips {scene_name}", unit="clip", leave=False)
    for k in range(k_clips):
        t0 = t_first + k * config.clip_stride_s
        r = int(rng.integers(len(routes)))
        route = routes[r]
        offset = float(rng.uniform(0.0, route.length_m))
        t_frames = t0 + n * (np.arange(nf) + 1) / nf
        # Drive the route from `offset` over the clip; sample the robot at the frame times.
        t_drive, pose_drive = drive(route, speed=config.robot_speed, dt=n / nf, loop=True,
                                    start_offset_m=offset, duration_s=n)
        clip_poses = pose_drive[1 : nf + 1]  # (F, 7): pose k at t0 + n·(k+1)/F
        for f in range(nf):
            ids, xy = positions_at(data, traj.record_dt, float(t_frames[f]))
            if depth is None:
                frames[k, f] = renderer.render(clip_poses[f], xy, ids)
            else:
                frames[k, f], depth[k, f] = renderer.render_rgbd(clip_poses[f], xy, ids)
        poses[k] = clip_poses[-1]
        frame_poses[k] = clip_poses
        t_end[k] = t_frames[-1]
        route_idx[k] = r
        fov[k] = fov_mask(grid, clip_poses[-1], camera, segments)
        for h in config.horizons_s:
            mod = window_mod(detections, t_end[k], t_end[k] + h, grid=grid, bins=config.bins)
            hists[h][k] = mod.histograms.astype(np.uint16)
        # The robot's own detections during the clip, at the crowd's record times.
        # The robot's detector runs at ego_rate_hz on the crowd's record times, ending at t_end.
        step = max(1, round(1.0 / (config.ego_rate_hz * traj.record_dt)))
        last = math.floor((t_end[k] - t_first) / traj.record_dt + 1e-9)
        first = math.ceil((t0 - t_first) / traj.record_dt - 1e-9)
        rec_t = t_first + np.arange(last, first - 1, -step)[::-1] * traj.record_dt
        xyyaw = np.array([_interp_pose(t_frames, clip_poses, t) for t in rec_t])
        window = data[(data[:, 0] >= rec_t[0] - 1e-6) & (data[:, 0] <= rec_t[-1] + 1e-6)]
        ego = egocentric_detections(
            window, rec_t, xyyaw, segments, hfov=camera.hfov_rad, max_range=camera.max_range_m,
            seed=int(rng.integers(2**31)), p_detect=config.ego_p_detect,
            noise_std=config.ego_noise_std,
        ) if len(window) else np.zeros((0, 4))
        ego_rows.append(ego.astype(np.float32))
        ego_offsets.append(ego_offsets[-1] + len(ego))
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()
    out = {
        "frames": frames,
        "poses": poses,
        "frame_poses": frame_poses,
        "t_end": t_end,
        "route": route_idx,
        "fov": fov,
        "ego": np.concatenate(ego_rows) if ego_rows else np.zeros((0, 4), np.float32),
        "ego_offsets": np.asarray(ego_offsets, dtype=np.int64),
    }
    if depth is not None:
        out["depth"] = depth
    for h in config.horizons_s:
        out[config.horizon_key(h)] = hists[h]
    out["_grid"] = np.array(json.dumps(grid.to_dict()))
    out["_sim"] = np.array(json.dumps(traj.metadata))
    return out


def scene_crowd(config: DatasetConfig, scene_index: int, scene, geometry, *,
                progress: bool = False):
    """The crowd of scene ``scene_index`` exactly as :func:`generate_scene` simulates it.

    The same trajectories again (JuPedSim runs are bit-identical per seed), for analyses that
    need what the shards do not keep, e.g. the true motion of the people a clip saw
    (:mod:`egomod.probe`). Clip ``k`` ends at ``t_first + k·clip_stride_s + clip_duration_s``
    with ``t_first`` the first record time.
    """
    from egomod.sim.crowd import simulate

    horizon = max(config.horizons_s)
    duration = ((config.clips_per_scene - 1) * config.clip_stride_s + config.clip_duration_s
                + horizon + 0.5)
    return simulate(scene, geometry, duration_s=duration, seed=config.seed + scene_index,
                    warmup_s=config.warmup_s, progress=progress)


def _interp_pose(t_frames: np.ndarray, poses: np.ndarray, t: float) -> tuple[float, float, float]:
    """``(x, y, yaw)`` of the robot at time ``t`` from the clip's frame poses (nearest yaw)."""
    from egomod.sim.camera import yaw_from_pose

    k = int(np.clip(np.searchsorted(t_frames, t), 0, len(t_frames) - 1))
    x = float(np.interp(t, t_frames, poses[:, 0]))
    y = float(np.interp(t, t_frames, poses[:, 1]))
    return x, y, float(yaw_from_pose(poses[k]))


# ---------------------------------------------------------------------- the directory
def _read_manifest(man: Path) -> dict:
    """A manifest file's content, checked for format and version."""
    try:
        manifest = json.loads(man.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{man}: corrupt manifest ({exc})") from exc
    if manifest.get("format") != FORMAT or manifest.get("version") != VERSION:
        raise DatasetError(f"{man}: not an egomod dataset manifest of version {VERSION}")
    return manifest


def _check_output_dir(out: Path, config: DatasetConfig, site, site_hash: str) -> dict | None:
    """The manifest to resume from, None for a fresh directory; errors for anything else.

    A manifest of another site, or of this site with another content hash (``site_hash``, of
    ``site.directory``), is refused: resuming would mix two sites' shards in one dataset. A
    manifest without ``site_hash`` (written before it was recorded) cannot be checked and is
    resumed as it is.
    """
    man = out / MANIFEST
    if man.is_file():
        manifest = _read_manifest(man)
        if manifest.get("site") != config.site:
            raise DatasetError(
                f"{out} holds a dataset of site {manifest.get('site')!r}, not {config.site!r} "
                "(one dataset is made from one site): use a new --out")
        old_hash = manifest.get("site_hash")
        if old_hash is not None and old_hash != site_hash:
            raise DatasetError(
                f"{out} was made from site {manifest['site']!r} with hash {old_hash[:12]}…; "
                f"site {config.site!r} ({site.directory}) now hashes {site_hash[:12]}… (a "
                "different or edited site): use a new --out")
        # a key the manifest lacks was added to the config since: it had its default then
        defaults = {f.name: f.default for f in dataclasses.fields(DatasetConfig)
                    if f.default is not dataclasses.MISSING}
        old = {**defaults, **manifest.get("config", {})}
        new = config.to_dict()
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        if diff:
            k = diff[0]
            raise DatasetError(
                f"{out}: holds a dataset made with another config ({k}: {old.get(k)!r} there, "
                f"{new.get(k)!r} now); use another --out or the same settings to resume"
            )
        return manifest
    # A family dataset writes its scene folder first: a run killed right then left only that.
    ok = {"scenes"} if config.family_count else set()
    if out.exists() and any(p for p in out.iterdir()
                            if not p.name.startswith(".") and p.name not in ok):
        raise DatasetError(
            f"{out}: not empty and has no {MANIFEST} (not a dataset, or a partial copy); "
            "choose an empty or new folder"
        )
    return None


def _write_manifest(out: Path, manifest: dict) -> None:
    with atomic_write(out / MANIFEST, "w") as fh:
        json.dump(manifest, fh, indent=1)
        fh.write("\n")


def generate(
    config: DatasetConfig,
    out: str | os.PathLike,
    *,
    workers: int = 1,
    progress: bool = True,
    on_shard=None,
) -> dict:
    """Generate (or resume) a dataset in ``out``; returns the final manifest.

    Parameters
    ----------
    config
        What to generate.
    out
        Output folder: new, empty, or one holding a manifest of the *same* config (resume).
    workers
        Scenes simulated in parallel processes.
    progress
        Show a progress bar over scenes.
    on_shard
        Optional callback ``on_shard(scene_name)`` after each shard lands (tests use it to
        interrupt a run).

    Raises
    ------
    egomod.errors.LockedError
        Another process is writing ``out`` (it holds ``out/.lock``).
    egomod.errors.DatasetError
        ``out`` holds something else: another config, another site, the same site since
        edited (its :func:`~egomod.paths.site_hash` differs), or files but no manifest.

    With ``workers > 1`` the scenes run in ``spawn``-ed processes that end with this one
    (:func:`_worker_init`); SIGTERM stops the run like Ctrl-C (the running scenes are dropped,
    the landed shards kept: the same command resumes). Spawned workers import the calling
    script again, so a script that calls this with ``workers > 1`` needs the usual
    ``if __name__ == "__main__":`` guard.
    """
    from egomod.maps import Site
    from egomod.paths import site_hash

    out = Path(out)
    site = Site.load(config.site)
    digest = site_hash(site.directory)
    with exclusive_lock(out, what="egomod simulate"):
        return _generate(config, out, site, digest, workers=workers, progress=progress,
                         on_shard=on_shard)


def _generate(config: DatasetConfig, out: Path, site, digest: str, *, workers: int,
              progress: bool, on_shard) -> dict:
    """:func:`generate` in the folder ``out`` it holds the lock of."""
    manifest = _check_output_dir(out, config, site, digest)
    if config.family_count:
        _write_family_scenes(config, site, out / "scenes")  # identical on a resume
    paths = _scene_paths(config, site, out)
    scenes = list(config.scenes) or list(paths)
    unknown = [s for s in scenes if s not in paths]
    if unknown:
        where = config.scenes_dir or f"site {config.site!r}"
        raise ConfigError(f"unknown scene(s) {unknown} in {where}: {sorted(paths)}")
    from egomod.sim.scene import load_scene

    for name in scenes:  # every scene file checked before the first is simulated
        load_scene(paths[name], places=site.places, geometry=site.geometry)
    files = {}
    for name in scenes:  # the file's name only: no path of this machine in the manifest
        text = paths[name].read_text(encoding="utf-8")
        files[name] = {"file": paths[name].name, "sha256": file_sha256(paths[name]),
                       "yaml": text}
    if manifest is not None:
        for name in scenes:
            old = manifest.get("scene_files", {}).get(name, {}).get("sha256")
            if old != files[name]["sha256"]:
                raise DatasetError(
                    f"{out}: scene {name!r} ({paths[name]}) is not the file this dataset was "
                    f"started with (SHA-256 {str(old)[:12]} there, {files[name]['sha256'][:12]} "
                    f"now); use another --out, or restore the scene file to resume")
    out.mkdir(parents=True, exist_ok=True)
    if manifest is None:
        manifest = {
            "format": FORMAT,
            "version": VERSION,
            "site": config.site,
            "site_hash": digest,
            "scenes": scenes,
            "seed": config.seed,
            "config": config.to_dict(),
            "git_sha": git_sha(),
            "scene_source": ("family in scenes/" if config.family_count else
                             config.scenes_dir if config.scenes_dir is not None else
                             "the site's scenes/"),
            "scene_files": files,
            "shards": {},
            "complete": False,
        }
        _write_manifest(out, manifest)
    # Verify the shards a previous run finished; regenerate any that are missing or corrupt.
    for name, entry in list(manifest["shards"].items()):
        path = out / entry["file"]
        if not path.is_file() or file_sha256(path) != entry["sha256"]:
            del manifest["shards"][name]
    todo = [(scenes.index(s), s) for s in scenes if s not in manifest["shards"]]
    t_start = time.perf_counter()

    def land(scene_name: str, arrays: dict, seconds: float) -> None:
        path = out / f"shard_{scene_name}.npz"
        with atomic_write(path) as fh:
            np.savez_compressed(fh, **arrays)
        manifest["shards"][scene_name] = {
            "file": path.name,
            "samples": int(len(arrays["poses"])),
            "sha256": file_sha256(path),
            "seconds": round(seconds, 2),
        }
        _write_manifest(out, manifest)
        if on_shard is not None:
            on_shard(scene_name)

    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(scenes), initial=len(scenes) - len(todo), desc="scenes",
                   unit="scene")
    try:
        if workers > 1 and len(todo) > 1:
            import multiprocessing
            from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

            # "spawn": the workers are our own children (the death signal of _worker_init is
            # tied to us; forkserver's would be the server's), fresh interpreters that inherit
            # no signal handler nor lock of ours.
            pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                                       initargs=(os.getpid(),),
                                       mp_context=multiprocessing.get_context("spawn"))
            restore = _raise_on_sigterm()
            try:
                futs = {pool.submit(_timed_scene, config, k, s, paths[s]): s for k, s in todo}
                while futs:
                    # A timed wait: a signal may land in another thread, and its Python handler
                    # runs only when this (main) thread wakes; an untimed one could sleep a scene.
                    done, _ = wait(futs, timeout=0.5, return_when=FIRST_COMPLETED)
                    for fut in sorted(done, key=lambda f: scenes.index(futs[f])):
                        # pop: a finished future holds its shard's arrays (~40 MB for a hospital
                        # scene) for as long as it is referenced; 200 scenes would pile up 8 GB
                        name = futs.pop(fut)
                        arrays, seconds = fut.result()
                        del fut
                        land(name, arrays, seconds)
                        del arrays
                        if bar is not None:
                            bar.update()
                    del done
            except BaseException:
                # Interrupted (Ctrl-C, SIGTERM) or a scene failed: stop the scenes still running
                # rather than wait for them; the shards that landed stay, so the run resumes.
                # (Before shutdown: it drops the pool's list of processes.)
                for proc in list((getattr(pool, "_processes", None) or {}).values()):
                    proc.terminate()
                pool.shutdown(wait=True, cancel_futures=True)  # at once: no worker left to wait
                raise
            else:
                pool.shutdown(wait=True)
            finally:
                restore()
        else:
            for k, s in todo:
                arrays, seconds = _timed_scene(config, k, s, paths[s])
                land(s, arrays, seconds)
                if bar is not None:
                    bar.update()
    finally:  # also when interrupted: the bar's last line before the error's
        if bar is not None:
            bar.close()
    manifest["generation_seconds"] = round(
        manifest.get("generation_seconds", 0.0) + time.perf_counter() - t_start, 2)
    _finalise(out, manifest, config)
    return manifest


PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _worker_init(parent_pid: int) -> None:
    """Initializer of a scene worker: end when the parent process ends, ``kill -9`` included.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGTERM)`` has the kernel send SIGTERM when the parent
    dies; a parent that died before the call is caught by the ``getppid`` check after it.
    Elsewhere (or if prctl fails) a daemon thread polls ``getppid`` once a second: an orphan
    is re-parented, so its parent pid changes. Either way SIGTERM's default action (end) is
    restored, and the worker ends without waiting for its scene.
    """
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    armed = False
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:  # the parent is already gone
        os._exit(1)
    if not armed:
        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(1.0)
            os._exit(1)

        threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _raise_on_sigterm():
    """Turn SIGTERM into KeyboardInterrupt (an orderly stop) until the returned call undoes it.

    Only in the main thread (elsewhere signal handlers cannot be set; nothing is changed).
    """
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def on_term(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    old = signal.signal(signal.SIGTERM, on_term)
    return lambda: signal.signal(signal.SIGTERM, old)


def _timed_scene(config: DatasetConfig, k: int, name: str, path: Path) -> tuple[dict, float]:
    t = time.perf_counter()
    arrays = generate_scene(config, k, name, scene_path=path)
    return arrays, time.perf_counter() - t


def _scene_paths(config: DatasetConfig, site, out: Path) -> dict[str, Path]:
    """Scene name → file, from the config's source of scenes (see :class:`DatasetConfig`)."""
    from egomod.sim.families import FAMILY_FILE, scene_files
    from egomod.sim.scene import list_scenes

    if config.family_count:
        files = scene_files(out / "scenes")
    elif config.scenes_dir is not None:
        d = Path(config.scenes_dir)
        files = scene_files(d)
        fam = d / FAMILY_FILE
        if fam.is_file():
            fam_site = json.loads(fam.read_text()).get("site")
            if fam_site != site.name:
                raise ConfigError(f"{d}: a scene family of site {fam_site!r}, not of "
                                  f"{site.name!r}; give --site {fam_site}")
    else:
        files = list_scenes(site.directory)
    return {p.stem: p for p in files}


def _write_family_scenes(config: DatasetConfig, site, folder: Path) -> None:
    """Draw the config's family (``family_count`` scenes, ``seed``) into ``folder``."""
    from egomod.sim.families import generate_family, load_flow_template, write_family

    template = load_flow_template(site.directory)
    scenes = generate_family(template, count=config.family_count, seed=config.seed)
    folder.parent.mkdir(parents=True, exist_ok=True)
    write_family(scenes, folder, template=template, count=config.family_count,
                 seed=config.seed)


def _finalise(out: Path, manifest: dict, config: DatasetConfig) -> None:
    """Split statistics, the held-out scene and the normalisation constants."""
    h0 = config.horizons_s[0]

    def flow(name: str, h: float) -> np.ndarray:  # one scene at a time: memory stays flat
        with np.load(out / manifest["shards"][name]["file"]) as z:
            return z[config.horizon_key(h)].sum(axis=-1).astype(np.float64)

    nonzero = [f[f > 0] for f in (flow(name, h0) for name in manifest["scenes"])]
    scale = max(float(np.percentile(np.concatenate(nonzero), 99))
                if any(v.size for v in nonzero) else 1.0, 1.0)
    del nonzero
    stats = {name: split_statistics(np.clip(flow(name, h0) / scale, 0, 1))
             for name in manifest["scenes"]}
    splits = split_scenes(list(stats), stats, test=config.test_scenes, val=config.val_scenes,
                          seed=config.seed)
    test = choose_test_scene(stats) if splits["test"] else None
    # Normalisation from the training scenes only: validation and test scenes stay unseen.
    norm = {"entropy_scale": math.log(config.bins), "flow_scale": {}}
    for h in config.horizons_s:
        vals = []
        for name in splits["train"]:
            f = flow(name, h)
            vals.append(f[f > 0])
        v = np.concatenate(vals) if vals else np.zeros(0)
        norm["flow_scale"][f"{h:g}"] = float(max(np.percentile(v, 99), 1.0)) if v.size else 1.0
    manifest["split_statistics"] = stats
    manifest["splits"] = splits
    manifest["test_scene"] = test
    manifest["normalisation"] = norm
    manifest["samples"] = int(sum(e["samples"] for e in manifest["shards"].values()))
    manifest["complete"] = True
    _write_manifest(out, manifest)


# ---------------------------------------------------------------------- reading
class Dataset:
    """A generated dataset directory, read-only.

    ``Dataset(path)`` checks the manifest; :meth:`load_shard` returns one scene's arrays.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        man = self.path / MANIFEST
        if not man.is_file():
            raise DatasetError(f"{self.path}: no {MANIFEST} (not an egomod dataset folder)")
        self.manifest = _read_manifest(man)
        if not self.manifest.get("complete"):
            raise DatasetError(f"{self.path}: generation did not finish; run it again to resume")
        self.config = DatasetConfig.from_dict(self.manifest["config"], where=str(man))

    @property
    def scenes(self) -> list[str]:
        return list(self.manifest["scenes"])

    @property
    def site_hash(self) -> str | None:
        """The content hash of the site the dataset was made from (None: not recorded)."""
        return self.manifest.get("site_hash")

    @property
    def test_scene(self) -> str | None:
        """The paper's held-out scene (its out-of-distribution criterion); a test scene."""
        return self.manifest.get("test_scene")

    @property
    def splits(self) -> dict[str, list[str]]:
        """``{"train": [...], "val": [...], "test": [...]}``, disjoint, by whole scene.

        A dataset written before splits existed has the paper's scene as its only test scene
        and no validation scene.
        """
        if "splits" in self.manifest:
            return {k: list(v) for k, v in self.manifest["splits"].items()}
        test = [self.test_scene] if self.test_scene else []
        return {"train": [s for s in self.scenes if s not in test], "val": [], "test": test}

    def load_shard(self, scene: str, keys: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """The arrays of one scene's shard (all, or only ``keys``)."""
        entry = self.manifest["shards"].get(scene)
        if entry is None:
            raise DatasetError(f"{self.path}: no shard for scene {scene!r} ({self.scenes})")
        path = self.path / entry["file"]
        if not path.is_file():
            raise DatasetError(f"{path}: shard listed in the manifest is missing")
        try:
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k] for k in (keys if keys is not None else z.files)}
        except Exception as exc:  # truncated zip, missing key
            raise DatasetError(f"{path}: cannot read shard ({exc})") from exc

    def grid(self):
        from egomod.grid import GridSpec

        first = self.scenes[0]
        return GridSpec.from_json(str(self.load_shard(first, ["_grid"])["_grid"]))
