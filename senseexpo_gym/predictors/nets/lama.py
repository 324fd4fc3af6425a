"""LaMa-style FFC ResNet generator (Suvorov et al. 2022), the paper's LaMa / Big LaMa baselines.

Layout as LaMa's ``FFCResNetGenerator``: reflect-padded 7x7 Conv-BN-ReLU, ``n_downsampling``
stride-2 3x3 Conv-BN-ReLU layers (widths ``base_width * 2**i``, capped at ``max_width``),
``n_blocks`` FFC residual blocks with global ratio ``global_ratio`` (0.75), ``n_downsampling``
3x3 transposed-conv-BN-ReLU upsamplings, reflect-padded 7x7 conv head. LaMa's downsampling
FFCs have a zero global ratio and are therefore plain convolutions; the last one's split into
(local, global) outputs is done by channel slicing in :class:`FFCStage` (same function and
parameter count). LFU is off, as in LaMa's released configs. Input here is the 3-channel
window (LaMa's image + mask input is 4 channels), output one channel of **logits** (LaMa puts
a sigmoid on its output; use ``probabilities``). Presets: "M" = LaMa-Fourier (9 blocks, ~27M),
"L" = Big LaMa (18 blocks, ~51M) as in Table I, and a small "S" for tests and experiments.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import torch
from torch import nn

from senseexpo_gym.predictors.nets.blocks import ConvBNAct, DeconvBNAct, FFCStage, NetConfig, OccupancyNet


@dataclasses.dataclass(frozen=True)
class LamaConfig(NetConfig):
    """Hyper-parameters of :class:`LamaGenerator` (depth = ``n_blocks``, width = ``base_width``)."""

    SIZE_PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "S": dict(base_width=16, n_blocks=3),
        "M": dict(base_width=64, n_blocks=9),
        "L": dict(base_width=64, n_blocks=18),
    }

    size: str = "M"
    in_channels: int = 3
    base_width: int = 64
    max_width: int = 1024
    n_downsampling: int = 3
    n_blocks: int = 9
    global_ratio: float = 0.75

    def __post_init__(self) -> None:
        super().__post_init__()
        self._require(self.in_channels > 0, "in_channels", "must be a positive int")
        self._require(self.base_width > 0, "base_width", "must be a positive int")
        self._require(self.max_width >= self.base_width, "max_width", "must be an int >= base_width")
        self._require(1 <= self.n_downsampling <= 6, "n_downsampling", "must be an int in [1, 6]")
        self._require(self.n_blocks >= 1, "n_blocks", "must be an int >= 1")
        self._require(0.0 < self.global_ratio < 1.0, "global_ratio", "must lie in (0, 1)")

    def width(self, level: int) -> int:
        """Channel width after ``level`` downsamplings."""
        return min(self.max_width, self.base_width * 2**level)


class LamaGenerator(OccupancyNet):
    """FFC ResNet generator: (N, 3, S, S) windows -> (N, 1, S, S) occupancy logits."""

    arch_name: ClassVar[str] = "lama"
    config_class: ClassVar[type[NetConfig]] = LamaConfig
    config: LamaConfig

    def __init__(self, config: LamaConfig | None = None) -> None:
        super().__init__(config or LamaConfig())
        cfg = self.config
        layers: list[nn.Module] = [ConvBNAct(cfg.in_channels, cfg.width(0), kernel_size=7, padding_mode="reflect")]
        layers += [ConvBNAct(cfg.width(i), cfg.width(i + 1), kernel_size=3, stride=2, padding_mode="reflect") for i in range(cfg.n_downsampling)]
        layers.append(FFCStage(cfg.width(cfg.n_downsampling), cfg.n_blocks, cfg.global_ratio))
        layers += [DeconvBNAct(cfg.width(i + 1), cfg.width(i), kernel_size=3) for i in reversed(range(cfg.n_downsampling))]
        layers.append(nn.Conv2d(cfg.width(0), 1, kernel_size=7, padding=3, padding_mode="reflect"))
        self.layers = nn.Sequential(*layers)

    @property
    def input_multiple_cells(self) -> int:
        return 2**self.config.n_downsampling

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Occupancy logits (N, 1, H, W) for windows (N, 3, H, W)."""
        self.check_input(x)
        return self.layers(x)
