"""The procedural maps shipped in maps/ load and equal what the generator makes today."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from senseexpo_gym.generators import generate_floor_plan
from senseexpo_gym.loaders import load_map

MAPS_DIR = Path(__file__).resolve().parents[1] / "maps"
SHIPPED = sorted(MAPS_DIR.glob("*.yaml"))


def test_maps_are_shipped():
    assert len(SHIPPED) >= 4


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_map_matches_generator(path):
    preset, seed = path.stem.rsplit("-", 1)
    shipped = load_map(path, resolution_m=0.1)
    generated = generate_floor_plan(int(seed), preset)
    assert np.array_equal(shipped.cells, generated.cells), "maps/ is stale: run python maps/regenerate.py"
    assert shipped.resolution_m == generated.resolution_m
    assert shipped.start_poses == generated.start_poses
