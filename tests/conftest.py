"""Shared fixtures: the real-map data root (``SENSEEXPO_DATA`` or ``../shared/maps``)."""

from __future__ import annotations

import os
from pathlib import Path

# torch with 2 threads on a busy 2-core machine spins 20-40x slower unless OpenMP waits passively.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def _find_data_root() -> Path | None:
    env = os.environ.get("SENSEEXPO_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(REPO_ROOT.parent / "shared" / "maps")
    for candidate in candidates:
        if (candidate / "kth").is_dir():
            return candidate.resolve()
    return None


DATA_ROOT = _find_data_root()


@pytest.fixture(scope="session")
def data_root() -> Path:
    """The real maps; the tests that need them fail loudly when they are absent (they are not optional)."""
    if DATA_ROOT is None:
        pytest.fail("real maps not found: set SENSEEXPO_DATA to the folder holding kth/, houseexpo/, mrpb/ (default ../shared/maps)")
    return DATA_ROOT


@pytest.fixture()
def one_torch_thread():
    """One torch intra-op thread for a test: on the shared 2-core machine 2 OpenMP threads collapse under load."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)

