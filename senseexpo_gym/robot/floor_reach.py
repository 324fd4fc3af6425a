"""How much of a map's coverage region the robot can reach from a start, on the fully known map, by the planning model.

Two fractions of the coverage region, both from the cells A* can reach (finite weight,
8-connected to the start's cell, as :func:`senseexpo_gym.core.reachability.reachable_mask`):

* ``centre``: coverage cells the robot's *centre* can stand on. Cells closer to a wall than
  the radius never count, so this stays well below 1 (about 0.8-0.9 on KTH floors).
* ``body``: coverage cells the robot's *disk* overlaps when centred on some reachable cell
  centre (exact disk-square overlap). Only cells in rooms the robot cannot enter, and the
  odd corner, are missing: this is the fraction a closed doorway takes away.

:func:`env_start_poses` gives the starts the env draws for a map: its published poses, else
those of ``random_free_pose`` with the reset seeds that pick the map in a ``per-seed`` env.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from senseexpo_gym.core.grid import FREE, OCCUPIED, OccupancyGrid, Pose
from senseexpo_gym.core.reachability import disk_footprint, reachable_mask


@dataclass(frozen=True)
class Reach:
    """Fractions of the coverage region reachable from one start (see the module docstring)."""

    centre: float
    body: float


def known_belief(grid: OccupancyGrid) -> np.ndarray:
    """The belief 'everything observed': free cells free, every cell the body cannot enter occupied."""
    return np.where(grid.cells == FREE, FREE, OCCUPIED).astype(np.uint8)


def reach_from(grid: OccupancyGrid, weights: np.ndarray, start: Pose | tuple[float, float], radius_m: float) -> Reach:
    """:class:`Reach` of the coverage region of ``grid`` from a world start on A* ``weights`` of the known map."""
    cell = grid.cell_of(float(start[0]), float(start[1]))
    reachable = reachable_mask(weights, cell)
    coverage = grid.coverage
    total = max(int(coverage.sum()), 1)
    touched = cv2.dilate(reachable.astype(np.uint8), disk_footprint(radius_m / grid.resolution_m)).astype(bool)
    return Reach(centre=float((reachable & coverage).sum()) / total, body=float((touched & coverage).sum()) / total)


def env_start_poses(
    grid: OccupancyGrid, map_index: int, map_count: int, count: int = 4, clearance_m: float = 0.4, radius_m: float | None = 0.2
) -> list[Pose]:
    """The map's published start poses, else the ``count`` random starts of reset seeds ``map_index + k * map_count``.

    Those are the seeds that pick map ``map_index`` in a ``map_pick="per-seed"`` env; the env
    seeds its ``np_random`` with the reset seed and draws ``random_free_pose`` with
    ``start_clearance_m`` (0.4 m by default) inside the region its ``radius_m`` disk can drive through
    (``radius_m=None``: anywhere, as the env drew before that rule).
    """
    if grid.start_poses:
        return list(grid.start_poses)
    from gymnasium.utils import seeding

    from senseexpo_gym.loaders.starts import random_free_pose

    return [
        random_free_pose(grid, seeding.np_random(map_index + k * map_count)[0], clearance_m=clearance_m, robot_radius_m=radius_m)
        for k in range(count)
    ]
