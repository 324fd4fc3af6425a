"""The shipped SenseExpoNet-S / U-Net-S / LaMa-S checkpoints: load by name, and beat the non-learned default on real KTH test windows."""

from __future__ import annotations

import numpy as np
import pytest

from senseexpo_gym.errors import PredictorError
from senseexpo_gym.predictors import pretrained
from senseexpo_gym.predictors.checkpoint import load_checkpoint
from senseexpo_gym.predictors.calibrated import shipped_temperature
from senseexpo_gym.predictors.nets import count_parameters
from senseexpo_gym.predictors.registry import make_predictor, registered_predictors
from senseexpo_gym.research.dataset import (
    generate_dataset,
    load_split_arrays,
    split_maps,
)
from senseexpo_gym.research.image_metrics import psnr, ssim


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def kth_test_windows(data_root, tmp_path_factory):
    """192 real 256-cell windows drawn the way the kth-test split is (8 episodes over the 11 KTH test floors).

    Fewer windows come from one episode on one floor, and which floor decides the PSNR order:
    on 50010535_PLAN1 / PLAN2 SenseExpoNet-S loses to smoothing, on 50052751-54 it wins by 3-4 dB.
    """
    floors = split_maps("test", data_root)
    out = tmp_path_factory.mktemp("kth_windows")
    generate_dataset(floors, out, samples=192, seed=11, split="test")
    return load_split_arrays(out)


@pytest.mark.parametrize("name, arch, params", [
    ("senseexpo-s", "senseexpo_net", (640_000, 780_000)), ("unet-s", "unet", (1_000_000, 1_200_000)), ("lama-s", "lama", (640_000, 780_000)),
])
def test_shipped_checkpoints_load_by_name(name, arch, params):
    assert name in registered_predictors()
    predictor = make_predictor(name)
    assert predictor.name == name and predictor.model.arch_name == arch
    assert params[0] <= count_parameters(predictor.model) <= params[1]
    _, meta = load_checkpoint(pretrained.pretrained_checkpoint_path(name), expected_arch=arch)
    extra = meta["extra"]
    assert extra["resnet_pl"] is False and extra["step"] > 0 and meta["config"]["size"] == "S"
    assert extra["recipe"]["bce_weight"] == 0.0 and extra["recipe"]["l1_weight"] == 1.0 and extra["recipe"]["adv_weight"] > 0  # the paper's loss


def test_shipped_checkpoints_beat_smoothing_on_kth_test_windows(kth_test_windows):
    windows, labels = kth_test_windows
    smoothing = make_predictor("smoothing")(windows)
    scores = {}
    for name in ("senseexpo-s", "unet-s", "lama-s"):
        probabilities = make_predictor(name)(windows)
        assert probabilities.shape == labels.shape and probabilities.dtype == np.float32
        scores[name] = (psnr(probabilities, labels), ssim(probabilities, labels))
        # Structure: every learned model beats the non-learned default clearly (measured +0.07 to +0.12 SSIM here).
        assert scores[name][1] > ssim(smoothing, labels) + 0.05, name
    # PSNR rewards hedging (0.5 where unsure) and the L1-trained models commit to 0/1 guesses, so only
    # SenseExpoNet-S is ahead of smoothing on PSNR (9.12 vs 7.24 dB here; on the whole KTH test split
    # 8.08 vs 7.11 dB, see the model card) ...
    assert scores["senseexpo-s"][0] > psnr(smoothing, labels)
    # ... and it keeps the paper's ordering over the U-Net baseline (9.12 vs 8.13 dB, 0.665 vs 0.624).
    assert scores["senseexpo-s"][0] > scores["unet-s"][0] and scores["senseexpo-s"][1] > scores["unet-s"][1]


def test_missing_or_unknown_shipped_checkpoint_is_a_clear_error(monkeypatch, tmp_path):
    with pytest.raises(PredictorError, match="no shipped checkpoint named 'unet-xl'"):
        pretrained.pretrained_checkpoint_path("unet-xl")
    monkeypatch.setitem(pretrained.PRETRAINED, "senseexpo-s", ("absent.pt", "senseexpo_net"))
    with pytest.raises(PredictorError, match="'absent.pt' for predictor 'senseexpo-s' is missing"):
        make_predictor("senseexpo-s")
    with pytest.raises(PredictorError, match="holds architecture 'unet', expected 'senseexpo_net'"):
        monkeypatch.setitem(pretrained.PRETRAINED, "senseexpo-s", ("unet_s.pt", "senseexpo_net"))
        make_predictor("senseexpo-s")


def test_the_bce_fine_tune_and_the_lama_ensemble_members_load_with_their_recipes(kth_test_windows):
    bce = make_predictor("senseexpo-s-bce")
    recipe = load_checkpoint(pretrained.pretrained_checkpoint_path("senseexpo-s-bce"))[1]["extra"]["recipe"]
    assert bce.model.arch_name == "senseexpo_net" and recipe["init_from"] == "senseexpo-s" and recipe["bce_weight"] == 1.0
    windows, labels = kth_test_windows
    unobserved = windows[:, 1] > 0.5

    def band_share(probabilities):
        p = probabilities[unobserved]
        return float(((p >= 0.1) & (p <= 0.9)).mean())

    # the BCE term makes the net hedge where it cannot know: more unobserved cells in the planner's uncertain band
    assert band_share(bce(windows)) > 2 * band_share(make_predictor("senseexpo-s")(windows))

    members = pretrained.ENSEMBLES["lama-s-ensemble"]
    subsets = []
    predictions = []
    for name in members:
        _, meta = load_checkpoint(pretrained.pretrained_checkpoint_path(name), expected_arch="lama")
        subsets.append(meta["extra"]["dataset"]["floor_subset"])
        predictions.append(make_predictor(name)(windows[:32]))
    assert subsets == ["0/3", "1/3", "2/3"]  # disjoint thirds of the training floors
    variance = np.var(np.stack(predictions), axis=0)[unobserved[:32]]
    assert (variance > 0.01).mean() > 0.01  # the members disagree somewhere: the ensemble variance MapEx scores is real


def test_the_shipped_senseexpo_graphs_run_their_checkpoints_with_onnx_runtime(kth_test_windows):
    """The env default runs through ONNX Runtime (the faster CPU path) and predicts what torch does on real KTH windows."""
    import onnxruntime  # noqa: F401  (the test extras require it: no silent skip)

    from senseexpo_gym.predictors.torch_predictor import TorchPredictor, checkpoint_onnx_path, onnx_runtime_graph

    windows, _ = kth_test_windows
    windows = windows[:48]
    for name in pretrained.PRETRAINED:
        path = pretrained.pretrained_checkpoint_path(name)
        assert checkpoint_onnx_path(path).is_file() == (name in pretrained.ONNX_GRAPHS), name  # LaMa-S / U-Net-S: torch is faster
        assert make_predictor(name).runtime == ("onnxruntime" if name in pretrained.ONNX_GRAPHS else "torch"), name
    for name in pretrained.ONNX_GRAPHS:
        path = pretrained.pretrained_checkpoint_path(name)
        assert onnx_runtime_graph(path) == checkpoint_onnx_path(path)  # the graph records this checkpoint's hash
        fast, eager = make_predictor(name)(windows), TorchPredictor.from_checkpoint(path, runtime="torch")(windows)
        np.testing.assert_allclose(fast, eager, atol=1e-4)
        # the planner's bands (free < 0.1, occupied > 0.9) agree on all but a handful of the 3.1M cells (0 measured here)
        for threshold in (0.1, 0.9):
            assert np.count_nonzero((fast < threshold) != (eager < threshold)) <= 5, (name, threshold)
    calibrated = make_predictor("senseexpo-s-calibrated")
    assert calibrated.runtime == "onnxruntime" and calibrated.temperature == shipped_temperature("senseexpo-s")  # the record test_shipped_temperatures checks by hash
