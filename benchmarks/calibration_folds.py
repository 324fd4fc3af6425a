"""Does a temperature fitted on floors a net never saw calibrate it better on other unseen floors?

The shipped temperatures are fitted on KTH XML training floors the nets trained on. The LaMa-S ensemble members
(``lama-s-subset-K``) each trained on one third of those floors, so the other two thirds are floors they never saw:
for each member this script splits its unseen floors into two halves by name, fits one temperature on the member's
own floors and one on half A, and scores ECE on half B with each (and the other way round). Training floors only:
a dataset holding test floors is refused.

    senseexpo-dataset --split train --samples 1024 --seed 3 --out /tmp/kth-val-1024
    python benchmarks/calibration_folds.py --data /tmp/kth-val-1024
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.predictors.checkpoint import load_checkpoint
from senseexpo_gym.predictors.pretrained import pretrained_checkpoint_path
from senseexpo_gym.predictors.registry import make_predictor
from senseexpo_gym.research.calibration import calibration_metrics, evaluate_calibration, fit_temperature, unobserved_mask
from senseexpo_gym.research.dataset import WindowDataset, floor_name, floor_subset, refuse_test_floors, split_maps, unpack_samples


def window_floors(data_dir: Path) -> list[str]:
    """The floor id of every window of a dataset folder (its shards' ``floor`` index into the manifest's ``floors``)."""
    manifest = json.loads((data_dir / "manifest.json").read_text())
    index = np.concatenate([np.load(data_dir / shard["file"])["floor"] for shard in manifest["shards"]])
    return [manifest["floors"][i] for i in index]


def unobserved_logits(spec: str, data_dir: Path, chunk: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(logits, labels, window index) of every unobserved cell of the dataset, the network's own temperature ignored."""
    predictor = make_predictor(spec)
    dataset = WindowDataset(data_dir)
    logits, labels, owner = [], [], []
    for start in range(0, len(dataset), chunk):
        stop = min(start + chunk, len(dataset))
        windows, window_labels = unpack_samples(dataset.windows_bits[start:stop], dataset.labels_bits[start:stop], dataset.window_cells)
        mask = unobserved_mask(windows)
        logits.append(predictor.predict_logits(windows)[mask].astype(np.float32))
        labels.append(window_labels[mask].astype(np.uint8))
        owner.append(np.repeat(np.arange(start, stop), mask.reshape(stop - start, -1).sum(1)))
    return np.concatenate(logits), np.concatenate(labels), np.concatenate(owner)


def ece_at(logits: np.ndarray, labels: np.ndarray, temperature: float) -> float:
    return float(calibration_metrics(1.0 / (1.0 + np.exp(-logits / temperature)), labels)["ece"])


def member_rows(spec: str, data_dir: Path, floors: list[str], max_cells: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Both directions (fit on half A, score half B; and B -> A) for one member trained on a floor subset."""
    subset = load_checkpoint(pretrained_checkpoint_path(spec))[1]["extra"]["dataset"]["floor_subset"]
    seen_floors = {floor_name(p) for p in floor_subset(split_maps("train", None), subset)}
    unseen = sorted({f for f in floors if f not in seen_floors})
    if len(unseen) < 2 or not any(f in seen_floors for f in floors):
        raise ConfigError(f"dataset {data_dir}: {spec} (trained on floor subset {subset}) needs windows on at least one of its own floors "
                          f"and two it never saw; the dataset has {len(set(floors)) - len(unseen)} and {len(unseen)}")
    halves = (set(unseen[0::2]), set(unseen[1::2]))
    z, y, owner = unobserved_logits(spec, data_dir)
    keep = rng.choice(len(z), size=min(len(z), max_cells), replace=False)
    z, y, owner = z[keep], y[keep], owner[keep]
    floor_of = np.array(floors)[owner]
    seen = np.isin(floor_of, list(seen_floors))
    t_seen = fit_temperature(z[seen], y[seen]).temperature
    rows = []
    for fit_half, score_half in ((0, 1), (1, 0)):
        fit = np.isin(floor_of, list(halves[fit_half]))
        score = np.isin(floor_of, list(halves[score_half]))
        t_unseen = fit_temperature(z[fit], y[fit]).temperature
        rows.append({"member": spec, "subset": subset, "direction": "AB"[fit_half] + "->" + "AB"[score_half],
                     "scored_floors": len(halves[score_half]), "scored_cells": int(score.sum()),
                     "not_free_seen": float(y[seen].mean()), "not_free_scored": float(y[score].mean()),
                     "T_seen": t_seen, "T_unseen": t_unseen, "ece_raw": ece_at(z[score], y[score], 1.0),
                     "ece_T_seen": ece_at(z[score], y[score], t_seen), "ece_T_unseen": ece_at(z[score], y[score], t_unseen)})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a train-split window dataset (senseexpo-dataset --split train)")
    parser.add_argument("--members", nargs="+", default=["lama-s-subset-0", "lama-s-subset-1", "lama-s-subset-2"])
    parser.add_argument("--own-floors", nargs="*", default=["senseexpo-s-calibrated"],
                        help="also score these predictors, with their shipped temperatures, on the whole dataset (floors they trained on)")
    parser.add_argument("--max-cells", type=int, default=4_000_000, help="unobserved cells drawn per member (memory)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    try:
        refuse_test_floors(args.data, "calibration_folds")
        floors = window_floors(args.data)
        rows = [row for spec in args.members for row in member_rows(spec, args.data, floors, args.max_cells, rng)]
    except ConfigError as exc:
        print(f"calibration_folds: {exc}", file=sys.stderr)
        return 2
    print(f"{len(floors)} windows of {len(set(floors))} training floors in {args.data}")
    print("member            trained on  fit->score  scored floors  not free: seen / scored  T seen  T unseen  ECE raw  @T seen  @T unseen")
    for row in rows:
        print(f"{row['member']:<18} {row['subset']:>9}  {row['direction']:>10}  {row['scored_floors']:>13}  {row['not_free_seen']:>15.3f} / "
              f"{row['not_free_scored']:.3f}  {row['T_seen']:>6.2f}  {row['T_unseen']:>8.2f}  {row['ece_raw']:>7.3f}  {row['ece_T_seen']:>7.3f}  "
              f"{row['ece_T_unseen']:>9.3f}")
    for row in evaluate_calibration(args.own_floors, args.data, image_scores=False) if args.own_floors else ():
        print(f"{row['predictor']} (T = {row['temperature']}) on the floors it trained on: ECE {row['ece']:.3f}, NLL {row['nll']:.3f}")
    mean_seen = np.mean([r["ece_T_seen"] for r in rows])
    mean_unseen = np.mean([r["ece_T_unseen"] for r in rows])
    print(f"mean ECE on unseen floors: {mean_seen:.3f} with the temperature of the member's own floors, {mean_unseen:.3f} with one "
          f"fitted on other unseen floors (ratio {mean_unseen / mean_seen:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
