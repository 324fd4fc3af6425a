"""The robot: a pymunk disk body, the inflated belief cost map, A* planning and the per-step navigator."""

from senseexpo_gym.robot.body import MoveResult, RobotBody, RobotConfig, wall_segments_m
from senseexpo_gym.robot.costmap import InflatedCostMap
from senseexpo_gym.robot.navigator import NavigationStep, Navigator, NavigatorConfig
from senseexpo_gym.robot.path_planner import nearest_passable_cell, plan_path, shortcut_cells, smooth_path

__all__ = [
    "InflatedCostMap",
    "MoveResult",
    "NavigationStep",
    "Navigator",
    "NavigatorConfig",
    "RobotBody",
    "RobotConfig",
    "nearest_passable_cell",
    "plan_path",
    "shortcut_cells",
    "smooth_path",
    "wall_segments_m",
]
