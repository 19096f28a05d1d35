"""The robot's egocentric camera: configuration, intrinsics, poses and the pinhole projection.

Frames
------
* **world**: metres, x right (east), y up (north), z up from the floor; angles in radians,
  counter-clockwise from +x (DESIGN.md §3).
* **pose**: the paper's 7-vector ``(x, y, z, qx, qy, qz, qw)`` of the robot *base* in the world
  frame. A ground robot's pose is yaw-only: ``q = (0, 0, sin(yaw/2), cos(yaw/2))``.
* **base**: x forward, y left, z up (ROS REP-103), at the pose.
* **camera (optical)**: x right, y down, z forward (OpenCV / REP-103 ``_optical``), centred
  ``height_m`` above the base and pitched *down* by ``pitch_rad`` about the base's y axis.

Pinhole model
-------------
Square pixels, ``fx = fy = (W/2) / tan(hfov/2)``, principal point at the image centre
``(cx, cy) = (W/2, H/2)`` in *continuous* pixel coordinates, where pixel ``(row v, col u)``
covers ``[u, u+1) × [v, v+1)`` and its centre is ``(u + 0.5, v + 0.5)``. (OpenCV puts pixel
centres on integers: subtract 0.5 from ``cx``, ``cy`` for ``cv2`` functions.)

A point ``a`` metres ahead (horizontally, along the heading), ``b`` metres to the right and
``dh = h − h_cam`` above the camera centre has camera coordinates::

    X = b
    Y = −a·sin(pitch) − dh·cos(pitch)
    Z =  a·cos(pitch) − dh·sin(pitch)

and projects to ``u = cx + fx·X/Z``, ``v = cy + fy·Y/Z``, i.e.::

    v = cy − fy · (dh·cos(pitch) + a·sin(pitch)) / (a·cos(pitch) − dh·sin(pitch))
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from egomod.config import load_yaml_mapping
from egomod.errors import ConfigError, InvalidArgumentError

__all__ = [
    "CAMERA_FILE",
    "CameraConfig",
    "camera_centre",
    "pixel_rays",
    "pose_from_xy_yaw",
    "project_points",
    "world_to_camera",
    "yaw_from_pose",
]

CAMERA_FILE = "camera.yaml"
"""Name of a site's optional camera file (``maps/<site>/camera.yaml``)."""

_QUAT_ATOL = 1e-6


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


@dataclass(frozen=True)
class CameraConfig:
    """The egocentric RGB camera of the robot.

    Parameters
    ----------
    height_m
        Height of the optical centre above the floor [m] (above the pose's ``z``), > 0.
    pitch_rad
        Downward tilt of the optical axis [rad]; positive looks down. Every pixel's ray must
        point forward: ``|pitch| + vfov/2 < π/2``.
    hfov_rad
        Horizontal field of view [rad], in ``(0, π)``.
    width_px, height_px
        Image size [px], integers ≥ 8.
    max_range_m
        Farthest distance drawn / observed [m] (horizontal), > 0. Beyond it the renderer draws
        the background and :func:`~egomod.sim.raycast.fov_mask` sees nothing.

    Raises
    ------
    ConfigError
        Naming the field and the bad value.
    """

    height_m: float = 1.0
    pitch_rad: float = 0.1
    hfov_rad: float = math.pi / 2
    width_px: int = 128
    height_px: int = 128
    max_range_m: float = 12.0

    def __post_init__(self) -> None:
        for name in ("height_m", "pitch_rad", "hfov_rad", "max_range_m"):
            v = getattr(self, name)
            if not _is_number(v) or not math.isfinite(float(v)):
                raise ConfigError(f"camera {name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("width_px", "height_px"):
            v = getattr(self, name)
            if not _is_number(v) or int(v) != v:
                raise ConfigError(f"camera {name} must be an integer number of pixels, got {v!r}")
            if int(v) < 8:
                raise ConfigError(f"camera {name} must be >= 8 px, got {v!r}")
            object.__setattr__(self, name, int(v))
        if self.height_m <= 0:
            raise ConfigError(f"camera height_m must be > 0 m above the floor, got {self.height_m}")
        if not 0.0 < self.hfov_rad < math.pi:
            raise ConfigError(f"camera hfov_rad must be in (0, pi) rad, got {self.hfov_rad}")
        if self.max_range_m <= 0:
            raise ConfigError(f"camera max_range_m must be > 0 m, got {self.max_range_m}")
        if abs(self.pitch_rad) + self.vfov_rad / 2 >= math.pi / 2:
            raise ConfigError(
                f"camera pitch_rad {self.pitch_rad} with a vertical FOV of {self.vfov_rad:.4f} "
                "rad makes some pixel rays point straight down/up or backwards; need "
                "|pitch| + vfov/2 < pi/2"
            )

    # ------------------------------------------------------------------ intrinsics
    @property
    def fx(self) -> float:
        """Focal length [px], ``(W/2) / tan(hfov/2)``."""
        return (self.width_px / 2.0) / math.tan(self.hfov_rad / 2.0)

    @property
    def fy(self) -> float:
        """Focal length [px] along rows; square pixels, so ``fy = fx``."""
        return self.fx

    @property
    def cx(self) -> float:
        """Principal point column [px], ``W/2`` (pixel centres at ``u + 0.5``)."""
        return self.width_px / 2.0

    @property
    def cy(self) -> float:
        """Principal point row [px], ``H/2`` (pixel centres at ``v + 0.5``)."""
        return self.height_px / 2.0

    @property
    def vfov_rad(self) -> float:
        """Vertical field of view [rad], ``2·atan((H/2) / fy)``."""
        return 2.0 * math.atan((self.height_px / 2.0) / self.fy)

    @property
    def K(self) -> np.ndarray:
        """``(3, 3)`` intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``.

        In this module's continuous convention (pixel centres at ``+0.5``); for OpenCV use
        ``cx − 0.5``, ``cy − 0.5``.
        """
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (YAML/JSON-able)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Any, *, source: str | os.PathLike | None = None) -> CameraConfig:
        """Build from a mapping of field names; missing fields take the defaults.

        Raises
        ------
        ConfigError
            Naming ``source`` (when given) and the key for an unknown key or a bad value.
        """
        where = str(source) if source is not None else "camera config"
        if d is None:
            d = {}
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: a camera config must be a mapping, got {d!r}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(str(k) for k in d if k not in known)
        if unknown:
            raise ConfigError(
                f"{where}: unknown camera key(s) {unknown} (allowed: {sorted(known)})"
            )
        try:
            return cls(**d)
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None

    @classmethod
    def load(cls, path: str | os.PathLike) -> CameraConfig:
        """Load a camera YAML (keys = the field names; missing keys take the defaults)."""
        return cls.from_dict(load_yaml_mapping(path, what="camera"), source=path)

    @classmethod
    def for_site(cls, site_dir: str | os.PathLike) -> CameraConfig:
        """The camera of a site folder: its ``camera.yaml`` if there is one, else the defaults."""
        p = Path(site_dir) / CAMERA_FILE
        return cls.load(p) if p.is_file() else cls()


# ====================================================================== poses
def pose_from_xy_yaw(x, y, yaw, z=0.0) -> np.ndarray:
    """Yaw-only pose 7-vectors ``(x, y, z, 0, 0, sin(yaw/2), cos(yaw/2))``.

    Parameters
    ----------
    x, y, z
        Position [m]; scalars or broadcastable arrays.
    yaw
        Heading [rad], counter-clockwise from +x.

    Returns
    -------
    numpy.ndarray
        ``(..., 7)`` float64 (``(7,)`` for scalars).
    """
    x, y, z, yaw = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (x, y, z, yaw)))
    out = np.zeros((*x.shape, 7))
    out[..., 0] = x
    out[..., 1] = y
    out[..., 2] = z
    out[..., 5] = np.sin(yaw / 2.0)
    out[..., 6] = np.cos(yaw / 2.0)
    return out


def _check_pose(pose, name: str = "pose") -> np.ndarray:
    p = np.asarray(pose, dtype=np.float64)
    if p.ndim < 1 or p.shape[-1] != 7:
        raise InvalidArgumentError(
            f"{name} must be (..., 7) = (x, y, z, qx, qy, qz, qw), got shape {p.shape}"
        )
    if not np.all(np.isfinite(p)):
        raise InvalidArgumentError(f"{name} has non-finite values: {p.tolist()}")
    return p


def yaw_from_pose(pose, *, atol: float = _QUAT_ATOL) -> np.ndarray | float:
    """Heading [rad] in ``(−π, π]`` of pose 7-vectors (the ZYX yaw of the quaternion).

    Parameters
    ----------
    pose
        ``(7,)`` or ``(..., 7)``: ``(x, y, z, qx, qy, qz, qw)``.
    atol
        Allowed deviation of ``|q|`` from 1.

    Returns
    -------
    float or numpy.ndarray
        A float for one pose, else ``(...,)``. For a tilted quaternion (non-zero roll or
        pitch) this is the yaw of its ZYX decomposition; a ground robot's pose has none.

    Raises
    ------
    InvalidArgumentError
        For a wrong shape, non-finite values or a quaternion whose norm differs from 1 by more
        than ``atol`` (naming it).
    """
    p = _check_pose(pose)
    q = p[..., 3:]
    norm = np.linalg.norm(q, axis=-1)
    bad = np.abs(norm - 1.0) > atol
    if np.any(bad):
        k = int(np.flatnonzero(bad.reshape(-1))[0])
        qb, nb = q.reshape(-1, 4)[k], float(norm.reshape(-1)[k])
        at = f" (pose {k})" if q.ndim > 1 else ""
        raise InvalidArgumentError(
            f"pose quaternion (qx, qy, qz, qw) = {qb.tolist()}{at} is not a unit quaternion "
            f"(norm {nb:.9g})"
        )
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return float(yaw) if yaw.ndim == 0 else yaw


def camera_centre(pose, camera: CameraConfig) -> np.ndarray:
    """``(3,)`` world position [m] of the optical centre: the pose's ``(x, y, z + height_m)``."""
    p = _check_pose(pose)
    if p.shape != (7,):
        raise InvalidArgumentError(f"pose must be (7,), got shape {p.shape}")
    return np.array([p[0], p[1], p[2] + camera.height_m])


# ====================================================================== projection
def world_to_camera(points, pose, camera: CameraConfig) -> np.ndarray:
    """World points → camera optical frame (x right, y down, z forward) [m].

    Parameters
    ----------
    points
        ``(N, 3)`` world points ``(x, y, z)`` [m] (z above the floor).
    pose
        ``(7,)`` robot pose; only its yaw is used (see :func:`yaw_from_pose`).
    camera
        Height and pitch of the camera on the robot.

    Returns
    -------
    numpy.ndarray
        ``(N, 3)`` float64 ``(X, Y, Z)``.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InvalidArgumentError(f"points must be (N, 3), got shape {pts.shape}")
    yaw = yaw_from_pose(pose)
    c = camera_centre(pose, camera)
    d = pts - c  # (N, 3)
    cy_, sy_ = math.cos(yaw), math.sin(yaw)
    ahead = d[:, 0] * cy_ + d[:, 1] * sy_  # along the heading
    right = d[:, 0] * sy_ - d[:, 1] * cy_  # heading rotated by −90°
    dh = d[:, 2]
    cp, sp = math.cos(camera.pitch_rad), math.sin(camera.pitch_rad)
    out = np.empty_like(d)
    out[:, 0] = right
    out[:, 1] = -ahead * sp - dh * cp
    out[:, 2] = ahead * cp - dh * sp
    return out


def project_points(points, pose, camera: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of world points to continuous pixel coordinates.

    Parameters
    ----------
    points
        ``(N, 3)`` world points [m].
    pose
        ``(7,)`` robot pose.
    camera
        The camera.

    Returns
    -------
    uv : numpy.ndarray
        ``(N, 2)`` float64 ``(u, v)`` = (column, row) in continuous pixel coordinates (pixel
        ``(v, u)`` has its centre at ``(u + 0.5, v + 0.5)``); NaN for points not in front of
        the camera (``Z <= 0``). Points outside the image are *not* masked.
    depth : numpy.ndarray
        ``(N,)`` optical-axis depth ``Z`` [m].
    """
    pc = world_to_camera(points, pose, camera)  # (N, 3)
    z = pc[:, 2]
    uv = np.full((len(pc), 2), np.nan)
    front = z > 1e-12
    uv[front, 0] = camera.cx + camera.fx * pc[front, 0] / z[front]
    uv[front, 1] = camera.cy + camera.fy * pc[front, 1] / z[front]
    return uv, z


def pixel_rays(camera: CameraConfig) -> np.ndarray:
    """``(H, W, 3)`` float64 rays through every pixel centre, in the *base* frame.

    Base frame: x forward, y left, z up (origin at the optical centre). Not normalised: the
    ray of pixel ``(v, u)`` is ``z_c + s·x_c + t·y_c`` with ``s = (u + 0.5 − cx)/fx`` and
    ``t = (v + 0.5 − cy)/fy``, i.e. ``(cos p − t·sin p, −s, −sin p − t·cos p)`` for pitch
    ``p``. Its forward component is > 0 for every pixel (checked by :class:`CameraConfig`).
    """
    s = (np.arange(camera.width_px) + 0.5 - camera.cx) / camera.fx  # (W,)
    t = (np.arange(camera.height_px) + 0.5 - camera.cy) / camera.fy  # (H,)
    cp, sp = math.cos(camera.pitch_rad), math.sin(camera.pitch_rad)
    rays = np.empty((camera.height_px, camera.width_px, 3))
    rays[..., 0] = (cp - t * sp)[:, None]
    rays[..., 1] = -s[None, :]
    rays[..., 2] = (-sp - t * cp)[:, None]
    return rays
