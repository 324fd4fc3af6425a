"""Frontier clusters kept between steps: only the clusters near newly observed cells are rebuilt.

The tour planner (:mod:`senseexpo_gym.policies.senseexpo_tour`) keeps each cluster's viewpoint,
gain and path costs across steps, so its clusters must keep their identity where the map did not
change. :class:`IncrementalFrontierClusters` does what FUEL's incremental frontier structure does
(Zhou et al., RA-L 2021), on the env's classic frontier (observed FREE cells with an UNKNOWN
4-neighbour, :func:`senseexpo_gym.core.frontiers.frontier_mask`, the cells the env's end rule counts):

1. The cells whose observed class changed since the last update are found by comparing with a
   copy of the map the structure keeps.
2. A cluster with a member within ``eps_cells + 1`` of a changed cell is removed: its cells may
   have stopped being frontier, or may now join a new frontier cell within the DBSCAN radius.
3. The frontier is recomputed on the box around the changed cells and the removed clusters; its
   cells that no kept cluster owns are clustered with DBSCAN (``min_samples = 1``: connected
   components under the ``eps_cells`` radius, so every 8-connected frontier region lies in one
   cluster), each cluster wider than ``max_extent_cells`` is split in two across its principal
   axis until none is (one viewpoint can then see a whole cluster), and clusters of fewer than
   ``min_cells`` cells are left out (the env's end rule ignores such specks).

The result equals clustering the whole map from scratch, up to the order of the keys and the
splits of wide clusters (``tests/test_senseexpo_tour.py`` checks the cells).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from senseexpo_gym.core.frontiers import frontier_mask, mask_cells_rc
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies.grid_dbscan import dbscan_cells


@dataclass(eq=False)
class FrontierCluster:
    """One frontier cluster: its cells, bounding box and what the planner attached to it.

    Attributes:
        key: identity, unique within an episode (a rebuilt cluster gets a new key).
        members_rc: (n, 2) int64 (row, col) of its frontier cells.
        box: half-open ``(row0, row1, col0, col1)`` around the members.
        centroid_rc: mean (row, col) of the members.
        viewpoint_rc: the cell the planner would drive to (None until chosen, or when none is allowed).
        gain_m2: expected newly observed area behind the cluster (m²), from the prediction.
        costs_m: path cost in metres from this cluster's viewpoint to other clusters' viewpoints, by key.
        costs_step: the step those costs were computed at (-1 = never).
    """

    key: int
    members_rc: np.ndarray
    box: tuple[int, int, int, int]
    centroid_rc: np.ndarray
    viewpoint_rc: tuple[int, int] | None = None
    gain_m2: float = 0.0
    costs_m: dict[int, float] = field(default_factory=dict)
    costs_step: int = -1

    @property
    def size_cells(self) -> int:
        return int(self.members_rc.shape[0])


class IncrementalFrontierClusters:
    """Frontier clusters of an observed map, updated where it changed (see the module docstring)."""

    def __init__(self, eps_cells: float, max_extent_cells: float, min_cells: int) -> None:
        if not (eps_cells >= 1.0 and np.isfinite(eps_cells)):
            raise ConfigError(f"IncrementalFrontierClusters.eps_cells = {eps_cells!r}: must be >= 1 cell (8-neighbours join)")
        if not max_extent_cells > 0:
            raise ConfigError(f"IncrementalFrontierClusters.max_extent_cells = {max_extent_cells!r}: must be > 0")
        if not (isinstance(min_cells, int) and min_cells >= 1):
            raise ConfigError(f"IncrementalFrontierClusters.min_cells = {min_cells!r}: must be an integer >= 1")
        self.eps_cells = float(eps_cells)
        self.max_extent_cells = float(max_extent_cells)
        self.min_cells = int(min_cells)
        self.reset()

    def reset(self) -> None:
        """Forget every cluster (a new episode or map)."""
        self.clusters: dict[int, FrontierCluster] = {}
        self._owner: np.ndarray | None = None  # (H, W) int64 key of the cluster owning each cell, -1 = none
        self._last_observed: np.ndarray | None = None
        self._next_key = 0

    def update(self, observed: np.ndarray) -> tuple[list[int], list[int]]:
        """Bring the clusters up to date with ``observed``; returns (keys added, keys removed)."""
        observed = np.asarray(observed)
        h, w = observed.shape
        if self._last_observed is None or self._last_observed.shape != observed.shape:
            self.reset()
            self._owner = np.full((h, w), -1, dtype=np.int64)
            self._last_observed = observed.copy()
            return self._rebuild(observed, (0, h, 0, w)), []
        changed = observed != self._last_observed
        rows = np.flatnonzero(changed.any(axis=1))
        if rows.size == 0:
            return [], []
        cols = np.flatnonzero(changed.any(axis=0))
        reach = int(np.floor(self.eps_cells)) + 1
        r0, r1 = max(int(rows[0]) - reach, 0), min(int(rows[-1]) + 1 + reach, h)
        c0, c1 = max(int(cols[0]) - reach, 0), min(int(cols[-1]) + 1 + reach, w)
        near = cv2.dilate(changed[r0:r1, c0:c1].astype(np.uint8), np.ones((2 * reach + 1, 2 * reach + 1), np.uint8)).astype(bool)
        removed = []
        box = [max(int(rows[0]) - 1, 0), min(int(rows[-1]) + 2, h), max(int(cols[0]) - 1, 0), min(int(cols[-1]) + 2, w)]
        for key, cluster in self.clusters.items():
            br0, br1, bc0, bc1 = cluster.box
            if br1 <= r0 or br0 >= r1 or bc1 <= c0 or bc0 >= c1:
                continue
            m = cluster.members_rc
            inside = (m[:, 0] >= r0) & (m[:, 0] < r1) & (m[:, 1] >= c0) & (m[:, 1] < c1)
            if inside.any() and near[m[inside, 0] - r0, m[inside, 1] - c0].any():
                removed.append(key)
                box = [min(box[0], br0), max(box[1], br1), min(box[2], bc0), max(box[3], bc1)]
        for key in removed:
            m = self.clusters.pop(key).members_rc
            self._owner[m[:, 0], m[:, 1]] = -1
        self._last_observed[box[0] : box[1], box[2] : box[3]] = observed[box[0] : box[1], box[2] : box[3]]
        # Cells outside the box that changed are farther than 1 cell from any frontier cell's change: none, by construction.
        return self._rebuild(observed, tuple(box)), removed

    def owner_map(self) -> np.ndarray:
        """(H, W) int64: the key of the cluster owning each cell, -1 where none (read-only view)."""
        if self._owner is None:
            raise ConfigError("IncrementalFrontierClusters.owner_map() before the first update()")
        view = self._owner.view()
        view.flags.writeable = False
        return view

    # ------------------------------------------------------------------ internals
    def _rebuild(self, observed: np.ndarray, box: tuple[int, int, int, int]) -> list[int]:
        """Cluster the frontier cells of ``box`` that no cluster owns; returns the new keys."""
        r0, r1, c0, c1 = box
        h, w = observed.shape
        # The frontier test reads 4-neighbours: compute it on the box grown by one cell, then crop.
        g0, g1, h0, h1 = max(r0 - 1, 0), min(r1 + 1, h), max(c0 - 1, 0), min(c1 + 1, w)
        mask = frontier_mask(observed[g0:g1, h0:h1])[r0 - g0 : r0 - g0 + (r1 - r0), c0 - h0 : c0 - h0 + (c1 - c0)]
        mask &= self._owner[r0:r1, c0:c1] < 0
        cells = mask_cells_rc(mask)
        if cells.shape[0] == 0:
            return []
        cells += np.array([r0, c0], dtype=np.int64)
        labels = dbscan_cells(cells, self.eps_cells, 1)
        order = np.argsort(labels, kind="stable")
        bounds = np.searchsorted(labels[order], np.arange(int(labels.max()) + 2))
        added = []
        for k in range(len(bounds) - 1):
            for part in self._split(cells[order[bounds[k] : bounds[k + 1]]]):
                if part.shape[0] >= self.min_cells:
                    added.append(self._add(part))
        return added

    def _split(self, members: np.ndarray) -> list[np.ndarray]:
        """``members`` cut across the principal axis at the median until no part is wider than ``max_extent_cells``."""
        out, todo = [], [members]
        while todo:
            part = todo.pop()
            extent = part.max(axis=0) - part.min(axis=0)
            if part.shape[0] < 2 or float(extent.max()) <= self.max_extent_cells:
                out.append(part)
                continue
            centred = part - part.mean(axis=0)
            _, vectors = np.linalg.eigh(centred.T @ centred)
            projection = centred @ vectors[:, -1]
            cut = np.median(projection)
            low = projection <= cut
            if low.all() or not low.any():  # all on one side (ties): split by order instead
                low = np.arange(part.shape[0]) < part.shape[0] // 2
            todo += [part[~low], part[low]]
        return out

    def _add(self, members: np.ndarray) -> int:
        key = self._next_key
        self._next_key += 1
        box = (int(members[:, 0].min()), int(members[:, 0].max()) + 1, int(members[:, 1].min()), int(members[:, 1].max()) + 1)
        self.clusters[key] = FrontierCluster(key, members, box, members.mean(axis=0))
        self._owner[members[:, 0], members[:, 1]] = key
        return key
