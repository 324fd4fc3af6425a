"""Whole-map occupancy prediction by tiles: per-cell mean and variance from one predictor or an ensemble.

One :class:`GlobalPredictionService` serves every reader of a whole-map prediction (the
MapEx-style policy, and the env through ``PlannerView.global_prediction``), so the tiling,
the variance method and the caching are written once.

**Tiles.** The observed map is cut into non-overlapping ``window_cells`` tiles in row-major
order, each encoded exactly as the env encodes predictor windows (3 binary channels free /
uncertain / obstacle, :func:`senseexpo_gym.core.belief.encode_window_into`, centred on the
tile's centre), and predicted :data:`TILE_BATCH` tiles per call. Context does not cross tile
borders.

**Statistics.** Per cell, the mean and the population variance (``ddof=0``) of the samples,
computed in float64 and stored float32; observed cells are certain (mean 0 free / 1 occupied,
variance 0). The samples (``uncertainty="auto"`` picks, :func:`resolve_uncertainty`):

* ``"ensemble"``: one prediction per member (two or more predictors);
* ``"mc_dropout"``: ``mc_dropout_samples`` passes of one torch predictor with its dropout layers
  forced on (the predictor itself or its ``model`` / ``network`` / ``net`` / ``module``
  attribute); the masks come from torch's generator seeded from (episode seed, draw number),
  inside ``torch.random.fork_rng``, so a result is reproducible from :meth:`reset`'s seed and the
  process's own torch stream is left alone;
* ``"bernoulli"``: the single prediction ``p`` and its Bernoulli variance ``p (1 - p)``.

**Freshness.** :meth:`GlobalPredictionService.get` returns the cached prediction until it is
``refresh_every_steps`` steps old, the map shape changed or the step went backwards;
:meth:`GlobalPredictionService.refresh` always recomputes. With ``cache_tiles`` a refresh
re-predicts only the tiles whose observed content changed since the previous one (a tile's input
depends on its own cells only, so with a deterministic predictor this equals predicting all).
"""

from __future__ import annotations

import contextlib
import sys
from dataclasses import dataclass
from typing import Any, Iterator, Sequence

import numpy as np

from senseexpo_gym.core.belief import encode_window_into
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.predictors.base import Predictor

__all__ = ["GlobalPrediction", "GlobalPredictionService", "TILE_BATCH", "UNCERTAINTIES", "dropout_layer_types",
           "resolve_uncertainty", "torch_module_with_dropout"]

#: Attributes of a predictor that may hold the torch module MC dropout samples.
TORCH_MODULE_ATTRIBUTES = ("model", "network", "net", "module")
#: How the per-cell variance is obtained ("auto" picks, see :func:`resolve_uncertainty`).
UNCERTAINTIES = ("auto", "ensemble", "mc_dropout", "bernoulli")
#: Tiles per predictor call (bounds the memory of a refresh on big maps).
TILE_BATCH = 16


@dataclass(frozen=True, eq=False)
class GlobalPrediction:
    """Ensemble statistics over the whole map: mean occupancy and its variance, float32 (H, W).

    ``tiles_predicted`` is how many tiles this refresh re-predicted (all of them without a tile cache).
    """

    mean: np.ndarray
    variance: np.ndarray
    step: int
    method: str  # "ensemble", "mc_dropout" or "bernoulli"
    tiles_predicted: int = 0


def resolve_uncertainty(predictors: Sequence[Predictor], requested: str = "auto") -> str:
    """The variance method for these predictors ("ensemble", "mc_dropout" or "bernoulli").

    A :class:`ConfigError` when ``requested`` cannot be honoured (an ensemble of one predictor,
    MC dropout without a torch module with dropout, a fallback with several predictors).
    """
    if requested not in UNCERTAINTIES:
        raise ConfigError(f"uncertainty must be one of {UNCERTAINTIES}, got {requested!r}")
    if len(predictors) >= 2:
        if requested not in ("auto", "ensemble"):
            raise ConfigError(f"uncertainty {requested!r} needs a single predictor, got an ensemble of {len(predictors)}")
        return "ensemble"
    if requested == "ensemble":
        raise ConfigError("uncertainty 'ensemble' needs at least two predictors (e.g. --mapex-predictor a.pt b.pt c.pt)")
    has_dropout = torch_module_with_dropout(predictors[0]) is not None
    if requested == "mc_dropout" and not has_dropout:
        raise ConfigError(f"uncertainty 'mc_dropout' needs a torch predictor with dropout layers, got {getattr(predictors[0], 'name', predictors[0])!r}")
    if requested == "auto":
        return "mc_dropout" if has_dropout else "bernoulli"
    return requested


def _is_int_at_least(value: Any, low: int) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= low


class GlobalPredictionService:
    """The whole-map mean / variance of the observed map, predicted by tiles and cached (see the module docstring)."""

    def __init__(self, predictors: Predictor | Sequence[Predictor], *, window_cells: int = 256, refresh_every_steps: int = 10,
                 uncertainty: str = "auto", mc_dropout_samples: int = 3, cache_tiles: bool = True) -> None:
        try:
            members = [predictors] if isinstance(predictors, Predictor) else list(predictors)
        except TypeError:
            members = []
        if not members or not all(isinstance(p, Predictor) for p in members):
            raise ConfigError(f"GlobalPredictionService.predictors must be one Predictor or a non-empty sequence of them, got {predictors!r}")
        for name, value, low in (("window_cells", window_cells, 1), ("refresh_every_steps", refresh_every_steps, 1),
                                 ("mc_dropout_samples", mc_dropout_samples, 2)):
            if not _is_int_at_least(value, low):
                why = " (a variance needs two samples)" if name == "mc_dropout_samples" else ""
                raise ConfigError(f"GlobalPredictionService.{name} must be an integer >= {low}{why}, got {value!r}")
        if not isinstance(cache_tiles, bool):
            raise ConfigError(f"GlobalPredictionService.cache_tiles must be a bool, got {cache_tiles!r}")
        if uncertainty not in UNCERTAINTIES:
            raise ConfigError(f"GlobalPredictionService.uncertainty must be one of {UNCERTAINTIES}, got {uncertainty!r}")
        self.predictors = members
        self.window_cells = int(window_cells)
        self.refresh_every_steps = int(refresh_every_steps)
        self.mc_dropout_samples = int(mc_dropout_samples)
        self.cache_tiles = cache_tiles
        #: The variance method in use: "ensemble", "mc_dropout" or "bernoulli".
        self.method = resolve_uncertainty(members, uncertainty)
        #: Tiles predicted since construction (all episodes): what the refreshes cost.
        self.tiles_predicted_total = 0
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the cached prediction and tiles; MC dropout draws are seeded from ``seed`` (None = 0) from here on."""
        self._prediction: GlobalPrediction | None = None
        self._tile_cache: _TileCache | None = None
        self._dropout_seed = 0 if seed is None else int(seed)
        self._dropout_draws = 0

    @property
    def prediction(self) -> GlobalPrediction | None:
        """The latest prediction computed since :meth:`reset` (None before the first)."""
        return self._prediction

    def get(self, observed: np.ndarray, step: int) -> GlobalPrediction:
        """The cached prediction, recomputed (:meth:`refresh`) when ``refresh_every_steps`` old, for a new map shape or an earlier step."""
        cached = self._prediction
        if (cached is None or cached.mean.shape != observed.shape or step - cached.step >= self.refresh_every_steps
                or step < cached.step):
            return self.refresh(observed, step)
        return cached

    def refresh(self, observed: np.ndarray, step: int) -> GlobalPrediction:
        """Recompute now: re-predict the tiles whose observed content changed (every tile without a valid tile cache)."""
        observed = np.asarray(observed)
        origins = self.tile_origins(observed.shape)
        s = self.window_cells
        cache = self._tile_cache if self.cache_tiles else None
        if cache is not None and cache.observed.shape == observed.shape:
            changed = [i for i, (r0, c0) in enumerate(origins)
                       if not np.array_equal(observed[r0 : r0 + s, c0 : c0 + s], cache.observed[r0 : r0 + s, c0 : c0 + s])]
            mean, variance = cache.mean.copy(), cache.variance.copy()  # earlier GlobalPredictions stay as they were
        else:
            changed = list(range(len(origins)))
            mean, variance = np.empty(observed.shape, np.float32), np.empty(observed.shape, np.float32)
        for start in range(0, len(changed), TILE_BATCH):
            batch = changed[start : start + TILE_BATCH]
            tiles, _ = self.encode_tiles(observed, batch)
            samples = self._sample(tiles)
            for j, i in enumerate(batch):
                self._write_tile(observed, origins[i], samples[:, j], mean, variance)
        self.tiles_predicted_total += len(changed)
        if self.cache_tiles:
            self._tile_cache = _TileCache(observed.copy(), mean, variance)
        self._prediction = GlobalPrediction(mean, variance, int(step), self.method, len(changed))
        return self._prediction

    def tile_origins(self, shape: tuple[int, int]) -> list[tuple[int, int]]:
        """(row, col) of each tile's top-left cell, row-major: the order tiles are predicted in."""
        s = self.window_cells
        return [(r0, c0) for r0 in range(0, shape[0], s) for c0 in range(0, shape[1], s)]

    def encode_tiles(self, observed: np.ndarray, indices: Sequence[int] | None = None) -> tuple[np.ndarray, list[tuple[int, int]]]:
        """The (n, 3, S, S) predictor inputs of the tiles ``indices`` (row-major tile order; None = all) and their centres."""
        s = self.window_cells
        origins = self.tile_origins(observed.shape)
        picked = origins if indices is None else [origins[i] for i in indices]
        centres = [(r0 + s // 2, c0 + s // 2) for r0, c0 in picked]
        tiles = np.empty((len(centres), 3, s, s), dtype=np.float32)
        for tile, centre in zip(tiles, centres):
            encode_window_into(observed, centre, tile)
        return tiles, centres

    # ------------------------------------------------------------------ internals
    def _sample(self, tiles: np.ndarray) -> np.ndarray:
        """(K, n, S, S) float32 occupancy samples of the tiles: one per member, per dropout pass, or the single prediction."""
        method = self.method
        if method == "ensemble":
            return np.stack([p(tiles) for p in self.predictors])
        if method == "mc_dropout":
            import torch

            draw_seed = int(np.random.SeedSequence([self._dropout_seed, self._dropout_draws]).generate_state(1)[0])
            self._dropout_draws += 1
            predictor = self.predictors[0]
            # the torch module samples the masks: a predictor with a faster runtime (an ONNX graph) must not use it here
            torch_forward = getattr(predictor, "torch_forward", contextlib.nullcontext)
            # a TorchPredictor computes the part of the network before the dropout layers once for all the passes
            predict_samples = getattr(predictor, "predict_samples", None)
            with torch.random.fork_rng(devices=[]), _DropoutForcedOn(torch_module_with_dropout(predictor)), torch_forward():
                torch.manual_seed(draw_seed)  # inside fork_rng: the process's own torch stream is left as it was
                if predict_samples is not None:
                    return predict_samples(tiles, self.mc_dropout_samples)
                return np.stack([predictor(tiles) for _ in range(self.mc_dropout_samples)])
        return self.predictors[0](tiles)[None]

    def _write_tile(self, observed: np.ndarray, origin: tuple[int, int], samples: np.ndarray, mean: np.ndarray, variance: np.ndarray) -> None:
        """Mean / variance of one tile's (K, S, S) samples into the whole-map arrays; observed cells are certain."""
        r0, c0 = origin
        h, w = observed.shape
        s = self.window_cells
        hh, ww = min(s, h - r0), min(s, w - c0)
        block = samples[:, :hh, :ww].astype(np.float64)
        m = block.mean(axis=0)
        v = block.var(axis=0) if self.method != "bernoulli" else m * (1.0 - m)
        obs = observed[r0 : r0 + hh, c0 : c0 + ww]
        m[obs == FREE] = 0.0
        m[obs == OCCUPIED] = 1.0
        v[obs != UNKNOWN] = 0.0
        mean[r0 : r0 + hh, c0 : c0 + ww] = m
        variance[r0 : r0 + hh, c0 : c0 + ww] = v


@dataclass(frozen=True, eq=False)
class _TileCache:
    """The observed map at the last refresh and the whole-map statistics then (rewritten tile by tile)."""

    observed: np.ndarray
    mean: np.ndarray
    variance: np.ndarray


# ---------------------------------------------------------------------- MC dropout
def torch_module_with_dropout(predictor: Predictor) -> Any | None:
    """The torch module behind ``predictor`` when it has dropout layers with p > 0, else None.

    A predictor can only wrap a torch module once torch is imported, so torch is not imported here.
    """
    torch = sys.modules.get("torch")
    if torch is None:
        return None
    for candidate in (predictor, *(getattr(predictor, a, None) for a in TORCH_MODULE_ATTRIBUTES)):
        if isinstance(candidate, torch.nn.Module) and any(
            isinstance(m, dropout_layer_types(torch)) and m.p > 0 for m in candidate.modules()
        ):
            return candidate
    return None


def dropout_layer_types(torch: Any) -> tuple[type, ...]:
    """torch's public dropout layer classes (the ones MC-dropout samples)."""
    nn = torch.nn
    return (nn.Dropout, nn.Dropout1d, nn.Dropout2d, nn.Dropout3d, nn.AlphaDropout, nn.FeatureAlphaDropout)


class _DropoutForcedOn:
    """Context manager: every dropout layer of ``module`` samples (train mode) on each forward, whatever ``eval()`` calls happen."""

    def __init__(self, module: Any) -> None:
        import torch

        self._layers = [m for m in module.modules() if isinstance(m, dropout_layer_types(torch))]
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
