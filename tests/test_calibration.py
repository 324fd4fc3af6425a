"""Calibration of the predicted occupancy: ECE / NLL / band fraction, temperature scaling, calibrated shipped models."""

from __future__ import annotations

import importlib.util
import json
import math

import numpy as np
import pytest
import torch

from senseexpo_gym.errors import ConfigError, PredictorError
from senseexpo_gym.predictors.calibrated import SHIPPED_TEMPERATURES
from senseexpo_gym.predictors.checkpoint import save_checkpoint
from senseexpo_gym.predictors.nets import UNet
from senseexpo_gym.predictors.registry import make_predictor, registered_predictors
from senseexpo_gym.predictors.torch_predictor import TorchPredictor, export_onnx
from senseexpo_gym.research import calibration
from senseexpo_gym.research.calibration import (
    CalibrationAccumulator,
    band_fraction,
    calibration_metrics,
    evaluate_calibration,
    expected_calibration_error,
    fit_temperature,
    negative_log_likelihood,
    reliability_diagram,
)
from senseexpo_gym.research.cli import calibrate_main, eval_main
from senseexpo_gym.research.dataset import generate_dataset, load_split_arrays, split_maps

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-z))


# --------------------------------------------------------------------------- scores on synthetic data


def test_ece_of_a_perfectly_calibrated_predictor_is_zero():
    # Exactly calibrated: in each bin the label frequency equals the predicted probability.
    p = np.concatenate([np.full(400, 0.25), np.full(400, 0.75)])
    y = np.concatenate([np.r_[np.ones(100), np.zeros(300)], np.r_[np.ones(300), np.zeros(100)]])
    assert expected_calibration_error(p, y) == pytest.approx(0.0, abs=1e-12)
    # Statistically calibrated: y ~ Bernoulli(p), one million cells.
    rng = np.random.default_rng(0)
    p = rng.random(1_000_000)
    y = (rng.random(p.size) < p).astype(np.float32)
    metrics = calibration_metrics(p, y)
    assert metrics["ece"] < 0.003
    # Expected NLL of a calibrated uniform predictor: E[H(p)] = 1/2 nat.
    assert metrics["nll"] == pytest.approx(0.5, abs=0.003)
    diagram = metrics["reliability"]
    np.testing.assert_allclose(diagram["observed_frequency"], diagram["mean_predicted"], atol=0.01)


def test_ece_nll_band_of_a_known_miscalibrated_predictor_match_hand_computed_values():
    # 10 cells at p = 0.2 with 5 positives (frequency 0.5), 30 cells at p = 0.95 with 24 positives (0.8).
    p = np.r_[np.full(10, 0.2), np.full(30, 0.95)].astype(np.float32)
    y = np.r_[np.ones(5), np.zeros(5), np.ones(24), np.zeros(6)]
    expected_ece = 10 / 40 * abs(0.2 - 0.5) + 30 / 40 * abs(0.95 - 0.8)  # = 0.1875
    assert expected_calibration_error(p, y) == pytest.approx(expected_ece, abs=1e-6)
    expected_nll = -(5 * math.log(0.2) + 5 * math.log(0.8) + 24 * math.log(0.95) + 6 * math.log(0.05)) / 40
    assert negative_log_likelihood(p, y) == pytest.approx(expected_nll, rel=1e-5)
    assert band_fraction(p) == pytest.approx(10 / 40)  # 0.2 is "uncertain", 0.95 is "obstacle"
    diagram = reliability_diagram(p, y)
    assert len(diagram["edges"]) == 16 and sum(diagram["counts"]) == 40
    assert diagram["counts"][3] == 10 and diagram["counts"][14] == 30  # [0.2, 0.267) and [0.933, 1]
    assert diagram["observed_frequency"][3] == pytest.approx(0.5) and diagram["observed_frequency"][14] == pytest.approx(0.8)
    assert math.isnan(diagram["mean_predicted"][0])
    # One bin: ECE = |mean p - mean y|.
    assert expected_calibration_error(p, y, n_bins=1) == pytest.approx(abs(p.mean() - y.mean()), abs=1e-6)
    # The planner's thresholds are inclusive: 0.10 and 0.90 are in the band.
    assert band_fraction(np.array([0.0999, 0.1, 0.9, 0.9001], np.float32).astype(np.float64)) == pytest.approx(0.5)


def test_scores_use_only_the_unobserved_cells_of_each_window():
    windows = np.zeros((2, 3, 4, 4), np.float32)
    windows[:, 0] = 1.0  # all observed free ...
    windows[0, :, :2, :] = 0.0
    windows[0, 1, :2, :] = 1.0  # ... except the top half of window 0: unobserved
    labels = np.zeros((2, 4, 4), np.float32)
    labels[0, :2, :] = 1.0
    probabilities = np.zeros((2, 4, 4), np.float32)
    probabilities[0, :2, :] = 0.75
    probabilities[1] = 1.0  # badly wrong, but observed: ignored
    accumulator = CalibrationAccumulator()
    accumulator.update_windows(probabilities, labels, windows)
    result = accumulator.result()
    assert result["cells"] == 8 and result["windows"] == 2
    assert result["ece"] == pytest.approx(0.25) and result["band_fraction"] == pytest.approx(1.0)
    assert result["nll"] == pytest.approx(-math.log(0.75), rel=1e-6)
    with pytest.raises(PredictorError, match=r"\[0, 1\]"):
        calibration_metrics(np.array([1.5]), np.array([1.0]))
    with pytest.raises(ConfigError, match="same shape"):
        calibration_metrics(np.zeros(3), np.zeros(4))


@pytest.mark.parametrize("true_temperature", [2.5, 0.5])
def test_temperature_fitting_recovers_a_known_temperature(true_temperature):
    rng = np.random.default_rng(1)
    calibrated_logits = rng.normal(0.0, 3.0, 200_000)
    labels = (rng.random(calibrated_logits.size) < _sigmoid(calibrated_logits)).astype(np.uint8)
    logits = calibrated_logits * true_temperature  # over- (T > 1) or under-confident (T < 1) by a known factor
    fit = fit_temperature(logits, labels)
    assert fit.temperature == pytest.approx(true_temperature, rel=0.03)
    assert fit.nll_after < fit.nll_before and fit.cells == logits.size
    # Calibrated logits need no temperature.
    assert fit_temperature(calibrated_logits, labels).temperature == pytest.approx(1.0, rel=0.03)
    with pytest.raises(ConfigError, match="0 or 1"):
        fit_temperature(logits[:10], np.full(10, 0.5))


# --------------------------------------------------------------------------- temperature in the predictor


def test_predictor_temperature_option_checkpoint_field_and_validation(tmp_path):
    torch.manual_seed(0)
    model = UNet().eval()
    windows = np.random.default_rng(2).random((2, 3, 32, 32)).astype(np.float32)
    plain = TorchPredictor(model)
    logits = plain.predict_logits(windows)
    np.testing.assert_allclose(plain(windows), _sigmoid(logits.astype(np.float64)), atol=1e-6)
    warm = plain.with_temperature(3.0)
    assert warm.model is plain.model and warm.temperature == 3.0
    np.testing.assert_allclose(warm(windows), _sigmoid(logits.astype(np.float64) / 3.0), atol=1e-6)
    path = save_checkpoint(tmp_path / "warm.pt", model, extra={"temperature": 3.0})
    assert TorchPredictor.from_checkpoint(path).temperature == 3.0
    assert TorchPredictor.from_checkpoint(path, temperature=1.5).temperature == 1.5
    assert TorchPredictor.from_checkpoint(save_checkpoint(tmp_path / "plain.pt", model)).temperature == 1.0
    with pytest.raises(PredictorError, match="temperature"):
        TorchPredictor.from_checkpoint(save_checkpoint(tmp_path / "bad.pt", model, extra={"temperature": -1.0}))
    for bad in (0.0, -2.0, float("nan"), float("inf"), True, "2"):
        with pytest.raises(ConfigError, match="temperature"):
            TorchPredictor(model, temperature=bad)


@pytest.mark.skipif(not all(importlib.util.find_spec(m) for m in ("onnx", "onnxscript", "onnxruntime")), reason="needs onnx, onnxscript, onnxruntime")
def test_onnx_export_keeps_the_temperature(tmp_path):
    from senseexpo_gym.predictors.torch_predictor import OnnxRuntimePredictor

    torch.manual_seed(0)
    predictor = TorchPredictor(UNet().eval(), temperature=2.0)
    windows = np.random.default_rng(3).random((2, 3, 32, 32)).astype(np.float32)
    runtime = OnnxRuntimePredictor(export_onnx(predictor, tmp_path / "warm.onnx", window_cells=32), num_threads=1, allow_spinning=False)
    np.testing.assert_allclose(runtime(windows), predictor(windows), atol=1e-5)
    assert not np.allclose(runtime(windows), predictor.with_temperature(1.0)(windows), atol=1e-3)


def test_calibrated_registered_predictors_apply_exactly_their_temperature():
    names = ("senseexpo-s-calibrated", "unet-s-calibrated", "lama-s-calibrated")
    assert set(names) <= set(registered_predictors())
    for base in ("senseexpo-s", "unet-s", "lama-s"):
        assert SHIPPED_TEMPERATURES[base] > 1.0  # all three shipped nets are over-confident (fitted on kth-val)
    calibrated = make_predictor("senseexpo-s-calibrated")
    raw = make_predictor("senseexpo-s")
    assert calibrated.name == "senseexpo-s-calibrated" and calibrated.temperature == SHIPPED_TEMPERATURES["senseexpo-s"]
    assert raw.temperature == 1.0
    windows = np.zeros((1, 3, 64, 64), np.float32)
    windows[0, 1] = 1.0
    windows[0, :, 24:40, 24:40] = 0.0
    windows[0, 0, 24:40, 24:40] = 1.0  # an observed free room in unknown space
    windows[0, 0, 24:40, 24] = 0.0
    windows[0, 2, 24:40, 24] = 1.0  # with one wall
    logits = raw.predict_logits(windows).astype(np.float64)
    p_raw, p_cal = raw(windows), calibrated(windows)
    np.testing.assert_allclose(p_raw, _sigmoid(logits), atol=1e-6)
    np.testing.assert_allclose(p_cal, _sigmoid(logits / calibrated.temperature), atol=1e-6)
    assert not np.allclose(p_raw, p_cal, atol=1e-3)
    # Same side of 0.5 everywhere; where the raw probability is not saturated, logit(p_cal) = logit(p_raw) / T.
    assert np.array_equal(p_raw > 0.5, p_cal > 0.5)
    unsaturated = (p_raw > 1e-4) & (p_raw < 1 - 1e-4)
    assert unsaturated.mean() > 0.5
    logit = lambda p: np.log(p / (1.0 - p))  # noqa: E731
    np.testing.assert_allclose(logit(p_cal[unsaturated].astype(np.float64)), logit(p_raw[unsaturated].astype(np.float64)) / calibrated.temperature,
                               atol=2e-3)


# --------------------------------------------------------------------------- real shipped models on real windows


@pytest.fixture(scope="module")
def kth_training_floor_dataset(data_root, tmp_path_factory):
    """6 real 256-cell windows from one KTH XML TRAINING floor (never a test floor)."""
    floors = split_maps("train", data_root)
    assert floors and all("grids" not in str(f) for f in floors)
    out = tmp_path_factory.mktemp("kth_train_windows")
    generate_dataset(floors[:3], out, samples=6, seed=21, split="train")
    return out


def test_shipped_model_on_real_training_floor_windows_gives_finite_calibration_scores(kth_training_floor_dataset):
    windows, labels = load_split_arrays(kth_training_floor_dataset)
    mask = calibration.unobserved_mask(windows)
    assert mask.mean() > 0.05
    scores = {}
    for name in ("senseexpo-s", "senseexpo-s-calibrated"):
        accumulator = CalibrationAccumulator()
        accumulator.update_windows(make_predictor(name)(windows), labels, windows)
        scores[name] = accumulator.result()
        assert 0.0 <= scores[name]["ece"] <= 1.0 and math.isfinite(scores[name]["nll"])
        assert scores[name]["cells"] == int(mask.sum())
    # The shipped net is nearly binary; temperature scaling moves cells into the planner's uncertain band and lowers NLL.
    assert scores["senseexpo-s"]["band_fraction"] < 0.10
    assert scores["senseexpo-s-calibrated"]["band_fraction"] > scores["senseexpo-s"]["band_fraction"] + 0.05
    assert scores["senseexpo-s-calibrated"]["nll"] < scores["senseexpo-s"]["nll"]


def test_an_extra_temperature_row_scores_as_the_calibrated_predictor_does(kth_training_floor_dataset):
    """``also_at`` re-scales the base net's logits: the same row as scoring the calibrated predictor on its own."""
    temperature = make_predictor("unet-s-calibrated").temperature
    alone = {row["predictor"]: row for row in evaluate_calibration(["unet-s-calibrated"], kth_training_floor_dataset)}
    shared = {row["predictor"]: row for row in evaluate_calibration(["unet-s"], kth_training_floor_dataset,
                                                                    also_at={"unet-s": [("unet-s-calibrated", temperature)]})}
    assert list(shared) == ["unet-s", "unet-s-calibrated"]
    for key in ("temperature", "cells", "ece", "nll", "brier", "band_fraction", "psnr", "ssim"):
        assert shared["unet-s-calibrated"][key] == pytest.approx(alone["unet-s-calibrated"][key], rel=1e-5, abs=1e-7), key
    assert shared["unet-s"]["nll"] != pytest.approx(shared["unet-s-calibrated"]["nll"], rel=1e-3)
    with pytest.raises(ConfigError, match="no logits"):
        evaluate_calibration(["smoothing"], kth_training_floor_dataset, also_at={"smoothing": [("x", 2.0)]})
    with pytest.raises(ConfigError, match="temperature"):
        evaluate_calibration(["unet-s"], kth_training_floor_dataset, also_at={"unet-s": [("x", 0.0)]})


def test_eval_predictor_calibration_flag_and_calibrate_cli(kth_training_floor_dataset, tmp_path, capsys):
    prefix = tmp_path / "calib"
    status = eval_main(["--checkpoints", "smoothing", "unet-s", "--data", str(kth_training_floor_dataset), "--calibration",
                        "--fit-data", str(kth_training_floor_dataset), "--out", str(prefix)])
    printed = capsys.readouterr().out
    assert status == 0
    assert "ECE" in printed and "Cells in 0.10-0.90" in printed and "unet-s @ T fitted" in printed
    png = prefix.with_name("calib.reliability.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = json.loads(prefix.with_name("calib.json").read_text())
    assert [row["predictor"] for row in rows] == ["smoothing", "unet-s", "unet-s @ T fitted"]
    assert rows[2]["temperature"] > 1.0 and rows[2]["nll"] < rows[1]["nll"]
    assert sum(rows[1]["reliability"]["counts"]) == rows[1]["cells"]
    out = tmp_path / "temperatures.json"
    assert calibrate_main(["--checkpoints", "unet-s", "--data", str(kth_training_floor_dataset), "--limit", "2", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["temperatures"]["unet-s"]["temperature"] > 0
    # Fitting on a test split is refused.
    manifest = kth_training_floor_dataset / "manifest.json"
    test_like = tmp_path / "test_like"
    test_like.mkdir()
    for shard in kth_training_floor_dataset.glob("shard_*.npz"):
        (test_like / shard.name).write_bytes(shard.read_bytes())
    (test_like / "manifest.json").write_text(json.dumps({**json.loads(manifest.read_text()), "split": "test"}))
    assert calibrate_main(["--checkpoints", "unet-s", "--data", str(test_like)]) == 2
    assert "drawn from KTH test floors (split 'test'" in capsys.readouterr().err
    assert eval_main(["--checkpoints", "none", "--data", str(kth_training_floor_dataset), "--fit-data", str(kth_training_floor_dataset)]) == 2
