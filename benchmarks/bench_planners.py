"""Benchmark: flowplan's grid A* and OMPL planners against references, side by side.

1. **Hospital with a MoD** (``maps/hospital/mod.npz`` if shipped, else a synthetic
   circulation): our A* vs ``networkx.astar_path`` on the same graph
   (``Costmap.to_networkx()``, same octile heuristic), and vs a pure-Python ``heapq`` A*
   (flat arrays, lazy deletion; the design alternative, kept here as the reference). Costs must
   agree to 1e-9; target: ≥ 20× networkx.
2. **nav2 warehouse** (``data/nav2_maps/warehouse.yaml``, 1674 × 1006 cells at 0.03 m,
   robot radius 0.3 m): corner to corner of the largest free component. Target: A* ≤ 1 s
   median. ``scipy.sparse.csgraph.dijkstra`` from the start (whole map, compiled) is the
   reference.
3. **OMPL planners** on the hospital under a 2 s budget: cost relative to the A* optimum
   (signed: negative = cheaper than the 8-connected grid, the continuous advantage).

Times are medians. Prints a markdown table and appends it to ``benchmarks/RESULTS.md``.

    python benchmarks/bench_planners.py [--repeat 7] [--ompl-budget 2.0] [--no-ompl]
"""

from __future__ import annotations

import argparse
import heapq
import math
import time
from pathlib import Path

import networkx as nx
import numpy as np
from results import append_results, markdown_table, median_time
from scipy.sparse import csgraph

from egomod.mod import MapOfDynamics
from egomod.paths import maps_dir
from flowplan import Costmap, plan
from flowplan.costmap import MOVE_DI, MOVE_DJ
from flowplan.planners.astar import astar_cells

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


def heapq_astar(cm: Costmap, start, goal):
    """The pure-Python reference: heapq of (f, idx), flat lists, lazy deletion."""
    rows, cols = cm.shape
    w = cols + 2  # padded: moves never leave the array
    ec = np.full((rows + 2, w, 8), math.inf)
    ec[1:-1, 1:-1] = cm.edge_costs
    ecm = memoryview(ec.ravel())
    offs = [int(MOVE_DI[k]) * w + int(MOVE_DJ[k]) for k in range(8)]
    gi, gj = goal[0] + 1, goal[1] + 1
    di = np.abs(np.arange(rows + 2) - gi)[:, None]
    dj = np.abs(np.arange(w) - gj)[None, :]
    h = (cm.grid.resolution * (np.maximum(di, dj) + (SQRT2 - 1) * np.minimum(di, dj))).ravel()
    h = h.tolist()
    n = (rows + 2) * w
    s = (start[0] + 1) * w + start[1] + 1
    t = gi * w + gj
    g = [math.inf] * n
    closed = bytearray(n)
    g[s] = 0.0
    heap = [(h[s], s)]
    pop, push, inf = heapq.heappop, heapq.heappush, math.inf
    moves = list(enumerate(offs))
    expanded = 0
    while heap:
        _, u = pop(heap)
        if closed[u]:
            continue
        closed[u] = 1
        expanded += 1
        if u == t:
            return g[t], expanded
        gu, base = g[u], u * 8
        for k, o in moves:
            c = ecm[base + k]
            if c == inf:
                continue
            v = u + o
            if closed[v]:
                continue
            ng = gu + c
            if ng < g[v]:
                g[v] = ng
                push(heap, (ng + h[v], v))
    return math.inf, expanded


def octile(cm: Costmap):
    r = cm.grid.resolution

    def h(u, v):
        dx, dy = abs(u[0] - v[0]), abs(u[1] - v[1])
        return r * (max(dx, dy) + (SQRT2 - 1) * min(dx, dy))

    return h


def bench_hospital(repeat: int):
    site = maps_dir() / "hospital"
    mod_file = site / "mod.npz"
    base = Costmap.from_map(site)
    if mod_file.is_file():
        mod, mod_name = MapOfDynamics.load(mod_file), "maps/hospital/mod.npz"
    else:
        mod, mod_name = synthetic_mod(base.grid), "synthetic circulation"
    cm = Costmap.from_map(site, mod=mod)
    cm.graph  # noqa: B018 - built once, like the networkx graph below
    G = cm.to_networkx()
    h = octile(cm)
    pairs = [("A", "B"), ("B", "A"), ("entrance", "ward_8"), ("ward_3", "reception")]
    rows = []
    for a, b in pairs:
        s = plan(cm, a, b).start.cell
        t = plan(cm, a, b).goal.cell
        ours = astar_cells(cm, s, t)
        nx_path = nx.astar_path(G, s, t, heuristic=h, weight="weight")
        nx_cost = nx.path_weight(G, nx_path, "weight")
        hq_cost, hq_exp = heapq_astar(cm, s, t)
        assert abs(ours.cost - nx_cost) <= 1e-9 * max(1.0, nx_cost), (ours.cost, nx_cost)
        assert abs(ours.cost - hq_cost) <= 1e-9 * max(1.0, hq_cost), (ours.cost, hq_cost)
        t_ours = median_time(lambda s=s, t=t: astar_cells(cm, s, t), repeat=repeat)
        t_plan = median_time(lambda a=a, b=b: plan(cm, a, b), repeat=repeat)
        t_nx = median_time(lambda s=s, t=t: nx.astar_path(G, s, t, heuristic=h,
                                                          weight="weight"), repeat=repeat)
        t_hq = median_time(lambda s=s, t=t: heapq_astar(cm, s, t), repeat=max(3, repeat // 2))
        rows.append((f"{a} → {b}", f"{ours.cost:.3f}", f"{abs(ours.cost - nx_cost):.1e}",
                     ours.expanded, f"{t_ours * 1e3:.2f}", f"{t_plan * 1e3:.2f}",
                     f"{t_nx * 1e3:.1f}", f"{t_nx / t_ours:.0f}×", f"{t_hq * 1e3:.1f}",
                     f"{t_hq / t_ours:.1f}×"))
    head = ("route", "A* cost [m]", "|Δ nx|", "A* settled", "A* [ms]", "plan() [ms]",
            "networkx [ms]", "nx / A*", "heapq A* [ms]", "heapq / A*")
    title = (f"hospital {cm.shape[0]}×{cm.shape[1]} cells @ {cm.grid.resolution:g} m, "
             f"MoD: {mod_name}, default weights, inflation {cm.inflation_radius:g} m")
    return title, markdown_table(head, rows), cm


def bench_warehouse(repeat: int):
    t0 = time.perf_counter()
    cm = Costmap.from_map(WAREHOUSE)
    gr = cm.graph
    build = time.perf_counter() - t0
    labels = cm.components
    big = int(np.argmax(np.bincount(labels.ravel())[1:])) + 1
    ii, jj = np.nonzero(labels == big)
    a, b = int(np.argmin(ii + jj)), int(np.argmax(ii + jj))
    s, t = (int(ii[a]), int(jj[a])), (int(ii[b]), int(jj[b]))
    res = astar_cells(cm, s, t)
    t_astar = median_time(lambda: astar_cells(cm, s, t), repeat=repeat)
    cols = cm.shape[1]
    src = s[0] * cols + s[1]
    graph = gr.to_scipy()

    def full_dijkstra():
        return csgraph.dijkstra(graph, directed=True, indices=src)

    dist = full_dijkstra()
    t_dij = median_time(full_dijkstra, repeat=max(3, repeat // 2))
    d_goal = float(dist[t[0] * cols + t[1]])
    assert abs(d_goal - res.cost) <= 1e-9 * d_goal, (d_goal, res.cost)
    hq_cost, hq_exp = heapq_astar(cm, s, t)
    t_hq = median_time(lambda: heapq_astar(cm, s, t), repeat=1, warmup=0)
    assert abs(hq_cost - res.cost) <= 1e-9 * res.cost
    settled = int(np.isfinite(dist).sum())
    head = ("what", "time [s]", "cost [m]", "nodes settled", "note")
    rows = [
        ("flowplan A* (astar_cells)", f"{t_astar:.3f}", f"{res.cost:.3f}", res.expanded,
         f"{res.tries} limit tr{'y' if res.tries == 1 else 'ies'}"),
        ("scipy csgraph.dijkstra, whole map", f"{t_dij:.3f}", f"{d_goal:.3f}", settled,
         "compiled reference, no goal"),
        ("pure-Python heapq A*", f"{t_hq:.3f}", f"{hq_cost:.3f}", hq_exp, "one run"),
        ("costmap + CSR graph build (once)", f"{build:.3f}", "", gr.indices.size,
         "edges"),
    ]
    sx, sy = cm.center_of(s)
    gx, gy = cm.center_of(t)
    title = (f"nav2 warehouse {cm.shape[0]}×{cm.shape[1]} cells @ {cm.grid.resolution:g} m, "
             f"inflation {cm.inflation_radius:g} m, ({sx:.2f}, {sy:.2f}) → ({gx:.2f}, {gy:.2f})"
             f" m, no MoD")
    return title, markdown_table(head, rows)


def bench_ompl(cm: Costmap, budget: float, seed: int):
    rows = []
    for a, b in (("A", "B"), ("B", "A")):
        opt = plan(cm, a, b)
        for planner in ("rrtstar", "informed_rrtstar", "bitstar", "fmt"):
            try:
                res = plan(cm, a, b, planner=planner, time_budget=budget, seed=seed)
            except Exception as exc:  # a planner that finds nothing is a result too
                rows.append((f"{a} → {b}", planner, "—", f"{opt.cost:.2f}", "—", "—",
                             type(exc).__name__))
                continue
            rel = res.cost / opt.cost - 1.0
            rows.append((f"{a} → {b}", planner, f"{res.cost:.2f}", f"{opt.cost:.2f}",
                         f"{100 * rel:+.1f} %", f"{res.planning_time_s:.2f}",
                         f"{res.info['cost_evaluations']} cost evals"))
    head = ("route", "planner", "cost", "A* optimum", "vs A*", "time [s]", "note")
    return (f"OMPL planners on the hospital, {budget:g} s budget, seed {seed} (one run each)",
            markdown_table(head, rows))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeat", type=int, default=7, help="timing repeats (median)")
    p.add_argument("--ompl-budget", type=float, default=2.0, help="OMPL time budget [s]")
    p.add_argument("--seed", type=int, default=1, help="OMPL seed")
    p.add_argument("--no-ompl", action="store_true", help="skip the OMPL part")
    args = p.parse_args()
    sections = []
    title, table, cm = bench_hospital(args.repeat)
    sections.append((title, table))
    sections.append(bench_warehouse(args.repeat))
    if not args.no_ompl:
        sections.append(bench_ompl(cm, args.ompl_budget, args.seed))
    body = "\n\n".join(f"**{t}**\n\n{tab}" for t, tab in sections)
    print(body)
    append_results("flowplan planners (bench_planners.py)", body)


if __name__ == "__main__":
    main()
