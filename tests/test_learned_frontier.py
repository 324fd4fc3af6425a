"""``learned_frontier``: the shipped candidate scorer loads offline, plays by the frontier-choice rule and beats random frontier."""

from __future__ import annotations

import socket

import gymnasium as gym
import numpy as np
import pytest
import torch

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies import POLICY_NAMES, make_policy
from senseexpo_gym.policies.candidates import FEATURE_NAMES, CandidateBuilder
from senseexpo_gym.policies.learned_frontier import (SHIPPED_WEIGHTS, CandidateScorer, LearnedFrontierPolicy, ScorerChooser, load_scorer,
                                                     save_scorer)

#: The shipped policy's own predictor (what it was trained with) on small procedural houses.
HOUSE = {"map_source": "procedural", "floorplan_preset": "house", "window_cells": 64, "overview_cells": 64, "predictor": "senseexpo-s-bce"}


@pytest.fixture(autouse=True)
def _data_env(data_root, monkeypatch):
    monkeypatch.setenv("SENSEEXPO_DATA", str(data_root))


def test_the_shipped_weights_load_offline_with_their_recipe(monkeypatch):
    def no_network(*args, **kwargs):
        raise AssertionError("learned_frontier tried to open a network connection")

    monkeypatch.setattr(socket.socket, "connect", no_network)
    assert "learned_frontier" in POLICY_NAMES
    policy = make_policy("learned_frontier")
    assert isinstance(policy, LearnedFrontierPolicy)
    assert SHIPPED_WEIGHTS.is_file() and SHIPPED_WEIGHTS.stat().st_size < 1_000_000
    meta = policy.metadata
    assert meta["maps"] == "mixed" and meta["policy_net"] == "scorer" and meta["timesteps"] > 1000  # trained, not the initial prior
    assert meta["predictor"] == "senseexpo-s-bce"
    assert (SHIPPED_WEIGHTS.parent / "learned_frontier.md").is_file()  # its model card
    assert policy.config.macro_step_budget == meta["macro_step_budget"] and policy.config.num_candidates == meta["num_candidates"]


def steps_to_coverage(env, policy, level: float, max_steps: int, seed: int) -> int:
    """Time steps T until the observed coverage reaches ``level`` (``max_steps + 1`` when it does not)."""
    observation, info = env.reset(seed=seed)
    policy.reset(seed)
    for _ in range(max_steps):
        observation, _, terminated, truncated, info = env.step(policy.act(observation, info))
        if info["coverage"] >= level:
            return int(info["step"])
        if terminated or truncated:
            break
    return max_steps + 1


def test_the_shipped_policy_beats_random_frontier_on_procedural_houses():
    """Paired over three seeds of one generated house each: fewer steps to 90 % observed coverage, on average and on most seeds."""
    env = gym.make("SenseExpo-v0", max_steps=300, **HOUSE)
    steps = {name: np.array([steps_to_coverage(env, make_policy(name), 0.9, 300, seed) for seed in (0, 1, 2)])
             for name in ("learned_frontier", "random_frontier")}
    env.close()
    learned, random = steps["learned_frontier"], steps["random_frontier"]
    assert learned.mean() < 0.8 * random.mean(), steps
    assert (learned < random).sum() >= 2, steps


def test_an_untrained_scorer_picks_senseexpos_own_choice_and_weights_round_trip(tmp_path):
    """Zero residual: the score is the prior (utility), so slot 0 (SenseExpo's ranking) wins; saved weights choose alike."""
    env = gym.make("SenseExpo-v0", **HOUSE)
    _, info = env.reset(seed=4)
    candidates = CandidateBuilder(visibility_gain=False).build(info["planner_view"])
    env.close()
    assert candidates.count >= 2
    fresh = CandidateScorer()
    assert ScorerChooser(fresh)(candidates, None, info["planner_view"]) == 0

    trained = CandidateScorer(hidden_units=16)
    with torch.no_grad():
        for parameter in trained.parameters():
            parameter.normal_(0, 1.0)
    path = save_scorer(trained, tmp_path / "scorer.pt", recipe="test")
    loaded, meta = load_scorer(path)
    assert meta == {"recipe": "test"}
    features = torch.from_numpy(candidates.normalised())[None]
    mask = torch.from_numpy(candidates.mask.astype(np.float32))[None]
    assert torch.equal(loaded.scores(features, mask), trained.scores(features, mask))
    policy = make_policy("learned_frontier", weights=str(path))
    assert policy.chooser(candidates, None, None) == ScorerChooser(trained)(candidates, None, None)
    assert candidates.mask[policy.chooser(candidates, None, None)]  # never an empty slot


def test_missing_or_mismatched_weights_are_refused_naming_the_file(tmp_path):
    with pytest.raises(ConfigError, match="nowhere.pt: no such file"):
        make_policy("learned_frontier", weights=str(tmp_path / "nowhere.pt"))
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(ConfigError, match="junk.pt cannot be read"):
        make_policy("learned_frontier", weights=str(junk))
    other = tmp_path / "other.pt"
    torch.save({"format": 1, "features": list(FEATURE_NAMES[:-1]), "hidden_units": 8, "state_dict": {}}, other)
    with pytest.raises(ConfigError, match="other.pt were trained on features"):
        make_policy("learned_frontier", weights=str(other))
    with pytest.raises(ConfigError, match="weights"):
        make_policy("learned_frontier", weights=3)
