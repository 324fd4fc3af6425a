"""Policy names of the evaluation loop: registered planners and trained models (``rl:PATH``).

``rl:PATH`` names a stable-baselines3 model zip (:mod:`senseexpo_gym.rl.sb3_policy`): the spec
loads it once here (so a missing or corrupt file is refused before any episode runs, naming it),
and records its path and content hash as the policy's settings, so a model retrained at the same
path invalidates exactly the episodes that used it (resume, :mod:`senseexpo_gym.evaluation.fingerprint`).
"""

from __future__ import annotations

from pathlib import Path

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.evaluation.runner import PolicySpec
from senseexpo_gym.policies import POLICY_NAMES

#: Prefix of a trained model's policy name.
RL_PREFIX = "rl:"


def is_rl_policy(name: str) -> bool:
    """True for a policy name of the form ``rl:PATH``."""
    return isinstance(name, str) and name.startswith(RL_PREFIX)


def rl_policy_spec(name: str) -> PolicySpec:
    """The :class:`PolicySpec` of ``rl:PATH``: the model checked loadable now, its path and content hash as its settings."""
    from senseexpo_gym.rl.sb3_policy import RLPolicyFactory, load_model, model_sha256, policy_from_model

    raw = name[len(RL_PREFIX):] if is_rl_policy(name) else name
    if not raw.strip():
        raise ConfigError(f"policy {name!r}: give the model file after 'rl:', e.g. rl:runs/rl/model.zip")
    path = Path(raw).expanduser()
    policy_from_model(load_model(path))  # a missing, corrupt or unusable model fails here, naming the file
    resolved = str(path.resolve())
    sha256 = model_sha256(resolved)
    return PolicySpec(name=name, overrides={"model": resolved, "model_sha256": sha256}, factory=RLPolicyFactory(resolved, sha256))


def policy_spec(name: str) -> PolicySpec:
    """A registered policy by name, or a trained model as ``rl:PATH``; a :class:`ConfigError` listing both forms otherwise."""
    if is_rl_policy(name):
        return rl_policy_spec(name)
    if name not in POLICY_NAMES:
        raise ConfigError(f"unknown policy {name!r}; known policies: {', '.join(POLICY_NAMES)}, or rl:PATH (a trained model zip)")
    return PolicySpec(name)


__all__ = ["RL_PREFIX", "is_rl_policy", "policy_spec", "rl_policy_spec"]
