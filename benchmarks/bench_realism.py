"""Do the simulated crowds look like real ones? Two long-run measures, simulated vs ETH/UCY.

For every hand-made scene of the office and the hospital, for a generated family of each site
and for the ETH/UCY recordings in ``data/ethucy``, prints the *zero-entropy share* and the
*perpendicular support* of the long-run MoD (definitions: :mod:`egomod.sim.realism`): every
scene, and the medians per source. Appends the medians (and each family's quartile scenes) to
``benchmarks/RESULTS.md`` and writes every scene's row to
``benchmarks/results/realism/scenes.csv``.

A simulated scene is run as the dataset runs it (same warm-up, same clip schedule), and its
long-run MoD is the sum of its clips' future histograms for the 20 s horizon: the hand-made
scenes with the paper's schedule (185 clips, 1.5 s apart), the families with theirs (60
clips, 3 s apart). ETH/UCY: the whole recording, each detection once. Motion cells: ≥ 10
detections; 0.3 m cells.

Target (the crowds issue): over the generated hospital family, median zero-entropy share
≤ 0.30 and median perpendicular support ≥ 0.50.

    python benchmarks/bench_realism.py                       # 200 hospital + 100 office
    python benchmarks/bench_realism.py --hospital 40 --office 20 --workers 2
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import append_results, markdown_table  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
ETHUCY = REPO / "data" / "ethucy"
CSV = Path(__file__).resolve().parent / "results" / "realism" / "scenes.csv"
HORIZON_S = 20.0


def scene_measures(site: str, name: str, text: str, clips: int, stride: float, seed: int):
    """Simulate one scene on the dataset's schedule and measure its long-run MoD."""
    import yaml

    from egomod.maps import Site
    from egomod.sim.crowd import simulate
    from egomod.sim.dataset import DatasetConfig
    from egomod.sim.detections import privileged_detections
    from egomod.sim.realism import measures, summed_window_mod
    from egomod.sim.scene import parse_scene

    s = Site.load(site)
    scene = parse_scene(yaml.safe_load(text), name=name, places=s.places, geometry=s.geometry)
    cfg = DatasetConfig(site=site, clips_per_scene=clips, clip_stride_s=stride)
    duration = (clips - 1) * stride + cfg.clip_duration_s + HORIZON_S + 0.5  # as the dataset
    t0 = time.perf_counter()
    tr = simulate(scene, s.geometry, duration_s=duration, seed=seed)
    det = privileged_detections(tr.data)
    ends = tr.data[0, 0] + np.arange(clips) * stride + cfg.clip_duration_s
    mod = summed_window_mod(det, ends, HORIZON_S, grid=s.occupancy.grid)
    out = measures(mod)
    out.update(people=scene.n_agents, stalled=tr.stats["stalled_share"],
               seconds=time.perf_counter() - t0)
    return name, out


def ethucy_measures() -> list[tuple[str, dict]]:
    from egomod.grid import GridSpec
    from egomod.mod import MapOfDynamics, read_trajectories
    from egomod.sim.realism import measures

    rows = []
    for path in sorted(ETHUCY.glob("*.txt")):
        tr = read_trajectories(path)
        grid = GridSpec.from_bounds(tr[:, 2].min() - 0.5, tr[:, 3].min() - 0.5,
                                    tr[:, 2].max() + 0.5, tr[:, 3].max() + 0.5, 0.3)
        rows.append((path.stem, measures(MapOfDynamics.from_trajectories(tr, grid=grid))))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hospital", type=int, default=200, help="hospital family size")
    ap.add_argument("--office", type=int, default=100, help="office family size")
    ap.add_argument("--seed", type=int, default=0, help="family seed and simulation seed")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--no-append", action="store_true", help="print only")
    args = ap.parse_args()

    from egomod.sim.families import generate_family, load_flow_template
    from egomod.sim.scene import list_scenes

    jobs: dict[str, list] = {}
    for site, count in (("hospital", args.hospital), ("office", args.office)):
        hand = [(site, p.stem, p.read_text(), 185, 1.5, args.seed) for p in list_scenes(site)]
        fam = generate_family(load_flow_template(site), count=count, seed=args.seed)
        jobs[f"{site}, hand-made scenes"] = hand
        jobs[f"{site}, family of {count} (seed {args.seed})"] = [
            (site, s.name, s.text, 60, 3.0, args.seed) for s in fam]
    t0 = time.perf_counter()
    results: dict[str, list] = {}
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = {k: [pool.submit(scene_measures, *j) for j in v] for k, v in jobs.items()}
        for k, fs in futures.items():
            results[k] = [f.result() for f in fs]
    results["ETH/UCY (whole recordings)"] = ethucy_measures()
    wall = time.perf_counter() - t0

    summary, sections, full, csv_rows = [], [], [], []
    for source, rows in results.items():
        ze = [r["zero_entropy_share"] for _, r in rows]
        ps = [r["perpendicular_support"] for _, r in rows]
        summary.append((source, len(rows), f"{statistics.median(ze):.2f}",
                        f"{min(ze):.2f}–{max(ze):.2f}", f"{statistics.median(ps):.2f}",
                        f"{min(ps):.2f}–{max(ps):.2f}"))
        detail = [(name, r["motion_cells"], f"{r['zero_entropy_share']:.2f}",
                   f"{r['perpendicular_support']:.2f}", r.get("people", "—"),
                   f"{r['stalled']:.3f}" if "stalled" in r else "—")
                  for name, r in rows]
        header = ["scene", "motion cells", "zero-entropy share", "perpendicular support",
                  "people", "stalled share"]
        full.append(f"**{source}**\n\n" + markdown_table(header, detail))
        csv_rows += [(source, *d) for d in detail]
        if len(detail) > 30:  # a family: its quartiles, not 200 lines
            order = np.argsort([float(d[2]) for d in detail])
            detail = [detail[i] for i in order[[0, len(order) // 4, len(order) // 2,
                                                3 * len(order) // 4, len(order) - 1]]]
            source += " (min, quartiles, max of zero-entropy share)"
        sections.append(f"**{source}**\n\n" + markdown_table(header, detail))
    fam = next(v for k, v in results.items() if k.startswith("hospital, family"))
    ze_h = statistics.median(r["zero_entropy_share"] for _, r in fam)
    ps_h = statistics.median(r["perpendicular_support"] for _, r in fam)
    verdict = (f"Target over the hospital family: median zero-entropy share {ze_h:.2f} (≤ 0.30: "
               f"{'met' if ze_h <= 0.30 else 'MISSED'}), median perpendicular support "
               f"{ps_h:.2f} (≥ 0.50: {'met' if ps_h >= 0.50 else 'MISSED'}).")
    head = (markdown_table(["source", "scenes", "zero-entropy share (median)", "range",
                            "perpendicular support (median)", "range"], summary)
            + f"\n\n{verdict} Motion cells ≥ 10 detections, 0.3 m cells, 20 s horizon; "
            f"{wall:.0f} s on {args.workers} workers.")
    print("\n\n".join(full) + "\n\n" + head)
    if not args.no_append:
        import csv

        from egomod.io import atomic_write

        CSV.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(CSV, "w") as fh:
            w = csv.writer(fh)
            w.writerow(["source", "scene", "motion_cells", "zero_entropy_share",
                        "perpendicular_support", "people", "stalled_share"])
            w.writerows(csv_rows)
        append_results("Crowd realism vs ETH/UCY (bench_realism.py)",
                       head + "\n\nEvery scene: `benchmarks/results/realism/scenes.csv`.\n\n"
                       + "\n\n".join(sections))
    return 0


if __name__ == "__main__":
    sys.exit(main())
