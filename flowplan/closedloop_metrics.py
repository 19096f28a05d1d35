"""Metrics of one closed-loop episode, from the trajectories recorded at a fixed rate.

Inputs (all recorded at the same period ``dt``, 0.1 s by default, on the same time stamps):

* the robot ``(K, 6)`` rows ``(t, x, y, vx, vy, yaw)``;
* the crowd with the robot, ``(N, 6)`` rows ``(t, id, x, y, vx, vy)`` (as
  :class:`egomod.sim.crowd.Trajectories`), and the crowd of the same scene and seed
  *without* the robot (the reference), same format;
* the pedestrians' body radii ``{id: r}`` [m] and the robot's radius [m].

The formulas are in ``docs/closedloop.md``; in short, with the *gap* between two bodies
``g = |p_robot − p_i| − r_robot − r_i`` [m]:

* ``encounters_<d>`` — people whose gap fell below ``d`` in at least one frame;
  ``encounter_time_<d>_s`` — ``Σ_frames Σ_i [g < d] · dt`` (person-seconds);
* ``against_flow_m`` / ``against_flow_s`` — the robot's motion while the local flow (the mean
  velocity of the walking people within :data:`FLOW_RADIUS_M`) is at least
  :data:`FLOW_MIN_SPEED` and at more than :data:`AGAINST_ANGLE_DEG` to the robot's motion;
* disturbance — over the frames where a person is within :data:`VICINITY_M` of the robot and
  present in both runs: the mean speed loss ``|v_ref| − |v|`` [m/s] and the mean displacement
  ``|p − p_ref|`` [m] from where the same person was without the robot.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

ENCOUNTER_GAPS_M = (0.5, 1.0)
"""Gaps [m] below which a person counts as a close encounter (the issue's 0.5 m and 1.0 m)."""

FLOW_RADIUS_M = 2.0
"""The local flow is the mean velocity of the walking people within this distance [m]."""

FLOW_MIN_SPEED = 0.2
"""People slower than this [m/s] are not walking; a local flow slower than this is no flow."""

AGAINST_ANGLE_DEG = 120.0
"""The robot moves against the flow when its motion is more than this [deg] from it."""

VICINITY_M = 2.0
"""Disturbance is measured on people whose centre is within this [m] of the robot's centre."""

MIN_ROBOT_SPEED = 0.05
"""Robot frames slower than this [m/s] do not count as moving (against the flow or not)."""


def _key(d: float) -> str:
    return f"{d:.1f}".replace(".", "_") + "m"


def _frames(rows: np.ndarray, times: np.ndarray) -> list[np.ndarray]:
    """``rows`` (sorted by time) split into one array per time stamp of ``times``."""
    t = rows[:, 0]
    lo = np.searchsorted(t, times - 1e-6, side="left")
    hi = np.searchsorted(t, times + 1e-6, side="right")
    return [rows[a:b] for a, b in zip(lo, hi, strict=True)]


def episode_metrics(
    robot: np.ndarray,
    crowd: np.ndarray,
    reference: np.ndarray | None,
    *,
    radii: Mapping[int, float],
    robot_radius: float,
    dt: float,
    default_radius: float = 0.2,
) -> dict[str, Any]:
    """Encounters, motion against the flow, path length and disturbance of one episode.

    Parameters
    ----------
    robot : ndarray, shape (K, 6)
        ``(t, x, y, vx, vy, yaw)`` of the robot at every recorded frame, ascending ``t``.
    crowd : ndarray, shape (N, 6)
        ``(t, id, x, y, vx, vy)`` of the people in the run with the robot, sorted by ``t``.
    reference : ndarray, shape (M, 6), or None
        The same scene and seed without the robot (None: no disturbance metrics, NaN).
    radii : mapping
        Body radius [m] per person id (a missing id gets ``default_radius``).
    robot_radius : float
        [m].
    dt : float
        The recording period [s].

    Returns
    -------
    dict
        ``path_length_m``, ``encounters_0_5m``, ``encounters_1_0m``,
        ``encounter_time_0_5m_s``, ``encounter_time_1_0m_s``, ``min_gap_m``,
        ``against_flow_m``, ``against_flow_s``, ``disturbance_speed_loss_mps``,
        ``disturbance_deviation_m``, ``disturbance_samples``, ``people_near`` (people ever
        within :data:`VICINITY_M`).
    """
    robot = np.asarray(robot, dtype=np.float64).reshape(-1, 6)
    crowd = np.asarray(crowd, dtype=np.float64).reshape(-1, 6)
    times = robot[:, 0]
    steps = np.diff(robot[:, 1:3], axis=0)
    out: dict[str, Any] = {"path_length_m": float(np.hypot(*steps.T).sum()) if len(steps)
                           else 0.0}
    close: dict[float, set[int]] = {d: set() for d in ENCOUNTER_GAPS_M}
    close_time = dict.fromkeys(ENCOUNTER_GAPS_M, 0.0)
    min_gap = math.inf
    against_m = against_s = 0.0
    near_ids: set[int] = set()
    near: list[tuple[float, int]] = []  # (t, id) pairs within the vicinity
    cos_against = math.cos(math.radians(AGAINST_ANGLE_DEG))
    for k, rows in enumerate(_frames(crowd, times)):
        p = robot[k, 1:3]
        if len(rows):
            ids = rows[:, 1].astype(np.int64)
            d = np.hypot(*(rows[:, 2:4] - p).T)
            r = np.array([radii.get(int(i), default_radius) for i in ids])
            gap = d - robot_radius - r
            min_gap = min(min_gap, float(gap.min()))
            for thr in ENCOUNTER_GAPS_M:
                hit = gap < thr
                close[thr].update(ids[hit].tolist())
                close_time[thr] += float(hit.sum()) * dt
            v = rows[d < VICINITY_M]
            for i in v[:, 1].astype(np.int64).tolist():
                near.append((float(times[k]), i))
                near_ids.add(i)
        # The robot's motion over the period ending at frame k, against the flow at frame k.
        if k == 0:
            continue
        step = robot[k, 1:3] - robot[k - 1, 1:3]
        length = float(np.hypot(*step))
        if length < MIN_ROBOT_SPEED * dt or not len(rows):
            continue
        speeds = np.hypot(rows[:, 4], rows[:, 5])
        local = rows[(d < FLOW_RADIUS_M) & (speeds >= FLOW_MIN_SPEED)]
        if not len(local):
            continue
        u = local[:, 4:6].mean(axis=0)
        un = float(np.hypot(*u))
        if un < FLOW_MIN_SPEED:
            continue
        if float(step @ u) / (length * un) < cos_against:
            against_m += length
            against_s += dt
    for thr in ENCOUNTER_GAPS_M:
        out[f"encounters_{_key(thr)}"] = len(close[thr])
        out[f"encounter_time_{_key(thr)}_s"] = round(close_time[thr], 9)
    out["min_gap_m"] = float(min_gap) if math.isfinite(min_gap) else None
    out["against_flow_m"] = against_m
    out["against_flow_s"] = round(against_s, 9)
    out.update(disturbance(crowd, reference, near))
    out["people_near"] = len(near_ids)
    return out


def disturbance(crowd: np.ndarray, reference: np.ndarray | None,
                near: list[tuple[float, int]]) -> dict[str, Any]:
    """Speed loss and displacement of the people near the robot, against the reference run.

    ``near`` lists the ``(t, id)`` pairs with the person within :data:`VICINITY_M` of the
    robot. A pair counts when the same id is recorded at ``t`` in both runs (ids are given in
    order of entry, so a person the robot delayed past an exit may have no twin later).

    Returns ``disturbance_speed_loss_mps`` (mean of ``|v_ref| − |v|``),
    ``disturbance_deviation_m`` (mean ``|p − p_ref|``) and ``disturbance_samples`` (pairs
    used); NaN means when there is no reference or no pair.
    """
    nan = {"disturbance_speed_loss_mps": math.nan, "disturbance_deviation_m": math.nan,
           "disturbance_samples": 0}
    if reference is None or not near:
        return nan
    reference = np.asarray(reference, dtype=np.float64).reshape(-1, 6)

    def index(rows: np.ndarray) -> dict[tuple[int, int], np.ndarray]:
        keys = zip(np.round(rows[:, 0] * 1000).astype(np.int64).tolist(),
                   rows[:, 1].astype(np.int64).tolist(), strict=True)
        return {k: rows[j] for j, k in enumerate(keys)}

    want = {(round(t * 1000), i) for t, i in near}
    with_robot = {k: v for k, v in index(crowd).items() if k in want}
    ref = {k: v for k, v in index(reference).items() if k in want}
    both = sorted(set(with_robot) & set(ref))
    if not both:
        return nan
    a = np.array([with_robot[k] for k in both])
    b = np.array([ref[k] for k in both])
    loss = np.hypot(b[:, 4], b[:, 5]) - np.hypot(a[:, 4], a[:, 5])
    dev = np.hypot(*(a[:, 2:4] - b[:, 2:4]).T)
    return {"disturbance_speed_loss_mps": float(loss.mean()),
            "disturbance_deviation_m": float(dev.mean()),
            "disturbance_samples": len(both)}
