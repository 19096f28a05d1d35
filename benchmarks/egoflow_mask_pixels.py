"""How good are ``egoflow``'s masks, pixel by pixel, and why it does not measure optical flow.

``egoflow`` (egomod/encoders/egoflow.py) finds the people in a frame as the pixels that moved
by themselves. The issue that asked for it put it as optical flow minus the flow the static
world would show; the encoder instead warps the neighbour frames by the static world's flow
and tests each pixel against them (a photometric test of the same hypothesis: "this pixel
moved as the static world does"). This script scores both kinds of mask against the
renderer's own pixels of the people (:meth:`Renderer.walker_mask`, from the crowd simulated
again, exactly as the dataset did), on the inner frames of test-scene clips of a family
dataset:

* the residual tests of the encoder: the one-sided test as version 4 (the shipped default),
  3 and 2 read it, and the two-sided test with version 4's checks;
* *measured flow*: dense optical flow from frame ``f`` to ``f + 3`` (``f − 3`` where that is
  past the clip's end), OpenCV's DIS and Farneback (the parameters of ``flowstats``), minus the
  static world's flow between the two poses (:meth:`EgoFlowEncoder.static_flow`, with the
  visibility check); a pixel moved by itself where the two differ by more than a threshold.

Per mask: pixel precision and recall against the people's pixels; *feet*: the share of the
people's blobs (connected pixels of the renderer's mask, at least ``min_blob_px``, whose
lowest row is above the frame's last: their foot is in view) at whose foot the encoder puts a
blob's foot (:meth:`EgoFlowEncoder.blob_feet`: row within one pixel of their lowest, a
column among theirs) — where its floor point is right; *whole bodies*: where that blob also
starts at the head (top row within one pixel), what ``readout="tracks", head_range=True``
needs (docs/encoders.md, "Mask or read-out?"). Both by the person's range (their foot's
floor point): < 4 m, 4–7 m, > 7 m.

A second table follows the shipped mask's people's blobs to where each is lost, first cause
first (:data:`LOSSES`): none of their pixels is above the residual threshold and most are
untested (nothing in the camera's range behind them, or hidden from the other poses), none
is above it but most are tested, the
opening removes every one that is, no blob's foot lies under them, a blob's foot is there but
more than a row off their own, or their foot is found (the main table's *feet*). Prints both
tables and appends them to ``benchmarks/RESULTS.md``::

    python benchmarks/egoflow_mask_pixels.py --data data/hospital_family
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from results import append_results, markdown_table

from egomod.encoders.egoflow import VERSION_2_CHECKS, VERSION_3_KEYS

RANGES_M = (4.0, 7.0)
"""Range bins [m] of the people's blobs: < 4, 4–7, > 7 (as ``probe_encoders.py``'s geometry)."""

FLOW_THRESHOLDS_PX = (1.5, 3.0)
"""Thresholds [px over the 3-frame gap] of the measured-flow masks (0.5 and 1 px per frame)."""

RESIDUAL = {"one-sided (version 4, shipped)": {},
            "one-sided (version 3)": VERSION_3_KEYS,
            "one-sided (version 2)": {**VERSION_3_KEYS, **VERSION_2_CHECKS},
            "two-sided (version 4's checks)": {"residual_test": "both"}}
"""The encoder's residual tests scored (config keys over version 4's defaults)."""

MASKS = (*RESIDUAL, *(f"measured flow, {m}, > {t} px" for m in ("DIS", "Farneback")
                      for t in FLOW_THRESHOLDS_PX))

LOSSES = ("untested", "below the threshold", "removed by the opening", "no blob's foot under it",
          "foot more than a row off", "foot found")
"""Where the shipped mask loses a person's blob, first cause first (:func:`_loss`)."""


def _found(feet: list[tuple], person: tuple, *, head: bool) -> bool:
    """Is one of ``feet`` (:meth:`EgoFlowEncoder.blob_feet`) at ``person``'s foot (row within
    one pixel of its bottom row, a column among its columns) and, with ``head``, does that
    blob start at its head (top rows within one pixel too)?"""
    top, bottom, left, right = person
    return any(abs(row - bottom) <= 1 and ((cols >= left) & (cols <= right)).any()
               and (not head or abs(box[0] - top) <= 1) for row, cols, box in feet)


def _loss(feet: list[tuple], person: tuple, pixels: np.ndarray,
          residuals: tuple[np.ndarray, np.ndarray], mask: np.ndarray, grey: float) -> int:
    """Index into :data:`LOSSES` of where the shipped mask loses ``person`` (``(top, bottom,
    left, right)``, its ``pixels`` an ``(H, W)`` bool): ``residuals`` as
    :meth:`EgoFlowEncoder.residuals` (NaN untested), ``mask`` and ``feet`` the encoder's.
    Found as :func:`_found` (a blob beside the person may put its foot at theirs), so the
    last column equals the main table's *feet*."""
    if _found(feet, person, head=False):
        return 5
    a, b = residuals[0][pixels], residuals[1][pixels]
    with np.errstate(invalid="ignore"):
        above = (a > grey) | (b > grey)
    if not above.any():
        return 0 if (np.isnan(a) & np.isnan(b)).mean() > 0.5 else 1
    if not mask[pixels].any():
        return 2
    _, _, left, right = person
    under = any(((cols >= left) & (cols <= right)).any() for _, cols, _ in feet)
    return 4 if under else 3


def _scene(args) -> dict:
    """Counts per mask over one scene's sampled clips: ``[tp px, mask px, people px]`` and,
    per range bin, ``[feet found, whole bodies, people's blobs]``; under ``"losses"``, per
    range bin, the shipped mask's people's blobs by :data:`LOSSES`."""
    import cv2

    from egomod.encoders.egoflow import EgoFlowEncoder
    from egomod.probe import dataset_crowd
    from egomod.sim.camera import camera_centre
    from egomod.sim.dataset import Dataset, positions_at

    data, scene, every = args
    ds = Dataset(data)
    cfg = ds.config
    keys = {"site": cfg.site, "camera": dict(cfg.camera)}
    tests = {m: EgoFlowEncoder(**keys, **config) for m, config in RESIDUAL.items()}
    shipped = tests[MASKS[0]]
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    flows = {"DIS": lambda a, b: dis.calc(a, b, None),
             "Farneback": lambda a, b: cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 9, 3,
                                                                     5, 1.1, 0)}
    gap = shipped.cfg.reference_gap
    crowd = dataset_crowd(ds, scene)
    sh = ds.load_shard(scene, ["frames", "frame_poses", "t_end"])
    n, nf = cfg.clip_duration_s, cfg.clip_frames
    counts = {m: np.zeros(3 + 3 * (len(RANGES_M) + 1), dtype=np.int64) for m in MASKS}
    counts["losses"] = np.zeros((len(RANGES_M) + 1, len(LOSSES)), dtype=np.int64)
    for ci in range(0, len(sh["frames"]), every):
        clip, poses = sh["frames"][ci], sh["frame_poses"][ci]
        t_frames = sh["t_end"][ci] - n + n * (np.arange(nf) + 1) / nf
        grey = [cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY) for frame in clip]
        for f in range(1, nf - 1):  # the inner frames, as the encoder reads them
            ids, xy = positions_at(crowd.data, crowd.record_dt, float(t_frames[f]))
            people = shipped._renderer.walker_mask(poses[f], xy, ids)
            # (top, bottom, left, right) of each person's blob with its foot in view
            found = shipped.blob_feet(people)
            bodies = [(top, row, left, right) for row, _, (top, left, right) in found]
            _, person_of = cv2.connectedComponents(people.astype(np.uint8), connectivity=8)
            labels = [person_of[row, cols[0]] for row, cols, _ in found]
            centre = camera_centre(poses[f], shipped.camera)[:2]
            ranges = []
            for b in bodies:
                p = shipped._floor_point(0.5 * (b[2] + b[3]) + 0.5, b[1] + 1.0, poses[f])
                r = np.inf if p is None else float(np.hypot(*(p - centre)))
                ranges.append(int(np.searchsorted(RANGES_M, r)))
            masks = {m: enc.masks_of(clip, poses, f) for m, enc in tests.items()}
            g = f + gap if f + gap < nf else f - gap
            static = shipped.static_flow(shipped._static_depth(poses[f]), poses[f], poses[g],
                                         depth1=shipped._static_depth(poses[g]))
            known = np.isfinite(static[..., 0])
            for name, flow in flows.items():
                residual = np.hypot(*(flow(grey[f], grey[g]) - np.nan_to_num(static))
                                    .transpose(2, 0, 1))
                for t in FLOW_THRESHOLDS_PX:
                    masks[f"measured flow, {name}, > {t} px"] = known & (residual > t), None
            for m, (mask, halves) in masks.items():
                feet = tests.get(m, shipped).blob_feet(mask, halves)
                counts[m][:3] += (int((mask & people).sum()), int(mask.sum()),
                                  int(people.sum()))
                for b, k in zip(bodies, ranges, strict=True):
                    counts[m][3 + 3 * k:6 + 3 * k] += (_found(feet, b, head=False),
                                                       _found(feet, b, head=True), 1)
                if m == MASKS[0]:
                    residuals = shipped.residuals(clip, poses, f)
                    for b, k, label in zip(bodies, ranges, labels, strict=True):
                        counts["losses"][k, _loss(feet, b, person_of == label, residuals, mask,
                                                  shipped.cfg.residual_grey)] += 1
    return counts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path, help="a family dataset folder")
    ap.add_argument("--scenes", type=int, default=20,
                    help="test scenes scored (default 20: the families' test split)")
    ap.add_argument("--every", type=int, default=2, help="every k-th clip of each (default 2)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args()
    from egomod.sim.dataset import Dataset

    ds = Dataset(args.data)
    scenes = ds.splits["test"][:args.scenes]
    t0 = time.perf_counter()
    total = {m: np.zeros(3 + 3 * (len(RANGES_M) + 1), dtype=np.int64) for m in MASKS}
    total["losses"] = np.zeros((len(RANGES_M) + 1, len(LOSSES)), dtype=np.int64)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for i, counts in enumerate(pool.map(_scene, [(str(args.data), s, args.every)
                                                     for s in scenes])):
            for m in total:
                total[m] += counts[m]
            print(f"  scene {i + 1}/{len(scenes)} done ({time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr)
    elapsed = time.perf_counter() - t0
    rows = []
    for m in MASKS:
        tp, px, people = total[m][:3]
        by_range = total[m][3:].reshape(-1, 3)  # (bins, [feet, whole, blobs])
        rows.append((m, f"{tp / max(px, 1):.3f}", f"{tp / max(people, 1):.3f}",
                     f"{px / max(people, 1):.2f}",
                     *(f"{c[0] / max(c[2], 1):.3f}" for c in by_range),
                     *(f"{c[1] / max(c[2], 1):.3f}" for c in by_range)))
    blobs = total[MASKS[0]][3:].reshape(-1, 3)[:, 2]
    bins = ("< 4 m", "4-7 m", "> 7 m")
    body = (f"Dataset `{args.data}`: {len(scenes)} test scenes, every {args.every}. clip, "
            f"its inner frames; {total[MASKS[0]][2]} pixels of people; people's blobs with "
            f"their foot in view: " + ", ".join(f"{n} at {b}" for n, b in zip(blobs, bins,
                                                                              strict=True))
            + f"; {elapsed:.0f} s.\n\n"
            + markdown_table(["mask", "pixel precision", "pixel recall", "mask px / people px",
                              *(f"feet {b}" for b in bins), *(f"whole bodies {b}" for b in bins)],
                             rows)
            + "\n\nWhere the shipped mask loses the people's blobs (share of each range's "
            "blobs, first cause first):\n\n"
            + markdown_table(["range", "blobs", *LOSSES],
                             [(b, int(c.sum()), *(f"{x / max(c.sum(), 1):.3f}" for x in c))
                              for b, c in zip(bins, total["losses"], strict=True)]))
    print(body)
    if not args.no_append:
        append_results("egoflow: masks against the people's pixels (egoflow_mask_pixels.py)",
                       body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
