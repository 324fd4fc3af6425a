"""One command per table and figure of the SenseExpo paper: Table I, Table II, Table IV and Figs 9 / 10.

    python benchmarks/reproduce.py table1   [--out docs/results/table1]    # predictors on KTH test + HouseExpo (~25 min)
    python benchmarks/reproduce.py table2   [--out docs/results/table2]    # the ablation at S, 3 seeds (trains 18 runs)
    python benchmarks/reproduce.py table4   [--out docs/results/table4]    # latency of every runtime path (~3 min)
    python benchmarks/reproduce.py figs9-10 [--out docs/results/figs9_10]  # exploration on KTH test floors + MRPB (hours)

Each writes ``README.md`` (the table beside the paper's figures, and how it was made: the command, commit, code
identity, machine, date and wall time), the rows as CSV and its figure(s) into ``--out``. Datasets, training runs and
episodes go to ``--work`` (default ``runs/reproduce/<name>``) and are reused or resumed by a second run of the same
command. ``--tiny`` makes every command cheap (a handful of windows, a few training steps, a few exploration steps) for CI:
the same code path, numbers that mean nothing.

Data splits: training and checkpoint selection read only the KTH XML training floors (``kth-train``, ``kth-val``);
the KTH test floors and HouseExpo houses are only scored. The dataset commands are those of the model card
(``senseexpo_gym/predictors/weights/MODEL_CARD.md``).
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import io
import json
import math
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# torch's OpenMP threads spin-wait at barriers; on cores shared with other processes that makes 2 threads tens of times
# slower than 1 (benchmarks/bench_predictor_latency.py). Must be set before torch is imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the benchmark modules this script shares code with

from senseexpo_gym.atomic import atomic_write_bytes  # noqa: E402
from senseexpo_gym.errors import ConfigError  # noqa: E402

# --------------------------------------------------------------------------- the paper's figures

#: Table I, performance comparison on KTH: (size, network) -> (params, PSNR, SSIM, FID).
PAPER_TABLE1 = {
    ("S", "U-Net"): ("1.1M", 7.707, 0.670, 56.90), ("S", "SenseExpoNet"): ("709K", 9.026, 0.718, 42.35),
    ("M", "LaMa"): ("27.0M", 7.428, 0.654, 169.8), ("M", "U-Net"): ("6.1M", 8.267, 0.695, 47.10),
    ("M", "SenseExpoNet"): ("5M", 9.189, 0.724, 38.05),
    ("L", "LaMa"): ("51.0M (Big LaMa)", 6.508, 0.608, 117.9), ("L", "U-Net"): ("24.5M", 8.539, 0.711, 41.17),
    ("L", "SenseExpoNet"): ("20.6M", 9.209, 0.731, 33.16),
}
#: Table I, prediction robustness on HouseExpo: (paradigm, network) -> (params, PSNR, SSIM, FID).
PAPER_ROBUSTNESS = {
    ("global", "LaMa 27M"): ("27.0M", 3.597, 0.428, 409.8), ("global", "Big LaMa 51M"): ("51.0M", 3.824, 0.444, 397.4),
    ("local", "LaMa 27M"): ("27.0M", 4.296, 0.506, 261.4), ("local", "Big LaMa 51M"): ("51.0M", 5.171, 0.570, 188.1),
    ("local", "SenseExpoNet-S"): ("709K", 5.673, 0.605, 161.5),
}
#: Table II (ablation on KTH, mean over five seeds): configuration -> (PSNR, SSIM, LPIPS Alex, FID).
PAPER_TABLE2 = {
    "unet": (7.707, 0.670, 0.326, 56.904), "transformer-only": (7.945, 0.683, 0.274, 81.039),
    "backbone": (7.804, 0.681, 0.396, 155.614), "full": (9.026, 0.718, 0.283, 42.353),
}
#: Table IV (deployment efficiency of the 709K model, 10 runs): device -> (compute, mean, median, min, max) in ms.
PAPER_TABLE4 = {
    "Jetson AGX Orin (32 GB)": [("CPU", 332.01, 329.69, 289.14, 383.85), ("GPU", 62.87, 62.87, 62.50, 63.26)],
    "RTX 4090": [("GPU", 6.21, 6.19, 6.05, 6.34)], "RTX 5000": [("GPU", 7.53, 7.51, 7.46, 7.67)],
}

# --------------------------------------------------------------------------- what every command shares


@dataclass(frozen=True)
class DatasetSpec:
    """A dataset as the model card makes it: ``senseexpo-dataset --split SPLIT --samples N --seed S [--global-maps]``."""

    name: str
    split: str
    samples: int | None
    seed: int
    global_maps: bool = False

    def command(self) -> str:
        size = "--global-maps" if self.global_maps else f"--samples {self.samples}"
        return f"senseexpo-dataset --split {self.split} {size} --seed {self.seed}"


#: The model card's datasets; ``--tiny`` shrinks them (:func:`tiny_spec`).
DATASETS = {
    "kth-train": DatasetSpec("kth-train", "train", 12_000, 0),
    "kth-val": DatasetSpec("kth-val", "train", 256, 3),
    "kth-test": DatasetSpec("kth-test", "test", 2_000, 1),
    "houseexpo-test": DatasetSpec("houseexpo-test", "houseexpo", 500, 2),
    "houseexpo-global": DatasetSpec("houseexpo-global", "houseexpo", None, 2, global_maps=True),
}
TINY_SAMPLES = 6
#: Whole maps of the tiny global dataset (the first maps of the split, one episode each).
TINY_GLOBAL_MAPS = 2


def tiny_spec(spec: DatasetSpec) -> DatasetSpec:
    return DatasetSpec(spec.name, spec.split, None if spec.global_maps else TINY_SAMPLES, spec.seed, spec.global_maps)


def dataset_dir(work: Path, spec: DatasetSpec, tiny: bool) -> Path:
    """Where ``spec``'s dataset lives under ``work/datasets`` (a tiny set is never mistaken for the full one)."""
    return work / "datasets" / (spec.name + ("-tiny" if tiny else ""))


def ensure_dataset(work: Path, spec: DatasetSpec, tiny: bool, data_root: Path | None) -> Path:
    """The dataset folder of ``spec`` under ``work/datasets``: reused when its manifest matches, generated otherwise."""
    from senseexpo_gym.research.dataset import generate_dataset, split_maps
    from senseexpo_gym.research.global_maps import generate_global_dataset

    spec = tiny_spec(spec) if tiny else spec
    out = dataset_dir(work, spec, tiny)
    if (out / "manifest.json").is_file():
        manifest = json.loads((out / "manifest.json").read_text())
        same = manifest.get("split") == spec.split and manifest.get("seed") == spec.seed
        if same and (spec.global_maps or manifest.get("samples") == spec.samples):
            return out
    maps = split_maps(spec.split, data_root)
    print(f"generating {spec.name}: {spec.command()}{' (tiny)' if tiny else ''} -> {out}", flush=True)
    if spec.global_maps:
        generate_global_dataset(maps[:TINY_GLOBAL_MAPS] if tiny else maps, out, spec.seed,
                                episodes_per_map=1 if tiny else 2, split=spec.split, progress=not tiny)
    else:
        generate_dataset(maps, out, spec.samples, spec.seed, split=spec.split, progress=not tiny)
    return out


def provenance(argv: Sequence[str], started: float, code: str) -> str:
    """The markdown lines saying how a result was made: command, commit / code identity (``code``, taken when the
    command started: a commit made while it ran did not make the result), machine, date, wall time."""
    from senseexpo_gym.evaluation.report import machine_description

    command = "python benchmarks/reproduce.py " + " ".join(argv)
    wall_s = time.perf_counter() - started
    date = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return "\n".join([
        "## How this was made", "",
        f"- Command: `{command}`",
        f"- Code: {code}",
        f"- Machine: {machine_description()}",
        f"- Date: {date}; wall time {wall_s / 60:.1f} min",
    ]) + "\n"


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> Path:
    """``rows`` (dicts; the union of their keys in first-seen order) as CSV, written atomically."""
    columns: list[str] = []
    for row in rows:
        columns += [key for key in row if key not in columns]
    stream = io.StringIO()
    writer = csv.DictWriter(stream, fieldnames=columns)
    writer.writeheader()
    writer.writerows(rows)
    return atomic_write_bytes(path, stream.getvalue().encode())


def fmt(value: Any, digits: int = 3) -> str:
    """A table cell: floats to ``digits`` decimals, None / NaN as n/a, anything else as text."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def mean_std(values: Sequence[float], digits: int = 3) -> str:
    """``mean ± std`` (sample std; ± n/a for one value)."""
    values = [v for v in values if v is not None and not math.isnan(v)]
    if not values:
        return "n/a"
    spread = f"{statistics.stdev(values):.{digits}f}" if len(values) > 1 else "n/a"
    return f"{statistics.fmean(values):.{digits}f} ± {spread}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]


def params_label(count: int) -> str:
    return "0" if count == 0 else f"{count / 1e6:.2f}M" if count >= 1e6 else f"{count / 1e3:.0f}K"


def perceptual_cell(value: Any) -> str:
    return fmt(value) if isinstance(value, float) else "n/a (backbone weights absent)"


# --------------------------------------------------------------------------- Table I

#: Table I rows at size S: (network label of the paper, registered predictor name). M and L need checkpoints
#: (``--checkpoint SIZE/NETWORK=PATH``): the shipped models are S only.
TABLE1_SHIPPED = {("S", "U-Net"): "unet-s", ("S", "SenseExpoNet"): "senseexpo-s", ("S", "LaMa"): "lama-s"}
TABLE1_BASELINES = ("none", "smoothing")
#: Shipped predictors Table I also scores (not in the paper): the BCE fine-tune the env uses.
TABLE1_EXTRA = ("senseexpo-s-bce",)


TABLE1_CALIBRATED = ("senseexpo-s-calibrated", "unet-s-calibrated", "lama-s-calibrated")
NOT_TRAINED = "not trained (no GPU lent)"


def perceptual_available() -> bool:
    """True when LPIPS (AlexNet) or FID (Inception) backbone weights are on this machine (never downloaded)."""
    from senseexpo_gym.research.image_metrics import LPIPS, FIDInceptionV3, find_weights_file

    for check in (lambda: LPIPS.pretrained("alex"), lambda: find_weights_file(FIDInceptionV3.WEIGHTS_FILE, "FID")):
        try:
            check()
            return True
        except FileNotFoundError:
            continue
    return False


def score_windows(specs: Sequence[str], data_dir: Path, limit: int | None) -> dict[str, dict[str, Any]]:
    """Per predictor: PSNR / SSIM over whole windows and NLL / ECE over the unobserved cells (one forward pass),
    plus LPIPS / FID when their weights exist. A ``<name>-calibrated`` spec whose ``<name>`` is also scored is its
    shipped temperature applied to ``<name>``'s logits (checked fresh by loading it), not a second forward pass."""
    from senseexpo_gym.predictors.calibrated import CALIBRATED_SUFFIX, load_calibrated
    from senseexpo_gym.research.calibration import evaluate_calibration
    from senseexpo_gym.research.cli import evaluate_predictors

    also_at: dict[str, list[tuple[str, float]]] = {}
    for spec in specs:
        base = spec[: -len(CALIBRATED_SUFFIX)] if spec.endswith(CALIBRATED_SUFFIX) else None
        if base in specs:
            also_at.setdefault(base, []).append((spec, load_calibrated(spec).temperature))
    from_shared_logits = {name for extra_rows in also_at.values() for name, _ in extra_rows}
    scored_alone = [spec for spec in specs if spec not in from_shared_logits]
    rows = {row["predictor"]: row for row in evaluate_calibration(scored_alone, data_dir, limit, also_at=also_at)}
    perceptual = ({row["predictor"]: row for row in evaluate_predictors(specs, data_dir, limit)} if perceptual_available() else {})
    for spec, row in rows.items():
        row.pop("reliability", None)
        row["lpips_alex"] = perceptual.get(spec, {}).get("lpips_alex", "n/a (weights absent)")
        row["fid"] = perceptual.get(spec, {}).get("fid", "n/a (weights absent)")
    return rows


def predictor_parameters(spec: str) -> int:
    from senseexpo_gym.predictors.nets import count_parameters
    from senseexpo_gym.predictors.registry import make_predictor

    model = getattr(make_predictor(spec), "model", None)
    return count_parameters(model) if model is not None else 0


def table1(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Table I: the S (and any given M / L) models on KTH test windows; HouseExpo windows and whole maps; calibration."""
    from senseexpo_gym.research.figures import save_prediction_figure, window_figure_rows
    from senseexpo_gym.research.global_maps import evaluate_global_paradigms

    started = time.perf_counter()
    models = dict(TABLE1_SHIPPED)
    for item in args.checkpoint:
        key, _, path = item.partition("=")
        size, _, network = key.partition("/")
        if not path or (size, network) not in PAPER_TABLE1 and (size, network) not in TABLE1_SHIPPED:
            raise ConfigError(f"--checkpoint {item!r}: expected SIZE/NETWORK=PATH with SIZE/NETWORK one of "
                              f"{sorted({f'{s}/{n}' for s, n in [*PAPER_TABLE1, *TABLE1_SHIPPED]})}")
        models[(size, network)] = path
    limit = TINY_SAMPLES if args.tiny else None
    splits = {"kth-test": ensure_dataset(args.work, DATASETS["kth-test"], args.tiny, args.data_root),
              "houseexpo-test": ensure_dataset(args.work, DATASETS["houseexpo-test"], args.tiny, args.data_root)}
    whole_maps = ensure_dataset(args.work, DATASETS["houseexpo-global"], args.tiny, args.data_root)
    specs = [*TABLE1_BASELINES, *models.values(), *TABLE1_EXTRA]
    scored = {}
    for split, folder in splits.items():
        print(f"scoring {len(specs) + len(TABLE1_CALIBRATED)} predictors on {folder}", flush=True)
        scored[split] = score_windows([*specs, *TABLE1_CALIBRATED], folder, limit)
    params = {spec: predictor_parameters(spec) for spec in specs}
    kth_rows = scored["kth-test"]
    global_rows = evaluate_global_paradigms(specs, whole_maps, ("global", "local"), progress=not args.tiny)

    lines = ["# Table I: map prediction on the KTH test floors, and robustness on HouseExpo", "",
             "PSNR = 10 log10(1 / MSE) and SSIM (Gaussian 11 / 1.5) of the predicted occupancy against the ground truth, per "
             "window, then averaged. Windows: 256 x 256 cells at 0.1 m around the robot of a simple exploring driver "
             f"(`{DATASETS['kth-test'].command()}`: the 11 KTH test floors; `{DATASETS['houseexpo-test'].command()}`; whole "
             f"maps: `{DATASETS['houseexpo-global'].command()}`). Every model was trained on KTH XML training floors only. "
             "The paper's models had far larger training budgets (see `docs/results/REPRODUCTION.md`).", "",
             "## Performance comparison (KTH test split)", ""]
    rows_out: list[dict[str, Any]] = []
    table = []
    for size in ("S", "M", "L"):
        for network in ("U-Net", "SenseExpoNet", "LaMa"):
            paper = PAPER_TABLE1.get((size, network))
            spec = models.get((size, network))
            row = kth_rows.get(spec) if spec else None
            if paper is None and row is None:
                continue
            ours = [spec, params_label(params[spec]), row["psnr"], row["ssim"], perceptual_cell(row["fid"])] if row else [NOT_TRAINED, "", None, None, ""]
            table.append([size, network, *ours, *(paper if paper else ("—", None, None, None))])
            rows_out.append({"table": "kth-test", "size": size, "network": network, "predictor": spec or NOT_TRAINED,
                             "params": params.get(spec, ""), "psnr": row["psnr"] if row else "", "ssim": row["ssim"] if row else "",
                             "paper_psnr": paper[1] if paper else "", "paper_ssim": paper[2] if paper else ""})
    for spec in (*TABLE1_BASELINES, *TABLE1_EXTRA):
        row = kth_rows[spec]
        table.append(["-", "(not in the paper)", spec, params_label(params[spec]), row["psnr"], row["ssim"],
                      perceptual_cell(row["fid"]), "—", None, None, None])
        rows_out.append({"table": "kth-test", "predictor": spec, "params": params[spec], "psnr": row["psnr"], "ssim": row["ssim"]})
    lines += markdown_table(["size", "network", "ours: predictor", "params", "PSNR (dB)", "SSIM", "FID",
                             "paper: params", "PSNR", "SSIM", "FID"], table)
    lines += ["", "M and L rows: no checkpoints ship (training them needs a GPU; none was lent). Train one with "
              "`senseexpo-train --arch senseexpo-m ...` (`unet-m`, `lama-m`, `-l`) and add its row with "
              "`--checkpoint M/SenseExpoNet=PATH`.", "",
              "## Cross-domain: HouseExpo local windows (trained on KTH only)", ""]
    house_rows = scored["houseexpo-test"]
    lines += markdown_table(["predictor", "params", "PSNR (dB)", "SSIM"],
                            [[spec, params_label(params[spec]), house_rows[spec]["psnr"], house_rows[spec]["ssim"]] for spec in specs])
    rows_out += [{"table": "houseexpo-test", "predictor": spec, "params": params[spec], "psnr": house_rows[spec]["psnr"],
                  "ssim": house_rows[spec]["ssim"]} for spec in specs]
    lines += ["", "## Prediction robustness: whole HouseExpo maps, global vs local prediction", "",
              "*global*: one prediction over the whole observed map; *local*: robot-centred windows at the env's prediction "
              "poses, fused as the env fuses them. The paper's rows used LaMa 27M / Big LaMa 51M, which are not trained here.", ""]
    robust = [[row["predictor"], row["paradigm"], params_label(row["params"]), row["psnr"], row["ssim"], row["psnr_unobserved"]]
              for row in global_rows]
    robust += [[f"paper: {network}", paradigm, params, psnr, ssim, None] for (paradigm, network), (params, psnr, ssim, _) in PAPER_ROBUSTNESS.items()]
    rows_out += [{"table": "houseexpo-global", **row} for row in global_rows]
    lines += markdown_table(["predictor", "paradigm", "params", "PSNR (dB)", "SSIM", "PSNR unobserved (dB)"], robust)
    lines += ["", "## Calibration on every held-out split", "",
              "NLL (nats) and ECE (15 bins) over the unobserved cells of each window, pooled; PSNR / SSIM as above. *Beats the "
              "prior*: PSNR above and NLL below the uniform 0.5 prior's (`none`) on that split. `-calibrated`: the shipped "
              "temperature (`senseexpo_gym/predictors/weights/temperatures.json`, fitted on KTH XML training floors).", ""]
    calibration = []
    for split, rows in scored.items():
        prior = rows["none"]
        for spec, row in rows.items():
            beats = "—" if spec in TABLE1_BASELINES else ("yes" if row["psnr"] > prior["psnr"] and row["nll"] < prior["nll"] else "no")
            calibration.append([split, spec, fmt(row["temperature"]), row["psnr"], row["ssim"], row["nll"], row["ece"], beats])
            rows_out.append({"table": f"calibration {split}", "predictor": spec, "temperature": row["temperature"],
                             "psnr": row["psnr"], "ssim": row["ssim"], "nll": row["nll"], "ece": row["ece"], "beats_prior": beats})
    lines += markdown_table(["split", "predictor", "T", "PSNR (dB)", "SSIM", "NLL", "ECE", "beats the prior"], calibration)
    lines += ["", "LPIPS and FID need the AlexNet / Inception backbone weights in `$SENSEEXPO_WEIGHTS`; without them the "
              "columns say n/a (nothing is downloaded at run time).", "", "![predictions](predictions.png)", ""]
    figure_specs = [s for s in ("senseexpo-s", "unet-s", "lama-s", "senseexpo-s-bce") if s in specs]
    save_prediction_figure(window_figure_rows(figure_specs, splits["kth-test"], 2 if args.tiny else 4), args.out / "predictions.png",
                           title="KTH test windows: input, ground truth, predictions")
    return finish(args, argv, started, "table1", lines, rows_out)


def finish(args: argparse.Namespace, argv: Sequence[str], started: float, name: str, lines: list[str],
           rows: Sequence[dict[str, Any]]) -> int:
    """Write ``README.md`` (with the provenance) and ``<name>.csv`` into ``args.out``; print the markdown."""
    text = "\n".join(lines) + "\n" + ("\n**Tiny mode (`--tiny`): a handful of samples; the numbers mean nothing.**\n" if args.tiny else "")
    text += "\n" + provenance(argv, started, args.code)
    atomic_write_bytes(args.out / "README.md", text.encode())
    write_csv(args.out / f"{name}.csv", rows)
    print(text)
    print(f"wrote {args.out / 'README.md'} and {args.out / f'{name}.csv'}")
    return 0


# --------------------------------------------------------------------------- Table II

#: The ablation at S: (key of PAPER_TABLE2 or None, label, training architecture). U-Net-S and LaMa-S also give
#: Table I's S baselines their seeds.
ABLATION = (
    ("unet", "U-Net-S (baseline)", "unet-s"),
    ("backbone", "SenseExpoNet backbone (no Transformer, no FFC)", "senseexpo-backbone-s"),
    (None, "backbone + FFC", "senseexpo-ffc-only-s"),
    ("transformer-only", "backbone + Transformer (paper: '- FFC')", "senseexpo-transformer-only-s"),
    ("full", "SenseExpoNet-S (FFC + Transformer)", "senseexpo-s"),
    (None, "LaMa-S (Table I baseline)", "lama-s"),
)
#: The shipped models' recipe (model card), per run: ``--time-budget-s`` decides its length.
ABLATION_RECIPE = dict(batch_size=4, lr=1e-3, disc_lr=2e-4, bce_weight=0.0, val_every=100, val_samples=48,
                       checkpoint_every=50, num_threads=1)


def select_checkpoint(out: Path, val_dir: Path) -> tuple[Path, dict[str, float]]:
    """The model card's rule: the final or the best-validation checkpoint, whichever has the higher PSNR on all of ``val_dir``."""
    import torch

    from senseexpo_gym.predictors.checkpoint import load_checkpoint
    from senseexpo_gym.research.dataset import load_split_arrays
    from senseexpo_gym.research.training import best_path, evaluate_windows

    windows, labels = load_split_arrays(val_dir)
    scored = []
    for path in (out, best_path(out)):
        if path.is_file():
            model, _ = load_checkpoint(path)
            scored.append((evaluate_windows(model, windows, labels, torch.device("cpu"))["psnr"], path))
    psnr, path = max(scored, key=lambda item: item[0])
    return path, {"val_psnr": psnr}


def table2(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Table II: every ablation variant at S, ``--seeds`` runs each at the same budget, scored on KTH test windows."""
    from senseexpo_gym.predictors.checkpoint import load_checkpoint
    from senseexpo_gym.research.cli import evaluate_predictors
    from senseexpo_gym.research.dataset import refuse_test_floors
    from senseexpo_gym.research.training import TrainConfig, completed_run, train

    started = time.perf_counter()
    if args.train_data:  # before any work: a dataset drawn from test floors never trains
        refuse_test_floors(args.train_data, "training (table2 --train-data)")
        train_dir = Path(args.train_data)
    elif args.no_train:  # named in each run's config, never read: nothing trains
        train_dir = dataset_dir(args.work, DATASETS["kth-train"], args.tiny)
    else:
        train_dir = ensure_dataset(args.work, DATASETS["kth-train"], args.tiny, args.data_root)
    val_dir = ensure_dataset(args.work, DATASETS["kth-val"], args.tiny, args.data_root)
    kth_test = ensure_dataset(args.work, DATASETS["kth-test"], args.tiny, args.data_root)
    variants = [v for v in ABLATION if not args.variants or v[2] in args.variants]
    recipe = dict(ABLATION_RECIPE, **({"batch_size": 2, "val_every": 1, "val_samples": 2, "checkpoint_every": 1} if args.tiny else {}))
    per_run: list[dict[str, Any]] = []
    pending: list[str] = []
    for key, label, arch in variants:
        for seed in args.seeds:
            out = args.work / "runs" / f"{arch}-seed{seed}.pt"
            config = TrainConfig(data_dir=str(train_dir), val_dir=str(val_dir), out=str(out), arch=arch, seed=seed,
                                 steps=args.steps, time_budget_s=args.budget_s, progress=not args.tiny, **recipe)
            # train() resumes from <out>.resume.pt and returns at once when the run is complete; --no-train scores only those
            result = completed_run(config) if args.no_train else train(config)
            if result is None:
                pending.append(f"{arch} seed {seed}")
                print(f"{arch} seed {seed}: not trained to its budget yet (--no-train): left out", flush=True)
                continue
            chosen, scores = select_checkpoint(out, val_dir)
            resnet_pl = bool(load_checkpoint(chosen)[1]["extra"].get("resnet_pl"))  # on only when its weights were present
            row = evaluate_predictors([str(chosen)], kth_test, TINY_SAMPLES if args.tiny else None, with_perceptual=True)[0]
            per_run.append({"variant": label, "arch": arch, "seed": seed, "steps": result.step, "train_s": round(result.elapsed_s),
                            "checkpoint": chosen.name, "resnet_pl": resnet_pl, "val_psnr": scores["val_psnr"], "params": row["params"],
                            "psnr": row["psnr"], "ssim": row["ssim"], "lpips_alex": row["lpips_alex"], "fid": row["fid"]})
            print(f"{arch} seed {seed}: {result.step} steps, {result.elapsed_s:.0f} s; KTH test {row['psnr']:.3f} dB / "
                  f"{row['ssim']:.4f} ({chosen.name})", flush=True)
    table = []
    for key, label, arch in variants:
        runs = [r for r in per_run if r["arch"] == arch]
        if not runs:
            continue
        paper = PAPER_TABLE2.get(key) if key else None
        lpips = [r["lpips_alex"] for r in runs if isinstance(r["lpips_alex"], float)]
        table.append([label, params_label(runs[0]["params"]), len(runs), mean_std([r["steps"] for r in runs], 0), mean_std([r["psnr"] for r in runs]),
                      mean_std([r["ssim"] for r in runs], 4), mean_std(lpips, 4) if lpips else "n/a (weights absent)",
                      *(paper[:3] if paper else ("—", None, None))])
    pl_runs = sum(r["resnet_pl"] for r in per_run)
    pl_text = ("+ ResNetPL" if pl_runs == len(per_run) else "ResNetPL off: no ADE20k weights here" if pl_runs == 0
               else f"ResNetPL in {pl_runs} of {len(per_run)} runs (column resnet_pl)")
    budget = f"{args.budget_s:.0f} s of training or {args.steps} steps, whichever came first," if args.budget_s else f"{args.steps} steps"
    lines = ["# Table II: the ablation at size S (KTH test split)", "",
             f"Each variant trained {len(args.seeds)} times (seeds {', '.join(map(str, args.seeds))}) with the shipped models' "
             f"recipe (the paper's loss L_adv + L_1, {pl_text}; batch {recipe['batch_size']}, lr 1e-3) for "
             f"{budget} on `{train_dir}`; the final or the best-validation "
             "checkpoint, whichever scores the higher PSNR on kth-val (KTH XML training floors), is scored on the KTH test "
             "windows. Cells: mean ± sample std over the seeds (steps too: a budget of seconds gives a run on a busier CPU "
             "fewer steps). The paper's figures are a mean over five seeds.", ""]
    lines += markdown_table(["configuration", "params", "seeds", "steps", "PSNR (dB)", "SSIM", "LPIPS (Alex)", "paper PSNR",
                             "paper SSIM", "paper LPIPS"], table)
    lines += ["", "Per run: `table2.csv`.", ""]
    if pending:
        lines += [f"**Partial table** (`--no-train`): {len(pending)} of {len(pending) + len(per_run)} runs are not trained to "
                  f"their budget yet and are left out ({', '.join(pending)}); the same command without `--no-train` trains "
                  "them (each resumes where it stopped).", ""]
    return finish(args, argv, started, "table2", lines, per_run)


# --------------------------------------------------------------------------- Table IV

#: The shipped S predictors Table IV times (registered names).
LATENCY_MODELS = ("senseexpo-s", "senseexpo-s-bce", "unet-s", "lama-s")
LATENCY_PATHS = ("eager", "channels-last", "torchscript", "onnxruntime", "ort-no-spin")


def table4(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Table IV: ms per 256 x 256 window, batch 1, for every runtime path x thread count x shipped S model (CPU, GPU when present)."""
    import torch

    from bench_predictor_latency import build_paths, realistic_window, time_paths
    from senseexpo_gym.predictors.pretrained import pretrained_checkpoint_path
    from senseexpo_gym.predictors.torch_predictor import TorchPredictor

    started = time.perf_counter()
    runs = 3 if args.tiny else args.runs
    if not args.tiny and runs < 30:
        raise ConfigError(f"--runs {runs}: Table IV needs at least 30 timed runs per path")
    rows: list[dict[str, Any]] = []
    models = LATENCY_MODELS[:1] if args.tiny else LATENCY_MODELS
    for threads in args.threads:
        torch.set_num_threads(threads)
        for name in models:
            model = TorchPredictor.from_checkpoint(pretrained_checkpoint_path(name), runtime="torch").model.eval()
            x = realistic_window()
            with tempfile.TemporaryDirectory() as onnx_dir:
                paths = build_paths(model, x, args.compile, Path(onnx_dir))
                timings = time_paths(paths, runs, warmup=1 if args.tiny else 5)
            for path, values in timings.items():
                rows.append({"model": name, "device": "CPU", "path": path, "threads": threads, "runs": len(values),
                             "mean_ms": statistics.fmean(values), "median_ms": statistics.median(values),
                             "min_ms": min(values), "max_ms": max(values)})
            print(f"{threads} thread(s) {name}: " + ", ".join(f"{r['path']} {r['median_ms']:.1f}" for r in rows[-len(timings):]), flush=True)
    if torch.cuda.is_available():
        for name in models:
            model = TorchPredictor.from_checkpoint(pretrained_checkpoint_path(name), runtime="torch").model.eval().cuda()
            x = realistic_window().cuda()

            def run_cuda(model: Any = model, x: Any = x) -> Any:
                out = model(x)
                torch.cuda.synchronize()
                return out

            values = time_paths({"cuda eager": run_cuda}, runs, warmup=5)["cuda eager"]
            rows.append({"model": name, "device": torch.cuda.get_device_name(), "path": "cuda eager", "threads": "",
                         "runs": len(values), "mean_ms": statistics.fmean(values), "median_ms": statistics.median(values),
                         "min_ms": min(values), "max_ms": max(values)})
    table = [[r["model"], r["device"], r["path"], r["threads"], r["runs"], r["mean_ms"], r["median_ms"],
              f"{r['min_ms']:.2f} / {r['max_ms']:.2f}"] for r in rows]
    paper = [[device, compute, 10, mean, median, f"{low:.2f} / {high:.2f}"] for device, entries in PAPER_TABLE4.items()
             for compute, mean, median, low, high in entries]
    gpu = "a GPU: its rows are the `cuda eager` ones" if torch.cuda.is_available() else "no GPU (none was lent), so CPU rows only"
    lines = ["# Table IV: inference latency, batch 1, one 256 x 256 window", "",
             f"Every runtime path of every shipped S model on this machine ({gpu}); the paths are interleaved call by call "
             f"(one call of each per round, {runs} timed rounds after warm-up) so load from other processes hits them alike. "
             "Paths (`benchmarks/bench_predictor_latency.py`): eager torch, channels-last, TorchScript (trace + freeze), "
             "ONNX Runtime (intra-op spinning on / off). Set `OMP_WAIT_POLICY=PASSIVE` before running on a shared machine. "
             f"OMP_WAIT_POLICY here: {os.environ.get('OMP_WAIT_POLICY', '<unset>')}.", ""]
    lines += markdown_table(["model", "device", "path", "threads", "runs", "mean (ms)", "median (ms)", "min / max (ms)"], table)
    lines += ["", "## The paper's Table IV (709K model)", ""]
    lines += markdown_table(["device", "compute", "runs", "mean (ms)", "median (ms)", "min / max (ms)"], paper)
    lines.append("")
    return finish(args, argv, started, "table4", lines, rows)


# --------------------------------------------------------------------------- Figs 9 / 10

#: The LaMa-S ensemble of the MapEx-style row (the paper: 3 Big LaMa models).
MAPEX_ENSEMBLE = ("lama-s-subset-0", "lama-s-subset-1", "lama-s-subset-2")
MAPEX_REFERENCE = "mapex_ensemble"
FIGURE_POLICIES = ("nearest_frontier", "senseexpo_algorithm1", "senseexpo_frontier", "senseexpo_tour", MAPEX_REFERENCE)


def figure_policies(ensemble: Sequence[str]) -> list[Any]:
    """Figs 9 / 10's policies: nearest frontier, SenseExpo (Algorithm 1 as written, the default planner, the tour planner),
    MapEx-style with the LaMa-S ensemble."""
    import functools

    from explore_real_floors import mapex_ensemble, senseexpo_variant
    from senseexpo_gym.evaluation.runner import PolicySpec

    return ["nearest_frontier",
            PolicySpec("senseexpo_algorithm1", {"variant": "algorithm1"}, functools.partial(senseexpo_variant, {"variant": "algorithm1"})),
            "senseexpo_frontier", "senseexpo_tour",
            PolicySpec(MAPEX_REFERENCE, {"predictor": list(ensemble), "uncertainty": "ensemble"},
                       functools.partial(mapex_ensemble, tuple(ensemble)))]


def figs9_10(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Figs 9 / 10: coverage (both measures) and accuracy vs T on the KTH test floors and MRPB starts, and the time changes."""
    from explore_real_floors import episode_sets, paper_comparison
    from senseexpo_gym.evaluation.plots import plot_all
    from senseexpo_gym.evaluation.results import EvaluationResult
    from senseexpo_gym.evaluation.runner import EvaluationConfig, evaluate

    started = time.perf_counter()
    episodes = []
    max_steps = 15 if args.tiny else args.max_steps
    if args.from_results:  # figures of stored runs: no episode runs
        for folder in args.from_results:
            found = [e for e in EvaluationResult.load(folder).episodes if e.key.policy in FIGURE_POLICIES]
            print(f"{folder}: {len(found)} episodes of {sorted({e.key.policy for e in found})}", flush=True)
            episodes += found
        if not episodes:
            raise ConfigError(f"--from-results {' '.join(map(str, args.from_results))}: no episode of {', '.join(FIGURE_POLICIES)}")
    for label, env_id, maps, starts, seeds in [] if args.from_results else episode_sets(["kth", "mrpb"], [0]):
        if args.tiny:  # the first published start of the first floor of each collection
            if starts != "published":
                continue
            maps, starts = maps[:1], [0]
        out = args.work / label
        config = EvaluationConfig(env_id=env_id, env_overrides={}, max_steps=max_steps, workers=args.workers, out_dir=str(out))
        print(f"== {label}: {len(maps)} maps", flush=True)
        episodes += evaluate(figure_policies(args.mapex_ensemble), maps, starts, seeds, config).episodes
    episodes.sort(key=lambda e: FIGURE_POLICIES.index(e.key.policy))  # one legend order, however the episodes came
    result = EvaluationResult(episodes)
    _, table = result.write_ratio_table(args.out, "nearest_frontier")
    figures = plot_all(result, args.out)
    comparison = paper_comparison(result, mapex_reference=MAPEX_REFERENCE)
    missing = [p for p in FIGURE_POLICIES if p not in result.policies()]
    source = (f"Episodes read from stored runs ({', '.join(f'`{f}`' for f in args.from_results)}; their code is named in each "
              "episode record's provenance), not run by this command" if args.from_results else "Episodes run by this command")
    lines = ["# Figs 9 / 10: exploration on the KTH test floors and MRPB maps", "",
             source + (f"; missing policies: {', '.join(missing)}." if missing else "."), "",
             "Episodes of `benchmarks/explore_real_floors.py` (KTH: the published MapEx starts on 4 test floors, seeded random "
             f"starts 0-3 on the other 7; MRPB: the published starts), each policy run to the env's end or {max_steps} steps. "
             "Policies: nearest frontier, SenseExpo's Algorithm 1 as written (`senseexpo_algorithm1`), the default SenseExpo "
             "planner (`senseexpo_frontier`), the tour planner (`senseexpo_tour`), and MapEx-style with an ensemble of three "
             "LaMa-S models (`mapex_ensemble`; the paper used three 51M Big LaMa). Env predictor: the env default.", "",
             "Fig. 9 / 10 analogues (four panels: observed coverage, map coverage and correct map coverage, map accuracy, "
             "prediction accuracy; mean over episodes, band 25-75 %):", ""]
    lines += [f"![{figure.stem}]({figure.name})" for figure in figures]
    lines += ["", "## Time to coverage against nearest frontier (paired ratios)", "", table.read_text(), "",
              "## Beside the paper's time reductions", "", comparison]
    return finish(args, argv, started, "figs9_10", lines, result.summary_rows())


# --------------------------------------------------------------------------- the command line

COMMANDS: dict[str, Callable[[argparse.Namespace, Sequence[str]], int]] = {
    "table1": table1, "table2": table2, "table4": table4, "figs9-10": figs9_10,
}
DEFAULT_OUT = {"table1": "table1", "table2": "table2", "table4": "table4", "figs9-10": "figs9_10"}


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="reproduce.py", description=__doc__.splitlines()[0])
    parser.add_argument("command", choices=sorted(COMMANDS))
    parser.add_argument("--out", type=Path, default=None, help="where the table / figure goes (default docs/results/<name>)")
    parser.add_argument("--work", type=Path, default=None, help="datasets, training runs, episodes (default runs/reproduce/<name>)")
    parser.add_argument("--tiny", action="store_true", help="a handful of samples / steps: for CI, numbers meaningless")
    parser.add_argument("--data-root", type=Path, default=None, help="folder holding kth/, houseexpo/, mrpb/ (default $SENSEEXPO_DATA)")
    table1_group = parser.add_argument_group("table1")
    table1_group.add_argument("--checkpoint", action="append", default=[], metavar="SIZE/NETWORK=PATH",
                              help="a model for a Table I row, e.g. M/SenseExpoNet=senseexpo-m.pt (repeatable)")
    table2_group = parser.add_argument_group("table2")
    table2_group.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    table2_group.add_argument("--budget-s", type=float, default=2700.0, help="training seconds per run (the shipped models' budget)")
    table2_group.add_argument("--steps", type=int, default=100_000, help="steps cap per run")
    table2_group.add_argument("--variants", nargs="+", choices=[v[2] for v in ABLATION], help="only these variants")
    table2_group.add_argument("--train-data", default=None, help="training dataset folder (default: kth-train, generated)")
    table2_group.add_argument("--no-train", action="store_true",
                              help="score only the runs already trained to their budget, list the others, train nothing")
    table4_group = parser.add_argument_group("table4")
    table4_group.add_argument("--runs", type=int, default=30, help="timed runs per path (>= 30)")
    table4_group.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    table4_group.add_argument("--compile", action="store_true", help="also time torch.compile (tens of seconds to build)")
    figs_group = parser.add_argument_group("figs9-10")
    figs_group.add_argument("--workers", type=int, default=2)
    figs_group.add_argument("--max-steps", type=int, default=3000)
    figs_group.add_argument("--mapex-ensemble", nargs="+", default=list(MAPEX_ENSEMBLE))
    figs_group.add_argument("--from-results", type=Path, nargs="+", default=None, metavar="DIR",
                            help="draw the figures from finished evaluation folders (e.g. explore_tour.py's) instead of running")
    args = parser.parse_args(argv)
    if args.tiny:
        args.seeds, args.steps, args.budget_s = args.seeds[:2], 2, None
    name = DEFAULT_OUT[args.command]
    args.out = args.out or Path("docs/results") / name
    args.work = args.work or Path("runs/reproduce") / name
    return args


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    from senseexpo_gym.evaluation.fingerprint import describe_code

    args.code = describe_code()  # the code that runs, recorded before it runs
    if args.data_root is not None:
        os.environ["SENSEEXPO_DATA"] = str(args.data_root)
    try:
        return COMMANDS[args.command](args, argv)
    except ConfigError as exc:
        print(f"reproduce.py {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
