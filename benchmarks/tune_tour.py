"""Tune the SenseExpo tour planner on TRAINING maps only and write its sensitivity table.

Maps: a seeded subset of the KTH XML training floors (``loaders.kth_xml_training_floors()``:
never one of the fixed test floors of ``loaders.splits``) and procedural floor plans, from seeded random starts
(:func:`tuning_common.training_maps`). Every configuration runs through the one evaluation loop
beside nearest frontier and the greedy SenseExpo planner on the same (map, start, seed) episodes,
so every figure is a paired ratio measured in this run; nothing is reused from another commit.
One parameter is varied at a time around :data:`BASE` (a sensitivity sweep)::

    python benchmarks/tune_tour.py --floors 6 --procedural 1 --seeds 0 --workers 2 \\
        --predictors none senseexpo-s oracle-map --out runs/tune-tour --doc docs/results/tour/tuning_sensitivity.md

``--predictors`` runs the base tour and the greedy planner with each env predictor: the
prediction's value on training floors, and the choice of the env's default predictor. Re-running
with the same ``--out`` and unchanged code resumes (an episode is reused only when its
fingerprint, code included, matches).
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path
from typing import Any

from senseexpo_gym.atomic import atomic_write_bytes
from senseexpo_gym.evaluation.predictor_identity import benchmark_policy_name, with_predictor_suffix
from senseexpo_gym.evaluation.runner import EvaluationConfig, PolicySpec, evaluate
from senseexpo_gym.policies.known_map_tour import CEILING_VARIANTS
from senseexpo_gym.policies import ExplorationPolicy, make_policy
from tuning_common import LEVELS, REFERENCE, paired_row, table, training_maps

#: The configuration every sweep varies around: the shipped defaults, spelled out so the table says what it varied.
BASE: dict[str, Any] = {"dbscan_eps_m": 0.3, "max_cluster_extent_m": 3.0, "gain_radius_m": 8.0, "unpredicted_free_weight": 0.5,
                        "global_gains": True, "viewpoint_radius_m": 1.5, "max_tour_viewpoints": 30, "finish_weight": 1.0,
                        "replan_every_steps": 5, "replan_gain_change": 0.2, "switch_margin": 0.1}
#: One-at-a-time variations around BASE: parameter -> values tried.
SWEEP: dict[str, list[Any]] = {
    "finish_weight": [0.0, 0.3, 0.6, 2.0],
    "max_tour_viewpoints": [80],
    "switch_margin": [0.3],
}
#: The known-map ceiling (benchmark only: it reads the ground truth): its race and its finish variant.
CEILINGS = CEILING_VARIANTS
GREEDY = "senseexpo_frontier"


def tour_with(overrides: dict[str, Any], env: Any) -> ExplorationPolicy:
    """Policy factory for the sweep (top level so worker processes can unpickle it); the env's predictor feeds the gains."""
    return make_policy("senseexpo_tour", predictor=env.unwrapped.predictor, **overrides)


def configurations(only: list[str] | None) -> dict[str, dict[str, Any]]:
    """Name -> tour overrides: the base and every one-at-a-time variation (of the ``only`` parameters, if given)."""
    configs = {"base": dict(BASE)}
    for name, values in SWEEP.items():
        if not only or name in only:
            for value in values:
                configs[f"{name}={value}"] = {**BASE, name: value}
    return configs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--floors", type=int, default=6, help="KTH XML training floors (seeded subset)")
    parser.add_argument("--procedural", type=int, default=1, help="procedural offices and houses (each)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="episode seeds (each draws a random start)")
    parser.add_argument("--map-seed", type=int, default=0, help="seed of the floor subset")
    parser.add_argument("--predictor", default="senseexpo-s-bce", help="env predictor of the sweep (name or checkpoint)")
    parser.add_argument("--predictors", nargs="*", default=[], help="also run the base tour and the greedy planner with these env predictors")
    parser.add_argument("--only", nargs="*", help="sweep only these parameters (none given: every one; --only with no names: the base alone)")
    parser.add_argument("--max-steps", type=int, default=3000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="runs/tune-tour")
    parser.add_argument("--doc", default=None, help="also write the table here (e.g. docs/results/tour/tuning_sensitivity.md)")
    parser.add_argument("--data-root", default=None, help="folder holding kth/ (default: $SENSEEXPO_DATA or ../shared/maps)")
    args = parser.parse_args(argv)

    started = time.perf_counter()
    maps = training_maps(args.floors, args.procedural, args.map_seed, args.data_root)
    configs = {"base": dict(BASE)} if args.only == [] else configurations(args.only)

    def run(predictor: str, named: dict[str, dict[str, Any]], folder: str, references: bool = True):
        """Episodes of the tour configurations ``named`` and the greedy planner with ``predictor``; with ``references``
        also nearest frontier and the ceiling (they ignore the predictor: their episodes pair with every group)."""
        ceilings = [PolicySpec(name, dict(overrides), base_policy="known_map_tour") for name, overrides in CEILINGS.items()]
        policies = ([REFERENCE, *ceilings] if references else []) + [GREEDY] + [PolicySpec(f"tour[{name}]", overrides, functools.partial(tour_with, overrides))
                                          for name, overrides in named.items()]
        config = EvaluationConfig(env_overrides={"predictor": predictor}, max_steps=args.max_steps, workers=args.workers,
                                  out_dir=str(Path(args.out) / folder))
        return evaluate(policies, maps, starts=[None], seeds=args.seeds, config=config)

    # The evaluation loop stores an episode with a benchmark-only predictor (oracle-map) as policy@predictor.
    sweep = run(args.predictor, configs, f"predictor-{Path(args.predictor).stem}")
    reference = benchmark_policy_name(REFERENCE, [args.predictor])
    swept = [*CEILINGS, GREEDY, *(f"tour[{n}]" for n in configs)]
    sections = [table(f"Tour parameters (env predictor {args.predictor}); paired mean T / nearest frontier's T",
                      [paired_row(sweep.episodes, benchmark_policy_name(name, [args.predictor]), LEVELS, reference) for name in swept], LEVELS)]
    for predictor in args.predictors:
        group = sweep if predictor == args.predictor else run(predictor, {"base": dict(BASE)}, f"predictor-{Path(predictor).stem}",
                                                              references=False)
        episodes = [*(e for e in sweep.episodes if e.key.policy == reference), *group.episodes]
        rows = [paired_row(episodes, benchmark_policy_name(name, [predictor]), LEVELS, reference) for name in (GREEDY, "tour[base]")]
        for row in rows:
            row["policy"] = with_predictor_suffix(row["policy"], predictor)
        sections.append(table(f"Env predictor {predictor} (nearest frontier ignores it)", rows, LEVELS))
    lines = [f"# Tour planner sensitivity on training maps", "",
             f"{len(maps)} maps ({', '.join(m.name for m in maps)}) x seeds {args.seeds}, random starts, cap {args.max_steps} steps; "
             "each cell the paired mean over episodes of T(policy) / T(nearest frontier) to the observed coverage level "
             "(the number of pairs in brackets), and of the steps to the env's end. Base: "
             + ", ".join(f"`{k}={v}`" for k, v in BASE.items()) + ".", "",
             "Regenerate (from scratch, this code): `python benchmarks/tune_tour.py " + " ".join(argv if argv is not None else sys.argv[1:]) + "`"
             f" ({(time.perf_counter() - started) / 60:.0f} min on this machine)."]
    for section in sections:
        lines += section
    text = "\n".join(lines) + "\n"
    atomic_write_bytes(Path(args.out) / "sensitivity.md", text.encode())
    if args.doc:
        Path(args.doc).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(Path(args.doc), text.encode())
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
