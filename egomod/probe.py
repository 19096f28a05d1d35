"""Do an encoder's tokens know which way the people in view walked? A linear probe.

For each clip of a dataset, the *truth* is the world-frame mean velocity of the walkers the
robot's camera saw during the clip (the simulator's positions and velocities at the clip's
frames, the people inside the camera's field of view, in range and not behind a wall, moving
faster than ``min_speed``). The shards do not keep trajectories, so the crowd is simulated
again, exactly as the dataset did (:func:`egomod.sim.dataset.scene_crowd`).

A ridge regression from an encoder's tokens to that velocity is fitted on the dataset's
*train* scenes, its ridge penalty picked on the *val* scenes, and scored on the *test* scenes,
with one of two feature sets (:data:`FEATURES`): ``"grid+pooled"`` (the tokens flattened, plus
their sum over tokens: N·D + D features) or ``"pooled"`` (their sum over tokens only, D
features: what the clip saw, wherever on the grid). The score is **sign accuracy** of the
north–south component over the clips whose true ``|v_y|`` exceeds ``min_component`` (and the
same east–west). An encoder that reads the crowd scores near 1; one that does not, near the
share of the majority sign.

Where the score is lost, by geometry (:func:`view_geometry`, :data:`GEOMETRY_CLASSES`): each
clip is classed by how its walkers moved relative to the camera (*radial*: along the line of
sight, toward or away from the robot; else *oblique*) and how far they were. A radial walker
far away barely changes the image in a 2 s clip, whatever it does; a person detector still
sees it.

The same module holds :class:`DirectionLikelihood`, a naive-Bayes reader of a binary scene
label (a loop's sense) from a clip's person detections, for ``benchmarks/probe_sense.py``.

    python benchmarks/probe_encoders.py --data data/hospital_family
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from egomod.errors import DatasetError, InvalidArgumentError
from egomod.grid import GridSpec

DEFAULT_MIN_SPEED = 0.3
"""Walkers slower than this [m/s] do not count (standing, queueing)."""

DEFAULT_MIN_COMPONENT = 0.3
"""A clip counts for the north–south (east–west) score when ``|v_y|`` (``|v_x|``) of its truth
exceeds this [m/s]: the visible walkers clearly went one way along that axis."""

RIDGE_LAMBDAS = (0.1, 1.0, 10.0, 100.0, 1000.0)

RADIAL_COS = 0.9
"""A clip's walkers moved *radially* when the mean ``|cos|`` of the angle between their
velocity and the camera's line of sight to them exceeds this (within about 25°)."""

RANGE_EDGES = (4.0, 7.0)
"""Range classes [m] of a clip's walkers (their median distance from the camera)."""

RANGE_CLASSES = (f"near < {RANGE_EDGES[0]:g} m", f"mid {RANGE_EDGES[0]:g}-{RANGE_EDGES[1]:g} m",
                 f"far > {RANGE_EDGES[1]:g} m")
"""Labels of the range classes, nearest first."""

GEOMETRY_CLASSES = tuple(f"{motion}, {rng}" for motion in ("radial", "oblique")
                         for rng in RANGE_CLASSES)
"""The classes of :func:`geometry_class`, in table order."""

FEATURES = ("grid+pooled", "pooled")
"""The probe's feature sets (see the module doc). On the hospital family with 40 training
scenes the flattened grid (16 × 16 tokens × 16 channels of ``detections``) over-fits: the
pooled probe reads the walkers' direction better (benchmarks/RESULTS.md)."""


def visible_motion(dataset, scene: str, *, min_speed: float = DEFAULT_MIN_SPEED,
                   crowd=None) -> np.ndarray:
    """The true mean world-frame velocity of the walkers each clip of ``scene`` saw.

    ``crowd``: the scene's :func:`dataset_crowd` when the caller has simulated it already
    (None: simulated here).

    Returns
    -------
    ndarray of float64, shape (K, 6)
        Per clip ``(v_x, v_y, n, people, radial, range)``: the mean velocity [m/s] over the
        (walker, frame) pairs in view during the clip, their number ``n`` (``v`` is NaN when
        ``n = 0``), the number of different people in view at some frame (walking or not),
        and the pairs' :func:`view_geometry` (NaN when ``n = 0``).
    """

    from egomod.maps import Site
    from egomod.sim.camera import CameraConfig, yaw_from_pose
    from egomod.sim.detections import SensorModel
    from egomod.sim.render import walls_and_solids

    cfg = dataset.config
    site = Site.load(cfg.site)
    traj = crowd if crowd is not None else dataset_crowd(dataset, scene)
    data = traj.data
    camera = CameraConfig.from_dict({**CameraConfig.for_site(site.directory).to_dict(),
                                     **cfg.camera})
    walls, _, _ = walls_and_solids(site.geometry)
    sh = dataset.load_shard(scene, ["frame_poses", "t_end"])
    n, nf = cfg.clip_duration_s, cfg.clip_frames
    out = np.full((len(sh["t_end"]), 6), np.nan)
    times = data[:, 0]
    for k, (t_end, poses) in enumerate(zip(sh["t_end"], sh["frame_poses"], strict=True)):
        t_frames = t_end - n + n * (np.arange(nf) + 1) / nf
        vel, pos, cams, people = [], [], [], set()
        for t, pose in zip(t_frames, poses, strict=True):
            rows = data[np.abs(times - t) < traj.record_dt / 2 + 1e-9]
            if not len(rows):
                continue
            cam = SensorModel("robot", float(pose[0]), float(pose[1]),
                              float(yaw_from_pose(pose)), hfov=camera.hfov_rad,
                              max_range=camera.max_range_m)
            seen = cam.sees(rows[:, 2:4], walls)
            people.update(rows[seen, 1].astype(int).tolist())
            v = rows[seen, 4:6]
            walking = np.hypot(v[:, 0], v[:, 1]) > min_speed
            vel.append(v[walking])
            pos.append(rows[seen, 2:4][walking])
            cams.append(np.broadcast_to(pose[:2], (int(walking.sum()), 2)))
        v = np.concatenate(vel) if vel else np.zeros((0, 2))
        out[k, 2], out[k, 3] = len(v), len(people)
        if len(v):
            out[k, :2] = v.mean(axis=0)
            out[k, 4:6] = view_geometry(np.concatenate(cams), np.concatenate(pos), v)
    return out


def dataset_crowd(dataset, scene: str):
    """The crowd of a dataset's ``scene`` simulated again, exactly as the dataset did
    (:func:`egomod.sim.dataset.scene_crowd` on the scene file its manifest keeps)."""
    import yaml

    from egomod.maps import Site
    from egomod.sim.dataset import scene_crowd
    from egomod.sim.scene import parse_scene

    entry = dataset.manifest.get("scene_files", {}).get(scene)
    if entry is None:
        raise DatasetError(f"{dataset.path}: the manifest holds no scene file for {scene!r} "
                           f"(a dataset made before manifests recorded them)")
    site = Site.load(dataset.config.site)
    sc = parse_scene(yaml.safe_load(entry["yaml"]), name=scene, places=site.places,
                     geometry=site.geometry)
    return scene_crowd(dataset.config, dataset.scenes.index(scene), sc, site.geometry)


def view_geometry(camera_xy, walker_xy, walker_v) -> tuple[float, float]:
    """How a clip's walkers moved relative to the camera.

    Parameters
    ----------
    camera_xy, walker_xy, walker_v : array_like, shape (n, 2)
        Per (walker, frame) pair: the camera's position [m], the walker's position [m] and
        velocity [m/s], all in the world frame; ``n >= 1``, no walker at the camera.

    Returns
    -------
    radial : float
        Mean ``|cos|`` of the angle between each walker's velocity and the line of sight from
        the camera to it: 1 for motion straight toward or away from the camera, 0 across it.
    range : float
        Median distance [m] from the camera to the walkers.
    """
    c, p, v = (np.asarray(a, dtype=np.float64).reshape(-1, 2)
               for a in (camera_xy, walker_xy, walker_v))
    if not (len(c) == len(p) == len(v) >= 1):
        raise InvalidArgumentError(f"view_geometry needs n >= 1 matching (camera, walker, "
                                   f"velocity) rows, got {len(c)}, {len(p)}, {len(v)}")
    los = p - c
    dist = np.hypot(los[:, 0], los[:, 1])
    speed = np.hypot(v[:, 0], v[:, 1])
    if np.any(dist <= 0) or np.any(speed <= 0):
        raise InvalidArgumentError("view_geometry: a walker at the camera or standing still")
    cos = np.abs((los * v).sum(axis=1)) / (dist * speed)
    return float(cos.mean()), float(np.median(dist))


def geometry_class(radial, rng) -> np.ndarray:
    """The :data:`GEOMETRY_CLASSES` label of each clip from its :func:`view_geometry`
    (``""`` where it is NaN: no walker in view), an array of str."""
    radial, rng = np.broadcast_arrays(np.asarray(radial, float), np.asarray(rng, float))
    out = np.full(radial.shape, "", dtype=object)
    ok = np.isfinite(radial) & np.isfinite(rng)
    motion = np.where(radial > RADIAL_COS, "radial", "oblique")
    band = np.array(RANGE_CLASSES, dtype=object)[np.searchsorted(RANGE_EDGES, rng,
                                                                    side="right")]
    out[ok] = [f"{m}, {b}" for m, b in zip(motion[ok], band[ok], strict=True)]
    return out


@dataclass(frozen=True)
class ProbeResult:
    """Scores of one encoder on the test scenes (see the module doc)."""

    encoder: str
    features: str
    ns_accuracy: float
    ns_clips: int
    ew_accuracy: float
    ew_clips: int
    ns_majority: float
    ew_majority: float
    r2: float
    ridge_lambda: float
    by_geometry: dict = field(default_factory=dict)
    """:data:`GEOMETRY_CLASSES` label → ``(accuracy, pairs)``: the sign accuracy over the
    (clip, axis) pairs of that class whose true component exceeds ``min_component``, both axes
    pooled (empty when the truth has no geometry columns)."""

    COLUMNS: ClassVar[tuple[str, ...]] = (
        "encoder", "features", "N/S sign acc.", "clips", "N/S majority", "E/W sign acc.",
        "clips", "E/W majority", "R²", "ridge λ")
    """The table header of :meth:`row`."""

    def row(self) -> tuple:
        """The result as one table row, in :attr:`COLUMNS` order."""
        return (self.encoder, self.features, f"{self.ns_accuracy:.3f}", self.ns_clips,
                f"{self.ns_majority:.3f}", f"{self.ew_accuracy:.3f}", self.ew_clips,
                f"{self.ew_majority:.3f}", f"{self.r2:.3f}", f"{self.ridge_lambda:g}")


def _features(tokens: np.ndarray, kind: str = "grid+pooled") -> np.ndarray:
    """``(K, N, D)`` tokens → ``(K, N·D + D)`` (``"grid+pooled"``: flattened, and summed over
    tokens) or ``(K, D)`` (``"pooled"``: summed over tokens)."""
    t = np.asarray(tokens, dtype=np.float64)
    if kind == "pooled":
        return t.sum(axis=1)
    if kind == "grid+pooled":
        return np.concatenate([t.reshape(len(t), -1), t.sum(axis=1)], axis=1)
    raise InvalidArgumentError(f"probe features must be one of {FEATURES}, got {kind!r}")


def _ridge(x: np.ndarray, y: np.ndarray, lam: float):
    """Ridge regression in its dual form (fewer samples than features); returns predict(x)."""
    mu, sd = x.mean(axis=0), x.std(axis=0) + 1e-6
    ym = y.mean(axis=0)
    z = (x - mu) / sd
    alpha = np.linalg.solve(z @ z.T + lam * len(z) * np.eye(len(z)), y - ym)
    w = z.T @ alpha
    return lambda q: ((q - mu) / sd) @ w + ym


def sign_accuracy(pred: np.ndarray, truth: np.ndarray, axis: int,
                  min_component: float = DEFAULT_MIN_COMPONENT) -> tuple[float, int, float]:
    """``(accuracy, clips, majority share)`` of the sign of component ``axis`` (0: x, 1: y)
    over the clips whose true ``|component|`` exceeds ``min_component``."""
    keep = np.isfinite(truth[:, axis]) & (np.abs(truth[:, axis]) > min_component)
    if not keep.any():
        return float("nan"), 0, float("nan")
    t = np.sign(truth[keep, axis])
    acc = float(np.mean(np.sign(pred[keep, axis]) == t))
    return acc, int(keep.sum()), float(max(np.mean(t > 0), np.mean(t < 0)))


def accuracy_by_geometry(pred: np.ndarray, truth: np.ndarray,
                         min_component: float = DEFAULT_MIN_COMPONENT) -> dict:
    """Sign accuracy per :data:`GEOMETRY_CLASSES` label, both axes pooled.

    ``pred`` (K, 2) predicted velocities, ``truth`` (K, 6) :func:`visible_motion` rows. A
    (clip, axis) pair counts where the true component exceeds ``min_component``. Returns label
    → ``(accuracy, pairs)`` (accuracy NaN for a class without pairs).
    """
    cls = geometry_class(truth[:, 4], truth[:, 5])
    out = {}
    for name in GEOMETRY_CLASSES:
        hits = []
        for axis in (0, 1):
            keep = (cls == name) & (np.abs(truth[:, axis]) > min_component)
            hits.append(np.sign(pred[keep, axis]) == np.sign(truth[keep, axis]))
        hits = np.concatenate(hits)
        out[name] = (float(hits.mean()) if len(hits) else math.nan, len(hits))
    return out


def fit_and_score(train, val, test, min_component: float = DEFAULT_MIN_COMPONENT):
    """Ridge from features to the (v_x, v_y) truth: fitted on ``train``, its penalty (of
    :data:`RIDGE_LAMBDAS`) the best mean sign accuracy on ``val``; each an ``(x, y)`` pair
    of (K, F) features and (K, 2) truth [m/s]. Returns ``(test predictions (K, 2), λ)``."""
    (xt, yt), (xv, yv), (xs, _) = train, val, test
    best = None
    for lam in RIDGE_LAMBDAS:
        f = _ridge(xt, yt, lam)
        score = np.mean([sign_accuracy(f(xv), yv, a, min_component)[0] for a in (0, 1)])
        if best is None or score > best[0]:
            best = (score, lam, f)
    _, lam, f = best
    return f(xs), lam


def probe(dataset, encoder, truth: dict[str, np.ndarray], *,
          min_component: float = DEFAULT_MIN_COMPONENT,
          features: str = "grid+pooled") -> ProbeResult:
    """Fit the probe on the train scenes of ``truth`` (scene → :func:`visible_motion`), pick
    its penalty on the val scenes, score it on the test scenes; ``features`` one of
    :data:`FEATURES`. The encoder's tokens come from the dataset's feature cache (computed
    there when missing)."""
    from egomod.encoders import encode_dataset, load_features

    _check_features(features)
    encode_dataset(dataset.path, encoder, progress=False, scenes=list(truth))
    tokens = {s: load_features(dataset.path, encoder, s) for s in truth}
    return probe_tokens(dataset.splits, tokens, truth, name=encoder.name,
                        min_component=min_component, features=features)


def _check_features(features: str) -> None:
    if features not in FEATURES:
        raise InvalidArgumentError(f"probe features must be one of {FEATURES}, got "
                                   f"{features!r}")


def probe_tokens(splits: dict[str, list[str]], tokens: dict[str, np.ndarray],
                 truth: dict[str, np.ndarray], *, name: str,
                 min_component: float = DEFAULT_MIN_COMPONENT,
                 features: str = "grid+pooled") -> ProbeResult:
    """:func:`probe` on tokens given per scene: ``tokens[scene]`` ``(K, N, D)`` for the ``K``
    clips of ``truth[scene]`` (:func:`visible_motion`), ``splits`` the dataset's ``train`` /
    ``val`` / ``test`` scene lists; ``name`` labels the result. For tokens no cached encoder
    makes (``benchmarks/probe_egoflow_masks.py``)."""
    _check_features(features)
    parts = {k: [s for s in splits[k] if s in truth] for k in ("train", "val", "test")}
    if not all(parts.values()):
        raise InvalidArgumentError(f"the probe needs train, val and test scenes with truth, got "
                                   f"{ {k: len(v) for k, v in parts.items()} }")

    def xy(scenes):
        x = np.concatenate([_features(tokens[s], features) for s in scenes])
        y = np.concatenate([truth[s] for s in scenes])
        seen = y[:, 2] > 0
        return x[seen], y[seen]

    xs, test_truth = xy(parts["test"])
    ys = test_truth[:, :2]
    xt, yt = xy(parts["train"])
    xv, yv = xy(parts["val"])
    pred, lam = fit_and_score((xt, yt[:, :2]), (xv, yv[:, :2]), (xs, ys), min_component)
    ns = sign_accuracy(pred, ys, 1, min_component)
    ew = sign_accuracy(pred, ys, 0, min_component)
    ss_res = float(((pred - ys) ** 2).sum())
    ss_tot = float(((ys - ys.mean(axis=0)) ** 2).sum())
    by_geometry = (accuracy_by_geometry(pred, test_truth, min_component)
                   if test_truth.shape[1] >= 6 else {})
    return ProbeResult(encoder=name, features=features, ns_accuracy=ns[0], ns_clips=ns[1],
                       ew_accuracy=ew[0], ew_clips=ew[1], ns_majority=ns[2], ew_majority=ew[2],
                       r2=1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan, ridge_lambda=lam,
                       by_geometry=by_geometry)


@dataclass
class DirectionLikelihood:
    """A naive-Bayes reader of a binary scene label (a loop's sense) from person detections.

    Fitted on the training clips' world-frame detections: per map cell (``cell`` metres
    square) and heading bin, how often clips of label ``+1`` and of label ``−1`` saw someone
    walk that way there (counts blurred over ``blur`` cells, add-``alpha`` smoothed per cell).
    A clip's score is the sum over its detections of ``log p₊(bin | cell) − log p₋(bin |
    cell)``; ``> 0`` reads ``+1``. Detections are treated as independent (one person seen in
    eight frames counts eight times), so the score ranks clips; it is not a calibrated
    log-odds. It reads the detections the way a MoD is built (per-cell heading histograms): a
    reference for a network reading the same tokens.

    Parameters
    ----------
    cell : float
        Cell side [m], > 0.
    blur : float
        Gaussian blur of the counts [cells], >= 0.
    alpha : float
        Pseudo-count per (cell, bin), > 0.
    bins : int
        Heading bins (:func:`egomod.mod.direction_bins`).
    """

    cell: float = 1.0
    blur: float = 1.0
    alpha: float = 0.5
    bins: int = 8

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cell) and self.cell > 0):
            raise InvalidArgumentError(f"cell must be > 0 m, got {self.cell!r}")
        if not (math.isfinite(self.blur) and self.blur >= 0):
            raise InvalidArgumentError(f"blur must be >= 0 cells, got {self.blur!r}")
        if not (math.isfinite(self.alpha) and self.alpha > 0):
            raise InvalidArgumentError(f"alpha must be > 0, got {self.alpha!r}")
        self._llr = None

    def _cells(self, det: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Row, column and heading bin of each detection on the fitted grid (detections off
        it are counted in its edge cells)."""
        from egomod.mod import direction_bins

        i, j = self._grid.world_to_cell(det[:, 0], det[:, 1])
        return (np.clip(i, 0, self._grid.rows - 1), np.clip(j, 0, self._grid.cols - 1),
                direction_bins(det[:, 2], self.bins))

    def fit(self, clips, labels) -> DirectionLikelihood:
        """Fit on ``clips`` (a sequence of ``(n_k, 3)`` arrays of ``(x [m], y [m], α [rad])``
        detections) with ``labels`` (``±1`` each); both labels must have detections."""
        from scipy.ndimage import gaussian_filter

        clips = [np.asarray(c, dtype=np.float64).reshape(-1, 3) for c in clips]
        labels = np.asarray(labels)
        if len(clips) != len(labels) or not np.isin(labels, (-1, 1)).all():
            raise InvalidArgumentError(f"need one label of ±1 per clip, got {len(labels)} "
                                       f"labels {sorted(set(labels.tolist()))} for "
                                       f"{len(clips)} clips")
        pts = {y: [c for c, lab in zip(clips, labels, strict=True) if lab == y and len(c)]
               for y in (1, -1)}
        if not (pts[1] and pts[-1]):
            raise InvalidArgumentError("both labels need clips with detections to fit on")
        allp = np.concatenate(pts[1] + pts[-1])
        origin = allp[:, :2].min(axis=0) - self.cell  # one empty cell of margin each side
        w, h = (np.floor((allp[:, :2].max(axis=0) - origin) / self.cell) + 2).astype(int)
        self._grid = GridSpec(origin=(float(origin[0]), float(origin[1])),
                              resolution=self.cell, shape=(int(h), int(w)))
        logp = {}
        for y in (1, -1):
            i, j, b = self._cells(np.concatenate(pts[y]))
            counts = np.zeros((h, w, self.bins))
            np.add.at(counts, (i, j, b), 1.0)
            if self.blur:
                counts = gaussian_filter(counts, (self.blur, self.blur, 0), mode="constant")
            counts += self.alpha
            logp[y] = np.log(counts / counts.sum(axis=-1, keepdims=True))
        self._llr = logp[1] - logp[-1]
        return self

    def score(self, detections) -> float:
        """The clip's summed log-likelihood ratio (0 without detections); needs :meth:`fit`."""
        if self._llr is None:
            raise InvalidArgumentError("DirectionLikelihood.score before fit()")
        det = np.asarray(detections, dtype=np.float64).reshape(-1, 3)
        if not len(det):
            return 0.0
        i, j, b = self._cells(det)
        return float(self._llr[i, j, b].sum())
