"""The tour planner, its solver and clusters, and the known-map ceiling: on hand-built maps whose best order is known,
against brute force, and on real floors."""

from __future__ import annotations

import itertools
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import senseexpo_gym  # noqa: F401  (registers the envs)
from senseexpo_gym.core.frontiers import frontier_mask, mask_cells_rc
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.evaluation.runner import PolicySpec, make_episode_policy
from senseexpo_gym.loaders import kth_xml_training_floors, save_map
from senseexpo_gym.policies import make_policy
from senseexpo_gym.policies.frontier_clusters import IncrementalFrontierClusters
from senseexpo_gym.policies.known_map_tour import CEILING_VARIANTS
from senseexpo_gym.policies.grid_dbscan import dbscan_cells
from senseexpo_gym.policies.tour import open_tour_order, refine_for_gain, route_length_m, route_objective

RES_M = 0.1


# ---------------------------------------------------------------------- the solver
def _brute_force(costs: np.ndarray) -> float:
    n = costs.shape[0] - 1
    return min(route_length_m(costs, np.array(p)) for p in itertools.permutations(range(1, n + 1)))


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8])
def test_open_tour_is_the_brute_force_optimum_on_asymmetric_instances(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(25 if n < 8 else 8):
        costs = rng.uniform(1.0, 30.0, size=(n + 1, n + 1))
        costs[rng.random(costs.shape) < 0.2] *= 3.0  # strongly asymmetric legs
        np.fill_diagonal(costs, 0.0)
        order = open_tour_order(costs)
        assert sorted(order.tolist()) == list(range(1, n + 1))
        assert route_length_m(costs, order) == pytest.approx(_brute_force(costs), abs=0.02)  # LKH sees whole centimetres


def test_open_tour_does_not_return_to_the_robot_and_takes_unreachable_legs_last() -> None:
    # Points on a line, robot at the left end: the open route runs left to right (a closed tour would not care).
    x = np.array([0.0, 4.0, 1.0, 3.0, 2.0])
    costs = np.abs(x[:, None] - x[None, :])
    assert open_tour_order(costs).tolist() == [2, 4, 3, 1]
    costs[0, 1] = costs[2:, 1] = np.inf  # node 1 reachable only from node 3 (x = 3)
    assert open_tour_order(costs).tolist()[-2:] == [3, 1]


def test_cost_matrix_errors_name_the_problem() -> None:
    with pytest.raises(ConfigError, match="square"):
        open_tour_order(np.zeros((2, 3)))
    with pytest.raises(ConfigError, match="NaN or a negative"):
        open_tour_order(np.array([[0.0, -1.0], [1.0, 0.0]]))


def test_refine_for_gain_takes_a_big_gain_first_and_never_worsens_the_objective() -> None:
    # Robot at 0; a small pocket at 1 m, a big room at 10 m in the other direction.
    x = np.array([0.0, 1.0, -10.0])
    costs = np.abs(x[:, None] - x[None, :])
    gains = np.array([0.0, 1.0, 100.0])
    shortest = open_tour_order(costs)
    assert shortest.tolist() == [1, 2]  # 12 m, against 21 m for the room first
    raced = refine_for_gain(costs, shortest, gains, finish_weight=0.0)
    assert raced.tolist() == [2, 1]  # racing for gain: the room first
    kept = refine_for_gain(costs, shortest, gains, finish_weight=2.0)
    assert kept.tolist() == [1, 2]  # the way back counts: the pocket next to the robot is taken first
    rng = np.random.default_rng(3)
    for _ in range(20):
        costs = rng.uniform(1, 20, (9, 9))
        gains = rng.uniform(0, 50, 9)
        order = open_tour_order(costs)
        refined = refine_for_gain(costs, order, gains, 0.5)
        assert route_objective(costs, refined, gains, 0.5) <= route_objective(costs, order, gains, 0.5) + 1e-9


def _relocate_by_rebuilding(costs: np.ndarray, order: np.ndarray, gains: np.ndarray, finish_weight: float, max_passes: int = 20) -> list[int]:
    """The or-opt of refine_for_gain written out: rebuild every trial route, score it whole, take the first that helps."""
    order = list(order)
    best = route_objective(costs, np.array(order), gains, finish_weight)
    for _ in range(max_passes):
        improved = False
        for i in range(len(order)):
            for j in range(len(order)):
                if i == j:
                    continue
                rest = order[:i] + order[i + 1:]
                trial = rest[:j] + [order[i]] + rest[j:]
                value = route_objective(costs, np.array(trial), gains, finish_weight)
                if value < best - 1e-9:
                    best, order, improved = value, trial, True
        if not improved:
            break
    return order


@pytest.mark.parametrize("finish_weight", [0.0, 0.5, 2.0])
def test_refine_for_gain_takes_the_moves_of_rebuilding_every_trial_route(finish_weight: float) -> None:
    rng = np.random.default_rng(11)
    for n in (2, 3, 5, 9, 14):
        for _ in range(6):
            costs = rng.uniform(1, 20, (n + 1, n + 1))
            gains = rng.uniform(0, 50, n + 1) * (rng.random(n + 1) < 0.8)  # some viewpoints without gain
            start = 1 + rng.permutation(n)
            assert refine_for_gain(costs, start, gains, finish_weight).tolist() == _relocate_by_rebuilding(costs, start, gains, finish_weight)
    zero = np.zeros(6)
    costs = rng.uniform(1, 20, (6, 6))
    assert refine_for_gain(costs, np.arange(1, 6), zero, 1.0).tolist() == _relocate_by_rebuilding(costs, np.arange(1, 6), zero, 1.0)


# ---------------------------------------------------------------------- the clusters
def _scratch_components(observed: np.ndarray, eps_cells: float, min_cells: int) -> set[frozenset]:
    cells = mask_cells_rc(frontier_mask(observed))
    if cells.shape[0] == 0:
        return set()
    labels = dbscan_cells(cells, eps_cells, 1)
    return {frozenset(map(tuple, cells[labels == k].tolist())) for k in np.unique(labels) if np.sum(labels == k) >= min_cells}


def test_incremental_clusters_equal_clustering_from_scratch_along_an_episode() -> None:
    env = gymnasium.make("SenseExpo-v0", predictor="none", max_steps=400)
    policy = make_policy("nearest_frontier")
    observation, info = env.reset(seed=4)
    policy.reset(4)
    clusters = IncrementalFrontierClusters(eps_cells=3.0, max_extent_cells=1e9, min_cells=3)
    checked = 0
    for step in range(300):
        observation, _, terminated, truncated, info = env.step(policy.act(observation, info))
        if step % 7 == 0:
            observed = info["planner_view"].observed
            added, removed = clusters.update(observed)
            got = {frozenset(map(tuple, c.members_rc.tolist())) for c in clusters.clusters.values()}
            assert got == _scratch_components(observed, 3.0, 3), f"step {step}"
            owner = clusters.owner_map()
            assert np.all(frontier_mask(observed)[owner >= 0])
            checked += bool(added or removed)
        if terminated or truncated:
            break
    assert checked >= 10  # the map changed and the structure followed it many times
    env.close()


def test_wide_clusters_are_split_below_the_extent() -> None:
    observed = np.full((20, 200), UNKNOWN, np.uint8)
    observed[10:, :] = FREE  # one straight frontier 200 cells long
    clusters = IncrementalFrontierClusters(eps_cells=3.0, max_extent_cells=30.0, min_cells=3)
    clusters.update(observed)
    parts = list(clusters.clusters.values())
    assert len(parts) >= 7 and sum(c.size_cells for c in parts) == 200
    assert all(np.ptp(c.members_rc[:, 1]) <= 30 for c in parts)


# ---------------------------------------------------------------------- hand-built maps
def _room_corridor_map(rooms_per_side: int = 5) -> OccupancyGrid:
    """A corridor 1.4 m wide and 3.2 m per room long, with a 3 x 3 m room on each side of every section (1 m doors)."""
    room, wall, corridor = 30, 2, 14
    width = rooms_per_side * (room + wall) + wall
    height = 2 * (room + wall) + corridor + wall
    cells = np.full((height, width), OCCUPIED, np.uint8)
    top, mid = wall, wall + room + wall
    cells[mid : mid + corridor, wall : width - wall] = FREE
    for k in range(rooms_per_side):
        c0 = wall + k * (room + wall)
        cells[top : top + room, c0 : c0 + room] = FREE  # top room
        cells[mid + corridor + wall : mid + corridor + wall + room, c0 : c0 + room] = FREE  # bottom room
        door = slice(c0 + 10, c0 + 20)
        cells[top + room : mid, door] = FREE
        cells[mid + corridor : mid + corridor + wall, door] = FREE
    return OccupancyGrid(cells, RES_M, name="room-corridor")


def _env_on(grid: OccupancyGrid, tmp_path: Path, **config):
    path = save_map(grid, tmp_path / f"{grid.name}.npz")
    return gymnasium.make("SenseExpo-v0", predictor="none", map_source="file", map_path=str(path), max_steps=2000, **config)


def _start(grid: OccupancyGrid, rc: tuple[int, int]) -> dict:
    """Reset options starting the robot at the centre of cell ``rc``."""
    return {"start_pose": ((rc[1] + 0.5) * RES_M, (grid.shape[0] - rc[0] - 0.5) * RES_M, 0.0)}


def _drive(env, policy, grid: OccupancyGrid, start_rc: tuple[int, int], seed: int = 0):
    """Run an episode from ``start_rc``: the robot's cell at every step, the last info, whether it terminated."""
    observation, info = env.reset(seed=seed, options=_start(grid, start_rc))
    policy.reset(seed)
    cells = [info["planner_view"].robot_cell]
    while True:
        observation, _, terminated, truncated, info = env.step(policy.act(observation, info))
        cells.append(info["planner_view"].robot_cell)
        if terminated or truncated:
            return np.array(cells), info, terminated


def test_tour_sweeps_a_corridor_with_rooms_on_both_sides_without_backtracking(tmp_path: Path) -> None:
    grid = _room_corridor_map()
    env = _env_on(grid, tmp_path, lidar={"max_range_m": 6.0})
    policy = make_policy("senseexpo_tour")
    cells, info, terminated = _drive(env, policy, grid, (2 + 30 + 2 + 7, 4))  # from the corridor's left end
    assert terminated and info["coverage"] >= 0.99
    x = cells[:, 1]
    backtrack_cells = np.max(np.maximum.accumulate(x) - x)
    assert backtrack_cells <= 20, f"the robot went back {backtrack_cells * RES_M:.1f} m along the corridor"
    env.close()


def _dead_end_map() -> OccupancyGrid:
    """A long corridor; next to its start an L-shaped dead-end room (seen only from inside), at its far end a hall."""
    cells = np.full((80, 400), OCCUPIED, np.uint8)
    cells[40:54, 2:300] = FREE  # corridor
    cells[2:78, 300:398] = FREE  # hall
    cells[20:40, 20:30] = FREE  # the dead end's neck, a door into the corridor ...
    cells[4:20, 20:70] = FREE  # ... turning into a room that the corridor cannot see
    return OccupancyGrid(cells, RES_M, name="dead-end")


def test_tour_visits_the_dead_end_room_next_to_it_before_leaving(tmp_path: Path) -> None:
    grid = _dead_end_map()
    env = _env_on(grid, tmp_path, lidar={"max_range_m": 8.0})
    policy = make_policy("senseexpo_tour")
    observation, info = env.reset(seed=0, options=_start(grid, (47, 10)))
    policy.reset(0)
    room = np.zeros(grid.shape, bool)
    room[4:20, 20:70] = True
    while True:
        observation, _, terminated, truncated, info = env.step(policy.act(observation, info))
        view = info["planner_view"]
        seen = np.mean(view.observed[room] != UNKNOWN)
        if seen >= 0.95:
            break
        assert view.robot_cell[1] < 120, "the robot left the dead end's area with the room unseen"
        assert not (terminated or truncated)
    env.close()


# ---------------------------------------------------------------------- real floors
def _episode_policy_to_the_end(env, spec: PolicySpec, seed: int):
    """Reset ``env``, build ``spec`` as the evaluation loop does (the ceiling gets the truth), drive to the end."""
    observation, info = env.reset(seed=seed)
    policy = make_episode_policy(spec, env)
    policy.reset(seed)
    while True:
        observation, _, terminated, truncated, info = env.step(policy.act(observation, info))
        if terminated or truncated:
            return policy, info, terminated


def test_tour_planner_ends_by_the_env_rule_on_a_kth_training_floor() -> None:
    floor = kth_xml_training_floors()[0]
    env = gymnasium.make("SenseExpo-v0", predictor="smoothing", map_source="file", map_path=str(floor), start_mode="random",
                         max_steps=3000)
    policy, info, terminated = _episode_policy_to_the_end(env, PolicySpec("senseexpo_tour"), seed=0)
    assert terminated and info["exploration_complete"], (info["step"], info["coverage"])
    assert info["coverage"] >= 0.97
    assert policy.plan_times_s and np.median(policy.plan_times_s) > 0
    env.close()


@pytest.mark.parametrize("variant", sorted(CEILING_VARIANTS))
def test_ceiling_covers_a_procedural_floor(variant: str) -> None:
    env = gymnasium.make("SenseExpo-v0", predictor="none", max_steps=3000)
    spec = PolicySpec(variant, CEILING_VARIANTS[variant], base_policy="known_map_tour")
    _, info, terminated = _episode_policy_to_the_end(env, spec, seed=2)
    assert info["coverage"] >= 0.99, info["coverage"]
    if variant == "known_map_tour[tour]":  # the finishing variant ends by the env's rule; the greedy race need not
        assert terminated
    env.close()


def test_ceiling_refuses_to_plan_without_the_ground_truth() -> None:
    env = gymnasium.make("SenseExpo-v0", predictor="none")
    observation, info = env.reset(seed=0)
    policy = make_policy("known_map_tour")
    with pytest.raises(ConfigError, match="set_ground_truth"):
        policy.act(observation, info)
    other = gymnasium.make("SenseExpo-v0", predictor="none", floorplan_preset="house")
    other.reset(seed=1)
    policy.set_ground_truth(other.unwrapped.grid)
    if other.unwrapped.grid.shape != env.unwrapped.grid.shape:
        with pytest.raises(ConfigError, match="another episode's map"):
            policy.act(observation, info)
    with pytest.raises(ConfigError, match="OccupancyGrid"):
        policy.set_ground_truth(np.zeros((4, 4)))
    env.close()
    other.close()


def test_whole_map_oracle_predicts_the_truth_everywhere_unobserved() -> None:
    env = gymnasium.make("SenseExpo-KTH-v0", predictor="oracle-map")
    _, info = env.reset(seed=0, options={"start_index": 0})
    view = info["planner_view"]
    truth = np.where(env.unwrapped.grid.cells == FREE, 0.0, 1.0)
    assert view.was_predicted.all()
    np.testing.assert_array_equal(view.predicted, truth)
    env.close()


def test_tour_config_errors_name_the_field() -> None:
    with pytest.raises(ConfigError, match="finish_weight"):
        make_policy("senseexpo_tour", finish_weight=-1.0)
    with pytest.raises(ConfigError, match="max_tour_viewpoints"):
        make_policy("senseexpo_tour", max_tour_viewpoints=0)
    with pytest.raises(ConfigError, match="lattice_m"):
        make_policy("known_map_tour", lattice_m=0.0)
