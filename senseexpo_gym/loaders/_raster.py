"""Sub-cell-accurate drawing of polygons and thick segments onto a uint8 grid with OpenCV.

Every function takes geometry in *continuous cell coordinates* ``(col, row)`` as floats,
the convention of :mod:`senseexpo_gym.core.grid` (cell ``(r, c)`` spans ``[r, r + 1) x
[c, c + 1)``), and converts it to OpenCV's fixed-point pixel coordinates, whose integer
points are pixel *centres*. A cell is painted when its centre lies inside the shape.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from senseexpo_gym.errors import ConfigError

_SHIFT_BITS = 4  # OpenCV fixed-point fraction bits: 1/16 cell precision
_SCALE = 1 << _SHIFT_BITS


def require_positive_m(value: float, field: str, where: object) -> float:
    """``value`` as a float after checking it is a finite positive length (ConfigError naming ``field`` otherwise)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if isinstance(value, bool) or not (math.isfinite(number) and number > 0):
        raise ConfigError(f"{where}: {field} must be a positive number of metres, got {value!r}")
    return number


def _to_fixed_point(points_cells: np.ndarray) -> np.ndarray:
    """(..., 2) continuous (col, row) cell coordinates to OpenCV int32 fixed-point pixel coordinates."""
    return np.round((np.asarray(points_cells, dtype=np.float64) - 0.5) * _SCALE).astype(np.int32)


def fill_polygon(canvas: np.ndarray, vertices_cells: np.ndarray, value: int) -> None:
    """Paint the cells whose centres lie inside one polygon (``(N, 2)`` vertices, implicitly closed)."""
    vertices = _to_fixed_point(vertices_cells).reshape(-1, 1, 2)
    cv2.fillPoly(canvas, [vertices], int(value), lineType=cv2.LINE_8, shift=_SHIFT_BITS)


def fill_convex_polygon(canvas: np.ndarray, vertices_cells: np.ndarray, value: int) -> None:
    """Paint one convex polygon (faster than :func:`fill_polygon`; the vertices must be in hull order)."""
    vertices = _to_fixed_point(vertices_cells).reshape(-1, 2)
    cv2.fillConvexPoly(canvas, vertices, int(value), lineType=cv2.LINE_8, shift=_SHIFT_BITS)


def fill_convex_polygons(canvas: np.ndarray, polygons_cells: np.ndarray, value: int) -> None:
    """Paint (N, K, 2) convex polygons of K vertices each, e.g. from :func:`segment_rectangles`."""
    color = int(value)
    for vertices in _to_fixed_point(polygons_cells):
        cv2.fillConvexPoly(canvas, vertices, color, lineType=cv2.LINE_8, shift=_SHIFT_BITS)


def segment_rectangles(segments_cells: np.ndarray, thickness_cells: float | np.ndarray, cap_cells: float) -> np.ndarray:
    """The (N, 4, 2) corners of the rectangles of the given thickness around (N, 4) segments.

    Each rectangle is centred on its segment ``(col1, row1, col2, row2)`` and extends
    ``cap_cells`` beyond both ends (a square cap of ``thickness / 2`` closes wall corners).
    ``thickness_cells`` is one value or one per segment. A zero-length segment becomes an
    axis-aligned rectangle.
    """
    seg = np.asarray(segments_cells, dtype=np.float64).reshape(-1, 4)
    p1, p2 = seg[:, :2], seg[:, 2:]
    direction = p2 - p1
    length = np.hypot(direction[:, 0], direction[:, 1])
    degenerate = length < 1e-12
    direction[degenerate] = (1.0, 0.0)
    length[degenerate] = 1.0
    along = direction / length[:, None]
    half_thickness = np.broadcast_to(np.asarray(thickness_cells, dtype=np.float64), length.shape)[:, None] / 2.0
    across = np.stack([-along[:, 1], along[:, 0]], axis=1) * half_thickness
    start = p1 - along * cap_cells
    end = p2 + along * cap_cells
    return np.stack([start - across, end - across, end + across, start + across], axis=1)


def draw_thick_segments(canvas: np.ndarray, segments_cells: np.ndarray, thickness_cells: float, value: int) -> None:
    """Draw (N, 4) segments as walls of the given thickness in cells, with square caps.

    The exact rectangle is painted, then a one-cell 8-connected centre line on top, so a
    wall thinner than a cell still blocks every 4-connected path across it.
    """
    seg = np.asarray(segments_cells, dtype=np.float64).reshape(-1, 4)
    if len(seg) == 0:
        return
    fill_convex_polygons(canvas, segment_rectangles(seg, thickness_cells, thickness_cells / 2.0), value)
    color = int(value)
    for x1, y1, x2, y2 in _to_fixed_point(seg.reshape(-1, 2, 2)).reshape(-1, 4).tolist():
        cv2.line(canvas, (x1, y1), (x2, y2), color, thickness=1, lineType=cv2.LINE_8, shift=_SHIFT_BITS)
