"""Whole-map test set and the global-vs-local prediction comparison (paper Sec. IV-C, "Pred. Robust.").

The paper tests robustness on HouseExpo, unseen in training, with two prediction paradigms:

* **global**: the predictor sees the whole observed map at once (MapEx's paradigm); here the
  map is centred on a square canvas whose side is a multiple of :data:`CANVAS_MULTIPLE_CELLS`
  (off-map canvas cells are "uncertain", as off-map cells of a local window are) and predicted
  in one forward pass;
* **local**: the predictor only ever sees (S, S) windows centred on the robot, and the global
  predicted map is built from them by the env's own fusion rule
  (:func:`~senseexpo_gym.core.belief.fuse_newest_prediction`: each unobserved cell keeps the
  newest window's value), replayed over the poses at which the env would have predicted.

Both paradigms read the same final observed map (so they get the same information) and their
unobserved cells are scored against the ground truth; observed cells are exact in both (free 0,
obstacle 1). Cells no window reached keep the uninformed 0.5.

A sample is one exploring episode stopped at a random step: ``observed`` (uint8 codes of the
whole map), ``label`` (1 = ground truth not free) and ``poses_rc`` (the robot cell at reset and
every ``predict_every_steps`` steps after, in time order: when the env runs its predictor). Storage: ``sample_00000.npz`` ... plus
``manifest.json`` (format :data:`GLOBAL_DATASET_FORMAT`), all written atomically; the same
seed, maps and arguments give byte-identical files.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from senseexpo_gym.atomic import atomic_write, atomic_write_bytes
from senseexpo_gym.core.belief import encode_window_into, fuse_newest_prediction, window_bounds
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN
from senseexpo_gym.errors import ConfigError, MapFormatError
from senseexpo_gym.loaders.splits import refuse_test_maps
from senseexpo_gym.predictors.base import Predictor
from senseexpo_gym.research.dataset import (
    MANIFEST_NAME,
    RESOLUTION_M,
    DriverConfig,
    FloorSimulator,
    floor_name,
    fresh_output_folder,
    read_manifest,
    require_int_at_least,
)
from senseexpo_gym.research.image_metrics import psnr, ssim

GLOBAL_DATASET_FORMAT = "senseexpo_gym.global_map_dataset"
GLOBAL_DATASET_FORMAT_VERSION = 1
CANVAS_MULTIPLE_CELLS = 64
PARADIGMS = ("global", "local")
UNINFORMED_PROBABILITY = 0.5
#: An episode whose robot has already seen this fraction of the map's free cells is not stored.
FULLY_OBSERVED_FRACTION = 0.98


@dataclass(frozen=True)
class GlobalSample:
    """One whole-map test case: the observed map at the stop step, its ground truth, and the prediction poses."""

    name: str
    observed: np.ndarray
    label: np.ndarray
    poses_rc: np.ndarray

    @property
    def unobserved(self) -> np.ndarray:
        """Boolean mask of the cells the robot has not observed (the cells a predictor is scored on)."""
        return self.observed == UNKNOWN


def generate_global_dataset(
    maps: Sequence[Path],
    out_dir: str | os.PathLike,
    seed: int,
    episodes_per_map: int = 2,
    stop_steps: tuple[int, int] = (5, 40),
    predict_every_steps: int = 5,
    split: str = "custom",
    progress: bool = False,
) -> dict[str, Any]:
    """Run ``episodes_per_map`` exploring episodes on every map, each stopped at a random step in ``stop_steps``.

    Returns the manifest (also written to ``out_dir/manifest.json``). Earlier samples in
    ``out_dir`` are deleted first. Maps the library cannot load are skipped and listed; an
    episode that has seen :data:`FULLY_OBSERVED_FRACTION` of the free cells (a tiny house seen
    whole from its start) is dropped and counted as ``skipped_fully_observed``.
    """
    maps = [Path(p) for p in maps]
    if not maps:
        raise ConfigError("generate_global_dataset needs at least one map path")
    if split == "train":
        refuse_test_maps(maps, "generate_global_dataset(split='train')")
    require_int_at_least("episodes_per_map", episodes_per_map)
    require_int_at_least("predict_every_steps", predict_every_steps)
    try:
        low, high = stop_steps
    except (TypeError, ValueError):
        raise ConfigError(f"stop_steps must be a (low, high) pair of ints, got {stop_steps!r}") from None
    require_int_at_least("stop_steps[0]", low)
    require_int_at_least("stop_steps[1]", high, low)
    out = fresh_output_folder(out_dir, "sample_*.npz")
    rng = np.random.default_rng(seed)
    driver = DriverConfig(max_steps_per_episode=high)
    records: list[dict[str, Any]] = []
    fully_observed = 0
    unusable: dict[str, str] = {}
    from tqdm import tqdm

    started = time.perf_counter()
    for path in tqdm(maps, desc=f"global maps {split}", unit="map", disable=not progress, dynamic_ncols=True):
        try:
            simulator = FloorSimulator(path, 64, driver)
        except (ValueError, FileNotFoundError) as exc:
            unusable[str(path)] = str(exc)
            continue
        label = (simulator.grid.cells != FREE).astype(np.uint8)
        for _ in range(episodes_per_map):
            stop_step, episode_seed = int(rng.integers(low, high + 1)), int(rng.integers(2**31))
            poses = []
            for step, centre in enumerate(simulator.drive(episode_seed, rng, include_start=True)):
                if step % predict_every_steps == 0:  # the env predicts at reset and every k steps
                    poses.append(centre)
                if step == stop_step:
                    break
            observed = simulator.observed.copy()
            free_truth = max(int((label == 0).sum()), 1)
            if (observed == FREE).sum() >= FULLY_OBSERVED_FRACTION * free_truth:
                fully_observed += 1  # nothing inside the map is left to predict: not a test of prediction
                continue
            file = f"sample_{len(records):05d}.npz"
            arrays = {"observed": observed, "label": label, "poses_rc": np.asarray(poses, np.int32).reshape(-1, 2)}
            atomic_write(out / file, lambda stream, arrays=arrays: np.savez_compressed(stream, **arrays))
            records.append({"file": file, "map": floor_name(path), "shape": list(observed.shape), "stop_step": stop_step,
                            "predictions": len(poses), "observed_free_fraction": round(float((observed == FREE).sum()) / free_truth, 4)})
    if not records:
        raise MapFormatError(f"no whole-map sample from {len(maps)} map(s): {fully_observed} episode(s) saw the whole map, "
                             f"{len(unusable)} map(s) unusable" + "".join(f"; {k}: {v}" for k, v in list(unusable.items())[:3]))
    manifest = {
        "format": GLOBAL_DATASET_FORMAT, "format_version": GLOBAL_DATASET_FORMAT_VERSION, "split": split, "seed": int(seed),
        "samples": len(records), "resolution_m": RESOLUTION_M, "label": "1 = ground truth not free, 0 = free",
        "episodes_per_map": episodes_per_map, "stop_steps": [low, high], "predict_every_steps": predict_every_steps,
        "records": records, "skipped_fully_observed": fully_observed, "unusable_maps": unusable, "generation_s": round(time.perf_counter() - started, 2),
    }
    atomic_write_bytes(out / MANIFEST_NAME, json.dumps(manifest, indent=2).encode())
    return manifest


def is_global_dataset(data_dir: str | os.PathLike) -> bool:
    """Whether ``data_dir`` holds a whole-map dataset (rather than a local-window one)."""
    path = Path(data_dir).expanduser() / MANIFEST_NAME
    try:
        return json.loads(path.read_text()).get("format") == GLOBAL_DATASET_FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def load_global_dataset(data_dir: str | os.PathLike, limit: int | None = None) -> list[GlobalSample]:
    """The samples of a whole-map dataset folder (the first ``limit``), with clear errors for missing or foreign files."""
    folder = Path(data_dir).expanduser()
    manifest = read_manifest(folder, GLOBAL_DATASET_FORMAT, GLOBAL_DATASET_FORMAT_VERSION)
    samples = []
    for record in manifest["records"][:limit]:
        file = folder / record["file"]
        try:
            with np.load(file) as archive:
                observed, label, poses = archive["observed"], archive["label"], archive["poses_rc"]
        except (OSError, KeyError, ValueError) as exc:
            raise MapFormatError(f"whole-map sample {file} cannot be read ({type(exc).__name__}: {exc})") from exc
        if observed.shape != label.shape or observed.ndim != 2 or poses.ndim != 2 or poses.shape[1:] != (2,):
            raise MapFormatError(f"whole-map sample {file}: observed {observed.shape}, label {label.shape}, poses {poses.shape} do not fit together")
        if not np.isin(observed, (FREE, UNKNOWN, OCCUPIED)).all():
            raise MapFormatError(f"whole-map sample {file}: observed holds codes other than {FREE}, {UNKNOWN}, {OCCUPIED}")
        samples.append(GlobalSample(record["map"], observed, label, poses))
    return samples


def observed_prior(observed: np.ndarray) -> np.ndarray:
    """float32 map of what is known: observed free 0, observed obstacle 1, unobserved :data:`UNINFORMED_PROBABILITY`."""
    prior = np.full(observed.shape, UNINFORMED_PROBABILITY, np.float32)
    prior[observed == FREE] = 0.0
    prior[observed == OCCUPIED] = 1.0
    return prior


def canvas_cells(shape: tuple[int, int], multiple: int = CANVAS_MULTIPLE_CELLS) -> int:
    """Side of the square canvas that holds a map of ``shape``: the longer side rounded up to ``multiple``."""
    return int(math.ceil(max(shape) / multiple) * multiple)


def predict_global(predictor: Predictor, observed: np.ndarray) -> np.ndarray:
    """The global paradigm: one prediction over the whole observed map (centred on a square canvas)."""
    side = canvas_cells(observed.shape)
    centre = (observed.shape[0] // 2, observed.shape[1] // 2)
    canvas = np.zeros((1, 3, side, side), np.float32)
    encode_window_into(observed, centre, canvas[0])
    probabilities = predictor(canvas)[0]
    on_map, in_window = window_bounds(observed.shape, centre, side)
    predicted = observed_prior(observed)
    fuse_newest_prediction(predicted[on_map.slices], observed[on_map.slices], probabilities[in_window.slices])
    return predicted


def predict_local(predictor: Predictor, observed: np.ndarray, poses_rc: np.ndarray, window_cells: int = 256, batch_size: int = 16) -> np.ndarray:
    """The local paradigm: robot-centred windows at ``poses_rc`` (time order), fused newest-first as the env does."""
    predicted = observed_prior(observed)
    windows = np.zeros((batch_size, 3, window_cells, window_cells), np.float32)
    for start in range(0, len(poses_rc), batch_size):
        batch = poses_rc[start : start + batch_size]
        for i, centre in enumerate(batch):
            encode_window_into(observed, (int(centre[0]), int(centre[1])), windows[i])
        probabilities = predictor(windows[: len(batch)])
        for i, centre in enumerate(batch):
            on_map, in_window = window_bounds(observed.shape, (int(centre[0]), int(centre[1])), window_cells)
            if not on_map.is_empty:
                fuse_newest_prediction(predicted[on_map.slices], observed[on_map.slices], probabilities[i][in_window.slices])
    return predicted


def predictor_window_cells(predictor: Predictor, default: int = 256) -> int:
    """The window side a torch predictor was built for (its model config's ``window_cells``), else ``default``."""
    return int(getattr(getattr(getattr(predictor, "model", None), "config", None), "window_cells", default))


def predict_whole_map(predictor: Predictor, sample: GlobalSample, paradigm: str, window_cells: int | None = None) -> np.ndarray:
    """The whole predicted map of ``sample`` under ``paradigm`` ("global" or "local"; local windows of ``window_cells``)."""
    if paradigm == "global":
        return predict_global(predictor, sample.observed)
    if paradigm == "local":
        return predict_local(predictor, sample.observed, sample.poses_rc, window_cells or predictor_window_cells(predictor))
    raise ConfigError(f"unknown prediction paradigm {paradigm!r}; known: {', '.join(PARADIGMS)}")


def score_global_prediction(predicted: np.ndarray, sample: GlobalSample) -> dict[str, float]:
    """PSNR / SSIM of a whole predicted map against the ground truth, and PSNR over the unobserved cells only."""
    label = sample.label.astype(np.float64)
    mask = sample.unobserved
    mse_unobserved = float(np.mean((predicted[mask] - label[mask]) ** 2)) if mask.any() else 0.0
    return {
        "psnr": float(psnr(predicted.astype(np.float64), label)),
        "ssim": float(ssim(predicted.astype(np.float64), label)),
        "psnr_unobserved": math.inf if mse_unobserved == 0 else 10.0 * math.log10(1.0 / mse_unobserved),
    }


def evaluate_global_paradigms(
    specs: Sequence[str], data_dir: str | os.PathLike, paradigms: Sequence[str] = PARADIGMS, limit: int | None = None, progress: bool = False
) -> list[dict[str, Any]]:
    """One row per (predictor, paradigm): mean PSNR / SSIM over whole maps and PSNR over unobserved cells."""
    from tqdm import tqdm

    from senseexpo_gym.predictors.nets import count_parameters
    from senseexpo_gym.predictors.registry import make_predictor

    unknown = [p for p in paradigms if p not in PARADIGMS]
    if unknown:
        raise ConfigError(f"unknown prediction paradigm(s) {unknown}; known: {', '.join(PARADIGMS)}")
    samples = load_global_dataset(data_dir, limit)
    rows = []
    for spec in specs:
        predictor = make_predictor(spec)
        model = getattr(predictor, "model", None)
        window_cells = predictor_window_cells(predictor)
        for paradigm in paradigms:
            scores = []
            for sample in tqdm(samples, desc=f"{spec} {paradigm}", unit="map", disable=not progress, dynamic_ncols=True):
                scores.append(score_global_prediction(predict_whole_map(predictor, sample, paradigm, window_cells), sample))
            finite = [s["psnr_unobserved"] for s in scores if math.isfinite(s["psnr_unobserved"])]
            rows.append({
                "predictor": spec, "paradigm": paradigm, "params": count_parameters(model) if model is not None else 0,
                "samples": len(samples), "psnr": float(np.mean([s["psnr"] for s in scores])),
                "ssim": float(np.mean([s["ssim"] for s in scores])),
                "psnr_unobserved": float(np.mean(finite)) if finite else math.inf,
            })
    return rows
