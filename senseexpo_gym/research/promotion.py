"""Continual training's gate: a retrained checkpoint replaces a shipped one only when it beats it on the validation split.

``senseexpo-promote --candidate runs/s-stage2.pt --shipped senseexpo-s --val-data datasets/kth-val`` scores both
networks on the same validation windows (PSNR and SSIM of the probabilities, :func:`~senseexpo_gym.research.training.
evaluate_windows`). The candidate *beats* the shipped weights when its PSNR is higher and its SSIM no lower. Only
then is it copied over the shipped file (atomically). Every attempt, promoted or not, is appended to the stage log
``predictors/weights/stages.json`` beside the checkpoints: the candidate's recipe steps, training time, dataset,
both scores and the decision. :func:`stage_table` renders the log for the model card. A promoted checkpoint changes
the weights its shipped temperature was fitted on, so the command says how to re-fit it (``senseexpo-calibrate --update-shipped``;
``tests/test_shipped_temperatures.py`` fails until that is done), and to re-export its ONNX graph where one ships.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

from senseexpo_gym.atomic import atomic_write_bytes, content_sha256
from senseexpo_gym.errors import ConfigError

STAGES_FORMAT = "senseexpo_gym.training_stages"
STAGES_NAME = "stages.json"


@dataclass(frozen=True)
class StageRecord:
    """One promotion attempt: what was tried against which shipped weights, both validation scores, the decision."""

    shipped: str
    candidate: str
    candidate_sha256: str
    shipped_sha256_before: str
    date: str
    steps: int | None
    elapsed_s: float | None
    dataset: Any
    validation: str
    windows: int
    candidate_psnr: float
    candidate_ssim: float
    shipped_psnr: float
    shipped_ssim: float
    promoted: bool
    note: str = ""


def beats(candidate: dict[str, float], shipped: dict[str, float]) -> bool:
    """True when ``candidate`` has the higher PSNR and an SSIM no lower than ``shipped``'s (both on the same windows)."""
    return candidate["psnr"] > shipped["psnr"] and candidate["ssim"] >= shipped["ssim"]


def stages_path(weights_dir: str | os.PathLike) -> Path:
    return Path(weights_dir) / STAGES_NAME


def read_stages(weights_dir: str | os.PathLike) -> list[StageRecord]:
    """The stage log (empty when there is none yet); a clear error for a malformed file."""
    path = stages_path(weights_dir)
    if not path.is_file():
        return []
    try:
        data = json.loads(path.read_text())
        if data.get("format") != STAGES_FORMAT:
            raise ValueError(f"format {data.get('format')!r}, expected {STAGES_FORMAT!r}")
        return [StageRecord(**entry) for entry in data["stages"]]
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"stage log {path}: malformed ({exc})") from exc


def append_stage(weights_dir: str | os.PathLike, record: StageRecord) -> Path:
    """Add ``record`` to the stage log (rewritten atomically)."""
    stages = [*read_stages(weights_dir), record]
    text = json.dumps({"format": STAGES_FORMAT, "stages": [asdict(s) for s in stages]}, indent=1)
    return atomic_write_bytes(stages_path(weights_dir), text.encode())


def stage_table(stages: Sequence[StageRecord]) -> str:
    """The stage log as a markdown table (for the model card)."""
    lines = ["| date | shipped | candidate | steps | training s | validation (windows) | candidate PSNR / SSIM | "
             "shipped PSNR / SSIM | promoted |", "|---|---|---|---|---|---|---|---|---|"]
    for s in stages:
        lines.append(f"| {s.date} | {s.shipped} | {Path(s.candidate).name} | {s.steps if s.steps is not None else 'n/a'} | "
                     f"{'n/a' if s.elapsed_s is None else f'{s.elapsed_s:.0f}'} | {Path(s.validation).name} ({s.windows}) | "
                     f"{s.candidate_psnr:.3f} / {s.candidate_ssim:.4f} | {s.shipped_psnr:.3f} / {s.shipped_ssim:.4f} | "
                     f"{'yes' if s.promoted else 'no'} |")
    return "\n".join(lines)


def promote(candidate: str | os.PathLike, shipped: str, val_dir: str | os.PathLike, val_samples: int | None = None,
            note: str = "", dry_run: bool = False, weights_dir: str | os.PathLike | None = None) -> StageRecord:
    """Score ``candidate`` and the shipped ``shipped`` on ``val_dir``; copy the candidate over the shipped file when it
    :func:`beats` it (not with ``dry_run``); record the attempt in the stage log. Returns the record.

    ``weights_dir``: the folder of the shipped file and the stage log (default: the installed package's weights)."""
    import torch

    from senseexpo_gym.predictors.checkpoint import load_checkpoint
    from senseexpo_gym.predictors.pretrained import PRETRAINED, pretrained_checkpoint_path
    from senseexpo_gym.research.dataset import load_split_arrays, refuse_test_floors
    from senseexpo_gym.research.training import evaluate_windows

    if shipped not in PRETRAINED:
        raise ConfigError(f"--shipped {shipped!r}: not a shipped predictor (shipped: {sorted(PRETRAINED)})")
    candidate = Path(candidate)
    if not candidate.is_file():
        raise ConfigError(f"candidate checkpoint {candidate} does not exist")
    refuse_test_floors(val_dir, "promotion (checkpoint selection)")
    installed = pretrained_checkpoint_path(shipped)
    target_dir = Path(weights_dir) if weights_dir is not None else installed.parent
    shipped_path = target_dir / installed.name
    if not shipped_path.is_file():
        raise ConfigError(f"weights folder {target_dir}: no {installed.name} to compare with (the shipped {shipped})")
    new_model, meta = load_checkpoint(candidate)
    old_model, old_meta = load_checkpoint(shipped_path)
    if meta["arch"] != old_meta["arch"] or new_model.config != old_model.config:  # configs compared with defaults filled in
        raise ConfigError(f"candidate {candidate} is a {meta['arch']} with another config than the shipped {shipped} "
                          f"({old_meta['arch']}): it cannot replace it")
    windows, labels = load_split_arrays(val_dir, limit=val_samples)
    device = torch.device("cpu")
    scores_new = evaluate_windows(new_model, windows, labels, device)
    scores_old = evaluate_windows(old_model, windows, labels, device)
    promoted = beats(scores_new, scores_old) and not dry_run
    extra = meta.get("extra", {})
    record = StageRecord(
        shipped=shipped, candidate=str(candidate), candidate_sha256=content_sha256(candidate),
        shipped_sha256_before=content_sha256(shipped_path), date=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d"),
        steps=extra.get("step"), elapsed_s=extra.get("elapsed_s"), dataset=extra.get("dataset"), validation=str(val_dir),
        windows=int(len(windows)), candidate_psnr=scores_new["psnr"], candidate_ssim=scores_new["ssim"],
        shipped_psnr=scores_old["psnr"], shipped_ssim=scores_old["ssim"], promoted=promoted,
        note=note + (" (dry run)" if dry_run else ""))
    if promoted:
        atomic_write_bytes(target_dir / shipped_path.name, candidate.read_bytes())
    append_stage(target_dir, record)
    return record


__all__ = ["StageRecord", "beats", "read_stages", "append_stage", "stage_table", "promote", "STAGES_NAME"]
