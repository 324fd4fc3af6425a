"""``SenseExpo-v0``: one robot with a 2D lidar exploring an unknown floor, with a map predictor.

Data flows one way each time step T: the commanded goal -> navigator (A* on the inflated
observed map, pymunk collisions on the ground truth) -> the robot moves at most
``step_length_m`` -> lidar scan -> belief update -> predictor (when due) -> fused predicted
map -> observation, reward, metrics. The env composes the simulator core
(``sensors/``, ``robot/``, ``core/``) and knows its ground truth; nothing it hands a policy
exposes that ground truth.

Action and observation are chosen by config, each a small type owning its space and encoding
(HighwayEnv's habit): ``action={"type": "goal_normalised"}`` (default; a goal in [-1, 1]^2 over
the map's extent) or ``"goal_cell"`` (the goal's (row, col)), see :mod:`senseexpo_gym.envs.action`;
``observation={"type": "belief_windows"}`` (default; observed and predicted local windows, the
overview and the pose, a Dict of fixed shapes, images uint8 channel-first) or
``"observed_windows"``, see :mod:`senseexpo_gym.envs.observation`. Sending the same goal again
keeps the current path. Policies encode goals through ``PlannerView.action_for_cell``, which
follows the env's action type.

The env alone decides the end of exploration (:mod:`senseexpo_gym.core.completion`): it gives up
goals reached, unreachable or commanded for ``goal_timeout_steps`` (``info["goal_given_up"]``,
``PlannerView.given_up``) and terminates when no frontier region it still counts is left.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium as gym
import numpy as np

from senseexpo_gym.core.belief import BeliefMap
from senseexpo_gym.core.completion import GivenUpPlaces, exploration_complete
from senseexpo_gym.core.frontiers import FrontierTracker
from senseexpo_gym.core.grid import OccupancyGrid, Pose
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.envs.action import make_action_type
from senseexpo_gym.envs.config import ExplorationConfig, make_config
from senseexpo_gym.envs.map_source import MapSource
from senseexpo_gym.envs.observation import ObservationSource, make_observation_type
from senseexpo_gym.envs.overview import BlockOverview
from senseexpo_gym.envs.rendering import render_episode
from senseexpo_gym.errors import SenseExpoError
from senseexpo_gym.metrics import ExplorationMetrics
from senseexpo_gym.predictors.global_prediction import GlobalPredictionService
from senseexpo_gym.predictors.oracle import ground_truth_window
from senseexpo_gym.predictors.registry import make_predictor
from senseexpo_gym.robot.body import RobotBody
from senseexpo_gym.robot.costmap import InflatedCostMap
from senseexpo_gym.robot.navigator import Navigator, NavigatorConfig
from senseexpo_gym.sensors.lidar import Lidar



class ExplorationEnv(gym.Env):
    """The SenseExpo exploration environment (see the module docstring for spaces and units)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    @classmethod
    def default_config(cls) -> ExplorationConfig:
        """The documented defaults (see :class:`ExplorationConfig`)."""
        return ExplorationConfig()

    def __init__(
        self,
        config: ExplorationConfig | None = None,
        preset: str = "default",
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise SenseExpoError(f"render_mode {render_mode!r} is not supported; use one of {self.metadata['render_modes']} or None")
        self.config = make_config(config if config is not None else preset, **overrides)
        self.render_mode = render_mode
        self.predictor = make_predictor(self.config.predictor)
        # The shared whole-map prediction (PlannerView.global_prediction), computed only when a policy asks. Not for
        # the benchmark oracle: it is handed the ground truth of the robot's own window only.
        self._global_prediction = None if getattr(self.predictor, "needs_ground_truth", False) else GlobalPredictionService(
            self.predictor, window_cells=self.config.window_cells, refresh_every_steps=self.config.global_prediction_refresh_steps)
        self._maps = MapSource(self.config)
        s = self.config.window_cells
        self.observation_type = make_observation_type(self.config.observation, s, self.config.overview_cells)
        self.action_type = make_action_type(self.config.action)
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()
        self._window_buffer = np.zeros((1, 3, s, s), np.float32)
        self._simulators: dict[str, tuple[Lidar, RobotBody]] = {}
        self.grid: OccupancyGrid | None = None

    # ------------------------------------------------------------------ episode
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode: pick the map and start pose, take the first scan and prediction.

        ``options`` may hold ``start_pose`` (x_m, y_m, heading_rad) or ``start_index`` (which
        published start pose to use), and ``prediction_reader`` (True: the caller's policy reads the
        predicted layer, so predict from the reset even when neither the observation nor the metrics
        would; the evaluation loop passes its policy's ``reads_prediction``).
        """
        super().reset(seed=seed)
        if self._global_prediction is not None:
            self._global_prediction.reset(seed)
        options = options or {}
        key, grid = self._maps.pick(self.np_random, seed)
        self.grid = grid
        if key not in self._simulators:
            self._simulators[key] = (Lidar(self.config.lidar, grid), RobotBody(grid, self.config.robot))
        self._lidar, self._body = self._simulators[key]
        start = self._start_pose(grid, options)

        self._belief = BeliefMap.for_grid(grid)
        self._costmap = InflatedCostMap(grid.shape, grid.resolution_m, self.config.robot.radius_m, self.config.unknown_cost)
        self._navigator = Navigator(self._body, self._costmap, NavigatorConfig(
            goal_tolerance_m=self.config.goal_tolerance_m, goal_timeout_steps=self.config.goal_timeout_steps))
        self._given_up = GivenUpPlaces(grid.shape, grid.resolution_m, self.config.give_up_radius_m)
        self._last_given_up_cell: tuple[int, int] | None = None
        self._last_check: tuple[tuple, bool] | None = None  # (what the rule read, its answer)
        self._navigator.reset(start, self._belief.observed)
        self._frontiers = FrontierTracker(grid.shape)
        self._metrics = ExplorationMetrics(grid)
        self._metrics.reset(self._belief.observed, self._belief.predicted)
        self._overview = BlockOverview(grid.shape, self.config.overview_cells)
        self._frontiers.reset(self._belief.observed)
        for subscriber in (self._navigator, self._frontiers, self._metrics, self._overview):  # the cost map first
            self._belief.subscribe(subscriber)

        self._step_count = 0
        self._path_length_m = 0.0
        self._collisions = 0
        self._goal_xy_m: tuple[float, float] | None = None
        self._last_nav = None
        self._predictor_calls = 0
        self._prediction_wanted = bool(getattr(self.observation_type, "with_prediction", True) or self.config.predict_for_metrics
                                       or options.get("prediction_reader", False))
        new_coverage_cells = self._sense()
        if self._prediction_wanted:
            self._predict()
        return self._observation(), self._info(new_coverage_cells, exploration_complete=False)

    def step(self, action: np.ndarray):
        """One time step T: move toward the commanded goal, scan, update the belief, predict when due."""
        if self.grid is None:
            raise SenseExpoError("call reset() before step()")
        self._goal_xy_m = self._goal_from_action(action)
        self._navigator.set_goal(self._goal_xy_m)
        nav = self._navigator.step(self._belief.observed, None)  # the belief change was noted after the last scan
        self._last_nav = nav
        self._path_length_m += nav.distance_m
        self._collisions += int(nav.collided)
        self._step_count += 1
        goal_given_up = nav.goal_cell is not None and (nav.goal_reached or nav.goal_unreachable or nav.goal_timed_out)
        newly_given_up = goal_given_up and nav.goal_cell != self._last_given_up_cell
        if newly_given_up:  # a goal commanded again after it was given up is not marked again
            self._given_up.give_up(nav.goal_cell)
            self._last_given_up_cell = nav.goal_cell

        new_coverage_cells = self._sense()
        if self._prediction_wanted and self._step_count % self.config.predict_every_steps == 0:
            self._predict()

        reward = new_coverage_cells * self.grid.resolution_m**2 * self.config.reward_per_m2 - self.config.step_cost
        complete = self._exploration_complete(goal_given_up)
        coverage = self._metrics.snapshot().coverage
        terminated = complete or coverage >= self.config.coverage_target
        truncated = (not terminated) and self._step_count >= self.config.max_steps
        info = self._info(new_coverage_cells, exploration_complete=complete, goal_given_up=goal_given_up)
        return self._observation(), float(reward), bool(terminated), bool(truncated), info

    # ------------------------------------------------------------------ the pipeline
    def _sense(self) -> int:
        """Scan from the current pose into the belief (its subscribers: cost map, frontiers, metrics, overview)."""
        _, update = self._lidar.scan_into(self._belief, self._body.pose, self.np_random)
        return update.newly_observed_coverage_cells

    @property
    def predictor_calls(self) -> int:
        """How many times the env ran its predictor this episode (lazy prediction: see ``predict_every_steps``)."""
        return self._predictor_calls

    def request_prediction(self) -> PlannerView | None:
        """A reader wants the predicted layer: when nothing wanted it yet, predict now and from now on at the cadence,
        and return the new :class:`PlannerView` (None: the prediction was already kept up, the caller's view is current)."""
        if self.grid is None:
            raise SenseExpoError("call reset() before request_prediction()")
        if self._prediction_wanted:
            return None
        self._prediction_wanted = True
        self._predict()
        return self.planner_view()

    def _predict(self) -> None:
        """Run the predictor on the window around the robot and fuse it into the global predicted map."""
        self._predictor_calls += 1
        centre = self._robot_cell()
        if getattr(self.predictor, "whole_map", False):  # the benchmark-only whole-map oracle: the truth everywhere
            h, w = self.grid.shape
            side = max(h, w) + 2  # centred on the map's middle, this window covers every cell
            self._belief.fuse_prediction((h // 2, w // 2), ground_truth_window(self.grid.cells, (h // 2, w // 2), side))
            return
        self._belief.local_window_into(centre, self._window_buffer[0])
        if getattr(self.predictor, "needs_ground_truth", False):  # the benchmark-only oracle (predictors/oracle.py)
            self.predictor.set_truth_window(ground_truth_window(self.grid.cells, centre, self.config.window_cells))
        probabilities = self.predictor(self._window_buffer)
        self._belief.fuse_prediction(centre, probabilities[0])

    def _exploration_complete(self, goal_given_up: bool) -> bool:
        """No frontier on the observed map, or (checked after each goal given up and every few steps) no open region.

        The rule is :func:`senseexpo_gym.core.completion.exploration_complete`, the one every policy falls back to.
        """
        if self._frontiers.count == 0:
            return True
        due = self._step_count % self.config.frontier_check_every_steps == 0
        if not (due or goal_given_up):
            return False
        # The rule reads the observed map (changed only when cells become observed: the cost map follows it), the
        # given-up places and the robot's cell; an agent that keeps commanding a given-up goal asks the same again.
        key = (self._belief.observed_cells, self._given_up.count, self._robot_cell())
        if self._last_check is None or self._last_check[0] != key:
            answer = exploration_complete(self._belief.observed, self._costmap.weights, key[2],
                                          self._given_up.mask, self.config.min_frontier_region_cells)
            self._last_check = (key, answer)
        return self._last_check[1]

    # ------------------------------------------------------------------ helpers
    def _start_pose(self, grid: OccupancyGrid, options: dict[str, Any]) -> Pose:
        from senseexpo_gym.loaders.starts import random_free_pose

        if "start_pose" in options:
            return grid.validate_pose(options["start_pose"], clearance_m=self.config.robot.radius_m)
        if self.config.start_mode == "published" and grid.start_poses:
            index = options.get("start_index")
            if index is None:
                index = int(self.np_random.integers(len(grid.start_poses)))
            if not 0 <= int(index) < len(grid.start_poses):
                raise SenseExpoError(f"options['start_index'] = {index!r}: map {grid.name!r} has {len(grid.start_poses)} start poses")
            return grid.validate_pose(grid.start_poses[int(index)])
        return random_free_pose(grid, self.np_random, clearance_m=self.config.start_clearance_m,
                                robot_radius_m=self.config.robot.radius_m)

    def _goal_from_action(self, action: Any) -> tuple[float, float]:
        return self.action_type.goal_xy_m(action, self.grid.frame)

    def _robot_cell(self) -> tuple[int, int]:
        pose = self._body.pose
        return self.grid.cell_of(pose.x_m, pose.y_m)

    def _observation(self) -> dict[str, np.ndarray]:
        return self.observation_type.observe(ObservationSource(self.grid, self._belief, self._body.pose, self._overview))

    def planner_view(self) -> PlannerView:
        """The read-only belief state planners may use (no ground truth, no copies)."""
        return PlannerView(
            observed=self._belief.observed,
            predicted=self._belief.predicted,
            cost_weights=_read_only(self._costmap.weights),
            pose=self._body.pose,
            resolution_m=self.grid.resolution_m,
            origin_m=self.grid.origin_m,
            sensor_range_m=self.config.lidar.max_range_m,
            robot_radius_m=self.config.robot.radius_m,
            step=self._step_count,
            was_predicted=self._belief.was_predicted,
            prediction_count=self._belief.prediction_count,
            given_up=self._given_up.mask,
            min_frontier_region_cells=self.config.min_frontier_region_cells,
            goal_encoder=self.action_type,
            # partial, not a lambda: the step is fixed when the view is built
            global_prediction=None if self._global_prediction is None else functools.partial(
                self._global_prediction.get, self._belief.observed, self._step_count),
            request_prediction=None if self._prediction_wanted else self.request_prediction,
        )

    def _info(self, new_coverage_cells: int, exploration_complete: bool, goal_given_up: bool = False) -> dict[str, Any]:
        """The step's info dict: progress, the metrics of :mod:`senseexpo_gym.metrics`, navigation flags, the planner view."""
        metrics = self._metrics.snapshot()
        nav = self._last_nav
        return {
            "step": self._step_count,
            "map_name": self.grid.name,
            "path_length_m": self._path_length_m,
            # the measures of senseexpo_gym.metrics (definitions in its docstring); "coverage" = observed coverage
            "coverage": metrics.coverage,
            "map_coverage": metrics.map_coverage,
            "map_accuracy": metrics.map_accuracy,
            "correct_map_coverage": metrics.correct_map_coverage,
            "prediction_accuracy": metrics.prediction_accuracy,
            "occupied_iou": metrics.occupied_iou,
            "new_area_m2": new_coverage_cells * self.grid.resolution_m**2,
            "collisions": self._collisions,
            "blocked": bool(nav.blocked) if nav else False,
            "goal_reached": bool(nav.goal_reached) if nav else False,
            "goal_unreachable": bool(nav.goal_unreachable) if nav else False,
            "goal_timed_out": bool(nav.goal_timed_out) if nav else False,
            "goal_given_up": goal_given_up,
            "replanned": bool(nav.replanned) if nav else False,
            "exploration_complete": exploration_complete,
            "planner_view": self.planner_view(),
        }

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """RGB picture (``render_mode="rgb_array"``): ground truth faint, observed, predicted, robot, path, goal."""
        if self.render_mode is None or self.grid is None:
            return None
        pose = self._body.pose
        path_rc = None
        nav = self._last_nav
        if nav is not None and len(nav.remaining_path_xy_m):
            path = nav.remaining_path_xy_m
            rows, cols = self.grid.world_to_cell(path[:, 0], path[:, 1])
            path_rc = np.stack([rows, cols], axis=1)
        goal_rc = self.grid.world_to_cell(*self._goal_xy_m) if self._goal_xy_m is not None else None
        return render_episode(
            self.grid.cells,
            self._belief.observed,
            self._belief.predicted,
            self.grid.world_to_cell(pose.x_m, pose.y_m),
            pose.heading_rad,
            self.config.robot.radius_m / self.grid.resolution_m,
            path_rc,
            goal_rc,
        )


def _read_only(array: np.ndarray) -> np.ndarray:
    """A view of ``array`` that cannot be written through (planners must not edit env state)."""
    view = array.view()
    view.setflags(write=False)
    return view
