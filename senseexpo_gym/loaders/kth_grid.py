"""Loader for the KTH floors as rasterised by MapEx (ICRA 2025): ``occ_map.npy`` + ``valid_space.npy``.

A floor folder ``kth/grids/<id>/`` holds ``occ_map.npy`` (uint8, 0 = occupied, 254 = free,
20 px/m) and ``valid_space.npy`` (uint8 room labels, 0 = not inside a room). MapEx plans
on the half-resolution grid (10 px/m: ``block_reduce`` by 2 with a min-pool for
occupancy, the trailing odd row/column padded) padded by 500 cells on every side; its
start poses (``kth/grids/start_poses.txt``: ``map_id row col``) are cells of that grid.

Choices made here:

* World frame: origin (0, 0) at the lower-left corner of the unpadded 20 px/m map, so
  a MapEx cell ``(row, col)`` has its centre at ``x = (col - 500 + 0.5) * 0.1`` and
  ``y = H * 0.05 - (row - 500 + 0.5) * 0.1`` (``H`` = rows of ``occ_map.npy``).
* An odd trailing row (at the bottom) or column (at the right) is padded with UNKNOWN
  (MapEx's ``block_reduce`` pads it with occupied), so the 0.1 m cells coincide with
  MapEx's cells and every published start pose lands on the same cell as in MapEx.
* The building exterior is free in ``occ_map.npy`` and on some floors reaches rooms
  through gaps in the outer wall (50037764_PLAN1: one wing is connected to the rest only
  through the outside). Left free, it would let the robot and its lidar leave the
  building, so the exterior becomes UNKNOWN (non-traversable), like the outside of a KTH
  XML plan: the free cells outside every room that a 4-connected flood fill from the map
  border reaches without passing within :data:`SEAM_WIDTH_CELLS` of a room (plus that
  band next to what it reached, and outside-room cells on the map's edge). Free cells
  outside every room that the building encloses stay free: the one-pixel seams MapEx
  leaves between neighbouring rooms (every doorway crosses one), stairwells, unlabelled
  halls and light courtyards (50010536_PLAN3 has two large ones, not spaces in its XML).
* Coverage region: free cells inside a room (``valid_space > 0``) that are 4-connected
  through free cells, at the loaded resolution, to one of the floor's start poses (the
  union over its poses; the largest free component when the floor has none).
* Halving to 0.1 m (``downsample="keep-openings"``, the default). MapEx's occupancy-wins
  min-pool makes a 0.1 m cell occupied when any of its four pixels is, so a wall face
  that is jagged by one pixel grows into the opening on both sides: on 50010536_PLAN3 a
  door 9-11 px (0.45-0.55 m) wide becomes 4 cells (0.4 m), and a 0.2 m robot, which
  needs 5 cells, can no longer leave the start room. Here a 2 x 2 block is occupied when
  two or more of its pixels are; a block with a single occupied pixel (and three free ones)
  is free when that pixel is a one-pixel bump on a wall face, i.e. 4-adjacent to an
  occupied pixel of a block with two or more, and occupied otherwise (a lone pixel, a
  one-pixel diagonal wall). Then, until none is left, such a freed block is made occupied
  again wherever it and a 4-neighbouring non-occupied cell share no pair of 4-adjacent
  non-occupied pixels across their common edge. So walls never open up: two cells that are
  4-connected through non-occupied cells at 0.1 m have 4-connected non-occupied pixels at
  0.05 m, every pixel of a free cell but the dropped bump is free, and a wall face moves by
  at most one pixel (0.05 m) into the wall. ``downsample="occupancy-wins"`` gives MapEx's
  grid; other resolutions always use occupancy-wins (:meth:`OccupancyGrid.resampled`).
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose, components_containing
from senseexpo_gym.errors import ConfigError, MapFormatError, MapNotFoundError, StartPoseError
from senseexpo_gym.loaders._raster import require_positive_m

SOURCE = "kth-grid"
NATIVE_RESOLUTION_M = 0.05  # occ_map.npy / valid_space.npy: 20 px per metre
MAPEX_RESOLUTION_M = 0.1  # MapEx's planning grid: the native grid halved
MAPEX_PAD_CELLS = 500  # MapEx pads its planning grid by this many cells on every side
SEAM_WIDTH_CELLS = 3  # outside-room cells this close (native cells) to a room are seams, not exterior
START_POSES_FILENAME = "start_poses.txt"
DOWNSAMPLE_RULES = ("keep-openings", "occupancy-wins")
_OCC_FILENAME = "occ_map.npy"
_VALID_FILENAME = "valid_space.npy"
_OCCUPIED_VALUE = 0
_FREE_VALUES = (254, 255)  # 254 in the data; 255 tolerated as free, as MapEx's loader does


def _load_array(path: Path) -> np.ndarray:
    if not path.is_file():
        raise MapNotFoundError(f"KTH grid file not found: {path}")
    try:
        array = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as error:
        raise MapFormatError(f"{path}: not a readable .npy array ({error})") from None
    if not isinstance(array, np.ndarray) or array.ndim != 2 or min(array.shape) < 1:
        raise MapFormatError(f"{path}: expected a non-empty 2-D array, got shape {getattr(array, 'shape', None)}")
    return array


def _read_floor_arrays(floor_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """``occ_map.npy`` as a free mask and ``valid_space.npy`` as a room mask, both checked."""
    occ_path, valid_path = floor_dir / _OCC_FILENAME, floor_dir / _VALID_FILENAME
    occ = _load_array(occ_path)
    if occ.dtype != np.uint8:
        raise MapFormatError(f"{occ_path}: expected dtype uint8 (0 occupied, 254 free), got {occ.dtype}")
    free = np.isin(occ, _FREE_VALUES)
    if not np.all(free | (occ == _OCCUPIED_VALUE)):
        bad = np.unique(occ[~free & (occ != _OCCUPIED_VALUE)])[:5].tolist()
        raise MapFormatError(f"{occ_path}: holds values {bad}; expected only 0 (occupied) and 254 (free)")
    valid = _load_array(valid_path)
    if valid.dtype.kind not in "uib":
        raise MapFormatError(f"{valid_path}: expected integer room labels (uint8), got dtype {valid.dtype}")
    if valid.shape != occ.shape:
        raise MapFormatError(f"{valid_path}: shape {valid.shape} differs from {occ_path.name} shape {occ.shape}")
    return free, valid > 0


def _exterior_mask(free: np.ndarray, rooms: np.ndarray) -> np.ndarray:
    """The building exterior: free cells outside every room reachable from the map border.

    The flood fill from the border avoids the cells within :data:`SEAM_WIDTH_CELLS` of a
    room, so it does not run along the thin seams MapEx leaves between rooms (they reach
    every doorway); it then grows back that far into the outside-room cells it skipped.
    Outside-room cells on the map's edge rows and columns are exterior too.
    """
    outside = free & ~rooms
    band = np.ones((2 * SEAM_WIDTH_CELLS + 1, 2 * SEAM_WIDTH_CELLS + 1), np.uint8)
    away_from_rooms = outside & ~cv2.dilate(rooms.astype(np.uint8), band).astype(bool)
    _, labels = cv2.connectedComponents(away_from_rooms.astype(np.uint8), connectivity=4)
    border = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    exterior = np.isin(labels, np.unique(border[border > 0]))
    on_border = np.zeros_like(outside)
    on_border[[0, -1], :] = True
    on_border[:, [0, -1]] = True
    exterior = (exterior | (outside & on_border)).astype(np.uint8)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    outside_u8 = outside.astype(np.uint8)
    for _ in range(SEAM_WIDTH_CELLS):
        exterior = cv2.dilate(exterior, cross) & outside_u8
    return exterior.astype(bool)


def read_mapex_start_cells(start_poses_file: str | Path, map_id: str) -> list[tuple[int, int]]:
    """The (row, col) MapEx planning-grid cells listed for ``map_id`` in a ``start_poses.txt``."""
    path = Path(start_poses_file)
    if not path.is_file():
        raise MapNotFoundError(f"KTH start-pose file not found: {path}")
    cells: list[tuple[int, int]] = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        if len(fields) != 3:
            raise MapFormatError(f"{path} line {number}: expected 'map_id row col', got {line.strip()!r}")
        try:
            row, col = int(fields[1]), int(fields[2])
        except ValueError:
            raise MapFormatError(f"{path} line {number}: row and col must be integers, got {line.strip()!r}") from None
        if fields[0] == map_id:
            cells.append((row, col))
    return cells


def mapex_cell_to_world(row: int, col: int, native_height_cells: int) -> Pose:
    """World pose (heading 0) at the centre of MapEx planning-grid cell ``(row, col)`` of a floor."""
    x_m = (col - MAPEX_PAD_CELLS + 0.5) * MAPEX_RESOLUTION_M
    y_m = native_height_cells * NATIVE_RESOLUTION_M - (row - MAPEX_PAD_CELLS + 0.5) * MAPEX_RESOLUTION_M
    return Pose(x_m, y_m, 0.0)


def _resolve_floor_dir(path: str | Path) -> Path:
    path = Path(path)
    if path.is_dir():
        return path
    if path.name == _OCC_FILENAME:
        if not path.is_file():
            raise MapNotFoundError(f"KTH grid file not found: {path}")
        return path.parent
    if not path.exists():
        raise MapNotFoundError(f"KTH grid floor folder not found: {path}")
    raise MapFormatError(f"{path}: expected a KTH grid floor folder or its {_OCC_FILENAME}")


def halve_keeping_openings(cells: np.ndarray) -> np.ndarray:
    """Halve an even-sized grid of cell codes: occupied when 2+ of a block's 4 pixels are, or 1 that is no wall-face bump.

    See the module docstring ("Halving to 0.1 m"). Unknown beats free as in the
    occupancy-wins rule, and a block holding an unknown pixel keeps occupancy-wins.
    """
    height, width = cells.shape
    if height % 2 or width % 2:
        raise MapFormatError(f"halve_keeping_openings needs an even-sized grid, got {cells.shape}")
    blocks = cells.reshape(height // 2, 2, width // 2, 2)
    occupied_px = cells == OCCUPIED
    occupied_count = occupied_px.reshape(height // 2, 2, width // 2, 2).sum(axis=(1, 3))
    has_unknown = (blocks == UNKNOWN).any(axis=(1, 3))
    solid = occupied_count >= 2
    # a pixel 4-adjacent to an occupied pixel of a solid block (its own block has one pixel: the neighbour is in another)
    solid_px = np.repeat(np.repeat(solid, 2, axis=0), 2, axis=1) & occupied_px
    padded = np.pad(solid_px, 1)
    next_to_solid = padded[:-2, 1:-1] | padded[2:, 1:-1] | padded[1:-1, :-2] | padded[1:-1, 2:]
    bump_px = occupied_px & next_to_solid
    dropped = (occupied_count == 1) & ~has_unknown & bump_px.reshape(height // 2, 2, width // 2, 2).any(axis=(1, 3))
    out = np.where(occupied_count > 0, OCCUPIED, np.where(has_unknown, UNKNOWN, FREE)).astype(np.uint8)
    open_px = ~occupied_px
    # across each coarse edge: is there a pair of 4-adjacent non-occupied pixels?
    vertical_pair = open_px[1:-1:2, :] & open_px[2::2, :]
    down_ok = vertical_pair.reshape(height // 2 - 1, width // 2, 2).any(axis=2)  # edge between block rows i and i+1
    horizontal_pair = open_px[:, 1::2][:, :-1] & open_px[:, 2::2]
    right_ok = horizontal_pair.reshape(height // 2, 2, width // 2 - 1).any(axis=1)  # edge between block cols j and j+1
    while True:
        coarse_open = np.where(dropped, True, out != OCCUPIED)
        bad = np.zeros_like(dropped)
        if down_ok.size:
            broken = coarse_open[:-1] & coarse_open[1:] & ~down_ok
            bad[:-1] |= broken & dropped[:-1]
            bad[1:] |= broken & dropped[1:]
        if right_ok.size:
            broken = coarse_open[:, :-1] & coarse_open[:, 1:] & ~right_ok
            bad[:, :-1] |= broken & dropped[:, :-1]
            bad[:, 1:] |= broken & dropped[:, 1:]
        if not bad.any():
            break
        dropped &= ~bad
    out[dropped] = FREE
    return out


def load_kth_grid(
    path: str | Path,
    resolution_m: float = 0.1,
    start_poses_file: str | Path | None = None,
    downsample: str = "keep-openings",
) -> OccupancyGrid:
    """Load a MapEx KTH floor (folder or its ``occ_map.npy``) at ``resolution_m``; see the module docstring.

    ``start_poses_file`` defaults to ``start_poses.txt`` next to the floor folder, when it
    exists. Every start pose must land on a free cell at the loaded resolution.
    ``downsample`` picks the rule for halving to 0.1 m: ``"keep-openings"`` (default) or
    MapEx's ``"occupancy-wins"``; other resolutions always use occupancy-wins.
    """
    resolution_m = require_positive_m(resolution_m, "resolution_m", path)
    if downsample not in DOWNSAMPLE_RULES:
        raise ConfigError(f"{path}: downsample must be one of {DOWNSAMPLE_RULES}, got {downsample!r}")
    floor_dir = _resolve_floor_dir(path)
    name = floor_dir.name
    free, rooms = _read_floor_arrays(floor_dir)
    height, width = free.shape

    poses_path = Path(start_poses_file) if start_poses_file is not None else floor_dir.parent / START_POSES_FILENAME
    start_cells = read_mapex_start_cells(poses_path, name) if (start_poses_file is not None or poses_path.is_file()) else []
    mapex_height, mapex_width = math.ceil(height / 2), math.ceil(width / 2)
    poses = []
    for row, col in start_cells:
        if not (0 <= row - MAPEX_PAD_CELLS < mapex_height and 0 <= col - MAPEX_PAD_CELLS < mapex_width):
            raise StartPoseError(
                f"{poses_path}: start pose ({row}, {col}) of {name!r} lies off the map "
                f"(MapEx grid {mapex_height} x {mapex_width} cells inside a {MAPEX_PAD_CELLS}-cell pad)"
            )
        poses.append(mapex_cell_to_world(row, col, height))

    cells = np.where(free, FREE, OCCUPIED).astype(np.uint8)
    cells[_exterior_mask(free, rooms)] = UNKNOWN
    pad = ((0, height % 2), (0, width % 2))
    native = OccupancyGrid(
        cells=np.pad(cells, pad, constant_values=UNKNOWN),
        resolution_m=NATIVE_RESOLUTION_M,
        origin_m=(0.0, -(height % 2) * NATIVE_RESOLUTION_M),
        name=name,
        source=SOURCE,
        coverage=np.pad(rooms, pad, constant_values=False),
        start_poses=tuple(poses),
    )
    grid = native.resampled(resolution_m)
    if downsample == "keep-openings" and abs(resolution_m - 2 * NATIVE_RESOLUTION_M) < 1e-12:
        halved = halve_keeping_openings(native.cells)
        in_rooms = native.coverage.reshape(halved.shape[0], 2, halved.shape[1], 2).any(axis=(1, 3))
        grid = grid.with_updates(cells=halved, coverage=in_rooms & (halved == FREE))
    for pose in grid.start_poses:
        try:
            grid.validate_pose(pose)
        except StartPoseError as error:
            raise StartPoseError(f"{poses_path}: {error} at {resolution_m} m per cell") from None
    reachable = components_containing(grid.free_mask, [grid.cell_of(p.x_m, p.y_m) for p in grid.start_poses])
    return grid.with_updates(coverage=grid.coverage & reachable)
