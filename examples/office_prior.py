"""Reproduce the office's shipped EgoMoD model, its two sample clips and its default MoD.

    python examples/office_prior.py            # ~20 min on a 2-core CPU (data + training)

1. simulates the office scene family (100 scenes drawn from ``maps/office/flows.yaml``, seed 0,
   60 clips each; split by whole scene 66 / 14 / 20) into ``data/office_family``;
2. trains EgoMoD (``world`` preset: the robot's person detections on a world token grid, on
   top of the training scenes' prior; horizon 10 s, 8 epochs, batch 16, lr 2e-3) into
   ``runs/office_world_10s`` and ships its ``best.pt`` (lowest validation loss, optimiser
   state stripped) as ``maps/office/egomod_world_10s.pt``;
3. picks two sample clips of opposite circulation, by a rule that does not look at the
   model: among the held-out test scenes whose only flow is the door loop, for each sense
   the scene with the most people (first by name on a tie), and of its clips the one whose
   view holds the most person detections. They are shipped as
   ``maps/office/clip_loop_forward.npz`` (the loop runs east along the corridor, up through
   the east door, west across the room and down through the west door) and
   ``maps/office/clip_loop_reverse.npz`` (the other way round): frames, pose, frame poses,
   the robot's person detections and where the clip comes from;
4. predicts the office MoD from the forward clip and ships it as ``maps/office/mod.npz`` (+
   ``mod.png``): the MoD ``flowplan plan`` uses by default.

Each step is skipped when its output exists; delete ``data/office_family`` or
``runs/office_world_10s`` to redo it. ``flowplan plan --start A --goal B --clip
maps/office/clip_loop_reverse.npz`` then plans on the prediction from the other clip.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "office_family"
RUN = ROOT / "runs" / "office_world_10s"
SITE = ROOT / "maps" / "office"
CHECKPOINT = SITE / "egomod_world_10s.pt"
CLIPS = {"forward": SITE / "clip_loop_forward.npz", "reverse": SITE / "clip_loop_reverse.npz"}


def egomod(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "egomod.cli", *args], check=True, cwd=ROOT)


def pick_clips(ds) -> dict[str, tuple[str, int]]:
    """``{sense: (scene, clip index)}`` by the rule of the module doc."""
    family = _family(ds)
    test = set(ds.splits["test"])
    best: dict[str, tuple[int, str]] = {}
    for s in sorted(family["scenes"], key=lambda s: s["name"]):
        els = s["elements"]
        if s["name"] not in test or len(els) != 1 or els[0]["name"] != "door_loop":
            continue
        sense = els[0]["sense"]
        if sense not in best or s["people"] > best[sense][0]:
            best[sense] = (s["people"], s["name"])
    out = {}
    for sense, (_, scene) in sorted(best.items()):
        offsets = ds.load_shard(scene, ["ego_offsets"])["ego_offsets"]
        out[sense] = (scene, int(np.argmax(np.diff(offsets))))
    return out


ERRANDS = (("A", "B"), ("B", "A"))
DOORS = ("door_west", "door_east")


def ground_truth_doors(mod) -> dict[str, str]:
    """``{"A->B": door, "B->A": door}``: the door each errand takes on ``mod``, planned with
    the weights ``flowplan plan --clip`` uses."""
    from egomod.maps import Site
    from flowplan import Costmap, plan
    from flowplan.costmap import PREDICTION_WEIGHTS
    from flowplan.metrics import nearest_place

    places = Site.load("office").places
    cm = Costmap.from_map("office", mod=mod, weights=PREDICTION_WEIGHTS)
    doors = {d: places[d].xy for d in DOORS}
    return {f"{a}->{b}": nearest_place(plan(cm, a, b).path_xy, doors) for a, b in ERRANDS}


def _family(ds) -> dict:
    """The family summary (``family.json``) the dataset's scenes were drawn from."""
    d = Path(ds.manifest["config"].get("scenes_dir") or ds.path / "scenes")
    if (d / "family.json").is_file():
        return json.loads((d / "family.json").read_text())
    raise SystemExit(f"{DATA}: no family.json next to the scenes")


def main() -> None:
    from egomod.io import atomic_write
    from egomod.maps import Site
    from egomod.mod import MapOfDynamics
    from egomod.predict import Predictor
    from egomod.sim.dataset import Dataset
    from egomod.train import save_checkpoint
    from egomod.viz import plot_mod, save_figure

    if not (DATA / "manifest.json").is_file():
        egomod("simulate", "--site", "office", "--family", "100", "--out", str(DATA),
               "--seed", "0", "--workers", "2")
    if not (RUN / "best.pt").is_file():
        egomod("train", "--data", str(DATA), "--out", str(RUN), "--horizon", "10",
               "--preset", "world", "--epochs", "8", "--batch-size", "16", "--lr", "2e-3",
               "--seed", "0")
    ck = torch.load(RUN / "best.pt", map_location="cpu", weights_only=False)
    ck["optimizer_state"] = ck["scheduler_state"] = None  # inference only: keep it small
    save_checkpoint(CHECKPOINT, ck)

    ds = Dataset(DATA)
    key = ds.config.horizon_key(10.0)
    keys = ["frames", "poses", "frame_poses", "ego", "ego_offsets", "t_end", key]
    for sense, (scene, k) in pick_clips(ds).items():
        sh = ds.load_shard(scene, keys)
        ego = sh["ego"][sh["ego_offsets"][k]:sh["ego_offsets"][k + 1]]
        # the routes the scene's ground truth (all its clips' 10 s futures) gives
        gt = MapOfDynamics.from_histograms(sh[key].sum(axis=0).astype(np.float64),
                                           grid=ds.grid())
        meta = {"site": "office", "scene": scene, "sample": k, "door_loop": sense,
                "t_end_s": float(sh["t_end"][k]), "split": "test",
                "ground_truth_doors": ground_truth_doors(gt),
                "dataset_config": ds.manifest["config"]}
        with atomic_write(CLIPS[sense]) as fh:
            np.savez_compressed(fh, frames=sh["frames"][k], pose=sh["poses"][k],
                                frame_poses=sh["frame_poses"][k], ego=ego,
                                meta=np.array(json.dumps(meta)))
        print(f"clip {CLIPS[sense].name}: {scene} sample {k}, {len(ego)} person detections; "
              f"ground-truth doors {meta['ground_truth_doors']}")

    pred = Predictor.from_checkpoint(CHECKPOINT)
    clip = np.load(CLIPS["forward"])
    mod = pred.predict(clip["frames"], clip["pose"], frame_poses=clip["frame_poses"],
                       ego=clip["ego"])
    meta = json.loads(str(clip["meta"]))
    mod.metadata.update({"input": "maps/office/clip_loop_forward.npz", "scene": meta["scene"],
                         "sample": meta["sample"]})
    mod.save(SITE / "mod.npz")
    fig = plot_mod(mod, occupied=Site.load("office").occupancy.occupied,
                   title=f"office MoD predicted by EgoMoD from one 2 s clip ({meta['scene']}, "
                         f"sample {meta['sample']}; horizon 10 s)")
    save_figure(fig, SITE / "mod.png")
    print(f"shipped {CHECKPOINT}, {', '.join(str(p) for p in CLIPS.values())}, "
          f"{SITE / 'mod.npz'} (+ mod.png)")
    print(mod.summary())


if __name__ == "__main__":
    main()
