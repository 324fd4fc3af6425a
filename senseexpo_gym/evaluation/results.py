"""The evaluation result schema: one JSON file per finished episode, tidy rows, summaries and the ratio table.

Schema (``SCHEMA_VERSION`` = 3), one file ``<out>/episodes/<episode_id>.json`` per episode::

    {
      "schema_version": 3,
      "key": {"policy": str, "map": str, "dataset": str, "start": int | null, "seed": int},
      "fingerprint": str,          # hash of everything that defines the episode (resume check)
      "provenance": {"code": str, "env": str, "policy": str, "checkpoints": str},  # the fingerprint's part hashes
      "predictors": {"env_predictor": str, "env_predictor_sha256": str,       # what the env and the policy predicted
                     "policy_predictors": str, "policy_predictors_sha256": str},  # with (PREDICTOR_COLUMNS)
      "termination": str,          # one of TERMINATIONS
      "error": str | null,         # "ExceptionType: message" when termination == "error"
      "max_steps": int,
      "trace": {                   # column-oriented, one entry per time step T = 0 .. steps
        "T": [int],
        "coverage": [float],       # observed coverage; the measures are those of senseexpo_gym.metrics
        "map_coverage": [float], "map_accuracy": [float], "correct_map_coverage": [float],
        "prediction_accuracy": [float], "occupied_iou": [float], "path_length_m": [float],
        "step_wall_s": [float]     # wall-clock seconds of the step (policy act + env step; T=0: reset)
      },
      "trajectory": {              # where the robot went and what it aimed at (Trajectory)
        "x_m": [float], "y_m": [float], "heading_rad": [float],   # pose per trace step, rounded to 0.1 mm / 0.1 mrad
        "goals": {"T": [int], "row": [int], "col": [int], "source": [str]}  # each goal, with the step it was chosen
      },
      "setup": {                   # what re-simulates the episode (senseexpo_gym.evaluation.replay)
        "env_id": str, "env_kwargs": {...}, "policy": {"name": str, "base_policy": str | null, "overrides": {...}},
        "factory": str | null      # qualified name of a factory-built policy (not re-simulated)
      },
      "summary": {...}             # see EpisodeSummary
    }

Version 3 adds ``trajectory`` and ``setup``; version 2 files still load (both None), so old results keep
their tables, and resume recomputes them only when their fingerprint no longer matches.

Version 2 (schema 1 had ``predicted_coverage``, now ``map_coverage``) adds map accuracy, correct
map coverage and the time to each map-coverage threshold; files of a version not in
``READABLE_SCHEMA_VERSIONS`` are refused with a clear error (:meth:`EpisodeRecord.from_json`, :meth:`EvaluationResult.load`) and rerun by
:func:`~senseexpo_gym.evaluation.runner.evaluate`.

``predictors`` (see :mod:`senseexpo_gym.evaluation.predictor_identity`) came after version 2 without a version
change: a file without it still loads, its columns filled from the run's stored ``run.json`` where that names the
predictor (:meth:`EvaluationResult.load`; hashes stay empty, the file's content then is not known) or from the
current job when :func:`~senseexpo_gym.evaluation.runner.evaluate` reuses it (the fingerprint match guarantees
the same predictors and checkpoint contents), else empty.

Terminations: ``exploration_complete`` (the env found no open frontier region, :mod:`senseexpo_gym.core.completion`),
``coverage_target`` (the env's coverage target was reached), ``max_steps`` (truncated), ``error`` (the
policy or the env raised; the trace holds the steps done). ``policy_done`` (the policy found no goal
left) only appears in results of versions before the env alone decided the end of exploration.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from senseexpo_gym.atomic import atomic_write, atomic_write_bytes
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.metrics import METRIC_NAMES

SCHEMA_VERSION = 3
#: Episode files of these versions load (version 2 has no trajectory and no setup).
READABLE_SCHEMA_VERSIONS = (2, 3)
#: Decimals the trajectory's poses keep (0.1 mm, 0.1 mrad): compact files, and a re-simulation compares equal.
POSE_DECIMALS = 4
TERMINATIONS = ("exploration_complete", "coverage_target", "policy_done", "max_steps", "error")
COVERAGE_THRESHOLDS = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99)
#: Per-step trace columns: T, every measure of :mod:`senseexpo_gym.metrics`, distance and wall-clock.
TRACE_COLUMNS = ("T", *METRIC_NAMES, "path_length_m", "step_wall_s")
#: The two coverage measures time-to-coverage is reported for: label -> (trace column, EpisodeSummary field).
COVERAGE_MEASURES = {
    "observed_coverage": ("coverage", "time_to_coverage"),
    "map_coverage": ("map_coverage", "time_to_map_coverage"),
}
#: Short suffix of each measure in the flattened summary columns (``T_to_50pct_observed`` ...).
MEASURE_SUFFIX = {"observed_coverage": "observed", "map_coverage": "map"}
EPISODES_FOLDER = "episodes"
#: Summary columns naming the predictors of an episode (:mod:`senseexpo_gym.evaluation.predictor_identity`): the env's
#: predictor and the policy's (its own, else the env's), each with its checkpoint's content SHA-256 ("" when no file).
PREDICTOR_COLUMNS = ("env_predictor", "env_predictor_sha256", "policy_predictors", "policy_predictors_sha256")
#: Joins the members of an ensemble (and their hashes) in one predictor column.
PREDICTOR_SEPARATOR = ";"
#: What tells two runs of a policy apart when summaries are merged (:func:`merge_summary_rows`).
RUN_IDENTITY_COLUMNS = ("policy", *PREDICTOR_COLUMNS)


@dataclass(frozen=True)
class EpisodeKey:
    """What identifies an episode: policy, map (and its dataset), published start index (None = env default), seed."""

    policy: str
    map: str
    dataset: str
    start: int | None
    seed: int

    @property
    def episode_id(self) -> str:
        """A file-system-safe unique name."""
        start = "default" if self.start is None else str(self.start)
        raw = f"{self.policy}__{self.dataset}-{self.map}__start-{start}__seed-{self.seed}"
        return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in raw)


@dataclass(frozen=True)
class EpisodeSummary:
    """Per-episode figures (fractions in [0, 1] as defined in :mod:`senseexpo_gym.metrics`, T in env steps).

    Attributes:
        steps: the last time step T of the episode.
        time_to_coverage: threshold (as a string, "0.5" ...) -> first T with *observed* coverage >= it, None if never.
        time_to_map_coverage: the same for *map* coverage (observed or predicted certain).
        final_coverage / final_map_coverage / final_map_accuracy / final_correct_map_coverage /
            final_prediction_accuracy / final_occupied_iou: the measures at the last step.
        coverage_auc / map_coverage_auc: mean observed / map coverage over T = 0 .. max_steps, the last
            value held after an early end (so episodes that finish early are not penalised and all
            share the same horizon).
        path_length_m: distance driven. wall_s: wall-clock of the whole episode.
        mean_step_wall_s: mean wall-clock per step (policy act + env step).
    """

    steps: int
    time_to_coverage: dict[str, int | None]
    time_to_map_coverage: dict[str, int | None]
    final_coverage: float
    final_map_coverage: float
    final_map_accuracy: float
    final_correct_map_coverage: float
    final_prediction_accuracy: float
    final_occupied_iou: float
    coverage_auc: float
    map_coverage_auc: float
    path_length_m: float
    wall_s: float
    mean_step_wall_s: float


@dataclass
class Trajectory:
    """The robot's pose at every trace step (world metres, radians) and each goal with the step T it was chosen at.

    ``goals`` holds ``(T, row, col, source)``: the goal cell and its ``FrontierGoal.source``.
    """

    x_m: list[float] = field(default_factory=list)
    y_m: list[float] = field(default_factory=list)
    heading_rad: list[float] = field(default_factory=list)
    goals: list[tuple[int, int, int, str]] = field(default_factory=list)

    def add_pose(self, x_m: float, y_m: float, heading_rad: float) -> None:
        self.x_m.append(round(float(x_m), POSE_DECIMALS))
        self.y_m.append(round(float(y_m), POSE_DECIMALS))
        self.heading_rad.append(round(float(heading_rad), POSE_DECIMALS))

    def add_goal(self, step: int, row: int, col: int, source: str) -> None:
        self.goals.append((int(step), int(row), int(col), str(source)))

    def goal_at(self, step: int) -> tuple[int, int, int, str] | None:
        """The goal held at step ``step`` (the last one chosen at or before it), None before the first."""
        held = None
        for goal in self.goals:
            if goal[0] > step:
                break
            held = goal
        return held

    def to_json(self) -> dict[str, Any]:
        columns = list(zip(*self.goals)) if self.goals else [[], [], [], []]
        return {"x_m": self.x_m, "y_m": self.y_m, "heading_rad": self.heading_rad,
                "goals": {name: list(values) for name, values in zip(("T", "row", "col", "source"), columns)}}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "Trajectory":
        goals = data["goals"]
        return cls([float(v) for v in data["x_m"]], [float(v) for v in data["y_m"]], [float(v) for v in data["heading_rad"]],
                   [(int(t), int(r), int(c), str(s)) for t, r, c, s in zip(goals["T"], goals["row"], goals["col"], goals["source"])])


@dataclass
class EpisodeRecord:
    """One finished episode: key, why it ended, the per-step trace and the summary."""

    key: EpisodeKey
    fingerprint: str
    termination: str
    max_steps: int
    trace: dict[str, list]
    error: str | None = None
    summary: EpisodeSummary | None = None
    provenance: dict[str, str] | None = None
    predictors: dict[str, str] | None = None
    trajectory: Trajectory | None = None
    setup: dict[str, Any] | None = None
    #: Replay files the worker rendered as it ran the episode ({format: content}); not stored in the episode file.
    media: dict[str, bytes] | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.termination not in TERMINATIONS:
            raise ConfigError(f"episode termination {self.termination!r} is not one of {TERMINATIONS}")
        if self.summary is None:
            self.summary = summarise(self.trace, self.max_steps)

    def to_json(self) -> dict[str, Any]:
        return {
            "schema_version": SCHEMA_VERSION,
            "key": asdict(self.key),
            "fingerprint": self.fingerprint,
            "provenance": self.provenance,
            "predictors": self.predictors,
            "termination": self.termination,
            "error": self.error,
            "max_steps": self.max_steps,
            "trace": self.trace,
            "trajectory": self.trajectory.to_json() if self.trajectory is not None else None,
            "setup": self.setup,
            "summary": asdict(self.summary),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any], where: str = "episode file") -> "EpisodeRecord":
        if data.get("schema_version") not in READABLE_SCHEMA_VERSIONS:
            raise ConfigError(f"{where}: schema_version {data.get('schema_version')!r}, this library reads "
                              f"{' and '.join(map(str, READABLE_SCHEMA_VERSIONS))} (see the senseexpo_gym.evaluation.results "
                              "docstring); rerun the evaluation to regenerate it")
        try:
            return cls(
                key=EpisodeKey(**data["key"]),
                fingerprint=data["fingerprint"],
                termination=data["termination"],
                max_steps=int(data["max_steps"]),
                trace={c: list(data["trace"][c]) for c in TRACE_COLUMNS},
                error=data.get("error"),
                summary=EpisodeSummary(**data["summary"]),
                provenance=data.get("provenance"),
                predictors=_predictor_fields(data.get("predictors")),
                trajectory=Trajectory.from_json(data["trajectory"]) if data.get("trajectory") is not None else None,
                setup=data.get("setup"),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: malformed episode record ({exc})") from exc


def _predictor_fields(stored: Any) -> dict[str, str] | None:
    """The stored ``predictors`` of an episode file as :data:`PREDICTOR_COLUMNS` strings (None when absent: an older file)."""
    if stored is None:
        return None
    if not isinstance(stored, dict):
        raise TypeError(f"'predictors' is {type(stored).__name__}, expected an object")
    return {column: str(stored.get(column) or "") for column in PREDICTOR_COLUMNS}


def summarise(trace: dict[str, list], max_steps: int, thresholds: Sequence[float] = COVERAGE_THRESHOLDS) -> EpisodeSummary:
    """The :class:`EpisodeSummary` of a trace (see its attributes for the definitions)."""
    steps = trace["T"]
    if not steps:
        never = {str(t): None for t in thresholds}
        return EpisodeSummary(0, never, dict(never), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    horizon = max(int(max_steps), int(steps[-1]))

    def time_to(values: list) -> dict[str, int | None]:
        return {str(th): next((int(t) for t, v in zip(steps, values) if v >= th), None) for th in thresholds}

    def held_mean(values: list) -> float:
        return float((sum(values) + values[-1] * (horizon - int(steps[-1]))) / (horizon + 1))

    wall = trace["step_wall_s"]
    return EpisodeSummary(
        steps=int(steps[-1]),
        time_to_coverage=time_to(trace["coverage"]),
        time_to_map_coverage=time_to(trace["map_coverage"]),
        final_coverage=float(trace["coverage"][-1]),
        final_map_coverage=float(trace["map_coverage"][-1]),
        final_map_accuracy=float(trace["map_accuracy"][-1]),
        final_correct_map_coverage=float(trace["correct_map_coverage"][-1]),
        final_prediction_accuracy=float(trace["prediction_accuracy"][-1]),
        final_occupied_iou=float(trace["occupied_iou"][-1]),
        coverage_auc=held_mean(trace["coverage"]),
        map_coverage_auc=held_mean(trace["map_coverage"]),
        path_length_m=float(trace["path_length_m"][-1]),
        wall_s=float(sum(wall)),
        mean_step_wall_s=float(sum(wall[1:]) / max(len(wall) - 1, 1)),
    )


@dataclass
class ResumeReport:
    """What :func:`~senseexpo_gym.evaluation.runner.evaluate` did with stored episodes.

    ``reused``: loaded, fingerprint matching; ``new``: no stored file; ``stale``: stored with another
    fingerprint and recomputed, ``recomputed`` counting each provenance part that differed
    (``code``, ``env``, ``policy``, ``checkpoints``); ``retried_errors``: stored failures rerun.
    """

    reused: int = 0
    new: int = 0
    stale: int = 0
    retried_errors: int = 0
    recomputed: dict[str, int] = field(default_factory=dict)

    def describe(self) -> str:
        """One line for the CLI, e.g. ``12 episodes reused, 3 new, 4 recomputed (checkpoints changed: 4)``."""
        text = f"{self.reused} episodes reused, {self.new} new, {self.stale} recomputed"
        if self.recomputed:
            text += " (" + ", ".join(f"{part} changed: {count}" for part, count in sorted(self.recomputed.items())) + ")"
        if self.retried_errors:
            text += f", {self.retried_errors} failed episodes retried"
        return text


# ---------------------------------------------------------------------- storage
def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as JSON atomically (never a half-written file; see :mod:`senseexpo_gym.atomic`)."""
    atomic_write_bytes(path, json.dumps(data).encode())


def episode_path(out_dir: Path, key: EpisodeKey) -> Path:
    return Path(out_dir) / EPISODES_FOLDER / f"{key.episode_id}.json"


def save_episode(out_dir: Path, record: EpisodeRecord) -> Path:
    """Store one finished episode atomically; returns its path."""
    path = episode_path(out_dir, record.key)
    write_json_atomic(path, record.to_json())
    return path


def load_episode(path: Path) -> EpisodeRecord | None:
    """The record in ``path``, or None when it is missing, unreadable or of another schema version."""
    try:
        with open(path) as f:
            return EpisodeRecord.from_json(json.load(f), str(path))
    except (OSError, json.JSONDecodeError, ConfigError):
        return None


@dataclass
class EvaluationResult:
    """Every episode of an evaluation, with tidy row views, CSV export and the time-to-coverage ratio table."""

    episodes: list[EpisodeRecord] = field(default_factory=list)
    resume: ResumeReport | None = None

    @classmethod
    def load(cls, out_dir: str | os.PathLike) -> "EvaluationResult":
        """Every readable episode file under ``<out_dir>/episodes`` (sorted by episode id).

        Raises :class:`ConfigError` when a file holds another schema version (an older run: its
        tables would silently lose episodes otherwise); unreadable files are skipped. An older file
        without ``predictors`` gets them from ``run.json`` when that lists the episode (names only).
        """
        folder = Path(out_dir) / EPISODES_FOLDER
        records = []
        for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
            try:
                with open(path) as f:
                    data = json.load(f)
            except (OSError, json.JSONDecodeError):
                continue
            if isinstance(data, dict) and data.get("schema_version") not in READABLE_SCHEMA_VERSIONS:
                EpisodeRecord.from_json(data, str(path))  # raises the schema error
            records.append(load_episode(path))
        records = [r for r in records if r is not None]
        if any(r.predictors is None for r in records):  # older files: what the run's manifest tells
            listed, env_predictor, policies = _manifest_predictors(Path(out_dir))
            for record in records:
                if record.predictors is None and record.key.episode_id in listed:
                    record.predictors = _predictors_from_manifest(record, env_predictor, policies)
        return cls(records)

    def policies(self) -> list[str]:
        """The policy names, in the order of the episodes."""
        return _unique(e.key.policy for e in self.episodes)

    def datasets(self) -> list[str]:
        return _unique(e.key.dataset for e in self.episodes)

    def trace_rows(self) -> list[dict[str, Any]]:
        """One row per (episode, time step): key columns + :data:`TRACE_COLUMNS`."""
        rows = []
        for e in self.episodes:
            key = asdict(e.key)
            for i in range(len(e.trace["T"])):
                rows.append({**key, **{c: e.trace[c][i] for c in TRACE_COLUMNS}})
        return rows

    def summary_rows(self) -> list[dict[str, Any]]:
        """One row per episode: key columns, the :data:`PREDICTOR_COLUMNS`, termination, error and the flattened summary.

        Time to coverage becomes ``T_to_<pct>pct_observed`` (observed coverage) and
        ``T_to_<pct>pct_map`` (map coverage) columns, empty when never reached.
        """
        rows = []
        for e in self.episodes:
            summary = asdict(e.summary)
            times = {measure: summary.pop(field_name) for measure, (_, field_name) in COVERAGE_MEASURES.items()}
            predictors = e.predictors or {}
            row = {**asdict(e.key), **{c: predictors.get(c, "") for c in PREDICTOR_COLUMNS},
                   "termination": e.termination, "error": e.error or "", **summary}
            for measure, time_to in times.items():
                row.update({f"T_to_{int(round(float(t) * 100))}pct_{MEASURE_SUFFIX[measure]}": v for t, v in time_to.items()})
            rows.append(row)
        return rows

    def write_csv(self, out_dir: str | os.PathLike) -> tuple[Path, Path]:
        """``traces.csv`` and ``summaries.csv`` in ``out_dir`` (each written atomically)."""
        out = Path(out_dir)
        return _write_rows(out / "traces.csv", self.trace_rows()), _write_rows(out / "summaries.csv", self.summary_rows())

    def ratio_table(self, reference: str | None = None, thresholds: Sequence[float] = COVERAGE_THRESHOLDS,
                    measures: Sequence[str] = tuple(COVERAGE_MEASURES)) -> list[dict[str, Any]]:
        """Per dataset, coverage measure, threshold and policy: episodes that reached it, mean T, and the paired time ratio.

        ``measure`` is ``"observed_coverage"`` or ``"map_coverage"`` (:data:`COVERAGE_MEASURES`);
        ``coverage`` is the threshold. ``time_ratio`` is mean T(policy) / mean T(reference) over the
        episodes (same map, start and seed) where both reached the threshold; ``mean_paired_ratio``
        is the mean over those episodes of T(policy) / T(reference) (episodes where the reference
        took 0 steps are left out of it), so one long episode cannot dominate; ``reduction_pct`` =
        100 * (1 - time_ratio), the paper's "x % less time". ``reference`` defaults to
        ``nearest_frontier`` when present (:func:`default_reference`), else the first policy. Failed episodes (termination
        ``"error"``) are left out of every count and mean; ``errors`` counts them.
        """
        unknown = [m for m in measures if m not in COVERAGE_MEASURES]
        if unknown:
            raise ConfigError(f"ratio_table: unknown coverage measures {unknown}; known: {list(COVERAGE_MEASURES)}")
        policies = self.policies()
        if not policies:
            return []
        if reference is None:
            reference = default_reference(policies)
        rows = []
        for dataset in self.datasets():
            by_policy = {p: {(e.key.map, e.key.start, e.key.seed): e for e in self.episodes
                             if e.key.dataset == dataset and e.key.policy == p and e.termination != "error"} for p in policies}
            errors = {p: sum(e.key.dataset == dataset and e.key.policy == p and e.termination == "error" for e in self.episodes)
                      for p in policies}
            for measure in measures:
                field_name = COVERAGE_MEASURES[measure][1]

                def time_of(e: EpisodeRecord, t_key: str) -> int | None:
                    return getattr(e.summary, field_name).get(t_key)

                for threshold in thresholds:
                    t_key = str(threshold)
                    for policy in policies:
                        mine = by_policy[policy]
                        reached = [time_of(e, t_key) for e in mine.values()]
                        reached = [t for t in reached if t is not None]
                        paired = [(time_of(e, t_key), time_of(by_policy[reference][k], t_key))
                                  for k, e in mine.items() if k in by_policy.get(reference, {})]
                        paired = [(a, b) for a, b in paired if a is not None and b is not None]
                        ratio = (sum(a for a, _ in paired) / sum(b for _, b in paired)) if paired and sum(b for _, b in paired) > 0 else math.nan
                        per_episode = [a / b for a, b in paired if b > 0]
                        rows.append({
                            "dataset": dataset, "measure": measure, "coverage": threshold, "policy": policy, "reference": reference,
                            "reached": len(reached), "episodes": len(mine), "errors": errors[policy],
                            "mean_T": (sum(reached) / len(reached)) if reached else math.nan,
                            "paired_episodes": len(paired), "time_ratio": ratio,
                            "mean_paired_ratio": sum(per_episode) / len(per_episode) if per_episode else math.nan,
                            "reduction_pct": 100.0 * (1.0 - ratio) if not math.isnan(ratio) else math.nan,
                        })
        return rows

    def termination_table(self) -> list[dict[str, Any]]:
        """Per dataset and policy: how many episodes ended for each reason of :data:`TERMINATIONS`."""
        rows = []
        for dataset in self.datasets():
            for policy in self.policies():
                mine = [e for e in self.episodes if e.key.dataset == dataset and e.key.policy == policy]
                if mine:
                    rows.append({"dataset": dataset, "policy": policy, "episodes": len(mine),
                                 **{reason: sum(e.termination == reason for e in mine) for reason in TERMINATIONS}})
        return rows

    def write_ratio_table(self, out_dir: str | os.PathLike, reference: str | None = None) -> tuple[Path, Path]:
        """The ratio table as ``time_to_coverage.csv``, the termination counts as ``terminations.csv``,
        and both as markdown in ``time_to_coverage.md`` (all in ``out_dir``, written atomically).
        Returns the ratio CSV and the markdown paths."""
        rows = self.ratio_table(reference)
        out = Path(out_dir)
        csv_path = _write_rows(out / "time_to_coverage.csv", rows)
        _write_rows(out / "terminations.csv", self.termination_table())
        labels = {"observed_coverage": "observed", "map_coverage": "map"}
        lines = [
            "Time to coverage. *observed*: coverage-region cells observed; *map*: coverage-region cells whose fused",
            "class (observed, else predicted through the 0.10 / 0.90 thresholds) is certain (senseexpo_gym.metrics).",
            "",
            "*T ratio*: mean T / the reference's mean T over the paired episodes (both reached the level);",
            "*mean paired ratio*: the mean of the per-episode ratios over the same episodes.",
            "",
            "*reached*: of the episodes that did not fail; failed episodes (*errors*) are left out of every figure.",
            "",
            "| dataset | coverage measure | coverage | policy | reached | errors | mean T | T ratio vs reference | mean paired ratio | time reduction |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            ratio = "n/a" if math.isnan(r["time_ratio"]) else f"{r['time_ratio']:.3f} (vs {r['reference']}, {r['paired_episodes']} paired)"
            paired_mean = "n/a" if math.isnan(r["mean_paired_ratio"]) else f"{r['mean_paired_ratio']:.3f}"
            reduction = "n/a" if math.isnan(r["reduction_pct"]) else f"{r['reduction_pct']:.1f} %"
            mean_t = "n/a" if math.isnan(r["mean_T"]) else f"{r['mean_T']:.1f}"
            lines.append(f"| {r['dataset']} | {labels[r['measure']]} | {int(round(r['coverage'] * 100))} % | {r['policy']} | "
                         f"{r['reached']}/{r['episodes']} | {r['errors']} | {mean_t} | {ratio} | {paired_mean} | {reduction} |")
        lines += ["", "Episode terminations (counts per policy).", "",
                  "| dataset | policy | episodes | " + " | ".join(TERMINATIONS) + " |", "|---|---|---|" + "---|" * len(TERMINATIONS)]
        for r in self.termination_table():
            lines.append(f"| {r['dataset']} | {r['policy']} | {r['episodes']} | " + " | ".join(str(r[t]) for t in TERMINATIONS) + " |")
        md_path = out / "time_to_coverage.md"
        atomic_write_bytes(md_path, ("\n".join(lines) + "\n").encode())
        return csv_path, md_path


def default_reference(policies: Sequence[str]) -> str:
    """``nearest_frontier``, else the same marked with its predictor (``nearest_frontier@oracle``), else the first policy."""
    if "nearest_frontier" in policies:
        return "nearest_frontier"
    return next((p for p in policies if p.split("@")[0] == "nearest_frontier"), policies[0])


def _manifest_predictors(out_dir: Path) -> tuple[set[str], Any, dict[str, Any]]:
    """What ``run.json`` (the last run's manifest) tells of its episodes' predictors: its episode ids, the env's
    predictor override (None when the run left the env's default, which the manifest does not name) and each
    policy's overrides; nothing when there is no readable manifest."""
    try:
        with open(out_dir / "run.json") as f:
            manifest = json.load(f)
        return set(map(str, manifest["episodes"])), manifest["config"]["env_overrides"].get("predictor"), dict(manifest["policies"])
    except (OSError, json.JSONDecodeError, KeyError, TypeError, AttributeError, ValueError):
        return set(), None, {}


def predictor_label(spec: Any) -> str:
    """A predictor spec as a results column shows it: a name or path as given, an instance by its ``name``, "" for None;
    the members of an ensemble joined by :data:`PREDICTOR_SEPARATOR`."""
    if spec is None:
        return ""
    if isinstance(spec, (list, tuple)):
        return PREDICTOR_SEPARATOR.join(predictor_label(member) for member in spec)
    if isinstance(spec, (str, Path)):
        return str(spec)
    return str(getattr(spec, "name", type(spec).__name__))


def _predictors_from_manifest(record: "EpisodeRecord", env_predictor: Any, policies: dict[str, Any]) -> dict[str, str]:
    """The predictor columns of an older episode file from its run's manifest; hashes empty (the contents then are unknown)."""
    own = (policies.get(record.key.policy) or {}).get("predictor")
    return {"env_predictor": predictor_label(env_predictor), "env_predictor_sha256": "",
            "policy_predictors": predictor_label(own if own is not None else env_predictor), "policy_predictors_sha256": ""}


def merge_summary_rows(tables: Iterable[Sequence[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Rows of several ``summaries.csv`` tables as one table that keeps runs with different predictors apart.

    A *run* is a policy name with its :data:`PREDICTOR_COLUMNS` (predictor names and content hashes; a table
    written before those columns counts as empty ones). A later table replaces every row of a run found in an
    earlier one, and only of that run. When one policy name belongs to several runs, each of its rows is
    relabelled ``name@<env predictor>`` (``+<policy predictors>`` where they differ from the env's, ``unrecorded``
    for rows without the columns), then ``#<hash prefixes>`` where only the checkpoint contents differ (``#1``,
    ``#2`` ... where the hashes cannot tell them apart), so no table pairs or averages episodes of different runs
    under one name. The returned rows are copies.
    """
    runs: dict[tuple, list[dict[str, Any]]] = {}
    for rows in tables:
        fresh: dict[tuple, list[dict[str, Any]]] = {}
        for row in rows:
            full = {**row, **{c: str(row.get(c) or "") for c in PREDICTOR_COLUMNS}}
            fresh.setdefault(tuple(full[c] for c in RUN_IDENTITY_COLUMNS), []).append(full)
        runs.update(fresh)
    counts: dict[str, int] = {}
    for policy, *_ in runs:
        counts[policy] = counts.get(policy, 0) + 1
    labels = {run: run[0] if counts[run[0]] == 1 else _with_predictor_names(run) for run in runs}
    groups: dict[str, list[tuple]] = {}
    for run, label in labels.items():
        groups.setdefault(label, []).append(run)
    for label, group in groups.items():  # the same names (other checkpoint contents, or a name already so marked)
        if len(group) > 1:
            digests = [_hash_prefixes(run) for run in group]
            distinct = all(digests) and len(set(digests)) == len(digests)
            for i, run in enumerate(group):
                labels[run] = f"{label}#{digests[i] if distinct else i + 1}"
    return [{**row, "policy": labels[run]} for run, rows in runs.items() for row in rows]


def _hash_prefixes(run: tuple) -> str:
    """The first 8 hex digits of a run's env and (where other) policy checkpoint hashes, ``/``-joined ("" without any)."""
    _, _, env_sha, _, own_sha = run
    parts = [env_sha[:8]] + ([own_sha[:8]] if own_sha and own_sha != env_sha else [])
    return "/".join(parts).strip("/")


def _with_predictor_names(run: tuple) -> str:
    """``policy@<env predictor>[+<policy predictors>]`` of a run (``unrecorded`` without the columns), not repeating a mark."""
    policy, env, _, own, _ = run
    names = (env or "unrecorded") + ("" if own in ("", env) else f"+{own}")
    return policy if names in policy.split("@")[1:] else f"{policy}@{names}"


def _unique(values: Iterable[str]) -> list[str]:
    return list(dict.fromkeys(values))


def _write_rows(path: Path, rows: list[dict[str, Any]]) -> Path:
    """Write ``rows`` as CSV (header from the first row; an empty file for no rows), atomically."""

    def write(stream) -> None:
        text = io.TextIOWrapper(stream, encoding="utf-8", newline="")
        if rows:
            writer = csv.DictWriter(text, fieldnames=list(rows[0].keys()))
            writer.writeheader()
            writer.writerows(rows)
        text.flush()
        text.detach()  # leave the binary stream open for atomic_write's fsync

    return atomic_write(path, write)
