"""Figures of an evaluation (matplotlib, Agg backend): both coverage measures and the accuracies against T per policy.

One figure per dataset, four panels (:data:`PANELS`; measures as defined in :mod:`senseexpo_gym.metrics`):
observed coverage; map coverage (solid) with correct map coverage (dashed); map accuracy; and
prediction accuracy over the evaluation region (walls included). Each policy's line is the
mean over its episodes (maps x starts x seeds) and the band spans the 25th-75th percentiles.
An episode that ended before the longest one keeps its last value (exploration finished:
nothing more gets covered), the same convention as the summary's coverage AUC.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from senseexpo_gym.atomic import atomic_save_figure_png
from senseexpo_gym.evaluation.results import EvaluationResult

#: (y-axis label, trace columns): the first column is drawn solid with a 25-75 % band, a second one dashed.
PANELS = (
    ("observed coverage", ("coverage",)),
    ("map coverage (solid), correct map coverage (dashed)", ("map_coverage", "correct_map_coverage")),
    ("map accuracy (certain coverage-region cells)", ("map_accuracy",)),
    ("prediction accuracy (evaluation region, walls incl.)", ("prediction_accuracy",)),
)


def held_curves(result: EvaluationResult, dataset: str, policy: str, column: str) -> np.ndarray:
    """(episodes, T_max + 1) values of ``column`` per time step, each held at its last value after the episode ended."""
    episodes = [e for e in result.episodes
                if e.key.dataset == dataset and e.key.policy == policy and e.trace["T"] and e.termination != "error"]
    if not episodes:
        return np.zeros((0, 0))
    horizon = max(max(e.max_steps, e.trace["T"][-1]) for e in episodes)
    out = np.empty((len(episodes), horizon + 1))
    for i, e in enumerate(episodes):
        steps = np.asarray(e.trace["T"], dtype=int)
        values = np.asarray(e.trace[column], dtype=float)
        # value at T = the last recorded value at or before T
        idx = np.searchsorted(steps, np.arange(horizon + 1), side="right") - 1
        out[i] = values[np.clip(idx, 0, None)]
    return out


def plot_dataset(result: EvaluationResult, dataset: str, path: str | os.PathLike) -> Path:
    """Write the coverage / accuracy figure (:data:`PANELS`) of one dataset to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = (len(PANELS) + 1) // 2
    fig, axes = plt.subplots(rows, 2, figsize=(12, 4.2 * rows), constrained_layout=True, squeeze=False)
    for ax, (label, columns) in zip(np.ravel(axes), PANELS):
        for policy in result.policies():
            curves = held_curves(result, dataset, policy, columns[0])
            if curves.size == 0:
                continue
            t = np.arange(curves.shape[1])
            line, = ax.plot(t, curves.mean(axis=0), label=f"{policy} (n={curves.shape[0]})")
            lo, hi = np.percentile(curves, [25, 75], axis=0)
            ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.12, linewidth=0)
            for column in columns[1:]:
                ax.plot(t, held_curves(result, dataset, policy, column).mean(axis=0), color=line.get_color(), linestyle="--")
        ax.set_xlabel("time step T")
        ax.set_ylabel(label)
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    for ax in np.ravel(axes)[len(PANELS):]:
        ax.axis("off")
    fig.suptitle(f"{dataset}: mean over maps, starts and seeds (band: 25-75 %)")
    return atomic_save_figure_png(fig, path, dpi=110)


def plot_all(result: EvaluationResult, out_dir: str | os.PathLike) -> list[Path]:
    """One figure per dataset: ``<out_dir>/curves_<dataset>.png``."""
    return [plot_dataset(result, dataset, Path(out_dir) / f"curves_{dataset}.png") for dataset in result.datasets()]
