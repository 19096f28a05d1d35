"""How much does one clip say about a circulation loop's sense? A bound for follow-the-clip.

For every clip of a family dataset whose scene has the loop ``--loop`` (office: the door
loop, whose sense decides which door A → B and B → A take), the label is the loop's sense
(``forward`` / ``reverse``, from the family's ``family.json``). Two linear read-outs of the
clip's world-frame tokens are fitted on the *train* scenes and scored on the *test* scenes:

* **ridge** on all the standardised tokens (N·D features), for several penalties;
* **class-mean difference** on the heading sums ``Σ cos α, Σ sin α`` of every token (the
  direction field "forward minus reverse" the training clips show), optionally blurred.

A clip whose detections carry the sense would be read by either. Held-out accuracy well
below 1 means the clip itself is ambiguous (counter-walkers, other flows in the same
corridors, one or two people in view), which bounds any model that reads it.

    python benchmarks/probe_sense.py --data data/office_family --loop door_loop
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import append_results, markdown_table  # noqa: E402


def _clips(ds, enc, family: dict, split: str, loop: str):
    from egomod.encoders import load_features

    xs, ys, ns = [], [], []
    for s in ds.splits[split]:
        el = {e["name"]: e for e in family[s]["elements"]}
        if loop not in el:
            continue
        t = load_features(ds.path, enc, s)
        off = ds.load_shard(s, ["ego_offsets"])["ego_offsets"]
        xs.append(t)
        ys += [1.0 if el[loop]["sense"] == "forward" else -1.0] * len(t)
        ns.append(np.diff(off))
    return np.concatenate(xs), np.array(ys), np.concatenate(ns)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path, help="a family dataset")
    ap.add_argument("--loop", default="door_loop", help="the loop element of the template")
    ap.add_argument("--min-detections", type=int, default=3)
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args()

    from scipy.ndimage import gaussian_filter

    from egomod.encoders import encode_dataset, encoder_from_config
    from egomod.encoders.detections import DETECTIONS_CHANNELS
    from egomod.sim.dataset import Dataset
    from egomod.train import _site_encoder

    t0 = time.perf_counter()
    ds = Dataset(args.data)
    enc = encoder_from_config(_site_encoder({"name": "detections"}, ds))
    encode_dataset(ds.path, enc, progress=False)
    scenes_dir = Path(ds.manifest["config"].get("scenes_dir") or ds.path / "scenes")
    family = {s["name"]: s for s in
              json.loads((scenes_dir / "family.json").read_text())["scenes"]}
    xtr, ytr, _ = _clips(ds, enc, family, "train", args.loop)
    xte, yte, nte = _clips(ds, enc, family, "test", args.loop)
    g, d = enc.grid, enc.dim
    seen = nte >= args.min_detections
    rows = []

    flat_tr, flat_te = xtr.reshape(len(xtr), -1), xte.reshape(len(xte), -1)
    mu, sd = flat_tr.mean(0), flat_tr.std(0) + 1e-6
    a, b = (flat_tr - mu) / sd, (flat_te - mu) / sd
    for lam in (1e2, 1e4, 1e5):
        w = np.linalg.solve(a.T @ a + lam * np.eye(a.shape[1]), a.T @ ytr)
        p = np.sign(b @ w)
        rows.append((f"ridge, all tokens, λ = {lam:g}", f"{(np.sign(a @ w) == ytr).mean():.3f}",
                     f"{(p == yte).mean():.3f}", f"{(p[seen] == yte[seen]).mean():.3f}"))
    cos_sin = [k for k, (name, _) in enumerate(DETECTIONS_CHANNELS)
               if name in ("sum_cos", "sum_sin")]
    for sigma in (0.0, 2.0):
        def heading(x, s=sigma):
            h = x.reshape(len(x), g, g, d)[..., cos_sin]
            return (gaussian_filter(h, sigma=(0, s, s, 0)) if s else h).reshape(len(x), -1)
        htr, hte = heading(xtr), heading(xte)
        field = htr[ytr > 0].mean(0) - htr[ytr < 0].mean(0)
        p = np.sign(hte @ field)
        rows.append((f"class-mean difference of the heading sums, blur σ = {sigma:g} tokens",
                     f"{(np.sign(htr @ field) == ytr).mean():.3f}", f"{(p == yte).mean():.3f}",
                     f"{(p[seen] == yte[seen]).mean():.3f}"))
    body = (f"Dataset `{args.data}`, loop `{args.loop}`: {len(ytr)} train clips, {len(yte)} "
            f"test clips ({int(seen.sum())} with ≥ {args.min_detections} person detections), "
            f"from the scenes that have the loop; label = its sense; encoder `detections`.\n\n"
            + markdown_table(["read-out", "train acc.", "test acc.",
                              f"test acc., ≥ {args.min_detections} detections"], rows)
            + "\n\nChance 0.5. The class-mean read-out leaves a clip without detections "
            "undecided (counted wrong), hence its low all-clips column. "
            f"{time.perf_counter() - t0:.0f} s.")
    print(body)
    if not args.no_append:
        append_results("Loop sense from one clip (probe_sense.py)", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
