"""`flowplan` CLI: the shipped office works out of the box; every bad input is one line, exit 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from test_flowplan_support import OFFICE, REPO

from egomod.grid import GridSpec
from egomod.maps import OccupancyMap
from egomod.mod import MapOfDynamics
from flowplan.cli import main


def run(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("flowplan: error: ") and "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def split_site(tmp_path_factory):
    """A site of two rooms with no door between them (and places in each)."""
    d = tmp_path_factory.mktemp("split")
    occ = np.zeros((10, 20), bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    occ[:, 10] = True
    OccupancyMap.from_arrays(occ, grid=GridSpec(origin=(0.0, 0.0), resolution=0.3,
                                                shape=occ.shape)).save(d / "map.yaml")
    (d / "places.yaml").write_text("west: {x: 1.0, y: 1.5}\neast: {x: 5.0, y: 1.5}\n")
    return d


@pytest.fixture(scope="module")
def bad_mods(tmp_path_factory):
    d = tmp_path_factory.mktemp("mods")
    good = MapOfDynamics.load(OFFICE / "mod.npz")
    # NaN in the flow, written with the genuine header (what a buggy exporter would do)
    with np.load(OFFICE / "mod.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["flow"] = arrays["flow"].copy()
    arrays["flow"][3, 3] = np.nan
    np.savez(d / "nan.npz", **arrays)
    # a MoD of another shape (a 10 x 10 grid at the office's origin)
    small = GridSpec(origin=good.grid.origin, resolution=0.3, shape=(10, 10))
    MapOfDynamics.from_detections([0.5], [0.5], [0.0], grid=small).save(d / "small.npz")
    return d


def test_plan_office_out_of_the_box(capsys):
    rc, out, err = run(["plan", "--start", "A", "--goal", "B", "--both-directions"], capsys)
    assert rc == 0 and err == ""
    lines = out.strip().splitlines()
    assert "mod.npz" in lines[0]
    assert lines[1].split()[:3] == ["direction", "planner", "length"]
    assert lines[2].startswith("A -> B") and lines[3].startswith("B -> A")


def test_plan_json_and_outputs(tmp_path, capsys):
    rrd, png = tmp_path / "o.rrd", tmp_path / "o.png"
    rc, out, err = run(["plan", "--start", "4.5,6", "--goal", "B", "--json", "--rerun", str(rrd),
                        "--plot", str(png), "--weights", "w_up=2"], capsys)
    assert rc == 0, err
    doc = json.loads(out)
    route = doc["routes"]["a_to_B"]
    assert doc["weights"]["w_up"] == 2.0 and route["cost"] >= route["length_m"] > 5
    assert route["start"]["requested"] == [4.5, 6.0]
    assert rrd.stat().st_size > 1000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_without_mod_says_so_once(capsys):
    rc, out, err = run(["plan", "--mod", "none"], capsys)
    assert rc == 0 and err.strip() == "flowplan: note: planning without flow (--mod none)"


def test_site_without_mod_file(split_site, capsys):
    rc, out, err = run(["plan", "--map", str(split_site), "--start", "west",
                        "--goal", "1.5,2.0"], capsys)
    assert rc == 0
    assert err.count("\n") == 1 and "planning without flow" in err


def test_places_and_costmap(tmp_path, capsys):
    rc, out, _ = run(["places"], capsys)
    assert rc == 0 and "door_west" in out and out.splitlines()[0].startswith("name")
    npz, png = tmp_path / "c.npz", tmp_path / "c.png"
    rc, out, err = run(["costmap", "--out", str(npz), "--plot", str(png)], capsys)
    assert rc == 0, err
    with np.load(npz) as z:
        header = json.loads(str(z["header"]))
        assert z["multipliers"].shape == (32, 49, 8) and z["lethal"].dtype == bool
        assert np.isinf(z["edge_costs"]).any()
    assert header["format"] == "flowplan.costmap" and header["weights"]["w_up"] == 4.0
    assert png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("argv, needle", [
    (["plan", "--start", "Kitchen"], "known places: A, B, door_west"),
    (["plan", "--start", "100,100"], "off the map"),
    (["plan", "--goal=-0.15,-0.15"], "lies in an obstacle"),
    (["plan", "--goal", "0.2,4.2"], "inflation zone"),
    (["plan", "--weights", "w_foo=1"], "known keys: w_flow, w_up, w_ent"),
    (["plan", "--weights", "w_up=-1"], "w_up must be >= 0"),
    (["plan", "--weights", "w_up"], "KEY=VALUE"),
    (["plan", "--planner", "prmstar"], "invalid choice"),
    (["plan", "--mod", "/nonexistent/mod.npz"], "no such MoD file"),
    (["plan", "--map", "/nonexistent/site"], "'/nonexistent/site' does not exist"),
    (["plan", "--rerun", "/nonexistent/dir/out.rrd"], "cannot write"),
    (["costmap"], "--out"),
    (["plan", "--clip", str(OFFICE / "clip_loop_forward.npz"), "--mod", "none"],
     "give --mod or --clip, not both"),
    (["plan", "--checkpoint", "x.pt"], "--checkpoint is for --clip"),
    (["plan", "--clip", "/nonexistent/clip.npz"], "/nonexistent/clip.npz"),
])
def test_bad_input_is_one_line_and_exit_2(argv, needle, capsys):
    rc, out, err = run(argv, capsys)
    assert rc == 2
    assert needle in one_error_line(err)


def test_spawn_without_a_display_is_one_line(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    rc, _, err = run(["plan", "--spawn"], capsys)
    assert rc == 2 and "no display" in one_error_line(err)


def test_unreachable_goal(split_site, capsys):
    rc, _, err = run(["plan", "--map", str(split_site), "--start", "west", "--goal", "east"],
                     capsys)
    assert rc == 2 and "not connected" in one_error_line(err)


def test_bad_mod_files(bad_mods, capsys):
    rc, _, err = run(["plan", "--mod", str(bad_mods / "nan.npz")], capsys)
    assert rc == 2 and "NaN" in one_error_line(err)
    rc, _, err = run(["plan", "--mod", str(bad_mods / "small.npz")], capsys)
    assert rc == 2 and "does not cover" in one_error_line(err)


def test_map_that_does_not_parse(tmp_path, capsys):
    bad = tmp_path / "map.yaml"
    bad.write_text("image: [unterminated\nresolution: x\n")
    rc, _, err = run(["plan", "--map", str(bad), "--start", "1,1", "--goal", "2,2"], capsys)
    assert rc == 2 and str(bad) in one_error_line(err)
    missing = tmp_path / "other.yaml"
    missing.write_text("image: nowhere.pgm\nresolution: 0.3\norigin: [0, 0, 0]\nnegate: 0\n"
                       "occupied_thresh: 0.65\nfree_thresh: 0.1\n")
    rc, _, err = run(["plan", "--map", str(missing), "--start", "1,1", "--goal", "2,2"], capsys)
    assert rc == 2 and one_error_line(err)


def _subprocess(args):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "flowplan.cli", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)


def test_subprocess_ompl_run_is_clean():
    p = _subprocess(["plan", "--planner", "bitstar", "--time-budget", "0.3",
                     "--both-directions"])
    assert p.returncode == 0, p.stderr
    assert p.stderr == "" and "leaked" not in p.stdout
    assert "bitstar" in p.stdout


def test_subprocess_bad_input_has_no_traceback():
    p = _subprocess(["plan", "--planner", "rrtstar", "--start", "Nowhere"])
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert p.stderr.startswith("flowplan: error: unknown place 'Nowhere'")
