"""The tuning scripts (``benchmarks/tune_senseexpo.py``, ``tune_tour.py``) and the doc they write: cheap checks, no episodes.

The base configuration is the shipped defaults, every swept value is a valid non-default setting,
and ``docs/results/real_floors/tuning_sensitivity.md`` has a block only for a known section, names
only parameters the configs have, and marks every block not measured at the current defaults stale.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
from pathlib import Path

import pytest

from senseexpo_gym.envs.config import ExplorationConfig
from senseexpo_gym.policies import SenseExpoFrontierConfig, SenseExpoTourConfig, policy_config
from senseexpo_gym.predictors.pretrained import PRETRAINED
from senseexpo_gym.predictors.registry import CALIBRATED_PREDICTORS

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))  # the scripts import their shared module by name, as when run from there

import tune_senseexpo  # noqa: E402
import tune_tour  # noqa: E402
import tuning_common  # noqa: E402

DOC = REPO / "docs" / "results" / "real_floors" / "tuning_sensitivity.md"
PLANNER_FIELDS = {f.name for f in dataclasses.fields(SenseExpoFrontierConfig)}
ENV_FIELDS = {f.name for f in dataclasses.fields(ExplorationConfig)}


def test_base_is_the_shipped_defaults() -> None:
    """Every sweep varies around the config class's defaults and the env's, not a restated copy of them."""
    assert tune_senseexpo.BASE == dataclasses.asdict(SenseExpoFrontierConfig())
    env = ExplorationConfig()
    assert tune_senseexpo.env_defaults() == {name: getattr(env, name) for name in tune_senseexpo.ENV_FIELDS}


def test_tour_base_is_the_shipped_defaults() -> None:
    """tune_tour spells its base out: every value must still be the shipped default."""
    defaults = dataclasses.asdict(SenseExpoTourConfig())
    assert {k: v for k, v in tune_tour.BASE.items() if defaults.get(k, "missing") != v} == {}


@pytest.mark.parametrize("name", list(tune_senseexpo.SECTIONS))
def test_every_swept_value_is_a_valid_non_default_setting(name: str) -> None:
    """A section sweeps only fields the configs have, to values they accept and that differ from the base."""
    section = tune_senseexpo.SECTIONS[name]
    assert section.planner or section.env or section.predictors, f"section {name} varies nothing"
    for label, overrides in section.planner.items():
        assert set(overrides) <= PLANNER_FIELDS, f"{name}/{label}: {set(overrides) - PLANNER_FIELDS} not in SenseExpoFrontierConfig"
        policy_config("senseexpo_frontier", **overrides)
        assert any(tune_senseexpo.BASE[k] != v for k, v in overrides.items()), f"{name}/{label} equals the base"
    for label, overrides in section.env.items():
        assert set(overrides) <= ENV_FIELDS, f"{name}/{label}: {set(overrides) - ENV_FIELDS} not in ExplorationConfig"
        ExplorationConfig(**overrides)
        assert any(getattr(ExplorationConfig(), k) != v for k, v in overrides.items()), f"{name}/{label} equals the default"
    for predictor in section.predictors:
        assert predictor in PRETRAINED or predictor in CALIBRATED_PREDICTORS


def test_episode_counts() -> None:
    """Nearest frontier and the base run once per section; the env and predictor groups run only the planners they vary."""
    count = tune_senseexpo.episode_count
    sections = tune_senseexpo.SECTIONS
    assert count(sections["closeout"], "senseexpo-s-bce", maps=8, seeds=1) == (2 + 2) * 8
    assert count(sections["env"], "senseexpo-s-bce", maps=8, seeds=1) == (2 + 4) * 8
    assert count(sections["predictors"], "senseexpo-s-bce", maps=8, seeds=1) == (3 + 2 * 2) * 8


def test_doc_has_only_known_sections_at_current_defaults() -> None:
    """A block for every section and no other; a block not marked stale was measured around the current base and env defaults."""
    head, blocks = tuning_common.read_sections(DOC.read_text())
    assert set(blocks) == set(tune_senseexpo.SECTIONS), f"sections {set(blocks) ^ set(tune_senseexpo.SECTIONS)} unknown or missing"
    for name, (meta, body) in blocks.items():
        assert body.startswith(tune_senseexpo.section_heading(name)), f"section {name}: heading"
        if meta.get("stale"):
            assert "**Stale**" in body and f"--section {name}" in body, f"stale section {name} must say so and how to regenerate it"
        else:
            assert tune_senseexpo.base_changes(meta) == [], f"section {name} is not at the current defaults: regenerate or mark it stale"
            assert meta["command"].startswith(f"python {tune_senseexpo.SCRIPT} --section {name}") and meta["wall_min"] > 0


def test_doc_names_only_parameters_the_configs_have() -> None:
    """Every ``parameter=value`` the doc names is a field of the planner's or the env's config (a removed one leaves the doc)."""
    named = set(re.findall(r"\b([a-z][a-z0-9]*(?:_[a-z0-9]+)+) ?=", DOC.read_text()))
    assert named - PLANNER_FIELDS - ENV_FIELDS == set()


def test_sectioned_doc_round_trip_drops_unknown_and_marks_stale(tmp_path: Path) -> None:
    """Blocks survive a write / read; an unknown name is dropped; a block around another base is marked stale on write."""
    path = tmp_path / "doc.md"
    heading = tune_senseexpo.section_heading("tabu")
    old_base = {**tune_senseexpo.BASE, "closeout_gain_m2": 0.0}
    blocks = {"tabu": ({"base": old_base, "env": tune_senseexpo.env_defaults(), "commit": "abc", "command": "cmd --section tabu",
                        "episode_min": 12.0}, f"{heading}\n\ntable"),
              "pocket_radius_m": ({}, "## gone")}
    tuning_common.write_sections(path, "# head", list(tune_senseexpo.SECTIONS), blocks)
    head, stored = tuning_common.read_sections(path.read_text())
    assert head == "# head" and list(stored) == ["tabu"] and stored["tabu"] == blocks["tabu"]
    tune_senseexpo.mark_stale_blocks(stored, fresh=set(), commands={n: f"cmd --section {n}" for n in tune_senseexpo.SECTIONS})
    meta, body = stored["tabu"]
    assert "closeout_gain_m2 0.0 -> 3.0" in meta["stale"] and body.startswith(heading)
    assert "**Stale**" in body and "`cmd --section tabu` (~12 min" in body


def test_command_line_lists_the_options_that_differ() -> None:
    """The recorded command names every option that differs from its default and those asked for, nothing else."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--section", nargs="+", default=["a", "b"])
    parser.add_argument("--floors", type=int, default=6)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--plan", action="store_true")
    args = parser.parse_args(["--section", "a", "--seeds", "0", "1"])
    assert tuning_common.command_line("s.py", parser, args, always=("workers",)) == "python s.py --section a --seeds 0 1 --workers 1"
    assert tuning_common.command_line("s.py", parser, parser.parse_args(["--plan"])) == "python s.py --plan"
