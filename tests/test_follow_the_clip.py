"""The route follows what the robot saw: the shipped office model and its two sample clips.

The two clips (``maps/office/clip_loop_{forward,reverse}.npz``, ``examples/office_prior.py``)
come from two held-out office scenes whose door loop runs in opposite senses; each stores the
doors the errands A → B and B → A take on its scene's ground-truth MoD. A clip-blind model
predicts one MoD for both, so it cannot give both clips their own scene's doors when those
differ — which the first test checks they do. The full count over all test scenes and their
reversed twins is ``benchmarks/follow_the_clip.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from egomod.maps import Site
from flowplan import Costmap, plan
from flowplan.cli import predict_from_clip
from flowplan.costmap import PREDICTION_WEIGHTS
from flowplan.metrics import nearest_place

OFFICE = Path(__file__).resolve().parents[1] / "maps" / "office"
CLIPS = {s: OFFICE / f"clip_loop_{s}.npz" for s in ("forward", "reverse")}


def meta(path: Path) -> dict:
    with np.load(path) as z:
        return json.loads(str(z["meta"]))


def doors_on(mod) -> dict[str, str]:
    places = Site.load("office").places
    doors = {d: places[d].xy for d in ("door_west", "door_east")}
    cm = Costmap.from_map("office", mod=mod, weights=PREDICTION_WEIGHTS)
    return {f"{a}->{b}": nearest_place(plan(cm, a, b).path_xy, doors)
            for a, b in (("A", "B"), ("B", "A"))}


def test_the_two_clips_come_from_held_out_scenes_of_opposite_circulation():
    f, r = meta(CLIPS["forward"]), meta(CLIPS["reverse"])
    assert f["split"] == r["split"] == "test" and f["scene"] != r["scene"]
    assert (f["door_loop"], r["door_loop"]) == ("forward", "reverse")
    # the two scenes' ground truths send at least one errand through different doors
    assert f["ground_truth_doors"] != r["ground_truth_doors"]
    with np.load(CLIPS["forward"]) as z:
        assert z["frames"].shape[0] == 8 and z["frame_poses"].shape == (8, 7)
        assert z["ego"].ndim == 2 and z["ego"].shape[1] == 4 and len(z["ego"]) >= 3


@pytest.mark.parametrize("sense", ["forward", "reverse"])
def test_each_clip_gets_its_own_scenes_doors(sense):
    mod, ck = predict_from_clip("office", CLIPS[sense], None)
    assert ck.name == "egomod_world_10s.pt"
    assert doors_on(mod) == meta(CLIPS[sense])["ground_truth_doors"]


def test_the_prediction_changes_with_the_clip_and_not_without_it():
    a, _ = predict_from_clip("office", CLIPS["forward"], None)
    b, _ = predict_from_clip("office", CLIPS["reverse"], None)
    assert not np.allclose(a.direction, b.direction, atol=1e-3)
