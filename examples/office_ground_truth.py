"""Regenerate the office's ground-truth Map of Dynamics, ``maps/office/mod_ground_truth.npz``.

Simulates ``maps/office/scenes/office_base.yaml`` on JuPedSim (seed 0, 60 s warm-up, then
300 s recorded at 10 Hz), accumulates the trajectories into an 8-bin MoD on the office raster's
grid (``maps/office/map.yaml``, 0.30 m) and saves it with its provenance. This MoD is
``flowplan plan``'s default for the office, so its circulation is by design: room → corridor
through ``door_west``, corridor → room through ``door_east``.

Run from the repository root::

    python examples/office_ground_truth.py            # ~1 s of simulation on a laptop core
    python examples/office_ground_truth.py --check    # also print the doors' dominant flow
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from egomod.maps import OccupancyMap, SiteGeometry, load_places
from egomod.mod import MapOfDynamics
from egomod.paths import resolve_site
from egomod.sim.crowd import simulate
from egomod.sim.scene import load_scene
from egomod.viz import plot_mod, save_figure


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="office_base", help="scene file stem (default %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=300.0, help="recorded seconds after warm-up")
    p.add_argument("--out", type=Path, default=None,
                   help="default: maps/office/mod_ground_truth.npz")
    p.add_argument("--check", action="store_true", help="print the dominant flow at the doors")
    p.add_argument("--progress", action="store_true")
    args = p.parse_args(argv)

    site = resolve_site("office")
    scene_path = site / "scenes" / f"{args.scene}.yaml"
    scene = load_scene(scene_path)
    traj = simulate(scene, SiteGeometry.load(site), duration_s=args.duration, seed=args.seed,
                    progress=args.progress)
    occ = OccupancyMap.load(site / "map.yaml")
    repo = site.parent.parent
    try:
        scene_file = str(scene_path.resolve().relative_to(repo.resolve()))
    except ValueError:
        scene_file = str(scene_path)
    mod = MapOfDynamics.from_trajectories(
        traj.data,
        grid=occ.grid,
        metadata={
            "source": "egomod.sim.crowd ground truth",
            "site": "office",
            "scene": scene.name,
            "scene_file": scene_file,
            "scene_sha256": scene.sha256,
            "seed": args.seed,
            "duration_s": traj.metadata["duration_s"],
            "warmup_s": traj.metadata["warmup_s"],
            "record_dt_s": traj.record_dt,
            "record_rate_hz": traj.metadata["record_rate_hz"],
            "horizon_s": traj.metadata["duration_s"],
            "jupedsim": traj.metadata["jupedsim"],
            "generator": "examples/office_ground_truth.py",
        },
    )
    out = args.out or site / "mod_ground_truth.npz"
    mod.save(out)
    fig = plot_mod(mod, occupied=occ.occupied,
                   title=f"office ground truth: {scene.name}, seed {args.seed}, "
                         f"{traj.metadata['duration_s']:.0f} s at "
                         f"{traj.metadata['record_rate_hz']:.0f} Hz")
    png = save_figure(fig, out.with_suffix(".png"))
    print(f"wrote {out} and {png}: {len(traj)} trajectory rows, "
          f"{int(mod.valid.sum())} cells with motion")
    if args.check:
        places = load_places(site / "places.yaml")
        for door in ("door_west", "door_east"):
            d = places[door]
            i, j = occ.grid.world_to_cell(d.x, d.y)
            h = mod.histograms[int(i) - 1:int(i) + 2, int(j) - 1:int(j) + 2].sum(axis=(0, 1))
            b = int(np.argmax(h))
            print(f"{door}: dominant direction {math.degrees(b * 2 * math.pi / mod.bins):5.1f}° "
                  f"({h[b] / h.sum():.0%} of {h.sum():.0f} detections in the 3x3 cells)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
