import math

import numpy as np
import pytest

from egomod.errors import ConfigError
from egomod.grid import GridSpec
from egomod.mod import MapOfDynamics
from egomod.sim.detections import (
    associate_nearest,
    bhattacharyya_distance,
    compare_mods,
    detections_from_frames,
    frames_from_tracks,
    fuse_points,
    js_divergence,
    load_cameras,
    privileged_detections,
)


def test_associate_nearest_is_one_to_one_and_gated():
    prev = [[0.0, 0.0], [1.0, 0.0], [5.0, 5.0]]
    cur = [[1.1, 0.0], [0.05, 0.0], [9.0, 9.0]]
    pi, ci = associate_nearest(prev, cur, max_distance=0.5)
    assert sorted(zip(pi.tolist(), ci.tolist(), strict=True)) == [(0, 1), (1, 0)]
    # both current points nearest to previous 0: the closer one wins, the other takes what's left
    pi, ci = associate_nearest([[0, 0], [0.3, 0]], [[0.05, 0], [0.1, 0]], max_distance=1.0)
    assert dict(zip(ci.tolist(), pi.tolist(), strict=True)) == {0: 0, 1: 1}
    pi, ci = associate_nearest(np.zeros((0, 2)), cur)
    assert pi.size == ci.size == 0


def _crossing_tracks(dt=0.1, speed=1.2, n=41):
    # Agent 1 walks east along y = 0, agent 2 walks north along x = 0; they cross at the
    # origin with a small time offset (as real people would).
    t = np.arange(n) * dt
    s = (t - t[-1] / 2) * speed
    a = np.column_stack([t, np.full(n, 1.0), s, np.zeros(n)])
    b = np.column_stack([t, np.full(n, 2.0), np.zeros(n), s - 0.3])
    return np.concatenate([a, b])


def test_nearest_neighbour_recovers_alpha_on_two_crossing_agents():
    tracks = _crossing_tracks()
    det = privileged_detections(tracks, max_distance=0.6)
    assert len(det) == 2 * 40  # every consecutive pair of both agents
    east = np.isclose(det[:, 2], 0.0) & ~np.isclose(det[:, 1], 0.0)
    north = np.isclose(det[:, 1], 0.0) & ~np.isclose(det[:, 2], 0.0)
    np.testing.assert_allclose(det[east, 3], 0.0, atol=1e-9)
    np.testing.assert_allclose(det[north, 3], math.pi / 2, atol=1e-9)
    assert east.sum() + north.sum() >= 78  # the two detections at x = y = 0 are ambiguous


def test_ids_are_not_used():
    tracks = _crossing_tracks()
    shuffled = tracks.copy()
    shuffled[:, 1] = np.random.default_rng(0).permutation(len(tracks))  # garbage ids
    assert np.array_equal(privileged_detections(tracks), privileged_detections(shuffled))
    times, pos = frames_from_tracks(tracks)
    assert len(times) == 41 and all(len(p) == 2 for p in pos)


def test_detections_from_frames_drops_static_points():
    det = detections_from_frames([0.0, 0.1, 0.2], [[[0, 0]], [[0.001, 0]], [[0.2, 0]]],
                                 min_displacement=0.02)
    assert det.tolist() == [[0.2, 0.2, 0.0, 0.0]]


def test_fuse_points_merges_close_detections():
    got = fuse_points(np.array([[0.0, 0.0], [0.2, 0.0], [3.0, 3.0]]), radius=0.4)
    assert sorted(map(tuple, got.round(6).tolist())) == [(0.1, 0.0), (3.0, 3.0)]


def test_js_and_bhattacharyya_by_hand():
    assert float(js_divergence([1, 0], [1, 0])) == 0.0
    assert float(js_divergence([1, 0], [0, 1])) == pytest.approx(1.0)
    # p = (1, 0), q = (1/2, 1/2): m = (3/4, 1/4)
    want = 0.5 * math.log2(1 / 0.75) + 0.5 * (0.5 * math.log2(0.5 / 0.75) + 0.5 * math.log2(2))
    assert float(js_divergence([1, 0], [1, 1])) == pytest.approx(want)
    assert float(bhattacharyya_distance([1, 1], [1, 1])) == pytest.approx(0.0, abs=1e-12)
    assert float(bhattacharyya_distance([1, 0], [1, 1])) == pytest.approx(-math.log(math.sqrt(.5)))


def test_compare_mods_identical_and_opposite():
    g = GridSpec(origin=(0, 0), resolution=1.0, shape=(1, 2))
    a = MapOfDynamics.from_detections([0.5, 1.5], [0.5, 0.5], [0.0, 0.0], grid=g)
    same = compare_mods(a, a)
    assert same["flow_js"] == 0 and same["direction_angular_similarity"] == 1.0
    b = MapOfDynamics.from_detections([0.5, 1.5], [0.5, 0.5], [math.pi, math.pi], grid=g)
    opp = compare_mods(a, b)
    assert opp["flow_js"] == 0  # same amount of motion in the same cells ...
    assert opp["direction_angular_similarity"] == 0.0  # ... in opposite directions
    assert opp["direction_js"] == pytest.approx(1.0)


def test_load_cameras_errors(tmp_path):
    p = tmp_path / "cameras.yaml"
    p.write_text("cameras:\n  - {name: c1, x: 1, y: 2, yaw_deg: 90, hfov_deg: 100}\n")
    (cam,) = load_cameras(p)
    assert cam.yaw == pytest.approx(math.pi / 2) and cam.hfov == pytest.approx(math.radians(100))
    p.write_text("cameras:\n  - {name: c1, x: 1, y: 2, yaw_deg: 90, zoom: 3}\n")
    with pytest.raises(ConfigError, match=r"cameras\[0\].*zoom"):
        load_cameras(p)
    p.write_text("cameras:\n  - {name: c1, x: 1, yaw: 0}\n")
    with pytest.raises(ConfigError, match="missing 'y'"):
        load_cameras(p)


def test_a_camera_sees_only_its_field_of_view_and_not_through_walls():
    from egomod.sim.detections import SensorModel, observe

    wall = np.array([[[2.0, -1.0], [2.0, 1.0]]])  # a wall across x = 2 for |y| <= 1
    cam = SensorModel("c", 0.0, 0.0, 0.0, hfov=math.radians(90), max_range=10.0)
    pts = np.array([[1.0, 0.0],    # ahead, before the wall: seen
                    [3.0, 0.0],    # ahead, behind the wall: hidden
                    [3.0, 2.5],    # 40 degrees left, past the wall's end: seen
                    [0.0, 3.0],    # 90 degrees left: outside the 90-degree field of view
                    [-1.0, 0.0],   # behind the camera
                    [11.0, 5.0]])  # beyond max range
    assert cam.sees(pts, wall).tolist() == [True, False, True, False, False, False]
    rng = np.random.default_rng(0)
    got = observe([SensorModel("c", 0.0, 0.0, 0.0, p_detect=1.0, noise_std=0.0)], pts, wall, rng)
    assert sorted(map(tuple, got.tolist())) == [(1.0, 0.0), (3.0, 2.5)]


def test_camera_experiment_end_to_end(tmp_path):
    from egomod.sim.detections import camera_experiment

    exp = camera_experiment("office", "office_sparse", duration_s=20.0, seed=0,
                            cameras_file=_office_cameras(tmp_path))
    assert 0 < exp.coverage <= 1
    assert exp.simulator.grid == exp.cameras.grid
    assert 0 < exp.cameras.flow.sum() < exp.simulator.flow.sum()
    for key in ("flow_js", "direction_js", "entropy_js"):
        assert 0.0 <= exp.scores[key] <= 1.0
    assert 0.0 <= exp.scores["direction_angular_similarity"] <= 1.0


def _office_cameras(tmp_path):
    p = tmp_path / "cams.yaml"
    p.write_text("cameras:\n  - {name: room, x: 0.5, y: 8.5, yaw_deg: -30, hfov_deg: 110}\n"
                 "  - {name: corridor, x: 0.5, y: 1.35, yaw_deg: 0, hfov_deg: 60}\n")
    return p
