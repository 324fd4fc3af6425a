"""Frontier detection on the observed map: masks, connected regions, an incremental counter, and reachability.

A *frontier cell* (Yamauchi 1997) is an observed FREE cell with at least one 4-neighbour
that is UNKNOWN. Cells beyond the map border count as not unknown: the map edge is not a
frontier. Every function here reads only the belief (observed codes FREE / UNKNOWN / OCCUPIED
of :mod:`senseexpo_gym.core.grid`, and the navigator's ``cost_weights``), never the ground truth.

Reachability follows the navigator: a cell is passable when its A* weight is finite, moves are
8-connected, and a robot whose own cell is impassable starts from the nearest passable cell
within the navigator's start-escape radius.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from senseexpo_gym.core.grid import FREE, UNKNOWN, CellWindow
from senseexpo_gym.errors import ConfigError, MapContentError

if TYPE_CHECKING:
    from senseexpo_gym.core.belief import BeliefChange

#: A half-open rectangular map window ``(row0, row1, col0, col1)``, as ``ExplorationMetrics.update_window`` takes.


def boundary_mask(inside: np.ndarray, outside: np.ndarray) -> np.ndarray:
    """Cells of ``inside`` with at least one 4-neighbour in ``outside`` (both (H, W) bool; off-map counts as not outside)."""
    inside = np.asarray(inside, dtype=bool)
    outside = np.asarray(outside, dtype=bool)
    near_outside = np.zeros_like(outside)
    near_outside[1:, :] |= outside[:-1, :]
    near_outside[:-1, :] |= outside[1:, :]
    near_outside[:, 1:] |= outside[:, :-1]
    near_outside[:, :-1] |= outside[:, 1:]
    return inside & near_outside


def mask_cells_rc(mask: np.ndarray) -> np.ndarray:
    """(n, 2) int64 (row, col) of the True cells of a 2-D mask, row-major: ``np.argwhere(mask)``, several times faster
    (``np.argwhere`` of a 2-D mask took 1.8 ms on a 586K-cell map, ``np.flatnonzero`` and a division 0.2 ms)."""
    mask = np.asarray(mask, dtype=bool)
    return np.stack(np.divmod(np.flatnonzero(mask), mask.shape[1]), axis=1)


def frontier_mask(observed: np.ndarray) -> np.ndarray:
    """(H, W) bool mask of the frontier cells: observed FREE cells with a 4-neighbour UNKNOWN."""
    observed = _check_codes(observed)
    return boundary_mask(observed == FREE, observed == UNKNOWN)


@dataclass(frozen=True)
class FrontierRegions:
    """Connected frontier regions (8-connected) of at least ``min_size_cells`` cells.

    Attributes:
        shape: (H, W) of the map.
        cells_rc: (n, 2) int64 (row, col) of every kept region's cells, region by region (row-major within one).
        bounds: (K + 1,) int64: region ``k``'s cells are ``cells_rc[bounds[k]:bounds[k + 1]]``.
        sizes_cells: (K,) int64 number of cells per region.
        centroids_rc: (K, 2) float64 mean (row, col) index of each region's cells.
    """

    shape: tuple[int, int]
    cells_rc: np.ndarray
    bounds: np.ndarray
    sizes_cells: np.ndarray
    centroids_rc: np.ndarray

    @property
    def count(self) -> int:
        return int(self.sizes_cells.shape[0])

    @functools.cached_property
    def labels(self) -> np.ndarray:
        """(H, W) int32 region index per cell, -1 off every kept region (built on first use)."""
        labels = np.full(self.shape, -1, dtype=np.int32)
        labels[self.cells_rc[:, 0], self.cells_rc[:, 1]] = np.repeat(np.arange(self.count, dtype=np.int32), self.sizes_cells)
        return labels

    def members_rc(self, region: int) -> np.ndarray:
        """(n, 2) int64 (row, col) of the cells of one region."""
        return self.cells_rc[self.bounds[region] : self.bounds[region + 1]]

    def all_members_rc(self) -> list[np.ndarray]:
        """(n_k, 2) int64 (row, col) cells of every region, in region order."""
        return [self.cells_rc[self.bounds[k] : self.bounds[k + 1]] for k in range(self.count)]


def frontier_regions(observed: np.ndarray, min_size_cells: int = 1, merge_radius_cells: int = 0) -> FrontierRegions:
    """Connected regions of the frontier mask (8-connected), dropping those smaller than ``min_size_cells``.

    With ``merge_radius_cells`` > 0, frontier cells closer than about twice that radius join
    one region (the fragments a lidar's beam gaps leave along one boundary become one).
    """
    if int(min_size_cells) < 1:
        raise ConfigError(f"min_size_cells must be >= 1, got {min_size_cells!r}")
    if int(merge_radius_cells) < 0:
        raise ConfigError(f"merge_radius_cells must be >= 0, got {merge_radius_cells!r}")
    return regions_of_mask(frontier_mask(observed), int(min_size_cells), int(merge_radius_cells))


def regions_of_mask(mask: np.ndarray, min_size_cells: int = 1, merge_radius_cells: int = 0) -> FrontierRegions:
    """8-connected regions of any bool cell mask with their sizes and centroids (the mask need not be a frontier).

    ``merge_radius_cells`` > 0 labels the mask dilated by a disc of that radius instead, so
    nearby pieces share a region (members, sizes and centroids still count mask cells only).
    The labelling runs on the bounding box of the mask only (frontiers of a partly explored
    map cover a small part of it).
    """
    mask = np.asarray(mask, dtype=bool)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return FrontierRegions(mask.shape, np.zeros((0, 2), np.int64), np.zeros(1, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)))
    m = merge_radius_cells
    h, w = mask.shape
    r0, r1 = max(int(rows[0]) - m, 0), min(int(rows[-1]) + 1 + m, h)
    c0, c1 = max(int(cols[0]) - m, 0), min(int(cols[-1]) + 1 + m, w)
    crop = mask[r0:r1, c0:c1]
    image = crop.view(np.uint8)
    if m > 0:
        image = cv2.dilate(image, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * m + 1, 2 * m + 1)))
    # connectedComponents, then sizes and centroids from the mask cells: connectedComponentsWithStats gives the
    # same labels and centroids (checked bit for bit) but its statistics pass takes 3 ms on a large floor's frontier.
    count, crop_labels = cv2.connectedComponents(image, connectivity=8)
    cells = mask_cells_rc(crop)
    cell_labels = crop_labels[cells[:, 0], cells[:, 1]]
    sizes = np.bincount(cell_labels, minlength=count).astype(np.int64)[1:]
    sums_r = np.bincount(cell_labels, cells[:, 0], minlength=count)[1:]
    sums_c = np.bincount(cell_labels, cells[:, 1], minlength=count)[1:]
    centroids_crop = np.stack((sums_r, sums_c), axis=1) / np.maximum(sizes, 1)[:, None]
    keep = np.flatnonzero(sizes >= min_size_cells)
    remap = np.full(count, -1, dtype=np.int64)
    remap[keep + 1] = np.arange(keep.size)
    region_of_cell = remap[cell_labels]
    kept = region_of_cell >= 0
    order = np.argsort(region_of_cell[kept], kind="stable")  # region by region, row-major within each
    cells_rc = cells[kept][order] + np.array([r0, c0], dtype=np.int64)
    bounds = np.concatenate(([0], np.cumsum(sizes[keep]))).astype(np.int64)
    centroids_rc = centroids_crop[keep] + np.array([r0, c0], dtype=np.float64)
    return FrontierRegions(mask.shape, cells_rc, bounds, sizes[keep], np.ascontiguousarray(centroids_rc))


class FrontierTracker:
    """Keeps the frontier mask and its cell ``count`` up to date from the windows of the map that changed.

    Only the changed window grown by one cell can change frontier status (a cell's status
    depends on itself and its 4-neighbours), so :meth:`update` touches just that region.
    """

    def __init__(self, shape: tuple[int, int]) -> None:
        h, w = (int(s) for s in shape)
        if h < 1 or w < 1:
            raise ConfigError(f"FrontierTracker shape must be positive, got {shape!r}")
        self.shape = (h, w)
        self.mask = np.zeros((h, w), dtype=bool)
        self.count = 0

    def reset(self, observed: np.ndarray) -> int:
        """Recompute everything from ``observed``; returns the frontier cell count."""
        observed = self._check(observed)
        self.mask = frontier_mask(observed)
        self.count = int(np.count_nonzero(self.mask))
        return self.count

    def on_belief_change(self, change: "BeliefChange") -> None:
        """Belief subscriber: recount the frontier around the cells a scan changed (predictions change no frontier)."""
        if change.observed_changed:
            self.update(change.belief.observed, change.window)

    def update(self, observed: np.ndarray, window: CellWindow | None) -> int:
        """Account for a change of ``observed`` inside ``window`` (``None`` = whole map); returns the new count."""
        observed = self._check(observed)
        if window is None:
            return self.reset(observed)
        h, w = self.shape
        r0, r1, c0, c1 = _clipped_window(window, h, w)
        if r0 >= r1 or c0 >= c1:
            return self.count
        # Cells whose status may change: the window grown by one cell.
        ur0, ur1, uc0, uc1 = max(r0 - 1, 0), min(r1 + 1, h), max(c0 - 1, 0), min(c1 + 1, w)
        # Their neighbours are needed to decide: grow once more for the computation.
        pr0, pr1, pc0, pc1 = max(ur0 - 1, 0), min(ur1 + 1, h), max(uc0 - 1, 0), min(uc1 + 1, w)
        local = frontier_mask(observed[pr0:pr1, pc0:pc1])[ur0 - pr0 : ur1 - pr0, uc0 - pc0 : uc1 - pc0]
        target = self.mask[ur0:ur1, uc0:uc1]
        self.count += int(np.count_nonzero(local)) - int(np.count_nonzero(target))
        target[...] = local
        return self.count

    def _check(self, observed: np.ndarray) -> np.ndarray:
        observed = _check_codes(observed)
        if observed.shape != self.shape:
            raise MapContentError(f"FrontierTracker built for shape {self.shape}, got an observed map of shape {observed.shape}")
        return observed


def _check_codes(observed: np.ndarray) -> np.ndarray:
    observed = np.asarray(observed)
    if observed.ndim != 2:
        raise MapContentError(f"observed map must be a 2-D array of cell codes, got shape {observed.shape}")
    if observed.dtype != np.uint8:
        raise MapContentError(f"observed map must be uint8 codes FREE/UNKNOWN/OCCUPIED, got dtype {observed.dtype}")
    return observed


def _clipped_window(window: CellWindow, h: int, w: int) -> tuple[int, int, int, int]:
    try:
        r0, r1, c0, c1 = (int(v) for v in window)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"window must be (row0, row1, col0, col1) integers, got {window!r}") from exc
    return max(r0, 0), min(r1, h), max(c0, 0), min(c1, w)
