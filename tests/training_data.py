"""Small window datasets for the training, recipe and promotion tests."""

from __future__ import annotations

from pathlib import Path


def training_windows(tmp_path_factory, data_root: Path, name: str, floor_index: int, samples: int, seed: int,
                     window_cells: int, shard_samples: int | None = None) -> Path:
    """A small window dataset drawn from one KTH XML training floor (``senseexpo-dataset``'s generator), in a fresh
    temporary folder: the training, recipe and promotion tests' data."""
    from senseexpo_gym.loaders.collections import kth_xml_training_floors
    from senseexpo_gym.research.dataset import generate_dataset

    floor = kth_xml_training_floors(data_root)[floor_index]
    out = tmp_path_factory.mktemp(name) / "ds"
    generate_dataset([floor], out, samples=samples, seed=seed, split="train", window_cells=window_cells,
                     shard_samples=shard_samples or samples)
    return out
