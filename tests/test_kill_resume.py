"""SIGKILL at random moments: a benchmark and a training run resume to exactly what an uninterrupted run gives.

Each run is started as its own process (the command-line tools), killed with SIGKILL at seeded
random moments several times, then run to the end; the results must equal an uninterrupted
run's, and no temp file of the killed writers may be left behind.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
import torch

from senseexpo_gym.evaluation.results import EvaluationResult
from senseexpo_gym.loaders import kth_xml_training_floors
from senseexpo_gym.research.dataset import generate_dataset
from senseexpo_gym.research.training import resume_path

REPO_ROOT = Path(__file__).resolve().parents[1]
KILLS = 3


def run_killed(argv: list[str], progress: Callable[[], int], kill_after_s: list[float], cwd: Path) -> list[tuple[int, int, int]]:
    """Start ``argv`` once per delay; once it has made progress beyond where it started (``progress()``
    grows), SIGKILL it after that many more seconds. Returns (exit code, progress at start, at the kill)."""
    runs = []
    for delay in kill_after_s:
        before = progress()
        proc = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                env={**os.environ, "OMP_NUM_THREADS": "1"})
        deadline = time.monotonic() + 300
        while proc.poll() is None and progress() <= before and time.monotonic() < deadline:
            time.sleep(0.02)
        try:
            proc.wait(timeout=delay)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
        runs.append((proc.returncode, before, progress()))
    return runs


def timed_run(argv: list[str], cwd: Path) -> float:
    """Run ``argv`` to the end (it must succeed); returns its wall time in seconds."""
    started = time.monotonic()
    subprocess.run(argv, cwd=cwd, check=True, stdout=subprocess.DEVNULL, env={**os.environ, "OMP_NUM_THREADS": "1"})
    return time.monotonic() - started


def temp_files(folder: Path) -> list[Path]:
    return sorted(folder.rglob(".*.tmp"))


def comparable(result: EvaluationResult) -> list:
    """Every episode's key, termination and trace, without wall-clock times."""
    return sorted(((e.key, e.termination, e.error, {c: v for c, v in e.trace.items() if c != "step_wall_s"})
                   for e in result.episodes), key=lambda row: str(row[0]))


def test_a_benchmark_killed_several_times_resumes_to_the_uninterrupted_results(tmp_path):
    def bench(out: Path) -> list[str]:
        return [sys.executable, "-m", "senseexpo_gym.evaluation.cli", "--maps", "procedural:office:1", "procedural:house:1",
                "--policies", "nearest_frontier", "random_frontier", "--seeds", "0", "1", "--max-steps", "300",
                "--predictor", "smoothing", "--workers", "1", "--out", str(out), "--no-progress"]

    full_s = timed_run(bench(tmp_path / "straight"), REPO_ROOT)
    killed = tmp_path / "killed"

    def episodes_done() -> int:
        return len(list((killed / "episodes").glob("*.json"))) if (killed / "episodes").is_dir() else 0

    # Under one episode: the straight run's shortest episode (its steps' wall times; full_s also holds the start-up).
    shortest_episode_s = min(sum(e.trace["step_wall_s"]) for e in EvaluationResult.load(tmp_path / "straight").episodes)
    delays = np.random.default_rng(10).uniform(0.0, shortest_episode_s / 2, size=KILLS).tolist()
    runs = run_killed(bench(killed), episodes_done, delays, REPO_ROOT)
    assert all(code == -signal.SIGKILL for code, _, _ in runs), f"every run must be killed midway: {runs} (full run {full_s:.1f} s)"
    assert episodes_done() < 8
    timed_run(bench(killed), REPO_ROOT)
    assert comparable(EvaluationResult.load(killed)) == comparable(EvaluationResult.load(tmp_path / "straight"))
    assert len(EvaluationResult.load(killed).episodes) == 8
    assert temp_files(killed) == []
    for name in ("summaries.csv", "time_to_coverage.md", "run.json"):
        assert (killed / name).stat().st_size > 0, name


@pytest.fixture(scope="module")
def kill_dataset(data_root, tmp_path_factory):
    """24 samples from one KTH XML training floor, 64-cell windows."""
    out = tmp_path_factory.mktemp("kill") / "ds"
    generate_dataset([kth_xml_training_floors(data_root)[0]], out, samples=24, seed=3, split="train", window_cells=64)
    return out


def test_a_training_run_killed_several_times_resumes_to_the_same_checkpoint(kill_dataset, tmp_path):
    def train(out: Path) -> list[str]:
        return [sys.executable, "-m", "senseexpo_gym.research.cli", "--data", str(kill_dataset), "--out", str(out),
                "--arch", "unet-s", "--steps", "12", "--batch-size", "2", "--checkpoint-every", "1", "--val-data", str(kill_dataset),
                "--val-every", "4", "--val-samples", "4", "--resnet-pl-weight", "0", "--no-progress"]

    timed_run(train(tmp_path / "straight.pt"), REPO_ROOT)
    killed = tmp_path / "killed" / "model.pt"
    killed.parent.mkdir()

    def steps_done() -> int:
        state = resume_path(killed)
        try:
            return int(torch.load(state, weights_only=True)["step"]) if state.is_file() else 0
        except Exception:  # noqa: BLE001 - replaced while being read: count it next time
            return 0

    delays = np.random.default_rng(11).uniform(0.0, 0.5, size=KILLS).tolist()
    runs = run_killed(train(killed), steps_done, delays, REPO_ROOT)
    assert all(code == -signal.SIGKILL for code, _, _ in runs), f"every run must be killed midway: {runs}"
    assert 0 < steps_done() < 12
    timed_run(train(killed), REPO_ROOT)
    straight = torch.load(tmp_path / "straight.pt", weights_only=True)
    resumed = torch.load(killed, weights_only=True)
    assert resumed["extra"]["step"] == straight["extra"]["step"] == 12
    for name, tensor in straight["state_dict"].items():
        assert torch.equal(tensor, resumed["state_dict"][name]), name
    assert [h["step"] for h in resumed["extra"]["validation"]] == [4, 8, 12]
    assert temp_files(killed.parent) == []
