"""The learned person segmenter and egoflow's mask='segmenter'."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from egomod.cli import main
from egomod.encoders import EGOFLOW_CHANNELS, cache_key, make_encoder
from egomod.encoders.person_segmenter import (
    SEGMENTER_FILE,
    PersonSegmenter,
    SegmenterNet,
    draw_window,
    neighbours,
    train_person_segmenter,
)
from egomod.errors import ConfigError, InvalidArgumentError
from egomod.io import file_sha256
from egomod.paths import maps_dir
from egomod.sim.camera import pose_from_xy_yaw

SHIPPED = maps_dir() / "hospital" / SEGMENTER_FILE


@pytest.fixture(scope="module")
def hospital_renderer():
    from egomod.maps import Site
    from egomod.sim.render import Renderer, walls_and_solids

    enc = make_encoder("egoflow", site="hospital")
    seg, groups, solids = walls_and_solids(Site.load("hospital").geometry)
    return Renderer(seg, groups, enc.camera, solids=solids)


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    from egomod.sim.dataset import DatasetConfig, generate

    out = tmp_path_factory.mktemp("seg") / "ds"
    # two scenes: one test scene, one training scene
    generate(DatasetConfig(site="office", scenes=("office_dense", "office_sparse"),
                           clips_per_scene=3, clip_stride_s=1.0, horizons_s=(3.0,),
                           warmup_s=8.0), out, progress=False)
    return out


ROBOT = (13.0, 20.0, math.pi / 2)
"""A robot in the hospital's central corridor (x 11.35–14.65 m), looking north along it."""


def corridor_clip(renderer, walkers_xy_of_t):
    """A still robot at :data:`ROBOT` and the walkers at ``walkers_xy_of_t(t)`` ``(n, 2)``
    [m], a frame every 0.25 s: frames, the renderer's masks of the people, poses."""
    poses = np.stack([pose_from_xy_yaw(*ROBOT)] * 8)
    frames, masks = [], []
    for f in range(8):
        xy = walkers_xy_of_t(0.25 * f)
        ids = np.arange(3, 3 + len(xy))
        frames.append(renderer.render(poses[f], xy, ids))
        masks.append(renderer.walker_mask(poses[f], xy, ids))
    return np.stack(frames), np.stack(masks), poses


def test_net_shapes_and_input_checks():
    net = SegmenterNet((4, 8, 8))
    seg = PersonSegmenter(net, (4, 8, 8))
    clips = np.zeros((2, 8, 32, 48, 3), np.uint8)
    assert seg.logits(clips, 1).shape == (2, 32, 48)
    assert seg.segment(clips[0]).shape == (8, 32, 48)
    assert seg.logits(clips, 0).shape == seg.logits(clips, 7).shape == (2, 32, 48)
    with pytest.raises(InvalidArgumentError, match="frame 8 is not in a 8-frame clip"):
        seg.logits(clips, 8)
    with pytest.raises(InvalidArgumentError, match="needs >= 2 frames"):
        seg.logits(clips[:, :1], 0)
    with pytest.raises(InvalidArgumentError, match="multiple of 4"):
        seg.logits(np.zeros((1, 8, 30, 48, 3), np.uint8), 1)
    with pytest.raises(InvalidArgumentError, match="uint8"):
        seg.logits(clips.astype(np.float32), 1)


def test_the_clips_ends_read_their_one_neighbour_twice():
    """Frame f reads f − 1, f, f + 1; the first and last frames mirror their missing
    neighbour, so a frame at the end of a clip is segmented as it would be between two copies
    of its neighbour."""
    assert neighbours(0, 8) == [1, 0, 1]
    assert neighbours(3, 8) == [2, 3, 4]
    assert neighbours(7, 8) == [6, 7, 6]
    assert neighbours(1, 2) == [0, 1, 0]
    seg = PersonSegmenter(SegmenterNet((4, 8, 8)), (4, 8, 8))
    clip = np.random.default_rng(1).integers(0, 256, (1, 8, 32, 32, 3), dtype=np.uint8)
    mirrored = clip[:, [1, 0, 1]]  # frame 1 of this 3-frame clip is frame 0 of the clip
    assert np.array_equal(seg.logits(clip, 0), seg.logits(mirrored, 1))
    assert not np.array_equal(seg.logits(clip, 0), seg.logits(clip, 1))


def test_training_saves_a_segmenter_that_loads_to_the_same_masks(tiny_dataset, tmp_path):
    seg = train_person_segmenter(tiny_dataset, train_scenes=1, val_scenes=0, steps=80,
                                 batch=8, crop=32, widths=(8, 8, 8), workers=1,
                                 progress=False)
    from egomod.sim.dataset import Dataset

    assert seg.meta["train_scenes"] == Dataset(tiny_dataset).splits["train"]
    assert len(seg.meta["train_scenes"]) == 1 and seg.meta["steps"] == 80
    assert seg.meta["edge_frames"] is True  # egoflow reads its first and last frames
    assert seg.meta["final_loss"] < 0.75 * seg.meta["first_loss"]  # it learns (1.17 → 0.62 here)
    path = seg.save(tmp_path / "seg.pt")
    again = PersonSegmenter.load(path)
    assert again.widths == (8, 8, 8) and again.meta == seg.meta
    clips = np.random.default_rng(0).integers(0, 256, (1, 8, 32, 32, 3), dtype=np.uint8)
    assert np.array_equal(again.logits(clips, 3), seg.logits(clips, 3))
    assert not list(tmp_path.glob("*.tmp"))
    with pytest.raises(ConfigError, match="train_scenes"):
        train_person_segmenter(tiny_dataset, train_scenes=0, progress=False)
    with pytest.raises(ConfigError, match="asked for train scenes 0 … 4"):
        train_person_segmenter(tiny_dataset, train_scenes=5, progress=False)
    with pytest.raises(ConfigError, match="asked for train scenes 1 … 1"):
        train_person_segmenter(tiny_dataset, train_scenes=1, train_offset=1, progress=False)


def test_load_names_a_missing_or_foreign_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist.*egomod train-segmenter"):
        PersonSegmenter.load(tmp_path / "none.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ConfigError, match="junk.pt is not a person segmenter file"):
        PersonSegmenter.load(tmp_path / "junk.pt")


def test_shipped_segmenter_finds_near_and_far_walkers_in_the_corridor(hospital_renderer):
    """Three walkers rendered for the test, not drawn from a dataset scene: 3, 6 and 10 m
    ahead, crossing, standing, and coming along the corridor; the shipped segmenter marks
    most of each one's pixels and little else."""
    seg = PersonSegmenter.load(SHIPPED)

    def walkers(t):
        return np.array([[12.0 + 1.2 * t, 23.0], [13.8, 26.0], [12.6, 30.0 - 1.2 * t]])

    clip, truth, _ = corridor_clip(hospital_renderer, walkers)
    mask = seg.segment(clip)[1:7]
    truth = truth[1:7]
    inter, union = (mask & truth).sum(), (mask | truth).sum()
    assert inter / union > 0.7
    # each walker alone: the far one (10 m, ~4 px wide) too
    for k in range(3):
        own = np.stack([hospital_renderer.walker_mask(pose_from_xy_yaw(*ROBOT),
                                                      walkers(0.25 * f)[k:k + 1],
                                                      np.array([3 + k])) for f in range(1, 7)])
        assert (mask & own).sum() >= 0.6 * own.sum(), k


def test_egoflow_with_the_segmenter_reads_a_walker_coming_down_the_corridor(hospital_renderer,
                                                                         tmp_path):
    enc = make_encoder("egoflow", site="hospital", mask="segmenter", readout="tracks",
                       head_range=True)
    assert enc.config["segmenter"] == "site"
    assert enc.config["segmenter_sha256"] == file_sha256(SHIPPED)
    clip, _, poses = corridor_clip(hospital_renderer,
                                   lambda t: np.array([[13.0, 28.0 - 1.2 * t]]))
    det = enc.flow_detections(clip, poses)
    assert len(det) >= 3
    assert np.all(np.sin(det[:, 2]) < -0.9)  # south, toward the robot
    assert np.all(np.abs(det[:, 0] - 13.0) < 0.5)  # on its line
    tok = enc.encode_inputs({"frames": clip[None], "frame_poses": poses[None]})[0]
    ch = {n: i for i, (n, _) in enumerate(EGOFLOW_CHANNELS)}
    assert tok[:, ch["sum_sin"]].sum() < -2.0
    # the file's place is not part of the cache key, its contents are
    copy = tmp_path / "copy.pt"
    shutil.copy(SHIPPED, copy)
    moved = make_encoder("egoflow", site="hospital", mask="segmenter", readout="tracks",
                         head_range=True, segmenter=str(copy))
    assert cache_key(moved) == cache_key(enc)
    with pytest.raises(ConfigError, match="is not the one this config was made with"):
        make_encoder("egoflow", site="hospital", mask="segmenter", segmenter=str(copy),
                     segmenter_sha256="0" * 64)
    # a site without a segmenter: the office's files less its segmenter and models
    bare = tmp_path / "bare_office"
    shutil.copytree(maps_dir() / "office", bare, ignore=shutil.ignore_patterns("*.pt"))
    with pytest.raises(ConfigError, match="bare_office/person_segmenter.pt does not exist"):
        make_encoder("egoflow", site=str(bare), mask="segmenter")


def test_egoflow_reads_every_frame_only_with_a_segmenter_trained_on_them(tmp_path):
    """A segmenter file trained before the clip's ends were (no edge_frames record) is
    refused by egoflow's default, with the two ways out named; with edge_frames off it reads
    the inner frames as version 4 did."""
    old = PersonSegmenter(SegmenterNet((4, 8, 8)), (4, 8, 8), {"steps": 1}).save(
        tmp_path / "old.pt")
    with pytest.raises(ConfigError, match="inner frames only: train it again .* or set "
                                          "edge_frames: false"):
        make_encoder("egoflow", site="hospital", mask="segmenter", segmenter=str(old))
    inner = make_encoder("egoflow", site="hospital", mask="segmenter", segmenter=str(old),
                         edge_frames=False)
    assert list(inner.read_frames(8)) == list(range(1, 7))
    shipped = make_encoder("egoflow", site="hospital", mask="segmenter")
    assert list(shipped.read_frames(8)) == list(range(8))
    assert cache_key(inner) != cache_key(shipped)


def test_egoflow_without_the_segmenter_keeps_its_config_and_cache_key():
    enc = make_encoder("egoflow", site="hospital")
    assert "segmenter" not in enc.config and "segmenter_sha256" not in enc.config
    assert "edge_frames" not in enc.config  # the residual test reads the inner frames only
    # version 5's key (version 4's, before the segmenter existed: egoflow-6f9308227727); it
    # changes only with the version or a key of the residual encoder's
    assert cache_key(enc) == "egoflow-a0c42e78c32f"


def test_train_segmenter_cli_refuses_bad_input_in_one_line(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "seg.pt"
    out.write_bytes(b"x")
    assert main(["train-segmenter", "--data", str(tiny_dataset), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "exists; pass --force" in err and err.count("\n") == 1
    assert main(["train-segmenter", "--data", str(tiny_dataset), "--out",
                 str(tmp_path / "b.pt"), "--steps", "0"]) == 2
    assert "steps must be an integer >= 1" in capsys.readouterr().err
    assert out.read_bytes() == b"x"


def test_cli_trains_and_writes_a_segmenter(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "seg.pt"
    assert main(["train-segmenter", "--data", str(tiny_dataset), "--out", str(out),
                 "--train-scenes", "1", "--val-scenes", "0", "--steps", "3", "--workers",
                 "1"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    assert PersonSegmenter.load(out).meta["steps"] == 3
    assert math.isfinite(PersonSegmenter.load(out).meta["final_loss"])
    assert PersonSegmenter.load(out).widths == (12, 24, 32)  # the default


def test_cli_trains_a_segmenter_of_given_widths(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "seg.pt"
    assert main(["train-segmenter", "--data", str(tiny_dataset), "--out", str(out),
                 "--train-scenes", "1", "--val-scenes", "0", "--steps", "2", "--workers",
                 "1", "--widths", "4,8,12"]) == 0
    seg = PersonSegmenter.load(out)
    assert seg.widths == (4, 8, 12)
    assert seg.net.e1[0].out_channels == 4 and seg.net.e3[2].out_channels == 12
    capsys.readouterr()  # the training's progress bars
    for bad in ("4,8", "4,8,0", "4,x,8"):
        with pytest.raises(SystemExit) as exc:  # argparse's usage errors leave so
            main(["train-segmenter", "--data", str(tiny_dataset), "--out",
                  str(tmp_path / "b.pt"), "--widths", bad])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert f"{bad!r}" in err and err.count("\n") == 1
    assert not (tmp_path / "b.pt").exists()


@pytest.mark.parametrize("widths", [(8, 8), (8, 0, 8), (8, 8.5, 8), "888"])
def test_train_person_segmenter_refuses_bad_widths(tiny_dataset, widths):
    with pytest.raises(ConfigError, match="widths must be three integers"):
        train_person_segmenter(tiny_dataset, train_scenes=1, val_scenes=0, steps=1,
                               widths=widths, workers=1, progress=False)


def test_blob_weights_by_hand():
    from egomod.encoders.person_segmenter import _blob_weights

    m = np.zeros((8, 8), bool)
    m[1:3, 1:3] = True  # 4 px: weight 8 / 4 = 2
    m[5:8, 4:8] = True  # 12 px: weight max(1, 8 / 12) = 1
    centres, w = _blob_weights(m, 8.0)
    assert centres.tolist() == [[2, 2], [6, 6]]  # centroids (1.5, 1.5) and (6, 5.5), rounded
    assert np.all(w[1:3, 1:3] == 2.0) and w.sum() == 64 + 4
    empty, w0 = _blob_weights(np.zeros((4, 4), bool), 8.0)
    assert empty.shape == (0, 2) and np.all(w0 == 1.0)


def test_training_windows_draw_every_frame_and_centre_on_people():
    # one 2 x 2 px person per frame, at a random place; 3 clips of 8 frames of 40 x 40 px
    rng = np.random.default_rng(3)
    masks = np.zeros((3, 8, 40, 40), bool)
    where = rng.integers(0, 39, size=(3, 8, 2))
    for c in range(3):
        for f in range(8):
            i, j = where[c, f]
            masks[c, f, i:i + 2, j:j + 2] = True
    draw = np.random.default_rng(0)
    frames, centred = np.zeros(8, int), 0
    for _ in range(4000):
        c, f, i0, j0, weight = draw_window(draw, masks, 16, 8.0)
        assert 0 <= i0 <= 24 and 0 <= j0 <= 24 and weight.shape == (40, 40)
        frames[f] += 1
        ci, cj = where[c, f] + 1  # the blob's centroid, rounded
        centred += (i0 <= ci < i0 + 16) and (j0 <= cj < j0 + 16)
    # the clip's ends are drawn as often as its inner frames (egoflow reads them too)
    assert frames.min() > 4000 / 8 * 0.8 and frames[[0, 7]].sum() > 4000 / 8 * 1.6
    # 60 % of the windows hold a person by construction, the uniform rest ~16² / 40² of the
    # time: ~0.66 in all, against ~0.16 for windows placed uniformly
    assert 0.6 < centred / 4000 < 0.75


def test_office_segmenter_finds_walkers_across_the_room():
    """The office's shipped segmenter on walkers rendered for the test, 3, 6 and 9 m ahead
    of a still robot looking east along the main room: most of each one's pixels."""
    from egomod.maps import Site
    from egomod.sim.render import Renderer

    seg = PersonSegmenter.load(maps_dir() / "office" / SEGMENTER_FILE)
    enc = make_encoder("egoflow", site="office")
    renderer = Renderer.from_geometry(Site.load("office").geometry, enc.camera)
    pose = pose_from_xy_yaw(1.0, 6.0, 0.0)

    def walkers(t):
        return np.array([[4.0, 5.0 + 1.2 * t], [7.0, 6.8], [10.0 - 1.2 * t, 5.5]])

    ids = np.array([3, 4, 5])
    clip = np.stack([renderer.render(pose, walkers(0.25 * f), ids) for f in range(8)])
    mask = seg.segment(clip)[1:7]
    truth = np.stack([renderer.walker_mask(pose, walkers(0.25 * f), ids) for f in range(1, 7)])
    assert (mask & truth).sum() / (mask | truth).sum() > 0.7
    for k in range(3):
        own = np.stack([renderer.walker_mask(pose, walkers(0.25 * f)[k:k + 1], ids[k:k + 1])
                        for f in range(1, 7)])
        assert own.any() and (mask & own).sum() >= 0.6 * own.sum(), k
