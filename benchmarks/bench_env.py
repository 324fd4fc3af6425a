"""Env steps per second, reset time and memory per env, on a KTH floor (default and "mapex" presets).

    python benchmarks/bench_env.py [--floor 50052750] [--steps 1000]

The driver commits to a random observed-free goal for 20 steps at a time (goal changes
and replans as an exploring planner would cause). Baseline measured in the same run: the
bare lidar scan + belief update (the floor under any env step). Rates are per CPU second of
this single-threaded process (``time.process_time``: the machine may be shared); the wall-clock
rate is printed beside them.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import time

import numpy as np


def _driver_goal(view, rng: np.random.Generator) -> np.ndarray:
    rows, cols = np.nonzero(view.observed == 0)
    k = int(rng.integers(rows.size))
    return view.action_for_cell(rows[k], cols[k])


def bench_preset(preset: str, floor: str, steps: int, data_root: str, predictor: str = "smoothing", predict_every: int = 5) -> dict[str, float]:
    from senseexpo_gym.core.belief import BeliefMap
    from senseexpo_gym.envs.exploration_env import ExplorationEnv
    from senseexpo_gym.sensors.lidar import Lidar

    path = os.path.join(data_root, "kth", "grids", floor)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    env = ExplorationEnv(preset=preset, map_source="file", map_path=path, predictor=predictor, predict_every_steps=predict_every)
    resets = []
    for seed in range(5):
        start = time.perf_counter()
        obs, info = env.reset(seed=seed)
        resets.append(time.perf_counter() - start)
    rss_after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    rng = np.random.default_rng(0)
    action = _driver_goal(info["planner_view"], rng)
    start, start_cpu = time.perf_counter(), time.process_time()
    done_steps = 0
    for t in range(steps):
        if t % 20 == 0:
            action = _driver_goal(info["planner_view"], rng)
        obs, reward, terminated, truncated, info = env.step(action)
        done_steps += 1
        if terminated or truncated:
            obs, info = env.reset(seed=t)
    elapsed_cpu = time.process_time() - start_cpu
    elapsed = time.perf_counter() - start

    # the baseline's own lidar and belief on the env's floor (public API only), scanned from the robot's last pose
    grid = env.unwrapped.grid
    lidar, belief = Lidar(env.config.lidar, grid), BeliefMap.for_grid(grid)
    pose = info["planner_view"].pose
    scan_start = time.process_time()
    for _ in range(200):
        belief.reset()
        lidar.scan_into(belief, pose, rng)
    scan_s = (time.process_time() - scan_start) / 200
    return {
        "steps_per_s": done_steps / elapsed_cpu,
        "ms_per_step": 1e3 * elapsed_cpu / done_steps,
        "wall_steps_per_s": done_steps / elapsed,
        "reset_first_ms": 1e3 * resets[0],
        "reset_median_ms": 1e3 * statistics.median(resets[1:]),
        "rss_growth_mb": (rss_after - rss_before) / 1024,
        "scan_update_ms": 1e3 * scan_s,
        "coverage": info["coverage"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--floor", default="50052750")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--data-root", default=os.environ.get("SENSEEXPO_DATA", "../shared/maps"))
    parser.add_argument("--predictor", default="smoothing", help="predictor name (e.g. senseexpo-s) or checkpoint")
    parser.add_argument("--predict-every", type=int, default=5, help="run the predictor every N steps")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)  # one core, as the targets are stated
    print(f"KTH floor {args.floor}, {args.steps} steps, predictor {args.predictor!r} every {args.predict_every} steps, one process, one thread")
    print(f"{'preset':8} {'steps/s':>8} {'ms/step':>8} {'wall st/s':>9} {'reset 1st ms':>12} {'reset ms':>9} {'RSS +MB':>8} "
          f"{'scan+update ms':>15} {'step/scan':>9}")
    for preset in ("default", "mapex"):
        r = bench_preset(preset, args.floor, args.steps, args.data_root, args.predictor, args.predict_every)
        ratio = r["ms_per_step"] / r["scan_update_ms"]
        print(f"{preset:8} {r['steps_per_s']:8.0f} {r['ms_per_step']:8.2f} {r['wall_steps_per_s']:9.0f} {r['reset_first_ms']:12.0f} {r['reset_median_ms']:9.1f} "
              f"{r['rss_growth_mb']:8.1f} {r['scan_update_ms']:15.3f} {ratio:9.1f}x")


if __name__ == "__main__":
    main()
