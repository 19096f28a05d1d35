"""Wrong successes refused: impossible MoDs, files that are not MoDs, absurd cost weights,
poses off the site and camera comparisons without data (issue 14)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from egomod import cli as egomod_cli
from egomod.errors import InvalidArgumentError, ModFormatError
from egomod.grid import GridSpec
from egomod.mod import MapOfDynamics
from egomod.predict import mod_from_normalised
from egomod.sim import detections
from egomod.sim.detections import CameraExperiment, check_comparable
from flowplan import cli as flowplan_cli
from flowplan.costmap import MAX_WEIGHT, Costmap, CostWeights
from flowplan.errors import InvalidArgumentError as FlowPlanArgumentError
from flowplan.errors import ModMismatchError, WeightsError

REPO = Path(__file__).resolve().parents[1]
OFFICE = REPO / "maps" / "office"
G = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(3, 4))
CELL = (1, 2)
LOG8 = math.log(8)


def _good() -> MapOfDynamics:
    """A 3 x 4 MoD with histograms: cell (1, 2) two bins (entropy log 2), (0, 0) one bin."""
    h = np.zeros((3, 4, 8))
    h[1, 2, 0] = h[1, 2, 3] = 2.0
    h[0, 0, 5] = 1.0
    return MapOfDynamics.from_histograms(h, grid=G)


def _fields(mod: MapOfDynamics, **edits) -> dict:
    out = {n: np.array(getattr(mod, n)) for n in ("flow", "direction", "entropy", "valid")}
    out["histograms"] = None if mod.histograms is None else np.array(mod.histograms)
    for name, fn in edits.items():
        fn(out[name])
    return out


def _set(idx, value):
    def fn(a):
        a[idx] = value
    return fn


def _scale(idx, k):
    def fn(a):
        a[idx] = a[idx] * k
    return fn


BAD_PHYSICS = [
    ("entropy-high", {"entropy": _set(CELL, 2.5)},
     r"entropy at cell \(1, 2\) is 2\.5 > log 8 = 2\.079"),
    ("entropy-just-high", {"entropy": _set(CELL, LOG8 + 1e-7)},
     r"entropy at cell \(1, 2\) is 2\.07944\d+ > log 8"),
    ("entropy-negative", {"entropy": _set(CELL, -0.5)}, r"entropy at cell \(1, 2\) is -0\.5 < 0"),
    ("entropy-nan", {"entropy": _set(CELL, np.nan)}, r"entropy at cell \(1, 2\) is NaN"),
    ("direction-huge", {"direction": _scale(CELL, 1e300)},
     r"direction at cell \(1, 2\) has length 1e\+300"),
    ("direction-short", {"direction": _scale(CELL, 0.5)},
     r"direction at cell \(1, 2\) has length 0\.5"),
    ("direction-zero", {"direction": _scale(CELL, 0.0)},
     r"direction at cell \(1, 2\) has length 0;"),
    ("direction-inf", {"direction": _set(CELL, np.inf)},
     r"direction at cell \(1, 2\) is \(inf, inf\)"),
    ("direction-invalid-cell", {"direction": _set((2, 3), [3.0, 0.0])},
     r"direction at cell \(2, 3\) \(not valid\) has length 3 > 1"),
    ("valid-zero-flow", {"flow": _set(CELL, 0.0)},
     r"valid at cell \(1, 2\) is True but its flow is 0"),
    ("flow-negative", {"flow": _set(CELL, -1.0)}, r"flow at cell \(1, 2\) is -1 < 0"),
    ("flow-inf", {"flow": _set(CELL, np.inf)}, r"flow at cell \(1, 2\) is inf"),
    ("histogram-negative", {"histograms": _set((1, 2, 3), -1.0)},
     r"histograms at cell \(1, 2\) bin 3 is -1 < 0"),
    ("histogram-nan", {"histograms": _set((1, 2, 3), np.nan)},
     r"histograms at cell \(1, 2\) bin 3 is NaN"),
]


@pytest.mark.parametrize("edits, message", [c[1:] for c in BAD_PHYSICS],
                         ids=[c[0] for c in BAD_PHYSICS])
def test_construction_refuses_impossible_maps(edits, message):
    with pytest.raises(InvalidArgumentError, match="^MoD " + message):
        MapOfDynamics(grid=G, bins=8, **_fields(_good(), **edits))


def test_construction_accepts_rounding_and_unobserved_conventions():
    f = _fields(_good(), entropy=_set(CELL, LOG8 + 1e-12), direction=_scale(CELL, 1 + 1e-7))
    MapOfDynamics(grid=G, bins=8, **f)
    # an unobserved cell with flow (a resampled mask) and any direction of length <= 1
    f = _fields(_good(), flow=_set((2, 3), 0.5), direction=_set((2, 3), [0.6, 0.0]))
    assert not MapOfDynamics(grid=G, bins=8, **f).valid[2, 3]
    with pytest.raises(InvalidArgumentError, match="real numbers"):
        MapOfDynamics(grid=G, bins=8, **{**_fields(_good()),
                                        "flow": np.full((3, 4), "1.0")})


def test_histogram_constructor_names_the_cell():
    h = np.zeros((3, 4, 8))
    h[2, 1, 6] = -2.0
    with pytest.raises(InvalidArgumentError, match=r"histograms at cell \(2, 1\) bin 6 is -2"):
        MapOfDynamics.from_histograms(h, grid=G)


def test_producers_make_valid_maps():
    # from_maps: a valid cell whose vector is 0 takes bin 0's direction (the tie rule)
    m = MapOfDynamics.from_maps(grid=G, flow=np.ones((3, 4)), direction=np.zeros((3, 4, 2)),
                                entropy=np.full((3, 4), np.float32(LOG8) * 1.000001))
    assert np.array_equal(m.direction[..., 0], np.ones((3, 4))) and m.entropy.max() <= LOG8
    # resample of a prediction: two opposite flows of equal weight cancel in one coarse cell
    fine = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(2, 2))
    d = np.zeros((2, 2, 2))
    d[0, 0], d[0, 1] = [1.0, 0.0], [-1.0, 0.0]
    flow = np.array([[1.0, 1.0], [0.0, 0.0]])
    p = MapOfDynamics.from_maps(grid=fine, flow=flow, direction=d, entropy=np.zeros((2, 2)))
    coarse = p.resample(GridSpec(origin=(0.0, 0.0), resolution=2.0, shape=(1, 1)))
    assert coarse.valid[0, 0] and np.allclose(coarse.direction[0, 0], [1.0, 0.0])
    # a prediction with valid_threshold 0 marks only cells with flow as valid
    maps = {"flow": np.array([[0.0, 0.2]]), "entropy": np.array([[0.0, 1.0]]),
            "direction": np.array([[[0.0], [1.0]], [[0.0], [0.0]]]).reshape(2, 1, 2)}
    pred = mod_from_normalised(maps, grid=GridSpec(origin=(0, 0), resolution=1.0, shape=(1, 2)),
                               normalisation={"flow_scale": 10.0, "entropy_scale": LOG8},
                               bins=8, valid_threshold=0.0)
    assert pred.valid.tolist() == [[False, True]] and pred.entropy[0, 1] <= LOG8
    # the shipped maps pass
    for name in ("mod.npz", "mod_ground_truth.npz"):
        assert MapOfDynamics.load(OFFICE / name).valid.any()


# ---------------------------------------------------------------------- files
def _rewrite(src: Path, dst: Path, drop=(), **arrays) -> Path:
    """A copy of a MoD file (its genuine header) with arrays replaced or dropped."""
    with np.load(src) as z:
        data = {k: z[k] for k in z.files if k not in drop}
    data.update(arrays)
    np.savez(dst, **data)
    return dst


@pytest.mark.parametrize("case", ["entropy-high", "entropy-negative", "direction-huge",
                                  "valid-zero-flow", "histogram-negative"])
def test_load_refuses_impossible_maps(tmp_path, case):
    edits, message = {c[0]: c[1:] for c in BAD_PHYSICS}[case]
    good = _good().save(tmp_path / "good.npz")
    f = _fields(_good(), **edits)
    bad = _rewrite(good, tmp_path / "mod.npz", **{k: v for k, v in f.items() if k in edits})
    with pytest.raises(ModFormatError, match=f"^{bad}: " + message):
        MapOfDynamics.load(bad)


def _not_mods(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    good = _good().save(tmp_path / "good.npz")
    (tmp_path / "text.npz").write_text("this is not a MoD\n")
    (tmp_path / "empty.npz").write_bytes(b"")
    (tmp_path / "trunc.npz").write_bytes(good.read_bytes()[:300])
    np.save(tmp_path / "array.npy", np.zeros(3))
    np.savez(tmp_path / "other.npz", frames=np.zeros(3))
    np.savez(tmp_path / "badjson.npz", header=np.array("{not json"))
    return {
        "text": (tmp_path / "text.npz", r"not a MoD \.npz file \(it starts with b'this'"),
        "empty": (tmp_path / "empty.npz", r"not a MoD \.npz file \(an empty file\)"),
        "truncated": (tmp_path / "trunc.npz", r"not a MoD \.npz file \(truncated or corrupt"),
        "npy": (tmp_path / "array.npy", r"not a MoD \.npz file \(it starts with b'\\x93NUM'"),
        "other-npz": (tmp_path / "other.npz", r"not a MoD \.npz file \(no 'header' array"),
        "bad-json": (tmp_path / "badjson.npz", r"not a MoD \.npz file \(truncated or corrupt: "
                                               r"JSONDecodeError"),
        "missing-array": (_rewrite(good, tmp_path / "miss.npz", drop=("entropy",)),
                          r"MoD file lacks array\(s\) \['entropy'\]"),
        "wrong-shape": (_rewrite(good, tmp_path / "shape.npz", flow=np.zeros((2, 2))),
                        r"flow must have shape \(3, 4\)"),
        "wrong-dtype": (_rewrite(good, tmp_path / "dtype.npz", valid=np.ones((3, 4))),
                        r"valid must be boolean"),
    }


@pytest.mark.parametrize("case", ["text", "empty", "truncated", "npy", "other-npz", "bad-json",
                                  "missing-array", "wrong-shape", "wrong-dtype"])
def test_load_refuses_files_that_are_not_mods(tmp_path, case):
    path, message = _not_mods(tmp_path)[case]
    with pytest.raises(ModFormatError, match=f"^{path}: {message}") as info:
        MapOfDynamics.load(path)
    assert "\n" not in str(info.value) and "pickle" not in str(info.value)


def _one_error_line(capsys, prog: str, *words: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), err
    assert "Traceback" not in err and all(w in lines[0] for w in words), err
    return lines[0]


@pytest.mark.parametrize("case, words", [
    ("text", ["text.npz", "not a MoD .npz file"]),
    ("truncated", ["trunc.npz", "not a MoD .npz file"]),
    ("direction-huge", ["huge.npz", "direction at cell (1, 2) has length 1e+300"]),
    ("entropy-high", ["high.npz", "entropy at cell (1, 2) is 2.5 > log 8 = 2.079"]),
])
def test_cli_refuses_bad_mods_in_one_line(tmp_path, capsys, case, words):
    files = _not_mods(tmp_path)
    good = tmp_path / "good.npz"
    files["direction-huge"] = (_rewrite(good, tmp_path / "huge.npz", **{
        "direction": _fields(_good(), direction=_scale(CELL, 1e300))["direction"]}), "")
    files["entropy-high"] = (_rewrite(good, tmp_path / "high.npz", **{
        "entropy": _fields(_good(), entropy=_set(CELL, 2.5))["entropy"]}), "")
    path = files[case][0]
    assert egomod_cli.main(["mod", "info", str(path)]) == 2
    _one_error_line(capsys, "egomod", *words)
    if case == "direction-huge":  # the planner never sees it (it cost 3.4e302 before)
        assert flowplan_cli.main(["plan", "--mod", str(path)]) == 2
        _one_error_line(capsys, "flowplan", *words)


def test_flowplan_refuses_a_shipped_map_with_huge_directions(tmp_path, capsys):
    with np.load(OFFICE / "mod.npz") as z:
        d = z["direction"].copy()
        r, c = np.argwhere(z["valid"])[0]
    d[r, c] *= 1e300
    bad = _rewrite(OFFICE / "mod.npz", tmp_path / "dir_huge.npz", direction=d)
    assert flowplan_cli.main(["plan", "--mod", str(bad)]) == 2
    _one_error_line(capsys, "flowplan", "dir_huge.npz", f"direction at cell ({r}, {c})")


def test_a_mod_file_on_another_area_is_named(tmp_path):
    small = GridSpec(origin=(-0.3, -0.3), resolution=0.3, shape=(10, 10))
    path = MapOfDynamics.from_detections([0.5], [0.5], [0.0], grid=small).save(
        tmp_path / "small_grid.npz")
    with pytest.raises(ModMismatchError, match=f"^{path}: the MoD's grid"):
        Costmap.from_map(OFFICE, mod=path)


# ---------------------------------------------------------------------- cost weights
@pytest.mark.parametrize("key, value, message", [
    ("w_up", 1e308, "w_up must be <= 1000"),
    ("w_flow", 1000.5, "w_flow must be <= 1000"),
    ("w_ent", float("inf"), "w_ent must be finite"),
    ("w_up", float("nan"), "w_up must be finite"),
    ("flow_inflation", 1e308, "flow_inflation must be <= 5 m"),
])
def test_weights_are_bounded(key, value, message):
    with pytest.raises(WeightsError, match=message):
        CostWeights(**{key: value})
    with pytest.raises(WeightsError, match=message):
        CostWeights.from_overrides({key: str(value)})


def test_largest_weights_keep_costs_finite():
    w = CostWeights(w_flow=MAX_WEIGHT, w_up=MAX_WEIGHT, w_ent=MAX_WEIGHT, flow_inflation=5.0)
    cm = Costmap.from_map(OFFICE, mod=OFFICE / "mod.npz", weights=w)
    ec = cm.edge_costs[np.isfinite(cm.edge_costs)]
    assert ec.size and ec.max() <= (1 + 3 * MAX_WEIGHT) * 0.3 * math.sqrt(2) + 1e-9
    assert cm.multipliers.max() > 1000  # the weights are in effect


def test_costmap_refuses_a_mod_that_bypassed_validation():
    mod = _good()
    d = np.array(mod.direction)
    d[CELL] *= 1e300
    object.__setattr__(mod, "direction", d)  # what a buggy caller could do to a frozen MoD
    occ = np.zeros((3, 4), bool)
    with pytest.raises(FlowPlanArgumentError, match=r"flow multiplier of cell \(1, 2\) move"):
        Costmap.from_occupancy(occ, resolution=1.0, mod=mod,
                               weights=CostWeights(flow_inflation=0.0))


def test_cli_refuses_huge_weights(capsys):
    assert flowplan_cli.main(["plan", "--weights", "w_up=1e308"]) == 2
    _one_error_line(capsys, "flowplan", "w_up", "1e+308", "<= 1000")


# ---------------------------------------------------------------------- predict off the site
def test_predict_refuses_a_pose_off_the_site(tmp_path, capsys):
    out = tmp_path / "m.npz"
    assert egomod_cli.main([
        "predict", "--checkpoint", str(OFFICE / "egomod_world_10s.pt"),
        "--clip", str(OFFICE / "clip_loop_forward.npz"), "--pose", "500,500,0,0,0,0,1",
        "--out", str(out)]) == 2
    _one_error_line(capsys, "egomod", "(500, 500) m lies outside office")
    assert not out.exists()


# ---------------------------------------------------------------------- cameras
def test_cameras_refuses_a_duration_without_detections(tmp_path, capsys):
    out = tmp_path / "scores.json"
    assert egomod_cli.main(["cameras", "--site", "hospital", "--scene", "h12_night_shift",
                            "--duration", "0.05", "--json", str(out)]) == 2
    _one_error_line(capsys, "egomod", "duration 0.05 s is too short", "0.4 s apart at 2.5 Hz")
    assert not out.exists()


def test_cameras_refuses_too_few_detections(tmp_path, capsys):
    # 1 s: the cameras' detector (2.5 Hz) gets 4 directed detections, the simulator 45
    out = tmp_path / "scores.json"
    assert egomod_cli.main(["cameras", "--site", "hospital", "--scene", "h12_night_shift",
                            "--duration", "1", "--json", str(out)]) == 2
    _one_error_line(capsys, "egomod", "the cameras made 4 directed detections and the "
                    "simulator 45", "at least 50")
    assert not out.exists()


def test_check_comparable_refuses_non_finite_scores():
    h1, h2 = np.zeros((3, 4, 8)), np.zeros((3, 4, 8))
    h1[0, 0, 0], h2[2, 3, 4] = 60.0, 60.0  # enough detections, no shared cell
    a, b = MapOfDynamics.from_histograms(h1, grid=G), MapOfDynamics.from_histograms(h2, grid=G)
    scores = detections.compare_mods(a, b)
    with pytest.raises(InvalidArgumentError, match=r"flow_bhattacharyya is inf \(no cell is > 0 "
                                                   r"in both flow maps\)"):
        check_comparable(a, b, scores)
    h2[0, 0, 0] = 1.0  # one shared cell, but still only 1 + 60 detections there
    check_comparable(a, MapOfDynamics.from_histograms(h2, grid=G),
                     {k: 0.5 for k in scores})
    with pytest.raises(InvalidArgumentError, match="made 0 directed detections"):
        check_comparable(a, MapOfDynamics.from_histograms(np.zeros((3, 4, 8)), grid=G), scores)


def test_cameras_json_is_strict(tmp_path, capsys, monkeypatch):
    mod = _good()
    fake = CameraExperiment(simulator=mod, cameras=mod, coverage=0.5,
                            scores={"flow_js": 0.1, "flow_bhattacharyya": math.inf,
                                    "direction_js": 0.1, "direction_bhattacharyya": 0.2,
                                    "entropy_js": 0.1, "entropy_bhattacharyya": 0.2,
                                    "direction_angular_similarity": math.nan})
    monkeypatch.setattr(detections, "camera_experiment", lambda *a, **k: fake)
    out = tmp_path / "scores.json"
    assert egomod_cli.main(["cameras", "--site", "hospital", "--scene", "x", "--json",
                            str(out)]) == 2
    _one_error_line(capsys, "egomod", "scores.json: not written",
                    "['flow_bhattacharyya', 'direction_angular_similarity']")
    assert not out.exists()
    fake = dataclasses.replace(fake, scores={**fake.scores, "flow_bhattacharyya": 1.0,
                                             "direction_angular_similarity": 0.9})
    monkeypatch.setattr(detections, "camera_experiment", lambda *a, **k: fake)
    assert egomod_cli.main(["cameras", "--site", "hospital", "--scene", "x", "--json",
                            str(out)]) == 0
    assert json.loads(out.read_text())["flow_bhattacharyya"] == 1.0
