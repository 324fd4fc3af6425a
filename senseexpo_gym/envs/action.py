"""Action types: how an env action becomes a goal, chosen by config (``action={"type": ...}``, HighwayEnv's habit).

Each type owns its space, turns an action into the world goal the navigator drives to,
and encodes a goal cell as an action for the policies (through
:attr:`~senseexpo_gym.core.planner_view.PlannerView.goal_encoder`), so a planner that
thinks in cells never needs to know which type the env uses:

* ``goal_normalised`` (default): float32 (2,) in [-1, 1], spanning the map's extent,
  (-1, -1) = the lower-left corner (:meth:`GridFrame.world_from_normalised`).
* ``goal_cell``: ``MultiDiscrete`` (2,) ``(row, col)`` of the goal cell, row 0 at the map's
  top; no round trip through metres. The space has one shape for every map, bounded by
  ``max_side_cells`` (default 4096); a cell beyond the current map's edge is clamped onto
  the map's border cells, as the normalised type keeps +-1 inside the corner cells.
* ``frontier_choice``: ``Discrete(num_candidates)`` (default 16), the slot of one of the
  candidate goals last offered with :meth:`FrontierChoiceGoal.offer` (the frontier-choice env
  ``SenseExpo-FrontierChoice-v0``, :mod:`senseexpo_gym.rl.frontier_choice`, offers them each
  decision). An empty slot, or any slot before an offer, is refused with an :class:`ActionError`
  naming it; the space's ``sample()`` draws among the slots offered.

New types register with :func:`register_action_type` (``frontier_choice`` is one), without
touching the env.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np
from gymnasium import spaces

from senseexpo_gym.core.frame import GridFrame
from senseexpo_gym.errors import ActionError, ConfigError

#: |action| may exceed 1 by this much (float rounding) before a normalised action is refused.
ACTION_TOLERANCE = 1e-6


class ActionType:
    """Base of every action type: its space, the goal an action commands, and the action of a goal cell."""

    name = "base"

    def __init__(self, **options: Any) -> None:
        if options:
            raise ConfigError(f"action type {self.name!r} takes no option(s) {sorted(options)}")

    def space(self) -> spaces.Space:
        raise NotImplementedError

    def goal_xy_m(self, action: Any, frame: GridFrame) -> tuple[float, float]:
        """The world goal (metres) ``action`` commands on a map of ``frame``; bad actions raise :class:`ActionError`."""
        raise NotImplementedError

    def action_for_cell(self, frame: GridFrame, row: float, col: float) -> np.ndarray:
        """The action that commands the centre of cell (row, col)."""
        raise NotImplementedError

    def action_for_world(self, frame: GridFrame, x_m: float, y_m: float) -> np.ndarray:
        """The action that commands the world point (x_m, y_m) (its cell's centre for cell-valued types)."""
        raise NotImplementedError


class NormalisedGoal(ActionType):
    """``goal_normalised``: float32 (2,) in [-1, 1]^2 over the map's extent."""

    name = "goal_normalised"

    def space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (2,), np.float32)

    def goal_xy_m(self, action: Any, frame: GridFrame) -> tuple[float, float]:
        a = _numeric_pair(action)
        x, y = float(a[0]), float(a[1])  # scalars: numpy's per-call overhead on two numbers cost more than the checks
        if abs(x) > 1.0 + ACTION_TOLERANCE or abs(y) > 1.0 + ACTION_TOLERANCE:
            raise ActionError(f"action must lie in [-1, 1] (the map's extent), got {a.tolist()}")
        return frame.world_from_normalised((min(max(x, -1.0), 1.0), min(max(y, -1.0), 1.0)))

    def action_for_cell(self, frame: GridFrame, row: float, col: float) -> np.ndarray:
        return frame.normalised_from_cell(row, col)

    def action_for_world(self, frame: GridFrame, x_m: float, y_m: float) -> np.ndarray:
        return frame.normalised_from_world(x_m, y_m)


class CellGoal(ActionType):
    """``goal_cell``: int64 (2,) (row, col) of the goal cell, clamped onto the current map."""

    name = "goal_cell"

    def __init__(self, max_side_cells: int = 4096) -> None:
        if isinstance(max_side_cells, bool) or not isinstance(max_side_cells, (int, np.integer)) or max_side_cells < 1:
            raise ConfigError(f"action goal_cell: max_side_cells must be an integer >= 1, got {max_side_cells!r}")
        self.max_side_cells = int(max_side_cells)

    def space(self) -> spaces.MultiDiscrete:
        return spaces.MultiDiscrete([self.max_side_cells, self.max_side_cells])

    def goal_xy_m(self, action: Any, frame: GridFrame) -> tuple[float, float]:
        a = _numeric_pair(action)
        if not np.array_equal(a, np.round(a)):
            raise ActionError(f"a goal_cell action must hold whole cell indices (row, col), got {a.tolist()}")
        height, width = frame.shape
        if height > self.max_side_cells or width > self.max_side_cells:
            raise ActionError(f"map of {height} x {width} cells exceeds the action space's max_side_cells = "
                              f"{self.max_side_cells}; raise action={{'type': 'goal_cell', 'max_side_cells': ...}}")
        row = min(max(int(a[0]), 0), height - 1)
        col = min(max(int(a[1]), 0), width - 1)
        return frame.cell_centre_m(row, col)

    def action_for_cell(self, frame: GridFrame, row: float, col: float) -> np.ndarray:
        return np.array([int(np.floor(row)), int(np.floor(col))], dtype=np.int64)

    def action_for_world(self, frame: GridFrame, x_m: float, y_m: float) -> np.ndarray:
        return np.array(frame.cell_of(x_m, y_m), dtype=np.int64)


class CandidateSlots(spaces.Discrete):
    """``Discrete(n)`` whose ``sample()`` without a mask draws among the slots valid now (``valid``, set by the offer).

    So a random agent (or an env checker) never sends an empty slot; ``sample(mask=...)`` and
    ``sample(probability=...)`` work as for :class:`gymnasium.spaces.Discrete`. Before any offer
    every slot counts as valid.
    """

    def __init__(self, n: int, seed: int | np.random.Generator | None = None) -> None:
        super().__init__(n, seed=seed)
        self.valid = np.ones(int(n), dtype=bool)

    def sample(self, mask: np.ndarray | None = None, probability: np.ndarray | None = None) -> np.int64:
        if mask is None and probability is None and self.valid.any() and not self.valid.all():
            mask = self.valid.astype(np.int8)
        return super().sample(mask=mask, probability=probability)


class FrontierChoiceGoal(ActionType):
    """``frontier_choice``: the slot (``Discrete(num_candidates)``) of an offered candidate goal cell.

    Whoever builds the candidates (the frontier-choice env) calls :meth:`offer` with their goal
    cells and the mask of filled slots before each decision; the env then decodes a slot to the
    centre of its cell, as ``goal_cell`` does. The offer persists until the next one, so the
    same slot keeps commanding the same goal over the time steps of one macro step.
    """

    name = "frontier_choice"

    def __init__(self, num_candidates: int = 16) -> None:
        if isinstance(num_candidates, bool) or not isinstance(num_candidates, (int, np.integer)) or num_candidates < 1:
            raise ConfigError(f"action frontier_choice: num_candidates must be an integer >= 1, got {num_candidates!r}")
        self.num_candidates = int(num_candidates)
        self._slots = CandidateSlots(self.num_candidates)
        self._goal_cells = np.full((self.num_candidates, 2), -1, dtype=np.int64)
        self._valid = np.zeros(self.num_candidates, dtype=bool)
        self._offered = False

    def space(self) -> CandidateSlots:
        return self._slots

    def offer(self, goal_cells_rc: np.ndarray, valid: np.ndarray) -> None:
        """Offer the candidates of the next decision: (K, 2) int goal cells and the (K,) bool mask of filled slots."""
        cells = np.asarray(goal_cells_rc)
        mask = np.asarray(valid, dtype=bool)
        k = self.num_candidates
        if cells.shape != (k, 2) or mask.shape != (k,):
            raise ConfigError(f"frontier_choice offer needs goal cells of shape ({k}, 2) and a mask of shape ({k},), "
                              f"got {cells.shape} and {mask.shape}")
        if np.any(cells[mask] < 0):
            raise ConfigError("frontier_choice offer: a valid slot must hold a goal cell (row, col >= 0)")
        self._goal_cells[:] = cells
        self._valid[:] = mask
        self._slots.valid[:] = mask
        self._offered = True

    @property
    def valid(self) -> np.ndarray:
        """(K,) bool copy: the slots of the current offer that hold a candidate (all False before the first offer)."""
        return self._valid.copy()

    def slot_of(self, action: Any) -> int:
        """The slot ``action`` names, or an :class:`ActionError` naming it when it is no integer, out of range or empty."""
        a = np.asarray(action)
        if a.shape == (1,):
            a = a.reshape(())
        if a.shape != () or a.dtype == np.bool_ or not np.issubdtype(a.dtype, np.integer):
            raise ActionError(f"a frontier_choice action must be one integer slot in [0, {self.num_candidates}), got {action!r}")
        slot = int(a)
        if not 0 <= slot < self.num_candidates:
            raise ActionError(f"frontier_choice slot {slot} is out of range: the space is Discrete({self.num_candidates})")
        if not self._offered:
            raise ActionError(f"frontier_choice slot {slot}: no candidate goals were offered yet (the frontier-choice env "
                              "offers them at reset and after each macro step; see FrontierChoiceGoal.offer)")
        if not self._valid[slot]:
            filled = np.flatnonzero(self._valid).tolist()
            raise ActionError(f"frontier_choice slot {slot} is empty (masked): the valid slots now are {filled}; "
                              "read action_masks() (MaskablePPO does) before choosing")
        return slot

    def goal_xy_m(self, action: Any, frame: GridFrame) -> tuple[float, float]:
        row, col = (int(v) for v in self._goal_cells[self.slot_of(action)])
        height, width = frame.shape
        if not (row < height and col < width):
            raise ActionError(f"frontier_choice: the offered goal cell ({row}, {col}) lies off the {height} x {width} map")
        return frame.cell_centre_m(row, col)

    def action_for_cell(self, frame: GridFrame, row: float, col: float) -> np.ndarray:
        cell = np.array([int(np.floor(row)), int(np.floor(col))], dtype=np.int64)
        hits = np.flatnonzero(self._valid & np.all(self._goal_cells == cell[None, :], axis=1))
        if hits.size == 0:
            raise ActionError(f"frontier_choice can command only an offered candidate goal; cell ({cell[0]}, {cell[1]}) is none "
                              f"of the {int(self._valid.sum())} offered")
        return np.asarray(int(hits[0]), dtype=np.int64)

    def action_for_world(self, frame: GridFrame, x_m: float, y_m: float) -> np.ndarray:
        row, col = frame.cell_of(x_m, y_m)
        return self.action_for_cell(frame, row, col)


ACTION_TYPES: dict[str, Callable[..., ActionType]] = {}


def register_action_type(name: str, factory: Callable[..., ActionType]) -> None:
    """Make ``action={"type": name, **options}`` build ``factory(**options)``."""
    if not isinstance(name, str) or not name:
        raise ConfigError(f"an action type name must be a non-empty string, got {name!r}")
    ACTION_TYPES[name] = factory


def make_action_type(spec: dict[str, Any]) -> ActionType:
    """The action type of a config entry ``{"type": name, **options}``."""
    if not isinstance(spec, dict) or "type" not in spec:
        raise ConfigError(f"ExplorationConfig.action must be a dict with a 'type' key, got {spec!r}")
    options = {k: v for k, v in spec.items() if k != "type"}
    factory = ACTION_TYPES.get(spec["type"])
    if factory is None:
        raise ConfigError(f"unknown action type {spec['type']!r}; known types: {sorted(ACTION_TYPES)}")
    try:
        return factory(**options)
    except TypeError as exc:
        raise ConfigError(f"action type {spec['type']!r}: {exc}") from None


def _numeric_pair(action: Any) -> np.ndarray:
    """The action as a finite float64 (2,) array, or a clear :class:`ActionError`."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ActionError(f"action must be a numeric array of shape (2,), got {action!r}") from exc
    if a.shape != (2,):
        raise ActionError(f"action must have shape (2,), got shape {a.shape}")
    if not (math.isfinite(a[0]) and math.isfinite(a[1])):
        raise ActionError(f"action must be finite, got {a.tolist()}")
    return a


register_action_type(NormalisedGoal.name, NormalisedGoal)
register_action_type(CellGoal.name, CellGoal)
register_action_type(FrontierChoiceGoal.name, FrontierChoiceGoal)
