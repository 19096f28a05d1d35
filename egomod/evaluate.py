"""The paper's Table I (baselines × horizons × local/global) and Table II (input ablation).

``egomod evaluate --data data/hospital --checkpoint 10=runs/h10/best.pt --checkpoint
20=runs/h20/best.pt --out benchmarks/results/hospital`` scores, on the dataset's held-out
test scene (never seen in training):

* **EgoMoD** (each horizon's checkpoint), **Mean-MoD** (per-cell training average, no input)
  and **Local-StefMap** (the robot's own detections, inside its field of view only) —
  :mod:`egomod.baselines`;
* at every horizon, **local** (cells in the robot's field of view at the clip's end, the
  dataset's ``fov``) and **global** (the whole map) — :func:`egomod.metrics.evaluate_maps`,
  flow/entropy errors on the normalised maps × 100 (see ``docs/metrics.md``);
* the **input ablation** of Table II on the first horizon, global scope, with the vision
  tokens or the pose of every test sample replaced (``no_motion``: the tokens of the test
  clip whose view holds no person and the least image motion; ``motion``: those of the clip
  that sees the most people; ``static``: a clip of one frame repeated 8 times; ``OOD``: a
  clip from another site (the office), rendered on the fly; ``pose random``: uniform over the
  map with a random heading; ``pose initial``: the test scene's first pose).

It writes ``table1.md/.csv/.json``, ``table2.md/.csv/.json``, ``qualitative.png`` and
``ood_statistics.md`` (the per-scene split statistics of the manifest), each headed by the
command and the git SHA.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shlex
import sys
from pathlib import Path

import numpy as np

from egomod.errors import CheckpointError, InvalidArgumentError
from egomod.io import atomic_write, git_sha
from egomod.metrics import METRIC_NAMES, evaluate_maps, format_metric

SCALE = 100.0
"""Flow and entropy errors are reported on the normalised maps × 100 (the paper's unit)."""

TABLE1_COLUMNS = ["horizon", "scope", "method", *METRIC_NAMES]
TABLE2_COLUMNS = ["ablation", "flow_mae", "entropy_mae", "dir_acc", "ecr"]


def _predict_tokens(model, tokens: np.ndarray, poses: np.ndarray, batch: int = 64) -> dict:
    """Run the network over (K, N, D) tokens and (K, 7) poses; normalised maps out."""
    import torch

    outs: dict[str, list] = {"flow": [], "entropy": [], "direction": []}
    model.eval()
    with torch.no_grad():
        for s in range(0, len(tokens), batch):
            o = model(torch.from_numpy(np.ascontiguousarray(tokens[s:s + batch])),
                      torch.from_numpy(np.ascontiguousarray(poses[s:s + batch])))
            for k in outs:
                outs[k].append(o[k].numpy())
    return {k: np.concatenate(v) for k, v in outs.items()}


def _test_inputs(ds, encoder, horizon_s: float, *, frames: bool = False) -> dict:
    from egomod.encoders import encode_dataset, load_features
    from egomod.train import targets_from_histograms

    encode_dataset(ds.path, encoder, progress=False)
    test = ds.test_scene
    if test is None:
        raise InvalidArgumentError(f"{ds.path}: the manifest names no held-out test scene")
    key = ds.config.horizon_key(horizon_s)
    scale = float(ds.manifest["normalisation"]["flow_scale"][f"{horizon_s:g}"])
    keys = ["poses", key, "fov", "ego", "ego_offsets"] + (["frames"] if frames else [])
    sh = ds.load_shard(test, keys)
    return {
        "tokens": load_features(ds.path, encoder, test),
        "poses": sh["poses"].astype(np.float32),
        "gt": targets_from_histograms(sh[key], flow_scale=scale, bins=ds.config.bins),
        "fov": sh["fov"],
        "ego": sh["ego"],
        "ego_offsets": sh["ego_offsets"],
        "frames": sh.get("frames"),
    }


def _methods(ds, horizon_s: float, predictor, inputs: dict) -> dict[str, dict]:
    from egomod.baselines import LocalStefMap, MeanMoD

    k = len(inputs["poses"])
    out = {
        "Mean-MoD": MeanMoD().fit_dataset(ds, horizon_s).predict(k),
        "Local-StefMap": LocalStefMap.for_dataset(ds, horizon_s).predict_batch(
            inputs["ego"], inputs["ego_offsets"], inputs["fov"]),
    }
    if predictor is not None:
        out["EgoMoD (ours)"] = _predict_tokens(predictor.model, inputs["tokens"], inputs["poses"])
    return out


def table1(ds, predictors: dict[float, object]) -> list[dict]:
    """Rows of Table I: every horizon × {local, global} × method."""
    rows = []
    for h in ds.config.horizons_s:
        pred = predictors.get(float(h))
        enc = pred.encoder if pred is not None else _default_encoder()
        inputs = _test_inputs(ds, enc, float(h))
        for scope, mask in (("Local", inputs["fov"]), ("Global", None)):
            for method, maps in _methods(ds, float(h), pred, inputs).items():
                m = evaluate_maps(maps, inputs["gt"], mask=mask, scale=SCALE)
                rows.append({"horizon": f"{h:g} s", "scope": scope, "method": method, **m})
    return rows


def _default_encoder():
    from egomod.encoders import make_encoder

    return make_encoder("flowstats")


def _ood_clip(encoder, frame_size) -> np.ndarray:
    """Tokens of a clip from another site (the office) — out of distribution for the hospital."""
    from egomod.sim.preview import make_episode

    ep = make_episode("office", duration_s=2.0, fps=3.5, seed=7)
    frames = ep.frames[:8]
    h, w = frame_size
    if frames.shape[1:3] != (h, w):
        import cv2

        frames = np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA) for f in frames])
    return encoder.encode(frames)


def table2(ds, predictor, horizon_s: float, *, seed: int = 0) -> list[dict]:
    """Rows of Table II (global scope, one horizon): the model with one input replaced."""
    inputs = _test_inputs(ds, predictor.encoder, horizon_s, frames=True)
    tokens, poses, gt = inputs["tokens"], inputs["poses"], inputs["gt"]
    k = len(poses)
    n_ego = np.diff(inputs["ego_offsets"])
    # image motion of each clip: |tokens| of flowstats' motion channels 0-8 (docs/encoders.md)
    motion = np.abs(tokens[..., :9]).sum(axis=(1, 2))
    empty = np.flatnonzero(n_ego == 0)
    idx_no_motion = int(empty[np.argmin(motion[empty])]) if len(empty) else int(np.argmin(motion))
    idx_motion = int(np.argmax(n_ego))
    last = inputs["frames"][idx_motion, -1]
    static = predictor.encoder.encode(np.repeat(last[None], predictor.frames, axis=0))
    ood = _ood_clip(predictor.encoder, inputs["frames"].shape[2:4])
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = ds.grid().bounds
    yaw = rng.uniform(-math.pi, math.pi, k)
    random_pose = np.zeros_like(poses)
    random_pose[:, 0] = rng.uniform(xmin, xmax, k)
    random_pose[:, 1] = rng.uniform(ymin, ymax, k)
    random_pose[:, 5], random_pose[:, 6] = np.sin(yaw / 2), np.cos(yaw / 2)
    variants = {
        "baseline": (tokens, poses),
        "vision: no_motion": (np.repeat(tokens[idx_no_motion][None], k, 0), poses),
        "vision: motion": (np.repeat(tokens[idx_motion][None], k, 0), poses),
        "vision: static": (np.repeat(static[None], k, 0), poses),
        "vision: OOD": (np.repeat(ood[None], k, 0), poses),
        "pose: random": (tokens, random_pose),
        "pose: initial": (tokens, np.repeat(poses[:1], k, 0)),
    }
    rows = []
    for name, (t, p) in variants.items():
        m = evaluate_maps(_predict_tokens(predictor.model, t.astype(np.float32),
                                          p.astype(np.float32)), gt, scale=SCALE)
        rows.append({"ablation": name, **{c: m[c] for c in TABLE2_COLUMNS[1:]}})
    return rows


# ---------------------------------------------------------------------- writing
def _header(title: str, command: str) -> str:
    return f"# {title}\n\nCommand: `{command}`  \nGit SHA: `{git_sha() or 'unknown'}`\n"


def markdown_table1(rows: list[dict], *, test_scene: str) -> str:
    head = ("| Horizon | Observability | Method | Flow MSE ↓ | Flow MAE ↓ | Flow SSIM ↑ | "
            "Entropy MSE ↓ | Entropy MAE ↓ | Entropy SSIM ↑ | Dir. Acc ↑ | Dir. IoU ↑ | ECR ↑ |")
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        vals = " | ".join(format_metric(r[c]) for c in METRIC_NAMES)
        lines.append(f"| {r['horizon']} | {r['scope']} | {r['method']} | {vals} |")
    note = (f"\nHeld-out test scene: `{test_scene}`. Flow and entropy MSE/MAE on the normalised "
            f"maps × {SCALE:g} (flow / flow_scale, entropy / log B); SSIM, accuracy, IoU, ECR "
            "unitless. Local = the robot's field of view at the clip's end. \"–\" = not "
            "available (Local-StefMap predicts nothing outside its view).\n")
    return "\n".join(lines) + "\n" + note


def markdown_table2(rows: list[dict], *, horizon: str) -> str:
    lines = ["| Ablation | Flow MAE ↓ | Entropy MAE ↓ | Direction Acc ↑ | ECR ↑ |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['ablation']} | " + " | ".join(format_metric(r[c])
                                                          for c in TABLE2_COLUMNS[1:]) + " |")
    return "\n".join(lines) + f"\n\nGlobal scope, horizon {horizon}, EgoMoD with one input " \
                              "replaced for every test sample (see egomod/evaluate.py).\n"


def _write_csv(path: Path, rows: list[dict], columns: list[str]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns)
    w.writeheader()
    for r in rows:
        w.writerow({c: r[c] for c in columns})
    with atomic_write(path, "w") as fh:
        fh.write(buf.getvalue())


def _write_json(path: Path, payload) -> None:
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return v

    with atomic_write(path, "w") as fh:
        json.dump(json.loads(json.dumps(payload, default=float), parse_constant=lambda c: None),
                  fh, indent=1, default=clean)


def qualitative_figure(ds, predictor, horizon_s: float, *, n: int = 3):
    """GT vs predicted flow, entropy and direction for ``n`` test samples (a matplotlib figure)."""
    from egomod.viz import _pyplot

    plt = _pyplot()
    inputs = _test_inputs(ds, predictor.encoder, horizon_s)
    idx = np.linspace(0, len(inputs["poses"]) - 1, n).round().astype(int)
    pred = _predict_tokens(predictor.model, inputs["tokens"][idx], inputs["poses"][idx])
    gt = {k: v[idx] for k, v in inputs["gt"].items()}
    g = ds.grid()
    ext = g.extent
    fig, axes = plt.subplots(n, 6, figsize=(18, 4.2 * n), constrained_layout=True, squeeze=False)
    for r in range(n):
        for c, (name, src) in enumerate((("GT", gt), ("EgoMoD", pred))):
            flow = src["flow"][r]
            axes[r, c].imshow(flow, origin="lower", extent=ext, cmap="viridis", vmin=0, vmax=1)
            axes[r, c].set_title(f"sample {idx[r]}: {name} flow")
            axes[r, 2 + c].imshow(src["entropy"][r], origin="lower", extent=ext, cmap="magma",
                                  vmin=0, vmax=1)
            axes[r, 2 + c].set_title(f"{name} entropy / log B")
            ax = axes[r, 4 + c]
            show = gt["valid"][r] if name == "GT" else pred["flow"][r] >= 0.05
            # direction as colour (hue = heading): arrows are invisible on a 56 m map this size
            ang = np.arctan2(src["direction"][r, 1], src["direction"][r, 0])
            rgba = plt.get_cmap("hsv")((ang % (2 * np.pi)) / (2 * np.pi))
            rgba[..., 3] = show
            ax.imshow(rgba, origin="lower", extent=ext, interpolation="nearest")
            ax.set_title(f"{name} direction (hue = heading)")
        px, py = inputs["poses"][idx[r], :2]
        for ax in axes[r]:
            ax.set_aspect("equal")
            ax.plot(px, py, "r^", ms=8)
    fig.suptitle(f"Test scene {ds.test_scene}, horizon {horizon_s:g} s (red triangle: robot at "
                 "clip end; direction hue: east red, north green, west cyan, south violet)")
    return fig


def evaluate(data_dir, checkpoints: dict[float, str | os.PathLike], out_dir, *,
             ablation_horizon: float | None = None, qualitative: bool = True,
             command: str | None = None) -> dict:
    """Write Table I, Table II, the qualitative figure and the OOD statistics; return rows.

    ``command`` is the command line recorded in every output's header (default: this
    process's ``sys.argv``).
    """
    if command is None:
        command = " ".join(shlex.quote(a) for a in sys.argv)
    from egomod.predict import Predictor
    from egomod.sim.dataset import Dataset
    from egomod.viz import save_figure

    ds = Dataset(data_dir)
    grid = ds.grid()
    predictors = {}
    for h, path in checkpoints.items():
        p = Predictor.from_checkpoint(path, grid=grid)
        if float(p.checkpoint.get("horizon_s")) != float(h):
            raise CheckpointError(f"{path}: trained for {p.checkpoint.get('horizon_s')} s, "
                                  f"not {h:g} s")
        if p.checkpoint.get("test_scene") != ds.test_scene:
            raise CheckpointError(f"{path}: trained with test scene "
                                  f"{p.checkpoint.get('test_scene')!r}, not {ds.test_scene!r}")
        predictors[float(h)] = p
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows1 = table1(ds, predictors)
    with atomic_write(out / "table1.md", "w") as fh:
        fh.write(_header(f"Table I — EgoMoD vs baselines on the held-out {ds.manifest['site']} "
                         "scene", command) + "\n"
                 + markdown_table1(rows1, test_scene=ds.test_scene))
    _write_csv(out / "table1.csv", rows1, TABLE1_COLUMNS)
    _write_json(out / "table1.json", {"command": command, "git_sha": git_sha(),
                                      "test_scene": ds.test_scene, "rows": rows1})
    result = {"table1": rows1}
    h_ab = float(ablation_horizon if ablation_horizon is not None else min(predictors or [0]))
    if h_ab in predictors:
        rows2 = table2(ds, predictors[h_ab], h_ab)
        with atomic_write(out / "table2.md", "w") as fh:
            fh.write(_header("Table II — input ablation", command) + "\n"
                     + markdown_table2(rows2, horizon=f"{h_ab:g} s"))
        _write_csv(out / "table2.csv", rows2, TABLE2_COLUMNS)
        _write_json(out / "table2.json", {"command": command, "git_sha": git_sha(),
                                          "horizon_s": h_ab, "rows": rows2})
        result["table2"] = rows2
        if qualitative:
            save_figure(qualitative_figure(ds, predictors[h_ab], h_ab), out / "qualitative.png")
    stats = ds.manifest["split_statistics"]
    lines = ["| scene | flow std | mean corr | |", "|---|---|---|---|"]
    for s in ds.scenes:
        mark = "held-out test scene" if s == ds.test_scene else ""
        lines.append(f"| {s} | {stats[s]['flow_std']:.3f} | {stats[s]['mean_corr']:.3f} | {mark} |")
    with atomic_write(out / "ood_statistics.md", "w") as fh:
        fh.write(_header("Per-scene OOD statistics (paper §V-C)", command) + "\n"
                 + "\n".join(lines) + "\n")
    return result
