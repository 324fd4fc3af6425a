"""Paired time-to-coverage ratios between policies, read from stored ``summaries.csv`` files (no episode is rerun).

For rows measured in different runs (e.g. a new policy against the stored baselines of
``docs/results/real_floors/summaries.csv``): every policy is paired with the reference on the
episodes both ran (same dataset, map, start and seed); each cell is the mean over those episodes of
the per-episode ratio T(policy) / T(reference) to reach the coverage level, counted where both did::

    python benchmarks/paired_ratios.py docs/results/real_floors/summaries.csv docs/results/real_floors/summaries_learned.csv \\
        --dataset kth --reference nearest_frontier --policies learned_frontier@senseexpo-s-bce senseexpo_frontier@senseexpo-s-bce mapex_ensemble

A run (a policy name with the predictors ``summaries.csv`` names, and their checkpoints' content hashes) found in
several files is taken from the last file that has it; one policy name run with different predictors stays apart,
each run relabelled ``name@<env predictor>`` (:func:`senseexpo_gym.evaluation.results.merge_summary_rows`; files
written before the predictor columns count as one run per policy name, as before).
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
from pathlib import Path

from senseexpo_gym.evaluation.results import merge_summary_rows

LEVELS = (50, 60, 70, 80, 90)


def load_rows(paths: list[str], dataset: str | None) -> dict[str, dict[tuple, dict]]:
    """{policy label: {(dataset, map, start, seed): row}}, a later file replacing a run's rows from earlier ones."""
    tables = []
    for path in paths:
        with open(path, newline="") as stream:
            rows = list(csv.DictReader(stream))
        missing = {"policy", "map", "dataset", "start", "seed", "steps"} - set(rows[0] if rows else {})
        if missing:
            raise SystemExit(f"{path}: not a summaries.csv (missing columns {sorted(missing)})")
        tables.append([row for row in rows if not dataset or row["dataset"] == dataset])
    by_policy: dict[str, dict[tuple, dict]] = {}
    for row in merge_summary_rows(tables):
        by_policy.setdefault(row["policy"], {})[(row["dataset"], row["map"], row["start"], row["seed"])] = row
    return by_policy


def ratio(a: str, b: str) -> float | None:
    return float(a) / float(b) if a not in ("", None) and b not in ("", None) and float(b) > 0 else None


def paired_table(by_policy: dict[str, dict[tuple, dict]], reference: str, policies: list[str], measure: str = "observed") -> str:
    """Markdown: per policy, the mean paired ratio (and pair count) at each level, of steps to the end, and mean final coverage."""
    if reference not in by_policy:
        raise SystemExit(f"reference policy {reference!r} not found; found {sorted(by_policy)}")
    head = " | ".join(f"T{level}" for level in LEVELS)
    lines = [f"| policy vs {reference} | {head} | steps to the end | final coverage | episodes |",
             "|---|" + "---|" * (len(LEVELS) + 3)]
    ref_rows = by_policy[reference]
    for policy in policies:
        if policy not in by_policy:
            raise SystemExit(f"policy {policy!r} not found; found {sorted(by_policy)}")
        keys = sorted(set(by_policy[policy]) & set(ref_rows))
        cells = []
        for level in LEVELS:
            column = f"T_to_{level}pct_{measure}"
            ratios = [r for k in keys if (r := ratio(by_policy[policy][k][column], ref_rows[k][column])) is not None]
            cells.append(f"{statistics.fmean(ratios):.3f} ({len(ratios)})" if ratios else "n/a")
        steps = [r for k in keys if (r := ratio(by_policy[policy][k]["steps"], ref_rows[k]["steps"])) is not None]
        final = [float(by_policy[policy][k]["final_coverage"]) for k in keys]
        lines.append(f"| {policy} | {' | '.join(cells)} | {statistics.fmean(steps):.3f} | {statistics.fmean(final):.3f} | {len(keys)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("summaries", nargs="+", help="summaries.csv files (later ones replace a policy's rows)")
    parser.add_argument("--dataset", default=None, help="only this dataset (kth, mrpb, ...)")
    parser.add_argument("--reference", default="nearest_frontier")
    parser.add_argument("--policies", nargs="+", required=True)
    parser.add_argument("--measure", choices=("observed", "map"), default="observed")
    args = parser.parse_args(argv)
    for path in args.summaries:
        if not Path(path).is_file():
            raise SystemExit(f"{path}: no such file")
    print(paired_table(load_rows(args.summaries, args.dataset), args.reference, args.policies, args.measure), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
