"""``senseexpo-train-rl``: train a learned goal selector with stable-baselines3, vectorised, seeded and resumable.

Examples::

    senseexpo-train-rl --out runs/rl-house --timesteps 200000                         # MaskablePPO, frontier choice, procedural houses
    senseexpo-train-rl --out runs/rl-mixed --maps mixed --envs 4 --predictor senseexpo-s
    senseexpo-train-rl --out runs/rl-house --timesteps 400000 --resume                 # continue from the latest checkpoint
    senseexpo-train-rl --out runs/ppo-house --algo ppo                                 # the baseline: plain PPO, continuous goal
    senseexpo-bench --maps kth --policies nearest_frontier senseexpo_frontier rl:runs/rl-house/model.zip

``--algo maskable-ppo`` (default; needs sb3-contrib, ``pip install 'senseexpo_gym[rl]'``) trains on the
frontier-choice env (:mod:`senseexpo_gym.rl.frontier_choice`): one timestep = one macro step (a goal
choice; ``info["step"]`` counts the underlying time steps T). ``--algo ppo`` trains plain PPO on the
continuous-goal env (one timestep = one time step T). Maps (``--maps``): ``procedural[:PRESET]``
(generated floors, default ``procedural:house``), ``kth-train`` (the KTH XML training floors,
:func:`senseexpo_gym.loaders.kth_xml_training_floors`: never the ``kth/grids`` test floors) or ``mixed``
(either, 1/2 each). ``--envs N`` runs N envs in worker processes (``SubprocVecEnv``; one env, or
``--vec dummy``: in this process). Env ``i`` is seeded ``--seed + i`` and the model with ``--seed``.

Output folder ``--out``:

* ``train_rl.json``: the settings (a resumed run must use the same; ``--timesteps``, ``--envs``,
  ``--vec``, ``--checkpoint-every``, ``--keep-checkpoints``, ``--device`` may change);
* ``checkpoints/model_<timesteps>_steps.zip``: every ``--checkpoint-every`` timesteps, the last
  ``--keep-checkpoints`` kept; ``model.zip``: the final model (the one ``rl:PATH`` evaluates).
  Every zip is written atomically and carries the env settings evaluation reads back;
* ``logs/progress.csv``: SB3's log (losses, fps, episode reward and length in macro steps) plus
  ``rollout/ep_coverage_mean`` and ``rollout/ep_T_mean`` (final observed coverage and underlying
  time steps of the episodes that ended); a resumed run appends to it. ``logs/tb/``: the same for
  TensorBoard, only when ``tensorboard`` is installed (``pip install tensorboard``; otherwise CSV only);
* ``logs/monitor-<timesteps>.monitor.csv``: one row per episode (SB3's ``VecMonitor``), one file per run segment;
  ``logs/learning_curve.png``: episode reward, final coverage and length against timesteps (from ``progress.csv``);
* ``scorer.pt`` (``--policy-net scorer``, the default): the trained candidate scorer as plain PyTorch
  weights, what ``learned_frontier`` runs (``make_policy("learned_frontier", weights=...)``; the
  shipped policy is one such file).

``--resume`` continues from the newest checkpoint with its timestep count (the model's optimiser
state included) up to ``--timesteps`` in total; an interrupted run (Ctrl-C) writes a checkpoint first.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib.util
import json
import os
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from senseexpo_gym.atomic import atomic_write, atomic_write_bytes, remove_stale_temp_files
from senseexpo_gym.cli_common import OneLineArgumentParser, check_predictor_specs, require_writable_folder, run_main
from senseexpo_gym.errors import ConfigError

PROG = "senseexpo-train-rl"
ALGOS = ("maskable-ppo", "ppo")
#: Policy networks of ``--algo maskable-ppo``: the per-candidate scorer (learned_frontier's) or SB3's MultiInputPolicy.
POLICY_NETS = ("scorer", "mlp")
SCORER_FILE = "scorer.pt"
VEC_KINDS = ("auto", "subproc", "dummy")
SETTINGS_FILE = "train_rl.json"
FINAL_MODEL = "model.zip"
CHECKPOINTS = "checkpoints"
#: Settings a resumed run may change (where and how long it runs, not what it trains).
RESUMABLE_CHANGES = ("timesteps", "envs", "vec", "checkpoint_every", "keep_checkpoints", "device", "progress", "resume", "out")
#: What a run folder written before a setting existed was trained with (its ``train_rl.json`` lacks the key).
LEGACY_SETTINGS = {"policy_net": "mlp", "reward_scale": 1.0}
_CHECKPOINT_NAME = re.compile(r"^model_(\d+)_steps\.zip$")


@dataclass(frozen=True)
class RLTrainConfig:
    """Everything a ``senseexpo-train-rl`` run depends on (units and defaults as the CLI flags).

    Attributes:
        out: output folder (see the module docstring).
        algo: ``"maskable-ppo"`` (frontier choice) or ``"ppo"`` (continuous goal, the baseline).
        policy_net: maskable-ppo's network: ``"scorer"`` (one network scores every candidate,
            :mod:`senseexpo_gym.rl.scorer_policy`; exported as ``scorer.pt`` for ``learned_frontier``) or
            ``"mlp"`` (SB3's MultiInputPolicy over the whole observation). Ignored by ppo.
        maps: ``"procedural[:PRESET]"``, ``"kth-train"`` or ``"mixed"``.
        envs / vec: number of envs and how they run (``"auto"``: subprocesses when more than one).
        seed: seed of the model and (``seed + i``) of env ``i``.
        timesteps: total timesteps to train (macro steps for maskable-ppo, time steps for ppo).
        checkpoint_every / keep_checkpoints: checkpoint period in timesteps, and how many to keep.
        resume: continue from the newest checkpoint in ``out``.
        predictor: the env's map predictor (a registered name or checkpoint path).
        window_cells / overview_cells: the env's local window and overview sizes (cells); evaluation
            crops or resizes its own to these.
        num_candidates / macro_step_budget / visibility_gain: the frontier-choice env's K, budget (time
            steps per macro step at most) and MapEx-style visibility feature.
        max_steps: time steps T per episode before truncation.
        step_cost: reward subtracted per time step (m²; 0 = reward is only the newly observed area).
        reward_scale: the factor PPO's rewards are multiplied by (Gymnasium's ``TransformReward``), so
            returns of hundreds of m² come to the order of 1 the value network fits well; the logged
            episode rewards are in these scaled units.
        n_steps / batch_size / n_epochs / learning_rate / gamma: PPO's hyperparameters (n_steps per env).
        device: torch device of the model.
        progress: show a tqdm progress bar.
    """

    out: str
    algo: str = "maskable-ppo"
    policy_net: str = "scorer"
    maps: str = "procedural:house"
    envs: int = 2
    vec: str = "auto"
    seed: int = 0
    timesteps: int = 100_000
    checkpoint_every: int = 10_000
    keep_checkpoints: int = 3
    resume: bool = False
    predictor: str = "senseexpo-s"
    window_cells: int = 64
    overview_cells: int = 64
    num_candidates: int = 16
    macro_step_budget: int = 100
    visibility_gain: bool = True
    max_steps: int = 1000
    step_cost: float = 0.0
    reward_scale: float = 1.0
    n_steps: int = 256
    batch_size: int = 64
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    device: str = "cpu"
    progress: bool = True

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ConfigError:
            return ConfigError(f"{name.replace('_', '-')} = {getattr(self, name)!r}: {why}")

        if self.algo not in ALGOS:
            raise bad("algo", f"must be one of {ALGOS}")
        if self.policy_net not in POLICY_NETS:
            raise bad("policy_net", f"must be one of {POLICY_NETS}")
        if self.vec not in VEC_KINDS:
            raise bad("vec", f"must be one of {VEC_KINDS}")
        parse_maps(self.maps)
        for name in ("envs", "timesteps", "checkpoint_every", "keep_checkpoints", "window_cells", "overview_cells", "num_candidates",
                     "macro_step_budget", "max_steps", "n_steps", "batch_size", "n_epochs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise bad(name, "must be an integer >= 1")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise bad("seed", "must be an integer >= 0")
        if not (isinstance(self.learning_rate, (int, float)) and self.learning_rate > 0):
            raise bad("learning_rate", "must be a number > 0")
        if not (isinstance(self.gamma, (int, float)) and 0 < self.gamma <= 1):
            raise bad("gamma", "must be in (0, 1]")
        if not (isinstance(self.step_cost, (int, float)) and self.step_cost >= 0):
            raise bad("step_cost", "must be a number >= 0")
        if not (isinstance(self.reward_scale, (int, float)) and self.reward_scale > 0):
            raise bad("reward_scale", "must be a number > 0")

    @property
    def trains_scorer(self) -> bool:
        """True when the run trains the candidate scorer (maskable-ppo with ``policy_net="scorer"``), exported as ``scorer.pt``."""
        return self.algo == "maskable-ppo" and self.policy_net == "scorer"

    def settings(self) -> dict[str, Any]:
        """The fields that define what is trained (compared on ``--resume``)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in RESUMABLE_CHANGES}


def parse_maps(maps: str) -> tuple[str | None, str | None]:
    """``--maps`` as (training_maps of the env pool, procedural preset): ``procedural[:PRESET]``, ``kth-train`` or ``mixed``."""
    from senseexpo_gym.generators.floorplan import FLOOR_PLAN_PRESETS

    if maps in ("kth-train", "mixed"):
        return maps, "house"
    if maps == "procedural" or maps.startswith("procedural:"):
        preset = maps.split(":", 1)[1] if ":" in maps else "house"
        if preset not in FLOOR_PLAN_PRESETS:
            raise ConfigError(f"--maps {maps}: unknown procedural preset {preset!r}; known: {', '.join(sorted(FLOOR_PLAN_PRESETS))}")
        return None, preset
    from senseexpo_gym.loaders import refuse_test_maps

    refuse_test_maps([maps], "--maps")  # a test floor given as a path is named as one
    raise ConfigError(f"--maps {maps!r}: must be procedural[:PRESET], kth-train (KTH XML training floors) or mixed")


def check_training_maps(config: RLTrainConfig) -> None:
    """List the run's training floors now (``--maps kth-train`` / ``mixed``), so none, or a test floor among them, is refused before any work."""
    from senseexpo_gym.rl.map_pool import training_map_groups

    training_maps, _ = parse_maps(config.maps)
    if training_maps is not None:
        training_map_groups(training_maps)


def env_settings(config: RLTrainConfig) -> dict[str, Any]:
    """The keyword arguments of the training env (stored in every model zip, for evaluation)."""
    training_maps, preset = parse_maps(config.maps)
    kwargs: dict[str, Any] = {"window_cells": config.window_cells, "overview_cells": config.overview_cells, "predictor": config.predictor,
                              "max_steps": config.max_steps, "step_cost": float(config.step_cost), "floorplan_preset": preset}
    if training_maps is not None:
        kwargs["training_maps"] = training_maps
    if config.algo == "maskable-ppo":
        kwargs.update(num_candidates=config.num_candidates, macro_step_budget=config.macro_step_budget, visibility_gain=config.visibility_gain)
    return kwargs


def make_training_env(algo: str, kwargs: dict[str, Any], reward_scale: float = 1.0) -> Any:
    """One training env (a top-level function, so worker processes can build it): frontier choice or the plain env,
    its rewards multiplied by ``reward_scale``."""
    import operator

    from gymnasium.wrappers import TransformReward

    import senseexpo_gym  # noqa: F401  (registers the env ids in spawned workers)

    if algo == "maskable-ppo":
        from senseexpo_gym.rl.frontier_choice import FrontierChoiceEnv

        env = FrontierChoiceEnv(**kwargs)
    else:
        from senseexpo_gym.rl.map_pool import TrainingMapsEnv

        env = TrainingMapsEnv(**kwargs)
    return env if reward_scale == 1.0 else TransformReward(env, functools.partial(operator.mul, float(reward_scale)))


def algorithm_class(algo: str) -> type:
    """MaskablePPO (sb3-contrib, a clear error when missing) or PPO."""
    if algo == "maskable-ppo":
        from senseexpo_gym.rl.sb3_policy import maskable_ppo_class

        return maskable_ppo_class()
    from stable_baselines3 import PPO

    return PPO


def policy_class(config: RLTrainConfig) -> Any:
    """The SB3 policy of a run: the candidate scorer, or SB3's MultiInputPolicy."""
    if config.trains_scorer:
        from senseexpo_gym.rl.scorer_policy import CandidateScorerPolicy

        return CandidateScorerPolicy
    return "MultiInputPolicy"


def model_recipe(config: RLTrainConfig, kwargs: dict[str, Any]) -> dict[str, Any]:
    """What a model was trained with (stored in its zip and in an exported scorer file): JSON-able."""
    return {"format": 1, "algo": config.algo, "policy_net": config.policy_net, "maps": config.maps, "seed": config.seed,
            "reward_scale": config.reward_scale, "n_steps": config.n_steps, "batch_size": config.batch_size, "n_epochs": config.n_epochs,
            "learning_rate": config.learning_rate, "gamma": config.gamma, **kwargs}


# ---------------------------------------------------------------------- checkpoints
def checkpoint_path(out: Path, timesteps: int) -> Path:
    return out / CHECKPOINTS / f"model_{int(timesteps):09d}_steps.zip"


def checkpoints(out: Path) -> list[tuple[int, Path]]:
    """(timesteps, path) of every checkpoint in ``out``, oldest first."""
    folder = Path(out) / CHECKPOINTS
    found = []
    for path in folder.glob("model_*_steps.zip") if folder.is_dir() else []:
        match = _CHECKPOINT_NAME.match(path.name)
        if match:
            found.append((int(match.group(1)), path))
    return sorted(found)


def save_model_atomically(model: Any, path: Path) -> Path:
    """``model.save`` into a temp file, then renamed onto ``path`` (never a half-written zip)."""
    return atomic_write(path, lambda stream: model.save(stream))


def save_checkpoint(model: Any, out: Path, keep: int) -> Path:
    """A checkpoint at the model's timestep count; older ones beyond ``keep`` are removed."""
    path = save_model_atomically(model, checkpoint_path(out, model.num_timesteps))
    for _, old in checkpoints(out)[:-keep]:
        old.unlink(missing_ok=True)
    return path


# ---------------------------------------------------------------------- logging
def resumable_csv_output(filename: Path) -> Any:
    """SB3's CSV log writer, continuing an existing ``progress.csv`` (header and rows kept) instead of truncating it."""
    from stable_baselines3.common.logger import CSVOutputFormat

    class ResumableCSVOutputFormat(CSVOutputFormat):
        def __init__(self, name: str) -> None:  # noqa: D401 - CSVOutputFormat's attributes, without the truncation
            existed = os.path.isfile(name) and os.path.getsize(name) > 0
            self.file = open(name, "r+" if existed else "w+")
            self.keys = []
            self.separator = ","
            self.quotechar = '"'
            if existed:
                header = self.file.readline().rstrip("\n")
                self.keys = header.split(",") if header else []
                self.file.seek(0, os.SEEK_END)

    return ResumableCSVOutputFormat(str(filename))


def tensorboard_available() -> bool:
    """True when the ``tensorboard`` package (which torch's SummaryWriter needs) is installed."""
    return importlib.util.find_spec("tensorboard") is not None


def make_logger(out: Path) -> tuple[Any, list[str]]:
    """SB3 logger writing ``logs/progress.csv`` (resumable) and, when installed, TensorBoard under ``logs/tb``; and its format names."""
    from stable_baselines3.common.logger import Logger, TensorBoardOutputFormat

    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    formats = [resumable_csv_output(logs / "progress.csv")]
    names = ["csv"]
    if tensorboard_available():
        formats.append(TensorBoardOutputFormat(str(logs / "tb")))
        names.append("tensorboard")
    return Logger(str(logs), formats), names


def training_callback(config: RLTrainConfig, out: Path, bar: Any) -> Any:
    """The callback: progress bar, episode coverage / T into the log, periodic checkpoints."""
    from stable_baselines3.common.callbacks import BaseCallback

    class TrainingCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.last_checkpoint = 0
            self.coverages: list[float] = []
            self.episode_steps: list[int] = []

        def _on_training_start(self) -> None:
            self.last_checkpoint = self.model.num_timesteps

        def _on_step(self) -> bool:
            bar.update(self.model.num_timesteps - bar.n)
            for info, done in zip(self.locals.get("infos", ()), self.locals.get("dones", ())):
                if done and "coverage" in info:
                    self.coverages.append(float(info["coverage"]))
                    self.episode_steps.append(int(info.get("step", 0)))
            if self.model.num_timesteps - self.last_checkpoint >= config.checkpoint_every:
                save_checkpoint(self.model, out, config.keep_checkpoints)
                self.last_checkpoint = self.model.num_timesteps
            return True

        def _on_rollout_end(self) -> None:
            if self.coverages:
                self.logger.record("rollout/ep_coverage_mean", sum(self.coverages) / len(self.coverages))
                self.logger.record("rollout/ep_T_mean", sum(self.episode_steps) / len(self.episode_steps))
                self.coverages, self.episode_steps = [], []

    return TrainingCallback()


#: Columns of ``logs/progress.csv`` the learning curve draws: (column, axis label).
CURVE_COLUMNS = (("rollout/ep_rew_mean", "episode reward (x reward scale)"), ("rollout/ep_coverage_mean", "final observed coverage"),
                 ("rollout/ep_T_mean", "episode length T (time steps)"))


def plot_learning_curve(out: Path) -> Path | None:
    """``logs/learning_curve.png``: episode reward, final coverage and length against timesteps, from ``logs/progress.csv``."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from senseexpo_gym.atomic import atomic_save_figure_png

    path = out / "logs" / "progress.csv"
    if not path.is_file():
        return None
    with open(path, newline="") as stream:
        rows = [r for r in csv.DictReader(stream) if r.get("time/total_timesteps")]
    if not rows:
        return None
    fig, axes = plt.subplots(1, len(CURVE_COLUMNS), figsize=(4.2 * len(CURVE_COLUMNS), 3.2))
    for ax, (column, label) in zip(axes, CURVE_COLUMNS):
        points = [(int(r["time/total_timesteps"]), float(r[column])) for r in rows if r.get(column)]
        if points:
            ax.plot(*zip(*points), marker=".", lw=1)
        ax.set_xlabel("timesteps (decisions)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{out.name}: one point per rollout (episodes that ended in it)", fontsize=9)
    fig.tight_layout()
    return atomic_save_figure_png(fig, out / "logs" / "learning_curve.png")


# ---------------------------------------------------------------------- training
@dataclass(frozen=True)
class RLTrainResult:
    """What a run produced: the final model, its timestep count, the newest checkpoint, and the run's throughput."""

    model_path: Path
    num_timesteps: int
    resumed_from: int
    checkpoint: Path | None
    wall_s: float
    env_steps: int  # underlying time steps T run in this segment (every env)
    log_formats: tuple[str, ...]
    scorer_path: Path | None = None  # the exported candidate scorer (--policy-net scorer)

    @property
    def timesteps_per_s(self) -> float:
        return (self.num_timesteps - self.resumed_from) / self.wall_s if self.wall_s > 0 else float("nan")

    @property
    def env_steps_per_s(self) -> float:
        return self.env_steps / self.wall_s if self.wall_s > 0 else float("nan")


def check_resume(config: RLTrainConfig, out: Path) -> tuple[int, Path] | None:
    """The checkpoint to resume from (None: start afresh); refuses a mismatching or unasked-for resume, naming why."""
    found = checkpoints(out)
    settings_path = out / SETTINGS_FILE
    if not config.resume:
        if found or (out / FINAL_MODEL).exists():
            raise ConfigError(f"output folder {out} already holds a training run; pass --resume to continue it or choose another --out")
        return None
    if settings_path.is_file():
        try:
            stored = json.loads(settings_path.read_text())
        except ValueError as exc:
            raise ConfigError(f"{settings_path} is not valid JSON ({exc}); it records the run being resumed") from exc
        stored = {**LEGACY_SETTINGS, **stored}
        current = config.settings()
        changed = sorted(k for k in current if stored.get(k) != current[k])
        if changed:
            details = ", ".join(f"{k}: {stored.get(k)!r} -> {current[k]!r}" for k in changed)
            raise ConfigError(f"--resume: the run in {out} was trained with other settings ({details}); resume with the same ones")
    return found[-1] if found else None


def train_rl(config: RLTrainConfig) -> RLTrainResult:
    """Train (or resume) as ``config`` says; returns what was written (see the module docstring)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor
    from tqdm import tqdm

    cls = algorithm_class(config.algo)  # sb3-contrib missing: refused before any work
    check_predictor_specs([config.predictor])
    check_training_maps(config)
    out = require_writable_folder(Path(config.out), "output folder")
    if (out / CHECKPOINTS).is_dir():  # a killed writer's temp files (never a half-written checkpoint)
        remove_stale_temp_files(out / CHECKPOINTS)
    start = check_resume(config, out)
    atomic_write_bytes(out / SETTINGS_FILE, (json.dumps(config.settings(), indent=2, sort_keys=True) + "\n").encode())

    kwargs = env_settings(config)
    factories = [functools.partial(make_training_env, config.algo, kwargs, float(config.reward_scale)) for _ in range(config.envs)]
    subproc = config.vec == "subproc" or (config.vec == "auto" and config.envs > 1)
    venv = SubprocVecEnv(factories) if subproc else DummyVecEnv(factories)
    resumed_from = start[0] if start else 0
    try:
        venv = VecMonitor(venv, str(out / "logs" / f"monitor-{resumed_from}"), info_keywords=("coverage", "step"))
        venv.seed(config.seed + resumed_from)
        if start is not None:
            model = cls.load(start[1], env=venv, device=config.device)
        else:
            model = cls(policy_class(config), venv, n_steps=config.n_steps, batch_size=config.batch_size, n_epochs=config.n_epochs,
                        learning_rate=config.learning_rate, gamma=config.gamma, seed=config.seed, device=config.device, verbose=0)
        from senseexpo_gym.rl.sb3_policy import METADATA_ATTRIBUTE

        recipe = model_recipe(config, kwargs)
        setattr(model, METADATA_ATTRIBUTE, recipe)
        logger, formats = make_logger(out)
        model.set_logger(logger)
        remaining = config.timesteps - model.num_timesteps
        env_steps_before = _env_steps(venv)
        t0 = time.perf_counter()
        with tqdm(total=config.timesteps, initial=model.num_timesteps, disable=not config.progress, desc="training", unit="step") as bar:
            if remaining > 0:
                try:
                    model.learn(total_timesteps=remaining, reset_num_timesteps=start is None, callback=training_callback(config, out, bar))
                except KeyboardInterrupt:
                    path = save_checkpoint(model, out, config.keep_checkpoints)
                    print(f"{PROG}: interrupted at {model.num_timesteps} timesteps; checkpoint {path}; continue with --resume",
                          file=sys.stderr)
                    raise
        wall_s = time.perf_counter() - t0
        env_steps = _env_steps(venv) - env_steps_before
        checkpoint = save_checkpoint(model, out, config.keep_checkpoints) if remaining > 0 else (start[1] if start else None)
        final = save_model_atomically(model, out / FINAL_MODEL)
        plot_learning_curve(out)
        scorer = None
        if config.trains_scorer:
            from senseexpo_gym.rl.scorer_policy import export_scorer

            scorer = export_scorer(model, out / SCORER_FILE, timesteps=int(model.num_timesteps), **recipe)
        logger.close()
        return RLTrainResult(final, int(model.num_timesteps), resumed_from, checkpoint, wall_s, env_steps, tuple(formats), scorer)
    finally:
        venv.close()


def _env_steps(venv: Any) -> int:
    """Underlying time steps T run so far in every env of ``venv`` (each env's running count)."""
    return int(sum(venv.env_method("underlying_steps")))


# ---------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    defaults = RLTrainConfig(out="")
    parser = OneLineArgumentParser(prog=PROG, description="Train a learned goal selector (MaskablePPO over frontier candidates, or PPO).")
    parser.add_argument("--out", required=True, help="output folder: settings, checkpoints, model.zip, logs")
    parser.add_argument("--algo", choices=ALGOS, default=defaults.algo, help="maskable-ppo: frontier choice (default); ppo: continuous goal (baseline)")
    parser.add_argument("--policy-net", choices=POLICY_NETS, default=defaults.policy_net,
                        help="maskable-ppo's network: scorer (per candidate; exported as scorer.pt for learned_frontier) or mlp")
    parser.add_argument("--maps", default=defaults.maps, help="procedural[:PRESET] (default procedural:house), kth-train (KTH XML training floors) or mixed")
    parser.add_argument("--envs", type=int, default=defaults.envs, help=f"parallel envs (default {defaults.envs})")
    parser.add_argument("--vec", choices=VEC_KINDS, default=defaults.vec, help="auto: SubprocVecEnv for more than one env, else DummyVecEnv")
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--timesteps", type=int, default=defaults.timesteps, help="total timesteps (macro steps for maskable-ppo)")
    parser.add_argument("--checkpoint-every", type=int, default=defaults.checkpoint_every, help="timesteps between checkpoints")
    parser.add_argument("--keep-checkpoints", type=int, default=defaults.keep_checkpoints)
    parser.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    parser.add_argument("--predictor", default=defaults.predictor, help="the env's predictor (default: SenseExpoNet-S; smoothing is fastest)")
    for name, kind in (("window_cells", int), ("overview_cells", int), ("num_candidates", int), ("macro_step_budget", int), ("max_steps", int),
                       ("step_cost", float), ("reward_scale", float), ("n_steps", int), ("batch_size", int), ("n_epochs", int), ("learning_rate", float), ("gamma", float)):
        parser.add_argument("--" + name.replace("_", "-"), type=kind, default=getattr(defaults, name), help=f"default {getattr(defaults, name)!r}")
    parser.add_argument("--no-visibility-gain", action="store_true", help="skip the MapEx-style visibility feature (faster; the feature is 0)")
    parser.add_argument("--device", default=defaults.device)
    parser.add_argument("--no-progress", action="store_true")
    return parser


def config_from_args(args: argparse.Namespace) -> RLTrainConfig:
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(RLTrainConfig) if hasattr(args, f.name)}
    values["visibility_gain"] = not args.no_visibility_gain
    values["progress"] = not args.no_progress
    return RLTrainConfig(**values)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``senseexpo-train-rl``; returns the exit status (2 = bad input, one line on stderr; 130 = interrupted)."""
    args = build_parser().parse_args(argv)

    def run() -> int:
        try:
            result = train_rl(config_from_args(args))
        except KeyboardInterrupt:
            return 130
        scorer = f", scorer {result.scorer_path} (learned_frontier weights)" if result.scorer_path else ""
        print(f"{PROG}: {result.num_timesteps} timesteps -> {result.model_path} (checkpoint {result.checkpoint}{scorer}); "
              f"{result.timesteps_per_s:.2f} timesteps/s, {result.env_steps_per_s:.1f} env steps/s this run; "
              f"logs: {', '.join(result.log_formats)}" + ("" if "tensorboard" in result.log_formats else " (pip install tensorboard for TensorBoard logs)"))
        return 0

    return run_main(PROG, run, output=args.out)


if __name__ == "__main__":
    sys.exit(main())
