"""Benchmark: EgoMoD inference latency, training throughput and memory (CPU).

* inference latency per clip = frozen encoder (flowstats) + network (cpu preset), batch 1,
  median over real clips of a dataset (target ≤ 100 ms; the paper reports < 200 ms on its
  GPU for V-JEPA 2);
* the paper preset's network alone on random 48×48×1408 tokens (CPU; for scale);
* training throughput (samples/s) of the cpu preset on the site's grid and the peak resident
  memory of this process;
* ``--train-run RUN_DIR``: the wall time of a finished ``egomod train`` run (sum of its epochs).

    python benchmarks/bench_model.py --data data/hospital [--clips 50] [--train-run runs/h10]
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import numpy as np
import torch
from results import append_results, markdown_table, median_time

from egomod.encoders import make_encoder
from egomod.losses import egomod_loss
from egomod.model import EgoMoD, ModelConfig, count_parameters
from egomod.sim.dataset import Dataset


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=Path("data/hospital"))
    p.add_argument("--clips", type=int, default=50)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--train-steps", type=int, default=30)
    p.add_argument("--train-run", type=Path, default=None)
    p.add_argument("--no-paper", action="store_true", help="skip the paper-preset forward")
    p.add_argument("--no-append", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(args.threads)

    ds = Dataset(args.data)
    grid = ds.grid()
    scene = ds.scenes[0]
    sh = ds.load_shard(scene, ["frames", "poses"])
    clips, poses = sh["frames"][: args.clips], sh["poses"][: args.clips].astype(np.float32)
    enc = make_encoder("flowstats")
    model = EgoMoD(ModelConfig.preset("cpu", grid=grid, token_grid=enc.grid,
                                      token_dim=enc.dim)).eval()
    t_enc, t_net, t_all = [], [], []
    with torch.no_grad():
        for clip, pose in zip(clips, poses, strict=True):
            t0 = time.perf_counter()
            tok = enc.encode(clip)
            t1 = time.perf_counter()
            model(torch.from_numpy(tok[None]), torch.from_numpy(pose[None]))
            t2 = time.perf_counter()
            t_enc.append(t1 - t0)
            t_net.append(t2 - t1)
            t_all.append(t2 - t0)
    rows = [
        ["encoder (flowstats)", f"{1e3 * np.median(t_enc):.1f}"],
        ["network (cpu preset)", f"{1e3 * np.median(t_net):.1f}"],
        ["encoder + network", f"{1e3 * np.median(t_all):.1f}"],
    ]
    if not args.no_paper:
        paper = EgoMoD(ModelConfig.preset("paper", grid=grid)).eval()
        tok = torch.randn(1, 2304, 1408)
        pose = torch.from_numpy(poses[:1])
        with torch.no_grad():
            t = median_time(lambda: paper(tok, pose), repeat=3, warmup=1)
        rows.append([f"network (paper preset, {count_parameters(paper):,} params, CPU)",
                     f"{1e3 * t:.0f}"])
    lat = markdown_table(["per clip, batch 1", "median [ms]"], rows)

    # training throughput on the site grid, synthetic targets of the right shape
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=1e-4)
    h, w = grid.shape
    g = torch.Generator().manual_seed(0)
    tokens = torch.randn(8, enc.grid ** 2, enc.dim, generator=g)
    target = {"flow": torch.rand(8, h, w, generator=g), "entropy": torch.rand(8, h, w, generator=g),
              "direction": torch.rand(8, 2, h, w, generator=g) * 2 - 1,
              "valid": torch.rand(8, h, w, generator=g) > 0.9}
    pose8 = torch.from_numpy(np.repeat(poses[:1], 8, 0))

    def step():
        loss, _ = egomod_loss(model(tokens, pose8), target)
        opt.zero_grad()
        loss.backward()
        opt.step()

    t_step = median_time(step, repeat=args.train_steps, warmup=2)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    train_rows = [["cpu preset, batch 8", f"{grid.rows}x{grid.cols}", f"{1e3 * t_step:.0f}",
                   f"{8 / t_step:.1f}", f"{peak_mb:.0f}"]]
    tr = markdown_table(["training", "map", "median step [ms]", "samples/s",
                         "peak RSS of this process [MB]"], train_rows)
    body = (f"dataset `{args.data}` ({ds.manifest['site']}, clips of scene {scene}, "
            f"{clips.shape[2]}x{clips.shape[3]} px), torch threads {args.threads}\n\n{lat}\n\n{tr}")
    if args.train_run is not None:
        hist = json.loads((args.train_run / "metrics.json").read_text())
        secs = sum(r["seconds"] for r in hist)
        body += (f"\n\nfull training run `{args.train_run}`: {len(hist)} epochs, "
                 f"{secs / 60:.1f} min of epoch time (target ≤ 30 min), final val loss "
                 f"{hist[-1]['val_loss']:.4f}")
    print(body)
    if not args.no_append:
        append_results("EgoMoD model (bench_model.py)", body)


if __name__ == "__main__":
    main()
