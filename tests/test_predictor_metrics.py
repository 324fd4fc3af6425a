"""PSNR, SSIM, LPIPS and FID: reference values, closed forms, scikit-image agreement, local-weights errors."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch
from skimage.metrics import structural_similarity

from senseexpo_gym.errors import ConfigError, MapNotFoundError, PredictorError
from senseexpo_gym.research import image_metrics as metrics
from senseexpo_gym.research.image_metrics import (
    LPIPS,
    FIDInceptionV3,
    alexnet_lpips_backbone,
    fid,
    fid_from_features,
    frechet_distance,
    lpips_distance,
    psnr,
    ssim,
)

RNG = np.random.default_rng(7)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def skimage_ssim(a: np.ndarray, b: np.ndarray) -> float:
    return structural_similarity(a, b, gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=1.0)


def real_map_pair(data_root: Path, cells: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """A KTH ground-truth occupancy crop and a plausible blurred, noisy 'prediction' of it."""
    occupancy = (np.load(data_root / "kth" / "grids" / "50037764_PLAN1" / "occ_map.npy") == 0).astype(np.float64)
    crops = (occupancy[r : r + cells, c : c + cells] for r in range(0, occupancy.shape[0] - cells, cells // 2) for c in range(0, occupancy.shape[1] - cells, cells // 2))
    truth = next(crop for crop in crops if 0.1 < crop.mean() < 0.5)  # the first crop with walls and free space
    blurred = (truth + np.roll(truth, 1, 0) + np.roll(truth, -1, 1) + np.roll(truth, 2, 1)) / 4
    prediction = np.clip(blurred + RNG.normal(0, 0.1, truth.shape), 0, 1)
    return prediction, truth


class TinyExtractor(torch.nn.Module):
    """A small random two-layer feature extractor standing in for AlexNet / Inception in the maths tests."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(3)
        self.conv1 = torch.nn.Conv2d(3, 8, 3, padding=1)
        self.conv2 = torch.nn.Conv2d(8, 6, 3, stride=2, padding=1)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        first = torch.relu(self.conv1(x))
        return [first, torch.relu(self.conv2(first))]


# --------------------------------------------------------------------------- PSNR


def test_psnr_follows_the_papers_formula():
    target = (RNG.random((4, 32, 32)) > 0.5).astype(np.float32)
    prediction = np.clip(target + RNG.normal(0, 0.2, target.shape), 0, 1).astype(np.float32)
    expected = [10 * np.log10(1 / np.mean((p.astype(np.float64) - t) ** 2)) for p, t in zip(prediction, target, strict=True)]
    np.testing.assert_allclose(psnr(prediction, target, reduction="none"), expected, rtol=1e-12)
    assert psnr(prediction, target) == pytest.approx(np.mean(expected), rel=1e-12)
    assert psnr(np.full((8, 8), 0.5), np.eye(8)) == pytest.approx(10 * np.log10(4))  # MSE 0.25 -> 6.02 dB
    assert psnr(torch.from_numpy(prediction)[:, None], torch.from_numpy(target)[:, None]) == pytest.approx(np.mean(expected))


def test_identical_maps_give_infinite_psnr_and_unit_ssim(data_root):
    _, truth = real_map_pair(data_root)
    assert psnr(truth, truth) == float("inf")
    assert ssim(truth, truth) == pytest.approx(1.0, abs=1e-12)
    values = psnr(np.stack([truth, truth]), np.stack([truth, 1 - truth]), reduction="none")
    assert values[0] == float("inf") and np.isfinite(values[1])


# --------------------------------------------------------------------------- SSIM


@pytest.mark.parametrize("shape", [(64, 64), (37, 53), (11, 11)])
def test_ssim_matches_scikit_image_on_random_maps(shape):
    a, b = RNG.random(shape), RNG.random(shape)
    assert ssim(a, b) == pytest.approx(skimage_ssim(a, b), abs=1e-4)
    binary = (a > 0.5).astype(np.float64)
    assert ssim(binary, b) == pytest.approx(skimage_ssim(binary, b), abs=1e-4)


def test_ssim_matches_scikit_image_on_real_maps(data_root):
    prediction, truth = real_map_pair(data_root)
    expected = skimage_ssim(prediction, truth)
    assert 0.05 < expected < 0.95
    assert ssim(prediction, truth) == pytest.approx(expected, abs=1e-4)
    batch = ssim(np.stack([prediction, truth]), np.stack([truth, truth]), reduction="none")
    np.testing.assert_allclose(batch, [expected, 1.0], atol=1e-4)


def test_metric_inputs_are_validated():
    with pytest.raises(PredictorError, match="differs from target shape"):
        psnr(np.zeros((2, 16, 16)), np.zeros((3, 16, 16)))
    with pytest.raises(PredictorError, match="outside the data range"):
        ssim(np.full((16, 16), 2.0), np.zeros((16, 16)))
    with pytest.raises(PredictorError, match="NaN"):
        psnr(np.full((16, 16), np.nan), np.zeros((16, 16)))
    with pytest.raises(PredictorError, match="at least 11x11"):
        ssim(np.zeros((8, 8)), np.zeros((8, 8)))
    with pytest.raises(PredictorError, match="numpy array or torch tensor"):
        psnr([[0.0]], [[0.0]])
    with pytest.raises(PredictorError, match=r"\(N, 1, H, W\)"):
        psnr(np.zeros((2, 3, 16, 16)), np.zeros((2, 3, 16, 16)))
    with pytest.raises(ConfigError, match="reduction"):
        psnr(np.zeros((16, 16)), np.zeros((16, 16)), reduction="sum")


# --------------------------------------------------------------------------- LPIPS


def test_lpips_is_zero_for_identical_maps_and_follows_its_definition(data_root):
    prediction, truth = real_map_pair(data_root, cells=64)
    extractor = TinyExtractor().eval()
    metric = LPIPS(extractor)
    assert metric(truth, truth) == pytest.approx(0.0, abs=1e-12)
    value = metric(prediction, truth)
    assert value > 0 and value == pytest.approx(metric(truth, prediction), rel=1e-9)

    # By hand: normalise channels, squared differences, channel sum, spatial mean, sum over layers.
    def images(m: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(2 * m - 1).float()[None, None].expand(1, 3, -1, -1)

    with torch.no_grad():
        fa, fb = extractor(images(prediction)), extractor(images(truth))
    expected = 0.0
    for a, b in zip(fa, fb, strict=True):
        a, b = a.double().numpy()[0], b.double().numpy()[0]
        a = a / (np.sqrt((a**2).sum(axis=0, keepdims=True)) + 1e-10)
        b = b / (np.sqrt((b**2).sum(axis=0, keepdims=True)) + 1e-10)
        expected += ((a - b) ** 2).sum(axis=0).mean()
    assert value == pytest.approx(expected, rel=1e-6)


def test_lpips_channel_weights_scale_each_layer():
    torch.manual_seed(0)
    fa, fb = [torch.randn(2, 4, 5, 5), torch.randn(2, 3, 2, 2)], [torch.randn(2, 4, 5, 5), torch.randn(2, 3, 2, 2)]
    base = lpips_distance(fa, fb)
    doubled = lpips_distance(fa, fb, [torch.full((4,), 2.0), torch.full((3,), 2.0)])
    torch.testing.assert_close(doubled, 2 * base)
    first_only = lpips_distance(fa, fb, [torch.ones(4), torch.zeros(3)])
    torch.testing.assert_close(first_only, lpips_distance(fa[:1], fb[:1]))
    with pytest.raises(PredictorError, match="3 channels but 4 weights"):
        lpips_distance(fa, fb, [torch.ones(4), torch.ones(4)])


def test_pretrained_lpips_without_weight_files_says_which_file_to_put_where(tmp_path, monkeypatch):
    monkeypatch.setenv(metrics.WEIGHTS_ENV, str(tmp_path))
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    with pytest.raises(MapNotFoundError, match=r"alexnet-owt-7be5be79\.pth.*SENSEEXPO_WEIGHTS"):
        LPIPS.pretrained("alex")
    with pytest.raises(MapNotFoundError, match=r"vgg16-397923af\.pth"):
        LPIPS.pretrained("vgg", weights_dir=tmp_path)
    with pytest.raises(ConfigError, match="squeeze"):
        LPIPS.pretrained("squeeze")


def test_pretrained_lpips_loads_torchvision_and_lpips_file_layouts(tmp_path, monkeypatch, data_root):
    """Synthetic files in the real layouts (torchvision 'features.<i>.*' + classifier; lpips 'lin<l>.model.1.weight')."""
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "lpips" else real_find_spec(name, *a))
    torch.manual_seed(1)
    backbone = alexnet_lpips_backbone()
    state = dict(backbone.state_dict())
    state["classifier.1.weight"] = torch.zeros(10, 9216)  # present in the real file, unused by LPIPS
    torch.save(state, tmp_path / "alexnet-owt-7be5be79.pth")
    with pytest.raises(MapNotFoundError, match=r"lpips_v0\.1_alex\.pth"):
        LPIPS.pretrained("alex", weights_dir=tmp_path)
    widths = (64, 192, 384, 256, 256)
    lin = {f"lin{i}.model.1.weight": torch.rand(1, c, 1, 1) for i, c in enumerate(widths)}
    torch.save(lin, tmp_path / "lpips_v0.1_alex.pth")
    metric = LPIPS.pretrained("alex", weights_dir=tmp_path)
    prediction, truth = real_map_pair(data_root, cells=64)
    assert metric(truth, truth) == pytest.approx(0.0, abs=1e-12)
    reference = LPIPS(backbone.eval(), [w.flatten() for w in lin.values()])
    assert metric(prediction, truth) == pytest.approx(reference(prediction, truth), rel=1e-9) and metric(prediction, truth) > 0
    torch.save({"features.0.weight": torch.zeros(3, 3)}, tmp_path / "alexnet-owt-7be5be79.pth")
    with pytest.raises(PredictorError, match="does not fit"):
        LPIPS.pretrained("alex", weights_dir=tmp_path)


# --------------------------------------------------------------------------- FID


def test_frechet_distance_matches_the_closed_form_for_diagonal_gaussians():
    mu1, mu2 = np.array([0.0, 1.0, -2.0]), np.array([1.0, 1.0, 0.5])
    var1, var2 = np.array([1.0, 4.0, 0.25]), np.array([2.0, 1.0, 0.25])
    expected = np.sum((mu1 - mu2) ** 2) + np.sum(var1 + var2 - 2 * np.sqrt(var1 * var2))
    assert frechet_distance(mu1, np.diag(var1), mu2, np.diag(var2)) == pytest.approx(expected, rel=1e-10)
    assert frechet_distance(mu1, np.diag(var1), mu1, np.diag(var1)) == pytest.approx(0.0, abs=1e-10)


def test_frechet_distance_of_full_covariances_matches_an_eigen_decomposition():
    a, b = RNG.normal(size=(5, 5)), RNG.normal(size=(5, 5))
    sigma1, sigma2 = a @ a.T + 0.1 * np.eye(5), b @ b.T + 0.1 * np.eye(5)
    mu1, mu2 = RNG.normal(size=5), RNG.normal(size=5)
    # Tr((S1 S2)^1/2) = sum sqrt(eig(S1^1/2 S2 S1^1/2)), computed from symmetric eigen-decompositions only.
    w, v = np.linalg.eigh(sigma1)
    root1 = v @ np.diag(np.sqrt(w)) @ v.T
    trace_root = np.sum(np.sqrt(np.linalg.eigvalsh(root1 @ sigma2 @ root1)))
    expected = np.sum((mu1 - mu2) ** 2) + np.trace(sigma1) + np.trace(sigma2) - 2 * trace_root
    assert frechet_distance(mu1, sigma1, mu2, sigma2) == pytest.approx(expected, rel=1e-8)


def test_fid_from_samples_approaches_the_gaussian_closed_form():
    samples_a = RNG.normal([0.0, 0.0], [1.0, 2.0], size=(20000, 2))
    samples_b = RNG.normal([1.0, 0.0], [1.0, 1.0], size=(20000, 2))
    expected = 1.0 + (1 + 1 - 2) + (4 + 1 - 2 * 2)
    assert fid_from_features(samples_a, samples_b) == pytest.approx(expected, abs=0.1)
    assert fid_from_features(samples_a, samples_a) == pytest.approx(0.0, abs=1e-6)


def test_fid_of_identical_map_sets_is_zero_and_grows_with_difference(data_root):
    prediction, truth = real_map_pair(data_root, cells=64)
    maps = np.stack([truth, np.roll(truth, 5, 0), np.roll(truth, 9, 1), np.flipud(truth)])
    extractor = TinyExtractor().eval()
    assert fid(maps, maps, extractor) == pytest.approx(0.0, abs=1e-6)
    noise = RNG.normal(0, 1, maps.shape)
    slight, strong = (fid(np.clip(maps + scale * noise, 0, 1), maps, extractor) for scale in (0.05, 0.4))
    assert 0 < slight < strong
    with pytest.raises(PredictorError, match="N >= 2"):
        fid(maps[:1], maps[:1], extractor)


def test_fid_inception_without_weights_says_which_file_to_put_where(tmp_path, monkeypatch):
    monkeypatch.delenv(metrics.WEIGHTS_ENV, raising=False)
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    with pytest.raises(MapNotFoundError, match=r"pt_inception-2015-12-05-6726825d\.pth.*SENSEEXPO_WEIGHTS='<unset>'"):
        FIDInceptionV3.pretrained()
    torch.save({"Conv2d_1a_3x3.conv.weight": torch.zeros(1)}, tmp_path / FIDInceptionV3.WEIGHTS_FILE)
    with pytest.raises(PredictorError, match="does not fit"):
        FIDInceptionV3.pretrained(weights_dir=tmp_path)
    (tmp_path / FIDInceptionV3.WEIGHTS_FILE).write_bytes(b"corrupt")
    with pytest.raises(PredictorError, match="corrupt"):
        FIDInceptionV3.pretrained(weights_dir=tmp_path)


def test_fid_inception_has_pytorch_fid_layout():
    with torch.device("meta"):
        network = FIDInceptionV3()
    # torchvision's inception_v3 has 27,161,264 parameters; minus AuxLogits (3,326,696) and fc (2,049,000).
    assert sum(p.numel() for p in network.parameters()) == 21_785_568
    names = set(network.state_dict())
    assert {"Conv2d_1a_3x3.conv.weight", "Mixed_5b.branch_pool.bn.running_var", "Mixed_7c.branch3x3dbl_3b.conv.weight"} <= names


def test_fid_inception_forward_gives_pool3_features_for_small_maps(data_root):
    torch.manual_seed(0)
    network = FIDInceptionV3().eval()
    _, truth = real_map_pair(data_root, cells=64)
    maps = np.stack([truth, np.fliplr(truth), np.flipud(truth)])
    with torch.inference_mode():
        (features,) = network(torch.from_numpy(maps).float()[:, None].expand(-1, 3, -1, -1))
    assert features.shape == (3, 2048, 1, 1) and torch.isfinite(features).all()
    assert not torch.allclose(features[0], features[1])  # the flip changes the features
