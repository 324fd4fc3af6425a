"""Adversarial training of the occupancy predictors (paper Sec. Model Training).

``L_total = w1 * L_adv + w2 * L_ResNetPL + w3 * L_1`` for the generator:

* ``L_adv``: vanilla (non-saturating) BCE GAN loss from the conditional
  :class:`~senseexpo_gym.predictors.nets.PatchDiscriminator` (input: observed window + real
  label or predicted probabilities), both the generator's and the discriminator's terms
  **masked to the uncertain part of the window** (the mask is average-pooled to the
  discriminator's patch grid and the BCE is averaged with it as weights).
* ``L_ResNetPL``: LaMa's perceptual loss on a frozen ADE20k dilated ResNet50
  (:mod:`senseexpo_gym.research.resnet_pl`), whose weights are read from
  ``$SENSEEXPO_WEIGHTS/ade20k_resnet50dilated_encoder.pth`` (or torch hub's cache). When the
  file is absent, training runs without the term, warns once, and records ``resnet_pl: False``
  and the reason in the checkpoint; a run resumes only with the same choice.
* ``L_1``: mean absolute error between the predicted probabilities and the 0/1 label over the
  **whole window** (the metrics, PSNR / SSIM, are computed over the whole window too).
* Optional, not in the paper: ``bce_weight * L_BCE``, pixel-wise binary cross-entropy on the
  logits over the whole window (default weight 0 = the paper's recipe). L1 alone converges to
  the per-cell *median* (a 0/1 map), while PSNR is an MSE score whose optimum is the per-cell
  *mean*. The shipped S models use the paper's loss; the model card's ablation compares the
  ``bce_weight = 1`` models shipped before them.

Defaults (the paper gives no weights): w1 = 0.1, w2 = 30 (LaMa's ResNetPL weight),
w3 = 1; Adam (beta1 0.5, beta2 0.999), generator lr 1e-3, discriminator lr 2e-4.

Outputs: ``out`` is a model checkpoint (:func:`~senseexpo_gym.predictors.checkpoint.save_checkpoint`,
loadable by :class:`~senseexpo_gym.predictors.torch_predictor.TorchPredictor`), and
``<out>.resume.pt`` the full training state (generator, discriminator, optimizers, step, RNG
states, elapsed time), both written atomically every ``checkpoint_every`` steps; a run
started again with the same ``out`` resumes from that state. With validation data,
``<out stem>.best.pt`` holds the model of the best validation PSNR so far (model selection on
the validation split, never on a test split).

Threads: ``num_threads`` (default 1) is applied with ``torch.set_num_threads``. On a shared
CPU, start the process with ``OMP_WAIT_POLICY=PASSIVE``: with 2 busy-waiting OpenMP threads
on a loaded machine torch was measured 20-40x slower than with 1.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from senseexpo_gym.atomic import atomic_write, content_sha256, remove_stale_temp_files
from senseexpo_gym.errors import ConfigError, MapNotFoundError, PredictorError
from senseexpo_gym.predictors.base import UNCERTAIN_CHANNEL
from senseexpo_gym.predictors.checkpoint import load_checkpoint, load_matching_weights, load_weights_into, save_checkpoint
from senseexpo_gym.predictors.nets import (
    DiscriminatorConfig,
    LamaConfig,
    OccupancyNet,
    PatchDiscriminator,
    SenseExpoNetConfig,
    UNetConfig,
    build_network,
    count_parameters,
)
from senseexpo_gym.research.dataset import WindowDataset, load_split_arrays, refuse_test_floors
from senseexpo_gym.research.image_metrics import psnr, ssim
from senseexpo_gym.research.resnet_pl import ResNetPerceptualLoss

log = logging.getLogger(__name__)

RESUME_SUFFIX = ".resume.pt"
#: Family -> (network architecture, its config class, config overrides). The ``senseexpo-*-only`` and
#: ``senseexpo-backbone`` families are the paper's ablation variants (Sec. IV-D) of SenseExpoNet.
_ARCH_FAMILIES: dict[str, tuple[str, Any, dict[str, Any]]] = {
    "senseexpo": ("senseexpo_net", SenseExpoNetConfig, {}),
    "senseexpo-transformer-only": ("senseexpo_net", SenseExpoNetConfig, {"use_ffc": False}),
    "senseexpo-ffc-only": ("senseexpo_net", SenseExpoNetConfig, {"use_transformer": False}),
    "senseexpo-backbone": ("senseexpo_net", SenseExpoNetConfig, {"use_transformer": False, "use_ffc": False}),
    # the faster S for robots: every decoder block half as wide (distil it from the full model: ``teacher``)
    "senseexpo-slim": ("senseexpo_net", SenseExpoNetConfig, {"decoder_width_fraction": 0.5}),
    "unet": ("unet", UNetConfig, {}),
    "lama": ("lama", LamaConfig, {}),
}
_resnet_pl_warned = False


@dataclass(frozen=True)
class TrainConfig:
    """One training run (every field is a CLI flag / config-file key of ``senseexpo-train``).

    ``arch`` is ``<family>-<size>``: senseexpo-s|m|l, unet-s|m|l, lama-s|m|l, and the ablation
    variants senseexpo-transformer-only-*, senseexpo-ffc-only-*, senseexpo-backbone-*. Training stops
    after ``steps`` generator steps or ``time_budget_s`` seconds of training (cumulative over
    resumes), whichever comes first. ``init_from`` (a checkpoint path or a shipped predictor name
    such as ``senseexpo-s``) starts the generator from those weights: fine-tuning, e.g. with a BCE
    term added to a model trained with the paper's loss. The discriminator starts afresh.

    The recipe for a longer run (each off by default, so older recipes train as they did):
    ``augment`` gives every sample of a batch one of the 8 rotations / flips of its square window
    (:func:`dihedral`, the same for window and label, drawn from (seed, step)); ``accumulate_steps``
    sums the gradients of that many batches per optimiser step (effective batch ``batch_size`` x
    ``accumulate_steps``); ``lr_schedule="cosine"`` decays both learning rates along a cosine from
    their value to ``lr_min_fraction`` of it over ``steps`` after ``warmup_steps`` of linear warm-up;
    ``ema_decay`` > 0 keeps an exponential moving average of the generator's weights (and BatchNorm
    statistics; ``torch.optim.swa_utils.AveragedModel``), which validation scores and the checkpoint
    holds, against the eval-mode dips of the raw weights; ``ema_start_step`` > 0 makes it a copy of the raw weights
    for that many optimiser steps before it starts averaging (a run that starts far from its optimum, e.g. a pruned
    decoder, would otherwise average in its starting point for hundreds of steps).

    Distillation (for a slimmer net, e.g. ``senseexpo-slim-s``): ``teacher`` (a checkpoint path or shipped name) adds
    ``distill_weight`` x the mean |p_student - p_teacher| over the window to the loss, the teacher frozen in eval mode;
    ``init_matching_from`` starts the student from every tensor of that checkpoint whose name and shape match its own
    (the encoder and global branch of a full-width teacher), the rest freshly initialised, or with ``prune_decoder`` the
    narrower decoder pruned from the checkpoint's (the channels with the largest BatchNorm scales). The resume state
    records the teacher file's SHA-256 and refuses to continue against other weights.
    """

    data_dir: str
    out: str
    arch: str = "senseexpo-s"
    val_dir: str | None = None
    steps: int = 1000
    time_budget_s: float | None = None
    batch_size: int = 8
    lr: float = 1e-3
    disc_lr: float = 2e-4
    adv_weight: float = 0.1
    resnet_pl_weight: float = 30.0
    l1_weight: float = 1.0
    bce_weight: float = 0.0
    seed: int = 0
    val_every: int = 200
    val_samples: int = 64
    checkpoint_every: int = 100
    num_threads: int = 1
    device: str = "auto"
    progress: bool = True
    init_from: str | None = None
    augment: bool = False
    accumulate_steps: int = 1
    lr_schedule: str = "constant"
    warmup_steps: int = 0
    lr_min_fraction: float = 0.01
    ema_decay: float = 0.0
    ema_start_step: int = 0
    teacher: str | None = None
    distill_weight: float = 1.0
    init_matching_from: str | None = None
    prune_decoder: bool = False

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ConfigError:
            return ConfigError(f"TrainConfig.{name} = {getattr(self, name)!r}: {why}")

        parse_arch(self.arch)
        for name in ("steps", "batch_size", "val_every", "val_samples", "checkpoint_every", "num_threads", "accumulate_steps"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise bad(name, "must be an int >= 1")
        for name in ("lr", "disc_lr"):
            if not (isinstance(getattr(self, name), (int, float)) and getattr(self, name) > 0):
                raise bad(name, "must be a positive number")
        for name in ("adv_weight", "resnet_pl_weight", "l1_weight", "bce_weight", "distill_weight"):
            if not (isinstance(getattr(self, name), (int, float)) and math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise bad(name, "must be a finite number >= 0")
        if not isinstance(self.augment, bool):
            raise bad("augment", "must be True or False")
        if self.lr_schedule not in LR_SCHEDULES:
            raise bad("lr_schedule", f"must be one of {list(LR_SCHEDULES)}")
        if not (isinstance(self.warmup_steps, int) and not isinstance(self.warmup_steps, bool) and 0 <= self.warmup_steps < self.steps):
            raise bad("warmup_steps", "must be an int in [0, steps)")
        if not (isinstance(self.lr_min_fraction, (int, float)) and 0 <= self.lr_min_fraction <= 1):
            raise bad("lr_min_fraction", "must be in [0, 1]")
        if not (isinstance(self.ema_decay, (int, float)) and 0 <= self.ema_decay < 1):
            raise bad("ema_decay", "must be in [0, 1) (0 = no EMA)")
        if not (isinstance(self.ema_start_step, int) and not isinstance(self.ema_start_step, bool) and self.ema_start_step >= 0):
            raise bad("ema_start_step", "must be an int >= 0")
        if self.ema_start_step > 0 and self.ema_decay == 0:
            raise bad("ema_start_step", "needs an EMA (ema_decay > 0)")
        if self.init_from is not None and self.init_matching_from is not None:
            raise bad("init_matching_from", "give init_from (every tensor) or init_matching_from (the matching ones), not both")
        if not isinstance(self.prune_decoder, bool):
            raise bad("prune_decoder", "must be True or False")
        if self.prune_decoder and self.init_matching_from is None:
            raise bad("prune_decoder", "prunes the decoder of init_matching_from: give that checkpoint too")
        if self.time_budget_s is not None and not self.time_budget_s > 0:
            raise bad("time_budget_s", "must be a positive number of seconds or None")
        if self.device not in ("auto", "cpu", "cuda") and not self.device.startswith("cuda:"):
            raise bad("device", "must be 'auto', 'cpu', 'cuda' or 'cuda:N'")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the fields (stored in checkpoints as the recipe)."""
        return dataclasses.asdict(self)


#: ``TrainConfig.lr_schedule`` values.
LR_SCHEDULES = ("constant", "cosine")


def dihedral(x: torch.Tensor, k: int) -> torch.Tensor:
    """The ``k``-th of the 8 symmetries of the square (last two dims): a transpose when ``k`` >= 4, then ``k % 4``
    counter-clockwise quarter turns. ``k`` = 0 is the identity; every ``k`` maps a square window onto one."""
    if not 0 <= int(k) < 8:
        raise ConfigError(f"dihedral transform {k!r}: must be 0..7")
    if k >= 4:
        x = x.transpose(-1, -2)
    return torch.rot90(x, int(k) % 4, dims=(-2, -1))


def augment_batch(windows: torch.Tensor, labels: torch.Tensor, seed: int, step: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Each sample's window and label through the same :func:`dihedral` transform, drawn from (``seed``, ``step``)."""
    choices = np.random.default_rng([seed, step, 8]).integers(0, 8, size=len(windows))
    out_w = torch.stack([dihedral(w, int(k)) for w, k in zip(windows, choices)])
    out_l = torch.stack([dihedral(l, int(k)) for l, k in zip(labels, choices)])
    return out_w.contiguous(), out_l.contiguous()


def lr_factor(config: "TrainConfig", step: int) -> float:
    """The learning-rate multiplier of optimiser step ``step`` (0-based) under ``config.lr_schedule``."""
    if config.warmup_steps and step < config.warmup_steps:
        return (step + 1) / config.warmup_steps
    if config.lr_schedule == "constant":
        return 1.0
    span = max(config.steps - config.warmup_steps, 1)
    progress = min(max(step - config.warmup_steps, 0) / span, 1.0)
    low = config.lr_min_fraction
    return low + (1 - low) * 0.5 * (1 + math.cos(math.pi * progress))


def make_ema(generator: OccupancyNet, decay: float) -> torch.nn.Module:
    """``torch.optim.swa_utils.AveragedModel`` keeping ``decay`` * average + (1 - decay) * weights after each update,
    buffers (BatchNorm statistics) included."""
    from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

    return AveragedModel(generator, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)


def update_ema(ema: torch.nn.Module, generator: OccupancyNet, completed_steps: int, start_step: int = 0) -> None:
    """Fold the generator into ``ema`` after optimiser step ``completed_steps`` (1-based): up to ``start_step`` the
    EMA becomes a copy of the weights (AveragedModel copies when it has averaged nothing yet), averaging after."""
    if completed_steps <= start_step:
        ema.n_averaged.zero_()
    ema.update_parameters(generator)


def parse_arch(arch: str) -> tuple[str, Any, dict[str, Any]]:
    """``"senseexpo-s"`` -> ``("senseexpo_net", SenseExpoNetConfig, config overrides)``; a clear error for unknown names."""
    family, _, size = str(arch).rpartition("-")
    if family not in _ARCH_FAMILIES or size.upper() not in _ARCH_FAMILIES[family][1].SIZE_PRESETS:
        known = [f"{f}-{s.lower()}" for f, (_, cfg, _) in _ARCH_FAMILIES.items() for s in cfg.SIZE_PRESETS]
        raise ConfigError(f"unknown architecture {arch!r}; known: {', '.join(known)}")
    return _ARCH_FAMILIES[family]


def build_generator(arch: str, window_cells: int) -> OccupancyNet:
    """The untrained predictor network named ``arch`` for windows of ``window_cells``."""
    arch_name, config_class, overrides = parse_arch(arch)
    size = arch.rpartition("-")[2].upper()
    if "window_cells" in config_class.__dataclass_fields__:
        overrides = overrides | {"window_cells": window_cells}
    return build_network(arch_name, config_class.for_size(size, **overrides))


def load_resnet_pl(weight: float) -> tuple[ResNetPerceptualLoss | None, str]:
    """The ResNetPL loss module when ``weight`` > 0 and its weights file is on this machine, else None; plus why."""
    if weight <= 0:
        return None, "ResNetPL off (resnet_pl_weight = 0)"
    try:
        loss = ResNetPerceptualLoss.pretrained()
    except MapNotFoundError as exc:
        return None, f"ResNetPL weights absent: {exc}"
    return loss, "ResNetPL on (ADE20k dilated ResNet50 encoder)"


def _warn_resnet_pl_once(reason: str) -> None:
    global _resnet_pl_warned
    if not _resnet_pl_warned:
        warnings.warn(f"training without the ResNetPL perceptual loss: {reason}", RuntimeWarning, stacklevel=3)
        _resnet_pl_warned = True


def unknown_patch_weights(windows: torch.Tensor, stride: int) -> torch.Tensor:
    """Fraction of uncertain cells under each discriminator patch, (N, 1, S/stride, S/stride)."""
    return F.avg_pool2d(windows[:, UNCERTAIN_CHANNEL : UNCERTAIN_CHANNEL + 1], stride)


def masked_bce(logits: torch.Tensor, target_real: bool, weights: torch.Tensor) -> torch.Tensor:
    """BCE-with-logits against all-real / all-fake targets, averaged with ``weights`` (0 when the weights are all 0)."""
    target = torch.ones_like(logits) if target_real else torch.zeros_like(logits)
    per_patch = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    return (per_patch * weights).sum() / weights.sum().clamp_min(1e-6)


def generator_losses(
    generator: OccupancyNet, discriminator: PatchDiscriminator, windows: torch.Tensor, labels: torch.Tensor, config: TrainConfig,
    resnet_pl: ResNetPerceptualLoss | None = None, teacher: OccupancyNet | None = None,
) -> tuple[torch.Tensor, torch.Tensor, dict[str, float]]:
    """(total generator loss, detached probabilities, loss terms) for one batch (ResNetPL only when its module is given,
    the distillation term only with a ``teacher``)."""
    logits = generator(windows)
    probabilities = torch.sigmoid(logits)
    l1 = (probabilities - labels).abs().mean()
    total = config.l1_weight * l1
    terms = {"l1": float(l1.detach())}
    if teacher is not None and config.distill_weight > 0:
        with torch.no_grad():
            target = teacher.probabilities(windows)
        distill = (probabilities - target).abs().mean()
        total = total + config.distill_weight * distill
        terms["distill"] = float(distill.detach())
    if config.bce_weight > 0:
        bce = F.binary_cross_entropy_with_logits(logits, labels)
        total = total + config.bce_weight * bce
        terms["bce"] = float(bce.detach())
    if resnet_pl is not None and config.resnet_pl_weight > 0:
        perceptual = resnet_pl(probabilities, labels)
        total = total + config.resnet_pl_weight * perceptual
        terms["resnet_pl"] = float(perceptual.detach())
    if config.adv_weight > 0:
        weights = unknown_patch_weights(windows, discriminator.output_stride)
        adv = masked_bce(discriminator(windows, probabilities), True, weights)
        total = total + config.adv_weight * adv
        terms["adv_g"] = float(adv.detach())
    terms["total"] = float(total.detach())
    return total, probabilities.detach(), terms


def discriminator_loss(discriminator: PatchDiscriminator, windows: torch.Tensor, labels: torch.Tensor, fake: torch.Tensor) -> torch.Tensor:
    """Vanilla BCE discriminator loss (real labels vs detached predictions), masked to uncertain cells."""
    weights = unknown_patch_weights(windows, discriminator.output_stride)
    return 0.5 * (masked_bce(discriminator(windows, labels), True, weights) + masked_bce(discriminator(windows, fake), False, weights))


def evaluate_windows(model: OccupancyNet, windows: np.ndarray, labels: np.ndarray, device: torch.device, batch_size: int = 16) -> dict[str, float]:
    """Mean PSNR / SSIM of ``model``'s probabilities on float32 (N, 3, S, S) windows vs (N, S, S) labels."""
    was_training = model.training
    model.eval()
    outputs = []
    with torch.no_grad():
        for start in range(0, len(windows), batch_size):
            x = torch.from_numpy(windows[start : start + batch_size]).to(device)
            outputs.append(model.probabilities(x)[:, 0].cpu().numpy())
    model.train(was_training)
    predictions = np.concatenate(outputs).astype(np.float64)
    return {"psnr": float(psnr(predictions, labels)), "ssim": float(ssim(predictions, labels))}


def _resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device {name!r} requested but CUDA is not available")
    return torch.device(name)


def resume_path(out: str | Path) -> Path:
    """Where the full training state of a run writing ``out`` lives: ``<out>.resume.pt``."""
    out = Path(out)
    return out.with_name(out.name + RESUME_SUFFIX)


def best_path(out: str | Path) -> Path:
    """Where a run writing ``out`` keeps the model of its best validation PSNR so far: ``<out stem>.best<suffix>``."""
    out = Path(out)
    return out.with_name(f"{out.stem}.best{out.suffix}")


@dataclass
class TrainResult:
    """What :func:`train` did: final step, training seconds, last validation metrics, the checkpoint written."""

    step: int
    elapsed_s: float
    checkpoint: Path
    history: list[dict[str, float]]
    last_losses: dict[str, float]


def completed_run(config: TrainConfig) -> TrainResult | None:
    """The run ``config`` describes as :func:`train` would return it, without training: None when it was never started
    or has reached neither ``steps`` nor ``time_budget_s`` yet (read from its resume state; ``last_losses`` empty)."""
    out = Path(config.out)
    state_path = resume_path(out)
    if not (state_path.is_file() and out.is_file()):
        return None
    try:
        state = torch.load(state_path, map_location="cpu", weights_only=True)
        arch, step, elapsed_s, history = state["recipe"]["arch"], int(state["step"]), float(state["elapsed_s"]), list(state["history"])
    except Exception as exc:
        raise PredictorError(f"resume state {state_path} cannot be read ({type(exc).__name__}: {' '.join(str(exc).split())[:160]})") from exc
    _check_resume_arch(state_path, arch, config)
    return None if budget_left(config, step, elapsed_s) else TrainResult(step, elapsed_s, out, history, {})


def budget_left(config: TrainConfig, step: int, elapsed_s: float) -> bool:
    """Whether a run at ``step`` after ``elapsed_s`` training seconds trains on: below ``steps`` and ``time_budget_s``."""
    return step < config.steps and (config.time_budget_s is None or elapsed_s < config.time_budget_s)


def _check_resume_arch(state_path: Path, arch: str, config: TrainConfig) -> None:
    if arch != config.arch:
        raise PredictorError(f"resume state {state_path} is of architecture {arch!r}, not {config.arch!r}; use another out path")


class _BatchOrder:
    """Epoch-wise shuffled sample indices, reproducible from (seed, epoch) so a resumed run draws the same batches."""

    def __init__(self, n: int, seed: int) -> None:
        self.n, self.seed = n, seed

    def batch(self, step: int, batch_size: int) -> np.ndarray:
        """Indices of the batch of generator step ``step`` (0-based)."""
        per_epoch = max(self.n // batch_size, 1)
        epoch, position = divmod(step, per_epoch)
        order = np.random.default_rng([self.seed, epoch]).permutation(self.n)
        return np.sort(order[position * batch_size : (position + 1) * batch_size]) if self.n >= batch_size else order


def train(config: TrainConfig, on_step: Callable[[int, dict[str, float]], None] | None = None) -> TrainResult:
    """Run (or resume) one training run; returns when ``steps`` or ``time_budget_s`` is reached."""
    torch.set_num_threads(config.num_threads)
    device = _resolve_device(config.device)
    refuse_test_floors(config.data_dir, "training")
    if config.val_dir is not None:
        refuse_test_floors(config.val_dir, "validation (checkpoint selection)")
    dataset = WindowDataset(config.data_dir)
    if len(dataset) == 0:
        raise ConfigError(f"dataset {config.data_dir} holds no samples")
    window_cells = dataset.window_cells
    val_windows = val_labels = None
    if config.val_dir is not None:
        val_windows, val_labels = load_split_arrays(config.val_dir, limit=config.val_samples)

    torch.manual_seed(config.seed)
    generator = build_generator(config.arch, window_cells)
    if config.init_from is not None:
        load_weights_into(_init_checkpoint_path(config.init_from), generator)
    initialised_from: dict[str, Any] = {}
    if config.init_matching_from is not None:
        initialised_from = load_matching_weights(_init_checkpoint_path(config.init_matching_from), generator, config.prune_decoder)
        log.info("initialised %d tensors from %s (%d pruned, %d left fresh)", len(initialised_from["loaded"]), config.init_matching_from,
                 len(initialised_from["pruned"]), len(initialised_from["fresh"]))
    teacher, teacher_sha256 = None, None
    if config.teacher is not None:
        teacher_path = _init_checkpoint_path(config.teacher)
        teacher_sha256 = content_sha256(teacher_path)
        teacher, _ = load_checkpoint(teacher_path)
        teacher = teacher.to(device).eval()
        for parameter in teacher.parameters():
            parameter.requires_grad_(False)
    generator = generator.to(device)
    discriminator = PatchDiscriminator(DiscriminatorConfig()).to(device)
    opt_g = torch.optim.Adam(generator.parameters(), lr=config.lr, betas=(0.5, 0.999))
    opt_d = torch.optim.Adam(discriminator.parameters(), lr=config.disc_lr, betas=(0.5, 0.999))
    ema = make_ema(generator, config.ema_decay) if config.ema_decay > 0 else None
    generator_parameters = [p for p in generator.parameters() if p.requires_grad]
    resnet_pl, resnet_pl_reason = load_resnet_pl(config.resnet_pl_weight)
    use_resnet_pl = resnet_pl is not None
    if resnet_pl is not None:
        resnet_pl = resnet_pl.to(device)
    elif config.resnet_pl_weight > 0:
        _warn_resnet_pl_once(resnet_pl_reason)

    out = Path(config.out).expanduser()
    out.parent.mkdir(parents=True, exist_ok=True)
    state_path = resume_path(out)
    # A run killed while saving leaves a temp file (never a half-written checkpoint): remove this run's.
    remove_stale_temp_files(out.parent, [out.name, state_path.name, best_path(out).name])
    step, elapsed_s, history = 0, 0.0, []
    if state_path.is_file():
        step, elapsed_s, history = _restore(state_path, config, use_resnet_pl, generator, discriminator, opt_g, opt_d, ema, teacher_sha256)
        log.info("resumed %s at step %d (%.0f s trained)", state_path, step, elapsed_s)

    order = _BatchOrder(len(dataset), config.seed)
    generator.train()
    discriminator.train()
    from tqdm import tqdm

    bar = tqdm(total=config.steps, initial=step, desc=f"train {config.arch}", unit="step", disable=not config.progress, mininterval=5.0, dynamic_ncols=True)
    terms: dict[str, float] = {}

    def model_extra() -> dict[str, Any]:
        return {
            "recipe": config.to_dict(),
            "step": step,
            "elapsed_s": round(elapsed_s, 1),
            "resnet_pl": use_resnet_pl,
            "resnet_pl_note": resnet_pl_reason,
            "dataset": {"dir": str(config.data_dir), "samples": len(dataset), "seed": dataset.manifest.get("seed"),
                        "split": dataset.manifest.get("split"), "floor_subset": dataset.manifest.get("floor_subset")},
            "validation": history,
            "parameters": count_parameters(generator),
            "device": str(device),
            **({"initialised_from": {"checkpoint": config.init_matching_from, "tensors": len(initialised_from["loaded"]),
                                     "pruned": initialised_from["pruned"], "fresh": initialised_from["fresh"]}} if initialised_from else {}),
            **({"teacher_sha256": teacher_sha256} if teacher_sha256 else {}),
        }

    def shipped() -> OccupancyNet:
        """The weights validation scores and checkpoints hold: the EMA's when on, else the generator's."""
        return ema.module if ema is not None else generator

    def save() -> None:
        save_checkpoint(out, shipped(), extra=model_extra())
        state = {
            "step": step, "elapsed_s": elapsed_s, "history": history, "recipe": config.to_dict(), "resnet_pl": use_resnet_pl,
            "generator": generator.state_dict(), "discriminator": discriminator.state_dict(),
            "opt_g": opt_g.state_dict(), "opt_d": opt_d.state_dict(),
            "torch_rng": torch.get_rng_state(), "teacher_sha256": teacher_sha256,
        }
        if ema is not None:
            state["ema"] = ema.state_dict()
        atomic_write(state_path, lambda stream: torch.save(state, stream))

    while budget_left(config, step, elapsed_s):
        started = time.perf_counter()
        factor = lr_factor(config, step)
        for group in opt_g.param_groups:
            group["lr"] = config.lr * factor
        for group in opt_d.param_groups:
            group["lr"] = config.disc_lr * factor
        micro = config.accumulate_steps
        opt_g.zero_grad(set_to_none=True)
        opt_d.zero_grad(set_to_none=True)
        sums: dict[str, float] = {}
        for j in range(micro):  # the gradients of `micro` batches summed (each loss / micro): one effective batch
            index = step * micro + j
            windows, labels = dataset.batch(order.batch(index, config.batch_size))
            if config.augment:
                windows, labels = augment_batch(windows, labels, config.seed, index)
            windows, labels = windows.to(device), labels.to(device)
            loss_g, fake, micro_terms = generator_losses(generator, discriminator, windows, labels, config, resnet_pl, teacher)
            # only the generator's gradients: its adversarial term must not reach the discriminator's
            torch.autograd.backward(loss_g / micro, inputs=generator_parameters)
            if config.adv_weight > 0:
                loss_d = discriminator_loss(discriminator, windows, labels, fake)
                (loss_d / micro).backward()
                micro_terms["adv_d"] = float(loss_d.detach())
            for key, value in micro_terms.items():
                sums[key] = sums.get(key, 0.0) + value / micro
        opt_g.step()
        if config.adv_weight > 0:
            opt_d.step()
        if ema is not None:
            update_ema(ema, generator, step + 1, config.ema_start_step)
        terms = sums
        step += 1
        elapsed_s += time.perf_counter() - started
        bar.update(1)
        bar.set_postfix(l1=f"{terms['l1']:.4f}", refresh=False)
        if on_step is not None:
            on_step(step, terms)
        if val_windows is not None and step % config.val_every == 0:
            metrics = evaluate_windows(shipped(), val_windows, val_labels, device)
            history.append({"step": step, "elapsed_s": round(elapsed_s, 1), **{k: round(v, 4) for k, v in metrics.items()}, "l1": round(terms["l1"], 5)})
            bar.write(f"step {step} ({elapsed_s:.0f} s): val PSNR {metrics['psnr']:.3f} dB, SSIM {metrics['ssim']:.4f}, train L1 {terms['l1']:.4f}")
            if history[-1]["psnr"] >= max(h["psnr"] for h in history):  # compare the same rounded values
                save_checkpoint(best_path(out), shipped(), extra=model_extra() | {"selected": f"best validation PSNR, step {step}"})
        if step % config.checkpoint_every == 0:
            save()
    bar.close()
    save()
    return TrainResult(step=step, elapsed_s=elapsed_s, checkpoint=out, history=history, last_losses=terms)


def _init_checkpoint_path(spec: str) -> Path:
    """``init_from`` as a file: a shipped predictor name (``senseexpo-s``) or a checkpoint path; a clear error otherwise."""
    from senseexpo_gym.predictors.pretrained import PRETRAINED, pretrained_checkpoint_path

    if spec in PRETRAINED:
        return pretrained_checkpoint_path(spec)
    path = Path(spec).expanduser()
    if not path.is_file():
        raise ConfigError(f"TrainConfig.init_from = {spec!r}: no such checkpoint file and no shipped predictor of that name "
                          f"(shipped: {sorted(PRETRAINED)})")
    return path


def _restore(path: Path, config: TrainConfig, use_resnet_pl: bool, generator: OccupancyNet, discriminator: PatchDiscriminator,
             opt_g: torch.optim.Optimizer, opt_d: torch.optim.Optimizer, ema: torch.nn.Module | None = None,
             teacher_sha256: str | None = None) -> tuple[int, float, list[dict[str, float]]]:
    """Load the resume state of ``path`` into the given modules / optimizers; returns (step, elapsed_s, history).

    A run resumes only with the loss it started with: a ResNetPL term that appeared or
    disappeared since (weights file added or removed), or a distillation teacher whose file
    content changed (a shipped name promoted to new weights meanwhile), is refused with a clear error.
    """
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        _check_resume_arch(path, state["recipe"]["arch"], config)
        started_with = bool(state.get("resnet_pl", False))
        if started_with != use_resnet_pl:
            raise PredictorError(
                f"resume state {path} was trained {'with' if started_with else 'without'} the ResNetPL loss but it is now "
                f"{'available' if use_resnet_pl else 'unavailable'}; restore the weights file, set resnet_pl_weight to 0, "
                "or use another out path")
        started_teacher = state.get("teacher_sha256")
        if started_teacher != teacher_sha256 and (started_teacher or teacher_sha256):
            raise PredictorError(
                f"resume state {path} was distilled from a teacher of sha256 {started_teacher or '<none>'}, but teacher "
                f"{config.teacher!r} is now sha256 {teacher_sha256 or '<none>'}; resume with that teacher's file, or use another out path")
        generator.load_state_dict(state["generator"])
        discriminator.load_state_dict(state["discriminator"])
        opt_g.load_state_dict(state["opt_g"])
        opt_d.load_state_dict(state["opt_d"])
        if ema is not None:
            if "ema" not in state:
                raise PredictorError(f"resume state {path} was trained without an EMA (ema_decay 0); resume with ema_decay 0, or use another out path")
            ema.load_state_dict(state["ema"])
        torch.set_rng_state(state["torch_rng"])
    except PredictorError:
        raise
    except Exception as exc:
        raise PredictorError(f"resume state {path} cannot be used ({type(exc).__name__}: {' '.join(str(exc).split())[:160]}); delete it to start afresh") from exc
    return int(state["step"]), float(state["elapsed_s"]), list(state["history"])
