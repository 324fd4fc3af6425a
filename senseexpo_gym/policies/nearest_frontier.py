"""Nearest-frontier exploration (Yamauchi 1997): go to the centre of the frontier region nearest by path cost."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from senseexpo_gym.core.frontiers import frontier_mask
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.policies.base import ExplorationPolicy, FrontierGoal, FrontierRegionConfig, nearest_open_frontier_goal


@dataclass(frozen=True)
class NearestFrontierConfig(FrontierRegionConfig):
    """Settings of :class:`NearestFrontierPolicy`: ``min_region_cells`` and the shared commitment settings."""


class NearestFrontierPolicy(ExplorationPolicy):
    """Goes to the frontier region whose (snapped) centre has the lowest path cost from the robot."""

    name = "nearest_frontier"
    reads_prediction = False

    def __init__(self, config: NearestFrontierConfig | None = None) -> None:
        super().__init__(config or NearestFrontierConfig())

    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        return nearest_open_frontier_goal(view, allowed, self.config.min_region_cells)

    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        return frontier_mask(observed)
