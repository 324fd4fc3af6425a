"""Prediction-quality metrics of the paper (Sec. IV-A): PSNR, SSIM, LPIPS (AlexNet / VGG) and FID (Inception).

Inputs are occupancy maps with values in [0, 1] (data range 1): predicted probabilities and
ground-truth labels, shaped (H, W), (N, H, W) or (N, 1, H, W), as numpy arrays or tensors.

* :func:`psnr` = 10 log10(1 / MSE) per map (identical maps give ``inf``); :func:`ssim` is
  Wang et al. 2004 with an 11-tap Gaussian window (sigma 1.5), K1 = 0.01, K2 = 0.03,
  population covariances, averaged over the window positions that fit in the map (as
  scikit-image's ``structural_similarity(gaussian_weights=True, use_sample_covariance=False)``).
  ``reduction="mean"`` averages the per-map values, ``"none"`` returns them.
* LPIPS and FID are computed here from backbone features (:func:`lpips_distance`,
  :func:`frechet_distance`), so any feature extractor can be plugged in. The standard
  pretrained backbones are *never downloaded*: their weight files are read from
  ``weights_dir`` or the folder named by the ``SENSEEXPO_WEIGHTS`` environment variable,
  then torch hub's cache (``$TORCH_HOME/hub/checkpoints``); missing files raise
  :class:`~senseexpo_gym.errors.MapNotFoundError` naming the file and where to put it:

  * ``alexnet-owt-7be5be79.pth``: torchvision's ImageNet AlexNet weights (LPIPS-Alex backbone);
  * ``vgg16-397923af.pth``: torchvision's ImageNet VGG-16 weights (LPIPS-VGG backbone);
  * ``lpips_v0.1_alex.pth`` / ``lpips_v0.1_vgg.pth``: the LPIPS v0.1 linear layers, i.e.
    ``lpips/weights/v0.1/alex.pth`` / ``vgg.pth`` of the ``lpips`` PyPI package (used from the
    installed package directly when it is importable and the file is not in the folder);
  * ``pt_inception-2015-12-05-6726825d.pth``: pytorch-fid's FID Inception-v3 weights.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from typing import Callable, Literal, Sequence

import numpy as np
import scipy.linalg
import torch
import torch.nn.functional as F
from torch import nn

from senseexpo_gym.errors import ConfigError, MapNotFoundError, PredictorError

WEIGHTS_ENV = "SENSEEXPO_WEIGHTS"
SSIM_SIGMA = 1.5
SSIM_RADIUS_CELLS = 5  # int(3.5 * 1.5 + 0.5): an 11-tap window, scikit-image's default truncation
SSIM_K1, SSIM_K2 = 0.01, 0.03

Reduction = Literal["mean", "none"]
FeatureExtractor = Callable[[torch.Tensor], Sequence[torch.Tensor]]


# --------------------------------------------------------------------------- input handling


def as_map_batch(maps: object, what: str) -> torch.Tensor:
    """``maps`` as a float64 (N, 1, H, W) tensor with values in [0, 1], or a :class:`PredictorError`."""
    if isinstance(maps, np.ndarray):
        tensor = torch.from_numpy(np.asarray(maps, dtype=np.float64))
    elif isinstance(maps, torch.Tensor):
        tensor = maps.detach().to("cpu", torch.float64)
    else:
        raise PredictorError(f"{what}: expected a numpy array or torch tensor, got {type(maps).__name__}")
    if tensor.dim() == 2:
        tensor = tensor[None, None]
    elif tensor.dim() == 3:
        tensor = tensor[:, None]
    elif not (tensor.dim() == 4 and tensor.shape[1] == 1):
        raise PredictorError(f"{what}: expected maps of shape (H, W), (N, H, W) or (N, 1, H, W), got {tuple(tensor.shape)}")
    if tensor.numel() == 0:
        raise PredictorError(f"{what}: empty map batch {tuple(tensor.shape)}")
    if not torch.isfinite(tensor).all():
        raise PredictorError(f"{what}: contains NaN or infinite values")
    low, high = float(tensor.min()), float(tensor.max())
    if low < 0.0 or high > 1.0:
        raise PredictorError(f"{what}: values span [{low:.4g}, {high:.4g}], outside the data range [0, 1]")
    return tensor


def _pair(prediction: object, target: object) -> tuple[torch.Tensor, torch.Tensor]:
    pred, true = as_map_batch(prediction, "prediction"), as_map_batch(target, "target")
    if pred.shape != true.shape:
        raise PredictorError(f"prediction shape {tuple(pred.shape)} differs from target shape {tuple(true.shape)}")
    return pred, true


def _reduce(values: torch.Tensor | np.ndarray, reduction: Reduction) -> float | np.ndarray:
    per_map = values.numpy() if isinstance(values, torch.Tensor) else np.asarray(values)
    if reduction == "none":
        return per_map.astype(np.float64)
    if reduction == "mean":
        return float(np.mean(per_map))
    raise ConfigError(f"reduction must be 'mean' or 'none', got {reduction!r}")


# --------------------------------------------------------------------------- PSNR and SSIM


def psnr(prediction: object, target: object, reduction: Reduction = "mean") -> float | np.ndarray:
    """Peak signal-to-noise ratio 10 log10(1 / MSE) per map (data range 1); ``inf`` for identical maps."""
    pred, true = _pair(prediction, target)
    mse = ((pred - true) ** 2).flatten(1).mean(dim=1)
    with np.errstate(divide="ignore"):
        values = 10.0 * np.log10(1.0 / mse.numpy())
    return _reduce(values, reduction)


def _gaussian_taps() -> torch.Tensor:
    offsets = torch.arange(-SSIM_RADIUS_CELLS, SSIM_RADIUS_CELLS + 1, dtype=torch.float64)
    taps = torch.exp(-0.5 * offsets**2 / SSIM_SIGMA**2)
    return taps / taps.sum()


def _gaussian_valid(x: torch.Tensor) -> torch.Tensor:
    """Separable 11x11 Gaussian filter keeping only positions where the window fits ("valid")."""
    taps = _gaussian_taps()
    x = F.conv2d(x, taps.view(1, 1, -1, 1))
    return F.conv2d(x, taps.view(1, 1, 1, -1))


def ssim(prediction: object, target: object, reduction: Reduction = "mean") -> float | np.ndarray:
    """Structural similarity per map (Gaussian window 11 / sigma 1.5, K1 = 0.01, K2 = 0.03, data range 1)."""
    pred, true = _pair(prediction, target)
    window = 2 * SSIM_RADIUS_CELLS + 1
    if min(pred.shape[-2:]) < window:
        raise PredictorError(f"SSIM needs maps of at least {window}x{window} cells, got {tuple(pred.shape[-2:])}")
    c1, c2 = SSIM_K1**2, SSIM_K2**2
    mu_p, mu_t = _gaussian_valid(pred), _gaussian_valid(true)
    var_p = _gaussian_valid(pred * pred) - mu_p**2
    var_t = _gaussian_valid(true * true) - mu_t**2
    cov = _gaussian_valid(pred * true) - mu_p * mu_t
    similarity = ((2 * mu_p * mu_t + c1) * (2 * cov + c2)) / ((mu_p**2 + mu_t**2 + c1) * (var_p + var_t + c2))
    return _reduce(similarity.flatten(1).mean(dim=1), reduction)


# --------------------------------------------------------------------------- weight files


def find_weights_file(filename: str, purpose: str, weights_dir: str | Path | None = None) -> Path:
    """Path of a pretrained-weights file in ``weights_dir`` / ``$SENSEEXPO_WEIGHTS`` / torch hub's cache, else a clear error."""
    folders: list[Path] = []
    if weights_dir is not None:
        folders.append(Path(weights_dir))
    elif os.environ.get(WEIGHTS_ENV):
        folders.append(Path(os.environ[WEIGHTS_ENV]))
    folders.append(Path(torch.hub.get_dir()) / "checkpoints")
    for folder in folders:
        if (folder / filename).is_file():
            return folder / filename
    where = f"weights_dir={str(weights_dir)!r}" if weights_dir is not None else f"${WEIGHTS_ENV}={os.environ.get(WEIGHTS_ENV, '<unset>')!r}"
    raise MapNotFoundError(
        f"{purpose} needs the pretrained weights file {filename!r}, which is not in {[str(f) for f in folders]}: "
        f"place it in the folder named by {where} (or set {WEIGHTS_ENV} / pass weights_dir); nothing is downloaded"
    )


def read_state_dict(path: Path, purpose: str) -> dict[str, torch.Tensor]:
    """The tensors of a local weights file (``torch.load`` weights-only), or a :class:`PredictorError` naming the file."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise PredictorError(f"{purpose}: weights file {path} is corrupt or not a torch state dict: {type(exc).__name__}: {exc}") from exc
    if not isinstance(state, dict):
        raise PredictorError(f"{purpose}: weights file {path} holds a {type(state).__name__}, not a state dict")
    return state


def load_matching_state(module: nn.Module, state: dict[str, torch.Tensor], path: Path, purpose: str) -> None:
    """Load the tensors ``module`` needs from ``state`` (extra keys such as classifiers are ignored)."""
    own = module.state_dict()
    needed = [name for name in own if not name.endswith("num_batches_tracked")]
    missing = [name for name in needed if name not in state]
    mis_shaped = [f"{name} {tuple(state[name].shape)} vs {tuple(own[name].shape)}" for name in needed if name in state and state[name].shape != own[name].shape]
    if missing or mis_shaped:
        raise PredictorError(f"{purpose}: weights file {path} does not fit: missing {missing[:5]}, mis-shaped {mis_shaped[:5]}")
    module.load_state_dict({name: state[name] for name in needed}, strict=False)


# --------------------------------------------------------------------------- LPIPS


def normalize_channels(features: torch.Tensor, eps: float = 1e-10) -> torch.Tensor:
    """Unit-normalise each spatial position's feature vector (LPIPS's channel normalisation)."""
    return features / (torch.sqrt((features**2).sum(dim=1, keepdim=True)) + eps)


def lpips_distance(
    features_a: Sequence[torch.Tensor], features_b: Sequence[torch.Tensor], channel_weights: Sequence[torch.Tensor] | None = None
) -> torch.Tensor:
    """LPIPS per image (N,): sum over layers of the spatial mean of channel-weighted squared normalised differences.

    ``channel_weights[l]`` (C_l,) are LPIPS's learned non-negative linear weights; ``None``
    weights every channel 1 (the un-learned "baseline" variant of Zhang et al. 2018).
    """
    if len(features_a) != len(features_b) or not features_a:
        raise PredictorError(f"LPIPS: got {len(features_a)} and {len(features_b)} feature layers; need the same non-zero number")
    if channel_weights is not None and len(channel_weights) != len(features_a):
        raise PredictorError(f"LPIPS: {len(channel_weights)} weight vectors for {len(features_a)} feature layers")
    total = torch.zeros(features_a[0].shape[0], dtype=torch.float64)
    for layer, (fa, fb) in enumerate(zip(features_a, features_b, strict=True)):
        if fa.shape != fb.shape:
            raise PredictorError(f"LPIPS: layer {layer} features differ in shape: {tuple(fa.shape)} vs {tuple(fb.shape)}")
        squared = (normalize_channels(fa.double()) - normalize_channels(fb.double())) ** 2
        if channel_weights is not None:
            weights = channel_weights[layer].double().flatten()
            if weights.numel() != squared.shape[1]:
                raise PredictorError(f"LPIPS: layer {layer} has {squared.shape[1]} channels but {weights.numel()} weights")
            squared = squared * weights.view(1, -1, 1, 1)
        total = total + squared.sum(dim=1).flatten(1).mean(dim=1).cpu()
    return total


#: ImageNet normalisation of LPIPS v0.1 for inputs in [-1, 1].
_LPIPS_SHIFT = (-0.030, -0.088, -0.188)
_LPIPS_SCALE = (0.458, 0.448, 0.450)


class _LayerTap(nn.Module):
    """Runs ``features`` (an ``nn.Sequential``) and returns the outputs of the layers at ``taps`` (indices)."""

    def __init__(self, features: nn.Sequential, taps: Sequence[int]) -> None:
        super().__init__()
        self.features = features
        self.taps = tuple(taps)
        self.register_buffer("shift", torch.tensor(_LPIPS_SHIFT).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("scale", torch.tensor(_LPIPS_SCALE).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        x = (images - self.shift) / self.scale
        outputs = []
        for index, layer in enumerate(self.features):
            x = layer(x)
            if index in self.taps:
                outputs.append(x)
            if index >= self.taps[-1]:
                break
        return outputs


def _conv_relu_stack(spec: Sequence[tuple]) -> nn.Sequential:
    """nn.Sequential of ("conv", cin, cout, kernel, stride, padding) / ("relu",) / ("pool", kernel) entries, torchvision-indexed."""
    layers: list[nn.Module] = []
    for entry in spec:
        kind = entry[0]
        if kind == "conv":
            _, cin, cout, kernel, stride, padding = entry  # type: ignore[misc]
            layers.append(nn.Conv2d(cin, cout, kernel, stride, padding))
        elif kind == "relu":
            layers.append(nn.ReLU(inplace=False))
        else:
            layers.append(nn.MaxPool2d(kernel_size=entry[1], stride=2))  # type: ignore[misc]
    return nn.Sequential(*layers)


def alexnet_lpips_backbone() -> _LayerTap:
    """torchvision AlexNet ``features`` (same state-dict keys), tapped at relu1..relu5 as LPIPS does."""
    spec = [("conv", 3, 64, 11, 4, 2), ("relu",), ("pool", 3), ("conv", 64, 192, 5, 1, 2), ("relu",), ("pool", 3),
            ("conv", 192, 384, 3, 1, 1), ("relu",), ("conv", 384, 256, 3, 1, 1), ("relu",), ("conv", 256, 256, 3, 1, 1), ("relu",)]  # fmt: skip
    return _LayerTap(_conv_relu_stack(spec), taps=(1, 4, 7, 9, 11))


def vgg16_lpips_backbone() -> _LayerTap:
    """torchvision VGG-16 ``features`` (same state-dict keys), tapped at relu1_2, relu2_2, relu3_3, relu4_3, relu5_3."""
    spec: list[tuple] = []
    cin = 3
    for block, (width, n_convs) in enumerate(((64, 2), (128, 2), (256, 3), (512, 3), (512, 3))):
        if block:
            spec.append(("pool", 2))
        for _ in range(n_convs):
            spec += [("conv", cin, width, 3, 1, 1), ("relu",)]
            cin = width
    return _LayerTap(_conv_relu_stack(spec), taps=(3, 8, 15, 22, 29))


_LPIPS_BACKBONES = {
    "alex": (alexnet_lpips_backbone, "alexnet-owt-7be5be79.pth"),
    "vgg": (vgg16_lpips_backbone, "vgg16-397923af.pth"),
}


def maps_to_images(maps: torch.Tensor) -> torch.Tensor:
    """(N, 1, H, W) maps in [0, 1] -> (N, 3, H, W) float32 grey images in [-1, 1]."""
    return (2.0 * maps - 1.0).float().expand(-1, 3, -1, -1)


class LPIPS:
    """LPIPS between predicted and ground-truth maps: ``feature_extractor`` on grey [-1, 1] images + :func:`lpips_distance`."""

    def __init__(self, feature_extractor: FeatureExtractor, channel_weights: Sequence[torch.Tensor] | None = None, batch_size: int = 16) -> None:
        self.feature_extractor = feature_extractor
        self.channel_weights = channel_weights
        self.batch_size = batch_size

    @classmethod
    def pretrained(cls, net: str = "alex", weights_dir: str | Path | None = None, batch_size: int = 16) -> "LPIPS":
        """The standard LPIPS v0.1 (``net`` "alex" or "vgg") from local weight files (see the module docstring)."""
        if net not in _LPIPS_BACKBONES:
            raise ConfigError(f"LPIPS net must be one of {sorted(_LPIPS_BACKBONES)}, got {net!r}")
        build, backbone_file = _LPIPS_BACKBONES[net]
        purpose = f"LPIPS-{net}"
        backbone = build().eval()
        path = find_weights_file(backbone_file, f"{purpose} (ImageNet backbone)", weights_dir)
        state = read_state_dict(path, purpose)
        load_matching_state(backbone, state, path, purpose)  # torchvision keys "features.<i>.*"; the classifier is ignored
        for parameter in backbone.parameters():
            parameter.requires_grad_(False)
        lin_path = _lpips_linear_file(net, weights_dir)
        lin_state = read_state_dict(lin_path, purpose)
        try:
            weights = [lin_state[f"lin{layer}.model.1.weight"].flatten() for layer in range(5)]
        except KeyError as exc:
            raise PredictorError(f"{purpose}: {lin_path} lacks LPIPS linear layer {exc.args[0]!r}") from exc
        return cls(backbone, weights, batch_size)

    def __call__(self, prediction: object, target: object, reduction: Reduction = "mean") -> float | np.ndarray:
        """LPIPS per map pair (lower = more similar; 0 for identical maps)."""
        pred, true = _pair(prediction, target)
        values = []
        with torch.inference_mode():
            for start in range(0, pred.shape[0], self.batch_size):
                chunk = slice(start, start + self.batch_size)
                values.append(
                    lpips_distance(
                        self.feature_extractor(maps_to_images(pred[chunk])),
                        self.feature_extractor(maps_to_images(true[chunk])),
                        self.channel_weights,
                    )
                )
        return _reduce(torch.cat(values), reduction)


def _lpips_linear_file(net: str, weights_dir: str | Path | None) -> Path:
    """LPIPS v0.1 linear weights: ``lpips_v0.1_<net>.pth`` in the weights folder, else the installed ``lpips`` package's."""
    filename = f"lpips_v0.1_{net}.pth"
    try:
        return find_weights_file(filename, f"LPIPS-{net} (linear layers)", weights_dir)
    except MapNotFoundError:
        spec = importlib.util.find_spec("lpips")
        if spec is not None and spec.origin is not None:
            packaged = Path(spec.origin).parent / "weights" / "v0.1" / f"{net}.pth"
            if packaged.is_file():
                return packaged
        raise


# --------------------------------------------------------------------------- FID


def feature_statistics(features: np.ndarray | torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Mean (D,) and covariance (D, D) of (N, D) features (unbiased, as pytorch-fid)."""
    values = features.detach().cpu().double().numpy() if isinstance(features, torch.Tensor) else np.asarray(features, dtype=np.float64)
    if values.ndim != 2 or values.shape[0] < 2:
        raise PredictorError(f"FID: need (N >= 2, D) features, got shape {values.shape}")
    return values.mean(axis=0), np.atleast_2d(np.cov(values, rowvar=False))


def frechet_distance(mu1: np.ndarray, sigma1: np.ndarray, mu2: np.ndarray, sigma2: np.ndarray, eps: float = 1e-6) -> float:
    """Fréchet distance ||mu1 - mu2||^2 + Tr(S1 + S2 - 2 (S1 S2)^(1/2)) between two Gaussians."""
    mu1, mu2 = np.atleast_1d(np.asarray(mu1, np.float64)), np.atleast_1d(np.asarray(mu2, np.float64))
    sigma1, sigma2 = np.atleast_2d(np.asarray(sigma1, np.float64)), np.atleast_2d(np.asarray(sigma2, np.float64))
    if mu1.shape != mu2.shape or sigma1.shape != sigma2.shape or sigma1.shape != (mu1.size, mu1.size):
        raise PredictorError(f"FID: mismatched statistics shapes mu {mu1.shape}/{mu2.shape}, sigma {sigma1.shape}/{sigma2.shape}")
    covmean = scipy.linalg.sqrtm(sigma1 @ sigma2)
    if not np.isfinite(covmean).all():  # singular product: offset the diagonals, as pytorch-fid does
        offset = np.eye(sigma1.shape[0]) * eps
        covmean = scipy.linalg.sqrtm((sigma1 + offset) @ (sigma2 + offset))
    if np.iscomplexobj(covmean):
        covmean = covmean.real  # imaginary parts are numerical noise for PSD inputs
    diff = mu1 - mu2
    return float(max(diff @ diff + np.trace(sigma1) + np.trace(sigma2) - 2.0 * np.trace(covmean), 0.0))


def fid_from_features(features_a: np.ndarray | torch.Tensor, features_b: np.ndarray | torch.Tensor) -> float:
    """FID between two (N, D) feature sets."""
    return frechet_distance(*feature_statistics(features_a), *feature_statistics(features_b))


def _extract_pooled(maps: torch.Tensor, feature_extractor: FeatureExtractor, batch_size: int) -> torch.Tensor:
    """(N, D) features: the last output of ``feature_extractor`` on 3-channel [0, 1] maps, spatially averaged."""
    chunks = []
    with torch.inference_mode():
        for start in range(0, maps.shape[0], batch_size):
            images = maps[start : start + batch_size].float().expand(-1, 3, -1, -1)
            features = feature_extractor(images)[-1]
            chunks.append(features.flatten(2).mean(dim=2) if features.dim() == 4 else features.flatten(1))
    return torch.cat(chunks).double()


def fid(predictions: object, targets: object, feature_extractor: FeatureExtractor, batch_size: int = 32) -> float:
    """FID between the sets of predicted and ground-truth maps (feature extractor gets (N, 3, H, W) in [0, 1])."""
    pred, true = as_map_batch(predictions, "predictions"), as_map_batch(targets, "targets")
    return fid_from_features(_extract_pooled(pred, feature_extractor, batch_size), _extract_pooled(true, feature_extractor, batch_size))


class _FIDConv(nn.Module):
    """Inception's BasicConv2d: conv (no bias) -> BN (eps 1e-3) -> ReLU; attribute names match the weights file."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int | tuple[int, int], stride: int = 1, padding: int | tuple[int, int] = 0) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size, stride, padding, bias=False)
        self.bn = nn.BatchNorm2d(out_channels, eps=0.001)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.conv(x)))


def _pool_branch(x: torch.Tensor, use_max: bool) -> torch.Tensor:
    """3x3 stride-1 pool of the FID Inception: TF-style average (padding not counted), or max in the last block."""
    if use_max:
        return F.max_pool2d(x, kernel_size=3, stride=1, padding=1)
    return F.avg_pool2d(x, kernel_size=3, stride=1, padding=1, count_include_pad=False)


class _FIDInceptionA(nn.Module):
    def __init__(self, in_channels: int, pool_features: int) -> None:
        super().__init__()
        self.branch1x1 = _FIDConv(in_channels, 64, 1)
        self.branch5x5_1 = _FIDConv(in_channels, 48, 1)
        self.branch5x5_2 = _FIDConv(48, 64, 5, padding=2)
        self.branch3x3dbl_1 = _FIDConv(in_channels, 64, 1)
        self.branch3x3dbl_2 = _FIDConv(64, 96, 3, padding=1)
        self.branch3x3dbl_3 = _FIDConv(96, 96, 3, padding=1)
        self.branch_pool = _FIDConv(in_channels, pool_features, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat(
            [
                self.branch1x1(x),
                self.branch5x5_2(self.branch5x5_1(x)),
                self.branch3x3dbl_3(self.branch3x3dbl_2(self.branch3x3dbl_1(x))),
                self.branch_pool(_pool_branch(x, use_max=False)),
            ],
            1,
        )


class _FIDInceptionB(nn.Module):
    def __init__(self, in_channels: int) -> None:
        super().__init__()
        self.branch3x3 = _FIDConv(in_channels, 384, 3, stride=2)
        self.branch3x3dbl_1 = _FIDConv(in_channels, 64, 1)
        self.branch3x3dbl_2 = _FIDConv(64, 96, 3, padding=1)
        self.branch3x3dbl_3 = _FIDConv(96, 96, 3, stride=2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        deep = self.branch3x3dbl_3(self.branch3x3dbl_2(self.branch3x3dbl_1(x)))
        return torch.cat([self.branch3x3(x), deep, F.max_pool2d(x, kernel_size=3, stride=2)], 1)


class _FIDInceptionC(nn.Module):
    def __init__(self, in_channels: int, channels_7x7: int) -> None:
        super().__init__()
        c7 = channels_7x7
        self.branch1x1 = _FIDConv(in_channels, 192, 1)
        self.branch7x7_1 = _FIDConv(in_channels, c7, 1)
        self.branch7x7_2 = _FIDConv(c7, c7, (1, 7), padding=(0, 3))
        self.branch7x7_3 = _FIDConv(c7, 192, (7, 1), padding=(3, 0))
        self.branch7x7dbl_1 = _FIDConv(in_channels, c7, 1)
        self.branch7x7dbl_2 = _FIDConv(c7, c7, (7, 1), padding=(3, 0))
        self.branch7x7dbl_3 = _FIDConv(c7, c7, (1, 7), padding=(0, 3))
        self.branch7x7dbl_4 = _FIDConv(c7, c7, (7, 1), padding=(3, 0))
        self.branch7x7dbl_5 = _FIDConv(c7, 192, (1, 7), padding=(0, 3))
        self.branch_pool = _FIDConv(in_channels, 192, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b7 = self.branch7x7_3(self.branch7x7_2(self.branch7x7_1(x)))
        b7dbl = self.branch7x7dbl_1(x)
        for layer in (self.branch7x7dbl_2, self.branch7x7dbl_3, self.branch7x7dbl_4, self.branch7x7dbl_5):
            b7dbl = layer(b7dbl)
        return torch.cat([self.branch1x1(x), b7, b7dbl, self.branch_pool(_pool_branch(x, use_max=False))], 1)


class _FIDInceptionD(nn.Module):
    def __init__(self, in_channels: int) -> None:
        super().__init__()
        self.branch3x3_1 = _FIDConv(in_channels, 192, 1)
        self.branch3x3_2 = _FIDConv(192, 320, 3, stride=2)
        self.branch7x7x3_1 = _FIDConv(in_channels, 192, 1)
        self.branch7x7x3_2 = _FIDConv(192, 192, (1, 7), padding=(0, 3))
        self.branch7x7x3_3 = _FIDConv(192, 192, (7, 1), padding=(3, 0))
        self.branch7x7x3_4 = _FIDConv(192, 192, 3, stride=2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b3 = self.branch3x3_2(self.branch3x3_1(x))
        b7 = self.branch7x7x3_4(self.branch7x7x3_3(self.branch7x7x3_2(self.branch7x7x3_1(x))))
        return torch.cat([b3, b7, F.max_pool2d(x, kernel_size=3, stride=2)], 1)


class _FIDInceptionE(nn.Module):
    def __init__(self, in_channels: int, max_pool: bool) -> None:
        super().__init__()
        self.max_pool = max_pool
        self.branch1x1 = _FIDConv(in_channels, 320, 1)
        self.branch3x3_1 = _FIDConv(in_channels, 384, 1)
        self.branch3x3_2a = _FIDConv(384, 384, (1, 3), padding=(0, 1))
        self.branch3x3_2b = _FIDConv(384, 384, (3, 1), padding=(1, 0))
        self.branch3x3dbl_1 = _FIDConv(in_channels, 448, 1)
        self.branch3x3dbl_2 = _FIDConv(448, 384, 3, padding=1)
        self.branch3x3dbl_3a = _FIDConv(384, 384, (1, 3), padding=(0, 1))
        self.branch3x3dbl_3b = _FIDConv(384, 384, (3, 1), padding=(1, 0))
        self.branch_pool = _FIDConv(in_channels, 192, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b3 = self.branch3x3_1(x)
        b3dbl = self.branch3x3dbl_2(self.branch3x3dbl_1(x))
        return torch.cat(
            [
                self.branch1x1(x),
                self.branch3x3_2a(b3),
                self.branch3x3_2b(b3),
                self.branch3x3dbl_3a(b3dbl),
                self.branch3x3dbl_3b(b3dbl),
                self.branch_pool(_pool_branch(x, self.max_pool)),
            ],
            1,
        )


class FIDInceptionV3(nn.Module):
    """pytorch-fid's Inception-v3 (TF 2015-12-05 port) up to the 2048-d pool3 features; state-dict keys as its weights file.

    Input: (N, 3, H, W) in [0, 1]; resized bilinearly to 299x299 and scaled to [-1, 1] as pytorch-fid does.
    """

    WEIGHTS_FILE = "pt_inception-2015-12-05-6726825d.pth"

    def __init__(self) -> None:
        super().__init__()
        self.Conv2d_1a_3x3 = _FIDConv(3, 32, 3, stride=2)
        self.Conv2d_2a_3x3 = _FIDConv(32, 32, 3)
        self.Conv2d_2b_3x3 = _FIDConv(32, 64, 3, padding=1)
        self.Conv2d_3b_1x1 = _FIDConv(64, 80, 1)
        self.Conv2d_4a_3x3 = _FIDConv(80, 192, 3)
        self.Mixed_5b = _FIDInceptionA(192, 32)
        self.Mixed_5c = _FIDInceptionA(256, 64)
        self.Mixed_5d = _FIDInceptionA(288, 64)
        self.Mixed_6a = _FIDInceptionB(288)
        self.Mixed_6b = _FIDInceptionC(768, 128)
        self.Mixed_6c = _FIDInceptionC(768, 160)
        self.Mixed_6d = _FIDInceptionC(768, 160)
        self.Mixed_6e = _FIDInceptionC(768, 192)
        self.Mixed_7a = _FIDInceptionD(768)
        self.Mixed_7b = _FIDInceptionE(1280, max_pool=False)
        self.Mixed_7c = _FIDInceptionE(2048, max_pool=True)

    @classmethod
    def pretrained(cls, weights_dir: str | Path | None = None) -> "FIDInceptionV3":
        """The network with pytorch-fid's weights read from a local file (see the module docstring)."""
        network = cls().eval()
        path = find_weights_file(cls.WEIGHTS_FILE, "FID (Inception-v3)", weights_dir)
        load_matching_state(network, read_state_dict(path, "FID"), path, "FID")
        for parameter in network.parameters():
            parameter.requires_grad_(False)
        return network

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        """[(N, 2048, 1, 1) pool3 features] for (N, 3, H, W) images in [0, 1]."""
        x = 2.0 * F.interpolate(images, size=(299, 299), mode="bilinear", align_corners=False) - 1.0
        x = self.Conv2d_2b_3x3(self.Conv2d_2a_3x3(self.Conv2d_1a_3x3(x)))
        x = F.max_pool2d(x, kernel_size=3, stride=2)
        x = self.Conv2d_4a_3x3(self.Conv2d_3b_1x1(x))
        x = F.max_pool2d(x, kernel_size=3, stride=2)
        for block in (self.Mixed_5b, self.Mixed_5c, self.Mixed_5d, self.Mixed_6a, self.Mixed_6b, self.Mixed_6c,
                      self.Mixed_6d, self.Mixed_6e, self.Mixed_7a, self.Mixed_7b, self.Mixed_7c):  # fmt: skip
            x = block(x)
        return [F.adaptive_avg_pool2d(x, 1)]


def pretrained_fid(predictions: object, targets: object, weights_dir: str | Path | None = None, batch_size: int = 32) -> float:
    """FID with the standard pytorch-fid Inception-v3 read from local weights (needs >= 2 maps per set)."""
    return fid(predictions, targets, FIDInceptionV3.pretrained(weights_dir), batch_size)


__all__ = [
    "LPIPS",
    "FIDInceptionV3",
    "WEIGHTS_ENV",
    "alexnet_lpips_backbone",
    "feature_statistics",
    "fid",
    "fid_from_features",
    "find_weights_file",
    "frechet_distance",
    "lpips_distance",
    "psnr",
    "pretrained_fid",
    "ssim",
    "vgg16_lpips_backbone",
]
