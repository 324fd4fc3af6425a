"""The common evaluation loop: every (policy, map, start, seed) episode, in parallel workers, resumable.

:func:`evaluate` builds one job per episode and hands the ones not already finished to an
executor (:mod:`senseexpo_gym.evaluation.executor`: this process, local worker processes, or
Ray on one machine or a cluster). Each worker keeps one env per map and runs the episode
(``policy.act`` -> ``env.step`` until the env terminates or truncates, or the policy reports
exploration complete); this process writes each finished episode at once, atomically
(:func:`~senseexpo_gym.evaluation.results.save_episode`), so an interrupted run loses at most the
episodes in flight; a restarted run loads every finished episode whose fingerprint matches and
never recomputes it, whichever backend ran it. A policy or env that raises ends only its own
episode, recorded with termination ``"error"`` and the message.

Names: each episode is stored and tabled under its policy's name, plus ``@<predictor>`` when the env's or the
policy's predictor is benchmark-only (``@oracle``, ``@oracle-map``: :func:`episode_policy_name`), and its record
names the env's and the policy's predictors with their checkpoints' content hashes
(:mod:`senseexpo_gym.evaluation.predictor_identity`), which ``summaries.csv`` carries as columns.

Starts: ``"published"`` (default) runs every published start pose of each map (one env-default
start for maps without); a list of ints picks published start indices; ``None`` lets the env
choose (a published pose drawn from the seed, or a random free pose).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import gymnasium as gym
import numpy as np

from senseexpo_gym.atomic import remove_stale_temp_files
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.evaluation.executor import EpisodeExecutor, check_backend, make_executor
from senseexpo_gym.evaluation.fingerprint import changed_parts, episode_fingerprint, policy_identity, provenance
from senseexpo_gym.evaluation.predictor_identity import benchmark_policy_name, predictor_columns
from senseexpo_gym.evaluation.results import (
    EPISODES_FOLDER, TRACE_COLUMNS, EpisodeKey, EpisodeRecord, EvaluationResult, ResumeReport, Trajectory, episode_path, load_episode,
    save_episode,
)
from senseexpo_gym.policies import POLICY_NAMES, ExplorationPolicy, make_policy
from senseexpo_gym.predictors.registry import make_predictor

if TYPE_CHECKING:
    from senseexpo_gym.envs.config import ExplorationConfig


@dataclass(frozen=True)
class MapSpec:
    """A map to evaluate on: a short name, the dataset it belongs to, and the env overrides that select it."""

    name: str
    dataset: str
    env_overrides: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PolicySpec:
    """A policy by registered name with config overrides, or built by ``factory(env)`` (top-level function for workers > 1).

    The override ``predictor`` (a registered predictor name or a checkpoint path) gives the policy
    its own predictor instead of the env's, e.g. a LaMa checkpoint as MapEx's global predictor.
    ``base_policy`` names the registered policy when ``name`` is only a label, such as a sweep
    point ``senseexpo_frontier[switch_margin=0.2]`` (:mod:`senseexpo_gym.evaluation.sweep`).
    """

    name: str
    overrides: dict[str, Any] = field(default_factory=dict)
    factory: Callable[[gym.Env], ExplorationPolicy] | None = None
    base_policy: str | None = None

    @property
    def registered_name(self) -> str:
        """The registered policy this spec builds (``base_policy``, else ``name``)."""
        return self.base_policy or self.name


@dataclass(frozen=True)
class EvaluationConfig:
    """How to run an evaluation.

    Attributes:
        env_id: registered Gymnasium id every episode runs in.
        env_overrides: ``ExplorationConfig`` overrides for every episode (predictor, lidar, ...).
        max_steps: time steps before an episode is truncated (``termination = "max_steps"``).
        workers: parallel workers (1 = run in this process with the local backend; Ray CPUs of a local Ray instance).
        out_dir: folder for the episode files and tables; None = keep results in memory only (no resume).
        progress: show a tqdm progress bar.
        backend: where episodes run (:mod:`senseexpo_gym.evaluation.executor`): ``"local"`` (this
            machine's processes) or ``"ray"`` (Ray tasks; ``pip install 'senseexpo_gym[ray]'``).
        address: with ``backend="ray"``, ``HOST:PORT`` of a running Ray cluster's head; None = a local Ray instance.
        replays: render the first this many episodes run of each policy as replays while they run (in the workers),
            into ``<out_dir>/replays/`` (:mod:`senseexpo_gym.evaluation.replay`; episodes loaded from an earlier run
            are re-simulated by :func:`~senseexpo_gym.evaluation.replay.render_replays` instead).
        replay_settings: formats, frames and size of those replays (a ``ReplaySettings``; None = GIF, the defaults).

    ``workers``, ``backend``, ``address`` and the replays say only where and how episodes run: they are not part of any
    episode's fingerprint, so results computed on one backend are reused on another.
    """

    env_id: str = "SenseExpo-v0"
    env_overrides: dict[str, Any] = field(default_factory=dict)
    max_steps: int = 1000
    workers: int = 1
    out_dir: str | None = None
    progress: bool = True
    backend: str = "local"
    address: str | None = None
    replays: int = 0
    replay_settings: Any = None

    def __post_init__(self) -> None:
        if not (isinstance(self.replays, int) and self.replays >= 0):
            raise ConfigError(f"EvaluationConfig.replays = {self.replays!r}: must be an integer >= 0 (episodes per policy)")
        if not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise ConfigError(f"EvaluationConfig.max_steps = {self.max_steps!r}: must be an integer >= 1")
        if not (isinstance(self.workers, int) and self.workers >= 1):
            raise ConfigError(f"EvaluationConfig.workers = {self.workers!r}: must be an integer >= 1")
        if "max_steps" in self.env_overrides:
            raise ConfigError("EvaluationConfig.env_overrides: set max_steps on EvaluationConfig, not in env_overrides")
        if not isinstance(self.backend, str):
            raise ConfigError(f"EvaluationConfig.backend = {self.backend!r}: must be a backend name (local, ray)")
        if self.address is not None and not isinstance(self.address, str):
            raise ConfigError(f"EvaluationConfig.address = {self.address!r}: must be 'HOST:PORT' or None")
        try:
            check_backend(self.backend, self.address)
        except ConfigError as exc:
            raise ConfigError(f"EvaluationConfig (backend {self.backend!r}, address {self.address!r}): {exc}") from exc


@dataclass(frozen=True)
class EpisodeJob:
    """Everything a worker needs to run one episode (picklable)."""

    key: EpisodeKey
    env_id: str
    env_kwargs: dict[str, Any]
    policy: PolicySpec
    max_steps: int
    fingerprint: str
    out_dir: str | None
    provenance: dict[str, str] = field(default_factory=dict)
    predictors: dict[str, str] | None = None
    #: Render this episode's replay as it runs (a ``ReplaySettings``; None = no replay): not part of the fingerprint.
    replay: Any = None


# ---------------------------------------------------------------------- map specs
def procedural_maps(count: int, preset: str = "office", first_seed: int = 0) -> list[MapSpec]:
    """``count`` embedded procedural floor plans (generator seeds ``first_seed`` ...); dataset ``procedural-<preset>``."""
    return [MapSpec(f"{preset}-{s}", f"procedural-{preset}", {"map_source": "procedural", "floorplan_preset": preset, "map_pick": "fixed", "map_index": s})
            for s in range(first_seed, first_seed + count)]


def collection_maps(name: str, root: str | None = None) -> list[MapSpec]:
    """Every map of a named real-map collection (``kth``, ``mrpb``, ...) as one file map each."""
    from senseexpo_gym.loaders import list_collection

    specs = []
    for path in list_collection(name, root):
        label = path.name if path.is_dir() else (path.parent.name if path.stem == "map" else path.stem)
        specs.append(MapSpec(label, name, {"map_source": "file", "map_path": str(path)}))
    return specs


def parse_map_spec(text: str) -> list[MapSpec]:
    """``procedural[:PRESET[:COUNT]]``, a collection name, or a map file / folder path."""
    from senseexpo_gym.loaders.collections import COLLECTIONS

    if text.startswith("procedural"):
        parts = text.split(":")
        preset = parts[1] if len(parts) > 1 and parts[1] else "office"
        try:
            count = int(parts[2]) if len(parts) > 2 else 3
        except ValueError as exc:
            raise ConfigError(f"map spec {text!r}: the count after the preset must be an integer") from exc
        return procedural_maps(count, preset)
    if text in COLLECTIONS:
        return collection_maps(text)
    path = Path(text)
    if not path.exists():
        raise ConfigError(f"map spec {text!r} is neither 'procedural[:preset[:count]]', a collection ({', '.join(COLLECTIONS)}) nor an existing path")
    label = path.name if path.is_dir() else (path.parent.name if path.stem == "map" else path.stem)
    return [MapSpec(label, "files", {"map_source": "file", "map_path": str(path)})]


def env_config_for(env_id: str, env_kwargs: dict[str, Any]) -> "ExplorationConfig":
    """The :class:`ExplorationConfig` that ``gym.make(env_id, **env_kwargs)`` builds (registered kwargs, then these)."""
    import senseexpo_gym  # noqa: F401  (registers the env ids)
    from senseexpo_gym.envs.config import make_config

    kwargs = {**gym.spec(env_id).kwargs, **env_kwargs}
    preset = kwargs.pop("preset", "default")
    return make_config(preset, **{k: v for k, v in kwargs.items() if k != "render_mode"})


def published_start_count(env_id: str, env_kwargs: dict[str, Any]) -> int:
    """How many published start poses the map selected by ``env_kwargs`` has (loads it the way the env does)."""
    from senseexpo_gym.envs.map_source import MapSource

    config = env_config_for(env_id, env_kwargs)
    _, grid = MapSource(dataclasses.replace(config, map_pick="fixed")).pick(np.random.default_rng(0), None)
    return len(grid.start_poses)


# ---------------------------------------------------------------------- evaluate
def evaluate(
    policies: Sequence[str | PolicySpec],
    maps: Sequence[MapSpec | str],
    starts: Sequence[int | None] | str = "published",
    seeds: Sequence[int] = (0,),
    config: EvaluationConfig | None = None,
    retry_errors: bool = False,
) -> EvaluationResult:
    """Run every (policy, map, start, seed) episode not already finished under ``config.out_dir``; see the module docstring.

    A stored episode is reused only when its fingerprint (:mod:`senseexpo_gym.evaluation.fingerprint`:
    code, full env and policy configs, checkpoint contents, start, seed) matches; a stored failure
    is reused as a failure unless ``retry_errors``. ``result.resume`` says what was reused and why
    the rest was recomputed.
    """
    import senseexpo_gym  # noqa: F401  (registers the env ids)

    from senseexpo_gym.evaluation.learned import policy_spec  # here: learned.py builds on this module

    config = config or EvaluationConfig()
    policy_specs = [p if isinstance(p, PolicySpec) else policy_spec(str(p)) for p in policies]
    for spec in policy_specs:
        if spec.factory is None and spec.registered_name not in POLICY_NAMES:
            raise ConfigError(f"unknown policy {spec.registered_name!r}; known policies: {list(POLICY_NAMES)}")
    map_specs = [m for spec in maps for m in ([spec] if isinstance(spec, MapSpec) else parse_map_spec(spec))]
    if not policy_specs or not map_specs or not seeds:
        raise ConfigError("evaluate needs at least one policy, one map and one seed")
    jobs = _jobs(policy_specs, map_specs, starts, [int(s) for s in seeds], config)
    _check_unique_episode_ids(jobs)
    replay_settings = None
    if config.replays:
        from senseexpo_gym.evaluation.replay import ReplaySettings

        replay_settings = config.replay_settings or ReplaySettings()

    if config.out_dir:  # a killed run may have left half-written temp files (never a half-written episode)
        remove_stale_temp_files(Path(config.out_dir) / EPISODES_FOLDER)
    finished: dict[str, EpisodeRecord] = {}
    todo = []
    report = ResumeReport()
    for job in jobs:
        record = load_episode(episode_path(Path(config.out_dir), job.key)) if config.out_dir else None
        if record is None:
            report.new += 1
            todo.append(job)
        elif record.fingerprint != job.fingerprint:
            for part in changed_parts(record.provenance, job.provenance):
                report.recomputed[part] = report.recomputed.get(part, 0) + 1
            report.stale += 1
            todo.append(job)
        elif record.termination == "error" and retry_errors:
            report.retried_errors += 1
            todo.append(job)
        else:
            report.reused += 1
            if record.predictors is None:  # an older file: the fingerprint match vouches for the job's predictors
                record.predictors = job.predictors
            finished[job.key.episode_id] = record
    if replay_settings is not None:  # the first `replays` episodes of each policy render their replays as they run
        position = {job.key.episode_id: i for i, job in enumerate(todo)}
        first: dict[str, int] = {}
        for job in jobs:
            first[job.key.policy] = first.get(job.key.policy, 0) + 1
            i = position.get(job.key.episode_id)
            if first[job.key.policy] <= config.replays and i is not None and job.policy.factory is None:
                todo[i] = dataclasses.replace(job, replay=replay_settings)
    executor = make_executor(config.backend, config.workers, config.address) if todo else None
    for record in _run_jobs(todo, config, executor, already_done=len(finished)):
        finished[record.key.episode_id] = record
    result = EvaluationResult([finished[j.key.episode_id] for j in jobs], resume=report)
    if config.out_dir:
        _write_manifest(Path(config.out_dir), config, jobs)
    return result


def _jobs(policies: list[PolicySpec], maps: list[MapSpec], starts: Sequence[int | None] | str, seeds: list[int], config: EvaluationConfig) -> list[EpisodeJob]:
    jobs = []
    for map_spec in maps:
        map_kwargs = {**config.env_overrides, **map_spec.env_overrides, "max_steps": config.max_steps}
        if isinstance(starts, str):
            if starts != "published":
                raise ConfigError(f"starts must be 'published' or a list of start indices / None, got {starts!r}")
            count = published_start_count(config.env_id, map_kwargs)
            map_starts: list[int | None] = list(range(count)) if count else [None]
        else:
            map_starts = list(starts)
        for policy in policies:
            env_kwargs = cheapest_observation(policy, map_kwargs)
            env_config = env_config_for(config.env_id, env_kwargs)
            parts = job_provenance(config.env_id, env_kwargs, policy, env_config)
            predictors = predictor_columns(env_config.predictor, policy.overrides.get("predictor"))
            name = episode_policy_name(policy, env_config.predictor)
            for start in map_starts:
                for seed in seeds:
                    key = EpisodeKey(name, map_spec.name, map_spec.dataset, start, seed)
                    jobs.append(EpisodeJob(key, config.env_id, env_kwargs, policy, config.max_steps,
                                           episode_fingerprint(parts, start, seed), config.out_dir, parts, predictors))
    return jobs


def cheapest_observation(policy: PolicySpec, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` with ``observation={"type": "observed_windows"}`` for a registered planner when no observation type is
    set: planners read the ``PlannerView``, not the observation, so the env need not encode the predicted window for them
    (nor predict for it: lazy prediction). A factory-built policy (e.g. a trained RL agent) keeps the env's default."""
    if policy.factory is not None or "observation" in env_kwargs:
        return env_kwargs
    return {**env_kwargs, "observation": {"type": "observed_windows"}}


def job_provenance(env_id: str, env_kwargs: dict[str, Any], policy: PolicySpec, env_config: "ExplorationConfig | None" = None) -> dict[str, str]:
    """The provenance part hashes (:mod:`senseexpo_gym.evaluation.fingerprint`) of ``policy`` in ``gym.make(env_id, **env_kwargs)``."""
    env_config = env_config or env_config_for(env_id, env_kwargs)
    factory = getattr(policy.factory, "__qualname__", None) if policy.factory is not None else None
    identity = policy_identity(policy.registered_name, policy.overrides, factory)
    return provenance(env_config, identity, [env_config.predictor, policy.overrides.get("predictor")])


def episode_policy_name(policy: PolicySpec, env_predictor: Any) -> str:
    """The policy name an episode is stored and tabled under: ``policy.name`` plus ``@<predictor>`` for a benchmark-only
    env or policy predictor (:func:`~senseexpo_gym.evaluation.predictor_identity.benchmark_policy_name`)."""
    return benchmark_policy_name(policy.name, [env_predictor, policy.overrides.get("predictor")])


def _check_unique_episode_ids(jobs: list[EpisodeJob]) -> None:
    """Refuse two different episodes whose file names would be the same (policy labels differing only in unsafe characters)."""
    seen: dict[str, EpisodeKey] = {}
    for job in jobs:
        other = seen.setdefault(job.key.episode_id, job.key)
        if other != job.key:
            raise ConfigError(f"episodes {other} and {job.key} would share the file {job.key.episode_id}.json; "
                              "give their policies (or maps) names that differ in letters, digits, '-', '_' or '.'")


def _run_jobs(jobs: list[EpisodeJob], config: EvaluationConfig, executor: EpisodeExecutor | None, already_done: int):
    """Run ``jobs`` on ``executor``, store each finished episode here (atomically) as it arrives, and yield it."""
    from tqdm import tqdm

    # Workers get no out_dir: this process writes every episode, so a Ray node needs no access to the output folder.
    worker_jobs = [dataclasses.replace(job, out_dir=None) for job in jobs]
    total = len(jobs) + already_done
    with tqdm(total=total, initial=already_done, disable=not config.progress, desc="episodes", unit="ep") as bar:
        if not jobs or executor is None:
            return
        with executor:
            for record in executor.run(worker_jobs):
                if config.out_dir:
                    _store(Path(config.out_dir), record)
                yield record
                bar.update(1)


def _write_manifest(out_dir: Path, config: EvaluationConfig, jobs: list[EpisodeJob]) -> None:
    from senseexpo_gym.evaluation.results import SCHEMA_VERSION, write_json_atomic

    write_json_atomic(out_dir / "run.json", {
        "schema_version": SCHEMA_VERSION,
        "config": json.loads(json.dumps(dataclasses.asdict(config), default=str)),
        "policies": {j.policy.name: json.loads(json.dumps(j.policy.overrides, default=str)) for j in jobs},
        "episodes": [j.key.episode_id for j in jobs],
    })


# ---------------------------------------------------------------------- one episode (runs in a worker)
_ENV_CACHE: dict[str, gym.Env] = {}


def _env_for(job: EpisodeJob) -> gym.Env:
    """One env per (env id, kwargs) per process: maps and simulators are built once, reused by every episode on them."""
    import senseexpo_gym  # noqa: F401  (registers the env ids in spawned workers)

    cache_key = json.dumps([job.env_id, job.env_kwargs], sort_keys=True, default=str)
    if cache_key not in _ENV_CACHE:
        _ENV_CACHE[cache_key] = gym.make(job.env_id, **job.env_kwargs)
    return _ENV_CACHE[cache_key]


#: Folder of the replays under an evaluation's out_dir.
REPLAYS_FOLDER = "replays"


def run_episode(job: EpisodeJob) -> EpisodeRecord:
    """Run one episode and return (and, with an out_dir, store) its record; exceptions become ``termination="error"``.

    With ``job.replay`` the episode renders its replay as it runs, encoded into ``record.media`` (written with the record).
    """
    recorder = None
    if job.replay is not None:
        from senseexpo_gym.evaluation.replay import FrameRecorder, frame_step, replay_title

        recorder = FrameRecorder(replay_title(job.key), job.max_steps, frame_step(job.max_steps, job.replay.max_frames),
                                 job.replay.frame_side_px)
    record = play_episode(job, recorder)
    if recorder is not None and record.termination != "error":
        from senseexpo_gym.evaluation.replay import encode_media

        recorder.finish()
        record.media = encode_media(recorder.frames, job.replay.formats, job.replay.fps)
    if job.out_dir:
        _store(Path(job.out_dir), record)
    return record


def _store(out_dir: Path, record: EpisodeRecord) -> None:
    """Write the episode file and, when the episode rendered them, its replays (each atomically)."""
    save_episode(out_dir, record)
    if record.media:
        from senseexpo_gym.evaluation.replay import write_media

        write_media(record.media, out_dir / REPLAYS_FOLDER, record.key.episode_id)


#: ``on_step(env, policy, info)``: called after the reset and after every step of :func:`play_episode`.
StepHook = Callable[[gym.Env, ExplorationPolicy, dict[str, Any]], None]


def play_episode(job: EpisodeJob, on_step: StepHook | None = None) -> EpisodeRecord:
    """The episode of ``job`` (not stored): trace, trajectory (pose per step, each goal with its step) and setup.

    ``on_step`` sees the env, the policy and the info of every step (the replay renders its frames there);
    its wall time counts in the step's ``step_wall_s``, so only traces, not timings, compare between runs.
    """
    trace: dict[str, list] = {c: [] for c in TRACE_COLUMNS}
    trajectory = Trajectory()
    termination, error = "error", None
    try:
        t0 = time.perf_counter()
        env = _env_for(job)
        policy = _build_policy(job.policy, env)
        # A policy that reads the prediction has it from the reset on, exactly as an env that always predicts would
        # give it, also when the env predicts lazily (observed_windows, predict_for_metrics=False).
        options: dict[str, Any] = {"prediction_reader": bool(getattr(policy, "reads_prediction", True))}
        if job.key.start is not None:
            options["start_index"] = job.key.start
        observation, info = env.reset(seed=job.key.seed, options=options)
        _hand_ground_truth(policy, env)
        policy.reset(job.key.seed)
        _record(trace, trajectory, info, time.perf_counter() - t0, on_step, env, policy)
        held = None
        while True:
            t0 = time.perf_counter()
            step = int(info["step"])
            action = policy.act(observation, info)  # a done policy holds; the env then reports exploration complete
            goal = policy.goal
            if goal is not None and (goal.cell_rc, goal.source) != held:
                trajectory.add_goal(step, *goal.cell_rc, goal.source)
            held = None if goal is None else (goal.cell_rc, goal.source)
            observation, _, terminated, truncated, info = env.step(action)
            _record(trace, trajectory, info, time.perf_counter() - t0, on_step, env, policy)
            if terminated:
                termination = "exploration_complete" if info.get("exploration_complete") else "coverage_target"
                break
            if truncated or info["step"] >= job.max_steps:
                termination = "max_steps"
                break
    except Exception as exc:  # noqa: BLE001 - any failure ends this episode only, and is recorded
        termination, error = "error", f"{type(exc).__name__}: {exc}"
    return EpisodeRecord(job.key, job.fingerprint, termination, job.max_steps, trace, error, provenance=dict(job.provenance),
                         predictors=job.predictors, trajectory=trajectory, setup=job_setup(job))


def job_setup(job: EpisodeJob) -> dict[str, Any]:
    """The record's ``setup``: what :mod:`senseexpo_gym.evaluation.replay` rebuilds the episode from (JSON values)."""
    spec = job.policy
    factory = getattr(spec.factory, "__qualname__", None) or (type(spec.factory).__name__ if spec.factory is not None else None)
    return json.loads(json.dumps({
        "env_id": job.env_id, "env_kwargs": job.env_kwargs,
        "policy": {"name": spec.name, "base_policy": spec.base_policy, "overrides": spec.overrides},
        "factory": factory,
    }, default=str))


def make_episode_policy(spec: PolicySpec, env: gym.Env) -> ExplorationPolicy:
    """The policy of ``spec`` for an episode in ``env``: the env's predictor unless the spec names its own, MapEx tiles of the env's window."""
    policy = _build_policy(spec, env)
    _hand_ground_truth(policy, env)
    return policy


def _hand_ground_truth(policy: ExplorationPolicy, env: gym.Env) -> None:
    """The benchmark-only known-map ceiling (policies/known_map_tour.py) gets the map of the episode just reset."""
    if getattr(policy, "needs_ground_truth", False):
        policy.set_ground_truth(env.unwrapped.grid, env.unwrapped.config.lidar)


def _build_policy(spec: PolicySpec, env: gym.Env) -> ExplorationPolicy:
    if spec.factory is not None:
        return spec.factory(env)
    overrides = dict(spec.overrides)
    base = env.unwrapped
    predictor = base.predictor
    if "predictor" in overrides:  # a policy-specific predictor (e.g. MapEx's global predictor), by name or checkpoint path
        chosen = overrides.pop("predictor")
        # A list / tuple of specs is MapEx's ensemble: one predictor per member.
        predictor = [make_predictor(p) for p in chosen] if isinstance(chosen, (list, tuple)) else make_predictor(chosen)
    if spec.registered_name == "mapex":
        overrides.setdefault("window_cells", base.config.window_cells)
    return make_policy(spec.registered_name, predictor=predictor, **overrides)


def _record(trace: dict[str, list], trajectory: Trajectory, info: dict[str, Any], wall_s: float, on_step: StepHook | None,
            env: gym.Env, policy: ExplorationPolicy) -> None:
    """Append one step's :data:`TRACE_COLUMNS` (the info dict's metrics and distance, the step's wall-clock) and pose."""
    if on_step is not None:
        on_step(env, policy, info)
    trace["T"].append(int(info["step"]))
    for name in TRACE_COLUMNS:
        if name not in ("T", "step_wall_s"):
            trace[name].append(float(info[name]))
    trace["step_wall_s"].append(float(wall_s))
    pose = info["planner_view"].pose
    trajectory.add_pose(pose.x_m, pose.y_m, pose.heading_rad)
