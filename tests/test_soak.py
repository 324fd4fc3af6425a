"""The soak test (``benchmarks/soak.py``): a seeded CI slice runs clean, covers everything, resumes exactly, and its checks bite.

The slice is ``SENSEEXPO_SOAK_EPISODES`` episodes (default 200, the CI slice; at least 30, so that
every env id, map kind and policy comes up) of soak seed 0, run once per module in-process.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from senseexpo_gym.envs.registration import ENV_SPECS
from senseexpo_gym.loaders.collections import COLLECTIONS
from senseexpo_gym.metrics import METRIC_NAMES
from senseexpo_gym.policies import POLICY_NAMES

SOAK_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "soak.py"
EPISODES = max(30, int(os.environ.get("SENSEEXPO_SOAK_EPISODES", "200")))
SEED = 0


def _load_soak():
    if "soak" in sys.modules and getattr(sys.modules["soak"], "__file__", None) == str(SOAK_PATH):
        return sys.modules["soak"]
    spec = importlib.util.spec_from_file_location("soak", SOAK_PATH)
    module = importlib.util.module_from_spec(spec)
    sys.modules["soak"] = module  # registered, so that its records and functions pickle for --workers
    spec.loader.exec_module(module)
    return module


soak = _load_soak()


@pytest.fixture(autouse=True)
def _data_env(data_root, monkeypatch):
    monkeypatch.setenv("SENSEEXPO_DATA", str(data_root))


@pytest.fixture(scope="module")
def ci_slice(data_root, tmp_path_factory):
    """The seeded slice, run once: (result, out_dir)."""
    out_dir = tmp_path_factory.mktemp("soak")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("SENSEEXPO_DATA", str(data_root))
        result = soak.run_soak(EPISODES, seed=SEED, out_dir=out_dir, progress=False)
    print("\n" + soak.format_summary(result.summary()))
    return result, out_dir


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _without_wall_time(record: dict) -> dict:
    return {k: v for k, v in record.items() if k != "wall_s"}


# ---------------------------------------------------------------------- the CI slice
def test_the_ci_slice_runs_without_a_failure_and_covers_every_env_collection_and_policy(ci_slice):
    result, _ = ci_slice
    failures = [f"#{r['index']} {r.get('env_id')} {r.get('map', {}).get('kind')} {r.get('policy')} step {r.get('failure_step')}: "
                f"{r['failure_kind']}: {r['message']}" for r in result.failed]
    assert not failures, "\n".join(failures)
    summary = result.summary()
    assert summary["episodes"] == EPISODES and sorted(result.ran) == list(range(EPISODES))
    assert summary["env_ids"] == sorted(ENV_SPECS)
    assert set(summary["map_kinds"]) == {"native", "procedural:flat", "procedural:house", "procedural:office", *COLLECTIONS}
    assert summary["policies"] == sorted(POLICY_NAMES)
    assert summary["skipped_share"] < 0.10, summary["skips_by_error"]
    assert summary["ok"] + summary["skipped"] == EPISODES
    ok = [r for r in result.records.values() if r["status"] == "ok"]
    assert sum(r["steps"] for r in ok) >= 10 * len(ok), "episodes should mostly run their step budget"


def test_the_episodes_file_has_one_valid_line_per_episode(ci_slice):
    result, out_dir = ci_slice
    lines = _lines(out_dir / soak.EPISODES_FILE)
    assert [r["index"] for r in lines] == list(range(EPISODES))
    for record in lines:
        assert record["status"] in ("ok", "skipped", "failed")
        assert record["soak_seed"] == SEED and record["env_id"] in ENV_SPECS and record["policy"] in POLICY_NAMES
        assert isinstance(record["wall_s"], float) and record["wall_s"] >= 0
        assert 0 <= record["steps"] <= record["step_budget"] <= soak.DEFAULT_MAX_STEPS
        if record["status"] == "ok":
            assert record["failure_kind"] is None and record["termination"] in ("budget", "policy_done", "terminated", "truncated")
            assert set(record["metrics"]) == set(METRIC_NAMES) and all(0 <= v <= 1 for v in record["metrics"].values())
        elif record["status"] == "skipped":
            assert record["message"] and record["steps"] == 0
        assert soak._same_draw(record, soak.draw_episode(SEED, record["index"], soak.DEFAULT_MAX_STEPS))


def test_an_episode_is_a_pure_function_of_the_seed_and_its_index():
    assert soak.draw_episode(3, 17) == soak.draw_episode(3, 17)
    assert soak.draw_episode(3, 17)["config"] != soak.draw_episode(4, 17)["config"]
    drawn = [soak.draw_episode(SEED, i) for i in range(30)]  # any 30 consecutive episodes cover every stratum
    assert {d["env_id"] for d in drawn} == set(ENV_SPECS)
    assert {d["policy"] for d in drawn} == set(POLICY_NAMES)
    assert {d["map"]["kind"] for d in drawn} >= set(COLLECTIONS)


def test_a_resumed_run_redoes_only_the_missing_episodes_and_writes_the_same_lines(ci_slice, tmp_path):
    _, out_dir = ci_slice
    original = (out_dir / soak.EPISODES_FILE).read_bytes()
    lines = original.splitlines(keepends=True)
    # the last episode's line is gone and the one before it was cut mid-write (a killed run)
    (tmp_path / soak.EPISODES_FILE).write_bytes(b"".join(lines[:-2]) + lines[-2][: len(lines[-2]) // 2])
    result = soak.run_soak(EPISODES, seed=SEED, out_dir=tmp_path, progress=False)
    assert sorted(result.ran) == [EPISODES - 2, EPISODES - 1]
    resumed = _lines(tmp_path / soak.EPISODES_FILE)
    assert [_without_wall_time(r) for r in resumed] == [_without_wall_time(json.loads(line)) for line in lines]
    again = soak.run_soak(EPISODES, seed=SEED, out_dir=tmp_path, progress=False)
    assert again.ran == [] and len(again.records) == EPISODES


def test_a_resume_refuses_a_file_of_another_seed(ci_slice, tmp_path):
    _, out_dir = ci_slice
    shutil.copy(out_dir / soak.EPISODES_FILE, tmp_path / soak.EPISODES_FILE)
    with pytest.raises(SystemExit, match="--seed"):
        soak.run_soak(EPISODES, seed=SEED + 1, out_dir=tmp_path, progress=False)


def test_main_exits_0_on_a_clean_range_and_1_when_an_episode_failed(ci_slice, tmp_path, monkeypatch, capsys):
    _, out_dir = ci_slice
    shutil.copy(out_dir / soak.EPISODES_FILE, tmp_path / soak.EPISODES_FILE)
    assert soak.main(["--episodes", str(EPISODES), "--seed", str(SEED), "--out", str(tmp_path), "--no-progress"]) == 0
    assert "failed 0" in capsys.readouterr().out

    def broken(spec):
        return {**spec, "status": "failed", "failure_kind": "wall_overlap", "failure_step": 3, "message": "made up", "steps": 3, "wall_s": 0.0}

    monkeypatch.setattr(soak, "run_episode", broken)
    code = soak.main(["--episodes", "1", "--start-index", str(EPISODES), "--seed", str(SEED), "--out", str(tmp_path), "--no-progress"])
    assert code == 1
    assert "wall_overlap" in capsys.readouterr().out


# ---------------------------------------------------------------------- the checks bite
def walled_room() -> OccupancyGrid:
    """10 x 10 cells at 0.1 m (origin 0, 0): an OCCUPIED ring, one UNKNOWN cell (2, 7), one OCCUPIED pillar (6, 3)."""
    cells = np.full((10, 10), FREE, np.uint8)
    cells[0, :] = cells[-1, :] = cells[:, 0] = cells[:, -1] = OCCUPIED
    cells[2, 7] = UNKNOWN
    cells[6, 3] = OCCUPIED
    return OccupancyGrid(cells, 0.1, name="walled-room")


def kinds(found: list[tuple[str, str]]) -> list[str]:
    return [kind for kind, _ in found]


def test_the_checker_reports_a_ground_truth_wall_observed_free():
    grid = walled_room()
    observed = grid.cells.copy()  # a perfect observation: nothing to report
    assert soak.state_violations(grid, observed, 0.5, 0.5, 0.1) == []
    observed[6, 3] = FREE
    assert kinds(soak.state_violations(grid, observed, 0.5, 0.5, 0.1)) == ["wall_observed_free"]
    observed = np.full(grid.shape, UNKNOWN, np.uint8)
    observed[2, 7] = FREE  # ground-truth unknown seen free: beams stop there, so it is a contradiction too
    observed[5, 5] = OCCUPIED  # a free cell seen occupied
    assert kinds(soak.state_violations(grid, observed, 0.5, 0.5, 0.1)) == ["belief_mismatch", "belief_mismatch"]


def test_the_checker_reports_the_robot_disk_overlapping_a_wall_or_leaving_the_map():
    grid = walled_room()
    unknown = np.full(grid.shape, UNKNOWN, np.uint8)
    # pillar (6, 3) spans x in [0.3, 0.4], y in [0.3, 0.4]; the ring's inner faces are at 0.1 and 0.9
    assert soak.state_violations(grid, unknown, 0.55, 0.35, 0.15) == []  # exactly 0.15 m from the pillar: touching is allowed
    found = soak.state_violations(grid, unknown, 0.55, 0.35, 0.15 + 1e-5)  # 10 micrometres into it
    assert kinds(found) == ["wall_overlap"] and "(6, 3)" in found[0][1]
    assert kinds(soak.state_violations(grid, unknown, 0.45, 0.35, 0.06)) == ["wall_overlap"]  # 0.05 m from the pillar's face
    assert kinds(soak.state_violations(grid, unknown, 0.85, 0.5, 0.1)) == ["wall_overlap"]  # into the ring
    assert "outside_map" in kinds(soak.state_violations(grid, unknown, 0.95, 0.5, 0.1))


def test_the_checker_reports_metrics_out_of_range_and_a_wrong_recount(data_root):
    import gymnasium as gym

    assert kinds(soak.metric_violations({name: 0.5 for name in METRIC_NAMES})) == []
    info = {**{name: 0.5 for name in METRIC_NAMES}, "map_accuracy": 1.5, "occupied_iou": float("nan")}
    assert kinds(soak.metric_violations(info)) == ["metric_range", "metric_range"]
    assert kinds(soak.metric_violations({name: 0.2 for name in METRIC_NAMES}, previous_coverage=0.3)) == ["coverage_decreased"]

    env = gym.make("SenseExpo-v0", floorplan_preset="flat", predictor="smoothing", window_cells=64, overview_cells=32)
    try:
        observation, info = env.reset(seed=1)
        checker = soak.EpisodeChecker(env)
        checker.step(observation, info, recount=True)  # the real state passes
        with pytest.raises(soak.Violation) as caught:
            checker.step(observation, {**info, "coverage": info["coverage"] + 1e-6}, recount=True)
        assert caught.value.kind == "metric_recount"
        bad = {**observation, "pose": observation["pose"].astype(np.float64) * 2}
        with pytest.raises(soak.Violation) as caught:
            checker.step(bad, info)
        assert caught.value.kind == "observation_space"
    finally:
        env.close()


def test_an_episode_reports_a_violation_and_a_crash_as_failures_and_a_library_error_at_reset_as_a_skip(monkeypatch):
    spec = {**soak.draw_episode(SEED, 0), "env_id": "SenseExpo-v0", "policy": "nearest_frontier", "policy_config": {}, "step_budget": 8,
            "config": {"floorplan_preset": "house", "map_pick": "fixed", "map_index": 5, "predictor": "none", "window_cells": 64, "overview_cells": 32}}
    clean = soak.run_episode(spec)
    assert (clean["status"], clean["steps"]) == ("ok", 8)

    real = soak.disk_violations
    calls = []

    def overlap_from_step_3(grid, x_m, y_m, radius_m):
        calls.append(1)
        return [("wall_overlap", "made up")] if len(calls) > 3 else real(grid, x_m, y_m, radius_m)

    monkeypatch.setattr(soak, "disk_violations", overlap_from_step_3)
    record = soak.run_episode(spec)
    assert (record["status"], record["failure_kind"], record["failure_step"]) == ("failed", "wall_overlap", 3)
    monkeypatch.setattr(soak, "disk_violations", real)

    from senseexpo_gym.envs.exploration_env import ExplorationEnv

    def crash(self, action):
        raise RuntimeError("boom")

    monkeypatch.setattr(ExplorationEnv, "step", crash)
    record = soak.run_episode(spec)
    assert (record["status"], record["failure_kind"]) == ("failed", "exception:step") and "boom" in record["message"]
    monkeypatch.undo()

    missing = {**spec, "config": {**spec["config"], "map_source": "file", "map_path": "/nonexistent/map.yaml"}}
    record = soak.run_episode(missing)
    assert record["status"] == "skipped" and record["message"].startswith("MapNotFoundError")
