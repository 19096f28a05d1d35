"""The shipped office prior: checkpoint + sample clip reproduce the shipped predicted MoD."""

from pathlib import Path

import numpy as np

from egomod.cli import main
from egomod.mod import MapOfDynamics
from egomod.predict import Predictor, read_clip_npz

OFFICE = Path(__file__).resolve().parents[1] / "maps" / "office"


def test_checkpoint_and_clip_reproduce_the_shipped_mod(tmp_path, capsys):
    out = tmp_path / "pred.npz"
    assert main(["predict", "--checkpoint", str(OFFICE / "egomod_cpu_10s.pt"), "--clip",
                 str(OFFICE / "sample_clip.npz"), "--out", str(out)]) == 0
    assert "horizon 10 s" in capsys.readouterr().out
    got, shipped = MapOfDynamics.load(out), MapOfDynamics.load(OFFICE / "mod.npz")
    assert got.grid == shipped.grid
    np.testing.assert_allclose(got.flow, shipped.flow, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got.direction, shipped.direction, atol=1e-5)
    assert np.array_equal(got.valid, shipped.valid)
    assert shipped.metadata["source"] == "egomod prediction"


def test_shipped_checkpoint_is_small_and_for_the_office_grid():
    from egomod.maps import Site

    assert (OFFICE / "egomod_cpu_10s.pt").stat().st_size < 20 * 2**20
    grid = Site.load("office").occupancy.grid
    p = Predictor.from_checkpoint(OFFICE / "egomod_cpu_10s.pt", grid=grid)
    frames, pose = read_clip_npz(OFFICE / "sample_clip.npz")
    assert frames.shape == (8, 128, 128, 3) and pose.shape == (7,)
    assert p.checkpoint["test_scene"] == "office_slow"  # the clip comes from the unseen scene


def test_hospital_prior_predicts_on_the_hospital_grid():
    from egomod.maps import Site

    grid = Site.load("hospital").occupancy.grid
    p = Predictor.from_checkpoint(OFFICE.parent / "hospital" / "egomod_cpu_10s.pt", grid=grid)
    frames = np.full((8, 128, 128, 3), 128, dtype=np.uint8)
    mod = p.predict(frames, [13.0, 30.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    assert mod.grid == grid and p.checkpoint["test_scene"] == "h06_circuit_counterclockwise"
