"""Are the predicted occupancy probabilities calibrated? Reliability diagrams, ECE, NLL, and temperature scaling.

The SenseExpo planner thresholds predicted occupancy at 0.10 / 0.90 (free ``p < 0.10``,
uncertain ``0.10 <= p <= 0.90``, obstacle ``p > 0.90``), which presumes that ``p`` is a
calibrated probability. Every score here is computed over the **unobserved cells** of each
window only (the window's "uncertain" channel is 1): observed cells are copied from the
observation by the env and never thresholded, and a predictor that copies them scores
trivially well there. Cells of all windows are pooled (each cell weighs the same).

Scores (:func:`calibration_metrics`, streamed by :class:`CalibrationAccumulator`):

* **Reliability diagram**: the predicted probability ``p`` of "not free" is binned into
  ``n_bins`` equal-width bins over [0, 1] (bin ``b`` holds ``b/B <= p < (b+1)/B``; ``p = 1``
  falls in the last bin); per bin: cell count, mean predicted ``p``, observed frequency of
  label 1.
* **ECE** (expected calibration error, binary, equal-width bins, default
  :data:`DEFAULT_BINS` = 15): ``sum_b (n_b / N) * |mean_p_b - freq_b|`` over non-empty bins.
  It is computed on the probability of class 1, not on the max-class "confidence"; for a
  binary problem the two differ only in how cells are grouped, not in what is compared.
* **NLL**: mean binary cross-entropy ``-[y log p + (1 - y) log(1 - p)]`` of the probabilities
  the predictor returns (float32, clipped to [:data:`PROB_EPS`, 1 - :data:`PROB_EPS`] so that a
  saturated wrong ``p = 0`` or ``1`` costs ``-log(1e-7) = 16.1`` nats, not infinity).
* **Band fraction**: the share of unobserved cells with ``0.10 <= p <= 0.90``, i.e. that the
  planner calls "uncertain".
* **Brier score**: mean ``(p - y)^2``.

Temperature scaling (Guo et al. 2017, for a sigmoid output): the networks' ``forward``
returns logits ``z`` and :class:`~senseexpo_gym.predictors.torch_predictor.TorchPredictor`
returns ``sigmoid(z / T)``. :func:`fit_temperature` finds the one ``T`` minimising the exact
logit-space NLL ``mean(softplus(z / T) - y z / T)`` over the unobserved cells of a validation
set, with a bounded 1-D optimiser on ``log T``. Dividing every logit by one positive ``T``
keeps each cell's side of 0.5 (and the ranking of cells), so it cannot change which cells are
called more likely occupied than free; it only moves how many cross 0.10 / 0.90.

The shipped temperatures this fitted (``kth-val-1024``, the seed-3 KTH *training-floor*
validation set) and the calibrated predictors that use them at run time live in the runtime
package: :mod:`senseexpo_gym.predictors.calibrated`, their record in
``predictors/weights/temperatures.json``. :func:`update_shipped_temperatures` (``senseexpo-calibrate
--update-shipped --data VAL_DIR``) re-fits every shipped checkpoint's temperature and rewrites that
record atomically, with the checkpoint's content SHA-256 and the identity of the windows it used.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from senseexpo_gym.atomic import atomic_save_figure_png, atomic_write_bytes, content_sha256
from senseexpo_gym.errors import ConfigError, PredictorError

#: Default number of equal-width probability bins of the reliability diagram / ECE.
DEFAULT_BINS = 15
#: The planner's thresholds: free below the first, obstacle above the second (both inclusive in the band).
BAND = (0.10, 0.90)
#: Probabilities are clipped to [PROB_EPS, 1 - PROB_EPS] in the NLL.
PROB_EPS = 1e-7
#: Index of the "uncertain" (unobserved) channel of a (3, S, S) window (free, uncertain, obstacle).
UNCERTAIN_CHANNEL = 1
#: Search interval of :func:`fit_temperature`.
TEMPERATURE_BOUNDS = (0.02, 100.0)
#: Significant digits of a shipped temperature (the record keeps the unrounded fit too).
SHIPPED_DIGITS = 4


# --------------------------------------------------------------------------- scores


def unobserved_mask(windows: np.ndarray) -> np.ndarray:
    """Boolean (N, S, S): the cells a (N, 3, S, S) window batch marks as unobserved ("uncertain" channel set)."""
    windows = np.asarray(windows)
    if windows.ndim != 4 or windows.shape[1] != 3:
        raise ConfigError(f"windows must have shape (N, 3, S, S), got {windows.shape}")
    return windows[:, UNCERTAIN_CHANNEL] > 0.5


def _check_bins(n_bins: object) -> int:
    if isinstance(n_bins, bool) or not isinstance(n_bins, int) or n_bins < 1:
        raise ConfigError(f"n_bins must be an int >= 1, got {n_bins!r}")
    return n_bins


def _selected(probabilities: object, labels: object, mask: object | None) -> tuple[np.ndarray, np.ndarray]:
    """Flat float64 probabilities and labels of the selected cells, validated."""
    p = np.asarray(probabilities)
    y = np.asarray(labels)
    if p.shape != y.shape:
        raise ConfigError(f"probabilities {p.shape} and labels {y.shape} must have the same shape")
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != p.shape:
            raise ConfigError(f"mask {mask.shape} must have the probabilities' shape {p.shape}")
        p, y = p[mask], y[mask]
    p = p.astype(np.float64, copy=False).ravel()
    y = y.astype(np.float64, copy=False).ravel()
    if p.size and (not np.all(np.isfinite(p)) or p.min() < 0.0 or p.max() > 1.0):
        raise PredictorError("probabilities must be finite and in [0, 1]")
    if y.size and not np.all((y == 0.0) | (y == 1.0)):
        raise ConfigError("labels must be 0 or 1")
    return p, y


@dataclass
class CalibrationAccumulator:
    """Running sums for the reliability diagram, ECE, NLL, Brier and band fraction; feed it chunk by chunk."""

    n_bins: int = DEFAULT_BINS
    band: tuple[float, float] = BAND
    counts: np.ndarray = field(init=False)
    probability_sums: np.ndarray = field(init=False)
    label_sums: np.ndarray = field(init=False)
    nll_sum: float = field(init=False, default=0.0)
    brier_sum: float = field(init=False, default=0.0)
    band_count: int = field(init=False, default=0)
    windows: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        _check_bins(self.n_bins)
        low, high = self.band
        if not 0.0 <= low <= high <= 1.0:
            raise ConfigError(f"band must satisfy 0 <= low <= high <= 1, got {self.band!r}")
        self.counts = np.zeros(self.n_bins, np.int64)
        self.probability_sums = np.zeros(self.n_bins, np.float64)
        self.label_sums = np.zeros(self.n_bins, np.float64)

    @property
    def cells(self) -> int:
        return int(self.counts.sum())

    def update(self, probabilities: object, labels: object, mask: object | None = None, windows: int = 0) -> None:
        """Add the cells of ``probabilities`` / ``labels`` (same shape) selected by ``mask`` (all when None)."""
        p, y = _selected(probabilities, labels, mask)
        self.windows += int(windows)
        if not p.size:
            return
        bins = np.minimum((p * self.n_bins).astype(np.int64), self.n_bins - 1)
        self.counts += np.bincount(bins, minlength=self.n_bins)
        self.probability_sums += np.bincount(bins, weights=p, minlength=self.n_bins)
        self.label_sums += np.bincount(bins, weights=y, minlength=self.n_bins)
        clipped = np.clip(p, PROB_EPS, 1.0 - PROB_EPS)
        self.nll_sum += float(-np.sum(y * np.log(clipped) + (1.0 - y) * np.log1p(-clipped)))
        self.brier_sum += float(np.sum((p - y) ** 2))
        self.band_count += int(np.count_nonzero((p >= self.band[0]) & (p <= self.band[1])))

    def update_windows(self, probabilities: np.ndarray, labels: np.ndarray, windows: np.ndarray) -> None:
        """Add a batch: (N, S, S) probabilities and labels of (N, 3, S, S) windows, scored on their unobserved cells."""
        self.update(probabilities, labels, unobserved_mask(windows), windows=len(windows))

    def reliability(self) -> dict[str, list[float] | list[int]]:
        """Per bin: ``edges`` (n_bins + 1), ``counts``, ``mean_predicted`` and ``observed_frequency`` (NaN for an empty bin)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_p = np.where(self.counts > 0, self.probability_sums / self.counts, np.nan)
            frequency = np.where(self.counts > 0, self.label_sums / self.counts, np.nan)
        return {
            "edges": np.linspace(0.0, 1.0, self.n_bins + 1).tolist(),
            "counts": self.counts.tolist(),
            "mean_predicted": mean_p.tolist(),
            "observed_frequency": frequency.tolist(),
        }

    def ece(self) -> float:
        """Expected calibration error ``sum_b (n_b / N) |mean_p_b - freq_b|`` (NaN with no cells)."""
        n = self.cells
        if n == 0:
            return float("nan")
        return float(np.sum(np.abs(self.probability_sums - self.label_sums)) / n)  # n_b * |mean_p - freq| = |sum_p - sum_y|

    def result(self) -> dict[str, Any]:
        """All scores as one plain dict (``ece``, ``nll``, ``brier``, ``band_fraction``, ``cells``, ``windows``, ``reliability``)."""
        n = self.cells
        nan = float("nan")
        return {
            "ece": self.ece(),
            "nll": self.nll_sum / n if n else nan,
            "brier": self.brier_sum / n if n else nan,
            "band_fraction": self.band_count / n if n else nan,
            "positive_rate": float(self.label_sums.sum() / n) if n else nan,
            "cells": n,
            "windows": self.windows,
            "n_bins": self.n_bins,
            "reliability": self.reliability(),
        }


def calibration_metrics(probabilities: object, labels: object, mask: object | None = None, n_bins: int = DEFAULT_BINS) -> dict[str, Any]:
    """ECE, NLL, Brier, band fraction and the reliability diagram of the cells selected by ``mask`` (all when None)."""
    accumulator = CalibrationAccumulator(n_bins)
    accumulator.update(probabilities, labels, mask)
    return accumulator.result()


def expected_calibration_error(probabilities: object, labels: object, mask: object | None = None, n_bins: int = DEFAULT_BINS) -> float:
    """Binary ECE over ``n_bins`` equal-width bins of the predicted probability (see the module docstring)."""
    return calibration_metrics(probabilities, labels, mask, n_bins)["ece"]


def reliability_diagram(probabilities: object, labels: object, mask: object | None = None, n_bins: int = DEFAULT_BINS) -> dict[str, Any]:
    """The reliability diagram's data: bin ``edges``, ``counts``, ``mean_predicted``, ``observed_frequency``."""
    return calibration_metrics(probabilities, labels, mask, n_bins)["reliability"]


def negative_log_likelihood(probabilities: object, labels: object, mask: object | None = None) -> float:
    """Mean binary cross-entropy (nats) of the selected cells, probabilities clipped to [PROB_EPS, 1 - PROB_EPS]."""
    return calibration_metrics(probabilities, labels, mask, 1)["nll"]


def band_fraction(probabilities: object, mask: object | None = None, band: tuple[float, float] = BAND) -> float:
    """Share of the selected cells with ``band[0] <= p <= band[1]`` (the planner's "uncertain" cells)."""
    p = np.asarray(probabilities)
    if mask is not None:
        p = p[np.asarray(mask, dtype=bool)]
    if not p.size:
        return float("nan")
    return float(np.count_nonzero((p >= band[0]) & (p <= band[1])) / p.size)


# --------------------------------------------------------------------------- temperature scaling


def logit_nll(logits: np.ndarray, labels: np.ndarray, temperature: float = 1.0) -> float:
    """Exact mean BCE of ``sigmoid(logits / temperature)``: ``mean(softplus(z / T) - y z / T)`` (no clipping)."""
    z = np.asarray(logits, np.float64) / float(temperature)
    y = np.asarray(labels, np.float64)
    return float(np.mean(np.logaddexp(0.0, z) - y * z))


@dataclass(frozen=True)
class TemperatureFit:
    """Result of :func:`fit_temperature`: the temperature and the logit-space NLL before (T = 1) and after."""

    temperature: float
    nll_before: float
    nll_after: float
    cells: int

    def to_dict(self) -> dict[str, float | int]:
        return {"temperature": self.temperature, "nll_before": self.nll_before, "nll_after": self.nll_after, "cells": self.cells}


def fit_temperature(logits: object, labels: object, bounds: tuple[float, float] = TEMPERATURE_BOUNDS, tolerance: float = 1e-5) -> TemperatureFit:
    """The temperature ``T`` minimising :func:`logit_nll` (bounded Brent search on ``log T`` within ``bounds``).

    ``logits`` and ``labels`` (0 / 1) are flat or same-shaped arrays of the cells to calibrate on
    (e.g. the unobserved cells of a validation set, :func:`collect_unobserved_logits`).
    """
    from scipy.optimize import minimize_scalar

    z = np.asarray(logits, np.float64).ravel()
    y = np.asarray(labels, np.float64).ravel()
    if z.shape != y.shape or not z.size:
        raise ConfigError(f"fit_temperature needs equally many (> 0) logits and labels, got {z.size} and {y.size}")
    if not np.all(np.isfinite(z)):
        raise PredictorError("fit_temperature: logits contain NaN or infinite values")
    if not np.all((y == 0.0) | (y == 1.0)):
        raise ConfigError("fit_temperature: labels must be 0 or 1")
    low, high = float(bounds[0]), float(bounds[1])
    if not 0.0 < low < high < math.inf:
        raise ConfigError(f"temperature bounds must satisfy 0 < low < high, got {bounds!r}")
    result = minimize_scalar(lambda log_t: logit_nll(z, y, math.exp(log_t)), bounds=(math.log(low), math.log(high)),
                             method="bounded", options={"xatol": tolerance})
    temperature = float(math.exp(result.x))
    return TemperatureFit(temperature=temperature, nll_before=logit_nll(z, y, 1.0), nll_after=logit_nll(z, y, temperature), cells=int(z.size))


def _dataset_chunks(data_dir: str | os.PathLike, limit: int | None, chunk_samples: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(windows, labels) float32 chunks of a local-window dataset folder, unpacked ``chunk_samples`` at a time."""
    from senseexpo_gym.research.dataset import WindowDataset, unpack_samples

    dataset = WindowDataset(data_dir)
    n = len(dataset) if limit is None else min(int(limit), len(dataset))
    for start in range(0, n, chunk_samples):
        stop = min(start + chunk_samples, n)
        yield unpack_samples(dataset.windows_bits[start:stop], dataset.labels_bits[start:stop], dataset.window_cells)


def collect_unobserved_logits(predictor: Any, windows: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The raw logits (float32) and labels (uint8) of the unobserved cells of a window batch."""
    mask = unobserved_mask(windows)
    logits = predictor.predict_logits(windows)
    return logits[mask].astype(np.float32), np.asarray(labels)[mask].astype(np.uint8)


def fit_predictor_temperature(predictor: Any, data_dir: str | os.PathLike, limit: int | None = None, chunk_samples: int = 64) -> TemperatureFit:
    """Fit the temperature of a :class:`TorchPredictor` on the unobserved cells of a dataset folder (its own temperature ignored).

    A dataset that may hold test floors is refused (:func:`senseexpo_gym.research.dataset.refuse_test_floors`).
    """
    from senseexpo_gym.research.dataset import refuse_test_floors

    if not hasattr(predictor, "predict_logits"):
        raise PredictorError(f"predictor {getattr(predictor, 'name', predictor)!r} exposes no logits; temperature scaling needs a TorchPredictor")
    refuse_test_floors(data_dir, "fitting temperatures")
    logits, labels = [], []
    for windows, window_labels in _dataset_chunks(data_dir, limit, chunk_samples):
        z, y = collect_unobserved_logits(predictor, windows, window_labels)
        logits.append(z)
        labels.append(y)
    return fit_temperature(np.concatenate(logits), np.concatenate(labels))


# --------------------------------------------------------------------------- the shipped temperatures record


def round_temperature(temperature: float, digits: int = SHIPPED_DIGITS) -> float:
    """``temperature`` rounded to ``digits`` significant digits (how the record ships it)."""
    return float(f"{float(temperature):.{digits}g}")


def dataset_identity(data_dir: str | os.PathLike, limit: int | None = None) -> dict[str, Any]:
    """What a fit on the first ``limit`` windows of ``data_dir`` used: the manifest's split / seed / size and a SHA-256 of those windows and labels."""
    from senseexpo_gym.research.dataset import WindowDataset

    dataset = WindowDataset(data_dir)
    manifest = dataset.manifest
    n = len(dataset) if limit is None else min(int(limit), len(dataset))
    digest = hashlib.sha256()
    for array in (dataset.windows_bits[:n], dataset.labels_bits[:n]):
        digest.update(np.ascontiguousarray(array).tobytes())
    subset = f" --floor-subset {manifest['floor_subset']}" if manifest.get("floor_subset") else ""
    return {
        "name": Path(data_dir).expanduser().resolve().name,
        "split": manifest.get("split"),
        "seed": manifest.get("seed"),
        "floor_subset": manifest.get("floor_subset"),
        "dataset_samples": manifest.get("samples"),
        "floors_used": len(manifest.get("floors_used") or []),
        "windows": n,
        "windows_sha256": digest.hexdigest(),
        "generated_by": f"senseexpo-dataset --split {manifest.get('split')} --samples {manifest.get('samples')} --seed {manifest.get('seed')}{subset}",
    }


def refit_shipped_entry(name: str, data_dir: str | os.PathLike, limit: int | None = None, chunk_samples: int = 64,
                        data: Mapping[str, Any] | None = None, command: str = "") -> dict[str, Any]:
    """The temperatures-record entry of shipped checkpoint ``name`` re-fitted on a validation folder (its current content hash included)."""
    from senseexpo_gym.predictors.pretrained import PRETRAINED, load_pretrained, pretrained_checkpoint_path

    if name not in PRETRAINED:
        raise ConfigError(f"{name!r} is not a shipped checkpoint; shipped: {sorted(PRETRAINED)}")
    path = pretrained_checkpoint_path(name)
    fit = fit_predictor_temperature(load_pretrained(name), data_dir, limit, chunk_samples)  # the bare checkpoint: T = 1
    data = dict(data) if data is not None else dataset_identity(data_dir, limit)
    data["cells"] = fit.cells
    return {
        "temperature": round_temperature(fit.temperature),
        "fitted_temperature": fit.temperature,
        "nll_before": fit.nll_before,
        "nll_after": fit.nll_after,
        "checkpoint": path.name,
        "checkpoint_sha256": content_sha256(path),
        "data": data,
        "command": command,
    }


def update_shipped_temperatures(
    data_dir: str | os.PathLike,
    names: Sequence[str] | None = None,
    limit: int | None = None,
    record_path: str | os.PathLike | None = None,
    command: str = "",
    chunk_samples: int = 64,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Re-fit the temperatures of the shipped checkpoints ``names`` (default: every one the record holds) and rewrite the record atomically.

    ``record_path`` defaults to the shipped record (``predictors/weights/temperatures.json``); a
    path that does not exist yet starts as a copy of the shipped record. Entries not in ``names``
    are kept as they were. ``data_dir`` must be a validation folder of training floors (refused
    otherwise). Returns the record written.
    """
    from senseexpo_gym.predictors.calibrated import check_temperature_record, read_temperature_record, temperatures_record_path
    from senseexpo_gym.research.dataset import refuse_test_floors

    refuse_test_floors(data_dir, "fitting temperatures")
    target = temperatures_record_path() if record_path is None else Path(record_path).expanduser()
    record = read_temperature_record(target if target.exists() else None)
    names = list(record["temperatures"]) if names is None else list(names)
    unknown = [name for name in names if name not in record["temperatures"]]
    if unknown:
        raise ConfigError(f"--update-shipped re-fits the shipped calibrated checkpoints {sorted(record['temperatures'])}; "
                          f"not among them: {', '.join(map(repr, unknown))}")
    data = dataset_identity(data_dir, limit)
    entries = dict(record["temperatures"])
    for name in names:
        if progress:
            progress(f"fitting the temperature of {name} on {data['windows']} windows of {data_dir}")
        entries[name] = refit_shipped_entry(name, data_dir, limit, chunk_samples, data=data, command=command)
    record = check_temperature_record({**record, "temperatures": entries}, str(target))
    atomic_write_bytes(target, (json.dumps(record, indent=1) + "\n").encode())
    return record


# --------------------------------------------------------------------------- evaluation + figure


def _image_scores(probabilities: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from senseexpo_gym.research.image_metrics import psnr, ssim

    return psnr(probabilities, labels, reduction="none"), ssim(probabilities, labels, reduction="none")


def evaluate_calibration(
    specs: Sequence[Any],
    data_dir: str | os.PathLike,
    limit: int | None = None,
    fit_dir: str | os.PathLike | None = None,
    fit_limit: int | None = None,
    n_bins: int = DEFAULT_BINS,
    chunk_samples: int = 64,
    image_scores: bool = True,
    progress: Callable[[str], None] | None = None,
    also_at: Mapping[Any, Sequence[tuple[str, float]]] | None = None,
) -> list[dict[str, Any]]:
    """Calibration rows for each predictor spec (name, checkpoint path or instance) on a local-window dataset.

    Each spec gives a row scored as it is (its own temperature). With ``fit_dir`` (a validation
    folder, never the test set), each torch predictor's temperature is also fitted there and a
    second row ``"<spec> @ T fitted"`` scores it with that temperature; the network runs once per
    chunk for both rows (the logits are reused). Row keys: ``predictor``, ``temperature``,
    ``samples``, ``cells``, ``ece``, ``nll``, ``brier``, ``band_fraction``, ``psnr``, ``ssim``
    (over whole windows, as in Table I; with ``image_scores``), ``reliability``, and for fitted
    rows ``fit_nll_before`` / ``fit_nll_after`` (logit-space NLL on ``fit_dir``). ``also_at`` maps a spec to extra
    ``(row name, temperature)`` rows scored from the same logits (a shipped ``-calibrated`` temperature without a
    second forward pass of its network).
    """
    from senseexpo_gym.predictors.registry import make_predictor

    _check_bins(n_bins)
    rows: list[dict[str, Any]] = []
    for spec in specs:
        predictor = make_predictor(spec)
        label = spec if isinstance(spec, (str, Path)) else getattr(predictor, "name", type(predictor).__name__)
        has_logits = hasattr(predictor, "predict_logits") and hasattr(predictor, "temperature")
        variants: list[tuple[str, float | None, dict[str, Any]]] = [(str(label), getattr(predictor, "temperature", None), {})]
        if fit_dir is not None and has_logits:
            if progress:
                progress(f"fitting the temperature of {label} on {fit_dir}")
            fit = fit_predictor_temperature(predictor, fit_dir, fit_limit, chunk_samples)
            variants.append((f"{label} @ T fitted", fit.temperature, {"fit_nll_before": fit.nll_before, "fit_nll_after": fit.nll_after}))
        extra_rows = list((also_at or {}).get(spec, ())) if isinstance(spec, (str, Path)) else []
        if extra_rows and not has_logits:
            raise ConfigError(f"also_at {label!r}: the predictor has no logits to re-scale (not a torch network)")
        for name, temperature in extra_rows:
            if not (isinstance(temperature, (int, float)) and math.isfinite(temperature) and temperature > 0):
                raise ConfigError(f"also_at {label!r} row {name!r}: temperature must be a finite number > 0, got {temperature!r}")
            variants.append((name, float(temperature), {}))
        accumulators = [CalibrationAccumulator(n_bins) for _ in variants]
        psnr_values: list[list[np.ndarray]] = [[] for _ in variants]
        ssim_values: list[list[np.ndarray]] = [[] for _ in variants]
        samples = 0
        if progress:
            progress(f"scoring {label} on {data_dir}")
        for windows, labels in _dataset_chunks(data_dir, limit, chunk_samples):
            samples += len(windows)
            logits = predictor.predict_logits(windows) if has_logits else None
            for i, (_, temperature, _) in enumerate(variants):
                if logits is not None:
                    import torch

                    probabilities = torch.sigmoid(torch.from_numpy(logits) / float(temperature)).numpy()
                else:
                    probabilities = np.asarray(predictor(windows), np.float32)
                accumulators[i].update_windows(probabilities, labels, windows)
                if image_scores:
                    p_values, s_values = _image_scores(probabilities, labels)
                    psnr_values[i].append(p_values)
                    ssim_values[i].append(s_values)
        for i, (name, temperature, extra) in enumerate(variants):
            result = accumulators[i].result()
            row: dict[str, Any] = {"predictor": name, "temperature": temperature if temperature is not None else "n/a", "samples": samples}
            row.update({key: result[key] for key in ("cells", "ece", "nll", "brier", "band_fraction")})
            if image_scores:
                row["psnr"] = float(np.mean(np.concatenate(psnr_values[i]))) if samples else float("nan")
                row["ssim"] = float(np.mean(np.concatenate(ssim_values[i]))) if samples else float("nan")
            row.update(extra)
            row["reliability"] = result["reliability"]
            rows.append(row)
    return rows


def save_reliability_figure(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike, title: str = "") -> Path:
    """Write a reliability-diagram PNG (matplotlib Agg, atomically): observed frequency vs mean predicted probability per bin.

    One curve per row (rows as :func:`evaluate_calibration` returns them, each with a
    ``reliability`` entry); the diagonal is perfect calibration, the grey band the planner's
    uncertain band; the lower panel shows how the unobserved cells spread over the bins.
    """
    if not rows:
        raise ConfigError("save_reliability_figure needs at least one row")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.0, 7.0), gridspec_kw={"height_ratios": [3, 1.3]}, sharex=True, constrained_layout=True)
    top.plot([0, 1], [0, 1], color="black", linestyle=":", linewidth=1, label="perfectly calibrated")
    for axis in (top, bottom):
        axis.axvspan(BAND[0], BAND[1], color="0.92", zorder=0)
    for row in rows:
        diagram = row["reliability"]
        counts = np.asarray(diagram["counts"], np.float64)
        mean_p = np.asarray(diagram["mean_predicted"], np.float64)
        frequency = np.asarray(diagram["observed_frequency"], np.float64)
        keep = counts > 0
        temperature = row.get("temperature")
        suffix = f", T={temperature:.3g}" if isinstance(temperature, float) else ""
        label = f"{row['predictor']}{suffix} (ECE {row['ece']:.3f})"
        (line,) = top.plot(mean_p[keep], frequency[keep], marker="o", markersize=3, linewidth=1.2, label=label)
        edges = np.asarray(diagram["edges"], np.float64)
        centres = 0.5 * (edges[:-1] + edges[1:])
        total = counts.sum()
        bottom.plot(centres, counts / total if total else counts, marker=".", color=line.get_color(), linewidth=1)
    top.set_xlim(0, 1)
    top.set_ylim(0, 1)
    top.set_ylabel("observed frequency of 'not free'")
    top.legend(fontsize=7, loc="upper left")
    top.set_title(title or "reliability over unobserved cells", fontsize=9)
    bottom.set_yscale("log")
    bottom.set_xlabel("predicted probability (bin)")
    bottom.set_ylabel("share of cells")
    return atomic_save_figure_png(fig, path, dpi=110)
