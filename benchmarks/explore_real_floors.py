"""The planner comparison on real floors: KTH test floors and MRPB maps, run to the paper's end.

Regenerates ``docs/results/real_floors/`` (tables, figures, per-episode summaries; the per-step
``traces.csv`` stays in ``--out``)::

    python benchmarks/explore_real_floors.py --out runs/real-floors --docs docs/results/real_floors --workers 2

Episodes (every policy on the same ones, so every ratio is paired):

* KTH (``SenseExpo-KTH-v0``, the 11 test floors): the published MapEx start poses on the 4
  floors that have them, 4 seeded random starts (seeds 0-3) on the other 7. The default lidar
  is noise-free and every planner here is deterministic, so a second seed from a published
  start repeats the first episode exactly (checked); ``--published-seeds 0 1`` runs it anyway.
* MRPB 10 cm (``SenseExpo-MRPB-v0``): the published start poses, seed 0.
* Every episode runs until no observed frontier is reachable (the paper's termination) or the
  policy finds no goal, capped at ``--max-steps`` (3000 steps of 0.3 m).

Runs (the env's predictor decides what SenseExpo sees; nearest frontier ignores it):

* ``senseexpo-s`` (the shipped SenseExpoNet-S): nearest frontier, SenseExpo (default variant),
  SenseExpo ``algorithm1`` (the paper's Algorithm 1 as written), the shipped ``learned_frontier``
  chooser (trained with ``senseexpo-s-bce``: run it as ``--predictors senseexpo-s-bce``), MapEx-style
  (LaMa-S global predictor);
* ``oracle`` (ground truth in the window: the ceiling, flagged ``@oracle``) and ``none`` (no
  prediction, ``@none``): both SenseExpo variants and the learned chooser.

Re-running with the same ``--out`` resumes: finished episodes are loaded, not recomputed;
``--report-only`` writes the tables and figures of whatever has finished, running nothing.
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path
from typing import Any

from senseexpo_gym.atomic import atomic_write_bytes
from senseexpo_gym.evaluation.plots import plot_all
from senseexpo_gym.evaluation.results import EvaluationResult
from senseexpo_gym.evaluation.runner import EvaluationConfig, MapSpec, PolicySpec, collection_maps, evaluate, published_start_count
from senseexpo_gym.policies import ExplorationPolicy, make_policy

MAPEX_PREDICTOR = "lama-s"
SET_LABELS = ("kth-published", "kth-random", "mrpb")


def senseexpo_variant(overrides: dict[str, Any], env: Any) -> ExplorationPolicy:
    """Policy factory of a named SenseExpo variant (top level so worker processes can unpickle it)."""
    return make_policy("senseexpo_frontier", **overrides)


def mapex_ensemble(checkpoints: tuple[str, ...], env: Any) -> ExplorationPolicy:
    """MapEx-style with an ensemble of LaMa-S checkpoints (mean and variance across members; top level for workers)."""
    from senseexpo_gym.predictors.registry import make_predictor

    return make_policy("mapex", predictor=[make_predictor(c) for c in checkpoints], uncertainty="ensemble",
                       window_cells=env.unwrapped.config.window_cells)


def policy_specs(predictor: str, ensemble: list[str] | None = None, learned_weights: dict[str, str] | None = None) -> list[PolicySpec | str]:
    """The policies run with the env predictor ``predictor`` (names say which predictor when it is not the default).

    With ``ensemble`` (LaMa-S checkpoints trained on disjoint floor subsets) the senseexpo-s run also
    has ``mapex_ensemble``: MapEx-style scoring with the members' mean and variance. ``learned_weights``
    ({label: scorer file}) adds ``learned_frontier[label]`` with those weights (e.g. an ablation).
    """
    suffix = "" if predictor == "senseexpo-s" else f"@{predictor}"
    extra_learned = [PolicySpec(f"learned_frontier[{label}]{suffix}", {"weights": path}, base_policy="learned_frontier")
                     for label, path in (learned_weights or {}).items()]
    variants = [PolicySpec(f"senseexpo_frontier{suffix}", {}, functools.partial(senseexpo_variant, {})),
                PolicySpec(f"senseexpo_algorithm1{suffix}", {"variant": "algorithm1"},
                           functools.partial(senseexpo_variant, {"variant": "algorithm1"})),
                PolicySpec(f"learned_frontier{suffix}", base_policy="learned_frontier"), *extra_learned]
    if predictor == "senseexpo-s":
        extra = [PolicySpec("mapex_ensemble", {"predictor": list(ensemble), "uncertainty": "ensemble"},
                            functools.partial(mapex_ensemble, tuple(ensemble)))] if ensemble else []
        return ["nearest_frontier", *variants, PolicySpec("mapex", {"predictor": MAPEX_PREDICTOR}), *extra]
    return variants


def episode_sets(datasets: list[str], published_seeds: list[int]) -> list[tuple[str, str, list[MapSpec], Any, list[int]]]:
    """(label, env id, maps, starts, seeds) of every episode group."""
    sets = []
    if "kth" in datasets:
        kth = collection_maps("kth")
        with_starts = [m for m in kth if published_start_count("SenseExpo-KTH-v0", m.env_overrides) > 0]
        without = [m for m in kth if m not in with_starts]
        sets.append(("kth-published", "SenseExpo-KTH-v0", with_starts, "published", published_seeds))
        sets.append(("kth-random", "SenseExpo-KTH-v0", without, [None], [0, 1, 2, 3]))
    if "mrpb" in datasets:
        sets.append(("mrpb", "SenseExpo-MRPB-v0", collection_maps("mrpb"), "published", published_seeds))
    return sets


#: The paper's reported time reductions (Sec. exploration results): KTH 92.5 % vs frontier-based "to the same
#: coverage" (listed at 90 %) and 67.9 % vs MapEx at 80 %; MRPB about 77.1 % vs frontier at 60 % and vs MapEx at 70 %.
PAPER_REDUCTIONS_PCT = {("kth", "nearest_frontier", 0.9): 92.5, ("kth", "mapex", 0.8): 67.9,
                        ("mrpb", "nearest_frontier", 0.6): 77.1, ("mrpb", "mapex", 0.7): 77.1}
COMPARISON_LEVELS = (0.6, 0.7, 0.8, 0.9)


def paper_comparison(result: EvaluationResult, mapex_reference: str = "mapex") -> str:
    """Markdown: every SenseExpo policy's time change vs nearest frontier and vs MapEx at 60-90 %, both measures,
    beside the paper's figures; ``mapex_reference`` names the MapEx-style policy (e.g. ``mapex_ensemble``)."""
    lines = ["Time change (100 x (T ratio - 1), T ratio of paired means; mean paired ratio and episodes in brackets; negative =",
             "faster) of each SenseExpo policy against nearest frontier and MapEx-style, on both coverage measures, beside the",
             "paper's figures (the paper does not say which coverage measure they use).", "",
             "| dataset | measure | level | policy | vs nearest frontier | vs MapEx-style | paper |", "|---|---|---|---|---|---|---|"]
    tables = {ref: {(r["dataset"], r["measure"], r["coverage"], r["policy"]): r for r in result.ratio_table(ref, thresholds=COMPARISON_LEVELS)}
              for ref in ("nearest_frontier", mapex_reference) if ref in result.policies()}

    def cell(ref: str, key: tuple) -> str:
        row = tables.get(ref, {}).get(key)
        if row is None or row["paired_episodes"] == 0 or row["time_ratio"] != row["time_ratio"]:
            return "n/a"
        return f"{-row['reduction_pct']:+.1f} % ({row['mean_paired_ratio']:.3f}, n={row['paired_episodes']})"

    for dataset in result.datasets():
        for measure in ("observed_coverage", "map_coverage"):
            for level in COMPARISON_LEVELS:
                for policy in (p for p in result.policies() if p.startswith("senseexpo")):
                    key = (dataset, measure, level, policy)
                    paper = [f"-{v} % vs {'MapEx' if ref == 'mapex' else 'frontier'}"
                             for (d, ref, lv), v in PAPER_REDUCTIONS_PCT.items() if d == dataset and lv == level]
                    lines.append(f"| {dataset} | {measure} | {int(level * 100)} % | {policy} | {cell('nearest_frontier', key)} | "
                                 f"{cell(mapex_reference, key)} | {', '.join(paper) or ''} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="runs/real-floors", help="episode folder (resumable)")
    parser.add_argument("--docs", default=None, help="where to write the tables and figures (e.g. docs/results/real_floors)")
    parser.add_argument("--datasets", nargs="+", default=["kth", "mrpb"], choices=["kth", "mrpb"])
    parser.add_argument("--predictors", nargs="+", default=["senseexpo-s", "oracle", "none"])
    parser.add_argument("--max-steps", type=int, default=3000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sets", nargs="+", choices=SET_LABELS, help="run (or report) only these episode groups, in this order")
    parser.add_argument("--policies", nargs="+", help="run (or report) only these policy names (as in the tables)")
    parser.add_argument("--report-only", action="store_true", help="run nothing: tables and figures of the finished episodes")
    parser.add_argument("--published-seeds", type=int, nargs="+", default=[0], help="seeds run from each published start")
    parser.add_argument("--coverage-target", type=float, default=None,
                        help="end episodes once observed coverage reaches this (e.g. 0.9: T to 80 / 90 %% is unchanged, the run "
                             "is cheaper, but the end-of-episode figures and terminations then describe the shortened episodes)")
    parser.add_argument("--mapex-ensemble", nargs="+", metavar="CHECKPOINT",
                        help="LaMa-S checkpoints (e.g. the three floor-subset members): adds the mapex_ensemble policy")
    parser.add_argument("--learned-weights", nargs="+", default=[], metavar="LABEL=PATH",
                        help="add learned_frontier[LABEL] with these scorer weights (e.g. untrained=prior.pt, an ablation)")
    args = parser.parse_args(argv)
    learned_weights = dict(item.split("=", 1) for item in args.learned_weights if "=" in item)
    if len(learned_weights) != len(args.learned_weights):
        parser.error("--learned-weights takes LABEL=PATH items")

    episodes = []
    for predictor in args.predictors:
        groups = episode_sets(args.datasets, args.published_seeds)
        if args.sets:  # only these groups, in the order given
            groups = sorted((g for g in groups if g[0] in args.sets), key=lambda g: args.sets.index(g[0]))
        for label, env_id, maps, starts, seeds in groups:
            out = Path(args.out) / f"{label}__{predictor}"
            if args.report_only:  # the episodes finished so far, e.g. of a run stopped part-way
                found = [e for e in (EvaluationResult.load(out).episodes if out.is_dir() else [])
                         if not args.policies or e.key.policy in args.policies]
                print(f"== {label}, env predictor {predictor}: {len(found)} finished episodes", flush=True)
                episodes += found
                continue
            env_overrides = {"predictor": predictor}
            if args.coverage_target is not None:
                env_overrides["coverage_target"] = args.coverage_target
            config = EvaluationConfig(env_id=env_id, env_overrides=env_overrides, max_steps=args.max_steps,
                                      workers=args.workers, out_dir=str(out))
            print(f"== {label}, env predictor {predictor}: {len(maps)} maps, seeds {seeds}", flush=True)
            policies = [p for p in policy_specs(predictor, args.mapex_ensemble, learned_weights) if not args.policies or getattr(p, "name", p) in args.policies]
            if policies:
                episodes += evaluate(policies, maps, starts, seeds, config).episodes
    result = EvaluationResult(episodes)
    docs = Path(args.docs) if args.docs else Path(args.out)
    _, summaries = result.write_csv(args.out)  # traces.csv (~100 MB for the full run) stays with the episodes
    if docs != Path(args.out):
        atomic_write_bytes(docs / "summaries.csv", summaries.read_bytes())
    _, table = result.write_ratio_table(docs, "nearest_frontier")
    figures = plot_all(result, docs)
    comparison = paper_comparison(result)
    atomic_write_bytes(docs / "paper_comparison.md", comparison.encode())
    print(table.read_text())
    print(comparison)
    for figure in figures:
        print(f"figure: {figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
