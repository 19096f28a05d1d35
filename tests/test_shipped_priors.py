"""The shipped EgoMoD models: checkpoint + sample clip reproduce the shipped predicted MoD."""

import json
from pathlib import Path

import numpy as np

from egomod.cli import main
from egomod.mod import MapOfDynamics
from egomod.predict import Predictor, read_clip

MAPS = Path(__file__).resolve().parents[1] / "maps"
OFFICE = MAPS / "office"


def test_checkpoint_and_clip_reproduce_the_shipped_mod(tmp_path, capsys):
    out = tmp_path / "pred.npz"
    assert main(["predict", "--checkpoint", str(OFFICE / "egomod_world_10s.pt"), "--clip",
                 str(OFFICE / "clip_loop_forward.npz"), "--out", str(out)]) == 0
    assert "horizon 10 s" in capsys.readouterr().out
    got, shipped = MapOfDynamics.load(out), MapOfDynamics.load(OFFICE / "mod.npz")
    assert got.grid == shipped.grid
    np.testing.assert_allclose(got.flow, shipped.flow, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got.direction, shipped.direction, atol=1e-5)
    assert np.array_equal(got.valid, shipped.valid)
    assert shipped.metadata["source"] == "egomod prediction"


def test_the_office_model_is_small_and_its_clips_come_from_unseen_scenes():
    from egomod.maps import Site

    ck = OFFICE / "egomod_world_10s.pt"
    assert ck.stat().st_size < 20 * 2**20
    p = Predictor.from_checkpoint(ck, grid=Site.load("office").occupancy.grid)
    assert p.checkpoint["model_config"]["prior"] and p.encoder.name == "detections"
    for sense in ("forward", "reverse"):
        clip = read_clip(OFFICE / f"clip_loop_{sense}.npz")
        assert clip["frames"].shape[0] == 8 and clip["pose"].shape == (7,)
        with np.load(OFFICE / f"clip_loop_{sense}.npz") as z:
            scene = json.loads(str(z["meta"]))["scene"]
        assert scene in p.checkpoint["splits"]["test"]
        assert scene not in p.checkpoint["splits"]["train"]


def test_the_hospital_model_predicts_on_the_hospital_grid_from_detections():
    from egomod.maps import Site

    grid = Site.load("hospital").occupancy.grid
    p = Predictor.from_checkpoint(MAPS / "hospital" / "egomod_world_10s.pt", grid=grid)
    assert p.encoder.name == "detections" and p.checkpoint["horizon_s"] == 10.0
    assert not set(p.checkpoint["splits"]["test"]) & set(p.checkpoint["splits"]["train"])
    pose = [13.0, 30.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    empty = p.predict(None, pose)  # no detections: the robot saw nobody
    # somebody walking north past the robot changes the prediction
    ego = np.array([[0.25 * k, 13.0, 29.0 + 0.3 * k, np.pi / 2] for k in range(5)])
    seen = p.predict(None, pose, ego=ego)
    assert empty.grid == grid == seen.grid
    assert not np.allclose(empty.flow, seen.flow)
