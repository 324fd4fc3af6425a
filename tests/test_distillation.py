"""The faster S: a SenseExpoNet with a slimmer decoder, started from the full model's matching tensors and distilled from it."""

from __future__ import annotations

import pytest
import torch

from senseexpo_gym.errors import ConfigError, PredictorError
from senseexpo_gym.predictors.checkpoint import load_checkpoint, load_matching_weights, save_checkpoint
from senseexpo_gym.predictors.nets import SenseExpoNet, SenseExpoNetConfig, UNet, UNetConfig, count_parameters
from senseexpo_gym.predictors.pretrained import pretrained_checkpoint_path
from senseexpo_gym.research.cli import train_main
from senseexpo_gym.research.training import TrainConfig, build_generator, generator_losses, train
from senseexpo_gym.predictors.nets.discriminator import DiscriminatorConfig, PatchDiscriminator
from training_data import training_windows

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_decoder_width_fraction_slims_only_the_decoder():
    full = SenseExpoNet(SenseExpoNetConfig.for_size("S"))
    slim = SenseExpoNet(SenseExpoNetConfig.for_size("S", decoder_width_fraction=0.5))
    assert SenseExpoNetConfig.for_size("S", decoder_width_fraction=0.5).decoder_widths == (6, 12, 24, 48, 80)
    assert count_parameters(slim) < count_parameters(full)
    # the encoder and the global branch are the full model's, tensor for tensor; the decoder differs
    full_state, slim_state = full.state_dict(), slim.state_dict()
    assert set(full_state) == set(slim_state)
    decoder = ("backbone.decoder", "backbone.head")
    for name, tensor in full_state.items():
        if not name.startswith(decoder):
            assert slim_state[name].shape == tensor.shape, name
        elif name.endswith("weight") and tensor.dim() == 4 and name != "backbone.decoder.0.up.weight":
            assert slim_state[name].shape != tensor.shape, name  # every decoder convolution is slimmer
    x = torch.zeros(2, 3, 64, 64)
    x[:, 1] = 1.0
    assert slim.eval()(x).shape == (2, 1, 64, 64)
    with pytest.raises(ConfigError, match="decoder_width_fraction"):
        SenseExpoNetConfig.for_size("S", decoder_width_fraction=0.0)


def test_old_configs_without_the_field_still_load():
    """The shipped checkpoints were saved before the field existed: they rebuild as the full-width net."""
    model, meta = load_checkpoint(pretrained_checkpoint_path("senseexpo-s"))
    assert "decoder_width_fraction" not in meta["config"]
    assert model.config.decoder_width_fraction == 1.0


def test_load_matching_weights_copies_exactly_the_matching_tensors(tmp_path):
    teacher = SenseExpoNet(SenseExpoNetConfig.for_size("S"))
    path = save_checkpoint(tmp_path / "teacher.pt", teacher)
    student = build_generator("senseexpo-slim-s", 256)
    before = {k: v.clone() for k, v in student.state_dict().items()}
    result = load_matching_weights(path, student)
    after, source = student.state_dict(), teacher.state_dict()
    assert result["loaded"] and result["fresh"]
    for name in result["loaded"]:
        assert torch.equal(after[name], source[name]), name
    for name in result["fresh"]:
        assert torch.equal(after[name], before[name]), name
        assert name.startswith("backbone.decoder") or name.startswith("backbone.head"), name
    assert set(result["loaded"]) | set(result["fresh"]) == set(after)
    unet = save_checkpoint(tmp_path / "unet.pt", UNet(UNetConfig.for_size("S")))
    with pytest.raises(PredictorError, match="architecture"):
        load_matching_weights(unet, student)


def test_the_distillation_term_is_the_mean_absolute_gap_to_the_teacher():
    torch.manual_seed(0)
    student = SenseExpoNet(SenseExpoNetConfig.for_size("S", window_cells=64, decoder_width_fraction=0.5)).eval()
    teacher = SenseExpoNet(SenseExpoNetConfig.for_size("S", window_cells=64)).eval()
    discriminator = PatchDiscriminator(DiscriminatorConfig())
    windows = torch.zeros(2, 3, 64, 64)
    windows[:, 1] = 1.0
    labels = torch.zeros(2, 1, 64, 64)
    config = TrainConfig(data_dir="d", out="o.pt", adv_weight=0.0, distill_weight=2.0)
    total, probabilities, terms = generator_losses(student, discriminator, windows, labels, config, teacher=teacher)
    expected = (probabilities - teacher.probabilities(windows)).abs().mean().item()
    assert terms["distill"] == pytest.approx(expected, rel=1e-6)
    assert terms["total"] == pytest.approx(terms["l1"] + 2.0 * expected, rel=1e-6)
    _, _, alone = generator_losses(teacher, discriminator, windows, labels, config, teacher=teacher)
    assert alone["distill"] == pytest.approx(0.0, abs=1e-7)  # a net distilled from itself pays nothing
    _, _, without = generator_losses(student, discriminator, windows, labels, config)
    assert "distill" not in without


def test_init_from_and_init_matching_from_exclude_each_other():
    with pytest.raises(ConfigError, match="not both"):
        TrainConfig(data_dir="d", out="o.pt", init_from="senseexpo-s", init_matching_from="senseexpo-s")


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory, data_root):
    return training_windows(tmp_path_factory, data_root, "tiny-distill", floor_index=1, samples=8, seed=4, window_cells=64)


def test_distilled_slim_training_run_from_the_command_line(tiny_dataset, tmp_path):
    out = tmp_path / "slim.pt"
    code = train_main(["--arch", "senseexpo-slim-s", "--data", str(tiny_dataset), "--out", str(out), "--steps", "2",
                       "--batch-size", "2", "--teacher", "senseexpo-s", "--init-matching-from", "senseexpo-s",
                       "--distill-weight", "1", "--no-progress", "--checkpoint-every", "1"])
    assert code == 0
    model, meta = load_checkpoint(out)
    assert model.config.decoder_width_fraction == 0.5
    recipe = meta["extra"]["recipe"]
    assert (recipe["teacher"], recipe["distill_weight"], recipe["init_matching_from"]) == ("senseexpo-s", 1.0, "senseexpo-s")
    assert meta["extra"]["initialised_from"]["tensors"] > 0
    fresh = meta["extra"]["initialised_from"]["fresh"]
    assert "backbone.head.weight" in fresh and not any(n.startswith("backbone.encoder") for n in fresh)
    # the run resumes with its teacher: two more steps continue from the resume state
    result = train(TrainConfig(**{**recipe, "steps": 4, "progress": False}))
    assert result.step == 4


def test_pruning_a_decoder_to_its_own_width_copies_it_exactly():
    torch.manual_seed(1)
    full = SenseExpoNet(SenseExpoNetConfig.for_size("S", window_cells=64)).eval()
    pruned = full.backbone.pruned_decoder_state(full.backbone.state_dict())
    own = full.backbone.state_dict()
    assert set(pruned) == {name for name in own if name.startswith(("decoder.", "head."))}
    for name, tensor in pruned.items():
        assert torch.equal(tensor, own[name]), name


def _teacher_whose_dropped_channels_are_dead(student_widths: tuple[int, ...]) -> SenseExpoNet:
    """A full-width S whose every decoder convolution has only ``student_widths`` live output channels (BatchNorm scale
    and shift 0 elsewhere, so ReLU makes them exactly 0) and whose deconvolutions feed their next convolution through
    that many channels only: the function a pruned student can represent exactly, if it keeps the right channels."""
    torch.manual_seed(3)
    teacher = SenseExpoNet(SenseExpoNetConfig.for_size("S", window_cells=64)).eval()
    generator = torch.Generator().manual_seed(4)
    with torch.no_grad():
        for block, width in zip(teacher.backbone.decoder, reversed(student_widths[:-1]), strict=True):
            wide = block.up.weight.shape[1]
            live_up = torch.randperm(wide, generator=generator)[:width]
            dead_up = torch.ones(wide, dtype=torch.bool)
            dead_up[live_up] = False
            block.convs[0][0].weight[:, :wide][:, dead_up] = 0.0  # the next conv ignores the dead deconv channels
            for conv in block.convs:
                norm = conv[1]
                norm.weight.copy_(norm.weight.abs() + 0.1)
                norm.running_var.uniform_(0.5, 1.5, generator=generator)
                norm.running_mean.normal_(0.0, 0.1, generator=generator)
                dead = torch.ones(norm.weight.shape[0], dtype=torch.bool)
                dead[torch.randperm(norm.weight.shape[0], generator=generator)[:width]] = False
                norm.weight[dead] = 0.0
                norm.bias[dead] = 0.0
    return teacher


def test_pruning_keeps_the_live_channels_so_the_student_computes_the_teacher_exactly(tmp_path):
    student_config = SenseExpoNetConfig.for_size("S", window_cells=64, decoder_width_fraction=0.5)
    teacher = _teacher_whose_dropped_channels_are_dead(student_config.decoder_widths)
    path = save_checkpoint(tmp_path / "teacher.pt", teacher)
    student = SenseExpoNet(student_config)
    result = load_matching_weights(path, student, prune_decoder=True)
    narrower = {n for n, t in student.state_dict().items() if t.shape != teacher.state_dict()[n].shape}
    assert not result["fresh"] and narrower and narrower <= set(result["pruned"])
    student.eval()
    windows = torch.zeros(2, 3, 64, 64)
    windows[:, 1] = 1.0
    windows[:, 1, 20:40, 10:50] = 0.0
    windows[:, 0, 20:40, 10:50] = 1.0
    windows[0, 2, 30:32, 10:50] = 1.0
    with torch.no_grad():
        assert torch.allclose(student(windows), teacher(windows), atol=1e-5)
    # without pruning the same student starts elsewhere: the check above is not vacuous
    fresh = SenseExpoNet(student_config)
    load_matching_weights(path, fresh)
    with torch.no_grad():
        assert not torch.allclose(fresh.eval()(windows), teacher(windows), atol=1e-2)
    with pytest.raises(PredictorError, match="U-Net decoder"):
        from senseexpo_gym.predictors.nets import LamaConfig, LamaGenerator
        lama = LamaGenerator(LamaConfig.for_size("S"))
        load_matching_weights(save_checkpoint(tmp_path / "lama.pt", lama), LamaGenerator(LamaConfig.for_size("S")), prune_decoder=True)


def test_prune_decoder_needs_a_checkpoint_to_prune():
    with pytest.raises(ConfigError, match="prune_decoder"):
        TrainConfig(data_dir="d", out="o.pt", prune_decoder=True)


def test_a_distillation_run_refuses_to_resume_against_a_changed_teacher(tiny_dataset, tmp_path):
    torch.manual_seed(5)
    teacher_path = save_checkpoint(tmp_path / "teacher.pt", SenseExpoNet(SenseExpoNetConfig.for_size("S", window_cells=64)))
    out = tmp_path / "slim.pt"
    args = ["--arch", "senseexpo-slim-s", "--data", str(tiny_dataset), "--out", str(out), "--batch-size", "2", "--teacher",
            str(teacher_path), "--init-matching-from", str(teacher_path), "--prune-decoder", "--no-progress", "--checkpoint-every", "1"]
    assert train_main([*args, "--steps", "2"]) == 0
    _, meta = load_checkpoint(out)
    assert meta["extra"]["initialised_from"]["pruned"] and not meta["extra"]["initialised_from"]["fresh"]
    save_checkpoint(teacher_path, SenseExpoNet(SenseExpoNetConfig.for_size("S", window_cells=64)))  # "promoted" meanwhile
    with pytest.raises(PredictorError, match="teacher"):
        train(TrainConfig(**{**meta["extra"]["recipe"], "steps": 4, "progress": False}))
