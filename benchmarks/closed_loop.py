"""Closed loop: does driving with the flow give fewer close encounters, and at what time cost?

Every episode (:func:`flowplan.closedloop.run_episode`) drives one errand through the crowd
of one held-out scene with every MoD source on the same seed (the crowd without the robot is
simulated once per scene and seed and shared: it gives the ground-truth MoD and the
disturbance baseline). Held-out scenes: drawn from each site's flow template with family seed
``--family-seed`` (default 7) — never simulated for training (the shipped checkpoints were
trained on the seed-0 families, the shipped Mean-MoDs ``maps/<site>/mod_mean.npz`` pool the
seed-1000 family); they are generated here, so ``data/`` is not needed.

Errands: the office A → B and B → A; six in the hospital (A ↔ B, entrance ↔ day_room,
reception → ward_4, service_west → service_east). Results go to
``benchmarks/results/closed_loop/`` (``closed_loop.md``, ``episodes.csv``, ``closed_loop.json``
with the command and git SHA, ``tradeoff.png``): per source the mean of each metric with its
95 % confidence interval (normal approximation, 1.96·s/√n) and the paired difference to
``none`` on the same (scene, errand, seed).

    python benchmarks/closed_loop.py --office-scenes 41 --hospital-scenes 3 --workers 2
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ERRANDS = {
    "office": [("A", "B"), ("B", "A")],
    "hospital": [("A", "B"), ("B", "A"), ("entrance", "day_room"), ("day_room", "entrance"),
                 ("reception", "ward_4"), ("service_west", "service_east")],
}
MAX_TIME = {"office": 120.0, "hospital": 180.0}
METRICS = ("encounters_0_5m", "encounter_time_0_5m_s", "encounters_1_0m",
           "encounter_time_1_0m_s", "time_to_goal_s", "path_length_m", "against_flow_m",
           "against_flow_s", "disturbance_speed_loss_mps", "disturbance_deviation_m",
           "collisions")
OUT = Path(__file__).resolve().parent / "results" / "closed_loop"


def _init(parent: int) -> None:
    from egomod.sim.dataset import _worker_init

    _worker_init(parent)  # end with the parent, kill -9 included
    import torch

    torch.set_num_threads(1)  # one core per worker: the workers are the parallelism


def _job(site_name: str, scene_name: str, text: str, errand, seed: int, sources, replan_s,
         weights=None):
    from egomod.maps import Site
    from flowplan.closedloop import Errand, reference_run, run_episode, scene_from_text

    site = Site.load(site_name)
    scene = scene_from_text(site, scene_name, text)
    max_time = MAX_TIME[site_name]
    t = time.perf_counter()
    ref = reference_run(scene, site.geometry, seed=seed, max_time_s=max_time)
    rows = [{"source_wall_s": time.perf_counter() - t, "mod_source": "(reference)"}]
    for src in sources:
        r = run_episode(site, scene, Errand(*errand), src, seed=seed, max_time_s=max_time,
                        replan_s=replan_s, reference=ref, weights=weights)
        rows.append({**r.summary, "errand": f"{errand[0]}->{errand[1]}",
                     "source_wall_s": r.wall_s})
    return rows


def _ci(x) -> tuple[float, float, int]:
    x = np.asarray([v for v in x if v is not None and math.isfinite(v)], dtype=np.float64)
    if len(x) == 0:
        return math.nan, math.nan, 0
    half = 1.96 * x.std(ddof=1) / math.sqrt(len(x)) if len(x) > 1 else math.nan
    return float(x.mean()), float(half), len(x)


def summarise(rows: list[dict], sources) -> dict:
    """Per source: mean ± 95 % CI of every metric; paired differences to ``none``."""
    key = {(r["site"], r["scene"], r["errand"], r["seed"]): r
           for r in rows if r["mod_source"] == "none"}
    out = {}
    for src in sources:
        rs = [r for r in rows if r["mod_source"] == src]
        s = {"episodes": len(rs), "success_rate": float(np.mean([r["success"] for r in rs]))
             if rs else math.nan,
             "timeouts": sum(r["outcome"] == "timeout" for r in rs),
             "sim_errors": sum(r["outcome"] == "sim_error" for r in rs)}
        for m in METRICS:
            mean, half, n = _ci([r[m] for r in rs])
            s[m] = {"mean": mean, "ci95": half, "n": n}
        paired = {}
        for m in METRICS:
            d, base = [], []
            for r in rs:
                b = key.get((r["site"], r["scene"], r["errand"], r["seed"]))
                if b is None or r[m] is None or b[m] is None:
                    continue  # time to goal: both must have arrived
                d.append(r[m] - b[m])
                base.append(b[m])
            mean, half, n = _ci(d)
            bmean = float(np.mean(base)) if base else math.nan
            paired[m] = {"diff_mean": mean, "diff_ci95": half, "n": n,
                         "relative": mean / bmean if bmean else math.nan}
        s["paired_vs_none"] = paired
        out[src] = s
    return out


def _fmt(v: dict) -> str:
    return f"{v['mean']:.2f} ± {v['ci95']:.2f}" if math.isfinite(v["mean"]) else "–"


def markdown(summary: dict, meta: dict) -> str:
    lines = [
        "# Closed loop: the robot drives its route through the simulated crowd",
        "",
        f"Command: `{meta['command']}`  ",
        f"git SHA {meta['git_sha']}, {meta['episodes']} episodes "
        f"({meta['episodes_per_source']} per source), wall {meta['wall_s']:.0f} s with "
        f"{meta['workers']} workers on a 2-core machine shared with other jobs.",
        "",
        f"Scenes: {meta['scenes']}. Seeds: scene k runs with seed k.",
        "",
        "Flow-layer weights of every MoD source: "
        + (", ".join(f"{k} {v:g}" for k, v in meta["weights"].items())
           if "weights" in meta else "PREDICTION_WEIGHTS (not recorded)") + ".",
        "",
        "Means ± 95 % CI (1.96·s/√n) over all episodes; time to goal over the successful "
        "ones.",
        "",
        "| source | success (timeouts, sim errors) | encounters < 0.5 m | time < 0.5 m [s] "
        "| encounters < 1.0 m "
        "| time to goal [s] | path [m] | against flow [m] | speed loss [m/s] "
        "| deviation [m] | collisions |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for src, s in summary.items():
        lines.append(
            f"| {src} | {s['success_rate']:.2f} ({s['timeouts']}, {s['sim_errors']}) | "
            f"{_fmt(s['encounters_0_5m'])} | "
            f"{_fmt(s['encounter_time_0_5m_s'])} | {_fmt(s['encounters_1_0m'])} | "
            f"{_fmt(s['time_to_goal_s'])} | {_fmt(s['path_length_m'])} | "
            f"{_fmt(s['against_flow_m'])} | {_fmt(s['disturbance_speed_loss_mps'])} | "
            f"{_fmt(s['disturbance_deviation_m'])} | {_fmt(s['collisions'])} |")
    lines += ["", "Paired with `none` on the same (scene, errand, seed): mean difference ± 95 % "
              "CI (relative to none's mean).", "",
              "| source | Δ encounters < 0.5 m | Δ time < 0.5 m [s] | Δ time to goal [s] "
              "| Δ against flow [m] |", "|---|---|---|---|---|"]
    for src, s in summary.items():
        if src == "none":
            continue
        p = s["paired_vs_none"]

        def cell(m, p=p):
            v = p[m]
            return (f"{v['diff_mean']:+.2f} ± {v['diff_ci95']:.2f} ({100 * v['relative']:+.0f} %)"
                    if math.isfinite(v["diff_mean"]) else "–")

        lines.append(f"| {src} | {cell('encounters_0_5m')} | {cell('encounter_time_0_5m_s')} | "
                     f"{cell('time_to_goal_s')} | {cell('against_flow_m')} |")
    t = meta.get("targets", {})
    if t:
        lines += ["", "Targets:", ""] + [f"- {k}: {v}" for k, v in t.items()]
    return "\n".join(lines) + "\n"


def targets(summary: dict) -> dict:
    out = {}
    gt = summary.get("ground-truth")
    if gt is not None:
        red = -gt["paired_vs_none"]["encounters_0_5m"]["relative"]
        slow = gt["paired_vs_none"]["time_to_goal_s"]["relative"]
        out["ground-truth: >= 30 % fewer < 0.5 m encounters at <= 15 % longer time"] = (
            f"{100 * red:.0f} % fewer, {100 * slow:+.0f} % time → "
            f"{'MET' if red >= 0.30 and slow <= 0.15 else 'NOT MET'}")
        er = summary.get("egomod-replan")
        if er is not None:
            red_e = -er["paired_vs_none"]["encounters_0_5m"]["relative"]
            out["egomod-replan: >= half the ground-truth reduction"] = (
                f"{100 * red_e:.0f} % vs half of {100 * red:.0f} % → "
                f"{'MET' if red > 0 and red_e >= red / 2 else 'NOT MET'}")
    return out


def plot(summary: dict, path: Path) -> None:
    """Left: means per source; right: the paired differences to ``none`` (the comparison)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.5))
    for k, (src, s) in enumerate(summary.items()):
        c = f"C{k}"
        x, y = s["time_to_goal_s"], s["encounters_0_5m"]
        ax.errorbar(x["mean"], y["mean"], xerr=x["ci95"], yerr=y["ci95"], fmt="o", capsize=3,
                    label=src, color=c)
        p = s["paired_vs_none"]
        dx, dy = p["time_to_goal_s"], p["encounters_0_5m"]
        if src != "none":
            bx.errorbar(dx["diff_mean"], dy["diff_mean"], xerr=dx["diff_ci95"],
                        yerr=dy["diff_ci95"], fmt="o", capsize=3, label=src, color=c)
    ax.set_xlabel("time to goal [s] (mean ± 95 % CI)")
    ax.set_ylabel("people within 0.5 m per episode (mean ± 95 % CI)")
    ax.set_title("per source")
    bx.axhline(0, color="0.5", lw=0.8)
    bx.axvline(0, color="0.5", lw=0.8)
    bx.set_xlabel("Δ time to goal vs none [s] (paired, ± 95 % CI)")
    bx.set_ylabel("Δ people within 0.5 m vs none (paired, ± 95 % CI)")
    bx.set_title("paired with none on the same episodes")
    for a in (ax, bx):
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle("Closed loop: close encounters vs time to goal")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110)
    plt.close(fig)
    from egomod.io import atomic_write

    with atomic_write(path) as fh:
        fh.write(buf.getvalue())


def _read_rows(path: Path) -> list[dict]:
    """``episodes.csv`` back as typed rows."""
    rows = []
    with path.open() as fh:
        for r in csv.DictReader(fh):
            t = dict(r)
            t["seed"] = int(t["seed"])
            t["success"] = t["success"] == "True"
            for m in (*METRICS, "min_gap_m", "collision_time_s", "source_wall_s"):
                t[m] = float(t[m]) if t.get(m) not in (None, "") else None
            rows.append(t)
    return rows


def _write(out: Path, rows: list[dict], sources, meta: dict) -> dict:
    """Summaries (all, and per site), targets, JSON, markdown and PNG from the episode rows."""
    from egomod.io import atomic_write

    summary = summarise(rows, sources)
    per_site = {site: summarise([r for r in rows if r["site"] == site], sources)
                for site in sorted({r["site"] for r in rows})}
    meta["targets"] = targets(summary)
    meta["targets_per_site"] = {site: targets(s) for site, s in per_site.items()}
    with atomic_write(out / "closed_loop.json", "w") as fh:
        json.dump({"meta": meta, "summary": summary, "per_site": per_site}, fh, indent=1,
                  default=float)
    text = markdown(summary, meta)
    for site, s in per_site.items():
        n = s["none"]["episodes"]
        text += f"\n## {site} only ({n} episodes per source)\n\n" + markdown(
            s, {**meta, "targets": meta["targets_per_site"][site]}).split("\n\n", 3)[-1]
    with atomic_write(out / "closed_loop.md", "w") as fh:
        fh.write(text)
    plot(summary, out / "tradeoff.png")
    return summary


def _rewrite(out: Path) -> int:
    doc = json.loads((out / "closed_loop.json").read_text())
    rows = _read_rows(out / "episodes.csv")
    _write(out, rows, list(doc["summary"]), doc["meta"])
    print((out / "closed_loop.md").read_text())
    return 0


def main(argv=None) -> int:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from egomod.io import atomic_write, git_sha
    from egomod.maps import Site
    from egomod.sim.families import generate_family, load_flow_template
    from flowplan.closedloop import DEFAULT_REPLAN_S, MOD_SOURCES

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--office-scenes", type=int, default=41)
    p.add_argument("--hospital-scenes", type=int, default=3)
    p.add_argument("--family-seed", type=int, default=7)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--replan", type=float, default=DEFAULT_REPLAN_S)
    p.add_argument("--sources", nargs="+", default=list(MOD_SOURCES), choices=MOD_SOURCES)
    p.add_argument("--w-flow", type=float, default=None, metavar="W",
                   help="the flow layer's w_flow for every MoD source (default: "
                        "PREDICTION_WEIGHTS', 0.25): the weight study")
    p.add_argument("--w-up", type=float, default=None, metavar="W",
                   help="the flow layer's w_up (default: PREDICTION_WEIGHTS', 4.0)")
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--replot", action="store_true",
                   help="only redraw the PNG from <out>/closed_loop.json")
    args = p.parse_args(argv)
    if args.replot:
        return _rewrite(args.out)
    sources = list(dict.fromkeys(["none", *args.sources]))
    from dataclasses import replace

    from flowplan.costmap import PREDICTION_WEIGHTS

    changes = {k: v for k, v in (("w_flow", args.w_flow), ("w_up", args.w_up)) if v is not None}
    weights = replace(PREDICTION_WEIGHTS, **changes)  # validated by CostWeights
    jobs = []
    scenes_note = []
    for site_name, n in (("office", args.office_scenes), ("hospital", args.hospital_scenes)):
        if n <= 0:
            continue
        site = Site.load(site_name)
        fam = generate_family(load_flow_template(site.directory), count=n, seed=args.family_seed)
        scenes_note.append(f"{site_name}: {n} scenes of the family (seed {args.family_seed}) "
                           f"{fam[0].name} … {fam[-1].name}, errands "
                           + ", ".join(f"{a}→{b}" for a, b in ERRANDS[site_name]))
        for k, g in enumerate(fam):
            for errand in ERRANDS[site_name]:
                jobs.append((site_name, g.name, g.text, errand, k, sources, args.replan,
                             weights))
    t0 = time.perf_counter()
    rows: list[dict] = []
    pool = ProcessPoolExecutor(max_workers=args.workers, initializer=_init,
                               initargs=(os.getpid(),),
                               mp_context=multiprocessing.get_context("spawn"))
    try:
        futs = [pool.submit(_job, *j) for j in jobs]
        for k, f in enumerate(as_completed(futs)):
            rows.extend(f.result())
            print(f"\r{k + 1}/{len(jobs)} jobs, {time.perf_counter() - t0:.0f} s", end="",
                  file=sys.stderr, flush=True)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    print(file=sys.stderr)
    wall = time.perf_counter() - t0
    walls = {}
    for r in rows:
        walls.setdefault(r["mod_source"], []).append(r["source_wall_s"])
    rows = [r for r in rows if r["mod_source"] != "(reference)"]
    rows.sort(key=lambda r: (r["site"], r["scene"], r["errand"], r["seed"],
                             sources.index(r["mod_source"])))
    meta = {
        "command": "python benchmarks/closed_loop.py " + " ".join(argv or sys.argv[1:]),
        "git_sha": git_sha(),
        "episodes": len(rows),
        "episodes_per_source": len(rows) // len(sources),
        "workers": args.workers,
        "wall_s": wall,
        "cpu_s_per_episode": {k: float(np.mean(v)) for k, v in walls.items()},
        "scenes": "; ".join(scenes_note),
        "replan_s": args.replan,
        "weights": {"w_flow": weights.w_flow, "w_up": weights.w_up, "w_ent": weights.w_ent,
                    "kappa_full": weights.kappa_full, "kappa_zero": weights.kappa_zero},
        "max_time_s": MAX_TIME,
    }
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    cols = ["site", "scene", "errand", "seed", "mod_source", "success", "outcome", "sim_error",
            *METRICS, "min_gap_m", "replans", "predictions", "collision_time_s",
            "source_wall_s"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    with atomic_write(out / "episodes.csv", "w") as fh:
        fh.write(buf.getvalue())
    _write(out, rows, sources, meta)
    print((out / "closed_loop.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
