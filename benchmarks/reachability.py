"""How much of each real floor's coverage region the 0.2 m robot can reach from its starts: old planning model vs new.

    python benchmarks/reachability.py [--data ../shared/maps] [--radius 0.2] [--native]

On the fully known ground truth (every free cell free, everything else occupied), per
start, the fraction of the coverage region reachable by A* on the cost map
(:mod:`senseexpo_gym.robot.floor_reach`): ``body`` = coverage cells the robot's disk can
overlap (the headline: target >= 0.95), ``centre`` = coverage cells its centre can stand on.

* old: the KTH grids halved to 0.1 m with MapEx's occupancy-wins min-pool, and the former
  cost map (clearance from cell centre to obstacle cell centre, impassable below
  ``radius / res + sqrt(2) / 2``);
* new: the default loader (``downsample="keep-openings"``) and :class:`InflatedCostMap`
  (centre to obstacle *square*, impassable below the radius).

Starts: the published start poses (``pubK``), else the 4 random starts the env draws for the
floor (``start_mode="published"`` falls back to ``random_free_pose``; ``sNo`` / ``sNn``: reset
seed N, drawn on the old grid anywhere, as the env drew before / on the new grid inside the region the
robot's disk can drive through, as the env draws now). ``--native`` adds the new model on the native 0.05 m KTH grid: a physical
reference (a room unreachable there is closed in the raster itself). The MRPB 10 cm maps are
loaded at their own resolution, so only the cost map differs there.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import cv2
import numpy as np

from senseexpo_gym.core.grid import FREE, OccupancyGrid
from senseexpo_gym.loaders import data_root, list_collection, load_collection_map
from senseexpo_gym.robot import InflatedCostMap
from senseexpo_gym.robot.floor_reach import env_start_poses, known_belief, reach_from

TARGET = 0.95


def old_weights(grid: OccupancyGrid, radius_m: float) -> np.ndarray:
    """The former cost map's passable cells: centre-to-centre clearance >= radius / res + sqrt(2) / 2 (outside occupied)."""
    free = np.pad((grid.cells == FREE).astype(np.uint8), 1, constant_values=0)
    clearance = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    inflation = radius_m / grid.resolution_m + math.sqrt(2.0) / 2.0
    return np.where(clearance < np.float32(inflation), np.float32(np.inf), np.float32(1.0)).astype(np.float32)


def new_weights(grid: OccupancyGrid, radius_m: float) -> np.ndarray:
    costmap = InflatedCostMap(grid.shape, grid.resolution_m, radius_m)
    costmap.full_update(known_belief(grid))
    return costmap.weights


def report(collection: str, root: Path, radius_m: float, native: bool, options: dict) -> list[float]:
    paths = list_collection(collection, root)
    header = f"{'floor':16s} {'start':>5s} {'start (x, y) m':>16s}   {'old body':>8s} {'new body':>8s} {'ratio':>6s}   {'old ctr':>7s} {'new ctr':>7s}"
    if native:
        header += f"   {'0.05 m body':>11s}"
    print(f"\n## {collection} ({len(paths)} maps), robot radius {radius_m} m, {'published' if collection == 'mrpb' else 'published or env random'} starts")
    print(header)
    worst = []
    for index, path in enumerate(paths):
        grid = load_collection_map(collection, path, root, 0.1, **options)
        old_grid = load_collection_map(collection, path, root, 0.1, downsample="occupancy-wins", **options) if collection == "kth" else grid
        native_grid = load_collection_map(collection, path, root, 0.05, **options) if native and collection == "kth" else None
        starts = [(f"pub{k}", pose) for k, pose in enumerate(grid.start_poses)]
        if not starts:  # the env's random starts: as drawn on the old grid (before) and on the new one (now)
            seeds = [index + k * len(paths) for k in range(4)]
            for tag, drawn_on in (("o", old_grid), ("n", grid)):
                drawn = env_start_poses(drawn_on, index, len(paths), radius_m=None if tag == "o" else radius_m)
                starts += [(f"s{seed}{tag}", pose) for seed, pose in zip(seeds, drawn)]
        w_old, w_new = old_weights(old_grid, radius_m), new_weights(grid, radius_m)
        w_native = new_weights(native_grid, radius_m) if native_grid is not None else None
        name = path.name if collection == "kth" else path.parent.name
        for label, start in starts:
            old = reach_from(old_grid, w_old, start, radius_m)
            new = reach_from(grid, w_new, start, radius_m)
            worst.append(new.body)
            ratio = new.body / old.body if old.body > 0 else math.inf
            line = (
                f"{name[:16]:16s} {label:>5s} ({start.x_m:6.2f}, {start.y_m:6.2f})   "
                f"{old.body:8.3f} {new.body:8.3f} {ratio:6.2f}   {old.centre:7.3f} {new.centre:7.3f}"
            )
            if w_native is not None:
                line += f"   {reach_from(native_grid, w_native, start, radius_m).body:11.3f}"
            if new.body < TARGET:
                line += "   < target"
            print(line, flush=True)
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=None, help="data root (default $SENSEEXPO_DATA or ../shared/maps)")
    parser.add_argument("--radius", type=float, default=0.2, help="robot radius in metres (default 0.2, MapEx's)")
    parser.add_argument("--native", action="store_true", help="also the new model on the native 0.05 m KTH grids")
    args = parser.parse_args()
    root = data_root(args.data)
    started = time.perf_counter()
    kth = report("kth", root, args.radius, args.native, {})
    mrpb = report("mrpb", root, args.radius, False, {"exterior": "unknown"})
    for name, values in (("kth", kth), ("mrpb", mrpb)):
        below = sum(v < TARGET for v in values)
        print(f"{name}: new body fraction min {min(values):.3f}, median {np.median(values):.3f}; {below} of {len(values)} starts below {TARGET}")
    print(f"({time.perf_counter() - started:.1f} s)")


if __name__ == "__main__":
    main()
