"""Doorways the robot fits through are passable: the exact clearance model, the KTH halving that keeps openings, real floors.

The regression: on 50010536_PLAN3 MapEx's occupancy-wins halving shut a 0.45-0.55 m door,
and the env's start for reset seed 2 reached 1 % of the coverage region.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from test_robot import disk_clearance_m, trace_pieces

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose
from senseexpo_gym.loaders import list_collection, load_collection_map
from senseexpo_gym.loaders.kth_grid import halve_keeping_openings, load_kth_grid
from senseexpo_gym.robot import InflatedCostMap, Navigator, NavigatorConfig, RobotBody, RobotConfig, plan_path
from senseexpo_gym.robot.costmap import CONTACT_MARGIN_M
from senseexpo_gym.core.reachability import disk_footprint
from senseexpo_gym.robot.floor_reach import env_start_poses, known_belief, reach_from

RADIUS_M = 0.2
REACH_TARGET = 0.97  # achieved: 0.977 (50052754) at worst, from every env start


def new_weights(grid: OccupancyGrid, radius_m: float = RADIUS_M) -> np.ndarray:
    costmap = InflatedCostMap(grid.shape, grid.resolution_m, radius_m)
    costmap.full_update(known_belief(grid))
    return costmap.weights


# ---------------------------------------------------------------------- hand-built doorways
def doorway(width_cells: int, wall_cells: int = 3, offset_cells: int = 0, resolution_m: float = 0.1) -> OccupancyGrid:
    """Two 3 m x 2 m rooms, one above the other, joined by a doorway of ``width_cells`` in a wall ``wall_cells`` thick."""
    height, width = 2 * 20 + wall_cells + 2, 32
    cells = np.full((height, width), FREE, np.uint8)
    cells[[0, -1], :] = OCCUPIED
    cells[:, [0, -1]] = OCCUPIED
    wall = slice(21, 21 + wall_cells)
    cells[wall, :] = OCCUPIED
    left = 13 + offset_cells
    cells[wall, left : left + width_cells] = FREE
    return OccupancyGrid(cells, resolution_m, name=f"door{width_cells}")


@pytest.mark.parametrize("radius_cells", [2, 3])
@pytest.mark.parametrize("offset_cells", [0, 1])
def test_a_disk_passes_a_doorway_of_2r_plus_one_cell_and_not_one_of_2r(radius_cells, offset_cells):
    radius_m = radius_cells * 0.1
    start_rc, goal_rc = (8, 15), (37, 16)
    for width_cells, passable in ((2 * radius_cells + 1, True), (2 * radius_cells, False), (2 * radius_cells + 2, True)):
        grid = doorway(width_cells, offset_cells=offset_cells)
        weights = new_weights(grid, radius_m)
        path = plan_path(weights, start_rc, goal_rc)
        assert (path is not None) == passable, (radius_cells, width_cells)
        if not passable:
            continue
        # the body (pymunk, exact disk) drives through it on the navigator's plan
        body = RobotBody(grid, RobotConfig(radius_m=radius_m, step_length_m=0.3))
        costmap = InflatedCostMap(grid.shape, grid.resolution_m, radius_m)
        navigator = Navigator(body, costmap, NavigatorConfig())
        navigator.reset(grid.cell_to_world(start_rc[0] + 0.5, start_rc[1] + 0.5), known_belief(grid))
        goal = grid.cell_to_world(goal_rc[0] + 0.5, goal_rc[1] + 0.5)
        navigator.set_goal(goal)
        traces = []
        original = body.move_toward

        def recording(target, distance, _move=original):
            move = _move(target, distance)
            traces.append(move.trace_xy_m)
            return move

        body.move_toward = recording
        for _ in range(60):
            result = navigator.step(known_belief(grid), None)
            assert not result.collided and not result.goal_unreachable
            if result.goal_reached:
                break
        assert result.goal_reached, (radius_cells, width_cells)
        a, b = trace_pieces(traces)
        clearance = disk_clearance_m(grid, a, b)
        assert clearance.min() >= radius_m
        assert clearance.min() < radius_m + 0.1  # it went through the doorway, within a cell of a jamb


def test_clearance_is_the_exact_centre_to_square_distance_and_inflation_is_exactly_the_radius():
    rng = np.random.default_rng(3)
    for radius_m in (0.2, 0.25, 0.33):
        cells = np.where(rng.random((40, 50)) < 0.04, OCCUPIED, FREE).astype(np.uint8)
        cells[rng.random(cells.shape) < 0.05] = UNKNOWN
        grid = OccupancyGrid(cells, 0.1)
        costmap = InflatedCostMap(grid.shape, grid.resolution_m, radius_m)
        costmap.full_update(cells)
        rows, cols = np.mgrid[0 : grid.shape[0], 0 : grid.shape[1]]
        blocked_r, blocked_c = np.nonzero(np.pad(cells == OCCUPIED, 1, constant_values=True))
        dr = np.maximum(np.abs(rows.ravel()[:, None] - (blocked_r - 1)[None, :]) - 0.5, 0)
        dc = np.maximum(np.abs(cols.ravel()[:, None] - (blocked_c - 1)[None, :]) - 0.5, 0)
        exact = np.sqrt(dr**2 + dc**2).min(axis=1).reshape(grid.shape)
        assert np.allclose(costmap.clearance_cells, np.minimum(exact, costmap.clearance_cap_cells), atol=1e-5)
        radius_cells = radius_m / 0.1
        passable = np.isfinite(costmap.weights)
        assert np.all(exact[passable] >= radius_cells + CONTACT_MARGIN_M / 0.1 - 1e-5)
        # nothing more is taken away: every impassable cell centre is within the radius (plus the margin) of an obstacle
        assert np.all(exact[~passable] < radius_cells + CONTACT_MARGIN_M / 0.1 + 1e-5)
        # the former model (centre to obstacle centre, radius + half a diagonal) shut cells this one opens at 0.25 m
        if radius_m == 0.25:
            centre_distance = cv2.distanceTransform(
                np.pad((cells != OCCUPIED).astype(np.uint8), 1), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
            )[1:-1, 1:-1]
            old_passable = centre_distance >= radius_cells + math.sqrt(2) / 2
            assert np.all(passable | ~old_passable) and (passable & ~old_passable).sum() > 20


def test_disk_footprint_is_the_exact_overlap_of_a_disk_and_cell_squares():
    footprint = disk_footprint(2.0)
    assert footprint.shape == (7, 7)
    assert footprint[3].tolist() == [0, 1, 1, 1, 1, 1, 0]  # 2 cells away: the square's near edge is 1.5 from the centre
    assert footprint[1].tolist() == [0, 0, 1, 1, 1, 0, 0]  # (2, 1): sqrt(1.5**2 + 0.5**2) < 2; (2, 2): 2.12 > 2
    assert footprint[0].sum() == 0


# ---------------------------------------------------------------------- the KTH halving that keeps openings
def test_halving_reopens_a_jagged_doorway_but_no_diagonal_wall_nor_lone_pixel():
    cells = np.full((24, 40), FREE, np.uint8)
    cells[8:14, :] = OCCUPIED  # a 6-pixel wall ...
    cells[8:14, 12:22] = FREE  # ... with a door 9-10 pixels wide: its left jamb is jagged by a pixel
    cells[8:14:2, 12] = OCCUPIED
    cells[11, 21] = OCCUPIED  # and a one-pixel bump on the right jamb
    halved = halve_keeping_openings(cells)
    assert (halved[4:7, 6:11] == FREE).all() and (halved[4:7] == FREE).sum(axis=1).max() == 5
    mapex = cells.reshape(12, 2, 20, 2).max(axis=(1, 3))  # occupancy-wins: 4 cells, too narrow for the 0.2 m disk
    assert (mapex[4:7] == FREE).sum(axis=1).max() == 4
    # a one-pixel diagonal wall stays closed (every 2 x 2 block holds one of its pixels), and so does a lone pixel
    diagonal = np.full((20, 20), FREE, np.uint8)
    index = np.arange(19)
    diagonal[index, index + 1] = OCCUPIED
    diagonal[16, 3] = OCCUPIED
    halved = halve_keeping_openings(diagonal)
    count, labels = cv2.connectedComponents((halved == FREE).astype(np.uint8), connectivity=4)
    assert count - 1 == 2 and halved[8, 1] == OCCUPIED


def test_halved_kth_floors_never_open_a_wall_and_move_wall_faces_at_most_one_pixel(data_root):
    for floor in list_collection("kth", data_root):
        kept = load_kth_grid(floor, 0.1)
        mapex = load_kth_grid(floor, 0.1, downsample="occupancy-wins")
        native = load_kth_grid(floor, 0.05)
        assert not np.any((kept.cells == OCCUPIED) & (mapex.cells != OCCUPIED)), floor.name
        freed = (mapex.cells == OCCUPIED) & (kept.cells == FREE)
        assert 0 < freed.sum() < 0.04 * mapex.occupied_mask.sum(), floor.name  # about 2 %
        # every freed cell holds exactly one wall pixel, next to a cell that stays occupied
        blocks = (native.cells == OCCUPIED).reshape(kept.shape[0], 2, kept.shape[1], 2).sum(axis=(1, 3))
        assert np.all(blocks[freed] == 1), floor.name
        next_to_wall = cv2.dilate((kept.cells == OCCUPIED).astype(np.uint8), np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8))
        assert np.all(next_to_wall[freed] == 1), floor.name
        # connectivity: each 4-connected open region at 0.1 m holds pixels of one open region at 0.05 m
        _, fine = cv2.connectedComponents((native.cells != OCCUPIED).astype(np.uint8), connectivity=4)
        _, coarse = cv2.connectedComponents((kept.cells != OCCUPIED).astype(np.uint8), connectivity=4)
        up = np.repeat(np.repeat(coarse, 2, axis=0), 2, axis=1)
        inside = (up > 0) & (fine > 0)
        pairs = np.unique(np.stack([up[inside], fine[inside]], axis=1), axis=0)
        assert len(pairs) == len(np.unique(pairs[:, 0])), floor.name


# ---------------------------------------------------------------------- real floors from their starts
@pytest.fixture(scope="module")
def kth_floors(data_root):
    paths = list_collection("kth", data_root)
    return [(load_collection_map("kth", p, data_root, 0.1), load_collection_map("kth", p, data_root, 0.05)) for p in paths]


def test_every_kth_floor_is_reachable_from_the_env_starts(kth_floors):
    shut_in = []
    checked = 0
    for index, (grid, native) in enumerate(kth_floors):
        weights, native_weights = new_weights(grid), new_weights(native)
        for start in env_start_poses(grid, index, len(kth_floors)):
            reach = reach_from(grid, weights, start, RADIUS_M)
            physical = reach_from(native, native_weights, start, RADIUS_M)  # the same model on the 0.05 m raster
            checked += 1
            assert reach.body >= min(REACH_TARGET, physical.body - 0.01), (grid.name, start, reach, physical)
            assert reach.centre > 0.76 or physical.body < 0.5, (grid.name, start, reach)
            if reach.body < REACH_TARGET:
                shut_in.append((grid.name, physical.body))
    assert checked == 4 * len(kth_floors)
    assert not shut_in, shut_in  # random starts are drawn in the region the disk can drive through


def test_a_random_start_sealed_in_a_closet_is_redrawn_and_every_other_start_stays(kth_floors):
    """Reset seed 32 on 50052754 used to draw a start in a room only 0.1-0.2 m seams join to the floor (1.9 % reachable).

    Starts whose first draw is in the drivable region do not move: the benchmark's random starts
    (seeds 0-3 on every floor without published starts) are the ones its results were measured from.
    """
    from gymnasium.utils import seeding

    from senseexpo_gym.core.reachability import largest_drivable_region
    from senseexpo_gym.loaders.starts import random_free_pose

    names = [grid.name for grid, _ in kth_floors]
    grid, _ = kth_floors[names.index("50052754")]
    old = random_free_pose(grid, seeding.np_random(32)[0], clearance_m=0.4)
    new = random_free_pose(grid, seeding.np_random(32)[0], clearance_m=0.4, robot_radius_m=RADIUS_M)
    assert reach_from(grid, new_weights(grid), old, RADIUS_M).body < 0.05  # the closet
    assert reach_from(grid, new_weights(grid), new, RADIUS_M).body >= REACH_TARGET
    region = largest_drivable_region(grid.cells, RADIUS_M / grid.resolution_m)
    assert region[grid.cell_of(new.x_m, new.y_m)] and not region[grid.cell_of(old.x_m, old.y_m)]
    moved = 0
    for floor, _ in kth_floors:
        if floor.start_poses:
            continue
        for seed in range(4):
            before = random_free_pose(floor, seeding.np_random(seed)[0], clearance_m=0.4)
            after = random_free_pose(floor, seeding.np_random(seed)[0], clearance_m=0.4, robot_radius_m=RADIUS_M)
            moved += before != after
    assert moved == 0


def test_the_plan3_start_behind_the_narrow_door_now_reaches_the_floor_and_drives_out(kth_floors, data_root):
    names = [grid.name for grid, _ in kth_floors]
    grid, native = kth_floors[names.index("50010536_PLAN3")]
    start = Pose(86.85, 3.05, 0.0)  # the env's start for reset seed 2 on the occupancy-wins grid
    mapex = load_collection_map("kth", list_collection("kth", data_root)[names.index(grid.name)], data_root, 0.1, downsample="occupancy-wins")
    assert env_start_poses(mapex, names.index(grid.name), len(names), radius_m=None)[0][:2] == pytest.approx(start[:2])
    assert reach_from(grid, new_weights(grid), start, RADIUS_M).body >= REACH_TARGET
    body = RobotBody(grid, RobotConfig(radius_m=RADIUS_M, step_length_m=0.3))
    navigator = Navigator(body, InflatedCostMap(grid.shape, grid.resolution_m, RADIUS_M), NavigatorConfig())
    belief = known_belief(grid)
    navigator.reset(start, belief)
    traces = []
    original = body.move_toward

    def recording(target, distance):
        move = original(target, distance)
        traces.append(move.trace_xy_m)
        return move

    body.move_toward = recording
    navigator.set_goal((63.65, 2.15))  # the start of reset seed 13, in the main part of the floor
    for _ in range(300):
        result = navigator.step(belief, None)
        if result.goal_reached or result.goal_unreachable:
            break
    assert result.goal_reached and not result.collided
    a, b = trace_pieces(traces)
    assert disk_clearance_m(grid, a, b).min() >= RADIUS_M
    # against the 0.05 m raster the disk never comes within the radius less one pixel of a wall
    assert disk_clearance_m(native, a, b).min() >= RADIUS_M - 0.05 - 1e-9
