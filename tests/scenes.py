"""Shared test scaffolding: planner views over hand-built belief maps, and one policy-driven episode loop."""

from __future__ import annotations

from typing import Any

import numpy as np

from senseexpo_gym.core.grid import FREE, OCCUPIED, Pose
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.robot.costmap import InflatedCostMap

RES_M = 0.1
ROBOT_RADIUS_M = 0.2


def planner_view(observed, predicted=None, robot_rc=(5, 5), sensor_range_m: float = 4.0, step: int = 0,
                 unknown_cost: float = 2.0, was_predicted=None, prediction_count: int = 0) -> PlannerView:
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
                       ROBOT_RADIUS_M, step, was_predicted=was_predicted, prediction_count=prediction_count)


def run_policy(env: Any, policy: Any, steps: int, seed: int = 0, options: dict | None = None) -> dict:
    """Reset ``env`` and ``policy`` with ``seed`` and let the policy drive for at most ``steps`` steps,
    stopping when it reports done or the env terminates or truncates; returns the reset info and the last info."""
    observation, info = env.reset(seed=seed, options=options)
    first = info
    policy.reset(seed)
    for _ in range(steps):
        action = policy.act(observation, info)
        if policy.done:
            break
        observation, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return {"first": first, "last": info}
