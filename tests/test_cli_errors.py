"""Every CLI refuses bad input with ONE line on stderr naming the problem, and exit status 2 -- never a traceback.

Bad flags and values, missing files, a file of the wrong type (a PNG given as a checkpoint, a
dataset folder or a config), an empty map list, an output folder that cannot be written and a
full disk, for each of the five ``senseexpo-*`` CLIs. The mains run in-process; no case runs an
exploration episode or a training step.
"""

from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path

import pytest

from senseexpo_gym.cli_common import OneLineArgumentParser, fail, require_writable_folder, run_main
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.evaluation.cli import main as bench_main
from senseexpo_gym.loaders import kth_xml_training_floors
from senseexpo_gym.research.cli import calibrate_main, dataset_main, eval_main, train_main
from senseexpo_gym.research.dataset import generate_dataset

CLIS = {
    "senseexpo-bench": bench_main,
    "senseexpo-dataset": dataset_main,
    "senseexpo-train": train_main,
    "senseexpo-eval-predictor": eval_main,
    "senseexpo-calibrate": calibrate_main,
}
#: Bench flags that keep a case cheap: one policy, no learned predictor, no progress bar.
BENCH = ["--policies", "nearest_frontier", "--predictor", "none", "--no-progress"]


@pytest.fixture(scope="module")
def files(data_root, tmp_path_factory) -> dict[str, Path]:
    """Real inputs for the cases: a HouseExpo PNG, PNG bytes named .pt, broken configs, empty folders, a tiny dataset."""
    root = tmp_path_factory.mktemp("cli_errors")
    png = sorted((data_root / "houseexpo" / "png_100px_per_m").glob("*.png"))[0]
    png_as_pt = root / "image.pt"
    png_as_pt.write_bytes(png.read_bytes())
    empty = root / "empty"
    empty.mkdir()
    no_maps = root / "no_maps"
    (no_maps / "houseexpo" / "png_100px_per_m").mkdir(parents=True)
    text_config = root / "notes.txt"
    text_config.write_text("train for a while with a small learning rate\n")
    bad_yaml = root / "config.yaml"
    bad_yaml.write_text("steps: [1, 2\nlr: 0.1\n")
    dataset = root / "dataset"
    generate_dataset([kth_xml_training_floors(data_root)[0]], dataset, samples=2, seed=0, split="train", window_cells=64)
    return {"maps": data_root, "png": png, "png_as_pt": png_as_pt, "empty": empty, "no_maps": no_maps,
            "text_config": text_config, "bad_yaml": bad_yaml, "ds": dataset}


def run_cli(name: str, argv: list[str]) -> int:
    """The exit status of CLI ``name`` run in-process on ``argv`` (argparse's SystemExit included)."""
    try:
        return CLIS[name](argv)
    except SystemExit as exit_:
        return exit_.code


def assert_one_line_error(capsys, status: int, fragment: str) -> str:
    """Exit status 2, stderr exactly one non-empty line holding ``fragment``, no traceback; returns the line."""
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert status == 2, err
    assert len(lines) == 1 and lines[0].strip(), err
    assert "Traceback" not in err
    assert fragment in lines[0], lines[0]
    return lines[0]


CASES = [
    # senseexpo-bench
    ("senseexpo-bench", ["--no-such-flag"], "unrecognized arguments: --no-such-flag"),
    ("senseexpo-bench", ["--max-steps", "abc"], "argument --max-steps: invalid int value: 'abc'"),
    ("senseexpo-bench", ["--policies", "nope"], "argument --policies: invalid choice: 'nope'"),
    ("senseexpo-bench", ["--maps"], "argument --maps: expected at least one argument"),
    ("senseexpo-bench", ["--maps", "{empty}", *BENCH], "map folder {empty} is empty"),
    ("senseexpo-bench", ["--maps", "procedural:house:0", *BENCH], "no map to run on"),
    ("senseexpo-bench", ["--maps", "/no/such/map.png", *BENCH], "'/no/such/map.png'"),
    ("senseexpo-bench", ["--maps", "{png}", "--policies", "nearest_frontier", "--predictor", "{png_as_pt}"], "checkpoint {png_as_pt} cannot be read"),
    ("senseexpo-bench", ["--maps", "{png}", "--policies", "nearest_frontier", "--predictor", "{png}"], "unknown predictor '{png}'"),
    ("senseexpo-bench", ["--maps", "{png}", "--predictor", "/no/such.pt", "--policies", "nearest_frontier"], "checkpoint /no/such.pt does not exist"),
    ("senseexpo-bench", ["--maps", "{png}", "--predictor", "none", "--policies", "mapex", "--mapex-predictor", "smoothing", "{png_as_pt}"],
     "checkpoint {png_as_pt} cannot be read"),
    ("senseexpo-bench", ["--maps", "{png}", *BENCH, "--workers", "0"], "workers = 0"),
    ("senseexpo-bench", ["--maps", "{png}", *BENCH, "--env-id", "NoSuchEnv-v0"], "--env-id 'NoSuchEnv-v0'"),
    ("senseexpo-bench", ["--maps", "{png}", *BENCH, "--reference", "senseexpo_frontier"], "--reference senseexpo_frontier: not one of the policies"),
    ("senseexpo-bench", ["--maps", "{png}", *BENCH, "--out", "{png_as_pt}"], "output folder {png_as_pt} is a file, not a folder"),
    # senseexpo-dataset
    ("senseexpo-dataset", [], "the following arguments are required: --split"),
    ("senseexpo-dataset", ["--split", "train", "--bogus"], "unrecognized arguments: --bogus"),
    ("senseexpo-dataset", ["--split", "nope"], "argument --split: invalid choice: 'nope'"),
    ("senseexpo-dataset", ["--split", "train", "--samples", "abc"], "argument --samples: invalid int value: 'abc'"),
    ("senseexpo-dataset", ["--split", "houseexpo"], "--samples is required"),
    ("senseexpo-dataset", ["--split", "houseexpo", "--samples", "2", "--data-root", "/no/such/dir"], "data root /no/such/dir is not a folder"),
    ("senseexpo-dataset", ["--split", "houseexpo", "--samples", "2", "--data-root", "{png}"], "data root {png} is not a folder"),
    ("senseexpo-dataset", ["--split", "houseexpo", "--samples", "2", "--data-root", "{no_maps}"], "collection 'houseexpo': no *.png under {no_maps}"),
    ("senseexpo-dataset", ["--split", "train", "--samples", "2", "--data-root", "{empty}"], "collection 'kth-xml': folder {empty}/kth/xml not found"),
    ("senseexpo-dataset", ["--split", "houseexpo", "--samples", "2", "--data-root", "{maps}", "--floor-subset", "3"], "floor subset '3' must be K/N"),
    ("senseexpo-dataset", ["--split", "houseexpo", "--samples", "2", "--data-root", "{maps}", "--out", "{png_as_pt}"], "output folder {png_as_pt} is a file"),
    ("senseexpo-dataset", ["--split", "houseexpo", "--samples", "0", "--data-root", "{maps}", "--out", "{out}"], "samples must be an int >= 1, got 0"),
    # senseexpo-train
    ("senseexpo-train", ["--bogus"], "unrecognized arguments: --bogus"),
    ("senseexpo-train", ["--steps", "abc"], "argument --steps: invalid int value: 'abc'"),
    ("senseexpo-train", ["--lr", "fast"], "argument --lr: invalid float value: 'fast'"),
    ("senseexpo-train", ["--data", "{ds}"], "missing --out"),
    ("senseexpo-train", ["--data", "/no/such/dir", "--out", "{out}/m.pt"], "dataset folder /no/such/dir does not exist"),
    ("senseexpo-train", ["--data", "{png}", "--out", "{out}/m.pt"], "dataset {png} is a file, not a dataset folder"),
    ("senseexpo-train", ["--data", "{empty}", "--out", "{out}/m.pt"], "dataset folder {empty} has no manifest.json"),
    ("senseexpo-train", ["--data", "{ds}", "--val-data", "/no/such", "--out", "{out}/m.pt"], "dataset folder /no/such does not exist"),
    ("senseexpo-train", ["--data", "{ds}", "--init-from", "/no/such.pt", "--out", "{out}/m.pt"], "init_from = '/no/such.pt': no such checkpoint file"),
    ("senseexpo-train", ["--data", "{ds}", "--init-from", "{png_as_pt}", "--out", "{out}/m.pt"], "checkpoint {png_as_pt} cannot be read"),
    ("senseexpo-train", ["--config", "{text_config}"], "training config file {text_config} is not valid JSON"),
    ("senseexpo-train", ["--config", "{bad_yaml}"], "training config file {bad_yaml} is not valid YAML"),
    ("senseexpo-train", ["--config", "{png}"], "training config file {png} is not a text (JSON or YAML) file"),
    ("senseexpo-train", ["--config", "/no/such.yaml"], "training config file /no/such.yaml does not exist"),
    ("senseexpo-train", ["--data", "{ds}", "--out", "{out}/m.pt", "--arch", "nope"], "unknown architecture 'nope'"),
    ("senseexpo-train", ["--data", "{ds}", "--out", "{out}/m.pt", "--steps", "0"], "steps"),
    ("senseexpo-train", ["--data", "{ds}", "--out", "{empty}"], "checkpoint {empty} is a folder"),
    # senseexpo-eval-predictor
    ("senseexpo-eval-predictor", [], "the following arguments are required: --checkpoints, --data"),
    ("senseexpo-eval-predictor", ["--checkpoints", "none", "--data", "{ds}", "--bogus"], "unrecognized arguments: --bogus"),
    ("senseexpo-eval-predictor", ["--checkpoints", "none", "--data", "{ds}", "--limit", "abc"], "argument --limit: invalid int value: 'abc'"),
    ("senseexpo-eval-predictor", ["--checkpoints", "/no/such.pt", "--data", "{ds}"], "checkpoint /no/such.pt does not exist"),
    ("senseexpo-eval-predictor", ["--checkpoints", "none", "{png_as_pt}", "--data", "{ds}"], "checkpoint {png_as_pt} cannot be read"),
    ("senseexpo-eval-predictor", ["--checkpoints", "{png}", "--data", "{ds}"], "unknown predictor '{png}'"),
    ("senseexpo-eval-predictor", ["--checkpoints", "none", "--data", "/no/such/dir", "--no-perceptual"], "dataset folder /no/such/dir does not exist"),
    ("senseexpo-eval-predictor", ["--checkpoints", "none", "--data", "{png}", "--no-perceptual"], "dataset {png} is a file, not a dataset folder"),
    ("senseexpo-eval-predictor", ["--checkpoints", "none", "--data", "{empty}", "--no-perceptual"], "dataset folder {empty} has no manifest.json"),
    ("senseexpo-eval-predictor", ["--checkpoints", "none", "--data", "{ds}", "--fit-data", "{ds}"], "--fit-data and --reliability-figure need --calibration"),
    ("senseexpo-eval-predictor", ["--checkpoints", "none", "--data", "{ds}", "--calibration", "--fit-data", "/no/such"], "dataset folder /no/such does not exist"),
    ("senseexpo-eval-predictor", ["--checkpoints", "{png_as_pt}", "--data", "{ds}", "--calibration"], "checkpoint {png_as_pt} cannot be read"),
    ("senseexpo-eval-predictor", ["--checkpoints", "none", "--data", "{ds}", "--figure", "{empty}"], "--figure {empty} is a folder"),
    # senseexpo-calibrate
    ("senseexpo-calibrate", [], "the following arguments are required: --checkpoints, --data"),
    ("senseexpo-calibrate", ["--checkpoints", "unet-s", "--data", "{ds}", "--bogus"], "unrecognized arguments: --bogus"),
    ("senseexpo-calibrate", ["--checkpoints", "unet-s", "--data", "{ds}", "--limit", "abc"], "argument --limit: invalid int value: 'abc'"),
    ("senseexpo-calibrate", ["--checkpoints", "unet-s", "--data", "/no/such/dir"], "dataset folder /no/such/dir does not exist"),
    ("senseexpo-calibrate", ["--checkpoints", "unet-s", "--data", "{png}"], "dataset {png} is a file, not a dataset folder"),
    ("senseexpo-calibrate", ["--checkpoints", "/no/such.pt", "--data", "{ds}"], "checkpoint /no/such.pt does not exist"),
    ("senseexpo-calibrate", ["--checkpoints", "unet-s", "{png_as_pt}", "--data", "{ds}"], "checkpoint {png_as_pt} cannot be read"),
    ("senseexpo-calibrate", ["--checkpoints", "{png}", "--data", "{ds}"], "unknown predictor '{png}'"),
    ("senseexpo-calibrate", ["--checkpoints", "none", "--data", "{ds}"], "exposes no logits"),
    ("senseexpo-calibrate", ["--checkpoints", "unet-s", "--data", "{ds}", "--out", "{empty}"], "--out {empty} is a folder"),
]


@pytest.mark.parametrize(("cli", "argv", "fragment"), CASES, ids=[f"{c}:{' '.join(a)}" for c, a, _ in CASES])
def test_bad_input_gives_one_line_and_exit_status_2(cli, argv, fragment, files, tmp_path, capsys):
    names = {key: str(value) for key, value in files.items()} | {"out": str(tmp_path / "out")}
    status = run_cli(cli, [token.format(**names) for token in argv])
    line = assert_one_line_error(capsys, status, fragment.format(**names))
    assert line.startswith(f"{cli}: error: ")


@pytest.fixture()
def read_only_folder(tmp_path, monkeypatch) -> Path:
    """An empty folder no file can be created in (as root, whom chmod does not stop, the OS refusal is simulated)."""
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    if os.access(folder, os.W_OK):
        def refuse(*args, dir=None, **kwargs):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(dir))

        monkeypatch.setattr(tempfile, "TemporaryFile", refuse)
    yield folder
    folder.chmod(0o755)


READ_ONLY_CASES = [
    ("senseexpo-bench", ["--maps", "{png}", *BENCH, "--out", "{ro}"], "output folder {ro} is not writable"),
    ("senseexpo-dataset", ["--split", "houseexpo", "--samples", "2", "--data-root", "{maps}", "--out", "{ro}", "--no-progress"],
     "output folder {ro} is not writable"),
    ("senseexpo-train", ["--data", "{ds}", "--out", "{ro}/model.pt", "--steps", "1", "--no-progress"], "checkpoint folder {ro} is not writable"),
    ("senseexpo-eval-predictor", ["--checkpoints", "none", "--data", "{ds}", "--out", "{ro}/table", "--no-perceptual"], "--out folder {ro} is not writable"),
    ("senseexpo-calibrate", ["--checkpoints", "unet-s", "--data", "{ds}", "--out", "{ro}/temperatures.json"], "--out folder {ro} is not writable"),
]


@pytest.mark.parametrize(("cli", "argv", "fragment"), READ_ONLY_CASES, ids=[c for c, _, _ in READ_ONLY_CASES])
def test_a_read_only_output_folder_is_refused_before_any_work(cli, argv, fragment, files, read_only_folder, capsys):
    names = {key: str(value) for key, value in files.items()} | {"ro": str(read_only_folder)}
    status = run_cli(cli, [token.format(**names) for token in argv])
    assert_one_line_error(capsys, status, fragment.format(**names))
    assert list(read_only_folder.iterdir()) == []  # nothing half-written


def test_a_full_disk_while_writing_gives_one_line_naming_the_output(files, tmp_path, monkeypatch, capsys):
    def disk_full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # what a write / fsync on a full disk raises: no file name

    monkeypatch.setattr(os, "fsync", disk_full)
    prefix = tmp_path / "tables" / "table"
    status = run_cli("senseexpo-eval-predictor", ["--checkpoints", "none", "--data", str(files["ds"]), "--out", str(prefix), "--no-perceptual"])
    line = assert_one_line_error(capsys, status, "No space left on device")
    assert str(prefix) in line
    assert list(prefix.parent.iterdir()) == []  # no table, no temp file left behind


def test_os_errors_name_their_file_and_reason(capsys):
    def no_space():
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "/data/out/shard_0003.npz")

    assert run_main("senseexpo-dataset", no_space, output="/data/out") == 2
    assert capsys.readouterr().err == "senseexpo-dataset: error: /data/out/shard_0003.npz: No space left on device\n"

    def denied():
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), "/data/out/run.json")

    assert run_main("senseexpo-bench", denied) == 2
    assert capsys.readouterr().err == "senseexpo-bench: error: /data/out/run.json: Permission denied\n"


def test_the_one_line_formats(capsys, tmp_path):
    parser = OneLineArgumentParser(prog="senseexpo-x")
    parser.add_argument("--steps", type=int)
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args(["--steps", "abc"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err == "senseexpo-x: error: argument --steps: invalid int value: 'abc' (see senseexpo-x --help)\n"
    assert fail("senseexpo-x", "first line\nsecond line") == 2
    assert capsys.readouterr().err == "senseexpo-x: error: first line second line\n"
    assert require_writable_folder(tmp_path / "a" / "b") == tmp_path / "a" / "b" and (tmp_path / "a" / "b").is_dir()
    assert list((tmp_path / "a" / "b").iterdir()) == []  # the probe leaves nothing
    (tmp_path / "a" / "file").write_text("")
    with pytest.raises(ConfigError, match=f"results folder {tmp_path / 'a' / 'file'} is a file, not a folder"):
        require_writable_folder(tmp_path / "a" / "file", "results folder")
