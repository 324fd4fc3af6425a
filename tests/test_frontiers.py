"""Frontier detection: the mask definition, regions, the incremental tracker and the reachability check."""

from __future__ import annotations

import time

import numpy as np
import pytest

from senseexpo_gym.core.frontiers import FrontierTracker, frontier_mask, frontier_regions, mask_cells_rc
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN
from senseexpo_gym.errors import ConfigError, MapContentError


def reference_frontier(observed: np.ndarray) -> np.ndarray:
    """Loop-by-loop definition: FREE with a 4-neighbour UNKNOWN inside the map."""
    h, w = observed.shape
    out = np.zeros((h, w), bool)
    for r in range(h):
        for c in range(w):
            if observed[r, c] != FREE:
                continue
            for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and observed[rr, cc] == UNKNOWN:
                    out[r, c] = True
    return out


def test_frontier_mask_matches_definition_on_random_maps():
    rng = np.random.default_rng(1)
    for _ in range(20):
        observed = rng.integers(0, 3, size=(17, 23)).astype(np.uint8)
        assert np.array_equal(frontier_mask(observed), reference_frontier(observed))


def test_frontier_mask_ignores_diagonals_and_map_edge():
    observed = np.full((5, 5), FREE, np.uint8)
    observed[2, 2] = UNKNOWN
    mask = frontier_mask(observed)
    assert mask.sum() == 4 and mask[1, 2] and mask[3, 2] and mask[2, 1] and mask[2, 3]
    assert not mask[1, 1]  # diagonal neighbour only
    assert not frontier_mask(np.full((4, 4), FREE, np.uint8)).any()  # the map border is no frontier


def test_frontier_regions_sizes_and_centroids():
    observed = np.full((20, 30), UNKNOWN, np.uint8)
    observed[2:8, 2:8] = FREE  # square room: a ring of 20 frontier cells
    observed[12:14, 20:21] = FREE  # 2 free cells: a tiny region
    regions = frontier_regions(observed, min_size_cells=3)
    assert regions.count == 1
    assert regions.sizes_cells.tolist() == [20]
    np.testing.assert_allclose(regions.centroids_rc[0], [4.5, 4.5])
    assert frontier_regions(observed, min_size_cells=1).count == 2
    members = regions.all_members_rc()
    assert len(members) == 1 and members[0].shape == (20, 2)
    assert np.array_equal(np.sort(members[0], axis=0), np.sort(regions.members_rc(0), axis=0))
    with pytest.raises(ConfigError):
        frontier_regions(observed, min_size_cells=0)


def test_frontier_regions_merge_nearby_fragments():
    observed = np.full((20, 40), OCCUPIED, np.uint8)
    observed[5:15, 2:38] = FREE
    observed[4, 5:10] = UNKNOWN  # fragment A: frontier cells (5, 5..9)
    observed[4, 13:16] = UNKNOWN  # fragment B: (5, 13..15), 4 cells from A
    observed[4, 30:33] = UNKNOWN  # fragment C: far away
    assert frontier_regions(observed, 1).count == 3
    merged = frontier_regions(observed, 1, merge_radius_cells=2)
    assert merged.count == 2
    sizes = sorted(merged.sizes_cells.tolist())
    assert sizes == [3, 8]
    big = int(np.argmax(merged.sizes_cells))
    np.testing.assert_allclose(merged.centroids_rc[big], [5.0, np.mean([5, 6, 7, 8, 9, 13, 14, 15])])
    assert (merged.labels >= 0).sum() == 11 and np.array_equal(merged.labels >= 0, frontier_mask(observed))
    assert frontier_regions(observed, 4, merge_radius_cells=2).count == 1
    with pytest.raises(ConfigError):
        frontier_regions(observed, 1, merge_radius_cells=-1)


@pytest.mark.parametrize("merge_radius_cells", [0, 2])
def test_frontier_regions_equal_a_connected_component_labelling_of_a_real_frontier(kth_floor_observed, merge_radius_cells):
    """Members (row-major), sizes and centroids against scipy's labelling of the (dilated) frontier mask.

    The region order is OpenCV's (its block-based scan), so regions are matched by their first cell."""
    from scipy import ndimage

    observed, _ = kth_floor_observed
    mask = frontier_mask(observed)
    image = ndimage.binary_dilation(mask, structure=disc_structure(merge_radius_cells)) if merge_radius_cells else mask
    labels, count = ndimage.label(image, structure=np.ones((3, 3), bool))  # 8-connected, numbered in raster order
    cells = np.argwhere(mask)
    cell_labels = labels[cells[:, 0], cells[:, 1]]
    expected = [cells[cell_labels == k] for k in range(1, count + 1)]
    expected = [m for m in expected if len(m) >= 3]
    regions = frontier_regions(observed, 3, merge_radius_cells)
    assert regions.count == len(expected) > 3
    region_of_first_cell = {tuple(regions.members_rc(k)[0]): k for k in range(regions.count)}
    for members in expected:
        k = region_of_first_cell[tuple(members[0])]
        assert np.array_equal(regions.members_rc(k), members)  # row-major within a region
        assert regions.sizes_cells[k] == len(members)
        np.testing.assert_allclose(regions.centroids_rc[k], members.mean(axis=0), rtol=0, atol=1e-12)
        assert np.all(regions.labels[members[:, 0], members[:, 1]] == k)
    assert (regions.labels >= 0).sum() == sum(len(m) for m in expected)
    assert np.array_equal(mask_cells_rc(mask), cells) and mask_cells_rc(mask[5:-7, 3:-2]).tolist() == np.argwhere(mask[5:-7, 3:-2]).tolist()


def disc_structure(radius_cells: int) -> np.ndarray:
    """OpenCV's MORPH_ELLIPSE structuring element of side 2r + 1, as a bool array."""
    import cv2

    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius_cells + 1, 2 * radius_cells + 1)).astype(bool)


def test_bad_observed_maps_raise_library_errors():
    with pytest.raises(MapContentError, match="uint8"):
        frontier_mask(np.zeros((4, 4), np.int64))
    with pytest.raises(MapContentError, match="2-D"):
        frontier_mask(np.zeros(4, np.uint8))
    tracker = FrontierTracker((4, 4))
    with pytest.raises(MapContentError, match="shape"):
        tracker.update(np.zeros((5, 4), np.uint8), (0, 1, 0, 1))
    with pytest.raises(ConfigError, match="window"):
        tracker.update(np.zeros((4, 4), np.uint8), "everything")


def test_tracker_equals_full_recount_after_many_random_window_updates():
    rng = np.random.default_rng(7)
    observed = np.full((60, 80), UNKNOWN, np.uint8)
    tracker = FrontierTracker(observed.shape)
    tracker.reset(observed)
    for _ in range(400):
        r0, c0 = rng.integers(-5, 60), rng.integers(-5, 80)
        r1, c1 = r0 + rng.integers(0, 12), c0 + rng.integers(0, 12)
        rows, cols = slice(max(r0, 0), max(r1, 0)), slice(max(c0, 0), max(c1, 0))
        patch = observed[rows, cols]
        # Only unknown cells change, as in the belief update (plus occasional arbitrary edits).
        new = rng.choice(np.array([FREE, OCCUPIED], np.uint8), size=patch.shape, p=[0.8, 0.2])
        patch[...] = np.where(patch == UNKNOWN, new, patch) if rng.random() < 0.9 else rng.integers(0, 3, patch.shape)
        tracker.update(observed, (r0, r1, c0, c1))
        full = frontier_mask(observed)
        assert tracker.count == int(full.sum())
    assert np.array_equal(tracker.mask, frontier_mask(observed))
    assert tracker.update(observed, None) == int(frontier_mask(observed).sum())


def test_tracker_update_costs_far_less_than_a_full_pass(kth_floor_observed):
    observed, window = kth_floor_observed
    tracker = FrontierTracker(observed.shape)
    tracker.reset(observed)

    def best_of(fn, repeats=15):
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        return min(times)

    incremental = best_of(lambda: tracker.update(observed, window))
    full = best_of(lambda: int(frontier_mask(observed).sum()))
    assert tracker.count == int(frontier_mask(observed).sum())
    assert incremental * 5 < full, f"incremental {incremental * 1e3:.3f} ms vs full pass {full * 1e3:.3f} ms"


@pytest.fixture(scope="module")
def kth_floor_observed(data_root):
    """A KTH test floor at 0.1 m, observed in a 20 m disc around its centre, and a 6 m scan window."""
    occ = np.load(data_root / "kth" / "grids" / "50015847" / "occ_map.npy")
    gt = np.where(occ[::2, ::2] == 0, OCCUPIED, FREE).astype(np.uint8)
    h, w = gt.shape
    rr, cc = np.ogrid[:h, :w]
    disc = (rr - h // 2) ** 2 + (cc - w // 2) ** 2 <= 200**2
    observed = np.where(disc, gt, UNKNOWN).astype(np.uint8)
    return observed, (h // 2 - 30, h // 2 + 30, w // 2 - 30, w // 2 + 30)


