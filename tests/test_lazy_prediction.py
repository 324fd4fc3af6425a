"""Lazy prediction: the env predicts only when the observation, the policy or the metrics read the predicted layer."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import senseexpo_gym  # noqa: F401  (registers the env ids)
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.evaluation import EvaluationConfig, MapSpec, evaluate
from senseexpo_gym.evaluation.runner import make_episode_policy, PolicySpec
from senseexpo_gym.loaders.collections import kth_xml_training_floors
from senseexpo_gym.predictors.base import Predictor
from senseexpo_gym.predictors.registry import make_predictor

FLOOR = "0510030941_A_40_1_105"  # a KTH XML training floor
STEPS = 40


class CountingPredictor(Predictor):
    """The shipped SenseExpoNet-S, counting the windows it is asked for."""

    name = "counting-senseexpo-s"

    def __init__(self) -> None:
        self.inner = make_predictor("senseexpo-s")
        self.windows = 0

    def predict(self, windows: np.ndarray) -> np.ndarray:
        self.windows += len(windows)
        return self.inner.predict(windows)


@pytest.fixture(scope="module")
def floor(data_root):
    return str(next(p for p in kth_xml_training_floors(str(data_root)) if p.stem == FLOOR))


def _run(floor: str, policy: str, steps: int = STEPS, **overrides):
    predictor = CountingPredictor()
    env = gym.make("SenseExpo-v0", map_source="file", map_path=floor, start_mode="random", predictor=predictor, **overrides)
    observation, info = env.reset(seed=1)
    agent = make_episode_policy(PolicySpec(policy), env)
    agent.reset(1)
    for _ in range(steps):
        observation, _, terminated, truncated, info = env.step(agent.act(observation, info))
        assert not (terminated or truncated)
    return env.unwrapped, predictor, info


def test_no_reader_no_predictor_call(floor):
    env, predictor, info = _run(floor, "nearest_frontier", observation={"type": "observed_windows"}, predict_for_metrics=False)
    assert env.predictor_calls == 0 and predictor.windows == 0
    assert info["planner_view"].prediction_count == 0
    assert info["map_coverage"] == pytest.approx(info["coverage"])  # its map is what it observed


@pytest.mark.parametrize(("policy", "overrides"), [
    ("nearest_frontier", {"observation": {"type": "observed_windows"}}),  # the metrics read it (the default)
    ("nearest_frontier", {"predict_for_metrics": False}),  # the belief_windows observation reads it
    ("senseexpo_frontier", {"observation": {"type": "observed_windows"}, "predict_for_metrics": False}),  # the policy reads it
])
def test_any_reader_gets_the_prediction_at_the_cadence_from_the_first_step(floor, policy, overrides):
    env, predictor, _ = _run(floor, policy, **overrides)
    expected = 1 + STEPS // env.config.predict_every_steps  # the reset (or first read) and every 5th step
    assert env.predictor_calls == predictor.windows == expected


def test_planner_traces_are_identical_with_lazy_prediction(floor, tmp_path):
    """A policy that reads the prediction explores exactly as with an env predicting from the reset; one that does not
    explores the same, without a predictor call, its map metrics those of the observed map."""
    maps = [MapSpec(FLOOR, "kth-xml-train", {"map_source": "file", "map_path": floor, "start_mode": "random"})]
    policies = ["senseexpo_frontier", "senseexpo_tour", "learned_frontier", "nearest_frontier"]
    runs = {}
    for label, overrides in (("eager", {"observation": {"type": "belief_windows"}}), ("lazy", {"predict_for_metrics": False})):
        result = evaluate(policies, maps, starts=[None], seeds=[2],
                          config=EvaluationConfig(env_overrides={"predictor": "senseexpo-s", **overrides}, max_steps=80,
                                                  progress=False))
        runs[label] = {e.key.policy: e for e in result.episodes}
    for policy in policies:
        eager, lazy = runs["eager"][policy], runs["lazy"][policy]
        assert eager.termination == lazy.termination != "error"
        assert lazy.trajectory == eager.trajectory, policy
        columns = ["T", "coverage", "path_length_m"] if policy == "nearest_frontier" else [c for c in eager.trace if c != "step_wall_s"]
        for column in columns:
            assert lazy.trace[column] == eager.trace[column], (policy, column)
    nf = runs["lazy"]["nearest_frontier"].trace
    assert nf["map_coverage"] == pytest.approx(nf["coverage"])


def test_predict_for_metrics_must_be_a_bool():
    with pytest.raises(ConfigError, match="predict_for_metrics"):
        gym.make("SenseExpo-v0", predict_for_metrics="no")
