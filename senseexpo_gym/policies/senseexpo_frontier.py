"""SenseExpo goal selection: frontiers scored by the predicted map, in two variants.

``variant="prediction_gain"`` (the default) uses the prediction where it pays off in exploration:

1. Frontier cells ``F`` = observed FREE cells with a 4-neighbour that is unobserved and *not
   predicted obstacle* (``p <= obstacle_above``). Every classic frontier counts unless the
   predictor says a wall lies right behind it; cells never predicted (``PlannerView.was_predicted``
   False, prior 0.5) count as open, they are not "predicted uncertain".
2. ``F`` is clustered with DBSCAN (``dbscan_eps_m``, ``dbscan_min_samples``).
3. *Gain* of a cluster: the predicted free area behind it (m²). A geodesic flood from every
   cluster's cells through unobserved, not-predicted-obstacle cells, up to ``gain_radius_m``,
   gives each such cell to the cluster that reaches it first; a cell counts ``1 - p`` (its
   predicted probability of being free) or ``unpredicted_free_weight`` when never predicted.
4. *Cost*: the path cost in metres from the robot to the cluster's goal cell over the
   navigator's cost weights (the cost model every policy uses). The goal cell is the cluster's
   reachable member nearest its centroid.
5. *Utility* ``U = gain / max(cost, min_cost_m)`` (``utility="ratio"``, the default: predicted
   free square metres per metre of travel) or ``U = gain - w * cost`` (``utility="difference"``,
   the paper's form); the goal is the argmax. With the ratio the path search stops once no farther
   cluster can beat the best one (:func:`~senseexpo_gym.policies.path_costs.best_gain_per_cost`),
   so a far cluster does not make it settle the whole floor.
   *Close-out*: when no reachable cluster is predicted to open ``closeout_gain_m2`` or more, the
   prediction has nothing worth a detour left to show. What remains are remnants every explorer
   must visit before the env calls exploration complete, among them the frontiers ``F`` leaves
   out because a wall is predicted behind them; so the goal is then the nearest region of the
   env's rule (:mod:`senseexpo_gym.core.completion`), as nearest frontier would choose, instead
   of a tour by utility that criss-crosses the floor between far specks and never visits those.
   *Leaving an area* (``leave_clear_radius_m``): when the chosen goal lies farther than the radius, a region of the
   env's rule within that many path metres is visited first, so the small pockets a gain race leaves behind (room
   corners beside a door, a frontier with a predicted wall behind it, which ``F`` leaves out) are not a trip back
   at the end. A larger radius trades the race for the finish (``tuning_sensitivity.md``, section ``finish``).
6. *Re-selection*: whenever the prediction updated since the goal was chosen
   (``PlannerView.prediction_count``), all clusters are scored again and the robot switches
   only when the best utility beats the current goal's by ``switch_margin`` (a fraction of the
   current utility's magnitude; hysteresis against dithering); a place given up that way twice
   within ``reselect_tabu_steps`` is then no re-selection candidate (the local prediction changes
   as the robot moves, which could otherwise make it shuttle between two goals for ever).

``variant="algorithm1"`` is the paper's Algorithm 1 as written, for reproduction:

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
   skipped for the next best. Goals are kept until reached, blocked or invalid (no re-selection).

Termination follows the paper's text, not the algorithm's early return: exploration ends only
when no frontier remains on the *observed* map. So when ``F`` is empty (or no cluster is
reachable) the same scoring runs on the classic observed frontier (FREE next to UNKNOWN).
algorithm1 clusters that fallback with ``min_samples = 1`` (every reachable observed frontier
cell is a candidate); prediction_gain with ``dbscan_min_samples``. When that is empty too, the
shared fallback of :class:`~senseexpo_gym.policies.base.ExplorationPolicy` takes over; the env's
rule (:mod:`senseexpo_gym.core.completion`: no frontier region of ``min_frontier_region_cells``
the robot can reach and has not given up) decides when exploration is complete.

Every free parameter of the default variant was tuned on procedural maps and KTH XML training
floors only (``benchmarks/tune_senseexpo.py``; its sensitivity table is in
``docs/results/real_floors/tuning_sensitivity.md``, one section per command), never on the KTH test
floors: when they were chosen (commit f96a7ee) the ratio utility beat the difference form at every
weight tried (1, 2, 4 m²/m), and no one-at-a-time change of the other parameters moved the paired
T80 / T90 ratios by more than their noise.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable

import numba
import numpy as np

from senseexpo_gym.core.belief import PRED_FREE_BELOW, PRED_OBSTACLE_ABOVE
from senseexpo_gym.core.frontiers import boundary_mask, frontier_mask, mask_cells_rc
from senseexpo_gym.core.grid import FREE, UNKNOWN
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.core.completion import snap_goal_cell, snap_goal_cells
from senseexpo_gym.policies.base import (
    OPEN_REGION, ExplorationPolicy, FrontierGoal, PolicyConfig, discs_mask, is_real, nearest_open_frontier_goal)
from senseexpo_gym.policies.grid_dbscan import dbscan_cells
from senseexpo_gym.policies.path_costs import best_gain_per_cost, path_costs_to_m

FREE_REGIONS = ("observed", "predicted")
VARIANTS = ("prediction_gain", "algorithm1")
UTILITIES = ("difference", "ratio")


@dataclass(frozen=True)
class SenseExpoFrontierConfig(PolicyConfig):
    """Settings of :class:`SenseExpoFrontierPolicy` (plus the shared commitment settings).

    Attributes:
        variant: ``"prediction_gain"`` (default: predicted area behind each frontier against path
            cost, re-selected on every prediction) or ``"algorithm1"`` (the paper's Algorithm 1 as written).
        free_below: predicted probability below which a cell is free (paper: 0.10).
        obstacle_above: predicted probability above which a cell is an obstacle (paper: 0.90).
        free_region: algorithm1 only: ``"observed"`` (Algorithm 1: observed free cells bound the
            frontier) or ``"predicted"`` (Fig. 6b: the predicted free region does).
        dbscan_eps_m: DBSCAN neighbourhood radius in metres.
        dbscan_min_samples: DBSCAN core-point threshold in points (itself included).
        distance_weight_m2_per_m: algorithm1's ``w`` of ``U = size - w * cost``: square metres of
            frontier area one metre of travel is worth. The paper gives no value; 0.1 did best of
            0.01 / 0.03 / 0.1 / 1.0 on procedural house floors (seeds 0-2, smoothing predictor).
        dbscan_eps_m / dbscan_min_samples: the paper gives no values either; 0.3 m joins
            frontier cells up to 3 cells apart at 0.1 m, and 3 points drop isolated specks.
        utility: prediction_gain only: ``"difference"`` (``gain - w * cost``) or ``"ratio"``
            (``gain / max(cost, min_cost_m)``).
        gain_weight_m2_per_m: prediction_gain's ``w`` (m² of predicted free area one metre of path is worth).
        gain_radius_m: how far behind a frontier (geodesic metres through unobserved cells) its gain counts.
        unpredicted_free_weight: what a never-predicted unobserved cell counts in the gain (its
            assumed probability of being free).
        min_cost_m: the smallest path cost the ``"ratio"`` utility divides by (metres).
        switch_margin: re-selection switches goal only when the best utility exceeds the current
            goal's by this fraction of its magnitude (0 = always take the best).
        reselect_on_prediction: re-score the goal every time the prediction updates.
        reselect_tabu_steps / reselect_tabu_radius_m / reselect_tabu_after: once re-selection gave
            up goals within this radius (metres) of each other ``reselect_tabu_after`` times within
            ``reselect_tabu_steps`` steps, that place is no re-selection candidate until those
            expire, so a prediction that flickers as the robot moves cannot make it shuttle between
            two goals (one switch back is still allowed).
        closeout_gain_m2: prediction_gain only: when no reachable cluster's predicted gain reaches
            this (m²), go to the nearest frontier region of the env's exploration-complete rule
            instead (0 = never); see *Close-out* in the module docstring. When it was chosen (commit
            fef3296, 6 training episodes) 3 m² left T80 / T90 / T95 unchanged and cut the steps to the
            episode's end from 1.75x to 1.42x nearest frontier's (10 m² cut more, 1.32x, but cost 2.7 %
            at T90); tuning_sensitivity.md's closeout section has the figures at the current code.
        leave_clear_radius_m: prediction_gain only: before heading for a goal farther than this (straight-line metres),
            visit the nearest region of the env's exploration-complete rule within this many path metres (0 = never);
            see *Leaving an area* in the module docstring. When it was chosen (48 episodes: two seeded sets of 8
            training maps, 11 KTH XML training floors and 2 procedural ones in all, seeds 0-2, env predictor
            senseexpo-s-bce) 2 m left T80 about unchanged (0.734 vs 0.729 of nearest frontier's steps), T90 0.891
            vs 0.902, and cut the steps to the end from 1.56x to 1.36x nearest frontier's; 3 m ended about as soon
            (1.34x) at a worse T80 (0.776), 4 m sooner still on one set (1.19x) at T80 0.96.
    """

    variant: str = "prediction_gain"
    free_below: float = PRED_FREE_BELOW
    obstacle_above: float = PRED_OBSTACLE_ABOVE
    free_region: str = "observed"
    dbscan_eps_m: float = 0.3
    dbscan_min_samples: int = 3
    distance_weight_m2_per_m: float = 0.1
    utility: str = "ratio"
    gain_weight_m2_per_m: float = 2.0
    gain_radius_m: float = 8.0
    unpredicted_free_weight: float = 0.5
    min_cost_m: float = 1.0
    switch_margin: float = 0.2
    reselect_on_prediction: bool = True
    reselect_tabu_steps: int = 100
    reselect_tabu_radius_m: float = 2.0
    reselect_tabu_after: int = 2
    closeout_gain_m2: float = 3.0
    leave_clear_radius_m: float = 2.0

    def _check(self, name: str, value: Any) -> str | None:
        if name == "variant" and value not in VARIANTS:
            return f"must be one of {VARIANTS}"
        if name == "utility" and value not in UTILITIES:
            return f"must be one of {UTILITIES}"
        if name in ("free_below", "obstacle_above", "unpredicted_free_weight") and not (is_real(value) and 0.0 <= value <= 1.0):
            return "must be a probability in [0, 1]"
        if name == "obstacle_above" and is_real(self.free_below) and value < self.free_below:
            return f"must be >= free_below ({self.free_below})"
        if name == "free_region" and value not in FREE_REGIONS:
            return f"must be one of {FREE_REGIONS}"
        if name in ("dbscan_eps_m", "gain_radius_m", "min_cost_m") and not (is_real(value) and value > 0):
            return "must be a positive number of metres"
        if name == "dbscan_min_samples" and not (isinstance(value, int) and value >= 1):
            return "must be an integer >= 1"
        if name in ("distance_weight_m2_per_m", "gain_weight_m2_per_m", "switch_margin", "closeout_gain_m2", "leave_clear_radius_m") and not (
                is_real(value) and value >= 0):
            return "must be a finite number >= 0"
        if name == "reselect_tabu_steps" and not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
            return "must be an integer >= 0"
        if name == "reselect_tabu_after" and not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
            return "must be an integer >= 1"
        if name == "reselect_tabu_radius_m" and not (is_real(value) and value >= 0):
            return "must be a finite number of metres >= 0"
        if name == "reselect_on_prediction" and not isinstance(value, bool):
            return "must be True or False"
        return super()._check(name, value)


@dataclass(frozen=True, eq=False)
class FrontierClusters:
    """DBSCAN clusters of frontier points and their scores (metres / square metres).

    ``sizes_m2`` is Algorithm 1's ``size_j`` (points x cell area); ``gains_m2`` the predicted free
    area behind each cluster (prediction_gain only, else zeros); ``costs_m`` straight-line
    (algorithm1) or path (prediction_gain) metres; ``goal_cells`` the snapped goal cell of each
    cluster (prediction_gain only; (-1, -1) when no member is allowed).
    """

    members_rc: list[np.ndarray]
    centroids_rc: np.ndarray
    sizes_m2: np.ndarray
    costs_m: np.ndarray
    utilities: np.ndarray
    gains_m2: np.ndarray | None = None
    goal_cells: np.ndarray | None = None


class SenseExpoFrontierPolicy(ExplorationPolicy):
    """SenseExpo goal selection: clustered frontiers scored with the predicted map (see the module docstring)."""

    name = "senseexpo_frontier"

    def __init__(self, config: SenseExpoFrontierConfig | None = None) -> None:
        super().__init__(config or SenseExpoFrontierConfig())

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._prediction_count_seen = -1
        self._abandoned: list[tuple[float, float, int]] = []  # (x_m, y_m, until step) of goals re-selection gave up

    @property
    def literal(self) -> bool:
        """True for the paper's Algorithm 1 as written."""
        return self.config.variant == "algorithm1"

    # ------------------------------------------------------------------ frontier points
    def frontier_points(self, observed: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        """The variant's frontier cells as an (H, W) bool mask.

        algorithm1: ``BoundaryBetween(ObsFree(M_obs), PredUnc(M_pred))``; prediction_gain: observed
        FREE cells next to an unobserved cell that is not predicted obstacle.
        """
        cfg = self.config
        if self.literal:
            uncertain = (predicted >= cfg.free_below) & (predicted <= cfg.obstacle_above)
            return boundary_mask(self._free_region(observed, predicted), uncertain)
        return boundary_mask(observed == FREE, _open_unknown(observed, predicted, cfg.obstacle_above))

    def cluster(self, view: PlannerView, points: np.ndarray, min_samples: int) -> FrontierClusters:
        """DBSCAN the frontier-point mask and score every cluster with Algorithm 1's ``U = size - w * cost``."""
        found = self._dbscan_clusters(points, view.resolution_m, min_samples)
        if found is None:
            return _no_clusters()
        members, centroids_rc, counts, _, _ = found
        res = view.resolution_m
        # Centroid of cell indices -> world metres of that continuous position's centre.
        centre_x, centre_y = view.cell_centre_m(centroids_rc[:, 0], centroids_rc[:, 1])
        costs = np.hypot(centre_x - view.pose.x_m, centre_y - view.pose.y_m)
        sizes_m2 = counts * res * res
        utilities = sizes_m2 - self.config.distance_weight_m2_per_m * costs
        return FrontierClusters(members, centroids_rc, sizes_m2, costs, utilities)

    def score_by_gain(self, view: PlannerView, points: np.ndarray, min_samples: int, allowed: np.ndarray,
                      standable: np.ndarray, extra_target_rc: tuple[int, int] | None = None) -> tuple[FrontierClusters, float]:
        """Cluster ``points`` and score each cluster by predicted gain against path cost (prediction_gain).

        Returns the clusters and the path cost (metres) to ``extra_target_rc`` (inf when not given or unreachable),
        so re-selection can cost the current goal in the same Dijkstra.
        """
        return self._costed(view, self._clusters_with_gains(view, points, min_samples, allowed, standable), extra_target_rc)

    def _clusters_with_gains(self, view: PlannerView, points: np.ndarray, min_samples: int, allowed: np.ndarray,
                             standable: np.ndarray) -> FrontierClusters:
        """The DBSCAN clusters of ``points`` with their goal cells and gains, not costed yet (costs inf, utilities -inf)."""
        found = self._dbscan_clusters(points, view.resolution_m, min_samples)
        if found is None:
            return _no_clusters()
        members, centroids_rc, counts, grouped_cells, bounds = found
        goal_cells = snap_goal_cells(centroids_rc, grouped_cells, bounds, allowed, standable)
        not_costed = np.full(len(members), np.inf)
        return FrontierClusters(members, centroids_rc, counts * view.resolution_m**2, not_costed, -not_costed,
                                self.gains_m2(view, members), goal_cells)

    def _best_cluster(self, view: PlannerView, clusters: FrontierClusters,
                      extra_target_rc: tuple[int, int] | None) -> tuple[int | None, float, float]:
        """(index of the highest-utility cluster with a goal (None: none reachable), its utility, path cost to ``extra_target_rc``).

        The ratio utility stops its Dijkstra once no farther cluster can beat the best
        (:func:`~senseexpo_gym.policies.path_costs.best_gain_per_cost`, ties to the nearer goal, as the
        utility's tiny cost term breaks them); the difference utility costs every cluster.
        """
        has_goal = np.flatnonzero(clusters.goal_cells[:, 0] >= 0)
        if self.config.utility != "ratio" or len(has_goal) == 0:
            costed, extra_cost = self._costed(view, clusters, extra_target_rc)
            k = int(np.argmax(costed.utilities)) if len(costed.utilities) else 0
            if len(costed.utilities) == 0 or not np.isfinite(costed.utilities[k]):
                return None, -np.inf, extra_cost
            return k, float(costed.utilities[k]), extra_cost
        choice = best_gain_per_cost(view.cost_weights, view.robot_cell, view.resolution_m, clusters.goal_cells[has_goal],
                                    clusters.gains_m2[has_goal], self.config.min_cost_m, also_cost_rc=extra_target_rc)
        if choice is None:
            _, extra_cost = self._costed(view, clusters, extra_target_rc)
            return None, -np.inf, extra_cost
        k = int(has_goal[choice.index])
        return k, float(self.utility(clusters.gains_m2[k : k + 1], np.array([choice.cost_m]))[0]), choice.also_cost_m

    def _costed(self, view: PlannerView, clusters: FrontierClusters,
                extra_target_rc: tuple[int, int] | None) -> tuple[FrontierClusters, float]:
        """``clusters`` with every goal's path cost and utility, and the path cost to ``extra_target_rc`` (inf when not given)."""
        has_goal = clusters.goal_cells[:, 0] >= 0
        targets = clusters.goal_cells[has_goal]
        if extra_target_rc is not None:
            targets = np.vstack([targets, np.asarray(extra_target_rc, dtype=np.int64)[None]])
        costs_all = path_costs_to_m(view.cost_weights, view.robot_cell, view.resolution_m, targets) if len(targets) else np.zeros(0)
        costs = np.full(len(clusters.members_rc), np.inf)
        costs[has_goal] = costs_all[: int(has_goal.sum())]
        extra_cost = float(costs_all[-1]) if extra_target_rc is not None and len(costs_all) else np.inf
        return dataclasses.replace(clusters, costs_m=costs, utilities=self.utility(clusters.gains_m2, costs)), extra_cost

    def utility(self, gains_m2: np.ndarray, costs_m: np.ndarray) -> np.ndarray:
        """prediction_gain's utility of gains (m²) at path costs (m); -inf where the cost is infinite."""
        gains_m2 = np.asarray(gains_m2, dtype=np.float64)
        costs_m = np.asarray(costs_m, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            if self.config.utility == "ratio":  # the tiny cost term breaks ties (e.g. all gains 0) toward the nearer goal
                u = gains_m2 / np.maximum(costs_m, self.config.min_cost_m) - 1e-9 * costs_m
            else:
                u = gains_m2 - self.config.gain_weight_m2_per_m * costs_m
        return np.where(np.isfinite(costs_m), u, -np.inf)

    def gains_m2(self, view: PlannerView, members: list[np.ndarray]) -> np.ndarray:
        """Predicted free area (m²) behind each cluster: the geodesic flood of the module docstring, step 3."""
        cfg = self.config
        observed = np.ascontiguousarray(view.observed)
        predicted = np.ascontiguousarray(view.predicted, dtype=np.float32)
        was_predicted = view.was_predicted
        if was_predicted is None:  # every cell counts 1 - p
            was_predicted = np.ones((1, 1), dtype=bool)
        w = observed.shape[1]
        seeds = np.concatenate([m[:, 0] * w + m[:, 1] for m in members]).astype(np.int64)
        labels = np.repeat(np.arange(len(members), dtype=np.int32), [len(m) for m in members])
        radius_cells = int(round(cfg.gain_radius_m / view.resolution_m))
        # The flood reads "open" (unobserved, p <= obstacle_above) and the weight (1 - p, or the never-predicted
        # weight) of the cells it reaches only, instead of two whole-map arrays.
        gains, _ = flood_gains(observed, predicted, np.ascontiguousarray(was_predicted, dtype=bool), view.was_predicted is not None,
                               np.float32(cfg.obstacle_above), np.float32(cfg.unpredicted_free_weight), seeds, labels,
                               len(members), radius_cells)
        return gains * view.resolution_m**2

    # ------------------------------------------------------------------ goal selection
    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        self._prediction_count_seen = view.prediction_count
        if self.literal:
            return self._select_algorithm1(view, allowed)
        goal, _ = self._select_by_gain(view, allowed, None)
        return goal

    def _select_algorithm1(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        standable = self._free_region(view.observed, view.predicted)
        clusters = self.cluster(view, self.frontier_points(view.observed, view.predicted), self.config.dbscan_min_samples)
        goal = _best_reachable(clusters, allowed, standable, "predicted")
        if goal is None:  # no predicted frontier left: fall back to the observed frontier (see module doc)
            clusters = self.cluster(view, frontier_mask(view.observed), min_samples=1)
            goal = _best_reachable(clusters, allowed, view.observed == FREE, "observed")
        return goal

    def _select_by_gain(self, view: PlannerView, allowed: np.ndarray,
                        current: FrontierGoal | None) -> tuple[FrontierGoal | None, float]:
        """The best goal by gain utility, and the current goal's utility now (-inf when it is no longer a candidate)."""
        standable = view.observed == FREE
        current_utility = -np.inf
        for source, points, min_samples in (
            ("predicted", self.frontier_points(view.observed, view.predicted), self.config.dbscan_min_samples),
            ("observed", None, self.config.dbscan_min_samples),
        ):
            if points is None:  # fallback: the classic observed frontier (see module doc)
                points = frontier_mask(view.observed)
            extra = current.cell_rc if current is not None and current.source == source else None
            clusters = self._clusters_with_gains(view, points, min_samples, allowed, standable)
            if source == "predicted" and self.closing_out(clusters):
                if current is not None:  # re-selection while closing out: keep the goal
                    return None, current_utility
                return nearest_open_frontier_goal(view, allowed, view.min_frontier_region_cells, source=OPEN_REGION), current_utility
            k, utility, extra_cost = self._best_cluster(view, clusters, extra)
            if extra is not None and np.isfinite(extra_cost):
                current_utility = self._current_utility(view, clusters, current, extra_cost)
            if k is not None and source == "predicted" and self.config.leave_clear_radius_m > 0:
                pocket = self._pocket_before_leaving(view, allowed, clusters.goal_cells[k])
                if pocket is not None:
                    return pocket, current_utility
            if k is not None:
                cell = tuple(int(v) for v in clusters.goal_cells[k])
                return FrontierGoal(cell_rc=cell, members_rc=clusters.members_rc[k], score=utility, source=source), current_utility
        return None, current_utility

    def _pocket_before_leaving(self, view: PlannerView, allowed: np.ndarray, goal_rc: np.ndarray) -> FrontierGoal | None:
        """The nearest region of the env's rule within ``leave_clear_radius_m`` path metres when ``goal_rc`` lies farther
        than that (straight line) from the robot, else None (see *Leaving an area* in the module docstring)."""
        radius_m = self.config.leave_clear_radius_m
        robot_r, robot_c = view.robot_cell
        if math.hypot(float(goal_rc[0]) - robot_r, float(goal_rc[1]) - robot_c) * view.resolution_m <= radius_m:
            return None
        return nearest_open_frontier_goal(view, allowed, view.min_frontier_region_cells, source=OPEN_REGION, within_m=radius_m)

    def closing_out(self, clusters: FrontierClusters) -> bool:
        """True when predicted-frontier clusters with a goal exist but none is predicted to open ``closeout_gain_m2``.

        A goal cell is allowed, so reachable: costing the clusters is not needed to tell.
        """
        threshold = self.config.closeout_gain_m2
        if threshold <= 0 or clusters.gains_m2 is None or clusters.goal_cells is None:
            return False
        reachable = clusters.goal_cells[:, 0] >= 0
        return bool(reachable.any()) and float(clusters.gains_m2[reachable].max()) < threshold

    def _current_utility(self, view: PlannerView, clusters: FrontierClusters, current: FrontierGoal, cost_m: float) -> float:
        """The current goal's utility now: the gain of the cluster holding most of its still-frontier members."""
        if not clusters.members_rc:
            return -np.inf
        h, w = view.shape
        label_of = np.full(h * w, -1, dtype=np.int64)
        for k, members in enumerate(clusters.members_rc):
            label_of[members[:, 0] * w + members[:, 1]] = k
        votes = label_of[current.members_rc[:, 0] * w + current.members_rc[:, 1]]
        votes = votes[votes >= 0]
        if votes.size == 0:
            return -np.inf
        k = int(np.bincount(votes).argmax())
        return float(self.utility(clusters.gains_m2[k : k + 1], np.array([cost_m]))[0])

    def _reconsider_goal(self, view: PlannerView, allowed_fn: Callable[[], np.ndarray]) -> None:
        """prediction_gain: when the prediction changed since the goal was chosen, switch if a goal is clearly better."""
        cfg = self.config
        if self.literal or not cfg.reselect_on_prediction or self._goal is None:
            return
        if view.prediction_count == self._prediction_count_seen:
            return
        self._prediction_count_seen = view.prediction_count
        self._abandoned = [(x, y, until) for x, y, until in self._abandoned if until > view.step]
        allowed = allowed_fn()
        radius_m = cfg.reselect_tabu_radius_m
        tabu = [(x, y) for x, y, _ in self._abandoned
                if sum(math.hypot(x - x2, y - y2) <= radius_m for x2, y2, _ in self._abandoned) >= cfg.reselect_tabu_after]
        if tabu:  # places re-selection gave up often lately are no re-selection candidates
            allowed = allowed & ~discs_mask(view, tabu, radius_m)
        best, current_utility = self._select_by_gain(view, allowed, self._goal)
        if best is None or best.cell_rc == self._goal.cell_rc:
            return
        if not np.isfinite(current_utility) or best.score > current_utility + cfg.switch_margin * abs(current_utility):
            self._abandoned.append((*view.cell_centre_m(*self._goal.cell_rc), view.step + cfg.reselect_tabu_steps))
            self._set_goal(best)

    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        if source == "predicted":
            return self.frontier_points(observed, predicted)
        return frontier_mask(observed)

    # ------------------------------------------------------------------ helpers
    def _dbscan_clusters(self, points: np.ndarray, resolution_m: float, min_samples: int):
        """(members, centroids_rc, counts, grouped cells, bounds) of the DBSCAN clusters of a point mask (noise dropped),
        or None; cluster ``k``'s members are ``grouped_cells[bounds[k]:bounds[k + 1]]``."""
        cells = mask_cells_rc(points)
        if cells.shape[0] == 0:
            return None
        labels = dbscan_cells(cells, self.config.dbscan_eps_m / resolution_m, min_samples)
        keep = labels >= 0
        if not keep.any():
            return None
        cells, labels = cells[keep], labels[keep]
        count = int(labels.max()) + 1
        counts = np.bincount(labels, minlength=count).astype(np.float64)
        centroids_rc = np.stack((np.bincount(labels, cells[:, 0], count), np.bincount(labels, cells[:, 1], count)), axis=1) / counts[:, None]
        order = np.argsort(labels, kind="stable")
        bounds = np.searchsorted(labels[order], np.arange(count + 1))
        grouped = cells[order]
        members = [grouped[bounds[k] : bounds[k + 1]] for k in range(count)]
        return members, centroids_rc, counts, grouped, bounds.astype(np.int64)

    def _free_region(self, observed: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        if self.config.free_region == "predicted":
            return predicted < self.config.free_below  # observed free cells are certain (p = 0)
        return observed == FREE


def _open_unknown(observed: np.ndarray, predicted: np.ndarray, obstacle_above: float) -> np.ndarray:
    """Unobserved cells not predicted obstacle: where a frontier may lead (never-predicted cells hold 0.5, so count)."""
    return (observed == UNKNOWN) & (predicted <= obstacle_above)


@numba.njit(cache=True, nogil=True)
def flood_gains(observed, predicted, was_predicted, use_was_predicted, obstacle_above, unpredicted_free_weight,
                seeds, labels, n_labels, radius_cells):  # pragma: no cover - compiled
    """Multi-source 4-connected BFS from the seed cells through the open cells (:func:`_open_unknown`) up to
    ``radius_cells`` steps; each open cell goes to the first label that reaches it and adds its free weight
    (float32 ``1 - p``, or ``unpredicted_free_weight`` where ``use_was_predicted`` and never predicted) to that label's gain.

    Returns (gains per label in cells, float64; the flat (H * W,) int32 label owning each cell, -1 = none; seeds included)."""
    h, w = observed.shape
    owner = np.full(h * w, -1, np.int32)
    dist = np.zeros(h * w, np.int32)
    queue = np.empty(h * w + seeds.shape[0], np.int64)
    gains = np.zeros(n_labels, np.float64)
    head, tail = 0, 0
    for i in range(seeds.shape[0]):
        s = seeds[i]
        if owner[s] < 0:
            owner[s] = labels[i]
            queue[tail] = s
            tail += 1
    flat_observed = observed.ravel()
    flat_predicted = predicted.ravel()
    flat_was_predicted = was_predicted.ravel()
    one = np.float32(1.0)
    while head < tail:
        cell = queue[head]
        head += 1
        d = dist[cell]
        if d >= radius_cells:
            continue
        r, c = cell // w, cell % w
        for k in range(4):
            if k == 0:
                if r == 0:
                    continue
                n = cell - w
            elif k == 1:
                if r == h - 1:
                    continue
                n = cell + w
            elif k == 2:
                if c == 0:
                    continue
                n = cell - 1
            else:
                if c == w - 1:
                    continue
                n = cell + 1
            if owner[n] >= 0 or flat_observed[n] != UNKNOWN or not flat_predicted[n] <= obstacle_above:
                continue
            owner[n] = owner[cell]
            dist[n] = d + 1
            weight = one - flat_predicted[n]
            if use_was_predicted and not flat_was_predicted[n]:
                weight = unpredicted_free_weight
            gains[owner[cell]] += weight
            queue[tail] = n
            tail += 1
    return gains, owner


def _best_reachable(clusters: FrontierClusters, allowed: np.ndarray, standable: np.ndarray, source: str) -> FrontierGoal | None:
    """The highest-utility cluster with a reachable goal cell (centroid, or snapped member)."""
    for k in np.argsort(-clusters.utilities, kind="stable"):
        cell = snap_goal_cell(clusters.centroids_rc[k], clusters.members_rc[k], allowed, standable)
        if cell is not None:
            return FrontierGoal(cell_rc=cell, members_rc=clusters.members_rc[k], score=float(clusters.utilities[k]), source=source)
    return None


def _no_clusters() -> FrontierClusters:
    empty = np.zeros(0, dtype=np.float64)
    return FrontierClusters([], np.zeros((0, 2)), empty, empty, empty, empty, np.zeros((0, 2), np.int64))
