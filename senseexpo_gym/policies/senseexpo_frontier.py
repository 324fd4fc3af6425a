"""SenseExpo goal selection (the paper's Algorithm 1): frontiers between observed free and predicted uncertain cells.

Algorithm 1, as implemented here:

1. Classify the fused predicted map with the paper's thresholds: free ``p < 0.10``, uncertain
   ``0.10 <= p <= 0.90``, obstacle ``p > 0.90``.
2. Frontier points ``F`` = observed FREE cells with a 4-neighbour that is predicted uncertain
   (``free_region="observed"``, the algorithm's ``BoundaryBetween(ObsFree, PredUnc)``). The
   paper's prose (Fig. 6b) instead takes the boundary of the *predicted* free region;
   ``free_region="predicted"`` selects that reading (goals may then lie in unknown space the
   predictor calls free).
3. Cluster ``F`` with DBSCAN (``eps`` in metres, ``min_samples`` points); DBSCAN noise is dropped.
4. For each cluster ``j``: centroid ``mu_j``, ``size_j`` = its area (points x cell area, m²),
   ``cost_j = ||mu_j - P_t||`` (straight-line metres), utility ``U_j = size_j - w * cost_j``.
5. The goal is the centroid of ``argmax U``. A centroid that is not reachable free space snaps
   to the cluster's reachable member nearest to it; a cluster with no reachable member is
   skipped for the next best.

Termination follows the paper's text, not the algorithm's early return: exploration ends only
when no frontier remains on the *observed* map. So when ``F`` is empty (or no cluster is
reachable) the same utility runs on the classic observed frontier (FREE next to UNKNOWN) with
``min_samples = 1``, so that every reachable observed frontier is still a candidate; only
when that is empty too does the policy report exploration complete.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from senseexpo_gym.core.frontiers import boundary_mask, frontier_mask
from senseexpo_gym.core.grid import FREE
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.metrics import PRED_FREE_BELOW, PRED_OBSTACLE_ABOVE
from senseexpo_gym.policies.base import ExplorationPolicy, FrontierGoal, PolicyConfig, is_real, snap_goal_cell

FREE_REGIONS = ("observed", "predicted")


@dataclass(frozen=True)
class SenseExpoFrontierConfig(PolicyConfig):
    """Settings of :class:`SenseExpoFrontierPolicy` (plus the shared commitment settings).

    Attributes:
        free_below: predicted probability below which a cell is free (paper: 0.10).
        obstacle_above: predicted probability above which a cell is an obstacle (paper: 0.90).
        free_region: ``"observed"`` (Algorithm 1: observed free cells bound the frontier) or
            ``"predicted"`` (Fig. 6b: the predicted free region does).
        dbscan_eps_m: DBSCAN neighbourhood radius in metres.
        dbscan_min_samples: DBSCAN core-point threshold in points (itself included).
        distance_weight_m2_per_m: ``w`` of ``U = size - w * cost``: square metres of frontier
            area one metre of travel is worth. The paper gives no value; 0.1 did best of
            0.01 / 0.03 / 0.1 / 1.0 on procedural house floors (seeds 0-2, smoothing predictor).
        dbscan_eps_m / dbscan_min_samples: the paper gives no values either; 0.3 m joins
            frontier cells up to 3 cells apart at 0.1 m, and 3 points drop isolated specks.
    """

    free_below: float = PRED_FREE_BELOW
    obstacle_above: float = PRED_OBSTACLE_ABOVE
    free_region: str = "observed"
    dbscan_eps_m: float = 0.3
    dbscan_min_samples: int = 3
    distance_weight_m2_per_m: float = 0.1

    def _check(self, name: str, value: Any) -> str | None:
        if name in ("free_below", "obstacle_above") and not (is_real(value) and 0.0 <= value <= 1.0):
            return "must be a probability in [0, 1]"
        if name == "obstacle_above" and is_real(self.free_below) and value < self.free_below:
            return f"must be >= free_below ({self.free_below})"
        if name == "free_region" and value not in FREE_REGIONS:
            return f"must be one of {FREE_REGIONS}"
        if name == "dbscan_eps_m" and not (is_real(value) and value > 0):
            return "must be a positive number of metres"
        if name == "dbscan_min_samples" and not (isinstance(value, int) and value >= 1):
            return "must be an integer >= 1"
        if name == "distance_weight_m2_per_m" and not (is_real(value) and value >= 0):
            return "must be a finite number >= 0"
        return super()._check(name, value)


@dataclass(frozen=True, eq=False)
class FrontierClusters:
    """DBSCAN clusters of frontier points and their Algorithm-1 scores (metres / square metres)."""

    members_rc: list[np.ndarray]
    centroids_rc: np.ndarray
    sizes_m2: np.ndarray
    costs_m: np.ndarray
    utilities: np.ndarray


class SenseExpoFrontierPolicy(ExplorationPolicy):
    """The paper's goal selection: largest, nearest cluster of observed-free / predicted-uncertain boundary points."""

    name = "senseexpo_frontier"

    def __init__(self, config: SenseExpoFrontierConfig | None = None) -> None:
        super().__init__(config or SenseExpoFrontierConfig())
        self._dbscan = _dbscan_class()  # imported here, so the first goal selection is not charged for it

    # ------------------------------------------------------------------ Algorithm 1
    def frontier_points(self, observed: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        """``BoundaryBetween(ObsFree(M_obs), PredUnc(M_pred))`` as an (H, W) bool mask."""
        cfg = self.config
        uncertain = (predicted >= cfg.free_below) & (predicted <= cfg.obstacle_above)
        return boundary_mask(self._free_region(observed, predicted), uncertain)

    def cluster(self, view: PlannerView, points: np.ndarray, min_samples: int) -> FrontierClusters:
        """DBSCAN the frontier-point mask and score every cluster with ``U = size - w * cost``."""
        cells = np.argwhere(points)
        res = view.resolution_m
        if cells.shape[0] == 0:
            return _no_clusters()
        labels = self._dbscan(eps=self.config.dbscan_eps_m / res, min_samples=min_samples).fit(cells).labels_
        keep = labels >= 0
        if not keep.any():
            return _no_clusters()
        cells, labels = cells[keep], labels[keep]
        count = int(labels.max()) + 1
        sizes = np.bincount(labels, minlength=count).astype(np.float64)
        centroids_rc = np.stack((np.bincount(labels, cells[:, 0], count), np.bincount(labels, cells[:, 1], count)), axis=1) / sizes[:, None]
        order = np.argsort(labels, kind="stable")
        bounds = np.searchsorted(labels[order], np.arange(count + 1))
        members = [cells[order[bounds[k] : bounds[k + 1]]] for k in range(count)]
        # Centroid of cell indices -> world metres of that continuous position's centre.
        centre_x, centre_y = view.cell_centre_m(centroids_rc[:, 0], centroids_rc[:, 1])
        costs = np.hypot(centre_x - view.pose.x_m, centre_y - view.pose.y_m)
        sizes_m2 = sizes * res * res
        utilities = sizes_m2 - self.config.distance_weight_m2_per_m * costs
        return FrontierClusters(members, centroids_rc, sizes_m2, costs, utilities)

    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        standable = self._free_region(view.observed, view.predicted)
        clusters = self.cluster(view, self.frontier_points(view.observed, view.predicted), self.config.dbscan_min_samples)
        goal = _best_reachable(clusters, allowed, standable, "predicted")
        if goal is None:  # no predicted frontier left: fall back to the observed frontier (see module doc)
            clusters = self.cluster(view, frontier_mask(view.observed), min_samples=1)
            goal = _best_reachable(clusters, allowed, view.observed == FREE, "observed")
        return goal

    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        if source == "predicted":
            return self.frontier_points(observed, predicted)
        return frontier_mask(observed)

    def _free_region(self, observed: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        if self.config.free_region == "predicted":
            return predicted < self.config.free_below  # observed free cells are certain (p = 0)
        return observed == FREE


def _best_reachable(clusters: FrontierClusters, allowed: np.ndarray, standable: np.ndarray, source: str) -> FrontierGoal | None:
    """The highest-utility cluster with a reachable goal cell (centroid, or snapped member)."""
    for k in np.argsort(-clusters.utilities, kind="stable"):
        cell = snap_goal_cell(clusters.centroids_rc[k], clusters.members_rc[k], allowed, standable)
        if cell is not None:
            return FrontierGoal(cell_rc=cell, members_rc=clusters.members_rc[k], score=float(clusters.utilities[k]), source=source)
    return None


def _dbscan_class() -> type:
    """scikit-learn's DBSCAN, imported on first use (scikit-learn is slow to import)."""
    from sklearn.cluster import DBSCAN

    return DBSCAN


def _no_clusters() -> FrontierClusters:
    empty = np.zeros(0, dtype=np.float64)
    return FrontierClusters([], np.zeros((0, 2)), empty, empty, empty)
