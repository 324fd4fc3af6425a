"""The frontier-choice env: checkers on every id, masks, refused slots, macro steps counted in time steps T, vector envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import senseexpo_gym  # noqa: F401  registers the env ids
from senseexpo_gym.core.completion import goal_cells_allowed
from senseexpo_gym.core.grid import FREE
from senseexpo_gym.envs import FRONTIER_CHOICE_SPECS
from senseexpo_gym.envs.exploration_env import ExplorationEnv
from senseexpo_gym.errors import ActionError, ConfigError, SenseExpoError
from senseexpo_gym.policies.candidates import CANDIDATES_KEY, FEATURE_NAMES, HOLD, MASK_KEY
from senseexpo_gym.policies.frontier_choice import FrontierChoiceConfig, FrontierChoicePolicy
from senseexpo_gym.loaders import kth_xml_training_floors
from senseexpo_gym.rl.map_pool import training_map_groups

#: Small and fast: 64-cell windows, 180 beams, the non-learned smoothing predictor, short macro steps.
SMALL = {"window_cells": 64, "overview_cells": 64, "lidar": {"num_beams": 180}, "predictor": "smoothing"}
HOUSE = "SenseExpo-FrontierChoice-House-v0"


@pytest.fixture(autouse=True)
def _data_env(data_root, monkeypatch):
    monkeypatch.setenv("SENSEEXPO_DATA", str(data_root))


@pytest.mark.parametrize("env_id", sorted(FRONTIER_CHOICE_SPECS))
def test_both_checkers_pass_on_every_frontier_choice_id(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, **SMALL, macro_step_budget=8)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    assert isinstance(env.action_space, gym.spaces.Discrete) and env.action_space.n == 16
    obs, _ = env.reset(seed=0)
    assert obs[CANDIDATES_KEY].shape == (16, len(FEATURE_NAMES)) and obs[CANDIDATES_KEY].dtype == np.float32
    assert env.observation_space.contains(obs)
    env.close()


def assert_offer_is_sound(env, obs) -> np.ndarray:
    """Every filled slot is a goal the env allows; empty slots are masked, zero and after the filled ones."""
    base = env.unwrapped
    mask = base.action_masks()
    candidates = base.candidates
    view = base.inner.planner_view()
    assert mask.dtype == np.bool_ and mask.shape == (base.config.num_candidates,)
    assert mask.any(), "a non-terminal state must offer at least one slot"
    count = int(mask.sum())
    assert mask[:count].all() and not mask[count:].any(), f"filled slots must be a prefix, got {mask.astype(int)}"
    np.testing.assert_array_equal(obs[MASK_KEY], mask.astype(np.float32))
    assert np.all(obs[CANDIDATES_KEY][~mask] == 0) and np.all(candidates.goal_cells[~mask] == -1)
    allowed = goal_cells_allowed(view.cost_weights, view.robot_cell, view.given_up)
    for slot in np.flatnonzero(mask):
        r, c = candidates.goal_cells[slot]
        if candidates.sources[slot] == HOLD:
            assert (r, c) == view.robot_cell and count == 1
            continue
        assert allowed[r, c] and view.observed[r, c] == FREE, f"slot {slot} offers a goal the env does not allow: ({r}, {c})"
    # the action type decodes exactly the offered cells, and refuses the empty slots
    for slot in range(base.config.num_candidates):
        if mask[slot]:
            assert base.inner.action_type.slot_of(slot) == slot
        else:
            with pytest.raises(ActionError, match=f"slot {slot} is empty"):
                base.inner.action_type.slot_of(slot)
    return mask


def test_masks_never_allow_an_empty_slot_over_a_kth_training_floor_episode(data_root):
    env = gym.make("SenseExpo-FrontierChoice-KTH-Train-v0", **SMALL, macro_step_budget=15, max_steps=300)
    obs, info = env.reset(seed=3)
    test_floors = {p.name for p in (data_root / "kth" / "grids").iterdir()}
    assert env.unwrapped.inner.config.map_path.endswith(".xml")
    assert not any(name in info["map_name"] for name in test_floors), info["map_name"]
    rng = np.random.default_rng(0)
    t_before, decisions = info["step"], 0
    for _ in range(8):
        mask = assert_offer_is_sound(env, obs)
        slot = int(rng.choice(np.flatnonzero(mask)))
        obs, reward, terminated, truncated, info = env.step(slot)
        decisions += 1
        assert info["chosen_slot"] == slot and info["decisions"] == decisions
        assert 1 <= info["macro_steps"] <= 15 and info["step"] == t_before + info["macro_steps"]
        assert info["step"] == info["planner_view"].step
        t_before = info["step"]
        if terminated or truncated:
            break
    assert t_before > 8  # macro steps last several time steps
    env.close()


def test_the_kth_training_pool_holds_no_test_floor(data_root):
    (floors,) = training_map_groups("kth-train", str(data_root))
    test_names = {p.name for p in (data_root / "kth" / "grids").iterdir()}
    assert floors and all(entry["map_source"] == "file" for entry in floors)
    assert not {entry["map_path"].rsplit("/", 1)[-1].rsplit(".", 1)[0] for entry in floors} & test_names


def test_a_training_floor_that_fails_to_load_is_left_out_with_a_warning(data_root):
    """The one KTH XML training floor with RealDistance="-1" is refused by the loader; the pool warns, drops it and draws again."""
    from senseexpo_gym.rl.map_pool import MapPool

    bad = data_root / "kth" / "xml" / "A0043003" / "50045944.xml"
    good = next(p for p in kth_xml_training_floors(str(data_root)) if p.stem == "0510030941_A_40_1_105")
    pool = MapPool("kth-train", dict(SMALL))
    pool.groups = [[{"map_source": "file", "map_path": str(bad)}, {"map_source": "file", "map_path": str(good)}]]
    rng = np.random.default_rng(0)
    seen = set()
    with pytest.warns(RuntimeWarning, match=r"left out .*50045944.xml \(MapFormatError: .*RealDistance"):
        for _ in range(6):
            env, _, _, info = pool.reset_episode(rng, None, None)
            seen.add(env.config.map_path)
    assert seen == {str(good)} and pool.pick(rng) == (0, 1)
    pool.close()
    pool = MapPool("kth-train", dict(SMALL))
    pool.groups = [[{"map_source": "file", "map_path": str(bad)}] * 2]  # nothing loadable left: a clear error, not a loop
    with pytest.warns(RuntimeWarning), pytest.raises(ConfigError, match="every map of group 0 failed to load"):
        pool.reset_episode(rng, None, None)
    pool.close()


def test_a_masked_or_malformed_slot_is_refused_clearly():
    env = gym.make(HOUSE, **SMALL)
    with pytest.raises(SenseExpoError, match=r"call reset\(\) before step\(\)"):
        env.unwrapped.step(0)
    obs, info = env.reset(seed=0)
    mask = env.unwrapped.action_masks()
    empty = int(np.flatnonzero(~mask)[0])
    with pytest.raises(ActionError, match=rf"slot {empty} is empty \(masked\): the valid slots now are \[0"):
        env.step(empty)
    with pytest.raises(ActionError, match="slot 16 is out of range: the space is Discrete\\(16\\)"):
        env.step(16)
    with pytest.raises(ActionError, match="out of range"):
        env.step(-1)
    for bad in (1.5, np.array([0, 1]), True, "0"):
        with pytest.raises(ActionError, match="one integer slot"):
            env.step(bad)
    # nothing moved: the first valid macro step starts at T = 0
    _, _, _, _, info = env.step(np.int64(0))
    assert info["step"] == info["macro_steps"]
    # the space samples only offered slots, so random agents and the checkers never send an empty one
    env.action_space.seed(0)
    valid = env.unwrapped.action_masks()
    assert all(valid[env.action_space.sample()] for _ in range(50))
    env.close()


def test_bad_settings_are_refused_naming_them():
    with pytest.raises(ConfigError, match="num_candidates = 0"):
        gym.make(HOUSE, **SMALL, num_candidates=0)
    with pytest.raises(ConfigError, match="sets the inner action type itself"):
        gym.make(HOUSE, **SMALL, action={"type": "goal_cell"})
    with pytest.raises(ConfigError, match="drop \\['map_collection', 'map_source'\\]"):
        gym.make("SenseExpo-FrontierChoice-KTH-Train-v0", **SMALL, map_source="collection", map_collection="kth")
    plain = ExplorationEnv(**SMALL, action={"type": "frontier_choice"})
    plain.reset(seed=0)
    with pytest.raises(ActionError, match="no candidate goals were offered yet"):
        plain.step(0)


def test_a_macro_step_is_the_policy_rule_and_info_step_counts_time_steps():
    """Slot 0 every decision drives exactly the episode FrontierChoicePolicy drives on the plain env (one rule, one set of
    candidates), rewards summed, ``info["step"]`` the underlying T."""
    budget = 12
    env = gym.make(HOUSE, **SMALL, macro_step_budget=budget, max_steps=150)
    obs, info = env.reset(seed=2)
    macro = {info["step"]: info["coverage"]}
    total_reward = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(0)
        total_reward += reward
        macro[info["step"]] = info["coverage"]
        assert info["macro_end"] in ("goal_given_up", "goal_invalid", "budget", "terminated", "truncated")
        assert info["macro_steps"] <= budget
        if terminated or truncated:
            break
    final_t = info["step"]
    assert len(macro) - 1 == info["decisions"] < final_t  # fewer decisions than time steps

    plain = ExplorationEnv(**SMALL, max_steps=150, floorplan_preset="house", action={"type": "goal_cell"})
    policy = FrontierChoicePolicy(lambda candidates, observation, view: 0, FrontierChoiceConfig(macro_step_budget=budget))
    obs, info = plain.reset(seed=2)
    policy.reset(2)
    trace, new_area = {0: info["coverage"]}, 0.0
    while True:
        obs, reward, terminated, truncated, info = plain.step(policy.act(obs, info))
        trace[info["step"]] = info["coverage"]
        new_area += reward
        if terminated or truncated:
            break
    assert info["step"] == final_t
    assert total_reward == pytest.approx(new_area)
    for t, coverage in macro.items():
        assert trace[t] == coverage, f"T = {t}: macro env coverage {coverage}, plain env {trace[t]}"
    env.close()


def test_frontier_choice_runs_in_async_and_subproc_vector_envs():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    def make():
        import senseexpo_gym  # noqa: F401  (SB3's forkserver workers start bare)

        return gym.make(HOUSE, **SMALL, macro_step_budget=6)

    envs = gym.vector.AsyncVectorEnv([make, make])
    obs, _ = envs.reset(seed=[0, 1])
    assert obs[CANDIDATES_KEY].shape == (2, 16, len(FEATURE_NAMES))
    for _ in range(3):
        masks = np.stack(envs.call("action_masks"))
        assert masks.any(axis=1).all()
        obs, reward, _, _, info = envs.step(masks.argmax(axis=1))  # the first valid slot of each
        assert np.all(info["step"] >= 1)
    envs.close()

    venv = SubprocVecEnv([make, make], start_method="fork")  # forkserver works too (the CLI uses it), only slower to start
    venv.seed(0)
    venv.reset()
    for _ in range(3):
        masks = np.stack(venv.env_method("action_masks"))
        _, _, _, infos = venv.step(masks.argmax(axis=1))
        assert all(i["macro_steps"] >= 1 for i in infos)
    venv.close()
