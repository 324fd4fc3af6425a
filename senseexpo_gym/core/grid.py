"""The one occupancy-grid type every loader returns and every component reads.

Conventions (used everywhere in the library, documented once here):

* ``cells[row, col]`` holds one of three codes: :data:`FREE` (0), :data:`UNKNOWN` (1),
  :data:`OCCUPIED` (2). The codes are ordered by priority, so a max-pool is
  "occupancy wins, then unknown": downsampling never opens a wall.
* Image convention: row 0 is the *top* of the map (largest y), exactly as a PNG/PGM
  is stored. ``origin_m`` is the world position (x, y) in metres of the map's
  lower-left corner, as in ROS ``map_server``.
* World frame: x to the right (east), y up (north), heading in radians
  counter-clockwise from +x.
* Continuous cell coordinates ``(row, col)`` are floats: the cell ``(r, c)`` spans
  ``[r, r + 1) x [c, c + 1)``; its centre is ``(r + 0.5, c + 0.5)``.
* Where a grid lies in the world is its :class:`~senseexpo_gym.core.frame.GridFrame`
  (``grid.frame``), the one place every world / cell / normalised-goal conversion is written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Iterable, NamedTuple, Sequence

import cv2
import numpy as np

from senseexpo_gym.core.frame import GridFrame
from senseexpo_gym.errors import MapContentError, StartPoseError

FREE = np.uint8(0)
UNKNOWN = np.uint8(1)
OCCUPIED = np.uint8(2)

DEFAULT_RESOLUTION_M = 0.1


class Pose(NamedTuple):
    """A planar pose in world metres and radians."""

    x_m: float
    y_m: float
    heading_rad: float = 0.0


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A ground-truth (or belief) occupancy grid with its metadata.

    Attributes:
        cells: (H, W) uint8 array of FREE / UNKNOWN / OCCUPIED codes, row 0 at the top.
        resolution_m: edge length of one cell in metres.
        origin_m: world (x, y) in metres of the lower-left corner of the grid.
        name: short identifier, e.g. the KTH floor id or a file stem.
        source: which loader or generator made it, e.g. ``"kth-grid"``, ``"procedural"``.
        coverage: (H, W) bool mask of the free cells that count for exploration coverage.
        start_poses: published start poses (world frame), possibly empty.
    """

    cells: np.ndarray
    resolution_m: float
    origin_m: tuple[float, float] = (0.0, 0.0)
    name: str = "unnamed"
    source: str = "array"
    coverage: np.ndarray | None = None
    start_poses: tuple[Pose, ...] = field(default_factory=tuple)
    frame: GridFrame = field(init=False, repr=False)

    def __post_init__(self) -> None:
        cells = np.asarray(self.cells)
        where = f"map {self.name!r} ({self.source})"
        if cells.ndim != 2 or cells.shape[0] < 1 or cells.shape[1] < 1:
            raise MapContentError(f"{where}: cells must be a non-empty 2-D array, got shape {cells.shape}")
        if cells.dtype != np.uint8:
            raise MapContentError(f"{where}: cells must be uint8 codes, got dtype {cells.dtype}")
        if cells.max() > OCCUPIED:
            raise MapContentError(f"{where}: cells hold code {int(cells.max())}; valid codes are 0 free, 1 unknown, 2 occupied")
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise MapContentError(f"{where}: resolution_m must be a positive number, got {self.resolution_m!r}")
        if not np.any(cells == FREE):
            raise MapContentError(f"{where}: the map has no free cell")
        coverage = self.coverage
        if coverage is None:
            coverage = cells == FREE
        coverage = np.asarray(coverage, dtype=bool)
        if coverage.shape != cells.shape:
            raise MapContentError(f"{where}: coverage mask shape {coverage.shape} differs from cells shape {cells.shape}")
        coverage = coverage & (cells == FREE)
        if not coverage.any():
            raise MapContentError(f"{where}: the coverage region is empty")
        cells = np.ascontiguousarray(cells)
        cells.setflags(write=False)
        coverage = np.ascontiguousarray(coverage)
        coverage.setflags(write=False)
        object.__setattr__(self, "cells", cells)
        object.__setattr__(self, "coverage", coverage)
        object.__setattr__(self, "resolution_m", float(self.resolution_m))
        object.__setattr__(self, "origin_m", (float(self.origin_m[0]), float(self.origin_m[1])))
        object.__setattr__(self, "start_poses", tuple(Pose(*map(float, p)) for p in self.start_poses))
        object.__setattr__(self, "frame", GridFrame(cells.shape, self.resolution_m, self.origin_m))

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) in cells."""
        return self.cells.shape  # type: ignore[return-value]

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the map in metres."""
        return self.frame.size_m

    @property
    def free_mask(self) -> np.ndarray:
        return self.cells == FREE

    @property
    def occupied_mask(self) -> np.ndarray:
        return self.cells == OCCUPIED

    @property
    def unknown_mask(self) -> np.ndarray:
        return self.cells == UNKNOWN

    @property
    def coverage_area_m2(self) -> float:
        """Area of the coverage region in square metres."""
        return float(self.coverage.sum()) * self.resolution_m**2

    def world_to_cell(self, x_m: float | np.ndarray, y_m: float | np.ndarray) -> tuple:
        """World metres to continuous cell coordinates (row, col): :meth:`GridFrame.world_to_cell`."""
        return self.frame.world_to_cell(x_m, y_m)

    def cell_to_world(self, row: float | np.ndarray, col: float | np.ndarray) -> tuple:
        """Continuous cell coordinates to world metres: :meth:`GridFrame.cell_to_world`."""
        return self.frame.cell_to_world(row, col)

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """Integer (row, col) of the cell containing a world point: :meth:`GridFrame.cell_of`."""
        return self.frame.cell_of(x_m, y_m)

    def contains_cell(self, row: int, col: int) -> bool:
        """True when cell (row, col) lies on the map."""
        return self.frame.contains_cell(row, col)

    def is_free_at(self, x_m: float, y_m: float) -> bool:
        """True when the world point lies on a free cell of the map."""
        r, c = self.cell_of(x_m, y_m)
        return self.contains_cell(r, c) and self.cells[r, c] == FREE

    # ------------------------------------------------------------------ derived maps
    def with_updates(self, **changes) -> "OccupancyGrid":
        """A copy with some fields replaced (validation runs again)."""
        return replace(self, **changes)

    def resampled(self, resolution_m: float = DEFAULT_RESOLUTION_M) -> "OccupancyGrid":
        """The same map at another resolution, origin kept.

        Downsampling takes, for every output cell, the highest-priority code among all
        input cells it overlaps (occupied > unknown > free), so walls never open up;
        upsampling is nearest-neighbour. The coverage region keeps the output cells that
        are free and overlap the input region.
        """
        if not (math.isfinite(resolution_m) and resolution_m > 0):
            raise MapContentError(f"map {self.name!r}: target resolution_m must be positive, got {resolution_m!r}")
        ratio = resolution_m / self.resolution_m
        if abs(ratio - 1.0) < 1e-9:
            return self
        cells = _resample_priority(self.cells, ratio, fill=int(UNKNOWN))
        coverage = _resample_priority(self.coverage.view(np.uint8), ratio, fill=0).astype(bool)
        return replace(self, cells=cells, coverage=coverage & (cells == FREE), resolution_m=resolution_m)

    def validate_pose(self, pose: Pose | Sequence[float], clearance_m: float = 0.0) -> Pose:
        """Return ``pose`` as a :class:`Pose` after checking it lies on a free cell with the given clearance."""
        pose = Pose(*map(float, pose))
        r, c = self.cell_of(pose.x_m, pose.y_m)
        where = f"map {self.name!r}: start pose ({pose.x_m:.3f} m, {pose.y_m:.3f} m)"
        if not self.contains_cell(r, c):
            raise StartPoseError(f"{where} lies off the map (cell {r}, {c}; map is {self.shape[0]} x {self.shape[1]} cells)")
        if self.cells[r, c] != FREE:
            kind = "a wall" if self.cells[r, c] == OCCUPIED else "unknown space"
            raise StartPoseError(f"{where} lies inside {kind} (cell {r}, {c})")
        if clearance_m > 0:
            clear = clearance_cells_map(self.cells)[r, c] * self.resolution_m
            if clear < clearance_m:
                raise StartPoseError(f"{where} has {clear:.2f} m clearance, needs {clearance_m:.2f} m")
        return pose


# ---------------------------------------------------------------------- helpers
def clearance_cells_map(cells: np.ndarray) -> np.ndarray:
    """Distance in cells from each cell centre to the nearest non-free cell (0 on non-free cells)."""
    free = (np.asarray(cells) == FREE).astype(np.uint8)
    return cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def components_containing(mask: np.ndarray, seeds_rc: Iterable[tuple[int, int]]) -> np.ndarray:
    """Union of the 4-connected components of ``mask`` that contain any seed cell.

    With no seed inside the mask, returns the largest component (an empty mask when
    ``mask`` is empty). 4-connectivity makes a one-cell diagonal wall a closed wall.
    """
    mask = np.asarray(mask, dtype=bool)
    count, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=4)
    if count <= 1:
        return np.zeros_like(mask)
    h, w = mask.shape
    keep = {int(labels[r, c]) for r, c in seeds_rc if 0 <= r < h and 0 <= c < w and labels[r, c] > 0}
    if not keep:
        sizes = np.bincount(labels.ravel(), minlength=count)
        sizes[0] = 0
        keep = {int(np.argmax(sizes))}
    keep_label = np.zeros(count, dtype=bool)
    keep_label[list(keep)] = True
    return keep_label[labels]


def _resample_axis(a: np.ndarray, ratio: float, fill: int, axis: int) -> np.ndarray:
    """Resample one axis, counting indices from the end for axis 0 (the map's bottom edge is fixed)."""
    n = a.shape[axis]
    n_out = max(1, int(math.ceil(n / ratio - 1e-9)))
    if axis == 0:
        a = a[::-1]
    if ratio < 1.0:  # upsampling: nearest neighbour on cell centres
        idx = np.minimum(((np.arange(n_out) + 0.5) * ratio).astype(np.int64), n - 1)
        out = np.take(a, idx, axis=axis)
    else:  # downsampling: max over every overlapped input cell
        eps = 1e-9
        lo = np.floor(np.arange(n_out) * ratio + eps).astype(np.int64)
        hi = np.ceil((np.arange(n_out) + 1) * ratio - eps).astype(np.int64)  # exclusive
        pad = int(hi[-1]) - n
        if pad > 0:
            pad_width = [(0, 0), (0, 0)]
            pad_width[axis] = (0, pad)
            a = np.pad(a, pad_width, constant_values=fill)
        out = np.maximum.reduceat(a, lo, axis=axis)
        out = np.maximum(out, np.take(a, hi - 1, axis=axis))
    if axis == 0:
        out = out[::-1]
    return np.ascontiguousarray(out)


def _resample_priority(a: np.ndarray, ratio: float, fill: int) -> np.ndarray:
    a = np.asarray(a, dtype=np.uint8)
    return _resample_axis(_resample_axis(a, ratio, fill, axis=0), ratio, fill, axis=1)


class CellWindow(NamedTuple):
    """A half-open rectangle of map cells ``rows [r0, r1) x cols [c0, c1)``; empty when r0 >= r1 or c0 >= c1."""

    r0: int
    r1: int
    c0: int
    c1: int

    @property
    def slices(self) -> tuple[slice, slice]:
        """``(rows, cols)`` slices for indexing a map with this window."""
        return slice(self.r0, self.r1), slice(self.c0, self.c1)

    @property
    def is_empty(self) -> bool:
        return self.r0 >= self.r1 or self.c0 >= self.c1


EMPTY_WINDOW = CellWindow(0, 0, 0, 0)
