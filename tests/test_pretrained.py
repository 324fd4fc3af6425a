"""The shipped SenseExpoNet-S / U-Net-S checkpoints: load by name, and beat the non-learned default on real KTH test windows."""

from __future__ import annotations

import numpy as np
import pytest

from senseexpo_gym.errors import PredictorError
from senseexpo_gym.predictors import pretrained
from senseexpo_gym.predictors.checkpoint import load_checkpoint
from senseexpo_gym.predictors.dataset import (
    generate_dataset,
    load_split_arrays,
    split_maps,
)
from senseexpo_gym.predictors.metrics import psnr
from senseexpo_gym.predictors.nets import count_parameters
from senseexpo_gym.predictors.registry import make_predictor, registered_predictors


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def kth_test_windows(data_root, tmp_path_factory):
    """8 real 256-cell windows sampled by the dataset generator on two KTH test floors."""
    floors = split_maps("test", data_root)[:2]
    out = tmp_path_factory.mktemp("kth_windows")
    generate_dataset(floors, out, samples=8, seed=11, split="test")
    return load_split_arrays(out)


@pytest.mark.parametrize("name, arch, params", [("senseexpo-s", "senseexpo_net", (640_000, 780_000)), ("unet-s", "unet", (1_000_000, 1_200_000))])
def test_shipped_checkpoints_load_by_name(name, arch, params):
    assert name in registered_predictors()
    predictor = make_predictor(name)
    assert predictor.name == name and predictor.model.arch_name == arch
    assert params[0] <= count_parameters(predictor.model) <= params[1]
    _, meta = load_checkpoint(pretrained.pretrained_checkpoint_path(name), expected_arch=arch)
    assert meta["extra"]["resnet_pl"] is False and meta["extra"]["step"] > 0 and meta["config"]["size"] == "S"


def test_shipped_checkpoints_beat_smoothing_on_kth_test_windows(kth_test_windows):
    windows, labels = kth_test_windows
    baseline = psnr(make_predictor("smoothing")(windows), labels)
    for name in ("senseexpo-s", "unet-s"):
        probabilities = make_predictor(name)(windows)
        assert probabilities.shape == labels.shape and probabilities.dtype == np.float32
        assert psnr(probabilities, labels) > baseline + 0.5, name


def test_missing_or_unknown_shipped_checkpoint_is_a_clear_error(monkeypatch, tmp_path):
    with pytest.raises(PredictorError, match="no shipped checkpoint named 'unet-xl'"):
        pretrained.pretrained_checkpoint_path("unet-xl")
    monkeypatch.setitem(pretrained.PRETRAINED, "senseexpo-s", ("absent.pt", "senseexpo_net"))
    with pytest.raises(PredictorError, match="'absent.pt' for predictor 'senseexpo-s' is missing"):
        make_predictor("senseexpo-s")
    with pytest.raises(PredictorError, match="holds architecture 'unet', expected 'senseexpo_net'"):
        monkeypatch.setitem(pretrained.PRETRAINED, "senseexpo-s", ("unet_s.pt", "senseexpo_net"))
        make_predictor("senseexpo-s")
