"""SenseExpo tour planner: the whole route over predicted frontier viewpoints, ordered by an ATSP.

The greedy SenseExpo planner picks the best gain per metre of the moment and pays for it at the
end, touring between remnants it skipped. This planner plans the whole route (after FUEL, Zhou
et al. RA-L 2021), with the prediction supplying what a frontier alone cannot see:

1. **Clusters**, kept between steps (:class:`~senseexpo_gym.policies.frontier_clusters.IncrementalFrontierClusters`):
   the env's classic frontier (every cell its end rule counts, so the route covers all the work
   left), DBSCAN-clustered, wide clusters split to at most ``max_cluster_extent_m``.
2. **Gains**: the area predicted free behind each cluster (m²), a geodesic flood from all clusters
   at once through unobserved cells not predicted obstacle, up to ``gain_radius_m``, each cell
   counting ``1 - p``. ``p`` is the env's fused local prediction where one was made and, with
   ``global_gains``, a whole-map tiled prediction elsewhere
   (:class:`~senseexpo_gym.predictors.global_prediction.GlobalPredictionService`), so gains are
   not cut at the window's edge. Without a prediction a cell counts ``unpredicted_free_weight``.
3. **Viewpoints**: per cluster, the reachable observed-free cell within ``viewpoint_radius_m`` of
   its centroid that sees most of the cluster and of the area predicted behind it (line of sight
   through cells neither observed nor predicted obstacle, within the lidar range).
4. **Costs**: path metres between the robot and every viewpoint and between viewpoints, over the
   navigator's cost map pooled ``cost_pool_cells`` x ``cost_pool_cells`` (min, so no passage
   closes). A viewpoint's costs are computed once when it appears, within ``cost_window_m`` of it
   (farther pairs get a lower-bound estimate), and refreshed after ``cost_refresh_steps``.
5. **Route**: the ``max_tour_viewpoints`` viewpoints nearest the robot ordered by the open ATSP
   (LKH-3, :mod:`senseexpo_gym.policies.tour`), then refined for gain: the objective is the
   gain-weighted mean arrival plus ``finish_weight`` x the route length, so a large predicted room
   comes early while a small pocket next to the robot is taken on the way, before the robot
   leaves (going back later would lengthen the route). The goal is the route's first viewpoint.
6. **Replanning** every ``replan_every_steps`` steps when the clusters or the prediction changed;
   the goal changes only when the new route's objective beats the route that keeps the current
   goal first by ``switch_margin`` (a fraction), so the robot does not dither between near-equal
   routes.

When no cluster has an allowed viewpoint, the policy falls back, like every policy, to the
nearest open region of the env's end rule (:class:`~senseexpo_gym.policies.base.ExplorationPolicy`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable

import numba
import numpy as np

from senseexpo_gym.core.belief import PRED_OBSTACLE_ABOVE
from senseexpo_gym.core.frontiers import frontier_mask
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.policies.base import ExplorationPolicy, FrontierGoal, PolicyConfig, is_real
from senseexpo_gym.policies.frontier_clusters import FrontierCluster, IncrementalFrontierClusters
from senseexpo_gym.policies.path_costs import pooled_cost_weights, pooled_path_costs_m
from senseexpo_gym.policies.senseexpo_frontier import flood_gains
from senseexpo_gym.policies.tour import open_tour_order, refine_for_gain, route_objective
from senseexpo_gym.predictors.base import Predictor

#: ``FrontierGoal.source`` of the tour's goals (validated on the classic frontier).
TOUR_SOURCE = "tour"


@dataclass(frozen=True)
class SenseExpoTourConfig(PolicyConfig):
    """Settings of :class:`SenseExpoTourPolicy` (see the module docstring for what each step does).

    Attributes:
        obstacle_above: predicted probability above which an unobserved cell is a wall (it stops the gain flood and sight lines).
        dbscan_eps_m: DBSCAN radius joining frontier cells (metres).
        max_cluster_extent_m: clusters wider than this (metres) are split.
        gain_radius_m: how far behind a frontier (geodesic metres through unobserved cells) its gain counts.
        unpredicted_free_weight: what a never-predicted unobserved cell counts in a gain.
        global_gains: fill the cells the local predictions never reached from a whole-map tiled prediction.
        global_refresh_steps: how old (steps) that whole-map prediction may get before it is recomputed.
        global_window_cells: tile side of the whole-map prediction (the predictor's window).
        viewpoint_radius_m: how far from a cluster's centroid its viewpoint may be (metres).
        viewpoint_lattice_cells: spacing of the candidate viewpoints (cells).
        viewpoint_targets: at most this many sight-line targets per cluster (its cells and the cells behind it).
        cost_pool_cells: cost map pooling for the route's path costs (1 = the navigator's own cells).
        cost_window_m: a viewpoint's costs are searched within this half-width (metres); farther pairs are estimated.
        cost_refresh_steps: recompute a viewpoint's costs when they are this many steps old.
        max_tour_viewpoints: how many viewpoints (nearest the robot by path cost) the ATSP orders.
        finish_weight: weight of the route's length against the gain-weighted mean arrival (both metres).
        lkh_runs: LKH-3 runs per route.
        replan_every_steps: replan at most this often while committed to a goal.
        replan_gain_change: the route is solved again only when its viewpoints changed or a gain moved by more than this
            fraction (of the gain, at least 1 m²); otherwise the previous order is kept.
        switch_margin: switch goal only when the new route's objective is lower by this fraction.
    """

    obstacle_above: float = PRED_OBSTACLE_ABOVE
    dbscan_eps_m: float = 0.3
    max_cluster_extent_m: float = 3.0
    gain_radius_m: float = 8.0
    unpredicted_free_weight: float = 0.5
    global_gains: bool = True
    global_refresh_steps: int = 20
    global_window_cells: int = 256
    viewpoint_radius_m: float = 1.5
    viewpoint_lattice_cells: int = 3
    viewpoint_targets: int = 64
    cost_pool_cells: int = 2
    cost_window_m: float = 20.0
    cost_refresh_steps: int = 100
    max_tour_viewpoints: int = 30
    finish_weight: float = 1.0
    lkh_runs: int = 1
    replan_every_steps: int = 5
    replan_gain_change: float = 0.2
    switch_margin: float = 0.1

    def _check(self, name: str, value: Any) -> str | None:
        if name in ("obstacle_above", "unpredicted_free_weight") and not (is_real(value) and 0.0 <= value <= 1.0):
            return "must be a probability in [0, 1]"
        if name in ("dbscan_eps_m", "max_cluster_extent_m", "gain_radius_m", "viewpoint_radius_m", "cost_window_m") and not (
                is_real(value) and value > 0):
            return "must be a positive number of metres"
        if name in ("global_refresh_steps", "global_window_cells", "viewpoint_lattice_cells", "viewpoint_targets", "cost_pool_cells",
                    "cost_refresh_steps", "max_tour_viewpoints", "lkh_runs", "replan_every_steps") and not (
                isinstance(value, int) and not isinstance(value, bool) and value >= 1):
            return "must be an integer >= 1"
        if name in ("finish_weight", "switch_margin", "replan_gain_change") and not (is_real(value) and value >= 0):
            return "must be a finite number >= 0"
        if name == "global_gains" and not isinstance(value, bool):
            return "must be True or False"
        return super()._check(name, value)


@dataclass(frozen=True, eq=False)
class TourPlan:
    """A route: cluster keys in visiting order, the objective (metres), what planning it took (seconds), and whether
    the route was solved anew (False: nothing changed materially, the previous order was kept)."""

    keys: list[int]
    objective_m: float
    planning_s: float
    replanned: bool


class SenseExpoTourPolicy(ExplorationPolicy):
    """The SenseExpo tour planner (see the module docstring)."""

    name = "senseexpo_tour"

    def __init__(self, config: SenseExpoTourConfig | None = None, predictor: Predictor | None = None) -> None:
        self._predictor = predictor
        super().__init__(config or SenseExpoTourConfig())

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._clusters: IncrementalFrontierClusters | None = None
        self._global = None
        self._gains_prediction_count = -1
        self._flood_owner: np.ndarray | None = None
        self._flood_labels: dict[int, int] = {}
        self._flood_probabilities: np.ndarray | None = None
        self._planned_step = -(10**9)
        self.last_plan: TourPlan | None = None
        self._route_nodes: list[int] = []
        self._route_costs = np.zeros((1, 1))
        self._route_gains = np.zeros(1)
        self._route_signature: dict[int, tuple[int, int]] | None = None
        #: Seconds each replan took this episode (what ``benchmarks/bench_tour.py`` reports).
        self.plan_times_s: list[float] = []

    # ------------------------------------------------------------------ the ExplorationPolicy hooks
    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        plan = self.plan(view, allowed)
        return self._goal_of(plan.keys[0], plan) if plan.keys else None

    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        return frontier_mask(observed)

    def _reconsider_goal(self, view: PlannerView, allowed_fn: Callable[[], np.ndarray]) -> None:
        cfg = self.config
        if view.step - self._planned_step < cfg.replan_every_steps:
            return
        plan = self.plan(view, allowed_fn())
        if not plan.keys or self._goal is None:
            return
        current = self._cluster_of_goal()
        first = self._clusters.clusters[plan.keys[0]]
        if current is not None and first.key == current.key:
            if current.viewpoint_rc != self._goal.cell_rc:
                self._set_goal(self._goal_of(current.key, plan))
            return
        if current is not None and current.key in self._route_nodes:
            kept = [current.key] + [k for k in plan.keys if k != current.key]
            kept_objective = self._objective_of(kept)
            if kept_objective - plan.objective_m <= cfg.switch_margin * abs(kept_objective):
                return
        self._set_goal(self._goal_of(first.key, plan))

    # ------------------------------------------------------------------ planning
    def plan(self, view: PlannerView, allowed: np.ndarray) -> TourPlan:
        """Update clusters, gains, viewpoints and costs, and order the route (see the module docstring)."""
        start = time.perf_counter()
        cfg = self.config
        res = view.resolution_m
        if self._clusters is None:
            self._clusters = IncrementalFrontierClusters(cfg.dbscan_eps_m / res, cfg.max_cluster_extent_m / res,
                                                         view.min_frontier_region_cells)
        added, removed = self._clusters.update(view.observed)
        clusters = self._clusters.clusters
        for cluster in clusters.values():  # forget the costs to clusters that are gone
            for key in removed:
                cluster.costs_m.pop(key, None)
        if added or removed or view.prediction_count != self._gains_prediction_count:
            self._update_gains(view)
            self._gains_prediction_count = view.prediction_count
        pool = self.config.cost_pool_cells
        pooled = pooled_cost_weights(view.cost_weights, pool)
        need_viewpoint = [c for c in clusters.values() if c.viewpoint_rc is None or not allowed[c.viewpoint_rc]]
        if need_viewpoint:
            candidates_ok = allowed & (view.observed == FREE)
            blocks = (view.observed == OCCUPIED) | ((view.observed == UNKNOWN) & (view.predicted > cfg.obstacle_above))
            for cluster in need_viewpoint:
                self._choose_viewpoint(view, cluster, candidates_ok, blocks)
        live = [c for c in clusters.values() if c.viewpoint_rc is not None]
        robot_costs = pooled_path_costs_m(pooled, pool, res, view.robot_cell, [c.viewpoint_rc for c in live])
        reachable = sorted((cost, c.key) for cost, c in zip(robot_costs, live) if np.isfinite(cost))
        nodes = [key for _, key in reachable[: cfg.max_tour_viewpoints]]
        robot_cost = {key: cost for cost, key in reachable}
        gains = np.concatenate(([0.0], [clusters[k].gain_m2 for k in nodes]))
        signature = {k: clusters[k].viewpoint_rc for k in nodes}
        previous = self.last_plan
        if previous is not None and signature == self._route_signature and np.all(
                np.abs(gains - self._route_gains) <= cfg.replan_gain_change * np.maximum(self._route_gains, 1.0)):
            # Nothing changed materially: keep the order, with the robot's current costs.
            self._route_costs[0, 1:] = self._route_costs[1:, 0] = [robot_cost[k] for k in nodes]
            index = {k: i + 1 for i, k in enumerate(nodes)}
            order = np.array([index[k] for k in previous.keys], dtype=np.int64)
            self.last_plan = TourPlan(previous.keys, route_objective(self._route_costs, order, self._route_gains, cfg.finish_weight),
                                      time.perf_counter() - start, replanned=False)
            self._planned_step = view.step
            return self.last_plan
        self._refresh_costs(view, pooled, pool, nodes)
        costs = self._matrix(nodes, robot_cost, view)
        self._route_nodes, self._route_costs, self._route_gains, self._route_signature = nodes, costs, gains, signature
        if nodes:
            order = open_tour_order(costs, runs=cfg.lkh_runs)
            order = refine_for_gain(costs, order, gains, cfg.finish_weight)
            keys = [nodes[i - 1] for i in order]
            objective = route_objective(costs, order, gains, cfg.finish_weight)
        else:
            keys, objective = [], 0.0
        elapsed = time.perf_counter() - start
        self.plan_times_s.append(elapsed)
        self._planned_step = view.step
        self.last_plan = TourPlan(keys, objective, elapsed, replanned=True)
        return self.last_plan

    def _objective_of(self, keys: list[int]) -> float:
        index = {k: i + 1 for i, k in enumerate(self._route_nodes)}
        order = np.array([index[k] for k in keys], dtype=np.int64)
        return route_objective(self._route_costs, order, self._route_gains, self.config.finish_weight)

    def _goal_of(self, key: int, plan: TourPlan) -> FrontierGoal:
        cluster = self._clusters.clusters[key]
        return FrontierGoal(cell_rc=cluster.viewpoint_rc, members_rc=cluster.members_rc, score=-plan.objective_m, source=TOUR_SOURCE)

    def _cluster_of_goal(self) -> FrontierCluster | None:
        """The cluster now holding most of the current goal's members (clusters are rebuilt as the map changes)."""
        owner = self._clusters.owner_map()
        members = self._goal.members_rc
        keys = owner[members[:, 0], members[:, 1]]
        keys = keys[keys >= 0]
        if keys.size == 0:
            return None
        values, counts = np.unique(keys, return_counts=True)
        key = int(values[np.argmax(counts)])
        cluster = self._clusters.clusters.get(key)
        return cluster if cluster is not None and cluster.viewpoint_rc is not None else None

    # ------------------------------------------------------------------ gains
    def _gain_probabilities(self, view: PlannerView) -> tuple[np.ndarray, np.ndarray, bool]:
        """(probabilities, was-predicted mask, whether the mask applies) for the gain flood."""
        predicted = np.ascontiguousarray(view.predicted, dtype=np.float32)
        was = view.was_predicted
        if was is None:
            return predicted, np.ones((1, 1), dtype=bool), False
        service = self._global_service(view)
        if service is None:
            return predicted, np.ascontiguousarray(was, dtype=bool), True
        whole = service.get(view.observed, view.step).mean
        return np.where(was, predicted, whole).astype(np.float32), np.ones((1, 1), dtype=bool), False

    def _global_service(self, view: PlannerView):
        if not self.config.global_gains or self._predictor is None or getattr(self._predictor, "needs_ground_truth", False):
            return None
        if self._global is None:
            from senseexpo_gym.predictors.global_prediction import GlobalPredictionService

            self._global = GlobalPredictionService(self._predictor, window_cells=self.config.global_window_cells,
                                                   refresh_every_steps=self.config.global_refresh_steps, uncertainty="bernoulli")
        return self._global

    def _update_gains(self, view: PlannerView) -> None:
        clusters = list(self._clusters.clusters.values())
        if not clusters:
            self._flood_owner = None
            return
        cfg = self.config
        probabilities, was, use_was = self._gain_probabilities(view)
        observed = np.ascontiguousarray(view.observed)
        w = observed.shape[1]
        seeds = np.concatenate([c.members_rc[:, 0] * w + c.members_rc[:, 1] for c in clusters]).astype(np.int64)
        labels = np.repeat(np.arange(len(clusters), dtype=np.int32), [c.size_cells for c in clusters])
        gains, owner = flood_gains(observed, probabilities, was, use_was, np.float32(cfg.obstacle_above),
                                   np.float32(cfg.unpredicted_free_weight), seeds, labels, len(clusters),
                                   int(round(cfg.gain_radius_m / view.resolution_m)))
        for cluster, gain in zip(clusters, gains):
            cluster.gain_m2 = float(gain) * view.resolution_m**2
        self._flood_owner = owner.reshape(observed.shape)
        self._flood_labels = {c.key: i for i, c in enumerate(clusters)}
        self._flood_probabilities = probabilities

    # ------------------------------------------------------------------ viewpoints
    def _choose_viewpoint(self, view: PlannerView, cluster: FrontierCluster, candidates_ok: np.ndarray, blocks: np.ndarray) -> None:
        """The candidate cell that sees most of the cluster and of the area predicted behind it (None when none is allowed)."""
        cfg = self.config
        res = view.resolution_m
        h, w = view.shape
        radius = int(math.ceil(cfg.viewpoint_radius_m / res))
        cr, cc = (int(round(v)) for v in cluster.centroid_rc)
        step = cfg.viewpoint_lattice_cells
        rows = np.arange(max(cr - radius, 0), min(cr + radius + 1, h), step)
        cols = np.arange(max(cc - radius, 0), min(cc + radius + 1, w), step)
        grid_r, grid_c = np.meshgrid(rows, cols, indexing="ij")
        cand = np.stack((grid_r.ravel(), grid_c.ravel()), axis=1)
        cand = np.vstack([cand, cluster.members_rc])
        near = ((cand - cluster.centroid_rc) ** 2).sum(axis=1) <= radius * radius
        cand = cand[near & candidates_ok[cand[:, 0], cand[:, 1]]]
        if cand.shape[0] == 0:
            cluster.viewpoint_rc = None
            return
        targets, weights = self._sight_targets(view, cluster)
        scores = _visible_weight(blocks, cand.astype(np.int64), targets, weights, view.sensor_range_m / res)
        # Ties (e.g. nothing visible) go to the candidate nearest the centroid.
        d = np.sqrt(((cand - cluster.centroid_rc) ** 2).sum(axis=1))
        best = int(np.argmax(scores - 1e-6 * d))
        cluster.viewpoint_rc = (int(cand[best, 0]), int(cand[best, 1]))
        cluster.costs_m.clear()
        cluster.costs_step = -1

    def _sight_targets(self, view: PlannerView, cluster: FrontierCluster) -> tuple[np.ndarray, np.ndarray]:
        """Up to ``viewpoint_targets`` cells to see: half from the cluster (weight 1), half from its flood (weight 1 - p)."""
        half = max(self.config.viewpoint_targets // 2, 1)
        members = cluster.members_rc[:: max(cluster.size_cells // half, 1)][:half]
        parts, weights = [members], [np.ones(len(members))]
        owner = self._flood_owner
        label = self._flood_labels.get(cluster.key) if owner is not None else None
        if label is not None:
            flat = np.flatnonzero(owner.ravel() == label)
            flat = flat[:: max(flat.size // half, 1)][:half]
            behind = np.stack(np.divmod(flat, owner.shape[1]), axis=1)
            behind = behind[view.observed[behind[:, 0], behind[:, 1]] == UNKNOWN]
            parts.append(behind)
            weights.append(1.0 - self._flood_probabilities[behind[:, 0], behind[:, 1]].astype(np.float64))
        return np.vstack(parts).astype(np.int64), np.concatenate(weights)

    # ------------------------------------------------------------------ costs
    def _refresh_costs(self, view: PlannerView, pooled: np.ndarray, pool: int, nodes: list[int]) -> None:
        """Give every route node costs to the other route nodes: one windowed search from each node whose costs are
        stale (never computed, viewpoint moved, older than ``cost_refresh_steps``) or lack a node; new ones first."""
        clusters = self._clusters.clusters
        stale_before = view.step - self.config.cost_refresh_steps
        stale = [k for k in nodes if not clusters[k].costs_step > max(stale_before, -1)]
        for key in stale + [k for k in nodes if k not in stale]:
            cluster = clusters[key]
            others = [k for k in nodes if k != key]
            if cluster.costs_step > max(stale_before, -1) and all(k in cluster.costs_m for k in others):
                continue
            found = pooled_path_costs_m(pooled, pool, view.resolution_m, cluster.viewpoint_rc,
                                        [clusters[k].viewpoint_rc for k in others], window_m=self.config.cost_window_m)
            cluster.costs_step = view.step
            for k, cost in zip(others, found):
                cluster.costs_m[k] = clusters[k].costs_m[key] = float(cost)

    def _matrix(self, nodes: list[int], robot_costs: dict[int, float], view: PlannerView) -> np.ndarray:
        """The (n + 1, n + 1) route cost matrix, node 0 the robot; a pair beyond the search window gets a lower bound."""
        clusters = self._clusters.clusters
        n = len(nodes)
        costs = np.zeros((n + 1, n + 1))
        for i, key in enumerate(nodes, start=1):
            costs[0, i] = costs[i, 0] = robot_costs[key]
        res = view.resolution_m
        for i, a in enumerate(nodes, start=1):
            ca = clusters[a]
            for j in range(i + 1, n + 1):
                b = nodes[j - 1]
                cost = ca.costs_m.get(b, np.inf)
                if not np.isfinite(cost):
                    vb = clusters[b].viewpoint_rc
                    straight = math.hypot(ca.viewpoint_rc[0] - vb[0], ca.viewpoint_rc[1] - vb[1]) * res
                    cost = max(straight, abs(costs[0, i] - costs[0, j]), self.config.cost_window_m)
                costs[i, j] = costs[j, i] = cost
        return costs


@numba.njit(cache=True, nogil=True)
def _visible_weight(blocks, candidates, targets, weights, range_cells):  # pragma: no cover - compiled
    """Per candidate: the summed weight of the targets within range whose straight sight line crosses no blocking cell."""
    out = np.zeros(candidates.shape[0])
    for i in range(candidates.shape[0]):
        r0, c0 = candidates[i, 0], candidates[i, 1]
        total = 0.0
        for j in range(targets.shape[0]):
            dr = targets[j, 0] - r0
            dc = targets[j, 1] - c0
            if dr * dr + dc * dc > range_cells * range_cells:
                continue
            n = max(abs(dr), abs(dc))
            clear = True
            for k in range(1, n):
                r = r0 + int(round(dr * k / n))
                c = c0 + int(round(dc * k / n))
                if blocks[r, c]:
                    clear = False
                    break
            if clear:
                total += weights[j]
        out[i] = total
    return out
