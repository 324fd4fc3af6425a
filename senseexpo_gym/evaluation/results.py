"""The evaluation result schema: one JSON file per finished episode, tidy rows, summaries and the ratio table.

Schema (``SCHEMA_VERSION`` = 1), one file ``<out>/episodes/<episode_id>.json`` per episode::

    {
      "schema_version": 1,
      "key": {"policy": str, "map": str, "dataset": str, "start": int | null, "seed": int},
      "fingerprint": str,          # hash of everything that defines the episode (resume check)
      "termination": str,          # one of TERMINATIONS
      "error": str | null,         # "ExceptionType: message" when termination == "error"
      "max_steps": int,
      "trace": {                   # column-oriented, one entry per time step T = 0 .. steps
        "T": [int], "coverage": [float], "predicted_coverage": [float],
        "prediction_accuracy": [float], "occupied_iou": [float], "path_length_m": [float],
        "step_wall_s": [float]     # wall-clock seconds of the step (policy act + env step; T=0: reset)
      },
      "summary": {...}             # see EpisodeSummary
    }

Terminations: ``exploration_complete`` (the env found no reachable frontier), ``coverage_target``
(the env's coverage target was reached), ``policy_done`` (the policy found no goal left),
``max_steps`` (truncated), ``error`` (the policy or the env raised; the trace holds the steps done).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from senseexpo_gym.atomic import atomic_write_bytes
from senseexpo_gym.errors import ConfigError

SCHEMA_VERSION = 1
TERMINATIONS = ("exploration_complete", "coverage_target", "policy_done", "max_steps", "error")
COVERAGE_THRESHOLDS = (0.5, 0.6, 0.7, 0.8, 0.9)
TRACE_COLUMNS = ("T", "coverage", "predicted_coverage", "prediction_accuracy", "occupied_iou", "path_length_m", "step_wall_s")
EPISODES_FOLDER = "episodes"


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
    """Per-episode figures (coverage fractions in [0, 1], T in env steps).

    Attributes:
        steps: the last time step T of the episode.
        time_to_coverage: threshold (as a string, "0.5" ...) -> first T with coverage >= it, None if never.
        final_coverage / final_predicted_coverage / final_accuracy / final_occupied_iou: values at the last step.
        coverage_auc: mean coverage over T = 0 .. max_steps, the last value held after an early end
            (so episodes that finish early are not penalised and all share the same horizon).
        path_length_m: distance driven. wall_s: wall-clock of the whole episode.
        mean_step_wall_s: mean wall-clock per step (policy act + env step).
    """

    steps: int
    time_to_coverage: dict[str, int | None]
    final_coverage: float
    final_predicted_coverage: float
    final_accuracy: float
    final_occupied_iou: float
    coverage_auc: float
    path_length_m: float
    wall_s: float
    mean_step_wall_s: float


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
            "termination": self.termination,
            "error": self.error,
            "max_steps": self.max_steps,
            "trace": self.trace,
            "summary": asdict(self.summary),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any], where: str = "episode file") -> "EpisodeRecord":
        if data.get("schema_version") != SCHEMA_VERSION:
            raise ConfigError(f"{where}: schema_version {data.get('schema_version')!r}, this library reads {SCHEMA_VERSION}")
        try:
            return cls(
                key=EpisodeKey(**data["key"]),
                fingerprint=data["fingerprint"],
                termination=data["termination"],
                max_steps=int(data["max_steps"]),
                trace={c: list(data["trace"][c]) for c in TRACE_COLUMNS},
                error=data.get("error"),
                summary=EpisodeSummary(**data["summary"]),
            )
        except (KeyError, TypeError) as exc:
            raise ConfigError(f"{where}: malformed episode record ({exc})") from exc


def summarise(trace: dict[str, list], max_steps: int, thresholds: Sequence[float] = COVERAGE_THRESHOLDS) -> EpisodeSummary:
    """The :class:`EpisodeSummary` of a trace (see its attributes for the definitions)."""
    steps, coverage = trace["T"], trace["coverage"]
    if not steps:
        return EpisodeSummary(0, {str(t): None for t in thresholds}, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    time_to = {}
    for threshold in thresholds:
        time_to[str(threshold)] = next((int(t) for t, c in zip(steps, coverage) if c >= threshold), None)
    horizon = max(int(max_steps), int(steps[-1]))
    held = coverage[-1] * (horizon - int(steps[-1]))
    wall = trace["step_wall_s"]
    return EpisodeSummary(
        steps=int(steps[-1]),
        time_to_coverage=time_to,
        final_coverage=float(coverage[-1]),
        final_predicted_coverage=float(trace["predicted_coverage"][-1]),
        final_accuracy=float(trace["prediction_accuracy"][-1]),
        final_occupied_iou=float(trace["occupied_iou"][-1]),
        coverage_auc=float((sum(coverage) + held) / (horizon + 1)),
        path_length_m=float(trace["path_length_m"][-1]),
        wall_s=float(sum(wall)),
        mean_step_wall_s=float(sum(wall[1:]) / max(len(wall) - 1, 1)),
    )


def fingerprint_of(spec: dict[str, Any]) -> str:
    """A short stable hash of an episode specification; objects (e.g. a Predictor instance) count by their ``name``."""
    text = json.dumps(spec, sort_keys=True, default=lambda o: getattr(o, "name", type(o).__name__))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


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

    @classmethod
    def load(cls, out_dir: str | os.PathLike) -> "EvaluationResult":
        """Every readable episode file under ``<out_dir>/episodes`` (sorted by episode id)."""
        folder = Path(out_dir) / EPISODES_FOLDER
        records = [load_episode(p) for p in sorted(folder.glob("*.json"))] if folder.is_dir() else []
        return cls([r for r in records if r is not None])

    def policies(self) -> list[str]:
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
        """One row per episode: key columns, termination, error and the flattened summary."""
        rows = []
        for e in self.episodes:
            summary = asdict(e.summary)
            time_to = summary.pop("time_to_coverage")
            row = {**asdict(e.key), "termination": e.termination, "error": e.error or "", **summary}
            row.update({f"T_to_{int(round(float(t) * 100))}pct": v for t, v in time_to.items()})
            rows.append(row)
        return rows

    def write_csv(self, out_dir: str | os.PathLike) -> tuple[Path, Path]:
        """``traces.csv`` and ``summaries.csv`` in ``out_dir``."""
        out = Path(out_dir)
        return _write_rows(out / "traces.csv", self.trace_rows()), _write_rows(out / "summaries.csv", self.summary_rows())

    def ratio_table(self, reference: str | None = None, thresholds: Sequence[float] = COVERAGE_THRESHOLDS) -> list[dict[str, Any]]:
        """Per dataset, threshold and policy: episodes that reached it, mean T, and the paired time ratio vs ``reference``.

        The ratio is mean T(policy) / mean T(reference) over the episodes (same map, start and
        seed) where both reached the threshold; ``reduction_pct`` = 100 * (1 - ratio), the
        paper's "x % less time". ``reference`` defaults to ``nearest_frontier`` when present,
        else the first policy.
        """
        policies = self.policies()
        if not policies:
            return []
        if reference is None:
            reference = "nearest_frontier" if "nearest_frontier" in policies else policies[0]
        rows = []
        for dataset in self.datasets():
            by_policy = {p: {(e.key.map, e.key.start, e.key.seed): e for e in self.episodes if e.key.dataset == dataset and e.key.policy == p} for p in policies}
            for threshold in thresholds:
                t_key = str(threshold)
                for policy in policies:
                    mine = by_policy[policy]
                    reached = [e.summary.time_to_coverage.get(t_key) for e in mine.values()]
                    reached = [t for t in reached if t is not None]
                    paired = [(e.summary.time_to_coverage.get(t_key), by_policy[reference][k].summary.time_to_coverage.get(t_key))
                              for k, e in mine.items() if k in by_policy.get(reference, {})]
                    paired = [(a, b) for a, b in paired if a is not None and b is not None]
                    ratio = (sum(a for a, _ in paired) / sum(b for _, b in paired)) if paired and sum(b for _, b in paired) > 0 else math.nan
                    rows.append({
                        "dataset": dataset, "coverage": threshold, "policy": policy, "reference": reference,
                        "reached": len(reached), "episodes": len(mine),
                        "mean_T": (sum(reached) / len(reached)) if reached else math.nan,
                        "paired_episodes": len(paired), "time_ratio": ratio,
                        "reduction_pct": 100.0 * (1.0 - ratio) if not math.isnan(ratio) else math.nan,
                    })
        return rows

    def write_ratio_table(self, out_dir: str | os.PathLike, reference: str | None = None) -> tuple[Path, Path]:
        """The ratio table as ``time_to_coverage.csv`` and ``time_to_coverage.md`` in ``out_dir``."""
        rows = self.ratio_table(reference)
        out = Path(out_dir)
        csv_path = _write_rows(out / "time_to_coverage.csv", rows)
        lines = ["| dataset | coverage | policy | reached | mean T | T ratio vs reference | time reduction |", "|---|---|---|---|---|---|---|"]
        for r in rows:
            ratio = "n/a" if math.isnan(r["time_ratio"]) else f"{r['time_ratio']:.3f} (vs {r['reference']}, {r['paired_episodes']} paired)"
            reduction = "n/a" if math.isnan(r["reduction_pct"]) else f"{r['reduction_pct']:.1f} %"
            mean_t = "n/a" if math.isnan(r["mean_T"]) else f"{r['mean_T']:.1f}"
            lines.append(f"| {r['dataset']} | {int(round(r['coverage'] * 100))} % | {r['policy']} | {r['reached']}/{r['episodes']} | {mean_t} | {ratio} | {reduction} |")
        md_path = out / "time_to_coverage.md"
        md_path.parent.mkdir(parents=True, exist_ok=True)
        md_path.write_text("\n".join(lines) + "\n")
        return csv_path, md_path


def _unique(values: Iterable[str]) -> list[str]:
    return list(dict.fromkeys(values))


def _write_rows(path: Path, rows: list[dict[str, Any]]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        if rows:
            writer = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
            writer.writeheader()
            writer.writerows(rows)
    return path
