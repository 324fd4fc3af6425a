"""A* paths on a cost map (pyastar2d, 8-connected) and their smoothing into straight shortcuts.

Decisions (documented here once):

* **Start in the inflated zone.** A robot may stand on a cell that the cost map marks
  impassable only because of the inflation margin (it started next to a wall, or the
  belief changed around it). When the start cell is impassable and an ``escape_mask`` is
  given, the escape cells within ``escape_radius_cells`` of the start become passable at
  ``escape_weight`` per cell for this search only, so A* leaves the zone by the shortest
  way out; cells outside the mask (observed obstacles and cells too close to them) stay
  blocked. With no mask, or no escape route, the start is blocked and there is no path.
* **Goal inside an obstacle or the inflated zone.** The goal is snapped to the nearest
  passable cell within ``goal_snap_radius_cells`` (Euclidean, ties broken by row then
  column); if there is none, there is no path. The snapped cell is the path's last cell.
* pyastar2d charges the weight of the entered cell for straight and diagonal moves alike,
  so its paths zig-zag; :func:`smooth_path` replaces runs of cells by straight shortcuts.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pyastar2d

from senseexpo_gym.core.reachability import START_SEARCH_RADIUS_CELLS as DEFAULT_ESCAPE_RADIUS_CELLS
from senseexpo_gym.core.reachability import nearest_passable_cell
from senseexpo_gym.errors import ActionError, MapContentError

DEFAULT_ESCAPE_WEIGHT = 50.0
DEFAULT_GOAL_SNAP_RADIUS_CELLS = 5
SHORTCUT_SAMPLE_SPACING_CELLS = 0.5
"""Spacing of the clearance samples along a shortcut; see :func:`smooth_path` for why the margin covers it."""


def plan_path(
    weights: np.ndarray,
    start_rc: tuple[int, int],
    goal_rc: tuple[int, int],
    *,
    escape_mask: np.ndarray | None = None,
    escape_radius_cells: int = DEFAULT_ESCAPE_RADIUS_CELLS,
    escape_weight: float = DEFAULT_ESCAPE_WEIGHT,
    goal_snap_radius_cells: int = DEFAULT_GOAL_SNAP_RADIUS_CELLS,
) -> np.ndarray | None:
    """Cheapest 8-connected path from ``start_rc`` to ``goal_rc`` as (K, 2) int cells (start first), or None when unreachable.

    ``weights`` follows pyastar2d: float32, >= 1, ``np.inf`` = impassable. See the module
    docstring for the start-escape and goal-snap rules.
    """
    weights = _check_weights(weights)
    start = _check_cell("start_rc", start_rc, weights.shape)
    goal = _check_cell("goal_rc", goal_rc, weights.shape)
    if not np.isfinite(weights[start]):
        weights = _with_start_escape(weights, start, escape_mask, escape_radius_cells, escape_weight)
        if weights is None:
            return None
    if not np.isfinite(weights[goal]):
        goal = nearest_passable_cell(weights, goal, goal_snap_radius_cells)
        if goal is None:
            return None
    path = pyastar2d.astar_path(weights, start, goal, allow_diagonal=True)
    return None if path is None else path.astype(np.int64)


def smooth_path(
    path_rc: np.ndarray,
    weights: np.ndarray,
    clearance_cells: np.ndarray,
    min_clearance_cells: float,
    weight_tolerance: float = 0.0,
    max_shortcut_cells: int = 64,
) -> np.ndarray:
    """Indices into ``path_rc`` of the waypoints kept after greedy straight shortcuts (first and last always kept).

    From each kept waypoint the furthest later path cell (at most ``max_shortcut_cells``
    ahead) is joined directly when every sample of the straight line between the two cell
    centres (spaced at most half a cell) lies on a cell with ``clearance_cells >=
    min_clearance_cells`` and a weight at most ``weight_tolerance`` above the dearest cell of
    the path section it replaces (so a shortcut never cuts through unknown space the path
    avoided; pass the cost map's soft cost as tolerance so that it may). ``clearance_cells``
    runs from cell centres to obstacle cell squares (the cost map's); pass
    ``min_clearance_cells >= robot_radius_cells + sqrt(2)/2 + 1/4`` (the cost map's
    ``shortcut_clearance_cells`` is): every point of the line is then at least the robot's
    radius from every obstacle cell (half a cell diagonal between a sample and its cell
    centre, a quarter cell for the sample spacing).
    """
    path_rc = np.asarray(path_rc, dtype=np.int64)
    count = len(path_rc)
    if count <= 2:
        return np.arange(count)
    # The thresholds in the dtypes numpy would compare and add them in (a Python float takes the array's dtype).
    min_clearance = float(np.result_type(clearance_cells, min_clearance_cells).type(min_clearance_cells))
    tolerance = np.result_type(weights, weight_tolerance).type(weight_tolerance)
    kept = [0]
    anchor = 0
    while anchor < count - 1:
        last = min(anchor + max_shortcut_cells, count - 1)
        if last <= anchor + 1 or clearance_cells[path_rc[anchor, 0], path_rc[anchor, 1]] < min_clearance_cells:
            anchor += 1  # no shortcut can start on a cell without the shortcut clearance
        else:
            anchor = int(_furthest_shortcut(path_rc, anchor, last, weights, clearance_cells, min_clearance, tolerance))
        kept.append(anchor)
    return np.asarray(kept, dtype=np.int64)


def shortcut_cells(from_rc: tuple[int, int], to_rc: tuple[int, int]) -> np.ndarray:
    """(n, 2) int cells holding the samples :func:`smooth_path` checks on the straight line between two cell centres."""
    row0, col0 = (int(v) for v in from_rc)
    row1, col1 = (int(v) for v in to_rc)
    return _line_cells(row0, col0, row1, col1)


def path_length_cells(points_rc: np.ndarray) -> float:
    """Euclidean length of a polyline of (row, col) points, in cells."""
    points_rc = np.asarray(points_rc, dtype=float)
    if len(points_rc) < 2:
        return 0.0
    steps = np.diff(points_rc, axis=0)
    return float(np.hypot(steps[:, 0], steps[:, 1]).sum())


# ---------------------------------------------------------------------- helpers
@numba.njit(cache=True, nogil=True, inline="always")
def _sample_count(offset_r: float, offset_c: float) -> int:
    """Samples on the line from a cell centre to one ``(offset_r, offset_c)`` cells away: spaced at most half a cell, both ends included."""
    return int(np.ceil(np.hypot(offset_r, offset_c) / SHORTCUT_SAMPLE_SPACING_CELLS)) + 1


@numba.njit(cache=True, nogil=True, inline="always")
def _sample_cell(row0: int, col0: int, offset_r: float, offset_c: float, k: int, samples: int) -> tuple[int, int]:
    """The cell of sample ``k`` of ``samples`` on the line from the centre of (row0, col0) (points are >= 0.5, so truncation = floor)."""
    t = k / max(samples - 1, 1)
    return int(row0 + 0.5 + offset_r * t), int(col0 + 0.5 + offset_c * t)


@numba.njit(cache=True, nogil=True)
def _line_cells(row0: int, col0: int, row1: int, col1: int) -> np.ndarray:
    """(n, 2) int64 cells of the samples on the straight line between two cell centres (what :func:`smooth_path` checks)."""
    offset_r, offset_c = float(row1 - row0), float(col1 - col0)
    samples = _sample_count(offset_r, offset_c)
    cells = np.empty((samples, 2), dtype=np.int64)
    for k in range(samples):
        cells[k, 0], cells[k, 1] = _sample_cell(row0, col0, offset_r, offset_c, k, samples)
    return cells


@numba.njit(cache=True, nogil=True)
def _furthest_shortcut(path_rc, anchor, last, weights, clearance_cells, min_clearance, tolerance):
    """The furthest path index in [anchor + 2, last] joined to ``anchor`` by a straight line whose samples (those of
    :func:`_line_cells`) all keep ``min_clearance`` and cost at most ``tolerance`` above the dearest path cell
    replaced; ``anchor + 1`` when none is. Tries the furthest first and stops at the first line that passes."""
    dearest = np.empty(last - anchor + 1, dtype=weights.dtype)  # running maximum of the path's weights from the anchor
    dearest[0] = weights[path_rc[anchor, 0], path_rc[anchor, 1]]
    for k in range(1, last - anchor + 1):
        dearest[k] = max(dearest[k - 1], weights[path_rc[anchor + k, 0], path_rc[anchor + k, 1]])
    row0, col0 = path_rc[anchor, 0], path_rc[anchor, 1]
    for j in range(last, anchor + 1, -1):
        offset_r = float(path_rc[j, 0] - row0)
        offset_c = float(path_rc[j, 1] - col0)
        samples = _sample_count(offset_r, offset_c)
        limit = dearest[j - anchor] + tolerance
        passes = True
        for k in range(samples):
            r, c = _sample_cell(row0, col0, offset_r, offset_c, k, samples)
            if not (clearance_cells[r, c] >= min_clearance and weights[r, c] <= limit):
                passes = False
                break
        if passes:
            return j
    return anchor + 1


def _with_start_escape(
    weights: np.ndarray,
    start: tuple[int, int],
    escape_mask: np.ndarray | None,
    radius_cells: int,
    escape_weight: float,
) -> np.ndarray | None:
    """A copy of ``weights`` where the escape cells near the start cost ``escape_weight``; None when the start cannot escape."""
    if escape_mask is None:
        return None
    escape_mask = np.asarray(escape_mask, dtype=bool)
    if escape_mask.shape != weights.shape:
        raise MapContentError(f"escape_mask shape {escape_mask.shape} differs from weights shape {weights.shape}")
    if not escape_mask[start]:
        return None
    if not (math.isfinite(escape_weight) and escape_weight >= 1.0):
        raise MapContentError(f"escape_weight must be a finite number >= 1, got {escape_weight!r}")
    r, c = start
    height, width = weights.shape
    r0, r1 = max(r - radius_cells, 0), min(r + radius_cells + 1, height)
    c0, c1 = max(c - radius_cells, 0), min(c + radius_cells + 1, width)
    rows, cols = np.mgrid[r0:r1, c0:c1]
    near = (rows - r) ** 2 + (cols - c) ** 2 <= radius_cells**2
    relax = near & escape_mask[r0:r1, c0:c1] & np.isinf(weights[r0:r1, c0:c1])
    relaxed = weights.copy()
    relaxed[r0:r1, c0:c1][relax] = np.float32(escape_weight)
    return relaxed


def _check_weights(weights: np.ndarray) -> np.ndarray:
    weights = np.asarray(weights)
    if weights.ndim != 2 or weights.dtype != np.float32 or weights.size == 0:
        raise MapContentError(f"A* weights must be a non-empty 2-D float32 array, got {weights.dtype} {weights.shape}")
    if np.isnan(weights).any() or weights.min() < 1.0:
        raise MapContentError("A* weights must be >= 1 (np.inf = impassable) and never NaN")
    return weights


def _check_cell(name: str, cell: tuple[int, int], shape: tuple[int, ...]) -> tuple[int, int]:
    try:
        row, col = (int(v) for v in cell)
    except (TypeError, ValueError):
        raise ActionError(f"{name} must be a (row, col) cell, got {cell!r}") from None
    if not (0 <= row < shape[0] and 0 <= col < shape[1]):
        raise ActionError(f"{name} {(row, col)} lies off the {shape[0]} x {shape[1]} grid")
    return (row, col)
