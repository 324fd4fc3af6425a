"""Generate a procedural floor plan (the embedded default map source) and render it to a PNG.

    python examples/render_floor_plan.py [--preset office] [--seed 0] [--out out/floorplan.png]
"""

from __future__ import annotations

import argparse
import time

from senseexpo_gym.envs.rendering import render_grid, save_png
from senseexpo_gym.generators import FLOOR_PLAN_PRESETS, generate_floor_plan


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="office", choices=sorted(FLOOR_PLAN_PRESETS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="out/floorplan.png")
    args = parser.parse_args()

    start = time.perf_counter()
    grid = generate_floor_plan(args.seed, args.preset)
    elapsed_ms = (time.perf_counter() - start) * 1e3
    path = save_png(render_grid(grid), args.out)
    width_m, height_m = grid.size_m
    print(f"{grid.name}: {width_m:.1f} m x {height_m:.1f} m at {grid.resolution_m} m/cell, "
          f"{grid.coverage_area_m2:.0f} m2 to explore, generated in {elapsed_ms:.1f} ms -> {path}")


if __name__ == "__main__":
    main()
