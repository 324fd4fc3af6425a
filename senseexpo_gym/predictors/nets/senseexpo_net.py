"""SenseExpoNet: the paper's compact map-prediction network (slim U-Net + Transformer + FFC global branch).

Layout (paper Sec. III-A, Fig. 3/4), for ``L = len(encoder_widths)`` resolution levels:

* Encoder: level 0 is Conv-BN-ReLU at full resolution; every further level halves the
  resolution (2x2 max-pool) then applies ``convs_per_level`` Conv-BN-ReLU layers.
* Global-context branch: the *input* window is cut into ``patch_cells`` x ``patch_cells``
  patches (``patch_cells`` = 2**(L-1), so the patch grid equals the bottleneck grid), embedded
  and passed through a ViT-style ``nn.TransformerEncoder``, then through ``ffc_blocks``
  LaMa FFC residual blocks (global ratio ``ffc_global_ratio``). Its ``embed_dim`` channels are
  concatenated to the U-Net bottleneck features.
* Decoder: one Deconv-Conv-BN-ReLU block per encoder level (each restores one scale and
  concatenates that level's skip); Dropout(``dropout_p`` = 0.5) follows the
  ``dropout_levels`` deepest decoder blocks (the pix2pix placement; the paper only says
  "after multiple convolution operations"). A 1x1 conv gives one channel of logits.

``use_transformer`` / ``use_ffc`` switch the two global modules off for the ablation
(both off = the plain slim U-Net backbone). ``forward`` returns logits; use
``probabilities`` for occupancy probabilities. The network is fully convolutional over
windows whose side is a multiple of ``patch_cells``; the transformer's positional embedding
belongs to ``window_cells`` and is resampled bicubically for other sizes.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import torch

from senseexpo_gym.predictors.nets.blocks import FFCStage, NetConfig, OccupancyNet, UNetBackbone, ViTPatchEncoder


@dataclasses.dataclass(frozen=True)
class SenseExpoNetConfig(NetConfig):
    """Hyper-parameters of :class:`SenseExpoNet`; presets S (~709K), M (~5M), L (~20.6M parameters)."""

    SIZE_PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "S": dict(encoder_widths=(12, 24, 48, 96, 160), embed_dim=64, transformer_layers=2, transformer_heads=4),
        "M": dict(encoder_widths=(32, 64, 128, 240, 384), embed_dim=192, transformer_layers=4, transformer_heads=8),
        "L": dict(encoder_widths=(64, 128, 256, 432, 704), embed_dim=384, transformer_layers=6, transformer_heads=8),
    }

    size: str = "S"
    window_cells: int = 256
    in_channels: int = 3
    encoder_widths: tuple[int, ...] = (12, 24, 48, 96, 160)
    convs_per_level: int = 1
    embed_dim: int = 64
    transformer_layers: int = 2
    transformer_heads: int = 4
    mlp_ratio: float = 2.0
    ffc_blocks: int = 1
    ffc_global_ratio: float = 0.75
    use_transformer: bool = True
    use_ffc: bool = True
    dropout_p: float = 0.5
    dropout_levels: int = 3
    #: Width of each decoder block as a fraction of its encoder level's (1 = the paper's symmetric U-Net); a slimmer
    #: decoder is the cheap way to a faster S (the full-resolution decoder convolutions cost the most).
    decoder_width_fraction: float = 1.0

    @property
    def decoder_widths(self) -> tuple[int, ...]:
        """Channels of the decoder block at each level (full resolution first)."""
        return tuple(max(1, round(width * self.decoder_width_fraction)) for width in self.encoder_widths)

    @property
    def patch_cells(self) -> int:
        """Patch side of the transformer = the encoder's total downsampling factor."""
        return 2 ** (len(self.encoder_widths) - 1)

    @property
    def has_global_branch(self) -> bool:
        """Whether any global-context module (Transformer or FFC) is enabled."""
        return self.use_transformer or self.use_ffc

    def __post_init__(self) -> None:
        super().__post_init__()
        self._require(len(self.encoder_widths) >= 2 and min(self.encoder_widths) > 0, "encoder_widths", "need >= 2 positive ints")
        self._require(self.in_channels > 0, "in_channels", "must be positive")
        self._require(self.convs_per_level >= 1, "convs_per_level", "must be >= 1")
        self._require(self.window_cells > 0 and self.window_cells % self.patch_cells == 0, "window_cells", f"must be a positive multiple of {self.patch_cells}")
        self._require(self.embed_dim > 0, "embed_dim", "must be positive")
        self._require(self.transformer_layers >= 1, "transformer_layers", "must be >= 1")
        self._require(self.transformer_heads >= 1 and self.embed_dim % self.transformer_heads == 0, "transformer_heads", f"must divide embed_dim {self.embed_dim}")
        self._require(self.mlp_ratio > 0, "mlp_ratio", "must be positive")
        self._require(self.ffc_blocks >= 1, "ffc_blocks", "must be >= 1")
        self._require(0.0 < self.ffc_global_ratio < 1.0, "ffc_global_ratio", "must lie in (0, 1)")
        self._require(0.0 <= self.dropout_p < 1.0, "dropout_p", "must lie in [0, 1)")
        self._require(0 <= self.dropout_levels <= len(self.encoder_widths) - 1, "dropout_levels", "must be between 0 and the number of decoder blocks")
        self._require(0.0 < self.decoder_width_fraction <= 1.0, "decoder_width_fraction", "must lie in (0, 1]")


class SenseExpoNet(OccupancyNet):
    """The SenseExpo predictor: (N, 3, S, S) binary windows -> (N, 1, S, S) occupancy logits."""

    arch_name: ClassVar[str] = "senseexpo_net"
    config_class: ClassVar[type[NetConfig]] = SenseExpoNetConfig
    config: SenseExpoNetConfig

    def __init__(self, config: SenseExpoNetConfig | None = None) -> None:
        super().__init__(config or SenseExpoNetConfig())
        cfg = self.config
        self.global_patches: ViTPatchEncoder | None = None
        self.global_ffc: FFCStage | None = None
        if cfg.has_global_branch:
            self.global_patches = ViTPatchEncoder(
                cfg.in_channels,
                cfg.patch_cells,
                cfg.window_cells,
                cfg.embed_dim,
                cfg.transformer_layers,
                cfg.transformer_heads,
                cfg.mlp_ratio,
                use_transformer=cfg.use_transformer,
            )
            if cfg.use_ffc:
                self.global_ffc = FFCStage(cfg.embed_dim, cfg.ffc_blocks, cfg.ffc_global_ratio)
        self.backbone = UNetBackbone(
            cfg.in_channels,
            cfg.encoder_widths,
            cfg.convs_per_level,
            bottleneck_extra_channels=cfg.embed_dim if cfg.has_global_branch else 0,
            dropout_p=cfg.dropout_p,
            dropout_levels=cfg.dropout_levels,
            decoder_widths=cfg.decoder_widths,
        )

    @property
    def input_multiple_cells(self) -> int:
        return self.config.patch_cells

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Occupancy logits (N, 1, H, W) for windows (N, 3, H, W)."""
        return self.logits_from_features(self.deterministic_features(x))

    def deterministic_features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The encoder levels' features, the bottleneck widened by the global context last (dropout follows
        decoder blocks only; the global branch has none)."""
        self.check_input(x)
        features = self.backbone.encode(x)
        context = self.global_context(x)
        if context is not None:
            features[-1] = torch.cat([features[-1], context], dim=1)
        return features

    def logits_from_features(self, features: list[torch.Tensor]) -> torch.Tensor:
        return self.backbone.decode(features[-1], features[:-1])

    def global_context(self, x: torch.Tensor) -> torch.Tensor | None:
        """The global branch's (N, embed_dim, H / patch, W / patch) map (Transformer then FFC), or None when ablated."""
        if self.global_patches is None:
            return None
        context = self.global_patches(x)
        return context if self.global_ffc is None else self.global_ffc(context)
