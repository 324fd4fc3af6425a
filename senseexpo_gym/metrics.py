"""Exploration metrics, defined once: coverage, predicted coverage, prediction accuracy, occupied IoU.

Definitions (the paper's thresholds):

* **coverage** = fraction of the ground-truth coverage region that is *observed* (known).
* **predicted coverage** = fraction of the coverage region that is known after thresholding
  the fused predicted map: free if p < 0.10, obstacle if p > 0.90 (observed cells are certain).
* **prediction accuracy** = among the cells of the evaluation region that are known after
  thresholding, the fraction whose class (free / obstacle) matches the ground truth.
* **occupied IoU** (as MapEx reports it) = IoU over the evaluation region between predicted
  occupied (p >= 0.5) and ground-truth occupied cells.

The *evaluation region* is the coverage region plus the ground-truth walls that bound it
(non-free cells within ``wall_margin_cells`` of it): the building, not the outdoors.

:class:`ExplorationMetrics` holds the ground truth (the env owns it; policies never see it)
and updates every counter incrementally from the cells or windows that changed.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from senseexpo_gym.core.grid import FREE, OccupancyGrid

PRED_FREE_BELOW = 0.10
PRED_OBSTACLE_ABOVE = 0.90
OCCUPIED_IOU_THRESHOLD = 0.5


def classify_prediction(predicted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (known_free, known_obstacle) of a probability map under the paper's thresholds."""
    return predicted < PRED_FREE_BELOW, predicted > PRED_OBSTACLE_ABOVE


@dataclass(frozen=True)
class MetricsSnapshot:
    """The metrics at one time step, all fractions in [0, 1]."""

    coverage: float
    predicted_coverage: float
    prediction_accuracy: float
    occupied_iou: float


class ExplorationMetrics:
    """Incremental metric counters against one ground-truth map.

    Call :meth:`update_cells` with the flat indices of cells whose belief changed (or
    :meth:`update_window` with a changed window) after every change of the observed or
    predicted map; :meth:`snapshot` is then O(1).
    """

    def __init__(self, ground_truth: OccupancyGrid, wall_margin_cells: int = 2) -> None:
        self.shape = ground_truth.shape
        coverage = ground_truth.coverage
        gt_free = ground_truth.cells == FREE
        if wall_margin_cells > 0:
            k = 2 * wall_margin_cells + 1
            near = cv2.dilate(coverage.view(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
            region = coverage | (near & ~gt_free)
        else:
            region = coverage.copy()
        self._coverage = coverage.ravel()
        self._region = region.ravel()
        self._gt_occ = ~gt_free.ravel()
        self._coverage_total = int(coverage.sum())
        n = coverage.size
        self._observed_known = np.zeros(n, bool)
        self._observed_seen = np.zeros(n, bool)  # any observed cell, coverage region or not
        self._pred_known_cov = np.zeros(n, bool)
        self._pred_known_region = np.zeros(n, bool)
        self._pred_correct = np.zeros(n, bool)
        self._pred_occ = np.zeros(n, bool)
        self._counts = np.zeros(6, np.int64)  # observed_cov, pred_known_cov, pred_known_region, correct, inter, union

    def reset(self, observed: np.ndarray, predicted: np.ndarray) -> None:
        """Recount everything from full maps (start of an episode)."""
        self._observed_known[:] = False
        self._observed_seen[:] = observed.reshape(-1) != 1
        self._pred_known_cov[:] = False
        self._pred_known_region[:] = False
        self._pred_correct[:] = False
        self._pred_occ[:] = False
        self._counts[:] = 0
        self.update_cells(np.arange(self._coverage.size), observed, predicted)

    def update_window(self, window: tuple[int, int, int, int], observed: np.ndarray, predicted: np.ndarray) -> None:
        """Update the counters for every cell of the half-open window (r0, r1, c0, c1)."""
        r0, r1, c0, c1 = window
        if r1 <= r0 or c1 <= c0:
            return
        w = self.shape[1]
        idx = (np.arange(r0, r1)[:, None] * w + np.arange(c0, c1)[None, :]).ravel()
        self.update_cells(idx, observed, predicted)

    def update_observed(self, window: tuple[int, int, int, int], observed: np.ndarray, predicted: np.ndarray) -> None:
        """Update the counters for the cells of ``window`` that became observed since the last update.

        After a scan only newly observed cells change (their prediction becomes certain), so
        this touches just those cells instead of the whole scanned window.
        """
        r0, r1, c0, c1 = window
        if r1 <= r0 or c1 <= c0:
            return
        w = self.shape[1]
        seen = self._observed_seen.reshape(self.shape)[r0:r1, c0:c1]
        rows, cols = np.nonzero((observed[r0:r1, c0:c1] != 1) & ~seen)  # 1 = UNKNOWN
        idx = (rows + r0) * w + (cols + c0)
        self._observed_seen[idx] = True
        self.update_cells(idx, observed, predicted)

    def update_cells(self, flat_indices: np.ndarray, observed: np.ndarray, predicted: np.ndarray) -> None:
        """Update the counters for the given flat cell indices (unique) of the maps."""
        idx = np.asarray(flat_indices, dtype=np.int64)
        if idx.size == 0:
            return
        obs = observed.reshape(-1)[idx]
        pred = predicted.reshape(-1)[idx]
        cov = self._coverage[idx]
        region = self._region[idx]
        gt_occ = self._gt_occ[idx]

        known_free, known_obst = classify_prediction(pred)
        known = known_free | known_obst
        new_observed = (obs != 1) & cov  # 1 = UNKNOWN
        new_known_cov = known & cov
        new_known_region = known & region
        new_correct = new_known_region & np.where(gt_occ, known_obst, known_free)
        new_pred_occ = (pred >= OCCUPIED_IOU_THRESHOLD) & region

        gt_occ_region = gt_occ & region
        old_inter = self._pred_occ[idx] & gt_occ_region
        old_union = self._pred_occ[idx] | gt_occ_region
        self._counts[0] += int(new_observed.sum()) - int(self._observed_known[idx].sum())
        self._counts[1] += int(new_known_cov.sum()) - int(self._pred_known_cov[idx].sum())
        self._counts[2] += int(new_known_region.sum()) - int(self._pred_known_region[idx].sum())
        self._counts[3] += int(new_correct.sum()) - int(self._pred_correct[idx].sum())
        self._counts[4] += int((new_pred_occ & gt_occ_region).sum()) - int(old_inter.sum())
        self._counts[5] += int((new_pred_occ | gt_occ_region).sum()) - int(old_union.sum())
        self._observed_known[idx] = new_observed
        self._pred_known_cov[idx] = new_known_cov
        self._pred_known_region[idx] = new_known_region
        self._pred_correct[idx] = new_correct
        self._pred_occ[idx] = new_pred_occ

    @property
    def observed_coverage_cells(self) -> int:
        return int(self._counts[0])

    def snapshot(self) -> MetricsSnapshot:
        """The current metrics."""
        obs_cov, pred_cov, pred_region, correct, inter, union = (int(v) for v in self._counts)
        return MetricsSnapshot(
            coverage=obs_cov / self._coverage_total,
            predicted_coverage=pred_cov / self._coverage_total,
            prediction_accuracy=correct / pred_region if pred_region else 0.0,
            occupied_iou=inter / union if union else 0.0,
        )


def metrics_from_maps(ground_truth: OccupancyGrid, observed: np.ndarray, predicted: np.ndarray, wall_margin_cells: int = 2) -> MetricsSnapshot:
    """Full recount of every metric from whole maps (the reference the incremental counters must equal)."""
    tracker = ExplorationMetrics(ground_truth, wall_margin_cells)
    tracker.reset(observed, predicted)
    return tracker.snapshot()
