"""Tune the SenseExpo planner's free parameters on TRAINING maps only and write its sensitivity doc, one section per command.

Maps: a seeded subset of the KTH XML training floors (``loaders.kth_xml_training_floors()``:
never one of the fixed test floors of ``loaders.splits``) and procedural floor plans, each from seeded random starts
(:func:`tuning_common.training_maps`). Every configuration runs through the one evaluation loop
(``senseexpo_gym.evaluation.evaluate``) beside nearest frontier on the same (map, start, seed)
episodes, so every figure is a paired ratio measured in this run. One parameter (or one
coherent group) is varied at a time around :data:`BASE`, the shipped defaults of
``SenseExpoFrontierConfig`` read from the class, in the env's defaults (predictor,
``predict_every_steps``, ``window_cells`` from ``ExplorationConfig``): a sensitivity sweep, not
a full grid. Each section of :data:`SECTIONS` regenerates by its own command and rewrites only its
block of the doc, atomically (the other blocks are kept; a block whose name is not in
:data:`SECTIONS`, such as a removed parameter's, leaves the doc)::

    python benchmarks/tune_senseexpo.py --section closeout --workers 1 --doc docs/results/real_floors/tuning_sensitivity.md

Without ``--section`` every section runs, one after another; ``--plan`` prints each section's
episode count and command and runs nothing. Re-running with the same ``--out`` resumes, and the
sections share their nearest frontier and base episodes through it, but an episode is reused only
when its fingerprint (code, env and policy configs, checkpoints) matches: nothing is paired
across commits. A block records its command, the commit, its wall time in that call and the
compute of all its episodes (its cost from scratch with one worker, reused episodes included).
A stored block measured around another base configuration is marked stale when the doc is written.
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from senseexpo_gym.envs.config import ExplorationConfig
from senseexpo_gym.evaluation.fingerprint import describe_code, git_commit
from senseexpo_gym.evaluation.results import EpisodeRecord
from senseexpo_gym.evaluation.runner import EvaluationConfig, MapSpec, PolicySpec, evaluate
from senseexpo_gym.policies import SenseExpoFrontierConfig
from tuning_common import (
    LEVELS, REFERENCE, command_line, episode_minutes, paired_row, read_sections, shipped_defaults, table, training_maps, write_sections,
)

SCRIPT = "benchmarks/tune_senseexpo.py"
POLICY = "senseexpo_frontier"
#: The configuration every sweep varies around: the shipped defaults, every field, read from the config class.
BASE: dict[str, Any] = shipped_defaults(SenseExpoFrontierConfig)
#: The env settings the sections run in (and the env section varies): the shipped env defaults.
ENV_FIELDS = ("predictor", "predict_every_steps", "window_cells")
ALGORITHM1: dict[str, Any] = {"variant": "algorithm1"}


def env_defaults() -> dict[str, Any]:
    """The shipped ``ExplorationConfig`` values of :data:`ENV_FIELDS`."""
    config = ExplorationConfig()
    return {name: getattr(config, name) for name in ENV_FIELDS}


def one_at_a_time(sweep: dict[str, list[Any]]) -> dict[str, dict[str, Any]]:
    """Label ``name=value`` -> that single override, for every value of every parameter of ``sweep``."""
    return {f"{name}={value}": {name: value} for name, values in sweep.items() for value in values}


@dataclass(frozen=True)
class Section:
    """One block of the doc: planner variants in the base env, base-planner env variants, or other env predictors."""

    title: str
    about: str
    planner: dict[str, dict[str, Any]] = field(default_factory=dict)
    env: dict[str, dict[str, Any]] = field(default_factory=dict)
    predictors: tuple[str, ...] = ()


SECTIONS: dict[str, Section] = {
    "utility": Section(
        "Utility form, and the paper's Algorithm 1",
        "The default ratio utility `gain / max(cost, min_cost_m)` against the paper's difference form `gain - w * cost` "
        "at several weights `w` (`gain_weight_m2_per_m`, m² of predicted free area per metre of path), and Algorithm 1 "
        "as the paper writes it (`variant=\"algorithm1\"`: frontier size against straight-line distance, no re-selection).",
        planner={"algorithm1": ALGORITHM1,
                 **{f"utility=difference,w={w}": {"utility": "difference", "gain_weight_m2_per_m": w} for w in (1.0, 2.0, 4.0)}}),
    "parameters": Section(
        "Gain, cost and selection parameters",
        "How far behind a frontier its predicted gain counts (`gain_radius_m`), what a never-predicted cell counts "
        "(`unpredicted_free_weight`), the smallest path cost the ratio divides by (`min_cost_m`), how much better a new "
        "goal must be to switch (`switch_margin`), the DBSCAN core threshold (`dbscan_min_samples`) and re-selection on "
        "every prediction (`reselect_on_prediction`).",
        planner=one_at_a_time({"min_cost_m": [3.0], "gain_radius_m": [4.0, 16.0], "unpredicted_free_weight": [0.0, 1.0],
                               "switch_margin": [0.0, 0.5], "dbscan_min_samples": [1], "reselect_on_prediction": [False]})),
    "tabu": Section(
        "Re-selection tabu",
        "A place that re-selection gave up `reselect_tabu_after` times within `reselect_tabu_steps` steps (goals within "
        "`reselect_tabu_radius_m`) is no re-selection candidate until those expire, so a prediction that flickers as the "
        "robot moves cannot make it shuttle between two goals (`reselect_tabu_steps=0`: no tabu).",
        planner=one_at_a_time({"reselect_tabu_after": [1], "reselect_tabu_steps": [0, 20, 50]})),
    "closeout": Section(
        "End of the episode: close out like nearest frontier",
        "The env alone decides when exploration is complete (`senseexpo_gym/core/completion.py`), so an episode ends "
        "only once every frontier region the robot can reach was visited or given up, including those behind a "
        "predicted wall. Close-out: once no reachable cluster is predicted to open `closeout_gain_m2` or more, the goal "
        "is the nearest region of the env's rule, as nearest frontier chooses (`closeout_gain_m2=0.0`: never). "
        "*Steps to the end* and *capped* are the figures it acts on.",
        planner=one_at_a_time({"closeout_gain_m2": [0.0, 10.0]})),
    "env": Section(
        "How often to predict and the window size (env parameters, base planner)",
        "The env runs its predictor every `predict_every_steps` steps on a `window_cells`-cell square window (0.1 m "
        "cells). Nearest frontier never reads the prediction, so its episodes in the base env are the reference of "
        "every env variant (its trajectory is the same in each).",
        env=one_at_a_time({"predict_every_steps": [2, 10], "window_cells": [192, 320]})),
    "predictors": Section(
        "Which env predictor makes each variant fastest",
        "The base planner and Algorithm 1 with the env's default predictor and with the others shipped (the paper-loss "
        "SenseExpoNet-S `senseexpo-s`, and the same with the temperature fitted on kth-val, `senseexpo-s-calibrated`). "
        "Nearest frontier ignores the predictor; its episodes in the base env are the reference.",
        predictors=("senseexpo-s", "senseexpo-s-calibrated")),
    "finish": Section(
        "Leaving an area: pockets first, or the race",
        "A gain race leaves small pockets behind (room corners beside a door, frontiers with a predicted wall behind "
        "them, which the planner's frontier set leaves out) and comes back for each at the end. With "
        "`leave_clear_radius_m` > 0, before heading for a goal farther than that, the nearest region of the env's end "
        "rule within that many path metres is visited first (`0.0`: never; the default is in `base`).",
        planner=one_at_a_time({"leave_clear_radius_m": [0.0, 4.0]})),
}


@dataclass(frozen=True)
class Group:
    """One evaluate call of a section: its folder under ``--out``, env overrides, planner labels -> (overrides, row name)."""

    folder: str
    env: dict[str, Any]
    planners: dict[str, tuple[dict[str, Any], str]]
    reference: bool = False


def groups(section: Section, predictor: str) -> list[Group]:
    """The evaluate calls of ``section`` with env predictor ``predictor``: first the base env (with nearest frontier)."""
    defaults = env_defaults()
    at = f"@{predictor}" if section.predictors else ""
    planners = {"base": ({}, "base" + at), **{label: (o, label + at) for label, o in section.planner.items()}}
    if section.predictors:
        planners["algorithm1"] = (ALGORITHM1, "algorithm1" + at)
    if section.env:
        planners["base"] = ({}, "base (" + ", ".join(f"{k}={defaults[k]}" for k in sorted({k for o in section.env.values() for k in o})) + ")")
    out = [Group("base-env", {"predictor": predictor}, planners, reference=True)]
    out += [Group(f"env-{label}", {"predictor": predictor, **overrides}, {"base": ({}, label)}) for label, overrides in section.env.items()]
    out += [Group(f"predictor-{Path(p).stem}", {"predictor": p}, {"base": ({}, f"base@{p}"), "algorithm1": (ALGORITHM1, f"algorithm1@{p}")})
            for p in section.predictors if p != predictor]
    return out


def policy_label(label: str) -> str:
    """The evaluation's policy name of a planner configuration."""
    return f"sx[{label}]"


def episode_count(section: Section, predictor: str, maps: int, seeds: int) -> int:
    """Episodes ``section`` runs (reused ones included)."""
    return sum(len(g.planners) + g.reference for g in groups(section, predictor)) * maps * seeds


def run_section(section: Section, maps: list[MapSpec], args: argparse.Namespace) -> tuple[list[dict[str, Any]], list[EpisodeRecord], dict[str, int]]:
    """Run ``section``'s episodes; returns its table rows, every episode it used and how many were run / reused / failed."""
    rows, episodes, reference = [], [], []
    counts = {"run": 0, "reused": 0, "failed": 0}
    for group in groups(section, args.predictor):
        policies = ([REFERENCE] if group.reference else []) + [
            PolicySpec(policy_label(label), dict(overrides), base_policy=POLICY) for label, (overrides, _) in group.planners.items()]
        config = EvaluationConfig(env_overrides=group.env, max_steps=args.max_steps, workers=args.workers, out_dir=str(Path(args.out) / group.folder))
        result = evaluate(policies, maps, starts=[None], seeds=args.seeds, config=config)
        if group.reference:
            reference = [e for e in result.episodes if e.key.policy == REFERENCE]
        counts["run"] += result.resume.new + result.resume.stale + result.resume.retried_errors
        counts["reused"] += result.resume.reused
        counts["failed"] += sum(e.termination == "error" for e in result.episodes)
        episodes += result.episodes
        mine = [e for e in result.episodes if e.key.policy != REFERENCE]
        for label, (_, shown) in group.planners.items():
            row = paired_row([*reference, *mine], policy_label(label), LEVELS)
            rows.append({**row, "policy": shown})
    rows.append(paired_row(reference, REFERENCE, LEVELS))
    return rows, episodes, counts


def section_heading(name: str) -> str:
    """The ``##`` heading of a section: its number in :data:`SECTIONS`, title and name."""
    return f"## {list(SECTIONS).index(name) + 1}. {SECTIONS[name].title} (`--section {name}`)"


def stale_note(why: str, command: str, minutes: float | None) -> str:
    """The line that marks a block as not measured at the current code and defaults."""
    cost = f" (~{minutes:.0f} min with one worker)" if minutes else ""
    return f"**Stale**: {why}; regenerate with `{command}`{cost}."


def base_changes(meta: dict[str, Any]) -> list[str]:
    """How the base a stored block was measured around differs from the current one (empty: the same)."""
    changes = []
    for recorded, current in ((meta.get("base", {}), BASE), (meta.get("env", {}), env_defaults())):
        for key in sorted(set(recorded) | set(current)):
            if recorded.get(key, "absent") != current.get(key, "absent"):
                changes.append(f"{key} {recorded.get(key, 'absent')!r} -> {current.get(key, 'absent')!r}")
    return changes


def mark_stale_blocks(blocks: dict[str, tuple[dict[str, Any], str]], fresh: set[str], commands: dict[str, str]) -> None:
    """Mark (in place) every stored block not regenerated now whose recorded base differs from the current one as stale."""
    for name, (meta, body) in list(blocks.items()):
        if name in fresh or name not in SECTIONS or meta.get("stale"):
            continue
        changes = base_changes(meta)
        if changes:
            heading, _, rest = body.partition("\n")
            why = f"measured at commit {meta.get('commit')} around another base ({'; '.join(changes)})"
            note = stale_note(why, meta.get("command") or commands[name], meta.get("episode_min"))
            blocks[name] = ({**meta, "stale": why, "estimate_min": meta.get("episode_min")}, f"{heading}\n\n{note}\n{rest}")


def head_text(blocks: dict[str, tuple[dict[str, Any], str]], commands: dict[str, str]) -> str:
    """The doc's head: what every section measures, the base configuration, and the index of sections with their status."""
    env = env_defaults()
    lines = [
        "# Tuning the SenseExpo planner (training maps only)", "",
        f"Generated by `{SCRIPT}`, one section per command (`--section NAME`); each section is measured from scratch at "
        "the code and shipped defaults of the commit it names, and rewrites only its own block. Maps: a seeded subset of "
        "the KTH XML training floors (never one of the 11 KTH test floors of `senseexpo_gym/loaders/splits.py`) and procedural offices and houses (generator seed "
        "100), from the env's seeded random starts. Every configuration runs the same episodes as nearest frontier, in "
        "the same run (an episode is reused only from the same `--out` with a matching fingerprint: code, env and policy "
        "configs, checkpoints). Each T cell: the mean over episodes of T(configuration) / T(nearest frontier) to that "
        "**observed** coverage level (episodes where both reached it in brackets); *steps to the end*: the same ratio of "
        "the episode's length (the env decides when exploration is complete); *capped*: episodes that hit the step cap "
        "(nearest frontier's in brackets). One parameter (or group) is varied at a time around `base`.", "",
        "`base` = every field of `SenseExpoFrontierConfig` at its shipped default (read from the class): "
        + ", ".join(f"`{k}={v!r}`" for k, v in BASE.items()) + "; env: " + ", ".join(f"`{k}={v!r}`" for k, v in env.items())
        + ". Times: *wall* with the workers its command names (`OMP_NUM_THREADS=1` each) on a 2-core machine shared with other work; *episode compute* is the "
        "sum of the episodes' own wall clocks, so it is a section's cost from scratch even where episodes were reused.", "",
        "| section | status | regenerate with | time |", "|---|---|---|---|",
    ]
    for name in SECTIONS:
        meta = blocks.get(name, ({}, ""))[0]
        if name not in blocks:
            status, cost = "not measured yet", "?"
        elif meta.get("stale"):
            status = "**stale**: " + str(meta["stale"])
            cost = f"~{meta['estimate_min']:.0f} min (estimate)" if meta.get("estimate_min") else "?"
        else:
            status = f"current at commit {meta.get('commit')}"
            cost = f"{meta['wall_min']:.1f} min wall, {meta['episode_min']:.1f} min episode compute"
        lines.append(f"| {list(SECTIONS).index(name) + 1}. {name} | {status} | `{meta.get('command') or commands[name]}` | {cost} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--section", nargs="+", choices=list(SECTIONS), default=list(SECTIONS), help="sections to regenerate (default: all)")
    parser.add_argument("--floors", type=int, default=6, help="KTH XML training floors (seeded subset)")
    parser.add_argument("--procedural", type=int, default=1, help="procedural offices and houses (each)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="episode seeds (each draws a random start)")
    parser.add_argument("--map-seed", type=int, default=0, help="seed of the floor subset")
    parser.add_argument("--first-maps", type=int, default=None,
                        help="only the first N maps of the set: a cheaper slice, whose episodes a full run in the same --out reuses")
    parser.add_argument("--predictor", default=env_defaults()["predictor"], help="env predictor of the base env (default: the env's)")
    parser.add_argument("--max-steps", type=int, default=3000)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", default="runs/tune-senseexpo", help="episode store (resume) and its own copy of the doc")
    parser.add_argument("--doc", default=None, help="also update this doc (docs/results/real_floors/tuning_sensitivity.md)")
    parser.add_argument("--plan", action="store_true", help="print each section's episode count and command; run nothing")
    parser.add_argument("--data-root", default=None, help="folder holding kth/ (default: $SENSEEXPO_DATA or ../shared/maps)")
    args = parser.parse_args(argv)

    maps = training_maps(args.floors, args.procedural, args.map_seed, args.data_root)[: args.first_maps]
    commands = {}
    for name in SECTIONS:
        one = copy.copy(args)
        one.section, one.plan = [name], False
        commands[name] = command_line(SCRIPT, parser, one, always=("section", "workers"))
    if args.plan:
        for name in args.section:
            print(f"{name}: {episode_count(SECTIONS[name], args.predictor, len(maps), len(args.seeds))} episodes: {commands[name]}")
        return 0

    fresh: dict[str, tuple[dict[str, Any], str]] = {}
    for name in args.section:
        started = time.perf_counter()
        rows, episodes, counts = run_section(SECTIONS[name], maps, args)
        wall_min = (time.perf_counter() - started) / 60.0
        meta = {"commit": (git_commit() or "unknown")[:10], "command": commands[name], "base": BASE,
                "env": {**env_defaults(), "predictor": args.predictor}, "wall_min": round(wall_min, 2),
                "episode_min": round(episode_minutes(episodes), 2), "episodes": len(episodes), **counts}
        failed = f", {counts['failed']} failed (left out of the pairs)" if counts["failed"] else ""
        body = [section_heading(name), "", SECTIONS[name].about, "",
                f"Measured with `{commands[name]}` at {describe_code()}: {len(maps)} maps ({', '.join(m.name for m in maps)}) "
                f"x seeds {args.seeds}, cap {args.max_steps} steps; {len(episodes)} episodes ({counts['run']} run, "
                f"{counts['reused']} reused from `--out`{failed}) in {wall_min:.1f} min wall; episode compute "
                f"{meta['episode_min']:.1f} min.", *table(None, rows, LEVELS, final_coverage=True)]
        fresh[name] = (meta, "\n".join(body))
        print("\n".join(body) + "\n")

    for path in [Path(args.out) / "sensitivity.md", *([Path(args.doc)] if args.doc else [])]:
        blocks = {**(read_sections(path.read_text())[1] if path.is_file() else {}), **fresh}
        mark_stale_blocks(blocks, set(fresh), commands)
        write_sections(path, head_text(blocks, commands), list(SECTIONS), blocks)
    return 0


if __name__ == "__main__":
    sys.exit(main())
