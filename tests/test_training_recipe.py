"""The longer-run training recipe: dihedral augmentation, gradient accumulation, the cosine schedule and weight EMA."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from senseexpo_gym.errors import ConfigError, PredictorError
from senseexpo_gym.predictors.checkpoint import load_checkpoint
from senseexpo_gym.research import training
from senseexpo_gym.research.training import (TrainConfig, augment_batch, completed_run, dihedral, lr_factor, make_ema, resume_path, train,
                                             update_ema)
from training_data import training_windows

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_dihedral_is_the_eight_symmetries_of_the_square_by_hand():
    x = torch.tensor([[1, 2], [3, 4]])
    expected = {
        0: [[1, 2], [3, 4]],  # identity
        1: [[2, 4], [1, 3]],  # a quarter turn counter-clockwise
        2: [[4, 3], [2, 1]],
        3: [[3, 1], [4, 2]],
        4: [[1, 3], [2, 4]],  # the transpose
        5: [[3, 4], [1, 2]],
        6: [[4, 2], [3, 1]],
        7: [[2, 1], [4, 3]],
    }
    for k, want in expected.items():
        assert dihedral(x, k).tolist() == want, k
    asymmetric = torch.arange(9).reshape(1, 3, 3)  # leading dims are kept, the last two transformed
    assert len({tuple(dihedral(asymmetric, k).flatten().tolist()) for k in range(8)}) == 8
    with pytest.raises(ConfigError, match="0..7"):
        dihedral(x, 8)


def test_augment_batch_moves_window_and_label_together_and_is_seeded():
    windows = torch.arange(2 * 3 * 4 * 4, dtype=torch.float32).reshape(2, 3, 4, 4)
    labels = windows[:, :1].clone()  # the label is channel 0: it must stay equal to the transformed channel 0
    aug_w, aug_l = augment_batch(windows, labels, seed=3, step=5)
    assert torch.equal(aug_w[:, :1], aug_l)
    again_w, _ = augment_batch(windows, labels, seed=3, step=5)
    assert torch.equal(aug_w, again_w)
    draws = {tuple(augment_batch(windows, labels, seed=3, step=s)[0][0, 0].flatten().tolist()) for s in range(40)}
    assert len(draws) == 8  # every symmetry occurs


def test_lr_factor_warms_up_then_follows_the_cosine():
    config = TrainConfig(data_dir="d", out="o.pt", steps=110, warmup_steps=10, lr_schedule="cosine", lr_min_fraction=0.1)
    assert [lr_factor(config, s) for s in (0, 4, 9)] == pytest.approx([0.1, 0.5, 1.0])
    assert lr_factor(config, 10) == pytest.approx(1.0)
    assert lr_factor(config, 60) == pytest.approx(0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * 0.5)))  # half way: 0.55
    assert lr_factor(config, 110) == pytest.approx(0.1)
    assert lr_factor(TrainConfig(data_dir="d", out="o.pt"), 50) == 1.0  # constant by default


def test_ema_keeps_the_moving_average_by_hand():
    module = torch.nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        module.weight.fill_(1.0)
    ema = make_ema(module, decay=0.9)  # the first update copies the weights (AveragedModel's start)
    for value in (1.0, 3.0, 5.0):
        with torch.no_grad():
            module.weight.fill_(value)
        ema.update_parameters(module)
    # 1 -> 0.9 * 1 + 0.1 * 3 = 1.2 -> 0.9 * 1.2 + 0.1 * 5 = 1.58
    assert float(ema.module.weight.detach()) == pytest.approx(1.58)


def test_a_delayed_ema_copies_the_weights_until_its_start_step_then_averages_by_hand():
    module = torch.nn.Linear(1, 1, bias=False)
    ema = make_ema(module, decay=0.9)
    seen = []
    for step, value in enumerate((1.0, 3.0, 5.0, 7.0), start=1):
        with torch.no_grad():
            module.weight.fill_(value)
        update_ema(ema, module, step, start_step=2)
        seen.append(float(ema.module.weight.detach()))
    # steps 1-2 copy (1, 3); step 3: 0.9 * 3 + 0.1 * 5 = 3.2; step 4: 0.9 * 3.2 + 0.1 * 7 = 3.58
    assert seen == pytest.approx([1.0, 3.0, 3.2, 3.58])
    with pytest.raises(ConfigError, match="ema_start_step.*needs an EMA"):
        TrainConfig(data_dir="d", out="o.pt", ema_start_step=5)
    with pytest.raises(ConfigError, match="ema_start_step.*int >= 0"):
        TrainConfig(data_dir="d", out="o.pt", ema_decay=0.9, ema_start_step=-1)


def test_bad_recipe_values_are_named():
    for field, value, match in (("lr_schedule", "step", "lr_schedule"), ("ema_decay", 1.0, "ema_decay"),
                                ("accumulate_steps", 0, "accumulate_steps"), ("warmup_steps", 5, "warmup_steps"),
                                ("augment", "yes", "augment")):
        with pytest.raises(ConfigError, match=match):
            TrainConfig(data_dir="d", out="o.pt", steps=5, **{field: value})


@pytest.fixture(scope="module")
def tiny_dataset(data_root, tmp_path_factory):
    return training_windows(tmp_path_factory, data_root, "tiny-recipe", floor_index=0, samples=12, seed=5, window_cells=64)


def test_the_full_recipe_trains_ships_the_ema_and_resumes_identically(tiny_dataset, tmp_path, monkeypatch):
    monkeypatch.setattr(training, "_resnet_pl_warned", True)
    monkeypatch.setenv("SENSEEXPO_WEIGHTS", str(tmp_path))  # no ResNetPL weights: the same loss whatever this machine holds
    common = dict(data_dir=str(tiny_dataset), arch="senseexpo-s", steps=4, batch_size=2, accumulate_steps=2, augment=True,
                  lr_schedule="cosine", warmup_steps=1, ema_decay=0.5, seed=2, checkpoint_every=2, progress=False)
    straight = train(TrainConfig(out=str(tmp_path / "straight.pt"), **common))
    state = torch.load(resume_path(straight.checkpoint), weights_only=True)
    shipped = torch.load(straight.checkpoint, weights_only=True)["state_dict"]
    raw, ema = state["generator"], state["ema"]
    # the checkpoint holds the EMA's weights, not the raw ones
    name = next(k for k, v in raw.items() if v.is_floating_point() and v.numel() > 1)
    assert torch.equal(shipped[name], ema["module." + name]) and not torch.equal(shipped[name], raw[name])

    class Killed(Exception):
        pass

    def kill_in_step_three(step, terms):
        if step == 3:  # on_step runs before that step's state is written: the last one on disk is step 2's
            raise Killed

    with pytest.raises(Killed):
        train(TrainConfig(out=str(tmp_path / "resumed.pt"), **common), on_step=kill_in_step_three)
    # a run stopped half way is not finished; one never started neither (nothing trains either way)
    assert completed_run(TrainConfig(out=str(tmp_path / "resumed.pt"), **common)) is None
    assert completed_run(TrainConfig(out=str(tmp_path / "never.pt"), **common)) is None and not (tmp_path / "never.pt").exists()
    assert completed_run(TrainConfig(out=str(tmp_path / "resumed.pt"), **{**common, "steps": 2})).step == 2  # its budget reached
    resumed = train(TrainConfig(out=str(tmp_path / "resumed.pt"), **common))
    assert resumed.step == 4
    done = completed_run(TrainConfig(out=str(tmp_path / "resumed.pt"), **common))
    assert (done.step, done.elapsed_s, done.checkpoint, done.history) == (resumed.step, resumed.elapsed_s, resumed.checkpoint, resumed.history)
    with pytest.raises(PredictorError, match="architecture 'senseexpo-s', not 'unet-s'"):
        completed_run(TrainConfig(out=str(tmp_path / "resumed.pt"), **{**common, "arch": "unet-s"}))
    again = torch.load(resumed.checkpoint, weights_only=True)["state_dict"]
    for key, tensor in shipped.items():
        assert torch.equal(tensor, again[key]), key
    model, meta = load_checkpoint(straight.checkpoint)
    assert meta["extra"]["recipe"]["accumulate_steps"] == 2 and meta["extra"]["recipe"]["ema_decay"] == 0.5
    assert np.isfinite(straight.last_losses["total"])


def test_train_command_takes_the_recipe_flags(tiny_dataset, tmp_path, monkeypatch):
    from senseexpo_gym.research.cli import train_main

    monkeypatch.setattr(training, "_resnet_pl_warned", True)
    monkeypatch.setenv("SENSEEXPO_WEIGHTS", str(tmp_path))
    out = tmp_path / "cli.pt"
    argv = ["--data", str(tiny_dataset), "--out", str(out), "--steps", "2", "--batch-size", "2", "--augment", "--accumulate-steps", "2",
            "--lr-schedule", "cosine", "--warmup-steps", "1", "--ema-decay", "0.9", "--ema-start-step", "1", "--no-progress"]
    assert train_main(argv) == 0
    recipe = load_checkpoint(out)[1]["extra"]["recipe"]
    assert (recipe["augment"], recipe["accumulate_steps"], recipe["lr_schedule"], recipe["warmup_steps"], recipe["ema_decay"],
            recipe["ema_start_step"]) == (True, 2, "cosine", 1, 0.9, 1)
    assert train_main([*argv[:-1], "--lr-schedule", "linear"]) == 2  # a bad value: one line, status 2
