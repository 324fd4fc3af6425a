"""Wall time of the README's main job, ``senseexpo-bench --quick``, against a baseline measured in the same run.

    python benchmarks/bench_quick.py [--runs 2]

Each run starts a fresh ``senseexpo-bench`` process into a new folder (nothing reused), as a user would:
``--quick`` (the env's SenseExpoNet-S, three planners, one replay each, report.html) and the baseline
``--quick --predictor none --replays 0`` (the same episodes' simulation and planning, no predictor call, no
replay), alternating. Prints every run's wall time, the medians and their ratio (what prediction and replays
cost). The target of the README's timing: the quick job at most 60 s with 2 workers on this machine's 2 cores.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

QUICK = ["--quick"]
BASELINE = ["--quick", "--predictor", "none", "--replays", "0"]


def bench_command() -> list[str]:
    """``senseexpo-bench`` beside this Python (the venv's), else through ``python -m``."""
    script = Path(sys.executable).with_name("senseexpo-bench")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "senseexpo_gym.evaluation.cli"]


def timed_run(args: list[str]) -> float:
    """Wall seconds of one fresh ``senseexpo-bench`` run with ``args`` (a failure raises, with its stderr)."""
    with tempfile.TemporaryDirectory(prefix="bench-quick-") as folder:
        started = time.perf_counter()
        done = subprocess.run([*bench_command(), *args, "--out", str(Path(folder) / "run"), "--no-progress"],
                              capture_output=True, text=True)
        wall = time.perf_counter() - started
        if done.returncode != 0:
            raise RuntimeError(f"senseexpo-bench {' '.join(args)} failed:\n{done.stderr[-2000:]}")
    return wall


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=2, help="runs of each command (alternating)")
    args = parser.parse_args(argv)
    walls: dict[str, list[float]] = {"quick": [], "baseline": []}
    for i in range(args.runs):
        for label, command in (("quick", QUICK), ("baseline", BASELINE)):
            walls[label].append(timed_run(command))
            print(f"run {i + 1}: {label:8s} {walls[label][-1]:6.1f} s", flush=True)
    quick, baseline = statistics.median(walls["quick"]), statistics.median(walls["baseline"])
    print(f"\nsenseexpo-bench --quick: median {quick:.1f} s over {args.runs} runs (target <= 60 s, 2 workers)")
    print(f"baseline (--predictor none --replays 0): median {baseline:.1f} s")
    print(f"ratio quick / baseline: {quick / baseline:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
