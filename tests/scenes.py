"""Shared test scaffolding: planner views over hand-built belief maps, and one policy-driven episode loop."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, Pose
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.predictors.base import Predictor
from senseexpo_gym.robot.costmap import InflatedCostMap

RES_M = 0.1
ROBOT_RADIUS_M = 0.2


class ConstantPredictor(Predictor):
    """Predicts the same occupancy probability ``p`` everywhere."""

    name = "constant"

    def __init__(self, p: float) -> None:
        self.p = np.float32(p)

    def predict(self, windows):
        return np.full((windows.shape[0], windows.shape[2], windows.shape[3]), self.p, np.float32)


def planner_view(observed, predicted=None, robot_rc=(5, 5), sensor_range_m: float = 4.0, step: int = 0,
                 unknown_cost: float = 2.0, was_predicted=None, prediction_count: int = 0, given_up=None,
                 min_frontier_region_cells: int = 3) -> PlannerView:
    """A PlannerView over a hand-built belief with the navigator's real inflated cost map (0.1 m cells, 0.2 m robot).

    ``predicted`` defaults to the observed classes (free 0, obstacle 1) with 0.5 elsewhere.
    """
    observed = np.asarray(observed, dtype=np.uint8)
    if predicted is None:
        predicted = np.where(observed == FREE, 0.0, np.where(observed == OCCUPIED, 1.0, 0.5))
    costmap = InflatedCostMap(observed.shape, RES_M, ROBOT_RADIUS_M, unknown_cost=unknown_cost)
    costmap.full_update(observed)
    h = observed.shape[0]
    pose = Pose((robot_rc[1] + 0.5) * RES_M, (h - robot_rc[0] - 0.5) * RES_M, 0.0)
    return PlannerView(observed, np.asarray(predicted, np.float32), costmap.weights, pose, RES_M, (0.0, 0.0), sensor_range_m,
                       ROBOT_RADIUS_M, step, was_predicted=was_predicted, prediction_count=prediction_count, given_up=given_up,
                       min_frontier_region_cells=min_frontier_region_cells)


def run_policy(env: Any, policy: Any, steps: int, seed: int = 0, options: dict | None = None) -> dict:
    """Reset ``env`` and ``policy`` with ``seed`` and let the policy drive for at most ``steps`` steps,
    stopping when the env terminates or truncates (as the evaluation loop does); returns the reset info and the last info."""
    observation, info = env.reset(seed=seed, options=options)
    first = info
    policy.reset(seed)
    for _ in range(steps):
        action = policy.act(observation, info)
        observation, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return {"first": first, "last": info}


def info_for(view: PlannerView, **flags: Any) -> dict:
    """The info dict a policy reads: the view and no navigation event unless ``flags`` sets one."""
    return {"planner_view": view, "goal_reached": False, "goal_unreachable": False, "blocked": False, **flags}


def random_belief(seed: int, predicted_values, shape=(30, 30)) -> tuple[np.ndarray, np.ndarray]:
    """A random observed map (free / unknown / occupied 50 / 40 / 10 %) and predictions drawn from ``predicted_values``
    (observed cells certain: free 0, occupied 1)."""
    rng = np.random.default_rng(seed)
    observed = rng.choice(np.array([FREE, UNKNOWN, OCCUPIED], np.uint8), size=shape, p=[0.5, 0.4, 0.1])
    predicted = rng.choice(np.asarray(predicted_values, np.float32), size=shape)
    predicted[observed == FREE] = 0.0
    predicted[observed == OCCUPIED] = 1.0
    return observed, predicted


def brute_force_boundary(observed: np.ndarray, neighbour_qualifies: Callable[[int, int], bool]) -> np.ndarray:
    """Observed FREE cells with a 4-neighbour (r, c) on the map for which ``neighbour_qualifies(r, c)`` holds, cell by cell."""
    h, w = observed.shape
    expected = np.zeros((h, w), dtype=bool)
    for r in range(h):
        for c in range(w):
            if observed[r, c] != FREE:
                continue
            for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                if 0 <= rr < h and 0 <= cc < w and neighbour_qualifies(rr, cc):
                    expected[r, c] = True
    return expected
