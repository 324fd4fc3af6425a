"""MapEx's visibility region: what a lidar at a frontier centre would see on a predicted map.

MapEx (Ho et al., ICRA 2025) computes a frontier's *visibility mask* by casting ``num_rays``
rays over 360 degrees out to the lidar range on the predicted map (a ray ends at the first
blocking cell, which is part of the region, at the range end point, or at the last cell
inside the map), joining the ray end cells into a polygon and flood-filling its interior.
Here the ray walk is a numba Bresenham kernel and the polygon is rasterised with
``cv2.fillPoly`` on its bounding box only (boundary cells included: MapEx grows the polygon
by one cell, flood-fills the interior and drops the grown boundary, which differs from this
by at most one cell along the boundary). The region is star-shaped around the centre, so
it never reaches behind a blocking cell along a ray, nor beyond the range.
"""

from __future__ import annotations

import math

import cv2
import numba
import numpy as np

from senseexpo_gym.core.grid import UNKNOWN
from senseexpo_gym.errors import ConfigError


def ray_end_cells(blocks: np.ndarray, centre_rc: tuple[int, int], range_cells: float, num_rays: int) -> np.ndarray:
    """(num_rays, 2) int32 (col, row) = (x, y) of each ray's end cell from ``centre_rc`` on the bool ``blocks`` map."""
    blocks = _check_blocks(blocks)
    out = np.empty((int(num_rays), 2), dtype=np.int32)
    _ray_end_cells(blocks, int(centre_rc[0]), int(centre_rc[1]), float(range_cells), out)
    return out


def visibility_region(blocks: np.ndarray, centre_rc: tuple[int, int], range_cells: float, num_rays: int) -> tuple[np.ndarray, tuple[int, int]]:
    """The visibility region of ``centre_rc``: a bool mask of its bounding box and the box's (row, col) offset.

    Empty (a (0, 0) mask) when the centre cell itself blocks or lies off the map, as in MapEx.
    """
    blocks = _check_blocks(blocks)
    r, c = int(centre_rc[0]), int(centre_rc[1])
    h, w = blocks.shape
    if not (0 <= r < h and 0 <= c < w) or blocks[r, c]:
        return np.zeros((0, 0), dtype=bool), (r, c)
    ends = ray_end_cells(blocks, (r, c), range_cells, num_rays)
    mask, offset = _fill(ends, r, c)
    return mask.astype(bool), offset


def visibility_mask(blocks: np.ndarray, centre_rc: tuple[int, int], range_cells: float, num_rays: int) -> np.ndarray:
    """(H, W) bool visibility region of ``centre_rc`` (a whole-map mask; for tests and figures)."""
    mask, (r0, c0) = visibility_region(blocks, centre_rc, range_cells, num_rays)
    full = np.zeros(np.shape(blocks), dtype=bool)
    full[r0 : r0 + mask.shape[0], c0 : c0 + mask.shape[1]] = mask
    return full


def visible_unknown_sums(
    blocks: np.ndarray, observed: np.ndarray, values: np.ndarray, centres_rc: np.ndarray, range_cells: float, num_rays: int
) -> np.ndarray:
    """(n,) for each centre: the sum of ``values`` over the cells of its visibility region still UNKNOWN in ``observed``."""
    blocks = _check_blocks(blocks)
    observed = np.ascontiguousarray(observed)
    values = np.ascontiguousarray(values)
    if observed.shape != blocks.shape or values.shape != blocks.shape:
        raise ConfigError(f"blocks {blocks.shape}, observed {observed.shape} and values {values.shape} must share one shape")
    centres = np.asarray(centres_rc, dtype=np.int64).reshape(-1, 2)
    out = np.zeros(centres.shape[0], dtype=np.float64)
    ends = np.empty((int(num_rays), 2), dtype=np.int32)
    h, w = blocks.shape
    for i, (r, c) in enumerate(centres):
        r, c = int(r), int(c)
        if not (0 <= r < h and 0 <= c < w) or blocks[r, c]:
            continue
        _ray_end_cells(blocks, r, c, float(range_cells), ends)
        mask, (r0, c0) = _fill(ends, r, c)
        out[i] = _masked_unknown_sum(mask, observed, values, r0, c0, UNKNOWN)
    return out


# ---------------------------------------------------------------------- internals
def _check_blocks(blocks: np.ndarray) -> np.ndarray:
    blocks = np.asarray(blocks)
    if blocks.ndim != 2 or blocks.dtype != np.bool_:
        raise ConfigError(f"blocks must be a 2-D bool map, got shape {blocks.shape} dtype {blocks.dtype}")
    return np.ascontiguousarray(blocks)


def _fill(ends: np.ndarray, r: int, c: int) -> tuple[np.ndarray, tuple[int, int]]:
    """The polygon of the ray end cells (plus the centre) rasterised on its bounding box: uint8 mask and (row, col) offset."""
    c0, r0 = int(min(ends[:, 0].min(), c)), int(min(ends[:, 1].min(), r))
    c1, r1 = int(max(ends[:, 0].max(), c)), int(max(ends[:, 1].max(), r))
    mask = np.zeros((r1 - r0 + 1, c1 - c0 + 1), dtype=np.uint8)
    cv2.fillPoly(mask, [(ends - np.array([c0, r0], dtype=np.int32)).reshape(-1, 1, 2)], 1)
    mask[r - r0, c - c0] = 1
    return mask, (r0, c0)


@numba.njit(cache=True, nogil=True)
def _ray_end_cells(blocks, r0, c0, range_cells, out):  # pragma: no cover - compiled
    """Bresenham walk of each ray; its end cell: the first blocking cell, the range end point or the last cell on the map."""
    h, w = blocks.shape
    n = out.shape[0]
    for k in range(n):
        angle = 2.0 * math.pi * k / n
        er = int(r0 + range_cells * math.cos(angle))
        ec = int(c0 + range_cells * math.sin(angle))
        dr = abs(er - r0)
        dc = abs(ec - c0)
        sr = 1 if er > r0 else -1
        sc = 1 if ec > c0 else -1
        err = dc - dr
        r = r0
        c = c0
        last_r = r0
        last_c = c0
        while True:
            if r < 0 or r >= h or c < 0 or c >= w:
                break
            last_r = r
            last_c = c
            if blocks[r, c] or (r == er and c == ec):
                break
            e2 = 2 * err
            if e2 > -dr:
                err -= dr
                c += sc
            if e2 < dc:
                err += dc
                r += sr
        out[k, 0] = last_c
        out[k, 1] = last_r
    return out


@numba.njit(cache=True, nogil=True)
def _masked_unknown_sum(mask, observed, values, r0, c0, unknown):  # pragma: no cover - compiled
    total = 0.0
    for i in range(mask.shape[0]):
        for j in range(mask.shape[1]):
            if mask[i, j] and observed[r0 + i, c0 + j] == unknown:
                total += values[r0 + i, c0 + j]
    return total


__all__ = ["ray_end_cells", "visibility_mask", "visibility_region", "visible_unknown_sums"]
