"""Time procedural floor-plan generation per preset at 0.1 m against two baselines measured in the same run.

Baselines: (1) a plain ``np.zeros`` + ``cv2.rectangle`` raster of as many room outlines as the
generated plan has rooms (the least any rasteriser must do), (2) ``np.load`` of a real KTH floor's
``occ_map.npy`` (what a user pays to get a real map instead). Run:
``python benchmarks/bench_floorplan.py [--seeds 20] [--data ../shared/maps]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

from senseexpo_gym.core.grid import clearance_cells_map
from senseexpo_gym.generators import FLOOR_PLAN_PRESETS, FloorPlanConfig, generate_floor_plan

BUDGET_MS = 100.0  # the office floor (60 m x 40 m at 0.1 m) must generate faster than this (median)


def time_ms(fn, repeats: int = 1) -> float:
    """Best-of-``repeats`` wall time of one call, in milliseconds."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def room_count(config: FloorPlanConfig, seed: int) -> int:
    """Rooms of a generated plan: free-space pieces once every door is closed by erosion."""
    grid = generate_floor_plan(seed, config)
    cut = clearance_cells_map(grid.cells) > config.door_width_m / config.resolution_m / 2 + 0.5
    return cv2.connectedComponents(cut.astype(np.uint8), connectivity=4)[0] - 1


def rectangles_baseline(shape: tuple[int, int], rooms: int, rng: np.random.Generator) -> None:
    """np.zeros + cv2.rectangle outlines of ``rooms`` random rooms: a lower bound on rasterising a plan."""
    cells = np.zeros(shape, dtype=np.uint8)
    h, w = shape
    for x0, y0, dx, dy in rng.integers(0, [w - 60, h - 60, 60, 60], size=(rooms, 4)):
        cv2.rectangle(cells, (int(x0), int(y0)), (int(x0 + dx), int(y0 + dy)), 2, thickness=2)


def summary(values: list[float]) -> str:
    return f"median {statistics.median(values):7.2f}  min {min(values):7.2f}  max {max(values):7.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[1].parent / "shared" / "maps")
    args = parser.parse_args()

    kth_floor = next(iter(sorted((args.data / "kth" / "grids").glob("*/occ_map.npy"))), None)
    load_ms = [time_ms(lambda: np.load(kth_floor), repeats=3) for _ in range(args.seeds)] if kth_floor else []
    if kth_floor:
        shape = np.load(kth_floor).shape
        print(f"baseline np.load {kth_floor.parent.name}/occ_map.npy {shape}: {summary(load_ms)} ms")
    else:
        print(f"baseline np.load: no KTH floor under {args.data} (pass --data)")

    configs = dict(FLOOR_PLAN_PRESETS)
    configs["office+clutter"] = FloorPlanConfig.preset("office", clutter_density=0.15)
    print(f"{'preset':15s} {'cells':>10s}  generation ms (over {args.seeds} seeds)                 "
          f"rect-baseline ms (median)   ratio gen/rect   ratio gen/np.load")
    for name, config in configs.items():
        generate_floor_plan(0, config)  # warm-up
        gen_ms, rect_ms = [], []
        rng = np.random.default_rng(0)
        for seed in range(args.seeds):
            gen_ms.append(time_ms(lambda: generate_floor_plan(seed, config)))
            shape = (round(config.height_m / config.resolution_m), round(config.width_m / config.resolution_m))
            rooms = room_count(config, seed)
            rect_ms.append(time_ms(lambda: rectangles_baseline(shape, rooms, rng)))
        median_gen, median_rect = statistics.median(gen_ms), statistics.median(rect_ms)
        load_ratio = f"{median_gen / statistics.median(load_ms):8.1f}x" if load_ms else "     n/a"
        print(f"{name:15s} {shape[0]:>4d}x{shape[1]:<5d}  {summary(gen_ms)}   {median_rect:10.3f}               "
              f"{median_gen / median_rect:8.1f}x        {load_ratio}")
        if name == "office":
            verdict = "OK" if median_gen < BUDGET_MS else "OVER BUDGET"
            print(f"{'':15s} office budget {BUDGET_MS:.0f} ms: {verdict}")


if __name__ == "__main__":
    main()
