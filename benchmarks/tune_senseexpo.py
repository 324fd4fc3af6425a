"""Tune the SenseExpo planner's free parameters on TRAINING maps only and print a sensitivity table.

Maps: a seeded subset of the KTH XML training floors (``loaders.kth_xml_training_floors()``:
never one of the fixed test floors of ``loaders.splits``, checked again by ``loaders.refuse_test_maps``)
and procedural floor plans, each from seeded random starts.
Every configuration runs through the one evaluation loop (``senseexpo_gym.evaluation.evaluate``)
beside nearest frontier on the same (map, start, seed) episodes, so every figure is a paired
ratio measured in the same run. One parameter is varied at a time around the base
configuration (a sensitivity sweep, not a full grid: a 2-core machine cannot afford one).

    python benchmarks/tune_senseexpo.py --floors 8 --procedural 2 --seeds 0 1 --predictor senseexpo-s \\
        --out runs/tune-senseexpo

Re-running with the same ``--out`` resumes (finished episodes are loaded). Prints, per
configuration, the paired mean of T(observed coverage >= 80 % / 90 %) over nearest frontier's
T, the episodes in each pair, and the mean final coverage; writes ``sensitivity.md``.
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from senseexpo_gym.atomic import atomic_write_bytes
from senseexpo_gym.evaluation.results import EvaluationResult
from senseexpo_gym.evaluation.runner import EvaluationConfig, MapSpec, PolicySpec, evaluate, procedural_maps
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.loaders import kth_xml_training_floors, refuse_test_maps
from senseexpo_gym.policies import ExplorationPolicy, make_policy

#: The configuration every sweep varies around, spelled out in full so that a later change of a
#: default never makes a stored episode look like the same configuration.
BASE: dict[str, Any] = {"utility": "ratio", "min_cost_m": 1.0, "gain_radius_m": 8.0, "unpredicted_free_weight": 0.5,
                        "switch_margin": 0.2, "dbscan_eps_m": 0.3, "dbscan_min_samples": 3, "reselect_on_prediction": True,
                        "reselect_tabu_steps": 100, "reselect_tabu_radius_m": 2.0, "reselect_tabu_after": 2, "closeout_gain_m2": 0.0}
#: The paper's utility form ``gain - w * cost`` at these weights (m² per metre), the rest as BASE.
DIFFERENCE_WEIGHTS = [1.0, 2.0, 4.0]
#: One-at-a-time variations around BASE: parameter -> values tried.
SWEEP: dict[str, list[Any]] = {
    "min_cost_m": [3.0],
    "gain_radius_m": [4.0, 16.0],
    "unpredicted_free_weight": [0.0, 1.0],
    "switch_margin": [0.0, 0.5],
    "dbscan_min_samples": [1],
    "reselect_on_prediction": [False],
    "reselect_tabu_steps": [0, 20, 50],
    "reselect_tabu_after": [1],
    "closeout_gain_m2": [1.0, 4.0],
}
LEVELS = (0.8, 0.9)


def senseexpo_with(overrides: dict[str, Any], env: Any) -> ExplorationPolicy:
    """Policy factory for the sweep (top level so worker processes can unpickle it)."""
    return make_policy("senseexpo_frontier", **overrides)


def configurations(only: list[str] | None, with_algorithm1: bool = True) -> dict[str, dict[str, Any]]:
    """Name -> SenseExpo overrides: the base, the difference-utility weights, every one-at-a-time variation, Algorithm 1."""
    configs: dict[str, dict[str, Any]] = {"base": dict(BASE)}
    if with_algorithm1:
        configs["algorithm1"] = {"variant": "algorithm1"}
    for weight in DIFFERENCE_WEIGHTS:
        if not only or "utility" in only:
            configs[f"utility=difference,w={weight}"] = {**BASE, "utility": "difference", "gain_weight_m2_per_m": weight}
    for name, values in SWEEP.items():
        if only and name not in only:
            continue
        for value in values:
            configs[f"{name}={value}"] = {**BASE, name: value}
    return configs


def training_maps(floors: int, procedural: int, seed: int, data_root: str | None = None) -> list[MapSpec]:
    """A seeded subset of the KTH XML training floors (random starts) plus procedural offices and houses; never a test floor."""
    all_floors = refuse_test_maps(kth_xml_training_floors(data_root), "tuning maps", data_root)
    if floors and not all_floors:
        raise ConfigError(f"tuning maps: no KTH XML training floor under the data root {data_root or '($SENSEEXPO_DATA)'}")
    rng = np.random.default_rng(seed)
    chosen = [all_floors[i] for i in sorted(rng.choice(len(all_floors), size=min(floors, len(all_floors)), replace=False))]
    maps = [MapSpec(p.stem, "kth-xml-train", {"map_source": "file", "map_path": str(p), "start_mode": "random"}) for p in chosen]
    if procedural:
        maps += procedural_maps(procedural, "office", first_seed=100) + procedural_maps(procedural, "house", first_seed=100)
    return maps


def first_step_at(trace: dict[str, list], column: str, level: float) -> int | None:
    """First T at which ``trace[column]`` reaches ``level`` (None if never)."""
    for t, value in zip(trace["T"], trace[column]):
        if value >= level:
            return int(t)
    return None


def paired_ratios(episodes, policy: str, reference: str = "nearest_frontier", column: str = "coverage",
                  levels: tuple[float, ...] = LEVELS) -> dict[float, tuple[float, int]]:
    """Level -> (mean of T_policy / T_reference over the episodes where both reach it, number of such episodes)."""
    by_key: dict[tuple, dict[str, Any]] = {}
    for record in episodes:
        if record.termination == "error":
            continue
        k = (record.key.map, record.key.start, record.key.seed)
        by_key.setdefault(k, {})[record.key.policy] = record.trace
    out = {}
    for level in levels:
        ratios = []
        for traces in by_key.values():
            if policy in traces and reference in traces:
                a, b = first_step_at(traces[policy], column, level), first_step_at(traces[reference], column, level)
                if a is not None and b is not None and b > 0:
                    ratios.append(a / b)
        out[level] = (float(np.mean(ratios)) if ratios else math.nan, len(ratios))
    return out


#: Env parameters swept one at a time with the base planner (the window's side in cells and how
#: often the predictor runs). Nearest frontier never reads the prediction, so its episodes from
#: the base env are the reference for these groups too (its trajectory is the same in each).
ENV_SWEEP: dict[str, list[Any]] = {"predict_every_steps": [2, 10], "window_cells": [192, 320]}


def paired_end_ratio(episodes, policy: str, reference: str = "nearest_frontier") -> tuple[float, int]:
    """(mean of steps-to-episode-end_policy / steps_reference over paired episodes, number of pairs)."""
    steps: dict[tuple, dict[str, int]] = {}
    for record in episodes:
        if record.termination != "error":
            steps.setdefault((record.key.map, record.key.start, record.key.seed), {})[record.key.policy] = record.summary.steps
    ratios = [s[policy] / s[reference] for s in steps.values() if policy in s and reference in s and s[reference] > 0]
    return (float(np.mean(ratios)) if ratios else math.nan, len(ratios))


def paired_rows(reference, result, names: list[str]) -> list[tuple[str, dict[float, tuple[float, int]], float, tuple[float, int]]]:
    """Per configuration name: the paired T80 / T90 ratios against ``reference``'s nearest frontier, the mean final
    coverage and the paired ratio of steps to the episode's end."""
    rows = []
    for name in names:
        policy = f"sx[{name}]"
        episodes = reference.episodes if result is reference else \
            [*(r for r in reference.episodes if r.key.policy == "nearest_frontier"), *(r for r in result.episodes if r.key.policy == policy)]
        finals = [r.summary.final_coverage for r in result.episodes if r.key.policy == policy]
        rows.append((name, paired_ratios(episodes, policy), float(np.mean(finals)) if finals else math.nan,
                     paired_end_ratio(episodes, policy)))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--floors", type=int, default=8, help="KTH XML training floors (seeded subset)")
    parser.add_argument("--procedural", type=int, default=2, help="procedural offices and houses (each)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="episode seeds (each draws a random start)")
    parser.add_argument("--map-seed", type=int, default=0, help="seed of the floor subset")
    parser.add_argument("--predictor", default="senseexpo-s", help="env predictor of the sweep (name or checkpoint)")
    parser.add_argument("--max-steps", type=int, default=3000)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--only", nargs="*", help="sweep only these planner parameters (none: every one)")
    parser.add_argument("--env-sweep", action="store_true", help="also sweep the env's predict_every_steps and window_cells (ENV_SWEEP)")
    parser.add_argument("--predictors", nargs="*", default=[],
                        help="also run the base planner and Algorithm 1 with each of these predictors (which predictor plans fastest)")
    parser.add_argument("--first-maps", type=int, default=None, help="use only the first N maps of the set (a cheaper slice of it)")
    parser.add_argument("--reuse-reference", action="store_true",
                        help="take the base episodes (nearest frontier and the planner configurations) stored in --out as they are, "
                             "without checking their fingerprints, and run only the --env-sweep / --predictors groups")
    parser.add_argument("--skip-algorithm1", action="store_true", help="do not run the paper's Algorithm 1 beside the sweep")
    parser.add_argument("--out", default="runs/tune-senseexpo")
    parser.add_argument("--data-root", default=None, help="folder holding kth/ (default: $SENSEEXPO_DATA or ../shared/maps)")
    args = parser.parse_args(argv)

    maps = training_maps(args.floors, args.procedural, args.map_seed, args.data_root)[: args.first_maps]
    configs = configurations(args.only, with_algorithm1=not args.skip_algorithm1)

    def run(env_overrides: dict[str, Any], named: dict[str, dict[str, Any]], folder: str, with_reference: bool):
        policies = (["nearest_frontier"] if with_reference else []) + [
            PolicySpec(f"sx[{name}]", overrides, functools.partial(senseexpo_with, overrides)) for name, overrides in named.items()]
        config = EvaluationConfig(env_overrides=env_overrides, max_steps=args.max_steps, workers=args.workers,
                                  out_dir=str(Path(args.out) / folder) if folder else args.out)
        return evaluate(policies, maps, starts=[None], seeds=args.seeds, config=config)

    base_env = {"predictor": args.predictor}
    if args.reuse_reference:  # e.g. after a code change that does not touch nearest frontier or these configurations
        stored = EvaluationResult.load(args.out)
        wanted = {"nearest_frontier", *(f"sx[{name}]" for name in configs)}
        reference = EvaluationResult([e for e in stored.episodes if e.key.policy in wanted])
    else:
        reference = run(base_env, configs, "", with_reference=True)
    sections = [(f"Planner parameters (env predictor {args.predictor})", paired_rows(reference, reference, list(configs)))]
    if args.env_sweep:
        rows = []
        for name, values in ENV_SWEEP.items():
            for value in values:
                group = run({**base_env, name: value}, {"base": dict(BASE)}, f"env-{name}={value}", with_reference=False)
                rows += [(f"{name}={value}", *row[1:]) for row in paired_rows(reference, group, ["base"])]
        sections.append((f"Env parameters, base planner (predictor {args.predictor}; defaults predict_every_steps=5, window_cells=256)", rows))
    for predictor in args.predictors:
        group = run({"predictor": predictor}, {"base": dict(BASE), "algorithm1": {"variant": "algorithm1"}},
                    f"predictor-{Path(predictor).stem}", with_reference=False)
        sections.append((f"Predictor {predictor}", paired_rows(reference, group, ["base", "algorithm1"])))

    finals_nf = [r.summary.final_coverage for r in reference.episodes if r.key.policy == "nearest_frontier"]
    lines = [f"Sensitivity of the SenseExpo planner on training maps ({len(maps)} maps x {len(args.seeds)} seeds, "
             f"cap {args.max_steps} steps): paired mean T / nearest frontier's T (observed coverage)"]
    for title, rows in sections:
        lines += ["", f"### {title}", "",
                  "| configuration | T80 ratio (n) | T90 ratio (n) | mean final coverage | steps to the end, ratio (n) |", "|---|---|---|---|---|"]
        for name, ratios, final, (end_ratio, end_pairs) in rows:
            cells = [f"{ratios[level][0]:.3f} ({ratios[level][1]})" for level in LEVELS]
            lines.append(f"| {name} | {cells[0]} | {cells[1]} | {final:.3f} | {end_ratio:.3f} ({end_pairs}) |")
        lines.append(f"| nearest_frontier | 1 | 1 | {np.mean(finals_nf):.3f} | 1 |")
    text = "\n".join(lines) + "\n"
    atomic_write_bytes(Path(args.out) / "sensitivity.md", text.encode())
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
