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

    python benchmarks/probe_encoders.py --data data/hospital_family
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from egomod.errors import DatasetError, InvalidArgumentError

DEFAULT_MIN_SPEED = 0.3
"""Walkers slower than this [m/s] do not count (standing, queueing)."""

DEFAULT_MIN_COMPONENT = 0.3
"""A clip counts for the north–south (east–west) score when ``|v_y|`` (``|v_x|``) of its truth
exceeds this [m/s]: the visible walkers clearly went one way along that axis."""

RIDGE_LAMBDAS = (0.1, 1.0, 10.0, 100.0, 1000.0)

FEATURES = ("grid+pooled", "pooled")
"""The probe's feature sets (see the module doc). On the hospital family with 40 training
scenes the flattened grid (16 × 16 tokens × 16 channels of ``detections``) over-fits: the
pooled probe reads the walkers' direction better (benchmarks/RESULTS.md)."""


def visible_motion(dataset, scene: str, *, min_speed: float = DEFAULT_MIN_SPEED) -> np.ndarray:
    """The true mean world-frame velocity of the walkers each clip of ``scene`` saw.

    Returns
    -------
    ndarray of float64, shape (K, 4)
        Per clip ``(v_x, v_y, n, people)``: the mean velocity [m/s] over the (walker, frame)
        pairs in view during the clip, their number ``n`` (``v`` is NaN when ``n = 0``) and
        the number of different people in view at some frame (walking or not).
    """
    import yaml

    from egomod.maps import Site
    from egomod.sim.camera import CameraConfig, yaw_from_pose
    from egomod.sim.dataset import scene_crowd
    from egomod.sim.detections import SensorModel
    from egomod.sim.render import walls_and_solids
    from egomod.sim.scene import parse_scene

    cfg = dataset.config
    site = Site.load(cfg.site)
    entry = dataset.manifest.get("scene_files", {}).get(scene)
    if entry is None:
        raise DatasetError(f"{dataset.path}: the manifest holds no scene file for {scene!r} "
                           f"(a dataset made before manifests recorded them)")
    sc = parse_scene(yaml.safe_load(entry["yaml"]), name=scene, places=site.places,
                     geometry=site.geometry)
    traj = scene_crowd(cfg, dataset.scenes.index(scene), sc, site.geometry)
    data = traj.data
    camera = CameraConfig.from_dict({**CameraConfig.for_site(site.directory).to_dict(),
                                     **cfg.camera})
    walls, _, _ = walls_and_solids(site.geometry)
    sh = dataset.load_shard(scene, ["frame_poses", "t_end"])
    n, nf = cfg.clip_duration_s, cfg.clip_frames
    out = np.full((len(sh["t_end"]), 4), np.nan)
    times = data[:, 0]
    for k, (t_end, poses) in enumerate(zip(sh["t_end"], sh["frame_poses"], strict=True)):
        t_frames = t_end - n + n * (np.arange(nf) + 1) / nf
        vel, people = [], set()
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
            vel.append(v[np.hypot(v[:, 0], v[:, 1]) > min_speed])
        v = np.concatenate(vel) if vel else np.zeros((0, 2))
        out[k, 2], out[k, 3] = len(v), len(people)
        if len(v):
            out[k, :2] = v.mean(axis=0)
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

    def row(self) -> tuple:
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
    :data:`FEATURES`."""
    if features not in FEATURES:
        raise InvalidArgumentError(f"probe features must be one of {FEATURES}, got "
                                   f"{features!r}")
    from egomod.encoders import encode_dataset, load_features

    split = dataset.splits
    parts = {name: [s for s in split[name] if s in truth] for name in ("train", "val", "test")}
    if not all(parts.values()):
        raise InvalidArgumentError(f"the probe needs train, val and test scenes with truth, got "
                                   f"{ {k: len(v) for k, v in parts.items()} }")
    encode_dataset(dataset.path, encoder, progress=False, scenes=list(truth))

    def xy(scenes):
        x = np.concatenate([_features(load_features(dataset.path, encoder, s), features)
                            for s in scenes])
        y = np.concatenate([truth[s] for s in scenes])
        seen = y[:, 2] > 0
        return x[seen], y[seen, :2]

    xs, ys = xy(parts["test"])
    pred, lam = fit_and_score(xy(parts["train"]), xy(parts["val"]), (xs, ys), min_component)
    ns = sign_accuracy(pred, ys, 1, min_component)
    ew = sign_accuracy(pred, ys, 0, min_component)
    ss_res = float(((pred - ys) ** 2).sum())
    ss_tot = float(((ys - ys.mean(axis=0)) ** 2).sum())
    return ProbeResult(encoder=encoder.name, features=features, ns_accuracy=ns[0], ns_clips=ns[1],
                       ew_accuracy=ew[0], ew_clips=ew[1], ns_majority=ns[2], ew_majority=ew[2],
                       r2=1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan, ridge_lambda=lam)
