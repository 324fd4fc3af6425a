"""DBSCAN of grid cells, with the labels scikit-learn's ``DBSCAN`` gives, about twenty times faster.

The SenseExpo planner clusters a few thousand frontier cells per goal selection. scikit-learn
spends most of that time on its generic neighbour search (a tree, joblib), which dominates the
selection on a large floor. Here the points are integer cells, so the neighbourhood of a cell
is a fixed stencil of offsets: the ``(dr, dc)`` with ``sqrt(dr**2 + dc**2) <= eps`` (the same
Euclidean test). Cells are looked up through an index grid over their bounding box.

The labelling is scikit-learn's own procedure (``sklearn/cluster/_dbscan_inner.pyx``): points
in the order given; each core point not yet labelled starts the next cluster, expanded
depth-first through core points before the next cluster starts, so a border point reachable
from several clusters takes the first. Noise is -1. ``tests/test_senseexpo_planner.py`` checks
the labels against scikit-learn's on real frontiers.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from senseexpo_gym.errors import ConfigError


def neighbourhood_offsets(eps_cells: float) -> np.ndarray:
    """(K, 2) int64 offsets ``(dr, dc)`` of the cells within Euclidean distance ``eps_cells`` (the cell itself included)."""
    reach = int(math.floor(eps_cells))
    offsets = [(dr, dc) for dr in range(-reach, reach + 1) for dc in range(-reach, reach + 1)
               if math.sqrt(dr * dr + dc * dc) <= eps_cells]
    return np.array(offsets, dtype=np.int64).reshape(-1, 2)


def dbscan_cells(cells_rc: np.ndarray, eps_cells: float, min_samples: int) -> np.ndarray:
    """Cluster labels (int64, -1 = noise) of distinct integer cells ``(N, 2)``, as ``sklearn.cluster.DBSCAN(eps_cells,
    min_samples=min_samples).fit(cells_rc).labels_`` (``min_samples`` counts the point itself)."""
    cells = np.asarray(cells_rc)
    if cells.ndim != 2 or cells.shape[1] != 2 or not np.issubdtype(cells.dtype, np.integer):
        raise ConfigError(f"dbscan_cells needs an (N, 2) integer array of cells, got {cells.dtype} {cells.shape}")
    if not (math.isfinite(eps_cells) and eps_cells > 0):
        raise ConfigError(f"dbscan_cells eps_cells must be a positive number, got {eps_cells!r}")
    if isinstance(min_samples, bool) or not isinstance(min_samples, (int, np.integer)) or min_samples < 1:
        raise ConfigError(f"dbscan_cells min_samples must be an integer >= 1, got {min_samples!r}")
    if cells.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    cells = cells.astype(np.int64, copy=False)
    offsets = neighbourhood_offsets(float(eps_cells))
    reach = int(np.abs(offsets).max())
    origin = cells.min(axis=0) - reach
    shape = cells.max(axis=0) - origin + reach + 1
    index = np.full((int(shape[0]), int(shape[1])), -1, dtype=np.int64)
    local = cells - origin
    index[local[:, 0], local[:, 1]] = np.arange(cells.shape[0])
    if np.count_nonzero(index >= 0) != cells.shape[0]:
        raise ConfigError("dbscan_cells needs distinct cells; some appear twice")
    return _label(local, index, offsets, int(min_samples))


@numba.njit(cache=True, nogil=True)
def _label(local, index, offsets, min_samples):  # pragma: no cover - compiled
    """scikit-learn's DBSCAN labelling with the neighbours read off the index grid (see the module docstring)."""
    n = local.shape[0]
    k = offsets.shape[0]
    is_core = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        count = 0
        for m in range(k):
            if index[local[i, 0] + offsets[m, 0], local[i, 1] + offsets[m, 1]] >= 0:
                count += 1
        is_core[i] = count >= min_samples
    labels = np.full(n, -1, dtype=np.int64)
    stack = np.empty(n * k + 1, dtype=np.int64)
    label = 0
    for seed in range(n):
        if labels[seed] != -1 or not is_core[seed]:
            continue
        top = 0
        i = seed
        while True:
            if labels[i] == -1:
                labels[i] = label
                if is_core[i]:
                    for m in range(k):
                        v = index[local[i, 0] + offsets[m, 0], local[i, 1] + offsets[m, 1]]
                        if v >= 0 and labels[v] == -1:
                            stack[top] = v
                            top += 1
            if top == 0:
                break
            top -= 1
            i = stack[top]
        label += 1
    return labels
