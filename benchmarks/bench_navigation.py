"""Robot motion and planning costs on real KTH floors at 0.1 m, each against a baseline measured in the same run.

    python benchmarks/bench_navigation.py [--data ../shared/maps] [--floor 50015847]

* body construction (pymunk space from the ground truth) per floor; baseline: the
  numpy wall-segment extraction alone;
* ``RobotBody.move_toward`` (0.3 m moves, free and hitting walls); baseline: one bare
  ``Space.segment_query`` of the same sweep;
* ``InflatedCostMap.update`` on an 84 x 84 changed window; baseline: ``full_update`` of the
  floor (ratio = how much the incremental update saves);
* A* (pyastar2d) for long paths (>= 90 m) and the shortcut smoothing; a navigator step
  that follows its path without replanning.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import numpy as np
import pymunk

from senseexpo_gym.core.grid import FREE, OCCUPIED
from senseexpo_gym.loaders import load_map
from senseexpo_gym.robot import InflatedCostMap, Navigator, RobotBody, plan_path, smooth_path, wall_segments_m
from senseexpo_gym.robot.path_planner import path_length_cells


def _best_of(function, repeats: int) -> float:
    """Smallest wall time of ``repeats`` calls, in seconds (the least disturbed by other load)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def bench_construction(data_root: Path) -> None:
    print("body construction (per floor, best of 3):")
    for floor_dir in sorted((data_root / "kth" / "grids").iterdir()):
        if not floor_dir.is_dir():
            continue
        grid = load_map(floor_dir, resolution_m=0.1)
        build = _best_of(lambda: RobotBody(grid), 3)
        extract = _best_of(lambda: wall_segments_m(grid), 3)
        shapes = RobotBody(grid).shape_count
        print(
            f"  {floor_dir.name:16s} {grid.shape[0]:4d} x {grid.shape[1]:4d} cells  {shapes:5d} segments  "
            f"build {build * 1e3:6.1f} ms  (segment extraction alone {extract * 1e3:5.1f} ms, x{build / extract:.1f})"
        )


def bench_moves(grid, rng: np.random.Generator) -> None:
    body = RobotBody(grid)
    rows, cols = np.nonzero(grid.cells == FREE)
    xy = np.stack(grid.cell_to_world(rows + 0.5, cols + 0.5), axis=1)
    starts = [p for p in xy[rng.permutation(len(xy))[:3000]] if body.clearance_m(*p) >= 0.2][:1000]
    angles = rng.uniform(-math.pi, math.pi, size=len(starts))
    targets = [s + 0.3 * np.array([math.cos(a), math.sin(a)]) for s, a in zip(starts, angles)]
    collided = 0
    start = time.perf_counter()
    for s, t in zip(starts, targets):
        body.reset(tuple(s))
        collided += body.move_toward(t, 0.3).collided
    with_reset = time.perf_counter() - start
    start = time.perf_counter()
    for s in starts:
        body.reset(tuple(s))
    resets = time.perf_counter() - start
    move_us = (with_reset - resets) / len(starts) * 1e6
    query = body.space.segment_query
    everything = pymunk.ShapeFilter()
    start = time.perf_counter()
    for s, t in zip(starts, targets):
        query((float(s[0]), float(s[1])), (float(t[0]), float(t[1])), 0.2, everything)
    bare_us = (time.perf_counter() - start) / len(starts) * 1e6
    print(
        f"move_toward 0.3 m: {move_us:6.1f} us per move ({collided / len(starts):.0%} hit a wall); "
        f"bare pymunk segment_query {bare_us:5.1f} us (x{move_us / bare_us:.1f})"
    )


def _known_floor_costmap(grid) -> tuple[np.ndarray, InflatedCostMap]:
    """A fully known belief of ``grid`` (free / occupied) and its cost map for a 0.2 m robot."""
    belief = np.where(grid.cells == FREE, FREE, OCCUPIED).astype(np.uint8)
    costmap = InflatedCostMap(grid.shape, grid.resolution_m, 0.2)
    costmap.full_update(belief)
    return belief, costmap


def bench_costmap(grid, rng: np.random.Generator) -> None:
    belief, costmap = _known_floor_costmap(grid)
    height, width = grid.shape
    windows = [(r, r + 84, c, c + 84) for r, c in zip(rng.integers(0, height - 84, 200), rng.integers(0, width - 84, 200))]
    start = time.perf_counter()
    for window in windows:
        costmap.update(belief, window)
    window_us = (time.perf_counter() - start) / len(windows) * 1e6
    full = statistics.median(_best_of(lambda: costmap.full_update(belief), 1) for _ in range(20))
    print(
        f"cost map update, 84 x 84 window: {window_us:6.0f} us; full recompute of {height} x {width}: "
        f"{full * 1e3:5.2f} ms (median of 20); the window update is {full * 1e6 / window_us:.0f}x cheaper"
    )


def bench_planning(grid, rng: np.random.Generator) -> None:
    belief, costmap = _known_floor_costmap(grid)
    passable = np.argwhere(np.isfinite(costmap.weights))
    astar_ms, smooth_ms, lengths, smoothed = [], [], [], []
    pairs = []
    while len(astar_ms) < 10:
        start_cell, goal_cell = (tuple(passable[i]) for i in rng.integers(len(passable), size=2))
        if math.dist(start_cell, goal_cell) * grid.resolution_m < 60:
            continue
        t0 = time.perf_counter()
        path = plan_path(costmap.weights, start_cell, goal_cell)
        t1 = time.perf_counter()
        if path is None or path_length_cells(path) * grid.resolution_m < 90:
            continue
        kept = smooth_path(path, costmap.weights, costmap.clearance_cells, costmap.shortcut_clearance_cells)
        t2 = time.perf_counter()
        astar_ms.append((t1 - t0) * 1e3)
        smooth_ms.append((t2 - t1) * 1e3)
        lengths.append(path_length_cells(path) * grid.resolution_m)
        smoothed.append(path_length_cells(path[kept]) * grid.resolution_m)
        pairs.append((start_cell, goal_cell))
    print(
        f"A* for paths of {min(lengths):.0f}-{max(lengths):.0f} m: median {statistics.median(astar_ms):5.1f} ms "
        f"(max {max(astar_ms):.1f}); smoothing {statistics.median(smooth_ms):4.1f} ms; "
        f"smoothed length {statistics.mean(np.array(smoothed) / np.array(lengths)):.0%} of the raw A* path"
    )
    body = RobotBody(grid)
    navigator = Navigator(body, InflatedCostMap(grid.shape, grid.resolution_m, 0.2))
    navigator.reset(grid.cell_to_world(pairs[0][0][0] + 0.5, pairs[0][0][1] + 0.5), belief)
    navigator.set_goal(grid.cell_to_world(pairs[0][1][0] + 0.5, pairs[0][1][1] + 0.5))
    navigator.step(belief, None)  # plans
    start = time.perf_counter()
    steps = 0
    for steps in range(1, 201):
        if navigator.step(belief, None).goal_reached:
            break
    step_us = (time.perf_counter() - start) / steps * 1e6
    print(f"navigator step along a planned path (no replan): {step_us:5.0f} us per step over {steps} steps")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default_data = Path(__file__).resolve().parents[1].parent / "shared" / "maps"
    parser.add_argument("--data", type=Path, default=default_data, help="folder holding kth/ (default ../shared/maps)")
    parser.add_argument("--floor", default="50015847", help="KTH floor for the move, cost map and A* figures")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    bench_construction(args.data)
    grid = load_map(args.data / "kth" / "grids" / args.floor, resolution_m=0.1)
    print(f"floor {args.floor}: {grid.shape[0]} x {grid.shape[1]} cells at 0.1 m")
    bench_moves(grid, rng)
    bench_costmap(grid, rng)
    bench_planning(grid, rng)


if __name__ == "__main__":
    main()
