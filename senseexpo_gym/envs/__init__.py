"""The Gymnasium environments: one env class, configured by :class:`ExplorationConfig`."""

from senseexpo_gym.envs.config import PRESETS, ExplorationConfig, make_config
from senseexpo_gym.envs.registration import ENV_SPECS, FRONTIER_CHOICE_SPECS, register_envs

__all__ = ["ENV_SPECS", "FRONTIER_CHOICE_SPECS", "PRESETS", "ExplorationConfig", "make_config", "register_envs", "ExplorationEnv"]


def __getattr__(name: str):
    if name == "ExplorationEnv":  # imported lazily: it pulls in numba kernels and pymunk
        from senseexpo_gym.envs.exploration_env import ExplorationEnv

        return ExplorationEnv
    raise AttributeError(name)
