"""Procedural floor plans: determinism, closed walls, reachable rooms, wall thickness, bad configs, realism vs KTH."""

from __future__ import annotations

import math
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, clearance_cells_map, components_containing
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.generators import FLOOR_PLAN_PRESETS, FloorPlanConfig, generate_floor_plan

ROBOT_RADIUS_M = 0.2
PRESETS = sorted(FLOOR_PLAN_PRESETS)


# ---------------------------------------------------------------------- measurement helpers
def occupied_runs(cells: np.ndarray, before: np.uint8, after: np.uint8) -> np.ndarray:
    """Lengths of the straight runs of OCCUPIED cells (rows and columns) with code ``before`` at one end and ``after`` at the other."""
    lengths = []
    for grid in (cells, cells.T):
        for line in grid:
            edges = np.diff(np.concatenate(([0], (line == OCCUPIED).astype(np.int8), [0])))
            starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
            inside = (starts > 0) & (stops < line.size)
            starts, stops = starts[inside], stops[inside]
            ends = (line[starts - 1], line[stops])
            match = ((ends[0] == before) & (ends[1] == after)) | ((ends[0] == after) & (ends[1] == before))
            lengths.append(stops[match] - starts[match])
    return np.concatenate(lengths)


def eroded_by_robot(grid: OccupancyGrid) -> np.ndarray:
    """Cells where a disc of the robot's radius fits (centre at least radius + half a cell from every non-free cell centre)."""
    return clearance_cells_map(grid.cells) >= ROBOT_RADIUS_M / grid.resolution_m + 0.5


def count_components(mask: np.ndarray) -> int:
    return cv2.connectedComponents(mask.astype(np.uint8), connectivity=4)[0] - 1


def assert_floor_plan_invariants(grid: OccupancyGrid, config: FloorPlanConfig) -> None:
    """Every property a generated plan promises, checked from the cells alone."""
    res = config.resolution_m
    cells, free = grid.cells, grid.cells == FREE
    assert grid.source == "procedural"
    assert abs(grid.size_m[0] - config.width_m) <= res + 1e-9 and abs(grid.size_m[1] - config.height_m) <= res + 1e-9
    assert set(np.unique(cells).tolist()) <= {int(FREE), int(UNKNOWN), int(OCCUPIED)}
    assert config.outside_margin_m < res or (cells == UNKNOWN).any()
    # Closed walls: no free cell on the border, none 4-adjacent to unknown space.
    assert not (free[0].any() or free[-1].any() or free[:, 0].any() or free[:, -1].any())
    cross = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=np.uint8)
    assert not (cv2.dilate(free.astype(np.uint8), cross).astype(bool) & (cells == UNKNOWN)).any()
    # One free region, reached by a flood fill from the start pose, equal to the coverage region.
    start = grid.validate_pose(grid.start_poses[0], clearance_m=0.5)
    reached = components_containing(free, [grid.cell_of(start.x_m, start.y_m)])
    assert np.array_equal(reached, free) and np.array_equal(grid.coverage, free)
    # The robot fits through every door: the robot-eroded free space is still one piece covering most of it.
    eroded = eroded_by_robot(grid)
    assert count_components(eroded) == 1
    assert eroded.sum() >= 0.55 * free.sum()
    # Wall thickness: interior walls (free on both sides) and the exterior wall (free to unknown) are never thinner than configured.
    interior = occupied_runs(cells, FREE, FREE)
    exterior = occupied_runs(np.pad(cells, 1, constant_values=UNKNOWN), FREE, UNKNOWN)  # padded: the wall may touch the border
    assert interior.size == 0 or interior.min() >= max(1, round(config.wall_thickness_m / res))
    assert exterior.min() == max(1, round(config.exterior_wall_thickness_m / res))


# ---------------------------------------------------------------------- determinism
@pytest.mark.parametrize("preset", PRESETS)
def test_same_seed_gives_identical_map_and_other_seeds_differ(preset: str) -> None:
    first, again, other = generate_floor_plan(7, preset), generate_floor_plan(7, preset), generate_floor_plan(8, preset)
    assert np.array_equal(first.cells, again.cells) and np.array_equal(first.coverage, again.coverage)
    assert first.start_poses == again.start_poses
    assert first.name == f"{preset}-7" and other.name == f"{preset}-8"
    assert not np.array_equal(first.cells, other.cells)


def test_config_object_and_preset_name_give_the_same_map() -> None:
    assert np.array_equal(generate_floor_plan(3, "house").cells, generate_floor_plan(3, FloorPlanConfig.preset("house")).cells)


# ---------------------------------------------------------------------- invariants per preset
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("preset", PRESETS)
def test_preset_plans_are_closed_connected_and_passable(preset: str, seed: int) -> None:
    assert_floor_plan_invariants(generate_floor_plan(seed, preset), FLOOR_PLAN_PRESETS[preset])


@pytest.mark.parametrize("preset", PRESETS)
def test_preset_walls_have_the_configured_thickness(preset: str) -> None:
    """Thinnest interior wall = wall_thickness_m; distance transform inside walls stays within half the thickest wall (x sqrt 2 at junctions)."""
    config = FLOOR_PLAN_PRESETS[preset]
    wall_cells = round(config.wall_thickness_m / config.resolution_m)
    thickest_cells = max(wall_cells, round(config.exterior_wall_thickness_m / config.resolution_m))
    for seed in range(3):
        grid = generate_floor_plan(seed, preset)
        interior = occupied_runs(grid.cells, FREE, FREE)
        assert interior.min() == wall_cells
        assert np.median(interior[interior < 3 * wall_cells]) == wall_cells  # most wall crossings are exactly one wall
        depth_cells = cv2.distanceTransform(grid.occupied_mask.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        assert depth_cells.max() <= math.sqrt(2) * thickest_cells / 2 + 1


@pytest.mark.parametrize("preset, least_rooms, mean_rooms", [("flat", 2, 3), ("house", 3, 5), ("office", 40, 50)])
def test_presets_have_many_rooms_separated_by_doors(preset: str, least_rooms: int, mean_rooms: int) -> None:
    """Shrinking the free space by more than half a door width cuts it at every door: one piece per room or corridor
    (rooms joined by a wide archway count once)."""
    config = FLOOR_PLAN_PRESETS[preset]
    counts = []
    for seed in range(6):
        grid = generate_floor_plan(seed, preset)
        counts.append(count_components(clearance_cells_map(grid.cells) > config.door_width_m / config.resolution_m / 2 + 0.5))
    assert min(counts) >= least_rooms and np.mean(counts) >= mean_rooms


def test_office_start_pose_lies_in_a_corridor_with_clearance() -> None:
    config = FLOOR_PLAN_PRESETS["office"]
    for seed in range(3):
        grid = generate_floor_plan(seed, "office")
        row, col = grid.cell_of(grid.start_poses[0].x_m, grid.start_poses[0].y_m)
        clearance_m = clearance_cells_map(grid.cells)[row, col] * grid.resolution_m
        assert config.corridor_width_m / 2 - 0.2 <= clearance_m  # at least the middle of a corridor


def test_tall_office_runs_its_corridors_along_the_long_side() -> None:
    config = FloorPlanConfig.preset("office", width_m=25.0, height_m=50.0)
    grid = generate_floor_plan(2, config)
    assert grid.shape == (500, 250)
    assert_floor_plan_invariants(grid, config)
    corridor_cells = clearance_cells_map(grid.cells) * grid.resolution_m >= config.corridor_width_m / 2 - 0.15
    rows, cols = np.nonzero(corridor_cells)
    assert np.ptp(rows) > 2 * np.ptp(cols) or np.ptp(rows) > 0.8 * grid.shape[0]


@pytest.mark.parametrize("resolution_m, shape", [(0.05, (240, 300)), (0.25, (48, 60))])
def test_other_resolutions_keep_the_geometry_in_metres(resolution_m: float, shape: tuple[int, int]) -> None:
    """Finer grids keep 0.2 m walls exact; grids coarser than a wall round it up to one cell."""
    config = FloorPlanConfig.preset("house", resolution_m=resolution_m)
    grid = generate_floor_plan(1, config)
    assert grid.shape == shape
    assert_floor_plan_invariants(grid, config)


def test_office_floor_generates_within_the_time_budget() -> None:
    """60 m x 40 m at 0.1 m in under 100 ms (median of 5; typically under 10 ms, see benchmarks/bench_floorplan.py)."""
    generate_floor_plan(0, "office")
    times_s = []
    for seed in range(5):
        start = time.perf_counter()
        generate_floor_plan(seed, "office")
        times_s.append(time.perf_counter() - start)
    assert sorted(times_s)[2] < 0.1


# ---------------------------------------------------------------------- clutter
@pytest.mark.parametrize("preset", PRESETS)
def test_clutter_adds_obstacles_inside_rooms_and_keeps_connectivity(preset: str) -> None:
    plain_config = FLOOR_PLAN_PRESETS[preset]
    cluttered_config = FloorPlanConfig.preset(preset, clutter_density=0.25)
    for seed in range(3):
        plain, cluttered = generate_floor_plan(seed, plain_config), generate_floor_plan(seed, cluttered_config)
        assert not np.array_equal(plain.cells, cluttered.cells)
        # Same layout, furniture only added on what was floor.
        assert np.array_equal(plain.cells == UNKNOWN, cluttered.cells == UNKNOWN)
        assert not (cluttered.free_mask & ~plain.free_mask).any()
        added = plain.free_mask & ~cluttered.free_mask
        assert added.sum() >= 0.03 * plain.free_mask.sum()
        assert_floor_plan_invariants(cluttered, cluttered_config)


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "field, value",
    [
        ("width_m", -5.0),
        ("height_m", 0.0),
        ("resolution_m", 0.0),
        ("resolution_m", -0.1),
        ("width_m", float("nan")),
        ("width_m", 2.0),  # too small for one room
        ("min_room_size_m", -1.0),
        ("max_room_size_m", 1.0),  # below min_room_size_m
        ("door_width_m", 0.5),  # the robot does not pass
        ("door_width_m", 3.0),  # wider than the smallest room
        ("wall_thickness_m", 0.0),
        ("resolution_m", 0.8),  # coarser than a door
        ("corridor_width_m", 0.5),
        ("clutter_density", 0.9),
        ("notch_probability", 1.5),
        ("outside_margin_m", -1.0),
        ("layout", "maze"),
    ],
)
def test_bad_config_raises_config_error_naming_field_and_value(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field) as caught:
        FloorPlanConfig.preset("house", **{field: value})
    assert repr(value) in str(caught.value)


@pytest.mark.parametrize("seed", [-1, 1.5, "3", True])
def test_bad_seed_raises_config_error(seed: object) -> None:
    with pytest.raises(ConfigError, match="seed"):
        generate_floor_plan(seed, "flat")  # type: ignore[arg-type]


def test_unknown_preset_and_unknown_field_raise_config_error() -> None:
    with pytest.raises(ConfigError, match="castle"):
        generate_floor_plan(0, "castle")
    with pytest.raises(ConfigError, match="castle"):
        FloorPlanConfig.preset("castle")
    with pytest.raises(ConfigError, match="towers"):
        FloorPlanConfig.preset("house", towers=3)


# ---------------------------------------------------------------------- realism against the real data
def test_wall_thickness_and_room_size_match_the_kth_floors(data_root: Path) -> None:
    """The office preset's walls have the KTH floors' modal thickness at 0.1 m, and a room size in the KTH range."""
    real_modes, real_room_m2 = [], []
    for floor in sorted((data_root / "kth" / "grids").iterdir())[:4]:
        if not (floor / "occ_map.npy").is_file():
            continue
        occ_full = np.load(floor / "occ_map.npy") == 0  # 20 px/m, 0 = occupied
        h, w = occ_full.shape[0] // 2 * 2, occ_full.shape[1] // 2 * 2
        occupied = occ_full[:h, :w].reshape(h // 2, 2, w // 2, 2).any(axis=(1, 3))  # 0.1 m, occupancy wins
        cells = np.where(occupied, OCCUPIED, FREE).astype(np.uint8)
        runs = occupied_runs(cells, FREE, FREE)
        real_modes.append(int(np.bincount(runs[runs < 10]).argmax()))
        rooms = np.load(floor / "valid_space.npy")
        real_room_m2.append((rooms > 0).sum() * 0.05**2 / len(np.unique(rooms[rooms > 0])))
    assert len(real_modes) == 4

    config = FLOOR_PLAN_PRESETS["office"]
    for seed in range(3):
        grid = generate_floor_plan(seed, config)
        runs = occupied_runs(grid.cells, FREE, FREE)
        assert int(np.bincount(runs[runs < 10]).argmax()) in real_modes
        cut_at_doors = clearance_cells_map(grid.cells) > config.door_width_m / config.resolution_m / 2 + 0.5
        room_m2 = grid.coverage_area_m2 / count_components(cut_at_doors)
        assert 0.5 * min(real_room_m2) <= room_m2 <= 1.5 * max(real_room_m2)


# ---------------------------------------------------------------------- property test
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    preset=st.sampled_from(PRESETS),
    width_m=st.floats(6.0, 45.0),
    height_m=st.floats(6.0, 30.0),
    resolution_m=st.sampled_from([0.05, 0.1, 0.15, 0.25]),
    clutter_density=st.sampled_from([0.0, 0.15, 0.3]),
    layout=st.sampled_from(["corridors", "rooms", "mixed"]),
)
def test_invariants_hold_for_random_seeds_and_sizes(seed, preset, width_m, height_m, resolution_m, clutter_density, layout) -> None:
    if resolution_m == 0.05 and width_m * height_m > 600:
        width_m, height_m = width_m / 2 + 3, height_m / 2 + 3  # keep the test fast
    config = FloorPlanConfig.preset(preset, width_m=width_m, height_m=height_m, resolution_m=resolution_m,
                                    clutter_density=clutter_density, layout=layout)
    grid = generate_floor_plan(seed, config)
    assert_floor_plan_invariants(grid, config)
    assert math.isclose(grid.resolution_m, resolution_m)
