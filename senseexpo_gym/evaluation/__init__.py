"""The common evaluation loop: run policies on maps, store episodes, tables of time-to-coverage, figures.

Command line: ``senseexpo-bench`` (:func:`senseexpo_gym.evaluation.cli.main`).
"""

from senseexpo_gym.evaluation.results import (
    COVERAGE_THRESHOLDS, SCHEMA_VERSION, TERMINATIONS, EpisodeKey, EpisodeRecord, EpisodeSummary, EvaluationResult,
)
from senseexpo_gym.evaluation.runner import (
    EvaluationConfig, MapSpec, PolicySpec, collection_maps, evaluate, parse_map_spec, procedural_maps, run_episode,
)

__all__ = [
    "COVERAGE_THRESHOLDS", "SCHEMA_VERSION", "TERMINATIONS", "EpisodeKey", "EpisodeRecord", "EpisodeSummary",
    "EvaluationResult", "EvaluationConfig", "MapSpec", "PolicySpec", "collection_maps", "evaluate", "parse_map_spec",
    "procedural_maps", "run_episode",
]
