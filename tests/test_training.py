"""Dataset generation, adversarial training, save/resume and the predictor CLIs, on tiny real-floor datasets."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from senseexpo_gym.errors import ConfigError, PredictorError
from senseexpo_gym.loaders import kth_xml_training_floors, list_collection
from senseexpo_gym.predictors.checkpoint import load_checkpoint, save_checkpoint
from senseexpo_gym.predictors.registry import make_predictor
from senseexpo_gym.research import training
from senseexpo_gym.research.cli import dataset_main, eval_main, train_main
from senseexpo_gym.research.dataset import (
    WindowDataset,
    floor_subset,
    generate_dataset,
    load_split_arrays,
    pack_samples,
    read_manifest,
    split_maps,
    unpack_samples,
)
from senseexpo_gym.research.training import (
    TrainConfig,
    best_path,
    build_generator,
    resume_path,
    train,
)
from training_data import training_windows

WINDOW_CELLS = 64


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def tiny_dataset(data_root, tmp_path_factory):
    """16 samples from one KTH XML training floor, 64-cell windows, seed 7."""
    return training_windows(tmp_path_factory, data_root, "tiny", floor_index=0, samples=16, seed=7, window_cells=WINDOW_CELLS,
                            shard_samples=10)


def _l1_on(data_dir, model) -> float:
    windows, labels = load_split_arrays(data_dir)
    model.eval()
    with torch.no_grad():
        probabilities = model.probabilities(torch.from_numpy(windows))[:, 0].numpy()
    return float(np.abs(probabilities - labels).mean())


def test_generation_is_seeded_and_bit_exact(tiny_dataset, data_root, tmp_path):
    floor = kth_xml_training_floors(data_root)[0]
    again = generate_dataset([floor], tmp_path / "again", samples=16, seed=7, split="train", window_cells=WINDOW_CELLS, shard_samples=10)
    first = read_manifest(tiny_dataset)
    assert [s["samples"] for s in first["shards"]] == [10, 6] and first["samples"] == 16
    for shard in first["shards"]:
        assert (tiny_dataset / shard["file"]).read_bytes() == (tmp_path / "again" / shard["file"]).read_bytes()
    assert again["floor_sample_counts"] == first["floor_sample_counts"] == [16]
    other = generate_dataset([floor], tmp_path / "other", samples=16, seed=8, window_cells=WINDOW_CELLS, shard_samples=10)
    assert (tmp_path / "other" / "shard_00000.npz").read_bytes() != (tiny_dataset / "shard_00000.npz").read_bytes()
    assert other["seed"] == 8

    windows, labels = load_split_arrays(tiny_dataset)
    assert windows.shape == (16, 3, WINDOW_CELLS, WINDOW_CELLS) and labels.shape == (16, WINDOW_CELLS, WINDOW_CELLS)
    assert np.all(windows.sum(axis=1) == 1.0)  # one-hot channels
    assert not np.any((windows[:, 0] == 1) & (labels == 1))  # an observed free cell is free in the ground truth
    assert not np.any((windows[:, 2] == 1) & (labels == 0))  # an observed obstacle is an obstacle
    assert 0.0 < windows[:, 0].mean() < 1.0 and 0.0 < labels.mean() < 1.0


def test_packing_round_trips_bit_exactly():
    rng = np.random.default_rng(0)
    codes = rng.integers(0, 3, size=(5, 48, 48))
    windows = np.stack([codes == k for k in range(3)], axis=1).astype(np.float32)
    labels = (rng.random((5, 48, 48)) < 0.4).astype(np.float32)
    packed = pack_samples(windows, labels)
    assert packed["windows_bits"].shape == (5, 3, 48, 6) and packed["windows_bits"].dtype == np.uint8
    back_windows, back_labels = unpack_samples(packed["windows_bits"], packed["labels_bits"], 48)
    assert np.array_equal(back_windows, windows) and np.array_equal(back_labels, labels)


def test_training_split_never_touches_kth_test_floors(tiny_dataset, data_root):
    test_floors = {p.name for p in list_collection("kth", data_root)}
    assert len(test_floors) == 11
    training = {p.stem for p in split_maps("train", data_root)}
    assert training and not training & test_floors
    manifest = read_manifest(tiny_dataset)
    assert manifest["floors_used"] and not set(manifest["floors_used"]) & test_floors
    assert {p.name for p in split_maps("test", data_root)} == test_floors


def test_training_lowers_the_loss_and_resumes_identically(tiny_dataset, tmp_path, monkeypatch):
    monkeypatch.setattr(training, "_resnet_pl_warned", False)  # the warning is given once per process
    monkeypatch.setenv("SENSEEXPO_WEIGHTS", str(tmp_path))  # no ResNetPL weights here, whatever this machine holds
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch_home"))
    torch.manual_seed(0)
    untrained_l1 = _l1_on(tiny_dataset, build_generator("senseexpo-s", WINDOW_CELLS))
    common = {"data_dir": str(tiny_dataset), "arch": "senseexpo-s", "batch_size": 4, "lr": 3e-3, "seed": 1, "checkpoint_every": 3, "progress": False, "val_dir": str(tiny_dataset), "val_every": 3, "val_samples": 8}
    with pytest.warns(RuntimeWarning, match="ResNetPL"):
        straight = train(TrainConfig(out=str(tmp_path / "straight.pt"), steps=6, **common))
    model, meta = load_checkpoint(straight.checkpoint)
    assert straight.step == 6 and meta["extra"]["step"] == 6
    assert meta["extra"]["resnet_pl"] is False and meta["arch"] == "senseexpo_net"
    assert [h["step"] for h in meta["extra"]["validation"]] == [3, 6]
    assert _l1_on(tiny_dataset, model) < untrained_l1 - 0.02
    assert load_checkpoint(best_path(straight.checkpoint))[1]["extra"]["selected"].startswith("best validation PSNR")

    interrupted = train(TrainConfig(out=str(tmp_path / "resumed.pt"), steps=3, **common))
    assert interrupted.step == 3 and resume_path(tmp_path / "resumed.pt").is_file()
    resumed = train(TrainConfig(out=str(tmp_path / "resumed.pt"), steps=6, **common))
    assert resumed.step == 6 and [h["step"] for h in resumed.history] == [3, 6]
    a, b = torch.load(straight.checkpoint, weights_only=True), torch.load(resumed.checkpoint, weights_only=True)
    for name, tensor in a["state_dict"].items():
        assert torch.equal(tensor, b["state_dict"][name]), name
    state_a = torch.load(resume_path(straight.checkpoint), weights_only=True)
    state_b = torch.load(resume_path(resumed.checkpoint), weights_only=True)
    for name, tensor in state_a["discriminator"].items():
        assert torch.equal(tensor, state_b["discriminator"][name]), name


def test_floor_subsets_are_disjoint_and_cover_the_split(data_root):
    floors = split_maps("train", data_root)
    subsets = [floor_subset(floors, f"{k}/3") for k in range(3)]
    names = [{str(p) for p in subset} for subset in subsets]
    assert all(len(n) >= len(floors) // 3 for n in names)
    assert not (names[0] & names[1]) and not (names[0] & names[2]) and not (names[1] & names[2])
    assert set().union(*names) == {str(p) for p in floors}
    assert floor_subset(list(reversed(floors)), "1/3") == subsets[1]  # by name, not by the order given
    for bad in ("3/3", "1", "a/b", "0/1"):
        with pytest.raises(ConfigError, match="floor subset"):
            floor_subset(floors, bad)


@pytest.mark.filterwarnings("ignore:training without the ResNetPL")
def test_init_from_fine_tunes_the_given_checkpoint(tiny_dataset, tmp_path):
    torch.manual_seed(123)
    start = save_checkpoint(tmp_path / "start.pt", build_generator("senseexpo-s", WINDOW_CELLS))
    common = {"data_dir": str(tiny_dataset), "arch": "senseexpo-s", "steps": 1, "batch_size": 2, "lr": 1e-12, "adv_weight": 0.0,
              "bce_weight": 1.0, "progress": False}
    tuned = train(TrainConfig(out=str(tmp_path / "tuned.pt"), init_from=str(start), **common))
    fresh = train(TrainConfig(out=str(tmp_path / "fresh.pt"), **common))
    a, b, c = (torch.load(p, weights_only=True)["state_dict"] for p in (start, tuned.checkpoint, fresh.checkpoint))
    conv = next(name for name, tensor in a.items() if tensor.ndim == 4)
    assert torch.allclose(a[conv], b[conv], atol=1e-6) and not torch.allclose(a[conv], c[conv], atol=1e-3)
    with pytest.raises(ConfigError, match="init_from"):
        train(TrainConfig(out=str(tmp_path / "x.pt"), init_from=str(tmp_path / "missing.pt"), **common))
    with pytest.raises(PredictorError, match="architecture"):
        train(TrainConfig(out=str(tmp_path / "y.pt"), init_from=str(start), **{**common, "arch": "unet-s"}))


@pytest.mark.parametrize("arch, transformer, ffc", [
    ("senseexpo-s", True, True), ("senseexpo-transformer-only-s", True, False),
    ("senseexpo-ffc-only-s", False, True), ("senseexpo-backbone-s", False, False),
])
def test_ablation_variants_are_trainable_architectures(arch, transformer, ffc):
    model = build_generator(arch, WINDOW_CELLS)
    assert (model.config.use_transformer, model.config.use_ffc, model.config.size) == (transformer, ffc, "S")
    assert model.config.window_cells == WINDOW_CELLS


@pytest.mark.filterwarnings("ignore:training without the ResNetPL")
def test_bad_inputs_raise_clear_errors(tiny_dataset, tmp_path):
    with pytest.raises(ConfigError, match="unknown architecture 'resnet-s'"):
        TrainConfig(data_dir=str(tiny_dataset), out=str(tmp_path / "x.pt"), arch="resnet-s")
    with pytest.raises(ConfigError, match="batch_size"):
        TrainConfig(data_dir=str(tiny_dataset), out=str(tmp_path / "x.pt"), batch_size=0)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(PredictorError, match="cannot be read"):
        make_predictor(str(garbage))
    unet_path = save_checkpoint(tmp_path / "unet.pt", build_generator("unet-s", WINDOW_CELLS))
    with pytest.raises(PredictorError, match="expected 'senseexpo_net'"):
        load_checkpoint(unet_path, expected_arch="senseexpo_net")
    # a resume state of another architecture is refused, not silently mixed in
    train(TrainConfig(data_dir=str(tiny_dataset), out=str(tmp_path / "mixed.pt"), arch="senseexpo-s", steps=1, batch_size=2, progress=False))
    with pytest.raises(PredictorError, match="resume state .* is of architecture 'senseexpo-s', not 'unet-s'"):
        train(TrainConfig(data_dir=str(tiny_dataset), out=str(tmp_path / "mixed.pt"), arch="unet-s", steps=2, batch_size=2, progress=False))
    with pytest.raises(Exception, match="manifest.json"):
        WindowDataset(tmp_path)
    assert train_main(["--data", str(tiny_dataset)]) == 2


def test_eval_cli_writes_a_table(tiny_dataset, tmp_path, capsys):
    prefix = tmp_path / "table"
    assert eval_main(["--checkpoints", "smoothing", "none", "--data", str(tiny_dataset), "--out", str(prefix), "--no-perceptual"]) == 0
    table = (tmp_path / "table.md").read_text()
    assert "| smoothing |" in table and "| none |" in table
    rows = (tmp_path / "table.csv").read_text().splitlines()
    assert rows[0].startswith("predictor,params,samples,psnr,ssim") and len(rows) == 3
    smoothing_psnr, none_psnr = (float(r.split(",")[3]) for r in rows[1:])
    assert smoothing_psnr > none_psnr  # the Gaussian vote fills beam gaps the uniform prior leaves at 0.5
    assert eval_main(["--checkpoints", "no-such-predictor", "--data", str(tiny_dataset), "--no-perceptual"]) == 2
    assert "unknown predictor" in capsys.readouterr().err


def test_dataset_cli_writes_a_manifest(data_root, tmp_path):
    out = tmp_path / "hx"
    assert dataset_main(["--split", "houseexpo", "--samples", "4", "--window-cells", "64", "--seed", "5", "--out", str(out), "--data-root", str(data_root), "--no-progress"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["split"] == "houseexpo" and manifest["samples"] == 4 and manifest["seed"] == 5 and manifest["resolution_m"] == 0.1
    assert set(manifest["floors_used"]) <= {p.stem for p in list_collection("houseexpo", data_root)}
    assert dataset_main(["--split", "train", "--samples", "0", "--out", str(tmp_path / "none"), "--data-root", str(data_root)]) == 2


@pytest.mark.filterwarnings("ignore:training without the ResNetPL")
def test_training_refuses_datasets_drawn_from_kth_test_floors(data_root, tmp_path):
    test_floor = list_collection("kth", data_root)[0]
    drawn = tmp_path / "from-test"
    generate_dataset([test_floor], drawn, samples=2, seed=0, split="test", window_cells=WINDOW_CELLS)
    with pytest.raises(ConfigError, match=f"KTH test floors .*{test_floor.name}.*refusing it for training"):
        train(TrainConfig(data_dir=str(drawn), out=str(tmp_path / "x.pt"), steps=1, progress=False))
    manifest = json.loads((drawn / "manifest.json").read_text())
    manifest["split"] = "custom"  # relabelled by hand: the floors still give it away
    (drawn / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ConfigError, match=test_floor.name):
        train(TrainConfig(data_dir=str(drawn), out=str(tmp_path / "x.pt"), steps=1, progress=False))
    assert train_main(["--data", str(drawn), "--out", str(tmp_path / "x.pt"), "--steps", "1", "--no-progress"]) == 2
    assert not (tmp_path / "x.pt").exists()


def test_dataset_cli_names_the_floors_it_could_not_use(data_root, tmp_path, capsys):
    bad = data_root / "kth" / "xml" / "A0043003" / "50045944.xml"  # <Scale RealDistance="-1">
    good = kth_xml_training_floors(data_root)[0]
    root = tmp_path / "root"
    for floor in (bad, good):
        (root / "kth" / "xml" / floor.parent.name).mkdir(parents=True, exist_ok=True)
        (root / "kth" / "xml" / floor.parent.name / floor.name).symlink_to(floor)
    (root / "kth" / "grids").symlink_to(data_root / "kth" / "grids")
    out = tmp_path / "ds"
    assert dataset_main(["--split", "train", "--samples", "40", "--window-cells", "64", "--seed", "0", "--out", str(out),
                         "--data-root", str(root), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "1 unusable floor(s) skipped" in printed and "50045944.xml" in printed and "RealDistance" in printed
    assert list(read_manifest(out)["unusable_floors"]) == [str(root / "kth" / "xml" / "A0043003" / "50045944.xml")]
