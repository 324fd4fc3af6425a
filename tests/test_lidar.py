"""Lidar tests: exactness against a brute-force reference on real KTH floors, adversarial one-cell walls,
exact corner crossings, noise/dropout semantics and determinism, config validation."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.sensors import Lidar, LidarConfig, LidarScan

KTH_FLOORS = ("50052750", "50010535_PLAN1", "50037764_PLAN1", "50052753")
REFERENCE_STEP_CELLS = 1.0 / 50.0


# ---------------------------------------------------------------------- helpers shared with test_belief.py
def load_kth_floor(data_root: Path, floor_id: str) -> OccupancyGrid:
    """A KTH floor at 0.1 m: through the library loader, or (while it is missing) the raw grid."""
    try:
        from senseexpo_gym.loaders import load_map
    except ImportError:  # pragma: no cover - only before the loaders exist
        occ = np.load(data_root / "kth" / "grids" / floor_id / "occ_map.npy")
        return OccupancyGrid(np.where(occ == 0, OCCUPIED, FREE).astype(np.uint8), 0.05, name=floor_id).resampled(0.1)
    return load_map(data_root / "kth" / "grids" / floor_id, resolution_m=0.1)


def random_free_poses(grid: OccupancyGrid, count: int, rng: np.random.Generator) -> list[Pose]:
    """Uniformly random poses (anywhere inside random free cells, random heading)."""
    free = np.argwhere(grid.cells == FREE)
    picks = free[rng.choice(len(free), size=count, replace=False)]
    poses = []
    for r, c in picks:
        x, y = grid.cell_to_world(r + rng.random(), c + rng.random())
        poses.append(Pose(x, y, rng.uniform(-math.pi, math.pi)))
    return poses


def reference_trace(blocking: np.ndarray, row0: float, col0: float, directions: np.ndarray, max_t: float,
                    step: float = REFERENCE_STEP_CELLS):
    """Brute-force ray casting in plain numpy: dense samples every ``step`` cells plus corner checks.

    Samples ``t = 0, step, 2 step, ..., max_t`` along each ray; where two consecutive samples
    differ in both row and column the ray crossed a corner region, and the cell it passed through
    in between is found from the exact crossing distances of the two boundaries (both side cells
    at an exact tie, blocked if either blocks, neither visited). Off-map cells block. Samples are
    processed in blocks along the ray so beams that already hit stop early.

    Returns ``(t, hit, end_cells, visited)``: entry distance in cells of the first blocking cell
    (an upper bound within ``step`` of the exact value, exact for corner side cells; ``max_t``
    without a hit), hit flags, the end cells, and the (H, W) bool union of cells visited before
    the hits.
    """
    h, w = blocking.shape
    t_samples = np.append(np.arange(0.0, max_t, step), max_t)
    n = directions.shape[0]
    out_t = np.full(n, max_t)
    out_hit = np.zeros(n, dtype=bool)
    out_end = np.zeros((n, 2), dtype=np.int64)
    visited = np.zeros((h, w), dtype=bool)
    block = 256
    active = np.arange(n)
    for b0 in range(0, len(t_samples), block):
        t = t_samples[b0 : b0 + block + 1]  # one sample of overlap with the next block
        d_row = directions[active, 0:1]
        d_col = directions[active, 1:2]
        ri = np.floor(row0 + t * d_row).astype(np.int64)
        ci = np.floor(col0 + t * d_col).astype(np.int64)
        if len(t) == 1:  # the last sample alone: only its cell
            ri, ci = np.concatenate([ri, ri], axis=1), np.concatenate([ci, ci], axis=1)
            t = np.concatenate([t, t])
        diag = (ri[:, 1:] != ri[:, :-1]) & (ci[:, 1:] != ci[:, :-1])
        with np.errstate(divide="ignore", invalid="ignore"):
            t_c = (np.maximum(ci[:, 1:], ci[:, :-1]) - col0) / d_col
            t_r = (np.maximum(ri[:, 1:], ri[:, :-1]) - row0) / d_row
        m, k = ri.shape
        # slots per gap: sample j, column-side cell, row-side cell; the overlap sample is left to the next block
        slot_r = np.empty((m, 3 * (k - 1)), dtype=np.int64)
        slot_c = np.empty_like(slot_r)
        slot_t = np.empty(slot_r.shape)
        slot_valid = np.ones(slot_r.shape, dtype=bool)
        slot_tie = np.zeros(slot_r.shape, dtype=bool)
        slot_r[:, 0::3], slot_c[:, 0::3], slot_t[:, 0::3] = ri[:, :-1], ci[:, :-1], t[:-1]
        slot_r[:, 1::3], slot_c[:, 1::3], slot_t[:, 1::3] = ri[:, :-1], ci[:, 1:], np.minimum(t_c, t_r)
        slot_r[:, 2::3], slot_c[:, 2::3], slot_t[:, 2::3] = ri[:, 1:], ci[:, :-1], np.minimum(t_c, t_r)
        slot_valid[:, 1::3] = diag & (t_c <= t_r)  # column boundary first: passes through (r_j, c_j+1)
        slot_valid[:, 2::3] = diag & (t_r <= t_c)  # row boundary first: passes through (r_j+1, c_j)
        slot_tie[:, 1::3] = slot_tie[:, 2::3] = diag & (t_c == t_r)
        last_block = b0 + block + 1 >= len(t_samples)
        if last_block:  # append the final sample (t = max_t) as a slot of its own
            slot_r = np.concatenate([slot_r, ri[:, -1:]], axis=1)
            slot_c = np.concatenate([slot_c, ci[:, -1:]], axis=1)
            slot_t = np.concatenate([slot_t, np.full((m, 1), t[-1])], axis=1)
            slot_valid = np.concatenate([slot_valid, np.ones((m, 1), dtype=bool)], axis=1)
            slot_tie = np.concatenate([slot_tie, np.zeros((m, 1), dtype=bool)], axis=1)
        on_map = (slot_r >= 0) & (slot_r < h) & (slot_c >= 0) & (slot_c < w)
        blocked = ~on_map
        blocked[on_map] = blocking[slot_r[on_map], slot_c[on_map]]
        blocked &= slot_valid
        any_hit = blocked.any(axis=1)
        width = slot_r.shape[1]
        first = np.where(any_hit, blocked.argmax(axis=1), width)
        rows = np.arange(m)
        last = np.minimum(first, width - 1)
        before = (np.arange(width)[None, :] < first[:, None]) & slot_valid & ~slot_tie
        visited[slot_r[before], slot_c[before]] = True
        done = active[any_hit]
        out_hit[done] = True
        out_t[done] = slot_t[rows[any_hit], last[any_hit]]
        out_end[done, 0] = slot_r[rows[any_hit], last[any_hit]]
        out_end[done, 1] = slot_c[rows[any_hit], last[any_hit]]
        if last_block:
            out_end[active[~any_hit], 0] = ri[~any_hit, -1]
            out_end[active[~any_hit], 1] = ci[~any_hit, -1]
        active = active[~any_hit]
        if len(active) == 0:
            break
    return out_t, out_hit, out_end, visited


def lidar_start_rc(grid: OccupancyGrid, pose: Pose) -> tuple[float, float]:
    return grid.world_to_cell(pose.x_m, pose.y_m)


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def kth_grids(data_root: Path) -> list[OccupancyGrid]:
    return [load_kth_floor(data_root, floor_id) for floor_id in KTH_FLOORS]


# ---------------------------------------------------------------------- config
@pytest.mark.parametrize(
    ("field", "value"),
    [("num_beams", 0), ("num_beams", 2.5), ("num_beams", True), ("fov_rad", 0.0), ("fov_rad", 7.0),
     ("fov_rad", float("nan")), ("max_range_m", 0.0), ("max_range_m", float("inf")), ("range_noise_std_m", -0.1),
     ("dropout_prob", 1.0), ("dropout_prob", -0.01), ("dropout_prob", "0.1")],
)
def test_config_rejects_bad_values_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=f"LidarConfig.{field}"):
        LidarConfig(**{field: value})


def test_config_defaults() -> None:
    config = LidarConfig()
    assert (config.num_beams, config.max_range_m, config.range_noise_std_m, config.dropout_prob) == (720, 20.0, 0.0, 0.0)
    assert config.fov_rad == pytest.approx(2 * math.pi)


def test_bad_pose_and_rng_raise_config_errors() -> None:
    grid = _box_grid(20, 20)
    lidar = Lidar(LidarConfig(num_beams=8), grid)
    with pytest.raises(ConfigError, match="finite"):
        lidar.scan(Pose(float("nan"), 1.0, 0.0), np.random.default_rng(0))
    with pytest.raises(ConfigError, match="numbers"):
        lidar.scan("pose", np.random.default_rng(0))
    with pytest.raises(ConfigError, match="Generator"):
        lidar.scan(Pose(1.0, 1.0, 0.0), 42)
    with pytest.raises(ConfigError, match="OccupancyGrid"):
        Lidar(LidarConfig(), grid.cells)


# ---------------------------------------------------------------------- geometry on simple grids
def _box_grid(h: int, w: int, resolution_m: float = 0.1, origin_m=(0.0, 0.0)) -> OccupancyGrid:
    cells = np.zeros((h, w), dtype=np.uint8)
    cells[0, :] = cells[-1, :] = cells[:, 0] = cells[:, -1] = OCCUPIED
    return OccupancyGrid(cells, resolution_m, origin_m)


def test_axis_aligned_ranges_are_exact_distances_to_the_wall_boundary() -> None:
    grid = _box_grid(30, 50, resolution_m=0.1, origin_m=(-2.0, 3.0))
    lidar = Lidar(LidarConfig(num_beams=4), grid)  # beams at heading - pi, -pi/2, 0, pi/2
    x, y = grid.cell_to_world(10.25, 20.5)  # continuous cell coordinates of the sensor
    scan = lidar.scan(Pose(x, y, 0.0), np.random.default_rng(0))
    # walls: rows 0 and 29, cols 0 and 49; the free interior spans cell coordinates [1, 29) x [1, 49)
    expected = {math.pi: (20.5 - 1) * 0.1, -math.pi / 2: (29 - 10.25) * 0.1, 0.0: (49 - 20.5) * 0.1,
                math.pi / 2: (10.25 - 1) * 0.1}
    assert scan.hits.all()
    for angle, rng_m in zip(scan.angles_rad, scan.ranges_m):
        key = min(expected, key=lambda a: abs(math.remainder(a - angle, 2 * math.pi)))
        assert rng_m == pytest.approx(expected[key], abs=1e-9)
    assert {tuple(rc) for rc in scan.end_cells_rc} == {(10, 0), (29, 20), (10, 49), (0, 20)}


def test_angles_directions_and_partial_fov() -> None:
    grid = _box_grid(40, 40)
    heading = 2.9
    full = Lidar(LidarConfig(num_beams=360), grid).scan(Pose(2.0, 2.0, heading), np.random.default_rng(0))
    assert full.angles_rad.min() >= -math.pi and full.angles_rad.max() < math.pi
    np.testing.assert_allclose(np.diff(np.unwrap(full.angles_rad)), 2 * math.pi / 360, atol=1e-12)
    assert math.remainder(full.angles_rad[0] - (heading - math.pi), 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(full.directions[:, 0], -np.sin(full.angles_rad), atol=1e-14)
    np.testing.assert_allclose(full.directions[:, 1], np.cos(full.angles_rad), atol=1e-14)
    part = Lidar(LidarConfig(num_beams=5, fov_rad=math.pi / 2), grid).scan(Pose(2.0, 2.0, 0.5), np.random.default_rng(0))
    np.testing.assert_allclose(part.angles_rad, 0.5 + np.linspace(-math.pi / 4, math.pi / 4, 5), atol=1e-12)
    one = Lidar(LidarConfig(num_beams=1, fov_rad=1.0), grid).scan(Pose(2.0, 2.0, -1.2), np.random.default_rng(0))
    assert one.angles_rad[0] == pytest.approx(-1.2)


def test_max_range_without_hit_and_sensor_inside_a_wall_or_off_the_map() -> None:
    grid = _box_grid(200, 200)
    lidar = Lidar(LidarConfig(num_beams=64, max_range_m=1.0), grid)
    scan = lidar.scan(Pose(10.0, 10.0, 0.3), np.random.default_rng(0))
    assert not scan.hits.any() and (scan.ranges_m == 1.0).all()
    inside_wall = lidar.scan(Pose(0.05, 10.0, 0.0), np.random.default_rng(0))  # column 0 is a wall
    assert inside_wall.hits.all() and (inside_wall.ranges_m == 0.0).all()
    off_map = lidar.scan(Pose(-5.0, 10.0, 0.0), np.random.default_rng(0))
    assert off_map.hits.all() and (off_map.ranges_m == 0.0).all()


def test_unknown_ground_truth_cells_and_the_map_edge_block() -> None:
    cells = np.zeros((10, 30), dtype=np.uint8)
    cells[:, 20] = UNKNOWN
    grid = OccupancyGrid(cells, 0.1)
    lidar = Lidar(LidarConfig(num_beams=2), grid)  # beams at heading - pi and heading
    scan = lidar.scan(Pose(*grid.cell_to_world(5.5, 10.5), 0.0), np.random.default_rng(0))
    assert scan.hits.all()
    np.testing.assert_allclose(scan.ranges_m, [10.5 * 0.1, 9.5 * 0.1], atol=1e-9)  # map edge at col 0, unknown at col 20
    assert tuple(scan.end_cells_rc[0]) == (5, -1) and tuple(scan.end_cells_rc[1]) == (5, 20)


# ---------------------------------------------------------------------- exactness on real maps
def test_ranges_match_the_brute_force_reference_on_real_floors(kth_grids: list[OccupancyGrid]) -> None:
    """>= 200 random free poses over four KTH floors, 60 random beams of each 720-beam scan checked.

    Tolerance: the reference reports the first *sample* inside the blocking cell, so it lies in
    [exact, exact + 1/50 cell) (0.002 m at 0.1 m/cell); corner side cells are exact. The end cells
    must agree exactly (ties, the only ambiguity, have probability zero for random poses).
    """
    rng = np.random.default_rng(7)
    lidar_config = LidarConfig()
    checked = hits = 0
    for grid in kth_grids:
        lidar = Lidar(lidar_config, grid)
        blocking = grid.cells != FREE
        max_t = lidar_config.max_range_m / grid.resolution_m
        for pose in random_free_poses(grid, 50, rng):
            scan = lidar.scan(pose, rng)
            beams = rng.choice(lidar_config.num_beams, size=60, replace=False)
            row0, col0 = lidar_start_rc(grid, pose)
            t_ref, hit_ref, end_ref, _ = reference_trace(blocking, row0, col0, scan.directions[beams], max_t)
            t_dda = scan.ranges_m[beams] / grid.resolution_m
            np.testing.assert_array_equal(scan.hits[beams], hit_ref)
            np.testing.assert_array_equal(scan.end_cells_rc[beams], end_ref)
            diff = t_ref - t_dda
            assert diff.min() >= -1e-9 and diff.max() < REFERENCE_STEP_CELLS + 1e-9, (pose, diff.min(), diff.max())
            checked += len(beams)
            hits += int(hit_ref.sum())
    assert checked >= 200 * 60 and hits > checked // 2


def test_ranges_are_symmetric_along_a_beam_on_a_real_floor(kth_grids: list[OccupancyGrid]) -> None:
    """Walking back from a beam's hit point towards the sensor meets no wall before the sensor cell."""
    grid = kth_grids[0]
    lidar = Lidar(LidarConfig(num_beams=90), grid)
    rng = np.random.default_rng(3)
    for pose in random_free_poses(grid, 40, rng):
        scan = lidar.scan(pose, rng)
        for angle, rng_m, hit in zip(scan.angles_rad, scan.ranges_m, scan.hits):
            if not hit or rng_m < 0.2:
                continue
            x = pose.x_m + (rng_m - 1e-6) * math.cos(angle)
            y = pose.y_m + (rng_m - 1e-6) * math.sin(angle)
            back = Lidar(LidarConfig(num_beams=1, max_range_m=rng_m - 2e-6), grid).scan(Pose(x, y, angle + math.pi), rng)
            assert not back.hits[0]


# ---------------------------------------------------------------------- adversarial thin walls
def _line_wall_grid(size: int, angle_deg: float, mirrored: bool) -> np.ndarray:
    """A ``size`` square grid split by one 8-connected (staircase) one-cell-thick line at ``angle_deg``."""
    cells = np.zeros((size, size), dtype=np.uint8)
    theta = math.radians(angle_deg)
    cr = cc = size / 2
    half = 2 * size
    p0 = (int(round(cc - half * math.cos(theta))), int(round(cr + half * math.sin(theta))))
    p1 = (int(round(cc + half * math.cos(theta))), int(round(cr - half * math.sin(theta))))
    cv2.line(cells, p0, p1, color=int(OCCUPIED), thickness=1, lineType=cv2.LINE_8)
    return cells[:, ::-1].copy() if mirrored else cells


def _diagonal_corner_points(cells: np.ndarray) -> list[tuple[int, int]]:
    """Lattice points (row, col) where two wall cells touch only diagonally."""
    wall = cells == OCCUPIED
    points = []
    for r, c in np.argwhere(wall[:-1, :-1] & wall[1:, 1:] & ~wall[:-1, 1:] & ~wall[1:, :-1]):
        points.append((r + 1, c + 1))
    for r, c in np.argwhere(wall[:-1, 1:] & wall[1:, :-1] & ~wall[:-1, :-1] & ~wall[1:, 1:]):
        points.append((r + 1, c + 1))
    return points


def _cases():
    for angle in range(1, 90, 4):
        yield float(angle), False
        yield float(angle), True
    yield 45.0, False
    yield 45.0, True


def test_no_beam_passes_through_one_cell_thick_walls_at_any_angle() -> None:
    """Staircase walls at 1..89 degrees (and mirrored): every beam ends on its own side.

    Poses sit at random points, cell centres and cell corners on both sides; beams are the
    720-beam scan plus beams aimed exactly at every point where two wall cells touch diagonally.
    """
    size = 48
    rng = np.random.default_rng(11)
    full = LidarConfig(num_beams=720, max_range_m=10.0)
    aimed = LidarConfig(num_beams=1, max_range_m=10.0)
    n_aimed = 0
    for angle, mirrored in _cases():
        cells = _line_wall_grid(size, angle, mirrored)
        grid = OccupancyGrid(cells, 0.125)  # a binary fraction: cell corners map to exact world points and back
        count, labels = cv2.connectedComponents((cells == FREE).astype(np.uint8), connectivity=4)
        assert count == 3, f"wall at {angle} deg must split the grid into two 4-connected regions"
        corners = _diagonal_corner_points(cells)
        if angle not in (0.0, 90.0):
            assert corners, "a slanted 8-connected wall has diagonal contacts"
        lidars = (Lidar(full, grid), Lidar(aimed, grid))
        for side in (1, 2):
            side_cells = np.argwhere(labels == side)
            picks = side_cells[rng.choice(len(side_cells), size=min(4, len(side_cells)), replace=False)]
            starts = [(r + rng.random(), c + rng.random()) for r, c in picks]
            starts += [(r + 0.5, c + 0.5) for r, c in picks[:2]] + [(float(r), float(c)) for r, c in picks[2:]]
            for start in starts:
                pose = Pose(*grid.cell_to_world(*start), rng.uniform(-math.pi, math.pi))
                row0, col0 = grid.world_to_cell(pose.x_m, pose.y_m)
                if labels[int(math.floor(row0)), int(math.floor(col0))] != side:
                    continue
                _assert_stays_on_side(lidars[0].scan(pose, rng), grid, labels, side, row0, col0)
                for pr, pc in corners[:: max(1, len(corners) // 12)]:
                    heading = math.atan2(-(pr - row0), pc - col0)
                    scan = lidars[1].scan(Pose(pose.x_m, pose.y_m, heading), rng)
                    _assert_stays_on_side(scan, grid, labels, side, row0, col0)
                    n_aimed += 1
    assert n_aimed > 1000


def _assert_stays_on_side(scan: LidarScan, grid: OccupancyGrid, labels: np.ndarray, side: int,
                          row0: float, col0: float) -> None:
    h, w = labels.shape
    t = scan.ranges_m / grid.resolution_m
    # points just before each beam's end, and the cells the beam ended in
    for frac in (1e-7, 0.25, 0.5):
        tt = np.maximum(t - frac, 0.0)
        rr = np.floor(row0 + tt * scan.directions[:, 0]).astype(int)
        cc = np.floor(col0 + tt * scan.directions[:, 1]).astype(int)
        inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        assert inside.all()
        assert (labels[rr, cc] == side).all(), "a beam crossed the wall"
    er, ec = scan.end_cells_rc[:, 0], scan.end_cells_rc[:, 1]
    on_map = (er >= 0) & (er < h) & (ec >= 0) & (ec < w)
    hit_on_map = scan.hits & on_map
    assert (grid.cells[er[hit_on_map], ec[hit_on_map]] != FREE).all()
    assert (labels[er[~scan.hits], ec[~scan.hits]] == side).all()


# ---------------------------------------------------------------------- exact corner crossings
@pytest.mark.parametrize(
    ("blocked", "expected_end"),
    [("col", (5, 6)), ("row", (6, 5)), ("both", (5, 6)), ("none", (6, 6))],
)
def test_exact_corner_crossing_is_blocked_if_either_side_cell_blocks(blocked: str, expected_end: tuple[int, int]) -> None:
    """A ray from cell (5, 5) through the corner point (6, 6) with an exact floating-point tie.

    Exact ties need hand-made numbers, so this drives the kernel directly: with heading 0 a
    beam's direction is exactly ``(-offset_sin, offset_cos)``; choosing it as twice the distances
    to the two boundaries makes both crossing distances exactly 0.5.
    """
    from senseexpo_gym.core import raycast

    row0, col0 = 5.6, 5.7
    to_col_boundary, to_row_boundary = 6 - col0, 6 - row0  # exact (Sterbenz)
    d_row, d_col = 2 * to_row_boundary, 2 * to_col_boundary
    assert to_col_boundary / d_col == to_row_boundary / d_row == 0.5
    cells = np.zeros((12, 12), dtype=np.uint8)
    cells[6, 6] = OCCUPIED  # the diagonal cell
    if blocked in ("col", "both"):
        cells[5, 6] = OCCUPIED
    if blocked in ("row", "both"):
        cells[6, 5] = OCCUPIED
    blocking = raycast.padded_blocking_mask(cells)
    out = (np.empty(1), np.empty((1, 2)), np.empty(1), np.empty(1, dtype=bool), np.empty((1, 2), dtype=np.int64))
    offsets = np.array([math.atan2(-d_row, d_col)])
    raycast.cast_beams(blocking, row0, col0, 0.0, offsets, np.array([d_col]), np.array([-d_row]), 100.0, 0.1, 10.0,
                        np.zeros(1, dtype=bool), *out)
    angles, directions, ranges_m, hits, end_rc = out
    np.testing.assert_array_equal(directions[0], [d_row, d_col])
    assert hits[0] and tuple(end_rc[0]) == expected_end
    assert ranges_m[0] == pytest.approx(0.5 * 0.1, abs=1e-15)
    # the belief replay walks the same cells: side cells touched only at the corner stay unknown
    observed = np.ones((12, 12), dtype=np.uint8)
    predicted = np.full((12, 12), 0.5, dtype=np.float32)
    raycast.mark_beams(observed, predicted, np.zeros((12, 12), dtype=bool), row0, col0, directions, 100.0, hits, end_rc,
                        np.zeros(1, dtype=bool), 0.1, raycast.new_stats(), raycast.new_cells_buffer(raycast.new_cells_rows(12, 12, 1, 100.0)))
    assert observed[5, 5] == FREE and observed[expected_end] == OCCUPIED
    assert (observed == UNKNOWN).sum() == 144 - 2


# ---------------------------------------------------------------------- noise, dropout, determinism
def test_noise_and_dropout_follow_the_documented_rules(kth_grids: list[OccupancyGrid]) -> None:
    grid = kth_grids[0]
    pose = random_free_poses(grid, 1, np.random.default_rng(5))[0]
    clean = Lidar(LidarConfig(), grid).scan(pose, np.random.default_rng(0))
    noisy_lidar = Lidar(LidarConfig(range_noise_std_m=0.05, dropout_prob=0.2), grid)
    scans = [noisy_lidar.scan(pose, np.random.default_rng(seed)) for seed in range(40)]
    errors = []
    for scan in scans:
        np.testing.assert_array_equal(scan.angles_rad, clean.angles_rad)
        np.testing.assert_array_equal(scan.end_cells_rc, clean.end_cells_rc)
        assert not (scan.hits & scan.dropped).any()
        np.testing.assert_array_equal(scan.hits, clean.hits & ~scan.dropped)
        assert (scan.ranges_m[scan.dropped] == 20.0).all() and (scan.ranges_m[~clean.hits] == 20.0).all()
        assert scan.ranges_m.min() >= 0.0 and scan.ranges_m.max() <= 20.0
        interior = scan.hits & (clean.ranges_m > 0.3) & (clean.ranges_m < 19.7)
        errors.append(scan.ranges_m[interior] - clean.ranges_m[interior])
    errors = np.concatenate(errors)
    dropped_rate = np.mean([scan.dropped.mean() for scan in scans])
    assert abs(dropped_rate - 0.2) < 0.02
    assert abs(errors.mean()) < 0.003 and abs(errors.std() - 0.05) < 0.003


def test_scans_are_deterministic_given_the_rng_and_draw_nothing_without_noise(kth_grids: list[OccupancyGrid]) -> None:
    grid = kth_grids[1]
    poses = random_free_poses(grid, 5, np.random.default_rng(1))
    lidar = Lidar(LidarConfig(range_noise_std_m=0.02, dropout_prob=0.1), grid)
    a = [lidar.scan(p, np.random.default_rng(99)) for p in poses]
    b = [lidar.scan(p, np.random.default_rng(99)) for p in poses]
    c = [lidar.scan(p, np.random.default_rng(100)) for p in poses]
    for sa, sb, sc in zip(a, b, c):
        for field in ("ranges_m", "hits", "dropped", "angles_rad", "end_cells_rc"):
            np.testing.assert_array_equal(getattr(sa, field), getattr(sb, field))
        assert not np.array_equal(sa.ranges_m, sc.ranges_m)
    rng = np.random.default_rng(4)
    state = rng.bit_generator.state
    Lidar(LidarConfig(), grid).scan(poses[0], rng)
    assert rng.bit_generator.state == state
