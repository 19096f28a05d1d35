"""One episode of a site, for looking at: the crowd, the robot on a route and its camera.

``egomod simulate --preview --site office --out ep.rrd`` builds an :class:`Episode` here and
:func:`egomod.viz.save_episode_rrd` logs it to rerun (top-down agents and robot, the
egocentric frames on the same ``sim_time`` timeline).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egomod.errors import ConfigError


@dataclass(frozen=True, eq=False)
class Episode:
    """A short simulated episode.

    Attributes
    ----------
    site : str
    scene : str
    route : str
    occupied : ndarray of bool, shape (rows, cols)
    grid : GridSpec
    times : ndarray, shape (K,)
        Frame times [s].
    agents : list of K (ids (A,), xy (A, 2)) tuples
    poses : ndarray, shape (K, 7)
        Robot poses.
    frames : ndarray of uint8, shape (K, H, W, 3)
        The robot camera's images.
    fov : ndarray of bool, shape (K, rows, cols)
        The robot's field of view at each frame.
    """

    site: str
    scene: str
    route: str
    occupied: np.ndarray
    grid: object
    times: np.ndarray
    agents: list
    poses: np.ndarray
    frames: np.ndarray
    fov: np.ndarray


def make_episode(
    site: str,
    *,
    scene: str | None = None,
    route: str | None = None,
    duration_s: float = 30.0,
    fps: float = 5.0,
    seed: int = 0,
    speed: float = 0.8,
) -> Episode:
    """Simulate ``scene`` (default: the site's first) with the robot on ``route`` (default:
    the first) for ``duration_s`` seconds and render its camera at ``fps`` frames/s."""
    from egomod.maps import Site
    from egomod.sim.camera import CameraConfig
    from egomod.sim.crowd import simulate
    from egomod.sim.dataset import positions_at
    from egomod.sim.raycast import fov_mask
    from egomod.sim.render import Renderer, walls_and_solids
    from egomod.sim.routes import drive, load_routes
    from egomod.sim.scene import list_scenes, load_scene

    s = Site.load(site)
    scenes = {p.stem: p for p in list_scenes(s.directory)}
    if not scenes:
        raise ConfigError(f"site {s.name!r} has no scenes in {s.directory / 'scenes'}")
    scene_name = scene or next(iter(scenes))
    if scene_name not in scenes:
        raise ConfigError(f"unknown scene {scene_name!r} for site {s.name!r}: {list(scenes)}")
    routes = load_routes(s.directory / "routes.yaml", geometry=s.geometry)
    route_name = route or next(iter(routes))
    if route_name not in routes:
        raise ConfigError(f"unknown route {route_name!r} for site {s.name!r}: {list(routes)}")
    camera = CameraConfig.for_site(s.directory)
    segments, groups, solids = walls_and_solids(s.geometry)
    renderer = Renderer(segments, groups, camera, solids=solids)
    traj = simulate(load_scene(scenes[scene_name]), s.geometry, duration_s=duration_s + 1.0,
                    seed=seed)
    t0 = float(traj.data[0, 0])
    _, poses = drive(routes[route_name], speed=speed, dt=1.0 / fps, duration_s=duration_s)
    times = t0 + np.arange(len(poses)) / fps
    grid = s.occupancy.grid
    agents, frames, fov = [], [], []
    for t, pose in zip(times, poses, strict=True):
        ids, xy = positions_at(traj.data, traj.record_dt, float(t))
        agents.append((ids, xy))
        frames.append(renderer.render(pose, xy, ids))
        fov.append(fov_mask(grid, pose, camera, segments))
    return Episode(site=s.name, scene=scene_name, route=route_name,
                   occupied=s.occupancy.occupied, grid=grid, times=times, agents=agents,
                   poses=poses, frames=np.stack(frames), fov=np.stack(fov))
