"""The env's incremental metrics equal the whole-map reference (the definitions) at every step of real episodes.

:func:`senseexpo_gym.metrics.reference_metrics` recounts every set from whole maps with plain
numpy and shares no code with :class:`~senseexpo_gym.metrics.ExplorationMetrics`; counts must be
equal exactly, the measures to 1e-12, and every measure must stay in [0, 1].
"""

from __future__ import annotations

from dataclasses import asdict
from fractions import Fraction

import gymnasium as gym
import numpy as np
import pytest

import senseexpo_gym  # noqa: F401  (registers the env ids)
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from senseexpo_gym.evaluation.runner import PolicySpec, make_episode_policy
from senseexpo_gym.metrics import (
    METRIC_NAMES, ExplorationMetrics, ReferenceMetrics, reference_evaluation_region, reference_metrics,
)
from senseexpo_gym.policies import POLICY_NAMES

STEPS = 300


@pytest.fixture(autouse=True)
def _data_env(data_root, monkeypatch):
    monkeypatch.setenv("SENSEEXPO_DATA", str(data_root))


# ---------------------------------------------------------------------- a map small enough to count by hand
def tiny_room() -> OccupancyGrid:
    """3 x 5 cells: a row of three free cells (the coverage region) walled in; every cell is in R."""
    cells = np.full((3, 5), OCCUPIED, np.uint8)
    cells[1, 1:4] = FREE
    return OccupancyGrid(cells, 0.1, name="tiny")


def both(grid: OccupancyGrid, observed: np.ndarray, predicted: np.ndarray) -> tuple[dict, ReferenceMetrics]:
    """(incremental counts after a reset, reference counts) for the given maps."""
    tracker = ExplorationMetrics(grid)
    tracker.reset(observed, predicted.astype(np.float32))
    return asdict(tracker.counts()), reference_metrics(grid, observed, predicted.astype(np.float32))


def test_hand_counted_measures_on_a_tiny_room_including_the_iou_after_a_reset():
    grid = tiny_room()
    unknown = np.full(grid.shape, UNKNOWN, np.uint8)
    # Nothing observed, prior 0.5 everywhere: P = every cell, so IoU = |G| / |R| = 12 / 15. The old
    # counters forgot |G| in the union after a reset and reported 12 / 3 = 4.
    counts, ref = both(grid, unknown, np.full(grid.shape, 0.5))
    assert counts == ref.counts
    assert ref.counts["region_cells"] == 15 and ref.counts["coverage_cells"] == 3
    assert ref.values["occupied_iou"] == Fraction(12, 15)
    assert ref.values["coverage"] == ref.values["map_coverage"] == ref.values["map_accuracy"] == 0
    # Nothing predicted occupied: the union is still the 12 ground-truth walls.
    counts, ref = both(grid, unknown, np.zeros(grid.shape))
    assert counts == ref.counts and ref.counts["occupied_union_cells"] == 12 and ref.values["occupied_iou"] == 0
    assert ref.values["map_coverage"] == 1 and ref.values["map_accuracy"] == 1  # all 3 free cells certain free
    assert ref.values["prediction_accuracy"] == Fraction(3, 15)  # the 12 walls are certain free: wrong
    # One free cell observed, one predicted obstacle (certain, wrong), one uncertain; walls predicted 0.95.
    observed = unknown.copy()
    observed[1, 1] = FREE
    predicted = np.full(grid.shape, 0.95)
    predicted[1, 1], predicted[1, 2], predicted[1, 3] = 0.0, 0.97, 0.5
    counts, ref = both(grid, observed, predicted)
    assert counts == ref.counts
    assert ref.values["coverage"] == Fraction(1, 3)
    assert ref.values["map_coverage"] == Fraction(2, 3)
    assert ref.values["map_accuracy"] == Fraction(1, 2)
    assert ref.values["correct_map_coverage"] == Fraction(1, 3)
    assert ref.values["prediction_accuracy"] == Fraction(13, 14)
    assert ref.values["occupied_iou"] == Fraction(12, 14)  # P = the 12 walls + the cells at 0.97 and 0.5


def test_observed_class_overrides_the_prediction():
    """The fused class of an observed cell is its observed class, whatever ``predicted`` holds there."""
    grid = tiny_room()
    observed = np.full(grid.shape, UNKNOWN, np.uint8)
    observed[1, 1:4] = FREE
    predicted = np.full(grid.shape, 0.5, np.float32)
    predicted[1, 1:4] = 0.99  # stale: the belief writes 0.0 there, the definition must not depend on it
    counts, ref = both(grid, observed, predicted)
    assert counts == ref.counts
    assert ref.values["map_coverage"] == 1 and ref.values["map_accuracy"] == 1 and ref.values["correct_map_coverage"] == 1


# ---------------------------------------------------------------------- real episodes, every step
# Every policy on KTH and on MRPB floors, each with the learned SenseExpoNet-S and with the
# smoothing predictor; the seed picks the floor (KTH seed 2 draws 50010536_PLAN3, whose start
# every policy gives up after ~8 steps, so KTH uses seeds 0, 1 and 3).
SEEDS = {"SenseExpo-KTH-v0": (0, 1, 3), "SenseExpo-MRPB-v0": (0, 1, 2, 3)}
CASES = [
    (env_id, policy, predictor, SEEDS[env_id][(i + j) % len(SEEDS[env_id])])
    for env_id in SEEDS
    for i, policy in enumerate(POLICY_NAMES)
    for j, predictor in enumerate(("senseexpo-s", "smoothing"))
]


@pytest.mark.parametrize("env_id,policy_name,predictor,seed", CASES, ids=[f"{c[0]}-{c[1]}-{c[2]}-seed{c[3]}" for c in CASES])
def test_incremental_metrics_equal_the_reference_at_every_step(env_id, policy_name, predictor, seed, one_torch_thread):
    env = gym.make(env_id, predictor=predictor, max_steps=STEPS)
    try:
        observation, info = env.reset(seed=seed)
        inner = env.unwrapped
        region = reference_evaluation_region(inner.grid)
        assert np.array_equal(region, inner._metrics.evaluation_region), "the reference and the counters disagree on R"
        policy = make_episode_policy(PolicySpec(policy_name), env)
        policy.reset(seed)
        steps = 0
        while True:
            check_step(inner, info, region)
            if info["step"] >= STEPS:
                break
            action = policy.act(observation, info)
            if policy.done:
                break
            observation, _, terminated, truncated, info = env.step(action)
            steps += 1
            if terminated or truncated:
                check_step(inner, info, region)
                break
        assert steps >= 20, f"{env_id} {policy_name}: only {steps} steps were checked"
        assert info["coverage"] > 0
        if predictor == "senseexpo-s" and info["coverage"] < 1.0:  # (a fast policy may see every cell: nothing left to predict)
            assert info["map_coverage"] > info["coverage"], "the learned predictor should have made unobserved cells certain"
    finally:
        env.close()


def check_step(inner, info: dict, region: np.ndarray) -> None:
    """The env's counts equal the reference exactly and its measures equal the exact fractions; all in [0, 1]."""
    ref = reference_metrics(inner.grid, inner._belief.observed, inner._belief.predicted, region=region)
    step = info["step"]
    assert asdict(inner._metrics.counts()) == ref.counts, f"T={step}"
    for name in METRIC_NAMES:
        value = info[name]
        assert 0.0 <= value <= 1.0, f"T={step}: {name} = {value}"
        assert value == pytest.approx(float(ref.values[name]), abs=1e-12), f"T={step}: {name}"
    assert info["coverage"] <= info["map_coverage"], f"T={step}: observed cells are certain"
    assert info["correct_map_coverage"] <= info["map_coverage"], f"T={step}"
    assert info["correct_map_coverage"] == pytest.approx(info["map_coverage"] * info["map_accuracy"], abs=1e-12), f"T={step}"
