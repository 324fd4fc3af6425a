"""Candidate goals for a learned goal selector: the frontier clusters a planner would weigh, each with fixed features.

One implementation, read by the frontier-choice env (:mod:`senseexpo_gym.rl.frontier_choice`) and by
a trained selector running in the evaluation loop (:class:`~senseexpo_gym.policies.frontier_choice.FrontierChoicePolicy`),
so both see exactly the same candidates and numbers.

**Which candidates.** From a :class:`~senseexpo_gym.core.planner_view.PlannerView`:

1. SenseExpo's clusters (``source="predicted"``): DBSCAN clusters of the frontier cells whose
   unseen side is not predicted obstacle, scored by :meth:`SenseExpoFrontierPolicy.score_by_gain`
   (predicted free area behind each, path cost, utility), exactly as the default planner scores them.
2. The observed-frontier clusters (``source="observed"``): DBSCAN clusters of the classic frontier
   (observed FREE next to UNKNOWN), the same scoring; a cluster holding any cell of a SenseExpo
   cluster is left out (that one stands for it), so what is left are the frontiers the predictor
   says a wall lies behind.

Only clusters with a goal cell the env allows (reachable, not given up:
:func:`senseexpo_gym.core.completion.goal_cells_allowed`) count. They are ranked by SenseExpo's
utility (ties: the nearer by path cost) and the first ``num_candidates`` fill the slots in that
order, so the filled slots are always a prefix and slot 0 is SenseExpo's own choice.

**When there is none.** When no cluster qualifies, slot 0 is the env's own fallback, the nearest
open frontier region (:func:`senseexpo_gym.policies.base.nearest_open_frontier_goal`,
``source="open_region"``), as every policy falls back to; when there is none of those either, slot
0 is :data:`HOLD`, a goal on the robot's own cell: the env then gives that goal up at once, runs
its exploration-complete check and terminates. So the mask of a non-terminal state is never
all False.

**Features** (:data:`FEATURES`; raw values in :attr:`CandidateSet.features`, in these units):

============================  =======  =====================================================================
``size_m2``                   m²       cluster size: its frontier cells x the cell area (Algorithm 1's size)
``predicted_gain_m2``         m²       predicted unseen free area behind it (SenseExpo's geodesic flood)
``path_cost_m``               m        path cost from the robot to its goal cell over the navigator's weights
``visibility_gain_m2``        m²       MapEx-style gain: the variance summed over the still-unknown cells visible
                                       from the goal cell on the env's whole-map prediction, x the cell area
``straight_line_m``           m        straight-line distance from the robot to the goal cell's centre
``heading_change_rad``        rad      signed turn from the robot's heading to the goal's bearing, in [-pi, pi]
``from_prediction``           0 / 1    1 for a SenseExpo (predicted-frontier) cluster, 0 otherwise
``utility_m2_per_m``          m² / m   SenseExpo's utility (predicted gain per metre of path: the ranking)
============================  =======  =====================================================================

The visibility gain uses :meth:`MapExPolicy.information_gains` (MapEx's 250 rays, hit threshold 0.8)
on ``PlannerView.global_prediction()`` (computed by the env on demand and cached); a view without one
(the benchmark oracle) uses the fused local prediction with its Bernoulli variance ``p (1 - p)``.
``visibility_gain=False`` skips it (the feature is then 0). The network sees
:meth:`CandidateSet.normalised`: ``tanh(raw / scale)`` for the unbounded features, ``raw / scale``
for the bounded ones (heading / pi, the 0/1 flag), zeros in empty slots, float32 (K, F).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from senseexpo_gym.core.completion import goal_cells_allowed
from senseexpo_gym.core.frontiers import frontier_mask
from senseexpo_gym.core.grid import FREE
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.errors import ActionError, ConfigError
from senseexpo_gym.policies.base import OPEN_REGION, FrontierGoal, nearest_open_frontier_goal
from senseexpo_gym.policies.mapex import MapExConfig, MapExPolicy
from senseexpo_gym.policies.senseexpo_frontier import FrontierClusters, SenseExpoFrontierConfig, SenseExpoFrontierPolicy
from senseexpo_gym.predictors.global_prediction import GlobalPrediction

#: ``source`` of the last-resort candidate: a goal on the robot's own cell (see the module docstring).
HOLD = "hold"
#: Sources of the candidates, in the order the module docstring gives them.
SOURCES = ("predicted", "observed", OPEN_REGION, HOLD)
#: Default number of candidate slots K.
DEFAULT_NUM_CANDIDATES = 16
#: Observation keys the candidates add to an env observation.
CANDIDATES_KEY, MASK_KEY = "candidates", "candidate_mask"


@dataclass(frozen=True)
class Feature:
    """One candidate feature: its name, unit, the scale the network sees it in, and whether that saturates (tanh)."""

    name: str
    unit: str
    scale: float
    saturating: bool = True


#: The feature vector of every candidate, in column order (see the module docstring).
FEATURES: tuple[Feature, ...] = (
    Feature("size_m2", "m²", 1.0),
    Feature("predicted_gain_m2", "m²", 20.0),
    Feature("path_cost_m", "m", 20.0),
    Feature("visibility_gain_m2", "m²", 5.0),
    Feature("straight_line_m", "m", 20.0),
    Feature("heading_change_rad", "rad", math.pi, saturating=False),
    Feature("from_prediction", "0/1", 1.0, saturating=False),
    Feature("utility_m2_per_m", "m²/m", 5.0),
)
FEATURE_NAMES = tuple(f.name for f in FEATURES)
_COLUMN = {name: k for k, name in enumerate(FEATURE_NAMES)}


@dataclass(frozen=True, eq=False)
class CandidateSet:
    """Up to K candidate goals in slot order (filled slots first) and their raw features.

    Attributes:
        goal_cells: (K, 2) int64 (row, col) of each slot's goal cell, (-1, -1) in empty slots.
        members: per slot, the (n, 2) frontier cells the goal stands for (None in empty slots).
        sources: per slot, one of :data:`SOURCES` ("" in empty slots).
        features: (K, F) float64 raw features in the units of :data:`FEATURES`, 0 in empty slots.
        mask: (K,) bool, True where a slot holds a candidate.
    """

    goal_cells: np.ndarray
    members: tuple
    sources: tuple
    features: np.ndarray
    mask: np.ndarray

    @property
    def count(self) -> int:
        """How many slots hold a candidate."""
        return int(self.mask.sum())

    @property
    def num_slots(self) -> int:
        return int(self.mask.shape[0])

    def normalised(self) -> np.ndarray:
        """(K, F) float32 features as the network sees them (module docstring), zeros in empty slots."""
        return normalise_features(self.features, self.mask)

    def goal(self, slot: int) -> FrontierGoal:
        """The goal of a filled slot (an :class:`ActionError` naming it when the slot is empty or unknown)."""
        if not (0 <= slot < self.num_slots and self.mask[slot]):
            raise ActionError(f"candidate slot {slot} is empty (masked); valid slots: {np.flatnonzero(self.mask).tolist()}")
        cell = (int(self.goal_cells[slot, 0]), int(self.goal_cells[slot, 1]))
        score = float(self.features[slot, _COLUMN["utility_m2_per_m"]])
        return FrontierGoal(cell_rc=cell, members_rc=self.members[slot], score=score, source=self.sources[slot])

    def observation_entries(self) -> dict[str, np.ndarray]:
        """The observation entries the candidates add: ``candidates`` (K, F) float32 and ``candidate_mask`` (K,) float32 0/1."""
        return {CANDIDATES_KEY: self.normalised(), MASK_KEY: self.mask.astype(np.float32)}


def normalise_features(features: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Raw (K, F) features -> what the network sees: ``tanh(raw / scale)`` or ``raw / scale`` per :data:`FEATURES`, 0 where masked."""
    scales = np.array([f.scale for f in FEATURES])
    saturating = np.array([f.saturating for f in FEATURES])
    scaled = np.asarray(features, dtype=np.float64) / scales[None, :]
    out = np.where(saturating[None, :], np.tanh(scaled), np.clip(scaled, -1.0, 1.0))
    out[~np.asarray(mask, dtype=bool)] = 0.0
    return out.astype(np.float32)


def candidate_spaces(num_candidates: int) -> dict[str, spaces.Box]:
    """The observation entries of :meth:`CandidateSet.observation_entries` as Gymnasium spaces."""
    k, f = int(num_candidates), len(FEATURES)
    return {CANDIDATES_KEY: spaces.Box(-1.0, 1.0, (k, f), np.float32), MASK_KEY: spaces.Box(0.0, 1.0, (k,), np.float32)}


class CandidateBuilder:
    """Builds the :class:`CandidateSet` of a planner view (see the module docstring).

    ``planner`` configures SenseExpo's clustering and scoring (default: the shipped defaults);
    ``mapex`` the visibility gain (MapEx's defaults, reading the env's shared global prediction).
    """

    def __init__(self, num_candidates: int = DEFAULT_NUM_CANDIDATES, visibility_gain: bool = True,
                 planner: SenseExpoFrontierConfig | None = None, mapex: MapExConfig | None = None) -> None:
        if isinstance(num_candidates, bool) or not isinstance(num_candidates, (int, np.integer)) or num_candidates < 1:
            raise ConfigError(f"CandidateBuilder.num_candidates must be an integer >= 1, got {num_candidates!r}")
        planner = planner or SenseExpoFrontierConfig()
        if planner.variant != "prediction_gain":
            raise ConfigError(f"CandidateBuilder.planner.variant = {planner.variant!r}: candidates are scored by the "
                              "'prediction_gain' variant (predicted gain and path cost)")
        self.num_candidates = int(num_candidates)
        self.visibility_gain = bool(visibility_gain)
        self.planner = SenseExpoFrontierPolicy(planner)
        self.mapex = MapExPolicy(None, mapex or MapExConfig(use_env_global_prediction=True))

    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        """The frontier mask a goal of ``source`` stands on, of (possibly cropped) maps (for re-validating a committed goal)."""
        if source == "predicted":
            return self.planner.frontier_points(observed, predicted)
        if source == HOLD:  # never valid: a hold lasts one time step
            return np.zeros(np.shape(observed), dtype=bool)
        return frontier_mask(observed)

    def build(self, view: PlannerView, allowed: np.ndarray | None = None) -> CandidateSet:
        """The candidates of ``view``; ``allowed`` = the cells a goal may take (default: the env's rule)."""
        if allowed is None:
            allowed = goal_cells_allowed(view.cost_weights, view.robot_cell, view.given_up)
        standable = view.observed == FREE
        min_samples = self.planner.config.dbscan_min_samples
        predicted_points = self.planner.frontier_points(view.observed, view.predicted)
        predicted, _ = self.planner.score_by_gain(view, predicted_points, min_samples, allowed, standable)
        observed, _ = self.planner.score_by_gain(view, frontier_mask(view.observed), min_samples, allowed, standable)
        rows = _cluster_rows(predicted, "predicted") + [
            row for row in _cluster_rows(observed, "observed") if not predicted_points[row["members"][:, 0], row["members"][:, 1]].any()]
        rows.sort(key=lambda row: (-row["utility"], row["cost"]))
        rows = rows[: self.num_candidates]
        if not rows:
            rows = [self._fallback_row(view, allowed)]
        return self._assemble(view, rows)

    # ------------------------------------------------------------------ helpers
    def _fallback_row(self, view: PlannerView, allowed: np.ndarray) -> dict:
        """The env's nearest open frontier region, or :data:`HOLD` on the robot's cell when none is left."""
        goal = nearest_open_frontier_goal(view, allowed, view.min_frontier_region_cells, source=OPEN_REGION)
        if goal is None:
            cell = np.asarray(view.robot_cell, dtype=np.int64)
            return {"cell": cell, "members": cell[None, :], "source": HOLD, "size": 0.0, "gain": 0.0, "cost": 0.0, "utility": 0.0}
        cost = -goal.score
        gain = float(self.planner.gains_m2(view, [goal.members_rc])[0])
        return {"cell": np.asarray(goal.cell_rc, dtype=np.int64), "members": goal.members_rc, "source": OPEN_REGION,
                "size": len(goal.members_rc) * view.resolution_m**2, "gain": gain, "cost": cost,
                "utility": float(self.planner.utility(np.array([gain]), np.array([cost]))[0])}

    def _assemble(self, view: PlannerView, rows: list[dict]) -> CandidateSet:
        k, n = self.num_candidates, len(rows)
        goal_cells = np.full((k, 2), -1, dtype=np.int64)
        features = np.zeros((k, len(FEATURES)), dtype=np.float64)
        mask = np.zeros(k, dtype=bool)
        members: list = [None] * k
        sources: list = [""] * k
        for slot, row in enumerate(rows):
            goal_cells[slot] = row["cell"]
            members[slot] = row["members"]
            sources[slot] = row["source"]
            mask[slot] = True
        cells = goal_cells[:n]
        x_m, y_m = view.cell_centre_m(cells[:, 0].astype(np.float64), cells[:, 1].astype(np.float64))
        dx, dy = np.asarray(x_m) - view.pose.x_m, np.asarray(y_m) - view.pose.y_m
        turn = np.arctan2(dy, dx) - view.pose.heading_rad
        turn = (turn + math.pi) % (2 * math.pi) - math.pi
        is_hold = np.array([row["source"] == HOLD for row in rows])
        column = _COLUMN
        features[:n, column["size_m2"]] = [row["size"] for row in rows]
        features[:n, column["predicted_gain_m2"]] = [row["gain"] for row in rows]
        features[:n, column["path_cost_m"]] = [row["cost"] for row in rows]
        features[:n, column["straight_line_m"]] = np.where(is_hold, 0.0, np.hypot(dx, dy))
        features[:n, column["heading_change_rad"]] = np.where(is_hold, 0.0, turn)
        features[:n, column["from_prediction"]] = [1.0 if row["source"] == "predicted" else 0.0 for row in rows]
        features[:n, column["utility_m2_per_m"]] = [row["utility"] for row in rows]
        if self.visibility_gain and not is_hold.all():
            features[:n, column["visibility_gain_m2"]] = np.where(
                is_hold, 0.0, self.mapex.information_gains(view, self._prediction(view), cells) * view.resolution_m**2)
        return CandidateSet(goal_cells, tuple(members), tuple(sources), features, mask)

    @staticmethod
    def _prediction(view: PlannerView) -> GlobalPrediction:
        """The env's shared whole-map prediction, or the fused local prediction with its Bernoulli variance."""
        if view.global_prediction is not None:
            prediction = view.global_prediction()
            if isinstance(prediction, GlobalPrediction) and prediction.mean.shape == view.shape:
                return prediction
        p = np.asarray(view.predicted, dtype=np.float32)
        return GlobalPrediction(mean=p, variance=p * (1.0 - p), step=view.step, method="bernoulli")


def _cluster_rows(clusters: FrontierClusters, source: str) -> list[dict]:
    """One row per cluster with a reachable goal cell (finite utility)."""
    rows = []
    for k in range(len(clusters.members_rc)):
        if not np.isfinite(clusters.utilities[k]) or clusters.goal_cells[k, 0] < 0:
            continue
        rows.append({"cell": clusters.goal_cells[k].copy(), "members": clusters.members_rc[k], "source": source,
                     "size": float(clusters.sizes_m2[k]), "gain": float(clusters.gains_m2[k]), "cost": float(clusters.costs_m[k]),
                     "utility": float(clusters.utilities[k])})
    return rows


__all__ = ["CANDIDATES_KEY", "CandidateBuilder", "CandidateSet", "DEFAULT_NUM_CANDIDATES", "FEATURES", "FEATURE_NAMES", "Feature",
           "HOLD", "MASK_KEY", "SOURCES", "candidate_spaces", "normalise_features"]
