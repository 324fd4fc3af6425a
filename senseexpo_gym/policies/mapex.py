"""MapEx-style exploration (Ho et al., ICRA 2025): frontiers scored by probabilistic information gain.

1. *Global prediction*: the observed map is cut into non-overlapping ``window_cells`` tiles,
   encoded exactly as the env encodes predictor windows (3 binary channels free / uncertain /
   obstacle, :meth:`senseexpo_gym.core.belief.BeliefMap.local_window_into`), and every member of
   an ensemble of predictors predicts every tile. Per cell: the ensemble mean and variance of
   the occupancy probability. Observed cells are certain (mean 0 or 1, variance 0).
   It is cached and recomputed at goal selection only when ``refresh_every_steps`` env steps
   passed since the last one.
2. *Uncertainty without an ensemble*: with one predictor, MapEx's ensemble is replaced by
   ``mc_dropout_samples`` Monte-Carlo dropout passes when the predictor wraps a torch module with
   dropout layers (found as the predictor itself or its ``model`` / ``network`` / ``net`` /
   ``module`` attribute; dropout is forced on during these passes only). Otherwise (no torch,
   no dropout: e.g. the heuristic predictors) the variance is the Bernoulli variance
   ``p (1 - p)`` of the single prediction: highest where the predictor is least sure.
3. *Information gain* of each observed frontier region's (snapped) centre (frontier pieces
   within ``2 * merge_radius_m`` of each other form one region): 250 beams over
   360 degrees out to the sensor range, cast with the env's own lidar on the mean prediction
   (a cell blocks when observed OCCUPIED, or unknown with mean occupancy >= 0.8); the gain is
   the summed ensemble variance of the visible cells that are still unknown, divided by the
   path cost (metres, at least ``min_distance_m``) from the robot. The goal is the maximum.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any, Iterator, Sequence

import numba
import numpy as np

from senseexpo_gym.core.belief import BeliefMap, encode_window_into
from senseexpo_gym.core.frontiers import frontier_mask
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies.base import ExplorationPolicy, FrontierGoal, FrontierRegionConfig, is_real, region_goal_cells
from senseexpo_gym.policies.path_costs import best_gain_per_cost
from senseexpo_gym.predictors.base import Predictor
from senseexpo_gym.sensors.lidar import Lidar, LidarConfig

TORCH_MODULE_ATTRIBUTES = ("model", "network", "net", "module")


@dataclass(frozen=True)
class MapExConfig(FrontierRegionConfig):
    """Settings of :class:`MapExPolicy` (plus ``min_region_cells`` and the shared commitment settings).

    Attributes:
        window_cells: side of the square tiles fed to the predictors (cells; the env's default 256).
        refresh_every_steps: recompute the global prediction when at least this many env steps passed.
        mc_dropout_samples: Monte-Carlo dropout passes when a single torch predictor with dropout is given.
        occupied_threshold: an unknown cell blocks the information-gain rays when its mean occupancy is at least this.
        num_beams: rays cast from each frontier centre (over 360 degrees).
        sensor_range_m: ray length in metres; None = the env's lidar range (``PlannerView.sensor_range_m``).
        min_distance_m: the distance that divides the gain is at least this (metres), so goals at the robot do not blow up.
        merge_radius_m: frontier pieces within about twice this distance (metres) form one candidate,
            so the fragments beam gaps leave along one boundary cost one raycast, not dozens.
    """

    window_cells: int = 256
    refresh_every_steps: int = 10
    mc_dropout_samples: int = 3
    occupied_threshold: float = 0.8
    num_beams: int = 250
    sensor_range_m: float | None = None
    min_distance_m: float = 1.0
    merge_radius_m: float = 0.5

    def _check(self, name: str, value: Any) -> str | None:
        if name in ("window_cells", "refresh_every_steps", "num_beams") and not (isinstance(value, int) and value >= 1):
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


@dataclass(frozen=True, eq=False)
class GlobalPrediction:
    """Ensemble statistics over the whole map: mean occupancy and its variance, float32 (H, W)."""

    mean: np.ndarray
    variance: np.ndarray
    step: int
    method: str  # "ensemble", "mc_dropout" or "bernoulli"


class MapExPolicy(ExplorationPolicy):
    """Goes to the frontier whose view of unknown space carries the most ensemble variance per metre of travel."""

    name = "mapex"

    def __init__(self, predictors: Predictor | Sequence[Predictor], config: MapExConfig | None = None) -> None:
        members = [predictors] if isinstance(predictors, Predictor) else list(predictors)
        if not members or not all(isinstance(p, Predictor) for p in members):
            raise ConfigError(f"MapExPolicy needs one Predictor or a non-empty sequence of them, got {predictors!r}")
        self.predictors = members
        super().__init__(config or MapExConfig())

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.prediction: GlobalPrediction | None = None

    # ------------------------------------------------------------------ goal selection
    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        merge_cells = int(round(self.config.merge_radius_m / view.resolution_m))
        candidates = region_goal_cells(view, allowed, self.config.min_region_cells, merge_cells)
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

    def best_target(self, view: PlannerView, prediction: GlobalPrediction, targets_rc: np.ndarray) -> tuple[int, float] | None:
        """(index, score) of the target maximising gain / max(path cost, ``min_distance_m``), None when none is reachable.

        Every target's gain is raycast; the path costs come from one Dijkstra that stops as soon
        as no farther target can beat the best score (:func:`best_gain_per_cost`).
        """
        gains = self.information_gains(view, prediction, targets_rc)
        best = best_gain_per_cost(view.cost_weights, view.robot_cell, view.resolution_m, targets_rc, gains, self.config.min_distance_m)
        return None if best is None else (best[0], best[2])

    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        return frontier_mask(observed)

    # ------------------------------------------------------------------ global prediction
    def global_prediction(self, view: PlannerView) -> GlobalPrediction:
        """The cached ensemble mean / variance, recomputed when stale (see ``refresh_every_steps``) or for a new map."""
        cached = self.prediction
        if cached is None or cached.mean.shape != view.shape or view.step - cached.step >= self.config.refresh_every_steps or view.step < cached.step:
            self.prediction = self._predict_global(view)
        return self.prediction

    def _predict_global(self, view: PlannerView) -> GlobalPrediction:
        tiles, centres = self._encode_tiles(view.observed)
        if len(self.predictors) >= 2:
            samples = [p(tiles) for p in self.predictors]
            method = "ensemble"
        else:
            module = _torch_module_with_dropout(self.predictors[0])
            if module is not None:
                with _DropoutForcedOn(module):
                    samples = [self.predictors[0](tiles) for _ in range(self.config.mc_dropout_samples)]
                method = "mc_dropout"
            else:
                samples = [self.predictors[0](tiles)]
                method = "bernoulli"
        stack = np.stack([self._assemble(view.shape, s, centres) for s in samples])
        mean = stack.mean(axis=0)
        variance = stack.var(axis=0) if method != "bernoulli" else mean * (1.0 - mean)
        observed = view.observed
        mean[observed == FREE] = 0.0
        mean[observed == OCCUPIED] = 1.0
        variance[observed != UNKNOWN] = 0.0
        return GlobalPrediction(mean.astype(np.float32), variance.astype(np.float32), view.step, method)

    def _encode_tiles(self, observed: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
        s = self.config.window_cells
        centres = [(r0 + s // 2, c0 + s // 2) for r0 in range(0, observed.shape[0], s) for c0 in range(0, observed.shape[1], s)]
        tiles = np.empty((len(centres), 3, s, s), dtype=np.float32)
        for tile, centre in zip(tiles, centres):
            encode_window_into(observed, centre, tile)
        return tiles, centres

    def _assemble(self, shape: tuple[int, int], tile_probs: np.ndarray, centres: list[tuple[int, int]]) -> np.ndarray:
        s = self.config.window_cells
        h, w = shape
        out = np.empty(shape, dtype=np.float64)
        for probs, (r, c) in zip(tile_probs, centres):
            r0, c0 = r - s // 2, c - s // 2
            out[r0 : min(r0 + s, h), c0 : min(c0 + s, w)] = probs[: min(s, h - r0), : min(s, w - c0)]
        return out

    # ------------------------------------------------------------------ information gain
    def information_gains(self, view: PlannerView, prediction: GlobalPrediction, targets_rc: np.ndarray) -> np.ndarray:
        """(n,) summed variance of the still-unknown cells visible from each target cell (rays on the mean prediction)."""
        return _GainCaster(view, prediction, self.config).gains(np.asarray(targets_rc, dtype=np.int64).reshape(-1, 2))


class _GainCaster:
    """The env's lidar on the mean prediction: what each target cell would see, and the variance it would resolve."""

    def __init__(self, view: PlannerView, prediction: GlobalPrediction, config: MapExConfig) -> None:
        observed = view.observed
        blocks = (observed == OCCUPIED) | ((observed == UNKNOWN) & (prediction.mean >= config.occupied_threshold))
        grid = OccupancyGrid(np.where(blocks, OCCUPIED, FREE).astype(np.uint8), view.resolution_m, view.origin_m,
                             name="mapex-mean-prediction", source="mapex")
        range_m = config.sensor_range_m or view.sensor_range_m
        self.lidar = Lidar(LidarConfig(num_beams=config.num_beams, max_range_m=range_m), grid)
        self.seen = BeliefMap.for_grid(grid, with_coverage=False)
        self.rng = np.random.default_rng(0)  # the lidar is noise-free here: the generator is never drawn from
        self.view = view
        self.variance = prediction.variance

    def gains(self, targets_rc: np.ndarray) -> np.ndarray:
        out = np.zeros(targets_rc.shape[0], dtype=np.float64)
        for i, (r, c) in enumerate(targets_rc):
            self.seen.reset()
            x_m, y_m = self.view.cell_centre_m(int(r), int(c))
            _, update = self.lidar.scan_into(self.seen, Pose(x_m, y_m, 0.0), self.rng)
            if not update.window.is_empty:
                # The variance is 0 on observed cells, so summing over every visible cell counts the unknown ones only.
                out[i] = _sum_where_seen(self.seen.observed, self.variance, *update.window)
        return out


@numba.njit(cache=True, nogil=True)
def _sum_where_seen(seen, values, r0, r1, c0, c1):  # pragma: no cover - compiled
    """Sum of ``values`` over the cells of the window that the scan marked (no longer UNKNOWN)."""
    total = 0.0
    for r in range(r0, r1):
        for c in range(c0, c1):
            if seen[r, c] != 1:  # UNKNOWN
                total += values[r, c]
    return total


def _torch_module_with_dropout(predictor: Predictor) -> Any | None:
    """The torch module behind ``predictor`` when it has dropout layers with p > 0, else None.

    A predictor can only wrap a torch module once torch is imported, so torch is not imported here.
    """
    torch = sys.modules.get("torch")
    if torch is None:
        return None
    for candidate in (predictor, *(getattr(predictor, a, None) for a in TORCH_MODULE_ATTRIBUTES)):
        if isinstance(candidate, torch.nn.Module) and any(
            isinstance(m, torch.nn.modules.dropout._DropoutNd) and m.p > 0 for m in candidate.modules()
        ):
            return candidate
    return None


class _DropoutForcedOn:
    """Context manager: every dropout layer of ``module`` samples (train mode) on each forward, whatever ``eval()`` calls happen."""

    def __init__(self, module: Any) -> None:
        import torch

        self._layers = [m for m in module.modules() if isinstance(m, torch.nn.modules.dropout._DropoutNd)]
        self._handles: list[Any] = []

    def __enter__(self) -> "_DropoutForcedOn":
        self._was_training = [m.training for m in self._layers]
        self._handles = [m.register_forward_pre_hook(_force_train) for m in self._layers]
        return self

    def __exit__(self, *exc: object) -> None:
        for handle in self._handles:
            handle.remove()
        for m, was in zip(self._layers, self._was_training):
            m.train(was)


def _force_train(module: Any, args: Iterator[Any]) -> None:
    module.train(True)
