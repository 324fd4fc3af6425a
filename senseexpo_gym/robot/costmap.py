"""The A* weight map of the robot's belief, inflated by exactly the robot's radius and updated incrementally.

From an observed belief map (uint8 codes FREE / UNKNOWN / OCCUPIED, see ``core/grid.py``)
it keeps two float32 arrays of the map's shape:

* ``clearance_cells``: the exact Euclidean distance from each cell *centre* to the nearest
  observed OCCUPIED cell *square* (the outside of the map counts as occupied, so a border
  cell's centre is half a cell from it), capped at ``clearance_cap_cells``. On the cell
  lattice the offset to a square is ``f(dr), f(dc)`` with ``f(0) = 0`` and ``f(k) = |k| - 1/2``,
  so the squared distance is separable: two passes of a min-plus filter over the
  ``search_cells`` nearest rows and columns compute it exactly (every term is a multiple of
  1/4, exact in float32), and obstacles farther away cannot come within the cap.
* ``weights``: the A* cost of entering each cell (pyastar2d convention: >= 1, ``np.inf`` =
  impassable). A cell is impassable when its clearance is below ``inflation_cells`` =
  ``(robot_radius + CONTACT_MARGIN_M) / resolution``: a disk of the robot's radius centred on
  a passable cell centre never overlaps an observed obstacle square, and nothing more is
  taken away, so the disk passes every opening its cell centres fit through. With a radius
  of a whole number ``n`` of cells a straight doorway of ``2n + 1`` free cells is passable
  and one of ``2n`` is not (no cell centre lies more than ``n`` cells from both jambs).
  ``CONTACT_MARGIN_M`` (0.1 mm) keeps a robot that drives to a cell centre off the exact
  contact distance, where the body's sweeps (``SKIN_M``) would stop it. Unknown cells cost
  ``1 + unknown_cost``; a soft cost ``soft_cost * (1 - (clearance - inflation) / soft_range)``
  is added within ``soft_range_m`` of the inflated zone.

(Earlier versions ran the clearance from cell centre to obstacle cell *centre* with an
inflation of ``radius / resolution + sqrt(2) / 2``; for a radius of a whole number of cells
that marks exactly the same cells impassable, for other radii it shut doorways up to two
cells wider than the robot. ``benchmarks/reachability.py`` compares the two.)

``shortcut_clearance_cells`` (``inflation_cells + 1``) is the clearance a straight
shortcut of ``path_planner.smooth_path`` needs on every cell it crosses, so that the whole
segment keeps the robot's radius from observed obstacles.

:meth:`InflatedCostMap.update` recomputes only the changed window expanded by the search
reach, and gives bit-for-bit the result of :meth:`InflatedCostMap.full_update`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from senseexpo_gym.core.grid import OCCUPIED, UNKNOWN, CellWindow
from senseexpo_gym.errors import ConfigError, MapContentError

SHORTCUT_EXTRA_CLEARANCE_CELLS = 1.0
"""Clearance above ``inflation_cells`` that a straight shortcut needs on every sampled cell.

``path_planner.smooth_path`` needs ``robot_radius_cells + sqrt(2)/2 + 1/4`` (about
``inflation_cells + 0.957``) of centre-to-square clearance; 1.0 covers it.
"""

CONTACT_MARGIN_M = 1e-4
"""Clearance beyond the robot's radius that a passable cell centre needs (0.1 mm).

Far above the body's sweep skin (``body.SKIN_M``, 1 um) and float32 rounding, far below any
distance between cell centres: a cell centre at exactly the radius from a wall (the disk
touching it) is not a place the body can drive to, so it is impassable.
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
        self.inflation_cells = (self.robot_radius_m + CONTACT_MARGIN_M) / self.resolution_m
        soft_range_cells = self.soft_range_m / self.resolution_m if self.soft_cost > 0 else 0.0
        self.shortcut_clearance_cells = self.inflation_cells + SHORTCUT_EXTRA_CLEARANCE_CELLS
        self.clearance_cap_cells = self.inflation_cells + max(SHORTCUT_EXTRA_CLEARANCE_CELLS, soft_range_cells)
        # a square more than k rows (or columns) away is at least k + 1/2 >= the cap from a centre
        self.search_cells = max(1, int(math.ceil(self.clearance_cap_cells - 0.5)))
        self._margin_cells = self.search_cells
        reach = np.arange(self.search_cells + 1, dtype=np.float32)
        self._square_offsets_sq = np.where(reach > 0, (reach - np.float32(0.5)) ** 2, np.float32(0.0)).astype(np.float32)
        self.clearance_cells = np.zeros(self.shape, dtype=np.float32)
        self.weights = np.full(self.shape, np.inf, dtype=np.float32)

    # ------------------------------------------------------------------ updates
    def full_update(self, observed: np.ndarray) -> None:
        """Recompute every cell from the belief map (the baseline the incremental update must equal)."""
        observed = self._check_observed(observed)
        self._recompute(observed, CellWindow(0, self.shape[0], 0, self.shape[1]))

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
        self._recompute(observed, out)
        return out

    def _recompute(self, observed: np.ndarray, out: CellWindow) -> None:
        """Clearances and weights on ``out`` from the obstacles within ``search_cells`` of it (the outside of the map occupied).

        Each cell's value depends only on the cells within ``search_cells`` rows and columns,
        read the same way whatever the window: an update equals the full recompute bit for bit.
        """
        k = self.search_cells
        height, width = self.shape
        # the read window grown to out +- k everywhere, outside the map counted occupied
        r0, r1, c0, c1 = out[0] - k, out[1] + k, out[2] - k, out[3] + k
        occupied = np.ones((r1 - r0, c1 - c0), dtype=bool)
        sr0, sr1, sc0, sc1 = max(r0, 0), min(r1, height), max(c0, 0), min(c1, width)
        occupied[sr0 - r0 : sr1 - r0, sc0 - c0 : sc1 - c0] = observed[sr0:sr1, sc0:sc1] == OCCUPIED
        clearance = _square_clearance(occupied, k, self._square_offsets_sq, np.float32(self.clearance_cap_cells))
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

        These are the impassable cells whose centre is at least ``radius - sqrt(2)/2`` from every
        observed obstacle square: only they hold points where the disk fits (a point of a cell
        lies within half a diagonal of its centre). A robot that starts (or was pushed) inside
        the inflated zone may plan its way out through these cells; see
        ``path_planner.plan_path(escape_mask=...)``.
        """
        reach = np.float32(self.robot_radius_cells - math.sqrt(2.0) / 2.0)
        return np.isinf(self.weights) & (self.clearance_cells > 0) & (self.clearance_cells >= reach)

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


@numba.njit(cache=True, nogil=True)
def _square_clearance(occupied: np.ndarray, reach: int, offsets_sq: np.ndarray, cap: np.float32) -> np.ndarray:
    """Distance from each inner cell centre of ``occupied`` (``reach`` cells in from each side) to the nearest True square, capped.

    ``offsets_sq[k]`` is ``f(k)**2`` (``f(0) = 0``, ``f(k) = k - 1/2``, increasing): the squared distance
    along one axis from a centre to a square ``k`` cells away. Two min-plus passes give
    ``min f(dr)**2 + f(dc)**2`` over the squares within ``reach`` cells, in float32: along each row the
    nearest square (two sweeps: as ``offsets_sq`` increases, the nearest one gives the minimum), then
    down the columns, one offset at a time over whole rows (``min(a, b) + o == min(a + o, b + o)`` in
    floating point, as rounding is monotone), which vectorises.
    """
    k = reach
    padded_height, padded_width = occupied.shape
    height, width = padded_height - 2 * k, padded_width - 2 * k
    inf = np.float32(np.inf)
    far = padded_width + k + 1  # a distance beyond reach
    along_rows = np.empty((padded_height, width), dtype=np.float32)  # f(dc)**2 of the nearest square in the row
    nearest = np.empty(padded_width, dtype=np.int64)
    for r in range(padded_height):
        last = -far
        for x in range(padded_width):  # distance to the nearest square at or left of x
            if occupied[r, x]:
                last = x
            nearest[x] = x - last
        last = padded_width + far
        for x in range(padded_width - 1, -1, -1):  # ... or right of x
            if occupied[r, x]:
                last = x
            nearest[x] = min(nearest[x], last - x)
        for c in range(width):
            distance = nearest[k + c]
            along_rows[r, c] = offsets_sq[distance] if distance <= k else inf
    squared = along_rows[k : k + height].copy()
    for step in range(1, k + 1):
        offset = offsets_sq[step]
        for r in range(height):
            above, below, row = along_rows[k + r - step], along_rows[k + r + step], squared[r]
            for c in range(width):
                row[c] = min(row[c], min(above[c], below[c]) + offset)
    out = np.empty((height, width), dtype=np.float32)
    for r in range(height):
        for c in range(width):
            out[r, c] = min(np.sqrt(squared[r, c]), cap)
    return out


def _check_number(name: str, value: float, positive: bool = False) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a finite number >= 0 (> 0 when ``positive``)."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)
    ok = ok and (value > 0 if positive else value >= 0)
    if not ok:
        bound = "> 0" if positive else ">= 0"
        raise ConfigError(f"InflatedCostMap.{name} must be a finite number {bound}, got {value!r}")
