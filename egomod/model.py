"""The EgoMoD network (paper §III-C "EgoMoD Architecture", §IV "Implementation Details").

Frozen video tokens on a ``g × g`` grid and the robot pose go in; a global, future Map of
Dynamics on the site grid comes out::

    pose (B, 7) ── normalise x, y ── MLP 7→128→64 ── Linear 64→D ──► pose token (B, 1, D)
    tokens (B, N, D) + learned positional embedding (N, D) ─────────► patch tokens (B, N, D)
    [pose; patches] (B, 1+N, D) ── TransformerEncoder (2 layers, 8 heads, FF 512, p 0.2)
        ── drop the pose token ── Linear D→P ── reshape ──► (B, P, g, g)
        ── decoder: per stage, bilinear resize (×2 per axis, clamped at the map size)
           + conv3×3-GroupNorm-ReLU ──► (B, C, H, W)
        ── three heads (conv3×3-ReLU-conv1×1): flow (sigmoid), entropy (sigmoid),
           direction (tanh, 2 channels: cos, sin)

The network never sees raw video: the tokens come from :mod:`egomod.encoders` (precomputed and
cached). Shapes: ``B`` batch, ``g`` token grid side, ``N = g·g`` tokens (row-major), ``D`` token
width, ``P`` the projected width, ``(H, W)`` the site grid ``(rows, cols)``, row 0 = lowest y
(:mod:`egomod.grid`). Nothing here logs or plots; nothing seeds at import.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from egomod.config import from_mapping
from egomod.errors import ConfigError, InvalidArgumentError
from egomod.grid import GridSpec

__all__ = ["ModelConfig", "EgoMoD", "count_parameters", "decoder_sizes", "POSE_DIM"]

POSE_DIM = 7
"""Width of a pose vector ``(x, y, z, qx, qy, qz, qw)`` (DESIGN.md §3)."""


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class ModelConfig:
    """Sizes and options of :class:`EgoMoD`; the defaults are the paper's (§IV, V-JEPA 2 ViT-G).

    Build one with :meth:`preset` (``"paper"`` or ``"cpu"``) rather than by hand; a checkpoint
    stores :meth:`to_dict` and rebuilds the model with :meth:`from_dict`.

    Parameters
    ----------
    map_shape : (int, int)
        ``(H, W)`` = ``(rows, cols)`` of the site grid the network predicts (hospital:
        ``(189, 89)``). Any positive size, odd ones included.
    token_grid : int
        ``g``: the encoder's tokens lie on a ``g × g`` grid, ``N = g·g`` (V-JEPA 2: 48).
    token_dim : int
        ``D``: token width (V-JEPA 2 ViT-G: 1408). Must be divisible by ``heads``.
    pose_hidden, pose_embed : int
        Widths of the pose MLP ``7 → pose_hidden → pose_embed`` (paper: 128, 64).
    layers, heads, ff_dim : int
        Transformer encoder depth, attention heads and feed-forward width (paper: 2, 8, 512).
    dropout : float
        Dropout inside the transformer layers, in ``[0, 1)`` (paper: 0.2).
    patch_dropout : float
        Probability of zeroing a whole patch token before the transformer (training only), in
        ``[0, 1)``. Table III lists "Input (patch) dropout 0.2" while the text gives the
        transformer dropout 0.2; we read both as the same 0.2 (``dropout``), so this extra
        regulariser is off (0.0) by default. Set 0.2 to try the other reading.
    proj_dim : int
        ``P``: patches are projected ``D → P`` after the transformer (paper: 256).
    decoder_channels : tuple of int
        Output channels of the decoder's conv blocks, one block per stage (see
        :func:`decoder_sizes` for how many stages a map needs; if it needs more stages than
        entries the last entry repeats).
    pos_embed : bool
        Add a learned positional embedding to the N patch tokens (the paper does not say;
        on by default: after the transformer, token ``k`` is reshaped onto map region
        ``(k // g, k % g)``, so each token must know *which* region it will describe, and
        self-attention alone is permutation-equivariant).
    pose_center : (float, float)
        ``(x0, y0)`` [m] subtracted from the pose's x, y.
    pose_scale : float
        Length [m] the centred x, y are divided by, > 0, so that the MLP sees O(1) inputs
        (``preset(grid=...)`` uses the grid's centre and half its larger side, giving x, y in
        ``[-1, 1]``). z [m] and the unit quaternion are passed as they are (already O(1)).
    embed_dim : int or None
        Width of the transformer; tokens are projected ``D → embed_dim`` first (None: the
        transformer works at ``D``, as in the paper). World-frame tokens are narrow (16).
    prior : bool
        Predict a *correction* to a per-cell prior stored in the model (:meth:`EgoMoD.
        set_prior`: the Mean-MoD of the training scenes): each head adds its output to the
        prior's logit, and the heads start at zero, so an untrained model *is* the prior and
        can only gain by reading its inputs. Not in the paper.
    gate : bool
        A fourth head, ``motion``: the probability that a cell sees motion within the
        horizon; ``flow`` is then ``motion × flow_given_motion`` and entropy and direction
        are read as given motion. (Trained with a cross-entropy on motion and the regression
        losses on motion cells only: a flow MAE that rewards predicting no motion anywhere
        cannot pull the flow down.) Not in the paper.
    token_skip : bool
        Also hand the heads the input tokens themselves, resized from the ``g × g`` grid to
        the map (world-frame tokens are laid out like the map, so each cell sees the evidence
        of its own region directly; the transformer and decoder add the rest). Not in the
        paper.
    global_maps : int
        ``K``: add a clip-weighted mix of ``K`` learned site-wide correction maps to every
        head's pre-activation (0: off). Their weights come from the transformer's pose token
        (which attends over all tokens) and the mean patch token. The conv decoder corrects
        each region from nearby tokens; a flow's *sense* seen in one corridor must change the
        whole circulation loop, far from any token that saw it, and K maps learnt per site
        carry that reach in one step. Not in the paper.
    direction_bins : int
        0: the direction head regresses ``(cos, sin)`` (the paper). ``B`` ≥ 2: it classifies
        the cell's dominant direction over the ``B`` bins of the MoD (logits, trained with a
        cross-entropy on motion cells; needs ``gate``), and the predicted direction is the
        centre of the most likely bin. Direction accuracy scores that bin; a regressed
        ``(cos, sin)`` is the *mean* vector, whose angle in a cell with two opposite flows
        is nearly random. Not in the paper.
    scene_components : int
        ``K``: a linear *scene head* (0: off; needs ``prior`` and ``direction_bins``). The
        training scenes' direction fields (per cell, the log-shares of the bins among their
        clips' dominant directions) have principal components; a ridge regression, fitted in
        closed form when training starts (:func:`egomod.train.fit_scene_head`) and stored in
        the model like the prior, reads the clip's scene coefficients on the top ``K`` from
        the flattened tokens and adds ``Σ_k ẑ_k · component_k`` to the direction logits. The
        route through a circulation loop is decided where the clip's own future rarely
        reaches; this carries what the clip says of the whole scene there, which the
        transformer's pooled tokens did not in our runs (benchmarks/results/follow_the_clip).
        Not in the paper.
    """

    map_shape: tuple[int, int]
    token_grid: int = 48
    token_dim: int = 1408
    pose_hidden: int = 128
    pose_embed: int = 64
    layers: int = 2
    heads: int = 8
    ff_dim: int = 512
    dropout: float = 0.2
    patch_dropout: float = 0.0
    proj_dim: int = 256
    decoder_channels: tuple[int, ...] = (128, 64, 32)
    pos_embed: bool = True
    pose_center: tuple[float, float] = (0.0, 0.0)
    pose_scale: float = 1.0
    embed_dim: int | None = None
    prior: bool = False
    gate: bool = False
    token_skip: bool = False
    global_maps: int = 0
    direction_bins: int = 0
    scene_components: int = 0

    def __post_init__(self) -> None:
        try:
            shape = tuple(self.map_shape)
            center = tuple(float(v) for v in self.pose_center)
            channels = tuple(self.decoder_channels)
        except (TypeError, ValueError):
            raise ConfigError(
                f"model config: map_shape, pose_center and decoder_channels must be sequences, "
                f"got {self.map_shape!r}, {self.pose_center!r}, {self.decoder_channels!r}"
            ) from None
        if len(shape) != 2 or not all(_is_int(v) and v > 0 for v in shape):
            raise ConfigError(
                f"model config: map_shape must be two positive ints (H, W), got {self.map_shape!r}"
            )
        if len(center) != 2 or not all(math.isfinite(v) for v in center):
            raise ConfigError(
                f"model config: pose_center must be two finite numbers (x, y) [m], "
                f"got {self.pose_center!r}"
            )
        if not channels or not all(_is_int(c) and c > 0 for c in channels):
            raise ConfigError(
                f"model config: decoder_channels must be a non-empty tuple of positive ints, "
                f"got {self.decoder_channels!r}"
            )
        for key in (
            "token_grid",
            "token_dim",
            "pose_hidden",
            "pose_embed",
            "layers",
            "heads",
            "ff_dim",
            "proj_dim",
        ):
            v = getattr(self, key)
            if not (_is_int(v) and v > 0):
                raise ConfigError(f"model config: {key} must be a positive int, got {v!r}")
        if self.embed_dim is not None and not (_is_int(self.embed_dim) and self.embed_dim > 0):
            raise ConfigError(f"model config: embed_dim must be a positive int or None, got "
                              f"{self.embed_dim!r}")
        if self.width % self.heads:
            raise ConfigError(
                f"model config: the transformer width {self.width} (embed_dim, else "
                f"token_dim) must be divisible by heads {self.heads}"
            )
        for key in ("prior", "gate", "token_skip"):
            if not isinstance(getattr(self, key), bool):
                raise ConfigError(f"model config: {key} must be a bool, got "
                                  f"{getattr(self, key)!r}")
        for key in ("dropout", "patch_dropout"):
            v = getattr(self, key)
            if not (_is_real(v) and 0.0 <= v < 1.0):
                raise ConfigError(f"model config: {key} must be in [0, 1), got {v!r}")
        if not (_is_real(self.pose_scale) and self.pose_scale > 0):
            raise ConfigError(
                f"model config: pose_scale must be a finite length > 0 m, got {self.pose_scale!r}"
            )
        if not (_is_int(self.global_maps) and self.global_maps >= 0):
            raise ConfigError(f"model config: global_maps must be an integer >= 0, got "
                              f"{self.global_maps!r}")
        if not (_is_int(self.direction_bins) and (self.direction_bins == 0
                                                   or self.direction_bins >= 2)):
            raise ConfigError(f"model config: direction_bins must be 0 or an integer >= 2, got "
                              f"{self.direction_bins!r}")
        if self.direction_bins and not self.gate:
            raise ConfigError("model config: direction_bins needs gate=True (its loss is the "
                              "gated loss's)")
        if not (_is_int(self.scene_components) and self.scene_components >= 0):
            raise ConfigError(f"model config: scene_components must be an integer >= 0, got "
                              f"{self.scene_components!r}")
        if self.scene_components and not (self.prior and self.direction_bins):
            raise ConfigError("model config: scene_components needs prior=True and "
                              "direction_bins (it corrects the prior's direction logits)")
        if not isinstance(self.pos_embed, bool):
            raise ConfigError(f"model config: pos_embed must be a bool, got {self.pos_embed!r}")
        object.__setattr__(self, "map_shape", shape)
        object.__setattr__(self, "pose_center", center)
        object.__setattr__(self, "decoder_channels", channels)
        object.__setattr__(self, "dropout", float(self.dropout))
        object.__setattr__(self, "patch_dropout", float(self.patch_dropout))
        object.__setattr__(self, "pose_scale", float(self.pose_scale))

    # ------------------------------------------------------------------ derived
    @property
    def num_tokens(self) -> int:
        """``N = g·g``, the number of patch tokens the network expects."""
        return self.token_grid * self.token_grid

    @property
    def width(self) -> int:
        """The transformer's width: ``embed_dim`` when set, else ``token_dim``."""
        return self.embed_dim if self.embed_dim is not None else self.token_dim

    # ------------------------------------------------------------------ presets
    @classmethod
    def preset(
        cls,
        name: str,
        *,
        map_shape: tuple[int, int] | None = None,
        grid: GridSpec | None = None,
        **overrides: Any,
    ) -> ModelConfig:
        """A named configuration for a map of ``map_shape`` (or of ``grid``).

        Parameters
        ----------
        name : {"paper", "cpu", "world"}
            ``"paper"``: V-JEPA 2 ViT-G/384 tokens (g 48, D 1408), P 256, decoder
            (128, 64, 32). ``"cpu"``: the ``flowstats`` encoder's tokens (g 8, D 64),
            P 64, decoder (32, 16, 8), sized to train on a 2-core CPU in minutes.
            ``"world"``: the world-frame encoders' tokens (``detections``, ``egoflow``: g 16,
            D 16) projected to a width of 64 (4 heads, FF 256, dropout 0.1), P 64, decoder
            (32, 16, 8), on top of the prior with the motion gate, 16 site-wide correction
            maps and the direction classified over the 8 bins. ``paper`` and ``cpu`` keep
            the paper's transformer (2 layers, 8 heads, FF 512, dropout 0.2); all the paper's
            pose MLP.
        map_shape : (int, int), optional
            ``(H, W)`` of the site grid.
        grid : GridSpec, optional
            The site grid: gives ``map_shape`` and, unless overridden, ``pose_center`` (the
            grid's centre) and ``pose_scale`` (half its larger side), so x, y map to [-1, 1].
        **overrides
            Any other :class:`ModelConfig` field.

        Raises
        ------
        ConfigError
            Unknown preset or field, neither or conflicting ``map_shape``/``grid``, bad value.
        """
        presets: dict[str, dict[str, Any]] = {
            "paper": {},
            "cpu": {
                "token_grid": 8,
                "token_dim": 64,
                "proj_dim": 64,
                "decoder_channels": (32, 16, 8),
            },
            "world": {
                "token_grid": 16,
                "token_dim": 16,
                "embed_dim": 64,
                # 4 heads, FF 256, dropout 0.1: attention over 257 tokens with the paper's 8
                # heads and dropout 0.2 ran at a fifth of the speed on a CPU (the dropout mask
                # of the attention matrix dominated)
                "heads": 4,
                "ff_dim": 256,
                "dropout": 0.1,
                "proj_dim": 64,
                "decoder_channels": (32, 16, 8),
                "prior": True,
                "gate": True,
                "token_skip": True,
                "global_maps": 16,
                "direction_bins": 8,
            },
        }
        if name not in presets:
            raise ConfigError(f"unknown model preset {name!r} (known: {sorted(presets)})")
        d: dict[str, Any] = dict(presets[name])
        if grid is not None:
            if not isinstance(grid, GridSpec):
                raise ConfigError(f"grid must be a GridSpec, got {type(grid).__name__}")
            if map_shape is not None and tuple(map_shape) != grid.shape:
                raise ConfigError(
                    f"map_shape {tuple(map_shape)} disagrees with the grid's shape {grid.shape}"
                )
            xmin, ymin, xmax, ymax = grid.bounds
            d["map_shape"] = grid.shape
            d["pose_center"] = (0.5 * (xmin + xmax), 0.5 * (ymin + ymax))
            d["pose_scale"] = 0.5 * max(xmax - xmin, ymax - ymin)
        elif map_shape is not None:
            d["map_shape"] = map_shape
        else:
            raise ConfigError(f"model preset {name!r} needs map_shape=(H, W) or grid=GridSpec")
        d.update(overrides)
        return cls.from_dict(d, where=f"model preset {name!r}")

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        """A JSON/YAML-friendly dict (tuples as lists) that :meth:`from_dict` reads back.

        Fields at their defaults that older checkpoints lack (``embed_dim``, ``prior``,
        ``gate``) are left out, so a model of the first release keeps its exact config.
        """
        d = asdict(self)
        for key, default in (("embed_dim", None), ("prior", False), ("gate", False),
                             ("token_skip", False), ("global_maps", 0),
                             ("direction_bins", 0), ("scene_components", 0)):
            if d[key] == default:
                del d[key]
        for key in ("map_shape", "pose_center", "decoder_channels"):
            d[key] = list(d[key])
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, where: str = "model config") -> ModelConfig:
        """Build from a mapping (a checkpoint's or a YAML file's); unknown keys are an error.

        Raises
        ------
        ConfigError
            ``d`` is not a mapping, has an unknown key, lacks ``map_shape`` or has a bad value.
        """
        return from_mapping(cls, d, where=where, required=("map_shape",))

    def with_map_shape(self, map_shape: tuple[int, int]) -> ModelConfig:
        """The same configuration for another site grid."""
        return replace(self, map_shape=tuple(map_shape))


# ---------------------------------------------------------------------- building blocks
def decoder_sizes(
    token_grid: int, map_shape: tuple[int, int], n_channels: int
) -> list[tuple[int, int]]:
    """Spatial size ``(h, w)`` after each decoder stage.

    Stage ``s`` (0-based) has size ``(min(g·2^(s+1), H), min(g·2^(s+1), W))``: ×2 per stage and
    per axis, clamped at the map size, so the last stage lands exactly on ``(H, W)`` without
    ever making a larger map and shrinking it again (which would alias and waste the most
    expensive, full-resolution convolutions). There are ``max(n_channels, n_up)`` stages,
    ``n_up = ceil(log2(max(H, W) / g))`` being the stages needed to reach the map; stages
    past it stay at ``(H, W)``. A map smaller than ``g`` is reached by the first stage
    (an antialiased bilinear downsampling).

    Examples
    --------
    >>> decoder_sizes(8, (189, 89), 3)
    [(16, 16), (32, 32), (64, 64), (128, 89), (189, 89)]
    >>> decoder_sizes(48, (189, 89), 3)
    [(96, 89), (189, 89), (189, 89)]
    >>> decoder_sizes(8, (7, 5), 1)
    [(7, 5)]
    """
    h_map, w_map = map_shape
    n_up = max(0, math.ceil(math.log2(max(h_map, w_map) / token_grid)))
    sizes = []
    for s in range(max(n_channels, n_up, 1)):
        side = token_grid * 2 ** (s + 1)
        sizes.append((min(side, h_map), min(side, w_map)))
    return sizes


def _group_count(channels: int, max_groups: int = 8) -> int:
    """The largest group count ≤ ``max_groups`` that divides ``channels``."""
    return max(g for g in range(1, max_groups + 1) if channels % g == 0)


class _ConvBlock(nn.Module):
    """Bilinear resize to ``size``, then conv3×3 → GroupNorm → ReLU.

    GroupNorm, not BatchNorm: the paper's batch is 8 (split further over DDP ranks), where
    batch statistics are noisy and would need SyncBatchNorm, and GroupNorm behaves the same in
    train and eval mode.
    """

    def __init__(self, c_in: int, c_out: int, size: tuple[int, int]) -> None:
        super().__init__()
        self.size = size
        self.conv = nn.Conv2d(c_in, c_out, kernel_size=3, padding=1, bias=False)
        self.norm = nn.GroupNorm(_group_count(c_out), c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, C_in, h, w)
        h, w = x.shape[-2:]
        if (h, w) != self.size:
            shrink = self.size[0] < h or self.size[1] < w
            x = F.interpolate(
                x, size=self.size, mode="bilinear", align_corners=False, antialias=shrink
            )  # (B, C_in, *size)
        return F.relu(self.norm(self.conv(x)))  # (B, C_out, *size)


class _Head(nn.Module):
    """conv3×3 → ReLU → conv1×1 to ``c_out`` channels (activation applied by the caller).

    Each head gets its own 3×3 layer so the three descriptors (paper: "three independent
    heads") do not have to share their last features.
    """

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.hidden = nn.Conv2d(c_in, c_in, kernel_size=3, padding=1)
        self.out = nn.Conv2d(c_in, c_out, kernel_size=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, C, H, W)
        return self.out(F.relu(self.hidden(x)))  # (B, c_out, H, W)


# ---------------------------------------------------------------------- the network
class EgoMoD(nn.Module):
    """Video tokens + robot pose → flow, entropy and direction maps on the site grid.

    Parameters
    ----------
    config : ModelConfig
        Sizes and options; kept as ``self.config`` (a checkpoint stores ``config.to_dict()``).

    Notes
    -----
    Pose encoder: ``Linear(7, 128) → ReLU → Linear(128, 64) → LayerNorm(64)`` then
    ``Linear(64, D)`` (the paper: "a two-layer MLP (7→128→64) with ReLU activation, and layer
    normalization", then a linear projection to D). The transformer is PyTorch's
    ``nn.TransformerEncoder`` with its defaults where the paper is silent (post-norm, ReLU
    feed-forward), ``batch_first=True``.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        if not isinstance(config, ModelConfig):
            raise InvalidArgumentError(f"EgoMoD needs a ModelConfig, got {type(config).__name__}")
        self.config = config
        c = config
        d = c.width
        # World tokens are narrow: project them to the transformer's width first.
        self.embed = nn.Linear(c.token_dim, d) if c.embed_dim is not None else None

        # Pose normalisation constants as buffers: they follow .to(device) and live in the
        # state dict, so a checkpoint cannot be loaded into a model normalising differently.
        self.register_buffer(
            "pose_center", torch.tensor(c.pose_center, dtype=torch.float32), persistent=True
        )  # (2,)
        self.register_buffer(
            "pose_scale", torch.tensor(c.pose_scale, dtype=torch.float32), persistent=True
        )  # ()

        self.pose_mlp = nn.Sequential(
            nn.Linear(POSE_DIM, c.pose_hidden),
            nn.ReLU(),
            nn.Linear(c.pose_hidden, c.pose_embed),
            nn.LayerNorm(c.pose_embed),
        )
        self.pose_proj = nn.Linear(c.pose_embed, d)

        if c.pos_embed:
            self.pos_embed = nn.Parameter(torch.empty(1, c.num_tokens, d))  # (1, N, D)
            nn.init.trunc_normal_(self.pos_embed, std=0.02)  # ViT / V-JEPA practice
        else:
            self.register_parameter("pos_embed", None)

        layer = nn.TransformerEncoderLayer(
            d_model=d,
            nhead=c.heads,
            dim_feedforward=c.ff_dim,
            dropout=c.dropout,
            batch_first=True,
        )
        # enable_nested_tensor only speeds up padded batches; ours have none.
        self.transformer = nn.TransformerEncoder(
            layer, num_layers=c.layers, enable_nested_tensor=False
        )
        self.proj = nn.Linear(d, c.proj_dim)

        sizes = decoder_sizes(c.token_grid, c.map_shape, len(c.decoder_channels))
        channels = [
            c.decoder_channels[min(s, len(c.decoder_channels) - 1)] for s in range(len(sizes))
        ]
        blocks = []
        c_in = c.proj_dim
        for c_out, size in zip(channels, sizes, strict=True):
            blocks.append(_ConvBlock(c_in, c_out, size))
            c_in = c_out
        self.decoder = nn.Sequential(*blocks)
        if c.token_skip:
            c_in += c.token_dim
        self.flow_head = _Head(c_in, 1)
        self.entropy_head = _Head(c_in, 1)
        self.direction_head = _Head(c_in, c.direction_bins or 2)
        self.motion_head = _Head(c_in, 1) if c.gate else None
        if c.global_maps:
            h, w = c.map_shape
            k = c.global_maps
            # K coefficients from [pose token, mean patch]; maps start at zero (the model
            # starts at the prior), the coefficient net at random so the maps get gradients.
            self.global_coef = nn.Sequential(nn.Linear(2 * d, d), nn.ReLU(), nn.Linear(d, k))
            self.global_bank = nn.Parameter(torch.zeros(k, self._head_channels(), h, w))
        else:
            self.global_coef, self.global_bank = None, None
        if c.prior:
            h, w = c.map_shape
            # The prior, as the pre-activation values the heads add to (set_prior fills them).
            self.register_buffer("prior_flow", torch.zeros(h, w))  # logit of flow (| motion)
            self.register_buffer("prior_entropy", torch.zeros(h, w))  # logit of entropy
            # atanh of (cos, sin), or the log-probabilities of the bins (direction_bins)
            self.register_buffer("prior_direction", torch.zeros(c.direction_bins or 2, h, w))
            self.register_buffer("prior_motion", torch.zeros(h, w))  # logit of P(motion)
            if c.scene_components:  # the scene head (set_scene_head fills it; zero: off)
                k, nd = c.scene_components, c.num_tokens * c.token_dim
                self.register_buffer("scene_mean", torch.zeros(nd))
                self.register_buffer("scene_scale", torch.ones(nd))
                self.register_buffer("scene_weights", torch.zeros(nd, k))
                self.register_buffer("scene_fields", torch.zeros(k, c.direction_bins, h, w))
            for head in (self.flow_head, self.entropy_head, self.direction_head,
                         self.motion_head):
                if head is not None:  # start at the prior (tiny weights: no dead gradients)
                    nn.init.normal_(head.out.weight, std=1e-3)
                    nn.init.zeros_(head.out.bias)

    def _head_channels(self) -> int:
        """Pre-activation channels of the heads: flow 1, entropy 1, direction 2 (+ motion 1)."""
        c = self.config
        return 2 + (c.direction_bins or 2) + (1 if c.gate else 0)

    @torch.no_grad()
    def set_prior(self, *, flow, entropy, direction, motion=None) -> None:
        """Store the prior the heads correct (``config.prior``): per-cell maps of the site.

        Parameters
        ----------
        flow : array_like, shape (H, W)
            Normalised flow in [0, 1] — given motion when ``config.gate`` (the mean flow of
            the training samples with motion in the cell), else the mean flow.
        entropy : array_like, shape (H, W)
            Normalised entropy in [0, 1] (given motion when gated).
        direction : array_like, shape (2, H, W), or (B, H, W) with ``config.direction_bins``
            Mean ``(cos, sin)`` (a vector of length ≤ 1; its length says how consistent), or
            the probability of each bin being the cell's dominant direction (sums to 1).
        motion : array_like, shape (H, W), optional
            P(motion) per cell (``config.gate``: required).
        """
        c = self.config
        if not c.prior:
            raise InvalidArgumentError("set_prior: this model has no prior (config.prior is "
                                       "False)")
        h, w = c.map_shape

        def t(a, shape, name):
            a = torch.as_tensor(a, dtype=torch.float32, device=self.prior_flow.device)
            if tuple(a.shape) != shape or not torch.isfinite(a).all():
                raise InvalidArgumentError(f"set_prior: {name} must be finite with shape "
                                           f"{shape}, got {tuple(a.shape)}")
            return a

        eps = 1e-3
        self.prior_flow.copy_(torch.logit(t(flow, (h, w), "flow").clamp(eps, 1 - eps)))
        self.prior_entropy.copy_(torch.logit(t(entropy, (h, w), "entropy").clamp(eps, 1 - eps)))
        if c.direction_bins:
            p = t(direction, (c.direction_bins, h, w), "direction")
            self.prior_direction.copy_(torch.log(p.clamp(eps, 1.0)))
        else:
            self.prior_direction.copy_(torch.atanh(t(direction, (2, h, w), "direction")
                                                   .clamp(-0.95, 0.95)))
        if c.gate:
            if motion is None:
                raise InvalidArgumentError("set_prior: a gated model needs the motion prior")
            self.prior_motion.copy_(torch.logit(t(motion, (h, w), "motion").clamp(eps, 1 - eps)))

    @torch.no_grad()
    def set_scene_head(self, *, mean, scale, weights, fields) -> None:
        """Store the scene head (``config.scene_components`` = K; see
        :func:`egomod.train.fit_scene_head`).

        Parameters
        ----------
        mean, scale : array_like, shape (N·D,)
            The flattened tokens are standardised as ``(x − mean) / scale`` (scale > 0).
        weights : array_like, shape (N·D, K)
            Ridge weights from the standardised tokens to the K scene coefficients.
        fields : array_like, shape (K, B, H, W)
            The components [nats], added to the direction logits with those coefficients.
        """
        c = self.config
        if not c.scene_components:
            raise InvalidArgumentError("set_scene_head: this model has no scene head "
                                       "(config.scene_components is 0)")
        h, w = c.map_shape
        k, nd = c.scene_components, c.num_tokens * c.token_dim
        for name, a, shape in (("mean", mean, (nd,)), ("scale", scale, (nd,)),
                               ("weights", weights, (nd, k)),
                               ("fields", fields, (k, c.direction_bins, h, w))):
            a = torch.as_tensor(a, dtype=torch.float32, device=self.scene_mean.device)
            if tuple(a.shape) != shape or not torch.isfinite(a).all():
                raise InvalidArgumentError(f"set_scene_head: {name} must be finite with shape "
                                           f"{shape}, got {tuple(a.shape)}")
            if name == "scale" and not (a > 0).all():
                raise InvalidArgumentError("set_scene_head: scale must be > 0")
            getattr(self, f"scene_{name}").copy_(a)

    def scene_coefficients(self, tokens: torch.Tensor) -> torch.Tensor:
        """``(B, K)``: the scene head's coefficients of clips with ``tokens`` (B, N, D)."""
        x = (tokens.reshape(tokens.shape[0], -1) - self.scene_mean) / self.scene_scale
        return x @ self.scene_weights

    # ------------------------------------------------------------------ helpers
    def normalise_pose(self, pose: torch.Tensor) -> torch.Tensor:
        """``(x, y)`` centred and scaled by the config; z and the quaternion unchanged.

        Parameters
        ----------
        pose : Tensor, shape (B, 7)
            ``(x, y, z, qx, qy, qz, qw)``, x, y, z in metres (world frame).

        Returns
        -------
        Tensor, shape (B, 7)
        """
        xy = (pose[:, :2] - self.pose_center) / self.pose_scale  # (B, 2)
        return torch.cat([xy, pose[:, 2:]], dim=1)  # (B, 7)

    def _check_inputs(self, tokens: Any, pose: Any) -> None:
        c = self.config
        if not isinstance(tokens, torch.Tensor) or not isinstance(pose, torch.Tensor):
            raise InvalidArgumentError(
                f"tokens and pose must be tensors, got {type(tokens).__name__} and "
                f"{type(pose).__name__}"
            )
        want = f"(B, {c.num_tokens}, {c.token_dim})"  # the encoder's width, before any embed
        if tokens.dim() != 3 or tuple(tokens.shape[1:]) != (c.num_tokens, c.token_dim):
            raise InvalidArgumentError(
                f"tokens must have shape {want} (N = {c.token_grid}² tokens of width D = "
                f"{c.token_dim}), got {tuple(tokens.shape)}"
            )
        if pose.dim() != 2 or pose.shape[1] != POSE_DIM:
            raise InvalidArgumentError(
                f"pose must have shape (B, {POSE_DIM}) = (x, y, z, qx, qy, qz, qw), "
                f"got {tuple(pose.shape)}"
            )
        if pose.shape[0] != tokens.shape[0]:
            raise InvalidArgumentError(
                f"tokens {tuple(tokens.shape)} and pose {tuple(pose.shape)} have different "
                f"batch sizes"
            )
        if not (tokens.is_floating_point() and pose.is_floating_point()):
            raise InvalidArgumentError(
                f"tokens and pose must be floating point, got {tokens.dtype} and {pose.dtype}"
            )

    # ------------------------------------------------------------------ forward
    def forward(self, tokens: torch.Tensor, pose: torch.Tensor) -> dict[str, torch.Tensor]:
        """Predict the normalised MoD maps.

        Parameters
        ----------
        tokens : Tensor, shape (B, N, D), float
            Frozen encoder tokens, ``N = g·g`` in row-major grid order.
        pose : Tensor, shape (B, 7), float
            Robot pose ``(x, y, z, qx, qy, qz, qw)`` at the clip's end, world frame, metres.

        Returns
        -------
        dict of Tensor
            ``flow`` (B, H, W) in [0, 1] (flow / flow_scale); ``entropy`` (B, H, W) in [0, 1]
            (entropy / log B); ``direction`` (B, 2, H, W) in [-1, 1], channels (cos, sin).
            With ``config.gate`` also ``motion`` (B, H, W), P(motion), and
            ``flow_given_motion``, ``entropy_given_motion`` (B, H, W); ``flow`` and
            ``entropy`` are then the expected values, P(motion) × the value given motion
            (the targets are 0 where nobody walks).

        Raises
        ------
        InvalidArgumentError
            Wrong tensor shapes, batch sizes or dtypes (the message gives them).
        """
        self._check_inputs(tokens, pose)
        c = self.config
        b = tokens.shape[0]
        pose = pose.to(tokens.dtype)

        z_pose = self.pose_proj(self.pose_mlp(self.normalise_pose(pose)))  # (B, D')
        patches = tokens if self.embed is None else self.embed(tokens)  # (B, N, D')
        if self.training and c.patch_dropout > 0:
            keep = torch.rand(b, c.num_tokens, 1, device=tokens.device) >= c.patch_dropout
            patches = patches * keep.to(patches.dtype) / (1.0 - c.patch_dropout)  # (B, N, D)
        if self.pos_embed is not None:
            patches = patches + self.pos_embed  # (B, N, D)
        seq = torch.cat([z_pose.unsqueeze(1), patches], dim=1)  # (B, 1+N, D)
        seq = self.transformer(seq)  # (B, 1+N, D)
        patches = seq[:, 1:]  # (B, N, D): the pose token is discarded (paper §IV)
        glob = None
        if self.global_coef is not None:  # (B, K) weights of the site-wide maps
            coef = self.global_coef(torch.cat([seq[:, 0], patches.mean(dim=1)], dim=1))
            glob = torch.einsum("bk,kchw->bchw", coef, self.global_bank)  # (B, 4|5, H, W)

        x = self.proj(patches)  # (B, N, P)
        x = x.transpose(1, 2).reshape(b, c.proj_dim, c.token_grid, c.token_grid)  # (B, P, g, g)
        x = self.decoder(x)  # (B, C, H, W)
        if c.token_skip:
            g = tokens.transpose(1, 2).reshape(b, c.token_dim, c.token_grid, c.token_grid)
            g = F.interpolate(g, size=tuple(c.map_shape), mode="nearest")  # (B, D, H, W)
            x = torch.cat([x, g], dim=1)  # (B, C + D, H, W)

        f = self.flow_head(x).squeeze(1)  # (B, H, W) pre-activation
        e = self.entropy_head(x).squeeze(1)  # (B, H, W)
        d = self.direction_head(x)  # (B, 2, H, W)
        nd = c.direction_bins or 2
        if glob is not None:
            f, e, d = f + glob[:, 0], e + glob[:, 1], d + glob[:, 2:2 + nd]
        if c.prior:
            f, e, d = f + self.prior_flow, e + self.prior_entropy, d + self.prior_direction
        if c.scene_components:
            d = d + torch.einsum("bk,kchw->bchw", self.scene_coefficients(tokens),
                                 self.scene_fields)
        out = {"entropy": torch.sigmoid(e)}
        if c.direction_bins:
            out["direction_logits"] = d  # (B, nb, H, W)
            angle = d.argmax(dim=1).to(d.dtype) * (2 * math.pi / c.direction_bins)
            out["direction"] = torch.stack([torch.cos(angle), torch.sin(angle)], dim=1)
        else:
            out["direction"] = torch.tanh(d)
        flow = torch.sigmoid(f)  # (B, H, W)
        if self.motion_head is not None:
            m = self.motion_head(x).squeeze(1)  # (B, H, W)
            if glob is not None:
                m = m + glob[:, 2 + nd]
            if c.prior:
                m = m + self.prior_motion
            out["motion"] = torch.sigmoid(m)
            out["flow_given_motion"] = flow
            flow = out["motion"] * flow  # the expected flow
            # and the expected entropy (0 where nobody walks), as the targets and Mean-MoD
            # define it; the MoD's entropy is the one given motion
            out["entropy_given_motion"] = out["entropy"]
            out["entropy"] = out["motion"] * out["entropy_given_motion"]
        out["flow"] = flow
        return out


def count_parameters(model: nn.Module, *, trainable_only: bool = True) -> int:
    """Number of (trainable) parameters of ``model``; buffers are not counted."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)
