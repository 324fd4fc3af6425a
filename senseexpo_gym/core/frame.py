"""Where a grid lies in the world: the one place every world <-> cell <-> normalised-goal conversion is written.

A :class:`GridFrame` is a value (shape, resolution, origin) shared by the ground-truth grid,
the belief, the lidar, the planner view and the datasets, so they cannot disagree on a
conversion. Conventions (see :mod:`senseexpo_gym.core.grid`):

* cells: ``(row, col)``, row 0 at the *top* of the map (largest y); continuous cell
  coordinates are floats, cell ``(r, c)`` spans ``[r, r + 1) x [c, c + 1)``, its centre is
  ``(r + 0.5, c + 0.5)``;
* world: metres, x east, y north; ``origin_m`` is the world (x, y) of the lower-left corner;
* normalised goal: ``[-1, 1]^2`` spans the map's extent, ``(-1, -1)`` is the lower-left
  corner and ``(1, 1)`` the upper-right one (the env's ``goal_normalised`` action and the
  pose in the observation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from senseexpo_gym.errors import MapContentError

#: A normalised goal of exactly +-1 lies on the map's outer edge, which belongs to no cell
#: (cells are half-open): it is kept this many cells inside the corner cells.
EDGE_INSET_CELLS = 1e-6


@dataclass(frozen=True)
class GridFrame:
    """Shape (cells), resolution (metres per cell) and origin (world metres of the lower-left corner) of a grid."""

    shape: tuple[int, int]
    resolution_m: float
    origin_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        try:
            height, width = (int(s) for s in self.shape)
            origin = (float(self.origin_m[0]), float(self.origin_m[1]))
            resolution = float(self.resolution_m)
        except (TypeError, ValueError, IndexError):
            raise MapContentError(f"a grid frame needs shape (height, width), resolution_m and origin_m (x, y); got "
                                  f"{self.shape!r}, {self.resolution_m!r}, {self.origin_m!r}") from None
        if height < 1 or width < 1:
            raise MapContentError(f"grid frame shape must be positive, got {self.shape!r}")
        if not (math.isfinite(resolution) and resolution > 0):
            raise MapContentError(f"grid frame resolution_m must be a positive number, got {self.resolution_m!r}")
        if not all(math.isfinite(v) for v in origin):
            raise MapContentError(f"grid frame origin_m must be finite, got {self.origin_m!r}")
        object.__setattr__(self, "shape", (height, width))
        object.__setattr__(self, "resolution_m", resolution)
        object.__setattr__(self, "origin_m", origin)

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the grid in metres."""
        return (self.shape[1] * self.resolution_m, self.shape[0] * self.resolution_m)

    # ------------------------------------------------------------------ world <-> cell
    def world_to_cell(self, x_m: float | np.ndarray, y_m: float | np.ndarray) -> tuple:
        """World metres to continuous cell coordinates (row, col), floats (arrays for array input)."""
        if isinstance(x_m, (float, int)) and isinstance(y_m, (float, int)):  # scalars: the same float64 arithmetic, no arrays
            return (self.shape[0] - (float(y_m) - self.origin_m[1]) / self.resolution_m,
                    (float(x_m) - self.origin_m[0]) / self.resolution_m)
        col = (np.asarray(x_m, dtype=float) - self.origin_m[0]) / self.resolution_m
        row = self.shape[0] - (np.asarray(y_m, dtype=float) - self.origin_m[1]) / self.resolution_m
        if np.ndim(col) == 0:
            return float(row), float(col)
        return row, col

    def cell_to_world(self, row: float | np.ndarray, col: float | np.ndarray) -> tuple:
        """Continuous cell coordinates to world metres; pass ``r + 0.5`` for the centre of cell ``r``."""
        if isinstance(row, (float, int)) and isinstance(col, (float, int)):  # scalars: the same float64 arithmetic, no arrays
            return (self.origin_m[0] + float(col) * self.resolution_m,
                    self.origin_m[1] + (self.shape[0] - float(row)) * self.resolution_m)
        x = self.origin_m[0] + np.asarray(col, dtype=float) * self.resolution_m
        y = self.origin_m[1] + (self.shape[0] - np.asarray(row, dtype=float)) * self.resolution_m
        if np.ndim(x) == 0:
            return float(x), float(y)
        return x, y

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """Integer (row, col) of the cell containing a world point (may lie off the grid)."""
        row, col = self.world_to_cell(x_m, y_m)
        return int(math.floor(row)), int(math.floor(col))

    def cell_centre_m(self, row: float, col: float) -> tuple[float, float]:
        """World (x, y) in metres of the centre of cell (row, col)."""
        return self.cell_to_world(row + 0.5, col + 0.5)

    def contains_cell(self, row: int, col: int) -> bool:
        """True when cell (row, col) lies on the grid."""
        return 0 <= row < self.shape[0] and 0 <= col < self.shape[1]

    # ------------------------------------------------------------------ world <-> normalised
    def normalised_from_world(self, x_m: float, y_m: float) -> np.ndarray:
        """float32 (2,) in [-1, 1] of a world point (clipped to the map's extent): the ``goal_normalised`` action."""
        width_m, height_m = self.size_m
        nx = 2.0 * (x_m - self.origin_m[0]) / width_m - 1.0
        ny = 2.0 * (y_m - self.origin_m[1]) / height_m - 1.0
        # clamped before the float32 cast: the same values as clipping after it (rounding is monotone, +-1 exact)
        return np.array([min(max(nx, -1.0), 1.0), min(max(ny, -1.0), 1.0)], dtype=np.float32)

    def normalised_from_cell(self, row: float, col: float) -> np.ndarray:
        """:meth:`normalised_from_world` of the centre of cell (row, col)."""
        return self.normalised_from_world(*self.cell_centre_m(row, col))

    def world_from_normalised(self, normalised: np.ndarray) -> tuple[float, float]:
        """Inverse of :meth:`normalised_from_world`; +-1 lands just inside the corner cells (:data:`EDGE_INSET_CELLS`)."""
        height, width = self.shape
        x_cells = min(max((float(normalised[0]) + 1.0) * 0.5 * width, EDGE_INSET_CELLS), width - EDGE_INSET_CELLS)
        y_cells = min(max((float(normalised[1]) + 1.0) * 0.5 * height, EDGE_INSET_CELLS), height - EDGE_INSET_CELLS)
        return self.origin_m[0] + x_cells * self.resolution_m, self.origin_m[1] + y_cells * self.resolution_m
