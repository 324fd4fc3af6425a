"""``benchmarks/calibration_folds.py``: a LaMa-S member's unseen floors split in halves, each scored with the other's
temperature, on real KTH XML training floors and the shipped member; datasets that may hold test floors are refused."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.research.calibration import unobserved_mask
from senseexpo_gym.research.dataset import DriverConfig, WindowDataset, floor_name, generate_dataset, split_maps, unpack_samples

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import calibration_folds  # noqa: E402

MEMBER = "lama-s-subset-0"  # trained on floor subset 0/3: every third training floor by name, from the first


def not_free_share(data_dir: Path, floor: str) -> float:
    """The share of unobserved cells not free over the windows of one floor, straight from the dataset's shards."""
    dataset = WindowDataset(data_dir)
    windows, labels = unpack_samples(dataset.windows_bits[:], dataset.labels_bits[:], dataset.window_cells)
    on_floor = np.array(calibration_folds.window_floors(data_dir)) == floor
    mask = unobserved_mask(windows[on_floor])
    return float(labels[on_floor][mask].mean())


def test_each_half_of_the_unseen_floors_is_scored_with_the_other_halfs_temperature(tmp_path, data_root, one_torch_thread):
    ordered = sorted(split_maps("train", data_root), key=lambda p: (floor_name(p), str(p)))
    seen, *unseen = [floor_name(p) for p in ordered[:3]]  # the first is in subset 0/3, the next two are not
    data = tmp_path / "ds"
    generate_dataset(ordered[:3], data, samples=12, seed=3, split="train", shard_samples=12, driver=DriverConfig(samples_per_episode=2))
    floors = calibration_folds.window_floors(data)
    assert set(floors) == {seen, *unseen}  # the seed draws episodes on all three floors
    rows = calibration_folds.member_rows(MEMBER, data, floors, 10**7, np.random.default_rng(0))
    assert [(r["direction"], r["scored_floors"]) for r in rows] == [("A->B", 1), ("B->A", 1)]
    # half A is the first unseen floor by name, half B the second; A->B scores B
    assert rows[0]["not_free_scored"] == pytest.approx(not_free_share(data, unseen[1]), abs=1e-6)
    assert rows[1]["not_free_scored"] == pytest.approx(not_free_share(data, unseen[0]), abs=1e-6)
    assert rows[0]["not_free_seen"] == pytest.approx(not_free_share(data, seen), abs=1e-6)
    assert rows[0]["T_seen"] == rows[1]["T_seen"] > 0 and rows[0]["T_unseen"] != rows[1]["T_unseen"]
    for row in rows:
        assert all(0 <= row[key] <= 1 for key in ("ece_raw", "ece_T_seen", "ece_T_unseen"))
    # only the member's own floor: nothing unseen to score, refused with the reason
    own = tmp_path / "own"
    generate_dataset(ordered[:1], own, samples=4, seed=0, split="train", shard_samples=4)
    with pytest.raises(ConfigError, match="two it never saw"):
        calibration_folds.member_rows(MEMBER, own, calibration_folds.window_floors(own), 10**7, np.random.default_rng(0))


def test_a_dataset_that_says_it_is_of_test_floors_is_refused_before_any_work(tmp_path, data_root, capsys):
    ordered = sorted(split_maps("train", data_root), key=lambda p: (floor_name(p), str(p)))
    data = tmp_path / "ds"
    generate_dataset(ordered[:1], data, samples=2, seed=0, split="train", shard_samples=2)
    manifest = json.loads((data / "manifest.json").read_text())
    (data / "manifest.json").write_text(json.dumps({**manifest, "split": "test"}))
    assert calibration_folds.main(["--data", str(data), "--members", MEMBER]) == 2
    assert "refusing it for calibration_folds" in capsys.readouterr().err
