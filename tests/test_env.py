"""The SenseExpo Gymnasium environments: API conformance, determinism, safety, metrics, bad input."""

from __future__ import annotations

import math

import cv2
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import senseexpo_gym
from senseexpo_gym.core.grid import FREE, UNKNOWN
from senseexpo_gym.envs import ENV_SPECS
from senseexpo_gym.envs.exploration_env import ExplorationEnv
from senseexpo_gym.errors import ActionError, ConfigError, PredictorError
from senseexpo_gym.metrics import metrics_from_maps
from senseexpo_gym.predictors.base import Predictor

SMALL = {"window_cells": 64, "overview_cells": 64, "lidar": {"num_beams": 180}}


@pytest.fixture(autouse=True)
def _data_env(data_root, monkeypatch):
    monkeypatch.setenv("SENSEEXPO_DATA", str(data_root))


def robot_overlaps_wall(env: ExplorationEnv) -> bool:
    """Exact disk-vs-cell-square test of the robot against every non-free ground-truth cell."""
    grid = env.unwrapped.grid
    pose = env.unwrapped._body.pose
    radius_cells = env.unwrapped.config.robot.radius_m / grid.resolution_m
    r, c = grid.world_to_cell(pose.x_m, pose.y_m)
    k = int(math.ceil(radius_cells)) + 1
    r0, c0 = int(r) - k, int(c) - k
    rows = np.arange(r0, r0 + 2 * k + 1)
    cols = np.arange(c0, c0 + 2 * k + 1)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    h, w = grid.shape
    inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    blocked = np.ones(rr.shape, bool)
    blocked[inside] = grid.cells[rr[inside], cc[inside]] != FREE
    nearest_r = np.clip(r, rr, rr + 1)
    nearest_c = np.clip(c, cc, cc + 1)
    dist = np.hypot(nearest_r - r, nearest_c - c)
    return bool(np.any(blocked & (dist < radius_cells - 1e-6)))


@pytest.mark.parametrize("env_id", sorted(ENV_SPECS))
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id, **SMALL)
    gym_check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", sorted(ENV_SPECS))
def test_sb3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, **SMALL)
    sb3_check_env(env.unwrapped, warn=True)
    env.close()


def test_make_in_fresh_process():
    import subprocess
    import sys

    code = "import gymnasium; env = gymnasium.make('senseexpo_gym:SenseExpo-v0'); o, i = env.reset(seed=1); print(sorted(o))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "observed" in out.stdout and "overview" in out.stdout


def test_observation_shapes_and_no_ground_truth():
    env = gym.make("SenseExpo-v0", render_mode="rgb_array")
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert obs["observed"].shape == (3, 256, 256) and obs["observed"].dtype == np.uint8
    # one-hot channels: every cell is exactly one of free / uncertain / obstacle
    assert np.all(obs["observed"].astype(int).sum(axis=0) == 255)
    view = info["planner_view"]
    assert not view.observed.flags.writeable and not view.predicted.flags.writeable
    # the view shares memory with the env's belief (no copy per step)
    assert np.shares_memory(view.observed, env.unwrapped._belief.observed)
    # nothing handed to a policy is the ground truth
    gt = env.unwrapped.grid.cells
    for value in list(obs.values()) + [view.observed, view.predicted, view.cost_weights]:
        assert not np.shares_memory(value, gt)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    env.close()


def test_async_vector_env_200_steps():
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make("SenseExpo-v0", **SMALL) for _ in range(2)])
    envs.reset(seed=[0, 1])
    envs.action_space.seed(0)
    total = 0.0
    for _ in range(200):
        _, reward, _, _, _ = envs.step(envs.action_space.sample())
        total += float(np.sum(reward))
    envs.close()
    assert total > 0


def _rollout(seed: int, steps: int = 60, **kwargs):
    env = gym.make("SenseExpo-v0", lidar={"num_beams": 360, "range_noise_std_m": 0.02, "dropout_prob": 0.1}, **kwargs)
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    trace = []
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        pose = env.unwrapped._body.pose
        trace.append((pose, reward, obs["observed"].tobytes(), obs["predicted"].tobytes()))
        if terminated or truncated:
            break
    observed = env.unwrapped._belief.observed.copy()
    env.close()
    return trace, observed


def test_same_seed_same_episode_different_seed_differs():
    a, obs_a = _rollout(5)
    b, obs_b = _rollout(5)
    c, obs_c = _rollout(6)
    assert a == b and np.array_equal(obs_a, obs_b)
    assert a != c


def test_incremental_metrics_equal_full_recount():
    env = gym.make("SenseExpo-v0", predict_every_steps=3)
    obs, info = env.reset(seed=2)
    env.action_space.seed(2)
    for _ in range(150):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    inner = env.unwrapped
    full = metrics_from_maps(inner.grid, inner._belief.observed, inner._belief.predicted)  # the whole-map reference
    assert info["coverage"] == pytest.approx(full.coverage, abs=1e-12)
    assert info["map_coverage"] == pytest.approx(full.map_coverage, abs=1e-12)
    assert info["map_accuracy"] == pytest.approx(full.map_accuracy, abs=1e-12)
    assert info["correct_map_coverage"] == pytest.approx(full.correct_map_coverage, abs=1e-12)
    assert info["prediction_accuracy"] == pytest.approx(full.prediction_accuracy, abs=1e-12)
    assert info["occupied_iou"] == pytest.approx(full.occupied_iou, abs=1e-12)
    assert 0.0 <= info["occupied_iou"] <= 1.0
    recount = np.count_nonzero((inner._belief.observed != UNKNOWN) & inner.grid.coverage) / inner.grid.coverage.sum()
    assert info["coverage"] == pytest.approx(recount, abs=1e-12)
    assert 0 < info["coverage"] < 1


def test_reward_is_new_area():
    env = gym.make("SenseExpo-v0", step_cost=0.01)
    obs, info = env.reset(seed=4)
    env.action_space.seed(4)
    area_before = info["coverage"] * env.unwrapped.grid.coverage_area_m2
    total = 0.0
    for _ in range(30):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total += reward
    area_after = info["coverage"] * env.unwrapped.grid.coverage_area_m2
    assert total == pytest.approx(area_after - area_before - 30 * 0.01, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("env_id", ["SenseExpo-KTH-v0", "SenseExpo-MRPB-v0", "SenseExpo-HouseExpo-v0"])
def test_random_goals_never_inside_wall_never_frees_a_wall(env_id):
    """>= 3,400 random-goal steps per dataset (10,200 in all): the robot never overlaps a wall; no wall cell is observed free."""
    steps_wanted, episode_steps = 3400, 400
    env = gym.make(env_id, window_cells=64, overview_cells=64, predictor="none", predict_every_steps=50)
    rng = np.random.default_rng(0)
    steps, episode = 0, 0
    while steps < steps_wanted:
        env.reset(seed=episode)
        for t in range(episode_steps):
            if t % 40 == 0:
                goal = rng.uniform(-1, 1, 2).astype(np.float32)
            _, _, terminated, truncated, _ = env.step(goal)
            steps += 1
            assert not robot_overlaps_wall(env), f"{env_id} episode {episode} step {t}: robot inside a wall"
            if terminated or truncated:
                break
        inner = env.unwrapped
        wrongly_free = (inner._belief.observed == FREE) & (inner.grid.cells != FREE)
        assert not wrongly_free.any(), f"{env_id}: {int(wrongly_free.sum())} wall cells observed free"
        episode += 1
    assert steps >= steps_wanted
    env.close()


@pytest.mark.parametrize(
    "bad_action, match",
    [
        (np.array([np.nan, 0.0], np.float32), "finite"),
        (np.array([np.inf, 0.0], np.float32), "finite"),
        (np.array([1.5, 0.0], np.float32), r"\[-1, 1\]"),
        (np.zeros(3, np.float32), "shape"),
        ("left", "numeric"),
    ],
)
def test_bad_actions_raise_clear_errors(bad_action, match):
    env = gym.make("SenseExpo-v0", **SMALL)
    env.reset(seed=0)
    with pytest.raises(ActionError, match=match):
        env.unwrapped.step(bad_action)


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"lidar": {"max_range_m": -1.0}}, "max_range_m"),
        ({"lidar": {"num_beams": 0}}, "num_beams"),
        ({"window_cells": 8192}, "window_cells"),
        ({"max_steps": 0}, "max_steps"),
        ({"map_source": "moon"}, "map_source"),
        ({"no_such_field": 1}, "no_such_field"),
        ({"robot": {"radius_m": 0}}, "radius_m"),
        ({"predictor": "no-such-model"}, "no-such-model"),
    ],
)
def test_bad_configs_raise_clear_errors(overrides, field):
    with pytest.raises(ConfigError, match=field):
        ExplorationEnv(**overrides)


class _GarbagePredictor(Predictor):
    name = "garbage"

    def __init__(self, mode: str) -> None:
        self.mode = mode

    def predict(self, windows):
        n, _, h, w = windows.shape
        if self.mode == "shape":
            return np.zeros((n, h // 2, w), np.float32)
        if self.mode == "range":
            return np.full((n, h, w), 1.5, np.float32)
        if self.mode == "nan":
            return np.full((n, h, w), np.nan, np.float32)
        return np.zeros((n, h, w), np.int64)


@pytest.mark.parametrize("mode, match", [("shape", "shape"), ("range", "outside"), ("nan", "NaN"), ("dtype", "dtype")])
def test_predictor_returning_garbage_raises(mode, match):
    env = ExplorationEnv(predictor=_GarbagePredictor(mode), **SMALL)
    with pytest.raises(PredictorError, match=match):
        env.reset(seed=0)


def test_mapex_preset_matches_mapex_setup():
    env = gym.make("SenseExpo-KTH-MapEx-v0")
    cfg = env.unwrapped.config
    assert (cfg.resolution_m, cfg.lidar.num_beams, cfg.lidar.max_range_m, cfg.robot.step_length_m, cfg.max_steps) == (0.1, 2500, 20.0, 0.3, 1000)
    assert cfg.lidar.fov_rad == pytest.approx(2 * math.pi)
    obs, info = env.reset(seed=0)
    assert env.unwrapped.grid.source == "kth-grid"
    # a published MapEx start pose is used
    pose = env.unwrapped._body.pose
    assert any(math.hypot(pose.x_m - p.x_m, pose.y_m - p.y_m) < 1e-9 for p in env.unwrapped.grid.start_poses)


@pytest.mark.parametrize("corner", [(1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0)])
def test_extreme_actions_are_valid_goals(corner):
    """The action space's bounds map onto the map's corner cells (the far edge itself belongs to no cell)."""
    env = gym.make("SenseExpo-House-v0", **SMALL)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array(corner, np.float32))
    view = info["planner_view"]
    row, col = view.cell_of(*env.unwrapped._goal_xy_m)
    h, w = view.shape
    assert row == (0 if corner[1] > 0 else h - 1) and col == (w - 1 if corner[0] > 0 else 0)


def test_truncated_at_max_steps():
    env = gym.make("SenseExpo-v0", max_steps=7, **SMALL)
    env.reset(seed=0)
    flags = [env.step(np.zeros(2, np.float32))[3] for _ in range(7)]
    assert flags == [False] * 6 + [True]


def test_terminates_when_coverage_target_reached():
    env = gym.make("SenseExpo-House-v0", coverage_target=0.05, **SMALL)
    _, info = env.reset(seed=0)
    assert info["coverage"] > 0
    terminated = False
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    assert terminated and info["coverage"] >= 0.05


def test_version_exported():
    assert senseexpo_gym.__version__


def reference_overview(observed: np.ndarray, predicted: np.ndarray, side_px: int) -> np.ndarray:
    """Channels 0-1 of the overview from whole maps: rounded block means of the grey levels (free 255, unknown 128,
    wall 0) and of the observation's probability bytes (cv2.convertScaleAbs, the predicted window's conversion), blocks
    past the map and pixels past it reading unknown grey (128)."""
    h, w = observed.shape
    block = math.ceil(max(h, w) / side_px)
    ph, pw = math.ceil(h / block), math.ceil(w / block)
    grey = np.full((ph * block, pw * block), 128, np.int64)
    prob = np.full((ph * block, pw * block), 128, np.int64)
    grey[:h, :w] = np.array([255, 128, 0])[observed]
    prob[:h, :w] = cv2.convertScaleAbs(np.ascontiguousarray(predicted), alpha=255.0)
    area = block * block
    out = np.full((2, side_px, side_px), 128, np.int64)
    for channel, values in enumerate((grey, prob)):
        out[channel, :ph, :pw] = (values.reshape(ph, block, pw, block).sum(axis=(1, 3)) + area // 2) // area
    return out.astype(np.uint8)


@pytest.mark.parametrize("overview_cells", [64, 100])
def test_overview_kept_up_cell_by_cell_equals_the_whole_map_picture(overview_cells: int) -> None:
    """The overview follows every scan (its new cells only) and prediction (its window): after an episode it equals
    the picture drawn from the final belief maps in one pass."""
    env = gym.make("SenseExpo-KTH-v0", predictor="smoothing", window_cells=64, overview_cells=overview_cells,
                   predict_every_steps=3, lidar={"num_beams": 360})
    try:
        obs, info = env.reset(seed=3)
        rng = np.random.default_rng(0)
        for t in range(60):
            view = info["planner_view"]
            if t % 15 == 0:
                rows, cols = np.nonzero(view.observed == FREE)
                k = int(rng.integers(rows.size))
                action = view.action_for_cell(rows[k], cols[k])
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        view = info["planner_view"]
        assert view.prediction_count >= 10 and (view.observed != UNKNOWN).sum() > 2000
        np.testing.assert_array_equal(obs["overview"][:2], reference_overview(view.observed, view.predicted, overview_cells))
    finally:
        env.close()


def test_overview_probability_bytes_are_the_observation_windows_bytes() -> None:
    """One conversion p -> byte everywhere: with one cell per pixel the overview's predicted channel equals
    cv2.convertScaleAbs of the probabilities, ties (k + 1/2) / 255 included, which round half to even."""
    from senseexpo_gym.envs.overview import BlockOverview

    probabilities = np.clip(np.arange(40 * 40, dtype=np.float64) % 511 / 510, 0, 1).astype(np.float32).reshape(40, 40)
    overview = BlockOverview((40, 40), 40)
    overview.update(np.ones((40, 40), np.uint8), probabilities)
    np.testing.assert_array_equal(overview.image((0, 0))[1], cv2.convertScaleAbs(probabilities, alpha=255.0))


@pytest.mark.parametrize("centre_rc", [(20, 20), (0, 0), (39, 5), (-30, 10), (90, 90)])
def test_predicted_window_bytes_are_cv2_convert_scale_abs_of_the_float_window(centre_rc) -> None:
    """The observation's predicted window in one pass equals cv2.convertScaleAbs(predicted_window, alpha=255):
    ties (k + 1/2) / 255 and their float32 neighbours included, off-map cells the prior's byte (128)."""
    from senseexpo_gym.core.belief import BeliefMap

    ties = (np.arange(256) + 0.5) / 255
    values = np.concatenate([ties, np.nextafter(ties.astype(np.float32), np.float32(0)), np.nextafter(ties.astype(np.float32), np.float32(1)),
                             np.random.default_rng(0).random(40 * 40)])[: 40 * 40]
    belief = BeliefMap((40, 40), 0.1)
    belief.fuse_prediction((20, 20), np.clip(values, 0, 1).astype(np.float32).reshape(40, 40))
    for side in (32, 33, 64):
        expected = cv2.convertScaleAbs(belief.predicted_window(centre_rc, side), alpha=255.0)
        np.testing.assert_array_equal(belief.predicted_window_bytes(centre_rc, np.empty((side, side), np.uint8)), expected)
    with pytest.raises(ConfigError):
        belief.predicted_window_bytes((20, 20), np.empty((8, 9), np.uint8))
