"""Benchmark: ``MapOfDynamics.from_detections`` vs a per-detection Python loop.

Targets (issue 2): ≥ 10 M detections/s for the vectorised builder on 10 M detections, and
≥ 50× the loop (measured on a subsample, since the loop is slow). Both build the same
histograms; the script checks that on the subsample before timing.

    python benchmarks/bench_mod.py [--n 10000000] [--loop-n 200000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from results import append_results, markdown_table, median_time

from egomod.grid import GridSpec
from egomod.mod import MapOfDynamics


def loop_histograms(x, y, a, grid: GridSpec, bins: int) -> np.ndarray:
    """The obvious per-detection loop (the reference the vectorised code must beat)."""
    h = np.zeros((grid.rows, grid.cols, bins))
    x0, y0 = grid.origin
    r = grid.resolution
    width = 2 * math.pi / bins
    for xi, yi, ai in zip(x.tolist(), y.tolist(), a.tolist(), strict=True):
        if not (math.isfinite(xi) and math.isfinite(yi) and math.isfinite(ai)):
            continue
        j = math.floor((xi - x0) / r)
        i = math.floor((yi - y0) / r)
        if 0 <= i < grid.rows and 0 <= j < grid.cols:
            b = math.floor((ai % (2 * math.pi)) / width + 0.5) % bins
            h[i, j, b] += 1
    return h


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=10_000_000)
    p.add_argument("--loop-n", type=int, default=200_000)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--no-append", action="store_true", help="print only")
    args = p.parse_args()

    rng = np.random.default_rng(0)
    grid = GridSpec(origin=(0.0, 0.0), resolution=0.3, shape=(187, 87))  # hospital-sized
    xmax, ymax = grid.bounds[2], grid.bounds[3]
    # 1 % of detections off the grid, as with real detectors
    x = rng.uniform(-0.01 * xmax, 1.01 * xmax, args.n)
    y = rng.uniform(0.0, ymax, args.n)
    a = rng.uniform(-math.pi, math.pi, args.n)

    xs, ys, as_ = x[: args.loop_n], y[: args.loop_n], a[: args.loop_n]
    ref = loop_histograms(xs, ys, as_, grid, 8)
    vec = MapOfDynamics.from_detections(xs, ys, as_, grid=grid).histograms
    assert np.array_equal(ref, vec), "vectorised and loop histograms differ"

    t_vec = median_time(lambda: MapOfDynamics.from_detections(x, y, a, grid=grid),
                        repeat=args.repeat)
    t_loop = median_time(lambda: loop_histograms(xs, ys, as_, grid, 8), repeat=3, warmup=0)
    rate_vec = args.n / t_vec
    rate_loop = args.loop_n / t_loop
    rows = [
        ["from_detections (vectorised)", f"{args.n:,}", f"{t_vec * 1e3:.1f}",
         f"{rate_vec / 1e6:.1f}"],
        ["per-detection Python loop", f"{args.loop_n:,}", f"{t_loop * 1e3:.1f}",
         f"{rate_loop / 1e6:.2f}"],
    ]
    table = markdown_table(["builder", "detections", "median time [ms]", "M detections/s"], rows)
    verdict = (f"ratio {rate_vec / rate_loop:.0f}x (target >= 50x); vectorised "
               f"{rate_vec / 1e6:.1f} M/s (target >= 10 M/s); grid {grid.rows}x{grid.cols}x8")
    print(table)
    print(verdict)
    if not args.no_append:
        append_results("MoD from detections", f"{table}\n\n{verdict}")


if __name__ == "__main__":
    main()
