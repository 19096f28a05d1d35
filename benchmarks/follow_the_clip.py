"""Does the route follow what the robot saw? Plan on EgoMoD's prediction from each clip.

For every held-out (test) scene of a family dataset **and its circulation-reversed twin**
(every loop and path walked the other way: :func:`egomod.sim.families.reverse_scene`,
simulated and rendered like the dataset), the site's errands (office: A → B and B → A) are
planned on

* the scene's **ground-truth MoD** — all of its clips' future histograms summed — giving the
  route each errand should take (which door or corridor it passes), and
* the MoD **predicted from each clip** whose camera sees at least ``--min-people`` people
  (truth from the re-simulated crowd, :func:`egomod.probe.visible_motion`), by the checkpoint,
  by the clip-blind **Mean-MoD** of the training scenes, and by **scene retrieval**
  (:class:`egomod.baselines.SceneRetrieval`: the training scenes' MoDs weighted by a Bayesian
  posterior from the clip's person detections — a clip reader without a network) for
  comparison, and
* the clip's **own future** (its future histograms, the very target the network is trained
  to predict from it): an oracle of the training objective, what a network perfect at that
  objective would plan on.

With ``--fuse K`` the prediction for a clip averages the network's maps over that clip and the
``K − 1`` before it in time (flow and entropy averaged, directions flow-weighted): a robot that
watched for ``K`` clips (clips are ``clip_stride_s`` apart; the first ``K − 1`` clips of a scene
have no such window and are left out).

The score is the share of (clip, errand) pairs whose predicted-MoD route passes the same gate
(door, corridor) as the ground-truth route. A model that ignores the clip gives the same route
for a scene and its reversed twin, so it cannot score much above the share of errands whose
route does not depend on the sense. All MoDs are planned with the weights ``flowplan plan
--clip`` uses, :data:`flowplan.costmap.PREDICTION_WEIGHTS` (confidence falls linearly with
entropy), because a scene's summed MoD mixes both directions of its counter-flows and the
default ⅙–⅓ ramp would make it direction-blind.

    python benchmarks/follow_the_clip.py --data data/office_family \\
        --checkpoint runs/office_world_10s/best.pt --horizon 10
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import append_results, markdown_table  # noqa: E402

ERRANDS = {
    "office": {"errands": [("A", "B"), ("B", "A")], "gates": ["door_west", "door_east"]},
    "hospital": {"errands": [("A", "B"), ("B", "A"), ("entrance", "ward_8"),
                             ("ward_8", "entrance")],
                 "gates": ["service_west", "central_corridor", "service_east"]},
}
"""Per site: the errands planned and the places whose nearest one names a route's gate."""


def routes(site: str, mod, errands, gates) -> list[str]:
    from flowplan import Costmap, plan
    from flowplan.costmap import PREDICTION_WEIGHTS
    from flowplan.metrics import nearest_place

    cm = Costmap.from_map(site, mod=mod, weights=PREDICTION_WEIGHTS)
    return [nearest_place(plan(cm, a, b).path_xy, gates) for a, b in errands]


def _truth(args):
    """``(scene, visible_motion rows)``, re-simulated once and cached in ``cache``."""
    from egomod.probe import visible_motion
    from egomod.sim.dataset import Dataset

    data, scene, cache = args
    path = Path(cache) / f"{Path(data).name}__{scene}.npy"
    if path.is_file():
        return scene, np.load(path)
    rows = visible_motion(Dataset(data), scene)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npy")
    np.save(tmp, rows)
    tmp.replace(path)
    return scene, rows


def twin_dataset(ds, out: Path, *, workers: int) -> Path:
    """Simulate the reversed twins of the test scenes (cached in ``out``)."""
    import yaml

    from egomod.io import atomic_write
    from egomod.sim.dataset import DatasetConfig, generate
    from egomod.sim.families import reverse_scene

    folder = out / "twins"
    folder.mkdir(parents=True, exist_ok=True)
    for s in ds.splits["test"]:
        twin = reverse_scene(yaml.safe_load(ds.manifest["scene_files"][s]["yaml"]))
        with atomic_write(folder / f"{s}_reversed.yaml", "w") as fh:
            fh.write(yaml.safe_dump(twin, sort_keys=False))
    cfg = {**ds.config.to_dict(), "scenes": [], "family_count": 0, "scenes_dir": str(folder)}
    generate(DatasetConfig.from_dict(cfg), out / "twin_data", workers=workers, progress=True)
    return out / "twin_data"


def fuse_maps(maps: list[dict]) -> dict:
    """The network's maps of several clips as one: flow and entropy averaged, the unit
    directions summed weighted by flow and re-normalised (``(0, 0)`` where they cancel)."""
    flow = np.mean([m["flow"] for m in maps], axis=0)
    entropy = np.mean([m.get("entropy_given_motion", m["entropy"]) for m in maps], axis=0)
    d = np.sum([m["direction"] * m["flow"][None] for m in maps], axis=0)
    norm = np.hypot(d[0], d[1])
    d = np.where(norm > 0, d / np.maximum(norm, 1e-12), 0.0)
    return {"flow": flow, "entropy": entropy, "direction": d}


def _count_agreement(pred: list[str], gt: list[str], into: list[int]) -> None:
    """Add 1 to ``into[e]`` for every errand ``e`` whose predicted gate is the ground truth's."""
    for e, (p, g) in enumerate(zip(pred, gt, strict=True)):
        into[e] += int(p == g)


def evaluate_set(ds, scenes, predictor, mean_mod, horizon_s, truth, *, min_people, site,
                 errands, gates, fuse: int = 1, retrieval=None) -> list[dict]:
    """One row per scene of ``scenes`` (the test scenes of ``ds``, or every twin)."""
    from egomod.encoders import encode_dataset, load_features
    from egomod.mod import MapOfDynamics
    from egomod.predict import mod_from_normalised

    key = ds.config.horizon_key(horizon_s)
    encode_dataset(ds.path, predictor.encoder, progress=False, scenes=scenes)
    mean_routes = routes(site, mean_mod, errands, gates)
    rows = []
    for s in scenes:
        sh = ds.load_shard(s, ["poses", "t_end", "ego", "ego_offsets", key])
        gt_mod = MapOfDynamics.from_histograms(sh[key].sum(axis=0).astype(np.float64),
                                               grid=ds.grid())
        gt = routes(site, gt_mod, errands, gates)
        tokens = load_features(ds.path, predictor.encoder, s)
        order = np.argsort(sh["t_end"], kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        clips = np.flatnonzero((truth[s][:, 3] >= min_people) & (rank >= fuse - 1))
        by_model = [0] * len(errands)
        by_retrieval = [0] * len(errands)
        by_future = [0] * len(errands)
        off = sh["ego_offsets"]
        maps: dict[int, dict] = {}  # the network's maps of each clip, once: windows overlap
        for k in clips:
            window = order[rank[k] - fuse + 1:rank[k] + 1]
            if fuse == 1:
                mod = predictor.predict(None, sh["poses"][k], tokens=tokens[k])
            else:
                for j in window:
                    if j not in maps:
                        maps[j] = predictor.predict_maps(None, sh["poses"][j], tokens=tokens[j])
                mod = mod_from_normalised(
                    fuse_maps([maps[j] for j in window]), grid=predictor.grid,
                    normalisation=predictor.checkpoint["normalisation"], bins=predictor.bins)
            _count_agreement(routes(site, mod, errands, gates), gt, by_model)
            future = sum(sh[key][j].astype(np.float64) for j in window)
            _count_agreement(routes(site, MapOfDynamics.from_histograms(future, grid=ds.grid()),
                                    errands, gates), gt, by_future)
            if retrieval is not None:
                ego = np.concatenate([sh["ego"][off[j]:off[j + 1]] for j in window])
                _count_agreement(routes(site, retrieval.predict_mod(ego), errands, gates), gt,
                                 by_retrieval)
        by_mean = [int(p == g) * int(len(clips)) for p, g in zip(mean_routes, gt, strict=True)]
        rows.append({"scene": s, "gt_routes": gt, "clips": int(len(clips)),
                     "pairs": int(len(clips)) * len(errands),
                     "egomod_agree": sum(by_model), "mean_agree": sum(by_mean),
                     "retrieval_agree": sum(by_retrieval), "future_agree": sum(by_future),
                     "egomod_by_errand": by_model, "mean_by_errand": by_mean,
                     "retrieval_by_errand": by_retrieval, "future_by_errand": by_future})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path, help="a family dataset")
    ap.add_argument("--checkpoint", required=True, type=Path)
    ap.add_argument("--horizon", type=float, default=10.0)
    ap.add_argument("--min-people", type=int, default=3)
    ap.add_argument("--fuse", type=int, default=1,
                    help="average the predictions of this many consecutive clips (default 1: "
                    "each clip alone, the issue's test)")
    ap.add_argument("--work", type=Path, default=None,
                    help="where the twins are simulated (default <data>/follow_the_clip)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="write rows.json here")
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args()
    if args.fuse < 1:  # before the twins are simulated: a bad value costs nothing
        print(f"follow_the_clip: --fuse must be >= 1, got {args.fuse}", file=sys.stderr)
        return 2

    from egomod.baselines import MeanMoD, SceneRetrieval
    from egomod.maps import Site
    from egomod.predict import Predictor, mod_from_normalised
    from egomod.sim.dataset import Dataset

    t0 = time.perf_counter()
    ds = Dataset(args.data)
    site = Site.load(ds.config.site)
    spec = ERRANDS[site.name]
    gates = {g: site.places[g].xy for g in spec["gates"]}
    predictor = Predictor.from_checkpoint(args.checkpoint)
    work = args.work or (ds.path / "follow_the_clip")
    twins = Dataset(twin_dataset(ds, work, workers=args.workers))
    cache = work / "visible"
    jobs = ([(str(ds.path), s, str(cache)) for s in ds.splits["test"]]
            + [(str(twins.path), s, str(cache)) for s in twins.scenes])
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        truth = dict(tqdm(pool.map(_truth, jobs), total=len(jobs), desc="people in view",
                          unit="scene"))
    mm = MeanMoD().fit_dataset(ds, args.horizon).predict()
    norm = {"flow_scale": ds.manifest["normalisation"]["flow_scale"][f"{args.horizon:g}"],
            "entropy_scale": ds.manifest["normalisation"]["entropy_scale"]}
    mean_mod = mod_from_normalised(mm, grid=ds.grid(), normalisation=norm, bins=ds.config.bins)
    retrieval = SceneRetrieval().fit_dataset(ds, args.horizon)
    kw = dict(min_people=args.min_people, site=site.name, errands=spec["errands"], gates=gates,
              fuse=args.fuse, retrieval=retrieval)
    rows = (evaluate_set(ds, ds.splits["test"], predictor, mean_mod, args.horizon, truth, **kw)
            + evaluate_set(twins, twins.scenes, predictor, mean_mod, args.horizon, truth, **kw))
    pairs = sum(r["pairs"] for r in rows)
    ego = sum(r["egomod_agree"] for r in rows) / max(pairs, 1)
    mean = sum(r["mean_agree"] for r in rows) / max(pairs, 1)
    retr = sum(r["retrieval_agree"] for r in rows) / max(pairs, 1)
    fut = sum(r["future_agree"] for r in rows) / max(pairs, 1)
    half = len(rows) // 2
    flips = sum(1 for a, b in zip(rows[:half], rows[half:], strict=True)
                if a["gt_routes"] != b["gt_routes"])
    # the sense-dependent (clip, errand) pairs: the errand's ground-truth route differs
    # between the scene and its twin, so no clip-blind MoD can be right on both
    dep = {"pairs": 0, "egomod": 0, "mean": 0, "retrieval": 0, "future": 0}
    for a, b in zip(rows[:half], rows[half:], strict=True):
        for e in range(len(spec["errands"])):
            if a["gt_routes"][e] != b["gt_routes"][e]:
                for r in (a, b):
                    dep["pairs"] += r["clips"]
                    dep["egomod"] += r["egomod_by_errand"][e]
                    dep["mean"] += r["mean_by_errand"][e]
                    dep["retrieval"] += r["retrieval_by_errand"][e]
                    dep["future"] += r["future_by_errand"][e]
    d_ego = dep["egomod"] / max(dep["pairs"], 1)
    d_mean = dep["mean"] / max(dep["pairs"], 1)
    d_retr = dep["retrieval"] / max(dep["pairs"], 1)
    d_fut = dep["future"] / max(dep["pairs"], 1)
    fused = ("" if args.fuse == 1 else f" Predictions fused over {args.fuse} consecutive clips "
             f"({args.fuse * ds.config.clip_stride_s:g} s of the scene).")
    body = (f"Dataset `{args.data}`, checkpoint `{args.checkpoint}` ({args.horizon:g} s): "
            f"{len(rows) // 2} test scenes and their reversed twins; errands "
            f"{', '.join(f'{a} → {b}' for a, b in spec['errands'])}; clips that see ≥ "
            f"{args.min_people} people: {sum(r['clips'] for r in rows)} ({pairs} clip-errand "
            f"pairs). In {flips} of the {len(rows) // 2} pairs of twins the ground-truth routes "
            f"differ.{fused}\n\n"
            + markdown_table(["MoD planned on", "same gate as the ground truth: all pairs",
                              f"sense-dependent pairs ({dep['pairs']})"],
                             [("EgoMoD, predicted from each clip" if args.fuse == 1 else
                               f"EgoMoD, fused over {args.fuse} clips", f"{ego:.1%}",
                               f"{d_ego:.1%}"),
                              ("Mean-MoD (clip-blind)", f"{mean:.1%}", f"{d_mean:.1%}"),
                              (f"scene retrieval over the {len(ds.splits['train'])} training "
                               f"scenes (no network)", f"{retr:.1%}", f"{d_retr:.1%}"),
                              (f"the clip's own {args.horizon:g} s future (the training "
                               "target: an oracle)" if args.fuse == 1 else
                               f"the {args.fuse} clips' own futures, summed (an oracle)",
                               f"{fut:.1%}", f"{d_fut:.1%}")])
            + "\n\nSense-dependent: the errand's ground-truth route differs between the scene "
            "and its reversed twin (a clip-blind MoD is right on at most half of those). "
            f"Target ≥ 80 % (all pairs). {time.perf_counter() - t0:.0f} s.")
    print(body)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "rows.json").write_text(json.dumps(rows, indent=1))
    if not args.no_append:
        append_results("Follow the clip (follow_the_clip.py)", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
