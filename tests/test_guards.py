"""Size guards and parsing (issue 14): the cell budget, image headers read before decoding,
native stderr noise captured, nav2's number formats, duplicate YAML keys, and the planner's
options.

A CLI case asserts exit status 2, exactly one line on stderr (file-descriptor level, so a
native library's line would count) that names the bad value, and no traceback.
"""

from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from egomod import cli as egomod_cli
from egomod import grid as grid_module
from egomod.config import load_yaml_mapping
from egomod.errors import ConfigError, GridError, InvalidArgumentError, MapFormatError
from egomod.grid import BYTES_PER_CELL, MAX_CELLS, GridSpec, check_cell_budget, max_cells
from egomod.maps import OccupancyMap, load_places, read_image_header, read_nav2_yaml
from egomod.predict import read_frames_dir, read_video
from flowplan import cli as flowplan_cli
from flowplan.costmap import Costmap
from flowplan.errors import InvalidArgumentError as PlanArgumentError
from flowplan.errors import OutOfMapError
from flowplan.planning import plan, resolve_endpoint

REPO = Path(__file__).resolve().parents[1]
OFFICE = REPO / "maps" / "office"
STUDENTS = REPO / "data" / "ethucy" / "students003_train.txt"


@pytest.fixture(autouse=True)
def _default_budget(monkeypatch):
    monkeypatch.delenv("EGOMOD_MAX_CELLS", raising=False)


def run_cli(capfd, program: str, argv: list[str], needle: str) -> str:
    main = {"egomod": egomod_cli.main, "flowplan": flowplan_cli.main}[program]
    rc = main([str(a) for a in argv])
    err = capfd.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"{program}: error: "), err
    assert needle in lines[0], err
    assert "Traceback" not in err
    return lines[0]


def write_pgm(path: Path, img: np.ndarray) -> Path:
    h, w = img.shape
    path.write_bytes(b"P5\n%d %d\n255\n" % (w, h) + img.astype(np.uint8).tobytes())
    return path


def write_map_yaml(path: Path, image: str, **keys) -> Path:
    doc = {"image": image, "resolution": "0.3", "origin": "[0.0, 0.0, 0.0]", "negate": "0",
           "occupied_thresh": "0.65", "free_thresh": "0.25", **keys}
    path.write_text("".join(f"{k}: {v}\n" for k, v in doc.items()))
    return path


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


# ====================================================================== 1. the cell budget
def test_default_budget_fits_a_24_gb_machine_and_refuses_a_6000_square_map():
    assert MAX_CELLS * BYTES_PER_CELL <= 12e9  # half of the machine, at the measured peak
    assert max_cells() == MAX_CELLS
    check_cell_budget(4472, 4472)  # fits
    with pytest.raises(GridError, match=r"6000 rows x 6000 columns = 36,000,000 cells.*18\.4 GB"):
        check_cell_budget(6000, 6000)


def test_grid_above_the_budget_is_refused_with_shape_cells_bytes_and_the_knob():
    with pytest.raises(GridError) as e:
        GridSpec(origin=(0, 0), resolution=0.1, shape=(20000, 30000))
    msg = str(e.value)
    for part in ("20000 rows x 30000 columns", "600,000,000 cells", "307 GB",
                 "EGOMOD_MAX_CELLS"):
        assert part in msg
    assert "\n" not in msg


def test_budget_follows_the_environment_and_the_module_constant(monkeypatch):
    monkeypatch.setenv("EGOMOD_MAX_CELLS", "100")
    GridSpec(origin=(0, 0), resolution=1.0, shape=(10, 10))
    with pytest.raises(GridError, match="10 rows x 11 columns = 110 cells.*budget of 100"):
        GridSpec(origin=(0, 0), resolution=1.0, shape=(10, 11))
    monkeypatch.setenv("EGOMOD_MAX_CELLS", "5e7")
    assert max_cells() == 50_000_000
    for bad in ("abc", "0", "1.5", "inf"):
        monkeypatch.setenv("EGOMOD_MAX_CELLS", bad)
        with pytest.raises(GridError, match=f"EGOMOD_MAX_CELLS.*{bad!r}"):
            max_cells()
    monkeypatch.delenv("EGOMOD_MAX_CELLS")
    monkeypatch.setattr(grid_module, "MAX_CELLS", 6)
    with pytest.raises(GridError, match="budget of 6 cells"):
        GridSpec.from_bounds(0.0, 0.0, 3.0, 3.0, 1.0)


def test_from_bounds_too_many_cells_for_a_float_is_a_grid_error():
    with pytest.raises(GridError, match="more cells than a float can count"):
        GridSpec.from_bounds(-1e308, 0.0, 1e308, 1.0, 0.1)
    with pytest.raises(GridError, match="cells exceeds the cell budget"):
        GridSpec.from_bounds(0.0, 0.0, 1e7, 1.0, 0.3)


def test_mod_build_with_a_tiny_resolution_is_refused_up_front(capfd, tmp_path):
    line = run_cli(capfd, "egomod", ["mod", "build", "--trajectories", STUDENTS, "--resolution",
                                     "0.0001", "--out", tmp_path / "m.npz"], "cells exceeds")
    assert "TB" in line and "EGOMOD_MAX_CELLS" in line
    assert not (tmp_path / "m.npz").exists()


def test_mod_build_with_a_point_at_1e7_m_is_refused_up_front(capfd, tmp_path):
    far = tmp_path / "far.txt"
    far.write_text("0\t1\t0\t0.0\t0.0\n10\t1\t0\t1e7\t0.0\n")
    run_cli(capfd, "egomod", ["mod", "build", "--trajectories", far, "--out",
                              tmp_path / "m.npz"], "4 rows x 33333337 columns")


def test_map_above_the_budget_is_refused_at_its_header(capfd, tmp_path, monkeypatch):
    # A 40 x 30 map under a 1000-cell budget stands in for a 6000 x 6000 map under 20 M.
    write_pgm(tmp_path / "m.pgm", np.full((30, 40), 254))
    y = write_map_yaml(tmp_path / "m.yaml", "m.pgm")
    monkeypatch.setenv("EGOMOD_MAX_CELLS", "1000")
    with pytest.raises(MapFormatError, match=r"m\.pgm of 40x30 pixels = 1,200 cells"):
        OccupancyMap.load(y)
    run_cli(capfd, "flowplan", ["plan", "--map", y, "--mod", "none", "--start", "1,1",
                                "--goal", "2,2"], "1,200 cells")
    with pytest.raises(GridError, match="1,200 cells"):
        Costmap.from_occupancy(np.zeros((30, 40), bool), resolution=0.3)


# ====================================================================== 2. image headers, noise
def test_pgm_header_claiming_100000_square_is_refused_as_truncated(capfd, tmp_path):
    (tmp_path / "huge.pgm").write_bytes(b"P5\n# a comment\n100000 100000\n255\n" + bytes(64))
    y = write_map_yaml(tmp_path / "huge.yaml", "huge.pgm")
    with pytest.raises(MapFormatError, match=r"header says 100000x100000 but the file holds 64 "
                                             r"bytes of pixels, not 10,000,000,000"):
        OccupancyMap.load(y)
    line = run_cli(capfd, "flowplan", ["plan", "--map", y, "--mod", "none"], "100000x100000")
    assert "cv2" not in line and "OpenCV" not in line


def test_complete_pgm_above_the_budget_and_16_bit_maxval(tmp_path, monkeypatch):
    img = write_pgm(tmp_path / "a.pgm", np.zeros((3, 5)))
    assert read_image_header(img) == (5, 3, 255)
    (tmp_path / "b.pgm").write_bytes(b"P5 2 1 1000\n" + bytes(4))  # 16-bit samples
    assert read_image_header(tmp_path / "b.pgm") == (2, 1, 1000)
    (tmp_path / "c.pgm").write_bytes(b"P5 2 1 1000\n" + bytes(3))
    with pytest.raises(MapFormatError, match="holds 3 bytes of pixels, not 4"):
        read_image_header(tmp_path / "c.pgm")
    monkeypatch.setenv("EGOMOD_MAX_CELLS", "14")
    with pytest.raises(MapFormatError, match="5x3 pixels = 15 cells exceeds"):
        read_image_header(img)


def test_png_header_is_read_before_decoding(tmp_path, monkeypatch):
    ihdr = struct.pack(">IIBBBBB", 100000, 100000, 8, 0, 0, 0, 0)
    (tmp_path / "big.png").write_bytes(b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr))
    with pytest.raises(MapFormatError, match=r"100000x100000 pixels = 10,000,000,000 cells"):
        read_image_header(tmp_path / "big.png")


def test_corrupt_png_map_is_one_line(capfd, tmp_path):
    (tmp_path / "corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(40))
    y = write_map_yaml(tmp_path / "corrupt.yaml", "corrupt.png")
    run_cli(capfd, "flowplan", ["plan", "--map", y, "--mod", "none"], "not a valid PNG")


def test_libpng_noise_is_captured_into_the_error(capfd, tmp_path):
    ihdr = struct.pack(">IIBBBBB", 4, 4, 8, 0, 0, 0, 0)
    (tmp_path / "idat.png").write_bytes(b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr)
                                        + png_chunk(b"IDAT", b"garbage!") + png_chunk(b"IEND", b""))
    y = write_map_yaml(tmp_path / "idat.yaml", "idat.png")
    with pytest.raises(MapFormatError, match=r"idat\.png cannot be decoded.*libpng"):
        OccupancyMap.load(y)
    assert capfd.readouterr().err == ""  # libpng's own line did not reach the terminal
    run_cli(capfd, "flowplan", ["plan", "--map", y, "--mod", "none"], "idat.png")


def test_not_a_video_is_one_line_without_ffmpeg_noise(capfd, tmp_path):
    (tmp_path / "notavideo.mp4").write_text("hello\n")
    with pytest.raises(InvalidArgumentError, match=r"notavideo\.mp4: OpenCV cannot open it"):
        read_video(tmp_path / "notavideo.mp4")
    assert capfd.readouterr().err == ""
    run_cli(capfd, "egomod", ["predict", "--checkpoint", OFFICE / "egomod_world_10s.pt",
                              "--video", tmp_path / "notavideo.mp4", "--pose",
                              "4,4,0,0,0,0,1", "--out", tmp_path / "m.npz"], "notavideo.mp4")


def test_video_frames_are_sampled_in_two_passes(tmp_path, monkeypatch):
    import cv2

    path = tmp_path / "ramp.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (32, 24))
    for k in range(20):
        w.write(np.full((24, 32, 3), 10 * k, np.uint8))
    w.release()
    frames = read_video(path, 8)
    assert frames.shape == (8, 24, 32, 3)
    expect = 10 * np.round(np.linspace(0, 19, 8))  # frames 0, 3, 5, 8, 11, 14, 16, 19
    assert np.abs(frames[:, 12, 16, 0].astype(float) - expect).max() <= 4
    with pytest.raises(InvalidArgumentError, match="has 20 frames, needs at least 21"):
        read_video(path, 21)
    monkeypatch.setenv("EGOMOD_MAX_CELLS", "100")
    with pytest.raises(InvalidArgumentError, match="a frame of .*32x24 pixels"):
        read_video(path, 8)


def test_truncated_frame_image_is_named(tmp_path):
    for k in range(8):
        write_pgm(tmp_path / f"f{k}.png", np.zeros((4, 4)))  # PGM bytes under a .png name
    (tmp_path / "f7.png").write_bytes(b"P5\n4 4\n255\n" + bytes(3))
    with pytest.raises(InvalidArgumentError, match=r"f7\.png: header says 4x4"):
        read_frames_dir(tmp_path, 8)


# ====================================================================== 3. nav2 numbers
@pytest.mark.parametrize("text, value", [
    ("3e-1", 0.3), ("1E3", 1000.0), (".5", 0.5), ("+0.05", 0.05), ("5.", 5.0), ('"0.25"', 0.25),
])
def test_nav2_resolution_reads_like_yaml_cpp(tmp_path, text, value):
    y = write_map_yaml(tmp_path / "m.yaml", "m.pgm", resolution=text)
    assert read_nav2_yaml(y).resolution == value


def test_nav2_origin_thresholds_and_negate_read_like_yaml_cpp(tmp_path):
    y = write_map_yaml(tmp_path / "m.yaml", "m.pgm", origin="[-1E1, +2.5e0, -0.0]",
                       occupied_thresh="65E-2", free_thresh=".1", negate="True")
    meta = read_nav2_yaml(y)
    assert meta.origin == (-10.0, 2.5, 0.0)
    assert (meta.occupied_thresh, meta.free_thresh, meta.negate) == (0.65, 0.1, True)
    for text, value in (("1", True), ("0", False), ("'1'", True), ("false", False),
                        ("FALSE", False), ("yes", True), ("off", False), ("y", True),
                        ("N", False), ("0x1", True), ("-0", False)):
        meta = read_nav2_yaml(write_map_yaml(tmp_path / "n.yaml", "m.pgm", negate=text))
        assert meta.negate is value, text


@pytest.mark.parametrize("key, text", [
    ("resolution", "abc"), ("resolution", ".nan"), ("resolution", ".inf"),
    ("resolution", "nan"), ("resolution", "1e999"), ("resolution", "1_000"),
    ("resolution", "0x10"), ("resolution", "[0.3]"), ("free_thresh", "low"),
    ("origin", "[0, zero, 0]"), ("negate", "2"), ("negate", "1.0"), ("negate", "maybe"),
])
def test_nav2_junk_is_refused_naming_the_key_and_value(tmp_path, key, text):
    y = write_map_yaml(tmp_path / "m.yaml", "m.pgm", **{key: text})
    with pytest.raises(MapFormatError) as e:
        read_nav2_yaml(y)
    msg = str(e.value)
    assert f"key '{key}'" in msg and "m.yaml" in msg
    if key != "origin" and not text.startswith("["):
        assert repr(text) in msg


# ====================================================================== 4. duplicate keys
def test_duplicate_place_name_is_refused_with_both_lines(tmp_path):
    p = tmp_path / "places.yaml"
    p.write_text("A: {x: 1.8, y: 5.0}\nB: {x: 12.2, y: 1.35}\nA: {x: 12.2, y: 5.0}\n")
    with pytest.raises(MapFormatError, match=r"places\.yaml: key 'A' is given twice "
                                             r"\(lines 1 and 3\)"):
        load_places(p)
    p.write_text("A:\n  x: 1.0\n  y: 2.0\n  x: 3.0\n")
    with pytest.raises(MapFormatError, match=r"key 'x' is given twice \(lines 2 and 4\)"):
        load_places(p)


def test_duplicate_keys_in_a_config_and_a_map_yaml(tmp_path):
    c = tmp_path / "c.yaml"
    c.write_text("epochs: 3\nlr: 0.1\nepochs: 5\n")
    with pytest.raises(ConfigError, match=r"c\.yaml: key 'epochs' is given twice"):
        load_yaml_mapping(c)
    y = write_map_yaml(tmp_path / "m.yaml", "m.pgm")
    y.write_text(y.read_text() + "resolution: 0.05\n")
    with pytest.raises(MapFormatError, match="key 'resolution' is given twice"):
        read_nav2_yaml(y)


def test_yaml_merge_keys_are_not_duplicates(tmp_path):
    c = tmp_path / "c.yaml"
    c.write_text("base: &b {x: 1, y: 2}\nA: {<<: *b, x: 3}\n")
    assert load_yaml_mapping(c)["A"] == {"x": 3, "y": 2}


def test_duplicate_place_on_the_command_line(capfd, tmp_path):
    site = tmp_path / "dup_site"
    site.mkdir()
    for f in ("map.yaml", "map.pgm"):
        (site / f).write_bytes((OFFICE / f).read_bytes())
    (site / "places.yaml").write_text("A: {x: 1.8, y: 5.0}\nB: {x: 12.2, y: 1.35}\n"
                                      "A: {x: 12.2, y: 5.0}\n")
    run_cli(capfd, "flowplan", ["places", "--map", site], "'A' is given twice (lines 1 and 3)")


# ====================================================================== 5. planner options
@pytest.mark.parametrize("argv, needle", [
    (["--snap-radius", "1e308"], "--snap-radius 1e+308 m is larger than the map"),
    (["--snap-radius", "-1"], "--snap-radius must be finite and >= 0 m, got -1"),
    (["--snap-radius", "nan"], "--snap-radius must be finite and >= 0 m, got nan"),
    (["--time-budget", "0"], "--time-budget must be a positive number of seconds, got 0.0"),
    (["--time-budget", "-1"], "--time-budget"),
    (["--time-budget", "inf"], "--time-budget"),
    (["--seed", "0"], "--seed must be an integer >= 1, got 0"),
    (["--inflation-radius", "-1"], "--inflation-radius must be finite and >= 0 m, got -1"),
    (["--inflation-radius", "nan"], "--inflation-radius must be finite and >= 0 m, got nan"),
    (["--inflation-radius", "1e308"], "--inflation-radius 1e+308 m leaves no free cell"),
    (["--start", "1,abc"], "--start '1,abc': not a place name and not x,y numbers; places: A, B"),
    (["--goal", "1,2,3"], "--goal '1,2,3': not a place name and not x,y numbers"),
    (["--goal", "nan,1"], "--goal 'nan,1': the point is not finite"),
])
def test_plan_options_are_refused_naming_the_option(capfd, argv, needle):
    run_cli(capfd, "flowplan", ["plan", "--map", OFFICE, "--mod", "none", *argv], needle)


def test_costmap_with_an_inflation_that_blocks_everything(capfd, tmp_path):
    run_cli(capfd, "flowplan", ["costmap", "--map", OFFICE, "--mod", "none",
                                "--inflation-radius", "1e308", "--out", tmp_path / "c.npz"],
            "--inflation-radius")


@pytest.fixture(scope="module")
def walled() -> Costmap:
    occ = np.zeros((6, 8), bool)
    occ[:, 0] = True  # x [0, 0.5) is a wall
    return Costmap.from_occupancy(occ, resolution=0.5)


def test_api_snap_radius_is_checked_before_any_index_arithmetic(walled):
    diagonal = math.hypot(3.0, 4.0)
    with pytest.raises(PlanArgumentError, match="snap_radius 1e\\+308 m is larger"):
        plan(walled, (0.25, 0.25), (3.0, 2.0), snap_radius=1e308)
    # a point at the edge of float range with a map-sized radius: no OverflowError
    with pytest.raises(OutOfMapError, match="no free cell within snap_radius 5 m"):
        resolve_endpoint(walled, (1.7e308, -1.7e308), snap_radius=diagonal)
    res = plan(walled, (0.25, 0.25), (3.0, 2.0), snap_radius=diagonal)
    assert res.start.cell == (0, 1) and res.start.snapped_m == pytest.approx(0.5)


def test_api_checks_time_budget_and_seed_for_every_planner(walled):
    with pytest.raises(PlanArgumentError, match="time_budget"):
        plan(walled, (1.25, 0.25), (3.0, 2.0), time_budget=0)
    with pytest.raises(PlanArgumentError, match="seed must be an integer >= 1, got 0"):
        plan(walled, (1.25, 0.25), (3.0, 2.0), seed=0)


def test_a_place_name_with_a_comma_is_still_a_place():
    from flowplan.cli import _parse_point

    assert _parse_point("hall,north", "--start", {"hall,north": None}) == "hall,north"
    assert _parse_point("-1.5, 2", "--start", {}) == (-1.5, 2.0)
    assert _parse_point("Kitchen", "--start", {}) == "Kitchen"  # unknown: the planner says so


# ====================================================================== 6. write errors
def test_write_errors_name_the_destination_not_a_temporary_file(capfd, tmp_path):
    line = run_cli(capfd, "flowplan", ["costmap", "--map", OFFICE, "--mod", "none", "--out",
                                       tmp_path / "no" / "dir" / "c.npz"], "c.npz")
    assert ".tmp" not in line and "does not exist" in line
    line = run_cli(capfd, "egomod", ["mod", "build", "--trajectories", STUDENTS, "--out",
                                     tmp_path], str(tmp_path))
    assert ".tmp" not in line
