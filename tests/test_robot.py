"""The robot body on real KTH floors: it never ends a move inside a wall nor passes through one (exact numpy check)."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from senseexpo_gym.core.grid import FREE, OCCUPIED, OccupancyGrid, Pose
from senseexpo_gym.errors import ActionError, ConfigError, StartPoseError
from senseexpo_gym.loaders import load_map
from senseexpo_gym.robot import RobotBody, RobotConfig, wall_segments_m

FLOORS = ("50052748", "50010535_PLAN1", "50015847")
RADIUS_M = 0.2


# ---------------------------------------------------------------------- shared helpers (also used by test_navigation)
def load_floor(data_root: Path, floor_id: str) -> OccupancyGrid:
    """A KTH floor of the test set at 0.1 m."""
    return load_map(data_root / "kth" / "grids" / floor_id, resolution_m=0.1)


def disk_clearance_m(
    grid: OccupancyGrid, p0_xy: np.ndarray, p1_xy: np.ndarray, exact_below_m: float = 0.5, chunk: int = 2000
) -> np.ndarray:
    """Distance from each straight segment p0[i] -> p1[i] to the nearest blocked cell square (non-FREE or off the map).

    Exact (independent of pymunk) wherever it is below ``exact_below_m``: for every cell
    square near the segment, the distance between a segment and an axis-aligned square is
    0 when they intersect (slab test), otherwise the minimum over the segment's end points
    to the square and the square's corners to the segment. Segments that a distance
    transform proves farther than ``exact_below_m`` get that (smaller) lower bound instead.
    A swept disk of radius r overlaps a blocked cell iff the exact value is < r.
    """
    p0_xy = np.atleast_2d(np.asarray(p0_xy, dtype=float))
    p1_xy = np.atleast_2d(np.asarray(p1_xy, dtype=float))
    assert np.linalg.norm(p1_xy - p0_xy, axis=1).max(initial=0.0) <= 1.0, "cut long segments with trace_pieces first"
    bound = _clearance_lower_bound_m(grid, p0_xy, p1_xy)
    result = bound.copy()
    width_m, height_m = grid.size_m
    x0, y0 = grid.origin_m
    ends = np.concatenate([p0_xy, p1_xy], axis=1).reshape(-1, 2, 2)
    off_map = ((ends[..., 0] < x0) | (ends[..., 0] > x0 + width_m) | (ends[..., 1] < y0) | (ends[..., 1] > y0 + height_m)).any(axis=1)
    result[off_map] = 0.0  # an end outside the map lies inside blocked space
    near = np.nonzero((bound < exact_below_m) & ~off_map)[0]
    for i in range(0, len(near), chunk):
        index = near[i : i + chunk]
        result[index] = _disk_clearance_chunk(grid, p0_xy[index], p1_xy[index])
    return result


@functools.lru_cache(maxsize=16)
def _centre_distance_m(grid: OccupancyGrid) -> np.ndarray:
    """Distance from each cell centre to the nearest blocked cell centre (the outside of the map blocks)."""
    free = np.pad((grid.cells == FREE).astype(np.uint8), 1, constant_values=0)
    return cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1] * grid.resolution_m


def _clearance_lower_bound_m(grid: OccupancyGrid, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A lower bound of each segment's clearance: the midpoint cell's centre distance minus the slack of cell and segment sizes."""
    middle = (a + b) / 2
    rows, cols = grid.world_to_cell(middle[:, 0], middle[:, 1])
    rows, cols = np.floor(rows).astype(np.int64), np.floor(cols).astype(np.int64)
    height, width = grid.shape
    on_map = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    bound = np.zeros(len(a))
    centre = _centre_distance_m(grid)[rows[on_map], cols[on_map]]
    half_length = np.linalg.norm(b - a, axis=1)[on_map] / 2
    bound[on_map] = centre - math.sqrt(2.0) * grid.resolution_m - half_length  # a half diagonal each for both cells
    return np.maximum(bound, 0.0)


def _disk_clearance_chunk(grid: OccupancyGrid, a: np.ndarray, b: np.ndarray, reach_m: float = 0.45) -> np.ndarray:
    res = grid.resolution_m
    height, width = grid.shape
    x0, y0 = grid.origin_m
    lo = np.minimum(a, b) - reach_m
    hi = np.maximum(a, b) + reach_m
    span = int(np.ceil((hi - lo).max() / res)) + 2
    col0 = np.floor((lo[:, 0] - x0) / res).astype(np.int64)
    row0 = np.floor(height - (hi[:, 1] - y0) / res).astype(np.int64)
    offsets = np.arange(span)
    rows, cols = np.broadcast_arrays(row0[:, None, None] + offsets[None, :, None], col0[:, None, None] + offsets[None, None, :])
    on_map = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    blocked = np.ones(rows.shape, dtype=bool)
    blocked[on_map] = grid.cells[rows[on_map], cols[on_map]] != FREE
    xmin = x0 + cols * res
    xmax = xmin + res
    ymax = y0 + (height - rows) * res
    ymin = ymax - res
    ax, ay = a[:, 0, None, None], a[:, 1, None, None]
    dx, dy = (b - a)[:, 0, None, None], (b - a)[:, 1, None, None]

    def point_to_square(px, py):
        return np.hypot(np.maximum(np.maximum(xmin - px, px - xmax), 0), np.maximum(np.maximum(ymin - py, py - ymax), 0))

    distance = np.minimum(point_to_square(ax, ay), point_to_square(ax + dx, ay + dy))
    length_sq = dx * dx + dy * dy
    for cx, cy in ((xmin, ymin), (xmin, ymax), (xmax, ymin), (xmax, ymax)):
        t = np.clip(((cx - ax) * dx + (cy - ay) * dy) / np.where(length_sq > 0, length_sq, 1.0), 0.0, 1.0)
        distance = np.minimum(distance, np.hypot(ax + t * dx - cx, ay + t * dy - cy))
    t_enter = np.zeros(rows.shape)
    t_leave = np.ones(rows.shape)
    for start, delta, low, high in ((ax, dx, xmin, xmax), (ay, dy, ymin, ymax)):
        parallel = np.abs(delta) < 1e-15
        safe = np.where(parallel, 1.0, delta)
        t1, t2 = (low - start) / safe, (high - start) / safe
        outside = parallel & ((start < low) | (start > high))
        t_enter = np.where(parallel, np.where(outside, 2.0, t_enter), np.maximum(t_enter, np.minimum(t1, t2)))
        t_leave = np.where(parallel, t_leave, np.minimum(t_leave, np.maximum(t1, t2)))
    distance = np.where(t_enter <= t_leave, 0.0, distance)
    distance = np.where(blocked, distance, np.inf)
    return distance.reshape(len(a), -1).min(axis=1)


def trace_pieces(traces: list[np.ndarray], max_length_m: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points of every straight piece of a list of move traces, long pieces cut into equal parts."""
    starts = np.concatenate([t[:-1] if len(t) > 1 else t for t in traces])
    ends = np.concatenate([t[1:] if len(t) > 1 else t for t in traces])
    parts = np.maximum(np.ceil(np.linalg.norm(ends - starts, axis=1) / max_length_m), 1).astype(np.int64)
    owner = np.repeat(np.arange(len(starts)), parts)
    index = np.arange(owner.size) - (np.cumsum(parts) - parts)[owner]
    t0, t1 = index / parts[owner], (index + 1) / parts[owner]
    delta = ends[owner] - starts[owner]
    return starts[owner] + delta * t0[:, None], starts[owner] + delta * t1[:, None]


@functools.lru_cache(maxsize=32)
def free_cells_with_clearance(grid: OccupancyGrid, min_m: float) -> np.ndarray:
    """(N, 2) world centres of free cells whose centre is at least ``min_m`` from every blocked cell square (exact)."""
    rows, cols = np.nonzero(grid.cells == FREE)
    xy = np.stack(grid.cell_to_world(rows + 0.5, cols + 0.5), axis=1)
    rng = np.random.default_rng(7)
    xy = xy[rng.permutation(len(xy))[:20000]]
    xy = xy[disk_clearance_m(grid, xy, xy) >= min_m]
    xy.setflags(write=False)  # cached: shared between tests
    return xy


@pytest.fixture(scope="module")
def floors(data_root):
    return {floor_id: load_floor(data_root, floor_id) for floor_id in FLOORS}


# ---------------------------------------------------------------------- the oracle itself
def test_oracle_measures_distances_and_catches_a_segment_through_a_wall():
    cells = np.zeros((20, 20), dtype=np.uint8)
    cells[:, 10] = OCCUPIED  # a one-cell wall: x in [1.0, 1.1) m with origin (0, 0), 0.1 m cells
    grid = OccupancyGrid(cells, 0.1)
    a = np.array([[0.5, 1.0], [0.5, 1.0], [0.7, 1.0], [0.5, 0.05]])
    b = np.array([[1.5, 1.0], [0.5, 1.5], [0.7, 1.0], [0.5, 0.05]])
    distance = disk_clearance_m(grid, a, b, exact_below_m=math.inf)
    # through the wall; parallel to it; a point 0.3 m away; a point 0.05 m from the bottom border
    assert distance == pytest.approx([0.0, 0.5, 0.3, 0.05])


# ---------------------------------------------------------------------- configuration and input errors
@pytest.mark.parametrize("field", ["radius_m", "step_length_m"])
@pytest.mark.parametrize("value", [0.0, -0.1, math.nan, math.inf, "0.2", True])
def test_bad_robot_config_raises_config_error_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        RobotConfig(**{field: value})


def test_bad_inputs_raise_library_errors(floors):
    grid = floors["50052748"]
    body = RobotBody(grid)
    with pytest.raises(StartPoseError, match="reset"):
        body.move_toward((0.0, 0.0), 0.3)
    with pytest.raises(ConfigError):
        RobotBody(grid.cells)
    body.reset(Pose(*free_cells_with_clearance(grid, 0.5)[0]))
    with pytest.raises(ActionError, match="finite"):
        body.move_toward((math.nan, 0.0), 0.3)
    for bad_target in ("ab", (1.0, 2.0, 3.0), np.zeros(3), None, ("x", 1.0)):
        with pytest.raises(ActionError, match="two finite world coordinates"):
            body.move_toward(bad_target, 0.3)
    move = body.move_toward(np.array([[body.pose.x_m + 0.1, body.pose.y_m]]), 0.3)  # any array of two numbers
    assert move.trace_xy_m.shape == (2, 2) and move.distance_m == pytest.approx(0.1)
    with pytest.raises(ActionError, match="max_distance_m"):
        body.move_toward((0.0, 0.0), -1.0)


def test_reset_rejects_poses_whose_disk_overlaps_a_wall(floors):
    grid = floors["50052748"]
    body = RobotBody(grid)
    wall_row, wall_col = np.argwhere(grid.cells == OCCUPIED)[0]
    with pytest.raises(StartPoseError, match="inside"):
        body.reset(grid.cell_to_world(wall_row + 0.5, wall_col + 0.5))
    with pytest.raises(StartPoseError, match="off the map"):
        body.reset((-5.0, -5.0))
    # free cells whose disk would touch a wall: exact clearance between 0.05 and 0.19 m
    xy = free_cells_with_clearance(grid, 0.0)
    clearance = disk_clearance_m(grid, xy, xy)
    tight = xy[(clearance > 0.0) & (clearance < RADIUS_M - 0.01)][:50]
    assert len(tight) == 50
    for x_m, y_m in tight:
        with pytest.raises(StartPoseError, match="clearance"):
            body.reset((x_m, y_m))
    roomy = xy[clearance >= RADIUS_M][:50]
    for x_m, y_m in roomy:
        assert body.reset((x_m, y_m, 1.0)) == Pose(x_m, y_m, 1.0)


# ---------------------------------------------------------------------- the static world
def test_wall_segments_are_exactly_the_blocked_free_cell_edges(floors):
    grid = floors["50052748"]
    segments = wall_segments_m(grid)
    height, width = grid.shape
    res = grid.resolution_m
    # rasterise the segments back into edge masks (cell-edge units) and compare with the grid
    horizontal = np.zeros((height + 1, width), dtype=int)
    vertical = np.zeros((height, width + 1), dtype=int)
    for x0, y0, x1, y1 in segments:
        if y0 == y1:
            line = int(round(height - (y0 - grid.origin_m[1]) / res))
            c0, c1 = sorted(int(round((x - grid.origin_m[0]) / res)) for x in (x0, x1))
            horizontal[line, c0:c1] += 1
        else:
            line = int(round((x0 - grid.origin_m[0]) / res))
            r0, r1 = sorted(int(round(height - (y - grid.origin_m[1]) / res)) for y in (y0, y1))
            vertical[r0:r1, line] += 1
    blocked = np.pad(grid.cells != FREE, 1, constant_values=True)
    assert np.array_equal(horizontal, (blocked[1:, 1:-1] != blocked[:-1, 1:-1]).astype(int))
    assert np.array_equal(vertical, (blocked[1:-1, 1:] != blocked[1:-1, :-1]).astype(int))
    boundary_edges = int(horizontal.sum() + vertical.sum())
    assert len(segments) < boundary_edges / 3  # runs are merged into few shapes


# ---------------------------------------------------------------------- the invariant
@pytest.mark.parametrize("floor_id", FLOORS)
def test_thousands_of_random_moves_never_enter_nor_cross_a_wall(floors, floor_id):
    grid = floors[floor_id]
    body = RobotBody(grid, RobotConfig(radius_m=RADIUS_M))
    starts = free_cells_with_clearance(grid, RADIUS_M)
    rng = np.random.default_rng(int(floor_id[:8]))
    body.reset(tuple(starts[0]))
    traces, asked, collided, results = [], [], [], []
    for _ in range(3000):
        if rng.random() < 0.02:
            body.reset(tuple(starts[rng.integers(len(starts))]))
        x_m, y_m = body.pose[:2]
        angle = rng.uniform(-math.pi, math.pi)
        reach = rng.choice([rng.uniform(0.0, 0.4), rng.uniform(0.0, 3.0)])  # targets inside walls and off the map too
        target = (x_m + reach * math.cos(angle), y_m + reach * math.sin(angle))
        max_distance = rng.uniform(0.0, 0.8)
        move = body.move_toward(target, max_distance)
        traces.append(move.trace_xy_m)
        asked.append(min(reach, max_distance))
        collided.append(move.collided)
        results.append((np.array([x_m, y_m]), np.array(target), move))
    starts_xy, ends_xy = trace_pieces(traces)
    clearance = disk_clearance_m(grid, starts_xy, ends_xy)
    assert clearance.min() >= RADIUS_M, f"a move came {RADIUS_M - clearance.min():.2e} m into a wall"
    collided = np.array(collided)
    assert 0.05 < collided.mean() < 0.9  # the moves really do hit walls
    assert body.safety_reverts == 0
    for (start, target, move), limit in zip(results, asked):
        end = np.array(move.pose[:2])
        assert move.distance_m <= limit + 1e-9
        pieces = np.diff(move.trace_xy_m, axis=0)
        assert move.distance_m == pytest.approx(np.hypot(pieces[:, 0], pieces[:, 1]).sum(), abs=1e-12)
        if not move.collided:  # a free move goes straight: the full allowed distance toward the target
            assert np.linalg.norm(end - start) == pytest.approx(limit, abs=1e-9)
            if limit > 0:
                travel = (end - start) / limit
                assert travel @ (target - start) / np.linalg.norm(target - start) == pytest.approx(1.0)
                assert move.pose.heading_rad == pytest.approx(math.atan2(travel[1], travel[0]))
        else:
            assert np.linalg.norm(target - end) <= np.linalg.norm(target - start) + 1e-6  # sliding never backs off


def test_a_robot_stopped_at_a_wall_keeps_its_clearance_and_can_back_out(floors):
    grid = floors["50010535_PLAN1"]
    body = RobotBody(grid)
    head_on = 0
    for start in free_cells_with_clearance(grid, 0.6)[:30]:
        body.reset(tuple(start))
        for _ in range(300):  # drive east until a wall stops the robot
            move = body.move_toward(start + np.array([60.0, 0.0]), 0.3)
            if move.collided:
                break
        assert move.collided
        contact = move.trace_xy_m[1]  # where the sweep stopped (a slide may follow)
        assert body.clearance_m(*contact) == pytest.approx(RADIUS_M, abs=2e-6)
        if len(move.trace_xy_m) == 2:  # stopped head-on: backing out along the swept piece is never stopped
            head_on += 1
            again = body.move_toward(start + np.array([60.0, 0.0]), 0.3)
            assert again.blocked and again.distance_m == 0.0
            back = body.move_toward(move.trace_xy_m[0], 10.0)
            assert not back.collided
            assert back.distance_m == pytest.approx(np.linalg.norm(move.trace_xy_m[0] - contact), abs=1e-12)
    assert head_on >= 10


def test_the_map_border_is_a_wall(floors):
    """A crop of a real floor whose border cuts through free space: the robot stops at the border."""
    grid = floors["50015847"]
    free_rows, free_cols = np.nonzero(grid.cells == FREE)
    r, c = free_rows[len(free_rows) // 2], free_cols[len(free_rows) // 2]
    crop = OccupancyGrid(np.ascontiguousarray(grid.cells[r - 30 : r + 30, c - 30 : c + 30]), grid.resolution_m)
    body = RobotBody(crop)
    starts = free_cells_with_clearance(crop, RADIUS_M)
    rng = np.random.default_rng(3)
    traces = []
    for _ in range(300):
        body.reset(tuple(starts[rng.integers(len(starts))]))
        angle = rng.uniform(-math.pi, math.pi)
        traces.append(body.move_toward(np.array(body.pose[:2]) + 20.0 * np.array([math.cos(angle), math.sin(angle)]), 20.0).trace_xy_m)
    ends = np.array([t[-1] for t in traces])
    width_m, height_m = crop.size_m
    inside = (ends[:, 0] >= RADIUS_M) & (ends[:, 0] <= width_m - RADIUS_M) & (ends[:, 1] >= RADIUS_M) & (ends[:, 1] <= height_m - RADIUS_M)
    assert inside.all()
    a, b = trace_pieces(traces)
    assert disk_clearance_m(crop, a, b).min() >= RADIUS_M
