"""Every result names its predictors: ``@oracle`` in policy names, predictor columns with content hashes, merges kept apart."""

from __future__ import annotations

import csv
import hashlib
import importlib.util
import json
import shutil
from pathlib import Path

import pytest

from senseexpo_gym.evaluation import EvaluationConfig, EvaluationResult, PolicySpec, evaluate, procedural_maps
from senseexpo_gym.evaluation.results import PREDICTOR_COLUMNS, EPISODES_FOLDER, merge_summary_rows
from senseexpo_gym.evaluation.runner import episode_policy_name
from senseexpo_gym.predictors import benchmark_only_predictors, is_benchmark_only, make_predictor
from senseexpo_gym.predictors.pretrained import pretrained_checkpoint_path
from senseexpo_gym.predictors.torch_predictor import checkpoint_onnx_path

PAIRED_RATIOS = Path(__file__).resolve().parents[1] / "benchmarks" / "paired_ratios.py"
FLAT = procedural_maps(1, "flat")  # one small procedural floor, one published start


def read_csv(path: Path) -> list[dict[str, str]]:
    """The rows of a CSV file."""
    with open(path, newline="") as stream:
        return list(csv.DictReader(stream))


def load_paired_ratios():
    """``benchmarks/paired_ratios.py`` as a module (benchmarks are scripts, not a package)."""
    spec = importlib.util.spec_from_file_location("paired_ratios", PAIRED_RATIOS)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_benchmark_only_predictors_are_the_ones_that_read_the_ground_truth():
    assert benchmark_only_predictors() == ["oracle", "oracle-map"]
    assert is_benchmark_only("oracle") and is_benchmark_only(make_predictor("oracle-map"))
    assert is_benchmark_only(["lama-s", "oracle"])
    for spec in ("none", "smoothing", "senseexpo-s", "senseexpo-s-calibrated", "model.pt", make_predictor("smoothing"), ["lama-s"]):
        assert not is_benchmark_only(spec), spec


def test_a_benchmark_only_predictor_marks_the_policy_name_once_whatever_names_it():
    assert episode_policy_name(PolicySpec("nearest_frontier"), "oracle") == "nearest_frontier@oracle"
    assert episode_policy_name(PolicySpec("senseexpo_frontier@oracle"), "oracle") == "senseexpo_frontier@oracle"  # not twice
    # "@oracle-map" is not the "@oracle" mark: a name is marked by whole "@" parts, not by substring.
    assert episode_policy_name(PolicySpec("senseexpo_frontier@oracle-map"), "oracle") == "senseexpo_frontier@oracle-map@oracle"
    assert episode_policy_name(PolicySpec("mapex", {"predictor": ["lama-s", "oracle-map"]}), "smoothing") == "mapex@oracle-map"
    assert episode_policy_name(PolicySpec("mapex", {"predictor": "lama-s"}), "senseexpo-s") == "mapex"
    assert episode_policy_name(PolicySpec("nearest_frontier"), make_predictor("oracle")) == "nearest_frontier@oracle"


def test_cli_with_the_oracle_writes_oracle_marked_names_and_its_predictor_columns(tmp_path):
    from senseexpo_gym.evaluation.cli import main

    out = tmp_path / "bench"
    status = main(["--maps", "procedural:flat:1", "--policies", "nearest_frontier", "random_frontier", "--predictor", "oracle",
                   "--reference", "nearest_frontier", "--max-steps", "3", "--out", str(out), "--no-progress"])
    assert status == 0
    rows = read_csv(out / "summaries.csv")
    assert sorted(r["policy"] for r in rows) == ["nearest_frontier@oracle", "random_frontier@oracle"]
    for row in rows:
        assert {c: row[c] for c in PREDICTOR_COLUMNS} == {"env_predictor": "oracle", "env_predictor_sha256": "",
                                                          "policy_predictors": "oracle", "policy_predictors_sha256": ""}
    ratios = read_csv(out / "time_to_coverage.csv")
    assert ratios and {r["reference"] for r in ratios} == {"nearest_frontier@oracle"}  # --reference follows the mark
    assert {r["policy"] for r in read_csv(out / "terminations.csv")} == {"nearest_frontier@oracle", "random_frontier@oracle"}
    assert all(path.name.startswith(("nearest_frontier_oracle__", "random_frontier_oracle__"))
               for path in (out / EPISODES_FOLDER).glob("*.json"))


def test_summaries_name_each_predictor_with_its_checkpoint_content_hash_and_old_files_still_load(tmp_path):
    checkpoint = tmp_path / "net.pt"  # the shipped SenseExpoNet-S under another path, with its ONNX graph
    shutil.copyfile(pretrained_checkpoint_path("senseexpo-s"), checkpoint)
    shutil.copyfile(checkpoint_onnx_path(pretrained_checkpoint_path("senseexpo-s")), checkpoint_onnx_path(checkpoint))
    digest = hashlib.sha256(checkpoint.read_bytes()).hexdigest()
    config = EvaluationConfig(max_steps=3, progress=False, out_dir=str(tmp_path / "run"), env_overrides={"predictor": str(checkpoint)})
    policies = ["nearest_frontier", PolicySpec("nearest_frontier_smoothing", {"predictor": "smoothing"}, base_policy="nearest_frontier")]
    expected = {
        "nearest_frontier": {"env_predictor": str(checkpoint), "env_predictor_sha256": digest,
                             "policy_predictors": str(checkpoint), "policy_predictors_sha256": digest},
        "nearest_frontier_smoothing": {"env_predictor": str(checkpoint), "env_predictor_sha256": digest,
                                       "policy_predictors": "smoothing", "policy_predictors_sha256": ""},
    }
    result = evaluate(policies, FLAT, "published", [0], config)
    _, summaries = result.write_csv(tmp_path / "run")
    rows = read_csv(summaries)
    assert len(rows) == 2
    assert {r["policy"]: {c: r[c] for c in PREDICTOR_COLUMNS} for r in rows} == expected

    # Episode files written before the predictor columns: loadable, named from run.json (no hash: the content then is unknown) ...
    for path in (tmp_path / "run" / EPISODES_FOLDER).glob("*.json"):
        data = json.loads(path.read_text())
        del data["predictors"]
        path.write_text(json.dumps(data))
    loaded = {r["policy"]: r for r in EvaluationResult.load(tmp_path / "run").summary_rows()}
    assert loaded["nearest_frontier"]["env_predictor"] == str(checkpoint) and loaded["nearest_frontier"]["env_predictor_sha256"] == ""
    assert loaded["nearest_frontier_smoothing"]["policy_predictors"] == "smoothing"
    # ... and filled in full when a run reuses them (the fingerprint match vouches for the checkpoint's content).
    again = evaluate(policies, FLAT, "published", [0], config)
    assert again.resume.reused == 2
    assert {r["policy"]: {c: r[c] for c in PREDICTOR_COLUMNS} for r in again.summary_rows()} == expected


def test_merging_runs_with_different_env_predictors_keeps_both(tmp_path):
    paths = []
    for predictor in ("none", "smoothing"):
        config = EvaluationConfig(max_steps=3, progress=False, out_dir=str(tmp_path / predictor), env_overrides={"predictor": predictor})
        paths.append(str(evaluate(["nearest_frontier"], FLAT, "published", [0], config).write_csv(tmp_path / predictor)[1]))
    by_policy = load_paired_ratios().load_rows(paths, None)
    assert sorted(by_policy) == ["nearest_frontier@none", "nearest_frontier@smoothing"]
    assert all(len(rows) == 1 for rows in by_policy.values())
    assert [r["env_predictor"] for r in by_policy["nearest_frontier@smoothing"].values()] == ["smoothing"]
    # The same run twice: the later file replaces it, the name stays plain.
    assert sorted(load_paired_ratios().load_rows([paths[0], paths[0]], None)) == ["nearest_frontier"]


@pytest.mark.parametrize("second, labels", [
    ({"env_predictor_sha256": "b" * 64, "policy_predictors_sha256": "b" * 64}, ["p@x.pt#aaaaaaaa", "p@x.pt#bbbbbbbb"]),
    ({"policy_predictors": "lama-s", "policy_predictors_sha256": "c" * 64}, ["p@x.pt", "p@x.pt+lama-s"]),
    ({c: "" for c in PREDICTOR_COLUMNS}, ["p@x.pt", "p@unrecorded"]),
])
def test_merged_runs_of_one_policy_get_labels_that_tell_them_apart(second, labels):
    first = {"policy": "p", "dataset": "d", "map": "m", "start": "0", "seed": "0", "env_predictor": "x.pt",
             "env_predictor_sha256": "a" * 64, "policy_predictors": "x.pt", "policy_predictors_sha256": "a" * 64}
    merged = merge_summary_rows([[first], [{**first, **second}]])
    assert [r["policy"] for r in merged] == labels
    old = {k: first[k] for k in ("policy", "dataset", "map", "start", "seed")}  # tables from before the columns
    assert [r["policy"] for r in merge_summary_rows([[old], [old]])] == ["p"]
