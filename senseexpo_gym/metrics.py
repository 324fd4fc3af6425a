"""Exploration metrics, each defined once here; the env, the evaluation tables and the plots all use these.

Sets of cells (all in the ground-truth grid's frame):

* ``C`` - the *coverage region*: the ground-truth free cells that count for exploration
  (``OccupancyGrid.coverage``, the building's inside).
* ``R`` - the *evaluation region*: ``C`` plus the ground-truth non-free cells within
  ``wall_margin_cells`` (Chebyshev distance, default 2) of ``C`` - the building with its walls,
  not the outdoors.
* ``O`` - the *observed* cells: cells of the observed map that are not UNKNOWN.
* the *fused class* of a cell: its observed class (free / obstacle) if it is in ``O``, else the
  paper's planning-map class of its predicted occupancy ``p``: free if ``p < 0.10``, obstacle if
  ``p > 0.90``, uncertain otherwise. ``K`` - the *certain* cells: fused class free or obstacle.
* a cell is *right* when its fused class equals its ground-truth class (free if the ground
  truth is FREE, obstacle otherwise).
* ``P`` - the *fused occupied* cells: observed OCCUPIED, or unobserved with ``p >= 0.5``;
  ``G`` - the ground-truth non-free cells.

Measures (fractions in [0, 1]; a ratio with an empty denominator is 0):

* **coverage** (*observed coverage*) = ``|C ∩ O| / |C|``.
* **map_coverage** (what the paper plots as coverage of the predicted map) = ``|C ∩ K| / |C|``;
  it is never below coverage (observed cells are certain).
* **map_accuracy** = ``|C ∩ K ∩ right| / |C ∩ K|``: of the certain coverage-region cells, the
  fraction whose class is right (free).
* **correct_map_coverage** = ``|C ∩ K ∩ right| / |C|`` = map_coverage x map_accuracy.
* **prediction_accuracy** = ``|R ∩ K ∩ right| / |R ∩ K|``: the same accuracy over the evaluation
  region, so predicting walls as free (or free space as walls) both count as wrong.
* **occupied_iou** (as MapEx reports it) = ``|R ∩ P ∩ G| / |R ∩ (P ∪ G)|``.

:class:`ExplorationMetrics` keeps integer counts of these sets incrementally, from the cells or
windows that changed (the env calls it after every scan and prediction). :func:`reference_metrics`
recomputes every count from whole maps with plain numpy set operations and no code shared with
the incremental counters: it is the definition the counters are tested against.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import cv2
import numpy as np

from senseexpo_gym.core.belief import PRED_FREE_BELOW, PRED_OBSTACLE_ABOVE, BeliefChange
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

OCCUPIED_IOU_THRESHOLD = 0.5
DEFAULT_WALL_MARGIN_CELLS = 2

#: The measure names, in the order the info dict, traces and tables list them.
METRIC_NAMES = ("coverage", "map_coverage", "map_accuracy", "correct_map_coverage", "prediction_accuracy", "occupied_iou")


def classify_prediction(predicted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (known_free, known_obstacle) of a probability map under the paper's thresholds."""
    return predicted < PRED_FREE_BELOW, predicted > PRED_OBSTACLE_ABOVE


@dataclass(frozen=True)
class MetricCounts:
    """The integer cell counts every measure is a ratio of (set names as in the module docstring)."""

    coverage_cells: int  # |C|
    observed_cells: int  # |C ∩ O|
    certain_cells: int  # |C ∩ K|
    correct_cells: int  # |C ∩ K ∩ right|
    region_cells: int  # |R|
    region_certain_cells: int  # |R ∩ K|
    region_correct_cells: int  # |R ∩ K ∩ right|
    occupied_intersection_cells: int  # |R ∩ P ∩ G|
    occupied_union_cells: int  # |R ∩ (P ∪ G)|


@dataclass(frozen=True)
class MetricsSnapshot:
    """The measures at one time step, all fractions in [0, 1] (definitions in the module docstring)."""

    coverage: float
    map_coverage: float
    map_accuracy: float
    correct_map_coverage: float
    prediction_accuracy: float
    occupied_iou: float


class ExplorationMetrics:
    """Incremental metric counters against one ground-truth map.

    Call :meth:`update_cells` with the flat indices of cells whose belief changed (or
    :meth:`update_window` with a changed window, :meth:`update_observed` after a scan) after
    every change of the observed or predicted map; :meth:`snapshot` is then O(1).
    """

    def __init__(self, ground_truth: OccupancyGrid, wall_margin_cells: int = DEFAULT_WALL_MARGIN_CELLS) -> None:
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
        self._region_total = int(region.sum())
        self._gt_occ_total = int(self._gt_occ_region.sum())
        # per-cell state of what each counter currently includes (2-D, C-contiguous)
        self._observed_seen = np.zeros(self.shape, bool)  # any observed cell, coverage region or not
        self._states = tuple(np.zeros(self.shape, bool) for _ in range(6))
        # C∩O, C∩K, C∩K∩right, R∩K, R∩K∩right, R∩P  (|R∩P∩G| is a seventh count over the last state)
        self._counts = np.zeros(7, np.int64)

    def reset(self, observed: np.ndarray, predicted: np.ndarray) -> None:
        """Recount everything from full maps (start of an episode)."""
        for state in (self._observed_seen, *self._states):
            state[...] = False
        self._counts[:] = 0
        self._observed_seen[...] = observed != UNKNOWN
        self.update_window((0, self.shape[0], 0, self.shape[1]), observed, predicted)

    def on_belief_change(self, change: BeliefChange) -> None:
        """Belief subscriber: recount the changed cells (a scan: :meth:`update_observed`; a prediction: :meth:`update_window`)."""
        belief = change.belief
        if change.observed_changed:
            self.update_observed(tuple(change.window), belief.observed, belief.predicted)
        else:
            self.update_window(tuple(change.window), belief.observed, belief.predicted)

    def update_window(self, window: tuple[int, int, int, int], observed: np.ndarray, predicted: np.ndarray) -> None:
        """Update the counters for every cell of the half-open window (r0, r1, c0, c1)."""
        r0, r1, c0, c1 = window
        if r1 <= r0 or c1 <= c0:
            return
        sel = (slice(r0, r1), slice(c0, c1))
        self._update(sel, observed[sel], predicted[sel], flat=False)

    def update_observed(self, window: tuple[int, int, int, int], observed: np.ndarray, predicted: np.ndarray) -> None:
        """Update the counters for the cells of ``window`` that became observed since the last update.

        After a scan only newly observed cells change (they take their observed class), so
        this touches just those cells instead of the whole scanned window.
        """
        r0, r1, c0, c1 = window
        if r1 <= r0 or c1 <= c0:
            return
        rows, cols = np.nonzero((observed[r0:r1, c0:c1] != UNKNOWN) & ~self._observed_seen[r0:r1, c0:c1])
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
        unobserved = obs == UNKNOWN
        pred_free, pred_obst = classify_prediction(pred)
        fused_free = np.where(unobserved, pred_free, obs == FREE)
        fused_obst = np.where(unobserved, pred_obst, obs == OCCUPIED)
        certain = fused_free | fused_obst
        right = np.where(gt_occ_region, fused_obst, fused_free)  # inside R, non-free ground truth = gt_occ_region
        fused_occ = np.where(unobserved, pred >= OCCUPIED_IOU_THRESHOLD, obs == OCCUPIED)
        new_states = (
            ~unobserved & cov,
            certain & cov,
            certain & cov & right,
            certain & region,
            certain & region & right,
            fused_occ & region,
        )
        for k, (state, new) in enumerate(zip(self._states, new_states)):
            old = part(state)
            self._counts[k] += int(np.count_nonzero(new)) - int(np.count_nonzero(old))
            if k == 5:
                self._counts[6] += int(np.count_nonzero(new & gt_occ_region)) - int(np.count_nonzero(old & gt_occ_region))
            if flat:
                state.reshape(-1)[sel] = new
            else:
                state[sel] = new

    @property
    def observed_coverage_cells(self) -> int:
        """``|C ∩ O|``: observed coverage-region cells."""
        return int(self._counts[0])

    def counts(self) -> MetricCounts:
        """The current integer counts (every measure is a ratio of two of them)."""
        observed, certain, correct, region_certain, region_correct, pred_occ, inter = (int(v) for v in self._counts)
        return MetricCounts(
            coverage_cells=self._coverage_total,
            observed_cells=observed,
            certain_cells=certain,
            correct_cells=correct,
            region_cells=self._region_total,
            region_certain_cells=region_certain,
            region_correct_cells=region_correct,
            occupied_intersection_cells=inter,
            # |P ∪ G| = |P| + |G| - |P ∩ G| inside R (|G ∩ R| is fixed by the ground truth)
            occupied_union_cells=pred_occ + self._gt_occ_total - inter,
        )

    def snapshot(self) -> MetricsSnapshot:
        """The current measures."""
        c = self.counts()
        return MetricsSnapshot(
            coverage=_ratio(c.observed_cells, c.coverage_cells),
            map_coverage=_ratio(c.certain_cells, c.coverage_cells),
            map_accuracy=_ratio(c.correct_cells, c.certain_cells),
            correct_map_coverage=_ratio(c.correct_cells, c.coverage_cells),
            prediction_accuracy=_ratio(c.region_correct_cells, c.region_certain_cells),
            occupied_iou=_ratio(c.occupied_intersection_cells, c.occupied_union_cells),
        )


def _ratio(numerator: int, denominator: int) -> float:
    return numerator / denominator if denominator else 0.0


# ---------------------------------------------------------------------- reference (the definitions, whole maps)
@dataclass(frozen=True)
class ReferenceMetrics:
    """:func:`reference_metrics`' answer: the integer counts (``MetricCounts`` field names) and exact measures."""

    counts: dict[str, int]
    values: dict[str, Fraction]  # METRIC_NAMES -> exact fraction

    def snapshot(self) -> MetricsSnapshot:
        """The measures as floats."""
        return MetricsSnapshot(**{name: float(value) for name, value in self.values.items()})


def reference_evaluation_region(ground_truth: OccupancyGrid, wall_margin_cells: int = DEFAULT_WALL_MARGIN_CELLS) -> np.ndarray:
    """``R``: coverage cells plus ground-truth non-free cells within Chebyshev distance ``wall_margin_cells`` of one."""
    coverage = np.asarray(ground_truth.coverage, dtype=bool)
    m = int(wall_margin_cells)
    h, w = coverage.shape
    padded = np.zeros((h + 2 * m, w + 2 * m), bool)
    padded[m:m + h, m:m + w] = coverage
    near = np.zeros((h, w), bool)
    for dr in range(2 * m + 1):
        for dc in range(2 * m + 1):
            near |= padded[dr:dr + h, dc:dc + w]
    return coverage | (near & (ground_truth.cells != FREE))


def reference_metrics(ground_truth: OccupancyGrid, observed: np.ndarray, predicted: np.ndarray,
                      wall_margin_cells: int = DEFAULT_WALL_MARGIN_CELLS, region: np.ndarray | None = None) -> ReferenceMetrics:
    """Every count and measure straight from its definition over whole maps (slow; for tests and audits).

    ``region`` may pass a precomputed :func:`reference_evaluation_region` (it depends on the ground truth only).
    Shares no code with :class:`ExplorationMetrics`.
    """
    observed = np.asarray(observed)
    predicted = np.asarray(predicted)
    if observed.shape != ground_truth.shape or predicted.shape != ground_truth.shape:
        raise ValueError(f"observed {observed.shape} and predicted {predicted.shape} must have the ground truth's shape {ground_truth.shape}")
    C = np.asarray(ground_truth.coverage, dtype=bool)
    R = reference_evaluation_region(ground_truth, wall_margin_cells) if region is None else np.asarray(region, dtype=bool)
    gt_free = ground_truth.cells == FREE
    O = observed != UNKNOWN
    fused_free = (O & (observed == FREE)) | (~O & (predicted < PRED_FREE_BELOW))
    fused_obstacle = (O & (observed == OCCUPIED)) | (~O & (predicted > PRED_OBSTACLE_ABOVE))
    K = fused_free | fused_obstacle
    right = (gt_free & fused_free) | (~gt_free & fused_obstacle)
    P = (O & (observed == OCCUPIED)) | (~O & (predicted >= OCCUPIED_IOU_THRESHOLD))
    G = ~gt_free

    def n(mask: np.ndarray) -> int:
        return int(mask.sum())

    counts = {
        "coverage_cells": n(C),
        "observed_cells": n(C & O),
        "certain_cells": n(C & K),
        "correct_cells": n(C & K & right),
        "region_cells": n(R),
        "region_certain_cells": n(R & K),
        "region_correct_cells": n(R & K & right),
        "occupied_intersection_cells": n(R & P & G),
        "occupied_union_cells": n(R & (P | G)),
    }

    def frac(a: str, b: str) -> Fraction:
        return Fraction(counts[a], counts[b]) if counts[b] else Fraction(0)

    values = {
        "coverage": frac("observed_cells", "coverage_cells"),
        "map_coverage": frac("certain_cells", "coverage_cells"),
        "map_accuracy": frac("correct_cells", "certain_cells"),
        "correct_map_coverage": frac("correct_cells", "coverage_cells"),
        "prediction_accuracy": frac("region_correct_cells", "region_certain_cells"),
        "occupied_iou": frac("occupied_intersection_cells", "occupied_union_cells"),
    }
    return ReferenceMetrics(counts, values)


def metrics_from_maps(ground_truth: OccupancyGrid, observed: np.ndarray, predicted: np.ndarray,
                      wall_margin_cells: int = DEFAULT_WALL_MARGIN_CELLS) -> MetricsSnapshot:
    """The measures recomputed from whole maps by :func:`reference_metrics` (what the incremental counters must equal)."""
    return reference_metrics(ground_truth, observed, predicted, wall_margin_cells).snapshot()
