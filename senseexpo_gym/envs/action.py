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

New types register with :func:`register_action_type` (the frontier-choice action of the RL
env is one), without touching the env.
"""

from __future__ import annotations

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
        if np.any(np.abs(a) > 1.0 + ACTION_TOLERANCE):
            raise ActionError(f"action must lie in [-1, 1] (the map's extent), got {a.tolist()}")
        return frame.world_from_normalised(np.clip(a, -1.0, 1.0))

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
    if not np.all(np.isfinite(a)):
        raise ActionError(f"action must be finite, got {a.tolist()}")
    return a


register_action_type(NormalisedGoal.name, NormalisedGoal)
register_action_type(CellGoal.name, CellGoal)
