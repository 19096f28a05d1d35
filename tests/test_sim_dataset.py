import hashlib
import json
import math

import numpy as np
import pytest

from egomod.errors import ConfigError, DatasetError
from egomod.grid import GridSpec
from egomod.sim.dataset import (
    MANIFEST,
    Dataset,
    DatasetConfig,
    choose_test_scene,
    generate,
    positions_at,
    split_scenes,
    split_statistics,
    window_mod,
)
from egomod.sim.detections import privileged_detections

TINY = dict(site="office", scenes=("office_base", "office_sparse"), clips_per_scene=3,
            clip_stride_s=1.0, horizons_s=(3.0, 5.0), warmup_s=2.0,
            camera={"width_px": 16, "height_px": 16})


def test_window_targets_equal_a_hand_count_on_a_scripted_two_agent_scene():
    # Agent 1 walks east along y = 0.5 at 1 m/s, agent 2 north along x = 2.5 at 0.5 m/s,
    # both sampled at 10 Hz for 4 s. Grid: 1 m cells over [0, 5) x [0, 5).
    t = np.round(np.arange(41) * 0.1, 10)
    a = np.column_stack([t, np.full(41, 1), 0.05 + t, np.full(41, 0.5)])
    b = np.column_stack([t, np.full(41, 2), np.full(41, 2.5), 0.02 + 0.5 * t])
    det = privileged_detections(np.concatenate([a, b]), min_displacement=0.02)
    grid = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(5, 5))
    mod = window_mod(det, 1.0, 3.0, grid=grid)  # frames t in (1.0, 3.0]: 20 frames
    # Agent 1 is at x = 0.05 + t: t in (1.0, 1.95) -> cell x 1 (9 frames: 1.1 .. 1.9),
    # t in [1.95, 2.95) -> x 2 (10 frames: 2.0 .. 2.9), t = 3.0 -> x 3 (1 frame). All east.
    h = mod.histograms
    assert h[0, 1, 0] == 9 and h[0, 2, 0] == 10 and h[0, 3, 0] == 1
    # Agent 2 is at y = 0.02 + 0.5 t: all 20 frames in row 0 or 1 of column 2, all north (bin 2)
    # y < 1 for t < 1.96 -> 9 frames (1.1 .. 1.9); 11 frames (2.0 .. 3.0) in row 1.
    assert h[0, 2, 2] == 9 and h[1, 2, 2] == 11
    assert mod.flow.sum() == 40
    assert mod.metadata["horizon_s"] == 2.0


def test_positions_at_interpolates_between_records():
    tracks = np.array([[0.0, 1, 0.0, 0.0], [0.1, 1, 1.0, 0.0], [0.1, 2, 5.0, 5.0]])
    ids, xy = positions_at(tracks, 0.1, 0.025)
    assert ids.tolist() == [1] and np.allclose(xy, [[0.25, 0.0]])
    ids, xy = positions_at(tracks, 0.1, 0.075)  # agent 2 only in the later record: nearer
    assert sorted(ids.tolist()) == [1, 2]


def test_split_statistics_and_test_scene_choice():
    rng = np.random.default_rng(0)
    base = rng.random((4, 4))
    steady = np.stack([base] * 5)
    noisy = np.stack([rng.random((4, 4)) for _ in range(5)])
    s1, s2 = split_statistics(steady), split_statistics(noisy)
    assert s1["flow_std"] == pytest.approx(0.0) and s1["mean_corr"] == pytest.approx(1.0)
    assert s2["flow_std"] > 0.1 and s2["mean_corr"] < 0.95
    assert choose_test_scene({"steady": s1, "noisy": s2}) == "noisy"
    # disagreeing criteria: the better rank sum wins
    stats = {"a": {"flow_std": 0.3, "mean_corr": 0.5}, "b": {"flow_std": 0.2, "mean_corr": 0.4},
             "c": {"flow_std": 0.1, "mean_corr": 0.9}}
    assert choose_test_scene(stats) == "a"  # ranks a: 0 + 1, b: 1 + 0 -> tie -> higher std


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "office"
    generate(DatasetConfig(**TINY), out, progress=False)
    return out


def test_dataset_round_trip(tiny_dataset):
    ds = Dataset(tiny_dataset)
    assert ds.scenes == ["office_base", "office_sparse"]
    assert ds.test_scene in ds.scenes
    man = ds.manifest
    assert man["samples"] == 6 and man["site"] == "office" and man["config"]["seed"] == 0
    assert set(man["normalisation"]["flow_scale"]) == {"3", "5"}
    assert man["normalisation"]["entropy_scale"] == pytest.approx(math.log(8))
    sh = ds.load_shard("office_base")
    grid = ds.grid()
    assert sh["frames"].shape == (3, 8, 16, 16, 3) and sh["frames"].dtype == np.uint8
    assert sh["poses"].shape == (3, 7)
    np.testing.assert_allclose(np.linalg.norm(sh["poses"][:, 3:], axis=1), 1.0, atol=1e-6)
    # the pose at every frame, the last one the clip's end pose; the robot moves during a clip
    assert sh["frame_poses"].shape == (3, 8, 7)
    assert np.array_equal(sh["frame_poses"][:, -1], sh["poses"])
    assert (np.hypot(*(sh["frame_poses"][:, -1, :2] - sh["frame_poses"][:, 0, :2]).T) > 0.5).all()
    assert sh["hist_3"].shape == (3, *grid.shape, 8)
    assert sh["fov"].shape == (3, *grid.shape) and sh["fov"].any()
    # the 5 s window holds the 3 s window: every count is at least as large
    assert np.all(sh["hist_5"] >= sh["hist_3"]) and sh["hist_5"].sum() > sh["hist_3"].sum()
    # clips start 1 s apart and end n = 2 s after their start
    np.testing.assert_allclose(np.diff(sh["t_end"]), 1.0)
    off = sh["ego_offsets"]
    assert off[0] == 0 and off[-1] == len(sh["ego"]) and np.all(np.diff(off) >= 0)


def test_same_seed_same_dataset(tiny_dataset, tmp_path):
    generate(DatasetConfig(**TINY), tmp_path / "again", progress=False)
    a = json.loads((tiny_dataset / MANIFEST).read_text())
    b = json.loads((tmp_path / "again" / MANIFEST).read_text())
    assert {k: v["sha256"] for k, v in a["shards"].items()} == \
           {k: v["sha256"] for k, v in b["shards"].items()}


def test_interrupted_generation_resumes_to_the_same_result(tiny_dataset, tmp_path):
    out = tmp_path / "killed"

    def kill(scene):
        raise KeyboardInterrupt  # as if killed right after the first shard landed

    with pytest.raises(KeyboardInterrupt):
        generate(DatasetConfig(**TINY), out, progress=False, on_shard=kill)
    partial = json.loads((out / MANIFEST).read_text())
    assert list(partial["shards"]) == ["office_base"] and not partial["complete"]
    with pytest.raises(DatasetError, match="did not finish"):
        Dataset(out)
    landed = []
    generate(DatasetConfig(**TINY), out, progress=False, on_shard=landed.append)
    assert landed == ["office_sparse"]  # only the missing shard was made
    full = json.loads((out / MANIFEST).read_text())
    ref = json.loads((tiny_dataset / MANIFEST).read_text())
    for key in ("samples", "test_scene", "normalisation", "split_statistics"):
        assert full[key] == ref[key]
    assert {k: v["sha256"] for k, v in full["shards"].items()} == \
           {k: v["sha256"] for k, v in ref["shards"].items()}


def test_a_corrupt_shard_is_regenerated(tiny_dataset, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(tiny_dataset, out)
    shard = out / "shard_office_sparse.npz"
    shard.write_bytes(shard.read_bytes()[:1000])  # truncated
    landed = []
    generate(DatasetConfig(**TINY), out, progress=False, on_shard=landed.append)
    assert landed == ["office_sparse"]
    Dataset(out).load_shard("office_sparse")


def test_bad_output_folders(tmp_path):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("hello")
    with pytest.raises(DatasetError, match="not empty and has no manifest.json"):
        generate(DatasetConfig(**TINY), tmp_path / "junk", progress=False)
    with pytest.raises(DatasetError, match="no manifest.json"):
        Dataset(tmp_path / "junk")
    out = tmp_path / "ds"
    generate(DatasetConfig(**{**TINY, "scenes": ("office_base",)}), out, progress=False)
    with pytest.raises(DatasetError, match=r"another config \(clips_per_scene: 3 there, 4 now\)"):
        generate(DatasetConfig(**{**TINY, "scenes": ("office_base",), "clips_per_scene": 4}),
                 out, progress=False)


def test_bad_configs():
    with pytest.raises(ConfigError, match="unknown key.*'fps'"):
        DatasetConfig.from_dict({"fps": 3})
    with pytest.raises(ConfigError, match="n << T"):
        DatasetConfig(horizons_s=(1.0,), clip_duration_s=2.0)
    with pytest.raises(ConfigError, match="clips_per_scene"):
        DatasetConfig(clips_per_scene=0)
    with pytest.raises(ConfigError, match="unknown scene"):
        generate(DatasetConfig(site="office", scenes=("nope",)), "/tmp/never", progress=False)


# ---------------------------------------------------------------------- splits and families
@pytest.mark.parametrize(("n", "sizes"), [(1, (1, 0, 0)), (2, (1, 0, 1)), (3, (1, 1, 1)),
                                          (14, (10, 2, 2)), (100, (66, 14, 20)),
                                          (200, (160, 20, 20))])
def test_scenes_split_whole_and_disjoint_with_the_papers_scene_in_test(n, sizes):
    names = [f"s{k:03d}" for k in range(n)]
    rng = np.random.default_rng(n)
    stats = {s: {"flow_std": float(rng.random()), "mean_corr": float(rng.random())}
             for s in names}
    split = split_scenes(names, stats, test=20, val=20, seed=0)
    assert (len(split["train"]), len(split["val"]), len(split["test"])) == sizes
    assert sorted(split["train"] + split["val"] + split["test"]) == names  # no scene twice
    if n >= 2:
        assert choose_test_scene(stats) in split["test"]
    assert split == split_scenes(list(reversed(names)), stats, test=20, val=20, seed=0)
    assert n < 14 or split != split_scenes(names, stats, test=20, val=20, seed=1)


FAMILY = dict(site="office", family_count=4, clips_per_scene=2, clip_stride_s=1.0,
              horizons_s=(3.0, 5.0), warmup_s=2.0, camera={"width_px": 16, "height_px": 16})


def test_a_family_dataset_records_each_scene_file_and_splits_by_scene(tmp_path):
    out = tmp_path / "fam"
    generate(DatasetConfig(**FAMILY), out, progress=False)
    ds = Dataset(out)
    files = sorted((out / "scenes").glob("*.yaml"))
    assert ds.scenes == [p.stem for p in files] == [f"office_s0_{k:04d}" for k in range(4)]
    for p in files:
        entry = ds.manifest["scene_files"][p.stem]
        assert entry["yaml"] == p.read_text() and entry["file"] == p.name
        assert entry["sha256"] == hashlib.sha256(p.read_bytes()).hexdigest()
    split = ds.splits
    assert sorted(sum(split.values(), [])) == ds.scenes
    assert len(split["test"]) == len(split["val"]) == 1 and ds.test_scene in split["test"]
    # normalisation comes from the train scenes only
    f = np.concatenate([ds.load_shard(s, ["hist_3"])["hist_3"].sum(-1).ravel()
                        for s in split["train"]])
    assert ds.manifest["normalisation"]["flow_scale"]["3"] == pytest.approx(
        max(np.percentile(f[f > 0], 99), 1.0))
    # the same command resumes (nothing to do) and rewrites the family identically
    landed = []
    generate(DatasetConfig(**FAMILY), out, progress=False, on_shard=landed.append)
    assert landed == []
    # and made in another folder, the dataset is byte for byte the same
    generate(DatasetConfig(**FAMILY), tmp_path / "elsewhere" / "fam", progress=False)
    other = json.loads((tmp_path / "elsewhere" / "fam" / MANIFEST).read_text())
    assert {k: v["sha256"] for k, v in other["shards"].items()} == \
           {k: v["sha256"] for k, v in ds.manifest["shards"].items()}


def test_a_changed_scene_file_refuses_to_resume(tmp_path):
    from egomod.sim.families import generate_family, load_flow_template, write_family

    template = load_flow_template("office")
    write_family(generate_family(template, count=3, seed=9), tmp_path / "scenes",
                 template=template, count=3, seed=9)
    cfg = {**FAMILY, "family_count": 0, "scenes_dir": str(tmp_path / "scenes")}
    out = tmp_path / "ds"

    def kill(scene):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        generate(DatasetConfig(**cfg), out, progress=False, on_shard=kill)
    edited = tmp_path / "scenes" / "office_s9_0002.yaml"
    edited.write_text(edited.read_text().replace("warmup_s: 30.0", "warmup_s: 31.0"))
    with pytest.raises(DatasetError, match="office_s9_0002.*not the file this dataset"):
        generate(DatasetConfig(**cfg), out, progress=False)
    with pytest.raises(ConfigError, match="a scene family of site 'office', not of 'hospital'"):
        generate(DatasetConfig(**{**cfg, "site": "hospital"}), tmp_path / "other",
                 progress=False)
    with pytest.raises(ConfigError, match="scenes_dir or family_count, not both"):
        DatasetConfig(**{**cfg, "family_count": 2})
