"""The soak test (``benchmarks/soak.py``): a seeded CI slice runs clean, covers everything, resumes exactly, and its checks bite.

The slice is ``SENSEEXPO_SOAK_EPISODES`` episodes (default 200, the CI slice; at least 30, so that
every env id, map kind and policy comes up) of soak seed 0, run once per module in-process.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shlex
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
    assert not result.failed, "\n".join(soak.format_failure(r) for r in result.failed)
    summary = result.summary()
    assert summary["episodes"] == EPISODES and sorted(result.ran) == list(range(EPISODES))
    assert summary["env_ids"] == sorted(ENV_SPECS)
    assert set(summary["map_kinds"]) == {"native", "procedural:flat", "procedural:house", "procedural:office", *COLLECTIONS}
    assert summary["policies"] == sorted(POLICY_NAMES)
    assert summary["failed"] == 0 and summary["ok"] + summary["provoked"] == EPISODES, summary
    assert summary["ok"] >= 0.8 * EPISODES, summary["provoked_by_kind"]  # the draw provokes, it does not mostly provoke
    ok = [r for r in result.records.values() if r["status"] == "ok"]
    assert sum(r["steps"] for r in ok) >= 10 * len(ok), "episodes should mostly run their step budget"


def test_the_episodes_file_has_one_valid_line_per_episode(ci_slice):
    result, out_dir = ci_slice
    lines = _lines(out_dir / soak.EPISODES_FILE)
    assert [r["index"] for r in lines] == list(range(EPISODES))
    for record in lines:
        assert record["status"] in soak.STATUSES
        assert record["soak_seed"] == SEED and record["env_id"] in ENV_SPECS and record["policy"] in POLICY_NAMES
        assert isinstance(record["wall_s"], float) and record["wall_s"] >= 0
        assert 0 <= record["steps"] <= record["step_budget"] <= soak.DEFAULT_MAX_STEPS
        if record["status"] == "ok":
            assert record["failure_kind"] is None and record["termination"] in ("budget", "policy_done", "terminated", "truncated")
            assert set(record["metrics"]) == set(METRIC_NAMES) and all(0 <= v <= 1 for v in record["metrics"].values())
        elif record["status"] == "provoked":
            assert record["message"] and record["steps"] == 0 and record["failure_kind"] is None
        assert soak._same_draw(record, soak.draw_episode(SEED, record["index"], soak.DEFAULT_MAX_STEPS))


def test_every_provoked_episode_of_the_slice_is_a_listed_error_whose_cause_it_drew(ci_slice):
    result, _ = ci_slice
    listed = {entry.name: entry for entry in soak.PROVOKED_ERRORS}
    for record in (r for r in result.records.values() if r["status"] == "provoked"):
        assert record["provoked"] in listed, record
        entry = listed[record["provoked"]]
        exception, _, message = record["message"].partition(": ")
        assert exception == entry.exception and re.search(entry.pattern, message), (entry, record["message"])
        assert entry.drew_it(record), f"#{record['index']} did not draw what provokes {entry.name}: {record['config']}"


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


def test_a_resume_reruns_a_record_of_the_old_skipped_status(ci_slice, tmp_path):
    result, out_dir = ci_slice
    index = min((r for r in result.records.values() if r["status"] == "ok"), key=lambda r: r["wall_s"])["index"]  # the cheapest
    lines = (out_dir / soak.EPISODES_FILE).read_text().splitlines()
    old = {**json.loads(lines[index]), "status": "skipped", "message": "StartPoseError: counted as a skip before PROVOKED_ERRORS"}
    lines[index] = json.dumps(old)
    (tmp_path / soak.EPISODES_FILE).write_text("\n".join(lines) + "\n")
    resumed = soak.run_soak(EPISODES, seed=SEED, out_dir=tmp_path, progress=False)
    assert resumed.ran == [index]
    assert _without_wall_time(resumed.records[index]) == _without_wall_time(result.records[index])
    assert _without_wall_time(_lines(tmp_path / soak.EPISODES_FILE)[-1]) == _without_wall_time(result.records[index])  # the rerun wins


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
    printed = capsys.readouterr().out
    assert f"FAILED #{EPISODES} wall_overlap at step 3: Violation wall_overlap: made up" in printed
    assert (f"replay: python benchmarks/soak.py --seed {SEED} --max-steps {soak.DEFAULT_MAX_STEPS} --start-index {EPISODES} "
            f"--episodes 1") in printed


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


def small_episode(**config) -> dict:
    """A drawn episode's record fields around a cheap case: procedural house 5, nearest frontier, 8 steps, no predictor, plus ``config``."""
    return {**soak.draw_episode(SEED, 0), "env_id": "SenseExpo-v0", "policy": "nearest_frontier", "policy_config": {}, "step_budget": 8,
            "config": {"floorplan_preset": "house", "map_pick": "fixed", "map_index": 5, "predictor": "none", "window_cells": 64,
                       "overview_cells": 32, **config}}


def test_an_episode_reports_a_violation_a_crash_and_any_library_error_as_failures(monkeypatch, tmp_path):
    spec = small_episode()
    clean = soak.run_episode(spec)
    assert (clean["status"], clean["steps"], clean["provoked"]) == ("ok", 8, None)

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

    # A library error is a failure too, whatever its phase: a map file that is not there (at reset), a predictor that fails to load.
    record = soak.run_episode(small_episode(map_source="file", map_path="/nonexistent/map.yaml"))
    assert (record["status"], record["failure_kind"], record["provoked"]) == ("failed", "exception:reset", None)
    assert record["message"].startswith("MapNotFoundError: map not found: /nonexistent/map.yaml")
    corrupt = tmp_path / "net.pt"
    corrupt.write_bytes(b"not a checkpoint")
    record = soak.run_episode(small_episode(predictor=str(corrupt)))
    assert (record["status"], record["failure_kind"]) == ("failed", "exception:make")
    assert record["message"].startswith(f"PredictorError: checkpoint {corrupt} cannot be read")


REFUSED_KTH_XML = "kth/xml/A0043003/50045944.xml"
#: Real cases of each listed error, as (drawn config, drawn map entry): the published start of MRPB's 10 cm maze has
#: 0.689 m clearance; no cell of MRPB's 5 cm narrow_graph lies in the region a 0.5 m disk can drive through; the KTH
#: XML floor 50045944 has a <Scale> RealDistance of -1.
PROVOKING = {
    "start_narrower_than_robot": ({"map_path": "mrpb/10cm/maze", "robot": {"radius_m": 1.0}, "start_mode": "published"}, {}),
    "no_start_for_robot": ({"map_path": "mrpb/5cm/narrow_graph", "robot": {"radius_m": 0.5}, "start_mode": "random"}, {}),
    "refused_map_file": ({"map_path": REFUSED_KTH_XML}, {"kind": "kth-xml", "collection": "kth-xml", "path": REFUSED_KTH_XML}),
}
#: The same episodes without what provokes the error: the env id's own robot (0.2 m), one of 0.2 m, another drawn map entry.
NOT_PROVOKING = {
    "start_narrower_than_robot": [({"robot": None}, {}), ({"robot": {"radius_m": 0.2}}, {})],
    "no_start_for_robot": [({"robot": None}, {}), ({"robot": {"radius_m": 0.2}}, {})],
    "refused_map_file": [({}, {"path": "kth/xml/A0043001/0510034693.xml"}), ({}, {"path": None})],
}


def provoking_episode(data_root: Path, config: dict, map_entry: dict) -> dict:
    """:func:`small_episode` on a map file of the data root with ``config`` (a None value drops the field) and ``map_entry`` merged in."""
    spec = small_episode(map_source="file", **config)
    spec["config"] = {key: value for key, value in spec["config"].items() if value is not None}
    spec["config"]["map_path"] = str(data_root / spec["config"]["map_path"])
    spec["map"] = {key: value for key, value in {**spec["map"], **map_entry}.items() if value is not None}
    return spec


@pytest.mark.parametrize("name", sorted(PROVOKING))
def test_a_listed_error_is_provoked_only_when_the_episode_drew_what_provokes_it(name, data_root, monkeypatch):
    assert sorted(PROVOKING) == sorted(entry.name for entry in soak.PROVOKED_ERRORS)  # every listed entry has its real case here
    config, map_entry = PROVOKING[name]
    drawn = provoking_episode(data_root, config, map_entry)
    record = soak.run_episode(drawn)
    assert (record["status"], record["provoked"], record["failure_kind"], record["steps"]) == ("provoked", name, None, 0), record
    exception = next(entry.exception for entry in soak.PROVOKED_ERRORS if entry.name == name)
    assert record["message"].startswith(f"{exception}: ")
    summary = soak.format_summary(soak.SoakResult({0: record}, [0], 1.0, Path("episodes.jsonl")).summary())
    assert "ok 0, provoked 1 (100.0 %), failed 0" in summary and f"{name} 1 (" in summary

    # The same exception in an episode that did not draw its cause is a failure.
    from senseexpo_gym.envs.exploration_env import ExplorationEnv
    from senseexpo_gym import errors

    message = record["message"].removeprefix(f"{exception}: ")
    error_class = getattr(errors, exception)

    def same_error(self, *args, **kwargs):
        raise error_class(message)

    monkeypatch.setattr(ExplorationEnv, "reset", same_error)
    for other_config, other_entry in NOT_PROVOKING[name]:
        undrawn = provoking_episode(data_root, {**config, **other_config}, {**map_entry, **other_entry})
        record = soak.run_episode(undrawn)
        assert (record["status"], record["provoked"], record["failure_kind"]) == ("failed", None, "exception:reset"), record
        assert record["message"].startswith(f"{exception}: {message}")

    # What provokes it does not excuse another exception, nor the same one with another message, nor one raised later.
    def other_reset_error(self, *args, **kwargs):
        raise RuntimeError(message)

    monkeypatch.setattr(ExplorationEnv, "reset", other_reset_error)
    assert soak.run_episode(drawn)["status"] == "failed"
    assert soak.provoked_error(drawn, "reset", error_class("something else")) is None
    assert soak.provoked_error(drawn, "step", error_class(message)) is None
    assert soak.provoked_error(drawn, "reset", error_class(message)).name == name


def test_a_failure_is_printed_with_its_kind_message_case_and_a_command_that_replays_it(monkeypatch, capsys, tmp_path):
    spec = soak.draw_episode(SEED, 7, 300)
    violation = {**spec, "status": "failed", "failure_kind": "wall_overlap", "failure_step": 12, "message": "disk at (1.0, 2.0) m: made up",
                 "steps": 12, "wall_s": 0.5}
    lines = soak.format_failure(violation).splitlines()
    assert lines[0] == "FAILED #7 wall_overlap at step 12: Violation wall_overlap: disk at (1.0, 2.0) m: made up"
    assert lines[1].startswith("  case: ")
    case = json.loads(lines[1].removeprefix("  case: "))
    for key in ("env_id", "map", "policy", "policy_config", "seed", "step_budget", "registered_config", "config"):
        assert case[key] == json.loads(json.dumps(spec[key])), key
    replay = lines[2].removeprefix("  replay: ")
    assert lines[2].startswith("  replay: python benchmarks/soak.py ") and len(lines) == 3
    crash = {**violation, "failure_kind": "exception:reset", "failure_step": 0, "message": "MapNotFoundError: map not found: /x.yaml [a.py:1 f]"}
    assert soak.format_failure(crash).splitlines()[0] == "FAILED #7 exception:reset at step 0: MapNotFoundError: map not found: /x.yaml [a.py:1 f]"

    # The replay command runs exactly that episode: main given its arguments draws the same spec.
    ran = []

    def run_soak(episodes, seed, start_index, out_dir, workers, max_steps, progress):
        ran.append(soak.draw_episode(seed, start_index, max_steps) if episodes == 1 else None)
        return soak.SoakResult({start_index: violation}, [start_index], 0.5, Path(out_dir) / soak.EPISODES_FILE)

    monkeypatch.setattr(soak, "run_soak", run_soak)
    assert soak.main(shlex.split(replay)[2:] + ["--no-progress"]) == 1
    assert ran == [spec]
    assert soak.format_failure(violation) in capsys.readouterr().out
