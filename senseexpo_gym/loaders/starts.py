"""Start poses and coverage regions of loaded maps, and seeded random free start poses.

Every loader of this package ends with :func:`finish_loaded_grid`, so one rule defines the
coverage region of every real map (:func:`coverage_region`): the free cells inside the
bounding box of the map's occupied cells that are 4-connected to a published start pose,
or the largest such region when the map publishes none (a start pose outside the box
seeds nothing). The bounding box matters for
maps whose outside is free space (the MRPB worlds have doors to a free exterior that runs
to the image border); it leaves maps whose walls are closed unchanged.
"""

from __future__ import annotations

import math
import os
from typing import Iterable, Sequence

import numpy as np

from senseexpo_gym.core.grid import FREE, OCCUPIED, OccupancyGrid, Pose, clearance_cells_map, components_containing
from senseexpo_gym.core.reachability import largest_drivable_region
from senseexpo_gym.errors import ConfigError, MapContentError, StartPoseError

# Largest grid a loader builds (cells); guards against corrupt headers asking for absurd sizes.
MAX_GRID_CELLS = 100_000_000


def walls_bounding_box(cells: np.ndarray) -> np.ndarray:
    """Bool mask of the bounding box of the occupied cells (the whole map when none is occupied)."""
    occupied = np.asarray(cells) == OCCUPIED
    box = np.zeros(occupied.shape, dtype=bool)
    rows = np.flatnonzero(occupied.any(axis=1))
    cols = np.flatnonzero(occupied.any(axis=0))
    if rows.size == 0:
        box[:] = True
    else:
        box[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1] = True
    return box


def coverage_region(cells: np.ndarray, start_cells_rc: Iterable[tuple[int, int]] = ()) -> np.ndarray:
    """The library's coverage rule: free cells in the walls' bounding box 4-connected to a start cell (else the largest region).

    When that box holds no free cell (a map whose walls do not surround its free space),
    the whole map's free cells are used instead.
    """
    seeds = list(start_cells_rc)
    free = np.asarray(cells) == FREE
    region = components_containing(free & walls_bounding_box(cells), seeds)
    return region if region.any() else components_containing(free, seeds)


def positive_metres(value: object, field: str, where: str) -> float:
    """``value`` as a positive finite float, else a :class:`ConfigError` naming ``where`` and the field."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not (
        math.isfinite(value) and value > 0
    ):
        raise ConfigError(f"{where}: {field} must be a positive number of metres, got {value!r}")
    return float(value)


def finish_loaded_grid(
    path: str | os.PathLike,
    cells: np.ndarray,
    native_resolution_m: float,
    resolution_m: float | None,
    origin_m: tuple[float, float],
    name: str,
    source: str,
    start_poses: Sequence[Pose] = (),
    coverage: np.ndarray | None = None,
) -> OccupancyGrid:
    """Build the grid a loader read, resample it, set its coverage region and validate its start poses.

    ``coverage=None`` applies :func:`coverage_region` at the returned resolution; a given
    mask (a saved archive) is kept and resampled. Every failure names ``path``.
    """
    where = str(path)
    native_m = positive_metres(native_resolution_m, "source resolution", where)
    target_m = native_m if resolution_m is None else positive_metres(resolution_m, "resolution_m", where)
    height, width = np.shape(cells)
    ratio = target_m / native_m
    out_cells = math.ceil(height / ratio) * math.ceil(width / ratio)
    if max(out_cells, height * width) > MAX_GRID_CELLS:
        raise MapContentError(
            f"{where}: a {height} x {width} map at {native_m} m resampled to {target_m} m would need "
            f"{out_cells} cells (limit {MAX_GRID_CELLS}); check the file's resolution and size"
        )
    try:
        grid = OccupancyGrid(
            cells=cells,
            resolution_m=native_m,
            origin_m=origin_m,
            name=name,
            source=source,
            coverage=coverage,
            start_poses=tuple(start_poses),
        ).resampled(target_m)
        for pose in grid.start_poses:
            grid.validate_pose(pose)
        if coverage is None:
            region = coverage_region(grid.cells, [grid.cell_of(p.x_m, p.y_m) for p in grid.start_poses])
            grid = grid.with_updates(coverage=region)
    except (MapContentError, StartPoseError) as error:
        raise type(error)(f"{where}: {error}") from None
    return grid


def start_poses(grid: OccupancyGrid, clearance_m: float = 0.0) -> tuple[Pose, ...]:
    """The grid's published start poses, each checked by :meth:`OccupancyGrid.validate_pose` with the given clearance."""
    return tuple(grid.validate_pose(pose, clearance_m=clearance_m) for pose in grid.start_poses)


def random_free_pose(
    grid: OccupancyGrid,
    rng: np.random.Generator,
    clearance_m: float = 0.3,
    within_coverage: bool = True,
    robot_radius_m: float | None = None,
) -> Pose:
    """A uniformly drawn pose at the centre of a free cell with ``clearance_m`` to the nearest non-free cell, random heading.

    With ``robot_radius_m`` the pose also lies in the largest region a
    disk of that radius can drive through (:func:`~senseexpo_gym.core.reachability.largest_drivable_region`), so a start is
    never sealed in a closet: a first draw outside it is redrawn inside it, and every first draw
    inside it is kept, so starts that were already fine do not move.
    Deterministic for a seeded ``rng``; the pose passes ``grid.validate_pose(pose, clearance_m)``.
    Raises :class:`StartPoseError` when no (coverage) cell has that clearance.
    """
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), got {type(rng).__name__}")
    if not (isinstance(clearance_m, (int, float)) and math.isfinite(clearance_m) and clearance_m >= 0):
        raise ConfigError(f"clearance_m must be a finite number >= 0, got {clearance_m!r}")
    candidates = clearance_cells_map(grid.cells) * grid.resolution_m >= clearance_m
    candidates &= grid.free_mask
    if within_coverage:
        candidates &= grid.coverage
    flat = np.flatnonzero(candidates)
    if flat.size == 0:
        region = "coverage region" if within_coverage else "map"
        raise StartPoseError(f"map {grid.name!r}: no free cell of the {region} has {clearance_m:.2f} m clearance")
    index = int(flat[rng.integers(flat.size)])
    if robot_radius_m is not None:
        if not (isinstance(robot_radius_m, (int, float)) and math.isfinite(robot_radius_m) and robot_radius_m > 0):
            raise ConfigError(f"robot_radius_m must be a finite number > 0, got {robot_radius_m!r}")
        main = largest_drivable_region(grid.cells, robot_radius_m / grid.resolution_m).ravel()
        if not main[index]:  # sealed off from most of the map: redraw among the candidates inside the main region
            inside = flat[main[flat]]
            if inside.size == 0:
                raise StartPoseError(f"map {grid.name!r}: no free cell with {clearance_m:.2f} m clearance lies in the region "
                                     f"a {robot_radius_m:.2f} m disk can drive through")
            index = int(inside[rng.integers(inside.size)])
    row, col = np.unravel_index(index, candidates.shape)
    x_m, y_m = grid.cell_to_world(row + 0.5, col + 0.5)
    heading_rad = float(rng.uniform(-math.pi, math.pi))
    return Pose(x_m, y_m, heading_rad)

