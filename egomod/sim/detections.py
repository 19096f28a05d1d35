"""Detections (x, y, α) as the paper makes them, and the §V-B camera-pipeline comparison.

Three sources of detections, all returning rows ``(t [s], x [m], y [m], α [rad])``:

* **privileged** (:func:`privileged_detections`): the simulator's positions at every recorded
  frame, *without* their ids; α from the centroid displacement between consecutive frames with
  the paper's "trivial" nearest-neighbour association (:func:`associate_nearest`);
* **external cameras** (:func:`camera_detections`): static cameras (``cameras.yaml``) that see
  only who is in their field of view, within range and not behind a wall, each with a
  detection probability and Gaussian position noise; detections of one person by several
  cameras are fused; then the same association gives α;
* **egocentric** (:func:`egocentric_detections`): the same model for the robot's own camera
  along its trajectory (the input of the Local-StefMap baseline).

:func:`compare_mods` scores a MoD built from camera detections against one built from the
simulator's (Jensen–Shannon divergence and Bhattacharyya distance for the flow, direction and
entropy maps, angular similarity for the direction), as the paper reports in §V-B.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from egomod.config import safe_load_unique
from egomod.errors import ConfigError, InvalidArgumentError
from egomod.io import one_line
from egomod.mod import MapOfDynamics

CAMERA_DETECTOR_RATE_HZ = 2.5
"""Default rate [Hz] of the external cameras' person detector (:func:`camera_detections`)."""

MIN_COMPARE_DETECTIONS = 50
"""Directed detections each MoD needs before :func:`camera_experiment` compares them. Fewer
fill only single-detection cells, whose entropy is 0: at 10 s of the quiet
``h12_night_shift`` (30 camera detections) the two entropy maps shared no cell (Bhattacharyya
distance ∞), at 20 s (78) they did. With no detection at all every JS divergence is 0, which
reads as perfect agreement."""

DEFAULT_GATE = 0.6
"""Association gate [m]: the farthest a person is assumed to move between two frames (at
10 Hz this is 6 m/s, far above walking speed, yet below the usual spacing of two people)."""


# ---------------------------------------------------------------------- association
def associate_nearest(prev, cur, *, max_distance: float = DEFAULT_GATE):
    """Match current points to previous ones by nearest neighbour, one-to-one.

    Greedy on the global list of pairs sorted by distance: the closest pair is matched first,
    then the closest pair among the points left, and so on, up to ``max_distance``. This is
    the paper's "trivial nearest-neighbour association": no motion model, no track memory.

    Parameters
    ----------
    prev : array_like, shape (N, 2)
    cur : array_like, shape (M, 2)
    max_distance : float
        Gate [m]; pairs farther apart are never matched.

    Returns
    -------
    prev_idx, cur_idx : ndarray of int64, shape (K,)
        Matched index pairs, ordered by increasing distance.
    """
    p = np.asarray(prev, dtype=np.float64).reshape(-1, 2)
    c = np.asarray(cur, dtype=np.float64).reshape(-1, 2)
    if not (math.isfinite(max_distance) and max_distance > 0):
        raise InvalidArgumentError(f"max_distance must be finite and > 0 m, got {max_distance!r}")
    if len(p) == 0 or len(c) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    d = np.hypot(p[:, None, 0] - c[None, :, 0], p[:, None, 1] - c[None, :, 1])  # (N, M)
    order = np.argsort(d, axis=None, kind="stable")
    order = order[d.ravel()[order] <= max_distance]
    used_p = np.zeros(len(p), dtype=bool)
    used_c = np.zeros(len(c), dtype=bool)
    pi, ci = [], []
    limit = min(len(p), len(c))
    for flat in order.tolist():  # at most N·M pairs of a few people: a short loop
        a, b = divmod(flat, len(c))
        if used_p[a] or used_c[b]:
            continue
        used_p[a] = used_c[b] = True
        pi.append(a)
        ci.append(b)
        if len(pi) == limit:
            break
    return np.asarray(pi, dtype=np.int64), np.asarray(ci, dtype=np.int64)


def detections_from_frames(
    times,
    positions,
    *,
    max_distance: float = DEFAULT_GATE,
    min_displacement: float = 0.02,
) -> np.ndarray:
    """Directed detections from a sequence of anonymous position sets.

    Each point of frame ``k`` that is associated with a point of frame ``k-1`` (see
    :func:`associate_nearest`) and moved at least ``min_displacement`` gives one detection at
    its frame-``k`` position with ``α = atan2(Δy, Δx)``.

    Parameters
    ----------
    times : array_like, shape (F,)
        Frame times [s], increasing.
    positions : sequence of F arrays, each (N_k, 2)
        Positions [m] seen in each frame, in no particular order.

    Returns
    -------
    ndarray of float64, shape (K, 4)
        Rows ``(t, x, y, α)``.
    """
    times = np.asarray(times, dtype=np.float64)
    if len(times) != len(positions):
        raise InvalidArgumentError(
            f"got {len(times)} frame times but {len(positions)} position sets"
        )
    if np.any(np.diff(times) <= 0):
        raise InvalidArgumentError("frame times must be strictly increasing")
    out = []
    for k in range(1, len(times)):
        prev = np.asarray(positions[k - 1], dtype=np.float64).reshape(-1, 2)
        cur = np.asarray(positions[k], dtype=np.float64).reshape(-1, 2)
        pi, ci = associate_nearest(prev, cur, max_distance=max_distance)
        if len(pi) == 0:
            continue
        delta = cur[ci] - prev[pi]
        moving = np.hypot(delta[:, 0], delta[:, 1]) >= min_displacement
        if not np.any(moving):
            continue
        xy = cur[ci][moving]
        alpha = np.arctan2(delta[moving, 1], delta[moving, 0])
        out.append(np.column_stack([np.full(len(xy), times[k]), xy, alpha]))
    return np.concatenate(out) if out else np.zeros((0, 4))


def frames_from_tracks(tracks) -> tuple[np.ndarray, list[np.ndarray]]:
    """Split trajectory rows ``(t, id, x, y, ...)`` into frames, *dropping the ids*.

    Rows of one frame are returned in a seeded-independent but id-free order (sorted by
    position), so nothing downstream can lean on the simulator's identities.

    Returns
    -------
    times : ndarray, shape (F,)
    positions : list of F arrays, each (N_k, 2)
    """
    tr = np.asarray(tracks, dtype=np.float64)
    if tr.ndim != 2 or tr.shape[1] < 4:
        raise InvalidArgumentError(f"tracks must be (N, >=4) rows (t, id, x, y), got {tr.shape}")
    order = np.lexsort((tr[:, 3], tr[:, 2], tr[:, 0]))  # by time, then x, then y: no ids
    tr = tr[order]
    times, starts = np.unique(tr[:, 0], return_index=True)
    return times, np.split(tr[:, 2:4], starts[1:])


def privileged_detections(tracks, **kwargs) -> np.ndarray:
    """Detections ``(t, x, y, α)`` from the simulator's positions, ids discarded.

    The paper's supervision: every person at every recorded frame, with α from the
    nearest-neighbour association of consecutive frames. ``kwargs`` go to
    :func:`detections_from_frames`.
    """
    times, positions = frames_from_tracks(tracks)
    return detections_from_frames(times, positions, **kwargs)


# ---------------------------------------------------------------------- cameras
@dataclass(frozen=True)
class SensorModel:
    """A camera that detects people: pose on the floor plan, field of view, noise.

    Attributes
    ----------
    name : str
    x, y : float
        Position [m].
    yaw : float
        Optical axis heading [rad], counter-clockwise from +x.
    hfov : float
        Horizontal field of view [rad], in (0, 2π].
    max_range : float
        Farthest detection [m].
    p_detect : float
        Probability of detecting a visible person in one frame, in [0, 1].
    noise_std : float
        Standard deviation of the position noise [m] (isotropic Gaussian).
    """

    name: str
    x: float
    y: float
    yaw: float
    hfov: float = math.radians(90.0)
    max_range: float = 15.0
    p_detect: float = 0.9
    noise_std: float = 0.05

    def __post_init__(self) -> None:
        checks = {
            "x": math.isfinite(self.x),
            "y": math.isfinite(self.y),
            "yaw": math.isfinite(self.yaw),
            "hfov": 0 < self.hfov <= 2 * math.pi,
            "max_range": math.isfinite(self.max_range) and self.max_range > 0,
            "p_detect": 0 <= self.p_detect <= 1,
            "noise_std": math.isfinite(self.noise_std) and self.noise_std >= 0,
        }
        for key, ok in checks.items():
            if not ok:
                raise InvalidArgumentError(
                    f"camera {self.name!r}: bad {key} = {getattr(self, key)!r}"
                )

    def sees(self, xy: np.ndarray, segments: np.ndarray) -> np.ndarray:
        """Which points ``(N, 2)`` are in the field of view, in range and not occluded."""
        from egomod.sim.raycast import line_of_sight

        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        d = xy - (self.x, self.y)
        dist = np.hypot(d[:, 0], d[:, 1])
        bearing = np.arctan2(d[:, 1], d[:, 0]) - self.yaw
        bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
        ok = (dist <= self.max_range) & (np.abs(bearing) <= self.hfov / 2)
        if np.any(ok) and len(segments):
            ok[ok] = line_of_sight(np.array([self.x, self.y]), xy[ok], segments)
        return ok


_CAMERA_KEYS = {"name", "x", "y", "yaw", "yaw_deg", "hfov_deg", "max_range", "p_detect",
                "noise_std"}


def load_cameras(path: str | os.PathLike) -> list[SensorModel]:
    """Read ``cameras.yaml``: ``cameras: [{name, x, y, yaw_deg | yaw, hfov_deg, ...}, ...]``.

    Unknown keys, a missing ``x``/``y``/``yaw`` or a bad value are a
    :class:`~egomod.errors.ConfigError` naming the file and the field.
    """
    path = Path(path)
    try:
        doc = safe_load_unique(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such cameras file") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {one_line(exc)}") from exc
    if not isinstance(doc, dict) or set(doc) != {"cameras"} or not isinstance(doc["cameras"], list):
        raise ConfigError(f"{path}: expected one key 'cameras' holding a list")
    cams = []
    for k, entry in enumerate(doc["cameras"]):
        where = f"{path}: cameras[{k}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where} must be a mapping")
        unknown = set(entry) - _CAMERA_KEYS
        if unknown:
            raise ConfigError(f"{where} has unknown key(s) {sorted(unknown)}")
        for req in ("x", "y"):
            if req not in entry:
                raise ConfigError(f"{where} is missing {req!r}")
        if ("yaw" in entry) == ("yaw_deg" in entry):
            raise ConfigError(f"{where} needs exactly one of 'yaw' or 'yaw_deg'")
        try:
            yaw = float(entry["yaw"]) if "yaw" in entry else math.radians(float(entry["yaw_deg"]))
            kwargs = {
                "name": str(entry.get("name", f"camera_{k}")),
                "x": float(entry["x"]),
                "y": float(entry["y"]),
                "yaw": yaw,
            }
            if "hfov_deg" in entry:
                kwargs["hfov"] = math.radians(float(entry["hfov_deg"]))
            for key in ("max_range", "p_detect", "noise_std"):
                if key in entry:
                    kwargs[key] = float(entry[key])
            cams.append(SensorModel(**kwargs))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: {exc}") from exc
    if not cams:
        raise ConfigError(f"{path}: no cameras")
    return cams


def fuse_points(xy: np.ndarray, *, radius: float = 0.4) -> np.ndarray:
    """Merge detections closer than ``radius`` [m] (one person seen by several cameras).

    Greedy single-linkage on a few points: each cluster is replaced by its mean.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) < 2:
        return xy
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    label = np.arange(len(xy))
    for a, b in zip(*np.nonzero(np.triu(d < radius, k=1)), strict=True):
        la, lb = label[a], label[b]
        if la != lb:
            label[label == lb] = la
    return np.array([xy[label == u].mean(axis=0) for u in np.unique(label)])


def observe(
    sensors: list[SensorModel],
    xy: np.ndarray,
    segments: np.ndarray,
    rng: np.random.Generator,
    *,
    fuse_radius: float = 0.4,
) -> np.ndarray:
    """The fused, noisy positions ``(K, 2)`` that ``sensors`` report for people at ``xy``."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    seen = []
    for cam in sensors:
        vis = cam.sees(xy, segments)
        hit = vis & (rng.random(len(xy)) < cam.p_detect)
        pts = xy[hit] + rng.normal(0.0, cam.noise_std, size=(int(hit.sum()), 2))
        seen.append(pts)
    pts = np.concatenate(seen) if seen else np.zeros((0, 2))
    return fuse_points(pts, radius=fuse_radius) if len(sensors) > 1 else pts


def camera_detections(
    tracks,
    sensors: list[SensorModel],
    segments: np.ndarray,
    *,
    seed: int,
    fuse_radius: float = 0.4,
    detector_rate_hz: float | None = CAMERA_DETECTOR_RATE_HZ,
    **kwargs,
) -> np.ndarray:
    """Detections ``(t, x, y, α)`` as static external cameras would produce them.

    Per frame: who each camera sees (field of view, range, walls), a Bernoulli detection and
    position noise, fusion across cameras; then nearest-neighbour association gives α.

    ``detector_rate_hz`` subsamples the recorded frames to the rate a person detector runs at
    (default 2.5 Hz; None keeps every frame). It matters: at 10 Hz a walker moves ~0.13 m
    between frames, less than the difference of two noisy positions, and α becomes noise.
    """
    rng = np.random.default_rng(seed)
    times, positions = frames_from_tracks(tracks)
    if detector_rate_hz is not None and len(times) > 1:
        if not (math.isfinite(detector_rate_hz) and detector_rate_hz > 0):
            raise InvalidArgumentError(f"detector_rate_hz must be > 0, got {detector_rate_hz!r}")
        step = max(1, round(1.0 / (detector_rate_hz * float(np.median(np.diff(times))))))
        times, positions = times[::step], positions[::step]
    observed = [observe(sensors, p, segments, rng, fuse_radius=fuse_radius) for p in positions]
    return detections_from_frames(times, observed, **kwargs)


def egocentric_detections(
    tracks,
    robot_times,
    robot_xy_yaw,
    segments: np.ndarray,
    *,
    hfov: float,
    max_range: float,
    seed: int,
    p_detect: float = 0.9,
    noise_std: float = 0.1,
    **kwargs,
) -> np.ndarray:
    """Detections ``(t, x, y, α)`` from the robot's own camera along its trajectory.

    ``robot_xy_yaw`` ``(K, 3)`` gives the robot's ``(x, y, yaw)`` at ``robot_times`` ``(K,)``;
    the frames used are the trajectory frames at those times (nearest recorded frame).
    """
    rng = np.random.default_rng(seed)
    times, positions = frames_from_tracks(tracks)
    robot_times = np.asarray(robot_times, dtype=np.float64)
    poses = np.asarray(robot_xy_yaw, dtype=np.float64).reshape(-1, 3)
    if len(robot_times) != len(poses):
        raise InvalidArgumentError(
            f"got {len(robot_times)} robot times but {len(poses)} robot poses"
        )
    # The nearest recorded frame of each robot time; a frame is used at most once.
    hi = np.clip(np.searchsorted(times, robot_times), 1, max(len(times) - 1, 1))
    lo = hi - 1
    idx = np.where(np.abs(times[hi] - robot_times) < np.abs(times[lo] - robot_times), hi, lo)
    idx, first = np.unique(idx, return_index=True)
    poses = poses[first]
    observed = []
    for k, (x, y, yaw) in zip(idx.tolist(), poses.tolist(), strict=True):
        cam = SensorModel("robot", x, y, yaw, hfov=hfov, max_range=max_range,
                          p_detect=p_detect, noise_std=noise_std)
        observed.append(observe([cam], positions[k], segments, rng))
    return detections_from_frames(times[idx], observed, **kwargs)


# ---------------------------------------------------------------------- §V-B comparison
def _as_distribution(a: np.ndarray) -> np.ndarray:
    a = np.clip(np.asarray(a, dtype=np.float64), 0.0, None)
    s = a.sum(axis=-1, keepdims=True)
    return np.divide(a, s, out=np.zeros_like(a), where=s > 0)


def js_divergence(p, q) -> np.ndarray:
    """Jensen–Shannon divergence (base 2, so in [0, 1]) along the last axis."""
    p, q = _as_distribution(p), _as_distribution(q)
    m = 0.5 * (p + q)

    def kl(a, b):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(a > 0, a * np.log2(np.where(a > 0, a, 1) / np.where(b > 0, b, 1)), 0.0)
        return t.sum(axis=-1)

    return np.clip(0.5 * kl(p, m) + 0.5 * kl(q, m), 0.0, 1.0)


def bhattacharyya_distance(p, q) -> np.ndarray:
    """Bhattacharyya distance ``−ln Σ √(p q)`` along the last axis (0 for equal, ∞ disjoint)."""
    bc = np.sqrt(_as_distribution(p) * _as_distribution(q)).sum(axis=-1)
    with np.errstate(divide="ignore"):
        return -np.log(np.clip(bc, 0.0, 1.0))


def _direction_distribution(mod: MapOfDynamics) -> np.ndarray:
    """The direction map as a distribution over (cell, bin): one-hot dominant bin per valid
    cell, normalised over the valid cells. Shape (rows·cols·B,)."""
    dom = np.argmax(mod.histograms, axis=-1)  # the same tie rule as the MoD (lowest bin)
    onehot = (np.arange(mod.bins) == dom[..., None]) & mod.valid[..., None]
    return onehot.astype(np.float64).ravel()


def compare_mods(reference: MapOfDynamics, other: MapOfDynamics) -> dict[str, float]:
    """Distributional agreement of two MoDs on one grid (the paper's §V-B measures).

    Each map is compared as a distribution over the grid (JS divergence in bits, so in
    [0, 1], and Bhattacharyya distance ``−ln Σ √(p q)``, 0 for equal maps):

    * **flow**: the flow map normalised to sum 1;
    * **entropy**: the entropy map normalised to sum 1;
    * **direction**: the dominant-direction map as a distribution over (cell, bin) — one-hot
      per observed cell, normalised — so two maps agree when they observe the same cells with
      the same dominant bins;
    * **angular similarity**: ``1 − |Δd| / π`` between the dominant directions, averaged over
      the cells both observe (1 = same everywhere, 0.5 = unrelated, 0 = opposite).

    Both MoDs need histograms (they are built from detections).
    """
    reference.grid.require_same(other.grid, "compared MoD grids")
    if reference.histograms is None or other.histograms is None:
        raise InvalidArgumentError("compare_mods needs two MoDs with histograms")
    maps = {
        "flow": (reference.flow.ravel(), other.flow.ravel()),
        "entropy": (reference.entropy.ravel(), other.entropy.ravel()),
        "direction": (_direction_distribution(reference), _direction_distribution(other)),
    }
    out: dict[str, float] = {}
    for name, (a, b) in maps.items():
        out[f"{name}_js"] = float(js_divergence(a, b))
        out[f"{name}_bhattacharyya"] = float(bhattacharyya_distance(a, b))
    both = reference.valid & other.valid
    out["cells_compared"] = int(both.sum())
    if np.any(both):
        da = np.arctan2(reference.direction[both, 1], reference.direction[both, 0])
        db = np.arctan2(other.direction[both, 1], other.direction[both, 0])
        diff = np.abs((da - db + math.pi) % (2 * math.pi) - math.pi)
        out["direction_angular_similarity"] = float(np.mean(1.0 - diff / math.pi))
    else:
        out["direction_angular_similarity"] = float("nan")
    return out


# ---------------------------------------------------------------------- §V-B experiment
@dataclass(frozen=True, eq=False)
class CameraExperiment:
    """The result of :func:`camera_experiment`: both MoDs and their agreement."""

    simulator: MapOfDynamics
    cameras: MapOfDynamics
    scores: dict
    coverage: float


def camera_experiment(
    site: str,
    scene: str,
    *,
    duration_s: float = 300.0,
    seed: int = 0,
    cameras_file: str | os.PathLike | None = None,
) -> CameraExperiment:
    """The paper's §V-B check: can external cameras build the MoD the simulator knows?

    Simulates ``scene`` for ``duration_s``, builds one MoD from the simulator's positions
    (privileged detections) and one from what the site's static cameras report (field of
    view, range, walls, detection probability, noise, fusion, nearest-neighbour α), on the
    site's 0.30 m grid, and scores them with :func:`compare_mods`. ``coverage`` is the share
    of free cells that at least one camera sees.

    Raises
    ------
    InvalidArgumentError
        For a ``duration_s`` shorter than two detector frames (``1 / 2.5 Hz`` = 0.4 s: no
        camera detection can have a direction), and, after the simulation, when either MoD
        has fewer than :data:`MIN_COMPARE_DETECTIONS` directed detections or a score is not
        finite (:func:`check_comparable`): too little data, not agreement.
    """
    min_duration = 1.0 / CAMERA_DETECTOR_RATE_HZ
    try:
        dur = float(duration_s)
    except (TypeError, ValueError):
        dur = math.nan
    if not (math.isfinite(dur) and dur >= min_duration):
        raise InvalidArgumentError(
            f"duration {duration_s!r} s is too short to compare MoDs: a camera detection's "
            f"direction needs two detector frames, {min_duration:g} s apart at "
            f"{CAMERA_DETECTOR_RATE_HZ:g} Hz, and the comparison at least "
            f"{MIN_COMPARE_DETECTIONS} detections on each side (tens of seconds)")
    from egomod.maps import Site
    from egomod.sim.crowd import simulate
    from egomod.sim.render import walls_and_solids
    from egomod.sim.scene import load_scene

    s = Site.load(site)
    path = Path(cameras_file) if cameras_file is not None else s.directory / "cameras.yaml"
    sensors = load_cameras(path)
    scene_file = s.directory / "scenes" / f"{scene}.yaml"
    if not scene_file.is_file():
        from egomod.sim.scene import list_scenes

        raise ConfigError(f"unknown scene {scene!r} for site {s.name!r}: "
                          f"{[p.stem for p in list_scenes(s.directory)]}")
    traj = simulate(load_scene(scene_file), s.geometry, duration_s=duration_s, seed=seed)
    segments = walls_and_solids(s.geometry)[0]
    grid = s.occupancy.grid
    meta = {"site": s.name, "scene": scene, "seed": seed, "duration_s": duration_s}
    sim_det = privileged_detections(traj.data)
    cam_det = camera_detections(traj.data, sensors, segments, seed=seed)
    sim = MapOfDynamics.from_detections(sim_det[:, 1], sim_det[:, 2], sim_det[:, 3], grid=grid,
                                        metadata={**meta, "source": "simulator positions"})
    cam = MapOfDynamics.from_detections(cam_det[:, 1], cam_det[:, 2], cam_det[:, 3], grid=grid,
                                        metadata={**meta, "source": f"cameras ({path.name})"})
    X, Y = grid.cell_centers()
    free = s.occupancy.free
    pts = np.column_stack([X[free], Y[free]])
    seen = np.zeros(len(pts), dtype=bool)
    for cam_model in sensors:
        seen |= cam_model.sees(pts, segments)
    scores = compare_mods(sim, cam)
    check_comparable(sim, cam, scores, what=f"{duration_s:g} s of {s.name} / {scene}")
    return CameraExperiment(simulator=sim, cameras=cam, scores=scores,
                            coverage=float(seen.mean()) if len(pts) else 0.0)


def check_comparable(simulator: MapOfDynamics, cameras: MapOfDynamics, scores: dict, *,
                     what: str = "the run",
                     min_detections: int = MIN_COMPARE_DETECTIONS) -> None:
    """Refuse a comparison that measures too little data rather than agreement.

    Each MoD needs ``min_detections`` directed detections (its total flow), the two must
    share an observed cell, and every score of :func:`compare_mods` must be finite (a
    Bhattacharyya distance is ∞ when two maps share no cell). Raises
    :class:`~egomod.errors.InvalidArgumentError` naming both counts and the minimum.
    """
    n_cam = int(round(float(cameras.flow.sum())))
    n_sim = int(round(float(simulator.flow.sum())))
    counts = (f"the cameras made {n_cam} directed detections and the simulator {n_sim} in "
              f"{what}")
    if min(n_cam, n_sim) < min_detections:
        raise InvalidArgumentError(
            f"too few detections to compare MoDs: {counts}; each side needs at least "
            f"{min_detections} (use a longer duration; the default is 300 s)")
    bad = [k for k, v in scores.items() if not math.isfinite(float(v))]
    if bad:
        name = bad[0].split("_")[0]
        why = ("no cell is observed by both MoDs" if bad[0].endswith("angular_similarity")
               else f"no cell is > 0 in both {name} maps")
        raise InvalidArgumentError(
            f"too little data to compare MoDs: {counts}, and {bad[0]} is {scores[bad[0]]} "
            f"({why}); use a longer duration")
