"""What a planner may read of the world: the belief (never the ground truth) and the robot's state.

The environment hands a :class:`PlannerView` to policies through ``info["planner_view"]``;
its arrays are read-only views of the env's own buffers (no copy per step).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np

from senseexpo_gym.core.completion import MIN_FRONTIER_REGION_CELLS
from senseexpo_gym.core.frame import GridFrame
from senseexpo_gym.core.grid import Pose


class GoalEncoder(Protocol):
    """How the env's action type encodes a goal (``senseexpo_gym.envs.action``): a cell or a world point -> an action."""

    def action_for_cell(self, frame: GridFrame, row: float, col: float) -> np.ndarray: ...

    def action_for_world(self, frame: GridFrame, x_m: float, y_m: float) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class PlannerView:
    """Read-only belief state for planners.

    Attributes:
        observed: (H, W) uint8 codes FREE / UNKNOWN / OCCUPIED of the map observed so far.
        predicted: (H, W) float32 occupancy probabilities of the fused predicted map
            (observed cells are certain: 0 free, 1 occupied).
        cost_weights: (H, W) float32 A* weights of the navigator (np.inf = impassable for
            the robot disk; unknown cells cost extra). Path costs from it match how the robot drives.
        pose: the robot pose in world metres / radians.
        resolution_m: metres per cell; origin_m: world (x, y) of the lower-left map corner.
        sensor_range_m: the lidar's maximum range (for information-gain raycasts).
        robot_radius_m: the robot disk's radius.
        step: the time step T of the episode.
        was_predicted: (H, W) bool, True where a local prediction was ever fused (elsewhere an
            unobserved cell holds the 0.5 prior, not a prediction); None = not provided.
        prediction_count: how many local predictions were fused so far (changes when the prediction updates).
        given_up: (H, W) bool, True within the give-up radius of a goal reached, unreachable or timed
            out this episode (:mod:`senseexpo_gym.core.completion`): no new goal goes there; None = none.
        min_frontier_region_cells: the env's smallest frontier region that is work left (its
            exploration-complete rule, which every policy falls back to).
        goal_encoder: the env's action type, which :meth:`action_for` / :meth:`action_for_cell` use;
            None = the default ``goal_normalised`` action.
        global_prediction: zero-argument callable returning the env's shared whole-map prediction of
            this step (a :class:`senseexpo_gym.predictors.global_prediction.GlobalPrediction`: tiled mean /
            variance, cached by the env's service), computed only when called; None = the env offers none.
            Not part of equality (a callable, not belief state), and dropped when the view is pickled (a
            vector env sends infos between processes: it would carry the predictor along every step).
        request_prediction: zero-argument callable a reader of the predicted layer calls first when the env has not
            been predicting (lazy prediction, ``ExplorationConfig.predict_every_steps``); it returns the view with the
            prediction made (None: the view was current). None when the env keeps the prediction up already, and in a
            view that crossed processes (a vector env's infos): a lazy env there needs ``predict_for_metrics=True``
            or the ``belief_windows`` observation for a policy that reads the prediction.
        frame: the :class:`GridFrame` of the maps (from their shape, ``resolution_m`` and ``origin_m``).
    """

    observed: np.ndarray
    predicted: np.ndarray
    cost_weights: np.ndarray
    pose: Pose
    resolution_m: float
    origin_m: tuple[float, float]
    sensor_range_m: float
    robot_radius_m: float
    step: int = 0
    was_predicted: np.ndarray | None = None
    prediction_count: int = 0
    given_up: np.ndarray | None = None
    min_frontier_region_cells: int = MIN_FRONTIER_REGION_CELLS
    goal_encoder: GoalEncoder | None = None
    global_prediction: Callable[[], Any] | None = None
    request_prediction: Callable[[], "PlannerView | None"] | None = None
    frame: GridFrame = field(init=False, repr=False)

    _ARRAY_FIELDS = ("observed", "predicted", "cost_weights")

    def __eq__(self, other: object) -> bool:
        """Equal when every array and every scalar field is equal (used by determinism checks)."""
        if not isinstance(other, PlannerView):
            return NotImplemented
        arrays_equal = all(np.array_equal(getattr(self, f), getattr(other, f)) for f in self._ARRAY_FIELDS)
        scalars = ("pose", "resolution_m", "origin_m", "sensor_range_m", "robot_radius_m", "step", "prediction_count",
                   "min_frontier_region_cells")
        masks_equal = all(
            (getattr(self, f) is None) == (getattr(other, f) is None) and (
                getattr(self, f) is None or np.array_equal(getattr(self, f), getattr(other, f)))
            for f in ("was_predicted", "given_up"))
        return arrays_equal and masks_equal and all(getattr(self, f) == getattr(other, f) for f in scalars)

    __hash__ = None  # type: ignore[assignment]  # holds arrays: not hashable

    def __getstate__(self) -> dict[str, Any]:
        """Pickle state without ``global_prediction`` and ``request_prediction`` (see the attributes)."""
        return {**self.__dict__, "global_prediction": None, "request_prediction": None}

    def __post_init__(self) -> None:
        object.__setattr__(self, "frame", GridFrame(self.observed.shape, self.resolution_m, self.origin_m))

    @property
    def shape(self) -> tuple[int, int]:
        return self.observed.shape  # type: ignore[return-value]

    @property
    def robot_cell(self) -> tuple[int, int]:
        """(row, col) of the cell holding the robot centre."""
        return self.frame.cell_of(self.pose.x_m, self.pose.y_m)

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """Integer (row, col) of the cell containing a world point (row 0 is the map's top)."""
        return self.frame.cell_of(x_m, y_m)

    def cell_centre_m(self, row: float | np.ndarray, col: float | np.ndarray) -> tuple:
        """World (x, y) in metres of the centre of cell (row, col) (arrays for array input)."""
        return self.frame.cell_centre_m(row, col)

    def action_for(self, x_m: float, y_m: float) -> np.ndarray:
        """The env action that commands the goal (x_m, y_m), in the env's action type (default: ``goal_normalised``)."""
        if self.goal_encoder is None:
            return self.frame.normalised_from_world(x_m, y_m)
        return self.goal_encoder.action_for_world(self.frame, x_m, y_m)

    def action_for_cell(self, row: float, col: float) -> np.ndarray:
        """The env action that commands the centre of cell (row, col), in the env's action type."""
        if self.goal_encoder is None:
            return self.frame.normalised_from_cell(row, col)
        return self.goal_encoder.action_for_cell(self.frame, row, col)
