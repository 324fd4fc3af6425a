"""The evaluation loop: summaries and ratio tables, real episodes on procedural and real maps, errors, resume, CLI."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import pytest

from senseexpo_gym.evaluation import (
    EpisodeKey, EpisodeRecord, EvaluationConfig, EvaluationResult, PolicySpec, collection_maps, evaluate,
    procedural_maps,
)
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.evaluation.results import TRACE_COLUMNS, load_episode, save_episode, summarise
from senseexpo_gym.metrics import METRIC_NAMES
from senseexpo_gym.policies import POLICY_NAMES, NearestFrontierPolicy

REPO_ROOT = Path(__file__).resolve().parents[1]


def trace_of(coverage, accuracy=None, map_coverage=None):
    n = len(coverage)
    map_coverage = list(map_coverage or coverage)
    accuracy = list(accuracy or [0.9] * n)
    return {
        "T": list(range(n)), "coverage": list(coverage), "map_coverage": map_coverage, "map_accuracy": accuracy,
        "correct_map_coverage": [m * a for m, a in zip(map_coverage, accuracy)],
        "prediction_accuracy": accuracy, "occupied_iou": [0.5] * n,
        "path_length_m": [0.3 * t for t in range(n)], "step_wall_s": [0.01] * n,
    }


# ---------------------------------------------------------------------- schema and tables (no env)
def test_summary_time_to_coverage_and_held_auc():
    trace = trace_of([0.1, 0.4, 0.55, 0.65, 0.92], accuracy=[1.0, 1.0, 0.9, 0.8, 0.75], map_coverage=[0.3, 0.6, 0.8, 0.9, 1.0])
    s = summarise(trace, max_steps=9)
    assert s.time_to_coverage == {"0.5": 2, "0.6": 3, "0.7": 4, "0.8": 4, "0.9": 4, "0.95": None, "0.99": None}
    assert s.time_to_map_coverage == {"0.5": 1, "0.6": 1, "0.7": 2, "0.8": 2, "0.9": 3, "0.95": 4, "0.99": 4}
    assert s.steps == 4 and s.final_coverage == 0.92
    assert s.final_map_coverage == 1.0 and s.final_map_accuracy == 0.75 and s.final_correct_map_coverage == 0.75
    assert s.final_prediction_accuracy == 0.75 and s.final_occupied_iou == 0.5
    # mean over T = 0..9 with the last value held for T = 5..9
    assert s.coverage_auc == pytest.approx((0.1 + 0.4 + 0.55 + 0.65 + 0.92 + 5 * 0.92) / 10)
    assert s.map_coverage_auc == pytest.approx((0.3 + 0.6 + 0.8 + 0.9 + 1.0 + 5 * 1.0) / 10)
    short = summarise(trace_of([0.1, 0.2]), 5)
    assert short.time_to_coverage["0.5"] is None and short.time_to_map_coverage["0.5"] is None


def test_ratio_table_pairs_episodes():
    def record(policy, seed, coverage, map_coverage=None, termination="exploration_complete"):
        return EpisodeRecord(EpisodeKey(policy, "m", "d", 0, seed), "fp", termination, 20, trace_of(coverage, map_coverage=map_coverage))

    fast = [0.0, 0.3, 0.6, 0.95]  # reaches 50 % at T=2
    slow = [0.0, 0.1, 0.2, 0.3, 0.55, 0.95]  # reaches 50 % at T=4
    predicted = [0.0, 0.5, 0.7, 0.95]  # map coverage: reaches 50 % at T=1
    result = EvaluationResult([record("nearest_frontier", 0, slow), record("nearest_frontier", 1, slow, termination="max_steps"),
                               record("senseexpo_frontier", 0, fast, predicted), record("senseexpo_frontier", 1, slow, termination="policy_done")])
    table = result.ratio_table()
    assert {r["measure"] for r in table} == {"observed_coverage", "map_coverage"}
    rows = {(r["measure"], r["policy"], r["coverage"]): r for r in table}
    ours = rows[("observed_coverage", "senseexpo_frontier", 0.5)]
    assert ours["reference"] == "nearest_frontier" and ours["paired_episodes"] == 2
    assert ours["time_ratio"] == pytest.approx((2 + 4) / (4 + 4))
    assert ours["mean_paired_ratio"] == pytest.approx((2 / 4 + 4 / 4) / 2)
    assert ours["reduction_pct"] == pytest.approx(25.0)
    assert rows[("observed_coverage", "nearest_frontier", 0.5)]["time_ratio"] == pytest.approx(1.0)
    assert rows[("observed_coverage", "senseexpo_frontier", 0.6)]["time_ratio"] == pytest.approx((2 + 5) / (5 + 5))
    # map coverage: seed 0 reaches 50 % at T=1 (the reference's map coverage = its observed coverage, T=4)
    ours_map = rows[("map_coverage", "senseexpo_frontier", 0.5)]
    assert ours_map["paired_episodes"] == 2 and ours_map["time_ratio"] == pytest.approx((1 + 4) / (4 + 4))
    assert ours_map["mean_T"] == pytest.approx((1 + 4) / 2)
    never = [0.0, 0.1]
    result = EvaluationResult([record("a", 0, never), record("b", 0, fast)])
    row = {(r["measure"], r["policy"], r["coverage"]): r for r in result.ratio_table("a")}[("observed_coverage", "b", 0.5)]
    assert row["paired_episodes"] == 0 and math.isnan(row["time_ratio"])


def test_termination_counts_per_policy():
    def record(policy, seed, termination):
        return EpisodeRecord(EpisodeKey(policy, "m", "d", 0, seed), "fp", termination, 20, trace_of([0.0, 0.5]))

    result = EvaluationResult([record("a", 0, "exploration_complete"), record("a", 1, "max_steps"), record("a", 2, "max_steps"),
                               record("b", 0, "policy_done"), record("b", 1, "error")])
    rows = {r["policy"]: r for r in result.termination_table()}
    assert rows["a"] == {"dataset": "d", "policy": "a", "episodes": 3, "exploration_complete": 1, "coverage_target": 0,
                         "policy_done": 0, "max_steps": 2, "error": 0}
    assert rows["b"]["policy_done"] == 1 and rows["b"]["error"] == 1 and rows["b"]["episodes"] == 2


def test_episode_files_round_trip_and_reject_other_schemas(tmp_path):
    record = EpisodeRecord(EpisodeKey("p", "m", "d", None, 3), "abc", "max_steps", 4, trace_of([0.1, 0.2, 0.3]))
    path = save_episode(tmp_path, record)
    assert path.name == "p__d-m__start-default__seed-3.json"
    assert not list(path.parent.glob("*.tmp"))
    loaded = load_episode(path)
    assert loaded.key == record.key and loaded.trace == record.trace and loaded.summary == record.summary
    data = json.loads(path.read_text())
    data["schema_version"] = 1  # an episode file of the previous schema
    path.write_text(json.dumps(data))
    assert load_episode(path) is None
    with pytest.raises(ConfigError, match="schema_version 1, this library reads 2"):
        EpisodeRecord.from_json(data, str(path))
    with pytest.raises(ConfigError, match="schema_version 1"):
        EvaluationResult.load(tmp_path)
    path.write_text("{ half a file")
    assert load_episode(path) is None


# ---------------------------------------------------------------------- real episodes
def comparable(result: EvaluationResult):
    """Everything but wall-clock times."""
    out = []
    for e in result.episodes:
        trace = {c: e.trace[c] for c in TRACE_COLUMNS if c != "step_wall_s"}
        summary = {k: v for k, v in vars(e.summary).items() if k not in ("wall_s", "mean_step_wall_s")}
        out.append((e.key, e.termination, e.error, trace, summary))
    return out


def test_every_policy_explores_a_small_procedural_floor_and_stops_by_itself():
    config = EvaluationConfig(max_steps=600, progress=False)
    maps = procedural_maps(1, "flat") + procedural_maps(2, "house")
    result = evaluate(list(POLICY_NAMES), maps, "published", [0], config)
    assert len(result.episodes) == 3 * len(POLICY_NAMES)
    for e in result.episodes:
        assert e.termination in ("exploration_complete", "coverage_target", "policy_done"), (e.key.policy, e.termination, e.error)
        assert e.summary.final_coverage >= 0.95, (e.key.policy, e.summary.final_coverage)
        assert e.summary.steps < 600
        for column in METRIC_NAMES:
            assert all(0.0 <= v <= 1.0 for v in e.trace[column]), (e.key.policy, column)
        assert all(m >= c for m, c in zip(e.trace["map_coverage"], e.trace["coverage"])), e.key.policy


@pytest.mark.slow
def test_every_policy_runs_100_steps_on_kth_and_mrpb_from_published_starts(data_root):
    from senseexpo_gym.evaluation.runner import published_start_count

    maps = collection_maps("kth", str(data_root)) + collection_maps("mrpb", str(data_root))
    assert len(maps) == 16
    episodes = []
    for spec in maps:
        count = published_start_count("SenseExpo-v0", spec.env_overrides)
        assert count >= 1 or spec.dataset == "kth", spec.name  # every MRPB world has published starts
        for i, policy in enumerate(POLICY_NAMES):
            start = i % count if count else None  # the policies share the map's published starts out
            config = EvaluationConfig(max_steps=100, progress=False)
            episodes.extend(evaluate([policy], [spec], [start], [0], config).episodes)
    assert len(episodes) == 16 * len(POLICY_NAMES)
    for e in episodes:
        assert e.termination != "error", (e.key, e.error)
        assert e.summary.steps == 100 or e.termination in ("exploration_complete", "policy_done"), (e.key, e.termination)
        assert e.summary.final_coverage > 0.0 and e.summary.path_length_m > 0.0, e.key


class RaisingPolicy(NearestFrontierPolicy):
    """Raises on its 5th act."""

    name = "raising"

    def act(self, observation, info):
        if info["step"] >= 4:
            raise RuntimeError("policy exploded at T=4")
        return super().act(observation, info)


def make_raising_policy(env):
    return RaisingPolicy()


def test_a_raising_policy_and_a_truncated_episode_are_recorded_and_the_run_goes_on(tmp_path):
    config = EvaluationConfig(max_steps=8, progress=False, out_dir=str(tmp_path))
    maps = procedural_maps(1, "house")
    result = evaluate([PolicySpec("raising", factory=make_raising_policy), "nearest_frontier"], maps, "published", [0, 1], config)
    by_policy = {}
    for e in result.episodes:
        by_policy.setdefault(e.key.policy, []).append(e)
    for e in by_policy["raising"]:
        assert e.termination == "error" and e.error == "RuntimeError: policy exploded at T=4"
        assert e.trace["T"] == [0, 1, 2, 3, 4]
    for e in by_policy["nearest_frontier"]:
        assert e.termination == "max_steps" and e.summary.steps == 8 and e.error is None
    assert len(list((tmp_path / "episodes").glob("*.json"))) == 4
    reloaded = EvaluationResult.load(tmp_path)
    assert sorted(comparable(reloaded), key=str) == sorted(comparable(result), key=str)


def test_resume_after_a_kill_equals_an_uninterrupted_run(tmp_path):
    maps = procedural_maps(2, "house")
    policies = ["nearest_frontier", "random_frontier"]
    seeds = [0, 1]
    interrupted = tmp_path / "interrupted"
    script = (
        "import sys; from senseexpo_gym.evaluation import *\n"
        f"evaluate({policies!r}, procedural_maps(2, 'house'), 'published', {seeds!r}, "
        f"EvaluationConfig(max_steps=150, progress=False, out_dir={str(interrupted)!r}))\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=REPO_ROOT)
    episodes = interrupted / "episodes"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(episodes.glob("*.json")) if episodes.is_dir() else []) < 2:
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    done_before = {p.name: p.stat().st_mtime_ns for p in episodes.glob("*.json")}
    assert 2 <= len(done_before) < 8, f"the run must be killed midway ({len(done_before)} of 8 done)"

    config = EvaluationConfig(max_steps=150, progress=False, out_dir=str(interrupted))
    resumed = evaluate(policies, maps, "published", seeds, config)
    for name, mtime in done_before.items():
        assert (episodes / name).stat().st_mtime_ns == mtime, f"{name} was recomputed"
    assert not list(episodes.glob(".*.tmp")), "a temp file of the killed run was left behind"

    # The uninterrupted reference run uses two worker processes: parallel runs give the same episodes.
    fresh = evaluate(policies, maps, "published", seeds, EvaluationConfig(max_steps=150, progress=False, workers=2, out_dir=str(tmp_path / "fresh")))
    assert comparable(resumed) == comparable(fresh)
    assert len(resumed.episodes) == 8


def test_cli_quick_style_run_writes_tables_and_figures(tmp_path):
    from senseexpo_gym.evaluation.cli import main

    out = tmp_path / "bench"
    status = main(["--maps", "procedural:flat:1", "--policies", "nearest_frontier", "senseexpo_frontier",
                   "--max-steps", "60", "--out", str(out), "--no-progress"])
    assert status == 0
    for name in ("summaries.csv", "traces.csv", "time_to_coverage.csv", "time_to_coverage.md", "curves_procedural-flat.png", "run.json"):
        assert (out / name).is_file(), name
    for name in ("terminations.csv",):
        assert (out / name).is_file(), name
    table = (out / "time_to_coverage.md").read_text().splitlines()
    header = next(line for line in table if line.startswith("| dataset | coverage measure"))
    assert "T ratio vs reference" in header
    assert any(line.startswith("| procedural-flat | observed | 50 % |") for line in table)
    assert any(line.startswith("| procedural-flat | map | 50 % |") for line in table)
    assert any(line.startswith("| dataset | policy | episodes | exploration_complete") for line in table)
    summaries = (out / "summaries.csv").read_text().splitlines()
    assert len(summaries) == 3
    columns = summaries[0].split(",")
    for column in ("T_to_50pct_observed", "T_to_50pct_map", "final_coverage", "final_map_coverage", "final_map_accuracy",
                   "final_correct_map_coverage", "final_prediction_accuracy", "final_occupied_iou"):
        assert column in columns, column
    traces = (out / "traces.csv").read_text().splitlines()[0].split(",")
    assert all(c in traces for c in TRACE_COLUMNS)
    assert main(["--maps", "no-such-map-anywhere", "--out", str(out)]) == 2


def test_a_policy_can_get_its_own_predictor_instead_of_the_envs():
    from senseexpo_gym.evaluation.runner import make_episode_policy
    from senseexpo_gym.predictors.heuristic import SmoothingPredictor, UniformPredictor

    env = gym.make("SenseExpo-v0", predictor="smoothing")
    try:
        assert isinstance(make_episode_policy(PolicySpec("mapex"), env).predictors[0], SmoothingPredictor)
        own = make_episode_policy(PolicySpec("mapex", {"predictor": "none", "refresh_every_steps": 3}), env)
        assert isinstance(own.predictors[0], UniformPredictor) and own.config.refresh_every_steps == 3
    finally:
        env.close()


def test_cli_gives_mapex_the_shipped_lama_unless_told_otherwise(tmp_path):
    from senseexpo_gym.evaluation.cli import main

    common = ["--maps", "procedural:flat:1", "--policies", "mapex", "--max-steps", "3", "--no-progress"]
    assert main([*common, "--out", str(tmp_path / "default")]) == 0
    assert json.loads((tmp_path / "default" / "run.json").read_text())["policies"] == {"mapex": {"predictor": "lama-s", "uncertainty": "bernoulli"}}
    assert main([*common, "--mapex-predictor", "env", "--out", str(tmp_path / "env")]) == 0
    assert json.loads((tmp_path / "env" / "run.json").read_text())["policies"] == {"mapex": {"uncertainty": "mc_dropout"}}  # the env's SenseExpoNet-S


# ---------------------------------------------------------------------- fingerprints and failures
def test_a_retrained_checkpoint_invalidates_exactly_the_episodes_that_used_it(tmp_path):
    from senseexpo_gym.predictors.checkpoint import save_checkpoint
    from senseexpo_gym.research.training import build_generator

    import torch

    checkpoint = tmp_path / "lama.pt"
    torch.manual_seed(0)
    save_checkpoint(checkpoint, build_generator("lama-s", 256))
    maps = procedural_maps(1, "house")
    config = EvaluationConfig(max_steps=6, progress=False, out_dir=str(tmp_path / "run"), env_overrides={"predictor": "smoothing"})
    policies = ["nearest_frontier", PolicySpec("mapex", {"predictor": str(checkpoint)})]
    first = evaluate(policies, maps, "published", [0, 1], config)
    assert (first.resume.new, first.resume.reused, first.resume.stale) == (4, 0, 0)
    again = evaluate(policies, maps, "published", [0, 1], config)
    assert (again.resume.new, again.resume.reused, again.resume.stale) == (0, 4, 0)

    torch.manual_seed(1)  # retrained at the same path: other weights, same name
    save_checkpoint(checkpoint, build_generator("lama-s", 256))
    retrained = evaluate(policies, maps, "published", [0, 1], config)
    assert (retrained.resume.reused, retrained.resume.stale) == (2, 2)
    assert retrained.resume.recomputed == {"checkpoints": 2}
    assert "2 episodes reused, 0 new, 2 recomputed (checkpoints changed: 2)" == retrained.resume.describe()

    tuned = evaluate(["nearest_frontier"], maps, "published", [0, 1],
                     dataclasses.replace(config, env_overrides={"predictor": "smoothing", "lidar": {"num_beams": 90}}))
    assert tuned.resume.recomputed == {"env": 2}


def test_failed_episodes_are_kept_as_failures_left_out_of_the_tables_and_retried_on_request(tmp_path):
    config = EvaluationConfig(max_steps=8, progress=False, out_dir=str(tmp_path))
    maps = procedural_maps(1, "house")
    policies = [PolicySpec("raising", factory=make_raising_policy), "nearest_frontier"]
    evaluate(policies, maps, "published", [0, 1], config)
    kept = evaluate(policies, maps, "published", [0, 1], config)
    assert kept.resume.reused == 4 and kept.resume.retried_errors == 0
    rows = {(r["policy"], r["measure"], r["coverage"]): r for r in kept.ratio_table("nearest_frontier")}
    failed = rows[("raising", "observed_coverage", 0.5)]
    assert (failed["errors"], failed["episodes"], failed["reached"], failed["paired_episodes"]) == (2, 0, 0, 0)
    assert math.isnan(failed["mean_T"]) and rows[("nearest_frontier", "observed_coverage", 0.5)]["errors"] == 0
    retried = evaluate(policies, maps, "published", [0, 1], config, retry_errors=True)
    assert retried.resume.retried_errors == 2 and retried.resume.reused == 2
    assert all(e.termination == "error" for e in retried.episodes if e.key.policy == "raising")


def test_the_code_fingerprint_follows_the_package_files_not_the_repository_commit(tmp_path):
    """A commit that touches only docs keeps the package identity (a long benchmark resumes across it);
    an uncommitted or committed change to a package file changes it."""
    from senseexpo_gym.evaluation.fingerprint import package_git_identity

    def git(*args: str) -> None:
        subprocess.run(["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t", *args], check=True, capture_output=True)

    package, docs = tmp_path / "pkg", tmp_path / "docs"
    package.mkdir(), docs.mkdir()
    (package / "module.py").write_text("A = 1\n")
    (docs / "notes.md").write_text("first\n")
    git("init", "-q")
    git("add", "."), git("commit", "-qm", "one")
    committed = package_git_identity(package)
    assert committed["package_tree"] and committed["git_diff"] is None

    (docs / "notes.md").write_text("second\n")
    git("commit", "-qam", "docs only")
    assert package_git_identity(package) == committed

    (package / "module.py").write_text("A = 2\n")
    dirty = package_git_identity(package)
    assert dirty["package_tree"] == committed["package_tree"] and dirty["git_diff"] is not None
    git("commit", "-qam", "code")
    changed = package_git_identity(package)
    assert changed["package_tree"] != committed["package_tree"] and changed["git_diff"] is None
    assert package_git_identity(Path("/")) == {"package_tree": None, "git_diff": None}  # not a checkout
