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

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    g = mod.grid
    ext = g.extent
    aspect = (ext[3] - ext[2]) / max(ext[1] - ext[0], 1e-9)
    width = 15.0
    fig, axes = plt.subplots(1, 3, figsize=(width, max(3.0, width / 3 * aspect + 1.0)),
                             constrained_layout=True)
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
    fig.suptitle(title if title is not None else f"Map of Dynamics ({mod.metadata.get('source')})")
    return fig


def save_figure(fig, path: str | os.PathLike, *, dpi: int = 110) -> Path:
    """Write a figure as PNG atomically and close it; returns the path."""
    plt = _pyplot()
    path = Path(path)
    with atomic_write(path) as fh:
        fig.savefig(fh, format="png", dpi=dpi)
    plt.close(fig)
    return path
