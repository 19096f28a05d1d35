"""Shared builders for the flowplan tests (synthetic maps and MoDs), plus their own checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from egomod.grid import GridSpec
from egomod.mod import MapOfDynamics

REPO = Path(__file__).resolve().parent.parent
OFFICE = REPO / "maps" / "office"

# The office circulation loop (metres): west along the room, south through door_west, east
# along the corridor, north through door_east, back west.
OFFICE_LOOP = np.array([(12.2, 5.0), (1.8, 5.0), (1.8, 1.35), (12.2, 1.35), (12.2, 5.0)])


def loop_mod(grid: GridSpec, waypoints=OFFICE_LOOP, *, per_m: float = 40.0, spread: float = 0.25,
             seed: int = 0) -> MapOfDynamics:
    """A MoD of people walking along the closed polyline ``waypoints`` (heading = segment)."""
    rng = np.random.default_rng(seed)
    xs, ys, al = [], [], []
    for a, b in zip(waypoints[:-1], waypoints[1:], strict=True):
        n = int(np.hypot(*(b - a)) * per_m)
        t = rng.random(n)
        p = a + (b - a) * t[:, None] + rng.normal(0.0, spread, (n, 2))
        xs.append(p[:, 0])
        ys.append(p[:, 1])
        al.append(np.full(n, np.arctan2(b[1] - a[1], b[0] - a[0])) + rng.normal(0.0, 0.15, n))
    return MapOfDynamics.from_detections(np.concatenate(xs), np.concatenate(ys),
                                         np.concatenate(al), grid=grid)


def uniform_mod(grid: GridSpec, alpha: float, *, count: int = 10, mask=None) -> MapOfDynamics:
    """Every cell (or those in ``mask``) holds ``count`` detections heading ``alpha``."""
    x, y = grid.cell_centers()
    sel = np.ones(grid.shape, bool) if mask is None else np.asarray(mask, bool)
    xs = np.repeat(x[sel], count)
    ys = np.repeat(y[sel], count)
    return MapOfDynamics.from_detections(xs, ys, np.full(xs.size, alpha), grid=grid)


def crossing_x(path_xy: np.ndarray, y: float = 2.85) -> float:
    """x [m] where a route first crosses the horizontal line ``y`` (the office partition)."""
    p = np.asarray(path_xy)
    s = np.sign(p[:, 1] - y)
    k = np.nonzero(s[:-1] != s[1:])[0]
    assert k.size, "the route does not cross the line"
    i = int(k[0])
    (x0, y0), (x1, y1) = p[i], p[i + 1]
    return float(x0 + (x1 - x0) * (y - y0) / (y1 - y0))


def test_loop_mod_has_the_loops_directions():
    g = GridSpec(origin=(-0.3, -0.3), resolution=0.3, shape=(32, 49))
    mod = loop_mod(g)
    i, j = g.world_to_cell(7.0, 5.0)  # the room's westward leg
    assert mod.valid[i, j] and np.allclose(mod.direction[i, j], (-1.0, 0.0))
    i, j = g.world_to_cell(7.0, 1.35)  # the corridor's eastward leg
    assert np.allclose(mod.direction[i, j], (1.0, 0.0))


def test_crossing_x_interpolates():
    assert crossing_x(np.array([[0.0, 0.0], [2.0, 2.0], [2.0, 5.0]]), y=1.0) == 1.0
