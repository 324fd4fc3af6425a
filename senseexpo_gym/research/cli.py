"""Command-line entry points for the predictors: ``senseexpo-dataset``, ``senseexpo-train``, ``senseexpo-eval-predictor``, ``senseexpo-calibrate``.

Each ``*_main(argv)`` parses its arguments, runs, and returns a process exit status (0 = ok,
2 = bad input: a bad flag, a missing or foreign file, an unwritable output folder or a full disk
is printed as one line, ``<prog>: error: ...``, no traceback; see :mod:`senseexpo_gym.cli_common`).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from senseexpo_gym.atomic import atomic_write_bytes
from senseexpo_gym.cli_common import OneLineArgumentParser, check_predictor_specs, fail, require_writable_folder, run_main
from senseexpo_gym.errors import ConfigError

DEFAULT_DATASET_NAMES = {"train": "kth-train", "test": "kth-test", "houseexpo": "houseexpo-test"}
DEFAULT_GLOBAL_DATASET_NAMES = {"train": "kth-train-global", "test": "kth-test-global", "houseexpo": "houseexpo-global"}
#: Table columns (row keys) and their titles, in display order; a table shows the ones its rows have.
COLUMN_TITLES = {
    "predictor": "Predictor", "paradigm": "Paradigm", "params": "Params", "samples": "Samples", "psnr": "PSNR (dB)",
    "ssim": "SSIM", "psnr_unobserved": "PSNR unobserved (dB)", "lpips_alex": "LPIPS (Alex)", "fid": "FID",
}
#: Columns of the ``--calibration`` table (scores over the unobserved cells; PSNR / SSIM over whole windows).
CALIBRATION_COLUMN_TITLES = {
    "predictor": "Predictor", "temperature": "T", "samples": "Windows", "cells": "Unobserved cells", "ece": "ECE", "nll": "NLL (nats)",
    "brier": "Brier", "band_fraction": "Cells in 0.10-0.90", "psnr": "PSNR (dB)", "ssim": "SSIM",
}


DATASET_PROG = "senseexpo-dataset"
TRAIN_PROG = "senseexpo-train"
EVAL_PROG = "senseexpo-eval-predictor"
CALIBRATE_PROG = "senseexpo-calibrate"


def require_writable_parent(path: Path, what: str) -> None:
    """Refuse (before any work) an output file whose folder cannot be written or that is itself a folder."""
    if Path(path).expanduser().is_dir():
        raise ConfigError(f"{what} {path} is a folder; give the file to write")
    require_writable_folder(Path(path).expanduser().parent, f"{what} folder")


# --------------------------------------------------------------------------- senseexpo-dataset


def dataset_main(argv: Sequence[str] | None = None) -> int:
    """``senseexpo-dataset --split train|test|houseexpo --samples N [--out DIR] [--seed S] [--global-maps]``: generate a dataset."""
    from senseexpo_gym.research.dataset import (
        SPLITS,
        default_dataset_dir,
        generate_dataset,
        floor_subset,
        split_maps,
    )
    from senseexpo_gym.research.global_maps import generate_global_dataset

    parser = OneLineArgumentParser(prog=DATASET_PROG, description="Generate predictor training / test samples with the simulator.")
    parser.add_argument("--split", choices=SPLITS, required=True, help="train: KTH XML training floors; test: KTH test floors; houseexpo: HouseExpo PNGs")
    parser.add_argument("--samples", type=int, default=None, help="number of (window, label) pairs (local windows; required without --global-maps)")
    parser.add_argument("--global-maps", action="store_true",
                        help="whole-map samples for the global-vs-local robustness test instead of local windows (every map of the split)")
    parser.add_argument("--episodes-per-map", type=int, default=2, help="with --global-maps: episodes (samples) per map")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default ~/.cache/senseexpo_gym/datasets/<split name>, or $SENSEEXPO_DATASETS/...)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--window-cells", type=int, default=256, help="window side in 0.1 m cells")
    parser.add_argument("--shard-samples", type=int, default=500)
    parser.add_argument("--data-root", type=Path, default=None, help="folder holding kth/ and houseexpo/ (default: $SENSEEXPO_DATA or ../shared/maps)")
    parser.add_argument("--floor-subset", default=None, metavar="K/N",
                        help="use only the K-th of N disjoint floor subsets of the split (every N-th floor by name), e.g. for ensemble members")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if not args.global_maps and args.samples is None:
        return fail(DATASET_PROG, "--samples is required for a local-window dataset (or pass --global-maps)")
    name = DEFAULT_DATASET_NAMES[args.split] if not args.global_maps else DEFAULT_GLOBAL_DATASET_NAMES[args.split]
    out = args.out if args.out is not None else default_dataset_dir(name)

    def run() -> int:
        maps = split_maps(args.split, args.data_root)
        if args.floor_subset is not None:
            maps = floor_subset(maps, args.floor_subset)
        require_writable_folder(out, "output folder")
        if args.global_maps:
            manifest = generate_global_dataset(maps, out, args.seed, episodes_per_map=args.episodes_per_map, split=args.split,
                                               progress=not args.no_progress)
            print(f"{manifest['samples']} whole-map samples from {len(maps)} maps in {manifest['generation_s']} s "
                  f"({manifest['skipped_fully_observed']} fully observed episodes skipped) -> {out}")
            _print_unusable(manifest.get("unusable_maps", {}))
            return 0
        manifest = generate_dataset(
            maps, out, args.samples, args.seed, split=args.split,
            window_cells=args.window_cells, shard_samples=args.shard_samples, progress=not args.no_progress,
            floor_subset=args.floor_subset,
        )
        print(f"{manifest['samples']} samples from {len(manifest['floors_used'])} floors in {manifest['generation_s']} s "
              f"({manifest['samples_per_s']} samples/s) -> {out}")
        _print_unusable(manifest.get("unusable_floors", {}))
        return 0

    return run_main(DATASET_PROG, run, output=out)


def _print_unusable(unusable: dict[str, str]) -> None:
    """One line per map the generator skipped, with the reason (also in the manifest)."""
    if unusable:
        print(f"{len(unusable)} unusable floor(s) skipped (listed in manifest.json):")
        for path, why in unusable.items():
            print(f"  {path}: {why}")


# --------------------------------------------------------------------------- senseexpo-train


def _load_config_file(path: Path) -> dict[str, Any]:
    """The TrainConfig fields of a JSON or YAML file (keys with '-' or '_'); a :class:`ConfigError` naming the file otherwise."""
    import yaml

    if not path.is_file():
        raise ConfigError(f"training config file {path} does not exist" if not path.exists() else f"training config file {path} is not a file")
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        raise ConfigError(f"training config file {path} is not a text (JSON or YAML) file ({exc.reason} at byte {exc.start})") from exc
    kind = "YAML" if path.suffix.lower() in (".yaml", ".yml") else "JSON"
    try:
        values = yaml.safe_load(text) if kind == "YAML" else json.loads(text)
    except (yaml.YAMLError, json.JSONDecodeError) as exc:
        raise ConfigError(f"training config file {path} is not valid {kind} ({exc})") from exc
    if not isinstance(values, dict):
        raise ConfigError(f"training config file {path} must hold a mapping of TrainConfig fields")
    return {key.replace("-", "_"): value for key, value in values.items()}


def train_main(argv: Sequence[str] | None = None) -> int:
    """``senseexpo-train [--config FILE] --data DIR --out FILE.pt [--arch senseexpo-s] ...``: train (or resume) a predictor."""
    from senseexpo_gym.research.training import TrainConfig, train

    fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
    parser = OneLineArgumentParser(prog=TRAIN_PROG, description="Adversarial training of an occupancy predictor (resumes when <out>.resume.pt exists).")
    parser.add_argument("--config", type=Path, default=None, help="JSON or YAML file of TrainConfig fields; flags override it")
    parser.add_argument("--data", dest="data_dir", default=None, help="training dataset folder (senseexpo-dataset output)")
    parser.add_argument("--val-data", dest="val_dir", default=None, help="validation dataset folder (PSNR / SSIM every --val-every steps)")
    parser.add_argument("--out", default=None, help="model checkpoint to write (.pt)")
    for name in ("arch", "steps", "time_budget_s", "batch_size", "lr", "disc_lr", "adv_weight", "resnet_pl_weight", "l1_weight", "bce_weight",
                 "seed", "val_every", "val_samples", "checkpoint_every", "num_threads", "device", "init_from", "accumulate_steps",
                 "lr_schedule", "warmup_steps", "lr_min_fraction", "ema_decay", "ema_start_step", "teacher", "distill_weight",
                 "init_matching_from"):
        kind = {"arch": str, "device": str, "init_from": str, "teacher": str, "init_matching_from": str, "lr_schedule": str, "steps": int, "batch_size": int, "seed": int,
                "val_every": int, "val_samples": int, "checkpoint_every": int, "num_threads": int, "accumulate_steps": int,
                "warmup_steps": int, "ema_start_step": int}.get(name, float)
        parser.add_argument("--" + name.replace("_", "-"), dest=name, type=kind, default=None, help=f"default {fields[name].default!r}")
    parser.add_argument("--augment", dest="augment", action="store_true", default=None,
                        help="the 8 rotations / flips of each window as augmentation (default off)")
    parser.add_argument("--prune-decoder", dest="prune_decoder", action="store_true", default=None,
                        help="with --init-matching-from: a narrower decoder starts as the checkpoint's, pruned to the channels "
                             "with the largest BatchNorm scales (default: fresh)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)

    def run() -> int:
        values = _load_config_file(args.config) if args.config is not None else {}
        values.update({k: v for k, v in vars(args).items() if k in fields and v is not None})
        if args.no_progress:
            values["progress"] = False
        missing = [name for name in ("data_dir", "out") if name not in values]
        if missing:
            return fail(TRAIN_PROG, f"missing {', '.join('--data' if m == 'data_dir' else '--out' for m in missing)} (or the same keys in --config)")
        unknown = sorted(set(values) - set(fields))
        if unknown:
            return fail(TRAIN_PROG, f"unknown training config key(s) {unknown}; known: {sorted(fields)}")
        config = TrainConfig(**values)
        require_writable_parent(Path(config.out), "checkpoint")
        result = train(config)
        last = result.history[-1] if result.history else {}
        print(f"trained {result.step} steps in {result.elapsed_s:.0f} s -> {result.checkpoint}"
              + (f"; last validation PSNR {last['psnr']:.3f} dB, SSIM {last['ssim']:.4f}" if last else ""))
        return 0

    return run_main(TRAIN_PROG, run, output=args.out)


# --------------------------------------------------------------------------- senseexpo-eval-predictor


def evaluate_predictors(specs: Sequence[str], data_dir: str | Path, limit: int | None = None, with_perceptual: bool = True,
                        chunk_samples: int = 64) -> list[dict[str, Any]]:
    """One Table-I-style row per predictor spec (registered name or checkpoint path) on a dataset folder.

    PSNR / SSIM are per-window values averaged over the set, computed chunk by chunk (the packed
    dataset is unpacked ``chunk_samples`` at a time); LPIPS (AlexNet) and FID only when their
    backbone weights are on this machine, else the row says "n/a (weights absent)".
    """
    import numpy as np

    from senseexpo_gym.research.dataset import WindowDataset, unpack_samples
    from senseexpo_gym.research.image_metrics import (
        LPIPS,
        FIDInceptionV3,
        find_weights_file,
        pretrained_fid,
        psnr,
        ssim,
    )
    from senseexpo_gym.predictors.nets import count_parameters
    from senseexpo_gym.predictors.registry import make_predictor

    dataset = WindowDataset(data_dir)
    n = len(dataset) if limit is None else min(int(limit), len(dataset))
    absent = "n/a (weights absent)"
    lpips_alex: Any = None
    fid_available = False
    if with_perceptual:
        try:
            lpips_alex = LPIPS.pretrained("alex")
        except FileNotFoundError:  # MapNotFoundError: the backbone weights are not on this machine
            lpips_alex = None
        try:
            find_weights_file(FIDInceptionV3.WEIGHTS_FILE, "FID")
            fid_available = True
        except FileNotFoundError:
            fid_available = False
    keep_maps = lpips_alex is not None or fid_available
    rows = []
    for spec in specs:
        predictor = make_predictor(spec)
        model = getattr(predictor, "model", None)
        psnr_values, ssim_values, kept_predictions, kept_labels = [], [], [], []
        for start in range(0, n, chunk_samples):
            stop = min(start + chunk_samples, n)
            windows, labels = unpack_samples(dataset.windows_bits[start:stop], dataset.labels_bits[start:stop], dataset.window_cells)
            predictions = np.concatenate([predictor(windows[i : i + 16]) for i in range(0, len(windows), 16)])
            psnr_values.append(psnr(predictions, labels, reduction="none"))
            ssim_values.append(ssim(predictions, labels, reduction="none"))
            if keep_maps:
                kept_predictions.append(predictions)
                kept_labels.append(labels)
        row: dict[str, Any] = {
            "predictor": spec,
            "params": count_parameters(model) if model is not None else 0,
            "samples": n,
            "psnr": float(np.mean(np.concatenate(psnr_values))),
            "ssim": float(np.mean(np.concatenate(ssim_values))),
            "lpips_alex": "n/a (not computed)",
            "fid": "n/a (not computed)",
        }
        if with_perceptual:
            all_predictions = np.concatenate(kept_predictions) if keep_maps else None
            all_labels = np.concatenate(kept_labels) if keep_maps else None
            row["lpips_alex"] = float(lpips_alex(all_predictions, all_labels)) if lpips_alex is not None else absent
            row["fid"] = float(pretrained_fid(all_predictions, all_labels)) if fid_available else absent
        rows.append(row)
    return rows


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "inf" if math.isinf(value) else f"{value:.4f}" if abs(value) < 10 else f"{value:.3f}"
    if isinstance(value, int) and value > 10_000:
        return f"{value / 1e6:.2f}M"
    return str(value)


def rows_to_markdown(rows: Sequence[dict[str, Any]], title: str = "", titles: dict[str, str] | None = None) -> str:
    """The rows as a markdown table, columns in ``titles`` (default :data:`COLUMN_TITLES`) order (those the first row has)."""
    titles = COLUMN_TITLES if titles is None else titles
    columns = [c for c in titles if rows and c in rows[0]]
    header = [titles[c] for c in columns]
    lines = ([f"### {title}", ""] if title else []) + ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(row.get(c, "")) for c in columns) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def eval_main(argv: Sequence[str] | None = None) -> int:
    """``senseexpo-eval-predictor --checkpoints a.pt senseexpo-s ... --data DIR [--out PREFIX]``: a Table-I-style comparison."""
    parser = OneLineArgumentParser(prog=EVAL_PROG, description="PSNR / SSIM (/ LPIPS / FID when weights exist) of predictors on a dataset.")
    parser.add_argument("--checkpoints", nargs="+", required=True, help="checkpoint paths or registered names (senseexpo-s, unet-s, smoothing, none, ...)")
    parser.add_argument("--data", required=True, help="dataset folder (senseexpo-dataset output; a --global-maps folder gives the global-vs-local table)")
    parser.add_argument("--paradigms", nargs="+", default=["global", "local"], help="whole-map datasets: global and / or local prediction")
    parser.add_argument("--limit", type=int, default=None, help="use only the first N samples")
    parser.add_argument("--out", type=Path, default=None, help="write PREFIX.md and PREFIX.csv")
    parser.add_argument("--no-perceptual", action="store_true", help="skip LPIPS / FID")
    parser.add_argument("--figure", type=Path, default=None, help="also write a PNG of a few samples: input, ground truth, each prediction")
    parser.add_argument("--figure-samples", type=int, default=4, help="rows of --figure (samples spread over the set)")
    parser.add_argument("--num-threads", type=int, default=1)
    parser.add_argument("--calibration", action="store_true",
                        help="instead of Table I: ECE / NLL / Brier / share of cells in the planner's 0.10-0.90 band over the unobserved cells, "
                             "plus PSNR / SSIM, and a reliability-diagram PNG")
    parser.add_argument("--fit-data", type=Path, default=None,
                        help="with --calibration: a VALIDATION dataset (training floors, e.g. kth-val; one drawn from test floors is "
                             "refused) to fit each torch predictor's temperature on; adds a '<predictor> @ T fitted' row")
    parser.add_argument("--fit-limit", type=int, default=None, help="with --fit-data: use only its first N samples")
    parser.add_argument("--bins", type=int, default=15, help="with --calibration: equal-width probability bins of ECE and the diagram")
    parser.add_argument("--reliability-figure", type=Path, default=None,
                        help="with --calibration: reliability-diagram PNG (default PREFIX.reliability.png with --out, else none)")
    args = parser.parse_args(argv)
    return run_main(EVAL_PROG, lambda: _evaluate_command(args), output=args.out)


def _evaluate_command(args: argparse.Namespace) -> int:
    """``senseexpo-eval-predictor`` after parsing: check the inputs and outputs, then the table (or the calibration report)."""
    import torch

    from senseexpo_gym.research.figures import global_figure_rows, save_prediction_figure, window_figure_rows
    from senseexpo_gym.research.global_maps import evaluate_global_paradigms, is_global_dataset

    torch.set_num_threads(args.num_threads)
    if args.calibration:
        return _calibration_report(args)
    if args.fit_data is not None or args.reliability_figure is not None:
        return fail(EVAL_PROG, "--fit-data and --reliability-figure need --calibration")
    _check_eval_outputs(args)
    check_predictor_specs(args.checkpoints)
    whole_maps = is_global_dataset(args.data)
    if whole_maps:
        rows = evaluate_global_paradigms(args.checkpoints, args.data, args.paradigms, args.limit, progress=True)
    else:
        rows = evaluate_predictors(args.checkpoints, args.data, args.limit, with_perceptual=not args.no_perceptual)
    if args.figure is not None:
        figure_rows = (global_figure_rows(args.checkpoints, args.data, args.paradigms, args.figure_samples) if whole_maps
                       else window_figure_rows(args.checkpoints, args.data, args.figure_samples))
        save_prediction_figure(figure_rows, args.figure, title=str(args.data))
    table = rows_to_markdown(rows, title=f"{args.data}")
    print(table)
    if args.out is not None:
        _write_rows(args.out, table, rows)
    return 0


def _check_eval_outputs(args: argparse.Namespace) -> None:
    """Refuse, before any work, an ``--out`` / ``--figure`` / ``--reliability-figure`` whose folder cannot be written."""
    if args.out is not None:
        require_writable_parent(Path(str(args.out) + ".md"), "--out")
    for flag, path in (("--figure", args.figure), ("--reliability-figure", args.reliability_figure)):
        if path is not None:
            require_writable_parent(path, flag)


def _write_rows(prefix: Path, table: str, rows: Sequence[dict[str, Any]]) -> None:
    """``PREFIX.md`` (the table) and ``PREFIX.csv`` (the rows), atomically."""
    prefix.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(Path(str(prefix) + ".md"), table.encode())
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=list(dict.fromkeys(key for row in rows for key in row)))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_bytes(Path(str(prefix) + ".csv"), text.getvalue().encode())


def _calibration_report(args: argparse.Namespace) -> int:
    """``senseexpo-eval-predictor --calibration``: the calibration table, ``PREFIX.{md,csv,json}`` and the reliability PNG."""
    from senseexpo_gym.research.calibration import evaluate_calibration, save_reliability_figure
    from senseexpo_gym.research.global_maps import is_global_dataset
    from senseexpo_gym.research.dataset import read_manifest, refuse_test_floors

    if is_global_dataset(args.data):
        return fail(EVAL_PROG, "--calibration needs a local-window dataset (not a --global-maps folder)")
    read_manifest(args.data)
    if args.fit_data is not None:  # read only for torch predictors, after the first has been scored: checked up front
        refuse_test_floors(args.fit_data, "fitting temperatures (--fit-data)")
    _check_eval_outputs(args)
    check_predictor_specs(args.checkpoints)
    rows = evaluate_calibration(args.checkpoints, args.data, args.limit, fit_dir=args.fit_data, fit_limit=args.fit_limit, n_bins=args.bins,
                                progress=lambda message: print(message, file=sys.stderr, flush=True))
    figure = args.reliability_figure
    if figure is None and args.out is not None:
        figure = Path(str(args.out) + ".reliability.png")
    if figure is not None:
        save_reliability_figure(rows, figure, title=f"reliability over unobserved cells: {args.data}")
    table = rows_to_markdown(rows, title=f"calibration: {args.data}", titles=CALIBRATION_COLUMN_TITLES)
    print(table)
    if figure is not None:
        print(f"reliability diagram -> {figure}")
    if args.out is not None:
        flat = [{k: v for k, v in row.items() if k != "reliability"} for row in rows]
        _write_rows(args.out, table, flat)
        atomic_write_bytes(Path(str(args.out) + ".json"), (json.dumps(rows, indent=1) + "\n").encode())
    return 0


# --------------------------------------------------------------------------- senseexpo-calibrate


def calibrate_main(argv: Sequence[str] | None = None) -> int:
    """``senseexpo-calibrate --checkpoints senseexpo-s ... --data VAL_DIR [--out FILE.json]`` or ``--update-shipped``: fit temperatures."""
    parser = OneLineArgumentParser(prog=CALIBRATE_PROG,
                                   description="Fit each torch predictor's temperature (sigmoid(logits / T)) by minimising NLL on the unobserved cells of a validation set.")
    updating = "--update-shipped" in (sys.argv[1:] if argv is None else argv)
    parser.add_argument("--checkpoints", nargs="+", default=None, required=not updating,
                        help="checkpoint paths or registered names of torch predictors (with --update-shipped: shipped names, default all calibrated ones)")
    parser.add_argument("--data", required=True, type=Path, help="VALIDATION dataset folder (training floors, e.g. kth-val-1024; never the test split)")
    parser.add_argument("--limit", type=int, default=None, help="use only the first N samples")
    parser.add_argument("--out", type=Path, default=None, help="write the fitted temperatures as JSON")
    parser.add_argument("--update-shipped", action="store_true",
                        help="re-fit the shipped checkpoints' temperatures and rewrite the shipped record (predictors/weights/temperatures.json) "
                             "with each checkpoint's SHA-256 and the windows used")
    parser.add_argument("--record", type=Path, default=None, help="with --update-shipped: the record to rewrite instead of the shipped one")
    parser.add_argument("--num-threads", type=int, default=1)
    args = parser.parse_args(argv)
    return run_main(CALIBRATE_PROG, lambda: _calibrate_command(args, argv), output=args.record if args.update_shipped else args.out)


def _calibrate_command(args: argparse.Namespace, argv: Sequence[str] | None = None) -> int:
    """``senseexpo-calibrate`` after parsing: check the inputs and output, fit every temperature, write them."""
    import torch

    from senseexpo_gym.research.calibration import fit_predictor_temperature
    from senseexpo_gym.research.dataset import refuse_test_floors
    from senseexpo_gym.predictors.registry import make_predictor

    torch.set_num_threads(args.num_threads)
    if args.limit is not None and args.limit < 1:
        raise ConfigError(f"--limit must be >= 1, got {args.limit}")
    if args.record is not None and not args.update_shipped:
        raise ConfigError("--record needs --update-shipped")
    if args.update_shipped:
        if args.out is not None:
            raise ConfigError("--update-shipped writes the temperature record; drop --out (or --update-shipped)")
        return _update_shipped(args, argv)
    if args.out is not None:
        require_writable_parent(args.out, "--out")
    manifest = refuse_test_floors(args.data, "fitting temperatures")
    predictors = {spec: make_predictor(spec) for spec in args.checkpoints}  # all built (checked) before the first fit
    fitted: dict[str, Any] = {}
    for spec, predictor in predictors.items():
        fit = fit_predictor_temperature(predictor, args.data, args.limit)
        fitted[spec] = fit.to_dict()
        print(f"{spec}: T = {fit.temperature:.4f} (NLL {fit.nll_before:.4f} -> {fit.nll_after:.4f} nats over {fit.cells} unobserved cells)")
    if args.out is not None:
        record = {"data": str(args.data), "split": manifest.get("split"), "seed": manifest.get("seed"),
                  "samples": min(manifest.get("samples", 0), args.limit or manifest.get("samples", 0)), "temperatures": fitted}
        atomic_write_bytes(args.out, (json.dumps(record, indent=1) + "\n").encode())
    return 0


def _update_shipped(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    """``senseexpo-calibrate --update-shipped``: re-fit the shipped temperatures, rewrite the record, print old -> new."""
    import shlex

    from senseexpo_gym.predictors.calibrated import read_temperature_record, temperatures_record_path
    from senseexpo_gym.research.calibration import update_shipped_temperatures

    target = temperatures_record_path() if args.record is None else args.record.expanduser()
    require_writable_parent(target, "--record")
    old = read_temperature_record(target if target.exists() else None)["temperatures"]
    words = list(sys.argv[1:] if argv is None else argv)
    command = " ".join([CALIBRATE_PROG, *map(shlex.quote, words)])
    record = update_shipped_temperatures(args.data, args.checkpoints, args.limit, target, command=command,
                                         progress=lambda line: print(line, flush=True))
    for name in args.checkpoints or list(old):
        entry, before = record["temperatures"][name], old[name]
        change = entry["temperature"] / before["temperature"] - 1.0
        same = "same checkpoint" if entry["checkpoint_sha256"] == before["checkpoint_sha256"] else "checkpoint changed"
        print(f"{name}: T {before['temperature']:g} -> {entry['temperature']:g} ({change:+.2%}; fitted {entry['fitted_temperature']:.5f}, "
              f"NLL {entry['nll_before']:.4f} -> {entry['nll_after']:.4f} nats over {entry['data']['cells']} cells; {same})")
    print(f"temperature record -> {target}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(train_main())


# --------------------------------------------------------------------------- senseexpo-promote
PROMOTE_PROG = "senseexpo-promote"


def promote_main(argv: Sequence[str] | None = None) -> int:
    """``senseexpo-promote --candidate FILE.pt --shipped NAME --val-data DIR``: ship a retrained checkpoint only when it
    beats the shipped one on the validation split (:mod:`senseexpo_gym.research.promotion`); every attempt is logged."""
    from senseexpo_gym.predictors.pretrained import ONNX_GRAPHS
    from senseexpo_gym.research.promotion import promote

    parser = OneLineArgumentParser(prog=PROMOTE_PROG, description="Replace a shipped checkpoint by a retrained one when it beats it on validation.")
    parser.add_argument("--candidate", required=True, help="the retrained checkpoint (.pt)")
    parser.add_argument("--shipped", required=True, help="the shipped predictor it would replace (e.g. senseexpo-s)")
    parser.add_argument("--val-data", required=True, help="validation dataset folder (senseexpo-dataset output; never a test floor)")
    parser.add_argument("--val-samples", type=int, default=None, help="score the first N windows (default: all)")
    parser.add_argument("--note", default="", help="what this stage was (recorded in the stage log)")
    parser.add_argument("--dry-run", action="store_true", help="score and log, never replace")
    args = parser.parse_args(argv)

    def run() -> int:
        record = promote(args.candidate, args.shipped, args.val_data, args.val_samples, args.note, args.dry_run)
        print(f"{args.shipped}: candidate PSNR {record.candidate_psnr:.3f} dB / SSIM {record.candidate_ssim:.4f}, shipped "
              f"{record.shipped_psnr:.3f} / {record.shipped_ssim:.4f} on {record.windows} windows -> "
              f"{'promoted' if record.promoted else 'kept the shipped weights'}")
        if record.promoted:
            print("next: re-fit its temperature (senseexpo-calibrate --update-shipped --data VAL_DIR), "
                  + ("re-export its ONNX graph (senseexpo_gym.predictors.pretrained.export_shipped_graphs), " if args.shipped in ONNX_GRAPHS else "")
                  + "and regenerate the model card's figures")
        return 0

    return run_main(PROMOTE_PROG, run, output=args.candidate)

