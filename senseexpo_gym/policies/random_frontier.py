"""Random-frontier baseline: a uniformly drawn observed frontier region, seeded through ``reset(seed)``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from senseexpo_gym.core.completion import open_frontier_goals
from senseexpo_gym.core.frontiers import frontier_mask
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.policies.base import ExplorationPolicy, FrontierGoal, FrontierRegionConfig


@dataclass(frozen=True)
class RandomFrontierConfig(FrontierRegionConfig):
    """Settings of :class:`RandomFrontierPolicy`: ``min_region_cells`` and the shared commitment settings."""


class RandomFrontierPolicy(ExplorationPolicy):
    """Goes to the (snapped) centre of a frontier region drawn uniformly with the policy's seeded generator."""

    name = "random_frontier"
    reads_prediction = False

    def __init__(self, config: RandomFrontierConfig | None = None) -> None:
        super().__init__(config or RandomFrontierConfig())

    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        candidates = open_frontier_goals(view.observed, allowed, self.config.min_region_cells)
        if not candidates:
            return None
        cell, members = candidates[int(self.rng.integers(len(candidates)))]
        return FrontierGoal(cell_rc=cell, members_rc=members, score=0.0, source="observed")

    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        return frontier_mask(observed)
