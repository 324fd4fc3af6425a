"""The common evaluation loop: run policies on maps, store episodes, tables of time-to-coverage, figures.

Episodes run on an executor (:mod:`~senseexpo_gym.evaluation.executor`: local processes or Ray);
parameter grids expand into policies in :mod:`~senseexpo_gym.evaluation.sweep`.
Command line: ``senseexpo-bench`` (:func:`senseexpo_gym.evaluation.cli.main`).
"""

from senseexpo_gym.evaluation.executor import EpisodeExecutor, LocalProcessExecutor, RayExecutor, make_executor
from senseexpo_gym.evaluation.results import (
    COVERAGE_THRESHOLDS, SCHEMA_VERSION, TERMINATIONS, EpisodeKey, EpisodeRecord, EpisodeSummary, EvaluationResult,
)
from senseexpo_gym.evaluation.runner import (
    EvaluationConfig, MapSpec, PolicySpec, collection_maps, evaluate, parse_map_spec, procedural_maps, run_episode,
)
from senseexpo_gym.evaluation.learned import policy_spec
from senseexpo_gym.evaluation.sweep import Sweep, expand_grid, load_sweep

__all__ = [
    "COVERAGE_THRESHOLDS", "SCHEMA_VERSION", "TERMINATIONS", "EpisodeKey", "EpisodeRecord", "EpisodeSummary",
    "EvaluationResult", "EvaluationConfig", "MapSpec", "PolicySpec", "collection_maps", "evaluate", "parse_map_spec",
    "procedural_maps", "run_episode", "EpisodeExecutor", "LocalProcessExecutor", "RayExecutor", "make_executor",
    "Sweep", "expand_grid", "load_sweep", "policy_spec",
]
