"""The predictor networks, their checkpoints and TorchPredictor: sizes, shapes, ablations, round trips, errors."""

from __future__ import annotations

import importlib.util
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from senseexpo_gym.errors import ConfigError, MapNotFoundError, PredictorError
from senseexpo_gym.predictors.base import check_prediction
from senseexpo_gym.predictors.checkpoint import load_checkpoint, load_weights_into, save_checkpoint
from senseexpo_gym.predictors.nets import (
    LamaConfig,
    LamaGenerator,
    PatchDiscriminator,
    SenseExpoNet,
    SenseExpoNetConfig,
    UNet,
    UNetConfig,
    build_network,
    count_parameters,
)
from senseexpo_gym.predictors.registry import make_predictor
from senseexpo_gym.predictors.torch_predictor import TorchPredictor, export_onnx

torch.manual_seed(0)


pytestmark = pytest.mark.usefixtures("one_torch_thread")

# Paper Table I sizes (LaMa: 27.0M LaMa-Fourier, 51.0M Big LaMa; "S" has no paper figure).
PAPER_PARAMETERS = {
    (SenseExpoNet, "S"): 709e3,
    (SenseExpoNet, "M"): 5.0e6,
    (SenseExpoNet, "L"): 20.6e6,
    (UNet, "S"): 1.1e6,
    (UNet, "M"): 6.1e6,
    (UNet, "L"): 24.5e6,
    (LamaGenerator, "M"): 27.0e6,
    (LamaGenerator, "L"): 51.0e6,
}


def real_windows(data_root: Path, count: int = 2, window_cells: int = 256, sensor_radius_cells: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Observed (N, 3, S, S) windows and ground-truth (N, S, S) occupancy cut from a real KTH floor (MapEx grid)."""
    occupancy = np.load(data_root / "kth" / "grids" / "50010535_PLAN1" / "occ_map.npy") == 0
    rows, cols = occupancy.shape
    yy, xx = np.mgrid[:window_cells, :window_cells]
    seen = (yy - window_cells / 2) ** 2 + (xx - window_cells / 2) ** 2 <= sensor_radius_cells**2
    windows, truths = [], []
    for i in range(count):
        top, left = (rows - window_cells) // 2, (cols - window_cells) * (i + 1) // (count + 1)
        truth = occupancy[top : top + window_cells, left : left + window_cells]
        window = np.zeros((3, window_cells, window_cells), np.float32)
        window[0] = seen & ~truth
        window[2] = seen & truth
        window[1] = ~seen
        windows.append(window)
        truths.append(truth.astype(np.float32))
    return np.stack(windows), np.stack(truths)


# --------------------------------------------------------------------------- sizes


@pytest.mark.parametrize(("network", "size"), list(PAPER_PARAMETERS))
def test_parameter_counts_match_the_paper_within_ten_percent(network, size):
    with torch.device("meta"):  # count only: no weights are allocated
        model = network(network.config_class.for_size(size))
    count = count_parameters(model)
    assert abs(count - PAPER_PARAMETERS[(network, size)]) <= 0.10 * PAPER_PARAMETERS[(network, size)], count


def test_sizes_grow_and_discriminator_has_the_papers_channels():
    counts = [count_parameters(SenseExpoNet(SenseExpoNetConfig.for_size(s))) for s in "SM"]
    assert counts[0] < counts[1]
    disc = PatchDiscriminator()
    down_widths = [block[0].out_channels for block in disc.down]
    up_widths = [block[0].out_channels for block in disc.up]
    assert down_widths == [32, 64, 128, 256] and up_widths == [128, 64, 32]
    assert disc.down[0][0].in_channels == 4


def test_unknown_size_and_bad_config_values_raise_config_error():
    with pytest.raises(ConfigError, match="unknown size 'XL'"):
        SenseExpoNetConfig.for_size("XL")
    with pytest.raises(ConfigError, match="transformer_heads"):
        SenseExpoNetConfig(embed_dim=30, transformer_heads=4)
    with pytest.raises(ConfigError, match="window_cells"):
        SenseExpoNetConfig(window_cells=250)
    with pytest.raises(ConfigError, match="depth"):
        UNetConfig(depth=0)
    with pytest.raises(ConfigError, match="unknown config field"):
        UNetConfig.from_dict({"base_width": 8, "colour": "red"})
    with pytest.raises(ConfigError, match=r"base_width = '12': must be of type int"):
        UNetConfig(base_width="12")
    with pytest.raises(ConfigError, match="encoder_widths"):
        SenseExpoNetConfig(encoder_widths=(12.5, 24))
    with pytest.raises(ConfigError, match="use_ffc"):
        SenseExpoNetConfig(use_ffc="no")
    assert SenseExpoNetConfig.from_dict(SenseExpoNetConfig.for_size("M").to_dict()) == SenseExpoNetConfig.for_size("M")


# --------------------------------------------------------------------------- forward passes


@pytest.mark.parametrize(
    "model",
    [SenseExpoNet(), UNet(UNetConfig.for_size("S")), LamaGenerator(LamaConfig.for_size("S"))],
    ids=["senseexpo_S", "unet_S", "lama_S"],
)
def test_full_window_forward_gives_one_logit_channel_and_sigmoid_probabilities(model, data_root):
    windows, _ = real_windows(data_root, count=1)
    x = torch.from_numpy(windows)
    model.eval()
    with torch.inference_mode():
        logits = model(x)
        probabilities = model.probabilities(x)
    assert logits.shape == (1, 1, 256, 256)
    assert torch.allclose(probabilities, torch.sigmoid(logits))
    assert 0.0 <= float(probabilities.min()) and float(probabilities.max()) <= 1.0


def test_discriminator_returns_half_resolution_patch_logits():
    disc = PatchDiscriminator().eval()
    windows, maps = torch.rand(2, 3, 256, 256), torch.rand(2, 1, 256, 256)
    with torch.inference_mode():
        logits = disc(windows, maps)
    assert logits.shape == (2, 1, 256 // disc.output_stride, 256 // disc.output_stride)
    assert torch.allclose(disc.probabilities(windows, maps), torch.sigmoid(logits))
    with pytest.raises(PredictorError, match=r"\(N, 1, H, W\)"):
        disc(windows, torch.rand(2, 3, 256, 256))
    with pytest.raises(PredictorError, match="differ"):
        disc(windows, torch.rand(2, 1, 128, 128))


@pytest.mark.parametrize("window_cells", [32, 64, 128])
def test_senseexpo_net_is_fully_convolutional_over_multiples_of_its_patch(window_cells):
    model = SenseExpoNet().eval()
    with torch.inference_mode():
        assert model(torch.rand(2, 3, window_cells, window_cells)).shape == (2, 1, window_cells, window_cells)
        assert model(torch.rand(1, 3, window_cells, 2 * window_cells)).shape == (1, 1, window_cells, 2 * window_cells)


@pytest.mark.parametrize(
    "model",
    [SenseExpoNet(), UNet(), LamaGenerator(LamaConfig.for_size("S"))],
    ids=["senseexpo", "unet", "lama"],
)
def test_wrong_input_shapes_raise_predictor_error(model):
    multiple = model.input_multiple_cells
    with pytest.raises(PredictorError, match=r"\(N, 3, H, W\)"):
        model(torch.rand(1, 4, 64, 64))
    with pytest.raises(PredictorError, match=r"\(N, 3, H, W\)"):
        model(torch.rand(3, 64, 64))
    with pytest.raises(PredictorError, match=f"multiple of {multiple}"):
        model(torch.rand(1, 3, 64 + multiple // 2, 64))
    with pytest.raises(PredictorError, match="floating-point"):
        model(torch.ones(1, 3, 64, 64, dtype=torch.int64))


# --------------------------------------------------------------------------- ablations


ABLATIONS = {
    "full": dict(use_transformer=True, use_ffc=True),
    "transformer_only": dict(use_transformer=True, use_ffc=False),
    "ffc_only": dict(use_transformer=False, use_ffc=True),
    "unet_only": dict(use_transformer=False, use_ffc=False),
}


def _module_types(model: torch.nn.Module) -> set[str]:
    return {type(m).__name__ for m in model.modules()}


def test_ablation_flags_change_structure_and_parameter_count():
    models = {name: SenseExpoNet(SenseExpoNetConfig.for_size("S", **flags)) for name, flags in ABLATIONS.items()}
    counts = {name: count_parameters(m) for name, m in models.items()}
    assert len(set(counts.values())) == 4, counts
    assert counts["full"] > counts["transformer_only"] > counts["ffc_only"] > counts["unet_only"]
    assert counts["full"] <= 0.71e6  # every variant stays within the S budget
    assert {"TransformerEncoder", "FourierUnit"} <= _module_types(models["full"])
    assert "FourierUnit" not in _module_types(models["transformer_only"])
    assert "TransformerEncoder" not in _module_types(models["ffc_only"]) and "FourierUnit" in _module_types(models["ffc_only"])
    assert not {"TransformerEncoder", "FourierUnit", "ViTPatchEncoder"} & _module_types(models["unet_only"])


@pytest.mark.parametrize("name", list(ABLATIONS))
def test_only_the_global_modules_link_distant_parts_of_the_window(name):
    """Obstacles in the top-left patch change the far (bottom-right) context cell through Transformer or FFC;
    without either, the bottom-right output cell is exactly unaffected (the conv receptive field is ~47 cells)."""
    model = SenseExpoNet(SenseExpoNetConfig.for_size("S", **ABLATIONS[name])).eval()
    x = torch.zeros(1, 3, 256, 256)
    x[:, 1] = 1.0  # all uncertain
    changed = x.clone()
    changed[:, :, :16, :16] = 0.0
    changed[:, 2, :16, :16] = 1.0
    with torch.inference_mode():
        context, changed_context = model.global_context(x), model.global_context(changed)
        output_delta = (model(changed) - model(x))[0, 0, -1, -1].abs().item()
    if name == "unet_only":
        assert context is None and output_delta == 0.0
    else:
        assert context.shape == (1, model.config.embed_dim, 16, 16)
        assert (changed_context - context)[0, :, -1, -1].abs().max().item() > 1e-4


def test_dropout_half_follows_the_three_deepest_decoder_blocks_and_is_off_in_eval():
    model = SenseExpoNet()
    dropouts = [block.dropout for block in model.backbone.decoder]
    assert [isinstance(d, torch.nn.Dropout) and d.p == 0.5 for d in dropouts] == [True, True, True, False]
    x = torch.rand(1, 3, 64, 64)
    model.train()
    with torch.no_grad():
        assert not torch.equal(model(x), model(x))
    model.eval()
    with torch.no_grad():
        assert torch.equal(model(x), model(x))


@pytest.mark.parametrize("flags", list(ABLATIONS.values()), ids=list(ABLATIONS))
def test_one_adversarial_training_step_reaches_every_parameter(flags):
    """What a training loop does: BCE-with-logits + masked adversarial loss; every generator tensor gets a gradient."""
    torch.manual_seed(0)
    generator, disc = SenseExpoNet(SenseExpoNetConfig.for_size("S", **flags)), PatchDiscriminator()
    windows = torch.nn.functional.one_hot(torch.randint(0, 3, (2, 64, 64)), 3).permute(0, 3, 1, 2).float()
    labels = (torch.rand(2, 1, 64, 64) > 0.7).float()
    logits = generator(windows)
    fake_logits = disc(windows, torch.sigmoid(logits))
    unknown = torch.nn.functional.max_pool2d(windows[:, 1:2], disc.output_stride)  # mask at patch resolution
    adversarial = (torch.nn.functional.binary_cross_entropy_with_logits(fake_logits, torch.ones_like(fake_logits), reduction="none") * unknown).mean()
    loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, labels) + 0.1 * adversarial
    loss.backward()
    without_gradient = [name for name, p in generator.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert not without_gradient
    assert all(torch.isfinite(p.grad).all() for p in generator.parameters())


# --------------------------------------------------------------------------- checkpoints


def _trained_state(model: torch.nn.Module) -> torch.nn.Module:
    """Perturb weights and BatchNorm statistics so a round trip can't pass with default initialisation."""
    model.train()
    with torch.no_grad():
        model(torch.rand(2, 3, 64, 64))
        for parameter in model.parameters():
            parameter.add_(0.01 * torch.randn_like(parameter))
    return model.eval()


@pytest.mark.parametrize(
    "model",
    [SenseExpoNet(SenseExpoNetConfig.for_size("S", use_ffc=False)), UNet(), LamaGenerator(LamaConfig.for_size("S"))],
    ids=["senseexpo", "unet", "lama"],
)
def test_checkpoint_round_trip_gives_identical_outputs(model, tmp_path):
    model = _trained_state(model)
    extra = {"recipe": {"lr": 2e-4, "epochs": 3, "loss_weights": [1.0, 0.5, 10.0]}, "metrics": {"psnr": 9.0}, "resnet_pl": True}
    path = save_checkpoint(tmp_path / "model.pt", model, extra=extra)
    assert [p.name for p in tmp_path.iterdir()] == ["model.pt"]  # one file, no temporary left behind
    raw = torch.load(path, weights_only=True)  # plain content only
    assert raw["arch"] == model.arch_name and raw["config"] == model.config.to_dict()
    loaded, meta = load_checkpoint(path, expected_arch=model.arch_name)
    assert type(loaded) is type(model) and loaded.config == model.config and not loaded.training
    assert meta["extra"] == extra and meta["arch"] == model.arch_name
    x = torch.rand(2, 3, 64, 64)
    with torch.inference_mode():
        assert torch.equal(model(x), loaded(x))


def test_save_replaces_an_existing_checkpoint_and_discriminator_round_trips(tmp_path):
    path = tmp_path / "disc.pt"
    save_checkpoint(path, UNet(), extra={})
    disc = PatchDiscriminator().eval()
    save_checkpoint(path, disc, extra={"role": "discriminator"})
    loaded, meta = load_checkpoint(path)
    assert isinstance(loaded, PatchDiscriminator) and meta["extra"]["role"] == "discriminator"
    windows, maps = torch.rand(1, 3, 64, 64), torch.rand(1, 1, 64, 64)
    with torch.inference_mode():
        assert torch.equal(disc(windows, maps), loaded(windows, maps))
    with pytest.raises(PredictorError, match="not a map predictor"):
        TorchPredictor.from_checkpoint(path)


def test_checkpoint_of_another_architecture_or_config_is_rejected(tmp_path):
    path = save_checkpoint(tmp_path / "senseexpo.pt", SenseExpoNet(), extra={})
    with pytest.raises(PredictorError, match="'senseexpo_net', expected 'unet'"):
        load_checkpoint(path, expected_arch="unet")
    with pytest.raises(PredictorError, match="but the model is 'unet'"):
        load_weights_into(path, UNet())
    with pytest.raises(PredictorError, match="embed_dim: file has 64, expected 32"):
        load_weights_into(path, SenseExpoNet(SenseExpoNetConfig.for_size("S", embed_dim=32)))
    with pytest.raises(PredictorError, match="encoder_widths"):
        load_checkpoint(path, expected_config={"encoder_widths": (16, 32, 64, 128, 256)})
    target = SenseExpoNet()
    load_weights_into(path, target)  # the matching config loads


def test_checkpoint_whose_config_does_not_fit_its_weights_is_rejected(tmp_path):
    path = tmp_path / "tampered.pt"
    save_checkpoint(path, UNet(), extra={})
    payload = torch.load(path, weights_only=True)
    payload["config"]["base_width"] = 16  # the weights are for width 12
    torch.save(payload, path)
    with pytest.raises(PredictorError, match=r"does not fit unet\[S\]: mis-shaped"):
        load_checkpoint(path)
    payload["config"]["base_width"] = -1
    torch.save(payload, path)
    with pytest.raises(PredictorError, match="base_width"):
        load_checkpoint(path)


def test_corrupt_truncated_foreign_and_missing_files_are_rejected(tmp_path):
    good = save_checkpoint(tmp_path / "good.pt", UNet(), extra={})
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(PredictorError, match="truncated.pt cannot be read"):
        load_checkpoint(truncated)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00not a checkpoint" * 64)
    with pytest.raises(PredictorError, match="garbage.pt cannot be read"):
        load_checkpoint(garbage)
    foreign = tmp_path / "state_dict_only.pt"
    torch.save(UNet().state_dict(), foreign)
    with pytest.raises(PredictorError, match="not a senseexpo_gym checkpoint"):
        load_checkpoint(foreign)
    with pytest.raises(MapNotFoundError, match="absent.pt does not exist") as missing:
        load_checkpoint(tmp_path / "absent.pt")
    assert isinstance(missing.value, FileNotFoundError)


def test_metadata_must_be_plain_values(tmp_path):
    with pytest.raises(PredictorError, match=r"extra\['optimizer'\] is a SGD"):
        save_checkpoint(tmp_path / "x.pt", UNet(), extra={"optimizer": torch.optim.SGD(UNet().parameters(), lr=0.1)})
    with pytest.raises(PredictorError, match="not the model's config"):
        save_checkpoint(tmp_path / "x.pt", UNet(), config=UNetConfig.for_size("M"), extra={})
    assert not list(tmp_path.iterdir())


def test_build_network_rejects_unknown_architecture():
    with pytest.raises(ConfigError, match="unknown network architecture 'resnet'"):
        build_network("resnet", {})


# --------------------------------------------------------------------------- TorchPredictor


def test_torch_predictor_on_real_windows_matches_the_model(data_root, tmp_path):
    model = _trained_state(SenseExpoNet())
    windows, _ = real_windows(data_root, count=3)
    predictor = TorchPredictor(model, batch_size=2)
    probabilities = predictor(windows)
    assert probabilities.shape == (3, 256, 256) and probabilities.dtype == np.float32
    check_prediction(probabilities, windows, predictor.name)
    with torch.inference_mode():
        expected = model.probabilities(torch.from_numpy(windows))[:, 0].numpy()
    np.testing.assert_allclose(probabilities, expected, atol=1e-5)
    path = save_checkpoint(tmp_path / "senseexpo_s.pt", model, extra={})
    for loaded in (TorchPredictor.from_checkpoint(path), make_predictor(str(path)), make_predictor(path)):
        np.testing.assert_allclose(loaded(windows), probabilities, atol=1e-5)
    assert TorchPredictor.from_checkpoint(path).name == "senseexpo_s"


def test_torch_predictor_rejects_bad_windows_and_non_predictors():
    predictor = TorchPredictor(UNet(), name="unet-test")
    with pytest.raises(PredictorError, match=r"'unet-test'.*\(N, 3, S, S\)"):
        predictor(np.zeros((1, 2, 64, 64), np.float32))
    with pytest.raises(PredictorError, match="numpy array"):
        predictor([[0.0]])
    bad = np.zeros((1, 3, 64, 64), np.float32)
    bad[0, 0, 0, 0] = np.nan
    with pytest.raises(PredictorError, match="NaN"):
        predictor(bad)
    with pytest.raises(PredictorError, match="multiple of 16"):
        predictor(np.zeros((1, 3, 40, 40), np.float32))
    with pytest.raises(PredictorError, match="needs an OccupancyNet"):
        TorchPredictor(PatchDiscriminator())
    with pytest.raises(ConfigError, match="batch_size"):
        TorchPredictor(UNet(), batch_size=0)


def test_onnx_export_matches_eager_and_says_what_to_install_when_absent(tmp_path, monkeypatch):
    import onnx  # noqa: F401  (the test extras require onnx, onnxscript and onnxruntime: no silent skip)
    import onnxruntime  # noqa: F401
    import onnxscript  # noqa: F401

    from senseexpo_gym.predictors.torch_predictor import OnnxRuntimePredictor

    model = _trained_state(SenseExpoNet())
    windows = np.random.default_rng(0).random((2, 3, 64, 64)).astype(np.float32)
    path = export_onnx(model, tmp_path / "senseexpo.onnx", window_cells=64)
    runtime = OnnxRuntimePredictor(path, num_threads=1, allow_spinning=False)
    np.testing.assert_allclose(runtime(windows), TorchPredictor(model)(windows), atol=1e-5)
    with pytest.raises(PredictorError, match="exported for 64x64"):
        runtime(np.zeros((1, 3, 32, 32), np.float32))
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "onnx" else real_find_spec(name, *a))
    with pytest.raises(ModuleNotFoundError, match="pip install onnx"):
        export_onnx(model, tmp_path / "absent.onnx", window_cells=64)


def test_a_checkpoints_logits_graph_runs_its_forward_pass_with_onnx_runtime_and_a_stale_one_is_ignored(tmp_path):
    """``export_checkpoint_onnx`` writes ``net.onnx`` beside ``net.pt``; ``runtime="auto"`` runs it only while it records that
    checkpoint's SHA-256, falls back to torch for other window sizes, and the fingerprint counts the graph it runs."""
    from senseexpo_gym.evaluation.fingerprint import checkpoint_files
    from senseexpo_gym.predictors.torch_predictor import checkpoint_onnx_path, export_checkpoint_onnx

    checkpoint = save_checkpoint(tmp_path / "net.pt", _trained_state(SenseExpoNet()), extra={"temperature": 2.0})
    graph = export_checkpoint_onnx(checkpoint, window_cells=64)
    assert graph == checkpoint_onnx_path(checkpoint) == tmp_path / "net.onnx"
    eager = TorchPredictor.from_checkpoint(checkpoint, runtime="torch")
    fast = TorchPredictor.from_checkpoint(checkpoint)
    assert (eager.runtime, fast.runtime, fast.temperature) == ("torch", "onnxruntime", 2.0)
    windows = np.random.default_rng(1).random((3, 3, 64, 64)).astype(np.float32)
    np.testing.assert_allclose(fast.predict_logits(windows), eager.predict_logits(windows), atol=1e-4)
    np.testing.assert_allclose(fast(windows), eager(windows), atol=1e-5)
    assert not np.array_equal(fast(windows), eager(windows))  # it really is another runtime, not torch again
    np.testing.assert_allclose(fast.with_temperature(1.0)(windows), torch.sigmoid(torch.from_numpy(eager.predict_logits(windows))).numpy(), atol=1e-5)
    copied = pickle.loads(pickle.dumps(fast))  # e.g. an env sent to a worker: the copy opens its own session
    assert copied.runtime == "onnxruntime" and np.array_equal(copied(windows), fast(windows))
    other_size = windows[:, :, :32, :32].copy()  # the graph's side is fixed at export: torch runs the rest
    np.testing.assert_array_equal(fast(other_size), eager(other_size))
    assert checkpoint_files(str(checkpoint)) == [checkpoint, graph]

    save_checkpoint(checkpoint, _trained_state(SenseExpoNet()))  # retrained at the same path: the graph is stale
    with pytest.warns(UserWarning, match=r"net\.onnx was not exported from checkpoint .*net\.pt.*re-export"):
        assert TorchPredictor.from_checkpoint(checkpoint).runtime == "torch"
    with pytest.warns(UserWarning, match="was not exported from checkpoint"):
        assert checkpoint_files(str(checkpoint)) == [checkpoint]
    with pytest.warns(UserWarning), pytest.raises(PredictorError, match=r"runtime 'onnxruntime'.*net\.onnx exported from this checkpoint"):
        TorchPredictor.from_checkpoint(checkpoint, runtime="onnxruntime")
    with pytest.raises(ConfigError, match="predictor runtime 'fast'.*auto, torch, onnxruntime"):
        TorchPredictor.from_checkpoint(checkpoint, runtime="fast")
    graph.write_bytes(b"not an onnx graph")  # unreadable: reported, and torch runs
    with pytest.warns(UserWarning, match="cannot be read"):
        assert TorchPredictor.from_checkpoint(checkpoint).runtime == "torch"


@pytest.mark.parametrize("make_model", [
    lambda: SenseExpoNet(SenseExpoNetConfig.for_size("S")),
    lambda: SenseExpoNet(SenseExpoNetConfig.for_size("S", use_transformer=False, use_ffc=False)),
    lambda: UNet(UNetConfig.for_size("S", dropout_p=0.3)),
    lambda: LamaGenerator(LamaConfig.for_size("S")),  # shares nothing: the default split
], ids=["senseexpo", "senseexpo-unet-only", "unet-dropout", "lama"])
def test_dropout_passes_share_the_deterministic_part_and_equal_repeated_calls_bit_for_bit(make_model):
    """MC dropout's passes (dropout forced on, one seed): predict_samples computes the part before the dropout layers
    once per chunk and still gives exactly what repeated calls give, in torch's draw order across several chunks."""
    from senseexpo_gym.predictors.global_prediction import _DropoutForcedOn

    torch.manual_seed(0)
    model = make_model()
    predictor = TorchPredictor(model, batch_size=2)  # 5 windows: 3 chunks a pass
    rng = np.random.default_rng(1)
    codes = rng.integers(0, 3, size=(5, 64, 64))
    codes[:, :, 40:] = 1
    windows = np.stack([codes == k for k in range(3)], axis=1).astype(np.float32)
    calls = []
    original = model.deterministic_features
    model.deterministic_features = lambda x: calls.append(x.shape[0]) or original(x)
    with _DropoutForcedOn(model):
        torch.manual_seed(42)
        repeated = np.stack([predictor(windows) for _ in range(3)])
        torch.manual_seed(42)
        calls.clear()
        shared = predictor.predict_samples(windows, 3)
    assert shared.dtype == np.float32 and shared.shape == (3, 5, 64, 64)
    np.testing.assert_array_equal(shared, repeated)
    assert calls == [2, 2, 1]  # the shared part once per chunk, not once per pass
    has_dropout = any(isinstance(m, torch.nn.Dropout) and m.p > 0 for m in model.modules())
    assert has_dropout == (not np.array_equal(shared[0], shared[1]))  # the passes differ exactly when dropout samples
    np.testing.assert_array_equal(predictor.predict_samples(windows, 2)[1], predictor(windows))  # outside: plain passes
    with pytest.raises(ConfigError, match="positive int"):
        predictor.predict_samples(windows, 0)

    class Inverted(TorchPredictor):  # a subclass with its own predict keeps it in every pass
        def predict(self, windows):
            return 1.0 - super().predict(windows)

    inverted = Inverted(model, batch_size=2)
    np.testing.assert_array_equal(inverted.predict_samples(windows, 2)[0], inverted(windows))
