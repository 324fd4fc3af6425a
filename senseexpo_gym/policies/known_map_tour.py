"""The known-map ceiling: a lidar tour planned on the ground truth. Benchmarks only: it reads the map being explored.

How fast could any planner explore a floor with this env's lidar and navigator? This policy knows
the floor. Once per episode it prepares:

1. **Candidates**: the cells of a ``lattice_m`` lattice the robot can reach on the ground truth
   (the navigator's inflated cost map of the true walls).
2. **Targets**: the cells the env's end rule needs observed (the coverage cells and the walls
   beside them: an unobserved wall next to observed free space is a frontier), every one along
   the walls and every ``target_every_cells``-th in both directions inside.
3. **Visibility**: the targets the env's lidar would mark from each candidate on the true map (its
   own beam kernel, :func:`lidar_cells_seen`).

and at every goal it plans the rest of the route anew, so that what the robot saw on the way
counts:

4. **Viewpoints**: a lazy greedy set cover of the targets still unobserved.
5. **Route**: path costs between the robot and the viewpoints and between viewpoints (cached: the
   true map does not change), ordered by the open ATSP (LKH-3, :mod:`senseexpo_gym.policies.tour`)
   and refined on the route objective with each viewpoint's new targets (m²) as its gain.
6. **Goal**: the route's first viewpoint, held until reached, given up, or until every target it
   was chosen for is observed.

When no candidate sees an unobserved target, the env's end rule decides like for every policy (the
nearest open frontier region). It is a ceiling in the practical sense, what a planner that knows
the map reaches with this robot, not a proven optimum (set cover and TSP are solved approximately).
"""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from senseexpo_gym.core import raycast
from senseexpo_gym.core.frontiers import frontier_mask
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.core.scan import BeamCast
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies.base import ExplorationPolicy, FrontierGoal, PolicyConfig, is_real
from senseexpo_gym.policies.path_costs import path_cost_field_m, pooled_cost_weights, pooled_path_costs_m
from senseexpo_gym.policies.tour import open_tour_order, refine_for_gain
from senseexpo_gym.robot.costmap import InflatedCostMap
from senseexpo_gym.sensors.lidar import LidarConfig, beam_offsets_rad

#: The ceiling of every results table, per episode and level the better of these two (name -> config overrides): the
#: next-best-view race on the known map, and the ordered set-cover tour that finishes.
CEILING_VARIANTS: dict[str, dict[str, str]] = {"known_map_tour[greedy]": {"route": "greedy"}, "known_map_tour[tour]": {"route": "tour"}}
#: ``FrontierGoal.source`` of the ceiling's goals (validated against the viewpoint's own targets).
KNOWN_MAP_SOURCE = "known_map"


@dataclass(frozen=True)
class KnownMapTourConfig(PolicyConfig):
    """Settings of :class:`KnownMapTourPolicy`.

    Attributes:
        lattice_m: spacing of the candidate viewpoints (metres).
        target_every_cells: the coverage cells to see are every this-many-th in rows and columns.
        cost_pool_cells: cost-map pooling of the route's path costs (1 = the navigator's own cells).
        finish_weight: the route objective's weight of the route length against the gain-weighted mean arrival.
        route: ``"tour"`` (the ordered set cover above) or ``"greedy"`` (the next-best view on the known map: the candidate
            that sees most unobserved targets per metre of path, the race a perfect greedy planner would run; it keeps
            chasing targets its lidar credit says are visible and the real scan misses, so it may not end by the env's
            rule: the tables take their ends from the tour route).
    """

    lattice_m: float = 1.0
    target_every_cells: int = 2
    cost_pool_cells: int = 2
    finish_weight: float = 2.0
    route: str = "tour"

    def _check(self, name: str, value: Any) -> str | None:
        if name == "lattice_m" and not (is_real(value) and value > 0):
            return "must be a positive number of metres"
        if name in ("target_every_cells", "cost_pool_cells") and not (
                isinstance(value, int) and not isinstance(value, bool) and value >= 1):
            return "must be an integer >= 1"
        if name == "route" and value not in ("tour", "greedy"):
            return "must be 'tour' or 'greedy'"
        if name == "finish_weight" and not (is_real(value) and value >= 0):
            return "must be a finite number >= 0"
        return super()._check(name, value)


class KnownMapTourPolicy(ExplorationPolicy):
    """Drives a set-cover lidar tour planned on the ground truth (see the module docstring). Benchmarks only."""

    name = "known_map_tour"
    reads_prediction = False  # it reads the ground truth
    #: The evaluation loop hands policies that set this the episode's ground truth (:meth:`set_ground_truth`).
    needs_ground_truth = True

    def __init__(self, config: KnownMapTourConfig | None = None) -> None:
        self._truth: OccupancyGrid | None = None
        self._lidar = LidarConfig()
        super().__init__(config or KnownMapTourConfig())

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._prepared = False
        #: Seconds each route plan took this episode.
        self.plan_times_s: list[float] = []

    def set_ground_truth(self, grid: OccupancyGrid, lidar: LidarConfig | None = None) -> None:
        """The map of this episode and the env's lidar (None: the default), after ``env.reset``; a new episode needs its own."""
        if not isinstance(grid, OccupancyGrid):
            raise ConfigError(f"known_map_tour needs the episode's OccupancyGrid, got {type(grid).__name__}")
        if lidar is not None and not isinstance(lidar, LidarConfig):
            raise ConfigError(f"known_map_tour's lidar must be a LidarConfig, got {type(lidar).__name__}")
        self._truth = grid
        self._lidar = lidar or LidarConfig()
        self._prepared = False

    # ------------------------------------------------------------------ the ExplorationPolicy hooks
    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        if self._truth is None:
            raise ConfigError("known_map_tour reads the ground truth: call set_ground_truth(env.unwrapped.grid) after env.reset "
                              "(the evaluation loop does)")
        if self._truth.shape != view.shape:
            raise ConfigError(f"known_map_tour's ground truth has shape {self._truth.shape}, the env's map {view.shape}: "
                              "set_ground_truth was given another episode's map")
        if not self._prepared:
            self._prepare(view)
        start = time.perf_counter()
        goal = self._plan(view, allowed)
        self.plan_times_s.append(time.perf_counter() - start)
        return goal

    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        return frontier_mask(observed)

    def _goal_still_valid(self, view: PlannerView, goal: FrontierGoal) -> bool:
        if goal.source != KNOWN_MAP_SOURCE:
            return super()._goal_still_valid(view, goal)
        r, c = goal.cell_rc
        targets = goal.members_rc
        return bool(np.isfinite(view.cost_weights[r, c])) and bool((view.observed[targets[:, 0], targets[:, 1]] == UNKNOWN).any())

    # ------------------------------------------------------------------ planning
    def _prepare(self, view: PlannerView) -> None:
        """Candidates, targets and what the lidar sees of them from each candidate (steps 1-3 of the module docstring)."""
        cfg = self.config
        grid = self._truth
        res = view.resolution_m
        walls = np.where(grid.cells == FREE, FREE, OCCUPIED).astype(np.uint8)  # outside the building is wall here
        costmap = InflatedCostMap(grid.shape, res, view.robot_radius_m)
        costmap.full_update(walls)
        step = max(int(round(cfg.lattice_m / res)), 1)
        lattice = np.zeros(grid.shape, dtype=bool)
        lattice[step // 2 :: step, step // 2 :: step] = True
        self._candidates = np.argwhere(lattice & np.isfinite(path_cost_field_m(costmap.weights, view.robot_cell, res)))
        wanted = _frontier_ending_cells(grid)
        target_mask = np.zeros(grid.shape, dtype=bool)
        every = cfg.target_every_cells
        target_mask[::every, ::every] = wanted[::every, ::every]
        interior = cv2.erode((grid.cells == FREE).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        target_mask |= wanted & ~interior  # every cell along the walls: a missed one there leaves a frontier
        self._targets = np.argwhere(target_mask)
        target_id = np.full(grid.shape, -1, dtype=np.int32)
        target_id[self._targets[:, 0], self._targets[:, 1]] = np.arange(len(self._targets))
        flat_ids = target_id.ravel()
        self._seen_by = [ids[ids >= 0] for ids in (flat_ids[cells] for cells in lidar_cells_seen(grid, self._lidar, self._candidates))]
        self._pool = cfg.cost_pool_cells
        self._pooled = pooled_cost_weights(costmap.weights, self._pool)
        self._cost_rows: dict[int, np.ndarray] = {}
        self._prepared = True

    def _plan(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        """Cover the unobserved targets, order the cover, and return its first viewpoint (steps 4-6 of the module docstring)."""
        targets = self._targets
        unobserved = view.observed[targets[:, 0], targets[:, 1]] == UNKNOWN
        ok = allowed[self._candidates[:, 0], self._candidates[:, 1]]
        if self.config.route == "greedy":
            return self._best_view(view, unobserved, ok)
        chosen, fresh = _greedy_cover([ids if ok[i] else ids[:0] for i, ids in enumerate(self._seen_by)], ~unobserved)
        if not chosen:
            return None
        res = view.resolution_m
        cells = self._candidates[chosen]
        n = len(chosen)
        costs = np.zeros((n + 1, n + 1))
        costs[0, 1:] = costs[1:, 0] = pooled_path_costs_m(self._pooled, self._pool, res, view.robot_cell, cells)
        for i, index in enumerate(chosen, start=1):
            costs[i, 1:] = self._cost_row(index, res)[chosen]
        np.fill_diagonal(costs, 0.0)
        gains = np.concatenate(([0.0], [len(ids) * res**2 for ids in fresh]))
        order = open_tour_order(costs)
        order = refine_for_gain(costs, order, gains, self.config.finish_weight)
        first = int(order[0]) - 1
        r, c = cells[first]
        return FrontierGoal(cell_rc=(int(r), int(c)), members_rc=targets[fresh[first]], score=0.0, source=KNOWN_MAP_SOURCE)

    def _best_view(self, view: PlannerView, unobserved: np.ndarray, ok: np.ndarray) -> FrontierGoal | None:
        """The candidate that sees most unobserved targets per metre of path (legs under 1 m count as 1 m)."""
        gains = np.array([np.count_nonzero(unobserved[ids]) if ok[i] else 0 for i, ids in enumerate(self._seen_by)], dtype=np.float64)
        if not gains.any():
            return None
        costs = pooled_path_costs_m(self._pooled, self._pool, view.resolution_m, view.robot_cell, self._candidates)
        score = np.where(np.isfinite(costs) & (gains > 0), gains / np.maximum(costs, 1.0), -1.0)
        best = int(np.argmax(score))
        if score[best] <= 0:
            return None
        ids = self._seen_by[best]
        r, c = self._candidates[best]
        return FrontierGoal(cell_rc=(int(r), int(c)), members_rc=self._targets[ids[unobserved[ids]]], score=float(score[best]),
                            source=KNOWN_MAP_SOURCE)

    def _cost_row(self, index: int, resolution_m: float) -> np.ndarray:
        """Path metres on the true map from candidate ``index`` to every candidate (computed once per episode)."""
        row = self._cost_rows.get(index)
        if row is None:
            row = pooled_path_costs_m(self._pooled, self._pool, resolution_m, tuple(self._candidates[index]), self._candidates)
            self._cost_rows[index] = row
        return row


def lidar_cells_seen(grid: OccupancyGrid, lidar: LidarConfig, cells_rc: np.ndarray) -> list[np.ndarray]:
    """Per cell of ``cells_rc``: the flat indices of the cells a noise-free scan from its centre (heading 0) observes.

    The env's own beam kernel (:func:`senseexpo_gym.core.raycast.cast_and_mark_beams`) on the ground truth, so what a
    viewpoint is credited with is what the lidar would mark there (up to the heading's rotation of the beams).
    """
    h, w = grid.shape
    res = grid.resolution_m
    blocking = raycast.padded_blocking_mask(grid.cells)
    offsets = beam_offsets_rad(lidar)
    offset_cos, offset_sin, dropped = np.cos(offsets), np.sin(offsets), np.zeros(len(offsets), dtype=np.bool_)
    observed = np.full((h, w), UNKNOWN, dtype=np.uint8)  # scratch: each scan's cells are reset after it
    predicted = np.zeros((h, w), dtype=np.float32)
    coverage = np.zeros((h, w), dtype=bool)
    buffer = raycast.new_cells_buffer(raycast.new_cells_rows(h, w, len(offsets), lidar.max_range_m / res))
    flat = observed.reshape(-1)
    out = []
    for r, c in np.asarray(cells_rc, dtype=np.int64).reshape(-1, 2).tolist():
        x_m, y_m = grid.frame.cell_to_world(r + 0.5, c + 0.5)
        cast = BeamCast(grid.frame, blocking, Pose(x_m, y_m, 0.0), r + 0.5, c + 0.5, offsets, offset_cos, offset_sin,
                        lidar.max_range_m, dropped)
        stats = raycast.new_stats()
        raycast.cast_and_mark_beams(*cast.geometry_arguments(), observed, predicted, coverage, 0.5, stats, buffer,
                                    *cast.output_arguments())
        seen = buffer[: int(stats[raycast.STAT_NEW_OBSERVED]), 0].copy()
        flat[seen] = UNKNOWN
        out.append(seen)
    return out


def _frontier_ending_cells(grid: OccupancyGrid) -> np.ndarray:
    """(H, W) bool: the cells that must be observed for the env's end rule, the coverage cells and the walls next to them
    (an unobserved wall beside an observed free cell is a frontier too)."""
    coverage = np.asarray(grid.coverage, dtype=bool)
    beside = cv2.dilate(coverage.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return coverage | (beside & (grid.cells != FREE))


def _greedy_cover(seen_by: list[np.ndarray], covered: np.ndarray) -> tuple[list[int], list[np.ndarray]]:
    """Lazy greedy set cover of the targets not ``covered``: candidate indices in the order chosen, and the targets each
    one added (its reason to be chosen)."""
    covered = covered.copy()
    heap = [(-int(np.count_nonzero(~covered[ids])), i) for i, ids in enumerate(seen_by)]
    heap = [item for item in heap if item[0] < 0]
    heapq.heapify(heap)
    chosen, added = [], []
    while heap:
        _, i = heapq.heappop(heap)
        fresh = seen_by[i][~covered[seen_by[i]]]
        if fresh.size == 0:
            continue
        if heap and fresh.size < -heap[0][0]:  # stale count: put it back with the true one
            heapq.heappush(heap, (-fresh.size, i))
            continue
        covered[fresh] = True
        chosen.append(i)
        added.append(fresh)
    return chosen, added
