"""What one environment time step does for motion: update the cost map, replan if needed, drive one step along the path.

The navigator plans on the robot's *belief* (an :class:`InflatedCostMap`) and moves the
*ground-truth* body (:class:`RobotBody`), so a wall the robot has not seen yet stops it
physically. It replans only when

* the goal moved to another cell (a planner may send the same goal every step: the path is kept),
* the belief changed on the remaining path: a path cell's clearance fell below what the
  path needs there (below the inflation, i.e. the cell became impassable; or below the
  shortcut clearance on a straight shortcut), or
* the previous step was *blocked* by a wall (see :class:`MoveResult`).

``replan_count`` counts the A* searches, so a test can check the navigator does not plan
every step. A goal that cannot be reached stays unreachable until a goal in another cell
is set (or :meth:`Navigator.clear_goal` is called); so does a goal after
``max_consecutive_blocked`` blocked steps in a row. A goal commanded for ``goal_timeout_steps``
steps is reported *timed out* (the env then gives it up, :mod:`senseexpo_gym.core.completion`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from senseexpo_gym.core.belief import BeliefChange
from senseexpo_gym.core.grid import CellWindow, Pose
from senseexpo_gym.errors import ActionError, ConfigError
from senseexpo_gym.robot.body import RobotBody
from senseexpo_gym.robot.costmap import InflatedCostMap
from senseexpo_gym.robot.path_planner import DEFAULT_ESCAPE_WEIGHT, plan_path, shortcut_cells, smooth_path

_AT_WAYPOINT_M = 1e-9


@dataclass(frozen=True)
class NavigatorConfig:
    """Tolerances of the path follower (the step length and radius come from the body's :class:`RobotConfig`)."""

    goal_tolerance_m: float = 0.1
    goal_snap_radius_m: float = 0.5
    escape_radius_m: float = 0.4
    escape_weight: float = DEFAULT_ESCAPE_WEIGHT
    max_consecutive_blocked: int = 3
    goal_timeout_steps: int = 400
    smooth_path: bool = True

    def __post_init__(self) -> None:
        for name in ("goal_tolerance_m", "goal_snap_radius_m", "escape_radius_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"NavigatorConfig.{name} must be a positive finite number of metres, got {value!r}")
        weight = self.escape_weight
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not math.isfinite(weight) or weight < 1:
            raise ConfigError(f"NavigatorConfig.escape_weight must be a finite number >= 1, got {weight!r}")
        for name in ("max_consecutive_blocked", "goal_timeout_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"NavigatorConfig.{name} must be an integer >= 1, got {value!r}")


@dataclass(frozen=True, eq=False)
class NavigationStep:
    """What one :meth:`Navigator.step` did.

    Attributes:
        pose: robot pose after the step.
        distance_m: path length driven this step (<= the body's ``step_length_m``).
        collided: a wall (of the ground truth) stopped or deflected a move this step.
        blocked: a wall stopped the robot without real progress (a replan follows next step).
        goal_reached: the robot is within ``goal_tolerance_m`` of the goal, or of the
            nearest passable cell the goal was snapped to.
        goal_unreachable: no path exists on the belief (or the robot was blocked too often).
        goal_timed_out: the goal has been commanded for ``goal_timeout_steps`` steps (this one included).
        goal_cell: (row, col) of the goal's cell, None without a goal.
        replanned: an A* search ran this step.
        remaining_path_xy_m: (K, 2) world points from the robot through the remaining
            waypoints (empty when there is no path), for rendering.
    """

    pose: Pose
    distance_m: float
    collided: bool
    blocked: bool
    goal_reached: bool
    goal_unreachable: bool
    replanned: bool
    remaining_path_xy_m: np.ndarray
    goal_timed_out: bool = False
    goal_cell: tuple[int, int] | None = None


class Navigator:
    """Plans on the belief cost map and drives the body at most one step length along the path per step."""

    def __init__(self, body: RobotBody, costmap: InflatedCostMap, config: NavigatorConfig = NavigatorConfig()) -> None:
        if not isinstance(body, RobotBody) or not isinstance(costmap, InflatedCostMap):
            raise ConfigError("Navigator needs a RobotBody and an InflatedCostMap")
        if not isinstance(config, NavigatorConfig):
            raise ConfigError(f"Navigator config must be a NavigatorConfig, got {type(config).__name__}")
        grid = body.grid
        if costmap.shape != grid.shape or not math.isclose(costmap.resolution_m, grid.resolution_m):
            raise ConfigError(
                f"cost map ({costmap.shape}, {costmap.resolution_m} m) does not match the body's map "
                f"({grid.shape}, {grid.resolution_m} m)"
            )
        if costmap.robot_radius_m < body.config.radius_m:
            raise ConfigError(
                f"cost map robot_radius_m {costmap.robot_radius_m} is smaller than the body's radius {body.config.radius_m}"
            )
        half_cell_diagonal_m = grid.resolution_m * math.sqrt(2.0) / 2.0
        if config.goal_tolerance_m < half_cell_diagonal_m:
            raise ConfigError(
                f"NavigatorConfig.goal_tolerance_m {config.goal_tolerance_m} must be at least half a cell diagonal "
                f"({half_cell_diagonal_m:.3f} m) so that reaching the goal's cell centre counts"
            )
        self.body = body
        self.costmap = costmap
        self.config = config
        self.grid = grid
        self.replan_count = 0
        self._escape_radius_cells = max(1, int(math.ceil(config.escape_radius_m / grid.resolution_m)))
        self._snap_radius_cells = max(1, int(math.ceil(config.goal_snap_radius_m / grid.resolution_m)))
        self.clear_goal()

    # ------------------------------------------------------------------ episode control
    def reset(self, pose: Pose | tuple[float, ...], observed: np.ndarray) -> Pose:
        """Place the body, rebuild the cost map from the belief, forget goal and counters."""
        pose = self.body.reset(pose)
        self.costmap.full_update(observed)
        self.replan_count = 0
        self.clear_goal()
        return pose

    def clear_goal(self) -> None:
        """Forget the goal and its path; the robot stays still until the next :meth:`set_goal`."""
        self._goal_xy: np.ndarray | None = None
        self._goal_cell: tuple[int, int] | None = None
        self._target_xy: np.ndarray | None = None  # the goal, or the cell centre it was snapped to
        self._goal_snapped = False
        self._unreachable = False
        self._consecutive_blocked = 0
        self._goal_steps = 0
        self._replan_needed = False
        self._drop_path()

    def set_goal(self, goal_xy_m: tuple[float, float] | np.ndarray) -> None:
        """Aim at a world point; the same goal cell again keeps the current path (only its last point moves)."""
        goal = np.asarray(goal_xy_m, dtype=float).reshape(-1)
        if goal.shape != (2,) or not (math.isfinite(goal[0]) and math.isfinite(goal[1])):
            raise ActionError(f"goal must be two finite world coordinates (x_m, y_m), got {goal_xy_m!r}")
        cell = self.grid.cell_of(goal[0], goal[1])
        if not self.grid.contains_cell(*cell):
            width_m, height_m = self.grid.size_m
            x0, y0 = self.grid.origin_m
            raise ActionError(
                f"goal ({goal[0]:.3f} m, {goal[1]:.3f} m) lies off map {self.grid.name!r} "
                f"(x in [{x0:.2f}, {x0 + width_m:.2f}) m, y in [{y0:.2f}, {y0 + height_m:.2f}) m)"
            )
        if cell == self._goal_cell:
            self._goal_xy = goal
            if not self._goal_snapped:
                self._target_xy = goal
                if self._waypoints is not None:
                    self._waypoints[-1] = goal
            return
        self.clear_goal()
        self._goal_xy = goal
        self._goal_cell = cell
        self._target_xy = goal

    @property
    def goal_xy_m(self) -> np.ndarray | None:
        """The current goal in world metres (None when there is none)."""
        return None if self._goal_xy is None else self._goal_xy.copy()

    # ------------------------------------------------------------------ the time step
    def on_belief_change(self, change: BeliefChange) -> None:
        """Belief subscriber: a scan changed the observed map, so update the cost map and the path's validity."""
        if change.observed_changed:
            self.note_belief_change(change.belief.observed, change.window)

    def note_belief_change(self, observed: np.ndarray, changed_window: CellWindow | None) -> None:
        """Fold a belief change into the cost map now and mark the path for replanning if it crossed it.

        The env calls this right after each scan, so the cost map a planner reads is current;
        :meth:`step` then needs no window.
        """
        updated = self.costmap.update(observed, changed_window)
        if updated is not None and self._waypoints is not None and self._remaining_path_invalid():
            self._replan_needed = True

    def step(self, observed: np.ndarray, changed_window: CellWindow | None) -> NavigationStep:
        """Update the cost map for the belief change, replan if needed, drive at most one step length."""
        self.note_belief_change(observed, changed_window)
        if self._goal_xy is None:
            return self._report(0.0, False, False, False)
        self._goal_steps += 1
        if self._goal_reached():
            self._drop_path()
            return self._report(0.0, False, False, False)
        if self._unreachable:
            return self._report(0.0, False, False, False)
        replanned = False
        if self._waypoints is None or self._replan_needed:
            self._plan()
            replanned = True
            if self._unreachable:
                return self._report(0.0, False, False, True)
        distance_m, collided, blocked = self._drive(self.body.config.step_length_m)
        if blocked:
            self._consecutive_blocked += 1
            self._replan_needed = True
            if self._consecutive_blocked >= self.config.max_consecutive_blocked:
                self._unreachable = True
                self._drop_path()
        else:
            self._consecutive_blocked = 0
        if self._goal_reached():
            self._drop_path()
        return self._report(distance_m, collided, blocked, replanned)

    # ------------------------------------------------------------------ internals
    def _plan(self) -> None:
        """A* from the robot's cell to the goal's, smoothing, and the per-cell clearances the path relies on."""
        self.replan_count += 1
        self._replan_needed = False
        costmap = self.costmap
        x_m, y_m = self.body.pose[:2]
        start = self.grid.cell_of(x_m, y_m)
        escape = None if costmap.passable(*start) else costmap.escape_mask()
        path = plan_path(
            costmap.weights,
            start,
            self._goal_cell,
            escape_mask=escape,
            escape_radius_cells=self._escape_radius_cells,
            escape_weight=self.config.escape_weight,
            goal_snap_radius_cells=self._snap_radius_cells,
        )
        if path is None:
            self._unreachable = True
            self._drop_path()
            return
        if self.config.smooth_path:
            kept = smooth_path(path, costmap.weights, costmap.clearance_cells, costmap.shortcut_clearance_cells, costmap.soft_cost)
        else:
            kept = np.arange(len(path))
        self._goal_snapped = tuple(int(v) for v in path[-1]) != self._goal_cell
        self._target_xy = np.array(self.grid.cell_to_world(path[-1, 0] + 0.5, path[-1, 1] + 0.5)) if self._goal_snapped else self._goal_xy
        centres_x, centres_y = self.grid.cell_to_world(path[kept, 0] + 0.5, path[kept, 1] + 0.5)
        waypoints = np.stack([np.atleast_1d(centres_x), np.atleast_1d(centres_y)], axis=1)
        waypoints[0] = (x_m, y_m)  # start from where the robot is, not from its cell centre
        if not self._goal_snapped:
            waypoints = np.vstack([waypoints, self._goal_xy])
        self._waypoints = waypoints
        self._next = 1
        self._set_path_checks(path, kept)

    def _set_path_checks(self, path: np.ndarray, kept: np.ndarray) -> None:
        """Cells to re-check on belief changes, with the clearance each needs and the waypoint its segment leads to."""
        clearance = self.costmap.clearance_cells
        inflation = np.float32(self.costmap.inflation_cells)
        cells, needs, segments = [], [], []
        for index in range(1, len(kept)):
            a, b = int(kept[index - 1]), int(kept[index])
            if b == a + 1:  # one A* move: the cell must stay passable (escape cells: no worse than now)
                cell = path[b : b + 1]
                need = np.minimum(inflation, clearance[cell[:, 0], cell[:, 1]])
            else:  # a straight shortcut: every sampled cell keeps the shortcut clearance
                cell = shortcut_cells(path[a], path[b])
                need = np.full(len(cell), np.float32(self.costmap.shortcut_clearance_cells))
            cells.append(cell)
            needs.append(need)
            segments.append(np.full(len(cell), index))
        self._check_cells = np.concatenate(cells) if cells else np.zeros((0, 2), dtype=np.int64)
        self._check_needs = np.concatenate(needs).astype(np.float32) if needs else np.zeros(0, dtype=np.float32)
        self._check_segments = np.concatenate(segments) if segments else np.zeros(0, dtype=np.int64)

    def _remaining_path_invalid(self) -> bool:
        """True when a cell of the segments still ahead lost the clearance the path needs there."""
        ahead = self._check_segments >= self._next
        cells = self._check_cells[ahead]
        clearance = self.costmap.clearance_cells[cells[:, 0], cells[:, 1]]
        return bool(np.any(clearance < self._check_needs[ahead]))

    def _drive(self, budget_m: float) -> tuple[float, bool, bool]:
        """Follow the waypoints for at most ``budget_m``; stop at the first collision. Returns (distance, collided, blocked)."""
        travelled = 0.0
        while budget_m - travelled > _AT_WAYPOINT_M and self._next < len(self._waypoints):
            target = self._waypoints[self._next]
            move = self.body.move_toward(target, budget_m - travelled)
            travelled += move.distance_m
            if math.hypot(move.pose.x_m - target[0], move.pose.y_m - target[1]) <= _AT_WAYPOINT_M:
                self._next += 1
            elif move.distance_m <= 0.0:  # no progress without reaching the waypoint: treat as blocked
                return travelled, True, True
            if move.collided:
                return travelled, True, move.blocked
        return travelled, False, False

    def _goal_reached(self) -> bool:
        if self._target_xy is None:
            return False
        x_m, y_m = self.body.pose[:2]
        return math.hypot(x_m - self._target_xy[0], y_m - self._target_xy[1]) <= self.config.goal_tolerance_m

    def _drop_path(self) -> None:
        self._waypoints: np.ndarray | None = None
        self._next = 1
        self._check_cells = np.zeros((0, 2), dtype=np.int64)
        self._check_needs = np.zeros(0, dtype=np.float32)
        self._check_segments = np.zeros(0, dtype=np.int64)

    def _report(self, distance_m: float, collided: bool, blocked: bool, replanned: bool) -> NavigationStep:
        pose = self.body.pose
        if self._waypoints is None:
            remaining = np.zeros((0, 2))
        else:
            remaining = np.vstack([[pose.x_m, pose.y_m], self._waypoints[self._next :]])
        return NavigationStep(
            pose=pose,
            distance_m=float(distance_m),
            collided=bool(collided),
            blocked=bool(blocked),
            goal_reached=not self._unreachable and self._goal_reached(),
            goal_unreachable=self._unreachable,
            replanned=bool(replanned),
            remaining_path_xy_m=remaining,
            goal_timed_out=self._goal_xy is not None and self._goal_steps >= self.config.goal_timeout_steps,
            goal_cell=self._goal_cell,
        )
