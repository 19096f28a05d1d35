"""`egomod evaluate` end to end on a tiny dataset and two tiny checkpoints."""

import csv
import json
import math

import pytest
import torch

from egomod.cli import main
from egomod.sim.dataset import DatasetConfig, generate
from egomod.train import TrainConfig, train


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("eval")
    data = root / "office"
    generate(DatasetConfig(site="office", scenes=("office_base", "office_sparse", "office_fast"),
                           clips_per_scene=6, clip_stride_s=1.0, horizons_s=(3.0, 5.0),
                           warmup_s=2.0, camera={"width_px": 32, "height_px": 32}),
             data, progress=False)
    cks = {}
    for h in (3.0, 5.0):
        run = root / f"h{h:g}"
        train(data, run, TrainConfig(horizon_s=h, epochs=1, batch_size=4, lr=1e-3),
              progress=False)
        cks[h] = run / "best.pt"
    return data, cks


def test_evaluate_writes_both_tables(tiny, tmp_path, capsys):
    data, cks = tiny
    out = tmp_path / "results"
    assert main(["evaluate", "--data", str(data), "--checkpoint", f"3={cks[3.0]}",
                 "--checkpoint", f"5={cks[5.0]}", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Table I" in text and "Table II" in text
    rows = list(csv.DictReader((out / "table1.csv").open()))
    assert len(rows) == 2 * 2 * 3  # horizons x scopes x methods
    assert {r["scenes"] for r in rows} == {"1"}  # three scenes: one held out
    assert {r["method"] for r in rows} == {"Mean-MoD", "Local-StefMap", "EgoMoD (ours)"}
    j = json.loads((out / "table1.json").read_text())
    assert j["git_sha"] and j["test_scene"]
    by = {(r["horizon"], r["scope"], r["method"]): r for r in j["rows"]}
    # Local-StefMap predicts nothing outside its view: no global ECR ("–"), a local one exists
    assert by[("3 s", "Global", "Local-StefMap")]["ecr"] is None
    assert by[("3 s", "Local", "Local-StefMap")]["ecr"] is not None
    for r in j["rows"]:
        assert 0 <= r["flow_mse"] and -1 <= r["flow_ssim"] <= 1
    md = (out / "table1.md").read_text()
    assert "Command: `egomod evaluate" in md and "| – |" in md
    t2 = json.loads((out / "table2.json").read_text())["rows"]
    assert [r["ablation"] for r in t2] == ["baseline", "vision: no_motion", "vision: motion",
                                           "vision: other scene", "vision: static",
                                           "vision: OOD", "pose: random", "pose: initial"]
    assert all(math.isfinite(r["flow_mae"]) for r in t2)
    base = t2[0]
    for r in t2[1:]:  # the change from the baseline is the difference of the two rows
        assert r["flow_mse_delta"] == pytest.approx(r["flow_mse"] - base["flow_mse"])
    assert base["flow_mse_delta"] == 0.0
    assert (out / "qualitative.png").read_bytes()[:4] == b"\x89PNG"
    assert "held-out test scene" in (out / "ood_statistics.md").read_text()


def test_evaluate_rejects_mismatched_checkpoints(tiny, tmp_path, capsys):
    data, cks = tiny
    assert main(["evaluate", "--data", str(data), "--checkpoint", f"5={cks[3.0]}",
                 "--out", str(tmp_path / "o")]) == 2
    assert "trained for 3.0 s, not 5 s" in capsys.readouterr().err
    assert main(["evaluate", "--data", str(data), "--checkpoint", "ten=x.pt",
                 "--out", str(tmp_path / "o")]) == 2
    assert "HORIZON=PATH" in capsys.readouterr().err


def test_evaluate_a_world_model_drops_the_frame_ablations(tiny, tmp_path, capsys):
    data, _ = tiny
    run = tmp_path / "world"
    train(data, run, TrainConfig(horizon_s=3.0, preset="world", epochs=1, batch_size=4),
          progress=False)
    out = tmp_path / "results"
    assert main(["evaluate", "--data", str(data), "--checkpoint", f"3={run / 'best.pt'}",
                 "--out", str(out), "--no-plot"]) == 0
    t2 = json.loads((out / "table2.json").read_text())["rows"]
    # a world encoder reads no frames: no static / OOD clip; "no_motion" = no detections
    assert [r["ablation"] for r in t2] == ["baseline", "vision: no_motion", "vision: motion",
                                           "vision: other scene", "pose: random",
                                           "pose: initial"]
    t1 = list(csv.DictReader((out / "table1.csv").open()))
    ego = [r for r in t1 if r["method"] == "EgoMoD (ours)"]
    assert len(ego) == 2 and all(0 <= float(r["dir_acc_all"]) <= 1 for r in ego)
