"""Training maps for learned selectors: one map source, the KTH XML training floors, or those mixed with procedural floors.

``ExplorationEnv`` runs one map source; training on many real floors needs one env per floor.
:class:`MapPool` keeps those inner envs (built on first use, the least recently used closed past
``max_cached_envs``, one predictor shared by all) and picks one per episode:

* ``training_maps=None``: the single map source of the env keyword arguments (procedural by default);
* ``"kth-train"``: a floor drawn uniformly from :func:`senseexpo_gym.loaders.kth_xml_training_floors`,
  the KTH XML floors that are no test floor (the fixed list of :mod:`senseexpo_gym.loaders.splits`,
  whatever the data root holds), checked again by :func:`~senseexpo_gym.loaders.refuse_test_maps`;
* ``"mixed"``: a procedural floor or a KTH training floor, each with probability 1/2.

A floor that cannot be explored (its file is refused by the loader, e.g. the one KTH XML training
floor with ``RealDistance="-1"``, or no start pose fits) is left out of the pool at its first draw,
with a warning naming it and why, and another floor is drawn: one bad file does not end a training run.

:class:`TrainingMapsEnv` is the plain continuous-goal env over a pool (the PPO baseline trains on it).
"""

from __future__ import annotations

import collections
import warnings
from typing import Any

import gymnasium as gym
import numpy as np

from senseexpo_gym.envs.exploration_env import ExplorationEnv
from senseexpo_gym.errors import ConfigError, MapContentError, MapFormatError, StartPoseError

#: ``training_maps`` values besides None.
TRAINING_MAPS = ("kth-train", "mixed")
#: Keys a pool sets itself for its entries (refused in the env keyword arguments when a pool is used).
_MAP_KEYS = ("map_source", "map_path", "map_collection", "map_pick", "map_index")


def training_map_groups(training_maps: str | None, data_root: str | None = None) -> list[list[dict[str, Any]]]:
    """The pool's groups of per-map env overrides (an episode draws a group uniformly, then a member)."""
    if training_maps is None:
        return [[{}]]
    if training_maps not in TRAINING_MAPS:
        raise ConfigError(f"training_maps = {training_maps!r}: must be None or one of {TRAINING_MAPS}")
    from senseexpo_gym.loaders import kth_xml_training_floors, refuse_test_maps
    from senseexpo_gym.loaders.collections import data_root as resolve_data_root

    floors = refuse_test_maps(kth_xml_training_floors(data_root), f"training_maps = {training_maps!r}", data_root)
    if not floors:
        raise ConfigError(f"training_maps = {training_maps!r}: no KTH XML training floor under {resolve_data_root(data_root) / 'kth' / 'xml'}")
    kth = [{"map_source": "file", "map_path": str(path)} for path in floors]
    return [kth] if training_maps == "kth-train" else [[{"map_source": "procedural"}], kth]


class MapPool:
    """The inner envs of a pool of maps (see the module docstring)."""

    def __init__(self, training_maps: str | None, env_kwargs: dict[str, Any], render_mode: str | None = None,
                 max_cached_envs: int = 8) -> None:
        if training_maps is not None:
            clash = sorted(k for k in _MAP_KEYS if k in env_kwargs)
            if clash:
                raise ConfigError(f"training_maps = {training_maps!r} chooses the maps itself; drop {clash} from the env arguments")
        if isinstance(max_cached_envs, bool) or not isinstance(max_cached_envs, int) or max_cached_envs < 1:
            raise ConfigError(f"MapPool.max_cached_envs must be an integer >= 1, got {max_cached_envs!r}")
        self.training_maps = training_maps
        self.groups = training_map_groups(training_maps, env_kwargs.get("data_root"))
        self.env_kwargs = dict(env_kwargs)
        self.render_mode = render_mode
        self.max_cached_envs = max_cached_envs
        self._envs: collections.OrderedDict[tuple[int, int], ExplorationEnv] = collections.OrderedDict()
        self._predictor = None
        self._left_out: set[tuple[int, int]] = set()

    @property
    def single(self) -> bool:
        """True when the pool holds one map source (episodes then keep the caller's reset seed, as the plain env)."""
        return len(self.groups) == 1 and len(self.groups[0]) == 1

    @property
    def map_count(self) -> int:
        return sum(len(group) for group in self.groups)

    def pick(self, rng: np.random.Generator) -> tuple[int, int]:
        """(group, member) of the next episode's map, drawn from ``rng`` (uniformly over the members not left out)."""
        if self.single:
            return 0, 0
        group = int(rng.integers(len(self.groups)))
        members = [m for m in range(len(self.groups[group])) if (group, m) not in self._left_out]
        if not members:
            raise ConfigError(f"training_maps = {self.training_maps!r}: every map of group {group} failed to load (see the warnings)")
        return group, members[int(rng.integers(len(members)))]

    def reset_episode(self, rng: np.random.Generator, seed: int | None, options: dict[str, Any] | None) -> tuple[ExplorationEnv, int | None, Any, dict]:
        """Draw the next episode's map from ``rng`` and reset its env: (env, its seed, observation, info).

        A single map source keeps the caller's ``seed``; a pool seeds the inner env from ``rng``. A
        floor that cannot be explored is left out with a warning and another drawn (module docstring).
        """
        while True:
            key = self.pick(rng)
            env = self.env(key)
            inner_seed = seed if self.single else int(rng.integers(2**31 - 1))
            try:
                observation, info = env.reset(seed=inner_seed, options=options)
            except (MapFormatError, MapContentError, StartPoseError) as exc:
                if self.single:
                    raise
                self._left_out.add(key)
                self._envs.pop(key).close()
                where = self.groups[key[0]][key[1]].get("map_path", "a procedural floor")
                warnings.warn(f"training pool: left out {where} ({type(exc).__name__}: {exc})", RuntimeWarning, stacklevel=2)
                continue
            return env, inner_seed, observation, info

    def env(self, key: tuple[int, int]) -> ExplorationEnv:
        """The inner env of map ``key``, built on first use (sharing the first env's predictor)."""
        if key in self._envs:
            self._envs.move_to_end(key)
            return self._envs[key]
        kwargs = {**self.env_kwargs, **self.groups[key[0]][key[1]]}
        if self._predictor is not None:
            kwargs["predictor"] = self._predictor
        env = ExplorationEnv(render_mode=self.render_mode, **kwargs)
        self._predictor = env.predictor
        self._envs[key] = env
        while len(self._envs) > self.max_cached_envs:
            _, old = self._envs.popitem(last=False)
            old.close()
        return env

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()


class TrainingMapsEnv(gym.Env):
    """The plain exploration env (continuous goal, the env's action type) over a :class:`MapPool`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, training_maps: str | None = None, render_mode: str | None = None, **env_kwargs: Any) -> None:
        self.render_mode = render_mode
        self.pool = MapPool(training_maps, env_kwargs, render_mode)
        first = self.pool.env((0, 0))
        self.observation_space = first.observation_space
        self.action_space = first.action_space
        self.inner: ExplorationEnv = first
        self._underlying_steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.inner, _, observation, info = self.pool.reset_episode(self.np_random, seed, options)
        return observation, info

    def step(self, action: Any):
        self._underlying_steps += 1
        return self.inner.step(action)

    def underlying_steps(self) -> int:
        """Time steps T run since this env was built (every episode)."""
        return self._underlying_steps

    def render(self) -> np.ndarray | None:
        return self.inner.render()

    def close(self) -> None:
        self.pool.close()


__all__ = ["MapPool", "TRAINING_MAPS", "TrainingMapsEnv", "training_map_groups"]
