"""The MapEx planner's default variant: visibility regions, MapEx frontier regions, ensemble plumbing, tile cache, a real episode."""

from __future__ import annotations

import json
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import senseexpo_gym  # noqa: F401  (registers the env ids)

from senseexpo_gym.core.belief import BeliefMap
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, components_containing
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies import MapExConfig, MapExPolicy, make_policy
from senseexpo_gym.policies.mapex import mapex_frontier_mask, mapex_region_goals, resolve_uncertainty
from senseexpo_gym.policies.visibility import visibility_mask, visible_unknown_sums
from senseexpo_gym.predictors.base import Predictor
from senseexpo_gym.predictors.heuristic import SmoothingPredictor, UniformPredictor
from scenes import ConstantPredictor, RES_M, info_for, planner_view, run_policy


def make_view(observed, robot_rc, sensor_range_m=2.5, step=0, **fields):
    return planner_view(observed, robot_rc=robot_rc, sensor_range_m=sensor_range_m, step=step, **fields)


def goal_of(policy, view):
    policy.act(None, info_for(view))
    return policy.goal.cell_rc if policy.goal else None


class WholeMapPredictor(Predictor):
    """Predicts one fixed map for the single tile of a map no larger than ``window_cells`` (observed cells kept)."""

    name = "whole-map"

    def __init__(self, global_map, window_cells):
        padded = np.full((window_cells, window_cells), 0.5, np.float32)
        padded[: global_map.shape[0], : global_map.shape[1]] = global_map
        self.tile = padded

    def predict(self, windows):
        assert windows.shape[0] == 1
        out = self.tile[None].copy()
        out[windows[:, 0] > 0.5] = 0.0
        out[windows[:, 2] > 0.5] = 1.0
        return out


# ---------------------------------------------------------------------- visibility region
def test_visibility_region_stops_at_walls_and_at_range():
    blocks = np.zeros((61, 61), bool)
    blocks[:, 40] = True  # a wall 10 cells right of the centre
    mask = visibility_mask(blocks, (30, 30), 15, 250)
    assert not mask[:, 41:].any()  # nothing behind the wall
    assert mask[30, 31:41].all()  # up to and including the wall cell the ray hits
    assert mask[30, 17:30].all() and not mask[30, :14].any()  # open to the left: up to the 15-cell range
    rows, cols = np.nonzero(mask)
    assert (np.hypot(rows - 30, cols - 30) <= 15 + 1.5).all()  # (the polygon edge, rasterised, may add a cell)
    assert mask[18:43, 18:40].sum() > 0.9 * 22 * 25 * np.pi / 4  # and the open disc part is filled, not just rays
    # A pillar casts a shadow: the cells straight behind it are hidden, the ones beside it are seen.
    pillar = np.zeros((61, 61), bool)
    pillar[28:33, 35:37] = True
    mask = visibility_mask(pillar, (30, 30), 20, 250)
    assert not mask[30, 38:].any() and mask[20, 38:45].all()
    assert not visibility_mask(pillar, (30, 35), 20, 250).any()  # a centre inside a blocking cell sees nothing


def test_policy_rays_stop_at_predicted_walls_and_the_gain_counts_only_unknown_cells():
    observed = np.full((40, 80), UNKNOWN, np.uint8)
    observed[15:25, 20:40] = FREE
    agree = np.full((40, 80), 0.5, np.float32)
    other = agree.copy()
    other[:, 50:60] = 0.2  # the members disagree 15-25 cells right of the centre
    view = make_view(observed, (20, 30))
    policy = MapExPolicy([WholeMapPredictor(agree, 128), WholeMapPredictor(other, 128)], MapExConfig(window_cells=128))
    prediction = policy.global_prediction(view)
    open_gain = policy.information_gains(view, prediction, np.array([[20, 39]]))[0]
    assert open_gain > 0
    agree[:, 45] = other[:, 45] = 0.9  # both predict a wall at col 45: mean 0.9 >= 0.8 blocks
    policy = MapExPolicy([WholeMapPredictor(agree, 128), WholeMapPredictor(other, 128)], MapExConfig(window_cells=128))
    prediction = policy.global_prediction(view)
    blocks = policy.blocking_cells(view, prediction)
    assert blocks[:, 45].all() and not blocks[observed == FREE].any()
    assert policy.information_gains(view, prediction, np.array([[20, 39]]))[0] == 0
    # Only still-unknown visible cells count, whatever the values on observed cells.
    values = np.ones((40, 80))
    values[observed == FREE] = 1000.0
    mask = visibility_mask(blocks, (20, 39), 25, 250)
    gain = visible_unknown_sums(blocks, observed, values, np.array([[20, 39]]), 25, 250)[0]
    assert gain == (mask & (observed == UNKNOWN)).sum() and 0 < gain < mask.sum()


# ---------------------------------------------------------------------- frontier regions and goals
def test_mapex_frontier_regions_of_at_most_10_cells_are_ignored():
    observed = np.full((40, 40), FREE, np.uint8)
    observed[:, 0] = OCCUPIED
    observed[5:11, 1] = UNKNOWN  # 6 unknown cells on the wall: a 6 + 4 = 10-cell frontier region
    observed[20:27, 1] = UNKNOWN  # 7 cells: an 11-cell region
    frontier = mapex_frontier_mask(observed)
    assert frontier[4:12, 1:3].sum() == 10 and frontier[19:28, 1:3].sum() == 11
    goals = mapex_region_goals(observed, np.ones_like(frontier))
    assert len(goals) == 1 and len(goals[0][1]) == 11
    assert len(mapex_region_goals(observed, np.ones_like(frontier), min_region_cells=10)) == 2
    assert MapExConfig().region_cells == 11 and MapExConfig(variant="raycast").region_cells == 3
    # With only small regions left, the 3-cell fallback keeps exploring (MapEx's strict rule: done).
    observed = np.full((40, 40), FREE, np.uint8)
    observed[0, :] = observed[:, 0] = observed[-1, :] = observed[:, -1] = OCCUPIED
    observed[20, 20:22] = UNKNOWN  # a 2-cell hole in open space: a 10-cell frontier ring
    view = make_view(observed, (30, 30))
    assert mapex_frontier_mask(observed).sum() == 10
    goal = goal_of(MapExPolicy(UniformPredictor(), MapExConfig(window_cells=64)), view)
    assert goal is not None and 19 <= goal[0] <= 21 and 19 <= goal[1] <= 22
    # MapEx's strict rule finds no region; the env's rule (regions of 3 cells) still has this one, and every
    # policy falls back to it. Only when the env counts no region this small is exploration complete.
    strict = MapExPolicy(UniformPredictor(), MapExConfig(window_cells=64, fallback_region_cells=None))
    assert goal_of(strict, view) is not None and strict.goal.source == "open_region"
    strict = MapExPolicy(UniformPredictor(), MapExConfig(window_cells=64, fallback_region_cells=None))
    assert goal_of(strict, make_view(observed, (30, 30), min_frontier_region_cells=11)) is None and strict.done


def test_mapex_goal_is_the_member_nearest_the_region_mean():
    observed = np.full((30, 30), FREE, np.uint8)
    observed[0, :] = observed[:, 0] = observed[-1, :] = observed[:, -1] = OCCUPIED
    observed[1:10, 1:10] = UNKNOWN  # an L-shaped frontier whose mean is off the L
    allowed = np.ones((30, 30), bool)
    (goal, members), = mapex_region_goals(observed, allowed)
    mean = members.mean(axis=0)
    d2 = ((members - mean) ** 2).sum(axis=1)
    assert not (members == np.round(mean)).all(axis=1).any()
    assert goal == tuple(members[np.argmin(d2)])
    allowed[goal] = False  # the nearest member is not reachable: the nearest allowed member stands in
    (fallback, _), = mapex_region_goals(observed, allowed)
    ok = allowed[members[:, 0], members[:, 1]]
    assert fallback != goal and fallback == tuple(members[ok][np.argmin(d2[ok])])


def two_room_scene():
    """A walled hall open to unknown space on its left (col 25) and right (col 54) ends: two 30-cell frontier regions."""
    observed = np.full((40, 80), UNKNOWN, np.uint8)
    observed[4:36, 24:56] = OCCUPIED
    observed[5:35, 25:55] = FREE
    observed[5:35, 24] = observed[5:35, 55] = UNKNOWN
    return observed


def test_mapex_variant_prefers_the_high_variance_frontier_over_the_nearer_one():
    observed = two_room_scene()
    view = make_view(observed, (20, 45))  # nearer the right frontier
    agree = np.full((40, 80), 0.5, np.float32)
    left = agree.copy()
    left[:, 5:15] = 0.2  # the members disagree only left of the left frontier
    policy = MapExPolicy([WholeMapPredictor(agree, 128), WholeMapPredictor(left, 128)], MapExConfig(window_cells=128))
    assert policy.config.variant == "mapex" and policy.config.distance_mode == "straight_line"
    assert goal_of(policy, view)[1] == 25
    assert policy.uncertainty_method == "ensemble" and policy.prediction.method == "ensemble"
    right = agree.copy()
    right[:, 65:75] = 0.2
    policy = MapExPolicy([WholeMapPredictor(agree, 128), WholeMapPredictor(right, 128)], MapExConfig(window_cells=128))
    assert goal_of(policy, view)[1] == 54
    # The same disagreement on both sides: the nearer frontier wins (gain / straight-line distance).
    both = np.minimum(left, right)
    policy = MapExPolicy([WholeMapPredictor(agree, 128), WholeMapPredictor(both, 128)], MapExConfig(window_cells=128))
    assert goal_of(policy, view)[1] == 54
    # The score is gain / max(straight-line metres, min_distance_m), and path cost stays selectable.
    gains = policy.information_gains(view, policy.prediction, np.array([[20, 25], [20, 54]]))
    index, score = policy.best_target(view, policy.prediction, np.array([[20, 25], [20, 54]]))
    assert gains[0] > 0 and gains[1] > 0
    assert index == 1 and score == pytest.approx(gains[1] / max(9 * RES_M, 1.0))  # 0.9 m from the robot: clamped to 1 m
    path = MapExPolicy(policy.predictors, MapExConfig(window_cells=128, distance="path_cost"))
    assert path.config.distance_mode == "path_cost" and goal_of(path, view)[1] == 54


# ---------------------------------------------------------------------- ensemble plumbing
def test_ensemble_mean_and_variance_are_exact_across_members():
    observed = two_room_scene()
    view = make_view(observed, (20, 45))
    ps = [0.1, 0.4, 0.9]
    policy = MapExPolicy([ConstantPredictor(p) for p in ps], MapExConfig(window_cells=32))
    prediction = policy.global_prediction(view)
    values = np.array([np.float32(p) for p in ps], np.float64)
    unknown = observed == UNKNOWN
    np.testing.assert_array_equal(prediction.mean[unknown], np.float32(values.mean()))
    np.testing.assert_array_equal(prediction.variance[unknown], np.float32(values.var()))
    assert (prediction.mean[observed == FREE] == 0).all() and (prediction.mean[observed == OCCUPIED] == 1).all()
    assert (prediction.variance[~unknown] == 0).all() and prediction.method == "ensemble"
    # Fallbacks: one deterministic predictor -> Bernoulli p (1 - p); named methods that cannot apply raise.
    single = MapExPolicy(ConstantPredictor(0.3), MapExConfig(window_cells=32))
    assert single.uncertainty_method == "bernoulli"
    np.testing.assert_allclose(single.global_prediction(view).variance[unknown], 0.3 * 0.7, rtol=1e-6)
    with pytest.raises(ConfigError, match="at least two"):
        MapExPolicy(ConstantPredictor(0.3), MapExConfig(uncertainty="ensemble"))
    with pytest.raises(ConfigError, match="mc_dropout"):
        resolve_uncertainty([ConstantPredictor(0.3)], "mc_dropout")
    with pytest.raises(ConfigError, match="single predictor"):
        resolve_uncertainty([ConstantPredictor(0.3), ConstantPredictor(0.5)], "bernoulli")


def test_the_shipped_ensemble_name_expands_to_its_three_members():
    from senseexpo_gym.evaluation.cli import mapex_predictor_specs

    assert mapex_predictor_specs(["lama-s-ensemble"], quick=False) == ["lama-s-subset-0", "lama-s-subset-1", "lama-s-subset-2"]
    assert mapex_predictor_specs(["a.pt,b.pt"], quick=False) == ["a.pt", "b.pt"]


def test_bench_cli_and_runner_build_and_record_the_ensemble(tmp_path):
    from senseexpo_gym.evaluation.cli import build_parser, mapex_overrides
    from senseexpo_gym.evaluation.runner import EvaluationConfig, PolicySpec, make_episode_policy, evaluate, procedural_maps

    args = build_parser().parse_args(["--maps", "kth", "--mapex-predictor", "a.pt,b.pt", "c.pt"])
    assert mapex_overrides(args.mapex_predictor, False, args.env_id, {}) == {"predictor": ["a.pt", "b.pt", "c.pt"], "uncertainty": "ensemble"}
    assert mapex_overrides(["smoothing"], False, args.env_id, {}) == {"predictor": "smoothing", "uncertainty": "bernoulli"}
    assert mapex_overrides(["env"], True, args.env_id, {"predictor": "none"}) == {"uncertainty": "bernoulli"}
    env = SimpleNamespace(unwrapped=SimpleNamespace(predictor=UniformPredictor(), config=SimpleNamespace(window_cells=64)))
    policy = make_episode_policy(PolicySpec("mapex", {"predictor": ["smoothing", "none", "smoothing"]}), env)
    assert len(policy.predictors) == 3 and policy.uncertainty_method == "ensemble" and policy.config.window_cells == 64
    overrides = {"predictor": ["smoothing", "none"], "uncertainty": "ensemble"}
    config = EvaluationConfig(env_overrides={"predictor": "smoothing"}, max_steps=15, out_dir=str(tmp_path), progress=False)
    result = evaluate([PolicySpec("mapex", overrides)], procedural_maps(1, "house"), [None], [0], config)
    assert [e.termination for e in result.episodes] != ["error"], result.episodes[0].error
    assert json.loads((tmp_path / "run.json").read_text())["policies"]["mapex"] == overrides


# ---------------------------------------------------------------------- tile cache
@pytest.mark.parametrize("members", [[SmoothingPredictor()], [SmoothingPredictor(), UniformPredictor(), ConstantPredictor(0.7)]])
def test_tile_cache_gives_the_predictions_of_a_full_re_prediction(members):
    from senseexpo_gym.generators import generate_floor_plan
    from senseexpo_gym.sensors.lidar import Lidar, LidarConfig

    grid = generate_floor_plan(0, "house")
    belief = BeliefMap.for_grid(grid)
    lidar = Lidar(LidarConfig(max_range_m=4.0), grid)
    rng = np.random.default_rng(0)
    start = grid.start_poses[0]
    lidar.scan_into(belief, start, rng)
    start_rc = np.array(grid.cell_of(start.x_m, start.y_m))
    first = make_view(belief.observed.copy(), tuple(start_rc), step=0)
    reachable = np.argwhere(components_containing(grid.free_mask, [tuple(start_rc)]))
    near = reachable[np.hypot(*(reachable - start_rc).T) < 30]
    for r, c in near[rng.choice(len(near), 3)]:
        lidar.scan_into(belief, grid.cell_to_world(r + 0.5, c + 0.5) + (0.0,), rng)
    second = make_view(belief.observed.copy(), tuple(start_rc), step=10)
    tiles = -(-grid.shape[0] // 32) * -(-grid.shape[1] // 32)

    cached = MapExPolicy(members, MapExConfig(window_cells=32))
    before = cached.global_prediction(first)
    assert before.tiles_predicted == tiles
    after = cached.global_prediction(second)  # 10 steps later: refreshed from the tile cache
    full = MapExPolicy(members, MapExConfig(window_cells=32, cache_tiles=False)).global_prediction(second)
    assert 0 < after.tiles_predicted < tiles and full.tiles_predicted == tiles
    np.testing.assert_array_equal(after.mean, full.mean)
    np.testing.assert_array_equal(after.variance, full.variance)
    assert not np.array_equal(before.mean, after.mean)  # the earlier prediction object was left as it was
    assert cached.global_prediction(second) is after  # not stale yet: no refresh
    assert cached.tiles_predicted_total == tiles + after.tiles_predicted


# ---------------------------------------------------------------------- a real episode
def test_short_kth_episode_explores(data_root):
    import gymnasium as gym

    import senseexpo_gym  # noqa: F401

    env = gym.make("SenseExpo-v0", map_source="file", map_path=str(data_root / "kth" / "grids" / "50052751"),
                   predictor="smoothing", max_steps=200)
    policy = make_policy("mapex", predictor=[SmoothingPredictor(), UniformPredictor()])
    assert policy.config.variant == "mapex" and policy.uncertainty_method == "ensemble"
    infos = run_policy(env, policy, 120, seed=0)
    start, info = infos["first"]["coverage"], infos["last"]
    env.close()
    assert policy.selections >= 3 and policy.last_selection_time_s < 1.0
    assert info["coverage"] > start + 0.3, (start, info["coverage"])


def test_mc_dropout_episodes_are_reproducible_from_their_seed_whatever_torch_drew_before():
    import torch

    env = gym.make("SenseExpo-v0", floorplan_preset="house", map_pick="fixed", map_index=3, predictor="senseexpo-s", window_cells=128)

    def episode(torch_seed: int) -> tuple:
        torch.manual_seed(torch_seed)  # other torch users of the process: must not change the episode
        policy = make_policy("mapex", predictor=env.unwrapped.predictor, window_cells=128)
        assert policy.uncertainty_method == "mc_dropout"
        last = run_policy(env, policy, steps=40, seed=0)["last"]
        pose = last["planner_view"].pose
        return last["step"], round(last["coverage"], 12), round(pose.x_m, 9), round(pose.y_m, 9)

    first = episode(0)
    assert episode(12345) == first
    after_episode = torch.rand(3)  # the episode drew nothing from the process's own torch stream
    torch.manual_seed(12345)
    assert torch.equal(after_episode, torch.rand(3))
