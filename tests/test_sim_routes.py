"""Robot routes: loading and checking routes.yaml, driving along a route (egomod.sim.routes)."""

import math
from pathlib import Path

import numpy as np
import pytest

from egomod.errors import ConfigError, InvalidArgumentError
from egomod.maps import SiteGeometry
from egomod.sim.camera import CameraConfig, yaw_from_pose
from egomod.sim.raycast import fov_mask
from egomod.sim.render import walls_and_solids
from egomod.sim.routes import Route, check_route, drive, load_routes

MAPS = Path(__file__).resolve().parents[1] / "maps"  # the shipped sites, from any cwd
OFFICE = SiteGeometry.load(MAPS / "office")


def write(tmp_path, text, places=None):
    p = tmp_path / "routes.yaml"
    p.write_text(text)
    if places is not None:
        (tmp_path / "places.yaml").write_text(places)
    return p


# ====================================================================== loading
def test_load_routes_resolves_places_and_keeps_order(tmp_path):
    p = write(tmp_path, """
routes:
  - name: b_first
    waypoints: [home, [3.0, 1.0]]
  - {name: a_loop, closed: true, description: "a loop", waypoints: [[0, 0], [2, 0], [2, 2]]}
""", places="home: {x: 1.0, y: 1.0}\n")
    routes = load_routes(p)
    assert list(routes) == ["b_first", "a_loop"]
    assert routes["b_first"].waypoints == ((1.0, 1.0), (3.0, 1.0))
    a = routes["a_loop"]
    assert a.closed and a.description == "a loop"
    assert a.length_m == pytest.approx(2 + 2 + math.sqrt(8))
    assert len(a.segments()) == 3 and a.segments()[-1] == ((2.0, 2.0), (0.0, 0.0))
    # Explicit places override the file.
    assert load_routes(p, places={"home": (5.0, 5.0)})["b_first"].waypoints[0] == (5.0, 5.0)


@pytest.mark.parametrize(
    "text, match",
    [
        ("routes:\n  - {name: r, waypoints: [[0, 0], [1, 0]], speed: 2}\n",
         r"route 'r': unknown key\(s\) \['speed'\]"),
        ("routes: []\nversion: 1\n", r"unknown key\(s\) \['version'\]"),
        ("routes:\n  - {name: r, waypoint: [[0, 0], [1, 0]]}\n", r"route 'r'.*'waypoint'"),
        ("routes:\n  - {name: r, waypoints: [[0, 0]]}\n", r"route 'r'.*>= 2 points"),
        ("routes:\n  - {name: r, waypoints: [[0, 0], nowhere]}\n",
         r"route 'r'.*waypoints\[1\].*unknown place 'nowhere'"),
        ("routes:\n  - {name: r, waypoints: [[0, 0], [1, 2, 3]]}\n", r"waypoints\[1\]"),
        ("routes:\n  - {name: r, waypoints: [[0, 0], [0, 0]]}\n", r"route 'r'.*zero length"),
        ("routes:\n  - {name: r, closed: true, waypoints: [[0, 0], [1, 0], [0, 0]]}\n",
         r"route 'r'.*segment 2.*zero length"),
        ("routes:\n  - {name: r, waypoints: [[0, 0], [1, 0]]}\n"
         "  - {name: r, waypoints: [[0, 0], [2, 0]]}\n", "duplicate"),
        ("routes:\n  - {name: r, closed: 1, waypoints: [[0, 0], [1, 0]]}\n", "closed"),
        ("routes:\n  - {waypoints: [[0, 0], [1, 0]]}\n", "name"),
    ],
)
def test_load_routes_errors_name_file_route_and_field(tmp_path, text, match):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError, match=match) as e:
        load_routes(p)
    assert "routes.yaml" in str(e.value)


def test_segment_through_a_wall_is_an_error(tmp_path):
    # (4, 6) -> (7, 1.35) crosses the partition (y 2.7 .. 3.0) far from both doors.
    p = write(tmp_path, "routes:\n  - {name: shortcut, waypoints: [[1.8, 6.0], [4.0, 6.0], "
                        "[7.0, 1.35]]}\n")
    with pytest.raises(ConfigError, match=r"route 'shortcut' segment 1 .*wall.*'partition'"):
        load_routes(p, OFFICE)
    load_routes(p)  # without a geometry it loads
    # Through the meeting table (9..11 x 5.6..6.6): furniture is named.
    r = Route("t", ((8.0, 6.0), (12.0, 6.0)))
    with pytest.raises(ConfigError, match="meeting_table"):
        check_route(r, OFFICE)
    # Through a door it is fine; too close to the door jamb with a clearance it is not.
    ok = Route("door", ((1.8, 1.35), (1.8, 4.5)))
    check_route(ok, OFFICE, clearance_m=0.5)
    tight = Route("jamb", ((2.25, 1.35), (2.25, 4.5)))  # 0.15 m from the jamb at x = 2.4
    check_route(tight, OFFICE)
    with pytest.raises(ConfigError, match="closer than 0.3 m"):
        check_route(tight, OFFICE, clearance_m=0.3)
    # A closing leg counts too.
    loop = Route("loop", ((1.8, 6.0), (1.8, 1.35), (7.0, 1.35)), closed=True)
    with pytest.raises(ConfigError, match="segment 2"):
        check_route(loop, OFFICE)


@pytest.mark.parametrize("site, n_min, n_max", [("office", 3, 4), ("hospital", 6, 10)])
def test_shipped_routes_are_valid_and_see_the_whole_site(site, n_min, n_max):
    g = OFFICE if site == "office" else SiteGeometry.load(MAPS / site)
    routes = load_routes(MAPS / site / "routes.yaml", g, clearance_m=0.35)
    assert n_min <= len(routes) <= n_max
    occ = g.rasterize(0.3)
    walls, _, _ = walls_and_solids(g)
    cam = CameraConfig()
    seen = np.zeros(occ.grid.shape, dtype=bool)
    for r in routes.values():
        _, poses = drive(r, dt=2.5)  # a pose every 2 m
        for p in poses:
            seen |= fov_mask(occ.grid, p, cam, walls)
    covered = (seen & occ.free).sum() / occ.free.sum()
    assert covered > 0.99, f"{site}: routes see only {covered:.1%} of the floor"


# ====================================================================== driving
SQUARE = Route("sq", ((0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)), closed=True)  # 14 m
LINE = Route("line", ((0.0, 0.0), (5.0, 0.0), (5.0, 2.0)))  # 7 m


def xy(poses):
    return poses[:, :2]


def test_drive_constant_speed_and_heading_along_segments():
    t, poses = drive(LINE, speed=0.5, dt=0.2, loop=False, turn_blend_m=0.0)
    step = 0.1
    assert poses.shape == (71, 7) and np.allclose(t, 0.2 * np.arange(71))
    assert np.allclose(xy(poses)[0], (0, 0)) and np.allclose(xy(poses)[-1], (5, 2))
    d = np.linalg.norm(np.diff(xy(poses), axis=0), axis=1)
    # On a segment the samples are exactly speed·dt apart; across the corner the chord is
    # shorter than the 0.1 m of path.
    straight = np.abs(d - step) < 1e-9
    assert straight.sum() == 70 - 0  # the corner at 5.0 m is hit exactly by sample 50
    yaw = yaw_from_pose(poses)
    assert np.allclose(yaw[:50], 0.0) and np.allclose(yaw[51:], math.pi / 2)
    assert np.allclose(poses[:, 2], 0.0)
    assert np.allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0)


def test_drive_ends_loops_and_offsets():
    # Closed route, one lap: 14 m at 1 m/s, dt 1 s -> 14 samples, the 15th would be the start.
    t, poses = drive(SQUARE, speed=1.0, dt=1.0, turn_blend_m=0.0)
    assert len(t) == 14
    assert np.allclose(xy(poses)[:5], [(0, 0), (1, 0), (2, 0), (3, 0), (4, 0)])
    assert np.allclose(xy(poses)[-1], (0, 1))  # 13 m: on the closing leg, 1 m before start
    # Laps concatenate seamlessly; duration_s goes round again.
    t2, p2 = drive(SQUARE, speed=1.0, dt=1.0, duration_s=20.0, turn_blend_m=0.0)
    assert len(t2) == 21 and np.allclose(xy(p2)[14], (0, 0)) and np.allclose(xy(p2)[20], (4, 2))
    # An open route loops there and back: 7 m out, a U-turn, 7 m back.
    t3, p3 = drive(LINE, speed=1.0, dt=1.0, turn_blend_m=0.0)
    assert len(t3) == 14
    assert np.allclose(xy(p3)[7], (5, 2)) and np.allclose(xy(p3)[9], (5, 0))
    assert np.allclose(xy(p3)[13], (1, 0))
    assert math.cos(yaw_from_pose(p3[12])) == pytest.approx(-1.0)  # driving back west
    # Without loop an open route stops at its end, even with a longer duration.
    t4, p4 = drive(LINE, speed=1.0, dt=1.0, loop=False, duration_s=100.0)
    assert len(t4) == 8 and np.allclose(xy(p4)[-1], (5, 2))
    t5, _ = drive(LINE, speed=1.0, dt=1.0, loop=False, duration_s=3.0)
    assert len(t5) == 4
    # Offsets: along the path, modulo the cycle when looping.
    _, p6 = drive(SQUARE, speed=1.0, dt=1.0, start_offset_m=5.0, turn_blend_m=0.0)
    assert np.allclose(xy(p6)[0], (4, 1)) and np.allclose(xy(p6)[-1], (4, 0))
    _, p7 = drive(SQUARE, speed=1.0, dt=1.0, start_offset_m=5.0 + 14.0, turn_blend_m=0.0)
    assert np.allclose(p6, p7)
    with pytest.raises(InvalidArgumentError, match="start_offset_m"):
        drive(LINE, loop=False, start_offset_m=7.0)
    with pytest.raises(InvalidArgumentError, match="speed"):
        drive(LINE, speed=0.0)


def test_drive_turns_smoothly_at_corners():
    t, poses = drive(SQUARE, speed=0.5, dt=0.1, turn_blend_m=0.5)
    yaw = np.unwrap(yaw_from_pose(poses))
    # Far from corners the heading is the segment's; at a corner it is half way.
    s = 0.05 * np.arange(len(t))
    mid_first = np.argmin(np.abs(s - 2.0))
    assert yaw[mid_first] == pytest.approx(0.0)
    corner = np.argmin(np.abs(s - 4.0))
    assert yaw[corner] == pytest.approx(math.pi / 4)
    assert yaw[np.argmin(np.abs(s - 5.5))] == pytest.approx(math.pi / 2)
    # No snap: the steepest smoothstep step is 1.5 · (π/2) / 1 m · 0.05 m = 0.118 rad, not
    # the 1.571 rad of the bare corner.
    assert np.max(np.abs(np.diff(yaw))) == pytest.approx(1.5 * math.pi / 2 * 0.05, rel=0.01)
    snap = np.unwrap(yaw_from_pose(drive(SQUARE, speed=0.5, dt=0.1, turn_blend_m=0.0)[1]))
    assert np.max(np.abs(np.diff(snap))) == pytest.approx(math.pi / 2)
    # A full lap turns by exactly 2π (anticlockwise square).
    t, poses = drive(SQUARE, speed=0.5, dt=0.1, duration_s=28.0)  # 14 m: back at the start
    yaw = np.unwrap(yaw_from_pose(poses))
    assert yaw[-1] - yaw[0] == pytest.approx(2 * math.pi, abs=1e-6)
    # Positions are unaffected by the heading blend.
    a = drive(SQUARE, speed=0.5, dt=0.1, turn_blend_m=0.5)[1]
    b = drive(SQUARE, speed=0.5, dt=0.1, turn_blend_m=0.0)[1]
    assert np.allclose(a[:, :3], b[:, :3])


def test_route_validation():
    with pytest.raises(InvalidArgumentError, match="two"):
        Route("x", ((0.0, 0.0),))
    with pytest.raises(InvalidArgumentError, match="finite"):
        Route("x", ((0.0, 0.0), (float("nan"), 1.0)))
    r = Route("x", [[0, 0], [1, 1]])
    assert r.waypoints == ((0.0, 0.0), (1.0, 1.0)) and r.to_dict()["waypoints"] == [[0, 0],
                                                                                   [1, 1]]
