"""The fixed-size global overview image, kept up to date block by block.

Each overview pixel is the rounded mean of a square block of ``block_cells`` x ``block_cells`` map
cells (block = ceil(longest map side / image side)), so a belief change only recomputes
the pixels whose blocks it touches: no full-map resize per step. The map sits in the
top-left corner of the image (aspect kept); the rest reads as unknown.
"""

from __future__ import annotations

import math

import cv2
import numba
import numpy as np

from senseexpo_gym.core.belief import PROBABILITY_BYTE_SCALE, BeliefChange

OBSERVED_GREY = np.array([255, 128, 0], np.uint8)  # by code FREE / UNKNOWN / OCCUPIED
UNKNOWN_GREY = 128


class BlockOverview:
    """A (3, G, G) uint8 picture: observed map grey levels, predicted occupancy, robot marker."""

    def __init__(self, map_shape: tuple[int, int], side_px: int) -> None:
        h, w = map_shape
        self.side_px = int(side_px)
        self.block_cells = max(1, math.ceil(max(h, w) / self.side_px))
        self.map_shape = (h, w)
        self.used_px = (math.ceil(h / self.block_cells), math.ceil(w / self.block_cells))
        self._image = np.zeros((3, self.side_px, self.side_px), np.uint8)
        self._image[:2] = UNKNOWN_GREY
        self._dirty = np.zeros((self.side_px, self.side_px), np.bool_)  # scratch of update_cells, all False between calls

    def on_belief_change(self, change: BeliefChange) -> None:
        """Belief subscriber: redraw the blocks the change touched (after a scan, those of its new cells only)."""
        belief = change.belief
        if change.new_cells is not None:
            self.update_cells(change.new_cells, belief.observed, belief.predicted)
        else:
            self.update(belief.observed, belief.predicted, tuple(change.window), observed_changed=change.observed_changed)

    def update(self, observed: np.ndarray, predicted: np.ndarray, window: tuple[int, int, int, int] | None = None,
               observed_changed: bool = True) -> None:
        """Recompute the pixels whose blocks intersect the cell window (r0, r1, c0, c1); None = all. With
        ``observed_changed`` False only the predicted channel is redrawn."""
        h, w = self.map_shape
        b = self.block_cells
        r0, r1, c0, c1 = window if window is not None else (0, h, 0, w)
        pr0, pc0 = max(r0, 0) // b, max(c0, 0) // b
        pr1, pc1 = min(math.ceil(min(r1, h) / b), self.used_px[0]), min(math.ceil(min(c1, w) / b), self.used_px[1])
        if pr1 > pr0 and pc1 > pc0:
            _redraw_block_range(observed, predicted, self._image, b, pr0, pr1, pc0, pc1, observed_changed)

    def update_cells(self, flat_indices: np.ndarray, observed: np.ndarray, predicted: np.ndarray) -> None:
        """Recompute the pixels whose blocks hold any of the given flat cell indices (``row * W + col``)."""
        if len(flat_indices):
            _redraw_blocks_of_cells(np.asarray(flat_indices, np.int64), observed, predicted, self._image, self.block_cells,
                                    self._dirty)

    def image(self, robot_rc: tuple[float, float]) -> np.ndarray:
        """A fresh copy of the overview with the robot drawn on channel 2."""
        out = self._image.copy()
        b = self.block_cells
        radius = max(1, self.side_px // 64)
        cv2.circle(out[2], (int(robot_rc[1] / b), int(robot_rc[0] / b)), radius, 255, -1)
        return out


@numba.njit(cache=True, nogil=True)
def _redraw_block_range(observed, predicted, image, block, pr0, pr1, pc0, pc1, with_grey):
    """Redraw pixels [pr0, pr1) x [pc0, pc1): each the rounded means over its block of the observed grey levels
    (unless not ``with_grey``) and of the probability byte ``round(255 p)`` (float32, half to even: the conversion
    ``cv2.convertScaleAbs`` gives the observation's predicted window); block cells off the map count as unknown grey."""
    h, w = observed.shape
    area = block * block
    num_px = pc1 - pc0
    grey_sums = np.empty(num_px, np.int64)
    pred_sums = np.empty(num_px, np.int64)
    c_lo = pc0 * block
    c_hi = min(pc1 * block, w)
    off_map_columns = pc1 * block - c_hi  # block columns past the map's right edge (last pixel only)
    for pr in range(pr0, pr1):
        r_hi = min((pr + 1) * block, h)
        off_map_rows = (pr + 1) * block - r_hi
        grey_sums[:] = off_map_rows * block * UNKNOWN_GREY
        pred_sums[:] = off_map_rows * block * UNKNOWN_GREY
        grey_sums[num_px - 1] += (r_hi - pr * block) * off_map_columns * UNKNOWN_GREY
        pred_sums[num_px - 1] += (r_hi - pr * block) * off_map_columns * UNKNOWN_GREY
        for r in range(pr * block, r_hi):
            codes = observed[r, c_lo:c_hi]
            probabilities = predicted[r, c_lo:c_hi]
            n = codes.shape[0]
            for px in range(num_px):
                grey = 0
                pred = 0
                for j in range(px * block, min((px + 1) * block, n)):
                    if with_grey:
                        grey += OBSERVED_GREY[codes[j]]
                    pred += round(PROBABILITY_BYTE_SCALE * probabilities[j])
                grey_sums[px] += grey
                pred_sums[px] += pred
        for px in range(num_px):
            if with_grey:
                image[0, pr, pc0 + px] = (grey_sums[px] + area // 2) // area
            image[1, pr, pc0 + px] = (pred_sums[px] + area // 2) // area


@numba.njit(cache=True, nogil=True)
def _redraw_blocks_of_cells(flat_indices, observed, predicted, image, block, dirty):
    """Redraw, once each, the pixels whose blocks hold the given cells; ``dirty`` is all False before and after."""
    w = observed.shape[1]
    touched = np.empty((flat_indices.shape[0], 2), np.int64)
    n = 0
    for k in range(flat_indices.shape[0]):
        pr = flat_indices[k] // w // block
        pc = flat_indices[k] % w // block
        if not dirty[pr, pc]:
            dirty[pr, pc] = True
            touched[n, 0] = pr
            touched[n, 1] = pc
            n += 1
    for k in range(n):
        pr, pc = touched[k, 0], touched[k, 1]
        _redraw_block_range(observed, predicted, image, block, pr, pr + 1, pc, pc + 1, True)
        dirty[pr, pc] = False
