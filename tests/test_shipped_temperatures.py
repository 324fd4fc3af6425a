"""The shipped temperatures record: fitted on the shipped checkpoints (by content hash), on windows that regenerate, by a command.

``predictors/weights/temperatures.json`` names, per shipped checkpoint, its temperature, the SHA-256 of
the checkpoint it was fitted on and the validation windows used; ``senseexpo-calibrate --update-shipped``
re-fits it. A retrained checkpoint with a stale temperature must fail here, and at load time.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest
import torch

from senseexpo_gym.atomic import content_sha256
from senseexpo_gym.errors import PredictorError
from senseexpo_gym.loaders.splits import KTH_TEST_FLOORS
from senseexpo_gym.predictors import calibrated, pretrained
from senseexpo_gym.predictors.calibrated import CALIBRATED_SUFFIX, read_temperature_record, shipped_temperature
from senseexpo_gym.predictors.registry import make_predictor, registered_predictors
from senseexpo_gym.research.calibration import dataset_identity, fit_predictor_temperature, round_temperature
from senseexpo_gym.research.cli import calibrate_main, dataset_main
from senseexpo_gym.research.dataset import generate_dataset, split_maps

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def record() -> dict:
    return read_temperature_record()


@pytest.fixture(scope="module")
def small_validation_set(data_root, tmp_path_factory) -> Path:
    """6 real 64-cell windows from three KTH XML training floors."""
    out = tmp_path_factory.mktemp("val") / "ds"
    generate_dataset(split_maps("train", data_root)[:3], out, samples=6, seed=21, split="train", window_cells=64)
    return out


def stale_copy(record: dict, tmp_path: Path, name: str, **changes) -> Path:
    """The shipped record with ``changes`` applied to the entry of ``name``, written to tmp."""
    entries = {**record["temperatures"], name: {**record["temperatures"][name], **changes}}
    path = tmp_path / "temperatures.json"
    path.write_text(json.dumps({**record, "temperatures": entries}))
    return path


def test_every_shipped_temperature_was_fitted_on_the_shipped_checkpoint(record):
    entries = record["temperatures"]
    assert set(entries) == {"senseexpo-s", "unet-s", "lama-s"}
    for name, entry in entries.items():
        filename, _ = pretrained.PRETRAINED[name]
        assert entry["checkpoint"] == filename, name
        assert entry["checkpoint_sha256"] == content_sha256(pretrained.pretrained_checkpoint_path(name)), (
            f"{name}: the shipped temperature was fitted on other weights; re-fit with {calibrated.UPDATE_COMMAND}")
        assert entry["temperature"] == round_temperature(entry["fitted_temperature"]) == shipped_temperature(name)
        assert entry["nll_after"] < entry["nll_before"], name  # the fit lowered the NLL it minimised
        assert entry["data"]["split"] == "train" and entry["data"]["windows"] == entry["data"]["dataset_samples"] == 1024
        assert name + CALIBRATED_SUFFIX in registered_predictors()
        assert make_predictor(name + CALIBRATED_SUFFIX).temperature == entry["temperature"]


def test_the_validation_windows_regenerate_from_the_recorded_command(record, data_root, tmp_path):
    """The windows every temperature was fitted on come back, byte for byte, from the command the record names."""
    (data,) = {json.dumps(entry["data"], sort_keys=True) for entry in record["temperatures"].values()}  # one set for all three
    data = json.loads(data)
    words = shlex.split(data["generated_by"])
    assert words[:3] == ["senseexpo-dataset", "--split", "train"]
    out = tmp_path / data["name"]
    assert dataset_main([*words[1:], "--data-root", str(data_root), "--out", str(out), "--no-progress"]) == 0
    regenerated = dataset_identity(out)
    assert regenerated["windows_sha256"] == data["windows_sha256"]
    assert {k: regenerated[k] for k in ("split", "seed", "dataset_samples", "windows")} == {k: data[k] for k in ("split", "seed", "dataset_samples", "windows")}
    floors = json.loads((out / "manifest.json").read_text())["floors_used"]
    assert len(floors) == data["floors_used"] and not set(floors) & KTH_TEST_FLOORS


def test_a_temperature_fitted_on_other_weights_is_refused(record, tmp_path, monkeypatch):
    other = "0" * 64
    monkeypatch.setattr(calibrated, "temperatures_record_path", lambda: stale_copy(record, tmp_path, "unet-s", checkpoint_sha256=other))
    with pytest.raises(PredictorError, match=f"unet-s.*fitted on checkpoint sha256 {other}.*re-fit it with 'senseexpo-calibrate --update-shipped"):
        make_predictor("unet-s-calibrated")
    make_predictor("senseexpo-s-calibrated")  # the other entries still load
    monkeypatch.setattr(calibrated, "temperatures_record_path", lambda: stale_copy(record, tmp_path, "unet-s", checkpoint="unet_s_v2.pt"))
    with pytest.raises(PredictorError, match="fitted on 'unet_s_v2.pt', but 'unet-s' ships 'unet_s.pt'"):
        make_predictor("unet-s-calibrated")


def test_a_retrained_checkpoint_keeps_no_stale_temperature(tmp_path, monkeypatch):
    """Weights changed under the record (a retrained checkpoint saved over the shipped file) are refused by hash."""
    shipped = pretrained.pretrained_checkpoint_path("unet-s")
    retrained = tmp_path / shipped.name
    checkpoint = torch.load(shipped, map_location="cpu", weights_only=True)
    state = checkpoint["state_dict"]
    first = next(k for k, v in state.items() if v.is_floating_point())
    state[first] = state[first] + 1e-3
    torch.save(checkpoint, retrained)
    monkeypatch.setattr(pretrained, "pretrained_checkpoint_path", lambda name: retrained if name == "unet-s" else shipped)
    with pytest.raises(PredictorError, match=f"the shipped unet_s.pt is sha256 {content_sha256(retrained)} \\(retrained\\?\\)"):
        make_predictor("unet-s-calibrated")


def test_update_shipped_refits_one_entry_of_a_record_on_a_validation_set(record, small_validation_set, tmp_path, capsys):
    target = tmp_path / "record.json"
    argv = ["--update-shipped", "--checkpoints", "unet-s", "--data", str(small_validation_set), "--record", str(target)]
    assert calibrate_main(argv) == 0
    written = json.loads(target.read_text())
    entry = written["temperatures"]["unet-s"]
    fit = fit_predictor_temperature(pretrained.load_pretrained("unet-s"), small_validation_set)
    assert entry["fitted_temperature"] == fit.temperature and entry["temperature"] == round_temperature(fit.temperature)
    assert entry["checkpoint_sha256"] == content_sha256(pretrained.pretrained_checkpoint_path("unet-s"))
    assert entry["data"]["windows_sha256"] == dataset_identity(small_validation_set)["windows_sha256"] and entry["data"]["windows"] == 6
    assert entry["command"] == "senseexpo-calibrate " + " ".join(shlex.quote(a) for a in argv)
    assert {k: v for k, v in written["temperatures"].items() if k != "unet-s"} == {k: v for k, v in record["temperatures"].items() if k != "unet-s"}
    printed = capsys.readouterr().out
    assert f"unet-s: T {record['temperatures']['unet-s']['temperature']:g} -> {entry['temperature']:g}" in printed and "same checkpoint" in printed


def test_update_shipped_refuses_a_test_split_and_keeps_the_record(small_validation_set, tmp_path, capsys):
    test_like = tmp_path / "test_like"
    test_like.mkdir()
    for file in small_validation_set.iterdir():
        (test_like / file.name).write_bytes(file.read_bytes())
    manifest = json.loads((test_like / "manifest.json").read_text())
    (test_like / "manifest.json").write_text(json.dumps({**manifest, "split": "test"}))
    target = tmp_path / "record.json"
    target.write_text(json.dumps(read_temperature_record()))
    before = target.read_bytes()
    assert calibrate_main(["--update-shipped", "--data", str(test_like), "--record", str(target)]) == 2
    assert "refusing it for fitting temperatures" in capsys.readouterr().err
    assert target.read_bytes() == before
    assert calibrate_main(["--update-shipped", "--checkpoints", "smoothing", "--data", str(small_validation_set), "--record", str(target)]) == 2
    assert "not among them: 'smoothing'" in capsys.readouterr().err


@pytest.mark.parametrize("content, message", [
    ("{", "is not valid JSON"),
    (json.dumps({"format": "other"}), "not a 'senseexpo_gym.shipped_temperatures' record"),
    (json.dumps({"format": "senseexpo_gym.shipped_temperatures", "format_version": 1, "temperatures": {"unet-s": {"temperature": 2.0}}}),
     "the entry of 'unet-s' lacks fitted_temperature"),
])
def test_a_malformed_record_is_named_with_what_is_wrong(tmp_path, content, message):
    path = tmp_path / "temperatures.json"
    path.write_text(content)
    with pytest.raises(PredictorError, match=f"{path}.*{message}|{message}"):
        read_temperature_record(path)
