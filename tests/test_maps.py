"""egomod.maps: nav2 map_server maps (decode rules, flip, save/load) and places.

The expected values are worked out by hand from nav2's ``map_io.cpp`` (``loadMapFromFile``):
``shade`` = mean of the colour channels / maxval, ``occ = 1 - shade`` (``shade`` if negate),
trinary: occupied iff ``occupied_thresh < occ``, free iff ``occ < free_thresh``.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from egomod.errors import EgoModError, InvalidArgumentError, MapFormatError
from egomod.grid import GridSpec
from egomod.maps import (
    SAVE_FREE_THRESH,
    SAVE_OCCUPIED_THRESH,
    OccupancyMap,
    Place,
    UnknownPlaceError,
    decode_nav2_image,
    load_places,
    read_nav2_yaml,
    resolve_place,
)

# Two real nav2 maps shipped in the repository (provenance: data/nav2_maps/README.md).
NAV2_MAPS = Path(__file__).resolve().parents[1] / "data" / "nav2_maps"


# ---------------------------------------------------------------------- helpers
def write_pgm(path: Path, rows, *, maxval: int = 255, comment: str | None = None) -> Path:
    """A P5 PGM from ``rows`` in *image* order (first row = top of the image)."""
    a = np.asarray(rows)
    h, w = a.shape
    header = b"P5\n"
    if comment is not None:
        header += b"# " + comment.encode() + b"\n"
    header += b"%d %d\n%d\n" % (w, h, maxval)
    body = a.astype(">u2" if maxval > 255 else np.uint8).tobytes()
    path.write_bytes(header + body)
    return path


def write_yaml(path: Path, image: str, *, drop=(), **overrides) -> Path:
    keys = {
        "image": image,
        "mode": "trinary",
        "resolution": 0.5,
        "origin": "[1.0, -2.0, 0.0]",
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.25,
    }
    keys.update(overrides)
    path.write_text("".join(f"{k}: {v}\n" for k, v in keys.items() if k not in drop))
    return path


def load_pixels(tmp_path: Path, rows, **yaml_keys) -> np.ndarray:
    """Decode a PGM given in image order; return ``data`` in image order too."""
    write_pgm(tmp_path / "m.pgm", rows)
    m = OccupancyMap.load(write_yaml(tmp_path / "m.yaml", "m.pgm", **yaml_keys))
    return m.data[::-1]


# ---------------------------------------------------------------------- the real nav2 maps
@pytest.mark.parametrize(
    "name, shape, resolution, origin",
    [
        ("depot", (307, 604), 0.05, (0.0, 0.0)),
        ("warehouse", (1674, 1006), 0.03, (-15.1, -25.0)),
    ],
)
def test_real_nav2_maps_load_with_yaml_geometry(name, shape, resolution, origin):
    m = OccupancyMap.load(NAV2_MAPS / f"{name}.yaml")
    assert m.grid == GridSpec(origin=origin, resolution=resolution, shape=shape)
    assert m.data.dtype == np.int8 and m.data.shape == shape
    # Independent decode of the trinary pixels 0 / 205 / 254 under the YAML's thresholds.
    img = cv2.imread(str(NAV2_MAPS / f"{name}.pgm"), cv2.IMREAD_UNCHANGED)
    free_t = read_nav2_yaml(NAV2_MAPS / f"{name}.yaml").free_thresh
    grey_is_free = (1 - 205 / 255) < free_t  # depot: free_thresh 0.25 > 0.196 -> free (nav2!)
    assert set(np.unique(img)) <= {0, 205, 254, 255}
    expect = np.where(img == 0, 100, np.where(img >= 254, 0, -1))
    expect[img == 205] = 0 if grey_is_free else -1
    np.testing.assert_array_equal(m.data, expect[::-1])
    assert m.unknown.any() == (name == "warehouse")


def test_warehouse_pgm_has_a_gimp_comment_line():
    head = (NAV2_MAPS / "warehouse.pgm").read_bytes()[:80]
    assert b"# Created by GIMP" in head  # the case cv2.imread must (and does) handle


# ---------------------------------------------------------------------- trinary rules
def test_trinary_thresholds_are_strict_at_exactly_the_threshold(tmp_path):
    # negate 1: occ = v / 255 exactly; 153/255 == 0.6 and 51/255 == 0.2 as doubles.
    assert 153 / 255 == 0.6 and 51 / 255 == 0.2
    rows = [[153, 154, 51],
            [50, 100, 255]]
    got = load_pixels(tmp_path, rows, negate=1, occupied_thresh=0.6, free_thresh=0.2)
    np.testing.assert_array_equal(got, [[-1, 100, -1],
                                        [0, -1, 100]])


def test_trinary_default_thresholds_and_negate(tmp_path):
    rows = [[0, 254, 205],
            [89, 90, 128]]
    # occ = 1 - v/255: 1.0, 0.004, 0.196 (< 0.25: free, as nav2 does), 0.651, 0.647, 0.498.
    got = load_pixels(tmp_path, rows)
    np.testing.assert_array_equal(got, [[100, 0, 0],
                                        [100, -1, -1]])
    # negate: occ = v/255: 0.0, 0.996, 0.804, 0.349, 0.353, 0.502.
    got = load_pixels(tmp_path, rows, negate=1)
    np.testing.assert_array_equal(got, [[0, 100, 100],
                                        [-1, -1, -1]])


def test_top_image_row_is_the_last_grid_row(tmp_path):
    rows = [[0, 254, 254],
            [254, 254, 254]]
    write_pgm(tmp_path / "m.pgm", rows)
    m = OccupancyMap.load(write_yaml(tmp_path / "m.yaml", "m.pgm"))
    assert m.grid.shape == (2, 3)
    assert m.occupied.sum() == 1 and m.occupied[1, 0]
    # ... i.e. at the highest y: origin y -2.0, two rows of 0.5 m.
    assert m.grid.cell_to_world(1, 0) == (1.25, -1.25)
    assert m.is_free([1.25, 1.25, 99.0], [-1.25, -1.75, 0.0]).tolist() == [False, True, False]


# ---------------------------------------------------------------------- scale and raw
def test_scale_mode_intermediate_values_via_rint(tmp_path):
    rows = [[0, 255, 128],
            [150, 89, 115]]
    # 128: occ 127/255 = 0.49804 -> (0.49804 - 0.25) / 0.4 * 100 = 62.01 -> 62
    # 150: occ 105/255 = 0.41176 -> 40.44 -> 40;  89: occ 0.651 > 0.65 -> 100
    # 115: occ 140/255 = 0.54902 -> 74.75 -> 75
    got = load_pixels(tmp_path, rows, mode="scale")
    np.testing.assert_array_equal(got, [[100, 0, 62],
                                        [40, 100, 75]])


def test_raw_mode_keeps_0_to_100_and_ignores_negate(tmp_path):
    rows = [[0, 37, 100],
            [101, 205, 254]]
    expect = [[0, 37, 100], [-1, -1, -1]]
    np.testing.assert_array_equal(load_pixels(tmp_path, rows, mode="raw"), expect)
    np.testing.assert_array_equal(load_pixels(tmp_path, rows, mode="raw", negate=1), expect)


def test_mode_is_optional_and_case_insensitive(tmp_path):
    rows = [[0, 254, 128]]
    a = load_pixels(tmp_path, rows, drop=("mode",))
    b = load_pixels(tmp_path, rows, mode="Trinary")
    np.testing.assert_array_equal(a, [[100, 0, -1]])
    np.testing.assert_array_equal(b, a)


# ---------------------------------------------------------------------- colour, alpha, depth
def _write_png(tmp_path: Path, rows_bgra) -> str:
    cv2.imwrite(str(tmp_path / "m.png"), np.asarray(rows_bgra, dtype=np.uint8))
    return "m.png"


def test_png_alpha_is_averaged_in_trinary_mode(tmp_path):
    rows = [[[255, 255, 255, 255], [255, 255, 255, 0], [0, 0, 0, 0]],
            [[0, 0, 0, 255], [255, 0, 0, 255], [255, 255, 255, 128]]]
    img = _write_png(tmp_path, rows)
    m = OccupancyMap.load(write_yaml(tmp_path / "m.yaml", img, free_thresh=0.1))
    # shade = (B + G + R + A) / 4 / 255:
    # opaque white 1.0 -> free; transparent white 0.75 (occ 0.25) -> unknown (free if alpha
    # were ignored); transparent black 0 -> occupied; opaque black 0.25 (occ 0.75) ->
    # occupied; opaque blue 0.5 -> unknown; half-transparent white 0.875 (occ 0.125) -> unknown
    np.testing.assert_array_equal(m.data[::-1], [[0, -1, 100],
                                                 [100, -1, -1]])


def test_png_alpha_in_scale_mode_means_unknown_unless_opaque(tmp_path):
    rows = [[[255, 255, 255, 255], [255, 255, 255, 254], [0, 0, 0, 255]]]
    img = _write_png(tmp_path, rows)
    m = OccupancyMap.load(write_yaml(tmp_path / "m.yaml", img, mode="scale"))
    np.testing.assert_array_equal(m.data[::-1], [[0, -1, 100]])


def test_colour_channels_are_averaged(tmp_path):
    cv2.imwrite(str(tmp_path / "c.png"), np.array([[[0, 0, 255], [255, 255, 0]]], np.uint8))
    m = OccupancyMap.load(write_yaml(tmp_path / "m.yaml", "c.png"))
    # (0 + 0 + 255) / 3 = 85 -> occ 0.667 -> occupied; 170 -> occ 0.333 -> unknown
    np.testing.assert_array_equal(m.data[::-1], [[100, -1]])


def test_16_bit_and_non_255_maxval_images_scale_by_maxval(tmp_path):
    write_pgm(tmp_path / "a.pgm", [[0, 65535, 32768]], maxval=65535)
    m = OccupancyMap.load(write_yaml(tmp_path / "a.yaml", "a.pgm"))
    np.testing.assert_array_equal(m.data, [[100, 0, -1]])
    # maxval 100: 100 is white (free); OpenCV alone would return 100 -> occ 0.61 -> unknown.
    write_pgm(tmp_path / "b.pgm", [[0, 100, 50]], maxval=100, comment="hand-made")
    m = OccupancyMap.load(write_yaml(tmp_path / "b.yaml", "b.pgm"))
    np.testing.assert_array_equal(m.data, [[100, 0, -1]])


def test_decode_grey_alpha_counts_grey_three_times():
    px = np.array([[[0, 255]]], dtype=np.uint8)  # grey 0, opaque: shade (0*3 + 255) / 4
    out = decode_nav2_image(px, mode="trinary", occupied_thresh=0.7, free_thresh=0.1)
    assert out.tolist() == [[100]]  # occ 0.75 > 0.7; (0 + 255) / 2 would give 0.5 -> unknown


# ---------------------------------------------------------------------- save / round trip
def test_save_thresholds_read_back_exactly():
    px = np.array([[254, 205, 0]], dtype=np.uint8)
    out = decode_nav2_image(
        px, occupied_thresh=SAVE_OCCUPIED_THRESH, free_thresh=SAVE_FREE_THRESH
    )
    assert out.tolist() == [[0, -1, 100]]


def test_pgm_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    grid = GridSpec(origin=(-1.25, 3.5), resolution=0.05, shape=(7, 11))
    occ = rng.random(grid.shape) < 0.3
    unk = ~occ & (rng.random(grid.shape) < 0.3)
    m = OccupancyMap.from_arrays(occ, grid=grid, unknown=unk)
    path = m.save(tmp_path / "site.yaml")
    assert (tmp_path / "site.pgm").read_bytes().startswith(b"P5\n11 7\n255\n")
    back = OccupancyMap.load(path)
    assert back.grid == grid
    np.testing.assert_array_equal(back.occupied, occ)
    np.testing.assert_array_equal(back.unknown, unk)
    np.testing.assert_array_equal(back.free, ~occ & ~unk)
    # The PGM holds map_saver's values, top row = highest y.
    img = cv2.imread(str(tmp_path / "site.pgm"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(img[0] == 0, occ[-1])
    assert set(np.unique(img)) <= {0, 205, 254}
    # A custom image name lands next to the YAML.
    m.save(tmp_path / "other.yaml", image_name="img.pgm")
    assert read_nav2_yaml(tmp_path / "other.yaml").image == tmp_path / "img.pgm"
    with pytest.raises(InvalidArgumentError, match="plain file name"):
        m.save(tmp_path / "x.yaml", image_name="sub/img.pgm")


def test_from_arrays_validates():
    grid = GridSpec(origin=(0, 0), resolution=1.0, shape=(2, 2))
    occ = np.array([[True, False], [False, False]])
    with pytest.raises(InvalidArgumentError, match="both occupied and unknown"):
        OccupancyMap.from_arrays(occ, grid=grid, unknown=occ.copy())
    with pytest.raises(InvalidArgumentError, match="shape"):
        OccupancyMap.from_arrays(np.zeros((3, 2), bool), grid=grid)
    with pytest.raises(InvalidArgumentError, match="-1 or 0..100"):
        OccupancyMap(data=np.full((2, 2), 101), grid=grid)
    m = OccupancyMap.from_arrays(occ, grid=grid)
    assert m.data.tolist() == [[100, 0], [0, 0]]
    assert not m.data.flags.writeable
    assert np.isnan(OccupancyMap(np.array([[-1, 50], [0, 100]]), grid).occupancy[0, 0])


# ---------------------------------------------------------------------- YAML errors
@pytest.mark.parametrize(
    "overrides, drop, match",
    [
        ({"origin": "[0.0, 0.0, 0.1]"}, (), r"'origin'.*yaw 0.1"),
        ({"mode": "fancy"}, (), r"'mode'.*'fancy'"),
        ({}, ("resolution",), r"missing key.*'resolution'"),
        ({}, ("negate",), r"missing key.*'negate'"),
        ({"resolution": 0}, (), r"'resolution' must be > 0"),
        ({"resolution": -0.05}, (), r"'resolution' must be > 0"),
        ({"free_thresh": 0.7}, (), r"free_thresh"),
        ({"occupied_thresh": 1.5}, (), r"occupied_thresh"),
        ({"origin": "[0.0, 0.0]"}, (), r"'origin' must be \[x, y, yaw\]"),
        ({"negate": 2}, (), r"'negate'"),
    ],
)
def test_bad_yaml_raises_map_format_error_naming_file_and_key(tmp_path, overrides, drop, match):
    write_pgm(tmp_path / "m.pgm", [[0, 254]])
    y = write_yaml(tmp_path / "bad.yaml", "m.pgm", drop=drop, **overrides)
    with pytest.raises(MapFormatError, match=match) as e:
        OccupancyMap.load(y)
    assert "bad.yaml" in str(e.value)


def test_extra_yaml_keys_are_ignored_as_nav2_does(tmp_path):
    write_pgm(tmp_path / "m.pgm", [[0, 254]])
    y = write_yaml(tmp_path / "extra.yaml", "m.pgm", name="lab", colour="red")
    assert OccupancyMap.load(y).occupied.tolist() == [[True, False]]


def test_missing_or_broken_image_names_the_image(tmp_path):
    y = write_yaml(tmp_path / "m.yaml", "nothere.pgm")
    with pytest.raises(MapFormatError, match=r"nothere\.pgm.*does not exist"):
        OccupancyMap.load(y)
    (tmp_path / "junk.pgm").write_bytes(b"not an image")
    with pytest.raises(MapFormatError, match=r"junk\.pgm.*cannot be decoded"):
        OccupancyMap.load(write_yaml(tmp_path / "j.yaml", "junk.pgm"))
    with pytest.raises(MapFormatError, match="does not exist"):
        OccupancyMap.load(tmp_path / "no.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(MapFormatError, match="mapping"):
        OccupancyMap.load(tmp_path / "list.yaml")


def test_absolute_image_path_is_used_as_is(tmp_path):
    sub = tmp_path / "sub"
    sub.mkdir()
    img = write_pgm(tmp_path / "abs.pgm", [[0]])
    m = OccupancyMap.load(write_yaml(sub / "m.yaml", str(img)))
    assert m.data.tolist() == [[100]]


# ---------------------------------------------------------------------- places
PLACES = """\
A: {x: 1.5, y: -2.0, yaw: 0.5, description: start}
B: {x: 3, y: 4}
"""


def test_load_places(tmp_path):
    (tmp_path / "places.yaml").write_text(PLACES)
    places = load_places(tmp_path / "places.yaml")
    assert list(places) == ["A", "B"]
    assert places["A"] == Place("A", 1.5, -2.0, 0.5, "start")
    assert places["B"] == Place("B", 3.0, 4.0, None, "")
    assert places["B"].xy == (3.0, 4.0)
    assert resolve_place(places, "B") is places["B"]


def test_unknown_place_lists_the_known_names(tmp_path):
    (tmp_path / "places.yaml").write_text(PLACES)
    places = load_places(tmp_path / "places.yaml")
    with pytest.raises(UnknownPlaceError) as e:
        resolve_place(places, "C")
    assert str(e.value) == "unknown place 'C'; known places: A, B"
    assert isinstance(e.value, KeyError) and isinstance(e.value, EgoModError)


@pytest.mark.parametrize(
    "text, match",
    [
        ("A: {x: 1, y: 2, z: 3}\n", r"place 'A'.*unknown key.*'z'"),
        ("A: {x: 1}\n", r"place 'A'.*missing key.*'y'"),
        ("A: {x: .nan, y: 2}\n", r"place 'A' key 'x'.*finite"),
        ("A: {x: 1, y: .inf}\n", r"place 'A' key 'y'.*finite"),
        ("A: {x: 1, y: '2'}\n", r"place 'A' key 'y'"),
        ("A: [1, 2]\n", r"place 'A'.*mapping"),
    ],
)
def test_bad_places_raise_naming_file_and_place(tmp_path, text, match):
    (tmp_path / "places.yaml").write_text(text)
    with pytest.raises(MapFormatError, match=match) as e:
        load_places(tmp_path / "places.yaml")
    assert "places.yaml" in str(e.value)


def test_decode_rejects_bad_input():
    with pytest.raises(InvalidArgumentError, match="mode"):
        decode_nav2_image(np.zeros((1, 1), np.uint8), mode="binary")
    with pytest.raises(InvalidArgumentError, match="pixels"):
        decode_nav2_image(np.zeros((1, 1, 5), np.uint8))
    assert math.isclose(SAVE_FREE_THRESH, 0.1) and math.isclose(SAVE_OCCUPIED_THRESH, 0.65)
