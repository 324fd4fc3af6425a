"""Which map an episode runs on: procedural floor plans, a named real-map collection, or one file.

Maps are loaded once per env and cached (real floors are read from disk once, procedural
plans are regenerated only for a new seed).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from senseexpo_gym.core.grid import OccupancyGrid
from senseexpo_gym.envs.config import ExplorationConfig
from senseexpo_gym.errors import ConfigError

MAX_CACHED_PROCEDURAL_MAPS = 32


class MapSource:
    """Picks and loads the ground-truth map of each episode as the config says."""

    def __init__(self, config: ExplorationConfig) -> None:
        self.config = config
        self._paths: list[Path] = []
        if config.map_source == "collection":
            from senseexpo_gym.loaders import list_collection

            self._paths = list(list_collection(config.map_collection, config.data_root))
            if not self._paths:
                raise ConfigError(f"map collection {config.map_collection!r} is empty under the data root")
        elif config.map_source == "file":
            self._paths = [Path(config.map_path)]
        self._loaded: dict[str, OccupancyGrid] = {}

    @property
    def count(self) -> int | None:
        """Number of maps to pick from (None for procedural maps: one per seed)."""
        return None if self.config.map_source == "procedural" else len(self._paths)

    def pick(self, np_random: np.random.Generator, seed: int | None) -> tuple[str, OccupancyGrid]:
        """(key, grid) of the map for the next episode; ``seed`` is the reset seed when one was given."""
        config = self.config
        if config.map_pick == "fixed":
            index = config.map_index
        elif config.map_pick == "per-seed" and seed is not None:
            index = int(seed)
        else:
            index = int(np_random.integers(0, 2**31 - 1))
        if config.map_source == "procedural":
            return f"procedural:{config.floorplan_preset}:{index}", _procedural_map(config.floorplan_preset, index, config.resolution_m)
        path = self._paths[index % len(self._paths)]
        key = str(path)
        if key not in self._loaded:
            from senseexpo_gym.loaders import load_map
            from senseexpo_gym.loaders.collections import load_collection_map

            options = dict(config.map_options or {})
            if config.map_source == "collection":
                grid = load_collection_map(config.map_collection, path, config.data_root, config.resolution_m, **options)
            else:
                grid = load_map(path, resolution_m=config.resolution_m, **options)
            self._loaded[key] = grid
        return key, self._loaded[key]


@lru_cache(maxsize=MAX_CACHED_PROCEDURAL_MAPS)
def _procedural_map(preset: str, seed: int, resolution_m: float) -> OccupancyGrid:
    import dataclasses

    from senseexpo_gym.generators.floorplan import FLOOR_PLAN_PRESETS, generate_floor_plan

    if preset not in FLOOR_PLAN_PRESETS:
        raise ConfigError(f"ExplorationConfig.floorplan_preset = {preset!r}: known presets are {sorted(FLOOR_PLAN_PRESETS)}")
    config = dataclasses.replace(FLOOR_PLAN_PRESETS[preset], resolution_m=resolution_m)
    return generate_floor_plan(seed, config)
