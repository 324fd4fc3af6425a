"""What the robot can reach: passable cells, the connected region around the robot, the drivable region of a known map.

One module for every reachability question, used by the end-of-exploration rule and the policies
(which frontier cells can be driven to, :mod:`senseexpo_gym.core.completion`), the navigator (a
passable start cell next to the robot) and the random-start draw (a start is never sealed in a
closet). Passable means a finite cost-map weight; connectivity is 8-neighbour, as the
navigator's A* searches.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from senseexpo_gym.core.grid import FREE
from senseexpo_gym.errors import MapContentError


def check_cost_weights(cost_weights: np.ndarray) -> np.ndarray:
    """``cost_weights`` as an array after checking it is a 2-D float map (a :class:`MapContentError` otherwise)."""
    weights = np.asarray(cost_weights)
    if weights.ndim != 2 or not np.issubdtype(weights.dtype, np.floating):
        raise MapContentError(f"cost_weights must be a 2-D float array, got shape {weights.shape} dtype {weights.dtype}")
    return weights


def passable_mask(cost_weights: np.ndarray) -> np.ndarray:
    """(H, W) bool: cells the robot disk may occupy (finite navigator weight)."""
    return np.isfinite(check_cost_weights(cost_weights))


#: How far (in cells) to look for a passable start when the robot's own cell is impassable (inflation can
#: cover it). The navigator's A* uses the same value as its start-escape radius, so policies and
#: navigator agree on where the robot can go.
START_SEARCH_RADIUS_CELLS = 4


def start_cell(cost_weights: np.ndarray, robot_rc: tuple[int, int]) -> tuple[int, int] | None:
    """The robot's cell when passable, else the nearest passable cell within ``START_SEARCH_RADIUS_CELLS`` (None if none)."""
    h, w = cost_weights.shape
    r, c = int(robot_rc[0]), int(robot_rc[1])
    if not (0 <= r < h and 0 <= c < w):
        return None
    if np.isfinite(cost_weights[r, c]):
        return r, c
    return nearest_passable_cell(cost_weights, (r, c), START_SEARCH_RADIUS_CELLS)


def reachable_mask(cost_weights: np.ndarray, robot_rc: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: passable cells 8-connected to the robot (empty when no passable start cell is near the robot)."""
    passable = passable_mask(cost_weights)
    start = start_cell(cost_weights, robot_rc)
    if start is None:
        return np.zeros_like(passable)
    _, labels = cv2.connectedComponents(passable.view(np.uint8), connectivity=8)
    return labels == labels[start]


def nearest_passable_cell(weights: np.ndarray, cell_rc: tuple[int, int], radius_cells: int) -> tuple[int, int] | None:
    """The finite-weight cell nearest to ``cell_rc`` (Euclidean, within ``radius_cells``), or None."""
    r, c = cell_rc
    height, width = weights.shape
    r0, r1 = max(r - radius_cells, 0), min(r + radius_cells + 1, height)
    c0, c1 = max(c - radius_cells, 0), min(c + radius_cells + 1, width)
    rows, cols = np.nonzero(np.isfinite(weights[r0:r1, c0:c1]))
    if len(rows) == 0:
        return None
    distance_sq = (rows + r0 - r) ** 2 + (cols + c0 - c) ** 2
    best = int(np.argmin(distance_sq))  # first minimum = smallest row, then column
    if distance_sq[best] > radius_cells**2:
        return None
    return (int(rows[best] + r0), int(cols[best] + c0))


def disk_footprint(radius_cells: float) -> np.ndarray:
    """uint8 kernel of the cell offsets whose square a disk of ``radius_cells`` centred on a cell centre overlaps."""
    reach = int(math.ceil(radius_cells + 0.5))
    offsets = np.arange(-reach, reach + 1)
    gap = np.maximum(np.abs(offsets) - 0.5, 0.0)
    return ((gap[:, None] ** 2 + gap[None, :] ** 2) < radius_cells**2).astype(np.uint8)


def largest_drivable_region(cells: np.ndarray, radius_cells: float) -> np.ndarray:
    """bool mask of the largest 8-connected region of cell centres a disk of ``radius_cells`` fits on.

    A centre fits when the disk overlaps no non-free cell square and stays on the map: the
    planning cost map's rule on the fully known map (``robot/costmap.py``), 8-connected like A*.
    The region is where a robot can be put down and driven between; a closet whose doorway is
    narrower than the disk is not in it.
    """
    blocked = (np.asarray(cells) != FREE).astype(np.uint8)
    near_obstacle = cv2.dilate(blocked, disk_footprint(radius_cells), borderType=cv2.BORDER_CONSTANT, borderValue=1)
    count, labels = cv2.connectedComponents((near_obstacle == 0).astype(np.uint8), connectivity=8)
    if count <= 1:
        return np.zeros(blocked.shape, dtype=bool)
    sizes = np.bincount(labels.ravel(), minlength=count)
    sizes[0] = 0
    return labels == int(np.argmax(sizes))
