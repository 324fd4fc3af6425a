"""Map predictors as the env runs them: the ``Predictor`` interface, non-learned defaults, learned networks, the registry.

Tools that make and judge predictors (datasets, training, metrics, calibration fitting, CLIs) live in
:mod:`senseexpo_gym.research`, which this package never imports.
"""

from senseexpo_gym.predictors.base import Predictor, check_prediction
from senseexpo_gym.predictors.heuristic import SmoothingPredictor, UniformPredictor
from senseexpo_gym.predictors.registry import (
    benchmark_only_predictors, is_benchmark_only, make_predictor, register_predictor, registered_predictors,
)
from senseexpo_gym.predictors import pretrained as _pretrained  # noqa: F401  registers "senseexpo-s", "unet-s"

__all__ = ["Predictor", "check_prediction", "SmoothingPredictor", "UniformPredictor", "make_predictor", "register_predictor", "registered_predictors",
           "is_benchmark_only", "benchmark_only_predictors"]
