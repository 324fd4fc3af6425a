"""When exploration is complete: the one rule the env terminates on and every policy falls back to.

A frontier region (8-connected observed FREE cells next to UNKNOWN, :mod:`senseexpo_gym.core.frontiers`)
is *open* when it has at least ``min_region_cells`` cells and a goal cell the robot can drive to that
is not *given up*. A place is given up once the robot reached a goal there, could not reach it or
timed out on it: frontier cells still left within ``give_up_radius_m`` of it are ones the lidar could
not clear from there (beam gaps, glancing angles), and going back would not clear them either.

Exploration is complete when no open region is left. The env terminates on this rule
(``info["exploration_complete"]``), and every policy's last resort is the nearest open region
(:class:`~senseexpo_gym.policies.base.ExplorationPolicy`), so all policies end by the same
definition: none stops while the env still sees work, none runs on after the env sees none.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from senseexpo_gym.core.frontiers import frontier_regions
from senseexpo_gym.core.grid import FREE
from senseexpo_gym.core.reachability import reachable_mask
from senseexpo_gym.errors import ConfigError

#: The smallest frontier region that counts as work left (cells): one- and two-cell specks are beam gaps.
MIN_FRONTIER_REGION_CELLS = 3


def snap_goal_cell(centroid_rc: np.ndarray, members_rc: np.ndarray, allowed: np.ndarray, standable: np.ndarray) -> tuple[int, int] | None:
    """The centroid's cell when allowed and standable, else the allowed member nearest the centroid (None if no member is allowed)."""
    members = np.asarray(members_rc, dtype=np.int64).reshape(-1, 2)
    cell = snap_goal_cells(np.asarray(centroid_rc, dtype=np.float64).reshape(1, 2), members, np.array([0, len(members)]), allowed, standable)[0]
    return None if cell[0] < 0 else (int(cell[0]), int(cell[1]))


def snap_goal_cells(centroids_rc: np.ndarray, members_rc: np.ndarray, bounds: np.ndarray, allowed: np.ndarray,
                    standable: np.ndarray) -> np.ndarray:
    """:func:`snap_goal_cell` of K groups at once: (K, 2) int64 goal cells, (-1, -1) where no member is allowed.

    Group ``k`` has centroid ``centroids_rc[k]`` and members ``members_rc[bounds[k]:bounds[k + 1]]``; among equally
    near members the first in member order wins.
    """
    centroids = np.asarray(centroids_rc, dtype=np.float64).reshape(-1, 2)
    members = np.asarray(members_rc, dtype=np.int64).reshape(-1, 2)
    count = centroids.shape[0]
    h, w = allowed.shape
    out = np.full((count, 2), -1, dtype=np.int64)
    cells = np.floor(centroids + 0.5).astype(np.int64)
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)
    on_centroid = inside.copy()
    on_centroid[inside] = allowed[cells[inside, 0], cells[inside, 1]] & standable[cells[inside, 0], cells[inside, 1]]
    out[on_centroid] = cells[on_centroid]
    group = np.repeat(np.arange(count), np.diff(bounds))
    candidates = np.flatnonzero(allowed[members[:, 0], members[:, 1]] & ~on_centroid[group])
    if candidates.size:
        of = group[candidates]
        d2 = ((members[candidates] - centroids[of]) ** 2).sum(axis=1)
        order = np.lexsort((d2, of))  # by group, then distance; stable, so the first member wins a tie
        first = order[np.concatenate(([True], of[order][1:] != of[order][:-1]))]
        out[of[first]] = members[candidates[first]]
    return out


def open_frontier_goals(
    observed: np.ndarray, allowed: np.ndarray, min_region_cells: int = MIN_FRONTIER_REGION_CELLS, merge_radius_cells: int = 0
) -> list[tuple[tuple[int, int], np.ndarray]]:
    """For each frontier region of at least ``min_region_cells`` with a goal in ``allowed``: (goal cell, members).

    The goal cell is the region's centroid when that is allowed observed FREE space, else the
    allowed member nearest the centroid; regions without one are left out. ``merge_radius_cells``
    is passed to :func:`~senseexpo_gym.core.frontiers.frontier_regions`.
    """
    regions = frontier_regions(observed, min_region_cells, merge_radius_cells)
    if regions.count == 0:
        return []
    goals = snap_goal_cells(regions.centroids_rc, regions.cells_rc, regions.bounds, allowed, np.asarray(observed) == FREE)
    return [((int(goal[0]), int(goal[1])), members) for goal, members in zip(goals, regions.all_members_rc()) if goal[0] >= 0]


def open_frontier_exists(observed: np.ndarray, allowed: np.ndarray, min_region_cells: int = MIN_FRONTIER_REGION_CELLS) -> bool:
    """``bool(open_frontier_goals(observed, allowed, min_region_cells))``, without building every region's goal."""
    regions = frontier_regions(observed, min_region_cells)
    if regions.count == 0:
        return False
    members = regions.cells_rc
    if np.any(allowed[members[:, 0], members[:, 1]]):  # a member the robot may stand on
        return True
    h, w = allowed.shape
    cells = np.floor(regions.centroids_rc + 0.5).astype(np.int64)  # else a centroid on allowed observed FREE space
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)
    r, c = cells[inside, 0], cells[inside, 1]
    return bool(np.any(allowed[r, c] & (np.asarray(observed)[r, c] == FREE)))


def goal_cells_allowed(cost_weights: np.ndarray, robot_rc: tuple[int, int], given_up: np.ndarray | None) -> np.ndarray:
    """(H, W) bool: cells a goal may take, reachable from the robot and not given up."""
    allowed = reachable_mask(cost_weights, robot_rc)
    if given_up is not None:
        allowed &= ~np.asarray(given_up, dtype=bool)
    return allowed


def exploration_complete(
    observed: np.ndarray,
    cost_weights: np.ndarray,
    robot_rc: tuple[int, int],
    given_up: np.ndarray | None = None,
    min_region_cells: int = MIN_FRONTIER_REGION_CELLS,
) -> bool:
    """True when no open frontier region is left (see the module docstring)."""
    allowed = goal_cells_allowed(cost_weights, robot_rc, given_up)
    return not open_frontier_exists(observed, allowed, min_region_cells)


class GivenUpPlaces:
    """The cells within ``radius_m`` of every goal given up this episode (reached, unreachable or timed out).

    The env builds one per episode and marks it; planners read :attr:`mask` through the planner view.
    """

    def __init__(self, shape: tuple[int, int], resolution_m: float, radius_m: float) -> None:
        if not (math.isfinite(radius_m) and radius_m >= 0):
            raise ConfigError(f"give-up radius must be a finite number of metres >= 0, got {radius_m!r}")
        self._mask = np.zeros(shape, dtype=np.uint8)
        self.radius_cells = int(round(radius_m / resolution_m))
        self.count = 0

    def give_up(self, cell_rc: tuple[int, int]) -> None:
        """Mark the disc of ``radius_cells`` around ``cell_rc`` (0 = the cell itself)."""
        cv2.circle(self._mask, (int(cell_rc[1]), int(cell_rc[0])), self.radius_cells, 1, thickness=-1)
        self.count += 1

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool, read-only: True within the radius of a given-up goal."""
        view = self._mask.view(bool)
        view.setflags(write=False)
        return view
