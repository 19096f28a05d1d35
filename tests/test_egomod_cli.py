import subprocess
import sys
from pathlib import Path

import pytest

from egomod.cli import main
from egomod.mod import MapOfDynamics

STUDENTS = Path(__file__).resolve().parents[1] / "data" / "ethucy" / "students003_train.txt"


def test_mod_build_end_to_end(tmp_path, capsys):
    out = tmp_path / "mod.npz"
    png = tmp_path / "mod.png"
    rc = main(["mod", "build", "--trajectories", str(STUDENTS), "--resolution", "0.5",
               "--out", str(out), "--plot", str(png)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "14099 kept" in text and "static 1178" in text and "364 tracks" in text
    mod = MapOfDynamics.load(out)
    assert mod.grid.resolution == 0.5
    assert mod.flow.sum() == 14099
    # origin snapped to a multiple of the resolution, below the data minus the margin
    assert all(abs(o / 0.5 - round(o / 0.5)) < 1e-9 for o in mod.grid.origin)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["mod", "info", str(out)]) == 0
    assert "valid cells" in capsys.readouterr().out


def test_mod_build_with_bounds_drops_outside(tmp_path, capsys):
    out = tmp_path / "m.npz"
    assert main(["mod", "build", "--trajectories", str(STUDENTS), "--bounds", "0", "0", "5", "5",
                 "--out", str(out)]) == 0
    mod = MapOfDynamics.load(out)
    assert mod.metadata["n_dropped_offgrid"] > 0
    assert mod.flow.sum() + mod.metadata["n_dropped_offgrid"] == 14099


@pytest.mark.parametrize("args, word", [
    (["--trajectories", "missing.txt"], "no such trajectory file"),
    (["--trajectories", str(STUDENTS), "--resolution", "0"], "--resolution"),
    (["--trajectories", str(STUDENTS), "--bins", "1"], "bins must be an integer >= 2, got 1"),
    (["--trajectories", str(STUDENTS), "--min-displacement", "-1"], "min_displacement"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, word):
    # argparse-level errors exit through SystemExit, package errors return the code
    try:
        rc = main(["mod", "build", *args, "--out", str(tmp_path / "x.npz")])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert word in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.npz").exists()


def test_cli_subprocess_has_no_traceback(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3\n")
    r = subprocess.run([sys.executable, "-m", "egomod.cli", "mod", "build", "--trajectories",
                        str(bad), "--out", str(tmp_path / "o.npz")], capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert r.stderr.strip() == f"egomod: error: {bad}:1: expected 4 columns (frame id x y) or 5 " \
                               f"(frame id label x y), got 3"


def test_simulate_cli_tiny_and_resume_message(tmp_path, capsys):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text("site: office\nclips_per_scene: 2\nclip_stride_s: 1.0\nhorizons_s: [3, 4]\n"
                   "warmup_s: 1.0\ncamera: {width_px: 16, height_px: 16}\n")
    out = tmp_path / "ds"
    args = ["simulate", "--config", str(cfg), "--scenes", "office_base", "office_fast",
            "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "4 samples over 2 scenes" in text and "the paper's held-out scene" in text
    assert "flow std" in text and "office_fast" in text
    assert "split by scene: 1 train, 0 val, 1 test" in text
    # a family drawn from the office's flow template, simulated in one command
    fam = tmp_path / "fam"
    assert main(["simulate", "--config", str(cfg), "--family", "3", "--seed", "4",
                 "--out", str(fam)]) == 0
    text = capsys.readouterr().out
    assert "6 samples over 3 scenes" in text and "1 train, 1 val, 1 test" in text
    assert len(list((fam / "scenes").glob("office_s4_*.yaml"))) == 3
    assert main(["simulate", "--config", str(cfg), "--family", "0", "--out",
                 str(tmp_path / "f0")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--family must be >= 1" in err[0]
    assert main(["simulate", "--config", str(cfg), "--scenes-dir", str(tmp_path / "none"),
                 "--out", str(tmp_path / "f1")]) == 2
    assert "no such scenes folder" in capsys.readouterr().err
    # unknown key in the config: one line, exit 2
    cfg.write_text("site: office\nfps: 3\n")
    assert main(["simulate", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "unknown key(s) ['fps']" in capsys.readouterr().err
    # a non-empty folder without a manifest
    assert main(["simulate", "--site", "office", "--out", str(tmp_path)]) == 2
    assert "no manifest.json" in capsys.readouterr().err


def test_simulate_preview_writes_a_readable_rrd(tmp_path, capsys):
    from rerun.chunk import RrdReader

    out = tmp_path / "ep.rrd"
    assert main(["simulate", "--preview", "--site", "office", "--duration", "2",
                 "--out", str(out)]) == 0
    assert "11 frames" in capsys.readouterr().out
    entities = {str(c.entity_path) for c in RrdReader(str(out)).stream().to_chunks()}
    assert {"/world/map/occupancy", "/world/agents", "/world/robot", "/camera/rgb"} <= entities


def test_cameras_cli(tmp_path, capsys):
    out = tmp_path / "scores.json"
    # 30 s: 10 s gave 30 camera detections, below camera_experiment's minimum of 50
    assert main(["cameras", "--site", "hospital", "--scene", "h12_night_shift", "--duration",
                 "30", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Bhattacharyya" in text and "angular sim" in text
    import json

    scores = json.loads(out.read_text())
    assert scores["scene"] == "h12_night_shift" and 0 <= scores["flow_js"] <= 1
    assert main(["cameras", "--site", "hospital", "--scene", "nope"]) == 2
    assert "unknown scene 'nope'" in capsys.readouterr().err


@pytest.mark.parametrize("args, word", [
    (["--encoder-model-dir", "weights"], "--encoder-model-dir is for --encoder vjepa2"),
    (["--encoder", "vjepa2"], "needs --encoder-model-dir DIR"),
])
def test_train_encoder_options_are_one_line(tmp_path, capsys, args, word):
    data = tmp_path / "data"
    data.mkdir()
    rc = main(["train", "--data", str(data), "--out", str(tmp_path / "run"), *args])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0]


def test_vjepa2_without_transformers_names_the_extra(monkeypatch):
    from egomod.encoders.vjepa2 import _vjepa2_model_class
    from egomod.errors import ConfigError

    monkeypatch.setitem(sys.modules, "transformers", None)  # import fails as if absent
    with pytest.raises(ConfigError, match=r'pip install -e "\.\[vjepa2\]"'):
        _vjepa2_model_class()


class _Stop(Exception):
    """Raised by :func:`_capture`'s stand-in once it holds the config the command built."""


def _capture(monkeypatch, module, name: str, position: int) -> dict:
    """Replace ``module.name`` by a stand-in that records its positional argument
    ``position`` (the config) in the returned dict and stops the command."""
    seen = {}

    def stand_in(*args, **kw):
        seen["config"] = args[position]
        raise _Stop

    monkeypatch.setattr(module, name, stand_in)
    return seen


@pytest.mark.parametrize("extra, clips, stride", [
    (["--family", "3"], 60, 3.0),  # a family's defaults, though the file names no family
    (["--scenes", "office_base"], 185, 1.5),  # the site's own scenes
    (["--family", "3", "--clips-per-scene", "7"], 7, 3.0),
])
def test_simulate_config_file_leaves_family_defaults_to_the_command_line(
        tmp_path, monkeypatch, extra, clips, stride):
    """A --config YAML that does not set the clip spacing must not freeze the non-family
    defaults (185 clips 1.5 s apart) before --family is applied."""
    import egomod.sim.dataset as dataset

    seen = _capture(monkeypatch, dataset, "generate", 0)
    cfg = tmp_path / "cam.yaml"
    cfg.write_text("site: office\ncamera: {width_px: 32, height_px: 32}\n")
    with pytest.raises(_Stop):
        main(["simulate", "--config", str(cfg), *extra, "--out", str(tmp_path / "o")])
    c = seen["config"]
    assert (c.clips_per_scene, c.clip_stride_s) == (clips, stride)
    assert c.camera == {"width_px": 32, "height_px": 32}


def test_train_config_file_leaves_preset_defaults_to_the_command_line(tmp_path, monkeypatch):
    """`--preset world` with a --config YAML that sets no encoder trains on the world
    preset's encoder (detections), not the cpu preset's (flowstats) frozen in from the file."""
    import egomod.train as train_mod

    seen = _capture(monkeypatch, train_mod, "train", 2)
    cfg = tmp_path / "t.yaml"
    cfg.write_text("batch_size: 4\n")
    with pytest.raises(_Stop):
        main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "run"), "--config",
              str(cfg), "--preset", "world"])
    c = seen["config"]
    assert c.encoder == {"name": "detections"} and c.patch_dropout == 0.0
    assert (c.epochs, c.lr, c.batch_size) == (20, 1e-3, 4)
    # a key the file does set still wins over the preset's default
    cfg.write_text("epochs: 2\nencoder: {name: flowstats}\n")
    with pytest.raises(_Stop):
        main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "run"), "--config",
              str(cfg), "--preset", "world"])
    assert seen["config"].epochs == 2 and seen["config"].encoder == {"name": "flowstats"}


def test_train_scene_components_joins_the_config_files_model_keys(tmp_path, monkeypatch):
    import egomod.train as train_mod

    seen = _capture(monkeypatch, train_mod, "train", 2)
    cfg = tmp_path / "t.yaml"
    cfg.write_text("model: {dropout: 0.0}\n")
    with pytest.raises(_Stop):
        main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "run"), "--config",
              str(cfg), "--preset", "world", "--scene-components", "4"])
    assert seen["config"].model == {"dropout": 0.0, "scene_components": 4}
