"""senseexpo-promote: a retrained checkpoint replaces a shipped one only when it beats it on the validation split."""

from __future__ import annotations

import shutil

import pytest
import torch

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.predictors.checkpoint import load_checkpoint, save_checkpoint
from senseexpo_gym.predictors.pretrained import pretrained_checkpoint_path
from senseexpo_gym.research.promotion import beats, promote, read_stages, stage_table
from training_data import training_windows

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def val_dir(data_root, tmp_path_factory):
    return training_windows(tmp_path_factory, data_root, "promote-val", floor_index=1, samples=8, seed=11, window_cells=256)


def test_beats_needs_higher_psnr_and_no_lower_ssim():
    assert beats({"psnr": 9.1, "ssim": 0.70}, {"psnr": 9.0, "ssim": 0.70})
    assert not beats({"psnr": 9.1, "ssim": 0.69}, {"psnr": 9.0, "ssim": 0.70})
    assert not beats({"psnr": 9.0, "ssim": 0.80}, {"psnr": 9.0, "ssim": 0.70})


def test_a_worse_candidate_is_logged_and_not_shipped_a_better_one_is(val_dir, tmp_path):
    from senseexpo_gym.atomic import content_sha256

    real = pretrained_checkpoint_path("senseexpo-s")
    weights = tmp_path / "weights"
    weights.mkdir()
    shipped = shutil.copy(real, weights / real.name)  # a copy of the shipped weights folder
    model, real_meta = load_checkpoint(real)
    with torch.no_grad():  # a damaged copy of the shipped network: it must lose
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.5)
    worse = save_checkpoint(tmp_path / "worse.pt", model, extra={"step": 12, "elapsed_s": 3.0})
    record = promote(worse, "senseexpo-s", val_dir, weights_dir=weights, note="damaged on purpose")
    assert not record.promoted and record.candidate_psnr < record.shipped_psnr
    assert content_sha256(shipped) == content_sha256(real)  # nothing replaced
    shutil.copy(worse, shipped)  # now the damaged weights are "shipped": the real ones beat them and replace them
    record = promote(real, "senseexpo-s", val_dir, weights_dir=weights, note="the real weights back")
    assert record.promoted and record.candidate_psnr > record.shipped_psnr
    assert content_sha256(shipped) == content_sha256(real)
    stages = read_stages(weights)
    real_steps = real_meta["extra"]["step"]  # the shipped S's own record of its (last stage's) steps
    assert [(s.note, s.promoted, s.steps) for s in stages] == [("damaged on purpose", False, 12), ("the real weights back", True, real_steps)]
    table = stage_table(stages)
    assert table.count("\n") == 3 and "| no |" in table and "| yes |" in table


def test_promote_refuses_a_missing_candidate_an_unknown_name_and_another_architecture(val_dir, tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        promote(tmp_path / "missing.pt", "senseexpo-s", val_dir, weights_dir=tmp_path)
    with pytest.raises(ConfigError, match="no senseexpo_s.pt to compare with"):
        promote(pretrained_checkpoint_path("senseexpo-s"), "senseexpo-s", val_dir, weights_dir=tmp_path)
    shutil.copy(pretrained_checkpoint_path("senseexpo-s"), tmp_path)
    with pytest.raises(ConfigError, match="not a shipped predictor"):
        promote(pretrained_checkpoint_path("unet-s"), "senseexpo-x", val_dir, weights_dir=tmp_path)
    with pytest.raises(ConfigError, match="cannot replace it"):
        promote(pretrained_checkpoint_path("unet-s"), "senseexpo-s", val_dir, weights_dir=tmp_path)


def test_promote_command_names_a_bad_candidate(val_dir, tmp_path, capsys):
    from senseexpo_gym.research.cli import promote_main

    assert promote_main(["--candidate", str(tmp_path / "nope.pt"), "--shipped", "senseexpo-s", "--val-data", str(val_dir)]) == 2
    assert "nope.pt does not exist" in capsys.readouterr().err
