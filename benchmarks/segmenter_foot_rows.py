"""Where a person segmenter's blobs put the people's feet and heads, by logit threshold.

``egoflow`` with ``mask="segmenter"`` ranges a walker from its blob's lowest row (the foot's
floor point) and, with ``head_range``, its top row. The segmenter is trained with the people
weighted up (``pos_weight``, and a far walker's few pixels more), so its logit-0 blobs overrun
the people's outline and range far walkers too near. ``foot_logit`` reads the rows from the
blob's pixels above a stricter logit instead (:meth:`EgoFlowEncoder.blob_feet`'s ``core``).
This script measures, on a dataset's *validation* scenes (not the test scenes the probe
scores), for each threshold and by the person's range (their own foot's floor point):

* *found*: the share of the people's blobs (the renderer's own mask, foot in view) under
  which the encoder puts a foot (a blob's foot row within 3 rows of theirs, a column among
  theirs);
* *foot*, *top*: the mean row error of that blob's foot and top rows [px] (positive: lower
  in the image; a foot too low is a walker ranged too near);
* *range*: the median absolute error [m] of its floor point with ``head_range`` against the
  same read-out on the person's own pixels.

Prints the table and appends it to ``benchmarks/RESULTS.md``::

    python benchmarks/segmenter_foot_rows.py --data data/hospital_family
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from results import append_results, markdown_table

RANGES_M = (4.0, 7.0, 9.0)
"""Range bins [m] of the people: < 4, 4–7, 7–9, > 9."""

MATCH_ROWS = 3
"""A predicted foot this many rows or fewer from a person's counts as theirs."""


def _scene(args) -> np.ndarray:
    """Per threshold and range bin: ``[people, found, Σ foot error, Σ top error]`` and the
    list of range errors [m], from one scene's sampled clips."""
    from egomod.encoders.egoflow import EgoFlowEncoder
    from egomod.encoders.person_segmenter import scene_labels
    from egomod.sim.camera import camera_centre
    from egomod.sim.dataset import Dataset

    data, scene, every, thresholds, segmenter = args
    cfg = Dataset(data).config
    enc = EgoFlowEncoder(site=cfg.site, camera=dict(cfg.camera), mask="segmenter",
                         segmenter=segmenter, head_range=True)
    frames, masks = scene_labels(data, scene)
    all_poses = Dataset(data).load_shard(scene, ["frame_poses"])["frame_poses"]
    nb = len(RANGES_M) + 1
    counts = np.zeros((len(thresholds), nb, 4))
    errors = [[[] for _ in range(nb)] for _ in thresholds]

    def ranged(row, cols, box, pose, centre):
        p = enc._floor_point(float(np.median(cols)) + 0.5, row + 1.0, pose)
        if p is None:
            return None
        p = enc._head_ranged(p, 0.5 * (box[1] + box[2] + 1), float(box[0]), pose)
        return float(np.hypot(*(p - centre)))

    for c in range(0, len(frames), every):
        for f in range(1, frames.shape[1] - 1):
            pose = all_poses[c, f]
            centre = camera_centre(pose, enc.camera)[:2]
            logits = enc._segmenter.logits(frames[c:c + 1], f)[0]
            people = enc.blob_feet(masks[c, f])
            feet = [enc.blob_feet(logits > 0, core=logits > t if t > 0 else None)
                    for t in thresholds]
            for row, cols, box in people:
                p = enc._floor_point(float(np.median(cols)) + 0.5, row + 1.0, pose)
                if p is None:
                    continue
                k = int(np.searchsorted(RANGES_M, np.hypot(*(p - centre))))
                truth = ranged(row, cols, box, pose, centre)
                for i, found in enumerate(feet):
                    counts[i, k, 0] += 1
                    mine = [(abs(r - row), r, b, cs) for r, cs, b in found
                            if abs(r - row) <= MATCH_ROWS and np.isin(cs, cols).any()]
                    if not mine:
                        continue
                    _, r, b, cs = min(mine, key=lambda m: m[0])
                    counts[i, k, 1:] += (1, r - row, b[0] - box[0])
                    est = ranged(r, cs, b, pose, centre)
                    if est is not None and truth is not None:
                        errors[i][k].append(abs(est - truth))
    return counts, errors


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path, help="a family dataset folder")
    ap.add_argument("--segmenter", default="site",
                    help="segmenter file (default: the site's shipped one)")
    ap.add_argument("--scenes", type=int, default=5,
                    help="validation scenes scored (default 5: those the shipped segmenter's "
                         "training scored)")
    ap.add_argument("--every", type=int, default=2, help="every k-th clip of each (default 2)")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.0, 1.0, 2.0, 3.0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args()
    from egomod.sim.dataset import Dataset

    ds = Dataset(args.data)
    scenes = ds.splits["val"][:args.scenes]
    t0 = time.perf_counter()
    nb = len(RANGES_M) + 1
    total = np.zeros((len(args.thresholds), nb, 4))
    errors = [[[] for _ in range(nb)] for _ in args.thresholds]
    jobs = [(str(args.data), s, args.every, args.thresholds, args.segmenter) for s in scenes]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for i, (counts, errs) in enumerate(pool.map(_scene, jobs)):
            total += counts
            for a, b in zip(errors, errs, strict=True):
                for x, y in zip(a, b, strict=True):
                    x.extend(y)
            print(f"  scene {i + 1}/{len(scenes)} done ({time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr)
    names = [f"< {RANGES_M[0]:g} m", *(f"{a:g}–{b:g} m" for a, b in zip(RANGES_M, RANGES_M[1:],
                                                                      strict=False)),
             f"> {RANGES_M[-1]:g} m"]
    rows = []
    for i, t in enumerate(args.thresholds):
        for k, name in enumerate(names):
            n, found, foot, top = total[i, k]
            e = errors[i][k]
            rows.append((f"{t:g}", name, int(n), f"{found / max(n, 1):.2f}",
                         f"{foot / max(found, 1):+.2f}", f"{top / max(found, 1):+.2f}",
                         f"{np.median(e):.2f}" if e else "—"))
    body = (f"Dataset `{args.data}`, validation scenes {', '.join(scenes)} (every "
            f"{args.every}th clip, inner frames), segmenter `{args.segmenter}`; "
            f"{time.perf_counter() - t0:.0f} s.\n\n"
            + markdown_table(["foot_logit", "person's range", "people", "found", "foot [px]",
                              "top [px]", "range error [m], median"], rows))
    print(body)
    if not args.no_append:
        append_results("Segmenter blobs' feet and heads by logit threshold "
                       "(segmenter_foot_rows.py)", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
