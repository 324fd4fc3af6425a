"""The U-Net baseline (Ronneberger et al. 2015) at the paper's sizes: S ~1.1M, M ~6.1M, L ~24.5M parameters.

Classic layout: ``depth`` + 1 resolution levels of ``convs_per_level`` 3x3 Conv-BN-ReLU layers,
widths ``base_width * 2**level``, 2x2 max-pool down, 2x2 transposed-conv up with skip
concatenation, 1x1 conv head. ``forward`` returns one channel of occupancy **logits**
(``probabilities`` applies the sigmoid). Fully convolutional over windows whose side is a
multiple of ``2**depth``. The paper does not give its U-Net's layout, only the sizes: the
presets keep the classic layout and choose ``base_width`` to match them.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import torch

from senseexpo_gym.predictors.nets.blocks import NetConfig, OccupancyNet, UNetBackbone


@dataclasses.dataclass(frozen=True)
class UNetConfig(NetConfig):
    """Hyper-parameters of :class:`UNet`; presets S / M / L match the paper's baseline sizes."""

    SIZE_PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "S": dict(base_width=12),
        "M": dict(base_width=28),
        "L": dict(base_width=57),
    }

    size: str = "S"
    in_channels: int = 3
    base_width: int = 12
    depth: int = 4
    convs_per_level: int = 2
    dropout_p: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        self._require(self.in_channels > 0, "in_channels", "must be a positive int")
        self._require(self.base_width > 0, "base_width", "must be a positive int")
        self._require(1 <= self.depth <= 7, "depth", "must be an int in [1, 7]")
        self._require(self.convs_per_level >= 1, "convs_per_level", "must be an int >= 1")
        self._require(0.0 <= self.dropout_p < 1.0, "dropout_p", "must lie in [0, 1)")

    @property
    def widths(self) -> tuple[int, ...]:
        """Channel width of each resolution level, full resolution first."""
        return tuple(self.base_width * 2**level for level in range(self.depth + 1))


class UNet(OccupancyNet):
    """U-Net baseline predictor: (N, 3, S, S) windows -> (N, 1, S, S) occupancy logits."""

    arch_name: ClassVar[str] = "unet"
    config_class: ClassVar[type[NetConfig]] = UNetConfig
    config: UNetConfig

    def __init__(self, config: UNetConfig | None = None) -> None:
        super().__init__(config or UNetConfig())
        cfg = self.config
        self.backbone = UNetBackbone(cfg.in_channels, cfg.widths, cfg.convs_per_level, dropout_p=cfg.dropout_p, dropout_levels=cfg.depth)

    @property
    def input_multiple_cells(self) -> int:
        return 2**self.config.depth

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Occupancy logits (N, 1, H, W) for windows (N, 3, H, W)."""
        return self.logits_from_features(self.deterministic_features(x))

    def deterministic_features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Every encoder level's features (dropout follows decoder blocks only)."""
        self.check_input(x)
        return self.backbone.encode(x)

    def logits_from_features(self, features: list[torch.Tensor]) -> torch.Tensor:
        return self.backbone.decode(features[-1], features[:-1])
