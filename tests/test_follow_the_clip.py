"""The route follows what the robot saw: the shipped office model and its two sample clips.

The two clips (``maps/office/clip_loop_{forward,reverse}.npz``, ``examples/office_prior.py``)
come from two held-out office scenes whose door loop runs in opposite senses; each stores the
doors the errands A → B and B → A take on its scene's ground-truth MoD. A clip-blind model
predicts one MoD for both, so it plans the same doors for both clips although their scenes'
doors differ (the first test checks they do). The full count over all test scenes and their
reversed twins is ``benchmarks/follow_the_clip.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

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


def test_the_route_changes_with_the_clip_the_way_the_ground_truth_does():
    pred, truth = {}, {}
    for sense, clip in CLIPS.items():
        mod, ck = predict_from_clip("office", clip, None)
        assert ck.name == "egomod_world_10s.pt"
        pred[sense], truth[sense] = doors_on(mod), meta(clip)["ground_truth_doors"]
    # a clip-blind model plans the same doors for both clips: this one does not ...
    changed = [e for e in pred["forward"] if pred["forward"][e] != pred["reverse"][e]]
    assert changed
    # ... and where it changes its door, each clip gets its own scene's door
    for e in changed:
        assert pred["forward"][e] == truth["forward"][e]
        assert pred["reverse"][e] == truth["reverse"][e]
    # the forward clip gets both of its scene's doors (the reverse clip gets B -> A only:
    # benchmarks/results/follow_the_clip/README.md)
    assert pred["forward"] == truth["forward"]


def test_the_prediction_changes_with_the_clip():
    a, _ = predict_from_clip("office", CLIPS["forward"], None)
    b, _ = predict_from_clip("office", CLIPS["reverse"], None)
    assert not np.allclose(a.direction, b.direction, atol=1e-3)
