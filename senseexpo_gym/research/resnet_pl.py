"""ResNetPL, LaMa's high-receptive-field perceptual loss (the paper's ``L_ResNetPL``).

The loss compares the feature maps of a frozen, ADE20k-trained *dilated* ResNet50 encoder
(CSAIL's ``resnet50dilated`` from semantic-segmentation-pytorch, the one LaMa uses) on the
predicted and the ground-truth map: ``sum over the 4 stages of MSE(features(pred), features(gt))``,
exactly LaMa's ``ResNetPL`` (its ``weight`` is applied by the trainer as ``w2``).

Maps are turned into images the way a map is drawn: intensity = 1 - occupancy (free white,
walls black), replicated to three channels and normalised with the ImageNet mean / std.

Weights are never downloaded: :meth:`ResNetPerceptualLoss.pretrained` reads
``ade20k_resnet50dilated_encoder.pth`` (LaMa's ``ade20k/ade20k-resnet50dilated-ppm/encoder_epoch_20.pth``
renamed; keys as that file) from ``weights_dir``, ``$SENSEEXPO_WEIGHTS`` or torch hub's cache,
and raises a :class:`~senseexpo_gym.errors.MapNotFoundError` naming the file when it is absent.

Cost: the encoder runs at output stride 8 with 1024 / 2048 channels in its last stages; on a
CPU it is several times the cost of a SenseExpoNet-S training step (use a GPU for it).
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from senseexpo_gym.errors import PredictorError
from senseexpo_gym.research.image_metrics import load_matching_state, read_state_dict, find_weights_file

WEIGHTS_FILE = "ade20k_resnet50dilated_encoder.pth"
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
#: ResNet50's blocks per stage and the stages' bottleneck widths.
_STAGE_BLOCKS = (3, 4, 6, 3)
_STAGE_PLANES = (64, 128, 256, 512)
_EXPANSION = 4


def _conv3x3(in_channels: int, out_channels: int, stride: int = 1, dilation: int = 1) -> nn.Conv2d:
    return nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=dilation, dilation=dilation, bias=False)


class _Bottleneck(nn.Module):
    """ResNet bottleneck (1x1, 3x3 with the stride / dilation, 1x1 to 4x width) with an identity or 1x1 shortcut."""

    def __init__(self, in_channels: int, planes: int, stride: int, dilation: int) -> None:
        super().__init__()
        out_channels = planes * _EXPANSION
        self.conv1 = nn.Conv2d(in_channels, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = _conv3x3(planes, planes, stride, dilation)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, out_channels, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out_channels)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_channels != out_channels:
            self.downsample = nn.Sequential(nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False), nn.BatchNorm2d(out_channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.bn1(self.conv1(x)))
        out = F.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        shortcut = x if self.downsample is None else self.downsample(x)
        return F.relu(out + shortcut)


class DilatedResNet50(nn.Module):
    """CSAIL's ``resnet50dilated`` encoder (deep 3-conv stem, output stride 8): (N, 3, H, W) -> the 4 stage outputs.

    Stages 3 and 4 keep the stride-8 resolution: their strides become dilations 2 and 4 (the first
    block of each at half that dilation), as CSAIL's ``ResnetDilated(dilate_scale=8)`` rewrites them.
    Stage outputs: 256 channels at H/4, 512 / 1024 / 2048 channels at H/8.
    """

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = _conv3x3(3, 64, stride=2)
        self.bn1 = nn.BatchNorm2d(64)
        self.conv2 = _conv3x3(64, 64)
        self.bn2 = nn.BatchNorm2d(64)
        self.conv3 = _conv3x3(64, 128)
        self.bn3 = nn.BatchNorm2d(128)
        in_channels = 128
        strides, dilations = (1, 2, 1, 1), (1, 1, 2, 4)
        for index, (blocks, planes, stride, dilation) in enumerate(zip(_STAGE_BLOCKS, _STAGE_PLANES, strides, dilations, strict=True)):
            layer = []
            for block in range(blocks):
                first_dilation = max(dilation // 2, 1)
                layer.append(_Bottleneck(in_channels, planes, stride if block == 0 else 1, first_dilation if block == 0 else dilation))
                in_channels = planes * _EXPANSION
            setattr(self, f"layer{index + 1}", nn.Sequential(*layer))

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.relu(self.bn2(self.conv2(x)))
        x = F.relu(self.bn3(self.conv3(x)))
        x = F.max_pool2d(x, kernel_size=3, stride=2, padding=1)
        features = []
        for layer in (self.layer1, self.layer2, self.layer3, self.layer4):
            x = layer(x)
            features.append(x)
        return features


def occupancy_to_image(occupancy: torch.Tensor) -> torch.Tensor:
    """(N, 1, H, W) occupancy in [0, 1] -> the ImageNet-normalised (N, 3, H, W) picture of the map (free = white)."""
    if occupancy.ndim != 4 or occupancy.shape[1] != 1:
        raise PredictorError(f"ResNetPL: maps must be (N, 1, H, W), got {tuple(occupancy.shape)}")
    image = (1.0 - occupancy).expand(-1, 3, -1, -1)
    mean = torch.tensor(IMAGENET_MEAN, dtype=image.dtype, device=image.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=image.dtype, device=image.device).view(1, 3, 1, 1)
    return (image - mean) / std


class ResNetPerceptualLoss(nn.Module):
    """``L_ResNetPL(pred, gt)`` = sum over the encoder's 4 stages of the MSE between their features (frozen encoder)."""

    def __init__(self, encoder: DilatedResNet50) -> None:
        super().__init__()
        self.encoder = encoder.eval()
        for parameter in self.encoder.parameters():
            parameter.requires_grad_(False)

    @classmethod
    def pretrained(cls, weights_dir: str | Path | None = None) -> "ResNetPerceptualLoss":
        """The loss with the ADE20k encoder read from :data:`WEIGHTS_FILE` (see the module docstring)."""
        path = find_weights_file(WEIGHTS_FILE, "ResNetPL (ADE20k dilated ResNet50)", weights_dir)
        return cls.from_file(path)

    @classmethod
    def from_file(cls, path: str | Path) -> "ResNetPerceptualLoss":
        """The loss with encoder weights read from ``path`` (keys of CSAIL's / LaMa's encoder file; a ``module.`` prefix is accepted)."""
        path = Path(path)
        state = read_state_dict(path, "ResNetPL")
        state = {key.removeprefix("module."): value for key, value in state.items()}
        encoder = DilatedResNet50()
        load_matching_state(encoder, state, path, "ResNetPL")
        return cls(encoder)

    def train(self, mode: bool = True) -> "ResNetPerceptualLoss":
        """The encoder stays in eval mode (frozen BatchNorm statistics) whatever the trainer asks."""
        super().train(mode)
        self.encoder.eval()
        return self

    def forward(self, predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Scalar loss for (N, 1, H, W) predicted probabilities and 0/1 labels; gradients flow into ``predicted`` only."""
        if predicted.shape != target.shape:
            raise PredictorError(f"ResNetPL: predicted {tuple(predicted.shape)} and target {tuple(target.shape)} differ in shape")
        predicted_features = self.encoder(occupancy_to_image(predicted))
        with torch.no_grad():
            target_features = self.encoder(occupancy_to_image(target))
        return torch.stack([F.mse_loss(p, t) for p, t in zip(predicted_features, target_features, strict=True)]).sum()
