"""Every registered environment id: variants are configurations of one env class, not copies."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

ENTRY_POINT = "senseexpo_gym.envs.exploration_env:ExplorationEnv"

#: id -> keyword arguments of :class:`~senseexpo_gym.envs.exploration_env.ExplorationEnv`.
ENV_SPECS: dict[str, dict[str, Any]] = {
    # procedural floor plans: no data needed (the embedded default)
    "SenseExpo-v0": {},
    "SenseExpo-House-v0": {"floorplan_preset": "house", "max_steps": 400},
    # real maps under the data root ($SENSEEXPO_DATA or ../shared/maps)
    "SenseExpo-KTH-v0": {"map_source": "collection", "map_collection": "kth"},
    "SenseExpo-KTH-MapEx-v0": {"preset": "mapex", "map_source": "collection", "map_collection": "kth"},
    "SenseExpo-HouseExpo-v0": {"map_source": "collection", "map_collection": "houseexpo", "max_steps": 500},
    "SenseExpo-MRPB-v0": {"map_source": "collection", "map_collection": "mrpb", "map_options": {"exterior": "unknown"}, "max_steps": 500},
}


def register_envs() -> None:
    """Register every id in :data:`ENV_SPECS` with Gymnasium (idempotent)."""
    for env_id, kwargs in ENV_SPECS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=ENTRY_POINT, kwargs=dict(kwargs), max_episode_steps=None)
