"""The bad-input table: every refusal of the two command lines and the Python API, in one place.

Each CLI case asserts what a user must get for a bad value: exit status 2, exactly one line on
stderr (``egomod: error: ...`` / ``flowplan: error: ...``) that names the offending value, no
traceback, and no output file left behind. ``docs/errors.md`` lists the same refusals.

Bad files are made once per module in a temporary folder (``{bad}`` in an argv below); ``{repo}``
is the repository root, so the table runs from any working directory.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from egomod import cli as egomod_cli
from flowplan import cli as flowplan_cli

REPO = Path(__file__).resolve().parents[1]
OFFICE = REPO / "maps" / "office"
STUDENTS = REPO / "data" / "ethucy" / "students003_train.txt"


# ---------------------------------------------------------------------- the bad files
def _mod_arrays() -> dict[str, np.ndarray]:
    with np.load(OFFICE / "mod.npz") as z:
        return {k: z[k].copy() for k in z.files}


def _valid_cell(arrays) -> tuple[int, int]:
    r, c = np.argwhere(arrays["valid"])[0]
    return int(r), int(c)


def _write_nav2(folder: Path, name: str, **overrides) -> Path:
    """A copy of the office's nav2 YAML (pointing at its PGM) with keys replaced."""
    keys = {"image": str(OFFICE / "map.pgm"), "resolution": "0.3", "origin": "[-0.3, -0.3, 0.0]",
            "negate": "0", "occupied_thresh": "0.65", "free_thresh": "0.1", "mode": "trinary"}
    keys.update(overrides)
    path = folder / name
    path.write_text("".join(f"{k}: {v}\n" for k, v in keys.items()))
    return path


@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("bad")
    (d / "text.npz").write_text("this is not a MoD\n")
    (d / "trunc.npz").write_bytes((OFFICE / "mod.npz").read_bytes()[:200])
    (d / "text.pt").write_text("not a checkpoint\n")
    # physically impossible MoDs, saved with the genuine header (what a buggy exporter does)
    for name, edit in {
        "entropy_high": lambda a, rc: a["entropy"].__setitem__(rc, 3.0),  # > log 8 = 2.079
        "entropy_neg": lambda a, rc: a["entropy"].__setitem__(rc, -0.5),
        "dir_huge": lambda a, rc: a["direction"].__setitem__(rc, a["direction"][rc] * 1e300),
        "valid_zero": lambda a, rc: a["flow"].__setitem__(rc, 0.0),
        "flow_neg": lambda a, rc: a["flow"].__setitem__(rc, -1.0),
    }.items():
        arrays = _mod_arrays()
        edit(arrays, _valid_cell(arrays))
        np.savez(d / f"{name}.npz", **arrays)
    from egomod.grid import GridSpec
    from egomod.mod import MapOfDynamics

    small = GridSpec(origin=(-0.3, -0.3), resolution=0.3, shape=(10, 10))
    MapOfDynamics.from_detections([0.5], [0.5], [0.0], grid=small).save(d / "small_grid.npz")
    shifted = GridSpec(origin=(-0.15, -0.3), resolution=0.3, shape=(32, 49))  # half a cell west
    MapOfDynamics.from_detections([1.0], [1.0], [0.0], grid=shifted).save(d / "shifted_mod.npz")
    # maps
    _write_nav2(d, "res_neg.yaml", resolution="-0.3")
    _write_nav2(d, "res_text.yaml", resolution="abc")
    _write_nav2(d, "mode_bad.yaml", mode="colour")
    _write_nav2(d, "thresh_bad.yaml", free_thresh="0.9")
    _write_nav2(d, "no_image.yaml", image=str(d / "missing.pgm"))
    (d / "huge.pgm").write_bytes(b"P5\n100000 100000\n255\n" + bytes(64))
    _write_nav2(d, "huge.yaml", image=str(d / "huge.pgm"))
    (d / "corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(40))
    _write_nav2(d, "corrupt.yaml", image=str(d / "corrupt.png"))
    (d / "not_yaml.yaml").write_text("resolution: [0.3\n")
    # a site whose places file defines a name twice
    dup = d / "dup_site"
    dup.mkdir()
    for f in ("map.yaml", "map.pgm"):
        shutil.copy(OFFICE / f, dup / f)
    (dup / "places.yaml").write_text("A: {x: 1.8, y: 5.0}\nB: {x: 12.2, y: 1.35}\n"
                                     "A: {x: 12.2, y: 5.0}\n")
    # trajectories
    (d / "traj_cols.txt").write_text("1 2 3\n")
    (d / "traj_far.txt").write_text("0\t1\t0\t0.0\t0.0\n10\t1\t0\t1e7\t0.0\n")
    (d / "traj_nan.txt").write_text("0\t1\t0\tnan\t0.0\n10\t1\t0\t1.0\t0.0\n")
    # a scene folder whose scene file repeats a key
    scenes = d / "dup_scenes"
    scenes.mkdir()
    text = (OFFICE / "scenes" / "office_base.yaml").read_text()
    (scenes / "office_twice.yaml").write_text(text + "\ndt_s: 0.02\n")
    # configs
    (d / "cfg_unknown.yaml").write_text("bogus_key: 1\n")
    (d / "cfg_list.yaml").write_text("- 1\n- 2\n")
    (d / "video.mp4").write_text("not a video\n")
    # external MoD files (egomod mod import): the shipped CLiFF example with one edit each
    cliff = (REPO / "data" / "examples" / "cliff_small.xml").read_text()
    first = "<P>0.75</P>"
    (d / "cliff_bad.xml").write_text(cliff.replace("</locations>", ""))
    (d / "cliff_negw.xml").write_text(cliff.replace(first, "<P>-0.75</P>", 1))
    (d / "cliff_notpd.xml").write_text(cliff.replace("<e_22>0.04</e_22>", "<e_22>-0.04</e_22>", 1))
    (d / "cliff_outside.xml").write_text(cliff.replace("<x_max>11.75</x_max>", "<x_max>40</x_max>")
                                         .replace("<x>11.75</x>", "<x>30.0</x>", 1))
    inten = (REPO / "data" / "examples" / "intensity_small.xml").read_text()
    (d / "intensity_shift.xml").write_text(inten.replace("<x_min>0.0</x_min>", "<x_min>0.2</x_min>")
                                           .replace("<x_max>12.0</x_max>", "<x_max>12.2</x_max>"))
    return d


# ---------------------------------------------------------------------- the table
# (id, program, argv, needle): the needle must appear in the single error line.
CASES = [
    # flowplan plan: places and points
    ("plan-unknown-start", "flowplan", ["plan", "--start", "Kitchen"], "'Kitchen'"),
    ("plan-unknown-goal", "flowplan", ["plan", "--goal", "Q9"], "'Q9'"),
    ("plan-half-number", "flowplan", ["plan", "--start", "1,abc"], "'1,abc'"),
    ("plan-three-numbers", "flowplan", ["plan", "--start", "1,2,3"], "'1,2,3'"),
    ("plan-nan-point", "flowplan", ["plan", "--start", "nan,1"], "'nan,1'"),
    ("plan-off-map", "flowplan", ["plan", "--start", "100,100"], "off the map"),
    ("plan-in-obstacle", "flowplan", ["plan", "--goal=-0.15,-0.15"], "lies in an obstacle"),
    ("plan-in-inflation", "flowplan", ["plan", "--goal", "0.2,4.2"], "inflation zone"),
    # flowplan plan: options
    ("plan-planner", "flowplan", ["plan", "--planner", "prmstar"], "'prmstar'"),
    ("plan-snap-huge", "flowplan", ["plan", "--snap-radius", "1e308"], "1e+308"),
    ("plan-snap-negative", "flowplan", ["plan", "--snap-radius", "-1"], "-1"),
    ("plan-snap-nan", "flowplan", ["plan", "--snap-radius", "nan"], "nan"),
    ("plan-time-budget-zero", "flowplan", ["plan", "--planner", "bitstar", "--time-budget", "0"],
     "--time-budget"),
    ("plan-time-budget-inf", "flowplan", ["plan", "--planner", "bitstar", "--time-budget", "inf"],
     "--time-budget"),
    ("plan-seed-zero", "flowplan", ["plan", "--planner", "bitstar", "--seed", "0"], "--seed"),
    ("plan-inflation-negative", "flowplan", ["plan", "--inflation-radius", "-1"],
     "--inflation-radius"),
    ("plan-inflation-huge", "flowplan", ["plan", "--inflation-radius", "1e308"],
     "--inflation-radius"),
    # flowplan plan: weights
    ("weights-unknown", "flowplan", ["plan", "--weights", "w_foo=1"], "w_foo"),
    ("weights-negative", "flowplan", ["plan", "--weights", "w_up=-1"], "w_up"),
    ("weights-no-value", "flowplan", ["plan", "--weights", "w_up"], "'w_up'"),
    ("weights-huge", "flowplan", ["plan", "--weights", "w_up=1e308"], "w_up"),
    ("weights-nan", "flowplan", ["plan", "--weights", "w_up=nan"], "w_up"),
    ("weights-text", "flowplan", ["plan", "--weights", "w_up=lots"], "lots"),
    # flowplan plan: MoD files
    ("mod-missing", "flowplan", ["plan", "--mod", "{bad}/none_here.npz"], "none_here.npz"),
    ("mod-text", "flowplan", ["plan", "--mod", "{bad}/text.npz"], "text.npz"),
    ("mod-truncated", "flowplan", ["plan", "--mod", "{bad}/trunc.npz"], "trunc.npz"),
    ("mod-entropy-high", "flowplan", ["plan", "--mod", "{bad}/entropy_high.npz"], "entropy"),
    ("mod-entropy-negative", "flowplan", ["plan", "--mod", "{bad}/entropy_neg.npz"], "entropy"),
    ("mod-direction-huge", "flowplan", ["plan", "--mod", "{bad}/dir_huge.npz"], "direction"),
    ("mod-valid-zero-flow", "flowplan", ["plan", "--mod", "{bad}/valid_zero.npz"], "valid"),
    ("mod-negative-flow", "flowplan", ["plan", "--mod", "{bad}/flow_neg.npz"], "flow"),
    ("mod-other-grid", "flowplan", ["plan", "--mod", "{bad}/small_grid.npz"], "small_grid.npz"),
    # flowplan plan: maps
    ("map-unknown-site", "flowplan", ["plan", "--map", "atlantis"], "'atlantis'"),
    ("map-missing-folder", "flowplan", ["plan", "--map", "/nonexistent/site"], "/nonexistent"),
    ("map-resolution-negative", "flowplan", ["plan", "--map", "{bad}/res_neg.yaml", "--mod",
                                             "none"], "resolution"),
    ("map-resolution-text", "flowplan", ["plan", "--map", "{bad}/res_text.yaml", "--mod", "none"],
     "'abc'"),
    ("map-mode", "flowplan", ["plan", "--map", "{bad}/mode_bad.yaml", "--mod", "none"],
     "'colour'"),
    ("map-thresholds", "flowplan", ["plan", "--map", "{bad}/thresh_bad.yaml", "--mod", "none"],
     "free_thresh"),
    ("map-image-missing", "flowplan", ["plan", "--map", "{bad}/no_image.yaml", "--mod", "none"],
     "missing.pgm"),
    ("map-pgm-huge-header", "flowplan", ["plan", "--map", "{bad}/huge.yaml", "--mod", "none"],
     "100000"),
    ("map-png-corrupt", "flowplan", ["plan", "--map", "{bad}/corrupt.yaml", "--mod", "none"],
     "corrupt.png"),
    ("map-not-yaml", "flowplan", ["plan", "--map", "{bad}/not_yaml.yaml", "--mod", "none"],
     "not_yaml.yaml"),
    # flowplan plan: clips and outputs
    ("clip-and-mod", "flowplan", ["plan", "--clip", "{repo}/maps/office/clip_loop_forward.npz",
                                  "--mod", "none"], "give --mod or --clip, not both"),
    ("checkpoint-without-clip", "flowplan", ["plan", "--checkpoint", "x.pt"], "--checkpoint"),
    ("clip-missing", "flowplan", ["plan", "--clip", "{bad}/none_here.npz"], "none_here.npz"),
    ("clip-text", "flowplan", ["plan", "--clip", "{bad}/text.npz"], "text.npz"),
    ("plan-rerun-no-folder", "flowplan", ["plan", "--rerun", "{bad}/no/dir/out.rrd"],
     "out.rrd"),
    ("plan-plot-no-folder", "flowplan", ["plan", "--plot", "{bad}/no/dir/out.png"], "out.png"),
    # flowplan places / costmap
    ("places-unknown-site", "flowplan", ["places", "--map", "atlantis"], "'atlantis'"),
    ("places-duplicate-name", "flowplan", ["places", "--map", "{bad}/dup_site"], "'A'"),
    ("plan-duplicate-name", "flowplan", ["plan", "--map", "{bad}/dup_site", "--mod", "none"],
     "'A'"),
    ("costmap-no-output", "flowplan", ["costmap"], "--out"),
    ("costmap-out-no-folder", "flowplan", ["costmap", "--out", "{bad}/no/dir/c.npz"], "c.npz"),
    # egomod mod build / info
    ("build-missing", "egomod", ["mod", "build", "--trajectories", "{bad}/none.txt", "--out",
                                 "{out}/m.npz"], "none.txt"),
    ("build-columns", "egomod", ["mod", "build", "--trajectories", "{bad}/traj_cols.txt",
                                 "--out", "{out}/m.npz"], "traj_cols.txt:1"),
    ("build-nan", "egomod", ["mod", "build", "--trajectories", "{bad}/traj_nan.txt", "--out",
                             "{out}/m.npz"], "nan"),
    ("build-far-point", "egomod", ["mod", "build", "--trajectories", "{bad}/traj_far.txt",
                                   "--out", "{out}/m.npz"], "cells"),
    ("build-resolution-tiny", "egomod", ["mod", "build", "--trajectories", str(STUDENTS),
                                         "--resolution", "0.0001", "--out", "{out}/m.npz"],
     "cells"),
    ("build-resolution-zero", "egomod", ["mod", "build", "--trajectories", str(STUDENTS),
                                         "--resolution", "0", "--out", "{out}/m.npz"], "'0'"),
    ("build-bins", "egomod", ["mod", "build", "--trajectories", str(STUDENTS), "--bins", "1",
                              "--out", "{out}/m.npz"], "got 1"),
    ("build-bins-many", "egomod", ["mod", "build", "--trajectories", str(STUDENTS), "--bins",
                                   "100000", "--out", "{out}/m.npz"], "100000"),
    ("build-margin", "egomod", ["mod", "build", "--trajectories", str(STUDENTS), "--margin",
                                "-1", "--out", "{out}/m.npz"], "-1"),
    ("build-frame-rate", "egomod", ["mod", "build", "--trajectories", str(STUDENTS),
                                    "--frame-rate", "-25", "--out", "{out}/m.npz"], "'-25'"),
    ("build-map-missing", "egomod", ["mod", "build", "--trajectories", str(STUDENTS), "--map",
                                     "{bad}/none.yaml", "--out", "{out}/m.npz"], "none.yaml"),
    ("build-out-no-folder", "egomod", ["mod", "build", "--trajectories", str(STUDENTS),
                                       "--out", "{out}/no/dir/m.npz"], "m.npz"),
    ("info-missing", "egomod", ["mod", "info", "{bad}/none.npz"], "none.npz"),
    ("info-text", "egomod", ["mod", "info", "{bad}/text.npz"], "text.npz"),
    ("info-truncated", "egomod", ["mod", "info", "{bad}/trunc.npz"], "trunc.npz"),
    ("info-entropy-high", "egomod", ["mod", "info", "{bad}/entropy_high.npz"], "entropy"),
    # egomod simulate
    ("simulate-unknown-site", "egomod", ["simulate", "--site", "atlantis", "--out",
                                         "{out}/ds"], "'atlantis'"),
    ("simulate-workers", "egomod", ["simulate", "--site", "office", "--workers", "0", "--out",
                                    "{out}/ds"], "--workers"),
    ("simulate-family", "egomod", ["simulate", "--site", "office", "--family", "0", "--out",
                                   "{out}/ds"], "--family"),
    ("simulate-unknown-scene", "egomod", ["simulate", "--site", "office", "--scenes", "nope",
                                          "--out", "{out}/ds"], "'nope'"),
    ("simulate-config-key", "egomod", ["simulate", "--config", "{bad}/cfg_unknown.yaml",
                                       "--out", "{out}/ds"], "bogus_key"),
    ("simulate-config-list", "egomod", ["simulate", "--config", "{bad}/cfg_list.yaml", "--out",
                                        "{out}/ds"], "cfg_list.yaml"),
    ("simulate-stride", "egomod", ["simulate", "--site", "office", "--clip-stride", "-1",
                                   "--out", "{out}/ds"], "'-1'"),
    ("simulate-scenes-dir-missing", "egomod", ["simulate", "--site", "office", "--scenes-dir",
                                               "{bad}/no_scenes", "--out", "{out}/ds"],
     "no_scenes"),
    ("simulate-scene-duplicate-key", "egomod", ["simulate", "--site", "office", "--scenes-dir",
                                                "{bad}/dup_scenes", "--out", "{out}/ds"],
     "'dt_s' is given twice"),
    ("simulate-into-a-file", "egomod", ["simulate", "--site", "office", "--out",
                                        "{bad}/text.npz"], "text.npz"),
    # egomod train
    ("train-no-data", "egomod", ["train", "--data", "{bad}/no_data", "--out", "{out}/run"],
     "no_data"),
    ("train-encoder", "egomod", ["train", "--data", "{bad}", "--out", "{out}/run", "--encoder",
                                 "sonar"], "sonar"),
    ("train-model-dir-without-vjepa2", "egomod", ["train", "--data", "{bad}", "--out",
                                                  "{out}/run", "--encoder-model-dir", "{bad}"],
     "--encoder-model-dir"),
    ("train-vjepa2-no-dir", "egomod", ["train", "--data", "{bad}", "--out", "{out}/run",
                                       "--encoder", "vjepa2"], "--encoder-model-dir"),
    ("train-preset", "egomod", ["train", "--data", "{bad}", "--out", "{out}/run", "--preset",
                                "gpu"], "'gpu'"),
    ("train-config-key", "egomod", ["train", "--data", "{bad}", "--out", "{out}/run",
                                    "--config", "{bad}/cfg_unknown.yaml"], "bogus_key"),
    ("train-lr", "egomod", ["train", "--data", "{bad}", "--out", "{out}/run", "--lr", "0"],
     "'0'"),
    # egomod predict
    ("predict-no-checkpoint", "egomod", ["predict", "--checkpoint", "{bad}/none.pt", "--clip",
                                         "{repo}/maps/office/clip_loop_forward.npz", "--out",
                                         "{out}/m.npz"], "none.pt"),
    ("predict-text-checkpoint", "egomod", ["predict", "--checkpoint", "{bad}/text.pt", "--clip",
                                           "{repo}/maps/office/clip_loop_forward.npz", "--out",
                                           "{out}/m.npz"], "text.pt"),
    ("predict-pose-count", "egomod", ["predict", "--checkpoint",
                                      "{repo}/maps/office/egomod_world_10s.pt", "--clip",
                                      "{repo}/maps/office/clip_loop_forward.npz", "--pose", "1,2",
                                      "--out", "{out}/m.npz"], "--pose"),
    ("predict-pose-text", "egomod", ["predict", "--checkpoint",
                                     "{repo}/maps/office/egomod_world_10s.pt", "--clip",
                                     "{repo}/maps/office/clip_loop_forward.npz", "--pose",
                                     "1,2,0,0,0,0,one", "--out", "{out}/m.npz"], "--pose"),
    ("predict-pose-off-site", "egomod", ["predict", "--checkpoint",
                                         "{repo}/maps/office/egomod_world_10s.pt", "--clip",
                                         "{repo}/maps/office/clip_loop_forward.npz", "--pose",
                                         "500,500,0,0,0,0,1", "--out", "{out}/m.npz"], "500"),
    ("predict-clip-missing", "egomod", ["predict", "--checkpoint",
                                        "{repo}/maps/office/egomod_world_10s.pt", "--clip",
                                        "{bad}/none.npz", "--out", "{out}/m.npz"], "none.npz"),
    ("predict-video-junk", "egomod", ["predict", "--checkpoint",
                                      "{repo}/maps/office/egomod_world_10s.pt", "--video",
                                      "{bad}/video.mp4", "--pose", "6,1.35,0,0,0,0,1", "--out",
                                      "{out}/m.npz"], "video.mp4"),
    # egomod evaluate
    ("evaluate-checkpoint-spec", "egomod", ["evaluate", "--data", "{bad}", "--checkpoint",
                                            "ten=x.pt", "--out", "{out}/ev"], "'ten=x.pt'"),
    ("evaluate-no-data", "egomod", ["evaluate", "--data", "{bad}/no_data", "--checkpoint",
                                    "10={bad}/none.pt", "--out", "{out}/ev"], "no_data"),
    # egomod cameras / scenes
    ("cameras-short", "egomod", ["cameras", "--site", "hospital", "--duration", "0.05"],
     "0.05"),
    ("cameras-unknown-site", "egomod", ["cameras", "--site", "atlantis"], "'atlantis'"),
    ("cameras-unknown-scene", "egomod", ["cameras", "--site", "hospital", "--scene", "nope",
                                         "--duration", "5"], "nope"),
    ("scenes-unknown-site", "egomod", ["scenes", "generate", "--site", "atlantis", "--count",
                                       "3", "--out", "{out}/sc"], "'atlantis'"),
    ("scenes-count", "egomod", ["scenes", "generate", "--site", "office", "--count", "0",
                                "--out", "{out}/sc"], "0"),
    # flowplan drive (closed loop): refused before anything is simulated
    ("drive-unknown-scene", "flowplan", ["drive", "--scene", "office_rush"], "'office_rush'"),
    ("drive-unknown-place", "flowplan", ["drive", "--scene", "office_dense", "--goal", "Q9"],
     "'Q9'"),
    ("drive-goal-in-wall", "flowplan", ["drive", "--scene", "office_dense", "--goal=7,2.85"],
     "(7, 2.85)"),
    ("drive-mod-other-grid", "flowplan", ["drive", "--scene", "office_dense", "--mod-source",
                                          "mean", "--mean-mod",
                                          "{repo}/maps/hospital/mod_mean.npz"], "mod_mean.npz"),
    ("drive-unknown-source", "flowplan", ["drive", "--scene", "office_dense", "--mod-source",
                                          "oracle"], "'oracle'"),
    ("drive-max-time", "flowplan", ["drive", "--scene", "office_dense", "--max-time", "0"],
     "--max-time"),
    ("drive-replan", "flowplan", ["drive", "--scene", "office_dense", "--replan", "nan"],
     "--replan"),
    ("drive-weight-key", "flowplan", ["drive", "--scene", "office_dense", "--weights",
                                      "w_flw=2"], "'w_flw'"),
    ("drive-weight-value", "flowplan", ["drive", "--scene", "office_dense", "--weights",
                                        "w_flow=abc"], "'abc'"),
    # egomod mod import (external MoD files)
    *[(f"import-{name}", "egomod", ["mod", "import", "--cliff", f"{{bad}}/cliff_{name}.xml",
                                    "--map", "{repo}/data/examples/loop_map.yaml",
                                    "--resolution", "0.5", "--out", "{out}/m.npz"], needle)
      for name, needle in (("bad", "not well-formed XML"), ("negw", "weight P = -0.75 < 0"),
                           ("notpd", "not positive definite"),
                           ("outside", "at (30, 0.25) m is outside the map"))],
    ("import-no-file", "egomod", ["mod", "import", "--cliff", "{bad}/none.xml", "--map",
                                  "{repo}/data/examples/loop_map.yaml", "--resolution", "0.5",
                                  "--out", "{out}/m.npz"], "no such CLiFF-map file"),
    ("import-intensity-offset", "egomod",
     ["mod", "import", "--cliff", "{repo}/data/examples/cliff_small.xml", "--intensity",
      "{bad}/intensity_shift.xml", "--map", "{repo}/data/examples/loop_map.yaml",
      "--resolution", "0.5", "--out", "{out}/m.npz"], "offset by (+0.2, +0) m"),
    ("import-resolution", "egomod",
     ["mod", "import", "--cliff", "{repo}/data/examples/cliff_small.xml", "--map",
      "{repo}/data/examples/loop_map.yaml", "--resolution", "0.25", "--out", "{out}/m.npz"],
     "0.25"),
    ("plan-resolution", "flowplan", ["plan", "--plan-resolution", "0.45"], "0.45"),
    ("plan-confidence", "flowplan", ["plan", "--weights", "confidence=sharp"], "'sharp'"),
    ("plan-resultant-ramp", "flowplan", ["plan", "--weights", "resultant_zero=0.9"],
     "resultant_zero=0.9"),
    ("plan-mixture-without", "flowplan", ["plan", "--weights", "upstream=mixture"], "mixture"),
    ("plan-mod-misaligned", "flowplan", ["plan", "--mod", "{bad}/shifted_mod.npz"],
     "offset by"),
]


def _run(program: str, argv: list[str]) -> int:
    main = egomod_cli.main if program == "egomod" else flowplan_cli.main
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's usage errors leave through SystemExit
        return int(exc.code)


@pytest.mark.parametrize("case_id, program, argv, needle", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_naming_the_value(case_id, program, argv, needle, bad, tmp_path,
                                                capsys):
    out = tmp_path / "out"
    out.mkdir()
    argv = [a.format(bad=bad, repo=REPO, out=out) for a in argv]
    rc = _run(program, argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert "Traceback" not in err
    assert len(lines) == 1, err
    # "egomod: error: ..." or, for argparse's usage errors, "egomod train: error: ..."
    prog, sep, _ = lines[0].partition(": error: ")
    assert sep and prog.split()[0] == program, lines[0]
    needles = needle if isinstance(needle, tuple) else (needle,)
    assert any(n in lines[0] for n in needles), lines[0]
    left = [p for p in out.rglob("*") if p.is_file() and p.name != ".lock"]
    assert not left, left  # nothing written, not even half


def test_the_table_is_large_enough():
    # the issue asks for >= 60 cases over every sub-command
    assert len(CASES) >= 60
    assert len({c[0] for c in CASES}) == len(CASES)
    commands = {(c[1], c[2][0]) for c in CASES}
    for cmd in [("flowplan", "plan"), ("flowplan", "places"), ("flowplan", "costmap"),
                ("egomod", "mod"), ("egomod", "simulate"), ("egomod", "train"),
                ("egomod", "predict"), ("egomod", "evaluate"), ("egomod", "cameras")]:
        assert cmd in commands, cmd


# ---------------------------------------------------------------------- the Python API
def _mod_with(**changes):
    from egomod.mod import MapOfDynamics

    good = MapOfDynamics.load(OFFICE / "mod.npz")
    arrays = {k: getattr(good, k).copy() for k in ("flow", "direction", "entropy", "valid")}
    r, c = np.argwhere(arrays["valid"])[0]
    for name, value in changes.items():
        arrays[name][r, c] = value
    return MapOfDynamics(grid=good.grid, bins=good.bins, **arrays)


def _api_cases():
    from egomod.config import from_mapping
    from egomod.encoders import make_encoder
    from egomod.grid import GridSpec
    from egomod.maps import OccupancyMap
    from egomod.mod import MapOfDynamics, read_trajectories
    from egomod.predict import Predictor
    from egomod.sim.dataset import DatasetConfig
    from flowplan.costmap import Costmap, CostWeights
    from flowplan.planning import plan

    def office():
        return Costmap.from_map("office", mod=None)

    return [
        ("grid-resolution", lambda b: GridSpec(origin=(0.0, 0.0), resolution=0.0, shape=(2, 2)),
         "resolution"),
        ("grid-budget", lambda b: GridSpec.from_bounds(0.0, 0.0, 1e7, 1e7, 0.01), "cells"),
        ("mod-entropy", lambda b: _mod_with(entropy=5.0), "entropy"),
        ("mod-direction", lambda b: _mod_with(direction=(3.0, 4.0)), "direction"),
        ("mod-valid-flow", lambda b: _mod_with(flow=0.0), "valid"),
        ("weights-negative", lambda b: CostWeights(w_up=-1.0), "w_up"),
        ("weights-huge", lambda b: CostWeights(w_up=1e308), "w_up"),
        ("costmap-site", lambda b: Costmap.from_map("atlantis"), "'atlantis'"),
        ("plan-planner", lambda b: plan(office(), "A", "B", "dijkstra9"), "'dijkstra9'"),
        ("plan-place", lambda b: plan(office(), "Kitchen", "B"), "'Kitchen'"),
        ("map-huge-header", lambda b: OccupancyMap.load(b / "huge.yaml"), "100000"),
        ("trajectories", lambda b: read_trajectories(b / "traj_cols.txt"), "traj_cols.txt"),
        ("checkpoint-text", lambda b: Predictor.from_checkpoint(b / "text.pt"), "text.pt"),
        ("encoder-name", lambda b: make_encoder("sonar"), "'sonar'"),
        ("histogram-bins", lambda b: MapOfDynamics.from_detections(
            [1.0], [1.0], [0.0], grid=GridSpec.from_bounds(0.0, 0.0, 1200.0, 1200.0, 0.3),
            bins=360), "360 bins"),
        ("dataset-config", lambda b: from_mapping(DatasetConfig, {"bogus": 1}, where="cfg"),
         "bogus"),
    ]


API_IDS = ["grid-resolution", "grid-budget", "mod-entropy", "mod-direction", "mod-valid-flow",
           "weights-negative", "weights-huge", "costmap-site", "plan-planner", "plan-place",
           "map-huge-header", "trajectories", "checkpoint-text", "encoder-name",
           "histogram-bins", "dataset-config"]


@pytest.mark.parametrize("case_id", API_IDS)
def test_api_refuses_with_the_package_error(case_id, bad):
    from egomod.errors import EgoModError
    from flowplan.errors import FlowPlanError

    cases = {c[0]: c for c in _api_cases()}
    assert sorted(cases) == sorted(API_IDS)
    _, call, needle = cases[case_id]
    with pytest.raises((EgoModError, FlowPlanError)) as info:
        call(bad)
    msg = str(info.value)
    assert "\n" not in msg.strip() and needle in msg, msg
