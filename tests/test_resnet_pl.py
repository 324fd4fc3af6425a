"""ResNetPL: the dilated ResNet50 layout, the loss's math, local-weights loading and its use in training."""

from __future__ import annotations

import pytest
import torch

from senseexpo_gym.errors import MapNotFoundError, PredictorError
from senseexpo_gym.loaders import kth_xml_training_floors
from senseexpo_gym.predictors.checkpoint import load_checkpoint
from senseexpo_gym.predictors.nets import count_parameters
from senseexpo_gym.research import training
from senseexpo_gym.research.dataset import generate_dataset
from senseexpo_gym.research.resnet_pl import WEIGHTS_FILE, DilatedResNet50, ResNetPerceptualLoss, occupancy_to_image
from senseexpo_gym.research.training import TrainConfig, resume_path, train

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture
def no_weights(tmp_path, monkeypatch):
    """No weights anywhere: an empty $SENSEEXPO_WEIGHTS and an empty torch hub cache."""
    (tmp_path / "empty").mkdir()
    monkeypatch.setenv("SENSEEXPO_WEIGHTS", str(tmp_path / "empty"))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch_home"))
    return tmp_path / "empty"


@pytest.fixture(scope="module")
def encoder_file(tmp_path_factory):
    """A randomly initialised encoder saved under the documented file name, with the ``module.`` prefix some copies carry."""
    torch.manual_seed(0)
    folder = tmp_path_factory.mktemp("weights")
    encoder = DilatedResNet50()
    with torch.no_grad():  # non-trivial BatchNorm statistics, so loading them is observable
        for module in encoder.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.running_mean.uniform_(-0.1, 0.1)
                module.running_var.uniform_(0.5, 1.5)
    torch.save({f"module.{k}": v for k, v in encoder.state_dict().items()}, folder / WEIGHTS_FILE)
    return folder, encoder


def test_encoder_has_csail_resnet50dilated_layout():
    encoder = DilatedResNet50()
    # ResNet50 with the 3-conv deep stem (64, 64, 128 channels) and no classifier.
    assert count_parameters(encoder) == 23_631_808
    features = encoder(torch.zeros(1, 3, 64, 64))
    assert [tuple(f.shape) for f in features] == [(1, 256, 16, 16), (1, 512, 8, 8), (1, 1024, 8, 8), (1, 2048, 8, 8)]
    assert encoder.layer3[0].conv2.dilation == (1, 1) and encoder.layer3[1].conv2.dilation == (2, 2)
    assert encoder.layer4[0].conv2.dilation == (2, 2) and encoder.layer4[2].conv2.dilation == (4, 4)
    assert encoder.layer2[0].conv2.stride == (2, 2) and encoder.layer3[0].downsample[0].stride == (1, 1)
    names = set(encoder.state_dict())
    assert {"conv3.weight", "bn3.running_var", "layer1.0.downsample.0.weight", "layer4.2.bn3.bias"} <= names


def test_map_image_is_imagenet_normalised_free_white():
    image = occupancy_to_image(torch.tensor([[[[0.0, 1.0]]]]))
    assert image.shape == (1, 3, 1, 2)
    assert torch.allclose(image[0, :, 0, 0], (1 - torch.tensor([0.485, 0.456, 0.406])) / torch.tensor([0.229, 0.224, 0.225]))
    assert torch.allclose(image[0, :, 0, 1], -torch.tensor([0.485, 0.456, 0.406]) / torch.tensor([0.229, 0.224, 0.225]))
    with pytest.raises(PredictorError, match=r"\(N, 1, H, W\)"):
        occupancy_to_image(torch.zeros(1, 3, 4, 4))


def test_loss_is_zero_on_equal_maps_and_its_gradient_reaches_the_prediction_only(encoder_file):
    folder, encoder = encoder_file
    loss = ResNetPerceptualLoss.pretrained(folder)
    target = (torch.rand(2, 1, 48, 48, generator=torch.Generator().manual_seed(1)) < 0.3).float()
    assert float(loss(target.clone(), target)) == 0.0
    predicted = torch.full_like(target, 0.5, requires_grad=True)
    value = loss(predicted, target)
    with torch.no_grad():
        expected = sum(torch.mean((a - b) ** 2) for a, b in zip(encoder.eval()(occupancy_to_image(predicted)), encoder(occupancy_to_image(target))))
    assert float(value.detach()) > 0 and float(value.detach()) == pytest.approx(float(expected), rel=1e-5)
    value.backward()
    assert predicted.grad is not None and predicted.grad.abs().sum() > 0
    assert all(p.grad is None and not p.requires_grad for p in loss.encoder.parameters())
    loss.train()
    assert not loss.encoder.training  # BatchNorm statistics stay frozen


def test_weights_load_exactly_and_bad_files_are_named(encoder_file, tmp_path, no_weights):
    folder, encoder = encoder_file
    loaded = ResNetPerceptualLoss.from_file(folder / WEIGHTS_FILE).encoder.state_dict()
    for name, tensor in encoder.state_dict().items():
        if not name.endswith("num_batches_tracked"):
            assert torch.equal(loaded[name], tensor), name
    with pytest.raises(MapNotFoundError, match=WEIGHTS_FILE):
        ResNetPerceptualLoss.pretrained()
    (tmp_path / WEIGHTS_FILE).write_bytes(b"not a torch file")
    with pytest.raises(PredictorError, match="corrupt"):
        ResNetPerceptualLoss.from_file(tmp_path / WEIGHTS_FILE)
    wrong = {k: v for k, v in encoder.state_dict().items() if not k.startswith("layer4")}
    torch.save(wrong, tmp_path / "wrong.pth")
    with pytest.raises(PredictorError, match=r"wrong\.pth does not fit: missing \['layer4"):
        ResNetPerceptualLoss.from_file(tmp_path / "wrong.pth")


@pytest.fixture(scope="module")
def small_dataset(data_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("pl") / "ds"
    generate_dataset([kth_xml_training_floors(data_root)[1]], out, samples=4, seed=3, split="train", window_cells=32, shard_samples=4)
    return out


def test_training_uses_resnet_pl_when_weights_exist_and_records_it(encoder_file, small_dataset, tmp_path, monkeypatch, no_weights):
    monkeypatch.setattr(training, "_resnet_pl_warned", False)
    common = {"data_dir": str(small_dataset), "arch": "unet-s", "batch_size": 2, "checkpoint_every": 1, "progress": False}
    with pytest.warns(RuntimeWarning, match="ResNetPL weights absent"):
        without = train(TrainConfig(out=str(tmp_path / "without.pt"), steps=1, **common))
    assert "resnet_pl" not in without.last_losses
    assert load_checkpoint(without.checkpoint)[1]["extra"]["resnet_pl"] is False

    monkeypatch.setenv("SENSEEXPO_WEIGHTS", str(encoder_file[0]))
    steps = []
    with_pl = train(TrainConfig(out=str(tmp_path / "with.pt"), steps=2, **common), on_step=lambda step, terms: steps.append(terms))
    assert all(terms["resnet_pl"] > 0 for terms in steps)
    assert steps[-1]["total"] == pytest.approx(steps[-1]["l1"] + 30.0 * steps[-1]["resnet_pl"] + 0.1 * steps[-1]["adv_g"], rel=1e-4)
    extra = load_checkpoint(with_pl.checkpoint)[1]["extra"]
    assert extra["resnet_pl"] is True and "on" in extra["resnet_pl_note"]
    assert torch.load(resume_path(with_pl.checkpoint), weights_only=True)["resnet_pl"] is True

    # A run started without ResNetPL does not silently change its loss when the weights appear.
    with pytest.raises(PredictorError, match="trained without the ResNetPL loss but it is now available"):
        train(TrainConfig(out=str(tmp_path / "without.pt"), steps=2, **common))
