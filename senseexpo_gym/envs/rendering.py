"""Pictures of maps and episodes (RGB uint8 arrays); rendering stays out of the simulation.

Colours: ground truth faint grey underlay, observed free white, observed walls black,
unknown cells tinted by the predicted occupancy (blue = predicted free, red = predicted
occupied), the path orange, the goal green, the robot a blue disk with a heading tick.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from senseexpo_gym.atomic import atomic_write_bytes
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

_GRID_COLOURS = np.zeros((3, 3), np.uint8)
_GRID_COLOURS[FREE] = (255, 255, 255)
_GRID_COLOURS[UNKNOWN] = (205, 205, 205)
_GRID_COLOURS[OCCUPIED] = (25, 25, 25)

MAX_RENDER_SIDE_PX = 1024
MIN_RENDER_SIDE_PX = 512


def grid_image(cells: np.ndarray) -> np.ndarray:
    """RGB (H, W, 3) picture of a code grid: free white, unknown light grey, occupied near-black."""
    return _GRID_COLOURS[np.asarray(cells)]


def render_grid(grid: OccupancyGrid, show_coverage: bool = True) -> np.ndarray:
    """RGB picture of a map; the coverage region is tinted pale green, start poses are red dots."""
    image = grid_image(grid.cells).copy()
    if show_coverage:
        image[grid.coverage] = (226, 244, 226)
    for pose in grid.start_poses:
        r, c = grid.cell_of(pose.x_m, pose.y_m)
        cv2.circle(image, (c, r), max(2, round(0.3 / grid.resolution_m)), (220, 30, 30), -1)
    return image


def render_episode(
    ground_truth: np.ndarray,
    observed: np.ndarray,
    predicted: np.ndarray,
    robot_rc: tuple[float, float],
    heading_rad: float,
    robot_radius_cells: float,
    path_rc: Sequence[tuple[float, float]] | np.ndarray | None = None,
    goal_rc: tuple[float, float] | None = None,
) -> np.ndarray:
    """RGB picture of an episode state, scaled so the longest side is at most 1024 px."""
    gt_faint = np.where(ground_truth == FREE, 235, 190).astype(np.uint8)
    image = np.repeat(gt_faint[..., None], 3, axis=2)
    unknown = observed == UNKNOWN
    p = predicted[unknown]
    tint = np.stack([150 + 100 * p, 170 - 40 * p, 250 - 150 * p], axis=-1)
    image[unknown] = (0.55 * image[unknown] + 0.45 * tint).astype(np.uint8)
    image[observed == FREE] = (255, 255, 255)
    image[observed == OCCUPIED] = (0, 0, 0)

    h, w = observed.shape
    if max(h, w) > MAX_RENDER_SIDE_PX:  # large maps shrink to fit
        scale = MAX_RENDER_SIDE_PX / max(h, w)
        image = cv2.resize(image, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    else:  # small maps grow by a whole factor so cells stay crisp
        factor = int(np.clip(MIN_RENDER_SIDE_PX // max(h, w), 1, 8))
        scale = float(factor)
        image = cv2.resize(image, (w * factor, h * factor), interpolation=cv2.INTER_NEAREST)

    def px(rc: tuple[float, float]) -> tuple[int, int]:
        return (int(round(rc[1] * scale)), int(round(rc[0] * scale)))

    if path_rc is not None and len(path_rc) > 1:
        pts = np.array([px(rc) for rc in path_rc], np.int32).reshape(-1, 1, 2)
        cv2.polylines(image, [pts], False, (255, 140, 0), max(1, round(scale)))
    if goal_rc is not None:
        cv2.drawMarker(image, px(goal_rc), (0, 170, 0), cv2.MARKER_CROSS, max(8, round(6 * scale)), max(2, round(scale)))
    centre = px(robot_rc)
    radius = max(3, round(robot_radius_cells * scale))
    cv2.circle(image, centre, radius, (30, 80, 230), -1)
    tip = (int(centre[0] + 2 * radius * np.cos(heading_rad)), int(centre[1] - 2 * radius * np.sin(heading_rad)))
    cv2.line(image, centre, tip, (30, 80, 230), max(1, radius // 2))
    return image


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Write an RGB image as PNG atomically (temp file + rename)."""
    ok, data = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"could not encode PNG for {path}")
    return atomic_write_bytes(path, data.tobytes())
