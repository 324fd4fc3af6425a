"""MapEx exploration (Ho et al., ICRA 2025, castacks/MapEx): frontiers scored by probabilistic information gain.

Two variants share the global prediction; ``MapExConfig.variant`` picks the scoring.

**Global prediction (both variants).** A
:class:`~senseexpo_gym.predictors.global_prediction.GlobalPredictionService` built from the
policy's predictors and its config (``window_cells``, ``refresh_every_steps``, ``uncertainty``,
``mc_dropout_samples``, ``cache_tiles``) cuts the observed map into non-overlapping
``window_cells`` tiles, encoded exactly as the env encodes predictor windows (3 binary
channels free / uncertain / obstacle, :meth:`senseexpo_gym.core.belief.BeliefMap.local_window_into`),
and every member of an ensemble of predictors predicts every tile. Per cell: the ensemble
mean and (population) variance of the occupancy probability; observed cells are certain
(mean 0 or 1, variance 0). The prediction is refreshed at goal selection when
``refresh_every_steps`` env steps passed since the last refresh. With ``cache_tiles`` (default)
each tile's statistics are kept and a refresh re-predicts only the tiles whose observed
content changed since the previous refresh (a tile's input depends on its own cells only,
so the result is identical to re-predicting every tile with a deterministic predictor).
With ``use_env_global_prediction=True`` the policy reads the env's shared service instead
(``PlannerView.global_prediction``) whenever the view carries one, and may then be built
without predictors of its own.

**Uncertainty** (``uncertainty="auto"``; the method used is :attr:`MapExPolicy.uncertainty_method`
and ``GlobalPrediction.method``): with two or more predictors, the ensemble variance
(``"ensemble"``, MapEx's). With one, ``mc_dropout_samples`` Monte-Carlo dropout passes when
the predictor wraps a torch module with dropout layers (the predictor itself or its ``model`` /
``network`` / ``net`` / ``module`` attribute; dropout is forced on during these passes only,
its masks seeded from the episode seed), ``"mc_dropout"``; otherwise (no torch, no dropout,
e.g. the heuristic predictors) the Bernoulli variance ``p (1 - p)`` of the single prediction,
``"bernoulli"``.

**variant="mapex"** (default; MapEx's ``visvarprob`` mode, "MapEx" in the paper):

1. Frontier cells are observed FREE cells with an UNKNOWN cell among their 8 neighbours;
   8-connected regions of more than 10 cells (``min_region_cells`` = 11) are the candidates.
   A region's goal is its member nearest the region's mean position (the nearest reachable
   member the env has not given up when that one is not). When no such region is left, regions of at
   least ``fallback_region_cells`` = 3 cells are the candidates (narrow corridors).
2. Its information gain is the summed ensemble variance of the still-UNKNOWN cells of its
   *visibility region* on the mean prediction: ``num_beams`` = 250 rays from the goal cell out
   to the sensor range, stopping at the first cell that is observed OCCUPIED or unknown with
   mean occupancy >= ``occupied_threshold`` = 0.8 (MapEx's probabilistic raycast with hit
   threshold 0.8), the ray end cells joined into a polygon and filled
   (:mod:`senseexpo_gym.policies.visibility`).
3. The score is gain / straight-line distance from the robot (metres, at least
   ``min_distance_m``); the goal is the maximum (ties: the nearer). ``distance="path_cost"``
   divides by the navigator path cost instead.

**variant="raycast"** (this package's earlier MapEx-style planner): frontier pieces of the
library's 4-neighbour frontier within ``2 * merge_radius_m`` form one region (at least
``min_region_cells`` = 3 cells), goal = the snapped centroid; the gain is the summed variance of
the unknown cells hit by the env's own lidar geometry (``num_beams`` beams over 360 degrees, the
exact ray kernels of :mod:`senseexpo_gym.core.raycast` cast on the blocking mask of the mean
prediction); score = gain / path cost (``distance="straight_line"`` selectable).

**Ensemble.** MapEx's ensemble is 3 LaMa models trained on different subsets of the training
floors. ``senseexpo-bench --mapex-predictor a.pt b.pt c.pt`` (or ``a.pt,b.pt,c.pt``) gives the
planner that ensemble (run.json records the members and ``uncertainty: ensemble``). The three
members used in ``docs/results/real_floors`` were trained on disjoint thirds of the KTH XML
training floor files (``--floor-subset K/3``: every third floor by name; the test floors under
``kth/grids`` are excluded by ``--split train`` itself; one floor name filed under two buildings
falls in two subsets), with the shipped LaMa-S recipe (model card) and seeds 0-2::

    for k in 0 1 2; do
      D=~/.cache/senseexpo_gym/datasets
      senseexpo-dataset --split train --samples 6000 --seed $((10 + k)) --floor-subset $k/3 --out $D/kth-train-subset-$k
      senseexpo-train --arch lama-s --data $D/kth-train-subset-$k --val-data $D/kth-val --out lama_s_subset_$k.pt --steps 1100 --batch-size 4 --bce-weight 0 --val-every 100 --val-samples 48 --checkpoint-every 50 --seed $k
    done
    senseexpo-bench --maps kth --policies mapex --mapex-predictor lama_s_subset_{0,1,2}.pt

They ship as ``lama-s-subset-0/1/2`` (``--mapex-predictor lama-s-ensemble``). Without an
ensemble the fallback above is used and recorded.

**Remaining differences from castacks/MapEx** (variant ``"mapex"``):

* Predictor: MapEx runs (big-)LaMa on the whole padded map at once; here the members predict
  ``window_cells`` tiles of the observed map (the env's window encoding), so context does not
  cross tile borders. The members are LaMa-S (0.7M parameters, trained here on 6,000 windows
  each), not MapEx's big LaMa. ``senseexpo-bench``'s default MapEx predictor is still the single
  ``lama-s`` (MC dropout variance); ``--mapex-predictor lama-s-ensemble`` gives the ensemble.
* Variance: population variance (``ddof=0``); MapEx's ``torch.var`` is the unbiased one,
  ``K / (K - 1)`` times larger, which does not change which frontier wins.
* Prediction freshness: MapEx predicts at every goal selection; here the prediction is at
  most ``refresh_every_steps`` steps old (newly observed cells never count as unknown: the
  gain reads the current observed map).
* Visibility: MapEx grows the hit-point polygon by one cell and flood-fills its interior; here
  the polygon is filled with its boundary (<= 1 cell difference along the boundary). Rays stop
  at the map border; MapEx pads the map with 500 unknown cells and rays may run into the
  padding's predictions. Rays are 250 over [0, 2 pi) (MapEx: ``linspace(0, 2 pi, 250)``, whose
  first and last ray coincide). MapEx's ray stops at a single cell with mean >= 0.8 (its
  accumulated hit probability is reset per cell); so does this one.
* Distance: MapEx divides by the pixel distance and never scores goals within 1 m (it rejects
  them); here the metres distance is clamped to ``min_distance_m`` = 1 m, and ties go to the
  nearer goal (MapEx: first region in label order).
* Small regions: MapEx ends the mission when no frontier region of more than 10 cells is left
  (e.g. at a start in a corridor narrower than about 1 m: MRPB ``narrow_graph``); here regions of
  at least ``fallback_region_cells`` = 3 cells are used then (``fallback_region_cells=None``: MapEx's rule).
* Goal cell: MapEx's region centre may be any member, and a centre that is impassable or
  unreachable is dropped; here the goal must be reachable under the navigator's inflated cost
  map (robot radius), so the nearest allowed member stands in for an impassable centre.
* Commitment: MapEx keeps its goal until the robot is within 1 m of it or it becomes
  impassable, and re-scores all frontiers each time. Here the shared commitment rule of
  :class:`~senseexpo_gym.policies.base.ExplorationPolicy` applies: a goal is also dropped when
  none of its region's cells is a frontier any more, and when the env gives it up (reached
  within its own tolerance, unreachable, or ``goal_timeout_steps``); no new goal goes near a
  given-up one (MapEx has no such memory).
* End: MapEx ends the mission itself; here, as for every policy, the env's rule decides
  (:mod:`senseexpo_gym.core.completion`), and with no candidate of its own the policy falls back
  to the nearest region that rule still counts. ``fallback_region_cells=None`` therefore ends
  MapEx only when the env is given MapEx's threshold too (``min_frontier_region_cells=11``).
* Navigation: MapEx's A* (4-connected, distance-transform costs, unknown as free, 3-cell
  dilation) moves 3 path cells per step; here the env's navigator and robot model move.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import cv2
import numba
import numpy as np

from senseexpo_gym.core import raycast
from senseexpo_gym.core.completion import open_frontier_goals
from senseexpo_gym.core.frontiers import frontier_mask, regions_of_mask
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, Pose
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.core.scan import BeamCast
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies.base import ExplorationPolicy, FrontierGoal, FrontierRegionConfig, is_real
from senseexpo_gym.policies.path_costs import best_gain_per_cost
from senseexpo_gym.policies.visibility import visible_unknown_sums
from senseexpo_gym.predictors.base import Predictor
# The whole-map prediction lives in predictors/global_prediction.py; re-exported here for existing imports.
from senseexpo_gym.predictors.global_prediction import (  # noqa: F401
    TILE_BATCH,
    TORCH_MODULE_ATTRIBUTES,
    UNCERTAINTIES,
    GlobalPrediction,
    GlobalPredictionService,
    dropout_layer_types,
    resolve_uncertainty,
)
from senseexpo_gym.sensors.lidar import LidarConfig, beam_offsets_rad

#: ``MapExConfig.variant``: MapEx's own scoring, or this package's earlier raycast planner.
VARIANTS = ("mapex", "raycast")
#: ``MapExConfig.distance``: what divides the information gain.
DISTANCES = ("straight_line", "path_cost")
#: MapEx keeps frontier regions of more than 10 cells.
MAPEX_MIN_REGION_CELLS = 11
RAYCAST_MIN_REGION_CELLS = 3
_VARIANT_DISTANCE = {"mapex": "straight_line", "raycast": "path_cost"}
_VARIANT_MIN_REGION_CELLS = {"mapex": MAPEX_MIN_REGION_CELLS, "raycast": RAYCAST_MIN_REGION_CELLS}


@dataclass(frozen=True)
class MapExConfig(FrontierRegionConfig):
    """Settings of :class:`MapExPolicy` (plus the shared commitment settings).

    Attributes:
        variant: ``"mapex"`` (MapEx's frontier regions, visibility-region gain, straight-line
            distance) or ``"raycast"`` (the earlier lidar-raycast planner); see the module docstring.
        min_region_cells: frontier regions with fewer cells are ignored; None = the variant's
            (11, i.e. MapEx's "more than 10", for ``"mapex"``; 3 for ``"raycast"``).
        fallback_region_cells: ``"mapex"`` only: when no region of ``min_region_cells`` has a
            reachable goal, regions of at least this many cells are the candidates (MapEx ends
            the mission there instead; None: no fallback of its own, the env's rule then decides,
            see "End" in the module docstring).
        distance: ``"straight_line"`` or ``"path_cost"`` divides the gain; None = the variant's
            (straight line for ``"mapex"``, as MapEx; path cost for ``"raycast"``).
        uncertainty: ``"auto"``, ``"ensemble"`` (needs >= 2 predictors), ``"mc_dropout"`` (one torch
            predictor with dropout) or ``"bernoulli"``; a named method that cannot be used raises.
        window_cells: side of the square tiles fed to the predictors (cells; the env's default 256).
        refresh_every_steps: recompute the global prediction when at least this many env steps passed.
        cache_tiles: on a refresh, re-predict only the tiles whose observed content changed.
        mc_dropout_samples: Monte-Carlo dropout passes when a single torch predictor with dropout is given.
        occupied_threshold: an unknown cell blocks the visibility rays when its mean occupancy is at least this.
        num_beams: rays cast from each frontier goal (over 360 degrees; MapEx: 250).
        sensor_range_m: ray length in metres; None = the env's lidar range (``PlannerView.sensor_range_m``).
        min_distance_m: the distance that divides the gain is at least this (metres), so goals at the robot do not blow up.
        merge_radius_m: ``"raycast"`` only: frontier pieces within about twice this distance (metres)
            form one candidate.
        use_env_global_prediction: read the env's shared global prediction (``PlannerView.global_prediction``)
            whenever the view carries one, instead of the policy's own service (which is still used for
            views without it); the policy may then be built without predictors. Default False: the
            policy's own predictors, as MapEx.
    """

    min_region_cells: int | None = None
    variant: str = "mapex"
    fallback_region_cells: int | None = RAYCAST_MIN_REGION_CELLS
    distance: str | None = None
    uncertainty: str = "auto"
    window_cells: int = 256
    refresh_every_steps: int = 10
    cache_tiles: bool = True
    mc_dropout_samples: int = 3
    occupied_threshold: float = 0.8
    num_beams: int = 250
    sensor_range_m: float | None = None
    min_distance_m: float = 1.0
    merge_radius_m: float = 0.5
    use_env_global_prediction: bool = False

    @property
    def region_cells(self) -> int:
        """The minimum frontier-region size in effect (``min_region_cells`` or the variant's)."""
        return self.min_region_cells if self.min_region_cells is not None else _VARIANT_MIN_REGION_CELLS[self.variant]

    @property
    def distance_mode(self) -> str:
        """The distance in effect (``distance`` or the variant's)."""
        return self.distance if self.distance is not None else _VARIANT_DISTANCE[self.variant]

    def _check(self, name: str, value: Any) -> str | None:
        if name == "min_region_cells" and value is None:
            return None
        if name == "fallback_region_cells" and value is not None and not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
            return "must be None or an integer >= 1"
        if name == "variant" and value not in VARIANTS:
            return f"must be one of {VARIANTS}"
        if name == "distance" and value is not None and value not in DISTANCES:
            return f"must be None or one of {DISTANCES}"
        if name == "uncertainty" and value not in UNCERTAINTIES:
            return f"must be one of {UNCERTAINTIES}"
        if name in ("cache_tiles", "use_env_global_prediction") and not isinstance(value, bool):
            return "must be a bool"
        if name in ("window_cells", "refresh_every_steps", "num_beams") and not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
            return "must be an integer >= 1"
        if name == "mc_dropout_samples" and not (isinstance(value, int) and value >= 2):
            return "must be an integer >= 2 (a variance needs two samples)"
        if name == "occupied_threshold" and not (is_real(value) and 0.0 < value <= 1.0):
            return "must be a probability in (0, 1]"
        if name == "sensor_range_m" and value is not None and not (is_real(value) and value > 0):
            return "must be None or a positive number of metres"
        if name == "merge_radius_m" and not (is_real(value) and value >= 0):
            return "must be a finite number of metres >= 0"
        if name == "min_distance_m" and not (is_real(value) and value > 0):
            return "must be a positive number of metres"
        return super()._check(name, value)


def mapex_frontier_mask(observed: np.ndarray) -> np.ndarray:
    """(H, W) bool: MapEx's frontier cells, observed FREE cells with an UNKNOWN cell among their 8 neighbours."""
    observed = np.asarray(observed)
    unknown = (observed == UNKNOWN).view(np.uint8)
    near_unknown = cv2.dilate(unknown, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return (observed == FREE) & (near_unknown > 0)


def mapex_region_goals(observed: np.ndarray, allowed: np.ndarray, min_region_cells: int = MAPEX_MIN_REGION_CELLS) -> list[tuple[tuple[int, int], np.ndarray]]:
    """MapEx's candidates: for each 8-connected frontier region of at least ``min_region_cells``, (goal cell, members).

    The goal is the member nearest the region's mean (row-major first on ties, as MapEx's
    ``argmin``), or the nearest member in ``allowed`` when that one is not; regions without
    an allowed member are left out.
    """
    regions = regions_of_mask(mapex_frontier_mask(observed), int(min_region_cells))
    out = []
    for centroid, members in zip(regions.centroids_rc, regions.all_members_rc()):
        d2 = ((members - centroid[None, :]) ** 2).sum(axis=1)
        order = np.argsort(d2, kind="stable")
        ok = allowed[members[order, 0], members[order, 1]]
        if not ok.any():
            continue
        best = members[order[int(np.argmax(ok))]]
        out.append(((int(best[0]), int(best[1])), members))
    return out


class MapExPolicy(ExplorationPolicy):
    """Goes to the frontier whose view of unknown space carries the most ensemble variance per metre."""

    name = "mapex"
    reads_prediction = False  # its own whole-map prediction (or the env's shared one), not the env's local predicted layer

    def __init__(self, predictors: Predictor | Sequence[Predictor] | None, config: MapExConfig | None = None) -> None:
        config = config or MapExConfig()
        members = [] if predictors is None else [predictors] if isinstance(predictors, Predictor) else list(predictors)
        if not all(isinstance(p, Predictor) for p in members) or not (members or config.use_env_global_prediction):
            raise ConfigError(f"MapExPolicy needs one Predictor or a non-empty sequence of them, got {predictors!r} "
                              "(none only with use_env_global_prediction=True)")
        self.predictors = members
        #: The policy's own whole-map prediction (None when built without predictors: the env's is used).
        self.prediction_service: GlobalPredictionService | None = None
        if members:
            self.prediction_service = GlobalPredictionService(
                members, window_cells=config.window_cells, refresh_every_steps=config.refresh_every_steps,
                uncertainty=config.uncertainty, mc_dropout_samples=config.mc_dropout_samples, cache_tiles=config.cache_tiles)
        #: The variance method of the policy's own service: "ensemble", "mc_dropout" or "bernoulli" (None without one).
        self.uncertainty_method = self.prediction_service.method if self.prediction_service is not None else None
        super().__init__(config)

    def reset(self, seed: int | None = None) -> None:
        """Forget the episode; the own service's MC-dropout masks are seeded from ``seed`` (reproducible episodes)."""
        super().reset(seed)
        #: The global prediction used at the latest goal selection (None before the first).
        self.prediction: GlobalPrediction | None = None
        if self.prediction_service is not None:
            self.prediction_service.reset(seed)

    @property
    def tiles_predicted_total(self) -> int:
        """Tiles the policy's own service predicted since construction (0 without one)."""
        return self.prediction_service.tiles_predicted_total if self.prediction_service is not None else 0

    # ------------------------------------------------------------------ goal selection
    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        candidates = self.candidates(view, allowed)
        if not candidates:
            return None
        prediction = self.global_prediction(view)
        targets = np.array([cell for cell, _ in candidates], dtype=np.int64)
        found = self.best_target(view, prediction, targets)
        if found is None:
            return None
        best, score = found
        cell, members = candidates[best]
        return FrontierGoal(cell_rc=cell, members_rc=members, score=score, source="observed")

    def candidates(self, view: PlannerView, allowed: np.ndarray) -> list[tuple[tuple[int, int], np.ndarray]]:
        """The variant's frontier regions as (goal cell, member cells), goal cells in ``allowed``."""
        if self.config.variant == "mapex":
            found = mapex_region_goals(view.observed, allowed, self.config.region_cells)
            fallback = self.config.fallback_region_cells
            if not found and fallback is not None and fallback < self.config.region_cells:
                found = mapex_region_goals(view.observed, allowed, fallback)
            return found
        merge_cells = int(round(self.config.merge_radius_m / view.resolution_m))
        return open_frontier_goals(view.observed, allowed, self.config.region_cells, merge_cells)

    def best_target(self, view: PlannerView, prediction: GlobalPrediction, targets_rc: np.ndarray) -> tuple[int, float] | None:
        """(index, score) of the target maximising gain / max(distance, ``min_distance_m``), None when none is reachable.

        Straight-line distance: every target is scored, ties go to the nearer one. Path cost:
        one Dijkstra that stops as soon as no farther target can beat the best score
        (:func:`best_gain_per_cost`).
        """
        targets = np.asarray(targets_rc, dtype=np.int64).reshape(-1, 2)
        if targets.shape[0] == 0:
            return None
        gains = self.information_gains(view, prediction, targets)
        if self.config.distance_mode == "path_cost":
            best = best_gain_per_cost(view.cost_weights, view.robot_cell, view.resolution_m, targets, gains, self.config.min_distance_m)
            return None if best is None else (best[0], best[2])
        distance_m = np.hypot(*(targets - np.asarray(view.robot_cell)[None, :]).T) * view.resolution_m
        scores = gains / np.maximum(distance_m, self.config.min_distance_m)
        index = int(np.lexsort((distance_m, -scores))[0])  # highest score, then nearest
        return index, float(scores[index])

    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        return mapex_frontier_mask(observed) if self.config.variant == "mapex" else frontier_mask(observed)

    # ------------------------------------------------------------------ global prediction
    def global_prediction(self, view: PlannerView) -> GlobalPrediction:
        """The whole-map mean / variance: the env's shared one (``use_env_global_prediction``) or the own service's, cached."""
        if self.config.use_env_global_prediction and view.global_prediction is not None:
            prediction = view.global_prediction()
            if not isinstance(prediction, GlobalPrediction) or prediction.mean.shape != view.shape:
                raise ConfigError(f"PlannerView.global_prediction must return a GlobalPrediction of shape {view.shape}, "
                                  f"got {type(prediction).__name__} {getattr(getattr(prediction, 'mean', None), 'shape', '')}")
        elif self.prediction_service is not None:
            prediction = self.prediction_service.get(view.observed, view.step)
        else:
            raise ConfigError("MapExPolicy was built without predictors (use_env_global_prediction=True) and this "
                              "PlannerView has no global_prediction: give the env a global prediction service or the policy predictors")
        self.prediction = prediction
        return prediction

    # ------------------------------------------------------------------ information gain
    def information_gains(self, view: PlannerView, prediction: GlobalPrediction, targets_rc: np.ndarray) -> np.ndarray:
        """(n,) summed variance of the still-unknown cells each target cell would see (see the variant)."""
        targets = np.asarray(targets_rc, dtype=np.int64).reshape(-1, 2)
        if self.config.variant == "raycast":
            return _GainCaster(view, prediction, self.config).gains(targets)
        range_cells = (self.config.sensor_range_m or view.sensor_range_m) / view.resolution_m
        return visible_unknown_sums(self.blocking_cells(view, prediction), view.observed, prediction.variance, targets,
                                    range_cells, self.config.num_beams)

    def blocking_cells(self, view: PlannerView, prediction: GlobalPrediction) -> np.ndarray:
        """(H, W) bool: cells that stop a visibility ray (observed OCCUPIED, or unknown with mean >= ``occupied_threshold``)."""
        observed = view.observed
        return (observed == OCCUPIED) | ((observed == UNKNOWN) & (prediction.mean >= self.config.occupied_threshold))


class _GainCaster:
    """The env's lidar geometry on the mean prediction: what each target cell would see, and the variance it would resolve.

    Casts with the core ray kernels directly on the prediction's blocking mask (no ground-truth grid,
    no belief map): the beams of a noise-free 360-degree lidar of ``num_beams`` beams and the
    sensor range, marked on a scratch map, exactly as ``Lidar.scan_into`` marks a belief.
    """

    def __init__(self, view: PlannerView, prediction: GlobalPrediction, config: MapExConfig) -> None:
        observed = view.observed
        h, w = observed.shape
        blocks = (observed == OCCUPIED) | ((observed == UNKNOWN) & (prediction.mean >= config.occupied_threshold))
        self.blocking = np.ones((h + 2, w + 2), dtype=np.uint8)  # padded: the one-cell border off the map blocks
        self.blocking[1:-1, 1:-1] = blocks
        lidar = LidarConfig(num_beams=config.num_beams, max_range_m=config.sensor_range_m or view.sensor_range_m)
        self.range_m = lidar.max_range_m
        self.offsets_rad = beam_offsets_rad(lidar)
        self.offset_cos, self.offset_sin = np.cos(self.offsets_rad), np.sin(self.offsets_rad)
        self.dropped = np.zeros(lidar.num_beams, dtype=np.bool_)
        self.seen = np.full((h, w), UNKNOWN, dtype=np.uint8)  # scratch: cells the current cast crossed
        self.scratch_probabilities = np.empty((h, w), dtype=np.float32)  # the kernel writes it; never read
        self.no_coverage = np.zeros((h, w), dtype=np.bool_)
        self.no_coverage.setflags(write=False)
        self.new_cells = raycast.new_cells_buffer(raycast.new_cells_rows(h, w, int(self.offsets_rad.shape[0]),
                                                                         self.range_m / view.frame.resolution_m))
        self.view = view
        self.variance = prediction.variance

    def gains(self, targets_rc: np.ndarray) -> np.ndarray:
        out = np.zeros(targets_rc.shape[0], dtype=np.float64)
        frame = self.view.frame
        for i, (r, c) in enumerate(targets_rc):
            x_m, y_m = self.view.cell_centre_m(int(r), int(c))
            pose = Pose(float(x_m), float(y_m), 0.0)
            row0, col0 = frame.world_to_cell(pose.x_m, pose.y_m)
            cast = BeamCast(frame, self.blocking, pose, row0, col0, self.offsets_rad, self.offset_cos, self.offset_sin,
                            self.range_m, self.dropped)
            stats = raycast.new_stats()
            raycast.cast_and_mark_beams(*cast.geometry_arguments(), self.seen, self.scratch_probabilities, self.no_coverage,
                                        0.5, stats, self.new_cells, *cast.output_arguments())
            # The variance is 0 on observed cells, so summing over every visible cell counts the unknown ones only.
            out[i] = _sum_and_forget(self.seen, self.variance, self.new_cells, int(stats[raycast.STAT_NEW_OBSERVED]))
        return out


@numba.njit(cache=True, nogil=True)
def _sum_and_forget(seen, values, new_cells, n_new):  # pragma: no cover - compiled
    """Sum of ``values`` over the ``n_new`` cells the cast marked (``new_cells`` rows: flat index, row, col),
    which are then UNKNOWN again in ``seen``, ready for the next cast."""
    total = 0.0
    for k in range(n_new):
        r = new_cells[k, 1]
        c = new_cells[k, 2]
        total += values[r, c]
        seen[r, c] = UNKNOWN
    return total
