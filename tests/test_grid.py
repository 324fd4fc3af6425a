"""Tests of core/grid.py on synthetic grids: resampling against a brute-force reference, geometry, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from senseexpo_gym.core.grid import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    OccupancyGrid,
    Pose,
    clearance_cells_map,
    components_containing,
)
from senseexpo_gym.errors import MapContentError, StartPoseError


def random_grid(seed: int, shape=(23, 31), resolution_m=0.05, origin_m=(-1.3, 2.7)) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    cells = rng.choice(np.array([FREE, UNKNOWN, OCCUPIED], dtype=np.uint8), size=shape, p=[0.93, 0.035, 0.035])
    coverage = rng.random(shape) < 0.6
    coverage[0, 0] = True
    cells[0, 0] = FREE
    return OccupancyGrid(cells=cells, resolution_m=resolution_m, origin_m=origin_m, coverage=coverage)


def reference_resample(grid: OccupancyGrid, resolution_m: float) -> np.ndarray:
    """Brute force: each output cell (bottom-left aligned) takes the max code over the input cells its square overlaps.

    The part of an output cell beyond the input counts as UNKNOWN; upsampling takes the
    input cell under the output cell's centre.
    """
    h, w = grid.shape
    r_in = grid.resolution_m
    ratio = resolution_m / r_in
    h_out, w_out = math.ceil(h / ratio - 1e-9), math.ceil(w / ratio - 1e-9)
    out = np.zeros((h_out, w_out), dtype=np.uint8)
    eps = 1e-9
    for ro in range(h_out):
        b_out = h_out - 1 - ro  # bottom-up row index of the output cell
        y0, y1 = b_out * ratio, (b_out + 1) * ratio  # in input-cell units from the bottom edge
        for co in range(w_out):
            x0, x1 = co * ratio, (co + 1) * ratio
            if ratio < 1:
                b_in, c_in = int((y0 + y1) / 2), int((x0 + x1) / 2)
                out[ro, co] = grid.cells[h - 1 - min(b_in, h - 1), min(c_in, w - 1)]
                continue
            rows_b = range(int(math.floor(y0 + eps)), int(math.ceil(y1 - eps)))
            cols = range(int(math.floor(x0 + eps)), int(math.ceil(x1 - eps)))
            best = 0
            for b in rows_b:
                for c in cols:
                    best = max(best, int(UNKNOWN) if (b >= h or c >= w) else int(grid.cells[h - 1 - b, c]))
            out[ro, co] = best
    return out


@pytest.mark.parametrize("ratio", [2.0, 3.0, 2.5, 1.7, 4.2, 0.5, 0.3])
@pytest.mark.parametrize("seed", [0, 1])
def test_resampled_matches_brute_force_reference(ratio, seed):
    grid = random_grid(seed)
    target_m = grid.resolution_m * ratio
    out = grid.resampled(target_m)
    np.testing.assert_array_equal(out.cells, reference_resample(grid, target_m))
    assert out.resolution_m == pytest.approx(target_m)
    assert out.origin_m == grid.origin_m
    # The output covers the input's extent, and by less than one output cell more.
    for out_m, in_m in zip(out.size_m, grid.size_m):
        assert in_m - 1e-9 <= out_m < in_m + target_m + 1e-9


@pytest.mark.parametrize("ratio", [2.0, 2.5, 1.7, 3.3])
def test_downsampling_never_opens_a_wall(ratio):
    """Every corner of every occupied input cell lies in an occupied output cell."""
    grid = random_grid(7, shape=(40, 37))
    out = grid.resampled(grid.resolution_m * ratio)
    rows, cols = np.nonzero(grid.occupied_mask)
    for dr, dc in [(0.01, 0.01), (0.01, 0.99), (0.99, 0.01), (0.99, 0.99)]:
        x, y = grid.cell_to_world(rows + dr, cols + dc)
        r_out, c_out = out.world_to_cell(x, y)
        assert np.all(out.cells[np.floor(r_out).astype(int), np.floor(c_out).astype(int)] == OCCUPIED)


def test_free_output_cell_means_all_overlapped_input_free():
    grid = random_grid(3, shape=(30, 30))
    out = grid.resampled(grid.resolution_m * 3)
    blocks = grid.cells.reshape(10, 3, 10, 3).max(axis=(1, 3))
    np.testing.assert_array_equal(out.cells, blocks)
    assert np.all(out.free_mask == (blocks == FREE))


def test_resampled_coverage_is_free_and_overlaps_input_coverage():
    grid = random_grid(5, shape=(30, 30))
    out = grid.resampled(grid.resolution_m * 3)
    expected = grid.coverage.reshape(10, 3, 10, 3).any(axis=(1, 3)) & out.free_mask
    np.testing.assert_array_equal(out.coverage, expected)
    up = grid.resampled(grid.resolution_m / 2)
    np.testing.assert_array_equal(up.coverage, np.repeat(np.repeat(grid.coverage, 2, axis=0), 2, axis=1))


def test_upsampling_is_nearest_neighbour_and_round_trips():
    grid = random_grid(11)
    up = grid.resampled(grid.resolution_m / 4)
    np.testing.assert_array_equal(up.cells, np.repeat(np.repeat(grid.cells, 4, axis=0), 4, axis=1))
    np.testing.assert_array_equal(up.resampled(grid.resolution_m).cells, grid.cells)


def test_resampled_same_resolution_is_identity_and_bad_resolution_raises():
    grid = random_grid(2)
    assert grid.resampled(grid.resolution_m) is grid
    for bad in (0.0, -0.1, float("nan"), float("inf")):
        with pytest.raises(MapContentError, match="resolution_m"):
            grid.resampled(bad)


def test_world_cell_conversions_follow_the_image_convention():
    cells = np.zeros((4, 6), dtype=np.uint8)
    grid = OccupancyGrid(cells=cells, resolution_m=0.5, origin_m=(10.0, -2.0))
    # Row 0 is the top: the top-left cell's centre is at the largest y.
    assert grid.cell_to_world(0.5, 0.5) == pytest.approx((10.25, -2.0 + 4 * 0.5 - 0.25))
    assert grid.cell_of(10.01, -1.99) == (3, 0)  # just inside the lower-left corner
    assert grid.cell_of(9.99, 0.01) == (-1, -1)  # off the map, beyond the top-left corner
    rows, cols = np.array([0.5, 3.25]), np.array([5.5, 0.0])
    back = grid.world_to_cell(*grid.cell_to_world(rows, cols))
    np.testing.assert_allclose(back, (rows, cols))
    assert grid.size_m == (3.0, 2.0)


def test_validate_pose_reports_off_map_wall_unknown_and_clearance():
    cells = np.zeros((10, 10), dtype=np.uint8)
    cells[:, 0] = OCCUPIED
    cells[0, :] = UNKNOWN
    grid = OccupancyGrid(cells=cells, resolution_m=0.1, name="box")
    with pytest.raises(StartPoseError, match="off the map"):
        grid.validate_pose((2.0, 0.5))
    with pytest.raises(StartPoseError, match="wall"):
        grid.validate_pose((0.05, 0.5))
    with pytest.raises(StartPoseError, match="unknown"):
        grid.validate_pose((0.55, 0.95))
    with pytest.raises(StartPoseError, match="clearance"):
        grid.validate_pose((0.15, 0.5), clearance_m=0.3)
    assert grid.validate_pose((0.55, 0.45, 1.0), clearance_m=0.3) == Pose(0.55, 0.45, 1.0)


def test_clearance_cells_map_measures_distance_to_non_free_cells():
    cells = np.zeros((9, 9), dtype=np.uint8)
    cells[4, 4] = OCCUPIED
    clearance = clearance_cells_map(cells)
    assert clearance[4, 4] == 0
    assert clearance[4, 7] == pytest.approx(3.0, abs=1e-3)
    assert clearance[1, 1] == pytest.approx(math.hypot(3, 3), abs=1e-2)


def test_components_containing_uses_4_connectivity_and_falls_back_to_the_largest():
    mask = np.ones((6, 6), dtype=bool)
    mask[np.arange(6), np.arange(6)] = False  # a one-cell diagonal wall
    upper = np.triu(np.ones((6, 6), dtype=bool), 1)
    np.testing.assert_array_equal(components_containing(mask, [(0, 5)]), upper)
    both = components_containing(mask, [(0, 5), (5, 0)])
    np.testing.assert_array_equal(both, mask)
    mask[5, 0] = False  # now the upper triangle is the largest component
    np.testing.assert_array_equal(components_containing(mask, []), upper)
    assert not components_containing(np.zeros((3, 3), dtype=bool), [(1, 1)]).any()


@pytest.mark.parametrize(
    "cells, coverage, message",
    [
        (np.full((3, 3), OCCUPIED, dtype=np.uint8), None, "no free cell"),
        (np.zeros((3, 3), dtype=np.int32), None, "uint8"),
        (np.full((3, 3), 3, dtype=np.uint8), None, "code 3"),
        (np.zeros((3,), dtype=np.uint8), None, "2-D"),
        (np.zeros((3, 3), dtype=np.uint8), np.zeros((2, 2), dtype=bool), "shape"),
        (np.zeros((3, 3), dtype=np.uint8), np.zeros((3, 3), dtype=bool), "coverage region is empty"),
    ],
)
def test_grid_validation_errors(cells, coverage, message):
    with pytest.raises(MapContentError, match=message):
        OccupancyGrid(cells=cells, resolution_m=0.1, coverage=coverage)


# ---------------------------------------------------------------------- GridFrame: the one place of every conversion
def test_grid_frame_conversions_round_trip_and_match_the_conventions():
    from senseexpo_gym.core.frame import GridFrame

    frame = GridFrame((40, 60), 0.05, (-1.3, 2.7))
    rng = np.random.default_rng(0)
    rows, cols = rng.uniform(0, 40, 200), rng.uniform(0, 60, 200)
    x, y = frame.cell_to_world(rows, cols)
    back_r, back_c = frame.world_to_cell(x, y)
    np.testing.assert_allclose(back_r, rows, atol=1e-9)
    np.testing.assert_allclose(back_c, cols, atol=1e-9)
    assert frame.cell_to_world(40, 0) == pytest.approx((-1.3, 2.7))  # lower-left corner: bottom edge of the last row
    assert frame.cell_of(*frame.cell_centre_m(0, 59)) == (0, 59)  # row 0 is the top
    assert frame.size_m == pytest.approx((3.0, 2.0))
    # normalised goals: (-1, -1) lower-left, (1, 1) upper-right, round trip through the centre of every corner cell
    assert frame.normalised_from_world(-1.3, 2.7) == pytest.approx([-1, -1])
    assert frame.normalised_from_world(1.7, 4.7) == pytest.approx([1, 1])
    assert frame.cell_of(*frame.world_from_normalised(np.array([1.0, 1.0]))) == (0, 59)
    assert frame.cell_of(*frame.world_from_normalised(np.array([-1.0, -1.0]))) == (39, 0)
    for r, c in [(0, 0), (39, 59), (17, 23)]:
        assert frame.cell_of(*frame.world_from_normalised(frame.normalised_from_cell(r, c))) == (r, c)
    assert frame.normalised_from_world(100.0, -100.0) == pytest.approx([1, -1])  # clipped to the map's extent


def test_every_component_shares_the_grid_frame():
    from senseexpo_gym.core.belief import BeliefMap
    from senseexpo_gym.core.frame import GridFrame
    from senseexpo_gym.sensors import Lidar, LidarConfig

    grid = random_grid(3)
    belief = BeliefMap.for_grid(grid)
    lidar = Lidar(LidarConfig(num_beams=8), grid)
    scan = lidar.scan((grid.cell_to_world(0.5, 0.5)), np.random.default_rng(0))
    assert grid.frame == belief.frame == lidar.frame == scan.frame == GridFrame(grid.shape, 0.05, (-1.3, 2.7))
    assert grid.world_to_cell(0.1, 3.0) == grid.frame.world_to_cell(0.1, 3.0)
    assert grid.with_updates(resolution_m=0.1).frame.resolution_m == 0.1  # the frame follows the grid's fields


@pytest.mark.parametrize(("shape", "resolution_m", "origin_m", "problem"), [
    ((0, 5), 0.1, (0, 0), "shape"), ((5, 5), 0.0, (0, 0), "resolution_m"), ((5, 5), 0.1, (math.nan, 0), "origin_m"),
    ((5,), 0.1, (0, 0), "shape"),
])
def test_a_bad_grid_frame_names_the_field(shape, resolution_m, origin_m, problem):
    from senseexpo_gym.core.frame import GridFrame

    with pytest.raises(MapContentError, match=problem):
        GridFrame(shape, resolution_m, origin_m)
