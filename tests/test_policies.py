"""Exploration policies on hand-built belief maps: Algorithm 1 exactly, snapping, path-nearest, MapEx IG, seeding, commitment."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies import (
    MapExConfig, MapExPolicy, NearestFrontierPolicy, RandomFrontierPolicy, SenseExpoFrontierConfig,
    SenseExpoFrontierPolicy, make_policy,
)
from senseexpo_gym.policies.path_costs import best_gain_per_cost, path_cost_field_m, path_costs_to_m, reachable_mask
from senseexpo_gym.predictors.base import Predictor
from senseexpo_gym.predictors.heuristic import UniformPredictor
from scenes import RES_M, brute_force_boundary, info_for, planner_view, random_belief, run_policy


def make_view(observed, predicted=None, robot_rc=(5, 5), sensor_range_m=4.0, step=0, unknown_cost=2.0, **fields):
    return planner_view(observed, predicted, robot_rc, sensor_range_m, step, unknown_cost, **fields)


def goal_cell(policy, view, **flags):
    action = policy.act(None, info_for(view, **flags))
    np.testing.assert_allclose(action, view.action_for_cell(*policy.goal.cell_rc)) if policy.goal else None
    return policy.goal.cell_rc if policy.goal else None


# ---------------------------------------------------------------------- SenseExpo (Algorithm 1)
ALGORITHM1 = SenseExpoFrontierConfig(variant="algorithm1")


def test_senseexpo_frontier_points_are_observed_free_next_to_predicted_uncertain():
    observed, predicted = random_belief(3, [0.0999, 0.10, 0.5, 0.90, 0.9001])
    got = SenseExpoFrontierPolicy(ALGORITHM1).frontier_points(observed, predicted)
    expected = brute_force_boundary(observed, lambda r, c: 0.10 <= predicted[r, c] <= 0.90)
    assert got.any() and np.array_equal(got, expected)


def two_frontier_scene(predicted_far=0.5, predicted_near=0.5):
    """A walled room: a short frontier (6 cells) next to the robot, a long one (36 cells) 5.5 m away."""
    observed = np.full((40, 70), OCCUPIED, np.uint8)
    observed[2:38, 2:60] = FREE
    observed[2:38, 60:64] = UNKNOWN  # far frontier: column 59, rows 2..37
    observed[2:8, 0:2] = UNKNOWN  # near frontier: column 2, rows 2..7
    predicted = np.where(observed == FREE, 0.0, np.where(observed == OCCUPIED, 1.0, 0.5)).astype(np.float32)
    predicted[2:38, 60:64] = predicted_far
    predicted[2:8, 0:2] = predicted_near
    return make_view(observed, predicted, robot_rc=(5, 6))


def test_senseexpo_clusters_utilities_and_argmax():
    view = two_frontier_scene()
    policy = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(variant="algorithm1", distance_weight_m2_per_m=0.01))
    clusters = policy.cluster(view, policy.frontier_points(view.observed, view.predicted), 3)
    assert len(clusters.members_rc) == 2
    by_size = np.argsort(clusters.sizes_m2)
    near, far = by_size
    np.testing.assert_allclose(clusters.sizes_m2[[near, far]], [6 * RES_M**2, 36 * RES_M**2])
    np.testing.assert_allclose(clusters.centroids_rc[near], [4.5, 2.0])
    np.testing.assert_allclose(clusters.centroids_rc[far], [19.5, 59.0])
    # cost = straight-line metres from the robot pose to the centroid's world position
    for k in (near, far):
        x, y = view.cell_centre_m(*clusters.centroids_rc[k])
        assert clusters.costs_m[k] == pytest.approx(np.hypot(x - view.pose.x_m, y - view.pose.y_m))
    np.testing.assert_allclose(clusters.utilities, clusters.sizes_m2 - 0.01 * clusters.costs_m)
    # w = 0.01: the far cluster's 0.30 m² more area beats ~5.5 m more travel -> far wins ...
    assert clusters.utilities[far] > clusters.utilities[near]
    assert goal_cell(policy, view) == (20, 59)  # centroid (19.5, 59) rounds to row 20 (half up)
    # ... while w = 0.1 makes the travel dominate -> near wins.
    near_policy = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(variant="algorithm1", distance_weight_m2_per_m=0.1))
    assert goal_cell(near_policy, view) == (5, 2)


def test_senseexpo_ignores_frontiers_predicted_confident_and_falls_back_to_observed():
    # The far frontier is predicted confidently free: only the near one is a SenseExpo frontier.
    view = two_frontier_scene(predicted_far=0.05)
    policy = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(variant="algorithm1", distance_weight_m2_per_m=0.0))
    assert goal_cell(policy, view) == (5, 2)
    assert policy.goal.source == "predicted"
    # Every frontier predicted confidently (free / obstacle): no predicted frontier, observed ones remain.
    view = two_frontier_scene(predicted_far=0.05, predicted_near=0.95)
    policy = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(variant="algorithm1", distance_weight_m2_per_m=0.0))
    assert not policy.frontier_points(view.observed, view.predicted).any()
    assert goal_cell(policy, view) == (20, 59)  # the largest observed cluster
    assert policy.goal.source == "observed" and not policy.done


def test_senseexpo_predicted_free_region_reading_reaches_into_predicted_free_space():
    observed = np.full((30, 60), OCCUPIED, np.uint8)
    observed[2:28, 2:20] = FREE
    observed[2:28, 20:58] = UNKNOWN
    predicted = np.where(observed == FREE, 0.0, np.where(observed == OCCUPIED, 1.0, 0.5)).astype(np.float32)
    predicted[2:28, 20:40] = 0.02  # the predictor calls the next 2 m free
    view = make_view(observed, predicted, robot_rc=(15, 5))
    observed_reading = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(variant="algorithm1", dbscan_eps_m=0.3))
    assert not observed_reading.frontier_points(observed, predicted).any()  # boundary free/uncertain is at col 39
    predicted_reading = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(variant="algorithm1", free_region="predicted"))
    points = predicted_reading.frontier_points(observed, predicted)
    assert set(np.argwhere(points)[:, 1]) == {39}
    assert goal_cell(predicted_reading, view)[1] == 39


def test_senseexpo_centroid_in_an_obstacle_snaps_to_the_nearest_reachable_member():
    # An L-shaped frontier around a wall block: its centroid lies inside the block.
    observed = np.full((40, 40), OCCUPIED, np.uint8)
    observed[2:38, 2:38] = FREE
    observed[10:30, 10:30] = UNKNOWN
    observed[10:27, 10:27] = OCCUPIED  # unknown L of width 3 along the block's right and bottom sides
    predicted = np.where(observed == FREE, 0.0, np.where(observed == OCCUPIED, 1.0, 0.5)).astype(np.float32)
    view = make_view(observed, predicted, robot_rc=(35, 35))
    policy = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(variant="algorithm1", dbscan_eps_m=0.3))
    clusters = policy.cluster(view, policy.frontier_points(observed, predicted), 3)
    assert len(clusters.members_rc) == 1
    centroid = clusters.centroids_rc[0]
    assert observed[int(round(centroid[0])), int(round(centroid[1]))] != FREE
    cell = goal_cell(policy, view)
    members = clusters.members_rc[0]
    allowed = reachable_mask(view.cost_weights, view.robot_cell)
    ok = members[allowed[members[:, 0], members[:, 1]]]
    d2 = ((ok - centroid) ** 2).sum(axis=1)
    assert tuple(ok[np.argmin(d2)]) == cell and allowed[cell]


def test_senseexpo_done_only_when_no_observed_frontier_remains():
    observed = np.full((20, 20), OCCUPIED, np.uint8)
    observed[2:18, 2:18] = FREE
    view = make_view(observed, robot_rc=(10, 10))
    policy = SenseExpoFrontierPolicy()
    action = policy.act(None, info_for(view))
    assert policy.done and policy.goal is None
    np.testing.assert_allclose(action, view.action_for(view.pose.x_m, view.pose.y_m))


def test_senseexpo_closes_out_like_nearest_frontier_when_the_prediction_shows_nothing_worth_a_detour():
    """A far frontier with a tiny predicted gain, and a near one behind which a wall is predicted (so not in F):
    by utility SenseExpo drives to the far one; closing out, it takes the near region of the env's rule (pockets-first,
    which would take the near region too, is off: this is the close-out's test)."""
    from senseexpo_gym.policies.base import OPEN_REGION

    observed = np.full((30, 60), OCCUPIED, np.uint8)
    observed[2:28, 2:58] = FREE
    observed[14, 50:53] = UNKNOWN  # far: predicted open, about 0.015 m2 behind it
    observed[14, 10:14] = UNKNOWN  # near: a wall predicted behind it
    predicted = np.where(observed == FREE, 0.0, np.where(observed == OCCUPIED, 1.0, 0.5)).astype(np.float32)
    predicted[14, 10:14] = 0.95
    view = make_view(observed, predicted, robot_rc=(20, 6), was_predicted=np.ones(observed.shape, bool))
    by_utility = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(closeout_gain_m2=0.0, leave_clear_radius_m=0.0))
    assert goal_cell(by_utility, view)[1] >= 48 and by_utility.goal.source == "predicted"
    closing = SenseExpoFrontierPolicy(SenseExpoFrontierConfig(closeout_gain_m2=0.5, leave_clear_radius_m=0.0))
    cell = goal_cell(closing, view)
    assert closing.goal.source == OPEN_REGION and abs(cell[0] - 14) <= 1 and 9 <= cell[1] <= 14
    # A new prediction while closing out does not pull it back to the far speck.
    later = make_view(observed, predicted, robot_rc=(20, 6), was_predicted=np.ones(observed.shape, bool), prediction_count=1)
    assert goal_cell(closing, later) == cell
    # A big predicted-open area ends the close-out: re-selection switches to it.
    observed[3:12, 40:56] = UNKNOWN  # 144 cells, 0.72 m2 predicted free
    predicted = np.where(observed == FREE, 0.0, np.where(observed == OCCUPIED, 1.0, 0.5)).astype(np.float32)
    predicted[14, 10:14] = 0.95
    opened = make_view(observed, predicted, robot_rc=(20, 6), was_predicted=np.ones(observed.shape, bool), prediction_count=2)
    assert goal_cell(closing, opened) != cell and closing.goal.source == "predicted"


# ---------------------------------------------------------------------- nearest frontier
def test_nearest_frontier_is_path_nearest_not_euclid_nearest():
    observed = np.full((40, 60), OCCUPIED, np.uint8)
    observed[2:38, 2:58] = FREE
    observed[0:29, 44:47] = OCCUPIED  # a wall from the top; the way round passes below row 29
    observed[5:10, 58:60] = UNKNOWN  # frontier A (col 57): beyond the wall
    observed[5:10, 0:2] = UNKNOWN  # frontier B (col 2): on the robot's side, farther in a straight line
    robot = (6, 38)
    view = make_view(observed, robot_rc=robot)
    assert np.hypot(7 - robot[0], 57 - robot[1]) < np.hypot(7 - robot[0], 2 - robot[1])
    field = path_cost_field_m(view.cost_weights, view.robot_cell, RES_M)
    assert np.isfinite(field[7, 57]) and field[7, 57] > field[7, 2]
    assert goal_cell(NearestFrontierPolicy(), view) == (7, 2)
    # Without the wall the Euclid-nearest frontier is also the path-nearest one.
    observed[0:29, 44:47] = FREE
    observed[0:2, 44:47] = OCCUPIED
    assert goal_cell(NearestFrontierPolicy(), make_view(observed, robot_rc=robot)) == (7, 57)


@pytest.mark.parametrize("low, high", [(1.0, 4.0), (1e-3, 1e3)])  # the bucket queue; a range too wide for it (the heap)
def test_path_cost_field_matches_scikit_image_mcp_geometric(low, high):
    from skimage.graph import MCP_Geometric

    rng = np.random.default_rng(5)
    weights = rng.uniform(low, high, size=(50, 70)).astype(np.float32)
    weights[rng.random((50, 70)) < 0.25] = np.inf
    weights[20, 30] = 1.0
    field = path_cost_field_m(weights, (20, 30), RES_M)
    costs, _ = MCP_Geometric(np.where(np.isfinite(weights), weights, np.inf).astype(np.float64)).find_costs([(20, 30)])
    reached = np.isfinite(field)
    assert reached.sum() > 100
    assert np.array_equal(reached, np.isfinite(costs))
    np.testing.assert_allclose(field[reached], costs[reached] * RES_M, rtol=1e-6)  # float32 weights
    # Early stop: the targets get their exact cost, far cells stay unsettled.
    targets = np.argwhere(reached)[:3]
    partial = path_cost_field_m(weights, (20, 30), RES_M, targets)
    np.testing.assert_allclose(partial[targets[:, 0], targets[:, 1]], field[targets[:, 0], targets[:, 1]])
    assert np.isfinite(partial).sum() < reached.sum()


@pytest.mark.parametrize("weights_kind", ["uniform_float32", "cost_map_levels", "uniform_float64"])
def test_bucket_queue_search_equals_the_binary_heap_search(weights_kind, monkeypatch):
    """Dial's bucket queue gives the heap's costs to the last bit, and the same early stops and ties."""
    from senseexpo_gym.policies import path_costs

    def searches(*args, **kwargs):
        dial = fn(*args, **kwargs)
        monkeypatch.setattr(path_costs, "MAX_BUCKETS", 0)  # forces the binary-heap search
        heap = fn(*args, **kwargs)
        monkeypatch.undo()
        return dial, heap

    rng = np.random.default_rng(3)
    for trial in range(40):
        h, w = rng.integers(5, 50, size=2)
        if weights_kind == "uniform_float32":
            weights = rng.uniform(1.0, 4.0, size=(h, w)).astype(np.float32)
        elif weights_kind == "cost_map_levels":  # free / unknown levels of the navigator's map: many exact ties
            weights = rng.choice(np.array([1.0, 3.0], np.float32), size=(h, w))
        else:
            weights = rng.uniform(0.3, 2.0, size=(h, w))
        weights[rng.random((h, w)) < 0.2] = np.inf
        robot = (int(rng.integers(h)), int(rng.integers(w)))
        weights[robot] = 1.0
        targets = rng.integers(0, [h, w], size=(int(rng.integers(1, 12)), 2))
        gains = rng.uniform(0.0, 5.0, size=len(targets)) * (rng.random(len(targets)) < 0.8)
        fn = path_cost_field_m
        for args in ((), (targets,), (targets, True)):
            dial, heap = searches(weights, robot, RES_M, *args)
            assert np.array_equal(dial, heap), (trial, len(args))
        fn = best_gain_per_cost
        for also in (None, (int(rng.integers(h)), int(rng.integers(w)))):
            dial, heap = searches(weights, robot, RES_M, targets, gains, 0.5, also_cost_rc=also)
            assert dial == heap, trial
    if weights_kind == "cost_map_levels":  # the navigator's cost map of a partly explored KTH floor, every settled cost
        import gymnasium

        env = gymnasium.make("SenseExpo-KTH-v0", predictor="smoothing", window_cells=64, overview_cells=32)
        try:
            view = run_policy(env, NearestFrontierPolicy(), 40, seed=0)["last"]["planner_view"]
        finally:
            env.close()
        fn = path_cost_field_m
        dial, heap = searches(view.cost_weights, view.robot_cell, view.resolution_m)
        assert np.isfinite(dial).sum() > 5000 and np.array_equal(dial, heap)


def test_best_gain_per_cost_equals_brute_force():
    rng = np.random.default_rng(11)
    for trial in range(20):
        weights = rng.uniform(1.0, 3.0, size=(40, 50)).astype(np.float32)
        weights[rng.random((40, 50)) < 0.2] = np.inf
        weights[20, 25] = 1.0
        targets = rng.integers(0, [40, 50], size=(12, 2))
        gains = rng.uniform(0.0, 5.0, size=12) * (rng.random(12) < 0.8)
        costs = path_costs_to_m(weights, (20, 25), RES_M, targets)
        scores = np.where(np.isfinite(costs), gains / np.maximum(costs, 0.5), -np.inf)
        found = best_gain_per_cost(weights, (20, 25), RES_M, targets, gains, 0.5)
        if not np.isfinite(scores).any():
            assert found is None
            continue
        index, cost_m, score, _ = found
        assert score == pytest.approx(scores.max())
        assert cost_m == pytest.approx(costs[index]) and scores[index] == pytest.approx(scores.max())
        # a cell whose cost the caller needs as well is settled before the search stops (inf when unreachable)
        also = (int(rng.integers(40)), int(rng.integers(50)))
        also_cost = best_gain_per_cost(weights, (20, 25), RES_M, targets, gains, 0.5, also_cost_rc=also).also_cost_m
        assert also_cost == path_costs_to_m(weights, (20, 25), RES_M, np.array([also]))[0]


# ---------------------------------------------------------------------- MapEx
class FixedPredictor(Predictor):
    """Predicts a fixed whole-map probability map, cut into the policy's tiles (row-major, ``window_cells`` side)."""

    name = "fixed"

    def __init__(self, global_map, window_cells=32):
        h, w = global_map.shape
        s = window_cells
        padded = np.full((-(-h // s) * s, -(-w // s) * s), 0.5, np.float32)
        padded[:h, :w] = global_map
        self.tiles = np.stack([padded[r : r + s, c : c + s] for r in range(0, h, s) for c in range(0, w, s)])

    def predict(self, windows):
        out = self.tiles.copy()
        out[windows[:, 0] > 0.5] = 0.0
        out[windows[:, 2] > 0.5] = 1.0
        return out


def mapex_scene():
    """A free corridor (walls above and below) with unknown space at both open ends, 2.5 m lidar."""
    observed = np.full((32, 64), OCCUPIED, np.uint8)
    observed[2:30, 2:62] = UNKNOWN
    observed[11:21, 24:40] = OCCUPIED
    observed[12:20, 24:40] = FREE  # frontiers: col 24 (left end) and col 39 (right end)
    return make_view(observed, robot_rc=(16, 32), sensor_range_m=2.5)


def test_mapex_prefers_the_frontier_facing_high_variance_unknown_space():
    view = mapex_scene()
    agree = np.full((32, 64), 0.5, np.float32)
    right = agree.copy()
    right[:, 58:62] = 0.2  # the members disagree only right of the right frontier (within its 2.5 m)
    policy = MapExPolicy([FixedPredictor(agree), FixedPredictor(right)], MapExConfig(window_cells=32, variant="raycast"))  # mapex variant: tests/test_mapex.py
    assert goal_cell(policy, view) == (16, 39)
    assert policy.prediction.method == "ensemble"
    np.testing.assert_allclose(policy.prediction.variance[5, 59], np.var([0.5, 0.2]), rtol=1e-5)
    gains = policy.information_gains(view, policy.prediction, np.array([[16, 24], [16, 39]]))
    assert gains[0] == 0 and gains[1] > 0
    left = agree.copy()
    left[:, 2:6] = 0.2  # mirrored: the left frontier wins although the right one is nearer
    policy = MapExPolicy([FixedPredictor(agree), FixedPredictor(left)], MapExConfig(window_cells=32, variant="raycast"))
    assert goal_cell(policy, view) == (16, 24)


def test_mapex_selection_equals_brute_force_gain_per_path_cost():
    view = many_frontier_view()
    from senseexpo_gym.core.completion import open_frontier_goals

    targets = np.array([cell for cell, _ in open_frontier_goals(view.observed, reachable_mask(view.cost_weights, view.robot_cell), 3)])
    assert len(targets) == 16
    rng = np.random.default_rng(2)
    for trial in range(5):
        members = [FixedPredictor(rng.uniform(0.0, 0.7, size=(40, 80)).astype(np.float32)) for _ in range(3)]
        policy = MapExPolicy(members, MapExConfig(window_cells=32, sensor_range_m=1.0 + trial, min_distance_m=0.5, variant="raycast"))
        prediction = policy.global_prediction(view)
        gains = policy.information_gains(view, prediction, targets)
        costs = path_costs_to_m(view.cost_weights, view.robot_cell, RES_M, targets)
        scores = gains / np.maximum(costs, 0.5)
        index, score = policy.best_target(view, prediction, targets)
        assert score == pytest.approx(scores.max()) and scores[index] == pytest.approx(scores.max())


def test_mapex_rays_stop_at_predicted_obstacles():
    view = mapex_scene()
    agree = np.full((32, 64), 0.5, np.float32)
    behind = agree.copy()
    behind[:, 50:62] = 0.2
    targets = np.array([[16, 39]])
    policy = MapExPolicy([FixedPredictor(agree), FixedPredictor(behind)], MapExConfig(window_cells=32))
    unblocked = policy.information_gains(view, policy.global_prediction(view), targets)[0]
    agree[:, 45], behind[:, 45] = 0.95, 0.95  # both members predict a wall at col 45 (mean >= 0.8 blocks)
    policy = MapExPolicy([FixedPredictor(agree), FixedPredictor(behind)], MapExConfig(window_cells=32))
    blocked = policy.information_gains(view, policy.global_prediction(view), targets)[0]
    assert unblocked > 0 and blocked == 0


class DropoutNetPredictor(Predictor):
    """A tiny torch model with dropout that predict() runs in eval mode (as a real wrapper would)."""

    name = "dropout-net"

    def __init__(self):
        torch.manual_seed(0)
        self.model = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3, padding=1), torch.nn.Dropout(0.5), torch.nn.Conv2d(4, 1, 1)).eval()

    def predict(self, windows):
        self.model.eval()
        with torch.no_grad():
            return torch.sigmoid(self.model(torch.from_numpy(windows)))[:, 0].numpy()


def test_mapex_single_torch_predictor_uses_mc_dropout():
    view = mapex_scene()
    predictor = DropoutNetPredictor()
    policy = MapExPolicy(predictor, MapExConfig(window_cells=32, mc_dropout_samples=4))
    prediction = policy.global_prediction(view)
    assert prediction.method == "mc_dropout"
    assert prediction.variance[view.observed == UNKNOWN].max() > 1e-4
    assert not any(m.training for m in predictor.model.modules())  # dropout is off again afterwards
    windows = np.zeros((1, 3, 32, 32), np.float32)
    windows[:, 1] = 1
    np.testing.assert_array_equal(predictor(windows), predictor(windows))  # deterministic again
    predictor.model[1].p = 0.0  # dropout that drops nothing gives no variance: the Bernoulli fallback is used
    assert MapExPolicy(predictor, MapExConfig(window_cells=32)).global_prediction(view).method == "bernoulli"


def test_mapex_uses_mc_dropout_with_the_library_torch_predictor():
    from senseexpo_gym.predictors.nets.senseexpo_net import SenseExpoNet
    from senseexpo_gym.predictors.torch_predictor import TorchPredictor

    torch.manual_seed(0)
    predictor = TorchPredictor(SenseExpoNet())  # its predict() calls model.eval(): dropout must still sample
    prediction = MapExPolicy(predictor, MapExConfig(window_cells=32)).global_prediction(mapex_scene())
    assert prediction.method == "mc_dropout"
    assert prediction.variance.max() > 0


def test_mapex_tiles_are_encoded_exactly_like_the_env_windows():
    from senseexpo_gym.core.belief import BeliefMap
    from senseexpo_gym.generators import generate_floor_plan
    from senseexpo_gym.sensors.lidar import Lidar, LidarConfig

    grid = generate_floor_plan(0, "house")
    belief = BeliefMap.for_grid(grid)
    Lidar(LidarConfig(max_range_m=6.0), grid).scan_into(belief, grid.start_poses[0], np.random.default_rng(0))
    policy = MapExPolicy(UniformPredictor(), MapExConfig(window_cells=64))
    tiles, centres = policy.prediction_service.encode_tiles(belief.observed)
    assert len(centres) == 2 * 3  # 120 x 150 cells in 64-cell tiles
    for tile, centre in zip(tiles, centres):
        np.testing.assert_array_equal(tile, belief.local_window(centre, 64))
    assert tiles[:, 0].sum() == (belief.observed == FREE).sum()  # every observed free cell is in exactly one tile


# ---------------------------------------------------------------------- random, commitment, config
def many_frontier_view():
    """A free hall with 16 small unknown patches (each gives a ring of frontier cells)."""
    observed = np.full((40, 80), OCCUPIED, np.uint8)
    observed[2:38, 2:78] = FREE
    for r in (10, 28):
        for k in range(8):
            c = 10 + 8 * k
            observed[r - 1 : r + 2, c - 1 : c + 2] = UNKNOWN
    return make_view(observed, robot_rc=(20, 40))


def test_random_frontier_is_seeded():
    view = many_frontier_view()

    def sequence(seed):
        policy = RandomFrontierPolicy()
        policy.reset(seed)
        out = []
        for _ in range(6):
            out.append(goal_cell(policy, view))
            policy.act(None, info_for(view, goal_unreachable=True))  # drop it; the next act picks again
            out.append(policy.goal.cell_rc)
        return out

    assert sequence(1) == sequence(1)
    assert sequence(1) != sequence(2)
    assert len(set(sequence(3))) > 3


def test_goal_commitment_and_the_envs_given_up_places():
    view = many_frontier_view()
    policy = NearestFrontierPolicy()
    first = goal_cell(policy, view)
    for _ in range(5):
        assert goal_cell(policy, view) == first  # committed
    # The env gave the goal up (here: reached) and marked the cells around it: the policy drops it
    # and no new goal goes there. The policy keeps no memory of its own: the env's mask is the one.
    r, c = first
    given_up = np.zeros(view.shape, bool)
    given_up[r - 5 : r + 6, c - 5 : c + 6] = True
    view_after = make_view(view.observed, robot_rc=(20, 40), given_up=given_up)
    second = goal_cell(policy, view_after, goal_given_up=True)
    assert second != first and not given_up[second]
    assert goal_cell(NearestFrontierPolicy(), view) == first  # without the env's mask the same frontier again
    # Unreachable or timed out: dropped and chosen afresh (the env marks it, the next view carries that).
    selections = policy.selections
    assert goal_cell(policy, view_after, goal_unreachable=True) == second and policy.selections == selections + 1
    assert goal_cell(policy, view_after, goal_timed_out=True) == second and policy.selections == selections + 2
    # A goal whose frontier vanished (its unknown patch got observed) is dropped, and another one taken.
    observed = view.observed.copy()
    r, c = second
    observed[r - 3 : r + 4, c - 3 : c + 4][observed[r - 3 : r + 4, c - 3 : c + 4] == UNKNOWN] = FREE
    fourth = goal_cell(policy, make_view(observed, robot_rc=(20, 40), given_up=given_up))
    assert fourth not in (first, second)
    policy.reset(0)
    assert policy.goal is None and not policy.done


class SeesNothing(NearestFrontierPolicy):
    """A policy whose own selection never finds a goal (e.g. one that only trusts a prediction that saw nothing)."""

    def select_goal(self, view, allowed):
        return None


def test_a_policy_that_sees_no_goal_falls_back_to_the_envs_rule():
    """A policy's own selection can be empty while the env's rule still has an open region: that region is taken,
    and only when the env's rule has none either is the policy done (the env then reports exploration complete)."""
    from senseexpo_gym.core.completion import exploration_complete
    from senseexpo_gym.policies.base import OPEN_REGION

    observed = np.full((30, 30), OCCUPIED, np.uint8)
    observed[2:28, 2:28] = FREE
    observed[14, 20:24] = UNKNOWN  # a 4-cell unknown strip: a frontier region of 10 cells
    view = make_view(observed, robot_rc=(6, 6))
    policy = SeesNothing()
    assert goal_cell(policy, view) is not None and policy.goal.source == OPEN_REGION and not policy.done
    assert abs(policy.goal.cell_rc[0] - 14) <= 1 and 19 <= policy.goal.cell_rc[1] <= 24
    assert not exploration_complete(view.observed, view.cost_weights, view.robot_cell)
    # The env counts only regions of min_frontier_region_cells: with 11 this one is not work left.
    stricter = make_view(observed, robot_rc=(6, 6), min_frontier_region_cells=11)
    fresh = SeesNothing()
    assert goal_cell(fresh, stricter) is None and fresh.done
    assert exploration_complete(view.observed, view.cost_weights, view.robot_cell, min_region_cells=11)
    # ... and a region the env gave up is not work left either.
    given_up = np.zeros(observed.shape, bool)
    given_up[10:19, 16:28] = True
    fresh = SeesNothing()
    assert goal_cell(fresh, make_view(observed, robot_rc=(6, 6), given_up=given_up)) is None and fresh.done
    assert exploration_complete(view.observed, view.cost_weights, view.robot_cell, given_up)


def test_every_policy_is_done_on_a_closed_explored_room_and_bad_configs_raise():
    observed = np.full((20, 20), OCCUPIED, np.uint8)
    observed[2:18, 2:18] = FREE
    view = make_view(observed, robot_rc=(10, 10))
    for name in ("nearest_frontier", "senseexpo_frontier", "mapex", "random_frontier", "learned_frontier"):
        policy = make_policy(name, predictor=UniformPredictor(), **({"window_cells": 32} if name == "mapex" else {}))
        policy.act(None, info_for(view))
        assert policy.done, name
    with pytest.raises(ConfigError, match="dbscan_eps_m"):
        SenseExpoFrontierConfig(dbscan_eps_m=0)
    with pytest.raises(ConfigError, match="obstacle_above"):
        SenseExpoFrontierConfig(free_below=0.5, obstacle_above=0.4)
    with pytest.raises(ConfigError, match="mc_dropout_samples"):
        MapExConfig(mc_dropout_samples=1)
    with pytest.raises(ConfigError, match="unknown policy"):
        make_policy("greedy")
    with pytest.raises(ConfigError, match="needs a predictor"):
        make_policy("mapex")
    with pytest.raises(ConfigError, match="bad config"):
        make_policy("nearest_frontier", min_region_size=3)
    with pytest.raises(ConfigError, match="planner_view"):
        NearestFrontierPolicy().act(None, {})
