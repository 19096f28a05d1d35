"""Reproduce the office's shipped EgoMoD prior and its predicted Map of Dynamics.

    python examples/office_prior.py            # ~10 min on a 2-core CPU

1. simulates the office training set (6 scenes x 80 clips, seed 0) into ``data/office``;
2. trains EgoMoD (``cpu`` preset, horizon 10 s, 100 epochs, lr 1e-3) into
   ``runs/office_10s`` and ships its ``best.pt`` (lowest validation loss) as
   ``maps/office/egomod_cpu_10s.pt``;
3. picks the sample clip: of the held-out test scene's clips, the one whose view holds the most
   egocentric detections (the robot sees people), and ships it as
   ``maps/office/sample_clip.npz`` (frames + pose);
4. predicts the office MoD from that clip alone and ships it as ``maps/office/mod.npz`` (+
   ``mod.png``): the MoD ``flowplan plan`` uses by default. The simulator's ground truth stays
   in ``maps/office/mod_ground_truth.npz`` (``examples/office_ground_truth.py``).

Each step is skipped when its output exists; delete ``data/office`` or ``runs/office_10s`` to
redo it.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "office"
RUN = ROOT / "runs" / "office_10s"
SITE = ROOT / "maps" / "office"


def egomod(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "egomod.cli", *args], check=True, cwd=ROOT)


def main() -> None:
    from egomod.io import atomic_write
    from egomod.maps import Site
    from egomod.predict import Predictor
    from egomod.sim.dataset import Dataset
    from egomod.train import save_checkpoint
    from egomod.viz import plot_mod, save_figure

    if not (DATA / "manifest.json").is_file():
        egomod("simulate", "--site", "office", "--out", str(DATA), "--clips-per-scene", "80",
               "--seed", "0", "--workers", "2")
    if not (RUN / "best.pt").is_file():
        egomod("train", "--data", str(DATA), "--out", str(RUN), "--horizon", "10",
               "--epochs", "100", "--lr", "1e-3", "--seed", "0")
    ck = torch.load(RUN / "best.pt", map_location="cpu", weights_only=False)
    ck["optimizer_state"] = ck["scheduler_state"] = None  # inference only: keep it small
    save_checkpoint(SITE / "egomod_cpu_10s.pt", ck)

    ds = Dataset(DATA)
    shard = ds.load_shard(ds.test_scene, ["frames", "poses", "ego_offsets", "t_end"])
    k = int(np.argmax(np.diff(shard["ego_offsets"])))
    frames, pose = shard["frames"][k], shard["poses"][k]
    meta = {"site": "office", "scene": ds.test_scene, "sample": k,
            "t_end_s": float(shard["t_end"][k]), "dataset_config": ds.manifest["config"]}
    with atomic_write(SITE / "sample_clip.npz") as fh:
        np.savez_compressed(fh, frames=frames, pose=pose, meta=np.array(json.dumps(meta)))

    pred = Predictor.from_checkpoint(SITE / "egomod_cpu_10s.pt")
    mod = pred.predict(frames, pose)
    mod.metadata.update({"input": "maps/office/sample_clip.npz", "scene": ds.test_scene,
                         "sample": k})
    mod.save(SITE / "mod.npz")
    fig = plot_mod(mod, occupied=Site.load("office").occupancy.occupied,
                   title=f"office MoD predicted by EgoMoD from one 2 s clip ({ds.test_scene}, "
                         f"sample {k}; horizon 10 s)")
    save_figure(fig, SITE / "mod.png")
    print(f"shipped {SITE / 'egomod_cpu_10s.pt'}, {SITE / 'sample_clip.npz'}, "
          f"{SITE / 'mod.npz'} (+ mod.png)")
    print(mod.summary())


if __name__ == "__main__":
    main()
