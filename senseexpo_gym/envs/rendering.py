"""Pictures of maps and episodes (RGB uint8 arrays); rendering stays out of the simulation.

Colours: ground truth faint grey underlay, observed free white, observed walls black,
unknown cells tinted by the predicted occupancy (blue = predicted free, red = predicted
occupied), the planned path orange, the goal green, the robot a blue disk with a heading tick;
in replays (:func:`render_replay_frame`) also the path driven so far (teal), the frontier cells
(magenta), a legend and a coverage-vs-T inset.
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
FRONTIER_RGB = (230, 0, 200)
TRAIL_RGB = (0, 150, 150)
#: Legend of :func:`render_replay_frame`: label -> RGB swatch.
REPLAY_LEGEND = (
    ("observed free", (255, 255, 255)), ("observed wall", (0, 0, 0)), ("predicted free", (150, 170, 250)),
    ("predicted wall", (250, 130, 100)), ("frontier", FRONTIER_RGB), ("driven path", TRAIL_RGB),
    ("goal", (0, 170, 0)), ("robot", (30, 80, 230)),
)
LEGEND_WIDTH_PX = 170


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
    trail_rc: np.ndarray | None = None,
    frontier: np.ndarray | None = None,
    max_side_px: int = MAX_RENDER_SIDE_PX,
) -> np.ndarray:
    """RGB picture of an episode state, scaled so the longest side is at most ``max_side_px``.

    ``trail_rc``: (N, 2) cell coordinates of the path driven so far; ``frontier``: (H, W) bool cells to mark.
    """
    gt_faint = np.where(ground_truth == FREE, 235, 190).astype(np.uint8)
    image = np.repeat(gt_faint[..., None], 3, axis=2)
    unknown = observed == UNKNOWN
    p = predicted[unknown]
    tint = np.stack([150 + 100 * p, 170 - 40 * p, 250 - 150 * p], axis=-1)
    image[unknown] = (0.55 * image[unknown] + 0.45 * tint).astype(np.uint8)
    image[observed == FREE] = (255, 255, 255)
    image[observed == OCCUPIED] = (0, 0, 0)
    if frontier is not None:
        image[frontier] = FRONTIER_RGB

    h, w = observed.shape
    if max(h, w) > max_side_px:  # large maps shrink to fit
        scale = max_side_px / max(h, w)
        image = cv2.resize(image, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    else:  # small maps grow by a whole factor so cells stay crisp
        factor = int(np.clip(min(MIN_RENDER_SIDE_PX, max_side_px) // max(h, w), 1, 8))
        scale = float(factor)
        image = cv2.resize(image, (w * factor, h * factor), interpolation=cv2.INTER_NEAREST)

    def px(rc: tuple[float, float]) -> tuple[int, int]:
        return (int(round(rc[1] * scale)), int(round(rc[0] * scale)))

    if trail_rc is not None and len(trail_rc) > 1:
        pts = np.round(np.asarray(trail_rc, dtype=np.float64)[:, ::-1] * scale).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(image, [pts], False, TRAIL_RGB, max(1, round(scale / 2)), cv2.LINE_AA)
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


def render_replay_frame(
    frame: np.ndarray,
    title_lines: Sequence[str],
    coverage: Sequence[float],
    max_steps: int,
    step: int,
) -> np.ndarray:
    """``frame`` (an :func:`render_episode` picture) with a legend panel on the right: up to three title lines (each cut
    to the panel's width), the step and coverage, the colour key and an inset of observed coverage against T (0 .. ``max_steps``)."""
    h = max(frame.shape[0], 330)
    panel = np.full((h, LEGEND_WIDTH_PX, 3), 245, np.uint8)
    font, small = cv2.FONT_HERSHEY_SIMPLEX, 0.38
    for i, line in enumerate(list(title_lines)[:3]):
        cv2.putText(panel, line[:27], (6, 14 + 13 * i), font, small, (20, 20, 20), 1, cv2.LINE_AA)
    cover = float(coverage[-1]) if len(coverage) else 0.0
    cv2.putText(panel, f"T = {step}   coverage {100 * cover:.1f} %", (6, 58), font, small, (20, 20, 20), 1, cv2.LINE_AA)
    for i, (label, rgb) in enumerate(REPLAY_LEGEND):
        y = 74 + 17 * i
        cv2.rectangle(panel, (6, y), (20, y + 11), rgb, -1)
        cv2.rectangle(panel, (6, y), (20, y + 11), (120, 120, 120), 1)
        cv2.putText(panel, label, (26, y + 10), font, small, (20, 20, 20), 1, cv2.LINE_AA)
    # coverage vs T inset
    x0, y0, iw, ih = 26, 74 + 17 * len(REPLAY_LEGEND) + 14, LEGEND_WIDTH_PX - 34, 70
    cv2.rectangle(panel, (x0, y0), (x0 + iw, y0 + ih), (255, 255, 255), -1)
    cv2.rectangle(panel, (x0, y0), (x0 + iw, y0 + ih), (120, 120, 120), 1)
    if len(coverage) > 1:
        t = np.arange(len(coverage)) * iw / max(max_steps, len(coverage) - 1, 1)
        v = y0 + ih - np.clip(np.asarray(coverage, dtype=np.float64), 0, 1) * ih
        pts = np.stack([x0 + t, v], axis=1).round().astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(panel, [pts], False, (30, 80, 230), 1, cv2.LINE_AA)
    cv2.putText(panel, "1", (x0 - 10, y0 + 8), font, small, (20, 20, 20), 1, cv2.LINE_AA)
    cv2.putText(panel, "0", (x0 - 10, y0 + ih), font, small, (20, 20, 20), 1, cv2.LINE_AA)
    cv2.putText(panel, f"coverage vs T (0-{max_steps})", (6, y0 + ih + 14), font, small, (20, 20, 20), 1, cv2.LINE_AA)
    canvas = np.full((h, frame.shape[1] + LEGEND_WIDTH_PX, 3), 245, np.uint8)
    canvas[: frame.shape[0], : frame.shape[1]] = frame
    canvas[:, frame.shape[1]:] = panel
    return canvas


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Write an RGB image as PNG atomically (temp file + rename)."""
    ok, data = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"could not encode PNG for {path}")
    return atomic_write_bytes(path, data.tobytes())
