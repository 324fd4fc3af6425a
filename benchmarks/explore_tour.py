"""The whole-route comparison on the KTH test floors and MRPB maps: the tour planner, the greedy default, nearest frontier
and the known-map ceiling, each run to the env's end (3000-step cap), and what the prediction is worth to each planner.

Regenerates ``docs/results/tour/`` (``README.md`` tables, ``summaries.csv``, coverage curves)::

    python benchmarks/explore_tour.py --out runs/tour --docs docs/results/tour --workers 2

Episodes: those of ``benchmarks/explore_real_floors.py`` (the 44 KTH test-floor starts: published MapEx starts on 4
floors, seeded random starts 0-3 on the other 7; the 13 MRPB published starts), every policy on the same ones.

Runs (the env's predictor decides what the planners see; nearest frontier and the ceiling ignore it):

* env default predictor: ``nearest_frontier``, ``senseexpo_frontier`` (the greedy default planner), ``senseexpo_tour``
  and the ceiling, ``known_map_tour[race]`` and ``known_map_tour[finish]`` (benchmark only: they read the ground truth);
  the ceiling row of every table is, per episode and level, the better of the two;
* ``--value-predictors`` (default ``none senseexpo-s senseexpo-s-bce oracle oracle-map``): both SenseExpo planners with
  each, named ``planner@predictor``: the prediction-value table pairs each with the same planner ``@none``.

* the comparison rows, with the env default predictor on the same episodes: ``mapex_ensemble`` (MapEx-style scoring
  with the mean and variance of the LaMa-S ensemble ``--mapex-ensemble``, as in ``explore_real_floors.py``) and
  ``learned_frontier``; ``--no-comparison`` leaves them out.

Order of the runs: the default predictor's, then ``none`` (the prediction-value pairs of the targets), then the
comparison rows, then the other value predictors, so a run stopped early has the rows that matter most.

``--stored`` (one or more files) adds rows of older runs (``summaries.csv`` of ``explore_real_floors.py``), named
``policy (stored)``, for T50-T90 and the end (those files have no T95 / T99); they pair only where their episodes are
this run's (the report counts them). Re-running with the same ``--out`` resumes; ``--report-only`` writes the tables of
whatever has finished.
"""

from __future__ import annotations

import argparse
import csv
import functools
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from explore_real_floors import episode_sets, mapex_ensemble
from senseexpo_gym.atomic import atomic_write_bytes
from senseexpo_gym.envs.config import ExplorationConfig
from senseexpo_gym.evaluation.plots import plot_all
from senseexpo_gym.evaluation.results import EvaluationResult
from senseexpo_gym.evaluation.runner import EvaluationConfig, PolicySpec, evaluate
from senseexpo_gym.policies.known_map_tour import CEILING_VARIANTS

LEVELS = (0.5, 0.8, 0.9, 0.95, 0.99)
#: The known-map ceiling (benchmark only: it reads the ground truth): its race and its finish variant.
CEILINGS = CEILING_VARIANTS
CEILING = "ceiling (known map)"
PLANNERS = ("senseexpo_tour", "senseexpo_frontier")
#: The comparison rows this script runs with the env default predictor (``comparison_policies``).
COMPARISON_POLICIES = ("mapex_ensemble", "learned_frontier")
#: The LaMa-S members of ``mapex_ensemble`` (trained on disjoint subsets of the KTH XML training floors).
MAPEX_ENSEMBLE = ("lama-s-subset-0", "lama-s-subset-1", "lama-s-subset-2")
#: Rows ``--stored`` may add, each named ``policy (stored)``.
STORED_POLICIES = ("mapex_ensemble", "mapex", "learned_frontier@senseexpo-s-bce")
#: The stored files' nearest frontier: the stored rows pair with this run's only where its episodes are the same.
STORED_REFERENCE = "nearest_frontier (stored)"


def default_predictor() -> str:
    return ExplorationConfig().predictor


def policies_for(predictor: str, default: str) -> list[PolicySpec | str]:
    """What runs with env predictor ``predictor``: everything with the default, the two planners (named ``@predictor``) else."""
    if predictor == default:
        ceilings = [PolicySpec(name, dict(overrides), base_policy="known_map_tour") for name, overrides in CEILINGS.items()]
        return ["nearest_frontier", *PLANNERS, *ceilings]
    return [PolicySpec(f"{p}@{predictor}", base_policy=p) for p in PLANNERS]


def comparison_policies(ensemble: tuple[str, ...]) -> list[PolicySpec]:
    """MapEx-style with the LaMa-S ensemble and ``learned_frontier``, both with the env's default predictor."""
    return [PolicySpec("mapex_ensemble", {"predictor": list(ensemble), "uncertainty": "ensemble"},
                       functools.partial(mapex_ensemble, tuple(ensemble))),
            PolicySpec("learned_frontier", base_policy="learned_frontier")]


def stages(default: str, value_predictors: list[str], comparison: tuple[str, ...] | None) -> list[tuple[str, str, list[PolicySpec | str]]]:
    """(env predictor, folder suffix, policies) of every run, most important first (see the module docstring)."""
    out = [(default, "", policies_for(default, default))]
    rest = [q for q in value_predictors if q != default]
    if "none" in rest:
        out.append(("none", "", policies_for("none", default)))
        rest.remove("none")
    if comparison:
        out.append((default, "__comparison", comparison_policies(comparison)))
    return out + [(q, "", policies_for(q, default)) for q in rest]


def episode_rows(result: EvaluationResult, default: str) -> list[dict[str, Any]]:
    """One row per finished episode: policy (the default predictor's runs also as ``planner@default``), dataset, key, T, end."""
    rows = []
    for e in result.episodes:
        if e.termination == "error":
            continue
        row = {"policy": e.key.policy, "dataset": e.key.dataset, "key": (e.key.map, str(e.key.start), str(e.key.seed)),
               "T": {lv: e.summary.time_to_coverage.get(str(lv)) for lv in LEVELS}, "steps": e.summary.steps,
               "capped": e.termination == "max_steps", "source": "this run"}
        rows.append(row)
        if e.key.policy in PLANNERS:
            rows.append({**row, "policy": f"{e.key.policy}@{default}"})
    return rows


def stored_rows(path: str, policies: tuple[str, ...]) -> list[dict[str, Any]]:
    """Rows of ``policies`` from a stored ``summaries.csv`` (T50-T90 and the end; no T95 / T99 there)."""
    out = []
    with open(path, newline="") as stream:
        for row in csv.DictReader(stream):
            if row["policy"] not in policies or row["termination"] == "error":
                continue
            t = {lv: (int(row[f"T_to_{round(lv * 100)}pct_observed"]) if row.get(f"T_to_{round(lv * 100)}pct_observed") else None)
                 for lv in LEVELS}
            out.append({"policy": f"{row['policy']} (stored)", "dataset": row["dataset"], "key": (row["map"], row["start"], row["seed"]),
                        "T": t, "steps": int(row["steps"]), "capped": row["termination"] == "max_steps", "source": f"stored ({path})"})
    return out


def with_ceiling(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Add the ceiling row per episode: the better of the ceiling variants at every level and at the end."""
    by_key: dict[tuple, list[dict]] = {}
    for row in rows:
        if row["policy"] in CEILINGS:
            by_key.setdefault((row["dataset"], row["key"]), []).append(row)
    for (dataset, key), variants in by_key.items():
        if len(variants) < len(CEILINGS):
            continue
        t = {lv: min((v["T"][lv] for v in variants if v["T"][lv] is not None), default=None) for lv in LEVELS}
        rows.append({"policy": CEILING, "dataset": dataset, "key": key, "T": t, "steps": min(v["steps"] for v in variants),
                     "capped": all(v["capped"] for v in variants), "source": "this run"})
    return rows


def paired(rows: list[dict[str, Any]], dataset: str, policy: str, reference: str) -> dict[str, Any]:
    """Mean over the episodes both ran of T(policy) / T(reference) per level and for the end; pairs; capped counts."""
    mine = {r["key"]: r for r in rows if r["dataset"] == dataset and r["policy"] == policy}
    theirs = {r["key"]: r for r in rows if r["dataset"] == dataset and r["policy"] == reference}
    keys = sorted(set(mine) & set(theirs))
    out: dict[str, Any] = {"pairs": len(keys)}
    for lv in LEVELS:
        ratios = [mine[k]["T"][lv] / theirs[k]["T"][lv] for k in keys
                  if mine[k]["T"][lv] is not None and theirs[k]["T"][lv] not in (None, 0)]
        out[lv] = (float(np.mean(ratios)) if ratios else math.nan, len(ratios))
    ends = [mine[k]["steps"] / theirs[k]["steps"] for k in keys if theirs[k]["steps"] > 0]
    out["end"] = (float(np.mean(ends)) if ends else math.nan, len(ends))
    out["capped"] = sum(mine[k]["capped"] for k in keys)
    out["capped_where_reference_ended"] = sum(mine[k]["capped"] and not theirs[k]["capped"] for k in keys)
    return out


def _cell(value: tuple[float, int]) -> str:
    return "n/a" if value[1] == 0 or math.isnan(value[0]) else f"{value[0]:.3f} ({value[1]})"


def comparison_table(rows: list[dict[str, Any]], dataset: str, policies: list[str], reference: str, gap: bool) -> list[str]:
    """Markdown rows of :func:`paired` against ``reference``; with ``gap`` also each policy's place between it and the ceiling."""
    head = " | ".join(f"T{round(lv * 100)}" for lv in LEVELS)
    gap_head = " gap closed at T90 / end |" if gap else ""
    lines = [f"| policy | {head} | steps to the end | capped (where {reference} ended) |{gap_head}",
             "|---|" + "---|" * (len(LEVELS) + 2) + ("---|" if gap else "")]
    ceiling = paired(rows, dataset, CEILING, reference) if gap else None
    for policy in policies:
        p = paired(rows, dataset, policy, reference)
        if p["pairs"] == 0:
            continue
        cells = " | ".join(_cell(p[lv]) for lv in LEVELS)
        extra = ""
        if gap:
            parts = []
            for key in (0.9, "end"):
                own, best = p[key][0], ceiling[key][0] if ceiling["pairs"] else math.nan
                parts.append("n/a" if math.isnan(own) or math.isnan(best) or best >= 1 else f"{(1 - own) / (1 - best):.2f}")
            extra = f" {' / '.join(parts)} |"
        lines.append(f"| {policy} | {cells} | {_cell(p['end'])} | {p['capped']} ({p['capped_where_reference_ended']}) |{extra}")
    return lines


def report(rows: list[dict[str, Any]], default: str, value_predictors: list[str], command: str, wall_s: float) -> str:
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip() or "unknown"
    sources = sorted({r["source"] for r in rows})
    lines = ["# The whole route: tour planner, greedy default, nearest frontier and the known-map ceiling", "",
             f"Command: `{command}` (commit {commit}; {wall_s / 60:.0f} min of this run on this machine, 2 CPU cores).", "",
             "Each cell: the mean over paired episodes (same floor, start, seed) of T(policy) / T(reference) to reach the "
             "observed-coverage level, episodes in brackets; *steps to the end*: the same for the steps until the env's end "
             "(no reachable frontier left) or the 3000-step cap. *Gap closed*: (1 - ratio) / (1 - the ceiling's ratio), "
             "0 = nearest frontier, 1 = the known-map ceiling. The ceiling reads the ground truth (benchmark only); its row "
             f"is the better of {', '.join(CEILINGS)} per episode. Env predictor of the unmarked rows: `{default}`.",
             "", "Row sources: " + "; ".join(sources) + (". Stored rows have no T95 / T99 (n/a)." if len(sources) > 1 else ".")]
    same = [r["key"] for r in rows if r["policy"] == STORED_REFERENCE
            and any(o["policy"] == "nearest_frontier" and o["key"] == r["key"] and o["dataset"] == r["dataset"] and o["steps"] == r["steps"]
                    and o["T"][0.9] == r["T"][0.9] for o in rows)]
    total = sum(r["policy"] == STORED_REFERENCE for r in rows)
    if total:
        lines += ["", f"Stored rows pair with this run's episodes: the stored nearest frontier equals this run's (steps and T90) "
                      f"on {len(same)} of {total} episodes."]
    planners = [*PLANNERS, "nearest_frontier", *CEILINGS, CEILING, *COMPARISON_POLICIES, *(f"{p} (stored)" for p in STORED_POLICIES)]
    for dataset in sorted({r["dataset"] for r in rows}):
        present = [p for p in planners if any(r["policy"] == p and r["dataset"] == dataset for r in rows)]
        lines += ["", f"## {dataset}: against nearest frontier", ""]
        lines += comparison_table(rows, dataset, present, "nearest_frontier", gap=True)
        for reference in ("mapex_ensemble", CEILING):
            if any(r["policy"] == reference and r["dataset"] == dataset for r in rows):
                lines += ["", f"### {dataset}: against {reference}", ""]
                lines += comparison_table(rows, dataset, [p for p in PLANNERS if p in present], reference, gap=False)
        lines += ["", f"### {dataset}: what the prediction is worth (each planner against itself with `predictor=\"none\"`)", ""]
        for planner in PLANNERS:
            named = [f"{planner}@{q}" for q in value_predictors if q != "none"]
            if any(r["policy"] == f"{planner}@none" and r["dataset"] == dataset for r in rows):
                lines += comparison_table(rows, dataset, named, f"{planner}@none", gap=False) + [""]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="runs/tour", help="episode folder (resumable)")
    parser.add_argument("--docs", default=None, help="where to write the tables and figures (e.g. docs/results/tour)")
    parser.add_argument("--datasets", nargs="+", default=["kth", "mrpb"], choices=["kth", "mrpb"])
    parser.add_argument("--value-predictors", nargs="*", default=["none", "senseexpo-s", "senseexpo-s-bce", "oracle", "oracle-map"])
    parser.add_argument("--mapex-ensemble", nargs="+", default=list(MAPEX_ENSEMBLE), help="LaMa-S checkpoints of mapex_ensemble")
    parser.add_argument("--no-comparison", action="store_true", help="do not run mapex_ensemble and learned_frontier")
    parser.add_argument("--stored", nargs="*", default=[], help="summaries.csv files of older runs (rows named 'policy (stored)')")
    parser.add_argument("--max-steps", type=int, default=3000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--report-only", action="store_true", help="run nothing: the tables of the finished episodes")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    default = default_predictor()
    episodes = []
    comparison = None if args.no_comparison else tuple(args.mapex_ensemble)
    for predictor, suffix, policies in stages(default, args.value_predictors, comparison):
        for label, env_id, maps, starts, seeds in episode_sets(args.datasets, [0]):
            out = Path(args.out) / f"{label}__{predictor}{suffix}"
            if args.report_only:
                episodes += EvaluationResult.load(out).episodes if out.is_dir() else []
                continue
            print(f"== {label}, env predictor {predictor}{suffix.replace('__', ', ')}: {len(maps)} maps", flush=True)
            config = EvaluationConfig(env_id=env_id, env_overrides={"predictor": predictor}, max_steps=args.max_steps,
                                      workers=args.workers, out_dir=str(out))
            episodes += evaluate(policies, maps, starts, seeds, config).episodes
    result = EvaluationResult(episodes)
    stored = [row for path in args.stored for row in stored_rows(path, (*STORED_POLICIES, "nearest_frontier"))]
    rows = with_ceiling(episode_rows(result, default) + stored)
    docs = Path(args.docs or args.out)
    command = "python benchmarks/explore_tour.py " + " ".join(argv if argv is not None else sys.argv[1:])
    text = report(rows, default, args.value_predictors, command, time.perf_counter() - started)
    atomic_write_bytes(docs / "README.md", text.encode())
    _, summaries = result.write_csv(args.out)
    if docs != Path(args.out):
        atomic_write_bytes(docs / "summaries.csv", summaries.read_bytes())
    plot_all(EvaluationResult([e for e in episodes if "@" not in e.key.policy]), docs)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
