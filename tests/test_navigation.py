"""Cost map, A* planning and the per-step navigator on real KTH floors."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from test_robot import disk_clearance_m, free_cells_with_clearance, load_floor, trace_pieces

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from senseexpo_gym.errors import ActionError, ConfigError, MapContentError
from senseexpo_gym.robot import (
    InflatedCostMap,
    Navigator,
    NavigatorConfig,
    RobotBody,
    RobotConfig,
    nearest_passable_cell,
    plan_path,
    smooth_path,
)
from senseexpo_gym.robot.costmap import CONTACT_MARGIN_M
from senseexpo_gym.robot.path_planner import path_length_cells

FLOORS = ("50052748", "50010535_PLAN1", "50015847")
RADIUS_M = 0.2
STEP_M = 0.3


@pytest.fixture(scope="module")
def floors(data_root):
    return {floor_id: load_floor(data_root, floor_id) for floor_id in FLOORS}


def known_belief(grid: OccupancyGrid) -> np.ndarray:
    """The belief 'everything observed': free cells free, everything the body cannot enter occupied."""
    return np.where(grid.cells == FREE, FREE, OCCUPIED).astype(np.uint8)


def make_costmap(grid: OccupancyGrid, belief: np.ndarray, **options) -> InflatedCostMap:
    costmap = InflatedCostMap(grid.shape, grid.resolution_m, RADIUS_M, **options)
    costmap.full_update(belief)
    return costmap


def passable_components(costmap: InflatedCostMap) -> np.ndarray:
    """8-connected labels of the passable cells (A* moves in 8 directions); 0 = impassable."""
    return cv2.connectedComponents(np.isfinite(costmap.weights).astype(np.uint8), connectivity=8)[1]


class MoveRecorder:
    """Wraps a body's move_toward to keep every trace (test instrumentation only)."""

    def __init__(self, body: RobotBody) -> None:
        self.traces: list[np.ndarray] = []
        self.distances: list[float] = []
        self._move = body.move_toward
        body.move_toward = self  # type: ignore[method-assign]

    def __call__(self, target_xy_m, max_distance_m):
        move = self._move(target_xy_m, max_distance_m)
        self.traces.append(move.trace_xy_m)
        self.distances.append(move.distance_m)
        return move


def centre_of(grid: OccupancyGrid, cell) -> tuple[float, float]:
    return grid.cell_to_world(cell[0] + 0.5, cell[1] + 0.5)


# ---------------------------------------------------------------------- cost map
@pytest.mark.parametrize("soft_cost", [0.0, 1.5])
def test_incremental_updates_equal_a_full_recompute_exactly(floors, soft_cost):
    grid = floors["50015847"]
    truth = grid.cells
    height, width = grid.shape
    incremental = InflatedCostMap(grid.shape, grid.resolution_m, RADIUS_M, soft_cost=soft_cost)
    reference = InflatedCostMap(grid.shape, grid.resolution_m, RADIUS_M, soft_cost=soft_cost)
    belief = np.full(grid.shape, UNKNOWN, dtype=np.uint8)
    incremental.full_update(belief)
    rng = np.random.default_rng(11)
    for index in range(400):
        r0, c0 = rng.integers(-20, height), rng.integers(-20, width)
        r1, c1 = r0 + rng.integers(0, 90), c0 + rng.integers(0, 90)  # some windows are empty or partly off the map
        rows, cols = slice(max(r0, 0), max(r1, 0)), slice(max(c0, 0), max(c1, 0))
        if rng.random() < 0.7:
            belief[rows, cols] = truth[rows, cols]  # the sensor reveals the truth
        else:
            belief[rows, cols] = rng.choice([FREE, UNKNOWN, OCCUPIED], size=belief[rows, cols].shape, p=[0.6, 0.2, 0.2])
        incremental.update(belief, (r0, r1, c0, c1))
        if index % 100 == 99:
            reference.full_update(belief)
            assert np.array_equal(incremental.weights, reference.weights)
            assert np.array_equal(incremental.clearance_cells, reference.clearance_cells)
    assert np.isinf(reference.weights).mean() > 0.05 and np.isfinite(reference.weights).mean() > 0.3


@pytest.mark.parametrize("radius_m", [RADIUS_M, 0.25, 0.33])
def test_inflation_keeps_the_robot_disk_off_every_observed_obstacle(floors, radius_m):
    grid = floors["50052748"]
    belief = known_belief(grid)
    costmap = InflatedCostMap(grid.shape, grid.resolution_m, radius_m, unknown_cost=2.5)
    costmap.full_update(belief)
    assert costmap.weights.dtype == np.float32
    assert np.array_equal(np.isinf(costmap.weights), costmap.clearance_cells < costmap.inflation_cells)
    assert np.all(np.isinf(costmap.weights[belief == OCCUPIED]))
    # every passable cell centre: the robot's disk overlaps no observed obstacle cell (exact geometry)
    rows, cols = np.nonzero(np.isfinite(costmap.weights) & (costmap.clearance_cells < costmap.inflation_cells + 2))
    centres = np.stack(grid.cell_to_world(rows + 0.5, cols + 0.5), axis=1)
    belief_grid = OccupancyGrid(belief, grid.resolution_m, grid.origin_m)
    assert disk_clearance_m(belief_grid, centres, centres).min() >= radius_m
    # ... and the inflation is exactly the radius: an impassable free cell's disk comes within the contact margin of a wall
    rows, cols = np.nonzero(np.isinf(costmap.weights) & (belief == FREE))
    centres = np.stack(grid.cell_to_world(rows + 0.5, cols + 0.5), axis=1)
    assert disk_clearance_m(belief_grid, centres, centres).max() < radius_m + CONTACT_MARGIN_M + 1e-9
    # doorways stay open for MapEx's 0.2 m robot (a 0.25 m one already gets shut out of many rooms at 0.1 m cells)
    if radius_m == RADIUS_M:
        labels = passable_components(costmap)
        sizes = np.bincount(labels[grid.coverage])
        assert sizes[1:].max() > 0.75 * grid.coverage.sum()
    # unknown cells are traversable at 1 + unknown_cost
    unknown_belief = belief.copy()
    unknown_belief[np.isfinite(costmap.weights)] = UNKNOWN
    costmap.full_update(unknown_belief)
    passable = np.isfinite(costmap.weights)
    assert passable.any() and np.all(costmap.weights[passable] == np.float32(3.5))


def test_the_map_border_counts_as_an_observed_obstacle(floors):
    """A crop of a real floor whose border cuts through free space: the border rows and columns are inflated."""
    grid = floors["50015847"]
    rows, cols = np.nonzero(grid.cells == FREE)
    r, c = rows[len(rows) // 2], cols[len(rows) // 2]
    belief = known_belief(grid)[r - 40 : r + 40, c - 40 : c + 40]
    costmap = InflatedCostMap(belief.shape, grid.resolution_m, RADIUS_M)
    costmap.full_update(belief)
    within = int(math.ceil(costmap.inflation_cells)) - 1  # border cells whose centre is closer than the inflation
    border = np.zeros(belief.shape, dtype=bool)
    border[:within], border[-within:], border[:, :within], border[:, -within:] = True, True, True, True
    assert np.isinf(costmap.weights[border]).all()
    assert np.isfinite(costmap.weights[~border]).any()
    # the incremental update near the border agrees
    incremental = InflatedCostMap(belief.shape, grid.resolution_m, RADIUS_M)
    incremental.full_update(np.full(belief.shape, OCCUPIED, dtype=np.uint8))
    for r0 in range(0, 80, 10):
        incremental.update(belief, (r0, r0 + 10, 0, 80))
    assert np.array_equal(incremental.weights, costmap.weights)


def test_soft_cost_rises_toward_the_inflated_zone(floors):
    grid = floors["50052748"]
    costmap = make_costmap(grid, known_belief(grid), soft_cost=2.0, soft_range_m=0.3)
    passable = np.isfinite(costmap.weights)
    extra = costmap.weights[passable] - 1.0
    clearance = costmap.clearance_cells[passable]
    assert extra.max() <= 2.0 and extra.min() < 1e-6
    assert np.all(extra[clearance >= costmap.inflation_cells + 3.0] < 1e-6)
    near = clearance < costmap.inflation_cells + 1.0
    assert near.any() and np.all(extra[near] > 2.0 * (1 - 1.0 / 3.0) - 1e-5)


@pytest.mark.parametrize(
    "options, field",
    [
        ({"resolution_m": 0.0}, "resolution_m"),
        ({"robot_radius_m": -0.2}, "robot_radius_m"),
        ({"robot_radius_m": math.nan}, "robot_radius_m"),
        ({"unknown_cost": -1.0}, "unknown_cost"),
        ({"soft_cost": math.inf}, "soft_cost"),
        ({"soft_cost": 1.0, "soft_range_m": 0.0}, "soft_range_m"),
        ({"shape": (0, 10)}, "shape"),
        ({"shape": "big"}, "shape"),
    ],
)
def test_bad_costmap_config_raises_config_error(options, field):
    arguments = {"shape": (10, 10), "resolution_m": 0.1, "robot_radius_m": 0.2} | options
    with pytest.raises(ConfigError, match=field):
        InflatedCostMap(**arguments)


def test_bad_belief_or_window_raises_map_content_error():
    costmap = InflatedCostMap((10, 10), 0.1, 0.2)
    with pytest.raises(MapContentError, match="uint8"):
        costmap.full_update(np.zeros((10, 10), dtype=np.int64))
    with pytest.raises(MapContentError, match="shape"):
        costmap.update(np.zeros((10, 11), dtype=np.uint8), (0, 1, 0, 1))
    with pytest.raises(MapContentError, match="window"):
        costmap.update(np.zeros((10, 10), dtype=np.uint8), (0, 1))


# ---------------------------------------------------------------------- A* and smoothing
def test_paths_are_8_connected_passable_and_smoothing_keeps_the_disk_clear(floors):
    grid = floors["50015847"]
    belief = known_belief(grid)
    costmap = make_costmap(grid, belief)
    labels = passable_components(costmap)
    main = np.argmax(np.bincount(labels.ravel())[1:]) + 1
    cells = np.argwhere(labels == main)
    rng = np.random.default_rng(5)
    belief_grid = OccupancyGrid(belief, grid.resolution_m, grid.origin_m)
    starts, ends = [], []
    for _ in range(12):
        start, goal = (tuple(cells[i]) for i in rng.integers(len(cells), size=2))
        path = plan_path(costmap.weights, start, goal)
        assert path is not None and path.shape[1] == 2
        assert tuple(path[0]) == start and tuple(path[-1]) == goal
        steps = np.abs(np.diff(path, axis=0))
        assert steps.max() == 1 and np.all(steps.sum(axis=1) >= 1)
        assert np.all(np.isfinite(costmap.weights[path[:, 0], path[:, 1]]))
        kept = smooth_path(path, costmap.weights, costmap.clearance_cells, costmap.shortcut_clearance_cells)
        assert kept[0] == 0 and kept[-1] == len(path) - 1 and np.all(np.diff(kept) > 0)
        assert path_length_cells(path[kept]) <= path_length_cells(path) + 1e-9
        centres = np.stack(grid.cell_to_world(path[kept, 0] + 0.5, path[kept, 1] + 0.5), axis=1)
        starts.append(centres[:-1])
        ends.append(centres[1:])
    a, b = trace_pieces([np.vstack([s, e[-1:]]) for s, e in zip(starts, ends)])
    assert disk_clearance_m(belief_grid, a, b).min() >= RADIUS_M


def test_unreachable_goals_give_none_and_goals_in_walls_snap_to_the_nearest_passable_cell(floors):
    grid = floors["50010535_PLAN1"]
    costmap = make_costmap(grid, known_belief(grid))
    labels = passable_components(costmap)
    counts = np.bincount(labels.ravel())
    counts[0] = 0
    main, other = np.argsort(counts)[::-1][:2]
    start = tuple(np.argwhere(labels == main)[0])
    assert plan_path(costmap.weights, start, tuple(np.argwhere(labels == other)[0])) is None
    # goals on impassable cells next to the main component: the path ends on the nearest passable cell
    impassable = np.argwhere(np.isinf(costmap.weights))
    rng = np.random.default_rng(2)
    snapped = 0
    for goal in impassable[rng.permutation(len(impassable))[:300]]:
        nearest = nearest_passable_cell(costmap.weights, tuple(goal), 5)
        if nearest is None or labels[nearest] != main:
            continue
        rows, cols = np.nonzero(np.isfinite(costmap.weights))
        best = ((rows - goal[0]) ** 2 + (cols - goal[1]) ** 2).min()
        assert (nearest[0] - goal[0]) ** 2 + (nearest[1] - goal[1]) ** 2 == best
        path = plan_path(costmap.weights, start, tuple(goal), goal_snap_radius_cells=5)
        assert path is not None and tuple(path[-1]) == nearest
        snapped += 1
        if snapped == 5:
            break
    assert snapped == 5
    # a goal with no passable cell within the snap radius (in the middle of a big observed obstacle)
    weights = costmap.weights.copy()
    r, c = np.argwhere(labels == main)[len(np.argwhere(labels == main)) // 2]
    weights[r - 15 : r + 16, c - 15 : c + 16] = np.inf
    assert nearest_passable_cell(weights, (r, c), 5) is None
    assert plan_path(weights, start, (r, c), goal_snap_radius_cells=5) is None
    assert plan_path(weights, start, (r, c), goal_snap_radius_cells=20) is not None


def test_a_start_in_the_inflated_zone_escapes_only_through_escape_cells(floors):
    grid = floors["50010535_PLAN1"]
    costmap = make_costmap(grid, known_belief(grid))
    labels = passable_components(costmap)
    main = np.argmax(np.bincount(labels.ravel())[1:]) + 1
    escape = costmap.escape_mask()
    inflated_start = np.argwhere(escape & (cv2.dilate((labels == main).astype(np.uint8), np.ones((3, 3))) > 0))[0]
    goal = tuple(np.argwhere(labels == main)[-1])
    assert plan_path(costmap.weights, tuple(inflated_start), goal) is None
    path = plan_path(costmap.weights, tuple(inflated_start), goal, escape_mask=escape)
    assert path is not None and tuple(path[-1]) == goal
    blocked_on_path = np.isinf(costmap.weights[path[:, 0], path[:, 1]])
    assert blocked_on_path[0] and np.all(escape[path[blocked_on_path, 0], path[blocked_on_path, 1]])
    assert not blocked_on_path[np.argmin(blocked_on_path):].any()  # once out of the inflated zone it stays out


def test_bad_planner_inputs_raise_library_errors():
    weights = np.ones((5, 5), dtype=np.float32)
    with pytest.raises(ActionError, match="start_rc"):
        plan_path(weights, (5, 0), (0, 0))
    with pytest.raises(ActionError, match="goal_rc"):
        plan_path(weights, (0, 0), "far")
    with pytest.raises(MapContentError, match="float32"):
        plan_path(weights.astype(float), (0, 0), (1, 1))
    with pytest.raises(MapContentError, match=">= 1"):
        plan_path(weights * 0.5, (0, 0), (1, 1))


# ---------------------------------------------------------------------- the navigator
def make_navigator(grid: OccupancyGrid, **config) -> Navigator:
    body = RobotBody(grid, RobotConfig(radius_m=RADIUS_M, step_length_m=STEP_M))
    costmap = InflatedCostMap(grid.shape, grid.resolution_m, RADIUS_M)
    return Navigator(body, costmap, NavigatorConfig(**config))


def test_ten_thousand_random_goal_steps_stay_clear_reach_what_is_reachable_and_replan_only_per_goal(floors):
    total_steps = total_unreachable = 0
    for floor_id, steps_here in zip(FLOORS, (3000, 3500, 3500)):
        grid = floors[floor_id]
        navigator = make_navigator(grid)
        belief = known_belief(grid)
        starts = free_cells_with_clearance(grid, 0.5)
        navigator.reset(tuple(starts[0]), belief)
        recorder = MoveRecorder(navigator.body)
        costmap = navigator.costmap
        labels = passable_components(costmap)
        passable = np.argwhere(labels > 0)
        rng = np.random.default_rng(int(floor_id[:8]))
        goals = reached = unreachable = 0
        steps = 0
        previous_goal_cell = None
        while steps < steps_here:
            robot_cell = grid.cell_of(*navigator.body.pose[:2])
            goal_cell = tuple(passable[rng.integers(len(passable))])
            if goal_cell == previous_goal_cell:
                continue
            previous_goal_cell = goal_cell
            goal_xy = np.array(centre_of(grid, goal_cell)) + rng.uniform(-0.04, 0.04, size=2)
            expect_reachable = labels[goal_cell] == labels[robot_cell]
            if expect_reachable:
                reference = plan_path(costmap.weights, robot_cell, goal_cell)
                step_budget = int(path_length_cells(reference) * grid.resolution_m / STEP_M) + 3
            else:
                step_budget = 1
            navigator.set_goal(goal_xy)
            goals += 1
            for taken in range(1, step_budget + 1):
                moves_before = len(recorder.distances)
                result = navigator.step(belief, None)
                steps += 1
                assert result.distance_m <= STEP_M + 1e-9
                assert result.distance_m == pytest.approx(sum(recorder.distances[moves_before:]), abs=1e-9)
                assert not result.collided and not result.blocked
                assert result.replanned == (taken == 1)
                if result.goal_reached or result.goal_unreachable:
                    break
                assert result.remaining_path_xy_m[0] == pytest.approx(result.pose[:2])
            if expect_reachable:
                assert result.goal_reached, f"{floor_id}: goal {goal_cell} not reached in {step_budget} steps"
                assert math.dist(result.pose[:2], goal_xy) <= navigator.config.goal_tolerance_m
                reached += 1
            else:
                assert result.goal_unreachable and result.distance_m == 0.0
                again = navigator.step(belief, None)  # unreachable is reported again without a new search
                assert again.goal_unreachable and not again.replanned
                unreachable += 1
        assert navigator.replan_count == goals  # one A* search per goal, none while nothing changed
        assert reached > 10
        a, b = trace_pieces(recorder.traces)
        assert disk_clearance_m(grid, a, b).min() >= RADIUS_M
        total_steps += steps
        total_unreachable += unreachable
    assert total_steps >= 10_000
    assert total_unreachable >= 3  # goals in rooms the inflated map does not connect were tried too


def navigator_with_far_goal(grid: OccupancyGrid, every: int) -> tuple[Navigator, np.ndarray, np.ndarray]:
    """A navigator reset on a clear start of a fully known ``grid``, and the farthest point (of every ``every``-th clear
    point) the robot can reach from there."""
    navigator = make_navigator(grid)
    belief = known_belief(grid)
    starts = free_cells_with_clearance(grid, 0.5)
    navigator.reset(tuple(starts[0]), belief)
    labels = passable_components(navigator.costmap)
    start_label = labels[grid.cell_of(*starts[0])]
    far = max((c for c in starts[::every] if labels[grid.cell_of(*c)] == start_label), key=lambda c: math.dist(c, starts[0]))
    return navigator, belief, far


def test_the_same_goal_sent_every_step_keeps_the_path(floors):
    grid = floors["50052748"]
    navigator, belief, far = navigator_with_far_goal(grid, every=50)
    for _ in range(400):
        navigator.set_goal(far)
        result = navigator.step(belief, None)
        if result.goal_reached:
            break
    assert result.goal_reached and navigator.replan_count == 1
    # a goal moved inside the same cell: no new search, the robot drives onto the new point
    moved = far + np.array([0.03, -0.02])
    navigator.set_goal(moved)
    result = navigator.step(belief, None)
    assert navigator.replan_count == 1 and math.dist(result.pose[:2], moved) <= 0.1


def test_replans_only_when_a_belief_change_blocks_the_remaining_path(floors):
    grid = floors["50015847"]
    navigator, belief, far = navigator_with_far_goal(grid, every=20)
    navigator.set_goal(far)
    first = navigator.step(belief, None)
    assert first.replanned and navigator.replan_count == 1
    path = first.remaining_path_xy_m
    # 1. a change far from the path: no replan
    path_cells = np.array([grid.cell_of(x, y) for x, y in path])
    off = np.argwhere(passable_components(navigator.costmap) > 0)[::97]
    distance = np.min(np.abs(off[:, None, :] - path_cells[None, ::5, :]).max(axis=2), axis=1)
    r, c = off[np.argmax(distance)]
    belief[r, c] = OCCUPIED
    assert not navigator.step(belief, (r, r + 1, c, c + 1)).replanned
    # 2. a change on the path that keeps it passable (a path cell becomes unknown): no replan
    ahead = grid.cell_of(*path[len(path) // 2])
    belief[ahead] = UNKNOWN
    assert not navigator.step(belief, (ahead[0], ahead[0] + 1, ahead[1], ahead[1] + 1)).replanned
    belief[ahead] = FREE
    navigator.step(belief, (ahead[0], ahead[0] + 1, ahead[1], ahead[1] + 1))
    assert navigator.replan_count == 1
    # 3. an obstacle appears on the remaining path: replan at once, and the new path avoids it
    point = path[-2] if len(path) > 3 else path[-1]
    r, c = grid.cell_of(*point)
    window = (r - 1, r + 2, c - 1, c + 2)
    belief[r - 1 : r + 2, c - 1 : c + 2] = OCCUPIED
    result = navigator.step(belief, window)
    assert result.replanned and navigator.replan_count == 2
    if not result.goal_unreachable:
        new_cells = np.array([grid.cell_of(x, y) for x, y in result.remaining_path_xy_m])
        assert np.isfinite(navigator.costmap.weights[new_cells[1:, 0], new_cells[1:, 1]]).all()


def test_an_unseen_wall_blocks_the_robot_which_replans_then_gives_up(floors):
    grid = floors["50010535_PLAN1"]
    starts = free_cells_with_clearance(grid, 0.5)
    belief = known_belief(grid)
    probe = make_navigator(grid)
    probe.reset(tuple(starts[0]), belief)
    labels = passable_components(probe.costmap)
    start_label = labels[grid.cell_of(*starts[0])]
    goal = max((c for c in starts[::20] if labels[grid.cell_of(*c)] == start_label), key=lambda c: math.dist(c, starts[0]))
    probe.set_goal(goal)
    path = probe.step(belief, None).remaining_path_xy_m
    # the truth gets a block across the path that the belief does not know about
    r, c = grid.cell_of(*path[len(path) // 2])
    cells = grid.cells.copy()
    cells[r - 3 : r + 4, c - 3 : c + 4] = OCCUPIED
    truth = grid.with_updates(cells=cells, coverage=None)
    navigator = make_navigator(truth)
    navigator.reset(tuple(starts[0]), belief)
    recorder = MoveRecorder(navigator.body)
    navigator.set_goal(goal)
    history = []  # (blocked, replanned) per step
    for _ in range(600):
        result = navigator.step(belief, None)
        history.append((result.blocked, result.replanned))
        if result.goal_unreachable or result.goal_reached:
            break
    assert result.goal_unreachable and not result.goal_reached
    blocked = np.array([h[0] for h in history])
    replanned = np.array([h[1] for h in history])
    limit = navigator.config.max_consecutive_blocked
    assert blocked[-limit:].all()  # it gave up after that many blocked steps in a row
    assert replanned[1:][blocked[:-1]].all()  # every blocked step was followed by a new search
    assert navigator.replan_count == 1 + blocked[:-1].sum() == replanned.sum()
    a, b = trace_pieces(recorder.traces)
    assert disk_clearance_m(truth, a, b).min() >= RADIUS_M
    # the sensor reveals the block: a fresh goal plans around it
    navigator.clear_goal()
    navigator.step(known_belief(truth), (r - 3, r + 4, c - 3, c + 4))
    navigator.set_goal(goal)
    for _ in range(600):
        result = navigator.step(known_belief(truth), None)
        if result.goal_unreachable or result.goal_reached:
            break
    reachable = plan_path(navigator.costmap.weights, grid.cell_of(*navigator.body.pose[:2]), grid.cell_of(*goal)) is not None
    assert result.goal_reached == reachable and result.goal_unreachable == (not reachable)


def test_a_robot_starting_in_the_inflated_zone_plans_its_way_out(floors):
    grid = floors["50052748"]
    navigator = make_navigator(grid)
    belief = known_belief(grid)
    navigator.costmap.full_update(belief)
    # poses off the cell centres whose disk fits (exact) but whose cell is impassable by the inflation
    rng = np.random.default_rng(9)
    centres = free_cells_with_clearance(grid, 0.0)
    candidates = centres + rng.uniform(-0.05, 0.05, size=centres.shape)  # anywhere in the cell: few fit beside a wall
    fits = disk_clearance_m(grid, candidates, candidates) >= RADIUS_M
    cells = np.array([grid.cell_of(x, y) for x, y in candidates[fits]])
    inflated = candidates[fits][np.isinf(navigator.costmap.weights[cells[:, 0], cells[:, 1]])]
    assert len(inflated) >= 10
    labels = passable_components(navigator.costmap)
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    goal_xy = centre_of(grid, np.argwhere(labels == np.argmax(sizes))[len(np.argwhere(labels == np.argmax(sizes))) // 2])
    reached = 0
    for start in inflated[:10]:
        navigator.reset(tuple(start), belief)
        recorder = MoveRecorder(navigator.body)
        navigator.set_goal(goal_xy)
        for _ in range(1000):
            result = navigator.step(belief, None)
            if result.goal_reached or result.goal_unreachable:
                break
        assert result.goal_reached or result.goal_unreachable
        reached += result.goal_reached
        if recorder.traces:  # a start in a pocket no passable cell joins (a 0.4 m corridor) never moves
            a, b = trace_pieces(recorder.traces)
            assert disk_clearance_m(grid, a, b).min() >= RADIUS_M
        navigator.body.move_toward = recorder._move  # unwrap before the next reset
    assert reached >= 5  # most escape the inflation (some start in rooms the main component does not reach)


@pytest.mark.parametrize(
    "options, field",
    [
        ({"goal_tolerance_m": 0.0}, "goal_tolerance_m"),
        ({"goal_snap_radius_m": math.nan}, "goal_snap_radius_m"),
        ({"escape_radius_m": -1.0}, "escape_radius_m"),
        ({"escape_weight": 0.5}, "escape_weight"),
        ({"max_consecutive_blocked": 0}, "max_consecutive_blocked"),
        ({"max_consecutive_blocked": 2.5}, "max_consecutive_blocked"),
    ],
)
def test_bad_navigator_config_raises_config_error(options, field):
    with pytest.raises(ConfigError, match=field):
        NavigatorConfig(**options)


def test_navigator_rejects_mismatched_parts_and_bad_goals(floors):
    grid = floors["50052748"]
    body = RobotBody(grid)
    with pytest.raises(ConfigError, match="does not match"):
        Navigator(body, InflatedCostMap((10, 10), grid.resolution_m, RADIUS_M))
    with pytest.raises(ConfigError, match="radius"):
        Navigator(body, InflatedCostMap(grid.shape, grid.resolution_m, 0.1))
    with pytest.raises(ConfigError, match="goal_tolerance_m"):
        Navigator(body, InflatedCostMap(grid.shape, grid.resolution_m, RADIUS_M), NavigatorConfig(goal_tolerance_m=0.05))
    navigator = Navigator(body, InflatedCostMap(grid.shape, grid.resolution_m, RADIUS_M))
    with pytest.raises(ActionError, match="finite"):
        navigator.set_goal((math.inf, 1.0))
    with pytest.raises(ActionError, match="off map"):
        navigator.set_goal((-100.0, 1.0))
