"""A goal selector that picks one of the offered candidate goals: the decision rule of a learned frontier chooser.

:class:`FrontierChoicePolicy` offers the candidates of :mod:`senseexpo_gym.policies.candidates`,
asks a *chooser* for a slot, and commits to that goal under the shared commitment rule of
:class:`~senseexpo_gym.policies.base.ExplorationPolicy` (kept until the env gives it up, until none
of its frontier cells is a frontier any more, or until it becomes impassable), plus a budget:
after ``macro_step_budget`` time steps on one goal it chooses again.

The same object drives both sides of a learned selector, so training and evaluation decide alike:

* the frontier-choice env (:mod:`senseexpo_gym.rl.frontier_choice`) calls :meth:`offer`,
  :meth:`commit` (the agent's slot) and :meth:`keep_goal` after every time step: one macro step
  lasts while ``keep_goal`` is True;
* in the evaluation loop, :meth:`act` does the same on the plain env, with a chooser that asks a
  trained model (:mod:`senseexpo_gym.rl.sb3_policy`).

With only the :data:`~senseexpo_gym.policies.candidates.HOLD` candidate left, :meth:`act` asks no
chooser: the policy is done and holds, as every policy does when the env's rule sees no work.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.errors import ActionError
from senseexpo_gym.policies.base import ExplorationPolicy, FrontierGoal, PolicyConfig
from senseexpo_gym.policies.candidates import DEFAULT_NUM_CANDIDATES, HOLD, CandidateBuilder, CandidateSet

#: ``chooser(candidates, observation, view) -> slot``: picks a filled slot of the offered candidates.
Chooser = Callable[[CandidateSet, Any, PlannerView], int]


@dataclass(frozen=True)
class FrontierChoiceConfig(PolicyConfig):
    """Settings of :class:`FrontierChoicePolicy` and of the frontier-choice env.

    Attributes:
        num_candidates: candidate slots K (the action space is ``Discrete(K)``).
        macro_step_budget: time steps after which a committed goal is chosen again (one macro step at most).
        visibility_gain: compute the MapEx-style visibility feature (needs the env's global prediction;
            False = the feature is 0, for speed).
    """

    num_candidates: int = DEFAULT_NUM_CANDIDATES
    macro_step_budget: int = 100
    visibility_gain: bool = True

    def _check(self, name: str, value: Any) -> str | None:
        if name in ("num_candidates", "macro_step_budget") and not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
            return "must be an integer >= 1"
        if name == "visibility_gain" and not isinstance(value, bool):
            return "must be True or False"
        return super()._check(name, value)


class FrontierChoicePolicy(ExplorationPolicy):
    """Commits to the candidate goal a chooser picks (see the module docstring)."""

    name = "frontier_choice"

    def __init__(self, chooser: Chooser | None = None, config: FrontierChoiceConfig | None = None) -> None:
        config = config or FrontierChoiceConfig()
        self.chooser = chooser
        self.builder = CandidateBuilder(config.num_candidates, config.visibility_gain)
        super().__init__(config)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._offered: CandidateSet | None = None
        self._goal_step = 0
        self._observation: Any = None

    # ------------------------------------------------------------------ the macro-step interface
    @property
    def offered(self) -> CandidateSet | None:
        """The candidates of the latest :meth:`offer` (None before the first)."""
        return self._offered

    def offer(self, view: PlannerView, allowed: np.ndarray | None = None) -> CandidateSet:
        """Build (and remember) the candidates of ``view`` for the next decision."""
        self._offered = self.builder.build(view, allowed)
        return self._offered

    def commit(self, slot: int, view: PlannerView) -> FrontierGoal:
        """Commit to the goal of ``slot`` of the latest offer (an :class:`ActionError` naming an empty or unknown slot)."""
        offered = self._offered
        if offered is None:
            raise ActionError(f"slot {slot}: no candidates were offered yet (call offer() first)")
        goal = offered.goal(int(slot))  # an ActionError naming an empty or unknown slot
        self._set_goal(goal)
        self._goal_step = view.step
        return goal

    def keep_goal(self, view: PlannerView, info: Mapping[str, Any]) -> bool:
        """After a time step: False when the goal is given up, invalid, or its budget is spent (then the goal is dropped)."""
        if self._goal is None:
            return False
        self._review_goal(view, info)
        if self._goal is not None:
            self._reconsider_goal(view, lambda: self._allowed_mask(view))
        return self._goal is not None

    # ------------------------------------------------------------------ ExplorationPolicy
    def act(self, observation: Any, info: Mapping[str, Any]) -> np.ndarray:
        self._observation = observation
        return super().act(observation, info)

    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        if self.chooser is None:
            raise ActionError("FrontierChoicePolicy has no chooser: give it one, or drive it with offer() / commit()")
        candidates = self.offer(view, allowed)
        if candidates.sources[0] == HOLD:  # nothing left by the env's rule either: done (see the module docstring)
            return None
        slot = int(self.chooser(candidates, self._observation, view))
        return self.commit(slot, view)

    def _reconsider_goal(self, view: PlannerView, allowed: Callable[[], np.ndarray]) -> None:
        """The budget: a goal commanded ``macro_step_budget`` steps is chosen again."""
        if self._goal is not None and view.step - self._goal_step >= self.config.macro_step_budget:
            self._set_goal(None)

    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        return self.builder.frontier_cells(observed, predicted, source)


__all__ = ["Chooser", "FrontierChoiceConfig", "FrontierChoicePolicy"]
