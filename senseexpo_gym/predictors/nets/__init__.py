"""The predictor networks (PyTorch) and the architecture registry checkpoints use to rebuild them.

Every network is an ``nn.Module`` built from a frozen config dataclass (``Config.for_size("S")``
for the paper's presets); ``forward`` returns **logits**, ``probabilities`` the sigmoid.

* ``senseexpo_net``: :class:`SenseExpoNet`, S 0.70M / M 5.10M / L 20.5M parameters (paper: 709K / 5M / 20.6M);
  ablations via ``use_transformer`` / ``use_ffc``.
* ``unet``: :class:`UNet` baseline, S 1.09M / M 5.94M / L 24.6M (paper: 1.1M / 6.1M / 24.5M).
* ``lama``: :class:`LamaGenerator`, S 0.70M / M 27.0M (LaMa) / L 51.0M (Big LaMa).
* ``patch_discriminator``: :class:`PatchDiscriminator`, 1.54M (training only).
"""

from __future__ import annotations

from typing import Any, Mapping

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.predictors.nets.blocks import ConfiguredNet, NetConfig, OccupancyNet, count_parameters
from senseexpo_gym.predictors.nets.discriminator import DiscriminatorConfig, PatchDiscriminator
from senseexpo_gym.predictors.nets.lama import LamaConfig, LamaGenerator
from senseexpo_gym.predictors.nets.senseexpo_net import SenseExpoNet, SenseExpoNetConfig
from senseexpo_gym.predictors.nets.unet import UNet, UNetConfig

#: Architecture name -> network class (its ``config_class`` rebuilds the config).
ARCHITECTURES: dict[str, type[ConfiguredNet]] = {
    cls.arch_name: cls for cls in (SenseExpoNet, UNet, LamaGenerator, PatchDiscriminator)
}


def build_network(arch: str, config: NetConfig | Mapping[str, Any]) -> ConfiguredNet:
    """Build network ``arch`` from its config (a config instance or the dict of ``config.to_dict()``)."""
    if arch not in ARCHITECTURES:
        raise ConfigError(f"unknown network architecture {arch!r}; known: {sorted(ARCHITECTURES)}")
    cls = ARCHITECTURES[arch]
    if not isinstance(config, NetConfig):
        config = cls.config_class.from_dict(config)
    return cls(config)


__all__ = [
    "ARCHITECTURES",
    "ConfiguredNet",
    "DiscriminatorConfig",
    "LamaConfig",
    "LamaGenerator",
    "NetConfig",
    "OccupancyNet",
    "PatchDiscriminator",
    "SenseExpoNet",
    "SenseExpoNetConfig",
    "UNet",
    "UNetConfig",
    "build_network",
    "count_parameters",
]
