"""The paper's Table I (baselines × horizons × local/global) and Table II (input ablation).

``egomod evaluate --data data/hospital_family --checkpoint 10=runs/h10/best.pt --checkpoint
20=runs/h20/best.pt --out benchmarks/results/hospital`` scores, on **every held-out test
scene** of the dataset (its ``test`` split: whole scenes never seen in training, 20 in a
family dataset), the mean and the spread (standard deviation) over scenes of each scene's
score:

* **EgoMoD** (each horizon's checkpoint), **Mean-MoD** (per-cell average of the training
  scenes, no input) and **Local-StefMap** (the robot's own detections, inside its field of
  view only) — :mod:`egomod.baselines`;
* at every horizon, **local** (cells in the robot's field of view at the clip's end, the
  dataset's ``fov``) and **global** (the whole map) — :func:`egomod.metrics.evaluate_maps`,
  flow/entropy errors on the normalised maps × 100 (see ``docs/metrics.md``); direction
  accuracy two ways (over ground-truth motion cells, and over all cells);
* the **input ablation** of Table II on the first horizon, global scope, with the vision
  tokens or the pose of every test sample replaced (``no_motion``: a clip in which the robot
  sees nobody — for a world encoder the clip without its detections, for a video encoder the
  test clip whose view holds no person and the least image motion; ``motion``: the tokens of
  the scene's clip that sees the most people; ``other scene``: each clip's tokens from a
  random clip of another test scene; ``static``: a clip of one frame repeated 8 times;
  ``OOD``: a clip from another site (the office), rendered on the fly — these two for video
  encoders only; ``pose random``: uniform over the map with a random heading; ``pose
  initial``: the scene's first pose), with each ablation's effect on flow MSE and direction
  accuracy as a mean change and a paired effect size over scenes.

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
TABLE2_METRICS = ("flow_mse", "flow_mae", "entropy_mae", "dir_acc", "dir_acc_all", "ecr")
EFFECT_METRICS = ("flow_mse", "dir_acc", "dir_acc_all")
TABLE1_COLUMNS = TABLE1_COLUMNS + ["scenes"] + [f"{m}_sd" for m in METRIC_NAMES]
TABLE2_COLUMNS = (["ablation", "scenes", *TABLE2_METRICS]
                  + [f"{m}_sd" for m in TABLE2_METRICS]
                  + [f"{m}_{k}" for m in EFFECT_METRICS for k in ("delta", "effect")])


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


def _scene_inputs(ds, encoder, horizon_s: float, scene: str, *, frames: bool = False) -> dict:
    """One test scene's tokens, poses, normalised targets, view and detections."""
    from egomod.encoders import load_features
    from egomod.train import targets_from_histograms

    key = ds.config.horizon_key(horizon_s)
    scale = float(ds.manifest["normalisation"]["flow_scale"][f"{horizon_s:g}"])
    keys = ["poses", key, "fov", "ego", "ego_offsets", "frame_poses"] + (
        ["frames"] if frames else [])
    sh = ds.load_shard(scene, keys)
    return {
        "scene": scene,
        "tokens": load_features(ds.path, encoder, scene),
        "poses": sh["poses"].astype(np.float32),
        "gt": targets_from_histograms(sh[key], flow_scale=scale, bins=ds.config.bins),
        "fov": sh["fov"],
        "ego": sh["ego"],
        "ego_offsets": sh["ego_offsets"],
        "frame_poses": sh.get("frame_poses"),
        "frames": sh.get("frames"),
    }


def test_scenes(ds) -> list[str]:
    """The held-out scenes scored: the dataset's test split (by whole scene)."""
    scenes = list(ds.splits["test"])
    if not scenes:
        raise InvalidArgumentError(f"{ds.path}: the manifest names no held-out test scene")
    return scenes


def _methods(predictor, inputs: dict, mean_mod, stefmap) -> dict[str, dict]:
    k = len(inputs["poses"])
    out = {
        "Mean-MoD": mean_mod.predict(k),
        "Local-StefMap": stefmap.predict_batch(inputs["ego"], inputs["ego_offsets"],
                                               inputs["fov"]),
    }
    if predictor is not None:
        out["EgoMoD (ours)"] = _predict_tokens(predictor.model, inputs["tokens"], inputs["poses"])
    return out


def _summary(per_scene: list[dict], names) -> dict:
    """Mean and spread (sample standard deviation) over scenes of each metric."""
    out: dict = {"scenes": len(per_scene)}
    for m in names:
        v = np.array([r[m] for r in per_scene], dtype=np.float64)
        v = v[np.isfinite(v)]
        out[m] = float(v.mean()) if len(v) else float("nan")
        out[f"{m}_sd"] = float(v.std(ddof=1)) if len(v) > 1 else float("nan")
    return out


def table1(ds, predictors: dict[float, object], *, progress: bool = False) -> list[dict]:
    """Rows of Table I: every horizon × {local, global} × method, each the mean (and the
    standard deviation, ``<metric>_sd``) over the held-out test scenes of the per-scene score
    (a scene's score: the mean over its clips)."""
    from egomod.baselines import LocalStefMap, MeanMoD
    from egomod.encoders import encode_dataset

    scenes = test_scenes(ds)
    rows = []
    for h in ds.config.horizons_s:
        pred = predictors.get(float(h))
        enc = pred.encoder if pred is not None else _default_encoder()
        encode_dataset(ds.path, enc, progress=False, scenes=scenes)
        mean_mod = MeanMoD().fit_dataset(ds, float(h))
        stefmap = LocalStefMap.for_dataset(ds, float(h))
        per: dict[tuple[str, str], list[dict]] = {}
        for s in _progress(scenes, progress, f"Table I, {h:g} s"):
            inputs = _scene_inputs(ds, enc, float(h), s)
            methods = _methods(pred, inputs, mean_mod, stefmap)
            for scope, mask in (("Local", inputs["fov"]), ("Global", None)):
                for method, maps in methods.items():
                    m = evaluate_maps(maps, inputs["gt"], mask=mask, scale=SCALE)
                    per.setdefault((scope, method), []).append(m)
        for (scope, method), ms in per.items():
            rows.append({"horizon": f"{h:g} s", "scope": scope, "method": method,
                         **_summary(ms, METRIC_NAMES)})
    return rows


def _progress(items, on: bool, desc: str):
    if not on:
        return items
    from tqdm import tqdm

    return tqdm(items, desc=desc, unit="scene")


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


def _empty_clip_tokens(encoder, inputs: dict) -> np.ndarray | None:
    """Tokens of a clip in which the robot sees nobody: for an encoder of the person
    detections, the scene's first clip with its detections removed; ``None`` for one that
    reads the frames (a video encoder, ``egoflow``: the test clip without detections and with
    the least motion in its tokens' first nine channels is used instead — ``flowstats``'
    motion channels, ``egoflow``'s heading bins and count)."""
    if "ego" not in encoder.inputs:
        return None
    batch = {"ego": [np.zeros((0, 4))]}
    if "frame_poses" in encoder.inputs:
        batch["frame_poses"] = inputs["frame_poses"][:1]
    if "frames" in encoder.inputs:
        batch["frames"] = inputs["frames"][:1]
    return encoder.encode_inputs(batch)[0]


ABLATIONS = ("baseline", "vision: no_motion", "vision: motion", "vision: other scene",
             "vision: static", "vision: OOD", "pose: random", "pose: initial")
"""Table II's rows. ``static`` and ``OOD`` replace the frames, so they exist only for a
video encoder (``flowstats``, ``vjepa2``)."""


def _is_video_encoder(encoder) -> bool:
    """Whether ``encoder`` reads the frames alone (``flowstats``, ``vjepa2``): the encoders the
    frame ablations (``static``, ``OOD``) are for."""
    return tuple(encoder.inputs) == ("frames",)


def _ablation_inputs(ds, predictor, inputs: dict, other_tokens: np.ndarray, rng
                     ) -> dict[str, tuple]:
    """Each ablation's (tokens, poses) for one test scene."""
    tokens, poses = inputs["tokens"], inputs["poses"]
    k = len(poses)
    enc = predictor.encoder
    n_ego = np.diff(inputs["ego_offsets"])
    idx_motion = int(np.argmax(n_ego))
    empty = _empty_clip_tokens(enc, inputs)
    if empty is None:
        # image motion of each clip: |tokens| of flowstats' motion channels 0-8
        motion = np.abs(tokens[..., :9]).sum(axis=(1, 2))
        none = np.flatnonzero(n_ego == 0)
        i0 = int(none[np.argmin(motion[none])]) if len(none) else int(np.argmin(motion))
        empty = tokens[i0]
    xmin, ymin, xmax, ymax = ds.grid().bounds
    yaw = rng.uniform(-math.pi, math.pi, k)
    random_pose = np.zeros_like(poses)
    random_pose[:, 0] = rng.uniform(xmin, xmax, k)
    random_pose[:, 1] = rng.uniform(ymin, ymax, k)
    random_pose[:, 5], random_pose[:, 6] = np.sin(yaw / 2), np.cos(yaw / 2)
    variants = {
        "baseline": (tokens, poses),
        "vision: no_motion": (np.repeat(empty[None], k, 0), poses),
        "vision: motion": (np.repeat(tokens[idx_motion][None], k, 0), poses),
        # each clip's tokens from a clip of another test scene (another crowd), same pose
        "vision: other scene": (other_tokens[rng.integers(0, len(other_tokens), k)], poses),
    }
    if _is_video_encoder(enc) and inputs["frames"] is not None:
        last = inputs["frames"][idx_motion, -1]
        static = enc.encode(np.repeat(last[None], predictor.frames, axis=0))
        ood = _ood_clip(enc, inputs["frames"].shape[2:4])
        variants["vision: static"] = (np.repeat(static[None], k, 0), poses)
        variants["vision: OOD"] = (np.repeat(ood[None], k, 0), poses)
    variants["pose: random"] = (tokens, random_pose)
    variants["pose: initial"] = (tokens, np.repeat(poses[:1], k, 0))
    return variants


def table2(ds, predictor, horizon_s: float, *, seed: int = 0, progress: bool = False
           ) -> list[dict]:
    """Rows of Table II (global scope, one horizon): the model with one input replaced.

    Each row: the mean and spread over the test scenes of each metric, and for flow MSE and
    both direction accuracies the **effect** of the ablation: the mean over scenes of the
    per-scene change from the baseline (``<metric>_delta``) and its standardised size
    (``<metric>_effect``: mean change / standard deviation of the change, the paired
    Cohen's d_z; |d| ≥ 0.8 is a large effect).
    """
    from egomod.encoders import encode_dataset, load_features

    scenes = test_scenes(ds)
    encode_dataset(ds.path, predictor.encoder, progress=False, scenes=scenes)
    frames = _is_video_encoder(predictor.encoder)  # for the static / OOD ablations
    rng = np.random.default_rng(seed)
    per: dict[str, list[dict]] = {}
    for i, s in enumerate(_progress(scenes, progress, "Table II")):
        inputs = _scene_inputs(ds, predictor.encoder, horizon_s, s, frames=frames)
        other = scenes[(i + 1) % len(scenes)]  # the scene itself if it is the only one
        other_tokens = load_features(ds.path, predictor.encoder, other)
        for name, (t, p) in _ablation_inputs(ds, predictor, inputs, other_tokens,
                                             rng).items():
            m = evaluate_maps(_predict_tokens(predictor.model, t.astype(np.float32),
                                              p.astype(np.float32)), inputs["gt"], scale=SCALE)
            per.setdefault(name, []).append(m)
    rows = []
    base = per["baseline"]
    for name in ABLATIONS:
        if name not in per:
            continue
        row = {"ablation": name, **_summary(per[name], TABLE2_METRICS)}
        for m in EFFECT_METRICS:
            d = np.array([a[m] - b[m] for a, b in zip(per[name], base, strict=True)])
            d = d[np.isfinite(d)]
            row[f"{m}_delta"] = float(d.mean()) if len(d) else float("nan")
            sd = float(d.std(ddof=1)) if len(d) > 1 else float("nan")
            row[f"{m}_effect"] = (float(d.mean() / sd) if sd and math.isfinite(sd) and sd > 0
                                  else float("nan"))
        rows.append(row)
    return rows


# ---------------------------------------------------------------------- writing
def _header(title: str, command: str) -> str:
    return f"# {title}\n\nCommand: `{command}`  \nGit SHA: `{git_sha() or 'unknown'}`\n"


def _pm(row: dict, key: str) -> str:
    """``mean ± sd`` of one metric (the sd over scenes), "–" where not available."""
    m, sd = row.get(key), row.get(f"{key}_sd")
    if m is None or not math.isfinite(m):
        return "–"
    if sd is None or not math.isfinite(sd):
        return format_metric(m)
    return f"{format_metric(m)} ± {format_metric(sd)}"


def markdown_table1(rows: list[dict], *, scenes: list[str]) -> str:
    head = ("| Horizon | Observability | Method | Flow MSE ↓ | Flow MAE ↓ | Flow SSIM ↑ | "
            "Entropy MSE ↓ | Entropy MAE ↓ | Entropy SSIM ↑ | Dir. Acc ↑ | Dir. IoU ↑ | ECR ↑ | "
            "Dir. Acc (all cells) ↑ |")
    lines = [head, "|" + "---|" * 13]
    for r in rows:
        vals = " | ".join(_pm(r, c) for c in METRIC_NAMES)
        lines.append(f"| {r['horizon']} | {r['scope']} | {r['method']} | {vals} |")
    note = (f"\nMean ± standard deviation over the {len(scenes)} held-out test scenes (whole "
            f"scenes never seen in training: {', '.join(f'`{s}`' for s in scenes)}); a "
            "scene's score is the mean over its clips. Flow and entropy MSE/MAE on the "
            f"normalised maps × {SCALE:g} (flow / flow_scale, entropy / log B); SSIM, accuracy, "
            "IoU, ECR unitless. Local = the robot's field of view at the clip's end. Dir. Acc: "
            "over the cells with ground-truth motion; all cells: over every cell, \"no motion\" "
            "a class of its own (a prediction has motion where its normalised flow ≥ 0.05). "
            "\"–\" = not available (Local-StefMap predicts nothing outside its view).\n")
    return "\n".join(lines) + "\n" + note


def markdown_table2(rows: list[dict], *, horizon: str, scenes: int) -> str:
    lines = ["| Ablation | Flow MSE ↓ | Flow MAE ↓ | Entropy MAE ↓ | Dir. Acc ↑ | "
             "Dir. Acc (all) ↑ | ECR ↑ | Δ flow MSE (d) | Δ Dir. Acc (d) | Δ Dir. Acc all (d) |",
             "|---|" + "---|" * 9]
    for r in rows:
        eff = []
        for m in EFFECT_METRICS:
            d, e = r[f"{m}_delta"], r[f"{m}_effect"]
            eff.append("" if r["ablation"] == "baseline" else
                       f"{d:+.3f} ({e:+.2f})" if math.isfinite(e) else
                       (f"{d:+.3f}" if math.isfinite(d) else "–"))
        lines.append(f"| {r['ablation']} | " + " | ".join(_pm(r, c) for c in TABLE2_METRICS)
                     + " | " + " | ".join(eff) + " |")
    return "\n".join(lines) + (
        f"\n\nGlobal scope, horizon {horizon}, over {scenes} held-out test scenes: EgoMoD with "
        "one input replaced for every test sample (see egomod/evaluate.py). Δ: the mean over "
        "scenes of the per-scene change from the baseline; (d): that change over its standard "
        "deviation across scenes (paired Cohen's d_z; |d| ≥ 0.8 is large). \"static\" and "
        "\"OOD\" replace the frames and exist only for a video encoder.\n")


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
    inputs = _scene_inputs(ds, predictor.encoder, horizon_s, test_scenes(ds)[0])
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
    fig.suptitle(f"Test scene {test_scenes(ds)[0]}, horizon {horizon_s:g} s (red triangle: "
                 "robot at clip end; direction hue: east red, north green, west cyan, south "
                 "violet)")
    return fig


def evaluate(data_dir, checkpoints: dict[float, str | os.PathLike], out_dir, *,
             ablation_horizon: float | None = None, qualitative: bool = True,
             command: str | None = None, progress: bool = False) -> dict:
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
        trained = (p.checkpoint.get("splits") or {}).get("train")
        leak = sorted(set(trained or []) & set(test_scenes(ds)))
        if leak:
            raise CheckpointError(f"{path}: trained on test scene(s) {leak[:3]} of {ds.path}")
        if trained is None and p.checkpoint.get("test_scene") != ds.test_scene:
            raise CheckpointError(f"{path}: trained with test scene "
                                  f"{p.checkpoint.get('test_scene')!r}, not {ds.test_scene!r}")
        predictors[float(h)] = p
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scenes = test_scenes(ds)
    rows1 = table1(ds, predictors, progress=progress)
    with atomic_write(out / "table1.md", "w") as fh:
        fh.write(_header(f"Table I — EgoMoD vs baselines on the held-out {ds.manifest['site']} "
                         "scenes", command) + "\n"
                 + markdown_table1(rows1, scenes=scenes))
    _write_csv(out / "table1.csv", rows1, TABLE1_COLUMNS)
    _write_json(out / "table1.json", {"command": command, "git_sha": git_sha(),
                                      "test_scene": ds.test_scene, "test_scenes": scenes,
                                      "rows": rows1})
    result = {"table1": rows1}
    h_ab = float(ablation_horizon if ablation_horizon is not None else min(predictors or [0]))
    if h_ab in predictors:
        rows2 = table2(ds, predictors[h_ab], h_ab, progress=progress)
        with atomic_write(out / "table2.md", "w") as fh:
            fh.write(_header("Table II — input ablation", command) + "\n"
                     + markdown_table2(rows2, horizon=f"{h_ab:g} s", scenes=len(scenes)))
        _write_csv(out / "table2.csv", rows2, TABLE2_COLUMNS)
        _write_json(out / "table2.json", {"command": command, "git_sha": git_sha(),
                                          "horizon_s": h_ab, "rows": rows2})
        result["table2"] = rows2
        if qualitative:
            save_figure(qualitative_figure(ds, predictors[h_ab], h_ab), out / "qualitative.png")
    stats = ds.manifest["split_statistics"]
    lines = ["| scene | flow std | mean corr | |", "|---|---|---|---|"]
    for s in ds.scenes:
        mark = ("held-out test scene (the paper's)" if s == ds.test_scene else
                "held-out test scene" if s in scenes else "")
        lines.append(f"| {s} | {stats[s]['flow_std']:.3f} | {stats[s]['mean_corr']:.3f} | {mark} |")
    with atomic_write(out / "ood_statistics.md", "w") as fh:
        fh.write(_header("Per-scene OOD statistics (paper §V-C)", command) + "\n"
                 + "\n".join(lines) + "\n")
    return result
