"""The A* weight map of the robot's belief, inflated by the robot's radius and updated incrementally.

From an observed belief map (uint8 codes FREE / UNKNOWN / OCCUPIED, see ``core/grid.py``)
it keeps two float32 arrays of the map's shape:

* ``clearance_cells``: Euclidean distance from each cell centre to the nearest observed
  OCCUPIED cell centre (the outside of the map counts as occupied), capped at
  ``clearance_cap_cells``; computed with OpenCV's exact distance transform.
* ``weights``: the A* cost of entering each cell (pyastar2d convention: >= 1, ``np.inf`` =
  impassable). A cell is impassable when its clearance is below ``inflation_cells`` =
  ``robot_radius / resolution + sqrt(2) / 2``: then a disk of the robot's radius centred on
  the cell could overlap the nearest obstacle cell (half a cell diagonal is the furthest a
  cell square reaches from its centre), so a robot on a passable cell centre never touches
  an observed obstacle. Unknown cells cost ``1 + unknown_cost``; a soft cost
  ``soft_cost * (1 - (clearance - inflation) / soft_range)`` is added within
  ``soft_range_m`` of the inflated zone.

``shortcut_clearance_cells`` (``inflation_cells + 1``) is the clearance a straight
shortcut of ``path_planner.smooth_path`` needs on every cell it crosses, so that the whole
segment keeps the robot's radius from observed obstacles.

:meth:`InflatedCostMap.update` recomputes only the changed window expanded by the cap, and
gives bit-for-bit the result of :meth:`InflatedCostMap.full_update`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from senseexpo_gym.core.grid import OCCUPIED, UNKNOWN, CellWindow
from senseexpo_gym.errors import ConfigError, MapContentError

SHORTCUT_EXTRA_CLEARANCE_CELLS = 1.0
"""Clearance above ``inflation_cells`` that a straight shortcut needs on every sampled cell.

``path_planner.smooth_path`` needs ``robot_radius_cells + sqrt(2) + 1/4`` =
``inflation_cells + sqrt(2)/2 + 1/4`` (about ``inflation_cells + 0.957``); 1.0 covers it.
"""

"""A half-open cell window ``(row_start, row_stop, col_start, col_stop)``, like ``cells[r0:r1, c0:c1]``."""


class InflatedCostMap:
    """A* weights for the robot on its belief map: inflated obstacles impassable, unknown cells dearer."""

    def __init__(
        self,
        shape: tuple[int, int],
        resolution_m: float,
        robot_radius_m: float,
        unknown_cost: float = 1.0,
        soft_cost: float = 0.0,
        soft_range_m: float = 0.3,
    ) -> None:
        try:
            height, width = (int(n) for n in shape)
        except (TypeError, ValueError):
            raise ConfigError(f"InflatedCostMap.shape must be (height, width) in cells, got {shape!r}") from None
        if height < 1 or width < 1:
            raise ConfigError(f"InflatedCostMap.shape must be positive, got {shape!r}")
        _check_number("resolution_m", resolution_m, positive=True)
        _check_number("robot_radius_m", robot_radius_m, positive=True)
        _check_number("unknown_cost", unknown_cost)
        _check_number("soft_cost", soft_cost)
        _check_number("soft_range_m", soft_range_m, positive=soft_cost > 0)
        self.shape = (height, width)
        self.resolution_m = float(resolution_m)
        self.robot_radius_m = float(robot_radius_m)
        self.unknown_cost = float(unknown_cost)
        self.soft_cost = float(soft_cost)
        self.soft_range_m = float(soft_range_m)
        self.robot_radius_cells = self.robot_radius_m / self.resolution_m
        self.inflation_cells = self.robot_radius_cells + math.sqrt(2.0) / 2.0
        soft_range_cells = self.soft_range_m / self.resolution_m if self.soft_cost > 0 else 0.0
        self.shortcut_clearance_cells = self.inflation_cells + SHORTCUT_EXTRA_CLEARANCE_CELLS
        self.clearance_cap_cells = self.inflation_cells + max(SHORTCUT_EXTRA_CLEARANCE_CELLS, soft_range_cells)
        self._margin_cells = int(math.ceil(self.clearance_cap_cells))
        self.clearance_cells = np.zeros(self.shape, dtype=np.float32)
        self.weights = np.full(self.shape, np.inf, dtype=np.float32)

    # ------------------------------------------------------------------ updates
    def full_update(self, observed: np.ndarray) -> None:
        """Recompute every cell from the belief map (the baseline the incremental update must equal)."""
        observed = self._check_observed(observed)
        whole_map = CellWindow(0, self.shape[0], 0, self.shape[1])
        self._recompute(observed, whole_map, whole_map)

    def update(self, observed: np.ndarray, window: CellWindow | None) -> CellWindow | None:
        """Recompute the cells a change inside ``window`` can affect; returns that (clipped) region, or None when empty."""
        observed = self._check_observed(observed)
        if window is None:
            return None
        r0, r1, c0, c1 = self._clip(window, 0)
        if r0 >= r1 or c0 >= c1:
            return None
        changed = CellWindow(r0, r1, c0, c1)
        out = self._clip(changed, self._margin_cells)
        read = self._clip(changed, 2 * self._margin_cells)
        self._recompute(observed, out, read)
        return out

    def _recompute(self, observed: np.ndarray, out: CellWindow, read: CellWindow) -> None:
        """Distance transform on ``read`` (padded with occupied cells where it touches the map border), weights on ``out``."""
        height, width = self.shape
        free = (observed[read[0] : read[1], read[2] : read[3]] != OCCUPIED).astype(np.uint8)
        pad = (int(read[0] == 0), int(read[1] == height), int(read[2] == 0), int(read[3] == width))
        free = np.pad(free, ((pad[0], pad[1]), (pad[2], pad[3])), constant_values=0)
        distance = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        rows = slice(out[0] - read[0] + pad[0], out[1] - read[0] + pad[0])
        cols = slice(out[2] - read[2] + pad[2], out[3] - read[2] + pad[2])
        clearance = np.minimum(distance[rows, cols], np.float32(self.clearance_cap_cells))
        self.clearance_cells[out[0] : out[1], out[2] : out[3]] = clearance
        unknown = observed[out[0] : out[1], out[2] : out[3]] == UNKNOWN
        self.weights[out[0] : out[1], out[2] : out[3]] = self._weights_from(clearance, unknown)

    def _weights_from(self, clearance: np.ndarray, unknown: np.ndarray) -> np.ndarray:
        weights = np.where(unknown, np.float32(1.0 + self.unknown_cost), np.float32(1.0))
        if self.soft_cost > 0:
            closeness = 1.0 - (clearance - np.float32(self.inflation_cells)) / np.float32(self.soft_range_m / self.resolution_m)
            weights = weights + np.float32(self.soft_cost) * np.clip(closeness, 0.0, 1.0)
        weights[clearance < np.float32(self.inflation_cells)] = np.inf
        return weights.astype(np.float32, copy=False)

    # ------------------------------------------------------------------ queries
    def passable(self, row: int, col: int) -> bool:
        """True when the robot may stand on cell (row, col) by this map (finite weight, on the map)."""
        return 0 <= row < self.shape[0] and 0 <= col < self.shape[1] and bool(np.isfinite(self.weights[row, col]))

    def escape_mask(self) -> np.ndarray:
        """Cells that are impassable only because of the inflation margin (the robot's centre can physically be there).

        A robot that starts (or was pushed) inside the inflated zone may plan its way out
        through these cells; see ``path_planner.plan_path(escape_mask=...)``.
        """
        return np.isinf(self.weights) & (self.clearance_cells >= np.float32(self.robot_radius_cells))

    # ------------------------------------------------------------------ helpers
    def _check_observed(self, observed: np.ndarray) -> np.ndarray:
        observed = np.asarray(observed)
        if observed.shape != self.shape or observed.dtype != np.uint8:
            raise MapContentError(
                f"observed belief map must be a uint8 array of shape {self.shape}, got {observed.dtype} {observed.shape}"
            )
        return observed

    def _clip(self, window: CellWindow, margin: int) -> CellWindow:
        try:
            r0, r1, c0, c1 = (int(v) for v in window)
        except (TypeError, ValueError):
            raise MapContentError(f"a changed window must be (row_start, row_stop, col_start, col_stop), got {window!r}") from None
        height, width = self.shape
        return CellWindow(max(r0 - margin, 0), min(r1 + margin, height), max(c0 - margin, 0), min(c1 + margin, width))


def _check_number(name: str, value: float, positive: bool = False) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a finite number >= 0 (> 0 when ``positive``)."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)
    ok = ok and (value > 0 if positive else value >= 0)
    if not ok:
        bound = "> 0" if positive else ">= 0"
        raise ConfigError(f"InflatedCostMap.{name} must be a finite number {bound}, got {value!r}")
