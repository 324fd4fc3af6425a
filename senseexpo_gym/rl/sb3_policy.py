"""A trained stable-baselines3 model as an exploration policy of the evaluation loop (``senseexpo-bench --policies rl:PATH``).

The model runs on the *plain* env (any id, e.g. ``SenseExpo-KTH-v0``), so the evaluation loop,
its per-step traces and every metric work unchanged and coverage-vs-T compares with every planner:

* a frontier-choice model (``Discrete(K)`` action, trained on ``SenseExpo-FrontierChoice-*``) becomes a
  :class:`~senseexpo_gym.policies.frontier_choice.FrontierChoicePolicy` whose chooser asks the model:
  the same candidates, features, commitment rule and macro-step budget as in training, the slot
  chosen with the action mask (MaskablePPO; a plain-PPO model's empty slot falls back to slot 0);
* a continuous-goal model (``Box(2,)`` action, PPO on the plain env) becomes
  :class:`GoalModelPolicy`: the model's goal every time step, as in training.

Both act deterministically. Observations are fitted to the model's space by :func:`fit_observation`:
local windows are centre-cropped (or padded as unknown) and the overview resized when the evaluation
env's ``window_cells`` / ``overview_cells`` differ from training's. The settings the training CLI
stores in the zip (:data:`METADATA_ATTRIBUTE`: candidate count, macro-step budget, visibility feature)
are read back; a zip without them gets the defaults. Loading never downloads anything; a missing
or corrupt file is refused with a :class:`~senseexpo_gym.errors.ConfigError` naming it.
"""

from __future__ import annotations

import functools
import hashlib
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import cv2
import numpy as np
from gymnasium import spaces

from senseexpo_gym.core.frontiers import frontier_mask
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies.base import ExplorationPolicy, FrontierGoal, PolicyConfig, planner_view_of
from senseexpo_gym.policies.candidates import CANDIDATES_KEY, FEATURES, MASK_KEY, CandidateSet
from senseexpo_gym.policies.frontier_choice import FrontierChoiceConfig, FrontierChoicePolicy

#: Attribute of the model (saved in its zip) holding the training settings: a JSON-able dict.
METADATA_ATTRIBUTE = "senseexpo"
SB3_CONTRIB_HINT = "pip install 'senseexpo_gym[rl]' (or pip install sb3-contrib)"


def maskable_ppo_class() -> type:
    """sb3-contrib's MaskablePPO, imported on first use; a :class:`ConfigError` saying how to install it when missing."""
    try:
        from sb3_contrib import MaskablePPO
    except ImportError as exc:
        raise ConfigError(f"MaskablePPO needs sb3-contrib, which is not installed: {SB3_CONTRIB_HINT}") from exc
    return MaskablePPO


def model_sha256(path: str | Path) -> str:
    """SHA-256 of a model file's content (what evaluation fingerprints record)."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def load_model(path: str | Path) -> Any:
    """The PPO / MaskablePPO model of a stable-baselines3 zip, on the CPU (a :class:`ConfigError` naming a missing or bad file)."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise ConfigError(f"rl model {path}: no such file (a stable-baselines3 .zip, e.g. senseexpo-train-rl's model.zip)")
    return _load_model(str(path.resolve()), model_sha256(path))


@functools.lru_cache(maxsize=8)
def _load_model(path: str, sha256: str) -> Any:
    """The model at ``path`` with that content (cached per process: every episode of a worker reuses it)."""
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:
        raise ConfigError(f"rl model {path} is not a stable-baselines3 model zip ({type(exc).__name__}: {exc})") from exc
    policy_class = json.dumps(data.get("policy_class", ""))
    if "sb3_contrib" in policy_class or "Maskable" in policy_class:
        cls = maskable_ppo_class()
    else:
        from stable_baselines3 import PPO as cls
    try:
        return cls.load(path, device="cpu")
    except Exception as exc:  # noqa: BLE001 - any failure to rebuild the model is the file's fault here
        raise ConfigError(f"rl model {path} cannot be loaded as {cls.__name__} ({type(exc).__name__}: {exc})") from exc


def model_metadata(model: Any) -> dict[str, Any]:
    """The training settings stored with the model (:data:`METADATA_ATTRIBUTE`), {} when it has none."""
    meta = getattr(model, METADATA_ATTRIBUTE, None)
    return dict(meta) if isinstance(meta, Mapping) else {}


def describe_model(model: Any) -> str:
    """One line: the algorithm, its action space and timesteps trained."""
    return f"{type(model).__name__} ({model.action_space}, {int(getattr(model, 'num_timesteps', 0))} timesteps)"


# ---------------------------------------------------------------------- observations
def fit_observation(observation: Mapping[str, np.ndarray], space: spaces.Space, candidates: CandidateSet | None = None) -> dict[str, np.ndarray]:
    """The env observation (plus the candidates' entries) shaped for a model's observation space (module docstring)."""
    if not isinstance(space, spaces.Dict):
        raise ConfigError(f"the model's observation space must be a Dict (the env's), got {space}")
    if not isinstance(observation, Mapping):
        raise ConfigError(f"the model needs the env's Dict observation, got {type(observation).__name__}")
    out = {}
    extra = candidates.observation_entries() if candidates is not None else {}
    for key, sub in space.spaces.items():
        if key in (CANDIDATES_KEY, MASK_KEY):
            if key not in extra:
                raise ConfigError(f"the model expects candidate entry {key!r}; it is a frontier-choice model and needs candidates")
            value = extra[key]
            if value.shape != sub.shape:
                raise ConfigError(f"the model expects {key!r} of shape {sub.shape}, the candidates give {value.shape} "
                                  f"({len(FEATURES)} features per candidate in this version)")
            out[key] = value
            continue
        if key not in observation:
            raise ConfigError(f"the model expects observation {key!r} {sub.shape}; the env gives {sorted(observation)} "
                              "(evaluate with the observation type it was trained with)")
        out[key] = _fit_array(key, np.asarray(observation[key]), sub)
    return out


def _fit_array(key: str, value: np.ndarray, space: spaces.Space) -> np.ndarray:
    shape = getattr(space, "shape", None)
    if shape is None or value.shape == tuple(shape):
        return value
    if value.ndim != 3 or len(shape) != 3 or value.shape[0] != shape[0]:
        raise ConfigError(f"observation {key!r} has shape {value.shape}, the model expects {tuple(shape)}")
    if key == "overview":  # the whole map shrunk to fit: resize
        size = (int(shape[2]), int(shape[1]))
        interpolation = cv2.INTER_AREA if value.shape[1] > shape[1] else cv2.INTER_NEAREST
        resized = cv2.resize(np.ascontiguousarray(value.transpose(1, 2, 0)), size, interpolation=interpolation)
        return resized.reshape(shape[1], shape[2], shape[0]).transpose(2, 0, 1).astype(value.dtype)
    return _centre_window(value, int(shape[1]), int(shape[2]), _unknown_fill(key, value.shape[0], value.dtype))


def _unknown_fill(key: str, channels: int, dtype: np.dtype) -> np.ndarray:
    """Per-channel value of a cell outside the window: uncertain (observed windows), p = 0.5 (anything else)."""
    if key == "observed" and channels == 3:
        return np.array([0, 255, 0], dtype=dtype)
    return np.full(channels, 128, dtype=dtype)


def _centre_window(value: np.ndarray, rows: int, cols: int, fill: np.ndarray) -> np.ndarray:
    """Crop or pad a (C, H, W) window about its centre cell (index H // 2, W // 2) to (C, rows, cols)."""
    c, h, w = value.shape
    out = np.empty((c, rows, cols), dtype=value.dtype)
    out[:] = fill[:, None, None]
    r0, c0 = h // 2 - rows // 2, w // 2 - cols // 2  # source offset of the output's (0, 0)
    src_r, src_c = max(r0, 0), max(c0, 0)
    dst_r, dst_c = src_r - r0, src_c - c0
    n_r, n_c = min(h - src_r, rows - dst_r), min(w - src_c, cols - dst_c)
    out[:, dst_r : dst_r + n_r, dst_c : dst_c + n_c] = value[:, src_r : src_r + n_r, src_c : src_c + n_c]
    return out


# ---------------------------------------------------------------------- policies
class ModelChooser:
    """A frontier-choice model as a :data:`~senseexpo_gym.policies.frontier_choice.Chooser`: the slot it picks, masked."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.maskable = "action_masks" in _predict_parameters(model)
        self.unmasked_fallbacks = 0

    def __call__(self, candidates: CandidateSet, observation: Any, view: PlannerView) -> int:
        obs = fit_observation(observation, self.model.observation_space, candidates)
        if self.maskable:
            action, _ = self.model.predict(obs, action_masks=candidates.mask, deterministic=True)
        else:
            action, _ = self.model.predict(obs, deterministic=True)
        slot = int(np.asarray(action).reshape(-1)[0])
        if not (0 <= slot < candidates.num_slots and candidates.mask[slot]):
            self.unmasked_fallbacks += 1
            slot = 0
        return slot


def _predict_parameters(model: Any) -> tuple[str, ...]:
    import inspect

    return tuple(inspect.signature(model.predict).parameters)


@dataclass(frozen=True)
class GoalModelConfig(PolicyConfig):
    """No settings: a continuous-goal model commands its goal every time step."""


class GoalModelPolicy(ExplorationPolicy):
    """A continuous-goal model (``Box(2,)`` in [-1, 1]^2, normalised over the map): its goal each time step, in the env's action type."""

    name = "rl_goal"

    def __init__(self, model: Any) -> None:
        self.model = model
        super().__init__(GoalModelConfig())

    def act(self, observation: Any, info: Mapping[str, Any]) -> np.ndarray:
        view = planner_view_of(info)
        action, _ = self.model.predict(fit_observation(observation, self.model.observation_space), deterministic=True)
        goal = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
        x_m, y_m = view.frame.world_from_normalised(goal)
        self.selections += 1
        return view.action_for(x_m, y_m)

    def select_goal(self, view: PlannerView, allowed: np.ndarray) -> FrontierGoal | None:
        return None

    def frontier_cells(self, observed: np.ndarray, predicted: np.ndarray, source: str) -> np.ndarray:
        return frontier_mask(observed)


def policy_from_model(model: Any) -> ExplorationPolicy:
    """The evaluation policy of a loaded model (module docstring); a :class:`ConfigError` for an action space it cannot run."""
    action_space = model.action_space
    if isinstance(action_space, spaces.Discrete):
        obs_space = model.observation_space
        shape = getattr(obs_space, "spaces", {}).get(CANDIDATES_KEY)
        k = int(action_space.n)
        if shape is None or shape.shape != (k, len(FEATURES)):
            raise ConfigError(f"a Discrete({k}) model must observe {CANDIDATES_KEY!r} of shape ({k}, {len(FEATURES)}) "
                              f"(a frontier-choice model), got {getattr(shape, 'shape', None)}")
        meta = model_metadata(model)
        config = FrontierChoiceConfig(num_candidates=k, macro_step_budget=int(meta.get("macro_step_budget", FrontierChoiceConfig.macro_step_budget)),
                                      visibility_gain=bool(meta.get("visibility_gain", FrontierChoiceConfig.visibility_gain)))
        return FrontierChoicePolicy(ModelChooser(model), config)
    if isinstance(action_space, spaces.Box) and action_space.shape == (2,):
        return GoalModelPolicy(model)
    raise ConfigError(f"an rl model must have a Discrete(K) (frontier choice) or Box(2,) (goal) action space, got {action_space}")


@dataclass(frozen=True)
class RLPolicyFactory:
    """``factory(env)`` of an evaluation :class:`PolicySpec` for a model file (picklable for worker processes).

    ``sha256`` is the content the episodes are fingerprinted with; a file changed since is refused.
    """

    path: str
    sha256: str

    def __call__(self, env: Any = None) -> ExplorationPolicy:
        found = model_sha256(self.path) if Path(self.path).is_file() else None
        if found is not None and found != self.sha256:
            raise ConfigError(f"rl model {self.path} changed since this evaluation started (content hash differs); rerun it")
        return policy_from_model(load_model(self.path))


__all__ = ["GoalModelPolicy", "METADATA_ATTRIBUTE", "ModelChooser", "RLPolicyFactory", "SB3_CONTRIB_HINT", "describe_model",
           "fit_observation", "load_model", "maskable_ppo_class", "model_metadata", "model_sha256", "policy_from_model"]
