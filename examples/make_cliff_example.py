"""Write the small synthetic CLiFF-map example shipped in data/examples/ (deterministic).

A 12 m × 6 m floor at 0.1 m with a wall in the middle: two equal corridors between the west
end (A, x = 1 m) and the east end (B, x = 11 m). People walk a one-way loop, east along the
upper corridor and west along the lower one, so the best way from A to B is the upper corridor
and the way back the lower one. The flow is *smooth*, as in a real CLiFF-map: each location
has a main component with a heading spread of σ = 0.6 rad (34°) and a 25 % counter-flow
component, so every histogram's entropy is above ⅓·log 8 (the entropy confidence ramp sees no
direction) while its mean resultant is clear.

Files (written with egomod's own writers, so they double as format examples)::

    data/examples/loop_map.yaml + loop_map.pgm   nav2 map, 120 x 60 cells @ 0.1 m
    data/examples/cliff_small.xml                CLiFF-map, a location every 0.5 m
    data/examples/intensity_small.xml            intensity, 0.5 m cells

Run from the repository root: ``python examples/make_cliff_example.py [OUT_DIR]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from egomod.formats import CliffMap, IntensityMap, write_cliff, write_intensity
from egomod.grid import GridSpec
from egomod.maps import OccupancyMap

W, H, RES = 12.0, 6.0, 0.1
STEP = 0.5
WALL = (2.0, 10.0, 2.5, 3.5)  # x0, x1, y0, y1 of the middle wall [m]
SIGMA_TH = 0.6  # heading spread [rad]
COUNTER = 0.25  # weight of the counter-flow component


def occupancy() -> OccupancyMap:
    grid = GridSpec(origin=(0.0, 0.0), resolution=RES, shape=(int(H / RES), int(W / RES)))
    cx, cy = grid.cell_centers()
    occ = (cx < RES) | (cx > W - RES) | (cy < RES) | (cy > H - RES)  # outer wall, one cell
    x0, x1, y0, y1 = WALL
    occ |= (cx > x0) & (cx < x1) & (cy > y0) & (cy < y1)
    return OccupancyMap.from_arrays(occ, grid=grid)


def heading_at(x: float, y: float) -> float | None:
    """Main heading [rad] of the loop at (x, y), None inside the wall."""
    x0, x1, y0, y1 = WALL
    if x0 < x < x1 and y0 < y < y1:
        return None
    if x0 <= x <= x1:
        return 0.0 if y >= y1 else np.pi  # upper: east, lower: west
    return np.pi / 2 if x < x0 else -np.pi / 2  # west end: north, east end: south


def cliff() -> CliffMap:
    locations = []
    lid = 0
    for x in np.arange(STEP / 2, W, STEP):
        for y in np.arange(STEP / 2, H, STEP):
            lid += 1
            th = heading_at(float(x), float(y))
            comps = []
            if th is not None:
                cov = (SIGMA_TH ** 2, 0.0, 0.0, 0.04)
                comps = [(1.0 - COUNTER, float(th % (2 * np.pi)), 1.1, cov),
                         (COUNTER, float((th + np.pi) % (2 * np.pi)), 0.9, cov)]
            locations.append((lid, float(x), float(y), 0.8 if comps else 0.0, 0.9, comps))
    params = {"x_min": STEP / 2, "x_max": W - STEP / 2, "y_min": STEP / 2,
              "y_max": H - STEP / 2, "step": STEP, "radious": STEP / 2, "wind": 1.0}
    return CliffMap.from_components(locations, params)


def intensity() -> IntensityMap:
    grid = GridSpec(origin=(0.0, 0.0), resolution=STEP, shape=(int(H / STEP), int(W / STEP)))
    cx, cy = grid.cell_centers()
    v = np.full(grid.shape, 2.0)
    v[(cy > 3.5) | (cy < 2.5)] = 4.0  # the corridors are busier than the ends
    x0, x1, y0, y1 = WALL
    v[(cx > x0) & (cx < x1) & (cy > y0) & (cy < y1)] = 0.0
    return IntensityMap(grid=grid, values=v)


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    occupancy().save(out / "loop_map.yaml")
    write_cliff(out / "cliff_small.xml", cliff())
    write_intensity(out / "intensity_small.xml", intensity())
    for name in ("loop_map.yaml", "loop_map.pgm", "cliff_small.xml", "intensity_small.xml"):
        print(f"wrote {out / name}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("data/examples"))
