"""Benchmark: egocentric rendering speed (``egomod.sim.render.Renderer``) on one core.

Target (issue: egocentric renderer): >= 200 frames/s at 128 x 128 on ONE core, hospital
geometry (walls + furniture), ~15 pedestrians. Two scenes are timed:

* ``routes``: the robot drives every route of ``maps/hospital/routes.yaml`` (0.8 m/s, one pose
  per 0.1 s) while 15 pedestrians walk those routes at their own speeds and offsets, so people
  come and go in view as they would in the dataset;
* ``crowded``: the worst case, all 15 pedestrians placed 1.5-10 m in front of the robot,
  inside the field of view, in every frame.

The process is pinned to one CPU (``os.sched_setaffinity``) and OpenCV to one thread; run it
with ``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1`` as well::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/bench_render.py [--frames 400]
"""

from __future__ import annotations

import argparse
import math
import os
import time

import cv2
import numpy as np
from results import append_results, markdown_table, median_time

from egomod.maps import SiteGeometry
from egomod.paths import maps_dir
from egomod.sim.camera import CameraConfig
from egomod.sim.render import Renderer
from egomod.sim.routes import drive, load_routes

TARGET_FPS = 200.0


def robot_and_crowd(site: str, n_frames: int, n_agents: int, seed: int):
    """Robot poses along the site's routes and pedestrians walking the same routes."""
    routes = list(load_routes(maps_dir() / site / "routes.yaml").values())
    poses = np.concatenate([drive(r, speed=0.8, dt=0.1)[1] for r in routes])
    pick = np.linspace(0, len(poses) - 1, n_frames).round().astype(int)
    poses = poses[pick]  # (F, 7)
    rng = np.random.default_rng(seed)
    tracks = []
    for _ in range(n_agents):
        r = routes[rng.integers(len(routes))]
        speed = rng.uniform(0.9, 1.4)
        off = rng.uniform(0.0, 2.0 * r.length_m)
        _, p = drive(r, speed=speed, dt=0.1, start_offset_m=off, duration_s=0.1 * (n_frames - 1))
        tracks.append(p[:, :2] + rng.normal(0.0, 0.3, 2))  # walk beside the centre line
    agents = np.stack(tracks, axis=1)  # (F, A, 2)
    return poses, agents


def crowd_in_view(geometry, poses, n_agents: int, seed: int) -> np.ndarray:
    """``(F, A, 2)``: pedestrians on the floor 1.5-10 m ahead, within ±40° of the heading."""
    from egomod.sim.camera import yaw_from_pose

    rng = np.random.default_rng(seed)
    out = np.zeros((len(poses), n_agents, 2))
    for f, p in enumerate(poses):
        yaw = yaw_from_pose(p)
        k = 0
        for _ in range(200 * n_agents):
            d = rng.uniform(1.5, 10.0)
            a = yaw + rng.uniform(-0.7, 0.7)
            x, y = p[0] + d * math.cos(a), p[1] + d * math.sin(a)
            if geometry.is_walkable(x, y):
                out[f, k] = (x, y)
                k += 1
                if k == n_agents:
                    break
        else:  # a dead end: stand them 1.5 m ahead
            out[f, k:] = p[:2] + 1.5 * np.array([math.cos(yaw), math.sin(yaw)])
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--site", default="hospital")
    p.add_argument("--frames", type=int, default=400)
    p.add_argument("--agents", type=int, default=15)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-append", action="store_true", help="print only")
    args = p.parse_args()

    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    cv2.setNumThreads(1)

    geometry = SiteGeometry.load(maps_dir() / args.site)
    cam = CameraConfig()
    t0 = time.perf_counter()
    renderer = Renderer.from_geometry(geometry, cam)
    t_setup = time.perf_counter() - t0
    poses, walking = robot_and_crowd(args.site, args.frames, args.agents, args.seed)
    crowded = crowd_in_view(geometry, poses, args.agents, args.seed)
    ids = np.arange(args.agents)

    rows = []
    for name, agents in (("routes", walking), ("crowded", crowded)):
        def run(agents=agents):
            for f in range(len(poses)):
                renderer.render(poses[f], agents[f], ids)

        t = median_time(run, repeat=args.repeat, warmup=1)
        fps = len(poses) / t
        # how many pedestrians the camera could see (in range and the horizontal FOV)
        rel = agents - poses[:, None, :2]
        yaw = 2.0 * np.arctan2(poses[:, 5], poses[:, 6])
        bearing = np.arctan2(rel[..., 1], rel[..., 0]) - yaw[:, None]
        bearing = np.abs((bearing + math.pi) % (2 * math.pi) - math.pi)
        in_view = ((np.hypot(rel[..., 0], rel[..., 1]) <= cam.max_range_m)
                   & (bearing <= cam.hfov_rad / 2)).sum(axis=1).mean()
        rows.append([name, len(poses), args.agents, f"{in_view:.1f}", f"{1e3 * t / len(poses):.2f}",
                     f"{fps:.0f}", "yes" if fps >= TARGET_FPS else "NO"])

    header = ["scene", "frames", "agents", "in FOV (mean)", "ms/frame (median)", "frames/s",
              f">= {TARGET_FPS:.0f}/s"]
    segs = len(renderer.segments)
    body = (f"{args.site}: {segs} wall segments, {len(renderer.solids)} furniture prisms, "
            f"{renderer.n_rays} rays/frame, {cam.width_px}x{cam.height_px} px, one core; "
            f"renderer set-up {1e3 * t_setup:.0f} ms.\n\n" + markdown_table(header, rows))
    print(body)
    if not args.no_append:
        append_results("Egocentric renderer (bench_render.py)", body)


if __name__ == "__main__":
    main()
