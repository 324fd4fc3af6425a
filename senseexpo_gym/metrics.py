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
import numba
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

    Call :meth:`update_cells` with the flat indices of cells whose belief changed (after a scan,
    ``BeliefChange.new_cells``) or :meth:`update_window` with a changed window after every change
    of the observed or predicted map; :meth:`snapshot` is then O(1).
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
        region.setflags(write=False)
        #: ``R``, the evaluation region (read-only bool mask)
        self.evaluation_region = region
        self._coverage_total = int(coverage.sum())
        self._region_total = int(region.sum())
        self._gt_occ_total = int((~gt_free & region).sum())
        # per cell, the sets it belongs to (fixed by the ground truth) and what each counter includes now
        self._cell_sets = (coverage * _IN_C | region * _IN_R | (~gt_free & region) * _GT_OCC_IN_R).astype(np.uint8)
        self._state = np.zeros(self.shape, np.uint8)  # bit k: the cell counts in self._counts[k]
        # C∩O, C∩K, C∩K∩right, R∩K, R∩K∩right, R∩P, R∩P∩G
        self._counts = np.zeros(7, np.int64)
        self._snapshot: tuple[bytes, MetricsSnapshot] | None = None  # (the counters it was computed from, the snapshot)
        self._thresholds = np.array([PRED_FREE_BELOW, PRED_OBSTACLE_ABOVE, OCCUPIED_IOU_THRESHOLD], np.float32)

    def reset(self, observed: np.ndarray, predicted: np.ndarray) -> None:
        """Recount everything from full maps (start of an episode)."""
        self._state[...] = 0
        self._counts[:] = 0
        self.update_window((0, self.shape[0], 0, self.shape[1]), observed, predicted)

    def on_belief_change(self, change: BeliefChange) -> None:
        """Belief subscriber: recount the changed cells (after a scan exactly the newly observed ones, after a
        prediction its window)."""
        belief = change.belief
        if change.new_cells is not None:
            self.update_cells(change.new_cells, belief.observed, belief.predicted)
        else:
            self.update_window(tuple(change.window), belief.observed, belief.predicted)

    def update_window(self, window: tuple[int, int, int, int], observed: np.ndarray, predicted: np.ndarray) -> None:
        """Update the counters for every cell of the half-open window (r0, r1, c0, c1)."""
        r0, r1, c0, c1 = _clipped(window, self.shape)
        if r1 > r0 and c1 > c0:
            _recount_window(r0, r1, c0, c1, observed, predicted, self._cell_sets, self._state, self._counts,
                            self._thresholds)

    def update_cells(self, flat_indices: np.ndarray, observed: np.ndarray, predicted: np.ndarray) -> None:
        """Update the counters for the given flat cell indices (``row * W + col``) of the maps."""
        idx = np.asarray(flat_indices, dtype=np.int64)
        if idx.size:
            if idx.min() < 0 or idx.max() >= self._state.size:
                raise IndexError(f"flat cell indices must lie in [0, {self._state.size}), got [{idx.min()}, {idx.max()}]")
            _recount_cells(idx, observed.reshape(-1), predicted.reshape(-1), self._cell_sets.reshape(-1),
                           self._state.reshape(-1), self._counts, self._thresholds)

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
        """The current measures (computed once per change of the counters: the env reads them twice a step)."""
        key = self._counts.tobytes()
        if self._snapshot is not None and self._snapshot[0] == key:
            return self._snapshot[1]
        c = self.counts()
        snapshot = MetricsSnapshot(
            coverage=_ratio(c.observed_cells, c.coverage_cells),
            map_coverage=_ratio(c.certain_cells, c.coverage_cells),
            map_accuracy=_ratio(c.correct_cells, c.certain_cells),
            correct_map_coverage=_ratio(c.correct_cells, c.coverage_cells),
            prediction_accuracy=_ratio(c.region_correct_cells, c.region_certain_cells),
            occupied_iou=_ratio(c.occupied_intersection_cells, c.occupied_union_cells),
        )
        self._snapshot = (key, snapshot)
        return snapshot


def _ratio(numerator: int, denominator: int) -> float:
    return numerator / denominator if denominator else 0.0


def _clipped(window: tuple[int, int, int, int], shape: tuple[int, int]) -> tuple[int, int, int, int]:
    r0, r1, c0, c1 = (int(v) for v in window)
    return max(r0, 0), min(r1, shape[0]), max(c0, 0), min(c1, shape[1])


# ---------------------------------------------------------------------- the counting kernels
# A cell's fixed sets (ExplorationMetrics._cell_sets) and counted sets (ExplorationMetrics._state), as bits.
# Bit k of the state (k = 0..6) says whether the cell counts in self._counts[k]; the expressions below use
# bitwise operators on 0/1 integers, not `and` / `or`, so that they compile without branches.
_IN_C, _IN_R, _GT_OCC_IN_R = 1, 2, 4


@numba.njit(cache=True, nogil=True, inline="always")
def _cell_state(code, p, sets, free_below, obstacle_above, occupied_from):
    """The state bits of one cell (the seven counted sets it belongs to) from its observed code and probability."""
    unobserved = int(code == UNKNOWN)
    fused_free = (unobserved & int(p < free_below)) | int(code == FREE)
    fused_obst = (unobserved & int(p > obstacle_above)) | int(code == OCCUPIED)
    fused_occ = (unobserved & int(p >= occupied_from)) | int(code == OCCUPIED)
    in_c = sets & _IN_C
    in_r = (sets >> 1) & 1
    gt_occ = (sets >> 2) & 1
    certain = fused_free | fused_obst
    right = (gt_occ & fused_obst) | ((1 - gt_occ) & fused_free)
    return ((1 - unobserved) & in_c | (certain & in_c) << 1 | (certain & in_c & right) << 2 | (certain & in_r) << 3
            | (certain & in_r & right) << 4 | (fused_occ & in_r) << 5 | (fused_occ & in_r & gt_occ) << 6)


@numba.njit(cache=True, nogil=True, inline="always")
def _with_change(d, new, old):
    """The seven count changes ``d`` plus those of one cell going from state ``old`` to ``new``."""
    return ((d[0] + (new & 1) - (old & 1)), d[1] + ((new >> 1) & 1) - ((old >> 1) & 1),
            d[2] + ((new >> 2) & 1) - ((old >> 2) & 1), d[3] + ((new >> 3) & 1) - ((old >> 3) & 1),
            d[4] + ((new >> 4) & 1) - ((old >> 4) & 1), d[5] + ((new >> 5) & 1) - ((old >> 5) & 1),
            d[6] + ((new >> 6) & 1) - ((old >> 6) & 1))


@numba.njit(cache=True, nogil=True, inline="always")
def _add_changes(counts, d):
    for k in range(7):
        counts[k] += d[k]


@numba.njit(cache=True, nogil=True)
def _recount_window(r0, r1, c0, c1, observed, predicted, cell_sets, state, counts, thresholds):
    """Recount every cell of a window; adds the change to ``counts``. The inner loop runs over contiguous row
    slices so that it vectorises."""
    d = (0, 0, 0, 0, 0, 0, 0)
    free_below, obstacle_above, occupied_from = thresholds[0], thresholds[1], thresholds[2]
    for r in range(r0, r1):
        codes, probabilities, sets, states = observed[r, c0:c1], predicted[r, c0:c1], cell_sets[r, c0:c1], state[r, c0:c1]
        for j in range(codes.shape[0]):
            old = np.int64(states[j])
            new = _cell_state(codes[j], probabilities[j], np.int64(sets[j]), free_below, obstacle_above, occupied_from)
            states[j] = new
            d = _with_change(d, new, old)
    _add_changes(counts, d)


@numba.njit(cache=True, nogil=True)
def _recount_cells(flat_indices, observed, predicted, cell_sets, state, counts, thresholds):
    """Recount the cells at the given flat indices (all maps flattened); adds the change to ``counts``."""
    d = (0, 0, 0, 0, 0, 0, 0)
    free_below, obstacle_above, occupied_from = thresholds[0], thresholds[1], thresholds[2]
    for k in range(flat_indices.shape[0]):
        o = flat_indices[k]
        old = np.int64(state[o])
        new = _cell_state(observed[o], predicted[o], np.int64(cell_sets[o]), free_below, obstacle_above, occupied_from)
        state[o] = new
        d = _with_change(d, new, old)
    _add_changes(counts, d)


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
