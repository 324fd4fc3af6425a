"""The fixed-size global overview image, kept up to date block by block.

Each overview pixel is the mean of a square block of ``block_cells`` x ``block_cells`` map
cells (block = ceil(longest map side / image side)), so a belief change only recomputes
the pixels whose blocks it touches: no full-map resize per step. The map sits in the
top-left corner of the image (aspect kept); the rest reads as unknown.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from senseexpo_gym.core.belief import BeliefChange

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

    def on_belief_change(self, change: BeliefChange) -> None:
        """Belief subscriber: redraw the blocks the change touched."""
        self.update(change.belief.observed, change.belief.predicted, tuple(change.window))

    def update(self, observed: np.ndarray, predicted: np.ndarray, window: tuple[int, int, int, int] | None = None) -> None:
        """Recompute the pixels whose blocks intersect the cell window (r0, r1, c0, c1); None = all."""
        h, w = self.map_shape
        b = self.block_cells
        r0, r1, c0, c1 = window if window is not None else (0, h, 0, w)
        pr0, pc0 = max(r0, 0) // b, max(c0, 0) // b
        pr1, pc1 = min(math.ceil(min(r1, h) / b), self.used_px[0]), min(math.ceil(min(c1, w) / b), self.used_px[1])
        if pr1 <= pr0 or pc1 <= pc0:
            return
        rows = slice(pr0 * b, min(pr1 * b, h))
        cols = slice(pc0 * b, min(pc1 * b, w))
        grey = OBSERVED_GREY[observed[rows, cols]]
        pred = cv2.convertScaleAbs(predicted[rows, cols], alpha=255.0)  # p -> round(255 p), uint8
        self._image[0, pr0:pr1, pc0:pc1] = _block_mean(grey, b, pr1 - pr0, pc1 - pc0, UNKNOWN_GREY)
        self._image[1, pr0:pr1, pc0:pc1] = _block_mean(pred, b, pr1 - pr0, pc1 - pc0, UNKNOWN_GREY)

    def image(self, robot_rc: tuple[float, float]) -> np.ndarray:
        """A fresh copy of the overview with the robot drawn on channel 2."""
        out = self._image.copy()
        b = self.block_cells
        radius = max(1, self.side_px // 64)
        cv2.circle(out[2], (int(robot_rc[1] / b), int(robot_rc[0] / b)), radius, 255, -1)
        return out


def _block_mean(values: np.ndarray, block: int, out_h: int, out_w: int, pad_value: int) -> np.ndarray:
    """Mean over ``block`` x ``block`` tiles of a uint8 image (a partial last tile padded with ``pad_value``)."""
    h, w = values.shape
    if h != out_h * block or w != out_w * block:
        values = cv2.copyMakeBorder(values, 0, out_h * block - h, 0, out_w * block - w, cv2.BORDER_CONSTANT, value=pad_value)
    if block == 1:
        return values
    return cv2.resize(values, (out_w, out_h), interpolation=cv2.INTER_AREA)  # integer factor: exact box mean
