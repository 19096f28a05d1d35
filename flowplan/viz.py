"""All of flowplan's drawing: rerun recordings and matplotlib figures (nothing else logs or plots).

rerun entity tree (world frame, metres)::

    world                          Transform3D mirroring y (rerun's 2D views are y-down)
    world/map/occupancy            Image: free / occupied / unknown / inflation zone
    world/mod/flow                 Image: normalised flow f̂ (transparent where 0)
    world/mod/entropy              Image: entropy / log B on valid cells
    world/mod/direction            Arrows2D: dominant direction, coloured by confidence κ
    world/cost/flow_layer          Image: worst-case multiplier max_k m(c, α_k)
    world/places                   Points2D with labels
    world/plan/<A_to_B>/path       LineStrips2D: the route
    world/plan/<A_to_B>/endpoints  Points2D: start and goal
    world/plan/<A_to_B>/metrics    TextDocument (markdown): planner, length, cost, ...
    world/plan/summary             TextDocument: the comparison table

Everything is logged ``static=True`` (a plan is not a time series). Each grid image carries
its own Transform3D (translation = grid origin, scale = resolution), and its pixel rows are
in GridSpec order (row 0 = lowest y), so a pixel covers exactly its cell in world metres.
The blueprint (built in code, :func:`blueprint`) shows the routes over the flow map, the cost
layer, the entropy and the metrics.
"""

from __future__ import annotations

import io
import os
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from egomod.io import atomic_write
from egomod.viz import save_rrd_stream
from flowplan.costmap import Costmap
from flowplan.errors import ViewerError
from flowplan.metrics import Route

__all__ = [
    "ROUTE_COLORS",
    "blueprint",
    "log_to_rerun",
    "plot_costmap",
    "plot_routes",
    "save_rrd",
]

ROUTE_COLORS = ((205, 30, 140), (245, 125, 0), (40, 90, 220), (20, 150, 70))
"""RGB of the 1st, 2nd, ... route (A→B magenta, B→A orange)."""

_FREE = (246, 246, 246)
_OCCUPIED = (55, 55, 60)
_UNKNOWN = (165, 165, 170)
_INFLATED = (205, 205, 218)
_MAX_ARROWS = 6000


# ====================================================================== colours
def _cmap(name: str, values: np.ndarray) -> np.ndarray:
    """``values`` in [0, 1] → uint8 RGBA through a matplotlib colormap."""
    from matplotlib import colormaps

    return (colormaps[name](np.clip(values, 0.0, 1.0)) * 255).astype(np.uint8)


def occupancy_rgb(cm: Costmap) -> np.ndarray:
    """``(rows, cols, 3)`` uint8 picture of the lethal layers (GridSpec row order)."""
    img = np.empty((*cm.shape, 3), np.uint8)
    img[:] = _FREE
    img[cm.inflated] = _INFLATED
    img[cm.unknown] = _UNKNOWN
    img[cm.occupied] = _OCCUPIED
    return img


def _flow_rgba(cm: Costmap) -> np.ndarray:
    rgba = _cmap("YlGn", 0.1 + 0.75 * cm.flow_norm)
    rgba[..., 3] = np.where(cm.flow_norm > 0, (90 + 150 * cm.flow_norm), 0).astype(np.uint8)
    return rgba


def _entropy_rgba(cm: Costmap) -> np.ndarray:
    rgba = np.zeros((*cm.shape, 4), np.uint8)
    if cm.mod is not None:
        rho = cm.mod.entropy / np.log(cm.mod.bins)
        rgba = _cmap("YlOrRd", 0.15 + 0.85 * rho)
        rgba[..., 3] = np.where(cm.mod.valid, 230, 0).astype(np.uint8)
    return rgba


def worst_multiplier(cm: Costmap) -> np.ndarray:
    """``(rows, cols)`` ``max_k m(c, α_k)``: the flow layer's worst case per cell."""
    return cm.multipliers.max(axis=-1)


def _cost_rgba(cm: Costmap) -> np.ndarray:
    worst = worst_multiplier(cm)
    top = max(float(worst.max()), 1.0 + 1e-9)
    rgba = _cmap("viridis", (worst - 1.0) / (top - 1.0))
    rgba[cm.lethal] = (*_OCCUPIED, 255)
    rgba[cm.inflated] = (*_INFLATED, 255)
    return rgba


def _kappa_rgb(kappa: np.ndarray) -> np.ndarray:
    return _cmap("RdBu", kappa)[..., :3]


def _arrows(cm: Costmap):
    """``(origins, vectors, kappa)`` of the dominant-direction arrows (valid cells)."""
    if cm.mod is None:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)
    ii, jj = np.nonzero(cm.mod.valid)
    step = max(1, int(np.ceil(np.sqrt(len(ii) / _MAX_ARROWS))))
    if step > 1:  # thin out on big maps: keep every step-th row and column
        keep = (ii % step == 0) & (jj % step == 0)
        ii, jj = ii[keep], jj[keep]
    x, y = cm.grid.cell_to_world(ii, jj)
    d = cm.mod.direction[ii, jj]
    length = 0.8 * cm.grid.resolution * step
    origins = np.stack([x, y], axis=1) - 0.5 * length * d
    return origins, length * d, cm.kappa[ii, jj]


# ====================================================================== rerun
def blueprint(cm: Costmap, routes: Sequence[Route] = ()):
    """The rerun blueprint: routes over the flow map | cost layer, entropy, metrics."""
    import rerun.blueprint as rrb

    xmin, ymin, xmax, ymax = cm.grid.bounds
    # The view shows world/ through its y-mirror: screen y = -world y.
    bounds = rrb.VisualBounds2D(x_range=[xmin, xmax], y_range=[-ymax, -ymin])
    plans = ["+ /world/plan/**"]
    main = rrb.Spatial2DView(
        name="Routes on the Map of Dynamics",
        origin="/",
        contents=["+ /world", "+ /world/map/**", "+ /world/mod/flow",
                  "+ /world/mod/direction", "+ /world/places/**", *plans],
        visual_bounds=bounds,
    )
    cost = rrb.Spatial2DView(
        name="Cost: worst-case flow multiplier",
        origin="/",
        contents=["+ /world", "+ /world/cost/**", *plans],
        visual_bounds=bounds,
    )
    entropy = rrb.Spatial2DView(
        name="Entropy / log B, direction by confidence",
        origin="/",
        contents=["+ /world", "+ /world/map/**", "+ /world/mod/entropy",
                  "+ /world/mod/direction"],
        visual_bounds=bounds,
    )
    docs = [rrb.TextDocumentView(name="Comparison", origin="/world/plan/summary")]
    docs += [rrb.TextDocumentView(name=r.label.replace("_", " "),
                                  origin=f"/world/plan/{r.label}/metrics") for r in routes]
    side = rrb.Vertical(cost, entropy, rrb.Tabs(*docs), row_shares=[2, 2, 2])
    return rrb.Blueprint(rrb.Horizontal(main, side, column_shares=[3, 2]),
                         collapse_panels=True)


def _grid_transform(rr, cm: Costmap):
    x0, y0 = cm.grid.origin
    r = cm.grid.resolution
    return rr.Transform3D(translation=[x0, y0, 0.0], scale=[r, r, 1.0])


def _metrics_markdown(route: Route) -> str:
    res, m = route.result, route.metrics
    return "\n".join([
        f"### {res.start.label} → {res.goal.label}",
        "",
        "| metric | value |",
        "|---|---|",
        f"| planner | {res.planner} |",
        f"| length | {m.length_m:.2f} m |",
        f"| cost | {m.cost:.2f} |",
        f"| mean multiplier | {m.mean_multiplier:.3f} |",
        f"| against flow | {m.against_flow_m:.2f} m ({100 * m.against_flow_share:.1f} %) |",
        f"| with flow | {m.with_flow_m:.2f} m |",
        f"| flow crossed ∫f̂ ds | {m.flow_crossed:.2f} m |",
        f"| planning time | {1e3 * res.planning_time_s:.1f} ms |",
        f"| expanded | {res.expanded} |",
    ])


def _summary_markdown(routes: Sequence[Route]) -> str:
    lines = ["| direction | planner | length [m] | cost | against flow | time [ms] |",
             "|---|---|---|---|---|---|"]
    for r in routes:
        res, m = r.result, r.metrics
        lines.append(f"| {res.start.label} → {res.goal.label} | {res.planner} | "
                     f"{m.length_m:.2f} | {m.cost:.2f} | {100 * m.against_flow_share:.1f} % | "
                     f"{1e3 * res.planning_time_s:.1f} |")
    return "\n".join(lines)


def log_to_rerun(rec, cm: Costmap, routes: Sequence[Route] = (), *, title: str | None = None):
    """Log the costmap, MoD, places and ``routes`` to the recording stream ``rec``."""
    import rerun as rr

    rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
    layers = [
        ("world/map/occupancy", occupancy_rgb(cm), -30.0),
        ("world/cost/flow_layer", _cost_rgba(cm), -20.0),
    ]
    if cm.mod is not None:
        layers += [("world/mod/flow", _flow_rgba(cm), -25.0),
                   ("world/mod/entropy", _entropy_rgba(cm), -25.0)]
    for path, img, order in layers:
        rec.log(path, _grid_transform(rr, cm), static=True)
        rec.log(path, rr.Image(img, draw_order=order), static=True)
    origins, vectors, kappa = _arrows(cm)
    if len(origins):
        rec.log("world/mod/direction",
                rr.Arrows2D(origins=origins, vectors=vectors, colors=_kappa_rgb(kappa),
                            radii=0.025 * cm.grid.resolution / 0.3, draw_order=5.0),
                static=True)
    if cm.places:
        names = list(cm.places)
        pos = np.array([[cm.places[n].x, cm.places[n].y] for n in names])
        rec.log("world/places",
                rr.Points2D(pos, labels=names, show_labels=True, radii=0.12,
                            colors=(20, 20, 20), draw_order=20.0),
                static=True)
    for k, route in enumerate(routes):
        color = ROUTE_COLORS[k % len(ROUTE_COLORS)]
        base = f"world/plan/{route.label}"
        res = route.result
        rec.log(f"{base}/path",
                rr.LineStrips2D([res.path_xy], colors=[color], radii=0.07,
                                labels=[f"{res.start.label}→{res.goal.label}"],
                                draw_order=10.0),
                static=True)
        rec.log(f"{base}/endpoints",
                rr.Points2D([res.path_xy[0], res.path_xy[-1]], colors=[color, color],
                            radii=[0.16, 0.1], draw_order=11.0),
                static=True)
        rec.log(f"{base}/metrics", rr.TextDocument(_metrics_markdown(route),
                                                   media_type=rr.MediaType.MARKDOWN),
                static=True)
    if routes:
        text = (f"### {title}\n\n" if title else "") + _summary_markdown(routes)
        rec.log("world/plan/summary", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN),
                static=True)


def save_rrd(
    path: str | os.PathLike,
    cm: Costmap,
    routes: Sequence[Route] = (),
    *,
    title: str | None = None,
    spawn: bool = False,
    application_id: str = "flowplan",
) -> Path | None:
    """Write a ``.rrd`` recording (atomically) and/or spawn a viewer with the same content.

    Parameters
    ----------
    path
        The ``.rrd`` file, or None to only spawn a viewer.
    spawn
        Also start a rerun viewer (a separate process) and stream the recording to it.

    Returns
    -------
    pathlib.Path or None
        ``path`` when a file was written.
    """
    import rerun as rr

    bp = blueprint(cm, routes)
    out = None
    if path is not None:
        rec = rr.RecordingStream(application_id)
        stream = rec.binary_stream()
        rec.send_blueprint(bp)
        log_to_rerun(rec, cm, routes, title=title)
        out = save_rrd_stream(rec, stream, path)
    if spawn:
        exe = _rerun_executable()
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                     or os.environ.get("WAYLAND_DISPLAY")):
            raise ViewerError(
                "cannot open a rerun viewer: no display (DISPLAY/WAYLAND_DISPLAY unset); "
                "write a file with --rerun OUT.rrd and open it where there is one "
                "(rerun OUT.rrd)"
            )
        rec = rr.RecordingStream(application_id)
        try:
            rr.spawn(recording=rec, executable_path=exe, default_blueprint=bp)
            log_to_rerun(rec, cm, routes, title=title)
            rec.flush()
        except RuntimeError as exc:  # rerun's message is many lines; keep the first
            first = next((ln for ln in str(exc).splitlines() if ln.strip()), "")
            raise ViewerError(f"could not reach the rerun viewer: {first.strip()}") from exc
        finally:
            rec.disconnect()
    return out


def _rerun_executable() -> str:
    """The ``rerun`` viewer: on PATH, else next to this Python (an unactivated venv)."""
    found = shutil.which("rerun")
    if found:
        return found
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file():
        return str(beside)
    raise ViewerError(
        "cannot open a rerun viewer: no 'rerun' executable on PATH or next to "
        f"{sys.executable} (rerun-sdk installs it); write a file with --rerun OUT.rrd instead"
    )


# ====================================================================== matplotlib
def _draw_base(ax, cm: Costmap, *, flow: bool = True, arrows: bool = True):
    ax.imshow(occupancy_rgb(cm), origin="lower", extent=cm.grid.extent, interpolation="nearest")
    if flow and cm.mod is not None:
        ax.imshow(_flow_rgba(cm), origin="lower", extent=cm.grid.extent,
                  interpolation="nearest")
    if arrows and cm.mod is not None:
        o, v, kappa = _arrows(cm)
        if len(o):
            ax.quiver(o[:, 0], o[:, 1], v[:, 0], v[:, 1], kappa, cmap="RdBu", clim=(0, 1),
                      angles="xy", scale_units="xy", scale=1.0, width=0.0025,
                      headwidth=4, headlength=4, alpha=0.9)
    if cm.places:
        for name, p in cm.places.items():
            ax.plot(p.x, p.y, "o", color="k", ms=3, zorder=6)
            ax.annotate(name, (p.x, p.y), xytext=(3, 3), textcoords="offset points",
                        fontsize=7, zorder=7)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")


def _save_figure(fig, path: str | os.PathLike) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130, bbox_inches="tight")
    out = Path(path)
    with atomic_write(out) as fh:
        fh.write(buf.getvalue())
    return out


def plot_routes(
    path: str | os.PathLike, cm: Costmap, routes: Sequence[Route], *, title: str | None = None
) -> Path:
    """A PNG of the map, the flow, the direction arrows (coloured by κ) and the routes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    rows, cols = cm.shape
    aspect = rows / max(cols, 1)
    fig, ax = plt.subplots(figsize=(9.0, max(3.5, 9.0 * aspect * 0.85)))
    _draw_base(ax, cm)
    for k, route in enumerate(routes):
        res, m = route.result, route.metrics
        color = np.array(ROUTE_COLORS[k % len(ROUTE_COLORS)]) / 255.0
        ax.plot(res.path_xy[:, 0], res.path_xy[:, 1], "-", color=color, lw=2.4, zorder=5,
                label=f"{res.start.label} → {res.goal.label} ({res.planner}): "
                      f"{m.length_m:.1f} m, cost {m.cost:.1f}, "
                      f"{100 * m.against_flow_share:.0f} % against flow")
        ax.plot(*res.path_xy[0], "o", color=color, ms=7, zorder=6)
    if routes:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), fontsize=8, frameon=False)
    if cm.mod is not None:
        sm = ScalarMappable(norm=Normalize(0, 1), cmap="RdBu")
        fig.colorbar(sm, ax=ax, fraction=0.03, pad=0.02, label="direction confidence κ")
    ax.set_title(title or "flowplan routes")
    out = _save_figure(fig, path)
    plt.close(fig)
    return out


def plot_costmap(path: str | os.PathLike, cm: Costmap, *, title: str | None = None) -> Path:
    """A PNG of the cost layers: lethal/inflation, normalised flow f̂, worst multiplier."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, cols = cm.shape
    wide = cols >= rows
    fig, axes = plt.subplots(1 if wide else 3, 3 if wide else 1,
                             figsize=(15, 4.2) if wide else (6, 14), squeeze=False)
    axes = axes.ravel()
    _draw_base(axes[0], cm, flow=False, arrows=False)
    axes[0].set_title(f"lethal: occupancy + inflation {cm.inflation_radius:g} m")
    _draw_base(axes[1], cm, flow=True, arrows=True)
    axes[1].set_title(f"flow f̂ (1 = {cm.flow_scale:g} detections), arrows by κ")
    worst = np.ma.masked_where(cm.lethal, worst_multiplier(cm))
    axes[2].imshow(occupancy_rgb(cm), origin="lower", extent=cm.grid.extent,
                   interpolation="nearest")
    im = axes[2].imshow(worst, origin="lower", extent=cm.grid.extent, cmap="viridis",
                        interpolation="nearest", vmin=1.0)
    fig.colorbar(im, ax=axes[2], fraction=0.03, pad=0.02, label="max_k m(c, α_k)")
    axes[2].set_title("flow layer: worst-case multiplier")
    axes[2].set_aspect("equal")
    axes[2].set_xlabel("x [m]")
    if title:
        fig.suptitle(title, fontsize=10)
    out = _save_figure(fig, path)
    plt.close(fig)
    return out
