"""Camera model, ray casting, field of view and the egocentric renderer (egomod.sim)."""

import math
from pathlib import Path

import numpy as np
import pytest

from egomod.errors import ConfigError, InvalidArgumentError
from egomod.grid import GridSpec
from egomod.sim.camera import (
    CameraConfig,
    pixel_rays,
    pose_from_xy_yaw,
    project_points,
    world_to_camera,
    yaw_from_pose,
)
from egomod.sim.raycast import cast_rays, fov_mask, line_of_sight
from egomod.sim.render import (
    GROUP_COLOURS,
    Renderer,
    RenderStyle,
    Solid,
    agent_colours,
    group_colours,
    walls_and_solids,
)

MAPS = Path(__file__).resolve().parents[1] / "maps"  # the shipped sites, from any cwd

# Level camera, 90° FOV, 128 x 128: fx = fy = 64 px, (cx, cy) = (64, 64).
LEVEL = CameraConfig(height_m=1.0, pitch_rad=0.0, hfov_rad=math.pi / 2, width_px=128,
                     height_px=128, max_range_m=20.0)


def square(x0, y0, x1, y1):
    """The four sides of an axis-aligned rectangle as (4, 2, 2) segments (CCW)."""
    p = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    return np.array([[p[k], p[(k + 1) % 4]] for k in range(4)], dtype=float)


ROOM = square(-10.0, -10.0, 30.0, 10.0)  # far walls: the scene is "empty" near the camera


def changed_rows(a, b, col):
    """Rows of column ``col`` where two frames differ."""
    return np.flatnonzero(np.any(a[:, col] != b[:, col], axis=1))


# ====================================================================== camera
def test_intrinsics_follow_the_pinhole_definition():
    c = CameraConfig(hfov_rad=math.pi / 2, width_px=128, height_px=96)
    assert c.fx == pytest.approx(64.0) and c.fy == c.fx
    assert (c.cx, c.cy) == (64.0, 48.0)
    assert c.vfov_rad == pytest.approx(2 * math.atan(48 / 64))
    assert np.allclose(c.K, [[64, 0, 64], [0, 64, 48], [0, 0, 1]])
    c60 = CameraConfig(hfov_rad=math.radians(60), width_px=100, height_px=100)
    assert c60.fx == pytest.approx(50 / math.tan(math.radians(30)))


@pytest.mark.parametrize(
    "kw, word",
    [({"hfov_rad": 0.0}, "hfov_rad"), ({"hfov_rad": math.pi}, "hfov_rad"),
     ({"width_px": 7}, "width_px"), ({"height_px": 4}, "height_px"),
     ({"max_range_m": 0.0}, "max_range_m"), ({"max_range_m": -1.0}, "max_range_m"),
     ({"height_m": 0.0}, "height_m"), ({"width_px": 64.5}, "width_px"),
     ({"pitch_rad": 0.9}, "pitch_rad"), ({"hfov_rad": float("nan")}, "hfov_rad")],
)
def test_camera_config_rejects_bad_values(kw, word):
    with pytest.raises(ConfigError, match=word):
        CameraConfig(**kw)


def test_camera_yaml_round_trip_and_errors(tmp_path):
    p = tmp_path / "camera.yaml"
    p.write_text("height_m: 0.8\npitch_rad: 0.0\nwidth_px: 64\n")
    c = CameraConfig.load(p)
    assert (c.height_m, c.pitch_rad, c.width_px, c.height_px) == (0.8, 0.0, 64, 128)
    assert CameraConfig.from_dict(c.to_dict()) == c
    assert CameraConfig.for_site(tmp_path) == c
    assert CameraConfig.for_site(tmp_path / "nowhere") == CameraConfig()

    p.write_text("height_m: 0.8\nfov: 1.2\n")
    with pytest.raises(ConfigError, match=r"camera\.yaml.*unknown camera key.*'fov'"):
        CameraConfig.load(p)
    p.write_text("width_px: 4\n")
    with pytest.raises(ConfigError, match=r"camera\.yaml.*width_px.*>= 8"):
        CameraConfig.load(p)
    with pytest.raises(ConfigError, match="does not exist"):
        CameraConfig.load(tmp_path / "missing.yaml")


def test_shipped_office_camera_loads():
    assert CameraConfig.for_site(MAPS / "office") == CameraConfig()


def test_pose_helpers_round_trip_and_check_the_quaternion():
    p = pose_from_xy_yaw(1.0, 2.0, math.pi / 2, z=0.5)
    assert np.allclose(p, [1, 2, 0.5, 0, 0, math.sqrt(0.5), math.sqrt(0.5)])
    yaws = np.array([-3.0, -1.0, 0.0, 0.5, 3.1])
    poses = pose_from_xy_yaw(np.zeros(5), np.zeros(5), yaws)
    assert poses.shape == (5, 7)
    assert np.allclose(yaw_from_pose(poses), yaws)
    assert isinstance(yaw_from_pose(p), float)
    assert yaw_from_pose(pose_from_xy_yaw(0, 0, math.pi)) == pytest.approx(math.pi)
    bad = p.copy()
    bad[6] *= 1.1
    with pytest.raises(InvalidArgumentError, match="unit quaternion"):
        yaw_from_pose(bad)
    with pytest.raises(InvalidArgumentError, match="pose 1"):
        yaw_from_pose(np.stack([p, bad]))
    with pytest.raises(InvalidArgumentError, match="shape"):
        yaw_from_pose(np.zeros(6))


def test_projection_matches_the_hand_derived_formula():
    cam = CameraConfig(height_m=1.0, pitch_rad=0.1, width_px=128, height_px=128)
    pose = pose_from_xy_yaw(2.0, 3.0, math.pi / 2)  # facing +y
    a, b, h = 4.0, 0.5, 1.7  # 4 m ahead, 0.5 m to the right, 1.7 m high
    world = np.array([[2.0 + b, 3.0 + a, h]])  # right of +y is +x
    uv, depth = project_points(world, pose, cam)
    cp, sp, dh = math.cos(0.1), math.sin(0.1), h - 1.0
    z = a * cp - dh * sp
    assert depth[0] == pytest.approx(z)
    assert uv[0, 0] == pytest.approx(64 + 64 * b / z)
    assert uv[0, 1] == pytest.approx(64 - 64 * (dh * cp + a * sp) / z)
    # A point behind the camera has no pixel.
    uv, depth = project_points(np.array([[2.0, 1.0, 1.0]]), pose, cam)
    assert np.all(np.isnan(uv)) and depth[0] < 0
    # The camera centre maps to the origin of the camera frame.
    assert np.allclose(world_to_camera(np.array([[2.0, 3.0, 1.0]]), pose, cam), 0.0)


def test_pixel_rays_project_back_to_their_pixels():
    cam = CameraConfig(pitch_rad=0.2, width_px=32, height_px=24)
    rays = pixel_rays(cam)  # base frame: forward, left, up
    pose = pose_from_xy_yaw(0.0, 0.0, 0.0)
    pts = np.stack([rays[..., 0], rays[..., 1], rays[..., 2] + cam.height_m], -1).reshape(-1, 3)
    uv, _ = project_points(pts, pose, cam)
    vv, uu = np.mgrid[0:24, 0:32]
    assert np.allclose(uv[:, 0], uu.ravel() + 0.5) and np.allclose(uv[:, 1], vv.ravel() + 0.5)


# ====================================================================== ray casting
def test_cast_rays_in_a_square_room():
    room = square(0.0, 0.0, 10.0, 10.0)  # 0 bottom, 1 right, 2 top, 3 left
    ang = np.array([0.0, math.pi / 2, math.pi, -math.pi / 2, math.pi / 4])
    d, idx = cast_rays((2.0, 3.0), ang, room, 100.0)
    assert np.allclose(d, [8.0, 7.0, 2.0, 3.0, 7.0 * math.sqrt(2)])
    assert idx.tolist() == [1, 2, 3, 0, 2]
    # Out of range: max_range and -1.
    d, idx = cast_rays((2.0, 3.0), ang, room, 5.0)
    assert np.allclose(d, [5.0, 5.0, 2.0, 3.0, 5.0]) and idx.tolist() == [-1, -1, 3, 0, -1]
    # Exactly through a corner: it must not slip between the two walls.
    d, idx = cast_rays((5.0, 5.0), [math.pi / 4], room, 100.0)
    assert d[0] == pytest.approx(5 * math.sqrt(2)) and idx[0] in (1, 2)
    # The nearest of several: an inner wall at x = 4 hides the outer one.
    inner = np.vstack([room, [[[4.0, 0.0], [4.0, 10.0]]]])
    d, idx = cast_rays((2.0, 3.0), [0.0], inner, 100.0)
    assert d[0] == pytest.approx(2.0) and idx[0] == 4
    # A segment's own end points count as hits (s = 0 and s = 1).
    wall = np.array([[[5.0, 0.0], [5.0, 4.0]]])
    d, idx = cast_rays((2.0, 0.0), [0.0], wall, 100.0)
    assert d[0] == pytest.approx(3.0) and idx[0] == 0
    d, idx = cast_rays((2.0, 4.0), [0.0], wall, 100.0)
    assert d[0] == pytest.approx(3.0) and idx[0] == 0
    d, idx = cast_rays((2.0, 4.001), [0.0], wall, 100.0)
    assert idx[0] == -1
    with pytest.raises(InvalidArgumentError, match="segments"):
        cast_rays((0, 0), [0.0], np.zeros((3, 2)), 1.0)


def test_line_of_sight():
    wall = np.array([[[5.0, 0.0], [5.0, 4.0]]])
    targets = np.array([[8.0, 2.0], [8.0, 8.0], [4.0, 2.0], [5.0, 2.0]])
    got = line_of_sight((2.0, 2.0), targets, wall)
    # behind the wall / above its end / in front of it / on its face
    assert got.tolist() == [False, True, True, True]
    many = line_of_sight(np.array([[2.0, 2.0], [8.0, 1.0]]), targets, wall)
    assert many.shape == (2, 4)
    assert many[0].tolist() == got.tolist()
    assert many[1].tolist() == [True, True, False, True]  # (8,1)->(4,2) crosses x = 5
    assert line_of_sight((0.0, 0.0), targets, np.zeros((0, 2, 2))).all()


def test_fov_mask_a_wall_blocks_half_the_view():
    g = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(10, 10))  # centres at k + 0.5
    cam = CameraConfig(hfov_rad=math.pi / 2, max_range_m=8.0)
    wall = np.array([[[3.0, 5.0], [3.0, 10.0]]])  # shades the upper half beyond x = 3
    pose = pose_from_xy_yaw(1.0, 5.0, 0.0)
    m = fov_mask(g, pose, cam, wall)
    assert m.shape == (10, 10)
    assert m[2, 5]  # (5.5, 2.5): below the wall's end, in view
    assert not m[7, 5]  # (5.5, 7.5): behind the wall
    assert m[5, 2]  # (2.5, 5.5): in front of the wall
    assert not m[7, 2]  # (2.5, 7.5): bearing 59° > 45°, outside the FOV
    assert not m[5, 9]  # (9.5, 5.5): 8.51 m > 8 m range
    assert not m[:, 0].any()  # x = 0.5 is behind the camera
    # Brute force with shapely on every cell.
    import shapely

    line = shapely.LineString(wall[0])
    X, Y = g.cell_centers()
    want = np.zeros((10, 10), dtype=bool)
    for i in range(10):
        for j in range(10):
            dx, dy = X[i, j] - 1.0, Y[i, j] - 5.0
            ok = math.hypot(dx, dy) <= 8.0 and abs(math.atan2(dy, dx)) <= math.pi / 4
            want[i, j] = ok and not shapely.LineString([(1.0, 5.0), (X[i, j], Y[i, j])]
                                                       ).intersects(line)
    assert np.array_equal(m, want)
    assert m[:5].sum() > 0 and m[6:].sum() < m[:5].sum()  # the wall costs the upper half
    # Turning around sees the other side.
    assert not (fov_mask(g, pose_from_xy_yaw(1.0, 5.0, math.pi), cam, wall) & m).any()


# ====================================================================== renderer
def test_pedestrian_straight_ahead_at_the_expected_rows_level_camera():
    r = Renderer(ROOM, ["outer"] * 4, LEVEL)
    pose = pose_from_xy_yaw(0.0, 0.0, 0.0)
    empty = r.render(pose)
    img = r.render(pose, [[4.25, 0.0]], [7])  # body front 4.0 m ahead (radius 0.25)
    # v = cy - fy (h - h_cam) / a. Feet: the body's front, 64 + 64·1/4 = 80; head top: the
    # head's front (radius 0.11) at 4.14 m, 64 - 64·0.7/4.14 = 53.18.
    # Pixel centres v + 0.5 inside [53.18, 80] -> rows 53..79.
    for col in (63, 64):
        assert changed_rows(img, empty, col).tolist() == list(range(53, 80))
    # Width: the body (r = 0.25) spans columns where |u + 0.5 - 64| <= 64·0.25/4.25·... ~ ±3.8.
    changed_cols = np.flatnonzero(np.any(img != empty, axis=(0, 2)))
    assert changed_cols.min() >= 59 and changed_cols.max() <= 68
    assert 60 in changed_cols and 67 in changed_cols
    # Legs (dark trousers) below the hips, shirt above: two different colours.
    legs, shirt = img[75, 63], img[60, 63]
    assert not np.array_equal(legs, shirt)


def test_pedestrian_rows_respect_camera_height_and_pitch():
    cam = CameraConfig(height_m=1.2, pitch_rad=0.1, max_range_m=20.0)
    r = Renderer(ROOM, ["outer"] * 4, cam)
    pose = pose_from_xy_yaw(0.0, 0.0, 0.0)
    empty = r.render(pose)
    img = r.render(pose, [[4.25, 0.0]], [3])
    cp, sp = math.cos(0.1), math.sin(0.1)

    def row(h, a):  # v = cy - fy ((h - h_cam) cos p + a sin p) / (a cos p - (h - h_cam) sin p)
        dh = h - 1.2
        return 64 - 64 * (dh * cp + a * sp) / (a * cp - dh * sp)

    top, feet = row(1.7, 4.25 - 0.11), row(0.0, 4.0)  # head front, body front: 49.9, 76.4
    want = [v for v in range(128) if top <= v + 0.5 <= feet]
    assert want == list(range(50, 76))
    assert changed_rows(img, empty, 63).tolist() == want
    # The same points through project_points.
    uv, _ = project_points(np.array([[4.14, 0.0, 1.7], [4.0, 0.0, 0.0]]), pose, cam)
    assert uv[:, 1] == pytest.approx([top, feet])


def test_pedestrian_behind_a_wall_is_not_drawn():
    wall = np.array([[[3.0, -2.0], [3.0, 2.0]]])
    segs = np.vstack([ROOM, wall])
    r = Renderer(segs, ["outer"] * 4 + ["partition"], LEVEL)
    pose = pose_from_xy_yaw(0.0, 0.0, 0.0)
    hidden = r.render(pose, [[5.0, 0.0]], [1])
    assert np.array_equal(hidden, r.render(pose))
    # Beside the wall's end it shows up.
    seen = r.render(pose, [[5.0, 3.5]], [1])
    assert not np.array_equal(seen, r.render(pose))


def test_nearer_pedestrian_occludes_the_farther_one():
    r = Renderer(ROOM, ["outer"] * 4, LEVEL)
    pose = pose_from_xy_yaw(0.0, 0.0, 0.0)
    near_only = r.render(pose, [[3.0, 0.0]], [1])
    both = r.render(pose, [[3.0, 0.0], [6.0, 0.0]], [1, 2])
    # The far one is entirely behind the near one in the centre columns ...
    assert np.array_equal(both[:, 62:66], near_only[:, 62:66])
    # ... order of the inputs does not matter ...
    assert np.array_equal(both, r.render(pose, [[6.0, 0.0], [3.0, 0.0]], [2, 1]))
    # ... and off to the side (where the near one does not cover) the far one is visible.
    far_only = r.render(pose, [[6.0, 0.8]], [2])
    both = r.render(pose, [[3.0, 0.0], [6.0, 0.8]], [1, 2])
    assert not np.array_equal(both, near_only)
    assert np.array_equal(both[:, 62:66], near_only[:, 62:66])
    assert not np.array_equal(far_only, r.render(pose))


def test_pedestrian_colours_are_deterministic_per_id():
    a = agent_colours(np.array([0, 1, 2, 0]))
    assert a.shape == (4, 4, 3) and a.dtype == np.uint8
    assert np.array_equal(a[0], a[3]) and not np.array_equal(a[0], a[1])
    assert np.array_equal(agent_colours(np.array([5])), agent_colours(np.array([5])))
    r = Renderer(ROOM, ["outer"] * 4, LEVEL)
    pose = pose_from_xy_yaw(0.0, 0.0, 0.0)
    assert not np.array_equal(r.render(pose, [[4.0, 0.0]], [1]),
                              r.render(pose, [[4.0, 0.0]], [2]))


def test_wall_colour_by_group():
    room = square(-5.0, -5.0, 5.0, 5.0)  # sides: bottom, right, top, left
    groups = ["south", "east", "north", "west"]
    pal = {"east": (255, 0, 0), "west": (0, 0, 255), "north": (0, 255, 0), "south": (0, 255, 0)}
    r = Renderer(room, groups, LEVEL, palette=pal)
    east = r.render(pose_from_xy_yaw(0.0, 0.0, 0.0))[64, 64].astype(int)
    west = r.render(pose_from_xy_yaw(0.0, 0.0, math.pi))[64, 64].astype(int)
    assert east[0] > 100 and east[1] < 30 and east[2] < 30  # red
    assert west[2] > 100 and west[0] < 30 and west[1] < 30  # blue
    # Head-on at 5 m: colour x (0.42 + 0.58 cos 0) -> fog (5/20)^2 towards the background.
    fog = (5.0 / 20.0) ** 2
    assert east[0] == pytest.approx(255 * (1 - fog) + 28 * fog, abs=2)
    # Default colours: distinct for every group of the shipped sites, stable.
    cols = group_colours(["outer", "partition", "ward", "zzz", "aaa"])
    assert cols["outer"] == GROUP_COLOURS["outer"]
    assert len(set(cols.values())) == len(cols)
    assert group_colours(["zzz", "aaa"]) == {k: cols[k] for k in ("aaa", "zzz")}
    with pytest.raises(InvalidArgumentError, match="palette"):
        group_colours(["a"], {"a": (300, 0, 0)})


def test_shipped_site_colours_are_distinct():
    from egomod.maps import SiteGeometry

    for site in ("office", "hospital"):
        segs, groups, solids = walls_and_solids(SiteGeometry.load(MAPS / site))
        names = set(groups.tolist()) | {s.group for s in solids}
        cols = group_colours(sorted(names))
        assert len(set(cols.values())) == len(names), site


def test_walls_are_shaded_by_orientation_and_clipped_at_max_range():
    cam = CameraConfig(pitch_rad=0.0, max_range_m=1000.0)  # (5/1000)^2: no fog
    r = Renderer(square(-5.0, -5.0, 5.0, 5.0), ["a"] * 4, cam, palette={"a": (200, 200, 200)})
    img = r.render(pose_from_xy_yaw(0.0, 0.0, 0.0))
    # Head-on (centre column): 200 x (0.42 + 0.58). Column 120's ray is atan(56.5/64) = 41.4°
    # off the wall's normal and meets x = 5 at y = -4.41, 0.59 m from the nearest panel seam
    # (the seams are every 1.2 m from the corner): 200 x (0.42 + 0.58 cos 41.4°).
    assert img[64, 64, 0] == pytest.approx(200, abs=1)
    c = math.cos(math.atan(56.5 / 64))
    assert img[64, 120, 0] == pytest.approx(200 * (0.42 + 0.58 * c), abs=1)
    # Column 127 meets the wall 4 cm from the corner seam: darker by the seam.
    assert img[64, 127, 0] < 200 * (0.42 + 0.58 * math.cos(math.atan(63.5 / 64))) - 3
    cam = CameraConfig(pitch_rad=0.0, max_range_m=6.0)
    # Looking along a 10 m room with a 6 m range: the far wall is the background.
    far = Renderer(square(-5.0, -1.0, 5.0, 1.0), ["a"] * 4, cam, palette={"a": (200, 200, 200)})
    img = far.render(pose_from_xy_yaw(-4.5, 0.0, 0.0))
    assert img[64, 64].tolist() == [28, 28, 34]
    # A pedestrian beyond the range is not drawn.
    assert np.array_equal(far.render(pose_from_xy_yaw(-4.5, 0.0, 0.0), [[2.0, 0.0]], [1]), img)


def test_furniture_prism_shows_front_and_top_below_its_height():
    # A trapezoid desk: 1 m deep on the right (y = -1), 5 m on the left (y = 1); its far edge
    # x = 4 + 2 (y + 1) crosses column 64's ray (y = -x/128) at x = 5.91 m.
    desk = Solid(((3.0, -1.0), (4.0, -1.0), (8.0, 1.0), (3.0, 1.0)), 0.75, "desk")
    cabinet = Solid(((3.0, 2.0), (3.0, 3.0), (4.0, 3.0), (4.0, 2.0)), 1.9, "cabinet")  # CW
    pal = {"outer": (200, 200, 200), "desk": (200, 0, 0), "cabinet": (0, 0, 200)}
    r = Renderer(ROOM, ["outer"] * 4, LEVEL, palette=pal, solids=[desk, cabinet])
    empty = Renderer(ROOM, ["outer"] * 4, LEVEL, palette=pal)
    pose = pose_from_xy_yaw(0.0, 0.0, 0.0)
    img, ref = r.render(pose), empty.render(pose)
    rows = changed_rows(img, ref, 64)
    # Front face from the floor (v = 64 + 64/3 = 85.3) to 0.75 m (64 + 64·0.25/3 = 69.3);
    # the top (seen from 1 m) up to its far edge at 5.91 m: 64 + 64·0.25/5.91 = 66.7.
    # Pixel centres v + 0.5 in [66.7, 85.3] -> rows 67..84 (row 66 sees the floor beyond).
    assert rows.tolist() == list(range(67, 85))
    assert img[75, 64, 0] > 100 and img[75, 64, 1] < 40  # red desk
    # The cabinet, 1.9 m high, 3 m ahead and 2..3 m to the left: column 10's ray (tan = 53.5/64)
    # meets its face x = 3 at y = 2.51. A level camera puts height z at depth 3 m on row
    # 64 - 64 (z - 1) / 3: from 44.8 (top) to 85.3 (floor) -> rows 45..84, no top (camera below).
    assert changed_rows(img, ref, 10).tolist() == list(range(45, 85))
    assert img[60, 10, 2] > 100 and img[60, 10, 0] < 40  # blue cabinet
    with pytest.raises(InvalidArgumentError, match="convex"):
        Solid(((0, 0), (2, 0), (1, 0.5), (2, 1), (0, 1)), 1.0, "x")


def test_rendering_is_deterministic():
    from egomod.maps import SiteGeometry

    g = SiteGeometry.load(MAPS / "office")
    cam = CameraConfig()
    pose = pose_from_xy_yaw(2.0, 4.0, 0.3)
    xy = np.array([[5.0, 5.0], [6.0, 4.5], [4.0, 6.5]])
    ids = np.array([3, 8, 11])
    a = Renderer.from_geometry(g, cam).render(pose, xy, ids)
    r = Renderer.from_geometry(g, cam)
    b = r.render(pose, xy, ids)
    assert a.shape == (128, 128, 3) and a.dtype == np.uint8
    assert a.tobytes() == b.tobytes() == r.render(pose, xy, ids).tobytes()
    # People, a wall and floor/ceiling all show up.
    assert len(np.unique(a.reshape(-1, 3), axis=0)) > 50
    # The resolved configuration is JSON-able and names the camera and the colours.
    import json

    cfg = json.loads(json.dumps(r.to_dict()))
    assert cfg["camera"] == cam.to_dict() and cfg["colours"]["partition"] == list(
        GROUP_COLOURS["partition"]) and len(cfg["solids"]) == len(r.solids)


def test_render_input_checks():
    r = Renderer(ROOM, ["outer"] * 4, LEVEL)
    pose = pose_from_xy_yaw(0.0, 0.0, 0.0)
    with pytest.raises(InvalidArgumentError, match="agent_ids"):
        r.render(pose, [[1.0, 1.0]], None)
    with pytest.raises(InvalidArgumentError, match="agent_ids"):
        r.render(pose, [[1.0, 1.0]], [1, 2])
    with pytest.raises(InvalidArgumentError, match=r"\(A, 2\)"):
        r.render(pose, [1.0, 1.0], [1])
    with pytest.raises(InvalidArgumentError, match="unit quaternion"):
        r.render(np.array([0, 0, 0, 0, 0, 0, 2.0]))
    with pytest.raises(InvalidArgumentError, match="ceiling"):
        r.render(pose_from_xy_yaw(0.0, 0.0, 0.0, z=3.0))
    with pytest.raises(InvalidArgumentError, match="segment_groups"):
        Renderer(ROOM, ["outer"] * 3, LEVEL)
    with pytest.raises(ConfigError, match="shoulder"):
        RenderStyle(shoulder_height_m=2.0)
    assert r.render(pose, np.zeros((0, 2)), np.zeros(0, dtype=int)).shape == (128, 128, 3)


def test_shipped_sites_render_people_walls_and_doors():
    from egomod.maps import SiteGeometry

    g = SiteGeometry.load(MAPS / "office")
    r = Renderer.from_geometry(g, CameraConfig())
    # From the corridor looking north through door_west: the room's far wall shows through
    # the door, framed by the partition (its own colour) on both sides.
    img = r.render(pose_from_xy_yaw(1.8, 1.35, math.pi / 2))
    part = np.array(GROUP_COLOURS["partition"], dtype=float)
    outer = np.array(GROUP_COLOURS["outer"], dtype=float)

    def near(px, c):  # hue match: the colour up to shading and fog
        px = px.astype(float)
        return np.corrcoef(px, c)[0, 1] > 0.97

    assert near(img[50, 5], part) and near(img[50, 122], part)
    assert near(img[50, 64], outer)


def test_walker_mask_is_the_pixels_painted_with_a_pedestrian():
    """The mask holds exactly the pixels a pedestrian changed, and nothing without one; a
    walker hidden behind a nearer one adds no pixel of its own."""
    from egomod.maps import SiteGeometry

    r = Renderer.from_geometry(SiteGeometry.load(MAPS / "office"), CameraConfig())
    pose = pose_from_xy_yaw(2.0, 4.0, 0.0)
    one = np.array([[5.0, 4.0]])
    mask = r.walker_mask(pose, one, np.array([3]))
    changed = np.any(r.render(pose, one, np.array([3])) != r.render(pose), axis=-1)
    assert mask.sum() > 100
    assert (mask & ~changed).sum() <= 2  # a walker pixel may match the background's colour
    assert not changed[~mask].any()
    assert not r.walker_mask(pose, None, None).any()
    behind = np.array([[5.0, 4.0], [7.0, 4.0]])  # the second is in the first's shadow
    assert np.array_equal(r.walker_mask(pose, behind, np.array([3, 4])), mask)
