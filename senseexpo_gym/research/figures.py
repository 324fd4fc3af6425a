"""Side-by-side figures of predictions (matplotlib, Agg backend), like the paper's Fig. 7 / Fig. 8.

One row per test sample: the observed input (free white, obstacle black, uncertain grey), the
ground truth, then one panel per predictor (and paradigm, for whole maps) showing its occupancy
probability (white = free, black = occupied). Saved atomically as PNG.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from senseexpo_gym.atomic import atomic_save_figure_png
from senseexpo_gym.core.grid import FREE, OCCUPIED
from senseexpo_gym.errors import ConfigError

#: Grey level of an uncertain (unobserved) cell in the input panel.
UNCERTAIN_GREY = 0.6


def observed_image(observed_codes: np.ndarray) -> np.ndarray:
    """Grey image of an observed map (uint8 codes): free 1.0, obstacle 0.0, uncertain :data:`UNCERTAIN_GREY`."""
    image = np.full(observed_codes.shape, UNCERTAIN_GREY, np.float32)
    image[observed_codes == FREE] = 1.0
    image[observed_codes == OCCUPIED] = 0.0
    return image


def window_codes(window: np.ndarray) -> np.ndarray:
    """uint8 codes (S, S) of a one-hot (3, S, S) predictor window (channel order = code order)."""
    return np.argmax(window, axis=0).astype(np.uint8)


def save_prediction_figure(
    rows: Sequence[dict[str, np.ndarray]], path: str | os.PathLike, title: str = "", panel_inches: float = 1.9
) -> Path:
    """Write a grid figure: each row is an ordered ``{panel title: image}``; "observed" holds codes, the rest occupancy in [0, 1]."""
    if not rows or not rows[0]:
        raise ConfigError("save_prediction_figure needs at least one row with at least one panel")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = list(rows[0])
    fig, axes = plt.subplots(len(rows), len(columns), figsize=(panel_inches * len(columns), panel_inches * len(rows) + 0.4),
                             squeeze=False, constrained_layout=True)
    for r, row in enumerate(rows):
        for c, name in enumerate(columns):
            ax = axes[r][c]
            image = observed_image(row[name]) if name == "observed" else 1.0 - np.asarray(row[name], np.float32)
            ax.imshow(image, cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(name, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    return atomic_save_figure_png(fig, path, dpi=100)


def spread_indices(n: int, k: int) -> list[int]:
    """``k`` sample indices spread evenly over ``range(n)`` (neighbouring samples often come from one episode)."""
    return sorted({int(i) for i in np.linspace(0, n - 1, num=min(k, n))}) if n > 0 else []


def window_figure_rows(specs: Sequence[str], data_dir: str | os.PathLike, samples: int = 4) -> list[dict[str, np.ndarray]]:
    """Figure rows for a local-window dataset: input, ground truth, each predictor's probabilities."""
    from senseexpo_gym.research.dataset import WindowDataset, unpack_samples
    from senseexpo_gym.predictors.registry import make_predictor

    dataset = WindowDataset(data_dir)
    picked = spread_indices(len(dataset), samples)
    windows, labels = unpack_samples(dataset.windows_bits[picked], dataset.labels_bits[picked], dataset.window_cells)
    rows = [{"observed": window_codes(w), "ground truth": label} for w, label in zip(windows, labels, strict=True)]
    for spec in specs:
        for row, probabilities in zip(rows, make_predictor(spec)(windows), strict=True):
            row[spec] = probabilities
    return rows


def global_figure_rows(specs: Sequence[str], data_dir: str | os.PathLike, paradigms: Sequence[str], samples: int = 4) -> list[dict[str, np.ndarray]]:
    """Figure rows for a whole-map dataset: observed map, ground truth, each predictor under each paradigm."""
    from senseexpo_gym.research.global_maps import load_global_dataset, predict_whole_map, predictor_window_cells
    from senseexpo_gym.predictors.registry import make_predictor

    all_samples = load_global_dataset(data_dir)
    chosen = [all_samples[i] for i in spread_indices(len(all_samples), samples)]
    rows = [{"observed": s.observed, "ground truth": s.label} for s in chosen]
    for spec in specs:
        predictor = make_predictor(spec)
        window_cells = predictor_window_cells(predictor)
        for paradigm in paradigms:
            for row, sample in zip(rows, chosen, strict=True):
                row[f"{spec} ({paradigm})"] = predict_whole_map(predictor, sample, paradigm, window_cells)
    return rows
