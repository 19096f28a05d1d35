"""Plots of Maps of Dynamics (matplotlib). The only module of :mod:`egomod` that draws.

Everything here takes results (a :class:`~egomod.mod.MapOfDynamics`, arrays) and returns a
figure or writes a PNG; nothing in the numerical modules imports matplotlib.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from egomod.io import atomic_write
from egomod.mod import MapOfDynamics


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)  # headless: robots and CI have no display
    import matplotlib.pyplot as plt

    return plt


def plot_mod(
    mod: MapOfDynamics,
    *,
    occupied: np.ndarray | None = None,
    title: str | None = None,
    max_arrows: int = 1600,
    axes=None,
):
    """A three-panel figure: flow, dominant direction (arrows), entropy.

    Parameters
    ----------
    mod
        The map to draw; all panels use its grid (x right, y up, metres).
    occupied
        Optional bool ``(rows, cols)`` obstacle mask on the same grid, drawn in dark grey.
    title
        Figure title (default: the MoD's ``metadata["source"]``).
    max_arrows
        Arrows are drawn on every k-th valid cell so that at most this many appear.
    axes
        Three matplotlib axes to draw into (default: a new figure).

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    g = mod.grid
    ext = g.extent
    aspect = (ext[3] - ext[2]) / max(ext[1] - ext[0], 1e-9)
    width = 15.0
    if axes is None:
        fig, axes = plt.subplots(1, 3, figsize=(width, max(3.0, width / 3 * aspect + 1.0)),
                                 constrained_layout=True)
    else:
        fig = axes[0].figure
    flow = np.where(mod.valid, mod.flow, np.nan)
    ent = np.where(mod.valid, mod.entropy, np.nan)
    X, Y = g.cell_centers()
    for ax in axes:
        ax.set_facecolor("#f4f4f4")
        if occupied is not None:
            ax.imshow(np.where(occupied, 1.0, np.nan), origin="lower", extent=ext,
                      cmap="Greys", vmin=0, vmax=1.4, interpolation="nearest")
        ax.set_xlabel("x [m]")
        ax.set_aspect("equal")
    axes[0].set_ylabel("y [m]")
    im = axes[0].imshow(flow, origin="lower", extent=ext, cmap="viridis", interpolation="nearest")
    fig.colorbar(im, ax=axes[0], shrink=0.8, label="flow [detections / cell]")
    axes[0].set_title("flow F")
    im = axes[2].imshow(ent, origin="lower", extent=ext, cmap="magma", vmin=0,
                        vmax=mod.max_entropy, interpolation="nearest")
    fig.colorbar(im, ax=axes[2], shrink=0.8, label="entropy E [nats]")
    axes[2].set_title(f"entropy E (max log {mod.bins} = {mod.max_entropy:.2f})")
    vi, vj = np.nonzero(mod.valid)
    step = max(1, int(np.ceil(np.sqrt(len(vi) / max_arrows)))) if len(vi) else 1
    keep = (vi % step == 0) & (vj % step == 0)
    vi, vj = vi[keep], vj[keep]
    if len(vi):
        conf = 1.0 - mod.entropy[vi, vj] / mod.max_entropy  # 1 = one clear direction
        q = axes[1].quiver(X[vi, vj], Y[vi, vj], mod.direction[vi, vj, 0],
                           mod.direction[vi, vj, 1], conf, cmap="coolwarm_r", clim=(0, 1),
                           angles="xy", scale_units="xy", scale=1.0 / (g.resolution * step * 0.9),
                           width=0.004)
        fig.colorbar(q, ax=axes[1], shrink=0.8, label="1 − E / log B")
    axes[1].set_xlim(ext[0], ext[1])
    axes[1].set_ylim(ext[2], ext[3])
    axes[1].set_title("dominant direction D")
    label = title if title is not None else f"Map of Dynamics ({mod.metadata.get('source')})"
    if len(fig.axes) > 6:  # part of a bigger figure: title the row, not the figure
        axes[0].set_ylabel(f"{label}\ny [m]")
    else:
        fig.suptitle(label)
    return fig


def plot_mod_rows(mods, labels, *, occupied: np.ndarray | None = None, title: str = ""):
    """One row of :func:`plot_mod` panels per MoD (e.g. ground truth vs a camera pipeline)."""
    plt = _pyplot()
    g = mods[0].grid
    ext = g.extent
    aspect = (ext[3] - ext[2]) / max(ext[1] - ext[0], 1e-9)
    width = 15.0
    fig, axes = plt.subplots(len(mods), 3, squeeze=False, constrained_layout=True,
                             figsize=(width, len(mods) * max(3.0, width / 3 * aspect + 0.6)))
    for row, mod, label in zip(axes, mods, labels, strict=True):
        plot_mod(mod, occupied=occupied, title=label, axes=row)
    fig.suptitle(title)
    return fig


def save_figure(fig, path: str | os.PathLike, *, dpi: int = 110) -> Path:
    """Write a figure as PNG atomically and close it; returns the path."""
    plt = _pyplot()
    path = Path(path)
    with atomic_write(path) as fh:
        fig.savefig(fh, format="png", dpi=dpi)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------- rerun
def save_rrd_stream(rec, stream, path: str | os.PathLike) -> Path:
    """Flush a recording's binary stream (``rec.binary_stream()``) into ``path`` atomically
    (temp file + rename) and disconnect the recording; returns the path."""
    rec.flush()
    data = stream.read()
    rec.disconnect()
    path = Path(path)
    with atomic_write(path) as fh:
        fh.write(data)
    return path


def save_episode_rrd(path: str | os.PathLike, episode, *, application_id: str = "egomod") -> Path:
    """Log an :class:`~egomod.sim.preview.Episode` to a ``.rrd`` file (atomically).

    Entity tree: ``world/map/occupancy`` (static), ``world/agents`` (points coloured per
    agent), ``world/robot`` (position and heading arrow), ``world/robot/fov`` (the field of
    view as an image), ``camera/rgb`` (the egocentric frame), all on the ``sim_time``
    timeline.
    """
    import rerun as rr
    import rerun.blueprint as rrb

    from egomod.sim.camera import yaw_from_pose
    from egomod.sim.render import agent_colours

    g = episode.grid
    xmin, ymin, xmax, ymax = g.bounds
    bp = rrb.Blueprint(rrb.Horizontal(
        # origin "/" so that the y-mirror on /world applies inside the view
        rrb.Spatial2DView(name=f"{episode.site} / {episode.scene} (top-down)", origin="/",
                          contents=["+ /world", "+ /world/**"],
                          visual_bounds=rrb.VisualBounds2D(x_range=[xmin, xmax],
                                                           y_range=[-ymax, -ymin])),
        rrb.Spatial2DView(name=f"robot camera on {episode.route}", origin="/camera"),
        column_shares=[3, 2]), collapse_panels=True)
    rec = rr.RecordingStream(application_id)
    stream = rec.binary_stream()
    rec.send_blueprint(bp)
    # rerun's 2-D views put +y down; mirror the world so the map reads with y up.
    rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
    grid_tf = rr.Transform3D(translation=[g.origin[0], g.origin[1], 0.0],
                             scale=[g.resolution, g.resolution, 1.0])
    occ = np.where(episode.occupied[..., None], 60, 235).astype(np.uint8).repeat(3, axis=-1)
    rec.log("world/map/occupancy", grid_tf, static=True)
    rec.log("world/map/occupancy", rr.Image(occ, draw_order=-10.0), static=True)
    rec.log("world/robot/fov", grid_tf, static=True)
    for k, t in enumerate(episode.times):
        rec.set_time("sim_time", duration=float(t))
        ids, xy = episode.agents[k]
        rec.log("world/agents", rr.Points2D(xy, radii=0.25, colors=agent_colours(ids),
                                            labels=[str(i) for i in ids], draw_order=5.0))
        pose = episode.poses[k]
        yaw = float(yaw_from_pose(pose))
        rec.log("world/robot", rr.Points2D([pose[:2]], radii=0.3, colors=(20, 20, 20),
                                           draw_order=6.0))
        rec.log("world/robot/heading", rr.Arrows2D(origins=[pose[:2]],
                                                   vectors=[[np.cos(yaw), np.sin(yaw)]],
                                                   colors=(220, 30, 30), draw_order=7.0))
        fov = np.zeros((*g.shape, 4), dtype=np.uint8)
        fov[episode.fov[k]] = (255, 200, 0, 90)
        rec.log("world/robot/fov", rr.Image(fov, draw_order=-5.0))
        rec.log("camera/rgb", rr.Image(episode.frames[k]))
    return save_rrd_stream(rec, stream, path)


def save_mod_rrd(path: str | os.PathLike, mod: MapOfDynamics, *, frames=None,
                 occupied: np.ndarray | None = None, application_id: str = "egomod") -> Path:
    """Log a MoD (and the clip it was predicted from) to a ``.rrd`` file, atomically.

    Entities: ``world/mod/flow``, ``world/mod/entropy`` (images on the grid),
    ``world/mod/direction`` (arrows coloured by 1 − E/log B), ``clip/rgb`` (the frames on a
    ``frame`` timeline).
    """
    import matplotlib
    import rerun as rr

    g = mod.grid
    rec = rr.RecordingStream(application_id)
    stream = rec.binary_stream()
    rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
    tf = rr.Transform3D(translation=[g.origin[0], g.origin[1], 0.0],
                        scale=[g.resolution, g.resolution, 1.0])

    def rgba(values, cmap, vmax):
        c = matplotlib.colormaps[cmap](np.clip(values / max(vmax, 1e-12), 0, 1))
        c[..., 3] = np.where(mod.valid, 1.0, 0.0)
        return (c * 255).astype(np.uint8)

    for name, img, order in (
        ("world/mod/flow", rgba(mod.flow, "viridis", float(mod.flow.max(initial=0))), -20.0),
        ("world/mod/entropy", rgba(mod.entropy, "magma", mod.max_entropy), -25.0),
    ):
        rec.log(name, tf, static=True)
        rec.log(name, rr.Image(img, draw_order=order), static=True)
    if occupied is not None:
        occ = np.where(occupied[..., None], 60, 235).astype(np.uint8).repeat(3, axis=-1)
        rec.log("world/map/occupancy", tf, static=True)
        rec.log("world/map/occupancy", rr.Image(occ, draw_order=-30.0), static=True)
    ii, jj = np.nonzero(mod.valid)
    if len(ii):
        x, y = g.cell_to_world(ii, jj)
        d = mod.direction[ii, jj] * 0.8 * g.resolution
        conf = 1.0 - mod.entropy[ii, jj] / mod.max_entropy
        colors = (matplotlib.colormaps["coolwarm_r"](conf)[:, :3] * 255).astype(np.uint8)
        rec.log("world/mod/direction",
                rr.Arrows2D(origins=np.stack([x, y], 1) - d / 2, vectors=d, colors=colors),
                static=True)
    if frames is not None:
        for k, f in enumerate(frames):
            rec.set_time("frame", sequence=k)
            rec.log("clip/rgb", rr.Image(f))
    return save_rrd_stream(rec, stream, path)
