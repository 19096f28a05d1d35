"""The shipped sites (maps/office, maps/hospital) and SiteGeometry: walkable area, wall
segments, the raster (no leaks through walls) and that the committed raster cannot drift."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from egomod.errors import MapFormatError
from egomod.maps import (
    OccupancyMap,
    Site,
    SiteGeometry,
    load_places,
    main,
    rasterize_site,
)

MAPS = Path(__file__).resolve().parents[1] / "maps"
SITES = ["office", "hospital"]
EIGHT = np.ones((3, 3), dtype=bool)


@pytest.fixture(scope="module", params=SITES)
def site(request) -> Site:
    return Site.load(MAPS / request.param)


# ---------------------------------------------------------------------- helpers
def cell(m: OccupancyMap, x: float, y: float) -> tuple[int, int]:
    i, j = m.grid.world_to_cell(x, y)
    return int(i), int(j)


def free_labels(free: np.ndarray) -> np.ndarray:
    """8-connected components of free cells (0 = not free)."""
    return ndimage.label(free, structure=EIGHT)[0]


def path_length(free: np.ndarray, r: float, a: tuple[int, int], b: tuple[int, int]) -> float:
    """Shortest 8-connected path length [m] between two free cells (inf if none)."""
    rows, cols = free.shape
    idx = np.arange(free.size).reshape(free.shape)
    src, dst, w = [], [], []
    for di, dj in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        i0, i1 = max(0, -di), rows - max(0, di)
        j0, j1 = max(0, -dj), cols - max(0, dj)
        ok = free[i0:i1, j0:j1] & free[i0 + di:i1 + di, j0 + dj:j1 + dj]
        src.append(idx[i0:i1, j0:j1][ok])
        dst.append(idx[i0 + di:i1 + di, j0 + dj:j1 + dj][ok])
        w.append(np.full(int(ok.sum()), r * math.hypot(di, dj)))
    s, d, ww = (np.concatenate(v) for v in (src, dst, w))
    g = coo_matrix((ww, (s, d)), shape=(free.size, free.size)).tocsr()
    return float(dijkstra(g, directed=False, indices=idx[a])[idx[b]])


def block_around(m: OccupancyMap, free: np.ndarray, x: float, y: float, radius: float):
    out = free.copy()
    xs, ys = m.grid.cell_centers()
    out[np.hypot(xs - x, ys - y) < radius] = False
    return out


# ---------------------------------------------------------------------- both sites
def test_sites_load_as_one_connected_floor(site):
    g = site.geometry
    assert g.walkable.geom_type == "Polygon"  # one connected floor for JuPedSim
    assert g.walkable.area > 0.5 * g.outline.area
    labels = free_labels(site.occupancy.free)
    assert labels.max() == 1  # all free cells 8-connected: no unreachable pockets
    # A margin ring of occupied cells: no free cell touches the map edge.
    f = site.occupancy.free
    assert not (f[0].any() or f[-1].any() or f[:, 0].any() or f[:, -1].any())


@pytest.mark.parametrize(
    "name, bounds", [("office", (0, 0, 14, 9)), ("hospital", (0, 0, 26, 56))]
)
def test_site_outline_sizes(name, bounds):
    assert SiteGeometry.load(MAPS / name).bounds == bounds


def test_committed_raster_equals_a_fresh_rasterization(site):
    committed = site.occupancy
    assert committed.grid.resolution == 0.3
    fresh = site.geometry.rasterize(committed.grid.resolution)
    assert fresh.grid == committed.grid, "maps/*/map.yaml is stale: run python -m egomod.maps"
    np.testing.assert_array_equal(fresh.data, committed.data)


def test_places_lie_in_free_cells_and_are_mutually_reachable(site):
    m = site.occupancy
    labels = free_labels(m.free)
    comps = set()
    for p in site.places.values():
        i, j = cell(m, p.x, p.y)
        assert m.free[i, j], f"{site.name}: place {p.name} {p.xy} is not in a free cell"
        assert site.geometry.is_walkable(p.x, p.y), p.name
        comps.add(labels[i, j])
    assert len(comps) == 1, f"{site.name}: places fall into {len(comps)} components"


def test_shipped_walls_are_thick_enough_not_to_leak():
    r = 0.3
    for name in SITES:
        for w in SiteGeometry.load(MAPS / name).walls:
            for (x0, y0), (x1, y1) in zip(w.points[:-1], w.points[1:], strict=True):
                axis = x0 == x1 or y0 == y1
                assert w.thickness >= (r if axis else math.sqrt(2) * r), (name, w)


def test_wall_segments_have_walkable_on_their_left(site):
    segs, groups = site.geometry.wall_segments()
    assert segs.ndim == 3 and segs.shape[1:] == (2, 2) and len(groups) == len(segs)
    d = segs[:, 1] - segs[:, 0]
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.linalg.norm(d, axis=1, keepdims=True)
    mid = segs.mean(axis=1)
    left, right = mid + 0.01 * n, mid - 0.01 * n
    assert site.geometry.is_walkable(left[:, 0], left[:, 1]).all()
    assert not site.geometry.is_walkable(right[:, 0], right[:, 1]).any()
    # Together the segments trace the walkable area's whole boundary.
    total = np.linalg.norm(d, axis=1).sum()
    assert total == pytest.approx(site.geometry.walkable.length, rel=1e-9)
    assert "outer" in set(groups.tolist())


# ---------------------------------------------------------------------- office
@pytest.fixture(scope="module")
def office() -> Site:
    return Site.load(MAPS / "office")


def test_office_wall_segment_groups_and_lengths(office):
    segs, groups = office.geometry.wall_segments()
    length = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1)
    by_group = {g: float(length[groups == g].sum()) for g in set(groups.tolist())}
    # outer: perimeter 46 m minus where partition (2 x 0.3), desks (4 x 1.6), cabinet (2.0)
    # stand against it; partition: 2 x (1.2 + 1.2 + 0.3) + (9.2 + 9.2 + 0.3 + 0.3);
    # desks: 4 x (1.6 + 0.8 + 0.8); the table all round; the cabinet 0.5 + 2.0 + 0.5.
    assert by_group == pytest.approx(
        {"outer": 37.0, "partition": 24.4, "desk": 12.8, "table": 6.0, "cabinet": 3.0}
    )
    # Maximal straight edges: the partition contributes 10 (3 + 3 jambs/faces + 4 around
    # the middle piece), each desk 3, the table 4.
    assert int((groups == "partition").sum()) == 10
    assert int((groups == "desk").sum()) == 12


def test_office_room_and_corridor_join_through_exactly_two_doors(office):
    m, places = office.occupancy, office.places
    # The partition occupies y 2.7 .. 3.0, exactly one grid row; its free cells are the doors.
    i, _ = cell(m, 1.0, 2.85)
    runs = ndimage.label(m.free[i])[0]
    assert runs.max() == 2
    xs, _ = m.grid.cell_to_world(i, np.arange(m.grid.cols))
    centres = sorted(float(xs[runs == k].mean()) for k in (1, 2))
    assert centres == pytest.approx([places["door_west"].x, places["door_east"].x], abs=0.16)
    for k in (1, 2):  # 1.2 m doors at 0.3 m: 4 free cells each
        assert int((runs == k).sum()) == 4

    room, corr = cell(m, *places["room_centre"].xy), cell(m, *places["corridor_centre"].xy)
    assert places["room_centre"].y > 3.0 and places["corridor_centre"].y < 2.7
    assert free_labels(m.free)[room] == free_labels(m.free)[corr]
    for door in ("door_west", "door_east"):  # either door alone joins room and corridor
        lab = free_labels(block_around(m, m.free, *places[door].xy, 1.0))
        assert lab[room] == lab[corr] != 0, door
    both = block_around(m, m.free, *places["door_west"].xy, 1.0)
    both = block_around(m, both, *places["door_east"].xy, 1.0)
    lab = free_labels(both)
    assert lab[room] != lab[corr]


def test_office_a_to_b_has_two_routes_one_20_to_30_percent_shorter(office):
    m, p = office.occupancy, office.places
    assert p["A"].y > 3.0 and p["B"].y < 2.7  # A in the room, B in the corridor
    a, b = cell(m, *p["A"].xy), cell(m, *p["B"].xy)
    r = m.grid.resolution
    via_west = path_length(block_around(m, m.free, *p["door_east"].xy, 1.0), r, a, b)
    via_east = path_length(block_around(m, m.free, *p["door_west"].xy, 1.0), r, a, b)
    assert math.isfinite(via_west) and math.isfinite(via_east)
    saving = 1.0 - via_west / via_east
    assert 0.2 <= saving <= 0.3, (via_west, via_east)
    assert path_length(m.free, r, a, b) == pytest.approx(via_west)


# ---------------------------------------------------------------------- hospital
def test_hospital_places_and_wards():
    s = Site.load(MAPS / "hospital")
    names = set(s.places)
    wards = {f"ward_{k}" for k in range(1, 9)}
    assert {"A", "B", "entrance", "reception", "waiting_area"} | wards <= names
    kinds = {f.kind for f in s.geometry.furniture}
    assert {"bed", "chair", "reception_desk"} <= kinds
    beds = [f for f in s.geometry.furniture if f.kind == "bed"]
    assert len(beds) == 32
    # Each ward is reached only through its own door(s) on the central corridor (x 11.5 ..
    # 14.5): blocking that corridor cuts every ward off from the lobby, while the service
    # corridors still join lobby and day room (alternative routes).
    m = s.occupancy
    xs, ys = m.grid.cell_centers()
    cut = m.free & ~((xs > 11.0) & (xs < 15.0) & (ys > 14.0) & (ys < 46.3))
    lab = free_labels(cut)
    lobby = lab[cell(m, *s.places["entrance"].xy)]
    assert lab[cell(m, *s.places["B"].xy)] == lobby
    for w in sorted(wards):
        assert lab[cell(m, *s.places[w].xy)] != lobby, w


# ---------------------------------------------------------------------- raster semantics
def one_wall(points, thickness, size=(6.0, 3.0)):
    w, h = size
    return SiteGeometry.from_dict(
        {"outline": [[0, 0], [w, 0], [w, h], [0, h]],
         "walls": [{"group": "w", "points": points, "thickness": thickness}]}
    )


@pytest.mark.parametrize("offset", [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.29, 0.37])
def test_no_leak_through_a_wall_one_resolution_thick_off_the_grid_lines(offset):
    r = 0.3
    y = 1.2 + offset  # centre line; at offset 0.15 the wall cuts two cells exactly in half
    for g, a, b in [
        (one_wall([[0, y], [6, y]], r), (3.0, 0.3), (3.0, 2.7)),
        (one_wall([[y, 0], [y, 3]], r, size=(3.0, 3.0)), (0.3, 1.5), (2.7, 1.5)),
    ]:
        m = g.rasterize(r)
        lab = free_labels(m.free)
        assert lab[cell(m, *a)] != 0 and lab[cell(m, *b)] != 0
        assert lab[cell(m, *a)] != lab[cell(m, *b)], f"leak at offset {offset}"


def test_exactly_half_walkable_cells_are_occupied():
    g = one_wall([[0, 1.5], [6, 1.5]], 0.3)  # wall y 1.35 .. 1.65; cell rows 1.2 | 1.5 | 1.8
    m = g.rasterize(0.3, margin=0)
    frac = g.walkable_fraction(m.grid)
    i = cell(m, 3.0, 1.4)[0]
    assert frac[i, 5] == pytest.approx(0.5) and frac[i + 1, 5] == pytest.approx(0.5)
    assert m.occupied[i, 5] and m.occupied[i + 1, 5]


def test_oblique_walls_need_sqrt2_resolution():
    r = 0.3
    for c in (3.6, 3.65, 3.7, 3.75, 3.8):  # 45 degree centre lines x + y = c, off the grid
        line = [[-1.0, c + 1.0], [c + 1.0, -1.0]]
        thick = one_wall(line, math.sqrt(2) * r, size=(4.0, 4.0)).rasterize(r)
        lab = free_labels(thick.free)
        assert lab.max() == 2, c
        assert lab[cell(thick, 0.3, 0.3)] != lab[cell(thick, 3.7, 3.7)]
    # ... while a 45 degree wall only r thick lets diagonal free cells touch.
    thin = one_wall([[-1.0, 4.6], [4.6, -1.0]], r, size=(4.0, 4.0)).rasterize(r)
    assert free_labels(thin.free).max() == 1


def test_rasterize_grid_origin_is_snapped_to_the_resolution():
    g = SiteGeometry.from_dict({"outline": [[0.7, -0.4], [3.0, -0.4], [3.0, 1.0], [0.7, 1.0]]})
    m = g.rasterize(0.3)
    assert m.grid.origin == pytest.approx((0.3, -0.9))  # floor(min / r) * r - one margin cell
    x0, y0, x1, y1 = m.grid.bounds
    assert x1 >= 3.0 + 0.3 - 1e-9 and y1 >= 1.0 + 0.3 - 1e-9
    assert m.grid == g.grid(0.3)
    assert not m.unknown.any()
    assert g.rasterize(0.3, margin=0).grid.origin == pytest.approx((0.6, -0.6))


# ---------------------------------------------------------------------- site.yaml parsing
@pytest.mark.parametrize(
    "doc, match",
    [
        ({"outline": [[0, 0], [1, 0], [1, 1]], "colour": 1}, r"unknown key.*'colour'"),
        ({"walls": []}, r"missing key.*'outline'"),
        ({"outline": [[0, 0], [1, 0], [1, 1]], "walls": [{"points": [[0, 0], [1, 0]],
          "group": "g", "height": 2}]}, r"walls\[0\].*unknown key.*'height'"),
        ({"outline": [[0, 0], [1, 0], [1, 1]], "walls": [{"points": [[0, 0], [1, 0]]}]},
         r"walls\[0\].*missing key.*'group'"),
        ({"outline": [[0, 0], [1, 0], [1, 1]], "furniture": [{"name": "d", "kind": "desk",
          "box": [0, 0, 1, 1], "colour": 3}]}, r"furniture\[0\].*unknown key.*'colour'"),
        ({"outline": [[0, 0], [1, 0], [1, 1]], "furniture": [{"name": "d", "kind": "desk"}]},
         r"furniture 'd'.*exactly one of 'box' or 'polygon'"),
        ({"outline": [[0, 0], [1, 1], [1, 0], [0, 1]]}, r"'outline' is not a simple polygon"),
        ({"outline": [[0, 0], [1, 0], [1, 1]], "wall_thickness": 0}, r"'wall_thickness'"),
        ({"outline": [[0, 0], [1, 0], [".5", 1]]}, r"'outline'.*finite number"),
    ],
)
def test_bad_site_yaml_raises_naming_file_and_key(tmp_path, doc, match):
    import yaml

    p = tmp_path / "site.yaml"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(MapFormatError, match=match) as e:
        SiteGeometry.load(tmp_path)
    assert "site.yaml" in str(e.value)


def test_is_walkable_is_vectorised(office):
    g = office.geometry
    x = np.array([[7.0, 1.8, 7.0], [10.0, -1.0, 3.0]])
    y = np.array([[6.0, 2.85, 2.85], [6.0, 1.0, 8.5]])
    # room centre, west door, partition, meeting table, outside, desk_1
    assert g.is_walkable(x, y).tolist() == [[True, True, False], [False, False, False]]


def test_regenerate_command_writes_the_raster(tmp_path, capsys):
    d = tmp_path / "office"
    d.mkdir()
    shutil.copy(MAPS / "office" / "site.yaml", d / "site.yaml")
    assert main(["rasterize", str(d)]) == 0
    assert "map.yaml" in capsys.readouterr().out
    new, old = OccupancyMap.load(d / "map.yaml"), OccupancyMap.load(MAPS / "office" / "map.yaml")
    assert new.grid == old.grid
    np.testing.assert_array_equal(new.data, old.data)
    assert (d / "map.pgm").read_bytes() == (MAPS / "office" / "map.pgm").read_bytes()
    assert rasterize_site(d).grid == old.grid
    assert main(["rasterize", str(tmp_path / "nothere")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert load_places(MAPS / "office" / "places.yaml")["A"].yaw is not None
