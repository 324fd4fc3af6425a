"""The SenseExpo planner's default variant (predicted gain vs path cost, re-selection) and the oracle predictor."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import senseexpo_gym  # noqa: F401  (registers the env ids)
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN
from senseexpo_gym.errors import ConfigError, PredictorError
from senseexpo_gym.loaders import kth_xml_training_floors, list_collection
from senseexpo_gym.policies import SenseExpoFrontierConfig, SenseExpoFrontierPolicy, make_policy
from senseexpo_gym.predictors.oracle import OraclePredictor, ground_truth_window
from scenes import RES_M, brute_force_boundary, info_for, planner_view, random_belief, run_policy


def make_view(observed, predicted, robot_rc, was_predicted=None, prediction_count=1):
    """A view whose every cell was predicted unless ``was_predicted`` says otherwise."""
    if was_predicted is None:
        was_predicted = np.ones(np.shape(observed), bool)
    return planner_view(observed, predicted, robot_rc, sensor_range_m=20.0, was_predicted=was_predicted,
                        prediction_count=prediction_count)


def corridor_scene(p_left=0.05, p_right=0.05, right_depth=10):
    """A free room (cols 20..49) with a doorway frontier on each side: left at col 20, right at col 49.

    Behind the left door: 20 unknown columns (cols 0..19, rows 10..19); behind the right one
    ``right_depth`` unknown columns, then wall. The robot stands nearer the left door.
    """
    observed = np.full((30, 80), OCCUPIED, np.uint8)
    observed[5:25, 20:50] = FREE
    observed[10:20, 0:20] = UNKNOWN
    observed[10:20, 50:50 + right_depth] = UNKNOWN
    predicted = np.where(observed == FREE, 0.0, 1.0).astype(np.float32)
    predicted[10:20, 0:20] = p_left
    predicted[10:20, 50:50 + right_depth] = p_right
    return observed, predicted


def test_frontier_points_are_observed_free_next_to_unknown_not_predicted_obstacle():
    observed, predicted = random_belief(4, [0.0, 0.5, 0.9, 0.9001, 1.0])
    got = SenseExpoFrontierPolicy().frontier_points(observed, predicted)
    expected = brute_force_boundary(observed, lambda r, c: observed[r, c] == UNKNOWN and predicted[r, c] <= 0.90)
    assert got.any() and np.array_equal(got, expected)


def test_gain_is_predicted_free_area_behind_each_cluster_within_the_radius():
    observed, predicted = corridor_scene(p_left=0.25, p_right=0.05, right_depth=10)
    view = make_view(observed, predicted, robot_rc=(15, 30))
    policy = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(gain_radius_m=3.0))
    points = policy.frontier_points(observed, predicted)
    allowed = np.isfinite(view.cost_weights)
    clusters, _ = policy.score_by_gain(view, points, 3, allowed, observed == FREE)
    assert len(clusters.members_rc) == 2
    left = int(np.argmin(clusters.centroids_rc[:, 1]))
    right = 1 - left
    # left: the 3 m (30-step) flood reaches all 10 x 20 cells, each counting 1 - 0.25
    assert clusters.gains_m2[left] == pytest.approx(10 * 20 * 0.75 * RES_M**2)
    # right: 10 x 10 cells before the wall, each counting 0.95
    assert clusters.gains_m2[right] == pytest.approx(10 * 10 * 0.95 * RES_M**2)
    # a 1 m radius: the flood stops after 10 steps from the door on each side
    short = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(gain_radius_m=1.0))
    clusters, _ = short.score_by_gain(view, points, 3, allowed, observed == FREE)
    left = int(np.argmin(clusters.centroids_rc[:, 1]))
    assert clusters.gains_m2[left] == pytest.approx(10 * 10 * 0.75 * RES_M**2)
    # costs are path costs over the cost weights, finite for both doors
    assert np.all(np.isfinite(clusters.costs_m)) and np.all(clusters.costs_m > 0)


def test_never_predicted_cells_count_with_their_own_weight_not_the_prior():
    observed, predicted = corridor_scene(p_left=0.5, p_right=0.5)
    was_predicted = np.ones(observed.shape, bool)
    was_predicted[10:20, 0:20] = False  # left side never predicted (holds the 0.5 prior)
    view = make_view(observed, predicted, robot_rc=(15, 30), was_predicted=was_predicted)
    for weight in (0.0, 1.0):
        policy = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(unpredicted_free_weight=weight))
        clusters, _ = policy.score_by_gain(view, policy.frontier_points(observed, predicted), 3,
                                           np.isfinite(view.cost_weights), observed == FREE)
        left = int(np.argmin(clusters.centroids_rc[:, 1]))
        right = 1 - left
        assert clusters.gains_m2[left] == pytest.approx(200 * weight * RES_M**2)
        assert clusters.gains_m2[right] == pytest.approx(100 * 0.5 * RES_M**2)


def test_a_door_with_a_predicted_wall_right_behind_is_no_frontier_and_a_big_gain_beats_a_short_trip():
    # right door: one unknown column, predicted wall -> no frontier; left: a big predicted-free room, farther.
    observed, predicted = corridor_scene(p_left=0.05, p_right=0.95, right_depth=3)
    view = make_view(observed, predicted, robot_rc=(15, 45))
    policy = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(closeout_gain_m2=0.0, leave_clear_radius_m=0.0, utility="difference", gain_weight_m2_per_m=0.1))
    points = policy.frontier_points(observed, predicted)
    assert points[:, 20].any() and not points[:, 49].any()
    policy.act(None, info_for(view))
    assert policy.goal.cell_rc[1] == 20 and policy.goal.source == "predicted"
    # when every door is predicted walled, the observed frontier still gives goals (no early stop)
    observed, predicted = corridor_scene(p_left=0.95, p_right=0.95)
    view = make_view(observed, predicted, robot_rc=(15, 45))
    policy = SenseExpoFrontierPolicy()
    policy.act(None, info_for(view))
    assert policy.goal is not None and policy.goal.source == "observed" and not policy.done
    assert policy.goal.cell_rc[1] == 49  # the nearer one: all gains are 0


def test_weight_trades_gain_for_path_cost():
    """The utility's trade-off, with closing out and pockets-first switched off so that only the utility decides."""
    # left room deep (gain 15 m² at 0.05), right room shallow (gain 4.75 m²); the robot is by the right door
    observed, predicted = corridor_scene(p_left=0.05, p_right=0.05, right_depth=5)
    view = make_view(observed, predicted, robot_rc=(15, 46))
    greedy = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(closeout_gain_m2=0.0, leave_clear_radius_m=0.0, utility="difference", gain_weight_m2_per_m=0.1, gain_radius_m=5.0))
    greedy.act(None, info_for(view))
    assert greedy.goal.cell_rc[1] == 20
    thrifty = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(closeout_gain_m2=0.0, leave_clear_radius_m=0.0, utility="difference", gain_weight_m2_per_m=8.0, gain_radius_m=5.0))
    thrifty.act(None, info_for(view))
    assert thrifty.goal.cell_rc[1] == 49
    ratio = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(closeout_gain_m2=0.0, leave_clear_radius_m=0.0, utility="ratio", gain_radius_m=5.0))
    clusters, _ = ratio.score_by_gain(view, ratio.frontier_points(observed, predicted), 3,
                                      np.isfinite(view.cost_weights), observed == FREE)
    np.testing.assert_allclose(clusters.utilities, clusters.gains_m2 / np.maximum(clusters.costs_m, 1.0) - 1e-9 * clusters.costs_m)


def test_reselects_when_the_prediction_updates_with_hysteresis():
    observed, predicted = corridor_scene(p_left=0.05, p_right=0.05, right_depth=20)
    view = make_view(observed, predicted, robot_rc=(15, 35), prediction_count=1)
    policy = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(closeout_gain_m2=0.0, leave_clear_radius_m=0.0, utility="difference", gain_weight_m2_per_m=0.1, switch_margin=0.2))
    policy.act(None, info_for(view))
    first = policy.goal.cell_rc
    assert first[1] in (20, 49)
    other = 20 if first[1] == 49 else 49
    # the prediction changes: the current goal's room is now predicted walled (gain ~0.1 of before): switch
    changed = predicted.copy()
    if first[1] == 49:
        changed[10:20, 51:70] = 0.95
    else:
        changed[10:20, 0:19] = 0.95
    policy.act(None, info_for(make_view(observed, changed, robot_rc=(15, 35), prediction_count=2)))
    assert policy.goal.cell_rc[1] == other
    # the same maps again without a new prediction: no re-selection, the goal stays
    policy.act(None, info_for(make_view(observed, predicted, robot_rc=(15, 35), prediction_count=2)))
    assert policy.goal.cell_rc[1] == other
    # a new prediction that makes the first room only slightly better (< 20 %): hysteresis keeps the goal
    slightly = predicted.copy()
    if other == 20:
        slightly[10:20, 50:70] = 0.0  # right gain 20.0 vs left 19.0 (x 0.01 m²)
    else:
        slightly[10:20, 0:20] = 0.0
    policy.act(None, info_for(make_view(observed, slightly, robot_rc=(15, 35), prediction_count=3)))
    assert policy.goal.cell_rc[1] == other
    # algorithm1 never re-selects while committed
    literal = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(variant="algorithm1"))
    literal.act(None, info_for(view))
    kept = literal.goal.cell_rc
    literal.act(None, info_for(make_view(observed, changed, robot_rc=(15, 35), prediction_count=2)))
    assert literal.goal.cell_rc == kept


def test_a_pocket_by_the_robot_is_visited_before_leaving_for_a_farther_goal():
    """leave_clear_radius_m: the right door (a predicted wall behind it, so no frontier of F, but a region of the env's
    end rule 0.4 m away) comes before the big room 2.5 m away; with the radius off, or shorter than the way to the
    pocket, the gain decides alone (closing out is off: the left room's 1.9 m² would trigger it)."""
    observed, predicted = corridor_scene(p_left=0.05, p_right=0.95, right_depth=3)
    view = make_view(observed, predicted, robot_rc=(15, 45))
    leaving = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(leave_clear_radius_m=1.0, closeout_gain_m2=0.0))
    leaving.act(None, info_for(view))
    assert leaving.goal.source == "open_region" and leaving.goal.cell_rc[1] == 49
    for radius_m in (0.0, 0.2):  # off; shorter than the 0.4 m to the pocket
        racing = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(leave_clear_radius_m=radius_m, closeout_gain_m2=0.0))
        racing.act(None, info_for(view))
        assert racing.goal.source == "predicted" and racing.goal.cell_rc[1] == 20
    # a goal within the radius is no leaving: the gain decides
    near = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(leave_clear_radius_m=3.0, closeout_gain_m2=0.0))
    near.act(None, info_for(view))
    assert near.goal.source == "predicted" and near.goal.cell_rc[1] == 20


@pytest.mark.parametrize("leave_clear_radius_m", [2.0, 6.0])  # the shipped default, and a wide radius
def test_clearing_pockets_before_leaving_ends_a_training_floor_by_the_envs_rule(leave_clear_radius_m: float):
    floor = next(p for p in kth_xml_training_floors() if p.stem == "0510030938_A_40_1_102")
    env = gymnasium.make("SenseExpo-v0", predictor="none", max_steps=1500, map_source="file", map_path=str(floor), start_mode="random")
    policy = make_policy("senseexpo_frontier", leave_clear_radius_m=leave_clear_radius_m)
    info = run_policy(env, policy, 1500, seed=0)["last"]
    assert info["exploration_complete"] and info["step"] < 1500, (info["step"], info["coverage"])
    assert info["coverage"] >= 0.99
    env.close()


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="variant"):
        SenseExpoFrontierConfig(variant="fast")
    with pytest.raises(ConfigError, match="utility"):
        SenseExpoFrontierConfig(utility="product")
    with pytest.raises(ConfigError, match="gain_radius_m"):
        SenseExpoFrontierConfig(gain_radius_m=0)
    with pytest.raises(ConfigError, match="unpredicted_free_weight"):
        SenseExpoFrontierConfig(unpredicted_free_weight=1.5)
    with pytest.raises(ConfigError, match="leave_clear_radius_m"):
        SenseExpoFrontierConfig(leave_clear_radius_m=-1.0)


# ---------------------------------------------------------------------- the oracle predictor
def test_ground_truth_window_is_the_truth_with_the_outside_occupied():
    cells = np.full((10, 12), UNKNOWN, np.uint8)
    cells[2:8, 2:10] = FREE
    cells[4, 5] = OCCUPIED
    window = ground_truth_window(cells, (1, 1), 8)  # top-left 4 rows / 4 cols hang off the map
    assert window.shape == (8, 8) and window.dtype == np.float32
    assert np.all(window[:3, :] == 1.0) and np.all(window[:, :3] == 1.0)  # off-map
    np.testing.assert_array_equal(window[3:, 3:], np.where(cells[0:5, 0:5] == FREE, 0.0, 1.0))


def test_oracle_refuses_to_run_without_the_env():
    with pytest.raises(PredictorError, match="ground-truth window"):
        OraclePredictor()(np.zeros((1, 3, 16, 16), np.float32))


def test_oracle_in_the_env_predicts_the_ground_truth_of_every_unobserved_window_cell():
    env = gymnasium.make("SenseExpo-KTH-v0", predictor="oracle")
    _, info = env.reset(seed=0, options={"start_index": 0})
    base = env.unwrapped
    view = info["planner_view"]
    assert view.prediction_count == 1 and view.was_predicted.any() and not view.was_predicted.all()
    truth = np.where(base.grid.cells == FREE, 0.0, 1.0)
    predicted = view.predicted
    covered = view.was_predicted
    np.testing.assert_array_equal(predicted[covered], truth[covered])
    assert np.all(predicted[~covered & (view.observed == UNKNOWN)] == 0.5)
    env.close()


def test_oracle_ceiling_default_planner_explores_a_real_floor_to_the_end():
    """With a perfect predictor, the default planner explores a KTH test floor until no observed frontier is left."""
    floor = next(p for p in list_collection("kth") if p.name == "50052750")
    env = gymnasium.make("SenseExpo-KTH-v0", predictor="oracle", max_steps=3000, map_source="file", map_path=str(floor))
    policy = make_policy("senseexpo_frontier")
    info = run_policy(env, policy, 3000, seed=0, options={"start_index": 0})["last"]
    assert info["coverage"] >= 0.95, info["coverage"]
    assert info["step"] < 3000 and (policy.done or info["exploration_complete"] or info["coverage"] == 1.0)
    env.close()


# ---------------------------------------------------------------------- the grid DBSCAN
@pytest.mark.parametrize("eps_m, min_samples", [(0.3, 3), (0.3, 1), (0.15, 2), (0.5, 6), (0.2, 4)])
def test_grid_dbscan_gives_scikit_learns_labels_on_real_frontiers(eps_m: float, min_samples: int) -> None:
    """dbscan_cells replaces sklearn's DBSCAN in the planner: the same labels (cluster numbers, border points, noise)
    on the frontier points of partly explored real floors, at the planner's eps (0.3 m / 0.1 m, just under 3 cells)."""
    from sklearn.cluster import DBSCAN

    from senseexpo_gym.policies.grid_dbscan import dbscan_cells

    env = gymnasium.make("SenseExpo-KTH-v0", predictor="smoothing", window_cells=64, overview_cells=32)
    try:
        for seed in (0, 1):
            view = run_policy(env, make_policy("nearest_frontier"), 40, seed=seed)["last"]["planner_view"]
            points = np.argwhere(SenseExpoFrontierPolicy().frontier_points(view.observed, view.predicted))
            assert len(points) > 50
            eps_cells = eps_m / view.resolution_m
            expected = DBSCAN(eps=eps_cells, min_samples=min_samples).fit(points).labels_
            np.testing.assert_array_equal(dbscan_cells(points, eps_cells, min_samples), expected)
    finally:
        env.close()


def test_grid_dbscan_border_points_noise_and_bad_input() -> None:
    from sklearn.cluster import DBSCAN

    from senseexpo_gym.policies.grid_dbscan import dbscan_cells, neighbourhood_offsets

    rng = np.random.default_rng(3)
    points = np.unique(rng.integers(0, 25, (160, 2)), axis=0)
    rng.shuffle(points)  # any order: the labels follow the order given, as scikit-learn's do
    for eps, m in [(1.0, 3), (1.5, 4), (2.0, 5), (2.9999999999999996, 8), (3.0, 8)]:
        np.testing.assert_array_equal(dbscan_cells(points, eps, m), DBSCAN(eps=eps, min_samples=m).fit(points).labels_)
    assert len(neighbourhood_offsets(2.9999999999999996)) == 25 and len(neighbourhood_offsets(3.0)) == 29
    assert dbscan_cells(np.zeros((0, 2), np.int64), 3.0, 2).shape == (0,)
    with pytest.raises(ConfigError, match="distinct"):
        dbscan_cells(np.array([[1, 1], [1, 1]]), 2.0, 1)
    with pytest.raises(ConfigError, match="integer"):
        dbscan_cells(np.array([[1.5, 1.0]]), 2.0, 1)
    with pytest.raises(ConfigError, match="eps_cells"):
        dbscan_cells(np.array([[1, 1]]), 0.0, 1)


# ---------------------------------------------------------------------- the early-stopping selection
def test_ratio_selection_stops_early_but_picks_the_goal_full_costing_picks():
    """The default (ratio) selection stops its Dijkstra once no farther cluster can win: on real beliefs of a KTH
    floor it picks the cluster, utility and current-goal cost that costing every cluster gives."""
    env = gymnasium.make("SenseExpo-KTH-v0", predictor="smoothing", window_cells=64, overview_cells=32)
    policy = SenseExpoFrontierPolicy()
    checked = 0
    try:
        obs, info = env.reset(seed=1)
        policy.reset(1)
        for step in range(160):
            obs, _, terminated, truncated, info = env.step(policy.act(obs, info))
            if terminated or truncated:
                break
            if step % 20 != 19:
                continue
            view = info["planner_view"]
            allowed = policy._allowed_mask(view)
            clusters = policy._clusters_with_gains(view, policy.frontier_points(view.observed, view.predicted), 3, allowed,
                                                   view.observed == FREE)
            current = policy.goal.cell_rc if policy.goal is not None else None
            k, utility, extra_cost = policy._best_cluster(view, clusters, current)
            costed, full_extra_cost = policy._costed(view, clusters, current)
            if not np.isfinite(costed.utilities).any():
                assert k is None
                continue
            assert k == int(np.argmax(costed.utilities)) and utility == costed.utilities[k]
            assert extra_cost == full_extra_cost
            checked += 1
    finally:
        env.close()
    assert checked >= 5
