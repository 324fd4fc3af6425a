"""Whole-map HouseExpo samples and the global-vs-local prediction paradigms, on real HouseExpo maps."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN
from senseexpo_gym.errors import ConfigError, MapFormatError
from senseexpo_gym.loaders import list_collection
from senseexpo_gym.predictors.base import Predictor
from senseexpo_gym.research.cli import dataset_main, eval_main
from senseexpo_gym.research.figures import global_figure_rows, observed_image, spread_indices
from senseexpo_gym.research.global_maps import (
    GlobalSample,
    canvas_cells,
    evaluate_global_paradigms,
    generate_global_dataset,
    is_global_dataset,
    load_global_dataset,
    predict_global,
    predict_local,
    score_global_prediction,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def houseexpo_global(data_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("global") / "houseexpo-global"
    maps = list_collection("houseexpo", data_root)[:24]
    generate_global_dataset(maps, out, seed=5, episodes_per_map=1, split="houseexpo")
    return out


class WindowIndexPredictor(Predictor):
    """Predicts, for the k-th window it is ever given, the constant (k + 1) / 1000: shows which window a cell came from."""

    name = "window-index"

    def __init__(self) -> None:
        self.calls, self.shapes = 0, []

    def predict(self, windows: np.ndarray) -> np.ndarray:
        self.shapes.append(windows.shape)
        values = (self.calls + np.arange(1, len(windows) + 1, dtype=np.float32)) / 1000.0
        self.calls += len(windows)
        return np.broadcast_to(values[:, None, None], (len(windows), *windows.shape[2:])).astype(np.float32)


class UncertainChannelPredictor(Predictor):
    """Predicts "occupied" exactly where its input is uncertain: shows where the canvas put the map."""

    name = "uncertain-channel"

    def predict(self, windows: np.ndarray) -> np.ndarray:
        return windows[:, 1].astype(np.float32)


def test_samples_are_seeded_consistent_with_the_ground_truth_and_partly_observed(houseexpo_global, data_root, tmp_path):
    manifest = json.loads((houseexpo_global / "manifest.json").read_text())
    assert manifest["samples"] + manifest["skipped_fully_observed"] == 24 and manifest["samples"] >= 16
    again = generate_global_dataset(list_collection("houseexpo", data_root)[:24], tmp_path / "again", seed=5, episodes_per_map=1)
    for record in manifest["records"]:
        assert (houseexpo_global / record["file"]).read_bytes() == (tmp_path / "again" / record["file"]).read_bytes()
        assert 0.0 < record["observed_free_fraction"] < 0.98 and 5 <= record["stop_step"] <= 40
    assert again["records"] == manifest["records"] and is_global_dataset(houseexpo_global)
    for record, sample in zip(manifest["records"], load_global_dataset(houseexpo_global), strict=True):
        observed, label = sample.observed, sample.label
        assert not np.any((observed == FREE) & (label == 1)) and not np.any((observed == OCCUPIED) & (label == 0))
        assert np.any(sample.unobserved & (label == 0))  # free space left to predict
        assert 1 <= len(sample.poses_rc) == record["predictions"] <= record["stop_step"] // 5 + 1  # reset, then every 5 steps
        assert all(observed[r, c] == FREE for r, c in sample.poses_rc)  # the robot stood on observed free cells


def test_local_paradigm_fuses_newest_window_and_keeps_observed_cells():
    observed = np.full((40, 60), UNKNOWN, np.uint8)
    observed[18:22, 5:55] = FREE
    observed[17, 5:55] = OCCUPIED
    sample = GlobalSample("toy", observed, (observed != FREE).astype(np.uint8), np.array([[20, 10], [20, 30]], np.int32))
    predictor = WindowIndexPredictor()
    predicted = predict_local(predictor, observed, sample.poses_rc, window_cells=16, batch_size=1)
    assert predictor.shapes == [(1, 3, 16, 16), (1, 3, 16, 16)]
    # Window 1 covers cols 2..17, window 2 cols 22..37 (rows 12..27); cell (25, 15) only window 1, (25, 30) window 2.
    assert predicted[25, 15] == pytest.approx(0.001) and predicted[25, 30] == pytest.approx(0.002)
    assert predicted[5, 45] == 0.5  # no window reached it
    assert np.all(predicted[observed == FREE] == 0.0) and np.all(predicted[observed == OCCUPIED] == 1.0)
    overlapping = predict_local(WindowIndexPredictor(), observed, np.array([[20, 10], [20, 14]], np.int32), window_cells=16, batch_size=2)
    assert overlapping[25, 10] == pytest.approx(0.002)  # both windows cover it: the newer one wins


def test_global_paradigm_centres_the_map_on_a_square_canvas():
    observed = np.full((90, 130), UNKNOWN, np.uint8)
    observed[40:50, 60:70] = FREE
    assert canvas_cells(observed.shape) == 192 and canvas_cells((327, 375)) == 384
    predicted = predict_global(UncertainChannelPredictor(), observed)
    assert predicted.shape == observed.shape
    assert np.all(predicted[observed == UNKNOWN] == 1.0) and np.all(predicted[observed == FREE] == 0.0)
    seen = []

    class Recorder(UncertainChannelPredictor):
        def predict(self, windows):
            seen.append(windows.copy())
            return super().predict(windows)

    predict_global(Recorder(), observed)
    canvas = seen[0][0]
    assert canvas.shape == (3, 192, 192)
    top, left = 96 - 45, 96 - 65  # the map's centre cell sits at the canvas centre
    assert np.all(canvas[0, top + 40 : top + 50, left + 60 : left + 70] == 1.0) and canvas[0].sum() == 100
    assert np.all(canvas[1, :top] == 1.0) and np.all(canvas[1, :, : left] == 1.0)  # off-map is uncertain


def test_scores_match_their_definitions():
    observed = np.full((32, 32), UNKNOWN, np.uint8)
    observed[:, :16] = FREE
    label = np.zeros((32, 32), np.uint8)
    label[:, 24:] = 1
    sample = GlobalSample("toy", observed, label, np.zeros((1, 2), np.int32))
    perfect = score_global_prediction(label.astype(np.float32), sample)
    assert math.isinf(perfect["psnr"]) and perfect["ssim"] == pytest.approx(1.0) and math.isinf(perfect["psnr_unobserved"])
    half = np.where(observed == FREE, 0.0, 0.5).astype(np.float32)
    scores = score_global_prediction(half, sample)
    assert scores["psnr_unobserved"] == pytest.approx(10 * math.log10(1 / 0.25))  # every unobserved cell is off by 0.5
    assert scores["psnr"] == pytest.approx(10 * math.log10(1 / 0.125))  # half of the map is exact


def test_shipped_senseexpo_net_predicts_houseexpo_structure_better_than_the_uninformed_prior(houseexpo_global):
    rows = evaluate_global_paradigms(["none", "senseexpo-s"], houseexpo_global)
    table = {(r["predictor"], r["paradigm"]): r for r in rows}
    assert set(table) == {(p, m) for p in ("none", "senseexpo-s") for m in ("global", "local")}
    assert table["none", "global"]["psnr"] == pytest.approx(table["none", "local"]["psnr"])  # 0.5 either way
    assert table["none", "global"]["psnr_unobserved"] == pytest.approx(10 * math.log10(4))  # off by 0.5 everywhere
    # Measured on these 22 maps: SSIM 0.631 (global) / 0.620 (local) vs 0.545. PSNR goes the other way
    # (5.3 / 5.5 vs 6.0 dB on unobserved cells): the L1-trained model commits to 0/1 guesses, and a
    # wrong confident guess costs 4x the MSE of "0.5" (see the model card).
    for paradigm in ("global", "local"):
        assert table["senseexpo-s", paradigm]["ssim"] > table["none", paradigm]["ssim"] + 0.05
    assert table["senseexpo-s", "global"]["psnr"] != table["senseexpo-s", "local"]["psnr"]  # the paradigms really differ
    with pytest.raises(ConfigError, match="unknown prediction paradigm"):
        evaluate_global_paradigms(["none"], houseexpo_global, paradigms=["tiled"])


def test_clis_make_and_score_a_whole_map_dataset(data_root, tmp_path, capsys):
    assert dataset_main(["--split", "houseexpo", "--global-maps", "--episodes-per-map", "1", "--out", str(tmp_path / "g"),
                         "--data-root", str(data_root), "--no-progress"]) == 0
    assert "whole-map samples from 70 maps" in capsys.readouterr().out
    assert eval_main(["--checkpoints", "smoothing", "--data", str(tmp_path / "g"), "--limit", "3", "--paradigms", "local",
                      "--out", str(tmp_path / "table"), "--figure", str(tmp_path / "fig.png"), "--figure-samples", "2"]) == 0
    figure = cv2.imread(str(tmp_path / "fig.png"))
    assert figure is not None and figure.shape[1] > figure.shape[0] > 100  # 2 rows x 3 panels (observed, truth, smoothing local)
    table = (tmp_path / "table.md").read_text()
    assert "| Paradigm |" in table and "| smoothing | local | 0 | 3 |" in table
    assert (tmp_path / "table.csv").read_text().splitlines()[0] == "predictor,paradigm,params,samples,psnr,ssim,psnr_unobserved"
    assert dataset_main(["--split", "houseexpo", "--out", str(tmp_path / "x")]) == 2
    assert "--samples is required" in capsys.readouterr().err


def test_figure_rows_show_input_truth_and_each_prediction(houseexpo_global):
    rows = global_figure_rows(["none"], houseexpo_global, ["global", "local"], samples=3)
    assert len(rows) == 3 and list(rows[0]) == ["observed", "ground truth", "none (global)", "none (local)"]
    assert spread_indices(10, 3) == [0, 4, 9] and spread_indices(2, 5) == [0, 1]
    image = observed_image(rows[0]["observed"])
    assert np.isin(image, np.array([0.0, 0.6, 1.0], np.float32)).all() and image.shape == rows[0]["ground truth"].shape


def test_foreign_or_damaged_whole_map_folders_are_named(houseexpo_global, tmp_path):
    with pytest.raises(MapFormatError, match="not a .senseexpo_gym.global_map_dataset. dataset manifest"):
        (tmp_path / "manifest.json").write_text(json.dumps({"format": "something else"}))
        load_global_dataset(tmp_path)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "manifest.json").write_text((houseexpo_global / "manifest.json").read_text())
    first = json.loads((houseexpo_global / "manifest.json").read_text())["records"][0]["file"]
    (broken / first).write_bytes(b"truncated")
    with pytest.raises(MapFormatError, match=f"{first} cannot be read"):
        load_global_dataset(broken)


@pytest.mark.parametrize("kwargs, field", [
    ({"episodes_per_map": 0}, "episodes_per_map"), ({"stop_steps": 5}, "stop_steps"), ({"stop_steps": (10, 3)}, r"stop_steps\[1\]"),
    ({"predict_every_steps": True}, "predict_every_steps"),
])
def test_bad_generation_arguments_name_the_field(kwargs, field, data_root, tmp_path):
    with pytest.raises(ConfigError, match=field):
        generate_global_dataset(list_collection("houseexpo", data_root)[:1], tmp_path, seed=0, **kwargs)
