"""The common exploration-policy interface: goal commitment, blacklisting, the "exploration complete" signal.

Every policy reads only ``info["planner_view"]`` (a :class:`~senseexpo_gym.core.planner_view.PlannerView`:
the belief, never the ground truth) and answers with the env action that commands a goal.
The base class owns the commitment rule shared by all of them: keep the current goal until

* the env reports it reached (``info["goal_reached"]``),
* the env reports it unreachable (``info["goal_unreachable"]``), or the robot was
  ``info["blocked"]`` for ``max_blocked_steps`` steps in a row, or ``goal_timeout_steps`` passed,
* it became invalid: its cell is impassable in ``cost_weights``, or none of the frontier cells
  it stands for is a frontier any more (under the policy's own frontier definition), or
* the policy's :meth:`ExplorationPolicy._reconsider_goal` hook switches to a better one (the
  SenseExpo planner does when the prediction updated; the others never do).

Goals that were reached, unreachable, blocked or timed out are *blacklisted*: no later goal is
placed within ``blacklist_radius_m`` of them in the same episode. This stops a policy from
returning forever to a frontier it cannot observe away (e.g. unknown cells behind beam gaps).
When a policy finds no goal, :attr:`ExplorationPolicy.done` becomes True and the action holds
the robot's position.
"""

from __future__ import annotations

import abc
import math
import time
from dataclasses import dataclass, fields
from typing import Any, Callable, Mapping, Sequence

import cv2
import numpy as np

from senseexpo_gym.core.frontiers import frontier_regions
from senseexpo_gym.core.grid import FREE
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies.path_costs import reachable_mask


@dataclass(frozen=True)
class PolicyConfig:
    """Goal-commitment settings shared by every policy.

    Attributes:
        blacklist_radius_m: no new goal within this distance (metres) of a goal that was
            reached, unreachable, blocked or timed out earlier in the episode.
        goal_timeout_steps: give a goal up (and blacklist it) after this many env steps.
        max_blocked_steps: give a goal up after this many consecutive ``info["blocked"]`` steps.
    """

    blacklist_radius_m: float = 0.5
    goal_timeout_steps: int = 400
    max_blocked_steps: int = 3

    def __post_init__(self) -> None:
        for f in fields(self):
            check_config_field(self, f.name)

    def _check(self, name: str, value: Any) -> str | None:
        """Why ``value`` is invalid for field ``name`` (None when it is fine); subclasses extend it."""
        if name == "blacklist_radius_m" and not (is_real(value) and value >= 0):
            return "must be a finite number of metres >= 0"
        if name in ("goal_timeout_steps", "max_blocked_steps") and not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
            return "must be an integer >= 1"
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
        source: which frontier set produced it (``"observed"`` or ``"predicted"``).
    """

    cell_rc: tuple[int, int]
    members_rc: np.ndarray
    score: float
    source: str = "observed"


class ExplorationPolicy(abc.ABC):
    """Chooses exploration goals from the planner view; subclasses implement :meth:`select_goal`."""

    #: Short name used in results and on the command line.
    name: str = "policy"

    def __init__(self, config: PolicyConfig) -> None:
        self.config = config
        self.last_selection_time_s = 0.0
        self.selections = 0
        self.reset()

    # ------------------------------------------------------------------ public API
    def reset(self, seed: int | None = None) -> None:
        """Forget the episode (goal, blacklist, done flag) and reseed the policy's random generator."""
        self.rng = np.random.default_rng(seed)
        self._goal: FrontierGoal | None = None
        self._done = False
        self._blacklist_m: list[tuple[float, float]] = []
        self._goal_steps = 0
        self._blocked_steps = 0

    @property
    def done(self) -> bool:
        """True once the policy found no goal left: exploration is complete as far as it can tell."""
        return self._done

    @property
    def goal(self) -> FrontierGoal | None:
        """The goal the policy is committed to (None before the first act and once done)."""
        return self._goal

    def act(self, observation: Any, info: Mapping[str, Any]) -> np.ndarray:
        """The env action for this step: the committed goal, a new one when needed, or hold when done."""
        view = planner_view_of(info)
        if self._goal is not None:
            self._review_goal(view, info)
        if self._goal is not None:
            self._reconsider_goal(view, lambda: self._allowed_mask(view))
        if self._goal is None:
            start = time.perf_counter()
            self._set_goal(self.select_goal(view, self._allowed_mask(view)))
            self.last_selection_time_s = time.perf_counter() - start
            self.selections += 1
        if self._goal is None:
            self._done = True
            return view.action_for(view.pose.x_m, view.pose.y_m)
        self._done = False
        self._goal_steps += 1
        return view.action_for_cell(*self._goal.cell_rc)

    @abc.abstractmethod
    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        """A new goal whose cell is in ``allowed`` (reachable, not blacklisted), or None when none is left."""

    @abc.abstractmethod
    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        """The policy's frontier mask of (possibly cropped) maps for goals of ``source``, used to re-validate goals."""

    # ------------------------------------------------------------------ commitment
    def _set_goal(self, goal: FrontierGoal | None) -> None:
        """Commit to ``goal`` (None: none left) and restart its timeout and blocked counters."""
        self._goal = goal
        self._goal_steps = 0
        self._blocked_steps = 0

    def _reconsider_goal(self, view: PlannerView, allowed: Callable[[], np.ndarray]) -> None:
        """Hook: a policy that re-selects while committed (e.g. when the prediction changed) may call
        :meth:`_set_goal` here; ``allowed()`` computes the allowed-cells mask on demand. Default: keep the goal."""

    def _review_goal(self, view: PlannerView, info: Mapping[str, Any]) -> None:
        """Drop the goal when reached, reported unreachable, blocked, timed out or no longer valid."""
        goal = self._goal
        assert goal is not None
        self._blocked_steps = self._blocked_steps + 1 if info.get("blocked", False) else 0
        give_up = (
            bool(info.get("goal_reached", False))
            or bool(info.get("goal_unreachable", False))
            or self._blocked_steps >= self.config.max_blocked_steps
            or self._goal_steps >= self.config.goal_timeout_steps
        )
        if give_up:
            self._blacklist_m.append(view.cell_centre_m(*goal.cell_rc))
            self._goal = None
        elif not self._goal_still_valid(view, goal):
            self._goal = None

    def _goal_still_valid(self, view: PlannerView, goal: FrontierGoal) -> bool:
        r, c = goal.cell_rc
        if not np.isfinite(view.cost_weights[r, c]):
            return False
        members = goal.members_rc
        h, w = view.shape
        r0, c0 = max(int(members[:, 0].min()) - 1, 0), max(int(members[:, 1].min()) - 1, 0)
        r1, c1 = min(int(members[:, 0].max()) + 2, h), min(int(members[:, 1].max()) + 2, w)
        mask = self.frontier_cells(view.observed[r0:r1, c0:c1], view.predicted[r0:r1, c0:c1], goal.source)
        return bool(mask[members[:, 0] - r0, members[:, 1] - c0].any())

    def _allowed_mask(self, view: PlannerView) -> np.ndarray:
        """Cells a new goal may take: reachable from the robot and outside every blacklist disc."""
        allowed = reachable_mask(view.cost_weights, view.robot_cell)
        if self._blacklist_m:
            allowed &= ~discs_mask(view, self._blacklist_m, self.config.blacklist_radius_m)
        return allowed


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


def snap_goal_cell(centroid_rc: np.ndarray, members_rc: np.ndarray, allowed: np.ndarray, standable: np.ndarray) -> tuple[int, int] | None:
    """The centroid's cell when allowed and standable, else the allowed member nearest the centroid (None if no member is allowed)."""
    h, w = allowed.shape
    r, c = int(math.floor(centroid_rc[0] + 0.5)), int(math.floor(centroid_rc[1] + 0.5))
    if 0 <= r < h and 0 <= c < w and allowed[r, c] and standable[r, c]:
        return r, c
    ok = allowed[members_rc[:, 0], members_rc[:, 1]]
    if not ok.any():
        return None
    candidates = members_rc[ok]
    d2 = ((candidates - np.asarray(centroid_rc)[None, :]) ** 2).sum(axis=1)
    best = candidates[int(np.argmin(d2))]
    return int(best[0]), int(best[1])


def observed_free(view: PlannerView) -> np.ndarray:
    """(H, W) bool: cells observed FREE (the standable cells of observed-frontier policies)."""
    return view.observed == FREE


def region_goal_cells(
    view: PlannerView, allowed: np.ndarray, min_region_cells: int, merge_radius_cells: int = 0
) -> list[tuple[tuple[int, int], np.ndarray]]:
    """For each observed frontier region of at least ``min_region_cells``: its snapped goal cell and members.

    The goal cell is the region's centroid when that is reachable observed free space, else
    the reachable member nearest the centroid; regions without a reachable member are left out.
    ``merge_radius_cells`` is passed to :func:`frontier_regions`.
    """
    regions = frontier_regions(view.observed, min_region_cells, merge_radius_cells)
    if regions.count == 0:
        return []
    standable = observed_free(view)
    out = []
    for centroid, members in zip(regions.centroids_rc, regions.all_members_rc()):
        cell = snap_goal_cell(centroid, members, allowed, standable)
        if cell is not None:
            out.append((cell, members))
    return out
