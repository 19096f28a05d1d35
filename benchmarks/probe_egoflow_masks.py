"""How far is ``egoflow`` from its target because of its mask, and how far because of its read-out?

``egoflow`` (egomod/encoders/egoflow.py) has two stages: a *mask* of the pixels that moved by
themselves in each frame (the frame against its neighbours warped by the static world's
flow), and a *read-out* that turns the mask's blobs into walkers' floor points, matches them
between frames and pools their world-frame velocities onto the token grid. This script runs
two read-outs — the shipped one (``readout="pairs"``: one velocity per match of consecutive
frames) and ``readout="tracks", head_range=True`` (matches chained over the clip, one
least-squares velocity per chain, far walkers ranged from their head as well as their foot)
— on three masks, for the clips of a family dataset:

* ``both``: the two-sided residual test (``residual_test="both"``: version 1's test, here
  with the visibility and foot checks of versions 3 and 4);
* ``either``: the one-sided test (the shipped default: the checks, and each blob's foot the
  walker's own, version 4);
* ``oracle``: the renderer's own pixels of the people (:meth:`Renderer.walker_mask`, from the
  crowd simulated again, exactly as the dataset did): a perfect person segmentation, which no
  motion test reaches (an ideal depth camera nearly gives it: the pixels nearer than the
  map's static depth); what a read-out scores on it bounds what a better mask can give.

The residual tests compare a frame with ``f ∓ 3``, so their masks exist for the six inner
frames of a clip. The oracle, like the segmenter and depth masks (``edge_frames``, egoflow
version 5), masks every frame: its track read-out is also run over all eight frames (the row
"oracle mask, tracks + head range, all frames").

Each set of tokens is scored by the probe of ``benchmarks/probe_encoders.py``
(:func:`egomod.probe.probe_tokens`: ridge to the world-frame velocity of the walkers in view,
fitted on train scenes, penalty on val, sign accuracy on the test scenes). Prints the tables
and appends them to ``benchmarks/RESULTS.md``.

    python benchmarks/probe_egoflow_masks.py --data data/hospital_family
"""

from __future__ import annotations

import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from probe_encoders import probe_arguments  # noqa: E402
from results import append_results, markdown_table  # noqa: E402

MASKS = ("both", "either", "oracle")
READOUTS = {"pairs": {}, "tracks + head range": {"readout": "tracks", "head_range": True}}
"""The read-outs run on every mask: the shipped one, and the track read-out with the head's
range (``EgoFlowConfig.readout``, ``head_range``)."""

EVERY_FRAME = "tracks + head range, all frames"
"""The track read-out over all eight frames: run on the oracle mask only (the residual
tests have no mask at a clip's first and last frames)."""

SETS = [(m, r) for m in MASKS for r in READOUTS] + [("oracle", EVERY_FRAME)]
"""The (mask, read-out) pairs scored."""


def _given_mask_encoder(every_frame: bool = False, **config):
    """An ``egoflow`` encoder that reads its masks from ``masks`` (set per clip: per frame, what
    :meth:`EgoFlowEncoder.masks_of` gives: the ``(H, W)`` bool mask and the one-sided test's
    two halves, or None) instead of computing its residual test; with ``every_frame`` it
    finds the walkers in all the clip's frames, else in the inner ones."""
    from egomod.encoders.egoflow import EgoFlowEncoder

    class GivenMaskEgoFlow(EgoFlowEncoder):
        masks: list[tuple] = []

        def masks_of(self, clip, frame_poses, f, depth=None):
            return self.masks[f]

        def read_frames(self, frames):
            # the residual masks exist for the encoder's inner frames; the oracle's for all
            return range(frames) if every_frame else super().read_frames(frames)

    return GivenMaskEgoFlow(**config)


def _scene(args):
    """Truth and the token sets (mask × read-out) of one scene's clips."""
    from egomod.encoders.egoflow import EgoFlowEncoder
    from egomod.probe import dataset_crowd, visible_motion
    from egomod.sim.dataset import Dataset, positions_at

    data, scene = args
    ds = Dataset(data)
    cfg = ds.config
    crowd = dataset_crowd(ds, scene)
    truth = visible_motion(ds, scene, crowd=crowd)
    site_keys = {"site": cfg.site, "camera": dict(cfg.camera)}
    residual = {m: EgoFlowEncoder(residual_test=m, **site_keys) for m in ("both", "either")}
    readers = {r: _given_mask_encoder(**site_keys, **keys) for r, keys in READOUTS.items()}
    readers[EVERY_FRAME] = _given_mask_encoder(True, **site_keys, **READOUTS["tracks + head range"])
    renderer = residual["both"]._renderer  # the site renderer, with the dataset's camera
    sh = ds.load_shard(scene, ["frames", "frame_poses", "t_end"])
    n, nf = cfg.clip_duration_s, cfg.clip_frames
    tokens = {k: [] for k in SETS}
    for clip, poses, t_end in zip(sh["frames"], sh["frame_poses"], sh["t_end"], strict=True):
        t_frames = t_end - n + n * (np.arange(nf) + 1) / nf
        masks = {m: [None] * nf for m in MASKS}
        for f in range(nf):
            if 1 <= f < nf - 1:  # the residual tests mask the inner frames only
                for m, enc in residual.items():
                    masks[m][f] = enc.masks_of(clip, poses, f)
            ids, xy = positions_at(crowd.data, crowd.record_dt, float(t_frames[f]))
            masks["oracle"][f] = renderer.walker_mask(poses[f], xy, ids), None
        for m, r in SETS:
            readers[r].masks = masks[m]
            tokens[m, r].append(readers[r].tokens_of(clip, poses))
    return scene, truth, {k: np.stack(v) for k, v in tokens.items()}


def main() -> int:
    args = probe_arguments(__doc__.split("\n")[0]).parse_args()

    from egomod.probe import FEATURES, GEOMETRY_CLASSES, ProbeResult, probe_tokens
    from egomod.sim.dataset import Dataset

    ds = Dataset(args.data)
    split = ds.splits
    scenes = split["train"][:args.train_scenes] + split["val"] + split["test"]
    t0 = time.perf_counter()
    sets = SETS
    truth, tokens = {}, {k: {} for k in sets}
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for scene, tr, tok in pool.map(_scene, [(str(args.data), s) for s in scenes]):
            truth[scene] = tr
            for k in sets:
                tokens[k][scene] = tok[k]
    elapsed = time.perf_counter() - t0
    rows, geo = [], {}
    for k in sets:
        for features in FEATURES:
            r = probe_tokens(split, tokens[k], truth, name=f"{k[0]} mask, {k[1]}",
                             features=features)
            rows.append(r.row())
            if features == "pooled":
                geo[k] = r.by_geometry
    pairs = {c: geo[sets[0]][c][1] for c in GEOMETRY_CLASSES}
    geo_rows = [(c, pairs[c], *(f"{geo[k][c][0]:.3f}" for k in sets)) for c in GEOMETRY_CLASSES]
    body = (f"Dataset `{args.data}` (site {ds.config.site}): `egoflow`'s two read-outs "
            f"(pairs = shipped; tracks + head range = `readout='tracks', head_range=True`) on "
            f"three masks (both = two-sided residual test, either = one-sided (shipped), "
            f"oracle = the renderer's pixels of the people), the six inner frames of each clip, "
            f"and the track read-out over all eight frames on the oracle mask; probe fitted on "
            f"{min(args.train_scenes, len(split['train']))} train scenes, penalty on "
            f"{len(split['val'])} val, scored on {len(split['test'])} test scenes; "
            f"{elapsed:.0f} s.\n\n"
            + markdown_table(list(ProbeResult.COLUMNS), rows)
            + "\n\nBy geometry (pooled probe; (clip, axis) pairs as in probe_encoders.py):\n\n"
            + markdown_table(["walkers in view", "pairs", *(f"{m}, {r}" for m, r in sets)],
                             geo_rows))
    print(body)
    if not args.no_append:
        append_results("egoflow: mask against read-out (probe_egoflow_masks.py)", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
