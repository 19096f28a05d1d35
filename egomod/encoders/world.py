"""World-frame tokens: a ``g × g`` grid of tokens laid over the site map.

The world-frame encoders (:mod:`~egomod.encoders.detections`, :mod:`~egomod.encoders.egoflow`)
put what the robot saw during a clip where it happened, in the world frame: token ``(ti, tj)``
holds the evidence from map rows ``[⌊ti·H/g⌋, ⌊(ti+1)·H/g⌋)`` and columns ``[⌊tj·W/g⌋,
⌊(tj+1)·W/g⌋)`` of the site grid ``(H, W)`` (row 0 = lowest y), token ``n = ti·g + tj``.
That is exactly the region the EgoMoD decoder draws token ``n`` onto (it reshapes the tokens
to ``g × g`` and resizes to ``(H, W)``), so a token's evidence lands on its own part of the
map, and the transformer carries it along the site's circulation to the parts the robot did
not see. (The issue asked for "a grid around the robot"; a grid over the site is the same
world-frame evidence with the robot somewhere on it, and keeps the decoder aligned.)

Every world encoder ends its channels with the same two (:data:`CONTEXT_CHANNELS`): the share
of the token's free cells the camera saw during the clip and the share of the clip's frames
the robot was in the token. (Where a token is, the network knows from its learned positional
embedding.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from egomod.errors import InvalidArgumentError

CONTEXT_CHANNELS: tuple[tuple[str, str], ...] = (
    ("seen", "share of the token's free cells inside the camera's view at the clip's first, "
             "middle or last frame [0..1]"),
    ("robot", "share of the clip's frames at which the robot was inside the token [0..1]"),
)

SEEN_FRAMES = (0, 0.5, 1.0)
"""Where in the clip (fraction of its frames) the view is taken for the ``seen`` channel."""


@dataclass
class WorldTokens:
    """The token layout over one site and its per-clip context channels.

    Parameters
    ----------
    site : str or path
        The site (name or folder) the robot is localised in.
    g : int
        Tokens per side; ``N = g·g``.

    Attributes
    ----------
    grid : GridSpec
        The site map's grid.
    cell_token : ndarray of int64, shape (H, W)
        The token of every map cell.
    free : ndarray of bool, shape (H, W)
        Free cells of the map.
    """

    site: Any
    g: int
    grid: Any = field(init=False)
    cell_token: np.ndarray = field(init=False, repr=False)
    free: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        from egomod.maps import Site
        from egomod.sim.camera import CameraConfig
        from egomod.sim.render import walls_and_solids

        if not (isinstance(self.g, int) and not isinstance(self.g, bool) and self.g >= 1):
            raise InvalidArgumentError(f"token grid side must be an integer >= 1, got {self.g!r}")
        site = Site.load(self.site)
        self.grid = site.occupancy.grid
        h, w = self.grid.shape
        if self.g > min(h, w):
            raise InvalidArgumentError(f"a {self.g} x {self.g} token grid is finer than the "
                                       f"site map ({h} x {w} cells)")
        rows = (np.arange(h) * self.g) // h
        cols = (np.arange(w) * self.g) // w
        self.cell_token = rows[:, None] * self.g + cols[None, :]
        self.free = ~site.occupancy.occupied
        self._free_per_token = np.bincount(self.cell_token[self.free], minlength=self.tokens)
        self.camera = CameraConfig.for_site(site.directory)
        self.walls, _, _ = walls_and_solids(site.geometry)

    @property
    def tokens(self) -> int:
        return self.g * self.g

    def token_of(self, x, y) -> np.ndarray:
        """Token index of world points ``(x, y)`` [m] (int64, −1 off the map)."""
        i, j = self.grid.world_to_cell(x, y)
        inside = self.grid.in_bounds(i, j)
        out = np.full(np.shape(i), -1, dtype=np.int64)
        out[inside] = self.cell_token[i[inside], j[inside]]
        return out

    def heading_pool(self, x, y, alpha, *, bins: int = 8) -> dict[str, np.ndarray]:
        """Pool world-frame headings onto the tokens (what both world encoders start from).

        Parameters
        ----------
        x, y, alpha : array_like, shape (n,)
            Positions [m] and headings [rad] of ``n`` detections; those off the map are
            dropped.
        bins : int
            Heading bins (bin ``b`` centred on ``b·2π/bins``, :func:`egomod.mod.direction_bins`).

        Returns
        -------
        dict
            ``hist`` (N, bins) counts per heading bin, ``count`` (N,), ``sum_cos``,
            ``sum_sin`` (N,) float64, and ``token`` (k,), ``keep`` (n,) bool: the token of
            each kept detection and which were kept (to pool further per-detection values).
        """
        from egomod.mod import direction_bins

        n = self.tokens
        x, y, alpha = (np.asarray(v, dtype=np.float64).reshape(-1) for v in (x, y, alpha))
        tok = self.token_of(x, y) if len(x) else np.zeros(0, np.int64)
        keep = tok >= 0
        tok, alpha = tok[keep], alpha[keep]
        b = direction_bins(alpha, bins) if len(tok) else np.zeros(0, np.int64)
        hist = np.bincount(tok * bins + b, minlength=n * bins).reshape(n, bins)
        return {"hist": hist, "count": hist.sum(axis=1),
                "sum_cos": np.bincount(tok, np.cos(alpha), minlength=n),
                "sum_sin": np.bincount(tok, np.sin(alpha), minlength=n),
                "token": tok, "keep": keep}

    def context(self, frame_poses: np.ndarray) -> np.ndarray:
        """The :data:`CONTEXT_CHANNELS` of one clip, ``(N, 2)`` float32.

        ``frame_poses`` is the clip's ``(T, 7)`` robot poses.
        """
        from egomod.sim.raycast import fov_mask

        poses = np.asarray(frame_poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 7 or len(poses) < 1:
            raise InvalidArgumentError(f"frame_poses must be (T, 7), got {poses.shape}")
        seen = np.zeros(self.grid.shape, dtype=bool)
        for f in sorted({round(q * (len(poses) - 1)) for q in SEEN_FRAMES}):
            seen |= fov_mask(self.grid, poses[f], self.camera, self.walls)
        seen_tok = np.bincount(self.cell_token[seen & self.free], minlength=self.tokens)
        out = np.zeros((self.tokens, len(CONTEXT_CHANNELS)), dtype=np.float32)
        out[:, 0] = seen_tok / np.maximum(self._free_per_token, 1)
        tok = self.token_of(poses[:, 0], poses[:, 1])
        tok = tok[tok >= 0]
        out[:, 1] = np.bincount(tok, minlength=self.tokens) / len(poses)
        return out
