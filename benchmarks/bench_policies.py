"""Goal-selection time of every exploration policy on partly explored KTH floors at 0.1 m.

The belief is built with the library's own components: the lidar scans the ground truth from
the published start pose and from random reachable poses nearby (a partly explored floor), the
belief map integrates the scans, the smoothing predictor's local windows are fused into the
predicted map, and the navigator's inflated cost map gives ``cost_weights``. Each policy then
selects a goal from scratch (``select_goal``) several times; the median is reported.

Baseline in the same run: the random-frontier policy, i.e. the work every frontier policy
shares (reachability + observed frontier regions); plus, for the path costs, scikit-image's
``MCP_Geometric`` whole-map distance field against this library's Dijkstra, and for the env's
per-step frontier count, the incremental ``FrontierTracker`` against a full-map frontier pass.

Usage: ``python benchmarks/bench_policies.py [--floors 50015847 50052750] [--scans 12] [--repeats 7]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from senseexpo_gym.core.belief import BeliefMap
from senseexpo_gym.core.frontiers import FrontierTracker, frontier_mask
from senseexpo_gym.core.grid import FREE, Pose, components_containing
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.loaders.kth_grid import load_kth_grid
from senseexpo_gym.policies import make_policy
from senseexpo_gym.policies.path_costs import path_cost_field_m
from senseexpo_gym.predictors.heuristic import SmoothingPredictor
from senseexpo_gym.robot.costmap import InflatedCostMap
from senseexpo_gym.sensors.lidar import Lidar, LidarConfig

RESOLUTION_M = 0.1
ROBOT_RADIUS_M = 0.2
WINDOW_CELLS = 256
BUDGET_MS = 50.0


def data_root() -> Path:
    env = os.environ.get("SENSEEXPO_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "maps"


def partly_explored_view(floor: str, scans: int, seed: int = 0) -> tuple[PlannerView, float]:
    """A PlannerView of a KTH floor after ``scans`` lidar scans around its first start pose, and the explored fraction."""
    grid = load_kth_grid(data_root() / "kth" / "grids" / floor, RESOLUTION_M)
    rng = np.random.default_rng(seed)
    lidar = Lidar(LidarConfig(), grid)
    belief = BeliefMap.for_grid(grid)
    predictor = SmoothingPredictor()
    start = grid.start_poses[0]
    start_rc = grid.cell_of(start.x_m, start.y_m)
    reachable = np.argwhere(components_containing(grid.free_mask, [start_rc]))
    near = reachable[np.hypot(*(reachable - np.array(start_rc)).T) * RESOLUTION_M < 15.0]
    poses = [start] + [grid.cell_to_world(r + 0.5, c + 0.5) + (0.0,) for r, c in near[rng.choice(len(near), scans - 1)]]
    for pose in poses:
        lidar.scan_into(belief, pose, rng)
        centre = grid.cell_of(pose[0], pose[1])
        window = belief.local_window(centre, WINDOW_CELLS)[None]
        belief.fuse_prediction(centre, predictor(window)[0])
    costmap = InflatedCostMap(grid.shape, RESOLUTION_M, ROBOT_RADIUS_M, unknown_cost=2.0)
    costmap.full_update(belief.observed)
    x_m, y_m = poses[-1][0], poses[-1][1]

    view = PlannerView(belief.observed, belief.predicted, costmap.weights, Pose(x_m, y_m, 0.0), RESOLUTION_M,
                       grid.origin_m, LidarConfig().max_range_m, ROBOT_RADIUS_M, step=100)
    explored = belief.observed_coverage_cells / max(belief.coverage_cells, 1)
    return view, explored


def median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def bench_floor(floor: str, scans: int, repeats: int) -> None:
    view, explored = partly_explored_view(floor, scans)
    h, w = view.shape
    print(f"\nfloor {floor}: {h} x {w} cells at {RESOLUTION_M} m, {explored:.0%} of the coverage region observed, "
          f"{int((view.observed == FREE).sum())} observed free cells")
    predictor = SmoothingPredictor()
    timings: dict[str, float] = {}
    for name in ("random_frontier", "nearest_frontier", "senseexpo_frontier", "mapex"):
        policy = make_policy(name, predictor=predictor)
        allowed = policy._allowed_mask(view)

        def select() -> None:
            policy.reset(0)
            if name == "mapex":
                policy.prediction = cached  # goal selection between refreshes (the common case)
            policy._allowed_mask(view)
            goal = policy.select_goal(view, allowed)
            assert goal is not None, f"{name} found no goal on {floor}"

        if name == "mapex":
            policy.reset(0)
            refresh_ms = median_ms(lambda: policy._predict_global(view), max(2, repeats // 3))
            cached = policy._predict_global(view)
            print(f"  mapex global prediction refresh (every {policy.config.refresh_every_steps} steps, "
                  f"{-(-h // WINDOW_CELLS) * -(-w // WINDOW_CELLS)} tiles, smoothing predictor): {refresh_ms:7.1f} ms")
        select()  # warm-up (numba compile, imports)
        timings[name] = median_ms(select, repeats)
    base = timings["random_frontier"]
    for name, ms in timings.items():
        flag = "ok" if ms < BUDGET_MS else f"OVER the {BUDGET_MS:.0f} ms budget"
        print(f"  {name:20s} goal selection {ms:7.1f} ms   x{ms / base:5.2f} vs random_frontier baseline   {flag}")

    tracker = FrontierTracker(view.shape)
    tracker.reset(view.observed)
    r, c = view.robot_cell
    for side in (60, 400):  # a lidar update window: a few metres, or a whole 20 m scan
        window = (r - side // 2, r + side // 2, c - side // 2, c + side // 2)
        incremental_ms = median_ms(lambda: tracker.update(view.observed, window), 20)
        full_ms = median_ms(lambda: int(frontier_mask(view.observed).sum()), 20)
        print(f"  FrontierTracker.update on a {side} x {side} window: {incremental_ms:6.3f} ms vs full frontier pass "
              f"{full_ms:6.3f} ms (x{full_ms / incremental_ms:4.1f} faster)")

    from skimage.graph import MCP_Geometric

    weights64 = view.cost_weights.astype(np.float64)
    mcp_ms = median_ms(lambda: MCP_Geometric(weights64).find_costs([view.robot_cell]), max(2, repeats // 2))
    ours_ms = median_ms(lambda: path_cost_field_m(view.cost_weights, view.robot_cell, RESOLUTION_M), max(2, repeats // 2))
    print(f"  whole-map path-cost field: numba Dijkstra {ours_ms:6.1f} ms vs skimage MCP_Geometric {mcp_ms:6.1f} ms "
          f"(x{mcp_ms / ours_ms:4.2f} faster); policies stop it early at their targets")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--floors", nargs="+", default=["50015847", "50010535_PLAN1", "50052750"])
    parser.add_argument("--scans", type=int, default=12)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    for floor in args.floors:
        bench_floor(floor, args.scans, args.repeats)


if __name__ == "__main__":
    main()
