"""World-frame encoders (detections, egoflow), the world token layout, and the probe."""

from __future__ import annotations

import math

import numpy as np
import pytest

from egomod.encoders import (
    DETECTIONS_CHANNELS,
    EGOFLOW_CHANNELS,
    cache_key,
    encode_dataset,
    load_features,
    make_encoder,
)
from egomod.encoders.world import WorldTokens
from egomod.errors import CheckpointError, ConfigError, InvalidArgumentError
from egomod.probe import sign_accuracy
from egomod.sim.camera import pose_from_xy_yaw

CH = {name: i for i, (name, _) in enumerate(DETECTIONS_CHANNELS)}


@pytest.fixture(scope="module")
def office_tokens():
    return WorldTokens("office", 16)


def still_poses(x: float, y: float, yaw: float, frames: int = 8) -> np.ndarray:
    return np.stack([pose_from_xy_yaw(x, y, yaw)] * frames)


def test_world_tokens_tile_the_map_in_the_decoders_layout(office_tokens):
    w = office_tokens
    h, wd = w.grid.shape  # office: 32 x 49 cells
    assert w.cell_token[0, 0] == 0 and w.cell_token[-1, -1] == 16 * 16 - 1
    assert w.cell_token[0, -1] == 15 and w.cell_token[-1, 0] == 15 * 16  # row 0 = lowest y
    # token (ti, tj) holds rows [floor(ti·H/g), floor((ti+1)·H/g)): monotone, no gaps
    assert np.all(np.diff(w.cell_token // 16, axis=0) >= 0)
    assert set(np.unique(w.cell_token).tolist()) == set(range(256))
    x0, y0 = w.grid.origin
    assert w.token_of(np.array([x0 - 1.0]), np.array([y0]))[0] == -1  # off the map


def test_detections_tokens_by_hand(office_tokens):
    enc = make_encoder("detections", site="office")
    assert enc.dim == len(DETECTIONS_CHANNELS) == 16 and enc.tokens == 256
    # Two people walking north (90°) at (7.0, 1.35), one walking east at the same spot.
    ego = np.array([[0.5, 7.0, 1.35, math.pi / 2], [1.0, 7.05, 1.36, math.pi / 2 + 0.1],
                    [1.5, 7.0, 1.3, 0.0]])
    tok = enc.encode_inputs({"frame_poses": still_poses(7.0, 4.5, -math.pi / 2)[None],
                             "ego": [ego]})[0]
    n = int(office_tokens.token_of(np.array([7.0]), np.array([1.35]))[0])
    t = tok[n]
    assert t[CH["bin_2"]] == pytest.approx(math.log1p(2)) and t[CH["bin_0"]] == pytest.approx(
        math.log1p(1))
    assert t[CH["count"]] == pytest.approx(math.log1p(3))
    assert t[CH["sum_cos"]] == pytest.approx(1 + math.cos(math.pi / 2 + 0.1), abs=1e-6)
    assert t[CH["sum_sin"]] == pytest.approx(2 - (1 - math.sin(math.pi / 2 + 0.1)), abs=1e-6)
    assert t[CH["cos"]] == pytest.approx(t[CH["sum_cos"]] / 3, abs=1e-6)
    others = np.delete(np.arange(256), n)
    assert np.all(tok[others, :CH["sum_sin"] + 1] == 0)  # no evidence anywhere else
    # the robot stands in the room looking south at the door: its token is 'robot', the
    # corridor beyond the partition is not seen, the room in front is
    r = int(office_tokens.token_of(np.array([7.0]), np.array([4.5]))[0])
    assert tok[r, CH["robot"]] == 1.0 and tok[:, CH["robot"]].sum() == pytest.approx(1.0)
    ahead = int(office_tokens.token_of(np.array([7.0]), np.array([3.6]))[0])
    behind = int(office_tokens.token_of(np.array([7.0]), np.array([8.0]))[0])
    assert tok[ahead, CH["seen"]] > 0.5 and tok[behind, CH["seen"]] == 0.0


def test_world_encoders_refuse_frames_alone_and_bad_inputs():
    enc = make_encoder("detections", site="office")
    with pytest.raises(InvalidArgumentError, match="reads the robot's poses"):
        enc.encode(np.zeros((8, 16, 16, 3), np.uint8))
    with pytest.raises(InvalidArgumentError, match="missing \\['ego'\\]"):
        enc.encode_inputs({"frame_poses": np.zeros((1, 8, 7))})
    with pytest.raises(InvalidArgumentError, match="frame_poses must be"):
        enc.encode_inputs({"frame_poses": np.zeros((1, 5, 7)), "ego": [np.zeros((0, 4))]})
    flow = make_encoder("egoflow", site="office")
    with pytest.raises(InvalidArgumentError, match="needs the robot's pose at every frame"):
        flow.encode(np.zeros((8, 128, 128, 3), np.uint8))
    with pytest.raises(InvalidArgumentError, match="the camera .* is 128 x 128"):
        flow.encode_inputs({"frames": np.zeros((1, 8, 32, 32, 3), np.uint8),
                            "frame_poses": still_poses(7.0, 4.5, 0.0)[None]})


def test_egoflow_residual_test_is_checked_and_keys_the_cache():
    with pytest.raises(ConfigError, match="residual_test must be one of .* got 'any'"):
        make_encoder("egoflow", site="office", residual_test="any")
    assert make_encoder("egoflow", site="office").config["residual_test"] == "either"
    assert (cache_key(make_encoder("egoflow", site="office", residual_test="both"))
            != cache_key(make_encoder("egoflow", site="office")))


def test_versions_enter_the_cache_key():
    enc = make_encoder("detections", site="office")
    key = cache_key(enc)
    type(enc).version, old = 99, type(enc).version
    try:
        assert cache_key(enc) != key
    finally:
        type(enc).version = old
    assert cache_key(make_encoder("detections", site="office")) == key


@pytest.mark.parametrize("test", ["either", "both"])
def test_egoflow_finds_a_walker_crossing_in_front_of_a_still_robot(test):
    """A walker crosses the room from west to east 3 m in front of a robot that looks north;
    egoflow, from the frames and the robot's poses alone, puts it there, walking east. With
    the one-sided test (the default) its ghosts are found too, and a few matches pair a ghost
    with the walker the wrong way round."""
    from egomod.maps import Site
    from egomod.sim.render import Renderer, walls_and_solids

    enc = make_encoder("egoflow", site="office", residual_test=test)
    site = Site.load("office")
    seg, groups, solids = walls_and_solids(site.geometry)
    renderer = Renderer(seg, groups, enc.camera, solids=solids)
    poses = still_poses(6.0, 3.6, math.pi / 2)
    xs = 5.0 + 1.2 * 0.25 * np.arange(8)  # 1.2 m/s east, a frame every 0.25 s
    clip = np.stack([renderer.render(p, np.array([[x, 6.6]]), np.array([3]))
                     for p, x in zip(poses, xs, strict=True)])
    det = enc.flow_detections(clip, poses)
    assert len(det) >= 3
    assert np.all(np.abs(det[:, 1] - 6.6) < 0.6)  # on the walker's line
    east = np.cos(det[:, 2]) > 0.9
    assert east.all() if test == "both" else east.mean() >= 0.75  # heading east
    assert np.median(det[:, 3]) == pytest.approx(1.2, abs=0.35)
    # with nobody there, nothing moves by itself
    empty = np.stack([renderer.render(p) for p in poses])
    assert len(enc.flow_detections(empty, poses)) == 0
    tok = enc.tokens_of(clip, poses)
    ch = {n: i for i, (n, _) in enumerate(EGOFLOW_CHANNELS)}
    assert tok[:, ch["sum_cos"]].sum() > 2.0 and abs(tok[:, ch["sum_sin"]].sum()) < 1.0


@pytest.mark.parametrize("heading", [-math.pi / 2, math.pi / 2])
def test_egoflow_one_sided_test_sees_a_walker_on_the_line_of_sight(heading):
    """A walker comes straight at a still robot (or walks straight away from it), 1.3–3.5 m
    ahead: its flat-coloured body covers its own outline of 0.75 s before and after, so the
    two-sided test finds no walker going that way; the one-sided test finds it, heading
    toward (away from) the robot, on its line."""
    from egomod.maps import Site
    from egomod.sim.render import Renderer, walls_and_solids

    site = Site.load("office")
    poses = still_poses(6.0, 3.6, math.pi / 2)
    t = 0.25 * np.arange(8)
    y0 = 7.0 if heading < 0 else 5.0
    walker = np.stack([np.full(8, 6.0), y0 + 1.2 * t * math.sin(heading)], axis=1)
    found = {}
    for test in ("either", "both"):
        enc = make_encoder("egoflow", site="office", residual_test=test)
        seg, groups, solids = walls_and_solids(site.geometry)
        renderer = Renderer(seg, groups, enc.camera, solids=solids)
        clip = np.stack([renderer.render(p, w[None], np.array([3]))
                         for p, w in zip(poses, walker, strict=True)])
        det = enc.flow_detections(clip, poses)
        found[test] = det[np.sin(det[:, 2]) * np.sign(heading) > 0.9]  # the right way
    assert len(found["both"]) == 0
    assert len(found["either"]) >= 3
    assert np.all(np.abs(found["either"][:, 0] - 6.0) < 0.4)
    assert np.all((found["either"][:, 1] > 4.5) & (found["either"][:, 1] < 7.5))


@pytest.mark.parametrize("heading", [-math.pi / 2, math.pi / 2])
def test_egoflow_foot_is_the_walkers_at_the_frame_not_its_nearest_ghosts(heading):
    """A walker comes straight at a still robot from 8.5 m (or walks away from 5 m) at
    1.2 m/s: with the one-sided test its blob holds the walker and its ghosts 0.75 s before
    and after, and the blob's lowest row is the foot of whichever is nearest. ``current_foot``
    (version 4) finds the foot the walker has at each inner frame, within 0.15 m of its front
    (the renderer's people are 0.25 m cylinders: the camera sees the front; measured
    0.00-0.09 m), and with ``head_range`` its head as well (0.05-0.17 m); the blob's lowest
    row (version 3) is 0.3-1.1 m nearer (measured 0.94, 0.82, 0.83, 0.90, 0.60, 0.30 m
    coming, 0.29-0.93 m going away)."""
    from egomod.encoders.egoflow import VERSION_3_KEYS
    from egomod.sim.camera import camera_centre

    poses = still_poses(6.0, 3.6, math.pi / 2)
    t = 0.25 * np.arange(8)
    y0 = 8.5 if heading < 0 else 5.0
    walker = np.stack([np.full(8, 6.0), y0 + 1.2 * t * math.sin(heading)], axis=1)
    errors = {}
    for name, keys in (("current", {}), ("current, head range", {"head_range": True}),
                       ("lowest", {"current_foot": False}), ("version 3", VERSION_3_KEYS)):
        enc = make_encoder("egoflow", site="office", **keys)
        renderer = _office_renderer(enc.camera)
        clip = np.stack([renderer.render(p, w[None], np.array([3]))
                         for p, w in zip(poses, walker, strict=True)])
        centre = camera_centre(poses[0], enc.camera)[:2]
        errors[name] = []
        for f in range(1, 7):
            sight = (walker[f] - centre) / np.linalg.norm(walker[f] - centre)
            front = walker[f] - 0.25 * sight
            feet = enc.foot_points(clip, poses, f)
            errors[name].append(np.linalg.norm(feet - front, axis=1).min())
    assert max(errors["current"]) < 0.15
    assert max(errors["current, head range"]) < 0.25  # its top is the walker's head at f too
    assert min(errors["lowest"]) > 0.25 and np.mean(errors["lowest"]) > 0.6
    # version 3's opening put the blob a pixel lower still: nearer again
    assert np.mean(errors["version 3"]) > np.mean(errors["lowest"])


def test_egoflow_mask_opening_keeps_the_two_by_two_squares_in_place():
    """The residual mask is cleaned by an opening with a 2 x 2 square: the union of the
    2 x 2 squares of pixels inside it, nothing moved. OpenCV's ``MORPH_OPEN`` with that
    kernel (versions 1-3, ``shifted_opening``) moves each blob one pixel down and right."""
    import cv2

    enc = make_encoder("egoflow", site="office")
    shifted = make_encoder("egoflow", site="office", shifted_opening=True)
    rng = np.random.default_rng(7)
    for _ in range(20):
        mask = rng.random((24, 24)) < 0.55
        squares = np.zeros_like(mask)
        for y in range(23):
            for x in range(23):
                if mask[y:y + 2, x:x + 2].all():
                    squares[y:y + 2, x:x + 2] = True
        assert np.array_equal(enc._opened(mask), squares)
        assert np.array_equal(shifted._opened(mask), cv2.morphologyEx(
            mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((2, 2), np.uint8)).astype(bool))
    block = np.zeros((8, 8), bool)
    block[2:5, 2:5] = True
    assert np.array_equal(enc._opened(block), block)
    assert np.array_equal(shifted._opened(block), np.roll(block, (1, 1), axis=(0, 1)))


def test_egoflow_residuals_of_a_still_robot_are_zero_on_the_static_world_and_nan_out_of_range():
    """A still robot looks north along the hospital's central corridor; a walker crosses it
    3 m ahead. The static world's prediction of frame f is then frame f - 3 and f + 3 as they
    are: the residuals are 0 on every static pixel that has a prediction, above the residual
    threshold on the walker, and NaN (untested) where nothing is in the camera's range behind
    a pixel and nowhere else inside the frame (its outermost pixels, whose interpolated
    prediction reaches past the edge, may be untested too)."""
    from egomod.maps import Site
    from egomod.sim.render import Renderer, walls_and_solids

    enc = make_encoder("egoflow", site="hospital")
    seg, groups, solids = walls_and_solids(Site.load("hospital").geometry)
    renderer = Renderer(seg, groups, enc.camera, solids=solids)
    poses = still_poses(13.0, 10.0, math.pi / 2)
    walker = np.stack([12.0 + 1.2 * 0.25 * np.arange(8), np.full(8, 13.0)], axis=1)
    clip = np.stack([renderer.render(p, w[None], np.array([3]))
                     for p, w in zip(poses, walker, strict=True)])
    f = 3
    before, after = enc.residuals(clip, poses, f)
    out_of_range = ~np.isfinite(renderer.depth(poses[f]))
    assert out_of_range.sum() > 100  # the corridor runs on beyond the camera's 12 m
    for res, g in ((before, f - 3), (after, f + 3)):
        assert res.shape == clip.shape[1:3] and res.dtype == np.float32
        assert np.isnan(res[out_of_range]).all()
        inner = (slice(1, -1), slice(1, -1))
        assert np.array_equal(np.isnan(res[inner]), out_of_range[inner])
        people = (renderer.walker_mask(poses[f], walker[f][None], np.array([3]))
                  | renderer.walker_mask(poses[g], walker[g][None], np.array([3])))
        static = ~people & ~np.isnan(res)
        assert static.sum() > 0.9 * res.size
        assert np.abs(res[static]).max() < 1e-3
        assert np.nanmax(res[people]) > enc.cfg.residual_grey


@pytest.mark.parametrize("test", ["either", "both"])
def test_egoflow_sees_a_walker_while_the_robot_drives_and_turns(test):
    from egomod.maps import Site
    from egomod.sim.render import Renderer, walls_and_solids

    enc = make_encoder("egoflow", site="office", residual_test=test)
    site = Site.load("office")
    seg, groups, solids = walls_and_solids(site.geometry)
    renderer = Renderer(seg, groups, enc.camera, solids=solids)
    t = 0.25 * np.arange(8)
    poses = np.stack([pose_from_xy_yaw(3.0 + 0.8 * k, 4.0, 0.15 * k) for k in t])
    walker = np.stack([np.full(8, 8.0), 3.8 + 1.1 * t], axis=1)  # north, clear of the table
    clip = np.stack([renderer.render(p, w[None], np.array([5]))
                     for p, w in zip(poses, walker, strict=True)])
    det = enc.flow_detections(clip, poses)
    assert len(det) >= 2
    north = np.sin(det[:, 2]) > 0.7  # northwards, in the world frame
    assert north.mean() >= (0.75 if test == "both" else 2 / 3)
    # what the tokens pool: the summed heading points north
    resultant = math.atan2(np.sin(det[:, 2]).sum(), np.cos(det[:, 2]).sum())
    assert abs(resultant - math.pi / 2) < math.radians(30)


def _office_renderer(camera):
    from egomod.maps import Site
    from egomod.sim.render import Renderer, walls_and_solids

    seg, groups, solids = walls_and_solids(Site.load("office").geometry)
    return Renderer(seg, groups, camera, solids=solids)


def test_egoflow_finds_nobody_when_the_robot_drives_past_walls_and_furniture():
    """Nobody there; the robot drives 1.4 m south-west past the office's tables and a wall
    corner. What the residual test then finds is its own motion: pixels it uncovers (nothing
    to predict them from) and the walls' shading, which changes with the view. Each check of
    version 3 removes part of it; together, all."""
    v3 = make_encoder("egoflow", site="office")
    renderer = _office_renderer(v3.camera)
    yaw = 5 * math.pi / 4
    t = 0.25 * np.arange(8)
    poses = np.stack([pose_from_xy_yaw(12.0 + 0.8 * k * math.cos(yaw),
                                       8.0 + 0.8 * k * math.sin(yaw), yaw) for k in t])
    clip = np.stack([renderer.render(p) for p in poses])
    found = {}
    for vis in (False, True):
        for foot in (False, True):
            enc = make_encoder("egoflow", site="office", check_visibility=vis, check_foot=foot)
            found[vis, foot] = len(enc.flow_detections(clip, poses))
    assert found[False, False] >= 10  # version 2
    assert found[True, False] > 0 and found[False, True] > 0
    assert found[True, True] == 0
    assert len(v3.flow_detections(clip, poses)) == 0  # the default


def test_egoflow_static_flow_hides_what_the_other_pose_cannot_see():
    """From its own pose every static point is visible. After a step past a table, the points
    the check hides are hidden: a depth image four times finer, taken from the second pose,
    has something nearer on the line to each of them (an independent ray-cast)."""
    from egomod.sim.camera import CameraConfig, camera_centre

    enc = make_encoder("egoflow", site="office")
    renderer = _office_renderer(enc.camera)
    p0 = pose_from_xy_yaw(8.0, 6.0, 0.4)
    d0 = renderer.depth(p0)
    same = enc.static_flow(d0, p0, p0, depth1=d0)
    known = np.isfinite(d0)
    assert np.isfinite(same[known]).all()
    assert np.abs(same[known]).max() < 1e-6
    p1 = pose_from_xy_yaw(8.3, 5.3, 0.4)  # 0.76 m on, to the right
    plain = enc.static_flow(d0, p0, p1)
    checked = enc.static_flow(d0, p0, p1, depth1=renderer.depth(p1))
    land = enc._uv + plain
    h, w = d0.shape
    with np.errstate(invalid="ignore"):
        in_view = (known & (land[..., 0] >= 0) & (land[..., 0] < w) & (land[..., 1] >= 0)
                   & (land[..., 1] < h))  # what leaves the view has no prediction either way
    hidden = in_view & ~np.isfinite(checked[..., 0])
    assert hidden.sum() >= 100
    fine = 4
    cam = CameraConfig.from_dict({**enc.camera.to_dict(), "width_px": w * fine,
                                  "height_px": h * fine})
    d_fine = _office_renderer(cam).depth(p1)
    iv, iu = (land[hidden][:, ::-1] * fine).astype(int).T
    pts = enc.static_points(d0, p0)[hidden][:, :2]
    rng = np.hypot(*(pts - camera_centre(p1, enc.camera)[:2]).T)
    assert np.mean(rng > d_fine[iv, iu] + 0.02) >= 0.95


def test_egoflow_foot_check_drops_a_blob_on_a_wall_and_keeps_one_on_the_floor():
    """A blob whose lowest pixel shows a wall would put its walker's foot on the floor behind
    that wall: dropped with check_foot, kept without; a blob on open floor is kept."""
    from egomod.encoders.egoflow import EgoFlowEncoder

    class GivenMask(EgoFlowEncoder):
        given = None

        def masks_of(self, clip, frame_poses, f, depth=None):
            return self.given, None

    pose = pose_from_xy_yaw(3.0, 3.0, 0.0)
    poses = np.stack([pose] * 8)
    probe = make_encoder("egoflow", site="office")
    d = probe._renderer.depth(pose)
    h, w = d.shape
    rows = np.arange(h)[:, None]
    # a pixel whose floor point is far behind what the map shows there is on a wall
    wall = np.zeros((h, w), bool)
    floor = np.zeros((h, w), bool)
    for v in range(h // 2, h - 4):
        for u in range(4, w - 4):
            p = probe._floor_point(u + 0.5, v + 1.0, pose)
            if p is None:
                continue
            r = np.hypot(*(p - pose[:2]))
            wall[v, u] = np.isfinite(d[v, u]) and r > 1.5 * d[v, u] + 0.5
            floor[v, u] = abs(r - d[v, u]) < 0.05 * r
    assert wall.any() and floor.any()
    clip = np.zeros((8, h, w, 3), np.uint8)
    for where, kept in ((wall, 0), (floor, 1)):
        v, u = np.argwhere(where)[0]
        blob = (rows >= v - 3) & (rows <= v) & (np.abs(np.arange(w)[None] - u) <= 1)
        for check, n in ((True, kept), (False, 1)):
            enc = GivenMask(site="office", check_foot=check)
            enc.given = blob
            assert len(enc.foot_points(clip, poses, 3)) == n, (where is wall, check)


def test_encode_dataset_with_world_encoders(tmp_path):
    from egomod.sim.dataset import Dataset, DatasetConfig, generate

    out = tmp_path / "ds"
    generate(DatasetConfig(site="office", scenes=("office_base", "office_dense"),
                           clips_per_scene=3, clip_stride_s=1.0, horizons_s=(3.0, 5.0),
                           warmup_s=2.0), out, progress=False)
    ds = Dataset(out)
    enc = make_encoder("detections", site="office")
    encode_dataset(out, enc, progress=False)
    f = load_features(out, enc, "office_dense")
    assert f.shape == (3, 256, 16)
    sh = ds.load_shard("office_dense", ["ego", "ego_offsets", "frame_poses"])
    off = sh["ego_offsets"]
    for k in range(3):  # the cache holds what the encoder computes from the shard
        direct = enc.tokens_of(sh["frame_poses"][k], sh["ego"][off[k]:off[k + 1]])
        assert np.allclose(f[k], direct, atol=1e-2)  # float16 storage
    flow = make_encoder("egoflow", site="office")
    encode_dataset(out, flow, progress=False, scenes=["office_base"])
    assert load_features(out, flow, "office_base").shape == (3, 256, 16)


def test_sign_accuracy_by_hand():
    truth = np.array([[0.0, 1.0], [0.0, -0.5], [0.2, 0.1], [np.nan, np.nan], [0.0, 0.4]])
    pred = np.array([[0.0, 0.3], [0.0, 0.2], [0.0, -1.0], [0.0, 0.0], [0.0, -0.1]])
    acc, n, majority = sign_accuracy(pred, truth, 1, 0.3)
    assert n == 3 and acc == pytest.approx(1 / 3) and majority == pytest.approx(2 / 3)
    assert sign_accuracy(pred, truth, 0, 0.3)[1] == 0


def test_probe_feature_sets_and_the_pooled_probe_on_a_known_signal():
    # the two feature sets by hand, an unknown one refused, and fit_and_score recovering a
    # direction that is the tokens' sum (a pooled read-out) on held-out samples
    from egomod.errors import InvalidArgumentError
    from egomod.probe import _features, fit_and_score

    t = np.arange(2 * 3 * 2, dtype=float).reshape(2, 3, 2)  # K=2 clips, N=3 tokens, D=2
    assert _features(t, "pooled").tolist() == [[6.0, 9.0], [24.0, 27.0]]
    assert _features(t).shape == (2, 3 * 2 + 2)
    with pytest.raises(InvalidArgumentError, match="'flat'"):
        _features(t, "flat")
    rng = np.random.default_rng(0)

    def sample(k):
        tok = rng.normal(size=(k, 64, 2))
        return _features(tok, "pooled"), tok.sum(axis=1) * 0.1  # (v_x, v_y) = 0.1 · sums

    test = sample(200)
    pred, lam = fit_and_score(sample(200), sample(100), test)
    assert lam in (0.1, 1.0, 10.0, 100.0, 1000.0)
    keep = np.abs(test[1][:, 1]) > 0.3
    assert np.mean(np.sign(pred[keep, 1]) == np.sign(test[1][keep, 1])) > 0.95


def test_view_geometry_and_its_classes_by_hand():
    from egomod.errors import InvalidArgumentError
    from egomod.probe import GEOMETRY_CLASSES, geometry_class, view_geometry

    # straight toward the camera from 5 m (|cos| 1), and across it at 2 m (|cos| 0)
    assert view_geometry([[0, 0]], [[3, 4]], [[-0.6, -0.8]]) == pytest.approx((1.0, 5.0))
    assert view_geometry([[0, 0]], [[0, 2]], [[1, 0]]) == pytest.approx((0.0, 2.0))
    radial, rng = view_geometry([[0, 0], [1, 1]], [[3, 4], [1, 3]], [[-0.6, -0.8], [1, 0]])
    assert (radial, rng) == pytest.approx((0.5, 3.5))
    with pytest.raises(InvalidArgumentError, match="standing still"):
        view_geometry([[0, 0]], [[1, 1]], [[0, 0]])
    labels = geometry_class([0.95, 0.5, np.nan, 0.95, 0.91], [3.0, 8.0, 1.0, 4.0, 7.0])
    assert labels.tolist() == ["radial, near < 4 m", "oblique, far > 7 m", "",
                               "radial, mid 4-7 m", "radial, far > 7 m"]
    assert set(labels.tolist()) - {""} <= set(GEOMETRY_CLASSES)


def test_accuracy_by_geometry_by_hand():
    from egomod.probe import GEOMETRY_CLASSES, accuracy_by_geometry

    # rows (v_x, v_y, n, people, radial, range): two radial near clips, one oblique far
    truth = np.array([[0.0, 1.0, 5, 1, 0.95, 2.0],    # N/S pair only
                      [-0.5, -0.6, 5, 1, 0.95, 3.0],  # both axes count
                      [0.1, 0.5, 5, 1, 0.2, 9.0]])    # N/S only (|v_x| 0.1 <= 0.3)
    pred = np.array([[0.0, 0.2], [0.4, -0.1], [0.0, -0.3]])
    got = accuracy_by_geometry(pred, truth, 0.3)
    assert set(got) == set(GEOMETRY_CLASSES)
    assert got["radial, near < 4 m"] == (pytest.approx(2 / 3), 3)  # right, wrong (x), right
    assert got["oblique, far > 7 m"] == (0.0, 1)
    acc, n = got["radial, mid 4-7 m"]
    assert n == 0 and np.isnan(acc)


def test_direction_likelihood_exact_case_and_a_known_signal():
    from egomod.errors import InvalidArgumentError
    from egomod.probe import DirectionLikelihood

    # one cell: label +1 saw 3 walkers heading east there, label -1 one east and one west
    reader = DirectionLikelihood(cell=1.0, blur=0.0, alpha=1.0).fit(
        [[[0.5, 0.5, 0.0]] * 3, [[0.5, 0.5, 0.0], [0.5, 0.5, np.pi]]], [1, -1])
    east = np.log(4 / 11) - np.log(2 / 10)   # (3 + 1) / (3 + 8) vs (1 + 1) / (2 + 8)
    west = np.log(1 / 11) - np.log(2 / 10)
    assert reader.score([[0.5, 0.5, 0.0]]) == pytest.approx(east)
    assert reader.score([[0.5, 0.5, 0.0], [0.5, 0.5, np.pi]]) == pytest.approx(east + west)
    assert reader.score(np.zeros((0, 3))) == 0.0
    with pytest.raises(InvalidArgumentError, match="before fit"):
        DirectionLikelihood().score([[0.0, 0.0, 0.0]])
    with pytest.raises(InvalidArgumentError, match="both labels"):
        DirectionLikelihood().fit([[[0.0, 0.0, 0.0]]], [1])

    # a loop: label +1 walks east along y = 0 and west along y = 5, label -1 the other way;
    # a quarter of each clip's walkers go against it. Held-out clips of 4 detections.
    rng = np.random.default_rng(0)

    def clip(label, n=4):
        y = rng.choice([0.0, 5.0], size=n)
        east = (y == 0.0) == (label > 0)
        east ^= rng.random(n) < 0.25
        alpha = np.where(east, 0.0, np.pi) + rng.normal(0, 0.3, n)
        return np.c_[rng.uniform(0, 10, n), y + rng.normal(0, 0.3, n), alpha]

    labels = rng.choice([-1, 1], size=300)
    reader = DirectionLikelihood().fit([clip(lab) for lab in labels], labels)
    test = rng.choice([-1, 1], size=300)
    acc = np.mean([np.sign(reader.score(clip(lab))) == lab for lab in test])
    # Bayes rate ≈ 0.84: a 3-of-4 majority with 25 % counter-walkers is right 0.74, and half
    # of the 2-2 ties (0.21); a reader that ignored the sense would score 0.5
    assert acc > 0.75
    flipped = DirectionLikelihood().fit([clip(lab) for lab in labels], -labels)
    assert np.mean([np.sign(flipped.score(clip(lab))) == -lab for lab in test]) > 0.75


def test_probe_tokens_reads_a_channel_that_carries_the_velocity_and_not_one_that_does_not():
    """Tokens whose channels hold the clips' true (v_y, v_x) are read perfectly; the same
    tokens given to the wrong clips of the test scenes score about what a coin would."""
    from egomod.probe import probe_tokens

    rng = np.random.default_rng(0)
    splits = {"train": [f"tr{i}" for i in range(4)], "val": ["va0", "va1"],
              "test": ["te0", "te1"]}
    truth, tokens = {}, {}
    for s in sum(splits.values(), []):
        v = rng.uniform(-1.5, 1.5, size=(40, 2))
        truth[s] = np.column_stack([v, np.ones(40), np.ones(40), np.full(40, 0.5),
                                    np.full(40, 5.0)])
        tok = np.zeros((40, 4, 3))
        tok[:, 0, 0], tok[:, 1, 1] = v[:, 1], v[:, 0]
        tok[:, 2, 2] = rng.normal(size=40)  # noise
        tokens[s] = tok
    for features in ("pooled", "grid+pooled"):
        r = probe_tokens(splits, tokens, truth, name="oracle", features=features)
        assert r.ns_accuracy == 1.0 and r.ew_accuracy == 1.0 and r.r2 > 0.99
        assert r.ns_clips == int((np.abs(np.concatenate(
            [truth[s][:, 1] for s in splits["test"]])) > 0.3).sum())
    shuffled = {**tokens, **{s: tokens[s][rng.permutation(40)] for s in splits["test"]}}
    r = probe_tokens(splits, shuffled, truth, name="shuffled", features="pooled")
    assert 0.25 < r.ns_accuracy < 0.75 and r.r2 < 0.2
    with pytest.raises(InvalidArgumentError, match="train, val and test scenes"):
        probe_tokens({**splits, "val": []}, tokens, truth, name="x")


def test_egoflow_track_readout_fits_one_velocity_per_chain():
    """Chained floor points share their chain's least-squares velocity; a chain shorter than
    min_track_points and a standing person give nothing."""
    enc = make_encoder("egoflow", site="office", readout="tracks")
    dt = 0.25
    walker = [np.array([2.0 + 0.3 * k + (0.05 if k % 2 else -0.05), 5.0]) for k in range(6)]
    standing = [np.array([8.0, 3.0 + 0.01 * k]) for k in range(6)]
    brief = [np.array([5.0, 8.0 + 0.3 * k]) for k in range(2)]  # seen in two frames only
    feet = [np.array([walker[k], standing[k]] + ([brief[k]] if k < 2 else []))
            for k in range(6)]
    det = enc._track_detections(feet, dt)
    assert det.shape == (6, 4)
    assert np.allclose(det[:, :2], np.array(walker))
    # least squares over frames k = 0 … 5 of x = 2 + 0.3 k ∓ 0.05: the alternating part adds
    # Σ (k − 2.5)·e_k / Σ (k − 2.5)² = 0.15 / 17.5 m per frame
    assert np.allclose(det[:, 2], 0.0)
    assert np.allclose(det[:, 3], (0.3 + 0.15 / 17.5) / dt)
    two = make_encoder("egoflow", site="office", readout="tracks", min_track_points=2)
    assert len(two._track_detections(feet, dt)) == 8  # the brief one counts now
    with pytest.raises(ConfigError, match="readout must be one of"):
        make_encoder("egoflow", site="office", readout="chains")
    with pytest.raises(ConfigError, match="min_track_points must be >= 2"):
        make_encoder("egoflow", site="office", min_track_points=1)
    with pytest.raises(ConfigError, match="head_range must be true or false"):
        make_encoder("egoflow", site="office", head_range="yes")


def test_egoflow_head_range_averages_the_head_and_foot_ranges_on_one_line_of_sight():
    """A head 1.7 m tall seen at a row puts the walker at the range where that row meets 1.7 m;
    a foot point 20 % too far is moved halfway to it along its own line of sight, one 60 %
    too far is left alone (the blob's top was no head)."""
    from egomod.sim.camera import camera_centre, project_points

    enc = make_encoder("egoflow", site="office", head_range=True)
    pose = pose_from_xy_yaw(3.0, 4.0, 0.3)
    centre = camera_centre(pose, enc.camera)[:2]
    bearing = 0.3 + 0.2
    true = centre + 8.0 * np.array([math.cos(bearing), math.sin(bearing)])
    uv, _ = project_points(np.array([[*true, 1.7]]), pose, enc.camera)
    u, v = float(uv[0, 0]), float(uv[0, 1])
    for factor, expected_range in ((1.2, 0.5 * (8.0 + 9.6)), (1.6, 12.8)):
        foot = centre + factor * (true - centre)
        got = enc._head_ranged(foot, u, v, pose)
        rel = got - centre
        assert math.hypot(*rel) == pytest.approx(expected_range, rel=1e-3)
        assert math.atan2(rel[1], rel[0]) == pytest.approx(bearing, abs=1e-9)


def test_egoflow_depth_mask_is_the_people_a_depth_camera_sees():
    """With mask='depth' the moving pixels are those nearer than the map: for a walker in the
    open, the renderer's own pixels of it but its feet's last rows (within the 0.1 m margin
    of the floor behind them); the walker coming at the robot is found on its line, heading
    for the robot (tracks, head range)."""
    from egomod.maps import Site
    from egomod.sim.render import Renderer, walls_and_solids

    site = Site.load("office")
    enc = make_encoder("egoflow", site="office", mask="depth", readout="tracks",
                       head_range=True)
    assert enc.inputs == ("frames", "frame_poses", "depth")
    seg, groups, solids = walls_and_solids(site.geometry)
    renderer = Renderer(seg, groups, enc.camera, solids=solids)
    poses = still_poses(6.0, 3.6, math.pi / 2)
    t = 0.25 * np.arange(8)
    walker = np.stack([np.full(8, 6.0), 7.0 - 1.2 * t], axis=1)
    rgbd = [renderer.render_rgbd(p, w[None], np.array([3]))
            for p, w in zip(poses, walker, strict=True)]
    clip = np.stack([c for c, _ in rgbd])
    depth = np.stack([d for _, d in rgbd])
    assert np.array_equal(clip[2], renderer.render(poses[2], walker[2][None], np.array([3])))
    mask = enc.moving_mask(clip, poses, 2, depth)
    truth = renderer.walker_mask(poses[2], walker[2][None], np.array([3]))
    assert not (mask & ~truth).any() and mask.sum() >= 0.95 * truth.sum()
    missed = np.unique(np.nonzero(truth & ~mask)[0])
    assert missed.min() >= np.nonzero(truth)[0].max() - 2  # the lowest rows only
    zero = make_encoder("egoflow", site="office", mask="depth", depth_margin_m=1e-4)
    assert np.array_equal(zero.moving_mask(clip, poses, 2, depth), truth)
    tok = enc.encode_inputs({"frames": clip[None], "frame_poses": poses[None],
                             "depth": depth[None]})[0]
    det = enc.flow_detections(clip, poses, depth)
    assert len(det) == 8  # found in every frame, the first and last too (edge_frames)
    assert np.all(np.sin(det[:, 2]) < -0.95)  # south, toward the robot
    assert np.all(np.abs(det[:, 0] - 6.0) < 0.3)
    assert np.all(np.abs(det[:, 3] - 1.2) < 0.05)  # its speed, over the 1.75 s of the clip
    assert np.abs(det[:, 1] - walker[:, 1]).max() < 0.2  # its front: a body radius nearer
    inner = make_encoder("egoflow", site="office", mask="depth", readout="tracks",
                         head_range=True, edge_frames=False)
    assert list(inner.read_frames(8)) == list(range(1, 7)) == list(
        make_encoder("egoflow", site="office").read_frames(8))  # the residual test's
    six = inner.flow_detections(clip, poses, depth)
    assert np.allclose(six[:, :2], det[1:7, :2])  # the same floor points, the ends left out
    ch = {n: i for i, (n, _) in enumerate(EGOFLOW_CHANNELS)}
    assert tok[:, ch["sum_sin"]].sum() < -3.0
    with pytest.raises(InvalidArgumentError, match="missing \\['depth'\\]"):
        enc.encode_inputs({"frames": clip[None], "frame_poses": poses[None]})
    with pytest.raises(InvalidArgumentError, match="depth must be \\(1, 8, 128, 128\\)"):
        enc.encode_inputs({"frames": clip[None], "frame_poses": poses[None],
                           "depth": depth[None, :, :64]})
    with pytest.raises(InvalidArgumentError, match="NaN or negative"):
        enc.encode_inputs({"frames": clip[None], "frame_poses": poses[None],
                           "depth": np.full((1, *depth.shape), np.nan, np.float32)})
    with pytest.raises(ConfigError, match="mask must be one of"):
        make_encoder("egoflow", site="office", mask="lidar")


def test_a_dataset_with_depth_frames_feeds_the_depth_mask(tmp_path):
    from egomod.errors import DatasetError
    from egomod.sim.dataset import Dataset, DatasetConfig, generate

    cfg = dict(site="office", scenes=("office_dense",), clips_per_scene=2, clip_stride_s=1.0,
               horizons_s=(3.0, 5.0), warmup_s=2.0)
    out = tmp_path / "ds"
    generate(DatasetConfig(**cfg, depth_frames=True), out, progress=False)
    sh = Dataset(out).load_shard("office_dense", ["frames", "depth", "frame_poses"])
    assert sh["depth"].shape == sh["frames"].shape[:4] and sh["depth"].dtype == np.float16
    enc = make_encoder("egoflow", site="office", mask="depth")
    finite = sh["depth"][np.isfinite(sh["depth"])].astype(np.float64)  # inf: beyond range
    assert finite.size and finite.min() > 0
    assert finite.max() <= enc.camera.max_range_m + 0.01  # float16 rounding
    encode_dataset(out, enc, progress=False)
    f = load_features(out, enc, "office_dense")
    direct = enc.tokens_of(sh["frames"][1], sh["frame_poses"][1], sh["depth"][1])
    assert np.allclose(f[1], direct, atol=1e-2)
    plain = tmp_path / "plain"
    generate(DatasetConfig(**cfg), plain, progress=False)
    with pytest.raises(DatasetError, match="depth_frames: true"):
        encode_dataset(plain, enc, progress=False)


def test_a_model_on_depth_egoflow_predicts_from_a_clip_with_its_depth_images(tmp_path):
    """The whole chain for an RGB-D robot: a dataset with depth images, a model trained on
    egoflow(mask='depth') tokens, a prediction from a clip file that holds its depth (and a
    one-line refusal of a clip without)."""
    import torch

    from egomod.cli import main
    from egomod.predict import Predictor
    from egomod.sim.dataset import Dataset, DatasetConfig, generate
    from egomod.train import TrainConfig, train

    torch.set_num_threads(1)
    data = tmp_path / "rgbd"
    generate(DatasetConfig(site="office", scenes=("office_base", "office_dense", "office_fast"),
                           clips_per_scene=4, clip_stride_s=1.0, horizons_s=(3.0,),
                           warmup_s=2.0, depth_frames=True), data, progress=False)
    encoder = {"name": "egoflow", "mask": "depth", "readout": "tracks", "head_range": True}
    run = tmp_path / "run"
    train(data, run, TrainConfig(horizon_s=3.0, preset="world", epochs=1, batch_size=4,
                                 encoder=encoder), progress=False)
    pred = Predictor.from_checkpoint(run / "best.pt")
    assert pred.encoder.config["mask"] == "depth"
    # the checkpoint knows which egoflow made its tokens; an older version's is read as that
    # version read clips (the keys it lacked at their old values), a newer one is refused
    assert pred.checkpoint["encoder_version"] == pred.encoder.version == 5
    assert pred.encoder.config["edge_frames"] is True
    old = tmp_path / "old.pt"

    def written_by(version, lacking=()):
        """The checkpoint as an egoflow of ``version`` (None: unrecorded) would have written
        it, without the config keys it did not have; read back."""
        ckpt = {k: v for k, v in pred.checkpoint.items() if k != "encoder_version"}
        if version is not None:
            ckpt["encoder_version"] = version
        ckpt["encoder"] = {k: v for k, v in ckpt["encoder"].items() if k not in lacking}
        torch.save(ckpt, old)
        return Predictor.from_checkpoint(old).encoder.config

    version_5_keys = ("edge_frames",)
    cfg = written_by(4, version_5_keys)
    assert cfg["edge_frames"] is False and cfg["current_foot"] is True
    version_4_keys = ("current_foot", "shifted_opening")
    cfg = written_by(3, version_4_keys + version_5_keys)
    assert cfg["current_foot"] is False and cfg["shifted_opening"] is True
    assert cfg["check_visibility"] is True and cfg["check_foot"] is True
    assert cfg["edge_frames"] is False
    with pytest.raises(CheckpointError, match="trained on egoflow version 6 tokens, but this "
                                              "egomod's egoflow is version 5 and cannot"):
        written_by(6)
    # one written before the version was recorded reads clips as version 2 did
    cfg = written_by(None, version_4_keys + version_5_keys + ("check_visibility", "check_foot"))
    assert cfg["check_visibility"] is False and cfg["check_foot"] is False
    assert cfg["current_foot"] is False and cfg["shifted_opening"] is True
    scene = Dataset(data).splits["test"][0]
    sh = Dataset(data).load_shard(scene, ["frames", "poses", "frame_poses", "depth"])
    mod = pred.predict(sh["frames"][0], sh["poses"][0], frame_poses=sh["frame_poses"][0],
                       depth=sh["depth"][0])
    assert mod.flow.shape == pred.grid.shape
    with pytest.raises(InvalidArgumentError, match="reads a depth camera: the clip needs its "
                                                   "'depth' images"):
        pred.predict(sh["frames"][0], sh["poses"][0], frame_poses=sh["frame_poses"][0])
    clip = tmp_path / "clip.npz"
    np.savez(clip, frames=sh["frames"][0], pose=sh["poses"][0],
             frame_poses=sh["frame_poses"][0], depth=sh["depth"][0])
    assert main(["predict", "--checkpoint", str(run / "best.pt"), "--clip", str(clip),
                 "--out", str(tmp_path / "mod.npz")]) == 0
    no_depth = tmp_path / "rgb_only.npz"
    np.savez(no_depth, frames=sh["frames"][0], pose=sh["poses"][0],
             frame_poses=sh["frame_poses"][0])
    assert main(["predict", "--checkpoint", str(run / "best.pt"), "--clip", str(no_depth),
                 "--out", str(tmp_path / "mod2.npz")]) == 2
    # Table II runs on it: the clip ablations, without the video encoders' frame ablations
    from egomod.evaluate import table2

    rows = table2(Dataset(data), pred, 3.0)
    assert [r["ablation"] for r in rows] == ["baseline", "vision: no_motion", "vision: motion",
                                             "vision: other scene", "pose: random",
                                             "pose: initial"]
