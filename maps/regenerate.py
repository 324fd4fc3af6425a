"""Regenerate the procedural maps shipped in maps/ (ROS map_server YAML + PGM, 0.1 m per cell).

    python maps/regenerate.py

Each map is ``<preset>-<seed>.yaml`` + ``.pgm``; load one with
``senseexpo_gym.loaders.load_map("maps/office-0.yaml")``. The README picture is
regenerated too (docs/floorplan_office.png).
"""

from __future__ import annotations

from pathlib import Path

from senseexpo_gym.envs.rendering import render_grid, save_png
from senseexpo_gym.generators import generate_floor_plan
from senseexpo_gym.loaders import save_map

SHIPPED = [("flat", 0), ("flat", 1), ("house", 0), ("house", 1), ("office", 0), ("office", 1)]
HERE = Path(__file__).resolve().parent


def main() -> None:
    for preset, seed in SHIPPED:
        grid = generate_floor_plan(seed, preset)
        path = save_map(grid, HERE / f"{preset}-{seed}.yaml")
        print(f"wrote {path.relative_to(HERE.parent)} ({grid.shape[0]} x {grid.shape[1]} cells)")
    save_png(render_grid(generate_floor_plan(0, "office")), HERE.parent / "docs" / "floorplan_office.png")


if __name__ == "__main__":
    main()
