"""Non-learned predictors: a floor to compare learned models against, and the no-prediction slot.

* :class:`UniformPredictor` (``"none"``): observed cells keep their class, every uncertain
  cell gets p = 0.5. With it the predicted map equals the observed map.
* :class:`SmoothingPredictor` (``"smoothing"``): uncertain cells take a Gaussian-weighted
  vote of the observed cells around them (obstacles push p up, free cells push it down), so
  gaps between lidar beams inside observed rooms become confidently free and unknown cells
  hugging a wall lean occupied. Cheap (two blurs per window), deterministic.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.predictors.base import FREE_CHANNEL, OBSTACLE_CHANNEL, Predictor


def _check_windows(windows: np.ndarray) -> None:
    if windows.ndim != 4 or windows.shape[1] != 3:
        raise ConfigError(f"predictor input must have shape (N, 3, S, S), got {windows.shape}")


class UniformPredictor(Predictor):
    """Observed cells are certain; uncertain cells are 0.5 (no prediction at all)."""

    name = "none"

    def predict(self, windows: np.ndarray) -> np.ndarray:
        _check_windows(windows)
        probs = np.full((windows.shape[0],) + windows.shape[2:], 0.5, dtype=np.float32)
        probs[windows[:, FREE_CHANNEL] > 0.5] = 0.0
        probs[windows[:, OBSTACLE_CHANNEL] > 0.5] = 1.0
        return probs


class SmoothingPredictor(Predictor):
    """Gaussian vote of observed free vs obstacle cells around each uncertain cell.

    For an uncertain cell, ``p = 0.5 + gain * (blur(obstacle) - blur(free))`` clipped to
    [0.02, 0.98], with a Gaussian of ``sigma_cells``; observed cells stay 0 or 1.
    """

    name = "smoothing"

    def __init__(self, sigma_cells: float = 2.0, gain: float = 0.55) -> None:
        if not sigma_cells > 0:
            raise ConfigError(f"SmoothingPredictor.sigma_cells must be > 0, got {sigma_cells!r}")
        if not 0 < gain <= 1:
            raise ConfigError(f"SmoothingPredictor.gain must be in (0, 1], got {gain!r}")
        self.sigma_cells = float(sigma_cells)
        self.gain = float(gain)

    def predict(self, windows: np.ndarray) -> np.ndarray:
        _check_windows(windows)
        out = np.empty((windows.shape[0],) + windows.shape[2:], dtype=np.float32)
        for i, window in enumerate(windows):
            free = np.ascontiguousarray(window[FREE_CHANNEL], dtype=np.float32)
            obstacle = np.ascontiguousarray(window[OBSTACLE_CHANNEL], dtype=np.float32)
            vote = cv2.GaussianBlur(obstacle - free, (0, 0), self.sigma_cells, borderType=cv2.BORDER_CONSTANT)
            _vote_to_probability(vote, free, obstacle, self.gain, out[i])
        return out


@numba.njit(cache=True, nogil=True)
def _vote_to_probability(vote, free, obstacle, gain, out):
    """``out = clip(0.5 + gain * vote, 0.02, 0.98)`` in float32, then 0 on observed free and 1 on obstacle cells: one pass
    where numpy took seven (the arithmetic is numpy's float32 arithmetic, so the values are the same to the bit)."""
    g = np.float32(gain)
    half, low, high = np.float32(0.5), np.float32(0.02), np.float32(0.98)
    for r in range(vote.shape[0]):
        for c in range(vote.shape[1]):
            if obstacle[r, c] > 0.5:
                out[r, c] = 1.0
            elif free[r, c] > 0.5:
                out[r, c] = 0.0
            else:
                out[r, c] = min(max(half + g * vote[r, c], low), high)
