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
        self._coverage = coverage
        self._region = region
        self._gt_occ_region = ~gt_free & region
        self._coverage_total = int(coverage.sum())
        # per-cell state of what each counter currently includes (2-D, C-contiguous)
        self._observed_seen = np.zeros(self.shape, bool)  # any observed cell, coverage region or not
        self._observed_known = np.zeros(self.shape, bool)
        self._pred_known_cov = np.zeros(self.shape, bool)
        self._pred_known_region = np.zeros(self.shape, bool)
        self._pred_correct = np.zeros(self.shape, bool)
        self._pred_occ = np.zeros(self.shape, bool)
        self._counts = np.zeros(6, np.int64)  # observed_cov, pred_known_cov, pred_known_region, correct, inter, union

    def reset(self, observed: np.ndarray, predicted: np.ndarray) -> None:
        """Recount everything from full maps (start of an episode)."""
        for state in (self._observed_seen, self._observed_known, self._pred_known_cov, self._pred_known_region, self._pred_correct, self._pred_occ):
            state[...] = False
        self._counts[:] = 0
        self._observed_seen[...] = observed != 1  # 1 = UNKNOWN
        self.update_window((0, self.shape[0], 0, self.shape[1]), observed, predicted)

    def update_window(self, window: tuple[int, int, int, int], observed: np.ndarray, predicted: np.ndarray) -> None:
        """Update the counters for every cell of the half-open window (r0, r1, c0, c1)."""
        r0, r1, c0, c1 = window
        if r1 <= r0 or c1 <= c0:
            return
        sel = (slice(r0, r1), slice(c0, c1))
        self._update(sel, observed[sel], predicted[sel], flat=False)

    def update_observed(self, window: tuple[int, int, int, int], observed: np.ndarray, predicted: np.ndarray) -> None:
        """Update the counters for the cells of ``window`` that became observed since the last update.

        After a scan only newly observed cells change (their prediction becomes certain), so
        this touches just those cells instead of the whole scanned window.
        """
        r0, r1, c0, c1 = window
        if r1 <= r0 or c1 <= c0:
            return
        rows, cols = np.nonzero((observed[r0:r1, c0:c1] != 1) & ~self._observed_seen[r0:r1, c0:c1])  # 1 = UNKNOWN
        idx = (rows + r0) * self.shape[1] + (cols + c0)
        self._observed_seen.reshape(-1)[idx] = True
        self.update_cells(idx, observed, predicted)

    def update_cells(self, flat_indices: np.ndarray, observed: np.ndarray, predicted: np.ndarray) -> None:
        """Update the counters for the given flat cell indices (unique) of the maps."""
        idx = np.asarray(flat_indices, dtype=np.int64)
        if idx.size:
            self._update(idx, observed.reshape(-1)[idx], predicted.reshape(-1)[idx], flat=True)

    def _update(self, sel, obs: np.ndarray, pred: np.ndarray, flat: bool) -> None:
        """Replace the selected cells' contributions to every counter by their current ones."""

        def part(array: np.ndarray) -> np.ndarray:
            return array.reshape(-1)[sel] if flat else array[sel]

        cov, region, gt_occ_region = part(self._coverage), part(self._region), part(self._gt_occ_region)
        known_free, known_obst = classify_prediction(pred)
        known = known_free | known_obst
        pred_occ = (pred >= OCCUPIED_IOU_THRESHOLD) & region
        new_states = (
            (obs != 1) & cov,  # 1 = UNKNOWN
            known & cov,
            known & region,
            known & region & np.where(gt_occ_region, known_obst, known_free),
        )
        states = (self._observed_known, self._pred_known_cov, self._pred_known_region, self._pred_correct)
        for k, (state, new) in enumerate(zip(states, new_states)):
            old = part(state)
            self._counts[k] += int(np.count_nonzero(new)) - int(np.count_nonzero(old))
            if flat:
                state.reshape(-1)[sel] = new
            else:
                state[sel] = new
        old_occ = part(self._pred_occ)
        self._counts[4] += int(np.count_nonzero(pred_occ & gt_occ_region)) - int(np.count_nonzero(old_occ & gt_occ_region))
        self._counts[5] += int(np.count_nonzero(pred_occ | gt_occ_region)) - int(np.count_nonzero(old_occ | gt_occ_region))
        if flat:
            self._pred_occ.reshape(-1)[sel] = pred_occ
        else:
            self._pred_occ[sel] = pred_occ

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
