"""Every registered environment id: variants are configurations of one env class, not copies.

The plain ids (:data:`ENV_SPECS`) configure :class:`~senseexpo_gym.envs.exploration_env.ExplorationEnv`;
the frontier-choice ids (:data:`FRONTIER_CHOICE_SPECS`) configure the macro-step env of
:mod:`senseexpo_gym.rl.frontier_choice` (named here by its entry point only, so registering imports
nothing of it), which composes that env.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

ENTRY_POINT = "senseexpo_gym.envs.exploration_env:ExplorationEnv"
FRONTIER_CHOICE_ENTRY_POINT = "senseexpo_gym.rl.frontier_choice:FrontierChoiceEnv"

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

#: id -> keyword arguments of :class:`~senseexpo_gym.rl.frontier_choice.FrontierChoiceEnv` (its own, e.g.
#: ``num_candidates`` (16), ``macro_step_budget``, ``training_maps``, then any of the plain env's).
FRONTIER_CHOICE_SPECS: dict[str, dict[str, Any]] = {
    "SenseExpo-FrontierChoice-v0": {},
    "SenseExpo-FrontierChoice-House-v0": {"floorplan_preset": "house", "max_steps": 400},
    # the KTH XML floors that are not test floors (loaders.kth_xml_training_floors), one drawn per episode
    "SenseExpo-FrontierChoice-KTH-Train-v0": {"training_maps": "kth-train"},
}


def register_envs() -> None:
    """Register every id in :data:`ENV_SPECS` and :data:`FRONTIER_CHOICE_SPECS` with Gymnasium (idempotent)."""
    for specs, entry_point in ((ENV_SPECS, ENTRY_POINT), (FRONTIER_CHOICE_SPECS, FRONTIER_CHOICE_ENTRY_POINT)):
        for env_id, kwargs in specs.items():
            if env_id not in gym.registry:
                gym.register(id=env_id, entry_point=entry_point, kwargs=dict(kwargs), max_episode_steps=None)
