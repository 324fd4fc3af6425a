"""The common exploration-policy interface: goal commitment and the shared end of exploration.

Every policy reads only ``info["planner_view"]`` (a :class:`~senseexpo_gym.core.planner_view.PlannerView`:
the belief, never the ground truth) and answers with the env action that commands a goal.
The base class owns the commitment rule shared by all of them: keep the current goal until

* the env reports it given up (``info["goal_given_up"]``: reached, unreachable, or commanded
  for the env's ``goal_timeout_steps``),
* it became invalid: its cell is impassable in ``cost_weights``, or none of the frontier cells
  it stands for is a frontier any more (under the policy's own frontier definition), or
* the policy's :meth:`ExplorationPolicy._reconsider_goal` hook switches to a better one (the
  SenseExpo planner does when the prediction updated; the others never do).

New goals go only to cells the robot can reach and the env has not given up
(``PlannerView.given_up``: the cells around goals given up earlier in the episode), so no policy
returns forever to a frontier it cannot observe away (e.g. unknown cells behind beam gaps).

When a policy's own selection finds no goal, it falls back to the nearest *open* frontier region,
the env's exploration-complete rule (:mod:`senseexpo_gym.core.completion`): the env alone decides
when exploration is complete, and no policy idles while the env still sees work. Only when no open
region is left either does :attr:`ExplorationPolicy.done` become True (the action then holds the
robot's position, and the env terminates with ``info["exploration_complete"]``).
"""

from __future__ import annotations

import abc
import math
import time
from dataclasses import dataclass, fields
from typing import Any, Callable, Mapping, Sequence

import cv2
import numpy as np

from senseexpo_gym.core.completion import goal_cells_allowed, open_frontier_goals
from senseexpo_gym.core.frontiers import frontier_mask
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies.path_costs import path_cost_field_m


@dataclass(frozen=True)
class PolicyConfig:
    """Settings every policy has (none yet: goal give-ups and the end of exploration are the env's,
    ``ExplorationConfig.goal_timeout_steps`` / ``give_up_radius_m`` / ``min_frontier_region_cells``)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            check_config_field(self, f.name)

    def _check(self, name: str, value: Any) -> str | None:
        """Why ``value`` is invalid for field ``name`` (None when it is fine); subclasses extend it."""
        return None


@dataclass(frozen=True)
class FrontierRegionConfig(PolicyConfig):
    """Settings of the policies that pick among observed frontier regions.

    Attributes:
        min_region_cells: frontier regions (8-connected) with fewer cells are ignored as noise.
    """

    min_region_cells: int = 3

    def _check(self, name: str, value: Any) -> str | None:
        if name == "min_region_cells" and not (isinstance(value, int) and value >= 1):
            return "must be an integer >= 1"
        return super()._check(name, value)


def is_real(value: Any) -> bool:
    """True for a finite int or float (bools excluded): config checks test this before comparing."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) and math.isfinite(value)


def check_config_field(config: PolicyConfig, name: str) -> None:
    """Raise :class:`ConfigError` naming the class, field and value when ``config._check`` refuses it."""
    value = getattr(config, name)
    why = config._check(name, value)
    if why is not None:
        raise ConfigError(f"{type(config).__name__}.{name} = {value!r}: {why}")


@dataclass(frozen=True, eq=False)
class FrontierGoal:
    """A chosen goal and the frontier cells it stands for.

    Attributes:
        cell_rc: (row, col) of the goal cell (reachable when chosen).
        members_rc: (n, 2) int cells of the frontier cluster / region behind the goal.
        score: the policy's selection score (utility, gain, -cost ...), for logs.
        source: which frontier set produced it (``"observed"``, ``"predicted"``, or :data:`OPEN_REGION`
            for the env's rule as the fallback).
    """

    cell_rc: tuple[int, int]
    members_rc: np.ndarray
    score: float
    source: str = "observed"


#: ``FrontierGoal.source`` of a goal from the env's rule (the fallback): re-validated on the classic frontier.
OPEN_REGION = "open_region"


class ExplorationPolicy(abc.ABC):
    """Chooses exploration goals from the planner view; subclasses implement :meth:`select_goal`."""

    #: Short name used in results and on the command line.
    name: str = "policy"
    #: Whether the policy reads the env's predicted layer (``PlannerView.predicted``, ``was_predicted``,
    #: ``prediction_count``): a lazy env (``ExplorationConfig.predict_for_metrics=False``, ``observed_windows``)
    #: then starts predicting at the policy's first step; False lets it never predict.
    reads_prediction: bool = True

    def __init__(self, config: PolicyConfig) -> None:
        self.config = config
        self.last_selection_time_s = 0.0
        self.selections = 0
        self.reset()

    # ------------------------------------------------------------------ public API
    def reset(self, seed: int | None = None) -> None:
        """Forget the episode (goal, done flag) and reseed the policy's random generator."""
        self.rng = np.random.default_rng(seed)
        self._goal: FrontierGoal | None = None
        self._done = False

    @property
    def done(self) -> bool:
        """True once neither the policy nor the env's rule finds a goal: the env then reports exploration complete."""
        return self._done

    @property
    def goal(self) -> FrontierGoal | None:
        """The goal the policy is committed to (None before the first act and once done)."""
        return self._goal

    def act(self, observation: Any, info: Mapping[str, Any]) -> np.ndarray:
        """The env action for this step: the committed goal, a new one when needed, or hold when done."""
        view = planner_view_of(info)
        if self.reads_prediction and view.request_prediction is not None:  # a lazy env predicts from its first reader
            view = view.request_prediction() or view
        if self._goal is not None:
            self._review_goal(view, info)
        if self._goal is not None:
            self._reconsider_goal(view, lambda: self._allowed_mask(view))
        if self._goal is None:
            start = time.perf_counter()
            allowed = self._allowed_mask(view)
            goal = self.select_goal(view, allowed)
            if goal is None:  # the env's rule: the nearest open frontier region, if any is left
                goal = nearest_open_frontier_goal(view, allowed, view.min_frontier_region_cells, source=OPEN_REGION)
            self._set_goal(goal)
            self.last_selection_time_s = time.perf_counter() - start
            self.selections += 1
        if self._goal is None:
            self._done = True
            return view.action_for(view.pose.x_m, view.pose.y_m)
        self._done = False
        return view.action_for_cell(*self._goal.cell_rc)

    @abc.abstractmethod
    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        """A new goal whose cell is in ``allowed`` (reachable, not given up), or None when the policy sees none."""

    @abc.abstractmethod
    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        """The policy's frontier mask of (possibly cropped) maps for goals of ``source``, used to re-validate goals."""

    # ------------------------------------------------------------------ commitment
    def _set_goal(self, goal: FrontierGoal | None) -> None:
        """Commit to ``goal`` (None: none left)."""
        self._goal = goal

    def _reconsider_goal(self, view: PlannerView, allowed: Callable[[], np.ndarray]) -> None:
        """Hook: a policy that re-selects while committed (e.g. when the prediction changed) may call
        :meth:`_set_goal` here; ``allowed()`` computes the allowed-cells mask on demand. Default: keep the goal."""

    def _review_goal(self, view: PlannerView, info: Mapping[str, Any]) -> None:
        """Drop the goal when the env gave it up (reached, unreachable, timed out) or it is no longer valid."""
        goal = self._goal
        assert goal is not None
        given_up = any(bool(info.get(key, False)) for key in ("goal_given_up", "goal_reached", "goal_unreachable", "goal_timed_out"))
        if given_up or not self._goal_still_valid(view, goal):
            self._goal = None

    def _goal_still_valid(self, view: PlannerView, goal: FrontierGoal) -> bool:
        r, c = goal.cell_rc
        if not np.isfinite(view.cost_weights[r, c]):
            return False
        members = goal.members_rc
        h, w = view.shape
        r0, c0 = max(int(members[:, 0].min()) - 1, 0), max(int(members[:, 1].min()) - 1, 0)
        r1, c1 = min(int(members[:, 0].max()) + 2, h), min(int(members[:, 1].max()) + 2, w)
        observed = view.observed[r0:r1, c0:c1]
        mask = frontier_mask(observed) if goal.source == OPEN_REGION else self.frontier_cells(observed, view.predicted[r0:r1, c0:c1], goal.source)
        return bool(mask[members[:, 0] - r0, members[:, 1] - c0].any())

    def _allowed_mask(self, view: PlannerView) -> np.ndarray:
        """Cells a new goal may take: reachable from the robot and not given up by the env."""
        return goal_cells_allowed(view.cost_weights, view.robot_cell, view.given_up)


# ---------------------------------------------------------------------- helpers shared by the policies
def discs_mask(view: PlannerView, centres_m: Sequence[tuple[float, float]], radius_m: float) -> np.ndarray:
    """(H, W) bool: the cells within ``radius_m`` (rounded to whole cells; 0 = the centre's cell) of any world centre."""
    blocked = np.zeros(view.shape, dtype=np.uint8)
    radius_cells = int(round(radius_m / view.resolution_m))
    for x_m, y_m in centres_m:
        r, c = view.cell_of(x_m, y_m)
        cv2.circle(blocked, (c, r), radius_cells, 1, thickness=-1)
    return blocked.astype(bool)


def planner_view_of(info: Mapping[str, Any]) -> PlannerView:
    """``info["planner_view"]``, or a :class:`ConfigError` saying the env does not provide one."""
    view = info.get("planner_view") if isinstance(info, Mapping) else None
    if not isinstance(view, PlannerView):
        raise ConfigError(f"exploration policies need info['planner_view'] (a PlannerView) from the env, got {type(view).__name__}")
    return view


def nearest_open_frontier_goal(view: PlannerView, allowed: np.ndarray, min_region_cells: int, source: str = "observed",
                               within_m: float | None = None) -> FrontierGoal | None:
    """The frontier region of at least ``min_region_cells`` whose goal cell is nearest by path cost (None: none left).

    Nearest frontier's choice (Yamauchi 1997), and every policy's fallback with the env's
    ``min_frontier_region_cells`` (:mod:`senseexpo_gym.core.completion`). With ``within_m``, only a region whose goal
    is at most that many path metres away counts (None when there is none that near).
    """
    candidates = open_frontier_goals(view.observed, allowed, min_region_cells)
    if within_m is not None and candidates:  # a path is never shorter than the straight line: a cheap first cut
        centre_r, centre_c = view.robot_cell
        reach_cells = within_m / view.resolution_m
        candidates = [(cell, members) for cell, members in candidates
                      if math.hypot(cell[0] - centre_r, cell[1] - centre_c) <= reach_cells]
    if not candidates:
        return None
    targets = np.array([cell for cell, _ in candidates], dtype=np.int64)
    # Dijkstra settles cells in cost order: the first target settled is the path-nearest one.
    field = path_cost_field_m(view.cost_weights, view.robot_cell, view.resolution_m, targets, stop_at_first_target=True)
    costs = field[targets[:, 0], targets[:, 1]]
    best = int(np.argmin(costs))
    if not np.isfinite(costs[best]) or (within_m is not None and costs[best] > within_m):
        return None
    cell, members = candidates[best]
    return FrontierGoal(cell_rc=cell, members_rc=members, score=-float(costs[best]), source=source)
