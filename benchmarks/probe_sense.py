"""How much does one clip say about a circulation loop's sense? A bound for follow-the-clip.

For every clip of a family dataset whose scene has the loop ``--loop`` (office: the door
loop, whose sense decides which door A → B and B → A take), the label is the loop's sense
(``forward`` / ``reverse``, from the family's ``family.json``). Two linear read-outs of the
clip's world-frame tokens are fitted on the *train* scenes and scored on the *test* scenes:

* **ridge** on all the standardised tokens (N·D features), for several penalties;
* **class-mean difference** on the heading sums ``Σ cos α, Σ sin α`` of every token (the
  direction field "forward minus reverse" the training clips show), optionally blurred;
* **naive Bayes** on the clip's detections themselves (:class:`egomod.probe.DirectionLikelihood`:
  per-cell heading histograms of each sense, the way a MoD is built), for one clip and for
  ``k`` consecutive clips of a scene fused (their log-likelihood ratios summed; clips are
  ``clip_stride_s`` apart).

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
    """Tokens (K, N, D), labels (K,), detections per clip (K,), the detections ``(x, y, α)``
    of each clip and its scene, in time order within each scene."""
    from egomod.encoders import load_features

    xs, ys, ns, dets, scenes = [], [], [], [], []
    for s in ds.splits[split]:
        el = {e["name"]: e for e in family[s]["elements"]}
        if loop not in el:
            continue
        t = load_features(ds.path, enc, s)
        sh = ds.load_shard(s, ["ego", "ego_offsets", "t_end"])
        order = np.argsort(sh["t_end"], kind="stable")
        off = sh["ego_offsets"]
        xs.append(t[order])
        ys += [1.0 if el[loop]["sense"] == "forward" else -1.0] * len(t)
        ns.append(np.diff(off)[order])
        dets += [sh["ego"][off[k]:off[k + 1], 1:4].astype(np.float64) for k in order]
        scenes += [s] * len(t)
    return np.concatenate(xs), np.array(ys), np.concatenate(ns), dets, np.array(scenes)


def _fused(scores, labels, counts, scenes, k: int, min_detections: int):
    """Accuracy of the summed scores of ``k`` consecutive clips of a scene (non-overlapping
    windows): over all windows, and over those with ``>= min_detections`` detections."""
    right, right_seen = [], []
    for s in dict.fromkeys(scenes):
        idx = np.flatnonzero(scenes == s)
        for a in range(0, len(idx) - k + 1, k):
            w = idx[a:a + k]
            ok = np.sign(scores[w].sum()) == labels[w[0]]
            right.append(ok)
            if counts[w].sum() >= min_detections:
                right_seen.append(ok)
    return float(np.mean(right)), float(np.mean(right_seen)), len(right_seen)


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
    from egomod.probe import DirectionLikelihood
    from egomod.sim.dataset import Dataset
    from egomod.train import _site_encoder

    t0 = time.perf_counter()
    ds = Dataset(args.data)
    enc = encoder_from_config(_site_encoder({"name": "detections"}, ds))
    encode_dataset(ds.path, enc, progress=False)
    scenes_dir = Path(ds.manifest["config"].get("scenes_dir") or ds.path / "scenes")
    family = {s["name"]: s for s in
              json.loads((scenes_dir / "family.json").read_text())["scenes"]}
    xtr, ytr, _, dtr, _ = _clips(ds, enc, family, "train", args.loop)
    xte, yte, nte, dte, ste = _clips(ds, enc, family, "test", args.loop)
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
    reader = DirectionLikelihood().fit(dtr, ytr.astype(int))
    sc_tr = np.array([reader.score(d) for d in dtr])
    sc_te = np.array([reader.score(d) for d in dte])
    p = np.sign(sc_te)
    rows.append(("naive Bayes on the detections (1 m cells, blur 1 cell), one clip",
                 f"{(np.sign(sc_tr) == ytr).mean():.3f}", f"{(p == yte).mean():.3f}",
                 f"{(p[seen] == yte[seen]).mean():.3f}"))
    stride = ds.config.clip_stride_s
    for k in (3, 5, 10):
        acc, acc_seen, n_seen = _fused(sc_te, yte, nte, ste, k, args.min_detections)
        rows.append((f"naive Bayes, {k} consecutive clips fused ({k * stride:g} s of the "
                     f"scene; {n_seen} windows)", "—", f"{acc:.3f}", f"{acc_seen:.3f}"))
    body = (f"Dataset `{args.data}`, loop `{args.loop}`: {len(ytr)} train clips, {len(yte)} "
            f"test clips ({int(seen.sum())} with ≥ {args.min_detections} person detections), "
            f"from the scenes that have the loop; label = its sense; encoder `detections`.\n\n"
            + markdown_table(["read-out", "train acc.", "test acc.",
                              f"test acc., ≥ {args.min_detections} detections"], rows)
            + "\n\nChance 0.5. The class-mean and naive-Bayes read-outs leave a clip without "
            "detections undecided (counted wrong), hence their low all-clips column; fused "
            "rows count windows (the ≥ column: windows with that many detections in all). "
            f"{time.perf_counter() - t0:.0f} s.")
    print(body)
    if not args.no_append:
        append_results("Loop sense from one clip (probe_sense.py)", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
