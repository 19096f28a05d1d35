"""Which encoders' tokens know the world-frame direction the people in view walked?

For a family dataset (``egomod simulate --family``), the truth of each clip is the mean world
velocity of the walkers the camera saw (re-simulated: :func:`egomod.probe.visible_motion`); a
ridge probe from each encoder's tokens (two feature sets: the flattened grid plus its sum over
tokens, and the sum alone) is fitted on train scenes, tuned on the val scenes and scored on
the test scenes (sign accuracy north–south and east–west; :mod:`egomod.probe`).
Prints a table and appends it to ``benchmarks/RESULTS.md``.

Target (the EgoMoD-reads-the-clip issue): sign accuracy ≥ 0.85 for ``egoflow`` and
``detections``.

    python benchmarks/probe_encoders.py --data data/hospital_family --train-scenes 40
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import append_results, markdown_table  # noqa: E402


def _truth(args):
    from egomod.probe import visible_motion
    from egomod.sim.dataset import Dataset

    data, scene = args
    return scene, visible_motion(Dataset(data), scene)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path, help="a family dataset folder")
    ap.add_argument("--train-scenes", type=int, default=40,
                    help="train scenes the probe is fitted on (default 40; all val and test "
                    "scenes are used)")
    ap.add_argument("--encoders", nargs="+", default=["flowstats", "detections", "egoflow"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args()

    from egomod.encoders import make_encoder
    from egomod.probe import FEATURES, probe
    from egomod.sim.dataset import Dataset

    ds = Dataset(args.data)
    split = ds.splits
    scenes = split["train"][:args.train_scenes] + split["val"] + split["test"]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        truth = dict(pool.map(_truth, [(str(args.data), s) for s in scenes]))
    t_truth = time.perf_counter() - t0
    clips = np.concatenate(list(truth.values()))
    rows, timings = [], []
    for name in args.encoders:
        site_keys = {} if name in ("flowstats", "vjepa2") else {"site": ds.config.site}
        if name == "egoflow":
            site_keys["camera"] = dict(ds.config.camera)
        enc = make_encoder(name, **site_keys)
        t = time.perf_counter()
        for features in FEATURES:
            rows.append(probe(ds, enc, truth, features=features).row())
        timings.append(f"{name} {time.perf_counter() - t:.0f} s")
    body = (f"Dataset `{args.data}` (site {ds.config.site}): probe fitted on "
            f"{min(args.train_scenes, len(split['train']))} train scenes, penalty tuned on "
            f"{len(split['val'])} val scenes, scored on {len(split['test'])} test scenes; "
            f"{np.mean(clips[:, 2] > 0):.0%} of their clips see a walker (> 0.3 m/s). Sign "
            f"accuracy over the clips whose true |v| along the axis exceeds 0.3 m/s; "
            f"'majority' is the share of the commoner sign (what a constant scores).\n\n"
            + markdown_table(["encoder", "features", "N/S sign acc.", "clips", "N/S majority",
                              "E/W sign acc.", "clips", "E/W majority", "R²", "ridge λ"], rows)
            + "\n\nFeatures: 'grid+pooled' = the tokens flattened plus their sum over tokens, "
            "'pooled' = the sum only (egomod.probe.FEATURES)."
            + f" Target ≥ 0.85 for detections and egoflow. Truth re-simulated in "
            f"{t_truth:.0f} s; encoding + probe: {', '.join(timings)}.")
    print(body)
    if not args.no_append:
        append_results("Encoder probe: world-frame direction of the walkers in view "
                       "(probe_encoders.py)", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
