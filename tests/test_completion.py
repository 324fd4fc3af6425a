"""The end of exploration is decided in one place: the rule of core/completion.py, which the env terminates on,
the goals the env gives up, and the policies' fallback to the same rule."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from senseexpo_gym.core.completion import GivenUpPlaces, exploration_complete, open_frontier_goals
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.loaders import kth_xml_training_floors, list_collection
from senseexpo_gym.policies import make_policy
from senseexpo_gym.robot.costmap import InflatedCostMap
from scenes import RES_M, ROBOT_RADIUS_M, run_policy

SMALL = {"window_cells": 64, "overview_cells": 64, "predictor": "none"}


@pytest.fixture(autouse=True)
def _data_env(data_root, monkeypatch):
    monkeypatch.setenv("SENSEEXPO_DATA", str(data_root))


def weights_of(observed: np.ndarray) -> np.ndarray:
    costmap = InflatedCostMap(observed.shape, RES_M, ROBOT_RADIUS_M, unknown_cost=2.0)
    costmap.full_update(observed)
    return costmap.weights


def room(unknown_cells=()):
    observed = np.full((30, 40), OCCUPIED, np.uint8)
    observed[2:28, 2:38] = FREE
    for r, c in unknown_cells:
        observed[r, c] = UNKNOWN
    return observed


def test_the_rule_counts_regions_large_enough_reachable_and_not_given_up():
    closed = room()
    assert exploration_complete(closed, weights_of(closed), (15, 10))
    strip = room([(15, c) for c in range(25, 29)])  # a frontier region of 10 cells
    assert not exploration_complete(strip, weights_of(strip), (15, 10))
    assert exploration_complete(strip, weights_of(strip), (15, 10), min_region_cells=11)
    speck = room([(15, 25)])  # one unknown cell: a 4-cell frontier ring, diagonal neighbours not counted
    assert len(open_frontier_goals(speck, np.ones(speck.shape, bool), 3)) == 1
    assert exploration_complete(speck, weights_of(speck), (15, 10), min_region_cells=5)
    given_up = GivenUpPlaces(strip.shape, RES_M, 0.5)
    given_up.give_up((15, 26))
    assert exploration_complete(strip, weights_of(strip), (15, 10), given_up.mask)
    # A frontier behind a wall the robot cannot pass is not work left.
    walled = strip.copy()
    walled[:, 20:22] = OCCUPIED
    assert exploration_complete(walled, weights_of(walled), (15, 10))
    assert not exploration_complete(walled, weights_of(walled), (15, 32))


def test_a_region_counts_only_through_cells_the_robot_can_stand_on():
    observed = np.full((20, 20), FREE, np.uint8)
    observed[:, 10] = OCCUPIED  # a wall splitting the map
    observed[5:8, 15:18] = UNKNOWN  # an unknown pocket on the right side: a 12-cell frontier ring
    weights = np.where(observed == OCCUPIED, np.inf, 1.0).astype(np.float32)
    assert not exploration_complete(observed, weights, (10, 15))  # same side as the pocket
    assert exploration_complete(observed, weights, (10, 3))  # behind the wall
    weights[4:9, 14:19] = np.inf  # the ring is impassable (inflation): no goal cell, as nearest frontier sees it
    assert exploration_complete(observed, weights, (10, 15))
    assert exploration_complete(np.full((5, 5), FREE, np.uint8), np.ones((5, 5), np.float32), (2, 2))


def test_given_up_places_are_discs_of_the_radius_and_refuse_a_bad_radius():
    places = GivenUpPlaces((40, 40), 0.1, 0.5)
    places.give_up((20, 20))
    mask = places.mask
    assert mask[20, 20] and mask[20, 25] and mask[15, 20] and not mask[20, 26] and not mask[24, 24]
    assert places.count == 1 and not mask.flags.writeable
    with pytest.raises(ConfigError, match="give-up radius"):
        GivenUpPlaces((4, 4), 0.1, -1.0)


def test_the_env_gives_up_a_reached_goal_and_a_timed_out_one_on_a_real_floor():
    env = gym.make("SenseExpo-KTH-v0", goal_timeout_steps=4, **SMALL)
    _, info = env.reset(seed=0, options={"start_index": 0})
    view = info["planner_view"]
    assert view.given_up is not None and not view.given_up.any()
    # Hold: the goal is the robot's own cell, reached at once, and given up with the disc around it.
    _, _, _, _, info = env.step(view.action_for(view.pose.x_m, view.pose.y_m))
    assert info["goal_reached"] and info["goal_given_up"]
    r, c = view.robot_cell
    radius = int(round(0.5 / view.resolution_m))
    assert info["planner_view"].given_up[r, c] and info["planner_view"].given_up[r, c + radius]
    assert not info["planner_view"].given_up[r, c + radius + 1]
    # A far goal the robot drives toward is given up after goal_timeout_steps steps commanding it.
    far = np.argwhere(info["planner_view"].observed == FREE)
    goal = far[np.argmax(np.hypot(*(far - np.array([r, c])).T))]
    flags = []
    for _ in range(4):
        _, _, _, _, info = env.step(info["planner_view"].action_for_cell(*goal))
        flags.append((info["goal_timed_out"], info["goal_given_up"]))
    assert flags[:3] == [(False, False)] * 3 and flags[3] == (True, True), flags
    assert info["planner_view"].given_up[tuple(goal)]
    env.close()


def test_episodes_end_on_the_envs_rule_alone_and_the_policy_agrees():
    """Nearest frontier explores a real KTH floor to the end: the env terminates with exploration_complete, the rule
    holds on the last view, and the policy had a goal on every step before (it never idled while work was left)."""
    floor = next(p for p in list_collection("kth") if p.name == "50052754")  # one of the smaller test floors
    env = gym.make("SenseExpo-KTH-v0", max_steps=3000, map_source="file", map_path=str(floor), **SMALL)
    policy = make_policy("nearest_frontier")
    observation, info = env.reset(seed=0)
    policy.reset(0)
    idle_steps = 0
    while True:
        action = policy.act(observation, info)
        idle_steps += int(policy.done)
        observation, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    view = info["planner_view"]
    assert terminated and info["exploration_complete"] and info["step"] < 3000
    assert exploration_complete(view.observed, view.cost_weights, view.robot_cell, view.given_up, view.min_frontier_region_cells)
    assert idle_steps <= 1  # at most the final hold, on which the env reports the end
    assert info["coverage"] > 0.9
    env.close()


@pytest.mark.parametrize("name", ["nearest_frontier", "senseexpo_frontier", "mapex", "random_frontier", "learned_frontier"])
def test_every_policy_ends_on_the_envs_rule_on_a_real_training_floor(name):
    """On a small KTH XML training floor every policy explores until the env's rule says complete (not to a cap)."""
    floor = next(p for p in kth_xml_training_floors() if p.stem == "0510030941_A_40_1_105")
    env = gym.make("SenseExpo-v0", max_steps=1000, map_source="file", map_path=str(floor), start_mode="random", **SMALL)
    policy = make_policy(name, predictor=env.unwrapped.predictor, **({"window_cells": 64} if name == "mapex" else {}))
    last = run_policy(env, policy, 1000, seed=0)["last"]
    view = last["planner_view"]
    assert last["exploration_complete"] and last["step"] < 1000, (name, last["step"], last["coverage"])
    assert exploration_complete(view.observed, view.cost_weights, view.robot_cell, view.given_up, view.min_frontier_region_cells)
    assert last["coverage"] > 0.95
    env.close()


def test_the_fast_check_agrees_with_the_goals_the_policies_fall_back_to():
    """open_frontier_exists (the env's check) is exactly bool(open_frontier_goals) (the policies' fallback)."""
    from senseexpo_gym.core.completion import open_frontier_exists

    rng = np.random.default_rng(0)
    for trial in range(40):
        observed = rng.choice(np.array([FREE, UNKNOWN, OCCUPIED], np.uint8), size=(30, 30), p=[0.6, 0.3, 0.1])
        allowed = rng.random((30, 30)) < rng.choice([0.0, 0.02, 0.2, 0.9])
        for min_cells in (1, 3, 8):
            assert open_frontier_exists(observed, allowed, min_cells) == bool(open_frontier_goals(observed, allowed, min_cells)), (trial, min_cells)


def test_snap_goal_cells_equals_the_rule_group_by_group():
    """The vectorised snap of K groups is, group by group, the rule written out: the centroid's cell when allowed and
    standable, else the allowed member nearest the centroid (the first one on a tie; exact .5 centroids included)."""
    from senseexpo_gym.core.completion import snap_goal_cells

    def rule(centroid, members, allowed, standable):
        r, c = int(np.floor(centroid[0] + 0.5)), int(np.floor(centroid[1] + 0.5))
        if 0 <= r < allowed.shape[0] and 0 <= c < allowed.shape[1] and allowed[r, c] and standable[r, c]:
            return (r, c)
        best, best_d2 = (-1, -1), np.inf
        for mr, mc in members:
            d2 = (mr - centroid[0]) ** 2 + (mc - centroid[1]) ** 2
            if allowed[mr, mc] and d2 < best_d2:
                best, best_d2 = (int(mr), int(mc)), d2
        return best

    rng = np.random.default_rng(4)
    for trial in range(300):
        h, w = rng.integers(3, 25, size=2)
        allowed, standable = rng.random((h, w)) < rng.uniform(0.1, 0.9), rng.random((h, w)) < 0.7
        groups = [np.stack([rng.integers(0, h, m), rng.integers(0, w, m)], axis=1).astype(np.int64) for m in rng.integers(0, 10, 6)]
        centroids = np.array([g.mean(axis=0) if len(g) else rng.uniform(-2, 27, size=2) for g in groups])
        centroids = np.round(centroids * 2) / 2 if trial % 2 else centroids
        bounds = np.concatenate(([0], np.cumsum([len(g) for g in groups])))
        got = snap_goal_cells(centroids, np.concatenate(groups), bounds, allowed, standable)
        assert [tuple(cell) for cell in got] == [rule(c, g, allowed, standable) for c, g in zip(centroids, groups)], trial
