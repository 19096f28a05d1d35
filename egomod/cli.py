"""The ``egomod`` command line.

Sub-commands (one module does the work for each; this file only parses and reports)::

    egomod mod build --trajectories FILE --resolution 0.3 --out mod.npz [--plot mod.png]
    egomod mod import --cliff FILE.xml [--intensity FILE.xml] --map MAP.yaml --resolution 1.0
                      --out mod.npz [--resample]
    egomod mod info FILE.npz [--plot mod.png]
    egomod scenes generate --site hospital --count 200 --seed 0 --out scenes/hospital
    egomod simulate --site hospital --out data/hospital [--scenes ...] [--seed S] [--workers N]
    egomod simulate --site hospital --scenes-dir scenes/hospital --out data/hospital_family
    egomod simulate --site hospital --family 200 --out data/hospital_family
    egomod simulate --preview --site office --out ep.rrd
    egomod cameras --site hospital --scene h01_admissions [--plot cmp.png]
    egomod train --data data/hospital --out runs/hospital_10s [--horizon 10] [--preset cpu]
    torchrun --nproc_per_node 2 -m egomod.cli train --ddp --data ... --out ...
    egomod predict --checkpoint CK (--clip CLIP.npz | --video FILE | --frames DIR)
                   [--pose x,y,z,qx,qy,qz,qw] --out mod.npz [--plot mod.png] [--rerun out.rrd]
    egomod evaluate --data data/hospital --checkpoint 10=CK10 --checkpoint 20=CK20 --out DIR

Errors of the package (:class:`~egomod.errors.EgoModError`) and bad arguments are reported as
one line on stderr, ``egomod: error: ...``, with exit status 2 — never a traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from egomod.errors import ConfigError, EgoModError, InvalidArgumentError
from egomod.io import one_line

EXIT_USAGE = 2


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are a single line (and exit status 2)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be finite and > 0, got {text!r}")
    return v


def _widths(text: str) -> tuple[int, int, int]:
    parts = text.split(",")
    try:
        vals = tuple(int(v) for v in parts)
    except ValueError:
        vals = ()
    if len(vals) != 3 or min(vals) < 1:
        raise argparse.ArgumentTypeError(f"expected three integers >= 1 as A,B,C, got {text!r}")
    return vals


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="egomod", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    mod = sub.add_parser("mod", help="build and inspect Maps of Dynamics")
    msub = mod.add_subparsers(dest="mod_command", required=True, parser_class=OneLineParser)
    b = msub.add_parser(
        "build",
        help="build a MoD from trajectories (ETH/UCY text, or CSV with t,id,x,y)",
        description="Build a Map of Dynamics from tracked trajectories and save it as .npz.",
    )
    b.add_argument("--trajectories", required=True, type=Path, metavar="FILE")
    b.add_argument("--resolution", type=_positive_float, default=0.3, metavar="M",
                   help="cell side in metres (default 0.3)")
    b.add_argument("--bins", type=int, default=8, help="direction bins B (default 8)")
    b.add_argument("--min-displacement", type=float, default=None, metavar="M",
                   help="steps shorter than this give no direction (default 0.02 m)")
    b.add_argument("--frame-rate", type=_positive_float, default=25.0, metavar="HZ",
                   help="frames per second of ETH/UCY frame numbers (default 25)")
    grid = b.add_mutually_exclusive_group()
    grid.add_argument("--bounds", type=float, nargs=4, metavar=("XMIN", "YMIN", "XMAX", "YMAX"),
                      help="grid extent in metres (default: the data's extent plus --margin)")
    grid.add_argument("--map", type=Path, metavar="MAP.yaml",
                      help="use the grid of this nav2 map (resolution is then the map's)")
    b.add_argument("--margin", type=float, default=0.5, metavar="M",
                   help="margin around the data when the grid comes from the data (0.5 m)")
    b.add_argument("--out", required=True, type=Path, metavar="MOD.npz")
    b.add_argument("--plot", type=Path, metavar="PNG", help="also plot flow/direction/entropy")

    im = msub.add_parser(
        "import",
        help="import a CLiFF-map XML (+ intensity XML) or a histogram CSV onto a nav2 map",
        description="Import an external Map of Dynamics onto a grid aligned with a nav2 map "
        "and save it as .npz (docs/mod.md, 'Importing real MoDs'). CLiFF locations are "
        "sampled (nearest location); intensity and histogram grids must align with the MoD "
        "grid unless --resample.",
    )
    src_im = im.add_mutually_exclusive_group(required=True)
    src_im.add_argument("--cliff", type=Path, metavar="FILE.xml", help="a CLiFF-map XML file")
    src_im.add_argument("--histograms", type=Path, metavar="FILE.csv",
                        help="a histogram CSV (x, y, B bin values per row)")
    im.add_argument("--intensity", type=Path, metavar="FILE.xml",
                    help="an intensity XML map; multiplies each cell's histogram")
    im.add_argument("--map", required=True, type=Path, metavar="MAP.yaml",
                    help="the nav2 map the MoD is registered on")
    im.add_argument("--resolution", required=True, type=_positive_float, metavar="M",
                    help="MoD cell side in metres, a multiple or divisor of the map's cells")
    im.add_argument("--bins", type=int, default=8,
                    help="direction bins B of a CLiFF import (default 8; a CSV has its own)")
    im.add_argument("--resample", action="store_true",
                    help="area-resample an intensity or histogram grid that does not align")
    im.add_argument("--out", required=True, type=Path, metavar="MOD.npz")
    im.add_argument("--plot", type=Path, metavar="PNG")

    i = msub.add_parser("info", help="print the summary of a MoD file")
    i.add_argument("file", type=Path, metavar="MOD.npz")
    i.add_argument("--plot", type=Path, metavar="PNG")

    sc = sub.add_parser("scenes", help="scene families drawn from a site's flow template")
    scsub = sc.add_subparsers(dest="scenes_command", required=True, parser_class=OneLineParser)
    g = scsub.add_parser(
        "generate",
        help="write N scene files drawn from the site's flows.yaml",
        description="Draw a family of scenes from a site's flow template (maps/<site>/"
        "flows.yaml): each switches a few circulation elements on, walks each loop and path "
        "in a random sense (both senses occur, balanced) and splits a random number of people "
        "among them. Writes DIR/<site>_s<seed>_<k>.yaml and DIR/family.json.",
    )
    g.add_argument("--site", required=True,
                   help="shipped site name, or a site folder as a path (./my_site)")
    g.add_argument("--count", required=True, type=int, metavar="N", help="number of scenes")
    g.add_argument("--seed", type=int, default=0, help="seed of the family (default 0)")
    g.add_argument("--out", required=True, type=Path, metavar="DIR")
    g.add_argument("--template", type=Path, metavar="YAML",
                   help="a flow template (default: <site>/flows.yaml)")

    s = sub.add_parser(
        "simulate",
        help="generate the training set of a site (or preview one episode in rerun)",
        description="Simulate crowds (JuPedSim) and the robot, render egocentric clips and "
        "write a sharded dataset with future-MoD targets. Re-running the same command on the "
        "same folder resumes an interrupted run.",
    )
    s.add_argument("--site", default=None,
                   help="shipped site name, or a site folder as a path (./my_site); "
                        "default: the config's, else hospital")
    s.add_argument("--out", required=True, type=Path,
                   help="dataset folder (or the .rrd file with --preview)")
    s.add_argument("--scenes", nargs="+", metavar="SCENE", help="scene names (default: all)")
    src = s.add_mutually_exclusive_group()
    src.add_argument("--scenes-dir", type=Path, metavar="DIR",
                     help="simulate the scene files in DIR (e.g. from `egomod scenes generate`)")
    src.add_argument("--family", type=int, metavar="N",
                     help="draw N scenes from the site's flow template (with --seed) into "
                     "OUT/scenes and simulate them")
    s.add_argument("--seed", type=int, default=None, help="master seed (default 0)")
    s.add_argument("--workers", type=int, default=1, help="scenes in parallel (default 1)")
    s.add_argument("--clips-per-scene", type=int, default=None, metavar="K",
                   help="samples per scene (default 185 for the site's scenes, 60 for a "
                   "family or --scenes-dir)")
    s.add_argument("--clip-stride", type=_positive_float, default=None, metavar="S",
                   help="seconds between clips of a scene (default 1.5; 3 for a family)")
    s.add_argument("--config", type=Path, metavar="YAML",
                   help="a DatasetConfig YAML; command-line options override it")
    s.add_argument("--preview", action="store_true",
                   help="log one episode (top-down crowd and robot, camera frames) to rerun")
    s.add_argument("--duration", type=_positive_float, default=30.0, metavar="S",
                   help="preview length in simulated seconds (default 30)")
    s.add_argument("--route", help="robot route of the preview (default: the first)")
    c = sub.add_parser(
        "cameras",
        help="compare a MoD from external cameras with the simulator's (paper §V-B)",
        description="Simulate a scene, detect people with the site's static cameras "
        "(cameras.yaml) and compare that MoD with the simulator's by JS divergence, "
        "Bhattacharyya distance and angular similarity.",
    )
    c.add_argument("--site", default="hospital")
    c.add_argument("--scene", default=None, help="scene name (default: the site's first)")
    c.add_argument("--duration", type=_positive_float, default=300.0, metavar="S")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--cameras", type=Path, default=None, metavar="YAML",
                   help="cameras file (default: <site>/cameras.yaml)")
    c.add_argument("--plot", type=Path, metavar="PNG", help="both MoDs, one row each")
    c.add_argument("--json", type=Path, metavar="FILE", help="write the scores as JSON")
    t = sub.add_parser("train", help="train EgoMoD on a dataset (one horizon)",
                       description="Train EgoMoD on the cached frozen-encoder tokens of a "
                       "dataset. Writes checkpoint.pt, best.pt, metrics.csv/json in --out.")
    t.add_argument("--data", required=True, type=Path, metavar="DIR")
    t.add_argument("--out", required=True, type=Path, metavar="RUN_DIR")
    t.add_argument("--config", type=Path, metavar="YAML",
                   help="a TrainConfig YAML; the options below override it")
    t.add_argument("--horizon", type=_positive_float, default=None, metavar="S")
    t.add_argument("--preset", choices=["cpu", "paper", "world"], default=None,
                   help="cpu (flowstats tokens), paper (Table III), world (world-frame tokens on "
                   "top of the Mean-MoD prior, with the motion gate)")
    t.add_argument("--encoder", default=None,
                   help="frozen encoder: flowstats, detections, egoflow or vjepa2 (default "
                   "flowstats; detections with --preset world)")
    t.add_argument("--encoder-model-dir", type=Path, default=None, metavar="DIR",
                   help="vjepa2: the local V-JEPA 2 checkpoint folder (save_pretrained)")
    t.add_argument("--epochs", type=int, default=None)
    t.add_argument("--batch-size", type=int, default=None)
    t.add_argument("--lr", type=_positive_float, default=None)
    t.add_argument("--seed", type=int, default=None)
    t.add_argument("--scene-components", type=int, default=None, metavar="K",
                   help="world preset: add the scene head, the training scenes' top K "
                   "principal direction fields read from the tokens (docs/model.md; default "
                   "off)")
    t.add_argument("--resume", action="store_true", help="continue RUN_DIR/checkpoint.pt")
    t.add_argument("--force", action="store_true",
                   help="start over in a RUN_DIR that holds a run (its run files are removed)")
    t.add_argument("--ddp", action="store_true",
                   help="one process of a torchrun group (gloo on CPU, NCCL on GPUs)")
    t.add_argument("--threads", type=int, default=None, help="torch CPU threads")

    ts = sub.add_parser(
        "train-segmenter", help="train the person segmenter egoflow's mask='segmenter' reads",
        description="Train a small U-Net person segmenter on a dataset's training scenes, "
        "labelled with the renderer's pixels of the people (the crowds simulated again), and "
        "write it to --out (maps/<site>/person_segmenter.pt is the site's default).")
    ts.add_argument("--data", required=True, type=Path, metavar="DIR")
    ts.add_argument("--out", required=True, type=Path, metavar="FILE.pt")
    ts.add_argument("--train-scenes", type=int, default=40, metavar="N")
    ts.add_argument("--train-offset", type=int, default=0, metavar="K",
                    help="skip the first K training scenes (e.g. those a probe fits on)")
    ts.add_argument("--val-scenes", type=int, default=5, metavar="N")
    ts.add_argument("--steps", type=int, default=3000)
    ts.add_argument("--widths", type=_widths, default=None, metavar="A,B,C",
                    help="the U-Net's channels per level (default 12,24,32)")
    ts.add_argument("--seed", type=int, default=0)
    ts.add_argument("--workers", type=int, default=2,
                    help="processes simulating the crowds again for the labels")
    ts.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    ts.add_argument("--force", action="store_true", help="overwrite an existing --out")

    pr = sub.add_parser("predict", help="predict a global MoD from one egocentric clip")
    pr.add_argument("--checkpoint", required=True, type=Path, metavar="CK")
    src = pr.add_mutually_exclusive_group(required=True)
    src.add_argument("--clip", type=Path, metavar="CLIP.npz",
                     help="an .npz with 'frames' (8, H, W, 3) uint8 and optionally 'pose' (7,), "
                     "'frame_poses' (8, 7), 'ego' (n, 4) person detections and 'depth' (8, H, "
                     "W) depth images [m] (world encoders)")
    src.add_argument("--video", type=Path, metavar="FILE", help="mp4/avi/...: 8 frames sampled")
    src.add_argument("--frames", type=Path, metavar="DIR", help="a folder of images")
    pr.add_argument("--pose", default=None, metavar="x,y,z,qx,qy,qz,qw",
                    help="robot pose at the clip's end (required unless the clip stores it)")
    pr.add_argument("--out", required=True, type=Path, metavar="MOD.npz")
    pr.add_argument("--plot", type=Path, metavar="PNG")
    pr.add_argument("--rerun", type=Path, metavar="RRD")
    ev = sub.add_parser("evaluate", help="the paper's Table I and II over the held-out test "
                        "scenes")
    ev.add_argument("--data", required=True, type=Path, metavar="DIR")
    ev.add_argument("--checkpoint", action="append", default=[], metavar="T=CK",
                    help="horizon [s] = checkpoint, once per horizon (e.g. 10=runs/h10/best.pt)")
    ev.add_argument("--out", required=True, type=Path, metavar="DIR")
    ev.add_argument("--no-plot", action="store_true", help="skip the qualitative PNG")
    return p


def _cmd_evaluate(args) -> int:
    from egomod.evaluate import evaluate

    cks = {}
    for item in args.checkpoint:
        h, sep, path = item.partition("=")
        try:
            hv = float(h)
        except ValueError:
            hv = float("nan")
        if not sep or not path or not math.isfinite(hv):
            raise InvalidArgumentError(f"--checkpoint must be HORIZON=PATH, got {item!r}")
        cks[hv] = path
    import shlex

    result = evaluate(args.data, cks, args.out, qualitative=not args.no_plot, progress=True,
                      command=" ".join(shlex.quote(a) for a in ["egomod", *args.argv]))
    print((args.out / "table1.md").read_text())
    if "table2" in result:
        print((args.out / "table2.md").read_text())
    print(f"wrote {args.out}/table1.md|csv|json"
          + (", table2.md|csv|json, qualitative.png" if "table2" in result else "")
          + ", ood_statistics.md")
    return 0


def _config_file(cls, path, what: str) -> dict:
    """The keys a ``--config`` YAML sets, checked against ``cls`` (an unknown key or a bad
    value is a one-line error naming the file).

    Only those keys, not the resolved config: defaults that depend on the command line (a
    family's 60 clips 3 s apart, a preset's encoder and epochs) must resolve after the
    command-line options are applied, not from the file's settings alone.
    """
    from egomod.config import load_yaml_mapping

    raw = load_yaml_mapping(path, what=what)
    cls.from_dict(raw, where=str(path))
    return dict(raw)


def _set_torch_threads(threads: int | None) -> None:
    """``--threads``: torch's CPU threads, where given (>= 1)."""
    if threads is None:
        return
    if threads < 1:
        raise InvalidArgumentError(f"--threads must be >= 1, got {threads}")
    import torch

    torch.set_num_threads(threads)


def _cmd_train(args) -> int:
    from egomod.train import TrainConfig, train

    cfg = _config_file(TrainConfig, args.config, "train config") if args.config else {}
    for key, val in (("horizon_s", args.horizon), ("preset", args.preset),
                     ("epochs", args.epochs), ("batch_size", args.batch_size), ("lr", args.lr),
                     ("seed", args.seed)):
        if val is not None:
            cfg[key] = val
    if args.encoder is not None:
        cfg["encoder"] = {"name": args.encoder}
    if args.scene_components is not None:
        cfg["model"] = {**(cfg.get("model") or {}), "scene_components": args.scene_components}
    if args.encoder_model_dir is not None:
        enc = cfg.get("encoder") or {}
        if enc.get("name") != "vjepa2":
            name = enc.get("name", "the default")
            raise InvalidArgumentError(f"--encoder-model-dir is for --encoder vjepa2, not {name}")
        cfg["encoder"] = {**enc, "model_dir": str(args.encoder_model_dir)}
    elif (cfg.get("encoder") or {}).get("name") == "vjepa2" and "model_dir" not in cfg["encoder"]:
        raise InvalidArgumentError("--encoder vjepa2 needs --encoder-model-dir DIR (a local "
                                   "V-JEPA 2 checkpoint folder; nothing is downloaded)")
    config = TrainConfig.from_dict(cfg)
    _set_torch_threads(args.threads)
    row = train(args.data, args.out, config, resume=args.resume, force=args.force,
                ddp=args.ddp)
    if not args.ddp or int(__import__("os").environ.get("RANK", "0")) == 0:
        print(f"trained {config.epochs} epochs: train loss {row['train_loss']:.4f}, "
              f"val loss {row['val_loss']:.4f}, val flow MAE {row['val_flow_mae']:.4f}; "
              f"wrote {args.out / 'checkpoint.pt'} and {args.out / 'best.pt'}")
    return 0


def _cmd_train_segmenter(args) -> int:
    from egomod.encoders.person_segmenter import DEFAULT_WIDTHS, train_person_segmenter

    if args.out.exists() and not args.force:
        raise ConfigError(f"{args.out} exists; pass --force to overwrite it")
    _set_torch_threads(args.threads)
    seg = train_person_segmenter(args.data, train_scenes=args.train_scenes,
                                 train_offset=args.train_offset, val_scenes=args.val_scenes,
                                 steps=args.steps, seed=args.seed, workers=args.workers,
                                 widths=args.widths or DEFAULT_WIDTHS)
    seg.save(args.out)
    val = seg.meta.get("val")
    scores = (f"; validation pixels: precision {val['precision']:.3f}, recall "
              f"{val['recall']:.3f}, IoU {val['iou']:.3f}" if val else "")
    print(f"trained {args.steps} steps in {seg.meta['train_seconds']:.0f} s (loss "
          f"{seg.meta['final_loss']:.4f}){scores}; wrote {args.out}")
    return 0


def _parse_pose(text: str):
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise InvalidArgumentError(f"--pose must be 7 comma-separated numbers, got {text!r}") \
            from None
    if len(vals) != 7:
        raise InvalidArgumentError(f"--pose must be 7 numbers x,y,z,qx,qy,qz,qw, got {len(vals)}")
    return vals


def _cmd_predict(args) -> int:
    from egomod.paths import portable_path
    from egomod.predict import CLIP_EXTRAS, Predictor, read_clip, read_frames_dir, read_video

    pred = Predictor.from_checkpoint(args.checkpoint)
    pose = _parse_pose(args.pose) if args.pose else None
    extra = {}
    if args.clip is not None:
        clip = read_clip(args.clip)
        frames, stored = clip["frames"], clip.get("pose")
        extra = {k: clip[k] for k in CLIP_EXTRAS if k in clip}
        pose = pose if pose is not None else stored
        what = str(args.clip)
    elif args.video is not None:
        frames, what = read_video(args.video, pred.frames), str(args.video)
    else:
        frames, what = read_frames_dir(args.frames, pred.frames), str(args.frames)
    if pose is None:
        raise InvalidArgumentError(f"{what}: no pose stored; give --pose x,y,z,qx,qy,qz,qw")
    mod = pred.predict(frames, pose, **extra)
    mod.metadata["input"] = portable_path(what)  # as given; a shipped clip as maps/<site>/..
    mod.save(args.out)
    print(f"predicted from {what} with {args.checkpoint} "
          f"(site {pred.checkpoint.get('site')}, horizon {pred.checkpoint.get('horizon_s'):g} s)")
    print(mod.summary())
    print(f"wrote       {args.out}")
    if args.plot is not None:
        _plot(mod, args.plot, None, f"EgoMoD prediction from {Path(what).name}")
    if args.rerun is not None:
        from egomod.viz import save_mod_rrd

        save_mod_rrd(args.rerun, mod, frames=pred.prepare(frames))
        print(f"logged      {args.rerun}")
    return 0


def _cmd_cameras(args) -> int:
    import json

    from egomod.io import atomic_write
    from egomod.sim.detections import camera_experiment

    scene = args.scene
    if scene is None:
        from egomod.paths import resolve_site
        from egomod.sim.scene import list_scenes

        scenes = list_scenes(resolve_site(args.site))
        if not scenes:
            raise InvalidArgumentError(f"site {args.site!r} has no scenes")
        scene = scenes[0].stem
    exp = camera_experiment(args.site, scene, duration_s=args.duration, seed=args.seed,
                            cameras_file=args.cameras)
    sc = exp.scores
    print(f"{args.site} / {scene}, {args.duration:g} s, seed {args.seed}: cameras see "
          f"{100 * exp.coverage:.0f} % of the free cells; {exp.cameras.flow.sum():.0f} "
          f"directed detections from the cameras (2.5 Hz detector), "
          f"{exp.simulator.flow.sum():.0f} from the simulator (10 Hz)")
    print(f"{'map':10s} {'JS div':>8s} {'Bhattacharyya':>14s} {'angular sim':>12s}")
    for name in ("flow", "direction", "entropy"):
        ang = f"{sc['direction_angular_similarity']:12.2f}" if name == "direction" else \
            f"{'-':>12s}"
        print(f"{name:10s} {sc[f'{name}_js']:8.2f} {sc[f'{name}_bhattacharyya']:14.2f} {ang}")
    if args.json is not None:
        doc = {"site": args.site, "scene": scene, "duration_s": args.duration,
               "seed": args.seed, "coverage": exp.coverage, **sc}
        try:  # strict JSON: an Infinity/NaN would be read as a score by the next tool
            text = json.dumps(doc, indent=1, allow_nan=False)
        except ValueError:
            bad = [k for k, v in doc.items() if isinstance(v, float) and not math.isfinite(v)]
            raise InvalidArgumentError(
                f"{args.json}: not written, score(s) {bad} are not finite") from None
        with atomic_write(args.json, "w") as fh:
            fh.write(text)
    if args.plot is not None:
        from egomod.maps import OccupancyMap
        from egomod.paths import resolve_site
        from egomod.viz import plot_mod_rows, save_figure

        occ = OccupancyMap.load(resolve_site(args.site) / "map.yaml").occupied
        fig = plot_mod_rows([exp.simulator, exp.cameras],
                            ["simulator positions", "external cameras"], occupied=occ,
                            title=f"{args.site} / {scene}: MoD from the simulator vs cameras")
        save_figure(fig, args.plot)
        print(f"plotted {args.plot}")
    return 0


def _cmd_mod_build(args) -> int:
    import numpy as np

    from egomod.grid import GridSpec
    from egomod.mod import DEFAULT_MIN_DISPLACEMENT, MapOfDynamics, read_trajectories

    tracks = read_trajectories(args.trajectories, frame_rate=args.frame_rate)
    if args.map is not None:
        from egomod.maps import OccupancyMap

        occ = OccupancyMap.load(args.map)
        grid, occupied = occ.grid, occ.occupied
    else:
        if args.bounds is not None:
            xmin, ymin, xmax, ymax = args.bounds
        else:
            if not (math.isfinite(args.margin) and args.margin >= 0):
                raise InvalidArgumentError(f"--margin must be >= 0 m, got {args.margin}")
            if len(tracks) == 0:
                raise InvalidArgumentError(f"{args.trajectories}: no trajectory rows")
            r = args.resolution
            # Snap the origin down to a multiple of the resolution so grids of one site align.
            xmin = math.floor((tracks[:, 2].min() - args.margin) / r) * r
            ymin = math.floor((tracks[:, 3].min() - args.margin) / r) * r
            xmax = tracks[:, 2].max() + args.margin
            ymax = tracks[:, 3].max() + args.margin
        grid = GridSpec.from_bounds(xmin, ymin, xmax, ymax, args.resolution)
        occupied = None
    min_disp = DEFAULT_MIN_DISPLACEMENT if args.min_displacement is None else args.min_displacement
    mod = MapOfDynamics.from_trajectories(
        tracks, grid=grid, bins=args.bins, min_displacement=min_disp,
        metadata={"trajectories": str(args.trajectories), "frame_rate_hz": args.frame_rate},
    )
    mod.save(args.out)
    print(f"source      {args.trajectories} ({len(tracks)} rows, "
          f"{len(np.unique(tracks[:, 1]))} tracks)")
    print(mod.summary())
    print(f"wrote       {args.out}")
    if args.plot is not None:
        _plot(mod, args.plot, occupied, f"MoD of {args.trajectories.name}")
    return 0


def _cmd_mod_import(args) -> int:
    from egomod.formats import (
        cliff_to_mod,
        histograms_to_mod,
        mod_grid_for_map,
        read_cliff,
        read_histogram_csv,
        read_intensity,
    )
    from egomod.maps import OccupancyMap
    from egomod.mod import _check_bins

    _check_bins(args.bins)
    occ = OccupancyMap.load(args.map)
    grid = mod_grid_for_map(occ.grid, args.resolution)
    intensity = read_intensity(args.intensity) if args.intensity is not None else None
    if args.cliff is not None:
        cmap = read_cliff(args.cliff)
        mod = cliff_to_mod(cmap, grid, bins=args.bins, intensity=intensity,
                           resample=args.resample, map_grid=occ.grid)
        print(f"source      {args.cliff} ({cmap.n_locations} locations, "
              f"{mod.mixture.n_components} components; sampled: nearest location)")
    else:
        table = read_histogram_csv(args.histograms)
        mod = histograms_to_mod(table, grid, resample=args.resample, intensity=intensity)
        print(f"source      {args.histograms} ({len(table.xy)} cells, {table.bins} bins)")
    if intensity is not None:
        print(f"intensity   {args.intensity} ({intensity.grid.rows} x {intensity.grid.cols} "
              f"cells @ {intensity.grid.resolution:g} m)")
    mod.metadata["map"] = str(args.map)
    mod.save(args.out)
    print(mod.summary())
    print(f"wrote       {args.out}")
    if args.plot is not None:
        _plot(mod, args.plot, None, f"MoD imported from {(args.cliff or args.histograms).name}")
    return 0


def _cmd_mod_info(args) -> int:
    from egomod.mod import MapOfDynamics

    mod = MapOfDynamics.load(args.file)
    print(f"file        {args.file}")
    print(mod.summary())
    if args.plot is not None:
        _plot(mod, args.plot, None, f"MoD {args.file.name}")
    return 0


def _plot(mod, path: Path, occupied, title: str) -> None:
    from egomod.viz import plot_mod, save_figure

    save_figure(plot_mod(mod, occupied=occupied, title=title), path)
    print(f"plotted     {path}")


def _cmd_simulate(args) -> int:
    if args.preview:
        from egomod.sim.preview import make_episode
        from egomod.viz import save_episode_rrd

        scene = args.scenes[0] if args.scenes else None
        ep = make_episode(args.site or "office", scene=scene, route=args.route,
                          duration_s=args.duration,
                          seed=args.seed or 0)
        save_episode_rrd(args.out, ep)
        print(f"wrote {args.out}: {ep.site} / {ep.scene}, robot on {ep.route}, "
              f"{len(ep.times)} frames over {args.duration:g} s (open with: rerun {args.out})")
        return 0
    from egomod.sim.dataset import DatasetConfig, generate

    cfg = _config_file(DatasetConfig, args.config, "dataset config") if args.config else {}
    cfg["site"] = args.site or cfg.get("site") or "hospital"
    if args.scenes:
        cfg["scenes"] = args.scenes
    if args.seed is not None:
        cfg["seed"] = args.seed
    if args.clips_per_scene is not None:
        cfg["clips_per_scene"] = args.clips_per_scene
    if args.clip_stride is not None:
        cfg["clip_stride_s"] = args.clip_stride
    if args.scenes_dir is not None:
        cfg["scenes_dir"] = str(args.scenes_dir)
        cfg.pop("family_count", None)
    if args.family is not None:
        if args.family < 1:
            raise InvalidArgumentError(f"--family must be >= 1 scenes, got {args.family}")
        cfg["family_count"] = args.family
        cfg.pop("scenes_dir", None)
    if args.workers < 1:
        raise InvalidArgumentError(f"--workers must be >= 1, got {args.workers}")
    config = DatasetConfig.from_dict(cfg)
    man = generate(config, args.out, workers=args.workers, progress=True)
    print(f"wrote {args.out}: {man['samples']} samples over {len(man['scenes'])} scenes "
          f"in {man['generation_seconds']:.0f} s (this run and any it resumed)")
    stats, splits = man["split_statistics"], man["splits"]
    split_of = {name: k for k, names in splits.items() for name in names}
    shown = man["scenes"] if len(man["scenes"]) <= 30 else [
        *splits["test"], *splits["val"][:3], *splits["train"][:3]]
    print(f"{'scene':28s} {'split':>5s} {'samples':>7s} {'flow std':>9s} {'mean corr':>9s}")
    for name in shown:
        st = stats[name]
        mark = "  <- the paper's held-out scene" if name == man["test_scene"] else ""
        print(f"{name:28s} {split_of[name]:>5s} {man['shards'][name]['samples']:7d} "
              f"{st['flow_std']:9.3f} {st['mean_corr']:9.3f}{mark}")
    if len(shown) < len(man["scenes"]):
        print(f"... ({len(man['scenes']) - len(shown)} more in {args.out / 'manifest.json'})")
    print(f"split by scene: {len(splits['train'])} train, {len(splits['val'])} val, "
          f"{len(splits['test'])} test")
    return 0


def _cmd_scenes_generate(args) -> int:
    from egomod.sim.families import (
        family_balance,
        generate_family,
        load_flow_template,
        write_family,
    )

    template = load_flow_template(args.site, args.template)
    scenes = generate_family(template, count=args.count, seed=args.seed)
    write_family(scenes, args.out, template=template, count=args.count, seed=args.seed)
    people = [s.summary["people"] for s in scenes]
    print(f"wrote {len(scenes)} scenes of site {template.site!r} to {args.out} (seed "
          f"{args.seed}, template {template.source}): {min(people)}-{max(people)} people, "
          f"median {sorted(people)[len(people) // 2]}")
    balance = family_balance(scenes)
    if balance:
        print(f"{'loop / path':22s} {'forward':>8s} {'reverse':>8s}")
        for name, b in sorted(balance.items()):
            print(f"{name:22s} {b['forward']:8d} {b['reverse']:8d}")
    return 0


COMMANDS = {
    ("mod", "build"): _cmd_mod_build,
    ("mod", "import"): _cmd_mod_import,
    ("mod", "info"): _cmd_mod_info,
    ("scenes", "generate"): _cmd_scenes_generate,
    ("simulate", None): _cmd_simulate,
    ("cameras", None): _cmd_cameras,
    ("train", None): _cmd_train,
    ("train-segmenter", None): _cmd_train_segmenter,
    ("predict", None): _cmd_predict,
    ("evaluate", None): _cmd_evaluate,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``egomod`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(argv) if argv is not None else sys.argv[1:]
    key = (args.command, getattr(args, f"{args.command}_command", None))
    try:
        return COMMANDS[key](args)
    except EgoModError as exc:
        print(f"egomod: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # e.g. a recording's folder that does not exist
        if getattr(exc, "filename", None) and getattr(exc, "strerror", None):
            msg = f"cannot write or read {exc.filename}: {exc.strerror}"
        else:
            msg = one_line(exc)
        print(f"egomod: error: {msg}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("egomod: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
