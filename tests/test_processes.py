"""Processes and output folders: worker lifetime, locks, site hashes, run overwrite, temp files.

Issue 14's "processes" cases: ``simulate --workers N`` killed leaves no worker; a dataset or a
run never mixes two sites; two writers of one folder are refused; a finished run is not
overwritten silently; killed writes leave no temporary file for good; a write error names the
destination, not the temporary file.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from egomod.errors import (
    CheckpointError,
    DatasetError,
    EgoModError,
    InvalidArgumentError,
    LockedError,
    WriteError,
)
from egomod.io import LOCK_FILE, atomic_write, exclusive_lock, remove_stale_temps
from egomod.paths import resolve_site, site_hash
from egomod.sim.dataset import MANIFEST, Dataset, DatasetConfig, generate

REPO = Path(__file__).resolve().parent.parent
TINY = dict(site="office", scenes=("office_base",), clips_per_scene=2, clip_stride_s=1.0,
            horizons_s=(3.0, 5.0), warmup_s=2.0, camera={"width_px": 16, "height_px": 16})
TINY_YAML = "horizons_s: [3.0, 5.0]\nwarmup_s: 2.0\ncamera: {width_px: 16, height_px: 16}\n"
TRAIN = dict(horizon_s=3.0, epochs=1, batch_size=4, lr=0.01)


def _env():
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}


def _egomod(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "egomod.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, env=_env(), timeout=120)


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


# ---------------------------------------------------------------------- atomic writes
def test_a_write_error_names_the_destination_not_the_temp_file(tmp_path):
    dest = tmp_path / "no" / "such" / "out.npz"
    with pytest.raises(WriteError) as info, atomic_write(dest) as fh:
        fh.write(b"x")
    err = info.value
    assert str(err) == (f"cannot write {dest}: No such file or directory (folder {dest.parent} "
                        "does not exist)")
    assert err.filename == str(dest) and err.errno == 2
    assert isinstance(err, OSError) and isinstance(err, EgoModError)
    (tmp_path / "d").mkdir()  # the destination is a folder: the rename fails
    with pytest.raises(WriteError, match=r"^cannot write .*/d: Is a directory$"), \
            atomic_write(tmp_path / "d") as fh:
        fh.write(b"x")
    assert [p.name for p in tmp_path.iterdir()] == ["d"]  # no temporary file left
    # an OS error of the body that names its own file is passed on untouched
    with pytest.raises(FileNotFoundError) as info, atomic_write(tmp_path / "f") as fh:
        open(tmp_path / "missing.txt")
    assert not isinstance(info.value, WriteError)
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


def test_the_cli_prints_the_destination_in_one_line(tmp_path):
    traj = tmp_path / "t.csv"
    traj.write_text("t,id,x,y\n0,1,0.0,0.0\n0.4,1,0.5,0.0\n0.8,1,1.0,0.0\n")
    dest = tmp_path / "nope" / "mod.npz"
    r = _egomod("mod", "build", "--trajectories", traj, "--out", dest)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines == [f"egomod: error: cannot write {dest}: No such file or directory (folder "
                     f"{dest.parent} does not exist)"]


def test_stale_temp_files_of_killed_writers_go_on_the_next_write(tmp_path):
    dead, live = _dead_pid(), os.getpid()
    stale = tmp_path / f".f.txt.{dead}.abcd1234.tmp"
    busy = tmp_path / f".f.txt.{live}.efgh5678.tmp"  # a concurrent writer: kept
    old = tmp_path / ".f.txt.zyxw9876.tmp"  # pid-less (older egomod), a day old: stale
    young = tmp_path / ".f.txt.qrst5432.tmp"  # pid-less and recent: kept
    other = tmp_path / f".g.txt.{dead}.abcd1234.tmp"  # another destination's: kept
    for p in (stale, busy, old, young, other):
        p.write_text("partial")
    day_ago = time.time() - 25 * 3600
    os.utime(old, (day_ago, day_ago))
    with atomic_write(tmp_path / "f.txt", "w") as fh:
        # the writer's own temporary file carries its pid
        mine = [p.name for p in tmp_path.glob(f".f.txt.{live}.*.tmp") if p != busy]
        assert len(mine) == 1
        fh.write("done")
    assert (tmp_path / "f.txt").read_text() == "done"
    assert not stale.exists() and not old.exists()
    assert busy.exists() and young.exists() and other.exists()
    assert remove_stale_temps(tmp_path / "g.txt") == [other]


# ---------------------------------------------------------------------- locks
_HOLDER = """
import sys, time
from egomod.io import exclusive_lock
with exclusive_lock(sys.argv[1], what="egomod simulate"):
    print("held", flush=True)
    time.sleep(60)
"""


def test_a_second_writer_is_refused_and_a_killed_holder_leaves_no_lock(tmp_path):
    out = tmp_path / "ds"
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out)], env=_env(),
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(LockedError) as info, exclusive_lock(out):
            pass
        assert str(info.value) == (f"{out} is being written by pid {holder.pid} (egomod "
                                   "simulate): wait for it to end or use another --out")
        r = _egomod("simulate", "--site", "office", "--scenes", "office_base", "--out", out)
        assert r.returncode == 2 and r.stderr.strip().splitlines() == [
            f"egomod: error: {info.value}"]
    finally:
        holder.kill()  # kill -9: no clean-up of its own
        holder.wait()
    assert (out / LOCK_FILE).exists()  # the file stays, the lock went with the process
    with exclusive_lock(out, what="me") as lock:
        assert lock.read_text() == f"{os.getpid()} me\n"
    assert not (out / LOCK_FILE).exists()


def test_the_lock_makes_and_removes_an_unused_folder(tmp_path):
    out = tmp_path / "a" / "b"
    with exclusive_lock(out):
        assert out.is_dir()
    assert not out.exists()  # left empty: removed (its new parent stays)
    (tmp_path / "file").write_text("x")
    with pytest.raises(WriteError, match="file is not a folder"), \
            exclusive_lock(tmp_path / "file"):
        pass


def test_generate_and_train_refuse_a_locked_folder(tmp_path, tiny_data):
    from egomod.train import TrainConfig, train

    out = tmp_path / "ds"
    with exclusive_lock(out, what="egomod simulate"):
        with pytest.raises(LockedError, match=f"is being written by pid {os.getpid()}"):
            generate(DatasetConfig(**TINY), out, progress=False)
        assert [p.name for p in out.iterdir()] == [LOCK_FILE]  # nothing was written
    run = tmp_path / "run"
    with exclusive_lock(run, what="egomod train"), \
            pytest.raises(LockedError, match=r"\(egomod train\)"):
        train(tiny_data, run, TrainConfig(**TRAIN), progress=False)


# ---------------------------------------------------------------------- site hashes
@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("data") / "office"
    generate(DatasetConfig(**{**TINY, "scenes": ("office_base", "office_sparse", "office_fast"),
                              "clips_per_scene": 4}), out, progress=False)
    return out


@pytest.fixture(scope="module")
def tiny_run(tiny_data, tmp_path_factory):
    import torch

    from egomod.train import TrainConfig, train

    torch.set_num_threads(1)
    run = tmp_path_factory.mktemp("run") / "r"
    train(tiny_data, run, TrainConfig(**TRAIN), progress=False)
    return run


def test_the_manifest_records_the_site_hash(tiny_data):
    assert Dataset(tiny_data).site_hash == site_hash("office")
    assert len(site_hash("office")) == 64


def test_resume_refuses_an_edited_site_and_another_site(tmp_path):
    site = tmp_path / "mysite"
    shutil.copytree(resolve_site("office"), site,
                    ignore=shutil.ignore_patterns("*.pt", "*.npz", "*.png"))
    cfg = DatasetConfig(**{**TINY, "site": str(site)})
    out = tmp_path / "ds"
    generate(cfg, out, progress=False)
    before = json.loads((out / MANIFEST).read_text())["site_hash"]
    assert before == site_hash(site)
    generate(cfg, out, progress=False)  # the same site: a finished dataset resumes (no-op)
    places = site / "places.yaml"
    places.write_text(places.read_text() + "\n# edited\n")
    with pytest.raises(DatasetError) as info:
        generate(cfg, out, progress=False)
    assert str(info.value) == (
        f"{out} was made from site {str(site)!r} with hash {before[:12]}…; site {str(site)!r} "
        f"({site}) now hashes {site_hash(site)[:12]}… (a different or edited site): use a "
        "new --out")
    with pytest.raises(DatasetError, match=r"holds a dataset of site '.*mysite', not 'office' "
                       r"\(one dataset is made from one site\): use a new --out"):
        generate(DatasetConfig(**TINY), out, progress=False)


def test_a_manifest_from_before_site_hashes_resumes_unchecked(tmp_path):
    out = tmp_path / "old"
    generate(DatasetConfig(**TINY), out, progress=False)
    man = json.loads((out / MANIFEST).read_text())
    del man["site_hash"]
    (out / MANIFEST).write_text(json.dumps(man))
    landed = []
    generate(DatasetConfig(**TINY), out, progress=False, on_shard=landed.append)
    assert landed == [] and "site_hash" not in json.loads((out / MANIFEST).read_text())


def test_a_run_resumed_on_another_sites_dataset_is_refused(tiny_data, tiny_run, tmp_path):
    from egomod.train import TrainConfig, load_checkpoint, train

    ck = load_checkpoint(tiny_run / "checkpoint.pt")
    assert ck["site_hash"] == site_hash("office")
    data = tmp_path / "data"
    shutil.copytree(tiny_data, data)  # with its feature cache
    man = json.loads((data / MANIFEST).read_text())
    man["site_hash"] = "f" * 64  # as if made from an edited office
    (data / MANIFEST).write_text(json.dumps(man))
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    with pytest.raises(CheckpointError) as info:
        train(data, run, TrainConfig(**TRAIN), resume=True, progress=False)
    assert str(info.value) == (
        f"{run} was trained on site 'office' with hash {ck['site_hash'][:12]}…; the dataset "
        f"{data} is of site 'office' with hash ffffffffffff… (a different or edited site): "
        "use a new --out")


# ---------------------------------------------------------------------- overwriting a run
def test_a_run_is_not_overwritten_without_force(tiny_data, tiny_run, tmp_path):
    import torch

    from egomod.train import TrainConfig, train

    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    with pytest.raises(CheckpointError) as info:
        train(tiny_data, run, TrainConfig(**{**TRAIN, "lr": 0.02}), progress=False)
    assert str(info.value) == (f"{run} already holds a run (checkpoint.pt, epoch 1 of 1, "
                               "finished); use --resume to continue it or --force to overwrite")
    assert (run / "checkpoint.pt").read_bytes() == (tiny_run / "checkpoint.pt").read_bytes()
    with pytest.raises(InvalidArgumentError, match="not both"):
        train(tiny_data, run, TrainConfig(**TRAIN), resume=True, force=True, progress=False)
    (run / "checkpoint.pt").unlink()  # best.pt alone is a run too
    with pytest.raises(CheckpointError, match=r"already holds a run \(best.pt, no checkpoint.pt "
                       r"to resume\); use --force to overwrite$"):
        train(tiny_data, run, TrainConfig(**TRAIN), progress=False)
    (run / "notes.txt").write_text("mine")
    train(tiny_data, run, TrainConfig(**{**TRAIN, "lr": 0.02}), force=True, progress=False)
    ck = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=False)
    assert ck["train"]["lr"] == 0.02 and (run / "notes.txt").read_text() == "mine"


def test_the_cli_refuses_to_overwrite_a_run_in_one_line(tiny_data, tiny_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    r = _egomod("train", "--data", tiny_data, "--out", run, "--horizon", "3", "--epochs", "1",
                "--batch-size", "4", "--threads", "1")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"egomod: error: {run} already holds a run (checkpoint.pt, epoch 1 of 1, finished); "
        "use --resume to continue it or --force to overwrite"]


# ---------------------------------------------------------------------- workers
def _start_simulate(tmp_path):
    """``egomod simulate --workers 2`` on two office scenes long enough to be killed midway."""
    psutil = pytest.importorskip("psutil")
    (tmp_path / "c.yaml").write_text(TINY_YAML)
    out = tmp_path / "ds"
    proc = subprocess.Popen(
        [sys.executable, "-m", "egomod.cli", "simulate", "--site", "office", "--scenes",
         "office_base", "office_sparse", "--clips-per-scene", "600", "--clip-stride", "1",
         "--config", str(tmp_path / "c.yaml"), "--out", str(out), "--workers", "2"],
        env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    parent = psutil.Process(proc.pid)
    deadline = time.monotonic() + 60
    workers = []
    while time.monotonic() < deadline and len(workers) < 2:
        time.sleep(0.1)
        workers = [c for c in parent.children(recursive=True)
                   if "spawn_main" in " ".join(c.cmdline())]
    assert len(workers) == 2, "the workers did not start"
    # let them boot and take a scene each (their initializer then has run)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and min(w.cpu_times().user for w in workers) < 1.5:
        time.sleep(0.1)
    return proc, out, parent.children(recursive=True)


def _gone(procs, timeout):
    import psutil

    _, alive = psutil.wait_procs(procs, timeout=timeout)
    return [p for p in alive if p.status() != psutil.STATUS_ZOMBIE]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl death signal: Linux")
def test_simulate_workers_end_when_the_parent_is_killed_9(tmp_path):
    proc, out, children = _start_simulate(tmp_path)
    try:
        proc.kill()  # SIGKILL: the parent cannot clean up
        proc.wait()
        left = _gone(children, timeout=10)
        assert left == [], f"orphaned workers: {left}"
    finally:
        for c in children:
            if c.is_running():
                c.kill()
    assert not json.loads((out / MANIFEST).read_text())["complete"]  # resumable


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl death signal: Linux")
def test_simulate_stops_its_workers_on_sigterm(tmp_path):
    proc, out, children = _start_simulate(tmp_path)
    try:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 130
        assert _gone(children, timeout=10) == []
        assert proc.stderr.read().strip().splitlines()[-1] == "egomod: interrupted"
    finally:
        for c in children:
            if c.is_running():
                c.kill()
        proc.kill()
    assert not (out / LOCK_FILE).exists()
    assert not json.loads((out / MANIFEST).read_text())["complete"]


def test_a_manifest_from_before_a_config_key_existed_resumes_with_its_default(tmp_path):
    """A key added to DatasetConfig later (depth_frames) is missing from older manifests:
    they resume as if it had its default; a dataset made with another value is refused."""
    out = tmp_path / "old"
    generate(DatasetConfig(**TINY), out, progress=False)
    man = json.loads((out / MANIFEST).read_text())
    del man["config"]["depth_frames"]
    (out / MANIFEST).write_text(json.dumps(man))
    landed = []
    generate(DatasetConfig(**TINY), out, progress=False, on_shard=landed.append)
    assert landed == []
    with pytest.raises(DatasetError, match="another config \\(depth_frames: False there, True "
                       "now\\)"):
        generate(DatasetConfig(**{**TINY, "depth_frames": True}), out, progress=False)
