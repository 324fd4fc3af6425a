"""``SenseExpo-FrontierChoice-v0``: choose one of the top-K candidate goals; the env drives there (one macro step).

At each decision the env offers up to K candidate goals (:mod:`senseexpo_gym.policies.candidates`:
SenseExpo's predicted-frontier clusters and the observed-frontier clusters, ranked by SenseExpo's
utility, each with a fixed feature vector in documented units). ``action_space = Discrete(K)``;
:meth:`FrontierChoiceEnv.action_masks` (the method sb3-contrib's MaskablePPO reads) is True on
the filled slots, and an empty slot is refused with an :class:`~senseexpo_gym.errors.ActionError`
naming it. The inner env is a plain :class:`~senseexpo_gym.envs.exploration_env.ExplorationEnv`
with the ``frontier_choice`` action type (:class:`~senseexpo_gym.envs.action.FrontierChoiceGoal`),
so any map source works (``map_source=...``, ``map_collection=...``, or ``training_maps``).

**One macro step** commits to the chosen goal and runs inner time steps until the goal is given up
by the env (reached, unreachable, timed out: ``info["goal_given_up"]``), it stops being valid
(none of its frontier cells is a frontier any more, or it became impassable), ``macro_step_budget``
time steps have passed, or the inner env terminates or truncates: exactly the rule of
:class:`~senseexpo_gym.policies.frontier_choice.FrontierChoicePolicy`, which also runs a trained
selector in the evaluation loop. The reward is the sum of the inner rewards (m² newly observed, less
the inner ``step_cost`` per time step). ``terminated`` / ``truncated`` are the inner env's (its
exploration-complete rule, coverage target, ``max_steps``).

**Info**: the inner info of the last time step (``step`` = the underlying time step T, so
coverage-vs-T compares with every other policy; ``coverage``, ``map_coverage`` ... as in the plain
env), plus ``macro_steps`` (time steps this macro step took), ``decisions`` (macro steps this
episode), ``macro_end`` (``"goal_given_up"``, ``"goal_invalid"``, ``"budget"``, ``"terminated"``,
``"truncated"``), ``chosen_slot``, ``chosen_source`` and ``candidate_count`` (filled slots of the
new offer).

**Observation**: the inner observation (local observed / predicted windows, overview, pose) plus
``candidates`` (K, F) float32 (normalised features, zeros in empty slots) and ``candidate_mask`` (K,).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from senseexpo_gym.envs.action import CandidateSlots, FrontierChoiceGoal
from senseexpo_gym.errors import ConfigError, SenseExpoError
from senseexpo_gym.policies.candidates import CandidateSet, candidate_spaces
from senseexpo_gym.policies.frontier_choice import FrontierChoiceConfig, FrontierChoicePolicy
from senseexpo_gym.rl.map_pool import MapPool

#: Why a macro step ended (``info["macro_end"]``).
MACRO_ENDS = ("goal_given_up", "goal_invalid", "budget", "terminated", "truncated")


class FrontierChoiceEnv(gym.Env):
    """Macro-step env over the candidate goals (see the module docstring); keyword arguments go to the inner env."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, num_candidates: int = 16, macro_step_budget: int = 100, visibility_gain: bool = True,
                 training_maps: str | None = None, render_mode: str | None = None, **env_kwargs: Any) -> None:
        if "action" in env_kwargs:
            raise ConfigError(f"FrontierChoiceEnv sets the inner action type itself (frontier_choice); drop action={env_kwargs['action']!r}")
        self.config = FrontierChoiceConfig(num_candidates=num_candidates, macro_step_budget=macro_step_budget,
                                           visibility_gain=visibility_gain)
        self.render_mode = render_mode
        k = self.config.num_candidates
        self.pool = MapPool(training_maps, {**env_kwargs, "action": {"type": FrontierChoiceGoal.name, "num_candidates": k}}, render_mode)
        self.inner = self.pool.env((0, 0))
        inner_space = self.inner.observation_space
        self.observation_space = spaces.Dict({**inner_space.spaces, **candidate_spaces(k)})
        self.action_space = CandidateSlots(k)
        self.driver = FrontierChoicePolicy(None, self.config)
        self._offered: CandidateSet | None = None
        self._view = None
        self._decisions = 0
        self._underlying_steps = 0

    # ------------------------------------------------------------------ episode
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an inner episode (same seed and ``options`` as the plain env's) and offer the first candidates."""
        super().reset(seed=seed)
        self.inner, inner_seed, observation, info = self.pool.reset_episode(self.np_random, seed, options)
        self.driver.reset(inner_seed)
        self._decisions = 0
        self._offer(info)
        return self._observation(observation), self._info(info, macro_steps=0, end=None, slot=None, source=None)

    def step(self, action: Any):
        """One macro step: drive to the chosen slot's goal until it ends (module docstring); rewards summed."""
        if self._offered is None:
            raise SenseExpoError("call reset() before step()")  # as the plain env says
        action_type: FrontierChoiceGoal = self.inner.action_type
        slot = action_type.slot_of(action)  # an ActionError naming an empty / out-of-range slot
        view = self._view
        goal = self.driver.commit(slot, view)
        total, steps = 0.0, 0
        while True:
            observation, reward, terminated, truncated, info = self.inner.step(slot)
            total += float(reward)
            steps += 1
            self._underlying_steps += 1
            if terminated or truncated:
                end = "terminated" if terminated else "truncated"
                break
            if not self.driver.keep_goal(info["planner_view"], info):
                end = "goal_given_up" if info["goal_given_up"] else (
                    "budget" if info["step"] - view.step >= self.config.macro_step_budget else "goal_invalid")
                break
        self._decisions += 1
        self._offer(info)
        return (self._observation(observation), total, bool(terminated), bool(truncated),
                self._info(info, macro_steps=steps, end=end, slot=slot, source=goal.source))

    def action_masks(self) -> np.ndarray:
        """(K,) bool: True on the slots of the current offer that hold a candidate (MaskablePPO's convention)."""
        if self._offered is None:
            return np.zeros(self.config.num_candidates, dtype=bool)
        return self._offered.mask.copy()

    def underlying_steps(self) -> int:
        """Time steps T run by the inner envs since this env was built (every episode): throughput logs read it."""
        return self._underlying_steps

    @property
    def candidates(self) -> CandidateSet | None:
        """The candidates offered for the next decision."""
        return self._offered

    def render(self) -> np.ndarray | None:
        return self.inner.render()

    def close(self) -> None:
        self.pool.close()

    # ------------------------------------------------------------------ helpers
    def _offer(self, info: dict[str, Any]) -> None:
        self._view = info["planner_view"]
        self._offered = self.driver.offer(self._view)
        self.inner.action_type.offer(self._offered.goal_cells, self._offered.mask)
        self.action_space.valid[:] = self._offered.mask

    def _observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {**observation, **self._offered.observation_entries()}

    def _info(self, info: dict[str, Any], macro_steps: int, end: str | None, slot: int | None, source: str | None) -> dict[str, Any]:
        return {**info, "macro_steps": macro_steps, "decisions": self._decisions, "macro_end": end, "chosen_slot": slot,
                "chosen_source": source, "candidate_count": self._offered.count}


__all__ = ["FrontierChoiceEnv", "MACRO_ENDS"]
