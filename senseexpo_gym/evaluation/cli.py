"""``senseexpo-bench``: run the exploration benchmark from the command line, write episodes, tables and figures.

Examples::

    senseexpo-bench --quick                                   # embedded procedural maps, about a minute on 1 core
    senseexpo-bench --maps kth mrpb --workers 2 --out runs/paper
    senseexpo-bench --maps procedural:house:5 --policies nearest_frontier senseexpo_frontier --seeds 0 1 2
    senseexpo-bench --maps kth --sweep grid.yaml --backend ray --workers 8      # a parameter sweep on a local Ray instance
    senseexpo-bench --maps kth --backend ray --address 10.0.0.5:6379            # on a running Ray cluster
    senseexpo-bench --maps kth --policies nearest_frontier senseexpo_frontier rl:runs/rl/model.zip   # a trained selector

Every run writes ``OUT/report.html`` (:mod:`senseexpo_gym.evaluation.report`: tables, curves, replays, provenance;
the folder opens offline) and prints where it is; ``--replays N`` renders N episodes per policy into it.

Re-running with the same ``--out`` resumes: an episode whose fingerprint still matches (code,
env and policy configs, checkpoint contents, start, seed) is loaded, not recomputed; the rest is
recomputed and the CLI says how many and which part changed, whichever ``--backend`` ran them.
Failed episodes are kept as failures (left out of every table) unless ``--retry-errors``; any
failure makes the exit status 1. With a benchmark-only predictor (``--predictor oracle`` or
``oracle-map``) every policy's name carries it (``senseexpo_frontier@oracle``); ``summaries.csv``
names every episode's env and policy predictors and their checkpoints' content hashes.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
import time
from pathlib import Path
from typing import Sequence

from senseexpo_gym.cli_common import OneLineArgumentParser, check_predictor_specs, require_writable_folder, run_main
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.evaluation.executor import BACKENDS, RAY_INSTALL_HINT, check_backend, probe_head
from senseexpo_gym.evaluation.fingerprint import describe_code
from senseexpo_gym.evaluation.learned import is_rl_policy, policy_spec
from senseexpo_gym.evaluation.plots import plot_all
from senseexpo_gym.evaluation.replay import REPLAY_FORMATS, ReplaySettings, check_replay_formats, render_replays
from senseexpo_gym.evaluation.report import write_report
from senseexpo_gym.evaluation.runner import (
    REPLAYS_FOLDER, EvaluationConfig, MapSpec, PolicySpec, env_config_for, episode_policy_name, evaluate, parse_map_spec,
    procedural_maps,
)
from senseexpo_gym.policies import POLICY_NAMES

PROG = "senseexpo-bench"

#: ``--quick``: one procedural office floor and four procedural houses, one seed, 1000 steps, two worker processes,
#: the env's default predictor (the shipped SenseExpoNet-S, BCE fine-tune) unless --predictor is given, the paper's
#: comparison (QUICK_POLICIES) unless --policies is given, one replay per policy unless --replays is given, and
#: report.html (the figures in README.md, measured by benchmarks/bench_quick.py).
QUICK_MAX_STEPS = 1000
#: The ``--quick`` policies: nearest frontier, the default SenseExpo planner and MapEx-style (the others: --policies).
QUICK_POLICIES = ("nearest_frontier", "senseexpo_frontier", "mapex")
QUICK_REPLAYS = 1
#: The ``--max-steps`` default outside ``--quick`` when any map is a real map (a collection such as kth, mrpb or
#: houseexpo, or a map file): the 3000-step cap of every results doc (``docs/results/``), so a run ends by the env's
#: rule (``exploration_complete``) as theirs do. Procedural maps alone keep :data:`QUICK_MAX_STEPS`.
REAL_MAP_MAX_STEPS = 3000
QUICK_WORKERS = 2
#: MapEx predicts the global map with LaMa: outside --quick its planner gets the shipped LaMa-S
#: ("--mapex-predictor env" gives it the env's predictor instead).
DEFAULT_MAPEX_PREDICTOR = "lama-s"


def quick_maps() -> list:
    """The ``--quick`` maps: embedded procedural floor plans (no data needed), the office first: its long episodes start
    while the houses' short ones fill the other worker, so no long episode runs alone at the end."""
    return procedural_maps(1, "office") + procedural_maps(4, "house")


def mapex_predictor_specs(values: Sequence[str] | None, quick: bool) -> list[str]:
    """The ``--mapex-predictor`` values split on commas, a shipped ensemble name (``lama-s-ensemble``) expanded to
    its members; [] = the env's predictor (``env``, or none given with --quick)."""
    from senseexpo_gym.predictors.pretrained import ENSEMBLES

    specs = [part.strip() for value in (values or []) for part in str(value).split(",") if part.strip()]
    specs = [member for spec in specs for member in ENSEMBLES.get(spec, (spec,))]
    if not specs:
        specs = [] if quick else [DEFAULT_MAPEX_PREDICTOR]
    if "env" in specs:
        if len(specs) > 1:
            raise ConfigError("--mapex-predictor: 'env' cannot be an ensemble member")
        return []
    return specs


def mapex_overrides(values: Sequence[str] | None, quick: bool, env_id: str, env_overrides: dict) -> dict:
    """The MapEx policy overrides (recorded in run.json): its predictor(s) and the variance method they give.

    Two or more specs are an ensemble (``uncertainty: ensemble``); with one (or the env's
    predictor), the predictor is built once here to record which fallback it gets
    (``mc_dropout`` or ``bernoulli``, see :func:`senseexpo_gym.policies.mapex.resolve_uncertainty`).
    """
    from senseexpo_gym.policies.mapex import resolve_uncertainty
    from senseexpo_gym.predictors.registry import make_predictor

    specs = mapex_predictor_specs(values, quick)
    if len(specs) >= 2:
        return {"predictor": specs, "uncertainty": "ensemble"}
    overrides: dict = {"predictor": specs[0]} if specs else {}
    spec = specs[0] if specs else _env_predictor_spec(env_id, env_overrides)
    overrides["uncertainty"] = resolve_uncertainty([make_predictor(spec)]) if spec is not None else "auto"
    return overrides


def _env_predictor_spec(env_id: str, env_overrides: dict):
    """The predictor the env builds (its preset's, unless overridden); None when it cannot be told here."""
    if "predictor" in env_overrides:
        return env_overrides["predictor"]
    try:
        return env_config_for(env_id, {}).predictor
    except Exception:  # noqa: BLE001 - an unknown env id fails later with its own message
        return None


def parse_maps(values: Sequence[str]) -> list[MapSpec]:
    """The ``--maps`` values as map specs, each map file or folder checked to be of a readable format before anything runs."""
    from senseexpo_gym.loaders import detect_map_format

    maps = [spec for value in values for spec in parse_map_spec(value)]
    if not maps:
        raise ConfigError(f"--maps {' '.join(values)}: no map to run on")
    for spec in maps:
        path = spec.env_overrides.get("map_path")
        if path is None:
            continue
        if Path(path).is_dir() and not any(Path(path).iterdir()):
            raise ConfigError(f"--maps: map folder {path} is empty")
        detect_map_format(path)
    return maps


def default_max_steps(maps: Sequence[MapSpec]) -> int:
    """The ``--max-steps`` default: :data:`REAL_MAP_MAX_STEPS` when any map is not procedural, else :data:`QUICK_MAX_STEPS`."""
    real = any(spec.env_overrides.get("map_source") != "procedural" for spec in maps)
    return REAL_MAP_MAX_STEPS if real else QUICK_MAX_STEPS


def chosen_maps(args: argparse.Namespace) -> tuple[list[MapSpec], bool]:
    """The maps a run goes over and whether it is ``--quick`` (also when no ``--maps`` is given: then the quick maps)."""
    quick = bool(args.quick or not args.maps)
    return (quick_maps() if quick else parse_maps(args.maps)), quick


def resolve_max_steps(args: argparse.Namespace, maps: Sequence[MapSpec], quick: bool) -> int:
    """``--max-steps`` when given, else :data:`QUICK_MAX_STEPS` with ``--quick`` and :func:`default_max_steps` of ``maps`` otherwise."""
    if args.max_steps is not None:
        return args.max_steps
    return QUICK_MAX_STEPS if quick else default_max_steps(maps)


def check_env_id(env_id: str) -> None:
    """A :class:`ConfigError` naming ``env_id`` when it is not a registered Gymnasium id."""
    import gymnasium as gym

    import senseexpo_gym  # noqa: F401  (registers the env ids)

    try:
        gym.spec(env_id)
    except gym.error.Error as exc:
        raise ConfigError(f"--env-id {env_id!r}: {exc}") from exc


def check_executor_flags(backend: str, address: str | None) -> None:
    """Refuse a bad ``--backend`` / ``--address`` (Ray not installed, an address without Ray, a malformed address or one
    where no Ray head answers) before any work."""
    try:
        check_backend(backend, address)
        if address is not None:
            probe_head(address)
    except ConfigError as exc:
        flags = f"--backend {backend}" + (f" --address {address}" if address is not None else "")
        raise ConfigError(f"{flags}: {exc}") from exc


def policies_and_seeds(args: argparse.Namespace) -> tuple[list[PolicySpec], list[int]]:
    """The policy specs (``--policies``, or one per ``--sweep`` grid point) and seeds (``--seeds``, the sweep's, or [0])."""
    from senseexpo_gym.evaluation.sweep import load_sweep

    if args.sweep is None:
        return [policy_spec(name) for name in (args.policies or POLICY_NAMES)], list(args.seeds or [0])
    if args.policies is not None:
        raise ConfigError(f"--sweep {args.sweep} and --policies: give one of them (the sweep file names its policies)")
    sweep = load_sweep(args.sweep)
    if sweep.seeds is not None and args.seeds is not None:
        raise ConfigError(f"--sweep {args.sweep} has seeds {sweep.seeds} and --seeds gives {args.seeds}: give them in one place")
    return sweep.policies, list(args.seeds or sweep.seeds or [0])


def policy_name(value: str) -> str:
    """``--policies`` values: a registered policy or ``rl:PATH`` (the model file is checked later, with the other inputs)."""
    if value in POLICY_NAMES or is_rl_policy(value):
        return value
    choices = ", ".join(repr(name) for name in POLICY_NAMES)
    raise argparse.ArgumentTypeError(f"invalid choice: {value!r} (choose from {choices}, or rl:PATH for a trained model zip)")


def build_parser() -> argparse.ArgumentParser:
    """The ``senseexpo-bench`` argument parser (a bad flag or value: one line on stderr, exit status 2)."""
    parser = OneLineArgumentParser(prog=PROG, description="Run the SenseExpo exploration benchmark.")
    parser.add_argument("--maps", nargs="+", help="map specs: 'procedural[:PRESET[:COUNT]]', a collection (kth, mrpb, houseexpo, ...) or map paths; none = --quick")
    parser.add_argument("--policies", nargs="+", default=None, metavar="POLICY", type=policy_name,
                        help=f"policies to compare: {', '.join(POLICY_NAMES)} (default: all of them), or rl:PATH, a trained "
                             "stable-baselines3 model zip (senseexpo-train-rl; frontier-choice or continuous-goal)")
    parser.add_argument("--sweep", default=None, metavar="FILE",
                        help="a YAML parameter grid (read with PyYAML; JSON works too) instead of --policies: "
                             "'policies: {senseexpo_frontier: {switch_margin: [0.0, 0.2]}, nearest_frontier: {}}' and optionally "
                             "'seeds: [0, 1, 2]'; one policy per combination, named like senseexpo_frontier[switch_margin=0.2]")
    parser.add_argument("--seeds", nargs="+", type=int, default=None, help="episode seeds (env and policy; default 0, or the sweep file's)")
    parser.add_argument("--starts", nargs="+", type=int, help="published start indices (default: every published start of each map)")
    parser.add_argument("--max-steps", type=int, default=None,
                        help=f"time steps before an episode is truncated (default {REAL_MAP_MAX_STEPS} when a map is a real map, "
                             f"a collection or a file, as in docs/results/; {QUICK_MAX_STEPS} on procedural maps and with --quick)")
    parser.add_argument("--workers", type=int, default=None,
                        help=f"parallel workers (default 1; {QUICK_WORKERS} with --quick): processes, or the CPUs of a local Ray instance")
    parser.add_argument("--backend", default="local", choices=BACKENDS,
                        help=f"where episodes run: local (this machine's processes, the default) or ray (Ray tasks; {RAY_INSTALL_HINT})")
    parser.add_argument("--address", default=None, metavar="HOST:PORT",
                        help="with --backend ray: the head of a running Ray cluster (ray start --head --port=6379); "
                             "default: a local Ray instance with --workers CPUs")
    parser.add_argument("--predictor", default=None, help="predictor name or checkpoint for the env (default: the env's)")
    parser.add_argument("--mapex-predictor", nargs="+", default=None, metavar="PREDICTOR",
                        help=f"predictor name or checkpoint for the MapEx planner's global prediction (default {DEFAULT_MAPEX_PREDICTOR}; "
                             "with --quick the env's); 'env' = the env's predictor; several (space- or comma-separated, "
                             "e.g. a.pt b.pt c.pt, or the shipped lama-s-ensemble) = MapEx's ensemble, whose variance scores the frontiers")
    parser.add_argument("--env-id", default="SenseExpo-v0", help="registered env id")
    parser.add_argument("--out", default="senseexpo-bench-results", help="output folder (episodes/, CSV and markdown tables, figures)")
    parser.add_argument("--reference", default=None, help="policy the time ratios are relative to (default nearest_frontier)")
    parser.add_argument("--quick", action="store_true", help="1 procedural office + 4 procedural houses, the env's SenseExpoNet-S, "
                        f"{', '.join(QUICK_POLICIES)} and one replay each, under a minute (the default without --maps)")
    parser.add_argument("--retry-errors", action="store_true", help="rerun the episodes a previous run recorded as failed (default: keep them as failures)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.add_argument("--replays", type=int, default=None, metavar="N",
                        help=f"render the first N episodes of each policy as replays under OUT/replays, as they run (episodes "
                             f"loaded from an earlier run: re-simulated from their records); default 0, {QUICK_REPLAYS} with --quick")
    parser.add_argument("--replay-format", nargs="+", default=["gif"], choices=REPLAY_FORMATS, dest="replay_formats",
                        help="replay formats (mp4 needs the replay extra: pip install 'senseexpo_gym[replay]')")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``senseexpo-bench``; returns the process exit status (2 = bad input, one line on stderr)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    return run_main(PROG, lambda: run_benchmark(args), output=args.out)


def run_benchmark(args: argparse.Namespace) -> int:
    """Check every input and the output folder, run the episodes, write the tables, figures, replays and report.html;
    the exit status."""
    started = time.perf_counter()
    check_executor_flags(args.backend, args.address)
    check_env_id(args.env_id)
    maps, quick = chosen_maps(args)
    replays = args.replays if args.replays is not None else (QUICK_REPLAYS if quick else 0)
    if replays < 0:
        raise ConfigError(f"--replays {replays}: must be >= 0 episodes per policy")
    if replays:
        check_replay_formats(args.replay_formats)
    if quick and args.policies is None and args.sweep is None:
        args.policies = list(QUICK_POLICIES)
    policies, seeds = policies_and_seeds(args)
    names = [spec.name for spec in policies]
    if args.reference is not None and args.reference not in names:
        raise ConfigError(f"--reference {args.reference}: not one of the policies run ({', '.join(names)})")
    workers = args.workers if args.workers is not None else (QUICK_WORKERS if quick else 1)
    env_overrides = {"predictor": args.predictor} if args.predictor else {}
    out = Path(args.out)
    max_steps = resolve_max_steps(args, maps, quick)
    config = EvaluationConfig(env_id=args.env_id, env_overrides=env_overrides, max_steps=max_steps, workers=workers,
                              out_dir=str(out), progress=not args.no_progress, backend=args.backend, address=args.address,
                              replays=replays, replay_settings=ReplaySettings(tuple(args.replay_formats)) if replays else None)
    env_predictor = _env_predictor_spec(args.env_id, env_overrides)
    if env_predictor is not None:  # the env builds it in every episode: a bad one would fail each episode, not the run
        check_predictor_specs([env_predictor])
    uses_mapex = any(spec.registered_name == "mapex" for spec in policies)
    mapex = mapex_overrides(args.mapex_predictor, quick, args.env_id, env_overrides) if uses_mapex else {}
    if isinstance(mapex.get("predictor"), list):  # an ensemble: mapex_overrides builds a single predictor, not its members
        check_predictor_specs(mapex["predictor"])
    swept_predictors = [spec.overrides["predictor"] for spec in policies if "predictor" in spec.overrides]
    check_predictor_specs([p for chosen in swept_predictors for p in (chosen if isinstance(chosen, (list, tuple)) else [chosen])])
    require_writable_folder(out, "output folder")
    # MapEx's planner predictor (--mapex-predictor) under whatever a sweep point sets itself.
    policies = [dataclasses.replace(spec, overrides={**mapex, **spec.overrides}) if spec.registered_name == "mapex" and mapex else spec
                for spec in policies]
    # A benchmark-only env predictor marks every policy's name (nearest_frontier@oracle): --reference names the spec.
    reference = next((episode_policy_name(spec, env_predictor) for spec in policies if spec.name == args.reference), None)
    result = evaluate(policies, maps, args.starts if args.starts else "published", seeds, config, retry_errors=args.retry_errors)
    traces, summaries = result.write_csv(out)
    _, table = result.write_ratio_table(out, reference)
    figures = plot_all(result, out)
    errors = [e for e in result.episodes if e.termination == "error"]
    print(table.read_text())
    print(f"{describe_code()}: {result.resume.describe()}")
    print(f"{len(result.episodes)} episodes ({len(errors)} failed, at most {max_steps} steps each) -> {summaries}, {traces}, {table}")
    for figure in figures:
        print(f"figure: {figure}")
    rendered = render_replays(result.episodes, out / REPLAYS_FOLDER, replays, args.replay_formats,
                              progress=not args.no_progress) if replays else {}
    for paths in rendered.values():
        print(f"replay: {', '.join(map(str, paths))}")
    command = " ".join(["senseexpo-bench", *map(shlex.quote, args.argv)]) if getattr(args, "argv", None) is not None else None
    report = write_report(out, result, reference, figures, rendered, command, time.perf_counter() - started)
    for e in errors:
        print(f"{PROG}: episode {e.key.episode_id} failed: {e.error}", file=sys.stderr)
    if errors:
        print(f"{PROG}: {len(errors)} of {len(result.episodes)} episodes failed (left out of every table; "
              "rerun with --retry-errors to retry them)", file=sys.stderr)
    print(f"report: {report.resolve()}")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
