"""What the tuning scripts (``tune_senseexpo.py``, ``tune_tour.py``) share: the training maps, paired ratio rows and
their markdown tables, the shipped defaults of a config class, and a results doc kept as named sections.

A sectioned doc is a head (rewritten on every write) followed by blocks, each between
``<!-- section: NAME {json} -->`` and ``<!-- end section: NAME -->``; the JSON records what the
block was measured with (:func:`write_sections`). A script regenerates one block at a time and
leaves the others as they are, except that a block whose name the script no longer knows (a
removed parameter) leaves the doc.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from senseexpo_gym.atomic import atomic_write_bytes
from senseexpo_gym.evaluation.results import COVERAGE_THRESHOLDS, EpisodeRecord
from senseexpo_gym.evaluation.runner import MapSpec, procedural_maps
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.loaders import kth_xml_training_floors, refuse_test_maps

REFERENCE = "nearest_frontier"
#: The observed-coverage levels the tuning tables report (each one of the summaries' COVERAGE_THRESHOLDS).
LEVELS = (0.5, 0.8, 0.9, 0.95, 0.99)


def shipped_defaults(config_class: type) -> dict[str, Any]:
    """Every field of a policy config dataclass at its shipped default (the base a sweep varies around)."""
    return dataclasses.asdict(config_class())


def training_maps(floors: int, procedural: int, seed: int, data_root: str | None = None) -> list[MapSpec]:
    """A seeded subset of the KTH XML training floors (random starts) plus procedural offices and houses; never a test floor
    (the fixed list of ``loaders.splits``, checked again by ``loaders.refuse_test_maps``, whatever the data root holds)."""
    all_floors = refuse_test_maps(kth_xml_training_floors(data_root), "tuning maps", data_root)
    if floors and not all_floors:
        raise ConfigError(f"tuning maps: no KTH XML training floor under the data root {data_root or '($SENSEEXPO_DATA)'}")
    rng = np.random.default_rng(seed)
    chosen = [all_floors[i] for i in sorted(rng.choice(len(all_floors), size=min(floors, len(all_floors)), replace=False))]
    maps = [MapSpec(p.stem, "kth-xml-train", {"map_source": "file", "map_path": str(p), "start_mode": "random"}) for p in chosen]
    if procedural:
        maps += procedural_maps(procedural, "office", first_seed=100) + procedural_maps(procedural, "house", first_seed=100)
    return maps


def paired_row(episodes: Iterable[EpisodeRecord], policy: str, levels: Sequence[float], reference: str = REFERENCE) -> dict[str, Any]:
    """Paired mean ratios T_policy / T_reference at every level and for the steps to the end, the pairs, the capped
    episodes and the policy's mean final coverage over the pairs (failed episodes left out); times from the episodes' summaries."""
    unknown = [level for level in levels if level not in COVERAGE_THRESHOLDS]
    if unknown:
        raise ConfigError(f"coverage levels {unknown}: the episode summaries hold times to {list(COVERAGE_THRESHOLDS)} only")
    by_key: dict[tuple, dict[str, EpisodeRecord]] = {}
    for record in episodes:
        if record.termination != "error":
            by_key.setdefault((record.key.map, record.key.start, record.key.seed), {})[record.key.policy] = record
    row: dict[str, Any] = {"policy": policy}
    pairs = [(recs[policy], recs[reference]) for recs in by_key.values() if policy in recs and reference in recs]
    for level in levels:
        ratios = []
        for mine, theirs in pairs:
            a, b = mine.summary.time_to_coverage[str(level)], theirs.summary.time_to_coverage[str(level)]
            if a is not None and b is not None and b > 0:
                ratios.append(a / b)
        row[level] = (float(np.mean(ratios)) if ratios else math.nan, len(ratios))
    ends = [mine.summary.steps / theirs.summary.steps for mine, theirs in pairs if theirs.summary.steps > 0]
    row["end"] = (float(np.mean(ends)) if ends else math.nan, len(ends))
    row["capped"] = sum(mine.termination == "max_steps" for mine, _ in pairs)
    row["reference_capped"] = sum(theirs.termination == "max_steps" for _, theirs in pairs)
    row["final"] = float(np.mean([mine.summary.final_coverage for mine, _ in pairs])) if pairs else math.nan
    row["reference_final"] = float(np.mean([theirs.summary.final_coverage for _, theirs in pairs])) if pairs else math.nan
    return row


def table(title: str | None, rows: list[dict[str, Any]], levels: Sequence[float], final_coverage: bool = False) -> list[str]:
    """A markdown table of :func:`paired_row` rows (under a ``###`` title when given); ``final_coverage`` adds that column."""
    head = " | ".join(f"T{round(level * 100)}" for level in levels)
    extra = " mean final coverage |" if final_coverage else ""
    lines = ["", f"### {title}"] if title else []
    lines += ["", f"| configuration | {head} | steps to the end |{extra} capped (NF capped) |",
              "|---|" + "---|" * (len(levels) + 2 + final_coverage)]
    for row in rows:
        cells = [f"{row[level][0]:.3f} ({row[level][1]})" for level in levels]
        final = f" {row['final']:.3f} |" if final_coverage else ""
        lines.append(f"| {row['policy']} | {' | '.join(cells)} | {row['end'][0]:.3f} ({row['end'][1]}) |{final} "
                     f"{row['capped']} ({row['reference_capped']}) |")
    return lines


def episode_minutes(episodes: Iterable[EpisodeRecord]) -> float:
    """Compute time of the episodes in minutes (sum of their per-step wall clocks, reset included): a from-scratch cost
    with one worker that does not depend on how many were reused."""
    return sum(record.summary.wall_s for record in episodes) / 60.0


def command_line(script: str, parser: argparse.ArgumentParser, args: argparse.Namespace, always: Sequence[str] = ()) -> str:
    """``python SCRIPT`` plus every option of ``args`` that differs from its default (and those named in ``always``)."""
    words = ["python", script]
    for action in parser._actions:  # argparse offers no public walk over the options
        if not action.option_strings or action.dest == "help":
            continue
        value = getattr(args, action.dest)
        if value == action.default and action.dest not in always:
            continue
        flag = action.option_strings[-1]
        if isinstance(action, argparse._StoreTrueAction):
            words += [flag] if value else []
        elif isinstance(value, (list, tuple)):
            words += [flag, *map(str, value)]
        else:
            words += [flag, str(value)]
    return " ".join(words)


# ---------------------------------------------------------------------- sectioned docs
_BEGIN = re.compile(r"^<!-- section: (?P<name>[\w.-]+)(?: (?P<meta>\{.*\}))? -->$", re.MULTILINE)


def _end_marker(name: str) -> str:
    return f"<!-- end section: {name} -->"


def read_sections(text: str) -> tuple[str, dict[str, tuple[dict[str, Any], str]]]:
    """(head, {name: (meta, body)}) of a sectioned doc, in the doc's order; a ``ValueError`` for a block without its end."""
    sections: dict[str, tuple[dict[str, Any], str]] = {}
    matches = list(_BEGIN.finditer(text))
    head = text[: matches[0].start()] if matches else text
    for match in matches:
        name = match.group("name")
        end = text.find(_end_marker(name), match.end())
        if end < 0:
            raise ValueError(f"section {name!r} has no '{_end_marker(name)}' line")
        meta = json.loads(match.group("meta")) if match.group("meta") else {}
        sections[name] = (meta, text[match.end(): end].strip("\n"))
    return head.rstrip("\n"), sections


def render_section(name: str, meta: dict[str, Any], body: str) -> str:
    """One block of a sectioned doc: the begin marker with ``meta`` as JSON, the body, the end marker."""
    return f"<!-- section: {name} {json.dumps(meta, sort_keys=True, default=str)} -->\n{body.strip(chr(10))}\n{_end_marker(name)}"


def write_sections(path: Path, head: str, order: Sequence[str], blocks: dict[str, tuple[dict[str, Any], str]]) -> str:
    """Write the sectioned doc at ``path`` atomically: ``head``, then the block of every name of ``order`` that has one
    (blocks of names not in ``order`` are dropped). Returns the text written."""
    text = "\n\n".join([head.rstrip("\n"), *(render_section(name, *blocks[name]) for name in order if name in blocks)]) + "\n"
    atomic_write_bytes(path, text.encode())
    return text
