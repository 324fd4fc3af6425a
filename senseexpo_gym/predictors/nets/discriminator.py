"""Conditional PatchGAN-style encoder-decoder discriminator used for SenseExpoNet's adversarial training.

Paper Sec. III-B: the input is the 3-channel observed window concatenated with a 1-channel
map, either the ground truth (real) or the generator's prediction (fake) -- pass the
prediction as *probabilities* (``generator.probabilities(windows)``), the same range as the
labels. Four stride-2 4x4 Conv(-BN)-LeakyReLU(0.2) downsampling blocks (32, 64, 128, 256
channels; no BN on the first, as in pix2pix), mirrored by three 4x4 Deconv-BN-ReLU upsampling
blocks with U-Net skip concatenation, then a 3x3 conv patch classifier. ``forward`` returns
**logits** of "real" at half the window resolution, (N, 1, S/2, S/2), for
``BCEWithLogitsLoss`` (the paper's sigmoid classifier is that loss's built-in sigmoid);
``probabilities`` applies the sigmoid. A training loop masks the loss to unknown cells by
down-sampling its mask by :attr:`PatchDiscriminator.output_stride`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import torch
from torch import nn

from senseexpo_gym.errors import PredictorError
from senseexpo_gym.predictors.nets.blocks import ConfiguredNet, ConvBNAct, DeconvBNAct, NetConfig


@dataclasses.dataclass(frozen=True)
class DiscriminatorConfig(NetConfig):
    """Hyper-parameters of :class:`PatchDiscriminator`; the paper's is preset "S" (32, 64, 128, 256)."""

    SIZE_PRESETS: ClassVar[dict[str, dict[str, Any]]] = {"S": dict(widths=(32, 64, 128, 256))}

    size: str = "S"
    window_channels: int = 3
    widths: tuple[int, ...] = (32, 64, 128, 256)
    leaky_slope: float = 0.2

    @property
    def in_channels(self) -> int:
        """Observed window channels + the 1-channel map."""
        return self.window_channels + 1

    def __post_init__(self) -> None:
        super().__post_init__()
        self._require(self.window_channels > 0, "window_channels", "must be a positive int")
        self._require(len(self.widths) >= 2 and min(self.widths) > 0, "widths", "need >= 2 positive ints")
        self._require(0.0 <= self.leaky_slope < 1.0, "leaky_slope", "must lie in [0, 1)")


class PatchDiscriminator(ConfiguredNet):
    """(window (N, 3, S, S), map (N, 1, S, S)) -> per-patch "real" logits (N, 1, S/2, S/2)."""

    arch_name: ClassVar[str] = "patch_discriminator"
    config_class: ClassVar[type[NetConfig]] = DiscriminatorConfig
    config: DiscriminatorConfig

    def __init__(self, config: DiscriminatorConfig | None = None) -> None:
        super().__init__(config or DiscriminatorConfig())
        cfg = self.config
        widths = cfg.widths
        self.down = nn.ModuleList(
            ConvBNAct(cfg.in_channels if i == 0 else widths[i - 1], width, 4, stride=2, padding=1, use_bn=i > 0, leaky_slope=cfg.leaky_slope)
            for i, width in enumerate(widths)
        )
        # Up block j maps level (n-1-j) to level (n-2-j) and concatenates that level's down output.
        self.up = nn.ModuleList(
            DeconvBNAct(widths[level + 1] if level == len(widths) - 2 else 2 * widths[level + 1], widths[level], kernel_size=4)
            for level in reversed(range(len(widths) - 1))
        )
        self.classifier = nn.Conv2d(2 * widths[0], 1, kernel_size=3, padding=1)

    @property
    def input_multiple_cells(self) -> int:
        return 2 ** len(self.config.widths)

    @property
    def output_stride(self) -> int:
        """Window cells per output patch logit along each axis (2: one upsampling fewer than downsamplings)."""
        return 2

    def forward(self, windows: torch.Tensor, occupancy: torch.Tensor) -> torch.Tensor:
        """Patch logits that ``occupancy`` is the real map for ``windows``."""
        if not (torch.jit.is_tracing() or torch.jit.is_scripting()):
            if not isinstance(occupancy, torch.Tensor) or occupancy.dim() != 4 or occupancy.shape[1] != 1:
                raise PredictorError(f"PatchDiscriminator: expected a map of shape (N, 1, H, W), got {tuple(getattr(occupancy, 'shape', ()))}")
            if not isinstance(windows, torch.Tensor) or windows.shape[:1] + windows.shape[2:] != occupancy.shape[:1] + occupancy.shape[2:]:
                raise PredictorError(
                    f"PatchDiscriminator: window batch {tuple(getattr(windows, 'shape', ()))} and map batch {tuple(occupancy.shape)} differ in N, H or W"
                )
        x = torch.cat([windows, occupancy.to(windows.dtype)], dim=1)
        self.check_input(x)
        skips = []
        for block in self.down:
            x = block(x)
            skips.append(x)
        for block, skip in zip(self.up, reversed(skips[:-1]), strict=True):
            x = torch.cat([block(x), skip], dim=1)
        return self.classifier(x)
