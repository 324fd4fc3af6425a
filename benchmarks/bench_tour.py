"""Replanning time of the SenseExpo tour planner along whole episodes on the largest KTH floor (50015847, 442 x 1327 cells).

Each episode runs in the env with the env's predictor (default: the env default) from a published
start; every route the planner solves anew (``SenseExpoTourPolicy.plan_times_s``: cluster update,
gains, viewpoints, path costs, LKH, refinement) is timed, and so is every step's ``policy.act``.
Baseline in the same run, on the same floor and starts: the greedy SenseExpo planner's goal
selections (``senseexpo_frontier``, ``last_selection_time_s`` of each selection), and nearest
frontier's.

Usage: ``python benchmarks/bench_tour.py [--floor 50015847] [--starts 0 1] [--max-steps 1500] [--predictor senseexpo-s]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium
import numpy as np

import senseexpo_gym  # noqa: F401  (registers the envs)
from senseexpo_gym.evaluation.runner import PolicySpec, make_episode_policy
from senseexpo_gym.loaders import list_collection


def run(policy_name: str, floor: str, start: int, max_steps: int, predictor: str | None) -> dict:
    """One episode: the planner's replan times (s), every selection's time (s), per-step act times (s), steps, coverage."""
    path = next(p for p in list_collection("kth") if p.name == floor)
    overrides = {"map_source": "file", "map_path": str(path), "max_steps": max_steps}
    if predictor:
        overrides["predictor"] = predictor
    env = gymnasium.make("SenseExpo-KTH-v0", **overrides)
    observation, info = env.reset(seed=0, options={"start_index": start})
    policy = make_episode_policy(PolicySpec(policy_name), env)
    policy.reset(0)
    acts, selections = [], []
    while True:
        before = policy.selections
        t0 = time.perf_counter()
        action = policy.act(observation, info)
        acts.append(time.perf_counter() - t0)
        if policy.selections > before:
            selections.append(policy.last_selection_time_s)
        observation, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    env.close()
    return {"plans": list(getattr(policy, "plan_times_s", [])), "selections": selections, "acts": acts,
            "steps": info["step"], "coverage": info["coverage"]}


def describe(label: str, seconds: list[float]) -> str:
    if not seconds:
        return f"{label:34s} (none)"
    ms = np.asarray(seconds) * 1000
    return (f"{label:34s} n={len(ms):5d}  median {np.median(ms):7.2f} ms  mean {ms.mean():7.2f}  p90 {np.percentile(ms, 90):7.2f}"
            f"  max {ms.max():8.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--floor", default="50015847", help="KTH test floor id (the largest by default)")
    parser.add_argument("--starts", type=int, nargs="+", default=[0, 1], help="published start indices")
    parser.add_argument("--max-steps", type=int, default=1500)
    parser.add_argument("--predictor", default=None, help="env predictor (default: the env's default)")
    args = parser.parse_args()
    results: dict[str, list[dict]] = {}
    for name in ("senseexpo_tour", "senseexpo_frontier", "nearest_frontier"):
        for start in args.starts:
            t0 = time.perf_counter()
            out = run(name, args.floor, start, args.max_steps, args.predictor)
            results.setdefault(name, []).append(out)
            print(f"{name} start {start}: {out['steps']} steps, coverage {out['coverage']:.3f}, {time.perf_counter() - t0:.1f} s", flush=True)
    print(f"\nfloor {args.floor}, starts {args.starts}, predictor {args.predictor or 'env default'}, cap {args.max_steps} steps")
    tour = results["senseexpo_tour"]
    plans = [t for r in tour for t in r["plans"]]
    print(describe("senseexpo_tour replans", plans))
    print(describe("senseexpo_tour selections", [t for r in tour for t in r["selections"]]))
    for name, runs in results.items():
        print(describe(f"{name} act per step", [t for r in runs for t in r["acts"]]))
    greedy = [t for r in results["senseexpo_frontier"] for t in r["selections"]]
    print(describe("senseexpo_frontier selections", greedy))
    if plans and greedy:
        print(f"\nmedian replan / median greedy selection: {statistics.median(plans) / statistics.median(greedy):.2f}x; "
              f"target: median replan <= 50 ms -> {'met' if statistics.median(plans) <= 0.050 else 'MISSED'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
