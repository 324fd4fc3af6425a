"""Observation and action types chosen by config: spaces, checkers, encodings, and that policies follow the action type."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import senseexpo_gym  # noqa: F401  registers the env ids
from senseexpo_gym.envs.action import ACTION_TYPES, CellGoal, register_action_type
from senseexpo_gym.envs.exploration_env import ExplorationEnv
from senseexpo_gym.errors import ActionError, ConfigError
from senseexpo_gym.policies import make_policy

SMALL = {"window_cells": 64, "overview_cells": 64, "lidar": {"num_beams": 180}, "predictor": "smoothing"}
TYPES = [({"type": "goal_normalised"}, {"type": "belief_windows"}), ({"type": "goal_cell"}, {"type": "belief_windows"}),
         ({"type": "goal_normalised"}, {"type": "observed_windows"}), ({"type": "goal_cell", "max_side_cells": 1024}, {"type": "observed_windows"})]


@pytest.mark.parametrize(("action", "observation"), TYPES)
def test_both_checkers_pass_for_every_type(action, observation):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = ExplorationEnv(**SMALL, action=action, observation=observation)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)
    obs, _ = env.reset(seed=0)
    assert set(obs) == ({"observed", "predicted", "overview", "pose"} if observation["type"] == "belief_windows"
                        else {"observed", "overview", "pose"})
    assert env.observation_space.contains(obs)


def run_episode(action: dict, steps: int, seed: int = 3) -> list[tuple[float, float, float]]:
    """Nearest frontier for ``steps`` steps; the robot's pose after each one."""
    env = ExplorationEnv(**SMALL, action=action)
    policy = make_policy("nearest_frontier")
    obs, info = env.reset(seed=seed)
    policy.reset(seed=seed)
    poses = []
    for _ in range(steps):
        action_taken = policy.act(obs, info)
        assert env.action_space.contains(action_taken), action_taken
        obs, _, terminated, truncated, info = env.step(action_taken)
        poses.append(tuple(info["planner_view"].pose))
        if terminated or truncated:
            break
    return poses


def test_a_policy_drives_the_same_episode_whatever_the_action_type():
    """Policies encode goals through the view, so goal_cell (no metre round trip) and goal_normalised drive alike."""
    normalised, cells = run_episode({"type": "goal_normalised"}, 120), run_episode({"type": "goal_cell"}, 120)
    assert len(normalised) == len(cells) == 120
    np.testing.assert_allclose(np.array(cells), np.array(normalised), atol=1e-3)


def test_goal_cell_commands_the_cell_centre_and_clamps_onto_the_map():
    env = ExplorationEnv(**SMALL, action={"type": "goal_cell"})
    env.reset(seed=1)
    frame = env.grid.frame
    h, w = frame.shape
    assert env._goal_from_action(np.array([3, 7])) == pytest.approx(frame.cell_centre_m(3, 7))
    assert env._goal_from_action(np.array([h + 100, w + 100])) == pytest.approx(frame.cell_centre_m(h - 1, w - 1))
    assert env.action_type.action_for_world(frame, *frame.cell_centre_m(5, 9)).tolist() == [5, 9]
    with pytest.raises(ActionError, match="whole cell indices"):
        env.step(np.array([2.5, 3.0]))
    with pytest.raises(ActionError, match="shape"):
        env.step(np.array([1, 2, 3]))


def test_goal_cell_refuses_a_map_larger_than_its_space():
    env = ExplorationEnv(**SMALL, action={"type": "goal_cell", "max_side_cells": 16})
    env.reset(seed=1)
    with pytest.raises(ActionError, match="max_side_cells"):
        env.step(np.array([1, 1]))


@pytest.mark.parametrize(("field", "value", "message"), [
    ("action", {"type": "teleport"}, "unknown action type 'teleport'; known types"),
    ("action", {"kind": "goal_cell"}, "'type' key"),
    ("action", {"type": "goal_normalised", "scale": 2}, "takes no option"),
    ("action", {"type": "goal_cell", "max_side_cells": 0}, "max_side_cells"),
    ("observation", {"type": "pixels"}, "unknown observation type 'pixels'"),
    ("observation", "belief_windows", "'type' key"),
])
def test_a_bad_type_is_refused_at_construction(field, value, message):
    with pytest.raises(ConfigError, match=message):
        gym.make("SenseExpo-v0", **SMALL, **{field: value})


def test_a_registered_action_type_needs_no_env_change():
    class TopLeftFirst(CellGoal):
        """Every action commands the centre of cell (1, 1): a stand-in for a user's own decoding."""

        name = "test_top_left"

        def goal_xy_m(self, action, frame):
            return frame.cell_centre_m(1, 1)

    register_action_type(TopLeftFirst.name, TopLeftFirst)
    try:
        env = ExplorationEnv(**SMALL, action={"type": TopLeftFirst.name})
        env.reset(seed=2)
        env.step(env.action_space.sample())
        assert env._goal_xy_m == pytest.approx(env.grid.frame.cell_centre_m(1, 1))
    finally:
        del ACTION_TYPES[TopLeftFirst.name]
