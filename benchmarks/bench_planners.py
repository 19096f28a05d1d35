"""Benchmark: flowplan's compiled grid A* against references, as ratios measured in one run.

1. **Queries** (office without and with its MoD, hospital with a MoD, nav2 warehouse): random
   pairs of free cells of the largest component (seeded); for every pair the methods run
   *interleaved* (ours, ``networkx.astar_path`` on ``Costmap.to_networkx()`` with the octile
   heuristic, the former scipy implementation ``scipy_astar_cells``, a whole-map
   ``scipy.sparse.csgraph.dijkstra`` from the start on the same graph, and on flow-free maps
   ``skimage.graph.MCP_Geometric``), ``--repeat`` times, and each pair's ratio is the ratio of
   its medians. Costs must agree to 1e-9 with networkx and with the former implementation
   (MCP cuts corners, so its cost is only reported). Target: ≥ 20× networkx (median ratio).
2. **Scaling**: corner to corner on the warehouse at 1×, 2× and 4× its cells (2× per axis is
   4×; its lower half is 2×): time, settled nodes, and the exponents ``d log t / d log N``
   and ``d log t / d log settled``. Targets: 1× ≤ 100 ms, time ∝ settled^≤1.05.
3. **Build at scale** (a subprocess, so peak memory is its own): the 3.4 M-cell map (2×
   warehouse, lower half, 0.015 m) with a synthetic MoD on its grid; build + edge costs wall
   time, peak RSS, and tracemalloc's peak of the build itself. Target ≤ 5 s and ≤ 600 MB.
4. **Cold start**: ``flowplan plan --start A --goal B`` on the office, wall time of fresh
   processes, interleaved with ``import flowplan.cli`` and ``import numpy`` alone. Target < 1 s.
5. **OMPL** on the hospital (``--no-ompl`` skips): cost relative to the A* optimum.

Prints markdown tables and appends them to ``benchmarks/RESULTS.md``.

    python benchmarks/bench_planners.py [--pairs 20] [--repeat 5] [--no-ompl] [--no-scale]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import networkx as nx
import numpy as np
from results import append_results, markdown_table
from scipy.sparse import csgraph

from egomod.grid import GridSpec
from egomod.maps import OccupancyMap
from egomod.mod import MapOfDynamics
from egomod.paths import maps_dir
from flowplan import Costmap, plan
from flowplan.planners.astar import astar_cells, scipy_astar_cells

REPO = Path(__file__).resolve().parent.parent
WAREHOUSE = REPO / "data" / "nav2_maps" / "warehouse.yaml"  # shipped, data/README.md
SQRT2 = math.sqrt(2.0)

# Synthetic hospital circulation: up the central corridor into the day room, back down a
# service corridor into the lobby (one loop per side).
HOSPITAL_LOOPS = (
    [(13.0, 4.0), (13.0, 50.0), (1.2, 50.0), (1.2, 11.0), (13.0, 11.0)],
    [(13.0, 50.0), (24.8, 50.0), (24.8, 11.0), (13.0, 11.0)],
)


def synthetic_mod(grid, loops=HOSPITAL_LOOPS, *, per_m=60.0, seed=0) -> MapOfDynamics:
    """Detections of people walking along the polylines (heading = segment direction)."""
    rng = np.random.default_rng(seed)
    xs, ys, al = [], [], []
    for loop in loops:
        pts = np.asarray(loop, float)
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            n = int(np.hypot(*(b - a)) * per_m)
            t = rng.random(n)
            p = a + (b - a) * t[:, None] + rng.normal(0.0, 0.35, (n, 2))
            xs.append(p[:, 0])
            ys.append(p[:, 1])
            al.append(np.arctan2(b[1] - a[1], b[0] - a[0]) + rng.normal(0.0, 0.2, n))
    return MapOfDynamics.from_detections(np.concatenate(xs), np.concatenate(ys),
                                         np.concatenate(al), grid=grid,
                                         metadata={"source": "synthetic circulation"})


def octile(cm: Costmap):
    r = cm.grid.resolution

    def h(u, v):
        dx, dy = abs(u[0] - v[0]), abs(u[1] - v[1])
        return r * (max(dx, dy) + (SQRT2 - 1) * min(dx, dy))

    return h


def largest_component_cells(cm: Costmap) -> np.ndarray:
    labels = cm.components
    big = int(np.argmax(np.bincount(labels.ravel())[1:])) + 1
    return np.argwhere(labels == big)


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _mcp(cm: Costmap):
    """skimage's MCP_Geometric on the flow-free map (unit cost per metre, lethal = inf)."""
    from skimage.graph import MCP_Geometric

    costs = np.where(cm.lethal, np.inf, 1.0)
    return MCP_Geometric(costs, fully_connected=True)


def bench_queries(name: str, cm: Costmap, pairs: int, repeat: int, seed: int,
                  *, with_nx: bool = True):
    """Per-pair interleaved timings; returns (summary row, ratio dict)."""
    rng = np.random.default_rng(seed)
    cells = largest_component_cells(cm)
    flow_free = not cm.has_flow
    cm.graph  # noqa: B018 - built once for the references
    G = cm.to_networkx() if with_nx else None
    h = octile(cm)
    graph = cm.graph.to_scipy()
    mcp = _mcp(cm) if flow_free else None
    astar_cells(cm, tuple(cells[0]), tuple(cells[-1]))  # workspace + kernel, once
    cols = cm.shape[1]
    per = {k: [] for k in ("ours", "nx", "ref", "dij", "mcp")}
    settled, worst_nx, worst_ref, mcp_rel = [], 0.0, 0.0, []
    for _ in range(pairs):
        a, b = rng.choice(len(cells), 2, replace=False)
        s, t = tuple(int(v) for v in cells[a]), tuple(int(v) for v in cells[b])
        times = {k: [] for k in per}
        for _ in range(repeat):  # interleaved: one of each, then again
            dt, ours = _timed(lambda s=s, t=t: astar_cells(cm, s, t))
            times["ours"].append(dt)
            if G is not None:
                dt, path = _timed(lambda s=s, t=t: nx.astar_path(G, s, t, heuristic=h,
                                                                 weight="weight"))
                times["nx"].append(dt)
            dt, ref = _timed(lambda s=s, t=t: scipy_astar_cells(cm, s, t))
            times["ref"].append(dt)
            dt, _ = _timed(lambda s=s: csgraph.dijkstra(graph, directed=True,
                                                        indices=s[0] * cols + s[1]))
            times["dij"].append(dt)
            if mcp is not None:
                dt, (cum, _) = _timed(lambda s=s, t=t: mcp.find_costs([s], [t]))
                times["mcp"].append(dt)
        if G is not None:
            nx_cost = nx.path_weight(G, path, "weight")
            worst_nx = max(worst_nx, abs(ours.cost - nx_cost) / max(1.0, nx_cost))
        worst_ref = max(worst_ref, abs(ours.cost - ref.cost) / max(1.0, ref.cost))
        if mcp is not None:
            mcp_rel.append(float(cum[t]) * cm.grid.resolution / ours.cost - 1.0)
        settled.append(ours.expanded)
        for k in per:
            if times[k]:
                per[k].append(statistics.median(times[k]))
    assert worst_nx <= 1e-9 and worst_ref <= 1e-9, (name, worst_nx, worst_ref)
    ours = np.array(per["ours"])

    def ratio(k):
        return np.array(per[k]) / ours if per[k] else None

    def fmt(k):
        r = ratio(k)
        if r is None:
            return "—"
        return f"{np.median(r):.1f}× (min {r.min():.1f}×)"

    row = (name, f"{cm.shape[0]}×{cm.shape[1]}", pairs, f"{np.median(settled):.0f}",
           f"{1e3 * np.median(ours):.3f}", fmt("nx"), fmt("ref"), fmt("dij"),
           fmt("mcp") + (f", cost {100 * np.median(mcp_rel):+.2f} %" if mcp_rel else ""),
           f"{max(worst_nx, worst_ref):.0e}")
    return row


def corner_pair(cm: Costmap):
    cells = largest_component_cells(cm)
    ii, jj = cells[:, 0], cells[:, 1]
    a, b = int(np.argmin(ii + jj)), int(np.argmax(ii + jj))
    return (int(ii[a]), int(jj[a])), (int(ii[b]), int(jj[b]))


def warehouse_at(scale: int, *, half: bool = False):
    """The warehouse upsampled ``scale``× per axis (optionally its lower half only)."""
    m = OccupancyMap.load(WAREHOUSE)
    occ = np.repeat(np.repeat(m.occupied, scale, 0), scale, 1)
    unk = np.repeat(np.repeat(m.unknown, scale, 0), scale, 1)
    if half:
        occ, unk = occ[: occ.shape[0] // 2].copy(), unk[: unk.shape[0] // 2].copy()
    g = GridSpec(origin=m.grid.origin, resolution=m.grid.resolution / scale, shape=occ.shape)
    return occ, unk, g


def bench_scaling(repeat: int):
    rows, pts = [], []
    for label, scale, half in (("1×", 1, False), ("2×", 2, True), ("4×", 2, False)):
        occ, unk, g = warehouse_at(scale, half=half)
        t0 = time.perf_counter()
        cm = Costmap.build(occ, g, unknown=unk, inflation_radius=0.3)
        cm.edge_costs  # noqa: B018
        build = time.perf_counter() - t0
        s, t = corner_pair(cm)
        res = astar_cells(cm, s, t)
        ts = []
        for _ in range(repeat):
            dt, _ = _timed(lambda cm=cm, s=s, t=t: astar_cells(cm, s, t))
            ts.append(dt)
        t_ours = statistics.median(ts)
        note = ""
        if scale == 1:
            dt_ref, ref = _timed(lambda cm=cm, s=s, t=t: scipy_astar_cells(cm, s, t))
            dt_ref2, _ = _timed(lambda cm=cm, s=s, t=t: scipy_astar_cells(cm, s, t))
            assert abs(ref.cost - res.cost) <= 1e-9 * res.cost
            # ALT tables are built by themselves only up to LANDMARK_MAX_CELLS cells; a map
            # that answers many queries can build them once (Costmap.build_landmarks)
            t_lm = time.perf_counter()
            cm.build_landmarks()
            t_lm = time.perf_counter() - t_lm
            alt = astar_cells(cm, s, t)
            assert abs(alt.cost - res.cost) <= 1e-9 * res.cost
            t_alt = statistics.median(
                _timed(lambda cm=cm, s=s, t=t: astar_cells(cm, s, t))[0] for _ in range(repeat))
            note = (f"former scipy A* {1e3 * min(dt_ref, dt_ref2):.0f} ms, same cost; after "
                    f"build_landmarks() ({t_lm:.1f} s once): {1e3 * t_alt:.1f} ms, "
                    f"{alt.expanded} settled")
        pts.append((cm.grid.size, res.expanded, t_ours))
        rows.append((label, f"{cm.shape[0]}×{cm.shape[1]} @ {g.resolution:g} m",
                     f"{cm.grid.size / 1e6:.2f} M", f"{build:.2f}", f"{res.cost:.3f}",
                     res.expanded, f"{1e3 * t_ours:.1f}",
                     f"{1e9 * t_ours / res.expanded:.0f}", note))
        del cm
    (n0, e0, t0_), (n2, e2, t2_) = pts[0], pts[-1]
    exp_n = math.log(t2_ / t0_) / math.log(n2 / n0)
    exp_e = math.log(t2_ / t0_) / math.log(e2 / e0)
    head = ("map", "cells", "N", "build [s]", "cost [m]", "settled", "A* [ms]",
            "ns / settled", "note")
    title = (f"warehouse scaling, corner to corner, no MoD: time ∝ N^{exp_n:.2f}, "
             f"∝ settled^{exp_e:.2f} (1× → 4×)")
    return title, markdown_table(head, rows)


BUILD_PROBE = r"""
import resource, sys, time, tracemalloc
import numpy as np
sys.path.insert(0, sys.argv[1])
from bench_planners import warehouse_at
from egomod.mod import MapOfDynamics
from flowplan import Costmap
occ, unk, g = warehouse_at(2, half=True)
rows, cols = occ.shape
yy, xx = np.mgrid[0:rows, 0:cols]
flow = np.where((yy // 200) % 2 == 0, 5.0, 0.0) * (~occ)
ang = np.where((xx // 300) % 2 == 0, 0.0, np.pi)
valid = flow > 0
direction = np.stack([np.cos(ang), np.sin(ang)], -1) * valid[..., None]
entropy = np.where(valid, 0.2, 0.0)
del yy, xx, ang
mod = MapOfDynamics.from_maps(grid=g, flow=flow, direction=direction, entropy=entropy,
                              valid=valid, bins=8)
del flow, direction, entropy, valid
Costmap.from_occupancy(np.zeros((8, 8), bool), mod=None).edge_costs  # warm imports/kernels
tracemalloc.start()
t0 = time.perf_counter()
cm = Costmap.build(occ, g, unknown=unk, inflation_radius=0.3, mod=mod)
t1 = time.perf_counter()
cm.edge_costs
t2 = time.perf_counter()
_, tm_peak = tracemalloc.get_traced_memory()
tracemalloc.stop()
# VmHWM: this process's own peak (ru_maxrss would carry the parent's over the fork)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
with open("/proc/self/status") as fh:
    for line in fh:
        if line.startswith("VmHWM:"):
            peak = int(line.split()[1]) / 1024
print(rows * cols, f"{t1 - t0:.2f}", f"{t2 - t1:.2f}", f"{tm_peak / 2**20:.0f}", f"{peak:.0f}")
"""


def bench_build():
    out = subprocess.run([sys.executable, "-c", BUILD_PROBE, str(Path(__file__).parent)],
                         capture_output=True, text=True, check=True, cwd=REPO).stdout.split()
    n, t_build, t_ec, tm_peak, rss = out[-5:]
    head = ("map", "cells", "build [s]", "edge costs [s]", "total [s]",
            "build peak (tracemalloc) [MB]", "process peak RSS [MB]")
    rows = [("warehouse 2×, lower half, 0.015 m, synthetic MoD on its grid (derived maps), "
             "inflation 0.3 m, flow_inflation 0.3 m (20 cells)", n, t_build, t_ec,
             f"{float(t_build) + float(t_ec):.2f}", tm_peak, rss)]
    return ("flow costmap build at scale (a subprocess; the process peak includes the "
            "interpreter and the MoD)", markdown_table(head, rows))


def bench_cold_start(runs: int = 5):
    """Wall time of fresh ``flowplan plan`` processes, beside two references measured in the
    same loop: the interpreter importing numpy only, and importing ``flowplan.cli``."""
    cmd = [str(Path(sys.executable).parent / "flowplan"), "plan", "--start", "A", "--goal", "B"]
    if not Path(cmd[0]).exists():
        cmd = [sys.executable, "-m", "flowplan.cli", "plan", "--start", "A", "--goal", "B"]
    refs = {"numpy": [sys.executable, "-c", "import numpy"],
            "cli": [sys.executable, "-c", "import flowplan.cli"]}
    subprocess.run(cmd, check=True, capture_output=True, cwd=REPO)  # warm the file cache
    times: dict[str, list[float]] = {"plan": [], "numpy": [], "cli": []}
    for _ in range(runs):
        for key, c in (("plan", cmd), *refs.items()):
            times[key].append(_timed(lambda c=c: subprocess.run(c, check=True,
                                                                capture_output=True,
                                                                cwd=REPO))[0])

    def cell(key):
        t = times[key]
        return f"{statistics.median(t):.2f} (min {min(t):.2f}, max {max(t):.2f})"

    head = ("what", f"wall [s], median of {runs} (min, max)")
    rows = [("`flowplan plan --start A --goal B` (office), target < 1 s", cell("plan")),
            ("`python -c \"import flowplan.cli\"`", cell("cli")),
            ("`python -c \"import numpy\"` (the interpreter's floor)", cell("numpy"))]
    return "cold start of the CLI (fresh processes, interleaved)", markdown_table(head, rows)


def bench_ompl(cm: Costmap, budget: float, seed: int):
    rows = []
    for a, b in (("A", "B"), ("B", "A")):
        opt = plan(cm, a, b)
        for planner in ("rrtstar", "informed_rrtstar", "bitstar", "fmt"):
            try:
                res = plan(cm, a, b, planner=planner, time_budget=budget, seed=seed)
            except Exception as exc:  # a planner that finds nothing is a result too
                why = str(exc).rsplit("(", 1)[-1].rstrip(")")  # OMPL's status and hint
                rows.append((f"{a} → {b}", planner, "—", f"{opt.cost:.2f}", "—", "—",
                             f"{type(exc).__name__}: {why}"))
                continue
            rel = res.cost / opt.cost
            rows.append((f"{a} → {b}", planner, f"{res.cost:.2f}", f"{opt.cost:.2f}",
                         f"{rel:.3f}×", f"{res.planning_time_s:.2f}",
                         f"{res.info['cost_evaluations']} cost evals" + _batches(res)))
    head = ("route", "planner", "cost", "A* optimum", "cost / A*", "time [s]", "note")
    return (f"OMPL planners on the hospital, {budget:g} s budget, seed {seed} (one run each)",
            markdown_table(head, rows))


def _batches(res) -> str:
    """FMT*'s batches (samples, and how those without a path ended) for the note column."""
    batches = res.info.get("fmt_batches")
    if not batches:
        return ""
    return "; batches " + ", ".join(
        f"{b['samples']}{'' if b['cost'] is not None else ' (' + b['status'] + ')'}"
        for b in batches)


def hospital_costmap():
    site = maps_dir() / "hospital"
    for name in ("mod.npz", "mod_mean.npz"):
        if (site / name).is_file():
            return Costmap.from_map(site, mod=site / name), f"maps/hospital/{name}"
    base = Costmap.from_map(site)
    return Costmap.from_map(site, mod=synthetic_mod(base.grid)), "synthetic circulation"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--pairs", type=int, default=20, help="random pairs per map")
    p.add_argument("--repeat", type=int, default=5, help="interleaved repeats per pair")
    p.add_argument("--warehouse-pairs", type=int, default=20,
                   help="random pairs on the warehouse (networkx there takes seconds each)")
    p.add_argument("--ompl-budget", type=float, default=2.0, help="OMPL time budget [s]")
    p.add_argument("--seed", type=int, default=1, help="pair and OMPL seed")
    p.add_argument("--no-ompl", action="store_true", help="skip the OMPL part")
    p.add_argument("--no-append", action="store_true", help="print only (no RESULTS.md)")
    p.add_argument("--no-scale", action="store_true",
                   help="skip the scaling, build-at-scale and cold-start parts")
    args = p.parse_args()
    early = [] if args.no_scale else [bench_build(), bench_cold_start()]
    office = maps_dir() / "office"
    hosp, hosp_mod = hospital_costmap()
    rows = [
        bench_queries("office, no MoD", Costmap.from_map(office), args.pairs, args.repeat,
                      args.seed),
        bench_queries("office, maps/office/mod.npz",
                      Costmap.from_map(office, mod=office / "mod.npz"), args.pairs,
                      args.repeat, args.seed),
        bench_queries(f"hospital, {hosp_mod}", hosp, args.pairs, args.repeat, args.seed),
        bench_queries("nav2 warehouse, no MoD", Costmap.from_map(WAREHOUSE),
                      args.warehouse_pairs, max(1, args.repeat // 2), args.seed),
    ]
    head = ("map", "cells", "pairs", "settled (median)", "A* [ms] (median)",
            "networkx.astar_path / A*", "former scipy A* / A*", "whole-map dijkstra / A*",
            "MCP_Geometric / A* (flow-free)", "max rel. cost diff")
    sections = [(f"random pairs, interleaved, {args.repeat} repeats each (warehouse "
                 f"{max(1, args.repeat // 2)}); ratios are per-pair medians, then the median "
                 "(and min) over pairs", markdown_table(head, rows))]
    if not args.no_scale:
        sections.append(bench_scaling(args.repeat))
        sections.extend(early)
    if not args.no_ompl:
        sections.append(bench_ompl(hosp, args.ompl_budget, args.seed))
    from egomod.io import git_sha

    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    body = (f"git {git_sha() or '-'}; load average {load} (1/5/15 min, 2 cores) when the run "
            "ended, so other jobs may have shared the machine: compare ratios within a run."
            "\n\n" + "\n\n".join(f"**{t}**\n\n{tab}" for t, tab in sections))
    print(body)
    if not args.no_append:
            append_results("flowplan planners (bench_planners.py)", body)


if __name__ == "__main__":
    main()
