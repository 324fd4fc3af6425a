"""Belief map tests: scan integration against the brute-force reference, wall safety on real floors,
incremental counters vs full recounts, predictor window encoding, prediction fusion, determinism."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from test_lidar import load_kth_floor, random_free_poses, reference_trace

from senseexpo_gym.core.belief import EMPTY_WINDOW, BeliefMap, CellWindow, fuse_newest_prediction
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose
from senseexpo_gym.errors import ConfigError, PredictorError
from senseexpo_gym.sensors import Lidar, LidarConfig

FLOORS = ("50052750", "50010536_PLAN3", "50052752")
THRESHOLD = 0.10


@pytest.fixture(scope="module")
def floors(data_root: Path) -> list[OccupancyGrid]:
    return [load_kth_floor(data_root, floor_id) for floor_id in FLOORS]


def _room_grid() -> OccupancyGrid:
    """A synthetic 60 x 80 room with an inner wall, a pillar, a diagonal one-cell wall and a doorway."""
    cells = np.zeros((60, 80), dtype=np.uint8)
    cells[0, :] = cells[-1, :] = cells[:, 0] = cells[:, -1] = OCCUPIED
    cells[:, 40] = OCCUPIED
    cells[25:31, 40] = FREE  # doorway
    cells[10:14, 15:19] = OCCUPIED  # pillar
    for i in range(15):
        cells[35 + i, 10 + i] = OCCUPIED  # 8-connected diagonal wall
    cells[45:50, 60:70] = UNKNOWN  # unknown ground truth blocks like a wall
    return OccupancyGrid(cells, 0.1, origin_m=(1.5, -2.0))


def _full_recount(belief: BeliefMap, coverage: np.ndarray) -> tuple[int, int, int]:
    observed = belief.observed != UNKNOWN
    predicted_free = belief.predicted < belief.free_probability_threshold
    return int(observed.sum()), int((observed & coverage).sum()), int((predicted_free & coverage).sum())


# ---------------------------------------------------------------------- one scan vs the reference
def test_one_scan_marks_exactly_the_cells_the_reference_visits() -> None:
    grid = _room_grid()
    lidar = Lidar(LidarConfig(num_beams=720, max_range_m=3.0), grid)
    rng = np.random.default_rng(0)
    for pose in random_free_poses(grid, 6, rng):
        belief = BeliefMap.for_grid(grid)
        scan = lidar.scan(pose, rng)
        update = belief.integrate_scan(pose, scan)
        row0, col0 = grid.world_to_cell(pose.x_m, pose.y_m)
        _, hit, end, visited = reference_trace(grid.cells != FREE, row0, col0, scan.directions, 30.0)
        h, w = grid.shape
        on_map = hit & (end[:, 0] >= 0) & (end[:, 0] < h) & (end[:, 1] >= 0) & (end[:, 1] < w)
        hit_cells = np.zeros(grid.shape, dtype=bool)
        hit_cells[end[on_map, 0], end[on_map, 1]] = True
        np.testing.assert_array_equal(belief.observed == FREE, visited)
        np.testing.assert_array_equal(belief.observed == OCCUPIED, hit_cells)
        assert update.newly_observed_cells == visited.sum() + hit_cells.sum()
        assert update.newly_free_cells == visited.sum() and update.newly_occupied_cells == hit_cells.sum()
        # the predicted map is certain on every observed cell, prior elsewhere
        np.testing.assert_array_equal(belief.predicted[visited], 0.0)
        np.testing.assert_array_equal(belief.predicted[hit_cells], 1.0)
        np.testing.assert_array_equal(belief.predicted[belief.observed == UNKNOWN], 0.5)


def test_update_window_is_the_tight_bounding_box_of_the_changed_cells(floors: list[OccupancyGrid]) -> None:
    grid = floors[0]
    lidar = Lidar(LidarConfig(), grid)
    belief = BeliefMap.for_grid(grid)
    rng = np.random.default_rng(2)
    for pose in random_free_poses(grid, 30, rng):
        before_obs, before_pred = belief.observed.copy(), belief.predicted.copy()
        _, update = lidar.scan_into(belief, pose, rng)
        changed = (belief.observed != before_obs) | (belief.predicted != before_pred)
        if not changed.any():
            assert update.window == EMPTY_WINDOW and update.newly_observed_cells == 0
            continue
        rows, cols = np.nonzero(changed)
        assert update.window == CellWindow(rows.min(), rows.max() + 1, cols.min(), cols.max() + 1)
        assert update.newly_observed_cells == int(changed.sum())
        assert update.window.slices == (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))


def test_fused_scan_into_equals_scan_then_integrate(floors: list[OccupancyGrid]) -> None:
    for grid in floors:
        lidar = Lidar(LidarConfig(range_noise_std_m=0.03, dropout_prob=0.15), grid)
        fused, replayed = BeliefMap.for_grid(grid), BeliefMap.for_grid(grid)
        poses = random_free_poses(grid, 25, np.random.default_rng(4))
        rng_a, rng_b = np.random.default_rng(8), np.random.default_rng(8)
        for pose in poses:
            scan_a, update_a = lidar.scan_into(fused, pose, rng_a)
            scan_b = lidar.scan(pose, rng_b)
            update_b = replayed.integrate_scan(pose, scan_b)
            assert update_a == update_b
            for field in ("ranges_m", "hits", "dropped", "end_cells_rc", "directions"):
                np.testing.assert_array_equal(getattr(scan_a, field), getattr(scan_b, field))
        np.testing.assert_array_equal(fused.observed, replayed.observed)
        np.testing.assert_array_equal(fused.predicted, replayed.predicted)


# ---------------------------------------------------------------------- safety and counters on real floors
def test_observed_map_agrees_with_ground_truth_and_counters_match_recounts(floors: list[OccupancyGrid]) -> None:
    """Many noisy scans with dropout, interleaved with fused predictions: never a wall cell marked free."""
    for grid in floors:
        lidar = Lidar(LidarConfig(range_noise_std_m=0.05, dropout_prob=0.3), grid)
        belief = BeliefMap.for_grid(grid)
        rng = np.random.default_rng(12)
        poses = random_free_poses(grid, 80, rng)
        for i, pose in enumerate(poses):
            if i % 2:
                lidar.scan_into(belief, pose, rng)
            else:
                belief.integrate_scan(pose, lidar.scan(pose, rng))
            if i % 10 == 0:
                centre = grid.cell_of(pose.x_m, pose.y_m)
                belief.fuse_prediction(centre, rng.random((64, 64), dtype=np.float32))
        observed = belief.observed
        assert not ((observed == FREE) & (grid.cells != FREE)).any(), "a wall cell was marked free"
        assert not ((observed == OCCUPIED) & (grid.cells == FREE)).any(), "a free cell was marked occupied"
        assert belief.observed_cells > 0.3 * (grid.cells == FREE).sum()
        assert (belief.observed_cells, belief.observed_coverage_cells, belief.predicted_free_coverage_cells) == \
            _full_recount(belief, grid.coverage)
        np.testing.assert_array_equal(belief.predicted[observed == FREE], 0.0)
        np.testing.assert_array_equal(belief.predicted[observed == OCCUPIED], 1.0)


def test_counters_without_coverage_mask_and_reset(floors: list[OccupancyGrid]) -> None:
    grid = floors[0]
    belief = BeliefMap(grid.shape, grid.resolution_m, grid.origin_m)
    lidar = Lidar(LidarConfig(), grid)
    rng = np.random.default_rng(1)
    for pose in random_free_poses(grid, 5, rng):
        lidar.scan_into(belief, pose, rng)
    assert belief.coverage_cells == 0 and belief.observed_coverage_cells == 0
    assert belief.observed_cells == int((belief.observed != UNKNOWN).sum()) > 0
    belief.reset()
    assert belief.observed_cells == 0 and (belief.observed == UNKNOWN).all() and (belief.predicted == 0.5).all()


def test_predicted_free_counter_uses_the_threshold() -> None:
    grid = _room_grid()
    belief = BeliefMap.for_grid(grid, free_probability_threshold=0.6)  # the prior 0.5 already counts as free
    assert belief.predicted_free_coverage_cells == belief.coverage_cells
    belief.fuse_prediction((30, 20), np.full((20, 20), 0.7, dtype=np.float32))
    assert belief.predicted_free_coverage_cells == _full_recount(belief, grid.coverage)[2] < belief.coverage_cells


# ---------------------------------------------------------------------- predictor window encoding
def _reference_cut(layer: np.ndarray, centre_rc: tuple[int, int], side: int, fill) -> np.ndarray:
    """The side x side window of ``layer`` whose cell (side//2, side//2) is ``centre_rc``, ``fill`` off the map."""
    h, w = layer.shape
    rows = np.arange(side) + centre_rc[0] - side // 2
    cols = np.arange(side) + centre_rc[1] - side // 2
    inside = ((rows >= 0) & (rows < h))[:, None] & ((cols >= 0) & (cols < w))[None, :]
    cut = layer[np.clip(rows, 0, h - 1)[:, None], np.clip(cols, 0, w - 1)[None, :]]
    return np.where(inside, cut, fill)


def _reference_window(observed: np.ndarray, centre_rc: tuple[int, int], side: int) -> np.ndarray:
    """Straightforward encoding: cut the window (UNKNOWN off the map), compare codes."""
    window = _reference_cut(observed, centre_rc, side, UNKNOWN)
    return np.stack([window == FREE, window == UNKNOWN, window == OCCUPIED]).astype(np.float32)


@pytest.mark.parametrize("side", [256, 65, 1])
def test_local_window_encoding(floors: list[OccupancyGrid], side: int) -> None:
    grid = floors[0]
    lidar = Lidar(LidarConfig(), grid)
    belief = BeliefMap.for_grid(grid)
    rng = np.random.default_rng(6)
    poses = random_free_poses(grid, 10, rng)
    for pose in poses:
        lidar.scan_into(belief, pose, rng)
    h, w = grid.shape
    buffer = np.full((3, side, side), 7.0, dtype=np.float32)
    centres = [grid.cell_of(p.x_m, p.y_m) for p in poses[:4]] + [(0, 0), (h - 1, w - 1), (-50, 20), (h + 400, w + 400)]
    for centre in centres:
        window = belief.local_window(centre, side)
        assert window.dtype == np.float32 and window.shape == (3, side, side)
        np.testing.assert_array_equal(window.sum(axis=0), 1.0)  # one-hot
        np.testing.assert_array_equal(window, _reference_window(belief.observed, centre, side))
        assert belief.local_window_into(centre, buffer) is buffer
        np.testing.assert_array_equal(buffer, window)
        r, c = centre
        if 0 <= r < h and 0 <= c < w:  # the robot cell sits at (S//2, S//2)
            assert window[int(belief.observed[r, c]), side // 2, side // 2] == 1.0
        predicted = belief.predicted_window(centre, side)
        assert predicted.dtype == np.float32
        np.testing.assert_array_equal(predicted, _reference_cut(belief.predicted, centre, side, np.float32(0.5)))


def test_window_off_the_map_is_uncertain_and_bad_buffers_raise() -> None:
    belief = BeliefMap.for_grid(_room_grid())
    window = belief.local_window((-1000, -1000), 32)
    assert (window[1] == 1.0).all() and (window[0] == 0.0).all() and (window[2] == 0.0).all()
    with pytest.raises(ConfigError, match="float32"):
        belief.local_window_into((5, 5), np.zeros((3, 8, 8)))
    with pytest.raises(ConfigError, match="float32"):
        belief.local_window_into((5, 5), np.zeros((2, 8, 8), dtype=np.float32))
    with pytest.raises(ConfigError, match="side_cells"):
        belief.local_window((5, 5), 0)
    with pytest.raises(ConfigError, match="centre_rc"):
        belief.local_window((5.5, 5), 8)


# ---------------------------------------------------------------------- prediction fusion
def test_fusion_keeps_observed_cells_certain_and_touches_only_the_window(floors: list[OccupancyGrid]) -> None:
    grid = floors[0]
    lidar = Lidar(LidarConfig(), grid)
    belief = BeliefMap.for_grid(grid)
    rng = np.random.default_rng(9)
    pose = random_free_poses(grid, 1, rng)[0]
    lidar.scan_into(belief, pose, rng)
    centre = grid.cell_of(pose.x_m, pose.y_m)
    h, w = grid.shape
    for side, centre_rc in ((256, centre), (100, (5, 5)), (64, (h - 3, w + 10))):
        before_pred, before_obs = belief.predicted.copy(), belief.observed.copy()
        probabilities = rng.random((side, side), dtype=np.float32)
        window = belief.fuse_prediction(centre_rc, probabilities)
        top, left = centre_rc[0] - side // 2, centre_rc[1] - side // 2
        assert window == CellWindow(max(top, 0), min(top + side, h), max(left, 0), min(left + side, w))
        outside = np.ones(grid.shape, dtype=bool)
        outside[window.slices] = False
        np.testing.assert_array_equal(belief.predicted[outside], before_pred[outside])
        np.testing.assert_array_equal(belief.observed, before_obs)
        inside = belief.predicted[window.slices]
        local = probabilities[window.r0 - top : window.r1 - top, window.c0 - left : window.c1 - left]
        unobserved = before_obs[window.slices] == UNKNOWN
        np.testing.assert_array_equal(inside[unobserved], local[unobserved])  # newest prediction wins
        np.testing.assert_array_equal(inside[~unobserved], before_pred[window.slices][~unobserved])
    np.testing.assert_array_equal(belief.predicted[belief.observed == FREE], 0.0)
    np.testing.assert_array_equal(belief.predicted[belief.observed == OCCUPIED], 1.0)
    assert belief.predicted_free_coverage_cells == _full_recount(belief, grid.coverage)[2]
    assert belief.fuse_prediction((-500, -500), np.zeros((8, 8), dtype=np.float32)) == EMPTY_WINDOW


def test_newly_observed_cells_become_certain_over_earlier_predictions() -> None:
    grid = _room_grid()
    belief = BeliefMap.for_grid(grid)
    belief.fuse_prediction((30, 20), np.full((60, 60), 0.05, dtype=np.float32))
    assert belief.predicted_free_coverage_cells == int(grid.coverage[0:60, 0:50].sum())
    lidar = Lidar(LidarConfig(), grid)
    lidar.scan_into(belief, Pose(*grid.cell_to_world(20.5, 20.5), 0.0), np.random.default_rng(0))
    np.testing.assert_array_equal(belief.predicted[belief.observed == FREE], 0.0)
    np.testing.assert_array_equal(belief.predicted[belief.observed == OCCUPIED], 1.0)
    assert belief.predicted_free_coverage_cells == _full_recount(belief, grid.coverage)[2]


def test_fuse_newest_prediction_rule() -> None:
    predicted = np.array([[0.5, 0.0, 1.0, 0.3]], dtype=np.float32)
    observed = np.array([[UNKNOWN, FREE, OCCUPIED, UNKNOWN]], dtype=np.uint8)
    fuse_newest_prediction(predicted, observed, np.array([[0.9, 0.9, 0.1, 0.2]], dtype=np.float32))
    np.testing.assert_array_equal(predicted, np.array([[0.9, 0.0, 1.0, 0.2]], dtype=np.float32))


@pytest.mark.parametrize(
    ("probabilities", "message"),
    [(np.zeros((8, 8)), "float32"), (np.zeros((8, 6), dtype=np.float32), "square"),
     (np.full((8, 8), np.nan, dtype=np.float32), "finite"), (np.full((8, 8), 1.5, dtype=np.float32), r"\[0, 1\]"),
     ([[0.5]], "numpy array")],
)
def test_bad_predictions_raise_predictor_errors(probabilities, message: str) -> None:
    belief = BeliefMap.for_grid(_room_grid())
    with pytest.raises(PredictorError, match=message):
        belief.fuse_prediction((10, 10), probabilities)


# ---------------------------------------------------------------------- inputs and determinism
def test_bad_construction_and_mismatched_scans_raise() -> None:
    grid = _room_grid()
    with pytest.raises(ConfigError, match="shape"):
        BeliefMap((0, 5), 0.1)
    with pytest.raises(ConfigError, match="resolution_m"):
        BeliefMap((5, 5), -0.1)
    with pytest.raises(ConfigError, match="coverage_mask"):
        BeliefMap((5, 5), 0.1, coverage_mask=np.ones((4, 5), dtype=bool))
    with pytest.raises(ConfigError, match="threshold"):
        BeliefMap((5, 5), 0.1, free_probability_threshold=0.0)
    lidar = Lidar(LidarConfig(num_beams=16), grid)
    pose = Pose(*grid.cell_to_world(20.5, 20.5), 0.0)
    scan = lidar.scan(pose, np.random.default_rng(0))
    other = BeliefMap(grid.shape, 0.2, grid.origin_m)
    with pytest.raises(ConfigError, match="frame"):
        other.integrate_scan(pose, scan)
    with pytest.raises(ConfigError, match="frame"):
        lidar.scan_into(other, pose, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="pose"):
        BeliefMap.for_grid(grid).integrate_scan(Pose(pose.x_m + 0.1, pose.y_m, 0.0), scan)
    with pytest.raises(ValueError, match="read-only"):
        BeliefMap.for_grid(grid).observed[0, 0] = FREE


def test_belief_is_deterministic_with_a_seeded_rng(floors: list[OccupancyGrid]) -> None:
    grid = floors[1]
    lidar = Lidar(LidarConfig(range_noise_std_m=0.05, dropout_prob=0.5), grid)
    poses = random_free_poses(grid, 20, np.random.default_rng(3))

    def run(seed: int) -> BeliefMap:
        belief, rng = BeliefMap.for_grid(grid), np.random.default_rng(seed)
        for pose in poses:
            lidar.scan_into(belief, pose, rng)
        return belief

    a, b, c = run(5), run(5), run(6)
    np.testing.assert_array_equal(a.observed, b.observed)
    np.testing.assert_array_equal(a.predicted, b.predicted)
    assert a.observed_cells == b.observed_cells
    assert not np.array_equal(a.observed, c.observed)  # dropout depends on the seed
    assert math.isclose(a.observed_coverage_cells / a.coverage_cells, b.observed_coverage_cells / b.coverage_cells)


# ---------------------------------------------------------------------- the belief-change event
class RecordingSubscriber:
    def __init__(self) -> None:
        self.changes: list[tuple[CellWindow, bool, np.ndarray]] = []

    def on_belief_change(self, change) -> None:
        self.changes.append((change.window, change.observed_changed, change.belief.observed.copy()))


def test_every_scan_and_prediction_is_announced_once_with_its_window(floors):
    grid = floors[0]
    belief = BeliefMap.for_grid(grid)
    first, second = RecordingSubscriber(), RecordingSubscriber()
    belief.subscribe(first)
    belief.subscribe(second)
    lidar = Lidar(LidarConfig(num_beams=180), grid)
    rng = np.random.default_rng(2)
    expected = []
    for pose in random_free_poses(grid, 4, rng):
        before = belief.observed.copy()
        _, update = lidar.scan_into(belief, pose, rng)
        if not update.window.is_empty:
            changed = np.argwhere(before != belief.observed)
            r0, c0 = changed.min(axis=0)
            r1, c1 = changed.max(axis=0) + 1
            assert tuple(update.window) == (r0, r1, c0, c1)  # the window is tight around the changed cells
            expected.append((update.window, True))
        centre = grid.cell_of(pose.x_m, pose.y_m)
        window = belief.fuse_prediction(centre, np.full((64, 64), 0.3, np.float32))
        expected.append((window, False))
    _, repeat = lidar.scan_into(belief, pose, rng)  # the same scan again observes nothing new: no announcement
    assert repeat.window.is_empty
    assert [(w, flag) for w, flag, _ in first.changes] == expected
    assert [(w, flag) for w, flag, _ in second.changes] == expected
    assert np.array_equal(first.changes[-2][2], belief.observed)  # subscribers see the belief after the change


class NewCellsSubscriber:
    """Copies each announcement's new cells (the buffer is reused after the announcement)."""

    def __init__(self) -> None:
        self.new_cells: list[np.ndarray | None] = []

    def on_belief_change(self, change) -> None:
        self.new_cells.append(None if change.new_cells is None else np.array(change.new_cells))


@pytest.mark.parametrize("fused", [True, False], ids=["scan_into", "integrate_scan"])
def test_a_scan_announces_exactly_the_cells_it_observed_first(floors, fused: bool):
    """BeliefChange.new_cells: the flat indices of the cells that went from UNKNOWN to observed, each once; a
    prediction announces None. Subscribers (metrics, overview) touch only these cells after a scan."""
    grid = floors[1]
    belief = BeliefMap.for_grid(grid)
    recorder = NewCellsSubscriber()
    belief.subscribe(recorder)
    lidar = Lidar(LidarConfig(range_noise_std_m=0.02, dropout_prob=0.1), grid)
    rng = np.random.default_rng(5)
    for pose in random_free_poses(grid, 12, rng):
        before = belief.observed.copy()
        if fused:
            _, update = lidar.scan_into(belief, pose, rng)
        else:
            update = belief.integrate_scan(pose, lidar.scan(pose, rng))
        if update.window.is_empty:
            continue
        announced = recorder.new_cells[-1]
        expected = np.flatnonzero(before.reshape(-1) != belief.observed.reshape(-1))
        assert announced.size == update.newly_observed_cells == expected.size
        np.testing.assert_array_equal(np.sort(announced), expected)
        belief.fuse_prediction(grid.cell_of(pose.x_m, pose.y_m), np.full((64, 64), 0.2, np.float32))
        assert recorder.new_cells[-1] is None


def test_a_subscriber_without_the_method_is_refused():
    belief = BeliefMap((4, 4), 0.1)
    with pytest.raises(ConfigError, match="on_belief_change"):
        belief.subscribe(object())
