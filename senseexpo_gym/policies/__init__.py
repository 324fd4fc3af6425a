"""Exploration policies: nearest frontier, SenseExpo's Algorithm 1, MapEx-style information gain, random frontier, learned frontier choice.

Each reads only ``info["planner_view"]`` and answers with a goal action; see
:class:`~senseexpo_gym.policies.base.ExplorationPolicy`. :func:`make_policy` builds one by name.
"""

from __future__ import annotations

from typing import Any, Callable

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies.base import ExplorationPolicy, FrontierGoal, FrontierRegionConfig, PolicyConfig
from senseexpo_gym.policies.learned_frontier import LearnedFrontierConfig, LearnedFrontierPolicy
from senseexpo_gym.policies.known_map_tour import KnownMapTourConfig, KnownMapTourPolicy
from senseexpo_gym.policies.mapex import MapExConfig, MapExPolicy
from senseexpo_gym.policies.nearest_frontier import NearestFrontierConfig, NearestFrontierPolicy
from senseexpo_gym.policies.random_frontier import RandomFrontierConfig, RandomFrontierPolicy
from senseexpo_gym.policies.senseexpo_frontier import SenseExpoFrontierConfig, SenseExpoFrontierPolicy
from senseexpo_gym.policies.senseexpo_tour import SenseExpoTourConfig, SenseExpoTourPolicy
from senseexpo_gym.predictors.base import Predictor

_FACTORIES: dict[str, tuple[type, Callable[..., ExplorationPolicy]]] = {
    NearestFrontierPolicy.name: (NearestFrontierConfig, lambda predictor, cfg: NearestFrontierPolicy(cfg)),
    SenseExpoFrontierPolicy.name: (SenseExpoFrontierConfig, lambda predictor, cfg: SenseExpoFrontierPolicy(cfg)),
    SenseExpoTourPolicy.name: (SenseExpoTourConfig, lambda predictor, cfg: SenseExpoTourPolicy(cfg, _single(predictor))),
    MapExPolicy.name: (MapExConfig, lambda predictor, cfg: MapExPolicy(predictor, cfg)),
    RandomFrontierPolicy.name: (RandomFrontierConfig, lambda predictor, cfg: RandomFrontierPolicy(cfg)),
    LearnedFrontierPolicy.name: (LearnedFrontierConfig, lambda predictor, cfg: LearnedFrontierPolicy(cfg)),
    # benchmarks only: reads the ground truth (the evaluation loop hands it over; see policies/known_map_tour.py)
    KnownMapTourPolicy.name: (KnownMapTourConfig, lambda predictor, cfg: KnownMapTourPolicy(cfg)),
}

POLICY_NAMES = tuple(_FACTORIES)


def _single(predictor: Predictor | list[Predictor] | None) -> Predictor | None:
    """The predictor of a policy that takes one (the first of an ensemble list), or None."""
    if isinstance(predictor, (list, tuple)):
        return predictor[0] if predictor else None
    return predictor


def policy_config(name: str, **config: Any) -> PolicyConfig:
    """The full config (defaults filled in) that ``make_policy(name, **config)`` builds its policy with."""
    if name not in _FACTORIES:
        raise ConfigError(f"unknown policy {name!r}; known policies: {list(POLICY_NAMES)}")
    try:
        return _FACTORIES[name][0](**config)
    except TypeError as exc:
        raise ConfigError(f"bad config for policy {name!r}: {exc}") from exc


def make_policy(name: str, predictor: Predictor | list[Predictor] | None = None, **config: Any) -> ExplorationPolicy:
    """Build a policy by name with config overrides; MapEx needs ``predictor`` (one predictor or an ensemble list)
    unless it reads the env's shared global prediction only (``use_env_global_prediction=True``)."""
    cfg = policy_config(name, **config)
    factory = _FACTORIES[name][1]
    if name == MapExPolicy.name and predictor is None and not getattr(cfg, "use_env_global_prediction", False):
        raise ConfigError("policy 'mapex' needs a predictor (or a list of them) for its global prediction")
    return factory(predictor, cfg)


__all__ = [
    "ExplorationPolicy", "FrontierGoal", "PolicyConfig", "FrontierRegionConfig", "POLICY_NAMES", "make_policy", "policy_config",
    "NearestFrontierPolicy", "NearestFrontierConfig", "SenseExpoFrontierPolicy", "SenseExpoFrontierConfig",
    "SenseExpoTourPolicy", "SenseExpoTourConfig", "KnownMapTourPolicy", "KnownMapTourConfig",
    "MapExPolicy", "MapExConfig", "RandomFrontierPolicy", "RandomFrontierConfig", "LearnedFrontierPolicy", "LearnedFrontierConfig",
]
