"""Nearest-frontier exploration (Yamauchi 1997): go to the centre of the frontier region nearest by path cost."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from senseexpo_gym.core.frontiers import frontier_mask
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.policies.base import ExplorationPolicy, FrontierGoal, FrontierRegionConfig, region_goal_cells
from senseexpo_gym.policies.path_costs import path_cost_field_m


@dataclass(frozen=True)
class NearestFrontierConfig(FrontierRegionConfig):
    """Settings of :class:`NearestFrontierPolicy`: ``min_region_cells`` and the shared commitment settings."""


class NearestFrontierPolicy(ExplorationPolicy):
    """Goes to the frontier region whose (snapped) centre has the lowest path cost from the robot."""

    name = "nearest_frontier"

    def __init__(self, config: NearestFrontierConfig | None = None) -> None:
        super().__init__(config or NearestFrontierConfig())

    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        candidates = region_goal_cells(view, allowed, self.config.min_region_cells)
        if not candidates:
            return None
        targets = np.array([cell for cell, _ in candidates], dtype=np.int64)
        # Dijkstra settles cells in cost order: the first target settled is the path-nearest one.
        field = path_cost_field_m(view.cost_weights, view.robot_cell, view.resolution_m, targets, stop_at_first_target=True)
        costs = field[targets[:, 0], targets[:, 1]]
        best = int(np.argmin(costs))
        if not np.isfinite(costs[best]):
            return None
        cell, members = candidates[best]
        return FrontierGoal(cell_rc=cell, members_rc=members, score=-float(costs[best]), source="observed")

    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        return frontier_mask(observed)
