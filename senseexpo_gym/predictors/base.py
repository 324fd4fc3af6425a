"""The ``Predictor`` interface: a batch of 3-channel local windows in, occupancy probabilities out.

Input encoding (the paper's): ``windows`` is float32 of shape (N, 3, S, S) with binary
channels 0 = observed free, 1 = uncertain (neither free nor obstacle), 2 = observed
obstacle; exactly one channel is 1 in every cell. Output: float32 (N, S, S) with the
probability in [0, 1] that each cell is occupied. A user's own model subclasses
:class:`Predictor` and implements :meth:`Predictor.predict`.
"""

from __future__ import annotations

import abc

import numpy as np

from senseexpo_gym.errors import PredictorError

FREE_CHANNEL, UNCERTAIN_CHANNEL, OBSTACLE_CHANNEL = 0, 1, 2


class Predictor(abc.ABC):
    """Predicts occupancy probabilities for local observation windows."""

    #: Registered name of the predictor, used in logs and results.
    name: str = "predictor"

    @abc.abstractmethod
    def predict(self, windows: np.ndarray) -> np.ndarray:
        """Map (N, 3, S, S) binary float32 windows to (N, S, S) float32 occupancy probabilities."""

    def __call__(self, windows: np.ndarray) -> np.ndarray:
        """Run :meth:`predict` and validate what it returns (shape, dtype, range)."""
        return check_prediction(self.predict(windows), windows, self.name)


def check_prediction(probabilities: object, windows: np.ndarray, name: str = "predictor") -> np.ndarray:
    """Return ``probabilities`` as float32 (N, S, S), or raise :class:`PredictorError` naming what is wrong."""
    n, _, h, w = windows.shape
    if not isinstance(probabilities, np.ndarray):
        raise PredictorError(f"predictor {name!r} returned {type(probabilities).__name__}, expected a numpy array of shape {(n, h, w)}")
    if probabilities.shape != (n, h, w):
        raise PredictorError(f"predictor {name!r} returned shape {probabilities.shape}, expected {(n, h, w)}")
    if not np.issubdtype(probabilities.dtype, np.floating):
        raise PredictorError(f"predictor {name!r} returned dtype {probabilities.dtype}, expected a float dtype (probabilities in [0, 1])")
    if not np.all(np.isfinite(probabilities)):
        raise PredictorError(f"predictor {name!r} returned NaN or infinite values")
    lo, hi = float(probabilities.min()), float(probabilities.max())
    if lo < 0.0 or hi > 1.0:
        raise PredictorError(f"predictor {name!r} returned values in [{lo:.4g}, {hi:.4g}], outside [0, 1]")
    return probabilities.astype(np.float32, copy=False)
