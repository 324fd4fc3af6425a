"""Shared building blocks of the predictor networks.

* :class:`NetConfig` / :class:`ConfiguredNet` / :class:`OccupancyNet`: the config-dataclass
  protocol every network follows (plain-dict round trip for checkpoints, ``for_size``
  presets) and the common base of the networks (``forward`` returns **logits**,
  ``probabilities`` the sigmoid); :class:`UNetBackbone` is the encoder-decoder that U-Net
  and SenseExpoNet share.
* Convolution blocks: :class:`ConvBNAct`, :class:`DeconvBNAct`, :class:`UpConcatBlock`
  (the U-Net decoder stage: Deconv, concatenate the skip, Conv-BN-ReLU, optional Dropout).
* Fast Fourier Convolution as in LaMa (Suvorov et al. 2022): :class:`FourierUnit`,
  :class:`SpectralTransform`, :class:`FFC`, :class:`FFCBNAct`, :class:`FFCResnetBlock`,
  :class:`FFCStage` (a single-tensor wrapper that splits channels into local/global).
* :class:`ViTPatchEncoder`: ViT-style patch embedding + learned positional embedding +
  ``nn.TransformerEncoder``, returned as a feature map on the patch grid.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, ClassVar, Mapping, TypeVar

import torch
import torch.nn.functional as F
from torch import nn

from senseexpo_gym.errors import ConfigError, PredictorError

ConfigT = TypeVar("ConfigT", bound="NetConfig")


# --------------------------------------------------------------------------- configs


@dataclasses.dataclass(frozen=True)
class NetConfig:
    """Base of the network configs: a frozen dataclass of plain values with named size presets."""

    #: Preset name -> field overrides; subclasses fill it in.
    SIZE_PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}

    @classmethod
    def for_size(cls: type[ConfigT], size: str, **overrides: Any) -> ConfigT:
        """Build the config of preset ``size`` (e.g. "S", "M", "L"), with field ``overrides`` applied."""
        if size not in cls.SIZE_PRESETS:
            raise ConfigError(f"{cls.__name__}: unknown size {size!r}; presets are {sorted(cls.SIZE_PRESETS)}")
        return cls(**{"size": size, **cls.SIZE_PRESETS[size], **overrides})

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists, numbers, str, bool) that ``torch.load(weights_only=True)`` accepts."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls: type[ConfigT], values: Mapping[str, Any]) -> ConfigT:
        """Rebuild a config from :meth:`to_dict` output; unknown fields raise :class:`ConfigError`."""
        if not isinstance(values, Mapping):
            raise ConfigError(f"{cls.__name__}: config must be a mapping, got {type(values).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown config field(s) {unknown}; known: {sorted(names)}")
        hints = typing.get_type_hints(cls)
        converted = {}
        for key, value in values.items():
            is_tuple = typing.get_origin(hints[key]) is tuple
            converted[key] = tuple(value) if is_tuple and isinstance(value, list) else value
        return cls(**converted)

    def __post_init__(self) -> None:
        """Check every field against its annotation (int, float, bool, str, tuple of ints) before range checks."""
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            value, hint = getattr(self, f.name), hints[f.name]
            if hint is bool:
                valid = isinstance(value, bool)
            elif hint is int:
                valid = isinstance(value, int) and not isinstance(value, bool)
            elif hint is float:
                valid = isinstance(value, (int, float)) and not isinstance(value, bool)
            elif hint is str:
                valid = isinstance(value, str) and bool(value)
            elif typing.get_origin(hint) is tuple:
                valid = isinstance(value, tuple) and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
            else:
                valid = True
            self._require(valid, f.name, f"must be of type {getattr(hint, '__name__', hint)}")

    def _require(self, condition: bool, field_name: str, message: str) -> None:
        """Raise :class:`ConfigError` naming the field and its value unless ``condition`` holds."""
        if not condition:
            raise ConfigError(f"{type(self).__name__}.{field_name} = {getattr(self, field_name)!r}: {message}")


def check_input_batch(x: torch.Tensor, channels: int, multiple_cells: int, network: str) -> None:
    """Raise :class:`PredictorError` unless ``x`` is (N, channels, H, W) with H, W divisible by ``multiple_cells``."""
    if torch.jit.is_tracing() or torch.jit.is_scripting():
        return  # shapes are fixed by the example input while tracing / exporting
    if not isinstance(x, torch.Tensor):
        raise PredictorError(f"{network}: expected a torch.Tensor, got {type(x).__name__}")
    if x.dim() != 4 or x.shape[1] != channels:
        raise PredictorError(f"{network}: expected input of shape (N, {channels}, H, W), got {tuple(x.shape)}")
    height, width = int(x.shape[2]), int(x.shape[3])
    if height % multiple_cells or width % multiple_cells or height == 0 or width == 0:
        raise PredictorError(
            f"{network}: window {height}x{width} cells is not a positive multiple of {multiple_cells} "
            f"(the network's total downsampling factor / patch size)"
        )
    if not x.is_floating_point():
        raise PredictorError(f"{network}: expected a floating-point input, got dtype {x.dtype}")


class ConfiguredNet(nn.Module):
    """A network built from one :class:`NetConfig`, whose ``forward`` returns **logits**.

    Logits let a training loop use ``BCEWithLogitsLoss`` (numerically stable);
    :meth:`probabilities` applies the sigmoid for inference and metrics. ``arch_name`` and
    ``config`` are what a checkpoint stores to rebuild the network.
    """

    #: Registered architecture name, stored in checkpoints.
    arch_name: ClassVar[str] = ""
    #: The config dataclass this network is built from.
    config_class: ClassVar[type[NetConfig]] = NetConfig

    def __init__(self, config: NetConfig) -> None:
        super().__init__()
        if not isinstance(config, self.config_class):
            raise ConfigError(f"{type(self).__name__} needs a {self.config_class.__name__}, got {type(config).__name__}")
        self.config = config

    @property
    def input_multiple_cells(self) -> int:
        """Input height and width must be multiples of this many cells."""
        raise NotImplementedError

    @property
    def in_channels(self) -> int:
        """Number of input channels."""
        return int(getattr(self.config, "in_channels", 3))

    def check_input(self, x: torch.Tensor) -> None:
        """Raise :class:`PredictorError` on a batch this network cannot take."""
        check_input_batch(x, self.in_channels, self.input_multiple_cells, f"{type(self).__name__}[{getattr(self.config, 'size', '?')}]")

    def probabilities(self, *inputs: torch.Tensor) -> torch.Tensor:
        """The sigmoid of :meth:`forward`: probabilities in [0, 1]."""
        return torch.sigmoid(self(*inputs))


class OccupancyNet(ConfiguredNet):
    """Base of the map predictors: (N, 3, S, S) binary windows -> (N, 1, S, S) occupancy logits.

    ``forward(x) == logits_from_features(deterministic_features(x))``: a network whose dropout layers all lie in
    the second part says so by overriding both, and MC-dropout passes then compute the first part once.
    """

    def deterministic_features(self, x: torch.Tensor) -> Any:
        """The part of the forward pass before the first dropout layer (by default none: the input itself)."""
        return x

    def logits_from_features(self, features: Any) -> torch.Tensor:
        """The rest of the forward pass, from :meth:`deterministic_features`' output."""
        return self(features)


def count_parameters(model: nn.Module, trainable_only: bool = False) -> int:
    """Number of parameters (scalars) of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


# --------------------------------------------------------------------------- convolution blocks


class ConvBNAct(nn.Sequential):
    """Conv2d (no bias) -> BatchNorm2d -> ReLU (or LeakyReLU); "same" padding for odd kernels by default."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int = 3,
        stride: int = 1,
        padding: int | None = None,
        padding_mode: str = "zeros",
        use_bn: bool = True,
        leaky_slope: float = 0.0,
    ) -> None:
        pad = (kernel_size - 1) // 2 if padding is None else padding
        layers: list[nn.Module] = [
            nn.Conv2d(in_channels, out_channels, kernel_size, stride, pad, bias=not use_bn, padding_mode=padding_mode)
        ]
        if use_bn:
            layers.append(nn.BatchNorm2d(out_channels))
        layers.append(nn.LeakyReLU(leaky_slope, inplace=True) if leaky_slope > 0 else nn.ReLU(inplace=True))
        super().__init__(*layers)


def deconv2x(in_channels: int, out_channels: int, kernel_size: int, bias: bool) -> nn.ConvTranspose2d:
    """ConvTranspose2d that exactly doubles height and width for kernel sizes 2, 3 and 4."""
    padding = (kernel_size - 1) // 2
    return nn.ConvTranspose2d(
        in_channels, out_channels, kernel_size, stride=2, padding=padding, output_padding=2 + 2 * padding - kernel_size, bias=bias
    )


class DeconvBNAct(nn.Sequential):
    """Deconv (x2 upsampling, no bias) -> BatchNorm2d -> ReLU."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3) -> None:
        super().__init__(deconv2x(in_channels, out_channels, kernel_size, bias=False), nn.BatchNorm2d(out_channels), nn.ReLU(inplace=True))


class UpConcatBlock(nn.Module):
    """U-Net decoder stage restoring one scale: Deconv (x2) -> concat skip -> ``n_convs`` x Conv-BN-ReLU -> Dropout."""

    def __init__(self, in_channels: int, skip_channels: int, out_channels: int, n_convs: int = 1, dropout_p: float = 0.0) -> None:
        super().__init__()
        self.up = deconv2x(in_channels, out_channels, kernel_size=2, bias=True)
        convs = [ConvBNAct(out_channels + skip_channels if i == 0 else out_channels, out_channels) for i in range(n_convs)]
        self.convs = nn.Sequential(*convs)
        self.dropout = nn.Dropout(dropout_p) if dropout_p > 0 else nn.Identity()

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        return self.dropout(self.convs(torch.cat([self.up(x), skip], dim=1)))


class EncoderLevel(nn.Sequential):
    """U-Net encoder level: optional 2x2 max-pool, then ``n_convs`` x Conv-BN-ReLU."""

    def __init__(self, in_channels: int, out_channels: int, n_convs: int, downsample: bool) -> None:
        layers: list[nn.Module] = [nn.MaxPool2d(2)] if downsample else []
        layers += [ConvBNAct(in_channels if i == 0 else out_channels, out_channels) for i in range(n_convs)]
        super().__init__(*layers)


class UNetBackbone(nn.Module):
    """Encoder-decoder with skip connections shared by U-Net and SenseExpoNet, ending in a 1x1 logit head.

    ``encode`` returns every level's features (full resolution first); ``decode`` takes the
    bottleneck (optionally widened by ``bottleneck_extra_channels`` of concatenated context)
    and the skips, and returns (N, 1, H, W) logits. Dropout follows the ``dropout_levels``
    deepest decoder blocks.
    """

    def __init__(
        self,
        in_channels: int,
        widths: tuple[int, ...],
        convs_per_level: int,
        bottleneck_extra_channels: int = 0,
        dropout_p: float = 0.0,
        dropout_levels: int = 0,
        decoder_widths: tuple[int, ...] | None = None,
    ) -> None:
        super().__init__()
        decoder_widths = tuple(widths) if decoder_widths is None else tuple(decoder_widths)
        if len(decoder_widths) != len(widths):
            raise ValueError(f"decoder_widths {decoder_widths} must have one width per encoder level ({len(widths)})")
        self.encoder = nn.ModuleList(
            EncoderLevel(in_channels if i == 0 else widths[i - 1], width, convs_per_level, downsample=i > 0) for i, width in enumerate(widths)
        )
        self.decoder = nn.ModuleList()
        n_up = len(widths) - 1
        for step in range(n_up):  # deepest first
            level = n_up - 1 - step
            # the first block takes the (widened) bottleneck, every later one the decoder block below it
            in_up = widths[level + 1] + bottleneck_extra_channels if step == 0 else decoder_widths[level + 1]
            dropout = dropout_p if step < dropout_levels else 0.0
            self.decoder.append(UpConcatBlock(in_up, widths[level], decoder_widths[level], convs_per_level, dropout))
        self.head = nn.Conv2d(decoder_widths[0], 1, kernel_size=1)

    def pruned_decoder_state(self, wider: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """This backbone's decoder and head tensors cut from the state dict of a same-encoder backbone with a wider decoder.

        Structured pruning as in network slimming (Liu et al. 2017): each convolution keeps the output channels whose
        BatchNorm scale |gamma| is largest, each deconvolution the channels its next convolution weighs most (L1 of
        their input slices); every following tensor keeps the matching input channels, so a student starts from the
        teacher's strongest paths instead of from scratch. Keys are relative to the backbone (``decoder.0.up.weight``).
        """
        own = self.state_dict()
        pruned: dict[str, torch.Tensor] = {}

        def strongest(scores: torch.Tensor, count: int) -> torch.Tensor:
            return torch.sort(torch.topk(scores, count).indices).values

        previous: torch.Tensor | None = None  # input channels the next tensor keeps (None = all: the bottleneck)
        for b, block in enumerate(self.decoder):
            key = f"decoder.{b}."
            up_weight = wider[key + "up.weight"]
            if previous is not None:
                up_weight = up_weight[previous]
            first_conv = wider[key + "convs.0.0.weight"]
            wide_up = up_weight.shape[1]
            if first_conv.shape[0] != wide_up or own[key + "up.weight"].shape[1] > wide_up:
                raise PredictorError(f"cannot prune decoder block {b}: the source's widths do not contain this backbone's")
            up_keep = strongest(first_conv[:, :wide_up].abs().sum(dim=(0, 2, 3)), own[key + "up.weight"].shape[1])
            pruned[key + "up.weight"] = up_weight[:, up_keep]
            pruned[key + "up.bias"] = wider[key + "up.bias"][up_keep]
            skip = torch.arange(wide_up, first_conv.shape[1])
            previous = torch.cat([up_keep, skip])
            for j in range(len(block.convs)):
                conv, norm = f"{key}convs.{j}.0.", f"{key}convs.{j}.1."
                keep = strongest(wider[norm + "weight"].abs(), own[conv + "weight"].shape[0])
                pruned[conv + "weight"] = wider[conv + "weight"][keep][:, previous]
                for name in ("weight", "bias", "running_mean", "running_var"):
                    pruned[norm + name] = wider[norm + name][keep]
                pruned[norm + "num_batches_tracked"] = wider[norm + "num_batches_tracked"]
                previous = keep
        pruned["head.weight"] = wider["head.weight"][:, previous]
        pruned["head.bias"] = wider["head.bias"]
        mis_shaped = [name for name, tensor in pruned.items() if tensor.shape != own[name].shape]
        unfilled = sorted({name for name in own if name.startswith(("decoder.", "head."))} - set(pruned))
        if mis_shaped or unfilled:
            raise PredictorError(f"cannot prune the decoder: tensors {mis_shaped or unfilled} do not fit")
        return {name: tensor.clone() for name, tensor in pruned.items()}

    def encode(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Features of every encoder level, full resolution first, bottleneck last."""
        features = []
        for level in self.encoder:
            x = level(x)
            features.append(x)
        return features

    def decode(self, bottleneck: torch.Tensor, skips: list[torch.Tensor]) -> torch.Tensor:
        """Logits (N, 1, H, W) from the bottleneck and the shallower levels' skips (full resolution first)."""
        x = bottleneck
        for block, skip in zip(self.decoder, reversed(skips), strict=True):
            x = block(x, skip)
        return self.head(x)


# --------------------------------------------------------------------------- Fast Fourier Convolution


class FourierUnit(nn.Module):
    """Global mixing in the frequency domain: rfft2 -> 1x1 Conv-BN-ReLU on (real, imag) channels -> irfft2."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.out_channels = out_channels
        self.conv = nn.Conv2d(in_channels * 2, out_channels * 2, kernel_size=1, bias=False)
        self.bn = nn.BatchNorm2d(out_channels * 2)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        batch, _, height, width = x.shape
        spectrum = torch.fft.rfft2(x.float(), norm="ortho")  # (N, C, H, W//2+1) complex
        stacked = torch.cat([spectrum.real, spectrum.imag], dim=1)  # (N, 2C, H, W//2+1)
        mixed = self.relu(self.bn(self.conv(stacked)))
        real, imag = torch.chunk(mixed, 2, dim=1)
        return torch.fft.irfft2(torch.complex(real, imag), s=(height, width), norm="ortho").to(x.dtype)


class SpectralTransform(nn.Module):
    """LaMa's spectral branch: 1x1 Conv-BN-ReLU to half width -> FourierUnit (residual) -> 1x1 conv back."""

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1) -> None:
        super().__init__()
        hidden = max(out_channels // 2, 1)
        self.downsample = nn.AvgPool2d(2, 2) if stride == 2 else nn.Identity()
        self.reduce = ConvBNAct(in_channels, hidden, kernel_size=1)
        self.fourier = FourierUnit(hidden, hidden)
        self.expand = nn.Conv2d(hidden, out_channels, kernel_size=1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.reduce(self.downsample(x))
        return self.expand(x + self.fourier(x))


def split_channels(channels: int, global_ratio: float) -> tuple[int, int]:
    """(local, global) channel counts of an FFC tensor pair, as LaMa rounds them."""
    global_channels = int(channels * global_ratio)
    return channels - global_channels, global_channels


class FFC(nn.Module):
    """Fast Fourier Convolution: local->local, local->global, global->local convs plus a global->global spectral transform."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int,
        ratio_gin: float,
        ratio_gout: float,
        stride: int = 1,
        padding_mode: str = "reflect",
    ) -> None:
        super().__init__()
        in_cl, in_cg = split_channels(in_channels, ratio_gin)
        out_cl, out_cg = split_channels(out_channels, ratio_gout)
        pad = (kernel_size - 1) // 2

        def conv(cin: int, cout: int) -> nn.Module | None:
            if cin == 0 or cout == 0:
                return None
            return nn.Conv2d(cin, cout, kernel_size, stride, pad, bias=False, padding_mode=padding_mode)

        self.out_local_channels, self.out_global_channels = out_cl, out_cg
        self.convl2l = conv(in_cl, out_cl)
        self.convl2g = conv(in_cl, out_cg)
        self.convg2l = conv(in_cg, out_cl)
        self.convg2g = SpectralTransform(in_cg, out_cg, stride) if in_cg and out_cg else None

    def forward(self, x_local: torch.Tensor | None, x_global: torch.Tensor | None) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        out_local = _sum_branches(self.convl2l, x_local, self.convg2l, x_global)
        out_global = _sum_branches(self.convl2g, x_local, self.convg2g, x_global)
        return out_local, out_global


def _sum_branches(
    from_local: nn.Module | None, x_local: torch.Tensor | None, from_global: nn.Module | None, x_global: torch.Tensor | None
) -> torch.Tensor | None:
    """Sum of the branches that exist (``None`` when neither does)."""
    parts = [m(x) for m, x in ((from_local, x_local), (from_global, x_global)) if m is not None and x is not None]
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else parts[0] + parts[1]


class FFCBNAct(nn.Module):
    """FFC followed by BatchNorm + ReLU on each of the local and global outputs."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, ratio_gin: float, ratio_gout: float) -> None:
        super().__init__()
        self.ffc = FFC(in_channels, out_channels, kernel_size, ratio_gin, ratio_gout)
        self.act_local = _bn_relu(self.ffc.out_local_channels)
        self.act_global = _bn_relu(self.ffc.out_global_channels)

    def forward(self, x_local: torch.Tensor | None, x_global: torch.Tensor | None) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        y_local, y_global = self.ffc(x_local, x_global)
        if y_local is not None and self.act_local is not None:
            y_local = self.act_local(y_local)
        if y_global is not None and self.act_global is not None:
            y_global = self.act_global(y_global)
        return y_local, y_global


def _bn_relu(channels: int) -> nn.Module | None:
    return nn.Sequential(nn.BatchNorm2d(channels), nn.ReLU(inplace=True)) if channels else None


class FFCResnetBlock(nn.Module):
    """LaMa's residual block: two 3x3 FFC-BN-ReLU layers on a (local, global) pair with a skip connection."""

    def __init__(self, channels: int, global_ratio: float) -> None:
        super().__init__()
        self.conv1 = FFCBNAct(channels, channels, 3, global_ratio, global_ratio)
        self.conv2 = FFCBNAct(channels, channels, 3, global_ratio, global_ratio)

    def forward(self, x_local: torch.Tensor, x_global: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        y_local, y_global = self.conv2(*self.conv1(x_local, x_global))
        assert y_local is not None and y_global is not None
        return x_local + y_local, x_global + y_global


class FFCStage(nn.Module):
    """``n_blocks`` FFC residual blocks on one tensor: split channels (local | global), run, concatenate back."""

    def __init__(self, channels: int, n_blocks: int, global_ratio: float) -> None:
        super().__init__()
        self.local_channels, global_channels = split_channels(channels, global_ratio)
        if self.local_channels == 0 or global_channels == 0:
            raise ConfigError(f"FFC stage: {channels} channels at global ratio {global_ratio} leave an empty local or global part")
        self.blocks = nn.ModuleList(FFCResnetBlock(channels, global_ratio) for _ in range(n_blocks))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x_local, x_global = x[:, : self.local_channels], x[:, self.local_channels :]
        for block in self.blocks:
            x_local, x_global = block(x_local, x_global)
        return torch.cat([x_local, x_global], dim=1)


# --------------------------------------------------------------------------- ViT patch encoder


class ViTPatchEncoder(nn.Module):
    """ViT-style encoder: non-overlapping patches -> linear embedding + learned positional embedding -> Transformer.

    The positional embedding is learned for the training window (``window_cells / patch_cells``
    patches per side); for another window size divisible by ``patch_cells`` it is resampled
    bicubically, which works but is outside what the network was trained on.
    ``use_transformer=False`` keeps only the patch embedding (the "FFC only" ablation).
    """

    def __init__(
        self,
        in_channels: int,
        patch_cells: int,
        window_cells: int,
        embed_dim: int,
        n_layers: int,
        n_heads: int,
        mlp_ratio: float,
        use_transformer: bool = True,
    ) -> None:
        super().__init__()
        self.patch_cells = patch_cells
        self.train_grid = window_cells // patch_cells
        self.embed = nn.Conv2d(in_channels, embed_dim, kernel_size=patch_cells, stride=patch_cells)
        self.transformer: nn.Module | None = None
        self.position: nn.Parameter | None = None
        if use_transformer:
            # (1, tokens, dim) in row-major patch order, as in ViT
            self.position = nn.Parameter(torch.zeros(1, self.train_grid * self.train_grid, embed_dim))
            nn.init.trunc_normal_(self.position, std=0.02)
            layer = nn.TransformerEncoderLayer(
                embed_dim,
                n_heads,
                dim_feedforward=int(round(embed_dim * mlp_ratio)),
                dropout=0.0,
                activation="gelu",
                batch_first=True,
                norm_first=True,
            )
            self.transformer = nn.TransformerEncoder(layer, n_layers, norm=nn.LayerNorm(embed_dim), enable_nested_tensor=False)

    def positions_for(self, grid_h: int, grid_w: int) -> torch.Tensor:
        """The (1, grid_h * grid_w, dim) positional embedding, bicubically resampled off the training grid."""
        assert self.position is not None
        if (grid_h, grid_w) == (self.train_grid, self.train_grid):
            return self.position
        grid = self.position.transpose(1, 2).reshape(1, -1, self.train_grid, self.train_grid)
        grid = F.interpolate(grid, size=(grid_h, grid_w), mode="bicubic", align_corners=False)
        return grid.flatten(2).transpose(1, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, C, H, W) -> (N, embed_dim, H / patch, W / patch) feature map."""
        tokens = self.embed(x)
        if self.transformer is None:
            return tokens
        batch, dim, grid_h, grid_w = tokens.shape
        sequence = (tokens.flatten(2).transpose(1, 2) + self.positions_for(grid_h, grid_w)).contiguous()  # (N, tokens, dim)
        encoded = self.transformer(sequence)
        return encoded.transpose(1, 2).reshape(batch, dim, grid_h, grid_w)
