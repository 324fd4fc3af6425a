"""The ``oracle`` predictor: the ground truth inside the window, to measure how fast a planner could be.

For benchmarks only, never a default: it reads the map the robot is exploring, which no real
predictor can. The env hands it the ground-truth window before each prediction (it checks
:attr:`OraclePredictor.needs_ground_truth`, which also makes a predictor benchmark-only:
:func:`senseexpo_gym.predictors.registry.is_benchmark_only`), and every result that used it says so:
the evaluation loop adds ``@oracle`` (``@oracle-map``) to the policy name of each such episode and
names the predictor in its summary row (``senseexpo_gym.evaluation.predictor_identity``).

Ground truth to probability: FREE -> 0.0, OCCUPIED -> 1.0, and UNKNOWN ground-truth cells (the
outside of the building, which the robot can neither enter nor see through) -> 1.0; cells off
the map -> 1.0 (the env never fuses them).
"""

from __future__ import annotations

import numpy as np

from senseexpo_gym.core.belief import window_bounds
from senseexpo_gym.core.grid import FREE
from senseexpo_gym.errors import PredictorError
from senseexpo_gym.predictors.base import Predictor

ORACLE_NAME = "oracle"
#: The whole-map oracle: the env fuses the ground truth of the whole map at every prediction.
ORACLE_MAP_NAME = "oracle-map"


def ground_truth_window(cells: np.ndarray, centre_rc: tuple[int, int], side_cells: int, out: np.ndarray | None = None) -> np.ndarray:
    """The (S, S) ground-truth occupancy around ``centre_rc``: 1 where not FREE or off the map, else 0.

    The same window as the predictor input, and the label the shipped predictors were trained
    on (``research/dataset.py`` writes its labels with it). Writes into ``out`` (float32, or
    uint8 for dataset labels) when given, else returns a new float32 array.
    """
    if out is None:
        out = np.empty((side_cells, side_cells), dtype=np.float32)
    out.fill(1)
    on_map, in_window = window_bounds(cells.shape, centre_rc, side_cells)
    if not on_map.is_empty:
        out[in_window.slices] = cells[on_map.slices] != FREE
    return out


class OraclePredictor(Predictor):
    """Returns the ground truth of the window the env set with :meth:`set_truth_window` (batch of one)."""

    name = ORACLE_NAME
    #: The env passes the ground-truth window to predictors that set this (no real predictor does).
    needs_ground_truth = True

    def __init__(self) -> None:
        self._truth: np.ndarray | None = None

    def set_truth_window(self, truth: np.ndarray) -> None:
        """The ground-truth occupancy (S, S) of the next window to predict (see :func:`ground_truth_window`)."""
        self._truth = np.asarray(truth, dtype=np.float32)

    def predict(self, windows: np.ndarray) -> np.ndarray:
        if self._truth is None:
            raise PredictorError("the oracle predictor needs the env to set its ground-truth window first "
                                 "(it only works as an env's predictor, for benchmarks)")
        if windows.ndim != 4 or windows.shape[0] != 1 or windows.shape[2:] != self._truth.shape:
            raise PredictorError(f"the oracle predictor predicts one window of shape {self._truth.shape}, "
                                 f"got input of shape {windows.shape}")
        truth, self._truth = self._truth, None  # one truth window serves exactly one prediction
        return truth[None].copy()


class WholeMapOraclePredictor(OraclePredictor):
    """The oracle over the whole map: what a perfect *global* predictor would give a planner.

    The env hands it the ground truth of a window covering the whole map (:attr:`whole_map`), so
    every unobserved cell, not only those near the robot, carries its true occupancy. Benchmarks only.
    """

    name = ORACLE_MAP_NAME
    #: The env predicts a window covering the whole map for predictors that set this.
    whole_map = True
