"""``flowplan``: plan flow-aware routes on a site from the command line.

::

    flowplan plan --start A --goal B                       # shipped office + its MoD
    flowplan plan --start A --goal B --clip maps/office/clip_ccw.npz   # MoD from a clip
    flowplan plan --map hospital --start A --goal B --planner bitstar --both-directions
    flowplan plan --start 4.5,6 --goal 7.5,1.35 --weights w_up=2 --json
    flowplan places --map office
    flowplan costmap --map office --out costmap.npz --plot costmap.png
    flowplan drive --site office --scene office_dense --start A --goal B --mod-source ground-truth

Bad input (an unknown place, a point off the map or in an obstacle, an unreachable goal, a
bad MoD, an unknown or negative weight, a map that does not parse) gives one line
``flowplan: error: ...`` on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from egomod.errors import EgoModError
from egomod.io import atomic_write, git_sha
from egomod.paths import DEFAULT_SITE, portable_path
from flowplan.costmap import (
    DEFAULT_INFLATION_RADIUS,
    PREDICTION_WEIGHTS,
    Costmap,
    CostWeights,
    default_mod_path,
    resolve_map_path,
)
from flowplan.errors import FlowPlanError, InvalidArgumentError
from flowplan.metrics import Route, endpoint_name, format_table, route_metrics
from flowplan.planning import (
    DEFAULT_TIME_BUDGET,
    PLANNERS,
    check_seed,
    check_snap_radius,
    check_time_budget,
    plan,
)

PROG = "flowplan"
DEFAULT_CHECKPOINT = "egomod_world_10s.pt"
"""The EgoMoD checkpoint a site ships (``--clip`` predicts with it unless told otherwise)."""


class _ArgumentError(Exception):
    """argparse's usage errors, turned into the CLI's one-line error."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse would print usage and exit; keep it to one line
        raise _ArgumentError(f"{message} (see '{self.prog} --help')")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Flow-aware route planning on Maps of Dynamics.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def map_args(sp, *, mod: bool = True):
        sp.add_argument("--map", default=DEFAULT_SITE, metavar="SITE_DIR|MAP.yaml|SITE_NAME",
                        help="a shipped site's name, a site folder as a path (./my_site) or a "
                             f"nav2 map YAML (default: the shipped {DEFAULT_SITE!r})")
        if mod:
            sp.add_argument("--mod", metavar="FILE.npz|none",
                            help="the Map of Dynamics (default: <site>/mod.npz if it exists; "
                                 "'none' plans without flow)")
            sp.add_argument("--clip", type=Path, metavar="CLIP.npz",
                            help="predict the MoD from this egocentric clip with EgoMoD "
                                 f"(default checkpoint: <site>/{DEFAULT_CHECKPOINT}) and plan "
                                 "on the prediction, confidence linear in entropy "
                                 "(kappa_full=0 kappa_zero=1 unless --weights says); instead "
                                 "of --mod")
            sp.add_argument("--checkpoint", type=Path, metavar="CK.pt",
                            help="the EgoMoD checkpoint --clip predicts with")
            sp.add_argument("--weights", nargs="+", default=[], metavar="KEY=VALUE",
                            help="cost weights, e.g. w_up=2 upstream=histogram; keys: "
                                 + ", ".join(CostWeights.known_keys()))
            sp.add_argument("--inflation-radius", type=float, default=DEFAULT_INFLATION_RADIUS,
                            metavar="M", help="robot radius: cells this close to an obstacle "
                            f"are lethal (default {DEFAULT_INFLATION_RADIUS:g} m)")
            sp.add_argument("--unknown-free", action="store_true",
                            help="treat unknown map cells as free (default: lethal)")
            sp.add_argument("--plan-resolution", type=float, default=None, metavar="M",
                            help="plan on cells of M metres, a whole multiple of the map's "
                            "(a coarse cell is lethal if any of its map cells is; routes are "
                            "checked against the map's own cells); default: the map's cells")

    sp = sub.add_parser("plan", help="plan a route (and optionally the way back)")
    map_args(sp)
    sp.add_argument("--start", default="A",
                    help="place name or x,y in metres (default A; write --start=-1,2 when x "
                         "is negative)")
    sp.add_argument("--goal", default="B", help="place name or x,y in metres (default B)")
    sp.add_argument("--planner", default="astar", choices=PLANNERS)
    sp.add_argument("--both-directions", action="store_true",
                    help="also plan goal -> start and compare the two routes")
    sp.add_argument("--raw-grid-path", action="store_true",
                    help="A*: return the 8-connected grid path itself, not its line-of-sight "
                    "shortcut (never dearer, on by default)")
    sp.add_argument("--json", action="store_true", help="print JSON instead of the table")
    sp.add_argument("--rerun", metavar="OUT.rrd", type=Path, help="write a rerun recording")
    sp.add_argument("--spawn", action="store_true", help="open a rerun viewer")
    sp.add_argument("--plot", metavar="OUT.png", type=Path, help="write a PNG of the routes")
    sp.add_argument("--seed", type=int, default=1, help="OMPL seed, >= 1 (default 1)")
    sp.add_argument("--time-budget", type=float, default=DEFAULT_TIME_BUDGET, metavar="S",
                    help=f"OMPL planning time per route (default {DEFAULT_TIME_BUDGET:g} s)")
    sp.add_argument("--snap-radius", type=float, metavar="M",
                    help="move a blocked or off-map start/goal to the nearest free cell "
                         "within this distance")

    sp = sub.add_parser("places", help="list the named places of a site")
    map_args(sp, mod=False)

    sp = sub.add_parser("costmap", help="build the costmap and save its layers")
    map_args(sp)
    sp.add_argument("--out", type=Path, metavar="COSTMAP.npz", help="write the layers (.npz)")
    sp.add_argument("--plot", type=Path, metavar="COSTMAP.png", help="write a PNG of them")

    sp = sub.add_parser("drive", help="drive one errand through a simulated crowd (closed loop)")
    _drive_args(sp)
    return p


def _drive_args(sp) -> None:
    from flowplan.closedloop import DEFAULT_MAX_TIME_S, DEFAULT_REPLAN_S, MOD_SOURCES

    sp.add_argument("--site", default=DEFAULT_SITE, help=f"site name or folder (default "
                    f"{DEFAULT_SITE!r})")
    sp.add_argument("--scene", required=True, help="a scene name of the site or a scene YAML")
    sp.add_argument("--start", default="A", help="place name or x,y in metres (default A)")
    sp.add_argument("--goal", default="B", help="place name or x,y in metres (default B)")
    sp.add_argument("--mod-source", default="none", choices=MOD_SOURCES)
    sp.add_argument("--seed", type=int, default=0, help="the crowd's seed (default 0)")
    sp.add_argument("--planner", default="astar", choices=PLANNERS)
    sp.add_argument("--replan", type=float, default=DEFAULT_REPLAN_S, metavar="S",
                    help="egomod-replan: re-predict and replan every S seconds (default "
                         f"{DEFAULT_REPLAN_S:g})")
    sp.add_argument("--max-time", type=float, default=DEFAULT_MAX_TIME_S, metavar="S",
                    help=f"time limit of the episode (default {DEFAULT_MAX_TIME_S:g} s)")
    sp.add_argument("--mean-mod", type=Path, metavar="MOD.npz",
                    help="mean: the Mean-MoD file (default <site>/mod_mean.npz)")
    sp.add_argument("--checkpoint", type=Path, metavar="CK.pt",
                    help=f"egomod*: the EgoMoD checkpoint (default <site>/{DEFAULT_CHECKPOINT})")
    sp.add_argument("--weights", nargs="+", default=[], metavar="KEY=VALUE",
                    help="cost weights of every MoD source but none, over PREDICTION_WEIGHTS "
                         "(e.g. w_flow=2); keys: " + ", ".join(CostWeights.known_keys()))
    sp.add_argument("--json", action="store_true", help="print the episode as one JSON object")
    sp.add_argument("--rerun", type=Path, metavar="OUT.rrd",
                    help="write a rerun recording of the episode (timeline: simulation time)")


# ---------------------------------------------------------------------- helpers
def _parse_point(text: str, option: str, places) -> str | tuple[float, float]:
    """A place name of ``places``, or ``"x,y"`` → (x, y) [m].

    A text without a comma is a place name (an unknown one is reported by the planner, with
    the known names); a text with a comma that is neither a place nor two numbers
    (``1,abc``, ``1,2,3``) is an error naming ``option``, the text and the places.
    """
    if text in places or "," not in text:
        return text
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:  # not numbers, or not two of them
        known = ", ".join(places) if places else "(none: this map has no places.yaml)"
        raise InvalidArgumentError(
            f"{option} {text!r}: not a place name and not x,y numbers; places: {known}"
        ) from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InvalidArgumentError(f"{option} {text!r}: the point is not finite")
    return (x, y)


def _check_inflation_radius(value: float) -> None:
    """``--inflation-radius`` before the costmap is built: finite and >= 0 m."""
    if not (math.isfinite(value) and value >= 0):
        raise InvalidArgumentError(f"--inflation-radius must be finite and >= 0 m, got {value:g}")


def _check_some_cell_free(cm: Costmap) -> None:
    """A radius that inflates every free cell away (``1e308``) leaves nothing to plan on."""
    if cm.inflation_radius > 0 and np.any(cm.inflated) and not np.any(~cm.lethal):
        raise InvalidArgumentError(
            f"--inflation-radius {cm.inflation_radius:g} m leaves no free cell on the map "
            f"(every cell lies within it of an obstacle)"
        )


def _parse_weights(items: Sequence[str], *, base: CostWeights | None = None) -> CostWeights:
    overrides = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise InvalidArgumentError(
                f"--weights expects KEY=VALUE, got {item!r}; keys: "
                + ", ".join(CostWeights.known_keys())
            )
        overrides[key.strip()] = value.strip()
    return CostWeights.from_overrides(overrides, base=base)


def _load_costmap(args) -> tuple[Costmap, str | None, str | None]:
    """``(costmap, MoD path or None, note)``; the note says when planning without flow."""
    weights = _parse_weights(args.weights, base=PREDICTION_WEIGHTS
                             if getattr(args, "clip", None) is not None else None)
    _check_inflation_radius(args.inflation_radius)
    note = None
    if args.clip is not None and args.mod is not None:
        raise InvalidArgumentError("give --mod or --clip, not both (--clip predicts the MoD)")
    if args.checkpoint is not None and args.clip is None:
        raise InvalidArgumentError("--checkpoint is for --clip (the model that reads the clip)")
    if args.clip is not None:
        mod, ck = predict_from_clip(args.map, args.clip, args.checkpoint)
        cm = Costmap.from_map(args.map, mod=mod, weights=weights,
                              inflation_radius=args.inflation_radius,
                              unknown_is_lethal=not args.unknown_free,
                              resolution=args.plan_resolution)
        _check_some_cell_free(cm)
        return cm, f"predicted from {_show(args.clip)} by {_show(ck)}", None
    if args.mod is not None and args.mod.lower() == "none":
        mod_path = None
        note = "planning without flow (--mod none)"
    elif args.mod is not None:
        mod_path = Path(args.mod)
    else:
        mod_path = default_mod_path(args.map)
        if mod_path is None:
            yaml_path, site = resolve_map_path(args.map)
            where = _show(site / "mod.npz") if site is not None else f"next to {_show(yaml_path)}"
            note = f"no MoD given and none at {where}: planning without flow"
    # The path, not the loaded MoD: from_map then names the file when it does not fit the map.
    cm = Costmap.from_map(args.map, mod=mod_path, weights=weights,
                          inflation_radius=args.inflation_radius,
                          unknown_is_lethal=not args.unknown_free,
                          resolution=args.plan_resolution)
    _check_some_cell_free(cm)
    return cm, (str(mod_path) if mod_path is not None else None), note


def predict_from_clip(map_arg, clip: Path, checkpoint: Path | None):
    """``(MoD, checkpoint path)``: EgoMoD's prediction from one clip file (``egomod predict``'s
    ``.npz``: frames, pose, and for a world-frame encoder frame_poses and ego detections)."""
    from egomod.predict import CLIP_EXTRAS, Predictor, read_clip

    if checkpoint is None:
        _, site = resolve_map_path(map_arg)
        checkpoint = site / DEFAULT_CHECKPOINT if site is not None else None
        if checkpoint is None or not checkpoint.is_file():
            where = _show(checkpoint) if checkpoint is not None else "next to the map"
            raise InvalidArgumentError(f"--clip: no EgoMoD checkpoint at {where}; give "
                                       "--checkpoint CK.pt")
    pred = Predictor.from_checkpoint(checkpoint)
    data = read_clip(clip)
    if data.get("pose") is None:
        raise InvalidArgumentError(f"{_show(clip)}: the clip stores no pose (the robot's pose "
                                   "at its end); 'egomod predict --pose' takes one")
    extra = {k: data[k] for k in CLIP_EXTRAS if k in data}
    mod = pred.predict(data.get("frames"), data["pose"], **extra)
    mod.metadata["input"] = portable_path(clip)  # as given; a shipped clip as maps/<site>/..
    return mod, checkpoint


def _collect_ompl() -> None:
    """Collect garbage so that no OMPL object outlives the planning (nanobind prints "leaked"
    lines at exit otherwise); skipped when OMPL was never imported (a collection costs ~0.1 s
    of a cold ``flowplan plan``, measured with numba loaded)."""
    if "ompl" in sys.modules:
        gc.collect()


def _one_line(text: str) -> str:
    """A message as one line: lines joined by '; ' (a YAML parser's caret lines dropped)."""
    lines = [ln.strip() for ln in str(text).splitlines()]
    return "; ".join(ln for ln in lines if ln and set(ln) != {"^"})


def _show(path) -> str:
    """A path as the user would type it: relative to the working folder when inside it."""
    if path is None:
        return "-"
    p = Path(path)
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def _note(text: str) -> None:
    print(f"{PROG}: note: {text}", file=sys.stderr)


# ---------------------------------------------------------------------- commands
def _cmd_plan(args) -> int:
    # The options first: a bad one fails before the map, the MoD or a clip is read.
    budget = check_time_budget(args.time_budget, name="--time-budget")
    seed = check_seed(args.seed, name="--seed")
    cm, mod_path, note = _load_costmap(args)
    snap = check_snap_radius(cm, args.snap_radius, name="--snap-radius")
    start = _parse_point(args.start, "--start", cm.places)
    goal = _parse_point(args.goal, "--goal", cm.places)
    pairs = [(start, goal)]
    if args.both_directions:
        pairs.append((goal, start))
    na, nb = endpoint_name(start, "a"), endpoint_name(goal, "b")
    labels = [f"{na}_to_{nb}", f"{nb}_to_{na}"]
    routes = []
    for (s, t), label in zip(pairs, labels, strict=False):
        res = plan(cm, s, t, args.planner, snap_radius=snap, time_budget=budget, seed=seed,
                   any_angle=not args.raw_grid_path)
        routes.append(Route(label, res, route_metrics(cm, res.path_xy)))
    _collect_ompl()
    src = Path(cm.source) if cm.source else None
    where = src.parent.name if src is not None and src.name == "map.yaml" else _show(src)
    title = f"{where}: " + ", ".join(
        f"{r.result.start.label} → {r.result.goal.label}" for r in routes)
    if args.rerun is not None or args.spawn:
        from flowplan import viz

        viz.save_rrd(args.rerun, cm, routes, title=title, spawn=args.spawn)
    if args.plot is not None:
        from flowplan import viz

        viz.plot_routes(args.plot, cm, routes, title=title)
    if args.json:
        doc = {
            "map": cm.source,
            "mod": mod_path,
            "weights": cm.weights.to_dict(),
            "inflation_radius": cm.inflation_radius,
            "routes": {r.label: {**r.result.to_dict(), "metrics": r.metrics.to_dict()}
                       for r in routes},
        }
        print(json.dumps(doc, indent=2))
    else:
        flow = f"MoD {_show(mod_path)}" if mod_path else "no MoD"
        radius = (cm.fine or cm).inflation_radius
        at = (f", planned at {cm.grid.resolution:g} m cells" if cm.fine is not None else "")
        print(f"map {_show(cm.source)}, {flow}, inflation {radius:g} m{at}")
        print(format_table(routes))
        for r in routes:
            for e in (r.result.start, r.result.goal):
                if e.snapped_m > 0:
                    _note(f"{e.label} snapped {e.snapped_m:.2f} m to cell {e.cell}")
        for path in (args.rerun, args.plot):
            if path is not None:
                print(f"wrote {path}")
    if note:  # only once planning succeeded: an error stays the one line on stderr
        _note(note)
    return 0


def _cmd_places(args) -> int:
    from egomod.maps import load_places

    _, site = resolve_map_path(args.map)
    if site is None or not (site / "places.yaml").is_file():
        where = site if site is not None else args.map
        raise InvalidArgumentError(f"{where} has no places.yaml")
    places = load_places(site / "places.yaml")
    width = max((len(n) for n in places), default=4)
    print(f"{'name'.ljust(width)}  {'x [m]':>7}  {'y [m]':>7}  description")
    for name, p in places.items():
        print(f"{name.ljust(width)}  {p.x:7.2f}  {p.y:7.2f}  {p.description}")
    return 0


def _cmd_costmap(args) -> int:
    if args.out is None and args.plot is None:
        raise InvalidArgumentError("costmap needs --out COSTMAP.npz and/or --plot COSTMAP.png")
    cm, mod_path, note = _load_costmap(args)
    if args.out is not None:
        save_costmap(args.out, cm, mod_path=mod_path)
        print(f"wrote {args.out}")
    if args.plot is not None:
        from flowplan import viz

        viz.plot_costmap(args.plot, cm, title=f"{_show(cm.source)}: {cm.summary()}")
        print(f"wrote {args.plot}")
    print(cm.summary())
    if note:
        _note(note)
    return 0


def _cmd_drive(args) -> int:
    from flowplan.closedloop import Errand, check_options, run_episode

    check_options(args.mod_source, args.planner, args.replan, args.max_time, args.seed)
    weights = _parse_weights(args.weights, base=PREDICTION_WEIGHTS)
    from egomod.maps import Site

    site = Site.load(args.site)
    errand = Errand(_parse_point(args.start, "--start", site.places),
                    _parse_point(args.goal, "--goal", site.places))
    res = run_episode(site, args.scene, errand, args.mod_source, seed=args.seed,
                      planner=args.planner, replan_s=args.replan, max_time_s=args.max_time,
                      mean_mod=args.mean_mod, checkpoint=args.checkpoint, weights=weights)
    gc.collect()
    if args.rerun is not None:
        from flowplan.closedloop_viz import save_episode_rrd

        save_episode_rrd(args.rerun, site, res)
    s = res.summary
    if args.json:
        print(json.dumps(s))
    else:
        ttg = f"{s['time_to_goal_s']:.1f} s" if s["success"] else "timeout"
        print(f"{s['site']}/{s['scene']} {errand.label} mod={s['mod_source']} seed={s['seed']}: "
              f"{ttg}, {s['path_length_m']:.1f} m, encounters <0.5 m {s['encounters_0_5m']} "
              f"({s['encounter_time_0_5m_s']:.1f} s), <1.0 m {s['encounters_1_0m']}, against "
              f"the flow {s['against_flow_m']:.1f} m, collisions {s['collisions']}, "
              f"replans {s['replans']}")
        if args.rerun is not None:
            print(f"wrote {args.rerun}")
    return 0


def save_costmap(path: str | Path, cm: Costmap, *, mod_path: str | None = None) -> Path:
    """Write the costmap's layers to one ``.npz`` (atomically) with a JSON header.

    Arrays: ``occupied``, ``unknown``, ``obstacles``, ``inflated``, ``lethal`` (bool, rows ×
    cols), ``flow_norm``, ``kappa`` (rows × cols), ``field`` (rows × cols × 3),
    ``multipliers`` and ``edge_costs`` (rows × cols × 8, inf = no move). The header holds the
    grid, the weights, the inflation radius, the sources and the git SHA.
    """
    header = {
        "format": "flowplan.costmap",
        "version": 1,
        "grid": cm.grid.to_dict(),
        "weights": cm.weights.to_dict(),
        "inflation_radius": cm.inflation_radius,
        "unknown_is_lethal": cm.unknown_is_lethal,
        "flow_scale": cm.flow_scale,
        "map": cm.source,
        "mod": mod_path,
        "move_order": "k = 0..7: heading k*pi/4 from +x (E, NE, N, NW, W, SW, S, SE)",
        "git_sha": git_sha(),
    }
    arrays = {name: getattr(cm, name) for name in
              ("occupied", "unknown", "obstacles", "inflated", "lethal", "flow_norm", "kappa",
               "field", "multipliers", "edge_costs")}
    path = Path(path)
    with atomic_write(path) as fh:
        np.savez_compressed(fh, header=np.array(json.dumps(header)), **arrays)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 ok, 2 bad input)."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
        command = {"plan": _cmd_plan, "places": _cmd_places, "costmap": _cmd_costmap,
                   "drive": _cmd_drive}
        return command[args.command](args)
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    except (_ArgumentError, FlowPlanError, EgoModError) as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output folder that does not exist, a full disk, ...
        name = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"{PROG}: error: cannot write or read{name}: {_one_line(exc.strerror or exc)}",
              file=sys.stderr)
        return 2
    finally:
        _collect_ompl()


if __name__ == "__main__":
    sys.exit(main())
