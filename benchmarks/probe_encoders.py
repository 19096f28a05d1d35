"""Which encoders' tokens know the world-frame direction the people in view walked?

For a family dataset (``egomod simulate --family``), the truth of each clip is the mean world
velocity of the walkers the camera saw (re-simulated: :func:`egomod.probe.visible_motion`); a
ridge probe from each encoder's tokens (two feature sets: the flattened grid plus its sum over
tokens, and the sum alone) is fitted on train scenes, tuned on the val scenes and scored on
the test scenes (sign accuracy north–south and east–west; :mod:`egomod.probe`). A second
table splits the pooled probe's score by the walkers' geometry relative to the camera
(:data:`egomod.probe.GEOMETRY_CLASSES`: radial or oblique motion, near / mid / far).
Prints both tables and appends them to ``benchmarks/RESULTS.md``.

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
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import append_results, markdown_table  # noqa: E402


def _truth(args):
    from egomod.probe import visible_motion
    from egomod.sim.dataset import Dataset

    data, scene = args
    return scene, visible_motion(Dataset(data), scene)


def probe_arguments(description: str) -> argparse.ArgumentParser:
    """The command line the probe scripts share: ``--data``, ``--train-scenes``,
    ``--workers``, ``--no-append``."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--data", required=True, type=Path, help="a family dataset folder")
    ap.add_argument("--train-scenes", type=int, default=40,
                    help="train scenes the probe is fitted on (default 40; all val and test "
                    "scenes are used)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-append", action="store_true")
    return ap


def main() -> int:
    ap = probe_arguments(__doc__.split("\n")[0])
    ap.add_argument("--encoders", nargs="+", default=["flowstats", "detections", "egoflow"])
    ap.add_argument("--egoflow", nargs="+", default=[], metavar="KEY=VALUE",
                    help="egoflow config keys (YAML values), e.g. mask=depth readout=tracks "
                    "head_range=true (a depth mask needs a dataset simulated with "
                    "depth_frames: true)")
    args = ap.parse_args()
    egoflow_keys = {}
    for item in args.egoflow:
        key, sep, value = item.partition("=")
        if not sep or not key:
            ap.error(f"--egoflow takes KEY=VALUE items, got {item!r}")
        egoflow_keys[key] = yaml.safe_load(value)

    from egomod.encoders import make_encoder
    from egomod.probe import (
        FEATURES,
        GEOMETRY_CLASSES,
        RANGE_CLASSES,
        RANGE_EDGES,
        ProbeResult,
        probe,
    )
    from egomod.sim.dataset import Dataset

    ds = Dataset(args.data)
    split = ds.splits
    scenes = split["train"][:args.train_scenes] + split["val"] + split["test"]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        truth = dict(pool.map(_truth, [(str(args.data), s) for s in scenes]))
    t_truth = time.perf_counter() - t0
    clips = np.concatenate(list(truth.values()))
    rows, timings, geometry = [], [], {}
    for name in args.encoders:
        site_keys = {} if name in ("flowstats", "vjepa2") else {"site": ds.config.site}
        if name == "egoflow":
            site_keys["camera"] = dict(ds.config.camera)
            site_keys.update(egoflow_keys)
        enc = make_encoder(name, **site_keys)
        t = time.perf_counter()
        for features in FEATURES:
            result = probe(ds, enc, truth, features=features)
            rows.append(result.row())
            if features == "pooled":
                geometry[name] = result.by_geometry
        timings.append(f"{name} {time.perf_counter() - t:.0f} s")
    first = next(iter(geometry.values()))  # the pair counts are the same for every encoder
    pairs = {c: first[c][1] for c in GEOMETRY_CLASSES}
    total = sum(pairs.values())
    geo_rows = [(c, pairs[c], f"{pairs[c] / total:.0%}",
                 *(f"{geometry[e][c][0]:.3f}" for e in geometry)) for c in GEOMETRY_CLASSES]
    far = sum(pairs[c] for c in GEOMETRY_CLASSES if c.endswith(RANGE_CLASSES[-1]))
    body = (f"Dataset `{args.data}` (site {ds.config.site}): probe fitted on "
            f"{min(args.train_scenes, len(split['train']))} train scenes, penalty tuned on "
            f"{len(split['val'])} val scenes, scored on {len(split['test'])} test scenes; "
            f"{np.mean(clips[:, 2] > 0):.0%} of their clips see a walker (> 0.3 m/s). Sign "
            f"accuracy over the clips whose true |v| along the axis exceeds 0.3 m/s; "
            f"'majority' is the share of the commoner sign (what a constant scores).\n\n"
            + markdown_table(list(ProbeResult.COLUMNS), rows)
            + "\n\nFeatures: 'grid+pooled' = the tokens flattened plus their sum over tokens, "
            "'pooled' = the sum only (egomod.probe.FEATURES)."
            + (f" egoflow config: {egoflow_keys}." if egoflow_keys else "")
            + f" Target ≥ 0.85 for detections and egoflow. Truth re-simulated in "
            f"{t_truth:.0f} s; encoding + probe: {', '.join(timings)}."
            + "\n\nBy geometry (pooled probe; (clip, axis) pairs of the test scenes whose true "
            "component exceeds 0.3 m/s, both axes together; *radial*: the walkers moved within "
            "about 25° of the line of sight, toward or away from the camera; range: their median "
            "distance):\n\n"
            + markdown_table(["walkers in view", "pairs", "share",
                              *(f"{e} sign acc." for e in geometry)], geo_rows)
            + f"\n\n{far / total:.0%} of the pairs see their walkers beyond "
            f"{RANGE_EDGES[1]:g} m; an encoder at chance on those and right on every other "
            f"pair would score "
            f"{1 - far / total / 2:.3f}.")
    print(body)
    if not args.no_append:
        append_results("Encoder probe: world-frame direction of the walkers in view "
                       "(probe_encoders.py)", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
