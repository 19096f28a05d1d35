"""Closed loop: the robot drives its planned route through the simulated crowd.

One **episode** (:func:`run_episode`) = a site, a scene, an errand (start → goal), a MoD
source, a planner and a seed:

1. the crowd of the scene warms up (the scene's ``warmup_s``) in JuPedSim, exactly as
   :func:`egomod.sim.crowd.simulate` runs it;
2. at ``t0`` (the end of the warm-up) the robot enters at the start as a JuPedSim agent of
   radius :data:`ROBOT_RADIUS` on a *direct steering* stage: the pedestrians' model sees and
   avoids it like any body; we set its target (a look-ahead point on its planned path) and its
   desired speed (≤ :data:`ROBOT_SPEED`) every :data:`CONTROL_DT`;
3. a local controller slows the robot linearly when the nearest person in front of it (within
   ±:data:`FRONT_HALF_ANGLE_DEG` of the heading) is closer than :data:`SLOW_GAP_M` and stops it
   below :data:`STOP_GAP_M` (gaps between bodies);
4. every simulation step (the scene's ``dt_s``) the bodies are checked for overlap with the
   robot: every overlap is counted (``collisions`` people, ``collision_time_s``), none passes
   silently;
5. crowd and robot are recorded at 10 Hz; the episode ends when the robot is within
   :data:`GOAL_TOLERANCE_M` of the goal (success) or after ``max_time_s`` (a *timeout*, a
   result, not an error).

Every MoD is planned with the same weights, :data:`flowplan.costmap.PREDICTION_WEIGHTS`
(confidence linear in entropy: a summed ground truth mixes both directions of its
counter-flows, and the default ramp would make it direction-blind), so sources differ only
in the MoD. MoD sources (:data:`MOD_SOURCES`):

* ``none``: the shortest path;
* ``ground-truth``: the scene's own future, the detections of the same scene and seed
  simulated *without* the robot over ``[t0, t0 + gt_window_s]``;
* ``mean``: the Mean-MoD of training scenes, a file (:func:`training_mean_mod`);
* ``egomod``: predicted once from the first 2 s clip the robot records while it drives the
  shortest path, then replanned from where it is;
* ``egomod-replan``: the same, then re-predicted from the latest 2 s clip and replanned
  every ``replan_s``.

The run without the robot also gives the disturbance metrics
(:mod:`flowplan.closedloop_metrics`).

The architecture stays one-way: this module uses :mod:`egomod.sim`, never the reverse.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flowplan.closedloop_metrics import episode_metrics
from flowplan.costmap import PREDICTION_WEIGHTS, Costmap, CostWeights
from flowplan.errors import InvalidArgumentError, NoPathError, PlannerError
from flowplan.planning import PLANNERS, plan

MOD_SOURCES = ("none", "ground-truth", "mean", "egomod", "egomod-replan")
"""The MoD sources an episode plans on."""

ROBOT_RADIUS = 0.35
"""The robot's body radius [m] (also the planner's inflation radius)."""

ROBOT_SPEED = 0.8
"""The robot's top speed [m/s]."""

ROBOT_TIME_GAP = 1.0
"""The robot body's time gap [s] in the collision-free speed model (how early it slows)."""

CONTROL_DT = 0.05
"""Period [s] of the robot's controller (path following, speed)."""

LOOKAHEAD_M = 0.8
"""The robot steers towards the point this far [m] ahead of its projection on the path."""

GOAL_TOLERANCE_M = 0.3
"""The errand is done when the robot's centre is this close [m] to the goal."""

FRONT_HALF_ANGLE_DEG = 40.0
"""People within this angle [deg] of the robot's heading are "in front" of it."""

SLOW_GAP_M = 1.2
"""The robot slows when the gap [m] to the nearest person in front is below this…"""

STOP_GAP_M = 0.3
"""…and stops below this [m]."""

ENTRY_CLEARANCE_M = 0.1
"""The robot enters only when every body is at least this far [m] from its own."""

CLIP_S = 2.0
"""The clip interval [s] EgoMoD predicts from (the checkpoints' 8 frames over 2 s)."""

DEFAULT_REPLAN_S = 2.0
DEFAULT_MAX_TIME_S = 120.0
DEFAULT_GT_WINDOW_S = 60.0
RECORD_DT = 0.1
MEAN_MOD_FILE = "mod_mean.npz"
"""The training scenes' Mean-MoD a site may ship (``maps/<site>/mod_mean.npz``)."""
CHECKPOINT_FILE = "egomod_world_10s.pt"

EGO_RATE_HZ = 2.5  # the robot's person detector, as in egomod.sim.dataset
EGO_P_DETECT = 0.9
EGO_NOISE_STD = 0.1


# ---------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class Errand:
    """A start and a goal: place names or ``(x, y)`` [m]."""

    start: str | tuple[float, float]
    goal: str | tuple[float, float]

    @property
    def label(self) -> str:
        def name(p):
            return p if isinstance(p, str) else f"{p[0]:g},{p[1]:g}"

        return f"{name(self.start)}->{name(self.goal)}"


def resolve_scene(site, scene) -> Any:
    """A :class:`~egomod.sim.scene.Scene`: a Scene, a scene name of ``site`` or a YAML path.

    Raises :class:`InvalidArgumentError` for an unknown name (the known ones listed); the
    scene loader's :class:`egomod.errors.ConfigError` for a bad file.
    """
    from egomod.sim.scene import Scene, load_scene

    if isinstance(scene, Scene):
        return scene
    text = str(scene)
    path = Path(text)
    if not text.endswith((".yaml", ".yml")):
        path = site.directory / "scenes" / f"{text}.yaml"
        if not path.is_file():
            known = sorted(p.stem for p in (site.directory / "scenes").glob("*.yaml"))
            raise InvalidArgumentError(
                f"scene {text!r}: no such scene in site {site.name!r}; scenes: "
                + (", ".join(known) or "(none)") + " (or give a scene YAML path)")
    elif not path.is_file():
        raise InvalidArgumentError(f"scene {text!r}: no such file")
    return load_scene(path, places=site.places, geometry=site.geometry)


def base_costmap(site, weights: CostWeights | None = None, mod=None) -> Costmap:
    """The site's costmap for the robot: inflated by :data:`ROBOT_RADIUS`, ``mod`` as flow."""
    return Costmap.from_map(site.directory, mod=mod, weights=weights,
                            inflation_radius=ROBOT_RADIUS)


def load_mod_file(path, cm: Costmap, what: str):
    """A MoD file checked against the site's costmap (another grid: ModMismatchError)."""
    from egomod.mod import MapOfDynamics

    path = Path(path)
    if not path.is_file():
        raise InvalidArgumentError(f"{what} {path}: no such file")
    mod = MapOfDynamics.load(path)
    _fit_or_name(mod, cm, path)  # before anything is simulated
    return mod


def _fit_or_name(mod, cm: Costmap, path: Path):
    from flowplan.costmap import _fit_mod
    from flowplan.errors import ModMismatchError

    try:
        return _fit_mod(mod, cm.grid)
    except ModMismatchError as exc:
        raise ModMismatchError(f"{path}: {exc}") from None


# ---------------------------------------------------------------------- the simulation
@dataclass
class _Robot:
    """The robot's body in JuPedSim and its path-following state."""

    agent_id: int
    path: np.ndarray  # (N, 2) [m]
    cum: np.ndarray  # (N,) arc length at each vertex [m]
    progress: float = 0.0  # arc length of the robot's projection on the path [m]


class ClosedLoopSim:
    """One JuPedSim run of a scene, stepped one ``dt`` at a time, optionally with the robot.

    Without a robot the recorded crowd is bit-identical to :func:`egomod.sim.crowd.simulate`
    with the same scene, seed, warm-up and duration (the same controller schedule).
    """

    def __init__(self, scene, geometry, *, seed: int, duration_s: float):
        from egomod.sim.crowd import CONTROL_DT as SCENE_CONTROL_DT
        from egomod.sim.crowd import _Runner, _steps, simulation_area

        self.scene = scene
        self.dt = scene.dt_s
        self.area = simulation_area(geometry)
        from shapely.prepared import prep

        self._area_in = self.area.buffer(-0.05)
        self._inside = prep(self._area_in)
        self.record_every = _steps(RECORD_DT, self.dt, "record_dt")
        self.warmup_steps = _steps(scene.warmup_s, self.dt, "warmup_s", allow_zero=True)
        self.n_frames = max(1, round(duration_s / RECORD_DT))
        self.last_step = self.warmup_steps + (self.n_frames - 1) * self.record_every
        self.control_every = max(1, min(self.record_every, round(SCENE_CONTROL_DT / self.dt)))
        self.robot_every = max(1, round(CONTROL_DT / self.dt))
        self.runner = _Runner(scene, self.area, seed=int(seed),
                              horizon_s=self.last_step * self.dt)
        self.sim = self.runner.sim
        self.step = 0
        self.prev: dict[int, tuple[float, float]] = {}
        self.frames: list[np.ndarray] = []
        self.radii: dict[int, float] = {}
        self.robot: _Robot | None = None
        self.robot_rows: list[tuple[float, ...]] = []
        self._robot_prev: tuple[float, float] | None = None
        self.collisions: set[int] = set()
        self.collision_steps = 0
        self._first_sample = max(0, self.warmup_steps - self.record_every)

    @property
    def t(self) -> float:
        return round(self.step * self.dt, 9)

    @property
    def t0(self) -> float:
        return round(self.warmup_steps * self.dt, 9)

    def _ticks(self) -> None:
        """Scene control and recording due at the current step (simulate's schedule)."""
        if self.step % self.control_every == 0:
            self.runner.control(self.step * self.dt)
        first = self.warmup_steps
        if self.step >= self._first_sample and (self.step - first) % self.record_every == 0:
            if self.step >= first:
                rows = self.runner.record(self.t, self.prev, RECORD_DT)
                self.frames.append(rows)
                self._record_robot()
            self.prev = self.runner.positions()

    def warm_up(self) -> None:
        """Run to ``t0`` (the first recorded frame is taken there)."""
        while self.step < self.warmup_steps:
            self._ticks()
            nxt = min((self.step // self.control_every + 1) * self.control_every,
                      self.warmup_steps)
            if self.step < self._first_sample:
                nxt = min(nxt, self._first_sample)
            else:
                nxt = min(nxt, self.step + self.record_every
                          - (self.step - self.warmup_steps) % self.record_every)
            self.sim.iterate(nxt - self.step)
            self.step = nxt

    def advance(self) -> bool:
        """Tick, then one simulation step; False when the run's last step is reached."""
        self._ticks()
        if self.step >= self.last_step:
            return False
        self.sim.iterate(1)
        self.step += 1
        if self.robot is not None:
            self._check_overlap()
        return True

    # ------------------------------------------------------------------ the robot
    def add_robot(self, xy: tuple[float, float], path: np.ndarray) -> bool:
        """Put the robot's body at ``xy``; False if someone stands there now.

        A body must be :data:`ENTRY_CLEARANCE_M` clear of every other: the social force model
        pushes two bodies that start (nearly) overlapping apart at several m/s, and can throw
        a person through a wall.
        """
        jps = self.runner.jps
        for aid in self.sim.agents_in_range(tuple(map(float, xy)), ROBOT_RADIUS + 1.0):
            a = self.sim.agent(aid)
            gap = float(np.hypot(*(np.asarray(a.position) - np.asarray(xy)))) \
                - ROBOT_RADIUS - a.model.radius
            if gap < ENTRY_CLEARANCE_M:
                return False
        sid = self.sim.add_direct_steering_stage()
        jid = self.sim.add_journey(jps.JourneyDescription([sid]))
        try:
            aid = self.sim.add_agent(self.runner._agent_parameters(
                position=tuple(map(float, xy)), journey_id=jid, stage_id=sid,
                desired_speed=ROBOT_SPEED, radius=ROBOT_RADIUS, time_gap=ROBOT_TIME_GAP))
        except RuntimeError:
            return False
        self.robot = _Robot(aid, *self._polyline(path))
        self._robot_prev = tuple(map(float, xy))
        return True

    @staticmethod
    def _polyline(path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
        return p, cum

    def set_path(self, path: np.ndarray) -> None:
        """Follow a new path (from its start, which is where the robot is)."""
        assert self.robot is not None
        self.robot.path, self.robot.cum = self._polyline(path)
        self.robot.progress = 0.0

    def robot_xy(self) -> tuple[float, float]:
        assert self.robot is not None
        return tuple(self.sim.agent(self.robot.agent_id).position)

    def robot_yaw(self) -> float:
        ox, oy = self.sim.agent(self.robot.agent_id).orientation
        return math.atan2(oy, ox)

    def control_robot(self) -> None:
        """Path following and the local speed controller (every :data:`CONTROL_DT`)."""
        r = self.robot
        if r is None or self.step % self.robot_every:
            return
        agent = self.sim.agent(r.agent_id)
        p = np.asarray(agent.position)
        r.progress = _project(r.path, r.cum, p, r.progress)
        target = _point_at(r.path, r.cum, r.progress + LOOKAHEAD_M)
        if not self._inside.contains(_shapely_point(target)):
            target = _point_at(r.path, r.cum, r.progress)  # (a corner cut through a wall)
            if not self._inside.contains(_shapely_point(target)):
                from shapely.ops import nearest_points

                q = nearest_points(self._area_in, _shapely_point(target))[0]
                target = np.array([q.x, q.y])
        heading = target - p
        hn = float(np.hypot(*heading))
        speed = ROBOT_SPEED
        if hn > 1e-6:
            u = heading / hn
            cos_front = math.cos(math.radians(FRONT_HALF_ANGLE_DEG))
            gap = math.inf
            for aid in self.sim.agents_in_range(tuple(p), ROBOT_RADIUS + SLOW_GAP_M + 0.5):
                if aid == r.agent_id:  # (agents_in_range gives ids)
                    continue
                a = self.sim.agent(aid)
                d = np.asarray(a.position) - p
                dist = float(np.hypot(*d))
                if dist < 1e-9 or float(d @ u) / dist < cos_front:
                    continue
                gap = min(gap, dist - ROBOT_RADIUS - a.model.radius)
            speed = ROBOT_SPEED * min(1.0, max(0.0, (gap - STOP_GAP_M)
                                               / (SLOW_GAP_M - STOP_GAP_M)))
        agent.target = (float(target[0]), float(target[1]))
        agent.model.desired_speed = float(speed)

    def _check_overlap(self) -> None:
        """Count every body that overlaps the robot's now (checked every simulation step)."""
        r = self.robot
        p = np.asarray(self.sim.agent(r.agent_id).position)
        hit = False
        for aid in self.sim.agents_in_range(tuple(p), ROBOT_RADIUS + 0.5):
            if aid == r.agent_id:
                continue
            a = self.sim.agent(aid)
            dist = float(np.hypot(*(np.asarray(a.position) - p)))
            if dist < ROBOT_RADIUS + a.model.radius - 1e-6:
                self.collisions.add(self.runner.our_id.get(a.id, -1))
                hit = True
        self.collision_steps += int(hit)

    def _record_robot(self) -> None:
        for a in self.sim.agents():
            oid = self.runner.our_id.get(a.id)
            if oid is not None and oid not in self.radii:
                self.radii[oid] = float(a.model.radius)
        if self.robot is None:
            return
        x, y = self.robot_xy()
        px, py = self._robot_prev
        self.robot_rows.append((self.t, x, y, (x - px) / RECORD_DT, (y - py) / RECORD_DT,
                                self.robot_yaw()))
        self._robot_prev = (x, y)

    def crowd(self) -> np.ndarray:
        """The recorded crowd so far, ``(N, 6)`` rows ``(t, id, x, y, vx, vy)``."""
        return np.concatenate(self.frames) if self.frames else np.zeros((0, 6))


def _shapely_point(xy):
    import shapely

    return shapely.Point(float(xy[0]), float(xy[1]))


def _project(path: np.ndarray, cum: np.ndarray, p: np.ndarray, progress: float,
             window_m: float = 2.0) -> float:
    """Arc length of the point of ``path`` nearest ``p``, searched from ``progress`` on to
    ``progress + window_m`` (the robot never goes back along its path)."""
    if len(path) < 2:
        return 0.0
    best, best_s = math.inf, progress
    k0 = max(0, int(np.searchsorted(cum, progress, side="right")) - 1)
    for k in range(k0, len(path) - 1):
        if cum[k] > progress + window_m:
            break
        a, b = path[k], path[k + 1]
        ab = b - a
        L2 = float(ab @ ab)
        w = 0.0 if L2 == 0 else min(1.0, max(0.0, float((p - a) @ ab) / L2))
        q = a + w * ab
        d = float(np.hypot(*(p - q)))
        s = cum[k] + w * math.sqrt(L2)
        if d < best and s >= progress - 1e-9:
            best, best_s = d, s
    return float(best_s)


def _point_at(path: np.ndarray, cum: np.ndarray, s: float) -> np.ndarray:
    """The point at arc length ``s`` on ``path`` (clamped to its ends)."""
    if len(path) == 1 or s >= cum[-1]:
        return path[-1].copy()
    s = max(0.0, s)
    k = int(np.searchsorted(cum, s, side="right")) - 1
    k = min(k, len(path) - 2)
    seg = cum[k + 1] - cum[k]
    w = 0.0 if seg == 0 else (s - cum[k]) / seg
    return path[k] + w * (path[k + 1] - path[k])


# ---------------------------------------------------------------------- MoDs
def ground_truth_mod(reference, t0: float, window_s: float, grid, bins: int = 8):
    """The scene's own future MoD: detections of the run without the robot in
    ``(t0, t0 + window_s]``, on ``grid``."""
    from egomod.sim.dataset import window_mod
    from egomod.sim.detections import privileged_detections

    det = privileged_detections(reference)
    mod = window_mod(det, t0, t0 + window_s, grid=grid, bins=bins)
    mod.metadata["source"] = "ground truth: the same scene and seed without the robot"
    return mod


@functools.lru_cache(maxsize=4)
def _predictor(path: str):
    from egomod.predict import Predictor

    return Predictor.from_checkpoint(path)


@functools.lru_cache(maxsize=4)
def _segments(site_dir: str):
    from egomod.maps import SiteGeometry
    from egomod.sim.render import walls_and_solids

    return walls_and_solids(SiteGeometry.load(site_dir))[0]


def clip_inputs(robot_rows: np.ndarray, crowd: np.ndarray, t_end: float, *, segments,
                hfov: float, max_range: float, seed: int, frames: int = 8,
                clip_s: float = CLIP_S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(pose, frame_poses, ego)`` of the clip ``(t_end − clip_s, t_end]`` the robot recorded.

    As :func:`egomod.sim.dataset.generate_scene` builds them: frame ``k`` at
    ``t_end − clip_s + clip_s·(k + 1)/F``, the robot's person detector at
    :data:`EGO_RATE_HZ` on the crowd's record times ending at ``t_end``.
    """
    from egomod.sim.camera import pose_from_xy_yaw
    from egomod.sim.detections import egocentric_detections

    t = robot_rows[:, 0]
    t_frames = t_end - clip_s + clip_s * (np.arange(frames) + 1) / frames
    xs = np.interp(t_frames, t, robot_rows[:, 1])
    ys = np.interp(t_frames, t, robot_rows[:, 2])
    near = np.clip(np.searchsorted(t, t_frames), 0, len(t) - 1)
    yaws = robot_rows[near, 5]
    frame_poses = pose_from_xy_yaw(xs, ys, yaws).astype(np.float32)
    step = max(1, round(1.0 / (EGO_RATE_HZ * RECORD_DT)))
    rec_t = t_end - np.arange(0, round(clip_s / RECORD_DT) + 1, step)[::-1] * RECORD_DT
    rec_t = rec_t[rec_t >= t_end - clip_s - 1e-6]
    k = np.clip(np.searchsorted(t, rec_t - 1e-6), 0, len(t) - 1)
    xyyaw = np.stack([robot_rows[k, 1], robot_rows[k, 2], robot_rows[k, 5]], axis=1)
    window = crowd[(crowd[:, 0] >= rec_t[0] - 1e-6) & (crowd[:, 0] <= rec_t[-1] + 1e-6)]
    ego = (egocentric_detections(window, rec_t, xyyaw, segments, hfov=hfov,
                                 max_range=max_range, seed=seed, p_detect=EGO_P_DETECT,
                                 noise_std=EGO_NOISE_STD)
           if len(window) else np.zeros((0, 4)))
    return frame_poses[-1], frame_poses, np.asarray(ego, dtype=np.float64)


def training_mean_mod(site, *, count: int = 16, seed: int = 1000, duration_s: float = 120.0,
                      bins: int = 8):
    """The Mean-MoD of ``count`` training scenes drawn from the site's flow template.

    Each scene ``k`` of the family ``(site, count, seed)`` is simulated without a robot for
    ``duration_s`` after its warm-up with seed ``k``; the MoD of all their detections pooled
    (the mean up to a constant, which the costmap's flow normalisation removes). The
    benchmark's test scenes are drawn with another family seed.
    """
    import yaml

    from egomod.maps import Site
    from egomod.mod import MapOfDynamics
    from egomod.sim.crowd import simulate
    from egomod.sim.detections import privileged_detections
    from egomod.sim.families import generate_family, load_flow_template
    from egomod.sim.scene import parse_scene

    site = Site.load(site) if not hasattr(site, "directory") else site
    template = load_flow_template(site.directory)
    grid = site.occupancy.grid
    dets = []
    for k, g in enumerate(generate_family(template, count=count, seed=seed)):
        scene = parse_scene(yaml.safe_load(g.text), name=g.name, source=f"{g.name}.yaml",
                            places=site.places, geometry=site.geometry)
        tr = simulate(scene, site.geometry, duration_s=duration_s, seed=k)
        dets.append(privileged_detections(tr.data))
    d = np.concatenate(dets)
    return MapOfDynamics.from_detections(
        d[:, 1], d[:, 2], d[:, 3], grid=grid, bins=bins,
        metadata={"source": "flowplan.closedloop.training_mean_mod", "site": site.name,
                  "family_count": count, "family_seed": seed, "duration_s": duration_s,
                  "note": "pooled detections of the training scenes (Mean-MoD up to scale)"})


# ---------------------------------------------------------------------- episodes
@dataclass
class EpisodeResult:
    """One episode: the metrics (``summary``) and what was recorded.

    Attributes
    ----------
    summary : dict
        JSON-able: ``success``, ``outcome`` (``"success"``/``"timeout"``), ``time_to_goal_s``
        (None on timeout), ``path_length_m``, ``encounters_0_5m``, ``encounters_1_0m``,
        ``encounter_time_0_5m_s``, ``encounter_time_1_0m_s``, ``min_gap_m``,
        ``against_flow_m``, ``against_flow_s``, ``disturbance_*``, ``collisions``,
        ``collision_time_s``, ``replans``, ``planned_length_m``, and the episode's inputs
        (``site``, ``scene``, ``start``, ``goal``, ``mod_source``, ``planner``, ``seed``, …).
    robot : ndarray (K, 6)
        ``(t, x, y, vx, vy, yaw)`` at 10 Hz.
    crowd, reference : ndarray (N, 6)
        The crowd with and without the robot over the episode, ``(t, id, x, y, vx, vy)``.
    plans : list of (t, path (n, 2), MoD or None)
        Every (re)plan.
    wall_s : float
        Wall-clock seconds of the episode (not part of ``summary``: it is not deterministic).
    """

    summary: dict[str, Any]
    robot: np.ndarray
    crowd: np.ndarray
    reference: np.ndarray | None
    plans: list = field(default_factory=list)
    wall_s: float = 0.0


@dataclass(frozen=True)
class Reference:
    """The same scene and seed without the robot: the crowd from ``t0`` on."""

    data: np.ndarray
    t0: float


def reference_run(scene, geometry, *, seed: int, max_time_s: float) -> Reference:
    """Simulate ``scene`` without the robot over the episode's time (shared by all sources)."""
    from egomod.sim.crowd import simulate

    tr = simulate(scene, geometry, duration_s=max_time_s + RECORD_DT, seed=int(seed))
    return Reference(tr.data, float(tr.data[0, 0]) if len(tr.data) else scene.warmup_s)


def check_options(mod_source: str, planner: str, replan_s: float, max_time_s: float,
                  seed) -> None:
    """The episode's options before anything is simulated (one-line errors)."""
    if mod_source not in MOD_SOURCES:
        raise InvalidArgumentError(f"--mod-source {mod_source!r}: unknown; sources: "
                                   + ", ".join(MOD_SOURCES))
    if planner not in PLANNERS:
        raise PlannerError(f"unknown planner {planner!r}; known planners: {', '.join(PLANNERS)}")
    if not (isinstance(replan_s, (int, float)) and math.isfinite(replan_s)
            and replan_s >= RECORD_DT):
        raise InvalidArgumentError(f"--replan must be a number of seconds >= {RECORD_DT:g}, "
                                   f"got {replan_s!r}")
    if not (isinstance(max_time_s, (int, float)) and math.isfinite(max_time_s)
            and 1.0 <= max_time_s <= 3600.0):
        raise InvalidArgumentError(f"--max-time must be between 1 and 3600 s, got "
                                   f"{max_time_s!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidArgumentError(f"--seed must be a non-negative integer, got {seed!r}")


def run_episode(
    site,
    scene,
    errand: Errand,
    mod_source: str = "none",
    *,
    seed: int = 0,
    planner: str = "astar",
    replan_s: float = DEFAULT_REPLAN_S,
    max_time_s: float = DEFAULT_MAX_TIME_S,
    gt_window_s: float = DEFAULT_GT_WINDOW_S,
    mean_mod=None,
    checkpoint=None,
    reference: Reference | None = None,
    weights: CostWeights | None = None,
) -> EpisodeResult:
    """Drive one errand through the crowd of ``scene`` (see the module doc).

    Parameters
    ----------
    site
        A site name or folder, or an :class:`egomod.maps.Site`.
    scene
        A :class:`~egomod.sim.scene.Scene`, a scene name of the site, or a scene YAML path.
    errand
        Start and goal (place names or ``(x, y)`` [m]).
    mod_source
        One of :data:`MOD_SOURCES`.
    seed
        The crowd's seed (the same seed gives the same episode).
    planner
        A :data:`flowplan.planning.PLANNERS` name (OMPL planners get seed ``seed + 1``).
    replan_s
        ``egomod-replan``: re-predict and replan every this many seconds.
    max_time_s
        The episode's time limit [s] (a timeout is a result).
    gt_window_s
        ``ground-truth``: the future window [s] of the MoD.
    mean_mod
        ``mean``: a MoD file or :class:`~egomod.mod.MapOfDynamics` (default
        ``<site>/mod_mean.npz``).
    checkpoint
        ``egomod*``: the EgoMoD checkpoint (default ``<site>/egomod_world_10s.pt``).
    reference
        The run without the robot (:func:`reference_run`), to share it between sources.
    weights
        The flow layer's weights for every MoD source but ``none`` (default
        :data:`~flowplan.costmap.PREDICTION_WEIGHTS`); the benchmark's weight study varies
        them.

    Raises
    ------
    flowplan.errors.FlowPlanError, egomod.errors.EgoModError
        Bad input: an unknown scene, place or source, an errand through a wall
        (:class:`NoPathError`), a MoD of another grid, a missing checkpoint.
    """
    from egomod.maps import Site
    from egomod.mod import MapOfDynamics
    from egomod.sim.camera import CameraConfig

    wall0 = time.perf_counter()
    check_options(mod_source, planner, replan_s, max_time_s, seed)
    if weights is None:
        weights = PREDICTION_WEIGHTS
    elif not isinstance(weights, CostWeights):
        raise InvalidArgumentError(f"weights must be CostWeights, got {type(weights).__name__}")
    site = site if isinstance(site, Site) else Site.load(site)
    scene = resolve_scene(site, scene)
    cm_none = base_costmap(site)
    plan_kw = {"planner": planner, "seed": int(seed) + 1, "time_budget": 1.0}
    if "any_angle" in inspect.signature(plan).parameters:
        # The grid path keeps the inflation clearance everywhere; a line-of-sight shortcut
        # may graze a door jamb closer than the robot's radius (the body then sticks there).
        plan_kw["any_angle"] = False
    first = plan(cm_none, errand.start, errand.goal, **plan_kw)  # a bad errand fails here
    goal_xy = np.asarray(first.goal.xy)
    goal_label = first.goal.label
    predictor = None
    if mod_source == "mean":
        if mean_mod is None:
            mean_mod = site.directory / MEAN_MOD_FILE
            if not Path(mean_mod).is_file():
                raise InvalidArgumentError(
                    f"--mod-source mean: site {site.name!r} ships no {MEAN_MOD_FILE}; give "
                    f"--mean-mod FILE.npz (see docs/closedloop.md for the command)")
        if not isinstance(mean_mod, MapOfDynamics):
            mean_mod = load_mod_file(mean_mod, cm_none, "--mean-mod")
    elif mod_source.startswith("egomod"):
        ck = Path(checkpoint) if checkpoint is not None else site.directory / CHECKPOINT_FILE
        if not ck.is_file():
            raise InvalidArgumentError(f"--mod-source {mod_source}: no EgoMoD checkpoint at "
                                       f"{ck}; give --checkpoint CK.pt")
        predictor = _predictor(str(ck))
        camera = CameraConfig.for_site(site.directory)
        segments = _segments(str(site.directory))

    if reference is None:
        reference = reference_run(scene, site.geometry, seed=seed, max_time_s=max_time_s)
    sim = ClosedLoopSim(scene, site.geometry, seed=seed, duration_s=max_time_s + RECORD_DT)
    sim.warm_up()
    t0 = sim.t0
    plans: list = []

    def replan(mod, weights, t: float) -> None:
        cm = base_costmap(site, weights=weights, mod=mod) if mod is not None else cm_none
        here = sim.robot_xy() if sim.robot is not None else tuple(first.start.xy)
        try:
            res = plan(cm, here, tuple(goal_xy), snap_radius=1.0, **plan_kw)
        except NoPathError:
            return  # keep the path it has (the robot may stand in a corner cut)
        path = np.asarray(res.path_xy)
        if sim.robot is not None:
            path = np.vstack([np.asarray(here)[None], path[1:]]) if len(path) > 1 else path
            sim.set_path(path)
        plans.append((t, path, mod))

    if mod_source == "ground-truth":
        gt = ground_truth_mod(reference.data, t0, gt_window_s, site.occupancy.grid)
        replan(gt, weights, t0)
    elif mod_source == "mean":
        replan(mean_mod, weights, t0)
    else:
        plans.append((t0, np.asarray(first.path_xy), None))
    path0 = plans[-1][1]
    next_predict = t0 + CLIP_S if predictor is not None else math.inf
    n_pred = 0
    arrived = None
    entered = False
    sim_error = None
    while True:
        if not entered:
            entered = sim.add_robot(tuple(path0[0]), path0)
        if entered:
            xy = np.asarray(sim.robot_xy())
            if float(np.hypot(*(xy - goal_xy))) <= GOAL_TOLERANCE_M and arrived is None:
                arrived = sim.t
            if sim.t + 1e-9 >= next_predict and sim.step % sim.record_every == 0 \
                    and len(sim.robot_rows) >= 2:
                rows = np.asarray(sim.robot_rows)
                pose, fposes, ego = clip_inputs(
                    rows, sim.crowd(), float(rows[-1, 0]), segments=segments,
                    hfov=camera.hfov_rad, max_range=camera.max_range_m,
                    seed=int(seed) * 1000 + n_pred, frames=predictor.frames)
                mod = predictor.predict(None, pose, frame_poses=fposes, ego=ego)
                n_pred += 1
                replan(mod, weights, sim.t)
                next_predict = (sim.t + replan_s if mod_source == "egomod-replan"
                                else math.inf)
            sim.control_robot()
        if arrived is not None and sim.step % sim.record_every == 0:
            sim._ticks()  # the arrival frame is recorded
            break
        try:
            if not sim.advance():
                break
        except RuntimeError as exc:  # JuPedSim lost a body (e.g. pushed out of the area)
            sim_error = _one_line(str(exc))
            break
    robot = np.asarray(sim.robot_rows, dtype=np.float64).reshape(-1, 6)
    crowd = sim.crowd()
    t_last = float(robot[-1, 0]) if len(robot) else t0
    ref = reference.data[(reference.data[:, 0] >= t0 - 1e-6)
                         & (reference.data[:, 0] <= t_last + 1e-6)]
    metrics = episode_metrics(robot, crowd, ref, radii=sim.radii, robot_radius=ROBOT_RADIUS,
                              dt=RECORD_DT)
    success = arrived is not None
    summary = {
        "site": site.name,
        "scene": scene.name,
        "start": errand.start if isinstance(errand.start, str) else list(errand.start),
        "goal": errand.goal if isinstance(errand.goal, str) else list(errand.goal),
        "goal_label": goal_label,
        "mod_source": mod_source,
        "planner": planner,
        "seed": int(seed),
        "max_time_s": float(max_time_s),
        "success": success,
        "outcome": "success" if success else "sim_error" if sim_error else "timeout",
        "sim_error": sim_error,
        "time_to_goal_s": round(arrived - t0, 6) if success else None,
        "elapsed_s": round(t_last - t0, 6),
        **metrics,
        "collisions": len(sim.collisions),
        "collision_time_s": round(sim.collision_steps * sim.dt, 9),
        "replans": len(plans) - 1,
        "predictions": n_pred,
        "planned_length_m": float(np.hypot(*np.diff(plans[0][1], axis=0).T).sum())
        if len(plans[0][1]) > 1 else 0.0,
        "robot_radius_m": ROBOT_RADIUS,
        "robot_speed_mps": ROBOT_SPEED,
        # the flow layer's weights this episode planned with (none: unused)
        "w_flow": weights.w_flow,
        "w_up": weights.w_up,
        "w_ent": weights.w_ent,
    }
    for k, v in summary.items():
        if isinstance(v, float) and not math.isfinite(v):
            summary[k] = None  # JSON has no NaN
    return EpisodeResult(summary=summary, robot=robot, crowd=crowd, reference=ref, plans=plans,
                         wall_s=time.perf_counter() - wall0)


def _one_line(text: str) -> str:
    return " ".join(text.split())


def scene_from_text(site, name: str, text: str):
    """A generated scene (:class:`egomod.sim.families.GeneratedScene` text) as a Scene."""
    import yaml

    from egomod.sim.scene import parse_scene

    return parse_scene(yaml.safe_load(text), name=name, source=f"{name}.yaml",
                       places=site.places, geometry=site.geometry)


def replace_source(result: EpisodeResult, **kw) -> EpisodeResult:
    return dataclasses.replace(result, **kw)


def main(argv=None) -> int:
    """``python -m flowplan.closedloop mean-mod --site office --out maps/office/mod_mean.npz``."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m flowplan.closedloop")
    sub = p.add_subparsers(dest="command", required=True)
    sp = sub.add_parser("mean-mod", help="write the Mean-MoD of a site's training scenes")
    sp.add_argument("--site", required=True)
    sp.add_argument("--out", required=True, type=Path)
    sp.add_argument("--count", type=int, default=16)
    sp.add_argument("--seed", type=int, default=1000)
    sp.add_argument("--duration", type=float, default=120.0)
    args = p.parse_args(argv)
    mod = training_mean_mod(args.site, count=args.count, seed=args.seed,
                            duration_s=args.duration)
    mod.save(args.out)
    print(f"wrote {os.fspath(args.out)} ({int(mod.flow.sum())} detections)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
