"""Predictors by name: built-ins, third-party entry points, checkpoint paths, or instances.

Third-party packages register a predictor factory (a callable returning a
:class:`~senseexpo_gym.predictors.base.Predictor`) under the entry-point group
``senseexpo_gym.predictors``, e.g. in their ``pyproject.toml``::

    [project.entry-points."senseexpo_gym.predictors"]
    my-model = "my_package.predictor:make_my_predictor"
"""

from __future__ import annotations

from importlib.metadata import entry_points
from pathlib import Path
from typing import Callable

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.predictors.base import Predictor
from senseexpo_gym.predictors.heuristic import SmoothingPredictor, UniformPredictor
from senseexpo_gym.predictors.oracle import ORACLE_MAP_NAME, ORACLE_NAME, OraclePredictor, WholeMapOraclePredictor

ENTRY_POINT_GROUP = "senseexpo_gym.predictors"
CHECKPOINT_SUFFIXES = (".pt", ".pth", ".ckpt")

_BUILTIN: dict[str, Callable[[], Predictor]] = {
    "none": UniformPredictor,
    "smoothing": SmoothingPredictor,
    ORACLE_NAME: OraclePredictor,  # benchmarks only: reads the ground truth (see predictors/oracle.py)
    ORACLE_MAP_NAME: WholeMapOraclePredictor,  # benchmarks only: the ground truth of the whole map
}


def _load_calibrated(name: str) -> Predictor:
    """A shipped checkpoint with the temperature fitted on kth-val (``senseexpo_gym.predictors.calibrated``)."""
    from senseexpo_gym.predictors.calibrated import load_calibrated

    return load_calibrated(name)


#: The shipped checkpoints with temperature scaling (``sigmoid(logits / T)``, T fitted on kth-val training floors).
CALIBRATED_PREDICTORS = ("senseexpo-s-calibrated", "unet-s-calibrated", "lama-s-calibrated")
for _calibrated_name in CALIBRATED_PREDICTORS:
    _BUILTIN[_calibrated_name] = lambda n=_calibrated_name: _load_calibrated(n)


def register_predictor(name: str, factory: Callable[[], Predictor]) -> None:
    """Make ``make_predictor(name)`` build a predictor with ``factory()``."""
    if not name or not isinstance(name, str):
        raise ConfigError(f"predictor name must be a non-empty string, got {name!r}")
    _BUILTIN[name] = factory


def registered_predictors() -> list[str]:
    """Names accepted by :func:`make_predictor` (built-in and entry points)."""
    return sorted(set(_BUILTIN) | {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})


def is_benchmark_only(spec: object) -> bool:
    """Whether a predictor spec reads the ground truth (``needs_ground_truth``: the oracles), so is for benchmarks only.

    The one definition: a :class:`Predictor` instance or a registered name whose class sets
    ``needs_ground_truth``; a list / tuple when any member does. Checkpoint paths and entry
    points are real predictors (an entry point is not loaded to ask).
    """
    if isinstance(spec, (list, tuple)):
        return any(is_benchmark_only(member) for member in spec)
    if isinstance(spec, str):
        spec = _BUILTIN.get(spec)
    return bool(getattr(spec, "needs_ground_truth", False))


def benchmark_only_predictors() -> list[str]:
    """The registered predictor names that are for benchmarks only (:func:`is_benchmark_only`): ``oracle``, ``oracle-map``."""
    return sorted(name for name in _BUILTIN if is_benchmark_only(name))


def make_predictor(spec: str | Path | Predictor) -> Predictor:
    """Resolve a predictor spec: an instance (returned as is), a registered name, or a checkpoint path."""
    if isinstance(spec, Predictor):
        return spec
    if isinstance(spec, Path) or (isinstance(spec, str) and spec.endswith(CHECKPOINT_SUFFIXES)):
        from senseexpo_gym.predictors.torch_predictor import TorchPredictor

        return TorchPredictor.from_checkpoint(spec)
    if isinstance(spec, str):
        if spec in _BUILTIN:
            return _BUILTIN[spec]()
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            if ep.name == spec:
                predictor = ep.load()()
                if not isinstance(predictor, Predictor):
                    raise ConfigError(f"entry point {spec!r} ({ep.value}) returned {type(predictor).__name__}, not a Predictor")
                return predictor
        raise ConfigError(f"unknown predictor {spec!r}; registered: {registered_predictors()} (or pass a checkpoint path / Predictor instance)")
    raise ConfigError(f"predictor must be a name, a checkpoint path or a Predictor instance, got {type(spec).__name__}")
